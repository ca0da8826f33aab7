"""Exceptions raised by decosim. Every error is a :class:`DecosimError`."""

from __future__ import annotations

__all__ = [
    "AlgebraicLoopError",
    "ConfigError",
    "DecosimError",
    "FmuBuildError",
    "FmuError",
    "LmiInfeasibleError",
    "RecordError",
    "SimulationError",
]


class DecosimError(Exception):
    """Base class of every error decosim raises on purpose."""


class ConfigError(DecosimError, ValueError):
    """A system file, connection or parameter is wrong.

    The message names the file (where there is one), the field and what was expected.
    """


class AlgebraicLoopError(ConfigError):
    """Direct-feedthrough signals form a cycle; the message lists the cycle."""


class FmuError(DecosimError):
    """An FMU is missing, corrupt, of the wrong kind, or an FMI call failed."""


class FmuBuildError(FmuError):
    """Building an FMU from its Modelica source failed."""


class RecordError(DecosimError, ValueError):
    """A ground-motion or signal record file cannot be read."""


class SimulationError(DecosimError):
    """A run failed part-way; ``partial`` holds what was computed before the failure."""

    def __init__(self, message: str, partial: object | None = None) -> None:
        super().__init__(message)
        self.partial = partial


class LmiInfeasibleError(DecosimError):
    """An LMI design has no solution.

    Parameters
    ----------
    message : str
        What failed, naming the subsystem and the LMI block.
    subsystem : str or int or None
        The subsystem whose design failed (None for a one-shot design).
    status : str
        The solver status.
    """

    def __init__(self, message: str, subsystem: str | int | None = None, status: str = "") -> None:
        super().__init__(message)
        self.subsystem = subsystem
        self.status = status
