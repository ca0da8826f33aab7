"""Metrics, figures (analogous to Figs. 2-13 … 2-25) and the printed table of the chapter 2 runs.

Metrics per case and storey: ``peak_drift_m`` (the thesis's "maximum
inter-floor displacement", Figs. 2-17, 2-21 … 2-24), ``rms_drift_m``,
``peak_displacement_m`` (relative to the ground, Fig. 2-25's "maximum
displacements"), ``peak_command_N`` (what the controller asks) and
``peak_force_N`` (what the actuator applies, after any fault).

Figures (file names carry the thesis figure number):

- ``fig2-13_decomposed_vs_aggregated.png``: the co-simulated floors (no control)
  against the aggregated printed Eq. 2-59 driven by the same ground motion;
- ``fig2-14/15/16_floor<i>_displacement.png``: no control, H-infinity, two-level;
- ``fig2-17_max_drift.png``: peak drift per storey of those three cases;
- ``fig2-18_floor1_force.png``: floor 1 actuator force, two-level, no fault;
- ``fig2-19_floor1_actuator_fault.png``: commanded and applied force under the
  section 2.7.3.2 scenario; ``fig2-20_floor1_displacement_fault.png``;
- ``fig2-21/22/23_max_drift_fault_floor<i>.png``: no control, H-infinity and
  two-level with the scenario on floor ``i``;
- ``fig2-24_max_drift_coordinator_failure.png``;
- ``fig2-25_max_displacement_mismatch.png``;
- ``fig2-pnp_floor<i>_unplugged.png``: plug and play (no thesis figure).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

__all__ = ["claims", "compute_metrics", "figures", "table"]

NC, HI, TL = "no control", "H-inf", "two-level"
#: the actuator scenario's first fault (stuck at 5 s): ``peak_drift_after_5s_m`` is taken from here
LATE = 5.0


def _floors(run: Any) -> list[str]:
    return list(run.meta.get("floors", []))


def _read(run: Any, case: str, cols: Sequence[str]) -> pd.DataFrame:
    known = getattr(run, "columns", None)
    want = [c for c in cols if known is None or c in set(known)]
    return run.read_case(case, want)


def compute_metrics(run: Any) -> pd.DataFrame | None:
    """One row per case and storey (module docstring), or None without floors."""
    floors = _floors(run)
    if not floors:
        return None
    rows = []
    for case in run.case_names:
        cols = [f"{f}.{v}" for f in floors for v in ("drift", "x", "u")]
        cols += [f"act{i + 1}.y" for i in range(len(floors))]
        df = _read(run, case, cols)
        if df.empty:
            continue
        for i, f in enumerate(floors):
            d = df[f"{f}.drift"].to_numpy()
            late = df["time"].to_numpy() >= LATE
            row = {
                "case": case,
                "storey": i + 1,
                "peak_drift_m": float(np.abs(d).max()),
                "peak_drift_after_5s_m": float(np.abs(d[late]).max()) if late.any() else float("nan"),
                "rms_drift_m": float(np.sqrt(np.mean(d**2))),
                "peak_displacement_m": float(np.abs(df[f"{f}.x"].to_numpy()).max()),
            }
            for key, col in (("peak_command_N", f"act{i + 1}.y"), ("peak_force_N", f"{f}.u")):
                row[key] = float(np.abs(df[col].to_numpy()).max()) if col in df else float("nan")
            rows.append(row)
    if not rows:
        return None
    out = pd.DataFrame(rows)
    out["max_abs_drift"] = out["peak_drift_m"]  # the names decosim.campaign summarises
    out["max_abs_x"] = out["peak_displacement_m"]
    return out


# ----------------------------------------------------------------------------------
# the thesis's statements against the run
# ----------------------------------------------------------------------------------
def _peak(m: pd.DataFrame, case: str, col: str = "peak_drift_m") -> np.ndarray | None:
    sub = m[m["case"] == case].sort_values("storey")
    return None if sub.empty else sub[col].to_numpy()


def _cm(a: np.ndarray) -> str:
    """Drifts in metres as ``"1.23, 4.56 cm"``."""
    return ", ".join(f"{100 * v:.2f}" for v in a) + " cm"


def _pct(a: np.ndarray) -> str:
    """Relative changes as signed percentages ``"+1.2, -3.4"``."""
    return ", ".join(f"{100 * v:+.1f}" for v in a)


def claims(m: pd.DataFrame) -> list[tuple[str, str, str]]:
    """``(thesis statement, what our run shows, holds?)`` for the statements of section 2.7.3.2."""
    out: list[tuple[str, str, str]] = []
    h, t, nc = _peak(m, HI), _peak(m, TL), _peak(m, NC)
    if h is not None and t is not None:
        out.append(_claim_no_fault(h, t, nc))
    out += _claims_actuator_fault(m, h, t)
    cf = _peak(m, "two-level, coordinator failure")
    if cf is not None and h is not None:
        rel = np.abs(cf - h) / h
        out.append((
            "Fig. 2-24 / 2.8: coordinator failure: local LQRs alone, performance similar to H-inf",
            f"peak drift local only {_cm(cf)}; H-inf {_cm(h)} (differ by {100 * rel.max():.0f} % "
            "at most; 'similar' read as within 15 %)",
            "yes" if rel.max() < 0.15 else "no",
        ))  # fmt: skip
    out += _claims_mismatch(m)
    if h is not None and t is not None:
        out += _claims_plug_and_play(m)
    return out


def _claim_no_fault(h: np.ndarray, t: np.ndarray, nc: np.ndarray | None) -> tuple[str, str, str]:
    """Fig. 2-17: H-infinity slightly better on floors 1-2, the two-level scheme on floor 3."""
    n = len(h)
    ok = bool(np.all(h[: min(2, n)] < t[: min(2, n)])) and (n < 3 or t[2] < h[2])
    return (
        "Fig. 2-17: no fault, H-inf slightly better on floors 1-2, two-level best on floor 3",
        f"peak drift H-inf {_cm(h)}; two-level {_cm(t)}" + (f"; none {_cm(nc)}" if nc is not None else ""),
        "yes" if ok else "no",
    )


def _claims_actuator_fault(
    m: pd.DataFrame, h: np.ndarray | None, t: np.ndarray | None
) -> list[tuple[str, str, str]]:
    """Figs. 2-21 … 2-23: with an actuator fault on floor k the two-level scheme drifts least."""
    out: list[tuple[str, str, str]] = []
    for k in (1, 2, 3):
        hf, tf = (
            _peak(m, f"H-inf, actuator fault floor {k}"),
            _peak(m, f"two-level, actuator fault floor {k}"),
        )
        if hf is None or tf is None:
            continue
        hl = _peak(m, f"H-inf, actuator fault floor {k}", "peak_drift_after_5s_m")
        tl = _peak(m, f"two-level, actuator fault floor {k}", "peak_drift_after_5s_m")
        ok = bool(np.all(tf <= hf))
        out.append((
            f"Fig. 2-{20 + k}: actuator fault floor {k}: two-level gives the least displacement",
            f"peak drift H-inf {_cm(hf)}; two-level {_cm(tf)}; after the fault onset (t >= 5 s) "
            f"H-inf {_cm(hl)}, two-level {_cm(tl)}; increase over its own no-fault peak: H-inf "
            + (f"{_pct(hf / h - 1)} %, two-level " if h is not None else "")
            + (f"{_pct(tf / t - 1)} %" if t is not None else ""),
            "yes" if ok else ("partly" if np.any(tf <= hf) else "no"),
        ))  # fmt: skip
    return out


def _claims_mismatch(m: pd.DataFrame) -> list[tuple[str, str, str]]:
    """Fig. 2-25: with a -10 % model mismatch H-infinity is the more robust on floors 1-2."""
    out: list[tuple[str, str, str]] = []
    hn, tn = _peak(m, HI, "peak_displacement_m"), _peak(m, TL, "peak_displacement_m")
    for label, what in (("mismatch", "mass and stiffness"), ("stiffness mismatch", "stiffness only")):
        hm = _peak(m, f"H-inf, {label}", "peak_displacement_m")
        tm = _peak(m, f"two-level, {label}", "peak_displacement_m")
        if hm is None or tm is None or hn is None or tn is None:
            continue
        dh, dt = hm / hn - 1, tm / tn - 1
        better = bool(np.all(hm[:2] < tm[:2]))
        out.append((
            f"Fig. 2-25: -10 % mismatch ({what}): H-inf more robust on floors 1-2",
            f"peak displacement H-inf {_cm(hm)}, two-level {_cm(tm)}; change from the correct model: "
            f"H-inf {_pct(dh)} %, "
            f"two-level {_pct(dt)} %",
            ("yes" if better else "no") + " (read as: smaller displacement with the wrong model); "
            + ("H-inf" if np.all(np.abs(dh[:2]) < np.abs(dt[:2])) else "two-level")
            + " changes less on floors 1-2",
        ))  # fmt: skip
    return out


def _claims_plug_and_play(m: pd.DataFrame) -> list[tuple[str, str, str]]:
    """Section 2.7.2.2: with a floor's actuator unplugged the two-level scheme keeps performance."""
    tu = [
        c
        for c in m["case"].unique()
        if str(c).startswith("two-level, floor ") and str(c).endswith("unplugged")
    ]
    if not tu:
        return []
    k = tu[0].split()[2]
    hu = _peak(m, f"H-inf, floor {k} unplugged", "peak_drift_after_5s_m")
    tuv = _peak(m, tu[0], "peak_drift_after_5s_m")
    h5, t5 = _peak(m, HI, "peak_drift_after_5s_m"), _peak(m, TL, "peak_drift_after_5s_m")
    if hu is None or tuv is None or h5 is None or t5 is None:
        return []
    dh, dt = hu / h5 - 1, tuv / t5 - 1
    return [(
        f"2.7.2.2 plug and play: floor {k}'s actuator removed, the two-level scheme keeps "
        "performance (compensation redistributes the control)",
        f"peak drift after 5 s, change from no fault: two-level "
        f"{_pct(dt)} %; "
        f"H-inf {_pct(dh)} %",
        "yes" if dt.max() <= dh.max() else "no",
    )]  # fmt: skip


