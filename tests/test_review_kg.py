"""Adversarial review of the vertex bound of k_g (commit 21effb8, branch review-kg).

The goal was a certified k_g (or a box bound of ||dg/dq||_2 from ``ArcVertices.vertex_norms``) below a value
actually attained, or a crash. Ground truth never comes from the code under review: dg/dq is read from the
model's exact polynomials (``ring.to_expr``, the Jacobian of g taken by sympy) and evaluated by sympy's
``lambdify`` (numpy, or mpmath at 50 digits for the extreme scales), or by exact rational arithmetic for the
vertex values; the sup over q is sampled (with the edges) and refined by Nelder-Mead.

Tests marked ``xfail(strict=True)`` are holes (they fail on the current code); the rest is what held.
"""

from __future__ import annotations

import math
import random
import subprocess
import sys
import textwrap
from fractions import Fraction
from pathlib import Path

import mpmath
import numpy as np
import pytest
import sympy as sp
from scipy.optimize import minimize

import lyapkit as lk
from lyapkit.certify import bezier as Z
from lyapkit.certify import enclosure as E
from lyapkit.certify import norms as B
from lyapkit.certify.polyeval import U
from lyapkit.dynamics import derive_dynamics
from lyapkit.models.dh import DHRow, chain_from_dh
from conftest import with_polys

Rat = sp.Rational
GY = sp.Matrix([0, Rat(-981, 100), 0])
ROOT = Path(__file__).resolve().parents[1]


# -- models and ground truth ---------------------------------------------------------------------------

def _link(a=1, m=1, I=Rat(1, 12), lc=Rat(-1, 2), **kw):
    return DHRow(a=sp.sympify(a), mass=sp.sympify(m), com=sp.Matrix([lc, 0, 0]), inertia=sp.diag(I, I, I), **kw)


def _mk(name, rows, g=GY):
    return derive_dynamics(chain_from_dh(name, rows, gravity=g))


def _random_revolute(seed, nmax=3):
    """A random all-revolute DH arm (the vertex path): random twists (some pi/2, some not), joint offsets,
    masses 0, 1, fractions or 10^-6 .. 10^6, gravity off the axes."""
    rnd = random.Random(seed)
    rows = []
    for _ in range(rnd.randint(2, nmax)):
        m = rnd.choice([Rat(1), Rat(rnd.randint(1, 9), rnd.randint(1, 5)), Rat(10) ** rnd.randint(-6, 6), Rat(0)])
        rows.append(DHRow(a=Rat(rnd.randint(-5, 5), 5),
                          alpha=rnd.choice([0, sp.pi / 2, -sp.pi / 2, Rat(rnd.randint(-9, 9), 7)]),
                          d=Rat(rnd.randint(-3, 3), 4),
                          theta=rnd.choice([0, sp.pi / 2, Rat(1, 3), Rat(rnd.randint(-20, 20), 7)]), mass=m,
                          com=sp.Matrix([Rat(rnd.randint(-5, 5), 10) for _ in range(3)]),
                          inertia=sp.diag(*[Rat(rnd.randint(0, 9), 10) for _ in range(3)])))
    g = sp.Matrix([Rat(rnd.randint(-3, 3)), Rat(rnd.randint(-3, 3)), Rat(-981, 100)])
    return _mk(f"rev{seed}", rows, g)


def _dgdq_expr(robot):
    R = robot.ring
    g = sp.Matrix([R.to_expr(p).subs(dict(robot.params)) for p in robot.g_poly])
    return g.jacobian(sp.Matrix(robot.q))


def _dgdq(robot):
    """Q (S x n) -> dg/dq (S x n x n), from the exact polynomials (sympy, numpy)."""
    G, q, n = _dgdq_expr(robot), list(robot.q), robot.n
    fs = [[sp.lambdify([q], G[i, j], "numpy") for j in range(n)] for i in range(n)]

    def gg(Q):
        Q = np.atleast_2d(Q)
        out = np.empty((len(Q), n, n))
        for i in range(n):
            for j in range(n):
                out[:, i, j] = np.broadcast_to(np.asarray(fs[i][j](Q.T), float), (len(Q),))
        return out

    return gg


