"""Figures drawn beside the run, in two forked processes.

A plant family that splits its figures into jobs (:class:`decosim.family.FigureJob`:
``case_jobs`` and ``rest_jobs``, see :class:`decosim.family.Family`) has them drawn
while the run goes on:

- a **worker** forked from the run's process when the run folder is claimed
  (before the designs, the FMUs and any recorder thread, so its imports go on
  while the run prepares) draws each case's own figures as soon as that case's
  file is complete, while the next case runs;
- once the metrics are known the run sends them to the worker, which forks a
  **second worker**; the two take the remaining jobs (``rest_jobs``, and any case
  figures still waiting) one at a time from a shared counter, heaviest first
  (:attr:`~decosim.family.FigureJob.weight`), so neither idles while the other
  has several left.

Each job writes one PNG into the run's staging folder, as a serial draw would.
The workers report every job (its path, or the exception it raised, re-raised in
the run's process) and leave with ``os._exit`` (no inherited clean-up runs in
them). A job a worker never reported (it died, or was killed) is drawn afterwards
by the run's own process, so a figure is never lost to a worker; an interrupted
or failed run kills them (:meth:`FigurePool.close`), and a worker whose run's
process is gone stops at its next message or result. Workers ignore SIGINT and
SIGTERM: the run's process decides. Where ``os.fork`` does not exist the run
draws its figures itself (:func:`start` returns None).

While the workers live, BLAS (OpenBLAS, through ``threadpoolctl``) runs on one
thread in each worker and on the cores the two workers leave (at least one) in the
run's process: matplotlib's transforms multiply long point arrays through numpy,
and OpenBLAS's idle threads spin after each call on the cores the other processes
draw and step on.
"""

from __future__ import annotations

import contextlib
import gc
import multiprocessing
import multiprocessing.connection as mpc
import os
import signal
import sys
import traceback
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

__all__ = ["FigurePool", "start"]


def start(family: Any, folder: Path, staging: Path) -> FigurePool | None:
    """A :class:`FigurePool` for ``family``'s jobs, or None (no jobs, or no ``fork`` here)."""
    if not (hasattr(os, "fork") and hasattr(family, "case_jobs") and hasattr(family, "rest_jobs")):
        return None
    from decosim._gc import paused_if_frozen

    with paused_if_frozen():  # the family's metrics import pandas anyway: imported once, before
        import pandas  # noqa: F401  # the fork, it is not imported again in the worker
    return FigurePool(family, Path(folder), Path(staging))


def _ranked(rest: list[Any]) -> list[int]:
    """The order in which the rest jobs are taken: heaviest first, ties in their order."""
    return sorted(range(len(rest)), key=lambda i: -float(rest[i].weight))


def _shown(n_case: int, ranked: list[int]) -> list[int]:
    """Job indices in the family's order: the case jobs, then the rest as ``rest_jobs`` lists them."""
    where = {j: n_case + k for k, j in enumerate(ranked)}
    return list(range(n_case)) + [where[j] for j in range(len(ranked))]


def _open(folder: Path, cached: Any = None) -> Any:
    """The run folder as it is now (the cases finished so far), each column read once.

    With ``cached`` (an earlier :func:`_open` of the folder) its columns stay read.
    """
    from decosim.families.cache import CachedRun
    from decosim.rundir import open_run

    if cached is None:
        return CachedRun(open_run(folder))
    cached.reopen(open_run(folder))
    return cached


@contextlib.contextmanager
def _frozen() -> Iterator[None]:
    """The collector leaves the objects alive at a fork alone (fewer pages copied on write)."""
    thaw = gc.get_freeze_count() == 0  # else frozen already (decosim._gc)
    gc.freeze()
    try:
        yield
    finally:
        if thaw:
            gc.unfreeze()


def _run_blas_threads() -> int:
    """BLAS threads of the run's process while its two figure workers live: the cores they leave."""
    cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count() or 1
    return max(1, cores - 2)


