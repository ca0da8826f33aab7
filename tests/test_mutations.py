"""A valid system file, mutated at random: never a traceback, never a mutation ignored.

Hypothesis drops, renames, retypes or perturbs one key of a valid system table
(NaN, infinities, huge, zero, negative and random values included) and parses
it as ``decosim run`` does before its first step: :func:`decosim.parse_system`,
then the pre-flight checks that need no assembly or stepping (the FMU
parameters of every component and case against the FMU's own model
description). Properties:

- the only exception ever raised is a :class:`~decosim.errors.DecosimError`
  (a bug would show as any other exception: a traceback for the user);
- a key renamed to a name the schema does not know is an error;
- a perturbed or retyped value is either an error or appears in the parsed
  system exactly as written (so no field is silently ignored or silently
  replaced by a default).

The run is derandomised (the same examples on every machine) and has no
deadline: the suite shares two cores with other work.
"""

from __future__ import annotations

import copy
import math
from collections.abc import Iterator, Mapping, Sequence
from pathlib import Path
from typing import Any

import pytest
from hypothesis import HealthCheck, event, given, settings
from hypothesis import strategies as st

from decosim.errors import DecosimError
from decosim.system import parse_system

N_EXAMPLES = 600


def base() -> dict[str, Any]:
    """Two floors, two controllers (given gains), a record, a noise fault, two cases."""
    floor = {"m": 6000.0, "k": 1.6e6, "c": 7.2e3, "damper_mode": 2}
    return {
        "name": "mutant",
        "simulation": {
            "step": 0.001,
            "stop": 0.01,
            "scheme": "gauss-seidel",
            "inputs": "linear",
            "engine": "auto",
        },
        "components": [
            {"name": "ground", "type": "record", "record": "builtin:elcentro-peer-180", "scale": 0.5},
            {
                "name": "floor1",
                "type": "fmu",
                "fmu": "builtin:Floor",
                "parameters": {**floor, "k_above": 1.8e6, "c_above": 5.16e3},
            },
            {"name": "floor2", "type": "fmu", "fmu": "builtin:Floor", "parameters": dict(floor)},
            {
                "name": "ctrl1",
                "type": "ismc",
                "plant": "floor1",
                "states": ["x", "v"],
                "input": "u",
                "disturbance": ["ag"],
                "gains": [[-1000.0, -100.0]],
                "mu": 20.0,
                "beta": 0.2,
            },
            {
                "name": "ctrl2",
                "type": "ismc",
                "plant": "floor2",
                "states": ["x", "v"],
                "input": "u",
                "disturbance": ["ag"],
                "design": "3-2",
                "mu": 20.0,
                "beta": 0.2,
            },
        ],
        "connections": [
            {"from": "ground.value", "to": "floor1.ag", "factor": 1.0, "offset": 0.0},
            {"from": "floor2.x", "to": "floor1.x_above"},
            {"from": "floor2.v", "to": "floor1.v_above"},
            {"from": "floor2.f", "to": "floor1.f_above"},
            {"from": "ground.value", "to": "floor2.ag", "factor": 2.0},
            {"from": "floor1.x", "to": "floor2.x_below"},
            {"from": "floor1.v", "to": "floor2.v_below"},
            {"from": "floor1.x", "to": "ctrl1.x"},
            {"from": "floor1.v", "to": "ctrl1.v"},
            {"from": "ctrl1.u", "to": "floor1.u"},
            {"from": "floor2.x", "to": "ctrl2.x"},
            {"from": "floor2.v", "to": "ctrl2.v"},
            {"from": "ctrl2.u", "to": "floor2.u", "offset": 0.5},
        ],
        "faults": [
            {
                "target": "floor2.u",
                "kind": "noise",
                "start": 0.002,
                "stop": 0.004,
                "low": 0.0,
                "high": 10.0,
                "seed": 3,
            }
        ],
        "cases": [
            {"name": "passive", "parameters": {"floor1": {"damper_mode": 1}}, "disable": ["ctrl1", "ctrl2"]},
            {"name": "fault", "faults": [{"target": "floor1.u", "kind": "step", "K": 0.7, "start": 0.003}]},
        ],
        "record": {"signals": ["ground.value", "floor1.x", "floor2.x", "ctrl1.u"]},
        "meta": {"family": "building", "floors": ["floor1", "floor2"]},
    }


