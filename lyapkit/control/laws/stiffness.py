"""Stiffness control in task space (the notes' section 6.2.1 B): PD in x plus gravity, no force sensor.

u = g(q) - J^T (K_p (x - x_d) + K_v J qdot), x = f(q) the tool point, in contact with the spring
F_e = K_e (x - x_e) + B_e xdot. The closed loop is

    D qddot + (C + B + J^T (K_v + B_e) J) qdot + J^T K_p (x - x_d) + J^T K_e (x - x_e) = 0,

and with the notes' candidate (2.14), V = 1/2 qdot^T D qdot + 1/2 (x - x_d)^T K_p (x - x_d)
+ 1/2 (x - x_e)^T K_e (x - x_e), Vdot = -qdot^T (B + J^T (K_v + B_e) J) qdot <= 0 (the notes write
1/2 xdot^T (Mdot - C) xdot for the skew-symmetric term: it is Ddot - 2C). V equals
1/2 qdot^T D qdot + 1/2 (x - x̄)^T (K_p + K_e) (x - x̄) plus a constant, so it is zero at the
equilibrium x̄ = (K_p + K_e)^-1 (K_p x_d + K_e x_e) (2.17), and LaSalle's principle gives
convergence to the equilibria: x -> x̄ where J(q) has full rank, **not** x -> x_d as the notes
conclude (they coincide only for K_e = 0). At singular configurations J^T has a null space and
other equilibria can exist (for planar2: the stretched or folded arm aligned with x̄); verify
searches for them.

The notes first compensate C(x, xdot) xdot as well (their (2.14)) and then drop it: with the C
term the energy argument breaks (Vdot keeps 1/2 qdot^T Ddot qdot, which has no sign), so this
controller is the one without it.

References: the notes in ../shared/seeds (section 6.2.1 B); J. K. Salisbury, "Active stiffness
control of a manipulator in Cartesian coordinates", IEEE CDC 1980; M. Takegaki, S. Arimoto, ASME
J. Dyn. Syst. Meas. Control 103, 1981 (the task-space PD + gravity Lyapunov argument).
"""

from __future__ import annotations

from ...derivation.steps import Step
from ...derivation.symbols import B, B_e, C, D, F_e, J, K_e, g, qddot, qdot, task_gain, x, x_d, x_e
from ...verdict import HOLDS, CheckResult
from ..controllers import Candidate, Controller, plant
from ..interaction import (equilibrium_claims, equilibrium_derivation, rests_on_spring_balance, spring_conditions,
                           spring_energy)

__all__ = ["controller", "invariant_set", "STATEMENT"]

Kp, Kv = task_gain("K_p"), task_gain("K_v")

STATEMENT = ("autonomous loop (constant x_d, static environment), Vdot = -qdot^T (B + J^T (K_v + B_e) J) qdot <= 0 "
             "and V - c positive definite about x̄: every trajectory converges to the equilibria "
             "E = {qdot = 0, J(q)^T (K_p + K_e) (f(q) - x̄) = 0}; where J(q) has full row rank this is "
             "x = x̄ = (K_p + K_e)^-1 (K_p x_d + K_e x_e), not x_d (they coincide only for K_e = 0)")


INVARIANT = "invariant set in {Vdot = 0}: the equilibria J(q)^T (K_p + K_e)(f(q) - x̄) = 0"


def invariant_set(t, Kp_name="K_p", statement=STATEMENT):
    """The LaSalle step: qdot = 0 reduces the closed loop to J^T (K_p (x - x_d) + K_e (x - x_e)) = 0.

    That residual is checked exactly on the robot; the hypotheses it leaves
    (no equilibrium at a singular configuration; no undamped motion with
    J qdot = 0) are recorded for the analysis.
    """
    loop = t.loop
    R, n = loop.robot.ring, loop.n
    ok = rests_on_spring_balance(loop, Kp_name)
    k = Kp_name
    if not ok:  # the closed loop is not the one this argument is about
        return (CheckResult(INVARIANT.replace("K_p", k), "fails", "qdot = 0 does not reduce the closed loop to "
                            f"J^T ({k} (x - x_d) + K_e (x - x_e)) = 0", "exact identity"), statement)
    t.hypotheses.append("J(q) has full row rank at every equilibrium: no q with J(q)^T (K_p + K_e)(f(q) - x̄) = 0 "
                        "but f(q) != x̄ is a stable rest point (at a singular configuration J^T has a null space; "
                        "verify searches for such equilibria and refutes the loop when one is stable)")
    B_zero = all(R.reduce(R.subs_params(p, loop.robot.params)).is_zero() for p in loop.robot.B_poly)
    if B_zero:
        if loop.task.m < n:
            t.hypotheses.append(f"the self-motion of this redundant arm (m = {loop.task.m} < n = {n}, J qdot = 0) is "
                                "not damped without joint friction: Vdot = 0 does not force qdot = 0")
        else:
            t.hypotheses.append("no joint friction (B = 0): where J is singular a motion with J qdot = 0 is "
                                "undamped; it cannot persist when f(q) = x has isolated solutions (m = n)")
    return (CheckResult(INVARIANT.replace("K_p", k), HOLDS, f"qdot = 0 reduces the closed loop to J(q)^T ({k} (x - "
                        f"x_d) + K_e (x - x_e)) = J(q)^T ({k} + K_e)(x - x̄) = 0 (exact identity on the robot): x = x̄ "
                        "where J(q) has full row rank", "exact identity"), statement)


def _derivations(t):
    return [equilibrium_derivation(t.loop)]


def controller() -> Controller:
    law = g - J.T * (Kp * (x - x_d) + Kv * J * qdot)
    external = J.T * F_e
    V, steps = spring_energy()
    return Controller(
        name="stiffness", title="stiffness control in task space (PD in x + gravity, no force sensor)",
        law=law, gains=("K_p", "K_v"), default_structures={"K_p": "diagonal", "K_v": "diagonal"},
        setpoint_only=True,
        closed_loop=(
            Step(plant(law, external), "plant in contact, D qddot + C qdot + B qdot + g + J^T F_e = u, with "
                 "u = g - J^T (K_p (x - x_d) + K_v J qdot)", ("plant", "contact"), kind="given", lhs="0"),
            Step(D * qddot + (C + B + J.T * (Kv + B_e) * J) * qdot + J.T * Kp * (x - x_d) + J.T * K_e * (x - x_e),
                 "g cancels; F_e = K_e (x - x_e) + B_e J qdot", (), lhs="0"),
        ),
        error_dynamics="D qddot + (C + B + J^T (K_v + B_e) J) qdot + J^T K_p (x - x_d) + J^T K_e (x - x_e) = 0",
        candidates={"energy": Candidate("energy", V, steps, None, False,
                                        description="V = 1/2 qdot^T D qdot + 1/2 (x - x_d)^T K_p (x - x_d) + "
                                                    "1/2 (x - x_e)^T K_e (x - x_e) (the notes' (2.14))")},
        default_candidate="energy",
        notes=("the notes conclude x -> x_d; the equilibrium is x̄ = (K_p + K_e)^-1 (K_p x_d + K_e x_e)",
               "V equals the notes' candidate; it is zero at x̄ only after subtracting the constant c of the "
               "completed square (derived below)"),
        task_gains=("K_p", "K_v"), external=external, target="x",
        analysis_conditions=spring_conditions, invariant_set=invariant_set, derivations=_derivations,
        steady_spring="K_p", certificate_claims=equilibrium_claims,
    )
