"""Tests of ``lyapkit derive`` (lyapkit/cli.py, lyapkit/report/derive.py).

The command prints the step-by-step closed-loop and Lyapunov derivation of a
controller on a robot (DESIGN.md, "The command line"). Exit codes: 0 holds,
1 a check fails, 2 bad input or usage (one line ``lyapkit: error: ...``
naming the option, never a traceback), 3 inconclusive. The Li-Slotine case is
the lecture's (shared/seeds): V = 1/2 r^T D r + e^T Lambda K_d e and
Vdot = -z^T Q z with Q = [[Lambda (B + K_d) Lambda, Lambda B], [B Lambda, B + K_d]].

As the conventions ask (pyhf ``tests/test_scripts.py``), the main commands are
run both as subprocesses and in-process with click's ``CliRunner``, asserting
the exit code, stdout and an empty stderr. A derive run costs seconds of CPU,
so the subprocesses (8 derivations and a few refusals) are started once per
module, concurrently, while the in-process tests run; in-process results are
cached per module too. Bad input must be refused promptly, before any
derivation. Tests marked 'regression' record library bugs found and fixed: they say
how the command should behave (see their reasons).
"""

from __future__ import annotations

import json
import re
import sys
from concurrent.futures import ThreadPoolExecutor
from fractions import Fraction

import pytest


CLI = [sys.executable, "-m", "lyapkit.cli"]
WORKERS = 2  # the machine is shared: a derive run is CPU-bound
MODES = ("subprocess", "inprocess")

# ---------------------------------------------------------------------------
# running the command line (small helpers in the style of tests/test_cli.py)
# ---------------------------------------------------------------------------


from conftest import cli_subprocess, run_inprocess  # noqa: E402


def run_subprocess(args, cwd):
    """Run ``lyapkit ARGS`` in a fresh interpreter."""
    return cli_subprocess([*CLI, *args], cwd, timeout=180)


def assert_run(run, code):
    """Exit ``code``, something on stdout, nothing on stderr."""
    assert "Traceback" not in run.stderr, run.stderr
    assert run.code == code, (run.code, run.stderr, run.stdout[-2000:])
    assert run.stderr == ""
    assert run.stdout.strip()


def as_json(run):
    assert run.stderr == "", run.stderr
    return json.loads(run.stdout)


def assert_input_error(run, patterns, seconds=10):
    """Exit 2, nothing on stdout, exactly one line ``lyapkit: error: ...`` matching every pattern; fast."""
    assert "Traceback" not in run.stderr, run.stderr
    assert run.code == 2, (run.code, run.stderr, run.stdout[-500:])
    assert run.stdout == ""
    lines = run.stderr.splitlines()
    assert len(lines) == 1 and run.stderr.endswith("\n"), run.stderr
    line = lines[0]
    assert line.startswith("lyapkit: error: "), line
    assert not line.startswith("lyapkit: error: :"), f"the message names nothing: {line}"
    for pattern in patterns:
        assert re.search(pattern, line), f"{pattern!r} not in {line!r}"
    assert run.seconds < seconds, (run.seconds, line)


# ---------------------------------------------------------------------------
# the commands
# ---------------------------------------------------------------------------

LS = ["derive", "li-slotine", "--robot", "planar2"]
JSON = ["--format", "json"]
H = "(-m2*l1*lc2*sin(q2))"  # Spong's h = -m2 l1 lc2 sin(q2)
# a textbook pitfall: the right C qd, but Ddot - 2C is not skew-symmetric
PITFALL_C = f"[[2*{H}*qd2, {H}*qd2], [m2*l1*lc2*sin(q2)*qd1, 0]]"

