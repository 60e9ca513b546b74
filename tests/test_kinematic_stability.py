"""Kinematic instability of the Raibert-Craig hybrid law (An & Hollerbach, ICRA 1987), decided exactly.

Known answer reproduced here: the hybrid law that applies the selection in joint space through J^-1
(tau = K_p J^-1 S (x_d - x) - K_v J^-1 S J qd + g) is unstable for a revolute arm in some configurations
(C. An, J. Hollerbach, "Kinematic stability issues in force control of manipulators", ICRA 1987;
W. D. Fisher, M. S. Mujtaba, "Hybrid position/force control: a correct formulation", IJRR 11(4), 1992),
while the task-space inverse-dynamics hybrid law is not.
"""

from __future__ import annotations

import flint
import numpy as np
import pytest

import lyapkit as lk
from lyapkit.control.kinematic_stability import (find_unstable_configuration, inverse_dynamics_linearisation,
                                                 joint_selection_linearisation, kinematic_stability, pythagorean,
                                                 rank1_factor, unstable_eigenvalues)
from lyapkit.control.spectrum import routh_rhp_count, spectrum, sturm_isolate
from lyapkit.errors import InputError

KP, KV = 100, 20
S_X = [1, 0]
#: the configuration the search returns for S = diag(1, 0), K_p = 100 I, K_v = 20 I (t = -3/2, 3/4)
Q_BAD = [pythagorean("-3/2"), pythagorean("3/4")]
Q_GOOD = [pythagorean(0), pythagorean(1)]  # q = (0, pi/2)


@pytest.fixture(scope="module")
def robot():
    return lk.load_robot("planar2")


@pytest.fixture(scope="module")
def found(robot):
    return find_unstable_configuration(robot, S_X, KP, KV)


def _floats(A):
    return np.array([[float(x.p) / float(x.q) for x in row] for row in A.tolist()])


def test_rank1_closed_form_equals_exact_charpoly(robot):
    for q in (Q_BAD, Q_GOOD, [pythagorean("1/3"), pythagorean("-2")], [pythagorean("5"), pythagorean("2/7")]):
        for S in ([1, 0], [0, 1]):
            for kp, kv in ((KP, KV), ([100, 10], [20, 2]), ([10, 100], [7, 3])):
                f = rank1_factor(robot, None, q, S, kp, kv)
                A = joint_selection_linearisation(robot, None, q, S, kp, kv)
                assert f["vTu"] == 1
                assert f["charpoly"] == str(A.charpoly())


def test_linearisation_terms(robot):
    """A = [[0, I], [-D^-1 K_p P, -D^-1 K_v P]], P = J^-1 S J a projection, at q* = (0, pi/2) by hand."""
    A = _floats(joint_selection_linearisation(robot, None, Q_GOOD, S_X, KP, KV))
    D = np.array([[5 / 3, 1 / 3], [1 / 3, 1 / 3]])  # planar2 at q2 = pi/2 (m = l = 1, lc = 1/2, I = 1/12)
    J = np.array([[-1.0, -1.0], [1.0, 0.0]])  # J at q1 = 0, q2 = pi/2
    P = np.linalg.solve(J, np.diag(S_X) @ J)
    assert np.allclose(P @ P, P) and not np.allclose(P, P.T)
    assert np.allclose(A[:2], np.hstack([np.zeros((2, 2)), np.eye(2)]))
    assert np.allclose(A[2:], np.hstack([-np.linalg.solve(D, KP * P), -np.linalg.solve(D, KV * P)]))


def test_found_configuration_is_certified_unstable(found):
    assert found.verdict == "fails"
    c = found.configuration
    assert (c["cos"], c["sin"]) == (["-5/13", "7/25"], ["-12/13", "24/25"])
    sp_ = found.spectrum
    assert sp_.rhp_count == 1 and sp_.routh_count == 1
    assert sp_.zero_multiplicity == 2 and sp_.zero_geometric == 1  # the free direction: a Jordan block
    e = found.eigenvalue
    lo, hi = (flint.fmpq(*map(int, x.split("/"))) for x in e["interval"])
    assert 0 < lo < hi and hi - lo < flint.fmpq(1, 10**12)
    # the exact factor changes sign on the isolating interval: a root is inside, for certain
    f = flint.fmpq_poly([-8330100, -1666020, 1615471])
    assert e["factor"] == str(f) and f(lo) * f(hi) < 0
    assert found.rank1["b"] < 0 and found.rank1["a"] < 0
    assert found.rank1["b"] == flint.fmpq(-8330100, 1615471)
    assert found.searched > 2000 and 0 < found.unstable_count < found.searched
    assert abs(found.growth_rate - 2.84423775) < 1e-7
    d = found.to_dict()
    assert d["verdict"] == "fails" and d["method"] == "exact characteristic polynomial, certified root enclosure"
    assert "Re > 0 certified" in found.describe()
    chk = found.as_check()
    assert chk.verdict == "fails" and chk.counterexample["cos"] == ["-5/13", "7/25"]


