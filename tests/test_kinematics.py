"""Task-space kinematics: textbook closed forms, exact identities, a Pinocchio oracle.

Planar elbow: M. W. Spong, S. Hutchinson, M. Vidyasagar, *Robot Modeling and
Control*, 2nd ed., Wiley 2020, sec. 3.3.1 (x = l1 c1 + l2 c12, y = l1 s1 +
l2 s12) and sec. 4.9 (det J = l1 l2 s2: singular when the arm is stretched
or folded). The Pinocchio oracle mirrors tests/test_oracle.py: UR5 from
example-robot-data's URDF, the PUMA 560 built from the textbook DH transforms.
"""

from __future__ import annotations

import numpy as np
import pytest
import sympy as sp

import lyapkit as lk
from conftest import real_urdf_path
from lyapkit.kinematics import task_space
from test_oracle import DH_FILES, dh_standard, pinocchio_from_dh, read_robot

try:
    import pinocchio as pin
except ImportError:
    pin = None

needs_pin = pytest.mark.skipif(pin is None, reason="pinocchio (test-only dependency) is not installed")


@pytest.fixture(scope="module")
def planar2():
    return lk.load_robot("planar2")


def _sym(name):
    return sp.Symbol(name, real=True)


def test_planar2_forward_kinematics_is_the_textbook_formula(planar2):
    ts = task_space(planar2)
    R = planar2.ring
    q1, q2 = planar2.q
    l1, l2 = (next(s for s in planar2.param_symbols if str(s) == n) for n in ("l1", "l2"))
    x = l1 * sp.cos(q1) + l2 * sp.cos(q1 + q2)  # Spong et al. 2020, eq. (3.22)
    y = l1 * sp.sin(q1) + l2 * sp.sin(q1 + q2)
    assert ts.coords == ("x", "y") and ts.m == 2
    assert ts.x_poly[0] == R.from_expr(x) and ts.x_poly[1] == R.from_expr(y)
    J = [[-l1 * sp.sin(q1) - l2 * sp.sin(q1 + q2), -l2 * sp.sin(q1 + q2)],
         [l1 * sp.cos(q1) + l2 * sp.cos(q1 + q2), l2 * sp.cos(q1 + q2)]]
    for i in range(2):
        for j in range(2):
            assert ts.J_poly[i][j] == R.from_expr(J[i][j]), (i, j)
    assert sp.expand(ts.x[0] - x) == 0 and ts.J.shape == (2, 2)
    # a wrong formula is told apart
    assert ts.x_poly[0] != R.from_expr(l1 * sp.cos(q1) + l2 * sp.cos(q2))


def test_planar2_det_is_l1_l2_sin_q2_and_the_singularity_text(planar2):
    ts = task_space(planar2)
    R = planar2.ring
    l1, l2 = (next(s for s in planar2.param_symbols if str(s) == n) for n in ("l1", "l2"))
    assert planar2.symbolic
    assert ts.det_poly == R.from_expr(l1 * l2 * sp.sin(planar2.q[1]))
    s = ts.singularities()
    assert s["kind"] == "det"
    assert sp.simplify(s["det"] - sp.sin(planar2.q[1])) == 0  # l1 = l2 = 1 by default
    assert s["where"] == "sin(q2) = 0 (q2 = 0 or pi)"
    # other parameter values: the constant factor changes, not where
    other = task_space(lk.load_robot("planar2", {"l1": 2, "l2": sp.Rational(1, 2)})).singularities()
    assert other["det"] == sp.sin(planar2.q[1]) and other["where"] == s["where"]


def test_singularity_text_is_read_off_the_factors():
    s = task_space(lk.load_robot("rp")).singularities()  # x = q2 s1, y = -q2 c1: det J = -q2
    assert s["det"] == -lk.load_robot("rp").q[1] and s["where"] == "q2 = 0"
    # planar3's end point: J is 2x3, sampled smallest singular value
    s3 = task_space(lk.load_robot("planar3")).singularities()
    assert s3["kind"] == "sigma_min" and s3["samples"] == 2000 and 0 <= s3["min"] < 0.05
    ts = task_space(lk.load_robot("planar3"))
    assert ts.sigma_min(s3["at"]) == pytest.approx(s3["min"])
    assert ts.sigma_min([0.0, 0.0, 0.0]) < 1e-12  # stretched: rank 1
    # planar2's elbow (frame link1): J is 2x2 with a zero column, singular everywhere
    elbow = task_space(lk.load_robot("planar2"), frame="link1").singularities()
    assert elbow["kind"] == "det" and elbow["where"].startswith("everywhere")


def test_default_coordinates():
    assert task_space(lk.load_robot("one-dof")).coords == ("z",)
    assert task_space(lk.load_robot("puma560")).coords == ("x", "y", "z")
    assert task_space(lk.load_robot("planar2"), "y").coords == ("y",)
    assert task_space(lk.load_robot("planar2"), ["y", "x"]).coords == ("x", "y")


def test_acceleration_identity_is_exact(planar2):
    """d^2 x / dt^2 = J qdd + Jdot qd, decided exactly in the ring, for several robots."""
    for robot in (planar2, lk.load_robot("rp"), lk.load_robot("puma560")):
        ts, R, n = task_space(robot, tool=(0.1, 0, 0.05)), robot.ring, robot.n
        for i in range(ts.m):
            xdot = R.time_derivative(ts.x_poly[i])
            assert xdot == R.reduce(sum((ts.J_poly[i][j] * R.qd_(j) for j in range(n)), R.zero))
            xddot = R.time_derivative(xdot)
            rhs = R.reduce(sum((ts.J_poly[i][j] * R.qdd_(j) for j in range(n)), R.zero) + ts.Jdot_qd_poly[i])
            assert xddot == rhs
            assert xddot != R.reduce(rhs + R.qd_(0) * R.qd_(n - 1))  # the check can fail