def _blas_threads(n: int) -> Any:
    """BLAS on ``n`` threads in this process: the limiter (``restore_original_limits()`` undoes it)."""
    from threadpoolctl import threadpool_limits

    return threadpool_limits(limits=n, user_api="blas")


def _imports() -> None:
    """What drawing needs (about half a second): imported before the first case's figures."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot
    import pandas  # noqa: F401


class FigurePool:
    """Two figure workers of one run (:mod:`decosim.figure_pool`).

    Parameters
    ----------
    family : Family
        The run's family (``case_jobs``, ``rest_jobs``).
    folder : Path
        The run folder (read back by the workers).
    staging : Path
        Where the figures are written.
    """

    def __init__(self, family: Any, folder: Path, staging: Path) -> None:
        self.family, self.folder, self.staging = family, folder, staging
        self._counter = multiprocessing.get_context("fork").Value("i", 0)
        self._cases: list[str] = []
        to_worker_r, self._to_worker = mpc.Pipe(duplex=False)
        self._results: list[Any] = []
        self._blas: Any = _blas_threads(_run_blas_threads())
        ends = [mpc.Pipe(duplex=False) for _ in range(2)]
        sys.stdout.flush()
        sys.stderr.flush()
        self.pids: list[int] = []
        with _frozen():
            pid = os.fork()
            if pid == 0:  # the first worker: never returns
                self._to_worker.close()
                for r, _ in ends:
                    r.close()
                _Worker(family, folder, staging, self._counter, to_worker_r, ends[0][1], ends[1][1]).serve()
        to_worker_r.close()
        self.pids.append(pid)
        for r, w in ends:
            w.close()
            self._results.append(r)

    def case_done(self, case: str) -> None:
        """``case``'s file is complete: its figures may be drawn."""
        self._cases.append(case)
        with contextlib.suppress(OSError):  # a worker that died: its jobs are drawn at the end
            self._to_worker.send(("case", case))

    def finish(self, metrics: Any, progress: Callable[[str], None] | None = None) -> list[Path]:
        """Hand the workers the metrics, wait for every job; the figures' paths in job order.

        Raises what a job raised (the first, in job order).
        """
        with contextlib.suppress(OSError):
            self._to_worker.send(("rest", metrics))
        done: dict[int, tuple[str, Any, BaseException | None]] = {}
        total: int | None = None
        shown: list[int] = []  # the job indices in the family's order
        open_ = list(self._results)
        while open_:
            for conn in mpc.wait(open_):
                try:
                    msg = conn.recv()
                except (EOFError, OSError):
                    open_.remove(conn)
                    continue
                if msg[0] == "total":
                    total, shown = msg[1], msg[2]
                elif msg[0] == "job":
                    _, index, name, path, error = msg
                    done[index] = (name, path, error)
                    if progress is not None:
                        progress(name)
        self.close()
        if total is None or len(done) < total:  # a worker died: draw what it did not report
            jobs, shown = self._jobs(metrics)
            for index, job in enumerate(jobs):
                if index not in done:
                    if progress is not None:
                        progress(job.name)
                    done[index] = (job.name, job.draw(), None)
        for index in shown:
            error = done[index][2]
            if error is not None:
                raise error
        return [Path(done[i][1]) for i in shown if done[i][1] is not None]

    def _jobs(self, metrics: Any) -> tuple[list[Any], list[int]]:
        """Every job as the workers take them, and their indices in the family's order."""
        run = _open(self.folder)
        jobs = [job for case in self._cases for job in self.family.case_jobs(run, case, self.staging)]
        rest = list(self.family.rest_jobs(run, metrics, self.staging))
        ranked = _ranked(rest)
        return jobs + [rest[i] for i in ranked], _shown(len(jobs), ranked)

    def close(self) -> None:
        """Stop the workers (killed if still running) and collect them."""
        with contextlib.suppress(OSError):
            self._to_worker.close()
        for conn in self._results:
            conn.close()
        for pid in self.pids:
            with contextlib.suppress(ProcessLookupError, ChildProcessError):
                if os.waitpid(pid, os.WNOHANG) == (0, 0):
                    os.kill(pid, signal.SIGKILL)
                    os.waitpid(pid, 0)
        self.pids = []
        if self._blas is not None:
            self._blas.restore_original_limits()
            self._blas = None


