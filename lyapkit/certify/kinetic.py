"""The kinetic floor and ceiling: d_min I <= D(q) <= d_max I for every q, each from one exact certificate.

The box search of :mod:`lyapkit.certify.bounds` proves D(q) > d I box by box, and its boxes must shrink until
the enclosure's error is below d. On an arm whose smallest eigenvalue is a thousandth of its largest (the
Panda: 0.0044 against 4.7) they never get small enough within the budget, and where they do (the largest
eigenvalue) the partition has thousands of leaves that every recheck re-tests. These bounds need no boxes:
each is one inequality on the whole torus, proved from the structure of the kinetic energy.

**The structure** (every joint revolute). Body b has parent p, mass m_b, centre of mass c_b, inertia I_b about
it, and joint axis a_b (constant in body b's coordinates); P_b is the rotation from body b's coordinates to its
parent's, o_b the joint's origin in body b's coordinates and t_b in its parent's. With V_b = (v_b, w_b) the
velocity of the centre of mass and U_b = T(o_b - c_b) V_b that of the joint origin (T(r) = [[I, -[r]x], [0, I]]
moves the reference point by r; the joint origin is on the axis, so the joint's own rotation does not move it),

    U_b = diag(P_b^T, P_b^T) T(t_b - o_p) U_p + S_b qd_b,   S_b = (0, a_b)   (U_p = 0 on the base),
    qd^T D(q) qd = sum_b U_b^T M_b U_b + sum_j J_j qd_j^2,   M_b = T(c_b - o_b)^T diag(m_b I, I_b) T(c_b - o_b).

A 6 x 6 matrix G = [[x0 I + x1 a a^T, x4 I + x5 a a^T + x6 [a]x], [transpose, x2 I + x3 a a^T]] commutes with
every rotation about a, so for z = diag(P_b^T, P_b^T) Y, z^T G z = Y^T G' Y with G' the same form in
E_b = P_b P_b^T, u_b = P_b a_b, W_b = P_b [a_b]x P_b^T, all three *constant*: the joint angle drops out.

**Ceiling.** For each joint, with z = diag(P_b^T, P_b^T) T(t_b - o_p) U_p and t = qd_b (U_b = z + S_b t),

    (z + S t)^T N_b (z + S t) <= z^T G_b z + kappa_b t^2   when   [[G_b - N_b, -N_b S], [-S^T N_b, kappa_b - S^T N_b S]] >= 0,

with N_b = M_b + sum over the children c of T(t_c - o_b)^T G_c' T(t_c - o_b). From the tips down, each body's
subtree energy is bounded by its parent's joint velocity and its own joint rate, so qd^T D qd <=
sum_b (kappa_b + J_b) qd_b^2 <= max_b (kappa_b + J_b) |qd|^2. kappa_b is computed exactly as the Schur complement
(G_b - N_b > 0 is decided by an exact LDL^T), so only the G_b come from the solver.

**Floor.** For symmetric A_b and G_b as above, [[A_b + G_b, A_b S], [S^T A_b, S^T A_b S - s_b]] >= 0 gives
s_b qd_b^2 <= U_b^T A_b U_b + z^T G_b z; summed and grouped by body, sum_b s_b qd_b^2 <= sum_b U_b^T K_b U_b with
K_b = A_b + sum over the children of T^T G_c' T. If M_b - r K_b >= 0 for every body, qd^T D qd >=
sum_b (r s_b + J_b) qd_b^2 >= min_b (r s_b + J_b) |qd|^2. s_b is the exact Schur complement; r is stored.

**Prismatic joints at the tips** (a gripper's fingers: no body beyond them, no other body moving with them). The
floor and ceiling above are taken over the arm's revolute bodies alone (their energy is the arm's part of the
exact identity below), and each tip's energy m_f |u_f + a_f w_f|^2 (u_f its velocity from the arm, a_f its own
column, w_f its rate) is split by Young's inequality with a stored eps (floor) or delta (ceiling); the tip's
Jacobian columns are bounded over the angles and |x| <= the limits' extent by their Fourier series
(:func:`_tip_floor`, :func:`_tip_ceiling`). The stock 9-joint panda.urdf: d_min 0.000415686 (seen 0.0044: the
split charges the fingers' coupling to the arm's weakest direction, whatever it is), d_max 4.76476 (seen 4.6600).

**Choosing the certificates**: two small semidefinite programs (cvxpy with Clarabel; minimise max kappa, and
kappa with M_b >= K_b / kappa at s_b = 1), with margins so that their numbers, rounded to dyadic rationals, are
strictly feasible. Nothing the solver returns is trusted: every inequality above is decided exactly.

**Checked exactly before either is used** (:func:`kinetic_structure`): D(q) equals sum_b m_b Jv_b^T Jv_b +
Jw_b^T I_b Jw_b + J as polynomials (Jv_b, Jw_b body b's Jacobians, recomputed here from the chain), m_b >= 0,
I_b >= 0, J >= 0 (:func:`kinetic_identity`: what the rotor bound min J and the trace bound rest on); the
Jacobians follow the recursion for U_b column by column; E_b, u_b, W_b, o_b, t_b are constant. A model whose
D is not the kinetic energy of its chain (edited by hand) gets neither.

Measured (certified against the extremes seen at 4,000 configurations refined by local search): UR5 d_min
0.0158242 (seen 0.0158243), d_max 4.73538 (4.73535); Panda (7 DOF) d_min 0.00437865 (0.00439332), d_max
4.65881 (4.6587); PUMA 560 d_max 5.55542 (5.5553).
"""

