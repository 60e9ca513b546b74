"""Stiffness control with joint-space damping: the Stewart-platform law of Lebret, Liu and Lewis (their (66)).

u = g(q) - J^T K_p (x - x_d) - K_v qdot: a virtual spring K_p pulls the tool point x = f(q) toward x_d, the
damping K_v acts on every generalized coordinate, and gravity is compensated (Takegaki and Arimoto 1981).
On the Stewart platform (q = the pose x of the notes, J = the tool point's Jacobian, the notes' J_n) it is
the notes' (2.22)/(2.23), F = G(x) + J_n^T Ftilde_c - K xdot with Ftilde_c = K_t (x_d - x_t), in contact
with the cutter's springs F_c = K_e (x_t - x_e) (the notes' (2.21): three linear springs). Damping in the
pose coordinates matters there: with the tool point's three coordinates for six degrees of freedom, the
task-space damping J^T K_v J of ``stiffness`` leaves the platform's self-motion (J qdot = 0) undamped.

The closed loop is D qddot + (C + B + K_v + J^T B_e J) qdot + J^T K_p (x - x_d) + J^T K_e (x - x_e) = 0.

Two candidates:

* ``paper``: the candidate (60) of Lebret et al., V = 1/2 qdot^T D qdot + 1/2 Ftilde_c^T K_p^-1 Ftilde_c =
  1/2 qdot^T D qdot + 1/2 (x - x_d)^T K_p (x - x_d). Its derivative is
  Vdot = -qdot^T (B + K_v + J^T B_e J) qdot - xdot^T K_e (x - x_e): the power the tool delivers to the
  workpiece's springs does not cancel (the notes: "Not as stated in the paper!"). It is positive when the
  tool, in contact, moves slowly out of the workpiece; the analysis gives such a state exactly.
* ``energy`` (default): V plus the springs' own energy 1/2 (x - x_e)^T K_e (x - x_e) (the notes' (2.14) for
  stiffness control). Vdot = -qdot^T (B + K_v + J^T B_e J) qdot <= 0, V minus a constant is zero exactly
  at the contact equilibrium x̄ = (K_p + K_e)^-1 (K_p x_d + K_e x_e) and LaSalle gives x -> x̄ with the
  steady cutting force F̄_e = K_e (K_p + K_e)^-1 K_p (x_d - x_e), exactly.

References: D. Lebret, K. Liu, F. L. Lewis, "Dynamic analysis and control of a Stewart platform
manipulator", J. Robotic Systems 10(5):629-655, 1993, eqs. (57), (58), (60), (66); the notes in
../shared/seeds (section 6.2, the example); M. Takegaki, S. Arimoto, "A new feedback method for dynamic
control of manipulators", ASME J. Dyn. Syst. Meas. Control 103:119-125, 1981.
"""

from __future__ import annotations

import random

import sympy as sp

from ...derivation.steps import Step
from ...exact import to_fraction
from ...derivation.symbols import B, B_e, C, D, Ddot, F_e, J, K_e, Kv, g, qddot, qdot, task_gain, x, x_d, x_e
from ...verdict import FAILS, HOLDS, INCONCLUSIVE, CheckResult
from ..controllers import Candidate, Controller, half, plant
from ..interaction import (box_vertices, definite_at_vertices, equilibrium_claims, equilibrium_derivation,
                           rests_on_spring_balance, spring_sum_condition, steady_state_claims)

__all__ = ["controller", "STATEMENT"]

Kp = task_gain("K_p")
DAMPING = B + Kv + J.T * B_e * J

STATEMENT = ("autonomous loop (constant x_d, static environment), Vdot = -qdot^T (B + K_v + J^T B_e J) qdot <= 0 "
             "and V - c positive definite about x̄ in x: every trajectory converges to the equilibria "
             "E = {qdot = 0, J(q)^T (K_p + K_e) (f(q) - x̄) = 0}; where J(q) has full row rank the tool point "
             "converges to x̄ = (K_p + K_e)^-1 (K_p x_d + K_e x_e)")


