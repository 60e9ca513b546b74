"""Lyapunov analysis of a closed loop: derivations, Q, gain conditions, theorem.

:func:`analyze` checks the closed-loop derivation and the Lyapunov
derivation of the controller's candidate (every step, in the generic
instances and on the concrete robot), evaluates the quadratic forms on the
robot and its gains, derives the gain conditions (per joint when the gains
are diagonal, exactly by LDL^T when they are numbers) and selects the
theorem:

* -Vdot positive definite in z = (e, edot): Lyapunov's direct method
  (uniform asymptotic stability, valid for time-varying loops);
* Vdot <= 0 only, constant q_d: LaSalle's invariance principle, with the
  invariant set {qdot = 0} checked symbolically on the closed loop;
* Vdot <= 0 only, q_d(t): LaSalle does not apply (the loop is time-varying,
  the lecture's point); Barbalat's lemma is the route, its premises are
  not machine-checked, so the verdict is inconclusive.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field

import sympy as sp

from ..control.gains import commute
from ..derivation.backends import Values as _Values
from ..derivation.steps import check_derivation, describe_assumption
from ..derivation.symbols import Kp
from ..verdict import FAILS, HOLDS, INCONCLUSIVE, CheckResult, worst

__all__ = ["LyapunovAnalysis", "Theorem", "AnalysisTools", "analyze", "lyapunov_matrix", "parameter_values", "gravity_vanishes",
           "pd_equilibrium", "equilibrium_counterexample"]


@dataclass(frozen=True)
class Theorem(Mapping):
    """The theorem an analysis concludes with, and whether its premises hold.

    ``kind`` is ``"lyapunov"`` (direct method), ``"lasalle"``, ``"lasalle-n/a"``
    (a set point, but the candidate does not identify the invariant set) or
    ``"barbalat"`` (time-varying, Vdot <= 0 only: not concluded). Reads like
    the JSON record too (``th["name"]``, ``dict(th)``).
    """

    name: str
    kind: str
    statement: str
    verdict: str
    invariant_set: str | None = None
    invariant_verdict: str | None = None
    invariant_counterexample: dict | None = None
    invariant_name: str | None = None

    def to_dict(self) -> dict:
        """JSON-ready record (keys with a value only)."""
        return {k: getattr(self, k) for k in self}

    def __getitem__(self, key):
        if key not in self.__dataclass_fields__ or getattr(self, key) is None:
            raise KeyError(key)
        return getattr(self, key)

    def __iter__(self):
        return (k for k in self.__dataclass_fields__ if getattr(self, k) is not None)

    def __len__(self):
        return sum(1 for _ in self)


@dataclass(frozen=True)
class LyapunovAnalysis:
    """Everything :func:`analyze` found; see the module docstring."""

    loop: object
    candidate: object
    closed_loop: object
    lyapunov: object
    Q: object
    Q_robot: object
    V_matrix: object
    V_matrix_robot: object
    P_L: object
    conditions: tuple
    assumptions: tuple
    hypotheses: tuple
    theorem: dict
    verdict: str
    notes: tuple = field(default=())
    extra: tuple = field(default=())  # further checked derivations (the controller's ``derivations`` hook)

    def _repr_markdown_(self):
        from ..report import render
        from ..report.derive import derive_document

        return render(derive_document(self), "markdown")

    def to_dict(self) -> dict:
        """The JSON record of ``lyapkit derive --format json``."""
        from ..report.derive import derive_dict

        return derive_dict(self)

    @property
    def steps(self):
        return self.closed_loop.steps + self.lyapunov.steps + tuple(st for d in self.extra for st in d.steps)


#: the two inertia assumptions derive can only cite; verify replaces them by the bounds it certifies
D_POSITIVE = ("D(q) > 0 for all q (checked at samples by lyapkit dynamics; certified by lyapkit verify and by lyapkit "
              "dynamics --bounds)")
D_BOUNDED = "d_min I <= D(q) <= d_max I for all q (V decrescent; bounded inertia, not certified by derive)"
#: what LaSalle's global conclusion needs of a V that is not positive definite in z alone
V_UNBOUNDED = "V radially unbounded (K_p > 0, D(q) >= d_min I) for the global LaSalle conclusion"


def _explicit(expr, loop):
    """A matrix expression with the robot's B and the loop's gains substituted, expanded."""
    from ..derivation.backends import evaluate

    mats = {"B": loop.robot.B.tolist()}
    mats.update({name: G.matrix.tolist() for name, G in loop.gains.items()})
    return sp.Matrix(evaluate(expr, _Values(loop.n, mats))).applyfunc(sp.expand)


def parameter_values(robot) -> dict:
    """The robot's numeric parameter values: every claim is decided at these.

    A robot with n <= 3 keeps its parameters as symbols in D, C, g for the
    report; a claim that depends on them (the invariant set of PD, g = 0, a
    friction term of Q) is decided with the values substituted, the same
    values ``verify`` uses for its bounds, so that no two claims see
    different robots. ``--param`` pins a value before this.
    """
    return dict(robot.params)


def _valued(M, robot):
    """A sympy matrix with the robot's parameter values substituted."""
    vals = parameter_values(robot)
    return M.xreplace(vals) if vals and (M.free_symbols & set(vals)) else M


