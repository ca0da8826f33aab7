r"""Chapter 3: ISMC + LMI state-feedback designs (Algorithms 3-1 … 3-6).

After the integral sliding mode (ISM) part has removed the matched components
(Eqs. 3-5 … 3-25, with :math:`G_i = B_i^+`), each subsystem on the sliding
surface obeys Eq. 3-26/3-27

.. math::

    \dot x_i = A_i x_i + B_i u_i^{LMI} + \Gamma_i J_i, \qquad
    \Gamma_i = [T_i \; M_i], \quad T_i = B_i^\perp B_i^{\perp +}, \quad
    M_i = (I - B_i B_i^+) E_i ,

and the linear part :math:`u_i^{LMI} = k_i x_i` is designed from the LMIs of
section 3.3: Eq. 3-38 (per subsystem), 3-46 (one shot, interconnections unknown)
or 3-67 (one shot, interconnections known), with the conditioning constraints
3-39/3-40 (3-47/3-48, 3-68/3-69).

Readings of thesis-readings.md used here:

* R3.3 -- ``T_i`` of Eq. 3-26 is the projector :math:`B^\perp B^{\perp+}`; the
  hysteresis column of Eq. 3-81 (also printed ``T_i``) is never used here.
* R3.4 -- the (2,2) blocks of Eqs. 3-46 and 3-67 are ``-I`` (as in 3-38).
* R3.5 -- Eq. 3-40 ``[[P, I], [I, kP I]] > 0`` means ``P > I/kP``.
* R3.6 -- with ``E_i`` parallel to ``B_i`` the channel ``M_i`` is zero.
* R3.7 -- the printed gains of section 3.4 are not reproducible; the optimum
  of ``eps + kN + kP`` has ``N`` (hence ``k``) almost zero for the building.
* R3.8 -- minimising ``eps`` alone (Algs. 3-1, 3-3, 3-5) has no minimiser.

Every function returns one :class:`~decosim.design.DesignResult` per
subsystem, in order, with ``gains["k"]`` (m x n, ``u_lin = k @ x``).
"""

from __future__ import annotations

import functools
import itertools
import time
import warnings
from collections.abc import Callable, Mapping, Sequence
from typing import Any

import cvxpy as cp
import numpy as np

from decosim.design._lmi import (
    DEFAULT_MARGIN,
    DesignResult,
    as_matrix,
    lmi_gt,
    lmi_lt,
    solve,
)
from decosim.design.model import InterconnectedModel, SubsystemModel
from decosim.errors import ConfigError

__all__ = [
    "ALGORITHMS",
    "alg_3_1",
    "alg_3_2",
    "alg_3_3",
    "alg_3_4",
    "alg_3_5",
    "alg_3_6",
    "sliding_gamma",
]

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


def _check_subsystems(subsystems: Sequence[SubsystemModel]) -> list[SubsystemModel]:
    subs = list(subsystems)
    if not subs:
        raise ConfigError("at least one subsystem is needed")
    for s in subs:
        if not isinstance(s, SubsystemModel):
            raise ConfigError(f"expected SubsystemModel objects, got {type(s).__name__}")
    return subs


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
    bmat: Callable[[list[list[Any]]], Any] = cp.bmat,
) -> cp.Expression:
    """Eq. 3-38 (and 3-46 / 3-67 with aggregate matrices, reading R3.4).

    With an empty unmatched channel (``g == 0``) the middle row and column vanish.
    ``bmat=np.block`` evaluates the same printed layout numerically.
    """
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


def _lmi_3_39(
    N: cp.Expression, kN: cp.Expression, n: int, m: int, bmat: Callable[..., Any] = cp.bmat
) -> cp.Expression:
    """Eq. 3-39 / 3-47 / 3-68: ``[[-kN I, N^T], [N, -I]] < 0``, i.e. ``N^T N < kN I``."""
    return bmat([[-kN * np.eye(n), N.T], [N, -np.eye(m)]])


def _lmi_3_40(
    P: cp.Expression, kP: cp.Expression, n: int, bmat: Callable[..., Any] = cp.bmat
) -> cp.Expression:
    """Eq. 3-40 / 3-48 / 3-69: ``[[P, I], [I, kP I]] > 0``, i.e. ``P > I/kP`` (R3.5)."""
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


def _design_per_subsystem(
    alg: str,
    subsystems: Sequence[SubsystemModel],
    *,
    conditioned: bool,
    Y: Any,
    Gamma: Any,
    margin: float,
    solver_options: Mapping[str, Any] | None,
) -> list[DesignResult]:
    subs = _check_subsystems(subsystems)
    gam = _gammas(subs, Gamma)
    Ys = _Ys(subs, Y, "zero")
    results = []
    for s, (G, T, M), Yi in zip(subs, gam, Ys, strict=True):
        prob = _subsystem_problem(s.n, s.m, G.shape[1], conditioned, margin)
        prob.A.value = s.A
        prob.B.value = s.B
        prob.Gamma.value = G
        YtY = Yi.T @ Yi
        prob.YtY.value = 0.5 * (YtY + YtY.T)
        status, achieved, seconds = solve(
            prob.problem, algorithm=alg, subsystem=s.name, solver_options=solver_options
        )
        P = _opt_value(prob.P)
        N = _opt_value(prob.N)
        k = np.linalg.solve(P.T, N.T).T  # k = N P^-1
        eps = float(prob.eps.value)
        objective = {"eps": eps}
        if conditioned:
            objective["kN"] = float(prob.kN.value)
            objective["kP"] = float(prob.kP.value)
        info: dict[str, Any] = {
            "equations": ("3-38", "3-39", "3-40") if conditioned else ("3-38",),
            "Gamma": G,
            "Y": Yi,
            "alpha": 1.0 / np.sqrt(eps) if eps > 0 else float("inf"),
            "gain_norm": float(np.linalg.norm(k, 2)),
            "cond_P": float(np.linalg.cond(P)),
            "readings": _READINGS_PER_SUB,
        }
        if T is not None:
            info["T"], info["M"] = T, M
        if not conditioned:
            info["diverging"] = _warn_diverging(alg, f"subsystem {s.name}", k, [P], margin)
        results.append(
            DesignResult(
                algorithm=alg,
                subsystem=s.name,
                gains={"k": k},
                lyapunov={"P": P, "N": N},
                objective=objective,
                status=status,
                margin=achieved,
                solve_time=seconds,
                closed_loop_eigs=np.linalg.eigvals(s.A + s.B @ k),
                info=info,
            )
        )
    return results


