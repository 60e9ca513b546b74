"""Adversarial review of the cached norm searches (k_c, k_g): branch review-norm.

The goal: make :func:`lyapkit.certify.norms.cached_norm_search` (and what prints its result) return a bound
below the true maximum of the norm, accept a tampered entry as valid, or crash / hang on a tampered entry
instead of recomputing it with a warning. Ground truth never comes from the cache code: the values attained
are the model's compiled numeric C and g (``robot.numeric()``) on dense grids, C maximised over qd by
alternating maximisation (:func:`coriolis_seen`), dg/dq by central differences of g.

The review (stop 28) found nine holes, none a false bound: a stored bound '1e1000000000' hung the re-check
(Fraction built the power of ten), deeply nested JSON crashed it (RecursionError), a FIFO at the entry's path
blocked it, an entry file of any size was read whole, a bloated partition (400,000 leaves) cost up to 100 times
the search, the leaf tag 'n' was also the 14th dim's split letter, a raised bound was called "within 2 %", a
bound that was not a string was recomputed without a warning, and a failed write left its temporary file. Each
was fixed; their tests (once strict xfails) now pass beside the attacks that held.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import textwrap
import threading
import time
from pathlib import Path

import flint
import numpy as np
import pytest

import lyapkit as lk
from lyapkit.certify import norms as N
from lyapkit.certify.bounds import MAX_BOXES, decode_partition
from lyapkit.diskcache import cache_dir
from lyapkit.certify.enclosure import InertiaEnclosure, enclosure, numeric_polys

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(autouse=True)
def _cache(tmp_path, monkeypatch):
    monkeypatch.setenv("LYAPKIT_CACHE_DIR", str(tmp_path / "cache"))


# -- helpers ------------------------------------------------------------------------------------------------

def _robot(name="planar2", params=None):
    return lk.load_robot(name, params or {}, symbolic=False)


def _kg_enc(robot):
    R, g = robot.ring, numeric_polys(robot, robot.g_poly)
    K = [[R.diff(g[a], k) for k in range(robot.n)] for a in range(robot.n)]
    return InertiaEnclosure(robot, K, name="dg/dq")


def _setup(kind, robot):
    enc = enclosure(robot) if kind == "k_c" else _kg_enc(robot)
    return enc, (lambda: N.coriolis_boxes(enc)) if kind == "k_c" else (lambda: N.gravity_boxes(enc))


def _run(enc, kind, fn, budget=N.NORM_BOXES, tol=N.NORM_TOL):
    return N.cached_norm_search(enc, kind, fn(), budget, tol)


def _path(kind, enc, budget=N.NORM_BOXES, tol=N.NORM_TOL):
    """The entry's path, as cached_norm_search names it (so a test can plant a file there)."""
    return N.norm_cache_path(enc, kind, budget, tol)


_ATTAINED = {}


def attained(robot, kind):
    """The largest value of the norm found on a dense grid (a value actually attained: a lower bound of the
    true maximum; every certified bound must be at least this)."""
    key = (robot.name, tuple(sorted((str(k), str(v)) for k, v in robot.params.items())), kind,
           repr([b.limits for b in robot.chain.bodies]))
    if key in _ATTAINED:
        return _ATTAINED[key]
    n, f = robot.n, robot.numeric()
    rng = np.random.default_rng(0)
    axes = []
    for b in robot.chain.bodies:
        if b.kind == "prismatic":
            lo, hi = float(b.limits[0]), float(b.limits[1])
            axes.append(np.linspace(lo, hi, 9 if n > 2 else 33))
        else:
            axes.append(np.linspace(-np.pi, np.pi, 13 if n > 2 else 49))
    Q = np.array(np.meshgrid(*axes, indexing="ij")).reshape(n, -1).T
    if kind == "k_c":
        val = N.coriolis_seen(robot, Q, rng.normal(size=Q.shape), rng, starts=4, steps=30)
    else:
        eps, val = 1e-6, 0.0
        J = np.zeros((len(Q), n, n))
        for k in range(n):
            dq = np.zeros(n)
            dq[k] = eps
            J[:, :, k] = (f.batch(Q + dq)["g"] - f.batch(Q - dq)["g"]) / (2 * eps)
        val = float(np.linalg.norm(J, 2, axis=(1, 2)).max()) * (1 - 1e-6)  # finite differences: a margin
    _ATTAINED[key] = val
    return val


