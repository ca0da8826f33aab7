"""Component kinds: one module each (typed spec, build step, unit factory) and their registry.

A kind is a module defining a :class:`~decosim.kinds._base.ComponentSpec`
subclass with ``type: Literal["<kind>"]`` and a ``KIND``
(:class:`~decosim.kinds._base.Kind`: the spec, ``build(specs, ctx)`` and its
build phase). Adding a kind (observer, output-feedback or adaptive controller,
coordinator) is one module plus one line in :data:`_MODULES`; the parser
(:mod:`decosim.system`) and the assembly (:mod:`decosim.assembly`) do not change:
the discriminated union of component specs is built from :data:`KINDS` when
this package is imported.
"""

from __future__ import annotations

import importlib
from typing import Annotated, Any, Union

from pydantic import Field

from decosim.kinds._base import BuildContext, ComponentSpec, Kind

__all__ = ["KINDS", "BuildContext", "ComponentSpec", "Kind", "component_union"]

#: The kind modules, in the order their types are listed in messages.
_MODULES = (
    "decosim.kinds.fmu",
    "decosim.kinds.record",
    "decosim.kinds.ismc",
    "decosim.kinds.pmi_observer",
    "decosim.kinds.sof_oismc",
    "decosim.kinds.aoismc",
    "decosim.kinds.dof_oismc",
    "decosim.kinds.lqr_local",
    "decosim.kinds.coordinator",
    "decosim.kinds.hinf",
    "decosim.kinds.sum",
    "decosim.kinds.oismc",
)

#: ``type`` tag -> :class:`Kind`.
KINDS: dict[str, Kind] = {}
for _name in _MODULES:
    _kind: Kind = importlib.import_module(_name).KIND
    KINDS[_kind.type] = _kind


def component_union() -> Any:
    """``Annotated[FmuSpec | RecordSpec | ..., Field(discriminator="type")]`` over :data:`KINDS`."""
    specs = tuple(k.spec for k in KINDS.values())
    union = specs[0] if len(specs) == 1 else Union[specs]  # noqa: UP007 - built at run time
    return Annotated[union, Field(discriminator="type")]
