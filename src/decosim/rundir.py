"""The output folder of a run: a protocol a person or a campaign can trust.

A run folder holds::

    run.json              what ran and how it ended (always present, see below)
    gains.json            the designs (every controller's model, gains, mu, beta)
    cases/NN-<case>.parquet   one file per case: ``time``, ``<inst>.<var>`` columns, ``case``
    metrics.csv           the plant family's metrics (when it has any)
    figures/*.png         the plant family's figures (when asked for)

**run.json** is written when the run claims the folder, before any design or
step, with ``status = "running"``, the process id (and its start time), host
name, command line, decosim version, the system's name and digest (SHA-256 of a
canonical JSON of the system spec, :func:`system_digest`) and the engine asked
for (``engine``: ``auto``, ``python`` or ``native``). It is rewritten when each
case starts and ends (per case: ``pending``, ``running``, ``completed``,
``ended``, ``failed`` or ``interrupted``, with rows, seconds, file, error, the
engine that ran it (``engine``: ``python`` or ``native``) and, when ``auto``
chose Python, why (``engine_note``); how its metrics are computed (``metrics``:
``recorded`` by :mod:`decosim.taps`, or read back from the file and why)) and
ends as ``completed``, ``ended``, ``failed`` (with the error) or ``interrupted``
(SIGINT / SIGTERM: the current case ends at the next block of rows, which are kept). ``ended``: a unit asked
to end the case early (an FMU's ``fmi2Discard`` with ``fmi2Terminated``,
:class:`~decosim.errors.RunEnded`); the case's entry names it (``ended_by``,
``ended_at`` [s], ``message``: ``"ended by <unit> at t = ..."``), its rows up
to ``ended_at`` are kept, the other cases still run, and the run ends as
``ended`` (with a top-level ``message``) instead of ``completed``: not a
failure, not a complete run either. A folder whose run.json says ``running`` for a process
that no longer exists on this host (SIGKILL, power loss) is reported as
``interrupted`` by :func:`open_run` and ``decosim status``.

**Atomic files.** Every file is written under a hidden temporary name in its
own folder (``.<name>.tmp-<pid>``), flushed to disk and renamed
(:func:`os.replace`), so a file under its final name is always complete and
readable. A case's parquet file is streamed in row groups while the case runs
(:class:`ParquetRecorder`; memory does not grow with the record length) and
renamed when the case ends, also when it failed or was interrupted (its partial
rows are kept). A kill can leave only hidden temporary files, which no reader
takes for results and ``--overwrite`` removes.

**One run per folder.** A folder that holds another run is refused (a
:class:`~decosim.errors.ConfigError` naming the folder and ``--overwrite``)
unless ``overwrite=True``, which clears the old run's files first; a folder
in use by a live run is always refused, and a non-empty folder that is not a
run folder is never cleared. An input error found before the first step
(:func:`decosim.experiment.run_system` checks everything it can first) leaves
nothing behind.

There is no stacked ``results.parquet``: ``open_run(DIR).frame()`` gives the
stacked table (a ``case`` categorical column), and ``pandas.read_parquet(DIR /
"cases")`` reads the folder as a parquet dataset.
"""

from __future__ import annotations

import contextlib
import dataclasses
import datetime as dt
import hashlib
import json
import math
import os
import re
import shutil
import sys
from collections.abc import Callable, Iterable, Iterator, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from decosim.errors import ConfigError, OutputError

__all__ = [
    "CASE_STATUSES",
    "RUN_FILE",
    "RUN_STATUSES",
    "CaseInfo",
    "ParquetRecorder",
    "RunFolder",
    "RunFolderWriter",
    "atomic_write",
    "case_file_name",
    "keep_cwd",
    "open_run",
    "system_digest",
]

RUN_FILE = "run.json"
FORMAT = "decosim-run"
FORMAT_VERSION = 1
#: Statuses of a run (``run.json`` ``status``).
RUN_STATUSES = ("running", "completed", "ended", "failed", "interrupted")
#: Statuses of one case. ``pending`` in a run that has ended: the case never started;
#: ``ended``: a unit ended it early at its own request (its rows are valid).
CASE_STATUSES = ("pending", "running", "completed", "ended", "failed", "interrupted")
#: Entries of a run folder that ``overwrite`` removes (besides hidden temporary files).
_RUN_ENTRIES = (
    "run.json", "gains.json", "metrics.csv", "results.parquet", "cases", "figures", "fmu.log",
    "csv",  # decosim export-results' default folder
)  # fmt: skip
_TMP = re.compile(r"^\..+\.tmp-\d+$")
#: Target size of one parquet row group in memory (values only): small enough that all but the
#: last group of a case are encoded while it steps (the recorder's thread)
ROW_GROUP_BYTES = 2 * 2**20
#: ... but every column chunk of a default row group holds at least this many rows (a file of
#: many signals stays as fast to read and as small as with large groups) ...
MIN_CHUNK_ROWS = 8192
#: ... unless that makes the group larger than this (memory: two groups are held at most)
MAX_GROUP_BYTES = 32 * 2**20


# --------------------------------------------------------------------------- helpers


def _now() -> str:
    return dt.datetime.now(dt.UTC).isoformat(timespec="milliseconds")


def _tmp_name(path: Path) -> Path:
    return path.with_name(f".{path.name}.tmp-{os.getpid()}")


def _fsync_dir(folder: Path) -> None:
    with contextlib.suppress(OSError):
        fd = os.open(folder, os.O_RDONLY)
        try:
            os.fsync(fd)
        finally:
            os.close(fd)