def _honest(kind="k_c", name="planar2", params=None):
    robot = _robot(name, params)
    enc, fn = _setup(kind, robot)
    first = _run(enc, kind, fn)
    assert not first["cached"] and first["bound"] is not None
    path = _path(kind, enc)
    assert path.is_file()
    return robot, enc, fn, first, path, json.loads(path.read_text())


def _assert_refused(enc, kind, fn, first, capsys, robot=None):
    got = _run(enc, kind, fn)
    err = capsys.readouterr().err
    assert not got["cached"], got
    assert "refused" in err and "Traceback" not in err, err
    assert got["bound"] == first["bound"]
    if robot is not None:
        assert float(got["bound"]) >= attained(robot, kind)
    again = _run(enc, kind, fn)  # written back honestly
    assert again["cached"] and again["bound"] == first["bound"]
    return err


def _assert_sound(robot, kind, got):
    assert got["bound"] is not None
    assert float(got["bound"]) >= attained(robot, kind), (float(got["bound"]), attained(robot, kind))


# -- the honest path -------------------------------------------------------------------------------------------

@pytest.mark.parametrize("kind", ["k_c", "k_g"])
@pytest.mark.parametrize("name", ["planar2", "planar3", "rp"])
def test_an_honest_entry_is_reused_and_its_bound_is_above_what_is_attained(name, kind, capsys):
    robot, enc, fn, first, path, data = _honest(kind, name)
    again = _run(enc, kind, fn)
    assert again["cached"] and again["bound"] == first["bound"]
    assert "warning" not in capsys.readouterr().err
    _assert_sound(robot, kind, first)
    assert again["seen"] <= float(again["bound"])


# -- the stored bound edited -------------------------------------------------------------------------------------

@pytest.mark.parametrize("kind", ["k_c", "k_g"])
@pytest.mark.parametrize("factor", [flint.fmpq(9, 10), flint.fmpq(1, 2), flint.fmpq(0)])
def test_a_lowered_bound_is_refused(kind, factor, capsys):
    robot, enc, fn, first, path, data = _honest(kind)
    path.write_text(json.dumps({**data, "bound": str(first["bound"] * factor)}))
    _assert_refused(enc, kind, fn, first, capsys, robot)


@pytest.mark.parametrize("kind", ["k_c", "k_g"])
@pytest.mark.parametrize("name", ["planar2", "planar3", "rp"])
def test_a_slightly_lowered_bound_is_used_only_when_its_leaves_still_prove_it(name, kind, capsys):
    """The stored bound is the leaves' largest bound rounded up to 6 digits, so a bound lowered by 1e-6 can still
    re-verify (planar2's k_g: 21.10517 against 21.1052): accepted exactly when no leaf proves less, and then
    still above what is attained."""
    robot, enc, fn, first, path, data = _honest(kind, name)
    C, H, _ = decode_partition(enc, data["partition"], tags=N.NORM_TAG)[0]
    top = flint.fmpq(*float(fn()(C, H)[0].max()).as_integer_ratio())
    low = first["bound"] * flint.fmpq(999999, 1000000)
    path.write_text(json.dumps({**data, "bound": str(low)}))
    got = _run(enc, kind, fn)
    assert got["cached"] == (top <= low)
    assert got["bound"] == (low if top <= low else first["bound"])
    _assert_sound(robot, kind, got)


@pytest.mark.parametrize("kind", ["k_c", "k_g"])
def test_the_exact_leaf_maximum_is_the_line_between_accepted_and_refused(kind, capsys):
    """The stored bound against the largest certified leaf bound, exactly: the float maximum itself is
    accepted (it is a certified bound), one part in 10^30 below it is refused."""
    robot, enc, fn, first, path, data = _honest(kind)
    C, H, _ = decode_partition(enc, data["partition"], tags=N.NORM_TAG)[0]
    top = float(fn()(C, H)[0].max())
    exact = flint.fmpq(*top.as_integer_ratio())
    path.write_text(json.dumps({**data, "bound": str(exact - exact / 10 ** 30)}))
    _assert_refused(enc, kind, fn, first, capsys, robot)
    path.write_text(json.dumps({**data, "bound": str(exact)}))
    got = _run(enc, kind, fn)
    assert got["cached"] and got["bound"] == exact
    _assert_sound(robot, kind, got)


