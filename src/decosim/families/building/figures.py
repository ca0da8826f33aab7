"""Figures of building runs (cf. thesis Figs. 3-7 … 3-30), readable for 3 or 300 storeys.

- ``ground_motion.png``: the ground acceleration [m/s2 and g].
- ``time_history_<nn>_<case>.png``: one multi-panel figure per case: ground
  acceleration, displacement relative to the ground and inter-storey drift of
  every storey up to :data:`ALL_STOREYS_LIMIT` storeys (of the first, middle and
  top storey and the one with the largest peak drift beyond), damper force and
  command; a dashed vertical line at each fault's start, named in the title.
- ``fig3-07_floor1_displacement.png`` ... ``fig3-16_...png``: for the 3-storey
  building of thesis section 3.4, the thesis's Figs. 3-7 ... 3-16 (floor
  displacements, peak displacements per floor, floor-1 damper force), each for
  the cases the thesis compares and with the figure number in its title.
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

import functools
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

from decosim.families.plotting import Template, refill, save_figure, template
from decosim.family import FigureJob
from decosim.records import G

__all__ = [
    "ALL_STOREYS_LIMIT",
    "BAR_LIMIT",
    "THESIS_FIGURES",
    "building_figures",
    "case_jobs",
    "draw_figures",
    "rest_jobs",
    "shown_storeys",
]

#: grouped bars up to this many storeys, height profiles beyond
BAR_LIMIT = 12
#: time histories show every storey up to this many storeys, a selection beyond
ALL_STOREYS_LIMIT = 6
#: thesis Figs. 3-13 ... 3-16: peak displacements per floor of each fault case (with no damper, passive)
THESIS_FIGURES = {
    "70% fault floor 1": ("3-13", "1st floor 70% actuator fault"),
    "100% failure floor 1": ("3-14", "1st floor 100% actuator failure"),
    "70% fault floors 1-2": ("3-15", "1st and 2nd floor 70% actuator fault"),
    "70% fault all floors": ("3-16", "1st, 2nd and 3rd floor 70% actuator fault"),
}
_BASE = ("no damper", "passive", "passive-on", "semi-active")


def _read(run: Any, case: str, want: list[str]) -> pd.DataFrame:
    from decosim.families.building.metrics import read_columns

    return read_columns(run, case, want)


def _save(fig: Any, path: Path, close: bool = True, **margins: float) -> Path:
    # fixed margins: constrained/tight layout cost seconds per figure on a busy machine
    fig.subplots_adjust(**{"left": 0.12, "right": 0.97, "bottom": 0.09, "top": 0.9, **margins})
    return save_figure(fig, path, dpi=100, close=close)


def _slug(text: str) -> str:
    return re.sub(r"[^A-Za-z0-9]+", "_", text.replace("%", "pct")).strip("_").lower()


def shown_storeys(n: int, metrics: pd.DataFrame | None, case: str) -> list[int]:
    """Storeys (1-based) a time history of ``case`` shows.

    Every storey of a building of up to :data:`ALL_STOREYS_LIMIT` storeys (a
    storey left out could be the one that goes wrong); beyond, the first, middle
    and top storeys and the one with the largest peak drift in ``case``.
    """
    if n <= ALL_STOREYS_LIMIT:
        return list(range(1, n + 1))
    picks = [1, (n + 1) // 2, n]
    if metrics is not None and not metrics.empty and "peak_drift_m" in metrics:
        sub = metrics[metrics["case"] == case]
        if not sub.empty and sub["peak_drift_m"].notna().any():
            picks.append(int(sub.loc[sub["peak_drift_m"].idxmax(), "storey"]))
    return sorted(set(picks))


def _shown_floors(n: int, metrics: pd.DataFrame | None, case: str) -> list[int]:
    """Storey 1, the largest-drift storey and the top (hysteresis and sliding panels)."""
    picks = [1, n]
    if metrics is not None and not metrics.empty and "peak_drift_m" in metrics:
        sub = metrics[metrics["case"] == case]
        if sub["peak_drift_m"].notna().any():
            picks.append(int(sub.loc[sub["peak_drift_m"].idxmax(), "storey"]))
    return sorted(set(picks))


def _faults(run: Any, case: str) -> list[dict[str, Any]]:
    """The faults of ``case`` as run.json records them (``target``, ``kind``, ``start``, ...)."""
    info = getattr(run, "info", None) or {}
    faults = info.get("faults") if isinstance(info, dict) else None
    items = faults.get(case, []) if isinstance(faults, dict) else []
    return [f for f in items if isinstance(f, dict) and isinstance(f.get("start"), (int, float))]


def _fault_text(f: dict[str, Any]) -> str:
    kind = str(f.get("kind", "fault"))
    what = f"K = {float(f['K']):g}" if kind == "step" and "K" in f else kind
    return f"{f.get('target', '?')} {what} from {float(f['start']):g} s"


def _mark_faults(axes: Any, faults: list[dict[str, Any]]) -> list[Any]:
    """A dashed vertical line at each fault's start on every panel (the lines drawn)."""
    return [
        ax.axvline(float(f["start"]), color="crimson", ls="--", lw=1.0, zorder=3)
        for ax in np.atleast_1d(axes).ravel()
        for f in faults
    ]


