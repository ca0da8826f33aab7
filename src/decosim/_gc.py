"""Keep Python's cyclic garbage collector off the objects of decosim's start-up.

Start-up (the imports, the system file's schema) creates some 30 000
long-lived objects and almost no cyclic garbage, yet the collector runs every
700 allocations and walks each young object at least twice before it settles
in the oldest generation: 20-40 ms of a short ``decosim run`` on the test
machine. :func:`paused` switches the collector off for such a phase and, with
``freeze``, moves what the phase left into the permanent generation
(:func:`gc.freeze`), which later collections skip; :func:`thawed` gives those
objects back to the collector when the command ends, so a caller that runs
commands in-process (the tests) keeps its collector as it was.
"""

from __future__ import annotations

import contextlib
import gc
from collections.abc import Iterator

__all__ = ["paused", "paused_if_frozen", "thawed"]

#: The permanent generation holds what :func:`paused` froze (and nothing frozen by others).
_FROZE = False


@contextlib.contextmanager
def paused(freeze: bool = False) -> Iterator[None]:
    """No automatic collection inside the block; then, with ``freeze``, :func:`gc.freeze`.

    Nothing changes when the collector was already off, and nothing is frozen
    when someone else already froze objects (their :func:`gc.unfreeze` stays
    theirs). The collector is switched back on when the block ends, however it
    ends.
    """
    global _FROZE
    if not gc.isenabled():
        yield
        return
    gc.disable()
    try:
        yield
    finally:
        if freeze and (_FROZE or gc.get_freeze_count() == 0):
            gc.freeze()
            _FROZE = True
        gc.enable()


def paused_if_frozen() -> contextlib.AbstractContextManager[None]:
    """:func:`paused` with ``freeze`` inside a command whose start-up froze its objects, else nothing.

    For a later start-up phase of the same command (the assembly of the units in
    :func:`decosim.experiment.run_system`); a library caller's collector is left alone.
    """
    return paused(freeze=True) if _FROZE else contextlib.nullcontext()


@contextlib.contextmanager
def thawed() -> Iterator[None]:
    """After the block, :func:`gc.unfreeze` what :func:`paused` froze inside it (if anything)."""
    global _FROZE
    try:
        yield
    finally:
        if _FROZE:
            gc.unfreeze()
            _FROZE = False
