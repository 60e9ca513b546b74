"""Adversarial review of the kinetic floor and ceiling (lyapkit.certify.kinetic): holes found, each fixed (the
tests failed before their fixes).

What held (no test here): the floor and ceiling against the extreme eigenvalues found by dense sampling plus
Nelder-Mead (and Pinocchio's crba for URDFs) on the UR5, the Panda (7 DOF), PUMA 560, planar2/3, random URDF
trees with tilted / negative axes, rpy joint origins, inertial origins with rpy far off the axes, full
off-diagonal inertias, fixed links merged, branching, massless links, heavy tips, anisotropic inertias,
masses scaled by 1e-3 and 1e3, one joint; random DH / MDH tables with theta and d offsets and rotor inertias;
a symbolic model and one with a pinned parameter. Every one was sound (and tight).

The holes were in what the certificates are decided *against*: the kinetic structure, floor and ceiling are
cached per model object, and the attributes they were decided from (``D_poly``, ``J_poly``, ``params``) could
be reassigned (they were only safe against edits in place), after which the rechecks verified the old
certificate against the cached structure of a model that was gone. Now a model's defining attributes are set
once (assigning one raises), and the same change made properly (a new model) is decided afresh. Also fixed: a
float bound raised a TypeError; the recursion check compared the linear parts of the velocities only.
"""

from __future__ import annotations

import numpy as np
import pytest
import sympy as sp

import lyapkit as lk
from lyapkit.certify import enclosure as E
from lyapkit.certify import kinetic as F
from lyapkit.certify.bounds import check_inertia_partition
from conftest import with_polys
from test_kinetic import _arm, _set

Q_PROBE = [0.3, 0.5, 0.7]


def _eig(robot, q):
    D = np.array(robot.evaluate(q)["D"], float)
    return np.linalg.eigvalsh((D + D.T) / 2)


def test_ceiling_does_not_recheck_for_another_D():
    """Was: the spatial 3R arm's ceiling 3.33162 was certified, then ``robot.D_poly = <D with D[1,1] + 10>``
    (lambda_max(D(q)) = 12.31 at q = (0.3, 0.5, 0.7)), and check_kinetic_ceiling and check_inertia_partition
    both still accepted 3.33162. Now the assignment raises; the model with that D rejects the certificate."""
    robot = _arm("review-reassign-D")
    d, text = F.kinetic_floor(robot)
    c, ctext = F.kinetic_ceiling(robot)
    assert c is not None and float(c) < 3.4
    R = robot.ring
    with pytest.raises(AttributeError, match="read-only"):
        robot.D_poly = robot.D_poly
    edited = with_polys(robot, D_poly=lambda D: _set(D, 0, 0, R.reduce(D[0][0] + R.const(sp.Integer(10)))))
    high = _eig(edited, Q_PROBE)[-1]
    assert high > 12
    ok, why = F.check_kinetic_ceiling(edited, c, ctext)
    assert not ok, f"ceiling {float(c):.6g} re-verified ({why}) while lambda_max(D(q)) = {high:.4g}"
    ok, why = check_inertia_partition(edited, d, c, text + "|" + ctext)
    assert not ok, f"d_max = {float(c):.6g} re-verified ({why}) while lambda_max(D(q)) = {high:.4g}"


def test_ceiling_does_not_recheck_for_other_parameter_values():
    """Was: planar2's ceiling 2.93373, then ``robot.params = {...masses x 10...}`` (lambda_max(D) = 27.24 at
    q = (0.1, 0.2)), and check_kinetic_ceiling still accepted 2.93373. Now the assignment raises; the model
    loaded with those values rejects the certificate."""
    robot = lk.load_robot("planar2")
    c, ctext = F.kinetic_ceiling(robot)
    assert c is not None and float(c) < 3
    heavy = {str(k): (v * 10 if str(k).startswith("m") else v) for k, v in robot.params.items()}
    with pytest.raises(AttributeError, match="read-only"):
        robot.params = heavy
    other = lk.load_robot("planar2", params=heavy)
    high = _eig(other, [0.1, 0.2])[-1]
    assert high > 27
    ok, why = F.check_kinetic_ceiling(other, c, ctext)
    assert not ok, f"ceiling {float(c):.6g} re-verified ({why}) while lambda_max(D(q)) = {high:.4g}"


def test_floor_and_structural_bound_do_not_use_rotors_the_identity_was_not_decided_with():
    """Was: with the structure decided for J = 0, ``robot.J_poly = (1, 1, 1)`` (D unchanged: lambda_min = 0.146 at
    q = (0.3, 0.5, 0.7)) made the floor's own text re-verify d_min = d + 1 = 1.10172 (check_kinetic_floor read
    the new J), and the enclosure take lo_struct = min J = 1, accepted by check_inertia_partition on the
    structural partition. Now the assignment raises; the model with those rotors and the old D is not its
    chain's kinetic energy, so it gets neither."""
    robot = _arm("review-reassign-J")
    d, text = F.kinetic_floor(robot)
    assert d is not None and float(d) < 0.11 and F.kinetic_identity(robot)[0]
    R = robot.ring
    ones = tuple(R.const(sp.Integer(1)) for _ in range(robot.n))
    with pytest.raises(AttributeError, match="read-only"):
        robot.J_poly = ones
    edited = with_polys(robot, J_poly=ones)
    low = _eig(edited, Q_PROBE)[0]
    assert low < 0.2
    ok, why = F.check_kinetic_floor(edited, d + 1, text)
    assert not ok, f"floor {float(d + 1):.6g} re-verified ({why}) while lambda_min(D(q)) = {low:.3g}"
    ok, why = check_inertia_partition(edited, 1, E.enclosure(edited).hi_struct, "|")
    assert not ok, f"d_min = 1 accepted by structure ({why}) while lambda_min(D(q)) = {low:.3g}"


def test_a_float_bound_gets_an_answer_not_a_traceback():
    """Was: check_kinetic_floor / check_kinetic_ceiling (documented to return (ok, detail)) and
    check_inertia_partition raised TypeError for a float bound. Now a float is taken at its exact binary value."""
    robot = _arm("review-float")
    d, text = F.kinetic_floor(robot)
    c, ctext = F.kinetic_ceiling(robot)
    assert F.check_kinetic_floor(robot, 0.05, text) == (True, F.check_kinetic_floor(robot, d, text)[1])
    assert not F.check_kinetic_ceiling(robot, 1.0, ctext)[0]
    assert F.check_kinetic_ceiling(robot, float(c) * 2, ctext)[0]
    assert not F.check_kinetic_floor(robot, float("nan"), text)[0]
    assert check_inertia_partition(robot, 0.05, float(c) * 2, text + "|" + ctext)[0]
    assert not check_inertia_partition(robot, "x", 1.0, text + "|" + ctext)[0]
