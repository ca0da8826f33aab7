"""N-storey shear buildings with MR dampers (thesis section 3.4) as system tables.

:func:`building_system` writes the system table of an N-floor building made of
the one-storey ``Floor`` FMU (``modelica/Floor.mo``): each floor gets the
displacement and velocity of the floors below and above, the damper force of
the floor above and the ground acceleration, and (optionally) an ISMC
controller that sees only its own floor's ``x`` and ``v``. :func:`building_toml`
renders it as a commented TOML file (``decosim new building --floors 20``).

Two damper geometries (``Floor.damper_geometry``):

``"drift"`` (default, 1)
    A physical storey damper: the damper of storey i acts on the inter-storey
    drift ``x_i - x_{i-1}`` and its rate, pushing floor i and (reaction) floor
    i-1 apart. This is what a generated building uses.
``"thesis"`` (0)
    Reading R3.10 of the thesis's Eqs. 3-77/3-80: the damper force depends on
    floor i's displacement and velocity relative to the ground, with its
    reaction on the floor below. The chapter 3 examples keep it; generalised to
    N floors it acts like a spring to the ground and the passive damper makes
    the drift worse from N = 10 on.

Storey properties come from a profile (:func:`storey_profile`): ``"uniform"``
(every storey as the thesis's floor 1: 6000 kg, 1.6 MN/m, 7.2 kN s/m),
``"tapered"`` (stiffness and damping falling linearly to ``taper`` times the
base value at the top), ``"thesis"`` (the section 3.4 pattern k = 1.6/1.8/1.6
MN/m, c = 7.2/5.16/7.2 kN s/m, repeated for N > 3), or a CSV table with one row
per storey. Rayleigh damping (``rayleigh=zeta``) replaces the storey damping by
``C = a0 M + a1 K`` with ``zeta`` in two modes.
"""

from __future__ import annotations

import csv
import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from decosim.errors import ConfigError

__all__ = [
    "BUILDING_KEYS",
    "GEOMETRIES",
    "PASSIVE_ON_V",
    "RECORD_LIMIT",
    "SCENARIO_2732",
    "THESIS_CASES",
    "StoreyTable",
    "building_file",
    "building_system",
    "building_toml",
    "expand_building",
    "fault_cases",
    "floor_names",
    "rayleigh_coefficients",
    "record_every",
    "storey_profile",
]

_K = (1.6e6, 1.8e6, 1.6e6)
_BUILTIN = ("uniform", "tapered", "thesis")
_C = (7.2e3, 5.16e3, 7.2e3)
_M = 6000.0
#: Default storey height [m] (the thesis gives none; a usual storey).
STOREY_HEIGHT = 3.0

#: damper geometry name -> Floor.damper_geometry value
GEOMETRIES = {"thesis": 0, "drift": 1}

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

#: Floor.mo's MR-damper stiffness terms (Eq. 3-78): ``k0`` [N/m] and ``k1`` [N/(m V)].
_K0, _K1 = 1.8e5, -340.0
#: The constant command at which the MR damper of Eq. 3-78 adds no stiffness,
#: ``k0 + k1 u = 0``: u = 529.4 V. The damper is then a dashpot ``c0 + c1 u = 35.1 kN s/m``
#: (5.0 times ``c0``) with a constant force ``h0 u = 529 N`` and the +-31 N hysteresis.
PASSIVE_ON_V = -_K0 / _K1

#: The cases of section 3.4.1/3.4.2 for the 3-floor building:
#: (name, damper mode, controllers on, faulty floors, K). :func:`fault_cases` gives them for any N.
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


def fault_cases(n: int) -> list[tuple[str, int, bool, tuple[int, ...], float]]:
    """The section 3.4.1/3.4.2 cases for an n-floor building, named for what they fault.

    No damper, passive, semi-active, then 70 % fault of floor 1, 100 % failure
    of floor 1, 70 % fault of the lower third (at least floors 1-2: for n = 3
    this is the thesis's "floors 1-2"; left out when it is every floor) and
    70 % fault of all n floors (left out for n = 1, where it is floor 1).

    Returns
    -------
    list of (name, damper mode, controllers on, faulty floors, K)
    """
    if n < 1:
        raise ConfigError(f"building: floors must be >= 1, got {n}")
    cases: list[tuple[str, int, bool, tuple[int, ...], float]] = list(THESIS_CASES[:5])
    lower = min(n, max(2, math.ceil(n / 3)))
    if lower < n:
        cases.append((f"70% fault floors 1-{lower}", 2, True, tuple(range(1, lower + 1)), 0.7))
    if n > 1:
        cases.append(("70% fault all floors", 2, True, tuple(range(1, n + 1)), 0.7))
    return cases


