"""The plant FMUs of chapters 4-7 against independent references.

Plants: the single machine on an infinite bus of section 5.4 (``GeneratorElectrical``,
``GeneratorTurbine``), the coupled inverted pendula of section 6.4 (``Pendulum``,
two instances) and the three-subsystem benchmark of sections 4.4 and 7.4
(``Benchmark``, parameter sets in ``modelica/Benchmark.sets.toml``).

Every reference below is written here from the printed equations (Table 5-1,
Table 5-2, Eqs. 5-59 ... 5-63, 6-19/6-20, the matrices of sections 4.4 and 7.4),
with the readings of ``docs/readings.md`` (R5.1, R5.2, R6.1, R6.3), and never
from the Modelica sources or earlier outputs of the code.

Tolerances
----------
*FMU alone* (inputs linear in time, which the FMU's first-order input hold
reproduces exactly): the only error is that of the FMU's fixed RK4 sub-step
``dt`` (``max_step``, default 1e-3 s). RK4's local error on a mode ``e^(lambda t)``
is ``(lambda dt)^5 / 120`` per step, so over ``T`` the relative error is at most
about ``T |lambda| (|lambda| dt)^4 / 120``, ``|lambda|`` the fastest rate of the
model. Each test states that bound, asserts the error below it, and checks the
error falls by about ``2^4`` when ``dt`` is halved (it is RK4's, not a model
difference); with ``dt = 1e-4`` the FMU agrees with the reference to about 1e-9.

*Interconnected* (several FMUs through :class:`decosim.master.Master`): the
FMUs exchange their signals only at the communication points ``k h``; between
them an FMU sees the other FMUs' outputs extrapolated linearly from the last two
points (or interpolated, in Gauss-Seidel order, from one already stepped). That
coupling error is second order in ``h``: each test checks the error against the
monolithic ``solve_ivp`` model of the whole chapter falls by about 4 when ``h``
is halved, that the Richardson combination of the two runs removes most of
it, and bounds it at the coarser ``h``.
"""

from __future__ import annotations

import atexit
import math
import shutil
import tempfile
import tomllib
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import ClassVar

import numpy as np
import pytest
from fmpy import extract, read_model_description
from fmpy.fmi1 import FMICallException
from fmpy.fmi2 import FMU2Slave
from fmpy.validation import validate_fmu
from scipy.integrate import solve_ivp

from decosim._resources import data_dir
from decosim.errors import ConfigError
from decosim.fmi import linearize_fmu, variable_info
from decosim.fmu_unit import FmuUnit
from decosim.fmus import available_models, fmu_path, validate
from decosim.master import Master
from decosim.system import ConnectionSpec
from decosim.units import PythonUnit

MODELS = ("GeneratorElectrical", "GeneratorTurbine", "Pendulum", "Benchmark")


@pytest.fixture(scope="module")
def fmus() -> dict[str, object]:
    """Every plant FMU of this file, built once (or found in the cache)."""
    return {m: fmu_path(m) for m in MODELS}


# =========================================================================== thesis data
# Table 5-2, as printed (reading R5.1: kept although X'_d, X_d, T'_qo < 0).
TABLE_5_2 = {
    "e_o": 1.0,
    "Xdp": -0.176,
    "Xqp": 0.0,
    "M": 0.0338,
    "Xe": 0.00186,
    "Kd": 0.0732,
    "Tdop": 5.41588,
    "Tqop": -0.4901,
    "Xd": -0.96719,
    "Xq": 0.0,
    "kv": 3.0,
    "tau_v": 2.0,
    "km": 0.204,
    "tau_m": 0.2,
}

# the coefficients R5.1 lists for the printed table, with their printed digits
R5_1 = {
    "a21": "-4019.06",
    "a22": "-2.16568",
    "a23": "15.685",
    "c1": "29.5858",
    "a31": "6.56478",
    "a32": "-1.02355",
    "a41": "-1.51602",
    "a43": "0.0029583",
    "a44": "-0.5",
    "k1": "1.5",
    "a52": "-1.02",
    "a55": "-5",
    "k2": "5",
    "a61": "0",
    "a65": "2.0404",
    "a66": "2.0404",
}


def table_5_1(p: Mapping[str, float]) -> dict[str, float]:
    """The coefficients of Table 5-1 from the quantities of Table 5-2 (as printed)."""
    e, xdp, xqp, m, xe = p["e_o"], p["Xdp"], p["Xqp"], p["M"], p["Xe"]
    return {
        "a21": -(e**2) * (xdp - xqp) / (4 * m * (xe + xqp) * (xe + xdp)),
        "a22": -p["Kd"] / m,
        "a23": -e / (2 * m * p["Tdop"] * (xe + xdp)),
        "c1": 1 / m,
        "a31": e * (p["Xd"] + xdp) / (xe + xdp),
        "a32": -(xe + p["Xd"]) / (p["Tdop"] * (xe + xdp)),
        "a41": -p["kv"] * e * xdp / (p["tau_v"] * (xe + xdp)),
        "a43": -p["kv"] * xe / (p["tau_v"] * p["Tdop"] * (xe + xdp)),
        "a44": -1 / p["tau_v"],
        "k1": p["kv"] / p["tau_v"],
        "a52": -p["km"] / p["tau_m"],
        "a55": -1 / p["tau_m"],
        "k2": 1 / p["tau_m"],
        "a61": -e * (p["Xq"] + xqp) / (xe + xqp),
        "a65": -(xe + p["Xq"]) / (p["Tqop"] * (xe + xqp)),
        "a66": -(xe + p["Xq"]) / (p["Tqop"] * (xe + xqp)),
    }


