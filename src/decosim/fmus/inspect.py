"""Read and check FMUs, with one clear error naming the file for each problem."""

from __future__ import annotations

import zipfile
from pathlib import Path
from xml.etree import ElementTree

from decosim.errors import FmuError

__all__ = ["read_fmu", "validate"]


def _platform_binary(identifier: str) -> str:
    import fmpy

    return f"binaries/{fmpy.platform}/{identifier}{fmpy.sharedLibraryExtension}"


def read_fmu(path: str | Path, where: str = ""):
    """Read the model description of an FMI 2.0 Co-Simulation FMU.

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
        If the file is missing, not a zip archive, has no ``modelDescription.xml``,
        is not FMI 2.0, has no CoSimulation element or no binary for this platform.
    """
    from fmpy import read_model_description

    path = Path(path)
    prefix = f"{where}: " if where else ""

    def fail(problem: str, cause: Exception | None = None) -> FmuError:
        err = FmuError(f"{prefix}FMU {path}: {problem}")
        err.__cause__ = cause
        return err

    if not path.is_file():
        raise fail("file not found" if not path.exists() else "not a file")
    if not zipfile.is_zipfile(path):
        raise fail("not an FMU (not a zip archive, or corrupt)")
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


def validate(path: str | Path) -> list[str]:
    """List the problems of an FMU; an empty list means it is fine.

    Parameters
    ----------
    path : str or Path
        The ``.fmu`` file.

    Returns
    -------
    list of str
        The problem found by :func:`read_fmu` (if any), else everything
        ``fmpy.validation.validate_fmu`` reports.
    """
    from fmpy.validation import validate_fmu

    try:
        read_fmu(path)
    except FmuError as exc:
        return [str(exc)]
    try:
        return [f"{path}: {p}" for p in validate_fmu(str(path))]
    except Exception as exc:  # fmpy fails on some broken files instead of reporting
        return [f"{path}: fmpy validation failed: {exc}"]
