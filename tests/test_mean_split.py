"""The mean split of k_c (issue 15): D = A + B with A the mean of D over the last joints (a light tip), so
||C|| <= ||C_A|| + ||C_B||, A's norm search over fewer joints and B bounded by its own Fourier caps.

Checked independently of the polynomial code: the mean is the average of the compiled D over a grid of the
averaged joints (exact for D's frequencies, at most 2 per joint, on 8 points), C_A the same average of the compiled C
(the Christoffel form commutes with the average), C_B = C - C_A; each bound must hold at random states. A dropped
rest is caught by those samples; a wrong mean cannot make the bound false (B is bounded by its own series).
"""

from __future__ import annotations

import itertools
import math
from pathlib import Path

import flint
import numpy as np
import pytest

import lyapkit as lk
from lyapkit.algebra import TrigRing
from lyapkit.certify import norms as N
from lyapkit.certify.enclosure import enclosure

ERD = Path("/work/venv/lib/python3.11/site-packages/cmeel.prefix/share/example-robot-data/robots")
if not ERD.is_dir():
    import sys

    ERD = next((Path(p) / "cmeel.prefix/share/example-robot-data/robots" for p in sys.path
                if (Path(p) / "cmeel.prefix/share/example-robot-data/robots").is_dir()), ERD)
UR5 = ERD / "ur_description/urdf/ur5_robot.urdf"
needs_erd = pytest.mark.skipif(not UR5.is_file(), reason="example-robot-data not installed")


@pytest.fixture(autouse=True)
def _cache(tmp_path, monkeypatch):
    monkeypatch.setenv("LYAPKIT_CACHE_DIR", str(tmp_path / "cache"))


def _grid_mean(robot, Q, joints, key, qd=None, points=8):
    """The average of the compiled model's ``key`` ("D" or "C") over q_k in a uniform grid of ``points`` angles for
    every k in ``joints``, at each row of Q."""
    f, grid = robot.numeric(), [2 * math.pi * t / points for t in range(points)]
    total = 0.0
    for values in itertools.product(grid, repeat=len(joints)):
        P = Q.copy()
        P[:, joints] = values
        total = total + f.batch(P, qd)[key]
    return total / points ** len(joints)


def _relax(C):
    """min(sqrt lambda_max sum_i C_i^T C_i, sqrt lambda_max sum_i C_i C_i^T) per state (C: S x i x k x j), what the
    k_c searches bound."""
    M1 = np.einsum("sikj,sikl->sjl", C, C)
    M2 = np.einsum("sijk,silk->sjl", C, C)
    return np.sqrt(np.minimum(np.linalg.eigvalsh(M1)[:, -1], np.linalg.eigvalsh(M2)[:, -1]))


def _coefficients(robot, Q, joints=None):
    """C_i(q) = C(q, e_i) (S x i x k x j), or with ``joints`` their average over those joints (C_A)."""
    n, S = robot.n, len(Q)
    f = robot.numeric()
    out = []
    for i in range(n):
        qd = np.tile(np.eye(n)[i], (S, 1))
        out.append(f.batch(Q, qd)["C"] if joints is None else _grid_mean(robot, Q, joints, "C", qd))
    return np.stack(out, axis=1)


