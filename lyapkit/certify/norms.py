"""Certified bounds of norms over the configuration box: k_c >= ||C(q, qd)||_2 / ||qd||, k_g >= ||dg/dq||_2.

The **Coriolis and gravity-gradient bounds** ||C(q, qd)||_2 <= k_c ||qd||_2 and
  ||dg/dq||_2 <= k_g on the same box, each the smallest of several sound
  bounds. The **norm search** (:func:`norm_search`, :func:`coriolis_boxes`,
  :func:`gravity_boxes`) is a best-first branch and bound over boxes: for k_c,
  ||C(q, qd)|| <= ||qd|| sqrt(lambda_max(sum_i C_i^T C_i)) (Cauchy-Schwarz,
  C_i = dC/dqd_i; likewise with C_i C_i^T), the Christoffel coefficients
  C_i[k, j] = (dD_kj/dq_i + dD_ki/dq_j - dD_ij/dq_k) / 2 (checked exactly
  against the model's C) get enclosures per box from D's Taylor enclosure,
  and lambda_max is bounded by the Perron root of the entrywise bounds
  (Collatz-Wielandt, :func:`perron_upper`), by Weyl's inequality around the
  centre, or by the vertex matrices of a second-order form (lambda_max is
  convex); every entry is capped by its global bound from D's Fourier series
  (the Christoffel combination taken per frequency). For k_g the same on the
  entries of dg/dq, and, for revolute joints, the vertex matrices of dg/dq at
  three points per arc (:meth:`~lyapkit.certify.bezier.ArcVertices.vertex_norms`:
  dg/dq is multi-affine in (cos q_k, sin q_k), so there is no remainder), beside
  the spectrum search of the inertia bounds. The
  coefficient sums (sum_i ||dC/dqd_i||_F^2 bounded entrywise, and likewise for
  dg/dq) remain as caps. The search's budget is a count of boxes
  (:data:`NORM_BOXES`), so the result is the same on every machine. The search
  itself, its partitions and their disk cache are :mod:`lyapkit.certify.normsearch`,
  and the k_c "seen" beside the bound (numbers only) is :mod:`lyapkit.certify.seen`
  (both re-exported here).
"""

from __future__ import annotations

import math
import weakref

import flint
import numpy as np

from ..errors import ModelError
from ..exact import to_fmpq
from .bounds import TARGET_DIGITS, default_max_boxes, inertia_bounds, one_bound, spectrum_bounds
from .normsearch import (NORM_TAG, NORM_TOL, cached_norm_search, centre_limits, check_norm_partition,
                         norm_cache_path, norm_search, perron_upper, within_tolerance)
from .enclosure import (InertiaEnclosure, abs_bound, box_text, enclosure, numeric_polys, prismatic_extent,
                        round_outward, sqrt_up, uses_prismatic, workspace_box)
from .bezier import ArcVertices
from .polyeval import BLANKET, ETA, PolyArray, gamma
from .polyeval import U as U_
from .psd import cholesky_certifies
from .seen import coriolis_seen, coriolis_seen_search, sample_domain

__all__ = ["require_linear_in_qd", "coriolis_bound", "gravity_gradient_bound", "robot_bounds", "coriolis_seen", "coriolis_seen_search",
           "sample_domain", "coriolis_k", "coriolis_proof",
           "gravity_gradient_k", "gravity_gradient_proof", "gravity_gradient_summary", "gravity_gradient_bounds", "norm_search", "coriolis_boxes", "gravity_boxes",
           "perron_upper", "prismatic_parts", "mean_parts", "check_norm_partition", "cached_norm_search", "norm_cache_path", "within_tolerance",
           "centre_limits",
           "NORM_BOXES", "NORM_TOL", "NORM_TAG"]

_Q0 = flint.fmpq(0)


def _christoffel_polys(R, D):
    """The Christoffel coefficients of a symmetric polynomial matrix D (n x n, ring R), exactly:
    out[i][k][j] = (dD_kj/dq_i + dD_ki/dq_j - dD_ij/dq_k) / 2."""
    n = len(D)
    dD = [[[R.diff(D[a][b], i) for b in range(n)] for a in range(n)] for i in range(n)]
    half = flint.fmpq(1, 2)
    return [[[(dD[i][k][j] + dD[j][k][i] - dD[k][i][j]) * half for j in range(n)] for k in range(n)]
            for i in range(n)]


def _christoffel_of_d(robot):
    """Whether C(q, qd) is the Christoffel form of D(q), exactly in the ring:
    dC/dqd_i [k, j] = (dD_kj/dq_i + dD_ki/dq_j - dD_ij/dq_k) / 2 (what the box bounds of k_c use), with C linear
    in qd (:func:`require_linear_in_qd`, which raises otherwise)."""
    require_linear_in_qd(robot)
    n, R = robot.n, robot.ring
    want = _christoffel_polys(R, [numeric_polys(robot, row) for row in robot.D_poly])
    for k, row in enumerate(numeric_polys(robot, r) for r in robot.C_poly):
        for j in range(n):
            for i in range(n):
                if R.reduce(row[j].derivative(f"qd{i + 1}") - want[i][k][j]) != R.zero:
                    return False
    return True


def _gram_upper(cen, rad, glob=None):
    """Certified upper bounds of lambda_max(sum_i X_i^T X_i) over every X_i with |X_i - cen_i| <= rad_i
    (entrywise; arrays B x n x m x m, [b, i] the matrix X_i), and the float value at X = cen.

    Two bounds, the smaller kept: with U = |cen| + rad, x^T M x = sum_i ||X_i x||^2 <= sum_i ||U_i |x| ||^2,
    so lambda_max <= rho(sum_i U_i^T U_i) (a Perron root, :func:`perron_upper`); and by Weyl's inequality
    lambda_max <= lambda_max(M_c) + rho(R), M_c = fl(sum_i cen_i^T cen_i), R >= |M - M_c| entrywise
    (R = sum_i |cen_i|^T rad_i + rad_i^T |cen_i| + rad_i^T rad_i plus the rounding of M_c), with
    lambda_max(M_c) < t proved by a certified Cholesky factorisation of t I - M_c. ``glob`` (n x m x m),
    optional: bounds of |X_i| valid everywhere, which cap U entrywise.
    """
    B, n, m, _ = cen.shape
    K = n * m  # products per entry of each sum
    Ub = (np.abs(cen) + rad) * (1 + U_) + ETA
    if glob is not None:
        Ub = np.minimum(Ub, glob[None])
    A = np.abs(cen)
    N, Mc, R, Ma = (np.zeros((B, m, m)) for _ in range(4))
    for i in range(n):
        for k in range(m):
            u, c, r, a = Ub[:, i, k], cen[:, i, k], rad[:, i, k], A[:, i, k]
            N = N + u[:, :, None] * u[:, None, :]
            Mc = Mc + c[:, :, None] * c[:, None, :]
            R = R + (a[:, :, None] * r[:, None, :] + r[:, :, None] * a[:, None, :] + r[:, :, None] * r[:, None, :])
            Ma = Ma + a[:, :, None] * a[:, None, :]
    N = (N * (1 + 2 * gamma(K + 1)) + K * ETA) * BLANKET
    R = ((R * (1 + 2 * gamma(3 * K + 2)) + 3 * K * ETA) + gamma(K + 1) * Ma * (1 + 2 * gamma(K + 1)) + K * ETA) * BLANKET
    perron = perron_upper(N)
    t, ev = _lambda_max_upper(Mc)  # inf where the Cholesky proof fails
    weyl = (t + perron_upper(R)) * (1 + 2 * U_)
    return np.minimum(perron, np.nextafter(weyl, np.inf)), ev


def _top_eigenvalues(A):
    """The float largest eigenvalues of float symmetric matrices A (B x n x n); NaN for a matrix with an entry that
    is not finite (an overflowed product: LAPACK does not converge on it, and no bound is wanted there)."""
    finite = np.isfinite(A).all(axis=(1, 2))
    ev = np.full(A.shape[0], np.nan)
    if finite.any():
        ev[finite] = np.linalg.eigvalsh(A[finite])[:, -1]
    return ev


