"""The robot backend's d/dt by the product rule (dt_evaluate) equals d/dt of the expanded value."""

import pytest
import sympy as sp

import lyapkit as lk
from lyapkit.control import close_loop
from lyapkit.derivation.backends.base import dt_evaluate, evaluate
from lyapkit.derivation.symbols import D, Kd, Lam, e, qddot, qdot


@pytest.mark.parametrize("robot", ["planar2", "rp", "puma560"])
def test_product_rule_equals_the_derivative_of_the_value(robot):
    loop = close_loop(lk.load_robot(robot), "li-slotine", {"Kd": "50", "Lambda": "5"})
    be = loop.backend(())
    half = sp.Rational(1, 2)
    for expr in (half * qdot.T * D * qdot, e.T * Lam * Kd * e, (qdot + Lam * e).T * D * (qdot + Lam * e),
                 D * qdot, (D * qdot).T * (D * e)):
        got = dt_evaluate(expr, be)
        want = [[be.dt(x) for x in row] for row in evaluate(expr, be)]
        assert all(be.is_zero(a - b) for ra, rb in zip(got, want) for a, b in zip(ra, rb)), (robot, expr)


def test_a_wrong_derivative_still_fails_on_the_robot():
    from lyapkit.derivation.steps import Derivation, Step, check_derivation

    loop = close_loop(lk.load_robot("planar2"), "pd-gravity", {"Kp": "100", "Kd": "20"})
    half = sp.Rational(1, 2)
    V = half * qdot.T * D * qdot
    wrong = Derivation("dt", (Step(V, "given", kind="given", lhs="V"),
                              Step(qdot.T * D * qddot, "forgot 1/2 qdot^T Ddot qdot",
                                   ("D_sym",), kind="dt", lhs="Vdot")), loop.controller.law)
    checked = check_derivation(wrong, structures=loop.structures(), setpoint=loop.setpoint, loop=loop,
                               sizes=(), probes=())
    step = checked.steps[-1]
    assert step.verdict == "fails" and step.counterexample, step.detail
    right = Derivation("dt", (wrong.steps[0], Step(qdot.T * D * qddot + half * qdot.T * sp.MatrixSymbol("Ddot", *D.shape)
                                                   * qdot, "product rule", ("D_sym",), kind="dt", lhs="Vdot")),
                       loop.controller.law)
    assert check_derivation(right, structures=loop.structures(), setpoint=loop.setpoint, loop=loop, sizes=(),
                            probes=()).steps[-1].verdict == "holds"
