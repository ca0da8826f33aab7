"""Printed summaries of building runs: cases side by side, Table 3-1's layout, the J criteria.

Every quantity is labelled with what it is and its unit. Table 3-1 of the
thesis lists peak displacements relative to the ground (reading R3.9), so its
layout is printed with displacements, labelled as such, next to the drifts.
Beyond :data:`MAX_ROWS` storeys the per-storey tables show a selection of
storeys (first, last, the storey of the largest value and evenly spaced ones).
"""

from __future__ import annotations

import numpy as np
import pandas as pd

from decosim.families.building.metrics import CRITERIA

__all__ = ["MAX_ROWS", "metrics_table", "peaks_table", "storey_selection", "table_3_1"]

#: per-storey tables print every storey up to this many
MAX_ROWS = 12


def storey_selection(n: int, extra: tuple[int, ...] = (), rows: int = MAX_ROWS) -> list[int]:
    """Storeys (1-based) to print: all up to ``rows``, else evenly spaced plus ``extra``."""
    if n <= rows:
        return list(range(1, n + 1))
    picks = {round(v) for v in np.linspace(1, n, rows - len(extra))}
    return sorted(picks | {int(e) for e in extra if 1 <= e <= n})


def _pivot(metrics: pd.DataFrame, values: pd.Series, storeys: list[int]) -> str:
    order = list(dict.fromkeys(metrics["case"]))
    tab = metrics.assign(v=values).pivot(index="storey", columns="case", values="v")[order]
    tab = tab.loc[[s for s in storeys if s in tab.index]]
    tab.columns.name = None
    return tab.to_string()


def _rng(a: pd.Series, b: pd.Series, scale: float = 1.0, fmt: str = "{:.4g}") -> pd.Series:
    return pd.Series(
        [
            (fmt + " .. " + fmt).format((x or 0.0) * scale, (y or 0.0) * scale)
            for x, y in zip(a.fillna(0.0), b.fillna(0.0), strict=True)
        ],
        index=a.index,
    )


def table_3_1(metrics: pd.DataFrame) -> str:
    """Table 3-1's layout for this run: command range without fault, and peak
    displacements relative to the ground (reading R3.9) for the 70 % fault of
    all floors and the 100 % failure of floor 1."""
    cases = set(metrics["case"])
    n = int(metrics["storey"].max())
    lines = ["Table 3-1 layout (one row: this run's design):"]
    nominal = "semi-active" if "semi-active" in cases else None
    if nominal:
        sub = metrics[metrics["case"] == nominal]
        lo, hi = sub["command_min_V"].min(), sub["command_max_V"].max()
        lines.append(
            f"  control force with no fault (damper command u [V] = [N] through h0 = 1 N/V): "
            f"{lo:.4g} .. {hi:.4g}"
        )
    for case, label in (
        ("70% fault all floors", "response to 70% actuator fault in all floors"),
        ("100% failure floor 1", "response to 100% failure of floor 1"),
    ):
        if case not in cases:
            continue
        sub = metrics[metrics["case"] == case].set_index("storey")
        storeys = storey_selection(n, (int(sub["peak_displacement_m"].idxmax()),), rows=6)
        vals = ", ".join(f"floor {s} {sub.loc[s, 'peak_displacement_m']:.3g}" for s in storeys)
        lines.append(f"  {label}, peak displacement relative to the ground [m]: {vals}")
    if len(lines) == 1:
        return ""
    lines.append(
        "  (thesis, Alg. 3-2: -20 .. 20 N; 70% all: 0.06 / 0.095 / 0.15 m; "
        "100% floor 1: 0.06 / 0.09 / 0.098 m)"
    )
    return "\n".join(lines)


def peaks_table(metrics: pd.DataFrame, storeys: list[int] | None = None) -> str:
    """Peak drift, absolute acceleration and damper force per case and storey, in one table."""
    keep = metrics if storeys is None else metrics[metrics["storey"].isin(storeys)]
    tab = pd.DataFrame(
        {
            "case": keep["case"],
            "storey": keep["storey"],
            "peak drift [cm]": keep["peak_drift_m"] * 100,
            "peak abs. acceleration [m/s2]": keep["peak_abs_accel_m_s2"],
            "peak damper force [kN]": keep["peak_damper_force_N"] / 1e3,
        }
    ).set_index(["case", "storey"])
    return tab.to_string(float_format=lambda v: f"{v:.4g}")


def metrics_table(metrics: pd.DataFrame) -> str:
    """Cases side by side (columns), storeys as rows; then Table 3-1's layout and the J criteria.

    Metrics without the storeys' criteria (a run that recorded no storey drift) give one
    line that says so.
    """
    if not {"storey", "peak_drift_m"} <= set(metrics.columns) or metrics["peak_drift_m"].isna().all():
        return "(no storey criteria: the run recorded no storey's drift, see [record] signals)"
    n = int(metrics["storey"].max())
    worst = int(metrics.loc[metrics["peak_drift_m"].idxmax(), "storey"])
    storeys = storey_selection(n, (worst,))
    parts = []
    if len(storeys) < n:
        parts.append(f"({n} storeys: showing {len(storeys)}, including the storey of the largest drift)")
    with pd.option_context("display.width", 250, "display.max_columns", 50, "display.precision", 3):
        parts += [
            "peak |inter-storey drift| [cm]",
            _pivot(metrics, metrics["peak_drift_m"] * 100, storeys),
            "\npeak inter-storey drift ratio [%]",
            _pivot(metrics, metrics["peak_drift_ratio_m_per_m"] * 100, storeys),
            "\npeak |displacement relative to the ground| [cm] (what Table 3-1 lists, reading R3.9)",
            _pivot(metrics, metrics["peak_displacement_m"] * 100, storeys),
        ]
        if metrics["peak_abs_accel_m_s2"].notna().any():
            parts += [
                "\npeak |absolute floor acceleration| [m/s2]",
                _pivot(metrics, metrics["peak_abs_accel_m_s2"], storeys),
            ]
        parts += [
            "\ndamper command u seen by the damper [V], min .. max",
            _pivot(metrics, _rng(metrics["command_min_V"], metrics["command_max_V"]), storeys),
            "\ndamper force [kN], min .. max",
            _pivot(
                metrics,
                _rng(metrics["damper_force_min_N"], metrics["damper_force_max_N"], 1e-3, "{:.3g}"),
                storeys,
            ),
        ]
        if "sliding_held_frac" in metrics and metrics["sliding_held_frac"].notna().any():
            parts += [
                "\nISM in its boundary layer (|sigma| <= beta) [% of steps]",
                _pivot(metrics, (metrics["sliding_held_frac"] * 100).round(1), storeys),
            ]
        t31 = table_3_1(metrics)
        if t31:
            parts += ["", t31]
        crit = [f"{k}_norm" for k in CRITERIA]
        per_case = metrics.groupby("case", sort=False)[[*crit, "peak_base_shear_N"]].first()
        if per_case[crit].notna().any().any():
            per_case = per_case.rename(columns={c: c.split("_")[0] for c in crit})
            per_case["peak_base_shear_kN"] = per_case.pop("peak_base_shear_N") / 1e3
            per_case.index.name = None
            parts += [
                "\nbenchmark criteria (Ohtori et al. 2004), normalised by the uncontrolled case "
                "(J1-J6 drift ratio, acceleration, base shear: peak then RMS; J11-J14 damper force, "
                "stroke, peak and mean power)",
                per_case.to_string(float_format=lambda v: f"{v:.3g}"),
            ]
        parts += ["\npeak responses per case and storey", peaks_table(metrics, storeys)]
    return "\n".join(parts)
