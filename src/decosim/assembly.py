"""Turn a :class:`~decosim.system.SystemSpec` into runtime units.

Generic over the component kinds of :mod:`decosim.kinds`: the kinds are built
phase by phase (sources and plants, then the controllers designed from them),
each kind getting **all** of its components at once so it can design them
together (the one-shot LMI designs of chapter 3). What each kind builds — FMU
resolution and parameter checks (:mod:`decosim.kinds.fmu`), record loading
(:mod:`decosim.kinds.record`), ISMC linearisation, LMI design and ``mu``
sizing (:mod:`decosim.kinds.ismc`) — lives in that kind's module.
"""

from __future__ import annotations

import contextlib
from dataclasses import dataclass, field
from typing import Any

from decosim.kinds import KINDS, BuildContext
from decosim.kinds.fmu import resolve_fmu
from decosim.system import SystemSpec
from decosim.units import Unit

__all__ = ["Assembly", "assemble", "resolve_fmu"]


@dataclass
class Assembly:
    """Runtime units plus what was designed for them (written as ``gains.json``)."""

    units: list[Unit]
    designs: dict[str, dict[str, Any]] = field(default_factory=dict)

    def unit(self, name: str) -> Unit:
        """The unit called ``name``."""
        for u in self.units:
            if u.name == name:
                return u
        raise KeyError(name)


def assemble(system: SystemSpec) -> Assembly:
    """Build every unit of ``system`` (and design its controllers).

    Raises
    ------
    ConfigError, FmuError, RecordError
        With the file and field of the offending component.
    """
    ctx = BuildContext(system)
    try:
        for kind in sorted(KINDS.values(), key=lambda k: k.phase):
            specs = [c for c in system.components if c.type == kind.type]
            if specs:
                kind.build(specs, ctx)
    except BaseException:
        for u in ctx.units.values():
            with contextlib.suppress(Exception):  # best effort while reporting the first error
                u.terminate()
        raise
    return Assembly([ctx.units[c.name] for c in system.components], ctx.designs)
