"""Time Algorithm 3-4 (one shot) against Algorithm 3-2 (per subsystem) on N-floor buildings.

The N-floor building repeats the floors of section 3.4: floors 1 … N-1 have the
interior-floor matrix ``A_1 = A_2`` and floor N the top-floor ``A_3``, with
``B_i = [0; -1.667e-4]``, ``E_i = [0; -1]``.  Because identical floors give
identical LMI blocks, the fast one-shot formulation keeps only the distinct ones;
``--distinct`` (on by default) also times buildings whose floor stiffnesses are
all different (every block distinct), which is the honest worst case, and a
tapered building (``decosim new building --profile tapered``: stiffness and
damping falling linearly to half at the top, every storey different).

The ``3-4 MB`` column is the peak resident set size (``VmHWM``) of a fresh
Python process that imports decosim, builds the subsystems and runs Algorithm 3-4
once (``--no-rss`` skips it).

Usage::

    python bench/bench_design_3_4.py --sizes 100 300 1000 [--naive-up-to 30] [--no-rss]
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

from decosim.design.model import SubsystemModel
from decosim.design.state_feedback import alg_3_2, alg_3_4

B = np.array([[0.0], [-1.667e-4]])
E = np.array([[0.0], [-1.0]])
A_INTERIOR = np.array([[0.0, 1.0], [-596.6667, -3.2267]])
A_TOP = np.array([[0.0, 1.0], [-296.6667, -2.3667]])
Y_VELOCITY = np.array([[0.0, 1.0]])  # section 3.4.3: Y picks each floor's velocity


def building(n_floors: int, distinct: bool, seed: int = 0) -> list[SubsystemModel]:
    """Subsystems of an ``n_floors`` building (optionally all floors different)."""
    rng = np.random.default_rng(seed)
    subs = []
    for i in range(n_floors):
        A = (A_INTERIOR if i < n_floors - 1 else A_TOP).copy()
        if distinct:
            A[1, 0] *= 1.0 + 0.2 * rng.random()  # floor stiffness varies by up to 20 %
        subs.append(SubsystemModel(str(i + 1), A, B, E=E))
    return subs


def tapered(n_floors: int) -> list[SubsystemModel]:
    """Subsystems of the tapered ``n_floors`` building of the generator (every floor different).

    Floor i's state is its displacement and velocity; the storeys below and above it
    (stiffness ``k_i``, ``k_i+1``, damping ``c_i``, ``c_i+1``) act on it, the damper force
    enters with ``-1/m_i`` as in section 3.4.
    """
    from decosim.families.building.generator import storey_profile

    tab = storey_profile(n_floors, "tapered")
    m, k, c = tab.mass_kg, tab.stiffness_N_per_m, tab.damping_N_s_per_m
    subs = []
    for i in range(n_floors):
        k_i = k[i] + (k[i + 1] if i + 1 < n_floors else 0.0)
        c_i = c[i] + (c[i + 1] if i + 1 < n_floors else 0.0)
        A = np.array([[0.0, 1.0], [-k_i / m[i], -c_i / m[i]]])
        subs.append(SubsystemModel(str(i + 1), A, np.array([[0.0], [-1.0 / m[i]]]), E=E))
    return subs


def subsystems(n_floors: int, kind: str) -> list[SubsystemModel]:
    """The ``identical``, ``distinct`` or ``tapered`` building of ``n_floors`` floors."""
    if kind == "tapered":
        return tapered(n_floors)
    return building(n_floors, kind == "distinct")


_PEAK_RSS = """
import resource, sys
sys.path.insert(0, {here!r})
from bench_design_3_4 import subsystems
from decosim.design.state_feedback import alg_3_4
alg_3_4(subsystems({n}, {kind!r}))
try:  # this process's own high-water mark (ru_maxrss also counts the parent it was forked from)
    with open("/proc/self/status") as fh:
        print(next(int(line.split()[1]) for line in fh if line.startswith("VmHWM:")) / 1024)
except OSError:  # not Linux: ru_maxrss is in bytes (macOS)
    print(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 2**20)
"""


def peak_rss_mb(n_floors: int, kind: str) -> float:
    """Peak RSS in MB of a fresh process running Algorithm 3-4 on one building (imports included)."""
    code = _PEAK_RSS.format(here=str(Path(__file__).resolve().parent), n=n_floors, kind=kind)
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    return float(out.stdout.split()[-1])


def timed(fn, *args, **kwargs):
    t0 = time.perf_counter()
    out = fn(*args, **kwargs)
    return time.perf_counter() - t0, out


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sizes", type=int, nargs="+", default=[100, 300, 1000])
    parser.add_argument("--no-distinct", action="store_true", help="only the building with identical floors")
    parser.add_argument(
        "--naive-up-to",
        type=int,
        default=30,
        help="also time the naive printed-matrix formulation for N up to this size",
    )
    parser.add_argument("--no-rss", action="store_true", help="skip the peak-RSS column (a process a row)")
    args = parser.parse_args(argv)

    kinds = ["identical"] + ([] if args.no_distinct else ["distinct", "tapered"])
    header = (
        f"{'floors':>6} {'kind':>9} {'one-shot s':>10} {'blocks':>6} {'per-sub s':>9} "
        f"{'naive s':>8} {'eps+kN+kP':>12} {'max Re eig':>10} {'3-4 MB':>7}"
    )
    print("Algorithm 3-4 (one shot, fast exact formulation) vs Algorithm 3-2 (per subsystem)")
    print(header)
    print("-" * len(header))
    for n in args.sizes:
        for kind in kinds:
            subs = subsystems(n, kind)
            t_one, res = timed(alg_3_4, subs)
            t_per, _ = timed(alg_3_2, subs, Y=Y_VELOCITY)
            naive = "-"
            if n <= args.naive_up_to:
                t_naive, res_naive = timed(alg_3_4, subs, formulation="full")
                naive = f"{t_naive:8.3f}"
                a = sum(res[0].objective.values())
                b = sum(res_naive[0].objective.values())
                if abs(a - b) > 1e-4 * abs(b):
                    naive += "!"  # objective mismatch (should not happen)
            obj = sum(res[0].objective.values())
            worst = float(np.max(res[0].info["closed_loop_eigs_full"].real))
            rss = "-" if args.no_rss else f"{peak_rss_mb(n, kind):7.0f}"
            print(
                f"{n:6d} {kind:>9} {t_one:10.3f} {res[0].info['distinct_blocks']:6d} "
                f"{t_per:9.3f} {naive:>8} {obj:12.6f} {worst:10.4f} {rss:>7}"
            )


if __name__ == "__main__":
    main()
