"""Issue 9 regressions: verify must never print a false certificate.

Each test here failed on the main before the fix: the bounds cache shared between
robots that differ only in joint limits, a tampered cache trusted, certificates
that re-checked as `holds` after edits that change their meaning, verdicts that
contradicted themselves.
"""

from __future__ import annotations

import copy
import json

import flint
import numpy as np
import pytest

import lyapkit as lk
from lyapkit.certify import recheck
from lyapkit.certify.bounds import check_inertia_partition, inertia_bounds
from lyapkit.certify.verify import verify
from lyapkit.control import close_loop
from lyapkit.models.library import builtin_path

from conftest import cli_subprocess, run_inprocess


@pytest.fixture(autouse=True)
def _cache(tmp_path, monkeypatch):
    monkeypatch.setenv("LYAPKIT_CACHE_DIR", str(tmp_path / "cache"))


@pytest.fixture()
def rp_long(tmp_path):
    text = builtin_path("rp").read_text().replace("limits = [0.2, 1.0]", "limits = [0.2, 10.0]")
    assert "10.0" in text
    path = tmp_path / "rp_long.toml"
    path.write_text(text)
    return str(path)


def _sampled_dmax(robot, m=20000):
    rng = np.random.default_rng(3)
    worst = 0.0
    lo, hi = (float(v) for v in robot.chain.bodies[1].limits)
    for _ in range(200):
        q = [rng.uniform(-np.pi, np.pi), rng.uniform(lo, hi)]
        worst = max(worst, np.linalg.eigvalsh(robot.evaluate(q)["D"])[-1])
    return worst


def test_bounds_cache_distinguishes_joint_limits(rp_long):
    """Item 1: the rp cache entry must not serve a robot with longer prismatic limits."""
    short = verify(close_loop(lk.load_robot("rp"), "li-slotine", {"Kd": "100", "Lambda": "20"}))
    robot = lk.load_robot(rp_long)
    long_ = verify(close_loop(robot, "li-slotine", {"Kd": "100", "Lambda": "20"}))
    assert short["bounds"]["cached"] is False and long_["bounds"]["cached"] is False
    assert long_["bounds"]["d_max"] >= _sampled_dmax(robot) > 90
    assert long_["rate"] < 1.0 < short["rate"]


def test_bounds_budget_is_a_count_of_boxes():
    """Item 1: the same robot gives the same certificate (no wall clock in the search)."""
    robot = lk.load_robot("planar3")
    a, b = inertia_bounds(robot, max_boxes=40), inertia_bounds(robot, max_boxes=40)
    assert a["boxes"] == b["boxes"] <= 40 and a["partition"] == b["partition"]
    assert a["d_min"] == b["d_min"] and a["d_max"] == b["d_max"]


def test_prismatic_limits_are_a_hypothesis():
    """Item 2: the bounds claim and the theorem say where they hold."""
    v = verify(close_loop(lk.load_robot("rp"), "li-slotine", {"Kd": "100", "Lambda": "20"}))
    name = next(c["name"] for c in v["claims"] if c["name"].startswith("d_min I"))
    assert "q2 in [1/5, 1]" in name and "all q" not in name
    assert any("stays in" in h and "q2 in [1/5, 1]" in h for h in v["hypotheses"])
    planar = verify(close_loop(lk.load_robot("planar2"), "li-slotine", {"Kd": "100", "Lambda": "20"}))
    assert any(c["name"].endswith("for all q") for c in planar["claims"])
    assert not any("stays in" in h for h in planar["hypotheses"])


def test_tampered_cache_is_refused_and_recomputed(tmp_path, capsys):
    """Item 3: an edited bounds cache gives a warning and the honest bounds, never its own numbers."""
    loop = close_loop(lk.load_robot("planar2"), "li-slotine", {"Kd": "100", "Lambda": "20"})
    honest = verify(loop)
    (entry,) = (tmp_path / "cache").glob("inertia-*.json")
    data = json.loads(entry.read_text())
    data["d_min"], data["d_max"] = "1/20", "1/10"
    entry.write_text(json.dumps(data))
    again = verify(loop)
    assert "refused" in capsys.readouterr().err
    assert again["bounds"]["cached"] is False
    assert again["bounds"]["d_max"] == honest["bounds"]["d_max"] and again["rate"] == honest["rate"]
    # a cache entry whose partition was cut short does not cover the box: refused too
    data = json.loads(entry.read_text())
    data["partition"] = data["partition"][:-1]
    entry.write_text(json.dumps(data))
    assert verify(loop)["bounds"]["cached"] is False


