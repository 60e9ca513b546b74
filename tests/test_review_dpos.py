"""Adversarial review of a276264 ("verify proves D(q) > 0 for every joint-space loop, or refutes it").

Goal of the review: make ``verify`` / ``recheck`` say "certified" / "re-verified" for something false.
Holes were ``xfail(strict=True)`` tests that failed on the reviewed code (each docstring says what was wrong and
what the right answer is); all are fixed and are now regression tests (platforms get the D(q) > 0 claim
too, hybrid's linearisation refuses a singular D in one line, the axis configurations find planar2's exact
singularity at q = 0, and the 9-joint panda.urdf gets a kinetic floor with its prismatic
fingers). Attacks that held are plain passing tests.
"""

from __future__ import annotations

import copy
import json

import pytest

import lyapkit as lk
from conftest import real_urdf_path, run_inprocess
from lyapkit.certify import recheck
from lyapkit.certify.verify import verify
from lyapkit.control import close_loop
from lyapkit.errors import LyapkitError
from lyapkit.lyapunov.analysis import D_POSITIVE
from lyapkit.properties import check_positive_definite

PD = {"Kp": "100", "Kd": "20"}
GAINS = {"pd": PD, "pd-gravity": PD, "computed-torque": {"Kp": "100", "Kv": "20"}, "pd-plus": PD,
         "li-slotine": {"Kd": "50", "Lambda": "5"}}
WALL = "wall:normal=0,1,offset=0.4,k=5e3..2e4"
TASK = {
    "stiffness": ({"Kp": "diag(500, 500)", "Kv": "diag(50, 50)"}, dict(environment=WALL, target="1.2,0.38")),
    "stiffness-jd": ({"Kp": "diag(500, 500)", "Kv": "diag(50, 50)"}, dict(environment=WALL, target="1.2,0.38")),
    "joint-stiffness": ({"Kx": "diag(500, 500)", "Kv": "diag(50, 50)"}, dict(target="0.3,1.2")),
    "joint-stiffness-frozen": ({"Kx": "diag(500, 500)", "Kv": "diag(50, 50)"}, dict(target="0.3,1.2")),
    "impedance": ({"Md": "diag(1, 1)", "Bd": "diag(40, 40)", "Kd": "diag(400, 400)"},
                  dict(environment=WALL, target="1.2,0.39")),
    "impedance-nofs": ({"Kd": "diag(500, 500)", "Bd": "diag(50, 50)"}, dict(environment=WALL, target="1.2,0.39")),
}
PLATFORM_GAINS = {"pd-gravity": {"Kp": "2000", "Kd": "400"}, "computed-torque": {"Kp": "100", "Kv": "20"},
                  "pd-plus": {"Kp": "2000", "Kd": "400"}}


@pytest.fixture(autouse=True)
def _cache(tmp_path, monkeypatch):
    monkeypatch.setenv("LYAPKIT_CACHE_DIR", str(tmp_path / "cache"))


def _ib(cert):
    got = [c for c in cert["claims"] if c["kind"] == "inertia_bounds"]
    assert len(got) == 1, [c["name"] for c in cert["claims"]]
    return got[0]


def _cert(v):
    return json.loads(json.dumps(v.certificate.to_dict()))


def _massless():
    return lk.load_robot("planar2", {"m2": 0, "I2": 0}, symbolic=False)


# ---------------------------------------------------------------------------------------------------------------
# HOLE 1: a parallel platform's M(x) > 0 is still an assumption; with a singular platform inertia the loop is
# certified (verify and recheck)
# ---------------------------------------------------------------------------------------------------------------

def _stewart_text(inertia):
    text = lk.models.library.builtin_path("stewart").read_text()
    old = "inertia = [0.2253, 0.2253, 0.45]"
    assert old in text
    return text.replace(old, f"inertia = {inertia}").replace('name = "stewart"', 'name = "stewart_rod"')


@pytest.fixture(scope="module")
def rod_platform(tmp_path_factory):
    """The built-in Stewart platform with a rod for a platform: inertia [0.2253, 0.2253, 0] about its com (a
    valid, positive semidefinite tensor: the loader accepts it). Rotation about the platform's own z axis then
    carries no kinetic energy, so M(x) is singular at every pose of the workspace box."""
    p = tmp_path_factory.mktemp("rod") / "stewart_rod.toml"
    p.write_text(_stewart_text("[0.2253, 0.2253, 0]"))
    return p


