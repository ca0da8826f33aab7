"""Metrics, figures and printed table of a ``building-open-loop-lq`` run (:mod:`.open_loop`).

The realised cost of a case is Eq. 2-4 with the interaction weight of Eq. 2-6,
``1/2 int_0^T (x^T (Q + L^T R_z L) x + u^T R u) dt + 1/2 x(T)^T F x(T)``, from
the recorded drifts and drift velocities ``x`` (``x_i - x_{i-1}``, ``v_i - v_{i-1}``
of the Floor FMUs) and the recorded actuator inputs ``u``: the state part by the
trapezoid rule on the 1 ms communication grid, the control part exactly for
held inputs (``h sum_k u_k^T R u_k``).
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

__all__ = ["open_loop_figures", "open_loop_metrics", "open_loop_table_text", "realised_cost", "states"]


def states(run: Any, case: str) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``time``, the drift-coordinate state ``x`` (``n x 6``) and the inputs ``u`` (``n x 3``) of a case."""
    floors = list(run.meta["floors"])
    df = run.read_case(case, [f"{f}.{s}" for f in floors for s in ("x", "v", "u")])
    pos = np.column_stack([np.zeros(len(df))] + [df[f"{f}.x"].to_numpy(float) for f in floors])
    vel = np.column_stack([np.zeros(len(df))] + [df[f"{f}.v"].to_numpy(float) for f in floors])
    x = np.empty((len(df), 2 * len(floors)))
    x[:, 0::2], x[:, 1::2] = np.diff(pos, axis=1), np.diff(vel, axis=1)
    u = np.column_stack([df[f"{f}.u"].to_numpy(float) for f in floors])
    return df["time"].to_numpy(float), x, u


def realised_cost(t: np.ndarray, x: np.ndarray, u: np.ndarray, Q: Any, R: Any, F: Any) -> float:
    """The module's cost of recorded ``x`` and held ``u`` on the grid ``t`` (the last ``u`` unused)."""
    Q, R, F = (np.asarray(W, float) for W in (Q, R, F))
    h = np.diff(t)
    state = np.trapezoid(np.einsum("ki,ij,kj->k", x, Q, x), t)
    control = float(np.sum(h * np.einsum("ki,ij,kj->k", u[:-1], R, u[:-1])))
    return float(0.5 * (state + control) + 0.5 * x[-1] @ F @ x[-1])


def open_loop_metrics(run: Any) -> Any:
    """Per case and storey: realised cost and its gaps, the design's figures, peak drift and force."""
    import pandas as pd

    info = run.meta["open_loop"]
    W = info["weights"]
    designs = info["designs"]
    opt = designs["centralised"]["optimum"]
    costs = {}
    for case in run.case_names:
        t, x, u = states(run, case)
        costs[case] = (realised_cost(t, x, u, W["Q"], W["R"], W["F"]), x, u)
    ref = costs["centralised"][0] if "centralised" in costs else float("nan")
    rows = []
    for case, (J, x, u) in costs.items():
        d = designs.get(case, {})
        for i in range(u.shape[1]):
            rows.append({"case": case, "storey": i + 1, "realised_cost": J,
                         "gap_to_optimum": (J - opt) / opt, "gap_to_centralised_run": (J - ref) / ref,
                         "design_cost": d.get("design_cost", np.nan), "own_optimum": d.get("optimum", np.nan),
                         "iterations": d.get("iterations", 0), "subsystem_solves": d.get("solves", 0),
                         "design_wall_time_s": d.get("wall_time", 0.0), "converged": d.get("converged", True),
                         "peak_drift_m": float(np.abs(x[:, 2 * i]).max()),
                         "peak_force_N": float(np.abs(u[:, i]).max())})  # fmt: skip
    return pd.DataFrame(rows)


def open_loop_figures(run: Any, out: Path, progress: Callable[[str], None] | None = None) -> list[Path]:
    """``open_loop_displacement.png`` (every case, per storey) and ``open_loop_cost_gap.png``
    (relative gap of each iterate's cost to the optimum of the method's own cost, semilog)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from decosim.families.plotting import save_figure

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    floors = list(run.meta["floors"])
    paths = []
    if progress is not None:
        progress("open_loop_displacement.png")
    fig, axes = plt.subplots(len(floors), 1, figsize=(7, 7), sharex=True)
    for case in run.case_names:
        df = run.read_case(case, [f"{f}.x" for f in floors])
        for i, ax in enumerate(np.atleast_1d(axes)):
            ax.plot(df["time"], 1e3 * df[f"{floors[i]}.x"], lw=0.9, label=case)
            ax.set_ylabel(f"floor {i + 1} x [mm]")
    np.atleast_1d(axes)[0].legend(fontsize=7, ncol=2)
    np.atleast_1d(axes)[-1].set_xlabel("time [s]")
    fig.suptitle("open-loop LQ controls from x0: displacement relative to the ground")
    fig.tight_layout()
    paths.append(out / "open_loop_displacement.png")
    save_figure(fig, paths[-1], dpi=100)
    if progress is not None:
        progress("open_loop_cost_gap.png")
    fig, ax = plt.subplots(figsize=(7, 4))
    for case, d in run.meta["open_loop"]["designs"].items():
        hist = np.asarray(d["cost_history"], float)
        if hist.size:
            gap = np.abs(hist - d["optimum"]) / d["optimum"]
            ax.semilogy(np.arange(1, hist.size + 1), np.maximum(gap, 1e-16), lw=1.0, label=case)
    ax.set_xlabel("coordinator iteration (Tamura, three-level: top level)")
    ax.set_ylabel("|J_iterate - J*| / J*  (own cost)")
    ax.set_title("cost gap per iteration")
    ax.legend(fontsize=8)
    fig.tight_layout()
    paths.append(out / "open_loop_cost_gap.png")
    save_figure(fig, paths[-1], dpi=100)
    return paths


def open_loop_table_text(metrics: Any) -> str:
    """One line per case: design and realised costs, gaps, iterations, wall time, peak drifts."""
    lines = ["case | design cost | design gap to own optimum | realised cost | realised vs centralised run | "
             "iterations / subsystem solves | design time [s] | peak drift per storey [mm]",
             "--- | --- | --- | --- | --- | --- | --- | ---"]  # fmt: skip
    for case, g in metrics.groupby("case", sort=False):
        r = g.iloc[0]
        if np.isnan(r["design_cost"]):
            design = "- | -"
        else:
            gap = (r["design_cost"] - r["own_optimum"]) / r["own_optimum"]
            design = f"{r['design_cost']:.6g} | {gap:.1e}"
        its = "-" if not r["iterations"] else f"{int(r['iterations'])} / {int(r['subsystem_solves'])}"
        if not r["converged"]:
            its += " (limit)"
        drift = ", ".join(f"{v * 1e3:.2f}" for v in g["peak_drift_m"])
        vs = 100 * r["gap_to_centralised_run"]
        lines.append(f"{case} | {design} | {r['realised_cost']:.6g} | {vs:+.3f} % | {its} | "
                     f"{r['design_wall_time_s']:.2f} | {drift}")  # fmt: skip
    return "\n".join(lines)