def _lambda_max_upper(A):
    """Certified upper bounds t of lambda_max of float symmetric matrices A (... x n x n, taken as exact):
    just above the float eigenvalue, on a grid of 24-bit mantissas (the same t wherever the float eigenvalue
    differs in its last bits), proved by the certified Cholesky test of t I - A; inf where that fails (and where A
    has an entry that is not finite)."""
    shape = A.shape[:-2]
    n = A.shape[-1]
    A = A.reshape(-1, n, n)
    ev = _top_eigenvalues(A)
    finite = np.isfinite(ev)
    t = np.where(finite, ev, 0.0) + 1e-9 * np.where(finite, np.abs(np.where(np.isfinite(A), A, 0.0)).sum(axis=(1, 2)),
                                                    0.0) + 1e-300
    mant, ex = np.frexp(t)
    t = np.ldexp(np.ceil(mant * 2.0 ** 24), ex - 24)
    with np.errstate(invalid="ignore", over="ignore"):
        proved = cholesky_certifies(np.where(finite[:, None, None], -A, 0.0), -t) & finite
    return np.where(proved, t, np.inf).reshape(shape), ev.reshape(shape)


def _sym_pairs(P, Q):
    """sum over (i, k) of P[b, i, k, j] Q[b, i, k, l] + the same with P and Q swapped (B x m x m), looped in
    a fixed order."""
    B, n, m, _ = P.shape
    out = np.zeros((B, m, m))
    for i in range(n):
        for k in range(m):
            p, q = P[:, i, k], Q[:, i, k]
            out = out + (p[:, :, None] * q[:, None, :] + q[:, :, None] * p[:, None, :])
    return out


def _gram_vertex(cen, E, srad, H, frac):
    """Certified upper bounds of lambda_max(sum_i X_i^T X_i) over a box, second order in its half-widths.

    On the box, X_i = cen_i + sum_a d_a E_ia + S_i with |d_a| <= H_a, |S_i| <= srad_i (arrays: cen, srad
    B x n x m x m, E B x d x n x m x m). Then sum_i X_i^T X_i = M_c + sum_a d_a F_a + Rest,
    F_a = sum_i cen_i^T E_ia + E_ia^T cen_i, with |Rest| <= sum_i L_i^T L_i + P_i^T srad_i + srad_i^T P_i
    + srad_i^T srad_i (L_i = sum_a H_a |E_ia|, P_i = |cen_i| + L_i). lambda_max is convex, so
    lambda_max(M_c + sum_a d_a F_a) is at most its largest value at the 2^d vertices d = +-H, each bounded
    by :func:`_lambda_max_upper`; Weyl's inequality adds rho(|Rest| + the rounding of the vertex matrices).
    Split scores: each dim's first-order spread h_a ||F_a|| (a row-sum norm) plus its part ``frac`` of
    rho(|Rest|).
    """
    B, d = H.shape
    n, m = cen.shape[1], cen.shape[2]
    K = n * m
    A = np.abs(cen)
    L = np.zeros_like(cen)
    for a in range(d):
        L = L + H[:, a, None, None, None] * np.abs(E[:, a])
    L = L * (1 + gamma(2 * d + 2)) + d * ETA
    P = (A + L) * (1 + 2 * U_) + ETA
    Mc = np.zeros((B, m, m))
    Ma, LL, PS, SS = (np.zeros((B, m, m)) for _ in range(4))
    for i in range(n):
        for k in range(m):
            c, a_, l_, p_, s_ = cen[:, i, k], A[:, i, k], L[:, i, k], P[:, i, k], srad[:, i, k]
            Mc = Mc + c[:, :, None] * c[:, None, :]
            Ma = Ma + a_[:, :, None] * a_[:, None, :]
            LL = LL + l_[:, :, None] * l_[:, None, :]
            PS = PS + (p_[:, :, None] * s_[:, None, :] + s_[:, :, None] * p_[:, None, :])
            SS = SS + s_[:, :, None] * s_[:, None, :]
    F = np.stack([_sym_pairs(cen, E[:, a]) for a in range(d)], axis=1) if d else np.zeros((B, 0, m, m))
    Fa = np.stack([_sym_pairs(A, np.abs(E[:, a])) for a in range(d)], axis=1) if d else np.zeros((B, 0, m, m))
    up2 = 1 + 2 * gamma(2 * K + 2)
    # the rounding of M_c and F_a (sums of K or 2K products), then of the vertex sums M_c + sum_a s_a H_a F_a
    rnd = (gamma(K + 1) * Ma + (gamma(2 * K + 1) * Fa * H[:, :, None, None]).sum(axis=1)) * up2 + 3 * K * (d + 1) * ETA
    spread = (np.abs(F) * H[:, :, None, None]).sum(axis=1)
    rnd = rnd + gamma(d + 2) * (np.abs(Mc) + spread) * up2 + (d + 2) * ETA
    rest = ((LL + PS + SS) * up2 + 3 * K * ETA + rnd) * (1 + gamma(4)) * BLANKET
    signs = np.array(list(np.ndindex(*(2,) * d)), float) * 2 - 1 if d else np.zeros((1, 0))
    V = Mc[:, None] + np.einsum("vk,bkij->bvij", signs, F * H[:, :, None, None])
    t, ev = _lambda_max_upper(V)
    top = t.max(axis=1)
    rho = perron_upper(rest)
    bound = np.nextafter((top + rho) * (1 + 2 * U_), np.inf)
    score = H * np.abs(F).sum(axis=3).max(axis=2) + rho[:, None] * frac
    return bound, _top_eigenvalues(Mc), score


def _christoffel(X):
    """(X[i, k, j] + X[j, k, i] - X[k, i, j]) / 2 over the last three axes (exact but for one rounding per
    sum), and the same of |X| with plus signs (what bounds its rounding and radii)."""
    t1, t2, t3 = X, np.swapaxes(X, -3, -1), np.swapaxes(X, -3, -2)
    return 0.5 * (t1 + t2 - t3), 0.5 * (np.abs(t1) + np.abs(t2) + np.abs(t3))


def _coriolis_vertex(enc, C, H):
    """The second-order bound of k_c over boxes (:func:`_gram_vertex` on both products), or None without
    the Fourier bounds of D's third derivatives."""
    got = enc.gradient_taylor(C, H)
    if got is None:
        return None
    G, EG, K, EK, RG, share = got
    n, dims = enc.n, enc.dims
    B, d = H.shape
    Gf, Rf = np.zeros((B, n, n, n)), np.zeros((B, n, n, n))
    Kf, EKf = np.zeros((B, d, n, n, n)), np.zeros((B, d, n, n, n))
    Gf[:, dims], Rf[:, dims] = G, EG + RG
    Kf[:, :, dims], EKf[:, :, dims] = K, EK
    cen, mag = _christoffel(Gf)
    E, magE = _christoffel(Kf)
    _, radR = _christoffel(Rf)
    _, radK = _christoffel(EKf)
    # |C_i(q) - cen_i - sum_a d_a E_ia| <= srad: the gradient's remainder and errors, the errors of the second
    # derivatives times H, and the rounding of cen and E (a few sums each)
    srad = radR + gamma(3) * mag
    for a in range(d):
        srad = srad + H[:, a, None, None, None] * (radK[:, a] + gamma(3) * magE[:, a])
    srad = srad * (1 + gamma(2 * d + 8)) * BLANKET + (2 * d + 8) * ETA
    frac = share / np.maximum(share.sum(axis=1, keepdims=True), 1e-300)
    b1, e1, s1 = _gram_vertex(cen, E, srad, H, frac)
    b2, e2, s2 = _gram_vertex(np.swapaxes(cen, -1, -2), np.swapaxes(E, -1, -2), np.swapaxes(srad, -1, -2), H, frac)
    return np.minimum(b1, b2), np.minimum(e1, e2), np.where((b1 <= b2)[:, None], s1, s2)


