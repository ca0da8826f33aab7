"""The building family: N-storey shear buildings with MR dampers (thesis chapter 3).

- :mod:`.generator`: system tables (``decosim new building``), storey profiles, fault cases;
- :mod:`.metrics`: structural criteria per case and storey, benchmark J criteria;
- :mod:`.figures`: time histories, envelopes, hysteresis, sliding variable;
- :mod:`.tables`: the printed summary (Table 3-1's layout).

Importing the package registers the family ``"building"`` with
:func:`decosim.family.register_family`; systems say ``meta.family = "building"``.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Any

from decosim.families.building.generator import (
    GEOMETRIES,
    PASSIVE_ON_V,
    SCENARIO_2732,
    THESIS_CASES,
    StoreyTable,
    building_system,
    building_toml,
    fault_cases,
    floor_names,
    rayleigh_coefficients,
    storey_profile,
)
from decosim.family import register_family

__all__ = [
    "GEOMETRIES",
    "PASSIVE_ON_V",
    "SCENARIO_2732",
    "THESIS_CASES",
    "BuildingFamily",
    "StoreyTable",
    "building_system",
    "building_toml",
    "fault_cases",
    "floor_names",
    "rayleigh_coefficients",
    "storey_profile",
]


class BuildingFamily:
    """The :class:`decosim.family.Family` of buildings."""

    name = "building"

    def metrics(self, run: Any, streamed: Any = None) -> Any:
        """Per case and storey criteria (:func:`.metrics.compute_metrics`); ``streamed``: the taps' cases."""
        from decosim.families.building.metrics import compute_metrics

        return compute_metrics(run, streamed)

    def case_tap(self, run: Any) -> Any:
        """The criteria of one case computed while it is recorded (:class:`.streamed.BuildingTap`)."""
        from decosim.families.building.metrics import layout
        from decosim.families.building.streamed import BuildingTap

        lay = layout(run)
        return BuildingTap(lay) if lay is not None else None

    def figures(
        self, run: Any, metrics: Any, out: Path, progress: Callable[[str], None] | None = None
    ) -> list[Path]:
        """Write the figures (:func:`.figures.draw_figures`)."""
        from decosim.families.building.figures import draw_figures

        return draw_figures(run, metrics, Path(out), progress)

    def case_jobs(self, run: Any, case: str, out: Path) -> list[Any]:
        """The figures of one case alone (:func:`.figures.case_jobs`)."""
        from decosim.families.building.figures import case_jobs

        return case_jobs(run, case, Path(out))

    def rest_jobs(self, run: Any, metrics: Any, out: Path) -> list[Any]:
        """The figures of every case and the metrics (:func:`.figures.rest_jobs`)."""
        from decosim.families.building.figures import rest_jobs

        return rest_jobs(run, metrics, Path(out))

    def table(self, metrics: Any) -> str:
        """Cases side by side, Table 3-1's layout, the J criteria (:func:`.tables.metrics_table`)."""
        from decosim.families.building.tables import metrics_table

        return metrics_table(metrics)


register_family("building", BuildingFamily)