def table(m: pd.DataFrame) -> str:
    """The per-case peak drifts and forces, then the thesis's statements beside our numbers."""
    if m is None or m.empty:
        return ""
    lines = ["Chapter 2 (section 2.7.3): peak inter-storey drift [cm] / peak actuator force [kN]", ""]
    n = int(m["storey"].max())
    head = f"{'case':<42}" + "".join(f"{'drift ' + str(i + 1):>9}" for i in range(n))
    head += "".join(f"{'F' + str(i + 1):>8}" for i in range(n))
    lines.append(head)
    for case, sub in m.groupby("case", sort=False):
        sub = sub.sort_values("storey")
        row = f"{case:<42}" + "".join(f"{100 * v:9.3f}" for v in sub["peak_drift_m"])
        row += "".join(f"{v / 1e3:8.2f}" for v in sub["peak_force_N"])
        lines.append(row)
    lines += ["", "Thesis statement | our run | holds"]
    for claim, ours, ok in claims(m):
        lines.append(f"- {claim}\n    ours: {ours}\n    holds: {ok}")
    return "\n".join(lines) + "\n"


# ----------------------------------------------------------------------------------
# figures
# ----------------------------------------------------------------------------------
def _bars(ax: Any, m: pd.DataFrame, cases: Sequence[str], col: str, title: str) -> None:
    present = [c for c in cases if not m[m["case"] == c].empty]
    if not present:
        return
    n = int(m["storey"].max())
    w = 0.8 / len(present)
    for j, c in enumerate(present):
        v = _peak(m, c, col)
        ax.bar(np.arange(1, n + 1) + (j - (len(present) - 1) / 2) * w, 100 * v, w, label=c)
    ax.set_xlabel("floor")
    ax.set_ylabel("cm")
    ax.set_xticks(np.arange(1, n + 1))
    ax.set_title(title)
    ax.legend(fontsize=8)


