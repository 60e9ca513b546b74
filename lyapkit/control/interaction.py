"""What the interaction controllers share: the contact equilibrium, the steady force, their conditions.

A task-space loop in contact with the spring F_e = K_e (x - x_e) (+ B_e xdot)
under a set-point law with stiffness K_p toward x_d settles, if it settles,
where the two springs balance (the notes' (2.17)):

    x̄ = (K_p + K_e)^-1 (K_p x_d + K_e x_e),
    F̄_e = K_e (x̄ - x_e) = K_e (K_p + K_e)^-1 K_p (x_d - x_e)   (exact),
    F̄_e ≈ K_p (x_d - x_e)   with error  K_p (K_p + K_e)^-1 K_p (x_d - x_e)   (K_e >> K_p).

:func:`equilibrium_derivation` checks these (and the completed square that
makes the notes' Lyapunov candidate zero at x̄) exactly, in generic
symmetric instances m = 1, 2 and on the loop's own numbers.
:func:`spring_conditions` decides K_p + K_e > 0 for every stiffness of an
interval: K_e is affine in the interval's symbols and the positive-definite
matrices are a convex cone, so the vertices of the box decide it exactly.
"""

from __future__ import annotations

import sympy as sp

from ..derivation.algebraic import check_algebraic, generic_task_instances
from ..derivation.steps import Derivation, Step
from ..derivation.symbols import B_e, K_e, T, V, m as m_sym, task_gain, x, x_d, x_e
from ..verdict import FAILS, HOLDS, INCONCLUSIVE, CheckResult

__all__ = ["xbar", "equilibrium_derivation", "spring_conditions", "loop_values", "steady_state",
           "stiffness_sum"]

Kp_t = task_gain("K_p")
#: the contact equilibrium as a symbol (its value is the definition below)
xbar = V("xbar", m_sym)
S_sum = Kp_t + K_e


def _xbar_value(Kp=Kp_t):
    return (Kp + K_e).I * (Kp * x_d + K_e * x_e)


def loop_values(loop, Kp_name="K_p"):
    """The loop's K_p, K_e, B_e, x_d, x_e as explicit matrices (numbers, or symbols where not given)."""
    vals = loop.task_values()
    m = loop.task.m
    resize = {}
    for S_, name in ((Kp_t, Kp_name), (K_e, "K_e"), (B_e, "B_e"), (x_d, "x_d"), (x_e, "x_e")):
        M = loop.gains[name].matrix if name == Kp_name else vals[name]
        resize[sp.MatrixSymbol(S_.name, *(sp.sympify(d).subs(m_sym, m) for d in S_.shape))] = M  # safe: dims
        resize[S_] = M
    return resize


def stiffness_sum(loop, Kp_name="K_p"):
    """K_p + K_e of the loop (explicit; interval symbols stay)."""
    return loop.gains[Kp_name].matrix + loop.task_values()["K_e"]


def equilibrium_derivation(loop, Kp_name="K_p", title="Equilibrium in contact and the steady force"):
    """The checked derivation of x̄, the completed square of V and the steady contact force."""
    Kp = Kp_t
    xb = _xbar_value(Kp)
    S = Kp + K_e
    c = (x_d.T * Kp * x_d + x_e.T * K_e * x_e - xb.T * S * xb) / 2
    springs = (x - x_d).T * Kp * (x - x_d) / 2 + (x - x_e).T * K_e * (x - x_e) / 2
    steps = (
        Step(S * xb - Kp * x_d - K_e * x_e, "the equilibrium x̄ balances the springs: K_p (x̄ - x_d) + K_e (x̄ - x_e) "
             "= 0, so x̄ = (K_p + K_e)^-1 (K_p x_d + K_e x_e) (the notes' (2.17))", kind="given", lhs="0"),
        Step(sp.ZeroMatrix(m_sym, 1), "x̄ solves it (K_p + K_e invertible)", lhs="0"),
        Step(springs, "the potential of the two springs in V (the notes' candidate)", kind="given", lhs="W"),
        Step((x - xb).T * S * (x - xb) / 2 + c, "completed square about x̄: W = 1/2 (x - x̄)^T (K_p + K_e) (x - x̄) "
             "+ c, c constant, so V - c is zero exactly at (x̄, qdot = 0)", lhs="W"),
        Step(K_e * (xb - x_e), "steady contact force F̄_e = K_e (x̄ - x_e)", kind="given", lhs="F̄_e"),
        Step(K_e * S.I * Kp * (x_d - x_e), "exactly (the notes' (2.10) in N dimensions)", lhs="F̄_e"),
        Step(Kp * (x_d - x_e), "approximation for K_e >> K_p (the notes' (Q.18)): not an identity; its exact error "
             "is F̄_e - K_p (x_d - x_e) = -K_p (K_p + K_e)^-1 K_p (x_d - x_e)", kind="approx",
             error=-Kp * S.I * Kp * (x_d - x_e), lhs="F̄_e"),
    )
    d = Derivation(title, steps)
    generic = generic_task_instances({Kp: "sym", K_e: "sym", x_d: "vec", x_e: "vec", x: "vec"})
    own = loop_values(loop, Kp_name)
    mm = loop.task.m
    own[x] = sp.Matrix(mm, 1, lambda i, _: sp.Symbol(f"x{i + 1}", real=True))
    own[sp.MatrixSymbol("x", mm, 1)] = own[x]
    own[m_sym] = sp.Integer(mm)
    instances = generic + [(f"{loop.robot.name}'s gains and environment", own)]
    return check_algebraic(d, instances)


