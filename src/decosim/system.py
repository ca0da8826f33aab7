"""The system description: components, connections, faults, cases, recording.

Pure data (frozen dataclasses) with no runtime state, loaded from a TOML system
file by :func:`load_system` or built in Python. Everything is checked on load;
an error names the file, the field and what was expected. The runtime
(:mod:`decosim.master`) never stores anything on these objects.

System file layout (see ``examples/building-3.toml`` for a documented file)::

    name = "my-building"
    [simulation]   step = 0.001, stop = 30.0, scheme = "gauss-seidel" | "jacobi",
                   inputs = "linear" | "hold"
    [[components]] name, type = "fmu" | "record" | "ismc", plus the type's fields
    [[connections]] from = "a.y", to = "b.u", factor = 1.0, offset = 0.0
    [[faults]]     target = "floor1.u", kind = "step" | "stuck" | "noise", ...
    [[cases]]      name, parameters = {comp = {param = value}}, disable = [...], faults = [...]
    [record]       signals = ["floor1.x", ...]   (default: every connected signal)
"""

from __future__ import annotations

import math
import tomllib
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from decosim.errors import ConfigError

__all__ = [
    "COMPONENT_TYPES",
    "FAULT_KINDS",
    "CaseSpec",
    "ComponentSpec",
    "ConnectionSpec",
    "FaultSpec",
    "SystemSpec",
    "load_system",
    "parse_system",
]

COMPONENT_TYPES = ("fmu", "record", "ismc")
FAULT_KINDS = ("step", "stuck", "noise")
SCHEMES = ("gauss-seidel", "jacobi")


@dataclass(frozen=True)
class ComponentSpec:
    """One component: an FMU, a recorded signal source or a controller.

    Attributes
    ----------
    name : str
        Instance name (no dots).
    type : str
        One of :data:`COMPONENT_TYPES`.
    options : dict
        The type's fields as written in the file (``fmu``, ``parameters``,
        ``record``, ``scale``, ``plant``, ``design``, ...).
    where : str
        ``"<file>: components[<i>] (<name>)"`` for error messages.
    """

    name: str
    type: str
    options: Mapping[str, Any] = field(default_factory=dict)
    where: str = ""


@dataclass(frozen=True)
class ConnectionSpec:
    """``to = factor * from + offset`` at every communication point."""

    src: str
    dst: str
    factor: float = 1.0
    offset: float = 0.0
    where: str = ""

    @property
    def src_parts(self) -> tuple[str, str]:
        """(instance, variable) of the source."""
        inst, var = self.src.split(".", 1)
        return inst, var

    @property
    def dst_parts(self) -> tuple[str, str]:
        """(instance, variable) of the destination."""
        inst, var = self.dst.split(".", 1)
        return inst, var


@dataclass(frozen=True)
class FaultSpec:
    """An actuator fault ``f = -K(t) u`` applied to a connected input.

    Attributes
    ----------
    target : str
        ``"instance.input"``: the plant input the fault acts on (between the
        controller output and the plant).
    kind : str
        ``"step"``: effectiveness loss ``K`` from ``start`` to ``stop``
        (0.7 = 70 % fault, 1.0 = failure); ``"stuck"``: the input keeps the
        value it had at ``start``; ``"noise"``: uniform noise in ``[low, high]``
        replaces the input (thesis section 2.7.3.2 uses [0, 8000]).
    start, stop : float
        Active interval [s]; ``stop = inf`` means to the end.
    K : float
        Loss of effectiveness for ``"step"`` (0 <= K <= 1).
    low, high : float
        Noise interval for ``"noise"``.
    seed : int
        Random seed of ``"noise"`` (runs are reproducible).
    """

    target: str
    kind: str
    start: float = 0.0
    stop: float = math.inf
    K: float = 1.0
    low: float = 0.0
    high: float = 0.0
    seed: int = 0
    where: str = ""


@dataclass(frozen=True)
class CaseSpec:
    """One run variant: parameter overrides, disabled components, faults."""

    name: str
    parameters: Mapping[str, Mapping[str, Any]] = field(default_factory=dict)
    disable: tuple[str, ...] = ()
    faults: tuple[FaultSpec, ...] = ()
    where: str = ""


