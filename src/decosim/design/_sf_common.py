"""Shared pieces of the chapter 3 state-feedback designs (:mod:`decosim.design.state_feedback`).

Input checks, the unmatched channel Gamma_i of Eq. 3-26/3-27 (readings R3.3, R3.6), the
Y tuning defaults, and the LMI blocks 3-38, 3-39, 3-40 laid out like the printed matrices.
"""

from __future__ import annotations

import warnings
from collections.abc import Callable, Mapping, Sequence
from typing import Any

import numpy as np

from decosim.design._lmi import (
    as_matrix,
    lmi_gt,
    lmi_lt,
)
from decosim.design.lazy import cvxpy as cp
from decosim.design.model import SubsystemModel
from decosim.errors import ConfigError

__all__ = ["DIVERGING_GAIN", "sliding_gamma"]

#: Gains above this norm are reported as diverging (reading R3.8).
DIVERGING_GAIN = 1e8


# ---------------------------------------------------------------------------
# Input handling
# ---------------------------------------------------------------------------


def _pinv_checked(B: np.ndarray, name: str) -> np.ndarray:
    """``B^+ = (B^T B)^-1 B^T``; ``G_i B_i = B_i^+ B_i`` must be invertible (Eq. 3-5)."""
    if B.shape[1] == 0:
        raise ConfigError(f"{name}: B has no columns")
    if np.linalg.matrix_rank(B) < B.shape[1]:
        raise ConfigError(
            f"{name}: B (shape {B.shape}) does not have full column rank, so "
            "G B = B^+ B is singular and the integral sliding surface (Eq. 3-5) is undefined"
        )
    return np.linalg.solve(B.T @ B, B.T)


def sliding_gamma(sub: SubsystemModel) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    r"""Unmatched channel of a subsystem on its sliding surface (Eq. 3-26/3-27).

    Parameters
    ----------
    sub : SubsystemModel
        The subsystem (``E`` may be ``None``: no disturbance channel).

    Returns
    -------
    Gamma : ndarray
        ``[T M]``, n x (n + q).
    T : ndarray
        :math:`B^\perp B^{\perp+} = I - B B^+`, the projector onto the unmatched
        directions of the interconnection (reading R3.3: not the hysteresis column).
    M : ndarray
        :math:`(I - B B^+) E`; zero when ``E`` is parallel to ``B`` (reading R3.6).
    """
    B = sub.B
    Bp = _pinv_checked(B, f"subsystem {sub.name}")
    Psi = np.eye(sub.n) - B @ Bp  # Eq. 3-18
    T = Psi  # B_perp B_perp^+ for an orthonormal complement B_perp
    E = np.zeros((sub.n, 0)) if sub.E is None else sub.E
    M = Psi @ E
    T[np.abs(T) < 1e-15] = 0.0
    M[np.abs(M) < 1e-15] = 0.0
    return np.hstack([T, M]), T, M


def _per_sub(
    value: Any, subs: Sequence[SubsystemModel], name: str, default: Callable[[SubsystemModel], Any]
) -> list[np.ndarray]:
    """Broadcast ``value`` (None, one matrix, or one per subsystem) over ``subs``."""
    if value is None:
        return [np.asarray(default(s), dtype=float) for s in subs]
    if isinstance(value, Mapping):
        raise ConfigError(f"{name}: give one matrix or a sequence of matrices, not a mapping")
    if _is_per_sub_sequence(value, len(subs)):
        return [
            np.asarray(default(s), dtype=float) if v is None else as_matrix(v, f"{name}[{i}]")
            for i, (v, s) in enumerate(zip(value, subs, strict=True))
        ]
    mat = as_matrix(value, name)
    return [mat] * len(subs)


def _gammas(
    subs: Sequence[SubsystemModel], Gamma: Any
) -> list[tuple[np.ndarray, np.ndarray | None, np.ndarray | None]]:
    """Gamma_i per subsystem: computed from Eq. 3-26, or the caller's."""
    computed = [sliding_gamma(s) for s in subs]
    if Gamma is None:
        return computed
    given = _per_sub(Gamma, subs, "Gamma", lambda s: np.zeros((s.n, 0)))
    out = []
    for s, G in zip(subs, given, strict=True):
        if G.shape[0] != s.n:
            raise ConfigError(
                f"subsystem {s.name}: Gamma must have {s.n} rows (one per state), got {G.shape}"
            )
        _pinv_checked(s.B, f"subsystem {s.name}")
        out.append((G, None, None))
    return out


