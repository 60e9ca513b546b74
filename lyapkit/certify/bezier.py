"""Vertex matrices of D(q) on boxes of revolute joints, from rational Bezier control points of the arcs.

The test of :class:`lyapkit.certify.enclosure.InertiaEnclosure` that needs no
Taylor remainder. In the ring, D(q) is a polynomial in c_k = cos q_k and
s_k = sin q_k reduced modulo s_k^2 + c_k^2 - 1 (s_k of degree at most one),
so it is *multi-affine* in the per-joint vectors
l_k = (c_k^a s_k^b), a + b <= K_k, b <= 1 (first entry 1), K_k its degree in joint k.

On an arc q_k = c + phi, |phi| <= h < pi, with t = tan(phi / 2) in [-tau, tau]
(tau >= tan(h / 2)), cos q_k = (C (1 - t^2) - 2 S t) / (1 + t^2) and
sin q_k = (S (1 - t^2) + 2 C t) / (1 + t^2) (C, S the cosine and sine of c), so
(1 + t^2)^K l_k is a polynomial vector of degree 2 K in t; in the Bernstein
basis of u = (t + tau) / (2 tau) on [0, 1] it is sum_j B_j(u) beta_j. When
every weight omega_j (the first entry of beta_j, the Bernstein coefficients of
(1 + t^2)^K) is positive, l_k = sum_j lambda_j beta_j / omega_j with
lambda_j = B_j omega_j / (1 + t^2)^K >= 0 summing to 1: l_k lies in the convex
hull of the 2 K + 1 control points P_j = beta_j / omega_j (the convex hull
property of rational Bezier curves; Farin, *Curves and Surfaces for CAGD*, 5th
ed., sec. 13.1). D being multi-affine, D(q) is then a convex combination of the
matrices F(P_{1 j_1}, ..., P_{d j_d}) at every tuple of control points, so
D(q) > d I on the whole box if every one of them is (and D(q) < d I likewise).
There is no remainder: the control points are within O(h^2) of the arc, and
the vertex matrices keep every correlation between the entries, which the
Taylor enclosures lose to entrywise radii.

The control points are computed in ball arithmetic (python-flint ``arb``), the
vertex matrices by mode products of the coefficient tensor with the control
points in floats (elementwise, the same on every IEEE machine), with the a
priori error bound for sums of products (Higham, sec. 3.1), and each vertex
matrix is decided by :func:`lyapkit.certify.psd.cholesky_certifies`.
"""

from __future__ import annotations

import math

import flint
import numpy as np

from .polyeval import BLANKET, ETA, U, gamma
from .psd import cholesky_certifies_t

__all__ = ["ArcVertices"]

#: largest half-width of a box side the test is tried on (tau = tan(h / 2) <= 1.56)
MAX_HALF_WIDTH = 2.0
#: vertex matrices (times boxes) beyond which the last dim's work is done in slices of the first dim
SLICE = 40_000
#: vertex matrices of one box beyond which :meth:`ArcVertices.vertex_norms` is not tried (3^8; the Panda's
#: dg/dq has 3^6 = 729, a 10-joint arm's 59,049)
MAX_VERTICES = 6561
#: vertex matrices (of all its boxes) :meth:`ArcVertices.vertex_norms` evaluates at once
VERTEX_BATCH = 100_000
#: the widest arc of a joint of degree one bounded by its own control points in :meth:`ArcVertices.triangle`
#: (wider: the triangle around the whole circle, whose corners are at radius 2 = 1 / cos(pi / 3))
TANGENT_ARC = 1.0


def _up(x: float, k: int = 2) -> float:
    for _ in range(k):
        x = math.nextafter(x, math.inf)
    return x


def _hi(x) -> float:
    """A float >= every point of the arb ball x: its midpoint rounded to a float (within |m| 2^-53), plus
    its radius rounded up, plus that rounding, the sum moved up past its own rounding."""
    m = float(x.mid())
    return _up(m + _up(float(x.rad())) + abs(m) * 2.0 ** -52 + 5e-324, 2)


def _lo(x) -> float:
    return -_hi(-x)


def _mix(A, W):
    """A @ W for A (R x L), W (L x J), L small: L elementwise multiply-adds in a fixed order (no BLAS, whose
    threads only contend on a shared machine; the same result on every IEEE machine)."""
    out = A[:, 0, None] * W[0]
    for i in range(1, A.shape[1]):
        out += A[:, i, None] * W[i]
    return out


#: power iterations for the largest |eigenvalue| of the vertex matrices of a box, from the top eigenvector of
#: their mean (the estimate only picks the t the Cholesky tests then prove)
POWER_STEPS = 8


