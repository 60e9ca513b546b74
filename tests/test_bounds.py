"""Certified inertia, Coriolis and gravity-gradient bounds are never violated.

The bounds are checked against dense random sampling of the configuration
space (vectorised float evaluation of the same model); a certified bound may
be loose, it may never be wrong.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
import sympy as sp

import lyapkit as lk
from lyapkit.certify.norms import robot_bounds
from lyapkit.errors import ModelError


def _sampler(robot):
    M = robot.D.subs(robot.params)
    return [[sp.lambdify(robot.q, M[i, j], "numpy") for j in range(robot.n)] for i in range(robot.n)]


def _configs(robot, m, rng):
    cols = []
    for b in robot.chain.bodies:
        if b.kind == "revolute":
            cols.append(rng.uniform(-np.pi, np.pi, m))
        else:
            cols.append(rng.uniform(float(b.limits[0]), float(b.limits[1]), m))
    return cols


@pytest.mark.parametrize("name, samples, boxes", [("planar2", 100_000, 3000), ("rp", 100_000, 3000),
                                                  ("planar3", 100_000, 200), ("puma560", 100_000, 60)])
def test_certified_inertia_bounds_hold_everywhere(name, samples, boxes):
    robot = lk.load_robot(name)
    b = robot_bounds(robot, max_boxes=boxes, samples=50)
    D = _sampler(robot)
    rng = np.random.default_rng(11)
    qs = _configs(robot, samples, rng)
    n = robot.n
    mats = np.empty((samples, n, n))
    for i in range(n):
        for j in range(n):
            mats[:, i, j] = np.broadcast_to(np.asarray(D[i][j](*qs), dtype=float), (samples,))
    ev = np.linalg.eigvalsh(mats)
    assert ev[:, 0].min() >= float(b["d_min"]) - 1e-12
    assert ev[:, -1].max() <= float(b["d_max"]) + 1e-12
    # what was seen while bounding is itself a sample of the same set
    assert float(b["d_min"]) <= b["d_min_seen"] and b["d_max_seen"] <= float(b["d_max"])
    assert float(b["k_c"]) >= b["k_c_seen"] and float(b["k_g"]) >= b["k_g_seen"]


def test_planar2_bounds_are_tight():
    b = robot_bounds(lk.load_robot("planar2"), samples=50)
    assert b["complete"]
    assert b["d_min_seen"] - float(b["d_min"]) <= 0.02 * b["d_min_seen"]
    assert float(b["d_max"]) - b["d_max_seen"] <= 0.02 * b["d_max_seen"]


def test_prismatic_joint_without_limits_is_refused(tmp_path):
    from lyapkit.models.library import builtin_path

    text = builtin_path("rp").read_text().replace("limits = [0.2, 1.0]\n", "")
    assert "[0.2, 1.0]" not in text
    path = tmp_path / "nolimits.toml"
    path.write_text(text)
    robot = lk.load_robot(str(path))
    with pytest.raises(ModelError, match="prismatic without valid limits"):
        robot_bounds(robot)


def test_structural_bound_makes_puma560_tight_below():
    """D = J + D_links with D_links >= 0: d_min >= min(Jm G^2), which for the PUMA is within 1 % of the sampled min."""
    from lyapkit.certify.bounds import inertia_bounds

    b = inertia_bounds(lk.load_robot("puma560"), max_boxes=20)
    assert 0 < float(b["d_min"]) <= b["d_min_seen"] <= 1.01 * float(b["d_min"])
    assert float(b["d_max"]) >= b["d_max_seen"]


def test_puma_k_c_is_searched_and_holds_at_random_states():
    """k_c on the PUMA comes from the branch and bound on sum_i C_i^T C_i, not the coefficient sum (11.2)."""
    from lyapkit.certify.norms import coriolis_bound, coriolis_k

    r = lk.load_robot("puma560")
    kc, seen = coriolis_k(r)
    assert seen is not None and float(kc) < 0.25 * math.sqrt(float(coriolis_bound(r)))
    rng = np.random.default_rng(5)
    Q, QD = rng.uniform(-math.pi, math.pi, (20000, 6)), rng.normal(size=(20000, 6))
    C = r.numeric().batch(Q, QD)["C"]
    ratio = np.linalg.norm(C, ord=2, axis=(1, 2)) / np.linalg.norm(QD, axis=1)
    assert ratio.max() <= float(kc)


def test_coriolis_seen_maximises_over_the_velocity():
    """k_c's sampled counterpart maximises ||C(q, qd)||_2 / ||qd|| over qd (issue 15: within 25 % of k_c on the PUMA).

    At random qd the PUMA's ratio is at most 1.41, which made k_c = 2.18 look 55 % loose; maximised over qd
    (alternating singular vectors) it reaches 1.8, and k_c is within 25 % of it. The value found is attained:
    it is never above k_c, and never below the ratio at the starting velocities.
    """
    from lyapkit.certify.norms import coriolis_k, coriolis_seen

    r = lk.load_robot("puma560")
    kc, _ = coriolis_k(r)
    rng = np.random.default_rng(2)
    Q, QD = rng.uniform(-math.pi, math.pi, (300, 6)), rng.normal(size=(300, 6))
    at_start = np.linalg.norm(r.numeric().batch(Q, QD)["C"], ord=2, axis=(1, 2)) / np.linalg.norm(QD, axis=1)
    seen = coriolis_seen(r, Q, QD, rng)
    assert at_start.max() <= seen <= float(kc)
    assert float(kc) <= 1.25 * seen
    # the maximiser is a real velocity: evaluating C there gives the value back
    planar = lk.load_robot("planar2")
    q = np.array([[0.3, -1.1]])
    s = coriolis_seen(planar, q, np.array([[1.0, 0.0]]), rng)
    grid = np.linspace(0, math.pi, 2001)
    dirs = np.stack([np.cos(grid), np.sin(grid)], axis=1)
    C = planar.numeric().batch(np.repeat(q, len(grid), axis=0), dirs)["C"]
    assert abs(np.linalg.norm(C, ord=2, axis=(1, 2)).max() - s) < 1e-5


def test_the_k_c_seen_search_is_attained_and_stays_in_the_domain(monkeypatch):
    """coriolis_seen_search looks only at configurations of the certified domain (rp's prismatic joint within its
    limits, though its steps would leave them), and what it returns is a value it computed at one of them."""
    from lyapkit.certify import norms as N
    from lyapkit.certify import seen as S

    robot = lk.load_robot("rp")
    (lo, hi) = [float(x) for x in robot.chain.bodies[1].limits]
    looked, real = [], S._coriolis_values

    def spy(f, n, Q, QD, rng, starts, steps):
        out = real(f, n, Q, QD, rng, starts, steps)
        looked.append((Q.copy(), out))
        return out

    monkeypatch.setattr(S, "_coriolis_values", spy)
    seen = N.coriolis_seen_search(robot, np.random.default_rng(0), 64)
    Q = np.concatenate([q for q, _ in looked])
    assert Q[:, 1].min() >= lo and Q[:, 1].max() <= hi and Q[:, 1].max() - Q[:, 1].min() > 0.5 * (hi - lo)
    assert seen in {float(v) for _, out in looked for v in out}
    assert seen <= float(N.coriolis_k(robot)[0])


def test_the_k_c_seen_search_beats_random_sampling():
    """The local search from the best of 500 configurations finds more than the full maximisation over qd at
    4,000 random ones (on the PUMA: 1.851 against 1.832), never more than k_c, the same on every run."""
    from lyapkit.certify.norms import coriolis_k, coriolis_seen, coriolis_seen_search

    r = lk.load_robot("puma560")
    rng = np.random.default_rng(5)
    Q = rng.uniform(-math.pi, math.pi, (4000, 6))
    plain = coriolis_seen(r, Q, rng.normal(size=Q.shape), rng)
    found = coriolis_seen_search(r, np.random.default_rng(0))
    assert plain < found <= float(coriolis_k(r)[0])
    assert found == coriolis_seen_search(r, np.random.default_rng(0))
