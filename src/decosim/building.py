"""N-storey shear buildings with MR dampers (thesis section 3.4) as system files.

:func:`building_system` writes the system table of an N-floor building made of
the one-storey ``Floor`` FMU: each floor gets the displacement and velocity of
the floors below and above, the damper force of the floor above and the ground
acceleration, and (optionally) an ISMC controller that sees only its own floor's
``x`` and ``v``. :func:`building_toml` renders it as a commented TOML file
(``decosim new building --floors 20``).

Parameters default to section 3.4: m = 6000 kg, k = (1.6, 1.8, 1.6) MN/m and
c = (7.2, 5.16, 7.2) kN s/m for floors 1-3 (longer buildings repeat that
pattern), MR damper Eq. 3-78/3-79 constants of section 3.4.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

__all__ = ["SCENARIO_2732", "THESIS_CASES", "building_system", "building_toml", "floor_names"]

_K = (1.6e6, 1.8e6, 1.6e6)
_C = (7.2e3, 5.16e3, 7.2e3)

#: Section 2.7.3.2's actuator scenario on floor 1 (Fig. 2-19): normal 0-5 s, stuck 5-10 s,
#: uniform noise in [0, 8000] replacing the command 10-12 s, normal 12-18 s, failure after 18 s.
SCENARIO_2732: tuple[dict[str, Any], ...] = (
    {"target": "floor1.u", "kind": "stuck", "start": 5.0, "stop": 10.0},
    {
        "target": "floor1.u",
        "kind": "noise",
        "start": 10.0,
        "stop": 12.0,
        "low": 0.0,
        "high": 8000.0,
        "seed": 1,
    },
    {"target": "floor1.u", "kind": "step", "K": 1.0, "start": 18.0},
)

#: The cases of section 3.4.1/3.4.2: (name, damper mode, controllers on, faulty floors, K).
THESIS_CASES: tuple[tuple[str, int, bool, tuple[int, ...], float], ...] = (
    ("no damper", 0, False, (), 0.0),
    ("passive", 1, False, (), 0.0),
    ("semi-active", 2, True, (), 0.0),
    ("70% fault floor 1", 2, True, (1,), 0.7),
    ("100% failure floor 1", 2, True, (1,), 1.0),
    ("70% fault floors 1-2", 2, True, (1, 2), 0.7),
    ("70% fault all floors", 2, True, (1, 2, 3), 0.7),
)


def floor_names(n: int) -> list[str]:
    """``floor1 … floorN``."""
    return [f"floor{i}" for i in range(1, n + 1)]


def building_system(
    n_floors: int = 3,
    *,
    record: str = "builtin:elcentro-peer-180",
    scale: float = 1.0,
    step: float = 1e-3,
    stop: float = 53.7,
    controllers: bool = True,
    design: str = "3-2",
    stiffness: Sequence[float] | None = None,
    damping: Sequence[float] | None = None,
    mass: float = 6000.0,
    cases: str = "thesis",
    fault_start: float = 0.0,
    ismc: str = "thesis",
    scenario_2732: bool = False,
    interconnections: str = "unknown",
    name: str | None = None,
) -> dict[str, Any]:
    """The system table (as :func:`decosim.system.parse_system` takes it).

    Parameters
    ----------
    n_floors : int
        Number of storeys (>= 1).
    record : str
        Ground motion: ``builtin:<name>`` or a file path.
    scale : float
        Record scale factor.
    step, stop : float
        Communication step and stop time [s].
    controllers : bool
        Add an ISMC + LMI controller per floor.
    design : str
        LMI algorithm for the linear part.
    stiffness, damping : sequence of float, optional
        ``k_i``, ``c_i`` to the storey below (default: the section 3.4 pattern).
    mass : float
        Storey mass [kg].
    cases : {"thesis", "nominal"}
        The seven cases of section 3.4.1/3.4.2, or one nominal case.
    fault_start : float
        Onset of the fault cases [s].
    interconnections : {"unknown", "known"}
        ``"known"`` (section 3.3.2): every controller also receives the other
        floors' ``x``, ``v`` and the command of the controller above, uses the
        known ``Z_i`` in its sliding surface (Eq. 3-51) and can take the
        overlapping gains of Algorithm 3-6 (``design="3-6"``, section 3.4.4).
    scenario_2732 : bool
        Add the case ``"stuck/noise/failure floor 1"``: the actuator scenario of
        section 2.7.3.2 (:data:`SCENARIO_2732`) applied to the ISMC loop. With
        the Eq. 3-78 damper a command stuck at a negative value gives the
        damper a negative viscous term ``c1 u v`` (about -1e5 N s/m at -2 kN),
        so the stuck floor is unstable whatever the controllers do; the case is
        therefore not in the built-in examples.
    ismc : {"thesis", "bound"}
        (With ``"bound"`` the switching gain grows by ``safety / (1 - K_max) = 10``
        per floor from the top down; for tall buildings give ``mu`` by hand.)
        Switching gain of the ISM part. ``"thesis"``: ``mu = 20 N``,
        ``beta = 0.2`` — the thesis gives beta and a control force of
        -20 … 20 N (Table 3-1), so mu = 20 N; the switching term then cannot
        hold the sliding mode against El Centro and the result is close to
        the passive damper, as in section 3.4.1. ``"bound"``: ``mu`` from
        Eq. 3-12 with the non-vanishing disturbance (record peak) and an
        interconnection bound that covers the largest force the damper above
        can exert (its own ``mu``: a smaller bound, the inertia of the floors
        above, lets the 70 % fault case diverge once the damper above
        saturates), for a 70 % fault margin, with
        ``beta = h mu`` (sampled-data boundary layer, see
        :mod:`decosim.controllers.ismc`). This holds the sliding mode as long
        as the MR-damper model stays valid: its effective gain
        ``h0 + c1 v + k1 x`` (Eq. 3-78) changes sign for ``|x| > 2.9 mm`` or
        ``|v| > 19 mm/s``, so with the full El Centro record the forces the ISM
        needs (about 50 kN on floor 1) destabilise the damper; the
        ``building-moderate`` example uses 10 % of the record.
    """
    if n_floors < 1:
        raise ValueError("n_floors must be >= 1")
    ks = list(stiffness) if stiffness is not None else [_K[i % 3] for i in range(n_floors)]
    cs = list(damping) if damping is not None else [_C[i % 3] for i in range(n_floors)]
    if len(ks) != n_floors or len(cs) != n_floors:
        raise ValueError("stiffness and damping need one value per floor")
    floors = floor_names(n_floors)
    comps: list[dict[str, Any]] = [{"name": "ground", "type": "record", "record": record, "scale": scale}]
    conns: list[dict[str, Any]] = []
    for i, fl in enumerate(floors):
        params: dict[str, Any] = {"m": mass, "k": ks[i], "c": cs[i], "damper_mode": 2}
        if i + 1 < n_floors:
            params["k_above"] = ks[i + 1]
            params["c_above"] = cs[i + 1]
        comps.append({"name": fl, "type": "fmu", "fmu": "builtin:Floor", "parameters": params})
        conns.append({"from": "ground.value", "to": f"{fl}.ag"})
        if i > 0:
            for v in ("x", "v"):
                conns.append({"from": f"{floors[i - 1]}.{v}", "to": f"{fl}.{v}_below"})
        if i + 1 < n_floors:
            for v in ("x", "v"):
                conns.append({"from": f"{floors[i + 1]}.{v}", "to": f"{fl}.{v}_above"})
            conns.append({"from": f"{floors[i + 1]}.f", "to": f"{fl}.f_above"})
    ctrls = []
    mus: dict[int, Any] = {}
    if controllers and ismc == "bound":
        from decosim.controllers.ismc import mu_from_bounds
        from decosim.records import load_record

        pga = load_record(record, scale=scale).peak
        above = 0.0
        for i in range(n_floors, 0, -1):
            bounds = {
                "beta_z": (above + 30.86) / mass if i < n_floors else 0.0,
                "matched_bar": 30.86,
                "K_max": 0.7,
                "safety": 3.0,
            }
            mus[i] = {"d_bar": "peak:ground", **bounds}
            above = mu_from_bounds([[0.0], [-1.0 / mass]], [[0.0], [-1.0]], d_bar=pga, **bounds)[0]
    elif controllers and ismc != "thesis":
        raise ValueError(f"ismc must be 'thesis' or 'bound', got {ismc!r}")
    if controllers:
        for i, fl in enumerate(floors, start=1):
            c = f"ctrl{i}"
            ctrls.append(c)
            comps.append(
                {
                    "name": c,
                    "type": "ismc",
                    "plant": fl,
                    "states": ["x", "v"],
                    "input": "u",
                    "disturbance": ["ag"],
                    "design": design,
                    "linearize_parameters": {"alpha0": 0.0},
                    "mu": mus[i] if ismc == "bound" else 20.0,
                    "beta": "auto" if ismc == "bound" else 0.2,
                }
            )
            conns.append({"from": f"{fl}.x", "to": f"{c}.x"})
            conns.append({"from": f"{fl}.v", "to": f"{c}.v"})
            conns.append({"from": f"{c}.u", "to": f"{fl}.u"})
            if interconnections == "known":
                comps[-1]["interconnections"] = "known"
                for j, other in enumerate(floors, start=1):
                    if j != i:
                        for v in ("x", "v"):
                            conns.append({"from": f"{other}.{v}", "to": f"{c}.{other}_{v}"})
                if i < n_floors:  # the damper above acts on this floor: B_i,i+1 u_i+1 (Eq. 3-82)
                    conns.append({"from": f"ctrl{i + 1}.u", "to": f"{c}.ctrl{i + 1}_u"})
    signals = ["ground.value"]
    for i, fl in enumerate(floors, start=1):
        signals += [f"{fl}.{v}" for v in ("x", "v", "drift", "f")]
        if controllers:
            signals += [f"{fl}.u", f"ctrl{i}.sigma", f"ctrl{i}.u_lin", f"ctrl{i}.u_ism"]
    case_list: list[dict[str, Any]] = []
    if cases == "thesis":
        for cname, mode, on, faulty, K in THESIS_CASES:
            if on and not controllers:
                continue
            faulty = tuple(f for f in faulty if f <= n_floors)
            case: dict[str, Any] = {
                "name": cname,
                "parameters": {fl: {"damper_mode": mode} for fl in floors},
            }
            if not on and ctrls:
                case["disable"] = list(ctrls)
            if faulty:
                case["faults"] = [
                    {"target": f"floor{f}.u", "kind": "step", "K": K, "start": fault_start} for f in faulty
                ]
            case_list.append(case)
        if scenario_2732 and controllers:
            case_list.append(
                {
                    "name": "stuck/noise/failure floor 1",
                    "parameters": {fl: {"damper_mode": 2} for fl in floors},
                    "faults": [dict(f) for f in SCENARIO_2732],
                }
            )
    return {
        "name": name or f"building-{n_floors}",
        "simulation": {"step": step, "stop": stop, "scheme": "gauss-seidel"},
        "components": comps,
        "connections": conns,
        "cases": case_list,
        "record": {"signals": signals},
        "meta": {"kind": "building", "floors": floors},
    }


def _toml_value(v: Any) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, (int, float)):
        return repr(v)
    if isinstance(v, str):
        return '"' + v.replace("\\", "\\\\").replace('"', '\\"') + '"'
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    if isinstance(v, dict):
        return "{ " + ", ".join(f"{_key(k)} = {_toml_value(x)}" for k, x in v.items()) + " }"
    raise TypeError(f"cannot write {v!r} to TOML")


def _key(k: str) -> str:
    return k if k.replace("_", "").replace("-", "").isalnum() else _toml_value(k)


def building_toml(system: dict[str, Any]) -> str:
    """Render a system table as a TOML system file with explanatory comments."""
    out = [
        f"# decosim system file: {system['name']}",
        "# Generated by `decosim new building`; run with `decosim run <this file>`.",
        "# Each floor is one instance of the built-in Floor FMU (modelica/Floor.mo);",
        "# controllers see only their own floor's x and v (decentralised).",
        "",
        f"name = {_toml_value(system['name'])}",
        "",
        "[simulation]",
    ]
    out += [f"{k} = {_toml_value(v)}" for k, v in system["simulation"].items()]
    for sec in ("components", "connections", "faults", "cases"):
        for item in system.get(sec, []):
            out += ["", f"[[{sec}]]"]
            out += [f"{_key(k)} = {_toml_value(v)}" for k, v in item.items()]
    if system.get("record"):  # every key of the table (signals, every, precision)
        out += ["", "[record]"]
        out += [f"{_key(k)} = {_toml_value(v)}" for k, v in system["record"].items()]
    out += ["", "[meta]"]
    out += [f"{_key(k)} = {_toml_value(v)}" for k, v in system.get("meta", {}).items()]
    return "\n".join(out) + "\n"
