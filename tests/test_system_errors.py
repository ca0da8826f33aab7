"""Every bad input gives one clear error naming the file and the field.

A valid base system (2 floors, no controllers, 10 ms) is written with
:func:`decosim.building.building_toml` and one thing is broken per test. The
system is then loaded, assembled and wired exactly as ``decosim run`` does,
and the single error raised is checked.
"""

from __future__ import annotations

import copy
import itertools
import re
import zipfile
from pathlib import Path
from typing import Any, ClassVar

import numpy as np
import pytest

from decosim.assembly import assemble
from decosim.building import building_system, building_toml
from decosim.errors import (
    AlgebraicLoopError,
    ConfigError,
    DecosimError,
    FmuError,
    RecordError,
)
from decosim.fmus import read_fmu
from decosim.graph import build_graph
from decosim.master import Master
from decosim.system import ConnectionSpec, load_system
from decosim.units import PythonUnit


def base() -> dict[str, Any]:
    # connections: [0] ground.value->floor1.ag, [1] floor2.x->floor1.x_above,
    # [2] floor2.v->floor1.v_above, [3] floor2.f->floor1.f_above,
    # [4] ground.value->floor2.ag, [5] floor1.x->floor2.x_below, [6] floor1.v->floor2.v_below
    return building_system(2, stop=0.01, step=1e-3, controllers=False, cases="nominal")


def check(path: Path) -> None:
    """What ``decosim run`` does before stepping: load, assemble, wire."""
    system = load_system(path)
    asm = assemble(system)
    try:
        master = Master(asm.units, system.connections, system.step, system.scheme, system.record)
        for case in system.cases:
            master.run(system.step, case, system.faults)
    finally:
        for u in asm.units:
            u.terminate()


def write(
    tmp_path: Path, table: dict[str, Any] | None = None, text: str | None = None, name: str = "system.toml"
) -> Path:
    path = tmp_path / name
    path.write_text(text if text is not None else building_toml(table))
    return path


def error_of(path: Path, kind: type[DecosimError]) -> str:
    with pytest.raises(kind) as info:
        check(path)
    msg = str(info.value)
    assert "\n" not in msg, msg  # one line
    assert str(path.name) in msg, f"message does not name the file: {msg}"
    return msg


def test_base_system_is_valid(tmp_path: Path, floor_fmu: Path) -> None:
    check(write(tmp_path, base()))  # no error: the breakages below are the only problem


# -- connections -------------------------------------------------------------------
def test_unknown_component_in_connection(tmp_path: Path, floor_fmu: Path) -> None:
    t = base()
    t["connections"][2]["to"] = "floorX.v_above"
    msg = error_of(write(tmp_path, t), ConfigError)
    assert "connections[2].to" in msg
    assert "'floorX'" in msg
    assert "floor1" in msg  # lists the known components


def test_unknown_component_as_source(tmp_path: Path, floor_fmu: Path) -> None:
    t = base()
    t["connections"][4]["from"] = "grond.value"
    msg = error_of(write(tmp_path, t), ConfigError)
    assert "connections[4].from" in msg
    assert "'grond'" in msg


def test_unknown_variable(tmp_path: Path, floor_fmu: Path) -> None:
    t = base()
    t["connections"][2]["to"] = "floor1.speed_above"
    msg = error_of(write(tmp_path, t), ConfigError)
    assert "connections[2].to" in msg
    assert "'speed_above'" in msg
    assert "v_above" in msg  # lists the inputs there are


def test_output_used_as_destination(tmp_path: Path, floor_fmu: Path) -> None:
    t = base()
    t["connections"][2]["to"] = "floor1.x"
    msg = error_of(write(tmp_path, t), ConfigError)
    assert "connections[2].to" in msg
    assert "floor1.x is an output, not an input" in msg


def test_input_used_as_source(tmp_path: Path, floor_fmu: Path) -> None:
    t = base()
    t["connections"][3]["from"] = "floor2.u"
    msg = error_of(write(tmp_path, t), ConfigError)
    assert "connections[3].from" in msg
    assert "floor2.u is an input, not an output" in msg


