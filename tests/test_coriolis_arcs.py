"""The control-point bound of k_c (:func:`lyapkit.certify.norms._coriolis_arcs`, issue 15).

The Christoffel coefficients are multi-affine in the per-joint vectors of (cos, sin) powers, so on a box their value
vector is a convex combination of the exact values at the tuples of the arcs' rational Bezier control points, and the
norm of the Christoffel stack is at most its largest vertex value. Checked independently of the polynomial code: the
compiled model's C (C_i = C(q, e_i)) at random points of each box must lie in the vertex values' convex hull (tested by
support functions in random directions) and below the box's bound. A control net moved onto the arc, or a vertex norm
scaled down, is caught by the same checks.
"""

from __future__ import annotations

import numpy as np
import pytest

import lyapkit as lk
from lyapkit.certify import norms as N
from lyapkit.certify.bezier import ArcVertices
from lyapkit.certify.enclosure import enclosure
from lyapkit.certify.normsearch import check_norm_partition, norm_search
from lyapkit.certify.polyeval import PolyArray


@pytest.fixture(autouse=True)
def _cache(tmp_path, monkeypatch):
    """A fresh cache; and the control-point bound on the PUMA's four joints (5^4 vertex matrices a box, above the
    default ARC_VERTICES, which keeps it to the three joints of the mean split's averaged matrices)."""
    monkeypatch.setenv("LYAPKIT_CACHE_DIR", str(tmp_path / "cache"))
    monkeypatch.setattr(N, "ARC_VERTICES", 625)


@pytest.fixture(scope="module")
def puma():
    r = lk.load_robot("puma560", symbolic=False)
    return r, enclosure(r)


@pytest.fixture(scope="module")
def puma_search(puma):
    """The PUMA's whole k_c search with the control-point bound, run once for the module (about 6 s)."""
    mp = pytest.MonkeyPatch()
    mp.setattr(N, "ARC_VERTICES", 625)
    try:
        return norm_search(puma[1], N.coriolis_boxes(puma[1]), N.NORM_BOXES, N.NORM_TOL)
    finally:
        mp.undo()


def _christoffel_arcs(enc):
    n = enc.n
    X = N._christoffel_polys(enc.ring, enc.Dp)
    return ArcVertices(enc, polys=PolyArray([X[i][k][j] for i in range(n) for k in range(n) for j in range(n)],
                                            enc.nvars))


def _coefficients(robot, Q):
    """C_i(q) = C(q, e_i) from the compiled model (S x i x k x j)."""
    n, f = robot.n, robot.numeric()
    return np.stack([f.batch(Q, np.tile(np.eye(n)[i], (len(Q), 1)))["C"] for i in range(n)], axis=1)


def _relax(C):
    """min(||stack of C_i||_2, ||stack of C_i^T||_2) per state: the quantity the k_c searches bound."""
    S, n = C.shape[0], C.shape[1]
    a = np.linalg.norm(C.reshape(S, n * n, n), 2, axis=(1, 2))
    b = np.linalg.norm(np.swapaxes(C, 2, 3).reshape(S, n * n, n), 2, axis=(1, 2))
    return np.minimum(a, b)


def _boxes(enc, rng, count, widths):
    d = len(enc.dims)
    C = rng.uniform(-np.pi, np.pi, (count, d))
    H = np.array([rng.permutation(np.resize(widths, d)) for _ in range(count)], float)
    return C, H


def _points(robot, enc, c, h, rng, count):
    Q = np.zeros((count, robot.n))
    Q[:, enc.dims] = c + rng.uniform(-1, 1, (count, len(enc.dims))) * h
    Q[:2, enc.dims] = c - h, c + h  # two corners
    return Q


def _hull_violations(robot, enc, arcs, rng, boxes=6, points=300, directions=200):
    """How many (point, direction) pairs put the compiled model's Christoffel values outside the vertex values'
    convex hull (beyond the error bound) on random boxes of half-widths up to 1.2."""
    C, H = _boxes(enc, rng, boxes, [0.05, 0.3, 0.7, 1.2])
    bad = 0
    for b, got in enumerate(arcs.vertex_values(C, H)):
        assert got is not None
        vals, err = got
        V = vals.reshape(len(err), -1)  # (E, vertices)
        P = _coefficients(robot, _points(robot, enc, C[b], H[b], rng, points)).reshape(points, -1)  # [i, k, j] flat
        W = rng.normal(size=(directions, len(err)))
        support = (W @ V).max(axis=1) + np.abs(W) @ err + 1e-9 * np.abs(W).sum(axis=1) * (1 + np.abs(V).max())
        bad += int(((P @ W.T) > support[None]).sum())
    return bad


