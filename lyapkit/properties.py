"""Structural properties of a manipulator model, each with its evidence.

Every check returns a :class:`~lyapkit.verdict.CheckResult`:

* identities (symmetry of D, skew-symmetry of N = Ddot - 2C, the energy
  identity qd^T N qd = 0, agreement with an independent Lagrangian
  derivation, linearity in the parameters) are decided exactly: the
  difference is reduced to the canonical normal form of
  :mod:`lyapkit.algebra` and is the zero polynomial or not. A non-zero normal
  form is a proof that the identity fails; the counterexample is an exact
  rational state where the difference is non-zero;
* positive definiteness of D is checked by exact LDL^T at exact rational
  configurations (points on the unit circle), with the eigenvalue range over
  the same samples reported in floats. Samples are evidence, not a proof
  for all q; certified bounds over all configurations belong to
  :mod:`lyapkit.certify`.

Any check that takes a matrix (``D=`` or ``C=``) checks that matrix instead of
the model's own, which is how a hand-derived C is audited.
"""

from __future__ import annotations

import math
import random
from fractions import Fraction

import numpy as np
import sympy as sp

from .exact import ldl, to_fraction
from .errors import InputError
from .verdict import FAILS, HOLDS, CheckResult

__all__ = [
    "as_polys",
    "check_symmetric",
    "check_positive_definite",
    "check_skew_symmetry",
    "check_energy_identity",
    "check_coriolis_consistency",
    "check_lagrangian",
    "check_regressor",
    "run_checks",
    "rational_configuration",
]


# -- helpers -------------------------------------------------------------------
def as_polys(robot, M, what):
    """A user-given matrix (D or C) as the robot's exact polynomials; None when M is None.

    ``what`` names the matrix in error messages (InputError for a wrong size
    or an entry that is not a trigonometric polynomial in the joint variables).
    """
    if M is None:
        return None
    M = sp.Matrix(M)
    if robot.substituted:
        M = M.subs(robot.substituted)
    if M.shape != (robot.n, robot.n):
        raise InputError(f"{what}: expected a {robot.n}x{robot.n} matrix for {robot.name}, got {M.shape[0]}x{M.shape[1]}")
    try:
        return [[robot.ring.from_expr(M[i, j]) for j in range(robot.n)] for i in range(robot.n)]
    except ValueError as exc:
        raise InputError(f"{what}: {exc}") from None


def rational_configuration(robot, rng):
    """A random exact configuration: (cos, sin) rational pairs / rational lengths.

    Returns ``(point, angles)`` where ``point`` is what
    :meth:`TrigRing.evaluate` takes and ``angles`` the float joint values.
    """
    pts, angles = [], []
    # a parallel platform's pose coordinates are a chart of its workspace box (the z-y-x angles are
    # singular at theta = +-pi/2): its angles are sampled inside the box, a serial arm's on the circle
    platform = robot.chain.platform is not None
    for b in robot.chain.bodies:
        if b.kind == "revolute":
            theta = rng.uniform(*((float(v) for v in b.limits) if platform else (-math.pi, math.pi)))
            t = Fraction(math.tan(theta / 2)).limit_denominator(4096 if platform else 64)
            if platform and not float(b.limits[0]) <= 2 * math.atan(float(t)) <= float(b.limits[1]):
                t = Fraction(math.tan(theta / 2))  # a narrow box: the float's exact value stays in it
            c, s = (1 - t * t) / (1 + t * t), 2 * t / (1 + t * t)
            pts.append((c, s))
            angles.append(2 * math.atan(float(t)))
        else:
            lo, hi = (float(v) for v in b.limits) if b.limits else (-1.0, 1.0)
            u = rng.uniform(lo, hi)
            x = Fraction(u).limit_denominator(1000)
            if platform and not lo <= x <= hi:
                x = Fraction(u)  # a narrow box: the float's exact value stays in it
            pts.append(x)
            angles.append(float(x))
    return pts, angles


