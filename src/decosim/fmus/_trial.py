"""Trial run of an FMU's binary, meant to run in a child process.

``python -m decosim.fmus._trial FMU`` extracts the FMU, loads the binary for
this platform, checks that it exports every FMI 2.0 Co-Simulation function,
then instantiates it with the GUID of its model description, initialises it,
reads every variable by its value reference and makes one communication
step. It prints one JSON object per line: ``{"stage": ...}`` before each
stage (so the parent can say where a crashing binary died) and
``{"problem": ...}`` for each problem found. A binary that crashes takes only
this process down; :func:`decosim.fmus.inspect.validate` runs it, and
:func:`decosim.fmus.inspect.check_binaries` runs its first stages
(``--instantiate``: up to fmi2Instantiate) before a run.
"""

from __future__ import annotations

import contextlib
import ctypes
import json
import sys
import tempfile

__all__ = ["FMI2_CS_FUNCTIONS", "main"]

#: The functions an FMI 2.0 Co-Simulation binary must export (FMI 2.0.x, section 2.1 and 4.2).
FMI2_CS_FUNCTIONS = (
    "fmi2GetTypesPlatform",
    "fmi2GetVersion",
    "fmi2SetDebugLogging",
    "fmi2Instantiate",
    "fmi2FreeInstance",
    "fmi2SetupExperiment",
    "fmi2EnterInitializationMode",
    "fmi2ExitInitializationMode",
    "fmi2Terminate",
    "fmi2Reset",
    "fmi2GetReal",
    "fmi2GetInteger",
    "fmi2GetBoolean",
    "fmi2GetString",
    "fmi2SetReal",
    "fmi2SetInteger",
    "fmi2SetBoolean",
    "fmi2SetString",
    "fmi2GetFMUstate",
    "fmi2SetFMUstate",
    "fmi2FreeFMUstate",
    "fmi2SerializedFMUstateSize",
    "fmi2SerializeFMUstate",
    "fmi2DeSerializeFMUstate",
    "fmi2GetDirectionalDerivative",
    "fmi2SetRealInputDerivatives",
    "fmi2GetRealOutputDerivatives",
    "fmi2DoStep",
    "fmi2CancelStep",
    "fmi2GetStatus",
    "fmi2GetRealStatus",
    "fmi2GetIntegerStatus",
    "fmi2GetBooleanStatus",
    "fmi2GetStringStatus",
)


def _say(**item: object) -> None:
    sys.stdout.write(json.dumps(item) + "\n")
    sys.stdout.flush()


def _extract_safe(path: str, folder: str) -> str:
    """Extract the entries that stay inside ``folder`` (the others are reported by the parent)."""
    from decosim.archive import safe_extract

    safe_extract(path, folder, escaping="skip")
    return folder


def _trial(path: str, instantiate_only: bool = False, folder: str | None = None) -> None:
    import fmpy
    from fmpy.fmi2 import FMU2Slave, fmi2CallbackFunctions, fmi2CallbackLoggerTYPE
    from fmpy.model_description import read_model_description

    md = read_model_description(path, validate=False)
    cs = md.coSimulation
    identifier = cs.modelIdentifier
    # the parent's folder (it removes it also when a binary crashes this process), else one of our own
    own = contextlib.nullcontext(folder) if folder else tempfile.TemporaryDirectory(prefix="decosim-trial-")
    with own as tmp:
        _say(stage="extract")
        from decosim.archive import ArchiveError

        try:
            unzipped = _extract_safe(path, tmp)
        except ArchiveError as exc:
            _say(problem=str(exc).removeprefix(f"{path}: "))
            return
        binary = f"{unzipped}/binaries/{fmpy.platform}/{identifier}{fmpy.sharedLibraryExtension}"
        _say(stage="load")
        try:
            lib = ctypes.CDLL(binary)
        except OSError as exc:
            _say(problem=f"the binary for {fmpy.platform} does not load: {exc}")
            return
        missing = [f for f in FMI2_CS_FUNCTIONS if not hasattr(lib, f)]
        if missing:
            _say(
                problem=f"the binary does not export {len(missing)} FMI 2.0 CS function(s): "
                + ", ".join(missing)
            )
            return
        lib.fmi2GetVersion.restype = ctypes.c_char_p
        version = (lib.fmi2GetVersion() or b"").decode(errors="replace")
        if version != "2.0":
            _say(problem=f"fmi2GetVersion() returns {version!r}, expected '2.0'")
        messages: list[str] = []

        def logger(env, instance, status, category, message):  # the FMU's log, kept for the report
            messages.append((message or b"").decode(errors="replace"))

        callbacks = fmi2CallbackFunctions()
        callbacks.logger = fmi2CallbackLoggerTYPE(logger)
        from fmpy.fmi2 import defaultCallbacks

        callbacks.allocateMemory = defaultCallbacks.allocateMemory
        callbacks.freeMemory = defaultCallbacks.freeMemory
        fmu = FMU2Slave(
            guid=md.guid, unzipDirectory=unzipped, modelIdentifier=identifier, instanceName="trial"
        )
        _say(stage="instantiate")
        try:
            fmu.instantiate(callbacks=callbacks, loggingOn=False)
        except Exception:
            log = f" (the FMU says: {messages[-1]})" if messages else ""
            _say(
                problem="fmi2Instantiate failed with the GUID of modelDescription.xml "
                f"({md.guid}){log}: the binary and the model description do not belong together"
            )
            return
        try:
            if not instantiate_only:
                _stages(fmu, md, messages)
        finally:
            try:
                fmu.freeInstance()
            except Exception as exc:  # report, never raise from the trial
                _say(problem=f"fmi2FreeInstance failed: {exc}")