def test_stored_partition_is_reverified_and_can_fail():
    robot = lk.load_robot("planar2")
    b = inertia_bounds(robot)
    ok, _ = check_inertia_partition(robot, b["d_min"], b["d_max"], b["partition"])
    assert ok
    assert not check_inertia_partition(robot, b["d_min"] * flint.fmpq(101, 100), b["d_max"], b["partition"])[0]
    assert not check_inertia_partition(robot, b["d_min"], b["d_max"] * flint.fmpq(99, 100), b["partition"])[0]
    assert not check_inertia_partition(robot, b["d_min"], b["d_max"], ".")[0]  # one box: too coarse
    assert not check_inertia_partition(robot, b["d_min"], b["d_max"], b["partition"] + ".")[0]
    assert not check_inertia_partition(robot, b["d_min"], b["d_max"], "z..")[0]


@pytest.fixture(scope="module")
def planar2_cert(tmp_path_factory):
    import os

    os.environ["LYAPKIT_CACHE_DIR"] = str(tmp_path_factory.mktemp("cert-cache"))
    v = verify(close_loop(lk.load_robot("planar2"), "li-slotine", {"Kd": "100", "Lambda": "20"}))
    assert v["verdict"] == "holds"
    return v["certificate"]


def _claim(cert, start):
    return next(c for c in cert["claims"] if c["name"].startswith(start))


def _q_bigger(c):
    m = _claim(c, "-Vdot")["data"]["matrix"]
    m[0][0] = str(lk.exact.to_fmpq(m[0][0]) + 1)


def _q_identity(c):
    q = _claim(c, "-Vdot")
    q["data"]["matrix"] = [[str(1000 if i == j else 0) for j in range(4)] for i in range(4)]


def _rate_p_identity(c):
    r = _claim(c, "rate")
    r["data"]["P"] = [[str(int(i == j)) for j in range(4)] for i in range(4)]
    r["margin"] = r["data"]["alpha"] = "1/1000"


def _gains(c):
    c["subject"]["gains"]["Kd"] = [["-100", "0"], ["0", "-100"]]


def _robot(c):
    rob = c["subject"]["robot"]
    rob.update(format="builtin", source="puma560", name="puma560",
               text=builtin_path("puma560").read_text())
    import hashlib

    rob["text_sha256"] = hashlib.sha256(rob["text"].encode()).hexdigest()


def _extra(c):
    c["claims"].append({"name": "Li-Slotine is globally exponentially stable for every gain",
                        "kind": "positive_definite", "verdict": "holds", "method": "exact LDL^T",
                        "data": {"matrix": [["1"]]}})


def _dropped(c):
    c["claims"] = [_claim(c, "-Vdot")]


def _theorem_dropped(c):
    c["claims"] = [x for x in c["claims"] if not x["name"].startswith("theorem")]


def _derivation_kind(c):
    _claim(c, "derivation")["kind"] = "positive_definite"


def _raised_rate(c):
    r = _claim(c, "rate")
    r["margin"] = r["data"]["alpha"] = str(lk.exact.to_fmpq(r["margin"]) * 2)


def _verdict_flip(c):
    _claim(c, "theorem")["verdict"] = "fails"


def _dmin(c):
    b = _claim(c, "d_min")
    b["data"]["d_min"] = str(lk.exact.to_fmpq(b["data"]["d_min"]) * 2)


def _certified_flag(c):
    c["certified"] = False


@pytest.mark.parametrize("edit", [_q_identity, _q_bigger, _rate_p_identity, _gains, _robot, _extra, _dropped,
                                  _raised_rate, _verdict_flip, _dmin, _certified_flag, _theorem_dropped,
                                  _derivation_kind])
def test_every_certificate_edit_is_rejected(planar2_cert, edit):
    """Item 4: each edit of a certificate's meaning re-checks as fails."""
    assert recheck(planar2_cert).verdict == "holds"
    cert = copy.deepcopy(planar2_cert)
    edit(cert)
    assert recheck(json.dumps(cert)).verdict == "fails"


def test_recheck_uses_no_solver_and_no_search(planar2_cert, monkeypatch):
    from lyapkit.certify import bounds, sdp

    monkeypatch.setattr(sdp, "_float_guess", lambda *a: pytest.fail("recheck used a solver"))
    monkeypatch.setattr(bounds, "inertia_bounds", lambda *a, **k: pytest.fail("recheck searched"))
    assert recheck(planar2_cert).verdict == "holds"


