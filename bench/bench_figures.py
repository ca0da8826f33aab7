"""Figures: ``decosim run EXAMPLE`` with its figures against ``--no-figures``, paired.

Each pair runs, as fresh processes one after the other (the order alternating
from pair to pair), ``decosim run EXAMPLE --out DIR --no-progress`` and the same
with ``--no-figures``, each into a new folder, and times each from spawn to exit
(wall clock) and by the CPU time (user + system) of the process and its children
(``os.wait4``). The table gives the median and the range of each and of the
paired ratios with/without; the performance target is a median ratio <= 1.3x.

One untimed run of each first compiles the bytecode (into a temporary
``PYTHONPYCACHEPREFIX``, ``PYTHONDONTWRITEBYTECODE`` unset: every run then starts
from cached bytecode, as an installed package does), builds the FMUs and the
native kernel and solves the designs (cached: a timed run computes none, its log
says ``design cached``).

Usage::

    python bench/bench_figures.py --pairs 8 [--example building-elcentro]
"""

from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

RUN = "import sys; from decosim.cli import main; sys.exit(main())"


def timed(cmd: list[str], env: dict[str, str], cached: bool = True) -> tuple[float, float]:
    """Wall seconds and CPU seconds (user + system, children included) of one process."""
    with tempfile.TemporaryFile() as log:  # (a file, not a pipe: a full pipe would stall the run)
        t0 = time.perf_counter()
        proc = subprocess.Popen(cmd, env=env, stdout=subprocess.DEVNULL, stderr=log)
        _, status, usage = os.wait4(proc.pid, 0)
        wall = time.perf_counter() - t0
        code = os.waitstatus_to_exitcode(status)
        log.seek(0)
        err = log.read().decode(errors="replace")
    if code != 0:
        raise SystemExit(f"{' '.join(cmd)} failed ({code}):\n{err}")
    if cached and "design cached" not in err:
        raise SystemExit(f"{' '.join(cmd)} computed a design (no 'design cached' in its log):\n{err}")
    return wall, usage.ru_utime + usage.ru_stime


def spread(values: list[float], digits: int = 2) -> str:
    """``median (min-max)``."""
    return f"{statistics.median(values):.{digits}f} ({min(values):.{digits}f}-{max(values):.{digits}f})"


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--pairs", type=int, default=8)
    ap.add_argument("--example", default="building-elcentro")
    args = ap.parse_args()
    if args.pairs < 1:
        ap.error("--pairs must be at least 1")
    env = dict(os.environ)
    env.pop("PYTHONDONTWRITEBYTECODE", None)  # bytecode cached, as in an installed package
    with tempfile.TemporaryDirectory(prefix="decosim-bench-figures-") as tmp:
        env["PYTHONPYCACHEPREFIX"] = str(Path(tmp) / "pycache")  # written by the warm-up runs
        n = 0

        def cmd(figures: bool) -> list[str]:
            nonlocal n
            n += 1
            out = Path(tmp) / f"run{n}"
            return [sys.executable, "-c", RUN, "run", args.example, "--out", str(out), "--no-progress"] + (
                [] if figures else ["--no-figures"]
            )

        timed(cmd(True), env, cached=False)  # warm-up: bytecode, FMUs, kernel, designs
        timed(cmd(False), env, cached=False)
        rows: dict[bool, list[tuple[float, float]]] = {True: [], False: []}
        load0 = os.getloadavg()[0]
        started = time.strftime("%Y-%m-%d %H:%M:%S UTC", time.gmtime())
        for k in range(args.pairs):
            order = (True, False) if k % 2 == 0 else (False, True)
            for figures in order:
                rows[figures].append(timed(cmd(figures), env))
            w, c = rows[True][-1], rows[False][-1]
            print(f"pair {k + 1}: {w[0]:.2f} s / {c[0]:.2f} s = {w[0] / c[0]:.2f}x", file=sys.stderr)
        finished = time.strftime("%H:%M:%S UTC", time.gmtime())
    wall = [a[0] / b[0] for a, b in zip(rows[True], rows[False], strict=True)]
    cpu = [a[1] / b[1] for a, b in zip(rows[True], rows[False], strict=True)]
    print(f"`decosim run {args.example}`, {args.pairs} pairs, {started} - {finished}, "
          f"{os.cpu_count()} cores, load {load0:.2f} before, {os.getloadavg()[0]:.2f} after\n")  # fmt: skip
    print("| | with figures | `--no-figures` | ratio |")
    print("| --- | ---: | ---: | ---: |")
    print(f"| wall [s] | {spread([r[0] for r in rows[True]])} | {spread([r[0] for r in rows[False]])} "
          f"| **{spread(wall)}** |")  # fmt: skip
    print(f"| CPU [s] | {spread([r[1] for r in rows[True]])} | {spread([r[1] for r in rows[False]])} "
          f"| {spread(cpu)} |")  # fmt: skip
    return 0


if __name__ == "__main__":
    sys.exit(main())