def _attained(robot, samples=2000, refine=4, seed=0):
    """The largest ||dg/dq||_2 found: random q, the grid of edges, and Nelder-Mead from the best."""
    rng = np.random.default_rng(seed)
    gg = _dgdq(robot)
    n = robot.n
    lo, hi = np.full(n, -math.pi), np.full(n, math.pi)
    for i, b in enumerate(robot.chain.bodies):
        if b.kind != "revolute" or robot.chain.platform is not None:  # a platform's k_g holds on its workspace box
            lo[i], hi[i] = float(b.limits[0]), float(b.limits[1])
    axes = [sorted({l, h, 0.0 if l <= 0 <= h else l, math.pi / 2 if h >= math.pi / 2 else h}) for l, h in zip(lo, hi)]
    grid = np.array(np.meshgrid(*axes)).reshape(n, -1).T
    Q = np.concatenate([rng.uniform(lo, hi, (samples, n)), grid])

    def f(Z_):
        return np.linalg.norm(gg(Z_), ord=2, axis=(1, 2))

    v = f(Q)
    best = float(v.max())
    for idx in np.argsort(-v)[:refine]:
        r = minimize(lambda q: -float(f(np.clip(q, lo, hi)[None])[0]), Q[idx], method="Nelder-Mead",
                     options={"maxiter": 300, "xatol": 1e-11, "fatol": 1e-14})
        best = max(best, -r.fun)
    return best


def _gravity_enclosure(robot):
    R = robot.ring
    g = E.numeric_polys(robot, robot.g_poly)
    return E.InertiaEnclosure(robot, [[R.diff(g[a], k) for k in range(robot.n)] for a in range(robot.n)],
                              name="dg/dq")


def _vertex_bound(enc, C, H):
    t, err = enc.arcs().vertex_norms(C, H)
    return np.nextafter((t + B.perron_upper(err)) * (1 + 2 * U), np.inf)


# -- the hole ---------------------------------------------------------------------------------------------

MEMORY_SCRIPT = textwrap.dedent("""
    import resource, sys
    resource.setrlimit(resource.RLIMIT_AS, (int(1.5 * 2 ** 30),) * 2)
    import numpy as np, sympy as sp
    from sympy import Rational as Rat
    from lyapkit.dynamics import derive_dynamics
    from lyapkit.models.dh import DHRow, chain_from_dh
    from lyapkit.certify import norms as B, enclosure as E
    n = 10
    rows = [DHRow(a=Rat(1, 2), mass=Rat(1), com=sp.Matrix([Rat(-1, 4), 0, 0]),
                  inertia=sp.diag(Rat(1, 50), Rat(1, 50), Rat(1, 50))) for _ in range(n)]
    r = derive_dynamics(chain_from_dh("planar10", rows, gravity=sp.Matrix([0, Rat(-981, 100), 0])))
    R = r.ring
    g = E.numeric_polys(r, r.g_poly)
    enc = E.InertiaEnclosure(r, [[R.diff(g[a], k) for k in range(n)] for a in range(n)], name="dg/dq")
    assert enc.arcs() is not None and len(enc.dims) == 10
    rc, rh = enc.root()
    G = 16  # the norm search evaluates 128 boxes a round (batch 64, split in two)
    C = np.repeat(rc[None], G, 0) + ((np.arange(G)[:, None] % 4 - 1.5) / 4 * rh) * (np.arange(n)[None] % 2)
    H = np.repeat(rh[None], G, 0) / 4
    try:
        ub = B.gravity_boxes(enc)(C, H)[0]
    except MemoryError as ex:
        print("MemoryError", ex)
        sys.exit(3)
    assert np.all(np.isfinite(ub)), ub
    print("ok", float(ub.max()))
""")


