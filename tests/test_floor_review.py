"""Adversarial review of the kinetic floor (lyapkit.certify.floor): ways to get a false d_min accepted.

Every test here fails on the reviewed code (4e35c1b). They share one cause: the floor's structure check
(``kinetic_identity``: "D(q) is exactly the kinetic energy of the model's chain") is cached per model object in
``floor._STRUCTURE``, and reads only the upper triangle of D, while ``D_poly`` and ``J_poly`` are plain mutable
lists (the same situation as the parameters, which a0cf91a made read-only because cached bounds went stale).
"""

from __future__ import annotations

import numpy as np
import sympy as sp

from lyapkit.certify import enclosure as E
from lyapkit.certify import floor as F
from lyapkit.certify.bounds import check_inertia_partition
from test_floor import _arm

Q_PROBE = [sp.Rational(3, 10), sp.Rational(1, 2), sp.Rational(7, 10)]


def _lowest_eig(robot, q):
    D = np.array(robot.evaluate(q)["D"], float)
    return float(np.linalg.eigvalsh((D + D.T) / 2)[0])


def test_floor_still_rechecks_after_D_is_edited_in_place():
    """A floor certified for a model keeps re-verifying after the model's D_poly is edited in place.

    On the spatial 3R arm the floor is d = 0.0594335. After D[3,3] -= 1 (D stays symmetric) D(q) has the
    eigenvalue -0.796 at q = (0.3, 0.5, 0.7), yet kinetic_identity still says D is its chain's kinetic
    energy, check_kinetic_floor accepts d = 0.0594, and the full partition recheck check_inertia_partition
    accepts d_min = 0.0594 with "the kinetic floor d_min decided exactly": a false certificate accepted.
    (On a fresh model the same edit is caught: test_floor::test_another_models_certificate_does_not_verify.)
    """
    robot = _arm("stale-D")
    d, text = F.kinetic_floor(robot)
    assert d is not None and float(d) > 0.05
    R = robot.ring
    robot.D_poly[2][2] = R.reduce(robot.D_poly[2][2] - R.const(sp.Integer(1)))
    low = _lowest_eig(robot, Q_PROBE)
    assert low < -0.7  # D(q) is now indefinite
    ok, detail = check_inertia_partition(robot, d, E.enclosure(robot).hi_struct, text + "|")
    assert not ok, f"d_min = {float(d):.6g} accepted ({detail}) while lambda_min(D(q)) = {low:.3g}"
    assert not F.check_kinetic_floor(robot, d, text)[0], (float(d), low)
    assert not F.kinetic_identity(robot)[0], "D was edited: it is no longer its chain's kinetic energy"


def test_structural_bound_after_rotor_inertia_is_edited_in_place():
    """The structural lower bound min J_ii is accepted after J_poly is edited in place, once the structure was
    checked for the unedited model.

    Spatial 3R arm without rotor inertia; kinetic_identity is decided (True); then J_poly := (1, 1, 1) with D
    unchanged. The enclosure built afterwards takes lo_struct = min J = 1 (the stale identity vouches for
    D - J >= 0), and check_inertia_partition accepts d_min = 1 on the structural (empty) lower partition,
    although lambda_min(D(q)) is about 0.06-0.10 (D was not changed). On a fresh model the same edit gives
    lo_struct = -403/75 (caught): the commit's "no structural bound at all" only holds until a first call.
    """
    robot = _arm("stale-J")
    assert F.kinetic_identity(robot)[0]
    R = robot.ring
    robot.J_poly[:] = [R.const(sp.Integer(1))] * robot.n
    low = _lowest_eig(robot, Q_PROBE)
    assert low < 0.2
    enc = E.enclosure(robot)
    ok, detail = check_inertia_partition(robot, 1, enc.hi_struct, "|")
    assert not ok, f"d_min = 1 accepted by structure ({detail}, lo_struct = {enc.lo_struct}) while lambda_min = {low:.3g}"


def test_identity_reads_only_the_upper_triangle_of_D():
    """kinetic_identity compares only the upper triangle of D_poly, so a model whose lower triangle was
    edited (on a fresh model, nothing cached) is declared "exactly the kinetic energy of its chain" and gets
    a floor.

    Spatial 3R arm, D[3,1] -= 10 (D[1,3] untouched): kinetic_identity -> (True, None), kinetic_floor ->
    d = 0.0594335, check_kinetic_floor accepts it; but robot.evaluate(q)["D"] is no longer the chain's kinetic
    energy and its quadratic form z^T D(q) z has minimum -4.41 |z|^2 at q = (0.3, 0.5, 0.7). (The partition
    recheck refuses the model cleanly: the enclosure raises ModelError "not symmetric".)
    """
    robot = _arm("lower-edit")
    R = robot.ring
    robot.D_poly[2][0] = R.reduce(robot.D_poly[2][0] - R.const(sp.Integer(10)))
    low = _lowest_eig(robot, Q_PROBE)
    assert low < -4
    assert not F.kinetic_identity(robot)[0], "D[3,1] differs from D[1,3]: D is not its chain's kinetic energy"
    d, text = F.kinetic_floor(robot)
    assert d is None or not F.check_kinetic_floor(robot, d, text)[0], (float(d), low)
