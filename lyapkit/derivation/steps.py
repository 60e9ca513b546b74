"""Derivations as data: a sequence of steps, each machine-checked.

A :class:`Step` holds a matrix expression, its justification, the
assumptions it uses and how it follows from the previous step:

* ``given``: the start (a definition or the model);
* ``equal``: the same value as the previous step;
* ``dt``: the time derivative of the previous step;
* ``implies``: this step follows from the previous one (both "= 0"
  claims, or values) as ``this = factor * previous + sum_k L_k r_k``, with
  ``factor`` a matrix (default: the identity) and ``relations`` the pairs
  (L_k, r_k) of multipliers and relations r_k = A y - b that hold by the
  law's definitions (:attr:`lyapkit.control.controllers.Controller.implicit`):
  an exact certificate of the implication (an ideal-membership identity);
* ``cancel``: the reverse, ``previous = factor * this + sum_k L_k r_k``: a
  nonsingular factor (cited, e.g. ``D_inv``) cancels, so this step follows;
* ``closed_loop``: the previous step with qddot eliminated through the
  plant D qddot = u - C qdot - B qdot - g and the control law. With a
  ``multiplier`` y the step checks D y = a (a the coefficient vector of
  qddot) and replaces a^T qddot by y^T (D qddot); with a ``solution`` v it
  checks D v = u - C qdot - B qdot - g and sets qddot = v (D invertible).

:func:`check_derivation` evaluates every step in every backend of
:mod:`lyapkit.derivation.backends` and records holds / fails with the
instance and value where it failed.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from functools import lru_cache

import sympy as sp

from ..verdict import FAILS, HOLDS, INCONCLUSIVE, worst
from .backends import ProbeBackend, SymbolicBackend, evaluate
from .backends.base import dt_evaluate
from .backends.base import matmul
from .symbols import B, C, D, J, g, qddot, qdot, uses_task
from .grouped import structured_claim

__all__ = ["Step", "Derivation", "check_derivation", "claim_value", "generic_backend", "ASSUMPTIONS", "DECIDED_BY",
           "describe_assumption"]

ASSUMPTIONS = {
    "D_sym": "D(q) = D(q)^T",
    "christoffel": "Ddot - 2C is skew-symmetric (C from the Christoffel symbols of D)",
    "energy": "qdot^T (Ddot - 2C) qdot = 0",
    "plant": "the plant D qddot + C qdot + B qdot + g = u",
    "D_inv": "D(q) is nonsingular (positive definite)",
    "const_gains": "the gains are constant",
    "setpoint": "the set point (q_d, or x_d in task space) is constant",
    "gravity": "g = dP/dq (P the potential energy)",
    "lyap": "P_L solves the Lyapunov equation A^T P_L + P_L A = -Q_L",
    "sym:P_L": "P_L = P_L^T",
    "D_const": "D constant (Ddot = 0, C = 0: the 1-DOF link of the notes)",
    "env_static": "the environment is static (K_e, B_e, x_e constant)",
    "force_meas": "the contact force F_e is measured exactly (the law's F_e is the force the plant feels)",
    "J_inv": "J(q) is square and nonsingular along the motion",
    "Md_inv": "M_d is nonsingular",
    "def:a_r": "the law's resolved acceleration: J a_r = v_x - Jdot qdot",
    "def:v_x": "the law's commanded task acceleration (its defining equation)",
    "selection": "S is a selection matrix: S = diag(s_i), s_i in {0, 1}, so S^2 = S",
    "contact": "the plant in contact, D qddot + C qdot + B qdot + g + J^T F_e = u, F_e = K_e (x - x_e) + B_e xdot "
               "(bilateral)",
}

#: assumptions that a claim of ``verify`` decides: the key, and the start of the name of the claim that proves it
#: (when that claim holds, verify lists the assumption as checked)
DECIDED_BY = {"lyap": "A^T P_L + P_L A = -Q_L"}


def describe_assumption(key):
    """Readable text of an assumption key."""
    if key in ASSUMPTIONS:
        return ASSUMPTIONS[key]
    from ..control.gains import gain_symbol_name

    if key.startswith("sym:"):
        k = gain_symbol_name(key[4:])
        return f"{k} = {k}^T"
    if key.startswith("commute:"):
        a, b = (gain_symbol_name(x) for x in key[8:].split(","))
        return f"{a} {b} = {b} {a}"
    return key


@dataclass(frozen=True)
class Step:
    """One step of a derivation (see module docstring)."""

    expr: object
    justification: str
    uses: tuple = ()
    kind: str = "equal"
    lhs: str = ""
    multiplier: object = None
    solution: object = None
    robot: bool = True
    verdict: str | None = None
    detail: str = ""
    counterexample: dict | None = None
    error: object = None  # kind "approx": the previous value = this one + error, exactly
    factor: object = None  # kinds "implies" / "cancel": the matrix multiplying the previous (this) step
    relations: tuple = ()  # kinds "implies" / "cancel" (and "equal"): (L, relation[, R]) multiplied L r R

    def to_dict(self):
        return {"lhs": self.lhs, "expr": str(self.expr), "latex": sp.latex(self.expr),
                "justification": self.justification,
                "assumptions": [describe_assumption(u) for u in self.uses],
                "kind": self.kind, "verdict": self.verdict, "detail": self.detail,
                "counterexample": self.counterexample}


@dataclass(frozen=True)
class Derivation:
    """A titled sequence of steps with the law they are derived under."""

    title: str
    steps: tuple
    law: object = None
    notes: tuple = field(default=())
    external: object = None  # a force term on the plant's left side, e.g. J^T F_e in contact
    relations: tuple = ()  # the relations steps may cite: (expr that vanishes, assumption it rests on), e.g.
    # (J a_r - (v_x - Jdot qdot), "def:a_r") from the law's definitions, (S^2 - S, "selection")

    @property
    def verdict(self):
        vs = [s.verdict for s in self.steps if s.kind != "given"]
        if any(v is None for v in vs):
            return INCONCLUSIVE
        return worst(vs)

    @property
    def assumptions(self):
        seen = []
        for s in self.steps:
            for u in s.uses:
                if u not in seen:
                    seen.append(u)
        return seen

    def replace_step(self, index, **changes):
        """A copy with step ``index`` changed (for auditing a wrong step)."""
        steps = list(self.steps)
        steps[index] = replace(steps[index], verdict=None, detail="", counterexample=None, **changes)
        return replace(self, steps=tuple(steps))


def _scalar_list(m):
    return [x for row in m for x in row]


def _claim(step, prev, be, law, external=None):
    """The list of scalars that must vanish for ``step`` to follow from ``prev``.

    On a robot the claim is first decided group by group (:func:`structured_claim`: the products between
    the same two vectors add up to zero matrices), which avoids expanding its quadratic forms into 10^5
    polynomial terms; when that does not decide it, its value is expanded.
    """
    if getattr(be, "grouped_cache", None) is not None:
        left = structured_claim(step, prev, be, law, external)
        if left is not None:
            return left, ""
    return claim_value(step, prev, be, law, external)


def claim_value(step, prev, be, law, external=None):
    """The list of scalars that must vanish for ``step`` to follow from ``prev``, from the expanded values of
    both sides (in any backend), and why the claim is malformed when the list is None."""
    if step.kind in ("implies", "cancel"):
        src, dst = (evaluate(prev.expr, be), evaluate(step.expr, be)) if step.kind == "implies" else \
            (evaluate(step.expr, be), evaluate(prev.expr, be))
        fac = None if step.factor is None else evaluate(step.factor, be)
        if step.kind == "cancel" and fac is not None and len(fac) != len(fac[0]):
            return None, f"cancels a {len(fac)} x {len(fac[0])} (non-square) factor: it has no left inverse"
        moved = src if fac is None else matmul(fac, src, be)
        if len(moved) != len(dst) or len(moved[0]) != len(dst[0]):
            return None, "shape differs from the previous step (times the factor)"
        rel = _relations(step, be, len(dst), len(dst[0]))
        if rel is None:
            return None, "a relation's multiplier has the wrong shape"
        return [d - (a + r) for d, a, r in zip(_scalar_list(dst), _scalar_list(moved), rel)], ""
    cur = _scalar_list(evaluate(step.expr, be))
    old = _scalar_list(evaluate(prev.expr, be))
    if len(cur) != len(old):
        return None, "shape differs from the previous step"
    if step.kind == "equal":
        rel = _relations(step, be, len(evaluate(step.expr, be)), len(evaluate(step.expr, be)[0]))
        if rel is None:
            return None, "a relation's multiplier has the wrong shape"
        return [a - b - r for a, b, r in zip(cur, old, rel)], ""
    if step.kind == "dt":
        if getattr(be, "eval_cache", None) is not None:  # the robot: product rule on the expression (exact)
            return [a - b for a, b in zip(cur, _scalar_list(dt_evaluate(prev.expr, be)))], ""
        return [a - be.dt(b) for a, b in zip(cur, old)], ""
    if step.kind == "closed_loop":
        rhs = law - C * qdot - B * qdot - g
        F = evaluate(rhs if external is None else rhs - external, be)  # D qddot = F
        Dm = evaluate(D, be)
        qdd = evaluate(qddot, be)
        out = []
        extra = []
        for a, b in zip(cur, old):
            coeff = be.qddot_coeffs(b)
            lin = sum((coeff[i] * qdd[i][0] for i in range(be.n)), be.const(0))
            if step.multiplier is not None:
                y = evaluate(step.multiplier, be)
                # a^T qddot = y^T (D qddot) needs D^T y = a
                Dy = [sum((Dm[k][i] * y[k][0] for k in range(be.n)), be.const(0)) for i in range(be.n)]
                extra += [Dy[i] - coeff[i] for i in range(be.n)]
                sub = sum((y[i][0] * F[i][0] for i in range(be.n)), be.const(0))
            else:
                v = evaluate(step.solution, be)
                Dv = [sum((Dm[i][k] * v[k][0] for k in range(be.n)), be.const(0)) for i in range(be.n)]
                extra += [Dv[i] - F[i][0] for i in range(be.n)]
                sub = sum((coeff[i] * v[i][0] for i in range(be.n)), be.const(0))
            out.append(a - (b - lin + sub))
        return out + extra, ""
    raise ValueError(f"unknown step kind {step.kind!r}")


def _relations(step, be, rows, cols):
    """sum_k L_k r_k (R_k) as a flat list (rows x cols); zeros without relations; None on a shape mismatch.

    A relation is (L, r) or (L, r, R): r vanishes by a definition (e.g. J a_r - (v_x - Jdot qdot), or
    S^2 - S for a selection matrix), L and R multiply it on the left and right (None: the identity).
    """
    total = [be.const(0)] * (rows * cols)
    for rel in step.relations:
        L, r = rel[0], rel[1]
        R = rel[2] if len(rel) > 2 else None
        rv = evaluate(r, be)
        Lr = rv if L is None else matmul(evaluate(L, be), rv, be)
        if R is not None:
            Rv = evaluate(R, be)
            if len(Lr[0]) != len(Rv):
                return None
            Lr = matmul(Lr, Rv, be)
        if len(Lr) != rows or len(Lr[0]) != cols:
            return None
        total = [t + x for t, x in zip(total, _scalar_list(Lr))]
    return total


def _cited_relations(step, deriv, prev=None):
    """Why a step's relations are not allowed (empty when they are).

    A relation is a fact the checker takes as zero: only the derivation's own (the law's definitions and
    the facts the controller states with their assumptions) may be cited, each with its assumption, and a
    cancelled factor must be cited nonsingular.
    """
    allowed = {r: use for r, use in deriv.relations}
    for rel in step.relations:
        r = rel[1]
        if r not in allowed:
            return f"cites a relation that is not one of the law's definitions: {r} = 0"
        if allowed[r] not in step.uses:
            return f"cites {r} = 0 without its assumption ({describe_assumption(allowed[r])})"
    if step.kind in ("implies", "cancel") and step.factor is not None and (step.lhs != "0" or
                                                                          getattr(prev, "lhs", "0") != "0"):
        # "this = factor * previous" keeps a claim "= 0" (both sides vanish together for a nonsingular factor,
        # one way for any factor), but it changes a value: Vdot = E does not give Vdot = -E
        return (f"multiplies a value ({step.lhs or 'the expression'} = ...) by a factor: only a claim \"= 0\" "
                "may be multiplied or cancelled")
    if step.kind == "cancel":
        if step.factor is None:
            return ""
        needs = _nonsingular_needs(step.factor)
        if needs is None:
            return (f"cancels the factor {step.factor}, which is not known to be nonsingular (cancellable: "
                    f"{', '.join(f'{k} ({describe_assumption(v)})' for k, v in _NONSINGULAR_TEXT)})")
        missing = [u for u in needs if u not in step.uses]
        if missing:
            return (f"cancels {step.factor} without citing that it is nonsingular "
                    f"({'; '.join(describe_assumption(u) for u in missing)})")
    return ""


#: factors a "cancel" step may cancel, each with the assumption that makes it nonsingular
_NONSINGULAR_TEXT = (("D", "D_inv"), ("J", "J_inv"), ("M_d", "Md_inv"))


def _nonsingular_needs(factor):
    """The assumptions under which ``factor`` is nonsingular, or None when it is not known to be.

    Only the cited nonsingular matrices (D, a square J, M_d), their products and nonzero numbers (times an
    identity) are cancellable: anything else (a gain that may be singular, S, I - S) is not.
    """
    from .symbols import task_gain

    table = {D: "D_inv", J: "J_inv", task_gain("M_d"): "Md_inv"}
    if factor in table:
        return [table[factor]]
    if isinstance(factor, sp.Identity):
        return []
    if getattr(factor, "is_number", False) and factor.is_nonzero:
        return []
    if isinstance(factor, (sp.MatMul, sp.Mul)):
        out = []
        for arg in factor.args:
            got = _nonsingular_needs(arg)
            if got is None:
                return None
            out += [u for u in got if u not in out]
        return out
    return None


def summarize_instances(instances):
    """'symbolic n = 1, 2, 3; exact rational probe n = 4, 5; robot planar2'."""
    groups = {}
    for text in instances:
        head, sep, tail = text.rpartition(" = ")
        key, val = (head, tail) if sep else (text, None)
        groups.setdefault(key, []).append(val)
    return "; ".join(k if vals == [None] else f"{k} = {', '.join(v for v in vals if v)}"
                     for k, vals in groups.items())


def generic_backend(kind, n, uses, structures, setpoint, m=None, task=()):
    """The generic backend (``"symbolic"`` or ``"probe"``) of size n for a step's assumptions.

    Generic backends depend only on their arguments, so each is built once
    per process and shared (:func:`functools.lru_cache`, safe across threads).

    Examples
    --------
    >>> a = generic_backend("symbolic", 2, ["sym:D"], {"K_p": "diagonal"}, False)
    >>> a is generic_backend("symbolic", 2, ("sym:D",), {"K_p": "diagonal"}, False), a.describe()
    (True, 'symbolic n = 2')
    """
    return _generic(kind, n, frozenset(uses), tuple(sorted(structures.items())), bool(setpoint), m, frozenset(task))


@lru_cache(maxsize=256)
def _generic(kind, n, uses, structures, setpoint, m=None, task=frozenset()):
    if kind == "symbolic":
        return SymbolicBackend(n, uses, dict(structures), setpoint, m=m, task=task)
    if kind == "probe":
        return ProbeBackend(n, uses, dict(structures), setpoint, seed=n, m=m, task=task)
    raise ValueError(f"unknown generic backend {kind!r} (expected 'symbolic' or 'probe')")


#: the (n, m) instances of a task-space step: square, fewer and more task coordinates than joints
TASK_SIZES = ((1, 1), (2, 2), (2, 1), (3, 2), (2, 3))
TASK_PROBES = ((4, 3), (5, 5))


def _backends(uses, structures, setpoint, loop, include_robot, sizes=(1, 2, 3), probes=(4, 5), task=None):
    if task is not None:  # the task-space gains (m x m)
        square = "J_inv" in uses  # a step that cites a square, nonsingular J holds for square tasks only
        for n, m in TASK_SIZES:
            if m == n or not square:
                yield generic_backend("symbolic", n, uses, structures, setpoint, m, task)
        for n, m in TASK_PROBES:
            if m == n or not square:
                yield generic_backend("probe", n, uses, structures, setpoint, m, task)
    else:
        for n in sizes:
            yield generic_backend("symbolic", n, uses, structures, setpoint)
        for n in probes:
            yield generic_backend("probe", n, uses, structures, setpoint)
    if loop is not None and include_robot:
        yield loop.backend(uses)


def _on_robot(st, prev, deriv, loop):
    """The robot's witness of a failing step (None when it holds there or there is no robot)."""
    if not st.robot:
        return None
    be = loop.backend(st.uses)
    try:
        diffs, _ = _claim(st, prev, be, deriv.law, deriv.external)
    except TypeError:
        return None
    bad = next((x for x in diffs or () if not be.is_zero(x)), None)
    return None if bad is None else be.witness(bad)