def test_input_connected_twice_names_both(tmp_path: Path, floor_fmu: Path) -> None:
    t = base()
    t["connections"].append({"from": "floor2.x", "to": "floor1.ag"})
    last = len(t["connections"]) - 1
    msg = error_of(write(tmp_path, t), ConfigError)
    assert f"connections[{last}].to" in msg
    assert "connections[0]" in msg
    assert "floor1.ag" in msg


def test_malformed_signal_name(tmp_path: Path) -> None:
    t = base()
    t["connections"][1]["from"] = "floor2"
    msg = error_of(write(tmp_path, t), ConfigError)
    assert "connections[1].from" in msg
    assert "instance.variable" in msg


# -- FMUs --------------------------------------------------------------------------
def test_missing_fmu_file(tmp_path: Path) -> None:
    t = base()
    t["components"][1]["fmu"] = "no_such.fmu"
    msg = error_of(write(tmp_path, t), FmuError)
    assert "components[1] (floor1)" in msg
    assert "no_such.fmu" in msg
    assert "not found" in msg


def test_corrupt_fmu(tmp_path: Path) -> None:
    (tmp_path / "broken.fmu").write_text("this is not a zip archive\n")
    t = base()
    t["components"][2]["fmu"] = "broken.fmu"
    msg = error_of(write(tmp_path, t), FmuError)
    assert "components[2] (floor2)" in msg
    assert "broken.fmu" in msg
    assert "not a zip" in msg


def _rewrite_md(src: Path, dst: Path, edit) -> Path:
    with zipfile.ZipFile(src) as zin, zipfile.ZipFile(dst, "w") as zout:
        for item in zin.infolist():
            data = zin.read(item.filename)
            if item.filename == "modelDescription.xml":
                data = edit(data.decode()).encode()
            zout.writestr(item, data)
    return dst


def _fmi1(xml: str) -> str:
    new = xml.replace('fmiVersion="2.0"', 'fmiVersion="1.0"', 1)
    assert new != xml
    return new


def _no_cosim(xml: str) -> str:
    new = re.sub(r"<CoSimulation\b.*?</CoSimulation>", "", xml, count=1, flags=re.S)
    assert "<CoSimulation" not in new
    return new


def test_fmu_with_fmi_version_1(tmp_path: Path, floor_fmu: Path) -> None:
    bad = _rewrite_md(floor_fmu, tmp_path / "old.fmu", _fmi1)
    with pytest.raises(FmuError, match=r"old\.fmu: fmiVersion is '1\.0'; only FMI 2\.0"):
        read_fmu(bad)
    t = base()
    t["components"][1]["fmu"] = "old.fmu"
    msg = error_of(write(tmp_path, t), FmuError)
    assert "components[1] (floor1)" in msg
    assert "fmiVersion is '1.0'" in msg


def test_fmu_without_cosimulation(tmp_path: Path, floor_fmu: Path) -> None:
    bad = _rewrite_md(floor_fmu, tmp_path / "me.fmu", _no_cosim)
    with pytest.raises(FmuError, match=r"me\.fmu: no CoSimulation element"):
        read_fmu(bad)
    t = base()
    t["components"][2]["fmu"] = "me.fmu"
    msg = error_of(write(tmp_path, t), FmuError)
    assert "components[2] (floor2)" in msg
    assert "no CoSimulation element" in msg


def test_unknown_fmu_parameter(tmp_path: Path, floor_fmu: Path) -> None:
    t = base()
    t["components"][1]["parameters"]["stiffness"] = 1.0
    msg = error_of(write(tmp_path, t), ConfigError)
    assert "components[1] (floor1)" in msg
    assert "'stiffness'" in msg


# -- simulation section / file -----------------------------------------------------
def test_negative_step(tmp_path: Path) -> None:
    t = base()
    t["simulation"]["step"] = -0.001
    msg = error_of(write(tmp_path, t), ConfigError)
    assert "simulation.step" in msg
    assert "-0.001" in msg


def test_stop_not_a_multiple_of_step(tmp_path: Path) -> None:
    t = base()
    t["simulation"]["stop"] = 0.0105
    msg = error_of(write(tmp_path, t), ConfigError)
    assert "simulation.stop" in msg
    assert "0.0105" in msg


def test_invalid_toml(tmp_path: Path) -> None:
    path = write(tmp_path, text='name = "x"\n[simulation\nstep = 0.001\n')
    msg = error_of(path, ConfigError)
    assert "not valid TOML" in msg
    assert "line 2" in msg


