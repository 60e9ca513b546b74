"""Impedance control without force measurement: task-space PD plus gravity (the target inertia is the arm's).

Without a force sensor the law cannot cancel F_e, and without cancelling it the only inertia the loop can
have is the arm's own task-space inertia Lambda(q) = (J D^-1 J^T)^-1 (Khatib 1987). The impedance law then
reduces to task-space PD plus gravity,

    u = g - J^T (K_d (x - x_d) + B_d xdot),

the same law as stiffness control with (K_p, K_v) = (K_d, B_d). What changes, derived below:

* the closed loop: in joint space D qddot + (C + B + J^T (B_d + B_e) J) qdot + J^T K_d (x - x_d) +
  J^T K_e (x - x_e) = 0; in task coordinates (square, nonsingular J) Lambda(q) xddot + (mu(q, qdot) +
  B_d) xdot + K_d x~ + F_e = 0 with Lambda = J^-T D J^-1 = (J D^-1 J^T)^-1 and mu = J^-T (C + B - D J^-1
  Jdot) J^-1: the target impedance with M_d replaced by Lambda(q), configuration dependent, not diagonal,
  not chosen, plus the velocity-dependent mu;
* the proof: the target's energy 1/2 x~'^T M_d x~' becomes the arm's kinetic energy 1/2 qdot^T D qdot
  (= 1/2 xdot^T Lambda xdot), and the exact cancellation of the sensor-based law is replaced by the skew
  symmetry of Ddot - 2C (C from the Christoffel symbols): Vdot = -qdot^T (B + J^T (B_d + B_e) J) qdot;
  LaSalle gives x -> x̄ = (K_d + K_e)^-1 (K_d x_d + K_e x_e) where J has full rank;
* what it no longer rests on: the force measurement, J^-1 (it works for redundant arms and through
  singular configurations, where verify searches for spurious equilibria), the model beyond g; what it
  loses: the chosen contact dynamics (w_n and zeta depend on q through Lambda) and tracking (the
  argument is for a constant x_d).

References: O. Khatib, "A unified approach for motion and force control of robot manipulators: the
operational space formulation", IEEE J. Robot. Autom. 3(1), 1987; N. Hogan, ASME J. Dyn. Syst. Meas.
Control 107, 1985; Siciliano et al., Robotics, Springer 2009, section 9.2 (compliance control).
"""

from __future__ import annotations

import random

import sympy as sp

from ...derivation.algebraic import check_algebraic
from ...derivation.steps import Derivation, Step
from ...derivation.symbols import B_e, C, D, B, F_e, J, K_e, g, qddot, qdot, task_gain, x, x_d, x_e
from ..controllers import Candidate, Controller, plant
from ..interaction import equilibrium_claims, equilibrium_derivation, spring_conditions, spring_energy
from .stiffness import STATEMENT, invariant_set

__all__ = ["controller", "task_space_form"]

Kd, Bd = task_gain("K_d"), task_gain("B_d")