def alg_3_1(
    subsystems: Sequence[SubsystemModel],
    *,
    Y: Any = None,
    Gamma: Any = None,
    margin: float = DEFAULT_MARGIN,
    solver_options: Mapping[str, Any] | None = None,
) -> list[DesignResult]:
    r"""Algorithm 3-1: per subsystem, minimise :math:`\epsilon_i` subject to Eq. 3-38.

    .. math::

        \begin{bmatrix}
        \mathcal P_i A_i^T + A_i \mathcal P_i + N_i^T B_i^T + B_i N_i + Y_i^T Y_i
            & \Gamma_i & \mathcal P_i \\
        \Gamma_i^T & -I & 0 \\
        \mathcal P_i & 0 & -\epsilon_i I
        \end{bmatrix} < 0, \qquad \mathcal P_i > 0, \qquad k_i = N_i \mathcal P_i^{-1}.

    Per reading R3.8 of thesis-readings.md this problem has no minimiser: the
    infimum ``eps = 1`` is structural and ``N_i``, ``P_i`` grow without bound.
    This function solves it anyway and returns what the solver stops at (for
    the building floors ``eps = 1.00003`` and gains of about 1e12); when the gain
    norm exceeds :data:`DIVERGING_GAIN` or ``P`` sits at the strictness margin it
    emits a ``RuntimeWarning`` and sets ``info["diverging"] = True``.  Use
    :func:`alg_3_2` for a usable gain.

    Parameters
    ----------
    subsystems : sequence of SubsystemModel
        The subsystems (``A``, ``B``, optional ``E``).
    Y : array_like or sequence of array_like, optional
        Tuning matrices ``Y_i`` (r x n); default zero (section 3.4.1).
    Gamma : array_like or sequence of array_like, optional
        Unmatched channel ``Gamma_i``; default ``[T_i M_i]`` of Eq. 3-26
        (:func:`sliding_gamma`, readings R3.3, R3.6).
    margin : float
        Strictness margin of the strict LMIs.
    solver_options : dict, optional
        Passed to ``problem.solve`` (Clarabel by default).

    Returns
    -------
    list of DesignResult
        One per subsystem; ``gains["k"]``, ``lyapunov["P"], ["N"]``,
        ``objective["eps"]``.

    Raises
    ------
    ConfigError
        Bad matrix sizes, or ``B_i`` without full column rank.
    LmiInfeasibleError
        The LMI of a subsystem is infeasible (names subsystem and block).
    """
    return _design_per_subsystem(
        "3-1",
        subsystems,
        conditioned=False,
        Y=Y,
        Gamma=Gamma,
        margin=margin,
        solver_options=solver_options,
    )


def alg_3_2(
    subsystems: Sequence[SubsystemModel],
    *,
    Y: Any = None,
    Gamma: Any = None,
    margin: float = DEFAULT_MARGIN,
    solver_options: Mapping[str, Any] | None = None,
) -> list[DesignResult]:
    r"""Algorithm 3-2: per subsystem, minimise :math:`\epsilon_i + k_{N_i} + k_{P_i}`.

    Subject to :math:`\mathcal P_i > 0`, Eq. 3-38 (see :func:`alg_3_1`) and the
    conditioning constraints

    .. math::

        \begin{bmatrix} -k_{N_i} I & N_i^T \\ N_i & -I \end{bmatrix} < 0 \quad (3\text{-}39),
        \qquad
        \begin{bmatrix} \mathcal P_i & I \\ I & k_{P_i} I \end{bmatrix} > 0 \quad (3\text{-}40),

    i.e. :math:`N_i^T N_i < k_{N_i} I` and :math:`\mathcal P_i > I / k_{P_i}`
    (reading R3.5 of thesis-readings.md); the gain is :math:`k_i = N_i \mathcal P_i^{-1}`.

    Each subsystem is an independent small LMI; the cvxpy problem is built
    once per subsystem shape with Parameters and re-solved.

    Per reading R3.7 the printed gains of section 3.4.1 are not reproducible:
    for the building floors (open-loop stable, ``B`` about 1.667e-4) the
    optimum has ``N_i`` of order 1e-6 and small ``k_i``.

    Parameters
    ----------
    subsystems : sequence of SubsystemModel
        The subsystems (``A``, ``B``, optional ``E``).
    Y : array_like or sequence of array_like, optional
        Tuning matrices ``Y_i`` (r x n); default zero, as in section 3.4.1.
    Gamma : array_like or sequence of array_like, optional
        Unmatched channel; default ``[T_i M_i]`` (Eq. 3-26, readings R3.3, R3.6).
    margin : float
        Strictness margin of the strict LMIs.
    solver_options : dict, optional
        Passed to ``problem.solve`` (Clarabel by default).

    Returns
    -------
    list of DesignResult
        One per subsystem with ``gains["k"]`` (m x n), ``lyapunov["P"], ["N"]``,
        ``objective["eps"], ["kN"], ["kP"]``, ``closed_loop_eigs`` of
        ``A_i + B_i k_i``; ``info`` holds ``Gamma``, ``T``, ``M``, ``alpha``.

    Raises
    ------
    ConfigError
        Bad matrix sizes, or ``B_i`` without full column rank.
    LmiInfeasibleError
        The LMI of a subsystem is infeasible (names subsystem and block).
    """
    return _design_per_subsystem(
        "3-2",
        subsystems,
        conditioned=True,
        Y=Y,
        Gamma=Gamma,
        margin=margin,
        solver_options=solver_options,
    )


