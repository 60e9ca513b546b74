"""Kinematics of a parallel platform (:mod:`lyapkit.models.platform`): legs, Jacobians, forces.

With the pose x = (p, psi, theta, phi) and R = Rz(psi) Ry(theta) Rx(phi), leg i is the vector
s_i(x) = p + R p_i - b_i and its length l_i = |s_i| (inverse kinematics). Differentiating
l_i^2 = s_i . s_i gives l_i ldot_i = a_i(x) . xdot with a_i = 1/2 d(l_i^2)/dx, so

    ldot = J(x) xdot,   J = diag(1 / l_i) A(x),   A's rows a_i (polynomials in p, cos, sin),

the inverse Jacobian of parallel robots (Merlet, Parallel Robots, 2nd ed., Springer 2006, sec. 3.1
and 4.1). By virtual work, leg forces f (along the legs, pushing positive) give the generalized
forces F = J^T f on the pose coordinates, so f = J^-T F where J is non-singular. The tool point
x_t = p + R t has the Jacobian J_t = dx_t/dx (3 x 6); with the orientation angles appended it is the
6 x 6 J_n of the notes' (2.20), whose transpose maps a tool wrench to F.

Forward kinematics (leg lengths to pose) has no closed form: :meth:`PlatformKinematics.forward` runs
Newton's method x <- x - J(x)^-1 (l(x) - l) from a guess and reports failure plainly.

Exact forms (``*_poly``) live in the model's ring; the float routines evaluate the same geometry in
numpy from the formulas above (a second implementation the tests compare with the polynomials).
"""

from __future__ import annotations

import weakref
from functools import cached_property

import numpy as np
import sympy as sp

from .errors import InputError, ModelError

__all__ = ["PlatformKinematics", "platform_kinematics", "rotation", "FK_TOL"]

#: forward kinematics converges when every leg length matches to this (m)
FK_TOL = 1e-12


def rotation(psi, theta, phi):
    """R = Rz(psi) Ry(theta) Rx(phi) and its three partial derivatives (floats)."""
    cz, sz, cy, sy, cx, sx = np.cos(psi), np.sin(psi), np.cos(theta), np.sin(theta), np.cos(phi), np.sin(phi)
    Rz = np.array([[cz, -sz, 0], [sz, cz, 0], [0, 0, 1.0]])
    Ry = np.array([[cy, 0, sy], [0, 1.0, 0], [-sy, 0, cy]])
    Rx = np.array([[1.0, 0, 0], [0, cx, -sx], [0, sx, cx]])
    dRz = np.array([[-sz, -cz, 0], [cz, -sz, 0], [0, 0, 0.0]])
    dRy = np.array([[-sy, 0, cy], [0, 0.0, 0], [-cy, 0, -sy]])
    dRx = np.array([[0.0, 0, 0], [0, -sx, -cx], [0, cx, -sx]])
    return Rz @ Ry @ Rx, (dRz @ Ry @ Rx, Rz @ dRy @ Rx, Rz @ Ry @ dRx)


