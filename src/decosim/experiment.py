"""Run every case of a system and write the results to an output folder.

:func:`run_system` checks everything it can before the first step (the output
folder, the designs, every selected case through ``Master.check_case``, the
coupling stability), then runs the cases one after another, streaming each
into ``cases/NN-<case>.parquet``, and finally writes the plant family's
metrics and figures. The folder follows the protocol of :mod:`decosim.rundir`
(``run.json`` from the start, atomic files, one run per folder); read it back
with :func:`decosim.open_run`.

Each case runs supervised by default (:mod:`decosim.supervise`): in a child
process whose crash, exit, hang in an FMI call (``fmu_timeout``) or
``fmi2Fatal`` fails that case alone (its rows so far kept); the other cases
still run and the run then fails with :class:`~decosim.errors.FmuCrash`.

SIGINT and SIGTERM end the current case at its next block of rows (its
partial rows are kept), mark the run ``interrupted`` and raise
:class:`~decosim.errors.RunInterrupted` with ``signum`` set (the CLI exits
with 130 or 143); a second signal stops at once.
"""

from __future__ import annotations

import contextlib
import dataclasses
import importlib.util
import math
import shutil
import signal
import threading
import time
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from decosim._gc import paused_if_frozen
from decosim.errors import (
    ConfigError,
    DecosimError,
    DivergenceError,
    FmuCrash,
    OutputError,
    RunInterrupted,
    SimulationError,
)
from decosim.faults import FAULT_KINDS
from decosim.rundir import (
    ParquetRecorder,
    RunFolder,
    RunFolderWriter,
    case_file_name,
    keep_cwd,
    open_run,
    system_digest,
)
from decosim.supervise import DEFAULT_FMU_TIMEOUT, Supervision, run_case, supported

__all__ = ["ExperimentResult", "run_system"]

#: record precision -> unit roundoff of its storage (largest relative rounding of a sample)
_ROUNDING = {"float32": 2.0**-24, "float64": 2.0**-53}


@dataclass(frozen=True)
class ExperimentResult:
    """What :func:`run_system` produced (the data stay on disk).

    Attributes
    ----------
    out : Path
        The output folder (absolute).
    run : RunFolder
        The folder read back (:func:`decosim.open_run`).
    metrics : DataFrame or None
        The family's metrics (also in ``metrics.csv``).
    figures : tuple of Path
        The figure files written.
    """

    out: Path
    run: RunFolder
    metrics: Any
    figures: tuple[Path, ...]

    @property
    def frame(self) -> Any:
        """Every case stacked (read from the case files; see :meth:`RunFolder.frame`)."""
        return self.run.frame()


class _StopSignals:
    """SIGINT / SIGTERM handlers for the duration of a run.

    In ``flag`` mode a signal only sets :attr:`signum` (the master polls
    :meth:`requested` at every block boundary); in ``raise`` mode (start-up,
    figures, or a master without ``stop_requested``) and on a second signal it
    raises :class:`KeyboardInterrupt` at once.
    """

    def __init__(self) -> None:
        self.signum: int | None = None
        self.raising = True
        self._old: dict[int, Any] = {}

    def _handler(self, signum: int, frame: object) -> None:
        first = self.signum is None
        if first:
            self.signum = signum
        if self.raising or not first:
            raise KeyboardInterrupt(signal.Signals(signum).name)

    def requested(self) -> bool:
        return self.signum is not None

    def __enter__(self) -> _StopSignals:
        if threading.current_thread() is threading.main_thread():
            for s in (signal.SIGINT, signal.SIGTERM):
                with contextlib.suppress(ValueError, OSError):  # not the main interpreter
                    self._old[s] = signal.signal(s, self._handler)
        return self

    def __exit__(self, *exc: object) -> None:
        for s, old in self._old.items():
            with contextlib.suppress(ValueError, OSError, TypeError):
                signal.signal(s, old if old is not None else signal.SIG_DFL)
        self._old = {}

    @contextlib.contextmanager
    def mode(self, raising: bool):
        before = self.raising
        self.raising = raising
        try:
            if raising and self.signum is not None:
                raise KeyboardInterrupt(signal.Signals(self.signum).name)
            yield
        finally:
            self.raising = before


def _as_system(system: Any) -> Any:
    """A SystemSpec from a spec, a path, a string (path or example name) or a mapping."""
    from decosim.system import SystemSpec, load_system, parse_system

    if isinstance(system, SystemSpec):
        return system
    if isinstance(system, Mapping):
        return parse_system(system)
    if isinstance(system, Path):
        return load_system(system)
    if isinstance(system, str):
        from decosim.examples import EXAMPLES, example

        if system in EXAMPLES and not Path(system).exists():
            return example(system)
        return load_system(system)
    raise ConfigError(
        "run_system: system must be a SystemSpec, a path or string naming a system file "
        f"or example, or a mapping (a parsed system table); got {type(system).__name__} {system!r:.80}"
    )


def _family(meta: Mapping[str, Any], source: Any = None) -> Any:
    from decosim.family import family_of

    return family_of(meta, source)