A5 = table_5_1(TABLE_5_2)
X1_0 = [0.7105, 0.0, 5.604, 0.8]  # Eq. 5-62
X2_0 = [0.8, 2.645]  # Eq. 5-63
C1_5 = np.array([[0.8, 0.1, 0, 0], [0, 1, 0, 0.1]])  # Eq. 5-62
K2_5 = -3.9167  # section 5.4.2: the printed static output feedback of subsystem 2


def electrical_rhs(x, u, tm, d):
    """Eq. 5-60 with a22 on x12 (R5.2), plus E1 d1, E1 = 0.1 [1; 1; 1; 1] (Eq. 5-62)."""
    a = A5
    return [
        x[1] + 0.1 * d,
        a["a21"] * math.sin(2 * x[0])
        + a["a22"] * x[1]
        + a["a23"] * x[2] * math.sin(x[0])
        + a["c1"] * tm
        + 0.1 * d,
        a["a31"] * math.cos(x[0]) + a["a32"] * x[2] + x[3] + 0.1 * d,
        a["a41"] * math.cos(x[0]) + a["a43"] * x[2] + a["a44"] * x[3] + a["k1"] * u + 0.1 * d,
    ]


def turbine_rhs(x, u, s, delta, d, a=A5):
    """Eq. 5-61 with z2 from Eq. 5-59 (a52 on x12, R5.2), plus E2 d2, E2 = 0.1 [1; 1]."""
    return [
        a["a52"] * s + a["a55"] * x[0] + a["k2"] * u + 0.1 * d,
        a["a61"] * math.sin(delta) + a["a65"] * x[0] + a["a66"] * x[1] + 0.1 * d,
    ]


def pendulum_rhs(x, u, theta_other, d, n, dm, a_l):
    """Eq. 6-19 (n = 1) / 6-20 (n = 2), input on the second state (R6.1), no (1,2) in W, z (R6.3)."""
    g = a_l**2 / (1 + dm)
    return [
        x[1] + 0.1 * d,
        x[0] - n * g * x[0] + n * (1 - dm / (1 + dm)) * u + n * g * theta_other + 0.1 * d,
    ]


# Sections 4.4 and 7.4: A_i, the blocks of z_i (from the two other subsystems, in
# printed order), W_i(x_i, t) and x_i(0).
def _w(c1: Callable[[float], float], c2: Callable[[float], float]):
    return lambda x, t: np.array([0.0, c1(t) * x[0] + c2(t) * x[1]])


BENCH = {
    4: {
        "A": [np.array([[0, -6], [6, 1]]), np.array([[0, -1], [-2, -7]]), np.array([[0, -1], [-4, -5]])],
        "W": [
            _w(lambda t: 4 * math.cos(2 * t), lambda t: -2 * math.sin(t)),
            _w(lambda t: 2 * math.sin(t), lambda t: 4 * math.cos(2 * t)),
            _w(lambda t: 6 * math.sin(t), lambda t: 2 * math.cos(2 * t)),
        ],
        "x0": [[0.4, -0.1], [0.3, -0.2], [-0.3, -0.3]],
    },
    7: {
        "A": [np.array([[0, 1], [-2, 3]]), np.array([[0, 1], [2, 2]]), np.array([[0, 1], [-4, 5]])],
        "x0": [[0.4, 0.1], [0.3, -0.2], [-0.3, -0.3]],
    },
}
BENCH[7]["W"] = BENCH[4]["W"]  # W_i of section 7.4 are those of section 4.4
# z_i = Z[i][j] x_j (both sections)
Z_BENCH = {
    (0, 1): np.array([[0, 0], [1, 1]]),
    (0, 2): np.array([[0, 0], [1, 1]]),
    (1, 0): np.array([[0, 0], [1, 2]]),
    (1, 2): np.array([[0, 0], [1, 2]]),
    (2, 0): np.array([[0, 0], [2, 1]]),
    (2, 1): np.array([[0, 0], [-2, -1]]),
}
B_BENCH = np.array([0.0, 1.0])
E_BENCH = np.array([0.1, 0.3])


def d_bench(t: float) -> float:
    """d_i(t) of section 4.4 (used for section 7.4 too: reading in Benchmark.mo)."""
    return 0.3 + 0.01 * math.sin(100 * t)


def bench_sets() -> dict:
    """The parameter sets shipped beside ``Benchmark.mo``."""
    with open(data_dir("modelica") / "Benchmark.sets.toml", "rb") as fh:
        return tomllib.load(fh)["sets"]


# =========================================================================== helpers
_EXTRACTED: dict[str, str] = {}


def _unzipped(path: Path) -> str:
    """``path`` extracted once per test process, into a folder removed at its exit."""
    if str(path) not in _EXTRACTED:
        folder = tempfile.mkdtemp(prefix="decosim-test-fmu-")
        atexit.register(shutil.rmtree, folder, True)
        _EXTRACTED[str(path)] = extract(str(path), unzipdir=folder)
    return _EXTRACTED[str(path)]


