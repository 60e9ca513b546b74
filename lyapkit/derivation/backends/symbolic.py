"""The symbolic backend: every entry a fresh symbol with exactly the cited structure (n = 1..3)."""

from __future__ import annotations

import random
from fractions import Fraction

import sympy as sp

from .base import commuting_pairs, gain_commutes_by_structure, matmul

__all__ = ["SymbolicBackend"]

_VECTORS = ("q", "qdot", "qddot", "qdddot", "q_d", "qdot_d", "qddot_d", "qdddot_d", "g", "gdot")


class SymbolicBackend:
    """Entries are fresh symbols with exactly the cited structure."""

    def __init__(self, n, uses, structures, setpoint=False, m=None, task=()):
        self.n = n
        self.m = n if m is None else m  # the task-space dimension
        self.task = frozenset(task)  # the gains that are m x m (task space)
        self.task_instance = m is not None
        self.uses = set(uses)
        self.structures = dict(structures)
        # a constant q_d is used only by steps that cite it (and only in a set-point loop)
        self.setpoint = setpoint and "setpoint" in self.uses
        self.rates = {}
        self._base = {}
        self._build()

    def _mat(self, name, sym=False, diag=False, rows=None, cols=None):
        n = self.n if rows is None else rows
        c = n if cols is None else cols
        if diag:
            return [[sp.Symbol(f"{name}{i}", real=True) if i == j else sp.Integer(0) for j in range(n)]
                    for i in range(n)]
        out = [[None] * c for _ in range(n)]
        for i in range(n):
            for j in range(c):
                if sym and j < i:
                    out[i][j] = out[j][i]
                else:
                    out[i][j] = sp.Symbol(f"{name}{i}{j}", real=True)
        return out

    def _vec(self, name, rows=None):
        return [[sp.Symbol(f"{name}{i}", real=True)] for i in range(self.n if rows is None else rows)]

    def _gain(self, name):
        s = self.structures.get(name, "full")
        k_ = self.m if name in self.task else self.n
        if s == "scalar":
            k = sp.Symbol(f"{name}_k", positive=True)
            return [[k if i == j else sp.Integer(0) for j in range(k_)] for i in range(k_)]
        if s == "diagonal":
            return self._mat(name + "_", diag=True, rows=k_)
        return self._mat(name + "_", sym=(s == "symmetric" or f"sym:{name}" in self.uses), rows=k_)

    def _task(self, base, vec):
        """x = f(q) with xdot = J qdot, J with rate Jdot; x_d, J_d constant with a cited set point; the
        environment K_e, B_e, x_e constant when cited static, K_e and B_e symmetric when cited."""
        n, m, uses = self.n, self.m, self.uses
        J = self._mat("tj", rows=m, cols=n)
        Jd = self._mat("tjd", rows=m, cols=n)
        Jdd = self._mat("tjdd", rows=m, cols=n)
        x = self._vec("tx", m)
        qdot = vec["qdot"]
        for i in range(m):
            self.rates[x[i][0]] = sum((J[i][k] * qdot[k][0] for k in range(n)), sp.Integer(0))
            for k in range(n):
                self.rates[J[i][k]] = Jd[i][k]
                self.rates[Jd[i][k]] = Jdd[i][k]
        base.update(J=J, Jdot=Jd, x=x)
        const_target = self.setpoint  # a cited constant set point fixes x_d and J_d = J(q_d)
        # the set point's rates: x_d -> xdot_d -> xddot_d -> xdddot_d (zero for a cited constant set point)
        if const_target:
            base["xdot_d"] = [[sp.Integer(0)] for _ in range(m)]
            base["xddot_d"] = [[sp.Integer(0)] for _ in range(m)]
        else:
            xv, xa, xj = self._vec("txvd", m), self._vec("txad", m), self._vec("txjd", m)
            base["xdot_d"], base["xddot_d"] = xv, xa
            for i in range(m):
                self.rates[xv[i][0]] = xa[i][0]
                self.rates[xa[i][0]] = xj[i][0]
        # implicitly defined vectors (a law's a_r, v_x): free values with unknown rates; relations tie them
        from ..symbols import IMPLICIT_VECTORS

        for nm, dim in IMPLICIT_VECTORS:
            vec_ = self._vec("imp" + nm.replace("_", ""), n if dim == "n" else m)
            for row in vec_:
                self.rates[row[0]] = sp.Symbol(f"{row[0].name}_dot", real=True)
            base[nm] = vec_
        static = "env_static" in uses
        for nm, value in (("x_d", self._vec("txd", m)), ("J_d", self._mat("tjq", rows=m, cols=n)),
                          ("x_e", self._vec("txe", m)),
                          ("K_e", self._mat("tke", sym="sym:K_e" in uses, rows=m)),
                          ("B_e", self._mat("tbe", sym="sym:B_e" in uses, rows=m))):
            fixed = const_target if nm in ("x_d", "J_d") else static
            if nm == "x_d" and not fixed:  # a moving set point: d/dt x_d = xdot_d
                for i in range(m):
                    self.rates[value[i][0]] = base["xdot_d"][i][0]
            elif not fixed:
                for row in value:
                    for s_ in row:
                        if isinstance(s_, sp.Symbol):
                            self.rates.setdefault(s_, sp.Symbol(f"{s_.name}_dot", real=True))
            base[nm] = value

    def _build(self):
        n, uses = self.n, self.uses
        D_sym = "D_sym" in uses
        D = self._mat("d", sym=D_sym)
        C = self._mat("c")
        if "D_const" in uses:  # a constant inertia (a single prismatic link): Ddot = 0, C = 0
            C = [[sp.Integer(0)] * n for _ in range(n)]
            Dd = [[sp.Integer(0)] * n for _ in range(n)]
        elif "christoffel" in uses:
            Dd = [[C[i][j] + C[j][i] for j in range(n)] for i in range(n)]
        else:
            Dd = self._mat("dd", sym=D_sym)
            if "energy" in uses:
                # C = (Ddot - Sk - T)/2, Sk skew, T = x y^T + y x^T with y = W qdot (W skew): qdot^T T qdot = 0
                qdot = [sp.Symbol(f"qdot{i}", real=True) for i in range(n)]
                Sk = [[sp.Symbol(f"sk{min(i, j)}{max(i, j)}", real=True) * (1 if i < j else -1) if i != j else 0
                       for j in range(n)] for i in range(n)]
                W = [[sp.Symbol(f"w{min(i, j)}{max(i, j)}", real=True) * (1 if i < j else -1) if i != j else 0
                      for j in range(n)] for i in range(n)]
                x = [sp.Symbol(f"x{i}", real=True) for i in range(n)]
                y = [sum(W[i][k] * qdot[k] for k in range(n)) for i in range(n)]
                C = [[(Dd[i][j] - Sk[i][j] - (x[i] * y[j] + y[i] * x[j])) / 2 for j in range(n)] for i in range(n)]
        base = {"D": D, "Ddot": Dd, "C": C, "B": self._mat("b", diag=True)}
        for i in range(n):
            for j in range(n):
                if Dd[i][j] != 0:
                    self.rates[D[i][j]] = Dd[i][j]
        joint = ("K_p", "K_d", "K_v", "Lambda")
        # further gains named by their structures (a written derivation's own names, e.g. K or lambda)
        others = tuple(sorted(set(self.structures) - set(joint) - {"K_x"} - self.task - set(base)))
        for nm in (joint + (("K_x",) if self.task_instance else ()) + tuple(sorted(self.task - set(joint) - {"K_x"}))
                   + others):
            st = self.structures.get(nm, "")
            if st.startswith("vector:"):  # a constant vector of a written derivation
                base[nm] = self._vec(nm + "_", self.m if st == "vector:m" else n)
                continue
            base[nm] = self._gain(nm)
        for a, b in commuting_pairs(uses):
            if not gain_commutes_by_structure(self.structures.get(a), self.structures.get(b)):
                # every matrix commuting with a generic symmetric A is a polynomial in A
                A = base[a]
                k_ = len(A)  # n x n, or m x m for task gains
                if b not in base or len(base[b]) != k_ or len(base[b][0]) != k_ or len(A[0]) != k_:
                    continue  # gains of different sizes cannot commute: the step that cites it fails
                powers, Pk = [], [[sp.Integer(1 if i == j else 0) for j in range(k_)] for i in range(k_)]
                for _ in range(k_):
                    powers.append(Pk)
                    Pk = matmul(Pk, A, self)
                coef = [sp.Symbol(f"{b}_a{k}", real=True) for k in range(k_)]
                base[b] = [[sum(coef[k] * powers[k][i][j] for k in range(k_)) for j in range(k_)]
                           for i in range(k_)]
        vec = {nm: self._vec(nm) for nm in _VECTORS}
        if self.setpoint:
            for nm in ("qdot_d", "qddot_d", "qdddot_d"):
                vec[nm] = [[sp.Integer(0)] for _ in range(n)]
        chain = [("q", "qdot"), ("qdot", "qddot"), ("qddot", "qdddot"), ("q_d", "qdot_d"), ("qdot_d", "qddot_d"),
                 ("qddot_d", "qdddot_d"), ("g", "gdot")]
        for a, b in chain:
            for i in range(n):
                if vec[a][i][0] != 0:
                    self.rates[vec[a][i][0]] = vec[b][i][0]
        base.update(vec)
        if self.task_instance:  # only a task-space step refers to J, x, the environment
            self._task(base, vec)
        # the Lyapunov matrix of the linear error dynamics (computed torque)
        m = 2 * n
        if "sym:P_L" in uses:
            PL = [[sp.Symbol(f"pl{min(i, j)}{max(i, j)}", real=True) for j in range(m)] for i in range(m)]
        else:
            PL = [[sp.Symbol(f"pl{i}_{j}", real=True) for j in range(m)] for i in range(m)]
        zero = [[sp.Integer(0)] * n for _ in range(n)]
        eye = [[sp.Integer(1 if i == j else 0) for j in range(n)] for i in range(n)]
        if "lyap" in uses and not {"K_p", "K_v"} & self.task:
            neg = [[-x for x in row] for row in base["K_p"]], [[-x for x in row] for row in base["K_v"]]
            A = [zero[i] + eye[i] for i in range(n)] + [neg[0][i] + neg[1][i] for i in range(n)]
            AtP = matmul([list(c) for c in zip(*A)], PL, self)
            PA = matmul(PL, A, self)
            QL = [[-(AtP[i][j] + PA[i][j]) for j in range(m)] for i in range(m)]
        else:
            QL = [[sp.Symbol(f"ql{min(i, j)}{max(i, j)}", real=True) for j in range(m)] for i in range(m)]
        base["P_L"], base["Q_L"] = PL, QL
        Psym = sp.Symbol("P", real=True)
        base["P"] = [[Psym]]
        # dP/dt = g^T qdot only where "g = dP/dq" is cited
        self.rates[Psym] = (sum(vec["g"][i][0] * vec["qdot"][i][0] for i in range(n)) if "gravity" in uses
                            else sp.Symbol("Pdot", real=True))
        if "const_gains" not in uses:  # gains vary in time unless their constancy is cited
            for nm in ("K_p", "K_d", "K_v", "Lambda", "K_x") + tuple(sorted(self.task)) + tuple(
                    o for o in others if not self.structures.get(o, "").startswith("vector:")):
                for row in base.get(nm, ()):
                    for x in row:
                        for sym in sp.sympify(x).free_symbols:  # safe: sympy objects built here
                            self.rates.setdefault(sym, sp.Symbol(f"{sym.name}_dot", real=True))
        self._to_ring(base, [vec["qddot"][i][0] for i in range(n)])

    def _to_ring(self, base, qddot_syms):
        """Move every entry and rate into an exact polynomial ring (python-flint)."""
        from ...algebra import TrigRing

        symbols = set(qddot_syms)
        for m in base.values():
            for row in m:
                for x in row:
                    symbols |= sp.sympify(x).free_symbols  # safe: sympy objects built here
        for s, rate in self.rates.items():
            symbols |= {s} | sp.sympify(rate).free_symbols  # safe: sympy objects built here
        self.ring = R = TrigRing((), sorted(symbols, key=str))
        self._sym_base = base
        self._base = {}
        index = {nm: i for i, nm in enumerate(R.ctx.names())}  # (variable_to_index scans every name per call)
        self._rates = {}
        for s, rate in self.rates.items():
            nm = str(R.gen(s))
            self._rates[index[nm]] = (nm, R.from_expr(rate))
        self._rated = sorted(self._rates)
        self.qddot_names = [str(R.gen(s)) for s in qddot_syms]

    def base(self, name):
        if name not in self._base:
            if name not in self._sym_base:
                raise TypeError(f"no value for symbol {name}")
            R = self.ring
            self._base[name] = [[R.from_expr(x) for x in row] for row in self._sym_base[name]]
        return self._base[name]

    def const(self, x):
        return self.ring.const(x)

    def is_zero(self, x):
        return x.is_zero()

    def dt(self, x):
        out = self.ring.zero
        if x.is_constant():
            return out
        degs = x.degrees()
        for idx in self._rated:  # the variables with a rate, in index order (as the loop over every degree was)
            if degs[idx]:
                nm, rate = self._rates[idx]
                out += x.derivative(nm) * rate
        return out

    def qddot_coeffs(self, x):
        return [x.derivative(nm) for nm in self.qddot_names]

    def describe(self):
        return f"symbolic (n, m) = ({self.n}, {self.m})" if self.task_instance else f"symbolic n = {self.n}"

    def witness(self, x):
        """A random rational point where x (not identically zero) is non-zero.

        The point is given in the derivation's own terms: the entries of the
        base matrices and vectors it depends on (``D[1,2]``, ``Kd[1,1]``,
        ``qdot1``), 1-based, not the instance's internal symbols.
        """
        from ...exact import to_fmpq

        rng = random.Random(0)
        R = self.ring
        names = R.ctx.names()
        syms = R.params + R.extra
        used = {syms[int(nm[2:])] for nm, d in zip(names, x.degrees()) if d}
        for _ in range(10):
            vals = [to_fmpq(Fraction(rng.randint(-9, 9), rng.randint(1, 4))) for _ in names]
            v = x(*vals)
            if v != 0:
                at = {syms[int(nm[2:])]: sp.Rational(int(val.p), int(val.q)) for nm, val in zip(names, vals)}
                return {"instance": self.describe(), "value": str(v), "point": self._user_point(used, at)}
        return {"instance": self.describe()}

    def _user_point(self, used, at):
        """Values of the base entries that depend on the symbols ``used``, by their user names."""
        from ...control.gains import gain_symbol_name

        point, covered = {}, set()
        for name, m in self._sym_base.items():
            label = gain_symbol_name(name)
            vector = name in _VECTORS or name in ("x", "x_d", "x_e", "xdot_d", "xddot_d", "a_r", "v_x", "f_d", "xi")
            sym = len(m) == len(m[0]) and all(m[i][j] == m[j][i] for i in range(len(m)) for j in range(len(m)))
            for i, row in enumerate(m):
                for j, entry in enumerate(row):
                    free = sp.sympify(entry).free_symbols & used  # safe: sympy objects built here
                    if not free or (sym and j < i):
                        continue
                    covered |= free
                    key = f"{label}{i + 1}" if vector else (label if name == "P" else f"{label}[{i + 1},{j + 1}]")
                    point[key] = str(sp.sympify(entry).xreplace(at))  # safe: sympy objects built here
        for s_ in sorted(used - covered, key=str):  # rates with no entry of their own (Pdot, d/dt of a gain)
            point[s_.name] = str(at[s_])
        return point
