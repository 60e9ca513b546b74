"""Stiffness control (issue 11): the 1-DOF and N-DOF arguments, the equilibria, the stiffness interval."""

from __future__ import annotations

import sympy as sp
import pytest

import lyapkit as lk
from lyapkit.certify.verify import recheck_loop, verify
from lyapkit.control import close_loop
from lyapkit.control.interaction import steady_state
from lyapkit.control.laws.stiffness_1dof import SYMBOLS, scalar_derivation
from lyapkit.derivation.algebraic import check_algebraic
from lyapkit.derivation.steps import Derivation, Step
from lyapkit.lyapunov import analyze

WALL = "wall:normal=0,1,offset=0.4,k=5e3..2e4"
GAINS = {"Kp": "diag(500, 500)", "Kv": "diag(50, 50)"}


@pytest.fixture(scope="module")
def planar2():
    return lk.load_robot("planar2")


# ---------------------------------------------------------------------------
# 1-DOF (notes 6.2.1 A)
# ---------------------------------------------------------------------------
def test_1dof_steady_state_formulas_hold_and_match_a_hand_solved_instance():
    d = scalar_derivation()
    assert all(s.verdict == "holds" for s in d.steps if s.kind != "given")
    kp, ke, xd, xe = (SYMBOLS[k] for k in ("k_p", "k_e", "x_d", "x_e"))
    x_ss = (kp * xd + ke * xe) / (kp + ke)
    f_ss = ke * (x_ss - xe)
    # hand-solved: k_p = 100, k_e = 1e4, x_d = 0.32, x_e = 0.3 -> x_ss = 3032/10100, f_ss = 200/101
    at = {kp: 100, ke: 10000, xd: sp.Rational(8, 25), xe: sp.Rational(3, 10)}
    assert x_ss.subs(at) == sp.Rational(3032, 10100)
    assert f_ss.subs(at) == sp.Rational(200, 101)
    assert sp.simplify(kp * (xd - xe) - f_ss - kp**2 * (xd - xe) / (kp + ke)) == 0


def test_1dof_wrong_steady_state_with_kp_minus_ke_is_refuted():
    kp, ke, xd, xe = (SYMBOLS[k] for k in ("k_p", "k_e", "x_d", "x_e"))
    xss = sp.Symbol("x_ss", real=True)
    wrong = Derivation("wrong", (
        Step((kp + ke) * xss - (kp * xd + ke * xe), "steady state", kind="given"),
        Step(sp.Integer(0), "x_ss = (k_p x_d + k_e x_e)/(k_p - k_e) (a sign slip)"),
    ))
    out = check_algebraic(wrong, [("symbolic", {xss: (kp * xd + ke * xe) / (kp - ke)})])
    assert out.steps[1].verdict == "fails" and out.steps[1].counterexample["value"] != "0"


def test_1dof_wrong_approximation_error_is_refuted():
    kp, ke, xd, xe = (SYMBOLS[k] for k in ("k_p", "k_e", "x_d", "x_e"))
    d = Derivation("approx", (
        Step(kp * ke * (xd - xe) / (kp + ke), "f_ss", kind="given"),
        Step(kp * (xd - xe), "approx with a wrong error", kind="approx", error=-kp * (xd - xe) / (kp + ke)),
    ))
    assert check_algebraic(d, [("symbolic", {})]).steps[1].verdict == "fails"


def test_1dof_verify_certifies_and_reports_the_exact_force():
    loop = close_loop(lk.load_robot("one-dof"), "stiffness-1dof", {"Kp": 100, "Kv": 20},
                      environment="spring:K=1e4,x=0.3", target="0.32")
    res = verify(loop)
    assert res.verdict == "holds"
    ss = steady_state(loop)[0]
    assert ss["F"][0] == sp.Rational(200, 101) and ss["xbar"][0] == sp.Rational(3032, 10100)


