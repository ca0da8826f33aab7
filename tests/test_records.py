"""Ground-motion records: built-in data, the shared CSV, the readers, RecordUnit.

Reference numbers come from the README of the 0.348 g El Centro record (its
"Checks" table, copied to src/decosim/data/records/README.md) and the comparison
with the PEER and Chopra versions.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

import decosim
from decosim.errors import RecordError
from decosim.master import Master
from decosim.records import (
    BUILTIN_RECORDS,
    G,
    Record,
    RecordUnit,
    builtin_record,
    load_record,
    read_at2,
    read_csv,
)

# the 0.348 g record ships inside the package (builtin:elcentro-1940-ns), so nothing skips
SHARED = Path(decosim.__file__).resolve().parent / "data" / "records" / "elcentro_1940_ns.csv"
SHA256 = "429b19617430dabadc0f360808ae352a5a3e63ba4c7453fa38387c36e7d5bbf8"


# -- built-in records --------------------------------------------------------------
def test_builtin_peer_rsn6_elc180() -> None:
    rec = builtin_record("elcentro-peer-180")
    assert len(rec.time) == 5372
    np.testing.assert_allclose(np.diff(rec.time), 0.01, atol=1e-12)
    assert rec.time[0] == 0.0
    assert rec.duration == pytest.approx(53.71)
    assert rec.peak / G == pytest.approx(0.2808, abs=5e-5)
    k = int(np.argmax(np.abs(rec.values)))
    assert rec.time[k] == pytest.approx(2.18)
    assert rec.values[k] < 0  # opposite polarity to the shared CSV (README)
    assert rec.values[k] == pytest.approx(-0.2808 * G, rel=2e-4)  # 2.754 m/s^2


def test_builtin_chopra() -> None:
    rec = builtin_record("elcentro-chopra")
    assert rec.duration == pytest.approx(31.18)
    np.testing.assert_allclose(np.diff(rec.time), 0.02, atol=1e-12)
    assert rec.peak / G == pytest.approx(0.3188, abs=5e-5)
    assert rec.values[int(np.argmax(np.abs(rec.values)))] < 0  # -0.3188 g, PEER polarity
    # the structdyn copy has the 1559 samples at 0.02 s plus a leading zero at t = 0
    assert len(rec.time) == 1560
    assert rec.values[0] == 0.0


def test_builtin_unknown_names_the_known_ones() -> None:
    with pytest.raises(RecordError, match="elcentro-peer-180"):
        builtin_record("kobe")
    assert set(BUILTIN_RECORDS) >= {"elcentro-peer-180", "elcentro-chopra"}
    rec = load_record("builtin:elcentro-peer-180", scale=0.5)
    assert rec.peak == pytest.approx(0.5 * builtin_record("elcentro-peer-180").peak)


# -- the shared CSV ----------------------------------------------------------------
@pytest.fixture(scope="module")
def shared() -> Record:
    return read_csv(SHARED)


def test_shipped_record_is_the_documented_file() -> None:
    import hashlib

    assert hashlib.sha256(SHARED.read_bytes()).hexdigest() == SHA256
    assert SHA256 in (SHARED.parent / "README.md").read_text()
    rec = builtin_record("elcentro-1940-ns")
    assert "elcentro-1940-ns" in BUILTIN_RECORDS
    np.testing.assert_array_equal(rec.values, read_csv(SHARED).values)
    assert rec.peak / G == pytest.approx(0.34874, abs=1e-5)


def test_shared_csv_matches_readme(shared: Record) -> None:
    assert len(shared.time) == 2688
    assert shared.time[0] == 0.0
    assert shared.duration == pytest.approx(53.74)
    np.testing.assert_allclose(np.diff(shared.time), 0.02, atol=1e-9)
    k = int(np.argmax(np.abs(shared.values)))
    assert shared.values[k] == pytest.approx(3.41995, abs=1e-5)  # positive, m/s^2
    assert shared.time[k] == pytest.approx(2.12)
    assert shared.peak / G == pytest.approx(0.34874, abs=1e-5)
    j = int(np.argmin(shared.values))
    assert shared.values[j] == pytest.approx(-2.62996, abs=1e-5)
    assert shared.time[j] == pytest.approx(2.44)
    assert shared.values.mean() == pytest.approx(0.00048, abs=1e-5)


def test_shared_csv_through_load_record_with_scale(shared: Record) -> None:
    rec = load_record(SHARED.name, base_dir=SHARED.parent, scale=0.1)
    np.testing.assert_allclose(rec.values, 0.1 * shared.values, rtol=1e-15)
    assert rec.peak == pytest.approx(0.341995, abs=1e-6)


# -- CSV units ---------------------------------------------------------------------
def _write(path: Path, header: str, rows: list[tuple[float, float]]) -> Path:
    path.write_text(header + "\n" + "".join(f"{t},{v}\n" for t, v in rows))
    return path


ROWS = [(0.0, 0.0), (0.02, 0.5), (0.04, -1.0)]


@pytest.mark.parametrize(
    ("header", "factor"),
    [
        ("time_s,accel_m_s2", 1.0),
        ("time,acc (m/s^2)", 1.0),
        ("time,a", 1.0),  # no units: m/s^2
        ("time,acc (g)", G),
        ("time_s,accel_g", G),
        ("time,g", G),
        ("time,acc cm/s2", 0.01),
        ("time,acc (gal)", 0.01),
    ],
)
def test_csv_units_from_header(tmp_path: Path, header: str, factor: float) -> None:
    rec = read_csv(_write(tmp_path / "r.csv", header, ROWS))
    np.testing.assert_array_equal(rec.time, [0.0, 0.02, 0.04])
    np.testing.assert_allclose(rec.values, np.array([0.0, 0.5, -1.0]) * factor, rtol=1e-15)


def test_csv_units_argument_overrides_header(tmp_path: Path) -> None:
    path = _write(tmp_path / "r.csv", "time_s,accel_m_s2", ROWS)
    rec = read_csv(path, units="g")
    np.testing.assert_allclose(rec.values, [0.0, 0.5 * 9.80665, -9.80665], rtol=1e-15)
    with pytest.raises(RecordError, match="unknown units"):
        read_csv(path, units="furlongs")


def test_csv_bad_cell_names_row_and_column(tmp_path: Path) -> None:
    path = tmp_path / "bad.csv"
    path.write_text("time_s,accel_m_s2\n0,0\n0.02,abc\n")
    with pytest.raises(RecordError, match=r"bad\.csv: line 3, column 'accel_m_s2'"):
        read_csv(path)


def test_csv_time_not_increasing(tmp_path: Path) -> None:
    path = _write(tmp_path / "t.csv", "time_s,accel_m_s2", [(0.0, 0.0), (0.02, 1), (0.02, 2)])
    with pytest.raises(RecordError, match=r"t\.csv: time column not strictly increasing"):
        read_csv(path)


# -- AT2 ---------------------------------------------------------------------------
def _at2(path: Path, values: list[float], npts: int | None = None, dt: float = 0.005) -> Path:
    npts = len(values) if npts is None else npts
    lines = [
        "PEER NGA STRONG MOTION DATABASE RECORD",
        "Test quake, 1/1/2000, Station X, 090",
        "ACCELERATION TIME SERIES IN UNITS OF G",
        f"NPTS=   {npts}, DT=   {dt:.4f} SEC",
    ]
    for i in range(0, len(values), 5):
        lines.append("".join(f"{v:15.7E}" for v in values[i : i + 5]))
    path.write_text("\n".join(lines) + "\n")
    return path


def test_at2_reader(tmp_path: Path) -> None:
    vals = [0.0, 0.01, -0.02, 0.03, 0.1, -0.25, 0.125, 0.0]  # 8 samples, 2 data lines
    rec = read_at2(_at2(tmp_path / "q.AT2", vals))
    np.testing.assert_allclose(rec.time, np.arange(8) * 0.005, atol=1e-15)
    np.testing.assert_allclose(rec.values, np.array(vals) * 9.80665, rtol=1e-7)
    assert rec.peak == pytest.approx(0.25 * 9.80665)
    # load_record picks the AT2 reader by suffix, case-insensitively
    rec2 = load_record("q.AT2", base_dir=tmp_path, scale=2.0)
    np.testing.assert_allclose(rec2.values, 2.0 * rec.values)


def test_missing_record_file(tmp_path: Path) -> None:
    with pytest.raises(RecordError, match=r"nope\.csv: record file not found"):
        load_record("nope.csv", base_dir=tmp_path)


# -- RecordUnit --------------------------------------------------------------------
def _tiny_record() -> Record:
    # irregular values on a 0.02 s grid, finishing at 0.1 s
    t = np.array([0.0, 0.02, 0.04, 0.06, 0.08, 0.10])
    v = np.array([0.0, 1.0, -2.0, 0.5, 3.0, -1.0])
    return Record(t, v, "tiny")


@pytest.mark.parametrize("h", [0.005, 0.01, 0.015])
def test_record_unit_interpolates_on_the_grid(h: float) -> None:
    rec = _tiny_record()
    stop = round(0.15 / h) * h
    unit = RecordUnit("ground", rec, h)
    res = Master([unit], [], h).run(stop)
    grid = np.arange(len(res.time)) * h
    expected = np.interp(grid, rec.time, rec.values, right=0.0)
    np.testing.assert_allclose(res["ground.value"], expected, rtol=0, atol=1e-12)
    # after the end of the record: the ground is at rest
    after = grid > 0.10 + 1e-9
    assert after.any()
    assert np.all(res["ground.value"][after] == 0.0)
    # and between samples it is really interpolated, not held
    mid = np.isclose(grid, 0.03)
    if mid.any():
        assert res["ground.value"][mid][0] == pytest.approx(-0.5)


def test_record_unit_scaled_record() -> None:
    rec = _tiny_record().scaled(-2.5)
    res = Master([RecordUnit("g", rec, 0.01)], [], 0.01).run(0.1)
    expected = -2.5 * np.interp(
        np.arange(11) * 0.01, [0, 0.02, 0.04, 0.06, 0.08, 0.1], [0.0, 1.0, -2.0, 0.5, 3.0, -1.0]
    )
    np.testing.assert_allclose(res["g.value"], expected, atol=1e-12)


def test_record_unit_rerun_restarts() -> None:
    unit = RecordUnit("g", _tiny_record(), 0.02)
    master = Master([unit], [], 0.02)
    first = master.run(0.1)["g.value"].copy()
    second = master.run(0.1)["g.value"]
    np.testing.assert_array_equal(first, [0.0, 1.0, -2.0, 0.5, 3.0, -1.0])
    np.testing.assert_array_equal(second, first)
