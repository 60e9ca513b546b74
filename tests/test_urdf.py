"""Tests of lyapkit.models.urdf, with Pinocchio as the independent oracle."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest
import sympy as sp

from lyapkit.errors import InputError, ModelError
from lyapkit.models.chain import PRISMATIC, REVOLUTE
from lyapkit.models.transforms import homogeneous, rotation_from_rpy
from lyapkit.models.urdf import GRAVITY_SYMBOL, load_urdf, parse_urdf

pin = pytest.importorskip("pinocchio")

TOL = 1e-9


def _robots_dir() -> Path | None:
    """example-robot-data's robots/ directory (shipped in the cmeel prefix)."""
    candidates = []
    try:
        import example_robot_data  # noqa: F401  (its path helper, if installed)
        from example_robot_data.path import EXAMPLE_ROBOT_DATA_MODEL_DIR
        candidates.append(Path(EXAMPLE_ROBOT_DATA_MODEL_DIR))
    except ImportError:
        pass
    for entry in map(Path, sys.path):
        candidates.append(entry / "cmeel.prefix" / "share" / "example-robot-data" / "robots")
    candidates.append(Path(pin.__file__).resolve().parents[3] / "share" / "example-robot-data" / "robots")
    return next((c for c in candidates if (c / "ur_description").is_dir()), None)


ROBOTS = {
    "ur5": "ur_description/urdf/ur5_robot.urdf",
    "panda": "panda_description/urdf/panda.urdf",
}


@pytest.fixture(params=sorted(ROBOTS))
def real_urdf(request) -> Path:
    base = _robots_dir()
    path = base / ROBOTS[request.param] if base else None
    if path is None or not path.is_file():
        pytest.skip(f"example-robot-data URDF for {request.param} not found")
    return path


# -- numeric helpers -------------------------------------------------------
def _f(M) -> np.ndarray:
    return np.array(sp.Matrix(M).tolist(), dtype=float)


def body_frames(chain, q) -> list[np.ndarray]:
    """Float frames T_i = T_parent @ before @ motion(q_i + offset) @ after."""
    frames = []
    for b, qi in zip(chain.bodies, q):
        x = qi + float(b.offset)
        motion = np.eye(4)
        if b.kind == REVOLUTE:
            motion[:2, :2] = [[np.cos(x), -np.sin(x)], [np.sin(x), np.cos(x)]]
        else:
            assert b.kind == PRISMATIC
            motion[2, 3] = x
        parent = frames[b.parent] if b.parent >= 0 else np.eye(4)
        frames.append(parent @ _f(b.before) @ motion @ _f(b.after))
    return frames


def pin_config(model, chain, q) -> np.ndarray:
    """Pinocchio configuration for our joint values (nq = 2 for continuous joints)."""
    qp = pin.neutral(model)
    for b, qi in zip(chain.bodies, q):
        jid = model.getJointId(b.joint)
        i, nq = model.idx_qs[jid], model.nqs[jid]
        qp[i:i + nq] = [qi] if nq == 1 else [np.cos(qi), np.sin(qi)]
    return qp


def compare_with_pinocchio(chain, path, *, same_order=True, samples=5, seed=0) -> float:
    """Largest deviation of frames and inertias from Pinocchio's; asserts < TOL."""
    model = pin.buildModelFromUrdf(str(path))
    data = model.createData()
    names = list(model.names)[1:]
    assert model.njoints - 1 == chain.n
    assert sorted(names) == sorted(b.joint for b in chain.bodies)
    if same_order:
        assert names == [b.joint for b in chain.bodies]
    for i, b in enumerate(chain.bodies):  # same tree
        parent = model.parents[model.getJointId(b.joint)]
        assert (model.names[parent] if parent else None) == (
            chain.bodies[b.parent].joint if b.parent >= 0 else None)
    worst = 0.0
    rng = np.random.default_rng(seed)
    for _ in range(samples):
        q = rng.uniform(-np.pi, np.pi, chain.n)
        q = [qi * 0.01 if b.kind == PRISMATIC else qi for qi, b in zip(q, chain.bodies)]
        pin.forwardKinematics(model, data, pin_config(model, chain, q))
        for b, T in zip(chain.bodies, body_frames(chain, q)):
            ref = data.oMi[model.getJointId(b.joint)].homogeneous
            worst = max(worst, np.abs(T - ref).max())
    for b in chain.bodies:
        Y = model.inertias[model.getJointId(b.joint)]
        worst = max(worst, abs(float(b.mass) - Y.mass),
                    np.abs(_f(b.com).ravel() - Y.lever).max(),
                    np.abs(_f(b.inertia) - Y.inertia).max())
    assert worst < TOL, worst
    return worst