def draw_figures(
    run: Any,
    metrics: pd.DataFrame | None,
    out: Path,
    progress: Callable[[str], None] | None = None,
) -> list[Path]:
    """Write the building figures of ``run`` (a :class:`decosim.family.RunData`) into ``out``.

    The jobs of :func:`case_jobs` (every case in run order), then those of
    :func:`rest_jobs`, drawn one after the other.
    """
    out = Path(out)
    jobs = [job for case in run.case_names for job in case_jobs(run, case, out)]
    jobs += rest_jobs(run, metrics, out)
    if jobs:
        out.mkdir(parents=True, exist_ok=True)
    written: list[Path] = []
    for job in jobs:
        if progress is not None:
            progress(job.name)
        if (path := job.draw()) is not None:
            written.append(path)
    return written


def case_jobs(run: Any, case: str, out: Path) -> list[FigureJob]:
    """The figures that need ``case``'s rows alone, drawable as soon as its file is complete.

    ``ground_motion.png`` with the run's first case and the case's time history
    (for up to :data:`ALL_STOREYS_LIMIT` storeys, which show every storey; a taller
    building's time history picks its largest-drift storey from the metrics and is
    one of :func:`rest_jobs`).
    """
    floors = list(run.meta.get("floors", []))
    cases = list(run.case_names)
    if not floors or case not in cases:
        return []
    out = Path(out)
    jobs = []
    if case == cases[0]:
        jobs.append(FigureJob("ground_motion.png", functools.partial(_ground_figure, run, case, out)))
    if len(floors) <= ALL_STOREYS_LIMIT:
        jobs.append(_time_history_job(run, None, out, floors, cases, case))
    return jobs


def rest_jobs(run: Any, metrics: pd.DataFrame | None, out: Path) -> list[FigureJob]:
    """The figures that need every case or the metrics (the thesis figures, envelopes, ...)."""
    floors = list(run.meta.get("floors", []))
    cases = list(run.case_names)
    if not floors or not cases:
        return []
    out = Path(out)
    n = len(floors)
    jobs = []
    if n > ALL_STOREYS_LIMIT:
        jobs += [_time_history_job(run, metrics, out, floors, cases, case) for case in cases]
    jobs += _thesis_jobs(run, metrics, out, floors, cases)
    if metrics is None or metrics.empty:
        return jobs
    jobs.append(FigureJob("envelopes.png", functools.partial(_envelopes_figure, metrics, out, n, cases), 2))
    hcases = [c for c in ("passive", "passive-on", "semi-active") if c in cases]
    hcases += [c for c in cases if c not in _BASE][:1]
    if hcases:
        draw = functools.partial(_hysteresis_figure, run, metrics, out, floors, cases, hcases)
        jobs.append(FigureJob("hysteresis.png", draw, 2 * len(hcases)))
    ctrls = {
        str(d["plant"]): (name, float(d["beta"]))
        for name, d in (run.designs or {}).items()
        if isinstance(d, dict) and "beta" in d and "plant" in d
    }
    scase = next(
        (c for c in ("semi-active", *cases) if c in cases and c not in ("no damper", "passive")), None
    )
    if ctrls and scase is not None:
        draw = functools.partial(_sliding_figure, run, metrics, out, floors, cases, scase, ctrls)
        jobs.append(FigureJob("sliding.png", draw, 3))
    return jobs


def _time_history_job(
    run: Any, metrics: pd.DataFrame | None, out: Path, floors: list[str], cases: list[str], case: str
) -> FigureJob:
    name = f"time_history_{cases.index(case):02d}_{_slug(case)}.png"
    draw = functools.partial(_time_history_figure, run, metrics, out, floors, case, name)
    return FigureJob(name, draw, 3)  # five panels