from __future__ import annotations

import re
import weakref

import flint
import numpy as np

from ..dynamics import Frames, add_kinetic_energy, jacobian_columns
from ..errors import ModelError
from ..exact import is_pd_exact, is_psd_exact, to_fmpq

__all__ = ["kinetic_identity", "kinetic_structure", "kinetic_floor", "check_kinetic_floor", "kinetic_ceiling",
           "check_kinetic_ceiling", "FLOOR_TAG", "CEILING_TAG"]

#: first character of a lower partition that is a kinetic-floor certificate (the rest: its numbers)
FLOOR_TAG = "K"
#: first character of an upper partition that is a kinetic-ceiling certificate
CEILING_TAG = "C"
#: significant digits of the certified bounds
DIGITS = 6
#: bits of the dyadic rationals the solver's numbers are rounded to
BITS = 40
#: margin of the programs' inequalities, relative to the largest body (so that rounding keeps them strict)
MARGIN = 1e-7

_Q0, _Q1 = flint.fmpq(0), flint.fmpq(1)
_RATIONAL = re.compile(r"-?[0-9]+(/[0-9]+)?")
_STRUCTURE = weakref.WeakKeyDictionary()
_FLOOR = weakref.WeakKeyDictionary()
_CEILING = weakref.WeakKeyDictionary()
_TIPS = weakref.WeakKeyDictionary()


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


def _once(cache, robot, compute):
    """compute(robot), once per model object (a model's defining attributes are set once)."""
    got = cache.get(robot)
    if got is None:
        got = cache[robot] = compute(robot)
    return got


def _analyse(robot):
    return _once(_STRUCTURE, robot, _structure)


def _structure(robot):
    """{"identity": why the identity fails or None, "bodies": the bounds' data or None, "why": why not}."""
    from .enclosure import numeric_polys

    chain, R, n = robot.chain, robot.ring, robot.n

    def out(identity, bodies=None, why=None, arm=None):
        return {"identity": identity, "bodies": bodies if why is None else None, "why": why or identity,
                "arm": arm, "arm_why": (why or identity) if arm is None else None}

    if chain.platform is not None:
        return out("a parallel platform")
    subs = robot.substituted or None
    frames = Frames(R, chain, subs)

    def num(p):
        return numeric_polys(robot, [R.reduce(p)])[0]

    def cv(x):
        return num(R.from_expr(x.subs(subs) if subs else x))

    zero3 = [R.zero] * 3
    bodies, Dc, cols, lins = [], [[R.zero] * n for _ in range(n)], [], []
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
        cw_ = {j: (None if w is None else [num(x) for x in w]) for j, w in cw_.items()}
        add_kinetic_energy(R, Dc, m, Ic, cv_, cw_)
        cw_ = {j: (zero3 if w is None else w) for j, w in cw_.items()}
        cols.append(cw_)
        lins.append(cv_)
        bodies.append({"parent": b.parent, "a": [_const(x) for x in cw_.get(i, zero3)], "I": Ic, "m": m,
                       "c": [_const(x) for x in com]})
    J = numeric_polys(robot, robot.J_poly)
    for j in range(n):
        v = _const(J[j])
        if v is None or v < 0:
            return out("a rotor inertia that is not a nonnegative number")
        Dc[j][j] = Dc[j][j] + v
    if any(robot.D_poly[a][c] != robot.D_poly[c][a] for a in range(n) for c in range(a)):
        return out("D is not symmetric")
    D = numeric_polys(robot, [robot.D_poly[a][c] for a in range(n) for c in range(a, n)])
    k = 0
    for a in range(n):
        for c in range(a, n):
            if R.reduce(Dc[a][c] - D[k]) != R.zero:
                return out(f"D[{a + 1},{c + 1}] is not the kinetic energy of the chain (edited by hand?)")
            k += 1
    # every joint revolute but leaf prismatic ones (the floor only), the constants E_b = P_b P_b^T, u_b = P_b a_b,
    # W_b = P_b [a_b]x P_b^T, and the recursion
    leaves = [i for i, kd in enumerate(robot.kinds) if kd != "revolute"]
    arm = [i for i in range(n) if i not in leaves]
    if leaves:
        why = _leaves_apply(R, chain, leaves, cols, lins)
        if why is not None:
            return out(None, why=why)
    for i in arm:
        b = chain.bodies[i]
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
        E = [[_const(R.reduce(P[r][0] * P[c][0] + P[r][1] * P[c][1] + P[r][2] * P[c][2])) for c in range(3)]
             for r in range(3)]
        u = [_const(R.reduce(P[r][0] * a[0] + P[r][1] * a[1] + P[r][2] * a[2])) for r in range(3)]
        if any(x is None for row in E for x in row) or any(x is None for x in u):
            return out(None, why=f"joint {i + 1}'s rotation does not drop out of the parent's form")
        ax = _skew(a)
        W = [[_const(R.reduce(sum((P[r][k] * ax[k][l] * P[c][l] for k in range(3) for l in range(3) if ax[k][l]),
                                  R.zero))) for c in range(3)] for r in range(3)]
        bodies[i].update(E=E, u=u, W=W)
        bodies[i]["P"] = P
    why = _spatial(R, frames, bodies, cols, lins, chain, num, arm)
    if why is not None:
        return out(None, why=why)
    if not leaves:
        return out(None, bodies, arm={"bodies": bodies, "joints": arm, "leaves": []})
    # the bounds' view: the arm's bodies (parents renumbered) and, per leaf, its mass, inertia and Jacobian columns
    place = {j: k for k, j in enumerate(arm)}
    arm_bodies = [dict(bodies[i], parent=place.get(bodies[i]["parent"], -1)) for i in arm]
    tips = [{"joint": f, "m": bodies[f]["m"], "I": bodies[f]["I"], "cols": lins[f], "wcols": cols[f]} for f in leaves]
    return out(None, why="prismatic joints (at the tips: the bounds take them apart from the arm)",
               arm={"bodies": arm_bodies, "joints": arm, "leaves": tips})


