"""The three-subsystem benchmark of thesis sections 4.4 and 7.4 (chapters 4 and 7).

- :mod:`.generator`: system tables (observer-based OISMC, section 4.4.1; LMI + ISMC
  with PMI fault observers, section 7.4);
- :mod:`.metrics`: per case and subsystem, state by state: bounded or not, settling
  time, peak, control effort, estimation errors; RMS fault-estimation errors;
- :mod:`.figures`: analogues of Figs. 4-2 … 4-19 and 7-2 … 7-15 (numbers in the names);
- :mod:`.tables`: the printed summary with the readings used.

Importing the package registers the family ``"benchmark"`` with
:func:`decosim.family.register_family`; systems say ``meta.family = "benchmark"``.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Any

from decosim.families.benchmark.generator import (
    DESIGNS,
    FAULTS_4,
    FAULTS_7,
    benchmark_sets,
    fault_estimation_system,
    observer_system,
)
from decosim.family import register_family

__all__ = [
    "DESIGNS",
    "FAULTS_4",
    "FAULTS_7",
    "BenchmarkFamily",
    "benchmark_sets",
    "fault_estimation_system",
    "observer_system",
]


class BenchmarkFamily:
    """The :class:`decosim.family.Family` of the section 4.4 / 7.4 benchmark."""

    name = "benchmark"

    def __init__(self) -> None:
        self._section: str | None = None

    def metrics(self, run: Any) -> Any:
        """Per case and subsystem metrics (:func:`.metrics.compute_metrics`)."""
        from decosim.families.benchmark.metrics import compute_metrics

        self._section = str(run.meta.get("section", "")) or None
        return compute_metrics(run)

    def figures(
        self, run: Any, metrics: Any, out: Path, progress: Callable[[str], None] | None = None
    ) -> list[Path]:
        """Write the figures (:func:`.figures.draw_figures`)."""
        from decosim.families.benchmark.figures import draw_figures

        return draw_figures(run, metrics, Path(out), progress)

    def table(self, metrics: Any) -> str:
        """State-by-state table, PMI table and readings (:func:`.tables.metrics_table`)."""
        from decosim.families.benchmark.tables import metrics_table

        return metrics_table(metrics, self._section)


register_family("benchmark", BenchmarkFamily)