def _ground_figure(run: Any, case: str, out: Path) -> Path | None:
    """``ground_motion.png``: the record in m/s2 and g (None when it is not recorded)."""
    ground = "ground.value"
    g = _read(run, case, [ground])
    if ground not in g:
        return None
    fig, ax = plt.subplots(figsize=(8, 2.8))
    ax.plot(g["time"], g[ground], lw=0.6, color="k")
    ax.set_xlabel("time [s]")
    ax.set_ylabel("ground acceleration [m/s2]")
    peak = float(np.max(np.abs(g[ground])))
    ax.set_title(f"Ground motion (peak {peak:.3g} m/s2 = {peak / G:.3f} g)")
    sec = ax.secondary_yaxis("right", functions=(lambda a: a / G, lambda a: a * G))
    sec.set_ylabel("[g]")
    ax.grid(alpha=0.3)
    return _save(fig, out / "ground_motion.png", bottom=0.17, top=0.88, right=0.9)


def _time_history_figure(
    run: Any, metrics: pd.DataFrame | None, out: Path, floors: list[str], case: str, name: str
) -> Path | None:
    """One case's time histories: ground, displacement, drift, damper force (and command if used).

    Cases with the same panels and storeys share one figure (:func:`.plotting.template`):
    only the lines' data, the fault marks and the title change from one to the next.
    """
    n = len(floors)
    ground = "ground.value"
    shown = shown_storeys(n, metrics, case)
    faults = _faults(run, case)
    cols = [ground]
    for s in shown:
        cols += [f"{floors[s - 1]}.{v}" for v in ("x", "drift", "f", "u")]
    df = _read(run, case, cols)
    has_u = any(f"{floors[s - 1]}.u" in df and np.any(df[f"{floors[s - 1]}.u"] != 0) for s in shown)
    t = df["time"].to_numpy()
    drawn: dict[str, list[tuple[str, str]]] = {"ground": [(ground, "")] if ground in df else []}
    data = {ground: df[ground].to_numpy()} if ground in df else {}
    for what in ("x", "drift", "f", "u") if has_u else ("x", "drift", "f"):
        scale = _TH_PANELS[what][0]
        drawn[what] = []
        for s in shown:
            c = f"{floors[s - 1]}.{what}"
            if c in df:
                drawn[what].append((c, f"storey {s}" if what in ("drift", "f", "u") else f"floor {s}"))
                data[c] = df[c].to_numpy() * scale
    panels = [what for what, lines in drawn.items() if lines]  # a signal not recorded: no panel
    if not panels:
        return None
    height = 1.9 * len(panels) + 0.6

    def make() -> Template:
        from matplotlib.figure import Figure

        fig = Figure(figsize=(9, height))
        tpl = Template(fig, fig.subplots(len(panels), 1, sharex=True, squeeze=False)[:, 0])
        for ax, what in zip(tpl.axes, panels, strict=True):
            for c, lab in drawn[what]:
                style = {"lw": 0.5, "color": "k"} if what == "ground" else {"lw": 0.6, "label": lab}
                tpl.lines[c] = ax.plot(t, data[c], **style)[0]
            ax.set_ylabel(_TH_PANELS[what][1])
            if what != "ground":
                ax.legend(loc="upper right", fontsize=7, ncol=min(len(shown), 6))
            ax.grid(alpha=0.3)
        tpl.axes[-1].set_xlabel("time [s]")
        return tpl

    key = ("time history", n, tuple(panels), tuple(shown), tuple(data))
    tpl, new = template(key, make)
    if not new:
        refill(tpl, t, data)
    tpl.marks += _mark_faults(tpl.axes, faults)
    which = "every storey" if len(shown) == n else f"storeys {', '.join(map(str, shown))} of {n}"
    title = f"{case}: time histories ({which})"
    if faults:
        title += "\nfault onset (dashed): " + "; ".join(_fault_text(f) for f in faults)
    tpl.fig.suptitle(title, fontsize=11)
    top = 1 - (0.75 if faults else 0.5) / height
    return _save(tpl.fig, out / name, close=False, hspace=0.15, top=top, bottom=0.6 / height)


#: the time histories' panels: scale of the recorded value, axis label
_TH_PANELS = {
    "ground": (1.0, "ground acc.\n[m/s2]"),
    "x": (100.0, "displacement\nrel. ground [cm]"),
    "drift": (100.0, "storey drift\n[cm]"),
    "f": (1e-3, "damper force\n[kN]"),
    "u": (1.0, "damper command\nu [V]"),
}