def run_alone(
    path,
    inputs: Mapping[str, tuple[float, float]],
    stop: float,
    h: float,
    *,
    real: Mapping[str, float] | None = None,
    integer: Mapping[str, int] | None = None,
    max_step: float | None = None,
) -> tuple[np.ndarray, np.ndarray, list[str]]:
    """Step one FMU with inputs ``c0 + c1 t`` (value and slope set at every point).

    Returns the time grid, the states at every point and the state names.
    """
    md = read_model_description(str(path))
    unzip = _unzipped(path)
    vr = {v.name: v.valueReference for v in md.modelVariables}
    states = [u.variable.derivative.name for u in md.derivatives]
    s = FMU2Slave(
        guid=md.guid,
        unzipDirectory=unzip,
        modelIdentifier=md.coSimulation.modelIdentifier,
        instanceName="alone",
    )
    s.instantiate()
    try:
        s.setupExperiment(startTime=0.0)
        for k, v in (integer or {}).items():
            s.setInteger([vr[k]], [v])
        for k, v in {**(real or {}), **({"max_step": max_step} if max_step else {})}.items():
            s.setReal([vr[k]], [v])
        s.enterInitializationMode()
        s.exitInitializationMode()
        names = list(inputs)
        ivr = [vr[n] for n in names]
        c0 = np.array([inputs[n][0] for n in names])
        c1 = np.array([inputs[n][1] for n in names])
        n = round(stop / h)
        out = []
        for k in range(n + 1):
            t = k * h
            if names:
                s.setReal(ivr, list(c0 + c1 * t))
                s.setRealInputDerivatives(ivr, [1] * len(ivr), list(c1))
            out.append(s.getReal([vr[x] for x in states]))
            if k < n:
                s.doStep(t, h)
        s.terminate()
    finally:
        s.freeInstance()
    return np.arange(n + 1) * h, np.array(out), states


def reference(rhs, x0, t_eval, rtol: float = 1e-12) -> np.ndarray:
    """The printed equations by DOP853 at tight tolerances, rows = time."""
    sol = solve_ivp(rhs, (t_eval[0], t_eval[-1]), x0, method="DOP853", rtol=rtol, atol=1e-12, t_eval=t_eval)
    assert sol.success, sol.message
    return sol.y.T


def rel_err(x: np.ndarray, ref: np.ndarray) -> float:
    """Largest error of any state, relative to that state's largest magnitude."""
    scale = np.maximum(np.abs(ref).max(axis=0), 1e-12)
    return float((np.abs(x - ref).max(axis=0) / scale).max())


class StaticGain(PythonUnit):
    """Test-only controller ``y = K u`` (a linear state or output feedback).

    Its outputs are a static function of continuous plant signals, so they are
    declared continuous: the master then extrapolates them like the plant
    signals (second-order coupling) instead of holding them over a step.
    """

    continuous_outputs = True
    inputs: tuple[str, ...] = ()
    outputs: tuple[str, ...] = ()
    feedthrough: ClassVar[dict[str, tuple[str, ...]]] = {}

    def __init__(self, name: str, inputs: Sequence[str], outputs: Sequence[str], K) -> None:
        self.inputs = tuple(inputs)
        self.outputs = tuple(outputs)
        self.feedthrough = dict.fromkeys(self.outputs, self.inputs)
        self.K = np.atleast_2d(np.asarray(K, dtype=float))
        super().__init__(name)

    def output(self, t: float, u: np.ndarray) -> np.ndarray:
        return self.K @ u

    def update(self, t: float, h: float, u: np.ndarray) -> None:
        pass


def cosim(units, connections, stop: float, h: float, record: Sequence[str]) -> np.ndarray:
    """Run the units through the master (Python engine); rows = time, columns = ``record``."""
    master = Master(units, connections, h, record=record, engine="python")
    try:
        res = master.run(stop)
    finally:
        master.terminate()
    return np.column_stack([res[r] for r in record])


def conn(pairs: Sequence[tuple[str, str]]) -> list[ConnectionSpec]:
    """``(src, dst)`` pairs as connections."""
    return [ConnectionSpec(src, dst) for src, dst in pairs]


# =========================================================================== structure
def test_models_are_shipped() -> None:
    assert set(MODELS) <= set(available_models())


@pytest.mark.parametrize("model", MODELS)
def test_fmu_passes_fmpy_validation(fmus, model: str) -> None:
    assert validate_fmu(str(fmus[model])) == []
    assert validate(fmus[model]) == []


@pytest.mark.parametrize("model", MODELS)
def test_every_parameter_declares_its_bounds(fmus, model: str) -> None:
    """min <= default <= max for every model parameter, in the FMU's modelDescription.xml."""
    info = variable_info(fmus[model])
    params = {n: v for n, v in info.items() if v.causality == "parameter" and n != "max_step"}
    assert params
    for name, v in params.items():
        assert v.min is not None and v.max is not None, f"{model}.{name}: no min/max"
        assert v.min <= float(v.start) <= v.max, f"{model}.{name} = {v.start} outside {v.bounds_text()}"