def gravity_vanishes(robot) -> bool:
    """g(q) = 0 for all q at the robot's parameter values (exact).

    Examples
    --------
    >>> import lyapkit as lk
    >>> gravity_vanishes(lk.load_robot("planar2")), gravity_vanishes(lk.load_robot("planar2", params={"g": 0}))
    (False, True)
    """
    R, vals = robot.ring, parameter_values(robot)
    return all(R.reduce(R.subs_params(p, vals)).is_zero() for p in robot.g_poly)


def _limit_box(robot):
    """The joints whose values the model is claimed for only within limits: joint index -> (lower, upper), exact.
    A prismatic joint's limits, and a platform's pose coordinates (its angles are a chart of the workspace box);
    a serial arm's revolute joints are free."""
    return {i: tuple(sp.sympify(v) for v in b.limits)  # safe: the model's limits, already parsed when loaded
            for i, b in enumerate(robot.chain.bodies)
            if (b.kind == "prismatic" or robot.chain.platform is not None) and b.limits is not None}


def pd_equilibrium(loop, q_d=None) -> dict:
    """The equilibrium q* of PD control without gravity compensation.

    Solves K_p (q* - q_d) + g(q*) = 0 at the robot's parameter values, by
    fixed-point iteration (a contraction when K_p > k_g). When g(q_d) = 0
    exactly, q* = q_d exactly (no iteration): the loop settles at its target.

    Parameters
    ----------
    loop : ClosedLoop
        A PD loop with numeric K_p.
    q_d : sequence of float, optional
        The set point (default 0; for a prismatic joint, and a platform's pose coordinates, the middle of
        their limits, where the model is claimed to hold).

    Returns
    -------
    dict
        ``{"q_d": [...], "q_star": [...], "at_target": bool}``.

    Examples
    --------
    >>> import lyapkit as lk
    >>> from lyapkit.control import close_loop
    >>> flat = lk.load_robot("planar2", params={"g": 0})
    >>> pd_equilibrium(close_loop(flat, "pd", {"Kp": "100", "Kd": "20"}))
    {'q_d': [0.0, 0.0], 'q_star': [0.0, 0.0], 'at_target': True}
    """
    import numpy as np
    from fractions import Fraction

    robot = loop.robot
    n = robot.n
    if q_d is None:  # 0, or the middle of the joint limits (a prismatic joint; a platform's workspace box)
        box = _limit_box(robot)
        exact_qd = [(box[i][0] + box[i][1]) / 2 if i in box else sp.Integer(0) for i in range(n)]
        qd0 = [float(x) for x in exact_qd]
    else:
        exact_qd = None
        qd0 = [float(x) for x in q_d]
    point = None  # g(q_d) = 0 decided exactly where q_d is exact: revolute angles 0, rational prismatic values
    if exact_qd is not None or all(x == 0 for x in qd0):
        vals = exact_qd or [sp.Integer(0)] * n
        if all(v.is_Rational and (k != "revolute" or v == 0) for v, k in zip(vals, robot.kinds)):
            point = [(Fraction(1), Fraction(0)) if k == "revolute" else Fraction(int(v.p), int(v.q))
                     for v, k in zip(vals, robot.kinds)]
    if point is not None:
        g0 = [robot.ring.evaluate(p, point, None, None, robot.params) for p in robot.g_poly]
        if all(v == 0 for v in g0):
            return {"q_d": qd0, "q_star": list(qd0), "at_target": True}
    Kp = np.array(loop.gains["K_p"].matrix.tolist(), dtype=float)
    target = np.array(qd0)
    q = target.copy()
    zero = [0] * n
    g_rows = [[p] for p in robot.g_poly]

    def gravity(q):  # g alone, exactly at the floats' cos and sin, rounded once (robot.evaluate would also
        # evaluate D and C: 97 ms a call on the Panda, where g alone takes a few)
        pts, qd_, _ = robot.state_point(q, zero, None)
        return robot.eval_polys(g_rows, pts, qd_, None)[:, 0]

    for _ in range(200):
        g = gravity(q)
        q_new = target - np.linalg.solve(Kp, g)
        if np.max(np.abs(q_new - q)) < 1e-12:
            q = q_new
            break
        q = q_new
    q_star = [round(float(x), 9) for x in q]
    return {"q_d": qd0, "q_star": q_star, "at_target": bool(np.max(np.abs(q - target)) < 1e-12)}


