"""Shared fixtures."""

from __future__ import annotations

from pathlib import Path

import pytest


@pytest.fixture(scope="session")
def floor_fmu() -> Path:
    """The floor plant FMU, built once (or found in the decosim cache)."""
    from decosim.fmus import fmu_path

    return fmu_path("Floor")
