"""decosim against the physical limit: a bare C host stepping the same FMU binaries.

``bench/bare_host.c`` is compiled with gcc into a temporary folder (FMI
headers from :func:`decosim.fmus.build.fmi_headers`). For every system the
bench builds decosim's own :class:`~decosim.engine.plan.RunPlan` of the case
(``Master.plan``, not timed) and writes what the host needs into a plan file:
the extracted FMU binaries, the start values, the value references of the
connected inputs and of the outputs, the resolution visits, the held and
refreshed units and the step order (Gauss-Seidel or Jacobi, as the plan has
them), the input slopes of interpolating FMUs and the record's values on the
grid. The host dlopens every binary, instantiates and initialises it, then
times only its loop of ``fmi2SetReal`` / ``fmi2SetRealInputDerivatives`` /
``fmi2DoStep`` / ``fmi2GetReal`` calls.

Systems:

- ``two-fmu``: an undamped oscillator FMU whose position drives a first-order
  filter FMU with direct feedthrough (both written here as Modelica and built
  with :func:`decosim.fmus.build.build_fmu`);
- ``building-N``: ``decosim new building --floors N``, its ``passive`` case
  (N Floor FMUs and the El Centro record, controllers disabled) and its
  ``semi-active`` case (an ISMC controller on every floor: N symbolic laws
  more, which the host runs through the same generated C as decosim's kernel).

Before timing, the host's last output values are compared with those of
decosim's native engine on the same plan (the ``max diff`` column: 0 when the
host makes the same calls with the same values). Each repetition then runs,
per system and in alternating order, the bare host and
``decosim run FILE --case C --engine native --no-figures --no-progress``
(default recording, supervision on) for a short and a long stop (decosim:
the best of ``--inner`` runs of each length). The
**marginal cost per step** is (long - short) / (steps difference): the
process start-up, FMU loading, designs and the run folder cancel, what is
left is the per-step cost of the loop, the recorder and the per-step share of
the metrics. Beside it, the **cases' marginal cost**: the same difference of the
cases' own seconds in the run's ``run.json`` (the supervised child stepping, the
run's process receiving and writing the records), the loop without the metrics.
It is reported per communication step and per FMU step, with
the paired ratio decosim / bare (median over the repetitions of the ratio
within one repetition, min-max beside it), by the wall clock and by CPU time
(user + system of the process and its children; steadier when other jobs
share the cores). The start-up of ``decosim run`` scatters by about 0.1-0.6 s
from run to run, hence the long default runs. The runs use a private
``DECOSIM_CACHE`` (FMUs, native kernel, designs), filled by one warm-up run
per system, so other jobs sharing a cache cannot evict or rewrite its entries
between the short and the long run.

Usage::

    python bench/bench_limit.py --repeat 3
    python bench/bench_limit.py --floors 10 100 1000 --clock cpu --markdown limit.md
"""

from __future__ import annotations

import argparse
import datetime as dt
import json
import os
import platform
import resource
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np
from fmpy import extract

from decosim.assembly import assemble
from decosim.engine.native import law_library
from decosim.engine.plan import RunPlan
from decosim.engine.protocol import NativeLaw, NativeTiming
from decosim.fmu_unit import FmuUnit
from decosim.fmus.build import build_fmu, fmi_headers
from decosim.master import Master
from decosim.records import RecordUnit
from decosim.system import CaseSpec, load_system

HERE = Path(__file__).resolve().parent
#: wall and CPU time of the whole process; "loop": the cases' own seconds in run.json (decosim)
CLOCKS = ("wall", "cpu", "loop")

OSC_MO = """model Osc "Undamped oscillator"
  parameter Real w = 6.0 "Angular frequency";
  output Real x(start = 1.0, fixed = true) "Position";
  output Real v(start = 0.0, fixed = true) "Velocity";
equation
  der(x) = v;
  der(v) = -w * w * x;
end Osc;
"""