def _steps(with_environment):
    V = half * qdot.T * D * qdot + half * (x - x_d).T * Kp * (x - x_d)
    springs = qdot.T * J.T * Kp * (x - x_d)
    if with_environment:
        V = V + half * (x - x_e).T * K_e * (x - x_e)
        springs = springs + qdot.T * J.T * K_e * (x - x_e)
    contact = qdot.T * J.T * K_e * (x - x_e)
    given = ("kinetic energy + the virtual spring K_p + the workpiece's springs K_e (the notes' (2.14))"
             if with_environment else "the candidate (60) of Lebret, Liu and Lewis: kinetic energy + "
             "1/2 Ftilde_c^T K_p^-1 Ftilde_c with Ftilde_c = K_p (x_d - x) (the notes' (2.24))")
    uses = ("D_sym", "sym:K_p", "const_gains", "setpoint") + (("sym:K_e", "env_static") if with_environment else ())
    steps = [
        Step(V, given, kind="given", lhs="V"),
        Step(qdot.T * D * qddot + half * qdot.T * Ddot * qdot + springs,
             "product rule; D, K_p" + (", K_e" if with_environment else "") + " symmetric; xdot = J qdot; x_d and "
             "the gains constant" + ("; the environment static" if with_environment else ""), uses, kind="dt",
             lhs="Vdot"),
        Step(-qdot.T * (C + DAMPING) * qdot - qdot.T * J.T * Kp * (x - x_d) - contact
             + half * qdot.T * Ddot * qdot + springs,
             "closed loop: D qddot = -(C + B + K_v + J^T B_e J) qdot - J^T K_p (x - x_d) - J^T K_e (x - x_e)",
             ("plant", "contact", "D_sym"), kind="closed_loop", multiplier=qdot, lhs="Vdot"),
    ]
    if with_environment:
        steps += [
            Step(-qdot.T * DAMPING * qdot + half * qdot.T * (Ddot - 2 * C) * qdot, "the spring terms cancel", (),
                 lhs="Vdot"),
            Step(-qdot.T * DAMPING * qdot, "energy identity qdot^T (Ddot - 2C) qdot = 0", ("energy",), lhs="Vdot"),
        ]
    else:
        steps += [
            Step(-qdot.T * DAMPING * qdot + half * qdot.T * (Ddot - 2 * C) * qdot - contact,
                 "the K_p terms cancel; the contact term -xdot^T K_e (x - x_e) has nothing to cancel against", (),
                 lhs="Vdot"),
            Step(-qdot.T * DAMPING * qdot - contact, "energy identity qdot^T (Ddot - 2C) qdot = 0", ("energy",),
                 lhs="Vdot"),
            Step(-qdot.T * DAMPING * qdot, "the paper's conclusion Vdot = -xdot^T K xdot (the notes: 'Not as stated "
                 "in the paper!'): it drops the power xdot^T F_c delivered to the workpiece's springs", (),
                 lhs="Vdot"),
        ]
    return V, tuple(steps)


