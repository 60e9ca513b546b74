"""Dynamics against textbook closed forms.

Reference: M. W. Spong, S. Hutchinson, M. Vidyasagar, Robot Modeling and
Control, 2nd ed., Wiley 2020, section 6.4, the two-link planar elbow
manipulator: d11 = m1 lc1^2 + m2 (l1^2 + lc2^2 + 2 l1 lc2 cos q2) + I1 + I2,
d12 = m2 (lc2^2 + l1 lc2 cos q2) + I2, d22 = m2 lc2^2 + I2,
h = -m2 l1 lc2 sin q2, C = [[h qd2, h (qd1 + qd2)], [-h qd1, 0]],
g1 = (m1 lc1 + m2 l1) g cos q1 + m2 lc2 g cos(q1 + q2), g2 = m2 lc2 g cos(q1 + q2).
"""

from __future__ import annotations

import numpy as np
import pytest
import sympy as sp

import lyapkit as lk
from lyapkit.errors import InputError


@pytest.fixture(scope="module")
def planar2():
    return lk.load_robot("planar2")


def _spong(robot):
    S = {str(s): s for s in robot.params}
    m1, m2, l1, lc1, lc2, I1, I2, g = (S[k] for k in ("m1", "m2", "l1", "lc1", "lc2", "I1", "I2", "g"))
    q1, q2 = robot.q
    qd1, qd2 = robot.qd
    d11 = m1 * lc1**2 + m2 * (l1**2 + lc2**2 + 2 * l1 * lc2 * sp.cos(q2)) + I1 + I2
    d12 = m2 * (lc2**2 + l1 * lc2 * sp.cos(q2)) + I2
    d22 = m2 * lc2**2 + I2
    h = -m2 * l1 * lc2 * sp.sin(q2)
    C = sp.Matrix([[h * qd2, h * (qd1 + qd2)], [-h * qd1, 0]])
    gv = sp.Matrix([(m1 * lc1 + m2 * l1) * g * sp.cos(q1) + m2 * lc2 * g * sp.cos(q1 + q2),
                    m2 * lc2 * g * sp.cos(q1 + q2)])
    return sp.Matrix([[d11, d12], [d12, d22]]), C, gv, h


def test_planar2_matches_spong_exactly(planar2):
    D, C, g, _ = _spong(planar2)
    for i in range(2):
        assert sp.expand(planar2.g[i] - g[i]) == 0
        for j in range(2):
            assert sp.expand(planar2.D[i, j] - D[i, j]) == 0, (i, j)
            assert sp.expand(planar2.C[i, j] - C[i, j]) == 0, (i, j)


def test_planar2_compact_form_is_textbook_sized(planar2):
    D, C, g, _ = _spong(planar2)
    for ours, theirs in [(planar2.D, D), (planar2.C, C), (planar2.g, g)]:
        for a, b in zip(ours, theirs):
            assert sp.count_ops(a) <= 2 * sp.count_ops(sp.expand(b)) + 2
    # the angle sum is an atom of the compact form, not cos q1 cos q2 - sin q1 sin q2
    assert planar2.g[1].has(sp.cos(planar2.q[0] + planar2.q[1]))


def test_coriolis_vector_and_inverse_dynamics(planar2):
    D, C, g, _ = _spong(planar2)
    qd = sp.Matrix(planar2.qd)
    qdd = sp.Matrix(planar2.qdd)
    assert sp.expand(planar2.Cqd - C * qd) == sp.zeros(2, 1)
    tau = planar2.inverse_dynamics()
    assert sp.expand(sp.expand_trig(tau - (D * qdd + C * qd + g))) == sp.zeros(2, 1)


def test_numeric_parameters_are_exact_and_overridable():
    r = lk.load_robot("planar2", {"m2": "2.5"})
    assert r.params[sp.Symbol("m2", real=True)] == sp.Rational(5, 2)
    num = lk.load_robot("planar2", {"m2": "2.5"}, symbolic=False)
    assert not num.D.free_symbols - set(num.q)
    sym = r.D.subs(r.params)
    assert sp.expand(sp.expand_trig(num.D - sym)) == sp.zeros(2, 2)
    with pytest.raises(InputError, match="no parameter 'm9'"):
        lk.load_robot("planar2", {"m9": 1})


