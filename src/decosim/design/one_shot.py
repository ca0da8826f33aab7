"""Chapter 3, one shot with unknown interconnections: Algorithms 3-3 and 3-4 (Eqs. 3-41 … 3-48).

The block-diagonal aggregate LMI 3-46 (reading R3.4: its (2,2) block is -I) is solved
exactly as N small blocks sharing eps, kN, kP (the solver notes of docs/readings.md).
"""

from __future__ import annotations

import functools
import itertools
import time
from collections.abc import Callable, Mapping, Sequence
from typing import Any

import numpy as np

from decosim.design._blocks import aggregate_YtY, block_diag, diagonal_YtY, offsets
from decosim.design._conic import AffineBlock, solve_blocks
from decosim.design._lmi import (
    DEFAULT_MARGIN,
    SOLVER_OPTIONS,
    DesignResult,
    lmi_gt,
    lmi_lt,
    solve,
)
from decosim.design._sf_common import (
    _READINGS_ONE_SHOT,
    _gammas,
    _lmi_3_38,
    _lmi_3_38_stack,
    _lmi_3_39,
    _lmi_3_40,
    _opt_value,
    _warn_diverging,
)
from decosim.design.lazy import cvxpy as cp
from decosim.design.model import SubsystemModel
from decosim.design.model import check_subsystems as _check_subsystems
from decosim.errors import ConfigError, LmiInfeasibleError

__all__ = ["alg_3_3", "alg_3_4"]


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
    Ad = block_diag([s.A for s in subs])
    Bd = block_diag([s.B for s in subs])
    Gd = block_diag([G for G, _, _ in gam])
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


def _solve_stacked(alg, subs, gam, Qs, conditioned, margin, solver_options):
    """Fast exact form of the blockwise problem (used by ``formulation="auto"``).

    Three exact steps:

    1. Identical subsystems (same ``A, B, Gamma, Y_i^T Y_i``) have identical
       feasible sets of ``(eps, kN, kP)``; the intersection is unchanged when the
       duplicates are dropped, and the surviving block's ``P, N`` is optimal for
       each copy.  Only distinct blocks are kept.
    2. Each block (Eq. 3-46, 3-47, 3-48 of one subsystem, or ``P > 0`` for
       Alg. 3-3) is evaluated from its printed layout numerically as an exact
       affine map of ``(svec P_i, vec N_i, eps, kN, kP)``, with a symmetry
       check: the 3-46 blocks of one shape all at once (:func:`_affine_3_46`),
       the shape-only ones once per shape (:func:`_affine_map`).
    3. Every block is one PSD cone of one sparse conic problem handed to
       Clarabel directly (:func:`decosim.design._conic.solve_blocks`): no
       expression trees to compile, no chordal decomposition to undo.
    """
    owner, uniq = _distinct_blocks(subs, gam, Qs)
    n_s = 3 if conditioned else 1
    zoff = [0]
    for idx in uniq:
        s = subs[idx]
        zoff.append(zoff[-1] + s.n * (s.n + 1) // 2 + s.m * s.n)
    nvar = zoff[-1] + n_s
    scalars = zoff[-1] + np.arange(n_s)
    blocks = [
        AffineBlock(
            f"Eq. {name} [subsystem {subs[uniq[u]].name}]",
            F,
            f,
            k,
            np.concatenate([np.arange(zoff[u], zoff[u + 1]), scalars]),
        )
        for name, F, f, k, u in _affine_blocks(subs, gam, Qs, uniq, conditioned, n_s)
    ]
    cost = np.zeros(nvar)
    cost[scalars] = 1.0
    opts = {**SOLVER_OPTIONS, **(solver_options or {})}
    sol = solve_blocks(blocks, cost, margin, opts)
    if sol.x is None:
        raise LmiInfeasibleError(
            f"Algorithm {alg}, one-shot design: LMI problem is {sol.status} "
            f"(Eqs. 3-46/3-47/3-48 of {len(uniq)} distinct subsystem(s))",
            None,
            sol.status,
        )
    if sol.margin < 0:
        raise LmiInfeasibleError(
            f"Algorithm {alg}, one-shot design: solution violates strict LMI {sol.worst} "
            f"(margin {sol.margin:.3g})",
            None,
            sol.status,
        )
    xv = sol.x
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
        sol.status,
        sol.margin,
        sol.seconds,
        len(uniq),
    )


def _distinct_blocks(
    subs: Sequence[SubsystemModel], gam: Sequence[tuple], Qs: Sequence[np.ndarray]
) -> tuple[list[int], list[int]]:
    """Step 1 of :func:`_solve_stacked`: merge identical ``(A, B, Gamma, Y_i^T Y_i)``.

    Returns ``owner`` (the distinct block of each subsystem) and ``uniq`` (the
    first subsystem of each distinct block).
    """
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
    return owner, uniq


