"""Parallel platforms (the Stewart-Gough platform) as robot files, and their task-space chain.

A Stewart platform is a rigid moving platform joined to a fixed base by six legs of controlled length.
Leg i runs from the base anchor b_i (base frame) to the platform anchor p_i (platform frame); with the
platform pose x = (x, y, z, psi, theta, phi), position p and orientation R(x) = Rz(psi) Ry(theta) Rx(phi)
(z-y-x Euler angles: yaw, pitch, roll), its length is l_i = |p + R p_i - b_i| (inverse kinematics).

**The model's assumption**: the legs are massless (their inertia is neglected, as in most control
analyses of the platform; Lebret, Liu and Lewis 1993 discuss the error it makes). The kinetic and
potential energy are then the platform's alone, and in the coordinates x they are exactly those of the
last body of the serial chain

    prismatic x, prismatic y, prismatic z, revolute z (psi), revolute y (theta), revolute x (phi)

with bodies 1-5 massless and body 6 the platform: T_6(x) = Trans(p) Rz(psi) Ry(theta) Rx(phi).
:func:`platform_chain` builds that chain, so M(x), V_m(x, xdot) (Christoffel) and G(x) of the task-space
dynamics M xddot + V_m xdot + G = F are derived, checked and bounded by the same code as every serial
arm, and F = J(x)^T f maps the leg forces f to the generalized forces (:mod:`lyapkit.parallel`). The
angle convention is singular where cos(theta) = 0 (gimbal lock: psi and phi rotate about the same axis);
there M(x) is singular too, so the platform's workspace box (its joint limits) must keep |theta| < pi/2.

The file format (``type = "stewart"``)::

    name = "my-hexapod"
    type = "stewart"
    gravity = [0, 0, -9.81]

    [platform]
    mass = 10
    com = [0, 0, 0]                  # platform frame
    inertia = [0.2253, 0.2253, 0.45] # about the com, platform frame ([Ixx, Iyy, Izz], 6 values or 3x3)
    tool = [0, 0, 0.2]               # the tool point (the cutter), platform frame
    home = [0, 0, 0.5, 0, 0, 0]      # a pose: x, y, z, psi, theta, phi (forward kinematics starts here)

    [workspace]                      # the box of poses: the joint limits of the chain
    x = [-0.05, 0.05]
    y = [-0.05, 0.05]
    z = [0.45, 0.55]
    psi = ["-pi/18", "pi/18"]
    theta = ["-pi/18", "pi/18"]
    phi = ["-pi/18", "pi/18"]

    [[leg]]                          # six of them
    base = [0.4924, 0.0868, 0]
    platform = [0.2598, 0.15, 0]
    limits = [0.35, 0.75]            # leg length limits

Numbers are read exactly by :mod:`lyapkit.parse` (0.1 is 1/10, never eval).
"""

from __future__ import annotations

from dataclasses import dataclass

import sympy as sp

from ..errors import InputError, ModelError
from ..parse import parse_expr
from .chain import PRISMATIC, REVOLUTE, Body, Chain, check_magnitude, validate_link

__all__ = ["PlatformGeometry", "POSE_NAMES", "parse_platform", "platform_chain"]

#: the task coordinates, in the order of the chain's joints q1..q6
POSE_NAMES = ("x", "y", "z", "psi", "theta", "phi")

_TOP = {"name", "description", "type", "gravity", "platform", "workspace", "leg", "source", "notes"}
_PLATFORM = {"mass", "com", "inertia", "tool", "home"}


@dataclass(frozen=True)
class PlatformGeometry:
    """The geometry of a 6-leg platform, exact.

    Attributes
    ----------
    base, top : tuple of sympy.Matrix
        Six 3x1 anchors: b_i in the base frame, p_i in the platform frame.
    leg_limits : tuple of (lo, hi)
        Leg length limits.
    tool : sympy.Matrix
        The tool point in the platform frame.
    home : tuple
        A pose (x, y, z, psi, theta, phi), exact.
    workspace : tuple of (lo, hi)
        The box of poses, per coordinate of :data:`POSE_NAMES`.
    """

    base: tuple
    top: tuple
    leg_limits: tuple
    tool: sp.Matrix
    home: tuple
    workspace: tuple

    @property
    def legs(self) -> int:
        """Number of legs."""
        return len(self.base)

    def to_dict(self) -> dict:
        """Plain values (strings of exact numbers) for JSON."""
        def v(m):
            return [str(e) for e in m]

        return {"legs": [{"base": v(b), "platform": v(p), "limits": [str(lo), str(hi)]}
                         for b, p, (lo, hi) in zip(self.base, self.top, self.leg_limits)],
                "tool": v(self.tool), "home": [str(e) for e in self.home],
                "workspace": {nm: [str(lo), str(hi)] for nm, (lo, hi) in zip(POSE_NAMES, self.workspace)},
                "angles": "z-y-x Euler angles (psi, theta, phi): R = Rz(psi) Ry(theta) Rx(phi)",
                "angle_singularity": "cos(theta) = 0 (theta = +-pi/2)"}


