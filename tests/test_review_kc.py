"""Adversarial review of the k_c / k_g norm search (branch review-kc).

The goal was a certified k_c or k_g below a value actually attained. Ground truth here never comes from
the code under review: C, g and dg/dq are read from the model's exact polynomials (``ring.to_expr``) and
evaluated by sympy (``lambdify``, numpy or mpmath at 40 digits); the sup over q is sampled densely (with
the edges: +-pi, 0, pi/2, prismatic limits) and refined by Nelder-Mead from the best samples; the sup
over qd of ||C(q, qd)|| / ||qd|| by alternating maximisation of the trilinear form u^T C(q, x) v.

Tests marked ``xfail(strict=True)`` are holes (they fail on the current code); the rest is what held.
"""

from __future__ import annotations

import math
import random
from fractions import Fraction

import mpmath
import numpy as np
import pytest
import sympy as sp
from scipy.optimize import minimize

import lyapkit as lk
from lyapkit.certify import norms as B
from lyapkit.certify import enclosure as E
from lyapkit.dynamics import derive_dynamics
from lyapkit.errors import ModelError
from lyapkit.models.dh import DHRow, chain_from_dh
from conftest import with_polys


@pytest.fixture(autouse=True)
def _fresh_cache(tmp_path, monkeypatch):
    """A cache of its own per test: the sabotage tests must search, not re-verify an honest entry with a
    sabotaged box function (which then passes: the stored bound is above what the sabotage proves)."""
    monkeypatch.setenv("LYAPKIT_CACHE_DIR", str(tmp_path / "cache"))



Rat = sp.Rational
GY = sp.Matrix([0, Rat(-981, 100), 0])
GZ = sp.Matrix([0, 0, Rat(-981, 100)])


# -- odd robots ---------------------------------------------------------------------------------------

HALF_BACK, TWELFTH = Rat(-1, 2), Rat(1, 12)


def _set(M, i, j, v):
    M[i][j] = v
    return M


def _link(a=1, m=1, lc=HALF_BACK, I=TWELFTH, **kw):
    return DHRow(a=sp.sympify(a), mass=sp.sympify(m), com=sp.Matrix([lc, 0, 0]), inertia=sp.diag(I, I, I), **kw)


def _prism(limits, m=3, **kw):
    return DHRow(kind="prismatic", mass=sp.Integer(m), com=sp.Matrix([0, 0, Rat(-1, 3)]),
                 inertia=sp.diag(Rat(1, 5), Rat(1, 5), Rat(1, 7)), limits=limits, **kw)


def _mk(name, rows, g=GY):
    return derive_dynamics(chain_from_dh(name, rows, gravity=g))


ODD_URDF = """<?xml version="1.0"?>
<robot name="odd">
  <link name="base"/>
  <link name="l1"><inertial><origin xyz="0.1 0.02 0.3" rpy="0.3 0.1 -0.2"/><mass value="2.5"/>
    <inertia ixx="0.03" ixy="0.001" ixz="0.002" iyy="0.04" iyz="-0.003" izz="0.02"/></inertial></link>
  <link name="l2"><inertial><origin xyz="0.0 0.05 0.1" rpy="0 0 0"/><mass value="1.5"/>
    <inertia ixx="0.01" ixy="0" ixz="0" iyy="0.02" iyz="0" izz="0.015"/></inertial></link>
  <link name="l3"><inertial><origin xyz="0.2 -0.01 0.0" rpy="0 0.5 0"/><mass value="0.8"/>
    <inertia ixx="0.002" ixy="0" ixz="0" iyy="0.006" iyz="0" izz="0.006"/></inertial></link>
  <joint name="j1" type="continuous"><parent link="base"/><child link="l1"/>
    <origin xyz="0 0 0.2" rpy="0 0 0"/><axis xyz="0.6 0 0.8"/></joint>
  <joint name="j2" type="prismatic"><parent link="l1"/><child link="l2"/><origin xyz="0.1 0 0.4" rpy="0.7 0 0"/>
    <axis xyz="0 1 0"/><limit lower="-0.3" upper="0.9" effort="10" velocity="1"/></joint>
  <joint name="j3" type="revolute"><parent link="l2"/><child link="l3"/><origin xyz="0 0.2 0" rpy="0 0 1.1"/>
    <axis xyz="1 0 0"/><limit lower="-1" upper="1" effort="10" velocity="1"/></joint>
</robot>
"""

