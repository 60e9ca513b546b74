"""Deciding a step's claim on a robot term by term, before expanding it into polynomials.

A Lyapunov derivation is made of quadratic forms: ``r^T (B + C + K_d) r``, ``1/2 r^T Ddot r``. On a
7-joint arm each such scalar expands into 10^5 - 10^6 polynomial terms, and the step's claim is that a
sum of them vanishes. The reason it vanishes is almost always a matrix identity: the terms between the
same two vectors add up to a zero (or, between a vector and itself, a skew-symmetric) matrix, as in
``r^T (Ddot - 2C) r = 0``.

:func:`structured_claim` decides the claim that way. It expands the matrix expressions by distributivity
and (AB)^T = B^T A^T into signed products of matrix symbols (first with the error coordinates r, e, z as
written, then with them replaced by their definitions), writes each product as ``u^T M v`` with vectors u, v at its ends, groups the products by
the values of (u, v), and adds the middle matrices of each group exactly in the robot's ring. Every group
whose matrix is zero (skew-symmetric when u = v) contributes exactly zero to the claim (modulo
c^2 + s^2 = 1, at the robot's parameter values, like :meth:`RobotBackend.is_zero`), so when every group
does, the claim holds. This is a proof, not a heuristic: the claim is the sum of its groups. When some
group does not vanish, or the expression is not a sum of products of base symbols, it returns None and
the caller decides the claim by expanding everything (a claim can hold through the values of the vectors
too: C(q, qdot) depends on qdot).
"""

from __future__ import annotations

from fractions import Fraction
from functools import lru_cache

import sympy as sp
from flint import fmpq

from .backends.base import evaluate
from .symbols import DEFINITIONS, B, C, D, g, qddot, qdot

__all__ = ["structured_claim", "expand_terms", "expand_blocks"]

#: a claim whose expansion has more products than this is decided by expanding its value instead
MAX_TERMS = 4000


class _Unsupported(Exception):
    """The expression is not a signed sum of products of base symbols."""


def expand_terms(expr, definitions=True):
    """``expr`` as a list of (coefficient, atoms): a sum of signed products of base symbols.

    An atom is ``(name, transposed, derived)``: a matrix symbol of
    :mod:`lyapkit.derivation.symbols` that has no definition, possibly transposed, possibly its time
    derivative (entry by entry). Identities are dropped from products; a zero matrix drops its product.
    With ``definitions=False`` the defined symbols (r, e, z, ...) stay atoms. Returns None for anything
    else (powers, symbolic scalars, a block matrix that stays one: see :func:`expand_blocks`) or beyond
    :data:`MAX_TERMS` products.

    Examples
    --------
    >>> from lyapkit.derivation.symbols import D, qdot, e
    >>> sorted(expand_terms(qdot.T * D * e))  # e = q - q_d
    [(Fraction(-1, 1), (('qdot', True, False), ('D', False, False), ('q_d', False, False))), \
(Fraction(1, 1), (('qdot', True, False), ('D', False, False), ('q', False, False)))]
    """
    grid = expand_blocks(expr, definitions)
    if grid is None or len(grid[2]) != 1 or len(grid[2][0]) != 1:
        return None
    return grid[2][0][0]


def expand_blocks(expr, definitions=True):
    """``expr`` as a grid of blocks, each a list of (coefficient, atoms) (see :func:`expand_terms`).

    Returns (row sizes, column sizes, cells) with symbolic sizes (n, m, 1), or None. Block matrices multiply
    and add block by block when their partitions match (z^T M z with z = [e; edot] and M in 2 x 2 blocks);
    anything else is one block.

    Examples
    --------
    >>> from lyapkit.derivation.symbols import z
    >>> rows, cols, cells = expand_blocks(z)  # z = [e; edot]
    >>> rows, cols, [len(c[0]) for c in cells]
    ((n, n), (1,), [2, 2])
    """
    return _expand_cached(expr, definitions)