# -- real robots -----------------------------------------------------------
def test_real_urdf_matches_pinocchio(real_urdf):
    chain = load_urdf(real_urdf)
    compare_with_pinocchio(chain, real_urdf)
    assert chain.source == str(real_urdf)
    assert chain.gravity == sp.Matrix([0, 0, -GRAVITY_SYMBOL])
    assert chain.params == {GRAVITY_SYMBOL: sp.Rational(981, 100)}
    for b in chain.bodies:  # exact: rational entries, exactly orthonormal frames
        assert all(x.is_Rational for x in list(b.before) + list(b.after) + list(b.inertia) + [b.mass])
        R = b.before[:3, :3]
        assert R * R.T == sp.eye(3)
        assert b.inertia == b.inertia.T


def test_ur5_details():
    base = _robots_dir()
    if base is None:
        pytest.skip("example-robot-data not found")
    chain = load_urdf(base / ROBOTS["ur5"])
    assert chain.name == "ur5" and chain.n == 6
    assert [b.name for b in chain.bodies][-1] == "wrist_3_link"
    assert "merged fixed link tool0 into wrist_3_link" in chain.notes
    assert "merged fixed link base_link into world" in chain.notes  # fixed to the root: dropped
    assert chain.bodies[0].mass == sp.Rational(37, 10)
    assert chain.bodies[0].limits == (sp.Rational("-6.28318530718"), sp.Rational("6.28318530718"))
    assert all(b.kind == REVOLUTE and b.friction == 0 for b in chain.bodies)


def test_panda_details():
    base = _robots_dir()
    if base is None:
        pytest.skip("example-robot-data not found")
    chain = load_urdf(base / ROBOTS["panda"], name="franka")
    assert chain.name == "franka"
    assert [b.kind for b in chain.bodies] == [REVOLUTE] * 7 + [PRISMATIC] * 2
    fingers = chain.bodies[7:]
    assert all(f.parent == 6 and f.limits == (0, sp.Rational(1, 25)) for f in fingers)
    assert all(f.friction == sp.Rational(3, 10) for f in fingers)
    assert any("mimics 'panda_finger_joint1'" in note for note in chain.notes)
    # panda_hand (0.73 kg) is merged into link 7 through panda_link8
    assert chain.bodies[6].mass == sp.Rational("0.735522") + sp.Rational("0.73")


