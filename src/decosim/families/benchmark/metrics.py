r"""Metrics of benchmark runs (sections 4.4 and 7.4), per case and subsystem, state by state.

Per case and subsystem ``i`` of the group the case runs (``meta.cases[case].design``),
from the recorded plant outputs ``sub<i>.x1, x2`` and, where controlled, the
controller's command ``ctrl<i>.u`` (before any fault) and estimates ``xhat1, xhat2``:

``bounded_xj`` / ``growth_xj``
    The run reached the stop time with finite values and the state did not grow:
    ``growth = peak|x_j| over the last third / peak|x_j| over the middle third``
    is at most :data:`GROWTH_LIMIT`. A finite run is all a simulation shows, so
    "unbounded" means "still growing at the end": a bounded oscillation (the
    :math:`W_i(x_i, t)` forcing has periods :math:`2\pi` and :math:`\pi`) keeps
    a ratio near or below 1, an unstable mode multiplies it by
    :math:`e^{\sigma T/3}`. A third of the run must cover the forcing's period
    :math:`2\pi` for the ratio of a bounded oscillation to stay near 1 (the
    examples run 20 s; in shorter runs treat ``bounded`` with care). A case that diverged (a non-finite value,
    :class:`~decosim.errors.DivergenceError`) has ``diverged_at_s`` set and
    every state unbounded.
``settling_time_xj_s``
    The first time after which :math:`|x_j - \bar x_j|` stays within the
    largest of 5 % of :math:`\max_t |x_j - \bar x_j|`, :data:`SETTLE_FLOOR` and
    1.05 times its largest value over the last quarter of the run
    (:func:`settling_time`), with :math:`\bar x_j` the mean over the last 10 %
    of the run: the constant part of :math:`d_i` leaves an offset through the
    unmatched channel and :math:`W_i(x_i, t)` a bounded oscillation, so the
    band is around where the state ends and as wide as its final oscillation.
    NaN when unbounded.
``peak_abs_xj``
    :math:`\max_t |x_j|`.
``control_effort_u2s`` / ``peak_abs_u``
    :math:`\int u_i^2 dt` (trapezoidal rule on the communication grid) and
    :math:`\max_t |u_i|` of the commanded input.
``rms_est_error_xj``
    RMS of :math:`x_j - \hat x_j` over :math:`t \ge` ``meta.transient``
    (observer-based controllers, section 4.4).

For the PMI observers of section 7.4 (``meta.observers``), one row per case and
observer (``subsystem`` = the observer's name), with the true fault
:math:`f_1 = u_{plant} - u_{command}` (the decosim step fault is
:math:`f = -K u`; recorded as the plant's input minus the controller's
command) and, after each transient (``meta.transient`` seconds after t = 0 and
after ``meta.fault_start``):

``rms_fault``, ``rms_fault_error``, ``rel_fault_error``
    RMS of :math:`f_1` and of :math:`\hat f_1 - f_1` after the fault began, and
    their ratio.
``rms_channel``, ``rms_channel_error``
    The observer estimates what enters through :math:`B_1`: with
    :math:`B_1 = [0; 1]` that is the sum
    :math:`s = f_1 + z_{1,2} + W_{1,2}(x_1, t) + E_{1,2} d_1` (the
    interconnection :math:`z_1`, the matched uncertainty and the matched part of
    the disturbance), computed here from the recorded states, the printed
    :math:`W_1` and the plant's disturbance output; RMS of :math:`s` and of
    :math:`\hat f_1 - s` after the fault began.
``rms_fhat_before_fault``
    RMS of :math:`\hat f_1` between the first transient and the fault (what the
    estimate carries with no fault at all).
``rms_est_error_xj``
    RMS of :math:`x_j - \hat x_j` after the first transient.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
import pandas as pd

__all__ = [
    "GROWTH_LIMIT",
    "SETTLE_FLOOR",
    "channel_sum",
    "compute_metrics",
    "control_effort",
    "growth_ratio",
    "rms",
    "settling_time",
]

#: A state whose peak over the last third exceeds this times its peak over the middle third is unbounded.
GROWTH_LIMIT = 1.5
#: Smallest settling band (absolute), so a state that barely moves settles at once.
SETTLE_FLOOR = 1e-3


def rms(v: np.ndarray) -> float:
    """Root mean square over the samples (NaN for none)."""
    v = np.asarray(v, float)
    return float(np.sqrt(np.mean(v**2))) if v.size else float("nan")


def growth_ratio(t: np.ndarray, y: np.ndarray) -> float:
    """``peak|y|`` over the last third of ``[t_0, t_end]`` / over the middle third."""
    t, y = np.asarray(t, float), np.asarray(y, float)
    t0, t1 = float(t[0]), float(t[-1])
    a, b = t0 + (t1 - t0) / 3, t0 + 2 * (t1 - t0) / 3
    mid = np.abs(y[(t >= a) & (t < b)])
    last = np.abs(y[t >= b])
    if not mid.size or not last.size:
        return float("nan")
    den = float(mid.max())
    return float(last.max()) / den if den > 0 else (0.0 if float(last.max()) == 0 else float("inf"))


def settling_time(t: np.ndarray, y: np.ndarray, frac: float = 0.05, floor: float = SETTLE_FLOOR) -> float:
    """First time after which ``|y - y_end|`` stays inside the final band, for good.

    ``y_end`` is the mean of ``y`` over the last 10 % of the time span; the band is
    the largest of ``frac * max|y - y_end|``, ``floor`` and 1.05 times the
    largest ``|y - y_end|`` over the last quarter (a state that ends in a
    bounded oscillation, as under the time-varying ``W_i``, settles when it
    enters that oscillation's envelope). NaN if it never does.
    """
    t, y = np.asarray(t, float), np.asarray(y, float)
    span = t[-1] - t[0]
    dev = np.abs(y - float(np.mean(y[t >= t[0] + 0.9 * span])))
    band = max(frac * float(dev.max()), floor, 1.05 * float(dev[t >= t[0] + 0.75 * span].max()))
    out = np.nonzero(dev > band)[0]
    if not out.size:
        return float(t[0])
    k = int(out[-1]) + 1
    return float(t[k]) if k < len(t) else float("nan")


def control_effort(t: np.ndarray, u: np.ndarray) -> float:
    r""":math:`\int u^2 dt` by the trapezoidal rule."""
    t, u = np.asarray(t, float), np.asarray(u, float)
    return float(np.sum(0.5 * (u[1:] ** 2 + u[:-1] ** 2) * np.diff(t)))


def channel_sum(
    frame: pd.DataFrame,
    plant: str,
    others: Sequence[str],
    params: Mapping[str, float],
    Z: Mapping[str, Any],
    fault: np.ndarray,
) -> np.ndarray:
    r"""What enters subsystem ``plant`` through ``B = [0; 1]``: :math:`f + z_2 + W_2 + E_2 d`.

    ``Z`` maps ``"xa"``/``"xb"`` to the 2 x 2 interconnection blocks (from
    ``others[0]``, ``others[1]``); ``params`` are the plant's FMU parameters
    (``W1s, W1c, W2s, W2c, E2``); ``fault`` is :math:`f(t)`.
    """
    t = frame["time"].to_numpy(float)
    x1, x2 = frame[f"{plant}.x1"].to_numpy(float), frame[f"{plant}.x2"].to_numpy(float)
    w = (params["W1s"] * np.sin(t) + params["W1c"] * np.cos(2 * t)) * x1 + (
        params["W2s"] * np.sin(t) + params["W2c"] * np.cos(2 * t)
    ) * x2
    z = np.zeros_like(t)
    for port, other in zip(("xa", "xb"), others, strict=True):
        blk = np.asarray(Z[port], float)
        z = (
            z
            + blk[1, 0] * frame[f"{other}.x1"].to_numpy(float)
            + blk[1, 1] * frame[f"{other}.x2"].to_numpy(float)
        )
    d = frame[f"{plant}.dist"].to_numpy(float)
    return np.asarray(fault, float) + z + w + params["E2"] * d


def _case_status(run: Any, case: str) -> tuple[str, str | None]:
    info = getattr(run, "cases", {}).get(case) if isinstance(getattr(run, "cases", None), Mapping) else None
    if info is None:
        return "completed", None
    return str(getattr(info, "status", "completed")), getattr(info, "error", None)


def _diverged_at(frame: pd.DataFrame, run: Any, case: str, stop: float | None) -> float:
    """NaN for a complete finite case; else the last finite time (a diverged or short case)."""
    status, _ = _case_status(run, case)
    t = frame["time"].to_numpy(float)
    short = stop is not None and len(t) and t[-1] < stop - 1e-9
    if status == "failed" or short:
        return float(t[-1]) if len(t) else 0.0
    return float("nan")


def _subsystem_rows(
    run: Any,
    case: str,
    frame: pd.DataFrame,
    group: Mapping[str, Any],
    info: Mapping[str, Any],
    transient: float,
    stop: float | None,
) -> list[dict[str, Any]]:
    t = frame["time"].to_numpy(float)
    div = _diverged_at(frame, run, case, stop)
    rows = []
    ctrls = list(group.get("controllers", [])) if info.get("controlled", True) else []
    for i, plant in enumerate(group["plants"]):
        row: dict[str, Any] = {
            "case": case,
            "design": group.get("label", info.get("design", "")),
            "subsystem": i + 1,
            "plant": plant,
            "fault_K": float(info.get("faults", {}).get(str(i + 1), 0.0)),
            "diverged_at_s": div,
        }
        ctrl = ctrls[i] if i < len(ctrls) else None
        for j in (1, 2):
            y = frame[f"{plant}.x{j}"].to_numpy(float)
            ok = bool(np.all(np.isfinite(y))) and np.isnan(div)
            g = growth_ratio(t, y) if len(t) > 3 else float("nan")
            bounded = ok and bool(g <= GROWTH_LIMIT)
            row[f"bounded_x{j}"] = bounded
            row[f"growth_x{j}"] = g
            row[f"peak_abs_x{j}"] = float(np.nanmax(np.abs(y))) if len(y) else float("nan")
            row[f"settling_time_x{j}_s"] = settling_time(t, y) if bounded else float("nan")
            xh = f"{ctrl}.xhat{j}" if ctrl else None
            if xh is not None and xh in frame:
                late = t >= transient
                row[f"rms_est_error_x{j}"] = rms(y[late] - frame[xh].to_numpy(float)[late])
        if ctrl is not None and f"{ctrl}.u" in frame:
            u = frame[f"{ctrl}.u"].to_numpy(float)
            row["control_effort_u2s"] = control_effort(t, u)
            row["peak_abs_u"] = float(np.nanmax(np.abs(u)))
        rows.append(row)
    return rows


def _observer_rows(run: Any, case: str, frame: pd.DataFrame, meta: Mapping[str, Any]) -> list[dict[str, Any]]:
    from decosim.families.benchmark.generator import benchmark_sets

    sets = benchmark_sets()
    rows = []
    t = frame["time"].to_numpy(float)
    transient = float(meta.get("transient", 2.0))
    t_fault = float(meta.get("fault_start", 0.0))
    info = meta.get("cases", {}).get(case, {})
    for obs, o in meta.get("observers", {}).items():
        plant, ctrl = o["plant"], o["controller"]
        idx = int(plant.removeprefix("sub"))
        s = sets[f"7.{idx}"]
        u_cmd = frame[f"{ctrl}.u"].to_numpy(float)
        u_plant = frame[f"{plant}.u"].to_numpy(float)
        f_true = u_plant - u_cmd
        others = [f"sub{k}" for k in s["others"]]
        p = s["parameters"]
        Z = {
            "xa": [[p["Ga11"], p["Ga12"]], [p["Ga21"], p["Ga22"]]],
            "xb": [[p["Gb11"], p["Gb12"]], [p["Gb21"], p["Gb22"]]],
        }
        ch = channel_sum(frame, plant, others, p, Z, f_true)
        fhat = frame[f"{obs}.fhat"].to_numpy(float)
        after = t >= t_fault + transient
        before = (t >= transient) & (t < t_fault)
        faulty = float(info.get("faults", {}).get(str(idx), 0.0)) > 0
        row: dict[str, Any] = {
            "case": case,
            "design": f"PMI observer, eta = {o['eta']:g}",
            "subsystem": obs,
            "plant": plant,
            "fault_K": float(info.get("faults", {}).get(str(idx), 0.0)),
            "eta": float(o["eta"]),
            "diverged_at_s": _diverged_at(frame, run, case, None),
            "rms_fault": rms(f_true[after]),
            "rms_fault_error": rms(fhat[after] - f_true[after]),
            "rms_channel": rms(ch[after]),
            "rms_channel_error": rms(fhat[after] - ch[after]),
            "rms_fhat_before_fault": rms(fhat[before]),
        }
        row["rel_fault_error"] = (
            row["rms_fault_error"] / row["rms_fault"] if faulty and row["rms_fault"] > 0 else float("nan")
        )
        row["rel_channel_error"] = (
            row["rms_channel_error"] / row["rms_channel"] if row["rms_channel"] > 0 else float("nan")
        )
        late = t >= transient
        for j in (1, 2):
            row[f"rms_est_error_x{j}"] = rms(
                frame[f"{plant}.x{j}"].to_numpy(float)[late] - frame[f"{obs}.xhat{j}"].to_numpy(float)[late]
            )
        rows.append(row)
    return rows


def compute_metrics(run: Any) -> pd.DataFrame | None:
    """Per case and subsystem (and per PMI observer) metrics of a benchmark run.

    Parameters
    ----------
    run : decosim.family.RunData
        A run folder or an in-memory equivalent with ``meta`` written by
        :mod:`decosim.families.benchmark.generator`.

    Returns
    -------
    DataFrame or None
        One row per case and subsystem of the group the case runs, then one per
        case and observer; None when the run has no benchmark metadata.
    """
    meta = run.meta
    groups = meta.get("groups")
    if not isinstance(groups, Mapping):
        return None
    cases_meta = meta.get("cases", {})
    transient = float(meta.get("transient", 1.0))
    stop = None
    sysinfo = (
        getattr(run, "info", {}).get("system", {}) if isinstance(getattr(run, "info", None), Mapping) else {}
    )
    if isinstance(sysinfo, Mapping) and sysinfo.get("stop") is not None:
        stop = float(sysinfo["stop"])
    rows: list[dict[str, Any]] = []
    for case in run.case_names:
        info = cases_meta.get(case, {})
        group = groups.get(info.get("design", next(iter(groups))))
        if group is None:
            continue
        frame = run.read_case(case)
        if not len(frame):
            continue
        rows += _subsystem_rows(run, case, frame, group, info, transient, stop)
        if meta.get("observers"):
            rows += _observer_rows(run, case, frame, meta)
    return pd.DataFrame(rows) if rows else None
