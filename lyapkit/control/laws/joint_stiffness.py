"""The lecture's stiffness control in joint space: tau = J^T K_x J (q_d - q) + tau_b, tau_b = g(q) - K_v qdot.

K_s(q) = J(q)^T K_x J(q) maps a desired end-effector stiffness K_x to the joints. It depends on q, so the
textbook PD argument with V = 1/2 qdot^T D qdot + 1/2 e^T K_s e is not sound as written: dV/dt has the
extra term 1/2 e^T Kdot_s e (Kdot_s = Jdot^T K_x J + J^T K_x Jdot), which has no sign. The candidate
``textbook`` writes the step as if K_s were constant, and lyapkit's check of that step fails with a
counterexample state. The sound variants:

* ``joint-stiffness-frozen``: K_s frozen at the set point, K_s(q_d) = J(q_d)^T K_x J(q_d): this is
  PD + gravity with K_p = K_s(q_d), and LaSalle holds globally when K_s(q_d) > 0 (J(q_d) non-singular,
  K_x > 0);
* the original law is locally exponentially stable at q_d when K_s(q_d) > 0: its linearisation at
  (q_d, 0) is that of the frozen law (the K_s(q) - K_s(q_d) term is second order in e) — a local
  statement only.

The lecture also allows tau_b = 0: with gravity acting, that is PD without gravity compensation
(controller ``pd``): the loop settles where K_s e balances g, with a steady error.

Reference: the lecture in ../shared/seeds (stiffness control, tau = J^T K_x J (q_d - q) + tau_b); J. K.
Salisbury, "Active stiffness control of a manipulator in Cartesian coordinates", IEEE CDC 1980.
"""

from __future__ import annotations

import sympy as sp

from ...derivation.steps import Step
from ...derivation.symbols import B, C, D, Ddot, J, J_d, Kv, e, g, qddot, qdot, task_gain
from ...verdict import HOLDS, INCONCLUSIVE, CheckResult
from ..controllers import Candidate, Controller, half, plant

__all__ = ["controller", "frozen"]

Kx = task_gain("K_x")


def _energy_steps(Ks, dt_text, dt_uses):
    V = half * qdot.T * D * qdot + half * e.T * Ks * e
    return V, (
        Step(V, "kinetic energy + the joint spring K_s = J^T K_x J", kind="given", lhs="V"),
        Step(qdot.T * D * qddot + half * qdot.T * Ddot * qdot + e.T * Ks * qdot, dt_text, dt_uses, kind="dt",
             lhs="Vdot"),
        Step(-qdot.T * (C + B + Kv) * qdot - qdot.T * Ks * e + half * qdot.T * Ddot * qdot + e.T * Ks * qdot,
             "closed loop: D qddot = -(C + B + K_v) qdot - K_s e", ("plant", "D_sym"), kind="closed_loop",
             multiplier=qdot, lhs="Vdot"),
        Step(-qdot.T * (B + Kv) * qdot + half * qdot.T * (Ddot - 2 * C) * qdot, "K_s symmetric: the spring terms "
             "cancel", ("sym:K_x",), lhs="Vdot"),
        Step(-qdot.T * (B + Kv) * qdot, "energy identity qdot^T (Ddot - 2C) qdot = 0", ("energy",), lhs="Vdot"),
    )


def _conditions(t):
    loop = t.loop
    out = [t.gain_condition("K_x (the desired end-effector stiffness)", loop.gains["K_x"].matrix)]
    out += t.matrix_conditions("B + K_v (Vdot = 0 only at zero velocity)", loop.robot.B + loop.gains["K_v"].matrix,
                               blocks=False)
    return out