class _Worker:
    """One worker's loop: take messages, draw the next job nobody has taken."""

    def __init__(self, family: Any, folder: Path, staging: Path, counter: Any, inbox: Any,
                 out: Any, second_out: Any) -> None:  # fmt: skip
        self.family, self.folder, self.staging = family, folder, staging
        self.counter, self.inbox, self.out, self.second_out = counter, inbox, out, second_out
        self.jobs: list[Any] = []
        self.complete = False  # every job is known (the metrics came)
        self.second: int | None = None
        self.run: Any = None  # the run folder, its columns read once for every job

    def serve(self) -> None:
        code = 0
        try:
            for s in (signal.SIGINT, signal.SIGTERM):
                signal.signal(s, signal.SIG_IGN)
            _blas_threads(1)  # (the second worker, forked from this one, inherits it)
            _imports()  # while the first case runs
            while True:
                if self.inbox is not None and ((not self.complete and not self._left()) or self.inbox.poll()):
                    self._message()
                    continue
                index = self._take()
                if index is None:
                    if self.complete:
                        break
                    continue
                self._draw(index)
            self.out.send(("end",))
        except EOFError:  # nothing more will come: the run ended without its figures
            code = 0
        except BaseException:  # (a result the run's process can no longer take: it is gone)
            code = 70
        finally:
            if self.second is not None:
                with contextlib.suppress(ChildProcessError):
                    os.waitpid(self.second, 0)
            with contextlib.suppress(Exception):
                sys.stdout.flush()
                sys.stderr.flush()
            os._exit(code)

    def _left(self) -> bool:
        return self.counter.value < len(self.jobs)

    def _take(self) -> int | None:
        with self.counter.get_lock():
            index = self.counter.value
            if index >= len(self.jobs):
                return None
            self.counter.value = index + 1
        return index

    def _message(self) -> None:
        msg = self.inbox.recv()  # EOFError: the run's process is gone (or closed the pool): stop
        run = self.run = _open(self.folder, self.run)
        if msg[0] == "case":
            self.jobs += self.family.case_jobs(run, msg[1], self.staging)
            return
        rest = list(self.family.rest_jobs(run, msg[1], self.staging))
        ranked = _ranked(rest)
        shown = _shown(len(self.jobs), ranked)
        self.jobs += [rest[i] for i in ranked]
        self.complete = True
        self.inbox.close()
        self.inbox = None
        self.out.send(("total", len(self.jobs), shown))
        if len(self.jobs) - self.counter.value > 1:
            self._fork_second()
        else:
            self.second_out.close()

    def _fork_second(self) -> None:
        """The second worker: the same jobs, its own pipe to the run's process."""
        with _frozen():
            pid = os.fork()
        if pid == 0:
            self.out.close()
            self.out, self.second = self.second_out, None
            return
        self.second_out.close()
        self.second = pid

    def _draw(self, index: int) -> None:
        job = self.jobs[index]
        path, error = None, None
        try:
            path = job.draw()
        except Exception as exc:  # re-raised in the run's process, with where it happened
            exc.add_note(f"(drawing {job.name} in a figure worker)\n{traceback.format_exc()}")
            error = exc
        try:
            self.out.send(("job", index, job.name, None if path is None else str(path), error))
        except Exception:  # an exception that does not pickle: its text
            self.out.send(("job", index, job.name, None, RuntimeError(f"{job.name}: {error!r}")))
