"""``decosim export``: a self-contained SSP that FMPy and libcosim run closed-loop.

Every component becomes an FMU (plants with their case's parameters compiled
in, controllers as sampled law FMUs, the record as a table FMU), so each tool's
own master runs the whole loop with no parameter set. Both masters are Jacobi
with held inputs; decosim runs the archive with the same scheme, and the peak
inter-storey drifts of the three runs agree.
"""

from __future__ import annotations

import json
import subprocess
import sys
import zipfile
from pathlib import Path

import numpy as np
import pytest

from _runs import run_cases
from decosim.cli import main
from decosim.errors import ConfigError
from decosim.examples import EXAMPLES
from decosim.ssp import read_ssp
from decosim.ssp_export import export_ssp
from decosim.system import parse_system

STOP, H = 2.0, 1e-3
FLOORS = ("floor1", "floor2", "floor3")


def _table(stop: float = STOP):
    table = EXAMPLES["building-quick"][1]()
    table["simulation"].update(stop=stop, scheme="jacobi", inputs="hold")
    return table


def _fmus(table):
    from decosim.fmus import fmu_path

    return {
        c["name"]: fmu_path(c["fmu"].removeprefix("builtin:"))
        for c in table["components"]
        if c["type"] == "fmu"
    }


@pytest.fixture(scope="module")
def exported(tmp_path_factory):
    folder = tmp_path_factory.mktemp("ssp-export")
    table = _table()
    out = {}
    for case in ("passive", "semi-active"):
        res = export_ssp(table, folder / f"{case}.ssp", _fmus(table), case=case)
        assert res.case == case
        out[case] = res.ssp
    return out


def _peak_drifts(xs):
    x = [np.asarray(v, dtype=float) for v in xs]
    drifts = [x[0], x[1] - x[0], x[2] - x[1]]
    return np.array([np.max(np.abs(d)) for d in drifts])


def _decosim(ssp: Path):
    """``decosim run out.ssp`` (the archive alone: its annotation says Jacobi, hold)."""
    system = parse_system(read_ssp(ssp), source=ssp)
    assert (system.scheme, system.inputs, system.stop) == ("jacobi", "hold", STOP)
    run = next(iter(run_cases(system)[1].values()))
    return run


_TOL = {"passive": 1e-6, "semi-active": 1e-3}


@pytest.fixture
def fmpy_temp(tmp_path, monkeypatch):
    """FMPy's ``simulate_ssp`` leaves the archive it unzips in the temporary directory: the test's."""
    import tempfile

    monkeypatch.setattr(tempfile, "tempdir", str(tmp_path))


@pytest.mark.parametrize("case", ["passive", "semi-active"])
def test_fmpy_runs_the_exported_closed_loop(exported, case, fmpy_temp):
    """FMPy's row k holds the outputs after the step from t_k, i.e. at t_(k+1)."""
    from fmpy.ssp.simulation import simulate_ssp

    ours = _decosim(exported[case])
    res = simulate_ssp(str(exported[case]), stop_time=STOP, step_size=H)
    n = len(ours.time)
    theirs = [np.r_[0.0, res[f"{f}.x"]][:n] for f in FLOORS]  # at rest at t = 0
    expected = _peak_drifts([ours[f"{f}.x"] for f in FLOORS])
    np.testing.assert_allclose(_peak_drifts(theirs), expected, rtol=_TOL[case])


def test_the_exported_controllers_act(exported, fmpy_temp):
    """The semi-active archive's controllers change the response (else the test above is empty)."""
    from fmpy.ssp.simulation import simulate_ssp

    peaks = {
        c: _peak_drifts(
            [simulate_ssp(str(exported[c]), stop_time=STOP, step_size=H)[f"{f}.x"] for f in FLOORS]
        )
        for c in exported
    }
    assert np.all(np.abs(peaks["semi-active"] / peaks["passive"] - 1) > 3e-3)


_LIBCOSIM = r"""
import atexit, json, shutil, sys, tempfile, zipfile
from libcosimpy.CosimLogging import CosimLogLevel, log_output_level
log_output_level(CosimLogLevel.ERROR)
from libcosimpy.CosimEnums import CosimVariableType
from libcosimpy.CosimExecution import CosimExecution
from libcosimpy.CosimObserver import CosimObserver
ssp, stop, h, var = sys.argv[1], float(sys.argv[2]), float(sys.argv[3]), sys.argv[4]
folder = tempfile.mkdtemp()
atexit.register(shutil.rmtree, folder, True)
zipfile.ZipFile(ssp).extractall(folder)
ex = CosimExecution.from_ssp_file(folder, step_size=round(h * 1e9))  # nanoseconds
n = round(stop / h)
obs = CosimObserver.create_time_series(buffer_size=n + 10)
ex.add_observer(obs)
index = {i.name.decode(): i.index for i in ex.slave_infos()}
refs = {}
for f in sys.argv[5:]:
    vr = next(v.reference for v in ex.slave_variables(index[f]) if v.name.decode() == var)
    obs.start_time_series(index[f], vr, CosimVariableType.REAL)
    refs[f] = (index[f], vr)
assert ex.simulate_until(round(stop * 1e9))
out = {}
for f, (i, vr) in refs.items():
    # from step 1: libcosimpy trims a sample per step number 0 in the buffer it reads
    t, steps, x = obs.time_series_real_samples(i, vr, from_step=1, sample_count=n)
    out[f] = {"t": [v * 1e-9 for v in t], "x": list(x)}
print(json.dumps(out))
"""