def test_the_model_lies_in_the_hull_of_the_vertex_values(puma):
    r, enc = puma
    assert _hull_violations(r, enc, _christoffel_arcs(enc), np.random.default_rng(0)) == 0


def test_a_control_net_on_the_arc_is_caught(puma, monkeypatch):
    """Every interior control point moved onto the arc (at its own angle): the net no longer holds the arc, and the
    hull check sees the model outside it."""
    r, enc = puma
    arcs = _christoffel_arcs(enc)
    honest = arcs.control

    def on_arc(K, c, h):
        mid, rad = honest(K, c, h)
        ang = c + h * np.linspace(-1, 1, len(mid))
        lists = [(j - b, b) for j in range(K + 1) for b in (0, 1) if j - b >= 0]
        flat = np.array([[np.cos(a) ** p * np.sin(a) ** s for p, s in lists] for a in ang])
        return flat, np.zeros_like(rad)

    monkeypatch.setattr(arcs, "control", on_arc)
    assert _hull_violations(r, enc, arcs, np.random.default_rng(0)) > 0


def _bound_violations(robot, enc, bound, rng, boxes=8, points=400):
    C, H = _boxes(enc, rng, boxes, [0.1, 0.4, 0.8, 1.2])
    ub, _ = bound(C, H, np.zeros(len(C), bool))
    assert np.all(np.isfinite(ub))
    worst = 0.0
    for b in range(len(C)):
        seen = _relax(_coefficients(robot, _points(robot, enc, C[b], H[b], rng, points))).max()
        worst = max(worst, seen / ub[b])
    return worst


def test_the_bound_holds_on_boxes_and_is_tight_on_small_ones(puma):
    """Above every sampled value of the relaxation on boxes up to half-width 1.2; within 3 % of the largest sampled
    value on boxes of half-width 0.1 (the Taylor forms' bound is many times looser there on six joints)."""
    r, enc = puma
    bound = N._coriolis_arcs(enc)
    assert bound is not None
    assert _bound_violations(r, enc, bound, np.random.default_rng(1)) <= 1.0
    rng = np.random.default_rng(2)
    C, H = rng.uniform(-np.pi, np.pi, (6, len(enc.dims))), np.full((6, len(enc.dims)), 0.1)
    ub, score = bound(C, H, np.zeros(6, bool))
    for b in range(6):
        seen = _relax(_coefficients(r, _points(r, enc, C[b], H[b], rng, 2000))).max()
        assert seen <= ub[b] <= 1.03 * seen
    assert score.shape == H.shape and np.all(score >= 0)


def test_a_vertex_norm_scaled_down_is_caught(puma, monkeypatch):
    r, enc = puma
    honest = N._gram_norms
    monkeypatch.setattr(N, "_gram_norms", lambda X: tuple(v * 0.8 for v in honest(X)))
    bound = N._coriolis_arcs(enc)
    assert _bound_violations(r, enc, bound, np.random.default_rng(1)) > 1.0


def test_too_wide_an_arc_gets_no_bound_and_the_matrix_tests_are_refused(puma):
    """Degree two: the weights of an arc of half-width 1.6 are not provably positive (no control points), so the
    bound is inf there; these ArcVertices hold other polynomials, so the symmetric-matrix tests refuse."""
    r, enc = puma
    d = len(enc.dims)
    ub, _ = N._coriolis_arcs(enc)(np.zeros((2, d)), np.array([[1.6] + [0.2] * (d - 1), [0.2] * d]), np.zeros(2, bool))
    assert ub[0] == np.inf and np.isfinite(ub[1])
    arcs = _christoffel_arcs(enc)
    with pytest.raises(TypeError, match="vertex_values"):
        arcs.vertex_norms(np.zeros((1, d)), np.full((1, d), 0.2))


