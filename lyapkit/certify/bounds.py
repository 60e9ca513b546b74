"""Certified bounds over all configurations: d_min I <= D(q) <= d_max I, k_c, k_g.

Sound by construction, with every inequality decided in exact arithmetic:

* **Inertia bounds** by branch and bound over the configuration space (the
  whole torus for revolute joints, the joint limits for prismatic ones).
  On a box with centre q0 (an exact rational point on each circle) and
  half-widths h, every entry satisfies the second-order Taylor bound
  |D_ij(q) - D_ij(q0)| <= sum_k |dD_ij/dq_k(q0)| h_k + 1/2 sum_kl M_ijkl h_k h_l,
  where M_ijkl bounds |d2 D_ij / dq_k dq_l| everywhere (the sum of the
  absolute coefficients of that trigonometric polynomial, since |cos|, |sin|
  <= 1). With R the matrix of these bounds, Weyl's inequality and Gershgorin
  give lambda_min(D(q)) >= lambda_min(D(q0)) - max_i sum_j R_ij, and the
  eigenvalue bound of the exact rational D(q0) is itself certified by an
  exact LDL^T of D(q0) - mu I. Boxes are split until the certified bound is
  within ``tol`` of the extreme seen on the box centres, or the budget ends
  (the bound then stays sound, only looser).
* **Coriolis and gravity-gradient bounds** from the same coefficient sums:
  ||C(q, qd)||_2 <= k_c ||qd|| with k_c^2 = sum_i ||dC/dqd_i||_F^2 bounded
  entrywise, and ||dg/dq||_2 <= k_g likewise. These are global and sound;
  the sampled values printed next to them show how loose they are.
"""

from __future__ import annotations

import heapq
import math
import random
from fractions import Fraction

import numpy as np

from ..algebra import to_fraction
from ..errors import ModelError
from .exact import ldl

__all__ = ["inertia_bounds", "coriolis_bound", "gravity_gradient_bound", "robot_bounds"]

_TWO_PI = 2 * math.pi


def _numeric_polys(robot, polys):
    R = robot.ring
    vals = {s: v for s, v in robot.params.items() if s in set(R.params)}
    return [R.subs_params(p, vals) if vals else p for p in polys]


def _abs_bound(robot, p, xmax):
    """sup |p| over the torus and the prismatic ranges: sum |coeff| prod |x|^e."""
    names = robot.ring.ctx.names()
    total = Fraction(0)
    for monom, coeff in zip(p.monoms(), p.coeffs()):
        term = abs(to_fraction(coeff))
        for nm, e in zip(names, monom):
            if e and nm[0] == "p" and nm[1:].isdigit():
                term *= xmax[int(nm[1:]) - 1] ** int(e)
        total += term
    return total


def _dims(robot, polys):
    """Joint indices the polynomials depend on."""
    names = robot.ring.ctx.names()
    used = set()
    for p in polys:
        for nm, d in zip(names, p.degrees()):
            if d and nm[0] in "scp" and nm[1:].isdigit():
                used.add(int(nm[1:]) - 1)
    return sorted(used)


def _ranges(robot, dims):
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


def _point(robot, center):
    """Exact evaluation point for the ring and the exact angle it stands for."""
    pts, actual = [], {}
    for i, k in enumerate(robot.kinds):
        theta = center.get(i, 0.0)
        if k == "revolute":
            t = Fraction(math.tan(theta / 2)).limit_denominator(10**6) if abs(theta) < math.pi - 1e-9 else None
            if t is None:  # theta = +-pi
                pts.append((Fraction(-1), Fraction(0)))
                actual[i] = math.pi
            else:
                pts.append(((1 - t * t) / (1 + t * t), 2 * t / (1 + t * t)))
                actual[i] = 2 * math.atan(float(t))
        else:
            x = Fraction(theta).limit_denominator(10**6)
            pts.append(x)
            actual[i] = float(x)
    return pts, actual


def _exact_eig_bounds(M):
    """Certified (lo, hi) with lo I <= M <= hi I for an exact symmetric rational M."""
    A = np.array([[float(x) for x in row] for row in M])
    ev = np.linalg.eigvalsh(A)
    n = len(M)
    scale = max(1.0, float(np.max(np.abs(ev))))
    lo, hi = None, None
    for k in range(30):
        delta = scale * 1e-12 * (4 ** k)
        if lo is None:
            mu = Fraction(ev[0] - delta)
            if ldl([[M[i][j] - (mu if i == j else 0) for j in range(n)] for i in range(n)]).positive_definite:
                lo = mu
        if hi is None:
            mu = Fraction(ev[-1] + delta)
            if ldl([[(mu if i == j else 0) - M[i][j] for j in range(n)] for i in range(n)]).positive_definite:
                hi = mu
        if lo is not None and hi is not None:
            return lo, hi, ev
    raise ArithmeticError("could not certify the eigenvalue bounds of an exact matrix")


