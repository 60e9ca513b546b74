"""Critical points of a potential W(q): found in floats, certified in arb.

For a loop whose Lyapunov function is V = 1/2 qd^T D qd + W(q) and whose
LaSalle set is {grad W = 0}, the equilibria are the critical points of W.
:func:`critical_points` finds them by deterministic multi-start damped Newton
(Levenberg-Marquardt on grad W = 0, vectorised over all starts in numpy) and
then certifies each root with python-flint ball arithmetic:

* existence and uniqueness of a critical point in a box X around the root by
  the Krawczyk test: with y the box centre, Y ~ H(y)^-1 a float matrix (used
  exactly), K(X) = y - Y g(y) + (I - Y H(X)) (X - y); K(X) in the interior
  of X proves that X holds exactly one zero of g = grad W (and that it lies
  in K(X)). g and the Hessian H are exact derivatives of W in the robot's
  ring, evaluated over X with cos/sin of the angle balls;
* the inertia of H on the whole box by Jacobi's rule: if every leading
  principal minor of H(X) (in some order of the joints) has a sign, the
  number of negative eigenvalues is the number of sign changes in
  1, d_1, ..., d_n, for every symmetric matrix in the enclosure, so for the
  Hessian at every point of X. No negative eigenvalue: a strict local
  minimum; at least one: an unstable equilibrium.

What is *not* proven: that the search found every critical point
(``complete`` is always False). A root whose Krawczyk test fails (a singular
Hessian, e.g. a continuum of critical points) is reported uncertified with
kind "degenerate"; numerically singular roots are thinned to one per
``MERGE_DEGENERATE`` rad before certification (samples of a continuum).
Only interior critical points are sought: a minimum of W on the boundary of
the joint limits is not a critical point and is not reported. "target" rests
on a numeric test (|W(centre)| < 1e-20, evaluated in 256-bit arb) plus 0 in
the rigorous W enclosure; W = 0 is not proven exactly. The budget counts
starts and iterations, not seconds.
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass
from fractions import Fraction

import flint
import numpy as np

from ..errors import InputError

__all__ = ["Equilibrium", "EquilibriumSearch", "critical_points", "MAX_JOINTS", "MAX_STARTS"]

MAX_JOINTS = 6
MAX_STARTS = 4096
#: Levenberg-Marquardt iterations per start (the other half of the budget)
ITERATIONS = 60
#: Krawczyk box radii tried, smallest first (powers of two: exact in arb)
RADII = (2.0**-30, 2.0**-20, 2.0**-12)
#: roots closer than this (max norm, angles modulo 2 pi) are one root
MERGE = 1e-7
#: uncertified (degenerate) roots closer than this are reported once: samples of a continuum
MERGE_DEGENERATE = 0.25
#: a root whose float Hessian has min |eigenvalue| below this times max(1, max |eigenvalue|) is thinned out
SINGULAR = 1e-6


def _frac(x: flint.arb) -> Fraction:
    m, e = x.man_exp()
    return Fraction(int(m)) * Fraction(2) ** int(e)


def _bounds(x: flint.arb) -> tuple:
    """Exact (lo, hi) of a ball."""
    mid, rad = _frac(x.mid()), _frac(x.rad())
    return mid - rad, mid + rad


@dataclass(frozen=True)
class Equilibrium:
    """One critical point of W, with its box and what was proven there.

    ``box`` holds exact (lo, hi) Fractions per joint; ``W_enclosure`` exact
    Fractions with lo <= W <= hi on the whole box (rigorous). ``kind`` is
    "target" (a certified minimum with W ~ 0: numerically W < 1e-20 relative
    to W's scale and 0 in the enclosure), "minimum", "saddle", "maximum" or
    "degenerate" (Krawczyk test failed). ``certified`` means both the unique
    critical point in the box and the Hessian's inertia on it are proven.
    """

    q: tuple
    box: tuple
    W: float
    W_enclosure: tuple
    kind: str
    certified: bool
    detail: str

    def to_dict(self) -> dict:
        """JSON-ready record; exact numbers as rational strings."""
        return {"q": list(self.q), "box": [[str(a), str(b)] for a, b in self.box], "W": self.W,
                "W_enclosure": [str(a) for a in self.W_enclosure], "kind": self.kind,
                "certified": self.certified, "detail": self.detail}


@dataclass(frozen=True)
class EquilibriumSearch:
    """The critical points found, sorted by W, and the work spent."""

    equilibria: tuple
    starts: int
    iterations: int
    complete: bool = False

    def spurious_minima(self) -> list:
        """Certified strict local minima whose W enclosure excludes 0 (stable, f(q) != xbar)."""
        return [e for e in self.equilibria if e.certified and e.kind == "minimum" and e.W_enclosure[0] > 0]

    def to_dict(self) -> dict:
        """JSON-ready record."""
        return {"equilibria": [e.to_dict() for e in self.equilibria], "starts": self.starts,
                "iterations_per_start": self.iterations, "complete": self.complete}


class _Compiled:
    """W, grad W and the Hessian as one table of monomials in c_i, s_i, p_i."""

    def __init__(self, R, W):
        n = R.n
        names = R.ctx.names()
        cols = []  # (ring variable index, joint, "c"/"s"/"p")
        for k, nm in enumerate(names):
            if nm[0] in "csp" and nm[1:].isdigit():
                cols.append((k, int(nm[1:]) - 1, nm[0]))
        angle = {k for k, _, _ in cols}
        self.grad = [R.diff(W, i) for i in range(n)]
        self.hess = {(i, j): R.diff(self.grad[i], j) for i in range(n) for j in range(i, n)}
        self.polys = [W] + self.grad + [self.hess[i, j] for i in range(n) for j in range(i, n)]
        for p in self.polys:
            bad = [nm for k, (nm, d) in enumerate(zip(names, p.degrees())) if d > 0 and k not in angle]
            if bad:
                raise InputError(field=("W", None), detail=f"depends on {', '.join(sorted(set(bad)))} after the "
                                 "robot's parameter values are substituted; expected a function of q only")
        self.n, self.cols = n, cols
        index = {}
        for p in self.polys:
            for m in p.monoms():
                index.setdefault(tuple(m[k] for k, _, _ in cols), len(index))
        self.E = np.array(list(index), dtype=np.int64).reshape(len(index), len(cols))
        self.Cf = np.zeros((len(index), len(self.polys)))
        self.Cx = [[] for _ in self.polys]
        for j, p in enumerate(self.polys):
            for m, c in zip(p.monoms(), p.coeffs()):
                t = index[tuple(m[k] for k, _, _ in cols)]
                self.Cf[t, j] = float(c)
                self.Cx[j].append((t, c))  # exact fmpq: rounded at the working precision
        self.scale = [sum(abs(float(c)) for c in p.coeffs()) for p in self.polys]
        self.gscale = max(self.scale[1:n + 1]) or 1.0

    def _vars(self, Q, cos, sin):
        return [cos(Q[i]) if k == "c" else sin(Q[i]) if k == "s" else Q[i] for _, i, k in self.cols]

    def floats(self, Q):
        """(W, g, H) at the rows of Q: shapes (N,), (N, n), (N, n, n)."""
        V = self._vars(Q.T, np.cos, np.sin)
        M = np.ones((Q.shape[0], len(self.E)))
        for v, x in enumerate(V):
            deg = self.E[:, v]
            if deg.max() > 0:
                pw = np.stack([x**d for d in range(deg.max() + 1)], axis=1)
                M *= pw[:, deg]
        vals = M @ self.Cf
        n = self.n
        H = np.empty((Q.shape[0], n, n))
        col = n + 1
        for i in range(n):
            for j in range(i, n):
                H[:, i, j] = H[:, j, i] = vals[:, col]
                col += 1
        return vals[:, 0], vals[:, 1:n + 1], H

    def balls(self, X, only_W=False):
        """Enclosures of (W, g, H) over the box X (a list of arb, one per joint), or of W only."""
        V = self._vars(X, lambda a: a.cos(), lambda a: a.sin())
        mons = []
        for row in self.E:
            m = flint.arb(1)
            for x, d in zip(V, row):
                for _ in range(int(d)):  # products only: arb's ** is exp(y log x), NaN for x <= 0
                    m *= x
            mons.append(m)
        if only_W:
            return sum((c * mons[t] for t, c in self.Cx[0]), flint.arb(0))
        vals = [sum((c * mons[t] for t, c in terms), flint.arb(0)) for terms in self.Cx]
        n = self.n
        H = [[None] * n for _ in range(n)]
        col = n + 1
        for i in range(n):
            for j in range(i, n):
                H[i][j] = H[j][i] = vals[col]
                col += 1
        return vals[0], vals[1:n + 1], H


def _domain(robot):
    """Per joint (lo, hi, circular): the circle [-pi, pi) or the joint limits."""
    out = []
    for i, b in enumerate(robot.chain.bodies):
        lim = None if b.limits is None else (float(b.limits[0]), float(b.limits[1]))
        if b.kind == "revolute":
            if lim is None or lim[1] - lim[0] >= 2 * math.pi - 1e-12:
                out.append((-math.pi, math.pi, True))
            else:
                out.append((lim[0], lim[1], False))
        elif lim is None or not lim[0] < lim[1]:
            raise InputError(field=("joint", str(i + 1)), detail="prismatic without limits (lower < upper): the "
                             "search for critical points needs a bounded range; give limits = [lower, upper]")
        else:
            out.append((lim[0], lim[1], False))
    return out


def _halton(N, n, seed):
    """N deterministic points of [0, 1)^n (Halton, shifted by a seeded rotation when seed != 0)."""
    primes = [2, 3, 5, 7, 11, 13][:n]
    U = np.empty((N, n))
    for j, b in enumerate(primes):
        for k in range(N):
            f, x, i = 1.0, 0.0, k + 1
            while i:
                f /= b
                x += f * (i % b)
                i //= b
            U[k, j] = x
    if seed:
        U = (U + np.random.default_rng(seed).random(n)) % 1.0
    return U


def _wrap(Q, circ):
    Q[:, circ] = (Q[:, circ] + np.pi) % (2 * np.pi) - np.pi
    return Q


def _newton(comp, Q, dom, iters):
    """Levenberg-Marquardt on g(q) = 0 from every row of Q; returns the rows with |g| small."""
    lo = np.array([d[0] for d in dom])
    hi = np.array([d[1] for d in dom])
    circ = np.array([d[2] for d in dom])
    n = comp.n
    _, G, H = comp.floats(Q)
    res = np.abs(G).max(axis=1)
    lam = np.full(len(Q), 1e-3)
    active = np.arange(len(Q))
    stop = 1e-13 * comp.gscale
    for _ in range(iters):
        active = active[(res[active] > stop) & (lam[active] < 1e8)]
        if not len(active):
            break
        g, h = G[active], H[active]
        A = np.einsum("nki,nkj->nij", h, h)
        damp = lam[active] * (np.einsum("nii->n", A) / n + 1e-300)
        A = A + damp[:, None, None] * np.eye(n)
        dx = -np.linalg.solve(A, np.einsum("nki,nk->ni", h, g)[..., None])[..., 0]
        dx /= np.maximum(1.0, np.abs(dx).max(axis=1))[:, None]  # steps of at most 1 (rad or m)
        trial = _wrap(Q[active] + dx, circ)
        trial[:, ~circ] = np.clip(trial[:, ~circ], lo[~circ], hi[~circ])
        _, Gt, Ht = comp.floats(trial)
        rt = np.abs(Gt).max(axis=1)
        ok = rt < res[active]
        acc = active[ok]
        Q[acc], G[acc], H[acc], res[acc] = trial[ok], Gt[ok], Ht[ok], rt[ok]
        lam[acc] = np.maximum(lam[acc] / 10, 1e-12)
        lam[active[~ok]] *= 10
    return Q[res < 1e-9 * comp.gscale]


def _polish(comp, Y, circ, steps=3):
    """Plain Newton steps on roots with nonsingular Hessians (a row moves only while |g| decreases)."""
    _, G, H = comp.floats(Y)
    res = np.abs(G).max(axis=1)
    for _ in range(steps):
        Z = _wrap(Y - np.linalg.solve(H, G[..., None])[..., 0], circ)
        _, Gz, Hz = comp.floats(Z)
        rz = np.abs(Gz).max(axis=1)
        ok = rz < res
        Y[ok], G[ok], H[ok], res[ok] = Z[ok], Gz[ok], Hz[ok], rz[ok]
    return Y


def _merge(rows, tol, circ):
    """The rows, in order, that are farther than tol from every earlier kept row (angles mod 2 pi)."""
    keep = np.empty((len(rows), rows.shape[1] if rows.ndim == 2 else 0))
    k = 0
    for r in rows:
        if k:
            d = np.abs(keep[:k] - r)
            d[:, circ] = np.minimum(d[:, circ], 2 * np.pi - d[:, circ])
            if d.max(axis=1).min() <= tol:
                continue
        keep[k] = r
        k += 1
    return keep[:k]


def _inertia(H):
    """Number of negative eigenvalues on the whole enclosure, and the joint order used, or None."""
    n = len(H)
    for perm in itertools.permutations(range(n)):
        signs = [1]
        for k in range(1, n + 1):
            d = flint.arb_mat([[H[perm[a]][perm[b]] for b in range(k)] for a in range(k)]).det()
            if not (d > 0 or d < 0):
                break
            signs.append(1 if d > 0 else -1)
        else:
            return sum(a != b for a, b in zip(signs, signs[1:])), perm
    return None


def _krawczyk(comp, y, r):
    """(proven, X, W(X), H(X)) for the box of radius r around y."""
    n = comp.n
    X = [flint.arb(float(v), r) for v in y]
    _, gy, _ = comp.balls([flint.arb(float(v)) for v in y])
    WX, _, HX = comp.balls(X)
    _, _, Hf = comp.floats(np.array([y]))
    try:
        Y = np.linalg.inv(Hf[0])
    except np.linalg.LinAlgError:
        return False, X, WX, HX
    if not np.all(np.isfinite(Y)):
        return False, X, WX, HX
    Ya = flint.arb_mat([[flint.arb(float(v)) for v in row] for row in Y])
    M = flint.arb_mat(n, n)
    for i in range(n):
        for j in range(n):
            M[i, j] = (1 if i == j else 0) - sum((Ya[i, k] * HX[k][j] for k in range(n)), flint.arb(0))
    Yg = Ya * flint.arb_mat([[v] for v in gy])
    for i in range(n):
        K = flint.arb(float(y[i])) - Yg[i, 0] + sum((M[i, j] * (X[j] - flint.arb(float(y[j]))) for j in range(n)), flint.arb(0))
        if not X[i].contains_interior(K):
            return False, X, WX, HX
    return True, X, WX, HX


def _certify(comp, y, Wy, wscale):
    n = comp.n
    for r in RADII:
        ok, X, WX, HX = _krawczyk(comp, y, r)
        if ok:
            break
    box = tuple(_bounds(x) for x in X)
    Wenc = _bounds(WX)
    if not ok:
        Hf = comp.floats(np.array([y]))[2][0]
        ev = np.linalg.eigvalsh(Hf)
        return box, Wenc, "degenerate", False, (
            f"Krawczyk test failed at every radius up to {r:g}: not proven isolated (float Hessian eigenvalues "
            f"{', '.join(f'{v:.3g}' for v in ev)}; a singular Hessian, e.g. a continuum of critical points)")
    how = f"Krawczyk K(X) in int(X) at radius {r:g}: exactly one critical point in the box"
    inert = _inertia(HX)
    if inert is None:
        ev = np.linalg.eigvalsh(comp.floats(np.array([y]))[2][0])
        kind = "minimum" if ev[0] > 0 else "maximum" if ev[-1] < 0 else "saddle"
        return box, Wenc, kind, False, how + "; Hessian inertia NOT proven (a leading minor encloses 0 in every " \
            f"joint order); kind {kind} from float eigenvalues only"
    neg, perm = inert
    kind = "minimum" if neg == 0 else "maximum" if neg == n else "saddle"
    how += (f"; Hessian has {neg} negative and {n - neg} positive eigenvalues on the whole box (Jacobi's rule, "
            f"leading minors in joint order {tuple(p + 1 for p in perm)})")
    if kind == "minimum" and Wenc[0] <= 0 <= Wenc[1] and abs(Wy).upper() < 1e-20 * max(1.0, wscale):
        kind = "target"
        how += "; 0 is in the W enclosure and |W(centre)| < 1e-20 (W = 0 itself is not proven exactly)"
    return box, Wenc, kind, True, how


def critical_points(robot, W_poly, *, starts=None, seed=0) -> EquilibriumSearch:
    """Find and certify the critical points of W(q) over the configuration space.

    Parameters
    ----------
    robot : Manipulator
        The robot whose ring ``W_poly`` lives in; its parameter values are
        substituted. Revolute angles range over [-pi, pi) (or their joint
        limits when narrower), prismatic joints over their limits (required).
    W_poly : flint.fmpq_mpoly
        W in ``robot.ring`` (c_i, s_i, p_i and parameters; no velocities).
    starts : int, optional
        Newton starts (the work budget, with ``ITERATIONS`` steps each);
        default ``min(4096, 4 * 16**n)``, at most ``MAX_STARTS``.
    seed : int
        0: the plain Halton start set; other values rotate it (deterministic).

    Returns
    -------
    EquilibriumSearch
        Critical points sorted by W; ``complete`` is False: the search does
        not prove that no other critical point exists.

    Examples
    --------
    >>> import lyapkit as lk
    >>> robot = lk.load_robot("planar2", symbolic=False)
    >>> R = robot.ring
    >>> res = critical_points(robot, 1 - R.cos(1), starts=64)   # W = 1 - cos q2: every q1 is critical
    >>> {e.kind for e in res.equilibria}, any(e.certified for e in res.equilibria)
    ({'degenerate'}, False)
    """
    R = robot.ring
    n = R.n
    if not isinstance(W_poly, flint.fmpq_mpoly) or W_poly.context() is not R.ctx:
        raise InputError(field=("W", None), detail=f"expected a polynomial in {robot.name}'s ring (robot.ring)")
    if n > MAX_JOINTS or n < 1:
        raise InputError(field=("robot", robot.name), detail=f"{n} joints: the search for critical points handles "
                         f"1 to {MAX_JOINTS}")
    N = min(MAX_STARTS, 4 * 16**n) if starts is None else starts
    if not isinstance(N, (int, np.integer)) or not 1 <= N <= MAX_STARTS:
        raise InputError(field=("starts", None), detail=f"expected an integer in 1..{MAX_STARTS}, got {starts!r}")
    vals = {s: v for s, v in robot.params.items() if s in set(R.params)}
    W = R.reduce(R.subs_params(W_poly, vals) if vals else W_poly)
    comp = _Compiled(R, W)
    if all(g.is_zero() for g in comp.grad):
        raise InputError(field=("W", None), detail="is constant: every configuration is critical")
    dom = _domain(robot)
    circ = np.array([d[2] for d in dom])
    U = _halton(int(N), n, seed)
    Q0 = np.array([d[0] for d in dom]) + U * np.array([d[1] - d[0] for d in dom])
    roots = _merge(_wrap(_newton(comp, Q0, dom, ITERATIONS), circ), MERGE, circ)
    ev = np.linalg.eigvalsh(comp.floats(roots)[2]) if len(roots) else np.zeros((0, n))
    absev = np.abs(ev)
    regular = absev.min(axis=1, initial=np.inf) > SINGULAR * np.maximum(1.0, absev.max(axis=1, initial=0.0))
    # numerically singular roots (e.g. samples of a continuum) are thinned out before certification
    polished = _merge(_polish(comp, roots[regular], circ), MERGE, circ)
    lo, hi = np.array([d[0] for d in dom]), np.array([d[1] for d in dom])
    polished = polished[np.all(circ | ((polished >= lo) & (polished <= hi)), axis=1)]
    reps = list(polished) + list(_merge(roots[~regular], MERGE_DEGENERATE, circ))
    found = []
    for y in reps:
        with flint.ctx.workprec(256):  # W at the centre, free of the float cancellation of the monomial sum
            Wy = comp.balls([flint.arb(float(v)) for v in y], only_W=True)
        Wf = float(Wy.mid())
        box, Wenc, kind, cert, detail = _certify(comp, y, Wy, comp.scale[0])
        found.append(Equilibrium(q=tuple(float(v) for v in y), box=box, W=Wf, W_enclosure=Wenc, kind=kind,
                                 certified=cert, detail=detail))
    found.sort(key=lambda e: (e.W, e.q))
    return EquilibriumSearch(equilibria=tuple(found), starts=int(N), iterations=ITERATIONS)