@dataclass(frozen=True)
class StoreyTable:
    """Properties of every storey, bottom to top (SI units).

    Attributes
    ----------
    mass_kg, stiffness_N_per_m, damping_N_s_per_m, height_m : tuple of float
        Floor mass, stiffness and damping of the storey below the floor, storey height.
    damping_abs_N_s_per_m : tuple of float
        Damping against the floor's velocity relative to the ground (the
        mass-proportional Rayleigh term ``a0 m``; 0 without Rayleigh damping).
    rayleigh : tuple of float or None
        ``(a0 [1/s], a1 [s])`` when Rayleigh damping was used.
    """

    mass_kg: tuple[float, ...]
    stiffness_N_per_m: tuple[float, ...]
    damping_N_s_per_m: tuple[float, ...]
    height_m: tuple[float, ...]
    damping_abs_N_s_per_m: tuple[float, ...]
    rayleigh: tuple[float, float] | None = None

    @property
    def n(self) -> int:
        """Number of storeys."""
        return len(self.mass_kg)


def _shear_matrices(m: Sequence[float], k: Sequence[float]) -> tuple[np.ndarray, np.ndarray]:
    """Mass and stiffness matrices of a shear building (storey i between floors i-1 and i)."""
    n = len(m)
    K = np.zeros((n, n))
    for i in range(n):
        K[i, i] += k[i]
        if i + 1 < n:
            K[i, i] += k[i + 1]
            K[i, i + 1] -= k[i + 1]
            K[i + 1, i] -= k[i + 1]
    return np.diag(np.asarray(m, float)), K


def rayleigh_coefficients(
    mass: Sequence[float], stiffness: Sequence[float], zeta: float, modes: tuple[int, int] = (1, 2)
) -> tuple[float, float]:
    r"""``(a0, a1)`` of Rayleigh damping :math:`C = a_0 M + a_1 K` with ratio ``zeta`` in two modes.

    :math:`\zeta_j = a_0 / (2\omega_j) + a_1 \omega_j / 2` for the two modes
    (1-based; for a 1-storey building the single mode gets ``a1`` only).
    """
    M, K = _shear_matrices(mass, stiffness)
    from scipy.linalg import eigh

    w = np.sqrt(eigh(K, M, eigvals_only=True))
    if len(w) == 1:
        return 0.0, 2.0 * zeta / float(w[0])
    i, j = (min(md, len(w)) - 1 for md in modes)
    if i == j:
        raise ConfigError(f"building: rayleigh modes must differ, got {modes}")
    wi, wj = float(w[i]), float(w[j])
    a0 = 2.0 * zeta * wi * wj / (wi + wj)
    a1 = 2.0 * zeta / (wi + wj)
    return a0, a1


_PROFILE_COLUMNS = ("mass_kg", "stiffness_N_per_m", "damping_N_s_per_m", "height_m")


def _check_profile(
    cols: Mapping[str, Sequence[Any]], where: str, n: int | None, item: Callable[[str, int], str]
) -> dict[str, list[float]]:
    """The storey table's columns as floats, checked (``item(column, i)`` names one value)."""
    header = set(cols)
    need = {"mass_kg", "stiffness_N_per_m"}
    if not need <= header or not header <= set(_PROFILE_COLUMNS):
        raise ConfigError(
            f"{where}: storey table columns must be mass_kg, stiffness_N_per_m and optionally "
            f"damping_N_s_per_m, height_m (one value per storey, bottom first); got {sorted(header)}"
        )
    out: dict[str, list[float]] = {}
    lengths = set()
    for c in _PROFILE_COLUMNS:
        if c not in cols:
            continue
        vals = cols[c]
        if isinstance(vals, (str, bytes)) or not isinstance(vals, Sequence):
            raise ConfigError(f"{where}: {c}: expected a list of numbers, got {vals!r:.80}")
        out[c] = []
        for i, raw in enumerate(vals):
            try:
                if isinstance(raw, bool):
                    raise TypeError
                v = float(raw)
            except (TypeError, ValueError):
                raise ConfigError(f"{where}: {item(c, i)}: {raw!r} is not a number") from None
            if not math.isfinite(v) or (not v > 0 and not (c == "damping_N_s_per_m" and v == 0)):
                raise ConfigError(f"{where}: {item(c, i)}: expected a positive number, got {v}")
            out[c].append(v)
        lengths.add(len(out[c]))
    if len(lengths) > 1:
        got = ", ".join(f"{c} {len(v)}" for c, v in out.items())
        raise ConfigError(f"{where}: expected one value per storey in every column, got {got}")
    count = lengths.pop()
    if count == 0:
        raise ConfigError(f"{where}: empty storey table (one value per storey, bottom first)")
    if n is not None and count != n:
        raise ConfigError(f"{where}: {count} storeys in the table but floors = {n}")
    return out