# ---------------------------------------------------------------------------
# One-shot designs, interconnections unknown: Algorithms 3-3 and 3-4
# ---------------------------------------------------------------------------


def _block_diag(mats: Sequence[np.ndarray]) -> np.ndarray:
    rows = sum(M.shape[0] for M in mats)
    cols = sum(M.shape[1] for M in mats)
    out = np.zeros((rows, cols))
    r = c = 0
    for M in mats:
        out[r : r + M.shape[0], c : c + M.shape[1]] = M
        r += M.shape[0]
        c += M.shape[1]
    return out


def _offsets(sizes: Sequence[int]) -> np.ndarray:
    return np.concatenate([[0], np.cumsum(sizes)]).astype(int)


def _is_per_sub_sequence(value: Any, n_subs: int) -> bool:
    return (
        isinstance(value, (list, tuple))
        and len(value) == n_subs
        and all(v is None or np.ndim(v) == 2 for v in value)
    )


def _aggregate_YtY(subs: Sequence[SubsystemModel], Y: Any, default: str) -> np.ndarray:
    """``Y^T Y`` of the aggregate problem from a per-subsystem or aggregate ``Y``."""
    ntot = sum(s.n for s in subs)
    if Y is not None and len(subs) > 1 and not _is_per_sub_sequence(Y, len(subs)):
        Ym = as_matrix(Y, "Y")
        if Ym.shape[1] == ntot:  # the aggregate Y of Eq. 3-46 / 3-67
            return Ym.T @ Ym
    return _block_diag([Yi.T @ Yi for Yi in _Ys(subs, Y, default)])


def _diag_blocks_of(Q: np.ndarray, offs: np.ndarray) -> list[np.ndarray] | None:
    """The diagonal blocks of ``Q`` if ``Q`` is block diagonal, else ``None``."""
    blocks = []
    mask = np.ones_like(Q, dtype=bool)
    for a, b in itertools.pairwise(offs):
        blocks.append(Q[a:b, a:b])
        mask[a:b, a:b] = False
    if np.any(np.abs(Q[mask]) > 0):
        return None
    return blocks


def _bd_expr(blocks: Sequence[cp.Expression], rows: Sequence[int], cols: Sequence[int]) -> Any:
    """Block-diagonal cvxpy expression ``diag(blocks)`` (zeros elsewhere)."""
    k = len(blocks)
    return cp.bmat(
        [[blocks[i] if i == j else np.zeros((rows[i], cols[j])) for j in range(k)] for i in range(k)]
    )


def _solve_full(alg, subs, gam, YtY, conditioned, margin, solver_options):
    """The printed aggregate problem (Eqs. 3-46/3-47/3-48 as whole matrices)."""
    ns = [s.n for s in subs]
    ms = [s.m for s in subs]
    ntot, mtot = sum(ns), sum(ms)
    eps = cp.Variable(name="eps")
    kN = cp.Variable(name="kN") if conditioned else None
    kP = cp.Variable(name="kP") if conditioned else None
    Ps = [cp.Variable((s.n, s.n), name=f"P_{s.name}", symmetric=True) for s in subs]
    Ns = [cp.Variable((s.m, s.n), name=f"N_{s.name}") for s in subs]
    Ad = _block_diag([s.A for s in subs])
    Bd = _block_diag([s.B for s in subs])
    Gd = _block_diag([G for G, _, _ in gam])
    P = _bd_expr(Ps, ns, ns)  # P = diag(P_i)
    N = _bd_expr(Ns, ms, ns)  # N = diag(N_i), so K = N P^-1 = diag(k_i)
    cons = [
        lmi_gt(P, "P > 0", margin),
        lmi_lt(_lmi_3_38(P, N, Ad, Bd, Gd, YtY, eps, ntot, Gd.shape[1]), "Eq. 3-46", margin),
    ]
    if conditioned:
        cons.append(lmi_lt(_lmi_3_39(N, kN, ntot, mtot), "Eq. 3-47", margin))
        cons.append(lmi_gt(_lmi_3_40(P, kP, ntot), "Eq. 3-48", margin))
    objective = eps + kN + kP if conditioned else eps
    problem = cp.Problem(cp.Minimize(objective), cons)
    status, achieved, seconds = solve(problem, algorithm=alg, subsystem=None, solver_options=solver_options)
    scal = [eps, kN, kP] if conditioned else [eps]
    return (
        [_opt_value(v) for v in Ps],
        [_opt_value(v) for v in Ns],
        [float(v.value) for v in scal],
        status,
        achieved,
        seconds,
    )


def _solve_blockwise(alg, subs, gam, Qs, conditioned, margin, solver_options):
    """Per-subsystem blocks of 3-46/3-47/3-48 (cp.bmat) sharing eps, kN, kP."""
    eps = cp.Variable(name="eps")
    kN = cp.Variable(name="kN") if conditioned else None
    kP = cp.Variable(name="kP") if conditioned else None
    Ps = [cp.Variable((s.n, s.n), name=f"P_{s.name}", symmetric=True) for s in subs]
    Ns = [cp.Variable((s.m, s.n), name=f"N_{s.name}") for s in subs]
    cons: list[cp.Constraint] = []
    for s, (G, _, _), P, N, Q in zip(subs, gam, Ps, Ns, Qs, strict=True):
        tag = f" [subsystem {s.name}]"
        cons.append(lmi_lt(_lmi_3_38(P, N, s.A, s.B, G, Q, eps, s.n, G.shape[1]), "Eq. 3-46" + tag, margin))
        if conditioned:
            cons.append(lmi_lt(_lmi_3_39(N, kN, s.n, s.m), "Eq. 3-47" + tag, margin))
            cons.append(lmi_gt(_lmi_3_40(P, kP, s.n), "Eq. 3-48" + tag, margin))
        else:
            cons.append(lmi_gt(P, "P > 0" + tag, margin))
    objective = eps + kN + kP if conditioned else eps
    problem = cp.Problem(cp.Minimize(objective), cons)
    status, achieved, seconds = solve(problem, algorithm=alg, subsystem=None, solver_options=solver_options)
    scal = [eps, kN, kP] if conditioned else [eps]
    return (
        [_opt_value(v) for v in Ps],
        [_opt_value(v) for v in Ns],
        [float(v.value) for v in scal],
        status,
        achieved,
        seconds,
    )