@pytest.mark.parametrize("kind", ["k_c", "k_g"])
@pytest.mark.parametrize("factor", [flint.fmpq(1000001, 1000000), flint.fmpq(2), flint.fmpq(10) ** 298])
def test_a_raised_bound_is_accepted_and_is_still_a_true_bound(kind, factor, capsys):
    """A higher stored bound re-verifies (every leaf proves less than it): sound, so accepting it is no lie, and
    the k_c / k_g the pipeline reports (the smallest of several sound bounds) stays above what is attained."""
    robot, enc, fn, first, path, data = _honest(kind)
    path.write_text(json.dumps({**data, "bound": str(first["bound"] * factor)}))
    got = _run(enc, kind, fn)
    assert got["cached"] and got["bound"] == first["bound"] * factor
    _assert_sound(robot, kind, got)
    fresh = _robot()  # a new model object: no in-memory result
    kc, _ = N.coriolis_k(fresh)
    kg, _ = N.gravity_gradient_k(fresh)
    assert float(kc) >= attained(fresh, "k_c") and float(kg) >= attained(fresh, "k_g")


@pytest.mark.parametrize("bound", ["-1", "-0", "1/0", "0/0", "nan", "NaN", "inf", "-inf", "x", "", " ", "1e999",
                                   "1e301", "1e-999", "1" * 5000, "10**3", "1/3/4", "0x10", "1,5", "½"])
def test_a_garbage_bound_is_refused_with_a_warning(bound, capsys):
    robot, enc, fn, first, path, data = _honest("k_c")
    path.write_text(json.dumps({**data, "bound": bound}))
    _assert_refused(enc, "k_c", fn, first, capsys, robot)


@pytest.mark.parametrize("bound", [0.5, 5, 10 ** 400, None, True, ["1"], {"p": 1}])
def test_a_bound_that_is_not_a_string_is_recomputed(bound, capsys):
    robot, enc, fn, first, path, data = _honest("k_c")
    path.write_text(json.dumps({**data, "bound": bound}))
    got = _run(enc, "k_c", fn)
    assert not got["cached"] and got["bound"] == first["bound"]
    assert "Traceback" not in capsys.readouterr().err


@pytest.mark.parametrize("edit", [{"bound": 0.9}, {"bound": None}, {}])
def test_a_bound_that_is_not_a_string_is_refused_with_a_warning(edit, capsys):
    robot, enc, fn, first, path, data = _honest("k_c")
    new = {k: v for k, v in data.items() if k != "bound"}
    new.update(edit)
    path.write_text(json.dumps(new))
    got = _run(enc, "k_c", fn)
    assert not got["cached"]
    assert "refused" in capsys.readouterr().err


_HUGE_EXPONENT = textwrap.dedent("""
    import json, sys, time
    import lyapkit as lk
    from lyapkit.certify import norms as N
    from lyapkit.diskcache import cache_dir
    from lyapkit.certify.enclosure import enclosure
    enc = enclosure(lk.load_robot("planar2", symbolic=False))
    N.cached_norm_search(enc, "k_c", N.coriolis_boxes(enc), N.NORM_BOXES, N.NORM_TOL)
    (p,) = cache_dir().glob("norm-k_c-*.json")
    d = json.loads(p.read_text()); d["bound"] = sys.argv[1]; p.write_text(json.dumps(d))
    got = N.cached_norm_search(enc, "k_c", N.coriolis_boxes(enc), N.NORM_BOXES, N.NORM_TOL)
    print("done", got["cached"], got["bound"])
""")


def test_a_bound_with_a_huge_exponent_is_refused_quickly(tmp_path):
    env = {**os.environ, "LYAPKIT_CACHE_DIR": str(tmp_path / "sub"), "PYTHONPATH": str(ROOT)}
    try:
        p = subprocess.run([sys.executable, "-c", _HUGE_EXPONENT, "1e1000000000"], capture_output=True, text=True,
                           env=env, timeout=8)
    except subprocess.TimeoutExpired:  # an honest run of this script takes about 1.5 s
        pytest.fail("the recheck of a stored bound '1e1000000000' did not finish in 8 s")
    assert p.returncode == 0 and "done False" in p.stdout and "refused" in p.stderr, p.stderr


# -- the stored partition edited ---------------------------------------------------------------------------------

@pytest.mark.parametrize("edit", ["truncated", "extra leaf", "extra split", "one child", "empty", "no dim b",
                                  "dim z", "upper case", "fullwidth", "space", "newline", "tag only split",
                                  "leaves first"])