def test_the_mean_is_the_average_over_the_circle():
    R = TrigRing(["revolute"] * 2, [])
    c1, s1, c2, s2 = R.cos(0), R.sin(0), R.cos(1), R.sin(1)
    p = R.reduce(5 * c1 ** 4 + 2 * s1 ** 2 * c2 + 7 * c1 * s1 + 3 * s1 * c1 ** 2 * s2 + 1)
    assert R.mean(p, [0]) == R.reduce(5 * R.const(3) / 8 + c2 + 1)  # mean c^4 = 3/8, s^2 = 1/2, the odd ones 0
    assert R.mean(p, [0, 1]) == R.const(5 * 3) / 8 + 1
    r = lk.load_robot("puma560", symbolic=False)
    D = [[p for p in row] for row in enclosure(r).Dp]
    A, B = N.mean_parts(r, D, [3, 4])
    rng = np.random.default_rng(0)
    Q = rng.uniform(-math.pi, math.pi, (40, 6))
    want = _grid_mean(r, Q, [3, 4], "D")
    got = np.array([[[float(r.ring.evaluate(A[a][b], q=[(math.cos(x), math.sin(x)) for x in q])) for b in range(6)]
                     for a in range(6)] for q in Q[:8]])
    assert np.allclose(got, want[:8], rtol=1e-9, atol=1e-12)
    for a in range(6):
        for b in range(6):
            assert A[a][b] + B[a][b] == D[a][b]
            assert r.ring.mean(B[a][b], [3, 4]).is_zero()
            for k in (3, 4):
                assert r.ring.diff(A[a][b], k).is_zero()
    with pytest.raises(lk.errors.ModelError):
        lk.load_robot("rp").ring.mean(lk.load_robot("rp").ring.one, [1])


def _check_split(robot, samples, seed):
    enc = enclosure(robot)
    kc, _ = N.coriolis_k(robot)
    got = N._mean_split_coriolis(robot, enc, kc, None)
    assert got is not None and got["bound"] == kc
    joints = list(got["joints"])
    rng = np.random.default_rng(seed)
    Q = rng.uniform(-math.pi, math.pi, (samples, robot.n))
    C, CA = _coefficients(robot, Q), _coefficients(robot, Q, joints)
    return got, _relax(C).max(), _relax(CA).max(), _relax(C - CA).max()


def test_the_puma_split_holds_at_random_states():
    """The PUMA: D averaged over q4, q5 (a function of q2, q3), the rest bounded by 0.0202; k_c 2.14 -> 2.10."""
    r = lk.load_robot("puma560", symbolic=False)
    got, whole, a, b = _check_split(r, 400, 1)
    assert got["joints"] == [3, 4]
    assert b <= float(got["rest"]) and a <= float(got["search"]["bound"]) and whole <= float(got["bound"])
    assert float(got["bound"]) <= 2.1007 and float(got["rest"]) <= 0.021
    assert "averaged over q4, q5" in N.coriolis_proof(r)[1]


@needs_erd
def test_the_ur5_split_holds_at_random_states():
    """The UR5: D averaged over q5, q6 (a function of q2, q3, q4; wrist_3 is the only body that moves with them),
    the rest bounded by 0.159 (seen 0.145 at 200,000 states); k_c 3.32 -> 3.1898, within 25 % of the 2.5547 seen."""
    r = lk.load_robot(str(UR5))
    got, whole, a, b = _check_split(r, 300, 2)
    assert got["joints"] == [4, 5]
    assert b <= float(got["rest"]) <= 0.16 and a <= float(got["search"]["bound"]) and whole <= float(got["bound"])
    assert float(got["bound"]) <= 3.19
    # issue 15's target, k_c within 25 % of the sampled maximum (was a strict xfail in test_coriolis_bounds.py:
    # 3.32 against 2.555, 30 %)
    seen = N.coriolis_seen_search(r, np.random.default_rng(0))
    assert seen >= 2.55 and float(got["bound"]) <= 1.25 * seen


def test_a_dropped_rest_is_caught_by_the_samples(monkeypatch):
    """Were B's caps zero (its terms dropped), the rest would be 0 and the samples of C_B catch it."""
    real = N._christoffel_sup

    def dropped(enc, moving=None):
        out = real(enc, moving)
        return out * 0 if enc.name.startswith("D(q) minus") else out

    monkeypatch.setattr(N, "_christoffel_sup", dropped)
    r = lk.load_robot("puma560", symbolic=False)
    got, _, _, b = _check_split(r, 200, 3)
    assert float(got["rest"]) < 1e-100 and b > float(got["rest"])


