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

from dataclasses import replace

import sympy as sp

from ..derivation.algebraic import check_algebraic, explicit, generic_task_instances
from ..derivation.steps import Derivation, Step
from ..derivation.symbols import B_e, K_e, V, m as m_sym, task_gain, x, x_d, x_e
from ..errors import InputError
from ..verdict import FAILS, HOLDS, INCONCLUSIVE, CheckResult

__all__ = ["xbar", "spring_energy", "equilibrium_derivation", "equilibrium_instances", "spring_conditions", "loop_values", "steady_state", "potential_poly",
           "equilibrium_claims", "steady_state_claims", "box_vertices", "definite_at_vertices", "spring_sum_condition",
           "rests_on_spring_balance"]

Kp_t = task_gain("K_p")
#: the contact equilibrium as a symbol (its value is the definition below)
xbar = V("xbar", m_sym)


def spring_energy(compensate_C=False, Kp_name="K_p", Kv_name="K_v"):
    """V of the notes' (2.14) and its derivative along a task-space PD loop in contact, step by step.

    V = 1/2 qdot^T D qdot + 1/2 (x - x_d)^T K_p (x - x_d) + 1/2 (x - x_e)^T K_e (x - x_e). Without C
    compensation the closed loop keeps -C qdot and the skew-symmetry of Ddot - 2C removes what remains;
    with it (u contains C qdot) 1/2 qdot^T Ddot qdot remains, and only a constant inertia removes it.
    Returns (V, steps); Vdot = -qdot^T (B + J^T (K_v + B_e) J) qdot.
    """
    from ..derivation.symbols import B, C, D, Ddot, J, qddot, qdot

    Kp, Kv = task_gain(Kp_name), task_gain(Kv_name)
    half = sp.Rational(1, 2)
    V = half * qdot.T * D * qdot + half * (x - x_d).T * Kp * (x - x_d) + half * (x - x_e).T * K_e * (x - x_e)
    damping = B + J.T * (Kv + B_e) * J
    springs = qdot.T * J.T * Kp * (x - x_d) + qdot.T * J.T * K_e * (x - x_e)
    loop_damping = damping if compensate_C else C + damping
    rest = Ddot if compensate_C else Ddot - 2 * C
    last = (Step(-qdot.T * damping * qdot, "constant inertia: Ddot = 0 (the C compensation leaves 1/2 qdot^T Ddot "
                 "qdot, which only a constant D removes)", ("D_const",), lhs="Vdot") if compensate_C else
            Step(-qdot.T * damping * qdot, "energy identity qdot^T (Ddot - 2C) qdot = 0 (the notes write Mdot - C)",
                 ("energy",), lhs="Vdot"))
    steps = (
        Step(V, "kinetic energy + the virtual spring K_p + the environment's spring K_e (the notes' (2.14))",
             kind="given", lhs="V"),
        Step(qdot.T * D * qddot + half * qdot.T * Ddot * qdot + springs,
             "product rule; D, K_p, K_e symmetric; xdot = J qdot; x_d, the gains and the environment constant",
             ("D_sym", f"sym:{Kp_name}", "sym:K_e", "const_gains", "setpoint", "env_static"), kind="dt", lhs="Vdot"),
        Step(-qdot.T * loop_damping * qdot - springs + half * qdot.T * Ddot * qdot + springs,
             f"closed loop: D qddot = -({'' if compensate_C else 'C + '}B + J^T (K_v + B_e) J) qdot - J^T K_p (x - x_d)"
             " - J^T K_e (x - x_e)", ("plant", "contact", "D_sym"), kind="closed_loop", multiplier=qdot, lhs="Vdot"),
        Step(-qdot.T * damping * qdot + half * qdot.T * rest * qdot, "the spring terms cancel", (), lhs="Vdot"),
        last,
    )
    if (Kp_name, Kv_name) != ("K_p", "K_v"):
        steps = tuple(replace(st, justification=st.justification.replace("K_p", Kp_name).replace("K_v", Kv_name))
                      for st in steps)
    return V, steps


