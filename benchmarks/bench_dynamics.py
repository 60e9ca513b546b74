"""Timing of lyapkit's dynamics derivation against baselines run at the same time.

Run on demand (it is not part of the test suite)::

    python benchmarks/bench_dynamics.py [--repeat 5] [--quick] [--cap 60]

Three parts, each printing medians and a ratio against a baseline measured
in the same run, on the same machine:

1. Planar n-link chains, n = 2..12 (``--max-n``), symbolic parameters (m_i, l_i, lc_i, I_i,
   g): ``lyapkit.derive_dynamics`` (exact polynomial D, Christoffel C, g;
   and the same call plus conversion to the sympy matrices ``.D``, ``.C``,
   ``.g``) against ``sympy.physics.mechanics.KanesMethod`` (mass matrix and
   forcing only; Kane gives no C). Also a sanity check that Kane's mass
   matrix and forcing agree numerically with lyapkit's D and -(C qd + g) at
   a random state of the 3-link chain.
2. PUMA 560 with numeric parameters: ``lyapkit.load_robot("puma560")``
   (TOML parsing and derivation), the derivation alone, and both with the
   sympy matrices, against a textbook sympy implementation on the same
   numeric DH table (world-frame Jacobians, Christoffel C by ``diff``,
   g = dP/dq, no ``simplify``), run in a subprocess under a time cap.
3. The ``lyapkit dynamics planar2``, ``puma560`` and Franka Panda (7 joints,
   fingers fixed, from ``example-robot-data``) processes against
   ``python -c "import sympy"``.

Every timed region starts from fresh objects, after
``sympy.core.cache.clear_cache()``; building the chains (lyapkit's ``Chain``,
Kane's frames, points and bodies) is outside the timed region. Calls whose
first run takes more than 4 s are repeated at most 3 times, more than 20 s
once; the number of runs behind every median is printed.
"""

from __future__ import annotations

import argparse
import gc
import json
import math
import os
import platform
import statistics
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import sympy as sp
from sympy.core.cache import clear_cache

# Slow calls get fewer repeats: (first-run seconds above which, max runs).
SLOW_RULES = ((20.0, 1), (4.0, 3))
SEED = 20240601
C_CHECK_ENTRIES = ((0, 1), (1, 2), (2, 4))  # entries of the textbook PUMA C compared with lyapkit's
HERE = Path(__file__).resolve()

TARGETS = {
    "planar6": 0.5,
    "planar8": 2.0,
    "puma560": 3.0,
    "cli_planar2": 2.0,
    "cli_panda7": 3.0,
}


# ---------------------------------------------------------------------------
# formatting and timing helpers
def sig3(x: float) -> str:
    """A duration with 3 significant digits, no exponent."""
    if x is None:
        return "-"
    if x == 0 or not math.isfinite(x):
        return f"{x:g}"
    y = float(f"{x:.3g}")  # round first: 9.996 -> 10.0, not 10.00
    decimals = max(0, 2 - int(math.floor(math.log10(abs(y)))))
    return f"{y:.{decimals}f}"


def ratio(a, b) -> str:
    if a is None or b is None or b == 0:
        return "-"
    return sig3(a / b)


def verdict(value, target) -> str:
    if value is None:
        return "not measured"
    return "met" if value <= target else "MISSED"


def runs_allowed(first: float, repeat: int) -> int:
    for limit, runs in SLOW_RULES:
        if first > limit:
            return min(repeat, runs)
    return repeat


def timed(setup, run, repeat):
    """Median of ``run(setup())`` per lap; ``run`` returns a tuple of times.

    ``setup`` builds fresh objects outside the timed region; the sympy
    cache is cleared and garbage collected just before every run.
    Returns (medians tuple, number of runs).
    """
    laps = []
    allowed = repeat
    while len(laps) < allowed:
        obj = setup()
        clear_cache()
        gc.collect()
        laps.append(run(obj))
        if len(laps) == 1:
            allowed = runs_allowed(max(laps[0]), repeat)
    return tuple(statistics.median(col) for col in zip(*laps)), len(laps)


