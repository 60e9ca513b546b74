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

from .algebra import TrigRing
from .certify.exact import ldl
from .errors import InputError
from .verdict import FAILS, HOLDS, CheckResult

__all__ = [
    "check_symmetric",
    "check_positive_definite",
    "check_skew_symmetry",
    "check_energy_identity",
    "check_coriolis_consistency",
    "check_lagrangian",
    "check_regressor",
    "lagrangian_regressor",
    "run_checks",
    "rational_configuration",
]


# -- helpers -------------------------------------------------------------------
def _as_polys(robot, M, what):
    if M is None:
        return None
    M = sp.Matrix(M)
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
    for b in robot.chain.bodies:
        if b.kind == "revolute":
            theta = rng.uniform(-math.pi, math.pi)
            t = Fraction(math.tan(theta / 2)).limit_denominator(1000)
            c, s = (1 - t * t) / (1 + t * t), 2 * t / (1 + t * t)
            pts.append((c, s))
            angles.append(2 * math.atan(float(t)))
        else:
            lo, hi = (float(v) for v in b.limits) if b.limits else (-1.0, 1.0)
            x = Fraction(rng.uniform(lo, hi)).limit_denominator(1000)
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
                      "value": float(Fraction(int(v.p), int(v.q)))}
                if qdd is not None:
                    ce["qdd"] = [str(x) for x in qdd]
                return ce
    return None


def _identity(robot, name, diffs, holds_detail, fail_what, method="exact identity", with_qdd=False):
    nonzero = [(idx, p) for idx, p in diffs if not p.is_zero()]
    if not nonzero:
        return CheckResult(name, HOLDS, holds_detail, method)
    ce = _find_nonzero(robot, nonzero, random.Random(1), with_qdd=with_qdd)
    idx = nonzero[0][0] if ce is None else ce["entry"]
    where = "" if ce is None else f" (= {ce['value']:.6g} at q = {ce['q']}, qd = {ce['qd']})"
    return CheckResult(name, FAILS, f"{fail_what} entry {idx} is not identically zero{where}", method,
                       counterexample=ce or {"entry": idx})


# -- the checks ------------------------------------------------------------------
def check_symmetric(robot, D=None) -> CheckResult:
    """D(q) = D(q)^T as an exact identity."""
    Dp = _as_polys(robot, D, "D") or robot.D_poly
    n = robot.n
    diffs = [((i, j), robot.ring.reduce(Dp[i][j] - Dp[j][i])) for i in range(n) for j in range(i + 1, n)]
    return _identity(robot, "D symmetric", diffs, "D - D^T reduces to the zero polynomial", "D - D^T")


def check_positive_definite(robot, samples=64, seed=0, D=None) -> CheckResult:
    """D(q) > 0 by exact LDL^T at sampled rational configurations."""
    Dp = _as_polys(robot, D, "D") or robot.D_poly
    R, rng = robot.ring, random.Random(seed)
    lo, hi = math.inf, -math.inf
    for _ in range(samples):
        pts, angles = rational_configuration(robot, rng)
        M = [[R.evaluate(Dp[i][j], pts, None, None, robot.params) for j in range(robot.n)] for i in range(robot.n)]
        res = ldl(M)
        if not res.positive_definite:
            k = res.failing_index
            z = [str(x) for x in res.witness]
            return CheckResult("D positive definite", FAILS,
                               f"pivot {k + 1} of LDL^T is {float(res.pivots[k]):.6g} <= 0 at q = "
                               f"{[round(a, 6) for a in angles]} (z = {z} gives z^T D z <= 0)",
                               "exact LDL^T", counterexample={"q": angles, "z": z, "pivot": str(res.pivots[k])})
        ev = np.linalg.eigvalsh(np.array([[float(Fraction(int(x.p), int(x.q))) for x in row] for row in M]))
        lo, hi = min(lo, ev[0]), max(hi, ev[-1])
    where = " at the default parameter values" if robot.param_symbols else ""
    return CheckResult("D positive definite", HOLDS,
                       f"exact LDL^T has positive pivots at {samples} rational configurations{where}; "
                       f"eigenvalues seen in [{lo:.4g}, {hi:.4g}] (samples, not a bound over all q)",
                       "exact LDL^T at samples", data={"eig_min": lo, "eig_max": hi, "samples": samples})


def _N(robot, Cp):
    R, n = robot.ring, robot.n
    Dd = robot.Ddot_poly
    return [[R.reduce(Dd[i][j] - 2 * Cp[i][j]) for j in range(n)] for i in range(n)]


def check_skew_symmetry(robot, C=None) -> CheckResult:
    """N = Ddot - 2C is skew-symmetric: N + N^T = 0 as an exact identity."""
    Cp = _as_polys(robot, C, "C") or robot.C_poly
    N = _N(robot, Cp)
    n = robot.n
    diffs = [((i, j), robot.ring.reduce(N[i][j] + N[j][i])) for i in range(n) for j in range(i, n)]
    return _identity(robot, "Ddot - 2C skew-symmetric", diffs,
                     "N + N^T reduces to the zero polynomial (N = Ddot - 2C)", "N + N^T")


