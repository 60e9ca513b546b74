"""Closed-loop simulation (issue 5): integrators against independent references, the checks on a run, batches."""

from __future__ import annotations

import numpy as np
import pytest
import sympy as sp

import lyapkit as lk
from lyapkit.control import close_loop
from lyapkit.errors import InputError
from lyapkit.simulate import (
    ClosedLoopSystem,
    Reference,
    Simulator,
    check_envelope,
    check_monotone,
    simulate,
    simulate_batch,
)
from lyapkit.simulate.translate import sine_trajectory, sympy_law

LS = {"Kd": "50", "Lambda": "5"}


@pytest.fixture(scope="module")
def planar2():
    return lk.load_robot("planar2")


def test_computed_torque_matches_the_analytic_error_solution(planar2):
    """Exact model: e(t) solves eddot + Kv edot + Kp e = 0 per joint; the simulation agrees to 1e-8."""
    from scipy.linalg import expm

    Kp, Kv = (100, 64), (20, 10)  # joint 1 critically damped, joint 2 underdamped
    loop = close_loop(planar2, "computed-torque", {"Kp": "diag(100, 64)", "Kv": "diag(20, 10)"})
    ref = Reference.sine(2, amp=[0.5, 0.3], freq=[0.25, 0.4])
    x0 = [0.3, -0.2, 0.1, 0.5]
    run = simulate(loop, reference=ref, x0=x0, duration=3.0, output_step=0.01, certify=False)
    assert run.diverged is None
    qd0, qdd0 = ref.at([0.0])
    for i in range(2):
        A = np.array([[0.0, 1.0], [-Kp[i], -Kv[i]]])
        z0 = np.array([x0[i] - qd0[0, i], x0[2 + i] - qdd0[0, i]])
        exact = np.array([expm(A * t) @ z0 for t in run.t])
        assert np.max(np.abs(run.e[:, i] - exact[:, 0])) < 1e-8
        assert np.max(np.abs(run.edot[:, i] - exact[:, 1])) < 1e-7
    # and the check can fail: the wrong gains do not match
    A = np.array([[0.0, 1.0], [-90.0, -20.0]])
    z0 = np.array([x0[0] - qd0[0, 0], x0[2] - qdd0[0, 0]])
    wrong = np.array([expm(A * t) @ z0 for t in run.t])
    assert np.max(np.abs(run.e[:, 0] - wrong[:, 0])) > 1e-4


def test_li_slotine_sine_V_monotone_and_certified_envelope(planar2):
    loop = close_loop(planar2, "li-slotine", LS)
    run = simulate(loop, duration=5.0)
    s = run.summary()
    assert s["certified"] and s["rate"] > 0 and s["checks_enforced"]
    assert s["V_monotone"] and s["envelope_held"] and s["verdict"] == "holds"
    assert s["max_Vdot"] <= 1e-9 * s["V0"]
    # Vdot from the chain rule along the run equals -z^T Q z of the derivation
    Lam, Kd = 5.0, 50.0
    Q = np.block([[Lam * Kd * Lam * np.eye(2), np.zeros((2, 2))], [np.zeros((2, 2)), Kd * np.eye(2)]])
    z = np.hstack([run.e, run.edot])
    assert np.allclose(run.Vdot, -np.einsum("ki,ij,kj->k", z, Q, z), rtol=1e-9, atol=1e-9)
    # the check fails when the claimed rate is too fast for the run
    run.certificate = dict(run.certificate, rate=run.certificate["rate"] * 10)
    bad = run.summary()
    assert bad["envelope_held"] is False and bad["verdict"] == "fails"


def test_monotone_and_envelope_checks_fail_on_bad_data():
    t = np.linspace(0, 1, 11)
    V = np.exp(-t)
    assert check_monotone(V)["verdict"] == "holds"
    V2 = V.copy()
    V2[5] = V[4] * 1.01
    r = check_monotone(V2)
    assert r["verdict"] == "fails" and r["at_index"] == 4
    assert check_envelope(t, V, 0.9)["verdict"] == "holds"
    bad = check_envelope(t, V, 1.5)
    assert bad["verdict"] == "fails" and bad["at_t"] > 0