# ---------------------------------------------------------------------------
# part 1: planar chains, lyapkit vs KanesMethod
def planar_chain(n):
    """Symbolic planar n-link chain in the vertical plane (gravity -y)."""
    from lyapkit.models.dh import DHRow, chain_from_dh

    g = sp.Symbol("g", real=True)
    params = {g: sp.Rational(981, 100)}
    rows = []
    for i in range(1, n + 1):
        m, l, lc, I = sp.symbols(f"m{i} l{i} lc{i} I{i}", real=True)
        params.update({m: 1, l: 1, lc: sp.Rational(1, 2), I: sp.Rational(1, 12)})
        rows.append(DHRow(a=l, mass=m, com=sp.Matrix([lc - l, 0, 0]), inertia=sp.diag(0, 0, I)))
    return chain_from_dh(f"planar{n}", rows, gravity=sp.Matrix([0, -g, 0]), params=params)


def kane_system(n):
    """The same planar chain for KanesMethod: frames, points, bodies, loads.

    Link i turns by q_i about z relative to link i-1; its centre of mass is
    lc_i along the link from joint i, its inertia I_i about z at the centre
    of mass. Same symbols (name and assumptions) as :func:`planar_chain`.
    """
    from sympy.physics.mechanics import Point, ReferenceFrame, RigidBody, dynamicsymbols, inertia

    g = sp.Symbol("g", real=True)
    q = dynamicsymbols(f"q1:{n + 1}")
    u = dynamicsymbols(f"u1:{n + 1}")
    N = ReferenceFrame("N")
    O = Point("O")
    O.set_vel(N, 0)
    frame, joint = N, O
    bodies, loads, kd = [], [], []
    for i in range(1, n + 1):
        m, l, lc, I = sp.symbols(f"m{i} l{i} lc{i} I{i}", real=True)
        A = ReferenceFrame(f"A{i}")
        A.orient_axis(frame, frame.z, q[i - 1])
        A.set_ang_vel(frame, u[i - 1] * frame.z)
        G = joint.locatenew(f"G{i}", lc * A.x)
        G.v2pt_theory(joint, N, A)
        P = joint.locatenew(f"P{i}", l * A.x)
        P.v2pt_theory(joint, N, A)
        bodies.append(RigidBody(f"B{i}", G, A, m, (inertia(A, 0, 0, I), G)))
        loads.append((G, -m * g * N.y))
        kd.append(q[i - 1].diff() - u[i - 1])
        frame, joint = A, P
    return {"N": N, "q": q, "u": u, "kd": kd, "bodies": bodies, "loads": loads}


def run_kane(s):
    """KanesMethod equations, mass matrix and forcing (the timed region)."""
    from sympy.physics.mechanics import KanesMethod

    t0 = time.perf_counter()
    kane = KanesMethod(s["N"], q_ind=s["q"], u_ind=s["u"], kd_eqs=s["kd"])
    kane.kanes_equations(s["bodies"], s["loads"])
    M, F = kane.mass_matrix, kane.forcing
    t1 = time.perf_counter()
    s["M"], s["F"] = M, F
    return (t1 - t0,)


def run_lyapkit(chain):
    """derive_dynamics, then the sympy matrices (two laps of one call)."""
    from lyapkit import derive_dynamics

    t0 = time.perf_counter()
    robot = derive_dynamics(chain, symbolic=True)
    t1 = time.perf_counter()
    robot.D, robot.C, robot.g  # noqa: B018 - building the lazy matrices is what is timed
    t2 = time.perf_counter()
    return (t1 - t0, t2 - t0)


def run_lyapkit_poly(chain):
    from lyapkit import derive_dynamics

    t0 = time.perf_counter()
    derive_dynamics(chain, symbolic=True)
    return (time.perf_counter() - t0,)


def kane_check(n=3):
    """Max |M_kane - D_lyapkit| and |F_kane + C qd + g| at a random state."""
    from sympy.physics.mechanics import msubs

    from lyapkit import derive_dynamics

    chain = planar_chain(n)
    robot = derive_dynamics(chain, symbolic=True)
    s = kane_system(n)
    run_kane(s)
    rng = np.random.default_rng(SEED)
    qv = rng.uniform(-np.pi, np.pi, n)
    uv = rng.uniform(-1, 1, n)
    point = {**dict(zip(s["q"], map(sp.Float, qv))), **dict(zip(s["u"], map(sp.Float, uv)))}
    M = np.array(msubs(s["M"], chain.params, point).evalf(), dtype=float)
    F = np.array(msubs(s["F"], chain.params, point).evalf(), dtype=float).ravel()
    ev = robot.evaluate(list(qv), list(uv))
    return {
        "q": qv, "qd": uv,
        "dM": float(np.abs(M - ev["D"]).max()),
        "dF": float(np.abs(F + ev["Cqd"] + ev["g"]).max()),
        "scale_M": float(np.abs(ev["D"]).max()),
        "scale_F": float(np.abs(ev["Cqd"] + ev["g"]).max()),
    }