ODD = {
    # a 1e12 link next to a unit one, and 1e-300 / 1e-320 (subnormal) links next to unit ones
    "2R-huge": lambda: _mk("2R-huge", [_link(), _link(m=sp.Integer(10) ** 12, I=sp.Integer(10) ** 11)]),
    "2R-tiny": lambda: _mk("2R-tiny", [_link(), _link(m=Rat(1, 10 ** 300), I=Rat(1, 10 ** 300))]),
    "2R-tiny-first": lambda: _mk("2R-tiny-first", [_link(m=Rat(1, 10 ** 300), I=Rat(1, 10 ** 300)), _link()]),
    "2R-subnormal": lambda: _mk("2R-sub", [_link(), _link(m=Rat(1, 10 ** 320), I=Rat(1, 10 ** 320))]),
    # prismatic joints: asymmetric, wide, and 2e-6 wide limits (the maximum of k_c sits on the upper limit)
    "RP-asym": lambda: _mk("RP-asym", [_link(alpha=sp.pi / 2), _prism((2, 5))]),
    "RP-wide": lambda: _mk("RP-wide", [_link(alpha=sp.pi / 2), _prism((-1000, 1000))]),
    "RP-narrow": lambda: _mk("RP-narrow", [_link(alpha=sp.pi / 2), _prism((Rat(1, 10 ** 6), Rat(3, 10 ** 6)))]),
    "PRR-twist": lambda: _mk("PRR", [DHRow(kind="prismatic", alpha=sp.pi / 2, mass=sp.Integer(2),
                                           limits=(Rat(-1, 2), 2)),
                                     _link(a=Rat(1, 3), m=2, alpha=sp.pi / 2, d=Rat(1, 5)),
                                     _link(a=Rat(2, 3), m=1, lc=Rat(-1, 5))]),
    # non-right twists and offsets, gravity off the axes
    "3R-offsets": lambda: _mk("3R-offs", [_link(a=Rat(1, 3), alpha=Rat(1, 3), d=Rat(1, 7), m=2, theta=Rat(1, 5)),
                                          _link(a=Rat(3, 5), alpha=-Rat(2, 3), m=3, theta=Rat(2, 3)),
                                          _link(a=Rat(1, 2), m=Rat(3, 2), alpha=1, d=Rat(1, 4))],
                              g=sp.Matrix([Rat(1, 3), Rat(-2, 5), Rat(-981, 100)])),
    "3R-spatial": lambda: _mk("3R-sp", [_link(a=0, alpha=sp.pi / 2, d=Rat(1, 2), m=2, lc=0),
                                        _link(a=Rat(3, 5), m=3, theta=sp.pi / 2),
                                        _link(a=Rat(1, 2), m=Rat(3, 2), alpha=sp.pi / 2)], g=GZ),
    # a massless middle link (D singular in no direction, but a link with no inertia at all)
    "3R-zero-mass": lambda: _mk("3R-zm", [_link(), _link(m=0, I=0), _link()]),
    "RRP": lambda: _mk("RRP", [_link(alpha=sp.pi / 2, a=0, lc=0), _link(a=0, alpha=sp.pi / 2, theta=sp.pi / 2),
                               DHRow(kind="prismatic", mass=sp.Integer(2), com=sp.Matrix([0, 0, Rat(-1, 2)]),
                                     inertia=sp.diag(Rat(1, 3), Rat(1, 3), Rat(1, 9)), limits=(Rat(1, 2), Rat(3, 2)))],
                       g=GZ),
    "one-revolute": lambda: _mk("R1", [_link(m=3, lc=Rat(-1, 3))]),
}


# -- ground truth from the exact polynomials ----------------------------------------------------------

def _exprs(robot):
    """sympy C_i = dC/dqd_i (from the model's C polynomials, C checked linear in qd) and dg/dq (exact)."""
    R, n = robot.ring, robot.n
    vals = {s: v for s, v in robot.params.items()}
    C = sp.Matrix([[R.to_expr(p).subs(vals) for p in row] for row in robot.C_poly])
    qd = list(robot.qd)
    Ci = [C.diff(qd[i]) for i in range(n)]
    assert all(not (c.free_symbols & set(qd)) for m in Ci for c in m)  # linear in qd
    g = sp.Matrix([R.to_expr(p).subs(vals) for p in robot.g_poly])
    G = g.jacobian(sp.Matrix(robot.q))
    return Ci, G


