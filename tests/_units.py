"""Python test units shared by the master, engine and fault tests (tests only)."""

from __future__ import annotations

from typing import ClassVar

import numpy as np

from decosim.units import PythonUnit

__all__ = ["Echo", "Ramp"]


class Ramp(PythonUnit):
    """``y(t_k) = start + k``: a sampled source whose state grows by one per step."""

    inputs = ()
    outputs = ("y",)
    feedthrough: ClassVar[dict[str, tuple[str, ...]]] = {"y": ()}
    start = 0.0

    def initialize(self, t0: float, t_stop: float) -> None:
        super().initialize(t0, t_stop)
        self.s = self.start

    def output(self, t: float, u: np.ndarray) -> np.ndarray:
        return np.array([self.s])

    def update(self, t: float, h: float, u: np.ndarray) -> None:
        self.s += 1.0


class Echo(PythonUnit):
    """Direct feedthrough ``y = u``; logs the input each step is taken with (``used``)."""

    inputs = ("u",)
    outputs = ("y",)
    feedthrough: ClassVar[dict[str, tuple[str, ...]]] = {"y": ("u",)}

    def initialize(self, t0: float, t_stop: float) -> None:
        super().initialize(t0, t_stop)
        self.used: list[float] = []

    def output(self, t: float, u: np.ndarray) -> np.ndarray:
        return np.array([u[0]])

    def update(self, t: float, h: float, u: np.ndarray) -> None:
        self.used.append(float(u[0]))