def _leaves_apply(R, chain, leaves, cols, lins):
    """None when every prismatic joint is a leaf the bounds handle (see :func:`_tip_floor`), else the reason:
    no body beyond it, no other body moving with it, its own column a constant nonzero vector."""
    for f in leaves:
        if any(b.parent == f for b in chain.bodies):
            return f"prismatic joint {f + 1} has bodies beyond it (the floor takes prismatic joints at the tips only)"
        if any(f in lins[b] or f in cols[b] for b in range(len(chain.bodies)) if b != f):
            return f"another body moves with prismatic joint {f + 1}"
        if f not in lins[f] or any(j in leaves and j != f for j in lins[f]):
            return f"body {f + 1} does not move with its own joint alone among the prismatic ones"
        kappa = _const(R.reduce(sum((x * x for x in lins[f][f]), R.zero)))
        if kappa is None or kappa <= 0:
            return f"prismatic joint {f + 1}'s axis is not a constant nonzero vector in its body's coordinates"
    return None


def _spatial(R, frames, bodies, cols, lins, chain, num, arm):
    """None when the centre-of-mass velocities follow the joint-point recursion exactly (then ``o``, the joint
    origin in the body's coordinates, and ``t``, in its parent's, are added to the bodies), else the reason.

    With V_b = (v_b, w_b) the velocity of body b's centre of mass and U_b = T(o_b - c_b) V_b that of its joint
    origin (T(r) = [[I, -[r]x], [0, I]] moves the reference point by r): U_b = diag(P_b^T, P_b^T) T(t_b - c_p)
    V_p + (0, a_b) qd_b (the joint origin is on the axis, so the rotation moves it not). ``arm``: the bodies
    checked (the revolute ones)."""
    for i in arm:
        (_, pb), (Rl, pl) = frames.before[i], frames.local[i]
        t = [_const(num(x)) for x in pb]
        o = [_const(num(-(Rl[0][k] * pl[0] + Rl[1][k] * pl[1] + Rl[2][k] * pl[2]))) for k in range(3)]
        c = bodies[i]["c"]
        if any(x is None for x in t + o + c):
            return f"joint {i + 1}'s origin or body {i + 1}'s centre of mass is not constant"
        bodies[i].update(t=t, o=o)
    for i in arm:
        body, p = bodies[i], chain.bodies[i].parent
        back = [body["c"][k] - body["o"][k] for k in range(3)]
        want = {i: ([_Q0] * 3, body["a"])}
        if p >= 0:
            P, r = body["P"], [body["t"][k] - bodies[p]["c"][k] for k in range(3)]
            for j in cols[p]:
                lin = _shifted(R, lins[p][j], cols[p][j], r)
                want[j] = ([R.reduce(P[0][k] * lin[0] + P[1][k] * lin[1] + P[2][k] * lin[2]) for k in range(3)],
                           [R.reduce(P[0][k] * cols[p][j][0] + P[1][k] * cols[p][j][1] + P[2][k] * cols[p][j][2])
                            for k in range(3)])
        if set(want) != set(lins[i]):
            return f"body {i + 1}'s joints are not its parent's and its own"
        def differ(x, y):
            return R.reduce((x if hasattr(x, "is_zero") else R.const(x)) - y) != R.zero

        for j, (lin, ang) in want.items():  # both parts: V_b = T(c_b - o_b) U_b, column by column
            got = _shifted(R, lin, ang, back)
            if any(differ(x, y) for x, y in zip(got, lins[i][j])) or any(differ(x, y) for x, y in zip(ang, cols[i][j])):
                return f"body {i + 1}'s velocity is not its parent's moved to its joint (joint {j + 1})"
    return None


def _skew(r):
    """[r]x, the matrix of r x ."""
    return [[_Q0, -r[2], r[1]], [r[2], _Q0, -r[0]], [-r[1], r[0], _Q0]]


def _shifted(R, lin, ang, r):
    """The linear part of T(r) (lin, ang): lin - r x ang (entries polynomials or fmpq)."""
    def mul(k, v):
        return R.const(k) * v if hasattr(v, "is_zero") else k * v
    out = []
    for k in range(3):
        a, b = (k + 1) % 3, (k + 2) % 3  # (r x w)_k = r_a w_b - r_b w_a
        out.append(lin[k] - (mul(r[a], ang[b]) - mul(r[b], ang[a])))
    return out


def _parent_rotation(R, frames, i):
    """The rotation P_i (ring polynomials) from body i's coordinates to its parent body's: before_i local_i."""
    (Rb, _), (Rl, _) = frames.before[i], frames.local[i]
    return [[R.reduce(Rb[r][0] * Rl[0][c] + Rb[r][1] * Rl[1][c] + Rb[r][2] * Rl[2][c]) for c in range(3)]
            for r in range(3)]


def _mm(A, B):
    return [[sum((A[i][k] * B[k][j] for k in range(len(B)) if A[i][k] and B[k][j]), _Q0) for j in range(len(B[0]))]
            for i in range(len(A))]


def _tr(A):
    return [list(r) for r in zip(*A)]