def _xbar_value(Kp=Kp_t):
    return (Kp + K_e).I * (Kp * x_d + K_e * x_e)


def loop_values(loop, Kp_name="K_p"):
    """The loop's K_p (the gain ``Kp_name``), K_e, B_e, x_d, x_e as explicit matrices (numbers, or symbols)."""
    vals = loop.task_values()
    m = loop.task.m
    resize = {}
    for S_, name in ((task_gain(Kp_name), Kp_name), (K_e, "K_e"), (B_e, "B_e"), (x_d, "x_d"), (x_e, "x_e")):
        M = loop.gains[name].matrix if name == Kp_name else vals[name]
        resize[sp.MatrixSymbol(S_.name, *(sp.sympify(d).subs(m_sym, m) for d in S_.shape))] = M  # safe: dims
        resize[S_] = M
    return resize


def equilibrium_derivation(loop, Kp_name="K_p", title="Equilibrium in contact and the steady force",
                           kinetic="1/2 qdot^T D qdot"):
    """The checked derivation of x̄, the completed square of V and the steady contact force.

    ``Kp_name`` is the loop's spring toward x_d (K_p of stiffness control, K_d of impedance control).
    """
    Kp = task_gain(Kp_name)
    S = Kp + K_e
    c = (x_d.T * Kp * x_d + x_e.T * K_e * x_e - xbar.T * S * xbar) / 2
    springs = (x - x_d).T * Kp * (x - x_d) / 2 + (x - x_e).T * K_e * (x - x_e) / 2
    steps = (
        Step(_xbar_value(Kp), "definition: the point where the two springs balance (the notes' (2.17))",
             kind="given", lhs="x̄"),
        Step(Kp * (xbar - x_d) + K_e * (xbar - x_e), "the closed loop at rest (qdot = 0) where J^T has no null "
             "space: K_p (x - x_d) + K_e (x - x_e) = 0", kind="given", lhs="0"),
        Step(sp.ZeroMatrix(m_sym, 1), "x = x̄ solves it (K_p + K_e invertible)", lhs="0"),
        Step(springs, "the potential of the two springs in V (the notes' candidate)", kind="given", lhs="W"),
        Step((x - xbar).T * S * (x - xbar) / 2 + c, "completed square about x̄, c = 1/2 (x_d^T K_p x_d + x_e^T K_e "
             "x_e - x̄^T (K_p + K_e) x̄) constant: V - c = 1/2 qdot^T D qdot + 1/2 (x - x̄)^T (K_p + K_e) (x - x̄) "
             "is zero exactly at (x̄, qdot = 0)", lhs="W"),
        Step(K_e * (xbar - x_e), "steady contact force F̄_e = K_e (x̄ - x_e)", kind="given", lhs="F̄_e"),
        Step(K_e * S.I * Kp * (x_d - x_e), "exactly (the notes' (2.10) in N dimensions)", lhs="F̄_e"),
        Step(Kp * (x_d - x_e), "approximation for K_e >> K_p (the notes' (Q.18)): not an identity; its exact error "
             "is F̄_e - K_p (x_d - x_e) = -K_p (K_p + K_e)^-1 K_p (x_d - x_e)", kind="approx",
             error=-Kp * S.I * Kp * (x_d - x_e), lhs="F̄_e"),
    )
    if Kp_name != "K_p" or kinetic != "1/2 qdot^T D qdot":
        steps = tuple(replace(st, justification=st.justification.replace("K_p", Kp_name).replace(
            "1/2 qdot^T D qdot", kinetic)) for st in steps)
    return check_algebraic(Derivation(title, steps), equilibrium_instances(loop, Kp_name))


