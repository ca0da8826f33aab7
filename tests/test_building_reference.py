"""Co-simulation of the N-floor building against an independent monolithic model.

The reference is written here from the equations of motion (thesis Eqs.
3-70 … 3-79, reading R3.1: built from the physical parameters), as one scipy
ODE of all 2N states with the ground acceleration linearly interpolated —
independent of the FMU code, the Modelica source and the master.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from decosim.assembly import assemble
from decosim.building import building_system
from decosim.master import Master
from decosim.records import read_csv
from decosim.system import CaseSpec, parse_system

SHARED = Path(__file__).resolve().parents[2] / "shared" / "data" / "elcentro_1940_ns.csv"
STOP = 8.0  # s; contains the strong-motion part and the record's peak (2.12 s)

MR = {"k0": 1.8e5, "c0": 7000.0, "alpha0": -30.86, "beta": 0.08, "rho0": 0.43}


def monolithic(n: int, mode: int, rec, stop: float) -> tuple[np.ndarray, np.ndarray]:
    """Drifts of an n-floor shear building with passive/no MR dampers, by solve_ivp."""
    m = 6000.0
    k = np.array([(1.6e6, 1.8e6, 1.6e6)[i % 3] for i in range(n)])
    c = np.array([(7.2e3, 5.16e3, 7.2e3)[i % 3] for i in range(n)])

    def damper(x: np.ndarray, v: np.ndarray) -> np.ndarray:
        if mode == 0:
            return np.zeros(n)
        s = np.tanh(MR["beta"] * v + MR["rho0"] * np.sign(x))
        return MR["c0"] * v + MR["k0"] * x + MR["alpha0"] * s

    def rhs(t: float, z: np.ndarray) -> np.ndarray:
        x, v = z[:n], z[n:]
        ag = np.interp(t, rec.time, rec.values)
        xb = np.concatenate([[0.0], x[:-1]])
        vb = np.concatenate([[0.0], v[:-1]])
        spring = k * (x - xb) + c * (v - vb)  # force in storey i (between i-1 and i)
        f = damper(x, v)
        force = -spring - f - m * ag
        force[:-1] += spring[1:] + f[1:]  # reaction of the storey above
        return np.concatenate([v, force / m])

    t_eval = np.arange(0.0, stop + 1e-12, 1e-3)
    sol = solve_ivp(
        rhs,
        (0.0, stop),
        np.zeros(2 * n),
        method="DOP853",
        t_eval=t_eval,
        rtol=1e-10,
        atol=1e-12,
        max_step=2e-3,
    )
    assert sol.success
    x = sol.y[:n]
    drift = x - np.vstack([np.zeros(len(t_eval)), x[:-1]])
    return t_eval, drift


@pytest.fixture(scope="module")
def record():
    if not SHARED.exists():
        pytest.skip("shared El Centro record not available")
    return read_csv(SHARED)


def cosim(n: int, mode: int, scheme: str = "gauss-seidel", inputs: str = "linear"):
    table = building_system(n, record=str(SHARED), stop=STOP, step=1e-3, controllers=False, cases="nominal")
    table["simulation"]["scheme"] = scheme
    table["simulation"]["inputs"] = inputs
    for comp in table["components"]:
        if comp["type"] == "fmu":
            comp["parameters"]["damper_mode"] = mode
    system = parse_system(table)
    asm = assemble(system)
    with Master(asm.units, system.connections, system.step, system.scheme, None, system.inputs) as master:
        return master.run(system.stop, CaseSpec("check"))


@pytest.mark.parametrize(("n", "scheme"), [(3, "gauss-seidel"), (10, "gauss-seidel"), (3, "jacobi")])
@pytest.mark.parametrize("mode", [0, 1], ids=["none", "passive"])
def test_cosim_matches_monolithic_max_drift(n: int, scheme: str, mode: int, record, floor_fmu) -> None:
    res = cosim(n, mode, scheme)
    _, ref = monolithic(n, mode, record, STOP)
    for i in range(n):
        co = np.max(np.abs(res[f"floor{i + 1}.drift"]))
        mono = np.max(np.abs(ref[i]))
        assert co == pytest.approx(mono, rel=0.01), f"floor {i + 1}: {co} vs {mono}"
    # and the whole time history of the top drift agrees closely, not just the peak
    top = res[f"floor{n}.drift"]
    err = np.max(np.abs(top - ref[-1])) / np.max(np.abs(ref[-1]))
    assert err < 0.05


def test_zero_order_hold_coupling_is_first_order(record, floor_fmu) -> None:
    """With inputs held, the error is much larger than with interpolation (O(h) vs O(h^2))."""
    _, ref = monolithic(3, 0, record, STOP)
    peak = np.max(np.abs(ref[2]))
    lin = abs(np.max(np.abs(cosim(3, 0, inputs="linear")["floor3.drift"])) / peak - 1)
    hold = abs(np.max(np.abs(cosim(3, 0, inputs="hold")["floor3.drift"])) / peak - 1)
    assert lin < 1e-3
    assert hold > 5 * lin