def _add(A, B):
    return [[x + y for x, y in zip(ra, rb)] for ra, rb in zip(A, B)]


def _shift6(r):
    """T(r) = [[I, -[r]x], [0, I]] (6 x 6 fmpq): the velocity of the point moved by r."""
    S = _skew(r)
    return [[_Q1 if i == j else _Q0 for j in range(3)] + [-S[i][j] for j in range(3)] for i in range(3)] + \
        [[_Q0] * 3 + [_Q1 if i == j else _Q0 for j in range(3)] for i in range(3)]


def _commutant(x, E, u, W):
    """[[x0 E + x1 u u^T, x4 E + x5 u u^T + x6 W], [its transpose, x2 E + x3 u u^T]] (6 x 6): with E = I, u = a and
    W = [a]x a matrix that commutes with every rotation about a; with E, u, W of a joint, its image in the
    parent's coordinates."""
    def blk(al, be, ga=_Q0, t=False):
        return [[al * E[i][j] + be * u[i] * u[j] + ga * (W[j][i] if t else W[i][j]) for j in range(3)]
                for i in range(3)]
    A, B, C, Ct = blk(x[0], x[1]), blk(x[2], x[3]), blk(x[4], x[5], x[6]), blk(x[4], x[5], x[6], t=True)
    return [A[i] + C[i] for i in range(3)] + [Ct[i] + B[i] for i in range(3)]


def _own(body):
    """E = I, u = a, W = [a]x in the body's own coordinates."""
    return [[_Q1 if i == j else _Q0 for j in range(3)] for i in range(3)], body["a"], _skew(body["a"])


def _children(bodies):
    return [[c for c in range(len(bodies)) if bodies[c]["parent"] == b] for b in range(len(bodies))]


def _inertia6(body):
    """M_b: the body's spatial inertia about its joint origin, in its coordinates (exact)."""
    T = _shift6([body["c"][k] - body["o"][k] for k in range(3)])
    Mc = [[(body["m"] if i == j else _Q0) for j in range(3)] + [_Q0] * 3 for i in range(3)] + \
        [[_Q0] * 3 + list(body["I"][i]) for i in range(3)]
    return _mm(_tr(T), _mm(Mc, T))


def _passed(bodies, b, c, x):
    """T(t_c - o_b)^T G_c' T(t_c - o_b): what child c's form (numbers x) puts on its parent b's joint velocity."""
    T = _shift6([bodies[c]["t"][k] - bodies[b]["o"][k] for k in range(3)])
    return _mm(_tr(T), _mm(_commutant(x, bodies[c]["E"], bodies[c]["u"], bodies[c]["W"]), T))


def _axis6(body):
    return [_Q0] * 3 + list(body["a"])


def _schur(M, v, corner):
    """corner - v^T M^-1 v exactly, or None when M is not positive definite (then the 7 x 7 block matrix
    [[M, v], [v^T, corner]] is not proved >= 0 this way)."""
    if not is_pd_exact(M):
        return None
    y = flint.fmpq_mat(M).solve(flint.fmpq_mat(6, 1, v))
    return corner - sum((v[i] * y[i, 0] for i in range(6)), _Q0)


def _rotors(robot):
    from .enclosure import numeric_polys
    return [_const(p) for p in numeric_polys(robot, robot.J_poly)]


def _fl(M):
    return np.array([[float(x) for x in row] for row in M])


def _fcomm(x, E, u, W):
    """_commutant with cvxpy variables x and float E, u, W."""
    import cvxpy as cp
    E, W, u = _fl(E), _fl(W), np.array([float(v) for v in u])
    U = np.outer(u, u)
    A, B, C = x[0] * E + x[1] * U, x[2] * E + x[3] * U, x[4] * E + x[5] * U + x[6] * W
    return cp.bmat([[A, C], [C.T, B]])


def _fpassed(bodies, b, c, x):
    T = _fl(_shift6([bodies[c]["t"][k] - bodies[b]["o"][k] for k in range(3)]))
    return T.T @ _fcomm(x, bodies[c]["E"], bodies[c]["u"], bodies[c]["W"]) @ T


def _block7(top, v, corner):
    """The cvxpy 7 x 7 matrix [[top, v], [v^T, corner]], symmetrised."""
    import cvxpy as cp
    L = cp.bmat([[top, cp.reshape(v, (6, 1), order="C")],
                 [cp.reshape(v, (1, 6), order="C"), cp.reshape(corner, (1, 1), order="C")]])
    return (L + L.T) / 2


def _run(prob):
    import warnings

    import cvxpy as cp
    try:
        with warnings.catch_warnings():  # "solution may be inaccurate" shows in the status; every number is checked
            warnings.simplefilter("ignore", UserWarning)
            prob.solve(solver=cp.CLARABEL)
    except cp.error.SolverError:
        return False
    return prob.status in ("optimal", "optimal_inaccurate")


def _scale(bodies):
    return max(float(b["m"]) + max(float(b["I"][i][i]) for i in range(3)) for b in bodies)


def _text(tag, rows):
    return tag + ";".join(",".join(str(x) for x in row) for row in rows)


def _applies(robot, what):
    """The bounds' view of the arm (:func:`_structure`: its revolute bodies and the prismatic tips) and None; or
    None and why the bound does not apply."""
    got = _analyse(robot)
    if got["arm"] is None:
        return None, f"the kinetic {what} does not apply to this model: {got['arm_why']}"
    try:
        _tip_data(robot, got["arm"])  # computed once; a prismatic tip without limits has no bound
    except ModelError as e:
        return None, f"the kinetic {what} does not apply to this model: {e}"
    return got["arm"], None