def _read_profile_csv(path: Path, n: int | None) -> dict[str, list[float]]:
    try:
        with path.open(newline="") as fh:
            rows = list(csv.DictReader(fh))
    except OSError as exc:
        raise ConfigError(f"{path}: cannot read the storey table ({exc.strerror})") from exc
    if not rows:
        raise ConfigError(
            f"{path}: empty storey table (header {sorted(_PROFILE_COLUMNS)} and one row per storey)"
        )
    cols = {c: [row[c] for row in rows] for c in rows[0]}
    return _check_profile(cols, str(path), n, lambda c, i: f"row {i + 2}, column {c!r}")


def storey_profile(
    n_floors: int | None,
    profile: str | Path | Mapping[str, Sequence[float]] = "uniform",
    *,
    mass: float = _M,
    stiffness: float | Sequence[float] | None = None,
    damping: float | Sequence[float] | None = None,
    height: float = STOREY_HEIGHT,
    taper: float = 0.5,
    rayleigh: float | None = None,
    rayleigh_modes: tuple[int, int] = (1, 2),
) -> StoreyTable:
    """The storey table of a building.

    Parameters
    ----------
    n_floors : int or None
        Number of storeys (None: as many as the CSV table has).
    profile : {"uniform", "tapered", "thesis"}, path or mapping
        See the module docstring. A path names a CSV file with the header
        ``mass_kg, stiffness_N_per_m[, damping_N_s_per_m][, height_m]`` and one
        row per storey, bottom first; a mapping gives the same columns as lists
        (a system file's ``[building.storeys]``).
    mass, height : float
        Floor mass [kg] and storey height [m] of the built-in profiles (and the
        height where the CSV table has none).
    stiffness, damping : float or sequence, optional
        Base values [N/m], [N s/m] (uniform/tapered; default 1.6e6 and 7.2e3),
        or one value per storey (overrides the profile).
    taper : float
        Top-to-base ratio of stiffness and damping of the ``"tapered"`` profile.
    rayleigh : float, optional
        Damping ratio: replace the storey damping by Rayleigh damping
        ``C = a0 M + a1 K`` (:func:`rayleigh_coefficients`); the storey dashpots
        become ``a1 k_i`` and every floor gets ``a0 m_i`` against the ground.
    rayleigh_modes : (int, int)
        The two modes (1-based) that get the ratio ``rayleigh``.
    """
    if isinstance(profile, (Mapping, Path)) or str(profile) not in _BUILTIN:
        m, k, c, h = _table_profile(profile, n_floors, height, rayleigh)
    else:
        m, k, c, h = _builtin_profile(n_floors, str(profile), mass, height, stiffness, damping, taper)
    n = len(m)
    for name, given in (("stiffness", stiffness), ("damping", damping)):
        if given is not None and not np.isscalar(given):
            vals = [float(v) for v in given]  # type: ignore[union-attr]
            if len(vals) != n:
                raise ConfigError(f"building: {name} needs one value per floor ({n}), got {len(vals)}")
            if name == "stiffness":
                k = vals
            else:
                c = vals
    c_abs = [0.0] * n
    ray = None
    if rayleigh is not None:
        if not rayleigh > 0:
            raise ConfigError(f"building: rayleigh damping ratio must be > 0, got {rayleigh}")
        a0, a1 = rayleigh_coefficients(m, k, float(rayleigh), rayleigh_modes)
        c = [a1 * ki for ki in k]
        c_abs = [a0 * mi for mi in m]
        ray = (a0, a1)
    return StoreyTable(
        tuple(float(v) for v in m),
        tuple(float(v) for v in k),
        tuple(float(v) for v in c),
        tuple(float(v) for v in h),
        tuple(c_abs),
        ray,
    )


_Columns = tuple[list[float], list[float], list[float], list[float]]


