"""The derivation report: closed loop, V, Vdot step by step, Q, conditions, theorem."""

from __future__ import annotations

import sympy as sp

from ..control.gains import gain_symbol_name
from ..derivation.steps import describe_assumption
from ..verdict import format_counterexample
from .document import Check, ChecksTable, Document, Equation, List, Paragraph, Section, Table

__all__ = ["derive_document", "derive_dict"]

_MARK = {"holds": "✓", "fails": "✗", "inconclusive": "?", None: "·"}


def _first_failure(a) -> str:
    """The first step or condition that is not established, in a few words."""
    for st in a.steps[1:]:
        if st.kind != "given" and st.verdict != "holds":
            return f"the step '{st.justification}' {'fails' if st.verdict == 'fails' else 'is not established'}"
    for c in a.conditions:
        if c.verdict != "holds":
            return f"{c.name} {'fails' if c.verdict == 'fails' else 'is not decided'}"
    if a.theorem.get("invariant_verdict") not in (None, "holds"):
        return "the invariant-set claim " + ("fails" if a.theorem["invariant_verdict"] == "fails" else "is not decided")
    return "its premises are not machine-checked here"


def _step_nodes(deriv):
    nodes = []
    for k, st in enumerate(deriv.steps):
        nodes.append(Equation(st.lhs or " ", st.expr, relation="≈" if st.kind == "approx" else "=",
                              label=str(k + 1)))
    for k, st in enumerate(deriv.steps):  # the starts and definitions are given, not checked
        if k == 0 or st.kind == "given":
            nodes.append(Paragraph(f"({k + 1}) {st.justification} (given)."))
    checks = tuple(Check(f"({k + 1}) {st.justification}", st.verdict or "inconclusive",
                         st.detail + _cx_text(st.counterexample)
                         + (f"; uses: {', '.join(describe_assumption(u) for u in st.uses)}" if st.uses else ""))
                   for k, st in enumerate(deriv.steps) if k > 0 and st.kind != "given")
    nodes.append(ChecksTable(checks))
    return nodes


def _cx_text(cx):
    """'; counterexample: ...' in the user's terms, or nothing."""
    text = format_counterexample(cx)
    return f"; counterexample: {text}" if text else ""


def _gain_rows(loop):
    rows = []
    for name, G in loop.gains.items():
        val = G.matrix if G.numeric else ("symbolic " + G.structure)
        rows.append((gain_symbol_name(name), G.structure, val if isinstance(val, str) else sp.sstr(val.tolist()),
                     "; ".join(G.assumptions) or ("exact numbers" if G.numeric else "")))
    return tuple(rows)


def _small(M):
    return M is not None and M.shape[0] <= 6


def derive_document(analysis) -> Document:
    """Build the report of :func:`lyapkit.lyapunov.analyze`."""
    a = analysis
    loop = a.loop
    ctrl = loop.controller
    robot = loop.robot
    traj = "constant set-point q_d" if loop.setpoint else "a twice-differentiable trajectory q_d(t)"
    if loop.task is not None:
        var = "x_d" if ctrl.target == "x" else "q_d"
        traj = f"a constant set point {var}" + (f" = ({', '.join(map(str, loop.target))})"
                                               if loop.target is not None else "")
    intro = Section("Controller", (
        Paragraph(f"{ctrl.title} on {robot.name} ({robot.n} joints), tracking {traj}."),
        *_task_nodes(loop),
        Equation("u", ctrl.law),
        Table(("gain", "structure", "value", "recorded"), _gain_rows(loop)),
        *([Paragraph("The Coriolis matrix is the hand-derived one given with --coriolis, "
                     "not the Christoffel C of the model.")] if loop.C_user is not None else []),
    ))
    closed = Section("Closed-loop error dynamics", (
        Paragraph("The plant D qddot + C qdot + B qdot + g = u with the law substituted, reduced step by step; "
                  "every step is an exact identity checked in generic instances (symbolic entries with the "
                  "cited structure, n = 1..3, and exact rational probes at n = 4, 5) and on the robot."),
        *_step_nodes(a.closed_loop),
        Paragraph(f"Error dynamics: {ctrl.error_dynamics}."),
    ))
    lyap_nodes = [Paragraph(f"Candidate: {a.candidate.description}.")]
    if a.V_matrix is not None and a.candidate.show_V_matrix:
        lyap_nodes.append(Paragraph("In w = (edot, e) the candidate is V = w^T M_V w with"))
        lyap_nodes.append(Equation("M_V", a.V_matrix))
    lyap_nodes += _step_nodes(a.lyapunov)
    lyap = Section("Lyapunov function and its derivative", tuple(lyap_nodes))
    extra = tuple(Section(d.title, tuple(_step_nodes(d))) for d in a.extra)
    res = []
    if a.Q is not None:
        res.append(Paragraph("Vdot = -z^T Q z with z = (e, edot):"))
        res.append(Equation("Q", a.Q))
    if _small(a.Q_robot):
        res.append(Equation(f"Q ({robot.name})", a.Q_robot))
    if a.P_L is not None and _small(a.P_L):
        res.append(Equation("P_L", a.P_L))
    if a.conditions:
        res.append(ChecksTable(tuple(Check(c.name, c.verdict, c.detail + _cx_text(c.counterexample))
                                     for c in a.conditions)))
    res.append(Paragraph("Assumptions the argument rests on:"))
    res.append(List(tuple(a.assumptions)))
    if a.hypotheses:
        res.append(Paragraph("Not proven, assumed:"))
        res.append(List(tuple(a.hypotheses)))
    if a.notes:
        res.append(List(tuple(a.notes)))
    th = a.theorem
    invariant = ((f" Invariant set: {th['invariant_set']}." if th.get("invariant_set") else "")
                 + (f" Counterexample: {format_counterexample(th['invariant_counterexample'])}."
                    if th.get("invariant_counterexample") else ""))
    if th["verdict"] == "holds":
        res.append(Paragraph(f"Theorem: {th['name']}. {th['statement']}.{invariant}"))
    else:  # what failed first, then what the theorem would have concluded
        res.append(Paragraph(f"Theorem: {th['name']}: not established ({th['verdict']}): {_first_failure(a)}."
                             f"{invariant} Had its premises held: {th['statement']}."))
    res.append(Paragraph(f"Verdict: {_MARK[a.verdict]} {a.verdict}."))
    return Document(f"Derivation: {ctrl.name} on {robot.name}", (intro, closed, lyap, *extra,
                                                                  Section("Result", tuple(res))))