# run as subprocesses (once per module, concurrently) and in-process ("puma560" as a subprocess only)
HAPPY = {
    "ls-text": LS,
    "ls-json": [*LS, *JSON],
    "ls-numeric": [*LS, "--gain", "Kd=100", "--gain", "Lambda=20", *JSON],
    "ls-r-only": [*LS, "--candidate", "r-only", *JSON],
    "pd-gravity": ["derive", "pd-gravity", "--robot", "planar2", *JSON],
    "computed-torque": ["derive", "computed-torque", "--robot", "planar2", "--gain", "Kp=diag(100, 50)",
                        "--gain", "Kv=20", *JSON],
    "ls-pitfall-C": [*LS, "--coriolis", PITFALL_C, *JSON],
    "puma560": ["derive", "li-slotine", "--robot", "puma560", "--gain", "Kd=50", "--gain", "Lambda=5", *JSON],
}
SUBPROCESS_ONLY = {"puma560"}
# more of the same code paths: in-process only
INPROCESS = {
    "ls-indefinite": [*LS, "--gain", "Kd=diag(50, -1)", "--gain", "Lambda=5", *JSON],
    "ls-noncommuting": [*LS, "--gain", "Kd=[[20, 1], [1, 10]]", "--gain", "Lambda=[[5, 2], [2, 3]]", *JSON],
    "ls-symmetric": [*LS, "--structure", "Kd=symmetric", "--structure", "Lambda=symmetric", *JSON],
    "ls-negative-scalar": [*LS, "--gain", "Kd=-5", *JSON],
    "pd": ["derive", "pd", "--robot", "planar2", *JSON],
    "pd-no-gravity": ["derive", "pd", "--robot", "planar2", "--param", "g=0", *JSON],
    "pd-gravity-text": ["derive", "pd-gravity", "--robot", "planar2"],
    "pd-gravity-pitfall-C": ["derive", "pd-gravity", "--robot", "planar2", "--coriolis", PITFALL_C, *JSON],
    "ls-markdown": [*LS, "--format", "markdown"],
    "ls-latex": [*LS, "--format", "latex"],
}

# bad input: exit 2, nothing on stdout, one line naming the option or thing
BAD = {
    "unknown-controller": (["derive", "lqr", "--robot", "planar2"],
                           [r"unknown controller 'lqr'", r"li-slotine", r"pd-gravity"]),
    "missing-robot": (["derive", "li-slotine"], [r"--robot"]),
    "unknown-robot": (["derive", "li-slotine", "--robot", "no-such-robot"],
                      [r"unknown robot 'no-such-robot'", r"planar2"]),
    "gain-not-of-controller": ([*LS, "--gain", "Kp=1"], [r"--gain Kp", r"no gain 'Kp'", r"Kd, Lambda"]),
    "gain-wrong-shape": ([*LS, "--gain", "Kd=eye(3)"], [r"--gain Kd", r"2x2", r"3x3"]),
    "gain-vector": ([*LS, "--gain", "Kd=[1, 2]"], [r"--gain Kd", r"2x2", r"diag\("]),
    "gain-not-numeric": ([*LS, "--gain", "Kd=abc"], [r"--gain Kd", r"'abc'"]),
    "gain-not-exact": ([*LS, "--gain", "Kd=sqrt(2)"], [r"--gain Kd", r"sqrt\(2\)"]),
    "gain-malformed": ([*LS, "--gain", "Kd=diag(1,"], [r"--gain Kd", r"diag\(1,", r"syntax"]),
    "gain-no-equals": ([*LS, "--gain", "Kd"], [r"--gain", r"NAME=VALUE", r"'Kd'"]),
    "gain-empty-value": ([*LS, "--gain", "Kd="], [r"--gain", r"NAME=VALUE", r"'Kd='"]),
    "gain-twice": ([*LS, "--gain", "Kd=1", "--gain", "Kd=2"], [r"--gain Kd", r"twice"]),
    "structure-unknown-gain": ([*LS, "--structure", "Kp=diagonal"], [r"--structure Kp", r"no gain 'Kp'"]),
    "structure-no-equals": ([*LS, "--structure", "Kd"], [r"--structure", r"NAME=VALUE"]),
    "candidate-unknown": ([*LS, "--candidate", "nope"], [r"--candidate", r"'nope'", r"lecture, r-only"]),
    "candidate-of-other-controller": (["derive", "pd", "--robot", "planar2", "--candidate", "lecture"],
                                      [r"--candidate", r"'lecture'", r"energy"]),
    "trajectory-value": ([*LS, "--trajectory", "circle"], [r"--trajectory", r"'circle'", r"setpoint"]),
    "format-value": ([*LS, "--format", "pdf"], [r"--format", r"'pdf'"]),
    "param-unknown": ([*LS, "--param", "zz=1"], [r"--param zz", r"no parameter 'zz'"]),
    "coriolis-wrong-shape": ([*LS, "--coriolis", "[[1]]"], [r"--coriolis", r"2x2", r"1x1"]),
}
BAD_SUBPROCESS = ("unknown-controller", "missing-robot")

