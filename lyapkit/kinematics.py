"""Task space of a serial robot: forward kinematics and Jacobians, exact.

The task coordinates are chosen world coordinates of a tool point fixed in
one body frame,

    x = f(q),    xdot = J(q) qd,    xddot = J(q) qdd + Jdot(q, qd) qd,

with J = df/dq and Jdot = sum_k dJ/dq_k qd_k. Everything is a polynomial in
the robot's own :class:`~lyapkit.algebra.TrigRing` (the ring D, C and g live
in, with the same parameters kept symbolic), built from the world transforms
of :class:`lyapkit.dynamics.Frames`, so identities such as the one above are
decided exactly (DESIGN.md decisions 1 and 4). The angular-velocity
Jacobian Jw (world frame) is kept for reporting.

Reference: M. W. Spong, S. Hutchinson, M. Vidyasagar, *Robot Modeling and
Control*, 2nd ed., Wiley 2020, sections 4.6 (the geometric Jacobian) and
4.9 (singularities).
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np
import sympy as sp

from .errors import InputError

__all__ = ["TaskSpace", "task_space", "COORDS", "SIGMA_SAMPLES"]

#: The position coordinates a task may use, in this order.
COORDS = ("x", "y", "z")

#: Configurations sampled by :meth:`TaskSpace.singularities` for a non-square J.
SIGMA_SAMPLES = 2000

# determinants with more terms than this are shown unfactored
_FACTOR_TERMS_LIMIT = 200


def _err(kind, detail):
    return InputError(field=(kind, None), detail=detail)


def _det(rows):
    """Laplace expansion of an m x m matrix of ring polynomials (m <= 3)."""
    m = len(rows)
    if m == 1:
        return rows[0][0]
    out = None
    for j in range(m):
        minor = [[r[k] for k in range(m) if k != j] for r in rows[1:]]
        term = rows[0][j] * _det(minor)
        out = term if out is None else (out + term if j % 2 == 0 else out - term)
    return out


def _parse_tool(tool):
    from .parse import check_range, exact_value, parse_vector

    if tool is None:
        return (sp.Integer(0),) * 3
    if isinstance(tool, str):
        try:
            vals = parse_vector(tool, 3, what="tool")
        except InputError as exc:
            raise _err("tool", str(exc).removeprefix("tool: ")) from None
        bad = [v for v in vals if not v.is_Rational]
        if bad:
            raise _err("tool", f"entries must be rational numbers, got {bad[0]}")
    else:
        if hasattr(tool, "tolist"):
            tool = tool.tolist()
        try:
            vals = list(tool)
        except TypeError:
            raise _err("tool", f"expected 3 numbers, got {tool!r}") from None
        if len(vals) != 3:
            raise _err("tool", f"expected 3 numbers (x, y, z in the frame), got {len(vals)}")
        vals = [exact_value(v, ("tool", None)) for v in vals]
        if not all(getattr(v, "is_Rational", False) for v in vals):
            raise _err("tool", f"expected exact or finite real numbers, got {vals}")
    try:
        check_range(sp.Matrix(vals), "tool")
    except InputError as exc:
        raise _err("tool", str(exc).removeprefix("tool: ")) from None
    return tuple(sp.Rational(v) for v in vals)


def _parse_coords(coords):
    if isinstance(coords, str):
        coords = [c.strip() for c in coords.split(",")]
    try:
        coords = [str(c).strip() for c in coords]
    except TypeError:
        raise _err("task", f"expected coordinates such as 'x,y', got {coords!r}") from None
    if not coords or coords == [""]:
        raise _err("task", "no coordinates given (choose from x, y, z)")
    for c in coords:
        if c not in COORDS:
            raise _err("task", f"unknown coordinate '{c}' (choose from x, y, z)")
    dup = sorted({c for c in coords if coords.count(c) > 1})
    if dup:
        raise _err("task", f"coordinate {dup[0]} given twice")
    return tuple(c for c in COORDS if c in coords)


def _depends_on_q(ring, p):
    if p.is_constant():
        return False
    names = ring.ctx.names()
    degs = p.degrees()
    return any(d and names[i][0] in "scp" and names[i][1:].isdigit() for i, d in enumerate(degs))


def _factor_text(ring, f):
    """Where a factor vanishes, as text: sin(q_k) -> q_k = 0 or pi, cos(q_k) -> q_k = +-pi/2."""
    monic = f / f.leading_coefficient()
    gens = ring.ctx.gens()
    for i, g in enumerate(gens):
        if monic == g:
            nm = ring.ctx.names()[i]
            k = nm[1:]
            if nm[0] == "s":
                return f"sin(q{k}) = 0 (q{k} = 0 or pi)"
            if nm[0] == "c":
                return f"cos(q{k}) = 0 (q{k} = -pi/2 or pi/2)"
            if nm[0] == "p":
                return f"q{k} = 0"
    return f"{ring.compact(f)} = 0"


@dataclass(frozen=True, eq=False)
class TaskSpace:
    """Task coordinates x = f(q) of a tool point and their Jacobians, exact.

    Built by :func:`task_space`. Polynomials (``*_poly``) are in the robot's
    ring; the sympy forms are compact (angle sums where shorter).

    Attributes
    ----------
    robot : Manipulator
        The robot.
    frame : str
        Body whose frame carries the tool point.
    tool : tuple of sympy.Rational
        The tool point in that frame.
    coords : tuple of str
        The chosen world coordinates, a subset of ("x", "y", "z") in order.
    x_poly : tuple
        m polynomials: x = f(q).
    J_poly : tuple of tuple
        m x n: J[i][j] = d x_i / d q_j.
    Jdot_poly : tuple of tuple
        m x n: dJ/dt = sum_k dJ/dq_k qd_k.
    Jw_poly : tuple of tuple
        3 x n geometric angular-velocity Jacobian of the frame (world axes).

    Examples
    --------
    >>> import lyapkit as lk
    >>> ts = task_space(lk.load_robot("planar2"))
    >>> ts.coords, ts.x[0]
    (('x', 'y'), l1*cos(q1) + l2*cos(q1 + q2))
    >>> ts.singularities()["where"]
    'sin(q2) = 0 (q2 = 0 or pi)'
    """

    robot: object
    frame: str
    tool: tuple
    coords: tuple
    x_poly: tuple
    J_poly: tuple
    Jdot_poly: tuple
    Jw_poly: tuple

    @property
    def m(self) -> int:
        """Number of task coordinates."""
        return len(self.coords)

    # -- sympy forms ----------------------------------------------------------
    def _matrix(self, rows):
        R = self.robot.ring
        return sp.Matrix([[R.compact(p) for p in row] for row in rows])

    @cached_property
    def Jdot_qd_poly(self) -> tuple:
        """Jdot(q, qd) qd as m polynomials."""
        R, n = self.robot.ring, self.robot.n
        return tuple(R.reduce(sum((row[j] * R.qd_(j) for j in range(n)), R.zero)) for row in self.Jdot_poly)

    @cached_property
    def x(self) -> sp.Matrix:
        """Task coordinates x = f(q), m x 1."""
        return self._matrix([[p] for p in self.x_poly])

    @cached_property
    def J(self) -> sp.Matrix:
        """Task Jacobian J(q) = df/dq, m x n."""
        return self._matrix(self.J_poly)

    @cached_property
    def Jdot_qd(self) -> sp.Matrix:
        """Jdot(q, qd) qd, m x 1."""
        return self._matrix([[p] for p in self.Jdot_qd_poly])

    @cached_property
    def Jw(self) -> sp.Matrix:
        """Angular-velocity Jacobian of the frame in world axes, 3 x n."""
        return self._matrix(self.Jw_poly)

    # -- numbers ----------------------------------------------------------------
    @cached_property
    def _numeric(self):
        """One compiled numpy function (q, qd) -> (x, J, Jdot qd) at the robot's parameter values."""
        R, robot = self.robot.ring, self.robot

        def expr(p):
            return R.to_expr(R.subs_params(p, robot.params))

        exprs = [[expr(p) for p in self.x_poly], [[expr(p) for p in row] for row in self.J_poly],
                 [expr(p) for p in self.Jdot_qd_poly]]
        # safe: the expressions are lyapkit's own polynomials, never user text
        return sp.lambdify((list(R.q), list(R.qd)), exprs, modules="numpy", cse=True)

    def evaluate(self, q, qd=None) -> dict:
        """Float x, J and Jdot qd at a configuration (and velocity).

        Parameters
        ----------
        q : sequence of float
            Joint positions (n values).
        qd : sequence of float, optional
            Joint velocities (default zero).

        Returns
        -------
        dict
            ``{"x": array(m), "J": array(m, n), "Jdot_qd": array(m)}``.

        Examples
        --------
        >>> import lyapkit as lk
        >>> ts = task_space(lk.load_robot("planar2"))
        >>> ts.evaluate([0.0, 0.0])["x"]
        array([2., 0.])
        """
        n = self.robot.n
        q = np.asarray(q, dtype=float).reshape(-1)
        qd = np.zeros(n) if qd is None else np.asarray(qd, dtype=float).reshape(-1)
        if q.size != n or qd.size != n:
            raise InputError(field=("task", None), detail=f"{self.robot.name}: expected {n} values for q and qd")
        x, J, a = self._numeric(list(q), list(qd))
        return {"x": np.array(x, dtype=float), "J": np.array(J, dtype=float).reshape(self.m, n),
                "Jdot_qd": np.array(a, dtype=float)}

    def sigma_min(self, q) -> float:
        """Smallest singular value of J at a configuration."""
        return float(np.linalg.svd(self.evaluate(q)["J"], compute_uv=False).min())

    # -- singularities ----------------------------------------------------------------
    @cached_property
    def det_poly(self):
        """det J as a ring polynomial (square J only; parameters as in the model)."""
        if self.m != self.robot.n:
            return None
        return self.robot.ring.reduce(_det([list(r) for r in self.J_poly]))

    def singularities(self) -> dict:
        """Where the task Jacobian loses rank.

        Returns
        -------
        dict
            Square J: ``{"kind": "det", "det": expr, "where": text}``, with
            det J at the robot's parameter values (factored exactly when it
            has at most 200 terms) and where it vanishes, read off its
            factors. Otherwise ``{"kind": "sigma_min", "min": float,
            "at": [q...], "samples": N}``: the smallest singular value of J
            over N = :data:`SIGMA_SAMPLES` configurations drawn (seed 0)
            uniformly inside the joint limits ([-pi, pi] for a revolute joint
            without limits, [-1, 1] m for a prismatic one).

        Examples
        --------
        >>> import lyapkit as lk
        >>> task_space(lk.load_robot("rp")).singularities()["where"]
        'q2 = 0'
        """
        R, robot = self.robot.ring, self.robot
        if self.det_poly is not None:
            d = R.reduce(R.subs_params(self.det_poly, robot.params))
            return {"kind": "det", **self._det_where(d)}
        lo, hi = [], []
        for b in robot.chain.bodies:
            lim = b.limits or ((-sp.pi, sp.pi) if b.kind == "revolute" else (-1, 1))
            lo.append(float(lim[0]))
            hi.append(float(lim[1]))
        qs = np.random.default_rng(0).uniform(lo, hi, size=(SIGMA_SAMPLES, robot.n))
        sig = [self.sigma_min(q) for q in qs]
        k = int(np.argmin(sig))
        return {"kind": "sigma_min", "min": float(sig[k]), "at": [float(v) for v in qs[k]], "samples": len(qs)}

    def _det_where(self, d):
        R = self.robot.ring
        if d.is_zero():
            return {"det": sp.Integer(0), "where": "everywhere (det J is identically zero)"}
        if not _depends_on_q(R, d):
            return {"det": R.to_expr(d), "where": "nowhere (det J is a nonzero constant)"}
        if len(d) > _FACTOR_TERMS_LIMIT:
            return {"det": R.to_expr(d), "where": f"{R.to_expr(d)} = 0"}
        content, factors = d.factor()
        expr, texts = sp.Rational(int(content.p), int(content.q)), []
        for f, e in factors:
            lc = f.leading_coefficient()
            expr *= sp.Rational(int(lc.p), int(lc.q)) ** e * R.compact(f / lc) ** e
            if _depends_on_q(R, f):
                texts.append(_factor_text(R, f))
        return {"det": expr, "where": " or ".join(texts)}

    def describe(self) -> str:
        """One line: which point and coordinates.

        Examples
        --------
        >>> import lyapkit as lk
        >>> task_space(lk.load_robot("planar2")).describe()
        'tool point (0, 0, 0) of link2, coordinates x, y'
        """
        return f"tool point ({', '.join(map(str, self.tool))}) of {self.frame}, coordinates {', '.join(self.coords)}"