def _frozen_invariant(t):
    """qdot = 0 reduces the frozen loop to K_s(q_d) e = 0: e = 0 when J(q_d) is non-singular."""
    loop = t.loop
    name = "invariant set in {Vdot = 0} is {e = 0, qdot = 0} (K_s(q_d) non-singular)"
    statement = ("autonomous loop (constant q_d), Vdot = -qdot^T (B + K_v) qdot <= 0, V positive definite when "
                 "K_s(q_d) = J(q_d)^T K_x J(q_d) > 0: e -> 0 (PD + gravity with K_p = K_s(q_d)), globally")
    if loop.target is None:
        t.hypotheses.append("J(q_d) is non-singular (give --target q=... to decide it)")
        return CheckResult(name, HOLDS, "qdot = 0 gives K_s(q_d) e = 0, so e = 0 where J(q_d) is non-singular "
                           "(assumed: no set point given)", "exact identity"), statement
    q = [float(v) for v in loop.target]
    T = loop.task
    if T.m != loop.n:
        return CheckResult(name, INCONCLUSIVE, f"J is {T.m} x {loop.n}: K_s(q_d) is singular for m < n",
                           "not decided"), statement
    # det J(q_d) at the exact angles, evaluated with sympy's adaptive precision (guaranteed digits)
    R, robot = loop.robot.ring, loop.robot
    det = R.to_expr(R.subs_params(T.det_poly, robot.params))
    d = sp.N(det.xreplace({robot.q[i]: loop.target[i] for i in range(loop.n)}), 30)
    if d == 0 or abs(d) < sp.Float("1e-20"):
        return CheckResult(name, "fails", f"J(q_d) is singular at q_d = {q} (det J = {d}): K_s(q_d) has a null "
                           "space, the frozen spring does not hold the arm there", "sympy evalf (30 digits)",
                           counterexample={"q_d": q, "det_J": str(d)}), statement
    return CheckResult(name, HOLDS, f"det J(q_d) = {sp.N(d, 8)} != 0 (30-digit evaluation): K_s(q_d) > 0 with "
                       "K_x > 0, and qdot = 0 forces e = 0", "sympy evalf (30 digits)"), statement


def controller() -> Controller:
    Ks = J.T * Kx * J
    law = -Ks * e + g - Kv * qdot
    V, steps = _energy_steps(Ks, "product rule with K_s treated as constant (the textbook PD step; K_s = J(q)^T K_x "
                             "J(q) is NOT constant: this step needs 'K_s constant')",
                             ("D_sym", "sym:K_x", "const_gains", "setpoint"))
    return Controller(
        name="joint-stiffness", title="joint-space stiffness control (the lecture: tau = J^T K_x J (q_d - q) + tau_b)",
        law=law, gains=("K_x", "K_v"), default_structures={"K_x": "diagonal", "K_v": "diagonal"}, setpoint_only=True,
        closed_loop=(
            Step(plant(law), "plant with u = -J^T K_x J e + g - K_v qdot (tau_b = g - K_v qdot)", ("plant",),
                 kind="given", lhs="0"),
            Step(D * qddot + (C + B + Kv) * qdot + Ks * e, "g cancels", (), lhs="0"),
        ),
        error_dynamics="D qddot + (C + B + K_v) qdot + J(q)^T K_x J(q) e = 0",
        candidates={"textbook": Candidate("textbook", V, steps, None, False,
                                          description="V = 1/2 qdot^T D qdot + 1/2 e^T J^T K_x J e (K_s(q) as if "
                                                      "constant)")},
        default_candidate="textbook",
        notes=("K_s(q) = J^T K_x J depends on q: dV/dt has the extra term 1/2 e^T Kdot_s e with no sign; the sound "
               "variants are joint-stiffness-frozen (K_s at q_d: PD + gravity, global) or local exponential "
               "stability from the linearisation at q_d",
               "with tau_b = 0 (allowed by the lecture) gravity is not compensated: the steady error of PD without "
               "gravity compensation (controller pd)"),
        task_gains=("K_x",), target="q", analysis_conditions=_conditions,
    )


def frozen() -> Controller:
    Ks = J_d.T * Kx * J_d
    law = -Ks * e + g - Kv * qdot
    V, steps = _energy_steps(Ks, "product rule; K_s(q_d) = J(q_d)^T K_x J(q_d) constant (q_d constant)",
                             ("D_sym", "sym:K_x", "const_gains", "setpoint"))
    return Controller(
        name="joint-stiffness-frozen", title="joint-space stiffness control with K_s frozen at q_d",
        law=law, gains=("K_x", "K_v"), default_structures={"K_x": "diagonal", "K_v": "diagonal"}, setpoint_only=True,
        closed_loop=(
            Step(plant(law), "plant with u = -J(q_d)^T K_x J(q_d) e + g - K_v qdot", ("plant",), kind="given",
                 lhs="0"),
            Step(D * qddot + (C + B + Kv) * qdot + Ks * e, "g cancels", (), lhs="0"),
        ),
        error_dynamics="D qddot + (C + B + K_v) qdot + J(q_d)^T K_x J(q_d) e = 0",
        candidates={"energy": Candidate("energy", V, steps, None, False,
                                        description="V = 1/2 qdot^T D qdot + 1/2 e^T K_s(q_d) e")},
        default_candidate="energy",
        notes=("PD + gravity with K_p = K_s(q_d): the lecture's law with its stiffness frozen at the set point",),
        task_gains=("K_x",), target="q", analysis_conditions=_conditions, invariant_set=_frozen_invariant,
    )
