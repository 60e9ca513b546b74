"""Critical points of the task-space stiffness potential W(q) = 1/2 (f(q) - xbar)^T S (f(q) - xbar).

The kinematics are written here from the textbook formulas for the planar elbow arm (Spong, Hutchinson
and Vidyasagar, Robot Modeling and Control: f = (l1 c1 + l2 c12, l1 s1 + l2 s12), inverse kinematics
c2 = (x^2 + y^2 - l1^2 - l2^2) / (2 l1 l2)), not from lyapkit's transforms; the
expected critical points are computed by hand: the inverse-kinematics solutions (W = 0), the stretched
arm (q2 = 0, where J^T has a null space) and the folded arm (q2 = pi).
"""

from __future__ import annotations

import math
from fractions import Fraction as F

import numpy as np
import pytest

import lyapkit as lk
from lyapkit.certify.equilibria import critical_points
from lyapkit.errors import InputError

L1 = L2 = 1.0


@pytest.fixture(scope="module")
def planar2():
    return lk.load_robot("planar2", symbolic=False)


def _w(robot, xbar, S, links=None):
    """W in the ring, from f written by hand as sums of l_k (cos, sin) of partial angle sums."""
    R = robot.ring
    links = links or [1] * robot.n
    C, Sn, fx, fy = R.one, R.zero, R.zero, R.zero
    for i, lk_ in enumerate(links):
        C, Sn = C * R.cos(i) - Sn * R.sin(i), Sn * R.cos(i) + C * R.sin(i)  # cos, sin of q1 + ... + q_i
        fx, fy = fx + R.const(lk_) * C, fy + R.const(lk_) * Sn
    ex, ey = fx - R.const(xbar[0]), fy - R.const(xbar[1])
    return R.reduce(R.const(F(S[0]) / 2) * ex**2 + R.const(F(S[1]) / 2) * ey**2)


def _f(q):
    a, b = q
    return np.array([L1 * math.cos(a) + L2 * math.cos(a + b), L1 * math.sin(a) + L2 * math.sin(a + b)])


def _grad(q, xbar, S):
    """grad W = J^T S (f - xbar), the textbook Jacobian of the planar elbow arm."""
    a, b = q
    J = np.array([[-L1 * math.sin(a) - L2 * math.sin(a + b), -L2 * math.sin(a + b)],
                  [L1 * math.cos(a) + L2 * math.cos(a + b), L2 * math.cos(a + b)]])
    return J.T @ np.diag([float(s) for s in S]) @ (_f(q) - np.array([float(x) for x in xbar]))


def _ang(a, b):
    return abs((a - b + math.pi) % (2 * math.pi) - math.pi)


def _find(res, q, tol=1e-7):
    hits = [e for e in res.equilibria if max(_ang(a, b) for a, b in zip(e.q, q)) < tol]
    assert len(hits) == 1, (q, [e.q for e in res.equilibria])
    return hits[0]


def _brent(h, a, b):
    """A root of h in [a, b] (sign change), by bisection: 60 halvings."""
    ha = h(a)
    for _ in range(60):
        m = (a + b) / 2
        if (h(m) > 0) == (ha > 0):
            a, ha = m, h(m)
        else:
            b = m
    return (a + b) / 2


def _stretched(xbar, S):
    """q1 with q2 = 0 and (-s1, c1) . S (2 (c1, s1) - xbar) = 0: the only condition when J^T is singular."""
    x, y = (float(v) for v in xbar)
    h = lambda t: -S[0] * math.sin(t) * (2 * math.cos(t) - x) + S[1] * math.cos(t) * (2 * math.sin(t) - y)
    grid = np.linspace(-math.pi, math.pi, 721)
    return [_brent(h, a, b) for a, b in zip(grid, grid[1:]) if (h(a) > 0) != (h(b) > 0)]