def part_planar(args):
    print("1. Planar n-link chains, symbolic parameters (m_i, l_i, lc_i, I_i, g)")
    print("   lyapkit  = derive_dynamics(chain, symbolic=True): exact polynomial D, Christoffel C, g")
    print("   +sympy   = the same call plus building the sympy matrices .D, .C, .g")
    print("   Kane     = KanesMethod(...).kanes_equations(bodies, loads) + .mass_matrix + .forcing")
    print("              (mass matrix and forcing only: Kane gives no C)")
    kane_max = 6 if args.quick else args.max_n
    full_max = 6 if args.quick else args.max_n
    # Warm up imports and lazily initialised sympy machinery, untimed, for both.
    run_lyapkit(planar_chain(2))
    run_kane(kane_system(2))
    header = (f"   {'n':>2}  {'lyapkit (s)':>11}  {'+sympy (s)':>10}  {'Kane (s)':>9}  "
              f"{'Kane/lyapkit':>12}  {'Kane/+sympy':>11}  runs (lk, Kane)")
    print()
    print(header)
    print("   " + "-" * (len(header) - 3))
    rows = {}
    for n in range(2, args.max_n + 1):
        if n <= full_max:
            (t_poly, t_full), runs_l = timed(lambda n=n: planar_chain(n), run_lyapkit, args.repeat)
        else:
            (t_poly,), runs_l = timed(lambda n=n: planar_chain(n), run_lyapkit_poly, args.repeat)
            t_full = None
        if n <= kane_max:
            (t_kane,), runs_k = timed(lambda n=n: kane_system(n), run_kane, args.repeat)
        else:
            t_kane, runs_k = None, 0
        rows[n] = (t_poly, t_full, t_kane)
        full_s = sig3(t_full) if t_full is not None else "skipped"
        kane_s = sig3(t_kane) if t_kane is not None else "skipped"
        print(f"   {n:>2}  {sig3(t_poly):>11}  {full_s:>10}  {kane_s:>9}  {ratio(t_kane, t_poly):>12}  "
              f"{ratio(t_kane, t_full):>11}  {runs_l}, {runs_k if runs_k else '-'}", flush=True)
    print()
    print(f"   medians of --repeat {args.repeat} runs; calls whose first run exceeds 4 s get at most 3 runs")
    print("   (more than 20 s: one run), see the runs column.")
    if args.quick:
        print("   --quick: Kane and the +sympy column stop at n = 6.")
    chk = kane_check(3)
    print()
    print("   Sanity check, n = 3, default parameter values, random state "
          f"q = [{', '.join(f'{v:.3f}' for v in chk['q'])}], qd = [{', '.join(f'{v:.3f}' for v in chk['qd'])}]:")
    print(f"   max |M_Kane - D_lyapkit|          = {chk['dM']:.2e}   (max |D| = {chk['scale_M']:.3g})")
    print(f"   max |F_Kane + (C qd + g)_lyapkit| = {chk['dF']:.2e}   (max |C qd + g| = {chk['scale_F']:.3g})")
    return rows, chk


# ---------------------------------------------------------------------------
# part 2: PUMA 560, lyapkit vs a textbook sympy derivation
def textbook_table():
    """The PUMA 560 DH table with numeric parameters, as plain sympy data."""
    from lyapkit.models import load_chain

    chain = load_chain("puma560")
    vals = chain.params

    def num(x):
        v = sp.sympify(x).subs(vals)
        return sp.Matrix(v) if isinstance(v, sp.MatrixBase) else v

    links = [{"before": num(b.before), "after": num(b.after), "offset": num(b.offset),
              "mass": num(b.mass), "com": num(b.com), "inertia": num(b.inertia),
              "J": num(b.reflected_inertia)} for b in chain.bodies]
    return links, num(chain.gravity)