def equilibrium_instances(loop, Kp_name="K_p"):
    """The instances the equilibrium derivation is checked in: generic ones and the loop's numbers, x̄ defined."""
    Kp = task_gain(Kp_name)
    generic = generic_task_instances({Kp: "sym", K_e: "sym", x_d: "vec", x_e: "vec", x: "vec"})
    own = loop_values(loop, Kp_name)
    mm = loop.task.m
    own[x] = sp.Matrix(mm, 1, lambda i, _: sp.Symbol(f"x{i + 1}", real=True))
    own[sp.MatrixSymbol("x", mm, 1)] = own[x]
    own[m_sym] = sp.Integer(mm)
    label = f"{loop.robot.name}'s gains and environment"
    free = sorted({s_ for k, M in own.items() if k not in (x, m_sym) and isinstance(M, sp.MatrixBase)
                   for s_ in M.free_symbols} - set(own[x]), key=str)
    if mm > 1 and free:
        # symbolic gains or environment: an m x m symbolic inverse costs seconds and proves no more than the generic
        # instances; their structure is checked at a random exact point like the generic probes (seeded)
        import random

        rng = random.Random(13)
        at = {s_: sp.Rational(rng.randint(1, 9), rng.randint(1, 4)) for s_ in free}
        own = {k: (M.xreplace(at) if isinstance(M, sp.MatrixBase) and k != x else M) for k, M in own.items()}
        label += " (their symbols at a random exact point)"
    instances = generic + [(label, own)]
    for _, vals in instances:  # x̄ by its definition, in each instance
        xb = explicit(_xbar_value(Kp), vals)
        vals[xbar] = xb
        vals[sp.MatrixSymbol("xbar", xb.rows, 1)] = xb
    return instances


def steady_state(loop, Kp_name="K_p", x_d=None):
    """Exact x̄ and F̄_e (and the approximation's error) at every vertex of the stiffness box.

    Each record has the vertex (``"vertex"``, interval symbol -> value), its
    text (``"at"``) and S = K_p + K_e there; ``"singular": True`` when S is.
    ``x_d`` (an exact column) replaces the loop's set point (e.g. where a
    simulated line x_d(t) ends).
    """
    vals = loop.task_values()
    if x_d is not None:
        vals = {**vals, "x_d": x_d}
    Kp = loop.gains[Kp_name].matrix
    out = []
    for v in box_vertices(loop):
        Ke = vals["K_e"].xreplace(v)
        S = Kp + Ke
        if S.det() == 0:
            out.append({"at": _vertex_text(v), "vertex": v, "S": S, "singular": True})
            continue
        xb = S.LUsolve(Kp * vals["x_d"] + Ke * vals["x_e"])
        F = Ke * (xb - vals["x_e"])
        approx = Kp * (vals["x_d"] - vals["x_e"])
        out.append({"at": _vertex_text(v), "vertex": v, "S": S, "xbar": xb, "F": F, "approx": approx,
                    "error": approx - F})
    return out


def box_vertices(loop):
    env = loop.environment
    return env.vertices() if env is not None else [{}]


def _vertex_text(v):
    return ", ".join(f"{k} = {val}" for k, val in v.items()) or "the given environment"


