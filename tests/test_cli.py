"""Tests of the ``lyapkit`` command line (lyapkit/cli.py).

The main behaviours are checked twice, as the conventions ask (pyhf
``tests/test_scripts.py``): in-process with click's ``CliRunner`` and as a
real subprocess (``python -m lyapkit.cli``), asserting the exit code, stdout
and stderr. Exit codes (DESIGN.md, "The command line"): 0 all checks hold,
1 a check fails, 2 bad input or usage (one line ``lyapkit: error: ...``
naming the file, field or option, never a traceback), 3 inconclusive.

Subprocesses cost about a second each (mostly importing sympy), so every
table of commands is run concurrently once per module by a fixture, and the
tests look their results up. Variants that take the same code path run
in-process only; the xfail tests record library bugs (see their reasons).
"""

from __future__ import annotations

import json
import os
import re
import sys
import time
from concurrent.futures import ThreadPoolExecutor
from fractions import Fraction
from pathlib import Path

import numpy as np
import pytest

import lyapkit

ROBOTS_DIR = Path(lyapkit.__file__).parent / "models" / "robots"
CLI = [sys.executable, "-m", "lyapkit.cli"]
WORKERS = min(8, (os.cpu_count() or 2) + 1)
BUILTINS = {"one-dof": 1, "planar2": 2, "planar3": 3, "rp": 2, "puma560": 6, "stewart": 6}
MODES = ("subprocess", "inprocess")

# ---------------------------------------------------------------------------
# running the command line
# ---------------------------------------------------------------------------


from conftest import cli_subprocess, run_inprocess  # noqa: E402


def run_subprocess(args, cwd, argv0=None):
    """Run the command line in a fresh interpreter."""
    return cli_subprocess([*(argv0 or CLI), *args], cwd, timeout=120)


def expand(args, inputs):
    """Replace ``@name`` arguments by the path of the input file ``name``."""
    return [str(inputs[a[1:]]) if a.startswith("@") else a for a in args]


def run_pool(table, inputs, cwd):
    """Run every command of ``table`` (id -> args) as a subprocess, concurrently."""
    with ThreadPoolExecutor(WORKERS) as pool:
        futures = {key: pool.submit(run_subprocess, expand(args, inputs), cwd) for key, args in table.items()}
        return {key: f.result() for key, f in futures.items()}


def assert_ok(run, code=0):
    assert "Traceback" not in run.stderr, run.stderr
    assert run.code == code, (run.code, run.stderr)
    assert run.stderr == ""
    assert run.stdout.strip()


def assert_input_error(run, patterns):
    """Exit 2, nothing on stdout, exactly one line ``lyapkit: error: ...`` matching every pattern."""
    assert "Traceback" not in run.stderr, run.stderr
    assert run.code == 2, (run.code, run.stderr)
    assert run.stdout == ""
    lines = run.stderr.splitlines()
    assert len(lines) == 1, run.stderr
    line = lines[0]
    assert line.startswith("lyapkit: error: "), line
    assert not line.startswith("lyapkit: error: :"), f"the message names nothing: {line}"
    for pattern in patterns:
        assert re.search(pattern, line), f"{pattern!r} not in {line!r}"


# ---------------------------------------------------------------------------
# input files
# ---------------------------------------------------------------------------

PLANAR2_TOML = (ROBOTS_DIR / "planar2.toml").read_text(encoding="utf-8")


def _edit(text, old, new, count=1):
    assert old in text, f"planar2.toml no longer contains {old!r}"
    return text.replace(old, new, count)


PENDULUM_URDF = """<robot name="pendulum">
  <link name="base"/>
  <link name="arm">
    <inertial><origin xyz="0 0 -0.5"/><mass value="{mass}"/>
      <inertia ixx="0.1" ixy="0" ixz="0" iyy="0.1" iyz="0" izz="0.1"/></inertial>
  </link>
  <joint name="hinge" type="{type}"><parent link="base"/><child link="arm"/><axis xyz="0 1 0"/></joint>
</robot>
"""

BILLION_LAUGHS = """<?xml version="1.0"?>
<!DOCTYPE lolz [
 <!ENTITY lol "lol">
{entities}
]>
<robot name="&lol9;"><link name="base"/></robot>
""".format(entities="\n".join(
    f' <!ENTITY lol{i} "{("&lol" + (str(i - 1) if i > 1 else "") + ";") * 10}">' for i in range(1, 10)))