def test_numpy_eigenvalues_agree(robot, found):
    A = _floats(joint_selection_linearisation(robot, None, Q_BAD, S_X, KP, KV))
    w = np.linalg.eigvals(A)
    top = max(w, key=lambda z: z.real)
    lo, hi = (float(x) for x in found.eigenvalue["re"])
    assert lo - 1e-9 <= top.real <= hi + 1e-9 and abs(top.imag) < 1e-9
    # the double eigenvalue 0 is a Jordan block: rounding A to floats splits it by about sqrt(eps ||A||)
    # (+-1.9e-6 with numpy 2.4), so "unstable" is counted above that noise
    assert sum(1 for z in w if z.real > 1e-4) == 1


def test_inverse_dynamics_law_has_no_rhp_root_at_the_same_configuration(robot, found):
    con = found.contrast
    assert con.rhp_count == 0 and con.routh_count == 0
    assert con.charpoly == "x^4 + 20*x^3 + 100*x^2"  # decoupled: x^2 (x^2 + k_v x + k_p)
    A = inverse_dynamics_linearisation(robot, None, Q_BAD, S_X, KP, KV)
    assert unstable_eigenvalues(A).classification == "marginal"  # x^2 from the free direction, as for Raibert-Craig
    full = unstable_eigenvalues(inverse_dynamics_linearisation(robot, None, Q_BAD, [1, 1], KP, KV))
    assert full.classification == "stable"


def test_stable_configurations_are_classified_stable(robot):
    good = kinematic_stability(robot, Q_GOOD, S_X, KP, KV)
    assert good.verdict == "holds" and good.spectrum.rhp_count == 0 and good.rank1["b"] > 0
    assert good.spectrum.classification == "marginal"  # the double 0 of the free direction stays
    # with every direction position-controlled P = I: asymptotically stable even at the bad configuration
    full = unstable_eigenvalues(joint_selection_linearisation(robot, None, Q_BAD, [1, 1], KP, KV))
    assert full.classification == "stable" and full.rhp_count == 0


def test_force_loop_in_contact(robot):
    """Optional extension: a spring k_e along (I - S), force gain k_f, force-direction damping b_f."""
    undamped = unstable_eigenvalues(joint_selection_linearisation(robot, None, Q_BAD, S_X, KP, KV, k_e=1000))
    assert undamped.rhp_count == 2 and undamped.rhp_roots[0]["im"] != ["0", "0"]  # a complex pair
    w = np.linalg.eigvals(_floats(joint_selection_linearisation(robot, None, Q_BAD, S_X, KP, KV, k_e=1000)))
    assert sum(1 for z in w if z.real > 1e-6) == 2
    damped = unstable_eigenvalues(joint_selection_linearisation(robot, None, Q_BAD, S_X, KP, KV, k_e=1000, k_f=1,
                                                                b_f=50))
    assert damped.classification == "stable"


def test_simulation_error_grows_at_the_certified_rate(robot, found):
    from lyapkit.simulate.kinematic_growth import simulate_hybrid_growth

    q = found.configuration["angles"]
    lam = found.growth_rate
    generic = simulate_hybrid_growth(robot, q, S_X, KP, KV, duration=1.5, perturbation=1e-6)
    assert generic.grows and abs(generic.rate - lam) < 0.1 * lam
    A = _floats(joint_selection_linearisation(robot, None, Q_BAD, S_X, KP, KV))
    w, V = np.linalg.eig(A)
    mode = simulate_hybrid_growth(robot, q, S_X, KP, KV, duration=1.0, perturbation=1e-6,
                                  direction=V[:, int(np.argmax(w.real))])
    assert abs(mode.rate - lam) < 0.01 * lam and abs(mode.rate_q - lam) < 0.01 * lam
    idl = simulate_hybrid_growth(robot, q, S_X, KP, KV, law="inverse-dynamics", duration=1.5, perturbation=1e-6)
    assert not idl.grows and idl.dq.max() < 3e-6 and idl.task_error[-1] < 1e-9


def test_spectrum_primitives():
    assert [(str(a), str(b)) for a, b in sturm_isolate(flint.fmpq_poly([-2, 0, 1]), flint.fmpq(1, 4))] == \
        [("-3/2", "-5/4"), ("5/4", "3/2")]
    assert routh_rhp_count(flint.fmpq_poly([1, 0, 1])) is None  # roots on the axis: singular table
    pair = spectrum([[1, -5], [5, 1]])  # 1 +- 5i
    assert pair.rhp_count == 2 and pair.routh_count == 2 and pair.classification == "unstable"
    centre = spectrum([[0, 1], [-1, 0]])  # +- i: decided exactly on the axis
    assert centre.rhp_count == 0 and centre.axis_count == 2 and centre.classification == "marginal"


def test_bad_input(robot):
    with pytest.raises(InputError, match="S: expected a diagonal selection"):
        joint_selection_linearisation(robot, None, Q_GOOD, [2, 0], KP, KV)
    with pytest.raises(InputError, match=r"q1: cos\^2 \+ sin\^2"):
        joint_selection_linearisation(robot, None, [(1, 1), Q_GOOD[1]], S_X, KP, KV)
    with pytest.raises(InputError, match="singular"):
        joint_selection_linearisation(robot, None, [Q_GOOD[0], pythagorean(0)], S_X, KP, KV)
    with pytest.raises(InputError, match="K_p: expected 2 diagonal entries"):
        joint_selection_linearisation(robot, None, Q_GOOD, S_X, [1, 2, 3], KV)
    with pytest.raises(InputError, match="exactly one position-controlled direction"):
        rank1_factor(robot, None, Q_GOOD, [1, 1], KP, KV)
