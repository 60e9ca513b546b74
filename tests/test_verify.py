"""lyapkit verify: certificates for numeric gains, and the certified rate against simulation."""

from __future__ import annotations

import json

import numpy as np
import pytest
import sympy as sp
from click.testing import CliRunner

import lyapkit as lk
from lyapkit.certify import recheck
from lyapkit.certify.verify import verify
from lyapkit.cli import main
from lyapkit.control import close_loop


@pytest.fixture(autouse=True)
def _cache(tmp_path, monkeypatch):
    monkeypatch.setenv("LYAPKIT_CACHE_DIR", str(tmp_path / "cache"))


@pytest.fixture(scope="module")
def planar2():
    return lk.load_robot("planar2")


def test_li_slotine_planar2_is_certified_with_a_rate(planar2):
    v = verify(close_loop(planar2, "li-slotine", {"Kd": "100", "Lambda": "20"}))
    assert v["certified"] and v["verdict"] == "holds"
    assert v["rate"] > 0 and v["envelope"] >= 1
    assert 0 < v["bounds"]["d_min"] <= v["bounds"]["d_min_seen"]
    rc = recheck(json.dumps(v["certificate"]))
    assert rc.verdict == "holds"
    # altering the stored Q in the certificate makes the recheck fail
    cert = v["certificate"]
    claim = next(c for c in cert["claims"] if c["kind"] == "margin")
    claim["data"]["matrix"][0][0] = "-1"
    assert recheck(json.dumps(cert)).verdict == "fails"


def test_bounds_are_cached(planar2):
    first = verify(close_loop(planar2, "li-slotine", {"Kd": "100", "Lambda": "20"}))
    second = verify(close_loop(planar2, "li-slotine", {"Kd": "50", "Lambda": "5"}))
    assert first["bounds"]["cached"] is False and second["bounds"]["cached"] is True
    assert first["bounds"]["d_min"] == second["bounds"]["d_min"]


@pytest.mark.parametrize("gains", [{"Kd": "diag(50, -1)", "Lambda": "5"},
                                   {"Kd": "[[20, 1], [1, 10]]", "Lambda": "[[5, 2], [2, 3]]"}])
def test_bad_gains_are_refuted(planar2, gains):
    v = verify(close_loop(planar2, "li-slotine", gains))
    assert v["verdict"] == "fails" and not v["certified"]
    assert v["counterexample"] is not None


def test_other_controllers(planar2):
    ct = verify(close_loop(planar2, "computed-torque", {"Kp": "100", "Kv": "20"}))
    assert ct["verdict"] == "holds" and ct["rate"] > 0
    pdg = verify(close_loop(planar2, "pd-gravity", {"Kp": "100", "Kd": "20"}))
    assert pdg["verdict"] == "holds" and pdg["rate"] is None
    assert pdg["theorem"]["name"] == "LaSalle's invariance principle"
    assert verify(close_loop(planar2, "pd-gravity", {"Kp": "100", "Kd": "0"}))["verdict"] == "fails"
    weak = verify(close_loop(planar2, "pd", {"Kp": "5", "Kd": "20"}))
    assert weak["verdict"] == "fails"
    assert any(c["name"].startswith("K_p - k_g I") and c["verdict"] == "fails" for c in weak["claims"])
    strong = verify(close_loop(planar2, "pd", {"Kp": "100", "Kd": "20"}))
    assert any(c["name"].startswith("K_p - k_g I") and c["verdict"] == "holds" for c in strong["claims"])
    q_star = np.array(strong["counterexample"]["equilibrium"]["q_star"])
    g = planar2.evaluate(q_star)["g"]
    assert np.allclose(100 * q_star + g, 0, atol=1e-7)  # K_p (q* - q_d) + g(q*) = 0 with q_d = 0


def test_symbolic_gains_are_refused(planar2):
    with pytest.raises(lk.InputError, match="verify needs numeric gains"):
        verify(close_loop(planar2, "li-slotine", {"Kd": "100"}))


