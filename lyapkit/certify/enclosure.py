"""Certified spectrum tests of D(q) on boxes of the configuration box.

The enclosure behind :func:`lyapkit.certify.bounds.inertia_bounds`
(:class:`InertiaEnclosure`, batched over many boxes). On a box with float
centre c and half-widths h, Taylor's theorem bounds D(q) by D(c), its gradient
and a bound of its second derivatives on the box; the second derivatives are
bounded by the smallest of the absolute-coefficient polynomial at the box's
bounds of |cos|, |sin|, |x| and, for revolute-only D, the global Fourier
bounds (see :meth:`InertiaEnclosure._fourier_bounds`). Every value is
computed in floats with a rigorous error bound (:mod:`lyapkit.certify.polyeval`;
the cosines and sines of the centre in ball arithmetic), and a box is proved
by one of three certified tests of increasing cost: a Jacobi-scaled Cholesky
test, an interval Cholesky factorisation (Alefeld and Mayer), and a
preconditioned test at every vertex of the box (second order in h); for revolute
joints a fourth, with no Taylor remainder: D(q) on the box is a convex combination
of its values at the rational Bezier control points of the arcs
(:mod:`lyapkit.certify.bezier`), which keeps the correlations between the
entries that an entrywise remainder loses (what a weak wrist direction next to
O(1) entries needs, as on the UR5). The
coefficient-sum helpers (:func:`abs_bound`, :func:`numeric_polys`,
:func:`prismatic_extent`) and the outward rounding (:func:`round_outward`,
:func:`sqrt_up`) serve the Coriolis and gravity bounds too, and so do the
enclosures of a matrix's entries and gradient over boxes
(:meth:`InertiaEnclosure.entry_bounds`, :meth:`~InertiaEnclosure.taylor_first`,
:meth:`~InertiaEnclosure.gradient_enclosure`, :meth:`~InertiaEnclosure.gradient_taylor`)
and its Fourier series (:meth:`~InertiaEnclosure.fourier_series`,
:meth:`~InertiaEnclosure.fourier_sup`), which the norm searches of k_c and k_g use.
"""

from __future__ import annotations

import math
import weakref
from fractions import Fraction

import flint
import numpy as np

from ..errors import ModelError
from .kinetic import kinetic_identity
from .polyeval import BLANKET, ETA, U, PolyArray, gamma
from .psd import cholesky_certifies, down, interval_cholesky_certifies, precond_certifies, up

__all__ = ["InertiaEnclosure", "enclosure", "TAGS", "TAYLOR", "VERTEX", "CONTROL", "configuration_box", "box_text", "abs_bound", "numeric_polys", "exact_bound",
           "prismatic_extent", "uses_prismatic", "sqrt_up", "round_outward"]

_Q0 = flint.fmpq(0)
#: the tags of the tests a stored leaf names (:meth:`InertiaEnclosure.test`): the first-order Taylor enclosure
#: (scaled and interval Cholesky), the preconditioned vertex test, the control-point vertex test
TAYLOR, VERTEX, CONTROL = ".", "+", "*"
TAGS = TAYLOR + VERTEX + CONTROL
#: Taylor terms per box beyond which a search over revolute joints runs the control-point test alone (the Panda's
#: D: 66,743; the UR5's 5,600, the PUMA's 1,700)
TAYLOR_COST = 20_000
#: significant digits the bounds are rounded outwards to
DIGITS = 9


def _q(x) -> flint.fmpq:
    """Exact fmpq of a float (its binary value) or an int/fmpq."""
    if isinstance(x, flint.fmpq):
        return x
    if isinstance(x, int):
        return flint.fmpq(x)
    return flint.fmpq(*float(x).as_integer_ratio())


def _frac_q(x) -> flint.fmpq:
    return flint.fmpq(int(x.p), int(x.q)) if hasattr(x, "p") else flint.fmpq(x.numerator, x.denominator)


def _abs_upper(x) -> flint.fmpq:
    """A rational >= |x| for an exact real x (limits may be pi or sqrt(2), not only rationals)."""
    import sympy as sp

    x = sp.sympify(x)  # safe: an exact model expression, not user text
    if x.is_Rational:
        return abs(_frac_q(x))
    v = sp.Rational(sp.N(abs(x), 40)) + sp.Rational(1, 10**25)  # 40 digits: error far below 1e-25
    return _frac_q(v)


def round_outward(x: flint.fmpq, up: bool, digits=DIGITS) -> flint.fmpq:
    """x rounded outwards (down or up) to ``digits`` significant decimal digits, exactly."""
    if x == 0:
        return x
    try:
        f = float(x)
    except OverflowError:  # python-flint raises beyond the float range
        f = math.inf
    if f == 0.0 or math.isinf(f):  # the exponent from the bit lengths (one off at most: a digit more or less;
        # no decimal string, which Python refuses beyond 4,300 digits)
        e = math.floor((abs(int(x.p)).bit_length() - int(x.q).bit_length()) * math.log10(2))
    else:
        e = math.floor(math.log10(abs(f)))
    scale = flint.fmpz(10) ** (digits - 1 - e) if digits - 1 - e >= 0 else None
    if scale is None:
        den = flint.fmpz(10) ** (e - digits + 1)
        y = x / den
        k = y.p // y.q if not up else -((-y.p) // y.q)
        return flint.fmpq(k * den)
    y = x * scale
    k = y.p // y.q if not up else -((-y.p) // y.q)
    return flint.fmpq(k, scale)


def configuration_box(robot, dims=None):
    """The box the bounds hold on: joint index -> (lo, hi) floats, and its text."""
    dims = range(robot.n) if dims is None else dims
    out = {}
    for i in dims:
        b = robot.chain.bodies[i]
        if b.kind == "revolute":
            out[i] = (-math.pi, math.pi)
        elif b.limits is None or not (b.limits[0] < b.limits[1]):
            raise ModelError(f"{robot.chain.source or robot.name}: joint {i + 1} ({b.joint}) is prismatic without "
                             "valid limits (lower < upper): the bounds over q need them; give limits = [lower, upper]")
        else:
            out[i] = (float(b.limits[0]), float(b.limits[1]))
    return out


