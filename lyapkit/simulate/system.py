"""The closed loop as CasADi functions: a plant, a controller, a reference and a Lyapunov candidate.

The plant and the controller are separate models of the same chain: the
controller evaluates its law with *its* parameters (estimates), the plant
integrates with the true ones (``--plant-param``), so model mismatch is the
two differing. Both come from the model's exact polynomials
(:class:`~lyapkit.simulate.translate.PolySX`); the law and the candidate V are
the controller's matrix expressions evaluated on CasADi values
(:func:`lyapkit.derivation.backends.evaluate`), the same data the derivation
checks (DESIGN.md decision 7).

Gains and the reference are *inputs* ``p`` of every function, not constants,
so one compiled function serves every gain set, every reference and every
member of a batch.

Functions (all CasADi SX, inputs ``t`` (1), ``x = (q, qd)`` (2n), ``p``):

* ``plant(x, u) -> xdot``: D qdd = u - C qd - B qd - g solved by an LDL^T
  factorisation inside the function (D is symmetric positive definite; no
  symbolic inverse);
* ``ode(t, x, p) -> xdot``: the two composed (continuous control);
* ``sample(t, x, p) -> (u, xdot)``: both at once (a zero-order-hold sample);
* ``outputs(t, x, p) -> (q_d, qd_d, u, u_raw, V, Vdot, |dV/dx|)``: Vdot by the chain
  rule along the true closed loop, dV/dx xdot + dV/dt, independent of the
  derivation's algebra.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import cached_property

import numpy as np
import sympy as sp

from ..errors import InputError
from .contact import nominal_environment
from .reference import TaskLine, line_sx

#: the default force reference of a force controller against a wall (N, into the wall along -n)
DEFAULT_FORCE = 10.0

__all__ = ["Reference", "ClosedLoopSystem", "model_values"]


@dataclass(frozen=True)
class Reference:
    """A desired trajectory q_d(t) = offset + amp sin(2 pi freq t), per joint (a setpoint has amp = 0)."""

    kind: str
    offset: tuple
    amp: tuple
    freq: tuple

    @classmethod
    def setpoint(cls, q):
        q = tuple(float(v) for v in q)
        return cls("setpoint", q, (0.0,) * len(q), (0.0,) * len(q))

    @classmethod
    def sine(cls, n, amp=None, freq=None, offset=None):
        def vec(v, default):
            v = [default] if v is None else list(v)
            if len(v) == 1:
                v = v * n
            if len(v) != n:
                raise InputError(f"--trajectory: expected 1 or {n} values, got {len(v)}")
            return tuple(float(x) for x in v)

        return cls("sine", vec(offset, 0.0), vec(amp, 0.5), vec(freq, 0.25))

    @property
    def n(self):
        return len(self.offset)

    def validate(self):
        """Refuse a reference a robot cannot follow within the divergence bound (an input error)."""
        from .run import DIVERGENCE_BOUND

        for o, a, f in zip(self.offset, self.amp, self.freq):
            if f < 0:
                raise InputError("--trajectory freq: expected non-negative frequencies")
            w = 2 * math.pi * f
            vals = (abs(o) + abs(a), abs(a) * w, abs(a) * w * w)
            if not all(math.isfinite(v) for v in vals) or max(vals[:2]) > DIVERGENCE_BOUND / 10:
                raise InputError(f"--trajectory: q_d or its rate would exceed {DIVERGENCE_BOUND / 10:g}; "
                                 "give a smaller amplitude, frequency or offset")
        return self

    def values(self):
        return [*self.offset, *self.amp, *self.freq]

    def describe(self):
        fmt = lambda v: ", ".join(f"{x:g}" for x in v)  # noqa: E731
        if self.kind == "setpoint":
            return f"setpoint q_d = ({fmt(self.offset)})"
        off = "" if not any(self.offset) else f"({fmt(self.offset)}) + "
        return f"q_d = {off}({fmt(self.amp)}) sin(2 pi ({fmt(self.freq)}) t)"

    def at(self, t):
        """q_d, qd_d at the times t (numpy), each (len(t), n)."""
        t = np.asarray(t, float)[:, None]
        o, a, f = (np.asarray(v, float)[None, :] for v in (self.offset, self.amp, self.freq))
        w = 2 * math.pi * f
        return o + a * np.sin(w * t), a * w * np.cos(w * t)


def _sx_reference(t, pr, n):
    """q_d, qd_d, qdd_d as SX from the reference inputs pr = (offset, amp, freq)."""
    import casadi as ca

    o, a, f = pr[:n], pr[n:2 * n], pr[2 * n:3 * n]
    w = 2 * math.pi * f
    s, c = ca.sin(w * t), ca.cos(w * t)
    return o + a * s, a * w * c, -a * w * w * s


def _ldl_solve(D, b):
    """Solve D x = b for symmetric positive definite D (lists of SX), by LDL^T without pivoting."""
    n = len(b)
    L = [[None] * n for _ in range(n)]
    d = [None] * n
    for j in range(n):
        acc = D[j][j]
        for k in range(j):
            acc = acc - L[j][k] * L[j][k] * d[k]
        d[j] = acc
        for i in range(j + 1, n):
            acc = D[i][j]
            for k in range(j):
                acc = acc - L[i][k] * L[j][k] * d[k]
            L[i][j] = acc / d[j]
    y = [None] * n
    for i in range(n):
        acc = b[i]
        for k in range(i):
            acc = acc - L[i][k] * y[k]
        y[i] = acc
    x = [None] * n
    for i in reversed(range(n)):
        acc = y[i] / d[i]
        for k in range(i + 1, n):
            acc = acc - L[k][i] * x[k]
        x[i] = acc
    return x


def model_values(robot, q, qd):
    """D, C, B, g, P of a model as SX lists (parameters folded to the model's values)."""
    import casadi as ca

    from .translate import PolySX

    b = PolySX(robot.ring, robot.params, q, qd)
    n = robot.n
    D = [[None] * n for _ in range(n)]
    for i in range(n):
        for j in range(i, n):
            D[i][j] = D[j][i] = b(robot.D_poly[i][j])
    C = [[b(robot.C_poly[i][j]) for j in range(n)] for i in range(n)]
    g = [[b(robot.g_poly[i])] for i in range(n)]
    B = [[b(robot.B_poly[i]) if i == j else ca.SX(0) for j in range(n)] for i in range(n)]
    return {"D": D, "C": C, "B": B, "g": g, "P": [[b(robot.P_poly)]]}


class _SimulationTools:
    """What a controller's ``simulation_values`` hook gets: the exact solvers it may need."""

    error = InputError

    @staticmethod
    def lyapunov_matrix(loop):
        from ..lyapunov.analysis import lyapunov_matrix

        return lyapunov_matrix(loop)


class ClosedLoopSystem:
    """A controller with numeric gains closed around a plant, as CasADi functions.

    Parameters
    ----------
    loop : ClosedLoop
        The controller, its model (estimates) and numeric gains.
    plant : Manipulator, optional
        The true robot (default: the controller's model, no mismatch).
    reference : Reference, optional
        Default: a 0.5 rad, 0.25 Hz sine (tracking) or a 0.5 rad step (setpoint).
    torque_limit : sequence of float, optional
        |u_i| <= limit_i, applied to the law's output.
    candidate : str, optional
        The Lyapunov candidate V(t) is reported for.
    """

    def __init__(self, loop, *, plant=None, reference=None, torque_limit=None, candidate=None, environment=None,
                 task=None):
        import casadi as ca

        from ..derivation.backends import evaluate
        from ..derivation.symbols import F_e
        from .law import evaluate_law, state_sizes
        from .translate import SXValues

        model = loop.robot
        plant = plant or model
        n = model.n
        if plant.n != n or tuple(plant.kinds) != tuple(model.kinds):
            raise InputError("simulation: the plant and the controller's model must have the same joints")
        loop.require_numeric("simulation")
        self.loop, self.model, self.plant, self.n = loop, model, plant, n
        self.controller = ctrl = loop.controller
        self.candidate = ctrl.candidate(candidate)
        # the box the bounds are certified on: prismatic limits, and a platform's angles (its workspace box)
        box = model.chain.platform is not None
        self.limits = [None if (b.kind == "revolute" and not box) or b.limits is None
                       else (float(b.limits[0]), float(b.limits[1])) for b in model.chain.bodies]
        # a task-space law (stiffness, impedance, ...): x_d(t) instead of q_d(t), the contact force in the plant;
        # a joint-space law may touch an environment too (``environment`` with ``task``): position control in contact
        self.law_task = ctrl.task_space
        if self.law_task:
            self.task = loop.task
        elif environment is not None:
            from ..kinematics import TaskSpace, task_space

            self.task = task if isinstance(task, TaskSpace) else task_space(model, task)
        else:
            if task is not None:
                raise InputError(field=("task", None), detail="a joint-space loop gets a task space only with an "
                                 "environment to touch")
            self.task = None
        self.m = None if self.task is None else self.task.m
        self.environment, self.environment_note = None, ""
        if self.task is not None:
            self._init_environment(environment)
        if self.law_task:
            self._init_task(reference)
        else:
            self.reference = reference or self._default_reference(loop.setpoint)
        self.reference.validate()
        if not self.law_task and loop.setpoint and self.reference.kind != "setpoint":
            raise InputError(f"--trajectory: {ctrl.name} regulates to a setpoint; "
                             "give --trajectory setpoint:q=...")
        if not self.law_task and self.reference.kind == "ik" and self.task is not None \
                and tuple(self.reference.task.coords) != tuple(self.task.coords):
            raise InputError(field=("task", None), detail="the inverse-kinematics path and the contact must use the "
                             "same task coordinates")
        self.torque_limit = None if torque_limit is None else tuple(float(v) for v in torque_limit)
        if self.torque_limit is not None and (len(self.torque_limit) != n
                                              or not all(v > 0 and math.isfinite(v) for v in self.torque_limit)):
            raise InputError(f"--torque-limit: expected 1 or {n} positive finite numbers")

        # parameter layout: gains (their own sizes, row-major: n x n, or m x m for task gains), P_L for a
        # quadratic candidate, the reference (3n: offset, amp, freq) or the task reference (2m + 2: from, to, T,
        # start), the force reference f_d (m) of a force controller
        task_gains = set(ctrl.task_gains) if self.law_task else set()
        self.sizes = {g: (self.m if g in task_gains else n) for g in ctrl.gains}
        self.layout = [(g, self.sizes[g] ** 2) for g in ctrl.gains]
        extras = tuple(ctrl.simulation_inputs)  # matrices the controller's V needs, e.g. P_L
        self._own_extras = None
        self.extras = {name: (rows * n, cols * n) for name, rows, cols in extras}
        for name, (rows, cols) in self.extras.items():
            self.layout.append((name, rows * cols))
        self.layout.append(("x_ref", 2 * self.m + 2) if self.law_task else ("reference", 3 * n))
        self.force = self.force_note = None
        if ctrl.force_reference:
            self.layout.append(("f_d", self.m))
            self.force, self.force_note = self._force_reference()
        # the law's own states (e.g. the force-error integral xi) follow q and qd in the state, starting at 0
        self.state_names = state_sizes(ctrl, n, self.m)
        ns = sum(k for _, k in self.state_names)
        self.nx = 2 * n + ns
        n_p = sum(k for _, k in self.layout)
        t, x, p = ca.SX.sym("t"), ca.SX.sym("x", self.nx), ca.SX.sym("p", n_p)
        q, qd, w = x[:n], x[n:2 * n], x[2 * n:]
        blocks, off = {}, 0
        for name, k in self.layout:
            blocks[name] = p[off:off + k]
            off += k

        def mat(v, m):
            return [[v[i * m + j] for j in range(m)] for i in range(m)]

        def col(v):
            return [[v[i]] for i in range(v.shape[0])] if hasattr(v, "shape") else [[e] for e in v]

        signals = {"q": col(q), "qdot": col(qd)}
        off = 0
        for name, k in self.state_names:
            signals[name] = col(w[off:off + k])
            off += k
        if "f_d" in blocks:
            signals["f_d"] = col(blocks["f_d"])
        if self.law_task:
            xd, xdd, xddd = line_sx(t, blocks["x_ref"], self.m)
            signals.update({"x_d": col(xd), "xdot_d": col(xdd), "xddot_d": col(xddd)})
        else:
            if self.reference.kind == "ik":
                q_d, qd_d, qdd_d = self.reference.sx(t, model)
            else:
                q_d, qd_d, qdd_d = _sx_reference(t, blocks["reference"], n)
            signals.update({"q_d": col(q_d), "qdot_d": col(qd_d), "qddot_d": col(qdd_d)})
        gains = {g: mat(blocks[g], self.sizes[g]) for g in ctrl.gains}
        for name, (rows, cols) in self.extras.items():
            gains[name] = [[blocks[name][i * cols + j] for j in range(cols)] for i in range(rows)]
        mine = model_values(model, q, qd)
        truth = mine if plant is model else model_values(plant, q, qd)
        h = [sum((truth["C"][i][j] * qd[j] + truth["B"][i][j] * qd[j] for j in range(n)), truth["g"][i][0])
             for i in range(n)]
        law_values, V_values = {**mine, **signals, **gains}, {**truth, **signals, **gains}
        measured = {}
        if self.task is not None:
            law_values, V_values, h = self._task_values(q, qd, law_values, V_values, h)
            measured = {F_e: [[f] for f in self._plant_task["F_e"]]}  # the law measures what the plant feels
        be_law, be_V = SXValues(n, law_values), SXValues(n, V_values)
        be_law.m = be_V.m = self.m if self.m is not None else n
        law, rates, _ = evaluate_law(ctrl, be_law, measured)
        if len(law) != n:
            raise InputError(f"simulation: {ctrl.name}'s law has {len(law)} rows for {n} joints")
        u_raw = ca.vertcat(*law)
        if self.torque_limit is not None:
            lim = ca.DM(self.torque_limit)
            u = ca.fmin(ca.fmax(u_raw, -lim), lim)
        else:
            u = u_raw
        # the plant's input: the torque and the rates of the law's states (held with it under zero-order hold:
        # a sampled integrator steps by the rate at the sample, forward Euler, as a digital controller does)
        uu = ca.SX.sym("u", n + ns)
        u_all = ca.vertcat(u, *rates)
        qdd = _ldl_solve(truth["D"], [uu[i] - h[i] for i in range(n)])
        # (uu[n:] of a 1 x 1 SX is not empty in CasADi: take the law states' rates one by one)
        plant_rhs = ca.vertcat(qd, *qdd, *[uu[n + k] for k in range(ns)])
        self.plant_fn = ca.Function("plant", [x, uu], [ca.cse(plant_rhs)], ["x", "u"], ["xdot"])
        xdot = ca.substitute(plant_rhs, uu, u_all)
        self.ode = ca.Function("ode", [t, x, p], [ca.cse(xdot)], ["t", "x", "p"], ["xdot"])
        # the law and the plant at the same state share sin(q), cos(q): the first RK4 stage of a sample
        self.sample = ca.Function("sample", [t, x, p], ca.cse([u_all, xdot]), ["t", "x", "p"], ["u", "xdot"])
        Vv = evaluate(self.candidate.V, be_V, dict(measured))[0][0]
        Vdot = ca.jtimes(Vv, x, xdot) + ca.jacobian(Vv, t)
        dV = ca.norm_2(ca.jacobian(Vv, x))
        names, outs = ["u", "u_raw", "V", "Vdot", "dV"], [u, u_raw, Vv, Vdot, dV]
        if not self.law_task:
            names, outs = ["q_d", "qd_d"] + names, [ca.vertcat(*[r[0] for r in signals["q_d"]]),
                                                    ca.vertcat(*[r[0] for r in signals["qdot_d"]])] + outs
        if self.task is not None:
            tv = self._plant_task
            if self.law_task:
                x_d_out = ca.vertcat(*[r[0] for r in signals["x_d"]])
            elif self.reference.kind == "ik":
                x_d_out = ca.vertcat(*line_sx(t, ca.DM(self.reference.line.values()), self.m)[0])
            else:  # the tool point of q_d on the controller's kinematics
                from .contact import task_sx

                qdes = ca.vertcat(*[r[0] for r in signals["q_d"]])
                x_d_out = ca.vertcat(*[r[0] for r in task_sx(self.task, model, qdes, qd)["x"]])
            names += ["x_task", "x_d", "F_e", "contact"]
            outs += [ca.vertcat(*[r[0] for r in tv["x"]]), x_d_out, ca.vertcat(*tv["F_e"]), tv["contact"]]
            # the task-space inertia and Jacobian at a state, for the contact frequency (check_work)
            self.contact_fn = ca.Function("contact_modes", [x], [ca.vertcat(*[ca.horzcat(*r) for r in truth["D"]]),
                                          ca.vertcat(*[ca.horzcat(*r) for r in tv["J"]])], ["x"], ["D", "J"])
        if ns:
            names.append("states")
            outs.append(w)
        # where V is not positive definite in the whole state, a bounded V does not bound the run
        self.V_ignores_states = bool(ns) and not ca.depends_on(Vv, w)
        self.V_velocity_hessian = ca.Function("V_hess", [t, x, p], [ca.hessian(Vv, qd)[0]], ["t", "x", "p"], ["H"])
        self.output_names = tuple(names)
        self.outputs = ca.Function("outputs", [t, x, p], ca.cse(outs), ["t", "x", "p"], names)
        self.n_p = n_p

    def _init_environment(self, environment):
        """The environment the plant touches: ``environment`` (the real surface) or the loop's (nominal corner)."""
        if environment is None:
            env = self.loop.environment
        else:
            from ..control.environment import Environment, parse_environment

            env = environment if isinstance(environment, Environment) else \
                parse_environment(environment, self.task.m, self.task.coords)
            if env.K.shape[0] != self.task.m:
                raise InputError(field=("environment", None), detail=f"has {env.K.shape[0]} coordinates, the task "
                                 f"{self.task.m}")
        self.environment, self.environment_note = nominal_environment(env)
        self.plant_environment = environment is not None

    def _force_reference(self):
        """f_d as floats: the loop's (--force), else 10 N into a wall along its normal, else zero (documented)."""
        f = self.loop.force
        env = self.loop.environment if self.loop.environment is not None else self.environment
        if f is not None:
            return tuple(float(v) for v in f), "f_d given"
        if env is not None and env.unilateral:
            nv = np.array(env.normal, dtype=float)[:, 0]
            fd = -DEFAULT_FORCE * nv / np.linalg.norm(nv) + 0.0  # the force ON the wall points against its normal
            return tuple(float(v) for v in fd), f"default f_d: {DEFAULT_FORCE:g} N into the wall along -n"
        return (0.0,) * self.m, "default f_d = 0 (no wall to push)"

    def _init_task(self, reference):
        """The task reference x_d(t) (given, or the documented default set point)."""
        from .contact import TaskTarget, default_target

        loop = self.loop
        if reference is not None and not isinstance(reference, (TaskTarget, TaskLine)):
            raise InputError(field=("trajectory", None), detail=f"{loop.controller.name} is a task-space "
                             "controller: its set point is x_d (--target), not a joint trajectory")
        q_home = self._default_reference(True).offset
        self.q_home = q_home
        if reference is not None:
            self.reference = reference
        elif loop.target is not None:
            self.reference = TaskTarget(tuple(float(v) for v in loop.target), tuple(loop.task.coords))
        else:
            x_d, note = default_target(loop, q_home)
            self.reference = TaskTarget(tuple(float(v) for v in x_d), tuple(loop.task.coords), note)
        if self.reference.n != self.task.m:
            raise InputError(field=("target", None), detail=f"expected {self.task.m} values for x_d")

    def _task_values(self, q, qd, law_values, V_values, h):
        """Add J, Jdot, x, K_e, B_e, x_e to the law's and V's values and J^T F_e to the plant's h."""
        import casadi as ca

        from ..kinematics import task_space
        from .contact import environment_sx, task_sx

        m, n, task = self.m, self.n, self.task
        mine = task_sx(task, self.model, q, qd)
        if self.plant is self.model:
            truth = mine
        else:  # the true robot's kinematics (its link lengths) carry the contact
            truth = task_sx(task_space(self.plant, task.coords, frame=task.frame, tool=task.tool), self.plant, q, qd)
        env = self.environment

        def xdot_of(tv):
            return [sum((tv["J"][i][j] * qd[j] for j in range(n)), ca.SX(0)) for i in range(m)]

        x_true = [r[0] for r in truth["x"]]
        K_e, B_e, x_e, F, touching = environment_sx(env, m, x_true, xdot_of(truth))
        law_values = {**law_values, **mine, "K_e": K_e, "B_e": B_e, "x_e": x_e}
        # V: the unilateral potential of a wall (K_e, B_e times the contact indicator); a spring always touches
        ind = touching if env is not None and env.unilateral else 1
        V_values = {**V_values, **truth, "K_e": [[k * ind for k in r] for r in K_e],
                    "B_e": [[b * ind for b in r] for r in B_e], "x_e": x_e}
        h_contact = [sum((truth["J"][j][i] * F[j] for j in range(m)), ca.SX(0)) for i in range(n)]
        h = [a + b for a, b in zip(h, h_contact)]
        self._plant_task = {"x": truth["x"], "J": truth["J"], "F_e": F, "contact": ca.SX(1) * touching}
        return law_values, V_values, h

    def _default_reference(self, setpoint):
        """0.5 rad sine or step per revolute joint; prismatic joints with limits move about the middle."""
        off, amp = [], []
        for kind, lim in zip(self.model.kinds, self.limits):
            if lim is None:
                off.append(0.0)
                amp.append(0.5 if kind == "revolute" else 0.1)
            else:
                mid, quarter = (lim[0] + lim[1]) / 2, (lim[1] - lim[0]) / 4
                off.append(mid)
                amp.append(min(0.1, quarter))
        if setpoint:
            return Reference.setpoint([o + a for o, a in zip(off, amp)])
        return Reference.sine(self.n, amp=amp, offset=off)

    def rk4_step(self, x, t, p, h, sampled, substeps=1):
        """One classical RK4 step of length h from (t, x), on SX or MX values.

        ``sampled``: zero-order hold, the law evaluated once at t and held while
        the plant is integrated (in ``substeps`` RK4 steps); otherwise the law is
        evaluated at every stage.
        """
        if sampled:
            u, k1 = self.sample(t, x, p)
            hs = h / substeps
            for j in range(substeps):
                if j:
                    k1 = self.plant_fn(x, u)
                k2 = self.plant_fn(x + hs / 2 * k1, u)
                k3 = self.plant_fn(x + hs / 2 * k2, u)
                k4 = self.plant_fn(x + hs * k3, u)
                x = x + hs / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
            return x
        k1 = self.ode(t, x, p)
        k2 = self.ode(t + h / 2, x + h / 2 * k1, p)
        k3 = self.ode(t + h / 2, x + h / 2 * k2, p)
        k4 = self.ode(t + h, x + h * k3, p)
        return x + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)

    def check_start(self, x0, p):
        """Refuse a start whose state derivative is not finite or astronomically large (gains, parameters)."""
        xdot = np.array(self.ode(0.0, x0, p), dtype=float).ravel()
        if not np.all(np.isfinite(xdot)) or np.abs(xdot).max() > 1e15:
            raise InputError("--gain: the closed loop's state derivative at t = 0 is not finite or above 1e15; "
                             "the gains or parameters are out of the range a simulation can follow")

    def default_x0(self):
        """At rest at q = 0, or mid-range for a prismatic joint whose limits exclude 0.

        A task-space loop whose tool point would start inside a wall starts at
        rest at the joint set point of the defaults (``q_home``, 0.5 rad per
        revolute joint) instead, when that point is free: a start deep inside
        a stiff wall is not a default.
        """
        q = [0.0 if lim is None or lim[0] <= 0 <= lim[1] else (lim[0] + lim[1]) / 2 for lim in self.limits]
        env = self.environment
        if self.reference.kind == "ik":  # on the path, at rest
            q = list(self.reference.q_start)
        elif self.law_task and env is not None and env.unilateral:
            if env.in_contact(self.task.evaluate(q)["x"]) and not env.in_contact(self.task.evaluate(self.q_home)["x"]):
                q = list(self.q_home)
        return np.array(q + [0.0] * (self.nx - self.n))

    def full_state(self, x0):
        """(q, qd) extended by the law's own states, which start at zero (a full state is returned as it is)."""
        x0 = np.asarray(x0, float).ravel()
        return np.concatenate([x0, np.zeros(self.nx - x0.size)]) if x0.size == 2 * self.n else x0

    def outside_limits(self, q):
        """Joints whose limits (prismatic; a platform's workspace box) the samples q (N, n) leave: [(index, limits)]."""
        out = []
        for i, lim in enumerate(self.limits):
            if lim is not None and (np.nanmin(q[:, i]) < lim[0] or np.nanmax(q[:, i]) > lim[1]):
                out.append((i, lim))
        return out

    @cached_property
    def mismatch(self):
        """Whether the plant's model differs from the controller's (exact comparison of the polynomials)."""
        if self.plant is self.model:
            return False

        def form(r):
            sub = lambda P: str(r.ring.subs_params(P, r.params))  # noqa: E731
            return ([sub(P) for row in r.D_poly for P in row], [sub(P) for row in r.C_poly for P in row],
                    [sub(P) for P in r.g_poly], [sub(P) for P in r.B_poly])

        return form(self.plant) != form(self.model)

    def param_vector(self, gains=None, reference=None, force=None):
        """The input p for a gain set (default: the loop's), a reference and a force reference f_d (default: the
        system's)."""
        loop_gains = gains or self.loop.gains
        G = {name: np.array(g.matrix.tolist(), dtype=float) for name, g in loop_gains.items()}
        if self.extras:  # the controller's exact values (e.g. the certified P_L), for these gains
            from ..control import close_loop

            if gains is None:
                if self._own_extras is None:
                    self._own_extras = self.controller.simulation_values(self.loop, _SimulationTools)
                exact = self._own_extras
            else:
                loop = close_loop(self.model, self.controller, loop_gains,
                                  trajectory="setpoint" if self.loop.setpoint else "tracking")
                exact = self.controller.simulation_values(loop, _SimulationTools)
            G.update({name: np.array(sp.Matrix(exact[name]).tolist(), dtype=float) for name in self.extras})
        ref = reference or self.reference
        if not self.law_task and ref.n != self.n:
            raise InputError(f"--trajectory: expected {self.n} joints")
        parts = []
        for name, _ in self.layout:
            if name in ("reference", "x_ref"):
                parts.append(np.asarray(ref.values(), float))
            elif name == "f_d":
                f = np.asarray(self.force if force is None else force, float).ravel()
                if f.shape != (self.m,) or not np.all(np.isfinite(f)):
                    raise InputError(field=("force", None), detail=f"expected {self.m} finite numbers for f_d")
                parts.append(f)
            else:
                parts.append(G[name].ravel())
        return np.concatenate(parts)