def _header(system: Any, selected: Sequence[Any]) -> dict[str, Any]:
    import decosim

    return {
        "decosim_version": decosim.__version__,
        "system": {
            "name": system.name,
            "digest": system_digest(system),
            "source": str(system.source) if system.source is not None else None,
            "step": system.step,
            "stop": system.stop,
            "n_steps": system.n_steps,
            "scheme": system.scheme,
            "inputs": system.inputs,
            **_step_control(system),
            "controller_outputs": getattr(system, "controller_outputs", "hold"),
        },
        "engine": system.engine,
        "record_precision": getattr(system, "record_precision", "float32"),
        # the largest relative change storage makes to a recorded sample (unit roundoff);
        # ``time`` is float64 and exact (t0 + r dt)
        "record_rounding_rel": _ROUNDING.get(str(getattr(system, "record_precision", "float32"))),
        "record_every": int(getattr(system, "record_every", 1) or 1),
        "meta": dict(system.meta),
        "selected": [c.name for c in selected],
        # per case, the faults it runs with (the system's and its own): figures mark their onset
        "faults": {c.name: [_fault_record(f) for f in (*system.faults, *c.faults)] for c in selected},
    }


def _step_control(system: Any) -> dict[str, Any]:
    """run.json's step mode: ``{"step_mode": "fixed"}``, or the tolerance, tick and bounds of ``"auto"``."""
    if getattr(system, "step_mode", "fixed") != "auto":
        return {"step_mode": "fixed"}
    every = int(getattr(system, "record_every", 1) or 1)
    return {
        "step_mode": "auto",
        "tolerance": system.tolerance,
        "step_min": system.step,
        "step_max": system.step_max,
        "record_interval": None if every == 1 else every * system.step,
    }


def _auto_master(system: Any, master: Any, report: Any, check: Callable[[Any], None]) -> Any:
    """``step = "auto"``: the master again with ``step_max`` bounded by the coupling's largest safe step."""
    auto = system.auto_step
    if auto is None:
        return master
    safe = getattr(report, "largest_safe_step", math.nan)
    if isinstance(safe, float) and math.isfinite(safe) and safe >= auto.step_min:
        bound = safe if auto.step_max is None else min(auto.step_max, safe)
        auto = dataclasses.replace(auto, step_max=bound)
    master = type(master)(master.units, master.connections, master.step, master.scheme, master.record,
                          master.inputs, engine=master.engine, auto=auto,
                          controller_outputs=master.controller_outputs)  # fmt: skip
    check(master)
    return master


def _fault_record(f: Any) -> dict[str, Any]:
    """A fault as run.json holds it (``stop`` None: to the end)."""
    out = {"target": f.target, "kind": f.kind, "start": float(f.start)}
    out["stop"] = None if math.isinf(f.stop) else float(f.stop)
    for p in FAULT_KINDS[f.kind].params:
        v = getattr(f, p)
        out[p] = v if isinstance(v, bool) else (int(v) if p == "seed" else float(v))
    return out


def run_system(
    system: Any,
    out: str | Path,
    *,
    cases: Sequence[str] | None = None,
    figures: bool = True,
    progress: bool = True,
    overwrite: bool = False,
    log: Callable[[str], None] = print,
    assembly: Any = None,
    fmu_log: bool = False,
    started: Callable[[Sequence[str]], None] | None = None,
    supervise: bool | None = None,
    fmu_timeout: float | None = None,
    figure_workers: bool = True,
) -> ExperimentResult:
    """Check, run each case, and write everything into the output folder ``out``.

    Parameters
    ----------
    system : SystemSpec, path, str or mapping
        A spec, a system file, a built-in example's name, or a system table.
    out : str or Path
        Output folder; made absolute at once. It must be new, empty, or (with
        ``overwrite``) hold an earlier run, which is cleared first.
    cases : sequence of str, optional
        Only these cases (default: all), in the system's order.
    figures, progress, figure_workers : bool
        Write the family's figures (drawn beside the run by forked workers unless
        ``figure_workers`` is false: :mod:`decosim.figure_pool`); progress bars on stderr.
    overwrite, log : bool, callable
        Clear a folder that holds an earlier run; where short messages go.
    assembly : Assembly, optional
        Run on this :class:`~decosim.assembly.Assembly` of the same system:
        designs are not computed again, the FMU instances are kept for the caller
        (:meth:`~decosim.assembly.Assembly.terminate`); supervised, made once here.
    fmu_log : bool
        FMU debug logging on, messages written to ``fmu.log`` in the folder.
    started : callable, optional
        Called with the names of the cases about to run once every check passed.
    supervise, fmu_timeout : bool, float, optional
        Run each case in a watched child process, and the seconds an FMI call may
        take (:mod:`decosim.supervise`); default the system's ``[simulation]`` values.

    Returns
    -------
    ExperimentResult
        The folder, read back, with the metrics and figure paths.

    Raises
    ------
    ConfigError, FmuError
        Before anything is written: an input error, or an FMU that the archive
        checks refuse or that does not load and instantiate in a child process
        (:func:`decosim.fmus.inspect.check_binaries`; with ``assembly``: once).
    SimulationError
        A case failed part-way (``run.json`` says ``failed``; its rows are kept);
        :class:`~decosim.errors.FmuCrash` after every case ran when an FMU crashed,
        exited, hung or got ``fmi2Fatal`` in one (supervised).
    RunInterrupted
        SIGINT / SIGTERM (``signum``); ``run.json`` says ``interrupted``.
    OutputError
        A result file could not be written (``run.json`` says ``failed`` if it can).

    Notes
    -----
    A case that a unit ends early (``fmi2Discard`` with ``fmi2Terminated``)
    raises nothing: ``run.json`` says ``ended`` for it and for the run.
    """
    system = _as_system(system)
    selected = _select(system, cases)
    _check_request(system, assembly)
    folder = RunFolderWriter(out, overwrite=overwrite)
    folder.check()  # cheap refusals before any work
    watch = _supervision(system, supervise, fmu_timeout)
    if assembly is None or (watch.enabled and _instances_pending(assembly)):
        _check_fmus(system, watch)  # every FMU loads and instantiates: before anything is claimed
    opts = _Options(figures, progress, log, fmu_log, started, watch, figure_workers)
    with _StopSignals() as stop:
        return _claimed(system, selected, folder, stop, assembly, opts)