def box_text(robot) -> str:
    """How the claims word their domain: 'all q', or the prismatic limits they hold in."""
    parts = [f"q{i + 1} in [{b.limits[0]}, {b.limits[1]}]" for i, b in enumerate(robot.chain.bodies)
             if b.kind == "prismatic" and b.limits is not None]
    if robot.chain.platform is not None:
        parts += [f"q{i + 1} in [{b.limits[0]}, {b.limits[1]}]" for i, b in enumerate(robot.chain.bodies)
                  if b.kind == "revolute"]
        return "the workspace box of poses (" + ", ".join(parts) + ")"
    return "all q" if not parts else "q in the joint-limit box (" + ", ".join(parts) + "; revolute joints free)"


def abs_bound(robot, p, xmax):
    """sup |p| over the torus and the prismatic ranges: sum |coeff| prod |x|^e (exact)."""
    names = robot.ring.ctx.names()
    if not any(d and nm[0] == "p" and nm[1:].isdigit() for nm, d in zip(names, p.degrees())):
        return sum((abs(c) for c in p.coeffs()), _Q0)
    total = _Q0
    for monom, coeff in zip(p.monoms(), p.coeffs()):
        term = abs(coeff)
        for nm, e in zip(names, monom):
            if e and nm[0] == "p" and nm[1:].isdigit():
                term *= xmax[int(nm[1:]) - 1] ** int(e)
        total += term
    return total


def numeric_polys(robot, polys):
    R = robot.ring
    vals = {s: v for s, v in robot.params.items() if s in set(R.params)}
    return [R.subs_params(p, vals) if vals else p for p in polys]


def _dims(robot, polys):
    """Joint indices the polynomials depend on."""
    names = robot.ring.ctx.names()
    used = set()
    for p in polys:
        if p.is_zero():
            continue  # the zero polynomial's degrees are -1
        for nm, d in zip(names, p.degrees()):
            if d and nm[0] in "scp" and nm[1:].isdigit():
                used.add(int(nm[1:]) - 1)
    return sorted(used)


def prismatic_extent(robot):
    """Exact bounds |x_i| <= xmax_i of the prismatic joint variables (0 for revolute joints)."""
    out = []
    for i, b in enumerate(robot.chain.bodies):
        if b.kind == "prismatic":
            configuration_box(robot, [i])  # refuses a prismatic joint without limits
            out.append(max(_abs_upper(v) for v in b.limits))
        else:
            out.append(_Q0)
    return out


def uses_prismatic(robot, polys):
    return any(robot.chain.bodies[i].kind == "prismatic" for i in _dims(robot, polys))


def sqrt_up(x) -> flint.fmpq:
    """A rational >= sqrt(x) for an exact x (0 for x <= 0)."""
    x = _q(x) if not isinstance(x, flint.fmpq) else x
    if x <= 0:
        return _Q0
    try:
        f = float(x)
    except OverflowError:  # python-flint raises beyond the float range (a mass of 1e155 squared)
        f = math.inf
    if math.isinf(f) or f < 1e-300:
        # outside the float range: sqrt(p / q) <= (isqrt(p q 10^40) + 1) / (q 10^20), within 1e-20 relative
        p, q = int(x.p), int(x.q)
        return flint.fmpq(math.isqrt(p * q * 10**40) + 1, q * 10**20)
    r = _q(math.sqrt(f)) * (1 + flint.fmpq(1, 10**9))
    while r * r < x:
        r *= 1 + flint.fmpq(1, 10**6)
    return r


# -- the batched box enclosure ---------------------------------------------------------------------

def exact_bound(x, above=False) -> Fraction:
    """A rational <= the exact real x (>= x when ``above``), within 1e-30: x a model number (rational,
    or e.g. pi)."""
    import sympy as sp

    x = sp.sympify(x)  # safe: an exact model number (a joint limit), not user text
    if x.is_Rational:
        return Fraction(int(x.p), int(x.q))
    v = sp.Rational(sp.N(x, 50)) + sp.Rational(1 if above else -1, 10**30)
    return Fraction(int(v.p), int(v.q))


def dyadic_interval(lo: Fraction, hi: Fraction):
    """(centre, half-width) of an interval containing [lo, hi] (exact rationals), both multiples of a power
    of two u: 2^-8 of the half-width, but coarse enough that centres keep 20 spare bits of a float."""
    half = (hi - lo) / 2
    mid = (hi + lo) / 2
    top = math.ceil(math.log2(float(abs(mid) + half) + 1e-300))
    e = math.floor(math.log2(float(half))) - 8 if half > 0 else top - 30
    u = Fraction(2) ** max(e, top - 30)
    cc = round(mid / u) * u
    hh = math.ceil((half + abs(cc - mid)) / u) * u
    return cc, (hh if hh != 0 else u)


def _up(x: float, k: int = 2) -> float:
    """x moved k floats towards +inf (an upper bound of a value x approximates to within k/2 ulp)."""
    for _ in range(k):
        x = math.nextafter(x, math.inf)
    return x


def _arb_upper(a) -> float:
    """A float >= |every point of the arb ball a|."""
    m = a.abs_upper()
    return _up(float(m.mid()) + _up(float(m.rad())), 2)


