"""The contact environment of interaction control, exact.

The force-control notes (seeds/001, eq. 2.1) model contact as a linear
spring, f_e = k_e (x - x_e), and in N task coordinates (eq. 2.12)

    F_e = K_e (x - x_e) + B_e xdot,

where F_e is the force the robot exerts ON the environment (the
environment pushes back with -F_e). The robot's plant is then

    D(q) qdd + C(q, qd) qd + B qd + g(q) + J(q)^T F_e = u.

Two environments are offered (``--environment``):

* ``wall:normal=n,offset=d,k=k[,b=b]``: the plane n . x = d. The normal
  points OUT of the surface into free space; the robot penetrates when
  n . x < d. With n_hat = n / |n| and the depth pen = (d - n . x) / |n|,
  K = k n n^T / (n^T n), B = b n n^T / (n^T n), x_e = d n / (n^T n) (the
  point of the plane nearest the origin), so that while penetrating

      K (x - x_e) + B xdot = -n_hat (k pen - b n_hat . xdot).

  A wall can push but not pull: the force is
  F_e = -n_hat max(0, k pen - b n_hat . xdot) while penetrating and 0 in
  free space, i.e. the linear law exactly while it pushes, and 0 when a
  fast retreat would make the damper pull (the contact opens).
* ``spring:K=...,x=...[,B=...]``: the bilateral N-DOF spring of eq. 2.12,
  K = K^T >= 0 (checked by exact LDL^T), always in contact.

The wall's k and b, and the diagonal entries of a spring's ``K=diag(...)``
and ``B=diag(...)``, may be intervals ``lo..hi``: the matrices then hold
positive symbols (k_e, b_e, k_e1, ...), and :attr:`Environment.intervals`
their exact ranges. Every number is read exactly by :mod:`lyapkit.parse`
(never eval or sympify).
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass, field
from functools import cached_property

import numpy as np
import sympy as sp

from ..errors import InputError
from ..parse import exact_value, spec_items, split_top

__all__ = ["Environment", "parse_environment"]


def _err(detail):
    return InputError(field=("environment", None), detail=detail)


def _coords_text(m, coords):
    return f"the task has coordinates {', '.join(coords)}" if coords else f"the task has {m} coordinates"


@dataclass(frozen=True, eq=False)
class Environment:
    """A contact environment in task space: F_e = K (x - x_e) + B xdot.

    Built by :func:`parse_environment`; see the module docstring for the
    sign convention and the unilateral law of a wall.

    Attributes
    ----------
    kind : str
        ``"wall"`` or ``"spring"``.
    text : str
        The spec as given.
    K, B : sympy.Matrix
        m x m stiffness and damping, exact (may hold interval symbols).
    x_e : sympy.Matrix
        m x 1 rest point.
    unilateral : bool
        True for a wall (contact only while penetrating).
    normal : sympy.Matrix or None
        Wall: the normal as given, pointing into free space.
    offset : sympy.Rational or None
        Wall: the surface is normal . x = offset.
    intervals : dict
        Interval symbol -> (lo, hi), exact.

    Examples
    --------
    >>> env = parse_environment("wall:normal=0,1,offset=0.4,k=1e4", 2)
    >>> env.K, env.x_e.T
    (Matrix([
    [0,     0],
    [0, 10000]]), Matrix([[0, 2/5]]))
    >>> env.force([0.0, 0.39], [0.0, 0.0]).round(9)  # 1 cm deep: the robot pushes along -n
    array([   0., -100.])
    >>> env.force([0.0, 0.41], [0.0, 0.0])  # free space
    array([0., 0.])
    """

    kind: str
    text: str
    K: sp.Matrix
    x_e: sp.Matrix
    B: sp.Matrix
    unilateral: bool
    normal: sp.Matrix | None = None
    offset: sp.Rational | None = None
    intervals: dict = field(default_factory=dict)

    @property
    def m(self) -> int:
        """Number of task coordinates."""
        return self.K.shape[0]

    def at(self, values) -> "Environment":
        """The same environment with interval symbols replaced by numbers.

        Parameters
        ----------
        values : dict
            Symbol (or its name) -> a number inside its interval.

        Examples
        --------
        >>> env = parse_environment("wall:normal=1,offset=0,k=1..2", 1)
        >>> env.at({"k_e": 2}).K, env.at({"k_e": 2}).intervals
        (Matrix([[2]]), {})
        """
        by_name = {str(s): s for s in self.intervals}
        subs = {}
        for key, val in values.items():
            sym = by_name.get(str(key))
            if sym is None:
                raise _err(f"no interval named {key} (intervals: {', '.join(by_name) or 'none'})")
            v = _number(val, str(sym)) if isinstance(val, str) else exact_value(val, ("environment", None))
            if not getattr(v, "is_Rational", False):
                raise _err(f"{sym}: expected an exact number, got {val!r}")
            lo, hi = self.intervals[sym]
            if not lo <= v <= hi:
                raise _err(f"{sym} = {v} lies outside its interval {lo}..{hi}")
            subs[sym] = v
        rest = {s: r for s, r in self.intervals.items() if s not in subs}
        return Environment(self.kind, self.text, self.K.subs(subs), self.x_e, self.B.subs(subs), self.unilateral,
                           self.normal, self.offset, rest)

    def vertices(self) -> list:
        """Every corner {symbol: lo or hi} of the interval box ([{}] for none).

        Examples
        --------
        >>> parse_environment("wall:normal=1,offset=0,k=1..2,b=0..3", 1).vertices()
        [{b_e: 0, k_e: 1}, {b_e: 0, k_e: 2}, {b_e: 3, k_e: 1}, {b_e: 3, k_e: 2}]
        """
        syms = sorted(self.intervals, key=str)
        return [dict(zip(syms, corner)) for corner in itertools.product(*(self.intervals[s] for s in syms))]

    def nominal(self) -> dict:
        """{symbol: hi}: the stiffest (and most damped) corner, the usual worst case for a stiff contact."""
        return {s: hi for s, (lo, hi) in self.intervals.items()}

    @cached_property
    def _arrays(self):
        """Float K, B, x_e, n_hat at the nominal corner (computed once: force() is called in simulations)."""
        sub = self.nominal()
        n_hat = None if self.normal is None else np.array(self.normal, dtype=float)[:, 0]
        return (np.array(self.K.subs(sub), dtype=float), np.array(self.B.subs(sub), dtype=float),
                np.array(self.x_e, dtype=float)[:, 0], None if n_hat is None else n_hat / np.linalg.norm(n_hat))

    def in_contact(self, x) -> bool:
        """Whether the task point x touches the environment (wall: n . x < offset)."""
        if not self.unilateral:
            return True
        n, offset = self._plane
        return float(n @ np.asarray(x, dtype=float)) < offset

    @cached_property
    def _plane(self):
        return np.array(self.normal, dtype=float)[:, 0], float(self.offset)

    def force(self, x, xdot, values=None) -> np.ndarray:
        """Force F_e of the robot ON the environment at a task state (floats).

        Parameters
        ----------
        x, xdot : sequence of float
            Task position and velocity (m values each).
        values : dict, optional
            Numbers for some interval symbols (see :meth:`at`); the rest at :meth:`nominal`.

        Returns
        -------
        numpy.ndarray
            Spring: K (x - x_e) + B xdot. Wall: 0 when not penetrating, else
            -n_hat max(0, k pen - b n_hat . xdot), which equals
            K (x - x_e) + B xdot whenever that pushes.
        """
        env = self if values is None else self.at(values)
        K, B, xe, n_hat = env._arrays
        x, xdot = np.asarray(x, dtype=float), np.asarray(xdot, dtype=float)
        linear = K @ (x - xe) + B @ xdot
        if not self.unilateral:
            return linear
        if not self.in_contact(x):
            return np.zeros(self.m)
        push = -float(n_hat @ linear)  # = k pen - b n_hat . xdot
        return -n_hat * max(0.0, push) + 0.0  # + 0.0: no negative zeros

    def describe(self) -> str:
        """One line for reports.

        Examples
        --------
        >>> parse_environment("wall:normal=0,1,offset=0.4,k=5e3..2e4", 2).describe()
        'wall n . x = 2/5 with n = (0, 1) (free space n . x > 2/5), k = k_e in [5000, 20000], b = 0'
        """
        def num(v):
            r = self.intervals.get(v)
            return f"{v} in [{r[0]}, {r[1]}]" if r else str(v)

        if self.kind == "wall":  # K = k n n^T / (n^T n) has trace k; B likewise
            return (f"wall n . x = {self.offset} with n = ({', '.join(map(str, self.normal))}) (free space "
                    f"n . x > {self.offset}), k = {num(sp.expand(self.K.trace()))}, "
                    f"b = {num(sp.expand(self.B.trace()))}")
        parts = [f"K = {_mat_text(self.K, num)}", f"x_e = ({', '.join(map(str, self.x_e))})"]
        if any(e != 0 for e in self.B):
            parts.append(f"B = {_mat_text(self.B, num)}")
        return "spring (bilateral) " + ", ".join(parts)

    def to_dict(self) -> dict:
        """JSON-ready record (exact numbers as text)."""
        return {"kind": self.kind, "text": self.text, "K": [[str(e) for e in r] for r in self.K.tolist()],
                "x_e": [str(e) for e in self.x_e], "B": [[str(e) for e in r] for r in self.B.tolist()],
                "unilateral": self.unilateral,
                "intervals": {str(s): [str(lo), str(hi)] for s, (lo, hi) in self.intervals.items()}}


def _mat_text(M, num):
    if M.is_diagonal():
        return f"diag({', '.join(num(e) for e in M.diagonal())})"
    return "[" + ", ".join("[" + ", ".join(map(str, r)) + "]" for r in M.tolist()) + "]"


# -- parsing -------------------------------------------------------------------
_WALL_KEYS = ("normal", "offset", "k", "b")
_SPRING_KEYS = ("K", "x", "B")


def _number(text, what):
    """One exact rational from text (safe parser, range-checked)."""
    from ..parse import parse_number

    try:
        v = parse_number(text, what=what)
    except InputError as exc:
        raise _err(str(exc)) from None
    if not v.is_Rational:
        raise _err(f"{what}: expected a rational number, got {v}")
    return v


def _vector(text, what, m, coords):
    """m exact rationals from comma-separated text."""
    from ..parse import parse_vector

    try:
        v = parse_vector(text, what=what)
    except InputError as exc:
        raise _err(str(exc)) from None
    if len(v) != m:
        raise _err(f"{what} needs {m} entries ({_coords_text(m, coords)}), got {len(v)}")
    bad = [e for e in v if not e.is_Rational]
    if bad:
        raise _err(f"{what}: entries must be rational numbers, got {bad[0]}")
    return v


def _interval(text, what):
    """``lo..hi`` -> (lo, hi), exact, lo < hi."""
    lo_t, _, hi_t = text.partition("..")
    if not lo_t.strip() or not hi_t.strip():
        raise _err(f"{what}: interval '{text}' needs both ends (lo..hi)")
    lo, hi = _number(lo_t, what), _number(hi_t, what)
    if lo >= hi:
        detail = "lower end above upper end" if lo > hi else "empty (equal ends: give the number itself)"
        raise _err(f"interval {text.strip()}: {detail}")
    return lo, hi


def _scalar(text, what, name, positive, intervals):
    """A number or an interval (a new symbol); positive: > 0, else >= 0."""
    word = "positive" if positive else "nonnegative"
    if ".." in text:
        lo, hi = _interval(text, what)
        if lo < 0 or (positive and lo == 0):
            raise _err(f"{what} must be {word}, got the interval {text.strip()}")
        sym = sp.Symbol(name, positive=True) if lo > 0 else sp.Symbol(name, nonnegative=True)
        intervals[sym] = (lo, hi)
        return sym
    v = _number(text, what)
    if v < 0 or (positive and v == 0):
        raise _err(f"{what} must be {word}, got {v}")
    return v


def _matrix(text, what, m, coords, base, intervals):
    """A spring's K or B: scalar, diag(...) (entries may be intervals) or a full matrix; exact, m x m."""
    from ..parse import parse_matrix

    t = text.strip()
    if ".." in t:
        if not (t.startswith("diag(") and t.endswith(")")):
            raise _err(f"{what}: an interval lo..hi is allowed only as a diagonal entry of diag(...)")
        entries = split_top(t[5:-1])
        if len(entries) != m:
            raise _err(f"{what}: diag needs {m} entries ({_coords_text(m, coords)}), got {len(entries)}")
        diag = [_scalar(e, f"{what} entry {i + 1}", f"{base}{i + 1}", False, intervals)
                for i, e in enumerate(entries)]
        return sp.diag(*diag)
    try:
        v = parse_matrix(t, what=what)
    except InputError as exc:
        raise _err(str(exc)) from None
    if not isinstance(v, sp.MatrixBase):
        v = v * sp.eye(m)
    M = sp.Matrix(v)
    if M.shape != (m, m):
        raise _err(f"{what} must be {m}x{m} ({_coords_text(m, coords)}), got {M.shape[0]}x{M.shape[1]}")
    bad = [e for e in M if not e.is_Rational]
    if bad:
        raise _err(f"{what}: entries must be rational numbers, got {bad[0]}")
    if M != M.T:
        i, j = next((i, j) for i in range(m) for j in range(m) if M[i, j] != M[j, i])
        raise _err(f"{what} is not symmetric: entry ({i + 1},{j + 1}) is {M[i, j]}, entry ({j + 1},{i + 1}) "
                   f"is {M[j, i]}")
    from ..exact import ldl_psd

    res = ldl_psd(M)
    if not res.psd:
        k = res.failing_index
        raise _err(f"{what} is not positive semidefinite (LDL^T pivot {k + 1} = {res.pivots[k]})")
    return M