def write_inputs(d: Path) -> dict:
    toml = {
        "heavy2.toml": _edit(_edit(PLANAR2_TOML, 'name = "planar2"', 'name = "heavy2"'), "m2 = 1\n", "m2 = 2\n"),
        "syntax.toml": 'name = "broken"\n[[joint]\ntype = "revolute"\n',
        "spherical.toml": _edit(PLANAR2_TOML, 'type = "revolute"', 'type = "spherical"'),
        "negative_mass.toml": _edit(PLANAR2_TOML, 'mass = "m1"', "mass = -1"),
        "indefinite.toml": _edit(PLANAR2_TOML, 'inertia = [0, 0, "I1"]', "inertia = [1, 1, -2]"),
        "unknown_field.toml": _edit(PLANAR2_TOML, 'mass = "m1"', 'mass = "m1"\ncolour = "red"'),
        "forbidden.toml": _edit(PLANAR2_TOML, 'mass = "m1"', "mass = \"__import__('os')\""),
        "bool_param.toml": _edit(PLANAR2_TOML, "m1 = 1\n", "m1 = true\n"),
        "inf_param.toml": _edit(PLANAR2_TOML, "m1 = 1\n", "m1 = inf\n"),
        "nan_param.toml": _edit(PLANAR2_TOML, "m1 = 1\n", "m1 = nan\n"),
        "huge_param.toml": _edit(PLANAR2_TOML, "m1 = 1\n", "m1 = 1e400\n"),
        "binary.toml": None,
    }
    urdf = {
        "pendulum.urdf": PENDULUM_URDF.format(mass="2", type="continuous"),
        "malformed.urdf": '<robot name="x"><link name="base"></robot>',
        "floating.urdf": PENDULUM_URDF.format(mass="2", type="floating"),
        "negative_mass.urdf": PENDULUM_URDF.format(mass="-1", type="revolute"),
        "indefinite.urdf": PENDULUM_URDF.format(mass="2", type="revolute").replace('ixx="0.1"', 'ixx="-5"'),
        "bomb.urdf": BILLION_LAUGHS,
    }
    paths = {}
    for name, text in {**toml, **urdf}.items():
        paths[name] = d / name
        if text is None:
            paths[name].write_bytes(b"\xff\xfe\x00bad")
        else:
            paths[name].write_text(text, encoding="utf-8")
    paths["robot.yaml"] = d / "robot.yaml"
    paths["robot.yaml"].write_text(PLANAR2_TOML, encoding="utf-8")
    paths["dir.toml"] = d / "dir.toml"
    paths["dir.toml"].mkdir()
    paths["missing.toml"] = d / "missing.toml"
    paths["missing.urdf"] = d / "missing.urdf"
    return paths


@pytest.fixture(scope="module")
def inputs(tmp_path_factory):
    return write_inputs(tmp_path_factory.mktemp("inputs"))


# ---------------------------------------------------------------------------
# happy paths
# ---------------------------------------------------------------------------

Q, QD = (0.3, 0.7), (0.5, -0.4)
AT = ["--at", "q=0.3,0.7", "--at", "qd=0.5,-0.4"]
PUMA_Q = "q=0.1,0.2,0.3,0.4,0.5,0.6"
H = "(-m2*l1*lc2*sin(q2))"  # Spong's h = -m2 l1 lc2 sin(q2)
PITFALL_C = f"[[2*{H}*qd2, {H}*qd2], [-{H}*qd1, 0]]"  # right C qd, not skew-symmetric
CHRISTOFFEL_C = f"[[{H}*qd2, {H}*qd2 + {H}*qd1], [-{H}*qd1, 0]]"  # Spong (6.4): the Christoffel C

# run both in-process and as subprocesses
HAPPY = {
    "robots": ["robots"],
    "robots-json": ["robots", "--format", "json"],
    "planar2": ["dynamics", "planar2"],
    "planar2-json": ["dynamics", "planar2", "--format", "json"],
    "planar2-at": ["dynamics", "planar2", *AT, "--format", "json"],
    "planar2-markdown": ["dynamics", "planar2", "--format", "markdown"],
    "planar2-latex": ["dynamics", "planar2", "--format", "latex"],
    "puma560-json": ["dynamics", "puma560", "--at", PUMA_Q, "--format", "json"],
    "puma560-no-rotor": ["dynamics", "puma560", "--no-rotor-inertia", "--at", PUMA_Q, "--no-checks",
                         "--format", "json"],
    "toml-file": ["dynamics", "@heavy2.toml", *AT, "--format", "json"],
    "param": ["dynamics", "planar2", "--param", "m1=2.5", *AT, "--format", "json"],
    "pitfall-json": ["dynamics", "planar2", "--coriolis", PITFALL_C, "--format", "json"],
}
# more of the same code paths: in-process only, to keep the number of subprocesses down
HAPPY_INPROCESS = {
    "urdf-file": ["dynamics", "@pendulum.urdf", "--format", "json"],
    "pitfall-text": ["dynamics", "planar2", "--coriolis", PITFALL_C],
    "christoffel-json": ["dynamics", "planar2", "--coriolis", CHRISTOFFEL_C, "--format", "json"],
}


