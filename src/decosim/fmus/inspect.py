"""Read and check FMUs, with one clear error naming the file for each problem."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import zipfile
from collections.abc import Mapping
from pathlib import Path
from xml.etree import ElementTree

from decosim.errors import FmuError

__all__ = ["CHECK_TIMEOUT", "check_binaries", "read_fmu", "validate"]


def _platform_binary(identifier: str) -> str:
    import fmpy

    return f"binaries/{fmpy.platform}/{identifier}{fmpy.sharedLibraryExtension}"


def read_fmu(path: str | Path, where: str = ""):
    """Read the model description of an FMI 2.0 Co-Simulation FMU.

    The archive is checked from its zip directory first
    (:func:`decosim.archive.check_archive`: entry names, sizes, ratios), so a
    zip bomb or an entry that would escape the extraction folder is refused
    before anything is decompressed.

    Parameters
    ----------
    path : str or Path
        The ``.fmu`` file.
    where : str, optional
        Where the path came from (e.g. ``"system.toml: components.floor1.fmu"``);
        it is put in front of error messages.

    Returns
    -------
    fmpy.model_description.ModelDescription
        The parsed description.

    Raises
    ------
    FmuError
        If the file is missing, not a zip archive, refused by the archive
        checks, has no ``modelDescription.xml``, is not FMI 2.0, has no
        CoSimulation element or no binary for this platform.
    """
    return _read(Path(path), where, check_archive=True)


def _read(path: Path, where: str, check_archive: bool):
    from fmpy import read_model_description

    prefix = f"{where}: " if where else ""

    def fail(problem: str, cause: Exception | None = None) -> FmuError:
        err = FmuError(f"{prefix}FMU {path}: {problem}")
        err.__cause__ = cause
        return err

    if not path.is_file():
        raise fail("file not found" if not path.exists() else "not a file")
    if not zipfile.is_zipfile(path):
        raise fail("not an FMU (not a zip archive, or corrupt)")
    if check_archive:
        from decosim.archive import ArchiveError
        from decosim.archive import check_archive as check

        try:
            check(path)
        except ArchiveError as exc:
            raise fail(str(exc).removeprefix(f"{path}: "), exc) from exc
    try:
        with zipfile.ZipFile(path) as zf:
            names = set(zf.namelist())
            if "modelDescription.xml" not in names:
                raise fail("no modelDescription.xml in the archive")
            xml = zf.read("modelDescription.xml")
    except zipfile.BadZipFile as exc:
        raise fail(f"corrupt zip archive ({exc})", exc) from exc
    try:
        root = ElementTree.fromstring(xml)
    except ElementTree.ParseError as exc:
        raise fail(f"modelDescription.xml is not well-formed XML ({exc})", exc) from exc
    version = root.get("fmiVersion")
    if version != "2.0":
        raise fail(f"fmiVersion is {version!r}; only FMI 2.0 is supported")
    cosim = root.find("CoSimulation")
    if cosim is None:
        raise fail("no CoSimulation element (a Model Exchange only FMU is not supported)")
    identifier = cosim.get("modelIdentifier")
    if not identifier:
        raise fail("the CoSimulation element has no modelIdentifier")
    binary = _platform_binary(identifier)
    if binary not in names:
        raise fail(f"no binary for this platform ({binary})")
    try:
        return read_model_description(str(path), validate=False)
    except Exception as exc:
        raise fail(f"invalid modelDescription.xml: {exc}", exc) from exc


def _archive_problems(path: Path) -> tuple[list[str], bool]:
    """Entries that would land outside the extraction folder, limits, CRC errors.

    Returns the problems and whether the archive may be decompressed (no size,
    ratio or entry-count limit exceeded: a zip bomb is not even CRC-checked).
    """
    from decosim.archive import archive_problems

    problems = archive_problems(path)
    if any("the limit is" in p for p in problems):
        return problems, False
    with zipfile.ZipFile(path) as zf:
        try:
            bad = zf.testzip()
        except (zipfile.BadZipFile, OSError, EOFError, NotImplementedError) as exc:
            problems.append(f"archive cannot be read ({exc})")
        else:
            if bad is not None:
                problems.append(f"archive entry {bad!r} is corrupt (CRC check failed)")
    return problems, True


def _start_trial(path: Path, instantiate_only: bool = False) -> subprocess.Popen:
    """Start :mod:`decosim.fmus._trial` on the FMU in a child process.

    The child extracts the FMU into a folder of this process's (``proc.folder``),
    which :func:`_trial_outcome` removes: a binary that crashes or hangs the child
    leaves nothing behind.
    """
    import tempfile

    folder = tempfile.mkdtemp(prefix="decosim-trial-")
    cmd = [sys.executable, "-m", "decosim.fmus._trial", str(path.resolve()), folder]
    if instantiate_only:
        cmd.insert(3, "--instantiate")
    env = dict(os.environ)
    src = str(Path(__file__).resolve().parents[2])  # the decosim being run, also from a checkout
    env["PYTHONPATH"] = src + (os.pathsep + env["PYTHONPATH"] if env.get("PYTHONPATH") else "")
    try:
        proc = subprocess.Popen(
            cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, stdin=subprocess.DEVNULL, text=True, env=env
        )
    except BaseException:
        shutil.rmtree(folder, ignore_errors=True)
        raise
    proc.folder = folder  # type: ignore[attr-defined]
    return proc


def _trial_outcome(proc: subprocess.Popen, timeout: float, what: str) -> list[str]:
    """The problems a started trial reports (a crash or a timeout included); its folder removed."""
    try:
        stdout, _ = proc.communicate(timeout=timeout)
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.communicate()
        return [f"trial run ({what}) did not finish within {timeout:g} s"]
    finally:
        folder = getattr(proc, "folder", None)
        if folder:
            shutil.rmtree(folder, ignore_errors=True)
    problems, stage = [], "start"
    for line in stdout.splitlines():
        try:
            item = json.loads(line)
        except json.JSONDecodeError:
            continue  # the FMU's own printing
        if not isinstance(item, dict):
            continue
        stage = item.get("stage", stage)
        if "problem" in item:
            problems.append(str(item["problem"]))
    if stage != "done":
        how = f"signal {-proc.returncode}" if proc.returncode < 0 else f"exit status {proc.returncode}"
        problems.append(f"the binary crashed the trial process ({how}) during stage {stage!r}")
    return problems


def _trial_problems(path: Path, timeout: float) -> list[str]:
    """Run :mod:`decosim.fmus._trial` on the FMU in a child process; its problems."""
    return _trial_outcome(_start_trial(path), timeout, "instantiate, initialise, one step")


#: Seconds the check before a run gives each FMU's load and fmi2Instantiate.
CHECK_TIMEOUT = 60.0


def _checked_marker(path: Path) -> Path:
    """The cache file that says this version of ``path`` loaded and instantiated."""
    import hashlib

    import decosim
    from decosim._crash import cache_dir

    st = path.stat()
    key = f"{path.resolve()}|{st.st_size}|{st.st_mtime_ns}|{st.st_ino}|{sys.executable}|{decosim.__version__}"
    return cache_dir() / "checked" / (hashlib.sha256(key.encode()).hexdigest()[:32] + ".ok")


def check_binaries(fmus: Mapping[Path, str], *, timeout: float = CHECK_TIMEOUT) -> None:
    """Load and instantiate each FMU once in a child process; raise if any fails.

    The check before a run claims its output folder: a wrong GUID, no binary
    for this platform, a binary that does not load, lacks FMI functions, or
    crashes, hangs or returns NULL in ``fmi2Instantiate``, a corrupt archive
    entry (CRC) or an entry escaping the extraction folder. The children run
    side by side, as many as there are CPUs (at least two); a file version
    that passed is remembered in the decosim cache (``checked/``, keyed by
    path, size, modification time and inode) and not checked again.

    Parameters
    ----------
    fmus : mapping of Path to str
        Each distinct FMU file and where it is named (for the message).
    timeout : float
        Seconds each child may take.

    Raises
    ------
    FmuError
        Listing every FMU that failed, each with where it is named and its problems.
    """
    pending: list[tuple[Path, str, Path]] = []
    for path, where in fmus.items():
        read_fmu(path, where)  # archive checks, FMI 2.0 CS, a binary for this platform
        marker = _checked_marker(path)
        if not marker.exists():
            pending.append((path, where, marker))
    if not pending:
        return
    failures = []
    width = max(2, os.cpu_count() or 1)
    for k in range(0, len(pending), width):
        started = [(p, w, m, _start_trial(p, instantiate_only=True)) for p, w, m in pending[k : k + width]]
        for path, where, marker, proc in started:
            problems = _trial_outcome(proc, timeout, "load and fmi2Instantiate")
            if problems:
                failures.append(f"{where}: FMU {path}: " + "; ".join(problems))
                continue
            try:
                marker.parent.mkdir(parents=True, exist_ok=True)
                marker.touch()
            except OSError:
                pass  # a read-only cache: the check runs again next time
    if failures:
        hint = " (`decosim validate FILE` lists every problem of an FMU)"
        raise FmuError("\n".join(failures) + hint)


def validate(path: str | Path, *, trial: bool = True, timeout: float = 60.0) -> list[str]:
    """List every problem of an FMU that would make it fail later; empty means it is fine.

    The checks, all reported together:

    1. the archive: within the limits of :mod:`decosim.archive` (size,
       compression ratio, entries; an archive beyond them is not decompressed
       and nothing else is checked), entries that pass the CRC check and stay
       inside the extraction folder (no absolute paths, no ``..``);
    2. the model description: FMI 2.0 Co-Simulation, a binary for this
       platform, and every message of ``fmpy.validation.validate_fmu`` (also
       when decosim's own reading fails);
    3. the binary (when the model description can be read), in a separate
       process so that a crashing binary cannot take decosim down: it loads,
       exports every FMI 2.0 CS function, reports version 2.0, instantiates
       with the model description's GUID, initialises, accepts every value
       reference the model description declares, and makes one communication
       step (the default experiment's step, else 1 ms).

    Parameters
    ----------
    path : str or Path
        The ``.fmu`` file.
    trial : bool
        Run check 3 (default True).
    timeout : float
        Seconds the trial run may take.

    Returns
    -------
    list of str
        One line per problem, each starting with the file name.
    """
    from fmpy.validation import validate_fmu

    path = Path(path)
    if not path.is_file():
        return [f"FMU {path}: " + ("file not found" if not path.exists() else "not a file")]
    if not zipfile.is_zipfile(path):
        return [f"FMU {path}: not an FMU (not a zip archive, or corrupt)"]
    found, readable = _archive_problems(path)
    problems = [f"{path}: {p}" for p in found]
    if not readable:
        return problems
    readable_description = True
    try:
        _read(path, "", check_archive=False)  # the archive's problems are listed above
    except FmuError as exc:
        problems.append(str(exc))
        readable_description = False
    try:  # fmpy's messages, all of them, whatever decosim's own checks found
        problems += [f"{path}: {p}" for p in validate_fmu(str(path)) if f"{path}: {p}" not in problems]
    except Exception as exc:  # fmpy fails on some broken files instead of reporting
        problems.append(f"{path}: fmpy validation failed: {exc}")
    if trial and readable_description:  # the trial extracts only the entries that stay inside its folder
        problems += [f"{path}: {p}" for p in _trial_problems(path, timeout)]
    return problems