def _fsync_file(path: Path) -> None:
    fd = os.open(path, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def _output_error(path: Path, exc: OSError) -> OutputError:
    why = exc.strerror or str(exc)
    return OutputError(f"{path}: cannot write ({why}); what was written before is kept")


def atomic_write(path: Path, data: str | bytes, *, exclusive: bool = False, durable: bool = True) -> None:
    """Write ``data`` to ``path`` via a temporary name in the same folder and a rename.

    Parameters
    ----------
    path : Path
        Final (absolute) file name.
    data : str or bytes
        Content (str is written as UTF-8).
    exclusive : bool
        Fail with :class:`FileExistsError` if ``path`` exists (the rename is a
        hard link then, which never replaces a file).
    durable : bool
        ``fsync`` the file and its folder (the content survives a power loss).
        Without it the write is still atomic for every process (a killed one
        included); used for the intermediate ``run.json`` updates, whose loss
        after a power cut only makes the run look interrupted.

    Raises
    ------
    OutputError
        If the file cannot be written (disk full, permissions, ...); nothing is
        left under the temporary name.
    """
    tmp = _tmp_name(path)
    raw = data.encode() if isinstance(data, str) else data
    try:
        with open(tmp, "wb") as fh:
            fh.write(raw)
            if durable:
                fh.flush()
                os.fsync(fh.fileno())
        if exclusive:
            os.link(tmp, path)
            os.unlink(tmp)
        else:
            os.replace(tmp, path)
    except FileExistsError:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        raise
    except OSError as exc:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        raise _output_error(path, exc) from exc
    except BaseException:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        raise
    if durable:
        _fsync_dir(path.parent)


def _jsonable(obj: Any) -> Any:
    """A JSON-friendly copy (non-finite floats as strings, paths as strings)."""
    if isinstance(obj, Mapping):
        return {str(k): _jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple, set, frozenset)):
        items = [_jsonable(v) for v in obj]
        return sorted(items, key=repr) if isinstance(obj, (set, frozenset)) else items
    if isinstance(obj, np.ndarray):
        return _jsonable(obj.tolist())
    if isinstance(obj, np.generic):
        return _jsonable(obj.item())
    if isinstance(obj, bool) or obj is None or isinstance(obj, (int, str)):
        return obj
    if isinstance(obj, float):
        return obj if math.isfinite(obj) else repr(obj)
    if isinstance(obj, Path):
        return obj.as_posix()
    if dataclasses.is_dataclass(obj) and not isinstance(obj, type):
        return {f.name: _jsonable(getattr(obj, f.name)) for f in dataclasses.fields(obj)}
    dump = getattr(obj, "model_dump", None)
    if callable(dump):
        return _jsonable(dump())
    return str(obj)


