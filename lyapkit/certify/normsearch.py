"""The best-first norm search over boxes and its re-checkable, cached partitions.

What the k_c and k_g bounds of :mod:`lyapkit.certify.norms` search with: a box function (certified float upper
bounds of a norm per box, their centre values and split scores) is maximised by best-first branch and bound
(:func:`norm_search`) under a budget that counts boxes, so the result is the same on every machine; the final
partition is a preorder split string that :func:`check_norm_partition` re-verifies leaf by leaf, and
:func:`cached_norm_search` stores it in the disk cache (never trusted: re-verified on every read). The Perron
root bound of non-negative matrices (:func:`perron_upper`, Collatz-Wielandt) that the box functions use lives
here too.
"""

from __future__ import annotations

import math
import sys
from fractions import Fraction

import flint
import numpy as np

from ..diskcache import cache_dir, entry_key, read_entry, write_entry
from ..exact import to_fmpq
from .bounds import METHOD, TARGET_DIGITS, decode_partition, encode_partition, partition_node, split_box
from .enclosure import exact_bound, round_outward
from .polyeval import BLANKET, ETA, gamma

__all__ = ["perron_upper", "norm_search", "check_norm_partition", "norm_cache_path", "cached_norm_search",
           "within_tolerance", "centre_limits", "inner_floats", "NORM_TAG", "NORM_TOL", "RECHECK_BATCH",
           "PERRON_STEPS"]

#: its tolerance: the search stops when the largest bound is within it of the largest value at a box centre
NORM_TOL = 0.02

#: the leaf tag of a norm search's partition (every leaf is bounded by the same box function); not a letter,
#: since the splits are letters a, b, ... by dim (it was "n", the 14th dim's split)
NORM_TAG = "#"


# -- maxima of norms by entrywise box bounds and Perron roots ------------------------------------------

#: power iterations for the Perron vector of a Collatz-Wielandt bound (the bound is sound for any positive
#: vector; each iteration can only lower it)
PERRON_STEPS = 40


def perron_upper(N):
    """Certified upper bounds of Perron roots (Collatz-Wielandt).

    For non-negative float matrices: by the Collatz-Wielandt formula rho(N) <= max_r (N x)_r / x_r for every positive vector x (and rho is
    monotone in the entries of a non-negative matrix). x is the float Perron vector from a fixed number of
    power iterations, written out entry by entry (no LAPACK: the same x on every IEEE machine); the
    products N x are then bounded upwards: a sum of n non-negative products is at most its float value
    times 1 + 2 gamma_(n+1), plus an eta per product for underflow, and the quotient is rounded up.

    Parameters
    ----------
    N : ndarray
        B x n x n non-negative floats, taken as exact.

    Returns
    -------
    ndarray
        B floats, rho(N[b]) <= the b-th.

    Examples
    --------
    >>> import numpy as np
    >>> float(perron_upper(np.array([[[2.0, 1.0], [1.0, 2.0]]]))[0]) >= 3.0
    True
    """
    N = np.asarray(N, float)
    B, n, _ = N.shape

    def times(x):
        y = np.zeros((B, n))
        for j in range(n):
            y = y + N[:, :, j] * x[:, None, j]
        return y

    x = np.ones((B, n))
    with np.errstate(over="ignore", invalid="ignore"):  # an inf or NaN entry gives an inf or NaN bound: no bound
        for _ in range(PERRON_STEPS):
            y = times(x)
            top = y.max(axis=1, keepdims=True)
            x = np.where(top > 0, np.maximum(y / np.where(top > 0, top, 1.0), 1e-200), 1.0)
        y = (times(x) * (1 + 2 * gamma(n + 1)) + n * ETA) * BLANKET
        ratio = np.nextafter(np.nextafter(y / x, np.inf), np.inf)
    return ratio.max(axis=1)


def centre_limits(enc):
    """The float limits (lo, hi per dim of ``enc``, arrays) a box centre must lie within to be a configuration of
    the domain the bounds are claimed on, or None when no dim is limited: a prismatic joint's limits (rounded
    inwards), a dim the enclosure was given a box in (a platform's angles: its workspace box); a revolute joint
    of a serial chain is free (every angle is a configuration). The root box only contains the domain (its
    half-widths are dyadic, :meth:`~lyapkit.certify.enclosure.InertiaEnclosure.root`), so a small box at its
    edge can have its centre beyond a limit: its centre value is then no value of the domain."""
    robot = getattr(enc, "robot", None)
    kinds, chain = getattr(robot, "kinds", None), getattr(robot, "chain", None)
    if kinds is None or chain is None:
        return None
    box = getattr(enc, "box", None) or {}
    lo, hi = np.full(len(enc.dims), -np.inf), np.full(len(enc.dims), np.inf)
    for a, k in enumerate(enc.dims):
        if k in box:
            a_lo, a_hi = box[k]
        elif kinds[k] == "prismatic" and chain.bodies[k].limits is not None:
            lims = chain.bodies[k].limits
            a_lo, a_hi = exact_bound(lims[0], above=True), exact_bound(lims[1])
        else:
            continue
        lo[a], hi[a] = inner_floats(a_lo, a_hi)
    return None if np.all(np.isinf(lo) & np.isinf(hi)) else (lo, hi)