def definite_at_vertices(name, M, vertices, strict=True):
    """M(k) > 0 (``strict``) or >= 0 for every k of the box, from its vertices (M affine in k): exact LDL^T.

    None when M has symbols other than the box's (symbolic gains: not decided here).
    """
    from ..exact import ldl, ldl_psd

    if M.free_symbols - {s for v in vertices for s in v}:
        return None
    bad = next(((i, j) for i in range(M.rows) for j in range(i) if M[i, j] != M[j, i]), None)
    if bad is not None:  # e.g. a full K_p given by hand: the quadratic form's matrix must be symmetric
        i, j = bad
        return CheckResult(name, FAILS, f"not symmetric (entry ({i + 1}, {j + 1}) = {M[i, j]}, entry ({j + 1}, "
                           f"{i + 1}) = {M[j, i]})", "exact identity", counterexample={"entry": [i + 1, j + 1]})
    for v in vertices:
        if strict:
            res = ldl(M.xreplace(v))
            ok, k = res.positive_definite, res.failing_index
            why = None if ok else f"LDL^T pivot {k + 1} = {res.pivots[k]} <= 0"
        else:
            res = ldl_psd(M.xreplace(v))
            ok, why = res.psd, "not positive semidefinite"
        if not ok:
            return CheckResult(name, FAILS, f"at {_vertex_text(v)}: {why}", "exact LDL^T at the vertices of the box",
                               counterexample={"environment": {str(s): str(val) for s, val in v.items()},
                                               "z": [str(w) for w in res.witness],
                                               "meaning": f"z^T ({name.split(' (')[0]}) z "
                                                          f"{'<=' if strict else '<'} 0 at this stiffness"})
    where = (f" at all {len(vertices)} vertices of the stiffness box (affine in the stiffness, convex cone: every "
             "value in between)") if vertices != [{}] else ""
    return CheckResult(name, HOLDS, f"exact LDL^T{where}" + ("" if strict else " (positive semidefinite)"),
                       "exact LDL^T")


def spring_sum_condition(t, Kp_name="K_p"):
    """K_p + K_e > 0 over the stiffness box (exactly at its vertices), or K_p > 0 with K_e >= 0 for symbolic gains."""
    loop = t.loop
    Kp = loop.gains[Kp_name].matrix
    name = f"{Kp_name} + K_e > 0 (V - c positive definite about x̄; x̄ unique)"
    S = t.valued(Kp + loop.task_values()["K_e"])
    decided = definite_at_vertices(name, S, box_vertices(loop)) if not loop.symbolic_gains() else None
    if decided is None:
        kp = t.gain_condition(Kp_name, Kp)
        env = "the given environment" if loop.environment is not None else "K_e >= 0 (a spring, assumed)"
        decided = CheckResult(name, kp.verdict, f"{Kp_name} > 0 ({kp.detail}) and {env}: their sum is positive "
                              "definite" if kp.verdict == HOLDS else f"{Kp_name} > 0 is not established: {kp.detail}",
                              kp.method,
                              counterexample=kp.counterexample)
    return decided


def rests_on_spring_balance(loop, Kp_name="K_p"):
    """Whether qdot = 0 reduces the loop's closed loop to J^T (K_p (x - x_d) + K_e (x - x_e)) = 0, exactly on the
    robot (the LaSalle step of the spring laws)."""
    from ..derivation.backends import evaluate
    from ..derivation.symbols import J

    be = loop.backend(("setpoint",))
    res = evaluate(loop.controller.closed_loop[-1].expr, be)
    want = evaluate(J.T * (task_gain(Kp_name) * (x - x_d) + K_e * (x - x_e)), be)
    n = loop.n
    zero = {f"qd{i + 1}": 0 for i in range(n)} | {f"qdd{i + 1}": 0 for i in range(n)}
    return all(be.at_values(res[i][0].subs(zero) - want[i][0]).is_zero() for i in range(n))


def spring_conditions(t, Kp_name="K_p", Kv_name="K_v"):
    """K_p + K_e > 0 over the stiffness box, K_v + B_e >= 0, and K_p > 0 for a unilateral contact."""
    loop = t.loop
    vals = loop.task_values()
    vertices = box_vertices(loop)
    Kp = loop.gains[Kp_name].matrix
    out = [spring_sum_condition(t, Kp_name)]
    Kv = loop.gains[Kv_name].matrix
    name = f"{Kv_name} + B_e >= 0 (Vdot <= 0)"
    damping = None if loop.symbolic_gains() else definite_at_vertices(name, Kv + vals["B_e"], vertices, False)
    if damping is None:
        kv = t.gain_condition(Kv_name, Kv)
        damping = CheckResult(name, kv.verdict, f"{Kv_name} > 0 ({kv.detail}) and B_e >= 0 (environment damping)",
                              kv.method, counterexample=kv.counterexample)
    out.append(damping)
    env = loop.environment
    if env is not None and env.unilateral:
        out.append(t.gain_condition(f"{Kp_name} (free motion after contact loss: the wall is unilateral)", Kp))
        # between contacts Vdot = -xdot^T K_v xdot - qdot^T B qdot: K_v + B_e >= 0 does not make it <= 0
        name = f"{Kv_name} >= 0 (free-motion damping after contact loss: the wall is unilateral)"
        free = None if loop.symbolic_gains() else definite_at_vertices(name, Kv, [{}], False)
        if free is None:
            kv = t.gain_condition(Kv_name, Kv)
            free = CheckResult(name, kv.verdict, kv.detail, kv.method, counterexample=kv.counterexample)
        out.append(free)
    return out