LEAD_MO = """model Lead "First-order filter with direct feedthrough"
  parameter Real a = 2.0 "Pole";
  input Real u "Input";
  output Real z(start = 0.0, fixed = true) "State";
  output Real y "Output";
equation
  der(z) = -a * z + u;
  y = z + u;
end Lead;
"""

TWO_FMU_TOML = """name = "two-fmu"

[simulation]
step = 0.001
stop = {stop}

[[components]]
name = "osc"
type = "fmu"
fmu = "Osc.fmu"

[[components]]
name = "lead"
type = "fmu"
fmu = "Lead.fmu"

[[connections]]
from = "osc.x"
to = "lead.u"
"""


def machine() -> str:
    """CPU model (from /proc/cpuinfo) and the number of cores."""
    model = platform.processor() or "unknown CPU"
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                model = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    return f"{model}, {os.cpu_count()} cores, {platform.system()} {platform.release()}"


def compile_host(tmp: Path) -> Path:
    """``bare_host.c`` compiled with gcc -O2 into ``tmp``."""
    exe = tmp / "bare_host"
    cc = os.environ.get("CC", "gcc")
    cmd = [cc, "-O2", "-std=c99", f"-I{fmi_headers()}", str(HERE / "bare_host.c"), "-o", str(exe), "-ldl"]
    subprocess.run(cmd, check=True)
    return exe


def two_fmu_system(tmp: Path, stop: float) -> Path:
    """The oscillator-into-filter system file, its two FMUs built beside it."""
    folder = tmp / "two-fmu"
    folder.mkdir()
    for name, text in (("Osc", OSC_MO), ("Lead", LEAD_MO)):
        mo = folder / f"{name}.mo"
        mo.write_text(text)
        build_fmu(mo, folder)
    path = folder / "two-fmu.toml"
    path.write_text(TWO_FMU_TOML.format(stop=stop))
    return path


def building_system(tmp: Path, floors: int, stop: float) -> Path:
    """``decosim new building --floors N`` written into ``tmp``."""
    path = tmp / f"building-{floors}.toml"
    cmd = [*decosim_cmd(), "new", "building", "--floors", str(floors)]
    subprocess.run([*cmd, "--stop", str(stop), "-o", str(path)], check=True, capture_output=True)
    return path


def decosim_cmd() -> list[str]:
    """The ``decosim`` console script (or this Python running its CLI)."""
    exe = shutil.which("decosim")
    return (
        [exe] if exe else [sys.executable, "-c", "import sys; from decosim.cli import main; sys.exit(main())"]
    )


def _fmu_lines(p: Any, plan: RunPlan, tmp: Path, extracted: dict[Path, Path]) -> list[str]:
    """The plan-file lines of one FMU unit (see bare_host.c).

    Each FMU file is extracted once (``extracted``), so its instances share one
    loaded binary, as they do in decosim.
    """
    u = p.unit
    md = u.model_description
    var = {v.name: v for v in md.modelVariables}
    mid = md.coSimulation.modelIdentifier
    key = Path(u.path).resolve()
    if key not in extracted:
        extracted[key] = Path(extract(str(u.path), unzipdir=str(tmp / f"fmu-{len(extracted)}")))
    where = extracted[key]
    lines = [
        str(where / "binaries" / "linux64" / f"{mid}.so"),
        md.guid,
        (where / "resources").as_uri(),
        mid,
    ]
    params = plan.parameters.get(p.name, {})
    lines.append(str(len(params)))
    types = {"Real": 0, "Integer": 1, "Boolean": 2}
    for key, value in params.items():
        v = var[u.fmu_name(key)]
        if v.type not in types:
            raise SystemExit(f"{p.name}.{key}: {v.type} start values are not supported by the bare host")
        lines.append(f"{types[v.type]} {v.valueReference} {float(value)!r}")
    for name in (*p.bound, *u.outputs):
        if u.port_type(name) != "Real":
            raise SystemExit(f"{p.name}.{name}: the bare host steps Real ports only")
    n_in = len(p.bound)
    fac = p.factor if p.factor is not None else np.ones(n_in)
    ofs = p.offset if p.offset is not None else np.zeros(n_in)
    ip = p.interpolation
    scale = ip.scale if ip is not None else np.zeros(n_in)
    fresh = ip.fresh if ip is not None else np.zeros(n_in, dtype=bool)
    lines.append(str(n_in))
    for j, name in enumerate(p.bound):
        vr = var[u.fmu_name(name)].valueReference
        numbers = (float(fac[j]), float(ofs[j]), float(scale[j]))
        lines.append(f"{vr} {int(p.sources[j])} " + " ".join(map(repr, numbers)) + f" {int(fresh[j])}")
    lines.append(f"{int(ip is not None)} {int(p.feedthrough)}")
    lines.append(str(len(u.outputs)))
    lines += [f"{var[u.fmu_name(o)].valueReference} {p.outputs.start + j}" for j, o in enumerate(u.outputs)]
    return lines


