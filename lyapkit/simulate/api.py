"""``simulate`` and ``simulate_batch``: a closed loop in, :class:`Trajectory` objects out."""

from __future__ import annotations

import numpy as np

from ..errors import InputError, ModelError
from ..verdict import HOLDS
from .run import DIVERGENCE_BOUND, Simulator
from .system import ClosedLoopSystem
from .trajectory import NOISE, Trajectory

__all__ = ["simulate", "simulate_batch", "certificate_for"]


def certificate_for(loop, candidate=None):
    """What ``verify`` certifies for the loop: verdict and rate (the V envelope V(0) exp(-rate t))."""
    from ..certify.verify import verify

    res = verify(loop, candidate)
    return {"certified": res["verdict"] == HOLDS, "verdict": res["verdict"], "rate": res["rate"],
            "rate_exact": res["rate_exact"], "envelope": res["envelope"]}


def _x0(x0, system):
    n = system.n
    if x0 is None:
        return system.default_x0()
    x0 = np.asarray(x0, float).ravel()
    if x0.shape not in ((2 * n,), (system.nx,)) or not np.all(np.isfinite(x0)):
        raise InputError(f"--x0: expected q and qd with {n} finite values each")
    if system.plant.chain.platform is not None and not abs(x0[4]) < np.pi / 2:
        raise InputError(f"--x0: theta = {x0[4]:.6g} is at or past pi/2: the platform's z-y-x angles (and M(x)) are "
                         "singular at theta = +-pi/2")
    if np.abs(x0).max() > DIVERGENCE_BOUND / 10:
        raise InputError(f"--x0: |q|, |qd| must be below {DIVERGENCE_BOUND / 10:g} (beyond {DIVERGENCE_BOUND:g} "
                         "a run counts as diverged)")
    return system.full_state(x0)


def _trajectory(system, sim, raw, b, p, certificate=None, gains=None):
    """Member b of a raw run as a :class:`Trajectory`, with its outputs, noise allowance and applicability."""
    import casadi as ca

    n = system.n
    X = raw.x[:, b, :]
    N = X.shape[0]
    out = system.outputs.map(N)(ca.DM(raw.t).T, ca.DM(X.T), ca.repmat(ca.DM(p), 1, N))
    o = dict(zip(system.output_names, (np.array(v).T for v in out)))
    q_d, qd_d, u, u_raw, V, Vdot, dV = (o.get(k) for k in ("q_d", "qd_d", "u", "u_raw", "V", "Vdot", "dV"))
    task = {}
    if system.state_names:  # the law's own states, by name (e.g. xi: the force-error integral)
        W, off, states = X[:, 2 * n:], 0, {}
        for name, k in system.state_names:
            states[name] = W[:, off:off + k]
            off += k
        task["states"] = states
    if system.force is not None:
        task["force_reference"] = {"f_d": list(system.force), "note": system.force_note}
    if system.task is not None:
        env = system.environment
        task |= {"x": o["x_task"], "x_d": o["x_d"], "F_e": o["F_e"], "contact": o["contact"].ravel() > 0.5,
                "task_coords": tuple(system.task.coords),
                "environment": None if env is None else {
                    "kind": env.kind, "text": env.text, "unilateral": env.unilateral,
                    "simulated": env.describe(),
                    "nominal": system.environment_note or None,
                    "contact_omega": getattr(sim, "contact_omega", None)}}
    if system.plant.chain.platform is not None:
        task["legs"] = leg_record(system.plant, X[:, :n], u)
    spring = system.controller.steady_spring
    if system.task is not None and system.environment is not None and spring is not None:
        task["steady_force"] = steady_force(system.loop, spring, o["x_d"][-1])
    # the state's error: CVODES' tolerances; fixed-step RK4 (observations only) gets CVODES' defaults
    rt, at = (sim.reltol, sim.abstol) if sim.integrator == "cvodes" else (1e-10, 1e-12)
    slack = dV.ravel() * NOISE * (rt * np.max(np.abs(X), axis=1) + at)
    tr = Trajectory(
        controller=system.controller.name, robot=system.plant.name, t=raw.t, q=X[:, :n], qd=X[:, n:2 * n],
        q_d=q_d, qd_d=qd_d, u=u, u_raw=u_raw, V=V.ravel(), Vdot=Vdot.ravel(), integrator=sim.description,
        compiled=sim.compiled, note=sim.note, reference=system.reference, candidate=system.candidate.name,
        stopped=raw.stops[b], torque_limit=system.torque_limit, certificate=certificate, V_slack=slack,
        joint_kinds=tuple(system.plant.kinds), **task,
        gains=gains or {k: str(G.matrix.tolist()) for k, G in system.loop.gains.items()})
    tr.applicable = _not_applicable(system, sim, tr)
    tr.V_partial = V_partial(system, X[0], p)
    return tr