@functools.lru_cache(maxsize=64)
def _triu(n: int) -> tuple[np.ndarray, np.ndarray]:
    return np.triu_indices(n)


def _unsvec(z: np.ndarray, n: int) -> np.ndarray:
    """Symmetric n x n matrix from its upper triangle (row-major)."""
    r, c = _triu(n)
    P = np.zeros((n, n))
    P[r, c] = z
    P[c, r] = z
    return P


def _np_bmat(rows: list[list[np.ndarray]]) -> np.ndarray:
    """Numeric ``bmat`` (2-D blocks only), a light stand-in for ``np.block``."""
    return np.vstack([np.hstack(row) for row in rows])


def _affine_map(fun: Callable[[np.ndarray], np.ndarray], nv: int, what: str):
    """Exact coefficients of the affine matrix function ``fun`` (numeric layout).

    Returns ``(F, f, k)`` with ``vec(fun(v)) = F @ v + f`` (column-major vec) and
    checks that every coefficient matrix is symmetric (the numeric counterpart of
    :func:`~decosim.design._lmi.require_symmetric`).
    """
    M0 = np.asarray(fun(np.zeros(nv)), dtype=float)
    k = M0.shape[0]
    F = np.empty((k * k, nv))
    scale = 1.0 + np.abs(M0).max()
    for col in range(nv):
        e = np.zeros(nv)
        e[col] = 1.0
        Mc = np.asarray(fun(e), dtype=float) - M0
        F[:, col] = Mc.ravel(order="F")
        if np.abs(Mc - Mc.T).max() > 1e-12 * (1.0 + np.abs(Mc).max()):
            raise ConfigError(f"LMI block {what} is not symmetric")
    if np.abs(M0 - M0.T).max() > 1e-12 * scale:
        raise ConfigError(f"LMI block {what} is not symmetric")
    return F, M0.ravel(order="F"), k


#: Target size of the grouped PSD constraints of the stacked formulation.
_GROUP_SIZE = 256


def _solve_stacked(alg, subs, gam, Qs, conditioned, margin, solver_options):
    """Fast exact form of the blockwise problem (used by ``formulation="auto"``).

    Three exact steps:

    1. Identical subsystems (same ``A, B, Gamma, Y_i^T Y_i``) have identical
       feasible sets of ``(eps, kN, kP)``; the intersection is unchanged when the
       duplicates are dropped, and the surviving block's ``P, N`` is optimal for
       each copy.  Only distinct blocks are kept.
    2. Each block (Eq. 3-46, 3-47, 3-48 of one subsystem, or ``P > 0`` for
       Alg. 3-3) is evaluated from its printed layout numerically as an exact
       affine map of ``(svec P_i, vec N_i, eps, kN, kP)`` (:func:`_affine_map`,
       which also checks symmetry).
    3. Blocks are stacked block-diagonally into a few PSD constraints of about
       :data:`_GROUP_SIZE` rows (``diag(X_j) >= margin I`` iff every ``X_j`` is);
       Clarabel's chordal decomposition splits them again.  cvxpy then compiles a
       handful of sparse affine maps instead of thousands of small expression
       trees.
    """
    import scipy.sparse as sp

    keys: dict[bytes, int] = {}
    owner: list[int] = []
    uniq: list[int] = []
    for idx, (s, (G, _, _), Q) in enumerate(zip(subs, gam, Qs, strict=True)):
        key = b"|".join(
            np.asarray(x.shape).tobytes() + np.ascontiguousarray(x).tobytes() for x in (s.A, s.B, G, Q)
        )
        if key not in keys:
            keys[key] = len(uniq)
            uniq.append(idx)
        owner.append(keys[key])

    n_s = 3 if conditioned else 1
    zoff = [0]
    for idx in uniq:
        s = subs[idx]
        zoff.append(zoff[-1] + s.n * (s.n + 1) // 2 + s.m * s.n)
    nvar = zoff[-1] + n_s
    shape_cache: dict[tuple[int, int, str], tuple[np.ndarray, np.ndarray, int]] = {}

    # (name, F, f, k, u): the block is vec^-1(F @ [z_u; scalars] + f) >= margin I
    blocks: list[tuple[str, np.ndarray, np.ndarray, int, int]] = []
    for u, idx in enumerate(uniq):
        s, (G, _, _), Q = subs[idx], gam[idx], Qs[idx]
        n, m, g = s.n, s.m, G.shape[1]
        npp = n * (n + 1) // 2
        nz = npp + m * n

        def P_of(v, n=n, npp=npp):
            return _unsvec(v[:npp], n)

        def N_of(v, n=n, m=m, npp=npp, nz=nz):
            return v[npp:nz].reshape(m, n)

        def l346(v, s=s, G=G, Q=Q, n=n, g=g, nz=nz):
            return -_lmi_3_38(P_of(v), N_of(v), s.A, s.B, G, Q, v[nz], n, g, bmat=_np_bmat)

        F, f, k = _affine_map(l346, nz + n_s, f"Eq. 3-46 [subsystem {s.name}]")
        blocks.append(("3-46", F, f, k, u))
        if conditioned:
            others = [
                ("3-47", lambda v, n=n, m=m, nz=nz: -_lmi_3_39(N_of(v), v[nz + 1], n, m, _np_bmat)),
                ("3-48", lambda v, n=n, nz=nz: _lmi_3_40(P_of(v), v[nz + 2], n, _np_bmat)),
            ]
        else:
            others = [("P > 0", P_of)]
        for name, fun in others:
            ck = (n, m, name)
            if ck not in shape_cache:  # these layouts depend on the shapes only
                shape_cache[ck] = _affine_map(fun, nz + n_s, f"Eq. {name}")
            F, f, k = shape_cache[ck]
            blocks.append((name, F, f, k, u))

    x = cp.Variable(nvar, name="svecP_vecN_scalars")
    cons: list[cp.Constraint] = []
    start = 0
    while start < len(blocks):
        stop, K = start, 0
        while stop < len(blocks) and (K == 0 or K + blocks[stop][3] <= _GROUP_SIZE):
            K += blocks[stop][3]
            stop += 1
        rows, cols, vals, frow, fval = [], [], [], [], []
        off = 0
        members: list[str] = []
        for _name, F, f, k, u in blocks[start:stop]:
            j = np.arange(k * k)
            big = (off + j // k) * K + (off + j % k)  # col-major vec position in the group
            nz_u = zoff[u + 1] - zoff[u]
            colmap = np.concatenate([np.arange(zoff[u], zoff[u + 1]), zoff[-1] + np.arange(n_s)])
            assert F.shape[1] == nz_u + n_s
            Fc = sp.coo_matrix(F)
            rows.append(big[Fc.row])
            cols.append(colmap[Fc.col])
            vals.append(Fc.data)
            frow.append(big)
            fval.append(f)
            off += k
            members.append(subs[uniq[u]].name)
        Fg = sp.csr_matrix(
            (np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))),
            shape=(K * K, nvar),
        )
        fg = np.zeros(K * K)
        fg[np.concatenate(frow)] = np.concatenate(fval)
        block = cp.reshape(Fg @ x + fg, (K, K), order="F")
        eqs = "3-46/3-47/3-48" if conditioned else "3-46, P > 0"
        first, last = members[0], members[-1]
        who = first if first == last else f"{first} .. {last}"
        cons.append(lmi_gt(block, f"Eqs. {eqs} [subsystem {who}]", margin))
        start = stop

    problem = cp.Problem(cp.Minimize(cp.sum(x[zoff[-1] :])), cons)
    status, achieved, seconds = solve(problem, algorithm=alg, subsystem=None, solver_options=solver_options)
    xv = _opt_value(x)
    Pu, Nu = [], []
    for u, idx in enumerate(uniq):
        s = subs[idx]
        npp = s.n * (s.n + 1) // 2
        v = xv[zoff[u] : zoff[u + 1]]
        Pu.append(_unsvec(v[:npp], s.n))
        Nu.append(v[npp:].reshape(s.m, s.n))
    return (
        [Pu[o] for o in owner],
        [Nu[o] for o in owner],
        [float(v) for v in xv[zoff[-1] :]],
        status,
        achieved,
        seconds,
        len(uniq),
    )


