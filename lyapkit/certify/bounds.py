"""Certified bounds over the configuration box: d_min I <= D(q) <= d_max I, k_c, k_g.

* **Inertia bounds** by branch and bound over the *configuration box*: the
  whole circle for each revolute joint, the joint limits for each prismatic
  one (the bounds say nothing outside them, and every claim that uses them
  says so). A target is chosen just inside the extreme eigenvalue seen at
  random configurations (refined by a local search), and the search proves
  D(q) - d_min I > 0 (and d_max I - D(q) > 0) box by box with
  :meth:`~lyapkit.certify.enclosure.InertiaEnclosure.test`: a second-order
  Taylor enclosure evaluated in floats with rigorous error bounds, decided by
  certified float Cholesky factorisations, and for revolute joints the vertex
  matrices at the arcs' rational Bezier control points, which need no remainder
  (see :mod:`lyapkit.certify.enclosure`, :mod:`lyapkit.certify.bezier`).
  A box that fails is split in the joint whose width costs the test most.
* The **budget counts boxes** (a count of work, so the same robot gives the
  same bounds on every machine). When it runs out, the bound falls back to a
  weaker value proved on the same partition, or to the structural bound (the
  smallest rotor inertia below, the trace above); the result says whether the
  tolerance was met.
* Its result carries the **two partitions** (``lower|upper``) as preorder
  strings of splits (a letter per split, the dim) and leaves, each leaf written
  as the tag of the test that proved it (``.`` the Taylor enclosure, ``+`` the
  vertex test, ``*`` the control points); :func:`check_inertia_partition`
  re-verifies every leaf by exactly that test, with no search: a leaf whose tag
  names a test that does not prove it fails the recheck, and since every test
  is sound on its own a recheck that passes is a proof whatever the tags say.
  The bounds are exact rationals with six significant digits, and the float
  tests use them rounded inwards, so what is claimed is what was proved.
* The **kinetic floor and ceiling** (:mod:`lyapkit.certify.kinetic`): for a revolute chain whose bodies
  have full spatial inertias, d_min I <= D(q) <= d_max I on the whole torus from the structure of the kinetic
  energy, each one small exact certificate instead of a partition (stored as the partition ``K...`` or
  ``C...``); prismatic joints at the tips (a gripper's fingers) are split off by Young's inequality, and the
  bounds then hold within the prismatic limits' extent (an enclosure box beyond it does not use them). They are the structural bounds when they beat the rotor and trace bounds: targets no better than
  them are not searched (on the UR5 and the Panda both are within 0.5 % of the extremes seen, so nothing is).
* **Coriolis and gravity-gradient bounds** k_c, k_g on the same box: :mod:`lyapkit.certify.norms`.
"""

from __future__ import annotations

import math

import flint
import numpy as np

from ..errors import ModelError
from ..exact import to_fmpq
from .enclosure import (TAGS, InertiaEnclosure, box_text, configuration_box, enclosure, round_outward)
from .kinetic import (CEILING_TAG, FLOOR_TAG, check_kinetic_ceiling, check_kinetic_floor, kinetic_ceiling,
                      kinetic_floor)

__all__ = ["InertiaEnclosure", "enclosure", "inertia_bounds", "check_inertia_partition", "check_spectrum_partition",
           "spectrum_bounds", "prove_lower", "half_proof", "reverify_bounds", "configuration_box", "box_text",
           "default_max_boxes", "leaf_count", "proof_text", "encode_partition", "decode_partition", "partition_node", "one_bound", "split_box", "BOX_WORK", "MAX_BOXES", "METHOD", "TARGET_DIGITS"]

#: name and version of the branch and bound (part of every cache key and certificate)
METHOD = ("bb7: the kinetic floor and ceiling (exact certificates: on the whole torus for revolute joints, with "
          "prismatic tips split off by Young's inequality over their limits' extent); float Taylor enclosure "
          "with rigorous error bounds, ball-arithmetic trig values, Fourier second-derivative bounds; scaled, "
          "interval and preconditioned vertex Cholesky tests; for revolute joints the rational Bezier control-point vertex test; one partition per bound, each leaf tagged with the test "
          "that proved it (the recheck runs that test alone)")
