"""Locate the data that ships with decosim (Modelica sources, C framework, examples).

In a wheel they live in ``decosim/_data/``; in a source checkout (editable
install) they are the top-level ``modelica/``, ``fmus/`` and ``examples/`` folders.
"""

from __future__ import annotations

from pathlib import Path

__all__ = ["data_dir"]

_PKG = Path(__file__).resolve().parent


def data_dir(name: str) -> Path:
    """Return the folder ``name`` (``"modelica"``, ``"fmus"`` or ``"examples"``)."""
    packaged = _PKG / "_data" / name
    if packaged.is_dir():
        return packaged
    checkout = _PKG.parents[1] / name
    if checkout.is_dir():
        return checkout
    raise FileNotFoundError(f"decosim data folder {name!r} not found (looked in {packaged}, {checkout})")
