"""Turn a :class:`~decosim.system.SystemSpec` into runtime units.

FMU components become :class:`~decosim.fmu_unit.FmuUnit` (``builtin:<Model>``
builds/caches the shipped plant FMU), record components become
:class:`~decosim.records.RecordUnit`, and each ``ismc`` controller is designed
here for its own plant: the nominal ``(A_i, B_i, E_i)`` comes from linearising
the plant FMU itself (:func:`~decosim.linearize.linearize_fmu`), the gain from
the named LMI algorithm (default Algorithm 3-2) unless given by hand, and
``mu`` from Eq. 3-12 (:func:`~decosim.controllers.ismc.mu_from_bounds`) unless given.
"""

from __future__ import annotations

import inspect
import json
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from decosim.controllers.ismc import IsmcController, IsmcParameters, mu_from_bounds
from decosim.errors import ConfigError, RecordError
from decosim.fmu_unit import FmuUnit
from decosim.linearize import linearize_fmu
from decosim.records import RecordUnit, load_record
from decosim.system import ComponentSpec, SystemSpec
from decosim.units import Unit

__all__ = ["Assembly", "assemble", "resolve_fmu"]


@dataclass
class Assembly:
    """Runtime units plus what was designed for them (written as ``gains.json``)."""

    units: list[Unit]
    designs: dict[str, dict[str, Any]] = field(default_factory=dict)

    def unit(self, name: str) -> Unit:
        """The unit called ``name``."""
        for u in self.units:
            if u.name == name:
                return u
        raise KeyError(name)


def resolve_fmu(value: str, base_dir: Path, where: str) -> Path:
    """``builtin:<Model>`` → the cached built FMU; otherwise a path (relative to the file)."""
    if value.startswith("builtin:"):
        from decosim.fmus import available_models, fmu_path

        model = value.removeprefix("builtin:")
        if model not in available_models():
            raise ConfigError(
                f"{where}.fmu: unknown built-in model {model!r} (known: {', '.join(available_models())})"
            )
        return fmu_path(model)
    path = Path(value)
    return path if path.is_absolute() else base_dir / path


def _float(value: Any, where: str) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ConfigError(f"{where}: expected a number, got {value!r}")
    return float(value)


def _gains_from_file(value: Any, controller: str, plant: str, system: SystemSpec, where: str) -> np.ndarray:
    """``k`` of a ``decosim design --out`` file (by plant) or a run's ``gains.json`` (by controller)."""
    import json

    path = Path(str(value))
    if not path.is_absolute():
        path = system.base_dir / path
    try:
        data = json.loads(path.read_text())
    except OSError as exc:
        raise ConfigError(f"{where}.gains_from: cannot read {path} ({exc.strerror})") from exc
    except json.JSONDecodeError as exc:
        raise ConfigError(f"{where}.gains_from: {path} is not JSON ({exc})") from exc
    if controller in data and "k" in data[controller]:
        return np.asarray(data[controller]["k"], float)
    sub = data.get("subsystems", {}).get(plant)
    if sub is None or "k" not in sub.get("gains", {}):
        raise ConfigError(
            f"{where}.gains_from: {path} has no gain 'k' for controller {controller!r} or subsystem {plant!r}"
        )
    return np.asarray(sub["gains"]["k"], float)


@dataclass
class _Nominal:
    """One ISMC controller's plant model, before its gains are known."""

    spec: ComponentSpec
    plant: FmuUnit
    states: tuple[str, ...]
    A: np.ndarray
    B: np.ndarray
    E: np.ndarray | None
    record: dict[str, Any]
    # known interconnections (section 3.3.2): extra inputs w and Z_i = Z w
    extra: tuple[str, ...] = ()
    extra_sources: tuple[str, ...] = ()
    extra_feedthrough: tuple[str, ...] = ()
    Z: np.ndarray | None = None
    columns: dict[str, int] = field(default_factory=dict)  # plant -> first column of its states in w