def _task_nodes(loop):
    """The task space (coordinates, singularities) and the environment of an interaction loop."""
    if loop.task is None:
        return []
    sing = loop.task.singularities()
    where = (f"J is singular where {sing['where']}" if sing.get("kind") == "det"
             else f"smallest singular value of J seen {sing.get('min', float('nan')):.3g} over "
                  f"{sing.get('samples')} configurations")
    env = loop.environment
    env_text = (env.describe() if env is not None else
                "a symbolic spring F_e = K_e (x - x_e) + B_e xdot (give --environment for a concrete one)")
    return [Paragraph(f"Task space: {loop.task.describe()}; {where}."),
            Paragraph(f"Environment: {env_text}. The analysis uses the bilateral spring (the notes' model)"
                      + ("; the wall is unilateral in simulation." if env is not None and env.unilateral else "."))]


def _flat(M):
    """One-line text of a (block) matrix expression."""
    if isinstance(M, sp.BlockMatrix):
        return str(M.blocks.tolist())
    return str(M)


def derive_dict(analysis) -> dict:
    """JSON form of a derivation (stable keys, see README)."""
    a = analysis
    loop = a.loop
    steps = []
    for part, d in (("closed_loop", a.closed_loop), ("lyapunov", a.lyapunov), *(("extra", d) for d in a.extra)):
        for st in d.steps:
            rec = st.to_dict()
            rec["part"] = part
            if st.kind == "given":
                rec["verdict"] = "given"
            steps.append(rec)
    ly = a.lyapunov.steps
    return {
        "controller": loop.controller.name,
        "robot": loop.robot.name,
        "n": loop.n,
        "trajectory": "setpoint" if loop.setpoint else "tracking",
        "candidate": a.candidate.name,
        "gains": {gain_symbol_name(k): {"structure": G.structure, "numeric": G.numeric,
                                        "value": str(G.matrix.tolist())} for k, G in loop.gains.items()},
        "law": str(loop.controller.law),
        "error_dynamics": loop.controller.error_dynamics,
        "steps": steps,
        "V": str(ly[0].expr),
        "Vdot": str(ly[-1].expr),
        "Q": None if a.Q is None else _flat(a.Q),
        "Q_robot": None if a.Q_robot is None else [[str(x) for x in row] for row in a.Q_robot.tolist()],
        "P_L": None if a.P_L is None else [[str(x) for x in row] for row in a.P_L.tolist()],
        "conditions": [c.to_dict() for c in a.conditions],
        "assumptions": list(a.assumptions),
        "hypotheses": list(a.hypotheses),
        "theorem": a.theorem.to_dict(),
        "verdict": a.verdict,
        "task": None if loop.task is None else {"coords": list(loop.task.coords), "describe": loop.task.describe()},
        "environment": None if loop.environment is None else loop.environment.to_dict(),
        "target": None if loop.target is None else [str(v) for v in loop.target],
    }