def _christoffel_sup(enc, moving=None):
    """Global bounds U[i, k, j] >= sup_q |C_i[k, j](q)| from the Fourier series of D (``enc`` its enclosure),
    or None without it. The coefficient of C_i[k, j] at frequency f is
    (i / 2) (f_i F_kj(f) + f_j F_ki(f) - f_k F_ij(f)) (f_x = 0 for a joint D does not depend on), so
    |C_i[k, j]| <= sum_f of its modulus: the float combination, plus the coefficients' errors eps times |f|,
    plus the rounding of the combination and of the sum. ``moving`` (positions in ``enc.dims``, optional): the
    bounds of the Christoffel coefficients of D minus its mean over those joints instead (:func:`mean_parts`),
    whose Fourier series is D's at the frequencies with a nonzero component in one of them."""
    got = enc.fourier_series()
    if got is None:
        return None
    F, eps, freqs = got
    if moving is not None:
        keep = np.zeros(F.shape[1], bool)
        for a in moving:
            keep |= np.asarray(freqs[a]) != 0
        F, freqs = F[:, keep], [np.asarray(f)[keep] for f in freqs]  # eps is per entry: it holds at every frequency
    n, K = enc.n, F.shape[1]
    index = {}
    for e, (a, b) in enumerate(enc.pairs):
        index[(a, b)] = index[(b, a)] = e
    fj = [np.zeros(K) for _ in range(n)]
    for a, k in enumerate(enc.dims):
        fj[k] = freqs[a]
    out = np.zeros((n, n, n))
    for i in range(n):
        for k in range(n):
            for j in range(n):
                e1, e2, e3 = index[(k, j)], index[(k, i)], index[(i, j)]
                z = fj[i] * F[e1] + fj[j] * F[e2] - fj[k] * F[e3]
                mag = np.abs(fj[i]) * np.abs(F[e1]) + np.abs(fj[j]) * np.abs(F[e2]) + np.abs(fj[k]) * np.abs(F[e3])
                err = np.abs(fj[i]) * eps[e1] + np.abs(fj[j]) * eps[e2] + np.abs(fj[k]) * eps[e3]
                term = (np.abs(z) + gamma(6) * mag) * (1 + 4 * U_) + err
                out[i, k, j] = 0.5 * term.sum() * (1 + gamma(K + 4)) * BLANKET + K * ETA
    return out


#: the largest number of vertex matrices per box (prod_k (2 K_k + 1), K_k the degree of D in joint k) for which
#: :func:`coriolis_boxes` adds the control-point bound of :func:`_coriolis_arcs`: 5^3, three joints of degree two
#: (the averaged matrices of the mean split: the UR5's and the Panda's in q2, q3, q4, the PUMA's in q2, q3). At 5^4
#: the PUMA's whole search (four joints) ends at 2.112 instead of 2.143, but that is not its k_c (the mean split's
#: 2.0967 is), and its first and cached runs of `dynamics --bounds` took 1.4 and 1.6 times as long (the vertex
#: matrices cost about 2 ms a box there); the 7-joint Panda's six joints have 5^6 = 15,625 (about 0.3 s a box)
ARC_VERTICES = 125


def _gram(X):
    """(fl(X^T X), an upper bound of ||X||_F^2) for float matrices X (B x N x m), the N products of each entry
    summed in a fixed order (elementwise: the same on every IEEE machine)."""
    B, N, m = X.shape
    ia, ib = np.triu_indices(m)
    acc = np.zeros((B, len(ia)))
    for r in range(N):
        x = X[:, r]
        acc = acc + x[:, ia] * x[:, ib]
    G = np.empty((B, m, m))
    G[:, ia, ib] = acc
    G[:, ib, ia] = acc
    return G, acc[:, ia == ib].sum(axis=1) * (1 + gamma(N * m + 1)) * BLANKET


def _gram_norms(X):
    """Certified upper bounds of ||X||_2 for float matrices X (B x N x m, taken as exact), and their float
    values: sqrt(t + e) with t >= lambda_max(fl(X^T X)) proved by :func:`_lambda_max_upper`, and e >= the
    2-norm of the rounding of fl(X^T X) (:func:`_gram`; a sum of N products per entry: at most
    gamma_N |X|^T |X| + N eta entrywise, whose 2-norm is at most gamma_N ||X||_F^2 + m N eta)."""
    B, N, m = X.shape
    G, frob = _gram(X)
    t, ev = _lambda_max_upper(G)
    lam = (t + gamma(N + 1) * frob + m * N * ETA) * (1 + 2 * U_)
    return np.nextafter(np.nextafter(np.sqrt(lam), np.inf), np.inf), np.sqrt(np.maximum(ev, 0.0))


def _gram_below(X, top):
    """Which float matrices X (B x N x m, taken as exact) have ||X||_2 <= top (B floats >= 0), proved without
    their eigenvalues: lambda_max(fl(X^T X)) < top^2 less the rounding of :func:`_gram_norms`, by the certified
    Cholesky test of that shift minus fl(X^T X) (what a re-check against a stored bound needs)."""
    B, N, m = X.shape
    G, frob = _gram(X)
    T = np.nextafter(top * top * (1 - 4 * U_) - (gamma(N + 1) * frob + m * N * ETA) * (1 + 2 * U_), -np.inf)
    with np.errstate(invalid="ignore", over="ignore"):
        return (T > 0) & cholesky_certifies(-G, -T)


def _coriolis_arcs(enc):
    """The control-point bound of k_c over boxes, with no remainder, or None (a prismatic joint, or more than
    :data:`ARC_VERTICES` vertex matrices a box).

    The Christoffel coefficients C_i[k, j] of D are, like D, multi-affine in the per-joint vectors of
    (cos q_k, sin q_k) powers, so on a box the tensor (C_i[k, j](q)) is a convex combination of its exact values
    at the tuples of the arcs' control points (:meth:`~lyapkit.certify.bezier.ArcVertices.vertex_values`). The
    bound of :func:`coriolis_boxes`, ||X(q)||_2 for X the n^2 x n stack of the C_i (rows (i, k), columns j:
    X^T X = sum_i C_i^T C_i) or of the C_i^T, is a norm of the tensor, hence convex: over the box it is at most
    its largest value at a vertex, each bounded by :func:`_gram_norms`, plus ||Err||_2 <= ||err||_F for the
    vertex values' errors err. Returns (C, H, flip) -> (per box the bound of the first stack, or of the second
    where ``flip`` (the caller picks the one smaller at the centre), inf where a dim is too wide for its
    control points; with ``enough`` (a re-check), enough itself where every vertex is proved below it by
    :func:`_gram_below`, with no eigenvalues; split scores per dim: how much the largest vertex value exceeds the
    largest at the vertices whose point in that dim is an end of the arc, on the curve, plus 1e-9 h).

    On the 7-joint Panda (six joints, 5^6 vertex matrices, too many for a search) it is 4.13 on a box of
    half-width 0.4 about the maximiser of the relaxation (3.68 sampled), where the Taylor forms give 15.9.
    """
    base = enc.arcs()  # D's own (its degrees bound the Christoffel coefficients')
    if base is None or base.vertices > ARC_VERTICES:
        return None
    n = enc.n
    X = _christoffel_polys(enc.ring, enc.Dp)
    arcs = ArcVertices(enc, polys=PolyArray([X[i][k][j] for i in range(n) for k in range(n) for j in range(n)],
                                            enc.nvars))
    if arcs.vertices > ARC_VERTICES:
        return None
    d = len(enc.dims)

    def bound(C, H, flip, enough=None):
        B = len(C)
        ub, score = np.full(B, np.inf), np.zeros((B, d))
        got = arcs.vertex_values(C, H)
        live = [b for b in range(B) if got[b] is not None]
        if not live:
            return ub, score
        vals = np.stack([got[b][0] for b in live])  # (G, E, J_1, ..., J_d)
        grid = vals.shape[2:]
        V = int(np.prod(grid))
        T = np.moveaxis(vals.reshape(len(live), n, n, n, V), 4, 1)  # (G, V, i, k, j)
        T = np.where(flip[live][:, None, None, None, None], np.swapaxes(T, 3, 4), T)
        errF = np.sqrt(np.stack([(got[b][1] ** 2).sum() for b in live]) * (1 + gamma(n ** 3 + 1))) * (1 + 2 * U_)
        X = T.reshape(len(live) * V, n * n, n)
        if enough is not None:  # a re-check: every vertex at most enough - errF (rounded down) proves the box
            top = np.nextafter((enough * (1 - 4 * U_) - errF) * (1 - 2 * U_), -np.inf)
            ok = _gram_below(X, np.repeat(np.maximum(top, 0.0), V)).reshape(-1, V).all(axis=1) & (top > 0)
            live = np.asarray(live)
            ub[live[ok]] = enough
            if ok.all():
                return ub, score
            rest = ~ok  # the leaves not proved so: their bound in full (a partition that does not re-verify)
            ub[live[rest]], score[live[rest]] = bound(C[live[rest]], H[live[rest]], flip[live[rest]])
            return ub, score
        s, est = _gram_norms(X)
        ub[live] = np.nextafter((s.reshape(-1, V).max(axis=1) + errF) * (1 + 2 * U_), np.inf)
        est = est.reshape((-1,) + grid)
        best = est.reshape(len(live), -1).max(axis=1)
        for a in range(d):
            ends = np.take(est, [0, grid[a] - 1], axis=a + 1).reshape(len(live), -1).max(axis=1)
            score[live, a] = best - ends
        return ub, score + 1e-9 * H

    return bound