def check_energy_identity(robot, C=None) -> CheckResult:
    """qd^T (Ddot - 2C) qd = 0 as an exact identity."""
    Cp = _as_polys(robot, C, "C") or robot.C_poly
    R, n = robot.ring, robot.n
    N = _N(robot, Cp)
    e = R.reduce(sum((R.qd_(i) * N[i][j] * R.qd_(j) for i in range(n) for j in range(n)), R.zero))
    return _identity(robot, "qd^T (Ddot - 2C) qd = 0", [((), e)], "the quadratic form reduces to zero",
                     "qd^T N qd")


def lagrangian_regressor(robot):
    """tau from an independent Lagrangian derivation, linear in inertial parameters.

    Kinetic and potential energy are written from the world forward
    kinematics (velocities by differentiating positions and rotations, not
    from the Jacobians used for D) in the standard inertial parameters of
    each body, pi_i = (m, m c, I_o) about the body-frame origin. The
    Euler-Lagrange equations then give tau = Y(q, qd, qdd) pi exactly.

    Returns
    -------
    dict with ``Y`` (n x 10N polynomials in an extended ring), ``theta`` (the
    polynomials pi(params) in the model's ring), ``tau`` (Y theta in the
    model's ring, with rotor inertia and friction added), ``names``.
    """
    from .dynamics import _Frames

    base = robot.ring
    labels = ("m", "mx", "my", "mz", "Ixx", "Ixy", "Ixz", "Iyy", "Iyz", "Izz")
    syms, names = [], []
    for i in range(robot.n):
        for lab in labels:
            syms.append(sp.Symbol(f"pi_{lab}_{i + 1}", real=True))
            names.append(f"{lab}_{i + 1}")
    ext = TrigRing(robot.kinds, base.params, extra=syms)
    subs = None if robot.symbolic else robot.params
    frames = _Frames(ext, robot.chain, subs)
    n = robot.n

    def tderiv(p):
        return ext.reduce(sum((ext.diff(p, j) * ext.qd_(j) for j in range(n)), ext.zero))

    gvec = [ext.from_expr(robot.chain.gravity[k].subs(subs) if subs else robot.chain.gravity[k]) for k in range(3)]
    T, P = ext.zero, ext.zero
    half = ext.const(sp.Rational(1, 2))
    for i in range(n):
        m, mx, my, mz, ixx, ixy, ixz, iyy, iyz, izz = (ext.gen(s) for s in syms[10 * i: 10 * i + 10])
        Rw, pw = frames.world[i]
        pdot = [tderiv(pw[k]) for k in range(3)]
        Rdot = [[tderiv(Rw[a][b]) for b in range(3)] for a in range(3)]
        # body-frame velocities: v = R^T pdot, [w]x = R^T Rdot
        v = [ext.reduce(sum((Rw[k][a] * pdot[k] for k in range(3)), ext.zero)) for a in range(3)]

        def rtr(a, b):
            return ext.reduce(sum((Rw[k][a] * Rdot[k][b] for k in range(3)), ext.zero))

        w = [rtr(2, 1), rtr(0, 2), rtr(1, 0)]
        h = [mx, my, mz]
        wxh = [w[1] * h[2] - w[2] * h[1], w[2] * h[0] - w[0] * h[2], w[0] * h[1] - w[1] * h[0]]
        Io = [[ixx, ixy, ixz], [ixy, iyy, iyz], [ixz, iyz, izz]]
        rot = sum((w[a] * Io[a][b] * w[b] for a in range(3) for b in range(3)), ext.zero)
        T += half * m * (v[0] ** 2 + v[1] ** 2 + v[2] ** 2) + sum((v[a] * wxh[a] for a in range(3)), ext.zero) \
            + half * rot
        Rh = [sum((Rw[k][a] * h[a] for a in range(3)), ext.zero) for k in range(3)]
        P -= sum((gvec[k] * (m * pw[k] + Rh[k]) for k in range(3)), ext.zero)
    T, P = ext.reduce(T), ext.reduce(P)
    tau = []
    for k in range(n):
        dT_dqd = T.derivative(f"qd{k + 1}")
        tau.append(ext.reduce(ext.time_derivative(dT_dqd) - ext.diff(T, k) + ext.diff(P, k)))
    Y = [[tau[k].derivative(str(ext.gen(s))) for s in syms] for k in range(n)]
    # theta = pi(params): m, m c, I_c + m (|c|^2 1 - c c^T), in the model's ring
    theta = []
    for b in robot.chain.bodies:
        def cv(x):
            return base.from_expr(x.subs(subs) if subs else x)
        m = cv(b.mass)
        c = [cv(b.com[k]) for k in range(3)]
        Ic = [[cv(b.inertia[a, bb]) for bb in range(3)] for a in range(3)]
        cc = c[0] ** 2 + c[1] ** 2 + c[2] ** 2
        Io = [[base.reduce(Ic[a][bb] + m * ((cc if a == bb else base.zero) - c[a] * c[bb])) for bb in range(3)]
              for a in range(3)]
        theta += [m, base.reduce(m * c[0]), base.reduce(m * c[1]), base.reduce(m * c[2]),
                  Io[0][0], Io[0][1], Io[0][2], Io[1][1], Io[1][2], Io[2][2]]
    # map the extended ring onto the model's ring with pi -> theta
    images = list(base.ctx.gens()) + theta
    tau_model_ring = []
    for k in range(n):
        tau_model_ring.append(base.reduce(tau[k].compose(*images, ctx=base.ctx)))
    return {"Y": Y, "theta": theta, "names": names, "tau_links": tau_model_ring, "ring": ext,
            "pi_symbols": syms}