def _Ys(subs: Sequence[SubsystemModel], Y: Any, default: str) -> list[np.ndarray]:
    """Tuning matrices Y_i (r x n_i); ``default`` is "zero" or "last_state"."""

    def dflt(s: SubsystemModel) -> np.ndarray:
        if default == "zero":
            return np.zeros((s.n, s.n))
        row = np.zeros((1, s.n))
        row[0, -1] = 1.0
        return row

    Ys = _per_sub(Y, subs, "Y", dflt)
    for s, Yi in zip(subs, Ys, strict=True):
        if Yi.shape[1] != s.n:
            raise ConfigError(f"subsystem {s.name}: Y must have {s.n} columns, got {Yi.shape}")
    return Ys


def _opt_value(x: cp.Expression) -> np.ndarray:
    v = x.value
    if v is None:  # pragma: no cover - solve() raises before this
        raise ConfigError("no solution value")
    return np.array(v, dtype=float)  # a copy: cached problems are re-solved


def _warn_diverging(
    alg: str, where: str, k: np.ndarray, Ps: Sequence[np.ndarray] = (), margin: float = 0.0
) -> bool:
    """Flag a solution of an eps-only problem that has no minimiser (reading R3.8).

    Diverging means a gain norm above :data:`DIVERGING_GAIN`, or a Lyapunov
    matrix pinned at the strictness margin (``lambda_min(P) < 10 margin``: the
    infimum is approached by ``P -> 0`` and only the margin stops it).
    """
    norm = float(np.linalg.norm(k, 2)) if k.size else 0.0
    pinned = any(np.linalg.eigvalsh(0.5 * (P + P.T)).min() < 10 * margin for P in Ps)
    if norm > DIVERGING_GAIN or pinned:
        why = f"gain norm {norm:.3g}" + (", P pinned at the strictness margin" if pinned else "")
        warnings.warn(
            f"Algorithm {alg}, {where}: {why} -- minimising eps alone has no minimiser "
            "and the solution is set by the solver's stopping point (reading R3.8); use "
            f"the conditioned variant (Algorithm {_CONDITIONED[alg]})",
            RuntimeWarning,
            stacklevel=4,
        )
        return True
    return False


_CONDITIONED = {"3-1": "3-2", "3-3": "3-4", "3-5": "3-6"}

_READINGS_PER_SUB = ("R3.3", "R3.5", "R3.6", "R3.7", "R3.8")
_READINGS_ONE_SHOT = ("R3.3", "R3.4", "R3.5", "R3.6", "R3.7", "R3.8")


# ---------------------------------------------------------------------------
# LMI blocks, laid out like the printed matrices
# ---------------------------------------------------------------------------


def _lmi_3_38(
    P: cp.Expression,
    N: cp.Expression,
    A: Any,
    B: Any,
    Gamma: Any,
    YtY: Any,
    eps: cp.Expression,
    n: int,
    g: int,
    bmat: Callable[[list[list[Any]]], Any] | None = None,
) -> cp.Expression:
    """Eq. 3-38 (and 3-46 / 3-67 with aggregate matrices, reading R3.4).

    With an empty unmatched channel (``g == 0``) the middle row and column vanish.
    ``bmat`` defaults to ``cp.bmat``; ``bmat=np.block`` evaluates the same printed
    layout numerically.
    """
    bmat = cp.bmat if bmat is None else bmat
    if g == 0:
        return bmat(
            [
                [P @ A.T + A @ P + N.T @ B.T + B @ N + YtY, P],
                [P, -eps * np.eye(n)],
            ]
        )
    return bmat(
        [
            [P @ A.T + A @ P + N.T @ B.T + B @ N + YtY, Gamma, P],
            [Gamma.T, -np.eye(g), np.zeros((g, n))],
            [P, np.zeros((n, g)), -eps * np.eye(n)],
        ]
    )