def _sqrt_up(x: Fraction) -> Fraction:
    """A rational >= sqrt(x) for an exact x (0 for x <= 0)."""
    if x <= 0:
        return Fraction(0)
    f = float(x)
    if f == 0.0:  # below the float range: sqrt(x) < 1e-150
        return Fraction(1, 10**150)
    r = Fraction(math.sqrt(f)) * (1 + Fraction(1, 10**9))
    while r * r < x:
        r *= 1 + Fraction(1, 10**6)
    return r


def _row_sum_norm(M):
    return max(sum(abs(x) for x in row) for row in M)


def _two_level_lower(D0, Gs, hs, rem):
    """Lower bound of lambda_min(D0 + F) over ||F - sum G_k d_k|| <= rem, |d_k| <= h_k (exact).

    With v a (rational, approximate) eigenvector of the smallest eigenvalue of D0,
    rho = v^T D0 v / v^T v, r = ||D0 v - rho v|| / ||v||, L2 a certified lower bound of
    w^T D0 w over unit w orthogonal to v, and the perturbation bounds
    f >= -|v^T F v|, g >= ||F v||, phi >= ||F||, every unit x = a v + b w gives
    x^T (D0 + F) x >= [a b] [[rho - f, -(r + g)], [-(r + g), L2 - phi]] [a b]^T,
    so lambda_min(D0 + F) is at least the smallest eigenvalue of that 2 x 2 matrix.
    Returns None when the 2 x 2 bound cannot be certified (e.g. no gap).
    """
    n = len(D0)
    A = np.array([[float(x) for x in row] for row in D0])
    ev, vecs = np.linalg.eigh(A)
    v = [Fraction(float(x)) for x in vecs[:, 0]]
    vv = sum(x * x for x in v)
    Dv = [sum(D0[i][j] * v[j] for j in range(n)) for i in range(n)]
    rho = sum(v[i] * Dv[i] for i in range(n)) / vv
    r = _sqrt_up(sum((Dv[i] - rho * v[i]) ** 2 for i in range(n)) / vv)
    # L2: D0 - L2 I + c v v^T >= 0 certifies w^T D0 w >= L2 for w orthogonal to v
    scale = max(1.0, float(np.max(np.abs(ev))))
    c = (Fraction(float(ev[-1] - ev[0])) + 1) / vv
    L2 = None
    for k in range(12):
        mu = Fraction(float(ev[1]) - scale * 1e-10 * 4**k)
        M = [[D0[i][j] - (mu if i == j else 0) + c * v[i] * v[j] for j in range(n)] for i in range(n)]
        if ldl(M).positive_definite:
            L2 = mu
            break
    if L2 is None:
        return None
    f = rem + sum(abs(sum(v[i] * sum(G[i][j] * v[j] for j in range(n)) for i in range(n))) / vv * h
                  for G, h in zip(Gs, hs))
    g = rem + sum(_sqrt_up(sum(sum(G[i][j] * v[j] for j in range(n)) ** 2 for i in range(n)) / vv) * h
                  for G, h in zip(Gs, hs))
    phi = rem + sum(_row_sum_norm(G) * h for G, h in zip(Gs, hs))
    a, d, b = rho - f, L2 - phi, r + g
    if d <= a:
        return None
    guess = (float(a) + float(d) - math.hypot(float(a) - float(d), 2 * float(b))) / 2
    for k in range(12):
        mu = Fraction(guess - abs(guess) * 1e-9 * 4**k - 1e-300)
        if a - mu >= 0 and d - mu >= 0 and (a - mu) * (d - mu) >= b * b:
            return mu
    return None


