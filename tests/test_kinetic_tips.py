"""The kinetic floor and ceiling with prismatic joints at the tips (a gripper's fingers).

The arm's bodies get the floor and ceiling of :mod:`lyapkit.certify.kinetic`; each tip's energy
m_f |u_f + v_f|^2 is split by Young's inequality with the stored eps (floor) or delta (ceiling), u_f the tip's
velocity from the arm (|u_f| <= l_f |y|, l_f^2 from Fourier bounds of the Jacobian columns' squared norms).
Checked here: the bounds hold at random configurations within the limits (Pinocchio's ``crba`` for the stock
9-joint panda.urdf), every edited number fails the recheck, a prismatic joint with bodies beyond it and a
massless tip get no floor, and a box beyond the prismatic limits does not use them.
"""

from __future__ import annotations

import numpy as np
import pytest
import sympy as sp

import lyapkit as lk
from conftest import real_urdf_path, states_within_limits
from lyapkit.certify import enclosure as E
from lyapkit.certify import kinetic as F
from lyapkit.certify.bounds import check_spectrum_partition, spectrum_bounds
from lyapkit.dynamics import derive_dynamics
from lyapkit.models.dh import DHRow, chain_from_dh
from test_oracle import needs_pin, pin

HALF = sp.Rational(1, 2)
PI2 = sp.pi / 2


def _link(a, m, inertia):
    return DHRow(a=sp.Integer(a), alpha=PI2, mass=sp.Integer(m), com=sp.Matrix([-HALF * a, 0, 0]),
                 inertia=sp.diag(*inertia))


def _gripper(name="gripper", tip_mass=1, order="RRP"):
    """A spatial arm of two revolute links with full inertias and a prismatic joint (limits [-1, 1]) at the tip,
    or in the middle (``order="RPR"``)."""
    tip = DHRow(kind="prismatic", mass=sp.Integer(tip_mass), com=sp.Matrix([0, 0, sp.Rational(1, 5)]),
                inertia=sp.diag(*[sp.Rational(tip_mass, 50)] * 3), limits=(sp.Integer(-1), sp.Integer(1)))
    first, second = _link(0, 3, [sp.Rational(1, 10)] * 3), _link(1, 2, [sp.Rational(1, 20), sp.Rational(1, 6),
                                                                          sp.Rational(1, 6)])
    rows = [first, second, tip] if order == "RRP" else [first, tip, _link(1, 1, [sp.Rational(1, 50)] * 3)]
    return derive_dynamics(chain_from_dh(name, rows, gravity=sp.Matrix([0, 0, sp.Rational(-981, 100)])))


def _extremes(robot, samples, seed):
    """The smallest and largest eigenvalue of D at random angles and prismatic positions within the limits (the
    limits themselves included)."""
    Q, _ = states_within_limits(robot, samples, seed, corners=0.2)
    ev = np.linalg.eigvalsh(robot.numeric().batch(Q)["D"])
    return float(ev[:, 0].min()), float(ev[:, -1].max())


@pytest.fixture(scope="module")
def gripper():
    return _gripper()


def test_a_prismatic_tip_gets_a_floor_and_a_ceiling_that_hold_and_recheck(gripper):
    d, text = F.kinetic_floor(gripper)
    c, ctext = F.kinetic_ceiling(gripper)
    assert d is not None and d > 0, text
    assert c is not None, ctext
    low, high = _extremes(gripper, 4000, 1)
    assert 0 < float(d) <= low and low / 50 <= float(d), (float(d), low)  # sound, and not vacuous
    # a tip of a sixth of the arm's mass: Young's split costs a factor (the Panda's light fingers: 10 %, below)
    assert high <= float(c) <= 2.5 * high, (float(c), high)
    ok, why = F.check_kinetic_floor(gripper, d, text)
    assert ok and "prismatic tip" in why, why
    ok, why = F.check_kinetic_ceiling(gripper, c, ctext)
    assert ok and "prismatic tip" in why, why


def _with_last(text, value):
    rows = text[1:].split(";")
    last = rows[-1].split(",")
    last[-1] = value
    return text[0] + ";".join(rows[:-1] + [",".join(last)])


def test_an_edited_split_or_a_raised_bound_fails_the_recheck(gripper):
    d, text = F.kinetic_floor(gripper)
    c, ctext = F.kinetic_ceiling(gripper)
    for eps in ("0", "1", "-1/2", "3/2", "1/1000000000000", "999999999999/1000000000000"):
        ok, why = F.check_kinetic_floor(gripper, d, _with_last(text, eps))
        assert not ok, (eps, why)
    for delta in ("0", "-1", "1/1000000000000", "1000000000000"):
        ok, why = F.check_kinetic_ceiling(gripper, c, _with_last(ctext, delta))
        assert not ok, (delta, why)
    assert not F.check_kinetic_floor(gripper, d * 2, text)[0]
    assert not F.check_kinetic_ceiling(gripper, c / 2, ctext)[0]
    rows = text[1:].split(";")
    assert not F.check_kinetic_floor(gripper, d, text[0] + ";".join(rows[:-1] + [rows[-1].split(",")[0]]))[0]
    assert not F.check_kinetic_ceiling(gripper, c, ctext[0] + ";".join(ctext[1:].split(";")[:-1]))[0]