def _needs_more(ub, enough):
    """Which boxes a box function's second, costlier bound is computed on: all without ``enough``; with it
    (a re-verification against a stored bound), only those whose first bound ``ub`` is above it. Any sound
    bound at most the stored one proves a leaf, so the rest need no more work."""
    return np.ones(len(ub), bool) if enough is None else ~(ub <= enough)


def coriolis_boxes(enc):
    """Box bounds of k_c from the enclosure of D (for :func:`norm_search`).

    Parameters
    ----------
    enc : InertiaEnclosure
        The enclosure of D(q) (:func:`~lyapkit.certify.enclosure.enclosure`); the model's C must be the
        Christoffel form of its D (:func:`coriolis_k` checks it exactly).

    Returns
    -------
    callable
        (centres, half-widths, enough=None) -> (per box a certified float upper bound of max ||C(q, qd)||_2 /
        ||qd|| over the box, the float value of the bound's quantity at the centre, split scores per dim); with
        ``enough``, the second-order vertex bound only on boxes whose first bound is above it.

    Notes
    -----
    The Christoffel coefficients C_i[k, j] = (G_i[k, j] + G_j[k, i] - G_k[i, j]) / 2 (G_i = dD/dq_i) get
    enclosures cen +- rad over the box from the gradient enclosure of D. Then
    ||C(q, qd) v|| = ||sum_i qd_i C_i v|| <= ||qd|| sqrt(sum_i ||C_i v||^2) = ||qd|| sqrt(v^T M v),
    M = sum_i C_i^T C_i; and likewise ||C(q, qd)^T u|| <= ||qd|| sqrt(u^T M' u), M' = sum_i C_i C_i^T
    (||C|| = ||C^T||). The smaller of the two bounds of :func:`_gram_upper` is kept.
    """
    n, dims = enc.n, enc.dims
    glob = _christoffel_sup(enc)
    arcs = _coriolis_arcs(enc)

    def bound(C, H, enough=None):
        G, R, score = enc.gradient_enclosure(C, H)
        B = len(C)
        Gf, Rf = np.zeros((B, n, n, n)), np.zeros((B, n, n, n))  # [b, i, k, j]: dD_kj / dq_i
        Gf[:, dims], Rf[:, dims] = G, R
        cen, mag = _christoffel(Gf)
        _, radsum = _christoffel(Rf)  # Rf >= 0: half the sum of the three radii
        # |C_i[k, j](q) - cen| <= the radii + the rounding of cen (two sums), every sum rounded upwards
        rad = (radsum + gamma(3) * mag) * (1 + gamma(6)) * BLANKET + 4 * ETA
        if glob is not None:  # |C - cen| <= sup |C| + |cen| on the whole torus
            rad = np.minimum(rad, (glob[None] + np.abs(cen)) * (1 + 2 * U_))
        b1, e1 = _gram_upper(cen, rad, glob)
        b2, e2 = _gram_upper(cen.transpose(0, 1, 3, 2), rad.transpose(0, 1, 3, 2),
                             None if glob is None else glob.transpose(0, 2, 1))
        lam = np.minimum(b1, b2)
        need = _needs_more(np.sqrt(lam), enough)
        vert = _coriolis_vertex(enc, C[need], H[need]) if need.any() else None
        if vert is not None:
            score[need] = np.where((vert[0] < lam[need])[:, None], vert[2], score[need])
            lam[need] = np.minimum(lam[need], vert[0])
        ub = np.nextafter(np.nextafter(np.sqrt(lam), np.inf), np.inf)
        # the control-point bound where the Taylor forms leave the box more than MEAN_SPLIT_TOL above its centre
        # value (a box within it is split by no search), of the stack smaller at the centre
        cv = np.sqrt(np.maximum(np.minimum(e1, e2), 0.0))
        need = _needs_more(ub, enough) & ~(ub <= cv * (1 + MEAN_SPLIT_TOL))
        if arcs is not None and need.any():
            a_ub, a_score = arcs(C[need], H[need], (e2 < e1)[need], enough)
            score[need] = np.where((a_ub < ub[need])[:, None], a_score, score[need])
            ub[need] = np.minimum(ub[need], a_ub)
        return ub, cv, score

    bound.arcs = arcs is not None  # whether the control-point bound is one of its bounds (for the proof's words)
    return bound


def _norm_vertex(enc, C, H):
    """Certified upper bounds of ||M(q)||_2 over boxes for a symmetric matrix M (second order in h).

    M(q) = A0 + sum_a d_a G_a + S with |S| <= the errors and the remainder (:meth:`InertiaEnclosure.taylor_first`);
    lambda_max and -lambda_min are convex, so over the box they are at most their largest values at the 2^d
    vertex matrices A0 +- h G (:func:`_lambda_max_upper` of V and -V), plus rho(|S| + the rounding of the
    vertex sums) by Weyl's inequality. Returns (bounds, split scores: h_a times the row-sum norm of G_a).
    """
    A0, E0, G, EG, Rem = enc.taylor_first(C, H)
    B, d = H.shape
    Hb = H[:, :, None, None]
    spread = (np.abs(G) * Hb).sum(axis=1)
    rest = (E0 + (EG * Hb).sum(axis=1) + Rem + gamma(d + 2) * (np.abs(A0) + spread)) * (1 + gamma(d + 4)) * BLANKET \
        + (2 * d + 6) * ETA
    signs = np.array(list(np.ndindex(*(2,) * d)), float) * 2 - 1
    V = A0[:, None] + np.einsum("vk,bkij->bvij", signs, G * Hb)
    hi, _ = _lambda_max_upper(V)
    lo, _ = _lambda_max_upper(-V)
    top = np.maximum(hi.max(axis=1), lo.max(axis=1))
    bound = np.nextafter((top + perron_upper(rest)) * (1 + 2 * U_), np.inf)
    return bound, H * np.abs(G).sum(axis=3).max(axis=2)


def gravity_boxes(enc):
    """Box bounds of ||dg/dq||_2 (for :func:`norm_search`).

    Parameters
    ----------
    enc : InertiaEnclosure
        The enclosure of the symmetric matrix dg/dq.

    Returns
    -------
    callable
        (centres, half-widths, enough=None) -> (per box a certified float upper bound of ||dg/dq||_2 over the
        box; the centre's largest |eigenvalue|; split scores per dim); with ``enough``, the vertex bounds only on
        boxes whose Perron bound is above it.

    Notes
    -----
    The bound is the smallest of: rho(|dg/dq|) <= rho(U), U the entry bounds over the box capped by the
    Fourier bounds of the entries; for every joint revolute, the vertex bound of
    :meth:`~lyapkit.certify.bezier.ArcVertices.vertex_norms` (dg/dq is multi-affine in (cos q_k, sin q_k) on a
    serial chain, so three points per joint hold each arc, the whole circle too, and there is no remainder:
    on the Panda it is 91 on boxes of half-width pi/4 in six joints, where the Taylor forms give 550); and,
    where that does not apply, the Taylor vertex bound of :func:`_norm_vertex`. Where the vertex bound is the
    smallest, a dim's split score is h times the Perron root of the Fourier bounds of d(dg/dq)/dq_k (how
    much the joint can move the matrix over the box; on the Panda, with 4,000 boxes, 73.5 against 76.0 for
    h^2 times it and 103 for h alone); else the entry bounds' scores.
    """
    glob = enc.fourier_sup()
    arcs = enc.arcs() if enc.dims else None
    decided = {"vertex": 0}  # how many boxes the vertex bound decided (for gravity_gradient_proof)
    moves = None
    if arcs is not None and glob is not None:
        moves = np.array([perron_upper(enc.fourier_sup(a)[None])[0] for a in range(len(enc.dims))])

    def bound(C, H, enough=None):
        U, A0, score = enc.entry_bounds(C, H)
        if glob is not None:  # the Fourier bounds of the entries hold on every box
            U = np.minimum(U, glob[None])
        ev = np.linalg.eigvalsh(A0)
        ub = perron_upper(U)
        need = _needs_more(ub, enough)
        if H.shape[1] and need.any():
            Cn, Hn = C[need], H[need]
            vert = np.full(len(Cn), np.inf)
            if arcs is not None:
                t, err = arcs.vertex_norms(Cn, Hn)
                vert = np.nextafter((t + perron_upper(err)) * (1 + 2 * U_), np.inf)
            rest = ~np.isfinite(vert)
            if rest.any():
                vert[rest] = _norm_vertex(enc, Cn[rest], Hn[rest])[0]
            if moves is not None:
                score[need] = np.where((vert < ub[need])[:, None], Hn * moves, score[need])
            decided["vertex"] += int((~rest & (vert <= ub[need])).sum())
            ub[need] = np.minimum(ub[need], vert)
        return ub, np.maximum(np.abs(ev[:, 0]), np.abs(ev[:, -1])), score

    bound.decided = decided
    return bound


