"""Polynomials of a robot's ring evaluated in floats over many points at once, with rigorous error bounds.

The certified bounds of :mod:`lyapkit.certify.bounds` evaluate D(q), its
gradient and bounds of its Hessian on thousands of boxes. Exact rationals
would take seconds per box on a 6-joint arm, so the polynomials are compiled
once into arrays (the distinct monomials as an exponent table, the
coefficients as a sparse matrix) and evaluated in float64 for a whole batch
of points. Every value comes with an error bound that covers both the
rounding of the evaluation and an uncertainty of the inputs, by the standard
a priori bound for sums of products (Higham, *Accuracy and Stability of
Numerical Algorithms*, 2nd ed., SIAM 2002, sec. 3.1 and 4.2):

    |fl(p(x~)) - p(x)| <= gamma_K sum_m |c_m| |x~^m| + L_p r (1 + r)^deg,
    gamma_K = K u / (1 - K u),  K = deg + terms + 1,  u = 2^-53,

where |x - x~| <= r componentwise, |x|, |x~| <= 1 + r, and
L_p = sum_m |c_m| deg(m) (every input of these rings is a cosine, a sine or
a prismatic variable scaled into its range; see :class:`PolyArray`).
The bound is evaluated in floats too, so it is inflated by a blanket factor
(1 + 1e-9), far above the relative rounding of any sum of fewer than 10^6
non-negative terms.

Underflow is not covered by the relative model (a product below 2^-1022
loses relative accuracy, one below 2^-1075 becomes 0: an inertia of 1e-324
would evaluate to exactly 0 with a zero error bound). Each product and the
coefficient's conversion may add an absolute error of at most
eta = 2^-1074 (Higham, sec. 2.1, the model with underflow; sums are exact
in the subnormal range), later multiplied by factors of at most 1 + r, so
every error bound also carries

    eta (1 + r)^deg (L_p + 2 terms + 1),

which a term of a double of normal size leaves unchanged.
"""

from __future__ import annotations

import numpy as np
import scipy.sparse

from ..errors import ModelError

__all__ = ["PolyArray", "U", "gamma", "BLANKET", "ETA"]

#: unit roundoff of float64
U = 2.0 ** -53
#: factor covering the rounding of error bounds computed in floats (sums of non-negative terms)
BLANKET = 1.0 + 1e-9
#: the largest absolute error of one float64 product under underflow (the smallest subnormal)
ETA = 2.0 ** -1074


def gamma(k) -> float:
    """gamma_k = k u / (1 - k u) (Higham's constant), k < 1/u."""
    k = np.asarray(k, dtype=float)
    return k * U / (1.0 - k * U)