def figures(run: Any, metrics: pd.DataFrame | None, out: Path,
            progress: Callable[[str], None] | None = None) -> list[Path]:  # fmt: skip
    """Write the figures of the module docstring (those whose cases the run has)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from decosim.families.plotting import save_figure

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    paths: list[Path] = []

    def save(fig: Any, name: str) -> None:
        if progress is not None:
            progress(name)
        fig.subplots_adjust(left=0.12, right=0.97, bottom=0.11, top=0.9)
        p = out / name
        save_figure(fig, p, dpi=100)
        paths.append(p)

    ctx = _Figures(run, metrics, _floors(run), set(run.case_names), plt, save)
    _fig_2_13(ctx)
    base = [c for c in (NC, HI, TL) if c in ctx.cases]
    _figs_2_14_to_2_16(ctx, base)
    if metrics is not None and not metrics.empty:
        fig, ax = plt.subplots(figsize=(7, 4))
        _bars(ax, metrics, base, "peak_drift_m", "Fig. 2-17: maximum inter-floor displacement")
        save(fig, "fig2-17_max_drift.png")
    _figs_2_18_to_2_20(ctx)
    if metrics is not None and not metrics.empty:
        _figs_2_21_to_2_25(ctx)
    _fig_plug_and_play(ctx)
    return paths


@dataclass(frozen=True)
class _Figures:
    """What every figure of :func:`figures` needs: the run, its metrics, pyplot and ``save``."""

    run: Any
    metrics: pd.DataFrame | None
    floors: list[str]
    cases: set[str]
    plt: Any
    save: Callable[[Any, str], None]


def _fig_2_13(ctx: _Figures) -> None:
    """Fig. 2-13: decomposed co-simulation against the aggregated printed Eq. 2-59."""
    floors, plt = ctx.floors, ctx.plt
    if NC not in ctx.cases or len(floors) != 3:
        return
    from decosim.design.coordinator import building_subsystems

    df = _read(ctx.run, NC, ["ground.value", *[f"{f}.drift" for f in floors]])
    if "ground.value" not in df:
        return
    import scipy.signal as sig

    A = building_subsystems().full_A()
    E = np.array([[0.0], [-1.0], [0.0], [0.0], [0.0], [0.0]])
    sysm = sig.StateSpace(A, E, np.eye(6)[0::2], np.zeros((3, 1)))
    _, y, _ = sig.lsim(sysm, df["ground.value"].to_numpy(), df["time"].to_numpy())
    fig, axs = plt.subplots(3, 1, figsize=(8, 7), sharex=True)
    for i, ax in enumerate(axs):
        ax.plot(df["time"], 100 * df[f"{floors[i]}.drift"], label="decomposed (one FMU per floor)")
        ax.plot(df["time"], 100 * y[:, i], "--", label="aggregated Eq. 2-59")
        ax.set_ylabel(f"drift {i + 1} [cm]")
    axs[0].legend(fontsize=8)
    axs[0].set_title("Fig. 2-13: decomposed against aggregated, no control")
    axs[-1].set_xlabel("time [s]")
    ctx.save(fig, "fig2-13_decomposed_vs_aggregated.png")


def _figs_2_14_to_2_16(ctx: _Figures, base: Sequence[str]) -> None:
    """Figs. 2-14 … 2-16: each floor's displacement, no control, H-infinity and two-level."""
    if not base:
        return
    frames = {c: _read(ctx.run, c, [f"{f}.x" for f in ctx.floors]) for c in base}
    for i, f in enumerate(ctx.floors[:3]):
        fig, ax = ctx.plt.subplots(figsize=(8, 3.5))
        for c in base:
            ax.plot(frames[c]["time"], 100 * frames[c][f"{f}.x"], label=c, lw=0.8)
        ax.set_xlabel("time [s]")
        ax.set_ylabel("displacement [cm]")
        ax.set_title(f"Fig. 2-{14 + i}: floor {i + 1} displacement")
        ax.legend(fontsize=8)
        ctx.save(fig, f"fig2-{14 + i}_floor{i + 1}_displacement.png")


