"""The norm searches (k_c, k_g) through the disk cache: a stored partition is re-verified leaf by leaf, never trusted.

A lowered bound, a coarser or truncated partition, a partition of another model, an entry written by a sabotaged
search (its box bounds shrunk): each is refused with a warning and the bound recomputed; an honest entry gives the
same bound as the search, on the search's leaves, in one pass.
"""

from __future__ import annotations

import json

import flint
import numpy as np
import pytest

import lyapkit as lk
from lyapkit.certify import norms as N
from lyapkit.certify.bounds import decode_partition
from lyapkit.diskcache import cache_dir
from lyapkit.certify.enclosure import InertiaEnclosure, enclosure, numeric_polys


@pytest.fixture(autouse=True)
def _cache(tmp_path, monkeypatch):
    monkeypatch.setenv("LYAPKIT_CACHE_DIR", str(tmp_path / "cache"))


def _gravity(name="planar3"):
    robot = lk.load_robot(name, symbolic=False)
    R, g = robot.ring, numeric_polys(robot, robot.g_poly)
    K = [[R.diff(g[a], k) for k in range(robot.n)] for a in range(robot.n)]
    enc = InertiaEnclosure(robot, K, name="dg/dq")
    return enc, N.gravity_boxes(enc)


def _entry():
    (path,) = cache_dir().glob("norm-k_g-*.json")
    return path, json.loads(path.read_text())


def test_a_cached_bound_is_the_searched_one_on_its_leaves(capsys):
    enc, fn = _gravity()
    first = N.cached_norm_search(enc, "k_g", fn, 400, 0.02)
    again = N.cached_norm_search(enc, "k_g", N.gravity_boxes(enc), 400, 0.02)
    assert not first["cached"] and again["cached"] and again["bound"] == first["bound"]
    assert again["leaves"] == first["leaves"] and again["boxes"] == first["leaves"] < first["boxes"]
    assert again["seen"] <= float(again["bound"]) and "warning" not in capsys.readouterr().err
    fresh = N.norm_search(enc, N.gravity_boxes(enc), 400, 0.02)
    assert fresh["partition"] == first["partition"] and fresh["bound"] == first["bound"]  # the same on every run


def _refused(enc, capsys, edit):
    first = N.cached_norm_search(enc, "k_g", N.gravity_boxes(enc), 400, 0.02)
    path, data = _entry()
    path.write_text(json.dumps(edit(data, first)))
    again = N.cached_norm_search(enc, "k_g", N.gravity_boxes(enc), 400, 0.02)
    err = capsys.readouterr().err
    assert not again["cached"] and "refused" in err, err
    assert again["bound"] == first["bound"]  # recomputed, and written back honestly
    assert N.cached_norm_search(enc, "k_g", N.gravity_boxes(enc), 400, 0.02)["cached"]
    return err


def test_a_lowered_bound_is_refused(capsys):
    enc, _ = _gravity()
    low = lambda d, f: {**d, "bound": str(f["bound"] * flint.fmpq(9, 10))}  # noqa: E731
    assert "above the stored bound" in _refused(enc, capsys, low)


@pytest.mark.parametrize("edit", ["truncated", "extra", "letters", "not a string", "tag"])
def test_an_edited_partition_is_refused(capsys, edit):
    enc, _ = _gravity()

    def change(d, f):
        p = d["partition"]
        new = {"truncated": p[:-1], "extra": p + N.NORM_TAG, "letters": p.replace("a", "z", 1),
               "not a string": 7, "tag": p.replace(N.NORM_TAG, ".", 1)}[edit]  # a D(q) partition's Taylor tag
        return {**d, "partition": new}

    _refused(enc, capsys, change)


def test_a_coarser_partition_is_used_only_where_its_leaves_prove_the_bound(capsys):
    """The root box alone: sound to use exactly when the box function proves the stored bound on it."""
    enc, fn = _gravity()
    first = N.cached_norm_search(enc, "k_g", fn, 400, 0.02)
    path, data = _entry()
    root_ub = float(fn(*[x[None] for x in enc.root()])[0][0])
    for bound in (first["bound"], flint.fmpq(*root_ub.as_integer_ratio()) * flint.fmpq(999, 1000)):
        path.write_text(json.dumps({"bound": str(bound), "partition": N.NORM_TAG}))
        got = N.cached_norm_search(enc, "k_g", N.gravity_boxes(enc), 400, 0.02)
        assert got["cached"] == (root_ub <= float(bound)), (root_ub, float(bound))
        path.write_text(json.dumps(data))


def test_another_models_entry_is_not_used_and_a_copied_one_is_refused(capsys):
    enc, _ = _gravity()
    N.cached_norm_search(enc, "k_g", N.gravity_boxes(enc), 400, 0.02)
    path, data = _entry()
    heavy, _ = _gravity_heavy()
    got = N.cached_norm_search(heavy, "k_g", N.gravity_boxes(heavy), 400, 0.02)
    assert not got["cached"]  # another key
    (other,) = [p for p in cache_dir().glob("norm-k_g-*.json") if p != path]
    other.write_text(json.dumps(data))  # the light model's partition and bound under the heavy model's key
    again = N.cached_norm_search(heavy, "k_g", N.gravity_boxes(heavy), 400, 0.02)
    assert not again["cached"] and again["bound"] == got["bound"] and "refused" in capsys.readouterr().err