def test_the_rod_platform_is_accepted_and_its_inertia_is_singular(rod_platform):
    """Sanity for hole 1 (passes): the model loads, and exact LDL^T finds M(x) not positive definite."""
    robot = lk.load_robot(str(rod_platform))
    pd = check_positive_definite(robot)
    assert pd.verdict == "fails", pd.detail


@pytest.mark.parametrize("controller", sorted(PLATFORM_GAINS))
def test_a_platform_with_singular_inertia_is_not_certified(rod_platform, controller):
    """Hole (the change left it open; pd-plus with trajectory="setpoint"): ``_assemble`` adds the D(q) > 0 claim only when
    ``loop.robot.chain.platform is None``; for a platform it makes the legs/J(x) claims only, and keeps
    "D(q) > 0 for all q (checked at samples ...)" as an *assumption*. pd-gravity, computed-torque and pd-plus
    (set point) on the rod platform, whose M(x) is singular everywhere (test above), print "certified", exit 0,
    and the certificate re-verifies. li-slotine and stiffness-jd on the same robot are refuted, because their
    own hooks make the claim. Right answer: refuted (exit 1) with the LDL^T witness, like li-slotine.

    Reproduce: lyapkit verify pd-gravity --robot stewart_rod.toml --gain Kp=2000 --gain Kd=400
    (stewart_rod.toml = stewart.toml with inertia = [0.2253, 0.2253, 0])."""
    robot = lk.load_robot(str(rod_platform))
    kw = {"trajectory": "setpoint"} if controller == "pd-plus" else {}
    v = verify(close_loop(robot, controller, PLATFORM_GAINS[controller], **kw))
    rc = recheck(v.certificate).verdict
    assert v["verdict"] != "holds" and rc != "holds", (v["verdict"], rc, v["assumptions"])


def test_the_cli_refutes_a_singular_platform(rod_platform):
    r = run_inprocess(["verify", "pd-gravity", "--robot", str(rod_platform), "--gain", "Kp=2000", "--gain",
                       "Kd=400"])
    assert r.code == 1 and "✓ certified" not in r.stdout and "refuted" in r.stdout.split("Claims")[0], r.stdout[:400]


def test_no_platform_certificate_rests_on_the_sampled_d_positive_assumption():
    """Same root cause on the built-in stewart (whose M(x) is positive definite, so that verdict is not false):
    pd-gravity is certified with D_POSITIVE ("checked at samples") among its assumptions, which the commit says
    never happens behind a certificate. Right answer: the M(x) bound claim (as stiffness-jd makes it) and the
    assumption replaced by "(certified above)"."""
    v = verify(close_loop(lk.load_robot("stewart"), "pd-gravity", PLATFORM_GAINS["pd-gravity"]))
    assert v["verdict"] == "holds"
    assert D_POSITIVE not in v["assumptions"], v["assumptions"]


# ---------------------------------------------------------------------------------------------------------------
# HOLE 2 (robustness, predates the change): hybrid on a singular D is a traceback, not a verdict
# ---------------------------------------------------------------------------------------------------------------

def test_hybrid_on_a_singular_inertia_is_a_verdict_not_a_traceback():
    """``analyze`` of hybrid inverts D at an equilibrium (kinematic_stability.joint_selection_linearisation:
    ``D.inv()``) before verify can make its D(q) > 0 claim: planar2 with m2 = I2 = 0 escapes with
    ``ZeroDivisionError: matrix is singular``. Right answer: refuted (exit 1, D(q) > 0 fails) or one line of
    error (exit 2); never a traceback (DESIGN 11)."""
    r = run_inprocess(["verify", "hybrid", "--robot", "planar2", "--param", "m2=0", "--param", "I2=0",
                       "--gain", "S=diag(1,0)", "--gain", "K_p=diag(400,0)", "--gain", "K_v=diag(40,40)",
                       "--gain", "K_f=diag(0,1/100)", "--gain", "K_i=diag(0,1/2)", "--environment", WALL,
                       "--force", "0,-10"])
    assert r.code in (1, 2) and "Traceback" not in r.stderr, r.stderr[-300:]


# ---------------------------------------------------------------------------------------------------------------
# Regression (not a false certificate): the real Panda URDF is no longer certified
# ---------------------------------------------------------------------------------------------------------------