# ---------------------------------------------------------------------------------------------------------------
# the floor: d I <= D(q)

def _floor_forms(bodies, nums):
    """(s_b exactly (None where not proved), K_b exactly) from the floor's numbers (21 of A_b, 7 of G_b per body)."""
    kids = _children(bodies)
    A = []
    for x in nums:
        it = iter(x[:21])
        M = [[None] * 6 for _ in range(6)]
        for i in range(6):
            for j in range(i, 6):
                M[i][j] = M[j][i] = next(it)
        A.append(M)
    s = []
    for b, body in enumerate(bodies):
        S = _axis6(body)
        AS = [sum((A[b][i][k] * S[k] for k in range(3, 6)), _Q0) for i in range(6)]
        SAS = sum((S[k] * AS[k] for k in range(3, 6)), _Q0)
        if body["parent"] < 0:
            s.append(SAS)  # z = 0: s_b t^2 <= U_b^T A_b U_b with U_b = S_b t
            continue
        s.append(_schur(_add(A[b], _commutant(nums[b][21:], *_own(body))), AS, SAS))
    K = []
    for b in range(len(bodies)):
        Kb = A[b]
        for c in kids[b]:
            Kb = _add(Kb, _passed(bodies, b, c, nums[c][21:]))
        K.append(Kb)
    return s, K


def _floor_decide(bodies, J, d, r, nums, tips=(), eps=None):
    s, K = _floor_forms(bodies, nums)
    if any(x is None for x in s):
        return False, f"joint {s.index(None) + 1}: A + G is not positive definite, so its inequality is not proved"
    if r <= 0:
        return False, f"the kinetic floor's r = {float(r):.6g} is not positive"
    for b, body in enumerate(bodies):
        if not is_psd_exact(_add(_inertia6(body), [[-r * x for x in row] for row in K[b]])):
            return False, f"body {b + 1}: M_b - r K_b is not positive semidefinite"
    low = min(r * sb + jb for sb, jb in zip(s, J))
    if tips:
        if eps is None or not 0 < eps < 1:
            return False, "the kinetic floor's split of the prismatic tips' energy is not in (0, 1)"
        low = _tip_floor(low, tips, eps)
    if d > low:
        return False, f"the kinetic floor proves {float(low):.9g} I <= D(q), not {float(d):.9g} I"
    more = f", and the energy of {len(tips)} prismatic tip(s) split exactly" if tips else ""
    return True, f"the kinetic floor: {len(bodies)} joint inequalities and body bounds decided exactly{more}"


def _tip_floor(low, tips, eps):
    """The floor of D(q) from the arm's floor ``low`` and the prismatic tips (exact; the data: :func:`_tips`).

    With y the arm's joint rates and w the tips', qd^T D qd = (the arm bodies' energy + rotors) + sum_f (m_f
    |u_f + a_f w_f|^2 + w_f^T I_f w_f + J_f w_f^2): u_f = Jv_f y is the tip's centre-of-mass velocity from the
    arm, a_f its own column (|a_f|^2 = kappa_f). Only u_f's part along a_f meets w_f:
    |u + a w|^2 = |u_perp|^2 + kappa (a.u / kappa + w)^2, and with Young's inequality (0 < eps < 1)
    (s + w)^2 >= (1 - eps) w^2 - (1/eps - 1) s^2, where (a.u)^2 <= kappa a2 |y|^2 (Cauchy-Schwarz over the
    arm's columns, a2 >= sup sum_j (a.Jv_f,j)^2 / kappa),
    qd^T D qd >= (low - (1/eps - 1) sum_f m_f a2_f) |y|^2 + sum_f ((1 - eps) kappa_f m_f + J_f) w_f^2."""
    arm = low - (1 / eps - 1) * sum((t["m"] * t["a2"] for t in tips), _Q0)
    return min([arm] + [(1 - eps) * t["kappa"] * t["m"] + t["J"] for t in tips])


def _best_eps(low, tips):
    """The split eps in (0, 1) that maximises :func:`_tip_floor` (floats: the arm's term grows with eps and the tips'
    falls, so the best is where they cross, by bisection, or eps -> 1 where the arm's term stays below), as a
    dyadic rational; or None when no eps gives a positive floor (checked exactly by the caller)."""
    L = sum(float(t["m"] * t["a2"]) for t in tips)

    def arm(e):
        return float(low) - (1 / e - 1) * L

    def tip(e):
        return min((1 - e) * float(t["kappa"] * t["m"]) + float(t["J"]) for t in tips)

    lo, hi = 1e-12, 1 - 2.0 ** -40
    if arm(hi) < tip(hi):  # a rotor keeps the tips' term up as eps -> 1 (a massless tip with a rotor)
        lo = hi
    else:
        for _ in range(200):
            e = (lo + hi) / 2
            if arm(e) < tip(e):
                lo = e
            else:
                hi = e
    eps = _dyadic(lo)
    if not 0 < eps < 1 or min(arm(float(eps)), tip(float(eps))) <= 0:
        return None
    return eps


def _tip_data(robot, arm):
    """:func:`_tips`, once per model ([] without prismatic tips)."""
    return _once(_TIPS, robot, lambda rb: _tips(rb, arm)) if arm["leaves"] else []


