"""Execution engines of :class:`decosim.master.Master`.

The Python loop in :mod:`decosim.master` is the reference. :mod:`decosim.engine.native`
runs the same algorithm in a compiled C kernel (``kernel.c``, built with the
system C compiler on first use) when every enabled unit of a run has a native
descriptor (:mod:`decosim.engine.protocol`: FMI 2.0 FMUs, records, and every
:class:`~decosim.symbolic.SymbolicUnit` and ISMC controller through the C
generated from its law) and every fault is a step, stuck or noise fault.
"""

from __future__ import annotations

__all__ = ["ENGINES"]

#: Values of ``Master(engine=...)``.
ENGINES = ("auto", "python", "native")
