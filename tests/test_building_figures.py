"""Building figures that do not hide a storey, mark fault onsets and carry the thesis's numbers."""

from __future__ import annotations

import json
from pathlib import Path

import matplotlib.axes
import numpy as np
import pandas as pd
import pytest

from decosim.families.building import BuildingFamily, building_system
from decosim.families.building.figures import draw_figures, shown_storeys
from decosim.families.building.generator import THESIS_CASES
from decosim.families.building.metrics import FrameRun


def test_small_buildings_show_every_storey_tall_ones_a_readable_selection() -> None:
    assert shown_storeys(1, None, "x") == [1]
    assert shown_storeys(3, None, "x") == [1, 2, 3]
    assert shown_storeys(6, None, "x") == [1, 2, 3, 4, 5, 6]
    metrics = pd.DataFrame(
        {"case": ["a"] * 100, "storey": range(1, 101), "peak_drift_m": np.r_[np.zeros(36), 1.0, np.zeros(63)]}
    )
    assert shown_storeys(100, metrics, "a") == [1, 37, 50, 100]  # first, largest peak, middle, top
    assert shown_storeys(7, None, "a") == [1, 4, 7]


def _three_storeys(cases: list[str], faults: dict[str, list[dict]]) -> FrameRun:
    """A 3-storey run whose largest drift is in storey 1 (a pick of 1, peak and top would hide storey 2)."""
    t = np.arange(300) * 0.01
    frames = []
    for j, case in enumerate(cases):
        cols = {"ground.value": np.sin(7 * t)}
        for i in range(1, 4):
            x = (4 - i) * 1e-2 * np.sin(3 * t + j) * (1 + 0.1 * j)
            fl = f"floor{i}"
            cols |= {f"{fl}.x": x, f"{fl}.v": np.gradient(x, t), f"{fl}.drift": x, f"{fl}.f": 1e3 * x,
                     f"{fl}.shear": 1e6 * x, f"{fl}.u": np.cos(t)}  # fmt: skip
        df = pd.DataFrame(cols)
        df.insert(0, "time", t)
        df["case"] = case
        frames.append(df)
    meta = {"family": "building", "floors": ["floor1", "floor2", "floor3"], "masses_kg": [6000.0] * 3,
            "damper_geometry": "thesis"}  # fmt: skip
    run = FrameRun(pd.concat(frames, ignore_index=True), meta, {})
    object.__setattr__(run, "info", {"faults": faults})  # what run.json holds (RunFolder.info)
    return run


@pytest.fixture
def drawn(monkeypatch: pytest.MonkeyPatch):
    """Every vertical line, plot label and title the figures draw (on new figures: none kept)."""
    from decosim.families import plotting

    monkeypatch.setattr(plotting, "_TEMPLATES", type(plotting._TEMPLATES)())
    seen: dict[str, list] = {"vlines": [], "labels": [], "titles": []}
    real_v, real_p, real_t = (
        matplotlib.axes.Axes.axvline,
        matplotlib.axes.Axes.plot,
        matplotlib.axes.Axes.set_title,
    )

    def axvline(self, x=0, *a, **k):
        seen["vlines"].append(float(x))
        return real_v(self, x, *a, **k)

    def plot(self, *a, **k):
        seen["labels"].append(k.get("label"))
        return real_p(self, *a, **k)

    def set_title(self, text, *a, **k):
        seen["titles"].append(str(text))
        return real_t(self, text, *a, **k)

    monkeypatch.setattr(matplotlib.axes.Axes, "axvline", axvline)
    monkeypatch.setattr(matplotlib.axes.Axes, "plot", plot)
    monkeypatch.setattr(matplotlib.axes.Axes, "set_title", set_title)
    return seen


def test_time_histories_of_three_storeys_show_storey_2_and_the_fault_onsets(tmp_path: Path, drawn) -> None:
    faults = {"fault": [{"target": "floor2.u", "kind": "step", "start": 1.25, "stop": None, "K": 1.0},
                        {"target": "floor1.u", "kind": "stuck", "start": 2.0, "stop": 2.5}]}  # fmt: skip
    run = _three_storeys(["semi-active", "fault"], faults)
    metrics = BuildingFamily().metrics(run)
    assert int(metrics.loc[metrics["peak_drift_m"].idxmax(), "storey"]) == 1
    draw_figures(run, metrics, tmp_path)
    assert "floor 2" in drawn["labels"] and "storey 2" in drawn["labels"]
    # one dashed line per fault per panel of the fault case's time history (5 panels), none elsewhere
    assert sorted(set(drawn["vlines"])) == [1.25, 2.0]
    assert drawn["vlines"].count(1.25) == drawn["vlines"].count(2.0) == 5