def _law_lines(p: Any, plan: RunPlan) -> list[str]:
    """The plan-file lines of one symbolic law (see bare_host.c): its generated C, as the kernel calls it."""
    p.unit.initialize(plan.t0, plan.stop)
    d = p.unit.native_descriptor(NativeTiming(plan.t0, plan.stop, plan.step, plan.n_steps))
    if not isinstance(d, NativeLaw):
        raise SystemExit(f"{p.name}: the bare host runs FMUs, records and symbolic laws only ({d})")
    law = d.law
    lib = law_library(law)
    out_name, upd_name = lib.names
    n_in = len(p.bound)
    fac = p.factor if p.factor is not None else np.ones(n_in)
    ofs = p.offset if p.offset is not None else np.zeros(n_in)
    index = {n: i for i, n in enumerate(law.inputs)}
    lines = [
        f"2 {lib.path} {out_name} {upd_name} {lib.sz_arg} {lib.sz_res} {lib.sz_iw} {lib.sz_w}",
        f"{len(law.inputs)} {len(law.states)} {len(law.p)} {p.outputs.start} {len(p.unit.outputs)} "
        f"{int(p.continuous)} {int(p.feedthrough)}",
        str(n_in),
    ]
    for j, name in enumerate(p.bound):
        lines.append(f"{int(p.sources[j])} {float(fac[j])!r} {float(ofs[j])!r} {index[name]}")
    for values in (d.inputs, d.state, law.p):
        lines.append(" ".join(repr(float(v)) for v in np.asarray(values, dtype=float).ravel()))
    return lines


def write_plan(plan: RunPlan, tmp: Path, path: Path) -> int:
    """Write the bare host's plan file of ``plan``; returns the number of FMUs."""
    lines = [f"{plan.n_steps + 1} {plan.step!r} {plan.t0!r} {int(plan.jacobi)} {len(plan.units)} {plan.size}"]
    n_fmus = 0
    extracted: dict[Path, Path] = {}
    for p in plan.units:
        if p.faults:
            raise SystemExit(f"{p.name}: the bare host applies no faults (run a case without them)")
        if isinstance(p.unit, FmuUnit):
            if not p.continuous:
                raise SystemExit(f"{p.name}: the bare host steps FMUs with continuous outputs only")
            lines.append("0")
            lines += _fmu_lines(p, plan, tmp / path.stem, extracted)
            n_fmus += 1
        elif isinstance(p.unit, RecordUnit):
            values = p.unit.record.at(plan.t0 + np.arange(plan.n_steps + 1) * plan.step)
            lines.append(f"1 {p.outputs.start} {len(values)}")
            lines.append(" ".join(repr(float(v)) for v in values))
        else:
            lines += _law_lines(p, plan)
    lines.append(f"{len(plan.visits)} " + " ".join(f"{v.unit} {int(v.sets_inputs)}" for v in plan.visits))
    for seq in (plan.held, plan.refresh, plan.step_order):
        lines.append(f"{len(seq)} " + " ".join(map(str, seq)))
    path.write_text("\n".join(lines) + "\n")
    return n_fmus