def inertia_bounds(robot, *, tol=0.02, max_boxes=3000, time_budget=10.0):
    """Certified d_min, d_max with d_min I <= D(q) <= d_max I for all q.

    Returns
    -------
    dict with ``d_min``, ``d_max`` (exact Fractions, certified),
    ``d_min_seen``, ``d_max_seen`` (floats, extremes at evaluated points),
    ``boxes`` (number evaluated), ``dims`` (joints D depends on),
    ``complete`` (whether the tolerance was reached within the budget of
    ``max_boxes`` boxes and ``time_budget`` seconds; the bounds are sound
    either way, only looser when incomplete).
    """
    import time

    deadline = time.monotonic() + time_budget
    n = robot.n
    R = robot.ring
    Dp = [_numeric_polys(robot, row) for row in robot.D_poly]
    flat = [Dp[i][j] for i in range(n) for j in range(i, n)]
    dims = _dims(robot, flat)
    ranges = _ranges(robot, dims)
    xmax = _xmax(robot, flat)
    grad = {k: [[R.diff(Dp[i][j], k) for j in range(n)] for i in range(n)] for k in dims}
    hess = {(k, m): [[_abs_bound(robot, R.diff(grad[k][i][j], m), xmax) for j in range(n)] for i in range(n)]
            for a, k in enumerate(dims) for m in dims[a:]}

    def box_bounds(center, half):
        pts, actual = _point(robot, center)
        # the exact centre differs from the float centre: widen the box to keep covering it
        h = {k: half[k] + abs(actual[k] - center[k]) + 1e-12 for k in dims}
        D0 = [[R.evaluate(Dp[i][j], pts, None, None, robot.params) for j in range(n)] for i in range(n)]
        D0 = [[to_fraction(x) for x in row] for row in D0]
        lo, hi, ev = _exact_eig_bounds(D0)
        hf = {k: Fraction(h[k]) for k in dims}
        Gs = []
        for k in dims:
            G = [[R.evaluate(grad[k][i][j], pts, None, None, robot.params) for j in range(n)] for i in range(n)]
            Gs.append([[to_fraction(x) for x in row] for row in G])
        rem_m = [[Fraction(0)] * n for _ in range(n)]
        for (k, m), M in hess.items():
            w = hf[k] * hf[m] * (Fraction(1, 2) if k == m else 1)
            for i in range(n):
                for j in range(n):
                    rem_m[i][j] += M[i][j] * w
        rem = _row_sum_norm(rem_m)
        hs = [hf[k] for k in dims]
        # Weyl + Gershgorin on the entrywise enclosure
        rad = [[rem_m[i][j] + sum(abs(G[i][j]) * h for G, h in zip(Gs, hs)) for j in range(n)] for i in range(n)]
        rho = _row_sum_norm(rad)
        lo_b, hi_b = lo - rho, hi + rho
        if n > 1:  # sharper: two-level eigenvalue perturbation bound
            two = _two_level_lower(D0, Gs, hs, rem)
            if two is not None:
                lo_b = max(lo_b, two)
            neg = _two_level_lower([[-x for x in row] for row in D0], [[[-x for x in row] for row in G] for G in Gs],
                                   hs, rem)
            if neg is not None:
                hi_b = min(hi_b, -neg)
        return lo_b, hi_b, ev[0], ev[-1]

    # structural bounds, valid for all q: D = J + D_links with D_links >= 0 (a sum of Gram forms with
    # m_i >= 0 and I_i >= 0, validated exactly when the robot was loaded), so lambda_min(D) >= min J_ii
    # (Weyl); and lambda_max(D) <= min(trace D, max row sum of |D_ij|), each bounded over the torus by
    # the sum of absolute coefficients.
    Jd = [_numeric_polys(robot, [p])[0] for p in robot.J_poly]
    lo_struct = min((to_fraction(p.leading_coefficient())
                     if not p.is_zero() else Fraction(0)) for p in Jd)
    trace = Dp[0][0]
    for i in range(1, n):
        trace = trace + Dp[i][i]
    hi_struct = min(_abs_bound(robot, trace, xmax),
                    max(sum(_abs_bound(robot, Dp[i][j], xmax) for j in range(n)) for i in range(n)))
    _box = box_bounds

    def box_bounds(c, h):  # noqa: F811 - the structural bounds tighten every box
        lo, hi, elo, ehi = _box(c, h)
        return max(lo, lo_struct), min(hi, hi_struct), elo, ehi

    center = {k: (a + b) / 2 for k, (a, b) in ranges.items()}
    half = {k: (b - a) / 2 for k, (a, b) in ranges.items()}
    seen = [math.inf, -math.inf]
    # a first look at the extremes (exact evaluation at random rational points) to steer the search
    rng = random.Random(0)
    for _ in range(min(200, max_boxes)):
        pts, _ = _point(robot, {k: rng.uniform(a, b) for k, (a, b) in ranges.items()})
        ev = np.linalg.eigvalsh(np.array([[float(to_fraction(x)) for x in
                                           (R.evaluate(Dp[i][j], pts, None, None, robot.params) for j in range(n))]
                                          for i in range(n)]))
        seen[0], seen[1] = min(seen[0], ev[0]), max(seen[1], ev[-1])
    leaves, count = [], 0

    def violation(lo, hi):
        """How far a box's bounds are from the tolerance around what is seen (<= 0: fine)."""
        return max((seen[0] - tol * abs(seen[0]) - float(lo)) / max(abs(seen[0]), 1e-300),
                   (float(hi) - seen[1] - tol * abs(seen[1])) / max(abs(seen[1]), 1e-300))

    def push(c, h):
        nonlocal count
        lo, hi, elo, ehi = box_bounds(c, h)
        count += 1
        seen[0], seen[1] = min(seen[0], elo), max(seen[1], ehi)
        heapq.heappush(leaves, (-violation(lo, hi), count, c, h, lo, hi))

    push(center, half)
    complete = not dims
    done = []
    while leaves and count < max_boxes and time.monotonic() < deadline:
        _, cnt, c, h, lo, hi = heapq.heappop(leaves)
        v = violation(lo, hi)
        if v <= 0:
            done.append((v, cnt, c, h, lo, hi))
            if not leaves:
                complete = True
                break
            continue
        k = max(dims, key=lambda d: h[d])
        for sgn in (-1, 1):
            c2, h2 = dict(c), dict(h)
            h2[k] = h[k] / 2
            c2[k] = c[k] + sgn * h[k] / 2
            push(c2, h2)
    else:
        complete = complete or not leaves
    allb = done + leaves
    d_min = min(item[4] for item in allb)
    d_max = max(item[5] for item in allb)
    seen_lo, seen_hi = seen
    d_min, d_max = max(d_min, lo_struct), min(d_max, hi_struct)
    complete = complete or (seen_lo - float(d_min) <= tol * abs(seen_lo) and float(d_max) - seen_hi <= tol * abs(seen_hi))
    return {"d_min": d_min, "d_max": d_max, "d_min_seen": float(seen_lo), "d_max_seen": float(seen_hi),
            "boxes": count, "dims": [d + 1 for d in dims], "complete": bool(complete), "tol": tol,
            "method": "branch and bound, second-order Taylor enclosure, exact LDL^T at box centres"}


