"""An FMI 2.0 Co-Simulation FMU as a :class:`~decosim.units.Unit`, through fmpy.

Set-up and tear-down calls (instantiate, setupExperiment, initialization mode,
start values, reset, terminate) go through fmpy's checked wrappers
(``FMU2Slave.*`` raise :class:`fmpy.fmi1.FMICallException` for a status worse
than warning). The per-step calls (``fmi2SetReal``, ``fmi2GetReal``,
``fmi2SetRealInputDerivatives``, ``fmi2DoStep``) are made through ctypes
prototypes of the FMU's own function pointers with every argument prebuilt
(component, value-reference array, count, value array): one checked call path
with fmpy's rule (a status worse than warning fails), without fmpy's per-call
Python wrapper. Every failure is an :class:`~decosim.errors.FmuError` naming the
instance and the call (``doStep`` also the time; the master adds the time and
step of any failure). So a step costs one ``fmi2SetReal``, one ``fmi2DoStep``
and one ``fmi2GetReal``.

During a Python-engine run the master lends the unit its value buffer
(:meth:`FmuUnit.attach`): the FMU then reads its inputs from, and writes its
outputs straight into, the master's buffer (no copies), and an output read
with no ``set``/``doStep`` since the last read returns the values already there.

Start values are checked against the FMU's own model description
(:func:`decosim.fmi.check_parameters`: name, causality, type, declared
min/max) before anything is set; if the FMU still refuses one, the error names
the instance, the variable and the value and carries the FMU's own log message
(each instance logs through its own callback, kept in a short buffer).

FMU messages go to the :mod:`logging` logger ``decosim.fmu`` at debug level as
``<instance> [<status>] <category>: <message>``; with
:attr:`FmuUnit.debug_logging` the FMU is instantiated with ``loggingOn`` and
every log category of its model description is switched on
(``fmi2SetDebugLogging``), which is what ``decosim run --fmu-log`` does.

``fmi2Discard`` from ``fmi2DoStep`` with ``fmi2Terminated`` true (FMI 2.0,
section 4.2.3: the slave asks to end the simulation) raises
:class:`~decosim.errors.RunEnded`, which ends the run there with its results;
a discard without ``fmi2Terminated`` is an :class:`~decosim.errors.FmuError`
(decosim does not retry smaller steps).

A fixed internal step (:meth:`FmuUnit.internal_step`: a vendor annotation, or
``canHandleVariableCommunicationStepSize="false"`` with a DefaultExperiment
``stepSize``) is checked before the first step by :meth:`FmuUnit.check_step`,
which confirms a suspect step with a trial step of a throwaway instance.

Loading, the FMI log, the model description, the parameter checks and the
linearisation are the FMI layer's (:mod:`decosim.fmi`); every instance here
comes from :func:`decosim.fmi.load_slave`.
"""

from __future__ import annotations

import contextlib
import ctypes as ct
import dataclasses
import functools
import logging
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
from fmpy.fmi1 import FMICallException
from fmpy.fmi2 import (
    FMU2Slave,
    fmi2Boolean,
    fmi2Discard,
    fmi2Integer,
    fmi2LastSuccessfulTime,
    fmi2Real,
    fmi2Terminated,
    fmi2ValueReference,
)

from decosim import heartbeat
from decosim.errors import ConfigError, FmuError, RunEnded
from decosim.fmi import (
    DO_STEP,
    SET_DERIVATIVES,
    SETGET_REAL,
    WARNING,
    FmuLog,
    LinearModel,
    address,
    check_parameters,
    internal_step,
    is_multiple,
    linearize_fmu,
    load_slave,
    raw_function,
    read_description,
    state_names,
    status_label,
    suggest_step,
)
from decosim.units import Unit

__all__ = ["FmuUnit"]


def _beating(code: int, call: Any) -> int:
    """``call()`` marked as FMI call ``code`` in progress on the heartbeat (:mod:`decosim.heartbeat`)."""
    b = heartbeat.beat()
    b.call, b.seq = code, b.seq + 1
    status = call()
    b.call = 0
    return status


_logger = logging.getLogger("decosim.fmu")


