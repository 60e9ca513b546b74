"""Benchmark: the k_c "seen" of `dynamics --bounds` (the largest ||C(q, qd)||_2 / ||qd|| found, numbers only), by
`coriolis_seen_search` (500 random configurations, then a local search in q from the eight best), against its
peers measured in the same run: the full maximisation over qd at the 100 random configurations `robot_bounds`
sampled before stop 30 (the baseline it replaces) and at 4,000 (what random sampling gives for more time).

Prints per robot the median time of ``--repeat`` runs, the value found (the same on every run: fixed seeds), and
the ratios of times and values against the baseline. The numeric model is built (and cached) once, before timing.

Run: python benchmarks/bench_seen.py [--repeat 3] [--robots puma560,ur5,panda7]
"""

from __future__ import annotations

import argparse
import math
import statistics
import sys
import time
from pathlib import Path


def _time(fn, repeat):
    runs = []
    for _ in range(repeat):
        t = time.perf_counter()
        value = fn()
        runs.append(time.perf_counter() - t)
    return statistics.median(runs), value


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--robots", default="puma560,ur5,panda7")
    args = ap.parse_args()
    sys.path.insert(0, str(Path(__file__).resolve().parent))
    import numpy as np

    import lyapkit as lk
    from bench_bounds import robot_sources
    from lyapkit.certify.norms import coriolis_seen, coriolis_seen_search

    def random(robot, samples):
        def run():
            rng = np.random.default_rng(0)
            Q = rng.uniform(-math.pi, math.pi, (samples, robot.n))
            return coriolis_seen(robot, Q, rng.normal(size=Q.shape), rng)
        return run

    for name, src in robot_sources(args.robots):
        robot = lk.load_robot(src)
        robot.numeric()
        t0, v0 = _time(random(robot, 100), args.repeat)
        t1, v1 = _time(lambda: coriolis_seen_search(robot, np.random.default_rng(0)), args.repeat)
        t2, v2 = _time(random(robot, 4000), args.repeat)
        print(f"{name}: baseline (100 random) {t0:.3g} s, found {v0:.5g}")
        print(f"{name}: seen search (500 + local) {t1:.3g} s, found {v1:.5g}  (time x{t1 / t0:.2f}, value x{v1 / v0:.4f})")
        print(f"{name}: 4,000 random {t2:.3g} s, found {v2:.5g}  (time x{t2 / t0:.2f}, value x{v2 / v0:.4f})")


if __name__ == "__main__":
    main()