def _nominal(spec: ComponentSpec, units: Mapping[str, Unit]) -> _Nominal:
    """Linearise the controller's own plant FMU: ``(A_i, B_i, E_i)`` (Eq. 3-1)."""
    o = spec.options
    w = spec.where
    plant = units.get(o["plant"])
    if not isinstance(plant, FmuUnit):
        raise ConfigError(f"{w}.plant: {o['plant']!r} must be an FMU component")
    states = tuple(o.get("states", ("x", "v")))
    inputs = o.get("input", "u")
    inputs = (inputs,) if isinstance(inputs, str) else tuple(inputs)
    dist = o.get("disturbance", ())
    dist = (dist,) if isinstance(dist, str) else tuple(dist)
    for n in (*inputs, *dist):
        if n not in plant.inputs:
            raise ConfigError(f"{w}: {n!r} is not an input of {plant.name} (inputs: {plant.inputs})")
    params = dict(plant.parameters)
    lin_over = o.get("linearize_parameters", {})
    if not isinstance(lin_over, dict):
        raise ConfigError(f"{w}.linearize_parameters: expected a table")
    params.update(lin_over)
    lm = linearize_fmu(plant.path, states=states, inputs=(*inputs, *dist), parameters=params)
    A = lm.A
    B = lm.columns(inputs)
    E = lm.columns(dist) if dist else None
    record: dict[str, Any] = {"plant": plant.name, "A": A.tolist(), "B": B.tolist()}
    if E is not None:
        record["E"] = E.tolist()
    return _Nominal(spec, plant, states, A, B, E, record)


def _known_interconnections(noms: list[_Nominal], system: SystemSpec) -> Any:
    """Give every ``interconnections = "known"`` controller its ``Z_i`` (Eq. 3-51).

    The interconnections come from linearising every controlled plant and
    closing the plant-to-plant connections (:mod:`decosim.linear_system`):
    ``Z_i = sum_j L_ij x_j + B_ij u_j`` (Eq. 3-50). The controller's extra
    inputs are every other controlled plant's states (``<plant>_<state>``) and
    the commands of the controllers whose ``B_ij`` is not zero (``<ctrl>_u``);
    each must be connected in the system file.

    Returns
    -------
    InterconnectedModel or None
        The model (for overlapping designs), or None if no controller asks.
    """
    modes = {}
    for nm in noms:
        mode = nm.spec.options.get("interconnections", "unknown")
        if mode not in ("unknown", "known"):
            raise ConfigError(
                f"{nm.spec.where}.interconnections: expected 'unknown' or 'known', got {mode!r}"
            )
        modes[nm.spec.name] = mode
    if "known" not in modes.values():
        return None
    from decosim.linear_system import linear_system

    by_plant = {nm.plant.name: nm for nm in noms}
    lin = linear_system(
        system,
        {p: nm.plant for p, nm in by_plant.items()},
        overrides={p: dict(nm.spec.options.get("linearize_parameters", {})) for p, nm in by_plant.items()},
    )
    inputs = {p: nm.spec.options.get("input", "u") for p, nm in by_plant.items()}
    model = lin.interconnected(inputs)
    plants = [s.name for s in model.subsystems]
    connected = {(c.src, c.dst) for c in system.connections}
    for i, p in enumerate(plants):
        nm = by_plant[p]
        if modes[nm.spec.name] != "known":
            continue
        names, sources, blocks, ft = [], [], [], []
        col = 0
        for j, q in enumerate(plants):
            if j == i:
                continue
            nm.columns[q] = col
            for s in lin.models[q].states:
                names.append(f"{q}_{s}")
                sources.append(f"{q}.{s}")
                ft.append(f"{q}_{s}")
            blocks.append(model.L.get((i, j), np.zeros((model.subsystems[i].n, model.subsystems[j].n))))
            col += model.subsystems[j].n
        for j, q in enumerate(plants):
            Bc = model.Bc.get((i, j))
            if j == i or Bc is None:
                continue
            ctrl = by_plant[q].spec.name
            m = model.subsystems[j].m
            outs = ["u"] if m == 1 else [f"u{r + 1}" for r in range(m)]
            names += [f"{ctrl}_{o}" for o in outs]
            sources += [f"{ctrl}.{o}" for o in outs]
            blocks.append(Bc)
        missing = [
            f"{s} -> {nm.spec.name}.{n}"
            for s, n in zip(sources, names, strict=True)
            if (s, f"{nm.spec.name}.{n}") not in connected
        ]
        if missing:
            raise ConfigError(
                f"{nm.spec.where}: known interconnections need these connections: {', '.join(missing)}"
            )
        nm.extra, nm.extra_sources, nm.extra_feedthrough = tuple(names), tuple(sources), tuple(ft)
        nm.Z = np.hstack(blocks) if blocks else np.zeros((nm.A.shape[0], 0))
        nm.record["interconnections"] = {"inputs": list(names), "Z": nm.Z.tolist()}
    return model