@lru_cache(maxsize=1024)
def _expand_cached(expr, definitions):
    """The grid of an expression (cached: the steps of a derivation share their expressions; callers never
    mutate a grid or its term lists)."""
    try:
        return _expand(expr, definitions)
    except _Unsupported:
        return None


def _one(expr, terms):
    return (expr.rows,), (expr.cols,), [[terms]]


def _same(a, b):
    return len(a) == len(b) and all(sp.sympify(x) == sp.sympify(y) for x, y in zip(a, b))  # safe: sizes


def _expand(expr, defs):
    if isinstance(expr, sp.MatrixSymbol):
        if defs and expr.name in DEFINITIONS:
            return _expand(DEFINITIONS[expr.name], defs)
        return _one(expr, [(Fraction(1), ((expr.name, False, False),))])
    if isinstance(expr, sp.MatAdd):
        rows, cols, cells = _expand(expr.args[0], defs)
        cells = [[list(c) for c in row] for row in cells]
        for a in expr.args[1:]:
            r2, c2, more = _expand(a, defs)
            if not (_same(rows, r2) and _same(cols, c2)):
                raise _Unsupported
            for i, row in enumerate(more):
                for j, c in enumerate(row):
                    cells[i][j] = _bounded(cells[i][j] + c)
        return rows, cols, cells
    if isinstance(expr, sp.MatMul):
        coeff, grids = Fraction(1), []
        for a in expr.args:
            if isinstance(a, sp.MatrixExpr):
                grids.append(_expand(a, defs))
            elif a.is_Rational:
                coeff *= Fraction(int(a.p), int(a.q))
            else:
                raise _Unsupported
        rows, cols, cells = grids[0]
        for r2, c2, right in grids[1:]:
            if not _same(cols, r2):
                raise _Unsupported
            cells = [[_bounded([(x * y, s + t) for k in range(len(cols)) for x, s in cells[i][k]
                                for y, t in right[k][j]]) for j in range(len(c2))] for i in range(len(rows))]
            cols = c2
        return rows, cols, [[[(coeff * c, t) for c, t in cell] for cell in row] for row in cells]
    if isinstance(expr, sp.Transpose):
        rows, cols, cells = _expand(expr.arg, defs)
        return cols, rows, [[[(c, _transpose(t)) for c, t in cells[i][j]] for i in range(len(rows))]
                            for j in range(len(cols))]
    if isinstance(expr, sp.Identity):
        return _one(expr, [(Fraction(1), ())])
    if isinstance(expr, sp.ZeroMatrix):
        return _one(expr, [])
    if isinstance(expr, sp.BlockMatrix):
        grid = [[_expand(b, defs) for b in row] for row in expr.blocks.tolist()]
        if any(len(g[2]) != 1 or len(g[2][0]) != 1 for row in grid for g in row):
            raise _Unsupported  # nested blocks
        return (tuple(expr.rowblocksizes), tuple(expr.colblocksizes),
                [[g[2][0][0] for g in row] for row in grid])
    raise _Unsupported


def _bounded(terms):
    if len(terms) > MAX_TERMS:
        raise _Unsupported
    return terms


def _derivative(terms):
    """d/dt of a sum of products, by the product rule; None when an atom is already a derivative."""
    out = []
    for c, atoms in terms:
        for k, (nm, tr, dv) in enumerate(atoms):
            if dv:
                return None
            out.append((c, atoms[:k] + ((nm, tr, True),) + atoms[k + 1:]))
    return out if len(out) <= MAX_TERMS else None


