"""sympy -> CasADi SX, so compiled numerics come from the symbols the report shows.

:func:`to_casadi` walks a sympy expression tree once, sharing repeated
subexpressions (memoised by the sympy node), and maps each node to CasADi:
numbers, symbols (through a given mapping), +, *, integer and rational
powers, and a fixed set of functions (sin, cos, tan, exp, log, sqrt, Abs,
tanh, sinh, cosh, asin, acos, atan, atan2). Anything else is a clear error
naming it (DESIGN.md decision 7).

:func:`closed_loop_rhs` builds the closed-loop right-hand side
x' = f(t, x) with x = (q, qd) from a :class:`~lyapkit.control.ClosedLoop`
with numeric gains: the control law is evaluated from the controller's matrix
expression (the same data the derivation checks) with the robot's D, C, B, g,
and the forward dynamics solve D qdd = u - C qd - B qd - g numerically inside
the function (``casadi.solve``), never through a symbolic inverse.
"""

from __future__ import annotations

import sympy as sp

from ..errors import InputError

__all__ = ["to_casadi", "closed_loop_rhs", "sine_trajectory"]

_FUNCS = {
    sp.sin: "sin", sp.cos: "cos", sp.tan: "tan", sp.exp: "exp", sp.log: "log", sp.Abs: "fabs",
    sp.tanh: "tanh", sp.sinh: "sinh", sp.cosh: "cosh", sp.asin: "asin", sp.acos: "acos", sp.atan: "atan",
}


def to_casadi(expr, mapping, _memo=None):
    """A CasADi SX expression for a sympy expression.

    Parameters
    ----------
    expr : sympy.Expr
        The expression (scalar).
    mapping : dict
        sympy Symbol -> CasADi SX (every free symbol must be mapped).

    Examples
    --------
    >>> import casadi as ca
    >>> x = sp.Symbol("x"); X = ca.SX.sym("x")
    >>> f = ca.Function("f", [X], [to_casadi(sp.sin(x) ** 2 + x / 3, {x: X})])
    >>> round(float(f(1.0)), 6)
    1.041407
    """
    import casadi as ca

    memo = {} if _memo is None else _memo
    if expr in memo:
        return memo[expr]
    e = expr
    if e.is_Integer:
        out = ca.SX(int(e))
    elif e.is_Rational:
        out = ca.SX(int(e.p)) / ca.SX(int(e.q))
    elif e.is_Float:
        out = ca.SX(float(e))
    elif e is sp.pi:
        out = ca.SX(float(sp.pi))
    elif e.is_Symbol:
        if e not in mapping:
            raise InputError(f"to_casadi: symbol '{e}' has no value")
        out = mapping[e]
    elif e.is_Add:
        args = [to_casadi(a, mapping, memo) for a in e.args]
        out = args[0]
        for a in args[1:]:
            out = out + a
    elif e.is_Mul:
        args = [to_casadi(a, mapping, memo) for a in e.args]
        out = args[0]
        for a in args[1:]:
            out = out * a
    elif e.is_Pow:
        base = to_casadi(e.base, mapping, memo)
        if e.exp.is_Integer:
            k = int(e.exp)
            out = base**k if k >= 0 else 1 / base ** (-k)
        elif e.exp == sp.Rational(1, 2):
            out = ca.sqrt(base)
        else:
            out = base ** to_casadi(e.exp, mapping, memo)
    elif isinstance(e, sp.atan2):
        out = ca.atan2(to_casadi(e.args[0], mapping, memo), to_casadi(e.args[1], mapping, memo))
    elif type(e) in _FUNCS:
        out = getattr(ca, _FUNCS[type(e)])(to_casadi(e.args[0], mapping, memo))
    else:
        raise InputError(f"to_casadi: function '{type(e).__name__}' is not supported")
    memo[expr] = out
    return out


def sine_trajectory(n, amp=None, freq=None):
    """q_d(t) = amp sin(2 pi freq t) per joint, as sympy expressions in t, with two derivatives."""
    t = sp.Symbol("t", real=True)
    amp = [sp.Rational(1, 2)] * n if amp is None else [sp.Rational(a) for a in amp]
    freq = [sp.Rational(1, 4)] * n if freq is None else [sp.Rational(f) for f in freq]
    qd = [a * sp.sin(2 * sp.pi * f * t) for a, f in zip(amp, freq)]
    return t, sp.Matrix(qd), sp.Matrix([sp.diff(x, t) for x in qd]), sp.Matrix([sp.diff(x, t, 2) for x in qd])


def _law(loop, traj):
    """The control law u as a sympy vector in q, qd, t (evaluated from the controller's matrix expression)."""
    from ..derivation.backends import evaluate
    from ..lyapunov.analysis import _Values

    robot = loop.robot
    t, q_d, qdot_d, qddot_d = traj
    p = robot.params
    mats = {
        "D": robot.D.subs(p).tolist(), "C": robot.C.subs(p).tolist(), "B": robot.B.subs(p).tolist(),
        "g": robot.g.subs(p).tolist(), "q": [[x] for x in robot.q], "qdot": [[x] for x in robot.qd],
        "q_d": q_d.tolist(), "qdot_d": qdot_d.tolist(), "qddot_d": qddot_d.tolist(),
    }
    for name, G in loop.gains.items():
        if not G.numeric:
            raise InputError("simulation needs numeric gains: give --gain for every gain")
        mats[name] = G.matrix.tolist()
    return sp.Matrix(evaluate(loop.controller.law, _Values(robot.n, mats)))


def closed_loop_rhs(loop, traj=None):
    """CasADi Function f(t, x) -> xdot for the closed loop, plus the sympy pieces it came from.

    Returns
    -------
    (f, parts) where ``parts`` holds the sympy ``u``, ``D``, ``h`` (= C qd + B qd + g),
    the time symbol and the trajectory, for checks against sympy.
    """
    import casadi as ca

    robot = loop.robot
    n = robot.n
    traj = traj or sine_trajectory(n)
    t = traj[0]
    u = _law(loop, traj)
    p = robot.params
    D = robot.D.subs(p)
    h = (robot.C * sp.Matrix(robot.qd) + robot.B * sp.Matrix(robot.qd) + robot.g).subs(p)
    T = ca.SX.sym("t")
    X = ca.SX.sym("x", 2 * n)
    mapping = {t: T}
    mapping.update({robot.q[i]: X[i] for i in range(n)})
    mapping.update({robot.qd[i]: X[n + i] for i in range(n)})
    memo = {}
    Dc = ca.SX(n, n)
    for i in range(n):
        for j in range(n):
            Dc[i, j] = to_casadi(D[i, j], mapping, memo)
    rhs = ca.vertcat(*[to_casadi(u[i] - h[i], mapping, memo) for i in range(n)])
    qdd = ca.solve(Dc, rhs)
    f = ca.Function("closed_loop", [T, X], [ca.vertcat(X[n:], qdd)], ["t", "x"], ["xdot"])
    return f, {"u": u, "D": D, "h": h, "t": t, "traj": traj}