@dataclass(frozen=True)
class _Options:
    """What :func:`run_system` was asked besides the system, cases and folder."""

    figures: bool
    progress: bool
    log: Callable[[str], None]
    fmu_log: bool
    started: Callable[[Sequence[str]], None] | None
    supervision: Supervision
    figure_workers: bool = True


@dataclass(frozen=True)
class _Run:
    """One run under way: what every case needs (the folder, the master, the signals)."""

    system: Any
    selected: Sequence[Any]
    folder: RunFolderWriter
    stop: _StopSignals
    master: Any
    opts: _Options
    t_start: float
    asm: Any = None  # the assembly: ranged inputs of the cases (decosim.actuators)
    crashed: list[str] = field(default_factory=list)  # FmuCrash messages, the run fails at its end
    pool: Any = None  # the figure workers (decosim.figure_pool), if any
    #: per case, what its taps computed while it was recorded (decosim.taps): "commands", "family"
    streamed: dict[str, dict[str, Any]] = field(default_factory=dict)
    read_back: dict[str, Any] = field(default_factory=dict)  # the folder's meta and designs, read once

    @property
    def every(self) -> int:
        return int(getattr(self.system, "record_every", 1) or 1)

    @property
    def precision(self) -> str:
        return str(getattr(self.system, "record_precision", "float32"))

    def finish(self, status: str, message: str | None) -> None:
        """End the run folder (``run.json``) with ``status``."""
        self.folder.finish(status, message, _since(self.t_start))


def _select(system: Any, cases: Sequence[str] | str | None) -> list[Any]:
    """The selected cases, in the system's order (a ConfigError names an unknown one)."""
    if isinstance(cases, str):
        cases = [cases]
    known = [c.name for c in system.cases]
    if cases is not None:
        if not isinstance(cases, Iterable) or isinstance(cases, (bytes, Mapping)):
            raise ConfigError(
                "cases: expected a case name or a list of case names, "
                f"got {type(cases).__name__} {cases!r:.80}"
            )
        cases = list(cases)
        if not all(isinstance(c, str) for c in cases):
            raise ConfigError(f"cases: expected case names (strings), got {cases!r:.200}")
        unknown = [c for c in cases if c not in known]
        if unknown:
            raise ConfigError(f"unknown case(s) {unknown}; known: {known}")
    return [c for c in system.cases if cases is None or c.name in cases]


def _supervision(system: Any, supervise: bool | None, fmu_timeout: float | None) -> Supervision:
    """The run's :class:`~decosim.supervise.Supervision` (arguments over the system's values)."""
    on = getattr(system, "supervise", True) if supervise is None else supervise
    t = getattr(system, "fmu_timeout", DEFAULT_FMU_TIMEOUT) if fmu_timeout is None else fmu_timeout
    if not isinstance(on, bool):
        raise ConfigError(f"supervise: expected true or false, got {on!r}")
    return Supervision(enabled=on and supported(), fmu_timeout=t)


def _check_request(system: Any, assembly: Any) -> None:
    """``assembly`` is None or an Assembly built for ``system``; no a-posteriori estimate of auto steps.

    The estimate compares the run with one at a companion step, a fixed-step
    comparison (:func:`decosim.accuracy.posterior_estimate`); with
    ``step = "auto"`` the step control estimates each step itself.
    """
    if getattr(system, "error_estimate", False) and getattr(system, "step_mode", "fixed") == "auto":
        raise ConfigError(
            'error_estimate (--error-estimate): expected a fixed step, got step = "auto" (the step '
            "control estimates each step's error; compare with a run at a fixed step instead)"
        )
    if assembly is None:
        return
    from decosim.assembly import Assembly

    if not isinstance(assembly, Assembly):
        raise ConfigError(
            "assembly: expected an Assembly of this system (decosim.assembly.assemble), "
            f"got {type(assembly).__name__} {assembly!r:.80}"
        )
    if not assembly.fits(system):
        raise ConfigError(
            "assembly: it was built for another system (components, connections, step or "
            "FMU files differ); pass the assembly of this system, or none"
        )