def test_a_time_history_drawn_on_a_kept_figure_is_the_one_a_new_figure_gives(tmp_path: Path) -> None:
    from decosim.families import plotting
    from decosim.families.building.figures import _time_history_figure

    faults = {"fault": [{"target": "floor2.u", "kind": "step", "start": 1.25, "stop": None, "K": 1.0}]}
    run = _three_storeys(["quiet", "fault", "again"], faults)
    floors = list(run.meta["floors"])

    def draw(case: str, folder: str) -> bytes:
        (tmp_path / folder).mkdir(exist_ok=True)
        return _time_history_figure(run, None, tmp_path / folder, floors, case, f"{case}.png").read_bytes()

    plotting._TEMPLATES.clear()
    kept = {c: draw(c, "kept") for c in ("quiet", "fault", "again")}  # one figure, filled three times
    assert len(plotting._TEMPLATES) == 1
    for case in ("quiet", "fault", "again"):
        plotting._TEMPLATES.clear()
        assert draw(case, case) == kept[case], case  # the same pixels as a figure of its own
    assert kept["quiet"] != kept["again"]  # (the cases' data differ)


def test_thesis_figures_3_7_to_3_16_are_numbered(tmp_path: Path, drawn) -> None:
    cases = [c[0] for c in THESIS_CASES]
    run = _three_storeys(cases, {})
    names = {p.name for p in draw_figures(run, BuildingFamily().metrics(run), tmp_path)}
    for num in (7, 8, 9, 10, 11, 12, 13, 14, 15, 16):
        tag = f"fig3-{num:02d}_"
        assert sum(n.startswith(tag) for n in names) == 1, (tag, sorted(names))
        assert any(t.startswith(f"Fig. 3-{num}:") for t in drawn["titles"]), num
    assert "fig3-14_peak_displacement_100pct_failure_floor_1.png" in names


def test_run_json_records_each_cases_faults(tmp_path: Path, floor_fmu) -> None:
    from decosim.experiment import run_system
    from decosim.system import parse_system

    table = building_system(2, stop=0.05)  # with controllers: the dampers' u is a connected input
    table["cases"] = [{"name": "no damper"}, {"name": "stuck", "faults": [
        {"target": "floor1.u", "kind": "stuck", "start": 0.02, "stop": 0.03}]}]  # fmt: skip
    table["faults"] = [{"target": "floor2.u", "kind": "step", "K": 0.5, "start": 0.01}]
    run_system(parse_system(table), tmp_path / "r", figures=False, progress=False)
    faults = json.loads((tmp_path / "r" / "run.json").read_text())["faults"]
    every = {"target": "floor2.u", "kind": "step", "start": 0.01, "stop": None, "K": 0.5}
    assert faults == {
        "no damper": [every],
        "stuck": [every, {"target": "floor1.u", "kind": "stuck", "start": 0.02, "stop": 0.03}],
    }


@pytest.mark.parametrize(
    ("signals", "expect"),
    [
        (["floor1.x"], {"time_history_00_no_damper.png"}),  # no drift: no storey criteria
        (["floor1.f"], {"time_history_00_no_damper.png"}),  # a force without its stroke: no hysteresis
        (["ground.value"], {"ground_motion.png", "time_history_00_no_damper.png"}),
        (["ctrl1.sigma"], set()),  # nothing of the storeys: no time history
    ],
)
def test_a_run_recording_a_few_signals_draws_the_figures_they_allow(
    tmp_path: Path, signals: list[str], expect: set[str]
) -> None:
    from decosim.experiment import run_system
    from decosim.system import parse_system

    table = building_system(3, stop=0.05, cases="thesis")
    table["record"] = {"signals": signals}
    table["cases"] = table["cases"][:1]  # "no damper"
    res = run_system(parse_system(table), tmp_path / "out", progress=False, log=lambda s: None)
    assert {p.name for p in res.figures} == expect
    assert "no storey criteria" in BuildingFamily().table(res.metrics)  # the summary says why