def _table_profile(
    profile: Path | str | Mapping[str, Sequence[float]], n_floors: int | None, height: float,
    rayleigh: float | None,
) -> _Columns:
    """Masses, stiffnesses, dampings and heights of a storey table (a CSV file or a file's
    ``[building.storeys]``; damping 0 with Rayleigh)."""
    if isinstance(profile, Mapping):
        path: Path | str = "building.storeys"
        tab = _check_profile(profile, path, n_floors, lambda c, i: f"{c}[{i}]")
    else:
        path = Path(profile)
        tab = _read_profile_csv(path, n_floors)
    n = len(tab["mass_kg"])
    if "damping_N_s_per_m" not in tab and rayleigh is None:
        raise ConfigError(f"{path}: no damping_N_s_per_m column; give it or use rayleigh = <ratio>")
    return (
        tab["mass_kg"],
        tab["stiffness_N_per_m"],
        tab.get("damping_N_s_per_m", [0.0] * n),
        tab.get("height_m", [height] * n),
    )


def _builtin_profile(
    n_floors: int | None,
    profile: str,
    mass: float,
    height: float,
    stiffness: float | Sequence[float] | None,
    damping: float | Sequence[float] | None,
    taper: float,
) -> _Columns:
    """Masses, stiffnesses, dampings and heights of the uniform, tapered or thesis profile."""
    if n_floors is None or n_floors < 1:
        raise ConfigError(f"building: floors must be >= 1, got {n_floors}")
    n = n_floors
    m = [float(mass)] * n
    h = [float(height)] * n
    if profile == "thesis":
        return m, [_K[i % 3] for i in range(n)], [_C[i % 3] for i in range(n)], h
    k0 = 1.6e6 if stiffness is None or not np.isscalar(stiffness) else float(stiffness)  # type: ignore[arg-type]
    c0 = 7.2e3 if damping is None or not np.isscalar(damping) else float(damping)  # type: ignore[arg-type]
    if profile == "tapered":
        if not 0 < taper <= 1:
            raise ConfigError(f"building: taper must be in (0, 1], got {taper}")
        scale = [1.0 - (1.0 - taper) * i / max(1, n - 1) for i in range(n)]
    else:
        scale = [1.0] * n
    return m, [k0 * f for f in scale], [c0 * f for f in scale], h


#: decosim.system.MAX_VALUES: the most recorded values (rows x signals x cases) a run takes
RECORD_LIMIT = 10**9


def record_every(n_steps: int, n_signals: int, n_cases: int, limit: int = RECORD_LIMIT) -> int:
    """The smallest ``record.every`` with ``(n_steps // every + 1) x signals x cases <= limit``."""
    per_row = max(1, n_signals) * max(1, n_cases)
    rows = limit // per_row
    if rows <= 1:
        return max(1, n_steps)
    every = max(1, math.ceil(n_steps / (rows - 1)))
    while every > 1 and n_steps // (every - 1) + 1 <= rows:
        every -= 1
    return every