def _rand_vec(rng, n):
    return [Fraction(rng.randint(-20, 20), rng.randint(1, 5)) for _ in range(n)]


def _find_nonzero(robot, polys, rng, tries=20, with_qdd=False):
    """An exact state where some polynomial of ``polys`` is non-zero."""
    R = robot.ring
    for _ in range(tries):
        pts, angles = rational_configuration(robot, rng)
        qd = _rand_vec(rng, robot.n)
        qdd = _rand_vec(rng, robot.n) if with_qdd else None
        for idx, p in polys:
            v = R.evaluate(p, pts, qd, qdd, robot.params)
            if v != 0:
                ce = {"q": [round(a, 6) for a in angles], "qd": [str(x) for x in qd], "entry": idx,
                      "value": float(to_fraction(v))}
                if qdd is not None:
                    ce["qdd"] = [str(x) for x in qdd]
                return ce
    return None


def _identity(robot, name, diffs, holds_detail, fail_what, method="exact identity", with_qdd=False):
    nonzero = [(idx, p) for idx, p in diffs if not p.is_zero()]
    if not nonzero:
        return CheckResult(name, HOLDS, holds_detail, method)
    ce = _find_nonzero(robot, nonzero, random.Random(1), with_qdd=with_qdd)
    idx = tuple(i + 1 for i in (nonzero[0][0] if ce is None else ce["entry"]))
    if ce is not None:
        ce["entry"] = idx
    where = "" if ce is None else f" (= {ce['value']:.6g} at q = {ce['q']}, qd = {ce['qd']})"
    return CheckResult(name, FAILS, f"{fail_what} entry {idx} is not identically zero{where}", method,
                       counterexample=ce or {"entry": idx})


# -- the checks ------------------------------------------------------------------
def check_symmetric(robot, D=None) -> CheckResult:
    """D(q) = D(q)^T as an exact identity."""
    Dp = as_polys(robot, D, "D") or robot.D_poly
    n = robot.n
    diffs = [((i, j), robot.ring.reduce(Dp[i][j] - Dp[j][i])) for i in range(n) for j in range(i + 1, n)]
    return _identity(robot, "D symmetric", diffs, "D - D^T reduces to the zero polynomial", "D - D^T")


def axis_configurations(robot):
    """Exact configurations where a serial chain's D(q) is most often singular, if anywhere: every revolute joint
    at 0 and every prismatic one at the middle of its limits, then each joint moved alone to pi/2, pi and -pi/2
    (revolute) or to its limits (prismatic). (point, angles) pairs as :func:`rational_configuration` gives; none
    for a platform (its pose angles live in a box)."""
    if robot.chain.platform is not None:
        return []

    def rational(v):  # a joint limit as a Fraction, None where it is irrational
        v = sp.sympify(v)  # safe: a parsed model number (a joint limit), not user text
        return Fraction(int(v.p), int(v.q)) if v.is_Rational else None

    base, moves = [], []
    for b in robot.chain.bodies:
        if b.kind == "revolute":
            base.append(((Fraction(1), Fraction(0)), 0.0))
            moves.append([((Fraction(0), Fraction(1)), math.pi / 2), ((Fraction(-1), Fraction(0)), math.pi),
                          ((Fraction(0), Fraction(-1)), -math.pi / 2)])
            continue
        ends = [x for x in map(rational, b.limits or ()) if x is not None]
        if len(ends) == 2:
            mid = sum(ends) / 2
        else:  # an irrational limit: a rational near the middle (no limits: 0)
            mid = Fraction(sum(float(v) for v in b.limits) / 2) if b.limits else Fraction(0)
        base.append((mid, float(mid)))
        moves.append([(x, float(x)) for x in ends])
    out = [base] + [base[:i] + [m] + base[i + 1:] for i, ms in enumerate(moves) for m in ms]
    return [([p for p, _ in conf], [a for _, a in conf]) for conf in out]