@pytest.fixture(scope="module")
def happy_runs(inputs, tmp_path_factory):
    return run_pool(HAPPY, inputs, tmp_path_factory.mktemp("cwd-happy"))


@pytest.fixture(params=MODES)
def cli(request, happy_runs, inputs):
    """``cli(key)``: the run of ``HAPPY[key]``, as a subprocess or in-process."""
    if request.param == "subprocess":
        return happy_runs.__getitem__
    return lambda key: run_inprocess(expand(HAPPY[key], inputs))


@pytest.fixture
def cli_inprocess(inputs):
    return lambda key: run_inprocess(expand(HAPPY_INPROCESS[key], inputs))


def as_json(run):
    assert run.stderr == "", run.stderr
    return json.loads(run.stdout)


def check(data, prefix, given=None):
    """The check whose name starts with ``prefix`` (with or without the "[given C]" tag)."""
    found = [c for c in data["checks"] if c["name"].startswith(prefix)
             and (given is None or ("[given C]" in c["name"]) == given)]
    assert len(found) == 1, [c["name"] for c in data["checks"]]
    return found[0]


def spong_planar2(q, qd, m1=1.0, m2=1.0, l1=1.0, lc1=0.5, lc2=0.5, I1=1 / 12, I2=1 / 12, g=9.81):
    """D, C, g of the planar elbow, Spong, Hutchinson & Vidyasagar, Robot Modeling and Control,
    2nd ed. (2020), section 6.4 (the defaults of planar2.toml)."""
    q1, q2 = q
    c2 = np.cos(q2)
    d11 = m1 * lc1**2 + m2 * (l1**2 + lc2**2 + 2 * l1 * lc2 * c2) + I1 + I2
    d12 = m2 * (lc2**2 + l1 * lc2 * c2) + I2
    d22 = m2 * lc2**2 + I2
    h = -m2 * l1 * lc2 * np.sin(q2)
    C = np.array([[h * qd[1], h * qd[1] + h * qd[0]], [-h * qd[0], 0.0]])
    grav = np.array([(m1 * lc1 + m2 * l1) * g * np.cos(q1) + m2 * lc2 * g * np.cos(q1 + q2),
                     m2 * lc2 * g * np.cos(q1 + q2)])
    return np.array([[d11, d12], [d12, d22]]), C, grav


def test_robots_text_lists_builtins(cli):
    run = cli("robots")
    assert_ok(run)
    for name in BUILTINS:
        assert re.search(rf"^\s*{re.escape(name)}\s", run.stdout, re.M), name


def test_robots_json_lists_builtins(cli):
    run = cli("robots-json")
    assert_ok(run)
    data = as_json(run)
    assert {r["name"]: r["n"] for r in data["robots"]} == BUILTINS
    for r in data["robots"]:
        assert len(r["joints"]) == r["n"] and set(r["joints"]) <= {"R", "P"}
        assert r["description"]


def test_console_script(tmp_path):
    script = Path(sys.executable).with_name("lyapkit")
    if not script.is_file():
        pytest.skip("no lyapkit console script next to sys.executable")
    run = run_subprocess(["robots", "--format", "json"], tmp_path, argv0=[str(script)])
    assert_ok(run)
    assert {r["name"] for r in json.loads(run.stdout)["robots"]} == set(BUILTINS)


def test_dynamics_planar2_text(cli):
    run = cli("planar2")
    assert_ok(run)
    assert "D(q)" in run.stdout
    assert "C(q, qd)" in run.stdout and "g(q)" in run.stdout
    assert "✓ holds" in run.stdout
    assert "fails" not in run.stdout


def test_dynamics_planar2_json(cli):
    run = cli("planar2-json")
    assert_ok(run)
    data = as_json(run)
    assert {"robot", "n", "joints", "params", "D", "C", "g", "Cqd", "checks", "verdict"} <= set(data)
    assert data["robot"] == "planar2" and data["n"] == 2 and len(data["joints"]) == 2
    # symbolic (n <= 3): expressions as strings, in the parameters of planar2.toml
    assert all(isinstance(e, str) for row in data["D"] for e in row)
    assert all(isinstance(e, str) for e in data["g"] + data["Cqd"])
    assert "cos(q2)" in data["D"][0][0] and "m2" in data["D"][0][0]
    assert data["params"]["lc1"] == 0.5 and data["params"]["g"] == 9.81
    assert len(data["checks"]) >= 5
    for c in data["checks"]:
        assert set(c) >= {"name", "verdict", "detail", "method"}
        assert c["verdict"] == "holds", c
    assert data["verdict"] == "holds"