def _items(kind, rest, allowed):
    """``a=1,2,b=3`` -> {"a": "1,2", "b": "3"} (an item without '=' continues the value before it)."""
    items = spec_items(rest, kind, error=_err)
    for key in items:
        if key not in allowed:
            raise _err(f"{kind}: unknown item '{key}' (expected {', '.join(allowed)})")
    for key, val in items.items():
        if not val:
            raise _err(f"{kind}: {key} has no value")
    return items


def _wall(text, rest, m, coords):
    items = _items("wall", rest, _WALL_KEYS)
    missing = [k for k in ("normal", "offset", "k") if k not in items]
    if missing:
        raise _err(f"wall: give {', '.join(k + '=...' for k in missing)} "
                   "(wall:normal=...,offset=...,k=...[,b=...])")
    n = _vector(items["normal"], "wall: normal", m, coords)
    if all(v == 0 for v in n):
        raise _err("wall: normal must be nonzero")
    intervals = {}
    offset = _number(items["offset"], "wall: offset")
    k = _scalar(items["k"], "wall: k", "k_e", True, intervals)
    b = _scalar(items["b"], "wall: b", "b_e", False, intervals) if "b" in items else sp.Integer(0)
    nv = sp.Matrix(n)
    nn = (nv.T * nv)[0]
    P = nv * nv.T / nn
    return Environment("wall", text, k * P, offset * nv / nn, b * P, True, nv, offset, intervals)