def _numeric(robot):
    Ci, G = _exprs(robot)
    q = list(robot.q)
    fc = sp.lambdify([q], [m.tolist() for m in Ci], "numpy")
    fg = sp.lambdify([q], G.tolist(), "numpy")

    def ci(Q):  # S x n x n x n: [s, i, k, j]
        S, n = len(Q), robot.n
        out = np.zeros((S, n, n, n))
        for s in range(S):
            out[s] = np.array(fc(list(Q[s])), float).reshape(n, n, n)
        return out

    def gg(Q):
        return np.array([np.array(fg(list(x)), float).reshape(robot.n, robot.n) for x in Q])

    return ci, gg


def _c_ratio(Ci, rng, starts=4, iters=50):
    """max over unit qd of ||sum_i qd_i C_i||_2 (a lower bound of it: alternating maximisation)."""
    S, n = Ci.shape[:2]
    best = np.zeros(S)
    for _ in range(starts):
        x = rng.normal(size=(S, n))
        x /= np.linalg.norm(x, axis=1, keepdims=True)
        for _ in range(iters):
            U, _, Vt = np.linalg.svd(np.einsum("si,sikj->skj", x, Ci))
            g = np.einsum("sk,sikj,sj->si", U[:, :, 0], Ci, Vt[:, 0, :])
            x = g / np.maximum(np.linalg.norm(g, axis=1, keepdims=True), 1e-300)
        best = np.maximum(best, np.linalg.norm(np.einsum("si,sikj->skj", x, Ci), ord=2, axis=(1, 2)))
    return best


def _box(robot):
    lo, hi = [], []
    for b in robot.chain.bodies:
        if b.kind == "revolute":
            lo.append(-math.pi), hi.append(math.pi)
        else:
            lo.append(float(b.limits[0])), hi.append(float(b.limits[1]))
    return np.array(lo), np.array(hi)


def _points(robot, samples, rng):
    lo, hi = _box(robot)
    Q = rng.uniform(lo, hi, (samples, robot.n))
    axes = []
    for l, h in zip(lo, hi):
        v = {l, h, (l + h) / 2}
        if l <= 0 <= h:
            v.add(0.0)
        if l <= math.pi / 2 <= h:
            v |= {math.pi / 2, -math.pi / 2}
        axes.append(sorted(v))
    grid = np.array(np.meshgrid(*axes)).reshape(robot.n, -1).T
    return np.concatenate([Q, grid])


def _attained(robot, samples=1500, refine=4, seed=0):
    """(largest ||C(q, qd)|| / ||qd|| found, largest ||dg/dq||_2 found), sampled and locally maximised."""
    rng = np.random.default_rng(seed)
    ci, gg = _numeric(robot)
    lo, hi = _box(robot)
    Q = _points(robot, samples, rng)
    out = []
    for f in (lambda Z: _c_ratio(ci(Z), rng), lambda Z: np.linalg.norm(gg(Z), ord=2, axis=(1, 2))):
        v = f(Q)
        best = float(v.max())
        for idx in np.argsort(-v)[:refine]:
            r = minimize(lambda q, f=f: -float(f(np.clip(q, lo, hi)[None])[0]), Q[idx], method="Nelder-Mead",
                         options={"maxiter": 200, "xatol": 1e-10, "fatol": 1e-14})
            best = max(best, -r.fun)
        out.append(best)
    return out


# -- what held ------------------------------------------------------------------------------------------

def _exact_roots_above(N, t):
    """How many real eigenvalues of the float matrix N (taken exactly) exceed t: Sturm, in exact rationals."""
    def Q(x):
        return sp.Rational(Fraction(float(x)))

    M = sp.Matrix([[Q(x) for x in row] for row in N])
    lam = sp.Symbol("l")
    p = sp.Poly(M.charpoly(lam).as_expr(), lam)
    top = max(sum((Q(x) for x in row), sp.Integer(0)) for row in N) + 1  # rho <= the largest row sum
    g = Q(t)
    if g >= top:
        return 0
    return p.count_roots(g, top) - (1 if p.eval(g) == 0 else 0)