def test_dynamics_at_state_is_numeric(cli):
    """--at: numbers, equal to Spong's closed forms; D symmetric positive definite; Cqd = C qd."""
    run = cli("planar2-at")
    assert_ok(run)
    data = as_json(run)
    D, C, g, Cqd = (np.array(data[k], dtype=float) for k in ("D", "C", "g", "Cqd"))
    assert all(isinstance(e, float) for row in data["D"] for e in row)
    assert D.shape == (2, 2) and C.shape == (2, 2) and g.shape == (2,) and Cqd.shape == (2,)
    np.testing.assert_array_equal(D, D.T)
    assert np.linalg.eigvalsh(D).min() > 0
    np.linalg.cholesky(D)
    np.testing.assert_allclose(Cqd, C @ np.array(QD), rtol=1e-12, atol=1e-12)
    D_ref, C_ref, g_ref = spong_planar2(Q, QD)
    np.testing.assert_allclose(D, D_ref, rtol=1e-12)
    np.testing.assert_allclose(C, C_ref, rtol=1e-12, atol=1e-14)
    np.testing.assert_allclose(g, g_ref, rtol=1e-12)
    assert data["verdict"] == "holds"


@pytest.mark.parametrize("key, needle", [("planar2-markdown", "$$"), ("planar2-latex", r"\begin{document}")])
def test_dynamics_document_formats(cli, key, needle):
    run = cli(key)
    assert_ok(run)
    assert needle in run.stdout
    if key.endswith("latex"):
        assert r"\end{document}" in run.stdout


def test_dynamics_puma560_json(cli):
    run = cli("puma560-json")
    assert_ok(run)
    data = as_json(run)
    assert data["robot"] == "puma560" and data["n"] == 6
    D = np.array(data["D"], dtype=float)
    assert D.shape == (6, 6)
    np.testing.assert_allclose(D, D.T, rtol=1e-12, atol=1e-12)
    assert np.linalg.eigvalsh(D).min() > 0
    assert all(c["verdict"] == "holds" for c in data["checks"]) and data["verdict"] == "holds"


def test_no_rotor_inertia_changes_D(cli):
    """The rotor inertia J = Jm G^2 is diagonal: switching it off lowers D's diagonal only."""
    with_J = np.array(as_json(cli("puma560-json"))["D"], dtype=float)
    without = np.array(as_json(cli("puma560-no-rotor"))["D"], dtype=float)
    assert with_J.shape == without.shape == (6, 6)
    J = with_J - without
    np.testing.assert_allclose(J - np.diag(np.diag(J)), 0, atol=1e-12)
    assert np.all(np.diag(J) >= -1e-12) and np.diag(J).max() > 1e-3
    assert np.linalg.eigvalsh(without).min() > 0


def test_toml_robot_file(cli):
    """A copy of planar2.toml with name heavy2 and m2 = 2."""
    run = cli("toml-file")
    assert_ok(run)
    data = as_json(run)
    assert data["robot"] == "heavy2" and data["n"] == 2
    assert data["params"]["m2"] == 2.0
    D_ref, _, g_ref = spong_planar2(Q, QD, m2=2.0)
    np.testing.assert_allclose(np.array(data["D"], dtype=float), D_ref, rtol=1e-12)
    np.testing.assert_allclose(np.array(data["g"], dtype=float), g_ref, rtol=1e-12)
    assert data["verdict"] == "holds"


def test_urdf_robot_file(cli_inprocess):
    run = cli_inprocess("urdf-file")
    assert_ok(run)
    data = as_json(run)
    assert data["robot"] == "pendulum" and data["n"] == 1 and data["verdict"] == "holds"


def test_param_override(cli):
    run = cli("param")
    assert_ok(run)
    data = as_json(run)
    assert data["params"]["m1"] == 2.5
    assert data["verdict"] == "holds"
    D_ref, _, g_ref = spong_planar2(Q, QD, m1=2.5)
    np.testing.assert_allclose(np.array(data["D"], dtype=float), D_ref, rtol=1e-12)
    np.testing.assert_allclose(np.array(data["g"], dtype=float), g_ref, rtol=1e-12)