def _xmax(robot, polys):
    """Exact bounds |x_i| <= xmax_i of the prismatic variables the polynomials use."""
    _ranges(robot, _dims(robot, polys))  # refuses a prismatic joint without limits
    return [max(abs(Fraction(str(v))) for v in b.limits) if b.limits and b.kind == "prismatic" else Fraction(0)
            for b in robot.chain.bodies]


def coriolis_bound(robot):
    """Certified upper bound of k_c^2, ||C(q, qd)||_2 <= k_c ||qd||_2 for all q, qd (exact)."""
    n = robot.n
    xmax = _xmax(robot, [p for row in robot.C_poly for p in row])
    total = Fraction(0)
    for i in range(n):
        for a in range(n):
            for b in range(n):
                p = _numeric_polys(robot, [robot.C_poly[a][b]])[0].derivative(f"qd{i + 1}")
                total += _abs_bound(robot, p, xmax) ** 2
    return total


def gravity_gradient_bound(robot):
    """Certified k_g^2 with ||dg/dq||_2 <= k_g for all q (exact upper bound of k_g^2)."""
    n = robot.n
    g = _numeric_polys(robot, robot.g_poly)
    xmax = _xmax(robot, g)
    total = Fraction(0)
    for a in range(n):
        for k in range(n):
            total += _abs_bound(robot, robot.ring.diff(g[a], k), xmax) ** 2
    return total


def robot_bounds(robot, *, tol=0.02, max_boxes=3000, samples=2000, seed=0, time_budget=10.0):
    """All certified robot bounds, with the extremes seen on random samples."""
    ib = inertia_bounds(robot, tol=tol, max_boxes=max_boxes, time_budget=time_budget)
    kc = _sqrt_up(coriolis_bound(robot))
    kg = _sqrt_up(gravity_gradient_bound(robot))
    rng = np.random.default_rng(seed)
    kc_seen = kg_seen = 0.0
    R = robot.ring
    gg = [[R.diff(robot.g_poly[a], k) for k in range(robot.n)] for a in range(robot.n)]
    for _ in range(samples):
        q = rng.uniform(-math.pi, math.pi, robot.n)
        for i, b in enumerate(robot.chain.bodies):
            if b.kind == "prismatic" and b.limits:
                q[i] = rng.uniform(float(b.limits[0]), float(b.limits[1]))
        qd = rng.normal(size=robot.n)
        ev = robot.evaluate(q, qd)
        kc_seen = max(kc_seen, np.linalg.norm(ev["C"], 2) / np.linalg.norm(qd))
        pts, _, _ = robot._point(q)
        kg_seen = max(kg_seen, np.linalg.norm(robot._eval(gg, pts, None, None), 2))
    return {**{k: v for k, v in ib.items() if not k.startswith("_")}, "k_c": kc, "k_g": kg,
            "k_c_seen": float(kc_seen), "k_g_seen": float(kg_seen)}