def test_1dof_routh_hurwitz_fails_for_negative_effective_stiffness():
    loop = close_loop(lk.load_robot("one-dof"), "stiffness-1dof", {"Kp": -20000, "Kv": 20},
                      environment="spring:K=1e4,x=0.3", target="0.32")
    res = verify(loop)
    assert res.verdict == "fails"


def test_1dof_refuses_a_two_joint_robot(planar2):
    with pytest.raises(lk.InputError, match="1-joint"):
        close_loop(planar2, "stiffness-1dof")


# ---------------------------------------------------------------------------
# N-DOF on planar2 with a wall
# ---------------------------------------------------------------------------
def test_derive_stiffness_holds_and_names_xbar(planar2):
    a = analyze(close_loop(planar2, "stiffness", environment=WALL))
    assert a.verdict == "holds"
    assert all(s.verdict == "holds" for s in a.steps if s.kind != "given")
    assert "x̄" in a.theorem["statement"] and "not x_d" in a.theorem["statement"]
    assert any("full row rank" in h for h in a.hypotheses)


def test_xbar_and_force_exact_on_planar2(planar2):
    loop = close_loop(planar2, "stiffness", GAINS, environment="wall:normal=0,1,offset=0.4,k=1e4", target="1.2,0.38")
    (ss,) = steady_state(loop)
    # by hand: along y, (500 + 1e4) y = 500 * 0.38 + 1e4 * 0.4 -> y = 4190/10500; F_y = 1e4 (y - 0.4)
    assert list(ss["xbar"]) == [sp.Rational(6, 5), sp.Rational(4190, 10500)]
    assert list(ss["F"]) == [0, 10000 * (sp.Rational(4190, 10500) - sp.Rational(2, 5))]


def test_verify_over_the_interval_certifies_and_rechecks(planar2):
    loop = close_loop(planar2, "stiffness", GAINS, environment=WALL, target="1.2,0.38")
    res = verify(loop)
    assert res.verdict == "holds"
    names = [c["name"] for c in res.claims]
    assert any("k_e = 5000" in n for n in names) and any("k_e = 20000" in n for n in names)
    assert recheck_loop(res.certificate).verdict == "holds"


def test_unreachable_target_gives_a_spurious_stable_equilibrium(planar2):
    loop = close_loop(planar2, "stiffness", GAINS, environment=WALL, target="2.5,0.3")
    res = verify(loop)
    assert res.verdict == "fails"
    cx = res.counterexample
    assert abs(cx["equilibrium"]["q"][1]) < 1e-6  # the stretched elbow (q2 = 0)


def test_interval_with_a_destabilising_stiffness_is_refuted(planar2):
    # K_p indefinite along y: K_p + K_e > 0 needs k_e > 100; the interval reaches down to 50
    loop = close_loop(planar2, "stiffness", {"Kp": "diag(500, -100)", "Kv": "diag(50, 50)"},
                      environment="wall:normal=0,1,offset=0.4,k=50..2e4", target="1.2,0.38")
    res = verify(loop)
    assert res.verdict == "fails"
    assert res.counterexample["environment"] == {"k_e": "50"}


def test_interval_above_the_destabilising_value_holds_in_contact_but_not_after_loss(planar2):
    loop = close_loop(planar2, "stiffness", {"Kp": "diag(500, -100)", "Kv": "diag(50, 50)"},
                      environment="wall:normal=0,1,offset=0.4,k=200..2e4", target="1.2,0.38")
    a = analyze(loop)
    by = {c.name: c.verdict for c in a.conditions}
    assert by["K_p + K_e > 0 (V - c positive definite about x̄; x̄ unique)"] == "holds"
    assert any("contact loss" in n and v == "fails" for n, v in by.items())


def test_edited_certificate_is_refused(planar2):
    import dataclasses

    loop = close_loop(planar2, "stiffness", GAINS, environment=WALL, target="2.5,0.3")
    cert = verify(loop).certificate
    claims = tuple(dataclasses.replace(c, verdict="holds") if c.verdict == "fails" else c for c in cert.claims)
    assert recheck_loop(dataclasses.replace(cert, claims=claims)).verdict == "fails"


