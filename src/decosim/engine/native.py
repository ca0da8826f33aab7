"""The native executor: :mod:`decosim.engine.python`'s loop in compiled C.

:func:`unsupported` says whether a :class:`~decosim.engine.plan.RunPlan` can run
natively (``None``) or names the first unit or fault that prevents it;
:func:`run` lays the plan's named fields (unit slices, sources, factors,
interpolation flags, visits, step order, faults, record index) out as C
structs, initialises the units exactly as the Python executor does, and calls
the kernel once per record block (about 0.5 % of the run), so the recorder,
the progress hook, ``stop_requested`` and Ctrl-C are served at the same
points as in Python. The kernel makes the same FMI calls in the same order
with the same values as the Python loop, the same floating-point operations
for gathers and slopes, and the same non-finite checks (after every
``get_outputs``), so both engines give identical results and errors.

Units are known only through their public descriptors
(:mod:`decosim.engine.protocol`): this module names no unit class and reads no
private attribute. Controllers and observers are
:class:`~decosim.symbolic.SymbolicLaw` s (``NativeLaw``): the kernel calls the
C that CasADi generates from the law's own output/update Functions
(:func:`law_library`) through function pointers, on the unit's own state and
input buffers, at the points where the Python executor calls ``get_outputs``
and ``do_step``: no controller semantics is written in C by hand (the
chapter-3 ISMC runs as :func:`~decosim.controllers.laws.ismc_law`, bit for bit
equal to :class:`~decosim.controllers.ismc.IsmcController` for one input).
Nothing is allocated per step and no Python runs inside a record block.

Random faults (noise, jitter, packet loss) draw their values per block from
the manipulator's random stream, and fault windows are evaluated in C from the same ``t0 + k*h``, so
nothing of size ``n_steps`` is allocated: memory does not grow with the run.

The kernel (``kernel.c``) and each law's generated C are compiled on first use
with ``$CC`` (default ``gcc``) ``-O2 -shared -fPIC -std=c99 -ffp-contract=off``
into ``<decosim cache>/engine/kernel-<hash>.so`` and ``law-<hash>.so`` (the hash
of the source, compiler and flags; atomic rename under a file lock). A law's
gains are parameters of its C, so every design of one law structure shares one
build.
"""

from __future__ import annotations

import contextlib
import ctypes as ct
import hashlib
import os
import shlex
import subprocess
import tempfile
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from decosim import heartbeat
from decosim._filelock import locked
from decosim.engine import adaptive
from decosim.engine.kit import (
    BlockWriter,
    Interrupted,
    ProgressHook,
    StopHook,
    cause,
    diverged,
    end_early,
    fail,
    gathers_per_point,
    prepare_units,
    report_steps,
)
from decosim.engine.plan import RunPlan, UnitPlan
from decosim.engine.protocol import NativeFmu, NativeLaw, NativeTable, NativeTiming, NativeTypedPorts
from decosim.engine.registry import ModuleExecutor
from decosim.errors import ConfigError, FmuError, RunEnded, SimulationError
from decosim.faults import FAULT_KINDS, c_defines, lag_steps, point_values
from decosim.system import FaultSpec

if TYPE_CHECKING:
    from decosim.recording import Recorder

__all__ = [
    "EXECUTOR",
    "LawLibrary",
    "compile_c",
    "kernel_path",
    "law_library",
    "run",
    "unsupported",
]

Descriptor = NativeFmu | NativeTable | NativeLaw

