"""The vertex bound of ||M(q)||_2 over boxes (ArcVertices.vertex_norms), what k_g rests on since issue 15:
the three points that hold each arc, the bound against sampled values on wide and narrow boxes, a low
eigenvalue estimate caught by the Cholesky tests, and sabotaged points or errors that make it fail."""

from __future__ import annotations

import math

import numpy as np
import pytest

import lyapkit as lk
from lyapkit.certify import bezier as Z
from lyapkit.certify import enclosure as E
from lyapkit.certify import norms as B
from lyapkit.certify.polyeval import U

from conftest import real_urdf_path


@pytest.fixture(autouse=True)
def _fresh_cache(tmp_path, monkeypatch):
    """A cache of its own per test: the sabotage tests must search, not re-verify an honest entry with a
    sabotaged box function (which then passes: the stored bound is above what the sabotage proves)."""
    monkeypatch.setenv("LYAPKIT_CACHE_DIR", str(tmp_path / "cache"))



#: arcs (centre, half-width): narrow (a narrower one's triangle is too flat for this float test; the tiny boxes
#: of test_review_kc cover them), the Bezier triangle up to its limit, just past it, pi/2 (the first split
#: of the root), the root's whole circle (3217/1024 > pi) and wider
ARCS = [(0.0, 0.01), (0.3, 0.05), (-2.0, 0.4), (1.0, 0.999), (2.5, 1.0), (-1.0, 1.0000001), (0.7, 1.5708),
        (0.0, 3217 / 1024), (3.0, 3217 / 1024), (-2.2, 2.5), (0.1, 5.0)]


def _gravity_enclosure(robot):
    R = robot.ring
    g = E.numeric_polys(robot, robot.g_poly)
    return E.InertiaEnclosure(robot, [[R.diff(g[a], k) for k in range(robot.n)] for a in range(robot.n)],
                              name="dg/dq")


def _dgdq_norms(robot, Q, h=1e-5):
    """||dg/dq||_2 at the rows of Q, by central differences of the compiled g."""
    f, n = robot.numeric(), robot.n
    cols = [(f.batch(Q + h * np.eye(n)[k])["g"] - f.batch(Q - h * np.eye(n)[k])["g"]) / (2 * h) for k in range(n)]
    return np.linalg.norm(np.stack(cols, axis=2), ord=2, axis=(1, 2))


def _puma_boxes(seed, count, h):
    """The PUMA's dg/dq enclosure and ``count`` random boxes of half-width h (centres on a grid of 1/64)."""
    enc = _gravity_enclosure(lk.load_robot("puma560"))
    rng = np.random.default_rng(seed)
    d = len(enc.dims)
    return enc, np.round(rng.uniform(-3, 3, (count, d)) * 64) / 64, np.full((count, d), h)


def _in_hull(points, x, margin=1e-12):
    """Whether the 2-D point x is in the triangle of the three points (barycentric coordinates >= -margin)."""
    a, b, c = points
    T = np.array([b - a, c - a]).T
    lam = np.linalg.solve(T, x - a)
    return min(lam[0], lam[1], 1 - lam[0] - lam[1]) >= -margin


def _vertex_bound(enc, C, H):
    t, err = enc.arcs().vertex_norms(C, H)
    return np.nextafter((t + B.perron_upper(err)) * (1 + 2 * U), np.inf)


@pytest.mark.parametrize("c, h", ARCS)
def test_the_three_points_hold_their_arc(c, h):
    """Every point (cos q, sin q) of the arc, its ends included, is in the triangle of the three points (their
    first coordinate is 1, exactly); the points' radii are tiny. Moved in to where the arc's middle point is
    (or, for a circle, the corners pulled in by 1 %), some point of the arc falls outside."""
    av = E.enclosure(lk.load_robot("planar2")).arcs()
    mid, rad = av.triangle(c, h)
    assert mid.shape == (3, 3) and np.all(mid[:, 0] == 1.0) and rad.max() < 1e-14
    pts = mid[:, 1:]
    qs = np.concatenate([np.linspace(c - h, c + h, 401), [c - h, c + h]])
    assert all(_in_hull(pts, np.array([math.cos(q), math.sin(q)])) for q in qs)
    bad = pts.copy()
    if h <= Z.TANGENT_ARC:
        bad[1] = [math.cos(c), math.sin(c)]  # the tangent corner onto the arc: the arc bulges out of the chord
    else:
        bad = bad * 0.99
    assert not all(_in_hull(bad, np.array([math.cos(q), math.sin(q)])) for q in qs)


