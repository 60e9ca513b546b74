"""The Lebret-Liu-Lewis platform law (stiffness-jd) on the Stewart platform: the paper's candidate refuted,
the energy candidate certified, the milling simulation with leg forces and the steady cutting force."""

import json

import numpy as np
import pytest
import sympy as sp

import lyapkit as lk
from lyapkit.control import close_loop
from lyapkit.parallel import platform_kinematics

ENV = "spring:K=diag(0,0,20000),x=0,0,0.72,B=diag(200,200,0)"  # the workpiece: depth spring, cutting damping
GAINS = {"K_p": "2000", "K_v": "400"}


@pytest.fixture(scope="module")
def robot():
    return lk.load_robot("stewart")


def _loop(robot, candidate_target=(0, 0, sp.Rational(73, 100)), env=ENV):
    return close_loop(robot, "stiffness-jd", GAINS, environment=env, target=list(candidate_target))


def _true_vdot(robot, q, qd, x_d, Kp, Kv, Ke, xe):
    """d/dt of the paper's V along the closed loop, from the model's numbers (D, C, g), finite differences of D."""
    pk = platform_kinematics(robot)
    ev = robot.evaluate(q, qd)
    x = pk.tool_point(q)
    J = pk.tool_jacobian(q)[:3]
    u = ev["g"] - J.T @ Kp @ (x - x_d) - Kv @ qd
    Fe = Ke @ (x - xe)
    qdd = np.linalg.solve(ev["D"], u - ev["Cqd"] - ev["g"] - J.T @ Fe)
    h = 1e-7
    Ddot = (robot.evaluate(q + h * qd)["D"] - robot.evaluate(q - h * qd)["D"]) / (2 * h)
    return qd @ ev["D"] @ qdd + 0.5 * qd @ Ddot @ qd + (J @ qd) @ Kp @ (x - x_d)


def test_the_papers_candidate_misses_the_contact_power(robot):
    a = lk.analyze(_loop(robot), candidate="paper")
    assert a.verdict == "fails"
    failing = [s for s in a.steps if s.verdict == "fails"]
    assert len(failing) == 1 and failing[0].justification.startswith("the paper's conclusion")
    assert all(s.verdict == "holds" for s in a.steps if s.kind not in ("given",) and s is not failing[0])
    cond = {c.name: c for c in a.conditions}["Vdot <= 0 along the loop (the paper's candidate (60))"]
    assert cond.verdict == "fails"
    cx = cond.counterexample
    assert sp.Rational(cx["Vdot"]) > 0
    # independently: d/dt V along the closed loop at that state, from the model's numbers
    q = np.array(cx["q"], float)
    qd = np.array([float(sp.Rational(v)) for v in cx["qdot"]])
    vd = _true_vdot(robot, q, qd, np.array([0, 0, 0.73]), 2000 * np.eye(3), 400 * np.eye(6),
                    np.diag([0, 0, 20000.0]), np.array([0, 0, 0.72]))
    assert vd > 0 and abs(vd - float(sp.Rational(cx["Vdot"]))) < 1e-6 * abs(vd)


def test_the_energy_candidate_holds_and_gives_the_steady_cutting_force(robot):
    loop = _loop(robot)
    a = lk.analyze(loop)
    assert a.verdict == "holds"
    v = lk.verify(loop)
    assert v["verdict"] == "holds"
    claims = {c["name"]: c for c in v.to_dict()["claims"]}
    steady = next(c for n, c in claims.items() if n.startswith("steady state in contact"))
    assert "(0, 0, 200/11)" in steady["detail"]  # F = k_e k_p / (k_p + k_e) (x_d - x_e) = 20000*2000/22000 * 0.01
    reach = next(c for n, c in claims.items() if n.startswith("x̄ reachable"))
    assert reach["verdict"] == "holds"
    bounds = next(c for n, c in claims.items() if n.startswith("d_min I <= D(q)"))
    assert bounds["verdict"] == "holds" and "workspace box" in bounds["name"]


def test_a_set_point_out_of_the_workspace_is_refused(robot):
    far = _loop(robot, (0, 0, sp.Integer(2)), env="spring:K=diag(0,0,20000),x=0,0,2")
    v = lk.verify(far)
    assert v["verdict"] == "fails"
    reach = next(c for c in v.to_dict()["claims"] if c["name"].startswith("x̄ reachable"))
    assert reach["verdict"] == "fails" and "no pose of the workspace box" in reach["detail"]


