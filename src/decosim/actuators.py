"""Command ranges of actuator inputs: declared, counted, and clipped on request.

A plant input ``p`` declares the range of the commands its device takes with
two FMU parameters, ``p_min`` and ``p_max`` (the Floor FMU: ``u_min = 0``,
``u_max = 2.25`` V, reading R3.12). They are parameters, not the input's
``min``/``max`` attributes, because an FMU refuses an input value outside its
declared ``min``/``max`` (FMI 2.0 section 2.2.7) and the thesis's unbounded
commands must still run; as parameters they travel with the device's model
(its model description says them) and can be changed per component or case
like any other parameter (``[cases.parameters] floor1 = {u_max = 5.0}``).

- With ``[simulation] saturate = true`` every connected input with a range
  gets a ``saturate`` manipulator (:data:`decosim.faults.FAULT_KINDS`) after
  its faults, so the plant receives the command clipped to the range; both
  engines run it (the native kernel's ``gather``).
- In every run the demanded command (``factor * source + offset`` of the
  connection, from the recorded source, before faults and clipping) is counted
  after the cases: its extremes and the share of recorded points outside the
  range go into ``metrics.csv`` and ``run.json`` (``commands``), and one line
  on stderr warns when a controller demands more than the range.

A clipped input is held over each step like any manipulated input (no input
slope is passed to an interpolating FMU), as the fault manipulators are.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

from decosim.errors import ConfigError
from decosim.system import CaseSpec, FaultSpec, SystemSpec

__all__ = [
    "CommandRange",
    "CommandTap",
    "command_ranges",
    "command_stats",
    "merge_metrics",
    "recorded",
    "saturated_case",
    "warning_line",
]


@dataclass(frozen=True)
class CommandRange:
    """The declared command range of one connected input.

    Attributes
    ----------
    target : str
        The plant input, ``"floor1.u"``.
    low, high : float
        The range (``-inf`` / ``inf`` where a side is not declared).
    source : str
        The connection's source, ``"ctrl1.u"``.
    factor, offset : float
        The connection's transformation: demand = ``factor * source + offset``.
    """

    target: str
    low: float
    high: float
    source: str
    factor: float = 1.0
    offset: float = 0.0


def _starts(unit: Any) -> dict[str, Any]:
    """The unit's parameters and their start values in its model description (none for other units)."""
    md = getattr(unit, "model_description", None)
    if md is None or not hasattr(unit, "parameter_names"):
        return {}
    starts = {v.name: v.start for v in md.modelVariables}
    return {n: starts.get(unit.fmu_name(n)) for n in unit.parameter_names()}


def _declared(unit: Any, port: str, starts: Mapping[str, Any], base: Mapping[str, Any],
              case: Mapping[str, Any]) -> dict[str, float]:  # fmt: skip
    """``{"low", "high"}`` from the parameters ``port_min`` / ``port_max`` (case, component, FMU)."""
    out: dict[str, float] = {}
    for side, suffix, default in (("low", "_min", -math.inf), ("high", "_max", math.inf)):
        name = port + suffix
        if name not in starts:
            out[side] = default
            continue
        raw = case.get(name, base.get(name, starts[name]))
        try:
            value = float(raw)
        except (TypeError, ValueError):
            raise ConfigError(f"{unit.name}.{name}: expected a number, got {raw!r}") from None
        if math.isnan(value):
            raise ConfigError(f"{unit.name}.{name}: expected a number, got nan")
        out[side] = value
    return out


def command_ranges(system: SystemSpec, assembly: Any, case: CaseSpec) -> tuple[CommandRange, ...]:
    """The command range of every connected input of an enabled unit that declares one.

    Raises
    ------
    ConfigError
        For ``<input>_min`` above ``<input>_max`` (naming the instance and the case).
    """
    units = {u.name: u for u in assembly.units}
    base = getattr(assembly, "base_parameters", {}) or {}
    starts: dict[Any, dict[str, Any]] = {}  # per model description and port map: a tall building has one
    out = []
    for c in system.connections:
        inst, port = c.dst.split(".", 1)
        unit = units.get(inst)
        if unit is None or inst in case.disable:
            continue
        key = (
            id(getattr(unit, "model_description", unit)),
            tuple(sorted(getattr(unit, "port_map", {}).items())),
        )
        if key not in starts:
            starts[key] = _starts(unit)
        if port + "_min" not in starts[key] and port + "_max" not in starts[key]:
            continue
        r = _declared(unit, port, starts[key], base.get(inst, {}), case.parameters.get(inst, {}))
        if r["low"] == -math.inf and r["high"] == math.inf:
            continue
        if r["low"] > r["high"]:
            raise ConfigError(
                f"case {case.name!r}: {inst}.{port}_min = {r['low']:g} is above "
                f"{inst}.{port}_max = {r['high']:g}; expected a command range low <= high"
            )
        out.append(CommandRange(c.dst, r["low"], r["high"], c.src, float(c.factor), float(c.offset)))
    return tuple(out)


