"""Benchmark: `lyapkit verify` as a whole process, first run (bounds computed) and cached.

In the same run: the floor `python -c "import sympy"`, and `lyapkit verify li-slotine` on planar2
and puma560 with a fresh bounds cache (first run) and with the cache filled (median of --repeat).
Also prints the tightness of the certified D(q) bounds (certified vs the extremes seen).
Targets (issue 4): planar2 <= 3 s; puma560 <= 30 s first run, <= 5 s cached.

Run: python benchmarks/bench_verify.py [--repeat 3]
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


def _run(args, env):
    t = time.perf_counter()
    out = subprocess.run(args, env=env, capture_output=True, text=True, check=False)
    return time.perf_counter() - t, out


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--repeat", type=int, default=3)
    args = ap.parse_args()
    base = [_run([sys.executable, "-c", "import sympy"], dict(os.environ))[0] for _ in range(args.repeat)]
    floor = statistics.median(base)
    print(f"baseline `python -c 'import sympy'`: median {floor:.3g} s")
    cases = (("planar2", ["--gain", "Kd=100", "--gain", "Lambda=20"], 3.0, 3.0),
             ("puma560", ["--gain", "Kd=50", "--gain", "Lambda=5"], 30.0, 5.0))
    for robot, gains, first_target, cached_target in cases:
        with tempfile.TemporaryDirectory() as cache:
            env = dict(os.environ, LYAPKIT_CACHE_DIR=cache)
            cmd = [sys.executable, "-m", "lyapkit.cli", "verify", "li-slotine", "--robot", robot, *gains,
                   "--format", "json"]
            first, out = _run(cmd, env)
            data = json.loads(out.stdout)
            cached = statistics.median(_run(cmd, env)[0] for _ in range(args.repeat))
        b = data["bounds"]
        print(f"verify li-slotine --robot {robot}: verdict {data['verdict']}, rate {data['rate']}")
        print(f"   first run {first:.3g} s (target <= {first_target:g} s), cached median {cached:.3g} s "
              f"(target <= {cached_target:g} s); ratio cached / sympy floor {cached / floor:.2f}")
        print(f"   d_min certified {b['d_min']:.6g} vs seen {b['d_min_seen']:.6g} "
              f"({100 * (b['d_min_seen'] - b['d_min']) / b['d_min_seen']:.2f} % below); "
              f"d_max certified {b['d_max']:.6g} vs seen {b['d_max_seen']:.6g} "
              f"({100 * (b['d_max'] - b['d_max_seen']) / b['d_max_seen']:.2f} % above)")


if __name__ == "__main__":
    main()