def _lmi_3_38_stack(
    P: np.ndarray,
    N: np.ndarray,
    A: np.ndarray,
    B: np.ndarray,
    Gamma: np.ndarray,
    YtY: np.ndarray,
    eps: np.ndarray,
) -> np.ndarray:
    """Eq. 3-38 / 3-46 evaluated numerically for a stack of blocks at once.

    The same printed layout as :func:`_lmi_3_38`,

    ``[[P A^T + A P + N^T B^T + B N + Y^T Y, Gamma, P], [Gamma^T, -I, 0], [P, 0, -eps I]]``

    (reading R3.4: the (2,2) block is ``-I``), written into one array by block.

    Parameters
    ----------
    P, N, A, B, Gamma, YtY : ndarray
        Stacks ``(..., n, n)``, ``(..., m, n)``, ``(..., n, n)``, ``(..., n, m)``,
        ``(..., n, g)``, ``(..., n, n)`` whose leading axes broadcast together.
    eps : ndarray
        ``(...)``, broadcasting with the leading axes of the matrices.

    Returns
    -------
    ndarray
        ``(..., 2n + g, 2n + g)``; with ``g == 0`` the middle block row and column
        are absent, as in :func:`_lmi_3_38`.
    """

    def tr(X: np.ndarray) -> np.ndarray:
        return np.swapaxes(X, -1, -2)

    n, g = P.shape[-1], Gamma.shape[-1]
    lead = np.broadcast_shapes(*(X.shape[:-2] for X in (P, N, A, B, Gamma, YtY)), np.shape(eps))
    k = 2 * n + g
    M = np.zeros((*lead, k, k))
    r1, r2, r3 = slice(0, n), slice(n, n + g), slice(n + g, k)
    M[..., r1, r1] = P @ tr(A) + A @ P + tr(N) @ tr(B) + B @ N + YtY
    M[..., r1, r2] = Gamma
    M[..., r1, r3] = P
    M[..., r2, r1] = tr(Gamma)
    M[..., r2, r2] = -np.eye(g)
    M[..., r3, r1] = P
    M[..., r3, r3] = -np.asarray(eps)[..., None, None] * np.eye(n)
    return M


def _lmi_3_39(
    N: cp.Expression, kN: cp.Expression, n: int, m: int, bmat: Callable[..., Any] | None = None
) -> cp.Expression:
    """Eq. 3-39 / 3-47 / 3-68: ``[[-kN I, N^T], [N, -I]] < 0``, ``N^T N < kN I`` (default ``cp.bmat``)."""
    bmat = cp.bmat if bmat is None else bmat
    return bmat([[-kN * np.eye(n), N.T], [N, -np.eye(m)]])


def _lmi_3_40(
    P: cp.Expression, kP: cp.Expression, n: int, bmat: Callable[..., Any] | None = None
) -> cp.Expression:
    """Eq. 3-40 / 3-48 / 3-69: ``[[P, I], [I, kP I]] > 0``, i.e. ``P > I/kP`` (R3.5; default ``cp.bmat``)."""
    bmat = cp.bmat if bmat is None else bmat
    return bmat([[P, np.eye(n)], [np.eye(n), kP * np.eye(n)]])


# ---------------------------------------------------------------------------
# Per-subsystem designs: Algorithms 3-1 and 3-2 (parametrised, cached)
# ---------------------------------------------------------------------------


class _SubsystemProblem:
    """Eq. 3-38 (+3-39/3-40) with A, B, Gamma, Y^T Y as cvxpy Parameters.

    Built once per shape and reused, so designing many equal-sized subsystems
    only pays cvxpy's compilation once (DPP).
    """

    def __init__(self, n: int, m: int, g: int, conditioned: bool, margin: float) -> None:
        self.A = cp.Parameter((n, n), name="A")
        self.B = cp.Parameter((n, m), name="B")
        self.Gamma = cp.Parameter((n, g), name="Gamma")
        self.YtY = cp.Parameter((n, n), name="YtY", symmetric=True)
        self.P = cp.Variable((n, n), name="P", symmetric=True)
        self.N = cp.Variable((m, n), name="N")
        self.eps = cp.Variable(name="eps")
        cons = [
            lmi_gt(self.P, "P > 0", margin),
            lmi_lt(
                _lmi_3_38(self.P, self.N, self.A, self.B, self.Gamma, self.YtY, self.eps, n, g),
                "Eq. 3-38",
                margin,
            ),
        ]
        objective = self.eps
        self.kN = self.kP = None
        if conditioned:
            self.kN = cp.Variable(name="kN")
            self.kP = cp.Variable(name="kP")
            cons += [
                lmi_lt(_lmi_3_39(self.N, self.kN, n, m), "Eq. 3-39", margin),
                lmi_gt(_lmi_3_40(self.P, self.kP, n), "Eq. 3-40", margin),
            ]
            objective = self.eps + self.kN + self.kP
        self.problem = cp.Problem(cp.Minimize(objective), cons)


_CACHE: dict[tuple[Any, ...], _SubsystemProblem] = {}


def _subsystem_problem(n: int, m: int, g: int, conditioned: bool, margin: float) -> _SubsystemProblem:
    key = (n, m, g, conditioned, float(margin))
    if key not in _CACHE:
        if len(_CACHE) > 32:
            _CACHE.clear()
        _CACHE[key] = _SubsystemProblem(n, m, g, conditioned, margin)
    return _CACHE[key]


def _is_per_sub_sequence(value: Any, n_subs: int) -> bool:
    return (
        isinstance(value, (list, tuple))
        and len(value) == n_subs
        and all(v is None or np.ndim(v) == 2 for v in value)
    )
