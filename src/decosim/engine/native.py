"""The native engine: :func:`decosim.master.run_python`'s loop in compiled C.

:func:`unsupported` says whether a :class:`~decosim.master.RunPlan` can run
natively (``None``) or names the first unit or fault that prevents it;
:func:`run` lays the plan's named fields (unit slices, sources, factors,
interpolation flags, visits, step order, faults, record index) out as C
structs, initialises the units exactly as the Python executor does, and calls
the kernel once per record block (about 0.5 % of the run), so the recorder,
the progress hook, ``stop_requested`` and Ctrl-C are served at the same
points as in Python. The kernel makes the same FMI calls in the same order
with the same values as the Python loop, the same floating-point operations
for gathers, slopes and the ISMC controller, and the same non-finite checks
(after every ``get_outputs``), so both engines give identical results and errors.

Noise faults draw their values per block from the manipulator's random
stream, and fault windows are evaluated in C from the same ``t0 + k*h``, so
nothing of size ``n_steps`` is allocated: memory does not grow with the run.

The kernel (``kernel.c``) is compiled on first use with ``$CC`` (default
``gcc``) ``-O2 -shared -fPIC -ffp-contract=off`` into
``<decosim cache>/engine/kernel-<hash>.so`` (atomic rename under a file lock).
"""

from __future__ import annotations

import contextlib
import ctypes as ct
import hashlib
import os
import shlex
import subprocess
import tempfile
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from decosim._filelock import locked
from decosim.errors import FmuError
from decosim.master import (
    BlockWriter,
    RunPlan,
    UnitPlan,
    _Diverged,
    _Interrupted,
    diverged,
    fail,
    prepare_units,
)
from decosim.recording import Recorder
from decosim.system import FaultSpec

__all__ = ["kernel_path", "run", "unsupported"]

_KIND_FMU, _KIND_RECORD, _KIND_ISMC = 0, 1, 2
_FAULT_KINDS = {"step": 0, "stuck": 1, "noise": 2}
_ERR_FUNCS = {1: "fmi2SetReal", 2: "fmi2GetReal", 3: "fmi2DoStep", 4: "fmi2SetRealInputDerivatives"}
_ERR_NONFINITE = 5
_CFLAGS = ("-O2", "-shared", "-fPIC", "-std=c99", "-ffp-contract=off")

_p = ct.c_void_p
_i32 = ct.c_int32
_i64 = ct.c_int64
_f64 = ct.c_double


class _Unit(ct.Structure):
    _fields_ = [
        ("kind", _i32),
        ("in_start", _i32),
        ("in_n", _i32),
        ("out_start", _i32),
        ("out_n", _i32),
        ("ft", _i32),
        ("continuous", _i32),
        ("n_faults", _i32),
        ("faults", _p),
        ("src", _p),
        ("fac", _p),
        ("ofs", _p),
        ("scale", _p),
        ("newflag", _p),
        ("der", _p),
        ("comp", _p),
        ("set_real", _p),
        ("get_real", _p),
        ("do_step", _p),
        ("set_der", _p),
        ("in_vr", _p),
        ("out_vr", _p),
        ("der_order", _p),
        ("table", _p),
        ("rec_k", _i64),
        ("n_x", _i32),
        ("pos", _p),
        ("x", _p),
        ("k1", _p),
        ("g1", _p),
        ("m1", _p),
        ("mu0", _f64),
        ("mu_x", _f64),
        ("beta", _f64),
        ("latched", _i32),
        ("gx0", _f64),
        ("i1", _f64),
    ]


class _Fault(ct.Structure):
    _fields_ = [
        ("kind", _i32),
        ("slot", _i64),
        ("K", _f64),
        ("start", _f64),
        ("stop", _f64),
        ("noise", _p),
        ("noise_k0", _i64),
        ("held_set", _i32),
        ("held", _f64),
    ]


