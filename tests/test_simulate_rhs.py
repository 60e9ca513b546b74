"""The compiled closed-loop right-hand side equals the sympy one (issue 5's first test)."""

from __future__ import annotations

import numpy as np
import pytest
import sympy as sp

import lyapkit as lk
from lyapkit.control import close_loop
from lyapkit.errors import InputError
from lyapkit.simulate import closed_loop_rhs, to_casadi

GAINS = {"li-slotine": {"Kd": "50", "Lambda": "5"}, "computed-torque": {"Kp": "100", "Kv": "20"}}


@pytest.mark.parametrize("robot, controller", [("planar2", "li-slotine"), ("planar3", "li-slotine"),
                                               ("planar2", "computed-torque"), ("puma560", "li-slotine")])
def test_compiled_rhs_equals_sympy_rhs(robot, controller):
    r = lk.load_robot(robot)
    loop = close_loop(r, controller, GAINS[controller])
    f, parts = closed_loop_rhs(loop)
    n = r.n
    syms = [parts["t"], *r.q, *r.qd]
    u = sp.lambdify(syms, parts["u"], "numpy")
    D = sp.lambdify(syms, parts["D"], "numpy")
    h = sp.lambdify(syms, parts["h"], "numpy")
    rng = np.random.default_rng(4)
    states = 100
    for _ in range(states):
        t = rng.uniform(0, 5)
        x = np.concatenate([rng.uniform(-np.pi, np.pi, n), rng.uniform(-2, 2, n)])
        args = [t, *x]
        qdd = np.linalg.solve(np.array(D(*args), float), np.array(u(*args), float).ravel()
                              - np.array(h(*args), float).ravel())
        ref = np.concatenate([x[n:], qdd])
        got = np.array(f(t, x)).ravel()
        assert np.allclose(got, ref, rtol=1e-10, atol=1e-10 * max(1.0, np.abs(ref).max()))


def test_unsupported_function_is_named():
    import casadi as ca

    x = sp.Symbol("x")
    with pytest.raises(InputError, match="'gamma' is not supported"):
        to_casadi(sp.gamma(x), {x: ca.SX.sym("x")})


def test_computed_torque_error_dynamics_in_the_compiled_loop():
    """With the exact model, computed torque gives eddot = -Kv edot - Kp e at every state."""
    r = lk.load_robot("planar2")
    loop = close_loop(r, "computed-torque", {"Kp": "100", "Kv": "20"})
    f, parts = closed_loop_rhs(loop)
    t_sym, q_d, qdot_d, qddot_d = parts["traj"]
    fq = sp.lambdify(t_sym, q_d, "numpy")
    fqd = sp.lambdify(t_sym, qdot_d, "numpy")
    fqdd = sp.lambdify(t_sym, qddot_d, "numpy")
    rng = np.random.default_rng(1)
    for _ in range(20):
        t = rng.uniform(0, 3)
        x = rng.uniform(-1, 1, 4)
        xdot = np.array(f(t, x)).ravel()
        e = x[:2] - np.array(fq(t), float).ravel()
        ed = x[2:] - np.array(fqd(t), float).ravel()
        edd = xdot[2:] - np.array(fqdd(t), float).ravel()
        assert np.allclose(edd, -20 * ed - 100 * e, atol=1e-9)
