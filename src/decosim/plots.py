"""Compatibility: the building figures now live in :mod:`decosim.families.building.figures`."""

from decosim.families.building.figures import building_figures

__all__ = ["building_figures"]