@pytest.mark.parametrize(
    ("model", "name", "value"),
    [
        ("GeneratorElectrical", "M", 0.0),  # inertia: divided by
        ("GeneratorElectrical", "tau_v", -2.0),
        ("GeneratorTurbine", "tau_m", 0.0),
        ("Pendulum", "a_l", 1.5),  # a/l in [0, 1] (section 6.4.1)
        ("Pendulum", "dm", -0.2),  # |dm| < 0.1
        ("Pendulum", "n", 3),  # pendulum index 1 or 2
        ("Benchmark", "d_omega", -1.0),
    ],
)
def test_fmu_rejects_an_out_of_range_parameter(fmus, model: str, name: str, value: float) -> None:
    """The FMU itself refuses the value at fmi2SetReal / fmi2SetInteger; FmuUnit before it."""
    path = fmus[model]
    md = read_model_description(str(path))
    vr = {v.name: v.valueReference for v in md.modelVariables}
    s = FMU2Slave(
        guid=md.guid,
        unzipDirectory=_unzipped(path),
        modelIdentifier=md.coSimulation.modelIdentifier,
        instanceName="bounds",
    )
    s.instantiate()
    try:
        s.setupExperiment(startTime=0.0)
        setter = s.setInteger if isinstance(value, int) else s.setReal
        with pytest.raises(FMICallException) as err:
            setter([vr[name]], [value])
        assert err.value.function in ("fmi2SetReal", "fmi2SetInteger")
    finally:
        s.freeInstance()
    with pytest.raises(ConfigError, match=name):
        FmuUnit("plant", path, {name: value})


def test_benchmark_sets_are_the_printed_subsystems() -> None:
    """The shipped sets against the transcription above (and x_i(0) as printed)."""
    sets = bench_sets()
    assert sorted(sets) == ["4.1", "4.2", "4.3", "7.1", "7.2", "7.3"]
    for key, s in sets.items():
        ch, i = int(key[0]), int(key[2]) - 1
        p = s["parameters"]
        a, b = (j - 1 for j in s["others"])
        assert [a, b] == [j for j in range(3) if j != i]
        np.testing.assert_array_equal([[p["A11"], p["A12"]], [p["A21"], p["A22"]]], BENCH[ch]["A"][i])
        np.testing.assert_array_equal([[p["Ga11"], p["Ga12"]], [p["Ga21"], p["Ga22"]]], Z_BENCH[i, a])
        np.testing.assert_array_equal([[p["Gb11"], p["Gb12"]], [p["Gb21"], p["Gb22"]]], Z_BENCH[i, b])
        assert [p["x1"], p["x2"]] == BENCH[ch]["x0"][i]
        assert [p["B1"], p["B2"], p["E1"], p["E2"]] == [0, 1, 0.1, 0.3]
        assert [p["d0"], p["d_amp"], p["d_omega"]] == [0.3, 0.01, 100]


# =========================================================================== linearisation
def _digits(text: str) -> float:
    """Half a unit of the last printed digit."""
    decimals = len(text.split(".")[1]) if "." in text else 0
    return 0.5 * 10.0**-decimals


def test_generator_coefficients_are_those_of_reading_r5_1(fmus) -> None:
    """The a_ij the FMUs compute from Table 5-2 (read off their Jacobians) are R5.1's.

    At x = 0 the Jacobian of Eq. 5-59 holds a22, a32, a43, a44, c1, k1, 2 a21, a52,
    a55, k2, a61, a65, a66; at delta = pi/2, lambda_fd = 1 it holds -2 a21, a23,
    -a31, -a41.
    """
    zero = {"delta": 0.0, "S": 0.0, "lambda_fd": 0.0, "E_fq": 0.0}
    e0 = linearize_fmu(fmus["GeneratorElectrical"], operating_point=zero, method="directional")
    e1 = linearize_fmu(
        fmus["GeneratorElectrical"],
        operating_point={**zero, "delta": math.pi / 2, "lambda_fd": 1.0},
        method="directional",
    )
    tu = linearize_fmu(fmus["GeneratorTurbine"], operating_point={"delta": 0.0}, method="directional")
    iu, it = e0.inputs.index("u"), e0.inputs.index("T_m")
    ju, js, jd = tu.inputs.index("u"), tu.inputs.index("S"), tu.inputs.index("delta")
    got = {
        "a21": e0.A[1, 0] / 2,
        "a22": e0.A[1, 1],
        "a23": e1.A[1, 2],
        "c1": e0.B[1, it],
        "a31": -e1.A[2, 0],
        "a32": e0.A[2, 2],
        "a41": -e1.A[3, 0],
        "a43": e0.A[3, 2],
        "a44": e0.A[3, 3],
        "k1": e0.B[3, iu],
        "a52": tu.B[0, js],
        "a55": tu.A[0, 0],
        "k2": tu.B[0, ju],
        "a61": tu.B[1, jd],
        "a65": tu.A[1, 0],
        "a66": tu.A[1, 1],
    }
    assert e1.A[1, 0] == pytest.approx(-2 * got["a21"], rel=1e-12)
    for name, text in R5_1.items():
        assert abs(got[name] - float(text)) <= _digits(text) + 1e-12, (name, got[name], text)
        # and exactly the test's own transcription of Table 5-1
        assert got[name] == pytest.approx(A5[name], rel=1e-12, abs=1e-15), name


