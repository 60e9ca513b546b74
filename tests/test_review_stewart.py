"""Review of the Stewart-platform code: one regression test per hole found (each failed on the reviewed commit).

Holes fixed with their test are plain tests; holes left open are ``xfail(strict=True)`` with the reason.
"""

import random
import re
from fractions import Fraction

import numpy as np
import pytest
import sympy as sp

import lyapkit as lk
from conftest import run_inprocess
from lyapkit.control import close_loop
from lyapkit.errors import LyapkitError
from lyapkit.parallel import platform_kinematics

ENV = "spring:K=diag(0,0,20000),x=0,0,0.72"
GAINS = {"K_p": "2000", "K_v": "400"}
TARGET = [0, 0, sp.Rational(73, 100)]
ONE_LINE = re.compile(r"^lyapkit: error: [^\n]+\n$")


def _file(tmp_path, name, **changes):
    """The built-in stewart.toml with textual changes, written to tmp_path."""
    text = lk.models.library.builtin_path("stewart").read_text()
    for old, new in changes.items():
        assert old in text, old
        text = text.replace(old, new)
    p = tmp_path / f"{name}.toml"
    p.write_text(text)
    return p


def _all(text, old, new):
    return text.replace(old, new)


def _claims(v):
    return {c["name"]: c for c in v.to_dict()["claims"]}


@pytest.fixture(scope="module")
def robot():
    return lk.load_robot("stewart")


# -- the SDP margin on the 12-digit grid (certify/sdp.py) ---------------------------------------------------

def test_sdp_margin_is_the_largest_12_digit_value_whatever_the_guess():
    """Hole: `_largest_on_grid` stepped up from the rounded guess by lo + round_down(lo * step), which is not a
    12-digit value; when that first step verified, the result kept ~21 significant digits and depended on the
    solver's guess (the committed gallery held eps = 50107678647107678597/500000000000000000), so the
    "machine-independent certified value" was not: it must be round_down(t*) from any verified start."""
    from lyapkit.certify.certificate import rational_matrix
    from lyapkit.certify.sdp import _largest_on_grid, _verified, round_down

    rng = random.Random(1)
    for _ in range(60):
        t = Fraction(rng.randint(10**17, 10**18 - 1), 10**17) * Fraction(10) ** rng.randint(-6, 6)
        mats = {"matrix": rational_matrix([[t, 0], [0, 3 * t]])}
        want = round_down(t)
        got = set()
        for rel in (Fraction(1, 10**10), Fraction(15, 10**10), Fraction(1, 10**9), Fraction(1, 10**7),
                    Fraction(1, 10**3), Fraction(1, 10)):
            start = round_down(t * (1 - rel))
            found = _verified("margin", mats, start, "m")
            got.add(Fraction(_largest_on_grid("margin", mats, found, "m")[0]))
        assert got == {want}, (t, got)
    # margins exactly on the grid, and at powers of ten
    for t in (Fraction(1), Fraction(10) ** 9, Fraction(1, 10**9), Fraction(123456789012, 10**11)):
        mats = {"matrix": rational_matrix([[t]])}
        found = _verified("margin", mats, round_down(t / 2), "m")
        assert Fraction(_largest_on_grid("margin", mats, found, "m")[0]) == t


# -- degenerate legs: one line and exit 2, never a traceback -----------------------------------------------

def test_a_zero_length_leg_is_refused_in_one_line(tmp_path):
    """Hole: a platform whose leg 1 has zero length at home (base anchor = platform anchor there) made
    `lyapkit dynamics` crash with numpy's LinAlgError (J = A / l divides by l = 0, cond(J) of NaN)."""
    p = _file(tmp_path, "zeroleg", **{"base = [0.4924, -0.0868, 0]": "base = [0.1928, -0.2298, 0.5]"})
    run = run_inprocess(["dynamics", str(p)])
    assert run.code == 2 and ONE_LINE.match(run.stderr), run.stderr
    assert "leg 1 has zero length" in run.stderr
    pk = platform_kinematics(lk.load_robot(str(p)))
    with pytest.raises(LyapkitError, match="zero length"):
        pk.jacobian([0, 0, 0.5, 0, 0, 0])
    with pytest.raises(LyapkitError, match="zero length"):
        pk.leg_forces([0, 0, 0.5, 0, 0, 0], np.zeros(6))


