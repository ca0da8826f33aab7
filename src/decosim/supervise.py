"""Supervised execution: each case runs in a child process the parent watches.

Foreign FMUs crash, hang, exit and lie. :func:`run_case` runs one case of a
:class:`~decosim.master.Master` in a child forked for it and turns whatever
the child does into an outcome of that case alone:

- **The child** inherits the assembled units (``os.fork``, after the designs,
  the checks and any instantiation of the parent: a campaign worker
  instantiates its assembly's FMUs once, see :mod:`decosim.experiment`); the
  parent's instances are never stepped, so every case starts from the same
  state and a crashed case leaves nothing behind for the next one, which gets
  a fresh child. It runs the
  master with a :class:`PipeRecorder`, which sends each filled record block
  (``block_rows`` rows, about 200 a run: never a message per step or per FMI
  call) to the parent.
- **The parent writes the case file**: it hands each block it receives to the
  case's recorder (:class:`~decosim.rundir.ParquetRecorder`), so the file is
  always closed valid, holding every block received, whatever kills the child
  (rows after the last block boundary are lost with it). No repair of a
  half-written parquet file is needed.
- **The heartbeat** (:mod:`decosim.heartbeat`): the executors store the unit,
  the FMI call in progress, a sequence number, the step and the time into an
  anonymous shared mapping (plain stores, no system call: the native loop
  keeps its speed). The parent polls the pipe every :data:`POLL` seconds and
  reads them: a call in progress whose sequence number stands still for
  ``timeout`` seconds is a hang (the child is killed), and a child that dies
  (a signal, an ``_exit``) is reported with the instance, call and time the
  heartbeat last said.
- **Signals**: the child ignores SIGINT / SIGTERM itself and ends its case at
  its next block when the parent asks (the heartbeat's ``stop`` word), so a
  run interrupted keeps today's semantics (the rows so far, ``interrupted``);
  a second signal or any error in the parent kills the child at once.

A crash, an exit, a hang and ``fmi2Fatal`` raise :class:`~decosim.errors.FmuCrash`;
every other outcome is what the master raises unsupervised, rebuilt in the parent.
One process per case hosts all its FMUs; an FMU that must not share it with the
others is hosted in a process of its own with ``isolate = true``
(:mod:`decosim.fmu_host`, one or two round trips over a pipe per FMU step), an
option, not the default.
"""

from __future__ import annotations

import contextlib
import faulthandler
import gc
import os
import signal
import sys
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from types import SimpleNamespace
from typing import Any

import numpy as np

from decosim import errors, heartbeat
from decosim.errors import ConfigError, DecosimError, FmuCrash, SimulationError

__all__ = ["DEFAULT_FMU_TIMEOUT", "POLL", "PipeRecorder", "Supervision", "end_cause", "run_case", "supported"]

#: Seconds an FMI call may take before the watchdog ends its case (``[simulation] fmu_timeout``).
DEFAULT_FMU_TIMEOUT = 60.0
#: Seconds between two looks of the parent at the pipe and the heartbeat.
POLL = 0.05
#: Seconds a child that closed its pipe gets to exit before it is killed.
GRACE = 5.0


@dataclass(frozen=True)
class Supervision:
    """Whether cases run supervised, and the watchdog's limit per FMI call [s]."""

    enabled: bool = True
    fmu_timeout: float = DEFAULT_FMU_TIMEOUT

    def __post_init__(self) -> None:
        t = self.fmu_timeout
        if isinstance(t, bool) or not isinstance(t, int | float) or not t > 0 or t != t or t == float("inf"):
            raise ConfigError(f"fmu_timeout: expected a positive number of seconds, got {t!r}")


def supported() -> bool:
    """Whether this platform can fork (supervision is skipped, unsupervised, where it cannot)."""
    return hasattr(os, "fork")


class PipeRecorder:
    """The child's recorder: every call goes to the parent as one message (``begin``, a block, ``end``)."""

    def __init__(self, conn: Any) -> None:
        self.conn = conn

    def begin(self, case: str, names: Sequence[str], t0: float, dt: float, n_rows: int) -> None:
        self.conn.send(("begin", case, tuple(names), t0, dt, n_rows, heartbeat.unit_names()))

    def write(self, rows: np.ndarray, times: np.ndarray | None = None) -> None:
        if times is None:
            self.conn.send(("write", np.array(rows, dtype=np.float64)))
        else:
            self.conn.send(("write", np.array(rows, dtype=np.float64), np.array(times, dtype=np.float64)))

    def step_control(self, stats: dict) -> None:
        self.conn.send(("step_control", dict(stats)))

    def end(self, completed: bool, message: str = "") -> None:
        self.conn.send(("end", bool(completed), str(message)))


