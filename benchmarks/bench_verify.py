"""Benchmark: `lyapkit verify` first run and cached, `lyapkit recheck`, certificate size.

In the same run: the floor `python -c "import sympy"`; `lyapkit verify li-slotine` on planar2 and
puma560 with a fresh cache (first run) and with the cache filled (median of --repeat); the size of
the certificate (`--certificate`, with the stored box partition) and the time of `lyapkit recheck`
on it. With ``--baseline DIR`` (a checkout of an earlier lyapkit, e.g. made by
``git worktree add /tmp/before 8de24f9``) the same verify runs are timed on that tree too, so
"before" and "after" come from one run on one machine.
Also prints the tightness of the certified D(q) bounds (certified vs the extremes seen).

Also planar3, the UR5 and the Panda with its fingers fixed (issue 15), from example-robot-data's URDFs, and the stock
9-joint Panda (``panda9``: two prismatic fingers, whose kinetic floor came in stop 28).

``--controller pd-gravity`` (or computed-torque) times that controller instead, with K_p = 100, K_d (K_v) = 20: since
stop 27 its claims include D(q) > 0 (the same certified D(q) bounds), which the baseline left to an assumption.

Run: python benchmarks/bench_verify.py [--repeat 3] [--baseline DIR] [--controller NAME]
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

CASES = (("planar2", ["--gain", "Kd=100", "--gain", "Lambda=20"]),
         ("planar3", ["--gain", "Kd=50", "--gain", "Lambda=5"]),
         ("puma560", ["--gain", "Kd=50", "--gain", "Lambda=5"]),
         ("ur5", ["--gain", "Kd=50", "--gain", "Lambda=5"]),
         ("panda7", ["--gain", "Kd=50", "--gain", "Lambda=5"]),
         ("panda9", ["--gain", "Kd=50", "--gain", "Lambda=5"]))


def _run(args, env, cwd=None):
    t = time.perf_counter()
    # a baseline tree runs from its own directory: `python -m` puts the working directory first on sys.path
    out = subprocess.run(args, env=env, capture_output=True, text=True, check=False, cwd=cwd)
    return time.perf_counter() - t, out


#: gains of the other controllers --controller can time
OTHER_GAINS = {"pd-gravity": ["--gain", "Kp=100", "--gain", "Kd=20"], "pd": ["--gain", "Kp=100", "--gain", "Kd=20"],
               "computed-torque": ["--gain", "Kp=100", "--gain", "Kv=20"]}


def _verify_times(robot, gains, repeat, tree=None, cert=None, controller="li-slotine"):
    with tempfile.TemporaryDirectory() as cache:
        env = dict(os.environ, LYAPKIT_CACHE_DIR=cache, LYAPKIT_PROGRESS="0")
        if tree:
            env["PYTHONPATH"] = str(tree)
        cmd = [sys.executable, "-m", "lyapkit.cli", "verify", controller, "--robot", robot, *gains,
               "--format", "json"]
        first, out = _run(cmd + (["--certificate", str(cert)] if cert else []), env, tree)
        if out.returncode not in (0, 1, 3):
            raise SystemExit(f"{' '.join(cmd)} failed: {out.stderr.strip()[-400:]}")
        cached = statistics.median(_run(cmd, env, tree)[0] for _ in range(repeat))
        return first, cached, json.loads(out.stdout)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--baseline", type=Path, default=None, help="an earlier lyapkit tree to time beside this one")
    ap.add_argument("--controller", default="li-slotine", choices=["li-slotine", *OTHER_GAINS])
    ap.add_argument("--robots", default=",".join(name for name, _ in CASES))
    args = ap.parse_args()
    ctrl = args.controller
    floor = statistics.median(_run([sys.executable, "-c", "import sympy"], dict(os.environ))[0]
                              for _ in range(args.repeat))
    print(f"baseline `python -c 'import sympy'`: median {floor:.3g} s")
    sys.path.insert(0, str(Path(__file__).resolve().parent))
    from bench_bounds import _urdf

    urdfs = tempfile.mkdtemp()
    for name, gains in CASES:
        if name not in args.robots.split(","):
            continue
        gains = gains if ctrl == "li-slotine" else OTHER_GAINS[ctrl]
        robot = _urdf(name, urdfs) if name in ("ur5", "panda7", "panda9") else name
        if robot is None:
            print(f"{name}: example-robot-data not found, skipped")
            continue
        with tempfile.TemporaryDirectory() as tmp:
            cert = Path(tmp) / "cert.json"
            first, cached, data = _verify_times(robot, gains, args.repeat, cert=cert, controller=ctrl)
            env = dict(os.environ, LYAPKIT_PROGRESS="0")
            rc = [_run([sys.executable, "-m", "lyapkit.cli", "recheck", str(cert), "--format", "json"], env)
                  for _ in range(args.repeat)]
            recheck_s = statistics.median(t for t, _ in rc)
            verdict = json.loads(rc[0][1].stdout)["verdict"]
            size = cert.stat().st_size
        b = data["bounds"] or {}
        print(f"verify {ctrl} --robot {name}: verdict {data['verdict']}, rate {data['rate']}")
        print(f"   first run {first:.3g} s, cached median {cached:.3g} s (ratio cached / sympy floor "
              f"{cached / floor:.2f})")
        print(f"   certificate {size / 1024:.1f} KiB ({b.get('leaves')} stored boxes); `lyapkit recheck` median "
              f"{recheck_s:.3g} s, verdict {verdict}")
        if args.baseline:
            bf, bc, bdata = _verify_times(robot, gains, args.repeat, tree=args.baseline, controller=ctrl)
            print(f"   baseline tree: first run {bf:.3g} s, cached median {bc:.3g} s, rate {bdata['rate']}; "
                  f"ratio this / baseline: first {first / bf:.2f}, cached {cached / bc:.2f}")
        if "d_min" not in b:
            continue
        print(f"   d_min certified {b['d_min']:.6g} vs seen {b['d_min_seen']:.6g} "
              f"({100 * (b['d_min_seen'] - b['d_min']) / b['d_min_seen']:.2f} % below); "
              f"d_max certified {b['d_max']:.6g} vs seen {b['d_max_seen']:.6g} "
              f"({100 * (b['d_max'] - b['d_max_seen']) / b['d_max_seen']:.2f} % above)")


if __name__ == "__main__":
    main()
