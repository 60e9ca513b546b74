"""Benchmark: one call of `Manipulator.evaluate` at a float state (issue 15), against CasADi's own call.

For planar2, puma560 and the UR5 (example-robot-data's URDF), with a fresh compile cache:

* lyapkit: `robot.evaluate(q, qd)` with float arrays, which calls the compiled C's entry point through
  ctypes on buffers allocated once (`NumericDynamics`, `lyapkit.simulate.compile.EntryPoint`);
* baseline: the same model's `NumericDynamics(robot, direct=False)`, which calls the CasADi external
  loaded from the same library (the path `evaluate` took before), with the same wrapping of the result;
* for reference, the bare CasADi call `fn(x)` (no wrapping) and the interpreted CasADi function
  (`LYAPKIT_NO_COMPILE=1`, the fallback without a compiler).

Each figure is the median over `--repeat` blocks of `--calls` calls; the blocks of the two paths alternate,
so a change of machine load reaches both. A check that the two paths give the same bits runs first.
With ``--baseline DIR`` (an earlier lyapkit tree, e.g. ``git archive f72579d | tar -x -C /tmp/before``) the
same `evaluate` call is also timed on that tree, in a subprocess run from its directory.
Target: UR5 under 20 us a call.

Run: python benchmarks/bench_evaluate.py [--repeat 9] [--calls 5000] [--robots planar2,puma560,ur5]
     [--baseline DIR]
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

import numpy as np

ERD = "cmeel.prefix/share/example-robot-data/robots/ur_description/urdf/ur5_robot.urdf"


def _ur5():
    return next((str(Path(p) / ERD) for p in sys.path if (Path(p) / ERD).is_file()), None)


WORKER = r"""
import statistics, sys, time
import numpy as np
import lyapkit as lk
robot = lk.load_robot(sys.argv[1])
rng = np.random.default_rng(0)
q, qd = rng.uniform(-3, 3, robot.n), rng.uniform(-1, 1, robot.n)
robot.evaluate(q, qd)
calls, ts = int(sys.argv[3]), []
for _ in range(int(sys.argv[2])):
    t = time.perf_counter()
    for _ in range(calls):
        robot.evaluate(q, qd)
    ts.append((time.perf_counter() - t) / calls)
print(statistics.median(ts))
"""


def _baseline_tree(tree, src, repeat, calls):
    """Median seconds a call of ``evaluate`` on the lyapkit tree ``tree`` (its own cache), or None."""
    with tempfile.TemporaryDirectory() as cache:
        env = dict(os.environ, PYTHONPATH=str(tree), LYAPKIT_CACHE_DIR=cache, LYAPKIT_PROGRESS="0")
        out = subprocess.run([sys.executable, "-c", WORKER, src, str(repeat), str(calls)], env=env, cwd=str(tree),
                             capture_output=True, text=True, timeout=600, check=False)
    if out.returncode:
        print(f"   baseline tree failed: {out.stderr.strip()[-300:]}")
        return None
    return float(out.stdout.strip().splitlines()[-1])


def _per_call(f, calls):
    t = time.perf_counter()
    for _ in range(calls):
        f()
    return (time.perf_counter() - t) / calls


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--robots", default="planar2,puma560,ur5")
    ap.add_argument("--repeat", type=int, default=9)
    ap.add_argument("--calls", type=int, default=5000)
    ap.add_argument("--baseline", type=Path, default=None)
    args = ap.parse_args()
    os.environ["LYAPKIT_CACHE_DIR"] = tempfile.mkdtemp(prefix="lyapkit-bench-evaluate-")
    os.environ.pop("LYAPKIT_NO_COMPILE", None)

    import lyapkit as lk
    from lyapkit.models.manipulator import NumericDynamics

    print(f"load average at start: {os.getloadavg()[0]:.2f} ({os.cpu_count()} cores)")
    print(f"{'robot':8} {'n':>2} {'build s':>8} {'evaluate us':>12} {'external us':>12} {'ratio':>6} "
          f"{'bare fn(x) us':>14} {'interpreted us':>15}")
    for name in args.robots.split(","):
        src = _ur5() if name == "ur5" else name
        if src is None:
            print(f"{name}: example-robot-data not found, skipped")
            continue
        robot = lk.load_robot(src)
        rng = np.random.default_rng(0)
        q, qd = rng.uniform(-3, 3, robot.n), rng.uniform(-1, 1, robot.n)
        t = time.perf_counter()
        nd = robot.numeric()  # builds and compiles (fresh cache)
        build = time.perf_counter() - t
        if not nd.direct:
            print(f"{name}: the C entry point is not used ({nd.note}); skipped")
            continue
        external = NumericDynamics(robot, direct=False)
        os.environ["LYAPKIT_NO_COMPILE"] = "1"
        interpreted = NumericDynamics(robot)
        del os.environ["LYAPKIT_NO_COMPILE"]
        a, b = robot.evaluate(q, qd, q), external(q, qd, q)
        same = all(np.array_equal(a[k], b[k]) for k in a)
        x = np.concatenate([q, qd])
        new, base, bare, interp = [], [], [], []
        for _ in range(args.repeat):
            new.append(_per_call(lambda: robot.evaluate(q, qd), args.calls))
            base.append(_per_call(lambda: external(q, qd), args.calls))
            bare.append(_per_call(lambda: external.fn(x), args.calls))
            interp.append(_per_call(lambda: interpreted(q, qd), max(1, args.calls // 5)))
        m_new, m_base = statistics.median(new), statistics.median(base)
        print(f"{name:8} {robot.n:>2} {build:8.2f} {1e6 * m_new:12.2f} {1e6 * m_base:12.2f} {m_base / m_new:5.1f}x "
              f"{1e6 * statistics.median(bare):14.2f} {1e6 * statistics.median(interp):15.2f}"
              + ("" if same else "   OUTPUTS DIFFER"))
        if args.baseline:
            old = _baseline_tree(args.baseline, src, args.repeat, args.calls)
            if old is not None:
                print(f"{'':8}    baseline tree {args.baseline}: evaluate {1e6 * old:.2f} us, ratio {old / m_new:.1f}x")
    print(f"load average at end: {os.getloadavg()[0]:.2f}")
    print("target: ur5 evaluate < 20 us a call")


if __name__ == "__main__":
    main()
