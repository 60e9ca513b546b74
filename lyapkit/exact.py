"""Exact linear algebra: rational numbers, LDL^T, PD and PSD decisions.

The one place where numbers become exact rationals (python-flint ``fmpq``)
and where symmetric rational matrices are factored. Everything that decides
a definiteness question exactly (the certificates, the robot bounds, the
gain and property checks) uses these functions; this module imports nothing
from lyapkit but its errors.

Numbers are converted exactly: ints, Fractions, fmpq, sympy Rationals and
rational strings as they are; floats and sympy Floats by their exact binary
value (``Fraction(0.1) == 3602879701896397 / 2**55``, not 1/10).

A symmetric matrix is positive definite if and only if its LDL^T
factorisation without pivoting exists with every pivot d_k > 0 (Sylvester's
criterion in factored form); it is positive semidefinite if and only if
the elimination meets no negative pivot and every zero pivot has a zero
column below it. A failing pivot yields an exact witness vector z:
z^T M z = d_k <= 0 (definiteness), or z^T M z < 0 (semidefiniteness).
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass
from decimal import Decimal
from fractions import Fraction
from numbers import Integral, Rational

import flint
import sympy as sp

from .errors import InputError

__all__ = ["to_fmpq", "to_fraction", "rational_matrix", "quad", "LDLResult", "PSDResult", "ldl", "ldl_psd",
           "is_pd_exact", "is_psd_exact"]

_fmpq = flint.fmpq
#: the largest decimal exponent a number written as text (or a Decimal) may have: ``1e1000000000`` would make
#: ``Fraction`` compute a billion-digit power of ten (a hang), and no robot or gain needs more than Python's own
#: limit on the digits of an int read from text (4,300)
MAX_EXPONENT = 4300
_EXPONENT = re.compile(r"[eE]\s*([+-]?\d{1,30})")
_0 = _fmpq(0)
_1 = _fmpq(1)


def to_fmpq(x, what=None, *, error=InputError) -> flint.fmpq:
    """One number, converted exactly to ``fmpq``.

    Parameters
    ----------
    x : int, float, str, Fraction, fmpq, sympy number or numpy scalar
        The number (see the module docstring for how each is read).
    what : str, optional
        The field the number came from, named in error messages.
    error : type
        The exception raised for something that is not an exact or finite
        number (:class:`~lyapkit.errors.InputError` for user data).

    Returns
    -------
    flint.fmpq

    Examples
    --------
    >>> to_fmpq("1/3"), to_fmpq(0.5), to_fmpq(sp.Rational(-2, 7))
    (1/3, 1/2, -2/7)
    >>> to_fmpq("x", "--gain Kd")
    Traceback (most recent call last):
    ...
    lyapkit.errors.InputError: --gain Kd: 'x' is not a rational number
    """
    t = type(x)  # hot paths first: LDL^T of exact matrices, exact evaluation of polynomials
    if t is _fmpq:
        return x
    if t is int:
        return _fmpq(x)
    if t is Fraction:
        return _fmpq(x.numerator, x.denominator)
    pre = f"{what}: " if what else ""
    if isinstance(x, bool):
        raise error(f"{pre}expected a number, got {x!r}")
    if isinstance(x, Integral):
        return _fmpq(int(x))
    if isinstance(x, (flint.fmpq, flint.fmpz)):
        return _fmpq(x)
    if isinstance(x, float) or getattr(getattr(x, "dtype", None), "kind", "") == "f":
        if not math.isfinite(float(x)):
            raise error(f"{pre}entry {x} is not finite")
        x = Fraction(float(x))
    elif isinstance(x, str):
        exp = _EXPONENT.search(x)
        if exp and abs(int(exp.group(1))) > MAX_EXPONENT:  # Fraction would build the power of ten first
            raise error(f"{pre}{x[:40]!r} has an exponent beyond +-{MAX_EXPONENT}")
        try:
            x = Fraction(x)
        except (ValueError, ZeroDivisionError):
            raise error(f"{pre}{x[:40]!r} is not a rational number") from None
    elif isinstance(x, sp.Basic):
        x = sp.Rational(x) if isinstance(x, sp.Float) and x.is_finite else x
        if not x.is_Rational:
            raise error(f"{pre}expected an exact rational number, got {x}")
        return _fmpq(int(x.p), int(x.q))
    elif isinstance(x, Decimal):
        if not x.is_finite():
            raise error(f"{pre}entry {x} is not finite")
        if abs(x.adjusted()) > MAX_EXPONENT:
            raise error(f"{pre}entry {x} has an exponent beyond +-{MAX_EXPONENT}")
        x = Fraction(x)
    if isinstance(x, Rational):
        return _fmpq(int(x.numerator), int(x.denominator))
    raise error(f"{pre}expected a rational number, got {x!r}")


def to_fraction(x) -> Fraction:
    """An exact ``fmpq`` or sympy Rational as a ``fractions.Fraction``.

    Examples
    --------
    >>> to_fraction(flint.fmpq(3, 4))
    Fraction(3, 4)
    """
    return Fraction(int(x.p), int(x.q))


def rational_matrix(M, what="matrix") -> list:
    """Exact square symmetric matrix as rows of ``fmpq``.

    Parameters
    ----------
    M : sympy Matrix, numpy array or sequence of rows
        Entries as described in the module docstring.
    what : str
        Name used in error messages.

    Examples
    --------
    >>> [[str(x) for x in r] for r in rational_matrix([[0.5, "1/3"], ["1/3", 2]])]
    [['1/2', '1/3'], ['1/3', '2']]
    """
    A = _rows(M, what)
    if not A:
        raise InputError(f"{what}: expected a non-empty square matrix")
    return A


def _rows(M, what):
    """Rows of ``fmpq`` of a square symmetric matrix (possibly empty)."""
    rows = M.tolist() if hasattr(M, "tolist") else M
    try:
        A = [[to_fmpq(x) for x in row] for row in rows]
    except TypeError:
        raise InputError(f"{what}: expected a square matrix (rows of numbers)") from None
    n = len(A)
    for i in range(n):
        if len(A[i]) != n:
            raise InputError(f"{what}: expected a non-empty square matrix")
    for i in range(n):
        Ai = A[i]
        for j in range(i):
            if Ai[j] != A[j][i]:
                raise InputError(f"{what}: not symmetric: entry ({i + 1},{j + 1}) is {Ai[j]},"
                                 f" entry ({j + 1},{i + 1}) is {A[j][i]}")
    return A


def quad(A, z) -> flint.fmpq:
    """Exact z^T A z.

    Examples
    --------
    >>> quad([[2, 1], [1, 2]], [1, -1])
    2
    """
    n = len(A)
    return sum((z[i] * A[i][j] * z[j] for i in range(n) for j in range(n)), _0)


@dataclass(frozen=True)
class LDLResult:
    """Outcome of :func:`ldl` (positive definiteness).

    Attributes
    ----------
    positive_definite : bool
        Whether every pivot is positive.
    pivots : list of fmpq
        The pivots d_1..d_k computed (up to and including a failing one).
    L : list of list of fmpq
        Unit lower-triangular factor (columns computed so far).
    failing_index : int or None
        Index of the first non-positive pivot.
    witness : list of fmpq or None
        Exact z with z^T M z = pivots[failing_index] <= 0.
    """

    positive_definite: bool
    pivots: list
    L: list
    failing_index: int | None = None
    witness: list | None = None


@dataclass(frozen=True)
class PSDResult:
    """Outcome of :func:`ldl_psd` (positive semidefiniteness).

    Attributes
    ----------
    psd : bool
        Whether the matrix is positive semidefinite.
    pivots : list of fmpq
        Pivots computed (up to the failing one).
    failing_index : int or None
        Index at which semidefiniteness failed.
    witness : list of fmpq or None
        Exact z with z^T M z < 0.
    """

    psd: bool
    pivots: list
    failing_index: int | None = None
    witness: list | None = None


def factor(A, semidefinite=False):
    """The exact LDL^T kernel: elimination without pivoting on Schur complements.

    Parameters
    ----------
    A : list of list of fmpq
        A symmetric matrix (only its lower triangle is read; not modified).
    semidefinite : bool
        Decide M >= 0 (a zero pivot passes when the rest of its column is
        zero) instead of M > 0 (every pivot must be positive).

    Returns
    -------
    tuple
        ``(holds, pivots, L, failing_index, witness)``. A failing pivot
        d_k gives y supported on k.. with y^T S y = d_k (<= 0) or, for a
        zero pivot above S[i][k] = b != 0, y = t e_k + e_i with
        y^T S y = 2 b t + S_ii = -1; the witness is z = L^{-T} (0, y), so
        z^T M z = y^T S y.

    Examples
    --------
    >>> holds, d, L, k, z = factor(rational_matrix([[1, 2], [2, 1]]))
    >>> holds, [str(p) for p in d], k, [str(x) for x in z]
    (False, ['1', '-3'], 1, ['-2', '1'])
    """
    n = len(A)
    S = [row[:i + 1] for i, row in enumerate(A)]  # lower triangle of the Schur complements
    L = [[_1 if i == j else _0 for j in range(n)] for i in range(n)]
    d = []
    for k in range(n):
        p = S[k][k]
        d.append(p)
        y = None
        if p > 0:
            for i in range(k + 1, n):
                lik = S[i][k] / p
                L[i][k] = lik
                if lik:
                    Si = S[i]
                    for j in range(k + 1, i + 1):
                        Si[j] -= lik * S[j][k]
        elif p < 0 or not semidefinite:
            y = {k: _1}
        else:  # zero pivot: semidefinite only if the column below it is zero
            i = next((i for i in range(k + 1, n) if S[i][k] != 0), None)
            if i is not None:
                y = {k: -(S[i][i] + 1) / (2 * S[i][k]), i: _1}
        if y is not None:
            z = [y.get(i, _0) for i in range(n)]
            for i in range(k - 1, -1, -1):
                z[i] = -sum((L[j][i] * z[j] for j in range(i + 1, n) if z[j]), _0)
            return False, d, L, k, z
    return True, d, L, None, None


def ldl(M) -> LDLResult:
    """Exact LDL^T of a symmetric rational matrix: decides M > 0.

    Parameters
    ----------
    M : matrix-like
        Symmetric matrix with exact entries (see :func:`rational_matrix`).

    Returns
    -------
    LDLResult

    Examples
    --------
    >>> r = ldl([[2, 1], [1, 2]])
    >>> r.positive_definite, [str(p) for p in r.pivots]
    (True, ['2', '3/2'])
    >>> r = ldl([[1, 2], [2, 1]])
    >>> r.positive_definite, str(r.pivots[-1])
    (False, '-3')
    """
    ok, d, L, k, z = factor(_rows(M, "ldl: matrix"))
    return LDLResult(ok, d, L, k, z)


def ldl_psd(M) -> PSDResult:
    """Decide M >= 0 exactly by LDL^T with zero-pivot handling.

    Elimination without pivoting on the Schur complements S. A zero pivot
    is allowed only if the rest of its column is zero (a PSD matrix with a
    zero diagonal entry has a zero row there). A negative pivot, or a zero
    pivot with S[i][k] = b != 0, gives an exact z with z^T M z < 0.

    Parameters
    ----------
    M : matrix-like
        Symmetric matrix with exact entries (see :func:`rational_matrix`).

    Returns
    -------
    PSDResult

    Examples
    --------
    >>> ldl_psd([[1, 1], [1, 1]]).psd
    True
    >>> r = ldl_psd([[0, 1], [1, 0]])
    >>> r.psd, str(quad(rational_matrix([[0, 1], [1, 0]]), r.witness))
    (False, '-1')
    """
    ok, d, _, k, z = factor(rational_matrix(M), semidefinite=True)
    return PSDResult(ok, d, k, z)


def is_pd_exact(M) -> bool:
    """Whether a symmetric rational matrix is positive definite, exactly.

    Examples
    --------
    >>> is_pd_exact([[2, 1], [1, 2]]), is_pd_exact([[1, 1], [1, 1]])
    (True, False)
    """
    return ldl(M).positive_definite


def is_psd_exact(M) -> bool:
    """Whether a symmetric rational matrix is PSD, exactly.

    Examples
    --------
    >>> is_psd_exact([[1, 2], [2, 4]]), is_psd_exact([[1, 2], [2, 3]])
    (True, False)
    """
    return ldl_psd(M).psd
