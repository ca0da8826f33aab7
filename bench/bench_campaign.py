"""Campaign throughput on Dask: runs per second with 1 and 2 workers, machinery overhead, 200 runs.

Usage::

    python bench/bench_campaign.py                 # all parts
    python bench/bench_campaign.py --runs 24 --stop 1.0 --skip-200

What it measures (3-floor building of thesis section 3.4, El Centro, short runs):

1. *bare*: the same runs one after another in this process with
   :func:`decosim.experiment.run_system` (a fresh assembly each time, as
   ``decosim run`` does), after one warm-up run;
2. *1 worker* and *2 workers*: the same runs as a campaign on a local cluster
   (cluster start and worker warm-up excluded; the campaign folder, index and
   scheduling included). Target: 2 workers >= 1.7x the runs/s of 1;
3. *overhead* of the machinery per run: (wall time per run with 1 worker) -
   (the task's own time on the worker), i.e. scheduling, result transfer, index
   rewrites; and the bare time per run next to it;
4. a 200-run campaign (a seeded sample of faults x records x stiffness mismatch)
   on 2 workers completes.

The worker processes are started with the multiprocessing "spawn" method, so the
script guards its entry point with ``if __name__ == "__main__"``.
"""

from __future__ import annotations

import argparse
import shutil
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


def bare(exp, tmp: Path) -> float:
    """Seconds per run of the plain single-run path (after one warm-up run)."""
    from decosim.experiment import run_system
    from decosim.system import parse_system

    systems = [parse_system(r.table, r.source) for r in exp.runs]
    run_system(systems[0], tmp / "bare-warm", figures=False, progress=False)
    t = time.perf_counter()
    for i, s in enumerate(systems):
        run_system(s, tmp / f"bare-{i}", figures=False, progress=False)
    return (time.perf_counter() - t) / len(systems)


def on_cluster(exp, tmp: Path, workers: int, tag: str) -> tuple[float, float, int]:
    """(wall seconds, mean task seconds, completed) of the campaign on a fresh local cluster."""
    from decosim.campaign.runner import local_cluster, run_campaign, warm_workers

    client, cluster = local_cluster(workers)
    try:
        warm_workers(client)
        # one warm-up campaign run per worker (first FMU extraction, first solve), not timed
        run_campaign(_warm_exp(exp, tmp, workers), tmp / f"warm-{tag}", client=client, progress=False)
        t = time.perf_counter()
        res = run_campaign(exp, tmp / f"camp-{tag}", client=client, progress=False)
        wall = time.perf_counter() - t
    finally:
        client.close()
        cluster.close()
    done = int(res.index["status"].eq("completed").sum())
    return wall, float(res.index["seconds"].mean()), done


def _warm_exp(exp, tmp: Path, workers: int):
    text = GRID.format(stop=0.2, ks=[round(0.05 * (i + 1), 2) for i in range(max(1, workers))])
    return _campaign(tmp, text.replace('name = "bench"', 'name = "warm"'), f"warm{workers}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=24, help="runs of the scaling campaign (multiple of 4)")
    ap.add_argument("--stop", type=float, default=1.0, help="simulated seconds per run (1 ms steps)")
    ap.add_argument("--skip-200", action="store_true", help="skip the 200-run campaign")
    args = ap.parse_args()
    tmp = Path(tempfile.mkdtemp(prefix="bench-campaign-"))
    try:
        n_k = max(1, args.runs // 4)
        ks = [round(0.1 + 0.9 * i / max(1, n_k - 1), 4) for i in range(n_k)]
        exp = _campaign(tmp, GRID.format(stop=args.stop, ks=ks), "scaling")
        n = len(exp.runs)
        print(f"campaign: {n} runs of the 3-floor building, {args.stop:g} s at 1 ms each")
        t_bare = bare(exp, tmp)
        print(f"bare run_system, one by one : {t_bare * 1e3:8.1f} ms/run  ({1 / t_bare:6.2f} runs/s)")
        w1, task1, d1 = on_cluster(exp, tmp, 1, "w1")
        w2, task2, d2 = on_cluster(exp, tmp, 2, "w2")
        r1, r2 = n / w1, n / w2
        print(f"campaign, 1 worker          : {w1:8.2f} s  {r1:6.2f} runs/s  ({d1}/{n} completed)")
        print(f"campaign, 2 workers         : {w2:8.2f} s  {r2:6.2f} runs/s  ({d2}/{n} completed)")
        print(f"speed-up 2 vs 1 workers     : {r2 / r1:8.2f}x  (target >= 1.7x)")
        print(f"task time on a worker : {task1 * 1e3:8.1f} ms/run (1 worker), {task2 * 1e3:.1f} ms/run (2)")
        print(f"machinery overhead/run: {(w1 / n - task1) * 1e3:8.1f} ms  (1-worker wall/run - task)")
        print(f"  vs bare run time    : {t_bare * 1e3:8.1f} ms  (assembly reused on workers)")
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