def _one_shot_unknown(
    alg: str,
    subsystems: Sequence[SubsystemModel],
    *,
    conditioned: bool,
    Y: Any,
    Gamma: Any,
    margin: float,
    solver_options: Mapping[str, Any] | None,
    formulation: str,
) -> list[DesignResult]:
    subs = _check_subsystems(subsystems)
    if formulation not in ("auto", "stacked", "blockwise", "full"):
        raise ConfigError(
            f"formulation must be 'auto', 'stacked', 'blockwise' or 'full', got {formulation!r}"
        )
    gam = _gammas(subs, Gamma)
    ns = [s.n for s in subs]
    ro = _offsets(ns)
    ntot = int(ro[-1])
    YtY = _aggregate_YtY(subs, Y, "last_state")
    if YtY.shape != (ntot, ntot):
        raise ConfigError(f"Y^T Y must be {ntot} x {ntot}, got {YtY.shape}")
    YtY = 0.5 * (YtY + YtY.T)
    Qs = _diag_blocks_of(YtY, ro)
    if formulation == "auto":
        formulation = "full" if Qs is None else "stacked"
    elif formulation != "full" and Qs is None:
        raise ConfigError(
            f"formulation={formulation!r} needs a block-diagonal Y^T Y; this Y couples "
            "subsystems, use formulation='full'"
        )
    t0 = time.perf_counter()
    n_distinct = len(subs)
    if formulation == "full":
        out = _solve_full(alg, subs, gam, YtY, conditioned, margin, solver_options)
    elif formulation == "blockwise":
        out = _solve_blockwise(alg, subs, gam, Qs, conditioned, margin, solver_options)
    else:
        *out, n_distinct = _solve_stacked(alg, subs, gam, Qs, conditioned, margin, solver_options)
    Pv, Nv, scal, status, achieved, seconds = out
    total = time.perf_counter() - t0
    obj = {"eps": scal[0]}
    if conditioned:
        obj["kN"], obj["kP"] = scal[1], scal[2]
    ks = [np.linalg.solve(P.T, N.T).T for P, N in zip(Pv, Nv, strict=True)]  # k_i = N_i P_i^-1
    K = _block_diag(ks)
    Ad = _block_diag([s.A for s in subs])
    Bd = _block_diag([s.B for s in subs])
    eig_full = np.linalg.eigvals(Ad + Bd @ K)
    diverging = False if conditioned else _warn_diverging(alg, "one-shot design", K, Pv, margin)
    eqs = ("3-46", "3-47", "3-48") if conditioned else ("3-46",)
    results = []
    for i, s in enumerate(subs):
        k = ks[i]
        results.append(
            DesignResult(
                algorithm=alg,
                subsystem=s.name,
                gains={"k": k},
                lyapunov={"P": Pv[i], "N": Nv[i]},
                objective=dict(obj),
                status=status,
                margin=achieved,
                solve_time=total,
                closed_loop_eigs=np.linalg.eigvals(s.A + s.B @ k),
                info={
                    "equations": eqs,
                    "one_shot": True,
                    "formulation": formulation,
                    "distinct_blocks": n_distinct,
                    "solver_seconds": seconds,
                    "K": K,
                    "closed_loop_eigs_full": eig_full,
                    "Gamma": gam[i][0],
                    "YtY": YtY[ro[i] : ro[i + 1], ro[i] : ro[i + 1]],
                    "alpha": 1.0 / np.sqrt(obj["eps"]) if obj["eps"] > 0 else float("inf"),
                    "diverging": diverging,
                    "readings": _READINGS_ONE_SHOT,
                },
            )
        )
    return results


