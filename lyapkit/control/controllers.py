"""The joint-space controllers, each as data.

A controller is its law u(q, qdot, t) written in the matrix vocabulary of
:mod:`lyapkit.derivation.symbols`, its gains with default structures, the
desired trajectory it needs, the closed-loop derivation (the plant with the
law substituted, reduced to the error dynamics) and its Lyapunov candidates
with their derivations. The machinery that checks steps, extracts
quadratic forms and picks the theorem lives once, in
:mod:`lyapkit.lyapunov`.

References: M. Takegaki, S. Arimoto, "A new feedback method for dynamic
control of manipulators", ASME J. Dyn. Syst. Meas. Control 103, 1981 (PD +
gravity); J.-J. E. Slotine, W. Li, "On the adaptive control of robot
manipulators", Int. J. Robotics Research 6(3), 1987, and the lecture in
``shared/seeds`` (Li-Slotine); M. W. Spong et al., Robot Modeling and
Control, 2nd ed., ch. 9 (computed torque, PD).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import lru_cache

import sympy as sp

from ..derivation.steps import Derivation, Step
from ..derivation.symbols import (B, C, D, Ddot, Kd, Kp, Kv, Lam, P, e, edot, g, n, qddot, qddot_d, qdot,
                                  qdot_d, r, rdot, z)
from ..errors import InputError

__all__ = ["Controller", "Candidate", "CONTROLLERS", "get_controller"]

half = sp.Rational(1, 2)
I_n = sp.Identity(n)
Z_n = sp.ZeroMatrix(n, n)
P_L = sp.MatrixSymbol("P_L", 2 * n, 2 * n)
Q_L = sp.MatrixSymbol("Q_L", 2 * n, 2 * n)
A_ct = sp.BlockMatrix([[Z_n, I_n], [-Kp, -Kv]])
zdot = sp.BlockMatrix([[edot], [qddot - qddot_d]])


@dataclass(frozen=True)
class Candidate:
    """A Lyapunov function candidate with its derivation of Vdot.

    ``Q`` is the matrix with Vdot = -z^T Q z (z = (e, edot)); ``definite``
    says whether -Vdot can be positive definite in z (False when Vdot only
    involves part of the state, e.g. -qdot^T (B + Kd) qdot).
    """

    name: str
    V: object
    steps: tuple
    Q: object
    definite: bool
    V_matrix: object = None
    description: str = ""


@dataclass(frozen=True)
class Controller:
    """A control law and its stability argument, as data."""

    name: str
    title: str
    law: object
    gains: tuple
    default_structures: dict
    setpoint_only: bool
    closed_loop: tuple
    error_dynamics: str
    candidates: dict
    default_candidate: str
    notes: tuple = field(default=())

    def candidate(self, name=None) -> Candidate:
        key = name or self.default_candidate
        if key not in self.candidates:
            raise InputError(f"--candidate: {self.name} has no candidate '{key}' "
                             f"(choose from {', '.join(self.candidates)})")
        return self.candidates[key]

    def closed_loop_derivation(self) -> Derivation:
        return Derivation(f"Closed loop of {self.title}", self.closed_loop, self.law)

    def lyapunov_derivation(self, candidate=None) -> Derivation:
        c = self.candidate(candidate)
        return Derivation(f"Lyapunov analysis: {c.description or c.name}", c.steps, self.law)


def _plant(law):
    return D * qddot + C * qdot + B * qdot + g - law


# -- Li-Slotine ------------------------------------------------------------------------
@lru_cache(maxsize=None)
def _li_slotine() -> Controller:
    _ls_law = D * (qddot_d - Lam * edot) + (C + B) * (qdot_d - Lam * e) - Kd * r + g
    _ls_Q = sp.BlockMatrix([[Lam * (B + Kd) * Lam, Lam * B], [B * Lam, B + Kd]])
    _ls_closed = (
        Step(_plant(_ls_law), "plant D qddot + (C + B) qdot + g = u with the Li-Slotine law substituted", ("plant",),
             kind="given", lhs="0"),
        Step(D * (qddot - qddot_d + Lam * edot) + (C + B) * (qdot - qdot_d + Lam * e) + Kd * r,
             "collect the terms multiplying D, C + B and K_d", (), lhs="0"),
        Step(D * rdot + (C + B + Kd) * r, "r = edot + Lambda e, rdot = eddot + Lambda edot", (), lhs="0"),
    )
    _ls_steps = (
        Step(half * r.T * D * r + e.T * Lam * Kd * e, "Lyapunov candidate (lecture)", kind="given", lhs="V"),
        Step(r.T * D * rdot + half * r.T * Ddot * r + 2 * e.T * Lam * Kd * edot,
             "product rule; D symmetric; constant gains with Lambda K_d symmetric",
             ("D_sym", "const_gains", "sym:Lambda", "sym:K_d", "commute:Lambda,K_d"), kind="dt", lhs="Vdot"),
        Step(-r.T * (C + B + Kd) * r + half * r.T * Ddot * r + 2 * e.T * Lam * Kd * edot,
             "closed loop: D rdot = -(C + B + K_d) r", ("plant", "D_sym"), kind="closed_loop", multiplier=r, lhs="Vdot"),
        Step(-r.T * (B + Kd) * r + half * r.T * (Ddot - 2 * C) * r + 2 * e.T * Lam * Kd * edot,
             "separate Ddot - 2C", (), lhs="Vdot"),
        Step(-r.T * (B + Kd) * r + 2 * e.T * Lam * Kd * edot,
             "skew-symmetry: r^T (Ddot - 2C) r = 0", ("christoffel",), lhs="Vdot"),
        Step(-edot.T * (B + Kd) * edot - e.T * Lam * (B + Kd) * Lam * e - 2 * e.T * Lam * B * edot,
             "expand r = edot + Lambda e; the e^T Lambda K_d edot terms cancel", ("sym:Lambda", "sym:K_d"), lhs="Vdot"),
        Step(-z.T * _ls_Q * z, "quadratic form in z = (e, edot)", ("sym:Lambda",), lhs="Vdot"),
    )
    _ls_r_steps = (
        Step(half * r.T * D * r, "candidate in r alone (no e term)", kind="given", lhs="V"),
        Step(r.T * D * rdot + half * r.T * Ddot * r, "product rule; D symmetric; constant Lambda (in r)",
         ("D_sym", "const_gains"), kind="dt", lhs="Vdot"),
        Step(-r.T * (C + B + Kd) * r + half * r.T * Ddot * r, "closed loop: D rdot = -(C + B + K_d) r",
             ("plant", "D_sym"), kind="closed_loop", multiplier=r, lhs="Vdot"),
        Step(-r.T * (B + Kd) * r + half * r.T * (Ddot - 2 * C) * r, "separate Ddot - 2C", (), lhs="Vdot"),
        Step(-r.T * (B + Kd) * r, "skew-symmetry: r^T (Ddot - 2C) r = 0", ("christoffel",), lhs="Vdot"),
    )
    LI_SLOTINE = Controller(
        name="li-slotine", title="the Li-Slotine tracking controller",
        law=_ls_law, gains=("K_d", "Lambda"), default_structures={"K_d": "diagonal", "Lambda": "diagonal"},
        setpoint_only=False, closed_loop=_ls_closed, error_dynamics="D rdot + (C + B + K_d) r = 0",
        candidates={
            "lecture": Candidate("lecture", _ls_steps[0].expr, _ls_steps, _ls_Q, True,
                                 V_matrix=half * sp.BlockMatrix([[D, D * Lam], [Lam * D, Lam * D * Lam + 2 * Lam * Kd]]),
                                 description="V = 1/2 r^T D r + e^T Lambda K_d e"),
            "r-only": Candidate("r-only", _ls_r_steps[0].expr, _ls_r_steps, None, False,
                                description="V = 1/2 r^T D r"),
        },
        default_candidate="lecture",
        notes=("u = D(qddot_d - Lambda edot) + (C + B)(qdot_d - Lambda e) - K_d r + g, r = edot + Lambda e",),
    )
    return LI_SLOTINE


# -- PD + gravity (Takegaki-Arimoto) ------------------------------------------------------
@lru_cache(maxsize=None)
def _pd_gravity() -> Controller:
    _pdg_law = g - Kp * e - Kd * qdot
    _pd_qdot_Q = sp.BlockMatrix([[Z_n, Z_n], [Z_n, B + Kd]])
    PD_GRAVITY = Controller(
        name="pd-gravity", title="PD control with gravity compensation (Takegaki-Arimoto)",
        law=_pdg_law, gains=("K_p", "K_d"), default_structures={"K_p": "diagonal", "K_d": "diagonal"},
        setpoint_only=True,
        closed_loop=(
            Step(_plant(_pdg_law), "plant with u = g - K_p e - K_d qdot substituted", ("plant",), kind="given",
                 lhs="0"),
            Step(D * qddot + (C + B + Kd) * qdot + Kp * e, "g cancels", (), lhs="0"),
        ),
        error_dynamics="D qddot + (C + B + K_d) qdot + K_p e = 0",
        candidates={"energy": Candidate(
            "energy", half * qdot.T * D * qdot + half * e.T * Kp * e,
            (
                Step(half * qdot.T * D * qdot + half * e.T * Kp * e, "kinetic energy + virtual spring", kind="given",
                     lhs="V"),
                Step(qdot.T * D * qddot + half * qdot.T * Ddot * qdot + e.T * Kp * qdot,
                     "product rule; D, K_p symmetric; constant q_d (edot = qdot)",
                     ("D_sym", "sym:K_p", "const_gains", "setpoint"), kind="dt", lhs="Vdot"),
                Step(-qdot.T * (C + B + Kd) * qdot - qdot.T * Kp * e + half * qdot.T * Ddot * qdot + e.T * Kp * qdot,
                     "closed loop: D qddot = -(C + B + K_d) qdot - K_p e", ("plant", "D_sym"), kind="closed_loop",
                     multiplier=qdot, lhs="Vdot"),
                Step(-qdot.T * (B + Kd) * qdot + half * qdot.T * (Ddot - 2 * C) * qdot, "K_p symmetric: the spring terms cancel",
                     ("sym:K_p",), lhs="Vdot"),
                Step(-qdot.T * (B + Kd) * qdot, "energy identity qdot^T (Ddot - 2C) qdot = 0", ("energy",), lhs="Vdot"),
                Step(-z.T * _pd_qdot_Q * z, "quadratic form in z = (e, edot), edot = qdot", ("setpoint",), lhs="Vdot"),
            ), _pd_qdot_Q, False, description="V = 1/2 qdot^T D qdot + 1/2 e^T K_p e")},
        default_candidate="energy",
    )
    return PD_GRAVITY


# -- PD without gravity compensation ---------------------------------------------------------
@lru_cache(maxsize=None)
def _pd() -> Controller:
    _pd_qdot_Q = sp.BlockMatrix([[Z_n, Z_n], [Z_n, B + Kd]])
    _pd_law = -Kp * e - Kd * qdot
    PD = Controller(
        name="pd", title="PD control without gravity compensation",
        law=_pd_law, gains=("K_p", "K_d"), default_structures={"K_p": "diagonal", "K_d": "diagonal"},
        setpoint_only=True,
        closed_loop=(
            Step(_plant(_pd_law), "plant with u = -K_p e - K_d qdot substituted", ("plant",), kind="given", lhs="0"),
            Step(D * qddot + (C + B + Kd) * qdot + Kp * e + g, "collect terms", (), lhs="0"),
        ),
        error_dynamics="D qddot + (C + B + K_d) qdot + K_p e + g(q) = 0",
        candidates={"energy": Candidate(
            "energy", half * qdot.T * D * qdot + half * e.T * Kp * e + P,
            (
                Step(half * qdot.T * D * qdot + half * e.T * Kp * e + P,
                     "kinetic + spring + potential energy (shifted by a constant about the equilibrium)", kind="given",
                     lhs="V"),
                Step(qdot.T * D * qddot + half * qdot.T * Ddot * qdot + e.T * Kp * qdot + g.T * qdot,
                     "product rule; D, K_p symmetric; constant q_d; dP/dt = g^T qdot",
                     ("D_sym", "sym:K_p", "const_gains", "setpoint", "gravity"), kind="dt", lhs="Vdot"),
                Step(-qdot.T * (C + B + Kd) * qdot - qdot.T * Kp * e - qdot.T * g + half * qdot.T * Ddot * qdot
                     + e.T * Kp * qdot + g.T * qdot,
                     "closed loop: D qddot = -(C + B + K_d) qdot - K_p e - g", ("plant", "D_sym"), kind="closed_loop",
                     multiplier=qdot, lhs="Vdot"),
                Step(-qdot.T * (B + Kd) * qdot + half * qdot.T * (Ddot - 2 * C) * qdot,
                     "K_p symmetric: spring and gravity terms cancel", ("sym:K_p",), lhs="Vdot"),
                Step(-qdot.T * (B + Kd) * qdot, "energy identity qdot^T (Ddot - 2C) qdot = 0", ("energy",), lhs="Vdot"),
                Step(-z.T * _pd_qdot_Q * z, "quadratic form in z = (e, edot), edot = qdot", ("setpoint",), lhs="Vdot"),
            ), _pd_qdot_Q, False,
            description="V = 1/2 qdot^T D qdot + 1/2 e^T K_p e + P(q)")},
        default_candidate="energy",
        notes=("without gravity compensation the equilibrium is shifted: K_p (q - q_d) + g(q) = 0",),
    )
    return PD


# -- computed torque --------------------------------------------------------------------------
@lru_cache(maxsize=None)
def _computed_torque() -> Controller:
    _ct_v = qddot_d - Kv * edot - Kp * e
    _ct_law = D * _ct_v + C * qdot + B * qdot + g
    COMPUTED_TORQUE = Controller(
        name="computed-torque", title="computed-torque (inverse dynamics) control",
        law=_ct_law, gains=("K_p", "K_v"), default_structures={"K_p": "diagonal", "K_v": "diagonal"},
        setpoint_only=False,
        closed_loop=(
            Step(_plant(_ct_law), "plant with u = D(qddot_d - K_v edot - K_p e) + C qdot + B qdot + g", ("plant",),
                 kind="given", lhs="0"),
            Step(D * (qddot - qddot_d + Kv * edot + Kp * e), "C, B and g cancel", (), lhs="0"),
        ),
        error_dynamics="eddot + K_v edot + K_p e = 0 (D nonsingular)",
        candidates={"lyapunov-equation": Candidate(
            "lyapunov-equation", z.T * P_L * z,
            (
                Step(z.T * P_L * z, "quadratic candidate, P_L = P_L^T > 0 from the Lyapunov equation", kind="given",
                     lhs="V"),
                Step(2 * z.T * P_L * zdot, "product rule; P_L constant and symmetric", ("sym:P_L",), kind="dt",
                     lhs="Vdot", robot=False),
                Step(z.T * (A_ct.T * P_L + P_L * A_ct) * z,
                     "error dynamics zdot = A z, A = [[0, I], [-K_p, -K_v]] (D cancels: D nonsingular)",
                     ("plant", "D_inv", "sym:P_L"), kind="closed_loop", solution=_ct_v, lhs="Vdot", robot=False),
                Step(-z.T * Q_L * z, "Lyapunov equation A^T P_L + P_L A = -Q_L", ("lyap",), lhs="Vdot", robot=False),
            ), Q_L, True, V_matrix=P_L, description="V = z^T P_L z")},
        default_candidate="lyapunov-equation",
        notes=("the law compensates C qdot + B qdot + g exactly (perfect model)",),
    )
    return COMPUTED_TORQUE


_FACTORIES = {"pd": _pd, "pd-gravity": _pd_gravity, "computed-torque": _computed_torque,
              "li-slotine": _li_slotine}
CONTROLLERS = tuple(_FACTORIES)


def get_controller(name) -> Controller:
    """A controller by name."""
    if name not in _FACTORIES:
        raise InputError(f"unknown controller '{name}' (choose from {', '.join(CONTROLLERS)})")
    return _FACTORIES[name]()
