"""Campaign throughput on Dask: runs per second with 1 and 2 workers, machinery overhead, 200 runs.

Usage::

    python bench/bench_campaign.py                 # all parts
    python bench/bench_campaign.py --runs 24 --stop 1.0 --skip-200 --repeat 2

What it measures (3-floor building of thesis section 3.4, El Centro, short runs):

1. *bare*: the same runs one after another in this process with
   :func:`decosim.experiment.run_system`: with a fresh assembly each time (as
   ``decosim run`` does) and on one reused assembly (what a campaign worker
   does, without any of the campaign machinery), after one warm-up run;
2. *1 worker* and *2 workers*: the same runs as a campaign on a local cluster
   (cluster start and worker warm-up excluded; the campaign folder, index and
   scheduling included). Target: 2 workers >= 1.7x the runs/s of 1.
   ``--repeat`` alternates the two (1, 2, 1, 2, ...) on fresh clusters and
   reports every pair and the best of each, with the load average beside them
   (the machine may be shared);
3. *machine ceiling*: the bare reused-assembly loop in 1 process and in 2
   processes at once, without Dask: the 2-process speed-up this machine
   allows for this work (below 2 where the two CPUs share a physical core,
   caches or memory bandwidth);
4. *overhead* of the machinery per run: (wall time per run with 1 worker) -
   (bare reused-assembly run time), split into the part inside the worker's
   task (task time - bare) and the part outside it (scheduling, result transfer,
   the client's index rewrites); the client's own CPU time per run; and the
   Amdahl bound the serial part allows: with ``w`` the task time and ``c`` the
   wall time per run outside the tasks (1 worker), 2 workers can at best reach
   ``(w + c) / (w / 2 + c)``; and a bound from CPU time alone (which other
   processes on a shared machine distort far less than wall time): two
   workers cannot do more than two cores' worth of (task CPU + client CPU)
   per run, against one worker doing one task CPU per run;
5. a 200-run campaign (a seeded sample of faults x records x stiffness mismatch)
   on 2 workers completes.

The worker processes are started from a forkserver (``decosim.campaign.runner``),
so the script guards its entry point with ``if __name__ == "__main__"``.
"""

from __future__ import annotations

import argparse
import os
import shutil
import statistics
import tempfile
import time
from pathlib import Path

GRID = """
name = "bench"
[base]
system = "building-quick"
case = "semi-active"
stop = {stop}
[faults]
kind = ["step"]
K = {ks}
location = ["floor1", "floor2", "floor3", ["floor1", "floor2"]]
"""

BIG = """
name = "bench-200"
[base]
system = "building-quick"
case = "semi-active"
stop = {stop}
[faults]
kind = ["step", "stuck", "noise", "none"]
K = [0.25, 0.5, 0.7, 1.0]
location = ["floor1", "floor2", "floor3", ["floor1", "floor2"]]
start = [0.0, 0.5]
high = 2000.0
[records]
record = ["elcentro", "northridge", "loma-prieta", "san-fernando"]
[[mismatch]]
name = "stiffness"
parameters = ["k", "k_above"]
percent = [-10, 0, 10]
[sample]
n = 200
seed = 1
"""


def _campaign(tmp: Path, text: str, name: str):
    from decosim.campaign import expand

    path = tmp / f"{name}.toml"
    path.write_text(text)
    return expand(path)


def bare(exp, tmp: Path) -> tuple[float, float]:
    """Seconds per run of the plain single-run path: (fresh assembly, one reused assembly)."""
    from decosim.assembly import assemble
    from decosim.experiment import run_system
    from decosim.system import parse_system

    systems = [parse_system(r.table, r.source) for r in exp.runs]
    run_system(systems[0], tmp / "bare-warm", figures=False, progress=False)
    t = time.perf_counter()
    for i, s in enumerate(systems):
        run_system(s, tmp / f"bare-{i}", figures=False, progress=False)
    fresh = (time.perf_counter() - t) / len(systems)
    with assemble(systems[0]) as asm:
        run_system(systems[0], tmp / "reuse-warm", figures=False, progress=False, assembly=asm)
        t = time.perf_counter()
        for i, s in enumerate(systems):
            run_system(s, tmp / f"reuse-{i}", figures=False, progress=False, assembly=asm)
        reused = (time.perf_counter() - t) / len(systems)
    return fresh, reused