def task_space_form(sizes=(1,), probes=(2, 3), seed=5):
    """The closed loop in task coordinates, Lambda xddot + (mu + B_d) xdot + K_d x~ + F_e = 0, checked exactly.

    Generic instances with n = m (symbolic entries for ``sizes``, random exact rationals for ``probes``):
    the joint-space closed loop with qdot = J^-1 xdot and qddot = J^-1 (xddot - Jdot J^-1 xdot), times J^-T.
    """
    k = sp.Symbol("k", integer=True, positive=True)
    Dk, Ck, Bk, Jk, Jdk = (sp.MatrixSymbol(nm, k, k) for nm in ("D", "C", "B", "J", "Jdot"))
    Kdk, Bdk = sp.MatrixSymbol("K_d", k, k), sp.MatrixSymbol("B_d", k, k)
    xt, xd_, xdd, F = (sp.MatrixSymbol(nm, k, 1) for nm in ("xtilde", "xdot", "xddot", "F_e"))
    Lam, mu = sp.MatrixSymbol("Lambda", k, k), sp.MatrixSymbol("mu", k, k)
    qd = Jk.I * xd_
    qdd = Jk.I * (xdd - Jdk * qd)
    steps = (
        Step(Jk.I.T * (Dk * qdd + (Ck + Bk) * qd + Jk.T * (Kdk * xt + Bdk * xd_) + Jk.T * F),
             "the closed loop D qddot + (C + B) qdot + J^T (K_d x~ + B_d xdot) + J^T F_e = 0 times J^-T, with qdot = "
             "J^-1 xdot and qddot = J^-1 (xddot - Jdot qdot) (J square and nonsingular)", ("J_inv",), kind="given",
             lhs="0"),
        Step(Lam * xdd + (mu + Bdk) * xd_ + Kdk * xt + F, "the target impedance with M_d = Lambda(q), and a velocity "
             "term mu(q, qdot): Lambda = J^-T D J^-1, mu = J^-T (C + B - D J^-1 Jdot) J^-1", lhs="0"),
        Step(Jk.I.T * Dk * Jk.I, "the arm's task-space inertia", kind="given", lhs="Λ"),
        Step(sp.Inverse(Jk * Dk.I * Jk.T), "= (J D^-1 J^T)^-1", lhs="Λ"),
    )
    rng = random.Random(seed)
    insts = []
    for size, symbolic in [(s_, True) for s_ in sizes] + [(s_, False) for s_ in probes]:
        def mat(name, sym=False):
            if symbolic:
                M = sp.Matrix(size, size, lambda i, j: sp.Symbol(f"{name}{min(i, j) + 1}{max(i, j) + 1}" if sym
                                                                  else f"{name}{i + 1}{j + 1}", real=True))
            else:
                M = sp.Matrix(size, size, lambda i, j: sp.Rational(rng.randint(-9, 9), rng.randint(1, 5)))
                if sym:
                    M = M + M.T + (4 * size) * sp.eye(size)
            return M

        def vec(name):
            return sp.Matrix(size, 1, lambda i, _: sp.Symbol(f"{name}{i + 1}", real=True) if symbolic else
                             sp.Rational(rng.randint(-9, 9), rng.randint(1, 5)))
        vals = {Dk: mat("d", True), Ck: mat("c"), Bk: mat("b"), Jk: mat("j") + (sp.zeros(size) if symbolic else 3 * sp.eye(size)),
                Jdk: mat("jd"), Kdk: mat("kd", True), Bdk: mat("bd", True), xt: vec("xt"), xd_: vec("xv"),
                xdd: vec("xa"), F: vec("f")}
        Ji = vals[Jk].inv()
        vals[Lam] = Ji.T * vals[Dk] * Ji
        vals[mu] = Ji.T * (vals[Ck] + vals[Bk] - vals[Dk] * Ji * vals[Jdk]) * Ji
        vals = {S_.xreplace({k: size}) if isinstance(S_, sp.MatrixSymbol) else S_: v for S_, v in vals.items()} | vals
        insts.append((f"symbolic n = m = {size}" if symbolic else f"random exact probe n = m = {size}", vals))
    return check_algebraic(Derivation("What changes without the force sensor: the closed loop in task coordinates",
                                      steps), insts)


def _derivations(t):
    out = [equilibrium_derivation(t.loop, Kp_name="K_d")]
    if t.loop.task.m == t.loop.n:
        out.append(task_space_form())
    return out


NOFS_STATEMENT = STATEMENT.replace("K_p", "K_d").replace("K_v", "B_d")


def _invariant(t):
    return invariant_set(t, "K_d", NOFS_STATEMENT)


def controller() -> Controller:
    law = g - J.T * (Kd * (x - x_d) + Bd * J * qdot)
    external = J.T * F_e
    V, steps = spring_energy(Kp_name="K_d", Kv_name="B_d")
    return Controller(
        name="impedance-nofs", title="impedance control without force measurement (task-space PD + gravity)",
        law=law, gains=("K_d", "B_d"), default_structures={"K_d": "diagonal", "B_d": "diagonal"},
        setpoint_only=True,
        closed_loop=(
            Step(plant(law, external), "plant in contact, D qddot + C qdot + B qdot + g + J^T F_e = u, with u = g - "
                 "J^T (K_d (x - x_d) + B_d J qdot): no force measurement, no J^-1", ("plant", "contact"),
                 kind="given", lhs="0"),
            Step(D * qddot + (C + B + J.T * (Bd + B_e) * J) * qdot + J.T * Kd * (x - x_d) + J.T * K_e * (x - x_e),
                 "g cancels; F_e = K_e (x - x_e) + B_e J qdot is NOT cancelled: it acts through J^T", (), lhs="0"),
        ),
        error_dynamics="D qddot + (C + B + J^T (B_d + B_e) J) qdot + J^T K_d (x - x_d) + J^T K_e (x - x_e) = 0; in task "
                       "coordinates Lambda(q) xddot + (mu + B_d) xdot + K_d x~ = -F_e",
        candidates={"energy": Candidate("energy", V, steps, None, False,
                                        description="V = 1/2 qdot^T D qdot + 1/2 x~^T K_d x~ + 1/2 (x - x_e)^T K_e "
                                                    "(x - x_e): the arm's kinetic energy replaces the target's")},
        default_candidate="energy",
        notes=("without force measurement the target inertia is the arm's Lambda(q) = (J D^-1 J^T)^-1: not chosen, "
               "configuration dependent; the law is stiffness control with (K_p, K_v) = (K_d, B_d)",),
        task_gains=("K_d", "B_d"), external=external, target="x",
        analysis_conditions=lambda t: spring_conditions(t, "K_d", "B_d"), invariant_set=_invariant,
        derivations=_derivations, certificate_claims=lambda t: equilibrium_claims(t, "K_d"), steady_spring="K_d",
    )
