"""Hostile FMUs: a supervised run survives FMUs that crash, abort, hang, exit or lie.

``tests/fmus_c/Hostile.c`` is compiled here once per behaviour: a segfault, an
``abort()``, an endless loop, an ``_exit(0)``, an ``fmi2Fatal`` status and a
NaN output, in ``fmi2DoStep`` from its 300th call (t = 0.299 s) or in
``fmi2Instantiate``. Each runs beside a well-behaved FMU (the bouncing ball)
in a system of two cases: ``hostile`` (both FMUs) then ``calm`` (the hostile
one disabled). For each behaviour and both engines the table gives the exit
status, what ``run.json`` says, and the words its message must hold. The
output is ``y = t`` (``y' = 1``), so the rows kept are checked against it.
"""

from __future__ import annotations

import json
import os
import shlex
import subprocess
import time
import zipfile
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from _cfmus import HERE, build_c_fmus
from decosim.cli import main
from decosim.errors import FmuCrash

ENGINES = ["python", "native"]
TIMEOUT = 2.0  # fmu_timeout of these runs [s]
WHAT = {"segv": 1, "abort": 2, "hang": 3, "exit": 4, "fatal": 5, "nan": 6}
WHERE = {"instantiate": 1, "dostep": 2}
H, STOP = 0.001, 1.0
BLOCK = 128  # rows per record block of a 1001-row case (decosim.engine.plan.block_rows)

#: (where, what) -> (exit status, case status, words of the case's error, rows kept, the calm case runs)
DOSTEP = {
    "segv": (3, "failed", ["instance 'bad'", "fmi2DoStep", "SIGSEGV", "t = 0.299 s"], 2 * BLOCK, True),
    "abort": (3, "failed", ["instance 'bad'", "fmi2DoStep", "SIGABRT", "t = 0.299 s"], 2 * BLOCK, True),
    "hang": (3, "failed", ["instance 'bad'", "fmi2DoStep", "did not return within 2 s"], 2 * BLOCK, True),
    "exit": (3, "failed", ["instance 'bad'", "fmi2DoStep", "exit status 0", "t = 0.299 s"], 2 * BLOCK, True),
    "fatal": (3, "failed", ["fmi2DoStep", "fatal", "fmi2Fatal", "t = 0.299 s"], 300, True),
    "nan": (3, "failed", ["bad.y", "nan"], 300, False),  # diverged: the run stops there
}
#: Caught by the check before the run claims its folder (exit 2, nothing written).
INSTANTIATE = {
    "segv": "signal 11",
    "abort": "signal 6",
    "hang": "did not finish within",
    "exit": "exit status 0",
}


def _compile(out: Path, where: str, what: str, count: Path | None = None, switch: bool = False) -> Path:
    """``Hostile.c`` built to misbehave ``what`` in ``where``; ``switch``: only while ``crash`` > 0;
    ``count``: each ``fmi2Instantiate`` appends its process id to that file."""
    from fmpy import platform, sharedLibraryExtension

    from decosim.fmus.build import fmi_headers

    tag = f"Hostile-{where}-{what}" + ("-switch" if switch else "") + ("-count" if count else "")
    lib = out / f"{tag}{sharedLibraryExtension}"
    cc = shlex.split(os.environ.get("CC", "cc"))
    extra = (["-DHOSTILE_SWITCH"] if switch else []) + ([f'-DHOSTILE_COUNT="{count}"'] if count else [])
    cmd = [*cc, "-shared", "-fPIC", "-O2", "-std=c99", "-Wall", "-Werror", f"-I{fmi_headers()}", f"-I{HERE}",
           f"-DHOSTILE_WHERE={WHERE[where]}", f"-DHOSTILE_WHAT={WHAT[what]}", *extra, str(HERE / "Hostile.c"),
           "-o", str(lib), "-lm"]  # fmt: skip
    proc = subprocess.run(cmd, capture_output=True, text=True, check=False)
    assert proc.returncode == 0, f"{' '.join(cmd)}\n{proc.stderr}"
    fmu = out / f"{tag}.fmu"
    with zipfile.ZipFile(fmu, "w", zipfile.ZIP_DEFLATED) as z:
        z.write(HERE / ("HostileSwitch.xml" if switch else "Hostile.xml"), "modelDescription.xml")
        z.write(lib, f"binaries/{platform}/Hostile{sharedLibraryExtension}")
    return fmu