def test_simulate_through_a_singular_leg_jacobian_reports_instead_of_crashing():
    """Hole: a run that starts with the platform in the base plane (z = 0: every leg horizontal, J singular)
    left the leg forces NaN at that sample; the summary turned them into None and the report crashed with
    TypeError (a traceback) instead of saying that the forces are not determined there."""
    run = run_inprocess(["simulate", "stiffness-jd", "--robot", "stewart", "--gain", "K_p=2000", "--gain",
                         "K_v=400", "--target", "0,0,0.73", "--duration", "0.2", "--x0", "q=0,0,0,0,0,0"])
    assert "Traceback" not in run.stderr, run.stderr
    assert run.code == 1  # the legs leave their limits (0.33 m < 0.45 m): the run fails, and says why
    assert "leg forces not determined" in run.stdout


def test_x0_at_gimbal_lock_names_x0():
    """Hole: --x0 with theta = pi/2 (M(x) singular) was refused as "--gain: the closed loop's state derivative
    ... is not finite": the message named the wrong option."""
    run = run_inprocess(["simulate", "stiffness-jd", "--robot", "stewart", "--gain", "K_p=2000", "--gain",
                         "K_v=400", "--target", "0,0,0.73", "--duration", "0.2", "--x0", "q=0,0,0.5,0,pi/2,0"])
    assert run.code == 2 and ONE_LINE.match(run.stderr), run.stderr
    assert "--x0" in run.stderr and "--gain" not in run.stderr


# -- what verify says about the workspace and the legs -----------------------------------------------------

def test_reachable_needs_the_legs_to_reach_the_pose(tmp_path):
    """Hole: "x̄ reachable in the workspace box" held for a platform whose legs (limits [0.3, 0.35] m) cannot
    reach the pose it names (its legs are 0.62 m long there): only the box of positions was checked."""
    p = tmp_path / "shortlegs.toml"
    text = lk.models.library.builtin_path("stewart").read_text()
    assert "limits = [0.42, 0.8]" in text
    p.write_text(_all(text, "limits = [0.42, 0.8]", "limits = [0.3, 0.35]"))
    loop = close_loop(lk.load_robot(str(p)), "stiffness-jd", GAINS, environment=ENV, target=TARGET)
    v = lk.verify(loop)
    reach = next(c for n, c in _claims(v).items() if n.startswith("x̄ reachable"))
    assert reach["verdict"] != "holds" and "leg 1" in reach["detail"]
    assert v["verdict"] != "holds"


def test_the_platform_hypothesis_claims_nothing_unchecked(robot):
    """Hole: the verdict's hypothesis said "its leg lengths ... are certified there only (lyapkit workspace)"
    when nothing in verify certified the leg lengths on the box (verify now carries the workspace claims)."""
    v = lk.verify(close_loop(robot, "stiffness-jd", GAINS, environment=ENV, target=TARGET))
    text = " ".join(v.to_dict()["hypotheses"])
    assert "leg lengths and the bounds of M(x) are certified" not in text
    assert "it does not prove that the motion stays in the box" in text
    # what the hypothesis says verify adds is there: the certified workspace's claims
    names = set(_claims(v))
    assert {"the legs within their limits on the workspace box"} <= names
    assert any(n.startswith("J(x) non-singular on the workspace box") for n in names)