def _rot(axis):
    """4x4 exact rotations that turn the local z axis into the world ``axis`` (and back)."""
    if axis == "x":  # Ry(pi/2)
        R = sp.Matrix([[0, 0, 1], [0, 1, 0], [-1, 0, 0]])
    elif axis == "y":  # Rx(-pi/2)
        R = sp.Matrix([[1, 0, 0], [0, 0, 1], [0, -1, 0]])
    else:
        R = sp.eye(3)
    T = sp.eye(4)
    T[:3, :3] = R
    Ti = sp.eye(4)
    Ti[:3, :3] = R.T
    return T, Ti


def platform_chain(name, geometry, *, mass, com, inertia, gravity, source="", notes=()):
    """The serial chain PPP-RRR whose last body is the platform (see the module docstring)."""
    bodies = []
    axes = (("x", PRISMATIC), ("y", PRISMATIC), ("z", PRISMATIC), ("z", REVOLUTE), ("y", REVOLUTE),
            ("x", REVOLUTE))
    for i, ((axis, kind), nm) in enumerate(zip(axes, POSE_NAMES)):
        before, after = _rot(axis)
        last = i == 5
        bodies.append(Body(
            name="platform" if last else f"pose_{nm}", joint=nm, kind=kind, parent=i - 1,
            before=before, after=after, mass=mass if last else sp.Integer(0),
            com=com if last else sp.zeros(3, 1), inertia=inertia if last else sp.zeros(3, 3),
            limits=tuple(geometry.workspace[i])))
    note = ("parallel platform: task coordinates x = (x, y, z, psi, theta, phi) are q1..q6; massless legs; "
            "M, V_m, G are those of the platform as the last body of a PPP-RRR chain")
    return Chain(name=name, bodies=tuple(bodies), gravity=gravity, params={}, source=source,
                 notes=(note, *notes), platform=geometry)


def _num(x, where):
    if isinstance(x, bool) or not isinstance(x, (int, str)):
        raise InputError(f"{where}: expected a number")
    v = parse_expr(str(x), {}, what=where, matrices=False)
    if v.free_symbols or not v.is_real or not v.is_number:
        raise InputError(f"{where}: expected an exact number")
    check_magnitude(v, where) if v.is_Rational else None
    return v


def _vec(x, where, size=3):
    if not isinstance(x, list) or len(x) != size:
        raise InputError(f"{where}: expected {size} numbers")
    return [_num(v, where) for v in x]


def _rational(v, where):
    if not v.is_Rational:
        raise InputError(f"{where}: expected a rational number (the legs' geometry is exact; "
                         "give decimals such as 0.4924, not expressions such as cos(pi/18))")
    return v