def _figs_2_18_to_2_20(ctx: _Figures) -> None:
    """Figs. 2-18 … 2-20: floor 1's actuator force, its malfunction, and the displacement under it."""
    plt, cases = ctx.plt, ctx.cases
    f1 = ctx.floors[0] if ctx.floors else None
    if f1 and TL in cases:
        df = _read(ctx.run, TL, ["act1.y"])
        fig, ax = plt.subplots(figsize=(8, 3.5))
        ax.plot(df["time"], df["act1.y"] / 1e3, lw=0.8)
        ax.set_xlabel("time [s]")
        ax.set_ylabel("force [kN]")
        ax.set_title("Fig. 2-18: floor 1 actuator force, two-level, no fault")
        ctx.save(fig, "fig2-18_floor1_force.png")
    fc = "two-level, actuator fault floor 1"
    if not (f1 and fc in cases):
        return
    df = _read(ctx.run, fc, ["act1.y", f"{f1}.u", f"{f1}.x"])
    fig, ax = plt.subplots(figsize=(8, 3.5))
    ax.plot(df["time"], df["act1.y"] / 1e3, lw=0.8, label="commanded")
    ax.plot(
        df["time"],
        df[f"{f1}.u"] / 1e3,
        lw=0.8,
        label="applied (stuck 5-10 s, noise 10-12 s, failed > 18 s)",
    )
    ax.set_xlabel("time [s]")
    ax.set_ylabel("force [kN]")
    ax.legend(fontsize=8)
    ax.set_title("Fig. 2-19: floor 1 actuator malfunction and failure (two-level)")
    ctx.save(fig, "fig2-19_floor1_actuator_fault.png")
    if TL in cases:
        ok = _read(ctx.run, TL, [f"{f1}.x"])
        fig, ax = plt.subplots(figsize=(8, 3.5))
        ax.plot(ok["time"], 100 * ok[f"{f1}.x"], lw=0.8, label="normal")
        ax.plot(df["time"], 100 * df[f"{f1}.x"], lw=0.8, label="actuator faults")
        ax.set_xlabel("time [s]")
        ax.set_ylabel("displacement [cm]")
        ax.legend(fontsize=8)
        ax.set_title("Fig. 2-20: floor 1 displacement, two-level control")
        ctx.save(fig, "fig2-20_floor1_displacement_fault.png")


