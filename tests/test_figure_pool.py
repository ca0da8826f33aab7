"""Figures drawn by forked workers beside the run: the same files as one process draws, none lost."""

from __future__ import annotations

import json
import os
from pathlib import Path

import pytest

from decosim import figure_pool
from decosim.experiment import run_system
from decosim.families.building import BuildingFamily, building_system
from decosim.families.building.figures import draw_figures
from decosim.family import FigureJob
from decosim.rundir import open_run
from decosim.system import parse_system


def test_a_run_s_figures_from_the_workers_are_those_one_process_draws(tmp_path: Path) -> None:
    table = building_system(3, stop=0.4, cases="thesis")
    res = run_system(parse_system(table), tmp_path / "run", progress=False, log=lambda s: None)
    got = {p.name: p.read_bytes() for p in res.figures}
    # the reference: the same folder drawn by this process, one figure after the other
    run = open_run(tmp_path / "run")
    ref = draw_figures(run, BuildingFamily().metrics(run), tmp_path / "serial")
    assert [p.name for p in res.figures] == [p.name for p in ref]  # same figures, same order
    assert len(ref) > 10 and any(n.startswith("time_history_") for n in got)
    for p in ref:
        assert got[p.name] == p.read_bytes(), p.name  # the same pixels
    info = json.loads((tmp_path / "run" / "run.json").read_text())
    assert info["files"]["figures"] == [f"figures/{p.name}" for p in ref]
    assert not [e for e in os.listdir(tmp_path / "run") if e.startswith(".figures")]


class _Family:
    """Jobs that write their name into a file, and say which process drew them."""

    def __init__(self, parent: int, die_in_worker: str | None = None, fail: str | None = None) -> None:
        self.parent, self.die, self.fail = parent, die_in_worker, fail

    def _job(self, out: Path, name: str) -> FigureJob:
        def draw() -> Path:
            if name == self.die and os.getpid() != self.parent:
                os._exit(3)  # a worker dies in the middle of its job
            if name == self.fail:
                raise ValueError(f"cannot draw {name}")
            path = out / name
            path.write_text(f"{name} {'parent' if os.getpid() == self.parent else 'worker'}")
            return path

        return FigureJob(name, draw)

    def case_jobs(self, run, case: str, out: Path) -> list[FigureJob]:
        return [self._job(out, f"{case}.txt")]

    def rest_jobs(self, run, metrics, out: Path) -> list[FigureJob]:
        return [self._job(out, f"rest{i}-{metrics}.txt") for i in range(5)]


def _folder(tmp_path: Path) -> tuple[Path, Path]:
    (tmp_path / "run.json").write_text(json.dumps({"status": "running", "cases": {}}))
    staging = tmp_path / "staging"
    staging.mkdir()
    return tmp_path, staging


def _pool_names(family: _Family, tmp_path: Path) -> tuple[list[str], dict[str, str]]:
    folder, staging = _folder(tmp_path)
    pool = figure_pool.start(family, folder, staging)
    assert pool is not None
    seen: list[str] = []
    try:
        for case in ("a", "b", "c"):
            pool.case_done(case)
        paths = pool.finish("m", seen.append)
    finally:
        pool.close()
    assert sorted(seen) == sorted(p.name for p in paths)  # progress named every figure once
    return [p.name for p in paths], {p.name: p.read_text().split()[1] for p in paths}


def test_every_job_is_drawn_once_in_job_order_by_the_workers(tmp_path: Path) -> None:
    names, who = _pool_names(_Family(os.getpid()), tmp_path)
    assert names == ["a.txt", "b.txt", "c.txt"] + [f"rest{i}-m.txt" for i in range(5)]
    assert set(who.values()) == {"worker"}


def test_the_jobs_of_a_worker_that_died_are_drawn_by_the_run_s_process(tmp_path: Path) -> None:
    names, who = _pool_names(_Family(os.getpid(), die_in_worker="b.txt"), tmp_path)
    assert names == ["a.txt", "b.txt", "c.txt"] + [f"rest{i}-m.txt" for i in range(5)]
    assert who["b.txt"] == "parent"  # nothing lost to the dead worker
    assert who["a.txt"] == "worker"


def test_a_job_s_exception_is_raised_in_the_run_s_process(tmp_path: Path) -> None:
    folder, staging = _folder(tmp_path)
    pool = figure_pool.start(_Family(os.getpid(), fail="rest2-m.txt"), folder, staging)
    assert pool is not None
    try:
        pool.case_done("a")
        with pytest.raises(ValueError, match=r"cannot draw rest2-m\.txt"):
            pool.finish("m")
    finally:
        pool.close()
    assert pool.pids == []  # collected


def test_families_without_jobs_draw_in_the_run_s_process(tmp_path: Path) -> None:
    class Plain:
        def figures(self, run, metrics, out, progress=None):
            return []

    assert figure_pool.start(Plain(), *_folder(tmp_path)) is None


def test_without_figure_workers_the_run_s_process_draws_the_same_figures(tmp_path: Path, monkeypatch) -> None:
    def no_pool(*args, **kwargs):
        raise AssertionError("figure workers started")

    table = building_system(3, stop=0.2, cases="thesis")
    table["cases"] = table["cases"][:3]
    with_workers = run_system(parse_system(table), tmp_path / "a", progress=False, log=lambda s: None)
    monkeypatch.setattr(figure_pool, "start", no_pool)
    res = run_system(parse_system(table), tmp_path / "b", progress=False, log=lambda s: None,
                     figure_workers=False)  # fmt: skip
    assert [p.name for p in res.figures] == [p.name for p in with_workers.figures]
    for a, b in zip(with_workers.figures, res.figures, strict=True):
        assert a.read_bytes() == b.read_bytes(), a.name


class _BlasFamily:
    """One job that writes the BLAS thread counts its process sees."""

    def case_jobs(self, run, case: str, out: Path) -> list[FigureJob]:
        def draw() -> Path:
            path = out / f"{case}.txt"
            path.write_text(" ".join(str(n) for n in _blas_threads().values()))
            return path

        return [FigureJob(f"{case}.txt", draw)]

    def rest_jobs(self, run, metrics, out: Path) -> list[FigureJob]:
        return []


def _blas_threads() -> dict[str, int]:
    """Each loaded BLAS library's thread count (some, such as SCS's own OpenBLAS, are built with one)."""
    from threadpoolctl import threadpool_info

    return {i["filepath"]: i["num_threads"] for i in threadpool_info() if i["user_api"] == "blas"}


def test_blas_leaves_the_workers_their_cores_while_they_live(tmp_path: Path) -> None:
    import numpy  # noqa: F401  # its OpenBLAS
    from threadpoolctl import threadpool_limits

    cores = len(os.sched_getaffinity(0))
    with threadpool_limits(limits=cores + 1, user_api="blas"):  # more than the machine has
        before = _blas_threads()
        assert cores + 1 in before.values()
        folder, staging = _folder(tmp_path)
        pool = figure_pool.start(_BlasFamily(), folder, staging)
        assert pool is not None
        try:
            assert max(_blas_threads().values()) == max(1, cores - 2)  # the cores the workers leave
            pool.case_done("a")
            (path,) = pool.finish("m")
        finally:
            pool.close()
        assert set(map(int, path.read_text().split())) == {1}  # in the worker that drew the job
        assert _blas_threads() == before  # restored when the workers are gone
