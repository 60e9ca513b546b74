"""Boxes of platform poses, exact poses in them, and float sampling of them (for the certified workspace).

A pose x = (x, y, z, psi, theta, phi) is made exact as three rationals and three rational (cos, sin) pairs
on the unit circle (the angle itself need not be rational: cos and sin are what the ring's polynomials
take); whether it lies in a box is decided in ball arithmetic (python-flint ``arb``) against rational
bounds inside the box's exact ends. The float routines only propose poses; they decide nothing.
"""

from __future__ import annotations

import itertools
import math
from fractions import Fraction

import flint
import numpy as np
import sympy as sp

from ..errors import InputError
from ..models.platform import POSE_NAMES
from .enclosure import exact_bound

__all__ = ["pose_box", "inside", "exact_pose", "pose_record", "pose_from_record", "pose_text", "batch_legs",
           "sample_poses"]

_NAMES = POSE_NAMES


# -- the box -----------------------------------------------------------------------------------------

def _exact(v, name):
    from ..parse import exact_value, parse_number

    if isinstance(v, str):
        v = parse_number(v, what=f"box {name}")
    else:
        v = exact_value(v, ("box", name))
    if not isinstance(v, sp.Expr) or not v.is_number or v.free_symbols or not v.is_real or not v.is_finite:
        raise InputError(field=("box", name), detail="expected a finite real number")
    return v


def pose_box(robot, box=None) -> tuple:
    """The box of poses: ``((lo, hi), ...)`` exact, one per coordinate x, y, z, psi, theta, phi.

    ``box`` maps coordinate names (or 0-based indices) to ``(lo, hi)``; the coordinates it leaves out keep
    the robot file's workspace range.
    """
    geo = robot.chain.platform
    if geo is None:
        raise InputError(f"{robot.name} is not a parallel platform: the certified workspace needs a robot file "
                         "with type = \"stewart\"")
    out = [tuple(r) for r in geo.workspace]
    for key, rng in (box or {}).items():
        name = _NAMES[key] if isinstance(key, int) and 0 <= key < 6 else str(key)
        if name not in _NAMES:
            raise InputError(field=("box", name), detail=f"unknown coordinate (expected {', '.join(_NAMES)})")
        if isinstance(rng, (str, bytes)) or not hasattr(rng, "__len__") or len(rng) != 2:
            raise InputError(field=("box", name), detail="expected a range (lower, upper)")
        lo, hi = (_exact(v, name) for v in rng)
        if not lo < hi:
            raise InputError(field=("box", name), detail=f"expected lower < upper, got {lo}..{hi}")
        k = _NAMES.index(name)
        if k >= 3 and not (-sp.pi <= lo and hi <= sp.pi):
            raise InputError(field=("box", name), detail="an angle range must lie in [-pi, pi]")
        if name == "theta" and not (-sp.pi / 2 < lo and hi < sp.pi / 2):
            raise InputError(field=("box", name), detail="theta must stay inside (-pi/2, pi/2): the z-y-x angles "
                             "are singular at theta = +-pi/2 (there M(x) is singular)")
        if max(abs(lo), abs(hi)) > 10**6:
            raise InputError(field=("box", name), detail="a range beyond 1e6 is outside what the bounds handle")
        out[k] = (lo, hi)
    return tuple(out)



# -- exact poses ---------------------------------------------------------------------------------------

def inside(pose, box):
    """Whether an exact pose (3 rationals, 3 (cos, sin) pairs) lies in the box (ball arithmetic)."""
    for k in range(6):
        lo, hi = flint.fmpq(*_frac(exact_bound(box[k][0], above=True))), flint.fmpq(*_frac(exact_bound(box[k][1])))
        if k < 3:
            if not lo <= pose[k] <= hi:
                return False
        else:
            c, s = pose[k]
            if c * c + s * s != 1:
                return False
            ang = flint.arb.atan2(flint.arb(s), flint.arb(c))
            if not (ang >= flint.arb(lo) and ang <= flint.arb(hi)):
                return False
    return True


def _frac(f: Fraction):
    return int(f.numerator), int(f.denominator)


