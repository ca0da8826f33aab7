"""Hand-written C test FMUs (tests/fmus_c), compiled with the system C compiler (tests only).

Another exporter than decosim's own framework and pythonfmu: each model is one
C file over a small FMI 2.0 CS skeleton (``testfmu.h``) and a hand-written
model description; :func:`build_c_fmus` compiles them with ``$CC`` (default
``cc``) and zips description and binary into ``<name>.fmu``.
"""

from __future__ import annotations

import os
import shlex
import subprocess
import zipfile
from pathlib import Path

__all__ = ["C_FMUS", "build_c_fmus"]

HERE = Path(__file__).parent / "fmus_c"
#: FMU name -> (C model file, model description file).
C_FMUS = {
    "Ball": ("Ball.c", "Ball.xml"),
    "Clock": ("Clock.c", "Clock.xml"),
    "ClockVendor": ("Clock.c", "ClockVendor.xml"),
    "Stopper": ("Stopper.c", "Stopper.xml"),
    "Relay": ("Relay.c", "Relay.xml"),
}


def build_c_fmus(out: Path) -> dict[str, Path]:
    """Compile every model of :data:`C_FMUS` into ``out`` and return ``{name: .fmu path}``."""
    from fmpy import platform, sharedLibraryExtension

    from decosim.fmus.build import fmi_headers

    cc = shlex.split(os.environ.get("CC", "cc"))
    libs: dict[str, Path] = {}
    fmus = {}
    for name, (src, xml) in C_FMUS.items():
        ident = Path(src).stem
        if src not in libs:
            lib = out / f"{ident}{sharedLibraryExtension}"
            cmd = [*cc, "-shared", "-fPIC", "-O2", "-std=c99", "-Wall", "-Werror",
                   f"-I{fmi_headers()}", f"-I{HERE}", str(HERE / src), "-o", str(lib), "-lm"]  # fmt: skip
            proc = subprocess.run(cmd, capture_output=True, text=True, check=False)
            assert proc.returncode == 0, f"{' '.join(cmd)}\n{proc.stderr}"
            libs[src] = lib
        fmu = out / f"{name}.fmu"
        with zipfile.ZipFile(fmu, "w", zipfile.ZIP_DEFLATED) as z:
            z.write(HERE / xml, "modelDescription.xml")
            z.write(libs[src], f"binaries/{platform}/{ident}{sharedLibraryExtension}")
        fmus[name] = fmu
    return fmus