@pytest.mark.slow
def test_pd_gravity_on_the_panda_urdf_is_still_certified():
    """panda.urdf has 9 joints (7 revolute, two prismatic fingers with limits [0, 0.04]). Was a strict xfail: the
    kinetic floor needed every joint revolute and the box search proved no d_min > 0 within its budget, so
    pd-gravity was inconclusive where it had been "certified" on the sampled D(q) > 0 assumption. Fixed: the
    floor takes the fingers apart from the arm (Young's inequality on their energy, tests/test_kinetic_tips.py),
    d_min = 0.000415686 certified (seen 0.0044)."""
    robot = lk.load_robot(str(real_urdf_path("panda")))
    v = verify(close_loop(robot, "pd-gravity", PD))
    assert v["verdict"] == "holds", [c["detail"][:120] for c in v["claims"] if c["verdict"] != "holds"]
    assert recheck(v.certificate).verdict == "holds"


# ---------------------------------------------------------------------------------------------------------------
# D singular at isolated configurations only: not certified (held), but not refuted either (weakness)
# ---------------------------------------------------------------------------------------------------------------

@pytest.fixture(scope="module")
def isolated():
    """planar2 with m1 = I1 = I2 = 0: det D = m2^2 l1^2 lc2^2 sin^2 q2, singular exactly at q2 = 0 and pi (an
    exact rational configuration), positive definite elsewhere. Before a276264 pd-gravity said "certified"."""
    import os
    import tempfile

    os.environ.setdefault("LYAPKIT_CACHE_DIR", tempfile.mkdtemp())
    robot = lk.load_robot("planar2", {"m1": 0, "I1": 0, "I2": 0}, symbolic=False)
    return verify(close_loop(robot, "pd-gravity", PD))


def test_isolated_singularity_is_not_certified(isolated):
    assert isolated["verdict"] != "holds" and not isolated["certified"]
    assert _ib(_cert(isolated))["verdict"] != "holds"
    assert recheck(isolated.certificate).verdict == isolated["verdict"]


def test_isolated_singularity_is_refuted_at_q2_zero(isolated):
    """The 64 random samples of check_positive_definite miss q2 = 0, so the claim is inconclusive (exit 3) after
    the box search spends its whole budget on an unprovable target (about 1.5 s -> 6-11 s). The commit promises
    to refute "at a configuration"; trying q = 0 / the stationary points of the sampled minimum eigenvalue would
    give the exact witness. Right answer: refuted (exit 1) at q2 = 0. Not a false certificate."""
    assert isolated["verdict"] == "fails"


# ---------------------------------------------------------------------------------------------------------------
# Attacks that held
# ---------------------------------------------------------------------------------------------------------------

@pytest.mark.parametrize("controller", sorted(TASK))
def test_task_space_controllers_on_a_singular_inertia_are_refuted(controller):
    gains, kw = TASK[controller]
    v = verify(close_loop(_massless(), controller, gains, **kw))
    assert v["verdict"] == "fails" and _ib(_cert(v))["verdict"] == "fails"
    assert recheck(v.certificate).verdict == "fails"


def test_a_mass_on_the_next_axis_in_a_urdf_is_refuted(tmp_path):
    """A URDF whose second link has its mass on its own joint axis and zero inertia: D22 = 0 for every q."""
    p = tmp_path / "axis2.urdf"
    p.write_text("""<?xml version="1.0"?>
<robot name="axis2"><link name="base"/>
  <link name="l1"><inertial><origin xyz="0.5 0 0"/><mass value="1"/>
    <inertia ixx="0.01" iyy="0.08" izz="0.08" ixy="0" ixz="0" iyz="0"/></inertial></link>
  <link name="l2"><inertial><origin xyz="0 0 0"/><mass value="1"/>
    <inertia ixx="0" iyy="0" izz="0" ixy="0" ixz="0" iyz="0"/></inertial></link>
  <joint name="j1" type="revolute"><parent link="base"/><child link="l1"/><origin xyz="0 0 0"/>
    <axis xyz="0 0 1"/><limit lower="-3.14" upper="3.14" effort="1" velocity="1"/></joint>
  <joint name="j2" type="revolute"><parent link="l1"/><child link="l2"/><origin xyz="1 0 0"/>
    <axis xyz="0 0 1"/><limit lower="-3.14" upper="3.14" effort="1" velocity="1"/></joint>
</robot>""")
    r = run_inprocess(["verify", "pd-gravity", "--robot", str(p), "--gain", "Kp=100", "--gain", "Kd=20",
                       "--format", "json"])
    assert r.code == 1, r.stderr
    assert json.loads(r.stdout)["counterexample"]["z"] == ["0", "1"]


