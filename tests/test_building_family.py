"""The building family: criteria against hand-computed values, profiles, fault cases, figures, tables."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from decosim.errors import ConfigError
from decosim.families.building import (
    BuildingFamily,
    building_system,
    fault_cases,
    rayleigh_coefficients,
    storey_profile,
)
from decosim.families.building.metrics import CRITERIA, FrameRun, compute_metrics
from decosim.families.building.tables import metrics_table
from decosim.family import family_of

G = 9.80665
T = [0.0, 1.0, 2.0, 3.0]


def synthetic(geometry: str = "drift") -> FrameRun:
    """Two floors (m = 2, 1 kg; storey heights 2, 4 m), four samples, two cases.

    "none": no damper. "ctl": every response halved, dampers acting; values
    chosen so every criterion can be worked out by hand (see the test).
    """
    none = {
        "floor1.x": [0, 1, -2, 1],
        "floor1.v": [0, 2, 0, -1],
        "floor1.drift": [0, 1, -2, 1],
        "floor1.f": [0, 0, 0, 0],
        "floor1.shear": [0, 4, -6, 2],
        "floor1.u": [0, 0, 0, 0],
        "floor2.x": [0, 3, -1, 2],
        "floor2.v": [0, 1, 1, 0],
        "floor2.drift": [0, 2, 1, 1],
        "floor2.f": [0, 0, 0, 0],
        "floor2.shear": [0, 2, 2, 1],
        "floor2.u": [0, 0, 0, 0],
        "ctrl1.sigma": [0, 0, 0, 0],
        "ctrl1.u_ism": [0, 0, 0, 0],
    }
    ctl = {
        "floor1.x": [0, 0.5, -1, 0.5],
        "floor1.v": [0, 1, 0, -0.5],
        "floor1.drift": [0, 0.5, -1, 0.5],
        "floor1.f": [0, 1, -1, 0],
        "floor1.shear": [0, 2, -3, 1],
        "floor1.u": [0, 3, -2, 1],
        "floor2.x": [0, 1.5, -0.5, 1],
        "floor2.v": [0, 0.5, 0.5, 0],
        "floor2.drift": [0, 1, 0.5, 0.5],
        "floor2.f": [0, 0.5, 0.5, 0],
        "floor2.shear": [0, 1, 1, 0.5],
        "floor2.u": [0, 0, 0, 0],
        "ctrl1.sigma": [0, 0.2, 0.6, -0.4],
        "ctrl1.u_ism": [0, 1, 1, 1],
    }
    frames = []
    for name, cols in (("none", none), ("ctl", ctl)):
        df = pd.DataFrame({k: np.asarray(v, float) for k, v in cols.items()})
        df.insert(0, "time", T)
        df["case"] = name
        frames.append(df)
    meta = {
        "family": "building",
        "floors": ["floor1", "floor2"],
        "masses_kg": [2.0, 1.0],
        "storey_heights_m": [2.0, 4.0],
        "damper_geometry": geometry,
        "uncontrolled_case": "none",
    }
    return FrameRun(pd.concat(frames, ignore_index=True), meta, {"ctrl1": {"plant": "floor1", "beta": 0.5}})


def test_criteria_equal_hand_computed_values() -> None:
    m = compute_metrics(synthetic())
    assert list(m["case"]) == ["none", "none", "ctl", "ctl"]
    assert list(m["storey"]) == [1, 2, 1, 2]
    r = {(row.case, row.storey): row for row in m.itertuples()}
    n1, n2, c1, c2 = r["none", 1], r["none", 2], r["ctl", 1], r["ctl", 2]
    # drifts and drift ratios (h = 2 m, 4 m)
    assert n1.peak_drift_m == 2 and n2.peak_drift_m == 2
    assert n1.rms_drift_m == pytest.approx(math.sqrt(6 / 4)) and n2.rms_drift_m == pytest.approx(
        math.sqrt(6 / 4)
    )
    assert n1.peak_drift_ratio_m_per_m == 1.0 and n2.peak_drift_ratio_m_per_m == 0.5
    assert n1.rms_drift_ratio_m_per_m == pytest.approx(math.sqrt(1.5) / 2)
    assert n1.peak_displacement_m == 2 and n2.peak_displacement_m == 3
    # absolute accelerations: m_i a_i = V_{i+1} - V_i: floor 2 -[0,2,2,1], floor 1 [0,-1,4,-0.5]
    assert n2.peak_abs_accel_m_s2 == 2 and n2.rms_abs_accel_m_s2 == pytest.approx(1.5)
    assert n1.peak_abs_accel_m_s2 == 4 and n1.rms_abs_accel_m_s2 == pytest.approx(math.sqrt(17.25 / 4))
    # base shear sum m_i a_i = [0,-4,6,-2]
    assert n1.peak_base_shear_N == 6 and n1.rms_base_shear_N == pytest.approx(math.sqrt(14))
    assert n1.peak_storey_shear_N == 6 and n2.peak_storey_shear_N == 2
    # no damper: nothing from the devices
    assert n1.peak_damper_force_N == 0 and n1.peak_damper_power_W == 0 and n1.damper_energy_J == 0
    # dampers on the drift: storey 1 stroke x1, rate v1; storey 2 stroke drift2, rate v2 - v1
    assert c1.peak_damper_force_N == 1 and c2.peak_damper_force_N == 0.5
    assert (c1.damper_force_min_N, c1.damper_force_max_N) == (-1, 1)
    assert c1.peak_damper_stroke_m == 1 and c2.peak_damper_stroke_m == 1
    assert c1.peak_damper_power_W == 1 and c2.peak_damper_power_W == 0.25  # P = [0,1,0,0], [0,-.25,.25,0]
    assert c1.damper_energy_J == pytest.approx(1.0) and c2.damper_energy_J == pytest.approx(0.0)
    assert (c1.command_min_V, c1.command_max_V) == (-2, 3)
    assert c1.sliding_held_frac == 0.75  # |sigma| <= 0.5 at 3 of 4 points
    assert math.isnan(n1.sliding_held_frac)  # the ISM did not act
    # normalised criteria: every response of "ctl" is half that of "none"
    for j in ("J1_peak_drift_ratio", "J2_peak_accel", "J3_peak_base_shear", "J4_rms_drift_ratio"):
        assert c1._asdict()[f"{j}_norm"] == pytest.approx(0.5)
    assert c1.J5_rms_accel_norm == pytest.approx(0.5) and c1.J6_rms_base_shear_norm == pytest.approx(0.5)
    W = 3 * G
    assert c1.J11_peak_force_norm == pytest.approx(1 / W)
    assert c1.J12_peak_stroke_norm == pytest.approx(1 / 3)  # uncontrolled peak |x| = 3
    assert c1.J13_peak_power_norm == pytest.approx(1.25 / (2 * W))  # sum |P| = [0,1.25,.25,0], v_max 2
    assert c1.J14_mean_power_norm == pytest.approx(0.375 / (2 * W))
    # per-case criteria repeat on every storey row of the case
    assert c2.J1_peak_drift_ratio_norm == c1.J1_peak_drift_ratio_norm


def test_uncontrolled_case_has_normalised_criteria_exactly_one() -> None:
    m = compute_metrics(synthetic())
    none = m[m["case"] == "none"]
    for j in list(CRITERIA)[:6]:
        assert (none[f"{j}_norm"] == 1.0).all(), j
    assert (none["J11_peak_force_norm"] == 0.0).all()  # no device


def test_thesis_geometry_strokes_are_ground_relative() -> None:
    m = compute_metrics(synthetic("thesis"))
    c2 = m[(m["case"] == "ctl") & (m["storey"] == 2)].iloc[0]
    assert c2["peak_damper_stroke_m"] == 1.5  # |x2|, reading R3.10
    assert c2["peak_damper_power_W"] == 0.25  # f2 * v2 = [0,.25,.25,0]


def test_every_column_names_its_unit() -> None:
    m = compute_metrics(synthetic())
    units = ("_m", "_m_s", "_m_s2", "_N", "_W", "_J", "_V", "_m_per_m", "_norm", "_frac")
    plain = {"case", "storey", "floor", "instance", "max_abs_drift", "max_abs_x"}  # legacy names [m]
    assert all(c in plain or c.endswith(units) for c in m.columns), [
        c for c in m.columns if c not in plain and not c.endswith(units)
    ]


def test_table_prints_displacements_labelled_and_the_criteria() -> None:
    m = compute_metrics(synthetic())
    text = metrics_table(m)
    assert "displacement relative to the ground" in text and "Table 3-1" in text
    assert "drift ratio [%]" in text and "J1" in text and "J14" in text


def test_family_is_registered_and_named_by_meta() -> None:
    fam = family_of({"family": "building"})
    assert isinstance(fam, BuildingFamily) and fam.name == "building"
    assert building_system(2, cases="nominal")["meta"]["family"] == "building"


# -- generator: fault cases, profiles, geometry ---------------------------------------------------
@pytest.mark.parametrize("n", [1, 2, 3, 10, 100])
def test_fault_cases_are_named_for_what_they_fault(n: int) -> None:
    cases = {c["name"]: c for c in building_system(n, controllers=True)["cases"]}
    assert {"no damper", "passive", "semi-active", "70% fault floor 1", "100% failure floor 1"} <= set(cases)
    faulted = {name: sorted(int(f["target"][5:-2]) for f in c.get("faults", [])) for name, c in cases.items()}
    assert faulted["70% fault all floors" if n > 1 else "70% fault floor 1"] == list(range(1, n + 1))
    for name, floors in faulted.items():
        if name.startswith("70% fault floors 1-"):
            top = int(name.removeprefix("70% fault floors 1-"))
            assert floors == list(range(1, top + 1)) and top == max(2, math.ceil(n / 3)) < n
    keys = [
        (tuple(faulted[name]), tuple(f["K"] for f in c.get("faults", [])))
        for name, c in cases.items()
        if c.get("faults")
    ]
    assert len(set(keys)) == len(keys)  # no fault set repeated (n = 1, 2)
    if n == 3:  # the thesis's names
        assert [c[0] for c in fault_cases(3)][3:] == [
            "70% fault floor 1",
            "100% failure floor 1",
            "70% fault floors 1-2",
            "70% fault all floors",
        ]


def test_generated_building_defaults_to_the_storey_damper() -> None:
    table = building_system(5, cases="nominal")
    floors = [c for c in table["components"] if c["type"] == "fmu"]
    assert all(c["parameters"]["damper_geometry"] == 1 for c in floors)
    assert {c["parameters"]["k"] for c in floors} == {1.6e6}  # uniform, not the 3-floor pattern
    thesis = building_system(3, geometry="thesis", profile="thesis", cases="nominal")
    assert [c["parameters"]["damper_geometry"] for c in thesis["components"][1:4]] == [0, 0, 0]
    assert [c["parameters"]["k"] for c in thesis["components"][1:4]] == [1.6e6, 1.8e6, 1.6e6]
    with pytest.raises(ConfigError, match="geometry"):
        building_system(3, geometry="ground")


def test_tapered_and_csv_profiles(tmp_path: Path) -> None:
    tab = storey_profile(5, "tapered", taper=0.5)
    np.testing.assert_allclose(tab.stiffness_N_per_m, 1.6e6 * np.array([1, 0.875, 0.75, 0.625, 0.5]))
    np.testing.assert_allclose(tab.damping_N_s_per_m, 7.2e3 * np.array([1, 0.875, 0.75, 0.625, 0.5]))
    csv = tmp_path / "storeys.csv"
    csv.write_text(
        "mass_kg,stiffness_N_per_m,damping_N_s_per_m,height_m\n7000,2e6,8000,4.5\n5000,1e6,4000,3\n"
    )
    table = building_system(None, profile=csv, cases="nominal")
    f1, f2 = table["components"][1]["parameters"], table["components"][2]["parameters"]
    assert (f1["m"], f1["k"], f1["c"], f1["k_above"], f1["c_above"]) == (7000, 2e6, 8000, 1e6, 4000)
    assert (f2["m"], f2["k"], f2["c"]) == (5000, 1e6, 4000) and "k_above" not in f2
    assert table["meta"]["storey_heights_m"] == [4.5, 3.0]
    bad = tmp_path / "bad.csv"
    bad.write_text("mass_kg,stiffness_N_per_m\n7000,abc\n")
    with pytest.raises(ConfigError, match=r"bad.csv: row 2, column 'stiffness_N_per_m'"):
        storey_profile(None, bad, rayleigh=0.05)
    with pytest.raises(ConfigError, match="no damping_N_s_per_m"):
        storey_profile(None, _nodamp(tmp_path))


def _nodamp(tmp_path: Path) -> Path:
    p = tmp_path / "nodamp.csv"
    p.write_text("mass_kg,stiffness_N_per_m\n7000,2e6\n")
    return p


def test_rayleigh_damping_gives_the_ratio_in_modes_one_and_two() -> None:
    n, zeta = 6, 0.05
    tab = storey_profile(n, "tapered", rayleigh=zeta)
    m, k = np.array(tab.mass_kg), np.array(tab.stiffness_N_per_m)
    c, c_abs = np.array(tab.damping_N_s_per_m), np.array(tab.damping_abs_N_s_per_m)
    # assemble M, C, K of the shear building independently and take the state-space eigenvalues
    K = np.diag(k + np.append(k[1:], 0)) - np.diag(k[1:], 1) - np.diag(k[1:], -1)
    C = np.diag(c + np.append(c[1:], 0)) - np.diag(c[1:], 1) - np.diag(c[1:], -1) + np.diag(c_abs)
    Minv = np.diag(1 / m)
    A = np.block([[np.zeros((n, n)), np.eye(n)], [-Minv @ K, -Minv @ C]])
    lam = np.linalg.eigvals(A)
    lam = lam[lam.imag > 0]
    lam = lam[np.argsort(np.abs(lam))]
    ratios = -lam.real / np.abs(lam)
    np.testing.assert_allclose(ratios[:2], zeta, rtol=1e-9)
    a0, a1 = rayleigh_coefficients(m, k, zeta)
    np.testing.assert_allclose(c_abs, a0 * m)
    np.testing.assert_allclose(c, a1 * k)


# -- printed gains ----------------------------------------------------------------------------------
def test_printed_gains_are_the_thesis_numbers() -> None:
    from decosim.design.model import InterconnectedModel, SubsystemModel
    from decosim.design.registry import algorithm

    subs = [
        SubsystemModel(f"floor{i}", [[0, 1], [-596.6667, -3.2267]], [[0], [-1.667e-4]]) for i in (1, 2, 3)
    ]
    k32 = [r.gains["k"] for r in algorithm("3-2-printed")(subs)]
    np.testing.assert_allclose(np.vstack(k32), [[1049.3, 3.1], [1049.3, 3.1], [-3346.2, 239.4]])
    k34 = [r.gains["k"] for r in algorithm("3-4-printed")(subs)]
    np.testing.assert_allclose(np.vstack(k34), [[-8549.3, 144.4], [-8549.3, 144.4], [-3323.5, 79.2]])
    A = np.kron(np.eye(3), np.array([[0, 1], [-596.6667, -3.2267]]))
    model = InterconnectedModel.from_blocks(subs, A, np.kron(np.eye(3), np.array([[0], [-1.667e-4]])))
    rows = np.vstack([r.info["K_row"] for r in algorithm("3-6-printed")(model)])
    assert rows[0, 0] == pytest.approx(-11197)
    assert rows[2, 5] == pytest.approx(51)
    assert rows[1, 4] == pytest.approx(11562)
    with pytest.raises(ConfigError, match="3-floor building"):
        algorithm("3-2-printed")(subs[:2])


# -- figures people read ----------------------------------------------------------------------------
def test_figures_for_100_storeys_are_few_and_profiles(tmp_path: Path) -> None:
    n, nt = 100, 200
    t = np.arange(nt) * 0.01
    rng = np.random.default_rng(0)
    floors = [f"floor{i}" for i in range(1, n + 1)]
    frames = []
    for case, scale in (("no damper", 1.0), ("passive", 0.7), ("semi-active", 0.6)):
        cols = {"ground.value": np.sin(7 * t)}
        x = np.cumsum(rng.normal(size=(nt, n)) * scale * 1e-3, axis=0)
        v = np.gradient(x, t, axis=0)
        for i, fl in enumerate(floors):
            below = x[:, i - 1] if i else 0.0
            cols[f"{fl}.x"], cols[f"{fl}.v"] = x[:, i], v[:, i]
            cols[f"{fl}.drift"] = x[:, i] - below
            cols[f"{fl}.f"] = 0.0 if case == "no damper" else 1e3 * (x[:, i] - below)
            cols[f"{fl}.shear"] = 1e6 * (x[:, i] - below)
            cols[f"{fl}.u"] = 0.0 * t if case != "semi-active" else np.cos(t)
            if case == "semi-active":
                cols[f"ctrl{i + 1}.sigma"] = 0.1 * np.sin(t + i)
        df = pd.DataFrame(cols)
        df.insert(0, "time", t)
        df["case"] = case
        frames.append(df)
    meta = {"family": "building", "floors": floors, "masses_kg": [6000.0] * n, "damper_geometry": "drift"}
    designs = {f"ctrl{i}": {"plant": f"floor{i}", "beta": 0.05} for i in range(1, n + 1)}
    run = FrameRun(pd.concat(frames, ignore_index=True), meta, designs)
    fam = BuildingFamily()
    metrics = fam.metrics(run)
    seen: list[str] = []
    paths = fam.figures(run, metrics, tmp_path, seen.append)
    names = sorted(p.name for p in paths)
    assert [p.name for p in paths] == seen  # progress before every file
    assert len(paths) == 7  # ground, 3 time histories, envelopes, hysteresis, sliding (not one per floor)
    assert {"ground_motion.png", "envelopes.png", "hysteresis.png", "sliding.png"} <= set(names)
    assert all(p.stat().st_size > 5000 and p.read_bytes()[:4] == b"\x89PNG" for p in paths)
    text = fam.table(metrics)
    assert "100 storeys: showing 12" in text or "showing 13" in text
