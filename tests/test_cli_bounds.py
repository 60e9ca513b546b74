"""``lyapkit dynamics ROBOT --bounds``: the certified bounds of D(q), C and dg/dq in the dynamics report.

The numbers are those of :func:`lyapkit.certify.norms.robot_bounds` (whose soundness the certify tests
check); these tests check that the report shows exactly them: the decimals printed are the exact values
rounded outward (so each is itself a bound), the JSON strings are the exact values, and without
``--bounds`` nothing changes. k_c is not pinned beyond soundness (its search is being improved): k_c >=
what is seen, and for planar2 k_c <= 0.8661 (its exact maximum is sqrt(3)/2 = 0.866025...).
"""

from __future__ import annotations

import json
import re
import sys
from fractions import Fraction

import pytest

import lyapkit as lk
from conftest import cli_subprocess, run_inprocess
from lyapkit.certify.norms import robot_bounds
from lyapkit.models.library import builtin_path
from lyapkit.report.dynamics import bound_text

ROWS = ("d_min", "d_max", "k_c", "k_g")
UPPER = {"d_min": False, "d_max": True, "k_c": True, "k_g": True}
H = "(-m2*l1*lc2*sin(q2))"
PITFALL_C = f"[[2*{H}*qd2, {H}*qd2], [-{H}*qd1, 0]]"  # right C qd, not skew-symmetric (test_cli.py)


@pytest.fixture(scope="module")
def runs():
    """The runs the tests share (in-process; the subprocess test runs its own)."""
    table = {
        "text": ["dynamics", "planar2", "--bounds"],
        "plain": ["dynamics", "planar2"],
        "json": ["dynamics", "planar2", "--bounds", "--format", "json"],
        "plain-json": ["dynamics", "planar2", "--format", "json"],
        "markdown": ["dynamics", "planar2", "--bounds", "--format", "markdown"],
        "latex": ["dynamics", "planar2", "--bounds", "--format", "latex"],
        "symbolic": ["dynamics", "planar2", "--symbolic", "--bounds", "--no-checks", "--format", "json"],
        "numeric": ["dynamics", "planar2", "--numeric", "--bounds", "--no-checks", "--format", "json"],
        "planar3": ["dynamics", "planar3", "--bounds", "--no-checks", "--format", "json"],
    }
    return {k: run_inprocess(args) for k, args in table.items()}


@pytest.fixture(scope="module")
def planar2_bounds():
    return robot_bounds(lk.load_robot("planar2"))


def assert_ok(run, code=0):
    assert "Traceback" not in run.stderr, run.stderr
    assert run.code == code, (run.code, run.stderr)
    assert run.stderr == ""
    assert run.stdout.strip()


def text_rows(stdout):
    """{bound: (certified, seen)} read back from the text table (decimals as exact Fractions)."""
    section = stdout[stdout.index("Certified bounds over q"):]
    rows = {}
    for key in ROWS:
        m = re.search(rf"^\s*{key}\s+.*?\s(\S+)\s+(\S+)\s+(\S+) %\s*$", section, re.M)
        assert m, f"no row {key} in\n{section}"
        rows[key] = (Fraction(m.group(1)), Fraction(m.group(2)))
    return rows


def test_text_shows_the_four_bounds_beside_what_is_seen(runs):
    run = runs["text"]
    assert_ok(run)
    out = run.stdout
    assert "Certified bounds over q" in out and "Certified for all q" in out
    for claim in ("lambda_min(D(q)) >= d_min", "lambda_max(D(q)) <= d_max", "||C(q, qd)|| <= k_c ||qd||",
                  "||dg/dq|| <= k_g"):
        assert claim in out
    rows = text_rows(out)
    assert rows["d_min"][0] <= rows["d_min"][1]
    for key in ("d_max", "k_c", "k_g"):
        assert rows[key][0] >= rows[key][1], key
    flat = " ".join(out.split())  # the terminal wraps paragraphs
    assert "the search proved its tightest targets within its budget" in flat and "method bb" in flat
    assert re.search(r"d_min by \d+ box(es)?, d_max by \d+ box", flat)


def test_an_incomplete_search_and_structural_bounds_are_said(planar2_bounds):
    """The section words what the dict says: a search stopped at its budget, a half proved by structure."""
    from lyapkit.report import render
    from lyapkit.report.dynamics import bounds_section
    from lyapkit.report.document import Document

    b = {**planar2_bounds, "complete": False, "partition": "|" + planar2_bounds["partition"].split("|")[1]}
    text = " ".join(render(Document("t", (bounds_section(b),)), "text").split())
    assert "stopped at its budget" in text and "the bounds are sound, only looser" in text
    assert "d_min by the structural bound, d_max by " in text
    assert "at the parameter values" not in text  # no robot given: nothing said about its parameters


