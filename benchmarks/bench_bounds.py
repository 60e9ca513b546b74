"""Benchmark: certified D(q) bounds (issue 15): search, recheck, tightness; k_g, k_c; numeric evaluation.

For planar2, planar3, puma560, the UR5 and the Panda with its fingers fixed (example-robot-data's URDFs),
in one process each (fresh enclosures):

* the search (`inertia_bounds`, its default budget of boxes) and the recheck of its stored partitions
  (`check_inertia_partition`) with the ratio recheck / search (on the baseline tree too);
* the certified d_min, d_max against the extremes seen (percent beyond them), the boxes and leaves;
* the certified k_g and k_c against their sampled maxima, and the time each takes (the norm searches of
  issue 15, the spectrum search of dg/dq, the coefficient sums); k_g and its time on the baseline tree too;
* `Manipulator.evaluate` at a float state (compiled CasADi) against the exact path at the same state, and
  the batched evaluation per state.

With ``--baseline DIR`` (an earlier lyapkit tree, e.g. ``git worktree add /tmp/before 4b3d0f1``) the same
search runs on that tree in a subprocess, so before and after come from one run on one machine.

Run: python benchmarks/bench_bounds.py [--robots planar3,ur5] [--baseline DIR]
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
ERD = "cmeel.prefix/share/example-robot-data/robots"


def _urdf(name, tmp):
    base = next((Path(p) / ERD for p in sys.path if (Path(p) / ERD).is_dir()), None)
    if base is None:
        return None
    if name == "ur5":
        return str(base / "ur_description/urdf/ur5_robot.urdf")
    if name == "panda9":  # the stock URDF: two prismatic fingers
        return str(base / "panda_description/urdf/panda.urdf")
    text = (base / "panda_description/urdf/panda.urdf").read_text()
    for j in ("panda_finger_joint1", "panda_finger_joint2"):
        text = text.replace(f'<joint name="{j}" type="prismatic">', f'<joint name="{j}" type="fixed">')
    path = Path(tmp) / "panda7.urdf"
    path.write_text(text.replace('<mimic joint="panda_finger_joint1"/>', ""))
    return str(path)



def robot_sources(names):
    """(name, what `load_robot` and the CLI take) for each name of a comma-separated list: example-robot-data's
    URDFs for ur5, panda7 (fingers fixed) and panda9 where it is installed (a line says which are skipped), the
    built-ins by name."""
    tmp = tempfile.mkdtemp()
    for name in names.split(","):
        src = _urdf(name, tmp) if name in ("ur5", "panda7", "panda9") else name
        if src is None:
            print(f"{name}: example-robot-data not found, skipped")
            continue
        yield name, src

WORKER = r"""
import json, sys, time
import lyapkit as lk
from lyapkit.certify import bounds as B
r = lk.load_robot(sys.argv[1])
t = time.perf_counter()
b = B.inertia_bounds(r)
t = time.perf_counter() - t
t2 = time.perf_counter()
ok, _ = B.check_inertia_partition(r, b["d_min"], b["d_max"], b["partition"])
t2 = time.perf_counter() - t2
from lyapkit.certify import norms as N
t3 = time.perf_counter()
kg, _ = N.gravity_gradient_k(r)
t3 = time.perf_counter() - t3
print(json.dumps({"search": t, "recheck": t2, "holds": ok, "d_min": float(b["d_min"]), "d_max": float(b["d_max"]),
                  "d_min_seen": b["d_min_seen"], "d_max_seen": b["d_max_seen"], "boxes": b["boxes"],
                  "k_g": float(kg), "t_kg": t3}))