def test_model_mismatch_bounded_and_compared_with_computed_torque(planar2):
    plant = lk.load_robot("planar2", {"m2": sp.Rational(3, 2), "I2": sp.Rational(1, 8)})
    ls = simulate(close_loop(planar2, "li-slotine", LS), plant=plant, duration=10.0)
    ct = simulate(close_loop(planar2, "computed-torque", {"Kp": "100", "Kv": "20"}), plant=plant, duration=10.0)
    for run in (ls, ct):
        s = run.summary()
        assert not s["diverged"] and s["max_error"] < 0.2
        assert not s["checks_enforced"] and "mismatch" in s["not_applicable"]
        assert s["final_error"] > 1e-6  # mismatch leaves a tracking error (the exact model converges to ~0)
    exact = simulate(close_loop(planar2, "li-slotine", LS), duration=10.0, certify=False).summary()
    assert exact["final_error"] < 1e-8


def test_batch_of_100_initial_conditions_equals_single_runs(planar2):
    loop = close_loop(planar2, "li-slotine", LS)
    rng = np.random.default_rng(7)
    x0s = np.hstack([rng.uniform(-1, 1, (100, 2)), rng.uniform(-1, 1, (100, 2))])
    batch = simulate_batch(loop, x0s, rate=1000, duration=1.0, output_step=0.01)
    system = ClosedLoopSystem(loop)
    single = Simulator(system, rate=1000, output_step=0.01)
    p = system.param_vector()
    for b in range(100):
        raw = single.run(x0s[b], p, 1.0)
        assert np.array_equal(raw.x[:, 0, :], np.hstack([batch[b].q, batch[b].qd]))
    # cvodes batches (CasADi map over the integrator) agree with single runs as well
    cb = simulate_batch(loop, x0s[:5], duration=1.0, output_step=0.01)
    for b in range(5):
        one = simulate(loop, x0=x0s[b], duration=1.0, output_step=0.01, certify=False)
        assert np.allclose(cb[b].q, one.q, rtol=0, atol=1e-12)


def test_batch_of_gain_sets(planar2):
    loop = close_loop(planar2, "li-slotine", LS)
    sets = [{"Kd": str(k), "Lambda": "5"} for k in (10, 50, 1000)]
    runs = simulate_batch(loop, gain_sets=sets, rate=1000, duration=2.0)
    s = [r.summary() for r in runs]
    assert s[0]["rms_error"] > s[1]["rms_error"]  # stiffer gains track better ...
    assert not s[0]["diverged"] and not s[1]["diverged"]
    # ... until the sampled loop goes unstable: K_d / d_min ~ 15000/s at 1 kHz is past RK4/ZOH's limit
    assert s[2]["diverged"] and s[2]["verdict"] == "fails"
    one = simulate(close_loop(planar2, "li-slotine", sets[1]), rate=1000, duration=2.0, certify=False)
    assert np.array_equal(one.q, runs[1].q)


def test_zero_order_hold_against_a_numpy_reference(planar2):
    """RK4 with the torque held over each sample, written out in numpy from the sympy model."""
    loop = close_loop(planar2, "li-slotine", LS)
    rate, steps = 1000.0, 40
    run = simulate(loop, rate=rate, duration=steps / rate, certify=False)
    traj = sine_trajectory(2)
    t_sym = traj[0]
    args = [t_sym, *planar2.q, *planar2.qd]
    u_f = sp.lambdify(args, sympy_law(loop, traj), "numpy")
    p = planar2.params
    D_f = sp.lambdify(planar2.q, planar2.D.subs(p), "numpy")
    h_f = sp.lambdify([*planar2.q, *planar2.qd], ((planar2.C + planar2.B) * sp.Matrix(planar2.qd) + planar2.g).subs(p), "numpy")

    def f(x, u):
        qdd = np.linalg.solve(np.array(D_f(*x[:2]), float), u - np.array(h_f(*x), float).ravel())
        return np.concatenate([x[2:], qdd])

    x, h = np.zeros(4), 1 / rate
    for k in range(steps):
        u = np.array(u_f(k * h, *x), float).ravel()
        assert np.allclose(run.u[k], u, rtol=1e-12, atol=1e-10)
        k1 = f(x, u)
        k2 = f(x + h / 2 * k1, u)
        k3 = f(x + h / 2 * k2, u)
        k4 = f(x + h * k3, u)
        x = x + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        assert np.allclose(np.hstack([run.q[k + 1], run.qd[k + 1]]), x, rtol=1e-11, atol=1e-12)


