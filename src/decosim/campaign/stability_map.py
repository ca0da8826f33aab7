"""The stability map of a network campaign (``[network]``: delay x packet loss).

Each run is compared with the fault-free run of its design (``net_delay = 0``
and ``net_loss = 0`` with the same values of every other axis): it *lost
stability* when it diverged (a non-finite signal ended it) or when its peak
metric (``max_abs_drift`` by default) exceeds :data:`UNSTABLE_RATIO` times the
fault-free peak. :func:`stability_map` gives one row per run;
:func:`stability_boundary` the shortest delay at which each design loses
stability per loss probability; :func:`write_stability_map` writes both as
CSV and Markdown and draws ``stability_map.png`` (one panel per design).
"""

from __future__ import annotations

import math
import re
from collections.abc import Sequence
from pathlib import Path

import numpy as np
import pandas as pd

__all__ = [
    "UNSTABLE_RATIO",
    "stability_boundary",
    "stability_map",
    "write_stability_map",
]

#: A run whose peak metric exceeds this many times the fault-free peak lost stability.
UNSTABLE_RATIO = 10.0

_AXES = ("net_delay", "net_loss")
_DIVERGED = re.compile(r"= -?(nan|inf) at t = ")


def _verdict(status: str, error: str, error_type: str, ratio: float) -> str:
    if status == "failed":
        return "diverged" if error_type == "DivergenceError" or _DIVERGED.search(error) else "failed"
    if status not in ("completed", "ended"):
        return str(status)
    if not math.isfinite(ratio):
        return "no reference" if math.isnan(ratio) else "diverged"
    return f"unstable (>{UNSTABLE_RATIO:g}x)" if ratio > UNSTABLE_RATIO else "stable"


def stability_map(df: pd.DataFrame, metric: str, groups: Sequence[str] = ()) -> pd.DataFrame:
    """One row per run: its design (``groups``), delay, loss, metric, fault-free reference, ratio, verdict.

    ``unstable`` is True for the verdicts ``diverged`` and ``unstable (>10x)``.
    """
    groups = [g for g in groups if g in df.columns and g not in _AXES]
    rows = []
    for key, g in df.groupby(groups, sort=False, dropna=False) if groups else [((), df)]:
        free = g[(g["net_delay"] == 0) & (g["net_loss"] == 0) & g["status"].isin(("completed", "ended"))]
        ref = float(free[metric].iloc[0]) if len(free) and metric in free else math.nan
        for _, r in g.iterrows():
            value = float(r[metric]) if metric in r and r["status"] in ("completed", "ended") else math.nan
            ratio = value / ref if ref > 0 else math.nan
            if r["status"] in ("completed", "ended") and not math.isfinite(value):
                ratio = math.inf
            verdict = _verdict(str(r["status"]), str(r.get("error", "")), str(r.get("error_type", "")), ratio)
            key_t = key if isinstance(key, tuple) else (key,)
            rows.append(
                {
                    **dict(zip(groups, key_t, strict=True)),
                    "net_delay": float(r["net_delay"]),
                    "net_loss": float(r["net_loss"]),
                    "status": r["status"],
                    metric: value,
                    "fault_free": ref,
                    "ratio": ratio,
                    "verdict": verdict,
                    "unstable": verdict.startswith(("diverged", "unstable")),
                    "run_id": r["run_id"],
                }
            )
    out = pd.DataFrame(rows)
    return out.sort_values([*groups, "net_delay", "net_loss"], kind="stable").reset_index(drop=True)


def stability_boundary(tab: pd.DataFrame, groups: Sequence[str] = ()) -> pd.DataFrame:
    """Per design and loss probability: the shortest delay [s] at which it loses stability (NaN: none)."""
    groups = [g for g in groups if g in tab.columns]
    rows = []
    for key, g in tab.groupby([*groups, "net_loss"], sort=False, dropna=False):
        key_t = key if isinstance(key, tuple) else (key,)
        bad = g.loc[g["unstable"], "net_delay"]
        rows.append({**dict(zip([*groups, "net_loss"], key_t, strict=True)),
                     "first_unstable_delay": float(bad.min()) if len(bad) else math.nan})  # fmt: skip
    return pd.DataFrame(rows)


def _markdown(tab: pd.DataFrame) -> str:
    """A Markdown table of ``tab`` (floats in 4 significant digits)."""

    def cell(v: object) -> str:
        if isinstance(v, (float, np.floating)):
            return "" if math.isnan(v) else f"{float(v):.4g}"
        return str(v)

    cols = [str(c) for c in tab.columns]
    lines = ["| " + " | ".join(cols) + " |", "|" + "---|" * len(cols)]
    lines += ["| " + " | ".join(cell(v) for v in row) + " |" for row in tab.itertuples(index=False)]
    return "\n".join(lines) + "\n"