def _row_to_inputs(nm: _Nominal, model: Any, row: np.ndarray) -> np.ndarray:
    """Reorder an aggregate gain row block ``K_i`` (m x sum n_j) to the inputs ``[x_i; w]``."""
    offs = np.concatenate([[0], np.cumsum([s.n for s in model.subsystems])])
    names = [s.name for s in model.subsystems]
    i = names.index(nm.plant.name)
    k = np.zeros((row.shape[0], nm.A.shape[0] + (0 if nm.Z is None else nm.Z.shape[1])))
    k[:, : nm.A.shape[0]] = row[:, offs[i] : offs[i + 1]]
    n = nm.A.shape[0]
    for j, q in enumerate(names):
        if j != i:
            c = n + nm.columns[q]
            k[:, c : c + (offs[j + 1] - offs[j])] = row[:, offs[j] : offs[j + 1]]
    return k


def _design_gains(noms: list[_Nominal], system: SystemSpec, known_model: Any = None) -> dict[str, np.ndarray]:
    """The linear gain ``k_i`` of every controller: given, from a file, or designed.

    Controllers that name the same algorithm (and options) are designed in one
    call, so a one-shot algorithm (3-3/3-4, Eqs. 3-43 … 3-48) really sees all of
    its subsystems together; per-subsystem algorithms give the same result either way.
    """
    from decosim.design import registry
    from decosim.design.model import SubsystemModel

    gains: dict[str, np.ndarray] = {}
    groups: dict[tuple[str, str], list[_Nominal]] = {}
    for nm in noms:
        o, w = nm.spec.options, nm.spec.where
        m, n = nm.B.shape[1], nm.A.shape[0]
        if "gains" in o:
            try:
                gains[nm.spec.name] = np.asarray(o["gains"], float).reshape(m, n)
            except ValueError as exc:
                raise ConfigError(f"{w}.gains: expected a {m}x{n} matrix, got {o['gains']!r}") from exc
            nm.record["design"] = {"algorithm": "given"}
        elif "gains_from" in o:
            k = _gains_from_file(o["gains_from"], nm.spec.name, nm.plant.name, system, w)
            gains[nm.spec.name] = k.reshape(m, n)
            nm.record["design"] = {"algorithm": "file", "file": str(o["gains_from"])}
        else:
            alg = str(o.get("design", "3-2"))
            opts = o.get("design_options", {})
            if not isinstance(opts, dict):
                raise ConfigError(f"{w}.design_options: expected a table")
            groups.setdefault((alg, json.dumps(opts, sort_keys=True)), []).append(nm)
    for (alg, opts_text), members in groups.items():
        w = members[0].spec.where
        func = registry.algorithm(alg, where=f"{w}.design")
        subs = [SubsystemModel(nm.spec.name, nm.A, nm.B, E=nm.E) for nm in members]
        overlapping = next(iter(inspect.signature(func).parameters)) == "model"
        if overlapping:
            if (
                known_model is None
                or any(nm.Z is None for nm in members)
                or len(members) != len(known_model.subsystems)
            ):
                raise ConfigError(
                    f"{w}.design: Algorithm {alg} designs overlapping gains from the known "
                    "interconnections (Eqs. 3-51, 3-67): every controller of the system must say "
                    '`interconnections = "known"` and use it (each then sees the other subsystems\' '
                    "states); or get the gains with `decosim design`"
                )
            order = {s.name: i for i, s in enumerate(known_model.subsystems)}
            members = sorted(members, key=lambda nm: order[nm.plant.name])
        try:
            results = func(known_model if overlapping else subs, **json.loads(opts_text))
        except TypeError as exc:
            raise ConfigError(f"{w}.design_options: {exc}") from exc
        for nm, res in zip(members, results, strict=True):
            if overlapping:
                gains[nm.spec.name] = _row_to_inputs(nm, known_model, np.asarray(res.info["K_row"], float))
                nm.record["design"] = res.to_dict()
                continue
            if "k" not in res.gains:
                raise ConfigError(
                    f"{nm.spec.where}.design: Algorithm {alg} gives no state-feedback gain k "
                    f"(gains: {', '.join(res.gains)}); an ismc controller needs one"
                )
            gains[nm.spec.name] = np.asarray(res.gains["k"], float)
            nm.record["design"] = res.to_dict()
    return gains


