"""Bounded work (DESIGN.md decision 11, issue 9 item 8): large inputs finish or are refused up front.

The wall-clock assertions are hang guards only (generous bounds); what is
tested is the exit code and the message.
"""

from __future__ import annotations

import subprocess
import sys
import time

import pytest
from click.testing import CliRunner

from lyapkit.cli import main
from lyapkit.dynamics import MAX_INERTIA_TERMS, MAX_SYMBOLIC_JOINTS
from lyapkit.models.urdf import MAX_URDF_LINKS, parse_urdf
from lyapkit.simulate.run import MAX_RK4_STEPS, MAX_STIFFNESS

_INERTIA = '<inertia ixx="0.01" ixy="0" ixz="0" iyy="0.01" iyz="0" izz="0.01"/>'


def chain_urdf(n, axes=("0 0 1", "0 1 0", "1 0 0")):
    """A spatial chain of n revolute links, joint axes cycling through z, y, x."""
    out = [f'<robot name="chain{n}">', '<link name="l0"/>']
    for i in range(1, n + 1):
        out.append(f'<link name="l{i}"><inertial><origin xyz="0 0 0.1"/><mass value="1"/>{_INERTIA}'
                   '</inertial></link>')
        out.append(f'<joint name="j{i}" type="revolute"><parent link="l{i - 1}"/><child link="l{i}"/>'
                   f'<origin xyz="0 0 0.2"/><axis xyz="{axes[i % len(axes)]}"/>'
                   '<limit lower="-1" upper="1" effort="1" velocity="1"/></joint>')
    out.append("</robot>")
    return "\n".join(out)


def fixed_urdf(m):
    """One revolute joint carrying a line of m links attached by fixed joints."""
    out = ['<robot name="fixed">', '<link name="base"/>',
           f'<link name="arm"><inertial><mass value="1"/>{_INERTIA}</inertial></link>',
           '<joint name="hinge" type="revolute"><parent link="base"/><child link="arm"/><axis xyz="0 0 1"/>'
           '<limit lower="-1" upper="1"/></joint>']
    prev = "arm"
    for i in range(m):
        out.append(f'<link name="f{i}"><inertial><origin xyz="0.01 0 0"/><mass value="1/1000"/>{_INERTIA}'
                   '</inertial></link>'.replace('"1/1000"', '"0.001"'))
        out.append(f'<joint name="fj{i}" type="fixed"><parent link="{prev}"/><child link="f{i}"/>'
                   '<origin xyz="0.01 0 0"/></joint>')
        prev = f"f{i}"
    out.append("</robot>")
    return "\n".join(out)


def _run(args, timeout):
    start = time.monotonic()
    res = CliRunner().invoke(main, args)
    return res, time.monotonic() - start


@pytest.mark.parametrize("n", [30, 300])
def test_long_chain_refused_up_front(tmp_path, n):
    path = tmp_path / f"chain{n}.urdf"
    path.write_text(chain_urdf(n))
    res, seconds = _run(["dynamics", str(path)], 60)
    assert res.exit_code == 2, res.output
    assert f"dynamics of a chain with {n} joints refused: at most {MAX_SYMBOLIC_JOINTS}" in res.output
    assert "--at evaluates the same exact form" in res.output
    assert len(res.output.strip().splitlines()) == 1
    assert seconds < 30  # hang guard: refused before any derivation
    res, _ = _run(["dynamics", str(path), "--at", "q=0.1"], 60)
    assert res.exit_code == 2 and "refused" in res.output


def test_chain_at_the_limit_is_derived_and_bounded():
    """A generic 6-joint spatial chain is derived in full; its structure holds (checks run)."""
    from lyapkit.dynamics import derive_dynamics
    from lyapkit.properties import run_checks

    robot = derive_dynamics(parse_urdf(chain_urdf(6)))
    assert robot.n == 6
    assert {c.verdict for c in run_checks(robot)} == {"holds"}
    terms = sum(len(robot.D_poly[a][b]) for a in range(6) for b in range(a, 6))
    assert 0 < terms <= MAX_INERTIA_TERMS


def test_inertia_term_budget_refuses(monkeypatch):
    import lyapkit.dynamics as dyn
    from lyapkit.errors import ModelError

    monkeypatch.setattr(dyn, "MAX_INERTIA_TERMS", 50)
    with pytest.raises(ModelError, match=r"D\(q\) has more than 50 polynomial terms"):
        dyn.derive_dynamics(parse_urdf(chain_urdf(6)))


def test_many_fixed_joints_merged_linearly():
    """Fixed joints are merged in one pass: the masses add up exactly."""
    from fractions import Fraction

    m = 300
    start = time.monotonic()
    chain = parse_urdf(fixed_urdf(m))
    assert time.monotonic() - start < 30  # hang guard (about 1 s)
    assert chain.n == 1
    assert chain.bodies[0].mass == 1 + Fraction(m, 1000)