def test_a_wrong_mean_cannot_make_the_bound_false(monkeypatch):
    """A is any matrix: B = D - A exactly and is bounded by its own series, so a wrong mean (here half of it) gives a
    looser bound (or none better than the whole search's), never a false one."""
    r0 = lk.load_robot("puma560", symbolic=False)
    honest = N._mean_split_coriolis(r0, enclosure(r0), N.coriolis_k(r0)[0], None)["bound"]
    real = TrigRing.mean
    monkeypatch.setattr(TrigRing, "mean", lambda self, p, joints: real(self, p, joints) * flint.fmpq(1, 2))
    r = lk.load_robot("puma560", symbolic=False)
    enc = enclosure(r)
    got = N._mean_split_coriolis(r, enc, N.coriolis_k(r)[0], None)
    rng = np.random.default_rng(4)
    whole = _relax(_coefficients(r, rng.uniform(-math.pi, math.pi, (300, 6)))).max()
    assert got is None or (float(got["bound"]) >= whole and got["bound"] > honest)


@needs_erd
def test_the_split_is_not_tried_where_the_mean_keeps_too_many_joints(monkeypatch):
    """Where every mean leaves more than MEAN_SPLIT_DIMS joints no search runs (the Panda's q7 alone: its mean leaves
    five)."""
    monkeypatch.setattr(N, "MEAN_SPLIT_DIMS", 1)
    searched = []
    monkeypatch.setattr(N, "cached_norm_search", lambda *a, **k: searched.append(a) or None)
    r = lk.load_robot(str(UR5))
    assert N._mean_split_coriolis(r, enclosure(r), 3.32, None) is None and not searched


def test_without_a_light_tip_the_most_joints_are_averaged(monkeypatch):
    """Where no rest is within MEAN_SPLIT_SHARE of the k_c before (the 7-joint Panda's, whose lightest useful one is
    7.27 against 15.9), the most joints whose rest's guess is below it are averaged, and the bound must still hold;
    where no guess is below it, nothing is searched. Forced on the PUMA by a share of 0: its q3, q4, q5 (B's caps
    1.17), then with a k_c before of 1.0 only q4, q5 (0.0201), and with 0.01 none."""
    monkeypatch.setattr(N, "MEAN_SPLIT_SHARE", 0.0)
    r = lk.load_robot("puma560", symbolic=False)
    enc = enclosure(r)
    got = N._mean_split_coriolis(r, enc, flint.fmpq(22, 10), None)
    assert got["joints"] == [2, 3, 4] and 1.1 < float(got["rest"]) < 1.2
    rng = np.random.default_rng(7)
    Q = rng.uniform(-math.pi, math.pi, (300, 6))
    C, CA = _coefficients(r, Q), _coefficients(r, Q, [2, 3, 4])
    assert _relax(C - CA).max() <= float(got["rest"]) and _relax(CA).max() <= float(got["search"]["bound"])
    assert _relax(C).max() <= float(got["bound"])
    assert N._mean_split_coriolis(r, enc, flint.fmpq(1), None)["joints"] == [3, 4]
    searched = []
    monkeypatch.setattr(N, "cached_norm_search", lambda *a, **k: searched.append(a) or None)
    assert N._mean_split_coriolis(r, enc, flint.fmpq(1, 100), None) is None and not searched


def test_a_split_that_is_not_tighter_is_not_kept(monkeypatch):
    """The PUMA with a share of 0: its split over q3, q4, q5 (2.42: 1.25 for the mean, 1.17 for the rest) is looser than the whole search's 2.14, so
    k_c and its proof are the whole search's."""
    monkeypatch.setattr(N, "MEAN_SPLIT_SHARE", 0.0)
    r = lk.load_robot("puma560", symbolic=False)
    kc, how = N.coriolis_proof(r)
    assert float(kc) == pytest.approx(2.14296, abs=1e-5) and "averaged" not in how


@pytest.mark.parametrize("joint", [-1, 2, 1.0, True, "0"])
def test_the_mean_over_a_joint_that_is_not_one_is_refused(joint):
    R = TrigRing(["revolute"] * 2, [])
    with pytest.raises(lk.errors.ModelError, match="joint index"):
        R.mean(R.cos(0), [joint])
    assert R.mean(R.cos(1), [np.int64(1)]).is_zero()