def building_system(
    n_floors: int | None = 3,
    *,
    geometry: str = "drift",
    profile: str | Path | Mapping[str, Sequence[float]] = "uniform",
    record: str = "builtin:elcentro-peer-180",
    scale: float = 1.0,
    step: float = 1e-3,
    stop: float = 53.7,
    controllers: bool = True,
    design: str = "3-2",
    stiffness: Sequence[float] | float | None = None,
    damping: Sequence[float] | float | None = None,
    mass: float = _M,
    height: float = STOREY_HEIGHT,
    taper: float = 0.5,
    rayleigh: float | None = None,
    cases: str = "thesis",
    fault_start: float = 0.0,
    ismc: str = "thesis",
    scenario_2732: bool = False,
    interconnections: str = "unknown",
    gains: Sequence[Sequence[Sequence[float]]] | None = None,
    name: str | None = None,
    command: str = "unbounded",
) -> dict[str, Any]:
    """The system table of an N-storey building (:func:`decosim.system.parse_system` reads it).

    Parameters
    ----------
    n_floors : int or None
        Number of storeys (>= 1; None with a CSV ``profile``: its row count).
    geometry : {"drift", "thesis"}
        What the MR damper acts on (module docstring; reading R3.10).
    profile, stiffness, damping, mass, height, taper, rayleigh
        Storey properties (:func:`storey_profile`).
    record, scale, step, stop, name
        Ground motion (``builtin:<name>`` or a path) and its scale; communication
        step and stop time [s]; system name (default ``building-<n>``).
    controllers, design, gains, ismc, interconnections
        An ISMC per floor, its linear part from LMI algorithm ``design`` or from
        ``gains`` (one m x n matrix per floor), its switching gain the thesis's
        (``"thesis"``: mu = 20 N, beta = 0.2) or from the Eq. 3-12 bounds
        (``"bound"``); ``"known"`` interconnections: each also reads the other
        floors and the command above (Eq. 3-51, Algorithm 3-6).
    cases, fault_start, scenario_2732
        ``"thesis"``: the section 3.4 cases (:func:`fault_cases`), faults from
        ``fault_start`` [s], and if asked :data:`SCENARIO_2732`; ``"nominal"``: one case.
    command : {"unbounded", "saturated"}
        The thesis's unbounded command, or clipped to ``[u_min, u_max]`` (R3.12).
    """
    _check_choices(geometry, interconnections, cases, command)
    tab = storey_profile(n_floors, profile, mass=mass, stiffness=stiffness, damping=damping,
                         height=height, taper=taper, rayleigh=rayleigh)  # fmt: skip
    n_floors = tab.n
    if gains is not None and len(gains) != n_floors:
        raise ConfigError(f"building: gains needs one matrix per floor ({n_floors}), got {len(gains)}")
    floors = floor_names(n_floors)
    comps, conns = _floors(tab, floors, geometry, record, scale)
    ctrls: list[str] = []
    if controllers:
        if ismc not in ("thesis", "bound"):
            raise ConfigError(f"building: ismc must be 'thesis' or 'bound', got {ismc!r}")
        mus = _bound_mus(tab, record, scale) if ismc == "bound" else None
        ctrls = _controllers(comps, conns, floors, gains, design, mus, interconnections == "known")
    case_list = _cases(cases, floors, ctrls, controllers, geometry, fault_start, scenario_2732)
    record_table: dict[str, Any] = {"signals": _signals(floors, controllers)}
    every = record_every(round(stop / step), len(record_table["signals"]), max(1, len(case_list)))
    if every > 1:  # a tall building: every signal kept, recorded less often (peaks of a 1 kHz run)
        record_table["every"] = every
    return {
        "name": name or f"building-{n_floors}",
        "simulation": {"step": step, "stop": stop, "scheme": "gauss-seidel"}
        | ({"saturate": True} if command == "saturated" else {}),
        "components": comps,
        "connections": conns,
        "cases": case_list,
        "record": record_table,
        "meta": _meta(tab, floors, geometry, profile, cases),
    }


def _check_choices(geometry: str, interconnections: str, cases: str, command: str = "unbounded") -> None:
    """The named choices of :func:`building_system`, or a :class:`ConfigError` listing the valid ones."""
    if command not in ("unbounded", "saturated"):
        raise ConfigError(f"building: command must be 'unbounded' or 'saturated', got {command!r}")
    if geometry not in GEOMETRIES:
        raise ConfigError(f"building: geometry must be one of {sorted(GEOMETRIES)}, got {geometry!r}")
    if interconnections not in ("unknown", "known"):
        raise ConfigError(
            f"building: interconnections must be 'unknown' or 'known', got {interconnections!r}"
        )
    if cases not in ("thesis", "nominal"):
        raise ConfigError(f"building: cases must be 'thesis' or 'nominal', got {cases!r}")


def _meta(
    tab: StoreyTable, floors: list[str], geometry: str, profile: str | Path | Mapping[str, Any], cases: str
) -> dict[str, Any]:
    """The ``[meta]`` table: the family, floors, damper geometry and the storey table the metrics read."""
    meta: dict[str, Any] = {
        "family": "building",
        "kind": "building",
        "floors": floors,
        "damper_geometry": geometry,
        "profile": "storeys table" if isinstance(profile, Mapping) else str(profile),
        "masses_kg": list(tab.mass_kg),
        "storey_heights_m": list(tab.height_m),
    }
    if any(tab.damping_abs_N_s_per_m):
        meta["damping_abs_N_s_per_m"] = list(tab.damping_abs_N_s_per_m)
    if tab.rayleigh is not None:
        meta["rayleigh_a0_per_s"], meta["rayleigh_a1_s"] = tab.rayleigh
    if cases == "thesis":
        meta["uncontrolled_case"] = "no damper"
    return meta