def _claimed(
    system: Any,
    selected: Sequence[Any],
    folder: RunFolderWriter,
    stop: _StopSignals,
    assembly: Any,
    opts: _Options,
) -> ExperimentResult:
    """Claim the folder, assemble and check every case, then run them (:func:`_run`)."""
    every = int(getattr(system, "record_every", 1) or 1)
    t_start = time.perf_counter()
    folder.claim(_header(system, selected), [c.name for c in selected], system.n_steps // every + 1)
    fmu_log_file = _FmuLogFile(folder) if opts.fmu_log else None
    pool = None
    try:
        pool = _figure_pool(system, folder, opts)  # forked now: its imports go on while the run prepares
        with paused_if_frozen():  # the `decosim` command's start-up goes on (see decosim._gc)
            asm, master, end = _prepare(system, selected, folder, stop, every, assembly, opts)
    except DecosimError:
        if fmu_log_file is not None:
            fmu_log_file.close(remove=True)
        _close_pool(pool)
        folder.undo()  # an input error: leave nothing behind
        raise
    except KeyboardInterrupt:
        _close_pool(pool)
        folder.cleanup_tmp()
        folder.finish("interrupted", "interrupted before the first case", _since(t_start))
        raise _interrupted(stop, "before the first case") from None
    except BaseException as exc:
        _close_pool(pool)
        folder.finish("failed", f"{type(exc).__name__}: {exc}", _since(t_start))
        raise
    stop.raising = False  # from here on a signal ends the run at the next safe point
    try:
        if opts.started is not None:
            opts.started([c.name for c in selected])
        return _run(_Run(system, selected, folder, stop, master, opts, t_start, asm=asm, pool=pool), end)
    except BaseException as exc:
        if folder.info.get("status") == "running":  # e.g. run.json itself could not be written
            with contextlib.suppress(Exception):
                folder.cleanup_tmp()
                folder.finish("failed", f"{type(exc).__name__}: {exc}", _since(t_start))
        raise
    finally:
        _close_pool(pool)
        with contextlib.suppress(Exception):
            end()
        if fmu_log_file is not None:
            fmu_log_file.close()


def _instances_pending(asm: Any) -> bool:
    """Whether a unit of the caller's assembly has no FMU instance yet (made in this process).

    Supervised, the instances of a caller's assembly are made once in this
    process (a campaign worker), after the binaries passed
    :func:`decosim.fmus.inspect.check_binaries` in a child, and every case's
    process inherits them: one ``fmi2Instantiate`` per assembly, not per run.
    """
    return any(getattr(u, "instance_pending", False) for u in asm.units)


def _configure_units(asm: Any, opts: _Options) -> None:
    """This run's FMU logging and, for a hosted FMU (``isolate = true``), its ``fmu_timeout``."""
    for u in asm.units:
        if hasattr(u, "debug_logging"):
            u.debug_logging = bool(opts.fmu_log)
        if getattr(u, "hosted", False):
            u.timeout = opts.supervision.fmu_timeout  # run_system's fmu_timeout, else the system's


def _instantiate_pending(asm: Any) -> None:
    """Make the missing FMU instances of a caller's assembly here (see :func:`_instances_pending`)."""
    for u in asm.units:
        if getattr(u, "instance_pending", False):
            u.instantiate()


def _check_fmus(system: Any, watch: Supervision) -> None:
    """:func:`decosim.fmus.inspect.check_binaries` on each distinct FMU file of the system.

    Supervised, each check gets ``fmu_timeout`` plus :data:`_TRIAL_START` seconds (a
    child interpreter's start-up), at most the check's own default.
    """
    fmus: dict[Path, str] = {}
    specs = [c for c in system.components if getattr(c, "type", None) == "fmu"]
    if not specs:
        return
    from decosim.fmus.inspect import check_binaries
    from decosim.kinds.fmu import resolve_fmu

    named: set[str] = set()  # a 1000-floor building names one FMU 1000 times
    for spec in specs:
        if spec.fmu not in named:
            named.add(spec.fmu)
            fmus.setdefault(resolve_fmu(spec.fmu, system.base_dir, spec.where), spec.where)
    from decosim.fmus.inspect import CHECK_TIMEOUT

    timeout = min(CHECK_TIMEOUT, watch.fmu_timeout + _TRIAL_START) if watch.enabled else CHECK_TIMEOUT
    check_binaries(fmus, timeout=timeout)


#: Seconds a pre-run check's child may spend starting (interpreter, imports) beyond fmu_timeout.
_TRIAL_START = 3.0


class _FmuLogFile:
    """``fmu.log`` in the run folder: every FMU message (logger ``decosim.fmu``) while the run goes.

    A log, appended while the run goes (the one file of a run folder that is not
    written atomically); one line per message ``<instance> [<status>] <category>: <text>``.
    """

    def __init__(self, folder: RunFolderWriter) -> None:
        import logging

        self.path = folder.out / "fmu.log"
        self.logger = logging.getLogger("decosim.fmu")
        self.handler = logging.FileHandler(self.path, mode="w", encoding="utf-8")
        self.handler.setLevel(logging.DEBUG)
        self.handler.setFormatter(logging.Formatter("%(message)s"))
        self.level = self.logger.level
        self.logger.addHandler(self.handler)
        self.logger.setLevel(logging.DEBUG)
        folder.info["files"]["fmu_log"] = "fmu.log"
        self.closed = False

    def close(self, remove: bool = False) -> None:
        """Detach and close the log (``remove``: delete it too, for an input error)."""
        if self.closed:
            return
        self.closed = True
        self.logger.removeHandler(self.handler)
        self.logger.setLevel(self.level)
        self.handler.close()
        if remove:
            with contextlib.suppress(OSError):
                self.path.unlink()


def _since(t0: float) -> float:
    return round(time.perf_counter() - t0, 3)


def _interrupted(stop: _StopSignals, where: str) -> RunInterrupted:
    name = signal.Signals(stop.signum).name if stop.signum else "KeyboardInterrupt"
    exc = RunInterrupted(f"run interrupted by {name} {where}; what was computed is kept")
    exc.signum = stop.signum or int(signal.SIGINT)  # type: ignore[attr-defined]
    return exc


def _prepare(
    system: Any,
    selected: Sequence[Any],
    folder: RunFolderWriter,
    stop: _StopSignals,
    every: int,
    assembly: Any,
    opts: _Options,
):
    """Assemble (or reuse ``assembly``) and check every selected case before the first step.

    Returns the assembly, the master and what ends the run's units (terminate
    them, or only release them when the assembly is the caller's). Supervised on
    a caller's assembly, its FMUs are instantiated here, once, for every case's
    process to inherit (:func:`_instantiate_pending`).
    """
    from decosim.actuators import recorded
    from decosim.assembly import assemble
    from decosim.master import Master

    with stop.mode(raising=True):
        if assembly is None:
            with keep_cwd():
                asm = assemble(system)
        else:
            asm = assembly
            asm.restore()  # the configured start values, whatever the last run set
        end = asm.terminate if assembly is None else asm.release
        _configure_units(asm, opts)
        try:
            master = Master(
                asm.units,
                system.connections,
                system.step,
                system.scheme,
                recorded(system, asm, selected),  # and the demanded commands (decosim.actuators)
                system.inputs,
                engine=system.engine,
                auto=getattr(system, "auto_step", None),
                controller_outputs=getattr(system, "controller_outputs", "hold"),
            )

            def check(master: Any) -> None:
                for case in selected:  # contract 3: every case's checks before any step
                    with keep_cwd():
                        master.check_case(
                            system.stop, _run_case(system, asm, case), system.faults, every=every
                        )

            check(master)
            lin_cache: dict = {}
            report = _coupling(system, asm, selected, lin_cache)  # contract 4: CouplingError
            master = _auto_master(system, master, report, check)
            accuracy = _accuracy(system, asm, selected, lin_cache)  # raises AccuracyError
            folder.write_json("gains.json", asm.designs)
            order = _order(system, asm, master, selected, every)
            folder.save(phase="cases", coupling=report, accuracy=accuracy, order=order)
            if assembly is not None and opts.supervision.enabled:
                _instantiate_pending(asm)
        except BaseException:
            end()
            raise
    return asm, master, end


def _coupling(system: Any, asm: Any, selected: Sequence[Any], lin_cache: dict) -> Any:
    """The coupling check's report (:mod:`decosim.coupling`), or its unchecked measure; warns on stderr.

    Raises :class:`~decosim.errors.CouplingError` where the check refuses the step.
    """
    import sys

    report = None
    if getattr(system, "coupling_check", True) and importlib.util.find_spec("decosim.coupling"):
        import inspect

        from decosim.coupling import check_coupling  # type: ignore[import-not-found]

        kw: dict[str, Any] = {}
        if "cases" in inspect.signature(check_coupling).parameters:
            kw["cases"] = [c.name for c in selected]
        if getattr(system, "step_mode", "fixed") == "auto":  # its largest safe step bounds the steps
            kw["safe_step"] = True
        with keep_cwd():
            report = check_coupling(system, asm, cache=lin_cache, **kw)  # contract 4: CouplingError
        if getattr(report, "skipped", False):  # said, never silent: too large to check densely
            print(f"decosim: {report.message}", file=sys.stderr)
    elif importlib.util.find_spec("decosim.coupling"):  # unchecked: still measured and said
        from decosim.coupling import unchecked_coupling

        with keep_cwd():
            report, warning = unchecked_coupling(system, asm, cases=[c.name for c in selected])
        if warning is not None:
            print(f"decosim: {warning}", file=sys.stderr)
    return report


def _accuracy(system: Any, asm: Any, selected: Sequence[Any], cache: dict) -> dict[str, Any]:
    """The a-priori accuracy check (:mod:`decosim.accuracy`): its run.json entry; warns on stderr."""
    import sys

    from decosim.accuracy import check_accuracy

    if not math.isfinite(float(getattr(system, "accuracy_threshold", 0.01))):
        return {"kind": "a priori", "verdict": "off", "threshold": None}
    with keep_cwd():
        rep = check_accuracy(system, asm, cases=[c.name for c in selected], cache=cache)
    if rep.verdict == "warn" or rep.too_large:
        print(f"decosim: {rep.message}", file=sys.stderr)
    return rep.record()


def _order(system: Any, asm: Any, master: Any, selected: Sequence[Any], every: int) -> dict[str, Any]:
    """The ``order`` entry of run.json: per case the order in the step of the coupling error, and why."""
    from decosim.accuracy import order_cause

    causes = {}
    for case in selected:
        with keep_cwd():
            plan = master.plan(system.stop, _run_case(system, asm, case), system.faults, every=every)
        causes[case.name] = order_cause(plan)
    return {
        "controller_outputs": getattr(system, "controller_outputs", "hold"),
        "cases": {c: 1 if why else 2 for c, why in causes.items()},
        "causes": causes,
    }


def _posterior(system: Any, selected: Sequence[Any], folder: RunFolderWriter, master: Any) -> Any:
    """The a-posteriori error estimate (a companion run, :mod:`decosim.accuracy`); warns on stderr."""
    import sys

    from decosim.accuracy import posterior_estimate

    fam = _family(system.meta, system.source)
    names = [c.name for c in selected]
    est = posterior_estimate(system, open_run(folder.out), master, run_system,
                             fam.metrics if fam is not None else None, names)  # fmt: skip
    seconds = sum(float(folder.info["cases"][c].get("seconds") or 0.0) for c in names)
    folder.save(error_estimate=est.record(seconds))
    if est.warning() is not None:
        print(f"decosim: {est.warning()}", file=sys.stderr)
    return est


def _run(run: _Run, end: Callable[[], None]) -> ExperimentResult:
    """Run every selected case (:func:`_case`), then write the family's metrics and figures."""
    bar = None
    if run.opts.progress:
        from tqdm import tqdm

        bar = tqdm(total=len(run.selected) * run.system.n_steps, unit="step", unit_scale=True, leave=True)
    ended: list[str] = []
    pool = run.pool
    try:
        for i, case in enumerate(run.selected):
            if run.stop.requested():
                run.finish("interrupted", f"interrupted before case {case.name!r}")
                raise _interrupted(run.stop, f"before case {case.name!r}")
            if bar is not None:
                bar.set_description(case.name)
            note = _case(run, i, case, bar)
            if note is not None:
                ended.append(note)
            if pool is not None:
                pool.case_done(case.name)
    finally:
        if bar is not None:
            bar.close()
    end()
    if run.crashed:  # no metrics or figures of a run whose FMUs crashed
        message = "; ".join(run.crashed)
        run.folder.save(phase="done")
        run.finish("failed", message)
        raise FmuCrash(message)
    metrics, figs = _outputs(run, pool)
    run.folder.save(phase="done", **({"message": "; ".join(ended)} if ended else {}))
    run.finish("ended" if ended else "completed", None)
    return ExperimentResult(run.folder.out, open_run(run.folder.out), metrics, figs)


def _figure_pool(system: Any, folder: RunFolderWriter, opts: _Options) -> Any:
    """Workers that draw the family's figures beside the cases (:mod:`decosim.figure_pool`), or None."""
    if not (opts.figures and opts.figure_workers):
        return None
    fam = _family(system.meta, system.source)
    if fam is None:
        return None
    from decosim import figure_pool

    staging = _staging(folder)
    staging.mkdir(exist_ok=True)
    return figure_pool.start(fam, folder.out, staging)


def _close_pool(pool: Any) -> None:
    """Stop the figure workers; a staging folder left behind holds no run's figures."""
    if pool is not None:
        pool.close()
        shutil.rmtree(pool.staging, ignore_errors=True)


def _staging(folder: RunFolderWriter) -> Path:
    """Where this process writes its figures before they are moved into ``figures/``."""
    import os

    return folder.out / f".figures.tmp-{os.getpid()}"


def _case(run: _Run, i: int, case: Any, bar: Any) -> str | None:
    """Run case ``i`` into its file and record its outcome (:func:`_settle`).

    Returns the note of a case a unit ended early, else None; raises what ends the run.
    """
    done = [0]

    def hook(k: int, n: int) -> None:
        if bar is not None:
            bar.update(k - done[0])
        done[0] = k

    name = case_file_name(i, case.name)
    taps = _case_taps(run, case)
    rec = ParquetRecorder(run.folder.out / "cases" / name, precision=run.precision, taps=list(taps.values()))
    run.folder.case(case.name, status="running", started=_now_iso())
    t0 = time.perf_counter()
    error: BaseException | None = None
    master, system, watch = run.master, run.system, run.opts.supervision
    case = _run_case(system, run.asm, case)
    try:
        with run.stop.mode(raising=False), keep_cwd():
            if watch.enabled:
                run_case(master, system.stop, case, system.faults, recorder=rec, every=run.every,
                         timeout=watch.fmu_timeout, progress=hook, stop_requested=run.stop.requested,
                         n_steps=system.n_steps)  # fmt: skip
            else:
                master.run(system.stop, case, system.faults, progress=hook, recorder=rec,
                           stop_requested=run.stop.requested, every=run.every)  # fmt: skip
    except (SimulationError, OutputError, KeyboardInterrupt) as exc:
        error = exc
    finally:
        if not rec.ended:  # the master ended early (or never began): close what we have
            try:
                rec.end(False, str(error) if error else "")
            except OutputError as exc:
                error = error or exc
    if error is None and rec.error is not None:  # a write error the master swallowed
        error = rec.error
    entry = {
        "engine": getattr(master, "last_engine", None),  # the engine that ran (auto resolved)
        "engine_note": getattr(master, "last_engine_note", None),
        "rows": rec.rows if rec.began and rec.error is None else 0,
        "file": f"cases/{name}" if rec.began and rec.error is None else None,
        "seconds": _since(t0),
        "row_groups": rec.row_groups,
    }
    if rec.steps is not None:  # step = "auto": accepted/rejected steps, smallest and largest step
        entry["step_control"] = rec.steps
    streamed = dict(zip(taps, rec.tap_results(), strict=True))
    if taps and entry["file"] is not None:
        entry["metrics"] = _metrics_source(taps, streamed)
    note = _settle(run, case, rec, error, entry, getattr(master, "last_end", None))
    run.streamed[case.name] = streamed
    return note


def _metrics_source(taps: Mapping[str, Any], streamed: Mapping[str, Any]) -> str:
    """How the case's metrics are computed, for run.json: ``recorded``, or read back and why."""
    why = []
    for key, tap in taps.items():
        if streamed.get(key) is None:
            failed = getattr(tap, "failed", None)
            lacks = "no rows" if not getattr(tap, "rows", 0) else "the recorded signals are not all it needs"
            why.append(f"{key}: {failed or lacks}")
    return "recorded" if not why else "read back from the case file (" + "; ".join(why) + ")"


def _case_taps(run: _Run, case: Any) -> dict[str, Any]:
    """The taps of one case (:mod:`decosim.taps`): its command ranges' and its family's metrics'."""
    from decosim.actuators import CommandTap, command_ranges

    taps: dict[str, Any] = {}
    ranges = command_ranges(run.system, run.asm, case)
    if ranges:
        taps["commands"] = CommandTap(ranges)
    fam = _family(run.system.meta, run.system.source)
    make = getattr(fam, "case_tap", None)
    if make is not None:
        if "run" not in run.read_back:  # meta and gains.json as the metrics will read them, once
            run.read_back["run"] = open_run(run.folder.out)
        tap = make(run.read_back["run"])
        if tap is not None:
            taps["family"] = tap
    return taps


def _settle(
    run: _Run, case: Any, rec: ParquetRecorder, error: BaseException | None, entry: dict, last_end: Any
) -> str | None:
    """Write a case's outcome into ``run.json``; raise what ends the whole run.

    A completed case, one a unit ended early (its note is returned) and, with
    ``meta.continue_after_divergence``, a failed one let the run go on; a write
    error, an interruption or any other failure ends it.
    """
    folder = run.folder
    if error is None and last_end is not None:  # a unit ended the case early: its rows stand
        folder.case(case.name, status="ended", error=None, ended_by=last_end.unit,
                    ended_at=last_end.time, message=last_end.message, **entry)  # fmt: skip
        run.opts.log(f"decosim: case {case.name!r} {last_end.message} (results so far kept)")
        return f"case {case.name!r} {last_end.message}"
    if error is None:
        folder.case(case.name, status="completed", error=None, **entry)
        return None
    out_err = rec.error or (error if isinstance(error, OutputError) else None)
    if out_err is None and isinstance(error, SimulationError):
        cause = error.__cause__
        out_err = cause if isinstance(cause, OutputError) else None
    if out_err is not None:
        rec.abort()
        entry.update(rows=0, file=None)
        folder.case(case.name, status="failed", error=str(out_err), **entry)
        run.finish("failed", str(out_err))
        raise out_err from None
    if run.stop.requested() or isinstance(error, (KeyboardInterrupt, RunInterrupted)):
        folder.case(case.name, status="interrupted", error=str(error) or "interrupted", **entry)
        folder.cleanup_tmp()
        run.finish("interrupted", f"interrupted in case {case.name!r}")
        raise _interrupted(run.stop, f"in case {case.name!r}") from None
    folder.case(case.name, status="failed", error=str(error), **entry)
    if isinstance(error, FmuCrash):  # the case failed alone: the others run, in fresh children
        run.crashed.append(str(error))
        run.opts.log(f"decosim: {error}; continuing with the other cases")
        return None
    if isinstance(error, SimulationError) and (run.system.meta or {}).get("continue_after_divergence"):
        # a diverging case (DivergenceError, or an FMU whose states overflowed and that
        # reports an error) is kept with its rows so far; the family reports it beside
        # the other cases, which still run
        what = "diverged" if isinstance(error, DivergenceError) else "failed"
        run.opts.log(f"decosim: {error}; the case {what}, continuing with the other cases")
        return None
    run.finish("failed", str(error))
    raise error


def _outputs(run: _Run, pool: Any = None) -> tuple[Any, tuple[Path, ...]]:
    """The family's metrics and figures; a signal meanwhile ends the run as interrupted."""
    folder, stop = run.folder, run.stop
    try:
        with stop.mode(raising=True):
            est = None
            if getattr(run.system, "error_estimate", False):  # a companion run: <metric>_err
                est = _posterior(run.system, run.selected, folder, run.master)
            out = _family_outputs(run.system, folder, run.opts, run.asm, run.selected, est, pool,
                                  run.streamed)  # fmt: skip
            if stop.requested():  # a signal whose KeyboardInterrupt was swallowed on the way
                # (raised inside a finaliser or a C callback, Python only prints "Exception
                # ignored"): the run was still interrupted, and says so
                raise KeyboardInterrupt(signal.Signals(stop.signum).name)
            return out
    except BaseException as exc:
        if not (isinstance(exc, KeyboardInterrupt) or stop.requested()):
            folder.cleanup_tmp()
            with contextlib.suppress(Exception):
                run.finish("failed", f"{folder.info.get('phase')}: {exc}")
            raise
        # interrupted: a C extension may turn the KeyboardInterrupt raised inside it into
        # another error (matplotlib's Agg renderer: "ValueError: Invalid bounding box")
        folder.cleanup_tmp()
        run.finish("interrupted", f"interrupted while writing {folder.info.get('phase')}")
        raise _interrupted(stop, f"while writing {folder.info.get('phase')}") from None


def _now_iso() -> str:
    import datetime as dt

    return dt.datetime.now(dt.UTC).isoformat(timespec="milliseconds")


def _run_case(system: Any, asm: Any, case: Any) -> Any:
    """The case as it runs: with ``[simulation] saturate`` clipped at its ranged inputs (actuators)."""
    from decosim.actuators import saturated_case

    return saturated_case(system, asm, case)


def _commands(
    system: Any, asm: Any, selected: Sequence[Any], folder: RunFolderWriter, run: Any,
    streamed: Mapping[str, Any] | None = None,
) -> list[dict]:
    """Count the demanded commands of the ranged inputs (:mod:`decosim.actuators`); warn on stderr."""
    import sys

    from decosim.actuators import command_ranges, command_stats, warning_line

    ranges = {c.name: command_ranges(system, asm, c) for c in selected}
    if not any(ranges.values()):
        return []
    rows = command_stats(run, ranges, streamed)
    line = warning_line(rows, bool(getattr(system, "saturate", False)))
    if line is not None:
        print(line, file=sys.stderr)
    finite = [{k: None if isinstance(v, float) and math.isinf(v) else v for k, v in r.items()} for r in rows]
    saturate = bool(getattr(system, "saturate", False))
    folder.save(commands={"saturate": saturate, "inputs": finite, "warning": line})
    return rows


def _family_outputs(
    system: Any,
    folder: RunFolderWriter,
    opts: Any,
    asm: Any,
    selected: Sequence[Any],
    estimate: Any = None,
    pool: Any = None,
    streamed: Mapping[str, Mapping[str, Any]] | None = None,
) -> tuple[Any, tuple[Path, ...]]:
    """metrics.csv (the family's, with the command counts of :func:`_commands`) and the figures.

    With ``pool`` (:mod:`decosim.figure_pool`) its workers draw the figures, else this process.
    ``streamed``: per case, what its taps computed while it was recorded (:func:`_case_taps`).
    """
    import os

    from decosim.actuators import merge_metrics
    from decosim.families.cache import CachedRun

    figures, progress, log = opts.figures, opts.progress, opts.log
    run = CachedRun(open_run(folder.out))  # each case file opened once, each column read once
    streamed = streamed or {}
    by_tap = {k: {c: r[k] for c, r in streamed.items() if r.get(k) is not None}
              for k in ("commands", "family")}  # fmt: skip
    commands = _commands(system, asm, selected, folder, run, by_tap["commands"])
    fam = _family(system.meta, system.source)
    if fam is None:
        if commands:  # no family: the command counts are the metrics
            folder.write_csv("metrics.csv", merge_metrics(None, commands))
            folder.save()
        return None, ()
    folder.save(phase="metrics")
    taps = {"streamed": by_tap["family"]} if getattr(fam, "case_tap", None) is not None else {}
    metrics = merge_metrics(fam.metrics(run, **taps), commands)
    if estimate is not None:  # <metric>_err beside each peak metric
        from decosim.accuracy import metric_errors

        metrics = metric_errors(metrics, estimate)
    if metrics is not None and len(metrics):
        folder.write_csv("metrics.csv", metrics)
        folder.save()
    if not figures:
        return metrics, ()
    folder.save(phase="figures")
    staging = _staging(folder)
    staging.mkdir(exist_ok=True)
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(desc="figures", unit="figure", leave=True)

    def say(name: str) -> None:
        if bar is not None:
            bar.set_postfix_str(str(name))
            bar.update(1)

    try:
        paths = fam.figures(run, metrics, staging, say) if pool is None else pool.finish(metrics, say)
        paths = paths or []
    except OSError as exc:
        raise OutputError(f"{staging}: cannot write figures ({exc.strerror or exc})") from exc
    finally:
        if bar is not None:
            bar.close()
    final = folder.out / "figures"
    try:
        os.replace(staging, final)
    except OSError as exc:
        raise OutputError(f"{final}: cannot write figures ({exc.strerror or exc})") from exc
    figs = tuple(final / Path(p).relative_to(staging) for p in paths)
    folder.info["files"]["figures"] = [p.relative_to(folder.out).as_posix() for p in figs]
    if progress:
        log(f"decosim: wrote {len(figs)} figure(s) into {final}")
    return metrics, figs