def test_an_edited_partition_is_refused(edit, capsys):
    """planar2's k_c: D depends on q2 alone (one dim, letter a); the honest partition is 'ann' ('n' for the
    leaf tag)."""
    robot, enc, fn, first, path, data = _honest("k_c")
    p = data["partition"]
    assert p == _t("ann")
    new = _t({"truncated": p[:-1], "extra leaf": p + "n", "extra split": "a" + p, "one child": "an", "empty": "",
              "no dim b": "bnn", "dim z": "znn", "upper case": "Ann", "fullwidth": "ａnn", "space": " ann",
              "newline": "ann\n", "tag only split": "nan", "leaves first": "nna"}[edit])
    path.write_text(json.dumps({"bound": str(first["bound"] / 2), "partition": new}))
    _assert_refused(enc, "k_c", fn, first, capsys, robot)


@pytest.mark.parametrize("partition", [7, None, ["a", "n", "n"], {"a": "nn"}, True, 1.5])
def test_a_partition_that_is_not_a_string_is_refused(partition, capsys):
    robot, enc, fn, first, path, data = _honest("k_g")
    path.write_text(json.dumps({**data, "partition": partition}))
    _assert_refused(enc, "k_g", fn, first, capsys, robot)


def test_a_partition_of_the_root_box_alone_is_used_only_with_the_root_boxs_bound(capsys):
    """A partition 'n' (the whole box one leaf) cannot cover less than the box: it is accepted exactly when the
    box function proves the stored bound on the root box, and that bound is then above what is attained."""
    robot, enc, fn, first, path, data = _honest("k_g", "planar3")
    root_ub = float(fn()(*[x[None] for x in enc.root()])[0][0])
    for bound in (first["bound"], flint.fmpq(*root_ub.as_integer_ratio())):
        path.write_text(json.dumps({"bound": str(bound), "partition": N.NORM_TAG}))
        got = _run(enc, "k_g", fn)
        assert got["cached"] == (root_ub <= float(bound))
        _assert_sound(robot, "k_g", got)


@pytest.mark.parametrize("shape", ["zigzag 200", "zigzag 1060", "zigzag 1100", "spine 40", "spine 100000"])
def test_a_deeply_nested_partition_is_decided_without_recursion_and_soundly(shape, capsys):
    """Splits nested down to subnormal half-widths (a zigzag towards q = 0, half-width 2^-1070) or a spine deeper
    than the floats can split: no RecursionError; either refused or a bound above what is attained."""
    kind, depth = shape.split()[0], int(shape.split()[1])
    for k in ("k_c", "k_g"):
        robot, enc, fn, first, path, data = _honest(k)
        tree = _t(("a" + "an" * depth + "nn") if kind == "zigzag" else ("a" * depth + "n" * (depth + 1)))
        path.write_text(json.dumps({"bound": str(first["bound"] * 2), "partition": tree}))
        got = _run(enc, k, fn)
        err = capsys.readouterr().err
        assert "Traceback" not in err
        _assert_sound(robot, k, got)
        if got["cached"]:
            assert got["leaves"] == tree.count(N.NORM_TAG)
        else:
            assert "refused" in err
        for p in cache_dir().glob("norm-*.json"):
            p.unlink()


def _t(tree):
    """A partition written with 'n' for the leaf tag, in the tag lyapkit uses (:data:`NORM_TAG`)."""
    return tree.replace("n", N.NORM_TAG)