def _stages(fmu, md, messages: list[str]) -> None:
    def failed(stage: str, exc: Exception) -> None:
        log = f" (the FMU says: {messages[-1]})" if messages else ""
        _say(problem=f"{stage} failed: {exc}{log}")

    exp = md.defaultExperiment
    start = float(exp.startTime) if exp is not None and exp.startTime is not None else 0.0
    step = float(exp.stepSize) if exp is not None and exp.stepSize is not None else 1e-3
    _say(stage="initialise")
    try:
        fmu.setupExperiment(startTime=start)
        fmu.enterInitializationMode()
        fmu.exitInitializationMode()
    except Exception as exc:
        failed("initialisation (fmi2SetupExperiment / EnterInitializationMode / ExitInitializationMode)", exc)
        return
    _say(stage="get")
    getters = {
        "Real": fmu.getReal,
        "Integer": fmu.getInteger,
        "Enumeration": fmu.getInteger,
        "Boolean": fmu.getBoolean,
        "String": fmu.getString,
    }
    bad = []
    for v in md.modelVariables[:5000]:
        get = getters.get(v.type)
        if get is None:
            continue
        try:
            get([v.valueReference])
        except Exception:
            bad.append(f"{v.name} ({v.type}, valueReference {v.valueReference})")
    if bad:
        _say(
            problem=f"the binary rejects {len(bad)} value reference(s) of modelDescription.xml: "
            + ", ".join(bad[:10])
            + (" ..." if len(bad) > 10 else "")
        )
    _say(stage="step")
    try:
        fmu.doStep(currentCommunicationPoint=start, communicationStepSize=step)
    except Exception as exc:
        failed(f"fmi2DoStep(t = {start:g}, h = {step:g})", exc)
        return
    _say(stage="terminate")
    try:
        fmu.terminate()
    except Exception as exc:
        failed("fmi2Terminate", exc)


def main(argv: list[str] | None = None) -> int:
    """Run the trial on an FMU path; problems go to standard output as JSON lines.

    ``[--instantiate] FMU [FOLDER]``: with ``--instantiate`` the trial stops after
    fmi2Instantiate and fmi2FreeInstance (the check before a run); ``FOLDER`` (empty,
    the caller's to remove) is where the FMU is extracted, else a temporary folder.
    """
    args = sys.argv[1:] if argv is None else list(argv)
    only = "--instantiate" in args
    args = [a for a in args if a != "--instantiate"]
    try:
        _trial(args[0], instantiate_only=only, folder=args[1] if len(args) > 1 else None)
    except Exception as exc:  # anything unexpected is a problem of the FMU under test
        _say(problem=f"trial run failed: {type(exc).__name__}: {exc}")
    _say(stage="done")
    return 0


if __name__ == "__main__":
    sys.exit(main())