@pytest.fixture(scope="module")
def fmus(tmp_path_factory):
    out = tmp_path_factory.mktemp("hostile")
    built = {(w, k): _compile(out, w, k) for w in WHERE for k in WHAT if w == "dostep" or k in INSTANTIATE}
    built["ball"] = build_c_fmus(out)["Ball"]
    return built


def _system(tmp: Path, bad: Path, ball: Path) -> Path:
    path = tmp / "hostile.toml"
    path.write_text(
        f'name = "hostile"\n[simulation]\nstep = {H}\nstop = {STOP}\ncoupling_check = false\n'
        f"fmu_timeout = {TIMEOUT}\n"
        f'[[components]]\nname = "bad"\ntype = "fmu"\nfmu = "{bad}"\n'
        f'[[components]]\nname = "ball"\ntype = "fmu"\nfmu = "{ball}"\n'
        '[[cases]]\nname = "hostile"\n[[cases]]\nname = "calm"\ndisable = ["bad"]\n'
    )
    return path


def _run(tmp: Path, system: Path, engine: str, *extra: str) -> tuple[int, float]:
    out = tmp / "out"
    t0 = time.monotonic()
    code = main(["run", str(system), "--engine", engine, "--no-progress", "--no-figures", "--out", str(out),
                 *extra])  # fmt: skip
    return code, time.monotonic() - t0


@pytest.mark.parametrize("engine", ENGINES)
@pytest.mark.parametrize("what", list(DOSTEP))
def test_a_hostile_fmi2DoStep_fails_its_case_alone(fmus, tmp_path, engine, what, capsys):
    code_expected, status, words, rows, calm_runs = DOSTEP[what]
    code, _ = _run(tmp_path, _system(tmp_path, fmus["dostep", what], fmus["ball"]), engine)
    assert code == code_expected, capsys.readouterr().err
    info = json.loads((tmp_path / "out" / "run.json").read_text())
    assert info["status"] == "failed"
    case = info["cases"]["hostile"]
    assert case["status"] == status
    for w in words:
        assert w in case["error"], (w, case["error"])
        if what != "nan":
            assert w in info["error"], (w, info["error"])
    assert case["rows"] == rows
    frame = pd.read_parquet(tmp_path / "out" / case["file"])  # a valid file, whatever killed the child
    assert len(frame) == rows
    np.testing.assert_allclose(frame["bad.y"], np.arange(rows) * H, rtol=1e-6, atol=1e-9)  # y = t
    calm = info["cases"]["calm"]
    if calm_runs:  # the other case still ran, in a fresh process, to the end
        assert calm["status"] == "completed"
        assert calm["rows"] == round(STOP / H) + 1
    else:
        assert calm["status"] != "completed"
    if what == "hang":  # the watchdog ended it within fmu_timeout + 5 s
        assert case["seconds"] < TIMEOUT + 5.0


@pytest.mark.parametrize("engine", ENGINES)
@pytest.mark.parametrize("what", list(INSTANTIATE))
def test_a_hostile_fmi2Instantiate_is_refused_before_the_run(fmus, tmp_path, engine, what, capsys):
    code, seconds = _run(tmp_path, _system(tmp_path, fmus["instantiate", what], fmus["ball"]), engine)
    err = capsys.readouterr().err
    assert code == 2, err
    assert INSTANTIATE[what] in err and "Hostile-instantiate" in err
    assert not (tmp_path / "out" / "run.json").exists()  # nothing claimed
    if what == "hang":  # the check's child got fmu_timeout plus its start-up, not the default 60 s
        assert seconds < TIMEOUT + 3.0 + 15.0


