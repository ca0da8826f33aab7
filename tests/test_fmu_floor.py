"""The floor plant FMU against independent references (analytic, scipy, formulas)."""

from __future__ import annotations

import contextlib
import math

import numpy as np
import pytest
from fmpy import extract, read_model_description
from fmpy.fmi1 import FMICallException
from fmpy.fmi2 import FMU2Slave, fmi2LastSuccessfulTime
from fmpy.validation import validate_fmu
from scipy.integrate import solve_ivp

from decosim.fmus import validate

# thesis section 3.4, floor 1 (the FMU's defaults)
M, K, C = 6000.0, 1.6e6, 7200.0
K0, C0, ALPHA0, H0, C1, K1 = 1.8e5, 7000.0, -30.86, 1.0, 53.0, -340.0
BETA, RHO0, RHO1 = 0.08, 0.43, 0.54

INPUTS = ["x_below", "v_below", "x_above", "v_above", "f_above", "ag", "u"]
PARAMS = [
    "m",
    "k",
    "c",
    "k_above",
    "c_above",
    "c_abs",
    "k0",
    "c0",
    "alpha0",
    "h0",
    "c1",
    "k1",
    "beta",
    "rho0",
    "rho1",
]


@pytest.fixture(scope="module")
def floor(floor_fmu, tmp_path_factory):
    """(model description, unzip dir, name -> value reference)."""
    md = read_model_description(str(floor_fmu))
    unzip = extract(str(floor_fmu), unzipdir=str(tmp_path_factory.mktemp("floor")))
    vrs = {v.name: v.valueReference for v in md.modelVariables}
    return md, unzip, vrs


@contextlib.contextmanager
def slave(floor, *, real=None, integer=None, init=True):
    """An instantiated floor slave, initialised at t = 0 with the given start values."""
    md, unzip, vrs = floor
    s = FMU2Slave(
        guid=md.guid,
        unzipDirectory=unzip,
        modelIdentifier=md.coSimulation.modelIdentifier,
        instanceName="floor",
    )
    s.instantiate()
    try:
        if init:
            s.setupExperiment(startTime=0.0)
            for name, value in (integer or {}).items():
                s.setInteger([vrs[name]], [value])
            for name, value in (real or {}).items():
                s.setReal([vrs[name]], [value])
            s.enterInitializationMode()
            s.exitInitializationMode()
        yield s
    finally:
        s.freeInstance()


def damper_force(x, v, u):
    """Eqs. 3-78 and 3-79, written out independently of the Modelica source."""
    s = math.tanh(BETA * v + (RHO0 + RHO1 * u) * np.sign(x))
    return C0 * v + K0 * x + ALPHA0 * s + H0 * u + C1 * u * v + K1 * u * x


def test_validates(floor_fmu):
    assert validate_fmu(str(floor_fmu)) == []
    assert validate(floor_fmu) == []


def test_variables_and_structure(floor):
    md, _, vrs = floor
    by_name = {v.name: v for v in md.modelVariables}
    for name in INPUTS:
        assert by_name[name].causality == "input"
        assert by_name[name].start == "0.0"
    for name in PARAMS:
        assert by_name[name].causality == "parameter" and by_name[name].type == "Real"
    assert by_name["damper_mode"].type == "Integer" and by_name["damper_mode"].start == "2"
    assert float(by_name["max_step"].start) == 1e-3
    assert float(by_name["m"].start) == M and float(by_name["alpha0"].start) == ALPHA0
    for name in ("x", "v"):
        assert by_name[name].causality == "output" and by_name[name].initial == "exact"
    deps = {u.variable.name: {d.name for d in u.dependencies} for u in md.outputs}
    inputs = set(INPUTS)
    assert set(deps) == {"x", "v", "f", "drift", "shear"}
    assert deps["x"] == deps["v"] == set()
    # f: the command, and the floor below for the storey-drift damper (damper_geometry = 1)
    assert deps["f"] & inputs == {"u", "x_below", "v_below"}
    assert deps["shear"] & inputs == {"u", "x_below", "v_below"}
    assert deps["drift"] & inputs == {"x_below"}
    assert by_name["damper_geometry"].type == "Integer" and by_name["damper_geometry"].start == "0"
    states = [d.variable.derivative.name for d in md.derivatives]
    assert states == ["x", "v"]
    assert [d.variable.name for d in md.derivatives] == ["der(x)", "der(v)"]
    # value references are unique and dense
    assert sorted(vrs.values()) == list(range(len(vrs)))


