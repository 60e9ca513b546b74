"""Review 31: the mean split's fallback (no light tip), the mean split of the prismatic split's revolute part, the
averaged matrices' cache names, and the symbolic backend's rate index.

Every bound is checked against numbers computed apart from the bound code: the Christoffel coefficients of D with
the prismatic joints at 0 (C_Ap) by central differences of the compiled D there (no derivative in a prismatic
joint), their mean over the averaged joints by a grid average (exact for D's frequencies, at most 2 per joint, on 8
points), and sqrt(lambda_max) of sum_i C_i^T C_i (the relaxation every k_c search bounds) at random states within
the limits. The arms are small 3- and 4-joint DH arms whose tips are heavy, so no rest is within MEAN_SPLIT_SHARE of
the k_c before it and the fallback is what runs.
"""

from __future__ import annotations

import contextlib
import io
import itertools
import json
import math

import numpy as np
import pytest
import sympy as sp

import lyapkit as lk
from conftest import states_within_limits
from lyapkit.certify import norms as N
from lyapkit.certify.enclosure import enclosure

_ARM = """
name = "{name}"
convention = "standard"
gravity = [0, 0, "-g"]
[params]
g = 9.81
[[joint]]
alpha = "pi/2"
a = 0.1
mass = 2
com = [0.02, 0.01, 0.05]
inertia = [0.02, 0.03, 0.01, 0.001, 0.002, 0]
[[joint]]
a = 0.4
d = 0.05
alpha = "pi/3"
mass = 1.5
com = [-0.2, 0.01, 0.03]
inertia = [0.01, 0.05, 0.05, 0.002, 0, 0.001]
[[joint]]
a = 0.2
alpha = "-pi/2"
mass = 1.5
com = [0.05, 0.0, 0.02]
inertia = [0.004, 0.003, 0.005, 0.0005, 0, 0]
"""

_SLIDER = """
[[joint]]
type = "prismatic"
alpha = "pi/2"
mass = 0.05
com = [0.01, 0.03, -0.02]
inertia = [0.003, 0.002, 0.001, 0.0005, 0, 0.0002]
limits = [-0.1, 0.3]
"""


@pytest.fixture(autouse=True)
def _cache(tmp_path, monkeypatch):
    monkeypatch.setenv("LYAPKIT_CACHE_DIR", str(tmp_path / "cache"))


def _arm(tmp_path, slider):
    name = "rrrp31" if slider else "rrr31"
    path = tmp_path / f"{name}.toml"
    path.write_text(_ARM.format(name=name) + (_SLIDER if slider else ""))
    return lk.load_robot(str(path))


def _christoffel_at_zero(robot, Q, h=1e-5):
    """C_i[k, j] of D with every prismatic joint at 0 (S x i x k x j), by central differences of the compiled D."""
    f, n, S = robot.numeric(), robot.n, len(Q)
    pris = [i for i in range(n) if robot.kinds[i] == "prismatic"]
    Q0, qd = Q.copy(), np.zeros((len(Q), n))
    Q0[:, pris] = 0.0
    G = np.zeros((S, n, n, n))
    for i in range(n):
        if i not in pris:
            P, M = Q0.copy(), Q0.copy()
            P[:, i] += h
            M[:, i] -= h
            G[:, i] = (f.batch(P, qd)["D"] - f.batch(M, qd)["D"]) / (2 * h)
    return 0.5 * (G + np.swapaxes(G, 1, 3) - np.swapaxes(G, 1, 2))


def _grid_mean(fn, Q, joints, points=8):
    grid = [2 * math.pi * t / points for t in range(points)]
    total = 0.0
    for values in itertools.product(grid, repeat=len(joints)):
        P = Q.copy()
        P[:, joints] = values
        total = total + fn(P)
    return total / points ** len(joints)


def _relax(C):
    M1 = np.einsum("sikj,sikl->sjl", C, C)
    M2 = np.einsum("sijk,silk->sjl", C, C)
    return np.sqrt(np.minimum(np.linalg.eigvalsh(M1)[:, -1], np.linalg.eigvalsh(M2)[:, -1]))


def _coefficients(robot, Q):
    f, n, S = robot.numeric(), robot.n, len(Q)
    return np.stack([f.batch(Q, np.tile(np.eye(n)[i], (S, 1)))["C"] for i in range(n)], axis=1)


