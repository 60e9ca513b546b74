"""The certified workspace of a platform (lyapkit/certify/workspace.py, issue 16).

The built-in stewart's workspace box (+-5 cm, z in [0.45, 0.55], +-10 deg) keeps its legs within their
limits [0.42, 0.80] (leg 1 ranges over 0.4415 to 0.7724, reached at vertices of the box): its certificate
must hold (``stewart-wide`` below is the same file). With the legs' limits [0.45, 0.75] of an earlier
version of the file (``stewart-narrow``), the same box takes every leg beyond them, and must be refuted.
"""

from __future__ import annotations

import itertools
import json
import math

import flint
import numpy as np
import pytest

import lyapkit as lk
from lyapkit.certify import recheck
from lyapkit.certify.enclosure import InertiaEnclosure
from lyapkit.certify.poses import batch_legs, pose_box
from lyapkit.certify.workspace import certify_workspace, det_A_poly
from lyapkit.errors import InputError, ModelError
from lyapkit.models.library import builtin_path
from lyapkit.parallel import platform_kinematics

from conftest import cli_subprocess, run_inprocess  # noqa: E402
import sys  # noqa: E402

CLI = [sys.executable, "-m", "lyapkit.cli"]


def _robot_file(tmp, name, limits):
    text = builtin_path("stewart").read_text(encoding="utf-8")
    text = text.replace('name = "stewart"', f'name = "{name}"').replace("limits = [0.42, 0.8]", f"limits = {limits}")
    path = tmp / f"{name}.toml"
    path.write_text(text, encoding="utf-8")
    return path


