"""The native kernel against an independent loop: ``bench/bare_host.c``.

The bare C host makes the FMI calls of decosim's plan (and evaluates the
symbolic laws through their generated C) with nothing else in its loop; its
last outputs must equal those of the native engine bit for bit, which checks
the kernel's resolution visits, held and refreshed inputs, step order and law
evaluation against a loop written separately (the speed bench relies on it).
"""

from __future__ import annotations

import importlib.util
from pathlib import Path

import pytest

BENCH = Path(__file__).resolve().parents[1] / "bench" / "bench_limit.py"


@pytest.fixture(scope="module")
def bench(tmp_path_factory):
    spec = importlib.util.spec_from_file_location("bench_limit", BENCH)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    tmp = tmp_path_factory.mktemp("bare")
    return module, tmp, module.compile_host(tmp)


def _difference(bench, path: Path, case: str, stop: float) -> tuple[float, int]:
    module, tmp, exe = bench
    plan, _, step, expected = module.prepare(path, case, stop, tmp)
    return module.bare_difference(exe, plan, round(stop / step), expected), len(expected)


@pytest.mark.parametrize("case", ["passive", "semi-active"])
def test_building_bit_for_bit(bench, case):
    """Three Floor FMUs, the El Centro record and (semi-active) three ISMC laws."""
    module, tmp, _ = bench
    path = tmp / "building-3.toml"
    if not path.exists():
        module.building_system(tmp, 3, 2.0)
    diff, n = _difference(bench, path, case, 2.0)
    assert n >= 6  # every floor's outputs (and the controllers' commands) compared
    assert diff == 0.0


def test_two_fmu_bit_for_bit(bench):
    """An oscillator FMU into a feedthrough filter FMU: a resolution visit every step."""
    module, tmp, _ = bench
    diff, n = _difference(bench, module.two_fmu_system(tmp, 5.0), "", 5.0)
    assert n >= 3
    assert diff == 0.0
