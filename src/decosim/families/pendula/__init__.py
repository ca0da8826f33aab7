"""The pendula family: the two spring-coupled inverted pendula of thesis section 6.4 (chapter 6).

- :mod:`.generator`: the system table (:func:`pendula_system`; dynamic output
  feedback + OISMC, the cases of section 6.4.2, the readings chosen);
- metrics, figures and the printed table: :mod:`decosim.families.loops`.

Importing the package registers the family ``"pendula"``.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Any

from decosim.families.pendula.generator import (
    FIGURES,
    PRINTED_MU,
    THESIS_CASES,
    pendula_cases,
    pendula_system,
)
from decosim.family import register_family

__all__ = ["FIGURES", "PRINTED_MU", "THESIS_CASES", "PendulaFamily", "pendula_cases", "pendula_system"]

LABELS = {"theta": "angle theta [rad]"}


class PendulaFamily:
    """The :class:`decosim.family.Family` of the section 6.4 pendula."""

    name = "pendula"

    def metrics(self, run: Any) -> Any:
        """Per case, loop and subsystem (:func:`decosim.families.loops.loop_metrics`)."""
        from decosim.families.loops import loop_metrics

        return loop_metrics(run)

    def figures(
        self, run: Any, metrics: Any, out: Path, progress: Callable[[str], None] | None = None
    ) -> list[Path]:
        """The analogues of Figs. 6-3 … 6-8."""
        from decosim.families.loops import draw_loop_figures

        return draw_loop_figures(run, Path(out), progress, labels=LABELS)

    def table(self, metrics: Any) -> str:
        """Per case, loop and pendulum, and the readings used."""
        from decosim.families.loops import loops_table

        return loops_table(metrics, "Section 6.4.2: dynamic output feedback + OISMC (coupled pendula)")


register_family("pendula", PendulaFamily)
