"""Serial chains from standard (Denavit-Hartenberg) or modified (Craig) tables.

Standard DH (Spong; Corke's ``Revolute``): link i's frame is reached by
    A_i = Rz(theta_i) Tz(d_i) Tx(a_i) Rx(alpha_i).
Modified DH (Craig; Corke's ``RevoluteMDH``): row i holds alpha_{i-1},
a_{i-1}, theta_i, d_i and
    A_i = Rx(alpha_{i-1}) Tx(a_{i-1}) Rz(theta_i) Tz(d_i).
The joint variable is added to theta (revolute) or d (prismatic); the
table's theta or d is then the joint offset. Inertial parameters are in
the link frame i of the respective convention.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import sympy as sp

from ..errors import ModelError
from .chain import PRISMATIC, REVOLUTE, Body, Chain
from .transforms import exact_cos_sin, homogeneous, rot_x, rot_z, trans

__all__ = ["DHRow", "chain_from_dh", "STANDARD", "MODIFIED"]

STANDARD = "standard"
MODIFIED = "modified"


@dataclass(frozen=True)
class DHRow:
    """One row of a DH or MDH table with the link's inertial data."""

    kind: str = REVOLUTE
    a: sp.Expr = sp.Integer(0)
    alpha: sp.Expr = sp.Integer(0)
    d: sp.Expr = sp.Integer(0)
    theta: sp.Expr = sp.Integer(0)
    mass: sp.Expr = sp.Integer(0)
    com: sp.Matrix = field(default_factory=lambda: sp.zeros(3, 1))
    inertia: sp.Matrix = field(default_factory=lambda: sp.zeros(3, 3))
    motor_inertia: sp.Expr = sp.Integer(0)
    gear_ratio: sp.Expr = sp.Integer(1)
    friction: sp.Expr = sp.Integer(0)
    limits: tuple | None = None
    name: str = ""


def _rx(alpha):
    c, s = exact_cos_sin(alpha)
    return homogeneous(rot_x(c, s))


def _rz(theta):
    c, s = exact_cos_sin(theta)
    return homogeneous(rot_z(c, s))


def chain_from_dh(name, rows, *, convention=STANDARD, gravity=None, params=None, source="", notes=()):
    """Build a serial :class:`Chain` from DH table rows.

    Parameters
    ----------
    name : str
        Robot name.
    rows : sequence of DHRow
        One row per joint, base to tip.
    convention : {"standard", "modified"}
        Which DH convention the table uses.
    gravity : sympy.Matrix, optional
        Gravitational acceleration in the base frame (default (0, 0, -9.81)).
    params : dict, optional
        Parameter symbol -> default value.

    Examples
    --------
    >>> ch = chain_from_dh("link", [DHRow(a=1, mass=1)])
    >>> ch.n, ch.bodies[0].kind
    (1, 'revolute')
    """
    if convention not in (STANDARD, MODIFIED):
        raise ModelError(f"{source or name}: unknown DH convention '{convention}' (use standard or modified)")
    bodies = []
    for i, r in enumerate(rows):
        label = r.name or f"link{i + 1}"
        if r.kind == REVOLUTE:
            offset = r.theta
            if convention == STANDARD:
                before, after = sp.eye(4), trans(z=r.d) * trans(x=r.a) * _rx(r.alpha)
            else:
                before, after = _rx(r.alpha) * trans(x=r.a), trans(z=r.d)
        elif r.kind == PRISMATIC:
            offset = r.d
            if convention == STANDARD:
                before, after = sp.eye(4), _rz(r.theta) * trans(x=r.a) * _rx(r.alpha)
            else:
                before, after = _rx(r.alpha) * trans(x=r.a) * _rz(r.theta), sp.eye(4)
        else:
            raise ModelError(f"{source or name}: joint {i + 1}: unknown joint type '{r.kind}'")
        bodies.append(Body(
            name=label, joint=f"joint{i + 1}", kind=r.kind, parent=i - 1,
            before=before, after=after, offset=sp.sympify(offset),  # safe: exact values from the table
            mass=r.mass, com=sp.Matrix(r.com), inertia=sp.Matrix(r.inertia),
            motor_inertia=r.motor_inertia, gear_ratio=r.gear_ratio, friction=r.friction, limits=r.limits,
        ))
    if gravity is None:
        gravity = sp.Matrix([0, 0, sp.Rational(-981, 100)])
    return Chain(name=name, bodies=tuple(bodies), gravity=sp.Matrix(gravity), params=dict(params or {}),
                 source=source, notes=tuple(notes))
