"""Adversarial review of the norm searches' ``seen_node`` (the cache entry names the box of the largest centre value
seen, which the re-check evaluates beside the leaves) and of the k_c seen search of ``dynamics --bounds``
(``coriolis_seen_search``).

Held: the box at ``seen_node`` is one the search evaluated and its centre value is ``seen`` bit for bit (alone or in
a batch, with or without ``enough``); the preorder positions are encode_partition's; a cached run says what the
first run said; malformed positions are refused without a traceback; the seen search stays in the certified domain,
never exceeds k_c and is deterministic. Found and fixed: a box of the partition is a box of the *root* box, which
for a prismatic joint reaches beyond its limits (dyadic half-widths), so a forged entry (a partition refined at the
edge, its seen_node there) made a cached run report a value seen that no configuration within the limits attains,
and "within 2 %" where the stored bound was not within 2 % of any such value (now: only centres within the limits
count, and such a seen_node is refused); partition_node raised or wrapped a negative dim on malformed strings; the
seen search clipped into float limits one ulp outside the exact ones (float(-1/20) < -1/20: the stewart's x) and
crashed in casadi for ``samples=0``. Left as a strict xfail (older than this change): a platform's k_g seen comes
from angles outside its workspace box.
"""

from __future__ import annotations

import json
import math
import sys
import types

import flint
import numpy as np
import pytest
import sympy as sp

import lyapkit as lk
from conftest import run_inprocess
from lyapkit.certify import norms as N
from lyapkit.certify import normsearch
from lyapkit.certify import seen as S
from lyapkit.certify.bounds import decode_partition, encode_partition, partition_node, split_box
from lyapkit.certify.enclosure import InertiaEnclosure, enclosure, numeric_polys, workspace_box
from lyapkit.diskcache import cache_dir
from lyapkit.errors import ModelError
from lyapkit.models.library import builtin_path

UR5 = ("/work/venv/lib/python3.11/site-packages/cmeel.prefix/share/example-robot-data/robots/ur_description/urdf/"
       "ur5_robot.urdf")
R_ = sp.Rational


@pytest.fixture(autouse=True)
def _cache(tmp_path, monkeypatch):
    monkeypatch.setenv("LYAPKIT_CACHE_DIR", str(tmp_path / "cache"))


def _ur5_path():
    from conftest import real_urdf_path

    return str(real_urdf_path("ur5"))


def _load(name):
    return lk.load_robot(_ur5_path() if name == "ur5" else name, symbolic=False)


def _gravity_enc(robot, box=None):
    R, g = robot.ring, numeric_polys(robot, robot.g_poly)
    K = [[R.diff(g[a], k) for k in range(robot.n)] for a in range(robot.n)]
    return InertiaEnclosure(robot, K, name="dg/dq", box=box)


def _search(kind, name):
    robot = _load(name)
    enc = enclosure(robot) if kind == "k_c" else _gravity_enc(robot)
    return enc, (N.coriolis_boxes if kind == "k_c" else N.gravity_boxes)


def _variant(tmp_path, builtin, old, new, name):
    """A copy of a built-in's TOML with one line changed (``old`` -> ``new``), as a robot file."""
    text = builtin_path(builtin).read_text()
    assert old in text
    path = tmp_path / f"{name}.toml"
    path.write_text(text.replace(old, new).replace(f'name = "{builtin}"', f'name = "{name}"'))
    return lk.load_robot(str(path), symbolic=False)


# -- seen_node names the box of seen ---------------------------------------------------------------------------

CASES = [("k_c", "planar2", 300), ("k_g", "planar2", 300), ("k_c", "planar3", 300), ("k_g", "planar3", 300),
         ("k_c", "puma560", 300), ("k_g", "puma560", 300), ("k_c", "rp", 300), ("k_g", "rp", 400),
         ("k_c", "ur5", 130), ("k_g", "ur5", 130)]


