"""``decosim campaign-report DIR``: pandas summary tables and figures of a campaign.

From ``index.parquet`` (one row per run: parameters, status, metrics):

- ``by_fault.csv``: the worst (largest) value of the report metric (default
  ``max_abs_drift``, the largest inter-storey drift over all floors, m) per
  fault location x fault (kind and magnitude K) x controller variant, kept apart
  per value of the *panel axis* (``by``: the ground-motion record by default, or
  any axis named), so runs under different records are never mixed in a cell;
- ``by_axis.csv``: for every axis value, runs, completed, stable fraction and
  the metric's mean / max;
- ``worst.csv``: the worst runs (largest metric) with their parameters;
- ``stability.csv``: the fraction of runs that stayed stable (completed with
  finite metrics, and the metric within ``report.drift_limit`` when given);
- ``failures.csv``: failed runs with their error;
- a network campaign (``net_delay`` x ``net_loss``): ``stability_map.csv`` /
  ``.md`` / ``.png``, each run against its design's fault-free run
  (:mod:`decosim.campaign.stability_map`);
- figures: ``heatmap.png`` (location x fault, one panel per value of the panel
  axis, one shared colour scale labelled with the metric and its unit; each cell
  the largest value of its runs, their number shown when more than one) and
  ``boxplot.png`` (the metric's distribution per location or per variant).
"""

from __future__ import annotations

import json
import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from decosim.campaign.index import INDEX_FILE, STATUS_COLUMNS, read_index, stable_flags
from decosim.campaign.stability_map import stability_boundary, stability_map, write_stability_map
from decosim.errors import ConfigError

__all__ = [
    "CampaignReport",
    "campaign_report",
    "fault_label",
    "heatmap_panels",
    "load_campaign_index",
    "metric_unit",
]

#: Units of the metrics the families write (by name; see also :func:`metric_unit`).
_UNITS = {"max_abs_drift": "m", "max_abs_x": "m", "u_min": "N", "u_max": "N", "f_min": "N", "f_max": "N",
          "sliding_held": "fraction of steps"}  # fmt: skip
_SUFFIX_UNITS = (("_m_per_m", "m/m"), ("_m_s2", "m/s2"), ("_m_s", "m/s"), ("_m", "m"), ("_N", "N"),
                 ("_V", "V"), ("_s", "s"), ("_frac", "fraction"))  # fmt: skip


def metric_unit(name: str) -> str:
    """The unit of a metric column (``max_abs_drift``: m, ``peak_abs_accel_m_s2``: m/s2), or ``""``."""
    base = name.split(".", 1)[0]
    if base in _UNITS:
        return _UNITS[base]
    return next((unit for suffix, unit in _SUFFIX_UNITS if base.endswith(suffix)), "")


@dataclass(frozen=True)
class CampaignReport:
    """The summary tables (DataFrames) and the files written."""

    metric: str
    tables: dict[str, pd.DataFrame]
    files: tuple[Path, ...] = field(default=())

    def text(self) -> str:
        """The tables as printed by ``decosim campaign-report``."""
        parts = []
        titles = {
            "by_fault": f"worst {self.metric} per fault location x fault (max over the runs of each cell)",
            "stability": "runs that stayed stable",
            "by_axis": "per axis value",
            "worst": f"worst runs by {self.metric}",
            "failures": "failed runs",
            "stability_map": "network faults: each run against its design's fault-free run",
            "stability_boundary": "network faults: the shortest delay [s] at which a design loses stability",
        }
        with pd.option_context(
            "display.width",
            200,
            "display.max_columns",
            30,
            "display.float_format",
            "{:.4g}".format,
            "display.max_colwidth",
            90,
        ):
            for key, title in titles.items():
                tab = self.tables.get(key)
                if tab is None or tab.empty:
                    continue
                parts.append(f"{title}:\n{tab.to_string()}\n")
        return "\n".join(parts)


def fault_label(kind: object, K: object) -> str:
    """``"step K=0.7"``, ``"stuck"``, ``"noise"``, ``"none"``."""
    if kind == "step":
        return f"step K={float(K):g}"  # type: ignore[arg-type]
    return str(kind)


def load_campaign_index(folder: str | Path) -> tuple[pd.DataFrame, dict]:
    """``(index, campaign.json)`` of a campaign folder.

    Raises
    ------
    ConfigError
        If the folder holds no campaign.
    """
    folder = Path(folder)
    idx = read_index(folder / INDEX_FILE)
    if idx is None:
        raise ConfigError(f"{folder}: not a campaign folder (no {INDEX_FILE}; run `decosim campaign` first)")
    try:
        meta = json.loads((folder / "campaign.json").read_text())
    except (OSError, ValueError):
        meta = {}
    return idx, meta


