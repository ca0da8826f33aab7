r"""Decentralised ILC on the section 2.7.3 building, every trial a decosim co-simulation.

Each trial runs the three storey FMUs from rest through the same window of El
Centro 1940 (a repeated ground-motion window); storey ``i`` has a local damper
``u_fb,i = k_v * drift_velocity_i`` (an ``lti`` unit, sampled) and its learned
feedforward ``u_ff,i`` (a ``record`` unit reading a CSV written for the trial),
added by a ``sum`` unit. The learning output is the storey's drift velocity
(``C_i B_i = -1/m != 0``; the drift itself has ``C_i B_i = 0``), the desired
output 0: the learning removes the ground motion's effect (reading R2.9).
The system uses ``inputs = "hold"``, so the co-simulation is the zero-order-hold
loop that :func:`decosim.design.ilc.sampled_loop` discretises.

:func:`ilc_building` is the example ``building-ilc``: it learns (the error norm
of each trial goes into ``meta.ilc``) and returns a system with the cases
``trial 1`` (no feedforward) and ``trial <n>`` (the learned one).
"""

from __future__ import annotations

import copy
import hashlib
import json
import shutil
import tempfile
import weakref
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from decosim.design.ilc import IlcResult, SampledLoop, learn, sampled_loop

__all__ = [
    "FEEDBACK",
    "GAMMA",
    "CosimTrial",
    "ilc_building",
    "ilc_table",
]

#: Local damper gain k_v [N s/m] and learning gain Gamma_i [N s/m] (reading R2.9).
FEEDBACK, GAMMA = 2.5e6, -2.0e6


def _base(stop: float, step: float, record: str, scale: float) -> dict[str, Any]:
    from decosim.families.two_level.system import ch2_building

    return ch2_building(stop=stop, step=step, scale=scale, record=record, cases="basic", hinf=False)


def ilc_table(
    feedforward: Sequence[str | Path] | None,
    *,
    stop: float = 3.0,
    step: float = 1e-3,
    feedback: float = FEEDBACK,
    record: str = "builtin:elcentro-1940-ns",
    scale: float = 1.0,
    name: str = "building-ilc",
) -> dict[str, Any]:
    """The trial system: storey FMUs, ground record, local dampers and feedforward records.

    ``feedforward`` names one two-column CSV (time, force [N]) per storey, or
    ``None`` for none (the ``ilc<i>`` units are then left out).
    """
    t = _base(stop, step, record, scale)
    floors: list[str] = list(t["meta"]["floors"])
    names = {"ground", *floors}
    comps = [c for c in t["components"] if c["name"] in names]
    conns = [
        c for c in t["connections"] if c["from"].split(".")[0] in names and c["to"].split(".")[0] in names
    ]
    for i, f in enumerate(floors):
        k = i + 1
        if i == 0:
            comps.append({"name": "fb1", "type": "lti", "K": [[feedback]], "inputs": ["v"]})
        else:
            gain = [[feedback, -feedback]]
            comps.append({"name": f"fb{k}", "type": "lti", "K": gain, "inputs": ["v", "v_below"]})
            conns.append({"from": f"{floors[i - 1]}.v", "to": f"fb{k}.v_below"})
        conns += [{"from": f"{f}.v", "to": f"fb{k}.v"}, {"from": f"fb{k}.u", "to": f"act{k}.fb"},
                  {"from": f"act{k}.y", "to": f"{f}.u"}]  # fmt: skip
        inputs = ["fb"]
        if feedforward is not None:
            comps.append({"name": f"ilc{k}", "type": "record", "record": str(feedforward[i])})
            conns.append({"from": f"ilc{k}.value", "to": f"act{k}.ilc"})
            inputs.append("ilc")
        comps.append({"name": f"act{k}", "type": "sum", "inputs": inputs})
    meta = {key: v for key, v in t["meta"].items() if key in ("kind", "floors", "damper_geometry", "profile",
                                                                "masses_kg", "storey_heights_m")}  # fmt: skip
    meta.update(family="two_level", method="ilc", feedback_Ns_per_m=float(feedback),
                readings=["R2.1", "R2.2", "R2.9"])  # fmt: skip
    sim = dict(t["simulation"], inputs="hold")
    signals = ["ground.value"] + [f"{f}.{s}" for f in floors for s in ("v", "drift", "u")]
    return {"name": name, "simulation": sim, "components": comps, "connections": conns,
            "cases": [{"name": "trial"}], "record": {"signals": signals}, "meta": meta}  # fmt: skip


def _write_csv(path: Path, t: np.ndarray, u: np.ndarray) -> Path:
    lines = ["time,u"] + [f"{a!r},{b!r}" for a, b in zip(t.tolist(), u.tolist(), strict=True)]
    path.write_text("\n".join(lines) + "\n")
    return path