def _vdot_positive(t):
    """The paper's candidate: an exact state in contact where Vdot > 0 (or why none is given)."""
    loop = t.loop
    name = "Vdot <= 0 along the loop (the paper's candidate (60))"
    if loop.symbolic_gains() or loop.environment is None:
        return CheckResult(name, INCONCLUSIVE, "Vdot = -qdot^T (B + K_v + J^T B_e J) qdot - xdot^T K_e (x - x_e) has "
                           "the term -xdot^T K_e (x - x_e), linear in qdot: wherever the contact force is not zero it "
                           "is positive for a small qdot that moves the tool out of the workpiece (give numeric "
                           "gains and --environment for an exact state)", "not decided")
    robot, T = loop.robot, loop.task
    R, vals = robot.ring, loop.task_values()
    Ke, Be, xe = vals["K_e"], vals["B_e"], vals["x_e"]
    corner = {}
    if Ke.free_symbols or Be.free_symbols:  # an interval environment: one corner of its box refutes it
        corner = loop.environment.vertices()[-1]
        Ke, Be = Ke.xreplace(corner), Be.xreplace(corner)
    at_corner = "".join(f", {k} = {v}" for k, v in sorted(corner.items(), key=lambda kv: str(kv[0])))
    Kv_m = loop.gains["K_v"].matrix
    from ...properties import rational_configuration

    for seed in range(20):  # exact (cos, sin) pairs and rationals (a platform's inside its workspace box)
        pts, angles = rational_configuration(robot, random.Random(seed))

        def at(p):
            f = to_fraction(R.evaluate(p, pts, None, None, robot.params))
            return sp.Rational(f.numerator, f.denominator)

        xv = sp.Matrix([at(p) for p in T.x_poly])
        Jv = sp.Matrix([[at(p) for p in row] for row in T.J_poly])
        a = Jv.T * Ke * (xv - xe)  # qdot = -eps a moves the tool against the contact force
        if a == sp.zeros(*a.shape):
            continue
        Bm = sp.diag(*[at(p) for p in robot.B_poly])
        Dm = Bm + Kv_m + Jv.T * Be * Jv
        aa, ada = (a.T * a)[0], (a.T * Dm * a)[0]
        # any 0 < eps < a^T a / a^T (B + K_v + J^T B_e J) a makes Vdot > 0; a slow one: |qdot| <= 1/100
        top = max(abs(v) for v in a)
        eps = min(aa / (2 * ada) if ada > 0 else sp.Integer(1), sp.Rational(1, 100) / top)
        qd = -eps * a
        vdot = -(qd.T * Dm * qd)[0] - (qd.T * Jv.T * Ke * (xv - xe))[0]
        if vdot > 0:
            cx = {"q": angles, "qdot": [str(v) for v in qd], "Vdot": str(vdot)}
            if corner:
                cx["environment"] = {str(k): str(v) for k, v in corner.items()}
            return CheckResult(name, FAILS, f"at q = {[round(v, 6) for v in angles]} (x = "
                               f"{[round(float(v), 6) for v in xv]}{at_corner}, contact force K_e (x - x_e) = "
                               f"{[round(float(v), 6) for v in Ke * (xv - xe)]}) and qdot = -eps J^T K_e (x - x_e) "
                               f"with eps = {eps}: Vdot = {sp.N(vdot, 8)} > 0 (exact: {vdot})",
                               "exact evaluation on the robot", counterexample=cx)
    return CheckResult(name, INCONCLUSIVE, "no configuration in contact was found among 20 rational samples "
                       "(the contact force vanishes there)", "exact evaluation on the robot")


def _conditions(t):
    loop = t.loop
    if t.candidate.name == "paper":
        return [_vdot_positive(t)]
    out = [spring_sum_condition(t)]
    out += t.matrix_conditions("B + K_v (Vdot = 0 only at zero velocity)", loop.robot.B + loop.gains["K_v"].matrix,
                               blocks=False)
    env = loop.environment
    if env is not None and env.unilateral:  # after contact loss only K_p pulls (as stiffness's spring_conditions)
        out.append(t.gain_condition("K_p (free motion after contact loss: the wall is unilateral)",
                                    loop.gains["K_p"].matrix))
    if not loop.symbolic_gains():
        got = definite_at_vertices("B_e >= 0 (the workpiece's damping dissipates)", loop.task_values()["B_e"],
                                   box_vertices(loop), False)
        if got is not None:
            out.append(got)
    return out


INVARIANT = "invariant set in {Vdot = 0}: the equilibria J(q)^T (K_p (f(q) - x_d) + K_e (f(q) - x_e)) = 0"


def _identity_columns(loop):
    """Whether J has the m unit columns e_1..e_m (its rank is m at every q), e.g. a platform's tool point."""
    R, T = loop.robot.ring, loop.task
    m, n = T.m, loop.n
    cols = [[T.J_poly[i][j] for i in range(m)] for j in range(n)]
    units = set()
    for col in cols:
        nz = [i for i, p in enumerate(col) if not p.is_zero()]
        if len(nz) == 1 and col[nz[0]] == R.one:
            units.add(nz[0])
    return len(units) == m