def test_too_many_links_refused_before_reading(tmp_path):
    path = tmp_path / "fixed.urdf"
    path.write_text(fixed_urdf(MAX_URDF_LINKS + 1))
    res, seconds = _run(["dynamics", str(path)], 60)
    assert res.exit_code == 2, res.output
    assert f"<link> elements refused: at most {MAX_URDF_LINKS:,}" in res.output
    assert seconds < 20


def test_large_model_text_output_is_summarised(monkeypatch):
    """Entries above the term limit are listed with their size, not printed; JSON stays complete."""
    import lyapkit.report.dynamics as rd
    from lyapkit.dynamics import derive_dynamics
    from lyapkit.report import render

    robot = derive_dynamics(parse_urdf(chain_urdf(4)))
    full = render(rd.dynamics_document(robot), "text")
    assert "not shown" not in full.lower()
    monkeypatch.setattr(rd, "ENTRY_TERMS_SHOWN", 10)
    short = render(rd.dynamics_document(robot), "text")
    assert "Not shown:" in short and "--format json" in short and "--at q=" in short
    assert len(short) < len(full)
    big = [f"D(q)[{a + 1},{b + 1}]" for a in range(4) for b in range(a, 4) if len(robot.D_poly[a][b]) > 10]
    assert big and all(label in short for label in big)
    d = rd.dynamics_dict(robot)
    assert all(len(e) > 0 for row in d["D"] for e in row)


def test_stiff_gains_refused_quickly():
    args = ["simulate", "li-slotine", "--robot", "planar2", "--gain", "Kd=1e12", "--gain", "Lambda=1e3"]
    res, seconds = _run(args, 60)
    assert res.exit_code == 2, res.output
    assert "fastest mode decays at" in res.output and "--gain" in res.output
    assert len(res.output.strip().splitlines()) == 1
    assert seconds < 60  # was 464 s


def test_rk4_step_too_large_for_the_gains():
    args = ["simulate", "li-slotine", "--robot", "planar2", "--gain", "Kd=1e5", "--gain", "Lambda=20",
            "--integrator", "rk4", "--step", "0.001", "--no-certify"]
    res, _ = _run(args, 60)
    assert res.exit_code == 2, res.output
    assert "unstable" in res.output and "--step <=" in res.output


def test_rk4_work_budget():
    step = 1e-6
    duration = 2 * MAX_RK4_STEPS * step
    args = ["simulate", "li-slotine", "--robot", "planar2", "--gain", "Kd=100", "--gain", "Lambda=20",
            "--integrator", "rk4", "--step", f"{step:g}", "--duration", f"{duration:g}", "--output-step", "0.001",
            "--no-certify"]
    res, _ = _run(args, 60)
    assert res.exit_code == 2, res.output
    assert "exceed the budget" in res.output and "--duration" in res.output


def test_fastest_rate_scales_with_the_gain():
    import lyapkit as lk
    from lyapkit.simulate.run import fastest_rate
    from lyapkit.simulate.system import ClosedLoopSystem

    robot = lk.load_robot("planar2")
    rates = []
    for kd in (100, 10_000):
        system = ClosedLoopSystem(lk.close_loop(robot, "li-slotine", {"Kd": kd, "Lambda": 20}))
        rates.append(fastest_rate(system, system.default_x0(), system.param_vector()))
    assert rates[0] < MAX_STIFFNESS
    assert 50 < rates[1] / rates[0] < 200  # the fast mode is Kd / D


def test_progress_is_a_noop_off_a_terminal(monkeypatch, capsys):
    from lyapkit.progress import progress, progress_enabled

    monkeypatch.delenv("LYAPKIT_PROGRESS", raising=False)
    assert not progress_enabled()  # pytest captures stderr: not a terminal
    with progress(3, "work") as advance:
        for _ in range(3):
            advance()
    assert capsys.readouterr().err == ""
    monkeypatch.setenv("LYAPKIT_PROGRESS", "0")
    assert not progress_enabled()
    monkeypatch.setenv("LYAPKIT_PROGRESS", "1")
    assert progress_enabled()


def test_progress_never_reaches_json_stdout(tmp_path):
    """Forced on, the bar goes to stderr only; stdout stays valid JSON."""
    import json
    import os

    env = dict(os.environ, LYAPKIT_PROGRESS="1")
    res = subprocess.run([sys.executable, "-m", "lyapkit.cli", "dynamics", "planar3", "--format", "json"],
                         capture_output=True, text=True, env=env, timeout=120)
    assert res.returncode == 0, res.stderr
    assert json.loads(res.stdout)["n"] == 3