@dataclass(frozen=True)
class SystemSpec:
    """A whole system file.

    Attributes
    ----------
    name : str
        System name (used for the default output folder).
    step, stop : float
        Communication step and stop time [s]; the grid is ``k * step``.
    scheme : str
        ``"gauss-seidel"`` or ``"jacobi"``.
    inputs : str
        ``"linear"`` (interpolate/extrapolate continuous inputs where the FMU
        can) or ``"hold"`` (zero-order hold); see :mod:`decosim.master`.
    engine : str
        ``"auto"`` (the compiled loop of :mod:`decosim.engine` when every unit
        and fault is supported, else Python), ``"native"`` or ``"python"``.
    components, connections : tuple
        The structure.
    faults : tuple of FaultSpec
        Faults active in every case.
    cases : tuple of CaseSpec
        Variants; at least one (``"nominal"`` when the file has none).
    record : tuple of str or None
        Signals to record (``inst.var``); ``None`` = every output and connected input.
    source : Path or None
        The file it was read from (relative paths resolve against its folder).
    """

    name: str
    step: float
    stop: float
    components: tuple[ComponentSpec, ...]
    connections: tuple[ConnectionSpec, ...] = ()
    scheme: str = "gauss-seidel"
    inputs: str = "linear"
    engine: str = "auto"
    faults: tuple[FaultSpec, ...] = ()
    cases: tuple[CaseSpec, ...] = (CaseSpec("nominal"),)
    record: tuple[str, ...] | None = None
    source: Path | None = None
    meta: Mapping[str, Any] = field(default_factory=dict)

    @property
    def base_dir(self) -> Path:
        """Folder relative paths resolve against."""
        return self.source.parent if self.source is not None else Path.cwd()

    def component(self, name: str) -> ComponentSpec:
        """The component called ``name``."""
        for c in self.components:
            if c.name == name:
                return c
        raise KeyError(name)

    @property
    def n_steps(self) -> int:
        """Number of communication steps."""
        return round(self.stop / self.step)


# ---------------------------------------------------------------------------------
def _req(table: Mapping[str, Any], key: str, kind: type | tuple[type, ...], where: str) -> Any:
    if key not in table:
        raise ConfigError(f"{where}: missing field {key!r}")
    return _typed(table[key], kind, f"{where}.{key}")


def _typed(value: Any, kind: type | tuple[type, ...], where: str) -> Any:
    kinds = kind if isinstance(kind, tuple) else (kind,)
    if float in kinds and isinstance(value, int) and not isinstance(value, bool):
        value = float(value)
    if not isinstance(value, kinds) or (isinstance(value, bool) and bool not in kinds):
        names = " or ".join(k.__name__ for k in kinds)
        raise ConfigError(f"{where}: expected {names}, got {value!r}")
    return value


def _signal(value: Any, where: str) -> str:
    value = _typed(value, str, where)
    parts = value.split(".")
    if len(parts) != 2 or not all(parts):
        raise ConfigError(f"{where}: expected 'instance.variable', got {value!r}")
    return value


def _fault(raw: Any, where: str) -> FaultSpec:
    raw = _typed(raw, dict, where)
    target = _signal(_req(raw, "target", str, where), f"{where}.target")
    kind = _req(raw, "kind", str, where)
    if kind not in FAULT_KINDS:
        raise ConfigError(f"{where}.kind: expected one of {FAULT_KINDS}, got {kind!r}")
    allowed = {"target", "kind", "start", "stop", "K", "low", "high", "seed"}
    extra = set(raw) - allowed
    if extra:
        raise ConfigError(f"{where}: unknown field(s) {sorted(extra)}; allowed {sorted(allowed)}")
    start = _typed(raw.get("start", 0.0), float, f"{where}.start")
    stop = _typed(raw.get("stop", math.inf), float, f"{where}.stop")
    if stop <= start:
        raise ConfigError(f"{where}: stop ({stop}) must be after start ({start})")
    K = _typed(raw.get("K", 1.0), float, f"{where}.K")
    if kind == "step" and not 0.0 <= K <= 1.0:
        raise ConfigError(f"{where}.K: loss of effectiveness must be in [0, 1], got {K}")
    low = _typed(raw.get("low", 0.0), float, f"{where}.low")
    high = _typed(raw.get("high", 0.0), float, f"{where}.high")
    if kind == "noise" and high <= low:
        raise ConfigError(f"{where}: noise needs high > low, got [{low}, {high}]")
    seed = _typed(raw.get("seed", 0), int, f"{where}.seed")
    return FaultSpec(target, kind, start, stop, K, low, high, seed, where)