def _invariant_set(t):
    """qdot = 0 reduces the closed loop to J^T (K_p (x - x_d) + K_e (x - x_e)) = 0 (exact identity on the robot)."""
    loop = t.loop
    n = loop.n
    if not rests_on_spring_balance(loop):
        return (CheckResult(INVARIANT, FAILS, "qdot = 0 does not reduce the closed loop to J^T (K_p (x - x_d) + K_e "
                            "(x - x_e)) = 0", "exact identity"), STATEMENT)
    statement = STATEMENT
    if _identity_columns(loop):
        detail = ("qdot = 0 reduces the closed loop to J(q)^T (K_p + K_e)(f(q) - x̄) = 0 (exact identity on the "
                  "robot), and J has the unit columns e_1..e_m (the tool point moves one for one with the position "
                  "coordinates), so J^T has no null space anywhere: every equilibrium has f(q) = x̄")
    else:
        detail = ("qdot = 0 reduces the closed loop to J(q)^T (K_p + K_e)(f(q) - x̄) = 0 (exact identity on the "
                  "robot): f(q) = x̄ where J(q) has full row rank")
        t.hypotheses.append("J(q) has full row rank at every equilibrium (at a singular configuration J^T has a "
                            "null space and another rest point can exist)")
    if loop.task.m < n:
        statement += (f"; with m = {loop.task.m} < n = {n} the configurations with f(q) = x̄ form a set, not a "
                      "point: the law leaves the other coordinates (a platform's orientation) unregulated, damped "
                      "by K_v to rest wherever the motion ends")
        t.hypotheses.append(f"m = {loop.task.m} < n = {n}: convergence is of the tool point to x̄; the remaining "
                            "coordinates come to rest (K_v damps them) at values the law does not set")
    if loop.robot.chain.platform is not None:
        t.hypotheses.append("the pose stays in the platform's workspace box, where the model's coordinates hold "
                            "(verify adds the box's certified workspace: M(x) bounds, the legs within their limits "
                            "and J(x) non-singular; it does not prove that the motion stays in the box)")
    return CheckResult(INVARIANT, HOLDS, detail, "exact identity"), statement


def _claims(t):
    loop = t.loop
    if t.analysis.candidate.name == "paper":
        return
    if loop.task.m == loop.n:
        equilibrium_claims(t)
        return
    states = steady_state_claims(t)
    if loop.robot.chain.platform is not None:
        t.inertia_bounds()  # m_min I <= M(x) <= m_max I on the workspace box: V - c > 0 there
        if loop.target is None:  # x̄ depends on x_d: nothing is known of its reachability
            t.out.setdefault("hypotheses", []).append(
                "no set point was given (--target): x̄ = (K_p + K_e)^-1 (K_p x_d + K_e x_e) was not checked to be "
                "reachable in the workspace box (the conclusion is for set points whose x̄ is)")
        for st in states:
            t.add(t.make.analysis(f"x̄ reachable in the workspace box at {st['at']}", *_reach(loop, st["xbar"])))


