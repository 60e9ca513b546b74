"""Benchmark: `lyapkit dynamics ROBOT --format json` (the full exact D, C, g, C qd as strings) as whole processes,
against ``python -c "import sympy"`` and, with ``--baseline DIR``, the same runs on an earlier tree.

Since stop 29 an arm whose entries are past the text report's size (the UR5, the Panda) has its strings written
from the polynomials (lyapkit.algebra.TrigRing.compact_text) instead of building the sympy matrices and printing
them with sympy's ``str``, which sorts every sum. The output's size in bytes is printed beside the timings: the
same expressions, term for term (their order is the ring's, not sympy's).

Run: python benchmarks/bench_json.py [--repeat 3] [--robots puma560,ur5,panda7] [--baseline DIR]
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


def _time(robot, repeat, tree=None):
    """(median seconds, bytes of stdout) of `lyapkit dynamics ROBOT --format json` in a fresh cache directory."""
    times, size = [], 0
    for _ in range(repeat):
        with tempfile.TemporaryDirectory() as cache:
            env = dict(os.environ, LYAPKIT_CACHE_DIR=cache, LYAPKIT_PROGRESS="0")
            if tree:
                env["PYTHONPATH"] = str(tree)
            cmd = [sys.executable, "-m", "lyapkit.cli", "dynamics", robot, "--format", "json"]
            t = time.perf_counter()
            out = subprocess.run(cmd, env=env, capture_output=True, check=False, cwd=tree)
            times.append(time.perf_counter() - t)
            if out.returncode != 0:
                raise SystemExit(f"{' '.join(cmd)} failed: {out.stderr.decode()[-400:]}")
            size = len(out.stdout)
    return statistics.median(times), size


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--robots", default="puma560,ur5,panda7")
    ap.add_argument("--baseline", type=Path, default=None, help="an earlier lyapkit tree to time beside this one")
    args = ap.parse_args()
    floor = statistics.median(_timed([sys.executable, "-c", "import sympy"]) for _ in range(args.repeat))
    print(f"baseline `python -c 'import sympy'`: median {floor:.3g} s")
    sys.path.insert(0, str(Path(__file__).resolve().parent))
    from bench_bounds import robot_sources

    for name, robot in robot_sources(args.robots):
        t, size = _time(robot, args.repeat)
        line = f"dynamics {name} --format json: median {t:.3g} s ({t / floor:.1f}x the sympy floor), {size:,} bytes"
        if args.baseline:
            bt, bsize = _time(robot, args.repeat, tree=args.baseline)
            line += f"; baseline tree {bt:.3g} s, {bsize:,} bytes; ratio this / baseline {t / bt:.2f}"
        print(line, flush=True)


def _timed(cmd):
    t = time.perf_counter()
    subprocess.run(cmd, capture_output=True, check=False)
    return time.perf_counter() - t


if __name__ == "__main__":
    main()
