"""Execution engines of :class:`decosim.master.Master`.

The Python loop in :mod:`decosim.master` is the reference. :mod:`decosim.engine.native`
runs the same algorithm in a compiled C kernel (``kernel.c``, built with the
system C compiler on first use) when every enabled unit and fault of a run has
a native form: FMI 2.0 FMUs (:class:`~decosim.fmu_unit.FmuUnit`), records
(:class:`~decosim.records.RecordUnit`), single-input ISMC controllers
(:class:`~decosim.controllers.ismc.IsmcController`) and step/stuck/noise faults.
"""

from __future__ import annotations

__all__ = ["ENGINES"]

#: Values of ``Master(engine=...)``.
ENGINES = ("auto", "python", "native")