def test_too_many_vertex_matrices_get_no_arc_bound(puma, monkeypatch):
    r, enc = puma
    monkeypatch.setattr(N, "ARC_VERTICES", 5 ** len(enc.dims) - 1)
    assert N._coriolis_arcs(enc) is None
    monkeypatch.setattr(N, "ARC_VERTICES", 125)  # the default: the PUMA's whole matrix (four joints) gets none, its
    # average over q4, q5 (two joints left) does
    assert N._coriolis_arcs(enc) is None
    A, _ = N.mean_parts(r, enc.Dp, [3, 4])
    assert N._coriolis_arcs(N.InertiaEnclosure(r, A, name="averaged")) is not None


def test_a_partition_that_needs_the_arcs_rechecks_only_with_them(puma, puma_search, monkeypatch):
    """The PUMA's whole k_c search (2.112 within 2 %, 2,399 boxes; 2.143 with the Taylor forms alone) gives the same
    partition on a second run and re-verifies leaf by leaf; with the control-point bound taken away, the same
    partition is refused (its leaves need it), so a re-check really evaluates it."""
    r, enc = puma
    first = puma_search
    again = norm_search(enc, N.coriolis_boxes(enc), N.NORM_BOXES, N.NORM_TOL)
    assert first["partition"] == again["partition"] and first["bound"] == again["bound"]
    assert float(first["bound"]) < 2.12 and first["complete"]
    got, why = check_norm_partition(enc, N.coriolis_boxes(enc), first["bound"], first["partition"],
                                    seen_node=first["seen_node"])
    assert got is not None and got["bound"] == first["bound"], why
    monkeypatch.setattr(N, "ARC_VERTICES", 0)
    got, why = check_norm_partition(enc, N.coriolis_boxes(enc), first["bound"], first["partition"],
                                    seen_node=first["seen_node"])
    assert got is None and "proves only" in why


def test_gram_below_proves_only_what_holds():
    """||X||_2 <= top proved by a Cholesky test with no eigenvalues: just above the norm it is, just below it is not."""
    rng = np.random.default_rng(4)
    X = rng.normal(size=(50, 36, 6))
    norm = np.linalg.norm(X, 2, axis=(1, 2))
    assert N._gram_below(X, norm * (1 + 1e-6)).all()
    assert not N._gram_below(X, norm * (1 - 1e-6)).any()
    assert not N._gram_below(X, np.zeros(50)).any()


def test_a_lowered_stored_bound_is_refused_by_the_arcs_too(puma, puma_search):
    """The re-check's cheap path (every vertex below the stored bound) fails on a bound 1 % too low, and the leaf's
    full bound, computed instead, is reported above it."""
    r, enc = puma
    first = puma_search
    low = N.round_outward(first["bound"] * N.flint.fmpq(99, 100), up=False)
    got, why = check_norm_partition(enc, N.coriolis_boxes(enc), low, first["partition"])
    assert got is None and "proves only" in why


def test_the_proof_names_the_control_points_where_they_are_a_bound(monkeypatch):
    """planar2's whole search (D depends on q2 alone: five vertex matrices a box) has the control-point bound, and its
    proof says so; a box function without it (ARC_VERTICES 0) does not claim it."""
    r = lk.load_robot("planar2", symbolic=False)
    enc = enclosure(r)
    assert N.coriolis_boxes(enc).arcs and "the arcs' control points" in N.coriolis_proof(r)[1]
    monkeypatch.setattr(N, "ARC_VERTICES", 0)
    assert not N.coriolis_boxes(enc).arcs


def test_a_joint_of_degree_one_is_held_by_its_triangle_on_any_arc():
    """planar2's D depends on q2 in degree one: its points are the triangle's (any width, the root's whole circle
    too), so the root box gets a finite bound, above the relaxation sampled on the circle."""
    r = lk.load_robot("planar2", symbolic=False)
    enc = enclosure(r)
    C0, H0 = enc.root()
    ub, _ = N._coriolis_arcs(enc)(C0[None], H0[None], np.zeros(1, bool))
    Q = np.zeros((2000, r.n))
    Q[:, enc.dims] = np.linspace(-np.pi, np.pi, 2000)[:, None]
    assert np.isfinite(ub[0]) and _relax(_coefficients(r, Q)).max() <= ub[0]
