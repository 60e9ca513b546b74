"""PD control without gravity compensation on a robot without gravity (issue 9, item 6).

Slotine & Li's two-link arm moves in a horizontal plane (J.-J. E. Slotine, W. Li,
Applied Nonlinear Control, Prentice Hall 1991, section 9.1, Example 9.1; the
parameter values of the book's simulations of that arm: m1 = 1, l1 = 1,
me = 2, delta_e = 30 deg, I1 = 0.12, lc1 = 0.5, Ie = 0.25, lce = 0.6). It is
shipped as ``tests/data/slotine_li_arm.toml`` with planar2's gravity vector
[0, -g, 0] and the default g = 0. With g(q) = 0, PD is PD + gravity
compensation: V = 1/2 qdot^T D qdot + 1/2 e^T K_p e, Vdot = -qdot^T K_d qdot
and LaSalle's invariant set is {e = 0, qdot = 0}, so ``derive`` and ``verify``
must certify it (exit 0). The bug: the equilibrium claim used g's value (k_g = 0)
while the invariant-set claim kept g as a symbol and refuted the loop with
q_star = q_d = [0, 0] as its "counterexample". On planar2 (g = 9.81) the loop
must stay refuted, with a real shifted equilibrium K_p (q* - q_d) + g(q*) = 0.
"""

from __future__ import annotations

import json
import math
import re
import sys
from fractions import Fraction
from pathlib import Path

import numpy as np
import pytest
import sympy as sp
from click.testing import CliRunner

import lyapkit as lk
from lyapkit.certify.verify import verify
from lyapkit.cli import main
from lyapkit.control import close_loop
from lyapkit.lyapunov import analyze
from lyapkit.lyapunov.analysis import equilibrium_counterexample, gravity_vanishes, pd_equilibrium
from lyapkit.verdict import format_counterexample

from conftest import cli_subprocess

ARM = Path(__file__).parent / "data" / "slotine_li_arm.toml"
PLANAR2 = Path(lk.__file__).parent / "models" / "robots" / "planar2.toml"
GAINS = {"Kp": "2000", "Kd": "100"}
GAIN_OPTS = ["--gain", "Kp=2000", "--gain", "Kd=100"]


@pytest.fixture(autouse=True)
def _cache(tmp_path, monkeypatch):
    monkeypatch.setenv("LYAPKIT_CACHE_DIR", str(tmp_path / "cache"))


@pytest.fixture(scope="module")
def arm():
    return lk.load_robot(str(ARM))


@pytest.fixture(scope="module")
def planar2():
    return lk.load_robot("planar2")


@pytest.fixture()
def flat_planar2(tmp_path):
    """planar2.toml with the default g = 0 (a file, not --param)."""
    text = PLANAR2.read_text()
    assert "g = 9.81" in text
    path = tmp_path / "planar2_flat.toml"
    path.write_text(text.replace("g = 9.81", "g = 0"))
    return path


def invoke(args):
    res = CliRunner().invoke(main, args)
    assert res.exception is None or isinstance(res.exception, SystemExit), res.exception
    return res


# -- the fixture is the book's arm ------------------------------------------------------
def test_arm_file_is_the_textbook_arm(arm):
    """D(q) equals the book's H(q) (a1..a4 written from the textbook, not from lyapkit); g(q) = 0."""
    p = {str(k): v for k, v in arm.params.items()}
    m1, l1, lc1, I1, me, lce, Ie = (p[k] for k in ("m1", "l1", "lc1", "I1", "me", "lce", "Ie"))
    cde, sde = p["cde"], p["sde"]
    assert cde**2 + sde**2 == 1 and abs(2 * math.atan2(sde, 1 + cde) - math.radians(30)) < 1e-3
    a1 = I1 + m1 * lc1**2 + Ie + me * lce**2 + me * l1**2
    a2 = Ie + me * lce**2
    a3, a4 = me * l1 * lce * cde, me * l1 * lce * sde
    q2 = arm.q[1]
    H = sp.Matrix([[a1 + 2 * a3 * sp.cos(q2) + 2 * a4 * sp.sin(q2), a2 + a3 * sp.cos(q2) + a4 * sp.sin(q2)],
                   [a2 + a3 * sp.cos(q2) + a4 * sp.sin(q2), a2]])
    assert (arm.D.subs(arm.params) - H).applyfunc(sp.expand) == sp.zeros(2)
    # the book's parameter vector of this arm: a = (3.34, 0.97, 1.04, 0.6)
    assert (a1, a2) == (sp.Rational(334, 100), sp.Rational(97, 100))
    assert abs(float(a3) - 0.6 * math.sqrt(3)) < 1e-3 and abs(float(a4) - 0.6) < 1e-3
    assert gravity_vanishes(arm) and arm.param_symbols  # g = 0 by value, g still a symbol of the model
    assert not gravity_vanishes(lk.load_robot(str(ARM), params={"g": "981/100"}))


