"""Compatibility: the building generator now lives in :mod:`decosim.families.building`."""

from decosim.families.building.generator import (
    SCENARIO_2732,
    THESIS_CASES,
    building_system,
    building_toml,
    fault_cases,
    floor_names,
    storey_profile,
)

__all__ = [
    "SCENARIO_2732",
    "THESIS_CASES",
    "building_system",
    "building_toml",
    "fault_cases",
    "floor_names",
    "storey_profile",
]