@pytest.mark.parametrize("name", ["puma560", "ur5"])
def test_vertex_bounds_hold_on_wide_and_narrow_boxes(name):
    """40 random boxes of dg/dq from half-width 1e-3 to the whole circle: the vertex bound alone is at least
    ||dg/dq||_2 at 300 points in each (its corners too), and within 0.1 % of it on the narrowest boxes."""
    r = lk.load_robot(str(real_urdf_path("ur5")) if name == "ur5" else name)
    enc = _gravity_enclosure(r)
    assert enc.arcs() is not None
    rng = np.random.default_rng(3)
    d = len(enc.dims)
    C = np.round(rng.uniform(-3, 3, (40, d)) * 1024) / 1024
    H = np.exp(rng.uniform(math.log(1e-3), math.log(3217 / 1024), (40, d)))
    H[:5] = 3217 / 1024
    H[-5:] = 1e-3
    ub = _vertex_bound(enc, C, H)
    assert np.all(np.isfinite(ub))
    for b in range(40):
        Q = np.zeros((300, r.n))
        Q[:, enc.dims] = C[b] + H[b] * rng.uniform(-1, 1, (300, d))
        Q[:8, enc.dims] = C[b] + H[b] * (rng.integers(0, 2, (8, d)) * 2 - 1)
        seen = _dgdq_norms(r, Q).max()
        assert seen * (1 - 1e-6) <= ub[b]
        if b >= 35:
            assert ub[b] <= seen * 1.001 + 1e-6


def test_a_low_eigenvalue_estimate_is_caught_and_redone(monkeypatch):
    """The estimate only picks the t the Cholesky tests prove: with it halved, every box first fails them, its
    eigenvalues are computed, and the bound is the same to within the grid of t; on narrow boxes it is at least
    the largest |eigenvalue| of the Bezier vertex matrices (ArcVertices.matrices, the same points)."""
    enc, C, H = _puma_boxes(5, 12, 0.25)
    t0, _ = enc.arcs().vertex_norms(C, H)
    real = Z._top_estimate
    monkeypatch.setattr(Z, "_top_estimate", lambda Mt, G, V: 0.5 * real(Mt, G, V))
    t1, _ = enc.arcs().vertex_norms(C, H)
    assert np.all(np.isfinite(t1)) and np.allclose(t0, t1, rtol=1e-4)
    for b in range(12):
        V, _ = enc.arcs().matrices(C[b], H[b])
        assert np.abs(np.linalg.eigvalsh(V)).max() <= t1[b]


def test_sabotaged_points_or_errors_are_caught(monkeypatch):
    """The vertex bound with the tangent corners moved onto the arc (the triangles no longer hold it): some box
    of dg/dq is below a value at a point in it. With the points scaled towards the origin, the search's own check
    catches a bound below a value it evaluated."""
    r = lk.load_robot("puma560")
    enc = _gravity_enclosure(r)
    av = enc.arcs()
    real = Z.ArcVertices.triangle

    def chord(self, c, h):
        mid, rad = real(self, c, h)
        mid = mid.copy()
        mid[1, 1:] = [math.cos(c), math.sin(c)]  # for the narrow arcs (h <= 1): the tangent corner on the arc
        return mid, rad

    monkeypatch.setattr(Z.ArcVertices, "triangle", chord)
    av._cache.clear()
    rng = np.random.default_rng(7)
    d = len(enc.dims)
    C = np.round(rng.uniform(-3, 3, (30, d)) * 1024) / 1024
    H = np.full((30, d), 0.5)
    ub = _vertex_bound(enc, C, H)
    worse = 0
    for b in range(30):
        Q = np.zeros((300, r.n))
        Q[:, enc.dims] = C[b] + H[b] * rng.uniform(-1, 1, (300, d))
        worse += int(_dgdq_norms(r, Q).max() * (1 - 1e-6) > ub[b])
    assert worse > 0
    # the search, with every triangle scaled by 0.9 towards the origin and the other bounds made useless (so
    # the vertex bound decides every box): its own check that no bound is below a value at a box centre raises
    def shrunk(self, c, h):
        mid, rad = real(self, c, h)
        mid = mid.copy()
        mid[:, 1:] *= 0.9
        return mid, rad

    monkeypatch.setattr(Z.ArcVertices, "triangle", shrunk)
    monkeypatch.setattr(E.InertiaEnclosure, "fourier_sup", lambda self, a=None: None)
    enc2 = _gravity_enclosure(r)
    with pytest.raises(ArithmeticError, match="bug in lyapkit"):
        B.norm_search(enc2, B.gravity_boxes(enc2), 2000, 0.02)