def _tips(robot, arm):
    """Per prismatic tip: its mass m, rotor J, kappa = |a_f|^2 (its own column a_f), l2 >= sup ||Jv_f||_F^2,
    a2 >= sup sum_j (a_f . Jv_f,j)^2 / kappa and w2 >= sup ||Jw_f||_F^2 over its arm columns j, and trace(I_f)
    (exact rationals). sup |col|^2 is bounded per power of the prismatic
    variables by the Fourier series of the angle polynomial in front of it (or the sum of its absolute
    coefficients where there is none) times |x|^e <= xmax^e."""
    from .enclosure import InertiaEnclosure, abs_bound, numeric_polys, prismatic_extent

    R, J, xmax = robot.ring, _rotors(robot), prismatic_extent(robot)
    names = R.ctx.names()
    prism = [k for k, nm in enumerate(names) if nm[0] == "p" and nm[1:].isdigit()]

    def sup(sq):  # >= sup |sq| over the angles and |x| <= xmax: per power of the prismatic variables
        total = _Q0
        parts = {}
        for mono, c in zip(sq.monoms(), sq.coeffs()):
            key = tuple(int(mono[k]) for k in prism)
            rest = list(mono)
            for k in prism:
                rest[k] = 0
            parts.setdefault(key, {})[tuple(rest)] = c
        for key, terms in parts.items():
            P = R.ctx.from_dict(terms)
            bound = abs_bound(robot, P, xmax)
            if not P.is_constant():
                try:
                    fs = InertiaEnclosure(robot, [[P]], name="a tip's Jacobian").fourier_sup()
                except ModelError:  # e.g. beyond 12 joints: the coefficient sum alone
                    fs = None
                if fs is not None and np.isfinite(fs[0, 0]):
                    bound = min(bound, flint.fmpq(*float(fs[0, 0]).as_integer_ratio()))
            for k, e in zip(prism, key):
                bound *= xmax[int(names[k][1:]) - 1] ** e
            total += bound
        return total

    def squares(vectors):  # sum_j |v_j|^2, reduced
        acc = R.zero
        for v in vectors:
            for x in v:
                acc = acc + x * x
        return numeric_polys(robot, [R.reduce(acc)])[0]

    out = []
    for tip in arm["leaves"]:
        f, cols = tip["joint"], tip["cols"]
        own = cols[f]
        kappa = _const(R.reduce(sum((x * x for x in own), R.zero)))
        others = [j for j in cols if j != f]
        along = [[R.reduce(own[0] * cols[j][0] + own[1] * cols[j][1] + own[2] * cols[j][2])] for j in others]
        trace = tip["I"][0][0] + tip["I"][1][1] + tip["I"][2][2]  # >= lambda_max(I_f): I_f >= 0 is checked
        l2 = sup(squares([cols[j] for j in others]))
        # (a.u)^2 <= kappa |u|^2: the full norm's bound holds for the part along a_f too
        out.append({"joint": f, "m": tip["m"], "J": J[f], "kappa": kappa, "trace": trace, "l2": l2,
                    "a2": min(l2, sup(squares(along)) / kappa), "w2": sup(squares([tip["wcols"][j] for j in others]))})
    return out


def _tip_ceiling(top, tips, delta):
    """The ceiling of D(q) from the arm's ceiling ``top`` and the prismatic tips (exact; see :func:`_tip_floor`).

    |u + a w|^2 = |u|^2 - (a.u)^2 / kappa + kappa (a.u / kappa + w)^2 <= |u|^2 + (a.u)^2 / (kappa delta) +
    (1 + delta) kappa w^2 (Young, delta > 0), with |u|^2 <= l2 |y|^2 (l2 >= sup ||Jv_f||_F^2) and
    (a.u)^2 <= kappa a2 |y|^2; a tip turns with its parent, so w_f^T I_f w_f <= trace(I_f) w2 |y|^2
    (w2 >= sup ||Jw_f||_F^2). Hence qd^T D qd <= (top + sum_f (m_f (l2_f + a2_f / delta) + trace(I_f) w2_f)) |y|^2
    + sum_f ((1 + delta) kappa_f m_f + J_f) w_f^2."""
    arm = top + sum((t["m"] * (t["l2"] + t["a2"] / delta) + t["trace"] * t["w2"] for t in tips), _Q0)
    return max([arm] + [(1 + delta) * t["kappa"] * t["m"] + t["J"] for t in tips])


def _best_delta(top, tips):
    """The delta > 0 that minimises :func:`_tip_ceiling` (floats, bisection on log delta: the arm's term falls
    with delta and the tips' grows), as a dyadic rational."""
    lo, hi = -40.0, 40.0
    for _ in range(200):
        e = (lo + hi) / 2
        d = 2.0 ** e
        arm = float(top) + sum(float(t["m"]) * (float(t["l2"]) + float(t["a2"]) / d) + float(t["trace"] * t["w2"])
                               for t in tips)
        if max((1 + d) * float(t["kappa"] * t["m"]) + float(t["J"]) for t in tips) < arm:
            lo = e
        else:
            hi = e
    return _dyadic(2.0 ** lo)


def _floor_solve(bodies):
    """The floor's numbers from the solver: per body the 21 of A_b and 7 of G_b, with the joint inequalities'
    s_b >= 1 (one scale for every joint) and the smallest kappa."""
    import cvxpy as cp

    n, kids, scale = len(bodies), _children(bodies), _scale(bodies)
    A = [cp.Variable((6, 6), symmetric=True) for _ in range(n)]
    X, kap = cp.Variable((n, 7)), cp.Variable()
    margin = np.zeros((7, 7))
    margin[:6, :6] = MARGIN * np.eye(6)
    cons = []
    for b, body in enumerate(bodies):
        S = np.array([float(v) for v in _axis6(body)])
        AS = A[b] @ S
        if body["parent"] < 0:
            cons += [S @ AS >= 1, X[b] == 0]
        else:
            cons.append(_block7(A[b] + _fcomm(X[b], *_own(body)), AS, S @ AS - 1) >> margin)
        K = A[b]
        for c in kids[b]:
            K = K + _fpassed(bodies, b, c, X[c])
        cons.append(kap * _fl(_inertia6(body)) / scale - K >> MARGIN * np.eye(6))
    prob = cp.Problem(cp.Minimize(kap), cons)
    if not _run(prob) or kap.value is None:
        return None
    out = []
    for b in range(n):
        Av = np.asarray(A[b].value, float)
        out.append([Av[i, j] for i in range(6) for j in range(i, 6)] + [float(v) for v in X.value[b]])
    return out