def _floors(
    tab: StoreyTable, floors: list[str], geometry: str, record: str, scale: float
) -> tuple[list[dict[str, Any]], list[dict[str, Any]]]:
    """The ground record and one Floor FMU per storey, wired to the ground and its neighbours."""
    n = tab.n
    ks, cs = tab.stiffness_N_per_m, tab.damping_N_s_per_m
    comps: list[dict[str, Any]] = [{"name": "ground", "type": "record", "record": record, "scale": scale}]
    conns: list[dict[str, Any]] = []
    for i, fl in enumerate(floors):
        params: dict[str, Any] = {"m": tab.mass_kg[i], "k": ks[i], "c": cs[i], "damper_mode": 2}
        if i + 1 < n:
            params["k_above"] = ks[i + 1]
            params["c_above"] = cs[i + 1]
        if tab.damping_abs_N_s_per_m[i]:
            params["c_abs"] = tab.damping_abs_N_s_per_m[i]
        params["damper_geometry"] = GEOMETRIES[geometry]
        comps.append({"name": fl, "type": "fmu", "fmu": "builtin:Floor", "parameters": params})
        conns.append({"from": "ground.value", "to": f"{fl}.ag"})
        if i > 0:
            for v in ("x", "v"):
                conns.append({"from": f"{floors[i - 1]}.{v}", "to": f"{fl}.{v}_below"})
        if i + 1 < n:
            for v in ("x", "v"):
                conns.append({"from": f"{floors[i + 1]}.{v}", "to": f"{fl}.{v}_above"})
            conns.append({"from": f"{floors[i + 1]}.f", "to": f"{fl}.f_above"})
    return comps, conns


def _bound_mus(tab: StoreyTable, record: str, scale: float) -> dict[int, dict[str, Any]]:
    """Per floor (1-based), the Eq. 3-12 bounds of ``ismc="bound"``, from the top floor down.

    The interconnection bound of floor i covers the largest force the damper
    above can exert: that floor's own switching gain.
    """
    from decosim.controllers.ismc import mu_from_bounds
    from decosim.records import load_record

    n = tab.n
    pga = load_record(record, scale=scale).peak
    mus: dict[int, dict[str, Any]] = {}
    above = 0.0
    for i in range(n, 0, -1):
        m_i = tab.mass_kg[i - 1]
        bounds = {
            "beta_z": (above + 30.86) / m_i if i < n else 0.0,
            "matched_bar": 30.86,
            "K_max": 0.7,
            "safety": 3.0,
        }
        mus[i] = {"d_bar": "peak:ground", **bounds}
        above = mu_from_bounds([[0.0], [-1.0 / m_i]], [[0.0], [-1.0]], d_bar=pga, **bounds)[0]
    return mus


def _controllers(
    comps: list[dict[str, Any]],
    conns: list[dict[str, Any]],
    floors: list[str],
    gains: Sequence[Sequence[Sequence[float]]] | None,
    design: str,
    mus: dict[int, dict[str, Any]] | None,
    known: bool,
) -> list[str]:
    """Add one ISMC controller per floor to ``comps`` and ``conns``; returns their names.

    ``mus``: the bounds of ``ismc="bound"`` (else the thesis's mu = 20 N, beta = 0.2);
    ``known``: each controller also reads the other floors and the command above.
    """
    n = len(floors)
    ctrls = []
    for i, fl in enumerate(floors, start=1):
        c = f"ctrl{i}"
        ctrls.append(c)
        comp: dict[str, Any] = {
            "name": c,
            "type": "ismc",
            "plant": fl,
            "states": ["x", "v"],
            "input": "u",
            "disturbance": ["ag"],
        }
        if gains is not None:
            comp["gains"] = [list(map(float, row)) for row in gains[i - 1]]
        else:
            comp["design"] = design
        comp.update(
            {
                "linearize_parameters": {"alpha0": 0.0},
                "mu": mus[i] if mus is not None else 20.0,
                "beta": "auto" if mus is not None else 0.2,
            }
        )
        comps.append(comp)
        conns.append({"from": f"{fl}.x", "to": f"{c}.x"})
        conns.append({"from": f"{fl}.v", "to": f"{c}.v"})
        conns.append({"from": f"{c}.u", "to": f"{fl}.u"})
        if known:
            comp["interconnections"] = "known"
            for j, other in enumerate(floors, start=1):
                if j != i:
                    for v in ("x", "v"):
                        conns.append({"from": f"{other}.{v}", "to": f"{c}.{other}_{v}"})
            if i < n:  # the damper above acts on this floor: B_i,i+1 u_i+1 (Eq. 3-82)
                conns.append({"from": f"ctrl{i + 1}.u", "to": f"{c}.ctrl{i + 1}_u"})
    return ctrls