def prepare(
    system_file: Path, case_name: str, stop: float, tmp: Path
) -> tuple[Path, int, float, dict[int, float]]:
    """Plan ``case_name`` of ``system_file`` to ``stop``, write the host's plan file.

    Returns the plan file, the number of FMUs, the communication step and, to
    check the host against, every output's last value (buffer slot: value)
    from decosim's native engine run in this process.
    """
    system = load_system(system_file)
    cases = [c for c in system.cases if c.name == case_name]
    if case_name and not cases:
        names = ", ".join(c.name for c in system.cases)
        raise SystemExit(f"{system_file}: no case {case_name!r} (cases: {names})")
    case = (cases or [*system.cases[:1], CaseSpec("nominal")])[0]
    asm = assemble(system)
    try:
        master = Master(
            asm.units,
            system.connections,
            system.step,
            system.scheme,
            system.record,
            system.inputs,
            engine="native",
        )
        plan = master.plan(stop, case, system.faults, every=getattr(system, "record_every", 1))
        path = tmp / f"{system_file.stem}-{case.name}.plan"  # one per case: a system has several
        n_fmus = write_plan(plan, tmp, path)
        every = getattr(system, "record_every", 1)
        result = master.run(stop, case, system.faults, every=every)
        expected = {
            p.outputs.start + j: float(np.asarray(result[f"{p.name}.{o}"])[-1])
            for p in plan.units
            for j, o in enumerate(p.unit.outputs)
            if f"{p.name}.{o}" in plan.record.names
        }
    finally:
        for u in asm.units:
            u.terminate()
    return path, n_fmus, system.step, expected


def run_bare(exe: Path, plan_file: Path, steps: int) -> tuple[dict[str, float], np.ndarray]:
    """Wall and CPU time [s] of the bare host's loop of ``steps`` steps, and its last values."""
    out = subprocess.run([str(exe), str(plan_file), str(steps)], check=True, capture_output=True, text=True)
    fields = dict(line.split(maxsplit=1) for line in out.stdout.splitlines())
    times = {"wall": float(fields["loop_s"]), "cpu": float(fields["loop_cpu_s"])}
    times["loop"] = times["wall"]  # the host is its loop
    return times, np.array(fields["values"].split(), dtype=float)


def bare_difference(exe: Path, plan_file: Path, steps: int, expected: dict[int, float]) -> float:
    """Largest |bare - decosim| over the outputs' last values (0: the host steps exactly as decosim)."""
    _, values = run_bare(exe, plan_file, steps)
    return max((abs(values[slot] - v) for slot, v in expected.items()), default=0.0)


def run_decosim(system_file: Path, case: str | None, stop: float, tmp: Path) -> dict[str, float]:
    """Wall time and CPU time (user + system, its children included) [s] of the whole ``decosim run``."""
    out = tmp / "run"
    cmd = [*decosim_cmd(), "run", str(system_file), "--stop", repr(stop), "--engine", "native"]
    cmd += ["--no-figures", "--no-progress", "--out", str(out)]
    if case:
        cmd += ["--case", case]
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    t = time.perf_counter()
    proc = subprocess.run(cmd, capture_output=True, text=True)
    wall = time.perf_counter() - t
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    if proc.returncode != 0:
        raise SystemExit(f"decosim run {system_file.name} failed:\n{proc.stderr[-2000:]}")
    info = json.loads((out / "run.json").read_text())
    shutil.rmtree(out, ignore_errors=True)
    cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    loop = sum(float(c["seconds"]) for c in info["cases"].values())  # the cases alone, as run.json says
    return {"wall": wall, "cpu": cpu, "loop": loop}


def _us(x: float) -> str:
    return f"{x * 1e6:.3g}"