def _gravity_heavy():
    robot = lk.load_robot("planar3", {"m3": 5}, symbolic=False)
    R, g = robot.ring, numeric_polys(robot, robot.g_poly)
    K = [[R.diff(g[a], k) for k in range(robot.n)] for a in range(robot.n)]
    enc = InertiaEnclosure(robot, K, name="dg/dq")
    return enc, N.gravity_boxes(enc)


def test_an_entry_of_a_sabotaged_search_is_refused_by_the_honest_recheck(capsys):
    """The search's box bounds shrunk halfway to the centre values (the PUMA's k_c, a search that stops at its
    budget): it stores a bound below what the boxes prove; the recheck runs the honest box function on the
    stored leaves and refuses it."""
    enc = enclosure(lk.load_robot("puma560"))
    fn = N.coriolis_boxes(enc)

    top = [0.0]

    def shrunk(C, H):  # never below a centre value seen (the search checks that much)
        ub, e, sc = fn(C, H)
        top[0] = max(top[0], float(e.max()))
        return np.maximum(top[0], (ub + e) / 2), e, sc

    bad = N.cached_norm_search(enc, "k_c", shrunk, 300, 0.02)
    honest = N.norm_search(enc, N.coriolis_boxes(enc), 300, 0.02)
    assert bad["bound"] < honest["bound"]
    again = N.cached_norm_search(enc, "k_c", N.coriolis_boxes(enc), 300, 0.02)
    assert not again["cached"] and again["bound"] == honest["bound"] and "refused" in capsys.readouterr().err


@pytest.mark.parametrize("bound", ["-1", "1/0", "x", "1e999", None, ""])
def test_a_garbage_entry_is_recomputed(capsys, bound):
    enc, _ = _gravity()
    first = N.cached_norm_search(enc, "k_g", N.gravity_boxes(enc), 400, 0.02)
    path, data = _entry()
    path.write_text(json.dumps({**data, "bound": bound}))
    again = N.cached_norm_search(enc, "k_g", N.gravity_boxes(enc), 400, 0.02)
    assert not again["cached"] and again["bound"] == first["bound"]
    path.write_text("{not json")
    assert not N.cached_norm_search(enc, "k_g", N.gravity_boxes(enc), 400, 0.02)["cached"]


def test_k_c_is_cached_and_rechecked_too():
    robot = lk.load_robot("puma560")
    enc = enclosure(robot)
    first = N.cached_norm_search(enc, "k_c", N.coriolis_boxes(enc), 600, 0.02)
    again = N.cached_norm_search(enc, "k_c", N.coriolis_boxes(enc), 600, 0.02)
    assert again["cached"] and again["bound"] == first["bound"]
    (path,) = cache_dir().glob("norm-k_c-*.json")
    data = json.loads(path.read_text())
    path.write_text(json.dumps({**data, "bound": str(first["bound"] / 2)}))
    assert not N.cached_norm_search(enc, "k_c", N.coriolis_boxes(enc), 600, 0.02)["cached"]


@pytest.mark.parametrize("kind", ["k_c", "k_g"])
def test_the_recheck_skips_the_vertex_bounds_only_where_the_first_bound_proves_the_leaf(kind):
    """A re-check asks the box function for its costly second bound (the vertex matrices) only on boxes whose
    first bound is above ``enough``: where it is skipped the first bound is at most ``enough``, elsewhere the
    result is the full one, so a box that only the vertex bound proves below ``enough`` still gets it
    (planar3's k_c leaves, planar3's k_g on boxes of half-width 0.5)."""
    if kind == "k_c":
        enc = enclosure(lk.load_robot("planar3"))
        fn = N.coriolis_boxes(enc)
        (C, H, _), _ = decode_partition(enc, N.norm_search(enc, fn, 600, 0.02)["partition"], tags=N.NORM_TAG)
    else:
        enc, fn = _gravity()
        C = np.random.default_rng(0).uniform(-3, 3, (64, len(enc.dims)))
        H = np.full_like(C, 0.5)
    full = fn(C, H)[0]
    assert np.array_equal(fn(C, H, enough=-1.0)[0], full)  # every box gets both bounds
    cheap = fn(C, H, enough=np.inf)[0]  # no box gets the second bound
    assert np.all(cheap >= full)
    enough = float(np.median(full))
    assert np.any((full <= enough) & (cheap > enough)), "the test needs a box only the vertex bound proves"
    lazy = fn(C, H, enough=enough)[0]
    more = cheap > enough
    # where the second bound is asked for, it proves every box the full bound proves; k_c's control-point bound
    # (planar3's two joints) then reports ``enough`` itself, proved by a Cholesky test at it, which is tighter than the
    # search's lambda_max rounded up to 24-bit mantissas: it may also prove a box whose full bound is a few floats
    # above; every box it does not prove gets the full bound
    proved = lazy <= enough
    assert np.all(proved[more & (full <= enough)]) and np.all(full[more & proved] <= enough * (1 + 1e-6))
    assert np.array_equal(lazy[more & ~proved], full[more & ~proved])
    assert np.array_equal(lazy[cheap <= enough], cheap[cheap <= enough])