def _envelopes_figure(metrics: pd.DataFrame, out: Path, n: int, cases: list[str]) -> Path | None:
    """``envelopes.png``: peak drift ratio, displacement and acceleration over height, per case."""
    quantities = [
        ("peak_drift_ratio_m_per_m", 100.0, "peak drift ratio [%]"),
        ("peak_displacement_m", 100.0, "peak displacement\nrel. ground [cm]"),
        ("peak_abs_accel_m_s2", 1.0, "peak absolute\nacceleration [m/s2]"),
    ]
    quantities = [q for q in quantities if q[0] in metrics and metrics[q[0]].notna().any()]
    if not quantities:  # no storey criteria (the drifts were not recorded)
        return None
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
    return _save(fig, out / "envelopes.png", wspace=0.08, bottom=0.85 / fig.get_figheight(), left=0.08)


def _hysteresis_figure(
    run: Any, metrics: pd.DataFrame, out: Path, floors: list[str], cases: list[str], hcases: list[str]
) -> Path | None:
    """``hysteresis.png``: damper force against stroke and stroke rate on a few storeys."""
    n = len(floors)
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
            # the damper's stroke and rate: the storey's drift and the floors' relative velocity
            # (drift geometry), or the floor's own motion; left out unless every signal was recorded
            need = [f"{fl}.f", f"{fl}.drift", f"{fl}.v", *([f"{below}.v"] if below else [])]
            if not geometry_drift:
                need = [f"{fl}.f", f"{fl}.x", f"{fl}.v"]
            if any(c not in df for c in need):
                continue
            if geometry_drift:
                stroke = df[f"{fl}.drift"]
                rate = df[f"{fl}.v"] - (df[f"{below}.v"] if below else 0.0)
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
        if axes[r, 1].get_lines():
            axes[r, 1].legend(fontsize=7)
    if not any(ax.get_lines() for ax in axes.ravel()):  # no damper force recorded
        plt.close(fig)
        return None
    fig.suptitle("MR damper hysteresis (Eqs. 3-78, 3-79)")
    return _save(
        fig,
        out / "hysteresis.png",
        hspace=0.45,
        wspace=0.28,
        left=0.09,
        bottom=0.6 / fig.get_figheight(),
        top=1 - 0.45 / fig.get_figheight(),
    )


def _sliding_figure(
    run: Any,
    metrics: pd.DataFrame,
    out: Path,
    floors: list[str],
    cases: list[str],
    scase: str,
    ctrls: dict[str, tuple[str, float]],
) -> Path | None:
    """``sliding.png``: ``|sigma| / beta`` of one case and the fraction of steps inside the layer."""
    n = len(floors)
    shown = [s for s in _shown_floors(n, metrics, scase) if floors[s - 1] in ctrls]
    cols = [f"{ctrls[floors[s - 1]][0]}.sigma" for s in shown]
    df = _read(run, scase, cols)
    if not any(c in df for c in cols):  # no sliding variable recorded
        return None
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
    return _save(
        fig,
        out / "sliding.png",
        hspace=0.45,
        left=0.09,
        bottom=0.55 / fig.get_figheight(),
        top=1 - 0.4 / fig.get_figheight(),
    )


_ORD = {1: "1st", 2: "2nd", 3: "3rd"}
_LABEL = {"no damper": "no control", "passive": "passive actuator", "semi-active": "u_LMI + u_ISM"}
_FORCE_FIGURES = (
    ("3-11", "semi-active", "1st floor control force with no faults"),
    ("3-12", "70% fault floor 1", "1st floor actuator force with 70% actuator fault"),
)


