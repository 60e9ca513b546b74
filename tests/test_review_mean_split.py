"""Adversarial review of the mean split of k_c (f596958): D = A + B with A the mean of D over its last joints
(TrigRing.mean, norms.mean_parts), ||C|| <= ||C_A|| + ||C_B||, A by a cached norm search, B by its own Fourier caps
(norms._christoffel_sup, norms._cap_norm).

Attacked: the mean against numeric averages of random, unreduced polynomials (high powers, several joints, a
prismatic variable, symbolic parameters); the Fourier caps of B-like matrices whose terms are all at high
frequency (their sups are known exactly); _cap_norm against matrices within its caps; B's caps against the PUMA's
B sampled; the guess of ``moving=`` (it only picks k); edited, swapped and foreign cache entries of A's search;
a first run against a cached one; an edited UR5 (asymmetric, heavier wrist_3). Ground truth is the compiled model
(robot.numeric()) and dense sampling, never the code under review. Everything held; the one traceback found is in
the shared norm search (masses of 1e200 on a three-link arm: LAPACK did not converge on overflowed matrices), fixed
in norms._lambda_max_upper / _top_eigenvalues.
"""

from __future__ import annotations

import glob
import itertools
import json
import math
import os
import shutil

import flint
import numpy as np
import pytest
import sympy as sp

import lyapkit as lk
from lyapkit.algebra import TrigRing
from lyapkit.certify import norms as N
from lyapkit.certify.enclosure import InertiaEnclosure, enclosure
from lyapkit.certify.polyeval import PolyArray
from lyapkit.dynamics import derive_dynamics
from lyapkit.models.dh import DHRow, chain_from_dh
from conftest import robots_dir

Q_ = flint.fmpq


def _coefficients(robot, Q):
    """C_i(q) = C(q, e_i) from the compiled model (S x i x k x j)."""
    f, n, S = robot.numeric(), robot.n, len(Q)
    return np.stack([f.batch(Q, np.tile(np.eye(n)[i], (S, 1)))["C"] for i in range(n)], axis=1)


def _relax(C):
    """min(sqrt lambda_max sum_i C_i^T C_i, sqrt lambda_max sum_i C_i C_i^T) per state (C: S x i x k x j)."""
    M1 = np.einsum("sikj,sikl->sjl", C, C)
    M2 = np.einsum("sijk,silk->sjl", C, C)
    return np.sqrt(np.maximum(np.minimum(np.linalg.eigvalsh(M1)[:, -1], np.linalg.eigvalsh(M2)[:, -1]), 0))


def _ring_points(R, Q):
    """The ring's inputs (cos, sin of the angles) at the rows of Q, other variables 0."""
    names = R.ctx.names()
    X = np.zeros((len(Q), len(names)))
    for i in range(Q.shape[1]):
        if f"c{i + 1}" in names:
            X[:, names.index(f"c{i + 1}")] = np.cos(Q[:, i])
            X[:, names.index(f"s{i + 1}")] = np.sin(Q[:, i])
    return X


def _christoffel_values(robot, M, Q):
    """The Christoffel coefficients of the polynomial matrix M at the rows of Q (S x i x k x j), in floats."""
    n, R = len(M), robot.ring
    G = N._christoffel_polys(R, M)
    flat = [G[i][k][j] for i in range(n) for k in range(n) for j in range(n)]
    vals, _ = PolyArray(flat, len(R.ctx.names())).evaluate(_ring_points(R, Q), 0.0)
    return vals.reshape(len(Q), n, n, n)


# -- TrigRing.mean -----------------------------------------------------------------------------------------------