def textbook_dynamics(links, gravity, report):
    """A student's direct sympy derivation (no simplify), stage by stage.

    Body frame i: T_i = T_{i-1} before_i Rz(q_i + offset_i) after_i.
    D = sum m Jv^T Jv + Jw^T R I R^T Jw + diag(J) with world-frame Jacobians
    of the centres of mass; g = dP/dq, P = -sum m g0 . p_c; Christoffel
    c_kj = sum_i 1/2 (dD_kj/dq_i + dD_ki/dq_j - dD_ij/dq_k) qd_i.
    """
    n = len(links)
    q = sp.symbols(f"q1:{n + 1}", real=True)
    qd = sp.symbols(f"qd1:{n + 1}", real=True)
    t0 = time.perf_counter()
    T = sp.eye(4)
    frames, axes = [], []
    for i, L in enumerate(links):
        Tj = T * L["before"]
        axes.append(Tj[:3, 2])
        th = q[i] + L["offset"]
        c, s = sp.cos(th), sp.sin(th)
        Rz = sp.Matrix([[c, -s, 0, 0], [s, c, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]])
        T = Tj * Rz * L["after"]
        frames.append(T)
    D = sp.zeros(n, n)
    P = sp.Integer(0)
    for i, L in enumerate(links):
        R, p = frames[i][:3, :3], frames[i][:3, 3]
        pc = R * L["com"] + p
        Jv = pc.jacobian(q)
        Jw = sp.zeros(3, n)
        for j in range(i + 1):
            Jw[:, j] = axes[j]
        D += L["mass"] * Jv.T * Jv + Jw.T * R * L["inertia"] * R.T * Jw
        P += -L["mass"] * (gravity.T * pc)[0]
    for i, L in enumerate(links):
        D[i, i] += L["J"]
    report("D", time.perf_counter() - t0)
    g = sp.Matrix([P.diff(qk) for qk in q])
    report("D+g", time.perf_counter() - t0)
    dD = [D.diff(qk) for qk in q]
    C = sp.zeros(n, n)
    for k in range(n):
        for j in range(n):
            C[k, j] = sum((sp.Rational(1, 2) * (dD[i][k, j] + dD[j][k, i] - dD[k][i, j]) * qd[i]
                           for i in range(n)), sp.Integer(0))
    report("D+g+C", time.perf_counter() - t0)
    return q, qd, D, C, g


def worker_textbook(seed):
    """Subprocess entry: time the textbook derivation, then print a check point."""
    def report(stage, t):
        print(json.dumps({"stage": stage, "t": t}), flush=True)

    links, gravity = textbook_table()
    clear_cache()
    gc.collect()
    q, qd, D, C, g = textbook_dynamics(links, gravity, report)
    rng = np.random.default_rng(seed)
    qv, qdv = rng.uniform(-np.pi, np.pi, len(q)), rng.uniform(-1, 1, len(q))
    # Substituting floats into the unsimplified trees is slow (about 1.5 s per
    # entry of C, minutes for lambdify), so the check takes D, g and a few
    # entries of C.
    point = {**dict(zip(q, map(sp.Float, qv))), **dict(zip(qd, map(sp.Float, qdv)))}
    Dn = np.array(D.xreplace(point), dtype=float)
    gn = np.array(g.xreplace(point), dtype=float).ravel()
    Cn = {f"{k},{j}": float(C[k, j].xreplace(point)) for k, j in C_CHECK_ENTRIES}
    print(json.dumps({"check": {"q": list(qv), "qd": list(qdv), "D": Dn.tolist(), "g": gn.tolist(),
                                "C": Cn}}), flush=True)


def run_textbook_subprocess(cap, seed):
    """One textbook run in a fresh interpreter; stage times, check, capped flag."""
    cmd = [sys.executable, str(HERE), "--worker", "textbook-puma560", "--seed", str(seed)]
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    capped = False
    try:
        # the cap applies to the timed derivation; allow time for start-up and the check
        out, err = proc.communicate(timeout=cap + 20)
    except subprocess.TimeoutExpired:
        proc.kill()
        out, err = proc.communicate()
        capped = True
    stages, check = {}, None
    for line in out.splitlines():
        rec = json.loads(line)
        if "stage" in rec:
            stages[rec["stage"]] = rec["t"]
        elif "check" in rec:
            check = rec["check"]
    if not capped and proc.returncode != 0:
        raise RuntimeError(f"textbook baseline failed (exit {proc.returncode}):\n{err}")
    # killed during the numeric check after a complete derivation: not capped
    capped = "D+g+C" not in stages
    return stages, check, capped