def _bare_loop(args: tuple[list, str, object]) -> float:
    """In a fresh process: seconds per run of ``runs`` on one reused assembly, after a barrier."""
    tables, folder, barrier = args
    from decosim.assembly import assemble
    from decosim.experiment import run_system
    from decosim.system import parse_system

    systems = [parse_system(t) for t in tables]
    with assemble(systems[0]) as asm:
        run_system(systems[0], Path(folder) / "warm", figures=False, progress=False, assembly=asm)
        barrier.wait()
        t = time.perf_counter()
        for i, s in enumerate(systems):
            run_system(s, Path(folder) / f"r{i}", figures=False, progress=False, assembly=asm)
        return (time.perf_counter() - t) / len(systems)


def machine_ceiling(exp, tmp: Path) -> float:
    """2-process speed-up of the bare reused-assembly loop, no Dask: what this machine allows.

    The same loop in 1 process, then in 2 processes at once (each all runs);
    ``2 * t1 / t2`` is the most any 2-worker campaign can reach here (cores
    that are hyperthreads of one physical core, or shared caches and memory
    bandwidth, show up as a ceiling below 2).
    """
    import multiprocessing as mp

    ctx = mp.get_context("spawn")
    tables = [dict(r.table) for r in exp.runs]
    times = {}
    for n in (1, 2):
        barrier = ctx.Manager().Barrier(n)
        with ctx.Pool(n) as pool:
            args = [(tables, str(tmp / f"ceiling-{n}-{i}"), barrier) for i in range(n)]
            times[n] = max(pool.map(_bare_loop, args))
    return 2 * times[1] / times[2]


def _load() -> float:
    return os.getloadavg()[0]


def on_cluster(exp, tmp: Path, workers: int, tag: str) -> dict[str, float]:
    """Wall seconds, mean task wall/CPU seconds, client CPU seconds, completed runs, load averages."""
    from decosim.campaign.runner import local_cluster, run_campaign, warm_workers

    client, cluster = local_cluster(workers)
    try:
        warm_workers(client)
        # one warm-up campaign per worker count (first FMU extraction, first solve), not timed
        run_campaign(_warm_exp(exp, tmp, workers, tag), tmp / f"warm-{tag}", client=client, progress=False)
        load0 = _load()
        t, c = time.perf_counter(), time.process_time()
        res = run_campaign(exp, tmp / f"camp-{tag}", client=client, progress=False)
        wall, cpu = time.perf_counter() - t, time.process_time() - c
        load1 = _load()
    finally:
        client.close()
        cluster.close()
    idx = res.index
    return {
        "wall": wall,
        "task": float(idx["seconds"].mean()),
        "task_cpu": float(idx["cpu_seconds"].mean()),
        "client_cpu": cpu,
        "done": int(idx["status"].eq("completed").sum()),
        "load": (load0 + load1) / 2,
    }