_ONE_SHOT_PARAMS_DOC = """
    Parameters
    ----------
    subsystems : sequence of SubsystemModel
        The subsystems (``A``, ``B``, optional ``E``); ``A_d = diag(A_i)``,
        ``B_d = diag(B_i)``, ``Gamma_d = diag(Gamma_i)`` (Eq. 3-43).
    Y : array_like or sequence of array_like, optional
        Tuning matrix: one ``Y_i`` per subsystem, one matrix used for every
        subsystem, or the aggregate ``Y`` (r x sum n_i).  Default: the choice of
        section 3.4.3, ``Y = diag([0 ... 0 1])`` (each row picks the last state,
        the floor velocity, of one subsystem).
    Gamma : array_like or sequence of array_like, optional
        Unmatched channels ``Gamma_i``; default ``[T_i M_i]`` (Eq. 3-41,
        readings R3.3, R3.6).
    formulation : {"auto", "stacked", "blockwise", "full"}
        All four solve the same problem exactly.  ``"full"`` assembles the printed
        aggregate matrices of Eqs. 3-46/3-47/3-48 (slow: about 9 s at N = 100);
        ``"blockwise"`` states them as their per-subsystem diagonal blocks with
        cp.bmat, sharing the scalars ``eps, kN, kP`` (needs a block-diagonal
        ``Y^T Y``); ``"stacked"`` is the fast form of the blockwise problem
        (identical subsystems merged, blocks turned into exact sparse affine maps
        and grouped, see :func:`_solve_stacked`; well under 1 s at N = 100);
        ``"auto"`` (default) uses ``"stacked"`` whenever it is exact, else ``"full"``.
    margin : float
        Strictness margin of the strict LMIs.
    solver_options : dict, optional
        Passed to ``problem.solve`` (Clarabel by default).

    Returns
    -------
    list of DesignResult
        One per subsystem, sharing ``objective``, ``status``, ``solve_time``;
        ``gains["k"]`` is the subsystem's diagonal block of ``K``, and
        ``info["K"]`` the aggregate block-diagonal ``K``; ``info
        ["closed_loop_eigs_full"]`` the eigenvalues of ``A_d + B_d K``;
        ``info["formulation"]`` and ``info["distinct_blocks"]`` say how it was
        solved.  Subsystems whose block does not bind the shared scalars have
        non-unique optimal gains (any feasible ``P_i, N_i`` is optimal).

    Raises
    ------
    ConfigError
        Bad matrix sizes, ``B_i`` without full column rank, or a ``Y`` that
        couples subsystems with ``formulation="stacked"``/``"blockwise"``.
    LmiInfeasibleError
        The one-shot LMI is infeasible (the message names the blocks).
"""


def alg_3_3(
    subsystems: Sequence[SubsystemModel],
    *,
    Y: Any = None,
    Gamma: Any = None,
    formulation: str = "auto",
    margin: float = DEFAULT_MARGIN,
    solver_options: Mapping[str, Any] | None = None,
) -> list[DesignResult]:
    r"""Algorithm 3-3: one shot, minimise :math:`\epsilon` subject to Eq. 3-46.

    .. math::

        \begin{bmatrix}
        \mathcal P A_d^T + A_d \mathcal P + N^T B_d^T + B_d N + Y^T Y & \Gamma_d & \mathcal P \\
        \Gamma_d^T & -I & 0 \\
        \mathcal P & 0 & -\epsilon I
        \end{bmatrix} < 0, \qquad \mathcal P = \mathrm{diag}(\mathcal P_i) > 0,
        \qquad K = N \mathcal P^{-1},

    with the (2,2) block ``-I`` (reading R3.4 of thesis-readings.md; printed 0)
    and ``P``, ``N`` block diagonal so ``K`` is decentralised (Figure 3-3).
    As for :func:`alg_3_1`, minimising ``eps`` alone has no minimiser (reading
    R3.8): the result is returned with a ``RuntimeWarning`` and
    ``info["diverging"] = True`` when the gains blow up (or
    :class:`LmiInfeasibleError` if the solver stops inaccurately).
    """
    return _one_shot_unknown(
        "3-3",
        subsystems,
        conditioned=False,
        Y=Y,
        Gamma=Gamma,
        margin=margin,
        solver_options=solver_options,
        formulation=formulation,
    )


def alg_3_4(
    subsystems: Sequence[SubsystemModel],
    *,
    Y: Any = None,
    Gamma: Any = None,
    formulation: str = "auto",
    margin: float = DEFAULT_MARGIN,
    solver_options: Mapping[str, Any] | None = None,
) -> list[DesignResult]:
    r"""Algorithm 3-4: one shot, minimise :math:`\epsilon + k_N + k_P`.

    Subject to ``P > 0``, Eq. 3-46 (see :func:`alg_3_3`; (2,2) block ``-I``
    per reading R3.4) and the conditioning constraints

    .. math::

        \begin{bmatrix} -k_N I & N^T \\ N & -I \end{bmatrix} < 0 \quad (3\text{-}47),
        \qquad
        \begin{bmatrix} \mathcal P & I \\ I & k_P I \end{bmatrix} > 0 \quad (3\text{-}48),

    (``P > I/kP``, reading R3.5), with ``P = diag(P_i)`` and ``N = diag(N_i)`` so
    that ``K = N P^-1 = diag(k_i)`` is decentralised.

    Because every aggregate matrix is block diagonal, the problem is stated
    as N small LMIs per subsystem that share only the scalar variables
    ``eps``, ``kN``, ``kP`` (exactly equivalent; solver notes of
    thesis-readings.md).  The printed gain of section 3.4.3 is not reproducible
    (reading R3.7).
    """
    return _one_shot_unknown(
        "3-4",
        subsystems,
        conditioned=True,
        Y=Y,
        Gamma=Gamma,
        margin=margin,
        solver_options=solver_options,
        formulation=formulation,
    )