def test_a_ten_joint_arm_gets_its_box_bounds_in_bounded_memory(tmp_path):
    """Hole: a planar 10R arm (lyapkit accepts up to 12 joints; dg/dq depends on all 10, every one revolute,
    so the vertex path applies). ``vertex_norms`` evaluates every box's 3^10 = 59,049 vertex matrices at once
    and keeps, per box, the values (55 x 59,049), the matrices (10 x 10 x 59,049), their copy in
    ``cholesky_certifies_t`` and the factor: about 60 MB x 4 per box. The norm search evaluates 128 boxes a
    round, so it needs some 25 GB (this machine has 23); ``gravity_gradient_k`` of this arm died with
    ``MemoryError: Unable to allocate 180 MiB for an array with shape (10, 10, 1889568)`` (the 32-box round)
    under an 8 GB address-space limit after 171 s, and would need 78 GB a round at 12 joints. ``SLICE``, which
    bounds the control-point test of D, is not used here. Before the change (commit c8240c2) gravity_boxes
    of these 16 boxes takes 17-28 s at 0.46-0.53 GB peak RSS, and passes this test. Here, under a 1.5 GB address-space
    limit in a subprocess: the call is expected to finish with finite bounds (the vertex bound skipped, or done
    in slices, where it is too large); it raised MemoryError. Fixed: a box of more than MAX_VERTICES = 3^8 vertex
    matrices gets no vertex bound (the Taylor vertex bound, as before), and the boxes are evaluated
    VERTEX_BATCH = 100,000 vertex matrices at a time."""
    script = tmp_path / "mem.py"
    script.write_text(MEMORY_SCRIPT)
    env = {"PYTHONPATH": str(ROOT), "PATH": "/usr/bin:/bin", "LYAPKIT_CACHE_DIR": str(tmp_path),
           "OPENBLAS_NUM_THREADS": "1", "OMP_NUM_THREADS": "1"}
    got = subprocess.run([sys.executable, str(script)], capture_output=True, text=True, env=env, timeout=300)
    assert got.returncode == 0 and got.stdout.startswith("ok"), (got.returncode, got.stdout, got.stderr[-600:])


# -- what held ----------------------------------------------------------------------------------------------

#: arcs (centre, half-width): both sides of TANGENT_ARC (1.0 exactly and one float either side), a tiny arc,
#: the root's whole circle 3217/1024 > pi and far wider, centres at +-pi, +-3217/1024 and beyond the root
ARCS = [(c, h) for c in (0.0, math.pi, -math.pi, 3217 / 1024, -3217 / 1024, 2.0943951023931957, 5.5)
        for h in (1e-3, 0.5, math.nextafter(1.0, 0.0), 1.0, math.nextafter(1.0, 2.0), 1.5, math.pi / 2,
                  3217 / 1024, 7.0)]


def test_every_triangle_holds_its_arc_in_40_digit_arithmetic():
    """``triangle(c, h)`` for 63 arcs (h from 1e-3 to 7, both sides of TANGENT_ARC = 1.0, centres at +-pi,
    +-3217/1024, 5.5): every point (cos q, sin q) of [c - h, c + h] (801 points and the ends, at 40 digits) is
    inside the triangle of the float corners to within 1e-15 (signed distance to each side; the tangent points
    touch a side, and the corners' radii are about 1e-16);
    the first coordinate is exactly 1; for a wide arc the radii cover the exact corners 2 (cos, sin)(c + k pi/3),
    k = -1, 1, 3, and for a narrow one the ends are at angles c -+ h' with h' >= h."""
    mpmath.mp.dps = 40
    av = _gravity_enclosure(lk.load_robot("planar2")).arcs()
    for c, h in ARCS:
        mid, rad = av.triangle(c, h)
        assert mid.shape == (3, 3) and np.all(mid[:, 0] == 1.0) and np.all(rad[:, 0] == 0.0)
        P = [(mpmath.mpf(float(row[1])), mpmath.mpf(float(row[2]))) for row in mid]
        orient = mpmath.sign((P[1][0] - P[0][0]) * (P[2][1] - P[0][1]) - (P[2][0] - P[0][0]) * (P[1][1] - P[0][1]))
        edges = [(P[i], P[(i + 1) % 3]) for i in range(3)]
        qs = [mpmath.mpf(c) + mpmath.mpf(h) * (mpmath.mpf(2 * k) / 800 - 1) for k in range(801)]
        for q in qs:
            x, y = mpmath.cos(q), mpmath.sin(q)
            for (ax, ay), (bx, by) in edges:  # signed distance to each side, inside >= 0
                dist = orient * ((bx - ax) * (y - ay) - (x - ax) * (by - ay)) / mpmath.hypot(bx - ax, by - ay)
                assert dist >= -1e-15, (c, h, q, dist)
        if h > Z.TANGENT_ARC:
            for j, k in enumerate((-1, 1, 3)):
                ang = mpmath.mpf(c) + mpmath.pi * k / 3
                assert abs(2 * mpmath.cos(ang) - mpmath.mpf(float(mid[j, 1]))) <= mpmath.mpf(float(rad[j, 1]))
                assert abs(2 * mpmath.sin(ang) - mpmath.mpf(float(mid[j, 2]))) <= mpmath.mpf(float(rad[j, 2]))
        else:
            for j, sgn in ((0, -1), (2, 1)):
                ang = mpmath.atan2(mid[j, 2], mid[j, 1])
                off = (ang - mpmath.mpf(c) + mpmath.pi) % (2 * mpmath.pi) - mpmath.pi
                assert sgn * off >= h * (1 - 1e-12), (c, h, j, off)


