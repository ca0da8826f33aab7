"""Chapter 2: local LQR + two-level interaction-prediction coordinator (Eqs. 2-44 … 2-58)
on the three-floor building (Eqs. 2-59 … 2-69)."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.linalg as sla

from decosim.design.coordinator import (
    ALGORITHMS,
    alg_2,
    building_from_parameters,
    building_subsystems,
    compensation_rhs,
    hinf_state_feedback,
    riccati_finite_horizon,
    solve_compensation,
)
from decosim.design.model import SubsystemModel
from decosim.errors import ConfigError

R_BUILDING = 1e-8  # B is 1.667e-4: R = 1e-8 gives gains that matter (the thesis prints none)


@pytest.fixture(scope="module")
def building():
    return building_subsystems()


@pytest.fixture(scope="module")
def design(building):
    return alg_2(building, Q_i=1.0, R_i=R_BUILDING)


def test_printed_blocks_2_64_to_2_69(building):
    s1, s2, s3 = building.subsystems
    np.testing.assert_array_equal(s1.A, [[0, 1], [-266.7, -1.2]])
    np.testing.assert_array_equal(s2.A, [[0, 1], [-600, -2.156]])
    np.testing.assert_array_equal(s3.A, [[0, 1], [-533.3, -1.965]])
    np.testing.assert_array_equal(building.L[0, 1], [[0, 0], [300, 0.8603]])
    np.testing.assert_array_equal(building.L[1, 0], [[0, 0], [266.7, 0.7647]])
    np.testing.assert_array_equal(building.L[2, 1], [[0, 0], [300, 0.8603]])
    assert (0, 2) not in building.L and (2, 0) not in building.L
    np.testing.assert_allclose(building.Bc[1, 2], [[0], [1.667e-4]])


def test_printed_A_matches_physical_parameters(building):
    """Eq. 2-59 agrees with M, K, C of section 2.7.3 to the printed digits
    (largest deviation: (4,4) -2.156 vs -2.1617, 0.3 %; (6,2) 0 vs 0.0067)."""
    A, B = building_from_parameters()
    np.testing.assert_allclose(A, building.full_A(), rtol=3e-3, atol=7e-3)
    np.testing.assert_allclose(B, building.full_B(), rtol=3e-4)


def test_riccati_gains_satisfy_the_are(design, building):
    for r, sub in zip(design, building.subsystems, strict=True):
        K, Q, R = r.gains["K"], r.info["Q"], r.info["R"]
        res = sub.A.T @ K + K @ sub.A - K @ sub.B @ np.linalg.solve(R, sub.B.T) @ K + Q
        assert np.max(np.abs(res)) < 1e-8 * np.max(np.abs(K @ sub.A))
        np.testing.assert_allclose(K, K.T)
        assert np.all(np.linalg.eigvalsh(K) > 0)
        np.testing.assert_allclose(r.gains["K_x"], np.linalg.solve(R, sub.B.T @ K))
        # local closed loop of each floor (Eqs. 2-64 ... 2-69) is stable
        assert np.max(r.closed_loop_eigs.real) < 0
        np.testing.assert_allclose(
            np.sort_complex(r.closed_loop_eigs),
            np.sort_complex(np.linalg.eigvals(sub.A - sub.B @ r.gains["K_x"])),
        )
        # and the control does something (more damping than open loop)
        assert np.max(r.closed_loop_eigs.real) < np.max(np.linalg.eigvals(sub.A).real) - 0.1


def test_compensation_fixed_point_is_the_centralised_lqr(design, building):
    """At the coordinator's fixed point in steady state, S = (P_c - K_d) x
    (P_c: centralised ARE of the aggregate plant with the same Q, R) satisfies
    the compensation equation 2-57 identically along the closed loop, and the
    two-level control 2-58 is the centralised LQR control."""
    A = building.full_A()
    Bd = sla.block_diag(*[s.B for s in building.subsystems])
    Q = np.eye(6)
    R = R_BUILDING * np.eye(3)
    Pc = sla.solve_continuous_are(A, Bd, Q, R)
    Kd = sla.block_diag(*[r.gains["K"] for r in design])
    M = Pc - Kd
    Acl = A - Bd @ np.linalg.solve(R, Bd.T) @ Pc
    rng = np.random.default_rng(7)
    for _ in range(3):
        x = rng.standard_normal(6)
        xs = [x[0:2], x[2:4], x[4:6]]
        S = M @ x
        Ss = [S[0:2], S[2:4], S[4:6]]
        dS = np.concatenate(compensation_rhs(design, xs, Ss, building.L))
        lhs = M @ (Acl @ x)  # d/dt of S = M x along x' = Acl x
        np.testing.assert_allclose(dS, lhs, rtol=1e-8, atol=1e-8 * np.abs(lhs).max())
        # stacked form S' = Phi S + Psi x
        Phi, Psi = design[0].info["Phi"], design[0].info["Psi"]
        np.testing.assert_allclose(Phi @ S + Psi @ x, dS, rtol=1e-10, atol=1e-6)
        # control 2-58 equals the centralised LQR u = -R^-1 B^T P_c x
        u = np.concatenate(
            [-(r.gains["K_x"] @ xi) - r.gains["K_S"] @ si for r, xi, si in zip(design, xs, Ss, strict=True)]
        )
        np.testing.assert_allclose(u, -np.linalg.solve(R, Bd.T @ Pc @ x), rtol=1e-8)


def test_finite_horizon_riccati_and_compensation(building):
    T = 0.5
    res = alg_2(building, Q_i=1.0, R_i=R_BUILDING, horizon=T, n_steps=2001)
    t = res[0].info["t"]
    for r, sub in zip(res, building.subsystems, strict=True):
        Kt = r.info["K_t"]
        np.testing.assert_allclose(Kt[-1], 0, atol=1e-12)  # K(T) = 0
        # 2-54: K' = -(A^T K + K A - K G K + Q), central differences inside the grid
        dK = (Kt[2:] - Kt[:-2]) / (t[2:] - t[:-2])[:, None, None]
        G, Q = r.info["G"], r.info["Q"]
        for k in range(1, len(t) - 1, 200):
            K = Kt[k]
            want = -(sub.A.T @ K + K @ sub.A - K @ G @ K + Q)
            np.testing.assert_allclose(dK[k - 1], want, rtol=1e-3, atol=1e-3 * np.abs(want).max())
    # K(t) tends to the steady state far from T
    Kss = alg_2(building, Q_i=1.0, R_i=R_BUILDING)[0].gains["K"]
    s1 = building.subsystems[0]
    grid = np.linspace(0, 20.0, 2001)
    K0 = riccati_finite_horizon(s1.A, s1.B, np.eye(2), R_BUILDING * np.eye(1), grid)[0]
    np.testing.assert_allclose(K0, Kss, rtol=1e-4)
    # the compensation equation 2-55 solved backwards from S(T) = 0 for given
    # predicted trajectories satisfies its defining ODE and terminal condition
    z = lambda s: [np.array([0.0, np.sin(3 * s)]), np.array([0.0, np.cos(2 * s)]), np.zeros(2)]  # noqa: E731
    lam = lambda s: [np.array([0.1 * s, 0.0]), np.zeros(2), np.array([0.0, 0.2])]  # noqa: E731
    S = solve_compensation(res, t, z, lam, building.L)
    np.testing.assert_allclose(S[-1], 0, atol=1e-12)
    dS = (S[2:] - S[:-2]) / (t[2:] - t[:-2])[:, None]
    for k in range(1, len(t) - 1, 200):
        Ks = [r.info["K_t"][k] for r in res]
        want = []
        for i, r in enumerate(res):
            A, G = r.info["F"] + r.info["G"] @ r.gains["K"], r.info["G"]
            Si = S[k, 2 * i : 2 * i + 2]
            back = np.zeros(2)
            for j in range(3):
                if (j, i) in building.L:
                    back = back + building.L[j, i].T @ lam(t[k])[j]
            want.append(-A.T @ Si + Ks[i] @ G @ Si - Ks[i] @ z(t[k])[i] + back)
        want = np.concatenate(want)
        np.testing.assert_allclose(dS[k - 1], want, rtol=1e-3, atol=1e-3 * np.abs(want).max() + 1e-9)


def test_hinf_baseline_bound_holds(building):
    A, B = building.full_A(), building.full_B()
    E = np.array([[0.0], [-1.0], [0.0], [0.0], [0.0], [0.0]])
    Cz = np.vstack([np.eye(6)[[0, 2, 4]], np.zeros((3, 6))])
    Dz = np.vstack([np.zeros((3, 3)), 1e-4 * np.eye(3)])
    res = hinf_state_feedback(A, B, E, Cz, Dz)
    K = res.gains["K"]
    gamma = res.objective["gamma"]
    assert np.max(res.closed_loop_eigs.real) < 0
    # ||T_zw||_inf <= gamma, checked on a frequency grid (peaks near the modes)
    Acl, Ccl = A + B @ K, Cz + Dz @ K
    w = np.concatenate([np.linspace(0, 60, 6001), np.logspace(2, 4, 200)])
    peak = max(np.linalg.norm(Ccl @ np.linalg.solve(1j * wi * np.eye(6) - Acl, E), 2) for wi in w)
    assert peak <= gamma * (1 + 1e-6)
    assert peak >= 0.5 * gamma  # the bound is not vacuous


def test_errors(building):
    with pytest.raises(ConfigError, match="R_i"):
        alg_2(building, R_i=-1.0)
    bad = SubsystemModel("u", np.eye(2), np.zeros((2, 1)))
    with pytest.raises(ConfigError, match="ARE"):
        alg_2([bad])
    with pytest.raises(ConfigError, match=r"L\[0,1\]"):
        alg_2(list(building.subsystems), L={(0, 1): np.zeros((2, 3))})
    assert ALGORITHMS["2"] is alg_2