# ---------------------------------------------------------------------------
# One-shot designs, interconnections known: Algorithms 3-5 and 3-6
# ---------------------------------------------------------------------------


def _one_shot_known(
    alg: str,
    model: InterconnectedModel,
    *,
    conditioned: bool,
    Y: Any,
    structure: str,
    margin: float,
    solver_options: Mapping[str, Any] | None,
) -> list[DesignResult]:
    if not isinstance(model, InterconnectedModel):
        raise ConfigError(
            f"Algorithm {alg} needs an InterconnectedModel (known interconnections), "
            f"got {type(model).__name__}"
        )
    if structure not in ("overlapping", "decentralized"):
        raise ConfigError(f"structure must be 'overlapping' or 'decentralized', got {structure!r}")
    subs = _check_subsystems(model.subsystems)
    for s in subs:
        _pinv_checked(s.B, f"subsystem {s.name}")
    ns = [s.n for s in subs]
    ms = [s.m for s in subs]
    ro, co = _offsets(ns), _offsets(ms)
    ntot, mtot = int(ro[-1]), int(co[-1])
    A = model.full_A()  # Eq. 3-64: A_d + L
    B = model.full_B()  # B_d + V
    Ms = [sliding_gamma(s)[2] for s in subs]
    Md = _block_diag(Ms)  # Eq. 3-63, M_i = (I - B_i B_i^+) E_i (zero per R3.6)
    g = Md.shape[1]
    # Default Y = 0 as in section 3.4.4.
    YtY = np.zeros((ntot, ntot)) if Y is None else _aggregate_YtY(subs, Y, "zero")
    if YtY.shape != (ntot, ntot):
        raise ConfigError(f"Y^T Y must be {ntot} x {ntot}, got {YtY.shape}")

    eps = cp.Variable(name="eps")
    if structure == "overlapping":
        P = cp.Variable((ntot, ntot), name="P", symmetric=True)
        N = cp.Variable((mtot, ntot), name="N")
    else:
        Ps = [cp.Variable((n, n), name=f"P_{s.name}", symmetric=True) for s, n in zip(subs, ns, strict=True)]
        Ns = [cp.Variable((m, n), name=f"N_{s.name}") for s, m, n in zip(subs, ms, ns, strict=True)]
        k = len(subs)
        P = cp.bmat([[Ps[i] if i == j else np.zeros((ns[i], ns[j])) for j in range(k)] for i in range(k)])
        N = cp.bmat([[Ns[i] if i == j else np.zeros((ms[i], ns[j])) for j in range(k)] for i in range(k)])
    cons = [
        lmi_gt(P, "P > 0", margin),
        lmi_lt(_lmi_3_38(P, N, A, B, Md, YtY, eps, ntot, g), "Eq. 3-67", margin),
    ]
    objective = eps
    kN = kP = None
    if conditioned:
        kN = cp.Variable(name="kN")
        kP = cp.Variable(name="kP")
        cons += [
            lmi_lt(_lmi_3_39(N, kN, ntot, mtot), "Eq. 3-68", margin),
            lmi_gt(_lmi_3_40(P, kP, ntot), "Eq. 3-69", margin),
        ]
        objective = eps + kN + kP
    problem = cp.Problem(cp.Minimize(objective), cons)
    status, achieved, seconds = solve(problem, algorithm=alg, subsystem=None, solver_options=solver_options)
    Pv, Nv = _opt_value(P), _opt_value(N)
    K = np.linalg.solve(Pv.T, Nv.T).T  # K = N P^-1
    if structure == "decentralized":
        mask = _block_diag([np.ones((m, n)) for m, n in zip(ms, ns, strict=True)])
        K = K * mask  # exact zeros off the diagonal blocks (they are ~1e-16 anyway)
    obj = {"eps": float(eps.value)}
    if conditioned:
        obj["kN"] = float(kN.value)
        obj["kP"] = float(kP.value)
    eig_full = np.linalg.eigvals(A + B @ K)
    diverging = False if conditioned else _warn_diverging(alg, "one-shot design", K, [Pv], margin)
    eqs = ("3-67", "3-68", "3-69") if conditioned else ("3-67",)
    results = []
    for i, s in enumerate(subs):
        rows, cols = slice(co[i], co[i + 1]), slice(ro[i], ro[i + 1])
        k_i = K[rows, cols]
        results.append(
            DesignResult(
                algorithm=alg,
                subsystem=s.name,
                gains={"k": k_i},
                lyapunov={"P": Pv, "N": Nv},
                objective=dict(obj),
                status=status,
                margin=achieved,
                solve_time=seconds,
                closed_loop_eigs=np.linalg.eigvals(s.A + s.B @ k_i),
                info={
                    "equations": eqs,
                    "one_shot": True,
                    "structure": structure,
                    "K": K,
                    "K_row": K[rows, :],
                    "closed_loop_eigs_full": eig_full,
                    "M": Ms[i],
                    "alpha": 1.0 / np.sqrt(obj["eps"]) if obj["eps"] > 0 else float("inf"),
                    "diverging": diverging,
                    "readings": _READINGS_ONE_SHOT,
                },
            )
        )
    return results