def equilibrium_counterexample(loop, q_d=None):
    """The counterexample to "e -> 0" of PD without gravity compensation, or None.

    The loop's unique equilibrium (K_p > k_g) refutes convergence to q_d
    only when it differs from q_d: an equilibrium equal to the target is
    not a counterexample, and None is returned.

    Examples
    --------
    >>> import lyapkit as lk
    >>> from lyapkit.control import close_loop
    >>> gains = {"Kp": "100", "Kd": "20"}
    >>> equilibrium_counterexample(close_loop(lk.load_robot("planar2", params={"g": 0}), "pd", gains)) is None
    True
    >>> cx = equilibrium_counterexample(close_loop(lk.load_robot("planar2"), "pd", gains))
    >>> cx["equilibrium"]["q_star"] != cx["equilibrium"]["q_d"]
    True
    """
    eq = pd_equilibrium(loop, q_d)
    if eq["at_target"]:
        return None
    outside = [i + 1 for i, (lo, hi) in sorted(_limit_box(loop.robot).items())
               if not float(lo) <= eq["q_star"][i] <= float(hi)]
    if outside:
        return {"equilibrium": {"q_d": eq["q_d"], "q_star": eq["q_star"]},
                "meaning": "q_d is not an equilibrium (gravity is not compensated); the model's equilibrium q* "
                           f"is outside the limits of joint(s) {', '.join(map(str, outside))}, where the model is "
                           "not claimed to hold"}
    return {"equilibrium": {"q_d": eq["q_d"], "q_star": eq["q_star"]},
            "meaning": "the loop settles here, not at q_d (gravity is not compensated)"}


def _positivity(expr, robot):
    """Decide expr > 0 from the symbols' signs (gains > 0, friction >= 0): True, False or None."""
    nonneg = {s: sp.Symbol(s.name, nonnegative=True) for s in expr.free_symbols if not s.is_positive}
    fric = {s for b in robot.B.diagonal() for s in sp.sympify(b).free_symbols}  # safe: model expressions
    e2 = expr.xreplace({s: t for s, t in nonneg.items() if s in fric})
    verdict = True if e2.is_positive else (False if e2.is_nonpositive else None)
    return sp.factor(e2), verdict


def _at_ones(expr):
    """Counterexample values: every symbol set to 1 (gains 1, friction 1)."""
    pt = {s: 1 for s in expr.free_symbols}
    return {"at": {str(k): 1 for k in pt}, "value": str(expr.subs(pt))}


def _decided(name, M):
    """M > 0 decided exactly where it can be: not symmetric fails; numbers by LDL^T. None when symbolic."""
    from ..exact import ldl

    if M != M.T:
        i, j = next((i, j) for i in range(M.rows) for j in range(M.cols) if M[i, j] != M[j, i])
        return CheckResult(f"{name} > 0", FAILS, f"{name} is not symmetric (entry ({i + 1}, {j + 1}) = {M[i, j]}, "
                           f"entry ({j + 1}, {i + 1}) = {M[j, i]}): the gains do not have the structure the "
                           "quadratic form needs", "exact identity",
                           counterexample={"entry": (i + 1, j + 1), "value": str(M[i, j]), "transposed": str(M[j, i])})
    if M.free_symbols:
        return None
    res = ldl(M)
    if res.positive_definite:
        return CheckResult(f"{name} > 0", HOLDS, f"exact LDL^T, pivots {', '.join(str(p) for p in res.pivots)}",
                           "exact LDL^T")
    k = res.failing_index
    return CheckResult(f"{name} > 0", FAILS, f"LDL^T pivot {k + 1} = {res.pivots[k]} <= 0; "
                       f"z = {[str(x) for x in res.witness]} gives z^T {name} z <= 0", "exact LDL^T",
                       counterexample={"z": [str(x) for x in res.witness]})