def recorded(system: SystemSpec, assembly: Any, cases: Sequence[CaseSpec]) -> tuple[str, ...] | None:
    """``system.record`` plus what the demand of each ranged input is counted from.

    The recorded input itself is the demand where no fault and no clipping act
    on it; otherwise (or when it is not recorded) the connection's source is
    added. ``None`` (every signal) stays ``None``.
    """
    if system.record is None:
        return None
    from fnmatch import fnmatchcase

    pats = system.record
    plain = {p for p in pats if not any(ch in p for ch in "*?[")}
    globs = [p for p in pats if p not in plain]

    def is_recorded(name: str) -> bool:
        return name in plain or any(fnmatchcase(name, p) for p in globs)

    faulted = {f.target for f in system.faults} | {f.target for c in cases for f in c.faults}
    extra: dict[str, None] = {}
    for c in cases:
        for r in command_ranges(system, assembly, c):
            as_is = not system.saturate and r.target not in faulted  # the input is the demand
            if as_is and is_recorded(r.target):
                continue
            if not is_recorded(r.source):
                extra[r.source] = None
    return (*pats, *extra) if extra else pats


def saturated_case(system: SystemSpec, assembly: Any, case: CaseSpec) -> CaseSpec:
    """``case`` with a ``saturate`` manipulator after the faults of each ranged input (``system.saturate``).

    Unchanged without ``[simulation] saturate``; the same value for the same
    arguments, so the master's plan of the checked case is the one that runs.
    """
    if not getattr(system, "saturate", False):
        return case
    sat = tuple(
        FaultSpec(r.target, "saturate", -math.inf, math.inf, low=r.low, high=r.high, where=r.target)
        for r in command_ranges(system, assembly, case)
    )
    return dataclasses.replace(case, faults=(*case.faults, *sat)) if sat else case


def command_stats(
    run: Any, ranges: Mapping[str, Sequence[CommandRange]], streamed: Mapping[str, Any] | None = None
) -> list[dict[str, Any]]:
    """Per case and ranged input: the demanded command's extremes and share outside the range.

    ``ranges`` maps case names to their :func:`command_ranges`. The demand is
    ``factor * source + offset`` at the recorded points (the recorded input
    itself where :func:`recorded` left the source out); a case without rows
    gives no row. ``streamed`` maps a case to its rows computed while it was
    recorded (:class:`CommandTap`); the other cases are read from ``run``.
    """

    rows: list[dict[str, Any]] = []
    have = set(getattr(run, "case_names", ()))
    for case, all_rs in ranges.items():
        if case not in have or not all_rs:
            continue
        got = (streamed or {}).get(case)
        if got is not None:
            rows += got
            continue
        for k in range(0, len(all_rs), _CHUNK):  # a tall building: memory bounded by one chunk
            rows += _chunk_stats(run, case, all_rs[k : k + _CHUNK])
    return rows


#: ranged inputs whose columns :func:`command_stats` reads at a time
_CHUNK = 64


def _demand_column(r: CommandRange, columns: Any) -> str | None:
    """The recorded column ``r``'s demand is computed from (its source, else its input), or None."""
    if r.source in columns:
        return r.source
    return r.target if r.target in columns else None  # recorded() kept it: no fault, no clip on it


def _demanded(r: CommandRange, column: str, values: Any) -> Any:
    """The demand of ``r`` from the recorded ``values`` of ``column`` (:func:`_demand_column`)."""
    import numpy as np

    d = np.asarray(values, dtype=np.float64)
    return r.factor * d + r.offset if column == r.source else d


def _stats_row(case: str, r: CommandRange, d_min: float, d_max: float, frac: float) -> dict[str, Any]:
    return {"case": case, "input": r.target, "low": r.low, "high": r.high,
            "demand_min": d_min, "demand_max": d_max, "saturated_frac": frac}  # fmt: skip


def _chunk_stats(run: Any, case: str, rs: Sequence[CommandRange]) -> list[dict[str, Any]]:
    """:func:`command_stats` rows of one case's ranged inputs ``rs``, read together."""
    import numpy as np

    rows: list[dict[str, Any]] = []
    frame = run.read_case(case, sorted({r.source for r in rs} | {r.target for r in rs}))
    for r in rs:
        column = _demand_column(r, frame.columns)
        if column is None or not len(frame):
            continue
        d = _demanded(r, column, frame[column])
        out = (d < r.low) | (d > r.high)
        rows.append(_stats_row(case, r, float(np.min(d)), float(np.max(d)), float(np.mean(out))))
    return rows