def test_generator_linear_part_is_eq_5_59(fmus) -> None:
    """A1 with a22 at (2,2) (R5.2), B1, z1, C1 of Eq. 5-62; A2, B2, z2 (R5.2), C2 of Eq. 5-63.

    At x = 0 the Jacobian of W1 (Eq. 5-62) is 2 a21 at (2,1) only.
    """
    a = A5
    zero = {"delta": 0.0, "S": 0.0, "lambda_fd": 0.0, "E_fq": 0.0}
    e = linearize_fmu(
        fmus["GeneratorElectrical"], operating_point=zero, outputs=("y1", "y2"), method="directional"
    )
    A1 = np.array([[0, 1, 0, 0], [0, a["a22"], 0, 0], [0, 0, a["a32"], 1], [0, 0, a["a43"], a["a44"]]])
    dW1 = np.zeros((4, 4))
    dW1[1, 0] = 2 * a["a21"]
    np.testing.assert_allclose(e.A - dW1, A1, rtol=1e-12, atol=1e-12)
    assert e.A[1, 1] != 0 and e.A[1, 0] - dW1[1, 0] == 0  # a22 on x12, not on x11 (R5.2)
    np.testing.assert_allclose(e.columns(["u"]).ravel(), [0, 0, 0, a["k1"]], rtol=1e-12)
    np.testing.assert_allclose(e.columns(["T_m"]).ravel(), [0, a["c1"], 0, 0], rtol=1e-12)  # z1
    np.testing.assert_allclose(e.columns(["d"]).ravel(), [0.1] * 4, rtol=1e-12)  # E1
    np.testing.assert_allclose(e.C, C1_5, atol=1e-15)
    t = linearize_fmu(
        fmus["GeneratorTurbine"], operating_point={"delta": 0.0}, outputs=("y",), method="directional"
    )
    np.testing.assert_allclose(t.A, [[a["a55"], 0], [a["a65"], a["a66"]]], rtol=1e-12)
    np.testing.assert_allclose(t.columns(["u"]).ravel(), [a["k2"], 0], rtol=1e-12)
    # z2 = [a52 x12; a61 sin x11]: the speed S, not the angle, carries a52 (R5.2)
    np.testing.assert_allclose(t.columns(["S"]).ravel(), [a["a52"], 0], rtol=1e-12)
    np.testing.assert_allclose(t.columns(["delta"]).ravel(), [0, a["a61"]], atol=1e-15)
    np.testing.assert_allclose(t.columns(["d"]).ravel(), [0.1, 0.1], rtol=1e-12)
    np.testing.assert_allclose(t.C, [[0, 1]], atol=1e-15)


@pytest.mark.parametrize("n", [1, 2])
def test_pendulum_linearisation_is_eq_6_19_with_b_on_the_second_state(fmus, n: int) -> None:
    """A = [0 1; 1 0] and B = [0; n] (R6.1) with the spring off and dm = 0; with the
    spring (a/l = 0.5, dm = 0.05) A(2,1) = 1 - n g and the coupling column [0; n g]."""
    path = fmus["Pendulum"]
    lin = linearize_fmu(path, parameters={"n": n, "a_l": 0.0, "dm": 0.0}, method="directional")
    np.testing.assert_allclose(lin.A, [[0, 1], [1, 0]], atol=1e-15)
    np.testing.assert_allclose(lin.columns(["u"]).ravel(), [0, n], atol=1e-15)
    np.testing.assert_allclose(lin.columns(["theta_other"]).ravel(), [0, 0], atol=1e-15)
    lin = linearize_fmu(path, parameters={"n": n, "a_l": 0.5, "dm": 0.05}, method="directional")
    g = 0.25 / 1.05
    np.testing.assert_allclose(lin.A, [[0, 1], [1 - n * g, 0]], rtol=1e-12)
    np.testing.assert_allclose(lin.columns(["u"]).ravel(), [0, n * (1 - 0.05 / 1.05)], rtol=1e-12)
    # R6.3: z_i couples the angles only (no 1 at (1,2))
    np.testing.assert_allclose(lin.columns(["theta_other"]).ravel(), [0, n * g], rtol=1e-12)
    np.testing.assert_allclose(lin.columns(["d"]).ravel(), [0.1, 0.1], rtol=1e-12)


@pytest.mark.parametrize("key", ["4.1", "4.2", "4.3", "7.1", "7.2", "7.3"])
def test_benchmark_linearisation_is_the_printed_subsystem(fmus, key: str) -> None:
    """A_i, B_i, E_i and the blocks of z_i as printed; W_i(x_i, 0) adds its Jacobian.

    With the W coefficients zeroed the FMU's Jacobian is exactly (A_i, B_i); with
    W_i on, at t = 0 (cos 0 = 1, sin 0 = 0) it is A_i + dW_i/dx_i(0).
    """
    s = bench_sets()[key]
    ch, i = int(key[0]), int(key[2]) - 1
    a, b = (j - 1 for j in s["others"])
    no_w = {**s["parameters"], "W1s": 0.0, "W1c": 0.0, "W2s": 0.0, "W2c": 0.0}
    lin = linearize_fmu(fmus["Benchmark"], parameters=no_w, method="directional")
    np.testing.assert_array_equal(lin.A, BENCH[ch]["A"][i])
    np.testing.assert_array_equal(lin.columns(["u"]).ravel(), B_BENCH)
    np.testing.assert_array_equal(lin.columns(["xa1", "xa2"]), Z_BENCH[i, a])
    np.testing.assert_array_equal(lin.columns(["xb1", "xb2"]), Z_BENCH[i, b])
    lin = linearize_fmu(fmus["Benchmark"], parameters=s["parameters"], method="directional")
    w = BENCH[ch]["W"][i]
    dW = np.column_stack([w(e, 0.0) for e in np.eye(2)])  # W is linear in x
    np.testing.assert_allclose(lin.A, BENCH[ch]["A"][i] + dW, atol=1e-15)