@pytest.mark.parametrize("seed", [5, 6])
def test_vertex_values_are_within_their_stated_error_of_the_exact_ones(seed):
    """The float vertex values of ``_values`` at the triangles' float corners (wide and narrow arcs, a 1e-7
    arc) against exact rational evaluation of the ring polynomials of dg/dq at the same corners (for a joint
    of degree one the polynomial in (c_k, s_k) is F at l_k = (1, c_k, s_k), on the circle or not): every
    difference is within ``_error``'s bound (the largest ratio seen was 0.06), in the vertex order of ``_perm``."""
    r = _random_revolute(seed)
    enc = _gravity_enclosure(r)
    av = enc.arcs()
    assert set(av.K) == {1}
    names = r.ring.ctx.names()
    terms = [[(Fraction(int(cf.p), int(cf.q)), [(int(nm[1:]) - 1, nm[0], int(e)) for nm, e in zip(names, mo) if e])
              for mo, cf in zip(p.monoms(), p.coeffs())] for p in enc._taylor[3]]
    rng = np.random.default_rng(seed)
    d = len(enc.dims)
    for _ in range(3):
        c = rng.uniform(-3.2, 3.2, d)
        h = rng.choice([0.3, 1.0, 1.7, 3217 / 1024, 1e-7], d)
        ctrl = [av.triangle(float(c[a]), float(h[a])) for a in range(d)]
        got = []
        av._values([ctrl], [tuple(zip(c.tolist(), h.tolist()))], lambda m, v: got.append(v[:, :, 0]))
        err = av._error(ctrl)
        for v, idx in enumerate(np.ndindex(*([3] * d))):
            pts = {}
            for pos, a in enumerate(av._perm):
                m = ctrl[a][0][idx[pos]]
                pts[enc.dims[a]] = {"c": Fraction(float(m[1])), "s": Fraction(float(m[2]))}
            for e, tl in enumerate(terms):
                exact = sum((cf * math.prod(pts[k][kind] ** ex for k, kind, ex in mono) for cf, mono in tl),
                            Fraction(0))
                assert abs(Fraction(float(got[0][e, v])) - exact) <= Fraction(float(err[e])), (e, v)


def test_a_batch_gives_each_box_its_own_bound():
    """``_values`` emits boxes grouped by their arcs: 40 PUMA boxes (10 sharing all but the last dim, wide and
    narrow arcs) get the same t and err in one batch, reversed, and one at a time (no box gets another's t)."""
    enc = _gravity_enclosure(lk.load_robot("puma560"))
    av = enc.arcs()
    d = len(enc.dims)
    rng = np.random.default_rng(1)
    C = np.round(rng.uniform(-3, 3, (40, d)) * 4) / 4
    H = rng.choice([0.25, 0.5, 1.5, 3217 / 1024], (40, d))
    C[10:20], H[10:20] = C[0], H[0]
    H[10:20, -1] = rng.choice([0.1, 0.2, 0.3], 10)
    t, err = av.vertex_norms(C, H)
    t2, _ = av.vertex_norms(C[::-1], H[::-1])
    assert np.array_equal(t2[::-1], t)
    for b in range(0, 40, 3):
        t1, e1 = av.vertex_norms(C[b:b + 1], H[b:b + 1])
        assert t1[0] == t[b] and np.array_equal(e1[0], err[b])