def require_linear_in_qd(robot):
    """Refuse a model whose C(q, qd) is not linear and homogeneous in qd (exactly: C = sum_i qd_i dC/dqd_i in the
    ring). Every k_c below bounds the coefficients dC/dqd_i, so a term without qd (or of higher degree) would
    escape them; then no finite k_c with ||C(q, qd)|| <= k_c ||qd|| need exist."""
    n, R = robot.n, robot.ring
    for a, row in enumerate(robot.C_poly):
        for b, p in enumerate(numeric_polys(robot, row)):
            lin = R.zero
            for i in range(n):
                lin = lin + R.qd_(i) * p.derivative(f"qd{i + 1}")
            if R.reduce(p - lin) != R.zero:
                raise ModelError(f"{robot.name}: C[{a + 1},{b + 1}] is not linear in qd (it has a term without qd or "
                                 "of higher degree): ||C(q, qd)|| <= k_c ||qd|| has no certified k_c")


def coriolis_bound(robot):
    """Certified upper bound of k_c^2, ||C(q, qd)||_2 <= k_c ||qd||_2 on the configuration box (exact); C must be
    linear in qd (:func:`require_linear_in_qd`)."""
    require_linear_in_qd(robot)
    n = robot.n
    xmax = prismatic_extent(robot)
    total = _Q0
    for i in range(n):
        for a in range(n):
            for b in range(n):
                p = numeric_polys(robot, [robot.C_poly[a][b]])[0].derivative(f"qd{i + 1}")
                total += abs_bound(robot, p, xmax) ** 2
    return total


def gravity_gradient_bound(robot):
    """Certified k_g^2 with ||dg/dq||_2 <= k_g on the configuration box (exact upper bound of k_g^2)."""
    n = robot.n
    g = numeric_polys(robot, robot.g_poly)
    xmax = prismatic_extent(robot)
    total = _Q0
    for a in range(n):
        for k in range(n):
            total += abs_bound(robot, robot.ring.diff(g[a], k), xmax) ** 2
    return total


def prismatic_parts(robot, matrix):
    """(A, B, xmax) with matrix = A + B: A its entries with every prismatic joint variable at 0 (functions of the
    revolute joints only), B the rest (every term has a prismatic variable), xmax the bounds |x_i| <= xmax_i of
    the prismatic variables (:func:`~lyapkit.certify.enclosure.prismatic_extent`); None for a platform, a matrix
    that depends on no prismatic joint, or a prismatic joint without limits.

    What the split norm bounds use (:func:`gravity_gradient_bounds`, :func:`coriolis_k`): ||M|| <= sup ||A|| +
    sup ||B|| on the box |x_i| <= xmax_i, the first by the revolute machinery (the Fourier series and vertex
    matrices of the norm searches, which do not apply to a prismatic variable), the second by coefficient sums.
    On the stock Panda the prismatic joints are its fingers, of 15 g each: B is small."""
    if robot.chain.platform is not None:
        return None
    pris = [i for i in range(robot.n) if robot.kinds[i] == "prismatic"]
    if not pris or not uses_prismatic(robot, [p for row in matrix for p in row]):
        return None
    try:
        xmax = prismatic_extent(robot)
    except ModelError:  # a prismatic joint without limits: no finite coefficient bound
        return None
    zero = {f"p{i + 1}": 0 for i in pris}
    A = [[p.subs(zero) for p in row] for row in matrix]
    B = [[p - a for p, a in zip(row, arow)] for row, arow in zip(matrix, A)]
    return A, B, xmax


def _row_sum_bound(robot, B, xmax):
    """An exact bound of sup ||B||_2 on the box: ||B||_2 <= sqrt(||B||_1 ||B||_inf) <= the larger of the largest
    row and column sums of sup |B_ij| (:func:`~lyapkit.certify.enclosure.abs_bound`)."""
    U = [[abs_bound(robot, p, xmax) for p in row] for row in B]
    rows = max((sum(row, _Q0) for row in U), default=_Q0)
    cols = max((sum((row[j] for row in U), _Q0) for j in range(len(U))), default=_Q0) if U else _Q0
    return max(rows, cols)


def _split_search(robot, matrix, name, kind, boxes, progress):
    """The revolute part of a split (:func:`prismatic_parts`): (the :func:`cached_norm_search` record of
    ``boxes(enc)`` on the enclosure of A, named ``name``; B; xmax; that enclosure), or None where the split does not
    apply, A is constant or the search gives no bound."""
    parts = prismatic_parts(robot, matrix)
    if parts is None:
        return None
    A, B, xmax = parts
    try:
        enc = InertiaEnclosure(robot, A, name=name)
    except ModelError:
        return None
    if not enc.dims:
        return None
    nb = cached_norm_search(enc, kind, boxes(enc), NORM_BOXES, NORM_TOL, progress)
    return None if nb["bound"] is None else (nb, B, xmax, enc)


def _split_gravity(robot, K, progress):
    """k_g by :func:`prismatic_parts`: the norm search of dg/dq with the prismatic joints at 0 plus the row-sum
    bound of the rest; a dict (``k_g_split`` exact, ``k_g_split_rest``, the search's ``boxes``, ``complete``,
    ``cached``) or None."""
    got = _split_search(robot, K, "dg/dq with the prismatic joints at 0", "k_g", gravity_boxes, progress)
    if got is None:
        return None
    nb, B, xmax, _ = got
    rest = _row_sum_bound(robot, B, xmax)
    return {"k_g_split": round_outward(nb["bound"] + rest, up=True, digits=TARGET_DIGITS), "k_g_split_rest": rest,
            "k_g_split_boxes": nb["boxes"], "k_g_split_leaves": nb["leaves"], "k_g_split_complete": nb["complete"],
            "k_g_split_cached": nb["cached"],
            "k_g_split_small": _small_rest(rest, nb["bound"])}


def _small_rest(rest, bound):
    """Whether a split's rest is at most :data:`NORM_TOL` of the revolute part's bound: then the whole matrix's
    search is not run. The true maximum is at least sup ||A|| - rest, so where A's search closed within its
    tolerance the split is within about twice it and no search of the whole matrix can do much better; where
    A's search ended at its budget (the stock Panda's k_g) the gap is that search's, which the whole matrix's
    search (no Fourier or vertex bounds) does not close either (the stock Panda's: 72.2 and 198 against the
    splits' 19.0 and 74.1). Else both are run, and the smaller bound is kept (a heavy prismatic link: the whole
    matrix's search is the better one)."""
    return rest <= to_fmpq(NORM_TOL) * bound


_GRAVITY = weakref.WeakKeyDictionary()