@pytest.mark.parametrize("engine", ENGINES)
@pytest.mark.parametrize("what", list(INSTANTIATE))
def test_the_supervisor_itself_survives_a_hostile_fmi2Instantiate(fmus, engine, what):
    from decosim.fmu_unit import FmuUnit
    from decosim.master import Master
    from decosim.recording import MemoryRecorder
    from decosim.supervise import run_case

    master = Master([FmuUnit("bad", fmus["instantiate", what])], [], H, engine=engine)
    t0 = time.monotonic()
    with pytest.raises(FmuCrash) as err:
        run_case(master, 0.01, None, (), recorder=MemoryRecorder(), every=1, timeout=TIMEOUT)
    assert "instance 'bad'" in str(err.value) and "fmi2Instantiate" in str(err.value)
    said = {"segv": "SIGSEGV", "abort": "SIGABRT", "hang": "did not return", "exit": "exit status 0"}[what]
    assert said in str(err.value)
    assert time.monotonic() - t0 < TIMEOUT + 5.0


@pytest.mark.parametrize("engine", ENGINES)
def test_unsupervised_a_well_behaved_run_gives_the_same_rows(fmus, tmp_path, engine):
    """--no-supervise runs in this process; both give the ball's rows bit for bit."""
    system = _system(tmp_path, fmus["dostep", "fatal"], fmus["ball"])
    frames = []
    for extra in ((), ("--no-supervise",)):
        out = tmp_path / f"out{len(extra)}"
        args = ["--engine", engine, "--no-progress", "--no-figures", "--case", "calm", *extra]
        code = main(["run", str(system), *args, "--out", str(out)])
        assert code == 0
        info = json.loads((out / "run.json").read_text())
        frames.append(pd.read_parquet(out / info["cases"]["calm"]["file"]))
    pd.testing.assert_frame_equal(frames[0], frames[1])


@pytest.mark.parametrize("engine", ENGINES)
def test_a_campaign_run_with_a_crashing_fmu_fails_that_run_not_its_worker(fmus, tmp_path, engine):
    """:func:`decosim.campaign.runner.execute_run` (what each worker runs), on a reused assembly."""
    import tomllib

    from decosim.campaign.runner import execute_run

    table = tomllib.loads(_system(tmp_path, fmus["dostep", "segv"], fmus["ball"]).read_text())
    table["simulation"]["engine"] = engine
    rows = [execute_run(f"r{i}", json.dumps(table), None, str(tmp_path / f"r{i}"), False) for i in range(2)]
    for row in rows:  # this process (the worker) lived through both, on the same assembly
        assert row["status"] == "failed" and row["error_type"] == "FmuCrash"
        assert "SIGSEGV in fmi2DoStep" in row["error"]
    info = json.loads((tmp_path / "r1" / "run.json").read_text())
    assert info["cases"]["calm"]["status"] == "completed"


def test_fmu_timeout_and_supervise_are_read_and_checked(fmus, tmp_path):
    from decosim.errors import ConfigError
    from decosim.system import load_system

    path = _system(tmp_path, fmus["dostep", "fatal"], fmus["ball"])
    system = load_system(path)
    assert (system.supervise, system.fmu_timeout) == (True, TIMEOUT)
    text = path.read_text().replace(f"fmu_timeout = {TIMEOUT}", "fmu_timeout = 0\nsupervise = false")
    path.write_text(text)
    with pytest.raises(ConfigError, match=r"fmu_timeout.*(greater than 0|> 0)"):
        load_system(path)
    path.write_text(path.read_text().replace("fmu_timeout = 0\n", ""))
    assert load_system(path).supervise is False


# -- campaigns: the worker's instances are reused, a crash fails its run only ---------
def _counting(tmp: Path) -> tuple[Path, Path]:
    """A Hostile FMU that segfaults in fmi2DoStep only where ``crash`` > 0, and its instantiation log."""
    count = tmp / "instantiations.txt"
    return _compile(tmp, "dostep", "segv", count=count, switch=True), count


