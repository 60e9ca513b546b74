"""Benchmark: closed-loop simulation (issue 5), each figure next to its baseline from the same run.

1. planar2, Li-Slotine (Kd = 50, Lambda = 5), sine reference, 10 s, sampled control at 1 kHz
   (zero-order hold). lyapkit: the compiled RK4/ZOH run (`Simulator.run`; the one-time build
   and compile are reported apart). Baseline: what a student writes, `sympy.lambdify` of the law,
   D and C qd + g, then for each 1 ms sample u = law(t_k, x_k) and `scipy.integrate.solve_ivp`
   (RK45, rtol 1e-8) over the sample with u held. Target: >= 50x faster.
2. 1,000 such runs as one batch (CasADi map, OpenMP on the cores), output every 10 ms.
   Target: <= 1 s on 2 cores. Baseline: 1,000 x the single compiled run.
3. puma560, the closed-loop right-hand side (Li-Slotine law + forward dynamics), compiled,
   one call through zero-copy buffers. Baseline: Pinocchio's `aba` (forward dynamics only)
   called from Python, if `pin` is installed. Target: <= 2 us.
4. `lyapkit simulate li-slotine --robot planar2 --gain Kd=50 --gain Lambda=5` as a whole process
   (compiled code and bounds cached), against `python -c "import sympy"`. Target: <= 4 s.
5. planar2, stiffness control (K_p = diag(500, 500), K_v = diag(50, 50)), 10 s from rest at
   q = (0.5, 0.5) to x_d = (1.2, 0.38), in contact with the wall y = 0.4 (k = 1e4; CVODES, the
   default). Baseline: the same loop in free motion (no environment), same integrator and start.
   Target: contact within 10x of free motion.

Run: python benchmarks/bench_simulate.py [--repeat 5] [--baseline-repeat 1] [--only contact]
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


def _median(f, repeat):
    ts = []
    for _ in range(repeat):
        t = time.perf_counter()
        f()
        ts.append(time.perf_counter() - t)
    return statistics.median(ts)


def student_baseline(duration=10.0, rate=1000.0):
    """sympy.lambdify + solve_ivp per sample with the torque held (returns the final state)."""
    import sympy as sp
    from scipy.integrate import solve_ivp

    import lyapkit as lk
    from lyapkit.control import close_loop
    from lyapkit.simulate.translate import sine_trajectory, sympy_law

    r = lk.load_robot("planar2")
    loop = close_loop(r, "li-slotine", {"Kd": "50", "Lambda": "5"})
    traj = sine_trajectory(2)
    p = r.params
    u_f = sp.lambdify([traj[0], *r.q, *r.qd], sympy_law(loop, traj), "numpy")
    D_f = sp.lambdify(r.q, r.D.subs(p), "numpy")
    h_f = sp.lambdify([*r.q, *r.qd], ((r.C + r.B) * sp.Matrix(r.qd) + r.g).subs(p), "numpy")

    def run():
        x = np.zeros(4)
        T = 1.0 / rate
        for k in range(int(round(duration * rate))):
            u = np.array(u_f(k * T, *x), float).ravel()

            def f(t, y, u=u):
                qdd = np.linalg.solve(np.array(D_f(y[0], y[1]), float), u - np.array(h_f(*y), float).ravel())
                return np.concatenate([y[2:], qdd])

            x = solve_ivp(f, (k * T, (k + 1) * T), x, rtol=1e-8, atol=1e-10).y[:, -1]
        return x

    return run


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--baseline-repeat", type=int, default=1)
    ap.add_argument("--only", choices=["contact"], default=None, help="Run only benchmark 5 (contact).")
    args = ap.parse_args()
    cache = tempfile.mkdtemp(prefix="lyapkit-bench-")
    os.environ["LYAPKIT_CACHE_DIR"] = cache
    if args.only == "contact":
        return contact_benchmark(args.repeat)

    import lyapkit as lk
    from lyapkit.control import close_loop
    from lyapkit.simulate import ClosedLoopSystem, Simulator

    r = lk.load_robot("planar2")
    loop = close_loop(r, "li-slotine", {"Kd": "50", "Lambda": "5"})
    t = time.perf_counter()
    system = ClosedLoopSystem(loop)
    sim = Simulator(system, rate=1000)
    build = time.perf_counter() - t
    p = system.param_vector()
    x0 = np.zeros(4)
    ours = _median(lambda: sim.run(x0, p, 10.0), args.repeat)
    base_run = student_baseline()
    base = _median(base_run, args.baseline_repeat)
    xb = base_run()
    xo = sim.run(x0, p, 10.0).x[-1, 0]
    print("1. planar2 Li-Slotine, 10 s, ZOH at 1 kHz")
    print(f"   lyapkit compiled RK4/ZOH: median {ours * 1e3:.3g} ms ({sim.note}); build + compile {build:.3g} s")
    print(f"   baseline lambdify + solve_ivp per sample: median {base:.3g} s")
    print(f"   ratio baseline / lyapkit: {base / ours:.0f}x (target >= 50x); "
          f"final states differ by {np.abs(xb - xo).max():.2g}")

    B = 1000
    rng = np.random.default_rng(0)
    X0 = np.hstack([rng.uniform(-0.5, 0.5, (B, 2)), np.zeros((B, 2))])
    t = time.perf_counter()
    simB = Simulator(system, rate=1000, batch=B, output_step=0.01)
    buildB = time.perf_counter() - t
    batch = _median(lambda: simB.run(X0, p, 10.0), args.repeat)
    single = Simulator(system, rate=1000, output_step=0.01)
    one = _median(lambda: single.run(X0[0], p, 10.0), args.repeat)
    print(f"2. 1,000 runs as one batch (output 100 Hz): median {batch:.3g} s (target <= 1 s on "
          f"{os.cpu_count()} cores); build + compile {buildB:.3g} s")
    print(f"   baseline 1,000 x one compiled run ({one * 1e3:.3g} ms): {B * one:.3g} s; ratio {B * one / batch:.2f}x")

    puma = lk.load_robot("puma560")
    ploop = close_loop(puma, "li-slotine", {"Kd": "50", "Lambda": "5"})
    psys = ClosedLoopSystem(ploop)
    from lyapkit.simulate.compile import compiled

    f, ok, note = compiled(psys.ode)
    buf, trigger = f.buffer()
    tt, x, pp, out = np.array([0.3]), rng.uniform(-1, 1, 12), psys.param_vector(), np.zeros(12)
    for i, a in enumerate((tt, x, pp)):
        buf.set_arg(i, memoryview(a))
    buf.set_res(0, memoryview(out))
    N = 200000

    def calls():
        for _ in range(N):
            trigger()

    per = _median(calls, args.repeat) / N
    print(f"3. puma560 closed-loop RHS ({psys.ode.n_instructions()} SX instructions, {note}):")
    print(f"   one buffer call: median {per * 1e6:.3g} us (target <= 2 us)")
    try:
        import pinocchio as pin

        model = pin.buildSampleModelManipulator()
        data = model.createData()
        q, v, tau = (rng.uniform(-1, 1, model.nq), rng.uniform(-1, 1, model.nv), rng.uniform(-1, 1, model.nv))

        def aba():
            for _ in range(N // 4):
                pin.aba(model, data, q, v, tau)

        pa = _median(aba, args.repeat) / (N // 4)
        print(f"   baseline pin.aba (6-DOF sample manipulator, forward dynamics only) from Python: {pa * 1e6:.3g} us; "
              f"ratio aba / lyapkit {pa / per:.2f}")
    except ImportError:
        print("   baseline pin.aba: pinocchio not installed")

    env = dict(os.environ, LYAPKIT_CACHE_DIR=cache)
    cmd = [sys.executable, "-m", "lyapkit.cli", "simulate", "li-slotine", "--robot", "planar2", "--gain", "Kd=50",
           "--gain", "Lambda=5"]
    subprocess.run(cmd, env=env, capture_output=True, check=False)  # fill the caches (bounds, compiled code)

    def proc(c):
        return lambda: subprocess.run(c, env=env, capture_output=True, check=False)

    whole = _median(proc(cmd), args.repeat)
    floor = _median(proc([sys.executable, "-c", "import sympy"]), args.repeat)
    print(f"4. `lyapkit simulate li-slotine --robot planar2` whole process: median {whole:.3g} s (target <= 4 s); "
          f"`python -c 'import sympy'` {floor:.3g} s; ratio {whole / floor:.2f}")

    contact_benchmark(args.repeat)


def contact_benchmark(repeat):
    """5. a 10 s contact run (wall k = 1e4) against the same loop in free motion, CVODES, compiled."""
    import lyapkit as lk
    from lyapkit.control import close_loop
    from lyapkit.simulate import ClosedLoopSystem, Simulator

    r = lk.load_robot("planar2")
    gains = {"Kp": "diag(500,500)", "Kv": "diag(50,50)"}
    x0 = np.array([0.5, 0.5, 0.0, 0.0])
    medians, notes = {}, {}
    for name, env in (("contact", "wall:normal=0,1,offset=0.4,k=1e4"), ("free", None)):
        loop = close_loop(r, "stiffness", gains, environment=env, target="1.2,0.38")
        system = ClosedLoopSystem(loop)
        sim = Simulator(system)
        p = system.param_vector()
        sim.run(x0, p, 10.0)  # build the integrator once
        medians[name] = _median(lambda: sim.run(x0, p, 10.0), repeat)
        notes[name] = sim.note
    print("5. planar2 stiffness control, 10 s, CVODES (reltol 1e-10), output every 1 ms")
    print(f"   in contact with the wall y = 0.4 (k = 1e4): median {medians['contact'] * 1e3:.3g} ms ({notes['contact']})")
    print(f"   baseline free motion (no environment): median {medians['free'] * 1e3:.3g} ms")
    print(f"   ratio contact / free: {medians['contact'] / medians['free']:.2f}x (target <= 10x)")


if __name__ == "__main__":
    main()
