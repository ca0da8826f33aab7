"""Built-in examples: ``decosim run <name>``."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

from decosim.building import building_system
from decosim.errors import ConfigError
from decosim.system import SystemSpec, parse_system

__all__ = ["EXAMPLES", "example"]

#: name -> (description, builder of the system table)
EXAMPLES: dict[str, tuple[str, Callable[[], dict[str, Any]]]] = {
    "building-elcentro": (
        "3-floor building of thesis section 3.4 under El Centro 1940 (PEER RSN6 180), 53.7 s: "
        "no damper, passive, LMI+ISMC (Alg. 3-2) and the four fault cases",
        lambda: building_system(3, name="building-elcentro"),
    ),
    "building-moderate": (
        "the same building under El Centro scaled to 10 % (PGA 0.028 g), 20 s, with mu from "
        "Eq. 3-12 bounds: the ISM holds the sliding mode, also with 70 % faults",
        lambda: building_system(3, scale=0.1, stop=20.0, ismc="bound", name="building-moderate"),
    ),
    "building-overlapping": (
        "the building-elcentro cases with known interconnections (section 3.4.4): sliding surface "
        "Eq. 3-51 and overlapping gains of Algorithm 3-6",
        lambda: building_system(3, design="3-6", interconnections="known", name="building-overlapping"),
    ),
    "building-quick": (
        "the same building, first 10 s of the record, no damper / passive / semi-active / 70% fault",
        lambda: _quick(),
    ),
}


def _quick() -> dict[str, Any]:
    table = building_system(3, stop=10.0, name="building-quick")
    keep = {"no damper", "passive", "semi-active", "70% fault floor 1"}
    table["cases"] = [c for c in table["cases"] if c["name"] in keep]
    return table


def example(name: str) -> SystemSpec:
    """The built-in example ``name`` as a checked :class:`SystemSpec`."""
    if name not in EXAMPLES:
        raise ConfigError(f"unknown example {name!r}; known: {', '.join(EXAMPLES)}")
    return parse_system(EXAMPLES[name][1]())