def test_no_target_says_reachability_is_unchecked(robot):
    """Hole: without --target, verify held for every set point x_d with no word on whether x̄ is reachable
    in the workspace box (with --target an unreachable x̄ fails): the conclusion must carry that hypothesis."""
    v = lk.verify(close_loop(robot, "stiffness-jd", GAINS, environment=ENV))
    assert v["verdict"] == "holds"
    assert any("reachable" in h and "--target" in h for h in v.to_dict()["hypotheses"])


def test_the_workspace_box_within_the_leg_limits_is_checked(tmp_path):
    """Hole (fixed: verify carries the platform's workspace certificate): the certified statements are on the
    workspace box, but with leg limits [0.45, 0.75] (the built-in's before) the box holds poses the legs cannot
    reach (a corner needs a leg of 0.437 m): verify held without any claim on the legs."""
    import itertools

    text = lk.models.library.builtin_path("stewart").read_text()
    assert "limits = [0.42, 0.8]" in text
    p = tmp_path / "narrow.toml"
    p.write_text(text.replace("limits = [0.42, 0.8]", "limits = [0.45, 0.75]"))
    robot = lk.load_robot(str(p))
    pk = platform_kinematics(robot)
    box = [(float(lo), float(hi)) for lo, hi in robot.chain.platform.workspace]
    L = np.array([pk.lengths(c) for c in itertools.product(*box)])
    assert L.min() < 0.45 or L.max() > 0.75
    v = lk.verify(close_loop(robot, "stiffness-jd", GAINS, environment=ENV, target=TARGET))
    legs = [c for n, c in _claims(v).items() if "legs within" in n]
    assert legs and legs[0]["verdict"] == "fails" and v["verdict"] == "fails"
    # the built-in (limits [0.42, 0.8]) holds the same claim
    v = lk.verify(close_loop(lk.load_robot("stewart"), "stiffness-jd", GAINS, environment=ENV, target=TARGET))
    assert [c for n, c in _claims(v).items() if "legs within" in n][0]["verdict"] == "holds"


def test_a_platform_whose_legs_meet_in_one_point_is_not_certified(tmp_path):
    """Hole: with every platform anchor at the platform's centre the six legs meet in one point, J(x) is
    singular everywhere (no torque can be applied), yet verify says holds: M(x) alone does not see the legs."""
    text = lk.models.library.builtin_path("stewart").read_text()
    text = re.sub(r"platform = \[[^\]]*\]\n", "platform = [0, 0, 0]\n", text)
    p = tmp_path / "onepoint.toml"
    p.write_text(text)
    robot = lk.load_robot(str(p))
    pk = platform_kinematics(robot)
    assert np.linalg.matrix_rank(pk.jacobian([0, 0, 0.5, 0, 0, 0])) <= 3
    v = lk.verify(close_loop(robot, "stiffness-jd", GAINS, environment=ENV, target=TARGET))
    assert v["verdict"] != "holds"


@pytest.mark.xfail(strict=True, reason="open: the paper candidate's last step is checked as a generic identity "
                   "(symbolic K_e), not on this loop; fixing it needs the candidate's steps to depend on the loop")
def test_the_paper_candidate_is_not_refuted_in_free_motion(robot):
    """Hole: without an environment (K_e = B_e = 0) the paper's candidate V is exactly the energy candidate's
    and Vdot = -qdot^T (B + K_v) qdot <= 0; yet verify says "fails" (exit 1) with a counterexample from a
    generic symbolic instance (K_e[1,1] = 1), not from this loop, while the energy candidate holds."""
    loop = close_loop(robot, "stiffness-jd", GAINS, target=TARGET)
    assert lk.verify(loop)["verdict"] == "holds"
    assert lk.verify(loop, candidate="paper")["verdict"] != "fails"