def test_benchmark_7_1_gives_the_printed_augmented_observer_model(fmus) -> None:
    """Section 7.4: the PMI observer's (A_1, B_1, C_1) from subsystem 1's linear part.

    The augmented state is [x_1; f'; f] (r = 2): the fault enters through B_1 (the
    1 at (2,4)) and the integrator chain needs the 1 at (4,3) that the print
    lacks (reading R7.1); everything else is as printed.
    """
    p = {**bench_sets()["7.1"]["parameters"], "W1s": 0.0, "W1c": 0.0, "W2s": 0.0, "W2c": 0.0}
    lin = linearize_fmu(fmus["Benchmark"], parameters=p, outputs=("x1", "x2"), method="directional")
    aug = np.zeros((4, 4))
    aug[:2, :2] = lin.A
    aug[:2, 3] = lin.columns(["u"]).ravel()
    aug[3, 2] = 1.0  # R7.1
    printed = np.array([[0, 1, 0, 0], [-2, 3, 0, 1], [0, 0, 0, 0], [0, 0, 0, 0]], dtype=float)
    printed[3, 2] = 1.0  # R7.1
    np.testing.assert_array_equal(aug, printed)
    np.testing.assert_array_equal(np.r_[lin.columns(["u"]).ravel(), 0, 0], [0, 1, 0, 0])  # printed B_1
    np.testing.assert_array_equal(np.c_[lin.C, np.zeros((2, 2))], [[1, 0, 0, 0], [0, 1, 0, 0]])  # C_1


# =========================================================================== FMU alone
def _assert_rk4(errors: Sequence[float], bound: float) -> None:
    """Errors at max_step 1e-3, 5e-4, 1e-4: below the bound, tiny at 1e-4, and
    fourth order where they stand above the reference's own error (about 1e-11)."""
    e1, e2, e3 = errors
    assert e1 < bound, (errors, bound)
    assert e3 < 1e-8, errors
    if e1 > 1e-9:
        assert 10 < e1 / e2 < 24, errors  # 2^4 = 16


def _rk4_bound(T: float, lam: float, dt: float = 1e-3) -> float:
    """Relative RK4 error bound ``T |lambda| (|lambda| dt)^4 / 120`` (module docstring)."""
    return T * lam * (lam * dt) ** 4 / 120


def _alone_case(case: str):
    """(model, inputs, real and integer parameters, reference rhs, x0, T, error bound)."""
    sets = bench_sets()
    if case == "electrical":
        inputs = {"u": (0.5, -0.2), "T_m": (0.8, 0.1), "d": (0.0, 0.3)}

        def rhs(t, x):
            return electrical_rhs(x, 0.5 - 0.2 * t, 0.8 + 0.1 * t, 0.3 * t)

        # the rotor mode: |lambda| ~ sqrt(2 |a21|) = 89.7 rad/s
        bound = _rk4_bound(2.0, math.sqrt(2 * abs(A5["a21"])))
        return "GeneratorElectrical", inputs, {}, {}, rhs, X1_0, 2.0, bound
    if case == "turbine":
        inputs = {"u": (0.2, 0.1), "S": (1.0, -3.0), "delta": (0.7, -0.5), "d": (0.1, 0.2)}
        # a61 = 0 as printed; X_q = X'_q = 0.1 make a61 = -1.96 (a65, a66 unchanged)
        # so that the a61 sin(delta) term is exercised too
        changed = {"Xq": 0.1, "Xqp": 0.1}
        a = table_5_1({**TABLE_5_2, **changed})
        assert a["a61"] == pytest.approx(-0.2 / 0.10186) and a["a65"] == pytest.approx(A5["a65"])

        def rhs(t, x):
            return turbine_rhs(x, 0.2 + 0.1 * t, 1.0 - 3.0 * t, 0.7 - 0.5 * t, 0.1 + 0.2 * t, a)

        return "GeneratorTurbine", inputs, changed, {}, rhs, X2_0, 2.0, _rk4_bound(2.0, abs(a["a55"]))
    if case.startswith("pendulum"):
        n = int(case[-1])
        dm = 0.08 if n == 1 else -0.04
        inputs = {"u": (-1.0, 0.5), "theta_other": (0.5, -0.4), "d": (0.2, 0.1)}

        def rhs(t, x):
            return pendulum_rhs(x, -1.0 + 0.5 * t, 0.5 - 0.4 * t, 0.2 + 0.1 * t, n, dm, 0.7)

        bound = _rk4_bound(2.0, math.sqrt(1 + n * 0.49 / (1 + dm)))  # |eig A| <= sqrt(1 + n g)
        return "Pendulum", inputs, {"dm": dm, "a_l": 0.7}, {"n": n}, rhs, [4.0, 0.0], 2.0, bound
    key = case.split("-")[1]
    s = sets[key]
    ch, i = int(key[0]), int(key[2]) - 1
    a, b = (j - 1 for j in s["others"])
    inputs = {
        "u": (0.3, -0.2),
        "xa1": (0.1, 0.2),
        "xa2": (-0.2, 0.1),
        "xb1": (0.05, -0.1),
        "xb2": (0.3, 0.05),
    }
    A, W = BENCH[ch]["A"][i], BENCH[ch]["W"][i]

    def rhs(t, x):
        xa = np.array([0.1 + 0.2 * t, -0.2 + 0.1 * t])
        xb = np.array([0.05 - 0.1 * t, 0.3 + 0.05 * t])
        return (
            A @ x
            + B_BENCH * (0.3 - 0.2 * t)
            + Z_BENCH[i, a] @ xa
            + Z_BENCH[i, b] @ xb
            + W(x, t)
            + E_BENCH * d_bench(t)
        )

    # the states' rates: |lambda| <= ||A_i|| + max_t ||dW_i/dx||; the forced response to
    # the sine of d(t), of size |E| 0.01 / 100, carries RK4's error at 100 rad/s,
    # relative to the smallest state scale (|x_i(0)| >= 0.1)
    T = 2.0
    dw = max(
        np.linalg.norm(np.column_stack([W(e, tt) for e in np.eye(2)]), 2) for tt in np.linspace(0, T, 201)
    )
    lam = np.linalg.norm(A, 2) + dw
    forced = np.linalg.norm(E_BENCH) * 0.01 / 100 * _rk4_bound(T, 100.0) / 0.1
    return "Benchmark", inputs, s["parameters"], {}, rhs, BENCH[ch]["x0"][i], T, _rk4_bound(T, lam) + forced