def _reach(loop, xb):
    """Whether a pose of the platform's workspace box puts the tool point at x̄: (verdict, detail, method).

    The tool point is p + R t with |R t| = |t|: x̄ is reachable at the home orientation when p = x̄ - R_home t
    lies in the box of positions and every leg length at that pose lies within its limits (holds, exactly),
    and unreachable from every pose of the box when it lies farther than |t| from the box of positions
    (fails); in between it is not decided.
    """
    geo = loop.robot.chain.platform
    T = loop.task
    names = ("x", "y", "z")
    if tuple(T.coords) != names or not T.tool or sp.Matrix(T.tool) != geo.tool:
        return INCONCLUSIVE, "the task is not the platform's tool point in x, y, z", "not decided"
    box = geo.workspace
    ang = geo.home[3:]
    Rz = sp.Matrix([[sp.cos(ang[0]), -sp.sin(ang[0]), 0], [sp.sin(ang[0]), sp.cos(ang[0]), 0], [0, 0, 1]])
    Ry = sp.Matrix([[sp.cos(ang[1]), 0, sp.sin(ang[1])], [0, 1, 0], [-sp.sin(ang[1]), 0, sp.cos(ang[1])]])
    Rx = sp.Matrix([[1, 0, 0], [0, sp.cos(ang[2]), -sp.sin(ang[2])], [0, sp.sin(ang[2]), sp.cos(ang[2])]])
    Rh = Rz * Ry * Rx
    p = sp.Matrix(xb) - Rh * geo.tool
    inside = all(bool(box[k][0] <= p[k] <= box[k][1]) for k in range(3))
    where = ", ".join(f"{nm} = {float(v):.6g}" for nm, v in zip(names, p))
    if inside:  # the legs must reach that pose too: lo_i <= |p + R p_i - b_i| <= hi_i, exactly
        for i, (b, a, (lo, hi)) in enumerate(zip(geo.base, geo.top, geo.leg_limits), start=1):
            s = p + Rh * a - b
            l2 = sum(v ** 2 for v in s)
            if not bool(lo ** 2 <= l2 <= hi ** 2):
                return (INCONCLUSIVE, f"the pose with the home orientation and position ({where}) puts the tool at "
                        f"x̄, but leg {i} would be {float(sp.sqrt(l2)):.6g} m long there, outside its limits "
                        f"[{float(lo):g}, {float(hi):g}]; other orientations were not searched", "exact arithmetic")
        return (HOLDS, f"the pose with the home orientation and position ({where}) is in the workspace box, its leg "
                "lengths are within their limits, and it puts the tool at x̄ (exact)", "exact arithmetic")
    t2 = sum(v ** 2 for v in geo.tool)
    gap = sum((max(box[k][0] - xb[k], xb[k] - box[k][1], 0)) ** 2 for k in range(3))
    if bool(gap > t2):
        return (FAILS, f"x̄ is {float(sp.sqrt(gap)):.6g} m from the box of positions, farther than the tool offset "
                f"|t| = {float(sp.sqrt(t2)):.6g} m: no pose of the workspace box reaches it, the loop leaves the box "
                "where its model and bounds are certified", "exact arithmetic")
    return (INCONCLUSIVE, f"at the home orientation the position would be ({where}), outside the box; other "
            "orientations were not searched", "exact arithmetic")


def _derivations(t):
    return [equilibrium_derivation(t.loop)]


def controller() -> Controller:
    law = g - J.T * Kp * (x - x_d) - Kv * qdot
    external = J.T * F_e
    V, steps = _steps(True)
    V_paper, steps_paper = _steps(False)
    return Controller(
        name="stiffness-jd",
        title="stiffness control with joint damping (Lebret-Liu-Lewis (66): PD + gravity, the P term on the tool)",
        law=law, gains=("K_p", "K_v"), default_structures={"K_p": "diagonal", "K_v": "diagonal"},
        setpoint_only=True,
        closed_loop=(
            Step(plant(law, external), "plant in contact, D qddot + C qdot + B qdot + g + J^T F_e = u, with "
                 "u = g - J^T K_p (x - x_d) - K_v qdot", ("plant", "contact"), kind="given", lhs="0"),
            Step(D * qddot + (C + DAMPING) * qdot + J.T * Kp * (x - x_d) + J.T * K_e * (x - x_e),
                 "g cancels; F_e = K_e (x - x_e) + B_e J qdot", (), lhs="0"),
        ),
        error_dynamics="D qddot + (C + B + K_v + J^T B_e J) qdot + J^T K_p (x - x_d) + J^T K_e (x - x_e) = 0",
        candidates={
            "energy": Candidate("energy", V, steps, None, False,
                                description="V = 1/2 qdot^T D qdot + 1/2 (x - x_d)^T K_p (x - x_d) + "
                                            "1/2 (x - x_e)^T K_e (x - x_e) (the springs' energy included)"),
            "paper": Candidate("paper", V_paper, steps_paper, None, False,
                               description="V = 1/2 qdot^T D qdot + 1/2 Ftilde_c^T K_p^-1 Ftilde_c, Ftilde_c = "
                                           "K_p (x_d - x) (Lebret, Liu, Lewis (60); the notes' (2.24))"),
        },
        default_candidate="energy",
        notes=("Lebret, Liu and Lewis state Vdot = -xdot^T K xdot for their candidate (60); it misses "
               "-xdot^T K_e (x - x_e), the power into the workpiece (candidate paper); with the springs' energy "
               "in V it holds (candidate energy)",
               "the equilibrium is x̄ = (K_p + K_e)^-1 (K_p x_d + K_e x_e), not x_d"),
        task_gains=("K_p",), external=external, target="x",
        analysis_conditions=_conditions, invariant_set=_invariant_set, derivations=_derivations,
        steady_spring="K_p", certificate_claims=_claims,
    )
