"""What the command line does with a failure: exit codes, one line, a saved traceback.

Every failure a user can cause is a :class:`~decosim.errors.DecosimError` and
is printed as one line (``decosim: error: ...``). Anything else is a bug in
decosim: :func:`report_internal_error` prints one line naming the exception and
the file its full traceback was saved to (``crash-<timestamp>.txt`` in the
decosim cache folder, ``$DECOSIM_CACHE`` or ``~/.cache/decosim``; a temporary
file when that folder cannot be written) and the process exits with
:data:`EXIT_INTERNAL`.

Exit codes follow ``sysexits.h`` and the shell's ``128 + signal`` convention:

======  ==========================================================
0       success
1       ``decosim validate`` found problems in an FMU
2       a configuration error (a system file, an option, an input file);
        also argparse's usage errors
3       a simulation failed part-way (partial results were kept)
70      an internal error (a bug; the traceback was saved)
74      an operating-system I/O error (disk full, permission denied)
130     interrupted by SIGINT (Ctrl-C)
143     terminated by SIGTERM
======  ==========================================================
"""

from __future__ import annotations

import contextlib
import datetime as dt
import os
import signal
import sys
import tempfile
import traceback
from collections.abc import Iterator, Sequence
from pathlib import Path
from typing import TextIO

__all__ = [
    "EXIT_CONFIG",
    "EXIT_INTERNAL",
    "EXIT_IO",
    "EXIT_OK",
    "EXIT_SIGINT",
    "EXIT_SIGTERM",
    "EXIT_SIMULATION",
    "Terminated",
    "cache_dir",
    "one_line",
    "report_internal_error",
    "save_traceback",
    "sigterm_raises",
]

EXIT_OK = 0
EXIT_CONFIG = 2
EXIT_SIMULATION = 3
EXIT_INTERNAL = 70  # EX_SOFTWARE
EXIT_IO = 74  # EX_IOERR
EXIT_SIGINT = 128 + signal.SIGINT  # 130
EXIT_SIGTERM = 128 + signal.SIGTERM  # 143


class Terminated(BaseException):
    """Raised in the main thread when the process receives SIGTERM (see :func:`sigterm_raises`).

    A :class:`BaseException` like :class:`KeyboardInterrupt`, so ``except Exception``
    clauses do not swallow it.
    """


def cache_dir() -> Path:
    """The decosim cache folder: ``$DECOSIM_CACHE`` or ``~/.cache/decosim``."""
    env = os.environ.get("DECOSIM_CACHE")
    return Path(env) if env else Path.home() / ".cache" / "decosim"


def one_line(text: object, limit: int = 500) -> str:
    """``text`` on one line (newlines and runs of spaces collapsed), at most ``limit`` characters."""
    s = " ".join(str(text).split())
    return s if len(s) <= limit else s[: limit - 1] + "…"


def _report_text(exc: BaseException, argv: Sequence[str] | None) -> str:
    import platform  # only when a report is written

    try:
        from decosim import __version__ as version
    except Exception:  # pragma: no cover - a broken install still gets its report
        version = "unknown"
    head = [
        "decosim internal error report",
        f"time:     {dt.datetime.now(dt.UTC).isoformat(timespec='seconds')}",
        f"decosim:  {version}",
        f"python:   {sys.version.split()[0]} ({platform.platform()})",
        f"command:  {' '.join(['decosim', *(argv if argv is not None else sys.argv[1:])])}",
        f"cwd:      {os.getcwd()}",
        "",
    ]
    body = "".join(traceback.format_exception(type(exc), exc, exc.__traceback__))
    return "\n".join(head) + body


def save_traceback(exc: BaseException, argv: Sequence[str] | None = None) -> Path:
    """Write the report of ``exc`` (versions, command, full traceback) and return its path.

    The file is ``<cache>/crash-<UTC timestamp>-<pid>.txt``; when the cache
    folder cannot be created or written, a ``decosim-crash-*.txt`` file in the
    temporary folder.
    """
    text = _report_text(exc, argv)
    stamp = dt.datetime.now(dt.UTC).strftime("%Y%m%dT%H%M%S.%fZ")
    try:
        folder = cache_dir()
        folder.mkdir(parents=True, exist_ok=True)
        path = folder / f"crash-{stamp}-{os.getpid()}.txt"
        path.write_text(text)
        return path
    except OSError:
        fd, name = tempfile.mkstemp(prefix=f"decosim-crash-{stamp}-", suffix=".txt")
        with os.fdopen(fd, "w") as fh:
            fh.write(text)
        return Path(name)


def report_internal_error(
    exc: BaseException, argv: Sequence[str] | None = None, stream: TextIO | None = None
) -> int:
    """Save the traceback of a bug, print one line about it, return :data:`EXIT_INTERNAL`."""
    stream = stream if stream is not None else sys.stderr
    try:
        where = f"full traceback saved to {save_traceback(exc, argv)}"
    except Exception as save_exc:  # even the temp folder failed: say so, still one line
        where = f"the traceback could not be saved ({one_line(save_exc, 200)})"
    msg = one_line(exc, 300)
    what = f"{type(exc).__name__}: {msg}" if msg else type(exc).__name__
    print(
        f"decosim: internal error: {what} — {where}; please report it",
        file=stream,
    )
    return EXIT_INTERNAL


@contextlib.contextmanager
def sigterm_raises() -> Iterator[None]:
    """Within the block, SIGTERM raises :class:`Terminated` in the main thread.

    Only installed when SIGTERM has its default action and this is the main
    thread (so an embedding application's handler is never replaced); the
    previous handler is restored on exit. Code that handles SIGTERM itself
    (a run ending its current case cleanly) installs its own handler inside.
    """
    import threading

    if threading.current_thread() is not threading.main_thread():
        yield
        return
    try:
        previous = signal.getsignal(signal.SIGTERM)
    except (ValueError, OSError):  # pragma: no cover - no signals on this platform
        yield
        return
    if previous is not signal.SIG_DFL:
        yield
        return

    def _raise(signum: int, frame: object) -> None:
        raise Terminated(f"terminated by signal {signal.Signals(signum).name}")

    signal.signal(signal.SIGTERM, _raise)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, previous)