ALONE = ["electrical", "turbine", "pendulum-1", "pendulum-2"] + [
    f"benchmark-{k}" for k in ("4.1", "4.2", "4.3", "7.1", "7.2", "7.3")
]


@pytest.mark.slow
@pytest.mark.parametrize("case", ALONE)
def test_fmu_alone_matches_the_printed_equations(fmus, case: str) -> None:
    """Each FMU with inputs linear in time against solve_ivp of its printed equations.

    Bound at the default sub-step dt = 1e-3: ``T |lambda| (|lambda| dt)^4 / 120``
    relative (module docstring), |lambda| the fastest rate of the case: the rotor
    mode sqrt(2 |a21|) = 89.7 rad/s (bound 9.7e-5 over 2 s; measured 1.2e-5, and
    14.5x less at dt / 2), 5 1/s for the turbine, sqrt(1 + n g) for a pendulum,
    ||A_i|| + ||dW_i/dx|| plus the forced response to the sine of d(t) for the
    benchmark (about 6e-8). Where the bound is below the reference's own error,
    1e-10 is used (measured 1e-12 ... 1e-10 there).
    """
    model, inputs, real, integer, rhs, x0, T, bound = _alone_case(case)
    h = 0.01
    ref = reference(rhs, x0, np.arange(round(T / h) + 1) * h)
    errors = []
    for dt in (1e-3, 5e-4, 1e-4):
        _, x, _ = run_alone(fmus[model], inputs, T, h, real=real, integer=integer, max_step=dt)
        errors.append(rel_err(x, ref))
    _assert_rk4(errors, max(bound, 1e-10))  # 1e-10: about the reference's own error


# =========================================================================== interconnected
def _generator_system(h: float):
    """Section 5.4: both FMUs, u1 = 0, u2 = K2 y2 (printed K2; the turbine is open-loop
    unstable, a66 > 0), against the 6-state Eq. 5-59 (R5.2)."""
    # RK4 sub-step 1e-4: at the default 1e-3 the FMUs' own error (about 1e-5, see
    # the FMU-alone test) would blur the coupling error being measured
    units = [
        FmuUnit("elec", fmu_path("GeneratorElectrical"), {"max_step": 1e-4}),
        FmuUnit("turb", fmu_path("GeneratorTurbine"), {"max_step": 1e-4}),
        StaticGain("ctl2", ["y"], ["u"], [[K2_5]]),
    ]
    wiring = conn(
        [
            ("turb.T_m", "elec.T_m"),
            ("elec.S", "turb.S"),
            ("elec.delta", "turb.delta"),
            ("turb.y", "ctl2.y"),
            ("ctl2.u", "turb.u"),
        ]
    )
    record = ["elec.delta", "elec.S", "elec.lambda_fd", "elec.E_fq", "turb.T_m", "turb.lambda_fq"]

    def rhs(t, x):
        u2 = K2_5 * x[5]  # C2 = [0 1]
        return electrical_rhs(x[:4], 0.0, x[4], 0.0) + turbine_rhs(x[4:], u2, x[1], x[0], 0.0)

    return units, wiring, record, rhs, X1_0 + X2_0


PEND = [{"n": 1, "dm": 0.05, "a_l": 0.5}, {"n": 2, "dm": -0.03, "a_l": 0.5}]
K_PEND = [[-6.0, -4.0], [-6.0, -4.0]]  # test-only state feedback; the pendula are unstable


