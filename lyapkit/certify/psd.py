"""Certified positive-definiteness tests of batches of float matrices and interval matrices.

The three tests :class:`lyapkit.certify.enclosure.InertiaEnclosure` proves boxes with, each a theorem
about exact real matrices computed in floats:

* :func:`cholesky_certifies`: lambda_min(M) > shift for float matrices M taken as exact, by a float
  Cholesky factorisation and Higham's backward error bound;
* :func:`interval_cholesky_certifies`: every symmetric matrix of an interval matrix is positive
  definite, by the interval Cholesky factorisation of Alefeld and Mayer with outward rounding;
* :func:`precond_certifies`: the same for [Mm - R, Mm + R] by a congruence with X = L^-T of Mm.

All are vectorised over a leading axis and written out (no LAPACK), so their verdicts are the same on
every IEEE machine.
"""

from __future__ import annotations

import numpy as np

from .polyeval import BLANKET, U, gamma

__all__ = ["factor", "factor_t", "cholesky_certifies", "cholesky_certifies_t", "interval_cholesky_certifies",
           "precond_certifies", "down", "up"]


def factor(A):
    """Float Cholesky factors L of the symmetric matrices A (N x n x n), and which ran to completion (N,).

    The textbook algorithm, written out (no LAPACK): the same summation order, and so the same result, on
    every IEEE machine. Where it fails L is unusable (its later columns are garbage)."""
    Lt, ok = factor_t(np.ascontiguousarray(np.transpose(A, (1, 2, 0))))
    return np.ascontiguousarray(np.transpose(Lt, (2, 0, 1))), ok


def factor_t(At):
    """:func:`factor` for matrices stored entry-major (n x n x N: each entry contiguous over the batch)."""
    n = At.shape[0]
    Lt = np.zeros_like(At)
    ok = np.isfinite(At).all(axis=(0, 1))
    with np.errstate(over="ignore", invalid="ignore"):  # an overflow makes a pivot -inf or NaN: not ok
        for j in range(n):
            s = At[j, j].copy()
            for k in range(j):
                s = s - Lt[j, k] * Lt[j, k]
            ok &= s > 1e-280
            d = np.sqrt(np.where(ok, s, 1.0))
            Lt[j, j] = d
            for i in range(j + 1, n):
                v = At[i, j].copy()
                for k in range(j):
                    v = v - Lt[i, k] * Lt[j, k]
                Lt[i, j] = v / d
    return Lt, ok


def cholesky_certifies(M, shift):
    """Which of the float symmetric matrices M (N x n x n, taken as exact) have lambda_min > shift (N,).

    A floating-point Cholesky factorisation (:func:`factor`) of A = fl(M - t I), t = fl(shift + c), and
    Higham's backward error bound (Accuracy and Stability of Numerical Algorithms, 2nd ed., Theorem 10.3:
    L L^T = A + Delta, |Delta| <= gamma_{n+1} |L| |L^T|, so ||Delta||_2 <= gamma_{n+1} sum_i ||L_i||^2) give
    M - shift I = L L^T - Delta - E + (t - shift) I with E the rounding of the diagonal subtraction,
    positive definite when t - shift > ||Delta||_2 + max |E_ii|, which is checked after the factorisation.
    """
    return cholesky_certifies_t(np.ascontiguousarray(np.transpose(M, (1, 2, 0))), shift)


def cholesky_certifies_t(Mt, shift):
    """:func:`cholesky_certifies` for matrices stored entry-major (n x n x N)."""
    n = Mt.shape[0]
    idx = np.arange(n)
    shift = np.broadcast_to(np.asarray(shift, float), Mt.shape[2:])
    scale = np.abs(Mt[idx, idx]).sum(axis=0) + n * np.abs(shift)
    c = 1e-12 * scale + 1e-300
    t = shift + c
    A = Mt.copy()
    A[idx, idx] -= t[None, :]
    Lt, ok = factor_t(A)
    need = (gamma(n + 1) * (Lt * Lt).sum(axis=(0, 1)) + U * np.abs(A[idx, idx]).max(axis=0)) * BLANKET
    have = (t - shift) * (1 - 4 * U)
    return ok & (have > need)


def down(x):
    """x moved one float towards -inf (elementwise)."""
    return np.nextafter(x, -np.inf)


def up(x):
    """x moved one float towards +inf (elementwise)."""
    return np.nextafter(x, np.inf)