def task_space(robot, coords=None, *, frame=None, tool=None) -> TaskSpace:
    """The task space of a tool point of a robot.

    Parameters
    ----------
    robot : Manipulator
        The robot (:func:`lyapkit.load_robot`).
    coords : str or sequence of str, optional
        World coordinates to use, ``"x,y"`` or ``("x", "y")``; default: those
        of x, y, z that depend on q.
    frame : str, optional
        Name of the body whose frame carries the tool point (default: the
        last body).
    tool : str or sequence of 3 numbers, optional
        The tool point in that frame (default the origin); text such as
        ``"0,0,0.1"`` is read exactly, floats by their shortest repr.

    Returns
    -------
    TaskSpace

    Raises
    ------
    InputError
        ``field=("task", None)`` for an unknown, repeated or constant
        coordinate or none at all, ``("frame", None)`` for an unknown body
        and ``("tool", None)`` for a bad tool point.

    Examples
    --------
    >>> import lyapkit as lk
    >>> task_space(lk.load_robot("one-dof")).coords
    ('z',)
    >>> task_space(lk.load_robot("planar2"), "x,z")
    Traceback (most recent call last):
    ...
    lyapkit.errors.InputError: task: z is constant on planar2 (z = 0 for every q)
    """
    from .dynamics import Frames

    R, chain = robot.ring, robot.chain
    names = [b.name for b in chain.bodies]
    if frame is None:
        idx = len(names) - 1
    elif str(frame) in names:
        idx = names.index(str(frame))
    else:
        raise _err("frame", f"{robot.name} has no body '{frame}' (bodies: {', '.join(names)})")
    if tool is None and chain.platform is not None and idx == len(names) - 1:
        tool = tuple(chain.platform.tool)  # a platform's tool point (the cutter), from its robot file
    tool = _parse_tool(tool)
    frames = Frames(R, chain, robot.substituted or None)
    Rw, pw = frames.world[idx]
    t = [R.const(v) for v in tool]
    point = [R.reduce(Rw[k][0] * t[0] + Rw[k][1] * t[1] + Rw[k][2] * t[2] + pw[k]) for k in range(3)]
    varying = [c for c, p in zip(COORDS, point) if _depends_on_q(R, p)]
    if coords is None:
        if not varying:
            raise _err("task", f"the tool point of {names[idx]} does not move on {robot.name}")
        chosen = tuple(varying)
    else:
        chosen = _parse_coords(coords)
        for c in chosen:
            if c not in varying:
                value = R.to_expr(point[COORDS.index(c)])
                raise _err("task", f"{c} is constant on {robot.name} ({c} = {value} for every q)")
    n = robot.n
    xs = tuple(point[COORDS.index(c)] for c in chosen)
    J = tuple(tuple(R.diff(p, j) for j in range(n)) for p in xs)
    Jdot = tuple(tuple(R.reduce(sum((R.diff(Jij, k) * R.qd_(k) for k in range(n)), R.zero)) for Jij in row)
                 for row in J)
    path = set(frames.path(idx))
    Jw = [[R.zero] * n for _ in range(3)]
    for j in path:
        b = chain.bodies[j]
        if b.kind != "revolute":
            continue
        Rb = frames.before[j][0]  # the joint frame in the parent's frame
        Rp = frames.world[b.parent][0] if b.parent >= 0 else None
        for k in range(3):  # the joint axis: z of the joint frame, in world axes
            Jw[k][j] = Rb[k][2] if Rp is None else R.reduce(sum((Rp[k][a] * Rb[a][2] for a in range(3)), R.zero))
    return TaskSpace(robot=robot, frame=names[idx], tool=tool, coords=chosen, x_poly=xs, J_poly=J,
                     Jdot_poly=Jdot, Jw_poly=tuple(tuple(r) for r in Jw))
