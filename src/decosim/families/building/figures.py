"""Figures of building runs (cf. thesis Figs. 3-7 … 3-30), readable for 3 or 300 storeys.

- ``ground_motion.png``: the ground acceleration [m/s2 and g].
- ``time_history_<nn>_<case>.png``: one multi-panel figure per case: ground
  acceleration, displacement relative to the ground and inter-storey drift of a
  few floors (first, the largest-drift storey, top), damper force and command.
- ``envelopes.png``: peak inter-storey drift ratio, peak displacement relative to
  the ground and peak absolute acceleration over height, every case
  (grouped bars up to :data:`BAR_LIMIT` storeys, profiles beyond).
- ``hysteresis.png``: damper force against stroke and against stroke rate for
  storey 1 and the largest-drift storey (passive, semi-active, first fault case).
- ``sliding.png``: the sliding variable sigma of a few controllers against the
  boundary layer +-beta, and the fraction of steps inside it per storey.

Units: time s, displacements and drifts cm, drift ratios %, accelerations
m/s2, forces kN, the damper command V (N through h0 = 1 N/V).
"""

from __future__ import annotations

import re
from collections.abc import Callable
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np
import pandas as pd
from matplotlib.ticker import MaxNLocator

from decosim.records import G

__all__ = ["BAR_LIMIT", "building_figures", "draw_figures"]

#: grouped bars up to this many storeys, height profiles beyond
BAR_LIMIT = 12
_BASE = ("no damper", "passive", "passive-on", "semi-active")


def _read(run: Any, case: str, want: list[str]) -> pd.DataFrame:
    from decosim.families.building.metrics import read_columns

    return read_columns(run, case, want)


def _save(fig: Any, path: Path, **margins: float) -> Path:
    # fixed margins: constrained/tight layout cost seconds per figure on a busy machine
    fig.subplots_adjust(**{"left": 0.12, "right": 0.97, "bottom": 0.09, "top": 0.9, **margins})
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path


def _slug(text: str) -> str:
    return re.sub(r"[^A-Za-z0-9]+", "_", text.replace("%", "pct")).strip("_").lower()


def _shown_floors(n: int, metrics: pd.DataFrame | None, case: str) -> list[int]:
    picks = [1, n]
    if metrics is not None and not metrics.empty:
        sub = metrics[metrics["case"] == case]
        if not sub.empty:
            picks.append(int(sub.loc[sub["peak_drift_m"].idxmax(), "storey"]))
    return sorted(set(picks))