def kinetic_floor(robot):
    """(d, certificate text) with d I <= D(q) for every q, proved exactly, or (None, reason).

    ``d`` is an exact rational with six significant digits; the text (``K``, then per body the numbers of A_b and
    G_b, then r, all dyadic rationals) is what :func:`check_kinetic_floor` re-verifies. Computed once per model.
    """
    return _once(_FLOOR, robot, _floor)


def _floor(robot):
    from .enclosure import round_outward

    arm, why = _applies(robot, "floor")
    if arm is None:
        return None, why
    bodies, tips = arm["bodies"], _tip_data(robot, arm)
    sol = _floor_solve(bodies)
    if sol is None:
        return None, "the semidefinite program found no floor (a body without inertia?)"
    nums = [[_dyadic(x) for x in row] for row in sol]
    s, K = _floor_forms(bodies, nums)
    if any(x is None or x <= 0 for x in s):
        return None, "the rounded floor does not prove a positive joint inequality"
    rs = []
    for b, body in enumerate(bodies):  # the largest r with M_b - r K_b >= 0, in floats (then decided exactly)
        try:
            L = np.linalg.cholesky(_fl(_inertia6(body)))
        except np.linalg.LinAlgError:
            return None, f"body {b + 1}'s spatial inertia is singular"
        Li = np.linalg.inv(L)
        top = float(np.linalg.eigvalsh(Li @ _fl(K[b]) @ Li.T)[-1])
        rs.append(np.inf if top <= 0 else 1 / top)
    J = [_rotors(robot)[j] for j in arm["joints"]]
    for shrink in (1 - 1e-6, 1 - 1e-4, 1 - 1e-2):
        r = _dyadic(min(rs) * shrink)
        low = min(r * sb + jb for sb, jb in zip(s, J))
        eps = None
        if tips:
            eps = _best_eps(low, tips)
            if eps is None:
                return None, "the prismatic tips leave no positive floor"
            low = _tip_floor(low, tips, eps)
        d = round_outward(low, up=False, digits=DIGITS)
        if d > 0 and _floor_decide(bodies, J, d, r, nums, tips, eps)[0]:
            return d, _text(FLOOR_TAG, nums + [[r] + ([eps] if tips else [])])
    return None, "the rounded floor does not decide exactly"


def _exact(d):
    """A bound as an exact rational (a float at its binary value), or None."""
    try:
        return to_fmpq(d, error=ValueError)
    except ValueError:
        return None


def check_kinetic_floor(robot, d, text):
    """(ok, detail): re-verify a stored kinetic floor d I <= D(q) (no solver; see the module docstring)."""
    if _exact(d) is None:
        return False, f"the kinetic floor's bound {d!r} is not a number"
    d = _exact(d)
    arm, why = _applies(robot, "floor")
    if arm is None:
        return False, why
    bodies, tips = arm["bodies"], _tip_data(robot, arm)
    nums, why = _decode(str(text), FLOOR_TAG, [28] * len(bodies) + [2 if tips else 1])
    if nums is None:
        return False, why
    if d <= 0:
        return False, f"the kinetic floor claims d = {float(d):.9g}, which is not positive"
    J = [_rotors(robot)[j] for j in arm["joints"]]
    return _floor_decide(bodies, J, d, nums[-1][0], nums[:-1], tips, nums[-1][1] if tips else None)


# ---------------------------------------------------------------------------------------------------------------
# the ceiling: D(q) <= d I

def _ceiling_forms(bodies, nums):
    """kappa_b exactly, from the tips down (None for a joint whose G_b - N_b is not positive definite)."""
    kids, order, done = _children(bodies), [], set()
    for b in range(len(bodies)):  # children before parents
        stack = [b]
        while stack:
            x = stack[-1]
            pend = [c for c in kids[x] if c not in done]
            if pend:
                stack += pend
                continue
            stack.pop()
            if x not in done:
                done.add(x)
                order.append(x)
    kap = [None] * len(bodies)
    for b in order:
        body = bodies[b]
        N = _inertia6(body)
        for c in kids[b]:
            N = _add(N, _passed(bodies, b, c, nums[c]))
        S = _axis6(body)
        NS = [sum((N[i][k] * S[k] for k in range(3, 6)), _Q0) for i in range(6)]
        SNS = sum((S[k] * NS[k] for k in range(3, 6)), _Q0)
        if body["parent"] < 0:
            kap[b] = SNS
            continue
        GN = _add(_commutant(nums[b], *_own(body)), [[-x for x in row] for row in N])
        neg = _schur(GN, NS, _Q0)  # kappa_b - S^T N S >= NS^T (G - N)^-1 NS, the smallest kappa_b that closes
        kap[b] = None if neg is None else SNS - neg
    return kap