def test_perron_upper_is_never_below_the_exact_perron_root():
    """Non-negative matrices with entries from 1e-320 (subnormal) to 1e300, 40 % zeros, upper triangular
    (reducible), zero rows, nilpotent cycles with 1e300 / 1e-300 weights: the exact characteristic polynomial
    has no real root above perron_upper's value (Sturm count in rationals). numpy's eigenvalues are useless
    as a reference here (mpmath's too: they err by 1e200 on these scalings), hence the exact count. Held on
    150 such matrices while reviewing; 50 here."""
    rng = np.random.default_rng(1)
    mats = []
    for _ in range(44):
        n = int(rng.integers(1, 5))
        N = rng.uniform(0, 1, (n, n)) * 10.0 ** rng.integers(-320, 300, (n, n))
        N[rng.random((n, n)) < 0.4] = 0
        if rng.random() < 0.3:
            N = np.triu(N)
        if rng.random() < 0.2:
            N[rng.integers(n)] = 0
        mats.append(N)
    mats += [np.array([[0, 1e300], [1e-300, 0]]), np.array([[0, 1e200, 0], [0, 0, 1e200], [1e-250, 0, 0]]),
             np.array([[1e-310, 1], [0, 1e-310]]), np.array([[0, 1.0], [5e-324, 0]]),
             np.array([[0, 1e150], [1e-150, 0]]), np.array([[3.0, 0, 0], [0, 0, 0], [7.0, 0, 1e-300]])]
    for N in mats:
        got = float(B.perron_upper(N[None])[0])
        if math.isfinite(got):
            assert _exact_roots_above(N, got) == 0, (N.tolist(), got)


def test_perron_upper_gives_no_finite_bound_for_infinite_or_nan_entries():
    """rho is infinite (or undefined) there: any finite number would be a false bound. What comes back is
    inf or NaN, and the norm search maps NaN to 'no bound' (a finite-entry matrix whose rho overflows
    likewise)."""
    for N in ([[1.0, np.inf], [1.0, 1.0]], [[np.nan, 0.0], [0.0, 1.0]], [[1e308, 1e308], [1e308, 1e308]]):
        got = float(B.perron_upper(np.array(N)[None])[0])
        assert not got < math.inf, (N, got)  # rho = 2e308 for the last: beyond the floats


@pytest.mark.parametrize("name", sorted(ODD) + ["odd.urdf", "rp", "planar3"])
def test_odd_robots_k_c_and_k_g_are_not_below_what_is_attained(name, tmp_path):
    """Every odd robot above (huge, tiny and subnormal masses next to unit ones; prismatic joints with
    asymmetric, +-1000 and 2e-6 wide limits; twists and offsets that are not multiples of pi/2; a massless
    link; one joint; a URDF with a tilted axis, an rpy-rotated prismatic joint and rotated inertias): the
    certified k_c and k_g are at least the largest ||C||/||qd|| and ||dg/dq|| found by dense sampling,
    the edges and Nelder-Mead (the exact polynomials, by sympy). Held everywhere; the closest were
    RP-narrow's k_g and 2R-huge's k_c (bound/attained 1.000000..1.05)."""
    if name == "odd.urdf":
        path = tmp_path / "odd.urdf"
        path.write_text(ODD_URDF)
        robot = lk.load_robot(str(path))
    elif name in ODD:
        robot = ODD[name]()
    else:
        robot = lk.load_robot(name)
    kc, _ = B.coriolis_k(robot)
    kg, _ = B.gravity_gradient_k(robot)
    c_seen, g_seen = _attained(robot)
    assert c_seen <= float(kc) * (1 + 1e-12) + 1e-300
    assert g_seen <= float(kg) * (1 + 1e-9) + 1e-300


