"""Benchmark: the certified workspace of the built-in stewart on its workspace box (issue 16).

Measured in one process, each run on a freshly loaded model (no enclosure, polynomial or bound reused):

* ``certify_workspace(stewart)``: six leg-length searches, det A, the AM-GM bound of |det J|, M(x);
* baseline 1: ``inertia_bounds(stewart)``, the plain certified M(x) bounds on the same box (one search of a
  6 x 6 matrix that depends on two angles);
* baseline 2: what one would do without a certificate: 100,000 poses of the box (its 64 vertices, the rest random) in vectorised
  numpy (leg lengths, det J, eigenvalues of M through ``robot.numeric().batch``);
* the recheck of the certificate (``lyapkit.certify.recheck``: every partition re-verified, no search);
* ``lyapkit workspace stewart --format json`` as a whole process, once.

It prints the medians, the ratios against both baselines, and the certified bounds against the extremes
of the 100,000 poses. Target: the certificate under 60 s (2-core shared machine).

Run: python benchmarks/bench_workspace.py [--repeat 3]
"""

from __future__ import annotations

import argparse
import itertools
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


def _median(f, repeat):
    times, out = [], None
    for _ in range(repeat):
        t = time.perf_counter()
        out = f()
        times.append(time.perf_counter() - t)
    return statistics.median(times), out


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--repeat", type=int, default=3)
    args = ap.parse_args()
    os.environ.setdefault("LYAPKIT_CACHE_DIR", tempfile.mkdtemp())
    os.environ["LYAPKIT_PROGRESS"] = "0"
    import numpy as np

    import lyapkit as lk
    from lyapkit.certify import recheck
    from lyapkit.certify.bounds import inertia_bounds
    from lyapkit.certify.poses import batch_legs
    from lyapkit.certify.workspace import certify_workspace

    print(f"load average at start: {os.getloadavg()}")
    lk.load_robot("stewart")  # imports and the chain's cache: not part of any measurement

    robots = []

    def fresh():
        robots.append(lk.load_robot("stewart"))
        return robots[-1]

    t_base, b = _median(lambda: inertia_bounds(fresh()), args.repeat)
    robot = fresh()
    box = certify_workspace(robot, samples=10).box  # the box only (a warm-up too)
    lo = np.array([float(a) for a, _ in box])
    hi = np.array([float(c) for _, c in box])

    def sampled():
        r = fresh()
        from lyapkit.parallel import platform_kinematics

        pk = platform_kinematics(r)
        verts = np.array(list(itertools.product((0.0, 1.0), repeat=6)))  # the legs' extremes are at vertices
        X = np.concatenate([lo + verts * (hi - lo), np.random.default_rng(1).uniform(lo, hi, (100_000 - 64, 6))])
        s, A = batch_legs(pk, X)
        L = np.sqrt(np.einsum("nli,nli->nl", s, s))
        detJ = np.linalg.det(A) / L.prod(axis=1)
        ev = np.concatenate([np.linalg.eigvalsh(r.numeric().batch(X[a:a + 10_000])["D"]) for a in range(0, 100_000, 10_000)])
        return L.min(axis=0), L.max(axis=0), np.abs(detJ).min(), ev[:, 0].min(), ev[:, -1].max()

    t_samp, (lmin, lmax, dj, mlo, mhi) = _median(sampled, args.repeat)
    t_ws, res = _median(lambda: certify_workspace(fresh()), args.repeat)
    cert = res.certificate.to_dict()
    t_re, rc = _median(lambda: recheck(cert), args.repeat)
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    t = time.perf_counter()
    p = subprocess.run([sys.executable, "-m", "lyapkit.cli", "workspace", "stewart", "--format", "json"], env=env,
                       capture_output=True, text=True, timeout=600, check=False)
    t_cli = time.perf_counter() - t

    print(f"\ncertify_workspace(stewart) on its workspace box: median {t_ws:.2f} s over {args.repeat} runs "
          f"({res.boxes} boxes), verdict {res.verdict}")
    print(f"  baseline 1, inertia_bounds(stewart) on the same box: {t_base:.3f} s  -> ratio {t_ws / t_base:.0f}x")
    print(f"  baseline 2, 100,000 float poses (legs, det J, eig M):  {t_samp:.3f} s  -> ratio {t_ws / t_samp:.1f}x")
    print(f"  recheck of the certificate: {t_re:.2f} s ({rc.verdict}), ratio recheck / certificate {t_re / t_ws:.2f}")
    print(f"  lyapkit workspace stewart --format json, whole process: {t_cli:.2f} s (exit {p.returncode})")
    print("\ncertified bounds against the extremes of the 100,000 poses (64 vertices, the rest random):")
    for i, (a, c) in enumerate(res.legs):
        print(f"  leg {i + 1}: certified l in [{float(a):.6f}, {float(c):.6f}], sampled [{lmin[i]:.6f}, {lmax[i]:.6f}]")
    print(f"  |det J| >= {float(res.det_J_min):.6g} certified, sampled min {dj:.6g} "
          f"({100 * (1 - float(res.det_J_min) / dj):.1f} % below)")
    m_lo, m_hi = res.inertia
    print(f"  M: certified [{float(m_lo):.6g}, {float(m_hi):.6g}], sampled [{mlo:.6g}, {mhi:.6g}]; "
          f"inertia_bounds [{float(b['d_min']):.6g}, {float(b['d_max']):.6g}]")
    print(f"\ntarget: certificate under 60 s: {'met' if t_ws < 60 else 'NOT met'} ({t_ws:.1f} s)")
    print(f"load average at end: {os.getloadavg()}")


if __name__ == "__main__":
    main()
