r"""Structural evaluation criteria of building runs, per case and storey.

Per storey ``i`` (between floor ``i-1`` and floor ``i``; floor 0 is the ground)
and case, from the recorded ``floor<i>.x, .v, .drift, .f, .shear`` (and ``.u``):

- peak and RMS inter-storey drift ``d_i = x_i - x_{i-1}`` and drift ratio ``d_i / h_i``
  (``h_i`` the storey height, ``meta.storey_heights_m``);
- peak displacement relative to the ground ``|x_i|`` (what Table 3-1 lists, reading R3.9);
- peak and RMS absolute floor acceleration :math:`\ddot x_i + \ddot x_g`, from the
  floor's equation of motion (Eqs. 3-70 … 3-73):
  :math:`m_i (\ddot x_i + \ddot x_g) = -V_i + V_{i+1} - c^{abs}_i \dot x_i`, with the
  storey shears ``V_i`` the FMU outputs (``shear``: spring, dashpot and damper
  force through storey i) and ``c_abs`` the mass-proportional Rayleigh term;
- peak storey shear ``|V_i|``; the base shear :math:`F_b = \sum_i m_i(\ddot x_i + \ddot x_g)`;
- damper force, stroke (drift for the storey damper, ``x_i`` for the thesis's
  reading R3.10), power ``|f_i \dot y_i|`` and dissipated energy :math:`\int f_i \dot y_i dt`;
- the range of the command ``u`` the damper received (after faults) and the
  fraction of steps the ISM stayed in its boundary layer ``|sigma| <= beta``.

Per case, the normalised criteria of the structural-control benchmarks
(Ohtori, Christenson, Spencer and Dyke 2004, "Benchmark control problems for
seismically excited nonlinear buildings", J. Eng. Mech. 130(4); numbering of
that paper), each divided by the uncontrolled case's response (the case named
by ``meta.uncontrolled_case``, default ``"no damper"``), so that case has
J1 … J6 exactly 1:

=====  ==================================================================
J1     max_i peak drift ratio / uncontrolled max_i peak drift ratio
J2     max_i peak absolute acceleration / uncontrolled
J3     peak base shear / uncontrolled
J4     max_i RMS drift ratio / uncontrolled
J5     max_i RMS absolute acceleration / uncontrolled
J6     RMS base shear / uncontrolled
J11    max_i peak damper force / W (W = g sum m_i, the seismic weight)
J12    max_i peak damper stroke / uncontrolled max_i peak |x_i|
J13    max_t sum_i |P_i(t)| / (uncontrolled max_i peak |v_i| W)
J14    mean_t sum_i |P_i(t)| / (uncontrolled max_i peak |v_i| W)
=====  ==================================================================

(J7-J10 of the paper concern plastic hinges and do not apply to an elastic
shear building.) RMS values are the root mean square over the recorded
communication points (uniform grid), i.e. :math:`\sqrt{t_f^{-1}\int_0^{t_f} y^2 dt}`.

Units are in every column name (``_m``, ``_m_s2``, ``_N``, ``_W``, ``_J``,
``_V``; ``_m_per_m`` for drift ratios; ``_norm`` for the dimensionless J's;
``_frac`` for fractions).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import pandas as pd

from decosim.records import G

__all__ = ["CRITERIA", "FrameRun", "Layout", "building_metrics", "compute_metrics", "layout", "read_columns"]

#: name -> description of the normalised benchmark criteria (columns ``<name>_norm``)
CRITERIA = {
    "J1_peak_drift_ratio": "peak inter-storey drift ratio",
    "J2_peak_accel": "peak absolute floor acceleration",
    "J3_peak_base_shear": "peak base shear",
    "J4_rms_drift_ratio": "RMS inter-storey drift ratio",
    "J5_rms_accel": "RMS absolute floor acceleration",
    "J6_rms_base_shear": "RMS base shear",
    "J11_peak_force": "peak damper force / seismic weight",
    "J12_peak_stroke": "peak damper stroke / uncontrolled peak displacement",
    "J13_peak_power": "peak total damper power / (uncontrolled peak velocity x weight)",
    "J14_mean_power": "mean total damper power / (uncontrolled peak velocity x weight)",
}

_CHUNK = 16  # floors read at a time: memory stays bounded (about 40 MB per chunk at 53 701 rows)


@dataclass
class FrameRun:
    """A :class:`decosim.family.RunData` over an in-memory stacked frame (``case`` column)."""

    frame: pd.DataFrame
    meta: Mapping[str, Any]
    designs: Mapping[str, Any] = field(default_factory=dict)

    @property
    def columns(self) -> tuple[str, ...]:
        """The recorded signal columns (without ``time`` and ``case``)."""
        return tuple(c for c in self.frame.columns if c not in ("time", "case"))

    @property
    def case_names(self) -> tuple[str, ...]:
        """Cases in run order."""
        return tuple(dict.fromkeys(self.frame["case"].astype(str)))

    def read_case(self, case: str, columns: Sequence[str] | None = None) -> pd.DataFrame:
        """``time`` plus the requested columns of one case."""
        sub = self.frame[self.frame["case"].astype(str) == case]
        cols = [c for c in (columns if columns is not None else sub.columns) if c not in ("time", "case")]
        return sub[["time", *[c for c in cols if c in sub.columns]]].reset_index(drop=True)


def read_columns(run: Any, case: str, want: Sequence[str], known: set[str] | None = None) -> pd.DataFrame:
    """``run.read_case(case, ...)`` of the columns of ``want`` that were recorded.

    ``known``: the recorded columns (default ``run.columns`` where the run has it).
    """
    if known is None:
        cols = getattr(run, "columns", None)
        known = set(cols) if cols is not None else None
    if known is not None:
        want = [c for c in want if c in known]
    return run.read_case(case, list(want))


def _meta_list(meta: Mapping[str, Any], key: str, n: int, default: float | None) -> np.ndarray | None:
    vals = meta.get(key)
    if vals is None:
        return None if default is None else np.full(n, float(default))
    arr = np.asarray(vals, dtype=float).ravel()
    if arr.size != n:
        from decosim.errors import ConfigError

        raise ConfigError(f"meta.{key}: expected one value per floor ({n}), got {arr.size}")
    return arr


def _rms(a: np.ndarray, axis: int = 0) -> np.ndarray:
    return np.sqrt(np.mean(np.square(a), axis=axis))


_DAMPER_KEYS = (
    "peak_damper_force_N",
    "damper_force_min_N",
    "damper_force_max_N",
    "peak_damper_stroke_m",
    "peak_damper_power_W",
    "damper_energy_J",
)


def _chunk_columns(
    floors: Sequence[str], idx: list[int], sliding: Mapping[str, tuple[str, float]]
) -> list[str]:
    """The columns one chunk of floors reads: their signals, the next floor's shear, their ISMC's."""
    want = []
    for i in idx:
        fl = floors[i]
        want += [f"{fl}.{v}" for v in ("x", "v", "drift", "f", "shear", "u")]
    if idx[-1] + 1 < len(floors):
        want.append(f"{floors[idx[-1] + 1]}.shear")
    for i in idx:
        if floors[i] in sliding:
            ctrl = sliding[floors[i]][0]
            want += [f"{ctrl}.sigma", f"{ctrl}.u_ism"]
    return want


def _damper_metrics(
    row: dict[str, Any], f: np.ndarray, stroke: np.ndarray, rate: np.ndarray, t: np.ndarray
) -> np.ndarray:
    """Put the damper's force, stroke, power and energy in ``row``; returns its power ``|f rate|``."""
    p = f * rate
    row["peak_damper_force_N"] = float(np.max(np.abs(f)))
    row["damper_force_min_N"] = float(np.min(f))
    row["damper_force_max_N"] = float(np.max(f))
    row["peak_damper_stroke_m"] = float(np.max(np.abs(stroke))) if np.any(f != 0) else 0.0
    row["peak_damper_power_W"] = float(np.max(np.abs(p)))
    row["damper_energy_J"] = float(np.trapezoid(p, t)) if len(t) > 1 else 0.0
    return np.abs(p)


