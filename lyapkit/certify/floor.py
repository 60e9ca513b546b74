"""The kinetic floor: a lower bound d I <= D(q) for every q, from the chain's rotational kinetic energy.

The box search of :mod:`lyapkit.certify.bounds` proves D(q) > d I box by box, and its boxes must shrink until
the enclosure's error is below d. On an arm whose smallest eigenvalue is a thousandth of its largest (the
Panda: 0.0044 against 4.9) they never get small enough within the budget. This bound needs no boxes: it is one
inequality, valid on the whole torus, proved from the structure of D.

**The argument** (every joint revolute). Body b has parent p, angular velocity w_b in its own coordinates,
inertia I_b about its centre of mass, joint axis a_b (a constant vector in body b's coordinates) and P_b the
rotation from body b's coordinates to body p's. Then

    w_b = P_b^T w_p + a_b qd_b                                   (w_p = 0 for a body on the base)
    qd^T D(q) qd = sum_b m_b |v_b|^2 + w_b^T I_b w_b + sum_j J_j qd_j^2  >=  sum_b w_b^T I_b w_b.

For one joint, write z = P_b^T w_p and t = qd_b, so w_b = z + a_b t. For symmetric A_b, B_b and a number s_b,

    w_b^T A_b w_b + z^T B_b z - s_b t^2 = (z, t)^T L_b (z, t),
    L_b = [[A_b + B_b, A_b a_b], [a_b^T A_b, a_b^T A_b a_b - s_b]],

so L_b >= 0 gives s_b qd_b^2 <= w_b^T A_b w_b + z^T B_b z. With B_b = alpha_b I + beta_b a_b a_b^T (a matrix
that commutes with every rotation about a_b), z^T B_b z = w_p^T (alpha_b E_b + beta_b u_b u_b^T) w_p with
E_b = P_b P_b^T and u_b = P_b a_b, and both are *constant*: the rotation by q_b about a_b drops out, and the
bound holds for every q at once. Summing over the joints and grouping by body,

    sum_b s_b qd_b^2 <= sum_b w_b^T K_b w_b,   K_b = A_b + sum over the children c of b of (alpha_c E_c + beta_c u_c u_c^T),

and if I_b - r K_b >= 0 for every body, then min_b(s_b) r |qd|^2 <= sum_b w_b^T I_b w_b <= qd^T D(q) qd.
(The shoulder's inertia never enters: the bound is as good as the light bodies' inertia about their own axes
allows, which is what the smallest eigenvalue of a real arm is made of.)

**Choosing the certificate**: A_b, alpha_b, beta_b come from a small semidefinite program (minimise kappa with
L_b >= 0 at s_b = 1 and kappa I_b - K_b >= 0, cvxpy with Clarabel), rounded to dyadic rationals. Nothing the
solver returns is trusted: s_b is recomputed exactly as the Schur complement of L_b (which proves L_b >= 0),
and every I_b - (d / min s) K_b >= 0 is decided by an exact LDL^T.

**Checked exactly before it is used** (:func:`kinetic_structure`): D(q) equals sum_b m_b Jv_b^T Jv_b +
Jw_b^T I_b Jw_b + J as polynomials (Jv_b, Jw_b body b's Jacobians in its own coordinates, recomputed here from
the chain), m_b >= 0, I_b >= 0 and J >= 0; Jw_b = P_b^T Jw_p + a_b e_b^T column by column; E_b and u_b are
constant. A model whose D is not the kinetic energy of its chain (edited by hand) gets no floor.

Measured (2 cores; sampled minima from 3,000 configurations): Panda (7 DOF) d >= 0.00349 against 0.00445
seen (the rotational energy alone has 0.00357: the argument loses 2 % of what it can see); UR5 0.00743
against 0.0158 (there the branch and bound is tighter and is what ``verify`` reports).
"""

from __future__ import annotations

import weakref

import flint
import numpy as np

from ..dynamics import Frames, jacobian_columns
from ..exact import is_pd_exact, is_psd_exact

__all__ = ["kinetic_identity", "kinetic_structure", "kinetic_floor", "check_kinetic_floor", "FLOOR_TAG"]

