"""The angle-sum form of the dynamics (issue 15): exact, and what makes long chains' sympy matrices cheap.

:class:`lyapkit.algebra.AngleSums` maps the reduced trigonometric polynomials onto reduced Laurent
polynomials in z = e^{iq}; the sympy matrices of a Manipulator are read off that form when it is
shorter, and C is computed there from D. Every test here compares against the exact polynomial
forms the checks use, so a wrong conversion, derivative or Christoffel sum fails.
"""

from __future__ import annotations

import random

import flint
import pytest
import sympy as sp

import lyapkit as lk
from lyapkit.algebra import TrigRing
from lyapkit.dynamics import derive_dynamics
from lyapkit.models.dh import DHRow, chain_from_dh


def _random_poly(R, rng, terms=12):
    """A random trigonometric polynomial in R: products of c_i, s_i, prismatic q_i, qd_i."""
    atoms = []
    for i, k in enumerate(R.kinds):
        atoms += [R.cos(i), R.sin(i)] if k == "revolute" else [R.var(i)]
        atoms.append(R.qd_(i))
    p = R.zero
    for _ in range(terms):
        m = R.const(rng.randint(-9, 9))
        for _ in range(rng.randint(0, 5)):
            m *= rng.choice(atoms)
        p += m
    return R.reduce(p)


def planar(n, symbolic=True):
    g = sp.Symbol("g", real=True)
    params = {g: sp.Rational(981, 100)}
    rows = []
    for i in range(1, n + 1):
        m, l, lc, I = sp.symbols(f"m{i} l{i} lc{i} I{i}", real=True)
        params.update({m: 1 + sp.Rational(i, 7), l: 1, lc: sp.Rational(1, 2), I: sp.Rational(1, 12)})
        rows.append(DHRow(a=l, mass=m, com=sp.Matrix([lc - l, 0, 0]), inertia=sp.diag(0, 0, I)))
    return derive_dynamics(chain_from_dh(f"planar{n}", rows, gravity=sp.Matrix([0, -g, 0]), params=params),
                           symbolic=symbolic)


@pytest.mark.parametrize("kinds", [["revolute"], ["revolute", "revolute", "revolute"],
                                   ["revolute", "prismatic", "revolute"]])
def test_conversion_is_exact_and_commutes_with_diff(kinds):
    R = TrigRing(kinds, [])
    A = R.angle_sums
    rng = random.Random(7)
    for _ in range(20):
        p = _random_poly(R, rng)
        L = A.from_trig(p)
        # back through sympy (expand_trig of the angle sums) to the same normal form
        assert R.from_expr(A.to_expr(L)) == p
        for i in range(R.n):
            assert A.diff(L, i) == A.from_trig(R.diff(p, i))
        # a ring homomorphism: products map to products
        p2 = _random_poly(R, rng, terms=4)
        assert A.from_trig(R.reduce(p * p2)) == A.reduce(L * A.from_trig(p2))


def test_angle_sums_read_off_correctly():
    R = TrigRing(["revolute", "revolute", "revolute"], [])
    A = R.angle_sums
    q1, q2, q3 = R.q
    for expr in (sp.cos(q1 + q2), sp.sin(q1 - q3), 3 * sp.cos(q1 + q2 + q3) - sp.sin(q2) / 2,
                 sp.cos(q1) ** 2, sp.sin(2 * q2 - q3), sp.Integer(5)):
        p = R.from_expr(expr)
        back = A.to_expr(A.from_trig(p))
        assert sp.expand(sp.expand_trig(back - expr)) == 0, (expr, back)
    assert A.to_expr(A.from_trig(R.from_expr(sp.cos(q1 + q2 + q3)))) == sp.cos(q1 + q2 + q3)


def test_an_imaginary_laurent_form_is_refused():
    """terms() reads a real polynomial's form; a non-real one (J alone) is an error, not a wrong answer."""
    A = TrigRing(["revolute"], []).angle_sums
    with pytest.raises(ArithmeticError, match="not real"):
        A.terms(A.gen("J"))


def test_compact_form_keeps_monomials_for_multiple_angles():
    R = TrigRing(["revolute", "revolute"], [])
    q1, q2 = R.q
    assert R.compact(R.from_expr(sp.cos(q1) * sp.cos(q2) - sp.sin(q1) * sp.sin(q2))) == sp.cos(q1 + q2)
    # cos^2 (2 monomials with the constant) would be (1 + cos 2q)/2: no shorter, and a multiple angle
    c2 = R.from_expr(sp.cos(q2) ** 2 + 1)
    assert R.compact(c2) == sp.cos(q2) ** 2 + 1
    puma = lk.load_robot("puma560")
    for M in (puma.D, puma.C, puma.g):
        assert not any(a.is_Mul and a.args[0].is_Integer and abs(a.args[0]) > 1
                       for e in M for f in e.atoms(sp.cos, sp.sin) for a in sp.Add.make_args(f.args[0]))


@pytest.mark.parametrize("robot", ["planar3", "puma560", "rp", "stewart"])
def test_matrices_from_angle_sums_equal_the_polynomials(robot):
    r = lk.load_robot(robot)
    A, n = r.ring.angle_sums, r.n
    for a in range(n):
        for b in range(n):
            assert r.C_angle_sums[a][b] == A.from_trig(r.C_poly[a][b])  # Christoffel in the Laurent ring
            assert r.D_angle_sums[a][b] == A.from_trig(r.D_poly[a][b])
        assert r.g_angle_sums[a] == A.from_trig(r.g_poly[a])
    for M, polys in ((r.D, r.D_poly), (r.C, r.C_poly), (r.g, [[p] for p in r.g_poly])):
        for i, row in enumerate(polys):
            for j, p in enumerate(row):
                assert r.ring.from_expr(M[i, j]) == p, (robot, i, j)