class CosimTrial:
    """One ILC trial = one decosim co-simulation of :func:`ilc_table` (callable: ``u -> y``).

    ``u`` and ``y`` are ``n x 3`` on the grid ``k * step`` (``n = stop / step + 1``);
    ``y`` are the drift velocities ``v_i - v_{i-1}``. The CSVs go into ``folder``
    (a temporary folder when None, removed when the trial is).
    """

    def __init__(self, folder: Path | None = None, *, engine: str = "auto", **table: Any) -> None:
        if folder is None:  # a folder of its own, removed with the trial
            folder = Path(tempfile.mkdtemp(prefix="decosim-ilc-"))
            weakref.finalize(self, shutil.rmtree, folder, True)
        self.folder = Path(folder)
        self.folder.mkdir(parents=True, exist_ok=True)
        self.table_options = table
        self.engine = engine
        self.files = [self.folder / f"u{i + 1}.csv" for i in range(3)]
        probe = ilc_table(self.files, **table)
        sim = probe["simulation"]
        self.step, self.stop = float(sim["step"]), float(sim["stop"])
        self.time = np.arange(round(self.stop / self.step) + 1) * self.step
        self.floors: list[str] = list(probe["meta"]["floors"])
        self.runs = 0

    def _run(self, table: dict[str, Any]) -> tuple[Any, Any]:
        from decosim.assembly import assemble
        from decosim.master import Master
        from decosim.system import parse_system

        system = parse_system(table)
        asm = assemble(system)
        with Master(asm.units, system.connections, system.step, system.scheme, system.record, system.inputs,
                    engine=self.engine, controller_outputs=system.controller_outputs) as m:  # fmt: skip
            res = m.run(system.stop, system.cases[0], system.faults)
        return asm, res

    def __call__(self, u: np.ndarray) -> np.ndarray:
        for i, p in enumerate(self.files):
            _write_csv(p, self.time, np.asarray(u, float)[:, i])
        _, res = self._run(ilc_table(self.files, **self.table_options))
        self.runs += 1
        v = np.column_stack([np.asarray(res[f"{f}.v"], float) for f in self.floors])
        return np.diff(np.column_stack([np.zeros(len(v)), v]), axis=1)

    def loop(self) -> tuple[SampledLoop, np.ndarray]:
        """The sampled loop of the FMUs' own linearisation (with the dampers) and the ground samples."""
        from decosim.kinds.lqr_local import floor_chain
        from decosim.records import load_record

        opts = {k: v for k, v in self.table_options.items() if k in ("stop", "step", "record", "scale")}
        table = ilc_table(None, **opts)
        from decosim.assembly import assemble
        from decosim.system import parse_system

        asm = assemble(parse_system(table))
        model = floor_chain("ilc", self.floors, {u.name: u for u in asm.units})
        n = len(self.floors)
        C = np.zeros((n, 2 * n))
        C[np.arange(n), 2 * np.arange(n) + 1] = 1.0
        fb = float(self.table_options.get("feedback", FEEDBACK))
        loop = sampled_loop(model["A"], model["B"], model["E"], C, self.step, (1,) * n, feedback=fb * C)
        rec = load_record(str(self.table_options.get("record", "builtin:elcentro-1940-ns")), None,
                          float(self.table_options.get("scale", 1.0)))  # fmt: skip
        ag = np.interp(self.time, np.asarray(rec.time, float), np.asarray(rec.values, float), right=0.0)
        return loop, ag


def run_learning(
    trial: CosimTrial,
    gamma: float = GAMMA,
    trials: int = 11,
    progress: Callable[[int, float], None] | None = None,
) -> IlcResult:
    """Eq. 2-25 through ``trial`` with ``Gamma_i = gamma`` on every storey, checked first on
    the FMUs' sampled linearisation (:func:`decosim.design.ilc.check_convergence`)."""
    loop, _ = trial.loop()
    n = len(trial.floors)
    return learn(trial, [np.array([[gamma]])] * n, len(trial.time), trial.step, (1,) * n,
                 trials=trials, loop=loop, progress=progress)  # fmt: skip


def ilc_building(*, trials: int = 10, stop: float = 3.0, gamma: float = GAMMA, feedback: float = FEEDBACK,
                 folder: Path | None = None) -> dict[str, Any]:  # fmt: skip
    """The example ``building-ilc``: learn over ``trials`` co-simulated trials, then the system
    with the cases ``trial 1`` and ``trial <trials + 1>`` (the learned feedforward).

    The learned feedforward is written to ``folder`` (default
    ``$DECOSIM_CACHE/ilc/<key>``, the key hashing the options).
    """
    from decosim.design.cache import cache_folder

    opts = {"stop": stop, "feedback": feedback}
    key = hashlib.sha256(json.dumps({**opts, "gamma": gamma, "trials": trials}).encode()).hexdigest()[:16]
    out = Path(folder) if folder is not None else cache_folder().parent / "ilc" / key
    trial = CosimTrial(out, **opts)
    res = run_learning(trial, gamma, trials)
    for i, p in enumerate(trial.files):
        _write_csv(p, trial.time, res.u[:, i])
    table = ilc_table(trial.files, **opts)
    last = f"trial {trials + 1}"
    table["cases"] = [{"name": "trial 1", "disable": ["ilc1", "ilc2", "ilc3"]}, {"name": last}]
    cond = res.condition
    table["meta"]["ilc"] = {
        "error_norm": [float(v) for v in res.error_norm],
        "gamma_Ns_per_m": float(gamma),
        "local": [float(v) for v in cond.local] if cond else [],
        "lifted": float(cond.lifted) if cond else None,
        "monotone": float(cond.monotone) if cond else None,
        "learned_case": last,
    }
    return copy.deepcopy(table)