def write_stability_map(
    tab: pd.DataFrame, boundary: pd.DataFrame, metric: str, dest: Path, groups: Sequence[str] = (),
    figure: bool = True,
) -> list[Path]:
    """``stability_map.csv`` / ``.md`` (and ``stability_map.png``) in ``dest``; the files written."""
    dest.mkdir(parents=True, exist_ok=True)
    csv, md = dest / "stability_map.csv", dest / "stability_map.md"
    tab.to_csv(csv, index=False)
    shown = tab.drop(columns=["run_id", "unstable"]).assign(net_delay=tab["net_delay"] * 1e3)
    shown = shown.rename(columns={"net_delay": "delay [ms]", "net_loss": "loss p"})
    bshown = boundary.assign(first_unstable_delay=boundary["first_unstable_delay"] * 1e3)
    names = {"net_loss": "loss p", "first_unstable_delay": "first unstable delay [ms]"}
    bshown = bshown.rename(columns=names)
    md.write_text(
        f"# Stability map: delay x packet loss\n\nA run lost stability when it diverged or its peak {metric} "
        f"exceeds {UNSTABLE_RATIO:g} times the fault-free peak of its design.\n\n"
        + _markdown(shown)
        + "\n## Where each design loses stability\n\n"
        + _markdown(bshown)
    )
    files = [csv, md]
    if figure and len(tab):
        shown_groups = [g for g in groups if g in tab.columns]
        files.append(_figure(tab, metric, dest / "stability_map.png", shown_groups))
    return files


def _figure(tab: pd.DataFrame, metric: str, path: Path, groups: list[str]) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.colors import LogNorm

    from decosim.families.plotting import save_figure

    panels = list(tab.groupby(groups, sort=False, dropna=False)) if groups else [("all runs", tab)]
    ratios = tab["ratio"].to_numpy(dtype=float)
    finite = ratios[np.isfinite(ratios) & (ratios > 0)]
    lo = min(float(finite.min()), 0.5) if finite.size else 0.5
    hi = max(float(finite.max()), 2 * UNSTABLE_RATIO) if finite.size else 2 * UNSTABLE_RATIO
    norm = LogNorm(lo, hi)
    fig, axs = plt.subplots(1, len(panels), figsize=(4.6 * len(panels) + 1.4, 4.4), squeeze=False)
    im = None
    for ax, (name, g) in zip(axs[0], panels, strict=True):
        delays = sorted(g["net_delay"].unique())
        losses = sorted(g["net_loss"].unique())
        data = np.full((len(delays), len(losses)), np.nan)
        for _, r in g.iterrows():
            i, j = delays.index(r["net_delay"]), losses.index(r["net_loss"])
            data[i, j] = r["ratio"] if np.isfinite(r["ratio"]) else np.nan
            mark = {"diverged": "diverged"}.get(r["verdict"], "")
            if r["unstable"] and not mark:
                mark = "x"
            if mark:
                ax.add_patch(plt.Rectangle((j - 0.5, i - 0.5), 1, 1, fill=False, ec="red", lw=2))
            text = mark if mark == "diverged" else (f"{r['ratio']:.3g}" + (" x" if mark else ""))
            ax.text(j, i, text, ha="center", va="center", fontsize=8,
                    color="red" if mark else ("k" if np.isfinite(data[i, j]) and norm(data[i, j]) > 0.6
                                              else "w"))  # fmt: skip
        im = ax.imshow(np.ma.masked_invalid(data), aspect="auto", cmap="viridis", norm=norm, origin="lower")
        ax.set_facecolor("0.8")
        ax.set_xticks(range(len(losses)), [f"{p:g}" for p in losses])
        ax.set_yticks(range(len(delays)), [f"{d * 1e3:g}" for d in delays])
        ax.set_xlabel("packet-loss probability p")
        ax.set_ylabel("delay [ms]")
        title = name if not isinstance(name, tuple) else ", ".join(str(n) for n in name)
        ax.set_title(f"{', '.join(groups)} = {title}" if groups else str(title), fontsize=10)
    fig.suptitle(f"peak {metric} / fault-free peak (red: lost stability, diverged or > {UNSTABLE_RATIO:g}x)",
                 fontsize=10)  # fmt: skip
    fig.subplots_adjust(left=0.08, right=0.86, bottom=0.14, top=0.86, wspace=0.35)
    cax = fig.add_axes((0.89, 0.15, 0.02, 0.7))
    fig.colorbar(im, cax=cax, label="ratio to the fault-free peak")
    save_figure(fig, path, dpi=110)
    return path