def parse_system(data: Mapping[str, Any], source: Path | None = None) -> SystemSpec:
    """Check a parsed system table and build the :class:`SystemSpec`.

    Raises
    ------
    ConfigError
        For any field that is missing, of the wrong type or inconsistent,
        naming ``source`` and the field.
    """
    f = str(source) if source is not None else "<system>"
    known = {"name", "simulation", "components", "connections", "faults", "cases", "record", "meta"}
    extra = set(data) - known
    if extra:
        raise ConfigError(f"{f}: unknown top-level field(s) {sorted(extra)}; allowed {sorted(known)}")
    name = _typed(data.get("name", source.stem if source else "system"), str, f"{f}: name")
    sim = _typed(data.get("simulation", {}), dict, f"{f}: simulation")
    step = _req(sim, "step", float, f"{f}: simulation")
    if not step > 0:
        raise ConfigError(f"{f}: simulation.step must be a positive number of seconds, got {step}")
    stop = _req(sim, "stop", float, f"{f}: simulation")
    if not stop > 0:
        raise ConfigError(f"{f}: simulation.stop must be positive, got {stop}")
    n = stop / step
    if abs(n - round(n)) > 1e-9 * max(1.0, n):
        raise ConfigError(
            f"{f}: simulation.stop ({stop}) must be a whole number of steps ({step}); got {n:.6g}"
        )
    scheme = _typed(sim.get("scheme", "gauss-seidel"), str, f"{f}: simulation.scheme")
    if scheme not in SCHEMES:
        raise ConfigError(f"{f}: simulation.scheme must be one of {SCHEMES}, got {scheme!r}")
    inputs = _typed(sim.get("inputs", "linear"), str, f"{f}: simulation.inputs")
    if inputs not in ("linear", "hold"):
        raise ConfigError(f"{f}: simulation.inputs must be 'linear' or 'hold', got {inputs!r}")
    engine = _typed(sim.get("engine", "auto"), str, f"{f}: simulation.engine")
    if engine not in ("auto", "native", "python"):
        raise ConfigError(f"{f}: simulation.engine must be 'auto', 'native' or 'python', got {engine!r}")
    extra = set(sim) - {"step", "stop", "scheme", "inputs", "engine"}
    if extra:
        raise ConfigError(
            f"{f}: simulation: unknown field(s) {sorted(extra)}; allowed step, stop, scheme, inputs, engine"
        )

    comps: list[ComponentSpec] = []
    seen: set[str] = set()
    raw_comps = _typed(data.get("components", []), list, f"{f}: components")
    if not raw_comps:
        raise ConfigError(f"{f}: components: at least one component is needed")
    for i, raw in enumerate(raw_comps):
        w = f"{f}: components[{i}]"
        raw = _typed(raw, dict, w)
        cname = _req(raw, "name", str, w)
        w = f"{w} ({cname})"
        if not cname or "." in cname:
            raise ConfigError(f"{w}.name: must be non-empty and contain no '.', got {cname!r}")
        if cname in seen:
            raise ConfigError(f"{w}.name: duplicate component name {cname!r}")
        seen.add(cname)
        ctype = _req(raw, "type", str, w)
        if ctype not in COMPONENT_TYPES:
            raise ConfigError(f"{w}.type: expected one of {COMPONENT_TYPES}, got {ctype!r}")
        opts = {k: v for k, v in raw.items() if k not in ("name", "type")}
        if ctype == "fmu":
            _req(opts, "fmu", str, w)
            _typed(opts.get("parameters", {}), dict, f"{w}.parameters")
        elif ctype == "record":
            _req(opts, "record", str, w)
            _typed(opts.get("scale", 1.0), float, f"{w}.scale")
        elif ctype == "ismc":
            plant = _req(opts, "plant", str, w)
            if plant not in {c.get("name") for c in raw_comps if isinstance(c, dict)}:
                raise ConfigError(f"{w}.plant: no component named {plant!r}")
        comps.append(ComponentSpec(cname, ctype, opts, w))

    conns: list[ConnectionSpec] = []
    for i, raw in enumerate(_typed(data.get("connections", []), list, f"{f}: connections")):
        w = f"{f}: connections[{i}]"
        raw = _typed(raw, dict, w)
        extra = set(raw) - {"from", "to", "factor", "offset"}
        if extra:
            raise ConfigError(f"{w}: unknown field(s) {sorted(extra)}; allowed from, to, factor, offset")
        src = _signal(_req(raw, "from", str, w), f"{w}.from")
        dst = _signal(_req(raw, "to", str, w), f"{w}.to")
        factor = _typed(raw.get("factor", 1.0), float, f"{w}.factor")
        offset = _typed(raw.get("offset", 0.0), float, f"{w}.offset")
        conns.append(ConnectionSpec(src, dst, factor, offset, w))

    faults = tuple(
        _fault(r, f"{f}: faults[{i}]")
        for i, r in enumerate(_typed(data.get("faults", []), list, f"{f}: faults"))
    )
    cases: list[CaseSpec] = []
    for i, raw in enumerate(_typed(data.get("cases", []), list, f"{f}: cases")):
        w = f"{f}: cases[{i}]"
        raw = _typed(raw, dict, w)
        cname = _req(raw, "name", str, w)
        w = f"{w} ({cname})"
        extra = set(raw) - {"name", "parameters", "disable", "faults"}
        if extra:
            raise ConfigError(f"{w}: unknown field(s) {sorted(extra)}")
        params = _typed(raw.get("parameters", {}), dict, f"{w}.parameters")
        for comp, table in params.items():
            if comp not in seen:
                raise ConfigError(f"{w}.parameters: no component named {comp!r}")
            _typed(table, dict, f"{w}.parameters.{comp}")
        disable = tuple(_typed(raw.get("disable", []), list, f"{w}.disable"))
        for d in disable:
            if d not in seen:
                raise ConfigError(f"{w}.disable: no component named {d!r}")
        cfaults = tuple(
            _fault(r, f"{w}.faults[{j}]")
            for j, r in enumerate(_typed(raw.get("faults", []), list, f"{w}.faults"))
        )
        cases.append(CaseSpec(cname, params, disable, cfaults, w))
    if len({c.name for c in cases}) != len(cases):
        raise ConfigError(f"{f}: cases: case names must be unique")

    record = None
    if "record" in data:
        rec = _typed(data["record"], dict, f"{f}: record")
        record = tuple(
            _signal(s, f"{f}: record.signals[{i}]")
            for i, s in enumerate(_typed(rec.get("signals", []), list, f"{f}: record.signals"))
        )
    meta = _typed(data.get("meta", {}), dict, f"{f}: meta")
    return SystemSpec(
        name=name,
        step=step,
        stop=stop,
        components=tuple(comps),
        connections=tuple(conns),
        scheme=scheme,
        inputs=inputs,
        engine=engine,
        faults=faults,
        cases=tuple(cases) or (CaseSpec("nominal"),),
        record=record,
        source=source,
        meta=meta,
    )


def load_system(path: str | Path) -> SystemSpec:
    """Read and check a TOML system file.

    Raises
    ------
    ConfigError
        If the file is missing, is not valid TOML, or any field is wrong.
    """
    path = Path(path)
    try:
        text = path.read_text()
    except OSError as exc:
        raise ConfigError(f"{path}: cannot read system file ({exc.strerror})") from exc
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{path}: not valid TOML ({exc})") from exc
    return parse_system(data, path.resolve())