def _metric_column(df: pd.DataFrame, metric: str) -> str:
    if metric in df.columns:
        return metric
    cand = [c for c in df.columns if c.startswith(metric) and "." not in c]
    if cand:
        return cand[0]
    metrics = [
        c
        for c in df.columns
        if c not in STATUS_COLUMNS and "." not in c and pd.api.types.is_float_dtype(df[c])
    ]
    raise ConfigError(
        f"report.metric: no metric {metric!r} in the index (metrics: {', '.join(metrics) or 'none'})"
    )


def campaign_report(
    folder: str | Path,
    *,
    out: str | Path | None = None,
    metric: str | None = None,
    figures: bool = True,
    log: Callable[[str], None] | None = None,
    by: str | None = None,
) -> CampaignReport:
    """Build the summary tables of a campaign folder; write them as CSV (and figures as PNG).

    Parameters
    ----------
    folder : path
        The campaign folder (``decosim campaign --out``).
    out : path, optional
        Where to write (default ``<folder>/report``).
    metric : str, optional
        Metric column (default: ``report.metric`` of the campaign, ``max_abs_drift``).
    figures : bool
        Write ``heatmap.png`` and ``boxplot.png``.
    by : str, optional
        The panel axis of the heatmap and the outer rows of ``by_fault`` (an
        index column such as ``record``, ``variant``, ``scale``,
        ``mismatch_<name>``); default ``record`` when the campaign varies it,
        else ``variant``, else none.
    """
    folder = Path(folder)
    df, meta = load_campaign_index(folder)
    rep = meta.get("report", {}) if isinstance(meta.get("report"), dict) else {}
    limit = rep.get("drift_limit")
    params = _index_parameters(df, meta)
    if len(df) == 0:
        raise ConfigError(f"{folder}: the campaign has no runs")
    mcol = None
    try:
        mcol = _metric_column(df, metric or rep.get("metric", "max_abs_drift"))
    except ConfigError:
        if metric is not None or df["status"].eq("completed").any():
            raise
    panel = _panel_axis(df, by)
    df = df.copy()
    df["stable"] = stable_flags(df, mcol or "max_abs_drift", limit)
    if "fault_kind" in df.columns:
        df["fault"] = [fault_label(k, K) for k, K in zip(df["fault_kind"], df.get("K", np.nan), strict=True)]
    ok = df[df["status"] == "completed"]
    tables = _tables(df, ok, params, mcol, panel, limit)

    dest = Path(out) if out is not None else folder / "report"
    dest.mkdir(parents=True, exist_ok=True)
    files: list[Path] = []
    for key, tab in tables.items():
        path = dest / f"{key}.csv"
        tab.to_csv(path)
        files.append(path)
    if mcol is not None and {"net_delay", "net_loss"} <= set(df.columns):
        groups = [p for p in params if p not in ("net_delay", "net_loss")]
        tables["stability_map"] = smap = stability_map(df, mcol, groups)
        tables["stability_boundary"] = bound = stability_boundary(smap, groups)
        files += write_stability_map(smap, bound, mcol, dest, groups, figure=figures)
    if figures and mcol is not None and len(ok):
        shown = ok.assign(location=ok["location"].replace("", "(no fault)")) if "location" in ok else ok
        files += _figures(shown, mcol, dest, panel)
    return CampaignReport(mcol or "", tables, tuple(files))


def _tables(
    df: pd.DataFrame, ok: pd.DataFrame, params: list[str], mcol: str | None, panel: str | None, limit: Any
) -> dict[str, pd.DataFrame]:
    """The report's CSV tables: by fault, by axis, stability, worst runs, failures."""
    tables: dict[str, pd.DataFrame] = {}
    if (
        mcol is not None
        and "fault" in df.columns
        and (tab := _by_fault_table(df, ok, mcol, panel)) is not None
    ):
        tables["by_fault"] = tab
    per_axis = _by_axis_rows(df, params, mcol)
    if per_axis:
        tables["by_axis"] = pd.DataFrame(per_axis).set_index(["axis", "value"])
    tables["stability"] = _stability_table(df, limit)
    if mcol is not None and len(ok):
        cols = ["run_id", *[p for p in params if p in ok.columns], mcol]
        tables["worst"] = (
            ok.sort_values(mcol, ascending=False, kind="stable")[cols].head(10).reset_index(drop=True)
        )
    bad = df[df["status"] == "failed"]
    if len(bad):
        cols = ["run_id", *params, "attempts", "error_type", "error"]
        tables["failures"] = bad[[c for c in cols if c in bad.columns]].reset_index(drop=True)
    return tables