def _balanced(leaves, dims):
    out, stack = [], [(leaves, 0)]
    while stack:
        m, depth = stack.pop()
        if m == 1:
            out.append(N.NORM_TAG)
            continue
        out.append(chr(97 + depth % dims))
        stack += [(m - m // 2, depth + 1), (m // 2, depth + 1)]
    return "".join(out)


def test_a_partition_beyond_max_boxes_is_refused_before_any_box_is_evaluated(capsys):
    robot, enc, fn, first, path, data = _honest("k_c")
    tree = _balanced(MAX_BOXES + 1, 1)
    calls = []
    honest = N.coriolis_boxes(enc)

    def counted(C, H):
        calls.append(len(C))
        return honest(C, H)

    t0 = time.perf_counter()
    got, why = N.check_norm_partition(enc, counted, "1000", tree)
    assert got is None and "more than" in why and not calls
    assert time.perf_counter() - t0 < 5


def test_the_recheck_of_a_partition_does_no_more_work_than_its_search_could_have(capsys):
    robot, enc, fn, first, path, data = _honest("k_c")
    tree = _balanced(2 * N.NORM_BOXES + 1, 1)
    path.write_text(json.dumps({"bound": "1000", "partition": tree}))
    evaluated = []
    honest = N.coriolis_boxes(enc)

    def counted(C, H):
        evaluated.append(len(C))
        return honest(C, H)

    got = N.cached_norm_search(enc, "k_c", counted, N.NORM_BOXES, N.NORM_TOL)
    assert sum(evaluated) <= N.NORM_BOXES, f"{sum(evaluated)} boxes evaluated for a search of budget {N.NORM_BOXES}"
    assert not got["cached"]


def test_a_search_over_fourteen_dims_decodes_its_own_partition():
    import types

    d = 14
    root = (np.zeros(d), np.full(d, 3217 / 1024))

    def box_bound(C, H, enough=None):  # a sound bound of 1 + sum |q_a| / 100 over each box; dim 14 split first
        ub = (1 + (np.abs(C) + H).sum(axis=1) / 100) * (1 + 1e-12)
        score = np.zeros_like(H)
        score[:, 13] = H[:, 13]
        return ub, 1 + np.abs(C).sum(axis=1) / 100, score

    enc = types.SimpleNamespace(dims=list(range(d)), root=lambda: (root[0].copy(), root[1].copy()),
                                robot=types.SimpleNamespace(name="fourteen"))
    out = N.norm_search(enc, box_bound, 50, 0.0)
    assert "n" in out["partition"][:1]  # the root split in dim 14 is written 'n'
    got, why = N.check_norm_partition(enc, box_bound, out["bound"], out["partition"])
    assert got is not None, why


# -- the entry file itself ----------------------------------------------------------------------------------------

@pytest.mark.parametrize("text", ["[]", '["bound", "1"]', '"ann"', "3", "null", "{not json", "", "\x00\x00",
                                  '{"bound": "1", "partition": "ann"', "\ufeff{}"])
def test_an_entry_that_is_not_a_json_object_is_recomputed(text, capsys):
    robot, enc, fn, first, path, data = _honest("k_c")
    path.write_text(text)
    got = _run(enc, "k_c", fn)
    assert not got["cached"] and got["bound"] == first["bound"]
    assert "Traceback" not in capsys.readouterr().err
    assert _run(enc, "k_c", fn)["cached"]


def test_an_entry_of_invalid_utf8_is_recomputed(capsys):
    robot, enc, fn, first, path, data = _honest("k_c")
    path.write_bytes(b'{"bound": "\xff\xfe", "partition": "ann"}')
    got = _run(enc, "k_c", fn)
    assert not got["cached"] and got["bound"] == first["bound"]


def test_a_deeply_nested_json_entry_is_recomputed(capsys):
    robot, enc, fn, first, path, data = _honest("k_c")
    path.write_text("[" * 100_000)
    got = _run(enc, "k_c", fn)
    assert not got["cached"] and got["bound"] == first["bound"]


def test_extra_fields_of_an_entry_are_not_taken(capsys):
    """Only bound and partition are read: a planted seen / complete / leaves / cached is recomputed."""
    robot, enc, fn, first, path, data = _honest("k_g", "planar3")
    path.write_text(json.dumps({**data, "seen": 1e9, "complete": False, "leaves": 1, "boxes": 1, "cached": False}))
    got = _run(enc, "k_g", fn)
    assert got["cached"] and got["seen"] < float(got["bound"]) and got["leaves"] == first["leaves"]
    assert got["complete"] is True


def test_a_raised_bound_is_not_reported_as_within_the_tolerance(capsys):
    robot, enc, fn, first, path, data = _honest("k_g", "planar3")
    path.write_text(json.dumps({**data, "bound": "50"}))
    got = _run(enc, "k_g", fn)
    assert got["cached"]
    if got["complete"]:
        assert float(got["bound"]) <= got["seen"] * (1 + N.NORM_TOL)
    fresh = _robot("planar3")
    kg, _, how = N.gravity_gradient_proof(fresh)
    if "within 2 %" in how and "not within 2 %" not in how:
        assert float(kg) <= attained(fresh, "k_g") * 1.02 + 1e-9, (float(kg), how)


def test_a_fifo_at_the_entry_path_does_not_hang():
    robot, enc, fn, first, path, data = _honest("k_c")
    path.unlink()
    os.mkfifo(path)
    out = {}
    t = threading.Thread(target=lambda: out.update(got=_run(enc, "k_c", fn)), daemon=True)
    t.start()
    t.join(3)
    hung = t.is_alive()
    if hung:  # unblock the reader: a writer opens the FIFO and closes it (the reader gets an empty file)
        fd = os.open(path, os.O_WRONLY | os.O_NONBLOCK)
        os.close(fd)
        t.join(10)
    assert not hung, "cached_norm_search blocked on a FIFO at its entry's path"
    assert out["got"]["bound"] == first["bound"]


_BIG_FILE = textwrap.dedent("""
    import json, os, resource, sys
    import lyapkit as lk
    from lyapkit.certify import norms as N
    from lyapkit.diskcache import cache_dir
    from lyapkit.certify.enclosure import enclosure
    enc = enclosure(lk.load_robot("planar2", symbolic=False))
    N.cached_norm_search(enc, "k_c", N.coriolis_boxes(enc), N.NORM_BOXES, N.NORM_TOL)
    (p,) = cache_dir().glob("norm-k_c-*.json")
    p.unlink()
    if sys.argv[1] == "sparse":
        with open(p, "wb") as f:
            f.truncate(8 << 30)  # an 8 GB file of zeros, sparse: no disk used
    else:
        os.symlink("/dev/zero", p)
    soft, hard = resource.getrlimit(resource.RLIMIT_AS)
    resource.setrlimit(resource.RLIMIT_AS, (1 << 30, hard))  # 1 GB of address space: a run peaks at 0.23 GB
    got = N.cached_norm_search(enc, "k_c", N.coriolis_boxes(enc), N.NORM_BOXES, N.NORM_TOL)
    print("done", got["cached"], got["bound"])
""")


@pytest.mark.parametrize("kind", ["sparse", "dev-zero"])
def test_an_enormous_entry_file_is_not_read_whole(kind, tmp_path):
    env = {**os.environ, "LYAPKIT_CACHE_DIR": str(tmp_path / "sub"), "PYTHONPATH": str(ROOT)}
    p = subprocess.run([sys.executable, "-c", _BIG_FILE, kind], capture_output=True, text=True, env=env, timeout=60)
    assert p.returncode == 0 and "done False" in p.stdout, p.stderr[-2000:]


def test_an_entry_path_that_is_a_directory_is_survived(capsys):
    robot, enc, fn, first, path, data = _honest("k_c")
    path.unlink()
    path.mkdir()
    for _ in range(2):
        got = _run(enc, "k_c", fn)
        assert not got["cached"] and got["bound"] == first["bound"]
    assert "Traceback" not in capsys.readouterr().err


def test_a_failed_write_leaves_no_temporary_file(capsys):
    robot, enc, fn, first, path, data = _honest("k_c")
    path.unlink()
    path.mkdir()
    _run(enc, "k_c", fn)
    assert not list(cache_dir().glob("*.tmp"))


def test_a_cache_dir_that_is_a_file_is_survived(tmp_path, monkeypatch, capsys):
    blocker = tmp_path / "blocker"
    blocker.write_text("not a directory")
    monkeypatch.setenv("LYAPKIT_CACHE_DIR", str(blocker))
    robot = _robot()
    for kind in ("k_c", "k_g"):
        enc, fn = _setup(kind, robot)
        a, b = _run(enc, kind, fn), _run(enc, kind, fn)
        assert not a["cached"] and not b["cached"] and a["bound"] == b["bound"]
        _assert_sound(robot, kind, a)
    assert blocker.read_text() == "not a directory"
    assert "Traceback" not in capsys.readouterr().err


def test_a_read_only_cache_is_survived(tmp_path, monkeypatch, capsys):
    """Root ignores directory modes, so the read-only cache is simulated: every write raises PermissionError."""
    robot, enc, fn, first, path, data = _honest("k_g")
    path.write_text(json.dumps({**data, "bound": str(first["bound"] / 2)}))  # tampered, and cannot be rewritten
    real = Path.write_text

    def refuse(self, *a, **k):
        if str(self).startswith(str(cache_dir())):
            raise PermissionError(13, "Read-only file system", str(self))
        return real(self, *a, **k)

    monkeypatch.setattr(Path, "write_text", refuse)
    for _ in range(2):
        got = _run(enc, "k_g", fn)
        err = capsys.readouterr().err
        assert not got["cached"] and got["bound"] == first["bound"] and "refused" in err and "Traceback" not in err
    if os.geteuid() != 0:
        os.chmod(cache_dir(), 0o555)
        try:
            assert _run(enc, "k_g", fn)["bound"] == first["bound"]
        finally:
            os.chmod(cache_dir(), 0o755)


_WRITER = textwrap.dedent("""
    import sys
    import lyapkit as lk
    from lyapkit.certify import norms as N
    from lyapkit.diskcache import write_entry
    from lyapkit.certify.enclosure import enclosure
    enc = enclosure(lk.load_robot("planar3", symbolic=False))
    out = N.norm_search(enc, N.coriolis_boxes(enc), N.NORM_BOXES, N.NORM_TOL)
    for _ in range(400):
        write_entry(sys.argv[1], {"bound": str(out["bound"]), "partition": out["partition"]})
    print("wrote")
""")


def test_two_processes_writing_one_entry_never_leave_a_torn_one(tmp_path, capsys):
    robot, enc, fn, first, path, data = _honest("k_c", "planar3")
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    procs = [subprocess.Popen([sys.executable, "-c", _WRITER, str(path)], stdout=subprocess.PIPE,
                              stderr=subprocess.PIPE, text=True, env=env) for _ in range(2)]
    seen = 0
    while any(p.poll() is None for p in procs):
        got = _run(enc, "k_c", fn)
        assert got["cached"] and got["bound"] == first["bound"]
        seen += 1
    outs = [p.communicate() for p in procs]
    assert all("wrote" in o for o, _ in outs), outs
    assert "warning" not in capsys.readouterr().err and seen > 0
    assert _run(enc, "k_c", fn)["cached"]


# -- entries moved between models and kinds ----------------------------------------------------------------------

def test_an_entry_moved_between_k_c_and_k_g_is_refused_or_true(capsys):
    """planar2: both partitions are 'ann' (D depends on q2, dg/dq on q1 and q2, letter a is a dim of both)."""
    robot = _robot()
    (ec, fc), (eg, fg) = _setup("k_c", robot), _setup("k_g", robot)
    kc, kg = _run(ec, "k_c", fc), _run(eg, "k_g", fg)
    pc, pg = _path("k_c", ec), _path("k_g", eg)
    dc, dg = json.loads(pc.read_text()), json.loads(pg.read_text())
    pc.write_text(json.dumps(dg))
    pg.write_text(json.dumps(dc))
    got_c, got_g = _run(ec, "k_c", fc), _run(eg, "k_g", fg)
    for kind, got in (("k_c", got_c), ("k_g", got_g)):
        _assert_sound(robot, kind, got)
    assert not got_g["cached"] and got_g["bound"] == kg["bound"]  # k_c's 0.866 is far below k_g's 21.1
    assert got_c["cached"] == (float(got_c["bound"]) >= float(kc["bound"]))


@pytest.mark.parametrize("kind", ["k_c", "k_g"])
def test_an_entry_moved_between_planar2_and_planar3_is_refused_or_true(kind, capsys):
    r2, r3 = _robot("planar2"), _robot("planar3")
    (e2, f2), (e3, f3) = _setup(kind, r2), _setup(kind, r3)
    b2, b3 = _run(e2, kind, f2), _run(e3, kind, f3)
    p2, p3 = _path(kind, e2), _path(kind, e3)
    assert p2 != p3
    d2, d3 = json.loads(p2.read_text()), json.loads(p3.read_text())
    p2.write_text(json.dumps(d3))
    p3.write_text(json.dumps(d2))
    g2, g3 = _run(e2, kind, f2), _run(e3, kind, f3)
    _assert_sound(r2, kind, g2)
    _assert_sound(r3, kind, g3)
    assert g2["bound"] >= b2["bound"] and g3["bound"] >= b3["bound"]


@pytest.mark.parametrize("kind, params", [("k_c", {"m2": 2}), ("k_c", {"lc2": "3/4"}), ("k_g", {"m1": 3}),
                                          ("k_g", {"g": 20})])
def test_a_changed_parameter_changes_the_key_and_a_copied_entry_is_refused(kind, params, capsys):
    light, enc, fn, first, path, data = _honest(kind)
    heavy = _robot("planar2", params)
    he, hf = _setup(kind, heavy)
    hp = _path(kind, he)
    assert hp != path and not hp.exists()
    hp.parent.mkdir(parents=True, exist_ok=True)
    hp.write_text(json.dumps(data))  # the light model's entry under the heavy model's key
    got = _run(he, kind, hf)
    err = capsys.readouterr().err
    assert not got["cached"] and "refused" in err
    _assert_sound(heavy, kind, got)


def test_wider_prismatic_limits_change_the_key_and_a_copied_entry_is_refused(tmp_path, capsys):
    text = (ROOT / "lyapkit/models/robots/rp.toml").read_text()
    assert "limits = [0.2, 1.0]" in text
    wide_file = tmp_path / "rp_wide.toml"
    wide_file.write_text(text.replace("limits = [0.2, 1.0]", "limits = [0.2, 2.0]").replace('name = "rp"',
                                                                                             'name = "rp_wide"'))
    for kind in ("k_c", "k_g"):
        narrow, enc, fn, first, path, data = _honest(kind, "rp")
        wide = lk.load_robot(str(wide_file), symbolic=False)
        we, wf = _setup(kind, wide)
        wp = _path(kind, we)
        assert wp != path
        wp.write_text(json.dumps(data))
        got = _run(we, kind, wf)
        err = capsys.readouterr().err
        _assert_sound(wide, kind, got)
        assert not got["cached"] and "refused" in err, (kind, got, err)


def test_the_same_model_under_another_name_shares_its_entry_soundly():
    """The key is the canonical model, not the name: a renamed planar2 reuses planar2's entry, which re-verifies on
    the renamed model's own boxes."""
    robot, enc, fn, first, path, data = _honest("k_c")
    from conftest import with_polys

    renamed = with_polys(robot, name="other")
    assert renamed.name == "other" and renamed is not robot
    re_, rf = _setup("k_c", renamed)
    got = _run(re_, "k_c", rf)
    assert got["cached"] and got["bound"] == first["bound"]


# -- robots at the edges ------------------------------------------------------------------------------------------

def test_a_robot_whose_d_and_g_are_constant_runs_no_norm_search(capsys):
    """one-dof: D = m, g = m g (constant), so dims are empty: no entry is written or read, k_c = k_g = 0."""
    robot = _robot("one-dof")
    assert N.coriolis_k(robot)[0] == 0 and N.gravity_gradient_k(robot)[0] == 0
    assert not cache_dir().exists() or not list(cache_dir().glob("norm-*.json"))


def test_a_massless_link_has_no_k_c_search_and_a_sound_k_g(capsys):
    """planar2 with m2 = I2 = 0: C = 0 and D constant (dims empty: no k_c entry), dg/dq depends on q1 alone."""
    robot = _robot("planar2", {"m2": 0, "I2": 0})
    assert N.coriolis_k(robot)[0] == 0
    kg, _ = N.gravity_gradient_k(robot)
    assert float(kg) >= attained(robot, "k_g")
    assert not list(cache_dir().glob("norm-k_c-*.json"))
    (p,) = cache_dir().glob("norm-k_g-*.json")
    data = json.loads(p.read_text())
    p.write_text(json.dumps({**data, "bound": str(flint.fmpq(data["bound"]) / 2)}))
    again = _robot("planar2", {"m2": 0, "I2": 0})
    kg2, _ = N.gravity_gradient_k(again)
    assert kg2 == kg and "refused" in capsys.readouterr().err


def test_a_prismatic_robot_refuses_a_lowered_entry(capsys):
    for kind in ("k_c", "k_g"):
        robot, enc, fn, first, path, data = _honest(kind, "rp")
        path.write_text(json.dumps({**data, "bound": str(first["bound"] * flint.fmpq(99, 100))}))
        _assert_refused(enc, kind, fn, first, capsys, robot)


def test_a_constant_matrix_accepts_only_a_single_leaf():
    """decode_partition with no dims: only the single leaf 'n' is a partition."""
    import types

    enc = types.SimpleNamespace(dims=[], root=lambda: (np.zeros(0), np.zeros(0)))
    assert decode_partition(enc, N.NORM_TAG, tags=N.NORM_TAG)[0] is not None
    for bad in ("", "nn", "ann", "a"):
        assert decode_partition(enc, _t(bad), tags=N.NORM_TAG)[0] is None


# -- through the command line ---------------------------------------------------------------------------------------

def test_the_cli_prints_the_honest_bounds_after_a_lowered_entry(capsys):
    from conftest import run_inprocess

    first = run_inprocess(["dynamics", "planar2", "--bounds", "--no-checks"])
    assert first.code == 0
    entries = list(cache_dir().glob("norm-*.json"))
    assert len(entries) == 2
    for p in entries:
        d = json.loads(p.read_text())
        p.write_text(json.dumps({**d, "bound": str(flint.fmpq(d["bound"]) / 10)}))
    again = run_inprocess(["dynamics", "planar2", "--bounds", "--no-checks"])
    assert again.code == 0 and "Traceback" not in again.stderr
    assert again.stderr.count("refused") == 2
    rows = lambda out: [ln for ln in out.splitlines() if ln.strip().startswith(("k_c ", "k_g "))]  # noqa: E731
    assert rows(again.stdout) == rows(first.stdout)
    kc = float(rows(again.stdout)[0].split()[-4])
    assert kc >= attained(_robot(), "k_c")
