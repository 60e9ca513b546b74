"""The controller interface and the registry of controllers.

A controller is one module in :mod:`lyapkit.control.laws` that carries its
whole argument (DESIGN.md decision 9): its law u(q, qdot, t) in the matrix
vocabulary of :mod:`lyapkit.derivation.symbols`, its gains with default
structures, the closed-loop derivation, its Lyapunov candidates with their
derivations, and the hooks through which the generic drivers ask it for what
only it knows:

``task_gains``, ``external``, ``target``
    a task-space controller names its m x m gains, the force term on the
    plant (``J^T F_e`` in contact) and its set point (``"x"``: x_d in task
    space; ``"q"``: q_d in joint space);
``analysis_forms(tools)``
    the quadratic forms on the robot (Q, and V's matrix), with the
    conditions they need; default: Q of the candidate, Q > 0 when the
    candidate is definite (:class:`lyapkit.lyapunov.analysis.AnalysisTools`);
``analysis_conditions(tools)``
    further gain conditions (e.g. Lambda K_d > 0 for V > 0);
``certificate_claims(tools)``
    the claims of its certificate beyond the generic ones (bounds of D(q),
    margins, rates; :class:`lyapkit.certify.verify.CertifyTools`);
``derivations(tools)``
    further checked derivations beyond the closed loop and Vdot (e.g. the
    steady state in contact), as :class:`lyapkit.derivation.steps.Derivation`
    objects already checked;
``invariant_set(tools)``
    the LaSalle step of a set-point loop whose invariant set is not
    {e = 0}: ``(CheckResult, statement)`` (default: the closed loop with
    qdot = 0 reduced to K_p e = 0);
``sampled_loop(tools)``
    the loop's linear model in contact for sampled (zero-order hold)
    control, ``(A, B_u, K, description)`` with exact sympy matrices
    (xdot = A x + B_u u, u_k = -K x_k), or None where it has none; with
    ``verify --rate`` its Schur stability is certified;
``theorem(tools)``
    the controller's own conclusion ``(name, kind, statement)`` when
    neither the direct method nor LaSalle is its argument (e.g. a linear
    decoupled loop decided by Routh-Hurwitz); its verdict is the worst of
    the steps and conditions it rests on;
``implicit``
    quantities the law defines by a linear equation, ``((y, A, b), ...)``
    meaning A y = b (e.g. the resolved acceleration J a_r = v_x - Jdot
    qdot); derivation steps cite them as relations, the simulator solves
    them;
``simulation_inputs``
    extra constant matrices the compiled V(t) needs, as ``((name, rows,
    cols), ...)`` in units of n, with ``simulation_values(loop, tools)``
    giving their exact values.

:func:`lyapkit.lyapunov.analyze`, :func:`lyapkit.verify`,
:func:`lyapkit.simulate` and the reports call these hooks and never test a
controller's name; adding a controller is its module and one line in
:data:`REGISTRY`.
"""

from __future__ import annotations

import importlib
from dataclasses import dataclass, field
from typing import Callable

import sympy as sp

from ..derivation.steps import Derivation
from ..derivation.symbols import B, C, D, g, n, qddot, qdot
from ..errors import InputError

__all__ = ["Controller", "Candidate", "CONTROLLERS", "REGISTRY", "get_controller", "plant", "kp_positive", "half",
           "I_n", "Z_n"]

half = sp.Rational(1, 2)
I_n = sp.Identity(n)
Z_n = sp.ZeroMatrix(n, n)


def plant(law, external=None):
    """The plant residual D qddot + C qdot + B qdot + g (+ external, e.g. J^T F_e) - u with u = law."""
    lhs = D * qddot + C * qdot + B * qdot + g
    return (lhs if external is None else lhs + external) - law


def kp_positive(t):
    """The ``analysis_conditions`` hook of an energy candidate with a K_p spring: K_p > 0 (with D > 0, V > 0)."""
    return [t.gain_condition("K_p (V positive definite, with D > 0)", t.loop.gains["K_p"].matrix)]