# hostile gain text (decision 5: no eval on input): refused by the safe parser, promptly
HOSTILE = {
    "import": "__import__('os')",
    "dunder-class": "().__class__",
    "lambda": "(lambda: 1)()",
    "open": "open('x')",
    "attribute": "x.real",
    "subscript": "Kd[0]",
    "huge-float-power": "1e999999**1e99999",
    "power-tower": "9**9**9**9",
    "big-power": "2**100000",
    "deep-brackets": "(" * 500 + "1" + ")" * 500,
    "huge-eye": "eye(10**9)",
    "starred": "diag(*[1])",
    "unknown-function": "f(1)",
    "20000-chars": "1+" * 9999 + "11",
}
HOSTILE_SUBPROCESS = ("import", "power-tower", "deep-brackets", "20000-chars")


def _hostile_args(text):
    return [*LS, "--gain", f"Kd={text}"]


@pytest.fixture(scope="module", autouse=True)
def subprocess_runs(tmp_path_factory):
    """Start every subprocess once, concurrently (refusals first); tests wait for their own result."""
    cwd = tmp_path_factory.mktemp("cwd-derive")
    table = {**{f"bad:{k}": BAD[k][0] for k in BAD_SUBPROCESS},
             **{f"hostile:{k}": _hostile_args(HOSTILE[k]) for k in HOSTILE_SUBPROCESS},
             **HAPPY}
    pool = ThreadPoolExecutor(WORKERS)
    futures = {key: pool.submit(run_subprocess, args, cwd) for key, args in table.items()}
    yield futures, cwd
    pool.shutdown(wait=True, cancel_futures=True)


_INPROCESS_CACHE: dict = {}


def inprocess(key):
    """The in-process run of HAPPY[key] or INPROCESS[key], computed once per module."""
    if key not in _INPROCESS_CACHE:
        _INPROCESS_CACHE[key] = run_inprocess({**HAPPY, **INPROCESS}[key])
    return _INPROCESS_CACHE[key]


def subproc(subprocess_runs, key):
    return subprocess_runs[0][key].result()


@pytest.fixture(params=MODES)
def cli(request, subprocess_runs):
    """``cli(key)``: the run of ``HAPPY[key]``, as a subprocess or in-process."""
    if request.param == "subprocess":
        return lambda key: subproc(subprocess_runs, key)

    def run(key):
        assert key not in SUBPROCESS_ONLY, key
        return inprocess(key)
    return run


def steps(data, part=None):
    return [s for s in data["steps"] if part is None or s["part"] == part]


def step(data, prefix):
    """The one step whose justification starts with ``prefix``."""
    found = [s for s in data["steps"] if s["justification"].startswith(prefix)]
    assert len(found) == 1, [s["justification"] for s in data["steps"]]
    return found[0]


def fractions(rows):
    return [[Fraction(x) for x in row] for row in rows]


def quadratic(M, z):
    return sum(z[i] * M[i][j] * z[j] for i in range(len(z)) for j in range(len(z)))


STEP_KEYS = {"lhs", "expr", "latex", "justification", "assumptions", "kind", "verdict", "detail",
             "counterexample", "part"}
TOP_KEYS = {"controller", "robot", "n", "trajectory", "candidate", "gains", "law", "error_dynamics", "steps", "V",
            "Vdot", "Q", "Q_robot", "P_L", "conditions", "assumptions", "hypotheses", "theorem", "verdict",
            "task", "environment", "target"}

# ---------------------------------------------------------------------------
# 1. Li-Slotine on planar2: the lecture's argument, symbolic diagonal gains
# ---------------------------------------------------------------------------


