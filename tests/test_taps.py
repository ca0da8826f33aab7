"""Metrics computed while a case is recorded (decosim.taps) are those of the case file read back."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
import pyarrow.parquet as pq
import pytest

import decosim.actuators as actuators
import decosim.families.building.metrics as building_metrics
from decosim.actuators import CommandRange, CommandTap, command_stats
from decosim.experiment import run_system
from decosim.families.building import building_system
from decosim.families.building.metrics import compute_metrics, layout
from decosim.families.building.streamed import BuildingTap
from decosim.rundir import ParquetRecorder, open_run
from decosim.system import parse_system
from test_building_family import synthetic


def _fed(tap, case: str, frame: pd.DataFrame, names: list[str], splits: list[int]):
    """``tap`` fed ``frame``'s rows in groups cut at ``splits``, as a recorder hands them over."""
    tap.begin(case, names)
    columns = frame[names].to_numpy(dtype=np.float64).T.copy()
    time = frame["time"].to_numpy(dtype=np.float64)
    for a, b in zip([0, *splits], [*splits, len(time)], strict=True):
        tap.add(columns[:, a:b], time[a:b])
    return tap.result()


@pytest.mark.parametrize("geometry", ["drift", "thesis"])
@pytest.mark.parametrize("splits", [[], [1], [2], [3], [1, 2, 3]])
def test_building_tap_gives_the_hand_computed_criteria(geometry: str, splits: list[int]) -> None:
    run = synthetic(geometry)
    names = list(run.columns)
    streamed = {c: _fed(BuildingTap(layout(run)), c, run.read_case(c), names, splits) for c in run.case_names}
    got = compute_metrics(run, streamed)
    ref = compute_metrics(run)  # the read-back, itself checked against hand values
    pd.testing.assert_frame_equal(got, ref, check_exact=False, rtol=1e-14, atol=1e-15)
    c1 = got[(got["case"] == "ctl") & (got["storey"] == 1)].iloc[0]
    assert c1.sliding_held_frac == 0.75  # |sigma| <= 0.5 at 3 of 4 points
    assert c1.peak_base_shear_N == 3 and c1.rms_base_shear_N == pytest.approx(math.sqrt(14) / 2)
    if geometry == "drift":  # P = [0, 1, 0, 0], [0, -.25, .25, 0]: energies 1, 0 (trapezoid rule)
        c2 = got[(got["case"] == "ctl") & (got["storey"] == 2)].iloc[0]
        assert c1.damper_energy_J == pytest.approx(1.0) and c2.damper_energy_J == pytest.approx(0.0)


def test_building_tap_without_masses_or_with_a_missing_column() -> None:
    run = synthetic()
    run.meta = {k: v for k, v in run.meta.items() if k != "masses_kg"}
    names = list(run.columns)
    streamed = {c: _fed(BuildingTap(layout(run)), c, run.read_case(c), names, [2]) for c in run.case_names}
    got = compute_metrics(run, streamed)
    pd.testing.assert_frame_equal(got, compute_metrics(run), check_exact=False, rtol=1e-14)
    assert got["peak_abs_accel_m_s2"].isna().all() and got["peak_base_shear_N"].isna().all()
    short = [n for n in names if n != "floor2.shear"]  # a recording without it: the file is read back
    assert _fed(BuildingTap(layout(run)), "ctl", run.read_case("ctl"), short, [2]) is None


def test_command_tap_counts_the_points_outside_the_range() -> None:
    t = np.arange(6.0)
    src = np.array([0.0, 1.0, 3.0, -2.0, 2.0, np.inf])
    frame = pd.DataFrame({"time": t, "ctrl.u": src, "plant.u": np.clip(2 * src + 1, 0, 5)})
    rs = [CommandRange("plant.u", 0.0, 5.0, "ctrl.u", factor=2.0, offset=1.0),  # demand 1, 3, 7, -3, 5, inf
          CommandRange("other.u", -1.0, 1.0, "missing.u")]  # fmt: skip
    tap = CommandTap(rs)
    rows = _fed(tap, "c", frame, ["ctrl.u", "plant.u"], [2, 5])
    assert rows == [{"case": "c", "input": "plant.u", "low": 0.0, "high": 5.0, "demand_min": -3.0,
                     "demand_max": math.inf, "saturated_frac": 3 / 6}]  # fmt: skip

    class Run:
        case_names = ("c",)

        def read_case(self, case, columns):
            return frame[["time", *[c for c in columns if c in frame.columns]]]

    assert command_stats(Run(), {"c": rs}) == rows  # the read-back gives the same row


