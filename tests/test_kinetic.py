"""The kinetic floor (lyapkit.certify.kinetic): d I <= D(q) on the whole torus, from one exact certificate.

* It holds: at random configurations of a spatial 3R arm and of the UR5 no eigenvalue of D is below it
  (the Panda's is checked against Pinocchio's crba at 100,000 configurations in test_bounds_certified).
* Every way of making it lie fails: a higher d, edited or truncated numbers, another model's certificate,
  a model whose D is not its chain's kinetic energy, a massless tip (D singular), a prismatic joint.
"""

from __future__ import annotations

import flint
import numpy as np
import pytest
import sympy as sp

import lyapkit as lk
from lyapkit.certify import enclosure as E
from lyapkit.certify import kinetic as F
from lyapkit.certify.bounds import check_inertia_partition, inertia_bounds
from lyapkit.dynamics import derive_dynamics
from lyapkit.models.dh import DHRow, chain_from_dh
from conftest import real_urdf_path

HALF = sp.Rational(1, 2)
PI2 = sp.pi / 2


def _arm(name="spatial3", tip_inertia=True, prismatic=False):
    """A spatial 3R arm (twists pi/2) with full inertias; optionally a tip without inertia or a prismatic joint."""
    def link(a, m, I):
        return DHRow(a=sp.Integer(a), alpha=PI2, mass=sp.Integer(m), com=sp.Matrix([-HALF * a, 0, 0]),
                     inertia=sp.diag(*I))
    rows = [link(0, 3, [sp.Rational(1, 10)] * 3), link(1, 2, [sp.Rational(1, 20), sp.Rational(1, 6), sp.Rational(1, 6)])]
    if prismatic:
        rows.append(DHRow(kind="prismatic", mass=sp.Integer(1), inertia=sp.diag(*[sp.Rational(1, 50)] * 3),
                          limits=(sp.Integer(-1), sp.Integer(1))))
    elif tip_inertia:
        rows.append(link(1, 1, [sp.Rational(1, 50), sp.Rational(1, 12), sp.Rational(1, 12)]))
    else:
        rows.append(DHRow(a=sp.Integer(1)))
    return derive_dynamics(chain_from_dh(name, rows, gravity=sp.Matrix([0, 0, sp.Rational(-981, 100)])))


def _lowest(robot, samples, seed):
    rng = np.random.default_rng(seed)
    Q = rng.uniform(-np.pi, np.pi, (samples, robot.n))
    return min(np.linalg.eigvalsh(np.array(robot.evaluate(q)["D"], float))[0] for q in Q)


def test_floor_holds_at_random_configurations_and_rechecks():
    robot = _arm()
    d, text = F.kinetic_floor(robot)
    assert d is not None and d > 0, text
    low = _lowest(robot, 3000, 1)
    assert float(d) <= low, (float(d), low)
    assert float(d) >= 0.5 * low  # not a vacuous bound
    assert F.check_kinetic_floor(robot, d, text) == (True, F.check_kinetic_floor(robot, d, text)[1])
    assert F.check_kinetic_floor(robot, d, text)[0]


def test_ur5_floor_is_within_one_percent_of_the_smallest_eigenvalue_seen():
    robot = lk.load_robot(str(real_urdf_path("ur5")))
    d, text = F.kinetic_floor(robot)
    low = _lowest(robot, 2000, 2)
    assert float(d) <= low <= 1.01 * float(d) + 1e-3 * low, (float(d), low)
    b = inertia_bounds(robot)  # the floor is what d_min is, and the box search for it is skipped
    assert b["d_min"] == d and b["partition"].startswith(F.FLOOR_TAG)
    ok, detail = check_inertia_partition(robot, b["d_min"], b["d_max"], b["partition"])
    assert ok and "kinetic floor" in detail, detail


def test_a_higher_or_edited_floor_fails():
    robot = _arm()
    d, text = F.kinetic_floor(robot)
    ok, why = F.check_kinetic_floor(robot, d * flint.fmpq(101, 100), text)
    assert not ok and "not positive semidefinite" in why, why
    assert not F.check_kinetic_floor(robot, -d, text)[0]
    rows = text[1:].split(";")
    zeroed = F.FLOOR_TAG + ";".join([",".join(["0"] * 8)] + rows[1:])
    ok, why = F.check_kinetic_floor(robot, d, zeroed)
    assert not ok and "joint 1" in why, why
    halved = rows[:]
    nums = halved[1].split(",")
    nums[6] = "0"  # alpha of joint 2 removed: its inequality no longer closes
    halved[1] = ",".join(nums)
    assert not F.check_kinetic_floor(robot, d, F.FLOOR_TAG + ";".join(halved))[0]
    for bad in (text[:-3], F.FLOOR_TAG + ";".join(rows[:-1]), text.replace(",", ",x", 1), text[1:], text + ";1"):
        ok, why = F.check_kinetic_floor(robot, d, bad)
        assert not ok, bad
    ok, why = check_inertia_partition(robot, d * 2, E.enclosure(robot).hi_struct, text + "|")
    assert not ok and "does not re-verify" in why, why


def test_another_models_certificate_does_not_verify():
    robot, other = _arm(), _arm("other")
    d, text = F.kinetic_floor(robot)
    other.D_poly[2][2] = other.ring.reduce(other.D_poly[2][2] - other.ring.const(sp.Rational(1, 100)))
    ok, why = F.kinetic_identity(other)
    assert not ok and "D[3,3]" in why, why
    ok, why = F.check_kinetic_floor(other, d, text)
    assert not ok and "does not apply" in why, why
    assert F.kinetic_floor(other)[0] is None
    enc = E.InertiaEnclosure(other)
    assert enc.lo_struct < 0  # nothing structural is known of a D that is not its chain's kinetic energy


def test_no_floor_for_a_massless_tip_or_a_prismatic_joint():
    d, why = F.kinetic_floor(_arm("tipless", tip_inertia=False))
    assert d is None and "singular" in why, why
    robot = _arm("prismatic", prismatic=True)
    assert F.kinetic_identity(robot)[0]  # D - J >= 0 is still known
    d, why = F.kinetic_floor(robot)
    assert d is None and "prismatic" in why, why


@pytest.mark.parametrize("name", ["planar2", "puma560"])
def test_builtin_models_are_their_chains_kinetic_energy(name):
    ok, why = F.kinetic_identity(lk.load_robot(name))
    assert ok, why