def test_the_mean_is_the_numeric_average_of_random_unreduced_polynomials():
    """Random polynomials with powers up to c^5 s^5 per joint (not reduced), a prismatic variable, symbolic
    parameters and a velocity, averaged over random subsets of three revolute joints: the mean agrees with the
    average on a grid of 16 angles per joint (exact for degree < 16) and no longer depends on those joints."""
    a, b = sp.symbols("a b")
    R = TrigRing(["revolute", "prismatic", "revolute", "revolute"], [a, b])
    gens = [R.cos(0), R.sin(0), R.var(1), R.cos(2), R.sin(2), R.cos(3), R.sin(3), R.gen(a), R.gen(b), R.qd_(0)]
    names = R.ctx.names()
    rng = np.random.default_rng(7)
    grid = [2 * math.pi * t / 16 for t in range(16)]
    for _ in range(25):
        p = R.zero
        for _ in range(8):
            m = R.const(int(rng.integers(-5, 6))) / int(rng.integers(1, 4))
            for g in gens:
                m = m * g ** (int(rng.integers(0, 6)) if rng.random() < 0.4 else 0)
            p = p + m
        joints = [j for j in (0, 2, 3) if rng.random() < 0.6] or [3]
        mp = R.mean(p, joints)
        other = dict(zip(["p2", "_p0", "_p1", "qd1"], rng.normal(size=4)))
        angles = rng.uniform(-3, 3, 3)

        def value(poly, q):
            point = {"c1": math.cos(q[0]), "s1": math.sin(q[0]), "c3": math.cos(q[1]), "s3": math.sin(q[1]),
                     "c4": math.cos(q[2]), "s4": math.sin(q[2]), **other}
            return float(poly(*[Q_(*float(point.get(nm, 0.25)).as_integer_ratio()) for nm in names]))

        pts = list(itertools.product(*[grid if j in joints else [angles[i]] for i, j in enumerate((0, 2, 3))]))
        want = sum(value(p, q) for q in pts) / len(pts)
        assert value(mp, angles) == pytest.approx(want, rel=1e-9, abs=1e-9 * (1 + abs(want)))
        assert all(R.diff(mp, j).is_zero() for j in joints)
        assert R.mean(R.reduce(p), joints) == mp  # unreduced and reduced input agree


def test_the_mean_over_a_prismatic_joint_is_refused():
    R = TrigRing(["revolute", "prismatic"], [])
    with pytest.raises(lk.errors.ModelError, match="not revolute"):
        R.mean(R.var(1) * R.cos(0), [0, 1])
    assert R.mean(R.var(1) * R.cos(0) ** 2, [0]) == R.var(1) / 2  # the prismatic variable is a coefficient


# -- B's bound: the Fourier caps and _cap_norm ---------------------------------------------------------------------

def test_the_fourier_caps_of_high_frequency_terms_are_above_their_sups_and_tight():
    """A matrix whose terms are all at high frequency (cos 5q2 cos 3q3, sin 4q3, a huge and a tiny coefficient):
    C_2[1, 1] = -(5/2) 1000 sin 5q2 cos 3q3 (sup 2500) and C_3[1, 2] = 2e-3 cos 4q3 (sup 2e-3); every cap is at least
    the entry's sampled sup and those two within 1e-7 of the exact ones."""
    r = lk.load_robot("planar3", symbolic=False)
    R, q = r.ring, r.ring.q
    M = [[R.from_expr(1000 * sp.cos(5 * q[1]) * sp.cos(3 * q[2])), R.from_expr(sp.Rational(1, 1000) * sp.sin(4 * q[2])),
          R.zero], [None, R.from_expr(sp.cos(2 * q[1] - q[2]) / 7), R.zero], [R.zero, R.zero, R.zero]]
    M[1][0] = M[0][1]
    U = N._christoffel_sup(InertiaEnclosure(r, M, name="review high frequencies"))
    assert U[1, 0, 0] >= 2500 and U[1, 0, 0] <= 2500 * (1 + 1e-7)
    assert U[2, 0, 1] >= 2e-3 and U[2, 0, 1] <= 2e-3 * (1 + 1e-7)
    rng = np.random.default_rng(3)
    Qs = rng.uniform(-math.pi, math.pi, (20000, 3))
    assert np.all(np.abs(_christoffel_values(r, M, Qs)).max(axis=0) <= U)