def test_a_prismatic_joint_with_bodies_beyond_it_gets_no_kinetic_bound():
    robot = _gripper("slider", order="RPR")
    assert F.kinetic_identity(robot)[0]  # D - J >= 0 is still known
    for bound in (F.kinetic_floor, F.kinetic_ceiling):
        d, why = bound(robot)
        assert d is None and "bodies beyond it" in why, why


def test_a_massless_tip_gets_no_floor():
    """Its row of D(q) is zero: D is singular everywhere, and no floor may be claimed."""
    robot = _gripper("massless", tip_mass=0)
    d, why = F.kinetic_floor(robot)
    assert d is None, why
    assert _extremes(robot, 200, 2)[0] <= 1e-12
    honest = _gripper("massive")
    d, text = F.kinetic_floor(honest)  # another model's certificate, numbers and all
    assert not F.check_kinetic_floor(robot, d, text)[0]


def test_a_box_beyond_the_prismatic_limits_does_not_use_the_kinetic_bounds(gripper):
    """The tips' Fourier and coefficient bounds hold for |x| <= the limits' extent only."""
    d, text = F.kinetic_floor(gripper)
    inside = E.InertiaEnclosure(gripper, box={2: (-1, 1)})
    beyond = E.InertiaEnclosure(gripper, box={2: (-3, 3)})
    assert inside.within_limits() and not beyond.within_limits()
    b = spectrum_bounds(beyond, max_boxes=200, samples=200)
    assert not b["partition"].startswith(F.FLOOR_TAG)
    ok, why = check_spectrum_partition(beyond, d, beyond.hi_struct, text + "|")
    assert not ok and "beyond the prismatic" in why, why
    assert check_spectrum_partition(inside, d, inside.hi_struct, text + "|")[0]


@needs_pin
def test_the_stock_panda_urdf_bounds_hold_against_pinocchio():
    """The 9-joint panda.urdf (two prismatic fingers, limits [0, 0.04]): floor and ceiling against crba at 20,000
    configurations, a tenth of them with the fingers at each limit."""
    path = real_urdf_path("panda")
    robot = lk.load_robot(str(path))
    d, text = F.kinetic_floor(robot)
    c, ctext = F.kinetic_ceiling(robot)
    assert d is not None and c is not None, (text, ctext)
    model = pin.buildModelFromUrdf(str(path))
    assert model.nv == robot.n == 9
    data = model.createData()
    rng = np.random.default_rng(9)
    S = 20_000
    Q = rng.uniform(-np.pi, np.pi, (S, 9))
    Q[:, 7:] = rng.uniform(0, 0.04, (S, 2))
    Q[: S // 10, 7:], Q[S // 10: S // 5, 7:] = 0.0, 0.04
    lo, hi = np.inf, -np.inf
    for k in range(S):
        m = pin.crba(model, data, Q[k])
        ev = np.linalg.eigvalsh(np.triu(m) + np.triu(m, 1).T)
        lo, hi = min(lo, ev[0]), max(hi, ev[-1])
    assert 0 < float(d) <= lo and hi <= float(c), (float(d), lo, float(c), hi)
    assert float(c) <= 1.1 * hi and float(d) >= lo / 20, (float(d), lo, float(c), hi)


def test_a_prismatic_tip_without_limits_gets_no_kinetic_bound_and_no_traceback():
    tip = DHRow(kind="prismatic", mass=sp.Integer(1), inertia=sp.diag(*[sp.Rational(1, 50)] * 3))
    rows = [_link(0, 3, [sp.Rational(1, 10)] * 3), _link(1, 2, [sp.Rational(1, 20), sp.Rational(1, 6), sp.Rational(1, 6)]),
            tip]
    robot = derive_dynamics(chain_from_dh("unlimited", rows))
    for bound in (F.kinetic_floor, F.kinetic_ceiling):
        d, why = bound(robot)
        assert d is None and "limits" in why, why
    ok, why = F.check_kinetic_floor(robot, 1, F.FLOOR_TAG + "1")
    assert not ok and "limits" in why, why


def test_an_overflowing_cholesky_is_not_ok_and_prints_no_warning():
    """The xarm7 and panda_collision.urdf runs printed numpy's 'overflow encountered in multiply' from the float
    Cholesky: an overflow makes a pivot -inf or NaN, which is refused, and is no news for the user."""
    import warnings

    from lyapkit.certify.psd import cholesky_certifies, factor

    A = np.array([[[1e300, 1e300 * 0.9], [1e300 * 0.9, 1e300]], [[1e-3, 1e308], [1e308, 1e-3]],
                  [[2.0, 1.0], [1.0, 2.0]]])
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        _, ok = factor(A)
        proved = cholesky_certifies(A, np.zeros(3))
    assert list(ok) == [True, False, True] and list(proved) == [True, False, True]


def test_the_solver_s_inaccurate_warning_is_not_printed(monkeypatch):
    """cvxpy's 'Solution may be inaccurate' (seen on the UR10) reached the user's terminal; the floor's numbers are
    decided exactly whatever the solver says, so it is kept out of the output."""
    import warnings

    import cvxpy as cp

    def noisy(self, *a, **k):
        warnings.warn("Solution may be inaccurate. Try another solver", UserWarning)
        return None

    bodies = F.kinetic_structure(lk.load_robot("puma560"))[0]
    monkeypatch.setattr(cp.Problem, "solve", noisy)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert F._floor_solve(bodies) is None  # no solution: no floor, and no warning