class _Values:
    """Values of atoms and of products of atoms in a robot backend (cached on the backend)."""

    def __init__(self, be):
        self.be = be
        self.R = be.ring
        self.cache = be.grouped_cache

    def atom(self, a):
        key = ("atom", a)
        if key not in self.cache:
            nm, tr, dv = a
            if tr:  # the transpose of the atom's value (computed once)
                val = [list(col) for col in zip(*self.atom((nm, False, dv)))]
            elif dv:
                val = [[self.be.dt(x) for x in row] for row in self.atom((nm, False, False))]
            elif nm in DEFINITIONS:  # r, e, z, ... kept as written
                val = evaluate(DEFINITIONS[nm], self.be)
            else:
                val = self.be.base(nm)
            self.cache[key] = val
        return self.cache[key]

    def is_row(self, a):
        val = self.atom(a)
        return len(val) == 1 and len(val[0]) > 1

    def is_column(self, a):
        val = self.atom(a)
        return len(val[0]) == 1 and len(val) > 1

    def is_zero_matrix(self, a):
        key = ("zero", a)
        if key not in self.cache:
            self.cache[key] = all(x.is_zero() for row in self.atom(a) for x in row)
        return self.cache[key]

    def key(self, a):
        """A vector's entries as a hashable key: vectors with equal values (qdot and d/dt q) are one."""
        k = ("key", a)
        if k not in self.cache:
            self.cache[k] = tuple(str(self.R.reduce(x)) for x in self.column(a))
        return self.cache[k]

    def column(self, a):
        """A vector's entries as a list (either orientation)."""
        val = self.atom(a)
        return [row[0] for row in val] if len(val[0]) == 1 else list(val[0])

    def has_qddot(self, a):
        """Whether an atom's value involves the joint accelerations."""
        key = ("qdd", a)
        if key not in self.cache:
            names = self.R.ctx.names()
            index = [names.index(f"qdd{i + 1}") for i in range(self.be.n)]
            self.cache[key] = any(x.degrees()[k] > 0 for row in self.atom(a) for x in row for k in index)
        return self.cache[key]

    def product(self, atoms, size):
        """The product of the atoms' values (the identity of ``size`` for none).

        A product and its transpose are computed once; zero entries (diagonal gains) are skipped.
        """
        flipped = _transpose(atoms)
        if flipped < atoms:
            return [list(col) for col in zip(*self.product(flipped, size))]
        key = ("prod", atoms, size)
        if key not in self.cache:
            if not atoms:
                out = [[self.R.const(1 if i == j else 0) for j in range(size)] for i in range(size)]
            else:
                out = self.atom(atoms[0])
                for a in atoms[1:]:
                    out = _sparse_matmul(out, self.atom(a), self.R.zero)
            self.cache[key] = out
        return self.cache[key]


def _sparse_matmul(a, b, zero):
    """a b, skipping zero entries (a diagonal gain times D costs n^2 products, not n^3)."""
    nz = [[k for k, x in enumerate(row) if not x.is_zero()] for row in a]
    bz = [[not x.is_zero() for x in row] for row in b]
    out = []
    for i, row in enumerate(a):
        out_row = []
        for j in range(len(b[0])):
            acc = zero
            for k in nz[i]:
                if bz[k][j]:
                    acc = acc + row[k] * b[k][j]
            out_row.append(acc)
        out.append(out_row)
    return out


def _split(vals, atoms):
    """(u, middle, v, size) of a nonempty product: u a row vector at its left end, v a column vector at its
    right end (each None when there is none), size the identity's for an empty middle."""
    u = v = None
    lo, hi = 0, len(atoms)
    if vals.is_column(atoms[-1]):
        v, hi = atoms[-1], hi - 1
    if hi > lo and vals.is_row(atoms[0]):
        u, lo = atoms[0], 1
    size = len(vals.atom(v)) if v is not None else len(vals.atom(u)[0]) if u is not None else 0
    return u, atoms[lo:hi], v, size