def check_positive_definite(robot, samples=64, seed=0, D=None, extra=()) -> CheckResult:
    """D(q) > 0 by exact LDL^T at sampled rational configurations (``extra`` ones first: (point, angles) pairs)."""
    Dp = as_polys(robot, D, "D") or robot.D_poly
    R, rng = robot.ring, random.Random(seed)
    lo, hi = math.inf, -math.inf
    extra = list(extra)
    for k in range(samples + len(extra)):
        pts, angles = extra[k] if k < len(extra) else rational_configuration(robot, rng)
        M = [[R.evaluate(Dp[i][j], pts, None, None, robot.params) for j in range(robot.n)] for i in range(robot.n)]
        res = ldl(M)
        if not res.positive_definite:
            k = res.failing_index
            z = [str(x) for x in res.witness]
            return CheckResult("D positive definite (sampled q)", FAILS,
                               f"pivot {k + 1} of LDL^T is {float(res.pivots[k]):.6g} <= 0 at q = "
                               f"{[round(a, 6) for a in angles]} (z = {z} gives z^T D z <= 0)",
                               "exact LDL^T", counterexample={"q": angles, "z": z, "pivot": str(res.pivots[k])})
        ev = np.linalg.eigvalsh(np.array([[float(to_fraction(x)) for x in row] for row in M]))
        lo, hi = min(lo, ev[0]), max(hi, ev[-1])
    where = " at the default parameter values" if robot.param_symbols else ""
    if robot.chain.platform is not None:
        where += " of the workspace box (the pose angles are singular at theta = +-pi/2)"
    return CheckResult("D positive definite (sampled q)", HOLDS,
                       f"exact LDL^T has positive pivots at {samples} rational configurations{where}; "
                       f"eigenvalues seen in [{lo:.4g}, {hi:.4g}] (samples: --bounds certifies d_min and d_max "
                       "for all q)",
                       "exact LDL^T at samples", data={"eig_min": lo, "eig_max": hi, "samples": samples})


def _N(robot, Cp):
    R, n = robot.ring, robot.n
    Dd = robot.Ddot_poly
    return [[R.reduce(Dd[i][j] - 2 * Cp[i][j]) for j in range(n)] for i in range(n)]


def check_skew_symmetry(robot, C=None) -> CheckResult:
    """N = Ddot - 2C is skew-symmetric: N + N^T = 0 as an exact identity."""
    Cp = as_polys(robot, C, "C") or robot.C_poly
    N = _N(robot, Cp)
    n = robot.n
    diffs = [((i, j), robot.ring.reduce(N[i][j] + N[j][i])) for i in range(n) for j in range(i, n)]
    return _identity(robot, "Ddot - 2C skew-symmetric", diffs,
                     "N + N^T reduces to the zero polynomial (N = Ddot - 2C)", "N + N^T")


def check_energy_identity(robot, C=None) -> CheckResult:
    """qd^T (Ddot - 2C) qd = 0 as an exact identity."""
    Cp = as_polys(robot, C, "C") or robot.C_poly
    R, n = robot.ring, robot.n
    N = _N(robot, Cp)
    e = R.reduce(sum((R.qd_(i) * N[i][j] * R.qd_(j) for i in range(n) for j in range(n)), R.zero))
    return _identity(robot, "qd^T (Ddot - 2C) qd = 0", [((), e)], "the quadratic form reduces to zero",
                     "qd^T N qd")


def _links_tau(robot, tau_links):
    from .lagrange import lagrangian_tau

    return tau_links if tau_links is not None else lagrangian_tau(robot)


def check_lagrangian(robot, tau_links=None) -> CheckResult:
    """tau of an independent Lagrangian derivation equals D qdd + C qd + B qd + g."""
    R = robot.ring
    tl = _links_tau(robot, tau_links)
    diffs = [((k,), R.reduce(tl[k] + robot.J_poly[k] * R.qdd_(k) + robot.B_poly[k] * R.qd_(k)
                             - robot.tau_poly[k])) for k in range(robot.n)]
    return _identity(robot, "tau (Lagrange) = D qdd + C qd + B qd + g", diffs,
                     "Euler-Lagrange equations from T and P (world kinematics) agree exactly with the model",
                     "tau difference", with_qdd=True)


