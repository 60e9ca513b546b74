"""What every backend offers, and the evaluator of matrix expressions.

:func:`evaluate` gives a matrix expression of :mod:`lyapkit.derivation.symbols`
a value in any :class:`Instance`: an object with ``n``, ``const`` and
``base``. A :class:`Backend` also decides identities (``is_zero``), takes
time derivatives (``dt``) and explains a failure (``witness``); the three
backends of :mod:`lyapkit.derivation.backends` implement it.
"""

from __future__ import annotations

from typing import Any, Protocol, runtime_checkable

import sympy as sp

from ..symbols import DEFINITIONS

__all__ = ["dt_evaluate", "Instance", "Backend", "Values", "evaluate", "matmul", "gain_commutes_by_structure", "commuting_pairs"]


@runtime_checkable
class Instance(Protocol):
    """Values for the base symbols: all :func:`evaluate` needs."""

    n: int

    def const(self, x) -> Any:
        """An exact number as an element of this instance."""

    def base(self, name: str) -> list:
        """The value of a base symbol as rows of elements (TypeError when there is none)."""


@runtime_checkable
class Backend(Instance, Protocol):
    """An instance in which a derivation step's claim is decided exactly."""

    def is_zero(self, x) -> bool:
        """Whether an element is zero (exactly)."""

    def dt(self, x) -> Any:
        """The time derivative of an element along the instance's rates."""

    def qddot_coeffs(self, x) -> list:
        """The coefficients of qddot_1..qddot_n in an element (affine in qddot)."""

    def describe(self) -> str:
        """The instance in words, e.g. ``symbolic n = 2`` or ``robot planar2``."""

    def witness(self, x) -> dict:
        """Where a non-zero element is non-zero: ``{"instance": ..., "value": ..., "point": ...}``."""


class Values:
    """An :class:`Instance` holding explicit matrices (sympy entries, or any ring's).

    Parameters
    ----------
    n : int
        The size of the square matrices.
    mats : dict
        Base symbol name -> rows of entries.

    Examples
    --------
    >>> from lyapkit.derivation.symbols import Kp, e
    >>> evaluate(Kp * e, Values(1, {"K_p": [[3]], "q": [[2]], "q_d": [[1]]}))
    [[3]]
    """

    def __init__(self, n, mats):
        self.n = n
        self._mats = mats

    def const(self, x):
        return sp.Rational(x) if not isinstance(x, sp.Basic) else x

    def base(self, name):
        if name not in self._mats:
            raise TypeError(f"no value for symbol {name}")
        return self._mats[name]


def evaluate(expr, be, _cache=None):
    """Value of a matrix expression as a list of rows of backend elements.

    A backend with an ``eval_cache`` dict (the robot backend, one per loop and cited assumptions) keeps the
    values of every subexpression across the steps it checks: the steps of a derivation share most of them.
    """
    cache = _cache if _cache is not None else getattr(be, "eval_cache", None)
    if cache is None:
        cache = {}
    key = expr
    if key in cache:
        return cache[key]
    if isinstance(expr, sp.MatrixSymbol):
        if expr.name in DEFINITIONS:
            out = evaluate(DEFINITIONS[expr.name], be, cache)
        else:
            out = be.base(expr.name)
    elif isinstance(expr, sp.MatAdd):
        parts = [evaluate(a, be, cache) for a in expr.args]
        out = [[sum((p[i][j] for p in parts[1:]), parts[0][i][j]) for j in range(len(parts[0][0]))]
               for i in range(len(parts[0]))]
    elif isinstance(expr, sp.MatMul):
        coeff = be.const(1)
        mats = []
        for a in expr.args:
            if isinstance(a, sp.MatrixExpr):
                mats.append(evaluate(a, be, cache))
            elif a.is_Number:
                coeff = coeff * be.const(a)
            else:
                raise TypeError(f"cannot evaluate scalar factor {a}")
        out = mats[0]
        for m in mats[1:]:
            out = matmul(out, m, be)
        out = [[coeff * x for x in row] for row in out]
    elif isinstance(expr, sp.Transpose):
        a = evaluate(expr.arg, be, cache)
        out = [list(col) for col in zip(*a)]
    elif isinstance(expr, sp.Identity):
        k = _size(expr.rows, be)
        out = [[be.const(1 if i == j else 0) for j in range(k)] for i in range(k)]
    elif isinstance(expr, sp.ZeroMatrix):
        rows, cols = _size(expr.rows, be), _size(expr.cols, be)
        out = [[be.const(0)] * cols for _ in range(rows)]
    elif isinstance(expr, sp.BlockMatrix):
        blocks = [[evaluate(b, be, cache) for b in row] for row in expr.blocks.tolist()]
        out = []
        for brow in blocks:
            for i in range(len(brow[0])):
                out.append([x for b in brow for x in b[i]])
    elif isinstance(expr, sp.MatPow) and expr.exp.is_Integer and expr.exp > 0:
        a = evaluate(expr.base, be, cache)
        out = a
        for _ in range(int(expr.exp) - 1):
            out = matmul(out, a, be)
    else:
        raise TypeError(f"cannot evaluate {type(expr).__name__} in a derivation step")
    cache[key] = out
    return out


