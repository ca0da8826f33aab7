"""Recorded runs as arrays and pandas DataFrames, and the building metrics.

:class:`RunResult` holds one case (``time`` and one column per recorded signal
``<instance>.<variable>``); :func:`to_frame` stacks cases into the long table
written as ``results.parquet`` (a ``case`` column). :func:`building_metrics`
computes the Table 3-1 quantities per case and floor.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np
import pandas as pd

__all__ = ["RunResult", "building_metrics", "to_frame"]


@dataclass(frozen=True)
class RunResult:
    """One simulated case.

    Attributes
    ----------
    time : ndarray
        Communication points ``t0 + k*h``.
    values : ndarray
        ``(len(time), len(names))`` recorded values.
    names : tuple of str
        Signal names ``<instance>.<variable>``.
    case : str
        Case name.
    completed : bool
        False if the run stopped early (``message`` says why).
    """

    time: np.ndarray
    values: np.ndarray
    names: tuple[str, ...]
    case: str = "nominal"
    completed: bool = True
    message: str = ""

    @classmethod
    def truncated(
        cls, rec: np.ndarray, names: Sequence[str], case: str, t0: float, h: float, k: int, message: str
    ) -> RunResult:
        """The rows ``0 … k`` of a run that stopped early (``completed=False``)."""
        return cls(
            time=t0 + np.arange(k + 1) * h,
            values=rec[: k + 1],
            names=tuple(names),
            case=case,
            completed=False,
            message=message,
        )

    def __getitem__(self, name: str) -> np.ndarray:
        """The recorded column ``name``."""
        try:
            return self.values[:, self.names.index(name)]
        except ValueError:
            raise KeyError(f"{name!r} was not recorded (recorded: {', '.join(self.names)})") from None

    def to_pandas(self) -> pd.DataFrame:
        """DataFrame with ``time``, one column per signal, and ``case``."""
        df = pd.DataFrame(self.values, columns=list(self.names))
        df.insert(0, "time", self.time)
        df["case"] = self.case
        df.attrs["completed"] = self.completed
        if self.message:
            df.attrs["message"] = self.message
        return df


def to_frame(results: Sequence[RunResult]) -> pd.DataFrame:
    """Stack runs into one table (rows: communication steps of every case)."""
    frames = [r.to_pandas() for r in results]
    df = pd.concat(frames, ignore_index=True) if frames else pd.DataFrame()
    if frames:
        df["case"] = pd.Categorical(df["case"], categories=[r.case for r in results])
    return df


def building_metrics(
    df: pd.DataFrame,
    floors: Sequence[str],
    sliding: Mapping[str, tuple[str, float]] | None = None,
) -> pd.DataFrame:
    """Per case and floor: the quantities of Table 3-1 and Figs. 3-10 … 3-16.

    Parameters
    ----------
    df : DataFrame
        Stacked results (:func:`to_frame`) with ``<floor>.x``, ``<floor>.drift``,
        ``<floor>.f`` and, where recorded, ``<floor>.u`` columns.
    floors : sequence of str
        Floor instance names, bottom to top.
    sliding : dict, optional
        ``floor -> (controller, beta)``: adds ``sliding_held``, the fraction of
        communication points at which that controller's ``|sigma| <= beta``
        (the ISM boundary layer); NaN where the controller did not act.

    Returns
    -------
    DataFrame
        Columns ``case, floor, max_abs_x, max_abs_drift, f_min, f_max, u_min, u_max``
        (metres and newtons; ``u`` is the command the damper receives, after faults).
    """
    rows = []
    for case, sub in df.groupby("case", observed=True, sort=False):
        for i, fl in enumerate(floors, start=1):
            row = {"case": case, "floor": i, "instance": fl}
            row["max_abs_x"] = float(np.nanmax(np.abs(sub[f"{fl}.x"])))
            row["max_abs_drift"] = float(np.nanmax(np.abs(sub[f"{fl}.drift"])))
            f = sub[f"{fl}.f"] if f"{fl}.f" in sub else pd.Series([np.nan])
            row["f_min"], row["f_max"] = float(np.nanmin(f)), float(np.nanmax(f))
            u = sub[f"{fl}.u"] if f"{fl}.u" in sub else pd.Series([0.0])
            row["u_min"], row["u_max"] = float(np.nanmin(u)), float(np.nanmax(u))
            if sliding and fl in sliding and f"{sliding[fl][0]}.sigma" in sub:
                ctrl, beta = sliding[fl]
                sig = np.abs(sub[f"{ctrl}.sigma"].to_numpy())
                acted = bool(np.any(sub[f"{ctrl}.u_ism"].to_numpy() != 0)) if f"{ctrl}.u_ism" in sub else True
                row["sliding_held"] = float(np.mean(sig <= beta)) if acted else float("nan")
            rows.append(row)
    return pd.DataFrame(rows)