@pytest.mark.parametrize("kind,name,budget", CASES)
def test_the_box_at_seen_node_is_the_evaluated_box_of_seen(kind, name, budget):
    """Every box the search evaluates is recorded: the box partition_node gives at seen_node is the first of them
    whose centre value is ``seen`` (bit for bit, evaluated again alone), no evaluated centre is above it, it lies
    within the root box, and 'complete' is within_tolerance of the bound and it."""
    enc, make = _search(kind, name)
    fn, evaluated = make(enc), []

    def spy(C, H, enough=None):
        out = fn(C, H, enough=enough)
        evaluated.extend(zip(C.copy(), H.copy(), np.nan_to_num(out[1], nan=0.0)))
        return out

    out = N.norm_search(enc, spy, budget, N.NORM_TOL)
    assert out["bound"] is not None and out["boxes"] == len(evaluated) <= budget
    node = partition_node(enc, out["partition"], out["seen_node"], tags=N.NORM_TAG)
    assert node is not None
    c, h = node
    assert float(fn(c[None], h[None])[1][0]) == out["seen"]
    first = next(i for i, (_, _, e) in enumerate(evaluated) if e == max(x[2] for x in evaluated))
    assert np.array_equal(evaluated[first][0], c) and np.array_equal(evaluated[first][1], h)
    assert out["seen"] == evaluated[first][2]
    rc, rh = enc.root()
    assert np.all(c - h >= rc - rh) and np.all(c + h <= rc + rh)
    assert out["complete"] == N.within_tolerance(out["bound"], out["seen"], N.NORM_TOL)
    assert float(out["bound"]) >= out["seen"]


@pytest.mark.parametrize("kind,name", [("k_c", "planar3"), ("k_c", "puma560"), ("k_g", "rp")])
def test_preorder_positions_are_encode_partitions(kind, name):
    """partition_node at the leaf positions gives decode_partition's leaves in order, at the split positions the
    union of its two children (the next position and the one after the left subtree), for every position."""
    enc, make = _search(kind, name)
    p = N.norm_search(enc, make(enc), 300, N.NORM_TOL)["partition"]
    (C, H, _), _ = decode_partition(enc, p, tags=N.NORM_TAG)
    nodes = [partition_node(enc, p, i, tags=N.NORM_TAG) for i in range(len(p))]
    leaves = [nodes[i] for i, ch in enumerate(p) if ch == N.NORM_TAG]
    assert len(leaves) == len(C) and all(np.array_equal(a[0], c) and np.array_equal(a[1], h)
                                         for a, c, h in zip(leaves, C, H))

    def end(i):  # the position after the subtree at i
        return i + 1 if p[i] == N.NORM_TAG else end(end(i + 1))

    for i, ch in enumerate(p):
        if ch != N.NORM_TAG:
            kids = split_box(*nodes[i], ord(ch) - 97)
            left, right = nodes[i + 1], nodes[end(i + 1)]
            assert all(np.array_equal(a, b) for a, b in zip(left + right, kids[0] + kids[1]))
    splits = {}  # and the string itself is encode_partition's of the tree it spells

    def build(i, nid):
        if p[i] == N.NORM_TAG:
            splits[nid] = N.NORM_TAG
            return i + 1
        splits[nid] = (ord(p[i]) - 97, 2 * nid, 2 * nid + 1)
        return build(build(i + 1, 2 * nid), 2 * nid + 1)

    sys.setrecursionlimit(max(sys.getrecursionlimit(), 10000))
    assert build(0, 1) == len(p) and encode_partition(splits, 1) == p