#: work budget of one search: boxes x polynomial terms evaluated per box
BOX_WORK = 500_000_000
#: most boxes a search may use (both bounds together), and a stored partition may have
MAX_BOXES = 400_000
#: boxes tested together
BATCH = 4096
#: the first target of a bound, in tolerances inside the extreme seen (then tol / 2, tol / 20); D's own bounds
#: start closer (INERTIA_FIRST): the control-point test makes 5 % as cheap as 10 % there (measured on the UR5),
#: while for dg/dq a dearer first attempt would leave no room for the tol / 2 one
FIRST = 5
INERTIA_FIRST = 2.5
#: the kinetic floor and ceiling are tried for D(q) depending on at least this many joints: with one or two the
#: box search takes a fraction of a second (planar2: 4 boxes), less than importing cvxpy and solving (0.7 s)
KINETIC_DIMS = 3
#: significant digits of the targets (so float noise in the sampling never changes a certificate)
TARGET_DIGITS = 6


#: for D(q) over revolute joints, the budget is at least this many boxes per leaf of the coarsest partition the
#: control-point test can prove anything on (every dim halved twice: its weights need arcs below a half circle),
#: 4^d leaves: the Panda's six dims need 4,096 of them before one box can be proved
CONTROL_FLOOR = 8


def default_max_boxes(enc) -> int:
    """The box budget of a robot (both bounds): BOX_WORK / (terms per box), for D(q) over revolute joints at
    least CONTROL_FLOOR 4^d, between 200 and 150000."""
    base = BOX_WORK // max(1, enc.cost)
    if enc.inertia and enc.robot.chain.platform is None and enc.arcs() is not None:
        base = max(base, CONTROL_FLOOR * 4 ** len(enc.dims))
    return int(max(200, min(150_000, base)))


def _float_bound(d, upper):
    """The float the tests use for an exact bound d: >= d for a lower bound, <= d for an upper one."""
    f = float(d)
    return math.nextafter(math.nextafter(f, -math.inf), -math.inf) if upper else \
        math.nextafter(math.nextafter(f, math.inf), math.inf)


def split_box(c, h, pos):
    """The two children of the box (c, h) split in dim ``pos``: exactly [c - h, c] and [c, c + h] (every
    centre and half-width is dyadic, see InertiaEnclosure.root), or None when the floats cannot hold the
    children exactly (then the box is not split)."""
    a, half = float(c[pos]), float(h[pos]) / 2
    if half == 0 or half * 2 != float(h[pos]):  # halving is exact except below the normal range
        return None
    out = []
    for sgn in (-1, 1):
        b = sgn * half
        s_ = a + b
        bb = s_ - a  # Knuth's TwoSum: (a - (s_ - bb)) + (b - bb) is the exact rounding error of a + b
        if (a - (s_ - bb)) + (b - bb) != 0:
            return None
        c2, h2 = c.copy(), h.copy()
        c2[pos], h2[pos] = s_, half
        out.append((c2, h2))
    return out


def _test(enc, C, H, d, upper, scores=True, only=None):
    """enc.test over batches of boxes: (ok, scores, centre spectrum extremes, tags)."""
    outs = [enc.test(C[a:a + BATCH], H[a:a + BATCH], d, upper, scores=scores, only=only)
            for a in range(0, len(C), BATCH)]
    return tuple(None if outs[0][k] is None else np.concatenate([o[k] for o in outs]) for k in range(5))


def half_proof(half: str) -> str:
    """What proves one half (``lower`` or ``upper``) of a stored partition, in words: the kinetic floor or
    ceiling, its boxes, or (an empty half) the structural bound."""
    if half.startswith(FLOOR_TAG):
        return "the kinetic floor"
    if half.startswith(CEILING_TAG):
        return "the kinetic ceiling"
    if not half:
        return "the structural bound"
    leaves = leaf_count(half)
    return f"{leaves} box{'' if leaves == 1 else 'es'}"


def proof_text(partition: str) -> str:
    """What proves stored bounds, in words: boxes, the kinetic floor or ceiling, structure."""
    parts = str(partition).split("|")
    kinds = [w if w.startswith("the kinetic") else None for w in map(half_proof, parts)]
    leaves = sum(leaf_count(p) for p, k in zip(parts, kinds) if k is None)
    words = [k for k in kinds if k]
    if leaves or not words:
        words.append(f"{leaves} box{'' if leaves == 1 else 'es'}")
    return " and ".join(words)


def leaf_count(partition: str) -> int:
    """The leaves of a stored partition (or of its two halves ``lower|upper``): its test tags."""
    return sum(partition.count(t) for t in TAGS)