#: FMI 2.0 variable type -> port type (Enumeration travels as Integer).
_PORT_TYPE = {"Real": "Real", "Integer": "Integer", "Enumeration": "Integer", "Boolean": "Boolean"}


class _TypedPorts:
    """Value references and ctypes buffers of a list of ports, split by FMI type.

    ``real`` / ``int`` / ``bool`` are the positions of each type's ports in the
    list; every type gets one ``fmi2Get*`` / ``fmi2Set*`` call with its own
    value-reference array, built once.
    """

    def __init__(self, variables: Sequence[Any]) -> None:
        kinds = [_PORT_TYPE[v.type] for v in variables]
        pos = {t: np.array([i for i, k in enumerate(kinds) if k == t], dtype=np.intp) for t in _PORT_TYPES}
        self.real, self.int, self.bool = pos["Real"], pos["Integer"], pos["Boolean"]
        self.n_real = len(self.real)
        self.all_real = self.n_real == len(variables)

        def vrs(idx: np.ndarray) -> Any:
            return (fmi2ValueReference * len(idx))(*[variables[i].valueReference for i in idx])

        self.real_vr, self.real_val = vrs(self.real), (fmi2Real * self.n_real)()
        self.real_np = np.ctypeslib.as_array(self.real_val) if self.n_real else np.zeros(0)
        self.int_vr, self.int_val = vrs(self.int), (fmi2Integer * len(self.int))()
        self.bool_vr, self.bool_val = vrs(self.bool), (fmi2Boolean * len(self.bool))()

    def set_others(self, comp: Any, calls: Mapping[str, Any], values: np.ndarray) -> None:
        """``fmi2SetInteger`` / ``fmi2SetBoolean`` of the non-Real ports from ``values``."""
        if len(self.int):
            self.int_val[:] = [round(v) for v in values[self.int]]
            calls["set_int"](comp, self.int_vr, len(self.int), self.int_val)
        if len(self.bool):
            self.bool_val[:] = [1 if v != 0.0 else 0 for v in values[self.bool]]
            calls["set_bool"](comp, self.bool_vr, len(self.bool), self.bool_val)

    def get_others(self, comp: Any, calls: Mapping[str, Any], out: np.ndarray) -> None:
        """``fmi2GetInteger`` / ``fmi2GetBoolean`` of the non-Real ports into ``out`` (float64)."""
        if len(self.int):
            calls["get_int"](comp, self.int_vr, len(self.int), self.int_val)
            out[self.int] = self.int_val[:]
        if len(self.bool):
            calls["get_bool"](comp, self.bool_vr, len(self.bool), self.bool_val)
            out[self.bool] = [1.0 if b else 0.0 for b in self.bool_val]


_PORT_TYPES = ("Real", "Integer", "Boolean")