@pytest.mark.parametrize("kind,name", [("k_c", "puma560"), ("k_c", "ur5"), ("k_g", "rp")])
def test_a_centre_value_is_the_same_alone_and_in_a_batch(kind, name):
    """The centre values of a partition's nodes, evaluated one by one, in the re-check's batches of 128 (with
    ``enough``) and in batches of 37, are bit-identical: the first and the cached run cannot word it differently."""
    enc, make = _search(kind, name)
    fn = make(enc)
    p = N.norm_search(enc, fn, 100, N.NORM_TOL)["partition"]
    nodes = [partition_node(enc, p, i, tags=N.NORM_TAG) for i in range(len(p))]
    C, H = np.array([c for c, _ in nodes]), np.array([h for _, h in nodes])
    assert len(C) > 50
    alone = np.array([fn(C[i:i + 1], H[i:i + 1])[1][0] for i in range(len(C))])
    batched = np.concatenate([fn(C[a:a + 128], H[a:a + 128], enough=1e9)[1] for a in range(0, len(C), 128)])
    odd = np.concatenate([fn(C[a:a + 37], H[a:a + 37])[1] for a in range(0, len(C), 37)])
    assert np.array_equal(alone, batched) and np.array_equal(alone, odd)


@pytest.mark.parametrize("kind,name,budget", [("k_c", "planar3", 300), ("k_g", "rp", 400), ("k_c", "ur5", 130),
                                              ("k_c", "puma560", 300)])
def test_a_cached_run_says_what_the_first_run_said(kind, name, budget, capsys):
    enc, make = _search(kind, name)
    first = N.cached_norm_search(enc, kind, make(enc), budget, N.NORM_TOL)
    again = N.cached_norm_search(enc, kind, make(enc), budget, N.NORM_TOL)
    assert again["cached"] and not first["cached"] and "warning" not in capsys.readouterr().err
    for key in ("bound", "seen", "seen_node", "complete", "partition"):
        assert again[key] == first[key], key


def test_the_k_g_sentence_of_a_cached_run_is_the_first_runs(tmp_path):
    """rp's k_g is decided by the whole matrix's norm search (703 boxes): a second model object (a cached run)
    words its closeness exactly as the first, and 'within' is true of the stored bound and the value seen."""
    first_robot = _variant(tmp_path, "rp", "I2 = 0.05", "I2 = 0.05", "rp_words")
    kg, _, how = N.gravity_gradient_proof(first_robot)
    b = N.gravity_gradient_bounds(first_robot)
    assert not b["k_g_norm_cached"] and kg == b["k_g_norm"]
    again = lk.load_robot(str(tmp_path / "rp_words.toml"), symbolic=False)
    kg2, _, how2 = N.gravity_gradient_proof(again)
    assert N.gravity_gradient_bounds(again)["k_g_norm_cached"] and kg2 == kg
    close = "within 2 % of the largest value seen at a box centre"
    assert how.endswith(close) and how2.endswith(close) and "not within" not in how + how2
    assert N.within_tolerance(kg, N.gravity_gradient_bounds(again)["k_g_seen"], N.NORM_TOL)


# -- forged entries ----------------------------------------------------------------------------------------------

def _planar3_kc():
    enc, make = _search("k_c", "planar3")
    first = N.cached_norm_search(enc, "k_c", make(enc), 300, N.NORM_TOL)
    (path,) = cache_dir().glob("norm-k_c-*.json")
    return enc, make, first, path, json.loads(path.read_text())


def test_any_valid_position_changes_only_the_words(capsys):
    """Every 7th position of planar3's k_c partition (splits and leaves), the first and the last: the entry is
    accepted with the stored bound, its seen is that node's centre value or a leaf's, never above the first run's
    or the bound, and 'complete' is within_tolerance of the bound and that seen."""
    enc, make, first, path, data = _planar3_kc()
    fn = make(enc)
    p = data["partition"]
    (C, H, _), _ = decode_partition(enc, p, tags=N.NORM_TAG)
    leaves = float(fn(C, H)[1].max())
    for i in sorted(set(range(0, len(p), 7)) | {len(p) - 1}):
        path.write_text(json.dumps({**data, "seen_node": i}))
        got = N.cached_norm_search(enc, "k_c", make(enc), 300, N.NORM_TOL)
        c, h = partition_node(enc, p, i, tags=N.NORM_TAG)
        assert got["cached"] and got["bound"] == first["bound"], i
        assert got["seen"] == max(leaves, float(fn(c[None], h[None])[1][0])) <= first["seen"] <= float(got["bound"])
        assert got["complete"] == N.within_tolerance(got["bound"], got["seen"], N.NORM_TOL)
    assert "warning" not in capsys.readouterr().err