def dt_evaluate(expr, be, _cache=None):
    """d/dt of a matrix expression's value, by the sum and product rules down to its base symbols, whose
    entries the backend differentiates (``be.dt``).

    ``be.dt`` is a derivation of the backend's ring (linear, Leibniz; the robot's d/dt maps c^2 + s^2 - 1 to
    0, so it is well defined on the reduced forms), so this equals ``be.dt`` of every entry of
    :func:`evaluate`'s value exactly, at the cost of products of the expression's own size instead of
    differentiating its expanded value (on a 7-joint arm, 1/2 r^T D r expands to 10^5 terms).
    """
    cache = {} if _cache is None else _cache
    if expr in cache:
        return cache[expr]

    def entrywise(e):
        return [[be.dt(x) for x in row] for row in evaluate(e, be)]

    if isinstance(expr, sp.MatrixSymbol):
        out = dt_evaluate(DEFINITIONS[expr.name], be, cache) if expr.name in DEFINITIONS else entrywise(expr)
    elif isinstance(expr, sp.MatAdd):
        parts = [dt_evaluate(a, be, cache) for a in expr.args]
        out = [[sum((p[i][j] for p in parts[1:]), parts[0][i][j]) for j in range(len(parts[0][0]))]
               for i in range(len(parts[0]))]
    elif isinstance(expr, sp.MatMul):
        coeff, factors = be.const(1), []
        for a in expr.args:
            if isinstance(a, sp.MatrixExpr):
                factors.append(a)
            elif a.is_Number:
                coeff = coeff * be.const(a)
            else:
                raise TypeError(f"cannot evaluate scalar factor {a}")
        vals = [evaluate(a, be) for a in factors]
        out = None
        for k in range(len(factors)):  # sum over k of A_1 ... (d/dt A_k) ... A_m
            term = dt_evaluate(factors[k], be, cache) if k == 0 else vals[0]
            for j in range(1, len(factors)):
                term = matmul(term, dt_evaluate(factors[j], be, cache) if j == k else vals[j], be)
            out = term if out is None else [[x + y for x, y in zip(r1, r2)] for r1, r2 in zip(out, term)]
        out = [[coeff * x for x in row] for row in out]
    elif isinstance(expr, sp.Transpose):
        out = [list(col) for col in zip(*dt_evaluate(expr.arg, be, cache))]
    elif isinstance(expr, (sp.Identity, sp.ZeroMatrix)):
        val = evaluate(expr, be)
        out = [[be.const(0)] * len(val[0]) for _ in val]
    else:  # block matrices, powers: differentiate the value
        out = entrywise(expr)
    cache[expr] = out
    return out


def _size(dim, be):
    """A symbolic dimension (1, n, m, 2n, ...) in an instance: n = be.n, m = be.m (be.n when it has none)."""
    from ..symbols import m, n

    return int(sp.sympify(dim).subs({n: be.n, m: getattr(be, "m", be.n)}))  # safe: a sympy dimension


def matmul(a, b, be):
    """The product of two matrices given as rows of backend elements."""
    return [[sum((a[i][k] * b[k][j] for k in range(1, len(b))), a[i][0] * b[0][j]) for j in range(len(b[0]))]
            for i in range(len(a))]


def gain_commutes_by_structure(s1, s2):
    """True when two gain structures commute for every value (scalar or both diagonal)."""
    return "scalar" in (s1, s2) or (s1 == "diagonal" and s2 == "diagonal")


def commuting_pairs(uses):
    """The gain pairs a step's ``commute:A,B`` assumptions cite, as (A, B) tuples."""
    return [tuple(u.split(":", 1)[1].split(",")) for u in uses if u.startswith("commute:")]