def test_a_stored_bound_only_the_vertex_bounds_prove_is_re_verified(capsys):
    """planar3's k_c: the first bounds of its leaves reach 2.04, the vertex bounds bring them to 2.004; the
    re-check (which skips the vertex bounds where the first bound suffices) still proves the stored bound from
    the cache, and refuses a bound just below the leaves' maximum."""
    enc = enclosure(lk.load_robot("planar3"))
    fn = N.coriolis_boxes(enc)
    first = N.cached_norm_search(enc, "k_c", fn, 600, 0.02)
    (C, H, _), _ = decode_partition(enc, first["partition"], tags=N.NORM_TAG)
    full, cheap = fn(C, H)[0], fn(C, H, enough=np.inf)[0]
    assert cheap.max() > float(first["bound"]) >= full.max()
    again = N.cached_norm_search(enc, "k_c", N.coriolis_boxes(enc), 600, 0.02)
    assert again["cached"] and again["bound"] == first["bound"] and not capsys.readouterr().err
    assert again["complete"] == (float(again["bound"]) <= again["seen"] * 1.02)  # the leaves' centres: 1.9566
    # 1e-5 below the leaves' maximum (not one float below: the re-check's Cholesky test of the control-point bound at
    # the stored bound itself is tighter than the search's, whose lambda_max is rounded up to 24-bit mantissas)
    below = flint.fmpq(*(float(full.max()) * (1 - 1e-5)).as_integer_ratio())
    assert N.check_norm_partition(enc, fn, below, first["partition"])[0] is None


def _kc(name):
    robot = lk.load_robot(name, symbolic=False)
    enc = enclosure(robot)
    return enc, N.coriolis_boxes(enc)


@pytest.mark.parametrize("kind,name,budget", [("k_g", "planar3", 400), ("k_g", "puma560", 300),
                                              ("k_c", "planar3", 300), ("k_c", "puma560", 200)])
def test_a_cached_run_says_what_the_search_said(kind, name, budget, capsys):
    """seen and complete of a re-check are the search's: the entry names the box of the largest value seen (a split,
    usually, not a leaf), which the re-check evaluates beside the leaves."""
    enc, fn = _gravity(name) if kind == "k_g" else _kc(name)
    first = N.cached_norm_search(enc, kind, fn, budget, 0.02)
    again = N.cached_norm_search(enc, kind, N.gravity_boxes(enc) if kind == "k_g" else N.coriolis_boxes(enc),
                                 budget, 0.02)
    assert again["cached"] and "warning" not in capsys.readouterr().err
    assert (again["bound"], again["seen"], again["complete"]) == (first["bound"], first["seen"], first["complete"])
    assert again["complete"] == N.within_tolerance(first["bound"], first["seen"], 0.02)
    C, H, _ = decode_partition(enc, first["partition"], tags=N.NORM_TAG)[0]
    leaves = max(float(fn(C[a:a + 128], H[a:a + 128])[1].max()) for a in range(0, len(C), 128))
    assert leaves <= first["seen"]
    if (kind, name) == ("k_c", "planar3"):  # a split, above every leaf: the leaves alone would say less
        assert first["partition"][first["seen_node"]] != N.NORM_TAG and leaves < first["seen"]


@pytest.mark.parametrize("node", [-1, 10 ** 9, "0", 1.5, True, [0]])
def test_a_stored_position_that_is_no_box_is_refused(node, capsys):
    _refused(_gravity()[0], capsys, lambda data, first: {**data, "seen_node": node})


def test_another_box_or_none_changes_only_the_words(capsys):
    """Any node is a box of the configuration space, so a wrong position cannot change the bound: the entry is
    accepted, with the seen value of that box (or of the leaves alone, an entry written before the position was
    stored), and 'complete' judged against it."""
    enc, fn = _gravity()
    first = N.cached_norm_search(enc, "k_g", fn, 400, 0.02)
    path, data = _entry()
    for node in (None, 0, len(first["partition"]) - 1):
        path.write_text(json.dumps({k: v for k, v in data.items() if k != "seen_node"} if node is None
                                   else {**data, "seen_node": node}))
        got = N.cached_norm_search(enc, "k_g", N.gravity_boxes(enc), 400, 0.02)
        assert got["cached"] and got["bound"] == first["bound"] and got["seen"] <= first["seen"]
        assert got["complete"] == N.within_tolerance(got["bound"], got["seen"], 0.02)
    assert "warning" not in capsys.readouterr().err


def test_within_tolerance_is_exact():
    assert N.within_tolerance(flint.fmpq(1019, 1000), 1.0, 0.02) and not N.within_tolerance(flint.fmpq(1021, 1000), 1.0, 0.02)
    assert N.within_tolerance(flint.fmpq(1), 1.0, 0.0) and not N.within_tolerance(flint.fmpq(101, 100), 1.0, 0.0)