class _Plan(ct.Structure):
    _fields_ = [
        ("n_units", _i32),
        ("units", _p),
        ("n_visits", _i32),
        ("visit_unit", _p),
        ("visit_sets", _p),
        ("n_held", _i32),
        ("held", _p),
        ("n_refresh", _i32),
        ("refresh", _p),
        ("n_step", _i32),
        ("step_order", _p),
        ("jacobi", _i32),
        ("n_faults", _i32),
        ("faults", _p),
        ("size", _i64),
        ("buf", _p),
        ("b_k", _p),
        ("b_prev", _p),
        ("n_rec", _i32),
        ("rec_idx", _p),
        ("rec", _p),
        ("rec_every", _i64),
        ("rec_n", _i64),
        ("t0", _f64),
        ("h", _f64),
        ("n_steps", _i64),
        ("k", _i64),
        ("done", _i32),
        ("err_code", _i32),
        ("err_unit", _i32),
        ("err_status", _i32),
        ("err_slot", _i64),
        ("err_step", _i64),
    ]


# --------------------------------------------------------------------------- kernel
_LIB: ct.CDLL | None = None
_LIB_ERROR: str | None = None


def kernel_path() -> Path:
    """Compile the kernel if needed and return the shared library's path.

    Raises
    ------
    RuntimeError
        If the compiler cannot be run or fails (with the tail of its output).
    """
    from decosim.fmus.build import cache_dir, fmi_headers

    src = Path(__file__).with_name("kernel.c")
    inc = fmi_headers()
    cc = os.environ.get("CC", "gcc")
    digest = hashlib.sha256()
    digest.update(src.read_bytes())
    digest.update(" ".join((cc, *_CFLAGS)).encode())
    for name in ("fmi2FunctionTypes.h", "fmi2TypesPlatform.h"):
        digest.update((inc / name).read_bytes())
    cache = cache_dir().parent / "engine"
    cache.mkdir(parents=True, exist_ok=True)
    target = cache / f"kernel-{digest.hexdigest()[:16]}.so"
    if target.is_file():
        return target
    with locked(cache / ".kernel.lock"):
        if target.is_file():
            return target  # another process built it while we waited
        fd, tmp = tempfile.mkstemp(prefix=".kernel-", suffix=".so.part", dir=cache)
        os.close(fd)
        try:
            cmd = [*shlex.split(cc), *_CFLAGS, f"-I{inc}", str(src), "-o", tmp, "-lm"]
            try:
                proc = subprocess.run(cmd, capture_output=True, text=True, check=False)
            except OSError as exc:
                raise RuntimeError(f"cannot run the C compiler {cc!r}: {exc}") from exc
            if proc.returncode != 0:
                tail = "\n".join((proc.stderr or proc.stdout).strip().splitlines()[-20:])
                raise RuntimeError(f"the C compiler {cc!r} failed on {src} (exit {proc.returncode}):\n{tail}")
            os.replace(tmp, target)
        finally:
            with contextlib.suppress(OSError):
                os.unlink(tmp)
    return target


def _kernel() -> ct.CDLL | None:
    """The loaded kernel, or None (reason in ``_LIB_ERROR``)."""
    global _LIB, _LIB_ERROR
    if _LIB is None and _LIB_ERROR is None:
        try:
            lib = ct.CDLL(str(kernel_path()))
            lib.decosim_run.argtypes = [ct.POINTER(_Plan), _i64]
            lib.decosim_run.restype = ct.c_int
            lib.decosim_sizes.argtypes = [_i32]
            lib.decosim_sizes.restype = _i64
            sizes = [lib.decosim_sizes(i) for i in range(3)]
            want = [ct.sizeof(_Unit), ct.sizeof(_Fault), ct.sizeof(_Plan)]
            if sizes != want:
                raise RuntimeError(f"struct layout mismatch between kernel.c {sizes} and native.py {want}")
            _LIB = lib
        except (OSError, RuntimeError, FmuError) as exc:
            _LIB_ERROR = str(exc)
    return _LIB


