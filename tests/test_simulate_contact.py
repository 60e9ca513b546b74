"""Simulation of task-space loops in contact: stiffness control on planar2 against a wall and a spring.

Known answers: the stiffness controller's equilibrium in contact with the spring
F_e = K_e (x - x_e) is x̄ = (K_p + K_e)^-1 (K_p x_d + K_e x_e), with the steady force
F̄_e = K_e (x̄ - x_e) = K_e (K_p + K_e)^-1 K_p (x_d - x_e) (the notes' (2.17), seeds/001
section 6.2.1 B), computed exactly here with sympy from the numbers of each case.
"""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest
import sympy as sp
from click.testing import CliRunner

import lyapkit as lk
from lyapkit.cli import main
from lyapkit.control import close_loop
from lyapkit.errors import InputError
from lyapkit.simulate import simulate
from lyapkit.simulate.trajectory import FAILS, check_monotone

WALL = "wall:normal=0,1,offset=0.4,k=1e4"
# K_v = diag(50, 50) settles the contact within a few seconds on planar2 (the contact mode, omega ~ 100 rad/s,
# is damped through K_v J qdot); 10 s leaves every transient below 1e-12
GAINS = {"Kp": "diag(500,500)", "Kv": "diag(50,50)"}
FREE_START = [0.5, 0.5, 0.0, 0.0]  # tool point (1.418, 1.321): 0.92 m above the wall


@pytest.fixture(scope="module")
def planar2():
    return lk.load_robot("planar2")


def _steady(Kp, Ke, x_d, x_e):
    """x̄ and F̄_e exactly (sympy rationals)."""
    Kp, Ke, x_d, x_e = (sp.Matrix(v) for v in (Kp, Ke, x_d, x_e))
    xbar = (Kp + Ke).inv() * (Kp * x_d + Ke * x_e)
    F = Ke * (Kp + Ke).inv() * Kp * (x_d - x_e)
    assert Ke * (xbar - x_e) == F  # the two forms agree exactly
    return np.array(xbar, float).ravel(), np.array(F, float).ravel()


def _rel(a, b):
    return np.max(np.abs(np.asarray(a) - np.asarray(b))) / max(np.max(np.abs(b)), 1e-300)


def test_wall_contact_steady_force_and_position_match_the_derived_equilibrium(planar2):
    loop = close_loop(planar2, "stiffness", GAINS, environment=WALL, target="1.2,0.38")
    run = simulate(loop, duration=10.0, x0=FREE_START, certify=False)
    s = run.summary()
    xbar, F = _steady(sp.diag(500, 500), sp.diag(0, 10000), [sp.Rational(6, 5), sp.Rational(19, 50)],
                      [0, sp.Rational(2, 5)])
    assert F[1] == pytest.approx(-200 / 21)  # 500 * 1e4 / (1.05e4) * (-0.02): pushes the wall down
    c = s["contact"]
    assert not c["in_contact_at_start"] and c["first_contact"] is not None and 0 < c["first_contact"] < 1
    assert c["in_contact_at_end"] and c["contact_losses"] == []
    assert _rel(c["final_force"], F) < 1e-6
    assert _rel(run.x[-1], xbar) < 1e-6
    assert _rel(s["task"]["x_final"], xbar) < 1e-6
    # and the checks can fail: x_d is not where the arm stops (the notes' claim x -> x_d is wrong in contact)
    assert np.abs(run.x[-1] - np.array([1.2, 0.38])).max() > 1e-2
    # the force agrees with the environment's own definition at the simulated states
    env = loop.environment
    J = np.array([loop.task.evaluate(q)["J"] @ qd for q, qd in zip(run.q[::500], run.qd[::500])])
    ref = np.array([env.force(x, v) for x, v in zip(run.x[::500], J)])
    assert np.abs(run.F_e[::500] - ref).max() < 1e-9
    assert s["V_monotone"]


def test_target_on_the_free_side_no_force_and_x_reaches_x_d(planar2):
    loop = close_loop(planar2, "stiffness", GAINS, environment=WALL, target="1.2,0.6")
    run = simulate(loop, duration=10.0, x0=FREE_START, certify=False)
    s = run.summary()
    assert s["contact"]["first_contact"] is None and not run.contact.any()
    assert np.abs(run.F_e).max() == 0.0
    assert np.abs(run.x[-1] - np.array([1.2, 0.6])).max() < 1e-6


def test_spring_environment_is_bilateral(planar2):
    K = sp.diag(2000, 1000)
    loop = close_loop(planar2, "stiffness", GAINS, environment="spring:K=diag(2000,1000),x=1.3,0.9",
                      target="1.2,0.8")
    run = simulate(loop, duration=10.0, x0=FREE_START, certify=False)
    s = run.summary()
    xbar, F = _steady(sp.diag(500, 500), K, [sp.Rational(6, 5), sp.Rational(4, 5)],
                      [sp.Rational(13, 10), sp.Rational(9, 10)])
    assert run.contact.all() and s["contact"]["contact_losses"] == []
    assert _rel(s["contact"]["final_force"], F) < 1e-6 and _rel(run.x[-1], xbar) < 1e-6
    # bilateral: the spring pulls too (the robot pulls it here: F_e,x < 0 with x < x_e), a wall never would
    assert F[0] < 0 and np.all(F < 0)
    assert s["V_monotone"]