# -- a hand-written tree ---------------------------------------------------
HAND = """<?xml version="1.0"?>
<robot name="hand">
  <link name="base"/>
  <link name="l1"><inertial><origin xyz="0.1 -0.02 0.3" rpy="0.3 -0.2 0.7"/><mass value="2.5"/>
    <inertia ixx="0.04" ixy="0.001" ixz="-0.002" iyy="0.05" iyz="0.003" izz="0.03"/></inertial></link>
  <link name="l2"><inertial><origin xyz="0.2 0 0" rpy="0 0 0"/><mass value="1.25"/>
    <inertia ixx="0.01" ixy="0" ixz="0" iyy="0.02" iyz="0" izz="0.02"/></inertial></link>
  <link name="tool"><inertial><origin xyz="0 0.05 0.01" rpy="1.2 0 -0.4"/><mass value="0.5"/>
    <inertia ixx="0.002" ixy="0.0001" ixz="0" iyy="0.003" iyz="0" izz="0.001"/></inertial></link>
  <link name="slider"><inertial><origin xyz="0 0 0.05"/><mass value="0.3"/>
    <inertia ixx="1e-3" ixy="0" ixz="0" iyy="1e-3" iyz="0" izz="5e-4"/></inertial></link>
  <link name="plate"><inertial><mass value="7"/>
    <inertia ixx="1" ixy="0" ixz="0" iyy="1" iyz="0" izz="1"/></inertial></link>
  <joint name="j1" type="revolute">
    <parent link="base"/><child link="l1"/>
    <origin xyz="0 0 0.4" rpy="0.1 0.2 -0.3"/><axis xyz="0 1 0"/>
    <limit lower="-2" upper="2.5" effort="10" velocity="1"/><dynamics damping="0.05"/>
  </joint>
  <joint name="j2" type="continuous">
    <parent link="l1"/><child link="l2"/>
    <origin xyz="0.3 0.1 -0.05" rpy="-0.5 0.4 1.1"/><axis xyz="1 0 1"/>
  </joint>
  <joint name="tool_fixed" type="fixed">
    <parent link="l2"/><child link="tool"/>
    <origin xyz="0.25 -0.1 0.02" rpy="0.6 -0.7 0.2"/>
  </joint>
  <joint name="j3" type="prismatic">
    <parent link="tool"/><child link="slider"/>
    <origin xyz="0 0.1 0.1" rpy="0 1.5707963267948966 0"/><axis xyz="0.6 0 -0.8"/>
    <limit lower="-0.1" upper="0.2" effort="10" velocity="1"/>
  </joint>
  <joint name="plate_fixed" type="fixed">
    <parent link="base"/><child link="plate"/><origin xyz="1 0 0"/>
  </joint>
</robot>
"""


def test_hand_written_urdf_matches_pinocchio(tmp_path):
    path = tmp_path / "hand.urdf"
    path.write_text(HAND)
    chain = load_urdf(path)
    worst = compare_with_pinocchio(chain, path)
    assert worst < 1e-11
    assert [b.joint for b in chain.bodies] == ["j1", "j2", "j3"]
    assert [b.parent for b in chain.bodies] == [-1, 0, 1]
    j1, j2, j3 = chain.bodies
    assert j1.limits == (-2, sp.Rational(5, 2)) and j1.friction == sp.Rational(1, 20)
    assert j2.limits is None and j3.limits == (sp.Rational(-1, 10), sp.Rational(1, 5))
    assert j2.mass == sp.Rational(7, 4)  # l2 + tool merged
    assert "merged fixed link tool into l2" in chain.notes
    assert "merged fixed link plate into base" in chain.notes  # fixed to the root: dropped
    assert chain.notes.count("merged fixed link plate into base") == 1
    # at q = 0 the body frame is exactly the URDF joint origin (before @ after = origin)
    origin = homogeneous(rotation_from_rpy(*(sp.Rational(x) for x in ("0.1", "0.2", "-0.3"))),
                         [0, 0, sp.Rational(2, 5)])
    assert j1.before * j1.after == origin


BRANCHED = """<robot name="branched">
  <link name="root"/>
  {links}
  <joint name="zz" type="revolute"><parent link="root"/><child link="a"/><origin xyz="0 0.2 0"/>
    <axis xyz="0 0 1"/><limit lower="-1" upper="1" effort="1" velocity="1"/></joint>
  <joint name="mm" type="revolute"><parent link="a"/><child link="b"/><origin xyz="0.3 0 0"/>
    <axis xyz="0 1 0"/><limit lower="-1" upper="1" effort="1" velocity="1"/></joint>
  <joint name="aa" type="prismatic"><parent link="root"/><child link="c"/><origin xyz="0 -0.2 0"/>
    <axis xyz="1 0 0"/><limit lower="-1" upper="1" effort="1" velocity="1"/></joint>
</robot>
""".format(links="\n".join(
    f'<link name="{n}"><inertial><mass value="1"/>'
    f'<inertia ixx="0.1" ixy="0" ixz="0" iyy="0.1" iyz="0" izz="0.1"/></inertial></link>' for n in "abc"))


