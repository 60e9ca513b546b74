"""The Stewart platform model: robot file, kinematics, and its task-space dynamics against Pinocchio."""

import math

import numpy as np
import pytest
import sympy as sp

import lyapkit as lk
from lyapkit.errors import InputError, ModelError
from lyapkit.models.robotfile import parse_robot_toml
from lyapkit.parallel import platform_kinematics
from lyapkit.properties import check_skew_symmetry, run_checks


@pytest.fixture(scope="module")
def robot():
    return lk.load_robot("stewart")


@pytest.fixture(scope="module")
def pk(robot):
    return platform_kinematics(robot)


def _poses(rng, k, robot):
    lo = np.array([float(b.limits[0]) for b in robot.chain.bodies])
    hi = np.array([float(b.limits[1]) for b in robot.chain.bodies])
    return rng.uniform(lo, hi, size=(k, 6))


# -- kinematics -------------------------------------------------------------------------------------
def test_inverse_kinematics_by_hand(pk):
    # home: leg 1 runs from b_1 = (0.4924, -0.0868, 0) to p + p_1 = (0.1928, -0.2298, 0.5)
    l1 = math.sqrt((0.1928 - 0.4924) ** 2 + (-0.2298 + 0.0868) ** 2 + 0.5 ** 2)
    assert abs(pk.lengths([0, 0, 0.5, 0, 0, 0])[0] - l1) < 1e-15
    # a quarter turn in yaw: R p_1 = (0.2298, 0.1928, 0)
    l1 = math.sqrt((0.2298 - 0.4924) ** 2 + (0.1928 + 0.0868) ** 2 + 0.5 ** 2)
    assert abs(pk.lengths([0, 0, 0.5, math.pi / 2, 0, 0])[0] - l1) < 1e-15
    # a pure roll phi about x by 0.3 rad moves p_1 to (0.1928, -0.2298 cos 0.3, -0.2298 sin 0.3)
    c, s = math.cos(0.3), math.sin(0.3)
    l1 = math.sqrt((0.1928 - 0.4924) ** 2 + (-0.2298 * c + 0.0868) ** 2 + (0.5 - 0.2298 * s) ** 2)
    assert abs(pk.lengths([0, 0, 0.5, 0, 0, 0.3])[0] - l1) < 1e-15


def test_exact_lengths_equal_the_floats(robot, pk):
    R = robot.ring
    x = [sp.Rational(1, 50), sp.Rational(-1, 40), sp.Rational(13, 25), 0, 0, 0]
    pts = [x[0], x[1], x[2], (1, 0), (1, 0), (1, 0)]
    l2 = [R.evaluate(p, pts, None, None, {}) for p in pk.length2_poly]
    got = pk.lengths([float(v) for v in x])
    assert np.allclose([math.sqrt(float(v.p) / float(v.q)) for v in l2], got, rtol=0, atol=1e-15)
    expr = pk.lengths_expr()
    assert expr[0].func == sp.sqrt(sp.Symbol("u")).func


def test_jacobian_against_finite_differences_and_the_polynomials(robot, pk):
    rng = np.random.default_rng(0)
    R = robot.ring
    for x in _poses(rng, 20, robot):
        J = pk.jacobian(x)
        h = 1e-6
        fd = np.array([(pk.lengths(x + h * e) - pk.lengths(x - h * e)) / (2 * h) for e in np.eye(6)]).T
        assert np.abs(J - fd).max() < 1e-8
        # A from the exact polynomials at the same pose (cos, sin of the float angles)
        pts = [*map(float, x[:3]), *[(math.cos(a), math.sin(a)) for a in x[3:]]]
        A = np.array([[float(R.evaluate(p, [sp.Rational(v) if not isinstance(v, tuple) else
                                            (sp.Rational(v[0]), sp.Rational(v[1])) for v in pts], None, None, {}))
                       for p in row] for row in pk.A_poly])
        assert np.abs(A - pk.A(x)).max() < 1e-12
        # the tool Jacobian against finite differences of the tool point
        Jt = pk.tool_jacobian(x)
        fdt = np.array([(pk.tool_point(x + h * e) - pk.tool_point(x - h * e)) / (2 * h) for e in np.eye(6)]).T
        assert np.abs(Jt[:3] - fdt).max() < 1e-8 and np.array_equal(Jt[3:], np.hstack([np.zeros((3, 3)), np.eye(3)]))