def test_missing_system_file(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match=r"absent\.toml: cannot read system file"):
        load_system(tmp_path / "absent.toml")


def test_unknown_top_level_field(tmp_path: Path) -> None:
    text = "colour = 'blue'\n" + building_toml(base())
    msg = error_of(write(tmp_path, text=text), ConfigError)
    assert "unknown top-level field(s) ['colour']" in msg


def test_unknown_simulation_field(tmp_path: Path) -> None:
    t = base()
    t["simulation"]["solver"] = "rk4"
    msg = error_of(write(tmp_path, t), ConfigError)
    assert "simulation" in msg and "'solver'" in msg


# -- faults ------------------------------------------------------------------------
@pytest.mark.parametrize("K", [1.5, -0.1])
def test_fault_K_outside_unit_interval(tmp_path: Path, K: float) -> None:
    t = base()
    t["cases"] = [{"name": "bad", "faults": [{"target": "floor1.u", "kind": "step", "K": K}]}]
    msg = error_of(write(tmp_path, t), ConfigError)
    assert "cases[0] (bad).faults[0].K" in msg
    assert str(K) in msg


def test_system_fault_K_outside_unit_interval(tmp_path: Path) -> None:
    text = building_toml(base()) + ('\n[[faults]]\ntarget = "floor2.u"\nkind = "step"\nK = 2.0\n')
    # [[faults]] after [meta] is still a top-level array of tables
    msg = error_of(write(tmp_path, text=text), ConfigError)
    assert "faults[0].K" in msg


def test_fault_on_unconnected_input(tmp_path: Path, floor_fmu: Path) -> None:
    t = base()  # no controllers: floor1.u is not connected
    t["cases"] = [{"name": "f", "faults": [{"target": "floor1.u", "kind": "step", "K": 0.5}]}]
    msg = error_of(write(tmp_path, t), ConfigError)
    assert "cases[0] (f).faults[0].target" in msg
    assert "floor1.u" in msg


# -- record files ------------------------------------------------------------------
def _with_record(tmp_path: Path, name: str, content: str) -> Path:
    (tmp_path / name).write_text(content)
    t = base()
    t["components"][0]["record"] = name
    return write(tmp_path, t)


def test_record_csv_with_one_column(tmp_path: Path) -> None:
    path = tmp_path / "one.csv"
    path.write_text("accel\n0.1\n0.2\n")
    from decosim.records import read_csv

    with pytest.raises(RecordError, match=r"one\.csv: header must have 2 columns"):
        read_csv(path)


@pytest.mark.parametrize("rows", [2, 3])
def test_record_csv_numeric_first_line(tmp_path: Path, rows: int) -> None:
    # with 3 rows the file is even accepted, as a 2-sample record starting at 0.02 s
    path = tmp_path / "nohead.csv"
    path.write_text("".join(f"{0.02 * i:.2f},{0.1 * (i + 1):.1f}\n" for i in range(rows)))
    from decosim.records import read_csv

    with pytest.raises(RecordError, match=r"nohead\.csv: first line must be a header"):
        read_csv(path)


def test_record_at2_wrong_npts_line(tmp_path: Path) -> None:
    path = tmp_path / "bad.AT2"
    path.write_text(
        "PEER NGA STRONG MOTION DATABASE RECORD\nX\n"
        "ACCELERATION TIME SERIES IN UNITS OF G\n"
        "POINTS 3 STEP 0.01\n 0.1 0.2 0.3\n"
    )
    from decosim.records import read_at2

    with pytest.raises(RecordError, match=r"bad\.AT2: header line 4 should be 'NPTS="):
        read_at2(path)


def test_record_at2_npts_disagrees_with_samples(tmp_path: Path) -> None:
    path = tmp_path / "short.AT2"
    path.write_text(
        "PEER NGA STRONG MOTION DATABASE RECORD\nX\n"
        "ACCELERATION TIME SERIES IN UNITS OF G\n"
        "NPTS=   4, DT=   .0100 SEC\n 0.1 0.2 0.3\n"
    )
    from decosim.records import read_at2

    with pytest.raises(RecordError, match=r"short\.AT2: header NPTS=4 but 3 samples"):
        read_at2(path)


