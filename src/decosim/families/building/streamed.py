"""The building's per-storey criteria computed while a case is recorded (:mod:`decosim.taps`).

:class:`BuildingTap` keeps, per storey, the running peaks, sums of squares,
damper energy (trapezoid rule, carried across row groups) and counts that
:func:`decosim.families.building.metrics.compute_metrics` would otherwise take
from the case file read back; its :meth:`~BuildingTap.result` is that
function's ``(rows, series)`` of the case. Every floor is reduced at once (one
array operation per quantity and row group, on the signals' contiguous rows),
the floors' sums (base shear, total damper power) are added in storey order as
the read-back does.
It serves the default recording (every floor's ``x, v, drift, f, shear, u``
and each ISMC's ``sigma, u_ism``); a run recording less is read back.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from decosim.families.building.metrics import Layout

__all__ = ["BuildingTap"]

_SIGNALS = ("x", "v", "drift", "f", "shear", "u")


class BuildingTap:
    """Running reductions of one building case (module docstring).

    Parameters
    ----------
    lay : Layout
        The run's floors, heights, masses, damping and ISMC boundary layers.
    """

    def __init__(self, lay: Layout) -> None:
        self.lay = lay
        self.case = ""
        self.rows = 0
        self.failed: str | None = None
        self._idx: dict[str, np.ndarray] | None = None

    def begin(self, case: str, names: Sequence[str]) -> None:
        """Find every floor's columns in ``names``; without all of them the tap serves nothing."""
        self.case, self.rows, self.failed = case, 0, None
        where = {n: j for j, n in enumerate(names)}
        floors, sliding = self.lay.floors, self.lay.sliding
        want = {s: [f"{fl}.{s}" for fl in floors] for s in _SIGNALS}
        self._held = [i for i, fl in enumerate(floors) if fl in sliding]
        self._beta = np.array([sliding[floors[i]][1] for i in self._held])[:, None]
        want["sigma"] = [f"{sliding[floors[i]][0]}.sigma" for i in self._held]
        want["u_ism"] = [f"{sliding[floors[i]][0]}.u_ism" for i in self._held]
        if any(c not in where for cols in want.values() for c in cols):
            self._idx = None
            return
        self._idx = {s: np.array([where[c] for c in cols], dtype=np.intp) for s, cols in want.items()}
        n, k = len(floors), len(self._held)
        self._peak = {q: np.zeros(n) for q in ("x", "v", "d", "acc", "shear", "f", "stroke", "p")}
        self._sq = {q: np.zeros(n) for q in ("d", "acc")}
        self._fmin, self._fmax = np.full(n, np.inf), np.full(n, -np.inf)
        self._umin, self._umax = np.full(n, np.inf), np.full(n, -np.inf)
        self._f_nonzero = np.zeros(n, dtype=bool)
        self._energy = np.zeros(n)
        self._acted, self._finite = np.zeros(k, dtype=bool), np.zeros(k, dtype=bool)
        self._inside = np.zeros(k, dtype=np.int64)
        self._series = {"base_peak": 0.0, "base_sq": 0.0, "power_peak": -np.inf, "power_sum": 0.0}
        self._last: tuple[float, np.ndarray] | None = None  # time and damper power of the last row

    def add(self, columns: np.ndarray, time: np.ndarray) -> None:
        """Reduce the next rows (``columns[j]``: signal ``j``, stored values) at ``time``."""
        self.rows += len(time)
        if self._idx is None or not len(time):
            return
        lay, ix = self.lay, self._idx
        # (floors, rows) each; peaks, ranges and counts are exact in the stored type, the
        # rest in float64 as the read-back computes them
        x, u = columns[ix["x"]], columns[ix["u"]]
        v, d, f, shear = (columns[ix[s]].astype(np.float64) for s in ("v", "drift", "f", "shear"))
        _peak(self._peak, "x", x)
        _peak(self._peak, "v", v)
        _peak(self._peak, "d", d)
        self._sq["d"] += np.sum(np.square(d), axis=1)
        _peak(self._peak, "shear", shear)
        if lay.masses is not None:
            above = np.zeros_like(shear)
            above[:-1] = shear[1:]  # no storey above the top floor
            acc = (above - shear - lay.c_abs[:, None] * v) / lay.masses[:, None]
            _peak(self._peak, "acc", acc)
            self._sq["acc"] += np.sum(np.square(acc), axis=1)
            base = np.sum(lay.masses[:, None] * acc, axis=0)  # storey by storey, as the read-back
            s = self._series
            s["base_peak"] = float(np.maximum(s["base_peak"], np.max(np.abs(base))))
            s["base_sq"] += float(np.sum(np.square(base)))
        if lay.drift_damper:
            rate = v.copy()
            rate[1:] -= v[:-1]  # relative to the floor below (the ground for the first storey)
            self._damper(f, d, rate, time)
        else:
            self._damper(f, x.astype(np.float64), v, time)
        self._umin = np.minimum(self._umin, np.min(u, axis=1))
        self._umax = np.maximum(self._umax, np.max(u, axis=1))
        if self._held:
            sig = columns[ix["sigma"]].astype(np.float64)
            self._acted |= np.any(columns[ix["u_ism"]] != 0, axis=1)
            self._finite |= ~np.all(np.isnan(sig), axis=1)
            self._inside += np.sum(np.abs(sig) <= self._beta, axis=1)

    def _damper(self, f: np.ndarray, stroke: np.ndarray, rate: np.ndarray, time: np.ndarray) -> None:
        """Damper force, stroke, power ``f * rate`` and its integral over the rows."""
        p = f * rate
        _peak(self._peak, "f", f)
        self._fmin = np.minimum(self._fmin, np.min(f, axis=1))
        self._fmax = np.maximum(self._fmax, np.max(f, axis=1))
        self._f_nonzero |= np.any(f != 0, axis=1)
        _peak(self._peak, "stroke", stroke)
        _peak(self._peak, "p", p)
        total = np.sum(np.abs(p), axis=0)  # sum_i |P_i(t)|, storey by storey
        s = self._series
        s["power_peak"] = float(np.maximum(s["power_peak"], np.max(total)))
        s["power_sum"] += float(np.sum(total))
        t = np.asarray(time, dtype=np.float64)
        if self._last is not None:  # the interval from the previous row group's last row
            t = np.concatenate(([self._last[0]], t))
            p = np.hstack((self._last[1][:, None], p))
        if len(t) > 1:
            self._energy += np.sum(np.diff(t) * (p[:, 1:] + p[:, :-1]) / 2.0, axis=1)
        self._last = (float(t[-1]), p[:, -1].copy())

    def result(self) -> tuple[list[dict[str, Any]], dict[str, float]] | None:
        """``(rows, series)`` as :func:`~decosim.families.building.metrics.compute_metrics` has them."""
        if self._idx is None or self.rows == 0:
            return None
        lay, n, pk = self.lay, self.rows, self._peak
        rms_d = np.sqrt(self._sq["d"] / n)
        rms_acc = np.sqrt(self._sq["acc"] / n)
        held = dict(zip(self._held, range(len(self._held)), strict=True))
        rows = []
        for i, fl in enumerate(lay.floors):
            h = float(lay.heights[i])
            row: dict[str, Any] = {"case": self.case, "storey": i + 1, "instance": fl}
            row["peak_displacement_m"] = float(pk["x"][i])
            row["peak_velocity_m_s"] = float(pk["v"][i])
            row["peak_drift_m"] = float(pk["d"][i])
            row["rms_drift_m"] = float(rms_d[i])
            row["storey_height_m"] = h
            row["peak_drift_ratio_m_per_m"] = row["peak_drift_m"] / lay.heights[i]
            row["rms_drift_ratio_m_per_m"] = row["rms_drift_m"] / lay.heights[i]
            mass = lay.masses is not None
            row["peak_abs_accel_m_s2"] = float(pk["acc"][i]) if mass else np.nan
            row["rms_abs_accel_m_s2"] = float(rms_acc[i]) if mass else np.nan
            row["peak_storey_shear_N"] = float(pk["shear"][i])
            row["peak_damper_force_N"] = float(pk["f"][i])
            row["damper_force_min_N"] = float(self._fmin[i])
            row["damper_force_max_N"] = float(self._fmax[i])
            row["peak_damper_stroke_m"] = float(pk["stroke"][i]) if self._f_nonzero[i] else 0.0
            row["peak_damper_power_W"] = float(pk["p"][i])
            row["damper_energy_J"] = float(self._energy[i])
            row["command_min_V"] = float(self._umin[i])
            row["command_max_V"] = float(self._umax[i])
            if i in held:
                k = held[i]
                acted = self._acted[k] and self._finite[k]
                row["sliding_held_frac"] = float(self._inside[k] / n) if acted else np.nan
            rows.append(row)
        return rows, self._series_result()

    def _series_result(self) -> dict[str, float]:
        s, n = self._series, self.rows
        series: dict[str, float] = {}
        if self.lay.masses is not None:
            series["peak_base_shear_N"] = s["base_peak"]
            series["rms_base_shear_N"] = float(np.sqrt(s["base_sq"] / n))
        else:
            series["peak_base_shear_N"] = series["rms_base_shear_N"] = np.nan
        series["peak_total_power_W"] = s["power_peak"]
        series["mean_total_power_W"] = s["power_sum"] / n
        return series


def _peak(peaks: dict[str, np.ndarray], name: str, a: np.ndarray) -> None:
    """``peaks[name] = max(peaks[name], max_t |a|)`` per column (NaN stays NaN, as ``np.max``)."""
    peaks[name] = np.maximum(peaks[name], np.max(np.abs(a), axis=1))