def _spring(text, rest, m, coords):
    items = _items("spring", rest, _SPRING_KEYS)
    missing = [k for k in ("K", "x") if k not in items]
    if missing:
        raise _err(f"spring: give {', '.join(k + '=...' for k in missing)} (spring:K=...,x=...[,B=...])")
    intervals = {}
    K = _matrix(items["K"], "spring: K", m, coords, "k_e", intervals)
    B = _matrix(items["B"], "spring: B", m, coords, "b_e", intervals) if "B" in items else sp.zeros(m, m)
    x = _vector(items["x"], "spring: x", m, coords)
    return Environment("spring", text, K, sp.Matrix(x), B, False, None, None, intervals)


def parse_environment(text, m, coords=None) -> Environment:
    """Parse an ``--environment`` spec for a task with m coordinates.

    Parameters
    ----------
    text : str
        ``wall:normal=0,1,offset=0.4,k=1e4[,b=50]`` or
        ``spring:K=diag(1e4,2e4),x=0.5,0.4[,B=diag(...)]``; k, b and the
        diagonal entries of diag(...) may be intervals ``lo..hi``.
    m : int
        Number of task coordinates.
    coords : sequence of str, optional
        Their names, used in messages.

    Returns
    -------
    Environment

    Raises
    ------
    InputError
        ``field=("environment", None)``, one line naming the item.

    Examples
    --------
    >>> env = parse_environment("spring:K=diag(1e4, 5e3..2e4),x=0.5,0.4", 2)
    >>> env.K, env.intervals
    (Matrix([
    [10000,    0],
    [    0, k_e2]]), {k_e2: (5000, 20000)})
    >>> parse_environment("floor:k=1", 2)
    Traceback (most recent call last):
    ...
    lyapkit.errors.InputError: environment: unknown environment 'floor' (use wall:... or spring:...)
    """
    if not isinstance(text, str):
        raise _err(f"expected text such as wall:normal=0,1,offset=0.4,k=1e4, got {type(text).__name__}")
    kind, sep, rest = text.strip().partition(":")
    kind = kind.strip()
    if kind not in ("wall", "spring"):
        raise _err(f"unknown environment '{kind}' (use wall:... or spring:...)")
    if not sep or not rest.strip():
        raise _err(f"{kind}: no items given (e.g. " + ("wall:normal=0,1,offset=0.4,k=1e4)" if kind == "wall"
                                                        else "spring:K=diag(1e4,2e4),x=0.5,0.4)"))
    coords = tuple(coords) if coords else None
    return (_wall if kind == "wall" else _spring)(text, rest, m, coords)