def test_k_g_meets_the_issue_target_on_every_revolute_arm(tmp_path):
    """k_g within 25 % of the largest ||dg/dq||_2 seen (issue 15) on planar2, planar3, the PUMA and the UR5
    (within 0.2 %); the norm search, not the spectrum search, decides it."""
    for name in ("planar2", "planar3", "puma560", str(real_urdf_path("ur5"))):
        r = lk.load_robot(name)
        b = B.gravity_gradient_bounds(r)
        assert b["k_g_norm_complete"] and float(b["k_g"]) == float(b["k_g_norm"])
        assert b["k_g_seen"] <= float(b["k_g"]) <= 1.002 * b["k_g_seen"], name


def test_boxes_in_batches_give_the_same_bounds_and_too_many_vertices_fall_back(monkeypatch):
    """Taken one box at a time (VERTEX_BATCH below one box's 81 vertex matrices) the bounds are the same floats;
    with MAX_VERTICES below 81 no box gets a vertex bound (inf), and gravity_boxes falls back to the Taylor vertex
    bound (finite; on these boxes of half-width 0.3 it is looser)."""
    enc, C, H = _puma_boxes(9, 20, 0.3)
    t0, e0 = enc.arcs().vertex_norms(C, H)
    monkeypatch.setattr(Z, "VERTEX_BATCH", 50)
    t1, e1 = enc.arcs().vertex_norms(C, H)
    assert np.array_equal(t0, t1) and np.array_equal(e0, e1)
    monkeypatch.setattr(Z, "MAX_VERTICES", 80)
    t2, _ = enc.arcs().vertex_norms(C, H)
    assert np.all(np.isinf(t2))
    ub = B.gravity_boxes(enc)(C, H)[0]
    assert np.all(np.isfinite(ub)) and np.all(ub > t0)


def test_k_g_is_the_same_with_one_or_two_blas_threads(tmp_path):
    """The vertex bound picks t with LAPACK (the box's mean eigenvector, the redo's eigenvalues) and proves it with
    written-out Cholesky tests; t lies on a grid of 24-bit mantissas and k_g is rounded up to six digits, so the
    PUMA's k_g and the norm search's box count are the same exact numbers with 1 and 2 BLAS threads (new processes)."""
    import os
    import subprocess
    import sys

    code = ("import json, lyapkit as lk; from lyapkit.certify import norms; r = lk.load_robot('puma560'); "
            "b = norms.gravity_gradient_bounds(r); "
            "print(json.dumps([str(norms.gravity_gradient_k(r)[0]), str(b['k_g_norm']), b['k_g_norm_boxes']]))")
    outs = set()
    for threads in ("1", "2"):
        env = dict(os.environ, OPENBLAS_NUM_THREADS=threads, OMP_NUM_THREADS=threads, MKL_NUM_THREADS=threads,
                   LYAPKIT_CACHE_DIR=str(tmp_path / threads))  # each searches (a cached run re-verifies the leaves)
        outs.add(subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True,
                                env=env).stdout)
    assert len(outs) == 1, outs