def test_jdot_qd_against_a_finite_difference():
    ts = task_space(lk.load_robot("puma560"), tool="0, 0, 0.1")
    rng = np.random.default_rng(5)
    for _ in range(3):
        q, qd = rng.uniform(-2, 2, 6), rng.uniform(-1, 1, 6)
        h = 1e-6
        Jp, Jm = ts.evaluate(q + h * qd)["J"], ts.evaluate(q - h * qd)["J"]
        fd = (Jp - Jm) / (2 * h) @ qd
        assert np.abs(ts.evaluate(q, qd)["Jdot_qd"] - fd).max() < 1e-6


def test_angular_jacobian_matches_the_rotation_rate(planar2):
    ts = task_space(lk.load_robot("puma560"))
    assert ts.Jw.shape == (3, 6)
    assert task_space(planar2).Jw == sp.Matrix([[0, 0], [0, 0], [1, 1]])


def _check_point(ts, model, fid, q):
    data = model.createData()
    pin.forwardKinematics(model, data, q)
    pin.updateFramePlacements(model, data)
    J6 = pin.computeFrameJacobian(model, data, q, fid, pin.LOCAL_WORLD_ALIGNED)
    rows = [("x", "y", "z").index(c) for c in ts.coords]
    ours = ts.evaluate(q)
    ref_x = data.oMf[fid].translation[rows]
    assert np.abs(ours["x"] - ref_x).max() <= 1e-9 * max(1.0, np.abs(ref_x).max())
    assert np.abs(ours["J"] - J6[rows]).max() <= 1e-9 * max(1.0, np.abs(J6).max())


@needs_pin
def test_puma560_matches_pinocchio_built_from_the_textbook_transforms():
    path = DH_FILES["puma560"]
    model = pinocchio_from_dh(path)
    _, _, rows = read_robot(path)
    tool = np.array([0.05, -0.02, 0.1])
    r = rows[-1]
    A0 = dh_standard(r["theta"], r["d"], r["a"], r["alpha"])  # link frame 6 in joint frame 6
    place = pin.SE3(A0[:3, :3], A0[:3, 3]) * pin.SE3(np.eye(3), tool)
    fid = model.addFrame(pin.Frame("tool", model.njoints - 1, place, pin.FrameType.OP_FRAME))
    ts = task_space(lk.load_robot("puma560"), tool=list(tool))
    rng = np.random.default_rng(9)
    for _ in range(4):
        _check_point(ts, model, fid, rng.uniform(-np.pi, np.pi, 6))


@needs_pin
def test_ur5_matches_pinocchio():
    path = real_urdf_path("ur5")
    robot = lk.load_robot(str(path))
    model = pin.buildModelFromUrdf(str(path))
    base = model.frames[model.getFrameId("wrist_3_link")]
    tool = np.array([0.0, 0.1, 0.02])
    place = base.placement * pin.SE3(np.eye(3), tool)
    fid = model.addFrame(pin.Frame("tool", base.parentJoint, place, pin.FrameType.OP_FRAME))
    ts = task_space(robot, tool="0, 0.1, 0.02", frame="wrist_3_link")
    assert ts.coords == ("x", "y", "z")
    rng = np.random.default_rng(4)
    for _ in range(4):
        _check_point(ts, model, fid, rng.uniform(-np.pi, np.pi, robot.n))
    # a frame in the middle of the chain
    mid = task_space(robot, frame="forearm_link")
    _check_point(mid, model, model.getFrameId("forearm_link"), rng.uniform(-np.pi, np.pi, robot.n))


def test_evaluate_and_describe(planar2):
    ts = task_space(planar2, tool=[sp.Rational(1, 10), 0, 0])
    out = ts.evaluate([0.3, 0.5], [1.0, -1.0])
    q1, q2 = 0.3, 0.5
    assert np.allclose(out["x"], [np.cos(q1) + 1.1 * np.cos(q1 + q2), np.sin(q1) + 1.1 * np.sin(q1 + q2)],
                       atol=1e-15)
    assert out["J"].shape == (2, 2) and out["Jdot_qd"].shape == (2,)
    assert ts.describe() == "tool point (1/10, 0, 0) of link2, coordinates x, y"
    assert task_space(planar2, tool=(0.1, 0, 0)).tool == (sp.Rational(1, 10), 0, 0)
    with pytest.raises(lk.InputError, match="expected 2 values"):
        ts.evaluate([0.1])


@pytest.mark.parametrize("kw, field, match", [
    (dict(coords="x,w"), "task", "unknown coordinate 'w'"),
    (dict(coords="x,x"), "task", "coordinate x given twice"),
    (dict(coords="x,z"), "task", r"z is constant on planar2 \(z = 0 for every q\)"),
    (dict(coords=""), "task", "no coordinates given"),
    (dict(frame="hand"), "frame", r"no body 'hand' \(bodies: link1, link2\)"),
    (dict(tool="0,0"), "tool", "expected 3 values"),
    (dict(tool="0,0,sqrt(2)"), "tool", "rational"),
    (dict(tool=(0, 0, float("nan"))), "tool", "not a finite number"),
    (dict(tool="0,0,__import__('os')"), "tool", "unknown function '__import__'"),
    (dict(tool=(0, 0, 1e20)), "tool", "out of range"),
])
def test_input_errors_name_their_field(planar2, kw, field, match):
    with pytest.raises(lk.InputError, match=match) as exc:
        task_space(planar2, **kw)
    assert exc.value.field == (field, None)
    assert str(exc.value).startswith(field + ":")