def test_cap_norm_bounds_the_relaxation_of_every_matrix_within_its_caps():
    """_cap_norm(U) >= min(sqrt rho(sum_i U_i^T U_i), sqrt rho(sum_i U_i U_i^T)), attained by X = U, and >= the
    relaxation of any X with |X| <= U entrywise (random signs and shrinks); it is within 1e-6 of the first."""
    rng = np.random.default_rng(5)
    for n in (2, 3, 6):
        for _ in range(10):
            U = np.abs(rng.normal(size=(n, n, n))) * rng.choice([1e-6, 1.0, 1e3])
            U[rng.random(U.shape) < 0.3] = 0
            cap = N._cap_norm(U)
            X = U[None] * rng.uniform(-1, 1, (500, n, n, n))
            X[0] = U
            assert np.all(_relax(X) <= cap)
            assert cap <= _relax(U[None])[0] * (1 + 1e-6) + 1e-300


# -- the PUMA, whose k_c the split decides ------------------------------------------------------------------------

@pytest.fixture(scope="module")
def puma_first(tmp_path_factory):
    """The PUMA's first run in a cache of its own: (cache dir, k_c, how, the record of the split)."""
    cache = tmp_path_factory.mktemp("review-mean-puma")
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("LYAPKIT_CACHE_DIR", str(cache))
        r = lk.load_robot("puma560", symbolic=False)
        kc, how = N.coriolis_proof(r)
        got = N._mean_split_coriolis(r, enclosure(r), kc, None)
    return cache, kc, how, got, r


def test_the_puma_k_c_and_its_parts_are_above_what_is_attained(puma_first):
    """k_c (the split: A over q2, q3 plus B) against the seen search and dense samples of ||C|| / ||qd|| and of the
    relaxation; A's bound against the relaxation of C - C_B; B's caps entry by entry against B's Christoffel
    coefficients sampled, and its rest against their relaxation."""
    _, kc, how, got, r = puma_first
    assert "averaged over q4, q5" in how and got["bound"] == kc and got["joints"] == [3, 4]
    rng = np.random.default_rng(11)
    seen = N.coriolis_seen_search(r, rng, 2000)
    Qs = rng.uniform(-math.pi, math.pi, (6000, 6))
    dense = N.coriolis_seen(r, Qs, rng.normal(size=Qs.shape), rng, starts=2, steps=10)
    C = _coefficients(r, Qs)
    assert max(seen, dense, _relax(C).max()) <= float(kc)
    A, B = N.mean_parts(r, enclosure(r).Dp, got["joints"])
    CB = _christoffel_values(r, B, Qs)
    assert np.abs(C - CB - _christoffel_values(r, A, Qs)).max() <= 1e-9  # C = C_A + C_B, against the compiled C
    UB = N._christoffel_sup(InertiaEnclosure(r, B, name="review B"))
    assert np.all(np.abs(CB).max(axis=0) <= UB)
    assert _relax(CB).max() <= float(got["rest"]) and _relax(C - CB).max() <= float(got["search"]["bound"])


def test_the_guess_of_moving_decides_no_certified_number(puma_first, tmp_path, monkeypatch):
    """``moving=`` only picks k. A guess of 0 for B (so the largest k, q3-q5, is taken: the PUMA's D does not depend on
    q6) still gives a true bound, B's rest (1.17) from its own series; an infinite guess turns the split off."""
    _, kc, _, _, r = puma_first
    monkeypatch.setenv("LYAPKIT_CACHE_DIR", str(tmp_path))
    real = N._christoffel_sup
    monkeypatch.setattr(N, "_christoffel_sup", lambda enc, moving=None: real(enc) if moving is None
                        else real(enc, moving) * 0)
    got = N._mean_split_coriolis(r, enclosure(r), Q_(10 ** 6), None)
    assert got is not None and got["joints"] == [2, 3, 4] and got["rest"] > 1
    rng = np.random.default_rng(12)
    Qs = rng.uniform(-math.pi, math.pi, (4000, 6))
    A, B = N.mean_parts(r, enclosure(r).Dp, [2, 3, 4])
    assert _relax(_christoffel_values(r, B, Qs)).max() <= float(got["rest"])
    assert N.coriolis_seen(r, Qs, rng.normal(size=Qs.shape), rng, starts=2, steps=10) <= float(got["bound"])
    monkeypatch.setattr(N, "_christoffel_sup", lambda enc, moving=None: real(enc) if moving is None
                        else real(enc, moving) + np.inf)
    assert N._mean_split_coriolis(r, enclosure(r), kc, None) is None