def _matrix_conditions(name, M, robot, diagonal, blocks=True):
    """Conditions for M > 0: exact LDL^T (numbers) or per-joint minors (decoupled symbols).

    ``blocks``: M is a 2n x 2n form in z = (e, edot) whose joint i couples entries i and n + i
    (per-joint 2 x 2 minors); otherwise M is n x n and joint i is its entry (i, i).
    """
    n2 = M.shape[0]
    decided = _decided(name, M)
    if decided is not None:
        return [decided]
    if not diagonal:
        return [CheckResult(f"{name} > 0", INCONCLUSIVE,
                            f"{name} couples the joints symbolically; give numeric gains to decide it exactly",
                            "not decided")]
    if not blocks:
        if not M.is_diagonal():
            return [CheckResult(f"{name} > 0", INCONCLUSIVE, f"{name} couples the joints; give numeric gains to "
                                "decide it exactly", "not decided")]
        out = []
        for i in range(n2):
            f, pos = _positivity(sp.expand(M[i, i]), robot)
            verdict = HOLDS if pos else (FAILS if pos is False else INCONCLUSIVE)
            detail = {True: "positive for positive gains and B >= 0",
                      False: "never positive for positive gains and B >= 0",
                      None: "sign not implied by the gain signs alone"}[pos]
            out.append(CheckResult(f"{name} joint {i + 1}: {math_text(f)} > 0", verdict, detail, "signs of the gains",
                                   counterexample=_at_ones(f) if pos is False else None))
        return out
    n = n2 // 2
    coupled = [(a, b) for a in range(n2) for b in range(n2) if M[a, b] != 0 and a % n != b % n]
    if coupled:
        return [CheckResult(f"{name} > 0", INCONCLUSIVE, f"{name} couples the joints (entry {coupled[0]}); give "
                            "numeric gains to decide it exactly", "not decided")]
    out = []
    for i in range(n):
        blk = sp.Matrix([[M[i, i], M[i, n + i]], [M[n + i, i], M[n + i, n + i]]])
        for label, minor in (("leading minor 1", blk[0, 0]), ("determinant", blk.det())):
            f, pos = _positivity(sp.expand(minor), robot)
            verdict = HOLDS if pos else (FAILS if pos is False else INCONCLUSIVE)
            detail = {True: "positive for positive gains and B >= 0",
                      False: "never positive for positive gains and B >= 0",
                      None: "sign not implied by the gain signs alone"}[pos]
            out.append(CheckResult(f"{name} joint {i + 1}: {label} {math_text(f)} > 0", verdict, detail,
                                   "Sylvester's criterion", counterexample=_at_ones(f) if pos is False else None))
    return out


def math_text(expr) -> str:
    """An expression as readers write it: kd1 lambda1^2, not kd1*lambda1**2 (the report's plain-text printer)."""
    text = sp.sstr(expr)
    return text.replace("**", "^").replace("*", " ")


def _gain_condition(name, M, assumed_commuting=False):
    """M > 0 for a gain (product): exact LDL^T for numbers, entry signs for diagonal symbols."""
    if M != M.T and assumed_commuting:
        return CheckResult(f"{name} > 0", INCONCLUSIVE, "symbolic gains assumed to commute (then the product "
                           "is symmetric); its definiteness is not decided symbolically", "assumed")
    decided = _decided(name, M)
    if decided is not None:
        return decided
    if M.is_diagonal():
        signs = [sp.sympify(x) for x in M.diagonal()]  # safe: sympy matrix entries
        if all(x.is_positive for x in signs):
            return CheckResult(f"{name} > 0", HOLDS, "diagonal with positive entries", "signs of the gains")
        bad = next((k for k, x in enumerate(signs) if x.is_nonpositive), None)
        if bad is not None:
            return CheckResult(f"{name} > 0", FAILS, f"diagonal entry {bad + 1} = {signs[bad]} is never positive",
                               "signs of the gains", counterexample={"entry": bad + 1, **_at_ones(signs[bad])})
    return CheckResult(f"{name} > 0", INCONCLUSIVE, "symbolic coupled gains: assumed by their structure, "
                       "give numbers to decide", "assumed")