def _signals(floors: list[str], controllers: bool) -> list[str]:
    """The recorded signals: the record, each floor's motion and forces, each ISMC's sliding mode."""
    signals = ["ground.value"]
    for i, fl in enumerate(floors, start=1):
        signals += [f"{fl}.{v}" for v in ("x", "v", "drift", "f", "shear")]
        if controllers:
            # u_lin (= the command before faults minus u_ism) is left out: neither the
            # metrics nor the figures need it, and it is an eighth of the output; record
            # it with ``--record 'ctrl*.u_lin'`` or ``[record] signals``
            signals += [f"{fl}.u", f"ctrl{i}.sigma", f"ctrl{i}.u_ism"]
    return signals


def _cases(
    cases: str,
    floors: list[str],
    ctrls: list[str],
    controllers: bool,
    geometry: str,
    fault_start: float,
    scenario_2732: bool,
) -> list[dict[str, Any]]:
    """``"thesis"``: the section 3.4 cases (:func:`fault_cases`), passive-on, the 2.7.3.2 scenario.

    ``"nominal"``: none (the system's one nominal case).
    """
    case_list: list[dict[str, Any]] = []
    if cases != "thesis":
        return case_list
    for cname, mode, on, faulty, K in fault_cases(len(floors)):
        if on and not controllers:
            continue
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
    if geometry == "drift":
        # last, so the section 3.4 cases keep their places: the passive damper at the
        # command that cancels its stiffness (PASSIVE_ON_V); the passive-off damper
        # (u = 0) adds k0 = 11 % of a thesis storey's stiffness, which shifts every mode
        # of a tall, lightly damped building by +5.5 %
        on_case: dict[str, Any] = {
            "name": "passive-on",
            "parameters": {fl: {"damper_mode": 1, "u_passive": PASSIVE_ON_V} for fl in floors},
        }
        if ctrls:
            on_case["disable"] = list(ctrls)
        case_list.append(on_case)
    if scenario_2732 and controllers:
        case_list.append(
            {
                "name": "stuck/noise/failure floor 1",
                "parameters": {fl: {"damper_mode": 2} for fl in floors},
                "faults": [dict(f) for f in SCENARIO_2732],
            }
        )
    return case_list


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