def part_puma(args):
    import lyapkit
    from lyapkit import derive_dynamics
    from lyapkit.models import load_chain
    from lyapkit.models.library import builtin_chain

    print("2. PUMA 560, numeric parameters (Corke's RTB values)")

    def fresh_chain():
        builtin_chain.cache_clear()  # the built-in chain is lru_cached; time the TOML parsing too
        return None

    def load_only(_):
        t0 = time.perf_counter()
        robot = lyapkit.load_robot("puma560")
        t1 = time.perf_counter()
        robot.D, robot.C, robot.g  # noqa: B018
        return (t1 - t0, time.perf_counter() - t0)

    def derive_only(chain):
        t0 = time.perf_counter()
        robot = derive_dynamics(chain)
        t1 = time.perf_counter()
        robot.D, robot.C, robot.g  # noqa: B018
        return (t1 - t0, time.perf_counter() - t0)

    def setup_chain():
        builtin_chain.cache_clear()
        return load_chain("puma560")

    lyapkit.load_robot("puma560")  # warm-up, untimed
    (t_load, t_load_full), r_load = timed(fresh_chain, load_only, args.repeat)
    (t_der, t_der_full), r_der = timed(setup_chain, derive_only, args.repeat)

    # textbook baseline: one subprocess per run, same rule for slow calls
    runs, check, capped = [], None, False
    allowed = 1 if args.quick else args.repeat
    while len(runs) < allowed:
        stages, chk, capped = run_textbook_subprocess(args.cap, SEED)
        check = check or chk
        runs.append(stages)
        if capped:
            break
        if len(runs) == 1:
            allowed = runs_allowed(stages["D+g+C"], allowed)

    def med(key):
        vals = [r[key] for r in runs if key in r]
        return statistics.median(vals) if vals else None

    t_tD, t_tDg, t_tall = med("D"), med("D+g"), med("D+g+C")
    print()
    w = 58
    print(f"   {'what':<{w}} {'median (s)':>10}  runs")
    print("   " + "-" * (w + 18))
    nruns = len(runs)
    table = [
        ('lyapkit.load_robot("puma560") (TOML + exact polynomials)', sig3(t_load), r_load),
        ("  ... then .D, .C, .g as sympy matrices", sig3(t_load_full), r_load),
        ("derive_dynamics(chain) (exact polynomials)", sig3(t_der), r_der),
        ("  ... then .D, .C, .g as sympy matrices", sig3(t_der_full), r_der),
        ("textbook sympy, D only", sig3(t_tD), nruns),
        ("textbook sympy, D and g", sig3(t_tDg), nruns),
    ]
    label = "textbook sympy, D, C (Christoffel by diff) and g"
    if capped:
        done = runs[-1]
        last = max(done, key=done.get) if done else None
        where = f"; finished stage: {last} in {sig3(done[last])} s" if last else ""
        table.append((label, f"> {sig3(args.cap)}", f"{nruns}  (capped by --cap{where})"))
    else:
        table.append((label, sig3(t_tall), nruns))
    for what, value, nr in table:
        print(f"   {what:<{w}} {value:>10}  {nr}")
    print()
    print("   textbook = world-frame Jacobians, D = sum m Jv^T Jv + Jw^T R I R^T Jw + diag(Jm G^2),")
    print("              g = dP/dq, C from Christoffel symbols with diff, no simplify; fresh interpreter")
    print(f"              per run, derivation timed inside it; killed after about {sig3(args.cap)} s (--cap).")
    ratios = {}
    if not capped and t_tall is not None:
        ratios = {"vs_full": t_tall / t_der_full, "vs_poly": t_tall / t_der}
        print(f"   ratio textbook / lyapkit: {ratio(t_tall, t_der_full)} (vs derive + sympy matrices), "
              f"{ratio(t_tall, t_der)} (vs exact polynomials)")
    else:
        print(f"   ratio textbook / lyapkit: > {ratio(args.cap, t_der_full)} (vs derive + sympy matrices), "
              f"> {ratio(args.cap, t_der)} (vs exact polynomials)")
    if t_tD is not None:
        print(f"   textbook D alone / lyapkit complete (derive + matrices): {ratio(t_tD, t_der_full)}")
    if check is not None:
        robot = lyapkit.load_robot("puma560")
        ev = robot.evaluate(check["q"], check["qd"])
        dD = float(np.abs(np.array(check["D"]) - ev["D"]).max())
        dC = max(abs(v - ev["C"][tuple(map(int, kj.split(",")))]) for kj, v in check["C"].items())
        dg = float(np.abs(np.array(check["g"]) - ev["g"]).max())
        entries = ", ".join(f"C[{k + 1},{j + 1}]" for k, j in C_CHECK_ENTRIES)
        print("   sanity check at a random state (q, qd), textbook vs lyapkit:")
        print(f"   max |D diff| = {dD:.2e} (max |D| = {np.abs(ev['D']).max():.3g}), "
              f"max |g diff| = {dg:.2e} (max |g| = {np.abs(ev['g']).max():.3g}), "
              f"max |C diff| over {entries} = {dC:.2e}")
    return {"load": t_load, "load_full": t_load_full, "derive": t_der, "derive_full": t_der_full,
            "textbook": None if capped else t_tall, "capped": capped, **ratios}


