"""Exact homogeneous transforms for robot kinematics.

Every fixed transform in a lyapkit model has exact entries: rationals, and
symbols for symbolic lengths. Angles that are rational multiples of pi/2 get
their exact cosines and sines. Any other numeric angle (a URDF ``rpy`` such
as ``1.5707963``, a DH twist of 0.3 rad) is represented by an exactly
orthogonal *rational* rotation built from a rational quaternion (or the
rational half-angle tangent) that agrees with the float rotation to about
1e-15; that keeps D(q) exactly symmetric, the frames exactly orthonormal and
every structural identity exact, at the price of a rotation that differs
from the given floats by rounding-level amounts.
"""

from __future__ import annotations

import math
from fractions import Fraction

import sympy as sp

from ..errors import ModelError

__all__ = [
    "exact_cos_sin",
    "rot_x",
    "rot_y",
    "rot_z",
    "trans",
    "homogeneous",
    "rotation_from_rpy",
    "rotation_aligning_z",
    "rotation_from_quaternion",
]

# Rational approximations of irrational cosines are kept to this precision.
_DENOMINATOR_LIMIT = 10**12


def _rational(x: float) -> sp.Rational:
    f = Fraction(x).limit_denominator(_DENOMINATOR_LIMIT)
    return sp.Rational(f.numerator, f.denominator)


def exact_cos_sin(angle) -> tuple[sp.Expr, sp.Expr]:
    """Exact cosine and sine of a numeric angle.

    Multiples of pi/2 give exact 0, 1, -1. Any other numeric angle gives the
    rational point ((1 - t^2)/(1 + t^2), 2t/(1 + t^2)) with t a rational
    approximation of tan(angle/2): exactly on the unit circle and within
    about 1e-12 (typically 1e-20) of the true angle.

    Examples
    --------
    >>> exact_cos_sin(sp.pi / 2)
    (0, 1)
    >>> c, s = exact_cos_sin(sp.Rational(3, 10))
    >>> c**2 + s**2
    1
    """
    angle = sp.sympify(angle)  # safe: angle is a sympy number built by lyapkit, never user text
    if angle.free_symbols:
        raise ModelError(f"angle {angle} must be numeric (symbolic twist/offset angles are not supported)")
    ratio = sp.nsimplify(angle / sp.pi) if angle.has(sp.pi) else None
    if ratio is not None and ratio.is_Rational and (2 * ratio).is_Integer:
        k = int(2 * ratio) % 4
        return [(sp.Integer(1), sp.Integer(0)), (sp.Integer(0), sp.Integer(1)),
                (sp.Integer(-1), sp.Integer(0)), (sp.Integer(0), sp.Integer(-1))][k]
    value = float(angle)
    if not math.isfinite(value):
        raise ModelError(f"angle {angle} is not finite")
    k = round(value / (math.pi / 2))
    if value == 0:
        return sp.Integer(1), sp.Integer(0)
    # Reduce to (-pi/4, pi/4] around the nearest multiple of pi/2 so that the
    # half-angle tangent is small and well conditioned.
    rest = value - k * (math.pi / 2)
    t = _rational(math.tan(rest / 2))
    c0 = (1 - t**2) / (1 + t**2)
    s0 = 2 * t / (1 + t**2)
    # rotate the exact point by k quarter turns
    for _ in range(k % 4):
        c0, s0 = -s0, c0
    return c0, s0


def rot_x(c, s) -> sp.Matrix:
    """Rotation about x with the given cosine and sine."""
    return sp.Matrix([[1, 0, 0], [0, c, -s], [0, s, c]])


def rot_y(c, s) -> sp.Matrix:
    """Rotation about y with the given cosine and sine."""
    return sp.Matrix([[c, 0, s], [0, 1, 0], [-s, 0, c]])


def rot_z(c, s) -> sp.Matrix:
    """Rotation about z with the given cosine and sine."""
    return sp.Matrix([[c, -s, 0], [s, c, 0], [0, 0, 1]])


def homogeneous(R: sp.Matrix | None = None, p=None) -> sp.Matrix:
    """4x4 homogeneous transform from a rotation and a translation."""
    T = sp.eye(4)
    if R is not None:
        T[:3, :3] = R
    if p is not None:
        T[:3, 3] = sp.Matrix(p)
    return T


def trans(x=0, y=0, z=0) -> sp.Matrix:
    """Pure translation."""
    return homogeneous(None, [x, y, z])


def rotation_from_quaternion(w, x, y, z) -> sp.Matrix:
    """Exactly orthogonal rotation of a (not necessarily unit) rational quaternion."""
    w, x, y, z = (sp.Rational(v) if not isinstance(v, sp.Basic) else v for v in (w, x, y, z))
    n = w * w + x * x + y * y + z * z
    if n == 0:
        raise ModelError("zero quaternion")
    return sp.Matrix([
        [w * w + x * x - y * y - z * z, 2 * (x * y - w * z), 2 * (x * z + w * y)],
        [2 * (x * y + w * z), w * w - x * x + y * y - z * z, 2 * (y * z - w * x)],
        [2 * (x * z - w * y), 2 * (y * z + w * x), w * w - x * x - y * y + z * z],
    ]) / n



def rotation_from_rpy(roll, pitch, yaw) -> sp.Matrix:
    """Exact rotation R = Rz(yaw) Ry(pitch) Rx(roll) (the URDF convention).

    Each factor uses :func:`exact_cos_sin`, so zero angles stay exactly the
    identity and every factor is exactly orthogonal.
    """
    cr, sr = exact_cos_sin(roll)
    cp, sp_ = exact_cos_sin(pitch)
    cy, sy = exact_cos_sin(yaw)
    return rot_z(cy, sy) * rot_y(cp, sp_) * rot_x(cr, sr)


def rotation_aligning_z(axis) -> sp.Matrix:
    """Exact rotation R with R e_z parallel to ``axis`` (a 3-vector).

    The coordinate axes (and their negatives) give signed permutation
    matrices; any other direction gives the rational-quaternion rotation of
    the shortest arc from e_z to the normalised axis.
    """
    a = [sp.Rational(v) if not isinstance(v, sp.Basic) else v for v in axis]
    if any(v.free_symbols for v in a):
        raise ModelError("joint axis must be numeric")
    norm2 = sum(v * v for v in a)
    if norm2 == 0:
        raise ModelError("joint axis is the zero vector")
    nz = [i for i, v in enumerate(a) if v != 0]
    if len(nz) == 1:
        i = nz[0]
        sgn = 1 if a[i] > 0 else -1
        if i == 2:
            return sp.eye(3) if sgn > 0 else sp.diag(1, -1, -1)
        if i == 0:  # z -> +-x : rotate about y by +-pi/2
            return rot_y(0, sgn)
        return rot_x(0, -sgn)  # z -> +-y : rotate about x by -+pi/2
    fx, fy, fz = (float(v) / math.sqrt(float(norm2)) for v in a)
    # shortest arc from (0,0,1) to (fx,fy,fz): q = (1 + fz, -fy, fx, 0) normalised
    w, x, y, z = 1.0 + fz, -fy, fx, 0.0
    if w < 1e-9:  # axis ~ -z
        w, x, y, z = 0.0, 1.0, 0.0, 0.0
    return rotation_from_quaternion(_rational(w), _rational(x), _rational(y), sp.Integer(0) if z == 0 else _rational(z))