def _mean_entry(cache, r, joints):
    """The cache file of A's search for the mean over ``joints`` (the split's own enclosure name)."""
    A, _ = N.mean_parts(r, enclosure(r).Dp, joints)
    names = ", ".join(f"q{j + 1}" for j in joints)
    encA = InertiaEnclosure(r, A, name=f"D(q) averaged over {names}")
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("LYAPKIT_CACHE_DIR", str(cache))
        return N.norm_cache_path(encA, "k_c", N.MEAN_SPLIT_BOXES, N.MEAN_SPLIT_TOL)


def _rerun(cache, monkeypatch, robot="puma560", params=None):
    monkeypatch.setenv("LYAPKIT_CACHE_DIR", str(cache))
    return N.coriolis_proof(lk.load_robot(robot, params, symbolic=False))


def test_a_cached_run_says_what_the_first_run_said(puma_first, tmp_path, monkeypatch, capsys):
    cache, kc, how, _, _ = puma_first
    shutil.copytree(cache, tmp_path / "c")
    assert _rerun(tmp_path / "c", monkeypatch) == (kc, how)
    assert "warning" not in capsys.readouterr().err


def test_a_lowered_or_swapped_mean_entry_is_refused_and_recomputed(puma_first, tmp_path, monkeypatch, capsys):
    """A's entry with its bound lowered to 2.0, then the whole matrix's entry and A's swapped (each partition
    re-verified on the other enclosure): refused with a warning, the same k_c recomputed."""
    cache, kc, how, got, r = puma_first
    work = tmp_path / "c"
    shutil.copytree(cache, work)
    mine = _mean_entry(work, r, got["joints"])
    assert mine.is_file()
    data = json.loads(mine.read_text())
    assert data["bound"] == str(got["search"]["bound"])
    mine.write_text(json.dumps({**data, "bound": "2"}))
    assert _rerun(work, monkeypatch) == (kc, how)
    assert "refused" in capsys.readouterr().err
    whole = [p for p in glob.glob(str(work / "norm-k_c-*.json")) if os.path.basename(p) != mine.name]
    assert len(whole) == 1
    a, b = mine.read_text(), open(whole[0]).read()
    mine.write_text(b)
    open(whole[0], "w").write(a)
    assert _rerun(work, monkeypatch) == (kc, how)
    assert capsys.readouterr().err.count("refused") == 2


def test_the_mean_entry_of_another_robot_is_refused(puma_first, tmp_path, monkeypatch, capsys):
    """A lighter PUMA's (m2 = 10) A entry copied to this PUMA's file: its bound is below this A's, its leaves do not
    prove it here, so it is refused; the k_c is this PUMA's."""
    cache, kc, how, got, r = puma_first
    other = tmp_path / "other"
    lighter = _rerun(other, monkeypatch, params={"m2": 10})
    assert "averaged over q4, q5" in lighter[1] and lighter[0] < kc
    work = tmp_path / "c"
    shutil.copytree(cache, work)
    light = lk.load_robot("puma560", {"m2": 10}, symbolic=False)
    shutil.copyfile(_mean_entry(other, light, [3, 4]), _mean_entry(work, r, [3, 4]))
    capsys.readouterr()
    assert _rerun(work, monkeypatch) == (kc, how)
    assert "refused" in capsys.readouterr().err


# -- a traceback in the shared norm search (fixed) -----------------------------------------------------------------