def _search(enc, d, upper, budget, progress, seen):
    """Branch and bound for D(q) > d I (``upper``: D(q) < d I): breadth first, every failing box split in
    the dim of largest score. Returns (splits, leaves, unresolved boxes, boxes used, infeasible); ``splits``
    holds the leaves' tags too (node id -> tag)."""
    c0, h0 = enc.root()
    frontier = [(1, c0, h0)]
    nxt, splits, leaves, used, stuck = 2, {}, [], 0, []
    df = _float_bound(d, upper)
    while frontier:
        if used + len(frontier) > budget or (not leaves and used >= budget // 4 and used > 0):
            return splits, leaves, frontier + stuck, used, None  # out of budget, or a quarter of it proved nothing
        C = np.array([f[1] for f in frontier])
        H = np.array([f[2] for f in frontier])
        ok, score, lo, hi, how = _test(enc, C, H, df, upper)
        used += len(frontier)
        seen[0], seen[1] = min(seen[0], float(lo.min())), max(seen[1], float(hi.max()))
        if progress is not None:
            progress(len(frontier))
        if (hi.max() >= df) if upper else (lo.min() <= df):
            return splits, leaves, frontier + stuck, used, float(hi.max() if upper else lo.min())
        new = []
        for (nid, c, h), good, sc, tag in zip(frontier, ok, score, how):
            if good:
                leaves.append((nid, c, h))
                splits[nid] = str(tag)
                continue
            if not len(sc):  # a constant matrix (it depends on no joint): nothing to split, it stays open
                stuck.append((nid, c, h))
                continue
            pos = int(np.argmax(sc))
            halves = split_box(c, h, pos)
            if halves is None:  # the floats cannot split it exactly: it stays open
                stuck.append((nid, c, h))
                continue
            kids = []
            for c2, h2 in halves:
                kids.append((nxt, c2, h2))
                nxt += 1
            splits[nid] = (pos, kids[0][0], kids[1][0])
            new += kids
        frontier = new
    return splits, leaves, stuck, used, None


def prove_lower(enc, d, budget, progress=None):
    """The partition (``lower|``, the upper side left to the structural bound) proving that the matrix of
    ``enc`` is > d I on its box, and the boxes used; None for the partition when a box centre is at or below
    d or the budget of boxes ran out. :func:`check_spectrum_partition` re-verifies it with d_min = d and
    d_max = ``enc.hi_struct``."""
    seen = [math.inf, -math.inf]
    splits, _, open_, used, beyond = _search(enc, flint.fmpq(d), False, budget, progress, seen)
    return (None if open_ or beyond is not None else encode_partition(splits, 1) + "|"), used


def _target(x, upper, tol):
    v = x + tol * abs(x) if upper else x - tol * abs(x)
    return round_outward(flint.fmpq(*float(v).as_integer_ratio()), up=upper, digits=TARGET_DIGITS)


def _all_pass(enc, C, H, d, upper, limit):
    """(every box proves the bound, boxes tested, their tags): stops at the first batch with a failure, and
    fails when testing every box would take more than ``limit`` boxes."""
    used, tags = 0, []
    if len(C) > limit:
        return False, 0, None
    for a in range(0, len(C), BATCH):
        ok, _, _, _, how = enc.test(C[a:a + BATCH], H[a:a + BATCH], d, upper, scores=False)
        used += len(ok)
        if not ok.all():
            return False, used, None
        tags += [str(t) for t in how]
    return True, used, tags


def one_bound(enc, extreme, upper, tol, budget, progress, seen, first=FIRST, struct=None):
    """(certified exact bound, partition string, boxes used, complete) for one side.

    Targets ever closer to the extreme seen: ``first tol`` (with up to three quarters of the budget), then
    ``tol / 2`` with the rest and ``tol / 20`` with an eighth more, each tried only while 30 times what
    the previous one took fits in what it would get; the tightest bound proved is kept, and ``complete``
    says whether it is within ``tol``. An attempt in which not one box is proved after a quarter of its budget is abandoned. If
    not even the loose target is proved, its boxes are tested at weaker bounds (the weakest first: the
    bound is monotone in d, so a failure there ends it), else the structural bound holds: ``struct``, a pair
    (bound, its partition text), default the enclosure's (with the text ""). A target no better than it is not
    searched, and when it already meets ``tol / 2`` the last refinement is not tried.
    """
    struct, struct_text = struct or (enc.hi_struct if upper else enc.lo_struct, "")

    def weaker(a, b):  # a is no better than b
        return a >= b if upper else a <= b

    used_total, best, level, last = 0, None, -1, None
    for attempt, (t, share) in enumerate(((first * tol, 3 * budget // 4), (tol / 2, budget), (tol / 20, budget // 8))):
        if attempt == 2:
            if best is not None and best[1] == struct_text:
                break  # the structural bound is within tol / 2: a search for tol / 20 is not worth its boxes
            share = used_total + share  # the last refinement gets an eighth of the budget on top
        target = _target(extreme, upper, t)
        if weaker(target, struct):  # the structural bound is as good as this target
            best, level = (struct, struct_text), attempt
            continue
        beyond = None
        for _ in range(4):  # a centre beyond the target (the sampling missed the extreme): retarget
            splits, leaves, open_, used, beyond = _search(enc, target, upper, share - used_total, progress, seen)
            used_total += used
            this = used
            if beyond is None:
                break
            target = _target(beyond, upper, t)
        if beyond is not None:
            break
        if not open_:
            best, level = (target, encode_partition(splits, 1)), attempt
            if 30 * this > (budget - used_total if attempt == 0 else budget // 8):
                break  # ten times tighter costs far more boxes than this attempt took: not affordable
            continue
        if attempt == 0 and leaves:
            last = (target, splits, leaves + open_)
        break  # not proved within the budget: a tighter target will not be
    if best is not None:
        return best[0], best[1], used_total, level >= 1
    if last is None:
        return struct, struct_text, used_total, False
    target, splits, boxes = last
    C = np.array([bx[1] for bx in boxes])
    H = np.array([bx[2] for bx in boxes])
    cands = []
    for f in ((1.25, 1.5, 2, 4, 10) if upper else (0.75, 0.5, 0.25, 0.1, 0.01)):
        cand = round_outward(target * flint.fmpq(*float(f).as_integer_ratio()), up=upper, digits=TARGET_DIGITS)
        if weaker(cand, struct):
            break
        cands.append(cand)
    lo_i, hi_i, found = 0, len(cands) - 1, None  # binary search for the strongest candidate that passes
    if cands:
        ok, used, tags = _all_pass(enc, C, H, _float_bound(cands[-1], upper), upper, budget - used_total)
        used_total += used
        if ok:
            found, hi_i, best_tags = len(cands) - 1, len(cands) - 2, tags
            while lo_i <= hi_i:
                mid = (lo_i + hi_i) // 2
                ok, used, tags = _all_pass(enc, C, H, _float_bound(cands[mid], upper), upper, budget - used_total)
                used_total += used
                if ok:
                    found, hi_i, best_tags = mid, mid - 1, tags
                else:
                    lo_i = mid + 1
    if found is None:
        return struct, struct_text, used_total, False
    for bx, tag in zip(boxes, best_tags):  # the leaves' tags: the tests that proved the bound returned
        splits[bx[0]] = tag
    return cands[found], encode_partition(splits, 1), used_total, False


def inertia_bounds(robot, *, tol=0.02, max_boxes=None, samples=4000, progress=None, upper_if_unproved=False):
    """Certified d_min, d_max with d_min I <= D(q) <= d_max I on the configuration box.

    Parameters
    ----------
    robot : Manipulator
    tol : float
        The tolerance: targets 2.5 tol, tol / 2 and tol / 20 inside the extremes seen (rounded outwards to
        six digits) are proved box by box while the budget allows (see :func:`one_bound`).
    max_boxes : int, optional
        Budget of boxes of both bounds together (default :func:`default_max_boxes`, a fixed amount of
        work); the lower bound may use half, the upper bound the rest.
        When it runs out the bound falls back to a weaker value proved on the same partition, or to the
        structural bound (min of the rotor inertias; the trace bound).
    samples : int
        Random configurations whose spectra (refined by local search) set the targets (not evidence).
    progress : callable, optional
        Called with the number of boxes evaluated.

    When d_min is not proved positive the d_max search is skipped (no claim that uses the bounds can hold
    then) and d_max is the structural bound, unless ``upper_if_unproved``.

    Returns
    -------
    dict with ``d_min``, ``d_max`` (exact ``fmpq``, certified), ``partition`` (the two preorder split
    strings ``lower|upper`` that :func:`check_inertia_partition` re-verifies; an empty one means the
    structural bound), ``d_min_seen``, ``d_max_seen`` (floats, extremes at evaluated points), ``boxes``,
    ``leaves``, ``dims``, ``complete`` (both targets proved within the budget; the bounds are sound
    either way, only looser when incomplete).
    """
    return spectrum_bounds(enclosure(robot), tol=tol, max_boxes=max_boxes, samples=samples, progress=progress,
                           first=INERTIA_FIRST, upper_if_unproved=upper_if_unproved)


def spectrum_bounds(enc, *, tol=0.02, max_boxes=None, samples=4000, progress=None, first=FIRST,
                    upper_if_unproved=False):
    """:func:`inertia_bounds` for the symmetric matrix of any :class:`InertiaEnclosure` (``first``: the first
    target, in tolerances inside the extreme seen; see :func:`one_bound`; the d_max search is skipped when the
    matrix is D(q) and d_min is not proved positive, unless ``upper_if_unproved``)."""
    robot = enc.robot
    budget = default_max_boxes(enc) if max_boxes is None else int(max_boxes)
    if not 1 <= budget <= MAX_BOXES:
        raise ModelError(f"max_boxes = {budget}: expected 1 to {MAX_BOXES}")
    lo_seen, hi_seen = enc.seen(samples)
    seen = [lo_seen, hi_seen]
    floor = ceiling = None
    if enc.inertia and len(enc.dims) >= KINETIC_DIMS and enc.within_limits():  # the kinetic floor and ceiling, where they beat the rotor and
        # trace bounds (below KINETIC_DIMS joints the box search is cheaper than importing the solver)
        d, text = kinetic_floor(robot)
        if d is not None and d > enc.lo_struct:
            floor = (d, text)
        d, text = kinetic_ceiling(robot)
        if d is not None and d < enc.hi_struct:
            ceiling = (d, text)
    d_min, p_lo, used_lo, done_lo = one_bound(enc, lo_seen, False, tol, budget // 2, progress, seen, first, floor)
    if ceiling is not None:
        d_max, p_hi, used_hi, done_hi = one_bound(enc, hi_seen, True, tol, budget - used_lo, progress, seen, first,
                                                  ceiling)
    elif enc.inertia and d_min <= 0 and not upper_if_unproved:
        # D(q) not proved positive definite: nothing that needs the bounds can hold, so the d_max search would be
        # work for a number only displayed (the Panda: 6,630 leaves of 15,625 vertex matrices); the trace bound
        d_max, p_hi, used_hi, done_hi = enc.hi_struct, "", 0, False
    else:
        d_max, p_hi, used_hi, done_hi = one_bound(enc, hi_seen, True, tol, budget - used_lo, progress, seen, first)
    seen_lo, seen_hi = seen
    noise = 1e-9 * max(abs(seen_lo), abs(seen_hi))
    if float(d_min) > seen_lo + noise or float(d_max) < seen_hi - noise:
        raise ArithmeticError(f"{robot.name}: certified {enc.name} bounds [{float(d_min)}, {float(d_max)}] contradict "
                              f"the spectrum seen [{seen_lo}, {seen_hi}]: this is a bug in lyapkit, please report it")
    partition = p_lo + "|" + p_hi
    return {"d_min": d_min, "d_max": d_max, "d_min_seen": float(seen_lo), "d_max_seen": float(seen_hi),
            "boxes": used_lo + used_hi, "leaves": leaf_count(partition), "max_boxes": budget,
            "dims": [d + 1 for d in enc.dims], "complete": bool(done_lo and done_hi), "tol": tol,
            "method": METHOD, "domain": enc.domain(), "partition": partition}


def encode_partition(splits, root):
    """Preorder string of the partition: a letter per split (the dim position), per leaf the tag of the test
    that proved it (``splits[leaf]``, one of :data:`~lyapkit.certify.enclosure.TAGS`, or the norm searches' tag).
    ``splits``: node id -> (dim position, left id, right id) or a leaf's tag."""
    out, stack = [], [root]
    while stack:
        nid = stack.pop()
        node = splits[nid]
        if isinstance(node, str):
            out.append(node)
        else:
            pos, left, right = node
            out.append(chr(97 + pos))
            stack += [right, left]
    return "".join(out)


def decode_partition(enc, tree, tags=TAGS):
    """The leaves (centres, half-widths, tags) of a preorder split string of :attr:`enc.root`'s box, or an error
    message; ``tags``: the leaf tags it may hold."""
    dims = enc.dims
    if not isinstance(tree, str):
        return None, "the stored partition is not a string"
    letters = set(tags + "".join(chr(97 + a) for a in range(len(dims))))
    if set(tree) - letters:
        return None, ("the stored partition is not a string of splits over the joints the matrix depends on and of "
                      f"leaf tags ({' '.join(tags)})")
    leaves = sum(tree.count(t) for t in tags)
    if leaves > MAX_BOXES:
        return None, f"the stored partition has more than {MAX_BOXES} leaves"
    if len(tree) != 2 * leaves - 1:  # a binary tree has one leaf more than splits
        return None, "the stored partition is not a tree of splits (leaves and splits do not match)"
    if not dims and len(tree) != 1:
        return None, "D(q) is constant: a partition must be a single box"
    stack = [enc.root()]
    C, H, T = [], [], []
    for pos, ch in enumerate(tree):
        if not stack:
            return None, f"the stored partition has extra entries after position {pos}"
        c, h = stack.pop()
        if ch in tags:
            C.append(c)
            H.append(h)
            T.append(ch)
            continue
        kids = split_box(c, h, ord(ch) - 97)
        if kids is None:
            return None, f"the stored partition splits a box the floats cannot split exactly (position {pos})"
        stack += [kids[1], kids[0]]
    if stack:
        return None, "the stored partition does not cover the configuration box (it ends early)"
    return (np.array(C).reshape(len(C), len(dims)), np.array(H).reshape(len(H), len(dims)), np.array(T)), None


def partition_node(enc, tree, index, tags=TAGS):
    """The box (centre, half-widths) of the node at preorder position ``index`` (a split or a leaf) of a split
    string that :func:`decode_partition` accepted with the same ``tags``, or None when ``index`` is not a
    position of it. Any box it returns is one of the root box's halvings (within it); a string that is not a
    partition up to ``index`` (not a string, a letter that is no split over the dims, entries after its last
    leaf, a box the floats cannot split) gives None, never an exception."""
    if not isinstance(tree, str) or not isinstance(index, int) or isinstance(index, bool) or not 0 <= index < len(tree):
        return None
    splits = {chr(97 + a): a for a in range(len(enc.dims))}
    stack = [enc.root()]
    for pos, ch in enumerate(tree):
        if not stack or (ch not in tags and ch not in splits):
            return None
        c, h = stack.pop()
        if pos == index:
            return c, h
        if ch not in tags:
            kids = split_box(c, h, splits[ch])
            if kids is None:
                return None
            stack += [kids[1], kids[0]]
    return None


def check_inertia_partition(robot, d_min, d_max, partition, *, progress=None, stats=None):
    """Re-verify stored inertia bounds on every leaf of their partitions (no search, no solver).

    ``partition`` is ``lower|upper``: the split strings of the two proofs; an empty one stands for the
    structural bound, which is then recomputed and compared.

    Returns
    -------
    (bool, str)
        Whether every leaf proves its bound, and a detail.
    """
    return check_spectrum_partition(enclosure(robot), d_min, d_max, partition, progress=progress, stats=stats)


def check_spectrum_partition(enc, d_min, d_max, partition, *, progress=None, stats=None):
    """:func:`check_inertia_partition` for the symmetric matrix (and box) of any :class:`InertiaEnclosure`."""
    try:
        d_min, d_max = to_fmpq(d_min, error=ValueError), to_fmpq(d_max, error=ValueError)
    except ValueError:
        return False, f"the stored bounds {d_min!r}, {d_max!r} are not exact numbers"
    if not all(abs(d) <= 10 ** 300 for d in (d_min, d_max)):
        return False, "a stored bound is beyond 1e300 (outside the range the tests are run in)"
    if not isinstance(partition, str) or partition.count("|") != 1:
        return False, "the stored partition is not two split strings 'lower|upper'"
    total, kinetic = 0, []
    for tree, d, upper, name in ((partition.split("|")[0], d_min, False, "d_min"),
                                 (partition.split("|")[1], d_max, True, "d_max")):
        tag, check, what = (CEILING_TAG, check_kinetic_ceiling, "ceiling") if upper else \
            (FLOOR_TAG, check_kinetic_floor, "floor")
        if tree.startswith(tag):
            if not enc.inertia:
                return False, f"a kinetic {what} is stored for {enc.name}, which is not D(q)"
            if not enc.within_limits():
                return False, f"a kinetic {what} is stored for a box beyond the prismatic joints' limits"
            ok, why = check(enc.robot, d, tree)
            if not ok:
                return False, f"the stored kinetic {what} {name} = {float(d):.9g} does not re-verify: {why}"
            kinetic.append(what)
            continue
        if tree == "":
            struct = enc.hi_struct if upper else enc.lo_struct
            if (d < struct) if upper else (d > struct):
                return False, (f"{name} = {float(d):.9g} is claimed by structure, but the structural bound is "
                               f"{float(struct):.9g}")
            continue
        boxes, why = decode_partition(enc, tree)
        if boxes is None:
            return False, why
        C, H, T = boxes
        ok, lo, hi = np.zeros(len(C), bool), np.full(len(C), np.inf), np.full(len(C), -np.inf)
        for tag in TAGS:  # each leaf by exactly the test its tag names: a tag that names another test fails
            k = np.flatnonzero(T == tag)
            if len(k):
                ok[k], _, lo[k], hi[k], _ = _test(enc, C[k], H[k], _float_bound(d, upper), upper, scores=False,
                                                  only=tag)
        if stats is not None:
            stats["d_min_seen"] = min(stats.get("d_min_seen", math.inf), float(lo.min()))
            stats["d_max_seen"] = max(stats.get("d_max_seen", -math.inf), float(hi.max()))
        if progress is not None:
            progress(len(C))
        total += len(C)
        if not ok.all():
            k = int(np.flatnonzero(~ok)[0])
            where = ", ".join(f"q{j + 1} = {C[k, a]:.6g} +- {H[k, a]:.3g}" for a, j in enumerate(enc.dims))
            return False, (f"box {k + 1} of the {name} partition ({where}) does not prove "
                           f"{'D(q) <= ' if upper else 'D(q) >= '}{float(d):.9g} I by the test its tag "
                           f"'{T[k]}' names")
    if stats is not None:
        stats["leaves"] = leaf_count(partition)
    what = [f"every one of the {total} boxes of the stored partitions re-verified"] if total else []
    what += [f"the kinetic {k} decided exactly" for k in kinetic]
    return True, ", and ".join(what) if what else "both bounds are structural (recomputed and compared)"


def reverify_bounds(robot, data, *, label="re-verifying the D(q) bounds"):
    """Stored inertia bounds ``data`` (d_min, d_max, partition) re-verified box by box.

    Only those three are taken from ``data``; everything else the record
    says about them (domain, method, joints, leaf count, the spectrum seen at
    the leaves) is recomputed here, so a cache entry or a certificate can be
    compared with it but never supplies it.

    Returns
    -------
    (bool, str, dict or None)
        Whether every box verifies, a detail, and the re-verified record.
    """
    from ..progress import progress

    stats = {}
    try:
        d_min, d_max = flint.fmpq(str(data["d_min"])), flint.fmpq(str(data["d_max"]))
        partition = data["partition"]
        with progress(leaf_count(str(partition)), label) as advance:
            ok, detail = check_inertia_partition(robot, d_min, d_max, partition, progress=advance, stats=stats)
    except (KeyError, TypeError, ValueError, ZeroDivisionError, OverflowError) as exc:
        return False, f"malformed bounds data ({exc.__class__.__name__}: {exc})", None
    if not ok:
        return False, detail, None
    # what the record shows as seen (display only): 500 random configurations beside the leaves' centres, so a
    # cached run shows about what the first showed (planar2's 8 leaf centres alone gave d_min 0.124 against 0.0663
    # seen by the search; no local search, which took 0.55 s of the Panda's 3.8 s cached verify)
    lo, hi = enclosure(robot).seen(500, refine=False)
    stats["d_min_seen"] = min(stats.get("d_min_seen", lo), lo)
    stats["d_max_seen"] = max(stats.get("d_max_seen", hi), hi)
    return True, detail, {"d_min": d_min, "d_max": d_max, "partition": partition, "leaves": stats["leaves"],
                          "d_min_seen": stats["d_min_seen"], "d_max_seen": stats["d_max_seen"], "method": METHOD,
                          "domain": enclosure(robot).domain(), "dims": [d + 1 for d in enclosure(robot).dims]}