def _pids(count: Path) -> list[int]:
    return [int(line) for line in count.read_text().split()] if count.exists() else []


@pytest.mark.parametrize("engine", ENGINES)
def test_a_worker_instantiates_its_assembly_once_and_survives_a_crashing_run(fmus, tmp_path, engine):
    """:func:`~decosim.campaign.runner.execute_run` four times in this process (a worker), one crashing."""
    import tomllib

    from decosim.campaign.runner import execute_run

    bad, count = _counting(tmp_path)
    table = tomllib.loads(_system(tmp_path, bad, fmus["ball"]).read_text())
    table["simulation"]["engine"] = engine
    rows = []
    for i, crash in enumerate([0.0, 1.0, 0.0, 0.0]):  # a case-level value: the same assembly
        table["cases"][0]["parameters"] = {"bad": {"crash": crash}}
        rows.append(execute_run(f"r{i}", json.dumps(table), None, str(tmp_path / f"r{i}"), False))
    assert [r["status"] for r in rows] == ["completed", "failed", "completed", "completed"]
    assert rows[1]["error_type"] == "FmuCrash" and "SIGSEGV in fmi2DoStep" in rows[1]["error"]
    assert [r["assembly_reused"] for r in rows] == [False, True, True, True]
    pids = _pids(count)
    assert pids.count(os.getpid()) == 1, pids  # once, here: not once per run in each case's process
    assert len(pids) <= 2, pids  # besides: at most the pre-run check's child (its result is cached)
    for i in (0, 2, 3):  # each case started from a fresh instance: y = t from 0 again
        info = json.loads((tmp_path / f"r{i}" / "run.json").read_text())
        frame = pd.read_parquet(tmp_path / f"r{i}" / info["cases"]["hostile"]["file"])
        np.testing.assert_allclose(frame["bad.y"], np.arange(round(STOP / H) + 1) * H, rtol=1e-6, atol=1e-9)


def test_a_worker_with_a_hosted_fmu_survives_a_crash_of_its_host(fmus, tmp_path):
    """``isolate = true`` in a worker: each run's case hosts the FMU anew, a crashing run fails alone."""
    import tomllib

    from decosim.campaign.runner import execute_run

    bad, count = _counting(tmp_path)
    table = tomllib.loads(_system(tmp_path, bad, fmus["ball"]).read_text())
    table["components"][0]["isolate"] = True
    rows = []
    for i, crash in enumerate([0.0, 1.0, 0.0]):
        table["cases"][0]["parameters"] = {"bad": {"crash": crash}}
        rows.append(execute_run(f"r{i}", json.dumps(table), None, str(tmp_path / f"r{i}"), False))
    assert [r["status"] for r in rows] == ["completed", "failed", "completed"]
    assert rows[1]["error_type"] == "FmuCrash"
    said = "instance 'bad' killed its host process with SIGSEGV in fmi2DoStep at t = 0.299 s"
    assert said in rows[1]["error"], rows[1]["error"]
    assert [r["assembly_reused"] for r in rows] == [False, True, True]
    assert os.getpid() not in _pids(count)  # the binary never ran in the worker
    for i in (0, 2):
        info = json.loads((tmp_path / f"r{i}" / "run.json").read_text())
        frame = pd.read_parquet(tmp_path / f"r{i}" / info["cases"]["hostile"]["file"])
        np.testing.assert_allclose(frame["bad.y"], np.arange(round(STOP / H) + 1) * H, rtol=1e-6, atol=1e-9)


