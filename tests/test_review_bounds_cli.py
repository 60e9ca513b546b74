"""Adversarial review of ``lyapkit dynamics ROBOT --bounds`` (branch review-bounds).

Attacks on the printed certified bounds: outward rounding of the decimals, parameters overridden on the default
symbolic model, prismatic domains, singular and extreme parameters, and bad input. Every attack tried held; the
tests below pin what held (no hole found, so no strict xfail).
"""

from __future__ import annotations

import json
import re
from fractions import Fraction

import numpy as np
import pytest
from flint import fmpq

import lyapkit as lk
from conftest import run_inprocess
from lyapkit.certify.norms import robot_bounds
from lyapkit.models.library import builtin_path
from lyapkit.report.dynamics import bound_text

ROWS = ("d_min", "d_max", "k_c", "k_g")
UPPER = {"d_min": False, "d_max": True, "k_c": True, "k_g": True}


def ok(run, code=0):
    assert "Traceback" not in run.stderr, run.stderr
    assert run.code == code, (run.code, run.stderr)
    return run


def refused(run):
    """One line on stderr, exit 2, nothing on stdout, no traceback."""
    assert "Traceback" not in run.stderr, run.stderr
    assert run.code == 2, (run.code, run.stdout, run.stderr)
    assert run.stdout == ""
    lines = run.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("lyapkit: error:"), run.stderr


def json_bounds(args):
    run = ok(run_inprocess(["dynamics", *args, "--bounds", "--no-checks", "--format", "json"]))
    b = json.loads(run.stdout)["bounds"]
    return b, {k: Fraction(b[k]["exact"]) for k in ROWS}


def text_certified(stdout):
    section = stdout[stdout.index("Certified bounds over q"):]
    out = {}
    for key in ROWS:
        m = re.search(rf"^\s*\|?\s*{key}\s*\|?.*?(\S+)\s*\|?\s+(\S+)\s*\|?\s+(\S+) %", section, re.M)
        assert m, section
        out[key] = Fraction(m.group(1))
    return out


# -- rounding -------------------------------------------------------------------------------------------------

@pytest.mark.parametrize("value", [Fraction(999999995, 10**10), Fraction(1, 10**7), Fraction(1234565, 10),
                                   Fraction(1, 2), Fraction(1, 3), Fraction(2, 3), Fraction(41383, 625000),
                                   Fraction(25, 10**16), Fraction(10**45 + 1), Fraction(999999, 10**6),
                                   Fraction(9999995, 10**7), Fraction(-1, 10**20), Fraction(0)])
@pytest.mark.parametrize("up", [False, True])
def test_bound_text_is_on_the_safe_side(value, up):
    text = bound_text(fmpq(value.numerator, value.denominator), up)
    shown = Fraction(text)
    assert (shown >= value) if up else (shown <= value), (value, text)
    if value:
        assert abs(shown - value) <= abs(value) * Fraction(1, 10**5), (value, text)


def test_text_markdown_latex_decimals_are_outward_of_the_json_exact():
    _, exact = json_bounds(["rp"])
    for fmt in ("text", "markdown", "latex"):
        out = ok(run_inprocess(["dynamics", "rp", "--bounds", "--no-checks", "--format", fmt])).stdout
        if fmt == "latex":
            out = out.replace("\\_", "_").replace("&", " ").replace("\\%", "%")
        shown = text_certified(out)
        for k in ROWS:
            assert (shown[k] >= exact[k]) if UPPER[k] else (shown[k] <= exact[k]), (fmt, k, shown[k], exact[k])


# -- parameters on the default symbolic model -----------------------------------------------------------------

def spong_D(q2, m1=1.0, m2=1.0, l1=1.0, lc1=0.5, lc2=0.5, I1=1 / 12, I2=1 / 12):
    c = np.cos(q2)
    d11 = m1 * lc1**2 + m2 * (l1**2 + lc2**2 + 2 * l1 * lc2 * c) + I1 + I2
    d12 = m2 * (lc2**2 + l1 * lc2 * c) + I2
    d22 = m2 * lc2**2 + I2 + 0 * c
    return np.stack([np.stack([d11, d12], -1), np.stack([d12, d22], -1)], -2)


def test_param_override_on_symbolic_planar2_is_what_is_certified():
    b, exact = json_bounds(["planar2", "--param", "m2=3"])
    ref = robot_bounds(lk.load_robot("planar2", {"m2": 3}, symbolic=False))
    assert {k: Fraction(str(ref[k])) for k in ROWS} == exact
    ev = np.linalg.eigvalsh(spong_D(np.linspace(-np.pi, np.pi, 20001), m2=3.0))
    assert ev[:, 0].min() >= float(exact["d_min"]) and ev[:, 1].max() <= float(exact["d_max"])
    assert ev[:, 1].max() > 7.9  # the override took effect (2.93 at m2 = 1)
    assert float(exact["d_max"]) - ev[:, 1].max() < 0.1