def test_reachable_target_two_ik_solutions_and_unstable_spurious_points(planar2):
    xbar, S = (F(6, 5), F(1, 2)), (600, 500)
    res = critical_points(planar2, _w(planar2, xbar, S))
    x, y = (float(v) for v in xbar)
    c2 = (x * x + y * y - L1**2 - L2**2) / (2 * L1 * L2)
    for q2 in (math.acos(c2), -math.acos(c2)):
        q1 = math.atan2(y, x) - math.atan2(L2 * math.sin(q2), L1 + L2 * math.cos(q2))
        e = _find(res, (q1, q2))
        assert e.kind == "target" and e.certified and e.W < 1e-20
        assert e.W_enclosure[0] <= 0 <= e.W_enclosure[1]
    # folded arm (l1 = l2: f = 0): grad W = (0, l2 (s1, -c1) . S xbar), zero when (c1, s1) is parallel to S xbar
    q1f = math.atan2(S[1] * y, S[0] * x)
    spurious = [(q1f, math.pi), (q1f + math.pi, math.pi)] + [(t, 0.0) for t in _stretched(xbar, S)]
    assert len(spurious) == 4
    for q in spurious:
        e = _find(res, q)
        assert e.certified and e.kind in ("saddle", "maximum"), e
        assert e.W_enclosure[0] > 0
    assert len(res.equilibria) == 6 and res.spurious_minima() == []
    assert not res.complete


def test_unreachable_target_the_stretched_arm_is_a_spurious_minimum(planar2):
    xbar, S = (F(5, 2), F(1, 2)), (500, 500)
    res = critical_points(planar2, _w(planar2, xbar, S))
    e = _find(res, (math.atan2(0.5, 2.5), 0.0))
    assert e.kind == "minimum" and e.certified
    W = 250 * (math.hypot(2.5, 0.5) - 2) ** 2  # 1/2 s |xbar - 2 xbar/|xbar||^2
    assert e.W_enclosure[0] <= W <= e.W_enclosure[1] and e.W_enclosure[0] > 0
    assert res.spurious_minima() == [e]
    # the others: stretched pointing away (maximum), folded (f = 0) aligned either way (saddles)
    t = math.atan2(0.5, 2.5)
    for q in [(t + math.pi, 0.0), (t, math.pi), (t + math.pi, math.pi)]:
        assert _find(res, q).kind in ("saddle", "maximum")
    assert all(x.kind != "target" for x in res.equilibria)


def test_anisotropic_unreachable_minimum_is_off_the_line_to_xbar(planar2):
    """With S = diag(600, 500) the spurious minimum solves the 1-D condition, not q1 = atan2(xbar)."""
    xbar, S = (F(5, 2), F(1, 2)), (600, 500)
    res = critical_points(planar2, _w(planar2, xbar, S))
    [m] = res.spurious_minima()
    assert m.q[1] == pytest.approx(0, abs=1e-9)
    assert any(_ang(m.q[0], t) < 1e-9 for t in _stretched(xbar, S))
    assert _ang(m.q[0], math.atan2(0.5, 2.5)) > 1e-3


def test_continuum_of_critical_points_is_never_certified(planar2):
    """xbar = 0, l1 = l2: W = 0 on the whole circle q2 = pi (any q1), a continuum."""
    res = critical_points(planar2, _w(planar2, (0, 0), (600, 500)))
    folded = [e for e in res.equilibria if _ang(e.q[1], math.pi) < 1e-6]
    assert len(folded) >= 3
    for e in folded:
        assert e.kind == "degenerate" and not e.certified and "Krawczyk test failed" in e.detail
        assert e.W_enclosure[0] <= 0 <= e.W_enclosure[1]
    assert not any(e.certified for e in res.equilibria if _ang(e.q[1], math.pi) < 0.1)
    assert res.spurious_minima() == []


def test_boxes_are_sound_against_the_textbook_gradient(planar2):
    for xbar, S in [((F(6, 5), F(1, 2)), (600, 500)), ((F(5, 2), F(1, 2)), (600, 500))]:
        res = critical_points(planar2, _w(planar2, xbar, S))
        assert res.equilibria
        for e in res.equilibria:
            assert all(lo < q < hi for q, (lo, hi) in zip(e.q, e.box))
            assert all(isinstance(v, F) and 0 < hi - lo < 1e-3 for lo, hi in e.box for v in (lo, hi))
            g = _grad(e.q, xbar, S)
            assert np.abs(g).max() < 1e-9, (e.q, g)
            W = 0.5 * float(S[0]) * (_f(e.q)[0] - float(xbar[0])) ** 2 + 0.5 * float(S[1]) * (
                _f(e.q)[1] - float(xbar[1])) ** 2
            assert float(e.W_enclosure[0]) - 1e-9 <= W <= float(e.W_enclosure[1]) + 1e-9
            # the kind against a finite-difference Hessian of the textbook gradient
            h = 1e-6
            H = np.array([(_grad(np.add(e.q, h * np.eye(2)[k]), xbar, S) -
                           _grad(np.subtract(e.q, h * np.eye(2)[k]), xbar, S)) / (2 * h) for k in range(2)])
            ev = np.linalg.eigvalsh((H + H.T) / 2)
            neg = int((ev < 0).sum())
            assert e.kind == {0: "minimum", 1: "saddle", 2: "maximum"}[neg] or (e.kind == "target" and neg == 0)