@pytest.mark.slow
def test_a_campaign_with_a_crashing_sweep_value_reuses_each_workers_instances(fmus, tmp_path):
    """On a local Dask cluster: the crashing variant fails alone, each worker instantiates once."""
    from decosim.campaign.runner import local_cluster, run_campaign

    bad, count = _counting(tmp_path)
    _system(tmp_path, bad, fmus["ball"])
    crash = [0, -1, 1, -2, -3, -4, 2, -5]  # distinct systems; above 0: a segfault at t = 0.299 s
    variant = '[[variants]]\nname = "v{}"\nparameters = {{ bad = {{ crash = {:.1f} }} }}\n'
    variants = "".join(variant.format(i, c) for i, c in enumerate(crash))
    path = tmp_path / "c.toml"
    path.write_text(f'name = "hostile-sweep"\n[base]\nsystem = "hostile.toml"\ncase = "hostile"\n{variants}'
                    "[run]\nmax_retries = 0\nbatch = 1\n")  # fmt: skip
    client, cluster = local_cluster(2)
    try:
        res = run_campaign(path, tmp_path / "out", client=client, progress=False)
    finally:
        client.close()
        cluster.close()
    idx = res.index.set_index("variant")
    for i, c in enumerate(crash):
        row = idx.loc[f"v{i}"]
        if c > 0:
            assert row.status == "failed" and row.error_type == "FmuCrash", row.error
            assert "instance 'bad'" in row.error and "SIGSEGV in fmi2DoStep" in row.error
        else:
            assert row.status == "completed", row.error
    workers = {int(w.rsplit(":", 1)[1]) for w in idx.worker}
    assert int(idx.assembly_reused.sum()) == len(crash) - len(workers)  # all but each worker's first
    pids = _pids(count)
    assert all(pids.count(w) == 1 for w in workers), (workers, pids)  # one instantiation per worker
    assert len(pids) <= 2 * len(workers), (workers, pids)  # besides: at most each worker's pre-run check


# -- isolate = true: one FMU hosted in a process of its own ---------------------------
def _isolated(path: Path, *names: str) -> Path:
    """The system file at ``path`` with ``isolate = true`` on the components called ``names``."""
    text = path.read_text()
    for n in names:
        text = text.replace(f'name = "{n}"\ntype = "fmu"\n', f'name = "{n}"\ntype = "fmu"\nisolate = true\n')
    path.write_text(text)
    return path


@pytest.mark.parametrize("supervise", [True, False])
@pytest.mark.parametrize("what", ["segv", "exit", "hang"])
def test_a_hosted_hostile_fmu_fails_its_case_alone(fmus, tmp_path, what, supervise, capsys):
    """Crash, exit or hang in the host: the case fails with the supervisor's words, this process lives on."""
    system = _isolated(_system(tmp_path, fmus["dostep", what], fmus["ball"]), "bad")
    code, _ = _run(tmp_path, system, "auto", *([] if supervise else ["--no-supervise"]))
    assert code == 3, capsys.readouterr().err
    info = json.loads((tmp_path / "out" / "run.json").read_text())
    case = info["cases"]["hostile"]
    said = {
        "segv": "killed its host process with SIGSEGV",
        "exit": "ended its host process with exit status 0",
        "hang": "did not return within 2 s (fmu_timeout; its host process was killed)",
    }[what]
    assert case["status"] == "failed" and info["status"] == "failed"
    assert case["error"] == f"case 'hostile': instance 'bad' {said} in fmi2DoStep at t = 0.299 s (step 299)"
    assert case["error"] in info["error"]
    assert case["rows"] == 300  # every row up to the crash: the case's own process saw it happen
    frame = pd.read_parquet(tmp_path / "out" / case["file"])
    np.testing.assert_allclose(frame["bad.y"], np.arange(300) * H, rtol=1e-6, atol=1e-9)
    assert case["engine"] == "python" and "isolate = true" in case["engine_note"]  # auto: said why
    assert info["cases"]["calm"]["status"] == "completed"  # the next case ran, to the end