def _random_robot(seed):
    """A random DH arm of 2-4 joints (the review's fuzzer): 30 % prismatic joints with random limits, masses
    0, 1, a fraction or 10^-8 .. 10^8, random twists (some pi/2, some not), offsets and gravity."""
    rnd = random.Random(seed)
    n = rnd.choice([2, 3, 3, 4])
    rows = []
    for _ in range(n):
        kind = "prismatic" if rnd.random() < 0.3 else "revolute"
        m = rnd.choice([Rat(1), Rat(rnd.randint(1, 9), rnd.randint(1, 5)), Rat(10 ** rnd.randint(-8, 8)), Rat(0)])
        kw = {"kind": kind, "a": Rat(rnd.randint(-5, 5), 5),
              "alpha": rnd.choice([0, sp.pi / 2, -sp.pi / 2, Rat(rnd.randint(-9, 9), 7)]),
              "d": Rat(rnd.randint(-3, 3), 4), "theta": rnd.choice([0, sp.pi / 2, Rat(1, 3)]), "mass": m,
              "com": sp.Matrix([Rat(rnd.randint(-5, 5), 10) for _ in range(3)]),
              "inertia": sp.diag(*[Rat(rnd.randint(0, 9), 10) for _ in range(3)])}
        if kind == "prismatic":
            lo = Rat(rnd.randint(-20, 10), rnd.choice([1, 10, 100]))
            kw["limits"] = (lo, lo + Rat(rnd.randint(1, 40), rnd.choice([1, 10, 100])))
        rows.append(DHRow(**kw))
    g = sp.Matrix([Rat(rnd.randint(-3, 3)), Rat(rnd.randint(-3, 3)), Rat(-981, 100)])
    return _mk(f"fuzz{seed}", rows, g=g)


@pytest.mark.parametrize("seed", [9, 20, 29, 34])
def test_random_arms_k_c_and_k_g_are_not_below_what_is_attained(seed):
    """Random arms (2-4 joints, mixed kinds, masses from 0 to 1e8, random twists and limits; the review ran
    40 such arms through the same comparison, none below): each certified bound is at least the sampled and
    locally maximised value."""
    robot = _random_robot(seed)
    kc, _ = B.coriolis_k(robot)
    kg, _ = B.gravity_gradient_k(robot)
    c_seen, g_seen = _attained(robot, samples=1000, refine=3)
    assert c_seen <= float(kc) * (1 + 1e-12) + 1e-300
    assert g_seen <= float(kg) * (1 + 1e-9) + 1e-300


def _mp_truth(robot):
    Ci, G = _exprs(robot)
    q = list(robot.q)
    fc = sp.lambdify([q], [m.tolist() for m in Ci], "mpmath")
    fg = sp.lambdify([q], G.tolist(), "mpmath")

    def stat_c(x):
        Cs = [mpmath.matrix(m) for m in fc([mpmath.mpf(float(v)) for v in x])]
        M1 = sum((c.T * c for c in Cs), mpmath.zeros(robot.n))
        M2 = sum((c * c.T for c in Cs), mpmath.zeros(robot.n))
        return mpmath.sqrt(max(min(max(mpmath.eigsy(M1)[0]), max(mpmath.eigsy(M2)[0])), 0))

    def stat_g(x):
        return max(abs(e) for e in mpmath.eigsy(mpmath.matrix(fg([mpmath.mpf(float(v)) for v in x])))[0])

    return stat_c, stat_g


def _gravity_enclosure(robot):
    R = robot.ring
    g = E.numeric_polys(robot, robot.g_poly)
    return E.InertiaEnclosure(robot, [[R.diff(g[a], k) for k in range(robot.n)] for a in range(robot.n)])