def _warm_exp(exp, tmp: Path, workers: int, tag: str):
    text = GRID.format(stop=0.2, ks=[round(0.05 * (i + 1), 2) for i in range(2 * max(1, workers))])
    return _campaign(tmp, text.replace('name = "bench"', f'name = "warm-{tag}"'), f"warm-{tag}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument(
        "--runs", type=int, default=96, help="runs of the scaling campaign (multiple of 4; default 96)"
    )
    ap.add_argument("--stop", type=float, default=1.0, help="simulated seconds per run (1 ms steps)")
    ap.add_argument("--skip-200", action="store_true", help="skip the 200-run campaign")
    ap.add_argument(
        "--repeat", type=int, default=3, help="alternate 1 and 2 workers this many times (default 3)"
    )
    args = ap.parse_args()
    tmp = Path(tempfile.mkdtemp(prefix="bench-campaign-"))
    try:
        n_k = max(1, args.runs // 4)
        ks = [round(0.1 + 0.9 * i / max(1, n_k - 1), 4) for i in range(n_k)]
        exp = _campaign(tmp, GRID.format(stop=args.stop, ks=ks), "scaling")
        n = len(exp.runs)
        print(f"campaign: {n} runs of the 3-floor building, {args.stop:g} s at 1 ms each; "
              f"{os.cpu_count()} CPUs")  # fmt: skip
        l0 = _load()
        t_fresh, t_bare = bare(exp, tmp)
        lb = (l0 + _load()) / 2
        print(f"bare run_system, fresh assembly : {t_fresh * 1e3:8.1f} ms/run  (load {lb:.1f})")
        print(f"bare run_system, reused assembly: {t_bare * 1e3:8.1f} ms/run  ({1 / t_bare:6.2f} runs/s)")
        l0 = _load()
        ceiling = machine_ceiling(exp, tmp)
        print(f"machine ceiling, 2 bare processes: {ceiling:6.2f}x  (no Dask; load {(l0 + _load()) / 2:.1f})")
        ones, twos = [], []
        for r in range(args.repeat):
            one = on_cluster(exp, tmp, 1, f"w1-{r}")
            two = on_cluster(exp, tmp, 2, f"w2-{r}")
            ones.append(one)
            twos.append(two)
            print(
                f"pair {r + 1}: 1 worker {n / one['wall']:6.2f} runs/s (load {one['load']:.1f}), "
                f"2 workers {n / two['wall']:6.2f} runs/s (load {two['load']:.1f}): "
                f"{one['wall'] / two['wall']:.2f}x  ({one['done']}/{n}, {two['done']}/{n} completed)"
            )
        one = min(ones, key=lambda d: d["wall"])
        two = min(twos, key=lambda d: d["wall"])
        r1, r2 = n / one["wall"], n / two["wall"]
        w, c = one["task"], one["wall"] / n - one["task"]
        ms = 1e3
        cpu_bound = 2 * one["task_cpu"] / (two["task_cpu"] + two["client_cpu"] / n)
        lines = [
            f"campaign, 1 worker (best)   : {one['wall']:8.2f} s  {r1:6.2f} runs/s  (load {one['load']:.1f})",
            f"campaign, 2 workers (best)  : {two['wall']:8.2f} s  {r2:6.2f} runs/s  (load {two['load']:.1f})",
            f"speed-up 2 vs 1 workers     : {r2 / r1:8.2f}x  (best of each; target >= 1.7x); median of the "
            f"pairs {statistics.median(a['wall'] / b['wall'] for a, b in zip(ones, twos, strict=True)):.2f}x",
            f"task time on a worker : {one['task'] * ms:8.1f} ms/run wall, {one['task_cpu'] * ms:.1f} ms CPU"
            f" (1 worker); {two['task'] * ms:.1f} ms wall, {two['task_cpu'] * ms:.1f} ms CPU (2 workers)",
            f"machinery overhead/run: {(one['wall'] / n - t_bare) * ms:8.1f} ms"
            "  (1-worker wall/run - bare reused)",
            f"  inside the task     : {(one['task'] - t_bare) * ms:8.1f} ms  (task - bare reused)",
            f"  outside the task    : {c * ms:8.1f} ms  (scheduling, transfer, index; not overlapped)",
            f"  client CPU          : {one['client_cpu'] / n * ms:8.1f} ms/run (1 worker),"
            f" {two['client_cpu'] / n * ms:.1f} ms/run (2 workers)",
            f"  vs bare run time    : {t_bare * ms:8.1f} ms (reused assembly), {t_fresh * ms:.1f} ms (fresh)",
            f"Amdahl bound for 2 workers: {(w + c) / (w / 2 + c):8.2f}x  (serial {c / (w + c):.1%} of a run)",
            f"  with the machine ceiling: {(w + c) / (w / ceiling + c):8.2f}x  (tasks {ceiling:.2f}x on 2)",
            f"CPU budget bound for 2 workers: {cpu_bound:6.2f}x  (2 x task CPU with 1 worker / (task CPU"
            " with 2 + client CPU per run); little distorted by other load)",
        ]
        print("\n".join(lines))
        if not args.skip_200:
            big = _campaign(tmp, BIG.format(stop=args.stop), "big")
            from decosim.campaign.runner import local_cluster, run_campaign, warm_workers

            client, cluster = local_cluster(2)
            try:
                warm_workers(client)
                t = time.perf_counter()
                res = run_campaign(big, tmp / "big", client=client, progress=True)
                wall = time.perf_counter() - t
            finally:
                client.close()
                cluster.close()
            st = res.index["status"].value_counts().to_dict()
            print(
                f"200-run campaign (grid {big.grid_size}, sample of {len(big.runs)}): {wall:.1f} s, "
                f"{len(big.runs) / wall:.2f} runs/s, status {st}, index rows {len(res.index)}"
            )
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


if __name__ == "__main__":
    main()