@pytest.mark.parametrize("node", [-1, 10 ** 40, "1", 2.0, False, None, [1], {"a": 1}, float("nan")])
def test_a_malformed_position_is_refused_or_ignored_never_a_traceback(node, capsys):
    """Not an int (or a bool): refused and recomputed, to the same record as the first run; None (an entry written
    before the position was stored): accepted, its seen that of the leaves alone."""
    enc, make, first, path, data = _planar3_kc()
    path.write_text(json.dumps({**data, "seen_node": node}))
    got = N.cached_norm_search(enc, "k_c", make(enc), 300, N.NORM_TOL)
    err = capsys.readouterr().err
    assert got["bound"] == first["bound"] and "Traceback" not in err
    if node is None:
        assert got["cached"] and got["seen"] < first["seen"]  # planar3's largest centre value is at a split
        assert got["complete"] == N.within_tolerance(got["bound"], got["seen"], N.NORM_TOL)
    else:
        assert not got["cached"] and "refused" in err
        assert (got["seen"], got["seen_node"], got["complete"]) == (first["seen"], first["seen_node"], first["complete"])


def test_a_refined_partition_keeps_a_stale_position_honest(capsys):
    """A tampered but valid partition (one leaf split once more) with the old seen_node: the position now names
    another box; the entry re-verifies, and what it says is computed from the boxes it names."""
    enc, make, first, path, data = _planar3_kc()
    fn = make(enc)
    p = data["partition"]
    i = p.index(N.NORM_TAG)
    q = p[:i] + "a" + N.NORM_TAG * 2 + p[i + 1:]
    path.write_text(json.dumps({**data, "partition": q}))
    got = N.cached_norm_search(enc, "k_c", make(enc), 300, N.NORM_TOL)
    assert got["cached"] and got["bound"] == first["bound"] and "warning" not in capsys.readouterr().err
    (C, H, _), _ = decode_partition(enc, q, tags=N.NORM_TAG)
    c, h = partition_node(enc, q, data["seen_node"], tags=N.NORM_TAG)
    assert got["seen"] == max(float(fn(C, H)[1].max()), float(fn(c[None], h[None])[1][0]))
    assert got["complete"] == N.within_tolerance(got["bound"], got["seen"], N.NORM_TOL)


def test_another_models_entry_with_a_position_is_refused(capsys):
    """planar3's k_c entry (its seen_node a split) under the PUMA's key: refused (not a partition over its dims) and
    recomputed."""
    enc, make, first, path, data = _planar3_kc()
    puma, pmake = _search("k_c", "puma560")
    honest = N.cached_norm_search(puma, "k_c", pmake(puma), 300, N.NORM_TOL)
    (other,) = [q for q in cache_dir().glob("norm-k_c-*.json") if q != path]
    other.write_text(json.dumps(data))
    got = N.cached_norm_search(puma, "k_c", pmake(puma), 300, N.NORM_TOL)
    assert not got["cached"] and got["bound"] == honest["bound"] and "refused" in capsys.readouterr().err


# -- a box of the root box is not always a configuration ---------------------------------------------------------

def _rp09(tmp_path):
    """rp with its prismatic limits [0.2, 0.9]: the root box reaches 0.900390625 (dyadic half-widths). ||dg/dq|| is
    increasing in the arm's extension x (dg/dq = [[-(m1 lc1 + m2 x) g sin q1, m2 g cos q1], [m2 g cos q1, 0]]), so its
    supremum over the limits is the maximum over q1 at x = 0.9, found here to 1e-12 by a grid and a ternary search."""
    robot = _variant(tmp_path, "rp", "limits = [0.2, 1.0]", "limits = [0.2, 0.9]", "rp09")
    enc = _gravity_enc(robot)
    fn = N.gravity_boxes(enc)

    def value(q1, x=0.9):
        P = np.stack([np.atleast_1d(q1), np.full(np.size(q1), x)], axis=1)
        return fn(P, np.full_like(P, 1e-9))[1]

    qs = np.linspace(-math.pi, math.pi, 20001)
    i = int(np.argmax(value(qs)))
    lo, hi = qs[i - 1], qs[i + 1]
    for _ in range(100):
        a, b = lo + (hi - lo) / 3, hi - (hi - lo) / 3
        lo, hi = (a, hi) if value(a)[0] < value(b)[0] else (lo, b)
    qstar = (lo + hi) / 2
    return enc, fn, qstar, float(value(qstar)[0])