@pytest.mark.parametrize("supervise", [True, False])
@pytest.mark.parametrize("what", ["abort", "fatal", "nan"])
def test_a_hosted_fmu_that_aborts_fails_or_diverges_ends_its_case_as_in_process(
    fmus, tmp_path, what, supervise, capsys
):
    """``abort()`` kills the host; ``fmi2Fatal`` and a NaN output come back as answers: the case ends
    with the words of the table above, every row up to it kept."""
    _, status, words, _, calm_runs = DOSTEP[what]
    if not supervise:  # fmi2Fatal is then an FMU error, as in process: said as its status, the run stops
        words, calm_runs = [w for w in words if w != "fmi2Fatal"], calm_runs and what != "fatal"
    system = _isolated(_system(tmp_path, fmus["dostep", what], fmus["ball"]), "bad")
    code, _ = _run(tmp_path, system, "auto", *([] if supervise else ["--no-supervise"]))
    assert code == 3, capsys.readouterr().err
    info = json.loads((tmp_path / "out" / "run.json").read_text())
    case = info["cases"]["hostile"]
    assert info["status"] == "failed" and case["status"] == status
    for w in words + (["killed its host process with SIGABRT"] if what == "abort" else []):
        assert w in case["error"], (w, case["error"])
    assert case["rows"] == 300
    frame = pd.read_parquet(tmp_path / "out" / case["file"])
    np.testing.assert_allclose(frame["bad.y"], np.arange(300) * H, rtol=1e-6, atol=1e-9)
    assert (info["cases"]["calm"]["status"] == "completed") == calm_runs


@pytest.mark.parametrize("what", ["segv", "hang"])
def test_a_hosted_fmu_whose_fmi2Instantiate_crashes_is_refused_before_the_run(fmus, tmp_path, what, capsys):
    """The same check before anything is claimed as for an FMU in process (exit 2)."""
    system = _isolated(_system(tmp_path, fmus["instantiate", what], fmus["ball"]), "bad")
    code, _ = _run(tmp_path, system, "auto")
    err = capsys.readouterr().err
    assert code == 2, err
    assert INSTANTIATE[what] in err and "Hostile-instantiate" in err
    assert not (tmp_path / "out" / "run.json").exists()


def test_run_systems_fmu_timeout_bounds_a_hosted_call_too(fmus, tmp_path):
    """``run_system(..., fmu_timeout=1)`` over the file's 2 s, unsupervised: the host is killed after 1 s."""
    from decosim.experiment import run_system

    system = _isolated(_system(tmp_path, fmus["dostep", "hang"], fmus["ball"]), "bad")
    out = tmp_path / "out"
    with pytest.raises(FmuCrash, match=r"instance 'bad' did not return within 1 s \(fmu_timeout; its host"):
        run_system(system, out, cases=["hostile"], figures=False, progress=False, log=lambda s: None,
                   supervise=False, fmu_timeout=1.0)  # fmt: skip
    assert json.loads((out / "run.json").read_text())["cases"]["hostile"]["status"] == "failed"


def test_the_native_engine_refuses_a_hosted_fmu_in_one_line(fmus, tmp_path):
    from decosim.errors import ConfigError
    from decosim.fmu_host import HostedFmu
    from decosim.master import Master

    with (
        Master([HostedFmu("ball", fmus["ball"])], [], H, engine="native") as m,
        pytest.raises(ConfigError) as err,
    ):
        m.run(0.01)
    assert str(err.value) == (
        "engine 'native' cannot run case 'nominal': unit 'ball': is hosted in its own process "
        "(isolate = true); the native kernel calls FMUs in its own address space"
    )


