"""Read each recorded column of a run once for its metrics and figures.

A family's metrics and figures ask for the same case columns several times
(every figure of a case, every chunk of floors). :class:`CachedRun` wraps a
:class:`decosim.family.RunData` and keeps the columns it has read, up to a
byte budget (the least recently used case goes first), so the case files are
read once and a 1000-storey building does not hold every column in memory.
"""

from __future__ import annotations

from collections import OrderedDict
from collections.abc import Sequence
from typing import Any

import numpy as np

__all__ = ["DEFAULT_BUDGET", "CachedRun"]

#: bytes of column data a :class:`CachedRun` keeps (the reads beyond it are not kept): the
#: few cases of a thesis example fit; a tall building's metrics, read in chunks of floors,
#: stay within it instead of holding every column they have read
DEFAULT_BUDGET = 64 * 2**20


class CachedRun:
    """``run`` with :meth:`read_case` served from the columns already read.

    Parameters
    ----------
    run : RunData
        The run (``read_case``, ``case_names``, ``meta``, ...); every other
        attribute is the run's own.
    budget : int
        Bytes of column data kept at most.
    """

    def __init__(self, run: Any, budget: int = DEFAULT_BUDGET) -> None:
        self._run = run
        self._budget = int(budget)
        self._cols: OrderedDict[str, dict[str, np.ndarray]] = OrderedDict()
        self._missing: dict[str, set[str]] = {}
        self._full: set[str] = set()
        self._files: dict[str, Any] = {}
        self._paths: dict[str, Any] = {}
        self.reads = 0  # read_case calls that went to the files (for tests)

    def __getattr__(self, name: str) -> Any:
        return getattr(self._run, name)

    def reopen(self, run: Any) -> None:
        """Serve ``run``, the same run read again with more cases complete; the columns read stay.

        A complete case's file does not change, so what was read of it still holds.
        """
        self._run = run

    def _size(self) -> int:
        return sum(a.nbytes for cols in self._cols.values() for a in cols.values())

    def _keep(self, case: str, new: dict[str, np.ndarray]) -> None:
        cols = self._cols.setdefault(case, {})
        cols.update(new)
        self._cols.move_to_end(case)
        while self._size() > self._budget and len(self._cols) > 1:
            old, _ = self._cols.popitem(last=False)
            self._full.discard(old)
        if self._size() > self._budget:  # one case larger than the budget: keep nothing of it
            self._cols.pop(case, None)
            self._full.discard(case)

    def read_case(self, case: str, columns: Sequence[str] | None = None) -> Any:
        """The run's ``read_case(case, columns)``, reading only columns not yet read."""
        import pandas as pd

        have = self._cols.get(case, {})
        if columns is None:
            if case in self._full and case in self._cols:
                self._cols.move_to_end(case)
                return pd.DataFrame(dict(have), copy=False)
            self.reads += 1
            frame = self._run.read_case(case)
            self._keep(case, _arrays(frame))
            if case not in self._cols:
                return frame
            self._full.add(case)
            return pd.DataFrame(dict(self._cols[case]), copy=False)
        want = ["time", *[c for c in columns if c != "time"]]
        full = case in self._full and case in self._cols
        missing = self._missing.setdefault(case, set())
        need = [] if full else [c for c in want if c not in have and c not in missing]
        got = dict(have)
        if need:
            self.reads += 1
            new = self._read_columns(case, need)
            missing.update(c for c in need if c not in new)
            got.update(new)
            self._keep(case, new)
        elif case in self._cols:
            self._cols.move_to_end(case)
        return pd.DataFrame({c: got[c] for c in want if c in got}, copy=False)

    def _parquet(self, case: str) -> Any:
        """The case file opened once (its footer of thousands of columns is parsed once), or None."""
        if case in self._files:
            return self._files[case]
        info = getattr(self._run, "cases", {}).get(case)
        path = getattr(info, "file", None)
        pf = None
        if path is not None:
            import pyarrow as pa
            import pyarrow.parquet as pq

            from decosim.errors import ConfigError

            try:
                pf = pq.ParquetFile(path)
            except (pa.ArrowException, OSError) as exc:
                raise ConfigError(
                    f"{path}: cannot read this case file (damaged, truncated or not a Parquet file: {exc})"
                ) from exc
        self._files[case] = pf
        self._paths[case] = path
        return pf

    def _read_columns(self, case: str, columns: Sequence[str]) -> dict[str, np.ndarray]:
        pf = self._parquet(case)
        if pf is None:  # not a run folder (or a case without rows): the run reads it
            return _arrays(self._run.read_case(case, list(columns)))
        import pyarrow as pa

        from decosim.errors import ConfigError

        names = set(pf.schema_arrow.names)
        want = list(dict.fromkeys(c for c in columns if c in names and c != "case"))
        try:
            table = pf.read(columns=want, use_threads=True)
        except (pa.ArrowException, OSError) as exc:
            raise ConfigError(
                f"{self._paths[case]}: cannot read this case file (damaged or truncated: {exc})"
            ) from exc
        out = {}
        for c in want:
            a = table.column(c).to_numpy()
            a.flags.writeable = False
            out[c] = a
        return out


def _arrays(frame: Any) -> dict[str, np.ndarray]:
    """A frame's columns as read-only arrays (shared by every frame served)."""
    out = {}
    for c in frame.columns:
        a = frame[c].to_numpy()
        a = a.view()
        a.flags.writeable = False
        out[c] = a
    return out