def _sliding_held(sig: np.ndarray | None, uism: np.ndarray | None, beta: float) -> float:
    """The fraction of samples with ``|sigma| <= beta``; nan if the ISMC never acted or was not read."""
    acted = bool(np.any(uism != 0)) if uism is not None else True
    acted = acted and sig is not None and not np.all(np.isnan(sig))
    return float(np.mean(np.abs(sig) <= beta)) if sig is not None and acted else np.nan


def _series_metrics(
    base: np.ndarray | None, base_ok: bool, t: np.ndarray | None, power_sum: np.ndarray | None
) -> dict[str, float]:
    """The per-case reductions: base shear (peak, RMS; nan if a storey lacked it), total power."""
    series: dict[str, float] = {}
    if base is not None and base_ok and t is not None and len(t):
        series["peak_base_shear_N"] = float(np.max(np.abs(base)))
        series["rms_base_shear_N"] = float(_rms(base))
    else:
        series["peak_base_shear_N"] = series["rms_base_shear_N"] = np.nan
    if power_sum is not None and len(power_sum):
        series["peak_total_power_W"] = float(np.max(power_sum))
        series["mean_total_power_W"] = float(np.mean(power_sum))
    return series


def _case_metrics(
    run: Any, case: str, lay: Layout, known: set[str] | None = None
) -> tuple[list[dict[str, Any]], dict[str, float]]:
    """Per-storey rows and per-case series reductions of one case (read in chunks of floors)."""
    floors, heights, masses, c_abs = lay.floors, lay.heights, lay.masses, lay.c_abs
    drift_damper, sliding = lay.drift_damper, lay.sliding
    n = len(floors)
    rows: list[dict[str, Any]] = []
    base = None  # base shear series
    power_sum = None  # sum_i |P_i(t)|
    prev: dict[str, np.ndarray] | None = None  # floor below the chunk (x, v)
    base_ok = masses is not None
    t = None
    for start in range(0, n, _CHUNK):
        idx = list(range(start, min(n, start + _CHUNK)))
        sub = read_columns(run, case, _chunk_columns(floors, idx, sliding), known)
        if t is None:
            t = sub["time"].to_numpy(dtype=float)
            base = np.zeros(len(t))
            power_sum = np.zeros(len(t))
        nt = len(t)

        def col(name: str, sub: pd.DataFrame = sub, nt: int = nt) -> np.ndarray | None:
            return sub[name].to_numpy(dtype=float) if name in sub.columns else None

        for i in idx:
            fl = floors[i]
            x, v = col(f"{fl}.x"), col(f"{fl}.v")
            if x is None or v is None:
                continue
            xb = prev["x"] if prev is not None else np.zeros(nt)
            vb = prev["v"] if prev is not None else np.zeros(nt)
            d = col(f"{fl}.drift")
            if d is None:
                d = x - xb
            dv = v - vb
            f = col(f"{fl}.f")
            shear = col(f"{fl}.shear")
            row: dict[str, Any] = {"case": case, "storey": i + 1, "instance": fl}
            row["peak_displacement_m"] = float(np.max(np.abs(x)))
            row["peak_velocity_m_s"] = float(np.max(np.abs(v)))
            row["peak_drift_m"] = float(np.max(np.abs(d)))
            row["rms_drift_m"] = float(_rms(d))
            row["storey_height_m"] = float(heights[i])
            row["peak_drift_ratio_m_per_m"] = row["peak_drift_m"] / heights[i]
            row["rms_drift_ratio_m_per_m"] = row["rms_drift_m"] / heights[i]
            acc = None
            if shear is not None and masses is not None:
                above = col(f"{floors[i + 1]}.shear") if i + 1 < n else np.zeros(nt)
                if above is not None:
                    acc = (above - shear - c_abs[i] * v) / masses[i]
                    base += masses[i] * acc
            if acc is None:
                base_ok = False
            row["peak_abs_accel_m_s2"] = float(np.max(np.abs(acc))) if acc is not None else np.nan
            row["rms_abs_accel_m_s2"] = float(_rms(acc)) if acc is not None else np.nan
            row["peak_storey_shear_N"] = float(np.max(np.abs(shear))) if shear is not None else np.nan
            if f is not None:
                power_sum += _damper_metrics(row, f, d if drift_damper else x, dv if drift_damper else v, t)
            else:
                row.update(dict.fromkeys(_DAMPER_KEYS, np.nan))
            u = col(f"{fl}.u")
            row["command_min_V"] = float(np.min(u)) if u is not None else 0.0
            row["command_max_V"] = float(np.max(u)) if u is not None else 0.0
            if fl in sliding:
                ctrl, beta = sliding[fl]
                row["sliding_held_frac"] = _sliding_held(col(f"{ctrl}.sigma"), col(f"{ctrl}.u_ism"), beta)
            rows.append(row)
            prev = {"x": x, "v": v}
    return rows, _series_metrics(base, base_ok, t, power_sum)