@pytest.mark.parametrize("supervise", [True, False])
def test_hosted_fmus_give_the_rows_of_fmus_in_process(fmus, tmp_path, supervise):
    """Ball and relay (Real, Integer and Boolean ports) hosted: the same rows as in process, bit for bit."""
    from _cfmus import build_c_fmus

    c = build_c_fmus(tmp_path)
    text = (
        'name = "pair"\n[simulation]\nstep = 0.01\nstop = 2.0\ncoupling_check = false\nengine = "python"\n'
        f'[[components]]\nname = "ball"\ntype = "fmu"\nfmu = "{c["Ball"]}"\nparameters = {{ e = 0.7 }}\n'
        f'[[components]]\nname = "relay"\ntype = "fmu"\nfmu = "{c["Relay"]}"\n'
        '[[connections]]\nfrom = "ball.h"\nto = "relay.u"\n'
        '[[connections]]\nfrom = "ball.bounces"\nto = "relay.bias"\n'
        '[[cases]]\nname = "a"\n[[cases]]\nname = "b"\nparameters = { ball = { h0 = 0.5 } }\n'
    )
    frames = {}
    for hosted in (False, True):
        path = tmp_path / f"pair{hosted}.toml"
        path.write_text(text)
        if hosted:
            _isolated(path, "ball", "relay")
        out = tmp_path / f"out{hosted}"
        args = ["run", str(path), "--no-progress", "--no-figures", "--out", str(out)]
        assert main([*args, *([] if supervise else ["--no-supervise"])]) == 0
        info = json.loads((out / "run.json").read_text())
        frames[hosted] = [pd.read_parquet(out / info["cases"][k]["file"]) for k in ("a", "b")]
    for a, b in zip(frames[False], frames[True], strict=True):
        assert len(a) == 201 and a["relay.count"].max() > 0  # the relay switched: the inputs went through
        pd.testing.assert_frame_equal(a, b, check_exact=True)
    assert not frames[False][0].equals(frames[False][1])  # the case's start value reached the host


@pytest.mark.parametrize("scheme", ["gauss-seidel", "jacobi"])
def test_hosted_floors_give_the_rows_of_floors_in_process(tmp_path, scheme):
    """Two Floor FMUs (direct feedthrough, input derivatives) hosted: the same rows, bit for bit."""
    from decosim.experiment import run_system
    from decosim.families.building.generator import building_system
    from decosim.system import parse_system

    frames = {}
    for hosted in (False, True):
        table = building_system(2, stop=0.2, controllers=False, cases="nominal", name="two")
        table["simulation"].update(engine="python", scheme=scheme)
        for c in table["components"]:
            if c["type"] == "fmu":
                c["isolate"] = hosted
        out = tmp_path / f"out{hosted}"
        run_system(parse_system(table), out, figures=False, progress=False, log=lambda s: None)
        info = json.loads((out / "run.json").read_text())
        assert info["status"] == "completed" and info["cases"]["nominal"]["engine"] == "python"
        frames[hosted] = pd.read_parquet(out / info["cases"]["nominal"]["file"])
    assert len(frames[True]) == 201 and frames[True]["floor2.x"].abs().max() > 1e-6  # it moved
    pd.testing.assert_frame_equal(frames[False], frames[True], check_exact=True)


def test_a_hosted_fmu_that_ends_the_run_ends_it_as_in_process(tmp_path):
    """``fmi2Discard`` with ``fmi2Terminated`` in the host: the run ends there (``ended``), as in process."""
    from _cfmus import build_c_fmus

    c = build_c_fmus(tmp_path)
    path = tmp_path / "stop.toml"
    path.write_text(
        'name = "stop"\n[simulation]\nstep = 0.01\nstop = 1.0\nengine = "python"\n'
        f'[[components]]\nname = "stopper"\ntype = "fmu"\nfmu = "{c["Stopper"]}"\n'
        "parameters = { t_end = 0.5 }\n"
    )
    _isolated(path, "stopper")
    assert main(["run", str(path), "--no-progress", "--no-figures", "--out", str(tmp_path / "out")]) == 0
    info = json.loads((tmp_path / "out" / "run.json").read_text())
    assert info["status"] == "ended"
    assert info["cases"]["nominal"]["ended_by"] == "stopper"
    assert info["cases"]["nominal"]["ended_at"] == pytest.approx(0.5)