def _ratio(values: list[float]) -> str:
    return f"{statistics.median(values):.1f} ({min(values):.1f}-{max(values):.1f})"


def table(rows: list[dict[str, Any]], header: dict[str, str], clock: str) -> str:
    """The results as markdown: the header line and the table (per-step costs by ``clock``)."""
    other = "cpu" if clock == "wall" else "wall"
    out = [
        f"Date: {header['date']}; machine: {header['machine']}; load average (1, 5, 15 min) before "
        f"{header['load_before']}, after {header['load_after']}; {header['repeat']} repetitions "
        f"(decosim: best of {header['inner']} runs of each length in each); "
        f"clock: {clock}. Marginal cost = (long run - short run) / (steps difference), medians over the "
        "repetitions; bare: the C host's loop, decosim: the whole `decosim run` process, cases: the "
        "cases' own seconds in its run.json (stepping, recording, supervision; wall clock); ratios: median "
        "(min-max) of the paired ratios decosim / bare; max diff: largest difference between the last "
        "output values of the bare host and of decosim's native engine.",
        "",
        "| system | FMUs | steps short / long | bare µs/step | decosim µs/step | bare µs/FMU step "
        f"| decosim µs/FMU step | decosim / bare | same, {other} clock | cases µs/step | cases / bare "
        "| max diff |",
        "| --- | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: |",
    ]
    for r in rows:
        bare, deco = statistics.median(r["bare"][clock]), statistics.median(r["decosim"][clock])
        loop = statistics.median(r["decosim"]["loop"])
        out.append(
            f"| {r['name']} | {r['fmus']} | {r['short']} / {r['long']} | {_us(bare)} | {_us(deco)} "
            f"| {_us(bare / r['fmus'])} | {_us(deco / r['fmus'])} | {_ratio(r['ratio'][clock])} "
            f"| {_ratio(r['ratio'][other])} | {_us(loop)} | {_ratio(r['ratio']['loop'])} | {r['diff']:.2g} |"
        )
    return "\n".join(out) + "\n"


def _load() -> str:
    return ", ".join(f"{x:.2f}" for x in os.getloadavg())


def prepare_rows(
    systems: list[tuple[str, Path, str | None, list[float]]], exe: Path, tmp: Path
) -> list[dict]:
    """Plan every system, check the bare host against decosim, warm decosim's caches up."""
    rows = []
    for label, path, case, (short, long) in systems:
        plan_file, n_fmus, step, expected = prepare(path, case or "", long, tmp)
        n_short, n_long = round(short / step), round(long / step)
        diff = bare_difference(exe, plan_file, n_long, expected)
        run_decosim(path, case, short, tmp)  # warm-up: the native kernel's and the FMUs' caches
        print(
            f"{label}: largest difference of the last outputs, bare host vs decosim: {diff:.3g}", flush=True
        )
        rows.append(
            {"name": label, "fmus": n_fmus, "short": n_short, "long": n_long, "path": path, "diff": diff}
            | {"case": case, "plan": plan_file, "stops": (short, long)}
            | {key: {c: [] for c in CLOCKS} for key in ("bare", "decosim", "ratio")}
        )
    return rows


