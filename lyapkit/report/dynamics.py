"""The dynamics report: D, C, g of a robot and its structural checks."""

from __future__ import annotations

import sympy as sp

from ..verdict import worst
from .document import Check, ChecksTable, Document, Equation, List, Paragraph, Section, Table

__all__ = ["dynamics_document", "dynamics_dict"]

# Robots with more joints than this get D and C printed entry by entry.
_WHOLE_MATRIX_MAX_N = 3


def _matrix_nodes(name, M, symmetric=False):
    """One equation for a small matrix, entry by entry for a wide one (upper triangle if symmetric)."""
    widest = max((len(str(e)) for e in M), default=0)
    if M.shape[0] <= _WHOLE_MATRIX_MAX_N and M.shape[1] <= _WHOLE_MATRIX_MAX_N and widest * M.shape[1] <= 80:
        return [Equation(name, M)]
    out = []
    for i in range(M.shape[0]):
        for j in range(M.shape[1]):
            if symmetric and j < i:
                continue
            if M[i, j] != 0:
                label = f"{name}[{i + 1},{j + 1}]" if M.shape[1] > 1 else f"{name}[{i + 1}]"
                out.append(Equation(label, M[i, j]))
    return out or [Equation(name, sp.Integer(0))]


def dynamics_document(robot, checks=(), values=None, state=None) -> Document:
    """Build the dynamics report of a robot.

    Parameters
    ----------
    robot : Manipulator
        The model.
    checks : sequence of CheckResult
        Structural checks to tabulate.
    values : dict, optional
        Numeric D, C, g, Cqd (from :meth:`Manipulator.evaluate`) at ``state``.
    state : dict, optional
        ``{"q": [...], "qd": [...]}`` the values were computed at.
    """
    n = robot.n
    model = Section("Model", (
        Paragraph(f"{robot.name}: {n} joints ({', '.join(b.kind for b in robot.chain.bodies)}); "
                  f"source {robot.chain.source or 'built-in'}. Equations of motion: "
                  "D(q) qdd + C(q, qd) qd + B qd + g(q) = u, with the reflected rotor inertia J "
                  "folded into D = D1 + J; C from the Christoffel symbols of D."),
        Table(("parameter", "value", "in D, C, g"),
              tuple((str(s), str(v), "substituted" if s in robot.substituted else "symbol")
                    for s, v in robot.params.items())) if robot.params else Paragraph("No parameters."),
        *([List(tuple(robot.chain.notes))] if robot.chain.notes else []),
    ))
    sections = [model]
    if values is None:
        body = []
        body += _matrix_nodes("D(q)", robot.D, symmetric=True)
        body += _matrix_nodes("C(q, qd)", robot.C)
        body += _matrix_nodes("g(q)", robot.g)
        if any(e != 0 for e in robot.B):
            body.append(Equation("B", robot.B))
        if any(e != 0 for e in robot.J):
            body.append(Equation("J", robot.J))
        sections.append(Section("Dynamics", tuple(body)))
    else:
        import numpy as np

        def mat(a):
            return sp.Matrix(np.round(np.asarray(a, dtype=float), 12).tolist())

        q = ", ".join(f"{v:g}" for v in state["q"])
        qd = ", ".join(f"{v:g}" for v in state["qd"])
        sections.append(Section(f"Dynamics at q = ({q}), qd = ({qd})", (
            Equation("D", mat(values["D"])),
            Equation("C", mat(values["C"])),
            Equation("g", mat(np.asarray(values["g"])[:, None])),
            Equation("C qd", mat(np.asarray(values["Cqd"])[:, None])),
        )))
    if checks:
        sections.append(Section("Structural checks", (
            ChecksTable(tuple(Check(c.name, c.verdict, c.detail) for c in checks)),
            Paragraph(f"Overall: {worst(c.verdict for c in checks)}."),
        )))
    return Document(f"Dynamics of {robot.name}", tuple(sections))


def dynamics_dict(robot, checks=(), values=None, state=None) -> dict:
    """The JSON form of the dynamics report (stable keys, see README)."""
    def smat(M):
        return [[str(M[i, j]) for j in range(M.shape[1])] for i in range(M.shape[0])]

    out = {
        "robot": robot.name,
        "n": robot.n,
        "joints": robot.joints,
        "params": {str(s): float(v) for s, v in robot.params.items()},
        "params_exact": {str(s): str(v) for s, v in robot.params.items()},
        "symbolic": robot.symbolic,
        "notes": list(robot.chain.notes),
    }
    if values is None:
        out.update({"D": smat(robot.D), "C": smat(robot.C), "g": [str(e) for e in robot.g],
                    "Cqd": [str(e) for e in robot.Cqd], "at": None})
    else:
        out.update({"D": values["D"].tolist(), "C": values["C"].tolist(), "g": values["g"].tolist(),
                    "Cqd": values["Cqd"].tolist(), "at": state})
    out["checks"] = [c.to_dict() for c in checks]
    out["verdict"] = worst(c.verdict for c in checks) if checks else None
    return out
