"""Review of the control-point bound of k_c (:func:`lyapkit.certify.norms._coriolis_arcs`) on the matrices it is used on:
the mean split's averaged matrices (three joints of degree two at most).

Checked against the compiled model only: the Christoffel coefficients of D averaged over joints J are the mean of the
model's C_i = C(q, e_i) over J (differentiation commutes with the mean, and the mean of a derivative in a joint of J is
0), exact on a grid of 3 points per joint of J (a trigonometric polynomial of degree at most 2 in each). Each check can
fail: a vertex tensor mis-indexed (C_i[k, j] read as C_j[k, i]) or a vertex norm scaled down by 2 % is caught by the
first (see the sensitivity tests), a re-check path that accepted a stored bound below a value attained would fail the
second and third.
"""

from __future__ import annotations

import itertools

import numpy as np
import pytest

import lyapkit as lk
from lyapkit.certify import norms as N
from lyapkit.certify.enclosure import InertiaEnclosure, enclosure
from lyapkit.certify.normsearch import check_norm_partition, norm_search


@pytest.fixture(autouse=True)
def _cache(tmp_path, monkeypatch):
    monkeypatch.setenv("LYAPKIT_CACHE_DIR", str(tmp_path / "cache"))


@pytest.fixture(scope="module")
def puma():
    r = lk.load_robot("puma560", symbolic=False)
    return r, enclosure(r)


def _averaged(robot, enc, joints):
    A, _ = N.mean_parts(robot, enc.Dp, joints)
    return InertiaEnclosure(robot, A, name="averaged")


def _coefficients(robot, Q):
    n, f = robot.n, robot.numeric()
    return np.stack([f.batch(Q, np.tile(np.eye(n)[i], (len(Q), 1)))["C"] for i in range(n)], axis=1)


def _mean_coefficients(robot, Q, joints):
    """The Christoffel coefficients of D averaged over ``joints`` at the rows of Q (S x i x k x j)."""
    acc = 0.0
    grid = list(itertools.product(*[np.arange(3) * 2 * np.pi / 3] * len(joints)))
    for g in grid:
        Q2 = Q.copy()
        Q2[:, joints] = g
        acc = acc + _coefficients(robot, Q2)
    return acc / len(grid)


def _stacks(C):
    """(||stack C_i||_2, ||stack C_i^T||_2) per state."""
    S, n = C.shape[0], C.shape[1]
    return (np.linalg.norm(C.reshape(S, n * n, n), 2, axis=(1, 2)),
            np.linalg.norm(np.swapaxes(C, 2, 3).reshape(S, n * n, n), 2, axis=(1, 2)))


def _adversarial_boxes(rng, d):
    """Boxes of half-widths near pi / 2 (weights barely positive), tiny, mixed, crossing +-pi, and ordinary."""
    C = rng.uniform(-np.pi, np.pi, (12, d))
    H = np.empty((12, d))
    H[0:2] = np.pi / 2 - 10.0 ** -rng.uniform(2, 12, (2, d))
    H[2:4] = 1e-7
    H[4:6] = rng.choice([1e-9, 0.3, 1.5], (2, d))
    C[6:8] = np.pi - 1e-3
    H[6:8] = rng.uniform(0.05, 0.6, (2, d))
    H[8:] = rng.uniform(0.05, 1.2, (4, d))
    C[11] = [-0.733, -1.606, 0.0][:d]  # about the maximiser of the averaged matrix's relaxation (q2, q3)
    return C, H