def test_a_three_link_arm_of_masses_1e200_gets_a_bound_without_a_traceback(tmp_path, monkeypatch):
    """Masses of 1e200 on three links: the squares of the Christoffel coefficients overflow and LAPACK's eigvalsh
    raised LinAlgError ('Eigenvalues did not converge') on the inf/NaN matrices of the norm search (before the mean
    split is reached; it was so before f596958 too). Now such a box gets no bound and the coefficient sum decides,
    above what is attained."""
    monkeypatch.setenv("LYAPKIT_CACHE_DIR", str(tmp_path))
    rows = [DHRow(a=sp.Integer(1), mass=sp.Integer(10) ** 200, com=sp.Matrix([sp.Rational(-1, 2), 0, 0]),
                  inertia=sp.diag(1, 1, 1)) for _ in range(3)]
    r = derive_dynamics(chain_from_dh("heavy3", rows, gravity=sp.Matrix([0, sp.Rational(-981, 100), 0])))
    with np.errstate(all="ignore"):
        kc, how = N.coriolis_proof(r)
    rng = np.random.default_rng(0)
    Qs, _ = N.sample_domain(r, rng, 2000)
    seen = N.coriolis_seen(r, Qs, rng.normal(size=Qs.shape), rng) / 1e200
    assert seen >= 3.5 and kc * Q_(1, 10 ** 200) >= Q_(*seen.as_integer_ratio())
    assert kc * Q_(1, 10 ** 200) <= 2 * Q_(*seen.as_integer_ratio())


def test_lambda_max_upper_of_a_matrix_that_is_not_finite_is_no_bound():
    A = np.array([[[1.0, 0.0], [0.0, 2.0]], [[np.inf, 1.0], [1.0, np.nan]], [[np.inf, 0.0], [0.0, 1.0]]])
    t, ev = N._lambda_max_upper(A)
    assert t[0] >= 2.0 and t[0] <= 2.0 * (1 + 1e-6) and ev[0] == pytest.approx(2.0)
    assert np.all(np.isinf(t[1:])) and np.all(np.isnan(ev[1:]))


# -- the UR5 with an edited wrist_3 ---------------------------------------------------------------------------------

UR5_W3 = '''      <mass value="0.1879"/>
      <origin rpy="0 0 0" xyz="0.0 0.0 0.0"/>
      <inertia ixx="0.0171364731454" ixy="0.0" ixz="0.0" iyy="0.0171364731454" iyz="0.0" izz="0.033822"/>'''


def test_an_asymmetric_wrist_3_on_the_ur5_is_above_what_is_attained(tmp_path, monkeypatch):
    """wrist_3 with products of inertia and an offset centre of mass: the split still applies (q5, q6 averaged,
    A's search not closing within 0.5 %), and k_c is above the seen search, dense samples and the relaxation."""
    base = robots_dir()
    src = base / "ur_description/urdf/ur5_robot.urdf" if base else None
    if src is None or not src.is_file():
        pytest.skip("example-robot-data not installed")
    text = src.read_text()
    assert UR5_W3 in text
    path = tmp_path / "ur5_asym.urdf"
    path.write_text(text.replace(UR5_W3, '''      <mass value="0.1879"/>
      <origin rpy="0 0 0" xyz="0.004 0.01 0.006"/>
      <inertia ixx="0.0171" ixy="0.003" ixz="0.002" iyy="0.012" iyz="0.001" izz="0.0338"/>'''))
    monkeypatch.setenv("LYAPKIT_CACHE_DIR", str(tmp_path / "cache"))
    r = lk.load_robot(str(path))
    kc, how = N.coriolis_proof(r)
    assert "averaged over q5, q6" in how and float(kc) <= 3.26
    rng = np.random.default_rng(0)
    seen = N.coriolis_seen_search(r, rng)
    Qs, _ = N.sample_domain(r, rng, 3000)
    dense = N.coriolis_seen(r, Qs, rng.normal(size=Qs.shape), rng, starts=2, steps=10)
    assert seen >= 2.55 and max(seen, dense, _relax(_coefficients(r, Qs)).max()) <= float(kc)