def test_the_mean_split_of_the_prismatic_part_holds_part_by_part(tmp_path):
    """A 3R arm with a 50 g slider: the prismatic split's revolute part A_p (q2, q3) has no light tip (the mean over
    q3 leaves a rest of 0.654 against A_p's 0.734), so the fallback averages q3; each of the three parts bounds its
    own piece of C at random states (A_p's mean 0.3766 against 0.3755 seen), and the k_c kept (the whole matrix's
    search, 0.8392, not the split's 1.388) holds."""
    robot = _arm(tmp_path, slider=True)
    split = N._split_coriolis(robot, None)
    mean = N._mean_split_coriolis(robot, split["enc"], split["search"]["bound"], None)
    assert mean is not None and mean["joints"] == [2]
    assert float(mean["rest"]) > N.MEAN_SPLIT_SHARE * float(split["search"]["bound"])  # the fallback ran
    Q, rng = states_within_limits(robot, 600, 31)
    C, CAp = _coefficients(robot, Q), _christoffel_at_zero(robot, Q)
    Cm = _grid_mean(lambda P: _christoffel_at_zero(robot, P), Q, [2])
    assert _relax(C - CAp).max() <= float(split["rest"])
    assert _relax(CAp).max() <= float(split["search"]["bound"])
    assert 0.99 * float(mean["search"]["bound"]) <= _relax(Cm).max() <= float(mean["search"]["bound"])
    assert 0.3 < _relax(CAp - Cm).max() <= float(mean["rest"])
    total = N.round_outward(mean["bound"] + split["rest"], up=True, digits=N.TARGET_DIGITS)
    kc, how = N.coriolis_proof(robot)
    assert kc <= total and "averaged" not in how  # the looser split is not kept
    assert float(kc) >= _relax(C).max() and float(kc) >= N.coriolis_seen(robot, Q, rng.normal(size=Q.shape), rng)


def test_the_fallback_without_a_slider_holds_part_by_part(tmp_path):
    """The same 3R arm alone: no light tip either (the mean over q3), the fallback's parts hold at random states,
    and the result, kept or not, is never below a value attained."""
    robot = _arm(tmp_path, slider=False)
    enc = enclosure(robot)
    kc, _ = N.coriolis_k(robot)
    mean = N._mean_split_coriolis(robot, enc, kc, None)
    assert mean is not None and mean["joints"] == [2]
    assert float(mean["rest"]) > N.MEAN_SPLIT_SHARE * float(kc)
    Q, rng = states_within_limits(robot, 600, 32)
    C = _coefficients(robot, Q)
    CA = _grid_mean(lambda P: _coefficients(robot, P), Q, [2])
    assert _relax(CA).max() <= float(mean["search"]["bound"]) and _relax(C - CA).max() <= float(mean["rest"])
    assert float(kc) >= _relax(C).max() >= N.coriolis_seen(robot, Q, rng.normal(size=Q.shape), rng) * (1 - 1e-9)


def test_the_averaged_matrices_cache_entries_are_named_apart_and_never_trusted(tmp_path, monkeypatch):
    """The averaged A_p's search is named after A_p ("... with the prismatic joints at 0 averaged over q3"); its
    cache entry swapped with either other k_c entry of the arm (A_p's, D's) or given a bound of 1/100 is refused on
    re-verification, and k_c and the split are what a clean cache gives."""
    import lyapkit.certify.normsearch as NS

    names = []
    real = NS.norm_cache_path

    def spy(enc, kind, budget, tol):
        names.append(enc.name)
        return real(enc, kind, budget, tol)

    monkeypatch.setattr(NS, "norm_cache_path", spy)
    robot = _arm(tmp_path, slider=True)
    kc0, _ = N.coriolis_proof(robot)
    split = N._split_coriolis(robot, None)
    mean0 = N._mean_split_coriolis(robot, split["enc"], split["search"]["bound"], None)
    assert "D(q) with the prismatic joints at 0 averaged over q3" in names
    assert len(set(names)) == 3  # D, A_p and A_p's mean: three names, three entries
    files = sorted((tmp_path / "cache").glob("norm-k_c-*.json"))
    assert len(files) == 3
    orig = {f: f.read_text() for f in files}
    mine = real(N.InertiaEnclosure(robot, N.mean_parts(robot, split["enc"].Dp, [2])[0],
                                   name="D(q) with the prismatic joints at 0 averaged over q3"),
                "k_c", N.MEAN_SPLIT_BOXES, N.MEAN_SPLIT_TOL)
    assert mine in files
    bad = json.loads(orig[mine])
    bad["bound"] = "1/100"
    for src in [json.dumps(bad)] + [orig[f] for f in files if f != mine]:
        for f in files:
            f.write_text(orig[f])
        mine.write_text(src)
        r = _arm(tmp_path, slider=True)
        err = io.StringIO()
        with contextlib.redirect_stderr(err):
            kc, _ = N.coriolis_proof(r)
            sp_ = N._split_coriolis(r, None)
            mean = N._mean_split_coriolis(r, sp_["enc"], sp_["search"]["bound"], None)
        assert "refused" in err.getvalue()
        assert kc == kc0 and mean["bound"] == mean0["bound"]


def _dt_by_every_name(backend, x):
    """dt as it was: every variable's degree, each looked up by variable_to_index."""
    out = backend.ring.zero
    if x.is_constant():
        return out
    rated = {backend.ring.ctx.variable_to_index(nm): nm for nm, _ in backend._rates.values()}
    for idx, deg in enumerate(x.degrees()):
        if deg and idx in rated:
            out += x.derivative(rated[idx]) * backend._rates[idx][1]
    return out