def _pendula_system(h: float):
    """Section 6.4: two Pendulum instances coupled through their angles, u_i = K_i x_i."""
    units = [
        FmuUnit("p1", fmu_path("Pendulum"), PEND[0]),
        FmuUnit("p2", fmu_path("Pendulum"), PEND[1]),
        StaticGain("c1", ["theta", "omega"], ["u"], [K_PEND[0]]),
        StaticGain("c2", ["theta", "omega"], ["u"], [K_PEND[1]]),
    ]
    wiring = conn(
        [
            ("p2.theta", "p1.theta_other"),
            ("p1.theta", "p2.theta_other"),
            ("p1.theta", "c1.theta"),
            ("p1.omega", "c1.omega"),
            ("p2.theta", "c2.theta"),
            ("p2.omega", "c2.omega"),
            ("c1.u", "p1.u"),
            ("c2.u", "p2.u"),
        ]
    )
    record = ["p1.theta", "p1.omega", "p2.theta", "p2.omega"]

    def rhs(t, x):
        x1, x2 = x[:2], x[2:]
        u1, u2 = np.dot(K_PEND[0], x1), np.dot(K_PEND[1], x2)
        return pendulum_rhs(x1, u1, x2[0], 0.0, **PEND[0]) + pendulum_rhs(x2, u2, x1[0], 0.0, **PEND[1])

    return units, wiring, record, rhs, [4.0, 0.0, 4.0, 0.0]


# test-only state feedback u_i = k_i x_i: section 4.4.1.2's printed k_i (Algorithm 4-4)
# for chapter 4; for chapter 7, k_i placing A_i + B_i k_i at s^2 + 10 s + 25
K_BENCH = {
    4: [[-5.0191, -4.3222], [6.9282, 3.0775], [8.9282, 1.0775]],
    7: [[-23.0, -13.0], [-27.0, -12.0], [-21.0, -15.0]],
}


def _benchmark_system(ch: int):
    sets = bench_sets()
    units, wiring, record = [], [], []
    for i in range(3):
        s = sets[f"{ch}.{i + 1}"]
        b = f"b{i + 1}"
        units.append(FmuUnit(b, fmu_path("Benchmark"), s["parameters"]))
        units.append(StaticGain(f"k{i + 1}", ["x1", "x2"], ["u"], [K_BENCH[ch][i]]))
        for port, j in zip(("xa", "xb"), s["others"], strict=True):
            wiring += [(f"b{j}.x1", f"{b}.{port}1"), (f"b{j}.x2", f"{b}.{port}2")]
        wiring += [(f"{b}.x1", f"k{i + 1}.x1"), (f"{b}.x2", f"k{i + 1}.x2"), (f"k{i + 1}.u", f"{b}.u")]
        record += [f"{b}.x1", f"{b}.x2"]
    # the monolithic model: x' = (M0 + Mw(t)) x + e d(t), assembled from the printed blocks
    m0 = np.zeros((6, 6))
    for i in range(3):
        blk = slice(2 * i, 2 * i + 2)
        m0[blk, blk] = BENCH[ch]["A"][i] + np.outer(B_BENCH, K_BENCH[ch][i])
        for j in range(3):
            if j != i:
                m0[blk, 2 * j : 2 * j + 2] = Z_BENCH[i, j]
    e = np.tile(E_BENCH, 3)
    W = BENCH[ch]["W"]

    def rhs(t, x):
        w = np.concatenate([W[i](x[2 * i : 2 * i + 2], t) for i in range(3)])
        return m0 @ x + w + e * d_bench(t)

    return units, conn(wiring), record, rhs, [v for x0 in BENCH[ch]["x0"] for v in x0]


SYSTEMS = {
    # (system, stop [s], h [s], tolerance at h); measured at h: 1.4e-4, 4.3e-3, 3.4e-3, 1.2e-2
    "generator": (_generator_system, 2.0, 0.001, 3e-4),
    "pendula": (_pendula_system, 6.0, 0.01, 1e-2),
    "benchmark-4": (lambda h: _benchmark_system(4), 4.0, 0.01, 1e-2),
    "benchmark-7": (lambda h: _benchmark_system(7), 4.0, 0.01, 2.5e-2),
}


@pytest.mark.slow
@pytest.mark.parametrize("system", list(SYSTEMS))
def test_interconnected_cosimulation_matches_the_monolithic_model(system: str) -> None:
    """The chapter's FMUs wired through the master against one solve_ivp of all its states.

    The tolerance at the communication step h is about twice the coupling error
    measured (relative to each state's largest magnitude); what shows it is the
    coupling error, and not a difference of the equations, is that it falls
    4x when h is halved (second order, module docstring) and that the Richardson
    combination (4 x_{h/2} - x_h) / 3 removes most of it. The generator's
    rotor mode (89.7 rad/s) needs h = 1 ms to be in that asymptotic range
    (at 4 ms / 2 ms the ratio is 2.8) and the FMUs' RK4 sub-step 1e-4.
    """
    make, stop, h, tol = SYSTEMS[system]
    _, _, record, rhs, x0 = make(h / 2)
    # rtol 1e-9 (reference error about 1e-9): the errors measured are above 1e-5
    ref = reference(rhs, x0, np.arange(round(stop / (h / 2)) + 1) * (h / 2), rtol=1e-9)
    runs = {step: cosim(*make(step)[:2], stop, step, record) for step in (h, h / 2)}
    errors = [rel_err(runs[h], ref[::2]), rel_err(runs[h / 2], ref)]
    rich = (4 * runs[h / 2][::2] - runs[h]) / 3  # Richardson: cancels the h^2 term
    assert errors[0] < tol, (errors, tol)
    assert 3.0 < errors[0] / errors[1] < 5.0, errors  # second order: 2^2
    assert rel_err(rich, ref[::2]) < errors[1] / 4, (rel_err(rich, ref[::2]), errors)