# ---------------------------------------------------------------------------
# part 3: whole processes
def run_process(cmd, repeat):
    times, codes = [], set()
    for _ in range(repeat):
        t0 = time.perf_counter()
        proc = subprocess.run(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
        times.append(time.perf_counter() - t0)
        codes.add(proc.returncode)
        if proc.returncode not in (0, 1, 3):  # 1/3: a check fails / inconclusive, still a full run
            raise RuntimeError(f"{' '.join(cmd)} failed (exit {proc.returncode}):\n{proc.stderr}")
    return statistics.median(times), codes


def part_cli(args):
    print("3. Whole processes (wall clock, subprocess; stdout discarded)")
    py = sys.executable
    cases = [
        ("python -c \"import sympy\"  (baseline)", [py, "-c", "import sympy"]),
        ("python -c \"import lyapkit\"", [py, "-c", "import lyapkit"]),
        ("lyapkit dynamics planar2", [py, "-m", "lyapkit.cli", "dynamics", "planar2"]),
        ("lyapkit dynamics puma560", [py, "-m", "lyapkit.cli", "dynamics", "puma560"]),
    ]
    import tempfile

    from bench_bounds import _urdf  # the Panda URDF of example-robot-data with the fingers fixed (7 joints)

    panda = _urdf("panda", tempfile.mkdtemp())
    if panda is not None:
        cases.append(("lyapkit dynamics panda7.urdf", [py, "-m", "lyapkit.cli", "dynamics", panda]))
    run_process(cases[0][1], 1)  # warm the file system cache, untimed
    out = {}
    print()
    w = 40
    print(f"   {'process':<{w}} {'median (s)':>10}  {'/ import sympy':>14}  exit codes")
    print("   " + "-" * (w + 40))
    base = None
    for label, cmd in cases:
        t, codes = run_process(cmd, args.repeat)
        base = base or t
        out[label] = t
        print(f"   {label:<{w}} {sig3(t):>10}  {ratio(t, base):>14}  {sorted(codes)}", flush=True)
    print()
    print(f"   medians of {args.repeat} runs each; `lyapkit dynamics` runs the structural checks by default;")
    print(f"   command: {Path(py).name} -m lyapkit.cli dynamics ROBOT")
    return {"import_sympy": base, "planar2": out["lyapkit dynamics planar2"],
            "puma560": out["lyapkit dynamics puma560"], "panda7": out.get("lyapkit dynamics panda7.urdf")}


# ---------------------------------------------------------------------------
def machine_info():
    import flint

    import lyapkit

    cpu = platform.processor() or ""
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    try:
        avail = len(os.sched_getaffinity(0))
    except AttributeError:
        avail = os.cpu_count()
    try:
        commit = subprocess.run(["git", "-C", str(HERE.parent), "rev-parse", "--short", "HEAD"],
                                capture_output=True, text=True, check=True).stdout.strip()
        changed = subprocess.run(["git", "-C", str(HERE.parent), "diff", "--name-only", "HEAD", "--", "lyapkit"],
                                 capture_output=True, text=True, check=True).stdout.split()
        if changed:
            commit += f" + uncommitted changes to {len(changed)} file(s) under lyapkit/"
    except (OSError, subprocess.CalledProcessError):
        commit = "unknown"
    print("Machine")
    print(f"   python {platform.python_version()} ({platform.python_implementation()}), {platform.platform()}")
    print(f"   cpu count {os.cpu_count()} (available to this process: {avail}); {cpu}")
    if hasattr(os, "getloadavg"):
        print(f"   load average at start (1, 5, 15 min): {', '.join(f'{x:.2f}' for x in os.getloadavg())}")
    print(f"   sympy {sp.__version__}, python-flint {flint.__version__}, numpy {np.__version__}, "
          f"lyapkit {lyapkit.__version__} (commit {commit})")


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--repeat", type=int, default=5, help="runs per measurement (median reported; default 5)")
    ap.add_argument("--quick", action="store_true",
                    help="Kane and the +sympy-matrices column stop at n = 6; textbook baseline run once")
    ap.add_argument("--max-n", type=int, default=12, choices=range(8, 13), metavar="N",
                    help="longest planar chain (8..12; default 12, whose Kane run alone takes 30-45 s)")
    ap.add_argument("--cap", type=float, default=60.0,
                    help="time cap in seconds for the textbook PUMA 560 baseline (default 60)")
    ap.add_argument("--worker", help=argparse.SUPPRESS)
    ap.add_argument("--seed", type=int, default=SEED, help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.worker == "textbook-puma560":
        worker_textbook(args.seed)
        return 0
    if args.repeat < 1:
        ap.error("--repeat must be at least 1")

    t_start = time.perf_counter()
    print("lyapkit dynamics benchmark" + ("  (--quick)" if args.quick else ""))
    print()
    machine_info()
    print()
    planar, _ = part_planar(args)
    print()
    puma = part_puma(args)
    print()
    cli = part_cli(args)
    print()
    print("Targets")
    p6, p8 = planar[6], planar[8]
    print(f"   puma560 complete D, C, g <= {TARGETS['puma560']:g} s: derive + sympy matrices "
          f"{sig3(puma['derive_full'])} s {verdict(puma['derive_full'], TARGETS['puma560'])}; "
          f"load_robot + sympy matrices {sig3(puma['load_full'])} s {verdict(puma['load_full'], TARGETS['puma560'])}"
          f" (exact polynomials alone: {sig3(puma['derive'])} s)")
    ahead = [n for n, row in planar.items() if n >= 8 and row[1] is not None and row[2] is not None]
    if ahead:
        behind = [n for n in ahead if planar[n][1] >= planar[n][2]]
        print(f"   planar n = 8..{max(ahead)}, +sympy ahead of Kane at every n (issue 15): "
              + ("met" if not behind else f"NOT met at n = {', '.join(map(str, behind))}")
              + " (" + ", ".join(f"n={n}: {sig3(planar[n][1])} s vs {sig3(planar[n][2])} s" for n in ahead) + ")")
    for n, row in ((6, p6), (8, p8)):
        tgt = TARGETS[f"planar{n}"]
        full = f"{sig3(row[1])} s {verdict(row[1], tgt)}" if row[1] is not None else "not measured (--quick)"
        print(f"   planar n = {n} <= {tgt:g} s: exact polynomials {sig3(row[0])} s {verdict(row[0], tgt)}; "
              f"with sympy matrices {full}")
    print(f"   `lyapkit dynamics planar2` whole process <= {TARGETS['cli_planar2']:g} s: "
          f"{sig3(cli['planar2'])} s {verdict(cli['planar2'], TARGETS['cli_planar2'])} "
          f"(python -c 'import sympy' alone: {sig3(cli['import_sympy'])} s)")
    if cli["panda7"] is not None:
        print(f"   `lyapkit dynamics panda7.urdf` whole process <= {TARGETS['cli_panda7']:g} s (issue 15): "
              f"{sig3(cli['panda7'])} s {verdict(cli['panda7'], TARGETS['cli_panda7'])}")
    print()
    if hasattr(os, "getloadavg"):
        print(f"Load average at end (1, 5, 15 min): {', '.join(f'{x:.2f}' for x in os.getloadavg())}")
    print(f"Total benchmark wall time: {sig3(time.perf_counter() - t_start)} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