def inner_floats(lo, hi):
    """The floats nearest to the exact rationals ``lo`` <= ``hi`` within [lo, hi] (a float limit rounded to nearest
    can lie just outside: float(-1/20) < -1/20)."""
    a, b = float(lo), float(hi)
    if Fraction(a) < lo:
        a = float(np.nextafter(a, np.inf))
    if Fraction(b) > hi:
        b = float(np.nextafter(b, -np.inf))
    return a, b


def _inside(C, limits):
    """Which centres (rows of C) lie within ``limits`` (:func:`centre_limits`; all where None)."""
    if limits is None:
        return np.ones(len(C), bool)
    return np.all((C >= limits[0]) & (C <= limits[1]), axis=1)


def _maximise(root, box_bound, budget, tol, batch=64, progress=None, limits=None):
    """Best-first branch and bound of a certified upper bound over boxes.

    ``box_bound(C, H)`` gives per box a certified upper bound of the quantity over the box, its float value
    at the centre (a guide) and split scores per dim. The ``batch`` boxes of largest bound above
    (1 + tol) times the largest centre value are split (each in its dim of largest score) until none is
    left or the next round would pass ``budget`` boxes (``progress``, optional, is told each round's boxes). Returns (the largest bound over the leaves, the
    largest centre value, boxes used, the leaves (centres, half-widths, bounds), the partition: its preorder
    split string, leaves tagged :data:`NORM_TAG`; the largest centre value among the boxes whose centre lies
    within ``limits`` (:func:`centre_limits`; 0.0 where none does) and the preorder position in the partition of
    the first box of that value, a split or a leaf, or None).
    """
    C, H = root
    C, H = C[None].copy(), H[None].copy()
    ids, splits, nxt = np.array([1]), {}, 2  # node ids of the leaves; node id -> (dim, left id, right id)

    def evaluate(C, H):  # a bound that is not a number is no bound (inf)
        ub, e, sc = box_bound(C, H)
        return np.where(np.isnan(ub), np.inf, ub), np.nan_to_num(e, nan=0.0), np.nan_to_num(sc, nan=0.0)

    def result():
        for nid in ids:
            splits[int(nid)] = NORM_TAG
        order, stack = [], [1]  # the node ids in the partition's preorder (as encode_partition writes them)
        while stack:
            nid = stack.pop()
            order.append(nid)
            if not isinstance(splits[nid], str):
                stack += [splits[nid][2], splits[nid][1]]
        node = None if seen_id is None else order.index(seen_id)
        return float(UB.max()), best, used, (C, H, UB), encode_partition(splits, 1), seen, node

    UB, est, SC = evaluate(C, H)
    best, used = float(est.max()), 1
    # the largest centre value of the domain (what is reported seen), beside the largest of all (the target)
    seen, seen_id = (best, 1) if _inside(C, limits)[0] else (0.0, None)
    stuck = np.zeros(1, bool)  # boxes the floats cannot split exactly
    while True:
        thr = best * (1 + tol)
        order = np.argsort(-UB, kind="stable")
        top = order[:batch]
        top = top[(UB[top] > thr) & ~stuck[top]]
        if not len(top) or used + 2 * len(top) > budget:
            return result()
        kc, kh, kid, keep = [], [], [], np.ones(len(UB), bool)
        for t in top:
            pos = int(np.argmax(SC[t]))
            halves = split_box(C[t], H[t], pos) if C.shape[1] else None
            if halves is None:
                stuck[t] = True
                continue
            keep[t] = False
            splits[int(ids[t])] = (pos, nxt, nxt + 1)
            for c2, h2 in halves:
                kc.append(c2)
                kh.append(h2)
                kid.append(nxt)
                nxt += 1
        if not kc:
            continue
        kc, kh = np.array(kc), np.array(kh)
        ub, e, sc = evaluate(kc, kh)
        used += len(kc)
        if progress is not None:
            progress(len(kc))
        best = max(best, float(e.max()))
        ein = np.where(_inside(kc, limits), e, -np.inf)
        j = int(np.argmax(ein))  # the first box of the largest centre value in the domain (the first in the round)
        if np.isfinite(ein[j]) and (seen_id is None or float(ein[j]) > seen):
            seen, seen_id = float(ein[j]), kid[j]
        C, H = np.concatenate([C[keep], kc]), np.concatenate([H[keep], kh])
        UB, SC = np.concatenate([UB[keep], ub]), np.concatenate([SC[keep], sc])
        ids = np.concatenate([ids[keep], np.array(kid)])
        stuck = np.concatenate([stuck[keep], np.zeros(len(kc), bool)])