def test_free_vibration_matches_analytic(floor):
    """m x'' + c x' + k x = 0, x(0) = x0, v(0) = 0, integrated by RK4 at h = 1e-3.

    RK4's phase error per step on an oscillator is (w h)^5 / 120 rad, so after
    time T the error relative to the amplitude is about (w h)^4 w T / 120
    = 2e-8 here (w h = 0.0163, w T = 32.7); we allow 1e-7.
    """
    x0, h, n = 0.01, 1e-3, 2000
    _, _, vr = floor
    with slave(floor, integer={"damper_mode": 0}, real={"x": x0}) as s:
        xs = np.empty(n + 1)
        vs = np.empty(n + 1)
        xs[0], vs[0] = s.getReal([vr["x"], vr["v"]])
        for i in range(n):
            s.doStep(i * h, h)
            xs[i + 1], vs[i + 1] = s.getReal([vr["x"], vr["v"]])
        assert s.getReal([vr["f"]]) == [0.0]
        assert s.getRealStatus(fmi2LastSuccessfulTime) == (n - 1) * h + h
    t = h * np.arange(n + 1)
    wn = math.sqrt(K / M)
    zeta = C / (2.0 * math.sqrt(K * M))
    wd = wn * math.sqrt(1.0 - zeta**2)
    env = np.exp(-zeta * wn * t)
    x_ref = x0 * env * (np.cos(wd * t) + zeta * wn / wd * np.sin(wd * t))
    v_ref = -x0 * wn**2 / wd * env * np.sin(wd * t)
    err_x = np.max(np.abs(xs - x_ref)) / x0
    err_v = np.max(np.abs(vs - v_ref)) / (x0 * wn)
    print(f"free vibration: max error x {err_x:.2e}, v {err_v:.2e} (relative to amplitude)")
    assert err_x < 1e-7
    assert err_v < 1e-7


def test_sub_steps_follow_max_step(floor):
    """One doStep of 10 ms equals ten of 1 ms (max_step 1 ms), to rounding."""
    _, _, vr = floor
    start = {"x": 0.01, "v": -0.05}
    with slave(floor, real=start) as a, slave(floor, real=start) as b:
        a.setReal([vr["ag"], vr["u"]], [0.7, 0.4])
        b.setReal([vr["ag"], vr["u"]], [0.7, 0.4])
        a.doStep(0.0, 0.01)
        for i in range(10):
            b.doStep(i * 1e-3, 1e-3)
        xa, xb = a.getReal([vr["x"], vr["v"]]), b.getReal([vr["x"], vr["v"]])
    np.testing.assert_allclose(xa, xb, rtol=1e-12, atol=0)


def test_outputs_follow_inputs_at_once(floor):
    """Direct feedthrough: a get after a set at the same time sees the new inputs."""
    _, _, vr = floor
    x0, v0 = 0.004, -0.03
    with slave(floor, real={"x": x0, "v": v0}) as s:
        assert s.getReal([vr["f"]])[0] == pytest.approx(damper_force(x0, v0, 0.0), rel=1e-14)
        s.doStep(0.0, 1e-3)
        x, v = s.getReal([vr["x"], vr["v"]])
        for u in (0.0, 1.5, 3.0):
            s.setReal([vr["u"], vr["x_below"]], [u, 0.001])
            f, drift = s.getReal([vr["f"], vr["drift"]])
            assert f == pytest.approx(damper_force(x, v, u), rel=1e-13)
            assert drift == pytest.approx(x - 0.001, rel=1e-14)
        # the acceleration uses the same force: m dv = -k x - c v - m ag - f
        s.setReal([vr["ag"]], [0.3])
        dv = s.getReal([vr["der(v)"]])[0]
        f = damper_force(x, v, 3.0)
        expected = (-K * (x - 0.001) - C * v - M * 0.3 - f) / M
        assert dv == pytest.approx(expected, rel=1e-13)