def test_li_slotine_text(cli):
    run = cli("ls-text")
    assert_run(run, 0)
    out = run.stdout
    assert "Derivation: li-slotine on planar2" in out
    assert "Lyapunov's direct method" in out
    assert "✓ holds" in out and "✗" not in out
    assert "Verdict: ✓ holds." in out
    # the Q block matrix, pretty-printed: Q = [[Lambda (B + K_d) Lambda, Lambda B], [B Lambda, B + K_d]]
    assert re.search(r"^\s*Q = ⎢", out, re.M), out
    assert "Λ⋅(B + K_d)⋅Λ" in out and "B⋅Λ" in out and "Λ⋅B" in out
    assert "Error dynamics: D rdot + (C + B + K_d) r = 0." in out


def test_li_slotine_json(cli):
    run = cli("ls-json")
    assert_run(run, 0)
    data = as_json(run)
    assert set(data) == TOP_KEYS
    assert (data["controller"], data["robot"], data["n"]) == ("li-slotine", "planar2", 2)
    assert data["trajectory"] == "tracking" and data["candidate"] == "lecture"
    assert data["verdict"] == "holds"
    for s in data["steps"]:
        assert set(s) == STEP_KEYS, s
        assert s["verdict"] in ("given", "holds"), s
        assert s["part"] in ("closed_loop", "lyapunov")
    # each part opens with a given expression and checks the rest
    for part in ("closed_loop", "lyapunov"):
        kinds = [s["kind"] for s in steps(data, part)]
        assert kinds[0] == "given" and "given" not in kinds[1:], kinds
        assert all("robot planar2" in s["detail"] for s in steps(data, part)[1:])
    assert "Lambda*(B + K_d)*Lambda" in data["Q"]
    assert data["V"] == steps(data, "lyapunov")[0]["expr"] and data["Vdot"] == steps(data, "lyapunov")[-1]["expr"]
    assert data["error_dynamics"] == "D rdot + (C + B + K_d) r = 0"
    # symbolic diagonal gains; planar2 has no friction, so Q on the robot is diag(kd Lambda^2, kd)
    assert data["gains"]["Kd"] == {"structure": "diagonal", "numeric": False, "value": "[[kd1, 0], [0, kd2]]"}
    assert data["gains"]["Lambda"]["structure"] == "diagonal" and not data["gains"]["Lambda"]["numeric"]
    assert data["Q_robot"] == [["kd1*lambda1**2", "0", "0", "0"], ["0", "kd2*lambda2**2", "0", "0"],
                               ["0", "0", "kd1", "0"], ["0", "0", "0", "kd2"]]
    assert data["P_L"] is None
    assert data["conditions"] and all(c["verdict"] == "holds" for c in data["conditions"])
    th = data["theorem"]
    assert th["name"] == "Lyapunov's direct method" and th["verdict"] == "holds"
    assert "LaSalle" in th["statement"]  # "no LaSalle argument needed"
    assumptions = " | ".join(data["assumptions"])
    assert "skew-symmetric" in assumptions
    assert "Lambda Kd = Kd Lambda" in data["assumptions"]
    assert data["hypotheses"] == []  # diagonal gains commute: nothing assumed beyond the structure
    skew = step(data, "skew-symmetry")
    assert any("skew-symmetric" in a for a in skew["assumptions"])


# ---------------------------------------------------------------------------
# 2-5. numeric, indefinite, non-commuting and symmetric symbolic gains
# ---------------------------------------------------------------------------


def test_li_slotine_numeric_gains(cli):
    """Kd = 100 I, Lambda = 20 I, B = 0: Q = diag(Lambda^2 Kd, Kd) = diag(40000, 40000, 100, 100)."""
    run = cli("ls-numeric")
    assert_run(run, 0)
    data = as_json(run)
    assert data["verdict"] == "holds"
    assert data["Q_robot"] == [["40000", "0", "0", "0"], ["0", "40000", "0", "0"],
                               ["0", "0", "100", "0"], ["0", "0", "0", "100"]]
    assert data["gains"]["Kd"] == {"structure": "scalar", "numeric": True, "value": "[[100, 0], [0, 100]]"}
    assert data["gains"]["Lambda"]["value"] == "[[20, 0], [0, 20]]"
    q = [c for c in data["conditions"] if c["name"] == "Q > 0"]
    assert len(q) == 1 and q[0]["verdict"] == "holds" and q[0]["method"] == "exact LDL^T"
    assert all(c["verdict"] == "holds" for c in data["conditions"])
    assert data["theorem"]["verdict"] == "holds"