def exact_pose(x, box):
    """An exact pose near the float pose x, pulled 1e-7 of the width inside the box; None if not inside."""
    pose = []
    for k in range(6):
        lo, hi = float(box[k][0]), float(box[k][1])
        w = hi - lo
        v = min(max(float(x[k]), lo + 1e-7 * w), hi - 1e-7 * w)
        if k < 3:
            pose.append(flint.fmpq(*Fraction(v).limit_denominator(10**12).as_integer_ratio()))
        else:
            t = flint.fmpq(*Fraction(math.tan(v / 2)).limit_denominator(10**12).as_integer_ratio())
            pose.append(((1 - t * t) / (1 + t * t), 2 * t / (1 + t * t)))
    return pose if inside(pose, box) else None


def pose_record(pose):
    """JSON form of an exact pose: rational strings; an angle as its exact cos and sin (and its value)."""
    out = {}
    for k, nm in enumerate(_NAMES):
        if k < 3:
            out[nm] = str(pose[k])
        else:
            c, s = pose[k]
            # the angle for reading only, 9 digits (text: the same on every machine's atan2)
            out[nm] = {"cos": str(c), "sin": str(s), "angle": f"{math.atan2(float(s), float(c)):.9g}"}
    return out


def pose_from_record(rec):
    """The exact pose of :func:`pose_record` (ValueError when malformed)."""
    if not isinstance(rec, dict) or set(rec) != set(_NAMES):
        raise ValueError("a pose needs exactly x, y, z, psi, theta, phi")
    pose = []
    for k, nm in enumerate(_NAMES):
        v = rec[nm]
        if k < 3:
            pose.append(flint.fmpq(str(v)))
        else:
            if not isinstance(v, dict):
                raise ValueError(f"{nm}: expected cos and sin")
            pose.append((flint.fmpq(str(v["cos"])), flint.fmpq(str(v["sin"]))))
    return pose


def pose_text(pose):
    return "(" + ", ".join(f"{float(pose[k]):.6g}" if k < 3 else f"{math.atan2(float(pose[k][1]), float(pose[k][0])):.6g}"
                           for k in range(6)) + ")"


# -- float sampling (proposals only, never evidence) ---------------------------------------------------

def batch_legs(pk, X):
    """Leg vectors s (N, 6, 3) and A (N, 6, 6) at the float poses X (N, 6), vectorised."""
    ps, th, ph = X[:, 3], X[:, 4], X[:, 5]
    o, z = np.ones_like(ps), np.zeros_like(ps)
    cz, sz, cy, sy, cx, sx = np.cos(ps), np.sin(ps), np.cos(th), np.sin(th), np.cos(ph), np.sin(ph)

    def m(*rows):
        return np.stack([np.stack(r, axis=-1) for r in rows], axis=-2)

    Rz, Ry, Rx = m((cz, -sz, z), (sz, cz, z), (z, z, o)), m((cy, z, sy), (z, o, z), (-sy, z, cy)), \
        m((o, z, z), (z, cx, -sx), (z, sx, cx))
    dRz, dRy, dRx = m((-sz, -cz, z), (cz, -sz, z), (z, z, z)), m((-sy, z, cy), (z, z, z), (-cy, z, -sy)), \
        m((z, z, z), (z, -sx, -cx), (z, cx, -sx))
    Rm = Rz @ Ry @ Rx
    dR = (dRz @ Ry @ Rx, Rz @ dRy @ Rx, Rz @ Ry @ dRx)
    s = X[:, None, :3] + np.einsum("nij,lj->nli", Rm, pk.top) - pk.base[None]
    A = np.empty((len(X), 6, 6))
    A[:, :, :3] = s
    for k in range(3):
        A[:, :, 3 + k] = np.einsum("nli,nij,lj->nl", s, dR[k], pk.top)
    return s, A


def sample_poses(box, samples, seed=0):
    lo = np.array([float(a) for a, _ in box])
    hi = np.array([float(b) for _, b in box])
    rng = np.random.default_rng(seed)
    verts = np.array(list(itertools.product((0, 1), repeat=6)), float)
    return np.concatenate([lo + verts * (hi - lo), (lo + hi)[None] / 2, rng.uniform(lo, hi, (samples, 6))])