def potential_poly(loop, S, xb):
    """W(q) = 1/2 (f(q) - x̄)^T S (f(q) - x̄) in the robot's ring (S, x̄ exact numbers)."""
    R = loop.robot.ring
    d = [p - R.const(v) for p, v in zip(loop.task.x_poly, xb)]
    half = R.const(sp.Rational(1, 2))
    m = len(d)
    return R.reduce(sum((half * R.const(S[i, j]) * d[i] * d[j] for i in range(m) for j in range(m)), R.zero))


def _q_text(q):
    return "(" + ", ".join(f"{(0.0 if abs(v) < 5e-7 else v):.6f}" for v in q) + ")"


def steady_state_claims(t, Kp_name="K_p"):
    """The claims "steady state in contact" (x̄ and F̄_e exactly) at every vertex of the stiffness box; returns
    the non-singular records of :func:`steady_state` (none without a numeric set point)."""
    loop = t.loop
    if loop.target is None:
        return []
    out = []
    for st in steady_state(loop, Kp_name):
        where = st["at"]
        if st.get("singular"):
            continue  # K_p + K_e singular: the spring condition fails and says so
        xb, F, err, approx = st["xbar"], st["F"], st["error"], st["approx"]
        env = loop.environment
        if env is not None and env.unilateral and bool((env.normal.T * xb)[0] > env.offset):
            # a wall pushes only when penetrated: x̄ (the balance of the two springs) on its free side is no rest
            # point in contact; the loop comes to rest at x_d there, with no contact force
            t.add(t.make.analysis(
                f"steady state in contact at {where}", FAILS,
                f"x̄ = ({', '.join(map(str, xb))}) ≈ ({', '.join(f'{float(v):.6g}' for v in xb)}) is on the free side "
                f"of the wall (n . x̄ = {(env.normal.T * xb)[0]} > offset {env.offset}): the wall only pushes when "
                "penetrated, so there is no contact at rest; x_d is on the free side too and the loop rests there "
                "with zero contact force, not at x̄ with F̄_e", "exact rational solve"))
            continue
        along = ""
        if env is not None and env.unilateral:  # a wall pushes along its normal only: compare there
            nh = sp.Matrix(env.normal) / sp.sqrt(sum(v**2 for v in env.normal))
            F, err, approx = [(nh.T * F)[0]], [(nh.T * err)[0]], [(nh.T * approx)[0]]
            along = " along the normal"
        Fn = float(sp.sqrt(sum(v**2 for v in F)))
        rel = float(sp.sqrt(sum(v**2 for v in err))) / Fn if Fn else None
        t.add(t.make.analysis(
            f"steady state in contact at {where}",
            HOLDS, f"x̄ = ({', '.join(map(str, xb))}) ≈ ({', '.join(f'{float(v):.6g}' for v in xb)}); "
                   f"F̄_e{along} = ({', '.join(f'{float(v):.6g}' for v in F)}) exactly ({', '.join(map(str, F))}); "
                   f"K_p (x_d - x_e){along} = ({', '.join(f'{float(v):.6g}' for v in approx)}), off by "
                   + (f"{rel:.3g} relative" if rel is not None else "0 (no contact force)"),
            "exact rational solve"))
        out.append(st)
    return out


