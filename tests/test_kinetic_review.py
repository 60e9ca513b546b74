"""Adversarial review of the kinetic floor and ceiling (lyapkit.certify.kinetic): failing tests, one per hole.

What held (no test here): the floor and ceiling against the extreme eigenvalues found by dense sampling plus
Nelder-Mead (and Pinocchio's crba for URDFs) on the UR5, the Panda (7 DOF), PUMA 560, planar2/3, random URDF
trees with tilted / negative axes, rpy joint origins, inertial origins with rpy far off the axes, full
off-diagonal inertias, fixed links merged, branching, massless links, heavy tips, anisotropic inertias,
masses scaled by 1e-3 and 1e3, one joint; random DH / MDH tables with theta and d offsets and rotor inertias;
a symbolic model and one with a pinned parameter. Every one was sound (and tight).

The holes are in what the certificates are decided *against*: the kinetic structure, floor and ceiling are
cached per model object (``_STRUCTURE``, ``_FLOOR``, ``_CEILING``, the enclosure), while the attributes they
were decided from (``D_poly``, ``J_poly``, ``params``) are read-only only against edits in place; assigning the
attribute is allowed, and the rechecks then verify the old certificate against the cached structure of a
model that is gone.
"""

from __future__ import annotations

import numpy as np
import sympy as sp

import lyapkit as lk
from lyapkit.certify import kinetic as F
from lyapkit.certify.bounds import check_inertia_partition
from test_kinetic import _arm

Q_PROBE = [0.3, 0.5, 0.7]


def _eig(robot, q):
    D = np.array(robot.evaluate(q)["D"], float)
    return np.linalg.eigvalsh((D + D.T) / 2)


def test_ceiling_rechecks_after_D_poly_is_reassigned():
    """The spatial 3R arm's ceiling 3.33162 is certified; then ``robot.D_poly = <D with D[1,1] + 10>`` (an
    assignment, not an edit in place: no error). D(q) now has lambda_max = 12.31 at q = (0.3, 0.5, 0.7), yet
    check_kinetic_ceiling(robot, 3.33162, text) and check_inertia_partition(robot, d_min, 3.33162, ...) both
    accept (the structure decided for the old D is cached on the model object)."""
    robot = _arm("review-reassign-D")
    d, text = F.kinetic_floor(robot)
    c, ctext = F.kinetic_ceiling(robot)
    assert c is not None and float(c) < 3.4
    R = robot.ring
    D = [list(row) for row in robot.D_poly]
    D[0][0] = R.reduce(D[0][0] + R.const(sp.Integer(10)))
    robot.D_poly = tuple(tuple(row) for row in D)
    high = _eig(robot, Q_PROBE)[-1]
    assert high > 12
    ok, why = F.check_kinetic_ceiling(robot, c, ctext)
    assert not ok, f"ceiling {float(c):.6g} re-verified ({why}) while lambda_max(D(q)) = {high:.4g}"
    ok, why = check_inertia_partition(robot, d, c, text + "|" + ctext)
    assert not ok, f"d_max = {float(c):.6g} re-verified ({why}) while lambda_max(D(q)) = {high:.4g}"


def test_ceiling_rechecks_after_params_are_reassigned():
    """planar2 (symbolic parameters; the bounds use their values) gets the ceiling 2.93373; then
    ``robot.params = {...masses x 10...}`` (the mapping is read-only, the attribute is not). evaluate() now gives
    lambda_max(D) = 27.24 at q = (0.1, 0.2), and check_kinetic_ceiling(robot, 2.93373, text) still accepts."""
    robot = lk.load_robot("planar2")
    c, ctext = F.kinetic_ceiling(robot)
    assert c is not None and float(c) < 3
    robot.params = {k: (v * 10 if str(k).startswith("m") else v) for k, v in robot.params.items()}
    high = _eig(robot, [0.1, 0.2])[-1]
    assert high > 27
    ok, why = F.check_kinetic_ceiling(robot, c, ctext)
    assert not ok, f"ceiling {float(c):.6g} re-verified ({why}) while lambda_max(D(q)) = {high:.4g}"


def test_floor_mixes_fresh_rotor_inertias_with_the_cached_structure():
    """The structure (D = the chain's kinetic energy + J, with J = 0 here) is cached; check_kinetic_floor reads
    the rotor inertias afresh. After ``robot.J_poly = (1, 1, 1)`` (D_poly untouched, so D(q) is unchanged:
    lambda_min = 0.146 at q = (0.3, 0.5, 0.7)) the floor's own text re-verifies
    d_min = d + 1 = 1.10172: the bound r s_b + J_b uses the new J, the identity was decided with the old."""
    robot = _arm("review-reassign-J")
    d, text = F.kinetic_floor(robot)
    assert d is not None and float(d) < 0.11
    R = robot.ring
    robot.J_poly = tuple(R.const(sp.Integer(1)) for _ in range(robot.n))
    low = _eig(robot, Q_PROBE)[0]
    assert low < 0.2
    ok, why = F.check_kinetic_floor(robot, d + 1, text)
    assert not ok, f"floor {float(d + 1):.6g} re-verified ({why}) while lambda_min(D(q)) = {low:.3g}"


def test_check_kinetic_floor_and_ceiling_take_a_float_bound_without_a_traceback():
    """check_kinetic_floor / check_kinetic_ceiling document '(ok, detail)', but a float bound (0.05) raises
    TypeError('cannot create fmpq from object of type float') from flint.fmpq(d) instead of a clean answer (a
    robustness nit, not a lie: check_inertia_partition raises the same way; reverify_bounds catches it)."""
    robot = _arm("review-float")
    d, text = F.kinetic_floor(robot)
    c, ctext = F.kinetic_ceiling(robot)
    for check, bound, cert in ((F.check_kinetic_floor, 0.05, text), (F.check_kinetic_ceiling, 4.0, ctext)):
        got = check(robot, bound, cert)
        assert isinstance(got, tuple) and len(got) == 2


def test_structural_floor_after_J_poly_is_reassigned_once_the_identity_is_decided():
    """The earlier review's 'stale J' hole, reopened by assignment: kinetic_identity(robot) is decided (J = 0),
    then ``robot.J_poly = (1, 1, 1)`` with D_poly untouched. The enclosure, built afterwards, takes
    lo_struct = min J = 1 on the cached identity, and check_inertia_partition(robot, 1, hi_struct, '|') accepts
    d_min = 1 by structure while lambda_min(D(q)) = 0.146 at q = (0.3, 0.5, 0.7)."""
    from lyapkit.certify import enclosure as E

    robot = _arm("review-reassign-J-struct")
    assert F.kinetic_identity(robot)[0]
    R = robot.ring
    robot.J_poly = tuple(R.const(sp.Integer(1)) for _ in range(robot.n))
    low = _eig(robot, Q_PROBE)[0]
    assert low < 0.2
    enc = E.enclosure(robot)
    ok, why = check_inertia_partition(robot, 1, enc.hi_struct, "|")
    assert not ok, f"d_min = 1 accepted by structure ({why}) while lambda_min(D(q)) = {low:.3g}"
