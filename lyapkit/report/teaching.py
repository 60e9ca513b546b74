"""Pitfalls and exercises of the teaching handout, computed for one robot.

:func:`pitfalls` returns the handout's four classic mistakes, each decided
by lyapkit's own machinery on the given robot (a non-Christoffel C, gains
that do not commute, LaSalle on a time-varying loop, PD without gravity
compensation), with the counterexample the engine finds. :func:`exercises`
returns questions whose answers are computed: the smallest k_d certified
for a rate, the steady contact force of the 1-DOF stiffness loop, and the
first failing step of a written derivation.

Nothing here imports :mod:`lyapkit.cli`; the handout renders the ``nodes``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from fractions import Fraction
from pathlib import Path

import sympy as sp

from ..control import close_loop
from ..lyapunov import analyze
from ..report.document import Check, ChecksTable, Equation, List, Paragraph, Table
from ..verdict import FAILS, HOLDS

__all__ = ["Pitfall", "Exercise", "pitfalls", "exercises", "non_christoffel_coriolis",
           "exercise_min_kd", "exercise_steady_force", "exercise_wrong_step"]

DEFAULT_GAINS = {"li-slotine": {"Kd": 10, "Lambda": 5}, "pd": {"Kp": 100, "Kd": 20}}


@dataclass(frozen=True)
class Pitfall:
    """One pitfall: what students write, and what lyapkit finds on the robot.

    ``verdict`` is ``"fails"`` when the pitfall bites on this robot (the
    tempting argument is refuted, ``counterexample`` holds the numbers) and
    ``"holds"`` when it does not (``applies`` False: the robot cannot show it).
    """

    title: str
    statement: str
    verdict: str
    detail: str
    counterexample: dict | None
    nodes: tuple
    applies: bool = True


@dataclass(frozen=True)
class Exercise:
    """A question with its computed answer (``value``) and how it was computed."""

    question: str
    answer: str
    value: object
    method: str
    nodes: tuple


def _gains(controller, gains, n):
    """Numeric gains as sympy matrices: scalars become multiples of I."""
    base = dict(DEFAULT_GAINS["li-slotine" if controller == "li-slotine" else "pd"])
    base.update(gains or {})
    out = {}
    for k, v in base.items():
        if isinstance(v, str):
            out[k] = v
        else:
            M = sp.Matrix(v) if isinstance(v, (list, tuple, sp.MatrixBase)) else sp.Rational(str(v)) * sp.eye(n)
            out[k] = M
    return out


def _check(res, name=None):
    return Check(name or res.name, res.verdict, res.detail)


def _step_check(st):
    return Check(str(getattr(st, "justification", "step")), st.verdict, str(st.detail))


def _na(title, statement, why):
    return Pitfall(title, statement, HOLDS, f"not applicable: {why}", None,
                   (Paragraph(f"*Not applicable on this robot:* {why}."),), applies=False)


def _first_failing(a):
    return next((st for st in a.lyapunov.steps + a.closed_loop.steps if st.verdict == FAILS), None)


# -- a. a non-Christoffel C ---------------------------------------------------------------------
def non_christoffel_coriolis(robot):
    """C' = C + S with S qdot = 0 but S not skew: the same equations of motion, no skew property.

    S = a(q) e_1 (qd_2 e_1 - qd_1 e_2)^T, so S qdot = a e_1 (qd_2 qd_1 - qd_1 qd_2) = 0 for every
    state; a(q) = dC[1,1]/dqd_2 (for planar2 -m2 l1 lc2 sin q2, the README's textbook C') when that
    is a non-zero function of q, else 1. Returns (C', S); None for a 1-joint robot (S qdot = 0 forces S = 0).
    """
    n = robot.n
    if n < 2:
        return None
    qd = robot.qd
    a = sp.diff(robot.C[0, 0], qd[1])
    if a == 0 or a.free_symbols & set(qd):
        a = sp.Integer(1)
    S = sp.zeros(n)
    S[0, 0], S[0, 1] = a * qd[1], -a * qd[0]
    return robot.C + S, S


def _ddot(Dv, robot):
    return sum((sp.diff(Dv, q) * v for q, v in zip(robot.q, robot.qd)), sp.zeros(robot.n))


def _vdot_li_slotine(robot, Cp, Kd, Lam):
    """Vdot of V = 1/2 r^T D r + e^T Lambda K_d e along D rdot = -(C' + B + K_d) r, at e = 0 (r = edot).

    Returns (expression in q, qdot and the symbols x = edot, the x symbols).
    """
    vals = robot.params
    n = robot.n
    x = sp.Matrix(sp.symbols(f"_x1:{n + 1}", real=True))
    Dv = robot.D.xreplace(vals)
    Cv = sp.Matrix(Cp).xreplace(vals)
    Bv = robot.B.xreplace(vals)
    N = _ddot(Dv, robot)
    return (-(x.T * (Cv + Bv + Kd) * x)[0, 0] + (x.T * N * x)[0, 0] / 2), list(x)


_ANGLES = (sp.pi / 2, -sp.pi / 2, sp.pi / 4, sp.Integer(0))


def _positive_vdot_state(robot, expr, xs, limit=2000):
    """A state (q = q_d, edot, qdot_d) with Vdot > 0, decided exactly; None if none is found."""
    n = robot.n
    f = sp.lambdify(list(robot.q) + list(robot.qd) + xs, expr, "math")
    units = [[int(i == k) for i in range(n)] for k in range(n)]
    dirs = units + [[u + s * v for u, v in zip(units[0], units[1])] for s in (1, -1)]
    tried = 0
    for ang in _ANGLES:
        for j in range(n):
            q = [sp.Integer(0)] * n
            q[j] = ang
            for ed in dirs:
                for w in (1, -1, 2, -2, 5, -5, 10, -10, 20, -20, 50, -50, 100, -100):
                    for k in range(n):
                        tried += 1
                        if tried > limit:
                            return None
                        qdd = [w * int(i == k) for i in range(n)]
                        qdot = [a + b for a, b in zip(ed, qdd)]
                        if f(*[float(v) for v in q], *qdot, *ed) <= 1e-9:
                            continue
                        exact = sp.simplify(expr.xreplace(dict(zip(robot.q, q)) | dict(zip(robot.qd, qdot))
                                                          | dict(zip(xs, ed))))
                        if exact.is_positive:
                            return {"q": [str(v) for v in q], "q_d": [str(v) for v in q], "e": [0] * n,
                                    "edot": ed, "qdot_d": qdd, "qdot": qdot, "Vdot": str(exact)}
    return None


def pitfall_coriolis(robot, controller="li-slotine", gains=None):
    """Pitfall a: a C' with C' qdot = C qdot that is not the Christoffel C."""
    from ..properties import check_coriolis_consistency, check_skew_symmetry

    title = "A Coriolis matrix that is not Christoffel's"
    statement = ("Any C with C(q, qdot) qdot equal to the Coriolis vector gives the same equations of motion, "
                 "so any such C will do in the Lyapunov argument.")
    made = non_christoffel_coriolis(robot)
    if made is None:
        return _na(title, statement, f"{robot.name} has one joint: C' qdot = C qdot forces C' = C")
    Cp, S = made
    same = check_coriolis_consistency(robot, C=Cp)
    skew = check_skew_symmetry(robot, C=Cp)
    g = _gains(controller, gains, robot.n)
    loop = close_loop(robot, controller, g, C=Cp)
    a = analyze(loop)
    bad = _first_failing(a)
    nodes = [Paragraph(f"Take $C' = C + S$ with $S \\dot q = 0$ for every state (so $C' \\dot q = C \\dot q$: "
                       f"the robot {robot.name} is the same), but $S$ not skew-symmetric:"),
             Equation("S(q, \\dot q)", S), Equation("C'(q, \\dot q)", Cp)]
    checks = [_check(same, "C' qdot = Coriolis terms of Lagrange"),
              _check(skew, "Ddot - 2C' skew-symmetric")]
    if bad is None:
        verdict = HOLDS
        detail = (f"with {controller} the argument never uses the skew property beyond qdot^T (Ddot - 2C') qdot = 0, "
                  "which C' keeps: every step holds (lyapkit analyze)")
        nodes += [ChecksTable(tuple(checks)), Paragraph(detail + ".")]
        return Pitfall(title, statement, verdict, detail, None, tuple(nodes))
    checks.append(_step_check(bad))
    cx = {"C_prime": str(Cp), "skew_counterexample": skew.counterexample, "engine_step": str(bad.justification),
          "engine_counterexample": bad.counterexample}
    detail = f"the step '{bad.justification}' fails with C' (lyapkit analyze)"
    if controller == "li-slotine":
        expr, xs = _vdot_li_slotine(robot, Cp, loop.gains["K_d"].matrix, loop.gains["Lambda"].matrix)
        st = _positive_vdot_state(robot, expr, xs)
        if st is not None:
            cx["state"] = st
            detail += (f"; the true Vdot of the loop that uses C' is {st['Vdot']} > 0 at q = q_d = ({', '.join(st['q'])}), "
                       f"edot = {st['edot']}, qdot_d = {st['qdot_d']} (qdot = {st['qdot']})")
            nodes.append(Table(("q = q_d", "e", "edot", "qdot_d", "qdot", "Vdot"),
                               ((", ".join(st["q"]), str(st["e"]), str(st["edot"]), str(st["qdot_d"]),
                                 str(st["qdot"]), st["Vdot"]),),
                               caption="A state where V increases (exact): Vdot = -edot^T (C' + B + K_d) edot "
                                       "+ 1/2 edot^T Ddot edot at e = 0"))
    nodes.insert(3, ChecksTable(tuple(checks)))
    nodes.append(Paragraph(detail[0].upper() + detail[1:] + "."))
    return Pitfall(title, statement, FAILS, detail, cx, tuple(nodes))


# -- b. non-commuting gains ---------------------------------------------------------------------
def pitfall_commuting(robot, gains=None):
    """Pitfall b: symmetric positive definite K_d and Lambda that do not commute, in Li-Slotine."""
    from ..exact import ldl

    title = "Gains that do not commute"
    statement = ("K_d and Lambda symmetric positive definite are enough for V = 1/2 r^T D r + e^T Lambda K_d e; "
                 "d/dt (e^T Lambda K_d e) = 2 e^T Lambda K_d edot.")
    n = robot.n
    if n < 2:
        return _na(title, statement, f"{robot.name} has one joint: scalar gains always commute")
    if gains:
        Kd, Lam = sp.Matrix(gains["Kd"]), sp.Matrix(gains["Lambda"])
    else:
        Kd = 2 * sp.eye(n)
        Kd[0, 1] = Kd[1, 0] = 1
        Lam = sp.eye(n)
        Lam[1, 1] = 2
    pd_ok = [ldl(M).positive_definite for M in (Kd, Lam)]
    comm = Lam * Kd - Kd * Lam
    loop = close_loop(robot, "li-slotine", {"Kd": Kd, "Lambda": Lam})
    a = analyze(loop)
    bad = _first_failing(a)
    conds = [c for c in a.conditions if c.verdict == FAILS]
    nodes = [Paragraph("Symmetric positive definite gains (exact LDL^T: "
                       f"K_d {'> 0' if pd_ok[0] else 'not > 0'}, Lambda {'> 0' if pd_ok[1] else 'not > 0'}):"),
             Equation("K_d", Kd), Equation("\\Lambda", Lam), Equation("\\Lambda K_d - K_d \\Lambda", comm)]
    if bad is None and not conds:
        detail = "the gains commute: every step holds"
        return Pitfall(title, statement, HOLDS, detail, None, tuple(nodes) + (Paragraph(detail + "."),),
                       applies=comm != sp.zeros(n))
    checks = ([_step_check(bad)] if bad is not None else []) + [_check(c) for c in conds]
    detail = ("Lambda K_d != K_d Lambda; " + (f"the step '{bad.justification}' fails (lyapkit analyze)"
                                                if bad is not None else "a gain condition fails")
              + ("; " + conds[0].name + " fails: Lambda K_d is not symmetric" if conds else ""))
    cx = {"Kd": str(Kd.tolist()), "Lambda": str(Lam.tolist()), "commutator": str(comm.tolist()),
          "engine_step": None if bad is None else str(bad.justification),
          "engine_counterexample": None if bad is None else bad.counterexample,
          "condition_counterexample": conds[0].counterexample if conds else None}
    nodes += [ChecksTable(tuple(checks)), Paragraph(detail[0].upper() + detail[1:] + ".")]
    return Pitfall(title, statement, FAILS, detail, cx, tuple(nodes))


# -- c. LaSalle on a time-varying loop ----------------------------------------------------------
def pitfall_lasalle(robot, gains=None):
    """Pitfall c: LaSalle's invariance principle used for tracking (pd-plus, q_d(t))."""
    title = "LaSalle's principle on a time-varying loop"
    statement = ("Vdot = -edot^T (B + K_d) edot <= 0 and the largest invariant set in {Vdot = 0} is e = 0, "
                 "so by LaSalle the tracking error tends to zero.")
    g = _gains("pd", gains, robot.n)
    track = analyze(close_loop(robot, "pd-plus", g, trajectory="tracking"))
    th = track.theorem
    if th.kind == "lyapunov":
        detail = "the candidate's Vdot is negative definite here: Lyapunov's direct method concludes, no LaSalle needed"
        return Pitfall(title, statement, HOLDS, detail, None, (Paragraph(detail + "."),), applies=False)
    sp_an = analyze(close_loop(robot, "pd-plus", g, trajectory="setpoint"))
    checks = (Check(f"tracking q_d(t): {th.name}", th.verdict, th.statement),
              Check(f"set point q_d constant: {sp_an.theorem.name}", sp_an.theorem.verdict,
                    sp_an.theorem.statement + (f"; {sp_an.theorem.invariant_set}" if sp_an.theorem.invariant_set else "")))
    detail = (f"lyapkit analyze (pd-plus, tracking) concludes '{th.name}' ({th.verdict}): the loop depends on t "
              f"through q_d(t), so LaSalle does not apply; with a constant q_d it concludes '{sp_an.theorem.name}' "
              f"({sp_an.theorem.verdict})")
    cx = {"tracking_theorem": th.to_dict(), "setpoint_theorem": sp_an.theorem.to_dict()}
    nodes = (ChecksTable(checks), Paragraph(detail + "."))
    return Pitfall(title, statement, FAILS, detail, cx, nodes)


# -- d. PD without gravity compensation ---------------------------------------------------------
def _arb_eval(expr, values):
    """A sympy expression (numbers, the joint symbols, +, *, integer powers, sin, cos, pi) over arb balls."""
    import flint

    if expr.is_Symbol:
        return values[expr]
    if expr.is_Rational:
        return flint.arb(flint.fmpq(int(expr.p), int(expr.q)))
    if expr is sp.pi:
        return flint.arb.pi()
    if expr.is_Add:
        out = flint.arb(0)
        for a in expr.args:
            out += _arb_eval(a, values)
        return out
    if expr.is_Mul:
        out = flint.arb(1)
        for a in expr.args:
            out *= _arb_eval(a, values)
        return out
    if expr.is_Pow and expr.exp.is_Integer and expr.exp >= 0:
        return _arb_eval(expr.base, values) ** int(expr.exp)
    if isinstance(expr, sp.sin):
        return _arb_eval(expr.args[0], values).sin()
    if isinstance(expr, sp.cos):
        return _arb_eval(expr.args[0], values).cos()
    raise TypeError(f"cannot enclose {type(expr).__name__}")


def certified_equilibrium(robot, Kp, q_d, q_star):
    """A box around ``q_star`` proven (Krawczyk's test in ball arithmetic) to hold exactly one solution of
    K_p (q - q_d) + g(q) = 0, as [(lo, hi), ...] (exact rationals), or None when the test does not succeed.

    With Y ~ J(m)^-1 (floats) and the box X around the centre m, K(X) = m - Y F(m) + (I - Y J(X)) (X - m)
    inside the interior of X proves a unique zero in X (Krawczyk 1969; Moore, Kearfott, Cloud, Introduction
    to Interval Analysis, SIAM 2009, section 8.2).
    """
    import flint
    import numpy as np

    q = list(robot.q)
    n = len(q)
    g = sp.Matrix(robot.g).xreplace(robot.params)
    F = [sum((sp.Rational(Kp[i, j]) * (q[j] - sp.Rational(q_d[j])) for j in range(n)), g[i]) for i in range(n)]
    J = [[sp.diff(F[i], q[j]) for j in range(n)] for i in range(n)]
    m = [sp.Rational(str(round(float(v), 12))) for v in q_star]
    mid = {q[j]: flint.arb(flint.fmpq(int(m[j].p), int(m[j].q))) for j in range(n)}
    try:
        Fm = [_arb_eval(f, mid) for f in F]
        Jf = np.array([[float(sp.N(J[i][j].xreplace(dict(zip(q, m))))) for j in range(n)] for i in range(n)])
        Y = np.linalg.inv(Jf)
    except (TypeError, np.linalg.LinAlgError):
        return None
    Ya = [[flint.arb(float(v)) for v in row] for row in Y]
    for r in (1e-10, 1e-8, 1e-6):
        X = {q[j]: flint.arb(mid[q[j]].mid(), r) for j in range(n)}
        JX = [[_arb_eval(J[i][j], X) for j in range(n)] for i in range(n)]
        ok = True
        for i in range(n):
            YF = sum((Ya[i][k] * Fm[k] for k in range(n)), flint.arb(0))
            K = mid[q[i]] - YF
            for j in range(n):
                Mij = (1 if i == j else 0) - sum((Ya[i][k] * JX[k][j] for k in range(n)), flint.arb(0))
                K += Mij * (X[q[j]] - mid[q[j]])
            if not X[q[i]].contains_interior(K):
                ok = False
                break
        if ok:
            return [(float(X[q[j]].lower()), float(X[q[j]].upper())) for j in range(n)]
    return None


def pitfall_pd_gravity(robot, gains=None, q_d=None):
    """Pitfall d: PD without gravity compensation settles at q* != q_d."""
    import numpy as np

    from ..lyapunov.analysis import equilibrium_counterexample, gravity_vanishes

    title = "PD without gravity compensation"
    statement = "u = -K_p e - K_d qdot drives e to zero: gravity is just a disturbance the gains dominate."
    if gravity_vanishes(robot):
        return _na(title, statement, f"g(q) = 0 on {robot.name} at its parameter values: PD settles at q_d")
    g = _gains("pd", gains, robot.n)
    loop = close_loop(robot, "pd", g)
    cx = equilibrium_counterexample(loop, q_d)
    if cx is None:
        detail = "g(q_d) = 0: the loop settles at its target for this q_d"
        return Pitfall(title, statement, HOLDS, detail, None, (Paragraph(detail + "."),), applies=False)
    eq = cx["equilibrium"]
    qs, qd0 = np.array(eq["q_star"]), np.array(eq["q_d"])
    err = [round(float(v), 9) for v in qs - qd0]
    Kp = np.array(loop.gains["K_p"].matrix.tolist(), dtype=float)
    resid = Kp @ (qs - qd0) + np.asarray(loop.robot.evaluate(list(qs))["g"], dtype=float).ravel()
    box = certified_equilibrium(robot, loop.gains["K_p"].matrix, list(qd0), list(qs))
    cx = dict(cx, steady_error=err, residual=[float(v) for v in resid], certified_box=box)
    Kp_txt = str(loop.gains["K_p"].matrix.tolist())
    outside = box is not None and any(not (lo <= float(v) <= hi) for (lo, hi), v in zip(box, qd0))
    where = ("; certified: exactly one equilibrium in the box "
             + " x ".join(f"[{lo:.10f}, {hi:.10f}]" for lo, hi in box) + " (Krawczyk's test in ball arithmetic)"
             + (", and q_d is outside it" if outside else "") if box is not None else
             "; the Krawczyk test did not certify the enclosure (float fixed point only)")
    detail = (f"with K_p = {Kp_txt} the loop's equilibrium (K_p (q* - q_d) + g(q*) = 0, lyapkit pd_equilibrium) is "
              f"q* = {eq['q_star']} for q_d = {eq['q_d']}: steady error q* - q_d = {err} rad "
              f"(residual {max(abs(resid)):.1e}){where}")
    nodes = (Table(("q_d", "q*", "q* - q_d", "|K_p (q* - q_d) + g(q*)|"),
                   ((str(eq["q_d"]), str(eq["q_star"]), str(err), f"{max(abs(resid)):.1e}"),),
                   caption="The equilibrium of PD without gravity compensation"),
             Paragraph(detail[0].upper() + detail[1:] + "; a larger K_p shrinks it, never to zero."))
    return Pitfall(title, statement, FAILS, detail, cx, nodes)


def pitfalls(robot, controller="li-slotine", gains=None, which="abcd") -> list:
    """The handout's four pitfalls, each decided on ``robot`` by lyapkit.

    Parameters
    ----------
    robot : Manipulator
    controller : {"li-slotine", "pd-gravity"}
        The loop of the non-Christoffel-C pitfall.
    gains : dict, optional
        Overrides of the default gains by short name (``Kd``, ``Lambda``, ``Kp``).
    which : str
        The pitfalls wanted, by letter, in the order a (non-Christoffel C), b (non-commuting gains),
        c (LaSalle on a time-varying loop), d (PD without gravity compensation).

    Returns
    -------
    list of Pitfall
    """
    gains = dict(gains or {})
    ls = {k: v for k, v in gains.items() if k in ("Kd", "Lambda")}
    pdg = {k: v for k, v in gains.items() if k in ("Kp", "Kd")}
    if set(which) - set("abcd"):
        raise ValueError(f"pitfalls: which must be letters of 'abcd', got {which!r}")
    make = {"a": lambda: pitfall_coriolis(robot, controller, ls if controller == "li-slotine" else pdg),
            "b": lambda: pitfall_commuting(robot), "c": lambda: pitfall_lasalle(robot, pdg),
            "d": lambda: pitfall_pd_gravity(robot, pdg)}
    return [make[k]() for k in "abcd" if k in which]


# -- exercises ----------------------------------------------------------------------------------
def _rate(robot, k, lam):
    from ..certify.verify import verify

    n = robot.n
    res = verify(close_loop(robot, "li-slotine", {"Kd": sp.Rational(k) * sp.eye(n),
                                                   "Lambda": sp.Rational(lam) * sp.eye(n)}))
    return (res.rate if res.verdict == HOLDS else None), res.verdict


def exercise_min_kd(robot, alpha=5, Lambda=20, step=1, max_calls=8):
    """The smallest k_d on the grid step * N for which verify certifies a rate >= alpha (Li-Slotine)."""
    alpha, lam, step = Fraction(str(alpha)), Fraction(str(Lambda)), Fraction(str(step))
    calls = {}

    def rate(k):
        if k not in calls:
            calls[k] = _rate(robot, k, lam)
        return calls[k][0]

    k0 = Fraction(10)
    r0 = rate(k0)
    k = max(step, math.ceil(alpha * k0 / r0 / step) * step) if r0 else k0
    ok = lambda kk: kk > 0 and rate(kk) is not None and rate(kk) >= alpha  # noqa: E731
    if ok(k):
        while k - step > 0 and len(calls) < max_calls and ok(k - step):
            k -= step
    else:
        while len(calls) < max_calls and not ok(k):
            k += step
    found = ok(k) and (k - step <= 0 or (k - step) in calls and not ok(k - step))
    below = k - step
    r_at, r_below = rate(k) if ok(k) else None, (calls.get(below) or (None,))[0]
    ans = (f"k_d = {k}: verify certifies the rate {float(r_at):.6g} >= {alpha} (exact {r_at}); at k_d = {below} "
           + (f"the certified rate is {float(r_below):.6g} < {alpha}" if r_below is not None else "no rate is certified"))
    if not found:
        ans = f"unfinished: no bracket within {max_calls} verify calls (last k_d = {k})"
    question = (f"With Lambda = {lam} I on {robot.name}, what is the smallest k_d (a multiple of {step}) for which "
                f"K_d = k_d I gives a certified exponential rate of at least {alpha} for Li-Slotine?")
    rows = tuple((str(kk), str(v[1]), "-" if v[0] is None else f"{float(v[0]):.6g}") for kk, v in sorted(calls.items()))
    nodes = (Paragraph(question), Paragraph("**Answer.** " + ans + "."),
             Table(("k_d", "verdict", "certified rate"), rows, caption="The verify calls behind the answer"))
    value = {"k_d": k if found else None, "rate": r_at, "below": below, "rate_below": r_below,
             "calls": len(calls), "found": found}
    return Exercise(question, ans, value, "lyapkit.certify.verify.verify, a walk on the grid from a linear estimate",
                    nodes)


def exercise_steady_force(k_p=100, k_e=10000, x_d=Fraction(1, 100), x_e=0, k_v=20):
    """The steady contact force of the 1-DOF stiffness loop, exact and by the k_e >> k_p approximation."""
    from ..control.interaction import steady_state
    from ..control.laws.stiffness_1dof import SYMBOLS, scalar_derivation
    from ..dynamics import load_robot

    vals = {k: sp.Rational(str(Fraction(str(v)))) for k, v in
            (("k_p", k_p), ("k_e", k_e), ("x_d", x_d), ("x_e", x_e), ("k_v", k_v))}
    loop = close_loop(load_robot("one-dof"), "stiffness-1dof", {"Kp": vals["k_p"], "Kv": vals["k_v"]},
                      environment=f"spring:K={vals['k_e']},x={vals['x_e']}", target=[vals["x_d"]])
    st = steady_state(loop)[0]
    F, approx, err = st["F"][0, 0], st["approx"][0, 0], st["error"][0, 0]
    der = scalar_derivation({SYMBOLS[k]: v for k, v in vals.items() if k != "k_v"} | {SYMBOLS["m"]: 1,
                                                                                     SYMBOLS["b"]: 0})
    question = (f"A 1-DOF stiffness loop with k_p = {vals['k_p']}, k_e = {vals['k_e']} touches the spring at "
                f"x_e = {vals['x_e']} with x_d = {vals['x_d']}. What is the steady contact force, and how far is "
                "the approximation f_ss ~ k_p (x_d - x_e) from it?")
    ans = (f"f_ss = k_p k_e (x_d - x_e)/(k_p + k_e) = {F} (= {float(F):.6g}); the approximation gives {approx}, "
           f"an error of {err} (relative {sp.nsimplify(err / F)} = k_p/k_e)")
    nodes = (Paragraph(question), Paragraph("**Answer.** " + ans + "."),
             ChecksTable(tuple(Check(str(s.justification)[:60], s.verdict, str(s.detail))
                               for s in der.steps[1:] if s.verdict is not None),
                         caption="The notes' (2.5)-(2.11), checked at these numbers"))
    return Exercise(question, ans, {"f_ss": F, "approx": approx, "error": err, "x_ss": st["xbar"][0, 0]},
                    "lyapkit.control.interaction.steady_state and stiffness_1dof.scalar_derivation", nodes)


def exercise_wrong_step(path=None):
    """Which step of a written (wrong) derivation fails: lyapkit check_written's first failure."""
    from ..derivation.written import check_written, load_derivation

    from ..derivation.written import sources_folder

    if path is None:
        folder = sources_folder()
        if folder is None:
            return None  # no derivations/ here (a plain install): the exercise is left out
        path = folder / "li-slotine-slides.as-written.toml"
    path = Path(path)
    wd = load_derivation(path)
    res = check_written(wd)
    items = tuple(f"({k}) ${st.lhs} = {st.text}$" + (f" ({st.why})" if st.why else "")
                  for k, st in enumerate(wd.steps, start=1))
    question = f"{wd.title}: which is the first step that does not follow from the one before, and why?"
    ff = res.first_failure
    if ff is None:
        ans, value = "every step holds", None
    elif "step" in ff:
        diag = ff.get("diagnosis") or {}
        rep = diag.get("repair") or {}
        cx = (diag.get("counterexample") or {})
        ans = (f"step {ff['step']} fails: {ff['detail']}"
               + (f" (at {cx.get('point')} this step is {cx.get('this step')}, the previous "
                  f"{cx.get('previous step')})" if cx else "")
               + (f"; {rep.get('text')}" if rep.get("text") else ""))
        value = {"step": ff["step"], "repair": rep.get("text"), "repair_found": rep.get("found")}
    else:
        ans, value = f"the claim '{ff['claim']}' fails: {ff['detail']}", {"claim": ff["claim"]}
    nodes = (Paragraph(question), List(items, ordered=False), Paragraph("**Answer.** " + ans + "."))
    return Exercise(question, ans, value, f"lyapkit.derivation.written.check_written ({path.name})", nodes)


def exercises(robot, *, alpha=5, Lambda=20, force=None, derivation=None, max_calls=8) -> list:
    """The handout's exercises with computed answers.

    Parameters
    ----------
    robot : Manipulator
        The arm of the k_d exercise.
    alpha, Lambda : number
        The rate asked for and Lambda = Lambda I.
    force : dict, optional
        k_p, k_e, x_d, x_e of the steady-force exercise.
    derivation : path, optional
        The written derivation of the failing-step exercise.
    max_calls : int
        Cap on verify calls of the k_d exercise.
    """
    out = [exercise_min_kd(robot, alpha, Lambda, max_calls=max_calls), exercise_steady_force(**(force or {})),
           exercise_wrong_step(derivation)]
    return [e for e in out if e is not None]