def norm_search(enc, box_bound, budget, tol, progress=None):
    """Certified maximum of a norm over an enclosure's box.

    The best-first branch and bound :func:`_maximise`, its result rounded up to an exact rational.

    Parameters
    ----------
    enc : InertiaEnclosure
        Its box (and the enclosures ``box_bound`` uses).
    box_bound : callable
        (centres, half-widths) -> (certified float upper bounds over the boxes, float values at the centres,
        split scores); :func:`coriolis_boxes` or :func:`gravity_boxes`.
    budget : int
        The most boxes evaluated (a count of work: the same result on every machine).
    tol : float
        The search stops when the largest bound is within ``tol`` of the largest centre value.
    progress : callable, optional
        Told the boxes evaluated, round by round (a progress bar; it changes nothing).

    Returns
    -------
    dict
        ``bound`` (fmpq, >= the norm everywhere on the box, six significant digits rounded up; None when
        some box got no finite bound), ``seen`` (the largest value at a box centre within the domain,
        :func:`centre_limits`, float), ``seen_node`` (the preorder position in the partition of the box it is the
        centre value of, None where no centre was in the domain), ``boxes``, ``leaves``, ``complete``
        (:func:`within_tolerance` of ``bound`` and ``seen``: what a re-check of the stored partition says too).
    """
    ub, best, used, leaves, partition, seen, node = _maximise(enc.root(), box_bound, budget, tol, progress=progress,
                                                              limits=centre_limits(enc))
    out = {"seen": seen, "seen_node": node, "boxes": used, "leaves": len(leaves[0]), "partition": partition}
    if not math.isfinite(ub) or ub > 1e300:
        return {**out, "bound": None, "complete": False}
    bound = round_outward(flint.fmpq(*float(ub).as_integer_ratio()), up=True, digits=TARGET_DIGITS)
    if float(bound) < best * (1 - 1e-9):
        raise ArithmeticError(f"{enc.robot.name}: certified norm bound {float(bound)} is below the value {best} "
                              "at a box centre: this is a bug in lyapkit, please report it")
    return {**out, "bound": bound, "complete": within_tolerance(bound, seen, tol)}


def within_tolerance(bound, seen, tol):
    """Whether the exact ``bound`` is at most (1 + ``tol``) times the float ``seen`` (a search's "complete": its
    bound is within the tolerance of a value at an evaluated point). A search and a re-check of its stored
    partition say the same, since both judge the stored bound against the same box's centre value."""
    return bool(bound <= to_fmpq(seen) * (1 + to_fmpq(tol)))


#: boxes per call of a box function when a stored partition is re-verified
RECHECK_BATCH = 128