# --------------------------------------------------------------------------- support
def _record_ok(u: Any, h: float, t0: float, stop: float, n_steps: int) -> bool:
    inc = max(1, round(h / u.step))
    n = round((stop - t0) / u.step)
    return n_steps * inc <= n + 1


def unsupported(plan: RunPlan) -> str | None:
    """``None`` if ``plan`` can run natively, else why not (the first unit or fault in the way)."""
    from decosim.controllers.ismc import IsmcController
    from decosim.fmu_unit import FmuUnit
    from decosim.records import RecordUnit

    for up in plan.units:
        u = up.unit
        kind = type(u)
        if kind is FmuUnit:
            if not u.real_only:
                kinds = sorted(set(u.port_types.values()))
                return f"unit {u.name!r} has {' and '.join(kinds)} ports (native: Real signals only)"
            fmu = u._fmu
            if fmu is not None:
                for fn in ("fmi2SetReal", "fmi2GetReal", "fmi2DoStep", "fmi2SetRealInputDerivatives"):
                    if not hasattr(fmu.dll, fn):
                        return f"unit {u.name!r}: the FMU does not export {fn}"
        elif kind is RecordUnit:
            if not _record_ok(u, plan.step, plan.t0, plan.stop, plan.n_steps):
                return f"unit {u.name!r}: record step {u.step} does not tabulate the grid of step {plan.step}"
        elif kind is IsmcController:
            if not u._scalar:
                return f"unit {u.name!r}: ISMC with {u._m} inputs (only m = 1 is native)"
            if u.params.mu_x and len(u.inputs) != u._n:
                return f"unit {u.name!r}: state-dependent mu with known interconnections"
        else:
            return f"unit {u.name!r} ({kind.__name__}) has no native implementation"
    for f in plan.faults:
        if f.spec.kind not in _FAULT_KINDS:
            return f"{f.spec.where}: fault on {f.spec.target} ({f.spec.kind}) has no native implementation"
    if _kernel() is None:
        return f"the C kernel is not available: {_LIB_ERROR}"
    return None


# --------------------------------------------------------------------------- run
def _arr(a: Any, dtype: Any, keep: list) -> int | None:
    """Pointer to a contiguous copy (kept alive in ``keep``); None for None."""
    if a is None:
        return None
    arr = np.ascontiguousarray(a, dtype=dtype)
    keep.append(arr)
    return arr.ctypes.data


def _fn(dll: ct.CDLL, name: str) -> int:
    return ct.cast(getattr(dll, name), ct.c_void_p).value  # type: ignore[return-value]


def _unit_struct(cu: _Unit, up: UnitPlan, plan: RunPlan, keep: list) -> None:
    """Fill one kernel unit from its plan (buffer layout, interpolation) and its kind."""
    from decosim.fmu_unit import FmuUnit
    from decosim.records import RecordUnit

    u = up.unit
    h = plan.step
    cu.in_start, cu.in_n = up.inputs.start, up.inputs.stop - up.inputs.start
    cu.out_start, cu.out_n = up.outputs.start, up.outputs.stop - up.outputs.start
    cu.ft = int(up.feedthrough)
    cu.continuous = int(up.continuous)
    cu.n_faults = len(up.faults)
    cu.faults = _arr(up.faults, np.int32, keep)
    cu.src = _arr(up.sources, np.int64, keep)
    cu.fac = _arr(up.factor, np.float64, keep)
    cu.ofs = _arr(up.offset, np.float64, keep)
    if up.interpolation is not None:
        cu.scale = _arr(up.interpolation.scale, np.float64, keep)
        cu.newflag = _arr(up.interpolation.fresh, np.uint8, keep)
    cu.der = _arr(np.zeros(cu.in_n), np.float64, keep)
    if type(u) is FmuUnit:
        fmu = u._fmu
        assert fmu is not None  # initialised before the kernel plan is built
        cu.kind = _KIND_FMU
        cu.comp = fmu.component
        cu.set_real = _fn(fmu.dll, "fmi2SetReal")
        cu.get_real = _fn(fmu.dll, "fmi2GetReal")
        cu.do_step = _fn(fmu.dll, "fmi2DoStep")
        cu.set_der = _fn(fmu.dll, "fmi2SetRealInputDerivatives")
        keep.extend((u._in_vr, u._out_vr, u._der_order))
        cu.in_vr = ct.addressof(u._in_vr)
        cu.out_vr = ct.addressof(u._out_vr)
        cu.der_order = ct.addressof(u._der_order)
    elif type(u) is RecordUnit:
        cu.kind = _KIND_RECORD
        inc = max(1, round(h / u.step))
        cu.table = _arr(u._grid[::inc][: plan.n_steps + 1], np.float64, keep)
        cu.rec_k = 0
    else:  # IsmcController, m = 1
        p = u.params
        cu.kind = _KIND_ISMC
        cu.n_x = len(u.inputs)
        cu.pos = _arr(u._pos, np.int64, keep)
        x = np.zeros(cu.n_x)
        keep.append(x)
        cu.x = x.ctypes.data
        cu.k1 = _arr(u._k1, np.float64, keep)
        cu.g1 = _arr(u._g1, np.float64, keep)
        cu.m1 = _arr(u._m1, np.float64, keep)
        cu.mu0, cu.mu_x, cu.beta = float(p.mu0), float(p.mu_x), float(p.beta)
        cu.latched, cu.gx0, cu.i1 = 0, 0.0, 0.0


