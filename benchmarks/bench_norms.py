"""Benchmark: `lyapkit dynamics ROBOT --bounds` (d_min, d_max, k_c, k_g certified) with an empty cache and with
the cache filled, against ``python -c "import sympy"`` and, with ``--baseline DIR``, the same runs on an earlier tree.

Since stop 28 the k_c and k_g norm searches store their partitions in the disk cache and a later run re-verifies
every leaf instead of searching (before, only the D(q) bounds were cached). The certified values are printed
beside the timings, so that "faster" is seen to be "the same numbers, faster".

Run: python benchmarks/bench_norms.py [--repeat 3] [--robots puma560,ur5,panda7] [--baseline DIR]
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path


def _run(args, env, cwd=None):
    t = time.perf_counter()
    out = subprocess.run(args, env=env, capture_output=True, text=True, check=False, cwd=cwd)
    return time.perf_counter() - t, out


def _times(robot, repeat, tree=None):
    """(first run, cached median, the JSON bounds of the first run) in a fresh cache directory."""
    with tempfile.TemporaryDirectory() as cache:
        env = dict(os.environ, LYAPKIT_CACHE_DIR=cache, LYAPKIT_PROGRESS="0")
        if tree:
            env["PYTHONPATH"] = str(tree)
        cmd = [sys.executable, "-m", "lyapkit.cli", "dynamics", robot, "--bounds", "--format", "json"]
        first, out = _run(cmd, env, tree)
        if out.returncode != 0:
            raise SystemExit(f"{' '.join(cmd)} failed: {out.stderr.strip()[-400:]}")
        cached = statistics.median(_run(cmd, env, tree)[0] for _ in range(repeat))
        return first, cached, json.loads(out.stdout).get("bounds") or {}


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--robots", default="puma560,ur5,panda7")
    ap.add_argument("--baseline", type=Path, default=None, help="an earlier lyapkit tree to time beside this one")
    args = ap.parse_args()
    floor = statistics.median(_run([sys.executable, "-c", "import sympy"], dict(os.environ))[0]
                              for _ in range(args.repeat))
    print(f"baseline `python -c 'import sympy'`: median {floor:.3g} s")
    sys.path.insert(0, str(Path(__file__).resolve().parent))
    from bench_bounds import robot_sources

    for name, robot in robot_sources(args.robots):
        first, cached, b = _times(robot, args.repeat)
        vals = ", ".join(f"{k} {float(b[k]['exact'].split('/')[0]) / float((b[k]['exact'] + '/1').split('/')[1]):.6g}"
                         f" (seen {b[k]['seen']:.6g})" for k in ("d_min", "d_max", "k_c", "k_g") if k in b)
        print(f"dynamics {name} --bounds: first run {first:.3g} s, cached median {cached:.3g} s "
              f"(cached / sympy floor {cached / floor:.2f}); {vals}")
        if args.baseline:
            bf, bc, _ = _times(robot, args.repeat, tree=args.baseline)
            print(f"   baseline tree: first run {bf:.3g} s, cached median {bc:.3g} s; ratio this / baseline: "
                  f"first {first / bf:.2f}, cached {cached / bc:.2f}")


if __name__ == "__main__":
    main()