def test_contact_loss_is_reported_and_V_uses_the_unilateral_potential(planar2):
    """Start 1 cm inside the wall at rest, x_d on the free side: the contact opens and the run says when."""
    loop = close_loop(planar2, "stiffness", GAINS, environment=WALL, target="1.2,0.6")
    ts = loop.task
    # q with the tool point at (1.2, 0.39): planar2 inverse kinematics (l1 = l2 = 1, elbow up)
    x, y = 1.2, 0.39
    q2 = np.arccos((x * x + y * y - 2) / 2)
    q1 = np.arctan2(y, x) - np.arctan2(np.sin(q2), 1 + np.cos(q2))
    assert np.allclose(ts.evaluate([q1, q2])["x"], [x, y])
    run = simulate(loop, duration=10.0, x0=[q1, q2, 0, 0], certify=False)
    c = run.summary()["contact"]
    assert c["in_contact_at_start"] and c["first_contact"] == 0.0
    assert len(c["contact_losses"]) >= 1 and 0 < c["contact_losses"][0] < 1
    assert not c["in_contact_at_end"] and c["final_force"] == [0.0, 0.0]
    assert np.abs(run.x[-1] - np.array([1.2, 0.6])).max() < 1e-6
    # V(t) is non-increasing with the unilateral potential ...
    assert check_monotone(run.V, run.V_slack)["verdict"] != FAILS
    assert np.all(np.diff(run.V) <= 1e-9 * run.V[0])
    # ... and the bilateral one (the spring K_e (x - x_e) kept after the contact opens) would increase: the
    # check can fail
    pen = 0.4 - run.x[:, 1]
    V_bilateral = run.V + 0.5 * 1e4 * np.where(pen > 0, 0.0, pen ** 2)
    assert check_monotone(V_bilateral, run.V_slack)["verdict"] == FAILS


def test_V_non_increasing_through_the_impact(planar2):
    loop = close_loop(planar2, "stiffness", {"Kp": "diag(500,500)", "Kv": "diag(20,20)"},
                      environment="wall:normal=0,1,offset=0.4,k=1e5,b=20", target="1.2,0.38")
    run = simulate(loop, duration=5.0, x0=FREE_START, certify=False)
    s = run.summary()
    assert s["contact"]["first_contact"] is not None
    assert s["V_monotone"] and s["max_Vdot"] <= 1e-6 * s["V0"]
    assert run.V[-1] < 1e-3 * run.V[0]


def test_interval_stiffness_is_simulated_at_its_upper_end(planar2):
    loop = close_loop(planar2, "stiffness", GAINS, environment="wall:normal=0,1,offset=0.4,k=1e3..1e4",
                      target="1.2,0.38")
    run = simulate(loop, duration=10.0, x0=FREE_START, certify=False)
    s = run.summary()
    assert "upper end" in s["environment"]["nominal"] and "k = 10000" in s["environment"]["simulated"]
    _, F = _steady(sp.diag(500, 500), sp.diag(0, 10000), [sp.Rational(6, 5), sp.Rational(19, 50)],
                   [0, sp.Rational(2, 5)])
    assert _rel(s["contact"]["final_force"], F) < 1e-6


def test_default_start_and_target(planar2):
    """No --x0, no target: q = 0 lies inside this wall, so the start is the joint set point (0.5, 0.5), and x_d
    the tool point there moved to 1 cm inside the wall."""
    loop = close_loop(planar2, "stiffness", GAINS, environment=WALL)
    run = simulate(loop, duration=5.0, certify=False)
    assert np.allclose(run.q[0], [0.5, 0.5])
    x_home = loop.task.evaluate([0.5, 0.5])["x"]
    assert np.allclose(run.x_d[0], [x_home[0], 0.39])
    assert "default x_d" in run.summary()["task"]["target"]


def test_rk4_step_refused_for_a_stiff_wall(planar2):
    loop = close_loop(planar2, "stiffness", GAINS, environment="wall:normal=0,1,offset=0.4,k=1e8",
                      target="1.2,0.38")
    with pytest.raises(InputError, match=r"--step: the contact oscillates at omega = .*needs a step <= 0.00026"):
        simulate(loop, duration=1.0, x0=FREE_START, integrator="rk4", step=1e-3, certify=False)
    with pytest.raises(InputError, match="--substeps >= 4"):
        simulate(loop, duration=1.0, x0=FREE_START, rate=1000, certify=False)
    # the step it names is enough; CVODES copes with k = 1e6 (and this 1e8) on its own
    run = simulate(loop, duration=1.0, x0=FREE_START, integrator="rk4", step=2.5e-4, output_step=1e-3,
                   certify=False)
    assert run.diverged is None and run.summary()["contact"]["in_contact_at_end"]