_KIND_FMU, _KIND_RECORD, _KIND_LAW = 0, 1, 2
_ERR_FUNCS = heartbeat.CALLS  # the kernel returns the same FMI call codes the heartbeat shows
_ERR_NONFINITE, _ERR_LAW = 5, 6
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
        ("n_xc", _i32),
        ("pos", _p),
        ("x", _p),
        ("xc", _p),
        ("xn", _p),
        ("lp", _p),
        ("out_fn", _p),
        ("upd_fn", _p),
        ("arg", _p),
        ("res", _p),
        ("iw", _p),
        ("w", _p),
        ("ut", _f64),
        ("dirty", _i32),
        ("typed", _i32),
        ("in_nr", _i32),
        ("in_ni", _i32),
        ("in_nb", _i32),
        ("out_nr", _i32),
        ("out_ni", _i32),
        ("out_nb", _i32),
        ("in_pr", _p),
        ("in_pi", _p),
        ("in_pb", _p),
        ("out_pr", _p),
        ("out_pi", _p),
        ("out_pb", _p),
        ("in_vri", _p),
        ("in_vrb", _p),
        ("out_vri", _p),
        ("out_vrb", _p),
        ("set_int", _p),
        ("get_int", _p),
        ("set_bool", _p),
        ("get_bool", _p),
        ("rs", _p),
        ("is_", _p),
        ("bs", _p),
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
        ("low", _f64),
        ("high", _f64),
        ("a", _f64),
        ("hold", _i32),
        ("memory", _i32),
        ("lag", _i64),
        ("ring_n", _i64),
        ("per", _i64),
        ("cur_k", _i64),
        ("j", _i64),
        ("first", _i32),
        ("ring", _p),
        ("cur", _p),
        ("prev", _p),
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
        ("hb", _p),
    ]


# --------------------------------------------------------------------------- compiling
def _cache() -> Path:
    from decosim.fmus.build import cache_dir

    d = cache_dir().parent / "engine"
    d.mkdir(parents=True, exist_ok=True)
    return d


def _compile_cached(stem: str, source: Path, digest: Any, extra: Sequence[str] = ()) -> Path:
    """``<cache>/engine/<stem>-<hash>.so`` from ``source``, built once (atomic rename under a lock).

    ``digest`` is a :mod:`hashlib` object already fed with everything but the
    compiler and flags, which are added here.

    Raises
    ------
    RuntimeError
        If the compiler cannot be run or fails (with the tail of its output).
    """
    cc = os.environ.get("CC", "gcc")
    digest.update(" ".join((cc, *_CFLAGS, *extra)).encode())
    cache = _cache()
    target = cache / f"{stem}-{digest.hexdigest()[:16]}.so"
    if target.is_file():
        return target
    with locked(cache / f".{stem}.lock"):
        if target.is_file():
            return target  # another process built it while we waited
        fd, tmp = tempfile.mkstemp(prefix=f".{stem}-", suffix=".so.part", dir=cache)
        os.close(fd)
        try:
            compile_c(source, tmp, extra)
            os.replace(tmp, target)
        finally:
            with contextlib.suppress(OSError):
                os.unlink(tmp)
    return target


def compile_c(source: Path | str, output: Path | str, extra: Sequence[str] = ()) -> None:
    """Compile the C file ``source`` into the shared object ``output``, as the engine's own C is.

    ``$CC`` (default ``gcc``) with ``-O2 -shared -fPIC -std=c99 -ffp-contract=off``
    (no fused multiply-add, so generated C computes what its Python definition does).

    Raises
    ------
    RuntimeError
        If the compiler cannot be run or fails (with the tail of its output).
    """
    cc = os.environ.get("CC", "gcc")
    cmd = [*shlex.split(cc), *_CFLAGS, *extra, str(source), "-o", str(output), "-lm"]
    try:
        proc = subprocess.run(cmd, capture_output=True, text=True, check=False)
    except OSError as exc:
        raise RuntimeError(f"cannot run the C compiler {cc!r}: {exc}") from exc
    if proc.returncode != 0:
        tail = "\n".join((proc.stderr or proc.stdout).strip().splitlines()[-20:])
        raise RuntimeError(f"the C compiler {cc!r} failed on {source} (exit {proc.returncode}):\n{tail}")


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
    from decosim.fmus.build import fmi_headers

    src = Path(__file__).with_name("kernel.c")
    inc = fmi_headers()
    digest = hashlib.sha256()
    digest.update(src.read_bytes())
    for name in ("fmi2FunctionTypes.h", "fmi2TypesPlatform.h"):
        digest.update((inc / name).read_bytes())
    return _compile_cached("kernel", src, digest, (f"-I{inc}", *c_defines()))