def test_textbook_pitfall_coriolis_fails(cli):
    """C = [[2h qd2, h qd2], [-h qd1, 0]] has the right C qd but Ddot - 2C is not skew-symmetric."""
    run = cli("pitfall-json")
    assert "Traceback" not in run.stderr
    assert run.code == 1, run.stderr
    data = as_json(run)
    assert data["verdict"] == "fails"
    skew = check(data, "Ddot - 2C skew-symmetric", given=True)
    assert skew["name"] == "Ddot - 2C skew-symmetric [given C]"
    assert skew["verdict"] == "fails"
    assert "not identically zero" in skew["detail"]
    assert check(data, "qd^T (Ddot - 2C) qd = 0", given=True)["verdict"] == "holds"
    assert check(data, "C qd = Coriolis terms", given=True)["verdict"] == "holds"
    cex = skew.get("counterexample")
    if cex is not None and tuple(cex.get("entry", ())) == (1, 1):
        # (N + N^T)[1,1] = 2 Ddot11 - 4 C11 = 4 m2 l1 lc2 sin(q2) qd2 at the defaults
        q2 = float(Fraction(str(cex["q"][1])))
        qd2 = float(Fraction(str(cex["qd"][1])))
        assert cex["value"] == pytest.approx(4 * 0.5 * np.sin(q2) * qd2, rel=1e-5)


def test_textbook_pitfall_text(cli_inprocess):
    run = cli_inprocess("pitfall-text")
    assert run.code == 1 and run.stderr == ""
    assert "[given C]" in run.stdout and "fails" in run.stdout


def test_christoffel_coriolis_holds(cli_inprocess):
    """The counterpart: Spong's Christoffel C given by hand passes every check."""
    run = cli_inprocess("christoffel-json")
    assert_ok(run)
    data = as_json(run)
    assert check(data, "Ddot - 2C skew-symmetric", given=True)["verdict"] == "holds"
    assert data["verdict"] == "holds"


@pytest.mark.parametrize("robot", ["one-dof", "rp", "planar3"])
def test_other_builtins_inprocess(robot):
    run = run_inprocess(["dynamics", robot, "--format", "json"])
    assert_ok(run)
    data = json.loads(run.stdout)
    assert data["n"] == BUILTINS[robot] and data["verdict"] == "holds"


def test_no_checks_and_numeric_inprocess():
    run = run_inprocess(["dynamics", "planar2", "--numeric", "--no-checks", "--format", "json"])
    assert_ok(run)
    data = json.loads(run.stdout)
    assert data["checks"] == []
    assert data["D"][1][1] == "1/3"  # I2 + m2 lc2^2 = 1/12 + 1/4, exact


# ---------------------------------------------------------------------------
# bad input: exit 2, nothing on stdout, one line on stderr
# ---------------------------------------------------------------------------