#: first character of a lower partition that is a kinetic-floor certificate (the rest: its numbers)
FLOOR_TAG = "K"
#: significant digits of the certified floor
DIGITS = 6
#: bits of the dyadic rationals the solver's numbers are rounded to
BITS = 40

_Q0, _Q1 = flint.fmpq(0), flint.fmpq(1)
_STRUCTURE = weakref.WeakKeyDictionary()
_FLOOR = weakref.WeakKeyDictionary()


def _const(p):
    """The value of a constant polynomial (fmpq), or None."""
    if p.is_zero():
        return _Q0
    return p.leading_coefficient() if p.is_constant() else None


def kinetic_identity(robot):
    """(True, None) when D(q) is exactly the kinetic energy of the model's chain, sum_b m_b Jv_b^T Jv_b +
    Jw_b^T I_b Jw_b + J with m_b >= 0, I_b >= 0 and J >= 0 (so D(q) - J >= 0 for every q), else (False, reason).
    Decided once per model."""
    got = _analyse(robot)
    return got["identity"] is None, got["identity"]


def kinetic_structure(robot):
    """(bodies, None) with the exact data of the argument (see the module docstring), or (None, reason).

    ``bodies`` is a list, one per joint, of dicts with ``parent`` (index or -1), ``a`` (the joint axis in the
    body's coordinates), ``E`` and ``u`` (the constants P P^T and P a, in the parent's coordinates) and ``I``
    (the inertia about the centre of mass), every entry an exact ``fmpq``. Built once per model.
    """
    got = _analyse(robot)
    return got["bodies"], got["why"]


def _analyse(robot):
    got = _STRUCTURE.get(robot)
    if got is None:
        got = _STRUCTURE[robot] = _structure(robot)
    return got


def _structure(robot):
    """{"identity": reason the identity fails or None, "bodies": the floor's data or None, "why": reason}."""
    from .enclosure import numeric_polys

    chain, R, n = robot.chain, robot.ring, robot.n

    def out(identity, bodies=None, why=None):
        return {"identity": identity, "bodies": bodies, "why": why or identity}

    if chain.platform is not None:
        return out("a parallel platform")
    subs = robot.substituted or None
    frames = Frames(R, chain, subs)

    def num(p):
        return numeric_polys(robot, [R.reduce(p)])[0]

    def cv(x):
        return num(R.from_expr(x.subs(subs) if subs else x))

    zero3 = [R.zero] * 3
    bodies, Dc, cols = [], [[R.zero] * n for _ in range(n)], []
    for i, b in enumerate(chain.bodies):
        m = _const(cv(b.mass))
        Ic = [[_const(cv(b.inertia[r, c])) for c in range(3)] for r in range(3)]
        if m is None or any(x is None for row in Ic for x in row):
            return out(f"body {i + 1}'s mass or inertia is not a number")
        if m < 0 or any(Ic[r][c] != Ic[c][r] for r in range(3) for c in range(3)) or not is_psd_exact(Ic):
            return out(f"body {i + 1}'s mass or inertia is not positive semidefinite")
        com = [cv(b.com[k]) for k in range(3)]
        cv_, cw_ = jacobian_columns(R, frames, i, com)
        cv_ = {j: [num(x) for x in v] for j, v in cv_.items()}
        cw_ = {j: (zero3 if w is None else [num(x) for x in w]) for j, w in cw_.items()}
        cols.append(cw_)
        js = sorted(cv_)
        Iw = {j: [R.reduce(Ic[r][0] * cw_[j][0] + Ic[r][1] * cw_[j][1] + Ic[r][2] * cw_[j][2]) for r in range(3)]
              for j in js}
        for x, ja in enumerate(js):
            for jb in js[x:]:
                va, vb, wa = cv_[ja], cv_[jb], cw_[ja]
                Dc[ja][jb] = Dc[ja][jb] + m * (va[0] * vb[0] + va[1] * vb[1] + va[2] * vb[2]) + (
                    wa[0] * Iw[jb][0] + wa[1] * Iw[jb][1] + wa[2] * Iw[jb][2])
        bodies.append({"parent": b.parent, "a": [_const(x) for x in cw_.get(i, zero3)], "I": Ic})
    J = numeric_polys(robot, robot.J_poly)
    for j in range(n):
        v = _const(J[j])
        if v is None or v < 0:
            return out("a rotor inertia that is not a nonnegative number")
        Dc[j][j] = Dc[j][j] + v
    D = numeric_polys(robot, [robot.D_poly[a][c] for a in range(n) for c in range(a, n)])
    k = 0
    for a in range(n):
        for c in range(a, n):
            if R.reduce(Dc[a][c] - D[k]) != R.zero:
                return out(f"D[{a + 1},{c + 1}] is not the kinetic energy of the chain (edited by hand?)")
            k += 1
    # the floor: every joint revolute, the recursion w_b = P_b^T w_p + a_b qd_b, and the constants E_b = P_b P_b^T,
    # u_b = P_b a_b
    if any(kd != "revolute" for kd in robot.kinds):
        return out(None, why="a prismatic joint (its velocity moves no rotational energy)")
    for i, b in enumerate(chain.bodies):
        a = bodies[i]["a"]
        if i not in cols[i] or any(x is None for x in a):
            return out(None, why=f"joint {i + 1}'s axis is not constant in its body's coordinates")
        p = b.parent
        if p < 0:
            if set(cols[i]) != {i}:
                return out(None, why=f"body {i + 1} is on the base but moves with other joints")
            continue
        P = [[num(x) for x in row] for row in _parent_rotation(R, frames, i)]
        if set(cols[i]) != set(cols[p]) | {i}:
            return out(None, why=f"body {i + 1}'s joints are not its parent's and its own")
        for j, w in cols[p].items():
            z = [R.reduce(P[0][r] * w[0] + P[1][r] * w[1] + P[2][r] * w[2]) for r in range(3)]  # P^T w
            if any(R.reduce(z[r] - cols[i][j][r]) != R.zero for r in range(3)):
                return out(None, why=f"body {i + 1}'s angular velocity is not its parent's rotated (joint {j + 1})")
        E = [[_const(R.reduce(P[r][0] * P[c][0] + P[r][1] * P[c][1] + P[r][2] * P[c][2])) for c in range(3)]
             for r in range(3)]
        u = [_const(R.reduce(P[r][0] * a[0] + P[r][1] * a[1] + P[r][2] * a[2])) for r in range(3)]
        if any(x is None for row in E for x in row) or any(x is None for x in u):
            return out(None, why=f"joint {i + 1}'s rotation does not drop out of the parent's form")
        bodies[i].update(E=E, u=u)
    return out(None, bodies)