def _kernel() -> ct.CDLL | None:
    """The loaded kernel, or None (reason in ``_LIB_ERROR``)."""
    global _LIB, _LIB_ERROR
    if _LIB is None and _LIB_ERROR is None:
        try:
            lib = ct.CDLL(str(kernel_path()))
            lib.decosim_run.argtypes = [ct.POINTER(_Plan), _i64]
            lib.decosim_run.restype = ct.c_int
            lib.decosim_resolve.argtypes = [ct.POINTER(_Plan), _i64]
            lib.decosim_resolve.restype = ct.c_int
            lib.decosim_advance.argtypes = [ct.POINTER(_Plan), _i64, _i64, _i64]
            lib.decosim_advance.restype = ct.c_int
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


# --------------------------------------------------------------------------- symbolic laws
_LAW_PREFIX = "decosim_law"


@dataclass(frozen=True)
class LawLibrary:
    """A law's generated C, compiled and loaded: what the kernel calls.

    Attributes
    ----------
    path : Path
        The shared object (``<cache>/engine/law-<hash>.so``, the hash of the
        generated source, compiler and flags: one build per law structure,
        whatever its gains, which are parameters).
    output, update : int
        Addresses of ``decosim_law_output`` and ``decosim_law_update``.
    names : tuple of str
        The two functions' symbol names (output, update) in the shared object.
    sz_arg, sz_res, sz_iw, sz_w : int
        Work-vector lengths that serve both functions.
    """

    path: Path
    output: int
    update: int
    sz_arg: int
    sz_res: int
    sz_iw: int
    sz_w: int
    names: tuple[str, str] = ("", "")
    handle: Any = None


_LAWS: dict[int, tuple[Any, LawLibrary]] = {}  # id(law) -> (law kept alive, its library)
_LOADED: dict[Path, LawLibrary] = {}


def law_library(law: Any) -> LawLibrary:
    """Generate, compile (cached on disk by content, file-locked) and load ``law``'s C.

    Raises
    ------
    RuntimeError
        If the compiler fails.
    """
    hit = _LAWS.get(id(law))
    if hit is not None and hit[0] is law:
        return hit[1]
    text = law.c_source(_LAW_PREFIX).encode()
    digest = hashlib.sha256(text)
    cache = _cache()
    src = cache / f"law-{digest.hexdigest()[:16]}.c"  # before _compile_cached feeds it the flags
    if not src.is_file():
        fd, tmp = tempfile.mkstemp(prefix=".law-", suffix=".c.part", dir=cache)
        with os.fdopen(fd, "wb") as fh:
            fh.write(text)
        os.replace(tmp, src)
    path = _compile_cached("law", src, digest)
    lib = _LOADED.get(path)
    if lib is None:
        dll = ct.CDLL(str(path))
        sizes = []
        for name in law.c_functions(_LAW_PREFIX):
            work = getattr(dll, f"{name}_work")
            work.restype = ct.c_int
            sz = [ct.c_longlong() for _ in range(4)]
            if work(*[ct.byref(v) for v in sz]) != 0:
                raise RuntimeError(f"{path}: {name}_work failed")
            sizes.append([int(v.value) for v in sz])
        out_name, upd_name = law.c_functions(_LAW_PREFIX)
        (a_o, r_o, i_o, w_o), (a_u, r_u, i_u, w_u) = sizes
        lib = LawLibrary(
            path=path,
            output=_fn(dll, out_name),
            update=_fn(dll, upd_name),
            sz_arg=max(5, a_o, a_u),  # at least the 4 / 5 arguments the kernel sets
            sz_res=max(1, r_o, r_u),
            sz_iw=max(1, i_o, i_u),
            sz_w=max(1, w_o, w_u),
            names=(out_name, upd_name),
            handle=dll,
        )
        _LOADED[path] = lib
    if len(_LAWS) > 1024:  # campaigns build many laws: forget the oldest
        _LAWS.clear()
    _LAWS[id(law)] = (law, lib)
    return lib


# --------------------------------------------------------------------------- support
def _timing(plan: RunPlan) -> NativeTiming:
    return NativeTiming(plan.t0, plan.stop, plan.step, plan.n_steps)