def gravity_gradient_k(robot):
    """k_g >= ||dg/dq||_2 on the configuration box (exact), and the domain it holds on.

    dg/dq is the Hessian of the potential energy, a symmetric matrix, so ||dg/dq||_2 is its largest
    |eigenvalue|. The smallest of three sound bounds (see :func:`gravity_gradient_bounds`): the spectrum
    search of the inertia bounds (-k I <= dg/dq <= k I), the box search for max ||dg/dq||_2 (by the vertex
    matrices of :func:`gravity_boxes` where every joint is revolute, else by entrywise bounds and Perron roots
    capped by the Fourier series of the entries), and the coefficient sum sqrt(sum_ak sup |d g_a / dq_k|^2).
    """
    k, where, _ = gravity_gradient_proof(robot)
    return k, where


def _gravity_decided(robot):
    """(k_g, the domain, which bound decided it: "coefficients", "split", "norm" or "spectrum", the record of
    :func:`gravity_gradient_bounds`): what :func:`gravity_gradient_proof` and :func:`gravity_gradient_summary` word."""
    where = box_text(robot) if robot.chain.platform is not None or uses_prismatic(robot, robot.g_poly) else "all q"
    coeff = round_outward(sqrt_up(gravity_gradient_bound(robot)), up=True)
    b = gravity_gradient_bounds(robot)
    if b is None or coeff <= b["k_g"]:
        return coeff, where, "coefficients", b
    if b.get("k_g_split") is not None and b["k_g"] == b["k_g_split"]:
        return b["k_g"], where, "split", b
    if b.get("k_g_norm") is not None and b["k_g"] == b["k_g_norm"]:
        return b["k_g"], where, "norm", b
    return b["k_g"], where, "spectrum", b


def _split_rest_words(b):
    """The prismatic terms' part of a split k_g, in words."""
    return (f"plus {float(b['k_g_split_rest']):.3g} for the terms of the prismatic joints (row sums of their "
            "coefficient bounds for |x| up to the largest magnitude of the limits)")


def gravity_gradient_proof(robot):
    """(k_g, the domain, how it was proved): :func:`gravity_gradient_k` with a sentence naming the bound that
    decided it (for reports; a re-check of a cached partition is said to be one)."""
    k, where, which, b = _gravity_decided(robot)
    if which == "coefficients":
        return k, where, "from the coefficient sum sqrt(sum_ak sup |d g_a / d q_k|^2)"
    if which == "split":
        boxes, close = b["k_g_split_boxes"], _closeness(b["k_g_split_complete"])
        if b["k_g_split_cached"]:
            search = (f"the cached partition of a norm search of dg/dq with the prismatic joints at 0, its {boxes} "
                      f"leaves re-verified now ({close})")
        else:
            search = f"a norm search of dg/dq with the prismatic joints at 0 over {boxes} boxes ({close})"
        return k, where, f"from {search}, {_split_rest_words(b)}"
    if which == "norm":
        v, total = b.get("k_g_vertex_boxes", 0), b["k_g_norm_boxes"]
        how = ("the vertex matrices of dg/dq at three points per arc" if v == total else
               "entrywise bounds, Perron roots and Taylor forms" if v == 0 else
               f"the vertex matrices of dg/dq at three points per arc on {v} of them, entrywise bounds, Perron "
               "roots and Taylor forms on the others")
        close = _closeness(b["k_g_norm_complete"])
        if b.get("k_g_norm_cached"):
            return k, where, (f"from the cached partition of a norm search, its {total} leaves re-verified now "
                              f"({how}), {close}")
        return k, where, f"from a norm search over {total} boxes ({how}), {close}"
    return k, where, f"from the spectrum search of dg/dq over {b['boxes']} boxes (-k_g I <= dg/dq <= k_g I)"


def gravity_gradient_summary(robot):
    """The sentence of :func:`gravity_gradient_proof` in the words of the dynamics report: the bound that decided k_g
    and, for a norm search, its partition's leaves and whether it closed within its tolerance; the same on a first
    run and on a re-check of its cached partition (same leaves, same closeness), so the report is too."""
    _, _, which, b = _gravity_decided(robot)
    if which == "split":
        return (f"from a norm search of dg/dq with the prismatic joints at 0 "
                f"({_partition_words(b['k_g_split_leaves'], b['k_g_split_complete'])}), {_split_rest_words(b)}")
    if which == "norm":
        return f"from a norm search of dg/dq ({_partition_words(b['k_g_norm_leaves'], b['k_g_norm_complete'])})"
    return gravity_gradient_proof(robot)[2]


def _partition_words(leaves, complete, of="", tol=NORM_TOL):
    """A norm search's proof in words that a re-check of its cached partition repeats: its leaves and closeness."""
    return f"a partition of {leaves} box{'' if leaves == 1 else 'es'}, {_closeness(complete, of, tol)}"


def _closeness(complete, of="", tol=NORM_TOL):
    """How far a norm search's bound is from what it saw, in words (the same for the search and a re-check of
    its cached partition, :func:`~lyapkit.certify.normsearch.within_tolerance`); ``of``: what the value is of."""
    return (f"{'within' if complete else 'not within'} {tol * 100:g} % of the largest value {of + ' ' if of else ''}"
            "seen at a box centre")


#: box budget of the k_g spectrum search (its matrix depends on fewer joints than D)
GRAVITY_BOXES = 6000
#: its budget where the norm search has the vertex bounds of :func:`gravity_boxes` (every joint revolute)
GRAVITY_SPECTRUM_BOXES = 200
#: box budget of the k_g (and k_c) norm search by Perron roots (:func:`norm_search`)
NORM_BOXES = 4000


def gravity_gradient_bounds(robot, progress=None):
    """Certified bounds of the spectrum of dg/dq (k_g = the larger magnitude), with the extremes seen;
    None when dg/dq is not symmetric. Computed once per model (tolerance 0.02, :data:`GRAVITY_BOXES`).

    ``k_g`` is the smaller of the spectrum bounds' magnitude and the norm search's bound
    (:func:`cached_norm_search` with the box function of :func:`gravity_boxes`: ``k_g_norm``, ``k_g_norm_boxes``,
    ``k_g_norm_complete``, ``k_g_norm_cached``); ``k_g_seen`` the largest ||dg/dq||_2 seen by either. ``progress`` (optional) is told
    the boxes of both searches as they go.
    """
    if robot in _GRAVITY:
        return _GRAVITY[robot]
    R = robot.ring
    g = numeric_polys(robot, robot.g_poly)
    K = [[R.diff(g[a], k) for k in range(robot.n)] for a in range(robot.n)]
    try:
        # a platform's on its workspace box, like D's (its pose angles chart only that box; the seen values too)
        enc = InertiaEnclosure(robot, K, name="dg/dq", box=workspace_box(robot))
    except ModelError:
        out = None
    else:
        # with the vertex bounds of gravity_boxes the norm search decides k_g (the Panda: 76.0 against the
        # spectrum search's 263 with 2,046 boxes): the spectrum search then keeps a small budget, for its samples;
        # so it does where the prismatic joints are split off (prismatic_parts: the stock Panda's fingers)
        split = _split_gravity(robot, K, progress)
        budget = (GRAVITY_BOXES if split is None and (enc.arcs() is None or enc.fourier_sup() is None)
                  else GRAVITY_SPECTRUM_BOXES)
        b = spectrum_bounds(enc, tol=0.02, max_boxes=min(budget, default_max_boxes(enc)), samples=1000,
                            progress=progress)
        kg = max(abs(b["d_min"]), abs(b["d_max"]))
        seen = max(abs(b["d_min_seen"]), abs(b["d_max_seen"]))
        out = {**b, "k_g": kg, "k_g_seen": seen}
        if split is not None:  # the prismatic terms split off (the whole matrix gets no Fourier or vertex bounds)
            out.update(split, k_g=min(kg, split["k_g_split"]))
        if enc.dims and not (split is not None and split["k_g_split_small"]):
            fn = gravity_boxes(enc)
            nb = cached_norm_search(enc, "k_g", fn, NORM_BOXES, NORM_TOL, progress)
            out.update(k_g=out["k_g"] if nb["bound"] is None else min(out["k_g"], nb["bound"]),
                       k_g_seen=max(seen, nb["seen"]),
                       k_g_norm=nb["bound"], k_g_vertex_boxes=fn.decided["vertex"],
                       k_g_norm_boxes=nb["boxes"], k_g_norm_leaves=nb["leaves"], k_g_norm_complete=nb["complete"],
                       k_g_norm_cached=nb["cached"])
    _GRAVITY[robot] = out
    return out