def _groups_vanish(terms, vals):
    """Whether the products between each pair of vectors add up to a vanishing matrix.

    Vanishing: zero, or skew-symmetric when both ends are the same vector (u^T M u = 0 for M^T = -M).
    Products are oriented so that a scalar u^T M v with u after v is read as v^T M^T u.
    """
    be = vals.be
    groups = {}
    for c, atoms in terms:
        if not atoms:
            return False  # a bare identity: its size is the claim's, not decided here
        if any(vals.is_zero_matrix(a) for a in atoms):
            continue
        u, mid, v, size = _split(vals, atoms)
        ku = None if u is None else vals.key(u)
        kv = None if v is None else vals.key(v)
        if u is not None and v is not None and ku > kv:
            ku, kv, mid = kv, ku, _transpose(mid)
        members = groups.setdefault((ku, kv), {})
        members[(mid, size)] = members.get((mid, size), 0) + c  # equal products add their coefficients first
    for (ku, kv), members in groups.items():
        total = None
        for (mid, size), c in members.items():
            if c == 0:
                continue
            val = vals.product(mid, size)
            k = _scalar(c)
            if total is None:
                total = [[x * k for x in row] for row in val]
            elif len(total) != len(val) or len(total[0]) != len(val[0]):
                return False
            else:
                total = [[a + b * k for a, b in zip(r1, r2)] for r1, r2 in zip(total, val)]
        if total is None:
            continue
        if ku is not None and ku == kv and len(total) == len(total[0]):
            total = [[total[i][j] + total[j][i] for j in range(len(total))] for i in range(len(total))]
        if not all(be.is_zero(x) for row in total for x in row):
            return False
    return True


def _scalar(c):
    """An exact coefficient as a scalar the ring's elements multiply by (an int or an fmpq)."""
    if c.denominator == 1:
        return int(c.numerator)
    return fmpq(c.numerator, c.denominator)


def _neg(terms):
    return [(-c, t) for c, t in terms]


def structured_claim(step, prev, be, law, external=None):
    """The elements left to decide when the step's claim is proved group by group, or None.

    None: the claim is not decided this way (the caller expands its value, which also finds the
    counterexample of a false claim). A list: the claim holds provided these elements vanish (the
    closed-loop substitution's side conditions D^T y = a or D v = F; empty for the other kinds).
    """
    if step.kind not in ("equal", "dt", "closed_loop") or step.relations:
        return None
    if step.kind == "closed_loop" and not _scalar_substitution(step, prev):
        return None
    vals = _Values(be)
    # first with r, e, z, ... as written (few groups: r^T (Ddot - 2C) r is one), then down to base symbols
    for definitions in ((True,) if step.kind == "closed_loop" else (False, True)):
        cur, old = expand_blocks(step.expr, definitions), expand_blocks(prev.expr, definitions)
        if cur is None or old is None or not (_same(cur[0], old[0]) and _same(cur[1], old[1])):
            continue
        try:
            got = _decide(step, cur[2], old[2], vals, law, external)
        except TypeError:  # a symbol without a value here: the expanded claim says why
            return None
        if got is not None:
            return got
    return None


def _decide(step, cur, old, vals, law, external):
    """cur, old: the two sides' grids of blocks (one block unless both are block matrices)."""
    if step.kind == "closed_loop":
        if len(cur) != 1 or len(cur[0]) != 1:
            return None
        return _closed_loop(step, cur[0][0], old[0][0], vals, law, external)
    for row_c, row_o in zip(cur, old):
        for c, o in zip(row_c, row_o):
            if step.kind == "dt":
                o = _derivative(o)
                if o is None:
                    return None
            if not _groups_vanish(c + _neg(o), vals):
                return None
    return []


def _scalar_substitution(step, prev):
    """A scalar claim (1 x 1 on both sides) substituted through an n x 1 multiplier y or solution v.

    Only this is decided by groups: the expanded path reads any other closed-loop step entry by entry
    with the same y (a^T qddot = y^T F for every entry), a statement of its own.
    """
    vec = step.multiplier if step.multiplier is not None else step.solution
    shapes = [getattr(x, "shape", None) for x in (step.expr, prev.expr, vec)]
    if any(sh is None for sh in shapes):
        return False
    return (_same(shapes[0], (1, 1)) and _same(shapes[1], (1, 1)) and _same(shapes[2], qddot.shape))