def test_evaluate_matches_symbolic(planar2):
    q, qd = [0.3, 0.7], [0.5, -0.4]
    vals = planar2.evaluate(q, qd)
    subs = {**planar2.params, **dict(zip(planar2.q, q)), **dict(zip(planar2.qd, qd))}
    assert np.allclose(vals["D"], np.array(planar2.D.subs(subs).evalf(), dtype=float), rtol=1e-14)
    assert np.allclose(vals["Cqd"], np.array(planar2.Cqd.subs(subs).evalf(), dtype=float).ravel(), rtol=1e-14)


def test_rotor_inertia_is_folded_into_D():
    on = lk.load_robot("puma560")
    off = lk.load_robot("puma560", rotor_inertia=False)
    J = np.diag([float(x) for x in on.J.diagonal()])
    q = [0.1, -0.4, 0.3, 0.2, -0.5, 0.6]
    assert np.allclose(on.evaluate(q)["D"] - off.evaluate(q)["D"], J, atol=1e-12)
    # Corke's Jm G^2 for joint 1: 200e-6 * 62.6111^2
    assert abs(J[0, 0] - 200e-6 * 62.6111**2) < 1e-12


def test_prismatic_robots():
    one = lk.load_robot("one-dof")
    m, g = (sp.Symbol(s, real=True) for s in ("m", "g"))
    assert one.D == sp.Matrix([[m]]) and one.g == sp.Matrix([m * g]) and one.C == sp.zeros(1, 1)
    rp = lk.load_robot("rp")
    q1, q2 = rp.q
    # the slider's mass seen by the shoulder grows with q2^2
    assert sp.Poly(sp.expand(rp.D[0, 0]), q2).degree() == 2


def test_cse_form_evaluates_like_compact_form(planar2):
    reps, (D, Cqd, g) = planar2.cse()
    full = [e.subs(list(reversed(reps))) for e in (D, Cqd, g)]
    pt = {**planar2.params, planar2.q[0]: sp.Rational(1, 3), planar2.q[1]: sp.Rational(-2, 7),
          planar2.qd[0]: 1, planar2.qd[1]: 2}
    for a, b in zip(full, (planar2.D, planar2.Cqd, planar2.g)):
        assert np.allclose(np.array(a.subs(pt).evalf(), dtype=float), np.array(b.subs(pt).evalf(), dtype=float))


# ---------------------------------------------------------------------------
# evaluate at float states: the C entry point, the CasADi external, the interpreted function, the exact path
# ---------------------------------------------------------------------------

KEYS = ("D", "C", "g", "Cqd", "tau")


def _model(name):
    from conftest import real_urdf_path

    return lk.load_robot(str(real_urdf_path("ur5")) if name == "ur5" else name)


def _states(n, k, seed):
    rng = np.random.default_rng(seed)
    return [(rng.uniform(-3, 3, n), rng.uniform(-2, 2, n), rng.uniform(-5, 5, n)) for _ in range(k)]


def _rel(a, b):
    """Largest difference relative to the largest entry of the reference ``b``."""
    return float(np.abs(np.asarray(a) - b).max() / max(np.abs(b).max(), 1e-300))


