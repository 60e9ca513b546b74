"""The k_c "seen": the largest ||C(q, qd)||_2 / ||qd|| found on the certified domain, numbers only (not evidence).

What `dynamics --bounds` prints beside the certified k_c, from the compiled numeric model: the alternating
maximisation over qd at given configurations (:func:`coriolis_seen`), random configurations of the domain the bounds
are certified on (:func:`sample_domain`), and a local search in q from the best of them (:func:`coriolis_seen_search`).
It proves nothing and the certified bounds never use it; the certified side is :mod:`lyapkit.certify.norms`.
"""

from __future__ import annotations

import math

import numpy as np

from ..errors import ModelError
from .enclosure import exact_bound
from .normsearch import inner_floats

__all__ = ["coriolis_seen", "coriolis_seen_search", "sample_domain", "SEEN_KEEP", "SEEN_TRIES", "SEEN_ROUNDS",
           "SEEN_STEP", "SEEN_SHRINK"]


def _coriolis_values(f, n, Q, QD, rng, starts, steps):
    """Per configuration of Q, the largest ||C(q, qd)||_2 / ||qd|| found by :func:`coriolis_seen`'s alternating
    maximisation from the rows of QD and ``starts`` - 1 random directions (``f`` the numeric model)."""
    S = len(Q)
    Ci = np.stack([f.batch(Q, np.tile(np.eye(n)[i], (S, 1)))["C"] for i in range(n)], axis=1)  # S, i, k, j
    best = np.zeros(S)
    for t in range(starts):
        x = QD if t == 0 else rng.normal(size=(S, n))
        x = x / np.linalg.norm(x, axis=1, keepdims=True)
        for _ in range(steps):
            v = np.linalg.svd(np.einsum("sikj,si->skj", Ci, x))[2][:, 0, :]
            _, sv, vt = np.linalg.svd(np.einsum("sikj,sj->ski", Ci, v))
            best = np.maximum(best, sv[:, 0])
            x = vt[:, 0, :]
        best = np.maximum(best, np.linalg.svd(np.einsum("sikj,si->skj", Ci, x), compute_uv=False)[:, 0])
    return best


def coriolis_seen(robot, Q, QD, rng, starts=4, steps=30) -> float:
    """The largest ||C(q, qd)||_2 / ||qd|| found at the configurations Q, maximised over qd (seen, not proved).

    C(q, qd) v = sum_i qd_i C_i(q) v is bilinear in (qd, v), so its largest value over unit qd and v is
    approached by alternating maximisation: for a fixed qd the best v is the top right singular vector of
    C(q, qd), for a fixed v the best qd that of the matrix qd -> C(q, qd) v. Each step can only increase
    the value. It starts from the rows of QD (so it is never below ||C(q, QD)||_2 / ||QD||) and from
    ``starts`` - 1 further random directions; the C_i(q) = C(q, e_i) come from the compiled numeric model.
    """
    return float(_coriolis_values(robot.numeric(), robot.n, Q, QD, rng, starts, steps).max())


def sample_domain(robot, rng, samples):
    """``samples`` random configurations of the domain the bounds are certified on, and its per-coordinate limits
    (lo, hi; +-inf for a revolute joint of a serial chain, whose angle is sampled in [-pi, pi] and is periodic):
    a prismatic joint's coordinate (and every coordinate of a platform) uniformly within its limits (the floats
    within the exact limits, :func:`~lyapkit.certify.normsearch.inner_floats`)."""
    n = robot.n
    Q = rng.uniform(-math.pi, math.pi, (samples, n))
    lo, hi = np.full(n, -np.inf), np.full(n, np.inf)
    box = robot.chain.platform is not None  # a platform's angles are sampled in its workspace box
    for i, b in enumerate(robot.chain.bodies):
        if (b.kind == "prismatic" or box) and b.limits:
            lo[i], hi[i] = inner_floats(exact_bound(b.limits[0], above=True), exact_bound(b.limits[1]))
            Q[:, i] = rng.uniform(lo[i], hi[i], samples)
    return Q, (lo, hi)


#: the local search of :func:`coriolis_seen_search`: configurations kept, random steps per kept one and round,
#: rounds, the first step (radians, or a part of a limited coordinate's range) and its shrink per round
SEEN_KEEP, SEEN_TRIES, SEEN_ROUNDS, SEEN_STEP, SEEN_SHRINK = 8, 16, 10, 0.4, 0.65


def coriolis_seen_search(robot, rng, samples=500) -> float:
    """The largest ||C(q, qd)||_2 / ||qd|| found on the certified domain (seen, not proved; the "seen" of k_c).

    :func:`coriolis_seen`'s maximisation over qd (short: two starts of eight steps) at ``samples`` random
    configurations (:func:`sample_domain`), then a local search in q around the :data:`SEEN_KEEP` best: each round
    tries :data:`SEEN_TRIES` random steps from each (normal, of scale :data:`SEEN_STEP` shrunk by
    :data:`SEEN_SHRINK` a round; scaled by the range where a coordinate is limited, and clipped into it) and keeps a
    step where it increases the value; the kept configurations get the full maximisation (four starts of 30 steps)
    at the end. Numbers only, from the numeric model, and the same for the same ``rng``. On the UR5 it finds 2.555
    in 0.4 s, where the full maximisation at 100 random configurations found 2.37 and at 4,000 2.527 (5 s); on the
    7-joint Panda 3.278 in 3.4 s against 3.242 at 4,000 (13 s).
    """
    if not isinstance(samples, (int, np.integer)) or isinstance(samples, bool) or samples < 1:
        raise ModelError(f"samples = {samples!r}: expected a whole number of at least 1")
    f, n = robot.numeric(), robot.n
    Q, (lo, hi) = sample_domain(robot, rng, samples)
    vals = _coriolis_values(f, n, Q, rng.normal(size=Q.shape), rng, 2, 8)
    top = np.argsort(-vals, kind="stable")[:SEEN_KEEP]
    cand, cval = Q[top], vals[top]
    scale = np.where(np.isfinite(lo), hi - lo, 2 * math.pi) / (2 * math.pi)
    k = len(cand)
    for r in range(SEEN_ROUNDS):
        steps = rng.normal(scale=SEEN_STEP * SEEN_SHRINK ** r, size=(k, SEEN_TRIES, n)) * scale
        P = np.clip(cand[:, None, :] + steps, lo, hi).reshape(k * SEEN_TRIES, n)
        pv = _coriolis_values(f, n, P, rng.normal(size=P.shape), rng, 2, 8).reshape(k, SEEN_TRIES)
        best = pv.argmax(axis=1)
        up = pv[np.arange(k), best] > cval
        cand[up] = P.reshape(k, SEEN_TRIES, n)[np.arange(k), best][up]
        cval = np.maximum(cval, pv.max(axis=1))
    final = _coriolis_values(f, n, cand, rng.normal(size=cand.shape), rng, 4, 30)
    return float(max(final.max(), vals.max()))
