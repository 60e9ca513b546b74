"""Adversarial review of the kinetic floor (lyapkit.certify.kinetic): holes found, each fixed (the tests failed
before their fixes).

The review's three holes shared one cause: the structure check (``kinetic_identity``: "D(q) is exactly the
kinetic energy of the model's chain") was decided once per model object, while ``D_poly`` and ``J_poly`` were
plain lists that could be edited in place afterwards, and it read only the upper triangle of D. Now a model's
exact forms are tuples (an edit in place raises; a model with other forms is a new model, whose structure is
decided afresh), and the identity requires D symmetric.
"""

from __future__ import annotations

import numpy as np
import pytest
import sympy as sp

from lyapkit.certify import enclosure as E
from lyapkit.certify import kinetic as F
from lyapkit.certify.bounds import check_inertia_partition
from conftest import with_polys
from test_kinetic import _arm, _set

Q_PROBE = [sp.Rational(3, 10), sp.Rational(1, 2), sp.Rational(7, 10)]


def _lowest_eig(robot, q):
    D = np.array(robot.evaluate(q)["D"], float)
    return float(np.linalg.eigvalsh((D + D.T) / 2)[0])


def test_floor_does_not_recheck_after_D_is_edited():
    """Was: after D[3,3] -= 1 in place (D(q) then has the eigenvalue -0.796 at q = (0.3, 0.5, 0.7)) the floor
    d = 0.0594 certified before the edit still re-verified, through check_inertia_partition too. Now the edit
    in place raises, and the edited model (a new model) gets neither the old certificate nor a floor."""
    robot = _arm("stale-D")
    d, text = F.kinetic_floor(robot)
    assert d is not None and float(d) > 0.05
    R = robot.ring
    with pytest.raises(TypeError):
        robot.D_poly[2][2] = R.reduce(robot.D_poly[2][2] - R.const(sp.Integer(1)))
    edited = with_polys(robot, D_poly=lambda D: _set(D, 2, 2, R.reduce(D[2][2] - R.const(sp.Integer(1)))))
    low = _lowest_eig(edited, Q_PROBE)
    assert low < -0.7  # D(q) is indefinite
    ok, detail = check_inertia_partition(edited, d, E.enclosure(edited).hi_struct, text + "|")
    assert not ok, f"d_min = {float(d):.6g} accepted ({detail}) while lambda_min(D(q)) = {low:.3g}"
    assert not F.check_kinetic_floor(edited, d, text)[0]
    assert not F.kinetic_identity(edited)[0]


def test_no_structural_bound_after_the_rotor_inertia_is_edited():
    """Was: with the identity decided first and J_poly := (1, 1, 1) in place afterwards (D unchanged), the
    enclosure took lo_struct = min J = 1 and check_inertia_partition accepted d_min = 1 on the structural
    partition while lambda_min(D(q)) is about 0.06-0.10. Now the edit in place raises, and the model with those
    rotors but the old D is not its chain's kinetic energy: no structural bound."""
    robot = _arm("stale-J")
    assert F.kinetic_identity(robot)[0]
    R = robot.ring
    with pytest.raises(TypeError):
        robot.J_poly[0] = R.const(sp.Integer(1))
    edited = with_polys(robot, J_poly=[R.const(sp.Integer(1))] * robot.n)
    low = _lowest_eig(edited, Q_PROBE)
    assert low < 0.2
    enc = E.enclosure(edited)
    ok, detail = check_inertia_partition(edited, 1, enc.hi_struct, "|")
    assert not ok, f"d_min = 1 accepted by structure ({detail}, lo_struct = {enc.lo_struct}) while lambda_min = {low:.3g}"


def test_identity_reads_the_lower_triangle_of_D_too():
    """Was: kinetic_identity compared only the upper triangle, so D[3,1] -= 10 (D[1,3] untouched) was declared
    "exactly the kinetic energy of its chain" and got the floor 0.0594, while z^T D(q) z reaches -4.41 |z|^2 at
    q = (0.3, 0.5, 0.7). Now D must be symmetric."""
    robot = _arm("lower-edit")
    R = robot.ring
    edited = with_polys(robot, D_poly=lambda D: _set(D, 2, 0, R.reduce(D[2][0] - R.const(sp.Integer(10)))))
    assert _lowest_eig(edited, Q_PROBE) < -4
    ok, why = F.kinetic_identity(edited)
    assert not ok and "symmetric" in why, why
    assert F.kinetic_floor(edited)[0] is None
