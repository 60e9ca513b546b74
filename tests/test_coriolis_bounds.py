"""k_c and k_g by the norm search over boxes (issue 15): sound at sampled states, tighter than the
coefficient sums, and caught when an enclosure is sabotaged.

k_c >= ||C(q, qd)||_2 / ||qd|| is proved through sqrt(lambda_max) of sum_i C_i^T C_i or of sum_i C_i C_i^T
(C_i = dC/dqd_i, the smaller per box), so at every configuration it is also >= the smaller of those two
square roots: the tests check that stronger consequence too (it is what a sabotaged enclosure breaks first).
The mean split (tests/test_mean_split.py) bounds ||C|| <= ||C_A|| + ||C_B|| with the smaller root of each part,
whose sum need not be above the smaller root of C: there the consequence is not guaranteed, and it holds on the
robots here with margin (the PUMA's 1.4 %, the UR5's 5 %).
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

import lyapkit as lk
from lyapkit.certify import norms as B
from lyapkit.certify import enclosure as E


@pytest.fixture(autouse=True)
def _fresh_cache(tmp_path, monkeypatch):
    """A cache of its own per test: the sabotage tests must search, not re-verify an honest entry with a
    sabotaged box function (which then passes: the stored bound is above what the sabotage proves)."""
    monkeypatch.setenv("LYAPKIT_CACHE_DIR", str(tmp_path / "cache"))



ERD = Path("/work/venv/lib/python3.11/site-packages/cmeel.prefix/share/example-robot-data/robots")
if not ERD.is_dir():  # wherever the venv puts it
    import sys

    ERD = next((Path(p) / "cmeel.prefix/share/example-robot-data/robots" for p in sys.path
                if (Path(p) / "cmeel.prefix/share/example-robot-data/robots").is_dir()), ERD)
UR5 = ERD / "ur_description/urdf/ur5_robot.urdf"
needs_erd = pytest.mark.skipif(not UR5.is_file(), reason="example-robot-data not installed")


def _panda7(tmp):
    """The 7-joint Panda, fingers fixed (as benchmarks/bench_bounds.py builds it)."""
    text = (ERD / "panda_description/urdf/panda.urdf").read_text()
    for j in ("panda_finger_joint1", "panda_finger_joint2"):
        text = text.replace(f'<joint name="{j}" type="prismatic">', f'<joint name="{j}" type="fixed">')
    path = Path(tmp) / "panda7.urdf"
    path.write_text(text.replace('<mimic joint="panda_finger_joint1"/>', ""))
    return str(path)


def _sampled_c(robot, samples, seed):
    """At random configurations: max ||C(q, qd)||_2 / ||qd|| (maximised over qd) and max of
    min(sqrt lambda_max sum C_i^T C_i, sqrt lambda_max sum C_i C_i^T), from the compiled numeric model."""
    n = robot.n
    rng = np.random.default_rng(seed)
    Q = rng.uniform(-math.pi, math.pi, (samples, n))
    ratio = B.coriolis_seen(robot, Q, rng.normal(size=(samples, n)), rng)
    return ratio, float(_gram_stat(robot, Q).max())


def _sampled_dgdq(robot, samples, seed, h=1e-5):
    """max ||dg/dq||_2 at random configurations, by central differences of the compiled g."""
    rng = np.random.default_rng(seed)
    return float(_dgdq_norms(robot, rng.uniform(-math.pi, math.pi, (samples, robot.n)), h).max())


def _below(compute, sampled):
    """Whether a sabotaged bound is caught: it falls below the sampled value, or the search's own check
    (a certified bound below a value it evaluated) raises."""
    try:
        return float(compute()) < sampled
    except ArithmeticError as exc:
        return "bug in lyapkit" in str(exc)


def test_perron_upper_bounds_the_perron_root():
    """Collatz-Wielandt: >= rho(N) for non-negative N (irreducible, reducible, zero, non-symmetric),
    and tight (within 1e-8) for a positive symmetric one."""
    rng = np.random.default_rng(0)
    mats = [rng.uniform(0, 1, (n, n)) for n in range(1, 8) for _ in range(5)]
    mats += [m + m.T for m in mats[:10]]
    blocks = np.zeros((5, 5))
    blocks[:2, :2], blocks[2:, 2:] = [[1, 2], [2, 1]], rng.uniform(0, 3, (3, 3))
    mats += [blocks, np.zeros((4, 4)), np.diag([1e-300, 1.0, 5e-324])]
    for N in mats:
        got = float(B.perron_upper(N[None])[0])
        rho = float(np.abs(np.linalg.eigvals(N)).max())
        assert got >= rho
    S = rng.uniform(0.5, 1, (6, 6))
    S = S + S.T
    assert float(B.perron_upper(S[None])[0]) <= np.linalg.eigvalsh(S)[-1] * (1 + 1e-8)


@pytest.mark.parametrize("name", ["planar2", "planar3", "puma560"])
def test_small_arms_k_c_k_g_hold_and_are_no_worse(name):
    """Sound at 3000 random states; PUMA k_c at most its polynomial-matrix value 2.18 (before issue 15's
    norm search) and planar2 at most sqrt(3)/2 + 1e-4 (its exact maximum of sqrt lambda_max is sqrt(3)/2 for
    unit parameters)."""
    r = lk.load_robot(name)
    kc, _ = B.coriolis_k(r)
    kg, _ = B.gravity_gradient_k(r)
    ratio, gram = _sampled_c(r, 3000, 1)
    assert ratio <= gram <= float(kc)
    assert _sampled_dgdq(r, 3000, 2) <= float(kg) * (1 + 1e-6)  # the differences' own error
    if name == "puma560":
        assert float(kc) <= 2.18 and float(kg) <= 48.47
    if name == "planar2":
        assert float(kc) <= math.sqrt(3) / 2 + 1e-4


@needs_erd
def test_ur5_k_c_k_g_are_sound_and_tight():
    """The UR5: k_c was the coefficient sum 37.2 and k_g 71.0, against about 2.54 and 64.5 seen."""
    r = lk.load_robot(str(UR5))
    kc, _ = B.coriolis_k(r)
    kg, _ = B.gravity_gradient_k(r)
    ratio, gram = _sampled_c(r, 3000, 3)
    assert ratio <= gram <= float(kc) <= 1.35 * ratio
    seen_g = _sampled_dgdq(r, 3000, 4)
    assert seen_g <= float(kg) * (1 + 1e-6) and float(kg) <= 1.05 * seen_g


@pytest.mark.slow  # about 60 s: the Panda's norm searches (50 s) and its numeric model at 2,000 states
@needs_erd
def test_panda_k_c_k_g_are_sound_and_tighter(tmp_path):
    """The Panda: k_c was the coefficient sum 71.7 and k_g 197 (against about 3.1 and 69.3 seen); the norm
    search gives about 16, the mean split over the wrist q5, q6, q7 10.31 (still far from the 25 % of issue 15) and,
    with the vertex bounds, k_g 73.5: within
    the 25 % of the largest ||dg/dq|| seen at 1,000 random states (about 66), and 6 % above the 69.28 found by
    local search. The sampled values come from 1,000 random states each (the Panda's compiled model costs
    about 0.35 ms a state)."""
    r = lk.load_robot(_panda7(tmp_path))
    kc, _ = B.coriolis_k(r)
    kg, _ = B.gravity_gradient_k(r)
    ratio, gram = _sampled_c(r, 1000, 5)
    assert ratio <= gram <= float(kc) <= 10.31
    assert "averaged over q5, q6, q7" in B.coriolis_proof(r)[1]
    seen_g = _sampled_dgdq(r, 1000, 6)
    assert seen_g <= float(kg) * (1 + 1e-6) and float(kg) <= 1.25 * seen_g and float(kg) <= 74


def test_a_sabotaged_box_enclosure_is_caught(monkeypatch):
    """Radii of the gradient enclosures set to zero (a remainder forgotten): the PUMA's k_c falls below
    the sampled max of min(sqrt lambda_max) -- what the soundness test above would report."""
    real_first, real_taylor = E.InertiaEnclosure.gradient_enclosure, E.InertiaEnclosure.gradient_taylor

    def no_radius(self, C, H):
        G, R, score = real_first(self, C, H)
        return G, 0 * R, score

    def no_remainder(self, C, H):
        got = real_taylor(self, C, H)
        return None if got is None else (got[0], 0 * got[1], got[2], 0 * got[3], 0 * got[4], got[5])

    monkeypatch.setattr(E.InertiaEnclosure, "gradient_enclosure", no_radius)
    monkeypatch.setattr(E.InertiaEnclosure, "gradient_taylor", no_remainder)
    monkeypatch.setattr(B, "CORIOLIS_TERMS", 0)  # the polynomial-matrix search (sound, untouched) not run
    r = lk.load_robot("puma560")
    _, gram = _sampled_c(r, 3000, 1)
    assert _below(lambda: B.coriolis_k(r)[0], gram)


def _dgdq_norms(robot, Q, h=1e-5):
    """||dg/dq||_2 at the rows of Q, by central differences of the compiled g."""
    f, n = robot.numeric(), robot.n
    cols = [(f.batch(Q + h * np.eye(n)[k])["g"] - f.batch(Q - h * np.eye(n)[k])["g"]) / (2 * h) for k in range(n)]
    return np.linalg.norm(np.stack(cols, axis=2), ord=2, axis=(1, 2))


def _gram_stat(robot, Q):
    """min(sqrt lambda_max sum C_i^T C_i, sqrt lambda_max sum C_i C_i^T) at the rows of Q."""
    f, n, S = robot.numeric(), robot.n, len(Q)
    Ci = np.stack([f.batch(Q, np.tile(np.eye(n)[i], (S, 1)))["C"] for i in range(n)], axis=1)
    lam = np.minimum(np.linalg.eigvalsh(np.einsum("sikj,sikl->sjl", Ci, Ci))[:, -1],
                     np.linalg.eigvalsh(np.einsum("sikj,silj->skl", Ci, Ci))[:, -1])
    return np.sqrt(np.maximum(lam, 0))


def _box_violations(robot, which, boxes=30, points=300, seed=7):
    """How many of ``boxes`` random boxes have a sampled point above their box bound: coriolis_boxes on
    D's enclosure against the min(sqrt lambda_max) statistic, or gravity_boxes on dg/dq's against
    ||dg/dq||_2 (less a margin for the differences' error)."""
    rng = np.random.default_rng(seed)
    if which == "k_c":
        enc = E.enclosure(robot)
        fn = B.coriolis_boxes(enc)
    else:
        R = robot.ring
        g = E.numeric_polys(robot, robot.g_poly)
        enc = E.InertiaEnclosure(robot, [[R.diff(g[a], k) for k in range(robot.n)] for a in range(robot.n)])
        fn = B.gravity_boxes(enc)
    d = len(enc.dims)
    C = rng.uniform(-3, 3, (boxes, d))
    H = rng.uniform(0.1, 0.6, (boxes, d))
    ub = fn(C, H)[0]
    bad = 0
    for b in range(boxes):
        Q = np.zeros((points, robot.n))
        Q[:, enc.dims] = C[b] + H[b] * rng.uniform(-1, 1, (points, d))
        val = _gram_stat(robot, Q).max() if which == "k_c" else _dgdq_norms(robot, Q).max() * (1 - 1e-6)
        bad += int(val > ub[b])
    return bad


@pytest.mark.parametrize("name", ["puma560", "ur5"])
def test_box_bounds_hold_on_their_boxes(name, monkeypatch):
    """Every one of 30 random boxes bounds the statistics (k_c's and ||dg/dq||) at 300 points inside it;
    with the enclosures computed on half of each box (a box radius halved) some box is exceeded."""
    if name == "ur5" and not UR5.is_file():
        pytest.skip("example-robot-data not installed")
    r = lk.load_robot(str(UR5) if name == "ur5" else name)
    assert _box_violations(r, "k_c") == 0 and _box_violations(r, "k_g") == 0
    for meth in ("gradient_enclosure", "gradient_taylor", "entry_bounds", "taylor_first"):
        real = getattr(E.InertiaEnclosure, meth)
        monkeypatch.setattr(E.InertiaEnclosure, meth, lambda self, C, H, real=real: real(self, C, H / 2))
    monkeypatch.setattr(E.InertiaEnclosure, "fourier_series", lambda self: None)  # the global caps off
    monkeypatch.setattr(E.InertiaEnclosure, "fourier_sup", lambda self, a=None: None)
    assert _box_violations(r, "k_c") > 0 and _box_violations(r, "k_g") > 0


@needs_erd
def test_a_sabotaged_fourier_cap_is_caught(monkeypatch):
    """The Fourier coefficients scaled by 0.85 (their errors dropped): the UR5's k_c and k_g, which the
    caps decide, fall below the sampled values."""
    real_series, real_sup = E.InertiaEnclosure.fourier_series, E.InertiaEnclosure.fourier_sup

    def series(self):
        got = real_series(self)
        return None if got is None else (0.85 * got[0], 0 * got[1], got[2])

    def sup(self, a=None):
        got = real_sup(self, a)
        return None if got is None else 0.85 * got

    monkeypatch.setattr(E.InertiaEnclosure, "fourier_series", series)
    monkeypatch.setattr(E.InertiaEnclosure, "fourier_sup", sup)
    monkeypatch.setattr(B, "GRAVITY_BOXES", 1)  # the spectrum search (sound, untouched) proves nothing
    monkeypatch.setattr(B, "GRAVITY_SPECTRUM_BOXES", 1)
    r = lk.load_robot(str(UR5))
    _, gram = _sampled_c(r, 3000, 3)
    assert _below(lambda: B.coriolis_k(r)[0], gram)
    assert _below(lambda: B.gravity_gradient_k(r)[0], _sampled_dgdq(r, 3000, 4))
