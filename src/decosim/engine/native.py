"""The native engine: :meth:`decosim.master.Master.run`'s loop in compiled C.

:func:`unsupported` says whether a run can go native (``None``) or names the
first unit or fault that prevents it; :func:`run` builds the plan arrays from the
master's plans, initialises the units exactly as the Python engine does, and
calls the kernel in chunks of about 0.5 % of the steps (so the progress hook
and Ctrl-C work). The kernel makes the same FMI calls in the same order with
the same values as the Python loop, and the same floating-point operations for
gathers, slopes and the ISMC controller, so both engines give identical results.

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
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from decosim._filelock import locked
from decosim.errors import FmuError, SimulationError
from decosim.results import RunResult

__all__ = ["kernel_path", "run", "unsupported"]

_KIND_FMU, _KIND_RECORD, _KIND_ISMC = 0, 1, 2
_FAULT_KINDS = {"step": 0, "stuck": 1, "noise": 2}
_ERR_FUNCS = {1: "fmi2SetReal", 2: "fmi2GetReal", 3: "fmi2DoStep", 4: "fmi2SetRealInputDerivatives"}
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
        ("active", _p),
        ("noise", _p),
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
        ("t0", _f64),
        ("h", _f64),
        ("n_steps", _i64),
        ("k", _i64),
        ("done", _i32),
        ("err_code", _i32),
        ("err_unit", _i32),
        ("err_status", _i32),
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


def unsupported(
    graph: Any, manips: Mapping[str, Sequence[tuple[int, Any]]], h: float, t0: float, stop: float
) -> str | None:
    """``None`` if the run can go native, else why not (the first unit or fault in the way)."""
    from decosim.controllers.ismc import IsmcController
    from decosim.faults import Manipulator
    from decosim.fmu_unit import FmuUnit
    from decosim.records import RecordUnit

    n_steps = round((stop - t0) / h)
    for u in graph.units:
        kind = type(u)
        if kind is FmuUnit:
            fmu = u._fmu
            if fmu is not None:
                for fn in ("fmi2SetReal", "fmi2GetReal", "fmi2DoStep", "fmi2SetRealInputDerivatives"):
                    if not hasattr(fmu.dll, fn):
                        return f"unit {u.name!r}: the FMU does not export {fn}"
        elif kind is RecordUnit:
            if not _record_ok(u, h, t0, stop, n_steps):
                return f"unit {u.name!r}: record step {u.step} does not tabulate the grid of step {h}"
        elif kind is IsmcController:
            if not u._scalar:
                return f"unit {u.name!r}: ISMC with {u._m} inputs (only m = 1 is native)"
            if u.params.mu_x and len(u.inputs) != u._n:
                return f"unit {u.name!r}: state-dependent mu with known interconnections"
        else:
            return f"unit {u.name!r} ({kind.__name__}) has no native implementation"
    for name, lst in manips.items():
        for _, m in lst:
            if type(m) is not Manipulator or m.spec.kind not in _FAULT_KINDS:
                return f"{m.spec.where}: fault on {name} ({m.spec.kind}) has no native implementation"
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


def run(
    *,
    graph: Any,
    visits: Sequence[tuple[tuple, bool]],
    held: Sequence[tuple],
    step_order: Sequence[tuple],
    manips: Mapping[str, Sequence[tuple[int, Any]]],
    names: Sequence[str],
    rec: np.ndarray,
    rec_idx: np.ndarray,
    buf: np.ndarray,
    case: Any,
    t0: float,
    stop: float,
    h: float,
    n_steps: int,
    jacobi: bool,
    progress: Callable[[int, int], None] | None = None,
) -> RunResult:
    """Run the master's plans natively (the Python loop's contract, results and errors)."""
    from decosim.fmu_unit import FmuUnit
    from decosim.records import RecordUnit

    lib = _kernel()
    assert lib is not None
    units = list(graph.units)
    index = {u.name: i for i, u in enumerate(units)}
    plans = {p[0].name: p for p in step_order}
    keep: list = []
    t_grid = t0 + np.arange(n_steps + 1) * h  # the same floats as t0 + k*h
    k = 0
    t = t0
    plan = _Plan()
    c_units = (_Unit * max(1, len(units)))()
    try:
        for u in units:
            u.bind(graph.bound[u.name])
            u.initialize(t0, stop)
        faults: list[tuple[int, Any]] = []
        fault_of: dict[str, list[int]] = {}
        for uname, lst in manips.items():
            for slot, m in lst:
                m.reset()
                fault_of.setdefault(uname, []).append(len(faults))
                faults.append((slot, m))
        c_faults = (_Fault * max(1, len(faults)))()
        for i, (slot, m) in enumerate(faults):
            s = m.spec
            cf = c_faults[i]
            cf.kind = _FAULT_KINDS[s.kind]
            cf.slot = slot
            cf.K = float(s.K) if s.kind == "step" else 0.0
            active = (s.start <= t_grid + 1e-12) & (t_grid < s.stop - 1e-12)
            cf.active = _arr(active, np.uint8, keep)
            if s.kind == "noise":
                noise = np.zeros(n_steps + 1)
                rng = np.random.default_rng(s.seed)  # the manipulator's stream: one draw per active point
                noise[active] = rng.uniform(s.low, s.high, size=int(active.sum()))
                cf.noise = _arr(noise, np.float64, keep)
        for i, u in enumerate(units):
            _, isl, src, fac, ofs, osl, _, ft, interp = plans[u.name]
            cu = c_units[i]
            cu.in_start, cu.in_n = isl.start, isl.stop - isl.start
            cu.out_start, cu.out_n = osl.start, osl.stop - osl.start
            cu.ft = int(bool(ft))
            cu.continuous = int(bool(u.continuous_outputs))
            fl = fault_of.get(u.name, [])
            cu.n_faults = len(fl)
            cu.faults = _arr(fl, np.int32, keep)
            cu.src = _arr(src, np.int64, keep)
            cu.fac = _arr(fac, np.float64, keep)
            cu.ofs = _arr(ofs, np.float64, keep)
            if interp is not None:
                cu.scale = _arr(interp[0], np.float64, keep)
                cu.newflag = _arr(interp[1], np.uint8, keep)
            cu.der = _arr(np.zeros(cu.in_n), np.float64, keep)
            if type(u) is FmuUnit:
                fmu = u._fmu
                assert fmu is not None  # initialised by run() before the plan is built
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
                cu.table = _arr(u._grid[::inc][: n_steps + 1], np.float64, keep)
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
        b_k = np.zeros(graph.size)
        b_prev = np.zeros(graph.size)
        assert buf.flags.c_contiguous and rec.flags.c_contiguous and rec.dtype == np.float64
        plan.n_units, plan.units = len(units), ct.addressof(c_units)
        plan.n_visits = len(visits)
        plan.visit_unit = _arr([index[p[0].name] for p, _ in visits], np.int32, keep)
        plan.visit_sets = _arr([bool(s) for _, s in visits], np.uint8, keep)
        plan.n_held = len(held)
        plan.held = _arr([index[p[0].name] for p in held], np.int32, keep)
        plan.n_step = len(step_order)
        plan.step_order = _arr([index[p[0].name] for p in step_order], np.int32, keep)
        plan.jacobi = int(jacobi)
        plan.n_faults, plan.faults = len(faults), ct.addressof(c_faults)
        plan.size = graph.size
        plan.buf, plan.b_k, plan.b_prev = buf.ctypes.data, b_k.ctypes.data, b_prev.ctypes.data
        plan.n_rec = len(names)
        plan.rec_idx = _arr(rec_idx, np.int64, keep)
        plan.rec = rec.ctypes.data
        plan.t0, plan.h, plan.n_steps = t0, h, n_steps
        plan.k, plan.done = 0, 0
        chunk = max(1, n_steps // 200)
        while True:
            status = lib.decosim_run(ct.byref(plan), (k // chunk + 1) * chunk)
            k = plan.k
            t = t0 + k * h
            if status != 0:
                raise _fmi_error(units[plan.err_unit], plan.err_code, plan.err_status, t)
            if plan.done:
                break
            if progress is not None:
                progress(k, n_steps)
    except (Exception, KeyboardInterrupt) as exc:  # keep what was computed, whatever failed
        _sync(units, c_units, t0, h, plan.k)
        partial = RunResult.truncated(
            rec, names, case.name, t0, h, k, f"failed at t = {t:.6g} s (step {k}): {exc}"
        )
        raise SimulationError(f"case {case.name!r}: {partial.message}", partial) from exc
    _sync(units, c_units, t0, h, n_steps)
    if progress is not None:
        progress(n_steps, n_steps)
    return RunResult(
        time=t0 + np.arange(n_steps + 1) * h,
        values=rec,
        names=tuple(names),
        case=case.name,
        completed=True,
    )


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