class PolyArray:
    """A list of polynomials of one ring (``flint.fmpq_mpoly``) compiled for batched float evaluation.

    Parameters
    ----------
    polys : list of fmpq_mpoly
        Polynomials in the ring's variables; all of one context.
    nvars : int
        The number of variables of the context.
    scales : sequence, optional
        Exact positive numbers (int or fmpq) per variable: the compiled polynomial is p(scale * y), to be
        evaluated at y = x / scale (so that every input has |y| <= 1, as the error bound assumes; used for
        prismatic variables, whose ranges may exceed 1).

    Notes
    -----
    ``evaluate(X, r)`` gives the values at the rows of X (B x nvars) and their
    error bounds for exact inputs within r of X; ``abs_bound(Ub)`` the upper
    bound sum_m |c_m| prod Ub^m of sup |p| over every point with |x_v| <= Ub_v.
    """

    def __init__(self, polys, nvars, scales=None):
        self.n_polys = len(polys)
        index, rows, cols, coeffs = {}, [], [], []
        deg_terms, lips, absc, tiny = [], [], [], []
        for k, p in enumerate(polys):
            terms = 0
            lip = 0.0
            dmax = 0
            for monom, c in zip(p.monoms(), p.coeffs()):
                m = tuple(map(int, monom))
                j = index.setdefault(m, len(index))
                if scales is not None:
                    for v, e in enumerate(m):
                        if e and scales[v] is not None:
                            c = c * scales[v] ** e
                try:
                    cf = int(c.p) / int(c.q)  # int / int is correctly rounded: relative error <= u
                except OverflowError:
                    digits = int((abs(int(c.p)).bit_length() - int(c.q).bit_length()) * 0.30103)
                    raise ModelError(f"a coefficient of polynomial {k + 1} is beyond the float range "
                                     f"(about 10^{digits}): no float enclosure of it") from None
                rows.append(k)
                cols.append(j)
                coeffs.append(cf)
                d = sum(m)
                dmax = max(dmax, d)
                lip += abs(cf) * d
                terms += 1
            deg_terms.append(dmax + terms + 2)  # +2: coefficient conversion and its product
            lips.append(lip * (1 + 4 * U) * BLANKET)
            absc.append(dmax)
            tiny.append(ETA * (lip * (1 + 4 * U) + 2 * terms + 1) * BLANKET)  # underflow, see the module text
        self.exponents = (np.array(list(index), dtype=np.int64).reshape(len(index), nvars) if index
                          else np.zeros((0, nvars), dtype=np.int64))
        shape = (self.n_polys, len(index))
        self.C = scipy.sparse.csr_matrix((np.array(coeffs, float), (rows, cols)), shape=shape)
        self.C_abs = abs(self.C)
        self.gam = gamma(np.array(deg_terms, float)) if polys else np.zeros(0)
        self.lip = np.array(lips, float)
        self.maxdeg = np.array(absc, float)
        self.tiny = np.array(tiny, float)
        self.used = [v for v in range(nvars) if len(index) and self.exponents[:, v].any()]
        self.top = {v: int(self.exponents[:, v].max()) for v in self.used}
        self._nonzero = {v: np.flatnonzero(self.exponents[:, v]) for v in self.used}

    def _monomials(self, X):
        """Values of the distinct monomials at the rows of X, as M x B (one row per monomial: the gathers and
        products below then move whole contiguous rows), by tables of powers."""
        B = X.shape[0]
        out = np.ones((self.exponents.shape[0], B))
        for v in self.used:
            pw = np.empty((self.top[v] + 1, B))
            pw[0] = 1.0
            for e in range(1, self.top[v] + 1):
                pw[e] = pw[e - 1] * X[:, v]
            idx = self._nonzero[v]  # only the monomials that contain x_v
            out[idx] *= pw[self.exponents[idx, v]]
        return out

    def evaluate(self, X, r=0.0, chunk=2_000_000):
        """Values (B x P) of the polynomials at the rows of X and rigorous bounds of their errors.

        ``r``: a bound of |x - X| for the exact inputs x (a float or a length-B array), with |x_v| <= 1 + r
        for every variable the polynomials use (cosines, sines, scaled prismatic variables).
        """
        X = np.asarray(X, float)
        B = X.shape[0]
        vals, errs = np.empty((B, self.n_polys)), np.empty((B, self.n_polys))
        r = np.broadcast_to(np.asarray(r, float), (B,))
        step = max(1, chunk // max(1, self.exponents.shape[0]))
        for a in range(0, B, step):
            mono = self._monomials(X[a:a + step])
            vals[a:a + step] = (self.C @ mono).T
            absum = (self.C_abs @ np.abs(mono)).T
            rr = r[a:a + step, None]
            grow = (1.0 + rr) ** np.maximum(self.maxdeg[None, :], 1.0)
            errs[a:a + step] = (self.gam[None, :] * absum + self.lip[None, :] * rr * grow
                                + self.tiny[None, :] * grow) * BLANKET
        return vals, errs

    def abs_bound(self, Ub, chunk=2_000_000):
        """Upper bounds (B x P) of sup |p| over all x with |x_v| <= Ub_v (rows of Ub, non-negative)."""
        Ub = np.asarray(Ub, float)
        B = Ub.shape[0]
        out = np.empty((B, self.n_polys))
        step = max(1, chunk // max(1, self.exponents.shape[0]))
        for a in range(0, B, step):
            mono = self._monomials(Ub[a:a + step])
            out[a:a + step] = (self.C_abs @ mono).T
        grow = np.maximum(Ub, 1.0).max(axis=1, keepdims=True) ** np.maximum(self.maxdeg[None, :], 1.0)
        return (out * (1.0 + self.gam[None, :]) + self.tiny[None, :] * grow) * BLANKET