# -- derive -------------------------------------------------------------------------------
def test_derive_pd_on_g0_file_is_certified_by_lasalle(arm):
    a = analyze(close_loop(arm, "pd"))
    assert a.verdict == "holds", [(c.name, c.verdict, c.detail) for c in a.conditions] + [a.theorem]
    assert a.theorem["name"] == "LaSalle's invariance principle"
    assert a.theorem["invariant_verdict"] == "holds" and "{e = 0, qdot = 0}" in a.theorem["invariant_set"]
    assert any(c.name.startswith("K_p (V positive definite; g = 0") and c.holds for c in a.conditions)


def test_cli_derive_pd_on_g0_file_exits_0():
    res = invoke(["derive", "pd", "--robot", str(ARM), "--format", "json"])
    assert res.exit_code == 0, res.output[-2000:]
    d = json.loads(res.output)
    assert d["verdict"] == "holds" and d["theorem"]["name"] == "LaSalle's invariance principle"


def test_derive_pd_on_planar2_is_refuted_with_a_real_counterexample(planar2):
    a = analyze(close_loop(planar2, "pd"))
    assert a.verdict == "fails" and a.theorem["invariant_verdict"] == "fails"
    cx = a.theorem["invariant_counterexample"]
    # the residual is g(q_d) at the reported q_d (an independent float evaluation)
    q_d = np.array([cx["point"]["q_d1"], cx["point"]["q_d2"]], dtype=float)
    g = np.asarray(planar2.evaluate(q_d)["g"], dtype=float).ravel()
    assert np.allclose([float(Fraction(v)) for v in cx["value"]], g, atol=1e-5)
    assert np.max(np.abs(g)) > 1e-3  # q_d is not an equilibrium: a real counterexample
    text = format_counterexample(cx)
    assert "q_d1 = " in text and "{" not in text


# -- verify -------------------------------------------------------------------------------
def test_verify_pd_on_g0_file_is_certified(arm):
    v = verify(close_loop(arm, "pd", GAINS))
    assert v["verdict"] == "holds" and v["certified"], v["claims"]
    assert v["theorem"]["name"] == "LaSalle's invariance principle"
    assert all(c["verdict"] == "holds" for c in v["claims"])
    assert v["bounds"]["k_g"] == 0


def test_verify_pd_on_g0_file_has_no_counterexample(arm):
    v = verify(close_loop(arm, "pd", GAINS))
    assert v["counterexample"] is None


def test_the_equilibrium_at_the_target_is_not_a_counterexample(arm, planar2):
    flat = close_loop(arm, "pd", GAINS)
    assert pd_equilibrium(flat) == {"q_d": [0.0, 0.0], "q_star": [0.0, 0.0], "at_target": True}
    assert equilibrium_counterexample(flat) is None
    cx = equilibrium_counterexample(close_loop(planar2, "pd", GAINS))
    q_star = np.array(cx["equilibrium"]["q_star"])
    g = np.asarray(planar2.evaluate(q_star)["g"], dtype=float).ravel()
    assert np.max(np.abs(q_star)) > 1e-4
    assert np.allclose(2000 * q_star + g, 0, atol=1e-6)  # K_p (q* - q_d) + g(q*) = 0 with q_d = 0


def test_verify_pd_on_planar2_is_refuted_with_a_shifted_equilibrium(planar2):
    v = verify(close_loop(planar2, "pd", GAINS))
    assert v["verdict"] == "fails" and not v["certified"]
    claims = {c["name"].split(" (")[0]: c["verdict"] for c in v["claims"]}
    assert claims["K_p - k_g I > 0"] == "holds"  # a unique equilibrium ...
    assert claims["invariant set in {Vdot = 0} is {e = 0, qdot = 0}"] == "fails"  # ... that is not q_d
    q_star = np.array(v["counterexample"]["equilibrium"]["q_star"])
    assert np.max(np.abs(q_star - np.array(v["counterexample"]["equilibrium"]["q_d"]))) > 1e-4
    g = np.asarray(planar2.evaluate(q_star)["g"], dtype=float).ravel()
    assert np.allclose(2000 * q_star + g, 0, atol=1e-6)


def test_cli_verify_pd_exit_codes(tmp_path):
    ok = invoke(["verify", "pd", "--robot", str(ARM), *GAIN_OPTS, "--format", "json"])
    assert ok.exit_code == 0, ok.output[-2000:]
    assert json.loads(ok.output)["theorem"]["name"] == "LaSalle's invariance principle"
    vertical = invoke(["verify", "pd", "--robot", str(ARM), "--param", "g=9.81", *GAIN_OPTS])
    assert vertical.exit_code == 1 and "refuted" in vertical.output
    bad = invoke(["verify", "pd", "--robot", "planar2", *GAIN_OPTS])
    assert bad.exit_code == 1 and "refuted" in bad.output


