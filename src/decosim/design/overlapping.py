"""Chapter 3, known interconnections: Algorithms 3-5 and 3-6 (Eqs. 3-62 … 3-69, overlapping P).

Reading R3.4: the (2,2) block of Eq. 3-67 is -I.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from decosim.design._blocks import aggregate_YtY, block_diag, offsets
from decosim.design._lmi import (
    DEFAULT_MARGIN,
    DesignResult,
    lmi_gt,
    lmi_lt,
    solve,
)
from decosim.design._sf_common import (
    _READINGS_ONE_SHOT,
    _lmi_3_38,
    _lmi_3_39,
    _lmi_3_40,
    _opt_value,
    _pinv_checked,
    _warn_diverging,
    sliding_gamma,
)
from decosim.design.lazy import cvxpy as cp
from decosim.design.model import InterconnectedModel, SubsystemModel
from decosim.design.model import check_subsystems as _check_subsystems
from decosim.errors import ConfigError

__all__ = ["alg_3_5", "alg_3_6"]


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
    """Algorithms 3-5 (``conditioned=False``) and 3-6: the LMI of Eqs. 3-67 … 3-69 on the coupled model."""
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
    ro, co = offsets(ns), offsets(ms)
    ntot = int(ro[-1])
    A = model.full_A()  # Eq. 3-64: A_d + L
    B = model.full_B()  # B_d + V
    Ms = [sliding_gamma(s)[2] for s in subs]
    Md = block_diag(Ms)  # Eq. 3-63, M_i = (I - B_i B_i^+) E_i (zero per R3.6)
    # Default Y = 0 as in section 3.4.4.
    YtY = np.zeros((ntot, ntot)) if Y is None else aggregate_YtY(subs, Y, "zero")
    if YtY.shape != (ntot, ntot):
        raise ConfigError(f"Y^T Y must be {ntot} x {ntot}, got {YtY.shape}")
    problem, v = _known_problem(subs, A, B, Md, YtY, structure, conditioned, margin)
    status, achieved, seconds = solve(problem, algorithm=alg, subsystem=None, solver_options=solver_options)
    Pv, Nv = _opt_value(v["P"]), _opt_value(v["N"])
    K = np.linalg.solve(Pv.T, Nv.T).T  # K = N P^-1
    if structure == "decentralized":
        mask = block_diag([np.ones((m, n)) for m, n in zip(ms, ns, strict=True)])
        K = K * mask  # exact zeros off the diagonal blocks (they are ~1e-16 anyway)
    obj = {"eps": float(v["eps"].value)}
    if conditioned:
        obj["kN"] = float(v["kN"].value)
        obj["kP"] = float(v["kP"].value)
    eig_full = np.linalg.eigvals(A + B @ K)
    diverging = False if conditioned else _warn_diverging(alg, "one-shot design", K, [Pv], margin)
    shared = {
        "equations": ("3-67", "3-68", "3-69") if conditioned else ("3-67",),
        "one_shot": True,
        "structure": structure,
        "K": K,
    }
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
                    **shared,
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


def _known_problem(
    subs: Sequence[SubsystemModel],
    A: np.ndarray,
    B: np.ndarray,
    Md: np.ndarray,
    YtY: np.ndarray,
    structure: str,
    conditioned: bool,
    margin: float,
) -> tuple[cp.Problem, dict[str, Any]]:
    """``P > 0`` and Eq. 3-67 (with 3-68/3-69 when ``conditioned``) on ``A = A_d + L``, ``B = B_d + V``.

    ``P``, ``N`` are full (``"overlapping"``) or block diagonal
    (``"decentralized"``). Returns the problem and ``P, N, eps, kN, kP``
    (``kN``, ``kP`` ``None`` unless ``conditioned``).
    """
    ns = [s.n for s in subs]
    ms = [s.m for s in subs]
    ntot, mtot = sum(ns), sum(ms)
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
        lmi_lt(_lmi_3_38(P, N, A, B, Md, YtY, eps, ntot, Md.shape[1]), "Eq. 3-67", margin),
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
    return cp.Problem(cp.Minimize(objective), cons), {"P": P, "N": N, "eps": eps, "kN": kN, "kP": kP}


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


for _f in (alg_3_5, alg_3_6):
    _f.__doc__ = (_f.__doc__ or "") + _KNOWN_PARAMS_DOC
