"""The generator family: the single machine on an infinite bus of thesis section 5.4 (chapter 5).

- :mod:`.generator`: the system table (:func:`generator_system`; OISMC and
  AOISMC loops side by side, the cases of section 5.4.2, the readings chosen);
- metrics, figures and the printed table: :mod:`decosim.families.loops`
  (bounded, settling time, peak ``|y|``, control effort, the adaptive gains).

Importing the package registers the family ``"generator"``.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Any

from decosim.families.generator.generator import (
    AOISMC_PARAMETERS,
    LOOPS,
    PRINTED_GAINS,
    THESIS_CASES,
    generator_cases,
    generator_gains,
    generator_system,
)
from decosim.family import register_family

__all__ = [
    "AOISMC_PARAMETERS",
    "LOOPS",
    "PRINTED_GAINS",
    "THESIS_CASES",
    "GeneratorFamily",
    "generator_cases",
    "generator_gains",
    "generator_system",
]

#: axis labels of the primary signals
LABELS = {"delta": "rotor angle delta [rad]", "lambda_fq": "flux lambda_fq"}


class GeneratorFamily:
    """The :class:`decosim.family.Family` of the section 5.4 generator."""

    name = "generator"

    def metrics(self, run: Any) -> Any:
        """Per case, loop and subsystem (:func:`decosim.families.loops.loop_metrics`)."""
        from decosim.families.loops import loop_metrics

        return loop_metrics(run)

    def figures(
        self, run: Any, metrics: Any, out: Path, progress: Callable[[str], None] | None = None
    ) -> list[Path]:
        """The analogues of Figs. 5-3 … 5-10, with the adaptive gains."""
        from decosim.families.loops import draw_loop_figures

        return draw_loop_figures(run, Path(out), progress, labels=LABELS, adaptive=True)

    def table(self, metrics: Any) -> str:
        """OISMC against AOISMC per case and subsystem, and the readings used."""
        from decosim.families.loops import loops_table

        return loops_table(metrics, "Section 5.4.2: OISMC against AOISMC (generator on an infinite bus)")


register_family("generator", GeneratorFamily)