def test_the_law_on_a_serial_arm(robot):
    loop = close_loop(lk.load_robot("planar2"), "stiffness-jd", {"K_p": "100", "K_v": "10"},
                      environment="spring:K=diag(1000,1000),x=1.2,0.3", target=[sp.Rational(6, 5), sp.Rational(2, 5)])
    assert lk.analyze(loop).verdict == "holds"
    assert lk.analyze(loop, candidate="paper").verdict == "fails"


def test_milling_simulation_leg_forces_and_steady_force(robot):
    from lyapkit.simulate import simulate
    from lyapkit.simulate.reference import parse_task_target

    loop = _loop(robot)
    _, line = parse_task_target("line:from=-0.03,0,0.73,to=0.03,0,0.73,T=1.5", loop.task)
    tr = simulate(loop, reference=line, duration=4.0, x0=[-0.03, 0, 0.52, 0, 0, 0] + [0] * 6)
    s = tr.summary()
    assert s["platform"]["within_limits"] and s["verdict"] == "holds"
    # the leg forces carry the generalized forces: J(x)^T f = u at every sample
    pk = platform_kinematics(robot)
    for k in range(0, len(tr.t), 400):
        assert np.allclose(pk.jacobian(tr.q[k]).T @ tr.legs["forces"][k], tr.u[k], atol=1e-8)
    # after the line ends the cutting force settles at the derived steady value
    sf = s["steady_force"]
    assert sf["derived"] == pytest.approx([0, 0, 200 / 11])
    assert np.allclose(sf["final"], sf["derived"], atol=0.02 * 200 / 11)


def test_leaving_the_leg_limits_fails_the_run(robot, tmp_path):
    from lyapkit.simulate import simulate
    from lyapkit.simulate.contact import TaskTarget

    loop = close_loop(robot, "stiffness-jd", GAINS, target=[0, 0, sp.Rational(95, 100)])
    tr = simulate(loop, reference=TaskTarget((0.0, 0.0, 0.95), ("x", "y", "z")), duration=2.0,
                  x0=[0, 0, 0.5, 0, 0, 0] + [0] * 6, certify=False)
    s = tr.summary()
    assert not s["platform"]["within_limits"] and s["verdict"] == "fails"
    assert max(s["platform"]["length_max"]) > 0.8


def test_cli_derive_and_simulate(tmp_path):
    from conftest import run_inprocess as cli_run

    run = cli_run(["derive", "stiffness-jd", "--robot", "stewart", "--candidate", "paper", "--environment", ENV,
                   "--gain", "K_p=2000", "--gain", "K_v=400", "--target", "0,0,0.73", "--format", "json"])
    assert run.code == 1, run.stderr
    assert json.loads(run.stdout)["verdict"] == "fails"
    png = tmp_path / "mill.png"
    run = cli_run(["simulate", "stiffness-jd", "--robot", "stewart", "--environment", ENV, "--gain", "K_p=2000",
                   "--gain", "K_v=400", "--target", "line:from=-0.03,0,0.73,to=0.03,0,0.73,T=1.5", "--duration", "2",
                   "--x0", "q=-0.03,0,0.52,0,0,0", "--plot", str(png)])
    assert run.code == 0, run.stderr + run.stdout
    assert "leg lengths within their limits" in run.stdout and "steady force" in run.stdout
    assert png.stat().st_size > 10_000


def test_every_verdict_on_a_platform_is_bounded_to_its_workspace_box(robot):
    v = lk.verify(close_loop(robot, "pd-gravity", {"Kp": "100", "Kd": "20"}))
    assert v["verdict"] == "holds"
    assert any("workspace box" in h for h in v.to_dict()["hypotheses"])


def test_a_platform_certificate_rechecks_and_an_edited_one_fails(robot, tmp_path):
    from conftest import run_inprocess as cli_run

    cert = tmp_path / "c.json"
    run = cli_run(["verify", "stiffness-jd", "--robot", "stewart", "--environment", ENV, "--gain", "K_p=2000",
                   "--gain", "K_v=400", "--target", "0,0,0.73", "--certificate", str(cert)])
    assert run.code == 0, run.stderr
    assert cli_run(["recheck", str(cert)]).code == 0
    bad = tmp_path / "bad.json"
    text = cert.read_text()
    assert "200/11" in text
    bad.write_text(text.replace("200/11", "200/10"))  # the steady cutting force, edited
    assert cli_run(["recheck", str(bad)]).code == 1