def run(s, vr, n, h, ag):
    out = np.empty((n, 3))
    for i in range(n):
        s.setReal([vr["ag"]], [ag(i * h)])
        s.doStep(i * h, h)
        out[i] = s.getReal([vr["x"], vr["v"], vr["f"]])
    return out


def test_fmu_state_restores_bit_for_bit(floor):
    _, _, vr = floor
    h, n1, n2 = 1e-3, 300, 400
    ag = lambda t: 2.0 * math.sin(2 * math.pi * 1.5 * t)  # noqa: E731
    with slave(floor, real={"x": 0.002}) as s:
        s.setReal([vr["u"]], [1.0])
        run(s, vr, n1, h, ag)
        state = s.getFMUstate()
        blob = s.serializeFMUstate(state)

        def rerun():
            out = np.empty((n2, 3))
            for i in range(n2):
                t = (n1 + i) * h
                s.setReal([vr["ag"]], [ag(t)])
                s.doStep(t, h)
                out[i] = s.getReal([vr["x"], vr["v"], vr["f"]])
            return out

        first = rerun()
        s.setFMUstate(state)
        second = rerun()
        restored = s.deSerializeFMUstate(blob)
        s.setFMUstate(restored)
        third = rerun()
        s.freeFMUstate(state)
        s.freeFMUstate(restored)
    assert np.array_equal(first, second)
    assert np.array_equal(first, third)
    assert np.abs(first[:, 0]).max() > 1e-4  # it moved


def test_serialized_state_moves_between_instances(floor):
    _, _, vr = floor
    with slave(floor, real={"x": 0.003}) as a, slave(floor) as b:
        for i in range(50):
            a.doStep(i * 1e-3, 1e-3)
        blob = a.serializeFMUstate(a.getFMUstate())
        st = b.deSerializeFMUstate(blob)
        b.setFMUstate(st)
        b.freeFMUstate(st)
        assert a.getReal([vr["x"], vr["v"], vr["f"]]) == b.getReal([vr["x"], vr["v"], vr["f"]])
        a.doStep(0.05, 1e-3)
        b.doStep(0.05, 1e-3)
        assert a.getReal([vr["x"], vr["v"]]) == b.getReal([vr["x"], vr["v"]])
        with pytest.raises(FMICallException):
            b.deSerializeFMUstate(blob[:-1])  # wrong size


def test_bad_calls_fail_cleanly(floor):
    _, _, vr = floor
    with slave(floor, init=False) as s:
        with pytest.raises(FMICallException):
            s.doStep(0.0, 1e-3)  # before initialization
        s.setupExperiment(startTime=0.0)
        s.enterInitializationMode()
        s.exitInitializationMode()
        with pytest.raises(FMICallException):
            s.getReal([9999])  # unknown value reference
        with pytest.raises(FMICallException):
            s.setReal([vr["f"]], [1.0])  # an output
        with pytest.raises(FMICallException):
            s.setReal([vr["x"]], [1.0])  # a state, after initialization
        with pytest.raises(FMICallException):
            s.setReal([vr["m"]], [1.0])  # a fixed parameter, after initialization
        with pytest.raises(FMICallException):
            s.getInteger([vr["x"]])  # wrong type
        with pytest.raises(FMICallException):
            s.setReal([vr["u"], 9999], [1.0, 2.0])  # nothing is changed
        with pytest.raises(FMICallException):
            s.doStep(0.5, 1e-3)  # not the FMU's time
        with pytest.raises(FMICallException):
            s.enterInitializationMode()  # wrong state
        # the instance still works
        assert s.getReal([vr["u"]]) == [0.0]
        s.doStep(0.0, 1e-3)
        s.terminate()
        with pytest.raises(FMICallException):
            s.doStep(1e-3, 1e-3)
        s.reset()
        s.setReal([vr["x"]], [0.01])  # settable again after reset
        s.setupExperiment(startTime=0.0)
        s.enterInitializationMode()
        s.exitInitializationMode()
        assert s.getReal([vr["x"]]) == [0.01]