def _descriptor(u: Any, timing: NativeTiming) -> Descriptor | str:
    """The unit's descriptor, or why it has none (protocol of :mod:`decosim.engine.protocol`)."""
    get = getattr(u, "native_descriptor", None)
    if get is None:
        return f"unit {u.name!r} ({type(u).__name__}) has no native implementation (no native_descriptor)"
    d = get(timing)
    if isinstance(d, str):
        return f"unit {u.name!r}: {d}"
    if not isinstance(d, (NativeFmu, NativeTable, NativeLaw)):
        return f"unit {u.name!r}: native_descriptor returned {type(d).__name__}, not a native descriptor"
    return d


def unsupported(plan: RunPlan) -> str | None:
    """``None`` if ``plan`` can run natively, else why not (the first unit or fault in the way).

    Compiles (or finds in the cache) the C of every symbolic law of the plan.
    """
    timing = _timing(plan)
    for up in plan.units:
        d = _descriptor(up.unit, timing)
        if isinstance(d, str):
            return d
        if isinstance(d, NativeLaw):
            try:
                law_library(d.law)
            except (OSError, RuntimeError) as exc:
                return f"unit {up.name!r}: the generated C of law {d.law.name!r} does not build: {exc}"
    for f in plan.faults:
        if f.spec.kind not in FAULT_KINDS:
            return f"{f.spec.where}: fault on {f.spec.target} ({f.spec.kind}) has no native implementation"
        if plan.auto is not None and FAULT_KINDS[f.spec.kind].random:
            return (
                f"{f.spec.where}: a {f.spec.kind} fault draws per fixed step; step = 'auto' runs it in Python"
            )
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


def _own(a: np.ndarray, n: int, what: str) -> int:
    """Pointer to a unit's own buffer, which the kernel writes in place."""
    if not (isinstance(a, np.ndarray) and a.dtype == np.float64 and a.flags.c_contiguous and a.size == n):
        raise ConfigError(f"native descriptor: {what} must be a contiguous float64 array of {n} entries")
    if not a.flags.writeable:
        raise ConfigError(f"native descriptor: {what} is read-only")
    return a.ctypes.data


def _fn(dll: ct.CDLL, name: str) -> int:
    return ct.cast(getattr(dll, name), ct.c_void_p).value  # type: ignore[return-value]


def _unit_struct(cu: _Unit, up: UnitPlan, plan: RunPlan, d: Descriptor, keep: list) -> None:
    """Fill one kernel unit from its plan (buffer layout, interpolation) and its descriptor."""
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
    if isinstance(d, NativeFmu):
        if not d.component:
            raise FmuError(f"unit {up.name!r}: the FMU is not instantiated")
        cu.kind = _KIND_FMU
        cu.comp = d.component
        cu.set_real, cu.get_real, cu.do_step = d.set_real, d.get_real, d.do_step
        cu.set_der = d.set_real_input_derivatives
        keep.extend((d.input_vr, d.output_vr, d.derivative_order))
        cu.in_vr = ct.addressof(d.input_vr)
        cu.out_vr = ct.addressof(d.output_vr)
        cu.der_order = ct.addressof(d.derivative_order)
        if d.typed is not None:
            _typed_struct(cu, d.typed, keep)
    elif isinstance(d, NativeTable):
        if cu.out_n != 1 or len(d.values) < plan.n_steps + 1:
            raise ConfigError(f"unit {up.name!r}: a native table has one output and n_steps + 1 values")
        cu.kind = _KIND_RECORD
        cu.table = _arr(d.values[: plan.n_steps + 1], np.float64, keep)
        cu.rec_k = 0
    else:
        law = d.law
        lib = law_library(law)
        if cu.out_n != len(law.outputs):
            raise ConfigError(
                f"unit {up.name!r}: {cu.out_n} outputs for law {law.name!r} with {len(law.outputs)}"
            )
        index = {n: i for i, n in enumerate(law.inputs)}
        cu.kind = _KIND_LAW
        cu.n_xc = len(law.states)
        cu.pos = _arr([index[n] for n in up.bound], np.int64, keep)
        cu.x = _own(d.inputs, len(law.inputs), f"unit {up.name!r}: inputs")
        cu.xc = _own(d.state, len(law.states), f"unit {up.name!r}: state")
        keep.extend((d.inputs, d.state))
        cu.xn = _arr(np.zeros(cu.n_xc), np.float64, keep)
        cu.lp = _arr(law.p, np.float64, keep)
        cu.out_fn, cu.upd_fn = lib.output, lib.update
        arg = (ct.c_void_p * lib.sz_arg)()
        res = (ct.c_void_p * lib.sz_res)()
        keep.extend((arg, res, lib))
        cu.arg, cu.res = ct.addressof(arg), ct.addressof(res)
        cu.iw = _arr(np.zeros(lib.sz_iw), np.int64, keep)
        cu.w = _arr(np.zeros(lib.sz_w), np.float64, keep)
        cu.ut = plan.t0
        cu.dirty = 1