def _spec_tree(obj: Any) -> Any:
    """The system spec as plain data, without where it was read from (``source``, ``where``)."""
    fields: list[str] | None = None
    if dataclasses.is_dataclass(obj) and not isinstance(obj, type):
        fields = [f.name for f in dataclasses.fields(obj)]
    elif hasattr(type(obj), "model_fields"):  # a pydantic model
        fields = list(type(obj).model_fields)
    if fields is not None:
        return {n: _spec_tree(getattr(obj, n)) for n in fields if n not in ("source", "where")}
    if isinstance(obj, Mapping):
        return {str(k): _spec_tree(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_spec_tree(v) for v in obj]
    return _jsonable(obj)


def system_digest(system: Any) -> str:
    """``"sha256:<hex>"`` of a canonical JSON of the system spec.

    Canonical: keys sorted, no whitespace, non-finite floats as strings; the
    fields that only say where the spec was read from (``source``, ``where``)
    are left out, so the same system gives the same digest from any folder.
    """
    text = json.dumps(_spec_tree(system), sort_keys=True, separators=(",", ":"), allow_nan=False)
    return "sha256:" + hashlib.sha256(text.encode()).hexdigest()


def _safe_name(name: str) -> str:
    s = name.replace("%", "pct")
    s = re.sub(r"[^A-Za-z0-9._-]+", "_", s).strip("._")
    return s[:60] or "case"


def case_file_name(index: int, name: str) -> str:
    """File name of case ``index`` (0-based, run order): ``NN-<slug>.parquet``.

    The slug is :func:`decosim.system.case_slug` (``"70% fault floor 1"`` ->
    ``"70-fault-floor-1"``); the index keeps the files in run order and unique.
    """
    try:
        from decosim.system import case_slug
    except ImportError:  # pragma: no cover - an older system module
        slug = _safe_name(name)
    else:
        slug = case_slug(name) or _safe_name(name)
    return f"{index:02d}-{slug}.parquet"


# --------------------------------------------------------------------------- processes


def _proc_start(pid: int) -> int | None:
    """Start time of process ``pid`` in clock ticks since boot (Linux), or None."""
    try:
        text = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return None
    try:
        return int(text.rsplit(")", 1)[1].split()[19])
    except (IndexError, ValueError):
        return None


def _pid_alive(pid: int, start: int | None = None) -> bool:
    """Whether ``pid`` is a live process (and, if ``start`` is known, the same one)."""
    if pid <= 0:
        return False
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        pass
    except OSError:
        return False
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
        if state in ("Z", "X"):  # zombie / dead: exited, not yet reaped
            return False
    except (OSError, IndexError):
        pass
    if start is not None:
        now = _proc_start(pid)
        if now is not None and now != start:  # the pid was reused by another process
            return False
    return True


def _hostname() -> str:
    """This host's name: ``os.uname().nodename`` (what ``socket.gethostname()`` returns on POSIX,
    without importing socket at every start), ``socket.gethostname()`` elsewhere."""
    uname = getattr(os, "uname", None)
    if uname is not None:
        return uname().nodename
    import socket  # pragma: no cover - Windows

    return socket.gethostname()  # pragma: no cover


def _stale(info: Mapping[str, Any]) -> bool:
    """``running`` for a process of this host that no longer exists."""
    if info.get("status") != "running":
        return False
    if info.get("hostname") != _hostname():
        return False
    pid = info.get("pid")
    if not isinstance(pid, int):
        return True
    start = info.get("pid_start")
    return not _pid_alive(pid, start if isinstance(start, int) else None)


# --------------------------------------------------------------------------- streaming recorder


def _arrow(column: np.ndarray) -> Any:
    """A pyarrow array over a contiguous copy of ``column`` (float64, float32 or int32).

    Built from the buffer: ``pyarrow.array`` would import pandas (~0.3 s) to
    check for pandas objects, which a run never has.
    """
    import pyarrow as pa

    col = np.ascontiguousarray(column)
    kind = {"float64": pa.float64(), "float32": pa.float32(), "int32": pa.int32()}[col.dtype.name]
    return pa.Array.from_buffers(kind, len(col), [None, pa.py_buffer(col)])


#: Writer options that shape the file, set explicitly for both writers of :class:`_ParquetFile`:
#: a pyarrow whose defaults differ (pyarrow 27 moved ``data_page_version`` to "2.0") still writes
#: the same file. Data pages stay version 1.0, which every parquet reader reads.
_PARQUET_OPTIONS = {
    "version": "2.6",
    "write_statistics": True,
    "use_deprecated_int96_timestamps": False,
    "data_page_version": "1.0",
}


class _ParquetFile:
    """``pyarrow.parquet.ParquetWriter(path, schema, **options)`` on a local file, without pyarrow.parquet.

    ``import pyarrow.parquet`` also imports ``pyarrow.fs`` (the S3, GCS, HDFS and
    Azure file systems, and ssl): about 16 ms of every ``decosim run``, for a
    writer that only ever writes a local file. The C++ writer that
    ``ParquetWriter`` wraps (``pyarrow._parquet.ParquetWriter``) is used directly;
    both get :data:`_PARQUET_OPTIONS`, so the file is the same byte for byte
    whichever writes it (tests/test_rundir.py compares them); a pyarrow without
    the private writer, or whose private writer takes other arguments, gets the
    wrapper.
    """

    def __init__(self, path: Path, schema: Any, **options: Any) -> None:
        self.where = str(path)
        self.schema = schema
        try:
            from pyarrow._parquet import ParquetWriter

            self._writer = ParquetWriter(
                self.where, schema, writer_engine_version="V2", **_PARQUET_OPTIONS, **options
            )
        except (ImportError, TypeError):  # a pyarrow whose private writer differs
            import pyarrow.parquet as pq

            self._writer = pq.ParquetWriter(self.where, schema, **_PARQUET_OPTIONS, **options)
        self.is_open = True

    def __del__(self) -> None:  # as pyarrow.parquet.ParquetWriter: a dropped writer ends its file
        if getattr(self, "is_open", False):
            self.close()

    def write_table(self, table: Any, row_group_size: int | None = None) -> None:
        """Append ``table`` (of this file's schema) as row groups of at most ``row_group_size`` rows."""
        if not table.schema.equals(self.schema, check_metadata=False):  # pyarrow.parquet's check
            raise ValueError(
                "Table schema does not match schema used to create file: \n"
                f"table:\n{table.schema!s} vs. \nfile:\n{self.schema!s}"
            )
        self._writer.write_table(table, row_group_size=row_group_size)

    def close(self) -> None:
        """Write the footer and close the file (once: a second call does nothing)."""
        if self.is_open:
            self._writer.close()
            self.is_open = False


def _group_rows(width: int, target: int, default: bool) -> int:
    """Rows per row group of ``width`` bytes each: ``target`` bytes of values, within 1024 … 2^17 rows.

    A default group (``default``) holds at least :data:`MIN_CHUNK_ROWS` rows when
    :data:`MAX_GROUP_BYTES` allows it.
    """
    rows = target // width
    if default:
        rows = max(rows, min(MIN_CHUNK_ROWS, MAX_GROUP_BYTES // width))
    return int(min(max(1024, rows), 1 << 17))


class ParquetRecorder:
    """A :class:`~decosim.recording.Recorder` that streams one case into a parquet file.

    Rows arrive in blocks from the master; they are collected up to one row
    group (about :data:`ROW_GROUP_BYTES` of values) and appended to a file
    under a hidden temporary name, which :meth:`end` renames to ``path``, also
    when the case failed or was interrupted. Memory is bounded by two row groups,
    whatever the length of the record: a full row group is encoded and written
    (zstd, byte-stream split: pyarrow's C++ writer, outside the GIL) by a
    thread of the recorder's own while the master steps on and fills the next;
    :meth:`write`, :meth:`end` and :meth:`abort` wait for it, so a failed write
    is raised by the next call and every row handed over is on disk once
    :meth:`end` returns.

    Columns: ``time`` (float64, ``t0 + r * dt`` exactly, or the times passed
    with the rows: the accepted points of error-controlled steps), one column per
    recorded signal (float64, or float32 with ``precision="float32"``) and
    ``case`` (dictionary-encoded string). Floats use the byte-stream-split
    encoding with zstd compression.

    Parameters
    ----------
    path : Path
        Final file name (absolute).
    precision : {"float64", "float32"}
        Storage type of the signal columns.
    row_group_bytes : int, optional
        Target size of a row group in memory (default :data:`ROW_GROUP_BYTES`, with
        at least :data:`MIN_CHUNK_ROWS` rows where :data:`MAX_GROUP_BYTES` allows).
    taps : sequence of decosim.taps.Tap, optional
        Handed every row group as written (in the writing thread): the metrics'
        reductions of the case without reading its file back (:mod:`decosim.taps`).
    """

    def __init__(
        self,
        path: Path,
        precision: str = "float64",
        row_group_bytes: int | None = None,
        taps: Sequence[Any] = (),
    ) -> None:
        if precision not in ("float64", "float32"):
            raise ConfigError(f"record precision must be 'float64' or 'float32', got {precision!r}")
        self.path = Path(path)
        self.precision = precision
        self.row_group_bytes = int(ROW_GROUP_BYTES if row_group_bytes is None else row_group_bytes)
        self._default_bytes = row_group_bytes is None
        self.tmp = _tmp_name(self.path)
        self.case = ""
        self.names: tuple[str, ...] = ()
        self.t0 = 0.0
        self.dt = 1.0
        self.rows = 0  # rows written to the file or buffered
        self.blocks = 0  # write() calls received
        self.max_block = 0  # largest block received (rows)
        self.row_groups = 0
        self.completed = False
        self.message = ""
        self.error: OutputError | None = None
        self.ended = False
        self.began = False
        self._writer: Any = None
        self._buf: list[np.ndarray] = []
        self._times: list[np.ndarray] = []  # the rows' times, when the steps vary
        #: What the step control did (``step = "auto"``), else None.
        self.steps: dict | None = None
        self._buffered = 0
        self._group_rows = 1
        self._pending: Any = None  # the row group being written (a Future)
        self._pool: Any = None
        self.taps = tuple(taps)

    def step_control(self, stats: dict) -> None:
        """Keep the step control's counts (``step = "auto"``) for run.json."""
        self.steps = dict(stats)

    def _fail(self, exc: OSError) -> OutputError:
        self.error = _output_error(self.path, exc)
        return self.error

    def begin(self, case: str, names: Sequence[str], t0: float, dt: float, n_rows: int) -> None:
        if "pyarrow" not in sys.modules:  # its first import: part of a `decosim` command's start-up
            from decosim._gc import paused_if_frozen

            with paused_if_frozen():
                import pyarrow  # noqa: F401
        import pyarrow as pa

        self.case, self.names, self.t0, self.dt = case, tuple(names), float(t0), float(dt)
        ftype = pa.float32() if self.precision == "float32" else pa.float64()
        fields = [pa.field("time", pa.float64())] + [pa.field(n, ftype) for n in self.names]
        fields.append(pa.field("case", pa.dictionary(pa.int32(), pa.string())))
        meta = {b"decosim.case": case.encode(), b"decosim.precision": self.precision.encode()}
        self._schema = pa.schema(fields, metadata=meta)
        width = (4 if self.precision == "float32" else 8) * max(1, len(self.names)) + 8
        self._group_rows = _group_rows(width, self.row_group_bytes, self._default_bytes)
        try:
            self._writer = _ParquetFile(
                self.tmp,
                self._schema,
                compression="zstd",
                compression_level=5,  # 2 % smaller than 3 and no slower (measured)
                use_dictionary=["case"],
                use_byte_stream_split=["time", *self.names],
            )
        except OSError as exc:
            raise self._fail(exc) from exc
        self.began = True
        for tap in self.taps:
            tap.begin(case, self.names)

    def write(self, rows: np.ndarray, times: np.ndarray | None = None) -> None:
        if self._writer is None:
            raise OutputError(f"{self.path}: write() before begin()")
        block = np.asarray(rows)
        if block.ndim != 2 or block.shape[1] != len(self.names):
            raise OutputError(
                f"{self.path}: block of shape {block.shape}, expected (rows, {len(self.names)})"
            )
        if self._pending is not None and self._pending.done():
            self._wait()  # the last row group's write error, as soon as it is known
        self.blocks += 1
        self.max_block = max(self.max_block, block.shape[0])
        with np.errstate(over="ignore"):  # a diverging run's values beyond 3.4e38 are stored as +-inf
            self._buf.append(np.array(block, dtype=np.float32 if self.precision == "float32" else np.float64))
        if times is not None:
            self._times.append(np.array(times, dtype=np.float64))
        self._buffered += block.shape[0]
        if self._buffered >= self._group_rows:
            self._flush()

    def _flush(self) -> None:
        """Hand the buffered rows to the writing thread as one row group."""
        if not self._buf:
            return
        from concurrent.futures import ThreadPoolExecutor

        self._wait()
        values = self._buf
        times = np.concatenate(self._times) if self._times else None
        self._buf, self._times, self._buffered = [], [], 0
        r0 = self.rows
        self.rows += sum(b.shape[0] for b in values)
        self.row_groups += 1
        if self._pool is None:
            self._pool = ThreadPoolExecutor(1, thread_name_prefix="decosim-parquet")
        self._pending = self._pool.submit(self._write_group, values, times, r0)

    def _wait(self) -> None:
        """Wait for the row group in writing; raise its error (an :class:`OutputError`)."""
        pending, self._pending = self._pending, None
        if pending is not None:
            pending.result()

    def _write_group(self, blocks: list[np.ndarray], times: np.ndarray | None, r0: int) -> None:
        """Encode and append rows ``r0 ...`` at ``times`` (None: the grid; in the writing thread)."""
        import pyarrow as pa

        n = sum(b.shape[0] for b in blocks)
        columns = np.empty((len(self.names), n), dtype=blocks[0].dtype)  # one contiguous row per signal
        r = 0
        for b in blocks:
            columns[:, r : r + b.shape[0]] = b.T
            r += b.shape[0]
        time = self.t0 + np.arange(r0, r0 + n) * self.dt if times is None else times
        cols = [_arrow(time)]
        cols += [_arrow(columns[j]) for j in range(columns.shape[0])]
        name = self.case.encode()
        labels = pa.Array.from_buffers(
            pa.string(), 1, [None, pa.py_buffer(np.array([0, len(name)], dtype=np.int32)), pa.py_buffer(name)]
        )
        cols.append(pa.DictionaryArray.from_arrays(_arrow(np.zeros(n, dtype=np.int32)), labels))
        table = pa.Table.from_arrays(cols, schema=self._schema)
        try:
            self._writer.write_table(table, row_group_size=n)
        except OSError as exc:
            raise self._fail(exc) from exc
        if self.taps:
            from decosim.taps import feed

            feed(self.taps, columns, time)

    def tap_results(self) -> list[Any]:
        """Each tap's result over the rows written (None where it cannot serve the case)."""
        from decosim.taps import results

        return results(self.taps, self.rows if self.ended else -1)  # every row on disk once ended

    def _stop_thread(self) -> None:
        if self._pool is not None:
            self._pool.shutdown(wait=True)
            self._pool = None

    def end(self, completed: bool, message: str = "") -> None:
        if self.ended:
            return
        self.ended = True
        self.completed, self.message = bool(completed), message
        try:
            self._wait()  # a row group still in writing: its error is raised here
        except OutputError:
            self.abort()
            raise
        if self.error is not None:  # a write failed (already raised): the file may be unreadable
            self.abort()
            return
        if self._writer is None:
            return
        try:
            self._flush()
            self._wait()
            self._stop_thread()
            self._writer.close()
            self._writer = None
            _fsync_file(self.tmp)
            os.replace(self.tmp, self.path)
            _fsync_dir(self.path.parent)
        except OutputError:
            self.abort()
            raise
        except OSError as exc:
            self.abort()
            raise (self.error or self._fail(exc)) from exc

    def abort(self) -> None:
        """Drop the temporary file (after a write error: it may be unreadable)."""
        self.ended = True
        self._buf, self._times = [], []
        with contextlib.suppress(Exception):
            self._wait()
        self._stop_thread()
        if self._writer is not None:
            with contextlib.suppress(Exception):
                self._writer.close()
            self._writer = None
        with contextlib.suppress(OSError):
            os.unlink(self.tmp)


# --------------------------------------------------------------------------- writing a folder


def _unclaimed_cases(path: Path) -> bool:
    """``path`` is an empty ``cases/`` folder.

    :meth:`RunFolderWriter.claim` makes it just before it writes ``run.json``: a
    process killed between the two (a campaign worker) leaves it behind alone, and
    the folder is still free for a run (its retry found it "not a run folder").
    """
    if path.name != "cases" or path.is_symlink() or not path.is_dir():
        return False
    try:
        return not os.listdir(path)
    except OSError:
        return False


def _is_run_folder(folder: Path) -> dict[str, Any] | None:
    """The parsed run.json if ``folder`` holds a decosim run (this or the older layout)."""
    try:
        info = json.loads((folder / RUN_FILE).read_text())
    except (OSError, ValueError):
        return None
    if not isinstance(info, dict):
        return None
    if info.get("format") == FORMAT or {"system", "cases"} <= set(info):
        return info
    return None


class RunFolderWriter:
    """Owns one output folder for the duration of a run (used by :func:`~decosim.experiment.run_system`).

    Parameters
    ----------
    out : str or Path
        The folder; resolved to an absolute path at once, so no later change
        of the working directory can move the results.
    overwrite : bool
        Clear a folder that holds another (finished) run.
    """

    def __init__(self, out: str | os.PathLike[str], overwrite: bool = False) -> None:
        if not isinstance(out, (str, os.PathLike)) or str(out) == "":
            raise ConfigError(f"out: expected a folder path, got {out!r}")
        self.out = Path(os.path.abspath(os.fspath(out)))
        self.overwrite = overwrite
        self.info: dict[str, Any] = {}
        self._created: list[Path] = []
        self._claimed = False

    # -- checks and claim -------------------------------------------------
    def check(self) -> None:
        """Refuse a folder that cannot become this run's folder (writes nothing).

        Raises
        ------
        ConfigError
            ``out`` is a file (or under one), holds another run (without
            ``overwrite``), is in use by a live run, or is a non-empty folder
            that is not a run folder.
        """
        out = self.out
        for p in (out, *out.parents):
            if p.exists() and not p.is_dir():
                raise ConfigError(f"--out {out}: {p} is a file, not a folder")
            if p.exists():
                break
        if not out.exists():
            return
        try:
            entries = list(os.listdir(out))
        except OSError as exc:
            raise ConfigError(f"--out {out}: cannot read the folder ({exc.strerror})") from exc
        if not entries:
            return
        info = _is_run_folder(out)
        if info is None:
            leftovers = [e for e in entries if not (_TMP.match(e) or _unclaimed_cases(out / e))]
            if leftovers:
                raise ConfigError(
                    f"--out {out}: the folder is not empty and is not a decosim run folder "
                    f"(holds {', '.join(sorted(leftovers)[:5])}); choose a new or empty folder "
                    "(--overwrite only clears decosim run folders)"
                )
            return
        if info.get("status") == "running" and not _stale(info):
            raise ConfigError(
                f"--out {out}: the folder is in use by a running decosim "
                f"(pid {info.get('pid')} on {info.get('hostname')}); choose another folder"
            )
        if not self.overwrite:
            what = info.get("system", {})
            name = what.get("name") if isinstance(what, dict) else what
            status = "interrupted" if _stale(info) else info.get("status", "unknown")  # as open_run reads it
            raise ConfigError(
                f"--out {out}: the folder holds another run's results ({name!r}, "
                f"status {status}); choose another folder or pass "
                "--overwrite (overwrite=True) to clear it first"
            )

    def _clear(self) -> None:
        """Remove the earlier run's entries, ``run.json`` last.

        A process killed part-way leaves a folder that still says it holds a run
        (which the next ``overwrite`` clears again), never a ``cases/`` without it.
        """
        out = self.out
        names = sorted(os.listdir(out), key=lambda e: e == RUN_FILE)
        for e in names:
            p = out / e
            if e in _RUN_ENTRIES or _TMP.match(e) or e.startswith(".figures.tmp-"):
                if p.is_dir() and not p.is_symlink():
                    shutil.rmtree(p)
                else:
                    p.unlink()

    def claim(self, header: Mapping[str, Any], case_names: Sequence[str], expected_rows: int) -> None:
        """Create the folder (and ``cases/``) and write run.json ``running``.

        Raises
        ------
        ConfigError
            If the folder cannot be created or written, or another run claimed it first.
        """
        self.check()
        out = self.out
        missing = [p for p in (out, *out.parents) if not p.exists()]
        try:
            for p in reversed(missing):
                p.mkdir()
                self._created.append(p)
            if self.overwrite and _is_run_folder(out) is not None:
                self._clear()
            (out / "cases").mkdir(exist_ok=True)
            if out / "cases" not in self._created:
                self._created.append(out / "cases")
        except OSError as exc:
            self.undo()
            raise ConfigError(f"--out {out}: cannot create or write the folder ({exc.strerror})") from exc
        self.info = {
            "format": FORMAT,
            "format_version": FORMAT_VERSION,
            "status": "running",
            "phase": "preparing",
            "error": None,
            **header,
            "pid": os.getpid(),
            "pid_start": _proc_start(os.getpid()),
            "hostname": _hostname(),
            "command": list(sys.argv),
            "cwd": os.getcwd(),
            "started": _now(),
            "updated": _now(),
            "finished": None,
            "seconds": None,
            "phases": {"preparing": _now()},
            "cases": {
                name: {
                    "index": i,
                    "status": "pending",
                    "completed": False,
                    "file": None,
                    "rows": 0,
                    "expected_rows": expected_rows,
                    "seconds": None,
                    "error": None,
                }
                for i, name in enumerate(case_names)
            },
            "files": {},
        }
        try:
            atomic_write(out / RUN_FILE, self._dump(), exclusive=True, durable=False)
        except FileExistsError:
            raise ConfigError(f"--out {out}: another run claimed the folder first; choose another") from None
        except OutputError as exc:
            self.undo()
            raise ConfigError(f"--out {out}: cannot write into the folder ({exc})") from exc
        self._claimed = True

    def undo(self) -> None:
        """Remove everything this run wrote (an input error before the first step)."""
        with contextlib.suppress(OSError):
            if self._claimed:
                os.unlink(self.out / RUN_FILE)
        for name in ("gains.json", "metrics.csv"):
            if name in self.info.get("files", {}):
                with contextlib.suppress(OSError):
                    os.unlink(self.out / name)
        for p in reversed(self._created):
            with contextlib.suppress(OSError):
                p.rmdir()
        self._claimed = False
        self._created = []

    # -- updates ------------------------------------------------------------
    def _dump(self) -> str:
        return json.dumps(_jsonable(self.info), indent=2, allow_nan=False) + "\n"

    def save(self, durable: bool = False, **changes: Any) -> None:
        """Update top-level fields and rewrite run.json atomically.

        Only the final state (:meth:`finish`) is ``durable`` (fsynced): every
        result file is fsynced before it, so a ``run.json`` that survives a
        power cut saying ``completed`` has its results on disk; a lost
        intermediate update only makes the run look interrupted.
        """
        self.info.update(changes)
        self.info["updated"] = _now()
        if "phase" in changes:  # when each phase began
            self.info.setdefault("phases", {})[changes["phase"]] = self.info["updated"]
        atomic_write(self.out / RUN_FILE, self._dump(), durable=durable)

    def case(self, name: str, **changes: Any) -> None:
        """Update one case's entry and rewrite run.json."""
        entry = self.info["cases"][name]
        entry.update(changes)
        entry["completed"] = entry["status"] == "completed"
        self.save()

    def finish(self, status: str, error: str | None = None, seconds: float | None = None) -> None:
        """Write the final status (best effort after a disk error)."""
        for entry in self.info["cases"].values():
            if entry["status"] == "running":
                entry["status"] = "interrupted" if status == "interrupted" else "failed"
                entry["completed"] = False
        self.save(durable=True, status=status, error=error, finished=_now(), seconds=seconds)

    def write_json(self, name: str, data: Any) -> Path:
        """Write ``name`` (a JSON file) atomically and list it in run.json."""
        path = self.out / name
        atomic_write(path, json.dumps(_jsonable(data), indent=2, allow_nan=False) + "\n")
        self.info["files"][name.split(".")[0]] = name
        return path

    def write_csv(self, name: str, frame: Any) -> Path:
        """Write a DataFrame as CSV atomically and list it in run.json."""
        path = self.out / name
        atomic_write(path, frame.to_csv(index=False))
        self.info["files"][name.split(".")[0]] = name
        return path

    def cleanup_tmp(self) -> None:
        """Remove this process's temporary files (after an interruption)."""
        pid = f".tmp-{os.getpid()}"
        for folder in (self.out, self.out / "cases"):
            with contextlib.suppress(OSError):
                for e in os.listdir(folder):
                    if e.endswith(pid) and e.startswith("."):
                        p = folder / e
                        with contextlib.suppress(OSError):
                            shutil.rmtree(p) if p.is_dir() else p.unlink()
        with contextlib.suppress(OSError):
            shutil.rmtree(self.out / f".figures.tmp-{os.getpid()}")


# --------------------------------------------------------------------------- reading a folder


@dataclasses.dataclass(frozen=True)
class CaseInfo:
    """One case of a run folder, as run.json records it.

    Attributes
    ----------
    name : str
        Case name.
    index : int
        Position in the run (0-based).
    status : str
        One of :data:`CASE_STATUSES` (after the stale-process rule).
    rows : int
        Rows in its parquet file (0 when it has none).
    expected_rows : int
        Rows a complete case has.
    seconds : float or None
        Wall time of the case.
    file : Path or None
        Its parquet file (absolute), None when no rows were kept.
    error : str or None
        Why it failed or stopped.
    ended_by : str or None
        The unit that ended it early (status ``ended``).
    message : str or None
        ``"ended by <unit> at t = ..."`` (status ``ended``).
    """

    name: str
    index: int
    status: str
    rows: int
    expected_rows: int
    seconds: float | None
    file: Path | None
    error: str | None
    ended_by: str | None = None
    message: str | None = None


class RunFolder:
    """A run's output folder, read back (:func:`open_run`).

    Implements :class:`decosim.family.RunData`, so plant families compute
    their metrics and figures from a folder on disk (one case at a time).

    Attributes
    ----------
    path : Path
        The folder (absolute).
    info : dict
        run.json as read (``status`` corrected by the stale-process rule).
    status : str
        ``running``, ``completed``, ``failed`` or ``interrupted``.
    cases : dict of str to CaseInfo
        Every selected case in run order, with its status.
    """

    def __init__(self, path: str | os.PathLike[str]) -> None:
        if not isinstance(path, (str, os.PathLike)) or not os.fspath(path):
            raise ConfigError(
                "open_run: expected the path of a run folder (str or Path), "
                f"got {type(path).__name__} {path!r:.80}"
            )
        self.path = Path(os.path.abspath(os.fspath(path)))
        file = self.path / RUN_FILE
        if not self.path.is_dir():
            raise ConfigError(f"{self.path}: no such run folder")
        try:
            info = json.loads(file.read_text())
        except FileNotFoundError:
            raise ConfigError(f"{self.path}: not a decosim run folder (no {RUN_FILE})") from None
        except (OSError, ValueError) as exc:
            raise ConfigError(f"{file}: cannot read ({exc})") from exc
        if not isinstance(info, dict) or not isinstance(info.get("cases"), dict):
            raise ConfigError(f"{file}: not a decosim run.json (expected an object with 'cases')")
        self.stale = _stale(info)
        if self.stale:
            info["status"] = "interrupted"
            info.setdefault("error", None)
            info["error"] = info["error"] or (
                f"the run's process (pid {info.get('pid')}) ended without finishing it"
            )
        self.info = info
        self.status: str = str(info.get("status", "unknown"))
        cases: dict[str, CaseInfo] = {}
        for i, (name, e) in enumerate(info["cases"].items()):
            if not isinstance(e, dict):
                continue
            st = e.get("status") or ("completed" if e.get("completed") else "failed")
            if st == "running" and self.status != "running":
                st = "interrupted"
            f = e.get("file")
            path_f = (self.path / f) if f else None
            if path_f is not None and not path_f.is_file():
                path_f = None
            cases[name] = CaseInfo(
                name=name,
                index=int(e.get("index", i)),
                status=st,
                rows=int(e.get("rows", 0) or 0) if path_f is not None else 0,
                expected_rows=int(e.get("expected_rows", e.get("steps", 0)) or 0),
                seconds=e.get("seconds"),
                file=path_f,
                error=e.get("error"),
                ended_by=e.get("ended_by"),
                message=e.get("message"),
            )
        self.cases = cases

    # -- RunData ----------------------------------------------------------------
    @property
    def meta(self) -> Mapping[str, Any]:
        """The system's ``meta`` table (family, floors, ...)."""
        return self.info.get("meta", {}) or {}

    @property
    def designs(self) -> Mapping[str, Any]:
        """What gains.json holds ({} when there is none)."""
        try:
            return json.loads((self.path / "gains.json").read_text())
        except FileNotFoundError:
            return {}
        except (OSError, ValueError) as exc:
            raise ConfigError(f"{self.path / 'gains.json'}: cannot read ({exc})") from exc

    @property
    def case_names(self) -> tuple[str, ...]:
        """Cases that have rows, in run order."""
        return tuple(c.name for c in self.cases.values() if c.file is not None and c.rows > 0)

    @property
    def columns(self) -> tuple[str, ...]:
        """The recorded signal columns (without ``time`` and ``case``)."""
        import pyarrow.parquet as pq

        for c in self.cases.values():
            if c.file is not None:
                names = _read_parquet(pq.read_schema, c.file).names
                return tuple(n for n in names if n not in ("time", "case"))
        return ()

    def _case(self, case: str) -> CaseInfo:
        if case not in self.cases:
            raise ConfigError(f"{self.path}: no case {case!r} (cases: {', '.join(self.cases)})")
        return self.cases[case]

    def read_case(self, case: str, columns: Sequence[str] | None = None) -> Any:
        """``time`` plus the requested recorded columns (all when None) of one case.

        Requested columns that were not recorded are left out (a plant family asks
        for every column it can use; :meth:`frame` is strict). A case without rows
        (failed before its first one) gives an empty table.
        """
        import pandas as pd
        import pyarrow.parquet as pq

        info = self._case(case)
        cols = None if columns is None else ["time", *[c for c in columns if c != "time"]]
        if info.file is None:
            return pd.DataFrame({c: pd.Series(dtype=float) for c in (cols or ["time"])})
        if cols is not None:
            known = set(_read_parquet(pq.read_schema, info.file).names)
            cols = [c for c in cols if c in known]
        table = _read_parquet(pq.read_table, info.file, columns=cols)
        if "case" in table.column_names:
            table = table.drop(["case"])
        return table.to_pandas()

    def frame(self, cases: Sequence[str] | None = None, columns: Sequence[str] | None = None) -> Any:
        """The stacked results: ``time``, the columns, and a ``case`` categorical column.

        Parameters
        ----------
        cases : sequence of str, optional
            These cases (default: every case with rows, whatever its status).
        columns : sequence of str, optional
            These recorded columns (default: all).

        Raises
        ------
        ConfigError
            For an unknown case or column, names that are not strings, or a
            case file that cannot be read (naming the file).
        """
        import pandas as pd

        cases = _names("cases", cases)
        columns = _names("columns", columns)
        names = list(self.case_names) if cases is None else [self._case(c).name for c in cases]
        if columns is not None:
            known = set(self.columns)
            bad = [c for c in columns if c not in known and c != "time"]
            if bad:
                raise ConfigError(
                    f"{self.path}: no recorded column(s) {bad} (recorded: {', '.join(sorted(known))})"
                )
        parts = [self.read_case(c, columns) for c in names]
        if not parts:
            return pd.DataFrame(columns=["time", "case"])
        df = pd.concat(parts, ignore_index=True)
        df["case"] = pd.Categorical(np.repeat(names, [len(p) for p in parts]), categories=names)
        return df

    # -- other files -------------------------------------------------------------
    @property
    def metrics(self) -> Any:
        """metrics.csv as a DataFrame, or None when the run wrote none."""
        import pandas as pd

        path = self.path / "metrics.csv"
        if not path.is_file():
            return None
        return pd.read_csv(path)

    @property
    def figures(self) -> tuple[Path, ...]:
        """The figure files (``figures/``)."""
        folder = self.path / "figures"
        if not folder.is_dir():
            return ()
        return tuple(sorted(p for p in folder.rglob("*") if p.is_file() and not p.name.startswith(".")))

    def table(self) -> str:
        """A printable summary: status and one line per case."""
        sysinfo = self.info.get("system", {})
        name = sysinfo.get("name") if isinstance(sysinfo, dict) else sysinfo
        lines = [f"{self.path}: {name} — {self.status}"]
        if self.info.get("error"):
            lines.append(f"  error: {self.info['error']}")
        elif self.status == "ended" and self.info.get("message"):
            lines.append(f"  {self.info['message']}")
        width = max([4, *(len(c) for c in self.cases)])
        lines.append(f"  {'case':{width}s}  {'status':11s}  {'rows':>14s}  {'seconds':>8s}  file")
        for c in self.cases.values():
            secs = f"{c.seconds:.2f}" if isinstance(c.seconds, (int, float)) else "-"
            rows = f"{c.rows}/{c.expected_rows}"
            file = c.file.relative_to(self.path).as_posix() if c.file is not None else "-"
            lines.append(f"  {c.name:{width}s}  {c.status:11s}  {rows:>14s}  {secs:>8s}  {file}")
            note = c.message if c.status == "ended" else (c.error if c.status != "completed" else None)
            if note:
                lines.append(f"  {'':{width}s}  {note}")
        return "\n".join(lines)

    def __repr__(self) -> str:
        done = sum(c.status == "completed" for c in self.cases.values())
        n = len(self.cases)
        return f"RunFolder({str(self.path)!r}, status={self.status!r}, {done}/{n} cases completed)"


def _names(what: str, value: Any) -> list[str] | None:
    """``value`` as a list of names (one str is one name); a ConfigError for anything else."""
    if value is None:
        return None
    if isinstance(value, str):
        return [value]
    if isinstance(value, Iterable) and not isinstance(value, (bytes, Mapping)):
        items = list(value)
        if all(isinstance(v, str) for v in items):
            return items
    raise ConfigError(f"{what}: expected a name or a list of names (strings), got {value!r:.120}")


def _read_parquet(read: Callable[..., Any], file: Path, **kw: Any) -> Any:
    """``read(file, **kw)`` with a damaged case file turned into a ConfigError naming it."""
    import pyarrow as pa

    try:
        return read(file, **kw)
    except (pa.ArrowException, OSError) as exc:
        raise ConfigError(
            f"{file}: cannot read this case file (damaged, truncated or not a Parquet file: {exc})"
        ) from exc


def open_run(path: str | os.PathLike[str]) -> RunFolder:
    """Read a run's output folder back.

    Works for finished, failed and interrupted runs alike (a ``running``
    status of a process that no longer exists on this host reads as
    ``interrupted``).

    Examples
    --------
    >>> run = decosim.open_run("runs/elcentro")            # doctest: +SKIP
    >>> run.status, [c.status for c in run.cases.values()]  # doctest: +SKIP
    >>> df = run.frame(columns=["floor1.drift"])            # doctest: +SKIP
    >>> df.groupby("case", observed=True)["floor1.drift"].agg(lambda s: s.abs().max())  # doctest: +SKIP

    Raises
    ------
    ConfigError
        If ``path`` is not a path (str or Path), not a run folder, or its
        run.json cannot be read.
    """
    return RunFolder(path)


@contextlib.contextmanager
def keep_cwd() -> Iterator[None]:
    """Restore the working directory after the block (fmpy may leave another one)."""
    try:
        cwd = os.getcwd()
    except OSError:
        cwd = None
    try:
        yield
    finally:
        if cwd is not None:
            with contextlib.suppress(OSError):
                if os.getcwd() != cwd:
                    os.chdir(cwd)