def _build_ismc(
    nm: _Nominal, k: np.ndarray, system: SystemSpec, units: Mapping[str, Unit]
) -> tuple[IsmcController, dict[str, Any]]:
    spec, o, w = nm.spec, nm.spec.options, nm.spec.where
    B, E = nm.B, nm.E
    record = nm.record
    record["k"] = k.tolist()

    # switching gain and boundary layer ----------------------------------------
    mu = o.get("mu", {})
    if isinstance(mu, (int, float)) and not isinstance(mu, bool):
        mu0, mu_x = float(mu), 0.0
    elif isinstance(mu, dict):
        bounds = dict(mu)
        d_bar = bounds.pop("d_bar", 0.0)
        if isinstance(d_bar, str) and d_bar.startswith("peak:"):
            src = units.get(d_bar.removeprefix("peak:"))
            if not isinstance(src, RecordUnit):
                raise ConfigError(f"{w}.mu.d_bar: {d_bar!r} must name a record component")
            d_bar = src.record.peak
        d_bar = _float(d_bar, f"{w}.mu.d_bar")
        allowed = {"matched_bar", "kappa", "gamma", "eta", "beta_z", "K_max", "safety"}
        bad = set(bounds) - allowed
        if bad:
            raise ConfigError(f"{w}.mu: unknown field(s) {sorted(bad)}; allowed d_bar, {sorted(allowed)}")
        mu0, mu_x = mu_from_bounds(
            B, E, d_bar=d_bar, **{k_: _float(v, f"{w}.mu.{k_}") for k_, v in bounds.items()}
        )
    else:
        raise ConfigError(f"{w}.mu: expected a number or a table of Eq. 3-12 bounds, got {mu!r}")
    beta = o.get("beta", "auto")
    if beta == "auto":
        beta = max(system.step * mu0, 1e-12)
    beta = _float(beta, f"{w}.beta")
    p = IsmcParameters(A=nm.A, B=B, k=k, mu0=mu0, mu_x=mu_x, beta=beta, Z=nm.Z)
    p.check(system.step, w)
    assert p.G is not None  # set by IsmcParameters.__post_init__
    record.update({"mu0": mu0, "mu_x": mu_x, "beta": beta, "G": p.G.tolist()})
    record["k"] = p.k.tolist()
    return IsmcController(spec.name, p, nm.states, nm.extra, nm.extra_feedthrough), record


def assemble(system: SystemSpec) -> Assembly:
    """Build every unit of ``system`` (and design its controllers).

    Raises
    ------
    ConfigError, FmuError, RecordError
        With the file and field of the offending component.
    """
    units: dict[str, Unit] = {}
    designs: dict[str, dict[str, Any]] = {}
    # plants and sources first: controllers are designed from them
    for spec in system.components:
        o = spec.options
        if spec.type == "fmu":
            path = resolve_fmu(o["fmu"], system.base_dir, spec.where)
            units[spec.name] = FmuUnit(spec.name, path, o.get("parameters", {}), spec.where)
        elif spec.type == "record":
            try:
                rec = load_record(o["record"], system.base_dir, float(o.get("scale", 1.0)))
            except RecordError as exc:
                raise RecordError(f"{spec.where}.record: {exc}") from exc
            units[spec.name] = RecordUnit(spec.name, rec, system.step)
    noms = [_nominal(spec, units) for spec in system.components if spec.type == "ismc"]
    known_model = _known_interconnections(noms, system)
    gains = _design_gains(noms, system, known_model)
    for nm in noms:
        units[nm.spec.name], designs[nm.spec.name] = _build_ismc(nm, gains[nm.spec.name], system, units)
    return Assembly([units[c.name] for c in system.components], designs)