def run_case(
    master: Any,
    stop: float,
    case: Any,
    faults: Sequence[Any],
    *,
    recorder: Any,
    every: int,
    timeout: float,
    progress: Callable[[int, int], None] | None = None,
    stop_requested: Callable[[], bool] | None = None,
    n_steps: int = 0,
) -> None:
    """``master.run(stop, case, faults, recorder=recorder, ...)`` in a forked child, watched.

    Sets ``master.last_engine``, ``last_engine_note`` and ``last_end`` as the
    run would. Raises what ``master.run`` raises (rebuilt: message and type),
    or :class:`~decosim.errors.FmuCrash` for a child that died, hung in an FMI
    call longer than ``timeout`` seconds, or got ``fmi2Fatal``.
    """
    import multiprocessing.connection as mpc

    choose = getattr(master, "choose_engine", None)
    if choose is not None:  # imports, compiled laws, the kernel: loaded once, here, for every child
        with contextlib.suppress(ConfigError):  # the child raises it again, as the run would
            choose(stop, case, faults, every)
    _reap_exited()
    for unit in getattr(master, "units", ()):  # what the child would otherwise make, and leave behind
        before = getattr(unit, "before_fork", None)
        if before is not None:
            before()
    hb = heartbeat.Heartbeat()
    reader, writer = mpc.Pipe(duplex=False)
    sys.stdout.flush()
    sys.stderr.flush()
    thaw = gc.get_freeze_count() == 0  # else the command froze its objects already (decosim._gc)
    gc.freeze()  # the child's collector leaves the inherited objects alone (fewer pages copied)
    try:
        pid = os.fork()
        if pid == 0:  # the child: never returns
            reader.close()
            _child(writer, hb, master, (stop, case, faults), every)
    finally:
        if thaw:
            gc.unfreeze()  # (in the parent)
    writer.close()
    watch = _Watch(pid, reader, hb, recorder, timeout)
    try:
        result = watch.follow(progress, n_steps, stop_requested)
    except BaseException:
        watch.reap(grace=0.0)  # the parent is leaving (a second signal, a write error)
        raise
    watch.reap(grace=GRACE if result is None else 0.0, kill=result is None)
    _conclude(master, watch, result, case)
    if progress is not None and n_steps and master.last_end is None:
        progress(n_steps, n_steps)


#: Children that sent their outcome and were still exiting (reaped by :func:`_reap_exited`).
_exiting: list[int] = []


def _reap_exited() -> None:
    """Collect the children of earlier cases that have exited since (no zombies pile up)."""
    for pid in list(_exiting):
        try:
            done, _ = os.waitpid(pid, os.WNOHANG)
        except ChildProcessError:
            done = pid
        if done:
            _exiting.remove(pid)


class _Watch:
    """The parent's side of one child: messages, the heartbeat, the watchdog, the exit status."""

    def __init__(self, pid: int, conn: Any, hb: heartbeat.Heartbeat, recorder: Any, timeout: float) -> None:
        self.pid, self.conn, self.hb, self.recorder, self.timeout = pid, conn, hb, recorder, timeout
        self.status: int | None = None  # os.waitpid status
        self.hung = False

    def follow(
        self,
        progress: Callable[[int, int], None] | None,
        n_steps: int,
        stop_requested: Callable[[], bool] | None,
    ) -> tuple | None:
        """Serve messages until the child closes the pipe; its last message (``done``/``error``) or None."""
        b = self.hb.beat
        seq, since, result, shown = b.seq, time.monotonic(), None, -1
        while True:
            if self.conn.poll(POLL):
                try:
                    msg = self.conn.recv()
                except (EOFError, OSError):
                    return result
                if msg[0] in ("done", "error"):
                    return msg  # the child only exits now: not waited for (see reap)
                else:
                    self._apply(msg)
            if stop_requested is not None and stop_requested():
                b.stop = 1  # the child ends the case at its next block
            now = time.monotonic()
            if b.seq != seq or not b.call:
                seq, since = b.seq, now
            elif now - since > self.timeout:
                self.hung = True
                self.kill()
                return result
            if progress is not None and b.step != shown and n_steps:
                shown = int(b.step)
                progress(min(shown, n_steps), n_steps)

    def _apply(self, msg: tuple) -> None:
        kind = msg[0]
        if kind == "begin":
            self.hb.units = tuple(msg[6])
            self.recorder.begin(*msg[1:6])
        elif kind == "step_control":
            keep = getattr(self.recorder, "step_control", None)
            if callable(keep):
                keep(msg[1])
        elif kind == "write" and len(msg) > 2:
            self.recorder.write(msg[1], times=msg[2])
        elif kind == "write":
            self.recorder.write(msg[1])
        elif kind == "end":
            self.recorder.end(msg[1], msg[2])

    def kill(self) -> None:
        with contextlib.suppress(OSError):
            os.kill(self.pid, signal.SIGKILL)

    def reap(self, grace: float, kill: bool = True) -> None:
        """Collect the child's exit status, waiting up to ``grace`` seconds.

        Then the child is killed (``kill``) and waited for, or (a child that sent
        its outcome and is only exiting, which takes a large process tens of
        milliseconds) left to :func:`_reap_exited` at the next case.
        """
        self.conn.close()
        deadline = time.monotonic() + grace
        try:
            while True:
                done, status = os.waitpid(self.pid, os.WNOHANG)
                if done:
                    break
                if time.monotonic() >= deadline:
                    if not kill:
                        _exiting.append(self.pid)
                        return
                    self.kill()
                    _, status = os.waitpid(self.pid, 0)
                    break
                time.sleep(0.01)
            self.status = status
        except ChildProcessError:  # pragma: no cover - reaped elsewhere
            self.status = None

    def crash_message(self) -> str:
        """What became of a child that sent no outcome: the instance, call, cause and time."""
        unit, call, step, t = self.hb.where()
        cause = end_cause(self.status, self.hung, self.timeout)
        where = f"at t = {t:.6g} s (step {step})"
        if call is None:
            return f"the simulation process ended outside any FMI call ({cause.split(' with ')[-1]}) {where}"
        who = f"instance {unit!r}" if unit else "an FMU"
        return f"{who} {cause} in {call} {where}"


