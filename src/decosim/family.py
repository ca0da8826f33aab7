"""Plant families: what a kind of system adds on top of a generic run.

A family (building, generator, pendula, benchmark) is one package that knows
its plant: it generates systems, computes its metrics, draws its figures and
prints its tables. The generic modules (:mod:`decosim.experiment`, the CLI)
only ask :func:`family_of` for the family named by a system's
``meta.family`` and call the :class:`Family` methods; they know no floors or
drifts.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any, NamedTuple, Protocol

if TYPE_CHECKING:  # pandas costs ~0.3 s to import; a run without a family never needs it
    import pandas as pd

__all__ = [
    "Family",
    "FigureJob",
    "RunData",
    "family_of",
    "family_problem",
    "known_families",
    "register_family",
]


class RunData(Protocol):
    """Read access to one run's results, in memory or in an output folder."""

    meta: Mapping[str, Any]  # the system's ``meta`` table (family, floors, ...)
    designs: Mapping[str, Any]  # what gains.json holds
    case_names: tuple[str, ...]  # in run order; only cases that have rows

    def read_case(self, case: str, columns: Sequence[str] | None = None) -> pd.DataFrame:
        """``time`` plus the requested recorded columns (all when None) of one case."""


class FigureJob(NamedTuple):
    """One figure a family draws: its file name and the call that writes it.

    ``draw()`` writes the figure and returns its path (None: nothing to draw).
    Jobs are independent of each other, so a run may draw them in any process
    that holds the same run data (:mod:`decosim.figure_pool`, which starts the
    heaviest first: ``weight`` is a job's cost relative to a one-panel figure).
    """

    name: str
    draw: Callable[[], Path | None]
    weight: float = 1.0


class Family(Protocol):
    """What a plant family provides. Every method may return nothing (None / empty).

    A family may also split its figures into :class:`FigureJob` lists, so that a
    run draws them beside its cases (:mod:`decosim.figure_pool`):
    ``case_jobs(run, case, out)``, the figures that need one case's rows alone,
    asked for as soon as that case's file is complete, and ``rest_jobs(run,
    metrics, out)``, the others; ``figures`` then draws the same figures as the
    two lists together.

    And it may compute its metrics while each case is recorded instead of
    reading the case files back: ``case_tap(run)`` gives a
    :class:`decosim.taps.Tap` for one case (or None), and ``metrics(run,
    streamed=...)`` takes ``{case: tap result}`` for the cases its taps served.
    """

    name: str

    def metrics(self, run: RunData) -> pd.DataFrame | None:
        """Per case and subsystem metrics, with units in the column names."""

    def figures(self, run: RunData, metrics: pd.DataFrame | None, out: Path,
                progress: Callable[[str], None] | None = None) -> list[Path]:
        """Write the family's figures into ``out``; ``progress(name)`` before each."""

    def table(self, metrics: pd.DataFrame) -> str:
        """The printed summary (e.g. Table 3-1's layout)."""


_FAMILIES: dict[str, Callable[[], Family]] = {}


def register_family(name: str, factory: Callable[[], Family]) -> None:
    """Register ``factory`` (called lazily) for systems whose ``meta.family`` is ``name``."""
    _FAMILIES[name] = factory


def known_families() -> tuple[str, ...]:
    """The family names a system may give: those registered and every package in :mod:`decosim.families`."""
    import pkgutil

    import decosim.families

    found = {m.name for m in pkgutil.iter_modules(decosim.families.__path__) if m.ispkg}
    return tuple(sorted(found | set(_FAMILIES)))


def family_problem(meta: Mapping[str, Any]) -> str | None:
    """What is wrong with ``meta.family`` (``"expected ..., got ..."``), or None when it names a family."""
    name = meta.get("family")
    if name is None or name in _FAMILIES:
        return None
    known = known_families()
    if isinstance(name, str) and name in known:
        return None
    from decosim.hints import did_you_mean

    hint = did_you_mean(name, known) if isinstance(name, str) else ""
    return f"expected a plant family ({', '.join(known)}), got {name!r}{hint}"


def family_of(meta: Mapping[str, Any], source: str | Path | None = None) -> Family | None:
    """The family a system's ``meta`` names, or None for a generic system.

    Raises
    ------
    ConfigError
        ``meta.family`` names no family (the message names ``source``, the
        known families and the closest one). An import error inside an existing
        family's module propagates as it is.
    """
    from decosim.errors import ConfigError

    name = meta.get("family")
    if name is None and "floors" in meta:  # systems written before meta.family existed
        name = "building"
    if name is None:
        return None
    label = str(source) if source is not None else "<system>"
    problem = family_problem({"family": name})
    if problem is not None:
        raise ConfigError(f"{label}: meta.family: {problem}")
    if name not in _FAMILIES:
        import importlib

        # families live in decosim.families.<name> and register themselves on import
        importlib.import_module(f"decosim.families.{name}")
    factory = _FAMILIES.get(name)
    if factory is None:
        raise ConfigError(f"{label}: meta.family: the package decosim.families.{name} registers no family")
    return factory()