def test_li_slotine_indefinite_gain_fails_with_a_counterexample():
    """Kd = diag(50, -1): a condition fails, and its counterexample z really gives z^T Q z <= 0."""
    run = inprocess("ls-indefinite")
    assert_run(run, 1)
    data = as_json(run)
    assert data["verdict"] == "fails" and data["theorem"]["verdict"] == "fails"
    assert all(s["verdict"] in ("given", "holds") for s in data["steps"])  # the algebra is fine; the gains are not
    failing = [c for c in data["conditions"] if c["verdict"] == "fails"]
    assert failing
    q = [c for c in failing if c["name"] == "Q > 0"]
    assert len(q) == 1
    z = [Fraction(x) for x in q[0]["counterexample"]["z"]]
    assert any(z) and quadratic(fractions(data["Q_robot"]), z) <= 0
    assert fractions(data["Q_robot"]) == [[25 * 50, 0, 0, 0], [0, -25, 0, 0], [0, 0, 50, 0], [0, 0, 0, -1]]


def test_li_slotine_noncommuting_gains_fail_the_product_rule():
    """Symmetric Kd and Lambda with Lambda Kd != Kd Lambda: d/dt(e^T Lambda Kd e) != 2 e^T Lambda Kd edot."""
    run = inprocess("ls-noncommuting")
    assert_run(run, 1)
    data = as_json(run)
    assert data["verdict"] == "fails"
    assert data["gains"]["Kd"]["structure"] == "symmetric" and data["gains"]["Lambda"]["structure"] == "symmetric"
    product_rule = step(data, "product rule")
    assert product_rule["kind"] == "dt" and product_rule["verdict"] == "fails"
    assert "Lambda Kd = Kd Lambda" in product_rule["assumptions"]
    assert product_rule["counterexample"] is not None
    assert [s["justification"] for s in data["steps"] if s["verdict"] == "fails"] == [product_rule["justification"]]
    # the Schur-complement condition of V sees the same thing: Lambda Kd is not symmetric
    lk = [c for c in data["conditions"] if c["name"].startswith("Lambda K_d")]
    assert len(lk) == 1 and lk[0]["verdict"] == "fails"
    assert data["theorem"]["verdict"] == "fails"


def test_li_slotine_symmetric_symbolic_gains_state_the_commutation_hypothesis():
    run = inprocess("ls-symmetric")
    assert "Traceback" not in run.stderr and run.stderr == ""
    assert run.code in (1, 3), run.code  # see the xfail test below for which one
    data = as_json(run)
    assert data["gains"]["Kd"]["structure"] == "symmetric" and not data["gains"]["Kd"]["numeric"]
    assert any("Lambda Kd = Kd Lambda" in h for h in data["hypotheses"]), data["hypotheses"]
    assert step(data, "product rule")["verdict"] == "holds"  # under the stated hypothesis
    q = [c for c in data["conditions"] if c["name"] == "Q > 0"]
    assert len(q) == 1 and q[0]["verdict"] == "inconclusive"  # coupled symbols: not decided


# regression (fixed library bug):  derive li-slotine --robot planar2 --structure Kd=symmetric --structure Lambda=symmetric exits 1 ('fails'): the condition 'Lambda K_d ... > 0' fails with 'not symmetric: the gains do not commute' and no counterexample, although the same run lists 'Lambda Kd = Kd Lambda' as an assumed hypothesis (und
def test_li_slotine_symmetric_symbolic_gains_are_inconclusive_not_refuted():
    run = inprocess("ls-symmetric")
    data = as_json(run)
    for c in data["conditions"]:
        assert c["verdict"] != "fails" or c.get("counterexample"), c  # decision 2: fails only with numbers
    assert data["verdict"] == "inconclusive"
    assert run.code == 3


# regression (fixed library bug):  derive li-slotine --robot planar2 --gain Kd=-5 exits 3 ('inconclusive'): the condition 'Q joint 1: leading minor 1 -5*lambda1**2 > 0' is reported as 'sign not implied by the gain signs alone' and 'Lambda K_d > 0' as 'symbolic coupled gains', though -5 lambda1^2 < 0 for every lambda1 > 0 (analysis._
def test_li_slotine_negative_numeric_gain_with_symbolic_lambda_fails():
    run = inprocess("ls-negative-scalar")
    assert "Traceback" not in run.stderr and run.stderr == ""
    data = as_json(run)
    assert any(c["verdict"] == "fails" for c in data["conditions"]), data["conditions"]
    assert data["verdict"] == "fails"
    assert run.code == 1