def test_saturation_is_applied_and_reported(planar2):
    loop = close_loop(planar2, "li-slotine", LS)
    run = simulate(loop, torque_limit=[30, 30], duration=2.0)
    s = run.summary()
    assert s["max_torque"] <= 30 + 1e-12 and s["saturated_fraction"] > 0
    assert not s["checks_enforced"] and "saturated" in s["not_applicable"]


def test_unstable_gains_diverge(planar2):
    loop = close_loop(planar2, "computed-torque", {"Kp": "-50", "Kv": "10"})
    run = simulate(loop, duration=10.0, certify=False)
    s = run.summary()
    assert s["diverged"] and 0 < s["diverged_at"] < 10 and s["verdict"] == "fails"


def test_compiled_equals_interpreted(planar2):
    loop = close_loop(planar2, "li-slotine", LS)
    a = simulate(loop, rate=500, duration=1.0, certify=False)
    b = simulate(loop, rate=500, duration=1.0, certify=False, compile=False)
    assert a.compiled and not b.compiled and "interpreted" in b.note
    assert np.allclose(a.q, b.q, rtol=1e-12, atol=1e-13)


def test_kernel_threads_and_fallback_agree(planar2, monkeypatch):
    """The SIMD kernel with 1 or 2 threads, and CasADi's generated code when there is no kernel, agree."""
    import lyapkit.simulate.kernel as kernel

    loop = close_loop(planar2, "li-slotine", LS)
    system = ClosedLoopSystem(loop)
    x0 = np.array([0.2, -0.1, 0.0, 0.3])
    p = system.param_vector()
    one = Simulator(system, rate=1000, threads=1)
    two = Simulator(system, rate=1000, threads=2)
    assert "SIMD kernel" in one.note
    a, b = one.run(x0, p, 1.0).x, two.run(x0, p, 1.0).x
    assert np.array_equal(a, b)

    def unsupported(*args, **kw):
        raise kernel.UnsupportedBody("test")

    monkeypatch.setattr(kernel, "kernel_source", unsupported)
    fallback = Simulator(system, rate=1000)
    assert fallback.kernel is None and "no SIMD kernel (test)" in fallback.note and fallback.compiled
    assert np.allclose(fallback.run(x0, p, 1.0).x, a, rtol=1e-12, atol=1e-13)


def test_codegen_cache_and_fallbacks(planar2, monkeypatch, tmp_path):
    from lyapkit.simulate.compile import compiled

    monkeypatch.setenv("LYAPKIT_CACHE_DIR", str(tmp_path))
    system = ClosedLoopSystem(close_loop(planar2, "li-slotine", LS))
    f1, ok1, note1 = compiled(system.ode)
    f2, ok2, note2 = compiled(system.ode)
    assert ok1 and ok2 and "cached" not in note1 and "cached" in note2
    assert len(list((tmp_path / "casadi").glob("*.so"))) == 1
    x, p = np.array([0.1, 0.2, 0.3, 0.4]), system.param_vector()
    assert np.allclose(np.array(f1(0.5, x, p)), np.array(system.ode(0.5, x, p)), rtol=1e-13)
    monkeypatch.setenv("CC", "no-such-compiler-xyz")
    f3, ok3, note3 = compiled(system.outputs)
    assert not ok3 and "no C compiler" in note3 and f3 is system.outputs
    monkeypatch.delenv("CC")
    monkeypatch.setenv("LYAPKIT_NO_COMPILE", "1")
    assert compiled(system.ode)[1] is False