def equilibrium_claims(t, Kp_name="K_p"):
    """The certificate's claims on the contact equilibrium, at every vertex of the stiffness box.

    With a numeric set point: x̄ and F̄_e exactly, and the equilibria of the
    loop (the critical points of V(q, 0) = W(q)) found and certified by
    :func:`lyapkit.certify.equilibria.critical_points`: a certified strict
    local minimum with f(q) != x̄ is a stable rest point away from x̄ and
    refutes x -> x̄. The search is deterministic and re-run by a recheck
    (the absence of a stable spurious equilibrium cannot be re-verified from
    stored boxes); it is not exhaustive, which is recorded as a hypothesis.
    The search is ``t.critical_points`` (:class:`lyapkit.certify.verify.CertifyTools`).
    """
    loop = t.loop
    if loop.target is None:
        t.out.setdefault("hypotheses", []).append(
            "no set point was given (--target): the equilibria were not searched for spurious rest points")
        return
    for st in steady_state_claims(t, Kp_name):
        where, xb = st["at"], st["xbar"]
        S = st["S"]
        name = f"equilibria (critical points of V(q, 0)) at {where}"
        try:
            res = t.critical_points(potential_poly(loop, S, xb))
        except InputError as exc:  # e.g. too many joints, or a prismatic joint without limits
            t.add(t.make.analysis(name, INCONCLUSIVE, f"not searched: {exc.detail or exc}",
                                  "Krawczyk + Jacobi in ball arithmetic"))
            continue
        targets = [e for e in res.equilibria if e.kind == "target"]
        spurious = res.spurious_minima()
        unsure = [e for e in res.equilibria if not e.certified and e.W > 1e-12 * max(1.0, float(max(abs(x) for x in S)))]
        unstable = [e for e in res.equilibria if e.certified and e.kind in ("saddle", "maximum")]
        listing = "; ".join(f"{e.kind} at q = {_q_text(e.q)}" for e in unstable[:6])
        if spurious:
            e = spurious[0]
            x_at = [float(p) for p in loop.task.evaluate(list(e.q))["x"]]
            t.add(t.make.analysis(name, FAILS, f"a stable rest point away from x̄: certified strict local minimum of "
                                  f"V(q, 0) at q = {_q_text(e.q)} with x = ({', '.join(f'{v:.6g}' for v in x_at)}) "
                                  f"!= x̄ (W in [{float(e.W_enclosure[0]):.6g}, {float(e.W_enclosure[1]):.6g}] > 0): "
                                  f"x -> x̄ is false from near it", "Krawczyk + Jacobi in ball arithmetic"))
            t.counterexample({"equilibrium": {"q": [round(v, 9) for v in e.q], "x": x_at,
                                              "xbar": [float(v) for v in xb]},
                              "environment": where, "meaning": "the arm rests here (qdot = 0 is an equilibrium, "
                              "and a stable one), not at x̄"})
            continue
        if not targets or unsure:
            why = ("no configuration with f(q) = x̄ was found" if not targets else
                   f"{len(unsure)} critical point(s) not certified (e.g. q = {_q_text(unsure[0].q)}: "
                   f"{unsure[0].detail})")
            t.add(t.make.analysis(name, INCONCLUSIVE, why, "Krawczyk + Jacobi in ball arithmetic"))
            continue
        t.add(t.make.analysis(name, HOLDS, f"{len(targets)} certified at x̄ (f(q) = x̄, strict minima of V(q, 0)); "
                              f"{len(unstable)} spurious ones at singular configurations, each certified not a "
                              f"minimum (unstable): {listing or 'none'}; {res.starts} Newton starts",
                              "Krawczyk + Jacobi in ball arithmetic"))
    t.out.setdefault("hypotheses", []).append(
        "the critical points found are all there are (the deterministic multi-start search is not proven "
        "exhaustive): with them, every trajectory converges to x̄ or to one of the unstable equilibria listed")