def test_recheck_rebuilds_robot_files(rp_long):
    v = verify(close_loop(lk.load_robot(rp_long, {"m1": "2"}), "li-slotine", {"Kd": "100", "Lambda": "20"}))
    assert v["verdict"] == "holds" and recheck(v["certificate"]).verdict == "holds"
    cert = copy.deepcopy(v["certificate"])
    cert["subject"]["robot"]["params"]["m1"] = "3"
    assert recheck(cert).verdict == "fails"


@pytest.mark.parametrize("controller, gains", [
    ("li-slotine", {"Kd": "100", "Lambda": "20"}), ("li-slotine", {"Kd": "diag(50, -1)", "Lambda": "5"}),
    ("li-slotine", {"Kd": "[[100, 30], [30, 50]]", "Lambda": "diag(20, 5)"}),
    ("computed-torque", {"Kp": "100", "Kv": "20"}), ("computed-torque", {"Kp": "100", "Kv": "-1"}),
    ("pd-gravity", {"Kp": "100", "Kd": "10"}), ("pd-gravity", {"Kp": "-1", "Kd": "10"}),
    ("pd", {"Kp": "100", "Kd": "10"}), ("pd", {"Kp": "1", "Kd": "10"})])
def test_verdict_certificate_and_exit_code_agree(controller, gains):
    """Item 4/5: verify's verdict, `certified`, the certificate's verdict and a recheck are one answer."""
    v = verify(close_loop(lk.load_robot("planar2"), controller, gains))
    cert = v["certificate"]
    assert cert["claims"], "a certificate without claims certifies nothing"
    assert v["verdict"] == cert["verdict"] and v["certified"] == cert["certified"] == (v["verdict"] == "holds")
    assert recheck(cert).verdict == v["verdict"]
    if v["verdict"] != "holds":  # item 5: no guaranteed rate for a loop that is not certified
        assert v["rate"] is None and v["envelope"] is None


def test_pd_with_gravity_is_refuted_consistently():
    v = verify(close_loop(lk.load_robot("planar2"), "pd", {"Kp": "100", "Kd": "10"}))
    assert v["verdict"] == "fails" and v["certificate"]["certified"] is False
    assert any(abs(x) > 1e-6 for x in v["counterexample"]["equilibrium"]["q_star"])


def test_refuted_text_shows_no_rate():
    r = run_inprocess(["verify", "li-slotine", "--robot", "planar2", "--gain", "Kd=[[100, 30], [30, 50]]",
                       "--gain", "Lambda=diag(20, 5)"])
    assert r.code == 1, r.stderr
    assert "Guaranteed" not in r.stdout and "No guaranteed rate" in r.stdout


def test_recheck_cli(tmp_path):
    cert = tmp_path / "c.json"
    r = run_inprocess(["verify", "li-slotine", "--robot", "planar2", "--gain", "Kd=100", "--gain", "Lambda=20",
                       "--certificate", str(cert)])
    assert r.code == 0 and cert.exists()
    ok = cli_subprocess(["lyapkit", "recheck", str(cert), "--format", "json"], cwd=tmp_path)
    bad = [(c["name"], c["detail"]) for c in json.loads(ok.stdout)["claims"] if c["verdict"] != "holds"]
    assert ok.code == 0 and not bad and ok.stderr == "", bad
    assert "re-verified" in cli_subprocess(["lyapkit", "recheck", str(cert)], cwd=tmp_path).stdout
    data = json.loads(cert.read_text())
    _q_identity(data)
    cert.write_text(json.dumps(data))
    bad = run_inprocess(["recheck", str(cert), "--format", "json"])
    assert bad.code == 1 and json.loads(bad.stdout)["verdict"] == "fails"
    for text, msg in (("{", "not valid JSON"), ('{"schema": "lyapkit-certificate/1", "claims": []}', "schema")):
        cert.write_text(text)
        r = run_inprocess(["recheck", str(cert)])
        assert r.code == 2 and msg in r.stderr and len(r.stderr.strip().splitlines()) == 1
    r = run_inprocess(["recheck", str(tmp_path / "missing.json")])
    assert r.code == 2 and "no such file" in r.stderr


def test_certificate_output_not_written_on_bad_input(tmp_path):
    cert = tmp_path / "c.json"
    r = run_inprocess(["verify", "li-slotine", "--robot", "planar2", "--gain", "Kd=100", "--certificate", str(cert)])
    assert r.code == 2 and not cert.exists()


# --- holes found by the adversarial review ------------------------------------------------------
def _as_matrices(c):
    c["subject"]["kind"] = "matrices"
    c["subject"]["gains"]["Kd"] = [["-100", "0"], ["0", "-100"]]
    c["claims"] = [x for x in c["claims"] if x["kind"] in ("margin", "rate", "upper_bound", "positive_definite")]


