"""Many small LMIs sharing a few scalars, handed to Clarabel without cvxpy.

The one-shot designs of chapter 3 at scale are N small affine matrix
inequalities ``M_b(x) = vec^-1(F_b x_b + f_b) >= margin I`` over disjoint
per-subsystem variables plus a few shared scalars. cvxpy compiles such a
problem in seconds at N = 1000 and Clarabel then spends as long again
decomposing the grouped blocks. Here each block is its own PSD triangle cone
(``A x + s = b``, ``s`` the scaled upper triangle of ``M_b(x) - margin I`` in
Clarabel's column order, off-diagonals times sqrt 2), assembled in one sparse
matrix, so building the problem costs a few numpy operations per block.
"""

from __future__ import annotations

import functools
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import scipy.sparse as sp

from decosim.errors import ConfigError

__all__ = ["AffineBlock", "ConicSolution", "block_margins", "solve_blocks"]

#: Clarabel's status names -> cvxpy's (the statuses every other design reports).
_STATUS = {
    "Solved": "optimal",
    "AlmostSolved": "optimal_inaccurate",
    "PrimalInfeasible": "infeasible",
    "AlmostPrimalInfeasible": "infeasible_inaccurate",
    "DualInfeasible": "unbounded",
    "AlmostDualInfeasible": "unbounded_inaccurate",
}


@dataclass(frozen=True)
class AffineBlock:
    """One LMI ``vec^-1(F x[cols] + f) >= margin I`` (column-major ``vec``, ``k x k``)."""

    name: str
    F: np.ndarray
    f: np.ndarray
    k: int
    cols: np.ndarray


@dataclass(frozen=True)
class ConicSolution:
    """What :func:`solve_blocks` found: cvxpy-style ``status``, ``x``, the achieved margin."""

    status: str
    x: np.ndarray | None
    margin: float
    worst: str
    seconds: float


@functools.lru_cache(maxsize=64)
def _svec_rows(k: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Column-major ``vec`` positions of ``(i, j)`` and ``(j, i)``, and the scale, per svec entry."""
    i, j = np.triu_indices(k)  # row-major upper triangle ...
    order = np.lexsort((i, j))  # ... re-ordered column by column, as Clarabel stores it
    i, j = i[order], j[order]
    scale = np.where(i == j, 1.0, np.sqrt(2.0))
    return i + j * k, j + i * k, scale


def _settings(options: Mapping[str, Any]) -> Any:
    """Clarabel settings from the design's solver options (``solver`` names Clarabel)."""
    import clarabel

    settings = clarabel.DefaultSettings()
    settings.verbose = False
    for key, value in options.items():
        if key == "solver":
            if str(value).upper() != "CLARABEL":
                raise ConfigError(f"solver_options solver = {value!r}: this formulation solves with Clarabel")
            continue
        if not hasattr(settings, key):
            raise ConfigError(f"solver_options {key!r}: not a Clarabel setting")
        setattr(settings, key, value)
    return settings


def _assemble(blocks: Sequence[AffineBlock], margin: float) -> tuple[Any, np.ndarray, list[int]]:
    """Clarabel's ``A`` (csc) and ``b`` of every block, and the cone sizes.

    Block ``j`` owns rows ``r_j ... r_j + k_j (k_j + 1) / 2`` (in the order given);
    blocks of the same size and variable count are scaled all at once.
    """
    sizes = [blk.k for blk in blocks]
    r0 = np.concatenate([[0], np.cumsum([k * (k + 1) // 2 for k in sizes])])
    groups: dict[tuple[int, int], list[int]] = {}
    for j, blk in enumerate(blocks):
        groups.setdefault((blk.k, blk.cols.size), []).append(j)
    rows, cols, vals = [], [], []
    b = np.empty(int(r0[-1]))
    for (k, _), idx in groups.items():
        a, t, scale = _svec_rows(k)
        F = np.stack([blocks[j].F for j in idx])
        f = np.stack([blocks[j].f for j in idx])
        Fs = scale[:, None] * 0.5 * (F[:, a] + F[:, t])
        eye = (a % (k + 1) == 0).astype(float)  # vec(I) at the svec positions
        bi, rr, cc = np.nonzero(Fs)
        rows.append(r0[idx][bi] + rr)
        cols.append(np.stack([blocks[j].cols for j in idx])[bi, cc])
        vals.append(-Fs[bi, rr, cc])
        at = (r0[idx][:, None] + np.arange(a.size)).ravel()
        b[at] = (scale * (0.5 * (f[:, a] + f[:, t]) - margin * eye)).ravel()
    A = sp.csc_matrix((np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))))
    return A, b, sizes


def block_margins(blocks: Sequence[AffineBlock], x: np.ndarray) -> np.ndarray:
    """Smallest eigenvalue of each block at ``x`` (the strictness each block achieves)."""
    out = np.empty(len(blocks))
    by_size: dict[int, list[int]] = {}
    for b, blk in enumerate(blocks):
        by_size.setdefault(blk.k, []).append(b)
    for k, idx in by_size.items():
        M = np.stack([(blocks[b].F @ x[blocks[b].cols] + blocks[b].f).reshape(k, k, order="F") for b in idx])
        out[idx] = np.linalg.eigvalsh(0.5 * (M + M.transpose(0, 2, 1)))[:, 0]
    return out


def solve_blocks(
    blocks: Sequence[AffineBlock], cost: np.ndarray, margin: float, options: Mapping[str, Any]
) -> ConicSolution:
    """Minimise ``cost @ x`` subject to every block ``>= margin I``.

    Parameters
    ----------
    blocks : sequence of AffineBlock
        The LMIs; ``cols`` index ``x``.
    cost : ndarray
        The linear objective (its length is the number of variables).
    margin : float
        Strictness margin of every block.
    options : mapping
        Clarabel settings (:data:`decosim.design._lmi.SOLVER_OPTIONS` and the
        caller's ``solver_options``).
    """
    import clarabel

    t0 = time.perf_counter()
    settings = _settings(options)
    A, b, sizes = _assemble(blocks, margin)
    nvar = cost.size
    A.resize((A.shape[0], nvar))
    P = sp.csc_matrix((nvar, nvar))
    cones = [clarabel.PSDTriangleConeT(k) for k in sizes]
    sol = clarabel.DefaultSolver(P, np.asarray(cost, float), A, b, cones, settings).solve()
    seconds = time.perf_counter() - t0
    status = _STATUS.get(str(sol.status), str(sol.status))
    if status not in ("optimal", "optimal_inaccurate"):
        return ConicSolution(status, None, float("nan"), "", seconds)
    x = np.asarray(sol.x, float)
    margins = block_margins(blocks, x)
    worst = int(np.argmin(margins))
    return ConicSolution(status, x, float(margins[worst]), blocks[worst].name, seconds)