# Free tables: their keys are not schema fields (meta is the user's; the others are
# FMU variable names or design inputs, checked against the FMU/algorithm when built).
FREE = {"meta", "linearize_parameters", "design_options"}
# Tables whose keys are FMU variables, checked here against the FMU's model description.
FMU_TABLES = {"parameters"}


def paths(node: Any, prefix: tuple = ()) -> Iterator[tuple]:
    """Every key/index path of the table, outside the free tables."""
    if isinstance(node, Mapping):
        for k, v in node.items():
            if k in FREE:
                continue
            yield (*prefix, k)
            yield from paths(v, (*prefix, k))
    elif isinstance(node, list):
        for i, v in enumerate(node):
            yield (*prefix, i)
            yield from paths(v, (*prefix, i))


BASE = base()
ALL_PATHS = list(paths(BASE))
KEY_PATHS = [p for p in ALL_PATHS if isinstance(p[-1], str)]


def get(node: Any, path: Sequence) -> Any:
    for k in path:
        node = node[k]
    return node


def _is_number(v: Any) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool)


NUMBER_PATHS = [p for p in ALL_PATHS if _is_number(get(BASE, p))]


NASTY = [math.nan, math.inf, -math.inf, 1e308, -1e308, 1e300, 0.0, -0.0, -1.0, 1e-300, 2**63, -(2**63), 0, -1]
OTHER_TYPES = ["x", "", 3, -7, 2.5, True, False, [], [1.0], {"a": 1}, {}]


@st.composite
def mutations(draw: st.DrawFn) -> tuple[str, tuple, Any]:
    kind = draw(st.sampled_from(["drop", "rename", "retype", "perturb"]))
    if kind in ("drop", "rename"):
        path = draw(st.sampled_from(KEY_PATHS))
        if kind == "drop":
            return kind, path, None
        new = draw(st.sampled_from(["typo", "colour", "scal", "muu", "signal", "parameter", "stpo", "seeds"]))
        new = new + draw(st.sampled_from(["", "_", "2", "zz"]))
        return kind, path, new
    path = draw(st.sampled_from(ALL_PATHS if kind == "retype" else NUMBER_PATHS))
    old = get(BASE, path)
    if kind == "retype":
        candidates = [v for v in OTHER_TYPES if type(v) is not type(old)]
        return "retype", path, draw(st.sampled_from(candidates))
    value = draw(
        st.one_of(
            st.sampled_from(NASTY),
            st.sampled_from([old * 2, -old, old + 1, old / 3]),
            st.floats(allow_nan=True, allow_infinity=True),
            st.integers(min_value=-(2**70), max_value=2**70),
        )
    )
    return kind, path, value


def apply(table: dict[str, Any], mutation: tuple[str, tuple, Any]) -> dict[str, Any]:
    kind, path, value = mutation
    t = copy.deepcopy(table)
    parent = get(t, path[:-1])
    key = path[-1]
    if kind == "drop":
        del parent[key]
    elif kind == "rename":
        if value in parent:  # never collide with a real key
            value = value + "_unknown"
        parent[value] = parent.pop(key)
    else:
        parent[key] = value
    return t


# -- reading the parsed system back -----------------------------------------------------
_ALIASES = {"from": "src", "to": "dst"}
_RECORD = {"signals": "record", "every": "record_every", "precision": "record_precision"}
_MISSING = object()


def _field(obj: Any, key: Any) -> Any:
    """``obj``'s value for the system-file key ``key`` (attribute, option or item)."""
    if isinstance(key, int):
        return list(obj)[key]
    if isinstance(obj, Mapping):
        return obj.get(key, _MISSING)
    for name in (key, _ALIASES.get(key, key)):
        if hasattr(obj, name):
            return getattr(obj, name)
    options = getattr(obj, "options", None)
    if isinstance(options, Mapping) and key in options:
        return options[key]
    extra = getattr(obj, "model_extra", None)
    if isinstance(extra, Mapping) and key in extra:
        return extra[key]
    return _MISSING