@pytest.mark.parametrize("name", ["rp", "2R-huge", "RP-wide", "3R-offsets", "RRP", "PRR-twist"])
def test_box_bounds_on_tiny_boxes_are_above_the_exact_values(name):
    """Boxes of half-widths 2^-40 .. 2^-4 (where every rounding term counts: the bound is within 1e-9 of
    the value): the box bounds of coriolis_boxes (against min of the two sqrt lambda_max statistics, which
    each of its bounds bounds) and of gravity_boxes (against ||dg/dq||_2) are above the 40-digit values at
    the centre and at three corners. Held: the largest value/bound ratio seen was 1 - 1e-9 (BLANKET)."""
    mpmath.mp.dps = 40
    robot = ODD[name]() if name in ODD else lk.load_robot(name)
    stat_c, stat_g = _mp_truth(robot)
    rng = np.random.default_rng(3)
    for enc, fn, stat in ((E.enclosure(robot), B.coriolis_boxes, stat_c),
                          (_gravity_enclosure(robot), B.gravity_boxes, stat_g)):
        if not enc.dims:
            continue
        rc, rh = enc.root()
        d = len(rc)
        H = np.minimum(2.0 ** rng.integers(-40, -3, (12, d)).astype(float), rh / 4)
        lo, hi = rc - rh + H, rc + rh - H
        lo = np.maximum(lo, [(-math.pi if robot.kinds[k] == "revolute" else float(robot.chain.bodies[k].limits[0]))
                             for k in enc.dims])
        hi = np.minimum(hi, [(math.pi if robot.kinds[k] == "revolute" else float(robot.chain.bodies[k].limits[1]))
                             for k in enc.dims])
        C = rng.uniform(lo, hi, (12, d))
        ub = fn(enc)(C, H)[0]
        for b in range(12):
            for p in [C[b]] + [C[b] + H[b] * rng.choice([-1.0, 1.0], d) for _ in range(3)]:
                x = np.zeros(robot.n)
                x[enc.dims] = p
                assert stat(x) <= mpmath.mpf(float(ub[b])), (name, fn.__name__, C[b], H[b])


@pytest.mark.parametrize("name", ["3R-offsets", "RRP", "odd.urdf", "2R-zero-mass"])
def test_box_bounds_hold_on_random_boxes_and_their_corners(name, tmp_path):
    """120 random boxes (half-widths root/1 .. root/128, some the whole root box) of odd robots, 150 points in
    each including its corners: no point above its box's bound (k_c statistic and ||dg/dq||_2)."""
    if name == "odd.urdf":
        path = tmp_path / "odd.urdf"
        path.write_text(ODD_URDF)
        robot = lk.load_robot(str(path))
    else:
        robot = ODD["3R-zero-mass" if name == "2R-zero-mass" else name]()
    ci, gg = _numeric(robot)
    rng = np.random.default_rng(5)

    def c_stat(Q):
        X = ci(Q)
        lam = np.minimum(np.linalg.eigvalsh(np.einsum("sikj,sikl->sjl", X, X))[:, -1],
                         np.linalg.eigvalsh(np.einsum("sikj,silj->skl", X, X))[:, -1])
        return np.sqrt(np.maximum(lam, 0)) * (1 - 1e-12)

    def g_stat(Q):
        return np.linalg.norm(gg(Q), ord=2, axis=(1, 2)) * (1 - 1e-12)

    for enc, fn, stat in ((E.enclosure(robot), B.coriolis_boxes, c_stat),
                          (_gravity_enclosure(robot), B.gravity_boxes, g_stat)):
        if not enc.dims:
            continue
        rc, rh = enc.root()
        d = len(rc)
        H = rh * 2.0 ** -rng.integers(0, 8, (120, d)).astype(float)
        C = rc + (rh - H) * rng.uniform(-1, 1, (120, d))
        ub = fn(enc)(C, H)[0]
        for b in range(120):
            U = rng.uniform(-1, 1, (150, d))
            k = min(150, 2 ** d)
            U[:k] = np.array(list(np.ndindex(*(2,) * d)))[:k] * 2 - 1
            Q = np.zeros((150, robot.n))
            Q[:, enc.dims] = C[b] + H[b] * U
            assert stat(Q).max() <= ub[b], (name, fn.__name__, C[b], H[b])


def _exact_fourier(robot, enc, e):
    """The exact Fourier coefficients of D's entry e (enc.pairs order): key frequency tuple -> complex."""
    A = robot.ring.angle_sums
    names = A.ctx.names()
    L = A.from_trig(enc._taylor[3][e])
    out = {}
    for monom, c in zip(L.monoms(), L.coeffs()):
        key, jpow = [0] * len(enc.dims), 0
        for nm, ex in zip(names, monom):
            if not ex:
                continue
            if nm == "J":
                jpow = int(ex)
            else:
                assert nm[0] in "zw"
                a = enc.dims.index(int(nm[1:]) - 1)
                key[a] += int(ex) if nm[0] == "z" else -int(ex)
        out[tuple(key)] = out.get(tuple(key), 0) + complex(Fraction(int(c.p), int(c.q))) * 1j ** jpow
    return out


