r"""Fault detection and isolation on the section 2.7.3 building (sections 2.6.1-2.6.2).

One full observer per storey FMU (Eq. 2-31, :mod:`decosim.design.fault_detection`)
on the two-level controlled building under a ground-motion record. Subsystem
``i`` is floor ``i`` (states ``x_i``, ``v_i`` relative to the ground, both
measured: ``W_i = I``); its known inputs are its actuator command ``u_i``, the
ground acceleration, and the interaction ``z_i``: the neighbours' measured
``x``, ``v`` and the command of the actuator above (its force on floor ``i``,
``f = u`` for the linear actuator of reading R2.2). Residuals: ``2 N`` channels,
``(x_i, v_i)`` of each observer. ``floors=`` runs the same on a generated building of
``N`` uniform storeys.

Fault classes (Eqs. 2-29/2-30; reading R2.10):

- **actuator** ``f_ci``: loss of effectiveness ``K = 0.5`` of ``floor<i>.u`` (a ``step`` fault);
- **interaction** ``f_zi``: the interconnection signal floor ``i`` receives from its
  neighbour loses half its value (``step`` ``K = 0.5`` on ``floor<i>.x_above``, the top
  floor: ``x_below``): a damaged connection;
- **sensor** ``f_si``: a bias on the measured ``x_i``: a ``bias`` fault on every controller
  input that reads it (local LQRs, coordinator) and the same bias on what the observers read
  (the recorded ``floor<i>.x`` is the true state).

Isolation by structured residuals (:func:`isolate`): a sensor bias reaches its
observer's ``x`` channel directly (first alarm on an ``x`` channel); an actuator
fault of storey ``i`` drives floors ``i`` and ``i - 1`` (its force on the floor
below enters observer ``i - 1`` through the commanded ``f_above``), an
interaction fault floor ``i`` only. So every class is isolable except actuator
1 against interaction 1 (both reach observer 1 alone, through the same state).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np

from decosim.design.fault_detection import SampledObserver, first_alarms, full_observer, residuals, thresholds

__all__ = [
    "CLASSES",
    "NOISE",
    "POLES",
    "FaultCase",
    "Measured",
    "calibrate",
    "detection_table",
    "evaluate",
    "fault_cases",
    "isolate",
    "observers",
    "run_residuals",
    "simulate",
    "study",
]

#: Observer error poles [1/s] (reading R2.10).
POLES = (-40.0, -50.0)
#: Measurement noise std (x [m], v [m/s]) added to the recorded signals (reading R2.10).
NOISE = (1e-5, 1e-4)
#: Fault classes in the order of the printed table.
CLASSES = ("actuator", "interaction", "sensor")
_W_ORDER = ("u", "ag", "x_below", "v_below", "x_above", "v_above", "f_above")


@dataclass(frozen=True)
class FaultCase:
    """One injected fault: ``kind`` in :data:`CLASSES`, storey ``floor`` (1-based), onset ``start`` [s]."""

    kind: str
    floor: int
    start: float = 5.0
    size: float = 0.5  # K of the step faults, bias [m] of a sensor fault

    def decosim_faults(self, connections: Sequence[dict[str, str]] = ()) -> list[dict[str, Any]]:
        """The ``[[faults]]`` tables; a sensor fault biases every input in ``connections`` that
        reads ``floor<i>.x``, except the floors' own coupling (the true displacement)."""
        if self.kind == "actuator":
            return [{"target": f"floor{self.floor}.u", "kind": "step", "K": self.size, "start": self.start}]
        if self.kind == "interaction":
            above = any(c["to"] == f"floor{self.floor}.x_above" for c in connections)
            port = "x_above" if above or not connections else "x_below"
            return [
                {"target": f"floor{self.floor}.{port}", "kind": "step", "K": self.size, "start": self.start}
            ]
        return [
            {"target": c["to"], "kind": "bias", "offset": self.size, "start": self.start}
            for c in connections
            if c["from"] == f"floor{self.floor}.x" and not c["to"].startswith("floor")
        ]