def check_norm_partition(enc, box_bound, bound, partition, tol=NORM_TOL, progress=None, max_leaves=None,
                         seen_node=None):
    """Re-verify a stored norm bound on every leaf of its partition (no search).

    Parameters
    ----------
    enc : InertiaEnclosure
        The enclosure whose root box the partition splits.
    box_bound : callable
        The search's box function (:func:`coriolis_boxes`, :func:`gravity_boxes`), applied to every leaf; it
        takes a keyword ``enough`` (a box whose first bound is at most it may skip the rest).
    bound : str or fmpq
        The stored bound.
    partition : str
        The preorder split string (:func:`_maximise`, leaves tagged :data:`NORM_TAG`).
    max_leaves : int, optional
        A partition of more leaves is refused before any is evaluated (the search's budget: it cannot leave
        more, so a re-check never costs more than the search it replaces).
    seen_node : int, optional
        The preorder position in ``partition`` of the box whose centre value the search saw largest
        (:func:`norm_search`): that box is evaluated too, so the record's ``seen`` and ``complete`` are the
        search's. Any node is a box of the root box, so a wrong position can change only how far the bound is
        said to be from a value seen, never the bound; one that is not a position, or a box whose centre lies
        outside the domain (:func:`centre_limits`: beyond a prismatic joint's limit, in the root box's margin), is
        refused. Only centres within the domain count as seen, the leaves' too.

    Returns
    -------
    (dict or None, str)
        The :func:`norm_search` record (``bound`` the stored one, ``seen`` the largest centre value of the leaves,
        and of the box at ``seen_node``, ``boxes`` = ``leaves`` their count, ``complete`` whether the stored bound is
        within ``tol`` of it, :func:`within_tolerance`)
        when every leaf's certified bound is at most the stored bound; else None and why not.

    Notes
    -----
    The box function is called with ``enough`` (just below the stored bound): a leaf its first, cheaper bound
    already proves gets no second one (on the Panda, the vertex bounds of k_c and k_g were most of a
    re-check's time, and no leaf needs them).
    """
    if not isinstance(bound, (str, flint.fmpq)):
        return None, "the stored bound is not written as an exact number"
    try:
        bound = to_fmpq(bound, error=ValueError)
    except ValueError:
        return None, "the stored bound is not an exact number"
    if max_leaves is not None and isinstance(partition, str) and partition.count(NORM_TAG) > max_leaves:
        return None, f"the stored partition has more leaves than a search of {max_leaves} boxes can leave"
    if not 0 <= bound <= 10 ** 300:
        return None, "the stored bound is not a number between 0 and 1e300"
    got, why = decode_partition(enc, partition, tags=NORM_TAG)
    if got is None:
        return None, why
    C, H, _ = got
    top, best = -math.inf, 0.0
    limits = centre_limits(enc)
    if seen_node is not None:
        node = partition_node(enc, partition, seen_node, tags=NORM_TAG)
        if node is None:
            return None, "the stored position of the largest value seen is not a box of the partition"
        if not _inside(node[0][None], limits)[0]:
            return None, "the stored box of the largest value seen has its centre outside the joint limits"
        best = max(best, float(np.nan_to_num(box_bound(node[0][None], node[1][None])[1], nan=0.0).max()))
    enough = float(np.nextafter(float(bound), -np.inf))  # a leaf whose first bound is below it is proved
    for a in range(0, len(C), RECHECK_BATCH):
        ub, e, _ = box_bound(C[a:a + RECHECK_BATCH], H[a:a + RECHECK_BATCH], enough=enough)
        if not np.all(np.isfinite(ub)):
            return None, f"a leaf of the stored partition (box {a + int(np.argmin(np.isfinite(ub))) + 1}) has no bound"
        e = np.where(_inside(C[a:a + RECHECK_BATCH], limits), np.nan_to_num(e, nan=0.0), 0.0)
        top, best = max(top, float(ub.max())), max(best, float(e.max()))
        if progress is not None:
            progress(len(ub))
    if flint.fmpq(*top.as_integer_ratio()) > bound:
        return None, f"a leaf of the stored partition proves only {top:.9g}, above the stored bound {float(bound):.9g}"
    return {"bound": bound, "seen": best, "seen_node": seen_node, "boxes": len(C), "leaves": len(C),
            "complete": within_tolerance(bound, best, tol), "partition": partition}, "every leaf re-verified"


def norm_cache_path(enc, kind, budget, tol):
    """The disk-cache file of a norm search (:func:`cached_norm_search`): its name is the hash of the canonical
    model, ``kind``, the enclosure's name and box, the method and the partition's leaf tag, the budget, the
    tolerance and the lyapkit version."""
    from .. import __version__
    from .subject import canonical_model

    box = repr(sorted((k, str(lo), str(hi)) for k, (lo, hi) in enc.box.items()))
    key = entry_key(canonical_model(enc.robot), "norm", kind, enc.name, box, METHOD, NORM_TAG, budget, tol,
                    __version__)
    return cache_dir() / f"norm-{kind}-{key}.json"


def cached_norm_search(enc, kind, box_bound, budget, tol, progress=None):
    """:func:`norm_search` through the disk cache.

    The entry is the file of :func:`norm_cache_path` (``kind``: ``"k_c"``, ``"k_g"``). It is never trusted: its
    partition is re-verified leaf by leaf (:func:`check_norm_partition`, at most ``budget`` leaves), which costs the
    leaves' box bounds, about half the search's boxes and none of its rounds; one that does not re-verify is
    recomputed with a warning on stderr. The record gets ``cached`` (True, False).
    """
    path = norm_cache_path(enc, kind, budget, tol)
    data = read_entry(path)
    if data is not None:
        got, why = check_norm_partition(enc, box_bound, data.get("bound"), data.get("partition"), tol, progress,
                                        max_leaves=budget, seen_node=data.get("seen_node"))
        if got is not None:
            return {**got, "cached": True}
        print(f"lyapkit: warning: cached {kind} bound {path} refused: {why}; recomputing", file=sys.stderr)
    out = norm_search(enc, box_bound, budget, tol, progress)
    if out["bound"] is not None:
        write_entry(path, {"bound": str(out["bound"]), "partition": out["partition"], "seen_node": out["seen_node"]})
    return {**out, "cached": False}