# ----------------------------------------------------------------------------------
# metrics, figures and table of a building-ilc run
# ----------------------------------------------------------------------------------
def _velocities(run: Any, case: str) -> tuple[np.ndarray, np.ndarray]:
    floors = list(run.meta["floors"])
    df = run.read_case(case, [f"{f}.v" for f in floors])
    v = np.column_stack([df[f"{f}.v"].to_numpy(float) for f in floors])
    return df["time"].to_numpy(float), np.diff(np.column_stack([np.zeros(len(v)), v]), axis=1)


def ilc_metrics(run: Any) -> Any:
    """Per case and storey: RMS and peak drift velocity, peak drift and peak actuator force."""
    import pandas as pd

    floors = list(run.meta["floors"])
    rows = []
    for case in run.case_names:
        t, dv = _velocities(run, case)
        df = run.read_case(case, [f"{f}.{s}" for f in floors for s in ("drift", "u")])
        h = float(t[1] - t[0]) if len(t) > 1 else 0.0
        for i, f in enumerate(floors):
            rows.append({"case": case, "storey": i + 1,
                         "error_norm_m_per_s_sqrt_s": float(np.sqrt((dv**2).sum() * h)),
                         "rms_drift_velocity_m_per_s": float(np.sqrt((dv[:, i] ** 2).mean())),
                         "peak_drift_m": float(np.abs(df[f"{f}.drift"]).max()),
                         "peak_force_N": float(np.abs(df[f"{f}.u"]).max())})  # fmt: skip
    return pd.DataFrame(rows)


def ilc_figures(run: Any, out: Path, progress: Callable[[str], None] | None = None) -> list[Path]:
    """``ilc_error_norm.png`` (error norm per trial) and ``ilc_drift_velocity.png``."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from decosim.families.plotting import save_figure

    info = run.meta.get("ilc", {})
    norms = list(info.get("error_norm", []))
    last = info.get("learned_case")
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    paths = []
    if progress is not None:
        progress("ilc_error_norm.png")
    fig, ax = plt.subplots(figsize=(7, 4))
    ax.semilogy(np.arange(1, len(norms) + 1), norms, "o-", label="learning trials (co-simulated)")
    if last in run.case_names:
        t, dv = _velocities(run, last)
        n = float(np.sqrt((dv**2).sum() * (t[1] - t[0])))
        ax.semilogy([len(norms) + 1], [n], "s", color="C3", label=f"{last} (this run)")
    if norms:
        ax.axhline(0.01 * norms[0], color="0.5", ls="--", lw=0.8, label="1 % of trial 1")
    ax.set_xlabel("trial k")
    ax.set_ylabel("||e^k|| (drift velocities) [m/s s^0.5]")
    ax.set_title("Eq. 2-25: error norm per trial")
    ax.legend()
    fig.tight_layout()
    paths.append(out / "ilc_error_norm.png")
    save_figure(fig, paths[-1], dpi=100)
    cases = [c for c in ("trial 1", last) if c in run.case_names]
    if cases:
        if progress is not None:
            progress("ilc_drift_velocity.png")
        floors = list(run.meta["floors"])
        fig, axes = plt.subplots(len(floors), 1, figsize=(7, 6), sharex=True)
        for c in cases:
            t, dv = _velocities(run, c)
            for i, ax in enumerate(np.atleast_1d(axes)):
                ax.plot(t, dv[:, i], lw=0.8, label=c)
                ax.set_ylabel(f"storey {i + 1} [m/s]")
        np.atleast_1d(axes)[0].legend()
        np.atleast_1d(axes)[-1].set_xlabel("time [s]")
        fig.suptitle("drift velocity: first trial and learned feedforward")
        fig.tight_layout()
        paths.append(out / "ilc_drift_velocity.png")
        save_figure(fig, paths[-1], dpi=100)
    return paths


def ilc_table_text(metrics: Any) -> str:
    """Error norm and peak force per case."""
    lines = ["case | error norm [m/s s^0.5] | peak drift per storey [mm] | peak force per storey [kN]",
             "--- | --- | --- | ---"]  # fmt: skip
    for case, g in metrics.groupby("case", sort=False):
        drift = ", ".join(f"{v * 1e3:.3f}" for v in g["peak_drift_m"])
        force = ", ".join(f"{v / 1e3:.1f}" for v in g["peak_force_N"])
        lines.append(f"{case} | {g['error_norm_m_per_s_sqrt_s'].iloc[0]:.3g} | {drift} | {force}")
    return "\n".join(lines)