def _closed_loop(step, cur, old, vals, law, external):
    """prev = b0 + a^T qddot; the step must be b0 + y^T F (multiplier y, with D^T y = a) or b0 + a^T v
    (solution qddot = v, with D v = F), where D qddot = F is the closed loop."""
    be = vals.be
    n = be.n
    qdd_key = vals.key(("qddot", False, False))
    b0, lin = [], []
    for c, atoms in old:
        if not atoms:
            return None
        if any(vals.is_zero_matrix(a) for a in atoms):
            continue
        u, mid, v, size = _split(vals, atoms)
        at_u = u is not None and vals.key(u) == qdd_key
        at_v = v is not None and vals.key(v) == qdd_key
        others = list(mid) + ([u] if u is not None and not at_u else []) + ([v] if v is not None and not at_v else [])
        if (at_u and at_v) or any(vals.has_qddot(a) for a in others):
            return None  # not affine in qddot, or qddot inside a matrix: expand instead
        if at_u or at_v:
            lin.append((c, u, mid, v, size, at_u))
        else:
            b0.append((c, atoms))
    Dm = evaluate(D, be)
    if step.multiplier is not None:
        # F = law - C qdot - B qdot - g (- external) as products (not built in sympy: its canonicalisation
        # costs more than the check on small arms)
        law_terms, y_terms = expand_terms(law), expand_terms(step.multiplier)
        ext = [] if external is None else expand_terms(external)
        if law_terms is None or y_terms is None or ext is None:
            return None
        one = Fraction(1)
        F_terms = law_terms + [(-one, (("C", False, False), ("qdot", False, False))),
                               (-one, (("B", False, False), ("qdot", False, False))),
                               (-one, (("g", False, False),))] + _neg(ext)
        sub = [(c1 * c2, _transpose(t1) + t2) for c1, t1 in y_terms for c2, t2 in F_terms]
        a = _qddot_coefficient(lin, vals, n)
        if a is None:
            return None
        y = evaluate(step.multiplier, be)
        Dy = [sum((Dm[k][i] * y[k][0] for k in range(n)), be.const(0)) for i in range(n)]
        extra = [Dy[i] - a[i] for i in range(n)]
    else:
        sol = expand_terms(step.solution)
        if sol is None:
            return None
        sub = []
        for c, u, mid, v, size, at_u in lin:
            for c2, t in sol:
                if at_u:  # qddot^T M v -> v_sol^T M v
                    sub.append((c * c2, _transpose(t) + mid + ((v,) if v is not None else ())))
                else:  # u^T M qddot -> u^T M v_sol
                    sub.append((c * c2, ((u,) if u is not None else ()) + mid + t))
        rhs = law - C * qdot - B * qdot - g
        F = evaluate(rhs if external is None else rhs - external, be)
        v_sol = evaluate(step.solution, be)
        Dv = [sum((Dm[i][k] * v_sol[k][0] for k in range(n)), be.const(0)) for i in range(n)]
        extra = [Dv[i] - F[i][0] for i in range(n)]
    if not _groups_vanish(cur + _neg(b0) + _neg(sub), vals):
        return None
    return extra


def _transpose(atoms):
    return tuple((nm, not tr, dv) for nm, tr, dv in reversed(atoms))


def _qddot_coefficient(lin, vals, n):
    """The vector a (values) with: the sum of the qddot products = a^T qddot; None if a shape is odd."""
    be = vals.be
    a = [be.const(0)] * n
    for c, u, mid, v, size, at_u in lin:
        other = v if at_u else u
        if other is None and not mid:
            return None  # qddot alone: not a scalar product
        M = vals.product(mid, size)
        w = vals.column(other) if other is not None else None
        if at_u:  # qddot^T (M v): a += M v
            col = [row[0] for row in M] if w is None else \
                [sum((M[i][k] * w[k] for k in range(len(w))), be.const(0)) for i in range(len(M))]
        else:  # (u^T M) qddot: a += M^T u
            col = list(M[0]) if w is None else \
                [sum((M[k][i] * w[k] for k in range(len(w))), be.const(0)) for i in range(len(M[0]))]
        if len(col) != n:
            return None
        k = _scalar(c)
        a = [a[i] + col[i] * k for i in range(n)]
    return a