def interval_cholesky_certifies(lo, hi):
    """Which interval matrices [lo, hi] (N x n x n, symmetric) contain only positive definite symmetric
    matrices (N,): the interval Cholesky factorisation runs to completion with positive pivots.

    Alefeld and Mayer, "The Cholesky method for interval data", Linear Algebra Appl. 194 (1993) 161-182:
    if it does, every symmetric matrix of the interval matrix is positive definite. Interval arithmetic
    in floats, every operation widened outwards by one float (a round-to-nearest result is within half a
    float of the exact one), so the enclosures are rigorous. Written out, no LAPACK: the same on every
    IEEE machine.
    """
    N, n, _ = lo.shape
    rev = np.arange(n)[::-1]  # from the last joint: a trailing block depends on the fewest joints
    lo, hi = lo[:, rev][:, :, rev], hi[:, rev][:, :, rev]
    Llo = np.zeros_like(lo)
    Lhi = np.zeros_like(hi)
    ok = np.isfinite(lo).all(axis=(1, 2)) & np.isfinite(hi).all(axis=(1, 2))
    for j in range(n):
        slo, shi = lo[:, j, j].copy(), hi[:, j, j].copy()
        for k in range(j):
            a, b = Llo[:, j, k], Lhi[:, j, k]
            sq_hi = up(np.maximum(a * a, b * b))
            sq_lo = np.where((a > 0) | (b < 0), down(np.minimum(a * a, b * b)), 0.0)
            slo, shi = down(slo - sq_hi), up(shi - sq_lo)
        ok &= slo > 1e-280
        dlo = down(np.sqrt(np.where(ok, slo, 1.0)))
        dhi = up(np.sqrt(np.where(ok, shi, 1.0)))
        Llo[:, j, j], Lhi[:, j, j] = dlo, dhi
        for i in range(j + 1, n):
            vlo, vhi = lo[:, i, j].copy(), hi[:, i, j].copy()
            for k in range(j):
                p = np.stack([Llo[:, i, k] * Llo[:, j, k], Llo[:, i, k] * Lhi[:, j, k],
                              Lhi[:, i, k] * Llo[:, j, k], Lhi[:, i, k] * Lhi[:, j, k]])
                vlo, vhi = down(vlo - up(p.max(axis=0))), up(vhi - down(p.min(axis=0)))
            q = np.stack([vlo / dlo, vlo / dhi, vhi / dlo, vhi / dhi])  # d > 0
            Llo[:, i, j], Lhi[:, i, j] = down(q.min(axis=0)), up(q.max(axis=0))
    return ok


def precond_certifies(Mm, R):
    """Which interval matrices [Mm - R, Mm + R] (N x n x n, symmetric) contain only positive definite
    symmetric matrices: a preconditioned test, tight when Mm is nearly singular.

    With X = L^-T for a float Cholesky factor L of Mm (:func:`factor`; no rigour needed: X is any
    nonsingular matrix),
    every M in the interval matrix is congruent to X^T M X = X^T Mm X + X^T (M - Mm) X, and
    |X^T (M - Mm) X| <= |X|^T R |X|; X^T Mm X (about I) is computed in floats, whose error is at most
    3 gamma_n |X|^T |Mm| |X| (two products, Higham's bound for each). So M > 0 for all of them if
    lambda_min(fl(X^T Mm X)) > || |X|^T (R + 3 gamma_n |Mm|) |X| ||_inf, which
    :func:`cholesky_certifies` decides rigorously.
    """
    N, n, _ = Mm.shape
    L, ok = factor(Mm)
    L[~ok] = np.eye(n)
    X = np.transpose(np.linalg.inv(L), (0, 2, 1))
    Xt = np.transpose(X, (0, 2, 1))
    B = np.matmul(np.matmul(Xt, Mm), X)  # two products: error <= (2 gamma_n + gamma_n^2) |X|^T |Mm| |X|
    B = (B + np.transpose(B, (0, 2, 1))) / 2  # the mean of two floats: one more rounding per entry
    aX = np.abs(X)
    err = np.matmul(np.matmul(np.transpose(aX, (0, 2, 1)), R + 3 * gamma(n) * np.abs(Mm)), aX)
    shift = (err.sum(axis=2).max(axis=1) * (1 + gamma(2 * n + 2)) * BLANKET
             + n * gamma(2) * np.abs(B).max(axis=(1, 2)))
    return ok & cholesky_certifies(B, shift)