def _top_estimate(Mt, G, V):
    """Per box (G boxes of V vertex matrices, stored entry-major m x m x G V): an estimate, from below, of the
    largest |eigenvalue| over its vertex matrices: ||F_v x|| for x after :data:`POWER_STEPS` power iterations
    started at the top eigenvector of the box's mean vertex matrix."""
    m = Mt.shape[0]
    mean = Mt.reshape(m, m, G, V).mean(axis=3)  # (m, m, G)
    w, vec = np.linalg.eigh(np.moveaxis(mean, 2, 0))
    pick = np.where(np.abs(w[:, -1]) >= np.abs(w[:, 0]), m - 1, 0)
    x = np.repeat(vec[np.arange(G), :, pick].T, V, axis=1)  # (m, G V)

    def times(x):  # F_v x for every vertex at once
        y = Mt[:, 0] * x[0]
        for j in range(1, m):
            y = y + Mt[:, j] * x[j]
        return y

    for _ in range(POWER_STEPS):
        y = times(x)
        norm = np.sqrt((y * y).sum(axis=0))
        x = y / np.where(norm > 0, norm, 1.0)
    y = times(x)
    return np.sqrt((y * y).sum(axis=0)).reshape(G, V).max(axis=1)


def _pmul(p, q):
    out = [flint.arb(0)] * (len(p) + len(q) - 1)
    for i, a in enumerate(p):
        for j, b in enumerate(q):
            out[i + j] = out[i + j] + a * b
    return out


def _ppow(p, k):
    out = [flint.arb(1)]
    for _ in range(k):
        out = _pmul(out, p)
    return out