def _affine_blocks(
    subs: Sequence[SubsystemModel],
    gam: Sequence[tuple],
    Qs: Sequence[np.ndarray],
    uniq: Sequence[int],
    conditioned: bool,
    n_s: int,
) -> list[tuple[str, np.ndarray, np.ndarray, int, int]]:
    """Step 2 of :func:`_solve_stacked`: each distinct block as an exact affine map.

    Returns ``(name, F, f, k, u)``: the block is ``vec^-1(F @ [z_u; scalars] + f)
    >= margin I`` (Eq. 3-46 negated, then 3-47 negated and 3-48, or ``P > 0``).
    The 3-46 blocks come from :func:`_affine_3_46` (all blocks of one shape at
    once); the others depend on the shapes only and are evaluated once per shape.
    """
    by_shape: dict[tuple[int, int, int], list[int]] = {}
    for u, idx in enumerate(uniq):
        by_shape.setdefault((subs[idx].n, subs[idx].m, gam[idx][0].shape[1]), []).append(u)
    l346: dict[int, tuple[np.ndarray, np.ndarray, int]] = {}
    for (n, m, g), us in by_shape.items():
        F, f = _affine_3_46([uniq[u] for u in us], subs, gam, Qs, n, m, g, n_s)
        l346.update((u, (F[i], f[i], 2 * n + g)) for i, u in enumerate(us))
    shape_cache: dict[tuple[int, int, str], tuple[np.ndarray, np.ndarray, int]] = {}
    blocks: list[tuple[str, np.ndarray, np.ndarray, int, int]] = []
    for u, idx in enumerate(uniq):
        n, m = subs[idx].n, subs[idx].m
        npp = n * (n + 1) // 2
        nz = npp + m * n

        def P_of(v, n=n, npp=npp):
            return _unsvec(v[:npp], n)

        def N_of(v, n=n, m=m, npp=npp, nz=nz):
            return v[npp:nz].reshape(m, n)

        blocks.append(("3-46", *l346[u], u))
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
    return blocks