_KNOWN_PARAMS_DOC = """
    Parameters
    ----------
    model : InterconnectedModel
        Subsystems with their known couplings: ``A = A_d + L`` (``model.L``) and
        ``B = B_d + V`` (``model.Bc``), Eq. 3-63/3-64; ``M_d = diag(M_i)`` with
        ``M_i = (I - B_i B_i^+) E_i``.
    Y : array_like or sequence of array_like, optional
        Tuning matrix (aggregate r x sum n_i, or per subsystem); default zero,
        as in section 3.4.4.
    structure : {"overlapping", "decentralized"}
        ``"overlapping"`` (default, section 3.4.4): full symmetric ``P`` and full
        ``N``, so ``K = N P^-1`` is a full matrix -- the "de-centralized
        overlapping" gain: row block i of ``K`` feeds back the states of the
        subsystems coupled to i.  ``"decentralized"``: ``P = diag(P_i)``,
        ``N = diag(N_i)``, so ``K = diag(k_i)`` (section 3.3.2.2: "the reason
        for choosing P as a diagonal matrix is to obtain the de-centralized
        control").  A full ``P`` with a block-diagonal ``K`` is not an LMI.
    margin : float
        Strictness margin of the strict LMIs.
    solver_options : dict, optional
        Passed to ``problem.solve`` (Clarabel by default).

    Returns
    -------
    list of DesignResult
        One per subsystem, sharing ``objective`` and ``lyapunov`` (the aggregate
        ``P``, ``N``).  ``gains["k"]`` is the diagonal block ``K_ii`` (the local
        feedback; ``closed_loop_eigs`` are those of ``A_i + B_i K_ii``),
        ``info["K_row"]`` the whole row block of subsystem i, ``info["K"]`` the
        aggregate gain and ``info["closed_loop_eigs_full"]`` the eigenvalues of
        ``A + B K`` with the known couplings.

    Raises
    ------
    ConfigError
        Not an InterconnectedModel, bad sizes, ``B_i`` without full column rank.
    LmiInfeasibleError
        The LMI is infeasible (the message names the blocks).
"""


def alg_3_5(
    model: InterconnectedModel,
    *,
    Y: Any = None,
    structure: str = "overlapping",
    margin: float = DEFAULT_MARGIN,
    solver_options: Mapping[str, Any] | None = None,
) -> list[DesignResult]:
    r"""Algorithm 3-5: known interconnections, minimise :math:`\epsilon` s.t. Eq. 3-67.

    .. math::

        \begin{bmatrix}
        \mathcal P \mathcal A^T + \mathcal A \mathcal P + N^T \mathfrak B^T + \mathfrak B N
            + Y^T Y & M_d & \mathcal P \\
        M_d^T & -I & 0 \\
        \mathcal P & 0 & -\epsilon I
        \end{bmatrix} < 0, \qquad \mathcal P > 0, \qquad K = N \mathcal P^{-1},

    with the (2,2) block ``-I`` (reading R3.4; printed 0).  With ``E_i``
    parallel to ``B_i`` (the building), ``M_d = 0`` (reading R3.6) and the
    middle row/column is a decoupled ``-I``.  Minimising ``eps`` alone has no
    minimiser (reading R3.8): with ``M_d = 0`` the infimum ``eps = 0`` is
    approached by ``P -> 0`` (for the building Clarabel stops with ``P`` at the
    strictness margin and gains of order 1e6-1e7).  Such a result is returned with
    ``info["diverging"] = True`` and a ``RuntimeWarning``; if the solver stops
    inaccurately, :class:`LmiInfeasibleError` is raised.  See :func:`alg_3_6`.
    """
    return _one_shot_known(
        "3-5",
        model,
        conditioned=False,
        Y=Y,
        structure=structure,
        margin=margin,
        solver_options=solver_options,
    )


def alg_3_6(
    model: InterconnectedModel,
    *,
    Y: Any = None,
    structure: str = "overlapping",
    margin: float = DEFAULT_MARGIN,
    solver_options: Mapping[str, Any] | None = None,
) -> list[DesignResult]:
    r"""Algorithm 3-6: known interconnections, minimise :math:`\epsilon + k_N + k_P`.

    Subject to ``P > 0``, Eq. 3-67 (see :func:`alg_3_5`, reading R3.4) and

    .. math::

        \begin{bmatrix} -k_N I & N^T \\ N & -I \end{bmatrix} < 0 \quad (3\text{-}68),
        \qquad
        \begin{bmatrix} \mathcal P & I \\ I & k_P I \end{bmatrix} > 0 \quad (3\text{-}69)

    (``P > I/kP``, reading R3.5).  The printed overlapping gain of section 3.4.4
    is not reproducible (reading R3.7): for the building the optimum has gains of
    order 1e-4 and ``A + B K`` keeps the open-loop spectrum (max Re -0.338).

    With ``structure="decentralized"`` the building problem is numerically
    intractable: the uncoupled-gain loop ``A`` (``K = 0``) admits no
    block-diagonal Lyapunov matrix (that LMI is infeasible), so ``N`` must be of
    order 1e7 against ``B = 1.667e-4`` and Clarabel stops inaccurately; the
    result violates the strict LMIs and :class:`LmiInfeasibleError` is raised.
    """
    return _one_shot_known(
        "3-6",
        model,
        conditioned=True,
        Y=Y,
        structure=structure,
        margin=margin,
        solver_options=solver_options,
    )


for _f in (alg_3_3, alg_3_4):
    _f.__doc__ = (_f.__doc__ or "") + _ONE_SHOT_PARAMS_DOC
for _f in (alg_3_5, alg_3_6):
    _f.__doc__ = (_f.__doc__ or "") + _KNOWN_PARAMS_DOC

ALGORITHMS: dict[str, Callable[..., list[DesignResult]]] = {
    "3-1": alg_3_1,
    "3-2": alg_3_2,
    "3-3": alg_3_3,
    "3-4": alg_3_4,
    "3-5": alg_3_5,
    "3-6": alg_3_6,
}
