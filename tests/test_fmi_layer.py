"""The FMI layer on its own: step arithmetic, the description cache, the loader's seam, the log."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest
from fmpy.fmi1 import FMICallException

from decosim.errors import FmuError
from decosim.fmi import (
    FmuLog,
    is_multiple,
    load_slave,
    read_description,
    status_label,
    suggest_step,
)


@pytest.mark.parametrize(
    "d, h, span, expected",
    [
        (0.05, 0.12, 1.0, 0.1),  # multiples of 0.05 dividing 1: 0.05, 0.1, 0.2, 0.25, 0.5, 1
        (0.05, 0.03, 1.0, 0.05),  # none at or below h: the smallest that fits
        (0.05, 0.3, 1.0, 0.25),
        (0.3, 0.5, 1.0, 0.3),  # 0.3, 0.6, 0.9 do not divide 1: the internal step itself
    ],
)
def test_suggest_step_is_the_largest_fitting_multiple_not_above_h(d, h, span, expected) -> None:
    assert suggest_step(d, h, span) == pytest.approx(expected, rel=1e-12)


def test_is_multiple_tolerates_round_off_only() -> None:
    assert is_multiple(0.3, 0.1)  # 2.9999999999999996 steps
    assert is_multiple(1.0, 1.0)
    assert not is_multiple(0.05, 0.1)  # half a step is no multiple
    assert not is_multiple(0.31, 0.1)


def test_read_description_is_read_once_per_file_version(tmp_path: Path, floor_fmu: Path) -> None:
    path = tmp_path / "Floor.fmu"
    shutil.copyfile(floor_fmu, path)
    first = read_description(path, "here")
    assert read_description(path, "here") is first
    st = path.stat()
    os.utime(path, ns=(st.st_atime_ns, st.st_mtime_ns + 10**9))  # a rebuilt file
    again = read_description(path, "here")
    assert again is not first
    assert again.guid == first.guid


def test_load_slave_keeps_the_working_directory_when_the_binary_fails(
    tmp_path: Path, floor_fmu: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    bad = tmp_path / "bad.fmu"
    with zipfile.ZipFile(floor_fmu) as zin, zipfile.ZipFile(bad, "w") as zout:
        for item in zin.infolist():
            data = zin.read(item.filename)
            if item.filename.startswith("binaries/") and not item.is_dir():
                data = b"\x7fELF not a shared library" * 8
            zout.writestr(item, data)
    monkeypatch.chdir(tmp_path)
    md = read_description(bad, "sys.toml: components.f")
    with pytest.raises(FmuError, match=r"sys.toml: components.f: cannot load the binary of FMU .*bad.fmu"):
        load_slave(bad, md, "f", "sys.toml: components.f")
    assert Path.cwd() == tmp_path


def test_fmu_log_keeps_what_the_instance_said(floor_fmu: Path) -> None:
    md = read_description(floor_fmu, "here")
    log = FmuLog(size=3)
    fmu = load_slave(floor_fmu, md, "floor", "here", log, logging_on=True)
    try:
        m = next(v for v in md.modelVariables if v.name == "m")
        fmu.setupExperiment(None, 0.0, 1.0)
        mark = log.mark
        with pytest.raises(FMICallException) as info:
            fmu.setReal([m.valueReference], [-1.0])  # below the declared min = 1e-6
        assert status_label(info.value.status) == "error"
        said = log.since(mark)
        assert said[-1].startswith("[error] fmi2SetReal") and "'m'" in said[-1]
        assert "outside its declared range" in said[-1]
        assert log.mark >= 4 and len(log.since(0)) == 3  # instantiate, setup, set...: the last 3 kept
        assert log.says(mark) == "; the FMU says: " + " | ".join(said)
        assert log.since(log.mark) == [] and log.says(log.mark) == ""
    finally:
        fmu.freeInstance()


def test_status_label_names_fmi_statuses() -> None:
    assert [status_label(s) for s in range(6)] == ["ok", "warning", "discard", "error", "fatal", "pending"]
    assert status_label(7) == "7"


def test_parameter_checks_do_not_load_fmpys_binary_loader() -> None:
    code = (
        "import sys; from decosim.fmi import check_parameters, variable_info; "
        "print('fmpy.fmi2' in sys.modules, 'decosim.fmi.load' in sys.modules)"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.split() == ["False", "False"]


def _extract_in_child(path: str, queue) -> None:
    from decosim.fmi.archive import extract_once

    queue.put(extract_once(Path(path)))


@pytest.mark.parametrize("method", ["fork", "forkserver"])
def test_a_multiprocessing_child_removes_the_folders_it_extracted_and_only_those(
    tmp_path: Path, floor_fmu: Path, method: str
) -> None:
    import multiprocessing

    from decosim.fmi.archive import extract_once

    ours = Path(extract_once(floor_fmu))  # this process's folder, inherited by a forked child
    fmu = tmp_path / "floor.fmu"  # a path of its own: the child extracts it afresh
    shutil.copy(floor_fmu, fmu)
    ctx = multiprocessing.get_context(method)
    queue = ctx.Queue()
    child = ctx.Process(target=_extract_in_child, args=(str(fmu), queue))
    child.start()
    theirs = Path(queue.get(timeout=60))
    child.join(60)
    assert child.exitcode == 0 and theirs != ours
    assert not theirs.exists()  # the child left by os._exit: no atexit, its finalisers removed it
    assert (ours / "modelDescription.xml").is_file()  # the parent's folder is untouched