def _lagrangian_tau(robot, data):
    """Lagrangian tau plus the rotor term J qdd and viscous friction B qd."""
    R = robot.ring
    return [R.reduce(data["tau_links"][k] + robot.J_poly[k] * R.qdd_(k) + robot.B_poly[k] * R.qd_(k))
            for k in range(robot.n)]


def check_lagrangian(robot, data=None) -> CheckResult:
    """tau of an independent Lagrangian derivation equals D qdd + C qd + B qd + g."""
    data = data or lagrangian_regressor(robot)
    tauL = _lagrangian_tau(robot, data)
    diffs = [((k,), robot.ring.reduce(tauL[k] - robot.tau_poly[k])) for k in range(robot.n)]
    return _identity(robot, "tau (Lagrange) = D qdd + C qd + B qd + g", diffs,
                     "Euler-Lagrange equations from T and P agree exactly with the model",
                     "tau difference", with_qdd=True)


def check_coriolis_consistency(robot, C=None, data=None) -> CheckResult:
    """C qd equals the velocity-product terms of the Lagrangian equations."""
    Cp = _as_polys(robot, C, "C") or robot.C_poly
    data = data or lagrangian_regressor(robot)
    R, n = robot.ring, robot.n
    zero_qdd = {f"qdd{k + 1}": 0 for k in range(n)}
    diffs = []
    for k in range(n):
        lag = data["tau_links"][k].subs(zero_qdd) - robot.g_poly[k]
        cqd = sum((Cp[k][j] * R.qd_(j) for j in range(n)), R.zero)
        diffs.append(((k,), R.reduce(cqd - lag)))
    return _identity(robot, "C qd = Coriolis terms of Lagrange", diffs,
                     "C qd equals the velocity terms of d/dt dT/dqd - dT/dq exactly", "C qd difference")


def check_regressor(robot, data=None) -> CheckResult:
    """tau = Y(q, qd, qdd) theta with Y free of the inertial parameters."""
    data = data or lagrangian_regressor(robot)
    ext, R, n = data["ring"], robot.ring, robot.n
    offenders = [s for s in data["pi_symbols"]
                 if any(Yk[j].degrees()[ext.ctx.variable_to_index(str(ext.gen(s)))] > 0
                        for Yk in data["Y"] for j in range(len(Yk)))]
    if offenders:
        return CheckResult("linear in parameters (tau = Y theta)", FAILS,
                           f"Y depends on {offenders[0]}: tau is not linear in the inertial parameters", "exact identity")
    images = list(R.ctx.gens()) + [R.zero] * len(data["pi_symbols"])
    diffs = []
    cols = 0
    for j in range(len(data["pi_symbols"])):
        if any(not data["Y"][k][j].is_zero() for k in range(n)):
            cols += 1
    for k in range(n):
        yt = sum((data["Y"][k][j].compose(*images, ctx=R.ctx) * data["theta"][j]
                  for j in range(len(data["theta"]))), R.zero)
        yt = R.reduce(yt + robot.J_poly[k] * R.qdd_(k) + robot.B_poly[k] * R.qd_(k))
        diffs.append(((k,), R.reduce(yt - robot.tau_poly[k])))
    res = _identity(robot, "linear in parameters (tau = Y theta)", diffs,
                    f"tau - Y theta reduces to zero; theta = 10 standard inertial parameters per link, "
                    f"{cols} columns of Y non-zero", "Y tau")
    return CheckResult(res.name, res.verdict, res.detail, "exact identity", res.counterexample,
                       {"nonzero_columns": cols})


def run_checks(robot, C=None, pd_samples=64) -> list[CheckResult]:
    """All structural checks of the model (with an optional hand-written C)."""
    data = lagrangian_regressor(robot)
    return [
        check_symmetric(robot),
        check_positive_definite(robot, samples=pd_samples),
        check_skew_symmetry(robot, C),
        check_energy_identity(robot, C),
        check_coriolis_consistency(robot, C, data),
        check_lagrangian(robot, data),
        check_regressor(robot, data),
    ]