# bad input from the brief: in-process and as subprocesses
BAD = {
    "unknown-robot": (["dynamics", "no-such-robot"], [r"unknown robot 'no-such-robot'", r"planar2"]),
    "missing-toml": (["dynamics", "@missing.toml"], [r"missing\.toml: no such file"]),
    "missing-urdf": (["dynamics", "@missing.urdf"], [r"missing\.urdf: no such file"]),
    "unknown-extension": (["dynamics", "@robot.yaml"], [r"robot\.yaml", r"unknown robot file type", r"\.toml"]),
    "toml-syntax": (["dynamics", "@syntax.toml"], [r"syntax\.toml", r"malformed TOML", r"line 2"]),
    "toml-joint-type": (["dynamics", "@spherical.toml"], [r"spherical\.toml", r"joint 1", r"unknown joint type",
                                                           r"'spherical'"]),
    "toml-negative-mass": (["dynamics", "@negative_mass.toml"], [r"negative_mass\.toml", r"link 1\b",
                                                                 r"negative mass"]),
    "toml-inertia-indefinite": (["dynamics", "@indefinite.toml"], [r"indefinite\.toml", r"link 1\b",
                                                                   r"not positive semidefinite",
                                                                   r"eigenvalue -2\b"]),
    "toml-unknown-field": (["dynamics", "@unknown_field.toml"], [r"unknown_field\.toml", r"joint 1",
                                                                 r"unknown field", r"colour"]),
    "toml-forbidden-construct": (["dynamics", "@forbidden.toml"], [r"forbidden\.toml", r"joint 1", r"'mass'",
                                                                   r"__import__"]),
    "urdf-malformed": (["dynamics", "@malformed.urdf"], [r"malformed\.urdf", r"malformed XML"]),
    "urdf-joint-type": (["dynamics", "@floating.urdf"], [r"floating\.urdf", r"'hinge'", r"joint type 'floating'"]),
    "urdf-negative-mass": (["dynamics", "@negative_mass.urdf"], [r"negative_mass\.urdf", r"link 'arm'",
                                                                 r"negative mass"]),
    "param-unknown-name": (["dynamics", "planar2", "--param", "zz=1"], [r"--param zz", r"no parameter 'zz'"]),
    "param-empty-value": (["dynamics", "planar2", "--param", "m1="], [r"--param", r"NAME=VALUE", r"'m1='"]),
    "param-no-equals": (["dynamics", "planar2", "--param", "m1"], [r"--param", r"NAME=VALUE", r"'m1'"]),
    "at-wrong-length": (["dynamics", "planar2", "--at", "q=0.1,0.2,0.3"], [r"--at q", r"expected 2 values, got 3"]),
    "at-qd-without-q": (["dynamics", "planar2", "--at", "qd=0.5,-0.4"], [r"--at", r"q=\.\.\. is required"]),
    "at-unknown-name": (["dynamics", "planar2", "--at", "x=1"], [r"--at x", r"q=\.\.\. or qd=\.\.\."]),
    "coriolis-wrong-shape": (["dynamics", "planar2", "--coriolis", "[[1, 0, 0], [0, 1, 0], [0, 0, 1]]"],
                             [r"--coriolis", r"2x2", r"planar2", r"3x3"]),
    "coriolis-garbage": (["dynamics", "planar2", "--coriolis", "garbage((("], [r"--coriolis", r"garbage\(\(\(|cannot parse"]),
}
# more bad input through the same error path: in-process only (a subprocess costs a second)
BAD_INPROCESS = {
    "toml-directory": (["dynamics", "@dir.toml"], [r"dir\.toml", r"cannot read"]),
    "toml-not-utf8": (["dynamics", "@binary.toml"], [r"binary\.toml", r"cannot read"]),
    "toml-bool-value": (["dynamics", "@bool_param.toml"], [r"bool_param\.toml", r"params\.m1"]),
    "urdf-inertia-indefinite": (["dynamics", "@indefinite.urdf"], [r"indefinite\.urdf", r"link 'arm'",
                                                                   r"not positive semidefinite"]),
    "param-not-a-number": (["dynamics", "planar2", "--param", "m1=abc"], [r"--param m1", r"'abc'"]),
    "param-forbidden": (["dynamics", "planar2", "--param", "m1=__import__('os')"], [r"--param m1", r"__import__"]),
    "param-division-by-zero": (["dynamics", "planar2", "--param", "m1=1/0"], [r"--param m1", r"(?i)division by zero|1/0"]),
    "at-given-twice": (["dynamics", "planar2", "--at", "q=0,0", "--at", "q=1,1"], [r"--at q", r"twice"]),
    "at-not-a-number": (["dynamics", "planar2", "--at", "q=a,b"], [r"--at q", r"'a'"]),
    "coriolis-scalar": (["dynamics", "planar2", "--coriolis", "q1*qd1"], [r"--coriolis", r"2x2", r"scalar"]),
    "coriolis-unknown-name": (["dynamics", "planar2", "--coriolis", "[[foo, 0], [0, 0]]"],
                              [r"--coriolis", r"unknown name 'foo'"]),
    "coriolis-huge-power": (["dynamics", "planar2", "--coriolis", "[[q1**10**10, 0], [0, 0]]"],
                            [r"--coriolis", r"(?i)too large|exponent"]),
    "coriolis-deep-nesting": (["dynamics", "planar2", "--coriolis", "(" * 400 + "1" + ")" * 400],
                              [r"--coriolis", r"(?i)nest|deep"]),
}

# click's own usage errors: exit 2 and the option named, in click's format
USAGE = {
    "format-pdf": (["dynamics", "planar2", "--format", "pdf"], [r"--format", r"'pdf'"]),
    "unknown-option": (["dynamics", "planar2", "--bogus"], [r"--bogus"]),
}
USAGE_INPROCESS = {
    "robots-format-pdf": (["robots", "--format", "pdf"], [r"--format", r"'pdf'"]),
    "missing-argument": (["dynamics"], [r"ROBOT"]),
    "unknown-command": (["no-such-command"], [r"no-such-command"]),
}