def _parent_rotation(R, frames, i):
    """The rotation P_i (ring polynomials) from body i's coordinates to its parent body's: before_i local_i."""
    (Rb, _), (Rl, _) = frames.before[i], frames.local[i]
    return [[R.reduce(Rb[r][0] * Rl[0][c] + Rb[r][1] * Rl[1][c] + Rb[r][2] * Rl[2][c]) for c in range(3)]
            for r in range(3)]


def _forms(bodies, nums):
    """(s, K) from the certificate's numbers: s_b exactly (None when L_b is not proved >= 0), K_b exactly."""
    n = len(bodies)
    A, al, be = [], [], []
    for x in nums:
        a11, a12, a13, a22, a23, a33, alpha, beta = x
        A.append([[a11, a12, a13], [a12, a22, a23], [a13, a23, a33]])
        al.append(alpha)
        be.append(beta)
    s = []
    for b, body in enumerate(bodies):
        a = body["a"]
        Aa = [sum((A[b][r][c] * a[c] for c in range(3)), _Q0) for r in range(3)]
        aAa = sum((a[r] * Aa[r] for r in range(3)), _Q0)
        if body["parent"] < 0:
            s.append(aAa)  # z = 0: s_b t^2 <= w_b^T A_b w_b with w_b = a_b t
            continue
        M = [[A[b][r][c] + (al[b] if r == c else _Q0) + be[b] * a[r] * a[c] for c in range(3)] for r in range(3)]
        if not is_pd_exact(M):
            s.append(None)
            continue
        # the Schur complement of A + B in L_b: L_b >= 0 exactly when s_b is at most this
        y = _solve3(M, Aa)
        s.append(aAa - sum((Aa[r] * y[r] for r in range(3)), _Q0))
    K = [[row[:] for row in A[b]] for b in range(n)]
    for c, body in enumerate(bodies):
        p = body["parent"]
        if p >= 0:
            E, u = body["E"], body["u"]
            for r in range(3):
                for k in range(3):
                    K[p][r][k] += al[c] * E[r][k] + be[c] * u[r] * u[k]
    return s, K


