"""Dynamics against an independent oracle: Pinocchio (test-only dependency).

UR5 and Panda come from example-robot-data's URDFs; the PUMA 560 is built in
Pinocchio joint by joint from the same DH table (with the reflected rotor
inertia as Pinocchio's ``armature``), so the comparison exercises our DH
conventions, inertia handling and rotor inertia independently.
"""

from __future__ import annotations

import numpy as np
import pytest

import lyapkit as lk
from conftest import real_urdf_path

pin = pytest.importorskip("pinocchio")

RTOL = 1e-9


def _compare(robot, model, states):
    data = model.createData()
    for q, qd in states:
        ours = robot.evaluate(q, qd)
        M = pin.crba(model, data, np.asarray(q))
        M = np.triu(M) + np.triu(M, 1).T
        g = pin.computeGeneralizedGravity(model, data, np.asarray(q))
        cqd = pin.nonLinearEffects(model, data, np.asarray(q), np.asarray(qd)) - g
        for name, a, b in (("D", ours["D"], M), ("g", ours["g"], g), ("C qd", ours["Cqd"], cqd)):
            scale = max(np.abs(b).max(), 1e-12)
            assert np.abs(a - b).max() <= RTOL * scale, (name, np.abs(a - b).max(), scale)


def _states(n, rng, k=5):
    return [(rng.uniform(-np.pi, np.pi, n), rng.uniform(-2, 2, n)) for _ in range(k)]


@pytest.mark.parametrize("name", ["ur5", "panda"])
def test_urdf_dynamics_match_pinocchio(name):
    path = real_urdf_path(name)
    robot = lk.load_robot(str(path))
    model = pin.buildModelFromUrdf(str(path))
    assert model.nv == robot.n
    assert [model.names[i] for i in range(1, model.njoints)] == [j["name"] for j in robot.joints]
    rng = np.random.default_rng(7)
    states = _states(robot.n, rng)
    if name == "panda":  # keep the prismatic fingers inside their range
        for q, _ in states:
            q[-2:] = rng.uniform(0, 0.04, 2)
    _compare(robot, model, states)


def _f(M):
    return np.array(M.tolist(), dtype=float)


def _pinocchio_from_chain(chain, params):
    """A Pinocchio model with the same kinematic tree as a lyapkit DH chain."""
    model = pin.Model()
    g = _f(chain.gravity.subs(params)).ravel()
    model.gravity = pin.Motion(g, np.zeros(3))
    parent_after = np.eye(4)
    parent = 0
    for b in chain.bodies:
        assert b.kind == "revolute" and b.offset == 0
        before = _f(b.before.subs(params))
        place = parent_after @ before
        jid = model.addJoint(parent, pin.JointModelRZ(), pin.SE3(place[:3, :3], place[:3, 3]), b.joint)
        after = _f(b.after.subs(params))
        Y = pin.Inertia(float(b.mass.subs(params)), _f(b.com.subs(params)).ravel(), _f(b.inertia.subs(params)))
        model.appendBodyToJoint(jid, pin.SE3(after[:3, :3], after[:3, 3]).act(Y), pin.SE3.Identity())
        parent, parent_after = jid, after
    model.armature = np.array([float(b.reflected_inertia.subs(params)) for b in chain.bodies])
    return model


def test_puma560_matches_pinocchio_built_from_the_same_dh_table():
    robot = lk.load_robot("puma560")
    model = _pinocchio_from_chain(robot.chain, robot.params)
    _compare(robot, model, _states(6, np.random.default_rng(3)))


def test_planar3_symbolic_matches_pinocchio():
    robot = lk.load_robot("planar3")
    model = _pinocchio_from_chain(robot.chain, robot.params)
    _compare(robot, model, _states(3, np.random.default_rng(5)))
