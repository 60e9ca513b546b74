"""The contact environment: exact K, x_e, B, the sign convention, intervals, errors.

The model is the force-control notes' linear spring f_e = k_e (x - x_e)
(seeds/001, eq. 2.1) and its N-DOF form F_e = K_e (x - x_e) (eq. 2.12), with
F_e the force of the robot on the environment.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import sympy as sp

import lyapkit as lk
from lyapkit.control.environment import parse_environment

R = sp.Rational


def test_horizontal_wall_exact():
    env = parse_environment("wall:normal=0,1,offset=0.4,k=1e4,b=50", 2, ("x", "y"))
    assert env.kind == "wall" and env.unilateral and env.intervals == {}
    assert env.K == sp.Matrix([[0, 0], [0, 10000]])
    assert env.B == sp.Matrix([[0, 0], [0, 50]])
    assert env.x_e == sp.Matrix([0, R(2, 5)])
    assert env.normal == sp.Matrix([0, 1]) and env.offset == R(2, 5)
    assert all(isinstance(e, sp.Rational) for e in (*env.K, *env.x_e, *env.B))


def test_slanted_wall_exact():
    env = parse_environment("wall:normal=1,1,offset=1,k=2e4,b=10", 2)
    assert env.K == sp.Matrix([[10000, 10000], [10000, 10000]])  # k n n^T / (n^T n)
    assert env.B == sp.Matrix([[5, 5], [5, 5]])
    assert env.x_e == sp.Matrix([R(1, 2), R(1, 2)])  # on the plane: n . x_e = offset
    assert (env.normal.T * env.x_e)[0] == env.offset
    assert env.K.eigenvals() == {20000: 1, 0: 1}  # rank one, PSD


def test_wall_force_is_the_linear_law_while_penetrating_and_zero_outside():
    env = parse_environment("wall:normal=1,1,offset=1,k=2e4,b=10", 2)
    K, B, xe = (np.array(M, dtype=float) for M in (env.K, env.B, env.x_e))
    n_hat = np.array([1.0, 1.0]) / np.sqrt(2)
    x, xdot = np.array([0.4, 0.5]), np.array([0.1, -0.3])  # n . x = 0.9 < 1: penetrating, moving in
    assert env.in_contact(x)
    F = env.force(x, xdot)
    assert np.allclose(F, K @ (x - xe[:, 0]) + B @ xdot, rtol=1e-12, atol=1e-9)
    assert np.dot(F, n_hat) < 0 and np.allclose(F, np.dot(F, n_hat) * n_hat)  # along -n: into the wall
    pen = (1 - x.sum()) / np.sqrt(2)
    assert np.allclose(F, -n_hat * (2e4 * pen - 10 * n_hat @ xdot))
    # free space: no force, even moving
    assert not env.in_contact([0.6, 0.5]) and np.all(env.force([0.6, 0.5], xdot) == 0)
    # penetrating but leaving so fast that the damper would pull: a wall does not pull
    fast = np.array([200.0, 200.0])
    assert (K @ (x - xe[:, 0]) + B @ fast) @ n_hat > 0
    assert np.all(env.force(x, fast) == 0)


def test_wall_intervals_give_symbols_vertices_and_nominal():
    env = parse_environment("wall:normal=0,1,offset=0.4,k=5e3..2e4,b=0..50", 2)
    k, b = sp.Symbol("k_e", positive=True), sp.Symbol("b_e", nonnegative=True)
    assert env.intervals == {k: (5000, 20000), b: (0, 50)}
    assert env.K == sp.Matrix([[0, 0], [0, k]]) and env.B == sp.Matrix([[0, 0], [0, b]])
    assert env.vertices() == [{b: 0, k: 5000}, {b: 0, k: 20000}, {b: 50, k: 5000}, {b: 50, k: 20000}]
    assert env.nominal() == {k: 20000, b: 50}
    fixed = env.at({"k_e": 10000, b: R(1, 2)})
    assert fixed.K == sp.Matrix([[0, 0], [0, 10000]]) and fixed.intervals == {}
    assert np.allclose(env.force([0, 0.39], [0, 0]), [0, -200])  # nominal: the stiffest corner
    with pytest.raises(lk.InputError, match="outside its interval"):
        env.at({"k_e": 1})
    assert parse_environment("wall:normal=1,offset=0,k=3", 1).vertices() == [{}]
    assert "k = k_e in [5000, 20000]" in env.describe()


def test_spring_forms():
    d = parse_environment("spring:K=diag(1e4,2e4),x=0.5,0.4", 2)
    assert d.K == sp.diag(10000, 20000) and d.x_e == sp.Matrix([R(1, 2), R(2, 5)])
    assert d.B == sp.zeros(2, 2) and not d.unilateral and d.normal is None
    s = parse_environment("spring:K=100,x=0,0,B=diag(1,2)", 2)
    assert s.K == 100 * sp.eye(2) and s.B == sp.diag(1, 2)
    f = parse_environment("spring:K=[[2,1],[1,2]],x=1,0", 2)
    assert f.K == sp.Matrix([[2, 1], [1, 2]])
    assert np.allclose(f.force([1.0, 1.0], [0, 0]), [1, 2])  # bilateral: K (x - x_e)
    assert f.in_contact([100.0, 100.0])
    i = parse_environment("spring:K=diag(5e3..2e4, 1e4),x=0,0", 2)
    k1 = sp.Symbol("k_e1", positive=True)
    assert i.K == sp.diag(k1, 10000) and i.intervals == {k1: (5000, 20000)}
    assert len(i.vertices()) == 2
    assert parse_environment("spring:K=[[1,1],[1,1]],x=0,0", 2).K.rank() == 1  # PSD, singular: fine


@pytest.mark.parametrize("text, m, match", [
    ("floor:k=1", 2, r"unknown environment 'floor' \(use wall:\.\.\. or spring:\.\.\.\)"),
    ("wall:normal=0,1,offset=0.4,k=-5", 2, "wall: k must be positive, got -5"),
    ("wall:normal=0,1,offset=0.4,k=0", 2, "wall: k must be positive, got 0"),
    ("wall:normal=0,1,offset=0.4,k=1,b=-1", 2, "wall: b must be nonnegative, got -1"),
    ("wall:normal=0,1,1,offset=0.4,k=5", 2, r"wall: normal needs 2 entries \(the task has coordinates x, y\), got 3"),
    ("wall:normal=0,0,offset=0.4,k=5", 2, "wall: normal must be nonzero"),
    ("wall:normal=0,1,offset=0.4", 2, r"wall: give k=\.\.\."),
    ("wall:normal=0,1,offset=0.4,k=1,c=2", 2, "unknown item 'c'"),
    ("wall:normal=0,1,offset=0.4,k=2e4..5e3", 2, "interval 2e4..5e3: lower end above upper end"),
    ("wall:normal=0,1,offset=0.4,k=0..5e3", 2, "must be positive, got the interval 0..5e3"),
    ("wall:normal=0,1,offset=0.4,k=1e30", 2, "out of range"),
    ("wall:normal=0,sqrt(2),offset=0.4,k=1", 2, "rational"),
    ("spring:K=[[1,2],[2,1]],x=0,0", 2, r"spring: K is not positive semidefinite \(LDL\^T pivot 2 = -3\)"),
    ("spring:K=[[1,2],[3,1]],x=0,0", 2, "spring: K is not symmetric"),
    ("spring:K=diag(1,2,3),x=0,0", 2, "spring: K must be 2x2"),
    ("spring:K=1,x=0,0,0", 2, "spring: x needs 2 entries"),
    ("spring:K=5e3..2e4,x=0,0", 2, "allowed only as a diagonal entry of diag"),
    ("spring:K=[[1,0],[0,1]],x=0,0,B=diag(-1,0)", 2, "spring: B is not positive semidefinite"),
    ("spring:x=0,0", 2, r"spring: give K=\.\.\."),
])
def test_errors_name_the_environment_and_the_item(text, m, match):
    with pytest.raises(lk.InputError, match=match) as exc:
        parse_environment(text, m, ("x", "y"))
    assert exc.value.field == ("environment", None)
    assert "\n" not in str(exc.value)


def test_no_eval_on_the_spec():
    for text in ("wall:normal=0,1,offset=0.4,k=__import__('os')",
                 "spring:K=diag(__import__('os').system('true'),1),x=0,0",
                 "wall:normal=0,1,offset=0.4,k=(1).__class__"):
        with pytest.raises(lk.InputError) as exc:
            parse_environment(text, 2)
        assert exc.value.field == ("environment", None)
    src = Path(lk.__file__).parent.joinpath("control", "environment.py").read_text(encoding="utf-8")
    for banned in ("sympify(", "eval(", "exec(", "parse_expr("):
        assert banned not in src, banned


def test_to_dict_and_describe():
    env = parse_environment("wall:normal=0,1,offset=0.4,k=1e4,b=50", 2)
    d = env.to_dict()
    assert d["K"] == [["0", "0"], ["0", "10000"]] and d["x_e"] == ["0", "2/5"] and d["unilateral"]
    assert env.describe() == "wall n . x = 2/5 with n = (0, 1) (free space n . x > 2/5), k = 10000, b = 50"