def _figs_2_21_to_2_25(ctx: _Figures) -> None:
    """Figs. 2-21 … 2-25: peak drifts under actuator faults and coordinator failure; mismatch."""
    plt, cases, metrics = ctx.plt, ctx.cases, ctx.metrics
    for k in (1, 2, 3):
        cs = [NC, f"H-inf, actuator fault floor {k}", f"two-level, actuator fault floor {k}"]
        if cs[2] in cases:
            fig, ax = plt.subplots(figsize=(7, 4))
            _bars(ax, metrics, cs, "peak_drift_m", f"Fig. 2-{20 + k}: maximum inter-floor displacement, "
                  f"floor {k} actuator fault")  # fmt: skip
            ctx.save(fig, f"fig2-{20 + k}_max_drift_fault_floor{k}.png")
    if "two-level, coordinator failure" in cases:
        fig, ax = plt.subplots(figsize=(7, 4))
        _bars(ax, metrics, [HI, TL, "two-level, coordinator failure"], "peak_drift_m",
              "Fig. 2-24: maximum inter-floor displacement, coordinator failure")  # fmt: skip
        ctx.save(fig, "fig2-24_max_drift_coordinator_failure.png")
    if "two-level, mismatch" in cases:
        fig, ax = plt.subplots(figsize=(7, 4))
        _bars(ax, metrics, [HI, "H-inf, mismatch", "H-inf, stiffness mismatch", TL, "two-level, mismatch",
                            "two-level, stiffness mismatch"], "peak_displacement_m",
              "Fig. 2-25: maximum displacements, -10 % mismatch and correct model")  # fmt: skip
        ctx.save(fig, "fig2-25_max_displacement_mismatch.png")


def _fig_plug_and_play(ctx: _Figures) -> None:
    """Plug and play (no thesis figure): drift and force of the floor whose actuator is unplugged."""
    unplug = ctx.run.meta.get("unplug")
    if not unplug:
        return
    k = int(unplug[0])
    cs = [c for c in (TL, f"two-level, floor {k} unplugged", f"H-inf, floor {k} unplugged") if c in ctx.cases]
    if len(cs) <= 1:
        return
    fk = ctx.floors[k - 1]
    fig, axs = ctx.plt.subplots(2, 1, figsize=(8, 6), sharex=True)
    for c in cs:
        df = _read(ctx.run, c, [f"{fk}.drift", f"{fk}.u"])
        axs[0].plot(df["time"], 100 * df[f"{fk}.drift"], lw=0.8, label=c)
        axs[1].plot(df["time"], df[f"{fk}.u"] / 1e3, lw=0.8, label=c)
    for ax in axs:
        ax.axvspan(float(unplug[1]), float(unplug[2]), color="0.9")
    axs[0].set_ylabel(f"drift {k} [cm]")
    axs[1].set_ylabel(f"force {k} [kN]")
    axs[1].set_xlabel("time [s]")
    axs[0].legend(fontsize=8)
    axs[0].set_title(f"Plug and play: floor {k} actuator unplugged {unplug[1]:g}-{unplug[2]:g} s")
    ctx.save(fig, f"fig2-pnp_floor{k}_unplugged.png")