# ---------------------------------------------------------------------------
# 6. set-point controllers: LaSalle, with and without gravity compensation
# ---------------------------------------------------------------------------


def test_pd_gravity_lasalle(cli):
    run = cli("pd-gravity")
    assert_run(run, 0)
    data = as_json(run)
    assert data["controller"] == "pd-gravity" and data["trajectory"] == "setpoint" and data["candidate"] == "energy"
    assert data["verdict"] == "holds"
    assert all(s["verdict"] in ("given", "holds") for s in data["steps"])
    th = data["theorem"]
    assert th["name"] == "LaSalle's invariance principle" and th["verdict"] == "holds"
    assert th["invariant_verdict"] == "holds"
    assert "e = 0" in th["invariant_set"] and "{e = 0, qdot = 0}" in th["invariant_set"]
    # Vdot = -qdot^T (B + K_d) qdot: only semidefinite in z = (e, edot)
    assert data["Q_robot"] == [["0", "0", "0", "0"], ["0", "0", "0", "0"], ["0", "0", "kd1", "0"],
                               ["0", "0", "0", "kd2"]]


def test_pd_gravity_text_names_the_invariant_set():
    run = inprocess("pd-gravity-text")
    assert_run(run, 0)
    flat = " ".join(run.stdout.split())
    assert "Theorem: LaSalle's invariance principle." in flat
    assert "Invariant set:" in flat and "{e = 0, qdot = 0}" in flat
    assert "Verdict: ✓ holds." in flat


def test_pd_without_gravity_compensation_fails_lasalle():
    """qdot = 0 leaves K_p e + g(q) = 0: the loop settles where gravity balances the spring, not at q_d."""
    run = inprocess("pd")
    assert_run(run, 1)
    data = as_json(run)
    assert data["verdict"] == "fails"
    assert all(s["verdict"] in ("given", "holds") for s in data["steps"])  # the algebra holds
    th = data["theorem"]
    assert th["name"] == "LaSalle's invariance principle"
    assert th["invariant_verdict"] == "fails" and th["verdict"] == "fails"
    assert "q_d is not even an equilibrium" in th["invariant_set"]
    assert "cos(q1 + q2)" in th["invariant_set"]  # the gravity residual


# regression (fixed library bug):  derive pd --robot planar2 --param g=0 ignores the override for a symbolic model: the invariant set is still 'K_p e + [g*l1*m2*cos(q1) + ...]^T = 0 ... (shifted by gravity)' with the symbol g, theorem invariant_verdict 'fails', exit 1. With g = 0, qdot = 0 forces K_p e = 0, so e = 0
def test_pd_with_zero_gravity_uses_the_override():
    run = inprocess("pd-no-gravity")
    assert "Traceback" not in run.stderr and run.stderr == ""
    data = as_json(run)
    th = data["theorem"]
    assert "g*" not in th["invariant_set"], th["invariant_set"]
    assert th["invariant_verdict"] == "holds"
    assert run.code != 1


# regression (fixed library bug):  derive pd --robot planar2 --param g=0: PD without gravity compensation converges to q_d when g = 0, so the verdict should be holds (exit 0). Besides the ignored override (see the previous test), the condition 'V positive definite about the equilibrium' is always inconclusive ('needs K_p > k_g'), ev
def test_pd_with_zero_gravity_holds():
    run = inprocess("pd-no-gravity")
    assert_run(run, 0)
    data = as_json(run)
    assert data["verdict"] == "holds"
    assert data["theorem"]["invariant_verdict"] == "holds"


# ---------------------------------------------------------------------------
# 7. a candidate with Vdot <= 0 only, on a tracking loop: inconclusive
# ---------------------------------------------------------------------------