def leg_record(robot, Q, U):
    """A platform's leg lengths l_i(x) and leg forces f = J(x)^-T u at the samples (u the generalized forces)."""
    from ..parallel import platform_kinematics

    pk = platform_kinematics(robot)
    N = Q.shape[0]
    L, F = np.full((N, 6), np.nan), np.full((N, 6), np.nan)
    for k in range(N):
        if not (np.all(np.isfinite(Q[k])) and np.all(np.isfinite(U[k]))):
            continue
        L[k] = pk.lengths(Q[k])
        try:
            F[k] = pk.leg_forces(Q[k], U[k])
        except ModelError:  # J singular or a leg of zero length: the forces are not determined (left NaN)
            pass
    return {"lengths": L, "forces": F, "limits": pk.limits}


def steady_force(loop, spring, x_d):
    """F̄_e = K_e (K + K_e)^-1 K (x_d - x_e) at the set point x_d (floats, taken exactly), K the law's spring
    ``spring`` toward x_d: :func:`lyapkit.control.interaction.steady_state` at the environment's simulated corner
    (an interval stiffness at its upper end); None when K + K_e is singular there."""
    from fractions import Fraction

    import sympy as sp

    from ..control.interaction import steady_state

    env = loop.environment
    nominal = env.nominal() if env is not None else {}
    xd = sp.Matrix([sp.Rational(Fraction(float(v))) for v in np.ravel(x_d)])
    st = next(r for r in steady_state(loop, spring, x_d=xd) if r["vertex"] == nominal)
    return None if st.get("singular") else [float(v) for v in st["F"]]


def V_partial(system, x0, p):
    """Why V(t) does not measure the whole state (None when it does): the law's states are not in V, or V is only
    semidefinite in the joint velocities at the start (e.g. a selection of task directions)."""
    why = []
    if system.V_ignores_states:
        why.append(f"V does not involve the law's own states ({', '.join(k for k, _ in system.state_names)})")
    H = np.array(system.V_velocity_hessian(0.0, x0, p), dtype=float)
    ev = np.linalg.eigvalsh((H + H.T) / 2)
    if ev.size and not ev.min() > 1e-9 * max(abs(ev).max(), 1e-300):
        why.append("V is only semidefinite in the joint velocities (it covers some directions of the motion)")
    return "; ".join(why) or None


def _not_applicable(system, sim, tr):
    """Why the certificate does not speak about this run (None when it does)."""
    reasons = []
    ref = system.reference
    if system.loop.setpoint and getattr(ref, "moving", False):
        reasons.append("moving target x_d(t): the certificate covers only a constant set point")
    if getattr(system, "plant_environment", False):
        reasons.append("the plant's environment differs from the one the loop was analysed with")
    if not system.law_task and system.environment is not None:
        reasons.append("the plant touches an environment the joint-space analysis does not model")
    if system.mismatch:
        reasons.append("model mismatch (the plant's model differs from the controller's)")
    if sim.rate:
        reasons.append("sampled control (zero-order hold); the certificate is for continuous control")
    elif sim.integrator == "rk4":
        reasons.append("fixed-step RK4 (its error is not controlled; use cvodes for the checks)")
    for i, (lo, hi) in system.outside_limits(tr.q):
        reasons.append(f"q{i + 1} leaves its limits [{lo:g}, {hi:g}], the range the D(q) bounds are certified on")
    if tr.saturated > 0:
        reasons.append("torques saturated")
    elif system.torque_limit is not None:
        reasons.append("a torque limit is set (saturation between samples would not be seen)")
    return "; ".join(reasons) or None