def lyapunov_matrix(loop, Q=None):
    """P_L with A^T P_L + P_L A = -Q_L for the computed-torque error dynamics.

    A = [[0, I], [-K_p, -K_v]] in z = (e, edot); Q_L = I by default. Solved
    per joint when the gains are diagonal (symbolically), by an exact linear
    solve when they are numbers; None for coupled symbolic gains.

    Returns
    -------
    (P, A, Q) sympy matrices, or None.
    """
    n = loop.n
    KpM, KvM = loop.gains["K_p"].matrix, loop.gains["K_v"].matrix
    A = sp.BlockMatrix([[sp.zeros(n), sp.eye(n)], [-KpM, -KvM]]).as_explicit()
    Q = sp.eye(2 * n) if Q is None else Q
    diag = all(loop.gains[g].structure in ("scalar", "diagonal") for g in ("K_p", "K_v"))
    if not diag and (KpM.free_symbols or KvM.free_symbols):
        return None
    Ps = sp.Matrix(2 * n, 2 * n, lambda i, j: sp.Symbol(f"_p{min(i, j)}_{max(i, j)}"))
    if diag:
        P = sp.zeros(2 * n)
        for i in range(n):
            idx = [i, n + i]
            Ai = A.extract(idx, idx)
            Qi = Q.extract(idx, idx)
            Pi = Ps.extract(idx, idx)
            sols = sp.solve(list(Ai.T * Pi + Pi * Ai + Qi), list(Pi.free_symbols), dict=True)
            if not sols:
                return None
            sol = sols[0]
            Pi = Pi.xreplace(sol).applyfunc(sp.factor)
            for a in range(2):
                for b in range(2):
                    P[idx[a], idx[b]] = Pi[a, b]
    else:
        eqs = list(A.T * Ps + Ps * A + Q)
        sols = sp.solve(eqs, list(Ps.free_symbols), dict=True)
        if not sols:
            return None
        sol = sols[0]
        P = Ps.xreplace(sol)
    return P, A, Q


class AnalysisTools:
    """What a controller's analysis hooks get: the loop, the candidate and the generic deciders."""

    def __init__(self, loop, candidate):
        self.loop, self.candidate, self.robot = loop, candidate, loop.robot
        self.diagonal = all(G.structure in ("scalar", "diagonal") for G in loop.gains.values())
        self.hypotheses = []  # what a hook cannot prove and the analysis lists as assumed

    def explicit(self, expr):
        """A matrix expression with the robot's B and the loop's gains substituted, expanded."""
        return _explicit(expr, self.loop)

    def valued(self, M):
        """M at the robot's parameter values (symbols without a value stay)."""
        return _valued(M, self.robot)

    def matrix_conditions(self, name, M, blocks=True):
        """Conditions for M > 0: exact LDL^T (numbers) or per-joint minors (decoupled symbols)."""
        return _matrix_conditions(name, _valued(M, self.robot), self.robot, self.diagonal, blocks)

    def gain_condition(self, name, M, assumed_commuting=False):
        """M > 0 for a gain (product): exact LDL^T for numbers, entry signs for diagonal symbols."""
        return _gain_condition(name, M, assumed_commuting)

    def commute(self, a, b):
        """Whether gains a and b commute: True, False or None (unknown, symbolic)."""
        return commute(self.loop.gains[a], self.loop.gains[b])

    def lyapunov_matrix(self):
        """(P_L, A, Q_L) of the computed-torque error dynamics, or None (see :func:`lyapunov_matrix`)."""
        return lyapunov_matrix(self.loop)

    def gravity_vanishes(self):
        return gravity_vanishes(self.robot)


def _default_forms(t):
    """Q of the candidate on the robot, and Q > 0 when the candidate can be definite."""
    cand = t.candidate
    if cand.Q is None:
        return {}
    Q_robot = t.explicit(cand.Q)
    return {"Q_robot": Q_robot, "conditions": t.matrix_conditions("Q", Q_robot) if cand.definite else []}