class CommandTap:
    """:func:`command_stats` of one case, computed while it is recorded (:mod:`decosim.taps`).

    Parameters
    ----------
    ranges : sequence of CommandRange
        The case's ranged inputs (:func:`command_ranges`).
    """

    def __init__(self, ranges: Sequence[CommandRange]) -> None:
        self.ranges = tuple(ranges)
        self.case = ""
        self.rows = 0
        self.failed: str | None = None

    def begin(self, case: str, names: Sequence[str]) -> None:
        """Find each range's demand among the recorded ``names``."""
        import numpy as np

        self.case, self.rows, self.failed = case, 0, None
        where = {n: j for j, n in enumerate(names)}
        used = [(r, _demand_column(r, where)) for r in self.ranges]
        self._used = [(r, c, where[c]) for r, c in used if c is not None]  # range, column, its index
        n = len(self._used)
        self._min, self._max = np.full(n, np.inf), np.full(n, -np.inf)
        self._out = np.zeros(n, dtype=np.int64)

    def add(self, columns: Any, time: Any) -> None:
        """Reduce the next rows (``columns[j]``: signal ``j``'s stored values) of every used range."""
        import numpy as np

        self.rows += len(time)
        for k, (r, column, j) in enumerate(self._used):
            d = _demanded(r, column, columns[j])
            self._min[k] = np.minimum(self._min[k], np.min(d)) if len(d) else self._min[k]
            self._max[k] = np.maximum(self._max[k], np.max(d)) if len(d) else self._max[k]
            self._out[k] += int(np.count_nonzero((d < r.low) | (d > r.high)))

    def result(self) -> list[dict[str, Any]] | None:
        """The case's :func:`command_stats` rows, None for a case without rows."""
        if self.rows == 0:
            return None
        n = self.rows
        return [_stats_row(self.case, r, float(self._min[k]), float(self._max[k]), float(self._out[k] / n))
                for k, (r, _, _) in enumerate(self._used)]  # fmt: skip


def merge_metrics(metrics: Any, rows: Sequence[Mapping[str, Any]]) -> Any:
    """``metrics`` with the :func:`command_stats` columns; the rows as a table where there are none.

    A metrics frame with ``case`` and ``instance`` columns (one row per plant)
    gets ``<input>_demand_min``, ``<input>_demand_max`` and
    ``<input>_saturated_frac`` on the rows of the input's instance; one with
    only ``case`` gets ``<instance>.<input>_...`` columns.
    """
    import pandas as pd

    if not rows:
        return metrics
    long = pd.DataFrame(list(rows))
    if metrics is None or not len(metrics) or "case" not in metrics.columns:
        return long
    keys = ["case", "instance"] if "instance" in metrics.columns else ["case"]
    stats = ("demand_min", "demand_max", "saturated_frac")
    split = long["input"].astype(str).str.split(".", n=1, expand=True)
    long = long.assign(instance=split[0], port=split[1])
    # one column set per port name (per instance row) or per input (one row per case),
    # all merged at once: linear in the number of ranged inputs
    name = "port" if len(keys) == 2 else "input"
    wide = long.pivot_table(index=keys, columns=name, values=list(stats), aggfunc="first", sort=False)
    wide.columns = [f"{col}_{stat}" for stat, col in wide.columns]
    order = [f"{col}_{stat}" for col in dict.fromkeys(long[name]) for stat in stats]
    wide = wide[[c for c in order if c in wide.columns]].reset_index()
    new = [c for c in wide.columns if c not in keys and c not in metrics.columns]
    return metrics.merge(wide[[*keys, *new]], on=keys, how="left")


#: at most this many distinct demands in the warning line (the most saturated first)
MOST_LISTED = 4


def _short(names: Sequence[str]) -> str:
    """``a, b`` — or ``a, b, …, z (N inputs)`` for more than three."""
    if len(names) <= 3:
        return ", ".join(names)
    return f"{names[0]}, {names[1]}, …, {names[-1]} ({len(names)} inputs)"


def warning_line(rows: Sequence[Mapping[str, Any]], saturate: bool) -> str | None:
    """One line naming each input whose demanded command left its range, or None."""
    worst: dict[str, dict[str, Any]] = {}
    cases: dict[str, int] = {}
    for r in rows:
        if r["saturated_frac"] <= 0:
            continue
        w = worst.setdefault(r["input"], dict(r))
        w["demand_min"] = min(w["demand_min"], r["demand_min"])
        w["demand_max"] = max(w["demand_max"], r["demand_max"])
        w["saturated_frac"] = max(w["saturated_frac"], r["saturated_frac"])
        cases[r["input"]] = cases.get(r["input"], 0) + 1
    if not worst:
        return None
    n_cases = len({r["case"] for r in rows})
    groups: dict[str, list[str]] = {}  # inputs that demanded alike share one entry
    for k, w in sorted(worst.items(), key=lambda kw: -kw[1]["saturated_frac"]):
        text = (
            f"demanded {w['demand_min']:.3g} ... {w['demand_max']:.3g} "
            f"for range [{w['low']:g}, {w['high']:g}] "
            f"({cases[k]} of {n_cases} cases, up to {100 * w['saturated_frac']:.1f} % of the points)"
        )
        groups.setdefault(text, []).append(k)
    parts = [f"{_short(names)} {text}" for text, names in list(groups.items())[:MOST_LISTED]]
    if len(groups) > MOST_LISTED:
        rest = sum(len(n) for n in list(groups.values())[MOST_LISTED:])
        parts.append(f"{rest} more input(s) (metrics.csv has each)")
    what = "clipped to the range" if saturate else "not clipped: [simulation] saturate = true clips them"
    return f"decosim: warning: commands outside the declared range ({what}): " + "; ".join(parts)