@pytest.mark.parametrize("uses,structures", [
    (("sym:D", "energy"), {"K_p": "diagonal"}),
    (("sym:D", "christoffel", "gravity"), {"K_d": "symmetric", "Lambda": "diagonal"}),
])
def test_the_rate_index_and_dt_are_the_old_ones(uses, structures):
    """The name -> index map gives the index variable_to_index does for every rated variable, and dt (now only over
    the rated variables) equals the loop over every degree, on every entry of the base matrices and on products."""
    from lyapkit.derivation.backends import SymbolicBackend

    b = SymbolicBackend(2, uses, structures, False)
    assert b._rates and b._rated == sorted(b._rates)
    for idx, (nm, _) in b._rates.items():
        assert b.ring.ctx.variable_to_index(nm) == idx
    entries = [x for name in b._sym_base for row in b.base(name) for x in row]
    checked = 0
    for x in entries + [x * y for x, y in zip(entries, entries[1:])]:
        assert b.dt(x) == _dt_by_every_name(b, x)
        checked += not b.dt(x).is_zero()
    assert checked > 5


def test_a_wrong_step_still_fails_and_the_lecture_still_holds():
    """With the new dt: planar2's Li-Slotine analysis holds; a step with Ddot's factor 2 dropped fails (the d/dt of
    1/2 r^T D r is what dt computes)."""
    from lyapkit.control import close_loop
    from lyapkit.derivation import check_derivation
    from lyapkit.derivation.symbols import D, Ddot, Kd, Lam, e, edot, r, rdot
    from lyapkit.lyapunov import analyze

    planar2 = lk.load_robot("planar2")
    loop = close_loop(planar2, "li-slotine")
    d = loop.controller.lyapunov_derivation()
    good = check_derivation(d, structures=loop.structures(), setpoint=False, loop=loop)
    assert good.verdict == "holds" and [s.verdict for s in good.steps[1:]] == ["holds"] * (len(good.steps) - 1)
    bad = d.replace_step(1, expr=r.T * D * rdot + sp.Rational(1, 2) * r.T * Ddot * r + e.T * Lam * Kd * edot)
    out = check_derivation(bad, structures=loop.structures(), setpoint=False, loop=loop)
    assert out.steps[1].verdict == "fails" and out.verdict != "holds"
    assert analyze(loop).verdict == "holds"


def test_no_mean_split_of_the_prismatic_part_where_its_rest_alone_is_above_k_c(tmp_path, monkeypatch):
    """The 3R arm with a 1 kg slider: the prismatic terms alone are bounded by about 7.2, above the whole matrix's
    k_c (about 2.6), so the mean split of the revolute part (a 16,000-box search) cannot win and is not run."""
    path = tmp_path / "rrrp31heavy.toml"
    path.write_text(_ARM.format(name="rrrp31heavy") + _SLIDER.replace("mass = 0.05", "mass = 1"))
    robot = lk.load_robot(str(path))
    calls, real = [], N._mean_split_coriolis
    monkeypatch.setattr(N, "_mean_split_coriolis", lambda r, enc, *a: calls.append(enc.name) or real(r, enc, *a))
    kc, how = N.coriolis_proof(robot)
    split = N._split_coriolis(robot, None)
    assert split["rest"] > kc and "averaged" not in how
    assert not any("prismatic joints at 0" in name for name in calls)
    Q, rng = states_within_limits(robot, 600, 33)
    assert float(kc) >= N.coriolis_seen(robot, Q, rng.normal(size=Q.shape), rng)


def test_the_probe_values_few_term_polynomials_as_compose_does(monkeypatch):
    """The probe backend values polynomials of at most _FEW_TERMS terms term by term (compose takes every one of the
    ring's hundreds of variables per call): on every polynomial an impedance derivation values, and on the squares of
    its one-term ones (powers), the same exact value in qddot as compose gives; a term loop that forgot the values of
    the variables (each taken as 1) would differ."""
    from lyapkit.control import close_loop
    from lyapkit.derivation.backends import probe as P
    from lyapkit.lyapunov import analyze

    seen, real = [], P.ProbeBackend._val

    def spy(self, p):
        out = real(self, p)
        seen.append((self, p, out))
        return out

    monkeypatch.setattr(P.ProbeBackend, "_val", spy)
    analyze(close_loop(lk.load_robot("planar2"), "impedance"))
    monkeypatch.setattr(P.ProbeBackend, "_val", real)
    few = [(be, p, out) for be, p, out in seen if not p.is_constant() and len(p) <= P._FEW_TERMS]
    assert len(few) > 1000
    for be, p, out in few:
        assert out == p.compose(*be._small_of, ctx=be.small)
    squares = [(be, p * p) for be, p, _ in few[:200] if len(p) == 1]
    assert squares and all(max(q.monoms()[0]) == 2 for _, q in squares)
    for be, q in squares:
        assert be._val(q) == q.compose(*be._small_of, ctx=be.small)

    def values_forgotten(be, p):  # the sabotage: only the qddot variables kept
        out = be.ring_small_zero
        for monom, coeff in zip(p.monoms(), p.coeffs()):
            term = be.small.constant(coeff)
            for idx, ex in enumerate(monom):
                if ex and not be._small_of[idx].is_constant():
                    term = term * be._small_of[idx] ** ex
            out += term
        return out

    assert sum(values_forgotten(be, p) != out for be, p, out in few) > len(few) // 2