class ArcVertices:
    """The control-point vertex test for the symmetric polynomial matrix of an enclosure whose joints
    are all revolute (see the module docstring).

    Parameters
    ----------
    enc : InertiaEnclosure
        Its ``flat_d`` (the upper-triangle entries compiled), ``dims``, ``var`` and ``pairs`` are used.
    polys : PolyArray, optional
        Other polynomials of the enclosure's ring in its joints, compiled (the Christoffel coefficients of k_c's
        bound): then only their vertex values (:meth:`vertex_values`) are offered, not the tests of a symmetric
        matrix.
    """

    def __init__(self, enc, polys=None):
        self.enc = enc
        self.matrix = polys is None  # the enclosure's symmetric matrix (the tests and vertex_norms apply)
        pa = enc.flat_d if polys is None else polys
        ex = pa.exponents
        self.K, self.lists = [], []
        for k in enc.dims:
            ic, is_ = enc.var[k]
            deg = int((ex[:, ic] + ex[:, is_]).max()) if len(ex) else 0
            if len(ex) and int(ex[:, is_].max()) > 1:
                raise ValueError("the ring is not reduced: a sine of degree above one")
            self.K.append(deg)
            self.lists.append([(j - b, b) for j in range(deg + 1) for b in (0, 1) if j - b >= 0])
        shape = tuple(len(li) for li in self.lists)
        E = pa.n_polys
        T = np.zeros((E,) + shape)
        dense = pa.C.toarray()
        for col, m in enumerate(ex):
            pos = tuple(self.lists[a].index((int(m[enc.var[k][0]]), int(m[enc.var[k][1]])))
                        for a, k in enumerate(enc.dims))
            T[(slice(None),) + pos] += dense[:, col]
        self.T = T
        d = len(enc.dims)
        # per dim, the entries that depend on it; the dims are contracted in the order of fewer such entries, so
        # the last (done once per box, the others shared) has the fewest entries to mix
        self._dep = [np.abs(np.moveaxis(T, a + 1, 1)[:, 1:]).reshape(E, -1).sum(axis=1) > 0 for a in range(d)]
        self._perm = sorted(range(d), key=lambda a: (-int(self._dep[a].sum()), a))
        self._Tt = np.ascontiguousarray(np.moveaxis(np.transpose(T, [0] + [a + 1 for a in self._perm]), 0, -1))
        # the entries grouped by the dims they depend on; per group the coefficient tensors (entries, dims in the
        # order _perm), an axis of size 1 where they do not depend on the dim (their coefficients there are 0
        # beyond the constant coordinate)
        Tp = np.transpose(T, [0] + [a + 1 for a in self._perm])
        groups = {}
        for e in range(E):
            groups.setdefault(tuple(bool(self._dep[a][e]) for a in self._perm), []).append(e)
        self._groups = []
        for sig, ents in sorted(groups.items()):
            x = Tp[ents]
            for p, used in enumerate(sig):
                if not used:
                    x = x[(slice(None),) * (p + 1) + (slice(0, 1),)]
            self._groups.append((ents, np.ascontiguousarray(x)))
        n = enc.n
        zero = ~np.abs(T.reshape(E, -1)).any(axis=1)  # entries with no coefficient: exactly 0 everywhere
        self._nonzero = ~zero
        if self.matrix:
            self._pidx = np.empty((n, n), int)  # entry (i, j) -> its index among the upper-triangle values
            for e, (i, j) in enumerate(enc.pairs):
                self._pidx[i, j] = self._pidx[j, i] = e
            self._live = np.array([i for i in range(n) if not all(zero[self._pidx[i, j]] for j in range(n))], int)
        self.absrow = np.abs(dense).sum(axis=1) * (1 + gamma(dense.shape[1] + 1)) * BLANKET  # sum |coeff| per entry
        self.vertices = int(np.prod([2 * kk + 1 for kk in self.K]))
        self._cache, self._mags, self._fewcache = {}, {}, {}
        # underflow: a vertex value is a tree of at most 2 prod(L_k) products of a coefficient (converted with an
        # absolute error below ETA when it is subnormal) by control points; each product that underflows is off
        # by less than ETA, and the later factors (|P| <= M_l + r_l, M_l >= 1) scale that by at most prod_all
        self._tiny = 3 * math.prod(len(li) for li in self.lists) * ETA

    def control(self, K, c, h):
        """(mid, rad) float arrays (2K + 1, len(list)) of the control points P_j of the arc
        [c - h, c + h] for a joint of degree K, rad >= |P_j - mid| entrywise; None when a weight is not
        provably positive or h is too wide."""
        key = (K, c, h)
        if key in self._cache:
            return self._cache[key]
        out = None
        if 0 < h <= MAX_HALF_WIDTH:
            tau = flint.arb(_hi(flint.arb(h / 2).tan()))  # an exact float >= tan(h / 2): a wider arc
            x = flint.arb(c)
            C, S = x.cos(), x.sin()
            ct = [C, -2 * S, -C]  # (1 + t^2) cos q as a polynomial in t
            st = [S, 2 * C, -S]
            w = [flint.arb(1), flint.arb(0), flint.arb(1)]
            N = 2 * K
            lst = [(j - b, b) for j in range(K + 1) for b in (0, 1) if j - b >= 0]
            lin = [-tau, 2 * tau]  # t = tau (2 u - 1)
            rows = []
            for a, b in lst:
                p = _pmul(_pmul(_ppow(ct, a), _ppow(st, b)), _ppow(w, K - a - b))
                pu = [flint.arb(0)] * (N + 1)
                for i, coef in enumerate(p):  # p(t(u)) in powers of u (arb times and over ints: rigorous)
                    for j, v in enumerate(_ppow(lin, i)):
                        pu[j] = pu[j] + coef * v
                rows.append([sum(((pu[i] * math.comb(j, i)) / math.comb(N, i) for i in range(j + 1)), flint.arb(0))
                             for j in range(N + 1)])  # Bernstein coefficients
            omega = rows[0]
            if all(_lo(o) > 0 for o in omega):
                mid = np.empty((N + 1, len(lst)))
                rad = np.empty((N + 1, len(lst)))
                for j in range(N + 1):
                    for i in range(len(lst)):
                        P = rows[i][j] / omega[j]
                        m = float(P.mid())
                        mid[j, i] = m
                        rad[j, i] = 0.0 if i == 0 else _up(max(_hi(P) - m, m - _lo(P)), 2)
                mid[:, 0] = 1.0  # omega_j / omega_j, exactly
                out = (mid, rad)
        self._cache[key] = out
        return out

    def triangle(self, c, h):
        """(mid, rad) float arrays (3, 3) of three points whose convex hull holds the points (1, cos q, sin q) of
        the arc [c - h, c + h], for any h > 0 (a joint of degree one).

        For h <= :data:`TANGENT_ARC` the rational Bezier control points of the arc (:meth:`control`): its ends
        and the meeting point of their tangents, (cos c, sin c) / cos h (at most 1.86 from the origin); for a
        wider arc the equilateral triangle around the whole unit circle, its sides tangent at c and
        c +- 2 pi / 3, so its corners are at radius 2 and angles c + pi and c +- pi / 3. Computed in ball
        arithmetic; rad >= |point - mid| entrywise (the first coordinate is 1 exactly)."""
        if h <= TANGENT_ARC:
            return self.control(1, c, h)
        key = ("circle", c)
        got = self._cache.get(key)
        if got is None:
            mid, rad = np.ones((3, 3)), np.zeros((3, 3))
            for j, k in enumerate((-1, 1, 3)):
                ang = flint.arb(c) + flint.arb.pi() * k / 3
                for i, v in ((1, 2 * ang.cos()), (2, 2 * ang.sin())):
                    mid[j, i] = float(v.mid())
                    rad[j, i] = _up(max(_hi(v) - mid[j, i], mid[j, i] - _lo(v)), 2)
            got = self._cache[key] = (mid, rad)
        return got

    def vertex_norms(self, C, H):
        """Certified bounds of ||M(q)||_2 over boxes from vertex matrices, with no remainder:
        ||M(q)||_2 <= t[b] + rho(err[b]) on box b.

        Per dim the arc's points l_k lie in the convex hull of a few points: for a joint of degree one three
        (:meth:`triangle`, for arcs of any width, the root's whole circle too), else the rational Bezier
        control points (:meth:`control`, for h up to :data:`MAX_HALF_WIDTH` while their weights are positive).
        M being multi-affine in the l_k, M(q) is a convex combination of the vertex matrices
        F_v = F(P_1j1, ..., P_djd), and the norm is convex: ||M(q)||_2 <= max_v ||F_v*||_2 (F_v* the exact
        vertex values). The float F_v are those of :meth:`_values`, within the entrywise bound ``err`` of
        :meth:`_error` of F_v*. One t per box, just above an estimate of the largest |eigenvalue| of its F_v
        (:func:`_top_estimate`; rounded up to a grid of 24-bit mantissas), is proved by the certified Cholesky
        tests of t I - F_v and t I + F_v at every vertex; where one fails, t is taken from the eigenvalues of
        all the box's F_v and tested again. Weyl's inequality then gives ||F_v*|| <= ||F_v|| + rho(err), rho the
        Perron root, which the caller bounds.

        Parameters
        ----------
        C, H : ndarray
            Centres and half-widths of B boxes (B x d over the dims).

        Returns
        -------
        t : ndarray
            B floats; inf where a dim of degree two or more is too wide for its control points, where a box
            has more than :data:`MAX_VERTICES` vertex matrices, or where a Cholesky test fails. The boxes are
            taken about :data:`VERTEX_BATCH` vertex matrices at a time.
        err : ndarray
            B x n x n non-negative floats (zero where t is inf).
        """
        if not self.matrix:
            raise TypeError("these ArcVertices hold other polynomials: only their vertex_values apply")
        B, d = C.shape
        n = self.enc.n
        t = np.full(B, np.inf)
        err = np.zeros((B, n, n))
        V = math.prod(3 if k == 1 else 2 * k + 1 for k in self.K)
        if V > MAX_VERTICES:  # 3^d grows past what a box can afford (a 10-joint arm: 59,049 matrices a box)
            return t, err
        boxes, ctrls, keys = self._hull_points(C, H)
        live = self._live  # rows of M that are not identically zero (the others add eigenvalues 0)
        if boxes and not len(live):
            t[boxes] = 0.0
            return t, err
        step = max(1, VERTEX_BATCH // V)  # boxes at a time: about VERTEX_BATCH vertex matrices in memory
        for lo in range(0, len(boxes), step):
            sl = slice(lo, lo + step)
            who, top, proved = self._vertex_tops(ctrls[sl], keys[sl], V)
            idx = np.asarray(boxes[sl])[who]
            t[idx] = np.where(proved, top, np.inf)
            for g, b in enumerate(who):
                if proved[g]:
                    err[idx[g]] = self.enc._sym(self._error(ctrls[sl][b]))
        return t, err

    def vertex_values(self, C, H):
        """The vertex values of the polynomials over boxes, with no remainder.

        Each polynomial is multi-affine in the per-joint vectors l_k, and on an arc l_k lies in the convex hull
        of a few points (:meth:`_hull_points`: the arc's rational Bezier control points), so on box b every value vector
        (p_1(q), ..., p_E(q)) is a convex combination of the exact vertex vectors F(P_1j1, ..., P_djd).

        Parameters
        ----------
        C, H : ndarray
            Centres and half-widths of B boxes (B x d over the dims).

        Returns
        -------
        list
            Per box None (a dim of degree two or more too wide for its control points) or (vals, err): vals
            (E x J_1 x ... x J_d, the vertex axes in the order of the dims, J_k = 2 K_k + 1, 3 for a joint of degree
            one, whose points are those of :meth:`triangle`) the float vertex values, within the entrywise
            bound err (E,) of the exact ones (:meth:`_error`).
        """
        out = [None] * len(C)
        boxes, ctrls, keys = self._hull_points(C, H)
        E = len(self._nonzero)
        shape = (E,) + tuple(2 * self.K[a] + 1 for a in self._perm)
        back = [0] + [1 + self._perm.index(a) for a in range(len(self.K))]  # perm order -> the dims' order

        def emit(members, vals):
            for g, m in enumerate(members):
                out[boxes[m]] = (np.transpose(vals[:, :, g].reshape(shape), back), self._error(ctrls[m]))

        self._values(ctrls, keys, emit)
        return out

    def _vertex_tops(self, ctrls, keys, V):
        """For boxes given by their points: (their order, per box a t just above the largest |eigenvalue| of its
        vertex matrices, whether the Cholesky tests proved it at every vertex); see :meth:`vertex_norms`."""
        live = self._live
        chunks = []
        self._values(ctrls, keys, lambda members, vals: chunks.append((members, vals)))
        order = np.concatenate([np.asarray(m, int) for m, _ in chunks])
        vals = np.concatenate([v for _, v in chunks], axis=2)  # (E, V, G) for the boxes order
        E, V, G = vals.shape
        m = len(live)
        Mt = np.moveaxis(vals[self._pidx[np.ix_(live, live)]], 3, 2).reshape(m, m, G * V)  # (m, m, G V), entry-major
        # the estimate is within about 1e-7 of the largest |eigenvalue| on most boxes: 1e-5 above it is proved
        top = _top_estimate(Mt, G, V) * (1 + 1e-5) + 1e-300
        proved = None
        for attempt in range(2):
            mant, ex = np.frexp(top)
            top = np.ldexp(np.ceil(mant * 2.0 ** 24), ex - 24)
            shift = np.repeat(-top, V)
            proved = (cholesky_certifies_t(Mt, shift) & cholesky_certifies_t(-Mt, shift)).reshape(G, V).all(axis=1)
            if proved.all() or attempt:
                break
            # the estimate was low for some vertex: the largest |eigenvalue| of every vertex of those boxes
            redo = ~proved
            sub = Mt.reshape(m, m, G, V)[:, :, redo].reshape(m, m, -1)
            ev = np.linalg.eigvalsh(np.moveaxis(sub, 2, 0))
            top = top.copy()
            top[redo] = np.maximum(top[redo], np.maximum(ev[:, -1], -ev[:, 0]).reshape(-1, V).max(axis=1) * (1 + 1e-9)
                                   + 1e-300)
        return order, top, proved

    def _hull_points(self, C, H):
        """(the boxes that have them, per such box and dim the points whose convex hull holds the arc, per such box
        its key of (centre, half-width) per dim) for boxes C, H: for a joint of degree one the three points of
        :meth:`triangle` (any width), else the control points of :meth:`control` (a box too wide for them is left
        out)."""
        boxes, ctrls, keys = [], [], []
        for b in range(len(C)):
            row = []
            for a in range(len(self.K)):
                c, h = float(C[b, a]), float(H[b, a])
                got = self.triangle(c, h) if self.K[a] == 1 else self.control(self.K[a], c, h)
                if got is None:
                    break
                row.append(got)
            else:
                boxes.append(b)
                ctrls.append(row)
                keys.append(tuple(zip(C[b].tolist(), H[b].tolist())))
        return boxes, ctrls, keys

    def _controls(self, c, h):
        """The control points of every dim of one box (centre c, half-widths h), or None."""
        ctrl = []
        for a in range(len(self.K)):
            got = self.control(self.K[a], float(c[a]), float(h[a]))
            if got is None:
                return None
            ctrl.append(got)
        return ctrl

    def _error(self, ctrl):
        """An entrywise bound (entries,) of the errors of the vertex values of one box.

        Every value is a sum over terms coeff * prod_k P_k (d products, sum_k L_k additions), so its rounding
        is at most gamma_(d + sum L + 2) sum |terms|; the control points' errors add at most
        sum_k r_k prod_(l != k) (M_l + r_l) per unit of sum |coeff| (the telescoping sum of the products), with
        M_l >= |P_l| and r_l >= their errors entrywise; underflow adds less than ``_tiny`` prod_l (M_l + r_l) (see
        ``__init__``), which no relative bound covers."""
        Ms = [float(np.abs(m).max()) for m, _ in ctrl]
        rs = [float(r.max()) for _, r in ctrl]
        prod_all = math.prod(m + r for m, r in zip(Ms, rs))
        tele = sum(rs[k] * math.prod(Ms[j] + rs[j] for j in range(len(Ms)) if j != k) for k in range(len(Ms)))
        L = sum(len(li) for li in self.lists)
        return (self.absrow * ((gamma(len(Ms) + L + 2) * prod_all + tele) * (1 + gamma(2 * len(Ms) + 4)))
                + self._tiny * prod_all) * BLANKET

    def _magnitudes(self, ctrl):
        """(M, r) per dim of one box: M >= |P| and r >= the errors of its control points (cached per arc)."""
        out = []
        for m, r in ctrl:
            got = self._mags.get(id(m))
            if got is None or got[2] is not m:
                got = self._mags[id(m)] = (float(np.abs(m).max()), float(r.max()), m)  # m kept: its id stays
            out.append(got[:2])
        return out

    def _shift(self, ctrls, d, upper):
        """(shift, scale) of the Cholesky test of the vertex matrices of boxes (``ctrls``, per box the control
        points): the largest box's d + rho (-d + rho when ``upper``), rho >= ||E||_2 for the errors E of its
        vertex values (the largest row sum of the entrywise bound of :meth:`_error`, which is sum |coeff| per
        entry times a factor of the box), and a bound of |every vertex value| (the scale of the test's margin)."""
        L = sum(len(li) for li in self.lists)
        fac, top = 0.0, 0.0
        for ctrl in ctrls:
            mr = self._magnitudes(ctrl)
            dd = len(mr)
            prod_all = math.prod(m + r for m, r in mr)
            tele = sum(mr[k][1] * math.prod(mr[j][0] + mr[j][1] for j in range(dd) if j != k) for k in range(dd))
            fac = max(fac, (gamma(dd + L + 2) * prod_all + tele) * (1 + gamma(2 * dd + 4)) * BLANKET)
            top = max(top, prod_all)
        rows = float(np.abs(self.absrow[self._pidx]).sum(axis=1).max())
        rho = (rows * fac + self.enc.n * self._tiny * top) * (1 + gamma(self.enc.n + 1)) * BLANKET * BLANKET
        return _up((-d if upper else d) + rho, 2), float(self.absrow.max()) * top  # the sum rounded up

    def _values(self, ctrls, keys, emit):
        """Vertex values of boxes (ctrls: per box, per dim the control points), by mode products of the
        coefficient tensor with the control points, elementwise in floats (the same on every IEEE machine).

        Boxes sorted by their arcs (``keys``: per box, per dim (centre, half-width)) share the products of their common leading dims, so the work per
        box is about that of the last dim. ``emit(indices, values)`` receives values (entries, V, boxes)."""
        d = len(self.K)
        order = sorted(range(len(ctrls)), key=lambda b: [keys[b][a] for a in self._perm])

        def rec(k, S, members):  # S: (L_k, ..., L_d, E, J_1, ..., J_(k-1)) in the order perm, the prefix's products
            a = self._perm[k]
            L = S.shape[0]
            if k == d - 1:
                E = S.shape[1]
                S3 = S.reshape(L, E, -1)
                mids = np.stack([ctrls[b][a][0] for b in members])  # (G, J, L)
                W = np.transpose(mids, (2, 1, 0)).reshape(L, -1)  # (L, J G)
                out = np.zeros((len(nz), S3.shape[2], W.shape[1]))
                dep = np.zeros(len(nz), bool)
                dep[nz] = self._dep[a][nz]
                out[dep] = _mix(S3[:, dep[nz]].reshape(L, -1).T, W).reshape(int(dep.sum()), S3.shape[2], -1)
                free = nz & ~dep
                out[free] = S3[0, ~dep[nz]][..., None]  # entries free of this joint: P_j0 = 1, exactly
                emit(members, out.reshape(len(nz), -1, len(members)))  # (E, V, G); entries with no term: 0
                return
            flat = S.reshape(L, -1).T  # (rest, L)
            start = 0
            while start < len(members):
                stop = start
                while stop < len(members) and keys[members[stop]][a] == keys[members[start]][a]:
                    stop += 1
                mid = ctrls[members[start]][a][0]
                rec(k + 1, _mix(flat, mid.T).reshape(S.shape[1:] + (mid.shape[0],)), members[start:stop])
                start = stop

        nz = self._nonzero  # the entries with a term (the others are 0 at every vertex, exactly)
        if order:
            rec(0, self._Tt[..., nz], order)

    def matrices(self, c, h):
        """The vertex matrices (V x n x n) of one box (centre c, half-widths h over the dims) and an
        entrywise bound (n x n) of their errors, or None when the test does not apply to the box."""
        if not self.matrix:
            raise TypeError("these ArcVertices hold other polynomials: only their vertex_values apply")
        ctrl = self._controls(c, h)
        if ctrl is None:
            return None
        got = []
        self._values([ctrl], [tuple(zip(c, h))], lambda members, vals: got.append(vals[:, :, 0]))
        return self.enc._sym(got[0].T), self.enc._sym(self._error(ctrl))

    def _plan(self):
        """The row order of the progressive Cholesky factorisation and the level of each row: the number of
        contracted dims (in the order ``_perm``) after which every entry the row needs (its own and those of
        the rows before it) is known. Rows are taken greedily by the lowest level (ties: the later row), so a
        row of entries that depend on few joints is factored once for many vertices."""
        E, n, d = len(self.enc.pairs), self.enc.n, len(self.K)
        where = {a: p for p, a in enumerate(self._perm)}
        lev = [max([where[a] + 1 for a in range(d) if self._dep[a][e]], default=0) for e in range(E)]
        order, levels, left = [], [], list(range(n))
        while left:
            def need(i):
                return max(lev[self._pidx[i, j]] for j in order + [i])
            i = min(left, key=lambda r: (need(r), -r))
            levels.append(max([need(i)] + levels[-1:]))
            order.append(i)
            left.remove(i)
        return lev, order, levels

    def certify(self, C, H, d, upper=False, blame=True, sample=True):
        """Which boxes (rows of C, H) the vertex test proves D(q) > d I on (``upper``: D(q) < d I), and per box
        and dim a split score (B x d, NaN where the box passed): how much more often than at random the failing
        vertices use one of the dim's interior control points (the ones off the arc, which splitting the dim
        brings closer), or where the test does not apply to the box, 1 + h for the dims too wide for it
        (``blame`` False: no scores, all NaN; the verdicts are the same).

        Every vertex matrix M_v is decided by the test of :func:`lyapkit.certify.psd.cholesky_certifies`
        (lambda_min(M_v) > d + rho, rho >= the norm of its errors, the largest of the batch's boxes), with
        the rows of the factorisation in the order of :meth:`_plan`: boxes sorted by their arcs share the
        mode products of their leading dims (as in :meth:`_values`, each group of entries contracted only in the
        dims it depends on: the same floats, as the skipped products are by the control points' constant
        coordinate 1), and a row whose entries depend on those dims only is factored once for all the vertices
        that share them (the same floats as factoring every vertex matrix on its own in that row order). A
        pivot that fails there fails every vertex below it.

        ``sample``: the vertices at the first, middle and last control point of every dim are decided first (a
        box that fails usually fails there, at a small part of the cost); only the boxes that pass them are
        decided at every vertex. It changes no verdict (a box passes only if every vertex does) and only the
        split scores of the boxes it rejects (from the vertices tested)."""
        if not self.matrix:
            raise TypeError("these ArcVertices hold other polynomials: only their vertex_values apply")
        B, dd = C.shape[0], len(self.K)
        ok = np.zeros(B, bool)
        culprit = np.full((B, dd), np.nan)
        boxes, ctrls, keys = [], [], []
        for b in range(B):
            ctrl = [self.control(self.K[a], float(C[b, a]), float(H[b, a])) for a in range(dd)]
            if any(x is None for x in ctrl):  # too wide for the test in these dims: split the widest of them
                culprit[b] = [1.0 + H[b, a] if x is None else -1.0 for a, x in enumerate(ctrl)]
                continue
            boxes.append(b)
            ctrls.append(ctrl)
            keys.append(tuple(zip(C[b].tolist(), H[b].tolist())))
        if not boxes:
            return ok, culprit
        boxes = np.array(boxes)
        if sample and self.vertices >= 64:
            few = [self._few(ctrl) for ctrl in ctrls]
            inner = [np.array([False, True, False]) for _ in self._perm]
            good, cul = self._decide(few, keys, d, upper, blame, inner)
            ok[boxes], culprit[boxes] = good, cul
            live = np.flatnonzero(good)
            boxes, ctrls, keys = boxes[live], [ctrls[b] for b in live], [keys[b] for b in live]
        if len(boxes):
            inner = [np.arange(2 * self.K[a] + 1) % (2 * self.K[a]) != 0 for a in self._perm]
            ok[boxes], culprit[boxes] = self._decide(ctrls, keys, d, upper, blame, inner)
        return ok, culprit

    def _few(self, ctrl):
        """The control points of one box restricted to the first, middle and last of every dim (cached)."""
        out = []
        for m, r in ctrl:
            got = self._fewcache.get(id(m))
            if got is None or got[0] is not m:
                K2 = m.shape[0] - 1
                pick = [0, K2 // 2, K2]
                got = self._fewcache[id(m)] = (m, (m[pick], r[pick]))
            out.append(got[1])
        return out

    def _decide(self, ctrls, keys, d, upper, blame, inner):
        """(verdicts, split scores) of boxes given their control points (per box, per dim), the vertex test of
        :meth:`certify` on the grid of them; ``inner`` per dim (in the order ``_perm``): which of the control
        points are interior ones (for the split scores)."""
        dd = len(self.K)
        ok = np.zeros(len(ctrls), bool)
        culprit = np.full((len(ctrls), dd), np.nan)
        boxes = list(range(len(ctrls)))
        n = self.enc.n
        lev, order, levels = self._plan()
        sgn = -1.0 if upper else 1.0
        # one shift for the batch: lambda_min(M_v) > the largest box's d + rho proves each box's own claim
        shift, top = self._shift(ctrls, d, upper)
        t = shift + (1e-12 * (n * top + n * abs(shift)) + 1e-300)  # the margin of cholesky_certifies_t
        have = (t - shift) * (1 - 4 * U)
        shape = [len(x) for x in inner]
        base = [float(x.mean()) for x in inner]
        rows_at = [[p for p, lv in enumerate(levels) if lv == k] for k in range(dd + 1)]

        def factor(k, vals, L, acc, amax, good):
            """The rows of level k (their entries in ``vals``), broadcast over the vertex axes."""
            for p in rows_at[k]:
                i = order[p]
                for q in range(p):
                    v = vals[self._pidx[i, order[q]]]
                    for m in range(q):
                        v = v - L[p, m] * L[q, m]
                    L[p, q] = v / L[q, q]
                a = vals[self._pidx[i, i]] - t
                s_ = a
                for m in range(p):
                    s_ = s_ - L[p, m] * L[p, m]
                good = good & (s_ > 1e-280)
                L[p, p] = np.sqrt(np.where(good, s_, 1.0))
                amax = np.maximum(amax, np.abs(a))
                for m in range(p + 1):
                    acc = acc + L[p, m] * L[p, m]
            return acc, amax, good

        def final(acc, amax, good):
            """The vertex verdicts: every pivot positive and the backward error below the margin."""
            return good & ((gamma(n + 1) * acc + U * amax) * BLANKET < have)

        def finish(members, full, J):
            """Verdicts (and split scores) of the member boxes from the vertex verdicts (prefix axes, J G)."""
            G = len(members)
            full = np.broadcast_to(full, tuple(shape[:-1]) + (J * G,)).reshape(tuple(shape) + (G,))
            verdict = full.reshape(-1, G).all(axis=0)
            who = np.array([boxes[m] for m in members])
            ok[who] = verdict
            if blame and not verdict.all():
                failed = ~full[..., ~verdict]
                cnt = np.maximum(failed.reshape(-1, failed.shape[-1]).sum(axis=0), 1)
                for p_, a in enumerate(self._perm):
                    hits = np.moveaxis(failed, p_, 0)[inner[p_]].reshape(-1, failed.shape[-1]).sum(axis=0)
                    culprit[who[~verdict], a] = hits / cnt - base[p_]

        def contract(x, p, W):
            """x (a group's tensors) contracted along dim axis p (size L) with W (L, J): sum_i x_i W_i, in the
            order of i (elementwise: the same floats on every IEEE machine)."""
            sh = x.shape
            A, B = math.prod(sh[:p + 1]), math.prod(sh[p + 2:])
            x3 = x.reshape(A, sh[p + 1], B)
            if B == 1:  # the contracted axis is the last: (A, J) products, the long axis innermost
                x3, w = x3[:, :, 0], W[:, None, :]
            else:
                w = W[:, None, :, None]
            out = x3[:, 0, None] * w[0]
            tmp = np.empty_like(out)
            for i in range(1, W.shape[0]):
                np.multiply(x3[:, i, None], w[i], out=tmp)
                out += tmp
            return out.reshape(sh[:p + 1] + (W.shape[1],) + sh[p + 2:])

        def done(vals, ents, y):
            vals.update({e: sgn * y[r] for r, e in enumerate(ents)})

        def rec(k, X, members, vals, L, acc, amax, good):
            """X: the groups (entries, tensors with the dims perm[:k] contracted) whose values are still unknown."""
            if not good.any():  # a pivot failed at every vertex of this prefix: every member box fails
                finish(members, np.zeros((1,) * dd, bool), shape[-1])
                return
            a = self._perm[k]
            if k == dd - 1:
                mids = np.stack([ctrls[b][a][0] for b in members])  # (G, J, L)
                J = mids.shape[1]
                W = np.transpose(mids, (2, 1, 0)).reshape(mids.shape[2], -1)  # (L, J G)
                # in slices of the first dim when the vertices are many (the working set then stays in cache)
                cut = shape[0] if dd > 1 and math.prod(shape) * len(members) > SLICE else 1

                def part(arr, i, axis=0):
                    if cut == 1 or arr.shape[axis] == 1:
                        return arr
                    return arr[(slice(None),) * axis + (slice(i, i + 1),)]

                pieces = []
                for i in range(cut):
                    v2 = {e: part(v, i) for e, v in vals.items()}
                    for ents, x in X:
                        done(v2, ents, contract(part(x, i, 1), k, W))
                    got = final(*factor(dd, v2, {key: part(v, i) for key, v in L.items()}, part(acc, i),
                                        part(amax, i), part(good, i)))
                    if cut > 1:
                        got = np.broadcast_to(got, (1,) + tuple(shape[1:-1]) + (J * len(members),))
                    pieces.append(got)
                finish(members, np.concatenate(pieces, axis=0) if cut > 1 else pieces[0], J)
                return
            start = 0
            while start < len(members):
                stop = start
                while stop < len(members) and keys[members[stop]][a] == keys[members[start]][a]:
                    stop += 1
                W = ctrls[members[start]][a][0].T  # (L, J)
                X2, v2 = [], dict(vals)
                for ents, x in X:
                    y = contract(x, k, W) if x.shape[k + 1] > 1 else x
                    if lev[ents[0]] == k + 1:
                        done(v2, ents, y)
                    else:
                        X2.append((ents, y))
                L2 = dict(L)
                acc2, amax2, good2 = factor(k + 1, v2, L2, acc, amax, good)
                rec(k + 1, X2, members[start:stop], v2, L2, acc2, amax2, good2)
                start = stop

        one = (1,) * dd
        vals0 = {}
        for ents, x in self._groups:
            if lev[ents[0]] == 0:
                done(vals0, ents, x)
        L0 = {}
        acc0, amax0, good0 = factor(0, vals0, L0, np.zeros(one), np.zeros(one), np.ones(one, bool))
        srt = sorted(range(len(boxes)), key=lambda b: [keys[b][a] for a in self._perm])
        rec(0, [(ents, x) for ents, x in self._groups if lev[ents[0]] > 0], srt, vals0, L0, acc0, amax0, good0)
        return ok, culprit
