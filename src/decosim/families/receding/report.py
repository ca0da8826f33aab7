r"""Metrics, tables and figures of ``building-receding-horizon``.

Per case and storey: ``peak_drift_m`` and ``peak_force_N`` (the force the
actuator applies). Per case (repeated on its rows):

- ``cost``: the quadratic cost of the run,
  ``J = 1/2 \int_0^{t_f} (x^T Q x + u^T R u) dt`` with ``x`` the storeys' drifts
  and drift rates (Eq. 2-37), ``u`` the applied forces and the local
  controllers' ``Q_i``, ``R_i`` (reading R2.5), trapezoidal on the record;
- ``traffic_per_step``: values the coordinator exchanged per communication step,
  the receding-horizon coordinators' own count (``rh_*.traffic``) over the
  steps, the two-level coordinator's ``2N`` states received and ``N``
  compensations sent per update; 0 for the methods without a coordinator;
- ``iterations_per_solve``: the receding-horizon higher level's mean iterations
  (three-level prediction: the subsystem solves of both coordinators).

Figures: ``fig-rh_peak_drift.png`` (peak drift per storey and method) and
``fig-rh_plug_and_play.png`` (its change with a storey unplugged).
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from decosim.families.receding.system import METHODS

__all__ = ["compute_metrics", "figures", "table"]

_GROUP_PREFIX = {"gc": "rh_gc", "ip": "rh_ip", "tl": "rh_tl"}


def _label(case: str) -> tuple[str, bool]:
    """``(method, unplugged)`` of a case name."""
    method, _, rest = case.partition(", floor ")
    return method, bool(rest)


def _weights(run: Any, n: int) -> tuple[np.ndarray, float]:
    d = run.designs.get("lqr1", {})
    return np.asarray(d.get("Q", [1.0, 1.0]), float), float(d.get("R", 1e-8))


def _traffic(run: Any, group: str | None, df: pd.DataFrame, n: int) -> float:
    steps = max(len(df) - 1, 1)
    if group in _GROUP_PREFIX:
        col = f"{_GROUP_PREFIX[group]}.traffic"
        return float(df[col].iloc[-1]) / steps if col in df else float("nan")
    if group == "lqr":
        k = int(run.designs.get("coordinator", {}).get("period_steps", 1))
        return 3.0 * n / k
    return 0.0


def _case_rows(run: Any, case: str, floors: list[str]) -> list[dict[str, Any]]:
    n = len(floors)
    method, unplugged = _label(case)
    group = METHODS.get(method)
    cols = [f"{f}.{v}" for f in floors for v in ("drift", "v", "u")]
    if group in _GROUP_PREFIX:
        cols += [f"{_GROUP_PREFIX[group]}.{s}" for s in ("traffic", "iterations", "solves")]
    known = set(getattr(run, "columns", None) or cols)
    df = run.read_case(case, [c for c in cols if c in known])
    if df.empty:
        return []
    t = df["time"].to_numpy()
    Q, R = _weights(run, n)
    dens = np.zeros_like(t)
    for i, f in enumerate(floors):
        rate = df[f"{f}.v"].to_numpy() - (df[f"{floors[i - 1]}.v"].to_numpy() if i else 0.0)
        dens += Q[0] * df[f"{f}.drift"].to_numpy() ** 2 + Q[1] * rate**2 + R * df[f"{f}.u"].to_numpy() ** 2
    cost = 0.5 * float(np.trapezoid(dens, t))
    iters = float("nan")
    if group in _GROUP_PREFIX:
        p = _GROUP_PREFIX[group]
        iters = float(df[f"{p}.iterations"].iloc[-1]) / max(float(df[f"{p}.solves"].iloc[-1]), 1.0)
    traffic = _traffic(run, group, df, n)
    return [
        {
            "case": case,
            "method": method,
            "unplugged": unplugged,
            "storey": i + 1,
            "peak_drift_m": float(np.abs(df[f"{f}.drift"].to_numpy()).max()),
            "peak_force_N": float(np.abs(df[f"{f}.u"].to_numpy()).max()),
            "cost": cost,
            "traffic_per_step": traffic,
            "iterations_per_solve": iters,
        }
        for i, f in enumerate(floors)
    ]


def compute_metrics(run: Any) -> pd.DataFrame | None:
    """One row per case and storey (module docstring), or None without floors."""
    floors = list(run.meta.get("floors", []))
    if not floors:
        return None
    rows = [r for case in run.case_names for r in _case_rows(run, case, floors)]
    if not rows:
        return None
    out = pd.DataFrame(rows)
    out["max_abs_drift"] = out["peak_drift_m"]  # the name decosim.campaign summarises
    return out


def _pivot(m: pd.DataFrame, col: str, unplugged: bool) -> pd.DataFrame:
    sub = m[m["unplugged"] == unplugged]
    return sub.pivot_table(index="method", columns="storey", values=col, sort=False)


def comparison_table(m: pd.DataFrame) -> str:
    """Markdown: per method the peak drift per storey, the cost, the traffic and the peak force."""
    drift, force = _pivot(m, "peak_drift_m", False), _pivot(m, "peak_force_N", False)
    per_case = m[~m["unplugged"]].groupby("method", sort=False).first()
    n = drift.shape[1]
    head = " | ".join(f"drift {k} [cm]" for k in drift.columns)
    lines = [f"| method | {head} | cost J | traffic / step | iterations / solve | peak force [kN] |",
             "|---" * (n + 5) + "|"]  # fmt: skip
    for meth in drift.index:
        c = per_case.loc[meth]
        it = "" if np.isnan(c["iterations_per_solve"]) else f"{c['iterations_per_solve']:.1f}"
        drifts = " | ".join(f"{100 * v:.2f}" for v in drift.loc[meth])
        lines.append(
            f"| {meth} | {drifts} | {c['cost']:.3g} | {c['traffic_per_step']:.4g} | {it} | "
            f"{force.loc[meth].max() / 1e3:.2f} |"
        )
    return "\n".join(lines)


def plug_and_play_table(m: pd.DataFrame) -> str:
    """Markdown: per method the change of each storey's peak drift with the storey unplugged."""
    base, cut = _pivot(m, "peak_drift_m", False), _pivot(m, "peak_drift_m", True)
    if cut.empty:
        return ""
    unplugged = m[m["unplugged"]]["case"].iloc[0].partition(", ")[2]
    head = " | ".join(f"storey {k}" for k in cut.columns)
    lines = [f"| method ({unplugged}) | {head} |", "|---" * (cut.shape[1] + 1) + "|"]
    for meth in cut.index:
        rel = (cut.loc[meth] - base.loc[meth]) / base.loc[meth]
        cells = " | ".join(
            f"{100 * b:.2f} -> {100 * c:.2f} cm ({100 * r:+.1f} %)"
            for b, c, r in zip(base.loc[meth], cut.loc[meth], rel, strict=True)
        )
        lines.append(f"| {meth} | {cells} |")
    return "\n".join(lines)


