"""Run every case of a system and write the results to a folder.

Writes ``results.parquet`` (one row per communication step and case: ``time``,
``<instance>.<variable>`` columns, ``case``), ``gains.json`` (the designs),
``metrics.csv`` (building systems: per case and floor), ``figures/*.png`` and
``run.json`` (what ran, timings, status). Each case is written to
``cases/<n>.parquet`` as soon as it finishes, and a failing case writes its
partial rows before the error propagates, so a failed run keeps what it
computed.
"""

from __future__ import annotations

import json
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import pandas as pd

from decosim.assembly import assemble
from decosim.errors import SimulationError
from decosim.master import Master
from decosim.results import RunResult, building_metrics, to_frame
from decosim.system import SystemSpec

__all__ = ["ExperimentResult", "run_system"]


@dataclass(frozen=True)
class ExperimentResult:
    """What :func:`run_system` produced."""

    out: Path
    frame: pd.DataFrame
    metrics: pd.DataFrame | None
    figures: tuple[Path, ...]
    runs: tuple[RunResult, ...]


def _write_json(path: Path, data: object) -> None:
    path.write_text(json.dumps(data, indent=2, default=str))


def run_system(
    system: SystemSpec,
    out: Path,
    *,
    cases: list[str] | None = None,
    figures: bool = True,
    progress: bool = True,
    log: Callable[[str], None] = print,
) -> ExperimentResult:
    """Assemble, run each case, and write everything into ``out``.

    Parameters
    ----------
    system : SystemSpec
        The system (from :func:`decosim.system.load_system` or an example).
    out : Path
        Output folder (created).
    cases : list of str, optional
        Only these cases (default: all).
    figures : bool
        Write PNG figures.
    progress : bool
        Show a progress bar (tqdm) on standard error.
    """
    out = Path(out)
    (out / "cases").mkdir(parents=True, exist_ok=True)
    selected = [c for c in system.cases if cases is None or c.name in cases]
    if cases is not None:
        unknown = set(cases) - {c.name for c in system.cases}
        if unknown:
            from decosim.errors import ConfigError

            raise ConfigError(f"unknown case(s) {sorted(unknown)}; known: {[c.name for c in system.cases]}")
    t_start = time.perf_counter()
    status: dict[str, object] = {"system": system.name, "source": str(system.source), "cases": {}}
    asm = assemble(system)
    _write_json(out / "gains.json", asm.designs)
    runs: list[RunResult] = []
    master = Master(
        asm.units,
        system.connections,
        system.step,
        system.scheme,
        system.record,
        system.inputs,
        engine=system.engine,
    )
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=len(selected) * system.n_steps, unit="step", unit_scale=True, leave=True)
    try:
        for i, case in enumerate(selected):
            if bar is not None:
                bar.set_description(case.name)
            done = [0]

            def hook(k: int, n: int, done: list[int] = done) -> None:
                if bar is not None:
                    bar.update(k - done[0])
                done[0] = k

            t0 = time.perf_counter()
            try:
                res = master.run(system.stop, case, system.faults, progress=hook)
            except SimulationError as exc:
                partial = exc.partial
                if isinstance(partial, RunResult):
                    partial.to_pandas().to_parquet(out / "cases" / f"{i:02d}.parquet")
                    runs.append(partial)
                    to_frame(runs).to_parquet(out / "results.parquet")
                status["cases"][case.name] = {"completed": False, "error": str(exc)}  # type: ignore[index]
                _write_json(out / "run.json", status)
                raise
            res.to_pandas().to_parquet(out / "cases" / f"{i:02d}.parquet")
            runs.append(res)
            status["cases"][case.name] = {  # type: ignore[index]
                "completed": True,
                "seconds": round(time.perf_counter() - t0, 3),
                "steps": system.n_steps,
            }
    finally:
        if bar is not None:
            bar.close()
        master.terminate()
    frame = to_frame(runs)
    frame.to_parquet(out / "results.parquet")
    metrics = None
    figs: tuple[Path, ...] = ()
    floors = list(system.meta.get("floors", []))
    if floors and all(f"{fl}.drift" in frame for fl in floors):
        sliding = {d["plant"]: (name, d["beta"]) for name, d in asm.designs.items() if "beta" in d}
        metrics = building_metrics(frame, floors, sliding)
        metrics.to_csv(out / "metrics.csv", index=False)
        if figures:
            from decosim.plots import building_figures

            figs = tuple(building_figures(frame, metrics, floors, out / "figures"))
    status["seconds"] = round(time.perf_counter() - t_start, 3)
    _write_json(out / "run.json", status)
    return ExperimentResult(out, frame, metrics, figs, tuple(runs))