def _solve3(M, v):
    """M^{-1} v exactly (M 3 x 3, positive definite), by Cramer's rule."""
    def det(X):
        return (X[0][0] * (X[1][1] * X[2][2] - X[1][2] * X[2][1]) - X[0][1] * (X[1][0] * X[2][2] - X[1][2] * X[2][0])
                + X[0][2] * (X[1][0] * X[2][1] - X[1][1] * X[2][0]))
    d = det(M)
    out = []
    for k in range(3):
        X = [[v[r] if c == k else M[r][c] for c in range(3)] for r in range(3)]
        out.append(det(X) / d)
    return out


def _decide(bodies, d, nums):
    """(ok, detail): whether the numbers prove d I <= D(q), exactly."""
    s, K = _forms(bodies, nums)
    if any(x is None for x in s):
        b = s.index(None)
        return False, f"joint {b + 1}: A + B is not positive definite, so its inequality is not proved"
    smin = min(s)
    if smin <= 0:
        return False, f"joint {s.index(smin) + 1}: s = {float(smin):.6g} is not positive"
    r = d / smin
    for b, body in enumerate(bodies):
        T = [[body["I"][i][j] - r * K[b][i][j] for j in range(3)] for i in range(3)]
        if not is_psd_exact(T):
            return False, f"body {b + 1}: I_b - (d / min s) K_b is not positive semidefinite"
    return True, f"the kinetic floor: {len(bodies)} joint inequalities and body bounds decided exactly"


def _dyadic(x):
    """x rounded to a dyadic rational with BITS significant bits (exact, the same on every IEEE machine)."""
    if x == 0 or not np.isfinite(x):
        return _Q0
    m, e = np.frexp(float(x))
    k = int(round(float(m) * 2 ** BITS))
    e = int(e) - BITS
    return flint.fmpq(k * 2 ** e) if e >= 0 else flint.fmpq(k, 2 ** -e)


def _solve(bodies):
    """The solver's certificate numbers for the bodies (floats), or None."""
    import cvxpy as cp

    n = len(bodies)
    F = [{k: np.array([[float(x) for x in row] for row in v]) if k in ("I", "E") else
          (np.array([float(x) for x in v]) if k in ("a", "u") else v) for k, v in body.items()} for body in bodies]
    scale = max(np.trace(f["I"]) for f in F)
    A = [cp.Variable((3, 3), symmetric=True) for _ in range(n)]
    al, be, kap = cp.Variable(n), cp.Variable(n), cp.Variable()
    cons = []
    for b, f in enumerate(F):
        a = f["a"]
        Aa = A[b] @ a
        if f["parent"] < 0:
            cons.append(a @ Aa >= 1)
            cons += [al[b] == 0, be[b] == 0]
            continue
        B = al[b] * np.eye(3) + be[b] * np.outer(a, a)
        L = cp.bmat([[A[b] + B, cp.reshape(Aa, (3, 1), order="C")],
                     [cp.reshape(Aa, (1, 3), order="C"), cp.reshape(a @ Aa - 1, (1, 1), order="C")]])
        cons.append((L + L.T) / 2 >> 0)
    for b, f in enumerate(F):
        K = A[b]
        for c, g in enumerate(F):
            if g["parent"] == b:
                K = K + al[c] * g["E"] + be[c] * np.outer(g["u"], g["u"])
        cons.append(kap * f["I"] / scale - K >> 0)
    prob = cp.Problem(cp.Minimize(kap), cons)
    try:
        prob.solve(solver=cp.CLARABEL)
    except cp.error.SolverError:
        return None
    if kap.value is None or not np.isfinite(kap.value):
        return None
    out = []
    for b, f in enumerate(F):
        Av = np.asarray(A[b].value, float)
        a_, b_ = (0.0, 0.0) if f["parent"] < 0 else (float(al.value[b]), float(be.value[b]))
        a_ += 1e-7 * max(abs(np.trace(Av)), 1e-300)  # A + B strictly definite, so its Schur complement exists
        out.append([Av[0, 0], Av[0, 1], Av[0, 2], Av[1, 1], Av[1, 2], Av[2, 2], a_, b_])
    return out