def run(
    *,
    plan: RunPlan,
    recorder: Recorder,
    progress: Callable[[int, int], None] | None = None,
    stop_requested: Callable[[], bool] | None = None,
) -> None:
    """Run ``plan`` natively: the Python executor's contract, rows, errors and calls.

    The kernel runs one record block per call (``block_rows * every`` steps) and
    writes the block's rows into the writer's block buffer; Python hands the
    block to the recorder, reports progress and asks ``stop_requested`` between
    calls, exactly where the Python executor does.
    """
    lib = _kernel()
    assert lib is not None
    units = [up.unit for up in plan.units]
    h, t0, n_steps = plan.step, plan.t0, plan.n_steps
    E, R, n_rows = plan.record.every, plan.record.block_rows, plan.record.n_rows
    keep: list = []
    k = 0
    t = t0
    cplan = _Plan()
    c_units = (_Unit * max(1, len(units)))()
    c_faults = (_Fault * max(1, len(plan.faults)))()
    writer = BlockWriter(plan, recorder)
    try:
        prepare_units(plan)
        rngs: list[tuple[int, np.random.Generator, FaultSpec]] = []
        for i, f in enumerate(plan.faults):
            s = f.spec
            cf = c_faults[i]
            cf.kind = _FAULT_KINDS[s.kind]
            cf.slot = f.slot
            cf.K = float(s.K) if s.kind == "step" else 0.0
            cf.start, cf.stop = float(s.start), float(s.stop)
            if s.kind == "noise":  # the manipulator's stream: one draw per active point, drawn per block
                rngs.append((i, np.random.default_rng(s.seed), s))
        for i, up in enumerate(plan.units):
            _unit_struct(c_units[i], up, plan, keep)
        buf = np.zeros(plan.size)
        b_k = np.zeros(plan.size)
        b_prev = np.zeros(plan.size)
        block = writer.block
        assert block.flags.c_contiguous and block.dtype == np.float64
        cplan.n_units, cplan.units = len(units), ct.addressof(c_units)
        cplan.n_visits = len(plan.visits)
        cplan.visit_unit = _arr([v.unit for v in plan.visits], np.int32, keep)
        cplan.visit_sets = _arr([v.sets_inputs for v in plan.visits], np.uint8, keep)
        cplan.n_held = len(plan.held)
        cplan.held = _arr(plan.held, np.int32, keep)
        cplan.n_refresh = len(plan.refresh)
        cplan.refresh = _arr(plan.refresh, np.int32, keep)
        cplan.n_step = len(plan.step_order)
        cplan.step_order = _arr(plan.step_order, np.int32, keep)
        cplan.jacobi = int(plan.jacobi)
        cplan.n_faults, cplan.faults = len(plan.faults), ct.addressof(c_faults)
        cplan.size = plan.size
        cplan.buf, cplan.b_k, cplan.b_prev = buf.ctypes.data, b_k.ctypes.data, b_prev.ctypes.data
        cplan.n_rec = len(plan.record.names)
        cplan.rec_idx = _arr(plan.record.index, np.int64, keep)
        cplan.rec = block.ctypes.data
        cplan.rec_every = E
        cplan.t0, cplan.h, cplan.n_steps = t0, h, n_steps
        cplan.k, cplan.done = 0, 0
        row0 = 0
        noise_keep: list = []
        while True:
            last_row = min(row0 + R, n_rows) - 1
            k_stop = last_row * E + 1  # the call records rows row0 ... last_row
            k_start = int(cplan.k)
            noise_keep.clear()
            for i, rng, s in rngs:
                ks = t0 + np.arange(k_start, k_stop) * h
                active = (s.start <= ks + 1e-12) & (ks < s.stop - 1e-12)
                noise = np.zeros(k_stop - k_start)
                noise[active] = rng.uniform(s.low, s.high, size=int(active.sum()))
                c_faults[i].noise = _arr(noise, np.float64, noise_keep)
                c_faults[i].noise_k0 = k_start
            cplan.rec_n = 0
            status = lib.decosim_run(ct.byref(cplan), k_stop)
            k = int(cplan.k)
            t = t0 + k * h
            writer.filled = int(cplan.rec_n)
            if status != 0:
                if cplan.err_code == _ERR_NONFINITE:
                    slot = int(cplan.err_slot)
                    raise diverged(plan, slot, buf[slot], int(cplan.err_step))
                raise _fmi_error(units[cplan.err_unit], cplan.err_code, cplan.err_status, t)
            if cplan.done:
                break
            writer.flush()
            row0 = last_row + 1
            if progress is not None:
                progress(k_stop - 1, n_steps)
            if stop_requested is not None and stop_requested():
                raise _Interrupted()
    except (Exception, KeyboardInterrupt) as exc:  # keep what was computed, whatever failed
        _sync(units, c_units, t0, h, int(cplan.k))
        raise fail(plan, writer, exc, k, t) from (None if isinstance(exc, (_Diverged, _Interrupted)) else exc)
    _sync(units, c_units, t0, h, n_steps)
    writer.flush()
    recorder.end(True, "")
    if progress is not None:
        progress(n_steps, n_steps)