def test_printed_values_are_robot_bounds_rounded_outward(runs, planar2_bounds):
    """Each decimal printed is the dict's exact value rounded outward to 6 digits: still a bound, and no other."""
    rows = text_rows(runs["text"].stdout)
    for key in ROWS:
        exact = Fraction(str(planar2_bounds[key]))
        shown, seen = rows[key]
        assert (shown >= exact) if UPPER[key] else (shown <= exact), key
        assert abs(shown - exact) <= Fraction(1, 10**5) * abs(exact), key
        assert shown == Fraction(bound_text(planar2_bounds[key], UPPER[key]))
        assert abs(float(seen) - planar2_bounds[f"{key}_seen"]) <= 1e-5 * abs(planar2_bounds[f"{key}_seen"])


def test_json_bounds_are_the_exact_values_of_robot_bounds(runs, planar2_bounds):
    run = runs["json"]
    assert_ok(run)
    b = json.loads(run.stdout)["bounds"]
    assert set(b) == {"domain", "method", "proof", "complete", "boxes", "max_boxes", *ROWS}
    assert b["domain"] == planar2_bounds["domain"] == "all q"
    assert b["method"] == planar2_bounds["method"] and b["complete"] is planar2_bounds["complete"] is True
    assert b["boxes"] == planar2_bounds["boxes"] and b["max_boxes"] == planar2_bounds["max_boxes"]
    for key in ROWS:
        row = b[key]
        assert set(row) == {"claim", "exact", "seen", "gap_percent"} | ({"proof"} if key in ("k_c", "k_g") else set())
        if key in ("k_c", "k_g"):  # a first run or a re-check of its cached partition: the same words either way
            assert row["proof"] == planar2_bounds[f"{key}_proof"]
            assert row["proof"].startswith("from a norm search of ") and "(a partition of 2 boxes, within 2 %" in row["proof"]
        assert isinstance(row["exact"], str) and isinstance(row["seen"], float)
        exact = Fraction(row["exact"])
        assert exact == Fraction(str(planar2_bounds[key]))
        assert row["seen"] == planar2_bounds[f"{key}_seen"]
        assert (exact >= Fraction(row["seen"])) if UPPER[key] else (exact <= Fraction(row["seen"])), key
        assert row["gap_percent"] >= 0
    assert Fraction(b["k_c"]["exact"]) <= Fraction("0.8661")
    assert Fraction(b["d_min"]["exact"]) > 0


def test_planar3_bounds_hold_against_what_is_seen(runs):
    run = runs["planar3"]
    assert_ok(run)
    b = json.loads(run.stdout)["bounds"]
    assert Fraction(b["d_min"]["exact"]) <= Fraction(b["d_min"]["seen"])
    for key in ("d_max", "k_c", "k_g"):
        assert Fraction(b[key]["exact"]) >= Fraction(b[key]["seen"]), key


@pytest.mark.parametrize("fmt, heading, row", [("markdown", "## Certified bounds over q", "| d_min |"),
                                                ("latex", r"\section{Certified bounds over q}", r"d\_min &")])
def test_markdown_and_latex_have_the_section(runs, fmt, heading, row):
    run = runs[fmt]
    assert_ok(run)
    assert heading in run.stdout and row in run.stdout
    if fmt == "latex":
        assert run.stdout.rstrip().endswith(r"\end{document}")
        assert "Certified bounds" in run.stdout.split(r"\section{Structural checks}")[1]


def test_without_bounds_the_report_is_unchanged(runs):
    """The default output has no bounds; --bounds appends the section to the same report."""
    plain, text = runs["plain"], runs["text"]
    assert_ok(plain)
    assert "Certified bounds" not in plain.stdout
    assert text.stdout.startswith(plain.stdout.rstrip("\n"))
    data, with_bounds = json.loads(runs["plain-json"].stdout), json.loads(runs["json"].stdout)
    assert "bounds" not in data
    assert {k: v for k, v in with_bounds.items() if k != "bounds"} == data


def test_symbolic_parameters_give_the_bounds_at_their_values(runs):
    """A symbolic model carries its parameters' values; the bounds are those of the numeric model."""
    sym, num = runs["symbolic"], runs["numeric"]
    assert_ok(sym)
    assert_ok(num)
    sym, num = json.loads(sym.stdout), json.loads(num.stdout)
    assert sym["symbolic"] is True and num["symbolic"] is False
    assert sym["bounds"] == num["bounds"]
    assert "at the parameter values of the Model section" in runs["text"].stdout