def _index_parameters(df: pd.DataFrame, meta: Mapping[str, Any]) -> list[str]:
    """The index's parameter columns: as the campaign lists them, else the known axis columns."""
    params = [p for p in meta.get("parameters", []) if p in df.columns]
    if params:
        return params
    return [
        c
        for c in df.columns
        if c in ("fault_kind", "K", "location", "start", "record", "scale", "variant")
        or c in ("net_delay", "net_loss")
        or c.startswith("mismatch_")
    ]


def _by_fault_table(df: pd.DataFrame, ok: pd.DataFrame, mcol: str, panel: str | None) -> pd.DataFrame | None:
    """The worst metric of the completed runs per location x fault (x panel, x variant)."""
    rows = [c for c in (panel, "variant", "location") if c is not None and c in df.columns]
    rows = list(dict.fromkeys(rows))
    sub = ok.assign(location=ok["location"].replace("", "(no fault)")) if "location" in ok else ok
    if not (rows and len(sub)):
        return None
    tab = sub.pivot_table(index=rows, columns="fault", values=mcol, aggfunc="max", sort=False)
    tab.columns.name = f"{mcol} (max)"
    return tab


def _by_axis_rows(df: pd.DataFrame, params: list[str], mcol: str | None) -> list[dict[str, Any]]:
    """One row per value of every axis: run counts by status, stable fraction, metric mean and max."""
    per_axis = []
    for p in params + (["fault"] if "fault" in df.columns else []):
        if p in ("K", "fault_kind"):  # covered by 'fault'
            continue
        for val, g in df.groupby(p, dropna=False, sort=False):
            m = g.loc[g["status"] == "completed", mcol] if mcol else pd.Series(dtype=float)
            per_axis.append(
                {
                    "axis": p,
                    "value": val if not (isinstance(val, float) and math.isnan(val)) else "",
                    "runs": len(g),
                    "completed": int((g["status"] == "completed").sum()),
                    "ended": int((g["status"] == "ended").sum()),
                    "failed": int((g["status"] == "failed").sum()),
                    "stable_fraction": float(g["stable"].mean()),
                    f"{mcol}_mean": float(m.mean()) if len(m) else math.nan,
                    f"{mcol}_max": float(m.max()) if len(m) else math.nan,
                }
            )
    return per_axis


def _stability_table(df: pd.DataFrame, limit: float | None) -> pd.DataFrame:
    """One row over the whole campaign: runs by status, stable runs and their fraction."""
    return pd.DataFrame(
        [
            {
                "runs": len(df),
                "completed": int((df["status"] == "completed").sum()),
                "ended": int((df["status"] == "ended").sum()),
                "failed": int((df["status"] == "failed").sum()),
                "pending": int((df["status"] == "pending").sum()),
                "stable": int(df["stable"].sum()),
                "stable_fraction": float(df["stable"].mean()),
                "drift_limit": limit if limit is not None else math.nan,
            }
        ]
    )


def _panel_axis(df: pd.DataFrame, by: str | None) -> str | None:
    """The heatmap's panel axis: ``by`` (checked), else ``record`` or ``variant`` where they vary."""
    if by is not None:
        if by not in df.columns or by in STATUS_COLUMNS:
            from decosim.hints import did_you_mean

            axes = [c for c in df.columns if c in ("fault_kind", "K", "location", "start", "record", "scale",
                                                  "variant") or c.startswith("mismatch_")]  # fmt: skip
            raise ConfigError(
                f"--by: no campaign axis {by!r}{did_you_mean(by, axes)}; axes: {', '.join(axes) or 'none'}"
            )
        return by
    for c in ("record", "variant"):
        if c in df.columns and df[c].nunique(dropna=False) > 1:
            return c
    return None