def test_pd_samples_of_a_narrow_workspace_box_lie_in_it(tmp_path):
    """Hole: "D positive definite at 64 rational configurations of the workspace box" sampled outside a narrow
    box (x in [0.0001, 0.0002] rounded to denominators <= 1000 gives x = 0; an angle box of width 1e-7 was
    left by the 1/4096 rounding of tan(theta/2)): all 64 samples were outside the box the detail names."""
    from lyapkit.properties import rational_configuration

    text = lk.models.library.builtin_path("stewart").read_text()
    for old, new in (("x = [-0.05, 0.05]", "x = [0.0001, 0.0002]"),
                     ("home = [0, 0, 0.5, 0, 0, 0]", "home = [0.00015, 0, 0.5, 0.1, 0.1, 0]"),
                     ('theta = ["-pi/18", "pi/18"]', "theta = [0.1, 0.1000001]"),
                     ('psi = ["-pi/18", "pi/18"]', "psi = [0.1, 0.1000001]")):
        text = text.replace(old, new)
    p = tmp_path / "narrow.toml"
    p.write_text(text)
    robot = lk.load_robot(str(p))
    box = [(float(lo), float(hi)) for lo, hi in robot.chain.platform.workspace]
    rng = random.Random(0)
    for _ in range(64):
        pts, angles = rational_configuration(robot, rng)
        assert all(lo <= a <= hi for a, (lo, hi) in zip(angles, box)), angles


def test_the_papers_counterexample_names_the_stiffness_it_used(robot):
    """Hole: with an interval workpiece (k_e3 in 10000..20000, b_e3 in 0..5000) the Vdot > 0 state was computed
    at one corner of the box, but neither the counterexample nor the detail said which: recomputing it at any
    other stiffness gives another Vdot. Checked here against an independent Vdot = -qdot^T K_v qdot - xdot^T
    (K_e (x - x_e) + B_e xdot), x the tool point from the textbook rotation (finite-difference Jacobian)."""
    env = "spring:K=diag(0,0,10000..20000),x=0,0,0.72,B=diag(0,0,0..5000)"
    loop = close_loop(robot, "stiffness-jd", GAINS, environment=env, target=TARGET)
    cond = next(c for c in lk.analyze(loop, candidate="paper").conditions if "paper" in c.name)
    assert cond.verdict == "fails"
    cx = cond.counterexample
    corner = cx["environment"]
    k, b = float(sp.Rational(corner["k_e3"])), float(sp.Rational(corner["b_e3"]))
    assert f"k_e3 = {corner['k_e3']}" in cond.detail

    def tool(q):
        _, _, _, ps, th, ph = q
        Rz = np.array([[np.cos(ps), -np.sin(ps), 0], [np.sin(ps), np.cos(ps), 0], [0, 0, 1]])
        Ry = np.array([[np.cos(th), 0, np.sin(th)], [0, 1, 0], [-np.sin(th), 0, np.cos(th)]])
        Rx = np.array([[1, 0, 0], [0, np.cos(ph), -np.sin(ph)], [0, np.sin(ph), np.cos(ph)]])
        return np.asarray(q[:3]) + Rz @ Ry @ Rx @ np.array([0, 0, 0.2])

    q = np.array(cx["q"])
    qd = np.array([float(sp.Rational(v)) for v in cx["qdot"]])
    Jt = np.array([(tool(q + 1e-6 * e) - tool(q - 1e-6 * e)) / 2e-6 for e in np.eye(6)]).T
    v = Jt @ qd
    Ke, Be = np.diag([0, 0, k]), np.diag([0, 0, b])
    vdot = -400 * qd @ qd - v @ (Ke @ (tool(q) - np.array([0, 0, 0.72])) + Be @ v)
    assert vdot > 0 and abs(vdot - float(sp.Rational(cx["Vdot"]))) < 1e-6 * vdot