def _thesis_jobs(
    run: Any, metrics: pd.DataFrame | None, out: Path, floors: list[str], cases: list[str]
) -> list[FigureJob]:
    """Figs. 3-7 ... 3-16 of the thesis for its 3-storey building (section 3.4), where the cases exist."""
    if len(floors) != 3:
        return []
    jobs: list[FigureJob] = []
    base = [c for c in ("no damper", "passive", "semi-active") if c in cases]
    if len(base) == 3:
        for i in (1, 2, 3):
            name = f"fig3-{6 + i:02d}_floor{i}_displacement.png"
            draw = functools.partial(_displacement_figure, run, out / name, floors, base, i)
            jobs.append(FigureJob(name, draw))
    peak = metrics is not None and "peak_displacement_m" in metrics
    peak = peak and bool(metrics["peak_displacement_m"].notna().any())
    if peak and len(base) == 3:
        title = "Maximum inter-floor displacements without fault"
        jobs.append(_bars_job(metrics, out, "3-10", "fig3-10_peak_displacement_no_fault.png", title, base,
                              [_LABEL[c] for c in base]))  # fmt: skip
    for num, case, title in _FORCE_FIGURES:
        if case in cases:
            name = f"fig{num}_floor1_damper_force_{_slug(case)}.png"
            draw = functools.partial(_force_figure, run, out / name, floors, case, num, title)
            jobs.append(FigureJob(name, draw))
    if peak:
        for case, (num, title) in THESIS_FIGURES.items():
            shown = [c for c in ("no damper", "passive") if c in cases]
            if case in cases and shown:
                jobs.append(_bars_job(metrics, out, num, f"fig{num}_peak_displacement_{_slug(case)}.png",
                                      f"Maximum inter-floor displacement: {title}", [*shown, case],
                                      [*(_LABEL[c] for c in shown), f"u_LMI + u_ISM, {case}"]))  # fmt: skip
    return jobs


def _displacement_figure(run: Any, path: Path, floors: list[str], base: list[str], i: int) -> Path | None:
    """Figs. 3-7 ... 3-9: floor ``i``'s displacement without control, passive and with ISMC."""
    fl, num = floors[i - 1], f"3-{6 + i}"
    frames = {c: _read(run, c, [f"{f}.x" for f in floors]) for c in base}  # every floor: read once
    if not any(f"{fl}.x" in df for df in frames.values()):
        return None
    fig, ax = plt.subplots(figsize=(9, 3.4))
    for c, df in frames.items():
        if f"{fl}.x" in df:
            ax.plot(df["time"], df[f"{fl}.x"] * 100, lw=0.6, label=_LABEL[c])
    ax.set_xlabel("time [s]")
    ax.set_ylabel("displacement rel. ground [cm]")
    ax.set_title(f"Fig. {num}: {_ORD[i]} floor displacements")
    ax.legend(fontsize=8, loc="upper right")
    ax.grid(alpha=0.3)
    return _save(fig, path, bottom=0.15, top=0.9, left=0.09)


def _force_figure(run: Any, path: Path, floors: list[str], case: str, num: str, title: str) -> Path | None:
    """Figs. 3-11, 3-12: the floor-1 damper force of one case."""
    df = _read(run, case, [f"{floors[0]}.f"])
    if f"{floors[0]}.f" not in df:
        return None
    fig, ax = plt.subplots(figsize=(9, 3.4))
    ax.plot(df["time"], df[f"{floors[0]}.f"] / 1e3, lw=0.6, color="C2")
    _mark_faults(ax, _faults(run, case))
    ax.set_xlabel("time [s]")
    ax.set_ylabel("damper force [kN]")
    ax.set_title(f"Fig. {num}: {title} ({case})")
    ax.grid(alpha=0.3)
    return _save(fig, path, bottom=0.15, top=0.9, left=0.09)


def _bars_job(
    metrics: pd.DataFrame, out: Path, num: str, name: str, title: str, shown: list[str], labels: list[str]
) -> FigureJob:
    return FigureJob(name, functools.partial(_bars_figure, metrics, out / name, num, title, shown, labels))


def _bars_figure(
    metrics: pd.DataFrame, path: Path, num: str, title: str, shown: list[str], labels: list[str]
) -> Path:
    """Figs. 3-10, 3-13 ... 3-16: peak displacement of each floor, cases side by side."""
    fig, ax = plt.subplots(figsize=(7, 3.8))
    width = 0.8 / len(shown)
    for j, (c, lab) in enumerate(zip(shown, labels, strict=True)):
        m = metrics[metrics["case"] == c].sort_values("storey")
        ax.bar(m["storey"] + (j - (len(shown) - 1) / 2) * width, m["peak_displacement_m"] * 100, width,
               label=lab)  # fmt: skip
    ax.set_xticks([1, 2, 3], [f"floor {i}" for i in (1, 2, 3)])
    ax.set_ylabel("peak displacement\nrel. ground [cm]")
    sub = "maximum displacement of each floor from the datum, reading R3.9"
    ax.set_title(f"Fig. {num}: {title}\n({sub})", fontsize=10)
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3, axis="y")
    return _save(fig, path, bottom=0.1, top=0.85, left=0.13)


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