def simulate(loop, *, plant=None, reference=None, duration=10.0, x0=None, rate=None, integrator=None,
             step=None, output_step=None, torque_limit=None, candidate=None, compile=True, certify=True,
             substeps=1, environment=None, task=None, certificate=None) -> Trajectory:
    """Simulate a closed loop with numeric gains.

    Parameters
    ----------
    loop : ClosedLoop
        Controller, its model and gains.
    plant : Manipulator, optional
        The true robot (model mismatch when its parameters differ).
    reference : Reference, TaskTarget, TaskLine or IKPath, optional
        A joint reference, a task-space set point or line x_d(t) (task-space
        controllers), or the inverse-kinematics joint path of a line
        (:func:`lyapkit.simulate.reference.ik_path`, joint-space controllers).
    duration : float
        Seconds.
    x0 : array, optional
        (q, qd) at t = 0 (default: at rest at q = 0, or mid-range for a prismatic joint whose limits exclude 0).
    rate : float, optional
        Control rate in Hz (zero-order hold, RK4).
    certify : bool
        Run :func:`lyapkit.verify` and check V(t) and the certified envelope on the run.
    certificate : dict, optional
        What verify already certified for this loop (:func:`certificate_for`): used instead of verifying
        again (e.g. by a report that has just verified the loop).
    environment : Environment or str, optional
        The surface the plant really touches (default: the loop's environment,
        the controller's assumption); also puts a joint-space loop in contact.
    task : TaskSpace or str, optional
        The task coordinates of that contact for a joint-space loop.

    Examples
    --------
    >>> import lyapkit as lk
    >>> loop = lk.close_loop(lk.load_robot("planar2"), "computed-torque", {"Kp": 100, "Kv": 20})
    >>> run = simulate(loop, duration=1.0, certify=False)
    >>> run.summary()["final_error"] < 1e-3
    True
    """
    system = ClosedLoopSystem(loop, plant=plant, reference=reference, torque_limit=torque_limit,
                              candidate=candidate, environment=environment, task=task)
    sim = Simulator(system, integrator=integrator, rate=rate, step=step, output_step=output_step,
                    compile=compile, substeps=substeps)
    p = system.param_vector()
    start = _x0(x0, system)
    system.check_start(start, p)
    sim.check_work(start, p, duration)
    raw = sim.run(start, p, duration)
    cert = certificate if certificate is not None else (certificate_for(loop, candidate) if certify else None)
    return _trajectory(system, sim, raw, 0, p, cert)


def simulate_batch(loop, x0s=None, gain_sets=None, *, plant=None, reference=None, duration=10.0, rate=None,
                   integrator=None, step=None, output_step=None, torque_limit=None, candidate=None, compile=True,
                   threads=None, environment=None, task=None):
    """Many initial states and/or gain sets at once; a list of :class:`Trajectory`.

    ``x0s`` is (B, 2n); ``gain_sets`` a list of B gain dicts as for
    :func:`lyapkit.close_loop`. Either may be None (then the other sets B).
    The members are integrated together by the same compiled code as single
    runs (the SIMD kernel for RK4, CasADi ``map`` of CVODES).
    """
    from ..control import close_loop

    system = ClosedLoopSystem(loop, plant=plant, reference=reference, torque_limit=torque_limit,
                              candidate=candidate, environment=environment, task=task)
    n = system.n
    if gain_sets is not None:
        loops = [close_loop(loop.robot, loop.controller, g, trajectory="setpoint" if loop.setpoint else "tracking",
                            task=loop.task, environment=loop.environment, target=loop.target)
                 for g in gain_sets]
        P = np.stack([system.param_vector(gains=lp.gains) for lp in loops])
    else:
        loops = None
        P = system.param_vector()[None, :]
    X0 = system.default_x0()[None, :] if x0s is None else np.asarray(x0s, float).reshape(-1, 2 * n)
    X0 = np.stack([_x0(row, system) for row in X0])
    B = max(len(X0), len(P))
    if len(X0) not in (1, B) or len(P) not in (1, B):
        raise InputError("simulate_batch: x0s and gain_sets must have the same length")
    X0 = np.broadcast_to(X0, (B, system.nx))
    P = np.broadcast_to(P, (B, system.n_p))
    for b in range(B):
        system.check_start(X0[b], P[b])
    sim = Simulator(system, integrator=integrator, rate=rate, step=step, output_step=output_step, batch=B,
                    compile=compile, threads=threads)
    sim.check_work(X0, P, duration)
    raw = sim.run(X0, P, duration)
    return [_trajectory(system, sim, raw, b, P[b], None,
                        None if loops is None else {k: str(G.matrix.tolist()) for k, G in loops[b].gains.items()})
            for b in range(B)]