def check_coriolis_consistency(robot, C=None, tau_links=None) -> CheckResult:
    """C qd equals the velocity-product terms of the Lagrangian equations."""
    Cp = as_polys(robot, C, "C") or robot.C_poly
    R, n = robot.ring, robot.n
    tl = _links_tau(robot, tau_links)
    zero_qdd = {f"qdd{k + 1}": 0 for k in range(n)}
    diffs = []
    for k in range(n):
        lag = tl[k].subs(zero_qdd) - robot.g_poly[k]
        cqd = sum((Cp[k][j] * R.qd_(j) for j in range(n)), R.zero)
        diffs.append(((k,), R.reduce(cqd - lag)))
    return _identity(robot, "C qd = Coriolis terms of Lagrange", diffs,
                     "C qd equals the velocity terms of d/dt dT/dqd - dT/dq exactly", "C qd difference")


def check_regressor(robot, tau_links=None) -> CheckResult:
    """tau = Y(q, qd, qdd) theta, linear in the standard inertial parameters.

    Two exact facts make the claim: the energy-route tau with the 10 n
    standard parameters pi kept as symbols is homogeneous of degree 1 in pi
    (so tau = Y pi with Y free of pi), and the same derivation with pi =
    theta(model parameters) equals the model's D qdd + C qd + B qd + g
    (:func:`check_lagrangian`).
    """
    from .lagrange import regressor

    name = "linear in parameters (tau = Y theta)"
    reg = regressor(robot)
    ext, lam = reg["ring"], str(reg["ring"].gen(reg["marker"]))
    lam_ix = ext.ctx.variable_to_index(lam)
    for k, t in enumerate(reg["tau"]):
        if t.is_zero():
            continue
        if t.degrees()[lam_ix] != 1 or not t.subs({lam: 0}).is_zero():
            return CheckResult(name, FAILS, f"tau[{k + 1}] is not linear in the inertial parameters",
                               "exact identity", counterexample={"entry": (k,)})
    cols = sum(1 for s in reg["pi_symbols"]
               if any(not t.derivative(str(ext.gen(s))).is_zero() for t in reg["tau"]))
    lag = check_lagrangian(robot, tau_links)
    if not lag.holds:
        return CheckResult(name, lag.verdict, f"Y theta differs from the model: {lag.detail}", "exact identity",
                           lag.counterexample)
    return CheckResult(name, HOLDS,
                       f"tau is exactly linear in the {len(reg['pi_symbols'])} standard inertial parameters "
                       f"(m, m c, I_o per link; {cols} columns of Y non-zero) and Y theta equals the model's tau",
                       "exact identity", data={"nonzero_columns": cols})


def run_checks(robot, C=None, pd_samples=64, regressor=None) -> list[CheckResult]:
    """All structural checks of the model (with an optional hand-written C).

    The regressor check keeps 10 n parameters as symbols and costs seconds
    for a 9-DOF arm; by default it runs for
    n <= 9 (``regressor=True`` forces it).
    """
    from .lagrange import lagrangian_tau

    tl = lagrangian_tau(robot)
    out = [
        check_symmetric(robot),
        check_positive_definite(robot, samples=pd_samples),
        check_skew_symmetry(robot, C),
        check_energy_identity(robot, C),
        check_coriolis_consistency(robot, C, tl),
        check_lagrangian(robot, tl),
    ]
    if regressor or (regressor is None and robot.n <= 9):
        out.append(check_regressor(robot, tl))
    if C is not None:
        out = [r if r.name in ("D symmetric", "D positive definite (sampled q)",
                               "tau (Lagrange) = D qdd + C qd + B qd + g",
                               "linear in parameters (tau = Y theta)")
               else CheckResult(r.name + " [given C]", r.verdict, r.detail, r.method, r.counterexample, r.data)
               for r in out]
    return out