@pytest.mark.parametrize("name", ["planar2", "puma560", "ur5"])
def test_float_evaluate_paths_agree(name, monkeypatch):
    from lyapkit.models.manipulator import NumericDynamics
    from lyapkit.simulate.compile import find_compiler

    robot = _model(name)
    nd = robot.numeric()
    if find_compiler() is None:
        pytest.skip("no C compiler: only the interpreted path exists")
    assert nd.compiled and nd.direct and "C entry point" in nd.note
    external = NumericDynamics(robot, direct=False)
    assert external.compiled and not external.direct and "CasADi external" in external.note
    monkeypatch.setenv("LYAPKIT_NO_COMPILE", "1")
    interpreted = NumericDynamics(robot)
    assert not interpreted.compiled and not interpreted.direct and "LYAPKIT_NO_COMPILE" in interpreted.note
    for q, qd, qdd in _states(robot.n, 4, 7):
        ours = robot.evaluate(q, qd, qdd)
        ext, interp = external(q, qd, qdd), interpreted(q, qd, qdd)
        exact = robot.evaluate([float(v) for v in q], [float(v) for v in qd], [float(v) for v in qdd], exact=True)
        for k in KEYS:
            assert ours[k].shape == exact[k].shape, k
            # the same machine code through two doors: the same bits
            assert np.array_equal(ours[k], ext[k]), k
            assert _rel(ours[k], interp[k]) < 1e-12, k
            assert _rel(ours[k], exact[k]) < 1e-12, (k, _rel(ours[k], exact[k]))
    # qd omitted means qd = 0 on every path
    q = _states(robot.n, 1, 8)[0][0]
    zero = robot.evaluate([float(v) for v in q], [0.0] * robot.n, exact=True)
    for path in (nd, external, interpreted):
        out = path(q)
        assert set(out) == {"D", "C", "g", "Cqd"}
        assert all(_rel(out[k], zero[k]) < 1e-12 for k in ("D", "g")) and not out["Cqd"].any()


def test_entry_point_belongs_to_its_model():
    """Two models with the same function name (lyapkit_dynamics_2) each call their own library."""
    a, b = lk.load_robot("planar2"), lk.load_robot("planar2", {"m2": "7", "l1": "0.3"})
    na, nb = a.numeric(), b.numeric()
    if not (na.direct and nb.direct):
        pytest.skip("no C compiler")
    assert na._entry.path != nb._entry.path
    q, qd = np.array([0.4, -1.1]), np.array([0.3, 0.9])
    for robot in (a, b, a):
        exact = robot.evaluate([0.4, -1.1], [0.3, 0.9], exact=True)
        assert _rel(robot.evaluate(q, qd)["D"], exact["D"]) < 1e-12
    assert _rel(a.evaluate(q, qd)["D"], b.evaluate(q, qd)["D"]) > 1e-2


def test_float_evaluate_results_are_not_overwritten(planar2):
    first = planar2.evaluate(np.array([0.1, 0.2]), np.array([1.0, 2.0]))
    kept = {k: v.copy() for k, v in first.items()}
    planar2.evaluate(np.array([2.5, -1.0]), np.array([-3.0, 0.5]))
    assert all(np.array_equal(first[k], kept[k]) for k in kept)


def test_float_evaluate_from_threads():
    from concurrent.futures import ThreadPoolExecutor

    robot = lk.load_robot("puma560")
    states = _states(6, 200, 3)
    serial = [robot.evaluate(q, qd)["Cqd"] for q, qd, _ in states]
    with ThreadPoolExecutor(4) as pool:
        threaded = list(pool.map(lambda s: robot.evaluate(s[0], s[1])["Cqd"], states))
    assert all(np.array_equal(a, b) for a, b in zip(serial, threaded))


def test_float_evaluate_falls_back_when_the_entry_point_fails(monkeypatch):
    from lyapkit.models.manipulator import NumericDynamics
    from lyapkit.simulate import compile as compile_module

    def broken(path, fn):
        raise OSError(f"{path}: undefined symbol (test)")

    robot = lk.load_robot("planar2")
    monkeypatch.setattr(compile_module, "EntryPoint", broken)
    nd = NumericDynamics(robot)
    if not nd.compiled:
        pytest.skip("no C compiler")
    assert not nd.direct and "could not be used" in nd.note and "(test)" in nd.note
    exact = robot.evaluate([0.3, 0.7], [0.5, -0.4], exact=True)
    assert _rel(nd([0.3, 0.7], [0.5, -0.4])["Cqd"], exact["Cqd"]) < 1e-12


@pytest.mark.parametrize("q, qd, what", [([0.1, 0.2, 0.3], None, "q"), ([0.1, 0.2], [1.0], "qd")])
def test_float_evaluate_refuses_wrong_lengths(planar2, q, qd, what):
    with pytest.raises(InputError, match=f"{what}: expected 2 values"):
        planar2.evaluate(q, qd)