@pytest.fixture(scope="module")
def files(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("workspace")
    return {"wide": _robot_file(tmp, "stewart-wide", "[0.42, 0.8]"),
            "narrow": _robot_file(tmp, "stewart-narrow", "[0.45, 0.75]"),
            "tight": _robot_file(tmp, "stewart-tight", "[0.43, 0.7724]"), "dir": tmp}


@pytest.fixture(scope="module")
def wide(files):
    robot = lk.load_robot(str(files["wide"]))
    return robot, certify_workspace(robot)


@pytest.fixture(scope="module")
def narrow(files):
    return certify_workspace(lk.load_robot(str(files["narrow"])))


@pytest.fixture(scope="module")
def singular():
    return certify_workspace(lk.load_robot("stewart"), {"psi": (1.4, 1.7)})


def _claims(result):
    return {c.kind if c.kind != "leg_length" else c.name: c for c in result.certificate.claims}


def _uniform(box, n, seed):
    lo = np.array([float(a) for a, _ in box])
    hi = np.array([float(b) for _, b in box])
    return np.random.default_rng(seed).uniform(lo, hi, (n, 6))


# -- the polynomials the claims rest on ------------------------------------------------------------------

def test_det_A_poly_is_det_of_A():
    robot = lk.load_robot("stewart")
    pk = platform_kinematics(robot)
    det = det_A_poly(robot)
    for x in _uniform(pose_box(robot, {"psi": (-3, 3), "z": (0.3, 0.8)}), 20, 1):
        pt = [*x[:3], *((math.cos(a), math.sin(a)) for a in x[3:])]
        assert float(robot.ring.evaluate(det, pt)) == pytest.approx(np.linalg.det(pk.A(x)), rel=1e-9, abs=1e-12)
        s, A = batch_legs(pk, x[None])
        assert np.allclose(A[0], pk.A(x), atol=1e-13) and np.allclose(s[0], pk.legs(x), atol=1e-13)


def test_a_scalar_polynomial_has_an_enclosure_and_a_non_square_matrix_does_not():
    robot = lk.load_robot("stewart")
    l2 = platform_kinematics(robot).length2_poly
    assert InertiaEnclosure(robot, [[l2[0]]], name="l1^2").n == 1
    with pytest.raises(ModelError, match="not a square matrix"):
        InertiaEnclosure(robot, [[l2[0], l2[1]]], name="two legs")


def test_the_structural_bound_covers_a_box_beyond_the_prismatic_limits():
    # z in [3, 4] lies beyond the workspace limits z in [0.45, 0.55]: the fall-back bound must be the box's
    robot = lk.load_robot("stewart")
    l2 = platform_kinematics(robot).length2_poly
    enc = InertiaEnclosure(robot, [[l2[0]]], box={2: (3, 4)})
    x = np.array([0.05, 0.05, 4.0, 0.1, 0.1, 0.1])
    assert float(enc.hi_struct) >= platform_kinematics(robot).lengths(x)[0] ** 2 > 15


# -- holds ---------------------------------------------------------------------------------------------

def test_certificate_holds_on_the_default_box(wide):
    from lyapkit.certify.subject import model_hash

    robot, res = wide
    assert model_hash(robot) == model_hash(lk.load_robot("stewart"))  # the built-in, under another name
    assert res.verdict == "holds", [c.detail for c in res.certificate.claims]
    assert all(c.verdict == "holds" for c in res.certificate.claims)
    assert res.det_J_min is not None and res.det_J_min > 0
    m_lo, m_hi = res.inertia
    assert 0 < m_lo <= m_hi
    # the bounds are the box's, not the whole pose space: compare with the seen extremes
    for (lo, hi), (slo, shi) in zip(res.legs, res.seen["legs"]):
        assert float(lo) <= slo and shi <= float(hi)
        assert slo - float(lo) < 0.01 * slo and float(hi) - shi < 0.01 * shi  # within 1 %


def test_certified_bounds_hold_at_100000_random_poses(wide):
    robot, res = wide
    pk = platform_kinematics(robot)
    X = _uniform(res.box, 100_000, 7)
    L = np.empty((len(X), 6))
    detJ = np.empty(len(X))
    for k, x in enumerate(X):
        L[k] = pk.lengths(x)
        detJ[k] = np.linalg.det(pk.jacobian(x))
    limits = np.array([[float(a), float(b)] for a, b in robot.chain.platform.leg_limits])
    legs = np.array([[float(a), float(b)] for a, b in res.legs])
    assert np.all(L >= legs[:, 0]) and np.all(L <= legs[:, 1])
    assert np.all(L >= limits[:, 0]) and np.all(L <= limits[:, 1])
    assert np.all(np.sign(detJ) == np.sign(detJ[0]))
    assert np.abs(detJ).min() >= float(res.det_J_min)
    assert float(res.det_J_min) > 0.8 * np.abs(detJ).min()  # not a vacuous bound (the AM-GM bound is 13 % below)
    assert "AM-GM" in _claims(res)["jacobian"].detail
    m_lo, m_hi = (float(v) for v in res.inertia)
    num = robot.numeric()
    lo, hi = np.inf, -np.inf
    for a in range(0, len(X), 10_000):
        ev = np.linalg.eigvalsh(num.batch(X[a:a + 10_000])["D"])
        lo, hi = min(lo, ev[:, 0].min()), max(hi, ev[:, -1].max())
    assert m_lo <= lo and hi <= m_hi * (1 + 1e-12)
    assert lo - m_lo < 0.02 * lo


def test_a_holding_certificate_rechecks_with_no_search_and_sabotage_fails(wide, monkeypatch):
    from lyapkit.certify import bounds

    _, res = wide
    good = res.certificate.to_dict()
    with monkeypatch.context() as m:
        m.setattr(bounds, "_search", lambda *a, **k: pytest.fail("recheck searched"))
        assert recheck(json.loads(json.dumps(good))).verdict == "holds"

    def sabotaged(edit):
        d = json.loads(json.dumps(good))
        edit(d)
        return recheck(d)

    def tighten_leg(d):  # l_1^2 >= a bound above its true minimum: the leaves cannot prove it
        c = d["claims"][0]
        c["data"]["d_min"] = str(flint.fmpq(c["data"]["d_min"]) * flint.fmpq(11, 10))

    def tighten_det(d):
        c = d["claims"][6]
        c["data"]["d_min"] = str(flint.fmpq(c["data"]["d_min"]) * 2)

    def cut_partition(d):  # one split fewer: not a tree
        c = d["claims"][6]
        c["data"]["partition"] = c["data"]["partition"][1:]

    def swap_partition(d):  # a well-formed partition of another claim (legs 1 and 4 differ)
        d["claims"][0]["data"]["partition"] = d["claims"][3]["data"]["partition"]

    def inflate_det_j(d):
        c = d["claims"][6]
        c["data"]["det_J_min"] = c["margin"] = str(flint.fmpq(c["data"]["det_J_min"]) * 3)

    def inflate_amgm(d):  # |det A| - c S^3 > 0 with a larger c: its partition cannot prove it
        a = d["claims"][6]["data"]["amgm"]
        a["c"] = str(flint.fmpq(a["c"]) * 2)

    def drop_claim(d):
        del d["claims"][7]

    def widen_box(d):
        d["subject"]["box"]["psi"] = ["-1", "1"]

    def other_model(d):
        d["subject"]["robot"]["model_sha256"] = "0" * 64

    for edit in (tighten_leg, tighten_det, cut_partition, swap_partition, inflate_det_j, inflate_amgm, drop_claim,
                 widen_box, other_model):
        out = sabotaged(edit)
        assert out.verdict == "fails", edit.__name__
        if edit is tighten_det:
            assert "does not prove" in [c for c in out.claims if c.name == "J(x) non-singular"][0].detail


# -- fails ---------------------------------------------------------------------------------------------

def test_the_box_takes_legs_beyond_narrower_limits(narrow, files):
    res = narrow
    robot = lk.load_robot(str(files["narrow"]))
    pk = platform_kinematics(robot)
    # an independent look: the float inverse kinematics at the box's vertices
    lo = np.array([float(a) for a, _ in res.box])
    hi = np.array([float(b) for _, b in res.box])
    L = np.array([pk.lengths(lo + np.array(v) * (hi - lo)) for v in itertools.product((0, 1), repeat=6)])
    assert L[:, 0].min() < 0.45 and L[:, 0].max() > 0.75
    assert res.verdict == "fails"
    for i in range(6):
        c = _claims(res)[f"leg {i + 1} within its limits"]
        assert c.verdict == "fails"
        w = c.data["witness"]
        x = [float(flint.fmpq(w["pose"][nm])) for nm in ("x", "y", "z")] + \
            [float(w["pose"][nm]["angle"]) for nm in ("psi", "theta", "phi")]
        assert np.all(x >= lo) and np.all(x <= hi)
        li = pk.lengths(x)[i]
        assert li < 0.45 - 1e-6 or li > 0.75 + 1e-6
        assert math.sqrt(float(flint.fmpq(w["l2"]))) == pytest.approx(li, rel=1e-9)
    # the other two claims hold: a failing leg does not hide them
    assert _claims(res)["jacobian"].verdict == "holds" and _claims(res)["inertia_box"].verdict == "holds"
    assert recheck(res.certificate.to_dict()).verdict == "fails"


def test_a_box_containing_a_singular_pose_is_refuted_with_a_sign_change(singular):
    res = singular
    robot = lk.load_robot("stewart")
    pk = platform_kinematics(robot)
    # the singular pose of the notes: psi = pi/2, theta = phi = 0, p = (0, 0, 0.5) (inside the box)
    assert abs(np.linalg.det(pk.A([0, 0, 0.5, math.pi / 2, 0, 0]))) < 1e-12
    c = _claims(res)["jacobian"]
    assert c.verdict == "fails" and "changes sign" in c.detail
    dets = []
    for w in c.data["witness"]:
        x = [float(flint.fmpq(w["pose"][nm])) for nm in ("x", "y", "z")] + \
            [float(w["pose"][nm]["angle"]) for nm in ("psi", "theta", "phi")]
        assert 1.4 <= x[3] <= 1.7
        dets.append(np.linalg.det(pk.jacobian(x)))
        assert float(flint.fmpq(w["det_A"])) == pytest.approx(np.linalg.det(pk.A(x)), rel=1e-9)
    assert dets[0] * dets[1] < 0
    # recheck re-evaluates the poses exactly: a pose moved to where det A has the other sign fails
    d = res.certificate.to_dict()
    assert recheck(json.loads(json.dumps(d))).verdict == "fails"
    j = [k for k, cl in enumerate(d["claims"]) if cl["name"] == "J(x) non-singular"][0]
    stored = recheck(json.loads(json.dumps(d)))
    assert [cl.detail for cl in stored.claims if cl.name == "J(x) non-singular"][0].startswith("recheck: det A =")
    d["claims"][j]["data"]["witness"][0] = d["claims"][j]["data"]["witness"][1]
    out = recheck(d)
    assert "differ" in [cl.detail for cl in out.claims if cl.name == "J(x) non-singular"][0]


def test_a_box_where_the_legs_are_too_long_fails_but_j_and_m_hold():
    robot = lk.load_robot("stewart")
    box = {"x": (-0.01, 0.01), "y": (-0.01, 0.01), "z": (0.78, 0.80), "psi": (-0.02, 0.02), "theta": (-0.02, 0.02),
           "phi": (-0.02, 0.02)}
    res = certify_workspace(robot, box, samples=2000)
    assert res.verdict == "fails"
    legs = [c for c in res.certificate.claims if c.kind == "leg_length"]
    assert all(c.verdict == "fails" and "> 0.8" in c.detail for c in legs), [c.detail for c in legs]
    assert all(float(lo) > 0.8 for lo, _ in res.legs)  # every pose of the box: the legs are beyond 0.8
    assert _claims(res)["jacobian"].verdict == "holds"


def test_inconclusive_when_the_bound_straddles_a_limit_no_pose_reaches(files):
    # leg 1's largest length on the box is 0.772358 (a vertex); its certified bound 0.7727 is above 0.7724
    robot = lk.load_robot(str(files["tight"]))
    res = certify_workspace(robot, samples=2000)
    c = _claims(res)["leg 1 within its limits"]
    assert c.verdict == "inconclusive" and "no pose of the box" in c.detail
    assert res.verdict == "inconclusive"
    assert recheck(res.certificate.to_dict()).verdict == "inconclusive"


# -- input ---------------------------------------------------------------------------------------------

@pytest.mark.parametrize("box, match", [
    ({"w": (0, 1)}, "box w: unknown coordinate"),
    ({"x": (1, 0)}, "box x: expected lower < upper"),
    ({"theta": (0, 1.6)}, "box theta: theta must stay inside"),
    ({"psi": (-4, 0)}, "box psi: an angle range must lie in"),
    ({"z": ("__import__('os')", 1)}, "box z: unknown function"),
    ({"z": (float("nan"), 1)}, "box z: nan is not a finite number"),
    ({"z": 1}, "box z: expected a range"),
])
def test_bad_boxes_are_refused(box, match):
    with pytest.raises(InputError, match=match):
        pose_box(lk.load_robot("stewart"), box)


def test_a_serial_arm_has_no_workspace_certificate():
    with pytest.raises(InputError, match="not a parallel platform"):
        certify_workspace(lk.load_robot("planar2"))


# -- the command line ----------------------------------------------------------------------------------

def test_cli_exit_codes_cert_and_recheck(files):
    cert = files["dir"] / "wide.json"
    small = "x=-0.01..0.01,y=-0.01..0.01,z=0.49..0.51,psi=-0.05..0.05,theta=-0.05..0.05,phi=-0.05..0.05"
    run = run_inprocess(["workspace", str(files["wide"]), "--box", small, "--cert", str(cert), "--format", "json"])
    assert run.code == 0, run.stderr
    assert json.loads(run.stdout)["verdict"] == "holds"
    run = run_inprocess(["recheck", str(cert)])
    assert run.code == 0 and "re-verified" in run.stdout, run.stdout
    d = json.loads(cert.read_text())
    d["claims"][6]["data"]["d_min"] = str(flint.fmpq(d["claims"][6]["data"]["d_min"]) * 2)
    bad = files["dir"] / "bad.json"
    bad.write_text(json.dumps(d))
    run = run_inprocess(["recheck", str(bad)])
    assert run.code == 1 and "does not verify" in run.stdout
    run = run_inprocess(["workspace", str(files["tight"]), "--format", "markdown"])
    assert run.code == 3 and "| leg 1 within its limits | ? inconclusive |" in run.stdout, run.stdout


def test_cli_subprocess_fails_and_bad_box(tmp_path):
    run = cli_subprocess([*CLI, "workspace", "stewart", "--box", "psi=1.4..1.7,theta=-pi/18..pi/18", "--format",
                          "markdown"], tmp_path)
    assert run.code == 1 and run.stderr == "", run.stderr
    assert "det A changes sign" in run.stdout and "# Certified workspace: stewart" in run.stdout
    assert "| J(x) non-singular | ✗ fails |" in run.stdout and "| psi | 7/5 | 17/10 |" in run.stdout
    for args, where in ((["--box", "x=0.1"], "--box x: expected LO..HI"), (["--box", "q7=0..1"], "--box q7"),
                        (["--box", "x=0..1", "--box", "x=0..2"], "--box x: given twice"),
                        (["--box", "theta=-2..2"], "--box theta"), (["--box", "x=a..1"], "--box x")):
        run = cli_subprocess([*CLI, "workspace", "stewart", *args], tmp_path)
        assert run.code == 2, (args, run.stderr)
        assert run.stdout == "" and len(run.stderr.splitlines()) == 1 and where in run.stderr, run.stderr
        assert "Traceback" not in run.stderr


def test_cli_cert_into_a_missing_directory_fails_before_the_search(tmp_path):
    """--cert is checked before the (long) certification, and the file is written atomically (no half file)."""
    missing = tmp_path / "nowhere" / "c.json"
    run = run_inprocess(["workspace", "stewart", "--cert", str(missing)])
    assert run.code == 2 and "--cert" in run.stderr and "does not exist" in run.stderr, run.stderr
    assert len(run.stderr.strip().splitlines()) == 1 and run.seconds < 10
    assert not missing.parent.exists()
    (tmp_path / "d.json").mkdir()
    run = run_inprocess(["workspace", "stewart", "--cert", str(tmp_path / "d.json")])
    assert run.code == 2 and "is a directory" in run.stderr