def building_toml(system: dict[str, Any], header: Sequence[str] | None = None) -> str:
    """Render a system table as a TOML system file with explanatory comments.

    ``header``: the comment lines under the first (default: the building's).
    """
    geometry = system.get("meta", {}).get("damper_geometry", "drift")
    if header is None:
        header = [
            "Generated by `decosim new building`; run with `decosim run <this file>`.",
            "Each floor is one instance of the built-in Floor FMU (modelica/Floor.mo);",
            "controllers see only their own floor's x and v (decentralised).",
            "damper_geometry = 1: each storey's MR damper acts on the inter-storey drift and its rate;"
            if geometry == "drift"
            else "damper_geometry = 0: thesis reading R3.10 (damper on the motion relative to the ground);",
            "units: kg, N/m, N s/m, m, s; metrics.csv names the unit in every column.",
        ]
    out = [
        f"# decosim system file: {system['name']}",
        *(f"# {line}" for line in header),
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


#: keys of a system file's ``[building]`` table -> building_system's argument
BUILDING_KEYS = {
    "floors": "n_floors", "geometry": "geometry", "record": "record", "scale": "scale",
    "controllers": "controllers", "design": "design", "rayleigh": "rayleigh", "cases": "cases",
    "fault_start": "fault_start", "ismc": "ismc", "interconnections": "interconnections",
    "storeys": "profile",
}  # fmt: skip
#: top-level tables of a system file with a ``[building]`` table
_BUILDING_FILE_KEYS = ("name", "simulation", "building", "record")


def expand_building(data: Mapping[str, Any], label: str) -> dict[str, Any]:
    """The full system table of a system file that describes its building in ``[building]``.

    The file holds ``name``, ``[simulation]``, ``[building]`` (the keys of
    :data:`BUILDING_KEYS`, with the storey table ``[building.storeys]`` as one
    list per column, and ``profile``, where that table came from) and
    optionally ``[record]`` (``every``, ``precision`` or ``signals`` replacing
    the generated ones); :func:`building_system` makes the rest.

    Raises
    ------
    ConfigError
        For an unknown key or a value the generator refuses (named as in the file).
    """
    from decosim.hints import did_you_mean

    for key in data:
        if key not in _BUILDING_FILE_KEYS:
            hint = did_you_mean(str(key), _BUILDING_FILE_KEYS)
            raise ConfigError(
                f"{label}: {key}: a file with a [building] table holds only "
                f"{', '.join(_BUILDING_FILE_KEYS)} (the rest is generated){hint}"
            )
    b, sim, rec = data["building"], data.get("simulation"), data.get("record", {})
    for what, tab in (("building", b), ("simulation", sim), ("record", rec)):
        if not isinstance(tab, Mapping):
            raise ConfigError(f"{label}: {what}: expected a table, got {tab!r:.80}")
    kw: dict[str, Any] = {}
    origin = b.get("profile")  # where the storey table came from (meta.profile)
    for key, value in b.items():
        if key == "profile":
            continue
        if key not in BUILDING_KEYS:
            hint = did_you_mean(str(key), BUILDING_KEYS)
            raise ConfigError(
                f"{label}: building.{key}: unknown key (known: {', '.join(BUILDING_KEYS)}){hint}"
            )
        kw[BUILDING_KEYS[key]] = value
    kw.setdefault("n_floors", None if "profile" in kw else 3)
    for key in ("step", "stop"):
        if key not in sim:
            raise ConfigError(f"{label}: simulation.{key}: missing (a number of seconds)")
        kw[key] = sim[key]
    try:
        table = building_system(name=data.get("name"), **kw)
    except ConfigError as exc:
        raise ConfigError(f"{label}: {exc}") from None
    except (TypeError, ValueError) as exc:
        raise ConfigError(f"{label}: building: {exc}") from None
    if isinstance(origin, str):
        table["meta"]["profile"] = origin
    table["simulation"] = {**table["simulation"], **sim}
    table["record"] = {**table["record"], **rec}
    if "name" not in data:
        table.pop("name")
    return table


def building_file(
    n_floors: int | None,
    *,
    profile: str | Path = "uniform",
    height: float = STOREY_HEIGHT,
    rayleigh: float | None = None,
    step: float = 1e-3,
    stop: float = 53.7,
    name: str | None = None,
    **building: Any,
) -> str:
    """A compact system file: the building's inputs and its storey table, expanded when read.

    ``building``: further keys of :data:`BUILDING_KEYS` (``geometry``,
    ``record``, ``controllers``, ...). The storey table is written as one list
    per column (``[building.storeys]``), so every storey can be edited; the
    components, connections, cases and recorded signals are made from it by
    :func:`expand_building` when the file is read.
    """
    tab = storey_profile(n_floors, profile, height=height, rayleigh=rayleigh)
    n = tab.n
    storeys: dict[str, list[float]] = {
        "mass_kg": list(tab.mass_kg),
        "stiffness_N_per_m": list(tab.stiffness_N_per_m),
    }
    if rayleigh is None:
        storeys["damping_N_s_per_m"] = list(tab.damping_N_s_per_m)
    else:  # Rayleigh damping is applied when the file is read: the storey dashpots are a1 k_i
        building["rayleigh"] = float(rayleigh)
    storeys["height_m"] = list(tab.height_m)
    body = {"floors": n, "profile": str(profile), **building}
    system = building_system(n, profile=storeys, step=step, stop=stop, name=name, **{
        BUILDING_KEYS[k]: v for k, v in building.items()})  # fmt: skip
    every = system["record"].get("every", 1)
    out = [
        f"# decosim system file: {system['name']}",
        "# Generated by `decosim new building`; run with `decosim run <this file>`.",
        "# The [building] table and its storey table are expanded when the file is read",
        "# (decosim.families.building.generator.expand_building): one instance of the",
        "# built-in Floor FMU per storey, an ISMC controller per floor that sees only its",
        "# own floor's x and v, the section 3.4 cases and every floor's signals recorded.",
        "# units: kg, N/m, N s/m, m, s; metrics.csv names the unit in every column.",
        "",
        f"name = {_toml_value(system['name'])}",
        "",
        "[simulation]",
        f"step = {_toml_value(step)}",
        f"stop = {_toml_value(stop)}",
        "",
        "[building]",
    ]
    out += [f"{_key(k)} = {_toml_value(v)}" for k, v in body.items()]
    out += ["", "# one value per storey, bottom first (storey i lies below floor i)", "[building.storeys]"]
    out += [f"{k} = {_toml_value(v)}" for k, v in storeys.items()]
    if every > 1:
        out += [
            "",
            "[record]",
            f"# one step in {every} recorded: {len(system['record']['signals'])} signals x "
            f"{len(system['cases'])} cases at every step",
            f"# would exceed the {RECORD_LIMIT:.0e} recorded values a run takes",
            f"every = {every}",
        ]
    return "\n".join(out) + "\n"