class InertiaEnclosure:
    """Certified spectrum tests of D(q) (or another symmetric polynomial matrix: ``matrix``) on batches of
    boxes of the configuration box.

    On a box with (float) centre c and half-widths h, Taylor's theorem gives for every q in it
    D(q) = D(c) + sum_k G_k(c) (q_k - c_k) + R(q), |R_ij| <= 1/2 sum_kl H_ijkl h_k h_l, where
    H_ijkl >= sup over the box of |d^2 D_ij / dq_k dq_l|: the smallest of the absolute-coefficient
    polynomial of the second derivative at the box's bounds of |cos|, |sin|, |x| (ball arithmetic), its
    global Fourier bound, and its value at c plus the Fourier bound of the third derivatives
    (:meth:`_fourier_bounds`). :meth:`test` proves D(q) - d I > 0 on a box (for the upper bound,
    d I - D(q) > 0 the same way) by the first of:

    * a Jacobi-scaled test (S = diag(D(c))^-1/2, a congruence):
      lambda_min(S (D(c) - d I) S) > ||S (sum_k |G_k| h_k + R) S||;
    * the interval Cholesky factorisation of D(c) - d I +- (sum_k |G_k| h_k + R);
    * the vertex test: lambda_min of the affine part is concave in q - c, so D(q) - d I lies in the convex
      hull of the vertex matrices plus [-R, R], each of which is proved by the preconditioned test;
    * when every joint D depends on is revolute, the control-point test of :mod:`lyapkit.certify.bezier`:
      D(q) is a convex combination of the matrices at the tuples of rational Bezier control points of the
      arcs (no remainder; boxes with half-widths up to 2).

    D(c), G_k(c) are evaluated in floats with rigorous error bounds (:mod:`lyapkit.certify.polyeval`), the
    cosines and sines of the centre in ball arithmetic (python-flint ``arb``), and every test is certified
    as :mod:`lyapkit.certify.psd` describes. The vertex test is second order in h: tight for small boxes.
    """

    def __init__(self, robot, matrix=None, name="D(q)", box=None):
        self.robot = robot
        # joint index -> exact (lo, hi): a sub-box of the configuration box the bounds are proved on
        self.box = {int(k): (exact_bound(lo), exact_bound(hi, above=True)) for k, (lo, hi) in (box or {}).items()}
        for k, (lo, hi) in self.box.items():
            if not (0 <= k < robot.n) or not lo < hi:
                raise ModelError(f"{robot.name}: the box of joint {k + 1} must have lower < upper")
        self.name = name
        self._trig_cache, self._bound_cache = {}, {}
        R = self.ring = robot.ring
        inertia = self.inertia = matrix is None
        Dp = self.Dp = [numeric_polys(robot, row) for row in (robot.D_poly if inertia else matrix)]
        n = self.n = len(Dp)  # the matrix's size (robot.n for D; 1 for a scalar polynomial [[p]])
        if not n or any(len(row) != n for row in Dp):
            raise ModelError(f"{robot.name}: {name} is not a square matrix: its spectrum bounds do not apply")
        if any(Dp[i][j] != Dp[j][i] for i in range(n) for j in range(i)):
            raise ModelError(f"{robot.name}: {name} is not symmetric: its spectrum bounds do not apply")
        flat = [Dp[i][j] for i in range(n) for j in range(i, n)]
        self.dims = _dims(robot, flat)
        if len(self.dims) > 12:
            raise ModelError(f"{robot.name}: {name} depends on {len(self.dims)} joints; certified bounds are "
                             "limited to 12")
        self.ranges = configuration_box(robot, self.dims)
        self.ranges.update({k: (float(lo), float(hi)) for k, (lo, hi) in self.box.items() if k in self.ranges})
        names = R.ctx.names()
        self.nvars = len(names)
        for p in flat:
            for nm, e in zip(names, p.degrees()):
                if e > 0 and not (nm[0] in "scp" and nm[1:].isdigit()):
                    raise ModelError(f"{robot.name}: {name} depends on {nm}: certified bounds need numeric parameters")
        # the prismatic variables enter scaled into [-1, 1] by a power of two (exact)
        self.scale = {}
        scales = [None] * self.nvars
        self._root = self._make_root()
        rc, rh = self._root
        for a, i in enumerate(self.dims):
            if robot.kinds[i] == "prismatic":  # the whole root box (it contains the limits) maps into [-1, 1]
                top = (abs(float(rc[a])) + float(rh[a])) * (1 + 1e-12) + 1e-300
                self.scale[i] = 2.0 ** max(0, math.ceil(math.log2(top)))
                scales[names.index(f"p{i + 1}")] = flint.fmpq(int(self.scale[i]))
        self.var = {}  # joint -> ring variable indices (cos, sin) or (p,)
        for i in self.dims:
            if robot.kinds[i] == "revolute":
                self.var[i] = (names.index(f"c{i + 1}"), names.index(f"s{i + 1}"))
            else:
                self.var[i] = (names.index(f"p{i + 1}"),)
        self.pairs = [(i, j) for i in range(n) for j in range(i, n)]
        grad = {k: [R.diff(p, k) for p in flat] for k in self.dims}
        self.hpairs = [(a, b) for a in range(len(self.dims)) for b in range(a, len(self.dims))]
        hess = [R.diff(grad[self.dims[a]][e], self.dims[b]) for a, b in self.hpairs for e in range(len(flat))]
        # the Taylor data is compiled on first use (a recheck of control-point leaves never needs it)
        self._taylor = (flat + [p for k in self.dims for p in grad[k]], hess, scales, flat)
        self._first = self._second = self._fourier = None
        self._third_data = self._fourier_coef = None
        self.flat_d = PolyArray(flat, self.nvars, scales)
        self._arcs = None
        self.cost = sum(len(p) for p in self._taylor[0]) + sum(len(p) for p in hess)  # the Taylor terms per box
        # structural bounds, valid on the whole box: D = J + D_links with D_links >= 0 (a sum of Gram
        # forms with m_i >= 0 and I_i >= 0, checked exactly by kinetic.kinetic_identity), so
        # lambda_min(D) >= min J_ii (Weyl); lambda_max(D) <= min(trace D, max row sum of |D_ij|).
        # for any other symmetric matrix: |lambda| <= the largest row sum of sup |M_ij|.
        xmax = prismatic_extent(robot)
        for k, (lo, hi) in self.box.items():  # on a given box: its extent (it may reach beyond the limits)
            if robot.kinds[k] == "prismatic":
                xmax[k] = max(abs(_frac_q(lo)), abs(_frac_q(hi)))
        rows = max(sum((abs_bound(robot, Dp[i][j], xmax) for j in range(n)), _Q0) for i in range(n))
        if inertia and robot.chain.platform is None and not kinetic_identity(robot)[0]:
            # D is not the kinetic energy of the model's chain (a model edited by hand): neither D - J >= 0 nor
            # D >= 0 is known, so only the bound of any symmetric matrix holds
            self.lo_struct, self.hi_struct = -rows, rows
        elif inertia:
            Jd = numeric_polys(robot, robot.J_poly)
            self.lo_struct = min((p.leading_coefficient() if not p.is_zero() else _Q0) for p in Jd)
            trace = Dp[0][0]
            for i in range(1, n):
                trace = trace + Dp[i][i]
            self.hi_struct = min(abs_bound(robot, trace, xmax), rows)
        else:
            self.lo_struct, self.hi_struct = -rows, rows

    @property
    def first(self):
        """D's entries and their gradients compiled (:class:`~lyapkit.certify.polyeval.PolyArray`)."""
        if self._first is None:
            self._first = PolyArray(self._taylor[0], self.nvars, self._taylor[2])
        return self._first

    @property
    def second(self):
        """The second derivatives of D's entries compiled."""
        if self._second is None:
            self._second = PolyArray(self._taylor[1], self.nvars, self._taylor[2])
        return self._second

    @property
    def fourier(self):
        """The global Fourier bounds of the second and third derivatives (:meth:`_fourier_bounds`), or None."""
        if self._fourier is None:
            self._fourier = (self._fourier_bounds(self._taylor[3]),)
        return self._fourier[0]

    def domain(self) -> str:
        """How the bounds word their domain: :func:`box_text` (all q where the matrix depends on no prismatic joint
        of a serial chain: the bounds then hold for every value of those joints), or the box they were asked on."""
        ws = workspace_box(self.robot) or {}
        if self.box == {k: (exact_bound(lo), exact_bound(hi, above=True)) for k, (lo, hi) in ws.items()}:
            if self.robot.chain.platform is None and all(self.robot.kinds[k] != "prismatic" for k in self.dims):
                return "all q"
            return box_text(self.robot)
        parts = [f"{self.robot.q[k]} in [{float(lo):.9g}, {float(hi):.9g}]" for k, (lo, hi) in sorted(self.box.items())]
        return "the box " + ", ".join(parts) + " (other joints over their whole range)"

    def within_limits(self) -> bool:
        """Whether the box keeps every prismatic joint within |x| <= xmax of its limits (:func:`prismatic_extent`),
        where the kinetic floor and ceiling of :mod:`lyapkit.certify.kinetic` hold."""
        xmax = prismatic_extent(self.robot)
        return all(self.robot.kinds[k] != "prismatic" or max(abs(_frac_q(lo)), abs(_frac_q(hi))) <= xmax[k]
                   for k, (lo, hi) in self.box.items())

    def _fourier_bounds(self, flat, max_work=60_000_000):
        """Global bounds of the second and third derivatives of the entries from their Fourier series.

        A revolute-only D entry is a trigonometric polynomial p(q) = sum_k F_k exp(i k.q) with |k_j| <= K_j
        (its degree in c_j, s_j), so |d^a p| <= sum_k |F_k| |k^a| everywhere. The F_k are the discrete
        Fourier transform of p on the grid of N_j = 2 K_j + 1 points per joint (exact: no aliasing),
        computed by FFT from values with rigorous error bounds; the FFT's own rounding is bounded by
        Higham's bound for the Cooley-Tukey FFT (Accuracy and Stability, Theorem 24.2:
        ||y~ - y|| <= log2(N) eta / (1 - log2(N) eta) ||y||, eta ~ 5u), taken 100 times over. Unlike the
        sum of absolute coefficients of the expanded polynomial, this does not grow with every angle of
        a sum cos(q2 + q3 + q4): for the UR5 it is 3 to 30 times smaller. None when D depends on a
        prismatic joint or the grid times the monomials would exceed ``max_work``.
        """
        dims = self.dims
        if not dims or any(self.robot.kinds[k] != "revolute" for k in dims):
            return None
        names = self.ring.ctx.names()
        K = []
        for k in dims:
            ic, is_ = names.index(f"c{k + 1}"), names.index(f"s{k + 1}")
            K.append(max((int(m[ic]) + int(m[is_]) for p in flat for m in p.monoms()), default=0))
        N = [2 * kk + 1 for kk in K]  # odd: the frequencies -K..K, each once (no Nyquist term)
        total = int(np.prod(N))
        if total * max(1, self.flat_d.exponents.shape[0]) > max_work:
            return None
        X = np.zeros((total, self.nvars))
        rad = 0.0
        grids = np.meshgrid(*[np.arange(nn) for nn in N], indexing="ij")
        for a, k in enumerate(dims):
            ic, is_ = self.var[k]
            cs, sn = [], []
            for j in range(N[a]):
                x = flint.arb.pi() * 2 * j / N[a]
                c, s_ = x.cos(), x.sin()
                cs.append(float(c.mid()))
                sn.append(float(s_.mid()))
                rad = max(rad, _up(float(c.rad())) + 2.0 ** -52, _up(float(s_.rad())) + 2.0 ** -52)
            idx = grids[a].reshape(-1)
            X[:, ic], X[:, is_] = np.array(cs)[idx], np.array(sn)[idx]
        vals, errs = self.flat_d.evaluate(X, rad)
        m = len(flat)
        freqs = np.meshgrid(*[np.fft.fftfreq(nn, 1.0 / nn) for nn in N], indexing="ij")
        absk = [np.abs(f).reshape(-1) for f in freqs]
        coef = np.empty((m, total))
        series, radii = np.empty((m, total), complex), np.empty(m)
        eta = 100 * (math.log2(total) if total > 1 else 1.0) * 5 * U
        for e in range(m):
            f = vals[:, e]
            F = np.fft.fftn(f.reshape(N)).reshape(-1) / total
            fft_err = eta / (1 - eta) * np.sqrt(np.sum(f * f)) / math.sqrt(total)
            eps = (fft_err + np.sqrt(np.sum(errs[:, e] ** 2)) / math.sqrt(total)) * 2 * BLANKET
            coef[e] = (np.abs(F) + eps) * BLANKET
            series[e], radii[e] = F, eps
        d = len(dims)
        second = np.empty((len(self.hpairs), m))
        for h, (a, b) in enumerate(self.hpairs):
            second[h] = coef @ (absk[a] * absk[b]) * BLANKET
        third = np.empty((len(self.hpairs), d, m))
        for h, (a, b) in enumerate(self.hpairs):
            for c in range(d):
                third[h, c] = coef @ (absk[a] * absk[b] * absk[c]) * BLANKET
        # for the fourth derivatives (:meth:`third_bounds`) and :meth:`fourier_series`
        self._fourier_coef = (coef, absk, series, radii, [f.reshape(-1) for f in freqs])
        return second, third

    # -- boxes -----------------------------------------------------------------------------------
    def root(self):
        """Centre and half-widths (copies: the search changes them) of the root box, see :meth:`_make_root`."""
        return self._root[0].copy(), self._root[1].copy()

    def _make_root(self):
        """Centre and half-widths (float arrays over the dims) of a box covering the configuration box.

        Every centre and half-width of the search is then a dyadic rational exactly representable in
        floats (children split at c +- h/2 exactly, so the leaves cover their parent exactly): a revolute
        joint's box is [-h, h] with h = 3217/1024 > pi (a full period, 12 bits); a prismatic joint's box
        (and a revolute joint's given a range in ``box``) is centred at a multiple of a power of two u with
        a half-width that is a multiple of u, chosen in exact rationals to contain the exact limits.
        """
        c, h = [], []
        for k in self.dims:
            if k in self.box:
                cc, hh = dyadic_interval(*self.box[k])
            elif self.robot.kinds[k] == "revolute":
                cc, hh = Fraction(0), Fraction(3217, 1024)
            else:
                lims = self.robot.chain.bodies[k].limits
                cc, hh = dyadic_interval(exact_bound(lims[0]), exact_bound(lims[1], above=True))
            c.append(float(cc))
            h.append(float(hh))
            if Fraction(c[-1]) != cc or Fraction(h[-1]) != hh:
                raise ArithmeticError(f"{self.robot.name}: joint {k + 1}'s root box is not exact in floats")
        return np.array(c, float), np.array(h, float)

    def _trig(self, c):
        """(cos c, sin c, radius) for a float c: arb balls rounded to floats, the radius covering both."""
        got = self._trig_cache.get(c)
        if got is None:
            x = flint.arb(c)
            cs, sn = x.cos(), x.sin()
            got = self._trig_cache[c] = (float(cs.mid()), float(sn.mid()),
                                         max(_up(float(cs.rad())), _up(float(sn.rad()))) + 2.0 ** -52)
        return got

    def _trig_bound(self, c, h):
        """Upper bounds of |cos| and |sin| on [c - h, c + h] (arb)."""
        got = self._bound_cache.get((c, h))
        if got is None:
            if h >= 3.2:
                got = (1.0, 1.0)
            else:
                ball = flint.arb(c, h)
                got = (min(1.0, _arb_upper(ball.cos())), min(1.0, _arb_upper(ball.sin())))
            self._bound_cache[(c, h)] = got
        return got

    def _inputs(self, C, H):
        """Ring inputs at box centres (B x V), their radius (B,), and bounds of |input| over the boxes."""
        B = C.shape[0]
        X = np.zeros((B, self.nvars))
        Ub = np.zeros((B, self.nvars))
        r = np.zeros(B)
        for a, k in enumerate(self.dims):
            v = self.var[k]
            if len(v) == 2:
                ic, is_ = v
                # boxes of one search share few centre values per joint: each is computed once (arb)
                vals, inv = np.unique(C[:, a], return_inverse=True)
                pts = np.array([self._trig(float(x)) for x in vals]).reshape(len(vals), 3)
                X[:, ic], X[:, is_] = pts[inv, 0], pts[inv, 1]
                r = np.maximum(r, pts[inv, 2])
                pairs, pinv = np.unique(np.stack([C[:, a], H[:, a]], axis=1), axis=0, return_inverse=True)
                ub = np.array([self._trig_bound(float(c), float(h)) for c, h in pairs]).reshape(len(pairs), 2)
                pinv = pinv.reshape(-1)
                Ub[:, ic], Ub[:, is_] = ub[pinv, 0], ub[pinv, 1]
            else:
                (ip,) = v
                sc = self.scale[k]
                X[:, ip] = C[:, a] / sc  # exact: a power of two
                Ub[:, ip] = np.minimum(1.0, np.nextafter(np.nextafter((np.abs(C[:, a]) + H[:, a]) / sc, np.inf),
                                                         np.inf))
        return X, r, Ub

    def _matrices(self, C, H):
        """D(c), G_k(c) with error bounds and the Taylor remainder bound, per box."""
        n, d, m = self.n, len(self.dims), len(self.pairs)
        B = C.shape[0]
        X, r, Ub = self._inputs(C, H)
        vals, errs = self.first.evaluate(X, r)
        hs = self.second.abs_bound(Ub)
        if self.fourier is not None:  # the Hessian at the centre plus the Fourier bound of the third derivatives
            hv, he = self.second.evaluate(X, r)
            centred = (np.abs(hv) + he + np.einsum("bk,pke->bpe", H, self.fourier[1]).reshape(B, -1)) * BLANKET
            hs = np.minimum(np.minimum(hs, centred), self.fourier[0].reshape(1, -1))

        def sym(flatvals):
            out = np.empty((flatvals.shape[0], n, n))
            for e, (i, j) in enumerate(self.pairs):
                out[:, i, j] = out[:, j, i] = flatvals[:, e]
            return out

        A0, E0 = sym(vals[:, :m]), sym(errs[:, :m])
        G = np.stack([sym(vals[:, m * (1 + a):m * (2 + a)]) for a in range(d)], axis=1) if d else np.zeros((B, 0, n, n))
        EG = np.stack([sym(errs[:, m * (1 + a):m * (2 + a)]) for a in range(d)], axis=1) if d else np.zeros((B, 0, n, n))
        Rem = np.zeros((B, n, n))
        Hk = np.zeros((B, d, n, n))  # per dim: sum_l H_kl h_l, the remainder's sensitivity to h_k
        for e, (a, b) in enumerate(self.hpairs):
            Hab = sym(hs[:, e * m:(e + 1) * m])
            w = H[:, a] * H[:, b] * (0.5 if a == b else 1.0)
            Rem += Hab * w[:, None, None]
            Hk[:, a] += Hab * H[:, b, None, None]
            if a != b:
                Hk[:, b] += Hab * H[:, a, None, None]
        Rem *= (1 + gamma(3 * len(self.hpairs) + 4)) * BLANKET
        return A0, E0, G, EG, Rem, Hk

    def gradient_enclosure(self, C, H):
        """Enclosures of the gradient over boxes: centres, radii.

        Parameters
        ----------
        C, H : ndarray
            Centres and half-widths of B boxes (B x d, over :attr:`dims`).

        Returns
        -------
        G, R : ndarray
            B x d x n x n: for every q in box b, |dM/dq_k(q) - G[b, a]| <= R[b, a] entrywise (k = dims[a]),
            by the mean value theorem with the bounds of the second derivatives over the box that the Taylor
            enclosure uses; R covers the rounding of G and of itself.
        score : ndarray
            B x d: how much each half-width adds to the radii (a split heuristic, no evidence).
        """
        _, _, G, EG, _, Hk = self._matrices(C, H)
        # Hk[:, a] = sum_b sup|d^2 M / dq_a dq_b| h_b: d products and sums of non-negative floats per entry
        R = (EG + Hk * (1 + gamma(3 * len(self.hpairs) + 4))) * BLANKET + (len(self.dims) + 1) * ETA
        score = H * Hk.sum(axis=(2, 3))
        return G, R, score

    def fourier_series(self):
        """The Fourier series of the entries, or None.

        See :meth:`_fourier_bounds`.

        Returns
        -------
        (F, eps, freqs) or None
            F (m x K complex): float coefficients of the entries (:attr:`pairs`) at the K frequencies, each
            within eps[e] of the exact one (|F~ - F| <= eps, both the FFT's rounding and the values');
            freqs: per dim the integer frequency of each of the K coefficients (floats).
        """
        if self.fourier is None:
            return None
        _, _, F, eps, freqs = self._fourier_coef
        return F, eps, freqs

    def fourier_sup(self, a=None):
        """Global bounds of sup |M_ij| from the Fourier series.

        Parameters
        ----------
        a : int, optional
            A dim position: then the bounds are of sup |dM_ij / dq_(dims a)|.

        Returns
        -------
        ndarray or None
            n x n, from |sum_k F_k exp(i k.q)| <= sum_k |F_k| (|k_a|) over the torus; None without the
            Fourier series (see :meth:`_fourier_bounds`).
        """
        if self.fourier is None:
            return None
        coef, absk = self._fourier_coef[:2]
        w = np.ones(coef.shape[1]) if a is None else absk[a]
        return self._sym((coef @ w) * (1 + gamma(coef.shape[1] + 1)) * BLANKET + coef.shape[1] * ETA)

    def _third(self):
        """The third derivatives of the entries compiled (triples a <= b <= c of dims), their index by sorted
        triple, and the global Fourier bounds of the fourth derivatives (quadruples a <= b <= c <= e)."""
        if self._third_data is None:
            d, flat, R = len(self.dims), self._taylor[3], self.ring
            triples = [(a, b, c) for a in range(d) for b in range(a, d) for c in range(b, d)]
            hidx = {hp: e for e, hp in enumerate(self.hpairs)}
            m = len(flat)
            polys = [R.diff(self._taylor[1][hidx[(a, b)] * m + e], self.dims[c]) for a, b, c in triples
                     for e in range(m)]
            coef, absk = self._fourier_coef[:2]
            fourth = np.empty((len(triples), d, m))
            for t, (a, b, c) in enumerate(triples):
                for e in range(d):
                    fourth[t, e] = coef @ (absk[a] * absk[b] * absk[c] * absk[e]) * BLANKET
            self._third_data = (PolyArray(polys, self.nvars, self._taylor[2]), {tr: t for t, tr in enumerate(triples)},
                                fourth)
        return self._third_data

    def third_bounds(self, X, r, H):
        """Bounds of the third derivatives over boxes.

        Parameters
        ----------
        X, r : ndarray
            The ring inputs at the box centres and their radii (:meth:`_inputs`).
        H : ndarray
            The half-widths (B x d).

        Returns
        -------
        (ndarray, dict)
            B x triples x m bounds of sup |d^3 M_e / dq_a dq_b dq_c| over the boxes: the smaller of the global
            Fourier bound and the value at the centre (rigorous error) plus the Fourier bound of the fourth
            derivatives times the half-widths (the mean value theorem); the index of each sorted triple.
        """
        poly, index, fourth = self._third()
        B, m = X.shape[0], len(self.pairs)
        tv, te = poly.evaluate(X, r)
        tv, te = tv.reshape(B, len(index), m), te.reshape(B, len(index), m)
        local = (np.abs(tv) + te + np.einsum("be,tem->btm", H, fourth)) * (1 + gamma(len(self.dims) + 3)) * BLANKET
        glob = np.empty((len(index), m))
        third = self.fourier[1]
        hidx = {hp: e for e, hp in enumerate(self.hpairs)}
        for (a, b, c), t in index.items():
            glob[t] = third[hidx[(a, b)], c]
        return np.minimum(local + (len(self.dims) + 1) * ETA, glob[None]), index

    def gradient_taylor(self, C, H):
        """Second-order enclosures of the gradient over boxes.

        It needs the Fourier bounds (:meth:`_fourier_bounds`).

        Parameters
        ----------
        C, H : ndarray
            Centres and half-widths of B boxes (B x d, over :attr:`dims`).

        Returns
        -------
        tuple or None
            (G, EG, K, EK, RG, share): for every q in box b and k = dims[a],
            dM/dq_k(q) = G[b, a] + sum_c K[b, a, c] (q_c - c_c) + S with |S| <= RG[b, a] + EG[b, a] +
            sum_c EK[b, a, c] h_c entrywise: G (B x d x n x n) and K (B x d x d x n x n, the second
            derivatives) at the centres with their rigorous evaluation errors EG, EK, and RG the Taylor
            remainder from bounds of the third derivatives over the box (:meth:`third_bounds`); share
            (B x d) each half-width's part of RG (a split heuristic). None when there are no
            Fourier bounds (a prismatic joint, or too large a grid).
        """
        if self.fourier is None:
            return None
        n, d, m = self.n, len(self.dims), len(self.pairs)
        B = C.shape[0]
        X, r, _ = self._inputs(C, H)
        vals, errs = self.first.evaluate(X, r)
        hv, he = self.second.evaluate(X, r)
        G = self._sym(vals[:, m:].reshape(B, d, m))
        EG = self._sym(errs[:, m:].reshape(B, d, m))
        K, EK = np.zeros((B, d, d, n, n)), np.zeros((B, d, d, n, n))
        sup3, index = self.third_bounds(X, r, H)  # sup over the box of |d^3 M_e / dq_a dq_b dq_c|
        RG = np.zeros((B, d, m))
        share = np.zeros((B, d))  # each dim's part of the remainder (a split heuristic)
        for e, (a, b) in enumerate(self.hpairs):
            K[:, a, b] = K[:, b, a] = self._sym(hv[:, e * m:(e + 1) * m])
            EK[:, a, b] = EK[:, b, a] = self._sym(he[:, e * m:(e + 1) * m])
            w = H[:, a] * H[:, b] * (0.5 if a == b else 1.0)
            for c in range(d):
                part = w[:, None] * sup3[:, index[tuple(sorted((a, b, c)))]]
                RG[:, c] += part
                share[:, a] += part.sum(axis=1)
                share[:, b] += part.sum(axis=1)
        # RG[b, c] = 1/2 sum_ab sup |d^3 M / dq_a dq_b dq_c| h_a h_b: sums of non-negative products
        RG = self._sym(RG) * (1 + gamma(3 * len(self.hpairs) + 4)) * BLANKET + (len(self.hpairs) + 1) * ETA
        return G, EG, K, EK, RG, share

    def taylor_first(self, C, H):
        """The first-order Taylor enclosure over boxes.

        Parameters
        ----------
        C, H : ndarray
            Centres and half-widths of B boxes (B x d, over :attr:`dims`).

        Returns
        -------
        A0, E0, G, EG, Rem : ndarray
            For every q in box b, M(q) = A0[b] + sum_a G[b, a] (q_a - c_a) + S with
            |S| <= E0[b] + sum_a EG[b, a] h_a + Rem[b]: the values at the centre with their rigorous errors
            and the second-order remainder (B x n x n; G and EG B x d x n x n).
        """
        A0, E0, G, EG, Rem, _ = self._matrices(C, H)
        return A0, E0, G, EG, Rem

    def entry_bounds(self, C, H):
        """Upper bounds of |M_ij(q)| over boxes (first order).

        Parameters
        ----------
        C, H : ndarray
            Centres and half-widths of B boxes (B x d, over :attr:`dims`).

        Returns
        -------
        U : ndarray
            B x n x n: |M_ij(q)| <= U[b, i, j] for every q in box b, since
            M(q) = M(c) + sum_k G_k(c) (q_k - c_k) + R(q) with |R| <= the remainder bound; U covers the
            rounding of the values, of the sums below and underflow.
        centre : ndarray
            B x n x n: the float values at the centres (a guide, no evidence).
        score : ndarray
            B x d: how much each half-width adds to U (a split heuristic).
        """
        A0, E0, G, EG, Rem, Hk = self._matrices(C, H)
        d = len(self.dims)
        lin = (np.abs(G) * H[:, :, None, None]).sum(axis=1)
        lin_err = (EG * H[:, :, None, None]).sum(axis=1)
        # sums of d products (lin, lin_err) and of five non-negative terms: relative gamma(2d + 6), and an eta
        # per product for underflow
        U = (np.abs(A0) + E0 + lin + lin_err + Rem) * (1 + gamma(2 * d + 6)) * BLANKET + (2 * d + 6) * ETA
        score = H * (np.abs(G) + EG + Hk).sum(axis=(2, 3))
        return U, A0, score

    def _sym(self, v):
        """Symmetric matrices (..., n, n) from the upper-triangle values (..., pairs)."""
        i, j = np.array(self.pairs).T
        out = np.empty(v.shape[:-1] + (self.n, self.n))
        out[..., i, j] = v
        out[..., j, i] = v
        return out

    def arcs(self):
        """The control-point vertex test (:class:`lyapkit.certify.bezier.ArcVertices`), built on first use;
        None unless every joint D depends on is revolute."""
        if self._arcs is None:
            from .bezier import ArcVertices

            ok = self.dims and all(self.robot.kinds[k] == "revolute" for k in self.dims)
            self._arcs = ArcVertices(self) if ok else False
        return self._arcs or None

    def test(self, C, H, d, upper=False, vertices=True, scores=True, only=None):
        """Which boxes certify D(q) > d I (``upper``: D(q) < d I) everywhere in them (bool array), per box
        the split score of each dim (how much its width costs the bound; None without ``scores``), the
        extremes of the centre's spectrum and per box the tag of the test that proved it (:data:`TAGS`; a
        space where none did).

        The tests are tried cheapest first: :data:`TAYLOR` (the Jacobi-scaled, then the interval Cholesky test
        of the first-order enclosure), :data:`VERTEX` (the preconditioned vertex test) and :data:`CONTROL` (the
        control-point test). ``only`` (a tag) runs that test alone on every box: what a recheck of a stored
        leaf does. Each test is sound on its own, so a box any of them proves is proved."""
        if only is not None and only not in TAGS:
            raise ValueError(f"unknown test tag {only!r}")
        n, dd = self.n, len(self.dims)
        B = C.shape[0]
        how = np.full(B, " ")
        if only == CONTROL:  # no Taylor data needed: the centres' spectra (shown, not evidence) from D alone
            lo, hi = self.spectra(C)
            ok = np.zeros(B, bool)
            if dd and B and self.arcs() is not None:
                ok, _ = self.arcs().certify(C, H, d, upper, blame=False, sample=False)
            how[ok] = CONTROL
            return ok, None, lo, hi, how
        if only is None and vertices and dd and self.cost > TAYLOR_COST and self.arcs() is not None:
            # the control-point test alone: Taylor data this large costs more than that test's sample and proves
            # nothing the control points do not (measured on the Panda: a third of the search, no box proved);
            # split scores from the control points alone (ties: the widest dim)
            lo, hi = self.spectra(C)
            ok, culprit = self.arcs().certify(C, H, d, upper, blame=scores)
            how[ok] = CONTROL
            if not scores:
                return ok, None, lo, hi, how
            return ok, np.nan_to_num(culprit, nan=0.0) + 1e-6 * H / H.max(axis=1, keepdims=True), lo, hi, how
        A0, E0, G, EG, Rem, Hk = self._matrices(C, H)
        ev = np.linalg.eigvalsh(A0)
        diag = np.diagonal(A0, axis1=1, axis2=2)
        S = 1.0 / np.sqrt(np.maximum(np.abs(diag), 1e-300 + 1e-9 * np.abs(diag).max(axis=1, keepdims=True)))
        sgn = -1.0 if upper else 1.0
        idx = np.arange(n)
        lin = (np.abs(G) * H[:, :, None, None]).sum(axis=1)
        lin_err = (EG * H[:, :, None, None]).sum(axis=1)
        dI = np.zeros((B, n, n))
        dI[:, idx, idx] = d
        # the rounding of A0 + steps G - d I (and of lin, lin_err themselves), relative, plus an absolute eta per
        # product for underflow (see lyapkit.certify.polyeval)
        rnd = gamma(dd + 8) * (np.abs(A0) + lin + np.abs(dI)) + (2 * dd + 8) * ETA
        ok = np.zeros(B, bool)
        if only in (None, TAYLOR):
            SS = S[:, :, None] * S[:, None, :]
            E = SS * (E0 + lin_err + rnd) * BLANKET
            rho_e = E.sum(axis=2).max(axis=1) * (1 + gamma(n)) * BLANKET
            rho_r = (SS * Rem).sum(axis=2).max(axis=1) * (1 + gamma(n + 2)) * BLANKET
            rho_lin = (SS * lin).sum(axis=2).max(axis=1) * (1 + gamma(n + 2)) * BLANKET
            M = SS * (sgn * (A0 - dI))
            ok = cholesky_certifies(M, rho_e + rho_r + rho_lin)
            # interval Cholesky of the first-order enclosure (no scaling: a small pivot keeps its own radius)
            todo = np.flatnonzero(~ok)
            if len(todo):
                t = todo
                rad = (E0 + lin_err + rnd + lin + Rem)[t] * BLANKET
                mid = sgn * (A0 - dI)[t]
                ok[t] = interval_cholesky_certifies(down(mid - rad), up(mid + rad))
            how[ok] = TAYLOR
        todo = np.flatnonzero(~ok)
        if vertices and dd and len(todo) and only in (None, VERTEX):
            signs = np.array(list(np.ndindex(*(2,) * dd)), float) * 2 - 1  # (2^d, d)
            for a in range(0, len(todo), max(1, 4096 // len(signs))):
                t = todo[a:a + max(1, 4096 // len(signs))]
                steps = signs[None, :, :] * H[t][:, None, :]  # (b, 2^d, d)
                Av = sgn * (A0[t][:, None] + np.einsum("bvk,bkij->bvij", steps, G[t]) - dI[t][:, None])
                rad = np.broadcast_to(((E0 + lin_err + rnd + Rem)[t] * BLANKET)[:, None], Av.shape)
                # every matrix of conv{A_v} + [-R, R] is positive definite if every A_v + [-R, R] is:
                # a convex combination of positive definite matrices is positive definite
                good = precond_certifies(Av.reshape(-1, n, n), rad.reshape(-1, n, n))
                ok[t] = good.reshape(len(t), len(signs)).all(axis=1)
            how[ok & (how == " ")] = VERTEX
        if only is not None:
            return ok, None, ev[:, 0], ev[:, -1], how
        todo, culprit = np.flatnonzero(~ok), None
        if vertices and dd and len(todo) and self.arcs() is not None:
            ok[todo], culprit = self.arcs().certify(C[todo], H[todo], d, upper, blame=scores)
            how[ok & (how == " ")] = CONTROL
        if not scores:
            return ok, None, ev[:, 0], ev[:, -1], how
        # split where the width costs the test most: dim k's share h_k (|G_k| + H_k) of the radius, in the
        # coordinates of the preconditioned test (X = L^-T of the centre's shifted matrix; any X will do
        # for a heuristic, the Jacobi scaling where that matrix is not positive definite), by its largest
        # row sum
        try:
            X = np.transpose(np.linalg.inv(np.linalg.cholesky(sgn * (A0 - dI))), (0, 2, 1))
        except np.linalg.LinAlgError:  # a centre beyond the target (the search then retargets)
            X = np.eye(n)[None] * S[:, :, None]
        aX = np.abs(X)
        share = (np.abs(G) + Hk) * H[:, :, None, None]
        score = np.einsum("bki,bdkl,blj->bdij", aX, share, aX).sum(axis=3).max(axis=2)
        # where the control-point test failed or did not apply, its split score decides (ties: the Taylor score)
        # for D itself (measured: on the UR5 it takes a quarter of the boxes; on dg/dq of the PUMA the Taylor share
        # does better)
        if culprit is not None and self.inertia:
            pick = ~np.isnan(culprit).any(axis=1)
            t = todo[pick]
            rank = score[t] / np.maximum(score[t].max(axis=1, keepdims=True), 1e-300)
            score[t] = culprit[pick] + 1e-6 * rank
        return ok, score, ev[:, 0], ev[:, -1], how

    def spectra(self, Q):
        """Float extremes of the spectrum of D at configurations Q (rows over the dims)."""
        X, _, _ = self._inputs(Q, np.full_like(Q, 4.0))
        vals, _ = self.flat_d.evaluate(X, 0.0)
        n = self.n
        M = np.empty((len(Q), n, n))
        for e, (i, j) in enumerate(self.pairs):
            M[:, i, j] = M[:, j, i] = vals[:, e]
        ev = np.linalg.eigvalsh(M)
        return ev[:, 0], ev[:, -1]

    def seen(self, samples, seed=0, refine=True):
        """Float extremes of the spectrum over random configurations, refined by local search unless ``refine``
        is False (a guide for the targets of the search, or a number displayed; never evidence)."""
        if not self.dims:
            lo, hi = self.spectra(np.zeros((1, 0)))
            return float(lo[0]), float(hi[0])
        rng = np.random.default_rng(seed)
        lows = np.array([a for a, _ in self.ranges.values()])
        highs = np.array([b for _, b in self.ranges.values()])
        Q = rng.uniform(lows, highs, size=(samples, len(self.dims)))
        lo, hi = self.spectra(Q)
        if not refine:
            return float(lo.min()), float(hi.max())
        best = []
        for vals, sign in ((lo, 1.0), (hi, -1.0)):
            start = Q[np.argsort(sign * vals)[:4]]
            best.append(min(sign * self._descend(q, sign, lows, highs) for q in start) * sign)
        return min(best[0], float(lo.min())), max(best[1], float(hi.max()))

    def _descend(self, q, sign, lows, highs, iters=60):
        """sign * (extreme eigenvalue) minimised from q by a compass search over the dims (floats)."""
        d = len(q)
        step = 0.2 * (highs - lows) / 2 / math.pi
        q = q.copy()

        def f(Z):
            lo, hi = self.spectra(Z)
            return sign * (lo if sign > 0 else hi)

        fq = float(f(q[None])[0])
        for _ in range(iters):
            cand = np.repeat(q[None], 2 * d, axis=0)
            for a in range(d):
                cand[2 * a, a] += step[a]
                cand[2 * a + 1, a] -= step[a]
            cand = np.clip(cand, lows, highs)
            fc = f(cand)
            k = int(np.argmin(fc))
            if fc[k] < fq:
                q, fq = cand[k], float(fc[k])
            else:
                step = step / 2
                if step.max() < 1e-7:
                    break
        return sign * fq


_ENCLOSURES = weakref.WeakKeyDictionary()


def enclosure(robot) -> "InertiaEnclosure":
    """The :class:`InertiaEnclosure` of a model, built once per model object."""
    enc = _ENCLOSURES.get(robot)
    if enc is None:
        enc = _ENCLOSURES[robot] = InertiaEnclosure(robot, box=workspace_box(robot))
    return enc


def workspace_box(robot):
    """The box the bounds of a model are proved on beyond its prismatic limits: None for a serial arm (all
    angles), the revolute joints' limits for a parallel platform (its pose angles are a chart of the
    workspace box only: M(x) is singular at theta = +-pi/2)."""
    if robot.chain.platform is None:
        return None
    return {k: b.limits for k, b in enumerate(robot.chain.bodies) if b.kind == "revolute"}