def fault_cases(start: float = 5.0, sensor_bias: float = 1e-3, floors: int = 3) -> list[FaultCase]:
    """Every class on every storey, with the sizes of the printed table."""
    out = []
    for kind in CLASSES:
        for f in range(1, floors + 1):
            out.append(FaultCase(kind, f, start, sensor_bias if kind == "sensor" else 0.5))
    return out


def detection_table(
    record: str = "builtin:elcentro-1940-ns",
    stop: float = 10.0,
    faults: Sequence[dict[str, Any]] = (),
    floors: int | None = None,
) -> dict[str, Any]:
    """The two-level building with ``faults``, Jacobi coupling and held inputs (what the
    sampled observers model exactly), recording what the observers read.

    ``floors``: None for the section 2.7.3 building, a number for a generated building of
    that many uniform storeys (:func:`decosim.families.building.building_system`)."""
    from decosim.families.building.generator import building_system
    from decosim.families.two_level.system import add_two_level, ch2_building

    name = "building-detection"
    if floors is None:
        t = ch2_building(stop=stop, cases="basic", hinf=False, record=record, name=name)
    else:
        base = building_system(floors, controllers=False, stop=stop, record=record, name=name)
        t = add_two_level(base, cases="basic", hinf=False, name=name)
    t["simulation"] = dict(t["simulation"], scheme="jacobi", inputs="hold")
    case: dict[str, Any] = {"name": "two-level"}
    if faults:
        case["faults"] = [dict(f) for f in faults]
    t["cases"] = [case]
    floors = t["meta"]["floors"]
    t["record"] = {"signals": ["ground.value"] + [f"{f}.{s}" for f in floors for s in ("x", "v")]
                   + [f"act{i + 1}.y" for i in range(len(floors))]}  # fmt: skip
    return t


def observers(units: dict[str, Any], floors: Sequence[str], h: float,
              poles: Sequence[float] = POLES) -> list[SampledObserver]:  # fmt: skip
    """One sampled full observer per storey FMU, from the FMU's own linearisation."""
    from decosim.kinds.fmu import linearize_plant

    out = []
    for f in floors:
        _, lm = linearize_plant("detection", f, units, ("x", "v"), {"inputs": _W_ORDER}, {})
        B = np.column_stack([lm.B[:, lm.inputs.index(n)] for n in _W_ORDER])
        out.append(full_observer(lm.A, B, np.eye(2), h, poles))
    return out


@dataclass(frozen=True)
class Measured:
    """What one co-simulation gives the observers: time, true ``x, v`` per floor
    (``floors x N x 2``), commands ``u`` (``N x floors``), ground acceleration, observers."""

    t: np.ndarray
    y: np.ndarray
    u: np.ndarray
    ag: np.ndarray
    observers: tuple[SampledObserver, ...]


def simulate(record: str = "builtin:elcentro-1940-ns", stop: float = 10.0,
             fault: FaultCase | None = None, floors: int | None = None) -> Measured:  # fmt: skip
    """Co-simulate the building (``floors``: :func:`detection_table`) with ``fault``."""
    from decosim.assembly import assemble
    from decosim.master import Master
    from decosim.system import parse_system

    table = detection_table(record, stop, floors=floors)
    if fault is not None:
        table = detection_table(record, stop, fault.decosim_faults(table["connections"]), floors)
    system = parse_system(table)
    asm = assemble(system)
    with Master(asm.units, system.connections, system.step, system.scheme, system.record, system.inputs,
                controller_outputs=system.controller_outputs) as m:  # fmt: skip
        res = m.run(system.stop, system.cases[0], system.faults)
        floors = list(system.meta["floors"])
        obs = observers({u.name: u for u in asm.units}, floors, system.step)
    y = np.stack([np.column_stack([res[f"{f}.x"], res[f"{f}.v"]]).astype(float) for f in floors])
    u = np.column_stack([np.asarray(res[f"act{i + 1}.y"], float) for i in range(len(floors))])
    return Measured(np.asarray(res.time, float), y, u, np.asarray(res["ground.value"], float), tuple(obs))