def test_forward_kinematics_round_trips(robot, pk):
    rng = np.random.default_rng(1)
    for x in _poses(rng, 50, robot):
        got = pk.forward(pk.lengths(x))
        assert np.abs(got - x).max() < 1e-10


def test_forward_kinematics_fails_plainly(pk):
    with pytest.raises(ModelError, match="forward kinematics did not converge"):
        pk.forward([0.1] * 6)  # legs far too short to reach any pose above the base
    with pytest.raises(InputError, match="6 positive numbers"):
        pk.forward([0.6] * 5)


def test_leg_forces_balance_the_wrench(robot, pk):
    x = np.array([0.01, 0.02, 0.5, 0.05, -0.03, 0.1])
    F = robot.evaluate(list(x))["g"]
    f = pk.leg_forces(x, F)
    assert np.allclose(pk.jacobian(x).T @ f, F, atol=1e-10)
    # each leg pushes along its own direction: the forces on the platform sum to its weight
    u = pk.legs(x) / pk.lengths(x)[:, None]
    assert np.allclose(u.T @ f, [0, 0, 10 * 9.81], atol=1e-9)


def test_singular_pose_is_refused_for_leg_forces(pk):
    with pytest.raises(ModelError, match="singular"):
        pk.leg_forces([0, 0, 0.5, math.pi / 2, 0, 0], np.ones(6))


# -- dynamics -----------------------------------------------------------------------------------------
def _oracle_urdf(robot):
    """The platform as the last link of a PPP-RRR chain (z-y-x), written from the file's numbers."""
    body = robot.chain.bodies[5]
    m = float(body.mass)
    c = [float(v) for v in body.com]
    I = np.array(body.inertia.tolist(), dtype=float)
    joints = [("x", "prismatic", "1 0 0"), ("y", "prismatic", "0 1 0"), ("z", "prismatic", "0 0 1"),
              ("psi", "revolute", "0 0 1"), ("theta", "revolute", "0 1 0"), ("phi", "revolute", "1 0 0")]
    links = ['<link name="base"/>'] + [f'<link name="l{k}"/>' for k in range(5)]
    links.append(f'''<link name="platform"><inertial><origin xyz="{c[0]} {c[1]} {c[2]}" rpy="0 0 0"/>
      <mass value="{m}"/><inertia ixx="{I[0, 0]}" ixy="{I[0, 1]}" ixz="{I[0, 2]}" iyy="{I[1, 1]}" iyz="{I[1, 2]}"
      izz="{I[2, 2]}"/></inertial></link>''')
    names = ["base"] + [f"l{k}" for k in range(5)] + ["platform"]
    js = [f'''<joint name="{nm}" type="{kind}"><parent link="{names[k]}"/><child link="{names[k + 1]}"/>
      <origin xyz="0 0 0" rpy="0 0 0"/><axis xyz="{ax}"/><limit lower="-10" upper="10" effort="1" velocity="1"/></joint>'''
          for k, (nm, kind, ax) in enumerate(joints)]
    return f'<robot name="oracle">{"".join(links)}{"".join(js)}</robot>'


def test_dynamics_against_the_pinocchio_serial_chain_oracle(robot):
    pin = pytest.importorskip("pinocchio")
    model = pin.buildModelFromXML(_oracle_urdf(robot))
    data = model.createData()
    nd = robot.numeric()
    rng = np.random.default_rng(2)
    for x in _poses(rng, 200, robot):
        xd = rng.normal(size=6)
        ours = nd(x, xd)
        M = pin.crba(model, data, x)
        M = np.triu(M) + np.triu(M, 1).T
        G = pin.computeGeneralizedGravity(model, data, x)
        Cxd = pin.nonLinearEffects(model, data, x, xd) - G
        for a, b in ((ours["D"], M), (ours["g"], G), (ours["Cqd"], Cxd)):
            assert np.abs(a - b).max() <= 1e-9 * max(1.0, np.abs(b).max())
        # V_m xdot is unique; V_m itself is the Christoffel matrix: Mdot = V_m + V_m^T
        h = 1e-6
        Mdot = (nd(x + h * xd, xd)["D"] - nd(x - h * xd, xd)["D"]) / (2 * h)
        assert np.abs(Mdot - ours["C"] - ours["C"].T).max() < 1e-7