class FmuUnit(Unit):
    """One instance of an FMI 2.0 CS FMU.

    Parameters
    ----------
    name : str
        Instance name.
    path : path-like
        The ``.fmu`` file.
    parameters : mapping, optional
        Start values by variable name (parameters or ``initial="exact"``
        variables such as state start values), applied before initialization.
    where : str
        Where the FMU was named (``"system.toml: components.floor1"``), for errors.
    """

    def __init__(
        self,
        name: str,
        path: str | Path,
        parameters: Mapping[str, Any] | None = None,
        where: str = "",
        port_map: Mapping[str, str] | None = None,
    ) -> None:
        self.name = name
        self.path = Path(path)
        self.where = where or name
        md = read_description(self.path, self.where)
        self.model_description = md
        self.port_map = self._check_port_map(md, port_map or {})
        role = {var: r for r, var in self.port_map.items()}  # FMU name -> the name decosim uses
        self._vars = {role.get(v.name, v.name): v for v in md.modelVariables}
        ports = [(n, v) for n, v in self._vars.items() if v.type in _PORT_TYPE]
        ins = [(n, v) for n, v in ports if v.causality == "input"]
        outs = [(n, v) for n, v in ports if v.causality == "output"]
        self.inputs = tuple(n for n, _ in ins)
        self.outputs = tuple(n for n, _ in outs)
        self.port_types = {n: _PORT_TYPE[v.type] for n, v in ins + outs if v.type != "Real"}
        deps: dict[str, tuple[str, ...]] = {}
        listed = {u.variable.name: u for u in md.outputs}
        for n, v in outs:
            u = listed.get(v.name)
            if u is None or u.dependencies is None:
                deps[n] = self.inputs  # FMI 2.0: no attribute = depends on all inputs
            else:
                deps[n] = tuple(role.get(d.name, d.name) for d in u.dependencies if d.causality == "input")
        self.feedthrough = deps
        self.interpolates_inputs = bool(md.coSimulation.canInterpolateInputs)
        self.parameters: dict[str, Any] = {}
        #: Instantiate with ``loggingOn`` and switch every log category on (``--fmu-log``).
        self.debug_logging = False
        self._log: FmuLog | None = None
        self.set_parameters(parameters or {})
        self._fmu: FMU2Slave | None = None
        self._initialized = False  # between exitInitializationMode and terminate
        self._used = False  # any call after fmi2Instantiate / fmi2Reset: reset before the next run
        #: How often this unit instantiated its FMU, and reset it for another run.
        self.instantiations = 0
        self.resets = 0
        self._out = _TypedPorts([self._vars[n] for n in self.outputs])
        self._out_np = np.zeros(len(self.outputs))
        self._out_vr, self._out_val = self._out.real_vr, self._out.real_val
        self._att: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None  # lent by the master
        self._in_att: np.ndarray | None = None  # the attached input view (None: not attached)
        self._y_ok = False  # outputs in the attached buffer are current (attached only)
        self.bind(self.inputs)

    def _check_port_map(self, md: Any, port_map: Mapping[str, str]) -> dict[str, str]:
        """``role -> FMU variable``: every variable exists, once, and no role hides another variable."""
        names = {v.name for v in md.modelVariables}
        problems = []
        for r, var in port_map.items():
            if var not in names:
                import difflib  # here: only a message needs it

                close = difflib.get_close_matches(var, sorted(names), n=1, cutoff=0.6)
                hint = f" (did you mean {close[0]!r}?)" if close else ""
                problems.append(f"{r} = {var!r}: {self.path.name} has no variable {var!r}{hint}")
            elif r != var and r in names and r not in port_map.values():
                problems.append(f"{r} = {var!r}: {r!r} is already a variable of {self.path.name}; map it too")
        dup = sorted({v for v in port_map.values() if list(port_map.values()).count(v) > 1})
        if dup:
            problems.append(f"{', '.join(dup)}: mapped from more than one name")
        if problems:
            raise ConfigError("\n".join(f"{self.where}.ports: {p}" for p in problems))
        return dict(port_map)

    def fmu_name(self, name: str) -> str:
        """The FMU's own name of variable ``name`` (different only under a port map)."""
        return self.port_map.get(name, name)

    def _to_fmu(self, values: Mapping[str, Any]) -> dict[str, Any]:
        return {self.fmu_name(k): v for k, v in values.items()}

    def linearize(
        self,
        states: Sequence[str] | None = None,
        inputs: Sequence[str] | None = None,
        outputs: Sequence[str] = (),
        parameters: Mapping[str, Any] | None = None,
    ) -> LinearModel:
        """This FMU's own linearisation (:func:`~decosim.fmi.linearize_fmu`), in decosim's names.

        ``inputs`` default to the Real inputs; names (and the returned model's
        ``states``, ``inputs``, ``outputs``) are the port-mapped ones.
        """
        role = {var: r for r, var in self.port_map.items()}
        if inputs is None:
            inputs = [n for n in self.inputs if self.port_type(n) == "Real"]
        st = None if states is None else [self.fmu_name(n) for n in states]
        lm = linearize_fmu(
            self.path,
            states=st if st is not None else state_names(self.model_description),
            inputs=[self.fmu_name(n) for n in inputs],
            outputs=[self.fmu_name(n) for n in outputs],
            parameters=self._to_fmu({**self.parameters, **(parameters or {})}),
            where=self.where,
        )

        def back(names: Sequence[str]) -> tuple[str, ...]:
            return tuple(role.get(n, n) for n in names)

        return dataclasses.replace(
            lm, states=back(lm.states), inputs=back(lm.inputs), outputs=back(lm.outputs)
        )

    def check_parameters(self, values: Mapping[str, Any], where: str | None = None) -> None:
        """:func:`~decosim.fmi.check_parameters` of ``values`` given in decosim's names."""
        check_parameters(self.model_description, self._to_fmu(values), where or self.where)

    @property
    def real_only(self) -> bool:
        """True if every input and output port is Real (no Integer/Boolean Get/Set calls)."""
        return not self.port_types

    def native_descriptor(self, timing: Any) -> Any:
        """What the native engine calls (:class:`~decosim.engine.protocol.NativeFmu`), or why not.

        Before the first initialisation the addresses are 0 (the engine only
        decides then); an FMU without one of the functions the kernel calls
        keeps the run in Python. Integer/Boolean ports travel with their layout
        (:class:`~decosim.engine.protocol.NativeTypedPorts`).
        """
        import ctypes

        from decosim.engine.protocol import NativeFmu, NativeTypedPorts

        fmu = self._fmu
        if fmu is None:
            return NativeFmu(0, 0, 0, 0, 0, None, None, None)
        names = ["fmi2SetReal", "fmi2GetReal", "fmi2DoStep", "fmi2SetRealInputDerivatives"]
        typed = ["fmi2SetInteger", "fmi2GetInteger", "fmi2SetBoolean", "fmi2GetBoolean"]
        missing = [fn for fn in names + (typed if not self.real_only else []) if not hasattr(fmu.dll, fn)]
        if missing:
            return f"the FMU does not export {', '.join(missing)}"

        def addr(fn: str) -> int:
            return ctypes.cast(getattr(fmu.dll, fn), ctypes.c_void_p).value or 0

        ports = None
        if not self.real_only:
            i, o = self._in, self._out
            ports = NativeTypedPorts(
                *[addr(fn) for fn in typed],
                i.real, i.int, i.bool, o.real, o.int, o.bool,
                i.int_vr, i.bool_vr, o.int_vr, o.bool_vr,
            )  # fmt: skip
        return NativeFmu(
            int(fmu.component or 0), *[addr(fn) for fn in names],  # type: ignore[arg-type]
            self._in_vr, self._out_vr, self._der_order, ports,
        )  # fmt: skip

    # -- configuration -------------------------------------------------------------
    def set_parameters(self, values: Mapping[str, Any], where: str | None = None) -> None:
        """Check and store start values; they are applied at the next :meth:`initialize`.

        Parameters
        ----------
        values : mapping of str to object
            Values by variable name.
        where : str, optional
            Where they were given (a case, say); defaults to where the FMU was named.

        Raises
        ------
        ConfigError
            Listing every unknown name, variable that cannot be set, wrong type or
            value outside the declared min/max (:func:`~decosim.fmi.check_parameters`);
            nothing is stored then.
        """
        self.check_parameters(values, where)
        self.parameters.update(values)

    def parameter_names(self) -> list[str]:
        """Names of the FMU's parameters."""
        return [v.name for v in self._vars.values() if v.causality == "parameter"]

    def bind(self, inputs: Sequence[str]) -> None:
        """Build the value-reference and value arrays of the connected inputs.

        Binding the inputs already bound (every run of a case binds again) only
        detaches: the arrays and calls built for them stand.
        """
        if getattr(self, "_in", None) is not None and tuple(inputs) == self._bound:
            self.detach()
            return
        unknown = [n for n in inputs if n not in self.inputs]
        if unknown:
            raise ConfigError(
                f"{self.where}: {unknown} are not Real, Integer or Boolean inputs of {self.path.name}"
            )
        self.detach()
        self._bound = tuple(inputs)
        self._in = _TypedPorts([self._vars[k] for k in inputs])
        n = len(inputs)
        self._in_n = n
        self._in_vr, self._in_val = self._in.real_vr, self._in.real_val
        self._in_np = np.ctypeslib.as_array(self._in_val) if self._in.n_real else np.zeros(0)
        nr = self._in.n_real  # input derivatives: Real inputs only
        self._der_val = (fmi2Real * nr)()
        self._der_np = np.ctypeslib.as_array(self._der_val) if nr else np.zeros(0)
        self._der_order = (fmi2Integer * nr)(*([1] * nr))
        if self._fmu is not None and self._initialized:
            self._build_calls()

    # -- lifecycle -----------------------------------------------------------------
    def _fmu_says(self, mark: int) -> str:
        return self._log.says(mark) if self._log is not None else ""

    def _call(self, what: str, func, *args) -> Any:
        mark = self._log.mark if self._log is not None else 0
        try:
            with heartbeat.calling(what):
                return func(*args)
        except FMICallException as exc:
            raise FmuError(f"{self.where}: {exc}{self._fmu_says(mark)}") from exc

    #: True for an FMU whose instance lives in a host process of its own (:mod:`decosim.fmu_host`).
    hosted = False

    def before_fork(self) -> None:
        """Extract the FMU in this process before a child is forked to run it.

        The child then loads the binary from the inherited folder, which this
        process removes at its exit, also when the binary crashes the child (a
        folder the child extracted itself would be left behind). An archive that
        does not extract is left to the child, which reports it as a load would.
        """
        from decosim.fmi.archive import extract_once

        with contextlib.suppress(Exception):
            extract_once(self.path)

    @property
    def instance_pending(self) -> bool:
        """True while this unit has no FMU instance in this process (:meth:`instantiate` makes one)."""
        return self._fmu is None

    def instantiate(self) -> None:
        """``fmi2Instantiate`` now if there is no instance (else at the next :meth:`initialize`).

        A supervised run on a caller's assembly (a campaign worker) instantiates
        once in its own process; each case's forked process then inherits that
        fresh, never-stepped instance instead of instantiating its own.
        """
        if self._fmu is None:
            with heartbeat.calling("instantiate"):
                self._instantiate()

    def _instantiate(self) -> None:
        self._log = FmuLog()
        self._fmu = load_slave(
            self.path, self.model_description, self.name, self.where, self._log, self.debug_logging
        )
        self._used = False
        self.instantiations += 1

    def _debug_logging(self, fmu: FMU2Slave) -> None:
        """``fmi2SetDebugLogging`` on, every category of the model description (all when it lists none)."""
        cats = [c.name for c in self.model_description.logCategories]
        self._call("setDebugLogging", fmu.setDebugLogging, True, cats)

    def _apply_parameters(self, fmu: FMU2Slave) -> None:
        for key, value in self.parameters.items():
            var = self._vars[key]
            setter = {
                "Real": fmu.setReal,
                "Integer": fmu.setInteger,
                "Boolean": fmu.setBoolean,
                "String": fmu.setString,
            }[var.type]
            mark = self._log.mark if self._log is not None else 0
            try:
                setter([var.valueReference], [value])
            except FMICallException as exc:
                raise FmuError(
                    f"{self.where}: instance {self.name!r} of {self.path.name} refused "
                    f"{var.type} {key!r} = {value!r} ({exc.function} returned "
                    f"{status_label(exc.status)})"
                    f"{self._fmu_says(mark)}"
                ) from exc

    # -- fixed internal step ---------------------------------------------------------
    def internal_step(self) -> tuple[float, str] | None:
        """The fixed internal step the model description reveals, and where it says so.

        A vendor annotation attribute named like ``fixedStepSize`` /
        ``internalStep``, or ``canHandleVariableCommunicationStepSize="false"``
        with a DefaultExperiment ``stepSize``; None when it reveals none.
        """
        if not hasattr(self, "_internal_step"):
            self._internal_step = internal_step(self.path, self.model_description)
        return self._internal_step

    def _trial_step(self, t0: float, stop: float, h: float) -> str | None:
        """One ``fmi2DoStep(t0, h)`` of a throwaway instance; None if accepted, else what it said."""
        log = FmuLog()
        fmu = load_slave(self.path, self.model_description, f"{self.name}.trial", self.where, log)
        try:
            fmu.setupExperiment(None, t0, stop)
            self._apply_parameters(fmu)
            fmu.enterInitializationMode()
            fmu.exitInitializationMode()
            mark = log.mark
            try:
                fmu.doStep(t0, h)
            except FMICallException as exc:
                return f"fmi2DoStep({t0:g}, {h:g}) returned {status_label(exc.status)}{log.says(mark)}"
            return None
        finally:
            with contextlib.suppress(Exception):
                fmu.terminate()
            with contextlib.suppress(Exception):
                fmu.freeInstance()

    def check_step(self, h: float, t0: float, stop: float) -> None:
        """Before the first step: refuse a communication step the FMU's fixed internal step rejects.

        A step that is a multiple of :meth:`internal_step` passes at once; any
        other is tried on a throwaway instance (with this unit's start values),
        and refused only if the FMU rejects it.

        Raises
        ------
        ConfigError
            Naming the unit, the internal step and where the model description
            says it, what the trial step returned, and a step that would work
            (:func:`suggest_step`: a multiple of the internal step that divides the run).
        """
        found = self.internal_step()
        if found is None or is_multiple(h, found[0]):
            return
        d, said = found
        why = self._trial_step(t0, stop, h)
        if why is None:
            return  # the model description suggested a fixed step, but the FMU takes this one
        good = suggest_step(d, h, stop - t0)
        raise ConfigError(
            f"{self.where}: {self.path.name} has a fixed internal step of {d:g} s ({said}) and "
            f"rejects the communication step {h:g} s ({why}); use step = {good:g} s "
            f"(a multiple of {d:g} s that divides the run from {t0:g} to {stop:g} s)"
        )

    def initialize(self, t0: float, t_stop: float) -> None:
        """(Re)initialise: reset if already used, apply start values, init mode.

        An instance used before (a run, a run that failed or diverged, a refused
        start value, :meth:`release`) is reset with ``fmi2Reset``, which FMI 2.0
        allows in every state but fatal and which returns the instance to
        *instantiated* with the model description's start values; the start
        values of this run are then set again. If the FMU refuses the reset
        (a status worse than warning), the instance is freed and a fresh one
        instantiated from the same extracted binary. With :attr:`debug_logging`
        every log category is switched on.
        """
        if self._fmu is not None and self._used:
            try:
                self._call("reset", self._fmu.reset)
                self.resets += 1
            except FmuError as exc:
                _logger.debug("%s: fmi2Reset refused, using a fresh instance (%s)", self.where, exc)
                self._free()
        if self._fmu is None:
            self._instantiate()
        fmu = self._fmu
        assert fmu is not None
        self._used = True
        if self.debug_logging:
            self._debug_logging(fmu)
        self._call("setupExperiment", fmu.setupExperiment, None, t0, t_stop)
        self._apply_parameters(fmu)
        self._call("enterInitializationMode", fmu.enterInitializationMode)
        self._call("exitInitializationMode", fmu.exitInitializationMode)
        self._initialized = True
        self._att = None  # a new run: the master attaches again if it wants to
        self._typed_calls = {
            "set_int": fmu.fmi2SetInteger, "get_int": fmu.fmi2GetInteger,
            "set_bool": fmu.fmi2SetBoolean, "get_bool": fmu.fmi2GetBoolean,
        }  # fmt: skip
        self._build_calls()

    def _build_calls(self) -> None:
        """The per-step FMI calls with every argument bound (own value arrays, or the attached buffer)."""
        fmu = self._fmu
        assert fmu is not None
        comp = ct.c_void_p(fmu.component)
        set_real = raw_function(fmu.dll, "fmi2SetReal", SETGET_REAL)
        get_real = raw_function(fmu.dll, "fmi2GetReal", SETGET_REAL)
        set_der = raw_function(fmu.dll, "fmi2SetRealInputDerivatives", SET_DERIVATIVES)
        self._c_comp = comp
        self._comp = fmu.component
        self._c_step = raw_function(fmu.dll, "fmi2DoStep", DO_STEP)
        n_in, n_out = ct.c_size_t(self._in.n_real), ct.c_size_t(self._out.n_real)
        in_vr, out_vr, order = address(self._in_vr), address(self._out_vr), address(self._der_order)
        att = self._att
        ins, outs, ders = (self._in_val, self._out_val, self._der_val) if att is None else att
        self._c_set = functools.partial(set_real, comp, in_vr, n_in, address(ins))
        self._c_get = functools.partial(get_real, comp, out_vr, n_out, address(outs))
        self._c_setder = functools.partial(set_der, comp, in_vr, n_in, order, address(ders))
        # the views the calls read and write
        self._in_att = None if att is None or not self._in_n else att[0]
        self._in_cur = self._in_np if att is None else att[0]
        self._out_cur = self._out.real_np if att is None else att[1]
        self._der_cur = self._der_np if att is None else att[2]
        self._y_ok = False

    def attach(self, inputs: np.ndarray, outputs: np.ndarray, derivatives: np.ndarray) -> bool:
        """Read inputs from and write outputs into the master's buffer (a Python-engine run).

        Parameters
        ----------
        inputs, outputs : ndarray
            Contiguous float64 views of the master's buffer holding this unit's
            bound inputs and its outputs; :meth:`set_inputs` given ``inputs``
            itself and :meth:`get_outputs` then copy nothing.
        derivatives : ndarray
            Contiguous float64 array for :meth:`set_input_derivatives`.

        Returns
        -------
        bool
            False (nothing changed) unless every bound input and output is Real
            and the unit is initialised; :meth:`detach` (or the next
            :meth:`initialize`/:meth:`bind`) restores the unit's own arrays.
        """
        ok = (
            self._fmu is not None
            and self._initialized
            and self._in.all_real
            and self._out.all_real
            and all(
                a.dtype == np.float64 and a.flags.c_contiguous and a.size == n
                for a, n in ((inputs, self._in_n), (outputs, len(self.outputs)), (derivatives, self._in_n))
            )
        )
        if not ok:
            return False
        self._att = (inputs, outputs, derivatives)
        self._build_calls()
        return True

    def detach(self) -> None:
        """Use the unit's own value arrays again (after :meth:`attach`)."""
        if self._att is not None:
            self._att = None
            if self._fmu is not None and self._initialized:
                self._build_calls()
        self._y_ok = False

    def _failed(self, call: str, status: int) -> FmuError:
        return FmuError(f"{self.where}: {FMICallException(function=call, status=status)}")

    def set_inputs(self, values: np.ndarray) -> None:
        """One ``fmi2SetReal`` of the bound inputs (plus one Set call per other type bound)."""
        if values is self._in_att:  # attached: the FMU reads the master's buffer
            self._y_ok = False
            status = _beating(1, self._c_set)
            if status > WARNING:
                raise self._failed("fmi2SetReal", status)
            return
        if not self._in_n:
            return
        self._y_ok = False
        ports = self._in
        if ports.all_real:
            if values is not self._in_cur:
                self._in_cur[:] = values
            status = _beating(1, self._c_set)
            if status > WARNING:
                raise self._failed("fmi2SetReal", status)
            return
        if ports.n_real:
            self._in_np[:] = values[ports.real]
            status = _beating(1, self._c_set)
            if status > WARNING:
                raise self._failed("fmi2SetReal", status)
        try:
            ports.set_others(self._comp, self._typed_calls, values)
        except FMICallException as exc:
            raise FmuError(f"{self.where}: {exc}") from exc

    def set_input_derivatives(self, values: np.ndarray) -> None:
        """One ``fmi2SetRealInputDerivatives`` (order 1) of the bound inputs."""
        if self._in.n_real:
            if values is not self._der_cur:
                self._der_cur[:] = values if self._in.all_real else values[self._in.real]
            status = _beating(4, self._c_setder)
            if status > WARNING:
                raise self._failed("fmi2SetRealInputDerivatives", status)

    def get_outputs(self) -> np.ndarray:
        """One ``fmi2GetReal`` of the Real outputs (plus one Get per other type), as float64.

        Returns a view that the next call overwrites; copy to keep. Attached
        (:meth:`attach`), the view is the master's buffer and a read with no
        set or step since the last one makes no call.
        """
        if self._y_ok:
            return self._out_cur
        ports = self._out
        if ports.n_real:
            b = heartbeat.beat()
            b.call, b.seq = 2, b.seq + 1
            status = self._c_get()
            b.call = 0
            if status > WARNING:
                raise self._failed("fmi2GetReal", status)
        if ports.all_real:
            if self._att is not None:
                self._y_ok = True
            return self._out_cur
        if ports.n_real:
            self._out_np[ports.real] = ports.real_np
        try:
            ports.get_others(self._comp, self._typed_calls, self._out_np)
        except FMICallException as exc:
            raise FmuError(f"{self.where}: {exc}") from exc
        return self._out_np

    def do_step(self, t: float, h: float) -> None:
        """One ``fmi2DoStep``.

        Raises
        ------
        RunEnded
            ``fmi2Discard`` with ``fmi2Terminated`` true (:meth:`step_refused`).
        FmuError
            Any other status worse than warning, with the FMU's messages.
        """
        self._y_ok = False
        log = self._log
        mark = log.mark if log is not None else 0
        b = heartbeat.beat()  # the call in progress, for a supervisor (decosim.heartbeat)
        b.call, b.seq = 3, b.seq + 1
        status = self._c_step(self._c_comp, t, h, 1)
        b.call = 0
        if status > WARNING:
            raise self.step_refused(t, h, status, mark)

    def step_refused(self, t: float, h: float, status: int, mark: int | None = None) -> RunEnded | FmuError:
        """What ``fmi2DoStep(t, h)`` returning ``status`` means (both engines ask this).

        ``fmi2Discard`` with ``fmi2Terminated`` true (the FMU asks to end the
        simulation, FMI 2.0 section 4.2.3) is a :class:`~decosim.errors.RunEnded`
        naming the FMU's ``fmi2LastSuccessfulTime``; anything else an
        :class:`~decosim.errors.FmuError`. Both carry the FMU's messages logged
        since ``mark`` (default: its last message).
        """
        if mark is None:
            mark = max(0, self._log.mark - 1) if self._log is not None else 0
        says = self._fmu_says(mark)
        if status == fmi2Discard and self._fmu is not None:
            terminated = last = None
            with contextlib.suppress(Exception):
                terminated = bool(self._fmu.getBooleanStatus(fmi2Terminated))
            with contextlib.suppress(Exception):
                last = float(self._fmu.getRealStatus(fmi2LastSuccessfulTime))
            if terminated:
                where = f", stopping at t = {last:.6g} s" if last is not None else ""
                return RunEnded(self.name, f"fmi2DoStep({t:.6g}, {h:.6g}) returned fmi2Discard with "
                                f"fmi2Terminated{where}{says}")  # fmt: skip
            return FmuError(
                f"{self.where}: doStep at t = {t:.6g} s returned fmi2Discard without asking to terminate "
                f"(fmi2Terminated {'false' if terminated is False else 'unknown'}); decosim does not retry "
                f"smaller steps: try a smaller communication step{says}"
            )
        inner = FMICallException(function="fmi2DoStep", status=status)
        return FmuError(f"{self.where}: doStep at t = {t:.6g} s failed: {inner}{says}")

    def get_real(self, names: Sequence[str]) -> np.ndarray:
        """Read any Real variables by name (slow path, for tests and tools)."""
        assert self._fmu is not None
        return np.array(self._fmu.getReal([self._vars[n].valueReference for n in names]))

    def release(self) -> None:
        """End a run but keep the instance: ``fmi2Terminate``; the next :meth:`initialize` resets it."""
        if self._fmu is not None and self._initialized:
            self._initialized = False
            with contextlib.suppress(FMICallException):  # an instance in error: the reset decides
                self._fmu.terminate()

    def _free(self) -> None:
        fmu, self._fmu = self._fmu, None
        self._initialized = self._used = False
        if fmu is not None:
            with contextlib.suppress(Exception):  # best effort: an instance that failed to reset
                fmu.freeInstance()

    def terminate(self) -> None:
        """Terminate and free the instance."""
        if self._fmu is not None:
            fmu, self._fmu = self._fmu, None
            try:
                if self._initialized:
                    fmu.terminate()
            except FMICallException:
                pass
            finally:
                fmu.freeInstance()
            self._initialized = self._used = False
            self._att = None
            self._y_ok = False