@pytest.mark.parametrize("param", ["m2=-1", "I2=-1"])
def test_negative_inertial_parameters_are_refused_at_load(param):
    r = run_inprocess(["verify", "pd-gravity", "--robot", "planar2", "--param", param, "--gain", "Kp=100",
                       "--gain", "Kd=20"])
    assert r.code == 2 and r.stderr.startswith("lyapkit: error:") and "Traceback" not in r.stderr


@pytest.mark.parametrize("params", [{"m2": "1/1000000000000", "I2": 0},
                                    {"m1": "7000000", "m2": "2000000", "I1": 3, "I2": 0, "l1": 1,
                                     "lc1": "7/1000", "lc2": 2000}])
def test_extreme_scales_give_sound_bounds(params):
    """Tiny and huge inertias: the certified d_min stays below the exact smallest eigenvalue (planar2's D depends
    on q2 only; its minimum is compared at 721 exact rational points on the circle, ~100 digits)."""
    import mpmath as mp
    import sympy as sp

    robot = lk.load_robot("planar2", params, symbolic=False)
    v = verify(close_loop(robot, "pd-gravity", PD))
    d_min = sp.Rational(v["bounds"]["d_min_exact"])
    d_max = sp.Rational(v["bounds"]["d_max_exact"])
    D = sp.Matrix(robot.D).subs(robot.params)
    (q2,) = D.free_symbols
    mp.mp.dps = 100
    for k in range(721):
        t = sp.Rational(k - 360, 40)  # tan(q2 / 2)
        M = D.subs({sp.cos(q2): (1 - t**2) / (1 + t**2), sp.sin(q2): 2 * t / (1 + t**2)})
        a, b, c = (mp.mpf(sp.Rational(M[i, j]).p) / sp.Rational(M[i, j]).q for i, j in ((0, 0), (0, 1), (1, 1)))
        r = mp.sqrt(((a - c) / 2) ** 2 + b**2)
        assert d_min <= (a + c) / 2 - r + mp.mpf(10) ** -80 and (a + c) / 2 + r <= d_max + mp.mpf(10) ** -80


def test_every_meaningful_edit_of_the_inertia_claim_is_refused():
    v = verify(close_loop(lk.load_robot("planar2"), "pd-gravity", PD))
    base = _cert(v)
    assert recheck(copy.deepcopy(base)).verdict == "holds"
    part = _ib(base)["data"]["partition"]
    edits = {
        "d_min above the truth": lambda c: _ib(c)["data"].update(d_min="1/10"),
        "d_max below the truth": lambda c: _ib(c)["data"].update(d_max="1/10"),
        "d_min 0, structural": lambda c: _ib(c)["data"].update(d_min="0", partition="|" + part.split("|")[1]),
        "garbage partition": lambda c: _ib(c)["data"].update(partition="x|y"),
        "domain": lambda c: _ib(c)["data"].update(domain="q in nowhere"),
        "leaves": lambda c: _ib(c)["data"].update(leaves=12345),
        "kind": lambda c: _ib(c).update(kind="analysis"),
        "deleted": lambda c: c.update(claims=[x for x in c["claims"] if x["kind"] != "inertia_bounds"]),
        "duplicated": lambda c: c["claims"].append(copy.deepcopy(_ib(c))),
        "subject params": lambda c: c["subject"]["robot"].update(params={"m2": "0", "I2": "0"}),
    }
    for what, edit in edits.items():
        c = copy.deepcopy(base)
        edit(c)
        assert recheck(c).verdict == "fails", what