def _ceiling_solve(bodies, J):
    import cvxpy as cp

    n, kids, scale = len(bodies), _children(bodies), _scale(bodies)
    X, kap, top = cp.Variable((n, 7)), cp.Variable(n), cp.Variable()
    margin = np.zeros((7, 7))
    margin[:6, :6] = MARGIN * scale * np.eye(6)
    cons = []
    for b, body in enumerate(bodies):
        N = _fl(_inertia6(body))
        for c in kids[b]:
            N = N + _fpassed(bodies, b, c, X[c])
        S = np.array([float(v) for v in _axis6(body)])
        NS = N @ S
        if body["parent"] < 0:
            cons += [kap[b] >= S @ NS, X[b] == 0]
        else:  # G_b - N_b >= margin: strictly definite, robust to rounding
            cons.append(_block7(_fcomm(X[b], *_own(body)) - N, -NS, kap[b] - S @ NS) >> margin)
        cons.append(kap[b] + float(J[b]) <= top)
    prob = cp.Problem(cp.Minimize(top), cons)
    if not _run(prob) or X.value is None:
        return None
    return [[float(v) for v in X.value[b]] for b in range(n)]


def kinetic_ceiling(robot):
    """(d, certificate text) with D(q) <= d I for every q, proved exactly, or (None, reason).

    The text (``C``, then per body the seven numbers of G_b, dyadic rationals) is what
    :func:`check_kinetic_ceiling` re-verifies. Computed once per model."""
    return _once(_CEILING, robot, _ceiling)


def _ceiling(robot):
    from .enclosure import round_outward

    arm, why = _applies(robot, "ceiling")
    if arm is None:
        return None, why
    bodies, tips = arm["bodies"], _tip_data(robot, arm)
    J = [_rotors(robot)[j] for j in arm["joints"]]
    sol = _ceiling_solve(bodies, J)
    if sol is None:
        return None, "the semidefinite program found no ceiling"
    nums = [[_dyadic(x) for x in row] for row in sol]
    kap = _ceiling_forms(bodies, nums)
    if any(k is None for k in kap):
        return None, "the rounded ceiling does not prove every joint's inequality"
    top = max(k + j for k, j in zip(kap, J))
    if tips:
        delta = _best_delta(top, tips)
        top = _tip_ceiling(top, tips, delta)
        nums = nums + [[delta]]
    return round_outward(top, up=True, digits=DIGITS), _text(CEILING_TAG, nums)


def check_kinetic_ceiling(robot, d, text):
    """(ok, detail): re-verify a stored kinetic ceiling D(q) <= d I (no solver; see the module docstring)."""
    if _exact(d) is None:
        return False, f"the kinetic ceiling's bound {d!r} is not a number"
    d = _exact(d)
    arm, why = _applies(robot, "ceiling")
    if arm is None:
        return False, why
    bodies, tips = arm["bodies"], _tip_data(robot, arm)
    nums, why = _decode(str(text), CEILING_TAG, [7] * len(bodies) + ([1] if tips else []))
    if nums is None:
        return False, why
    kap = _ceiling_forms(bodies, nums[:len(bodies)])
    if any(k is None for k in kap):
        return False, f"joint {kap.index(None) + 1}: G - N is not positive definite, so its inequality is not proved"
    top = max(k + j for k, j in zip(kap, [_rotors(robot)[j] for j in arm["joints"]]))
    more = ""
    if tips:
        delta = nums[-1][0]
        if not delta > 0:
            return False, "the kinetic ceiling's split of the prismatic tips' energy is not positive"
        top, more = _tip_ceiling(top, tips, delta), f", and the energy of {len(tips)} prismatic tip(s) split exactly"
    if d < top:
        return False, f"the kinetic ceiling proves D(q) <= {float(top):.9g} I, not {float(d):.9g} I"
    return True, f"the kinetic ceiling: {len(bodies)} joint inequalities decided exactly{more}"


# ---------------------------------------------------------------------------------------------------------------
# the certificates' numbers

def _decode(text, tag, widths):
    """The certificate's numbers (rows of the given widths, fmpq) after its tag, or an error message."""
    what = "floor" if tag == FLOOR_TAG else "ceiling"
    if not text.startswith(tag):
        return None, f"not a kinetic-{what} certificate"
    rows = text[len(tag):].split(";")
    if len(rows) != len(widths):
        return None, f"the kinetic {what} has {len(rows)} rows of numbers, not {len(widths)}"
    out = []
    for k, (row, width) in enumerate(zip(rows, widths)):
        parts = row.split(",")
        if len(parts) != width:
            return None, f"row {k + 1} of the kinetic {what} does not have {width} numbers"
        if not all(_RATIONAL.fullmatch(p) and len(p) <= 2600 for p in parts):  # what is written: p or p/q
            return None, f"row {k + 1} of the kinetic {what} is not a list of rationals"
        try:
            vals = [to_fmpq(p, error=ValueError) for p in parts]
        except ValueError:  # a zero denominator
            return None, f"row {k + 1} of the kinetic {what} is not a list of rationals"
        if any(abs(v.p).bit_length() > 4096 or v.q.bit_length() > 4096 for v in vals):
            return None, f"row {k + 1} of the kinetic {what} has numbers beyond 4096 bits"
        out.append(vals)
    return out, None


def _dyadic(x):
    """x rounded to a dyadic rational with BITS significant bits (exact, the same on every IEEE machine)."""
    if x == 0 or not np.isfinite(x):
        return _Q0
    m, e = np.frexp(float(x))
    k = int(round(float(m) * 2 ** BITS))
    e = int(e) - BITS
    return flint.fmpq(k * 2 ** e) if e >= 0 else flint.fmpq(k, 2 ** -e)


