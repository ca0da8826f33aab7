"""The master algorithm: steps units on an exact time grid and moves the signals.

A run is two phases. :meth:`Master.plan` checks everything about a case that can
be checked without stepping (the graph for the case's disabled units, recorded
signals and glob patterns, fault targets, parameter names and types, the time
grid and the decimation) and freezes the result in a :class:`RunPlan`: one
:class:`UnitPlan` per enabled unit (its buffer slices, sources, factors, faults,
interpolation flags), the resolution visits, the step order and the record
index. An executor then runs the plan: :func:`run_python` (this module, the
reference) or :func:`decosim.engine.native.run` (the same loop in C). Both read
only the plan's named fields.

Each communication step ``k`` (time ``t_k = t0 + k*h``, integer ``k``, no drift):

1. *Resolve* the signals at ``t_k``: visit units in the order of
   :attr:`RunPlan.visits` (topological over direct feedthrough); a visit
   gathers the unit's connected inputs from the value buffer (with the
   connection's factor/offset and any fault manipulator), sets them and reads
   the outputs back into the buffer; then the inputs of units without
   feedthrough are gathered, and units with feedthrough that read an input
   before its source was resolved (:attr:`RunPlan.refresh`) gather and set
   their inputs again, so every unit steps with the inputs of ``t_k``. Every
   unit's outputs are checked for non-finite values as they are read
   (:class:`~decosim.errors.DivergenceError`).
2. *Record* the selected signals at every ``every``-th point (``k % every == 0``;
   ``every`` must divide the number of steps, so the last point is recorded and
   the rows form a uniform grid of spacing ``every * h``).
3. *Step* every unit from ``t_k`` to ``t_k + h``: all with the inputs of ``t_k``
   (``"jacobi"``), or one after another (sources first, then in resolution
   order), each plant seeing the outputs already advanced by the ones before it
   (``"gauss-seidel"``). Sampled units (controllers: ``continuous_outputs`` is
   False) step with their ``t_k`` inputs in both schemes: their output at
   ``t_k`` was computed from those, and so must their state update be.

Input interpolation (``inputs="linear"``, the default): units that can
interpolate inputs (FMI 2.0 ``canInterpolateInputs``) also get the first time
derivative of every input that comes from a continuous source (a plant or a
record; controller commands are held, being sampled). In Gauss-Seidel order an
input from a unit already stepped is interpolated exactly between ``t_k`` and
``t_k+1``; otherwise it is extrapolated from ``t_k-1`` and ``t_k``. This makes
the coupling second order in ``h`` (with ``"hold"``, zero-order hold, the
coupling error is first order: delaying a stiff storey spring by ``h`` acts
like a damper ``k h``).

The Python executor does the least work that gives the same buffer after every
resolution, hence the same rows: FMUs read their inputs from and write their
outputs into the buffer itself (:meth:`~decosim.units.Unit.attach`); a sampled
unit's outputs are not read back after its step when nothing reads them before
its next visit, which computes them anyway; and a first visit that would only
re-read outputs read back after the step, untouched since, is skipped (from
``k = 1``). Every value read is still checked for finiteness.

Recording. Rows go to a :class:`~decosim.recording.Recorder` in consecutive
blocks of :attr:`RecordPlan.block_rows` rows (about 0.5 % of the run, at most
4096, at least 128 or all rows when fewer); the executor holds one block, so
memory does not grow with the run. At every block boundary the progress hook is called and
``stop_requested()`` is asked (:class:`~decosim.errors.RunInterrupted`).

A failure part-way raises :class:`~decosim.errors.SimulationError` (or a
subclass) whose ``partial`` is the :class:`~decosim.results.RunResult` of the
rows recorded so far (``None`` with a custom recorder: it already has them).

A unit may end the run early (:class:`~decosim.errors.RunEnded`, e.g. an FMU's
``fmi2Discard`` with ``fmi2Terminated``): the run ends at the last recorded
communication point ``t_k`` (the step from ``t_k`` is the one the unit
refused), the recorder gets ``end(False, "ended by <unit> at t = ...")``, and
:meth:`Master.run` returns normally (``completed=False``, ``ended_by`` set;
:attr:`Master.last_end` says the same with a custom recorder). Not a failure.

Before the first step :meth:`Master.plan` asks every unit that can
(``check_step``, e.g. an FMU with a fixed internal step) whether it takes the
communication step; a refusal is a :class:`~decosim.errors.ConfigError` naming
the unit and a step that would work.
"""

from __future__ import annotations

import copy
import fnmatch
import inspect
import logging
import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from types import MappingProxyType
from typing import Any

import numpy as np

from decosim.errors import ConfigError, DivergenceError, RunEnded, RunInterrupted, SimulationError
from decosim.faults import make_manipulator
from decosim.graph import Graph, build_graph
from decosim.recording import MemoryRecorder, Recorder
from decosim.results import RunResult
from decosim.system import CaseSpec, ConnectionSpec, FaultSpec
from decosim.units import Unit

__all__ = [
    "BLOCK_ROWS_MAX",
    "BLOCK_ROWS_MIN",
    "FaultPlan",
    "Interpolation",
    "Master",
    "ProgressHook",
    "RecordPlan",
    "RunPlan",
    "StopHook",
    "UnitPlan",
    "Visit",
    "block_rows",
    "run_python",
]

_log = logging.getLogger(__name__)

#: ``hook(steps_done, steps_total)``, called at every record block boundary (up to ~200 times per run).
ProgressHook = Callable[[int, int], None]
#: ``stop_requested() -> bool``, asked at every record block boundary.
StopHook = Callable[[], bool]

#: Largest record block [rows].
BLOCK_ROWS_MAX = 4096


#: Smallest record block [rows] (fewer when the run has fewer rows).
BLOCK_ROWS_MIN = 128