"""


def _pct(cert, seen, upper):
    return 100 * ((cert - seen) / seen if upper else (seen - cert) / seen)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--robots", default="planar2,planar3,puma560,ur5,panda7")
    ap.add_argument("--baseline", type=Path, default=None)
    args = ap.parse_args()
    import numpy as np

    import lyapkit as lk
    from lyapkit.certify import bounds as B
    from lyapkit.certify import norms as N

    os.environ.setdefault("LYAPKIT_CACHE_DIR", tempfile.mkdtemp())
    with tempfile.TemporaryDirectory() as tmp:
        for name in args.robots.split(","):
            src = _urdf(name, tmp) if name in ("ur5", "panda7") else name
            if src is None:
                print(f"{name}: example-robot-data not found, skipped")
                continue
            robot = lk.load_robot(src)
            t = time.perf_counter()
            enc = B.enclosure(robot)
            t_enc = time.perf_counter() - t
            t = time.perf_counter()
            b = B.inertia_bounds(robot, upper_if_unproved=True)  # d_max tightness even where d_min fails (the Panda)
            t_search = time.perf_counter() - t
            t = time.perf_counter()
            ok, _ = B.check_inertia_partition(robot, b["d_min"], b["d_max"], b["partition"])
            t_re = time.perf_counter() - t
            t = time.perf_counter()
            kg, _ = N.gravity_gradient_k(robot)
            gb = N.gravity_gradient_bounds(robot)
            t_kg = time.perf_counter() - t
            t = time.perf_counter()
            kc, kc_seen = N.coriolis_k(robot)
            t_kc = time.perf_counter() - t
            print(f"{name} ({robot.n} joints, D depends on {len(enc.dims)}): enclosure built in {t_enc:.3g} s")
            print(f"   search {t_search:.3g} s ({b['boxes']} boxes, {b['leaves']} leaves, complete {b['complete']}); "
                  f"recheck {t_re:.3g} s ({'holds' if ok else 'FAILS'}), ratio recheck / search {t_re / t_search:.3f}")
            print(f"   d_min {float(b['d_min']):.6g} vs seen {b['d_min_seen']:.6g} "
                  f"({_pct(float(b['d_min']), b['d_min_seen'], False):.2f} % below); d_max {float(b['d_max']):.6g} vs "
                  f"seen {b['d_max_seen']:.6g} ({_pct(float(b['d_max']), b['d_max_seen'], True):.2f} % above)")
            kgs = gb["k_g_seen"] if gb else float("nan")
            rng = np.random.default_rng(1)
            Q = rng.uniform(-np.pi, np.pi, (1000, robot.n))
            kc_op = N.coriolis_seen(robot, Q, rng.normal(size=(1000, robot.n)), rng)
            print(f"   k_g {float(kg):.6g} vs seen {kgs:.6g} ({_pct(float(kg), kgs, True):.1f} % above, {t_kg:.3g} s); "
                  f"k_c {float(kc):.6g} vs max ||C(q, qd)||/||qd|| seen {kc_op:.6g} "
                  f"({_pct(float(kc), kc_op, True):.1f} % above; largest sqrt(lambda_max sum C_i^T C_i) evaluated "
                  f"{kc_seen if kc_seen is None else round(kc_seen, 6)}; {t_kc:.3g} s)")
            rng = np.random.default_rng(0)
            q, qd = rng.uniform(-3, 3, robot.n), rng.uniform(-1, 1, robot.n)
            robot.evaluate(q, qd)  # builds (and compiles) the numeric function
            m = 2000
            t = time.perf_counter()
            for _ in range(m):
                robot.evaluate(q, qd)
            t_num = (time.perf_counter() - t) / m
            k = 5
            t = time.perf_counter()
            for _ in range(k):
                robot.evaluate([float(v) for v in q], [float(v) for v in qd], exact=True)
            t_ex = (time.perf_counter() - t) / k
            Q, QD = rng.uniform(-3, 3, (1000, robot.n)), rng.uniform(-1, 1, (1000, robot.n))
            nd = robot.numeric()
            nd.batch(Q, QD)
            t = time.perf_counter()
            nd.batch(Q, QD)
            t_b = (time.perf_counter() - t) / 1000
            print(f"   evaluate at a float state {1e6 * t_num:.1f} us ({nd.note.split(' (')[0]}), exact path "
                  f"{1e3 * t_ex:.2f} ms (ratio {t_ex / t_num:.0f}x); batched {1e6 * t_b:.2f} us per state")
            if args.baseline:
                env = dict(os.environ, PYTHONPATH=str(args.baseline), LYAPKIT_PROGRESS="0")
                out = subprocess.run([sys.executable, "-c", WORKER, src], env=env, capture_output=True, text=True,
                                     timeout=900, check=False, cwd=str(args.baseline))  # its lyapkit, not ours
                if out.returncode:
                    print(f"   baseline tree failed: {out.stderr.strip()[-300:]}")
                else:
                    o = json.loads(out.stdout.strip().splitlines()[-1])
                    print(f"   baseline tree: search {o['search']:.3g} s ({o['boxes']} boxes), recheck {o['recheck']:.3g} s "
                          f"({'holds' if o['holds'] else 'FAILS'}, ratio recheck / search {o['recheck'] / o['search']:.3f}), "
                          f"d_min {_pct(o['d_min'], o['d_min_seen'], False):.2f} % below, d_max "
                          f"{_pct(o['d_max'], o['d_max_seen'], True):.2f} % above; ratio this / baseline: search "
                          f"{t_search / o['search']:.2f}, recheck {t_re / max(o['recheck'], 1e-9):.2f}")
                    if "k_g" in o:
                        print(f"   baseline tree: k_g {o['k_g']:.6g} ({_pct(o['k_g'], kgs, True):.1f} % above seen) in "
                              f"{o['t_kg']:.3g} s; ratio this / baseline: k_g {float(kg) / o['k_g']:.3f}, time "
                              f"{t_kg / o['t_kg']:.2f}")


if __name__ == "__main__":
    main()