class PlatformKinematics:
    """Legs, inverse and forward kinematics, Jacobians and leg forces of a platform model.

    Built by :func:`platform_kinematics` from a :class:`lyapkit.Manipulator` whose chain carries a
    :class:`lyapkit.models.platform.PlatformGeometry`.

    Examples
    --------
    >>> import lyapkit as lk
    >>> pk = platform_kinematics(lk.load_robot("stewart"))
    >>> [round(float(v), 6) for v in pk.lengths([0, 0, 0.5, 0, 0, 0])]
    [0.600174, 0.600174, 0.600136, 0.600142, 0.600142, 0.600136]
    """

    def __init__(self, robot):
        geo = robot.chain.platform
        if geo is None:
            raise InputError(f"{robot.name} is not a parallel platform (give a robot file with type = \"stewart\")")
        self.robot, self.geometry = robot, geo
        self.base = np.array([[float(v) for v in b] for b in geo.base])
        self.top = np.array([[float(v) for v in p] for p in geo.top])
        self.tool = np.array([float(v) for v in geo.tool])
        self.limits = np.array([[float(lo), float(hi)] for lo, hi in geo.leg_limits])

    # -- exact forms -------------------------------------------------------------------------------
    @cached_property
    def _frame(self):
        from .dynamics import Frames

        R = self.robot.ring
        return Frames(R, self.robot.chain, None).world[5]

    def _point(self, local):
        R = self.robot.ring
        Rw, pw = self._frame
        c = [R.const(v) for v in local]
        return [R.reduce(Rw[k][0] * c[0] + Rw[k][1] * c[1] + Rw[k][2] * c[2] + pw[k]) for k in range(3)]

    @cached_property
    def leg_poly(self) -> tuple:
        """The leg vectors s_i(x) = p + R p_i - b_i as ring polynomials (6 x 3)."""
        R = self.robot.ring
        out = []
        for b, p in zip(self.geometry.base, self.geometry.top):
            pt = self._point(list(p))
            out.append(tuple(R.reduce(pt[k] - R.const(b[k])) for k in range(3)))
        return tuple(out)

    @cached_property
    def length2_poly(self) -> tuple:
        """l_i(x)^2 = s_i . s_i (6 polynomials)."""
        R = self.robot.ring
        return tuple(R.reduce(s[0] * s[0] + s[1] * s[1] + s[2] * s[2]) for s in self.leg_poly)

    @cached_property
    def A_poly(self) -> tuple:
        """A(x) with l_i ldot_i = A_i(x) xdot: A_ij = 1/2 d(l_i^2)/dx_j (6 x 6 polynomials)."""
        R = self.robot.ring
        half = R.const(sp.Rational(1, 2))
        return tuple(tuple(R.reduce(half * R.diff(l2, j)) for j in range(6)) for l2 in self.length2_poly)

    def lengths_expr(self) -> sp.Matrix:
        """l(x) = (sqrt(l_i^2)) as a sympy vector in q1..q6 (exact)."""
        R = self.robot.ring
        return sp.Matrix([sp.sqrt(R.to_expr(p)) for p in self.length2_poly])

    # -- floats -------------------------------------------------------------------------------------
    def _pose(self, x):
        x = np.asarray(x, dtype=float).reshape(-1)
        if x.shape != (6,) or not np.all(np.isfinite(x)):
            raise InputError("pose: expected 6 finite numbers x, y, z, psi, theta, phi")
        return x

    def legs(self, x) -> np.ndarray:
        """Leg vectors s_i (6 x 3) at a pose."""
        x = self._pose(x)
        Rm, _ = rotation(*x[3:])
        return x[:3] + self.top @ Rm.T - self.base

    def lengths(self, x) -> np.ndarray:
        """Leg lengths l_i at a pose (inverse kinematics)."""
        return np.linalg.norm(self.legs(x), axis=1)

    def A(self, x) -> np.ndarray:
        """A(x) (6 x 6): row i is s_i^T [I, dR/dpsi p_i, dR/dtheta p_i, dR/dphi p_i]."""
        x = self._pose(x)
        Rm, dR = rotation(*x[3:])
        s = x[:3] + self.top @ Rm.T - self.base
        out = np.empty((6, 6))
        out[:, :3] = s
        for k in range(3):
            out[:, 3 + k] = np.einsum("ij,ij->i", s, self.top @ dR[k].T)
        return out

    def jacobian(self, x) -> np.ndarray:
        """The inverse Jacobian J(x) with ldot = J xdot (6 x 6).

        Raises
        ------
        ModelError
            When a leg has zero length at x (its direction, and so J, is not defined there).
        """
        A = self.A(x)
        lengths = np.linalg.norm(self.legs(x), axis=1)
        if not np.all(lengths > 0):
            i = int(np.flatnonzero(~(lengths > 0))[0])
            raise ModelError(f"{self.robot.name}: leg {i + 1} has zero length at x = "
                             f"{np.round(self._pose(x), 6).tolist()}: J(x) is not defined there")
        return A / lengths[:, None]

    def tool_point(self, x) -> np.ndarray:
        """The tool point x_t = p + R t in the base frame."""
        x = self._pose(x)
        Rm, _ = rotation(*x[3:])
        return x[:3] + Rm @ self.tool

    def tool_jacobian(self, x) -> np.ndarray:
        """J_n = d(x_t, psi, theta, phi)/dx (6 x 6): the tool point's Jacobian with the angles appended."""
        x = self._pose(x)
        _, dR = rotation(*x[3:])
        J = np.eye(6)
        for k in range(3):
            J[:3, 3 + k] = dR[k] @ self.tool
        return J

    def leg_forces(self, x, F) -> np.ndarray:
        """Leg forces f with J(x)^T f = F (F the generalized forces on the pose coordinates)."""
        J = self.jacobian(x)
        F = np.asarray(F, dtype=float).reshape(6)
        if not np.all(np.isfinite(J)) or np.linalg.cond(J) > 1e12:
            raise ModelError(f"{self.robot.name}: J(x) is singular at x = {np.round(self._pose(x), 6).tolist()}: "
                             "the leg forces are not determined")
        return np.linalg.solve(J.T, F)

    def forward(self, lengths, guess=None, *, max_iter=50) -> np.ndarray:
        """The pose with the given leg lengths, by Newton's method from ``guess`` (default: home).

        Raises
        ------
        ModelError
            When the iteration does not converge to |l(x) - lengths| < FK_TOL, or meets a singular J.
        """
        target = np.asarray(lengths, dtype=float).reshape(-1)
        if target.shape != (6,) or not np.all(np.isfinite(target)) or np.any(target <= 0):
            raise InputError("leg lengths: expected 6 positive numbers")
        x = self._pose([float(v) for v in self.geometry.home] if guess is None else guess).copy()
        for _ in range(max_iter):
            r = self.lengths(x) - target
            if np.max(np.abs(r)) < FK_TOL:
                return x
            try:
                J = self.jacobian(x)
            except ModelError:  # a leg of zero length: no Newton step from here
                break
            if not np.all(np.isfinite(J)) or np.linalg.cond(J) > 1e12:
                break
            x = x - np.linalg.solve(J, r)
            if not np.all(np.isfinite(x)) or abs(x[4]) >= np.pi / 2:
                break
        raise ModelError(f"{self.robot.name}: forward kinematics did not converge from the guess "
                         f"{np.round(self._pose(guess) if guess is not None else self.home, 6).tolist()} "
                         f"to the leg lengths {np.round(target, 6).tolist()} (residual "
                         f"{np.max(np.abs(self.lengths(x) - target)) if np.all(np.isfinite(x)) else float('inf'):.3g} m "
                         f"after {max_iter} Newton steps): give a guess nearer the pose, or check that the lengths "
                         "are reachable")

    @property
    def home(self) -> np.ndarray:
        """The home pose of the geometry (floats)."""
        return np.array([float(v) for v in self.geometry.home])


def platform_kinematics(robot) -> PlatformKinematics:
    """The :class:`PlatformKinematics` of a platform model (built once per model)."""
    got = _KINEMATICS.get(robot)
    if got is None:
        got = _KINEMATICS[robot] = PlatformKinematics(robot)
    return got


_KINEMATICS = weakref.WeakKeyDictionary()
