"""The kinematic tree every robot source is translated into.

A DH table, a modified-DH table, a URDF and a built-in robot all become a
:class:`Chain`: a tuple of moving :class:`Body` objects, each attached by one
joint (revolute or prismatic) to its parent body (or to the base). The frame
of body i is

    T_i = T_parent(i) @ before_i @ motion_i(q_i + offset_i) @ after_i

where ``motion`` is a rotation about (revolute) or a translation along
(prismatic) the local z axis, and ``before``/``after`` are fixed exact 4x4
transforms. The inertial parameters of body i (mass, centre of mass, inertia
tensor about the centre of mass) are expressed in that body frame T_i.

:func:`lyapkit.models.manipulator.build_manipulator` turns a chain into the
Euler-Lagrange model; nothing downstream knows where the chain came from.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import sympy as sp

__all__ = ["Body", "Chain", "REVOLUTE", "PRISMATIC", "validate_link", "validate_chain", "check_magnitude"]

#: physical parameters beyond this magnitude are refused as input errors
MAX_MAGNITUDE = 10**15

REVOLUTE = "revolute"
PRISMATIC = "prismatic"


@dataclass(frozen=True)
class Body:
    """One moving link and the joint that moves it.

    Parameters
    ----------
    name : str
        Link name (used in messages).
    joint : str
        Joint name.
    kind : {"revolute", "prismatic"}
        Joint type; the motion is about/along the local z axis.
    parent : int
        Index of the parent body in ``Chain.bodies``, or -1 for the base.
    before, after : sympy.Matrix
        Fixed 4x4 transforms before and after the joint motion.
    offset : sympy.Expr
        Constant added to the joint variable (angle or length).
    mass : sympy.Expr
        Link mass (a number or a parameter symbol).
    com : sympy.Matrix
        Centre of mass, 3x1, in the body frame.
    inertia : sympy.Matrix
        Inertia tensor about the centre of mass, 3x3, in the body frame.
    motor_inertia : sympy.Expr
        Rotor inertia Jm on the motor side (0 for none).
    gear_ratio : sympy.Expr
        Gear ratio G; the joint sees J = Jm G^2.
    friction : sympy.Expr
        Viscous friction coefficient on the joint side.
    limits : tuple or None
        (lower, upper) joint limits, exact, or None.
    """

    name: str
    joint: str
    kind: str
    parent: int
    before: sp.Matrix
    after: sp.Matrix
    offset: sp.Expr = sp.Integer(0)
    mass: sp.Expr = sp.Integer(0)
    com: sp.Matrix = field(default_factory=lambda: sp.zeros(3, 1))
    inertia: sp.Matrix = field(default_factory=lambda: sp.zeros(3, 3))
    motor_inertia: sp.Expr = sp.Integer(0)
    gear_ratio: sp.Expr = sp.Integer(1)
    friction: sp.Expr = sp.Integer(0)
    limits: tuple | None = None

    @property
    def reflected_inertia(self) -> sp.Expr:
        """J = Jm G^2, the rotor inertia seen at the joint."""
        return self.motor_inertia * self.gear_ratio**2


@dataclass(frozen=True)
class Chain:
    """A robot as a kinematic tree of moving bodies.

    Parameters
    ----------
    name : str
        Robot name.
    bodies : tuple of Body
        Moving bodies, parents before children; body i is moved by q_{i+1}.
    gravity : sympy.Matrix
        Gravitational acceleration in the base frame, 3x1 (e.g. (0, 0, -g)).
    params : dict
        Parameter symbol -> exact numeric default.
    source : str
        Where the chain came from (built-in name or file path).
    notes : tuple of str
        Remarks made while building it (merged fixed links, approximated
        angles), shown in reports.
    platform : PlatformGeometry or None
        For a parallel platform (:mod:`lyapkit.models.platform`): the legs'
        geometry; the chain is then its task-space equivalent.
    """

    name: str
    bodies: tuple
    gravity: sp.Matrix
    params: dict
    source: str = ""
    notes: tuple = ()
    platform: object = None

    @property
    def n(self) -> int:
        """Number of joints (degrees of freedom)."""
        return len(self.bodies)


def check_magnitude(value, where):
    """Refuse parameter values that are not finite or absurdly large."""
    from ..errors import InputError

    if value.is_Rational and abs(value) > MAX_MAGNITUDE:
        raise InputError(f"{where}: value {float(value):.3g} is out of range (|value| <= 1e15)")


def validate_link(mass, inertia, params, where, problems):
    """Physical checks of one link at given parameter values (exact); appends messages."""
    m = mass.subs(params)
    if m.is_number and m < 0:
        problems.append(f"{where}: negative mass {m}")
    I = inertia.subs(params)
    if all(e.is_number for e in I):
        minors = [I[0, 0], I[1, 1], I[2, 2],
                  I[0, 0] * I[1, 1] - I[0, 1] ** 2, I[1, 1] * I[2, 2] - I[1, 2] ** 2,
                  I[0, 0] * I[2, 2] - I[0, 2] ** 2, I.det()]
        if any(v < 0 for v in minors):
            import numpy as np

            ev = min(np.linalg.eigvalsh(np.array(I.tolist(), dtype=float)))
            problems.append(f"{where}: inertia matrix is not positive semidefinite (eigenvalue {ev:.3g})")


def validate_chain(chain, values, where):
    """Validate every link with the given parameter values; raise ModelError listing all failures."""
    from ..errors import ModelError

    problems = []
    for i, b in enumerate(chain.bodies, start=1):
        validate_link(b.mass, b.inertia, values, f"{where}: link {i} ({b.name})", problems)
        J = b.reflected_inertia.subs(values)
        if J.is_number and J < 0:
            problems.append(f"{where}: link {i} ({b.name}): negative rotor inertia {J}")
        f = sp.sympify(b.friction).subs(values)  # safe: model expression
        if f.is_number and f < 0:
            problems.append(f"{where}: link {i} ({b.name}): negative viscous friction {f}")
    if problems:
        raise ModelError("; ".join(problems))