def _libcosim(ssp: Path, stop: float, h: float, var: str, comps) -> dict:
    """``{component: {"t": ..., "x": var at t_1 ... t_n}}`` from libcosim, run in a child process."""
    pytest.importorskip("libcosimpy")
    proc = subprocess.run(
        [sys.executable, "-c", _LIBCOSIM, str(ssp), str(stop), str(h), var, *comps],
        capture_output=True,
        text=True,
        timeout=600,
        check=False,
    )
    assert proc.returncode == 0, proc.stderr[-2000:]
    return json.loads(proc.stdout.strip().splitlines()[-1])


def test_libcosim_runs_observer_based_control_as_decosim_does(tmp_path):
    """The observer benchmark (observers inside OISMC laws, plants starting off rest): libcosim starts
    its connections from the FMUs' start outputs, as decosim does, so the runs agree to rounding."""
    table = EXAMPLES["benchmark-observer"][1]()
    table["simulation"].update(stop=1.0, scheme="jacobi", inputs="hold")
    res = export_ssp(table, tmp_path / "obs.ssp", _fmus(table), case="one-shot, no fault")
    system = parse_system(read_ssp(res.ssp), source=res.ssp)
    ours = next(iter(run_cases(system)[1].values()))
    subs = ("sub1_os", "sub2_os", "sub3_os")
    got = _libcosim(res.ssp, system.stop, system.step, "x1", subs)
    for s in subs:
        x = np.asarray(ours[f"{s}.x1"])
        assert abs(x[0]) > 0.01  # off rest at the start
        np.testing.assert_allclose(got[s]["x"], x[1:], rtol=0, atol=1e-9 * np.max(np.abs(x)))


@pytest.mark.parametrize("case", ["passive", "semi-active"])
def test_libcosim_runs_the_exported_closed_loop(exported, case):
    """libcosim (in a child process, against a crash) starts from the FMUs' outputs, samples at t_k."""
    got = _libcosim(exported[case], STOP, H, "x", FLOORS)
    ours = _decosim(exported[case])
    t = np.asarray(got["floor1"]["t"])  # t_1 ... t_n
    np.testing.assert_allclose(t, ours.time[1:], atol=1e-9)
    theirs = _peak_drifts([got[f]["x"] for f in FLOORS])
    expected = _peak_drifts([ours[f"{f}.x"] for f in FLOORS])
    np.testing.assert_allclose(theirs, expected, rtol=_TOL[case])


def test_the_archive_has_every_component_and_no_system_connector(exported):
    import fmpy
    from lxml import etree

    with zipfile.ZipFile(exported["semi-active"]) as zf:
        names = set(zf.namelist())
        ssd = zf.read("SystemStructure.ssd")
    assert {f"resources/{c}.fmu" for c in ("ground", *FLOORS, "ctrl1", "ctrl2", "ctrl3")} <= names
    xsd = Path(fmpy.__file__).parent / "ssp" / "schema" / "SystemStructureDescription.xsd"
    schema = etree.XMLSchema(etree.parse(str(xsd)))
    doc = etree.fromstring(ssd)
    assert schema.validate(doc), schema.error_log
    ns = {"ssd": "http://ssp-standard.org/SSP1/SystemStructureDescription"}
    assert doc.find("ssd:System/ssd:Connectors", ns) is None
    with zipfile.ZipFile(exported["passive"]) as zf:
        assert not {"resources/ctrl1.fmu", "resources/ctrl1.ssv"} & set(zf.namelist())  # disabled


def test_parameter_values_are_compiled_in(exported, tmp_path):
    """The passive case's damper_mode = 1 is the start value FMPy's simulate_fmu starts from."""
    import fmpy
    from fmpy import read_model_description

    with zipfile.ZipFile(exported["passive"]) as zf:
        zf.extract("resources/floor1.fmu", tmp_path)
    fmu = tmp_path / "resources" / "floor1.fmu"
    md = read_model_description(str(fmu))
    start = {v.name: v.start for v in md.modelVariables}
    assert int(start["damper_mode"]) == 1 and float(start["c"]) == 7200.0
    res = fmpy.simulate_fmu(str(fmu), stop_time=0.01, step_size=H, output=["damper_mode"])
    assert res["damper_mode"][-1] == 1


def _extract(ssp: Path, name: str, folder: Path) -> Path:
    with zipfile.ZipFile(ssp) as zf:
        zf.extract(f"resources/{name}.fmu", folder)
    return folder / "resources" / f"{name}.fmu"