def test_branched_tree_uses_document_order(tmp_path):
    # Depth first in document order: zz, mm, aa. Pinocchio (through urdfdom, which keeps
    # joints in a std::map) visits sibling joints sorted by name: aa, zz, mm. Same tree and
    # frames, matched by joint name.
    path = tmp_path / "branched.urdf"
    path.write_text(BRANCHED)
    chain = load_urdf(path)
    assert [b.joint for b in chain.bodies] == ["zz", "mm", "aa"]
    assert [b.parent for b in chain.bodies] == [-1, 0, -1]
    assert list(pin.buildModelFromUrdf(str(path)).names)[1:] == ["aa", "zz", "mm"]
    compare_with_pinocchio(chain, path, same_order=False)


def test_inertia_combination_is_exact():
    chain = parse_urdf(HAND)
    R = chain.bodies[0].before[:3, :3]
    assert R * R.T == sp.eye(3)
    I = chain.bodies[1].inertia
    assert I == I.T and all(x.is_Rational for x in I)


def test_triangle_inequality_violation_is_accepted():
    # PSD but physically impossible (izz > ixx + iyy): only PSD is checked.
    chain = parse_urdf(_one_link('<inertia ixx="1" ixy="0" ixz="0" iyy="1" iyz="0" izz="5"/>'))
    assert chain.bodies[0].inertia == sp.diag(1, 1, 5)


# -- bad input -------------------------------------------------------------
def _one_link(inertia='<inertia ixx="1" ixy="0" ixz="0" iyy="1" iyz="0" izz="1"/>', mass="1",
              jtype="revolute", extra=""):
    return f"""<robot name="one">
  <link name="base"/>
  <link name="arm"><inertial><mass value="{mass}"/>{inertia}</inertial></link>
  <joint name="j" type="{jtype}"><parent link="base"/><child link="arm"/><axis xyz="0 0 1"/></joint>
  {extra}
</robot>"""


BOMB = """<?xml version="1.0"?>
<!DOCTYPE lolz [
  <!ENTITY lol "lol">
  <!ENTITY lol2 "&lol;&lol;&lol;&lol;&lol;&lol;&lol;&lol;&lol;&lol;">
  <!ENTITY lol3 "&lol2;&lol2;&lol2;&lol2;&lol2;&lol2;&lol2;&lol2;&lol2;&lol2;">
  <!ENTITY lol4 "&lol3;&lol3;&lol3;&lol3;&lol3;&lol3;&lol3;&lol3;&lol3;&lol3;">
  <!ENTITY lol9 "&lol4;&lol4;&lol4;&lol4;&lol4;&lol4;&lol4;&lol4;&lol4;&lol4;">
]>
<robot name="&lol9;"><link name="base"/></robot>
"""