def _typed_struct(cu: _Unit, t: NativeTypedPorts, keep: list) -> None:
    """The Integer/Boolean layout of an FMU unit (one Get/Set call per type)."""
    cu.typed = 1
    pos = (t.input_real, t.input_integer, t.input_boolean, t.output_real, t.output_integer, t.output_boolean)
    cu.in_nr, cu.in_ni, cu.in_nb, cu.out_nr, cu.out_ni, cu.out_nb = (len(a) for a in pos)
    cu.in_pr, cu.in_pi, cu.in_pb, cu.out_pr, cu.out_pi, cu.out_pb = (_arr(a, np.int32, keep) for a in pos)
    vrs = (t.input_integer_vr, t.input_boolean_vr, t.output_integer_vr, t.output_boolean_vr)
    keep.extend(vrs)
    cu.in_vri, cu.in_vrb, cu.out_vri, cu.out_vrb = (ct.addressof(a) for a in vrs)
    cu.set_int, cu.get_int = t.set_integer, t.get_integer
    cu.set_bool, cu.get_bool = t.set_boolean, t.get_boolean
    cu.rs = _arr(np.zeros(max(1, cu.in_nr, cu.out_nr)), np.float64, keep)
    cu.is_ = _arr(np.zeros(max(1, cu.in_ni, cu.out_ni)), np.int32, keep)  # fmi2Integer: int
    cu.bs = _arr(np.zeros(max(1, cu.in_nb, cu.out_nb)), np.int32, keep)  # fmi2Boolean: int


#: A noise fault's random stream: (index into the plan's faults, generator, spec).
_Noise = tuple[int, np.random.Generator, FaultSpec]


def _fault_structs(plan: RunPlan, c_faults: Any, keep: list) -> list[_Noise]:
    """Fill the kernel's faults; the random faults' streams (one draw per active point, drawn per block)."""
    rngs: list[_Noise] = []
    for i, f in enumerate(plan.faults):
        s = f.spec
        fk = FAULT_KINDS[s.kind]  # the kind's code and the fields it reads (decosim.faults)
        cf = c_faults[i]
        cf.kind = fk.code
        cf.slot = f.slot
        cf.K = float(s.K) if "K" in fk.params else 0.0
        cf.start, cf.stop = float(s.start), float(s.stop)
        if fk.name == "saturate":
            cf.low, cf.high = float(s.low), float(s.high)
        cf.a = float(s.offset) if fk.name == "bias" else (float(s.rate) if fk.name == "drift" else 0.0)
        cf.hold = int(bool(s.hold)) if "hold" in fk.params else 0
        cf.memory = int(fk.memory)
        lo, hi = lag_steps(s, plan.step)
        per = gathers_per_point(plan, f.unit) if fk.memory else 1
        cf.lag, cf.ring_n, cf.per, cf.cur_k, cf.j, cf.first = lo, hi + 1, per, -1, 0, 1
        cf.ring = _arr(np.zeros((hi + 1) * per), np.float64, keep)
        cf.cur, cf.prev = _arr(np.zeros(per), np.float64, keep), _arr(np.zeros(per), np.float64, keep)
        if fk.random:
            rngs.append((i, np.random.default_rng(s.seed), s))
    return rngs


def _plan_struct(
    cplan: _Plan,
    plan: RunPlan,
    c_units: Any,
    c_faults: Any,
    bufs: Sequence[np.ndarray],
    block: np.ndarray,
    keep: list,
) -> None:
    """Fill the kernel's plan: visits, orders, buffers ``(buf, b_k, b_prev)``, record block, grid."""
    assert block.flags.c_contiguous and block.dtype == np.float64
    buf, b_k, b_prev = bufs
    cplan.n_units, cplan.units = len(plan.units), ct.addressof(c_units)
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
    cplan.rec_every = plan.record.every
    cplan.t0, cplan.h, cplan.n_steps = plan.t0, plan.step, plan.n_steps
    cplan.k, cplan.done = 0, 0
    cplan.hb = ct.addressof(heartbeat.beat())  # the supervisor's, or a private one