def run_residuals(
    sim: Measured,
    fault: FaultCase | None = None,
    *,
    noise: tuple[float, float] = NOISE,
    seed: int = 0,
) -> np.ndarray:
    """The ``2 N`` residual channels (``x_1, v_1, x_2, …``) of ``sim``'s measurements with
    seeded Gaussian noise (std ``noise = (x [m], v [m/s])``) and, for a sensor ``fault``, its
    bias on ``x`` from its onset (what the observers read)."""
    t, n = sim.t, sim.y.shape[0]
    rng = np.random.default_rng(seed)
    y = sim.y + rng.normal(size=sim.y.shape) * np.asarray(noise)
    if fault is not None and fault.kind == "sensor":
        y[fault.floor - 1, t >= fault.start, 0] += fault.size
    zero = np.zeros((len(t), 2))
    chans = []
    for i in range(n):
        below = y[i - 1] if i > 0 else zero
        above = y[i + 1] if i < n - 1 else zero
        f_above = sim.u[:, i + 1] if i < n - 1 else np.zeros(len(t))
        w = np.column_stack([sim.u[:, i], sim.ag, below, above, f_above])
        chans.append(residuals(sim.observers[i], y[i], w))
    return np.hstack(chans)


def isolate(first: np.ndarray, window: float = 0.5) -> tuple[str, int] | None:
    """The fault ``(class, floor)`` from the channels' first alarm times (``x_1, v_1, x_2, …``),
    or None without alarm; ``("actuator/interaction", 1)`` where the classes are not isolable."""
    if np.all(np.isnan(first)):
        return None
    t0 = np.nanmin(first)
    c0 = int(np.nanargmin(first))
    if c0 % 2 == 0:
        return ("sensor", c0 // 2 + 1)
    fired = {
        c // 2 + 1 for c in range(1, len(first), 2) if not np.isnan(first[c]) and first[c] <= t0 + window
    }
    if len(fired) == 1:
        f = fired.pop()
        return ("actuator/interaction", 1) if f == 1 else ("interaction", f)
    return ("actuator", max(fired))


def calibrate(
    records: Sequence[str] | None = None, stop: float = 10.0, factor: float = 1.2, floors: int | None = None
) -> dict[str, Any]:
    """Thresholds from fault-free runs on ``records`` (default every built-in record).

    Rule (reading R2.10): ``tau_c = factor * max |r_c|`` over one seeded noise realisation of
    every record's fault-free run. The false alarms are then counted on a fresh realisation
    (the thresholds' own would pass by construction).

    Returns ``tau``, ``fault_free`` (per record, the channels alarming on the fresh
    realisation), ``fault_free_max`` (per record, max ``|r|`` per channel), ``sims`` (the
    fault-free :class:`Measured` per record) and ``observers``.
    """
    from decosim.records import BUILTIN_RECORDS

    recs = list(records) if records is not None else [f"builtin:{n}" for n in BUILTIN_RECORDS]
    sims = {r: simulate(r, stop, floors=floors) for r in recs}
    free = {r: run_residuals(s, seed=k) for k, (r, s) in enumerate(sims.items())}
    tau = thresholds(list(free.values()), factor)
    fault_free = {
        r: int(np.sum(~np.isnan(first_alarms(run_residuals(s, seed=1000 + k), tau, s.t))))
        for k, (r, s) in enumerate(sims.items())
    }
    peaks = {r: np.abs(v).max(axis=0) for r, v in free.items()}
    return {"tau": tau, "fault_free": fault_free, "fault_free_max": peaks, "sims": sims,
            "observers": sims[recs[0]].observers}  # fmt: skip


def evaluate(r: np.ndarray, t: np.ndarray, tau: np.ndarray, start: float) -> dict[str, Any]:
    """One run's residuals ``r`` against ``tau`` for a fault from ``start`` (``inf``: no fault):
    ``delay_s`` (first alarm after ``start`` minus ``start``, ``nan`` if none), ``isolated``
    (:func:`isolate`, ``"none"``) and ``false_alarms`` (channels alarming before ``start``)."""
    pre = t < start
    nan = np.full(r.shape[1], np.nan)
    before = first_alarms(r[pre], tau, t[pre]) if pre.any() else nan
    after = first_alarms(r[~pre], tau, t[~pre]) if (~pre).any() else nan
    found = isolate(after)
    return {
        "delay_s": float(np.nanmin(after) - start) if found else float("nan"),
        "isolated": f"{found[0]} {found[1]}" if found else "none",
        "false_alarms": int(np.sum(~np.isnan(before))),
    }


def study(
    records: Sequence[str] | None = None,
    stop: float = 10.0,
    cases: Sequence[FaultCase] | None = None,
    factor: float = 1.2,
    floors: int | None = None,
) -> dict[str, Any]:
    """:func:`calibrate` on ``records``, then each fault case (default :func:`fault_cases`) on
    El Centro 1940 NS with a fresh noise realisation (``floors``: :func:`detection_table`).

    Returns :func:`calibrate`'s entries and ``rows``: per case ``kind``, ``floor``,
    ``start_s`` and :func:`evaluate`'s ``delay_s``, ``isolated``, ``false_alarms``.
    """
    cal = calibrate(records, stop, factor, floors)
    elcentro = "builtin:elcentro-1940-ns"
    rows = []
    for k, fc in enumerate(cases if cases is not None else fault_cases(floors=floors or 3)):
        sim = simulate(elcentro, stop, fc, floors)
        got = evaluate(run_residuals(sim, fc, seed=2000 + k), sim.t, cal["tau"], fc.start)
        rows.append({"kind": fc.kind, "floor": fc.floor, "start_s": fc.start, **got})
    return {**cal, "rows": rows}


# ----------------------------------------------------------------------------------
# the example building-fault-detection: its system, metrics, figures and table
# ----------------------------------------------------------------------------------
def detection_building(stop: float = 10.0, records: Sequence[str] | None = None) -> dict[str, Any]:
    """The example ``building-fault-detection``: :func:`calibrate` (thresholds on every built-in
    record, their false alarms on a fresh noise realisation) stored in ``meta.detection``, and
    the system with the cases ``no fault`` and every fault of :func:`fault_cases`
    (``meta.detection.cases``: each case's fault class, storey, onset and size)."""
    res = calibrate(records, stop)
    t = detection_table("builtin:elcentro-1940-ns", stop)
    cases = {f"{fc.kind} fault floor {fc.floor}": fc for fc in fault_cases()}
    t["cases"] = [{"name": "no fault"}] + [
        {"name": name, "faults": fc.decosim_faults(t["connections"])} for name, fc in cases.items()
    ]
    t["meta"].update(
        method="fault_detection",
        readings=["R2.1", "R2.2", "R2.3", "R2.10"],
        detection={
            "tau": [float(v) for v in res["tau"]],
            "fault_free_alarms": res["fault_free"],
            "noise": list(NOISE),
            "cases": {name: asdict(fc) for name, fc in cases.items()},
            "observers": [
                {"Ad": o.Ad.tolist(), "Bd": o.Bd.tolist(), "L": o.L.tolist(), "h": o.h}
                for o in res["observers"]
            ],
        },
    )
    return t


def _from_run(run: Any, case: str) -> Measured:
    info = run.meta["detection"]
    floors = list(run.meta["floors"])
    obs = tuple(
        SampledObserver(np.array(o["Ad"]), np.array(o["Bd"]), np.eye(2), np.array(o["L"]), float(o["h"]))
        for o in info["observers"]
    )
    cols = ["ground.value"] + [f"{f}.{s}" for f in floors for s in ("x", "v")]
    cols += [f"act{i + 1}.y" for i in range(len(floors))]
    df = run.read_case(case, cols)
    y = np.stack([df[[f"{f}.x", f"{f}.v"]].to_numpy(float) for f in floors])
    u = np.column_stack([df[f"act{i + 1}.y"].to_numpy(float) for i in range(len(floors))])
    return Measured(df["time"].to_numpy(float), y, u, df["ground.value"].to_numpy(float), obs)


def _run_cases(run: Any) -> list[tuple[str, Measured, FaultCase | None]]:
    """The run's cases with their faults (``meta.detection.cases``; ``None``: no fault)."""
    spec = run.meta["detection"]["cases"]
    return [
        (case, _from_run(run, case), FaultCase(**spec[case]) if case in spec else None)
        for case in run.case_names
    ]


def detection_metrics(run: Any) -> Any:
    """Per case :func:`evaluate` (faults from 5 s; the ``no fault`` case over the whole run), and
    a last row with the calibration runs' false alarms on every record (``meta.detection``)."""
    import pandas as pd

    info = run.meta["detection"]
    tau = np.asarray(info["tau"])
    rows = []
    for k, (case, sim, fc) in enumerate(_run_cases(run)):
        r = run_residuals(sim, fc, seed=3000 + k)
        got = evaluate(r, sim.t, tau, fc.start if fc is not None else float("inf"))
        rows.append({"case": case, **got, "peak_r_over_tau": float((np.abs(r) / tau).max())})
    free = info["fault_free_alarms"]
    rows.append({"case": f"no fault, {len(free)} built-in records (fresh noise)", "delay_s": float("nan"),
                 "isolated": "none", "false_alarms": int(sum(free.values())),
                 "peak_r_over_tau": float("nan")})  # fmt: skip
    return pd.DataFrame(rows)


def detection_figures(run: Any, out: Any, progress: Any = None) -> list[Any]:
    """``detection_residuals.png``: ``max_c |r_c| / tau_c`` per case over time (alarm above 1)."""
    from pathlib import Path

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from decosim.families.plotting import save_figure

    tau = np.asarray(run.meta["detection"]["tau"])
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    if progress is not None:
        progress("detection_residuals.png")
    cases = _run_cases(run)
    fig, axes = plt.subplots(len(cases), 1, figsize=(7, 1.3 * len(cases) + 1), sharex=True)
    for k, (ax, (case, sim, fc)) in enumerate(zip(np.atleast_1d(axes), cases, strict=True)):
        r = np.abs(run_residuals(sim, fc, seed=3000 + k)) / tau
        for i in range(r.shape[1] // 2):
            ax.semilogy(
                sim.t,
                np.maximum(r[:, 2 * i : 2 * i + 2].max(axis=1), 1e-3),
                lw=0.7,
                label=f"observer {i + 1}",
            )
        ax.axhline(1.0, color="k", lw=0.8, ls="--")
        ax.set_ylabel(case, fontsize=7, rotation=0, ha="right")
    np.atleast_1d(axes)[0].legend(fontsize=7, ncol=3)
    np.atleast_1d(axes)[-1].set_xlabel("time [s] (faults from 5 s)")
    fig.suptitle("Eq. 2-31 residuals |r| / threshold per observer")
    fig.tight_layout()
    path = out / "detection_residuals.png"
    save_figure(fig, path, dpi=100)
    return [path]


def detection_table_text(metrics: Any) -> str:
    """Delay, isolation and false alarms (channels alarming before the onset) per case."""
    lines = ["case | detection delay [ms] | isolated as | false alarms [channels]", "--- | --- | --- | ---"]
    for _, row in metrics.iterrows():
        d = "-" if np.isnan(row["delay_s"]) else f"{row['delay_s'] * 1e3:.0f}"
        lines.append(f"{row['case']} | {d} | {row['isolated']} | {row['false_alarms']}")
    return "\n".join(lines)