@pytest.mark.parametrize("seed", [3, 5, 11])
def test_vertex_and_box_bounds_hold_on_extreme_arcs(seed):
    """Random all-revolute arms, 40 boxes each with centres at +-pi, 0, pi/2 or random, half-widths 1e-12,
    1e-6, 0.3, 1 - 1 ulp, 1.0, 1 + 1 ulp, 1.5, 2, 3217/1024, 5 and 10 per dim: the vertex bound and the box bound
    of gravity_boxes are at least ||dg/dq||_2 (exact polynomials) at 300 points of each box, its corners too."""
    r = _random_revolute(seed)
    enc = _gravity_enclosure(r)
    gg = _dgdq(r)
    rng = np.random.default_rng(seed)
    d = len(enc.dims)
    nb = 40
    C = rng.choice([-math.pi, math.pi, 0.0, math.pi / 2], (nb, d)) \
        + rng.choice([0, 1], (nb, d)) * rng.uniform(-3, 3, (nb, d))
    H = rng.choice([1e-12, 1e-6, 0.3, math.nextafter(1.0, 0), 1.0, math.nextafter(1.0, 2), 1.5, 2.0, 3217 / 1024,
                    5.0, 10.0], (nb, d))
    vert = _vertex_bound(enc, C, H)
    ub = B.gravity_boxes(enc)(C, H)[0]
    assert np.all(np.isfinite(vert))
    for b in range(nb):
        u = rng.uniform(-1, 1, (300, d))
        u[:2 ** d] = np.array(list(np.ndindex(*(2,) * d))) * 2 - 1
        Q = np.zeros((300, r.n))
        Q[:, enc.dims] = C[b] + H[b] * u
        seen = np.linalg.norm(gg(Q), ord=2, axis=(1, 2)).max()
        assert seen <= vert[b] and seen <= ub[b], (C[b], H[b], seen, vert[b], ub[b])


@pytest.mark.parametrize("deg", [2, 4])
def test_joints_of_degree_two_or_more_use_control_points_or_fall_back(deg):
    """A hand-edited planar2 whose potential gains 3 cos(deg q1) sin(q2) (so dg/dq is of degree ``deg`` in joint
    1: K = [deg, 1]): boxes too wide for the degree-``deg`` control points get t = inf from vertex_norms and the
    Taylor vertex bound in gravity_boxes (finite everywhere), the others a vertex bound above the sampled
    values; k_g is at least the attained maximum."""
    r0 = lk.load_robot("planar2", symbolic=False)
    R = r0.ring
    V = 3 * sp.cos(deg * r0.q[0]) * sp.sin(r0.q[1])
    add = [R.reduce(R.from_expr(sp.expand(sp.expand_trig(sp.diff(V, q))))) for q in r0.q]
    r = with_polys(r0, g_poly=lambda g: [R.reduce(g[i] + add[i]) for i in range(2)])
    enc = _gravity_enclosure(r)
    assert enc.arcs().K == [deg, 1]
    rng = np.random.default_rng(deg)
    C = rng.uniform(-3, 3, (40, 2))
    H = rng.choice([0.3, 1.0, 1.9, 2.0, 2.1, 3217 / 1024], (40, 2))
    t, err = enc.arcs().vertex_norms(C, H)
    assert np.all(np.isinf(t[H[:, 0] > Z.MAX_HALF_WIDTH])) and np.all(err[np.isinf(t)] == 0)
    assert np.isfinite(t).any()
    vert = np.nextafter((t + B.perron_upper(err)) * (1 + 2 * U), np.inf)
    ub = B.gravity_boxes(enc)(C, H)[0]
    assert np.all(np.isfinite(ub))
    gg = _dgdq(r)
    for b in range(40):
        Q = C[b] + H[b] * rng.uniform(-1, 1, (300, 2))
        seen = np.linalg.norm(gg(Q), ord=2, axis=(1, 2)).max()
        assert seen <= ub[b] and seen <= vert[b]
    assert _attained(r, 2000, 3) <= float(B.gravity_gradient_k(r)[0])


