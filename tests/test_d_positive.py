"""verify proves D(q) > 0 for every joint-space loop, or refutes it: never an assumption behind a certificate.

Before this, pd, pd-gravity, computed-torque (and every controller but li-slotine) listed "D(q) > 0 for all q
(checked at samples by lyapkit dynamics)" as an assumption and printed "certified" on a robot whose D is
singular everywhere (planar2 with a massless, inertia-less second link: D = diag(1/3, 0)).
"""

from __future__ import annotations

import json

import pytest

import lyapkit as lk
from lyapkit.certify import recheck
from lyapkit.certify.verify import verify
from lyapkit.control import close_loop
from lyapkit.lyapunov.analysis import D_POSITIVE, V_UNBOUNDED

from conftest import run_inprocess

GAINS = {"pd": {"Kp": "100", "Kd": "20"}, "pd-gravity": {"Kp": "100", "Kd": "20"},
         "computed-torque": {"Kp": "100", "Kv": "20"}, "pd-plus": {"Kp": "100", "Kd": "20"},
         "li-slotine": {"Kd": "50", "Lambda": "5"}}


@pytest.fixture(autouse=True)
def _cache(tmp_path, monkeypatch):
    monkeypatch.setenv("LYAPKIT_CACHE_DIR", str(tmp_path / "cache"))


def _massless():
    return lk.load_robot("planar2", {"m2": 0, "I2": 0}, symbolic=False)


def _claim(v):
    got = [c for c in v["certificate"]["claims"] if c["kind"] == "inertia_bounds"]
    assert len(got) == 1, [c["name"] for c in v["certificate"]["claims"]]
    return got[0]


@pytest.mark.parametrize("controller", sorted(GAINS))
def test_a_singular_inertia_refutes_every_controller(controller):
    v = verify(close_loop(_massless(), controller, GAINS[controller]))
    c = _claim(v)
    assert c["verdict"] == "fails" and "not positive definite" in c["detail"], c
    assert v["verdict"] == "fails" and not v["certified"] and v["rate"] is None
    assert c["data"]["counterexample"]["z"] == ["0", "1"] and len(c["data"]["counterexample"]["q"]) == 2
    if controller != "pd":  # pd's own refutation (its equilibrium q* is not q_d) is recorded first
        assert v["counterexample"] == c["data"]["counterexample"]
    assert recheck(v["certificate"]).verdict == "fails"


@pytest.mark.parametrize("controller", ["pd-gravity", "computed-torque", "li-slotine"])
def test_a_regular_inertia_is_certified_not_assumed(controller):
    v = verify(close_loop(lk.load_robot("planar2"), controller, GAINS[controller]))
    c = _claim(v)
    assert c["verdict"] == "holds" and float(json.loads(json.dumps(c["data"]["d_min"])).split("/")[0]) > 0
    assert v["verdict"] == "holds"
    assert D_POSITIVE not in v["assumptions"] and V_UNBOUNDED not in v["assumptions"]
    assert "D(q) is nonsingular (positive definite)" not in v["assumptions"]  # d_min > 0 certifies that too
    assert any("(certified above)" in a for a in v["assumptions"])
    assert recheck(v["certificate"]).verdict == "holds"


def test_an_edited_inertia_claim_is_refused():
    v = verify(close_loop(lk.load_robot("planar2"), "pd-gravity", GAINS["pd-gravity"]))
    cert = json.loads(json.dumps(v["certificate"]))
    c = next(c for c in cert["claims"] if c["kind"] == "inertia_bounds")
    c["data"]["d_min"] = "1/10"  # above the true minimum eigenvalue (about 0.0662)
    assert recheck(cert).verdict != "holds"


def test_the_cli_exits_1_with_the_configuration():
    r = run_inprocess(["verify", "pd-gravity", "--robot", "planar2", "--param", "m2=0", "--param", "I2=0",
                       "--gain", "Kp=100", "--gain", "Kd=20", "--format", "json"])
    assert r.code == 1, r.stderr
    out = json.loads(r.stdout)
    assert out["verdict"] == "fails" and out["counterexample"]["z"] == ["0", "1"]
    text = run_inprocess(["verify", "pd-gravity", "--robot", "planar2", "--param", "m2=0", "--param", "I2=0",
                          "--gain", "Kp=100", "--gain", "Kd=20"])
    assert text.code == 1 and "refuted" in text.stdout and "D(q) > 0 fails" in text.stdout


def test_the_domain_is_a_box_only_where_d_depends_on_a_prismatic_joint():
    """rp's D depends on its prismatic q2: the bounds, and so the conclusion, hold on the joint-limit box (a
    hypothesis); one-dof's D is constant: for all q, no hypothesis. pd's k_g box is never widened by D's domain."""
    rp = verify(close_loop(lk.load_robot("rp"), "pd-gravity", GAINS["pd-gravity"]))
    assert rp["verdict"] == "holds" and rp["domain"].startswith("q in the joint-limit box")
    assert any("stays in the joint-limit box" in h for h in rp["hypotheses"])
    one = verify(close_loop(lk.load_robot("one-dof"), "pd-gravity", GAINS["pd-gravity"]))
    assert one["verdict"] == "holds" and one["domain"] == "all q" and not one["hypotheses"]
    assert _claim(one)["data"]["domain"] == "all q" and recheck(one["certificate"]).verdict == "holds"
    pd = verify(close_loop(lk.load_robot("rp"), "pd", GAINS["pd"]))
    assert pd["bounds"]["k_g_domain"].startswith("q in the joint-limit box") and pd["domain"] == rp["domain"]


def test_a_cached_run_shows_the_extremes_the_first_run_showed():
    """The cached bounds' 'seen' values were the leaf centres' alone (planar2: d_min seen 0.124 against 0.0663
    on the first run); they are display only, but must not depend on the cache."""
    from lyapkit.certify.verify import cached_inertia_bounds

    r = lk.load_robot("planar2")
    first, again = cached_inertia_bounds(r), cached_inertia_bounds(r)
    assert not first["cached"] and again["cached"]
    assert abs(again["d_min_seen"] - first["d_min_seen"]) <= 0.01 * first["d_min_seen"]
    assert abs(again["d_max_seen"] - first["d_max_seen"]) <= 0.01 * first["d_max_seen"]


def test_the_lyapunov_equation_is_listed_as_checked_only_where_its_claim_holds():
    """computed-torque's P_L: its claim A^T P_L + P_L A = -Q_L is an exact identity; where it holds, the assumption
    says so; where the equation has no solution (K_v = 0), it stays an assumption of a loop that is refuted."""
    lyap = "P_L solves the Lyapunov equation A^T P_L + P_L A = -Q_L"
    v = verify(close_loop(lk.load_robot("planar2"), "computed-torque", GAINS["computed-torque"]))
    assert v["verdict"] == "holds" and f"{lyap} (checked exactly above)" in v["assumptions"], v["assumptions"]
    assert lyap not in v["assumptions"]
    bad = verify(close_loop(lk.load_robot("planar2"), "computed-torque", {"Kp": "100", "Kv": "0"}))
    assert bad["verdict"] == "fails" and lyap in bad["assumptions"], bad["assumptions"]
