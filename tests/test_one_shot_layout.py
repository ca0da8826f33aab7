"""The batched Eq. 3-46 blocks of the stacked one-shot problem against the printed layout.

The reference is the printed matrix of Eq. 3-38/3-46 (``_lmi_3_38`` with a numeric
``bmat``) turned into an affine map one basis vector at a time, and evaluated
directly at random points.
"""

from __future__ import annotations

import numpy as np
import pytest

from decosim.design._sf_common import _lmi_3_38, sliding_gamma
from decosim.design.model import SubsystemModel
from decosim.design.one_shot import _affine_3_46, _affine_blocks, _affine_map, _np_bmat, _unsvec
from decosim.design.state_feedback import alg_3_4
from decosim.errors import ConfigError


def _random_sub(rng: np.random.Generator, name: str, n: int, m: int, q: int) -> SubsystemModel:
    E = rng.standard_normal((n, q)) if q else None
    return SubsystemModel(name, rng.standard_normal((n, n)), rng.standard_normal((n, m)), E=E)


def _cases(rng: np.random.Generator):
    """Subsystems of three shapes: (n, m, g) = (2, 1, 0), (2, 1, 3), (3, 2, 5)."""
    subs, gam, Qs = [], [], []
    for i, (n, m, q) in enumerate([(2, 1, 0), (2, 1, 1), (3, 2, 2), (2, 1, 0), (3, 2, 2), (2, 1, 1)]):
        s = _random_sub(rng, f"s{i}", n, m, q)
        G = np.zeros((n, 0)) if i % 3 == 0 else sliding_gamma(s)[0]
        Y = rng.standard_normal((1, n))
        subs.append(s)
        gam.append((G, None, None))
        Qs.append(Y.T @ Y)
    return subs, gam, Qs


def _printed_map(s: SubsystemModel, G: np.ndarray, Q: np.ndarray, n_s: int):
    n, m, g = s.n, s.m, G.shape[1]
    npp = n * (n + 1) // 2
    nz = npp + m * n

    def l346(v):
        P, N = _unsvec(v[:npp], n), v[npp:nz].reshape(m, n)
        return -_lmi_3_38(P, N, s.A, s.B, G, Q, v[nz], n, g, bmat=_np_bmat)

    return _affine_map(l346, nz + n_s, s.name), l346, nz + n_s


@pytest.mark.parametrize("conditioned", [True, False])
def test_batched_3_46_equals_the_printed_layout(conditioned):
    rng = np.random.default_rng(7)
    subs, gam, Qs = _cases(rng)
    n_s = 3 if conditioned else 1
    uniq = list(range(len(subs)))
    blocks = _affine_blocks(subs, gam, Qs, uniq, conditioned, n_s)
    got = [b for b in blocks if b[0] == "3-46"]
    assert [b[4] for b in got] == uniq  # one per subsystem, in order
    assert [b[0] for b in blocks[: 3 if conditioned else 2]] == (
        ["3-46", "3-47", "3-48"] if conditioned else ["3-46", "P > 0"]
    )
    for (_, F, f, k, _), s, (G, _, _), Q in zip(got, subs, gam, Qs, strict=True):
        (F_ref, f_ref, k_ref), l346, nv = _printed_map(s, G, Q, n_s)
        assert k == k_ref == 2 * s.n + G.shape[1]
        assert F.shape == F_ref.shape and f.shape == f_ref.shape
        np.testing.assert_allclose(F, F_ref, rtol=0, atol=1e-14 * (1 + np.abs(F_ref).max()))
        np.testing.assert_allclose(f, f_ref, rtol=0, atol=1e-14 * (1 + np.abs(f_ref).max()))
        for _ in range(3):  # and the map reproduces the printed matrix at random points
            v = rng.standard_normal(nv)
            M = (F @ v + f).reshape(k, k, order="F")
            np.testing.assert_allclose(M, l346(v), rtol=0, atol=1e-12 * (1 + np.abs(M).max()))


def test_batched_3_46_names_a_subsystem_with_an_asymmetric_block():
    rng = np.random.default_rng(3)
    subs, gam, Qs = _cases(rng)
    Qs[4] = Qs[4] + np.triu(np.ones((3, 3)), 1)  # not symmetric
    same = [2, 4]  # the (3, 2, 5) subsystems
    with pytest.raises(ConfigError, match=r"Eq\. 3-46 \[subsystem s4\] is not symmetric"):
        _affine_3_46(same, subs, gam, Qs, 3, 2, 5, 3)


def test_stacked_design_uses_each_subsystems_Y():
    """Per-subsystem ``Y_i`` give the blocks ``Y_i^T Y_i``; the default picks the last state (3.4.3)."""
    rng = np.random.default_rng(11)
    shapes = [(2, 1), (3, 2), (2, 1)]
    A = [-2 * np.eye(n) + 0.3 * rng.standard_normal((n, n)) for n, _ in shapes]
    subs = [SubsystemModel(f"s{i}", A[i], rng.standard_normal((n, m))) for i, (n, m) in enumerate(shapes)]
    Ys = [rng.standard_normal((2, s.n)) for s in subs]
    res = alg_3_4(subs, Y=Ys)
    assert res[0].info["formulation"] == "stacked"
    for r, Yi in zip(res, Ys, strict=True):
        np.testing.assert_allclose(r.info["YtY"], Yi.T @ Yi, rtol=0, atol=1e-15)
    for r, s in zip(alg_3_4(subs), subs, strict=True):
        last = np.zeros((s.n, s.n))
        last[-1, -1] = 1.0
        np.testing.assert_array_equal(r.info["YtY"], last)