def test_wrong_guid_is_rejected(floor):
    md, unzip, _ = floor
    s = FMU2Slave(
        guid="{00000000-0000-0000-0000-000000000000}",
        unzipDirectory=unzip,
        modelIdentifier=md.coSimulation.modelIdentifier,
        instanceName="bad",
    )
    with pytest.raises(Exception, match="instantiate"):
        s.instantiate()
    s.freeLibrary()


def reference_passive(x0, h, n, ag):
    """Single floor, passive MR damper (u = 0): solve_ivp, locating every x = 0 crossing.

    Inside each communication step ag is held (as the FMU does); between
    crossings sign(x) is a constant, so the right-hand side is smooth there.
    """

    def rhs(_t, y, a_g, sgn):
        x, v = y
        force = C0 * v + K0 * x + ALPHA0 * math.tanh(BETA * v + RHO0 * sgn)
        return [v, (-K * x - C * v - M * a_g - force) / M]

    def crossing(_t, y, _a_g, _sgn):
        return y[0]

    crossing.terminal = True
    y = np.array([x0, 0.0])
    out = np.empty((n, 2))
    crossings = 0
    for i in range(n):
        t, t_end, a_g = i * h, (i + 1) * h, ag(i * h)
        sgn = float(np.sign(y[0])) or float(np.sign(y[1]))
        while True:
            sol = solve_ivp(
                rhs,
                (t, t_end),
                y,
                args=(a_g, sgn),
                method="DOP853",
                rtol=1e-12,
                atol=1e-15,
                events=crossing if y[0] != 0.0 else None,
            )
            y = sol.y[:, -1]
            if sol.status == 1 and sol.t[-1] < t_end:  # crossed x = 0: switch the sign
                crossings += 1
                t = sol.t[-1]
                y = np.array([0.0, y[1]])
                sgn = float(np.sign(y[1]))
                # step just off the switching surface with the new sign
                sol = solve_ivp(
                    rhs,
                    (t, min(t + 1e-9, t_end)),
                    y,
                    args=(a_g, sgn),
                    method="DOP853",
                    rtol=1e-12,
                    atol=1e-15,
                )
                y = sol.y[:, -1]
                t = sol.t[-1]
                if t >= t_end:
                    break
                continue
            break
        out[i] = y
    return out, crossings


def test_passive_damper_matches_event_locating_reference(floor):
    """Passive damper (damper_mode 1, u ignored) under a held sinusoidal ground motion.

    RK4 with fixed sub-steps steps over the sign switch at x = 0 instead of
    locating it; the toolchain notes measured about 1e-5 relative error for a
    real force jump. Here the jump is alpha0 (tanh(rho0) - tanh(-rho0)) = 25 N
    and the sub-step 1e-4 s.
    """
    _, _, vr = floor
    x0, h, n = 0.002, 1e-2, 200
    ag = lambda t: 1.5 * math.sin(2 * math.pi * 2.0 * t)  # noqa: E731
    with slave(floor, integer={"damper_mode": 1}, real={"x": x0, "max_step": 1e-4}) as s:
        s.setReal([vr["u"]], [5.0])  # ignored in passive mode
        got = run(s, vr, n, h, ag)
    ref, crossings = reference_passive(x0, h, n, ag)
    assert crossings >= 6
    scale = np.abs(ref).max(axis=0)
    err = np.abs(got[:, :2] - ref).max(axis=0) / scale
    print(f"passive MR damper: {crossings} crossings, relative error x {err[0]:.2e}, v {err[1]:.2e}")
    assert err.max() < 1e-5
    # and the damper matters: without it the response differs far more than that
    with slave(floor, integer={"damper_mode": 0}, real={"x": x0, "max_step": 1e-4}) as s:
        free = run(s, vr, n, h, ag)
    assert (np.abs(free[:, :2] - ref).max(axis=0) / scale).min() > 1e-2


