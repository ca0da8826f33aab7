"""An FMU whose binary cannot run is refused before a run claims its folder (exit 2, nothing written).

Each broken FMU is the built Floor FMU with one targeted change, so the problem is
known by construction; ``decosim run`` must exit 2 naming the FMU, with no
``run.json`` and nothing in the output folder, instead of failing when the first
case starts.
"""

from __future__ import annotations

import subprocess
import zipfile
from pathlib import Path

import pytest

from _foreign import system_toml
from decosim.cli import main
from decosim.errors import FmuError
from decosim.fmus import inspect as fmu_inspect
from decosim.fmus._trial import FMI2_CS_FUNCTIONS

SO = "binaries/linux64/Floor.so"


def _rewrite(src: Path, dst: Path, change=None, extra: dict[str, bytes] | None = None, stored=False) -> Path:
    comp = zipfile.ZIP_STORED if stored else zipfile.ZIP_DEFLATED
    with zipfile.ZipFile(src) as zin, zipfile.ZipFile(dst, "w", comp) as zout:
        for info in zin.infolist():
            data = zin.read(info.filename)
            data = change(info.filename, data) if change is not None else data
            if data is not None:
                zout.writestr(info.filename, data)
        for name, data in (extra or {}).items():
            zout.writestr(zipfile.ZipInfo(name), data)
    return dst


def _stub_binary(tmp_path: Path, instantiate: str) -> bytes:
    """A shared object exporting every FMI 2.0 CS function, with the given fmi2Instantiate body."""
    lines = ["#include <stddef.h>"]
    for f in FMI2_CS_FUNCTIONS:
        if f == "fmi2GetVersion":
            lines.append('const char *fmi2GetVersion(void) { return "2.0"; }')
        elif f == "fmi2GetTypesPlatform":
            lines.append('const char *fmi2GetTypesPlatform(void) { return "default"; }')
        elif f == "fmi2Instantiate":
            lines.append(f"void *fmi2Instantiate(void) {{ {instantiate} }}")
        else:
            lines.append(f"int {f}(void) {{ return 0; }}")
    c = tmp_path / "stub.c"
    c.write_text("\n".join(lines) + "\n")
    so = tmp_path / "stub.so"
    subprocess.run(["gcc", "-shared", "-fPIC", "-o", str(so), str(c)], check=True, capture_output=True)
    return so.read_bytes()


def _wrong_guid(name: str, data: bytes) -> bytes:
    if name != "modelDescription.xml":
        return data
    text = data.decode()
    start = text.index('guid="') + 6
    return (text[:start] + "{00000000-0000-0000-0000-000000000000}" + text[text.index('"', start) :]).encode()


