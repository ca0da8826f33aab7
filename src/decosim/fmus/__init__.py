"""FMUs of the plants: build them from Modelica, find them in the cache, check them.

Examples
--------
>>> from decosim.fmus import fmu_path, validate
>>> path = fmu_path("Floor")  # doctest: +SKIP
>>> validate(path)  # doctest: +SKIP
[]
"""

from __future__ import annotations

from decosim.fmus.build import available_models, build_all, build_fmu, cache_dir, fmu_path
from decosim.fmus.inspect import read_fmu, validate

__all__ = [
    "available_models",
    "build_all",
    "build_fmu",
    "cache_dir",
    "fmu_path",
    "read_fmu",
    "validate",
]