def _refine_at(enc, p, target, small):
    """``p`` with the leaf holding ``target`` split (in preorder) down to a box holding it of half-widths at most
    ``small``: (the new string, that box's preorder position)."""
    c0, h0 = enc.root()
    stack, pos = [(c0, h0)], 0
    for pos, ch in enumerate(p):
        c, h = stack.pop()
        if ch == N.NORM_TAG:
            if np.all(np.abs(target - c) <= h):
                break
            continue
        kids = split_box(c, h, ord(ch) - 97)
        stack += [kids[1], kids[0]]

    def build(c, h, at):
        if np.all(h <= small):
            return N.NORM_TAG, at
        d = int(np.argmax(h / small))
        kids = split_box(c, h, d)
        if target[d] >= c[d]:
            sub, where = build(*kids[1], at + 2)
            return chr(97 + d) + N.NORM_TAG + sub, where
        sub, where = build(*kids[0], at + 1)
        return chr(97 + d) + sub + N.NORM_TAG, where

    sub, where = build(c, h, pos)
    return p[:pos] + sub + p[pos + 1:], where


@pytest.mark.parametrize("with_node", [True, False])
def test_a_forged_box_beyond_the_limits_cannot_make_within_2_percent_true(with_node, tmp_path, capsys):
    """Was a hole: the entry's partition refined at the top edge of the root box (x up to 0.90039, the limit 0.9),
    its seen_node (or, without one, a leaf) the box of centre (q1*, 0.90031), and a stored bound 1.02 (1 + 2e-5)
    times the supremum over the limits: every leaf re-verified, so the cached run reported seen 11.99199 where no
    configuration within the limits attains more than 11.99042, and 'complete' (within 2 %) though the bound is
    above 1.02 times every value of the domain. Now only centres within the limits count as seen (the search's
    too) and a seen_node beyond them is refused."""
    enc, fn, qstar, sup = _rp09(tmp_path)
    first = N.cached_norm_search(enc, "k_g", fn, N.NORM_BOXES, N.NORM_TOL)
    assert first["seen"] <= sup
    (path,) = cache_dir().glob("norm-k_g-*.json")
    data = json.loads(path.read_text())
    top = float(sum(enc.root())[1])
    assert top > 0.9
    q, where = _refine_at(enc, data["partition"], np.array([qstar, top - 1e-12]),
                          np.array([1e-4, (top - 0.9) / 4]))
    c, h = partition_node(enc, q, where, tags=N.NORM_TAG)
    assert c[1] > 0.9 and float(fn(c[None], h[None])[1][0]) > sup * (1 + 2e-5)  # the forged box is beyond 0.9
    bound = flint.fmpq(*(1.02 * sup * (1 + 2e-5)).as_integer_ratio())
    entry = {"bound": str(bound), "partition": q}
    if with_node:
        entry["seen_node"] = where
    path.write_text(json.dumps(entry))
    got = N.cached_norm_search(enc, "k_g", N.gravity_boxes(enc), N.NORM_BOXES, N.NORM_TOL)
    assert not got["complete"] or float(got["bound"]) <= 1.02 * sup  # 'within 2 %' of a value of the domain
    assert got["seen"] <= sup
    assert got["cached"] != with_node  # the leaf is only not counted; the named box is refused
    assert ("outside the joint limits" in capsys.readouterr().err) == with_node