def _crc_error(fmu: Path) -> Path:
    with zipfile.ZipFile(fmu) as zf:
        info = zf.getinfo(SO)
    raw = bytearray(fmu.read_bytes())
    n = int.from_bytes(raw[info.header_offset + 26 : info.header_offset + 28], "little")
    e = int.from_bytes(raw[info.header_offset + 28 : info.header_offset + 30], "little")
    raw[info.header_offset + 30 + n + e + info.file_size // 2] ^= 0x20
    fmu.write_bytes(bytes(raw))
    return fmu


def _broken(kind: str, floor: Path, tmp: Path) -> Path:
    fmu = tmp / f"{kind}.fmu"
    if kind == "wrong-guid":
        return _rewrite(floor, fmu, _wrong_guid)
    if kind == "no-binary":
        return _rewrite(floor, fmu, lambda n, d: None if n == SO else d)
    if kind == "unloadable":
        return _rewrite(floor, fmu, lambda n, d: b"\x7fELF garbage" * 50 if n == SO else d)
    if kind == "crc":
        return _crc_error(_rewrite(floor, fmu, stored=True))
    if kind == "escaping":
        return _rewrite(floor, fmu, extra={"../decosim-evil.txt": b"x"})
    if kind == "crash":
        stub = _stub_binary(tmp, "volatile int *p = NULL; *p = 1; return NULL;")
        return _rewrite(floor, fmu, lambda n, d: stub if n == SO else d)
    if kind == "null":
        stub = _stub_binary(tmp, "return NULL;")
        return _rewrite(floor, fmu, lambda n, d: stub if n == SO else d)
    raise AssertionError(kind)


#: Kind of damage -> what the error must say.
DAMAGE = {
    "wrong-guid": "GUID",
    "no-binary": "no binary for this platform",
    "unloadable": "does not load",
    "crc": "corrupt",
    "escaping": "escapes the extraction folder",
    "crash": "crashed the trial process",
    "null": "fmi2Instantiate failed",
}


@pytest.fixture
def cache(tmp_path, monkeypatch) -> Path:
    """A decosim cache of its own (the FMUs it builds are linked from the shared one)."""
    folder = tmp_path / "cache"
    monkeypatch.setenv("DECOSIM_CACHE", str(folder))
    return folder


@pytest.mark.parametrize("kind", list(DAMAGE))
def test_broken_fmu_is_exit_2_with_nothing_claimed(kind, floor_fmu, tmp_path, cache, capsys):
    fmu = _broken(kind, floor_fmu, tmp_path)
    system = tmp_path / "one.toml"
    system.write_text(system_toml("builtin:elcentro-1940-ns", str(fmu)))
    out = tmp_path / "out"
    assert main(["run", str(system), "--out", str(out), "--no-progress", "--no-figures"]) == 2
    err = capsys.readouterr().err
    assert DAMAGE[kind] in err and str(fmu) in err and "(floor1)" in err, err
    assert not out.exists() or list(out.iterdir()) == []
    assert not (cache / "checked").exists() or list((cache / "checked").iterdir()) == []


def test_each_distinct_fmu_is_checked_once_and_remembered(floor_fmu, tmp_path, cache, monkeypatch):
    started: list[Path] = []
    real = fmu_inspect._start_trial

    def counting(path: Path, instantiate_only: bool = False):
        started.append(path)
        return real(path, instantiate_only)

    monkeypatch.setattr(fmu_inspect, "_start_trial", counting)
    a = tmp_path / "a.fmu"
    a.write_bytes(floor_fmu.read_bytes())
    b = _rewrite(floor_fmu, tmp_path / "b.fmu")
    fmu_inspect.check_binaries({a: "x.floor1", b: "x.floor2"})
    assert sorted(started) == [a, b]
    fmu_inspect.check_binaries({a: "x.floor1", b: "x.floor2"})  # remembered: no child started
    assert len(started) == 2
    _rewrite(floor_fmu, a, _wrong_guid)  # a new version of a.fmu is checked again
    with pytest.raises(FmuError, match=r"x\.floor1: FMU .*a\.fmu.*GUID"):
        fmu_inspect.check_binaries({a: "x.floor1", b: "x.floor2"})
    assert started[2:] == [a]


def test_a_hanging_instantiate_times_out(floor_fmu, tmp_path, cache):
    stub = _stub_binary(tmp_path, "for (;;) {} return NULL;")
    fmu = _rewrite(floor_fmu, tmp_path / "hang.fmu", lambda n, d: stub if n == SO else d)
    with pytest.raises(FmuError, match="did not finish within 3 s"):
        fmu_inspect.check_binaries({fmu: "x.floor1"}, timeout=3.0)


@pytest.mark.parametrize("body", ["__builtin_trap(); return NULL;", "for (;;) {} return NULL;"])
def test_a_trial_that_crashes_or_hangs_leaves_no_folder_behind(floor_fmu, tmp_path, cache, monkeypatch, body):
    import tempfile

    stub = _stub_binary(tmp_path, body)
    fmu = _rewrite(floor_fmu, tmp_path / "bad.fmu", lambda n, d: stub if n == SO else d)
    scratch = tmp_path / "tmp"
    scratch.mkdir()
    monkeypatch.setattr(tempfile, "tempdir", str(scratch))  # where this process and the trial
    monkeypatch.setenv("TMPDIR", str(scratch))  # make temporary folders
    with pytest.raises(FmuError, match=r"crashed the trial process|did not finish within 3 s"):
        fmu_inspect.check_binaries({fmu: "x.floor1"}, timeout=3.0)
    assert list(scratch.iterdir()) == []  # the extraction folder went with the trial

