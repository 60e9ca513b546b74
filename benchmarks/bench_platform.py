"""Benchmark: the Stewart platform (issue 16), each figure next to a baseline measured in the same run.

1. `lyapkit dynamics stewart` as a whole process, against `python -c "import sympy"` (the floor every
   command pays). Target: < 3 s.
2. `lyapkit derive stiffness-jd --robot stewart` (milling contact, numeric gains, set point) as a whole
   process, against `lyapkit derive stiffness --robot planar2` (the serial-arm stiffness derivation).
   Target: < 3 s.
3. The milling run: stiffness-jd on the platform, the cutter along a 6 cm line in contact with the
   workpiece (depth spring 2e4 N/m, cutting damping 200 N s/m), 2 s, CVODES, compiled: `Simulator.run`
   once the closed loop is built and compiled (the build is reported apart). Baseline: the same loop
   in free motion (no environment). Target: the run < 1 s.
The certified workspace has its own benchmark (bench_workspace.py).

Run: python benchmarks/bench_platform.py [--repeat 5]
"""

from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import sys
import tempfile
import time

import numpy as np

ENV = "spring:K=diag(0,0,20000),x=0,0,0.72,B=diag(200,200,0)"


def _median(f, repeat):
    ts = []
    for _ in range(repeat):
        t = time.perf_counter()
        f()
        ts.append(time.perf_counter() - t)
    return statistics.median(ts)


def _process(args, env):
    def run():
        p = subprocess.run([sys.executable, *args], capture_output=True, text=True, env=env)
        if p.returncode not in (0, 1, 3):
            raise RuntimeError(f"{args}: exit {p.returncode}: {p.stderr[-400:]}")
    return run


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--repeat", type=int, default=5)
    args = ap.parse_args()
    env = dict(os.environ, LYAPKIT_CACHE_DIR=os.environ.get("LYAPKIT_CACHE_DIR") or tempfile.mkdtemp())
    cli = ["-m", "lyapkit.cli"]

    floor = _median(_process(["-c", "import sympy"], env), args.repeat)
    _process([*cli, "dynamics", "stewart"], env)()  # warm the disk caches
    dyn = _median(_process([*cli, "dynamics", "stewart"], env), args.repeat)
    print("1. lyapkit dynamics stewart (whole process)")
    print(f"   median {dyn:.3f} s; baseline python -c 'import sympy' {floor:.3f} s; ratio {dyn / floor:.2f}x "
          "(target < 3 s)")

    derive = [*cli, "derive", "stiffness-jd", "--robot", "stewart", "--environment", ENV, "--gain", "K_p=2000",
              "--gain", "K_v=400", "--target", "0,0,0.73"]
    base = [*cli, "derive", "stiffness", "--robot", "planar2", "--gain", "K_p=500", "--gain", "K_v=50",
            "--environment", "wall:normal=0,1,offset=0.4,k=1e4", "--target", "1.2,0.38"]
    d1 = _median(_process(derive, env), args.repeat)
    d0 = _median(_process(base, env), args.repeat)
    print("2. lyapkit derive stiffness-jd --robot stewart (milling contact; whole process)")
    print(f"   median {d1:.3f} s; baseline derive stiffness --robot planar2 {d0:.3f} s; ratio {d1 / d0:.2f}x "
          "(target < 3 s)")

    import lyapkit as lk
    from lyapkit.control import close_loop
    from lyapkit.simulate import ClosedLoopSystem, Simulator
    from lyapkit.simulate.reference import parse_task_target

    r = lk.load_robot("stewart")
    x0 = np.array([-0.03, 0, 0.52, 0, 0, 0] + [0] * 6)
    medians, builds = {}, {}
    for name, e in (("milling", ENV), ("free", None)):
        loop = close_loop(r, "stiffness-jd", {"K_p": "2000", "K_v": "400"}, environment=e, target="0.03,0,0.73")
        _, line = parse_task_target("line:from=-0.03,0,0.73,to=0.03,0,0.73,T=1.5", loop.task)
        t = time.perf_counter()
        system = ClosedLoopSystem(loop, reference=line)
        sim = Simulator(system)
        p = system.param_vector()
        sim.run(x0, p, 2.0)
        builds[name] = time.perf_counter() - t
        medians[name] = _median(lambda: sim.run(x0, p, 2.0), args.repeat)
    print("3. milling run: stiffness-jd on stewart, 2 s, CVODES, compiled")
    print(f"   in contact: median {medians['milling'] * 1e3:.4g} ms (build + compile + first run "
          f"{builds['milling']:.2f} s); baseline free motion {medians['free'] * 1e3:.4g} ms; ratio "
          f"{medians['milling'] / medians['free']:.2f}x (target < 1 s)")


if __name__ == "__main__":
    main()