def test_cvodes_copes_with_stiff_walls(planar2):
    for k in ("1e4", "1e6"):
        loop = close_loop(planar2, "stiffness", GAINS, environment=f"wall:normal=0,1,offset=0.4,k={k}",
                          target="1.2,0.38")
        run = simulate(loop, duration=10.0, x0=FREE_START, certify=False)
        kk = sp.Rational(int(float(k)))
        _, F = _steady(sp.diag(500, 500), sp.diag(0, kk), [sp.Rational(6, 5), sp.Rational(19, 50)],
                       [0, sp.Rational(2, 5)])
        assert _rel(run.summary()["contact"]["final_force"], F) < 1e-6


def test_csv_columns_and_plot_with_a_force_panel(planar2, tmp_path):
    loop = close_loop(planar2, "stiffness", GAINS, environment=WALL, target="1.2,0.38")
    run = simulate(loop, duration=1.0, x0=FREE_START, certify=False)
    head = run.to_csv().splitlines()[0].split(",")
    for col in ("x1", "x2", "x_d1", "x_d2", "F_e1", "F_e2", "contact", "e1", "u1", "V"):
        assert col in head
    assert "q_d1" not in head
    data = np.loadtxt(run.to_csv().splitlines()[1:], delimiter=",")
    assert set(np.unique(data[:, head.index("contact")])) <= {0.0, 1.0}
    from lyapkit.simulate.plot import make_figure

    fig = make_figure([run])
    labels = [ax.get_ylabel() for ax in fig.axes]
    assert any("contact force" in lab for lab in labels) and any("task position" in lab for lab in labels)
    path = tmp_path / "contact.png"
    run.plot(path)
    assert path.read_bytes()[:4] == b"\x89PNG"
    free = simulate(close_loop(planar2, "stiffness", GAINS, target="1.2,0.6"), duration=0.5, certify=False)
    assert not any("contact force" in ax.get_ylabel() for ax in make_figure([free]).axes)
    assert free.summary()["contact"] is None


def test_joint_loop_json_unchanged_keys(planar2):
    run = simulate(close_loop(planar2, "pd-gravity", {"Kp": "100", "Kd": "20"}), duration=0.5, certify=False)
    s = run.summary()
    assert "contact" not in s and "task" not in s
    assert [c for c, _ in run.columns()][:3] == ["t", "q1", "q2"] and "q_d1" in dict(run.columns())


CLI = ["simulate", "stiffness", "--robot", "planar2", "--gain", "Kp=diag(500,500)", "--gain", "Kv=diag(50,50)",
       "--environment", WALL, "--target", "1.2,0.38", "--duration", "5", "--format", "json"]


def test_cli_contact_json():
    res = CliRunner().invoke(main, CLI + ["--no-certify"])
    assert res.exit_code == 0, res.output
    d = json.loads(res.stdout)
    assert d["contact"]["in_contact_at_end"] and d["contact"]["first_contact"] > 0
    assert d["task"]["x_d"] == [1.2, 0.38] and d["environment"]["kind"] == "wall"
    assert d["contact"]["final_force"][1] == pytest.approx(-200 / 21, rel=1e-6)


def test_cli_contact_subprocess():
    proc = subprocess.run([sys.executable, "-m", "lyapkit.cli", *CLI], capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr
    assert proc.stderr == ""
    d = json.loads(proc.stdout)
    for key in ("contact", "task", "environment"):
        assert key in d
    assert d["contact"]["contact_losses"] == []


@pytest.mark.parametrize("extra,match", [
    (["--environment", "floor:k=1"], "--environment: unknown environment 'floor'"),
    (["--environment", "wall:normal=0,1,offset=0.4"], "--environment: wall: give k="),
    (["--target", "1,2,3"], "--target: "),
    (["--task", "x,z"], "--task: z is constant"),
    (["--trajectory", "setpoint:q=1"], "--trajectory: stiffness is a task-space controller"),
])
def test_cli_bad_contact_input_one_line_exit_2(extra, match):
    args = ["simulate", "stiffness", "--robot", "planar2", "--gain", "Kp=diag(500,500)", "--gain", "Kv=diag(50,50)",
            "--duration", "1"] + extra
    proc = subprocess.run([sys.executable, "-m", "lyapkit.cli", *args], capture_output=True, text=True, timeout=300)
    assert proc.returncode == 2
    assert proc.stdout == ""
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and match in lines[0]


def test_cli_joint_controller_refuses_environment():
    res = CliRunner().invoke(main, ["simulate", "pd", "--robot", "planar2", "--gain", "Kp=10", "--gain", "Kd=5",
                                    "--environment", WALL])
    assert res.exit_code == 2 and "--environment: pd is a joint-space controller" in res.stderr