def _worst_ratio(robot, enc, joints, bound, rng, points=150):
    """max over boxes and both stacks of (largest sampled norm) / (the box's bound)."""
    d = len(enc.dims)
    C, H = _adversarial_boxes(rng, d)
    worst = 0.0
    for flip in (False, True):
        ub, _ = bound(C, H, np.full(len(C), flip))
        assert np.isfinite(ub).sum() >= len(C) - 2
        for b in np.flatnonzero(np.isfinite(ub)):
            Q = np.zeros((points, robot.n))
            u = rng.uniform(-1, 1, (points, d))
            u[:points // 3] = np.sign(u[:points // 3])  # corners
            Q[:, enc.dims] = C[b] + u * H[b]
            seen = _stacks(_mean_coefficients(robot, Q, joints))[int(flip)].max()
            worst = max(worst, seen / ub[b])
    return worst


@pytest.mark.parametrize("joints", [[4], [3, 4]])
def test_the_averaged_bound_holds_on_adversarial_boxes(puma, joints):
    """PUMA averaged over q5 (q2, q3, q4 left: 5^3 vertex matrices, the production case) and over q4, q5."""
    r, enc = puma
    encA = _averaged(r, enc, joints)
    bound = N._coriolis_arcs(encA)
    assert bound is not None
    assert _worst_ratio(r, encA, joints, bound, np.random.default_rng(7)) <= 1.0


@pytest.mark.parametrize("axes", [(0, 2, 1), (1, 2, 0)])
def test_a_misindexed_vertex_tensor_is_caught(puma, monkeypatch, axes):
    """Sensitivity of the check above: the vertex tensor [i, k, j] read with its axes permuted (k and j swapped, or
    cycled) gives a bound below values seen. (i and j swapped is no error: C_i[k, j] = C_j[k, i].)"""
    r, enc = puma
    joints = [3, 4]
    encA = _averaged(r, enc, joints)
    from lyapkit.certify.bezier import ArcVertices

    honest = ArcVertices.vertex_values
    n = r.n

    def swapped(self, C, H):
        out = honest(self, C, H)
        if self.matrix:
            return out
        res = []
        for got in out:
            if got is None:
                res.append(None)
                continue
            vals, err = got
            v = vals.reshape((n, n, n) + vals.shape[1:])
            res.append((np.transpose(v, axes + tuple(range(3, v.ndim))).reshape(vals.shape), err))
        return res

    monkeypatch.setattr(ArcVertices, "vertex_values", swapped)
    bound = N._coriolis_arcs(encA)
    assert _worst_ratio(r, encA, joints, bound, np.random.default_rng(7)) > 1.0


def test_a_vertex_norm_scaled_down_two_percent_is_caught(puma, monkeypatch):
    r, enc = puma
    joints = [3, 4]
    encA = _averaged(r, enc, joints)
    honest = N._gram_norms
    monkeypatch.setattr(N, "_gram_norms", lambda X: tuple(v * 0.98 for v in honest(X)))
    bound = N._coriolis_arcs(encA)
    assert _worst_ratio(r, encA, joints, bound, np.random.default_rng(7)) > 1.0


def test_the_recheck_path_never_returns_a_bound_below_a_value_seen(puma):
    """``enough`` just below the largest value sampled on a box about the maximiser: the cheap path must not prove it
    (the bound returned is the full one, above the value); well above it, it returns ``enough`` itself."""
    r, enc = puma
    joints = [3, 4]
    encA = _averaged(r, enc, joints)
    bound = N._coriolis_arcs(encA)
    rng = np.random.default_rng(3)
    C = np.array([[-0.733, -1.606]])
    for h in (1e-6, 0.02, 0.2):
        H = np.full((1, 2), h)
        Q = np.zeros((400, r.n))
        Q[:, encA.dims] = C[0] + rng.uniform(-1, 1, (400, 2)) * h
        seen = _stacks(_mean_coefficients(r, Q, joints))[0].max()
        full, _ = bound(C, H, np.zeros(1, bool))
        assert full[0] >= seen
        low, _ = bound(C, H, np.zeros(1, bool), float(seen) * (1 - 1e-9))
        assert low[0] >= seen
        high, _ = bound(C, H, np.zeros(1, bool), float(full[0]) * 1.01)
        assert high[0] == float(full[0]) * 1.01


def test_a_cached_averaged_partition_with_a_lowered_bound_is_refused(puma):
    """The PUMA's averaged search (over q4, q5, 2.0766 for 2.0700 sampled on a grid) re-verifies, and a stored bound
    just below the value sampled at the maximiser, on the same partition, is refused."""
    r, enc = puma
    joints = [3, 4]
    encA = _averaged(r, enc, joints)
    got = norm_search(encA, N.coriolis_boxes(encA), N.MEAN_SPLIT_BOXES, N.MEAN_SPLIT_TOL)
    Q = np.zeros((1, r.n))
    Q[0, encA.dims] = [-0.733, -1.606]
    seen = _stacks(_mean_coefficients(r, Q, joints))[0].max()
    assert seen <= float(got["bound"]) <= seen * 1.01
    ok, why = check_norm_partition(encA, N.coriolis_boxes(encA), got["bound"], got["partition"])
    assert ok is not None, why
    low = N.round_outward(N.flint.fmpq(*float(seen * (1 - 1e-7)).as_integer_ratio()), up=False)
    ok, why = check_norm_partition(encA, N.coriolis_boxes(encA), low, got["partition"])
    assert ok is None and "proves only" in why