def test_planar_chain_sympy_matrices_are_small_and_exact():
    """A planar 8-link chain, symbolic: the printed forms use angle sums and agree with the polynomials."""
    r = planar(8)
    q = r.q
    assert r.g[0].has(sp.cos(sum(q)))
    assert len(sp.Add.make_args(r.D[0, 0])) < len(r.D_poly[0][0]) / 3  # 128 against 510
    assert sum(len(sp.Add.make_args(e)) for e in r.C) < sum(len(p) for row in r.C_poly for p in row) / 5
    # exact agreement at a rational state (cos, sin on the unit circle by Pythagorean triples)
    rng = random.Random(3)
    triples = [(3, 4, 5), (5, 12, 13), (8, 15, 17), (7, 24, 25)]
    cs = []
    for _ in range(8):
        a, b, c = rng.choice(triples)
        cs.append((flint.fmpq(a * rng.choice((1, -1)), c), flint.fmpq(b * rng.choice((1, -1)), c)))
    qd = [flint.fmpq(rng.randint(-5, 5), 3) for _ in range(8)]
    params = {s: r.params[s] for s in r.ring.params}
    angle = {qi: sp.atan2(sp.Rational(int(s.p), int(s.q)), sp.Rational(int(c.p), int(c.q))) for qi, (c, s) in zip(q, cs)}
    values = {**angle, **{v: sp.Rational(int(x.p), int(x.q)) for v, x in zip(r.qd, qd)}, **params}
    for (i, j) in ((0, 0), (2, 5), (7, 1)):
        for M, P in ((r.D, r.D_poly), (r.C, r.C_poly)):
            exact = r.ring.evaluate(P[i][j], cs, qd, params=params)
            got = sp.N(M[i, j].subs(values), 50)  # 50 digits at the exact angles atan2(s, c)
            assert abs(got - sp.Rational(int(exact.p), int(exact.q))) < sp.Rational(1, 10 ** 40), (i, j)


@pytest.mark.parametrize("seed", range(4))
def test_random_dh_chains_print_their_own_dynamics(seed):
    """Random 4-joint DH chains (twists, offsets, a prismatic joint, centres of mass off the axes): every
    printed entry of D, C and g converts back to exactly the polynomial the checks use."""
    rng = random.Random(seed)
    rows = []
    for i in range(4):
        frac = lambda: sp.Rational(rng.randint(-9, 9), rng.choice((4, 5, 10)))  # noqa: E731
        prismatic = i == 1 + seed % 3
        rows.append(DHRow(a=frac(), alpha=rng.choice((0, sp.pi / 2, -sp.pi / 2, sp.pi)), d=frac(),
                          theta=rng.choice((0, sp.pi / 2)),
                          kind="prismatic" if prismatic else "revolute", mass=1 + sp.Rational(i, 3),
                          com=sp.Matrix([frac(), frac(), frac()]), inertia=sp.diag(1, 2, sp.Rational(5, 2)) / 10,
                          limits=(sp.Rational(-1, 2), sp.Rational(1, 2)) if prismatic else None))
    r = derive_dynamics(chain_from_dh(f"random{seed}", rows, gravity=sp.Matrix([0, 0, -10])))
    for M, polys in ((r.D, r.D_poly), (r.C, r.C_poly), (r.g, [[p] for p in r.g_poly])):
        for i, row in enumerate(polys):
            for j, p in enumerate(row):
                assert r.ring.from_expr(M[i, j]) == p, (seed, i, j)


def test_float_view_of_a_large_robot_is_the_rounded_exact_one():
    """The dynamics report builds a URDF robot's entries with Float coefficients directly; they equal the
    exact entries rounded (what round_floats did to every entry before)."""
    from pathlib import Path

    from lyapkit.report.dynamics import _compact_entries, _number, round_floats

    erd = next(Path(p) for p in __import__("sys").path
               if (Path(p) / "cmeel.prefix/share/example-robot-data/robots").is_dir())
    r = lk.load_robot(str(erd / "cmeel.prefix/share/example-robot-data/robots/ur_description/urdf/ur5_robot.urdf"))
    shown = 0
    for label, terms, build in _compact_entries(r):
        if terms > 200:
            continue
        shown += 1
        assert build(_number(4)) == round_floats(build(None), 4), label
    assert shown > 10


def test_limited_conversion_equals_the_full_one_or_gives_up():
    """from_trig(p, limit): joint by joint, the same image as the one-shot conversion, or None once a
    step grows past the limit (what keeps a spatial arm's printed D from an 8 s, 1.8 million term detour)."""
    for name in ("puma560", "rp", "planar3"):
        r = lk.load_robot(name)
        A = r.ring.angle_sums
        for p in [*r.g_poly, r.P_poly, *(x for row in r.D_poly for x in row)]:
            assert A.from_trig(p, limit=10 ** 9) == A.from_trig(p)
    R = TrigRing(["revolute"] * 3, [])
    p = R.reduce((R.cos(0) * R.cos(1) * R.cos(2)) ** 2)  # 4 monomials, 14 Laurent terms
    A = R.angle_sums
    assert A.from_trig(p, limit=4) is None and A.from_trig(p, limit=100) == A.from_trig(p)
    assert lk.load_robot("planar3").angle_sums_help and not lk.load_robot("puma560").angle_sums_help