def test_the_search_counts_no_centre_beyond_a_limit():
    """The first run's side (a search of x over a prismatic joint of limits [0, 0.9] whose root box is [0, 1]): the
    centres the search evaluates beyond 0.9 (x itself is the quantity) do not count as seen, so it neither reports
    0.999 seen nor calls the bound 1.0 within 2 % of it; the cached run says the same."""
    limits = (sp.Integer(0), R_(9, 10))
    robot = types.SimpleNamespace(name="slide", kinds=["prismatic"],
                                  chain=types.SimpleNamespace(bodies=[types.SimpleNamespace(limits=limits)]))
    enc = types.SimpleNamespace(dims=[0], robot=robot, box={}, root=lambda: (np.array([0.5]), np.array([0.5])))

    def box_bound(C, H, enough=None):  # x over the box: at most its upper end (x >= 0 on the root box)
        return np.nextafter(C[:, 0] + H[:, 0], np.inf), C[:, 0].copy(), H.copy()

    out = N.norm_search(enc, box_bound, 60, N.NORM_TOL)  # it stops at 0.984375 seen, 1 + 2^-52 bounded
    assert out["bound"] is not None and float(out["bound"]) > 0.99
    assert out["seen"] <= 0.9 and not out["complete"]
    c, h = partition_node(enc, out["partition"], out["seen_node"], tags=N.NORM_TAG)
    assert c[0] == out["seen"] == 0.875
    got, why = N.check_norm_partition(enc, box_bound, out["bound"], out["partition"], N.NORM_TOL,
                                      seen_node=out["seen_node"])
    assert got is not None, why
    assert (got["seen"], got["complete"]) == (out["seen"], out["complete"])


def test_centre_limits_are_the_limits_rounded_inwards():
    """rp: q1 free, q2 within [0.2, 1] (the float 0.2 is above 1/5, so it is the limit itself); a platform's
    enclosure with its workspace box: every coordinate of D limited, within the exact limits (pi/18 rounded inwards);
    a serial arm of revolute joints: None."""
    from fractions import Fraction

    rp = lk.load_robot("rp", symbolic=False)
    lo, hi = N.centre_limits(_gravity_enc(rp))  # dg/dq depends on q1 and q2 (D on q2 alone)
    assert np.isinf(lo[0]) and np.isinf(hi[0]) and lo[1] == 0.2 and hi[1] == 1.0
    assert Fraction(lo[1]) >= Fraction(1, 5)
    assert normsearch.inner_floats(Fraction(-1, 20), Fraction(1, 20)) == (np.nextafter(-0.05, 0), np.nextafter(0.05, 0))
    st = lk.load_robot("stewart", symbolic=False)
    enc = enclosure(st)
    lo, hi = N.centre_limits(enc)
    assert len(enc.dims) == len(lo) >= 2
    for a, k in enumerate(enc.dims):
        b = st.chain.bodies[k]
        assert float(b.limits[0]) <= lo[a] < hi[a] <= float(b.limits[1])
        assert Fraction(lo[a]) >= Fraction(str(sp.N(b.limits[0], 30))) - Fraction(1, 10 ** 25)
        assert Fraction(hi[a]) <= Fraction(str(sp.N(b.limits[1], 30))) + Fraction(1, 10 ** 25)
    assert N.centre_limits(enclosure(lk.load_robot("puma560", symbolic=False))) is None


# -- partition_node on any string ---------------------------------------------------------------------------------