def test_a_failed_input_set_in_the_host_fails_the_next_step_and_skips_it(tmp_path):
    """Input sets travel with the next call: a set the host refuses is the next step's error, that
    step is not made (the relay, at u = 1 >= hi, would switch on), and the host serves on."""
    from _cfmus import build_c_fmus
    from decosim.errors import FmuError
    from decosim.fmu_host import HostedFmu

    u = HostedFmu("relay", build_c_fmus(tmp_path)["Relay"])
    assert u.outputs == ("y", "count", "on")
    u.bind(["u"])
    try:
        u.initialize(0.0, 1.0)
        np.testing.assert_array_equal(u.get_outputs(), [0.0, 0, 0])  # off
        u.set_inputs(np.array([1.0]))  # made in the host
        u.set_inputs(np.array([1.0, 2.0]))  # one value too many: refused in the host
        with pytest.raises(FmuError, match=r"^relay: ValueError: .*broadcast"):
            u.do_step(0.0, 0.1)
        np.testing.assert_array_equal(u.get_outputs(), [0.0, 0, 0])  # the step was skipped
        u.do_step(0.0, 0.1)  # u = 1 from the first set: on, level 2, one switch
        np.testing.assert_array_equal(u.get_outputs(), [2.0, 1, 1])
        u.set_inputs(np.array([0.0]))
        u.do_step(0.1, 0.1)  # u = 0 <= lo: off again
        np.testing.assert_array_equal(u.get_outputs(), [0.0, 2, 0])
        u.set_inputs(np.array([1.0, 2.0]))  # held, never sent: terminate drops it
    finally:
        u.terminate()


def test_a_call_interrupted_while_the_host_hangs_leaves_a_fresh_host_for_the_next_run(fmus):
    """A signal's exception while the host is inside ``fmi2DoStep``: the hung host is dropped and the
    unit's next run gets a new one (it does not wait for the old answer)."""
    import signal

    from decosim.fmu_host import HostedFmu

    def interrupt(*_: object) -> None:
        raise KeyboardInterrupt

    u = HostedFmu("bad", fmus["dostep", "hang"], timeout=60.0)
    u.bind([])
    old = signal.signal(signal.SIGALRM, interrupt)
    try:
        u.initialize(0.0, STOP)
        signal.setitimer(signal.ITIMER_REAL, 1.0)
        with pytest.raises(KeyboardInterrupt):
            for k in range(round(STOP / H)):  # hangs from its 300th step
                u.do_step(k * H, H)
        signal.setitimer(signal.ITIMER_REAL, 0.0)
        t0 = time.monotonic()
        u.initialize(0.0, STOP)
        for k in range(3):
            u.do_step(k * H, H)
        assert u.get_outputs()[0] == pytest.approx(3 * H)  # y = t, in a new instance
        assert time.monotonic() - t0 < 30.0  # not the old host's fmu_timeout
    finally:
        signal.setitimer(signal.ITIMER_REAL, 0.0)
        signal.signal(signal.SIGALRM, old)
        u.terminate()


def test_isolate_is_checked(fmus, tmp_path):
    from decosim.errors import ConfigError
    from decosim.system import load_system

    path = _system(tmp_path, fmus["dostep", "segv"], fmus["ball"])
    text = path.read_text().replace(
        'name = "bad"\ntype = "fmu"\n', 'name = "bad"\ntype = "fmu"\nisolate = 1\n'
    )
    path.write_text(text)
    with pytest.raises(ConfigError, match=r"bad.*isolate.*(bool|true or false)"):
        load_system(path)


def test_a_binary_that_crashes_its_case_leaves_no_extracted_folder_behind(fmus, tmp_path, monkeypatch):
    import tempfile

    from decosim.fmi import archive

    scratch = tmp_path / "tmp"
    scratch.mkdir()
    monkeypatch.setattr(tempfile, "tempdir", str(scratch))  # where this process and its children
    monkeypatch.setenv("TMPDIR", str(scratch))  # make temporary folders
    bad = tmp_path / "bad.fmu"  # a path of its own: extracted afresh here
    bad.write_bytes(fmus["dostep", "segv"].read_bytes())
    code, _ = _run(tmp_path, _system(tmp_path, bad, fmus["ball"]), "native")
    assert code == 3
    made = {p for p in scratch.iterdir() if p.name.startswith("decosim-fmu-")}
    ours = {Path(f) for f, _ in archive._EXTRACTED.values()}
    # every extraction folder is this process's, removed at its exit: one the crashed case's
    # process had made itself would stay behind
    assert made and made <= ours
