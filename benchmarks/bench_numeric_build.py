"""Benchmark: building a model's numeric function (`robot.numeric()`, behind `Manipulator.evaluate` at float states
and the sampled k_c of `dynamics --bounds`) in a fresh process, with an empty cache and with the cache filled,
against ``--baseline DIR`` (an earlier lyapkit tree) measured in the same run.

Since stop 29 a filled cache holds an index entry per model (keyed by its canonical text) that names the compiled
library, or the saved CasADi function of a model too big to compile (the Panda: 110,179 instructions), so a later
process loads it and spot-checks it at one state instead of rebuilding the SX graph from the polynomials. Before,
the compiled library was cached too, but only found after the graph was built and its C code generated.

Run: python benchmarks/bench_numeric_build.py [--repeat 3] [--robots puma560,ur5,panda7] [--baseline DIR]
"""

from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path

CHILD = r"""
import sys, time
import lyapkit as lk
r = lk.load_robot(sys.argv[1])
t = time.perf_counter()
f = r.numeric()
print(time.perf_counter() - t)
"""


def _build(robot, cache, tree):
    env = dict(os.environ, LYAPKIT_CACHE_DIR=cache, LYAPKIT_PROGRESS="0")
    if tree:
        env["PYTHONPATH"] = str(tree)
    out = subprocess.run([sys.executable, "-c", CHILD, robot], env=env, capture_output=True, text=True, check=False,
                         cwd=tree)
    if out.returncode != 0:
        raise SystemExit(f"numeric() of {robot} failed: {out.stderr.strip()[-400:]}")
    return float(out.stdout.split()[-1])


def _times(robot, repeat, tree=None):
    """(the first build in an empty cache, the median of ``repeat`` builds with it filled), seconds."""
    with tempfile.TemporaryDirectory() as cache:
        first = _build(robot, cache, tree)
        return first, statistics.median(_build(robot, cache, tree) for _ in range(repeat))


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--robots", default="puma560,ur5,panda7")
    ap.add_argument("--baseline", type=Path, default=None, help="an earlier lyapkit tree to time beside this one")
    args = ap.parse_args()
    sys.path.insert(0, str(Path(__file__).resolve().parent))
    from bench_bounds import robot_sources

    for name, robot in robot_sources(args.robots):
        first, warm = _times(robot, args.repeat)
        line = f"{name}: robot.numeric() first {first:.3g} s, cache filled (median) {warm:.3g} s"
        if args.baseline:
            bf, bw = _times(robot, args.repeat, args.baseline)
            line += f"; baseline tree first {bf:.3g} s, filled {bw:.3g} s; ratio this / baseline filled {warm / bw:.2f}"
        print(line, flush=True)


if __name__ == "__main__":
    main()