def draw_figures(
    run: Any,
    metrics: pd.DataFrame | None,
    out: Path,
    progress: Callable[[str], None] | None = None,
) -> list[Path]:
    """Write the building figures of ``run`` (a :class:`decosim.family.RunData`) into ``out``."""
    floors = list(run.meta.get("floors", []))
    if not floors or not run.case_names:
        return []
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    n = len(floors)
    cases = list(run.case_names)
    written: list[Path] = []

    def note(name: str) -> None:
        if progress is not None:
            progress(name)

    ground = "ground.value"
    # -- ground motion ------------------------------------------------------------------
    note("ground_motion.png")
    g = _read(run, cases[0], [ground])
    if ground in g:
        fig, ax = plt.subplots(figsize=(8, 2.8))
        ax.plot(g["time"], g[ground], lw=0.6, color="k")
        ax.set_xlabel("time [s]")
        ax.set_ylabel("ground acceleration [m/s2]")
        peak = float(np.max(np.abs(g[ground])))
        ax.set_title(f"Ground motion (peak {peak:.3g} m/s2 = {peak / G:.3f} g)")
        sec = ax.secondary_yaxis("right", functions=(lambda a: a / G, lambda a: a * G))
        sec.set_ylabel("[g]")
        ax.grid(alpha=0.3)
        written.append(_save(fig, out / "ground_motion.png", bottom=0.17, top=0.88, right=0.9))

    # -- one multi-panel time history per case -------------------------------------------
    for ci, case in enumerate(cases):
        name = f"time_history_{ci:02d}_{_slug(case)}.png"
        note(name)
        shown = _shown_floors(n, metrics, case)
        cols = [ground]
        for s in shown:
            cols += [f"{floors[s - 1]}.{v}" for v in ("x", "drift", "f", "u")]
        df = _read(run, case, cols)
        has_u = any(f"{floors[s - 1]}.u" in df and np.any(df[f"{floors[s - 1]}.u"] != 0) for s in shown)
        panels = ["ground", "x", "drift", "f"] + (["u"] if has_u else [])
        fig, axes = plt.subplots(len(panels), 1, figsize=(9, 1.9 * len(panels) + 0.6), sharex=True)
        t = df["time"].to_numpy()
        for ax, what in zip(axes, panels, strict=True):
            if what == "ground":
                if ground in df:
                    ax.plot(t, df[ground], lw=0.5, color="k")
                ax.set_ylabel("ground acc.\n[m/s2]")
            else:
                scale, label = {
                    "x": (100.0, "displacement\nrel. ground [cm]"),
                    "drift": (100.0, "storey drift\n[cm]"),
                    "f": (1e-3, "damper force\n[kN]"),
                    "u": (1.0, "damper command\nu [V]"),
                }[what]
                for s in shown:
                    c = f"{floors[s - 1]}.{what}"
                    if c in df:
                        lab = f"storey {s}" if what in ("drift", "f", "u") else f"floor {s}"
                        ax.plot(t, df[c] * scale, lw=0.6, label=lab)
                ax.set_ylabel(label)
                ax.legend(loc="upper right", fontsize=7, ncol=len(shown))
            ax.grid(alpha=0.3)
        axes[-1].set_xlabel("time [s]")
        fig.suptitle(f"{case}: time histories ({n} storeys)")
        written.append(_save(fig, out / name, hspace=0.15, top=0.95, bottom=0.6 / (1.9 * len(panels) + 0.6)))

    if metrics is None or metrics.empty:
        return written
    # -- envelopes over height -------------------------------------------------------------
    note("envelopes.png")
    quantities = [
        ("peak_drift_ratio_m_per_m", 100.0, "peak drift ratio [%]"),
        ("peak_displacement_m", 100.0, "peak displacement\nrel. ground [cm]"),
        ("peak_abs_accel_m_s2", 1.0, "peak absolute\nacceleration [m/s2]"),
    ]
    quantities = [q for q in quantities if q[0] in metrics and metrics[q[0]].notna().any()]
    fig, axes = plt.subplots(
        1,
        len(quantities),
        figsize=(4.2 * len(quantities), max(4.0, min(9.0, 3 + 0.25 * min(n, 24)))),
        sharey=True,
    )
    axes = np.atleast_1d(axes)
    storey = np.arange(1, n + 1)
    for ax, (col, scale, label) in zip(axes, quantities, strict=True):
        for j, case in enumerate(cases):
            m = metrics[metrics["case"] == case].sort_values("storey")
            if m.empty:
                continue
            vals = m[col].to_numpy() * scale
            if n <= BAR_LIMIT:
                hgt = 0.8 / len(cases)
                ax.barh(storey + (j - (len(cases) - 1) / 2) * hgt, vals, hgt, label=case)
            else:
                ax.plot(vals, m["storey"], lw=1.0, label=case)
        ax.set_xlabel(label)
        ax.grid(alpha=0.3)
    axes[0].set_ylabel("storey (drift) / floor")
    axes[0].yaxis.set_major_locator(MaxNLocator(integer=True, nbins=min(n, 12)))
    axes[0].set_ylim(0.4, n + 0.6)
    axes[-1].legend(fontsize=7, loc="best")
    fig.suptitle("Peak responses over height")
    written.append(
        _save(fig, out / "envelopes.png", wspace=0.08, bottom=0.85 / fig.get_figheight(), left=0.08)
    )

    # -- damper hysteresis --------------------------------------------------------------------
    hcases = [c for c in ("passive", "passive-on", "semi-active") if c in cases]
    hcases += [c for c in cases if c not in _BASE][:1]
    if hcases:
        note("hysteresis.png")
        geometry_drift = str(run.meta.get("damper_geometry", "thesis")) == "drift"
        ref = "semi-active" if "semi-active" in cases else hcases[0]
        shown = sorted({1, *_shown_floors(n, metrics, ref)[1:-1]}) or [1]
        fig, axes = plt.subplots(len(shown), 2, figsize=(9, 3.2 * len(shown)), squeeze=False)
        for r, s in enumerate(shown):
            fl = floors[s - 1]
            below = floors[s - 2] if s > 1 else None
            for case in hcases:
                want = [f"{fl}.{v}" for v in ("x", "v", "drift", "f")]
                if below:
                    want.append(f"{below}.v")
                df = _read(run, case, want)
                if f"{fl}.f" not in df:
                    continue
                if geometry_drift:
                    stroke = df[f"{fl}.drift"] if f"{fl}.drift" in df else df[f"{fl}.x"]
                    rate = df[f"{fl}.v"] - (df[f"{below}.v"] if below and f"{below}.v" in df else 0.0)
                else:
                    stroke, rate = df[f"{fl}.x"], df[f"{fl}.v"]
                axes[r, 0].plot(stroke * 100, df[f"{fl}.f"] / 1e3, lw=0.4, label=case)
                axes[r, 1].plot(rate * 100, df[f"{fl}.f"] / 1e3, lw=0.4, label=case)
            what = "drift" if geometry_drift else "displacement rel. ground"
            axes[r, 0].set_xlabel(f"storey {s} damper stroke ({what}) [cm]")
            axes[r, 1].set_xlabel(f"storey {s} stroke rate [cm/s]")
            for ax in axes[r]:
                ax.set_ylabel("damper force [kN]")
                ax.grid(alpha=0.3)
            axes[r, 1].legend(fontsize=7)
        fig.suptitle("MR damper hysteresis (Eqs. 3-78, 3-79)")
        written.append(
            _save(
                fig,
                out / "hysteresis.png",
                hspace=0.45,
                wspace=0.28,
                left=0.09,
                bottom=0.6 / fig.get_figheight(),
                top=1 - 0.45 / fig.get_figheight(),
            )
        )

    # -- sliding variable against the boundary layer -----------------------------------------
    ctrls = {
        str(d["plant"]): (name, float(d["beta"]))
        for name, d in (run.designs or {}).items()
        if isinstance(d, dict) and "beta" in d and "plant" in d
    }
    scase = next(
        (c for c in ("semi-active", *cases) if c in cases and c not in ("no damper", "passive")), None
    )
    if ctrls and scase is not None:
        note("sliding.png")
        shown = [s for s in _shown_floors(n, metrics, scase) if floors[s - 1] in ctrls]
        cols = [f"{ctrls[floors[s - 1]][0]}.sigma" for s in shown]
        df = _read(run, scase, cols)
        with_frac = "sliding_held_frac" in metrics and metrics["sliding_held_frac"].notna().any()
        fig, axes = plt.subplots(1 + with_frac, 1, figsize=(9, 3.0 * (1 + with_frac)), squeeze=False)
        ax = axes[0, 0]
        for s, c in zip(shown, cols, strict=True):
            if c in df:
                beta = ctrls[floors[s - 1]][1]
                ax.plot(df["time"], np.abs(df[c]) / beta, lw=0.5, label=f"storey {s}")
        ax.axhline(1.0, color="k", ls="--", lw=0.8, label="|sigma| = beta")
        ax.set_yscale("log")
        ax.set_xlabel("time [s]")
        ax.set_ylabel("|sigma| / beta")
        ax.set_title(f"{scase}: sliding variable against the boundary layer (inside: below the line)")
        ax.legend(fontsize=7, ncol=4)
        ax.grid(alpha=0.3)
        if with_frac:
            ax = axes[1, 0]
            for case in cases:
                m = metrics[metrics["case"] == case].sort_values("storey")
                if m["sliding_held_frac"].notna().any():
                    ax.plot(
                        m["storey"],
                        m["sliding_held_frac"] * 100,
                        marker="o" if n <= BAR_LIMIT else None,
                        lw=1.0,
                        label=case,
                    )
            ax.set_xlabel("storey")
            ax.set_ylabel("steps with |sigma| <= beta [%]")
            ax.xaxis.set_major_locator(MaxNLocator(integer=True, nbins=min(n, 12)))
            ax.legend(fontsize=7)
            ax.grid(alpha=0.3)
        written.append(
            _save(
                fig,
                out / "sliding.png",
                hspace=0.45,
                left=0.09,
                bottom=0.55 / fig.get_figheight(),
                top=1 - 0.4 / fig.get_figheight(),
            )
        )
    return written


def building_figures(
    df: pd.DataFrame,
    metrics: pd.DataFrame,
    floors: list[str],
    out: Path,
    meta: dict[str, Any] | None = None,
    designs: dict[str, Any] | None = None,
) -> list[Path]:
    """:func:`draw_figures` of a stacked results frame (the pre-family signature)."""
    from decosim.families.building.metrics import FrameRun

    m = dict(meta or {})
    m["floors"] = list(floors)
    return draw_figures(FrameRun(df, m, dict(designs or {})), metrics, out)
