"""Extraction of FMU archives, once per file version and process.

A 1000-floor building has 1000 instances of one FMU: the archive is unzipped
once into a temporary folder, within the archive limits of
:mod:`decosim.archive`, and every instance
loads its binary from there. The key is the resolved path with the file's
modification time, so a rebuilt FMU is extracted again. A process removes the
folders it extracted when it exits: at interpreter exit, and in a
:mod:`multiprocessing` child (a campaign's Dask worker), which leaves by
``os._exit`` without running :mod:`atexit`, by its exit finalisers; a forked
child never removes its parent's folders.
"""

from __future__ import annotations

import atexit
import os
import shutil
import sys
from pathlib import Path

from decosim.archive import extract_to_temp

__all__ = ["extract_once"]

#: (resolved path, mtime) -> (folder, id of the process that extracted it)
_EXTRACTED: dict[tuple[str, float], tuple[str, int]] = {}
_CLEANING: set[int] = set()  # processes whose exit removes their folders


def extract_once(path: Path) -> str:
    """The folder ``path`` is extracted to, extracting it on first use.

    Raises
    ------
    ArchiveError
        An archive over the limits, with unsafe entry names, or damaged.
    OSError
        A missing or unreadable file.
    """
    key = (str(path.resolve()), path.stat().st_mtime)
    if key not in _EXTRACTED:
        pid = os.getpid()
        if pid not in _CLEANING:
            _CLEANING.add(pid)
            util = sys.modules.get("multiprocessing.util")  # imported by then in a child
            if util is not None:
                util.Finalize(None, _cleanup, exitpriority=0)
        _EXTRACTED[key] = (extract_to_temp(path), pid)
    return _EXTRACTED[key][0]


@atexit.register
def _cleanup() -> None:  # pragma: no cover - process exit
    pid = os.getpid()
    for folder, owner in list(_EXTRACTED.values()):
        if owner == pid:
            shutil.rmtree(folder, ignore_errors=True)