def block_rows(n_rows: int) -> int:
    """Rows per record block: about 0.5 % of ``n_rows``, within [128, 4096] (all rows when fewer).

    The 0.5 % gives a progress bar about 200 steps; the floor of 128 rows keeps
    short runs from paying a block's fixed cost (a recorder write, a progress
    report, a native kernel call) every few rows: a 2 s run at 1 ms has 16
    blocks, not 200.
    """
    return max(1, min(BLOCK_ROWS_MAX, max(n_rows // 200, min(n_rows, BLOCK_ROWS_MIN))))


def _frozen(a: np.ndarray | None) -> np.ndarray | None:
    if a is None:
        return None
    a = np.array(a)  # own copy
    a.setflags(write=False)
    return a


#: Plans a :class:`Master` keeps (a campaign worker cycles through its cases' plans).
_PLANS_KEPT = 8
#: A kept plan the native engine was not asked about yet.
_UNASKED = object()


def _same(a: Any, b: Any) -> bool:
    """``a == b`` for plan keys; False where a value cannot be compared (e.g. an array)."""
    try:
        return bool(a == b)
    except (TypeError, ValueError):
        return False


# --------------------------------------------------------------------------- the plan
@dataclass(frozen=True)
class FaultPlan:
    """One fault acting on one connected input.

    Attributes
    ----------
    spec : FaultSpec
        The fault (kind, window, K, noise interval and seed).
    slot : int
        Buffer index of the input it manipulates.
    unit : int
        Index (in :attr:`RunPlan.units`) of the unit whose input it is.
    """

    spec: FaultSpec
    slot: int
    unit: int


@dataclass(frozen=True)
class Interpolation:
    """How an interpolating unit's input derivatives are formed (``inputs="linear"``).

    Attributes
    ----------
    continuous : ndarray of bool
        Per bound input: the source is a continuous signal (an enabled plant or
        record, not manipulated by a fault), so a slope is taken; else 0.
    fresh : ndarray of bool
        Per bound input: the source was stepped before this unit (Gauss-Seidel),
        so the slope interpolates ``t_k … t_k+1``; else it extrapolates from
        ``t_k-1`` and ``t_k``.
    scale : ndarray
        ``factor * continuous / h``: multiplies the source difference.
    """

    continuous: np.ndarray
    fresh: np.ndarray
    scale: np.ndarray


@dataclass(frozen=True)
class UnitPlan:
    """Everything the executors need about one enabled unit.

    Attributes
    ----------
    index : int
        Position in :attr:`RunPlan.units` (system order of the enabled units).
    name : str
        Instance name.
    unit : Unit
        The runtime unit.
    bound : tuple of str
        Connected inputs, in buffer order (what :meth:`Unit.bind` receives).
    inputs, outputs : slice
        Where the connected inputs and the outputs live in the value buffer.
    sources : ndarray of int
        Buffer index of the source of every connected input.
    factor, offset : ndarray or None
        Connection transformation per input (None when identity).
    faults : tuple of int
        Indices into :attr:`RunPlan.faults` acting on this unit's inputs, applied in order.
    feedthrough : bool
        The unit has direct feedthrough and connected inputs: its inputs are set
        while resolving, not before the step.
    continuous : bool
        ``unit.continuous_outputs``.
    interpolation : Interpolation or None
        Input derivatives to set before each step; None: inputs held.
    """

    index: int
    name: str
    unit: Unit
    bound: tuple[str, ...]
    inputs: slice
    outputs: slice
    sources: np.ndarray
    factor: np.ndarray | None
    offset: np.ndarray | None
    faults: tuple[int, ...]
    feedthrough: bool
    continuous: bool
    interpolation: Interpolation | None


@dataclass(frozen=True)
class Visit:
    """One visit of the resolution at a communication point.

    Attributes
    ----------
    unit : int
        Index into :attr:`RunPlan.units`.
    sets_inputs : bool
        Gather and set the unit's inputs before reading its outputs.
    """

    unit: int
    sets_inputs: bool


@dataclass(frozen=True)
class RecordPlan:
    """What is recorded and how it is handed to the recorder.

    Attributes
    ----------
    names : tuple of str
        Column names (glob patterns already expanded).
    index : ndarray of int
        Buffer index per column; -1 where the signal does not exist in this
        case (an input of a disabled unit): NaN.
    every : int
        Record every ``every``-th communication point (``k % every == 0``).
    n_rows : int
        ``n_steps // every + 1``.
    block_rows : int
        Rows per block handed to the recorder (:func:`block_rows`).
    """

    names: tuple[str, ...]
    index: np.ndarray
    every: int
    n_rows: int
    block_rows: int


@dataclass(frozen=True)
class RunPlan:
    """One case, checked and laid out; the executors only read it.

    Attributes
    ----------
    case : CaseSpec
        The case (name, parameters, disabled units, its own faults).
    t0, stop, step : float
        Start, end and communication step [s].
    n_steps : int
        Communication steps.
    jacobi : bool
        Scheme: True for Jacobi, False for Gauss-Seidel.
    inputs : str
        ``"linear"`` or ``"hold"``.
    graph : Graph
        The wiring for the case's enabled units.
    size : int
        Value-buffer length.
    units : tuple of UnitPlan
        Enabled units in system order.
    visits : tuple of Visit
        Resolution order at a communication point.
    held : tuple of int
        Units without feedthrough whose inputs are gathered at ``t_k`` after the visits.
    refresh : tuple of int
        Units with feedthrough whose last visit came before the visit that
        resolves one of their sources: the inputs they were set then are not
        all those of ``t_k`` (an input they have no feedthrough on, read before
        its source was resolved), so they are gathered again after the visits (and set,
        unless they gather and set them again before their step anyway:
        Gauss-Seidel, continuous, not interpolating).
    step_order : tuple of int
        Order of ``do_step`` (Jacobi: system order; Gauss-Seidel: sources, then resolution order).
    faults : tuple of FaultPlan
        All faults of the run (system-wide then the case's).
    parameters : mapping
        Start values per parameterised unit (configured values with the case's on top).
    record : RecordPlan
        Columns, decimation and blocks.
    """

    case: CaseSpec
    t0: float
    stop: float
    step: float
    n_steps: int
    jacobi: bool
    inputs: str
    graph: Graph
    size: int
    units: tuple[UnitPlan, ...]
    visits: tuple[Visit, ...]
    held: tuple[int, ...]
    refresh: tuple[int, ...]
    step_order: tuple[int, ...]
    faults: tuple[FaultPlan, ...]
    parameters: Mapping[str, Mapping[str, Any]]
    record: RecordPlan

    @property
    def row_dt(self) -> float:
        """Spacing of the recorded rows [s]."""
        return self.record.every * self.step

    def slot_name(self, slot: int) -> str:
        """The signal ``inst.var`` stored at buffer index ``slot``."""
        for name, s in self.graph.slots.items():
            if s == slot:
                return name
        return f"<slot {slot}>"


# --------------------------------------------------------------------------- master
class Master:
    """Co-simulation master over a fixed set of units and connections.

    Parameters
    ----------
    units : sequence of Unit
        FMUs and Python units, in system order.
    connections : sequence of ConnectionSpec
        The wiring (checked again for each case's enabled units).
    step : float
        Communication step [s].
    scheme : {"gauss-seidel", "jacobi"}
        Stepping order.
    record : sequence of str, optional
        Signals to record (``inst.var``, outputs or connected inputs, or
        :mod:`fnmatch` patterns such as ``"floor*.x"``). Default: every output
        and connected input.
    inputs : {"linear", "hold"}
        Input interpolation of interpolating FMUs, or zero-order hold.
    engine : {"auto", "python", "native"}
        ``"native"``: the compiled loop of :mod:`decosim.engine.native` (a
        :class:`ConfigError` if a unit or fault has no native form); ``"auto"``:
        native where possible, else this Python loop; ``"python"``: always Python.
    """

    def __init__(
        self,
        units: Sequence[Unit],
        connections: Sequence[ConnectionSpec],
        step: float,
        scheme: str = "gauss-seidel",
        record: Sequence[str] | None = None,
        inputs: str = "linear",
        engine: str = "auto",
    ) -> None:
        if not (isinstance(step, (int, float)) and np.isfinite(step) and step > 0):
            raise ConfigError(f"step must be a positive finite number, got {step!r}")
        if scheme not in ("gauss-seidel", "jacobi"):
            raise ConfigError(f"scheme must be 'gauss-seidel' or 'jacobi', got {scheme!r}")
        self.units = tuple(units)
        self.connections = tuple(connections)
        self.step = float(step)
        self.scheme = scheme
        if inputs not in ("linear", "hold"):
            raise ConfigError(f"inputs must be 'linear' or 'hold', got {inputs!r}")
        self.inputs = inputs
        if engine not in ("auto", "python", "native"):
            raise ConfigError(f"engine must be 'auto', 'python' or 'native', got {engine!r}")
        self.engine = engine
        #: The engine that ran (or runs) the last case ("python" or "native"), and
        #: why ``engine="auto"`` chose Python (None when it did not).
        self.last_engine: str | None = None
        self.last_engine_note: str | None = None
        # check the full wiring once, with every unit enabled
        self.graph = build_graph(self.units, self.connections)
        self.record = None if record is None else tuple(record)
        self._record_names = self._expand_record(self.record)
        # start values as configured; a case's parameters apply on top, per run
        self._base_parameters = {
            u.name: dict(getattr(u, "parameters", {})) for u in self.units if hasattr(u, "set_parameters")
        }
        self._steps_checked: set[tuple[Any, ...]] = set()
        # plans built, newest last: [(stop, t0, every, case as it was, faults), plan,
        # why the native engine cannot run it (None: it can; _UNASKED: not asked yet)]
        self._plans: list[list[Any]] = []
        #: How the last :meth:`run` was ended by a unit (:class:`RunEnded`), or None.
        self.last_end: RunEnded | None = None

    # -- checks ------------------------------------------------------------------
    def _expand_record(self, record: tuple[str, ...] | None) -> tuple[str, ...]:
        """Record names with glob patterns expanded against every signal (slot order)."""
        slots = list(self.graph.slots)
        if record is None:
            return tuple(slots)  # the same columns in every case (NaN where disabled)
        names: list[str] = []
        missing: list[str] = []
        for entry in record:
            if not isinstance(entry, str):
                raise ConfigError(f"record: expected signal names or patterns, got {entry!r}")
            if any(ch in entry for ch in "*?["):
                hits = [s for s in slots if fnmatch.fnmatchcase(s, entry)]
                if not hits:
                    raise ConfigError(
                        f"record: pattern {entry!r} matches no signal (signals: {', '.join(slots[:20])} ...)"
                    )
                names.extend(hits)
            elif entry in self.graph.slots:
                names.append(entry)
            else:
                missing.append(entry)
        if missing:
            raise ConfigError(
                f"record: {missing} are neither outputs nor connected inputs "
                f"(known: {', '.join(slots[:20])} ...)"
            )
        return tuple(dict.fromkeys(names))

    def _case_parameters(self, case: CaseSpec) -> dict[str, dict[str, Any]]:
        """Configured start values with the case's on top, checked by each unit (units left as found)."""
        unknown = set(case.parameters) - set(self._base_parameters)
        if unknown:
            raise ConfigError(f"{case.where or case.name}: parameters for {sorted(unknown)}, which take none")
        out: dict[str, dict[str, Any]] = {}
        for u in self.units:
            if u.name not in self._base_parameters:
                continue
            saved = u.parameters  # type: ignore[attr-defined]
            try:
                u.parameters = dict(self._base_parameters[u.name])  # type: ignore[attr-defined]
                values = case.parameters.get(u.name, {})
                if values and "where" in inspect.signature(u.set_parameters).parameters:  # type: ignore[attr-defined]
                    where = f"{case.where or f'case {case.name!r}'}.parameters.{u.name}"
                    u.set_parameters(values, where=where)  # type: ignore[attr-defined]
                else:
                    u.set_parameters(values)  # type: ignore[attr-defined]
                out[u.name] = dict(u.parameters)  # type: ignore[attr-defined]
            finally:
                u.parameters = saved  # type: ignore[attr-defined]
        return out

    def plan(
        self,
        stop: float,
        case: CaseSpec | None = None,
        faults: Sequence[FaultSpec] = (),
        t0: float = 0.0,
        every: int = 1,
    ) -> RunPlan:
        """Check a case and lay it out for the executors (no unit is stepped or changed).

        The plan is built once: a later call with equal arguments (the case and
        faults compared by value, as they were when the plan was built) returns
        the same frozen :class:`RunPlan`, so :meth:`check_case` followed by
        :meth:`run`, or a campaign worker's repeated cases, lay a case out once.

        Parameters
        ----------
        stop : float
            End time; a whole number of steps after ``t0``.
        case : CaseSpec, optional
            Parameter overrides, disabled components and faults of this run.
        faults : sequence of FaultSpec
            Extra faults (e.g. the system-wide ones), applied before the case's.
        t0 : float
            Start time.
        every : int
            Record every ``every``-th communication point; must divide the number of steps.

        Raises
        ------
        ConfigError
            Naming what is wrong (stop time, record every, unknown or disabled
            component, parameter, fault target).
        """
        return self._entry(stop, case, faults, t0, every)[1]

    def _entry(
        self, stop: float, case: CaseSpec | None, faults: Sequence[FaultSpec], t0: float, every: int
    ) -> list[Any]:
        """:meth:`plan`'s checks, then its kept ``[key, plan, native answer]`` (built if new)."""
        h = self.step
        for name, val in (("stop", stop), ("t0", t0)):
            if isinstance(val, bool) or not isinstance(val, (int, float)) or not np.isfinite(val):
                raise ConfigError(f"{name} must be a finite number, got {val!r}")
        n_steps = round((stop - t0) / h)
        if n_steps < 1 or abs(n_steps * h - (stop - t0)) > 1e-9 * max(1.0, abs(stop)):
            raise ConfigError(f"stop time {stop} is not a whole number of steps {h} after {t0}")
        if isinstance(every, bool) or not isinstance(every, (int, np.integer)) or every < 1:
            raise ConfigError(f"record every must be a positive whole number, got {every!r}")
        every = int(every)
        if n_steps % every:
            raise ConfigError(
                f"record every = {every} does not divide the {n_steps} steps of the run "
                "(the recorded rows must include the last point)"
            )
        case = case or CaseSpec("nominal")
        if not isinstance(case, CaseSpec):
            raise ConfigError(f"case must be a CaseSpec, got {type(case).__name__}")
        key = (float(stop), float(t0), every, case, tuple(faults))
        for entry in reversed(self._plans):
            if _same(entry[0], key):
                return entry
        built = self._build_plan(stop, case, tuple(faults), t0, every, n_steps)
        entry = [copy.deepcopy(key), built, _UNASKED]
        self._plans = [*self._plans[-(_PLANS_KEPT - 1) :], entry]
        return entry

    def _build_plan(
        self, stop: float, case: CaseSpec, faults: tuple[FaultSpec, ...], t0: float, every: int, n_steps: int
    ) -> RunPlan:
        """:meth:`plan` after its argument checks: the layout of one case (not cached)."""
        h = self.step
        parameters = self._case_parameters(case)
        known = {u.name for u in self.units}
        bad = [d for d in case.disable if d not in known]
        if bad:
            raise ConfigError(
                f"{case.where or case.name}.disable: unknown component(s) {bad} "
                f"(components: {', '.join(sorted(known))})"
            )
        graph = build_graph(self.units, self.connections, case.disable)
        index = {u.name: i for i, u in enumerate(graph.units)}
        self._check_steps(graph.units, parameters, float(t0), float(stop))
        # -- faults
        fault_plans: list[FaultPlan] = []
        for f in (*faults, *case.faults):
            inst = f.target.split(".")[0]
            if f.target not in graph.slots or inst not in graph.in_slices:
                raise ConfigError(
                    f"{f.where or case.name}.target: {f.target} is not a connected input "
                    "of an enabled component"
                )
            slot = graph.slots[f.target]
            if slot < graph.in_slices[inst].start:
                raise ConfigError(
                    f"{f.where or case.name}.target: {f.target} is an output; faults act on inputs"
                )
            var = f.target.split(".", 1)[1]
            kind = graph.units[index[inst]].port_type(var)
            if kind != "Real":
                raise ConfigError(
                    f"{f.where or case.name}.target: {f.target} is {kind}; faults act on Real inputs"
                )
            fault_plans.append(FaultPlan(f, slot, index[inst]))
        # -- orders
        jacobi = self.scheme == "jacobi"
        first = list(dict.fromkeys(graph.visits))
        # Gauss-Seidel: sources (no connected inputs) first, then in resolution order
        first = [n for n in first if not graph.bound[n]] + [n for n in first if graph.bound[n]]
        # units with no outputs (sinks) are never visited to resolve signals, but they
        # must step too: after everything they read from
        first += [u.name for u in graph.units if u.name not in first]
        step_names = [u.name for u in graph.units] if jacobi else first
        stepped_before = {name: set() if jacobi else set(step_names[:i]) for i, name in enumerate(step_names)}
        src_unit = np.empty(graph.size, dtype=object)
        for u in self.units:
            src_unit[graph.out_slices[u.name]] = u.name
        by_name = {u.name: u for u in self.units}
        uplans = []
        for i, u in enumerate(graph.units):
            src = graph.src_index[u.name]
            isl = graph.in_slices[u.name]
            mine = tuple(j for j, fp in enumerate(fault_plans) if fp.unit == i)
            manipulated = {fault_plans[j].slot for j in mine}
            interp = None
            if self.inputs == "linear" and u.interpolates_inputs and len(src):
                cont = np.array(
                    [
                        by_name[src_unit[j]].continuous_outputs
                        and src_unit[j] not in case.disable
                        and (isl.start + k_) not in manipulated
                        and u.port_type(graph.bound[u.name][k_]) == "Real"  # Integer/Boolean: held
                        for k_, j in enumerate(src)
                    ],
                    dtype=bool,
                )
                fresh = np.array([src_unit[j] in stepped_before.get(u.name, ()) for j in src], dtype=bool)
                fac = graph.factor[u.name]
                scale = (fac if fac is not None else np.ones(len(src))) * cont / h
                interp = Interpolation(_frozen(cont), _frozen(fresh), _frozen(scale))  # type: ignore[arg-type]
            uplans.append(
                UnitPlan(
                    index=i,
                    name=u.name,
                    unit=u,
                    bound=tuple(graph.bound[u.name]),
                    inputs=isl,
                    outputs=graph.out_slices[u.name],
                    sources=_frozen(src),  # type: ignore[arg-type]
                    factor=_frozen(graph.factor[u.name]),
                    offset=_frozen(graph.offset[u.name]),
                    faults=mine,
                    feedthrough=bool(u.has_feedthrough and len(graph.bound[u.name]) > 0),
                    continuous=bool(u.continuous_outputs),
                    interpolation=interp,
                )
            )
        visits = tuple(Visit(index[n], bool(s)) for n, s in zip(graph.visits, graph.visit_sets, strict=True))
        held = tuple(p.index for p in uplans if not p.feedthrough)
        last_visit = {n: i for i, n in enumerate(graph.visits)}
        slot_name = {v: n for n, v in graph.slots.items()}
        refresh = tuple(
            p.index
            for p in uplans
            if p.feedthrough
            and any(graph.resolved_at.get(slot_name[j], -1) > last_visit[p.name] for j in p.sources)
        )
        # -- record
        names = self._record_names
        rec_idx = np.array([graph.slots.get(n, -1) for n in names], dtype=np.intp)
        n_rows = n_steps // every + 1
        record = RecordPlan(tuple(names), _frozen(rec_idx), every, n_rows, block_rows(n_rows))  # type: ignore[arg-type]
        return RunPlan(
            case=case,
            t0=float(t0),
            stop=float(stop),
            step=h,
            n_steps=n_steps,
            jacobi=jacobi,
            inputs=self.inputs,
            graph=graph,
            size=graph.size,
            units=tuple(uplans),
            visits=visits,
            held=held,
            refresh=refresh,
            step_order=tuple(index[n] for n in step_names),
            faults=tuple(fault_plans),
            parameters=MappingProxyType({k: MappingProxyType(v) for k, v in parameters.items()}),
            record=record,
        )

    def _check_steps(
        self, units: Sequence[Unit], parameters: Mapping[str, Mapping[str, Any]], t0: float, stop: float
    ) -> None:
        """``unit.check_step(h, t0, stop)`` of every unit that has one (once per step, span, start values)."""
        for u in units:
            check = getattr(u, "check_step", None)
            if check is None:
                continue
            values = parameters.get(u.name, {})
            key = (u.name, self.step, t0, stop, repr(sorted(values.items())))
            if key in self._steps_checked:
                continue
            saved = getattr(u, "parameters", None)
            try:
                if saved is not None:
                    u.parameters = dict(values)  # type: ignore[attr-defined]
                check(self.step, t0, stop)
            finally:
                if saved is not None:
                    u.parameters = saved  # type: ignore[attr-defined]
            self._steps_checked.add(key)

    def check_case(
        self, stop: float, case: CaseSpec | None = None, faults: Sequence[FaultSpec] = (), every: int = 1
    ) -> None:
        """Every check :meth:`run` does before its first step, without stepping (contract 3).

        Raises
        ------
        ConfigError
            As :meth:`plan`.
        """
        self.plan(stop, case, faults, every=every)

    # -- running -----------------------------------------------------------------
    def run(
        self,
        stop: float,
        case: CaseSpec | None = None,
        faults: Sequence[FaultSpec] = (),
        t0: float = 0.0,
        progress: ProgressHook | None = None,
        recorder: Recorder | None = None,
        stop_requested: StopHook | None = None,
        every: int = 1,
    ) -> RunResult | None:
        """Simulate from ``t0`` to ``stop``.

        Parameters
        ----------
        stop : float
            End time; must be a whole number of steps after ``t0``.
        case : CaseSpec, optional
            Parameter overrides, disabled components and faults of this run.
        faults : sequence of FaultSpec
            Extra faults (e.g. the system-wide ones).
        t0 : float
            Start time.
        progress : callable, optional
            ``progress(done, total)`` at every record block boundary.
        recorder : Recorder, optional
            Receives the rows in blocks; default a :class:`MemoryRecorder`
            whose :class:`RunResult` is returned.
        stop_requested : callable, optional
            Asked at every block boundary; True ends the run with :class:`RunInterrupted`.
        every : int
            Record every ``every``-th communication point.

        Returns
        -------
        RunResult or None
            The recorded case (``recorder=None``), else None. A run that a unit
            ended early (:class:`~decosim.errors.RunEnded`) returns too, with
            ``completed=False``, ``ended_by`` and the message; :attr:`last_end`
            holds the :class:`~decosim.errors.RunEnded` (None after a complete run).

        Raises
        ------
        ConfigError
            Before the first step (see :meth:`plan`).
        SimulationError
            If a unit fails; ``partial`` holds the recorded rows so far
            (None with a custom recorder). Subclasses: :class:`DivergenceError`
            (a non-finite value), :class:`RunInterrupted`.
        """
        entry = self._entry(stop, case, faults, t0, every)
        plan = entry[1]
        own = recorder is None
        rec: Recorder = MemoryRecorder() if recorder is None else recorder
        executor: Callable[..., None] = run_python
        self.last_engine, self.last_engine_note = "python", None
        if self.engine != "python":  # the same loop in C when every unit and fault has a native form
            from decosim.engine import native

            if entry[2] is _UNASKED:  # asked once per plan: the answer is the plan's
                entry[2] = native.unsupported(plan)
            why = entry[2]
            if why is None:
                executor = native.run
                self.last_engine = "native"
            elif self.engine == "native":
                raise ConfigError(f"engine 'native' cannot run case {plan.case.name!r}: {why}")
            else:
                self.last_engine_note = f"engine 'auto' runs case {plan.case.name!r} in Python: {why}"
                _log.info(self.last_engine_note)
        self.last_end = None
        try:
            ended = executor(plan=plan, recorder=rec, progress=progress, stop_requested=stop_requested)
        except SimulationError as exc:
            if own:
                exc.partial = rec.result()  # type: ignore[attr-defined]
            raise
        self.last_end = ended if isinstance(ended, RunEnded) else None
        if not own:
            return None
        res = rec.result()  # type: ignore[attr-defined]
        if self.last_end is not None:
            import dataclasses

            res = dataclasses.replace(res, ended_by=self.last_end.unit)
        return res

    def terminate(self) -> None:
        """Terminate every unit (always call, e.g. in ``finally``)."""
        for u in self.units:
            u.terminate()

    def __enter__(self) -> Master:
        return self

    def __exit__(self, *exc: object) -> None:
        self.terminate()


# --------------------------------------------------------------------------- shared by executors
def prepare_units(plan: RunPlan) -> None:
    """Apply the plan's start values, bind and initialise every enabled unit."""
    for p in plan.units:
        u = p.unit
        if p.name in plan.parameters:
            u.parameters = dict(plan.parameters[p.name])  # type: ignore[attr-defined]
        u.bind(p.bound)
        u.initialize(plan.t0, plan.stop)


class BlockWriter:
    """The one block of rows an executor holds, handed to the recorder when full."""

    def __init__(self, plan: RunPlan, recorder: Recorder) -> None:
        r = plan.record
        self.recorder = recorder
        self.block = np.full((r.block_rows, len(r.names)), np.nan)
        self.filled = 0  # rows of the current block
        self.rows = 0  # rows handed over
        recorder.begin(plan.case.name, r.names, plan.t0, plan.row_dt, r.n_rows)

    def flush(self) -> None:
        """Hand the filled rows over (the block is reused)."""
        if self.filled:
            self.recorder.write(self.block[: self.filled])
            self.rows += self.filled
            self.filled = 0


def fail(plan: RunPlan, writer: BlockWriter, exc: BaseException, k: int, t: float) -> SimulationError:
    """Flush, end the recorder and build the error of a run that stopped at step ``k``."""
    name = plan.case.name
    if isinstance(exc, _Diverged):
        k = exc.step
        t = plan.t0 + k * plan.step
        msg = f"{exc.signal} = {exc.value!r} at t = {t:.6g} s (step {k})"
        err: SimulationError = DivergenceError(f"case {name!r}: {msg}", None, exc.signal, t, k)
    elif isinstance(exc, _Interrupted):
        msg = f"interrupted at t = {t:.6g} s (step {k})"
        err = RunInterrupted(f"case {name!r}: {msg}")
    else:
        msg = f"failed at t = {t:.6g} s (step {k}): {exc}"
        err = SimulationError(f"case {name!r}: {msg}")
    try:
        writer.flush()
    finally:
        writer.recorder.end(False, msg)
    return err


def end_early(plan: RunPlan, writer: BlockWriter, ended: RunEnded, k: int) -> RunEnded:
    """Flush and end the recorder of a run a unit ended while stepping from point ``k``.

    The rows end at ``t_k`` (recorded before the step the unit refused);
    ``ended.time`` is set to it.
    """
    ended.time = plan.t0 + k * plan.step
    writer.flush()
    writer.recorder.end(False, ended.message)
    return ended


class _Diverged(Exception):
    """A non-finite output (internal; :func:`fail` turns it into a DivergenceError)."""

    def __init__(self, signal: str, value: float, step: int) -> None:
        super().__init__(signal)
        self.signal = signal
        self.value = value
        self.step = step


class _Interrupted(Exception):
    pass


def diverged(plan: RunPlan, slot: int, value: float, step: int) -> _Diverged:
    """The divergence of buffer entry ``slot`` found with the outputs of point ``step``."""
    return _Diverged(plan.slot_name(slot), float(value), step)


def _first_bad(plan: RunPlan, osl: slice, y: np.ndarray, step: int) -> _Diverged:
    j = int(np.flatnonzero(~np.isfinite(y))[0])
    return diverged(plan, osl.start + j, y[j], step)


# --------------------------------------------------------------------------- Python executor
class _UnitOps:
    """One unit's per-step operations in the Python executor, every argument bound once.

    Built per run from the unit's :class:`UnitPlan`: views of the value buffer
    for its inputs and outputs (lent to the unit through :meth:`Unit.attach`),
    the connection gather (one ``take`` into the input view, then factor,
    offset and fault manipulators, in that order) and the input slopes
    (two ``take`` from the stacked buffer history, a subtraction and a scaling).
    The operations are closures so that the loop only calls them.
    ``reads_after_step`` False (:func:`_outputs_read_before_visit`): the step
    does not read the outputs back; the unit's next visit does.
    """

    __slots__ = (
        "gather",
        "gather_set",
        "pre_jacobi",
        "read",
        "step",
        "step_gs",
        "visit",
        "visit_after_read",
        "visit_set",
    )

    def __init__(
        self,
        p: UnitPlan,
        plan: RunPlan,
        hist: np.ndarray,
        manips: Sequence[Any],
        slots: Sequence[int],
        reads_after_step: bool,
    ) -> None:
        u = p.unit
        size, h = plan.size, plan.step
        buf = hist[0]
        flat = hist.reshape(-1)
        isl, osl = p.inputs, p.outputs
        iv, yv = buf[isl], buf[osl]
        der = np.zeros(isl.stop - isl.start)
        u.attach(iv, yv, der)
        set_in, get_out, set_der, do_step = u.set_inputs, u.get_outputs, u.set_input_derivatives, u.do_step
        src = np.asarray(p.sources, dtype=np.intp)
        fac, ofs = p.factor, p.offset
        mans = tuple((slots[j], manips[j]) for j in p.faults)
        n_src = len(src)
        take, ftake = buf.take, flat.take
        multiply, add, subtract = np.multiply, np.add, np.subtract
        mv = memoryview(yv)
        isfinite = math.isfinite

        def gather(t: float) -> None:  # connected inputs of t_k into the input view
            if not n_src:
                return
            if fac is None:
                take(src, out=iv, mode="clip")
            else:
                multiply(take(src, mode="clip"), fac, out=iv)
            if ofs is not None:
                add(iv, ofs, out=iv)
            for slot, m in mans:
                buf[slot] = m(t, buf[slot])

        def read(k: int, t: float = 0.0) -> None:  # outputs into the buffer; non-finite values end the run
            y = get_out()
            if y is not yv:
                yv[:] = y
            if not isfinite(sum(mv)) and not np.isfinite(yv).all():  # the sum: a cheap first test
                raise _first_bad(plan, osl, yv.copy(), k)

        visit = read

        def visit_after_read(k: int, t: float) -> None:  # read back after its step, untouched since
            if not k:
                read(k)

        if n_src and fac is None and ofs is None and not mans:  # a plain gather: one take

            def visit_set(k: int, t: float) -> None:
                take(src, out=iv, mode="clip")
                set_in(iv)
                read(k)

        else:

            def visit_set(k: int, t: float) -> None:
                gather(t)
                set_in(iv)
                read(k)

        def gather_only(k: int, t: float) -> None:
            gather(t)

        def gather_set(k: int, t: float) -> None:
            gather(t)
            set_in(iv)

        interp = p.interpolation
        if interp is not None:
            # flat indices into hist = [buf, b_k or b_prev, b_prev or b_k] by parity of k:
            # b_k is row 1 + k % 2, b_prev row 2 - k % 2
            # (one take of [ahead; behind] into a scratch pair, then (ahead - behind) * scale)
            fresh, scale = interp.fresh, np.asarray(interp.scale, dtype=float)
            pairs = []
            for par in (0, 1):
                rk, rp = (1 + par) * size + src, (2 - par) * size + src
                ahead, behind = np.where(fresh, src, rk), np.where(fresh, rk, rp)
                pairs.append(np.concatenate([ahead, behind]).astype(np.intp))
            pair_t = tuple(pairs)
            n_in = len(src)
            scratch = np.zeros(2 * n_in)
            ahead_v, behind_v = scratch[:n_in], scratch[n_in:]

            def slopes(k: int) -> None:
                ftake(pair_t[k & 1], out=scratch, mode="clip")
                subtract(ahead_v, behind_v, out=der)
                multiply(der, scale, out=der)
                set_der(der)

        ft = p.feedthrough
        if not p.continuous or interp is not None:
            # sampled units step with their t_k inputs; interpolating FMUs get them at
            # t_k plus the slope towards t_k+1
            if interp is None and ft and not reads_after_step:

                def step_gs(k: int, t: float) -> None:
                    do_step(t, h)

            else:

                def step_gs(k: int, t: float) -> None:
                    if not ft:
                        set_in(iv)
                    if interp is not None:
                        slopes(k)
                    do_step(t, h)
                    if reads_after_step:
                        read(k + 1)

        else:

            def step_gs(k: int, t: float) -> None:
                gather(t)  # the newest values, held over the step
                set_in(iv)
                do_step(t, h)
                read(k + 1)

        def pre_jacobi(k: int, t: float) -> None:
            if not ft:
                set_in(iv)  # gathered at t_k above
            if interp is not None:
                slopes(k)

        self.gather, self.gather_set, self.visit, self.visit_set = gather_only, gather_set, visit, visit_set
        self.visit_after_read = visit_after_read
        self.read, self.step, self.step_gs, self.pre_jacobi = read, do_step, step_gs, pre_jacobi


def _outputs_read_before_visit(plan: RunPlan) -> list[bool]:
    """Per unit: must its outputs be read back right after its step?

    Always for continuous units (plants, records). A sampled unit (a controller
    or observer, outputs held over a step) computes its outputs at ``t_k+1``
    again at its next visit, whatever its visit does (it sets the inputs of
    ``t_k+1`` first, or reads the outputs of the new state with the inputs
    still set, exactly what the read after the step would give). So the read
    after the step is only needed when something reads those outputs before
    that visit: a unit stepped after it that gathers them (Gauss-Seidel,
    continuous, not interpolating) or takes a slope from them (fresh), or a
    visit before its first one that gathers them. Otherwise it is left out:
    the buffer after the resolution, hence every recorded row, is the same.
    """
    first_visit: dict[int, int] = {}
    for j, v in enumerate(plan.visits):
        first_visit.setdefault(v.unit, j)
    order = list(plan.step_order)
    needed = []
    for p in plan.units:
        if p.continuous or p.index not in first_visit:
            needed.append(True)
            continue
        mine = set(range(p.outputs.start, p.outputs.stop))

        def reads(q: UnitPlan, which: np.ndarray | None = None) -> bool:
            src = q.sources if which is None else q.sources[which]
            return any(int(j) in mine for j in src)  # noqa: B023 - used at once

        live = any(
            reads(plan.units[v.unit]) for v in plan.visits[: first_visit[p.index]] if v.sets_inputs
        )
        if not plan.jacobi and p.index in order:
            for i in order[order.index(p.index) + 1 :]:
                q = plan.units[i]
                if q.continuous and q.interpolation is None:
                    live = live or reads(q)  # gathers the newest values before its step
                elif q.interpolation is not None:
                    live = live or reads(q, np.asarray(q.interpolation.fresh, dtype=bool))
        needed.append(live)
    return needed


def run_python(
    *,
    plan: RunPlan,
    recorder: Recorder,
    progress: ProgressHook | None = None,
    stop_requested: StopHook | None = None,
) -> RunEnded | None:
    """Run ``plan`` in Python (the reference executor); rows go to ``recorder``.

    Returns the :class:`~decosim.errors.RunEnded` of a unit that ended the run
    early (the recorder is ended with its message), else None.

    The buffer lives in row 0 of a ``(3, size)`` array whose rows 1 and 2 hold
    the buffer at ``t_k`` and ``t_k-1`` (alternating with the parity of ``k``),
    so the input slopes are two gathers from fixed flat indices; every unit's
    operations are closures over fixed views (:class:`_UnitOps`), and no
    per-step object is created beyond NumPy's temporaries.
    """
    h, t0, n_steps = plan.step, plan.t0, plan.n_steps
    every = plan.record.every
    R = plan.record.block_rows
    hist = np.zeros((3, plan.size))
    buf = hist[0]
    rows = (hist[1], hist[2])  # b_k is rows[k % 2], b_prev rows[1 - k % 2]
    interpolating = any(p.interpolation is not None for p in plan.units)
    manips = [make_manipulator(f.spec) for f in plan.faults]
    slots = [f.slot for f in plan.faults]
    rec_idx = plan.record.index
    rec_ok = rec_idx >= 0
    all_rec = bool(rec_ok.all())
    rec_src = rec_idx[rec_ok]
    jacobi = plan.jacobi
    writer = BlockWriter(plan, recorder)
    block_rows_ = list(writer.block)  # a view per row of the block (no view built per step)
    copyto = np.copyto
    k = 0
    t = t0
    try:
        prepare_units(plan)
        needed = _outputs_read_before_visit(plan)
        ops = [_UnitOps(p, plan, hist, manips, slots, needed[p.index]) for p in plan.units]
        # 1. resolution: the visits, then the held inputs, then the refreshed ones; refreshed
        # inputs are set at once unless the unit gathers and sets them again before its
        # step anyway (Gauss-Seidel, continuous, no interpolation)
        # a unit's first visit that only reads outputs it read back after its step and that
        # nothing changed since (no input set, no step) reads them only at t_0
        resolve, visited = [], set()
        for v in plan.visits:
            o = ops[v.unit]
            if v.sets_inputs:
                resolve.append(o.visit_set)
            elif v.unit not in visited and needed[v.unit]:
                resolve.append(o.visit_after_read)
            else:
                resolve.append(o.visit)
            visited.add(v.unit)
        resolve += [ops[i].gather for i in plan.held]
        for i in plan.refresh:
            q = plan.units[i]
            sets = jacobi or not q.continuous or q.interpolation is not None
            resolve.append(ops[i].gather_set if sets else ops[i].gather)
        ordered = [ops[i] for i in plan.step_order]
        steps_gs = [o.step_gs for o in ordered]
        pre_j = [o.pre_jacobi for o in ordered]
        steps_j = [o.step for o in ordered]
        reads_j = [ops[i].read for i in plan.step_order if needed[i]]
        while True:
            t = t0 + k * h
            # 1. resolve signals at t_k
            for op in resolve:
                op(k, t)
            # 2. record
            if k % every == 0:
                filled = writer.filled
                if all_rec:
                    buf.take(rec_idx, out=block_rows_[filled], mode="clip")
                else:
                    block_rows_[filled][rec_ok] = buf[rec_src]
                writer.filled = filled = filled + 1
                if filled == R and k < n_steps:  # block boundary
                    writer.flush()
                    if progress is not None:
                        progress(k, n_steps)
                    if stop_requested is not None and stop_requested():
                        raise _Interrupted()
            if k == n_steps:
                break
            if interpolating:  # the buffer at t_k (and, at the start, at "t_-1")
                copyto(rows[k & 1], buf)
                if k == 0:
                    copyto(rows[1], buf)
            # 3. step
            if jacobi:
                for op in pre_j:
                    op(k, t)
                for st in steps_j:
                    st(t, h)
                for rd in reads_j:  # every output at t_k+1 before resolving
                    rd(k + 1)
            else:
                for op in steps_gs:
                    op(k, t)
            k += 1
    except RunEnded as exc:  # a unit ended the run: not a failure, the rows up to t_k stand
        return end_early(plan, writer, exc, k)
    except (Exception, KeyboardInterrupt) as exc:  # keep what was computed, whatever failed
        raise fail(plan, writer, exc, k, t) from (None if isinstance(exc, (_Diverged, _Interrupted)) else exc)
    finally:
        for p in plan.units:
            p.unit.detach()
    writer.flush()
    recorder.end(True, "")
    if progress is not None:
        progress(n_steps, n_steps)
    return None
