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


def _design_gains(noms: list[_Nominal], system: SystemSpec) -> dict[str, np.ndarray]:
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
        if next(iter(inspect.signature(func).parameters)) == "model":
            raise ConfigError(
                f"{w}.design: Algorithm {alg} designs overlapping gains from the known "
                "interconnections (Eqs. 3-51, 3-67): each controller would need the other "
                "subsystems' states, which an ismc controller does not see; get the gains with "
                f"`decosim design -a {alg}` (algorithms for ismc: 3-1 … 3-4)"
            )
        subs = [SubsystemModel(nm.spec.name, nm.A, nm.B, E=nm.E) for nm in members]
        try:
            results = func(subs, **json.loads(opts_text))
        except TypeError as exc:
            raise ConfigError(f"{w}.design_options: {exc}") from exc
        for nm, res in zip(members, results, strict=True):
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
    p = IsmcParameters(A=nm.A, B=B, k=k, mu0=mu0, mu_x=mu_x, beta=beta)
    p.check(system.step, w)
    record.update({"mu0": mu0, "mu_x": mu_x, "beta": beta, "G": p.G.tolist()})
    return IsmcController(spec.name, p, nm.states), record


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
    gains = _design_gains(noms, system)
    for nm in noms:
        units[nm.spec.name], designs[nm.spec.name] = _build_ismc(nm, gains[nm.spec.name], system, units)
    return Assembly([units[c.name] for c in system.components], designs)