def test_recorder_hands_every_row_to_its_taps_and_writes_the_same_file(tmp_path: Path) -> None:
    class Keep:
        rows, failed = 0, None

        def begin(self, case, names):
            self.parts = []

        def add(self, columns, time):
            assert all(c.flags.c_contiguous for c in columns)
            self.parts.append((columns.copy(), time.copy()))
            self.rows += len(time)

        def result(self):
            return np.hstack([p[0] for p in self.parts]), np.concatenate([p[1] for p in self.parts])

    rng = np.random.default_rng(3)
    rows = rng.standard_normal((5000, 3))
    keep = Keep()
    files = []
    for name, taps in (("with", [keep]), ("without", [])):
        rec = ParquetRecorder(tmp_path / f"{name}.parquet", "float32", row_group_bytes=4096, taps=taps)
        rec.begin("c", ["a", "b", "c"], 0.0, 0.01, len(rows))
        for k in range(0, len(rows), 700):
            rec.write(rows[k : k + 700])
        rec.end(True)
        files.append(rec.path.read_bytes())
        if taps:
            [(columns, time)] = rec.tap_results()
    assert files[0] == files[1] and rec.row_groups > 3  # the taps change nothing in the file
    table = pq.read_table(tmp_path / "with.parquet")
    for j, n in enumerate("abc"):  # the values as stored (float32), every row once, in order
        assert np.array_equal(columns[j], table.column(n).to_numpy())
        assert np.array_equal(columns[j], rows[:, j].astype(np.float32))
    assert np.array_equal(time, table.column("time").to_numpy())


@pytest.fixture
def read_backs(monkeypatch: pytest.MonkeyPatch) -> list[str]:
    """The cases whose files the metrics read back (building criteria or command counts)."""
    seen: list[str] = []
    for mod, name in ((building_metrics, "_case_metrics"), (actuators, "_chunk_stats")):
        orig = getattr(mod, name)

        def spy(run, case, *a, _orig=orig, **k):
            seen.append(case)
            return _orig(run, case, *a, **k)

        monkeypatch.setattr(mod, name, spy)
    return seen


def _entry(out: Path, case: str) -> Any:
    """The case's entry in run.json, as attributes."""
    import json
    from types import SimpleNamespace

    return SimpleNamespace(**json.loads((out / "run.json").read_text())["cases"][case])


def _reference(out: Path) -> pd.DataFrame:
    """The metrics of the run folder ``out`` read back from its case files."""
    run = open_run(out)
    return compute_metrics(run)


def test_a_run_s_metrics_come_from_its_taps_and_equal_the_read_back(tmp_path: Path, read_backs) -> None:
    system = parse_system(building_system(3, stop=20.0, cases="thesis"))  # two row groups
    cases = [system.cases[1].name, system.cases[3].name]
    res = run_system(system, tmp_path / "r", cases=cases, figures=False, progress=False, log=lambda s: None)
    assert read_backs == []  # no case file was read for the metrics
    ref = _reference(tmp_path / "r")
    assert read_backs == cases
    pd.testing.assert_frame_equal(res.metrics[list(ref.columns)], ref, check_exact=False, rtol=1e-13)
    run = open_run(tmp_path / "r")
    assert pq.ParquetFile(run.cases[cases[0]].file).num_row_groups == 2
    ranges = {c: [CommandRange(f"floor{i}.u", 0.0, 2.25, f"ctrl{i}.u") for i in (1, 2, 3)] for c in cases}
    assert {c.metrics for c in [_entry(tmp_path / "r", n) for n in cases]} == {"recorded"}
    counts = pd.DataFrame(command_stats(run, ranges))
    assert (res.metrics["u_demand_max"].to_numpy() == counts["demand_max"].to_numpy()).all()


def test_a_tap_that_fails_or_cannot_serve_leaves_the_metrics_to_the_read_back(
    tmp_path: Path, read_backs, monkeypatch: pytest.MonkeyPatch
) -> None:
    def broken(self, columns, time):
        raise ValueError("no")

    add = BuildingTap.add
    monkeypatch.setattr(BuildingTap, "add", broken)
    system = parse_system(building_system(2, stop=0.5, cases="thesis"))
    one = [system.cases[1].name]
    res = run_system(system, tmp_path / "a", cases=one, figures=False, progress=False, log=lambda s: None)
    assert read_backs == one  # its criteria read back; its command counts streamed
    assert _entry(tmp_path / "a", one[0]).metrics == "read back from the case file (family: ValueError: no)"
    ref = _reference(tmp_path / "a")
    pd.testing.assert_frame_equal(res.metrics[list(ref.columns)], ref)
    monkeypatch.setattr(BuildingTap, "add", add)
    table = building_system(2, stop=0.5, cases="thesis")
    table.setdefault("record", {})["signals"] = ["floor1.*", "floor2.x", "floor2.v", "ctrl*.*"]
    read_backs.clear()
    res = run_system(parse_system(table), tmp_path / "b", cases=one, figures=False, progress=False,
                     log=lambda s: None)  # fmt: skip
    assert one[0] in read_backs
    why = "family: the recorded signals are not all it needs"
    assert _entry(tmp_path / "b", one[0]).metrics == f"read back from the case file ({why})"
    ref = _reference(tmp_path / "b")
    pd.testing.assert_frame_equal(res.metrics[list(ref.columns)], ref)