def test_partition_node_gives_boxes_within_the_root_or_none():
    """Every position of a valid partition gives a box within the root; malformed strings (not a string, a split
    letter beyond the dims, '`' which is dim -1, extra entries after the last leaf) and bad positions give None,
    never an exception (it was an IndexError, and '`' split the last dim)."""
    enc = enclosure(lk.load_robot("planar3", symbolic=False))
    rc, rh = enc.root()
    p = N.norm_search(enc, N.coriolis_boxes(enc), 100, N.NORM_TOL)["partition"]
    for i in range(len(p)):
        c, h = partition_node(enc, p, i, tags=N.NORM_TAG)
        assert np.all(c - h >= rc - rh) and np.all(c + h <= rc + rh) and np.all(h > 0)
    for tree, index in [(7, 0), (None, 0), ("###", 2), ("a####", 3), ("`##", 1), ("d##", 1), ("a#z#", 2),
                        ("a##", 3), ("a##", -1), ("a##", True), ("a##", 1.0), ("", 0), (["a", "#", "#"], 1)]:
        assert partition_node(enc, tree, index, tags=N.NORM_TAG) is None, (tree, index)


# -- the k_c seen search -------------------------------------------------------------------------------------------

def _arm(name, limits, tip_mass, middle=False):
    from test_review_split import _arm as arm

    return arm(name, limits, tip_mass=tip_mass, middle=middle)


SEEN_ROBOTS = {
    "rp": lambda: lk.load_robot("rp"),
    "one-dof": lambda: lk.load_robot("one-dof"),
    "stewart": lambda: lk.load_robot("stewart"),
    "limits above 0": lambda: _arm("review_seen_up", (5, R_(51, 10)), 1),
    "limits below 0": lambda: _arm("review_seen_down", (-2, -1), 1),
    "asymmetric, mid-chain": lambda: _arm("review_seen_mid", (-3, R_(1, 10)), 2, middle=True),
    "ur5": lambda: lk.load_robot(_ur5_path()),
}


@pytest.mark.parametrize("which", list(SEEN_ROBOTS))
def test_the_seen_search_stays_in_the_domain_and_below_k_c(which, monkeypatch):
    """Every configuration it evaluates lies within the exact limits of each limited coordinate (a prismatic joint,
    every coordinate of a platform), it samples a good part of each range, what it returns is one of the values it
    computed, at most the certified k_c, and the same for the same seed."""
    robot = SEEN_ROBOTS[which]()
    looked, real = [], S._coriolis_values

    def spy(f, n, Q, QD, rng, starts, steps):
        out = real(f, n, Q, QD, rng, starts, steps)
        looked.append((Q.copy(), out.copy()))
        return out

    monkeypatch.setattr(S, "_coriolis_values", spy)
    seen = N.coriolis_seen_search(robot, np.random.default_rng(3), 200)
    monkeypatch.setattr(S, "_coriolis_values", real)
    Q = np.concatenate([q for q, _ in looked])
    platform = robot.chain.platform is not None
    limited = 0
    for i, b in enumerate(robot.chain.bodies):
        if b.limits and (b.kind == "prismatic" or platform):
            lo, hi = sp.nsimplify(b.limits[0]), sp.nsimplify(b.limits[1])
            assert all(lo <= sp.Float(x, 30) <= hi for x in (Q[:, i].min(), Q[:, i].max())), (i, lo, hi)
            assert Q[:, i].max() - Q[:, i].min() > 0.5 * float(hi - lo)
            limited += 1
    assert limited == sum(1 for b in robot.chain.bodies if b.kind == "prismatic" or platform)
    assert seen in {float(v) for _, out in looked for v in out}
    kc = float(N.coriolis_k(robot)[0])
    assert seen <= kc and (seen > 0.5 * kc or kc == 0)
    assert seen == N.coriolis_seen_search(robot, np.random.default_rng(3), 200)


@pytest.mark.parametrize("samples", [0, -3, 2.5, True, "10"])
def test_the_seen_search_refuses_a_count_of_samples_that_is_none(samples):
    """Was a casadi RuntimeError ("Degenerate map operation") for 0 samples."""
    with pytest.raises(ModelError, match="samples"):
        N.coriolis_seen_search(lk.load_robot("planar2"), np.random.default_rng(0), samples)


