"""Figures of the building experiments (thesis Figs. 3-7 … 3-16).

- ``floor<i>_displacement.png``: displacement of floor i over time for the
  no-damper, passive and semi-active cases (Figs. 3-7 … 3-9).
- ``max_drift_<case>.png``: max inter-storey drift per floor, the fault case
  beside no damper / passive / semi-active (Figs. 3-10, 3-13 … 3-16).
- ``control_force_floor1.png``: floor 1 damper command with and without fault
  (Figs. 3-11, 3-12).
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np
import pandas as pd

__all__ = ["building_figures"]

_BASE = ("no damper", "passive", "semi-active")


def _save(fig: plt.Figure, path: Path) -> Path:
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def building_figures(df: pd.DataFrame, metrics: pd.DataFrame, floors: Sequence[str], out: Path) -> list[Path]:
    """Write the building figures into ``out`` and return their paths."""
    out.mkdir(parents=True, exist_ok=True)
    written: list[Path] = []
    cases = list(dict.fromkeys(df["case"].astype(str)))
    base = [c for c in _BASE if c in cases] or cases[:3]
    for i, fl in enumerate(floors, start=1):
        fig, ax = plt.subplots(figsize=(8, 3.2))
        for c in base:
            sub = df[df["case"] == c]
            ax.plot(sub["time"], sub[f"{fl}.x"] * 100, lw=0.8, label=c)
        ax.set_xlabel("time [s]")
        ax.set_ylabel("displacement [cm]")
        ax.set_title(f"Floor {i} displacement relative to the ground")
        ax.legend(loc="upper right", fontsize=8)
        ax.grid(alpha=0.3)
        written.append(_save(fig, out / f"floor{i}_displacement.png"))
    faults = [c for c in cases if c not in _BASE]
    for c in [None, *faults]:
        show = base + ([c] if c else [])
        fig, ax = plt.subplots(figsize=(6, 3.6))
        width = 0.8 / max(1, len(show))
        x = np.arange(1, len(floors) + 1)
        for j, cc in enumerate(show):
            m = metrics[metrics["case"] == cc].sort_values("floor")
            ax.bar(x + (j - (len(show) - 1) / 2) * width, m["max_abs_drift"] * 100, width, label=cc)
        ax.set_xticks(x, [f"floor {i}" for i in x])
        ax.set_ylabel("max |inter-storey drift| [cm]")
        ax.set_title("Maximum inter-floor displacement" + (f": {c}" if c else " without fault"))
        ax.legend(fontsize=8)
        ax.grid(axis="y", alpha=0.3)
        slug = "no_fault" if c is None else c.replace("%", "pct").replace(" ", "_")
        written.append(_save(fig, out / f"max_drift_{slug}.png"))
    col = f"{floors[0]}.u"
    if col in df:
        fig, axes = plt.subplots(2, 1, figsize=(8, 5), sharex=True)
        for ax, c in zip(axes, ["semi-active", *(faults[:1])], strict=False):
            sub = df[df["case"] == c]
            ax.plot(sub["time"], sub[col] / 1e3, lw=0.6)
            ax.set_ylabel("u [kN]")
            ax.set_title(f"Floor 1 damper command: {c}")
            ax.grid(alpha=0.3)
        axes[-1].set_xlabel("time [s]")
        written.append(_save(fig, out / "control_force_floor1.png"))
    return written
