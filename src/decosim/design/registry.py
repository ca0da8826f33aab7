"""Look up a design algorithm by its thesis number ("3-2", "4-4", "7", ...)."""

from __future__ import annotations

import importlib
from collections.abc import Callable

from decosim.errors import ConfigError

__all__ = ["algorithm", "algorithms"]

_MODULES = (
    "decosim.design.state_feedback",
    "decosim.design.observer",
    "decosim.design.output_feedback",
    "decosim.design.dynamic_output",
    "decosim.design.fault_observer",
    "decosim.design.coordinator",
    "decosim.design.printed",
)


def algorithms() -> dict[str, Callable]:
    """Every available algorithm, by thesis number."""
    table: dict[str, Callable] = {}
    for name in _MODULES:
        try:
            mod = importlib.import_module(name)
        except ModuleNotFoundError as exc:
            if exc.name != name:
                raise
            continue
        table.update(getattr(mod, "ALGORITHMS", {}))
    return dict(
        sorted(table.items(), key=lambda kv: [int(p) if p.isdigit() else p for p in kv[0].split("-")])
    )


def algorithm(number: str, where: str = "design") -> Callable:
    """The design function of Algorithm ``number``.

    Raises
    ------
    ConfigError
        If there is no such algorithm (the message lists the known ones).
    """
    table = algorithms()
    key = number.removeprefix("alg_").replace("_", "-")
    if key not in table:
        raise ConfigError(f"{where}: unknown algorithm {number!r}; known: {', '.join(table)}")
    return table[key]
