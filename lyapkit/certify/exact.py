"""Exact LDL^T factorisation of rational symmetric matrices.

A symmetric matrix with rational entries is positive definite if and only
if its LDL^T factorisation without pivoting exists with every pivot d_k > 0
(Sylvester's criterion in factored form). The factorisation is carried out
in exact rationals (python-flint ``fmpq``), so the verdict is a proof, and a
failing pivot yields an exact vector z with z^T M z = d_k <= 0.
"""

from __future__ import annotations

from dataclasses import dataclass

import flint

from ..algebra import to_fmpq

__all__ = ["LDLResult", "ldl"]


@dataclass(frozen=True)
class LDLResult:
    """Outcome of :func:`ldl`.

    Attributes
    ----------
    positive_definite : bool
        Whether every pivot is positive.
    pivots : list of fmpq
        The pivots d_1..d_k computed (up to and including a failing one).
    L : list of list of fmpq
        Unit lower-triangular factor (rows computed so far).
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


def ldl(M) -> LDLResult:
    """Exact LDL^T of a symmetric rational matrix (list of lists or sympy).

    Examples
    --------
    >>> r = ldl([[2, 1], [1, 2]])
    >>> r.positive_definite, [str(p) for p in r.pivots]
    (True, ['2', '3/2'])
    >>> r = ldl([[1, 2], [2, 1]])
    >>> r.positive_definite, str(r.pivots[-1])
    (False, '-3')
    """
    rows = M.tolist() if hasattr(M, "tolist") else M
    n = len(rows)
    A = [[to_fmpq(x) for x in row] for row in rows]
    for i in range(n):
        if len(A[i]) != n:
            raise ValueError("ldl: matrix must be square")
        for j in range(i):
            if A[i][j] != A[j][i]:
                raise ValueError("ldl: matrix must be symmetric")
    L = [[flint.fmpq(1) if i == j else flint.fmpq(0) for j in range(n)] for i in range(n)]
    d = []
    for k in range(n):
        dk = A[k][k] - sum((L[k][j] ** 2 * d[j] for j in range(k)), flint.fmpq(0))
        d.append(dk)
        if dk <= 0:
            return LDLResult(False, d, L, k, _witness(L, k))
        for i in range(k + 1, n):
            L[i][k] = (A[i][k] - sum((L[i][j] * L[k][j] * d[j] for j in range(k)), flint.fmpq(0))) / dk
    return LDLResult(True, d, L)


def _witness(L, k):
    """z = L^{-T} e_k restricted to the leading (k+1)x(k+1) block, so z^T M z = d_k."""
    n = len(L)
    z = [flint.fmpq(0)] * n
    z[k] = flint.fmpq(1)
    for i in range(k - 1, -1, -1):
        z[i] = -sum((L[j][i] * z[j] for j in range(i + 1, k + 1)), flint.fmpq(0))
    return z