@dataclass(frozen=True)
class Layout:
    """What the metrics need of a building run besides its rows (from ``meta`` and gains.json)."""

    floors: tuple[str, ...]
    heights: np.ndarray
    masses: np.ndarray | None
    c_abs: np.ndarray
    drift_damper: bool
    sliding: Mapping[str, tuple[str, float]]  # floor -> (its ISMC, beta)


def layout(run: Any) -> Layout | None:
    """The :class:`Layout` of ``run`` (its ``meta`` and ``designs``), None without floors."""
    meta = run.meta
    floors = tuple(meta.get("floors", []))
    if not floors:
        return None
    n = len(floors)
    heights = _meta_list(meta, "storey_heights_m", n, 3.0)
    c_abs = _meta_list(meta, "damping_abs_N_s_per_m", n, 0.0)
    assert heights is not None and c_abs is not None
    sliding = {
        str(d["plant"]): (name, float(d["beta"]))
        for name, d in (run.designs or {}).items()
        if isinstance(d, Mapping) and "beta" in d and "plant" in d
    }
    drift_damper = str(meta.get("damper_geometry", "thesis")) == "drift"
    return Layout(floors, heights, _meta_list(meta, "masses_kg", n, None), c_abs, drift_damper, sliding)


def compute_metrics(run: Any, streamed: Mapping[str, Any] | None = None) -> pd.DataFrame | None:
    """Per case and storey metrics of a building run (module docstring), or None.

    Parameters
    ----------
    run : decosim.family.RunData
        ``meta.floors`` (bottom to top) names the floor instances; the metrics
        also read ``meta.storey_heights_m`` (default 3 m), ``meta.masses_kg``
        (accelerations and base shear; NaN without), ``meta.damping_abs_N_s_per_m``,
        ``meta.damper_geometry`` (``"drift"`` or ``"thesis"``, default thesis, as
        files written before the option existed) and ``meta.uncontrolled_case``;
        ``designs`` (gains.json) gives each controller's plant and ``beta``.
    streamed : mapping, optional
        Case name -> ``(rows, series)`` computed while the case was recorded
        (:class:`decosim.families.building.streamed.BuildingTap`); the other
        cases are read from ``run``.

    Returns
    -------
    DataFrame or None
        One row per case and storey; the per-case quantities (base shear,
        total power, J criteria) repeat on every row of the case.
        None when the run has no floors.
    """
    lay = layout(run)
    if lay is None:
        return None
    cols = getattr(run, "columns", None)
    known = set(cols) if cols is not None else None
    streamed = streamed or {}
    frames = []
    for case in run.case_names:
        got = streamed.get(case)
        rows, series = got if got is not None else _case_metrics(run, case, lay, known)
        if not rows:
            continue
        df = pd.DataFrame(rows)
        for k, v in series.items():
            df[k] = v
        frames.append(df)
    if not frames:
        return None
    out = pd.concat(frames, ignore_index=True)
    out.insert(2, "floor", out["storey"])  # the floor above the storey (compatibility name)
    # pre-unit names [m] that decosim.campaign summarises (same values)
    out["max_abs_drift"] = out["peak_drift_m"]
    out["max_abs_x"] = out["peak_displacement_m"]
    _add_criteria(out, run.meta, lay.masses)
    return out