@pytest.mark.parametrize("name", ["puma560", "3R-offsets"])
def test_fourier_coefficients_are_within_their_stated_error(name):
    """The Fourier caps (the binding bound on the UR5) rest on |F~ - F| <= eps per coefficient (Higham's FFT
    bound, times 100). Against the exact coefficients of the Laurent form (lyapkit.algebra.AngleSums,
    z^k <-> exp(i k.q)) every float coefficient of every D entry is within its eps; the largest
    |F~ - F| / eps seen was 6e-4 (planar3) and 1.6e-4 (PUMA)."""
    robot = ODD[name]() if name in ODD else lk.load_robot(name)
    enc = E.enclosure(robot)
    F, eps, freqs = enc.fourier_series()
    keys = [tuple(int(f[k]) for f in freqs) for k in range(F.shape[1])]
    assert set().union(*(_exact_fourier(robot, enc, e).keys() for e in range(len(enc.pairs)))) <= set(keys)
    for e in range(len(enc.pairs)):
        exact = _exact_fourier(robot, enc, e)
        err = np.array([abs(F[e, k] - exact.get(key, 0)) for k, key in enumerate(keys)])
        assert (err <= eps[e]).all(), (e, err.max(), eps[e])


@pytest.mark.parametrize("name", ["planar3", "3R-offsets", "3R-spatial"])
def test_fourier_caps_bound_every_entry_everywhere(name):
    """The global caps themselves: at 3000 random configurations and the grid of edges, every Christoffel
    coefficient |C_i[k, j](q)| is at most its cap from D's Fourier series (the combination taken per
    frequency), and every |d g_a / d q_b| at most its cap from dg/dq's series (exact polynomials by sympy)."""
    robot = ODD[name]() if name in ODD else lk.load_robot(name)
    ci, gg = _numeric(robot)
    Q = _points(robot, 3000, np.random.default_rng(11))
    cap_c = B._christoffel_sup(E.enclosure(robot))
    assert cap_c is not None
    assert (np.abs(ci(Q)).max(axis=0) <= cap_c * (1 - 1e-12)).all()
    enc = _gravity_enclosure(robot)
    cap_g = enc.fourier_sup()
    if cap_g is not None:
        assert (np.abs(gg(Q)).max(axis=0) <= cap_g * (1 - 1e-12)).all()


@pytest.mark.parametrize("budget", [1, 3, 9, 40])
def test_a_norm_search_cut_short_by_its_budget_is_still_sound(budget, monkeypatch):
    """NORM_BOXES reached at once (1: the root box alone; 3 and 9: one or a few rounds) with the other
    searches disabled (CORIOLIS_TERMS = 0, GRAVITY_BOXES = GRAVITY_SPECTRUM_BOXES = 1): the bounds are looser but never below
    what is attained, and never below the full-budget bounds."""
    robot = ODD["3R-offsets"]()
    full_c, full_g = float(B.coriolis_k(robot)[0]), float(B.gravity_gradient_k(robot)[0])
    monkeypatch.setattr(B, "NORM_BOXES", budget)
    monkeypatch.setattr(B, "CORIOLIS_TERMS", 0)
    monkeypatch.setattr(B, "GRAVITY_BOXES", 1)
    monkeypatch.setattr(B, "GRAVITY_SPECTRUM_BOXES", 1)  # its budget beside the vertex bounds
    robot = ODD["3R-offsets"]()  # a fresh model object: the caches are per object
    kc, kg = float(B.coriolis_k(robot)[0]), float(B.gravity_gradient_k(robot)[0])
    c_seen, g_seen = _attained(robot, samples=600, refine=2)
    assert c_seen <= kc and g_seen <= kg * (1 + 1e-9)
    assert kc >= full_c * (1 - 1e-6) and kg >= full_g * (1 - 1e-6)