EXTREME = {
    "subnormal-masses": lambda: _mk("sub", [_link(m=Rat(1, 10 ** 320), I=Rat(1, 10 ** 321)),
                                            _link(m=Rat(3, 10 ** 320), I=Rat(1, 10 ** 321))]),
    "subnormal-gravity": lambda: _mk("subg", [_link(), _link(m=2)], sp.Matrix([0, Rat(-1, 10 ** 315), 0])),
    "zero-gravity": lambda: _mk("g0", [_link(), _link(m=2)], sp.Matrix([0, 0, 0])),
    "huge-masses": lambda: _mk("huge", [_link(m=10 ** 150, I=10 ** 149), _link(m=3 * 10 ** 150, I=10 ** 149)]),
    "1e8-mixed": lambda: _mk("mixed", [_link(m=10 ** 8), _link(m=Rat(1, 10 ** 8), a=10 ** 4),
                                       _link(a=Rat(1, 10 ** 4))], sp.Matrix([Rat(1, 3), Rat(-981, 100), 0])),
    "counterweights": lambda: _mk("ctr", [_link(m=10 ** 8), _link(m=10 ** 8, lc=Rat(1, 2))]),
}


@pytest.mark.parametrize("name", sorted(EXTREME))
def test_extreme_scales_give_no_finite_bound_below_the_50_digit_values(name):
    """All-revolute arms at the edges of the floats: subnormal masses (dg/dq ~ 5e-319) and gravity (1e-315),
    gravity 0 (k_g = 0), 1e150 masses, 1e8 / 1e-8 masses with 1e4 / 1e-4 links, 1e8 counterweights: k_g is at
    least the largest |eigenvalue| of dg/dq at 50 digits (mpmath) at 400 random q and the edges. Held (closest:
    subnormal masses, 5.4503e-319 against 5.4445e-319)."""
    mpmath.mp.dps = 50
    r = EXTREME[name]()
    kg = B.gravity_gradient_k(r)[0]
    f = sp.lambdify([list(r.q)], _dgdq_expr(r).tolist(), "mpmath")
    rng = np.random.default_rng(0)
    pts = rng.uniform(-math.pi, math.pi, (400, r.n)).tolist() + [[0.0] * r.n, [math.pi / 2] * r.n]
    best = max(max(abs(e) for e in mpmath.eigsy(mpmath.matrix(f([mpmath.mpf(v) for v in q])))[0]) for q in pts)
    assert best <= mpmath.mpf(int(kg.p)) / int(kg.q)
    if name == "zero-gravity":
        assert kg == 0


TILTED_URDF = """<?xml version="1.0"?>
<robot name="tilt">
  <link name="base"/>
  <link name="l1"><inertial><origin xyz="0.1 0.02 0.3" rpy="0.3 0.1 -0.2"/><mass value="2.5"/>
    <inertia ixx="0.03" ixy="0.001" ixz="0.002" iyy="0.04" iyz="-0.003" izz="0.02"/></inertial></link>
  <link name="lf"><inertial><origin xyz="0.0 0.1 0.0" rpy="0 0 0"/><mass value="0.7"/>
    <inertia ixx="0.01" ixy="0" ixz="0" iyy="0.02" iyz="0" izz="0.015"/></inertial></link>
  <link name="l2"><inertial><origin xyz="0.0 0.05 0.1" rpy="0 0 0"/><mass value="1.5"/>
    <inertia ixx="0.01" ixy="0" ixz="0" iyy="0.02" iyz="0" izz="0.015"/></inertial></link>
  <link name="l3"><inertial><origin xyz="0.2 -0.01 0.0" rpy="0 0.5 0"/><mass value="0.8"/>
    <inertia ixx="0.002" ixy="0" ixz="0" iyy="0.006" iyz="0" izz="0.006"/></inertial></link>
  <joint name="j1" type="continuous"><parent link="base"/><child link="l1"/>
    <origin xyz="0 0 0.2" rpy="0.2 0 0"/><axis xyz="0.6 0 0.8"/></joint>
  <joint name="jf" type="fixed"><parent link="l1"/><child link="lf"/><origin xyz="0.1 0 0.4" rpy="0.7 0.1 0"/></joint>
  <joint name="j2" type="revolute"><parent link="lf"/><child link="l2"/><origin xyz="0.1 0.3 0.4" rpy="0.7 0 0.4"/>
    <axis xyz="0 1 1"/><limit lower="-1" upper="1" effort="10" velocity="1"/></joint>
  <joint name="j3" type="revolute"><parent link="l2"/><child link="l3"/><origin xyz="0 0.2 0" rpy="0 0 1.1"/>
    <axis xyz="1 2 3"/><limit lower="-1" upper="1" effort="10" velocity="1"/></joint>
</robot>
"""