def test_r_only_candidate_is_inconclusive(cli):
    run = cli("ls-r-only")
    assert_run(run, 3)
    data = as_json(run)
    assert data["candidate"] == "r-only" and data["trajectory"] == "tracking"
    assert data["verdict"] == "inconclusive"
    assert all(s["verdict"] in ("given", "holds") for s in data["steps"])  # the steps hold; the theorem is missing
    th = data["theorem"]
    assert "Barbalat" in th["name"] and th["verdict"] == "inconclusive"
    assert re.search(r"LaSalle.{0,40} does not apply", th["statement"]), th["statement"]
    assert data["Q"] is None


# ---------------------------------------------------------------------------
# 8. computed torque: P_L from the Lyapunov equation, exactly
# ---------------------------------------------------------------------------


def test_computed_torque_lyapunov_matrix(cli):
    run = cli("computed-torque")
    assert_run(run, 0)
    data = as_json(run)
    assert data["verdict"] == "holds" and data["theorem"]["name"] == "Lyapunov's direct method"
    assert data["P_L"] is not None
    P = fractions(data["P_L"])
    n = 2
    Kp, Kv = [Fraction(100), Fraction(50)], Fraction(20)
    # A = [[0, I], [-Kp, -Kv]] in z = (e, edot); check A^T P + P A = -I entry by entry
    A = [[Fraction(0)] * 4 for _ in range(4)]
    for i in range(n):
        A[i][n + i] = Fraction(1)
        A[n + i][i] = -Kp[i]
        A[n + i][n + i] = -Kv
    for i in range(4):
        assert P[i] == [P[j][i] for j in range(4)]  # symmetric
        for j in range(4):
            lhs = sum(A[k][i] * P[k][j] + P[i][k] * A[k][j] for k in range(4))
            assert lhs == (-1 if i == j else 0), (i, j, lhs)
    assert P[0][0] > 0 and P[0][0] * P[2][2] - P[0][2] ** 2 > 0  # leading minors of joint 1
    names = {c["name"]: c["verdict"] for c in data["conditions"]}
    assert names.get("P_L > 0") == "holds"
    assert names.get("A^T P_L + P_L A = -Q_L (Q_L = I)") == "holds"


# ---------------------------------------------------------------------------
# 9. a hand-derived C that is not skew-symmetric
# ---------------------------------------------------------------------------


def test_pitfall_coriolis_breaks_li_slotine(cli):
    run = cli("ls-pitfall-C")
    assert_run(run, 1)
    data = as_json(run)
    assert data["verdict"] == "fails"
    skew = step(data, "skew-symmetry")
    assert skew["verdict"] == "fails" and "robot planar2" in skew["detail"]
    assert skew["counterexample"] is not None
    failing = [s["justification"] for s in data["steps"] if s["verdict"] == "fails"]
    assert failing == [skew["justification"]]


def test_pitfall_coriolis_keeps_pd_gravity():
    """The same C has the right C qdot, and PD + gravity only needs qdot^T (Ddot - 2C) qdot = 0."""
    run = inprocess("pd-gravity-pitfall-C")
    assert_run(run, 0)
    data = as_json(run)
    assert data["verdict"] == "holds" and data["theorem"]["name"] == "LaSalle's invariance principle"
    assert step(data, "energy identity")["verdict"] == "holds"


# ---------------------------------------------------------------------------
# 10. a six-joint robot (subprocess only)
# ---------------------------------------------------------------------------


def test_puma560_li_slotine(subprocess_runs):
    """Kd = 50 I, Lambda = 5 I on the numeric PUMA 560 (Corke's parameters, with friction and rotor inertia)."""
    run = subproc(subprocess_runs, "puma560")
    assert_run(run, 0)
    data = as_json(run)
    assert data["robot"] == "puma560" and data["n"] == 6
    assert data["verdict"] == "holds" and data["theorem"]["verdict"] == "holds"
    assert all(s["verdict"] in ("given", "holds") for s in data["steps"])
    Q = fractions(data["Q_robot"])
    assert len(Q) == 12 and all(len(row) == 12 for row in Q)
    assert all(Q[i][j] == Q[j][i] for i in range(12) for j in range(12))
    assert all(Q[i][i] > 0 for i in range(12))
    # Q = [[Lambda (B + Kd) Lambda, Lambda B], [B Lambda, B + Kd]] with Lambda = 5 I, Kd = 50 I, B = diag(b_i) > 0
    b = [Q[6 + i][6 + i] - 50 for i in range(6)]
    assert all(x > 0 for x in b)  # the reflected motor friction
    for i in range(6):
        assert Q[i][i] == 25 * (b[i] + 50) and Q[i][6 + i] == Q[6 + i][i] == 5 * b[i]
        assert all(Q[i][j] == 0 for j in range(12) if j not in (i, 6 + i))