@dataclass(frozen=True)
class Candidate:
    """A Lyapunov function candidate with its derivation of Vdot.

    ``Q`` is the matrix with Vdot = -z^T Q z (z = (e, edot)); ``definite``
    says whether -Vdot can be positive definite in z (False when Vdot only
    involves part of the state, e.g. -qdot^T (B + Kd) qdot). ``V_matrix``
    and ``V_vector``: V = w^T V_matrix w with w = ``V_vector``, an identity
    :func:`lyapkit.lyapunov.analyze` checks like every derivation step;
    ``show_V_matrix`` puts it in the derivation report.
    """

    name: str
    V: object
    steps: tuple
    Q: object
    definite: bool
    V_matrix: object = None
    description: str = ""
    V_vector: object = None
    V_uses: tuple = ()
    show_V_matrix: bool = False


@dataclass(frozen=True)
class Controller:
    """A control law and its stability argument: data and hooks (see the module docstring)."""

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
    analysis_forms: Callable | None = None
    analysis_conditions: Callable | None = None
    certificate_claims: Callable | None = None
    simulation_inputs: tuple = ()
    simulation_values: Callable | None = None
    task_gains: tuple = ()
    external: object = None
    derivations: Callable | None = None
    target: str | None = None
    invariant_set: Callable | None = None
    dof: int | None = None  # a controller for robots with exactly this many joints
    sampled_loop: Callable | None = None
    implicit: tuple = ()
    square: bool = False  # needs an invertible (square) task Jacobian J
    steady_spring: str | None = None  # the gain that is the spring toward x_d in contact (F̄_e in simulations)
    theorem: Callable | None = None  # tools -> (name, kind, statement): a controller's own conclusion
    force_reference: bool = False  # takes a force reference f_d (--force)
    facts: tuple = ()  # relations that hold by a checked condition: ((expr that vanishes, assumption key), ...)
    states: tuple = ()  # the law's own states: ((y, ydot), ...), e.g. the force-error integral (xi, f_d - F_e)

    @property
    def task_space(self) -> bool:
        """Whether the law works in a task space x = f(q) (needs a :class:`lyapkit.kinematics.TaskSpace`)."""
        return bool(self.task_gains) or self.external is not None

    def candidate(self, name=None) -> Candidate:
        key = name or self.default_candidate
        if key not in self.candidates:
            raise InputError(field=("candidate", None), detail=f"{self.name} has no candidate '{key}' "
                             f"(choose from {', '.join(self.candidates)})")
        return self.candidates[key]

    @property
    def relations(self) -> tuple:
        """What derivation steps may cite as zero: A y - b for each implicit definition, and the stated facts."""
        return tuple((A * y - b, f"def:{y.name}") for y, A, b in self.implicit) + tuple(self.facts)

    def derivation(self, title, steps) -> Derivation:
        """A derivation under this controller's law, force term and relations."""
        return Derivation(title, steps, self.law, external=self.external, relations=self.relations)

    def closed_loop_derivation(self) -> Derivation:
        return self.derivation(f"Closed loop of {self.title}", self.closed_loop)

    def lyapunov_derivation(self, candidate=None) -> Derivation:
        c = self.candidate(candidate)
        return self.derivation(f"Lyapunov analysis: {c.description or c.name}", c.steps)


#: controller name -> module in lyapkit.control.laws defining ``controller()``
REGISTRY = {
    "pd": "pd",
    "pd-gravity": "pd_gravity",
    "computed-torque": "computed_torque",
    "li-slotine": "li_slotine",
    "pd-plus": "pd_plus",
    "stiffness": "stiffness",
    "stiffness-1dof": "stiffness_1dof",
    "stiffness-jd": "stiffness_jd",
    "joint-stiffness": "joint_stiffness",
    "joint-stiffness-frozen": "joint_stiffness_frozen",
    "impedance": "impedance",
    "impedance-nofs": "impedance_nofs",
    "hybrid": "hybrid",
}
CONTROLLERS = tuple(REGISTRY)
_LOADED = {}


def get_controller(name) -> Controller:
    """A controller by name.

    Examples
    --------
    >>> get_controller("li-slotine").gains
    ('K_d', 'Lambda')
    """
    if not isinstance(name, str) or name not in REGISTRY:
        raise InputError(field=("controller", None), detail=f"unknown controller '{name}' (choose from "
                         f"{', '.join(CONTROLLERS)})")
    if name not in _LOADED:
        _LOADED[name] = importlib.import_module(f"{__package__}.laws.{REGISTRY[name]}").controller()
    return _LOADED[name]