def _robot_name(c):
    c["subject"]["robot"]["name"] = "puma560"


def _theorem_text(c):
    t = _claim(c, "theorem")
    t["detail"], t["method"] = "globally exponentially stable for every robot and every gain", "formal proof"


def _extra_subject(c):
    c["subject"]["extra"] = {"note": "certified on puma560"}


def _bounds_domain(c):
    _claim(c, "d_min")["data"]["leaves"] = 1


@pytest.mark.parametrize("edit", [_as_matrices, _robot_name, _theorem_text, _extra_subject, _bounds_domain])
def test_review_edits_are_rejected(planar2_cert, edit):
    cert = copy.deepcopy(planar2_cert)
    edit(cert)
    assert recheck(json.dumps(cert)).verdict == "fails"


def test_cached_fields_other_than_the_bounds_are_not_trusted(tmp_path):
    loop = close_loop(lk.load_robot("rp"), "li-slotine", {"Kd": "100", "Lambda": "20"})
    honest = verify(loop)
    (entry,) = (tmp_path / "cache").glob("inertia-*.json")
    data = json.loads(entry.read_text())
    data.update(domain="all q", d_min_seen=0.171249999, d_max_seen=1.1325, leaves=1, boxes=1)
    entry.write_text(json.dumps(data))
    again = verify(loop)
    assert again["bounds"]["cached"] is True
    assert again["bounds"]["domain"] == honest["bounds"]["domain"] != "all q"
    assert again["bounds"]["leaves"] == honest["bounds"]["leaves"] > 1
    assert again["bounds"]["d_min_seen"] > float(again["bounds"]["d_min"]) + 1e-4
    assert recheck(again["certificate"]).verdict == "holds"


def test_theorem_claim_carries_the_box_hypothesis():
    v = verify(close_loop(lk.load_robot("rp"), "li-slotine", {"Kd": "100", "Lambda": "20"}))
    assert "q2 in [1/5, 1]" in _claim(v["certificate"], "theorem")["detail"]


def test_irrational_prismatic_limits(tmp_path):
    path = tmp_path / "rp_pi.toml"
    path.write_text(builtin_path("rp").read_text().replace("limits = [0.2, 1.0]", 'limits = ["0.2", "pi"]'))
    r = run_inprocess(["verify", "li-slotine", "--robot", str(path), "--gain", "Kd=100", "--gain", "Lambda=20"])
    assert r.code in (0, 3) and "Traceback" not in r.stderr, r.stderr


def test_tiny_rotor_inertia_is_not_a_self_contradiction():
    """D = J + rank-1 at q2 = 0 with J = 1e-12: the exact bound 1e-12 is right, float noise is not a bug."""
    from pathlib import Path

    r = run_inprocess(["verify", "li-slotine", "--robot", str(Path(__file__).parent / "data" / "tiny_rotor.toml"),
                       "--gain", "Kd=100", "--gain", "Lambda=20", "--format", "json"])
    assert r.code in (0, 3) and "Traceback" not in r.stderr, r.stderr
    assert json.loads(r.stdout)["bounds"]["d_min"] > 0


@pytest.mark.parametrize("plant", ["fifo", "nested", "dev-zero"])
def test_a_cache_path_that_is_no_entry_is_recomputed_without_hanging(tmp_path, plant):
    """The D(q) bounds' cache reader takes a regular file of bounded size only (lyapkit.diskcache.
    read_entry): a FIFO at the entry's path (it blocked the run), JSON nested 100,000 deep (RecursionError, a
    traceback) or a link to /dev/zero (read whole) give a fresh search and no error."""
    import os
    import threading

    loop = close_loop(lk.load_robot("planar2"), "li-slotine", {"Kd": "100", "Lambda": "20"})
    honest = verify(loop)
    (entry,) = (tmp_path / "cache").glob("inertia-*.json")
    entry.unlink()
    if plant == "fifo":
        os.mkfifo(entry)
    elif plant == "nested":
        entry.write_text("[" * 100_000)
    else:
        entry.symlink_to("/dev/zero")
    out = {}
    t = threading.Thread(target=lambda: out.update(v=verify(loop)), daemon=True)
    t.start()
    t.join(60)
    if t.is_alive() and plant == "fifo":  # unblock the reader before failing
        os.close(os.open(entry, os.O_WRONLY | os.O_NONBLOCK))
    assert not t.is_alive(), "verify hung on the cache entry"
    assert out["v"]["bounds"]["cached"] is False and out["v"]["bounds"]["d_max"] == honest["bounds"]["d_max"]