def _quadratic_form(loop, cand):
    """V = w^T V_matrix w checked as an exact identity (it is what concludes V > 0 from the matrix)."""
    from ..derivation.steps import Derivation, Step

    if cand.V_matrix is None or cand.V_vector is None:
        return None
    w = cand.V_vector
    d = Derivation("V as a quadratic form", (Step(cand.V, "the candidate", kind="given", lhs="V"),
                                              Step(w.T * cand.V_matrix * w, "V = w^T M_V w", cand.V_uses, lhs="V")),
                   loop.controller.law)
    checked = check_derivation(d, structures=loop.structures(), setpoint=loop.setpoint, loop=loop)
    step = checked.steps[-1]
    return CheckResult("V = w^T M_V w (the matrix that decides V > 0)", step.verdict, step.detail,
                       "exact identity", counterexample=step.counterexample)


def analyze(loop, candidate=None) -> LyapunovAnalysis:
    """Check the derivations of a closed loop and conclude what they prove.

    The controller's hooks (:mod:`lyapkit.control.controllers`) supply its
    quadratic forms and gain conditions; everything else is generic.
    """
    ctrl = loop.controller
    cand = ctrl.candidate(candidate)
    structs = loop.structures()
    cl = check_derivation(ctrl.closed_loop_derivation(), structures=structs, setpoint=loop.setpoint, loop=loop)
    ly = check_derivation(ctrl.lyapunov_derivation(candidate), structures=structs, setpoint=loop.setpoint, loop=loop)
    robot = loop.robot
    tools = AnalysisTools(loop, cand)
    forms = (ctrl.analysis_forms or _default_forms)(tools)
    conditions, notes, hypotheses = list(forms.get("conditions", [])), [], []
    P_L, Q_robot, V_robot = forms.get("P_L"), forms.get("Q_robot"), forms.get("V_robot")
    qf = _quadratic_form(loop, cand)
    if qf is not None:
        conditions.append(qf)
    if not cand.definite and "K_d" in loop.gains and "K_d" not in ctrl.task_gains:
        # Vdot = -qdot^T (B + K_d) qdot (or r^T ... r): zero only where qdot (r) = 0 iff B + K_d > 0
        conditions += tools.matrix_conditions("B + K_d (Vdot = 0 only at zero velocity)",
                                              robot.B + loop.gains["K_d"].matrix, blocks=False)
    if ctrl.analysis_conditions is not None:
        conditions += list(ctrl.analysis_conditions(tools))
    # hypotheses: cited commutations of symbolic gains that the structure does not imply
    for st in ly.steps:
        for u in st.uses:
            if u.startswith("commute:"):
                a, b = u[8:].split(",")
                c = commute(loop.gains[a], loop.gains[b])
                text = describe_assumption(u)
                if c is None and text not in hypotheses:
                    hypotheses.append(f"{text} (assumed: the gains are symbolic and not known to commute)")
                elif c is False:
                    notes.append(f"{text} is false for these gains: the step that needs it fails")
    extra = tuple(ctrl.derivations(tools)) if ctrl.derivations is not None else ()
    invariant = ctrl.invariant_set(tools) if ctrl.invariant_set is not None else None
    theorem = _theorem(loop, cand, ly, conditions, cl, invariant, tools, extra)
    hypotheses += [h for h in tools.hypotheses if h not in hypotheses]
    assumptions = []
    for st in cl.steps + ly.steps + tuple(st for d in extra for st in d.steps):
        for u in st.uses:
            t = describe_assumption(u)
            if t not in assumptions:
                assumptions.append(t)
    for G in loop.gains.values():  # what a symbolic gain's structure assumes (e.g. positive diagonal entries)
        for rec in (() if G.numeric else G.assumptions):
            if rec not in assumptions:
                assumptions.append(rec)
    assumptions += ["B = diag(b_i) >= 0 (viscous friction)", "J = Jm G^2 constant (rotor inertia folded into D)",
                    D_POSITIVE]
    if loop.setpoint and not cand.definite:
        assumptions.append(V_UNBOUNDED)
    if not loop.setpoint:
        assumptions.append("x_d(t) twice differentiable, with x_d, xdot_d, xddot_d bounded" if loop.task is not None
                           else "q_d(t) twice differentiable, with q_d, qdot_d, qddot_d bounded")
        if theorem.kind == "lyapunov":
            assumptions.append(D_BOUNDED)
    verdicts = [s.verdict for s in cl.steps[1:] + ly.steps[1:]] + [c.verdict for c in conditions] + [theorem["verdict"]]
    verdicts += [s.verdict for d in extra for s in d.steps if s.kind != "given"]
    return LyapunovAnalysis(loop, cand, cl, ly, cand.Q, Q_robot, cand.V_matrix, V_robot, P_L, tuple(conditions),
                            tuple(assumptions), tuple(hypotheses), theorem, worst(verdicts), tuple(notes), extra)