def test_a_refuted_certificate_stays_refuted_whatever_is_edited():
    v = verify(close_loop(_massless(), "pd-gravity", PD))
    base = _cert(v)
    assert v["verdict"] == "fails" and recheck(copy.deepcopy(base)).verdict == "fails"
    normal = _ib(_cert(verify(close_loop(lk.load_robot("planar2"), "pd-gravity", PD))))["data"]

    def all_holds(c):
        for x in c["claims"]:
            x["verdict"] = "holds"
        c.update(verdict="holds", certified=True)

    edits = {
        "verdicts": all_holds,
        "d_min positive, structural": lambda c: (_ib(c)["data"].update(d_min="1/1000"), all_holds(c)),
        "the regular robot's partition": lambda c: (_ib(c)["data"].update(
            {k: normal[k] for k in ("d_min", "d_max", "partition", "leaves")}), all_holds(c)),
        "deleted": lambda c: (c.update(claims=[x for x in c["claims"] if x["kind"] != "inertia_bounds"]),
                              all_holds(c)),
    }
    for what, edit in edits.items():
        c = copy.deepcopy(base)
        edit(c)
        assert recheck(c).verdict == "fails", what


def test_a_tampered_cache_entry_cannot_make_a_singular_inertia_hold(tmp_path):
    """The massless robot's cache entry overwritten with the regular robot's bounds (d_min > 0, its partition):
    refused with a warning and recomputed; the loop stays refuted."""
    cache = tmp_path / "cache"
    good = verify(close_loop(lk.load_robot("planar2"), "pd-gravity", PD))
    entries = set(cache.glob("inertia-*.json"))
    assert verify(close_loop(_massless(), "pd-gravity", PD))["verdict"] == "fails"
    (entry,) = set(cache.glob("inertia-*.json")) - entries
    data = json.loads(entry.read_text())
    gd = _ib(_cert(good))["data"]
    data.update(d_min=gd["d_min"], d_max=gd["d_max"], partition=gd["partition"])
    entry.write_text(json.dumps(data))
    again = verify(close_loop(_massless(), "pd-gravity", PD))
    assert again["verdict"] == "fails" and _ib(_cert(again))["verdict"] == "fails"


def test_the_prismatic_box_hypothesis_is_carried_everywhere():
    """rp with I1 = I2 = lc1 = 0: D11 = m2 q2^2 is singular at q2 = 0, outside the limits [1/5, 1]. Certified on
    the joint-limit box, and the box is in the claim's name, the theorem, the hypotheses and the JSON domain."""
    r = run_inprocess(["verify", "pd-gravity", "--robot", "rp", "--param", "I1=0", "--param", "I2=0", "--param",
                       "lc1=0", "--gain", "Kp=100", "--gain", "Kd=20", "--format", "json"])
    assert r.code == 0, r.stderr
    out = json.loads(r.stdout)
    box = "q2 in [1/5, 1]"
    assert box in out["domain"] and box in out["bounds"]["domain"]
    assert any(box in h and "stays" in h for h in out["hypotheses"])
    cert = out["certificate"]
    assert box in _ib(cert)["name"]
    theorem = next(c for c in cert["claims"] if c["name"].startswith("theorem"))
    assert "hypothesis" in theorem["detail"] and box in theorem["detail"]
    assert recheck(cert).verdict == "holds"


@pytest.mark.parametrize("controller", ["pd", "pd-gravity", "computed-torque", "li-slotine", "pd-plus"])
def test_cli_exit_code_json_and_recheck_agree_on_the_massless_arm(controller, tmp_path):
    gains = [f"--gain={k}={v}" for k, v in GAINS[controller].items()]
    cert = tmp_path / "c.json"
    r = run_inprocess(["verify", controller, "--robot", "planar2", "--param", "m2=0", "--param", "I2=0", *gains,
                       "--format", "json", "--certificate", str(cert)])
    out = json.loads(r.stdout)
    assert r.code == 1 and out["verdict"] == "fails" and out["certified"] is False
    assert out["certificate"]["verdict"] == "fails" and out["certificate"]["certified"] is False
    rc = run_inprocess(["recheck", str(cert)])
    assert rc.code == 1 and "does not verify" in rc.stdout and "re-verified" not in rc.stdout


def test_a_massless_platform_is_refused_at_load(tmp_path):
    """A platform with zero mass is refused at load (one line), so only the inertia can be singular."""
    p = tmp_path / "m0.toml"
    p.write_text(_stewart_text("[0.2253, 0.2253, 0.45]").replace("mass = 10", "mass = 0"))
    with pytest.raises(LyapkitError):
        lk.load_robot(str(p))
