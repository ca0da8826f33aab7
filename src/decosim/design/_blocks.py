"""Block-diagonal aggregates shared by the chapter-3 one-shot designs of this package."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from decosim.design._lmi import as_matrix
from decosim.design._sf_common import _is_per_sub_sequence, _Ys
from decosim.design.model import SubsystemModel

__all__ = ["aggregate_YtY", "block_diag", "diagonal_YtY", "offsets"]


def block_diag(mats: Sequence[np.ndarray]) -> np.ndarray:
    """``diag(mats)`` for 2-D blocks of any shapes (zeros elsewhere)."""
    rows = sum(M.shape[0] for M in mats)
    cols = sum(M.shape[1] for M in mats)
    out = np.zeros((rows, cols))
    r = c = 0
    for M in mats:
        out[r : r + M.shape[0], c : c + M.shape[1]] = M
        r += M.shape[0]
        c += M.shape[1]
    return out


def offsets(sizes: Sequence[int]) -> np.ndarray:
    """Start of each block and the total, ``[0, s_0, s_0 + s_1, ...]``."""
    return np.concatenate([[0], np.cumsum(sizes)]).astype(int)


def diagonal_YtY(subs: Sequence[SubsystemModel], Y: Any, default: str) -> list[np.ndarray] | None:
    """The blocks ``Y_i^T Y_i`` of a per-subsystem (or default) ``Y``; ``None`` for an aggregate ``Y``."""
    ntot = sum(s.n for s in subs)
    if Y is not None and len(subs) > 1 and not _is_per_sub_sequence(Y, len(subs)):
        Ym = as_matrix(Y, "Y")
        if Ym.shape[1] == ntot:  # the aggregate Y of Eq. 3-46 / 3-67
            return None
    return [Yi.T @ Yi for Yi in _Ys(subs, Y, default)]


def aggregate_YtY(subs: Sequence[SubsystemModel], Y: Any, default: str) -> np.ndarray:
    """``Y^T Y`` of the aggregate problem from a per-subsystem or aggregate ``Y``."""
    blocks = diagonal_YtY(subs, Y, default)
    if blocks is None:
        Ym = as_matrix(Y, "Y")
        return Ym.T @ Ym
    return block_diag(blocks)