def test_param_override_moves_the_bounds(planar2_bounds):
    run = run_inprocess(["dynamics", "planar2", "--param", "m2=2", "--bounds", "--no-checks", "--format", "json"])
    assert_ok(run)
    b = json.loads(run.stdout)["bounds"]
    ref = robot_bounds(lk.load_robot("planar2", {"m2": 2}))
    assert Fraction(b["d_max"]["exact"]) == Fraction(str(ref["d_max"])) > Fraction(str(planar2_bounds["d_max"]))


def test_exit_code_is_that_of_the_checks():
    """The bounds are not a verdict: a failing structural check still exits 1, with the bounds shown."""
    run = run_inprocess(["dynamics", "planar2", "--coriolis", PITFALL_C, "--bounds"])
    assert run.code == 1 and run.stderr == "", run.stderr
    assert "✗ fails" in run.stdout and "Certified bounds over q" in run.stdout


def test_prismatic_joint_without_limits_is_one_line(tmp_path):
    text = builtin_path("rp").read_text().replace("limits = [0.2, 1.0]\n", "")
    assert "[0.2, 1.0]" not in text
    path = tmp_path / "nolimits.toml"
    path.write_text(text)
    assert run_inprocess(["dynamics", str(path), "--no-checks"]).code == 0  # only the bounds need the limits
    run = run_inprocess(["dynamics", str(path), "--bounds", "--no-checks"])
    assert "Traceback" not in run.stderr, run.stderr
    assert run.code == 2 and run.stdout == ""
    lines = run.stderr.splitlines()
    assert len(lines) == 1 and lines[0].startswith("lyapkit: error: "), run.stderr
    assert "nolimits.toml" in lines[0] and "joint 2" in lines[0] and "limits" in lines[0]


def test_progress_goes_to_stderr_when_forced(monkeypatch):
    monkeypatch.setenv("LYAPKIT_PROGRESS", "1")
    run = run_inprocess(["dynamics", "planar2", "--bounds", "--no-checks", "--format", "json"])
    assert run.code == 0 and "Traceback" not in run.stderr
    assert "certifying the bounds of planar2" in run.stderr
    assert "bounds" in json.loads(run.stdout)


def test_subprocess(tmp_path):
    run = cli_subprocess([sys.executable, "-m", "lyapkit.cli", "dynamics", "planar2", "--bounds", "--no-checks"],
                         tmp_path)
    assert_ok(run)
    assert set(text_rows(run.stdout)) == set(ROWS)


def test_bound_text_rounds_outward():
    from flint import fmpq

    x = fmpq(197909829, 100000000)  # planar3's k_c: 9 digits
    assert bound_text(x, up=True) == "1.9791" and bound_text(x, up=False) == "1.97909"
    assert bound_text(fmpq(41383, 625000), up=False) == "0.0662128"  # 6 digits: exact
    assert bound_text(fmpq(0), up=True) == "0"
    assert bound_text(fmpq(-1, 3), up=False) == "-0.333334"
    huge = fmpq(10**400 + 1, 3)
    assert Fraction(bound_text(huge, up=True)) >= Fraction(str(huge))


def test_the_norm_proofs_say_the_same_on_a_cached_run(tmp_path, monkeypatch):
    """The sentences naming the bound that decided k_c and k_g are the same on a first run (a search) and a later one
    (a re-check of its cached partition: same leaves, same closeness), so the report is byte-identical; a search cut
    short by its budget says so ('not within 2 %'), and so does its cached re-check."""
    from lyapkit.certify import norms as N

    monkeypatch.setenv("LYAPKIT_CACHE_DIR", str(tmp_path))
    args = ["dynamics", "puma560", "--bounds", "--no-checks", "--format", "json"]
    first = run_inprocess(args)
    again = run_inprocess(args)
    assert_ok(first)
    assert first.stdout == again.stdout
    b = json.loads(first.stdout)["bounds"]
    assert b["k_g"]["proof"].startswith("from a norm search of dg/dq (a partition of ")
    monkeypatch.setattr(N, "NORM_BOXES", 64)  # a budget the planar3 k_c search cannot close in
    monkeypatch.setattr(N, "CORIOLIS_TERMS", 0)  # and no polynomial-matrix search beside it
    robot = lk.load_robot("planar3", symbolic=False)
    k1, how1 = N.coriolis_proof(robot)
    k2, how2 = N.coriolis_proof(lk.load_robot("planar3", symbolic=False))
    assert k1 == k2 and how1 == how2 and "(a partition of " in how1 and "not within 2 %" in how1, how1