def test_directional_derivatives_match_analytic_jacobian(floor):
    """fmi2GetDirectionalDerivative of (der(x), der(v), f, drift, x, v) w.r.t. (x, v, inputs).

    The analytic Jacobian of Eqs. 3-70 and 3-78/3-79; d sign(x)/dx = 0 away from x = 0.
    """
    _, _, vr = floor
    x, v, u = 0.004, -0.03, 1.2
    with slave(floor, real={"x": x, "v": v}) as s:
        s.setReal([vr["u"], vr["x_below"], vr["ag"]], [u, 0.001, 0.4])
        unknowns = ["der(x)", "der(v)", "f", "drift", "x", "v"]
        knowns = ["x", "v", *INPUTS]
        jac = np.array(
            [s.getDirectionalDerivative([vr[n] for n in unknowns], [vr[k]], [1.0]) for k in knowns]
        ).T
        # an independent finite-difference check on the inputs (step mode: inputs settable)
        delta = 1e-6
        s.setReal([vr["u"]], [u + delta])
        f_plus, dv_plus = s.getReal([vr["f"], vr["der(v)"]])
        s.setReal([vr["u"]], [u - delta])
        f_minus, dv_minus = s.getReal([vr["f"], vr["der(v)"]])
    sech2 = 1.0 - math.tanh(BETA * v + (RHO0 + RHO1 * u)) ** 2  # sign(x) = +1
    df_dx = K0 + K1 * u
    df_dv = C0 + ALPHA0 * BETA * sech2 + C1 * u
    df_du = ALPHA0 * sech2 * RHO1 + H0 + C1 * v + K1 * x
    ref = np.zeros((6, 2 + len(INPUTS)))
    col = {k: i for i, k in enumerate(knowns)}
    ref[0, col["v"]] = 1.0
    ref[1, col["x"]] = (-K - df_dx) / M
    ref[1, col["v"]] = (-C - df_dv) / M
    ref[1, col["x_below"]] = K / M
    ref[1, col["v_below"]] = C / M
    ref[1, col["f_above"]] = 1.0 / M
    ref[1, col["ag"]] = -1.0
    ref[1, col["u"]] = -df_du / M
    ref[2, col["x"]], ref[2, col["v"]], ref[2, col["u"]] = df_dx, df_dv, df_du
    ref[3, col["x"]], ref[3, col["x_below"]] = 1.0, -1.0
    ref[4, col["x"]] = ref[5, col["v"]] = 1.0
    np.testing.assert_allclose(jac, ref, rtol=1e-12, atol=1e-12)
    assert (f_plus - f_minus) / (2 * delta) == pytest.approx(df_du, rel=1e-7)
    assert (dv_plus - dv_minus) / (2 * delta) == pytest.approx(-df_du / M, rel=1e-7)


def test_directional_derivative_rejects_bad_knowns(floor):
    _, _, vr = floor
    with slave(floor) as s:
        with pytest.raises(FMICallException):
            s.getDirectionalDerivative([vr["f"]], [vr["m"]], [1.0])  # a parameter
        with pytest.raises(FMICallException):
            s.getDirectionalDerivative([vr["u"]], [vr["x"]], [1.0])  # an input as unknown