@pytest.mark.parametrize("robot, params", [("planar2", {"m2": "3"}), ("rp", {}), ("planar3", {})])
def test_sampled_soundness(robot, params):
    args = [robot] + [f"--param={k}={v}" for k, v in params.items()]
    _, exact = json_bounds(args)
    m = lk.load_robot(robot, params, symbolic=False)
    f, n, rng, N = m.numeric(), m.n, np.random.default_rng(7), 1500
    Q = rng.uniform(-np.pi, np.pi, (N, n))
    for i, body in enumerate(m.chain.bodies):
        if body.kind == "prismatic":
            Q[:, i] = rng.uniform(float(body.limits[0]), float(body.limits[1]), N)
    Z = np.zeros((N, n))
    ev = np.linalg.eigvalsh(f.batch(Q, Z)["D"])
    assert ev[:, 0].min() >= float(exact["d_min"]) and ev[:, -1].max() <= float(exact["d_max"]) * (1 + 1e-12)
    kc = 0.0
    for _ in range(10):
        QD = rng.normal(size=(N, n))
        QD /= np.linalg.norm(QD, axis=1, keepdims=True)
        kc = max(kc, np.linalg.norm(f.batch(Q, QD)["C"], 2, axis=(1, 2)).max())
    assert kc <= float(exact["k_c"]) * (1 + 1e-12)
    h, G = 1e-6, np.zeros((N, n, n))
    for k in range(n):
        e = np.zeros(n)
        e[k] = h
        G[:, :, k] = (f.batch(Q + e, Z)["g"] - f.batch(Q - e, Z)["g"]) / (2 * h)
    assert np.linalg.norm(G, 2, axis=(1, 2)).max() <= float(exact["k_g"]) * (1 + 1e-6)


def test_huge_and_tiny_parameters_stay_sound():
    _, exact = json_bounds(["planar2", "--param", "m2=1e15", "--param", "I2=1e-15", "--param", "lc2=1e-15",
                            "--param", "l1=1e15"])
    # D22 = 2e-15, det(D) = 2e30 - 1e30 cos(q2)^2 + O(1), trace ~ 1e45: lambda_min ~ 1e-15 at q2 = 0
    assert 0 < exact["d_min"] <= Fraction(101, 10**17)


# -- singular D -------------------------------------------------------------------------------------------------

@pytest.mark.parametrize("params", [["m2=0", "I2=0"], ["m1=0", "I1=0", "I2=0"], ["lc2=0", "I2=0"]])
def test_singular_D_never_claims_d_min_positive(params):
    args = ["planar2"] + [a for p in params for a in ("--param", p)]
    _, exact = json_bounds(args)
    assert exact["d_min"] <= 0
    out = ok(run_inprocess(["dynamics", *args, "--bounds", "--no-checks"])).stdout
    assert text_certified(out)["d_min"] <= 0


# -- prismatic domain -------------------------------------------------------------------------------------------

def test_prismatic_domain_and_limit_box(tmp_path):
    src = builtin_path("rp").read_text()
    neg = tmp_path / "rp_neg.toml"
    neg.write_text(src.replace("limits = [0.2, 1.0]", "limits = [-0.3, 0.1]"))
    b, exact = json_bounds([str(neg)])
    assert b["domain"].startswith("q in the joint-limit box (q2 in [-3/10, 1/10]")
    # D = diag(I1 + m1 lc1^2 + I2 + m2 d^2, m2 ...): d = 0 is inside, so d_min <= 0.1325
    assert exact["d_min"] <= Fraction(1325, 10000)


@pytest.mark.parametrize("text", ["limits = [0.2, 1.0]", None])
def test_prismatic_without_valid_limits_is_refused(tmp_path, text):
    src = builtin_path("rp").read_text()
    bad = tmp_path / "rp_bad.toml"
    bad.write_text(src.replace("limits = [0.2, 1.0]", "" if text else "limits = [0.2, 0.2]"))
    refused(run_inprocess(["dynamics", str(bad), "--bounds"]))


# -- bad input --------------------------------------------------------------------------------------------------

@pytest.mark.parametrize("params", [["m2=-1"], ["m1=1e308"], ["m1=inf"], ["m1=nan"], ["m2=pi"], ["foo=1"],
                                    ["m2=1e-300"]])
def test_bad_parameters_refused_in_one_line(params):
    refused(run_inprocess(["dynamics", "planar2", "--bounds", "--format", "json",
                           *[a for p in params for a in ("--param", p)]]))


def test_bounds_with_at_and_json():
    run = ok(run_inprocess(["dynamics", "planar2", "--bounds", "--no-checks", "--at", "q=0.3,0.7", "--at", "qd=1,2",
                            "--format", "json"]))
    data = json.loads(run.stdout)
    assert data["at"] is not None and set(ROWS) <= set(data["bounds"])