def _theorem(loop, cand, ly, conditions, cl=None, invariant=None, tools=None, extra=()):
    rests_on = [s.verdict for s in ly.steps[1:]] + [s.verdict for s in (cl.steps[1:] if cl else ())]
    rests_on += [c.verdict for c in conditions]
    if loop.controller.theorem is not None and tools is not None:
        rests_on += [s.verdict for d in extra for s in d.steps if s.kind != "given"]
        name, kind, statement = loop.controller.theorem(tools)
        return Theorem(name, kind, statement, worst(rests_on))
    if cand.definite:
        verdict = worst(rests_on)
        return Theorem("Lyapunov's direct method", "lyapunov",
                       "V is positive definite and decrescent and -Vdot = z^T Q z is positive definite: "
                       "z = (e, edot) = 0 is uniformly (exponentially) asymptotically stable; valid for "
                       "time-varying loops, no LaSalle argument needed", verdict)
    if loop.setpoint and invariant is not None:  # the controller's own LaSalle step
        inv, statement = invariant
        return Theorem("LaSalle's invariance principle", "lasalle", statement, worst(rests_on + [inv.verdict]),
                       invariant_set=inv.detail, invariant_verdict=inv.verdict,
                       invariant_counterexample=inv.counterexample or None, invariant_name=inv.name)
    if loop.setpoint:
        if "K_p" not in loop.gains:
            return Theorem("LaSalle's invariance principle (not applicable here)", "lasalle-n/a",
                           "Vdot <= 0 only; this candidate does not say what the invariant set is", INCONCLUSIVE)
        inv = _invariant_set(loop)
        verdict = worst(rests_on + [inv.verdict])
        return Theorem("LaSalle's invariance principle", "lasalle",
                       "autonomous loop (constant q_d), Vdot = -qdot^T (B + K_d) qdot <= 0; the largest "
                       "invariant set in {Vdot = 0} is examined on the closed loop", verdict,
                       invariant_set=inv.detail, invariant_verdict=inv.verdict,
                       invariant_counterexample=inv.counterexample or None)
    return Theorem("not concluded (Barbalat's lemma is the route)", "barbalat",
                   "Vdot <= 0 only, and the loop is time-varying (q_d(t)): LaSalle's invariance principle does not "
                   "apply. Barbalat's lemma (V bounded below, Vdot <= 0, Vddot bounded) gives Vdot -> 0, hence the "
                   "velocity error in Vdot tends to 0 (for Li-Slotine r -> 0, so e, edot -> 0); its premises "
                   "(bounded q_d derivatives and D) are not machine-checked here", INCONCLUSIVE)