def parse_platform(data, source):
    """A robot file's table (``type = "stewart"``) into its :class:`Chain` (with ``platform`` set)."""
    from .robotfile import file_name, file_notes, inertia_tensor

    unknown = set(data) - _TOP
    if unknown:
        raise InputError(f"{source}: unknown field(s) {', '.join(sorted(unknown))}")
    name = file_name(data, source)
    grav = data.get("gravity", [0, 0, "-9.81"])
    gravity = sp.Matrix([_rational(v, f"{source}: field 'gravity'")
                         for v in _vec(grav, f"{source}: field 'gravity'")])
    plat = data.get("platform")
    if not isinstance(plat, dict):
        raise InputError(f"{source}: no [platform] table (mass, com, inertia, tool, home)")
    bad = set(plat) - _PLATFORM
    if bad:
        raise InputError(f"{source}: platform: unknown field(s) {', '.join(sorted(bad))} (legs are massless: "
                         "this model has no leg masses)" if "leg_mass" in bad else
                         f"{source}: platform: unknown field(s) {', '.join(sorted(bad))}")
    for key in ("mass", "inertia", "home"):
        if key not in plat:
            raise InputError(f"{source}: platform: field '{key}' is required")
    w = f"{source}: platform"
    mass = _rational(_num(plat["mass"], f"{w}: field 'mass'"), f"{w}: field 'mass'")
    if not mass > 0:
        raise InputError(f"{w}: field 'mass': the platform's mass must be positive")
    com = sp.Matrix([_rational(v, f"{w}: field 'com'") for v in _vec(plat.get("com", [0, 0, 0]), f"{w}: field 'com'")])
    inertia = inertia_tensor(plat["inertia"], lambda v: _rational(_num(v, f"{w}: field 'inertia'"),
                                                                   f"{w}: field 'inertia'"), f"{w}: field 'inertia'")
    problems = []
    validate_link(mass, inertia, {}, f"{source}: platform", problems)
    if problems:
        raise ModelError("; ".join(problems))
    tool = sp.Matrix([_rational(v, f"{w}: field 'tool'") for v in _vec(plat.get("tool", [0, 0, 0]), f"{w}: field 'tool'")])
    home = tuple(_vec(plat["home"], f"{w}: field 'home'", 6))
    ws = data.get("workspace")
    if not isinstance(ws, dict):
        raise InputError(f"{source}: no [workspace] table (x, y, z, psi, theta, phi ranges: the box of poses)")
    bad = set(ws) - set(POSE_NAMES)
    if bad:
        raise InputError(f"{source}: workspace: unknown field(s) {', '.join(sorted(bad))} "
                         f"(expected {', '.join(POSE_NAMES)})")
    box = []
    for k, nm in enumerate(POSE_NAMES):
        where = f"{source}: workspace: field '{nm}'"
        if nm not in ws:
            raise InputError(f"{where} is required")
        lo, hi = _vec(ws[nm], where, 2)
        if not lo < hi:
            raise InputError(f"{where}: expected [lower, upper] with lower < upper")
        if nm == "theta" and not (-sp.pi / 2 < lo and hi < sp.pi / 2):
            raise InputError(f"{where}: theta must stay inside (-pi/2, pi/2): the z-y-x angles are singular at "
                             "theta = +-pi/2 (gimbal lock)")
        if k >= 3 and not (-sp.pi <= lo and hi <= sp.pi):
            raise InputError(f"{where}: an angle range must lie in [-pi, pi]")
        if not lo <= home[k] <= hi:
            raise InputError(f"{source}: platform: field 'home': {nm} = {home[k]} is outside the workspace box")
        box.append((lo, hi))
    legs = data.get("leg")
    if not isinstance(legs, list) or len(legs) != 6:
        raise InputError(f"{source}: expected six [[leg]] tables (base, platform, limits), got "
                         f"{len(legs) if isinstance(legs, list) else 0}")
    base, top, limits = [], [], []
    for i, leg in enumerate(legs, start=1):
        where = f"{source}: leg {i}"
        if not isinstance(leg, dict):
            raise InputError(f"{where}: expected a table")
        bad = set(leg) - {"base", "platform", "limits"}
        if bad:
            raise InputError(f"{where}: unknown field(s) {', '.join(sorted(bad))}")
        for key in ("base", "platform", "limits"):
            if key not in leg:
                raise InputError(f"{where}: field '{key}' is required")
        base.append(sp.Matrix([_rational(v, f"{where}: field 'base'") for v in _vec(leg["base"], f"{where}: field 'base'")]))
        top.append(sp.Matrix([_rational(v, f"{where}: field 'platform'")
                              for v in _vec(leg["platform"], f"{where}: field 'platform'")]))
        lo, hi = (_rational(v, f"{where}: field 'limits'") for v in _vec(leg["limits"], f"{where}: field 'limits'", 2))
        if not 0 < lo < hi:
            raise InputError(f"{where}: field 'limits': expected [lower, upper] with 0 < lower < upper")
        limits.append((lo, hi))
    geometry = PlatformGeometry(base=tuple(base), top=tuple(top), leg_limits=tuple(limits), tool=tool,
                                home=home, workspace=tuple(box))
    notes = file_notes(data, source)
    return platform_chain(name, geometry, mass=mass, com=com, inertia=inertia, gravity=gravity, source=source,
                          notes=tuple(notes))