def test_entry_point_calls_the_generated_c(monkeypatch, tmp_path):
    import casadi as ca

    from lyapkit.simulate.compile import EntryPoint, compile_function, find_compiler

    if find_compiler() is None:
        pytest.skip("no C compiler")
    monkeypatch.setenv("LYAPKIT_CACHE_DIR", str(tmp_path))
    x, y = ca.SX.sym("x", 3), ca.SX.sym("y", 2)
    fn = ca.Function("lk_entry_test", [x, y], [ca.vertcat(ca.sin(x[0]) * y[1], x[1] + x[2]), x * y[0]])
    path, note = compile_function(fn)
    assert path is not None, note
    ep = EntryPoint(path, fn)
    ep.inputs[0][:] = [0.3, 1.0, 2.0]
    ep.inputs[1][:] = [-2.0, 5.0]
    ep.run()
    want = fn([0.3, 1.0, 2.0], [-2.0, 5.0])
    assert np.array_equal(ep.outputs[0], np.array(want[0]).ravel())
    assert np.array_equal(ep.outputs[1], np.array(want[1]).ravel())
    # the library must be the function's: another name is not in it, another signature is refused
    z = ca.SX.sym("z", 3)
    with pytest.raises(OSError, match="lk_other"):
        EntryPoint(path, ca.Function("lk_other", [x, y], [x, x]))
    with pytest.raises(ValueError, match="2 inputs and 2 outputs, lk_entry_test has 1"):
        EntryPoint(path, ca.Function("lk_entry_test", [z], [z, z]))
    assert compile_function(fn, enabled=False) == (None, "compilation switched off")


def test_reference_and_option_errors(planar2):
    loop = close_loop(planar2, "li-slotine", LS)
    with pytest.raises(InputError, match="--rate"):
        simulate(loop, rate=1000, integrator="cvodes", certify=False)
    with pytest.raises(InputError, match="--duration"):
        simulate(loop, duration=-1, certify=False)
    with pytest.raises(InputError, match="--torque-limit"):
        simulate(loop, torque_limit=[1, -1], certify=False)
    with pytest.raises(InputError, match="numeric gains"):
        ClosedLoopSystem(close_loop(planar2, "li-slotine"))
    with pytest.raises(InputError, match="setpoint"):
        ClosedLoopSystem(close_loop(planar2, "pd-gravity", {"Kp": 10, "Kd": 5}), reference=Reference.sine(2))


def test_setpoint_regulation_pd_gravity(planar2):
    loop = close_loop(planar2, "pd-gravity", {"Kp": "100", "Kd": "20"})
    run = simulate(loop, reference=Reference.setpoint([0.5, -0.3]), duration=5.0)
    s = run.summary()
    assert s["certified"] and s["checks_enforced"] and s["V_monotone"] and s["final_error"] < 1e-4
    assert s["rate"] is None and s["envelope_held"] is None  # LaSalle: no rate is claimed


def test_trajectory_outputs(planar2, tmp_path):
    run = simulate(close_loop(planar2, "li-slotine", LS), duration=0.5, certify=False)
    text = run.to_csv(tmp_path / "run.csv")
    header = text.splitlines()[0].split(",")
    assert header[:3] == ["t", "q1", "q2"] and header[-2:] == ["V", "Vdot"]
    data = np.loadtxt(tmp_path / "run.csv", delimiter=",", skiprows=1)
    assert data.shape == (len(run.t), len(header)) and np.allclose(data[:, 1], run.q[:, 0], rtol=0, atol=0)
    d = run.to_dict()
    assert d["samples_data"]["t"][-1] == pytest.approx(0.5)
    for ext, magic in ((".png", b"\x89PNG"), (".pdf", b"%PDF"), (".svg", b"<?xml")):
        run.plot(tmp_path / f"fig{ext}")
        assert (tmp_path / f"fig{ext}").read_bytes()[:len(magic)] == magic
    with pytest.raises(InputError, match=r"\.png, \.pdf or \.svg"):
        run.plot(tmp_path / "fig.jpg")
    assert not (tmp_path / "fig.jpg").exists()


@pytest.mark.parametrize("robot", ["planar3", "puma560"])
def test_larger_robots_simulate(robot):
    r = lk.load_robot(robot)
    loop = close_loop(r, "li-slotine", {"Kd": "20", "Lambda": "5"})
    run = simulate(loop, duration=2.0, certify=False)
    s = run.summary()
    assert not s["diverged"] and s["V_monotone"] and s["final_error"] < s["max_error"]