# ---------------------------------------------------------------------------
# 11. document formats
# ---------------------------------------------------------------------------


def test_markdown():
    run = inprocess("ls-markdown")
    assert_run(run, 0)
    assert run.stdout.startswith("# Derivation: li-slotine on planar2")
    assert run.stdout.count("$$") >= 2 and run.stdout.count("$$") % 2 == 0
    assert r"\Lambda" in run.stdout and "Lyapunov's direct method" in run.stdout


def test_latex():
    run = inprocess("ls-latex")
    assert_run(run, 0)
    assert r"\begin{document}" in run.stdout and run.stdout.rstrip().endswith(r"\end{document}")
    assert r"\Lambda" in run.stdout


# ---------------------------------------------------------------------------
# 12. bad input: exit 2, nothing on stdout, one line naming the option, promptly
# ---------------------------------------------------------------------------


def _bad_cases():
    return [pytest.param(mode, key, id=f"{key}-{mode}") for key in BAD
            for mode in (MODES if key in BAD_SUBPROCESS else ("inprocess",))]


@pytest.mark.parametrize("mode, key", _bad_cases())
def test_bad_input(mode, key, subprocess_runs):
    args, patterns = BAD[key]
    run = subproc(subprocess_runs, f"bad:{key}") if mode == "subprocess" else run_inprocess(args)
    assert_input_error(run, patterns)


def test_unknown_structure_is_refused():
    run = run_inprocess([*LS, "--structure", "Kd=banana"])
    assert_input_error(run, [r"Kd", r"'banana'", r"scalar, diagonal, symmetric, full"])


# regression (fixed library bug):  derive li-slotine --robot planar2 --structure Kd=banana says 'lyapkit: error: gain Kd: unknown structure 'banana' ...', which does not name the option --structure (gains.symbolic_gain's message)
def test_unknown_structure_names_the_option():
    run = run_inprocess([*LS, "--structure", "Kd=banana"])
    assert_input_error(run, [r"--structure Kd", r"'banana'"])


# regression (fixed library bug):  derive li-slotine --robot planar2 --gain Kd=1 --gain K_d=2: the same gain under its two names is accepted (exit 0, one value silently wins); cli.derive checks 'given twice' on the raw name only
def test_gain_twice_under_its_two_names():
    assert_input_error(run_inprocess([*LS, "--gain", "Kd=1", "--gain", "K_d=2"]), [r"--gain", r"twice"])


# regression (fixed library bug):  derive li-slotine --robot planar2 --structure Kd=symmetric --structure Kd=full: accepted, the last one silently wins (exit 1 from the analysis); --gain and --at refuse a repeated name with 'given twice'
def test_structure_twice():
    run = run_inprocess([*LS, "--structure", "Kd=symmetric", "--structure", "Kd=full"])
    assert_input_error(run, [r"--structure Kd", r"twice"])


def _hostile_cases():
    return [pytest.param(mode, key, id=f"{key}-{mode}") for key in HOSTILE
            for mode in (MODES if key in HOSTILE_SUBPROCESS else ("inprocess",))]


@pytest.mark.parametrize("mode, key", _hostile_cases())
def test_hostile_gain_is_refused_promptly(mode, key, subprocess_runs):
    """Decision 5: the safe parser refuses these before building anything, in well under 5 s."""
    text = HOSTILE[key]
    if mode == "subprocess":
        run = subproc(subprocess_runs, f"hostile:{key}")
    else:
        run = run_inprocess(_hostile_args(text))
    assert_input_error(run, [r"^lyapkit: error: --gain Kd: "], seconds=5)
    assert len(run.stderr) < 400  # the message quotes at most a short piece of the text


def test_refusals_write_no_files(subprocess_runs):
    """open('x') and friends never run; the subprocesses leave their working directory empty."""
    futures, cwd = subprocess_runs
    for f in futures.values():
        f.result()
    assert sorted(p.name for p in cwd.iterdir()) == []