def end_cause(status: int | None, hung: bool, timeout: float, process: str = "the simulation process") -> str:
    """How a process running FMI calls ended, from its ``os.waitpid`` status (the crash messages' words).

    ``hung``: it was killed after a call did not return within ``timeout`` seconds.
    """
    if hung:
        return f"did not return within {timeout:g} s (fmu_timeout; {process} was killed)"
    if status is not None and os.WIFSIGNALED(status):
        return f"killed {process} with {_signal_name(os.WTERMSIG(status))}"
    if status is not None and os.WIFEXITED(status):
        return f"ended {process} with exit status {os.WEXITSTATUS(status)}"
    return f"ended {process}"


def _signal_name(sig: int) -> str:
    try:
        return signal.Signals(sig).name
    except ValueError:
        return f"signal {sig}"


def _conclude(master: Any, watch: _Watch, result: tuple | None, case: Any) -> None:
    """Set the master's outcome attributes from the child's last message, or raise what happened."""
    name = getattr(case, "name", "nominal") if case is not None else "nominal"
    if result is None or watch.hung:
        raise FmuCrash(f"case {name!r}: {watch.crash_message()}; the rows up to the last block are kept")
    kind, engine, note, detail = result
    master.last_engine, master.last_engine_note = engine, note
    if kind == "done":
        master.last_end = SimpleNamespace(**detail) if detail is not None else None
        return
    master.last_end = None
    raise _rebuilt(detail)


def _child(conn: Any, hb: heartbeat.Heartbeat, master: Any, what: tuple, every: int) -> None:
    """Run the case, send its outcome, and leave with ``os._exit`` (no parent clean-up runs here)."""
    asked: list[int] = []
    code = 0
    try:
        for s in (signal.SIGINT, signal.SIGTERM):
            with contextlib.suppress(ValueError):  # not the main thread (an embedding application)
                signal.signal(s, lambda signum, frame: asked.append(signum))
        faulthandler.disable()  # a crash in an FMU is the parent's to report, in one line
        heartbeat.install(hb)
        beat = hb.beat
        stop, case, faults = what
        try:
            ended = None
            master.run(stop, case, faults, recorder=PipeRecorder(conn), every=every,
                       stop_requested=lambda: bool(beat.stop or asked))  # fmt: skip
            end = getattr(master, "last_end", None)
            if end is not None:
                ended = {"unit": end.unit, "time": float(end.time), "message": end.message}
            msg: tuple = ("done", master.last_engine, master.last_engine_note, ended)
        except BaseException as exc:  # everything goes to the parent
            msg = ("error", getattr(master, "last_engine", None), getattr(master, "last_engine_note", None),
                   _portable(exc))  # fmt: skip
        conn.send(msg)
        conn.close()
    except BaseException:  # the pipe is gone: the parent reports the exit
        code = 70
    finally:
        with contextlib.suppress(Exception):
            sys.stdout.flush()
            sys.stderr.flush()
        os._exit(code)


def _portable(exc: BaseException) -> dict[str, Any]:
    """An exception as plain data (type name, message, the fields the run folder uses)."""
    out: dict[str, Any] = {"type": type(exc).__name__, "message": str(exc)}
    if isinstance(exc, errors.DivergenceError):
        out.update(signal=exc.signal, time=float(exc.time), step=int(exc.step))
    if isinstance(exc, SimulationError) and "failed with status 4 (fatal)" in str(exc):
        out["type"] = "FmuCrash"  # fmi2Fatal: the instance is unusable, the case fails alone
        out["message"] = f"{exc}; fmi2Fatal: the instance cannot be used any more"
    return out


def _rebuilt(d: dict[str, Any]) -> BaseException:
    """The exception :func:`_portable` described (a plain SimulationError for a foreign type)."""
    kind, msg = d["type"], d["message"]
    if kind == "KeyboardInterrupt":
        return KeyboardInterrupt(msg)
    if kind == "DivergenceError":
        return errors.DivergenceError(msg, None, d.get("signal", ""), d.get("time", 0.0), d.get("step", 0))
    cls = getattr(errors, kind, None)
    if isinstance(cls, type) and issubclass(cls, DecosimError) and kind != "RunEnded":
        try:
            return cls(msg)
        except TypeError:
            pass
    return SimulationError(f"{kind}: {msg}")