def arm10_toml():
    """A 10-joint spatial arm in DH (alternating twists +-pi/2, offsets along z), with real inertial data.

    Joint offsets d of 10 to 5.5 cm, a = 0 (as in KUKA-like arms); masses 4.0 to 1.3 kg; centres of mass
    off the joint axis in y and z; diagonal inertia tensors about the centre of mass, unequal on the three
    axes (0.030 to 0.006 kg m^2) and satisfying the triangle inequality. D(q) has 28,070 terms.
    """
    out = ['name = "arm10"', 'convention = "standard"', "gravity = [0, 0, -9.81]", ""]
    for i in range(10):
        out += ["[[joint]]", f"d = {0.100 - 0.005 * i:.3f}", f'alpha = "{"" if i % 2 == 0 else "-"}pi/2"',
                f"mass = {4.0 - 0.3 * i:.1f}", f"com = [0, 0.01, {0.030 + 0.001 * i:.3f}]",
                f"inertia = [{0.030 - 0.002 * i:.3f}, {0.032 - 0.002 * i:.3f}, {0.0100 - 0.0005 * i:.4f}]",
                'limits = ["-pi", "pi"]', ""]
    return "\n".join(out)


#: ``lyapkit dynamics`` (derivation and the structural checks) on :func:`arm10_toml`, in seconds:
#: measured 5.4-7.3 s (median 5.9 s, eight runs; 2-core machine, load 1-2), bound about 3x
ARM10_SECONDS = 20


def test_ten_joint_spatial_arm_finishes_dynamics(tmp_path):
    """Issue 15: a 10-joint spatial chain finishes ``lyapkit dynamics`` in under ARM10_SECONDS = 20 s.

    A real process (``python -m lyapkit.cli``), as a user runs it: 5.4-7.3 s measured (median 5.9 s
    of eight runs, 2-core machine, load 1-2; a 10-joint planar chain: median 3.9 s); the bound is
    about 3x. Before the pre-reduction budget check reduced the entries it refused this arm (170,221
    unreduced terms, 28,070 reduced).
    """
    from conftest import cli_subprocess

    path = tmp_path / "arm10.toml"
    path.write_text(arm10_toml())
    run = cli_subprocess([sys.executable, "-m", "lyapkit.cli", "dynamics", str(path)], tmp_path, timeout=300)
    assert run.code == 0, run.stderr
    assert run.stderr == ""
    assert "arm10: 10 joints" in run.stdout
    checks = ("D symmetric", "D positive definite (sampled q)", "Ddot - 2C skew-symmetric",
              "qd^T (Ddot - 2C) qd = 0", "C qd = Coriolis terms of Lagrange",
              "tau (Lagrange) = D qdd + C qd + B qd + g")
    lines = run.stdout.splitlines()
    for name in checks:
        row = [ln for ln in lines if ln.strip().startswith(name + " ")]
        assert len(row) == 1 and "✓ holds" in row[0], (name, row)
    assert "Overall: holds." in run.stdout
    assert run.seconds < ARM10_SECONDS, f"{run.seconds:.1f} s"


def test_budget_counts_reduced_terms(monkeypatch):
    """The running budget check reduces D before refusing: arm10 has 170,221 terms unreduced, 28,070 reduced."""
    import lyapkit.dynamics as dyn
    from lyapkit.errors import ModelError
    from lyapkit.models.robotfile import parse_robot_toml

    chain = parse_robot_toml(arm10_toml())
    robot = dyn.derive_dynamics(chain)
    assert sum(len(robot.D_poly[a][b]) for a in range(10) for b in range(a, 10)) == 28_070 <= MAX_INERTIA_TERMS
    # the final, reduced count is still held to the budget
    monkeypatch.setattr(dyn, "MAX_INERTIA_TERMS", 28_069)
    with pytest.raises(ModelError, match=r"more than 28,069 polynomial terms \(28,070\)"):
        dyn.derive_dynamics(chain)


def test_eleven_joint_general_arm_is_refused_by_the_term_budget(tmp_path):
    """With MAX_SYMBOLIC_JOINTS = 12 the term budget is what stops a large spatial arm: an 11-joint arm with
    a and d offsets and centres of mass off the axes (221,258 terms) is refused in one line, measured 4.6 s."""
    out = ['name = "arm11g"', 'convention = "standard"', "gravity = [0, 0, -9.81]", ""]
    for i in range(11):
        out += ["[[joint]]", f"a = {0.05 + 0.002 * i:.3f}", f"d = {0.100 - 0.005 * i:.3f}",
                f'alpha = "{"" if i % 2 == 0 else "-"}pi/2"', f"mass = {4.0 - 0.3 * i:.1f}",
                f"com = [0.02, 0.01, {0.030 + 0.001 * i:.3f}]",
                f"inertia = [{0.030 - 0.002 * i:.3f}, {0.032 - 0.002 * i:.3f}, {0.0100 - 0.0005 * i:.4f}]", ""]
    path = tmp_path / "arm11g.toml"
    path.write_text("\n".join(out))
    res, seconds = _run(["dynamics", str(path)], 120)
    assert res.exit_code == 2, res.output
    assert f"D(q) has more than {MAX_INERTIA_TERMS:,} polynomial terms" in res.output
    assert len(res.output.strip().splitlines()) == 1
    assert seconds < 60
