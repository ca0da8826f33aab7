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


def _design_ismc(
    spec: ComponentSpec, system: SystemSpec, units: Mapping[str, Unit]
) -> tuple[IsmcController, dict[str, Any]]:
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

    # linear gain ---------------------------------------------------------------
    if "gains" in o:
        try:
            k = np.asarray(o["gains"], float).reshape(B.shape[1], A.shape[0])
        except ValueError as exc:
            raise ConfigError(
                f"{w}.gains: expected a {B.shape[1]}x{A.shape[0]} matrix, got {o['gains']!r}"
            ) from exc
        record["design"] = {"algorithm": "given"}
    elif "gains_from" in o:
        k = _gains_from_file(o["gains_from"], spec.name, plant.name, system, w)
        k = k.reshape(B.shape[1], A.shape[0])
        record["design"] = {"algorithm": "file", "file": str(o["gains_from"])}
    else:
        alg = str(o.get("design", "3-2"))
        from decosim.design import registry
        from decosim.design.model import SubsystemModel

        func = registry.algorithm(alg, where=f"{w}.design")
        opts = o.get("design_options", {})
        res = func([SubsystemModel(spec.name, A, B, E=E)], **opts)[0]
        k = np.asarray(res.gains["k"], float)
        record["design"] = res.to_dict()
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
    p = IsmcParameters(A=A, B=B, k=k, mu0=mu0, mu_x=mu_x, beta=beta)
    p.check(system.step, w)
    record.update({"mu0": mu0, "mu_x": mu_x, "beta": beta, "G": p.G.tolist()})
    return IsmcController(spec.name, p, states), record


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
    for spec in system.components:
        if spec.type == "ismc":
            units[spec.name], designs[spec.name] = _design_ismc(spec, system, units)
    return Assembly([units[c.name] for c in system.components], designs)