def test_krawczyk_refuses_a_box_without_a_root(planar2):
    from lyapkit.certify import equilibria as eq

    comp = eq._Compiled(planar2.ring, _w(planar2, (F(5, 2), F(1, 2)), (500, 500)))
    y = np.array([math.atan2(0.5, 2.5), 0.0])
    assert eq._krawczyk(comp, y, 2.0**-30)[0]
    assert not eq._krawczyk(comp, y + [1e-3, 0], 2.0**-30)[0]


def test_deterministic(planar2):
    W = _w(planar2, (F(6, 5), F(1, 2)), (600, 500))
    a, b = critical_points(planar2, W), critical_points(planar2, W)
    assert a.to_dict() == b.to_dict() and a.starts == b.starts == 1024
    c = critical_points(planar2, W, seed=3, starts=512)
    assert sorted((e.kind, round(e.W, 6)) for e in c.equilibria) == sorted((e.kind, round(e.W, 6)) for e in a.equilibria)
    d = a.to_dict()
    assert d["complete"] is False and all(F(lo) < F(hi) for e in d["equilibria"] for lo, hi in e["box"])


def test_planar3_unreachable_and_redundant():
    robot = lk.load_robot("planar3")  # l = (1, 1, 1/2), symbolic parameters substituted by the search
    R = robot.ring
    ls = [R.gen(s) for s in R.params if str(s) in ("l1", "l2", "l3")]
    C, Sn, fx, fy = R.one, R.zero, R.zero, R.zero
    for i, l in enumerate(ls):  # the same kinematics with the symbolic link lengths
        C, Sn = C * R.cos(i) - Sn * R.sin(i), Sn * R.cos(i) + C * R.sin(i)
        fx, fy = fx + l * C, fy + l * Sn
    W = R.reduce(R.const(250) * ((fx - R.const(3)) ** 2 + (fy - R.const(F(1, 2))) ** 2))
    res = critical_points(robot, W)
    [m] = res.spurious_minima()  # reach 5/2 < |xbar|: the stretched arm pointing at xbar
    assert max(_ang(a, b) for a, b in zip(m.q, (math.atan2(0.5, 3), 0, 0))) < 1e-9
    # a reachable xbar: a 1-D family of inverse-kinematics solutions, never certified as points
    W = R.reduce(R.const(250) * ((fx - R.const(F(6, 5))) ** 2 + (fy - R.const(F(1, 2))) ** 2))
    res = critical_points(robot, W)
    zero = [e for e in res.equilibria if e.W < 1e-12]
    assert zero and all(e.kind == "degenerate" and not e.certified for e in zero)


def test_prismatic_joint_searched_within_its_limits():
    robot = lk.load_robot("rp")  # q2 in [0.2, 1.0]; target at distance 1/2 along q1 = atan2(4, 3)
    R = robot.ring
    ex, ey = R.var(1) * R.cos(0) - R.const(F(3, 10)), R.var(1) * R.sin(0) - R.const(F(4, 10))
    res = critical_points(robot, R.reduce(R.const(100) * (ex**2 + ey**2)))
    [e] = res.equilibria  # the mirror point q2 = -1/2 is outside the limits
    assert e.kind == "target" and e.certified
    assert _ang(e.q[0], math.atan2(4, 3)) < 1e-9 and e.q[1] == pytest.approx(0.5, abs=1e-12)
    # |xbar| = 5 > 1: the minimum sits on the limit q2 = 1, not a critical point; none inside
    ex, ey = R.var(1) * R.cos(0) - R.const(3), R.var(1) * R.sin(0) - R.const(4)
    assert critical_points(robot, R.reduce(R.const(100) * (ex**2 + ey**2))).equilibria == ()


def test_bad_input_is_refused(planar2):
    R = planar2.ring
    with pytest.raises(InputError, match="constant"):
        critical_points(planar2, R.const(3))
    with pytest.raises(InputError, match="qd1"):
        critical_points(planar2, R.qd_(0) ** 2 + R.cos(0))
    with pytest.raises(InputError, match="starts"):
        critical_points(planar2, R.cos(0), starts=0)
    with pytest.raises(InputError, match="ring"):
        critical_points(planar2, lk.load_robot("planar3").ring.cos(0))