def test_cvodes_batch_member_diverges_alone(planar2):
    loop = close_loop(planar2, "computed-torque", {"Kp": "100", "Kv": "20"})
    runs = simulate_batch(loop, gain_sets=[{"Kp": "100", "Kv": "20"}, {"Kp": "-50", "Kv": "10"}],
                          integrator="cvodes", duration=5.0)
    assert runs[0].diverged is None and runs[0].summary()["final_error"] < 1e-6
    assert runs[1].diverged is not None and runs[1].summary()["verdict"] == "fails"


def test_running_minimum_stops_creeping_increases():
    V = np.exp(0.9e-6 * np.arange(1_000_000))  # each step within 1e-6 relative, 2.46x in total
    assert check_monotone(V)["verdict"] == "fails"


def test_start_on_the_reference_is_not_a_false_failure(planar2):
    """V(0) = 0 (q = q_d, qd = qd_d at t = 0): V stays at integration-noise level, which is not an increase."""
    loop = close_loop(planar2, "li-slotine", LS)
    run = simulate(loop, x0=[0, 0, np.pi / 4, np.pi / 4], duration=2.0)
    s = run.summary()
    assert s["V0"] < 1e-20 and s["checks_enforced"] and s["V_monotone"] and s["verdict"] == "holds"


def test_enforcement_conditions(planar2):
    loop = close_loop(planar2, "li-slotine", LS)
    limited = simulate(loop, torque_limit=[1e4, 1e4], duration=1.0).summary()
    assert limited["saturated_fraction"] == 0 and not limited["checks_enforced"]
    assert "torque limit" in limited["not_applicable"]
    fixed = simulate(loop, integrator="rk4", duration=1.0).summary()
    assert not fixed["checks_enforced"] and "fixed-step RK4" in fixed["not_applicable"]
    unverified = simulate(loop, duration=1.0, certify=False).summary()
    assert unverified["certified"] is None and not unverified["checks_enforced"]
    # an identical model loaded again is not a mismatch; a different mass is
    same = ClosedLoopSystem(loop, plant=lk.load_robot("planar2"))
    other = ClosedLoopSystem(loop, plant=lk.load_robot("planar2", {"m2": 2}))
    assert not same.mismatch and other.mismatch


def test_prismatic_limits_are_respected_or_reported():
    rp = lk.load_robot("rp")
    loop = close_loop(rp, "li-slotine", LS)
    ok = simulate(loop, duration=2.0).summary()
    assert ok["checks_enforced"] and ok["verdict"] == "holds"
    out = simulate(loop, reference=Reference.sine(2, amp=[0.5, 0.5], offset=[0, 0.6]), duration=2.0).summary()
    assert not out["checks_enforced"] and "q2 leaves its limits" in out["not_applicable"]


@pytest.mark.parametrize("value, off", [
    ("1", True), ("true", True), ("YES", True), (" on ", True),
    ("0", False), ("false", False), ("No", False), ("off", False), ("", False), (None, False)])
def test_no_compile_env_is_a_boolean(monkeypatch, value, off):
    """LYAPKIT_NO_COMPILE=0 used to switch compilation off (any non-empty text did)."""
    from lyapkit.simulate.compile import compiled, switched_off

    if value is None:
        monkeypatch.delenv("LYAPKIT_NO_COMPILE", raising=False)
    else:
        monkeypatch.setenv("LYAPKIT_NO_COMPILE", value)
    assert (switched_off() is not None) is off
    assert switched_off(enabled=False) is not None
    if off:
        import casadi as ca

        x = ca.SX.sym("x")
        fn = ca.Function("f_no_compile", [x], [2 * x])
        assert compiled(fn) == (fn, False, "interpreted CasADi function (compilation switched off by "
                                           "LYAPKIT_NO_COMPILE)")


@pytest.mark.parametrize("value", ["2", "maybe", "disable"])
def test_no_compile_env_refuses_other_values(monkeypatch, value):
    from lyapkit.simulate.compile import switched_off

    monkeypatch.setenv("LYAPKIT_NO_COMPILE", value)
    with pytest.raises(InputError, match=f"LYAPKIT_NO_COMPILE='{value}': expected 1, true, yes or on"):
        switched_off()