def _encode(nums):
    return FLOOR_TAG + ";".join(",".join(str(x) for x in row) for row in nums)


def _decode(text, n):
    """The certificate's numbers (n rows of 8 fmpq), or an error message."""
    if not text.startswith(FLOOR_TAG):
        return None, "not a kinetic-floor certificate"
    rows = text[len(FLOOR_TAG):].split(";")
    if len(rows) != n:
        return None, f"the kinetic floor has {len(rows)} rows of numbers for {n} joints"
    out = []
    for k, row in enumerate(rows):
        parts = row.split(",")
        if len(parts) != 8:
            return None, f"row {k + 1} of the kinetic floor does not have 8 numbers"
        try:
            vals = [flint.fmpq(*[int(t) for t in p.split("/")]) if p.count("/") <= 1 else None for p in parts]
            if None in vals:
                raise ValueError(row)
        except (ValueError, ZeroDivisionError):
            return None, f"row {k + 1} of the kinetic floor is not a list of rationals"
        if any(abs(v.p).bit_length() > 4096 or v.q.bit_length() > 4096 for v in vals):
            return None, f"row {k + 1} of the kinetic floor has numbers beyond 4096 bits"
        out.append(vals)
    return out, None


def kinetic_floor(robot):
    """(d, certificate text) with d I <= D(q) for every q, proved exactly, or (None, reason).

    ``d`` is an exact rational with six significant digits; the text (``K`` and the numbers A_b, alpha_b,
    beta_b, dyadic rationals) is what :func:`check_kinetic_floor` re-verifies. Computed once per model.
    """
    got = _FLOOR.get(robot)
    if got is None:
        got = _FLOOR[robot] = _floor(robot)
    return got


def _floor(robot):
    from .enclosure import round_outward

    bodies, why = kinetic_structure(robot)
    if bodies is None:
        return None, why
    for b, body in enumerate(bodies):
        if not is_pd_exact(body["I"]):
            return None, f"body {b + 1}'s inertia is singular"
    sol = _solve(bodies)
    if sol is None:
        return None, "the semidefinite program found no certificate"
    nums = [[_dyadic(x) for x in row] for row in sol]
    s, K = _forms(bodies, nums)
    if any(x is None or x <= 0 for x in s):
        return None, "the rounded certificate does not prove a positive joint inequality"
    smin = min(s)
    rs = []
    for b, body in enumerate(bodies):  # the largest r with I_b - r K_b >= 0, in floats (then decided exactly)
        Iv = np.array([[float(x) for x in row] for row in body["I"]])
        Kv = np.array([[float(x) for x in row] for row in K[b]])
        try:
            Lc = np.linalg.cholesky(Iv)
        except np.linalg.LinAlgError:
            return None, f"body {b + 1}'s inertia is singular"
        Li = np.linalg.inv(Lc)
        top = float(np.linalg.eigvalsh(Li @ Kv @ Li.T)[-1])
        rs.append(np.inf if top <= 0 else 1 / top)
    d0 = float(smin) * min(rs)
    if not np.isfinite(d0) or d0 <= 0:
        return None, "no positive floor"
    for shrink in (1 - 1e-6, 1 - 1e-4, 1 - 1e-2):
        d = round_outward(flint.fmpq(*float(d0 * shrink).as_integer_ratio()), up=False, digits=DIGITS)
        ok, _ = _decide(bodies, d, nums)
        if ok:
            return d, _encode(nums)
    return None, "the rounded certificate does not decide exactly"


def check_kinetic_floor(robot, d, text):
    """(ok, detail): re-verify a stored kinetic floor d I <= D(q) (no solver; see the module docstring)."""
    bodies, why = kinetic_structure(robot)
    if bodies is None:
        return False, f"the kinetic floor does not apply to this model: {why}"
    nums, why = _decode(str(text), len(bodies))
    if nums is None:
        return False, why
    d = flint.fmpq(d)
    if d <= 0:
        return False, f"the kinetic floor claims d = {float(d):.9g}, which is not positive"
    return _decide(bodies, d, nums)
