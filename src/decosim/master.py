"""The master algorithm: steps units on an exact time grid and moves the signals.

Each communication step ``k`` (time ``t_k = t0 + k*h``, integer ``k``, no drift):

1. *Resolve* the signals at ``t_k``: visit units in the order of
   :attr:`~decosim.graph.Graph.visits` (topological over direct feedthrough);
   a visit gathers the unit's connected inputs from the value buffer (with the
   connection's factor/offset and any fault manipulator), sets them and reads
   the outputs back into the buffer.
2. *Record* the selected signals (one row per communication point).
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

A failure part-way raises :class:`~decosim.errors.SimulationError` whose
``partial`` is the :class:`~decosim.results.RunResult` up to the last completed
step, so a caller can write what was computed.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

import numpy as np

from decosim.errors import ConfigError, SimulationError
from decosim.faults import Manipulator, make_manipulator
from decosim.graph import Graph, build_graph
from decosim.results import RunResult
from decosim.system import CaseSpec, ConnectionSpec, FaultSpec
from decosim.units import Unit

__all__ = ["Master", "ProgressHook"]

#: ``hook(steps_done, steps_total)``, called about 200 times per run.
ProgressHook = Callable[[int, int], None]


class Master:
    """Co-simulation master over a fixed set of units and connections.

    Parameters
    ----------
    units : sequence of Unit
        FMUs and Python units, in system order.
    connections : sequence of ConnectionSpec
        The wiring (checked on every :meth:`run` for the case's enabled units).
    step : float
        Communication step [s].
    scheme : {"gauss-seidel", "jacobi"}
        Stepping order.
    record : sequence of str, optional
        Signals to record (``inst.var``; outputs or connected inputs). Default:
        every output and connected input.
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
        if not step > 0:
            raise ConfigError(f"step must be positive, got {step}")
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
        self.record = None if record is None else tuple(record)
        # check the full wiring once, with every unit enabled
        self.graph = build_graph(self.units, self.connections)
        # start values as configured; a case's parameters apply on top, per run
        self._base_parameters = {
            u.name: dict(getattr(u, "parameters", {})) for u in self.units if hasattr(u, "set_parameters")
        }

    def _record_index(self, graph: Graph) -> tuple[list[str], np.ndarray]:
        if self.record is None:
            names = list(self.graph.slots)  # the same columns in every case (NaN where disabled)
        else:
            names = list(self.record)
            missing = [n for n in names if n not in self.graph.slots]
            if missing:
                raise ConfigError(
                    f"record: {missing} are neither outputs nor connected inputs "
                    f"(known: {', '.join(list(self.graph.slots)[:20])} ...)"
                )
        idx = [graph.slots.get(n, -1) for n in names]
        return names, np.array(idx, dtype=np.intp)

    def run(
        self,
        stop: float,
        case: CaseSpec | None = None,
        faults: Sequence[FaultSpec] = (),
        t0: float = 0.0,
        progress: ProgressHook | None = None,
    ) -> RunResult:
        """Simulate from ``t0`` to ``stop``.

        Parameters
        ----------
        stop : float
            End time; must be a whole number of steps after ``t0``.
        case : CaseSpec, optional
            Parameter overrides, disabled components and faults of this run.
        faults : sequence of FaultSpec
            Extra faults (e.g. the system-wide ones).
        progress : callable, optional
            ``progress(done, total)``.

        Raises
        ------
        SimulationError
            If a unit fails; ``partial`` holds the recorded rows so far.
        """
        h = self.step
        n_steps = round((stop - t0) / h)
        if n_steps < 1 or abs(n_steps * h - (stop - t0)) > 1e-9 * max(1.0, abs(stop)):
            raise ConfigError(f"stop time {stop} is not a whole number of steps {h} after {t0}")
        case = case or CaseSpec("nominal")
        unknown = set(case.parameters) - set(self._base_parameters)
        if unknown:
            raise ConfigError(f"{case.where or case.name}: parameters for {sorted(unknown)}, which take none")
        for u in self.units:
            if u.name in self._base_parameters:
                u.parameters = dict(self._base_parameters[u.name])  # type: ignore[attr-defined]
                u.set_parameters(case.parameters.get(u.name, {}))  # type: ignore[attr-defined]
        graph = build_graph(self.units, self.connections, case.disable)
        names, rec_idx = self._record_index(graph)
        all_faults = tuple(faults) + tuple(case.faults)
        manips: dict[str, list[tuple[int, Manipulator]]] = {}
        for f in all_faults:
            if f.target not in graph.slots or f.target.split(".")[0] not in graph.in_slices:
                raise ConfigError(
                    f"{f.where}.target: {f.target} is not a connected input of an enabled component"
                )
            slot = graph.slots[f.target]
            if slot < graph.in_slices[f.target.split(".")[0]].start:
                raise ConfigError(f"{f.where}.target: {f.target} is an output; faults act on inputs")
            manips.setdefault(f.target.split(".")[0], []).append((slot, make_manipulator(f)))

        buf = np.zeros(graph.size)
        rec = np.full((n_steps + 1, len(names)), np.nan)
        rec_ok = rec_idx >= 0
        all_rec = bool(rec_ok.all())
        rec_src = rec_idx[rec_ok]
        jacobi = self.scheme == "jacobi"
        first = list(dict.fromkeys(graph.visits))
        # Gauss-Seidel: sources (no connected inputs) first, then in resolution order
        first = [n for n in first if not graph.bound[n]] + [n for n in first if graph.bound[n]]
        step_names = [u.name for u in graph.units] if jacobi else first
        stepped_before: dict[str, set[str]] = {}
        for i, name in enumerate(step_names):
            stepped_before[name] = set() if jacobi else set(step_names[:i])
        src_unit = np.empty(graph.size, dtype=object)
        for u in self.units:
            src_unit[graph.out_slices[u.name]] = u.name
        units_by_name = {u.name: u for u in self.units}
        plans = {}
        for u in graph.units:
            src = graph.src_index[u.name]
            manipulated = {slot for slot, _ in manips.get(u.name, ())}
            isl = graph.in_slices[u.name]
            interp = None
            if self.inputs == "linear" and u.interpolates_inputs and len(src):
                cont = np.array(
                    [
                        units_by_name[src_unit[j]].continuous_outputs
                        and src_unit[j] not in case.disable
                        and (isl.start + k_) not in manipulated
                        for k_, j in enumerate(src)
                    ]
                )
                new = np.array([src_unit[j] in stepped_before.get(u.name, ()) for j in src])
                fac = graph.factor[u.name]
                scale = (fac if fac is not None else np.ones(len(src))) * cont / h
                interp = (scale, new)
            plans[u.name] = (
                u,
                isl,
                src,
                graph.factor[u.name],
                graph.offset[u.name],
                graph.out_slices[u.name],
                manips.get(u.name, ()),
                u.has_feedthrough and len(graph.bound[u.name]) > 0,
                interp,
            )
        visits = [(plans[name], sets) for name, sets in zip(graph.visits, graph.visit_sets, strict=True)]
        held = [p for p in plans.values() if not p[7]]
        step_order = [plans[name] for name in step_names]
        b_k = np.zeros(graph.size)  # buffer at t_k (after resolution)
        b_prev = np.zeros(graph.size)  # buffer at t_k-1
        if self.engine != "python":  # the same loop in C when every unit and fault has a native form
            from decosim.engine import native

            why = native.unsupported(graph, manips, h, t0, stop)
            if why is None:
                return native.run(
                    graph=graph, visits=visits, held=held, step_order=step_order, manips=manips,
                    names=names, rec=rec, rec_idx=rec_idx, buf=buf, case=case, t0=t0, stop=stop,
                    h=h, n_steps=n_steps, jacobi=jacobi, progress=progress,
                )  # fmt: skip
            if self.engine == "native":
                raise ConfigError(f"engine 'native' cannot run case {case.name!r}: {why}")

        def gather(plan, t: float, source: np.ndarray) -> None:
            _, isl, src, fac, ofs, _, mans, _, _ = plan
            vals = source[src]
            if fac is not None:
                vals = vals * fac
            if ofs is not None:
                vals = vals + ofs
            buf[isl] = vals
            for slot, m in mans:
                buf[slot] = m(t, buf[slot])

        def slopes(plan, k: int) -> np.ndarray:
            scale, new = plan[8]
            src = plan[2]
            ahead = np.where(new, buf[src], b_k[src])
            behind = np.where(new, b_k[src], b_prev[src] if k > 0 else b_k[src])
            return (ahead - behind) * scale

        k = 0
        t = t0
        chunk = max(1, n_steps // 200)
        try:
            for u in graph.units:
                u.bind(graph.bound[u.name])
                u.initialize(t0, stop)
            for _, m in (x for lst in manips.values() for x in lst):
                m.reset()
            while True:
                t = t0 + k * h
                # 1. resolve signals at t_k
                for plan, sets in visits:
                    u, isl, _, _, _, osl, _, _, _ = plan
                    if sets:
                        gather(plan, t, buf)
                        u.set_inputs(buf[isl])
                    buf[osl] = u.get_outputs()
                for plan in held:  # inputs of units without feedthrough, at t_k
                    gather(plan, t, buf)
                # 2. record
                if all_rec:
                    rec[k] = buf[rec_idx]
                else:
                    rec[k, rec_ok] = buf[rec_src]
                if k == n_steps:
                    break
                b_prev, b_k = b_k, b_prev
                b_k[:] = buf
                # 3. step
                if jacobi:
                    for plan in step_order:
                        u, isl, _, _, _, _, _, ft, interp = plan
                        if not ft:
                            u.set_inputs(buf[isl])  # gathered at t_k above
                        if interp is not None:
                            u.set_input_derivatives(slopes(plan, k))
                    for plan in step_order:
                        plan[0].do_step(t, h)
                    for plan in step_order:  # every output at t_k+1 before resolving
                        buf[plan[5]] = plan[0].get_outputs()
                else:
                    for plan in step_order:
                        u, isl, _, _, _, osl, _, ft, interp = plan
                        if not u.continuous_outputs or interp is not None:
                            # sampled units step with their t_k inputs; interpolating
                            # FMUs get them at t_k plus the slope towards t_k+1
                            if not ft:
                                u.set_inputs(buf[isl])
                            if interp is not None:
                                u.set_input_derivatives(slopes(plan, k))
                        else:
                            gather(plan, t, buf)  # the newest values, held over the step
                            u.set_inputs(buf[isl])
                        u.do_step(t, h)
                        buf[osl] = u.get_outputs()
                k += 1
                if progress is not None and k % chunk == 0:
                    progress(k, n_steps)
        except (Exception, KeyboardInterrupt) as exc:  # keep what was computed, whatever failed
            partial = RunResult.truncated(
                rec, names, case.name, t0, h, k, f"failed at t = {t:.6g} s (step {k}): {exc}"
            )
            raise SimulationError(f"case {case.name!r}: {partial.message}", partial) from exc
        if progress is not None:
            progress(n_steps, n_steps)
        return RunResult(
            time=t0 + np.arange(n_steps + 1) * h,
            values=rec,
            names=tuple(names),
            case=case.name,
            completed=True,
        )

    def terminate(self) -> None:
        """Terminate every unit (always call, e.g. in ``finally``)."""
        for u in self.units:
            u.terminate()

    def __enter__(self) -> Master:
        return self

    def __exit__(self, *exc: object) -> None:
        self.terminate()