def heatmap_panels(
    ok: pd.DataFrame, mcol: str, by: str | None = None
) -> tuple[str, str, list[tuple[object, pd.DataFrame, pd.DataFrame]]]:
    """The heatmap's row and column axes and its panels ``(value of by, max table, run counts)``.

    Rows and columns are ``location`` x ``fault`` where the campaign varies
    them (else the first two varying axes other than ``by``); each cell is the
    largest ``mcol`` of the completed runs in it, within one value of ``by``.
    """
    axes = [c for c in ("location", "fault", "variant", "record", "scale") if c in ok.columns]
    axes += [c for c in ok.columns if c.startswith("mismatch_")]
    axes = [c for c in axes if c != by and ok[c].nunique() > 1]
    if len(axes) < 2:
        return "", "", []
    r, c = axes[0], axes[1]
    groups = [(None, ok)] if by is None else list(ok.groupby(by, sort=False, dropna=False))
    panels = []
    for name, g in groups:
        tab = g.pivot_table(index=r, columns=c, values=mcol, aggfunc="max", sort=False)
        n = g.pivot_table(index=r, columns=c, values=mcol, aggfunc="count", sort=False)
        panels.append((name, tab, n.reindex_like(tab)))
    return r, c, panels


def _figures(ok: pd.DataFrame, mcol: str, dest: Path, by: str | None = None) -> list[Path]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.colors import Normalize

    from decosim.families.plotting import save_figure

    files = []
    axes = [
        c
        for c in ("location", "fault", "variant", "record", "scale")
        if c in ok.columns and ok[c].nunique() > 1
    ]
    axes += [c for c in ok.columns if c.startswith("mismatch_") and ok[c].nunique() > 1]
    r, c, panels = heatmap_panels(ok, mcol, by)
    if panels:
        unit = metric_unit(mcol)
        values = np.concatenate([tab.to_numpy(dtype=float).ravel() for _, tab, _ in panels])
        finite = values[np.isfinite(values)]
        norm = Normalize(float(finite.min()), float(finite.max())) if finite.size else Normalize(0, 1)
        ncol = min(len(panels), 3)
        nrow = math.ceil(len(panels) / ncol)
        fig, axs = plt.subplots(nrow, ncol, figsize=(5.2 * ncol + 1.2, 4.2 * nrow), squeeze=False)
        im = None
        for ax, (name, tab, count) in zip(axs.ravel(), panels, strict=False):
            data = tab.to_numpy(dtype=float)
            im = ax.imshow(data, aspect="auto", cmap="viridis", norm=norm)
            ax.set_xticks(range(tab.shape[1]), [str(x) for x in tab.columns], rotation=30, ha="right")
            ax.set_yticks(range(tab.shape[0]), [str(x) for x in tab.index])
            ax.set_xlabel(c)
            ax.set_ylabel(r)
            counts = count.to_numpy(dtype=float)
            for (i, j), v in np.ndenumerate(data):
                if np.isfinite(v):
                    k = counts[i, j]
                    text = f"{v:.3g}" + (f"\nn={int(k)}" if np.isfinite(k) and k > 1 else "")
                    shade = "k" if norm(v) > 0.6 else "w"
                    ax.text(j, i, text, ha="center", va="center", color=shade, fontsize=8)
            ax.set_title(f"{by} = {name}" if by is not None else "all runs", fontsize=10)
        for ax in axs.ravel()[len(panels) :]:
            ax.set_visible(False)
        label = f"{mcol} [{unit}]" if unit else mcol
        fig.suptitle(f"worst {label} per cell (largest over the completed runs in it; n = runs when > 1)")
        fig.subplots_adjust(left=0.1, right=0.86, bottom=1.25 / (4.2 * nrow), top=1 - 0.5 / (4.2 * nrow),
                            wspace=0.45, hspace=0.5)  # fmt: skip
        cax = fig.add_axes((0.89, 0.2, 0.02, 0.6))
        fig.colorbar(im, cax=cax, label=label)
        path = dest / "heatmap.png"
        save_figure(fig, path, dpi=110)
        files.append(path)
    if axes:
        group = "variant" if "variant" in axes else axes[0]
        groups = list(ok.groupby(group, sort=False))
        fig, ax = plt.subplots(figsize=(max(5.0, 1.1 * len(groups) + 2), 4.2))
        ax.boxplot([g[mcol].dropna().to_numpy() for _, g in groups], tick_labels=[str(k) for k, _ in groups])
        ax.set_xlabel(group)
        unit = metric_unit(mcol)
        ax.set_ylabel(f"{mcol} [{unit}]" if unit else mcol)
        ax.set_title(f"{mcol} over the campaign's runs, by {group}")
        plt.setp(ax.get_xticklabels(), rotation=30, ha="right")
        fig.tight_layout()
        path = dest / "boxplot.png"
        save_figure(fig, path, dpi=110)
        files.append(path)
    return files