def measure(rows: list[dict], exe: Path, tmp: Path, repeat: int, inner: int) -> None:
    """``repeat`` repetitions, bare and decosim alternating first; appends to the rows' lists."""
    for rep in range(repeat):
        for r in rows:
            d = r["long"] - r["short"]
            got: dict[str, dict[str, float]] = {}
            for what in ("bare", "decosim") if rep % 2 == 0 else ("decosim", "bare"):
                if what == "bare":
                    t_long, t_short = (
                        run_bare(exe, r["plan"], r["long"])[0],
                        run_bare(exe, r["plan"], r["short"])[0],
                    )
                else:  # the best of `inner` runs of each length: a slow start-up is not a step cost
                    t_long, t_short = (
                        {
                            c: min(
                                t[c]
                                for t in (run_decosim(r["path"], r["case"], stop, tmp) for _ in range(inner))
                            )
                            for c in CLOCKS
                        }
                        for stop in r["stops"][::-1]
                    )
                    print(f"  decosim {r['name']}: long {t_long}, short {t_short}", flush=True)
                got[what] = {c: (t_long[c] - t_short[c]) / d for c in CLOCKS}
            for c in CLOCKS:
                r["bare"][c].append(got["bare"][c])
                r["decosim"][c].append(got["decosim"][c])
                r["ratio"][c].append(got["decosim"][c] / got["bare"][c])
            print(
                f"rep {rep + 1} {r['name']}: µs/step bare {_us(got['bare']['wall'])} wall "
                f"{_us(got['bare']['cpu'])} cpu, decosim {_us(got['decosim']['wall'])} wall "
                f"{_us(got['decosim']['cpu'])} cpu",
                flush=True,
            )


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument(
        "--floors", type=int, nargs="*", default=[10, 100], help="building sizes (default: 10 100)"
    )
    p.add_argument("--repeat", type=int, default=3, help="repetitions (default: 3)")
    # 3000 s: the marginal stepping (about 1 s) well above the start-up's scatter (0.1-0.6 s)
    p.add_argument("--two-stop", type=float, nargs=2, default=[50.0, 3000.0], metavar=("SHORT", "LONG"))
    # both lengths beyond the 10-storey building's slowest period (2.44 s), so that both runs
    # make the a-priori accuracy estimate (its cost grows with the run) and it does not bias the
    # margin; by default the long run is 5000 / N s within 22 ... 200 s (200 s at 10 storeys, 50 s
    # at 100, 22 s at 1000: 1-3 s of marginal stepping, above the start-up's scatter; the record
    # is zero after its 53.7 s)
    p.add_argument(
        "--building-stop", type=float, nargs=2, metavar=("SHORT", "LONG"), help="default: 3 s and 5000/N s"
    )
    p.add_argument(
        "--inner", type=int, default=3, help="decosim runs of each length per repetition, best kept"
    )
    p.add_argument(
        "--cases",
        nargs="+",
        default=["passive", "semi-active"],
        help="building cases (default: passive, and semi-active: ISMC on every floor)",
    )
    p.add_argument("--clock", choices=("wall", "cpu"), default="wall", help="clock of the per-step columns")
    p.add_argument("--markdown", type=Path, help="also write the table to this file")
    p.add_argument(
        "--shared-cache",
        action="store_true",
        help="use $DECOSIM_CACHE as it is (default: a private cache, filled by a warm-up run)",
    )
    args = p.parse_args(argv)
    header = {
        "date": dt.datetime.now(dt.UTC).strftime("%Y-%m-%d %H:%M UTC"),
        "machine": machine(),
        "load_before": _load(),
        "repeat": str(args.repeat),
        "inner": str(args.inner),
    }
    with tempfile.TemporaryDirectory(prefix="decosim-limit-") as name:
        tmp = Path(name)
        if not args.shared_cache:  # nothing another job does to a shared cache reaches the runs
            os.environ["DECOSIM_CACHE"] = str(tmp / "cache")
        exe = compile_host(tmp)
        systems = [("two-fmu", two_fmu_system(tmp, args.two_stop[1]), None, args.two_stop)]
        for n in args.floors:
            stops = args.building_stop or (3.0, min(max(5000.0 / n, 22.0), 200.0))
            path = building_system(tmp, n, stops[1])
            for case in args.cases:
                systems.append((f"building-{n} {case}", path, case, tuple(stops)))
        rows = prepare_rows(systems, exe, tmp)
        measure(rows, exe, tmp, args.repeat, args.inner)
    header["load_after"] = _load()
    text = table(rows, header, args.clock)
    print(text)
    if args.markdown:
        args.markdown.write_text(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