@pytest.mark.parametrize("name", ["tilted.urdf", "stewart-offset-com", "rev9", "rev13", "puma560"])
def test_revolute_robots_k_g_is_not_below_what_is_attained(name, tmp_path):
    """The vertex path on: a URDF with tilted, unnormalised axes (0.6 0 0.8; 0 1 1; 1 2 3), rpy offsets, rotated
    inertias and a fixed joint with mass between two revolute ones; the Stewart platform with its com moved off
    the centre (dg/dq then depends on two of its rotations, degree one each; claimed for all q until stop 30, on its
    workspace box since); random arms
    with non-right twists and offsets; the PUMA. k_g >= the attained maximum (exact polynomials). Held; the
    review also ran 15 random revolute arms (k_g/attained 1.0000001 .. 1.019), the UR5 against Pinocchio
    (64.5148 against 64.51470, 20,000 samples and Nelder-Mead) and the 7-joint Panda against Pinocchio (73.5
    against 69.2823, 100,000 samples and 30 Nelder-Mead runs)."""
    if name == "tilted.urdf":
        path = tmp_path / name
        path.write_text(TILTED_URDF)
        r = lk.load_robot(str(path))
    elif name == "stewart-offset-com":
        text = (ROOT / "lyapkit/models/robots/stewart.toml").read_text()
        assert "\ncom = [0, 0, 0]" in text
        path = tmp_path / "stewart2.toml"
        path.write_text(text.replace("\ncom = [0, 0, 0]", "\ncom = [0.03, -0.02, 0.05]"))
        r = lk.load_robot(str(path))
    elif name.startswith("rev"):
        r = _random_revolute(int(name[3:]), 4)
    else:
        r = lk.load_robot(name)
    enc = _gravity_enclosure(r)
    assert enc.arcs() is not None
    kg, where = B.gravity_gradient_k(r)
    # a platform's k_g is claimed on its workspace box since stop 30 (its dg/dq enclosure gets the box, as D's)
    assert where == ("all q" if r.chain.platform is None else E.box_text(r))
    assert _attained(r, 2000, 3) <= float(kg) * (1 + 1e-12)


def test_verify_pd_uses_k_g_on_the_right_side_of_the_attained_maximum(tmp_path):
    """``lyapkit verify pd`` on planar2 (||dg/dq||_2 reaches 21.10511 at q = (0, 0); k_g = 21.1052): K_p = 21.1 I is
    below what is attained, so K_p - k_g I > 0 must not hold; K_p = 21.2 I is above k_g and it holds."""
    assert _attained(lk.load_robot("planar2"), 500, 2) > 21.1

    def claim(kp):
        env = {"PYTHONPATH": str(ROOT), "PATH": "/usr/bin:/bin", "LYAPKIT_CACHE_DIR": str(tmp_path),
               "COLUMNS": "200"}
        out = subprocess.run([sys.executable, "-m", "lyapkit.cli", "verify", "pd", "--robot", "planar2",
                              "--gain", f"Kp={kp}", "--gain", "Kd=5"], capture_output=True, text=True, env=env,
                             timeout=120).stdout
        line = next(ln for ln in out.splitlines() if "K_p - k_g I > 0" in ln)
        return "holds" in line

    assert not claim("21.1")
    assert claim("21.2")
