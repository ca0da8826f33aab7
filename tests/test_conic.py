"""The conic form of many small LMIs (decosim.design._conic) against its definition.

Clarabel's PSD triangle cone holds the upper triangle of a symmetric matrix column
by column, off-diagonal entries times sqrt 2; ``A x + s = b`` puts ``s`` at the
slack ``vec^-1(F x + f) - margin I`` of every block, in the order the blocks come.
"""

from __future__ import annotations

import numpy as np

from decosim.design._conic import AffineBlock, _assemble


def _svec(M: np.ndarray) -> np.ndarray:
    k = M.shape[0]
    return np.array([M[i, j] * (1.0 if i == j else np.sqrt(2.0)) for j in range(k) for i in range(j + 1)])


def _random_block(rng: np.random.Generator, k: int, cols: np.ndarray) -> AffineBlock:
    F = np.empty((k * k, cols.size))
    for c in range(cols.size):  # symmetric coefficient matrices, some entries exactly zero
        S = rng.standard_normal((k, k)) * (rng.random((k, k)) < 0.6)
        F[:, c] = (S + S.T).ravel(order="F")
    S = rng.standard_normal((k, k))
    return AffineBlock(f"block {k}", F, (S + S.T).ravel(order="F"), k, cols)


def test_assemble_puts_each_blocks_scaled_triangle_in_order():
    rng = np.random.default_rng(5)
    nvar, margin = 12, 1e-3
    shapes = [(3, 4), (2, 3), (3, 4), (4, 5), (2, 3), (3, 2)]  # (k, number of variables), mixed
    blocks = [_random_block(rng, k, rng.choice(nvar, size=nv, replace=False)) for k, nv in shapes]
    A, b, sizes = _assemble(blocks, margin)
    assert sizes == [k for k, _ in shapes]
    assert b.size == sum(k * (k + 1) // 2 for k in sizes)
    A.resize((b.size, nvar))
    for _ in range(3):
        x = rng.standard_normal(nvar)
        slack = [(blk.F @ x[blk.cols] + blk.f).reshape(blk.k, blk.k, order="F") for blk in blocks]
        expected = np.concatenate([_svec(M - margin * np.eye(M.shape[0])) for M in slack])
        np.testing.assert_allclose(b - A @ x, expected, rtol=0, atol=1e-12)
