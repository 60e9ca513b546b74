"""The robot backend: the concrete robot's D, C, g, B in the exact trigonometric polynomial ring."""

from __future__ import annotations

import random
from fractions import Fraction

import sympy as sp

from ...exact import to_fraction

__all__ = ["RobotBackend"]

class RobotBackend:
    """The concrete robot in the exact trigonometric polynomial ring."""

    def __init__(self, loop, uses=(), shared=None):
        """``shared``: a dict the backends of one loop share (its ring and the robot's embedded forms, which
        do not depend on the cited assumptions); None builds them for this backend alone."""
        from ...algebra import TrigRing

        robot = loop.robot
        self.eval_cache = {}  # matrix expression -> its value here (evaluate reuses them across steps)
        self.grouped_cache = {}  # values of products of base symbols (lyapkit.derivation.grouped)
        self.n = n = robot.n
        self.robot = robot
        self.loop, self.uses = loop, tuple(uses)
        self.setpoint = loop.setpoint and "setpoint" in uses
        qraw = [robot.q[i] for i in range(n) if robot.kinds[i] == "revolute"]
        traj = [sp.Symbol(f"{nm}{i + 1}", real=True) for nm in ("q_d", "qdot_d", "qddot_d", "qdddot_d")
                for i in range(n)]
        # the joint jerk: d/dt qddot (without it, d/dt of anything with qddot in it would be taken as 0)
        traj += [sp.Symbol(f"qdddot{i + 1}", real=True) for i in range(n)]
        gain_syms = sorted(loop.gain_symbols(uses), key=str)
        task = loop.task_values() if loop.task is not None else None  # x_d, K_e, B_e, x_e (numbers or symbols)
        task_syms = []
        if task is not None:
            # J_d = J(q_d): cos and sin of the constant set point are constants of their own
            task_syms = [sp.Symbol(f"{nm}{i + 1}", real=True) for i in range(n) if robot.kinds[i] == "revolute"
                         for nm in ("cq_d", "sq_d")]
            for M in task.values():
                task_syms += sorted(M.free_symbols - set(task_syms) - set(gain_syms), key=str)
            m = loop.task.m
            # implicitly defined vectors (a_r, v_x) and their unknown rates; a moving set point x_d(t)
            from ..symbols import IMPLICIT_VECTORS

            imp = [sp.Symbol(f"{nm}{i + 1}", real=True) for nm, dim in IMPLICIT_VECTORS
                   for i in range(n if dim == "n" else m)]
            task_syms += imp + [sp.Symbol(f"{s_.name}_dot", real=True) for s_ in imp]
            if not self.setpoint:
                task_syms += [sp.Symbol(f"{nm}{i + 1}", real=True) for nm in ("x_d", "xdot_d", "xddot_d", "xdddot_d")
                              for i in range(m)]
            task_syms = list(dict.fromkeys(task_syms))
        shared = {} if shared is None else shared
        extra = qraw + traj + gain_syms + task_syms
        if shared.get("extra") != extra:
            shared.clear()
            shared["extra"] = extra
            shared["ring"] = TrigRing(robot.kinds, robot.ring.params, extra=extra)
        self.ring = R = shared["ring"]
        embed = list(R.ctx.gens())[:len(robot.ring.ctx.gens())]
        names = {nm: nm for nm in robot.ring.ctx.names()}  # the robot's generators come first, by name
        if R.ctx.names()[:len(names)] != robot.ring.ctx.names():
            raise RuntimeError("the robot backend's ring does not extend the robot's ring")

        def up(p):
            return p.project_to_context(R.ctx, mapping=names)

        def upm(m):
            return [[up(x) for x in row] for row in m]

        # every claim is decided at the robot's parameter values (kept as symbols for display only)
        self.values = {p: v for p, v in robot.params.items() if p in set(robot.ring.params)}
        if "forms" not in shared:
            C_poly = loop.C_poly if loop.C_poly is not None else robot.C_poly
            shared["forms"] = {
                "D": upm(robot.D_poly), "Ddot": upm(robot.Ddot_poly), "C": upm(C_poly),
                "B": [[up(robot.B_poly[i]) if i == j else R.zero for j in range(n)] for i in range(n)],
                "g": [[up(x)] for x in robot.g_poly], "P": [[up(robot.P_poly)]],
            }
        self._base = dict(shared["forms"])
        qvec = []
        for i in range(n):
            qvec.append([R.gen(robot.q[i])] if robot.kinds[i] == "revolute" else [R.var(i)])
        self._base["q"] = qvec
        self._base["qdot"] = [[R.qd_(i)] for i in range(n)]
        self._base["qddot"] = [[R.qdd_(i)] for i in range(n)]
        self._base["qdddot"] = [[R.gen(sp.Symbol(f"qdddot{i + 1}", real=True))] for i in range(n)]
        tr = {nm: [[R.gen(sp.Symbol(f"{nm}{i + 1}", real=True))] for i in range(n)]
              for nm in ("q_d", "qdot_d", "qddot_d", "qdddot_d")}
        if self.setpoint:
            for nm in ("qdot_d", "qddot_d", "qdddot_d"):
                tr[nm] = [[R.zero] for _ in range(n)]
        self._base.update(tr)
        for name, G in loop.gain_matrices(uses).items():
            self._base[name] = [[R.from_expr(G[i, j]) for j in range(G.cols)] for i in range(G.rows)]
        if task is not None:
            T = loop.task
            self._base["J"], self._base["Jdot"] = upm(T.J_poly), upm(T.Jdot_poly)
            self._base["x"] = [[up(p)] for p in T.x_poly]
            at_qd = list(embed)  # q -> q_d in J: c_i -> cq_d_i, s_i -> sq_d_i, p_i -> q_d_i
            idx = robot.ring._index
            for i, k in enumerate(robot.kinds):
                if k == "revolute":
                    at_qd[idx[f"c{i + 1}"]] = R.gen(sp.Symbol(f"cq_d{i + 1}", real=True))
                    at_qd[idx[f"s{i + 1}"]] = R.gen(sp.Symbol(f"sq_d{i + 1}", real=True))
                else:
                    at_qd[idx[f"p{i + 1}"]] = R.gen(sp.Symbol(f"q_d{i + 1}", real=True))
            self._base["J_d"] = [[p.compose(*at_qd, ctx=R.ctx) for p in row] for row in T.J_poly]
            for name, M in task.items():
                self._base[name] = [[R.from_expr(M[i, j]) for j in range(M.cols)] for i in range(M.rows)]
            m = T.m
            for nm, dim in IMPLICIT_VECTORS:
                self._base[nm] = [[R.gen(sp.Symbol(f"{nm}{i + 1}", real=True))] for i in range(n if dim == "n" else m)]
            if self.setpoint:
                self._base["xdot_d"] = [[R.zero] for _ in range(m)]
                self._base["xddot_d"] = [[R.zero] for _ in range(m)]
            else:  # the set point moves: x_d(t) with its rates (the given x_d is a value at one instant)
                xs = {nm: [[R.gen(sp.Symbol(f"{nm}{i + 1}", real=True))] for i in range(m)]
                      for nm in ("x_d", "xdot_d", "xddot_d", "xdddot_d")}
                self._base.update(x_d=xs["x_d"], xdot_d=xs["xdot_d"], xddot_d=xs["xddot_d"])
        # rates of the generators
        self.rates = {}
        for i in range(n):
            if robot.kinds[i] == "revolute":
                self.rates[f"s{i + 1}"] = R.cos(i) * R.qd_(i)
                self.rates[f"c{i + 1}"] = -R.sin(i) * R.qd_(i)
                self.rates[str(R.gen(robot.q[i]))] = R.qd_(i)
            else:
                self.rates[f"p{i + 1}"] = R.qd_(i)
            self.rates[f"qd{i + 1}"] = R.qdd_(i)
            self.rates[f"qdd{i + 1}"] = self._base["qdddot"][i][0]
            if not self.setpoint:
                for a, b in (("q_d", "qdot_d"), ("qdot_d", "qddot_d"), ("qddot_d", "qdddot_d")):
                    self.rates[str(R.gen(sp.Symbol(f"{a}{i + 1}", real=True)))] = tr[b][i][0]
        if task is not None:
            from ..symbols import IMPLICIT_VECTORS

            for nm, dim in IMPLICIT_VECTORS:
                for i in range(n if dim == "n" else loop.task.m):
                    self.rates[str(R.gen(sp.Symbol(f"{nm}{i + 1}", real=True)))] = \
                        R.gen(sp.Symbol(f"{nm}{i + 1}_dot", real=True))
            if not self.setpoint:
                for a, b in (("x_d", "xdot_d"), ("xdot_d", "xddot_d"), ("xddot_d", "xdddot_d")):
                    for i in range(loop.task.m):
                        self.rates[str(R.gen(sp.Symbol(f"{a}{i + 1}", real=True)))] = \
                            R.gen(sp.Symbol(f"{b}{i + 1}", real=True))

    def const(self, x):
        return self.ring.const(x)

    def base(self, name):
        try:
            return self._base[name]
        except KeyError:
            raise TypeError(f"no value for symbol {name}") from None

    def at_values(self, x):
        """x with the robot's numeric parameter values substituted, reduced."""
        R = self.ring
        return R.reduce(R.subs_params(x, self.values)) if self.values else R.reduce(x)

    def is_zero(self, x):
        """Zero at the robot's parameter values (a fortiori when zero for all values)."""
        x = self.ring.reduce(x)
        return x.is_zero() or self.at_values(x).is_zero()

    def dt(self, x):
        R = self.ring
        out = R.zero
        used = {nm for nm, d in zip(R.ctx.names(), x.degrees()) if d > 0}
        for nm, rate in self.rates.items():
            if nm in used:
                out += x.derivative(nm) * rate
        return R.reduce(out)

    def qddot_coeffs(self, x):
        return [x.derivative(f"qdd{i + 1}") for i in range(self.n)]

    def describe(self):
        return f"robot {self.robot.name}"

    def witness(self, x):
        """A rational point (at the robot's parameter values) where x is not zero, in the user's terms.

        The point names the joint variables ``q1``, ``qd1``, ``qdd1`` (angles
        as decimals: exactly 2 atan(t) for a rational t), the desired
        trajectory ``q_d1``, ``qdot_d1``, ... and the symbolic gains' entries
        ``Kd[1,2]`` it depends on; internal symbols never appear.
        """
        import math

        R = self.ring
        x = self.at_values(x)
        rng = random.Random(3)
        n = self.n
        names = R.ctx.names()
        used = {nm for nm, d in zip(names, x.degrees()) if d > 0}
        extra_used = [s for k, s in enumerate(R.params + R.extra) if f"_p{k}" in used]
        for _ in range(10):
            pts = []
            for k in self.robot.kinds:
                t = Fraction(rng.randint(-9, 9), rng.randint(1, 5))
                pts.append(((1 - t * t) / (1 + t * t), 2 * t / (1 + t * t)) if k == "revolute" else t)
            vals = dict(self.robot.params)
            for s in R.extra:
                vals[s] = Fraction(rng.randint(1, 9), rng.randint(1, 3))
            for i, k in enumerate(self.robot.kinds):  # the angle itself, consistent with (cos, sin)
                if k == "revolute":
                    c, s_ = pts[i]
                    vals[self.robot.q[i]] = Fraction(2 * math.atan2(float(s_), 1 + float(c)))
            qd = [Fraction(rng.randint(-9, 9), rng.randint(1, 5)) for _ in range(n)]
            qdd = [Fraction(rng.randint(-9, 9), rng.randint(1, 5)) for _ in range(n)]
            v = R.evaluate(x, pts, qd, qdd, vals)
            if v != 0:
                point = {}
                for i, p in enumerate(pts):
                    point[f"q{i + 1}"] = (round(2 * math.atan2(float(p[1]), 1 + float(p[0])), 6)
                                          if isinstance(p, tuple) else str(p))
                for i in range(n):
                    point[f"qd{i + 1}"] = str(qd[i])
                for i in range(n):
                    if f"qdd{i + 1}" in used:
                        point[f"qdd{i + 1}"] = str(qdd[i])
                gain_syms = self.loop.gain_symbols(self.uses)
                for s in extra_used:
                    if s not in gain_syms and s not in self.robot.q and s not in self.values:
                        point[s.name] = str(vals[s])  # q_d1, qdot_d1, ... (a parameter without a value)
                touched = {s for M in self.loop.gain_matrices(self.uses).values()
                           if M.free_symbols & set(extra_used) for s in M.free_symbols}
                point.update(self.loop.gain_entries({s: sp.Rational(vals[s].numerator, vals[s].denominator)
                                                     for s in touched}, self.uses))
                return {"instance": self.describe(), "value": float(to_fraction(v)), "point": point}
        return {"instance": self.describe()}