BAD = [
    ("bomb", BOMB, InputError, "XML entities/DTDs are not allowed in URDF"),
    ("malformed", "<robot name='x'><link name='a'></robot>", InputError, "malformed XML: mismatched tag"),
    ("floating", _one_link(jtype="floating"), ModelError, "joint 'j': unsupported joint type 'floating'"),
    ("planar", _one_link(jtype="planar"), ModelError, "unsupported joint type 'planar'"),
    ("negative mass", _one_link(mass="-1.5"), ModelError, "link 'arm': negative mass -1.5"),
    ("not psd", _one_link('<inertia ixx="1" ixy="0" ixz="0" iyy="1" iyz="0" izz="-3"/>'), ModelError,
     r"link 'arm': inertia matrix is not positive semidefinite \(eigenvalue -3\)"),
    ("not psd off-diagonal", _one_link('<inertia ixx="1" ixy="2" ixz="0" iyy="1" iyz="0" izz="1"/>'),
     ModelError, r"not positive semidefinite \(eigenvalue -1\)"),
    ("not a number", _one_link(mass="abc"), InputError, "link 'arm' <inertial> <mass value>: 'abc' is not a number"),
    ("nan", _one_link(mass="nan"), InputError, "'nan' is not a number"),
    ("inf", _one_link(mass="inf"), InputError, "'inf' is not a number"),
    ("fraction", _one_link(mass="1/3"), InputError, "'1/3' is not a number"),
    ("underscore", _one_link(mass="1_0"), InputError, "'1_0' is not a number"),
    ("two values", _one_link(extra='<link name="x"/><joint name="k" type="fixed"><parent link="arm"/>'
                             '<child link="x"/><origin xyz="1 2"/></joint>'),
     InputError, "joint 'k' <origin> xyz: expected 3 numbers, got 2"),
    ("two roots", _one_link(extra='<link name="stray"/>'), ModelError,
     "expected exactly one root link .* found 2: 'base', 'stray'"),
    ("zero axis", _one_link().replace('xyz="0 0 1"', 'xyz="0 0 0"'), ModelError,
     "joint 'j': joint axis is the zero vector"),
    ("undefined link", _one_link(extra='<joint name="k" type="fixed"><parent link="arm"/>'
                                 '<child link="ghost"/></joint>'),
     ModelError, "joint 'k': child link 'ghost' is not defined"),
    ("not a robot", "<sdf/>", InputError, "root element is <sdf>, expected <robot>"),
]


@pytest.mark.parametrize("text, exc, match", [b[1:] for b in BAD], ids=[b[0] for b in BAD])
def test_bad_input(tmp_path, text, exc, match):
    path = tmp_path / "bad.urdf"
    path.write_text(text)
    with pytest.raises(exc, match=match) as info:
        load_urdf(path)
    message = str(info.value)
    assert "\n" not in message and message.startswith(f"{path}: ")


def test_all_validation_failures_reported_together():
    text = _one_link(mass="-2", extra='<link name="b2"><inertial><mass value="-1"/>'
                     '<inertia ixx="-1" ixy="0" ixz="0" iyy="1" iyz="0" izz="1"/></inertial></link>'
                     '<joint name="k" type="fixed"><parent link="arm"/><child link="b2"/></joint>')
    with pytest.raises(ModelError) as info:
        parse_urdf(text, source="multi.urdf")
    assert str(info.value) == ("multi.urdf: link 'arm': negative mass -2; link 'b2': negative mass -1; "
                               "link 'b2': inertia matrix is not positive semidefinite (eigenvalue -1)")


def test_missing_file(tmp_path):
    path = tmp_path / "nope.urdf"
    with pytest.raises(InputError, match=f"^{path}: no such file$"):
        load_urdf(path)


def test_dtd_without_entities_is_refused():
    with pytest.raises(InputError, match="entities/DTDs are not allowed"):
        parse_urdf('<?xml version="1.0"?><!DOCTYPE robot><robot name="x"><link name="a"/></robot>')


def test_numbers_are_exact():
    chain = parse_urdf(_one_link(mass="0.1", inertia='<inertia ixx="1e-3" ixy="0" ixz="0" iyy="2.5E-3"'
                                 ' iyz="0" izz="3"/>'))
    b = chain.bodies[0]
    assert b.mass == sp.Rational(1, 10)
    assert b.inertia == sp.diag(sp.Rational(1, 1000), sp.Rational(1, 400), 3)
    assert b.name == "arm" and b.joint == "j" and b.parent == -1 and b.offset == 0
    assert b.motor_inertia == 0 and b.gear_ratio == 1 and b.friction == 0
    assert chain.source == "<string>" and chain.name == "one"


def test_missing_inertial_is_massless():
    chain = parse_urdf(_one_link().replace('<inertial><mass value="1"/><inertia ixx="1" ixy="0" ixz="0" '
                                           'iyy="1" iyz="0" izz="1"/></inertial>', ""))
    b = chain.bodies[0]
    assert b.mass == 0 and b.com == sp.zeros(3, 1) and b.inertia == sp.zeros(3, 3)