def check_derivation(deriv: Derivation, *, structures, setpoint, loop=None, sizes=(1, 2, 3), probes=(4, 5)):
    """Check every step; returns a new :class:`Derivation` with verdicts.

    Parameters
    ----------
    deriv : Derivation
        The steps.
    structures : dict
        Gain name -> structure for the generic instances.
    setpoint : bool
        Whether q_d is constant.
    loop : ClosedLoop, optional
        The concrete closed loop (adds the robot instance).

    A derivation in task-space objects (J, x, ...) is checked in instances of
    several (n, m), the loop's controller's ``task_gains`` being m x m.
    """
    steps = list(deriv.steps)
    task = None
    if uses_task(deriv.law, deriv.external, *(s_.expr for s_ in steps)):
        task = tuple(sorted(loop.controller.task_gains)) if loop is not None else ()
    checked = []
    for k, st in enumerate(steps):
        if st.kind == "given" or k == 0:
            checked.append(replace(st, verdict=None, detail="start"))
            continue
        prev = steps[k - 1]
        if st.kind == "closed_loop":  # what a closed-loop substitution uses is recorded, always
            needed = ("plant",) + (("D_inv",) if st.solution is not None else ())
            st = replace(st, uses=tuple(st.uses) + tuple(u for u in needed if u not in st.uses))
        verdict, detail, ce = HOLDS, [], None
        refusal = _cited_relations(st, deriv, prev)
        if refusal:
            checked.append(replace(st, verdict=FAILS, detail=refusal, counterexample=None))
            continue
        for be in _backends(st.uses, structures, setpoint, loop, st.robot, sizes, probes, task):
            try:
                diffs, why = _claim(st, prev, be, deriv.law, deriv.external)
            except TypeError as exc:
                verdict, detail = INCONCLUSIVE, [f"cannot evaluate in {be.describe()}: {exc}"]
                break
            if diffs is None:
                verdict, detail = FAILS, [why]
                break
            bad = next((x for x in diffs if not be.is_zero(x)), None)
            if bad is not None:
                verdict = FAILS
                ce = be.witness(bad)
                detail = [f"not an identity in the {be.describe()} instance"
                          + (f" (residual {ce['value']} at a random exact point)" if "value" in ce else "")]
                # in a task-space step the generic point names J's entries, not a state: give the robot's state
                robot_ce = (_on_robot(st, prev, deriv, loop) if task is not None and loop is not None
                            and be is not loop.backend(st.uses) else None)
                if robot_ce is not None:
                    ce = robot_ce
                    detail.append(f"and on {loop.robot.name}")
                break
            detail.append(be.describe())
        if verdict == HOLDS:
            detail = ["exact identity for " + summarize_instances(detail).replace("; exact rational probe", "; random exact "
                                                                          "probes at")]
        checked.append(replace(st, verdict=verdict, detail="; ".join(detail), counterexample=ce))
    return replace(deriv, steps=tuple(checked))