def test_structural_checks_hold_exactly(robot):
    checks = {c.name: c for c in run_checks(robot)}
    for name in ("D symmetric", "Ddot - 2C skew-symmetric", "qd^T (Ddot - 2C) qd = 0",
                 "C qd = Coriolis terms of Lagrange", "tau (Lagrange) = D qdd + C qd + B qd + g"):
        assert checks[name].verdict == "holds", name
    assert checks["D positive definite (sampled q)"].verdict == "holds"
    assert "workspace box" in checks["D positive definite (sampled q)"].detail


def test_a_valid_factorisation_that_is_not_christoffel_fails_the_skew_check(robot):
    """C' = C + e_4 w^T with w^T xdot = 0 keeps C' xdot = C xdot, but Mdot - 2C' is not skew."""
    qd = robot.qd
    w = sp.Matrix([[qd[1], -qd[0], 0, 0, 0, 0]])
    e4 = sp.zeros(6, 1)
    e4[3] = 1
    wrong = robot.C + e4 * w
    assert sp.expand((wrong - robot.C) * sp.Matrix(qd)) == sp.zeros(6, 1)
    res = check_skew_symmetry(robot, C=wrong)
    assert res.verdict == "fails"


def test_gimbal_lock_makes_M_singular(robot):
    """The z-y-x angles are singular at theta = pi/2: there M(x) loses rank (why the box keeps |theta| < pi/2)."""
    D = robot.evaluate([0, 0, 0.5, 0.2, math.pi / 2, 0.3])["D"]
    assert np.linalg.eigvalsh(D)[0] < 1e-12


# -- the robot file -------------------------------------------------------------------------------------
def _file(**changes):
    text = (lk.models.library.builtin_path("stewart")).read_text()
    for old, new in changes.items():
        assert old in text, old
        text = text.replace(old, new)
    return text


@pytest.mark.parametrize("old,new,match", [
    ('theta = ["-pi/18", "pi/18"]', 'theta = ["-pi/2", "pi/18"]', "theta must stay inside"),
    ("mass = 10", "mass = -1", "mass must be positive"),
    ("limits = [0.42, 0.8]", "limits = [0.8, 0.42]", "0 < lower < upper"),
    ("home = [0, 0, 0.5, 0, 0, 0]", "home = [0, 0, 0.9, 0, 0, 0]", "outside the workspace box"),
    ("tool = [0, 0, 0.2]", "tool = [0, 0]", "expected 3 numbers"),
    ('type = "stewart"', 'type = "delta"', "field 'type'"),
    ("[platform]", "[platform]\nleg_mass = 1", "legs are massless"),
])
def test_bad_platform_files_name_the_field(old, new, match):
    with pytest.raises((InputError, ModelError), match=match):
        parse_robot_toml(_file(**{old: new}), source="bad.toml")


def test_six_legs_are_required():
    text = _file()
    cut = text.rindex("[[leg]]")
    with pytest.raises(InputError, match="six"):
        parse_robot_toml(text[:cut], source="five.toml")


def test_a_platform_file_loads_from_disk(tmp_path):
    p = tmp_path / "hexapod.toml"
    p.write_text(_file(**{'name = "stewart"': 'name = "hexapod"', "mass = 10": "mass = 12"}))
    r = lk.load_robot(str(p))
    assert r.name == "hexapod" and r.chain.platform is not None
    assert r.evaluate([0, 0, 0.5, 0, 0, 0])["D"][0, 0] == pytest.approx(12)


def test_the_handout_draws_the_platform(robot, tmp_path):
    from lyapkit.report.handout import arm_figure

    out = arm_figure(robot, tmp_path / "platform.png")
    assert out.stat().st_size > 20_000