# real library bugs: the tests say how it should behave (see the reasons)
BUGS = {
    "at-q-overflow": (["dynamics", "planar2", "--at", "q=1e400,0"], [r"--at q"],
                      "--at q=1e400: float(1e400) = inf reaches Manipulator._point; ValueError traceback, exit 1"),
    "at-qd-overflow": (["dynamics", "planar2", "--at", "q=0,0", "--at", "qd=1e400,0"], [r"--at qd"],
                       "--at qd=1e400: OverflowError traceback from Manipulator.evaluate, exit 1"),
    "at-q-complex": (["dynamics", "planar2", "--at", "q=sqrt(-1),0"], [r"--at q"],
                     "--at q=sqrt(-1): TypeError 'Cannot convert complex to float' in cli._parse_state, exit 1"),
    "toml-inf-param": (["dynamics", "@inf_param.toml"], [r"inf_param\.toml"],
                       "TOML float inf: Fraction('inf') raises ValueError inside tomllib parse_float, traceback"),
    "toml-nan-param": (["dynamics", "@nan_param.toml"], [r"nan_param\.toml"],
                       "TOML float nan: Fraction('nan') raises ValueError inside tomllib parse_float, traceback"),
    "param-negative-mass": (["dynamics", "planar2", "--param", "m1=-1"], [r"m1|link 1", r"negative mass"],
                            "--param overrides skip the physical validation of robot files: m1=-1 exits 0 "
                            "('holds') where the same value in the TOML is refused"),
    "param-negative-inertia": (["dynamics", "planar2", "--param", "I1=-5"], [r"I1|link 1",
                                                                            r"not positive semidefinite"],
                               "--param I1=-5 (inertia tensor diag(0, 0, -5)) is not validated: exit 1 from "
                               "a failed check instead of exit 2"),
    "empty-robot-name": (["dynamics", ""], [r"robot ''|ROBOT"],
                         "ROBOT '' : Path('').exists() is true (cwd), message is "
                         "'lyapkit: error: : unknown robot file type' naming nothing"),
}

# valid but huge exact numbers must not crash (whether they are accepted or refused)
HUGE = {
    "param-huge": (["dynamics", "planar2", "--param", "m1=1e400"], r"--param m1",
                   "--param m1=1e400: OverflowError traceback in properties.check_positive_definite "
                   "(float(Fraction)), exit 1"),
    "toml-huge-param": (["dynamics", "@huge_param.toml"], r"huge_param\.toml",
                        "TOML m1 = 1e400: OverflowError traceback in properties.check_positive_definite, exit 1"),
}


@pytest.fixture(scope="module")
def bad_runs(inputs, tmp_path_factory):
    """BAD and USAGE as subprocesses, run from an empty directory that must stay empty."""
    cwd = tmp_path_factory.mktemp("cwd-bad")
    runs = run_pool({key: spec[0] for t in (BAD, USAGE) for key, spec in t.items()}, inputs, cwd)
    return runs, sorted(p.name for p in cwd.iterdir())


def _cases(*tables):
    """(mode, key) parameters: subprocess and in-process for the first table, in-process for the rest."""
    return [pytest.param(mode, key, id=f"{key}-{mode}")
            for i, table in enumerate(tables) for key in table
            for mode in (MODES if i == 0 else ("inprocess",))]


def _run(mode, args, bad_runs, inputs, key):
    if mode == "subprocess":
        return bad_runs[0][key]
    return run_inprocess(expand(args, inputs))


@pytest.mark.parametrize("mode, key", _cases(BAD, BAD_INPROCESS))
def test_bad_input(mode, key, bad_runs, inputs):
    args, patterns = {**BAD_INPROCESS, **BAD}[key]
    assert_input_error(_run(mode, args, bad_runs, inputs, key), patterns)


@pytest.mark.parametrize("mode, key", _cases(USAGE, USAGE_INPROCESS))
def test_usage_error(mode, key, bad_runs, inputs):
    """click's usage errors: exit 2, one line naming the option, nothing on stdout."""
    args, patterns = {**USAGE_INPROCESS, **USAGE}[key]
    run = _run(mode, args, bad_runs, inputs, key)
    assert "Traceback" not in run.stderr, run.stderr
    assert run.code == 2
    assert run.stdout == ""
    assert run.stderr.startswith("lyapkit: error:") and run.stderr.count("\n") == 1, run.stderr
    for pattern in patterns:
        assert re.search(pattern, run.stderr), (pattern, run.stderr)


@pytest.mark.filterwarnings("ignore::RuntimeWarning")
@pytest.mark.parametrize("key", list(BUGS))
def test_bad_input_once_library_bugs(key, inputs):
    """Cases that were tracebacks or wrong exit codes (the reason strings record what was wrong)."""
    args, patterns, _ = BUGS[key]
    assert_input_error(run_inprocess(expand(args, inputs)), patterns)


@pytest.mark.parametrize("key", list(HUGE))
def test_huge_exact_numbers_do_not_crash(key, inputs):
    args, names, _ = HUGE[key]
    run = run_inprocess(expand(args, inputs))
    assert "Traceback" not in run.stderr, run.stderr
    if run.code == 2:
        assert_input_error(run, [names])
    else:
        assert run.code in (0, 1, 3) and run.stderr == "" and run.stdout.strip()