def test_same_bounds_on_a_fresh_model_and_a_second_search():
    """Determinism: two models loaded separately give the same exact k_c and k_g, and norm_search run twice
    on one enclosure gives the same bound and box count."""
    a, b = lk.load_robot("puma560"), lk.load_robot("puma560")
    assert B.coriolis_k(a)[0] == B.coriolis_k(b)[0]
    assert B.gravity_gradient_k(a)[0] == B.gravity_gradient_k(b)[0]
    enc = E.enclosure(a)
    r1 = B.norm_search(enc, B.coriolis_boxes(enc), 600, B.NORM_TOL)
    r2 = B.norm_search(enc, B.coriolis_boxes(enc), 600, B.NORM_TOL)
    assert (r1["bound"], r1["boxes"]) == (r2["bound"], r2["boxes"])


def test_christoffel_check_rejects_terms_it_can_see():
    """A qd^2 term in one entry of C: the model is refused (no k_c bounds it); an extra term linear in qd: the
    exact check says no (so the norm search, which bounds the Christoffel form of D, is not used for that C)."""
    r = lk.load_robot("planar2")
    R = r.ring
    assert B._christoffel_of_d(r)
    r = with_polys(r, C_poly=lambda C: _set(C, 0, 0, R.reduce(C[0][0] + R.qd_(0) * R.qd_(0))))
    with pytest.raises(ModelError, match="not linear in qd"):
        B._christoffel_of_d(r)
    r = with_polys(lk.load_robot("planar2"), C_poly=lambda C: _set(C, 0, 1, R.reduce(C[0][1] + R.sin(1) * R.qd_(0))))
    assert not B._christoffel_of_d(r)


# -- holes found by the review, fixed (each failed before its fix) ------------------------------------------

def test_a_velocity_free_term_in_c_is_refused():
    """Hole (fixed): ``_christoffel_of_d`` and the coefficient sum ``coriolis_bound`` looked only at dC/dqd_i, so
    planar2 with cos(q1) added to C[0][0] passed the exact Christoffel check and got k_c = 0.866026 (the
    unmodified value), while at q = 0, qd = 1e-3 e_1 its ||C(q, qd)||_2 is 1.0 > k_c ||qd|| = 8.7e-4 (and at
    qd = 0 no finite k_c exists). Now every k_c requires C = sum_i qd_i dC/dqd_i exactly and refuses the model
    in one line; a C linear in qd is still accepted."""
    r = lk.load_robot("planar2")
    R = r.ring
    ok = float(B.coriolis_k(r)[0])
    assert ok == pytest.approx(0.866026, rel=1e-5)
    r = with_polys(r, C_poly=lambda C: _set(C, 0, 0, R.reduce(C[0][0] + R.cos(0))))
    with pytest.raises(ModelError, match="not linear in qd"):
        B.require_linear_in_qd(r)
    with pytest.raises(ModelError, match="not linear in qd"):
        B.coriolis_bound(r)
    r2 = lk.load_robot("planar2")
    R2 = r2.ring
    r2 = with_polys(r2, C_poly=lambda C: _set(C, 1, 1, R2.reduce(C[1][1] + R2.qd_(0) * R2.qd_(1))))  # degree 2: refused
    with pytest.raises(ModelError, match="not linear in qd"):
        B.coriolis_k(r2)


def test_a_models_parameters_cannot_change_in_place():
    """Hole (fixed): ``_GRAVITY``, ``_CORIOLIS`` and ``enclosure``'s cache are keyed by the model object, while
    the polynomials are read through ``robot.params``: planar2's k_g = 21.1052, then ``robot.params[m2] = 10``
    and gravity_gradient_k still returned 21.1052 although ||dg/dq||_2 at q = (pi/2, 0) is then 171.675. A
    model's parameters are now read-only (a model with other values is a new model), and that new model gets
    its own bounds."""
    r = lk.load_robot("planar2")
    kg_before = float(B.gravity_gradient_k(r)[0])
    assert kg_before == pytest.approx(21.1052, rel=1e-5)
    m2 = next(s for s in r.params if str(s) == "m2")
    with pytest.raises(TypeError):
        r.params[m2] = sp.Integer(10)
    heavy = lk.load_robot("planar2", params={"m2": 10})
    kg = float(B.gravity_gradient_k(heavy)[0])
    _, G = _exprs(heavy)
    at = np.array(G.subs({heavy.q[0]: sp.pi / 2, heavy.q[1]: 0}), float)
    assert np.linalg.norm(at, 2) <= kg
    assert float(B.gravity_gradient_k(r)[0]) == kg_before