def test_controller_fmus_validate_and_run_alone(exported, tmp_path):
    """A law FMU alone follows the law: output at t_k from the inputs at t_k, held over the step."""
    import fmpy
    from fmpy.validation import validate_fmu

    from decosim.assembly import assemble

    fmus = {c: _extract(exported["semi-active"], c, tmp_path) for c in ("ctrl1", "ctrl2", "ctrl3")}
    for f in fmus.values():
        assert validate_fmu(str(f)) == []
    n = 20
    ts = np.arange(n + 1) * H
    x_in, v_in = 0.01 * np.sin(40 * ts), 0.3 * np.cos(25 * ts)
    inp = np.array(
        list(zip(ts, x_in, v_in, strict=True)), dtype=[("time", float), ("x", float), ("v", float)]
    )
    res = fmpy.simulate_fmu(
        str(fmus["ctrl1"]), stop_time=n * H, step_size=H, output_interval=H, input=inp, output=["u", "sigma"]
    )
    with assemble(parse_system(_table())) as asm:
        law = asm.unit("ctrl1").native_descriptor(None).law
        xc = np.array(law.x0, dtype=float)
        expected = []
        for k in range(n):
            u = np.array([x_in[k], v_in[k]])
            expected.append(law.evaluate_output(ts[k], xc, u))
            xc = law.evaluate_update(ts[k], H, xc, u)
    got_u = np.asarray(res["u"])
    # row k + 1 shows the output computed at t_k
    want = np.array([e[law.outputs.index("u")] for e in expected])
    np.testing.assert_allclose(got_u[1 : n + 1], want, rtol=1e-12, atol=1e-9)


def test_the_record_becomes_a_table_fmu(exported, tmp_path):
    """The table FMU interpolates the record linearly: after the step from t, its value at t + h."""
    import fmpy

    from decosim.records import load_record

    fmu = _extract(exported["passive"], "ground", tmp_path)
    res = fmpy.simulate_fmu(str(fmu), stop_time=0.5, step_size=H, output_interval=H)
    rec = load_record("builtin:elcentro-peer-180")
    t = np.asarray(res["time"])
    assert res["value"][0] == 0.0  # at rest before the first step
    np.testing.assert_allclose(
        res["value"][1:], np.interp(t[1:], rec.time, rec.values), rtol=1e-12, atol=1e-15
    )


def test_a_constant_fault_is_a_linear_transformation(tmp_path):
    table = _table(stop=0.1)
    res = export_ssp(table, tmp_path / "f.ssp", _fmus(table), case="70% fault floor 1")
    with zipfile.ZipFile(res.ssp) as zf:
        ssd = zf.read("SystemStructure.ssd").decode()
    from xml.etree import ElementTree as ET

    ns = {
        "ssd": "http://ssp-standard.org/SSP1/SystemStructureDescription",
        "ssc": "http://ssp-standard.org/SSP1/SystemStructureCommon",
    }
    cons = ET.fromstring(ssd).findall("ssd:System/ssd:Connections/ssd:Connection", ns)
    lt = {
        (c.get("startElement"), c.get("endElement"), c.get("endConnector")): c.find(
            "ssc:LinearTransformation", ns
        )
        for c in cons
    }
    assert float(lt[("ctrl1", "floor1", "u")].get("factor")) == pytest.approx(0.3)
    assert lt[("ctrl2", "floor2", "u")] is None


def test_a_windowed_fault_is_refused(tmp_path, capsys):
    table = _table(stop=0.1)
    table["cases"][3]["faults"][0]["start"] = 0.05
    with pytest.raises(ConfigError, match="not over the whole run"):
        export_ssp(table, tmp_path / "w.ssp", _fmus(table), case="70% fault floor 1")
    assert not (tmp_path / "w.ssp").exists()
    with pytest.raises(ConfigError, match="no case 'nope'"):
        export_ssp(table, tmp_path / "w.ssp", _fmus(table), case="nope")


def test_cli_exports_the_first_case_without_case(tmp_path, capsys):
    out = tmp_path / "b.ssp"
    assert main(["export", "building-quick", "--ssp", str(out)]) == 0
    said = capsys.readouterr().out
    assert "first case, 'no damper'" in said and out.is_file()
    assert (tmp_path / "b.controllers.toml").is_file()
    assert main(["export", "building-quick", "--case", "nope", "--ssp", str(out)]) == 2


def test_decosim_runs_the_archive_with_its_controllers_file(tmp_path):
    """The controllers file keeps the exported case by name and the exported components' signals."""
    out = tmp_path / "b.ssp"
    table = _table(stop=0.05)
    res = export_ssp(table, out, _fmus(table), case="passive")
    args = ["--no-figures", "--no-progress", "--out", str(tmp_path / "run")]
    assert main(["run", str(out), "--controllers", str(res.controllers), *args]) == 0
    import pandas as pd

    frame = pd.read_parquet(tmp_path / "run" / "cases")
    assert set(frame["case"]) == {"passive"}
    assert "floor1.drift" in frame.columns and "ctrl1.sigma" not in frame.columns