_CORIOLIS = weakref.WeakKeyDictionary()
#: largest C (polynomial terms) whose sum_i C_i^T C_i is searched as a polynomial matrix; beyond it the
#: products take long and the search does not close (the UR5, 3,776 terms: 10 s for 33.2 against 3.03 seen).
#: The PUMA (1,193 terms) is searched: k_c = 2.18 in 1.9 s. Every arm also gets the norm search of
#: :func:`coriolis_boxes`, which needs no products of polynomials
CORIOLIS_TERMS = 1500


#: box budget of the polynomial-matrix k_c search
CORIOLIS_BOXES = 3000


def coriolis_k(robot, progress=None):
    """k_c >= ||C(q, qd)||_2 / ||qd|| on the configuration box (exact), and what was seen.

    With C(q, qd) = sum_i qd_i C_i(q): ||C x|| = ||[C_1 x ... C_n x] qd|| <= ||qd|| sqrt(x^T M x) with
    M = sum_i C_i^T C_i, so k_c <= sqrt(lambda_max(M(q))) maximised over the box. The smallest of three
    sound bounds: for a C of at most :data:`CORIOLIS_TERMS` terms, M as a polynomial matrix searched by the
    branch and bound of the inertia bounds; for a C that is the Christoffel form of D (checked exactly),
    the norm search of :func:`coriolis_boxes` on D's enclosure (entrywise bounds of the Christoffel
    coefficients per box, from D's Taylor enclosure and capped by D's Fourier series, and Perron roots or
    Weyl's inequality; :data:`NORM_BOXES`); and the coefficient sum. Returns (k_c, sqrt of the largest
    lambda_max(M) seen at evaluated points or None), computed once per model; ``progress`` (optional) is told
    the boxes of the searches as they go. :func:`coriolis_proof` says which bound decided it.
    """
    got = _coriolis_record(robot, progress)
    return got["k_c"], got["seen"]


def coriolis_proof(robot):
    """(k_c, how it was proved): :func:`coriolis_k` with a sentence naming the bound that decided it (for reports:
    the search's boxes, whether it closed within its tolerance, a cached partition re-verified)."""
    got = _coriolis_record(robot)
    return got["k_c"], got["how"]


_RELAXATION = "sqrt(lambda_max(sum_i C_i^T C_i))"


def _coriolis_record(robot, progress=None):
    """The record behind :func:`coriolis_k` and :func:`coriolis_proof` (``k_c``, ``seen``, ``how``), computed once
    per model."""
    if robot in _CORIOLIS:
        return _CORIOLIS[robot]
    n, R = robot.n, robot.ring
    best = round_outward(sqrt_up(coriolis_bound(robot)), up=True)
    how = "from the coefficient sum sqrt(sum_i ||dC/dqd_i||_F^2) of entrywise bounds over the domain"
    seen = None

    def searched(nb, what, tol=NORM_TOL):  # the same words on a first run and on a re-check of its cached partition
        return (f"from a norm search of {what} "
                f"({_partition_words(nb['leaves'], nb['complete'], 'of ' + _RELAXATION, tol)})")

    if robot.chain.platform is None and _christoffel_of_d(robot):
        enc = enclosure(robot)
        split = _split_coriolis(robot, progress) if enc.dims else None
        prismatic_words = ("the terms of the prismatic joints (the Frobenius norm of their Christoffel coefficients "
                           "for |x| up to the largest magnitude of the limits)")
        if split is not None and split["bound"] < best:  # the prismatic terms split off: the revolute machinery on the rest
            best = split["bound"]
            how = (searched(split["search"], "the Christoffel coefficients of D(q) with the prismatic joints at 0")
                   + f", plus {float(split['rest']):.3g} for {prismatic_words}")
        if enc.dims and not (split is not None and split["small"]):
            fn = coriolis_boxes(enc)
            nb = cached_norm_search(enc, "k_c", fn, NORM_BOXES, NORM_TOL, progress)
            seen = nb["seen"]
            if nb["bound"] is not None and nb["bound"] < best:
                methods = ("Perron roots, Weyl's inequality, vertex matrices and the arcs' control points" if fn.arcs
                           else "Perron roots, Weyl's inequality and vertex matrices")
                best, how = nb["bound"], searched(nb, f"the Christoffel coefficients by {methods}, capped by D's "
                                                      "Fourier series")
        # the mean split of the revolute part: D itself, or D with the prismatic joints at 0 (the stock Panda's wrist)
        # plus the prismatic rest, not tried where that rest alone is above the k_c found
        part = enc if split is None else split["enc"]
        if part.dims and (split is None or split["rest"] < best):
            mean = _mean_split_coriolis(robot, part, best if split is None else split["search"]["bound"], progress)
            total = None
            if mean is not None:
                total = mean["bound"] if split is None else round_outward(mean["bound"] + split["rest"], up=True,
                                                                           digits=TARGET_DIGITS)
            if total is not None and total < best:
                joints = ", ".join(f"q{k + 1}" for k in mean["joints"])
                of, minus, tail = (("D(q)", "the rest, D(q) minus that mean", "") if split is None else
                                   ("D(q) with the prismatic joints at 0,", "that part minus its mean",
                                    f", plus {float(split['rest']):.3g} for {prismatic_words}"))
                best = total
                how = (searched(mean["search"], f"the Christoffel coefficients of {of} averaged over {joints}",
                                MEAN_SPLIT_TOL)
                       + f", plus {float(mean['rest']):.3g} for {minus} (the Fourier caps of its Christoffel "
                       f"coefficients over the whole domain){tail}")
    if sum(len(p) for row in robot.C_poly for p in row) <= CORIOLIS_TERMS:  # small: M as polynomials too
        Cp = [numeric_polys(robot, row) for row in robot.C_poly]
        Ci = [[[Cp[a][b].derivative(f"qd{i + 1}") for b in range(n)] for a in range(n)] for i in range(n)]
        M = [[None] * n for _ in range(n)]
        for a in range(n):
            for b in range(a, n):
                acc = R.zero
                for i in range(n):
                    for k in range(n):
                        acc = acc + Ci[i][k][a] * Ci[i][k][b]
                M[a][b] = M[b][a] = R.reduce(acc)
        try:
            enc = InertiaEnclosure(robot, M, name="sum_i C_i^T C_i")
        except ModelError:
            pass
        else:
            seen_lo, seen_hi = enc.seen(1000)
            d_max, _, used, done = one_bound(enc, seen_hi, True, 0.02, min(CORIOLIS_BOXES, default_max_boxes(enc)),
                                             progress, [seen_lo, seen_hi])
            k = round_outward(sqrt_up(d_max), up=True)
            if k < best:
                best = k
                over = f"{used} boxes" if used else "its structural bound"
                how = (f"from the spectrum search of sum_i C_i^T C_i as a polynomial matrix ({over}, "
                       + ("within" if done else "not within") + " 2 % of the largest lambda_max seen)")
            seen = max(seen or 0.0, math.sqrt(max(seen_hi, 0.0)))
    _CORIOLIS[robot] = {"k_c": best, "seen": seen, "how": how}
    return _CORIOLIS[robot]


#: the mean split of k_c (:func:`_mean_split_coriolis`): at most this many of the last joints D depends on are
#: averaged out
MEAN_SPLIT_JOINTS = 3
#: it is preferred where the rest's bound is at most this part of the k_c found before it (otherwise the most joints
#: whose rest's bound is below that k_c are averaged, and the split kept only where it is tighter)
MEAN_SPLIT_SHARE = 0.1
#: and where the mean depends on at most this many joints (a search its budget closes; on the 7-joint Panda the mean
#: over q7 alone passes the share, 0.386 against 15.9, but leaves five joints, and its search ends on the Fourier
#: caps as the whole matrix's does: 15 s for nothing)
MEAN_SPLIT_DIMS = 4
#: the averaged matrix's search: its box budget and tolerance (it depends on fewer joints, so its boxes go further;
#: with the control-point bound of :func:`_coriolis_arcs` the UR5's in q2, q3, q4 closes within 0.5 % after 1,423
#: boxes, 3.02217 against 3.0089 seen, the PUMA's after 147 and the 7-joint Panda's in q2, q3, q4 after 1,443,
#: 3.04211 against 3.0273; with the Taylor forms alone they took 6,224 and 402 boxes, and the Panda's used all
#: 48,000 for 3.178)
MEAN_SPLIT_BOXES = 48000
MEAN_SPLIT_TOL = 0.005


