"""Reductions of a case's rows computed while they are recorded, instead of read back.

A run's metrics reduce every recorded row of a case to a few numbers (peaks,
RMS values, energies, the share of commands outside their range). Reading the
case file back for them costs as much as writing it; a **tap** computes them
from the row groups a :class:`~decosim.rundir.ParquetRecorder` writes, in its
writing thread, while the case steps on (one contiguous array per signal, as
the file's columns are encoded). A tap sees the values as they are
stored (float32 where the file is), so its numbers are those of the file read
back, up to the order of the sums.

A tap that cannot serve a case (a recorded column it needs is missing, or it
failed) gives ``None`` and the metrics read that case's file as before.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any, Protocol

import numpy as np

__all__ = ["Tap", "feed", "results"]


class Tap(Protocol):
    """What a :class:`~decosim.rundir.ParquetRecorder` calls for each case it writes.

    Attributes
    ----------
    rows : int
        Rows seen since :meth:`begin`; a result serves the case only when this
        is the number of rows its file holds.
    failed : str or None
        Why the tap stopped (set by :func:`feed` when :meth:`add` raised), else None.
    """

    rows: int
    failed: str | None

    def begin(self, case: str, names: Sequence[str]) -> None:
        """Start ``case``, whose columns (after ``time``) are ``names``."""

    def add(self, columns: np.ndarray, time: np.ndarray) -> None:
        """The next rows as stored, at ``time`` [s]: ``columns[j]`` holds signal ``names[j]``."""

    def result(self) -> Any:
        """What the tap computed over every row, or None where it cannot serve the case."""


def feed(taps: Sequence[Any], columns: np.ndarray, time: np.ndarray) -> None:
    """Hand one row group to every tap; a tap that raises is dropped (``failed`` keeps why).

    The metrics then read the case file back: a tap's error costs time, never a number.
    """
    for tap in taps:
        if getattr(tap, "failed", None) is None:
            try:
                with np.errstate(all="ignore"):  # a diverged case's inf and nan propagate, as read back
                    tap.add(columns, time)
            except Exception as exc:  # the read-back computes the same numbers
                tap.failed = f"{type(exc).__name__}: {exc}"


def results(taps: Sequence[Any], rows: int) -> list[Any]:
    """Each tap's result, None for one that failed or saw another number of ``rows`` than the file has."""
    out = []
    for tap in taps:
        ok = getattr(tap, "failed", None) is None and getattr(tap, "rows", -1) == rows
        out.append(tap.result() if ok else None)
    return out