BAD_RECORDS = [
    ("one.csv", "accel\n0.1\n0.2\n", "header must have 2 columns"),
    ("nohead.csv", "0.0,0.1\n0.02,0.2\n", "first line must be a header"),
    (
        "bad.AT2",
        "PEER\nX\nACCELERATION TIME SERIES IN UNITS OF G\nPOINTS 3 STEP 0.01\n 0.1 0.2 0.3\n",
        "header line 4",
    ),
]


@pytest.mark.parametrize(("name", "content", "problem"), BAD_RECORDS, ids=["1col", "nohead", "at2"])
def test_bad_record_in_system_names_the_record_file(
    tmp_path: Path, name: str, content: str, problem: str
) -> None:
    path = _with_record(tmp_path, name, content)
    with pytest.raises(RecordError) as info:
        check(path)
    msg = str(info.value)
    assert name in msg
    assert problem in msg


@pytest.mark.parametrize(("name", "content", "problem"), BAD_RECORDS, ids=["1col", "nohead", "at2"])
def test_bad_record_in_system_names_system_file_and_component(
    tmp_path: Path, name: str, content: str, problem: str
) -> None:
    path = _with_record(tmp_path, name, content)
    msg = error_of(path, RecordError)  # asserts the system file name is in the message
    assert "components[0] (ground)" in msg


# -- algebraic loops ---------------------------------------------------------------
class Gain(PythonUnit):
    """``y = 0.5 u`` (direct feedthrough)."""

    inputs = ("u",)
    outputs = ("y",)
    feedthrough: ClassVar[dict[str, tuple[str, ...]]] = {"y": ("u",)}

    def output(self, t: float, u: np.ndarray) -> np.ndarray:
        return 0.5 * u

    def update(self, t: float, h: float, u: np.ndarray) -> None:
        pass


class Hold(Gain):
    """Same signals, but the output does not depend on the input at the same instant."""

    feedthrough: ClassVar[dict[str, tuple[str, ...]]] = {"y": ()}


def test_algebraic_loop_lists_the_cycle() -> None:
    units = [Gain("a"), Gain("b"), Gain("c")]
    ring = [
        ConnectionSpec("a.y", "b.u", where="s.toml: connections[0]"),
        ConnectionSpec("b.y", "c.u", where="s.toml: connections[1]"),
        ConnectionSpec("c.y", "a.u", where="s.toml: connections[2]"),
    ]
    with pytest.raises(AlgebraicLoopError) as info:
        build_graph(units, ring)
    msg = str(info.value)
    assert isinstance(info.value, ConfigError)
    assert "algebraic loop" in msg
    m = re.search(r"([a-c]\.y(?: -> [a-c]\.y)+)", msg)
    assert m is not None, msg
    cycle = m.group(1).split(" -> ")
    assert cycle[0] == cycle[-1]  # closed
    assert sorted(cycle[:-1]) == ["a.y", "b.y", "c.y"]
    # consecutive signals follow the wiring a -> b -> c -> a
    succ = {"a.y": "b.y", "b.y": "c.y", "c.y": "a.y"}
    assert all(succ[x] == y for x, y in itertools.pairwise(cycle))
    # the Master refuses it as well
    with pytest.raises(AlgebraicLoopError):
        Master(units, ring, 0.1)


def test_two_unit_loop_and_broken_loop() -> None:
    ring = [ConnectionSpec("a.y", "b.u"), ConnectionSpec("b.y", "a.u")]
    with pytest.raises(AlgebraicLoopError, match=r"(a\.y -> b\.y -> a\.y|b\.y -> a\.y -> b\.y)"):
        build_graph([Gain("a"), Gain("b")], ring)
    # a unit without feedthrough breaks the loop: no error, b is resolved after a
    graph = build_graph([Hold("a"), Gain("b")], ring)
    assert graph.visits == ("a", "b")
    # and disabling one unit of the loop removes it
    build_graph([Gain("a"), Gain("b")], ring, disabled=("a",))


def test_errors_are_decosim_errors() -> None:
    for kind in (ConfigError, FmuError, RecordError, AlgebraicLoopError):
        assert issubclass(kind, DecosimError)


def test_base_is_not_mutated_between_tests() -> None:
    a, b = base(), copy.deepcopy(base())
    assert a == b
