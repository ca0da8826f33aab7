"""The curated public API resolves, and every public module declares ``__all__``."""

from __future__ import annotations

import importlib
import pkgutil

import pytest

import decosim


@pytest.mark.parametrize("name", decosim.__all__)
def test_public_names_resolve(name: str) -> None:
    assert getattr(decosim, name) is not None


def test_unknown_attribute_is_an_attribute_error() -> None:
    with pytest.raises(AttributeError):
        decosim.no_such_thing


def test_every_module_has_all_and_docstring() -> None:
    for mod in pkgutil.walk_packages(decosim.__path__, "decosim."):
        m = importlib.import_module(mod.name)
        assert m.__doc__, mod.name
        assert hasattr(m, "__all__"), mod.name
        for name in m.__all__:
            assert hasattr(m, name), f"{mod.name}.{name}"


def test_every_error_is_a_decosim_error() -> None:
    from decosim import errors

    for name in errors.__all__:
        assert issubclass(getattr(errors, name), decosim.DecosimError)