@pytest.mark.parametrize("robot_name,gains,env,target", [
    ("stewart", {"K_p": [[2000, 0, 0], [3000, 2000, 0], [0, 0, 2000]], "K_v": 400}, ENV, TARGET),
    ("planar2", {"K_p": [[100, 0], [50, 100]], "K_v": 10}, "spring:K=diag(0,20000),x=0,0.3",
     [sp.Rational(6, 5), sp.Rational(19, 50)]),
])
def test_a_non_symmetric_task_stiffness_is_a_failing_claim_not_an_ldl_error(robot_name, gains, env, target):
    """Hole: a full, non-symmetric K_p made verify stop with "lyapkit: error: ldl: matrix: not symmetric" (exit 2,
    naming no option) from the vertex test of K_p + K_e > 0 (stiffness-jd, and stiffness through the same
    code), where pd-gravity answers a non-symmetric gain with a failing claim that says so."""
    ctrl = "stiffness-jd" if robot_name == "stewart" else "stiffness"
    loop = close_loop(lk.load_robot(robot_name), ctrl, gains, environment=env, target=target)
    v = lk.verify(loop)
    assert v["verdict"] == "fails"
    claim = next(c for n, c in _claims(v).items() if n.startswith("K_p + K_e > 0"))
    assert claim["verdict"] == "fails" and "not symmetric" in claim["detail"]


@pytest.mark.parametrize("robot_name,ctrl,gains,env,target", [
    ("stewart", "stiffness-jd", GAINS, "wall:normal=0,0,1,offset=0.72,k=20000", [0, 0, sp.Rational(74, 100)]),
    ("planar2", "stiffness", {"K_p": 100, "K_v": 10}, "wall:normal=0,1,offset=0.4,k=20000",
     [sp.Rational(6, 5), sp.Rational(45, 100)]),
])
def test_a_wall_set_point_in_free_space_has_no_contact_steady_state(robot_name, ctrl, gains, env, target):
    """Hole: with a (unilateral) wall and the set point on its free side, verify held "steady state in contact:
    x̄ = 0.7218, F̄_e = 400/11 N" and "every trajectory converges to x̄", from the bilateral spring's balance;
    the wall never touches there: the loop rests at x_d with zero force (the simulation ends at z = 0.74 with
    F_e = 0)."""
    loop = close_loop(lk.load_robot(robot_name), ctrl, gains, environment=env, target=target)
    v = lk.verify(loop)
    steady = next(c for n, c in _claims(v).items() if n.startswith("steady state in contact"))
    assert steady["verdict"] == "fails" and "free side of the wall" in steady["detail"]
    assert v["verdict"] == "fails"
    # the set point inside the wall still holds
    inside = [target[0], target[1], sp.Rational(70, 100)] if robot_name == "stewart" else [target[0], sp.Rational(38, 100)]
    assert lk.verify(close_loop(lk.load_robot(robot_name), ctrl, gains, environment=env, target=inside))["verdict"] \
        == "holds"


def test_stiffness_jd_at_a_wall_needs_k_p_for_free_motion(robot):
    """Hole: stiffness-jd's conditions lacked stiffness's "K_p > 0 (free motion after contact loss: the wall is
    unilateral)": with K_p = diag(2000, 2000, 0) and a wall, K_p + K_e > 0 and verify held "every trajectory
    converges to x̄ = (0, 0, 0.72)", but a tool started above the wall is never pulled down (no spring along z
    in free space): the run from z_tool = 0.74 stays at 0.74 and never touches."""
    wall = "wall:normal=0,0,1,offset=0.72,k=20000"
    loop = close_loop(robot, "stiffness-jd", {"K_p": "diag(2000, 2000, 0)", "K_v": "400"}, environment=wall,
                      target=[0, 0, sp.Rational(70, 100)])
    v = lk.verify(loop)
    assert v["verdict"] == "fails"
    assert any("contact loss" in n and c["verdict"] == "fails" for n, c in _claims(v).items())
    ok = close_loop(robot, "stiffness-jd", GAINS, environment=wall, target=[0, 0, sp.Rational(70, 100)])
    assert lk.verify(ok)["verdict"] == "holds"
