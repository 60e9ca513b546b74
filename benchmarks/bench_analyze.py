"""Benchmark: `analyze` of every controller a robot accepts (the machine-checked Lyapunov derivations behind
`lyapkit derive` and `verify`), in-process, against the same on an earlier tree (``--baseline DIR``) in the same run.

Each tree runs in its own interpreter (``PYTHONPATH``), which times ``--repeat`` passes over the controllers after one
untimed pass (imports, the robot's model and the controllers' templates built once) and prints the median; the
derivations' verdicts are printed beside the times, so that "faster" is seen to be "the same derivations, faster".

Run: python benchmarks/bench_analyze.py [--repeat 3] [--robots one-dof,planar2] [--baseline DIR]
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys

_CHILD = r"""
import json, statistics, sys, time
import lyapkit as lk
from lyapkit.control import CONTROLLERS, close_loop
from lyapkit.errors import InputError
from lyapkit.lyapunov import analyze

robot, repeat = sys.argv[1], int(sys.argv[2])
model = lk.load_robot(robot)
names = []
for name in CONTROLLERS:
    try:
        close_loop(model, name)
    except InputError:  # a controller for another number of joints
        continue
    names.append(name)

def one_pass():
    return {name: str(analyze(close_loop(lk.load_robot(robot), name)).verdict) for name in names}

verdicts = one_pass()
runs = []
for _ in range(repeat):
    t = time.perf_counter()
    one_pass()
    runs.append(time.perf_counter() - t)
print(json.dumps({"median": statistics.median(runs), "verdicts": verdicts}))
"""


def _measure(robot, repeat, tree):
    env = dict(os.environ, LYAPKIT_PROGRESS="0")
    if tree:
        env["PYTHONPATH"] = str(tree)
    out = subprocess.run([sys.executable, "-c", _CHILD, robot, str(repeat)], env=env, capture_output=True, text=True,
                         check=False, cwd=tree or None)
    if out.returncode != 0:
        raise SystemExit(f"analyze on {robot} failed: {out.stderr.strip()[-400:]}")
    return json.loads(out.stdout.strip().splitlines()[-1])


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--robots", default="one-dof,planar2")
    ap.add_argument("--baseline", default=None, help="an earlier tree (its lyapkit is imported from there)")
    args = ap.parse_args()
    for robot in args.robots.split(","):
        now = _measure(robot, args.repeat, None)
        line = f"{robot}: every controller ({len(now['verdicts'])}) {now['median']:.3g} s"
        if args.baseline:
            base = _measure(robot, args.repeat, args.baseline)
            same = "same verdicts" if base["verdicts"] == now["verdicts"] else "VERDICTS DIFFER"
            line += f", baseline {base['median']:.3g} s (ratio {now['median'] / base['median']:.2f}; {same})"
        print(line, flush=True)


if __name__ == "__main__":
    main()