def _invariant_set(loop):
    """With qdot = 0 (so qddot = 0) the closed loop forces e = 0 exactly when its residual is K_p e.

    Decided at the robot's parameter values (:func:`parameter_values`), like
    every other claim; gains and any parameter without a value stay
    symbols, so "holds" means for all of them. "Fails" needs a point: a
    q_d (and values of the remaining symbols) at which q = q_d, qdot = 0 is
    not an equilibrium.
    """
    import math
    import random
    from fractions import Fraction

    from ..derivation.backends import evaluate
    from ..derivation.symbols import e as e_sym

    ctrl = loop.controller
    robot = loop.robot
    n = loop.n
    be = loop.backend(("setpoint",) if loop.setpoint else ())  # constant q_d: qdot_d = qddot_d = 0
    R = be.ring
    res = evaluate(ctrl.closed_loop[-1].expr, be)
    KpE = evaluate(Kp * e_sym, be)
    zero = {f"qd{i + 1}": 0 for i in range(n)} | {f"qdd{i + 1}": 0 for i in range(n)}
    diff = [be.at_values(res[i][0].subs(zero) - KpE[i][0]) for i in range(n)]
    if all(d.is_zero() for d in diff):
        valued = "" if all(R.reduce(res[i][0].subs(zero) - KpE[i][0]).is_zero() for i in range(n)) else \
            " (at the robot's parameter values)"
        return CheckResult("invariant set", HOLDS,
                           f"qdot = 0 reduces the closed loop to K_p e = 0{valued}, so e = 0 (K_p nonsingular): "
                           "the invariant set is {e = 0, qdot = 0}", "exact identity")
    extra = [R.compact(d) for d in diff]
    reduced = f"qdot = 0 reduces the closed loop to K_p e + G = 0, G = ({', '.join(math_text(x) for x in extra)})"
    # at e = 0, i.e. q = q_d: G must vanish for q_d to be an equilibrium
    gens = list(R.ctx.gens())
    syms = R.params + R.extra
    offset = len(gens) - len(syms)
    raw = {offset + k for k, s_ in enumerate(syms) if s_ in robot.q}
    for i in range(n):
        qd_sym = sp.Symbol(f"q_d{i + 1}", real=True)
        if qd_sym in syms:
            k = offset + syms.index(qd_sym)
            gens[k] = R.gen(robot.q[i]) if robot.kinds[i] == "revolute" else R.var(i)
    at_target = [R.reduce(d.compose(*gens, ctx=R.ctx)) for d in diff]
    if all(d.is_zero() for d in at_target):
        return CheckResult("invariant set", INCONCLUSIVE,
                           f"{reduced}; G vanishes at e = 0, whether it forces e = 0 is not "
                           "decided here", "not decided")
    if any(d.degrees()[k] > 0 for d in at_target for k in raw):  # a zero entry's degrees are -1
        return CheckResult("invariant set", INCONCLUSIVE,
                           f"{reduced}; G depends on the joint angles themselves, not only on their "
                           "sines and cosines: not decided here", "not decided")
    rng = random.Random(5)
    used = {s_ for k, s_ in enumerate(syms) if any(d.degrees()[offset + k] > 0 for d in at_target)}
    # the points q_d are drawn where the model is claimed to hold: a prismatic joint within its limits, a
    # platform's pose coordinates within its workspace box (its angles as tan(q / 2) of an angle inside), a
    # serial arm's revolute joints anywhere (t = tan(q_d / 2) in [-3/2, 3/2])
    boxed = {i: (float(lo), float(hi)) for i, (lo, hi) in _limit_box(robot).items()}

    def draw(i, k):
        if i not in boxed:
            return Fraction(rng.randint(-6, 6), 4)
        lo, hi = boxed[i]
        x = lo + (hi - lo) * rng.randint(1, 7) / 8  # well inside: an eighth of the range from either end
        return Fraction(math.tan(x / 2) if k == "revolute" else x).limit_denominator(10**6)

    for _ in range(20):
        ts = [draw(i, k) for i, k in enumerate(robot.kinds)]
        pts = [((1 - t * t) / (1 + t * t), 2 * t / (1 + t * t)) if k == "revolute" else t
               for t, k in zip(ts, robot.kinds)]
        vals = {s_: Fraction(0) for s_ in syms} | parameter_values(robot)
        for s_ in used - set(parameter_values(robot)):
            vals[s_] = Fraction(rng.randint(1, 9), rng.randint(1, 3))  # gains (positive), unvalued parameters
        resid = [R.evaluate(d, pts, None, None, vals) for d in at_target]
        if any(v != 0 for v in resid):
            break
    else:
        return CheckResult("invariant set", INCONCLUSIVE,
                           f"{reduced}; G is not identically zero at e = 0 but no point was found "
                           "where it is non-zero", "not decided")
    point = {f"q_d{i + 1}": (round(2 * math.atan(float(t)), 6) if k == "revolute" else str(t))
             for i, (t, k) in enumerate(zip(ts, robot.kinds))}
    gain_syms = loop.gain_symbols()
    point.update({s_.name: str(vals[s_]) for s_ in sorted(used - gain_syms, key=str)
                  if s_ not in parameter_values(robot)})
    point.update(loop.gain_entries({s_: sp.Rational(vals[s_].numerator, vals[s_].denominator)
                                    for s_ in used & gain_syms}))
    return CheckResult("invariant set", FAILS,
                       f"{reduced}; at e = 0 G does not vanish, so q_d is not even an equilibrium: "
                       "the loop settles where K_p e balances it (shifted by gravity), not at q_d",
                       "exact identity",
                       counterexample={"value": [str(v) for v in resid], "point": point,
                                       "meaning": "at q = q_d with qdot = 0 the closed loop is not at rest"})