def _affine_3_46(
    idxs: Sequence[int],
    subs: Sequence[SubsystemModel],
    gam: Sequence[tuple],
    Qs: Sequence[np.ndarray],
    n: int,
    m: int,
    g: int,
    n_s: int,
) -> tuple[np.ndarray, np.ndarray]:
    """The affine maps of the negated Eq. 3-46 blocks of subsystems ``idxs`` (all of shape ``n, m, g``).

    The printed layout of Eq. 3-38/3-46 (:func:`~decosim.design._sf_common._lmi_3_38_stack`,
    the same layout as ``_lmi_3_38``) is evaluated once for every block and every
    point ``0, e_1, ..., e_nv`` of ``v = (svec P_i, vec N_i, eps, kN, kP)``, which
    is what :func:`_affine_map` does one block at a time.  Returns ``F``
    ``(blocks, k*k, nv)`` and ``f`` ``(blocks, k*k)`` with ``vec(-M_b(v)) = F_b v + f_b``
    (column-major ``vec``); a coefficient matrix that is not symmetric is a
    :class:`ConfigError` naming the subsystem.
    """
    npp = n * (n + 1) // 2
    nz = npp + m * n
    nv = nz + n_s
    V = np.vstack([np.zeros(nv), np.eye(nv)])  # the points 0, e_1, ..., e_nv
    r, c = _triu(n)
    Pv = np.zeros((nv + 1, n, n))
    Pv[:, r, c] = V[:, :npp]
    Pv[:, c, r] = V[:, :npp]
    Nv = V[:, npp:nz].reshape(nv + 1, m, n)

    def stack(mats: Sequence[np.ndarray]) -> np.ndarray:
        return np.stack(mats)[:, None]  # (blocks, 1, rows, cols): broadcast over the points

    M = -_lmi_3_38_stack(
        Pv,
        Nv,
        stack([subs[i].A for i in idxs]),
        stack([subs[i].B for i in idxs]),
        stack([gam[i][0] for i in idxs]),
        stack([Qs[i] for i in idxs]),
        V[:, nz],
    )  # (blocks, nv + 1, k, k)
    M0 = M[:, 0]
    Mc = M[:, 1:] - M0[:, None]

    def asym(X: np.ndarray, scale: np.ndarray) -> np.ndarray:
        return np.abs(X - np.swapaxes(X, -1, -2)).max(axis=(-2, -1)) > 1e-12 * scale

    bad = asym(Mc, 1.0 + np.abs(Mc).max(axis=(-2, -1))).any(axis=1)
    bad |= asym(M0, 1.0 + np.abs(M0).max(axis=(-2, -1)))
    if bad.any():
        name = subs[idxs[int(np.argmax(bad))]].name
        raise ConfigError(f"LMI block Eq. 3-46 [subsystem {name}] is not symmetric")
    nb, k = len(idxs), 2 * n + g
    F = np.ascontiguousarray(np.swapaxes(np.swapaxes(Mc, -1, -2).reshape(nb, nv, k * k), 1, 2))
    return F, np.swapaxes(M0, -1, -2).reshape(nb, k * k)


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
    """Algorithms 3-3 (``conditioned=False``) and 3-4: check, solve in ``formulation``, read back."""
    subs = _check_subsystems(subsystems)
    if formulation not in ("auto", "stacked", "blockwise", "full"):
        raise ConfigError(
            f"formulation must be 'auto', 'stacked', 'blockwise' or 'full', got {formulation!r}"
        )
    gam = _gammas(subs, Gamma)
    ro = offsets([s.n for s in subs])
    YtY, Qs, formulation = _tuning_blocks(subs, Y, ro, formulation)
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
    K = block_diag(ks)
    # A_d + B_d K = diag(A_i + B_i k_i) is block diagonal: its spectrum is the union of the
    # blocks' (N small eigenvalue problems instead of one dense one of size sum n_i)
    eigs = [np.linalg.eigvals(s.A + s.B @ k) for s, k in zip(subs, ks, strict=True)]
    eig_full = np.concatenate(eigs)
    diverging = False
    if not conditioned:  # ||diag(k_i)||_2 = max_i ||k_i||_2: pass the largest block
        k_big = max(ks, key=lambda k: np.linalg.norm(k, 2) if k.size else 0.0)
        diverging = _warn_diverging(alg, "one-shot design", k_big, Pv, margin)
    shared = {
        "equations": ("3-46", "3-47", "3-48") if conditioned else ("3-46",),
        "one_shot": True,
        "formulation": formulation,
        "distinct_blocks": n_distinct,
        "solver_seconds": seconds,
        "K": K,
        "closed_loop_eigs_full": eig_full,
    }
    return [
        DesignResult(
            algorithm=alg,
            subsystem=s.name,
            gains={"k": ks[i]},
            lyapunov={"P": Pv[i], "N": Nv[i]},
            objective=dict(obj),
            status=status,
            margin=achieved,
            solve_time=total,
            closed_loop_eigs=eigs[i],
            info={
                **shared,
                "Gamma": gam[i][0],
                "YtY": YtY[ro[i] : ro[i + 1], ro[i] : ro[i + 1]] if Qs is None else Qs[i],
                "alpha": 1.0 / np.sqrt(obj["eps"]) if obj["eps"] > 0 else float("inf"),
                "diverging": diverging,
                "readings": _READINGS_ONE_SHOT,
            },
        )
        for i, s in enumerate(subs)
    ]


def _tuning_blocks(
    subs: Sequence[SubsystemModel], Y: Any, ro: np.ndarray, formulation: str
) -> tuple[np.ndarray | None, list[np.ndarray] | None, str]:
    """The aggregate ``Y^T Y``, its diagonal blocks and the formulation to use.

    The blocks are ``None`` when ``Y^T Y`` couples subsystems; ``"auto"`` is
    resolved, and a blockwise form with such a ``Y`` is a :class:`ConfigError`.
    The aggregate (dense, ``sum n_i`` square) is ``None`` when ``Y`` is given per
    subsystem and the formulation is not ``"full"``: only its blocks are needed.
    """
    ntot = int(ro[-1])
    blocks = diagonal_YtY(subs, Y, "last_state")
    if blocks is not None and formulation != "full":  # the blocks of the symmetrised aggregate
        return None, [0.5 * (Q + Q.T) for Q in blocks], "stacked" if formulation == "auto" else formulation
    YtY = aggregate_YtY(subs, Y, "last_state")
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
    return YtY, Qs, formulation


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
        each one PSD cone of a conic problem given to Clarabel directly, see
        :func:`_solve_stacked`);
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

    with the (2,2) block ``-I`` (reading R3.4 of docs/readings.md; printed 0)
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
    docs/readings.md).  The printed gain of section 3.4.3 is not reproducible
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


for _f in (alg_3_3, alg_3_4):
    _f.__doc__ = (_f.__doc__ or "") + _ONE_SHOT_PARAMS_DOC
