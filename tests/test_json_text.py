"""The JSON strings of D, C, g and C qd written from the polynomials (lyapkit.report.dynamics._json_text, for arms
past the text report's size) against the sympy forms and the compiled numeric model.

The strings are read back by a small evaluator of the grammar they claim (sums of products of integers, names,
powers and cos/sin of angle sums, one division by an integer per term), written here and independent of sympy."""

from __future__ import annotations

import math
import re

import numpy as np
import pytest
import sympy as sp

import lyapkit as lk
from lyapkit.algebra import TrigRing
from lyapkit.report.dynamics import _compact_entries, _fits, dynamics_dict

from conftest import real_urdf_path

def _split(text, seps):
    """Split ``text`` at the separators outside parentheses (the separators kept in the list, odd positions)."""
    out, cur, depth, i = [], "", 0, 0
    while i < len(text):
        hit = next((sp_ for sp_ in seps if depth == 0 and text.startswith(sp_, i)), None)
        if hit is not None:
            out += [cur, hit]
            cur, i = "", i + len(hit)
            continue
        depth += text[i] == "("
        depth -= text[i] == ")"
        cur += text[i]
        i += 1
    return out + [cur]


def _value(text, env):
    """The float value of one of the strings at the point ``env`` (name -> float)."""
    if text.startswith("-"):
        text = "0 - " + text[1:]
    parts = _split(text, (" + ", " - "))
    total = _term(parts[0], env)
    for op, term in zip(parts[1::2], parts[2::2]):
        total += _term(term, env) if op == " + " else -_term(term, env)
    return total


def _term(term, env):
    num, den = (term.rsplit("/", 1) if re.search(r"/\d+$", term) else (term, "1"))
    val = 1.0 / int(den)
    pieces = _split(num, ("**", "*"))
    k = 0
    while k < len(pieces):
        base = pieces[k]
        power = 1
        if k + 1 < len(pieces) and pieces[k + 1] == "**":
            power, k = int(pieces[k + 2]), k + 2
        k += 2
        if base.isdigit():
            v = float(int(base))
        elif base.startswith(("cos(", "sin(")):
            ang = 0.0
            for sg, mult, name in re.findall(r"(-|\+)?\s*(?:(\d+)\*)?([a-z]+\d+)", base[4:-1]):
                ang += (-1 if sg == "-" else 1) * int(mult or 1) * env[name]
            v = math.cos(ang) if base.startswith("cos") else math.sin(ang)
        else:
            v = env[base]
        val *= v ** power
    return val


def test_sum_text_writes_signs_and_fractions_as_sympy_does():
    R = TrigRing(["revolute", "revolute"])
    s1, c2 = R.sin(0), R.cos(1)
    assert R.to_text(R.zero) == "0"
    assert R.to_text(R.zero - 3 * R.one / 4) == "-3/4"
    assert R.to_text(-s1) == "-sin(q1)"
    p = R.reduce(3 * s1 * c2 ** 2 / 4 - s1 + 2)
    env = {"q1": 0.3, "q2": -1.1}
    want = 3 * math.sin(0.3) * math.cos(-1.1) ** 2 / 4 - math.sin(0.3) + 2
    assert _value(R.to_text(p), env) == pytest.approx(want, rel=1e-14)
    assert str(sp.sympify(R.to_text(p), locals={"q1": R.q[0], "q2": R.q[1]}) - R.to_expr(p)) == "0"


@pytest.mark.parametrize("name", ["planar3", "puma560"])
def test_compact_text_is_the_compact_form(name):
    """Angle sums (planar3) and monomials (PUMA): the text and the sympy form have the same value, and the
    text's terms are the compact form's (as many)."""
    robot = lk.load_robot(name)
    R, n = robot.ring, robot.n
    rng = np.random.default_rng(0)
    syms = list(robot.q) + list(robot.qd) + list(robot.param_symbols)
    for _ in range(2):
        point = dict(zip(map(str, syms), rng.uniform(-2, 2, len(syms))))
        subs = {s: point[str(s)] for s in syms}
        for i in range(n):
            for j in range(n):
                p, L = robot.C_poly[i][j], robot.C_compact_forms[i][j]
                text, expr = R.compact_text(p, L), R.compact(p, L)
                assert _value(text, point) == pytest.approx(float(expr.subs(subs)), rel=1e-10, abs=1e-12)
            p, L = robot.D_poly[i][i], robot.D_compact_forms[i][i]
            text = R.compact_text(p, L)
            assert _value(text, point) == pytest.approx(float(R.compact(p, L).subs(subs)), rel=1e-10, abs=1e-12)
            terms, _ = R.compact_form(p, L)
            assert len(_split(text.removeprefix("-"), (" + ", " - "))) // 2 + 1 == terms
    if name == "planar3":
        assert "cos(q2 + q3)" in R.compact_text(robot.D_poly[0][0], robot.D_compact_forms[0][0])


def _ur5():
    return lk.load_robot(str(real_urdf_path("ur5")))


def test_json_of_an_arm_past_the_report_size_matches_the_numeric_model():
    """The UR5's entries are past the text report's size: its JSON strings are written from the polynomials,
    and they are D, C, g, C qd (the compiled model's values at random states)."""
    robot = _ur5()
    assert not _fits(list(_compact_entries(robot)))
    data = dynamics_dict(robot)
    n = robot.n
    rng = np.random.default_rng(3)
    Q, QD = rng.uniform(-np.pi, np.pi, (3, n)), rng.normal(size=(3, n))
    got = robot.numeric().batch(Q, QD)
    for s in range(3):
        env = {**{f"q{i + 1}": Q[s, i] for i in range(n)}, **{f"qd{i + 1}": QD[s, i] for i in range(n)}}
        for key in ("D", "C"):
            M = np.array([[_value(data[key][i][j], env) for j in range(n)] for i in range(n)])
            np.testing.assert_allclose(M, got[key][s], rtol=1e-9, atol=1e-9)
        np.testing.assert_allclose([_value(t, env) for t in data["g"]], got["g"][s], rtol=1e-9, atol=1e-9)
        np.testing.assert_allclose([_value(t, env) for t in data["Cqd"]], got["C"][s] @ QD[s], rtol=1e-9, atol=1e-9)


def test_the_evaluator_fails_on_a_wrong_string():
    """The check can fail: a flipped sign in one term changes the value."""
    env = {"q1": 0.4, "q2": 0.9}
    assert _value("2*cos(q1 + q2)/3 - sin(q1)", env) != pytest.approx(_value("2*cos(q1 + q2)/3 + sin(q1)", env))
    assert _value("cos(q1 - q2)", env) == pytest.approx(math.cos(0.4 - 0.9))
    assert _value("sin(q1)**2*cos(q2)", env) == pytest.approx(math.sin(0.4) ** 2 * math.cos(0.9))