def mean_parts(robot, D, joints):
    """(A, B) with D = A + B exactly: A the mean of the polynomial matrix D over q_k uniform on the circle for the
    revolute joints k of ``joints`` (:meth:`~lyapkit.algebra.TrigRing.mean`; a function of the other joints), B the
    rest (every term of B has a nonzero frequency in one of those joints)."""
    R = robot.ring
    A = [[R.mean(p, joints) for p in row] for row in D]
    return A, [[R.reduce(p - a) for p, a in zip(row, arow)] for row, arow in zip(D, A)]


def _mean_split_coriolis(robot, enc, best, progress):
    """k_c by the mean split of D (``enc`` its enclosure), or None where it does not apply.

    With D = A + B (:func:`mean_parts`, A the mean of D over the last k revolute joints D depends on), the
    Christoffel form is linear in D, so C = C_A + C_B and ||C(q, qd)|| <= ||C_A(q, qd)|| + ||C_B(q, qd)||. A depends
    on k joints fewer, so its norm search (:func:`coriolis_boxes`, :data:`MEAN_SPLIT_BOXES`, :data:`MEAN_SPLIT_TOL`)
    goes further than the whole matrix's, which ends on its Fourier caps; B, the part that moves with those joints, is
    bounded on the whole domain at once (:func:`_cap_norm` of its Christoffel coefficients' Fourier caps: no search).
    B's own series bounds it, so the bound holds whatever A is; D's series at the frequencies that move with those
    joints (what B's is, A being their mean) picks k first, so a k that does not apply costs almost nothing.

    k is the largest k <= :data:`MEAN_SPLIT_JOINTS` that leaves A at most :data:`MEAN_SPLIT_DIMS` joints and whose
    B bound is at most :data:`MEAN_SPLIT_SHARE` of ``best``: a light tip, like the UR5's wrist_3, whose mean leaves D
    a function of q2, q3, q4 and whose rest is bounded by 0.159 (k_c 3.32 -> 3.18; the PUMA's, over q4, q5,
    2.11 -> 2.10). Where no k is that light, the largest such k whose B bound is below ``best`` (the split could
    then still be tighter; the caller keeps the smaller): the 7-joint Panda's wrist q5, q6, q7, whose mean leaves
    q2, q3, q4 (A's search 3.04, B's caps 7.27: k_c 15.9 -> 10.31). The set with the smallest caps that leaves A
    four joints, q5, q7 (5.02), is not a tail: its A search (in q2, q3, q4, q6) closes at 3.604 with the
    control-point bound, k_c 8.63, but after 7,437 boxes and 97 s, against 7 s for the tail's. A dict (``bound``
    exact, ``search`` the record of A's search, ``rest``, ``joints``) or None."""
    dims = enc.dims
    if any(robot.kinds[k] != "revolute" for k in dims) or len(dims) < 2:
        return None
    fallback = None
    for k in range(min(MEAN_SPLIT_JOINTS, len(dims) - 1), 0, -1):
        if len(dims) - k > MEAN_SPLIT_DIMS:
            break
        U = _christoffel_sup(enc, moving=range(len(dims) - k, len(dims)))  # a guess of B's bound: D's series
        if U is None:
            return None
        guess = _cap_norm(U)
        if guess <= MEAN_SPLIT_SHARE * float(best):
            return _mean_split_at(robot, enc, dims[-k:], progress)
        if fallback is None and guess < float(best):
            fallback = dims[-k:]
    return None if fallback is None else _mean_split_at(robot, enc, fallback, progress)


def _mean_split_at(robot, enc, joints, progress):
    """:func:`_mean_split_coriolis` over the given joints: A's norm search plus B's Fourier caps (a dict), or None."""
    A, B = mean_parts(robot, enc.Dp, joints)
    names = ", ".join(f"q{j + 1}" for j in joints)
    try:  # the bound of B is its own series' (sound for any A, since B = D - A exactly); named after enc's matrix
        encA = InertiaEnclosure(robot, A, name=f"{enc.name} averaged over {names}")
        encB = InertiaEnclosure(robot, B, name=f"{enc.name} minus its mean over {names}")
    except ModelError:
        return None
    UB = _christoffel_sup(encB) if encB.dims else np.zeros((enc.n,) * 3)
    rest = np.inf if UB is None else _cap_norm(UB)
    if not encA.dims or not math.isfinite(rest):
        return None
    nb = cached_norm_search(encA, "k_c", coriolis_boxes(encA), MEAN_SPLIT_BOXES, MEAN_SPLIT_TOL, progress)
    if nb["bound"] is None:
        return None
    rest_q = flint.fmpq(*rest.as_integer_ratio())
    return {"bound": round_outward(nb["bound"] + rest_q, up=True, digits=TARGET_DIGITS), "search": nb,
            "rest": rest_q, "joints": joints}


def _cap_norm(U):
    """A certified float bound of ||C(q, qd)|| / ||qd|| everywhere from entry bounds U[i, k, j] >= sup |C_i[k, j]|
    valid everywhere: the Perron bound of :func:`_gram_upper` (Cauchy-Schwarz through sum_i C_i^T C_i, or through
    sum_i C_i C_i^T, the smaller), its square root rounded up."""
    zero = np.zeros((1,) + U.shape)
    lam = min(float(_gram_upper(zero, U[None], U)[0][0]),
              float(_gram_upper(zero, U.transpose(0, 2, 1)[None], U.transpose(0, 2, 1))[0][0]))
    return float(np.nextafter(np.nextafter(np.sqrt(lam), np.inf), np.inf))


def _split_coriolis(robot, progress):
    """k_c by :func:`prismatic_parts` of D = A + B: a dict (``bound`` exact; ``small``, whether its rest is small,
    :func:`_small_rest`; ``rest``; ``search`` the record of A's search), or None. C is linear in D (the Christoffel form, which
    the caller checked), so ||C(q, qd)|| <= ||C_A(q, qd)|| + ||C_B(q, qd)||; the first is the norm search of
    :func:`coriolis_boxes` on A's enclosure (revolute joints only; ``enc`` in the dict, where the mean split of
    :func:`_mean_split_coriolis` may go further), the second at most ||qd|| times the Frobenius norm of B's
    Christoffel coefficients, each bounded by its coefficient sum over the joint limits."""
    got = _split_search(robot, [numeric_polys(robot, row) for row in robot.D_poly],
                        "D(q) with the prismatic joints at 0", "k_c", coriolis_boxes, progress)
    if got is None:
        return None
    nb, B, xmax, enc = got
    rest = sqrt_up(sum((abs_bound(robot, p, xmax) ** 2 for Gi in _christoffel_polys(robot.ring, B) for row in Gi
                        for p in row), _Q0))
    return {"bound": round_outward(nb["bound"] + rest, up=True, digits=TARGET_DIGITS), "rest": rest, "search": nb,
            "small": _small_rest(rest, nb["bound"]), "enc": enc}


def robot_bounds(robot, *, tol=0.02, max_boxes=None, samples=500, seed=0, progress=None):
    """All certified robot bounds, with the extremes seen (the model's numeric function; k_c's by
    :func:`coriolis_seen_search` from ``samples`` random configurations) and, for k_c and k_g, a sentence naming
    the bound that decided each (``k_c_proof``, ``k_g_proof``: :func:`coriolis_proof`,
    :func:`gravity_gradient_summary`: the same words on a first run and a cached one)."""
    ib = inertia_bounds(robot, tol=tol, max_boxes=max_boxes, progress=progress)
    coriolis_k(robot, progress)
    gb = gravity_gradient_bounds(robot, progress)  # computed here with the progress, then cached for k_g
    kc, kc_how = coriolis_proof(robot)
    kg, _ = gravity_gradient_k(robot)
    kg_how = gravity_gradient_summary(robot)
    kc_seen = coriolis_seen_search(robot, np.random.default_rng(seed), samples)
    kg_seen = gb["k_g_seen"] if gb is not None else 0.0
    return {**ib, "k_c": kc, "k_g": kg, "k_c_seen": float(kc_seen), "k_g_seen": float(kg_seen),
            "k_c_proof": kc_how, "k_g_proof": kg_how}