def test_errors_write_no_files(bad_runs):
    """No command writes files; the failed ones leave their working directory empty."""
    runs, left = bad_runs
    assert left == []
    for key in (*BAD, *USAGE):
        assert runs[key].stdout == "", key


def test_billion_laughs_refused_quickly(inputs, tmp_path):
    """An entity bomb (10^9 "lol"s) is refused before any expansion: fast, one line, exit 2."""
    run = run_subprocess(["dynamics", str(inputs["bomb.urdf"])], tmp_path)
    assert run.seconds < 5, run.seconds
    assert_input_error(run, [r"(?i)entit|DTD"])
    t0 = time.perf_counter()
    assert_input_error(run_inprocess(["dynamics", str(inputs["bomb.urdf"])]), [r"(?i)entit|DTD"])
    assert time.perf_counter() - t0 < 5


def _long_rational_urdf(tmp_path):
    text = PENDULUM_URDF.format(mass="1.23456789", type="revolute").replace('iyy="0.1"', 'iyy="0.0123456789"')
    path = tmp_path / "long.urdf"
    path.write_text(text)
    return str(path)


def test_dynamics_urdf_float_view_by_default_exact_on_request(tmp_path):
    path = _long_rational_urdf(tmp_path)
    r = run_inprocess(["dynamics", path, "--no-checks"])
    assert r.code == 0 and r.stderr == "", r.stderr
    assert "Numbers are shown to 4 significant digits" in r.stdout
    assert not re.search(r"\d{8}", r.stdout.split("Dynamics ─")[1]) and "**" not in r.stdout
    assert "0.6173⋅g⋅sin(q₁)" in r.stdout  # m lc = 1.23456789 x 0.5 in g(q)
    exact = run_inprocess(["dynamics", path, "--no-checks", "--digits", "exact"])
    assert exact.code == 0 and "123456789" in exact.stdout and "significant digits" not in exact.stdout
    six = run_inprocess(["dynamics", path, "--no-checks", "--digits", "6"])
    assert "0.617284" in six.stdout and "shown to 6 significant digits" in six.stdout
    js = as_json(run_inprocess(["dynamics", path, "--no-checks", "--digits", "2", "--format", "json"]))
    assert "123456789" in js["g"][0]  # JSON stays exact


def test_dynamics_short_rationals_stay_exact_by_default():
    r = run_inprocess(["dynamics", "planar2", "--numeric", "--no-checks"])
    assert r.code == 0 and "significant digits" not in r.stdout and "981" in r.stdout
    r = run_inprocess(["dynamics", "planar2", "--numeric", "--no-checks", "--digits", "3"])
    assert "4.91⋅cos(q₁ + q₂)" in r.stdout and "/" not in r.stdout.split("Dynamics ─")[1]


def test_dynamics_at_prints_aligned_numbers_not_a_repr():
    r = run_inprocess(["dynamics", "planar2", "--at", "q=0.3,0.7", "--at", "qd=0.5,-0.4", "--no-checks"])
    assert r.code == 0 and "Matrix(" not in r.stdout and "**" not in r.stdout
    rows = [ln for ln in r.stdout.splitlines() if "⎡" in ln or "⎣" in ln]
    assert rows and all(ln.rstrip().endswith(("⎤", "⎦")) for ln in rows)
    d = [ln for ln in r.stdout.splitlines() if ln.lstrip().startswith("D = ")][0]
    assert re.fullmatch(r"\s+D = ⎡\s*\d\.\d{3}\s+\d\.\d{4}⎤", d), d  # 4 significant digits, aligned
    md = run_inprocess(["dynamics", "planar2", "--at", "q=0.3,0.7", "--no-checks", "--format", "latex"])
    assert md.code == 0 and r"\begin{bmatrix}" in md.stdout and "Matrix(" not in md.stdout
    full = run_inprocess(["dynamics", "planar2", "--at", "q=0.3,0.7", "--no-checks", "--digits", "exact"])
    assert re.search(r"\d\.\d{10}", full.stdout)


@pytest.mark.parametrize("value", ["0", "18", "x", "-1", "4.5", ""])
def test_dynamics_bad_digits_one_line_exit_2(value):
    r = run_inprocess(["dynamics", "planar2", "--digits", value])
    assert r.code == 2 and "--digits: expected a number of significant digits from 1 to 17 or 'exact'" in r.stderr
    assert len(r.stderr.strip().splitlines()) == 1 and "Traceback" not in r.stderr