def test_robot_bounds_on_every_builtin():
    """Each built-in's bounds: exact, ordered as their seen values say (d_min <= seen <= d_max, seen <= k_c, k_g),
    the k_c seen positive where k_c is (one-dof's C is zero) and at least what 100 random configurations give."""
    for name in ("planar2", "planar3", "puma560", "rp", "one-dof", "stewart"):
        robot = lk.load_robot(name)
        b = N.robot_bounds(robot)
        for key in ("d_min", "d_max", "k_c", "k_g"):
            assert isinstance(b[key], flint.fmpq), (name, key)
            assert math.isfinite(b[key + "_seen"]), (name, key)
        assert float(b["d_min"]) <= b["d_min_seen"] and b["d_max_seen"] <= float(b["d_max"]), name
        assert b["k_c_seen"] <= float(b["k_c"]) and b["k_g_seen"] <= float(b["k_g"]), name
        assert (b["k_c_seen"] > 0) == (b["k_c"] > 0), name
        Q, _ = N.sample_domain(robot, np.random.default_rng(0), 100)
        rng = np.random.default_rng(1)
        assert b["k_c_seen"] >= N.coriolis_seen(robot, Q, rng.normal(size=Q.shape), rng) * (1 - 1e-9), name


# -- the CLI --------------------------------------------------------------------------------------------------------

def test_the_cli_bounds_survive_forged_positions():
    """``dynamics planar3 --bounds`` (its k_c's largest centre value is at a split) in text and JSON: a cached run
    prints what the first printed, and entries whose seen_node is garbage are refused with a warning (no traceback),
    the output unchanged."""
    text = ["dynamics", "planar3", "--bounds"]
    js = text + ["--format", "json"]
    first, first_js = run_inprocess(text), run_inprocess(js)
    assert first.code == 0 and first_js.code == 0 and "Traceback" not in first.stderr + first_js.stderr
    table = first.stdout[first.stdout.index("Certified bounds"):]
    assert run_inprocess(text).stdout.endswith(table)
    bounds = json.loads(first_js.stdout)["bounds"]
    files = sorted(cache_dir().glob("norm-*.json"))
    assert files
    for bad in ("x", -1, 10 ** 30, True, 0.5, [0]):
        for f in files:
            data = json.loads(f.read_text())
            f.write_text(json.dumps({**data, "seen_node": bad}))
        run = run_inprocess(js)
        assert run.code == 0 and "Traceback" not in run.stderr and "refused" in run.stderr, bad
        assert json.loads(run.stdout)["bounds"] == bounds, bad
    run = run_inprocess(text)
    assert run.code == 0 and run.stdout.endswith(table) and "warning" not in run.stderr


def test_the_cli_refuses_bad_input_without_a_traceback():
    for args in (["dynamics", "nosuch", "--bounds"], ["dynamics", "planar2", "--bounds", "--format", "nope"]):
        run = run_inprocess(args)
        assert run.code == 2 and "Traceback" not in run.stderr and "error" in (run.stderr + run.stdout).lower()


# -- was left open (fixed in the same stop) --------------------------------------------------------------------------

def test_a_platforms_k_g_seen_is_attained_in_its_workspace_box(tmp_path):
    """The stewart built-in with its centre of mass off the axis (g depends on the pose angles): the k_g seen must be
    at most a certified bound of ||dg/dq|| over the workspace box (the norm search of the enclosure given that box,
    whose root box only adds dyadic margins). Was a strict xfail: the dg/dq enclosure of a platform had no workspace
    box, so its seen values (12.11, a 1.0 % gap, printed under 'Certified for the workspace box of poses') came from
    angles outside it, where ||dg/dq|| is at most 4.8 inside; the enclosure now gets the box, as D's does, and k_g is
    worded on it."""
    robot = _variant(tmp_path, "stewart", "com = [0, 0, 0]", "com = [0.1, 0.05, 0.02]", "stewart_offset")
    b = N.gravity_gradient_bounds(robot)
    enc = _gravity_enc(robot, box=workspace_box(robot))
    inside = N.norm_search(enc, N.gravity_boxes(enc), 400, N.NORM_TOL)
    assert inside["bound"] is not None and float(inside["bound"]) < 6
    assert b["k_g_seen"] <= float(inside["bound"])