def _draw_noise(
    plan: RunPlan, rngs: Sequence[_Noise], c_faults: Any, k_start: int, k_stop: int, keep: list
) -> None:
    """The draws of points ``k_start … k_stop - 1`` (0 outside the window), as the manipulator draws them."""
    t0, h = plan.t0, plan.step
    for i, rng, s in rngs:
        ks = t0 + np.arange(k_start, k_stop) * h
        active = (s.start <= ks + 1e-12) & (ks < s.stop - 1e-12)
        noise = np.zeros(k_stop - k_start)
        n = int(active.sum())
        if s.kind == "noise":
            noise[active] = rng.uniform(s.low, s.high, size=n)
        else:
            noise[active] = point_values(s, rng, n, h)
        c_faults[i].noise = _arr(noise, np.float64, keep)
        c_faults[i].noise_k0 = k_start


def _blocks(
    lib: Any,
    cplan: _Plan,
    plan: RunPlan,
    c_faults: Any,
    rngs: Sequence[_Noise],
    buf: np.ndarray,
    writer: BlockWriter,
    progress: ProgressHook | None,
    stop_requested: StopHook | None,
) -> None:
    """Call the kernel once per record block, serving the recorder and the hooks in between."""
    E, R, n_rows, n_steps = plan.record.every, plan.record.block_rows, plan.record.n_rows, plan.n_steps
    row0 = 0
    noise_keep: list = []
    while True:
        last_row = min(row0 + R, n_rows) - 1
        k_stop = last_row * E + 1  # the call records rows row0 ... last_row
        noise_keep.clear()
        _draw_noise(plan, rngs, c_faults, int(cplan.k), k_stop, noise_keep)
        cplan.rec_n = 0
        status = lib.decosim_run(ct.byref(cplan), k_stop)
        writer.filled = int(cplan.rec_n)
        if status != 0:
            if cplan.err_code == _ERR_NONFINITE:
                slot = int(cplan.err_slot)
                raise diverged(plan, slot, buf[slot], int(cplan.err_step))
            t = plan.t0 + int(cplan.k) * plan.step
            raise _fmi_error(plan.units[cplan.err_unit].unit, cplan.err_code, cplan.err_status, t, plan.step)
        if cplan.done:
            return
        writer.flush()
        row0 = last_row + 1
        if progress is not None:
            progress(k_stop - 1, n_steps)
        if stop_requested is not None and stop_requested():
            raise Interrupted()


def _auto(
    lib: Any,
    cplan: _Plan,
    plan: RunPlan,
    buf: np.ndarray,
    writer: BlockWriter,
    progress: ProgressHook | None,
    stop_requested: StopHook | None,
) -> adaptive.AutoStats:
    """Error-controlled steps: :func:`decosim.engine.adaptive.march` over one kernel call per point."""
    assert plan.auto is not None
    ref = ct.byref(cplan)
    rec_idx = plan.record.index
    rec_ok = rec_idx >= 0
    tick, t0, n_steps = plan.step, plan.t0, plan.n_steps

    def check(status: int) -> None:
        if status != 0:
            if cplan.err_code == _ERR_NONFINITE:
                slot = int(cplan.err_slot)
                raise diverged(plan, slot, buf[slot], int(cplan.err_step))
            t = t0 + int(cplan.k) * tick
            raise _fmi_error(plan.units[cplan.err_unit].unit, cplan.err_code, cplan.err_status, t, tick)

    def record(m: int) -> None:
        row = writer.block[writer.filled]
        row[rec_ok] = buf[rec_idx[rec_ok]]
        writer.times[writer.filled] = t0 + m * tick  # type: ignore[index]
        writer.filled += 1

    def boundary(m: int) -> None:
        if writer.filled == plan.record.block_rows and m < n_steps:
            writer.flush()
            if progress is not None:
                progress(m, n_steps)
            if stop_requested is not None and stop_requested():
                raise Interrupted()

    return adaptive.march(
        plan.auto,
        tick,
        n_steps,
        buf,
        lambda m: check(lib.decosim_resolve(ref, m)),
        lambda m, n, n_prev: check(lib.decosim_advance(ref, m, n, n_prev)),
        record,
        boundary,
    )