# ---------------------------------------------------------------------------
# joint-stiffness (the lecture)
# ---------------------------------------------------------------------------
def test_joint_stiffness_textbook_step_fails_with_a_state_on_planar2(planar2):
    a = analyze(close_loop(planar2, "joint-stiffness"))
    bad = [s for s in a.lyapunov.steps if s.verdict == "fails"]
    assert len(bad) == 1 and "K_s constant" in bad[0].justification
    cx = bad[0].counterexample
    assert cx["instance"] == "robot planar2" and "q2" in cx["point"]


def test_joint_stiffness_frozen_holds_and_refutes_a_singular_set_point(planar2):
    gains = {"Kx": "diag(500, 500)", "Kv": "diag(20, 20)"}
    ok = verify(close_loop(planar2, "joint-stiffness-frozen", gains, target="0.3,1.2"))
    assert ok.verdict == "holds"
    bad = verify(close_loop(planar2, "joint-stiffness-frozen", gains, target="0.3,0"))
    assert bad.verdict == "fails"


def test_task_options_are_refused_for_joint_controllers(planar2):
    with pytest.raises(lk.InputError, match="joint-space controller"):
        close_loop(planar2, "pd-gravity", environment=WALL)


def test_exact_wall_stiffness_certifies(planar2):
    """Regression: with an exact k the completed square must hold in the robot's own numbers too."""
    loop = close_loop(planar2, "stiffness", GAINS, environment="wall:normal=0,1,offset=0.4,k=1e4", target="1.2,0.38")
    res = verify(loop)
    assert res.verdict == "holds", [c for c in res.claims if c["verdict"] != "holds"]


def test_a_matrix_order_slip_in_the_steady_force_fails_beyond_m_1(planar2):
    """(K_p + K_e)^-1 K_e K_p for K_e (K_p + K_e)^-1 K_p: equal for scalars, not for matrices.

    (K_p (K_p + K_e)^-1 K_e, the other order, is no slip: it equals K_e (K_p + K_e)^-1 K_p, the checker says
    so too.)
    """
    import dataclasses

    from lyapkit.control.interaction import equilibrium_derivation
    from lyapkit.derivation.symbols import K_e, task_gain, x_d, x_e

    Kp = task_gain("K_p")
    loop = close_loop(planar2, "stiffness", environment=WALL)
    d = equilibrium_derivation(loop)
    k = next(i for i, s in enumerate(d.steps) if "(2.10)" in s.justification)
    wrong = dataclasses.replace(d, steps=tuple(
        dataclasses.replace(s, expr=(Kp + K_e).I * K_e * Kp * (x_d - x_e)) if i == k else s
        for i, s in enumerate(d.steps)))
    from lyapkit.control.interaction import equilibrium_instances

    step = check_algebraic(wrong, equilibrium_instances(loop)).steps[k]
    assert step.verdict == "fails" and "m = 2" in step.detail
    swapped = dataclasses.replace(d, steps=tuple(
        dataclasses.replace(s, expr=Kp * (Kp + K_e).I * K_e * (x_d - x_e)) if i == k else s
        for i, s in enumerate(d.steps)))
    assert check_algebraic(swapped, equilibrium_instances(loop)).steps[k].verdict == "holds"


def test_an_equilibrium_search_that_cannot_run_is_inconclusive_not_certified(planar2, monkeypatch):
    from lyapkit.certify.verify import CertifyTools

    def refuse(self, W):
        raise lk.InputError(field=("robot", "planar2"), detail="8 joints: the search handles 1 to 6")

    monkeypatch.setattr(CertifyTools, "critical_points", refuse)
    res = verify(close_loop(planar2, "stiffness", GAINS, environment=WALL, target="1.2,0.38"))
    assert res.verdict == "inconclusive"
    assert any(c["verdict"] == "inconclusive" and "not searched" in c["detail"] for c in res.claims)