def _simulate(planar2, Kd, lam, z0, t_end=2.0):
    from scipy.integrate import solve_ivp

    p = planar2.params
    D = sp.lambdify([*planar2.q], planar2.D.subs(p), "numpy")
    C = sp.lambdify([*planar2.q, *planar2.qd], planar2.C.subs(p), "numpy")
    g = sp.lambdify([*planar2.q], planar2.g.subs(p), "numpy")
    amp, w = np.array([0.5, -0.3]), np.array([1.0, 2.0])

    def des(t):
        return amp * np.sin(w * t), amp * w * np.cos(w * t), -amp * w**2 * np.sin(w * t)

    def rhs(t, x):
        qv, qdv = x[:2], x[2:]
        qdes, qddes, qdddes = des(t)
        e, ed = qv - qdes, qdv - qddes
        r = ed + lam * e
        Dm, Cm, gv = np.array(D(*qv), float), np.array(C(*qv, *qdv), float), np.array(g(*qv), float).ravel()
        u = Dm @ (qdddes - lam * ed) + Cm @ (qddes - lam * e) - Kd * r + gv
        qdd = np.linalg.solve(Dm, u - Cm @ qdv - gv)
        return np.concatenate([qdv, qdd])

    x0 = np.concatenate([z0[:2], z0[2:] + des(0.0)[1]])
    sol = solve_ivp(rhs, (0, t_end), x0, method="DOP853", rtol=1e-10, atol=1e-12, dense_output=True)
    ts = np.linspace(0, t_end, 400)
    zs = []
    for t in ts:
        x = sol.sol(t)
        qdes, qddes, _ = des(t)
        zs.append(np.concatenate([x[:2] - qdes, x[2:] - qddes]))
    return ts, np.array(zs)


def test_certified_rate_is_never_violated_by_simulation(planar2):
    v = verify(close_loop(planar2, "li-slotine", {"Kd": "100", "Lambda": "20"}))
    alpha, K = v["rate"], v["envelope"]
    rng = np.random.default_rng(2)
    for _ in range(3):
        z0 = rng.uniform(-0.5, 0.5, 4)
        ts, zs = _simulate(planar2, 100.0, 20.0, z0, t_end=1.0)
        norms = np.linalg.norm(zs, axis=1)
        bound = K * np.exp(-alpha * ts / 2) * np.linalg.norm(z0)
        assert np.all(norms <= bound * (1 + 1e-6) + 1e-9)


def test_cli_verify_exit_codes(tmp_path):
    runner = CliRunner()
    ok = runner.invoke(main, ["verify", "li-slotine", "--robot", "planar2", "--gain", "Kd=100", "--gain",
                              "Lambda=20", "--format", "json"])
    assert ok.exit_code == 0, ok.output
    data = json.loads(ok.output)
    for key in ("certified", "verdict", "theorem", "claims", "rate", "bounds", "assumptions", "counterexample",
                "certificate"):
        assert key in data
    bad = runner.invoke(main, ["verify", "li-slotine", "--robot", "planar2", "--gain", "Kd=diag(50, -1)",
                               "--gain", "Lambda=5"])
    assert bad.exit_code == 1 and "refuted" in bad.output
    gains = tmp_path / "gains.toml"
    gains.write_text('Kd = 100\nLambda = "diag(20, 10)"\n')
    via_file = runner.invoke(main, ["verify", "li-slotine", "--robot", "planar2", "--gains", str(gains)])
    assert via_file.exit_code == 0, via_file.output
    missing = runner.invoke(main, ["verify", "li-slotine", "--robot", "planar2", "--gain", "Kd=100"])
    assert missing.exit_code == 2


def test_cli_verify_bad_input(tmp_path):
    runner = CliRunner()
    base = ["verify", "li-slotine", "--robot", "planar2"]
    cases = [
        (["--gains", str(tmp_path / "missing.toml")], "no such file"),
        (["--gain", "Kd=100", "--gain", "Lambda=abc"], "unknown name 'abc'"),
        (["--gain", "Kd=100", "--gain", "Lambda=20", "--gain", "Kd=3"], "given twice"),
        (["--gain", "Kd=eye(3)", "--gain", "Lambda=20"], "expected 2x2"),
        (["--gain", "Kd=100", "--gain", "Lambda=20", "--param", "m1=1", "--param", "m1=2"], "--param m1: given twice"),
    ]
    bad = tmp_path / "bad.toml"
    bad.write_text("Kd = [1, 2\n")
    cases.append((["--gains", str(bad)], "cannot read gains"))
    for extra, message in cases:
        res = runner.invoke(main, base + extra)
        assert res.exit_code == 2, (extra, res.output)
        assert message in res.output, (extra, res.output)


def test_pd_gravity_claims_include_the_invariant_set(planar2):
    v = verify(close_loop(planar2, "pd-gravity", {"Kp": "100", "Kd": "20"}))
    inv = [c for c in v["claims"] if c["name"].startswith("invariant set")]
    assert inv and inv[0]["verdict"] == "holds"