def steady_state(loop, Kp_name="K_p"):
    """Exact x̄ and F̄_e (and the approximation's error) at every vertex of the stiffness box."""
    vals = loop.task_values()
    Kp = loop.gains[Kp_name].matrix
    out = []
    for v in _vertices(loop):
        Ke = vals["K_e"].xreplace(v)
        S = Kp + Ke
        if S.det() == 0:
            out.append({"at": _vertex_text(v), "singular": True})
            continue
        xb = S.LUsolve(Kp * vals["x_d"] + Ke * vals["x_e"])
        F = Ke * (xb - vals["x_e"])
        approx = Kp * (vals["x_d"] - vals["x_e"])
        out.append({"at": _vertex_text(v), "xbar": xb, "F": F, "approx": approx, "error": approx - F})
    return out


def _vertices(loop):
    env = loop.environment
    return env.vertices() if env is not None else [{}]


def _vertex_text(v):
    return ", ".join(f"{k} = {val}" for k, val in v.items()) or "the given environment"


def _pd_at_vertices(name, M, vertices):
    """M(k) > 0 for every k of the box, from its vertices (M affine in k): exact LDL^T at each."""
    from ..exact import ldl

    if M.free_symbols - {s for v in vertices for s in v}:
        return None
    for v in vertices:
        Mv = M.xreplace(v)
        res = ldl(Mv)
        if not res.positive_definite:
            k = res.failing_index
            return CheckResult(name, FAILS, f"at {_vertex_text(v)}: LDL^T pivot {k + 1} = {res.pivots[k]} <= 0",
                               "exact LDL^T at the vertices of the stiffness box",
                               counterexample={"environment": {str(s): str(val) for s, val in v.items()},
                                               "z": [str(w) for w in res.witness],
                                               "meaning": f"z^T ({name.split(' (')[0]}) z <= 0 at this stiffness"})
    where = (f"at all {len(vertices)} vertices of the stiffness box (affine in the stiffness, convex cone: every "
             "value in between)") if vertices != [{}] else "exact"
    return CheckResult(name, HOLDS, f"exact LDL^T {where}", "exact LDL^T")


def spring_conditions(t, Kp_name="K_p", Kv_name="K_v"):
    """K_p + K_e > 0 over the stiffness box, K_v + B_e >= 0, and K_p > 0 for a unilateral contact."""
    loop = t.loop
    vals = loop.task_values()
    vertices = _vertices(loop)
    Kp = loop.gains[Kp_name].matrix
    out = []
    name = "K_p + K_e > 0 (V - c positive definite about x̄; x̄ unique)"
    S = t.valued(Kp + vals["K_e"])
    decided = _pd_at_vertices(name, S, vertices) if not loop.symbolic_gains() else None
    if decided is None:
        kp = t.gain_condition("K_p", Kp)
        env = "the given environment" if loop.environment is not None else "K_e >= 0 (a spring, assumed)"
        decided = CheckResult(name, kp.verdict, f"K_p > 0 ({kp.detail}) and {env}: their sum is positive definite"
                              if kp.verdict == HOLDS else f"K_p > 0 is not established: {kp.detail}", kp.method,
                              counterexample=kp.counterexample)
    out.append(decided)
    Kv = loop.gains[Kv_name].matrix
    name = "K_v + B_e >= 0 (Vdot <= 0)"
    if loop.symbolic_gains():
        kv = t.gain_condition("K_v", Kv)
        out.append(CheckResult(name, kv.verdict, f"K_v > 0 ({kv.detail}) and B_e >= 0 (environment damping)",
                               kv.method, counterexample=kv.counterexample))
    else:
        out.append(_psd_at_vertices(name, Kv + vals["B_e"], vertices))
    env = loop.environment
    if env is not None and env.unilateral:
        out.append(t.gain_condition("K_p (free motion after contact loss: the wall is unilateral)", Kp))
    return out


def _psd_at_vertices(name, M, vertices):
    from ..exact import ldl_psd

    for v in vertices:
        Mv = M.xreplace(v)
        if Mv.free_symbols:
            return CheckResult(name, INCONCLUSIVE, f"symbols {sorted(map(str, Mv.free_symbols))} left", "not decided")
        res = ldl_psd(Mv)
        if not res.psd:
            return CheckResult(name, FAILS, f"not positive semidefinite at {_vertex_text(v)}", "exact LDL^T",
                               counterexample={"environment": {str(s): str(val) for s, val in v.items()},
                                               "z": [str(w) for w in res.witness]})
    return CheckResult(name, HOLDS, "exact LDL^T (positive semidefinite)" + (
        f" at all {len(vertices)} vertices of the damping box" if vertices != [{}] else ""), "exact LDL^T")