def test_subprocess_derive_and_verify_pd_on_g0_file(tmp_path):
    cli = [sys.executable, "-m", "lyapkit.cli"]
    for args in (["derive", "pd", "--robot", str(ARM)], ["verify", "pd", "--robot", str(ARM), *GAIN_OPTS]):
        run = cli_subprocess([*cli, *args], tmp_path, timeout=180)
        assert run.code == 0, (args, run.stderr, run.stdout[-2000:])
        assert run.stderr == "" and "Traceback" not in run.stdout
        assert re.search(r"LaSalle", run.stdout)


# -- --param g=0 and a g = 0 file agree ----------------------------------------------------
def _summary(v):
    return (v["verdict"], v["theorem"]["name"], [(c["name"], c["verdict"]) for c in v["claims"]])


def test_param_g0_and_g0_file_agree(flat_planar2):
    by_param = verify(close_loop(lk.load_robot("planar2", params={"g": 0}), "pd", GAINS))
    by_file = verify(close_loop(lk.load_robot(str(flat_planar2)), "pd", GAINS))
    assert _summary(by_param) == _summary(by_file)
    assert by_file["verdict"] == "holds"
    d_param = analyze(close_loop(lk.load_robot("planar2", params={"g": 0}), "pd"))
    d_file = analyze(close_loop(lk.load_robot(str(flat_planar2)), "pd"))
    assert (d_param.verdict, d_param.theorem["invariant_verdict"]) == (d_file.verdict,
                                                                       d_file.theorem["invariant_verdict"]) \
        == ("holds", "holds")
    cli_param = invoke(["derive", "pd", "--robot", "planar2", "--param", "g=0", "--format", "json"])
    cli_file = invoke(["derive", "pd", "--robot", str(flat_planar2), "--format", "json"])
    assert cli_param.exit_code == cli_file.exit_code == 0
    assert json.loads(cli_param.output)["verdict"] == json.loads(cli_file.output)["verdict"] == "holds"


def test_pd_gravity_is_unchanged_by_the_values(arm, planar2):
    """Gravity compensation cancels g whatever its value: holds on both robots."""
    for robot in (arm, planar2):
        assert analyze(close_loop(robot, "pd-gravity")).theorem["invariant_verdict"] == "holds"


def test_pd_on_an_arm_whose_gravity_has_zero_rows_is_refuted_not_inconclusive():
    """The PUMA's g has zero first and last rows (joints 1 and 6 do not lift anything). Their polynomials are
    zero, whose degrees are -1, and the invariant-set check read that as "G depends on the raw joint angles":
    inconclusive. G does not vanish at every q_d, so the claim e -> 0 is refuted at a q_d where it does not."""
    a = analyze(close_loop(lk.load_robot("puma560"), "pd", {"Kp": "100", "Kd": "20"}))
    assert a.theorem["invariant_verdict"] == "fails", a.theorem["invariant_set"]
    cx = a.theorem["invariant_counterexample"]
    assert any(v != "0" for v in cx["value"]) and set(cx["point"]) >= {f"q_d{i}" for i in range(1, 7)}
    v = verify(close_loop(lk.load_robot("puma560"), "pd", {"Kp": "100", "Kd": "20"}))
    assert v.verdict == "fails" and v.counterexample is not None


def test_the_default_set_point_and_its_equilibrium_respect_the_joint_limits():
    """rp's prismatic joint has limits [1/5, 1]: the default q_d is their middle (0.6), not 0, and q* (0.6981) is
    inside them. The Stewart platform's z has [9/20, 11/20]: q_d = 1/2, and its equilibrium under K_p = 100 is
    below the box, which the counterexample says instead of 'the loop settles here'."""
    cx = equilibrium_counterexample(close_loop(lk.load_robot("rp"), "pd", {"Kp": "100", "Kd": "20"}))
    assert cx["equilibrium"]["q_d"] == [0.0, 0.6] and 0.2 <= cx["equilibrium"]["q_star"][1] <= 1
    assert "settles here" in cx["meaning"]
    cx = equilibrium_counterexample(close_loop(lk.load_robot("stewart"), "pd", {"Kp": "100", "Kd": "20"}))
    assert cx["equilibrium"]["q_d"][2] == 0.5 and cx["equilibrium"]["q_star"][2] < 0.45
    assert "outside the limits of joint(s) 3" in cx["meaning"] and "settles" not in cx["meaning"]
