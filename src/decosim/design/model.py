"""Linear models the designs work on: one subsystem, or the interconnected set.

Thesis notation (Eq. 3-1, 3-50, 3-82):
``x_i' = A_i x_i + B_i u_i + sum_j (L_ij x_j + B_ij u_j) + E_i d_i``, ``y_i = C_i x_i``.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field

import numpy as np

from decosim.design._lmi import as_matrix
from decosim.errors import ConfigError

__all__ = ["InterconnectedModel", "SubsystemModel", "check_subsystems"]


@dataclass(frozen=True)
class SubsystemModel:
    """Nominal linear model of one subsystem.

    Attributes
    ----------
    name : str
        Subsystem name (an instance name of the system file, or ``"1"``...).
    A, B : ndarray
        State and input matrices (n x n, n x m).
    C : ndarray or None
        Output matrix (p x n); ``None`` means full state measurement.
    E : ndarray or None
        Disturbance input matrix (n x q).
    extra : dict of str to ndarray
        Other named input columns (e.g. the MR-damper hysteresis column ``"T"``
        of Eq. 3-81, reading R3.3).
    """

    name: str
    A: np.ndarray
    B: np.ndarray
    C: np.ndarray | None = None
    E: np.ndarray | None = None
    extra: Mapping[str, np.ndarray] = field(default_factory=dict)

    def __post_init__(self) -> None:
        A = as_matrix(self.A, f"subsystem {self.name}: A")
        n = A.shape[0]
        if A.shape != (n, n):
            raise ConfigError(f"subsystem {self.name}: A must be square, got {A.shape}")
        object.__setattr__(self, "A", A)
        object.__setattr__(self, "B", as_matrix(self.B, f"subsystem {self.name}: B", (n, None)))
        if self.C is not None:
            object.__setattr__(self, "C", as_matrix(self.C, f"subsystem {self.name}: C", (None, n)))
        if self.E is not None:
            object.__setattr__(self, "E", as_matrix(self.E, f"subsystem {self.name}: E", (n, None)))

    @property
    def n(self) -> int:
        """Number of states."""
        return self.A.shape[0]

    @property
    def m(self) -> int:
        """Number of inputs."""
        return self.B.shape[1]

    @property
    def C_or_I(self) -> np.ndarray:
        """``C``, or the identity when the full state is measured."""
        return np.eye(self.n) if self.C is None else self.C


@dataclass(frozen=True)
class InterconnectedModel:
    """Subsystems plus their known linear interconnections.

    Attributes
    ----------
    subsystems : tuple of SubsystemModel
        In order; index ``i`` in ``L``/``Bc`` refers to this order.
    L : dict of (int, int) to ndarray
        ``L[i, j]`` multiplies ``x_j`` in subsystem ``i`` (Eq. 3-50, 3-82).
    Bc : dict of (int, int) to ndarray
        ``Bc[i, j]`` multiplies ``u_j`` in subsystem ``i`` (``B_ij`` of Eq. 3-82).
    """

    subsystems: tuple[SubsystemModel, ...]
    L: Mapping[tuple[int, int], np.ndarray] = field(default_factory=dict)
    Bc: Mapping[tuple[int, int], np.ndarray] = field(default_factory=dict)

    def __post_init__(self) -> None:
        object.__setattr__(self, "subsystems", tuple(self.subsystems))
        N = len(self.subsystems)
        for name, blocks, cols in (("L", self.L, "n"), ("Bc", self.Bc, "m")):
            for (i, j), M in blocks.items():
                if not (0 <= i < N and 0 <= j < N) or i == j:
                    raise ConfigError(f"interconnection {name}[{i},{j}]: bad subsystem indices")
                want = (self.subsystems[i].n, getattr(self.subsystems[j], cols))
                if np.shape(M) != want:
                    raise ConfigError(
                        f"interconnection {name}[{i},{j}]: expected shape {want}, got {np.shape(M)}"
                    )

    @classmethod
    def from_blocks(
        cls, subsystems: Sequence[SubsystemModel], A_full: np.ndarray, B_full: np.ndarray | None = None
    ) -> InterconnectedModel:
        """Split full matrices into the off-diagonal blocks ``L_ij`` and ``B_ij``."""
        ns = [s.n for s in subsystems]
        ms = [s.m for s in subsystems]
        ro = np.concatenate([[0], np.cumsum(ns)])
        co = np.concatenate([[0], np.cumsum(ms)])
        L, Bc = {}, {}
        for i in range(len(subsystems)):
            for j in range(len(subsystems)):
                if i == j:
                    continue
                blk = A_full[ro[i] : ro[i + 1], ro[j] : ro[j + 1]]
                if np.any(blk):
                    L[i, j] = np.array(blk)
                if B_full is not None:
                    blk = B_full[ro[i] : ro[i + 1], co[j] : co[j + 1]]
                    if np.any(blk):
                        Bc[i, j] = np.array(blk)
        return cls(tuple(subsystems), L, Bc)

    def full_A(self) -> np.ndarray:
        """The aggregate ``A`` of Eq. 3-82 (diagonal ``A_i``, off-diagonal ``L_ij``)."""
        ns = [s.n for s in self.subsystems]
        off = np.concatenate([[0], np.cumsum(ns)])
        A = np.zeros((off[-1], off[-1]))
        for i, s in enumerate(self.subsystems):
            A[off[i] : off[i + 1], off[i] : off[i + 1]] = s.A
        for (i, j), M in self.L.items():
            A[off[i] : off[i + 1], off[j] : off[j + 1]] = M
        return A

    def full_B(self) -> np.ndarray:
        """The aggregate ``B`` of Eq. 3-82 (diagonal ``B_i``, off-diagonal ``B_ij``)."""
        ns = [s.n for s in self.subsystems]
        ms = [s.m for s in self.subsystems]
        ro = np.concatenate([[0], np.cumsum(ns)])
        co = np.concatenate([[0], np.cumsum(ms)])
        B = np.zeros((ro[-1], co[-1]))
        for i, s in enumerate(self.subsystems):
            B[ro[i] : ro[i + 1], co[i] : co[i + 1]] = s.B
        for (i, j), M in self.Bc.items():
            B[ro[i] : ro[i + 1], co[j] : co[j + 1]] = M
        return B


def check_subsystems(subsystems: Sequence[SubsystemModel]) -> list[SubsystemModel]:
    """The subsystems as a list, checked: at least one, each a :class:`SubsystemModel`.

    Raises
    ------
    ConfigError
        For an empty sequence or an element of another type.
    """
    subs = list(subsystems)
    if not subs:
        raise ConfigError("at least one subsystem is needed")
    for s in subs:
        if not isinstance(s, SubsystemModel):
            raise ConfigError(f"expected SubsystemModel objects, got {type(s).__name__}")
    return subs