def run(
    *,
    plan: RunPlan,
    recorder: Recorder,
    progress: ProgressHook | None = None,
    stop_requested: StopHook | None = None,
) -> RunEnded | None:
    """Run ``plan`` natively: the Python executor's contract, rows, errors and calls.

    Returns, like :func:`decosim.engine.python.run`, the
    :class:`~decosim.errors.RunEnded` of a unit that ended the run early
    (an FMU's ``fmi2DoStep`` returning ``fmi2Discard`` with ``fmi2Terminated``).

    The kernel runs one record block per call (``block_rows * every`` steps) and
    writes the block's rows into the writer's block buffer; Python hands the
    block to the recorder, reports progress and asks ``stop_requested`` between
    calls, exactly where the Python executor does.
    """
    lib = _kernel()
    assert lib is not None
    keep: list = []
    cplan = _Plan()
    c_units = (_Unit * max(1, len(plan.units)))()
    c_faults = (_Fault * max(1, len(plan.faults)))()
    writer = BlockWriter(plan, recorder)
    descs: list[Descriptor] = []
    try:
        prepare_units(plan)
        rngs = _fault_structs(plan, c_faults, keep)
        timing = _timing(plan)
        for i, up in enumerate(plan.units):
            d = _descriptor(up.unit, timing)
            if isinstance(d, str):  # it could run natively before it was initialised
                raise ConfigError(f"engine 'native': {d}")
            descs.append(d)
            _unit_struct(c_units[i], up, plan, d, keep)
        bufs = (np.zeros(plan.size), np.zeros(plan.size), np.zeros(plan.size))
        _plan_struct(cplan, plan, c_units, c_faults, bufs, writer.block, keep)
        if plan.auto is not None:
            stats = _auto(lib, cplan, plan, bufs[0], writer, progress, stop_requested)
            report_steps(recorder, stats.as_dict())
        else:
            _blocks(lib, cplan, plan, c_faults, rngs, bufs[0], writer, progress, stop_requested)
    except RunEnded as exc:  # a unit ended the run: not a failure, the rows up to t_k stand
        _sync(descs, c_units)
        return end_early(plan, writer, exc, int(cplan.k))
    except (Exception, KeyboardInterrupt) as exc:  # keep what was computed, whatever failed
        _sync(descs, c_units)
        k = int(cplan.k)
        raise fail(plan, writer, exc, k, plan.t0 + k * plan.step) from cause(exc)
    _sync(descs, c_units)
    writer.flush()
    recorder.end(True, "")
    if progress is not None:
        progress(plan.n_steps, plan.n_steps)
    return None


def _fmi_error(u: Any, code: int, status: int, t: float, h: float) -> FmuError | SimulationError | RunEnded:
    """The error the Python engine would raise for this failed call (a RunEnded for a discarded step)."""
    from fmpy.fmi1 import FMICallException

    if code == _ERR_LAW:
        return SimulationError(f"unit {u.name!r}: the generated C of its law failed at t = {t:.6g} s")
    refused = getattr(u, "step_refused", None)
    if code == 3 and refused is not None:  # the unit says what its doStep status means
        return refused(t, h, status)
    inner = FMICallException(function=_ERR_FUNCS.get(code, "?"), status=status)
    return FmuError(f"{u.where}: {inner}")


def _sync(descs: Sequence[Descriptor], c_units: Any) -> None:
    """Hand every table and law back to its unit (its ``finish``), as the Python engine leaves it."""
    for d, cu in zip(descs, c_units, strict=False):
        if isinstance(d, NativeTable):
            d.finish(int(cu.rec_k))
        elif isinstance(d, NativeLaw):
            d.finish(float(cu.ut))


#: The registry's entry for ``engine="native"``.
EXECUTOR = ModuleExecutor("native", __name__)