def _fmi_error(u: Any, code: int, status: int, t: float) -> FmuError:
    """The FmuError the Python engine would raise for this failed call."""
    from fmpy.fmi1 import FMICallException

    inner = FMICallException(function=_ERR_FUNCS.get(code, "?"), status=status)
    if code == 3:
        return FmuError(f"{u.where}: doStep at t = {t:.6g} s failed: {inner}")
    return FmuError(f"{u.where}: {inner}")


def _sync(units: Sequence[Any], c_units: Any, t0: float, h: float, steps: int) -> None:
    """Leave the Python-side state of records and controllers as the Python engine would."""
    from decosim.controllers.ismc import IsmcController
    from decosim.records import RecordUnit

    for i, u in enumerate(units):
        cu = c_units[i]
        if type(u) is RecordUnit and cu.kind == _KIND_RECORD:
            u._k = int(cu.rec_k) * max(1, round(h / u.step))
            u.t = t0 + steps * h
            u._dirty = True
        elif type(u) is IsmcController and cu.kind == _KIND_ISMC and cu.x:
            u.u[:] = np.ctypeslib.as_array(ct.cast(cu.x, ct.POINTER(_f64)), (cu.n_x,))
            u._gx0 = float(cu.gx0) if cu.latched else None
            u._i1 = float(cu.i1)
            u.t = t0 + steps * h
            u._dirty = True