def _add_criteria(out: pd.DataFrame, meta: Mapping[str, Any], masses: np.ndarray | None) -> None:
    """The normalised J criteria (module docstring), in place; NaN without an uncontrolled case."""
    ref_name = str(meta.get("uncontrolled_case", "no damper"))
    names = [f"{k}_norm" for k in CRITERIA]
    for c in names:
        out[c] = np.nan
    ref = out[out["case"] == ref_name]
    if ref.empty:
        return
    weight = G * float(np.sum(masses)) if masses is not None else np.nan

    def ratio(a: float, b: float) -> float:
        return float(a / b) if b and np.isfinite(b) else np.nan

    r = {
        "drift": ref["peak_drift_ratio_m_per_m"].max(),
        "acc": ref["peak_abs_accel_m_s2"].max(),
        "base": ref["peak_base_shear_N"].iloc[0],
        "rdrift": ref["rms_drift_ratio_m_per_m"].max(),
        "racc": ref["rms_abs_accel_m_s2"].max(),
        "rbase": ref["rms_base_shear_N"].iloc[0],
        "x": ref["peak_displacement_m"].max(),
        "v": ref["peak_velocity_m_s"].max(),
    }
    for case, sub in out.groupby("case", sort=False):
        sel = out["case"] == case
        vals = {
            "J1_peak_drift_ratio_norm": ratio(sub["peak_drift_ratio_m_per_m"].max(), r["drift"]),
            "J2_peak_accel_norm": ratio(sub["peak_abs_accel_m_s2"].max(), r["acc"]),
            "J3_peak_base_shear_norm": ratio(sub["peak_base_shear_N"].iloc[0], r["base"]),
            "J4_rms_drift_ratio_norm": ratio(sub["rms_drift_ratio_m_per_m"].max(), r["rdrift"]),
            "J5_rms_accel_norm": ratio(sub["rms_abs_accel_m_s2"].max(), r["racc"]),
            "J6_rms_base_shear_norm": ratio(sub["rms_base_shear_N"].iloc[0], r["rbase"]),
            "J11_peak_force_norm": ratio(sub["peak_damper_force_N"].max(), weight),
            "J12_peak_stroke_norm": ratio(sub["peak_damper_stroke_m"].max(), r["x"]),
            "J13_peak_power_norm": ratio(
                sub.get("peak_total_power_W", pd.Series([np.nan])).iloc[0], r["v"] * weight
            ),
            "J14_mean_power_norm": ratio(
                sub.get("mean_total_power_W", pd.Series([np.nan])).iloc[0], r["v"] * weight
            ),
        }
        for k, v in vals.items():
            out.loc[sel, k] = v


def building_metrics(
    df: pd.DataFrame,
    floors: Sequence[str],
    sliding: Mapping[str, tuple[str, float]] | None = None,
    meta: Mapping[str, Any] | None = None,
) -> pd.DataFrame:
    """:func:`compute_metrics` of a stacked results frame (the pre-family signature).

    Parameters
    ----------
    df : DataFrame
        Stacked results (:func:`decosim.results.to_frame`), ``case`` column.
    floors : sequence of str
        Floor instance names, bottom to top.
    sliding : dict, optional
        ``floor -> (controller, beta)`` for ``sliding_held_frac``.
    meta : mapping, optional
        The system's ``meta`` (storey heights, masses, geometry).
    """
    designs = {ctrl: {"plant": fl, "beta": beta} for fl, (ctrl, beta) in (sliding or {}).items()}
    m = dict(meta or {})
    m["floors"] = list(floors)
    res = compute_metrics(FrameRun(df, m, designs))
    return res if res is not None else pd.DataFrame()