def table(m: pd.DataFrame) -> str:
    """Both tables, as printed by ``decosim run building-receding-horizon``."""
    pnp = plug_and_play_table(m)
    return comparison_table(m) + ("\n\nPlug and play (peak drift over the run):\n\n" + pnp if pnp else "")


def figures(
    run: Any, metrics: pd.DataFrame | None, out: Path, progress: Callable[[str], None] | None = None
) -> list[Path]:
    """The two figures of the module docstring."""
    if metrics is None or metrics.empty:
        return []
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from decosim.families.plotting import save_figure

    made = []
    for name, unplugged in (("fig-rh_peak_drift.png", False), ("fig-rh_plug_and_play.png", True)):
        if progress is not None:
            progress(name)
        d = _pivot(metrics, "peak_drift_m", unplugged)
        if d.empty:
            continue
        if unplugged:
            d = (
                100
                * (d - _pivot(metrics, "peak_drift_m", False).loc[d.index])
                / _pivot(metrics, "peak_drift_m", False).loc[d.index]
            )
        else:
            d = 100 * d
        fig, ax = plt.subplots(figsize=(8, 4))
        w = 0.8 / len(d.index)
        for j, meth in enumerate(d.index):
            ax.bar(np.arange(d.shape[1]) + j * w, d.loc[meth].to_numpy(), w, label=meth)
        ax.set_xticks(np.arange(d.shape[1]) + 0.4 - w / 2, [f"storey {k}" for k in d.columns])
        ax.set_ylabel("change of peak drift [%]" if unplugged else "peak drift [cm]")
        ax.legend(fontsize=8)
        fig.tight_layout()
        path = Path(out) / name
        save_figure(fig, path, dpi=120)
        made.append(path)
    return made