def parsed_value(system: Any, path: tuple) -> Any:
    """The value the parsed system holds for the system-file location ``path``."""
    head, rest = path[0], path[1:]
    if head == "name":
        return system.name
    if head == "simulation":
        node: Any = system
        rest = rest  # simulation.step -> system.step
    elif head == "record":
        if not rest:
            return {k: getattr(system, a) for k, a in _RECORD.items() if hasattr(system, a)}
        node = getattr(system, _RECORD.get(rest[0], rest[0]), _MISSING)
        rest = rest[1:]
    else:
        node = getattr(system, head)
    for k in rest:
        if node is _MISSING:
            return _MISSING
        node = _field(node, k)
    return node


def same(written: Any, parsed: Any) -> bool:
    """Does the parsed value say exactly what was written?"""
    if parsed is _MISSING:
        return False
    if isinstance(written, bool) or isinstance(parsed, bool):
        return type(written) is type(parsed) and written == parsed
    if isinstance(written, (int, float)) and isinstance(parsed, (int, float)):
        if math.isnan(written):
            return math.isnan(parsed)
        return float(written) == float(parsed) if isinstance(written, float) else written == parsed
    if isinstance(written, list):
        try:
            items = list(parsed)
        except TypeError:
            return False
        return len(items) == len(written) and all(same(a, b) for a, b in zip(written, items, strict=True))
    if isinstance(written, dict):
        if not isinstance(parsed, Mapping) and not hasattr(parsed, "__dict__"):
            return False
        return all(same(v, _field(parsed, k)) for k, v in written.items())
    if isinstance(written, str):
        if isinstance(parsed, (list, tuple)) and len(parsed) == 1:  # one name for a list of names
            parsed = parsed[0]
        return written == parsed or (not isinstance(parsed, (list, tuple)) and str(parsed) == written)
    return written == parsed


# -- pre-flight checks that do not step ------------------------------------------------
def _option(component: Any, key: str) -> Any:
    value = _field(component, key)
    return None if value is _MISSING else value


_FMU_VARIABLES: dict[str, tuple[Any, Any]] = {}


def preflight(system: Any) -> None:
    """Every FMU parameter (component's and cases') against the FMU's model description."""
    from decosim.assembly import resolve_fmu
    from decosim.fmu_unit import FmuUnit

    fmus = {}
    for c in system.components:
        if c.type == "fmu":
            path = resolve_fmu(str(_option(c, "fmu")), system.base_dir, getattr(c, "where", c.name))
            fmus[c.name] = FmuUnit(c.name, path, _option(c, "parameters") or {}, getattr(c, "where", c.name))
    for case in system.cases:
        for comp, values in (getattr(case, "parameters", None) or {}).items():
            if comp in fmus:
                fmus[comp].set_parameters(values)


def test_base_parses_and_reflects_every_value(floor_fmu: Path) -> None:
    system = parse_system(copy.deepcopy(BASE))
    preflight(system)
    for path in ALL_PATHS:
        written = get(BASE, path)
        assert same(written, parsed_value(system, path)), path


@settings(
    max_examples=N_EXAMPLES,
    deadline=None,
    derandomize=True,
    database=None,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large],
)
@given(mutation=mutations())
def test_mutated_system_is_an_error_or_reflected(mutation: tuple[str, tuple, Any]) -> None:
    kind, path, value = mutation
    table = apply(BASE, mutation)
    try:
        system = parse_system(table)
        preflight(system)
    except DecosimError as exc:
        message = str(exc)
        assert message.strip(), "an error without a message"
        event(f"{kind}: refused")
        return
    event(f"{kind}: accepted")
    # accepted: nothing may have been ignored
    if kind == "rename":
        in_fmu_table = any(k in FMU_TABLES for k in path[:-1] if isinstance(k, str))
        pytest.fail(
            f"renamed {'.'.join(map(str, path))} to {value!r}"
            + (" (an FMU variable)" if in_fmu_table else "")
            + " and the system was accepted"
        )
    if kind in ("retype", "perturb"):
        got = parsed_value(system, path)
        assert same(value, got), f"{'.'.join(map(str, path))} = {value!r} was accepted but parsed as {got!r}"


@pytest.fixture(scope="module", autouse=True)
def _floor_fmu_built(floor_fmu: Path) -> None:
    """The pre-flight check reads the Floor FMU's model description: build it once."""
