"""k_g and k_c of arms with prismatic joints, split (lyapkit.certify.norms.prismatic_parts): M = A + B with A the
matrix at the prismatic joints' zero (revolute joints only, so the Fourier and vertex bounds of the norm searches
apply) and B the prismatic terms, bounded by coefficient sums over the limits; ||M|| <= sup ||A|| + sup ||B||.

The stock 9-joint panda.urdf (fingers of 15 g) went from k_c 72.2 and k_g 198 to 19.0 and 74.1 (seen 2.80 and
69.3), and k_c to 13.54 with the mean split of the revolute part. Checked here on a 3-joint arm with a prismatic tip: the parts add up exactly, the bounds hold at random
states within the limits, a light tip skips the whole matrix's search and a heavy one keeps the smaller bound,
and a sabotaged rest (taken as 0) is caught by the samples."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

import lyapkit as lk
from lyapkit.certify import norms as N
from lyapkit.certify.enclosure import _dims, numeric_polys
from conftest import states_within_limits
from test_kinetic_tips import _gripper


def _kg_seen(robot, Q, h=1e-6):
    """The largest ||dg/dq||_2 at the rows of Q, by central differences of the compiled g."""
    f = robot.numeric()
    cols = []
    for k in range(robot.n):
        E = np.zeros_like(Q)
        E[:, k] = h
        cols.append((f.batch(Q + E)["g"] - f.batch(Q - E)["g"]) / (2 * h))
    J = np.stack(cols, axis=2)
    return float(np.linalg.norm(J, 2, axis=(1, 2)).max())


def _gravity_gradient(robot):
    R = robot.ring
    g = numeric_polys(robot, robot.g_poly)
    return [[R.diff(g[a], k) for k in range(robot.n)] for a in range(robot.n)]


@pytest.mark.parametrize("light", [False, True])
def test_the_parts_add_up_and_split_the_prismatic_terms(light):
    robot = _light() if light else _gripper("split", tip_mass=1)
    for M in ([numeric_polys(robot, row) for row in robot.D_poly], _gravity_gradient(robot)):
        A, B, xmax = N.prismatic_parts(robot, M)
        names = robot.ring.ctx.names()
        p = names.index("p3")
        for row, arow, brow in zip(M, A, B):
            for m, a, b in zip(row, arow, brow):
                assert m == a + b
                assert a.is_zero() or a.degrees()[p] == 0
                assert all(mono[p] > 0 for mono in b.monoms())
        assert 2 not in _dims(robot, [a for row in A for a in row]) and xmax[2] == 1
    planar = lk.load_robot("planar2")
    assert N.prismatic_parts(planar, [numeric_polys(planar, row) for row in planar.D_poly]) is None


@pytest.mark.parametrize("tip_mass, skips", [(1, False), ("1/100", True)])
def test_split_bounds_hold_and_the_whole_search_runs_only_when_it_can_help(tip_mass, skips):
    robot = _gripper("gripper_split", tip_mass=1) if tip_mass == 1 else _light()
    b = N.gravity_gradient_bounds(robot)
    assert b["k_g_split"] is not None and b["k_g_split_small"] == skips
    assert ("k_g_norm" in b) == (not skips)  # the whole matrix's search only where the rest is not small
    assert b["k_g"] == min([b["k_g_split"]] + ([b["k_g_norm"]] if not skips and b["k_g_norm"] is not None else [])
                           + [max(abs(b["d_min"]), abs(b["d_max"]))])
    kc, _ = N.coriolis_k(robot)
    Q, rng = states_within_limits(robot, 4000, 1)
    assert float(N.gravity_gradient_k(robot)[0]) >= _kg_seen(robot, Q) * (1 - 1e-6)
    assert float(kc) >= N.coriolis_seen(robot, Q, rng.normal(size=Q.shape), rng) * (1 - 1e-9)


def _light():
    """The gripper with a tip of 1/100 the mass (the Panda's fingers are 15 g on a 17 kg arm)."""
    import sympy as sp

    from lyapkit.dynamics import derive_dynamics
    from lyapkit.models.dh import DHRow, chain_from_dh
    from test_kinetic_tips import _link

    m = sp.Rational(1, 100)
    tip = DHRow(kind="prismatic", mass=m, com=sp.Matrix([0, 0, sp.Rational(1, 5)]),
                inertia=sp.diag(*[m / 50] * 3), limits=(sp.Integer(-1), sp.Integer(1)))
    rows = [_link(0, 3, [sp.Rational(1, 10)] * 3), _link(1, 2, [sp.Rational(1, 20), sp.Rational(1, 6), sp.Rational(1, 6)]),
            tip]
    return derive_dynamics(chain_from_dh("light_tip", rows, gravity=sp.Matrix([0, 0, sp.Rational(-981, 100)])))


def test_a_rest_taken_as_zero_is_caught_by_the_samples(monkeypatch, tmp_path):
    """The check can fail: with the prismatic terms dropped from the split (B taken as 0, so the whole matrix's
    search is skipped), the heavy tip's split k_g and k_c fall below values seen at random states."""
    robot = _gripper("gripper_sabotaged", tip_mass=1)
    honest = N.prismatic_parts

    def without_rest(robot, matrix):
        A, B, xmax = honest(robot, matrix)
        return A, [[p - p for p in row] for row in B], xmax

    monkeypatch.setattr(N, "prismatic_parts", without_rest)
    monkeypatch.setattr(N, "CORIOLIS_TERMS", 0)  # no polynomial-matrix search of k_c beside the split
    monkeypatch.setenv("LYAPKIT_CACHE_DIR", str(tmp_path))
    b = N.gravity_gradient_bounds(robot)
    assert b["k_g_split_small"] and "k_g_norm" not in b
    Q, rng = states_within_limits(robot, 4000, 2)
    assert float(b["k_g_split"]) < _kg_seen(robot, Q)
    kc, _ = N.coriolis_k(robot)
    assert float(kc) < float(N.round_outward(N.sqrt_up(N.coriolis_bound(robot)), up=True))  # the split decided
    assert float(kc) < N.coriolis_seen(robot, Q, rng.normal(size=Q.shape), rng)


_FINGER = """
[[joint]]
type = "prismatic"
mass = 0.02
com = [0, 0, 0.01]
inertia = [2e-6, 2e-6, 1e-6, 0, 0, 0]
limits = [0, 0.04]
"""


def _finger_puma(tmp_path, monkeypatch, arc_vertices):
    """The PUMA with the 20 g finger, in a fresh cache, with ARC_VERTICES set for the test."""
    monkeypatch.setenv("LYAPKIT_CACHE_DIR", str(tmp_path / "cache"))
    monkeypatch.setattr(N, "ARC_VERTICES", arc_vertices)
    src = (Path(lk.__file__).parent / "models/robots/puma560.toml").read_text()
    path = tmp_path / "puma560-finger.toml"
    path.write_text(src.replace('name = "puma560"', 'name = "puma560-finger"') + _FINGER)
    robot = lk.load_robot(str(path))
    return robot


def _holds_at_random_states(robot, kc):
    Q, rng = states_within_limits(robot, 4000, 2)
    assert float(kc) >= N.coriolis_seen(robot, Q, rng.normal(size=Q.shape), rng) * (1 - 1e-9)


def test_the_mean_split_goes_on_with_the_revolute_part(tmp_path, monkeypatch):
    """The PUMA with a 20 g finger (a prismatic joint after q6, like the stock Panda's): the revolute part of the
    prismatic split (D at the finger's zero) gets the mean split of a light tip too, its wrist q4, q5 averaged:
    k_c 2.534 (the prismatic split alone) -> 2.485, the three parts adding up, and it holds at random states within
    the limits (about 1.86 seen). The revolute part's whole search has four joints, more vertex matrices than
    ARC_VERTICES allows, so it has the Taylor forms only (set here too); with the control-point bound it is 2.466,
    tighter than the mean split's 2.481 (test_the_control_point_bound_tightens_the_prismatic_split)."""
    robot = _finger_puma(tmp_path, monkeypatch, arc_vertices=0)
    split = N._split_coriolis(robot, None)
    mean = N._mean_split_coriolis(robot, split["enc"], split["search"]["bound"], None)
    kc, how = N.coriolis_proof(robot)
    assert mean["joints"] == [3, 4] and kc < split["bound"] and float(kc) < 2.49
    assert kc == N.round_outward(mean["bound"] + split["rest"], up=True, digits=N.TARGET_DIGITS)
    assert "with the prismatic joints at 0, averaged over q4, q5" in how and "terms of the prismatic joints" in how
    _holds_at_random_states(robot, kc)


def test_the_control_point_bound_tightens_the_prismatic_split(tmp_path, monkeypatch):
    """The same PUMA with a finger and the control-point bound of k_c (its four revolute joints: 5^4 vertex matrices
    a box): the search of the revolute part ends at 2.124 (2.19 with the Taylor forms alone), so the prismatic split
    alone, 2.466, is tighter than its mean split (2.139 + 0.342) and is what k_c says; it holds at random states. (Not
    the default: the four joints' 5^4 vertex matrices a box are above ARC_VERTICES.)"""
    robot = _finger_puma(tmp_path, monkeypatch, arc_vertices=625)
    split = N._split_coriolis(robot, None)
    kc, how = N.coriolis_proof(robot)
    assert kc == split["bound"] and float(kc) < 2.47 and "averaged" not in how
    _holds_at_random_states(robot, kc)
