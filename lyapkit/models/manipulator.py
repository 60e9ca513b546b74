"""The Euler-Lagrange manipulator model every robot source produces.

    D(q) qdd + C(q, qd) qd + B qd + g(q) = u,    D = D1 + J

A :class:`Manipulator` holds the exact polynomial forms of D, C, g, B and J
(see :mod:`lyapkit.algebra`) and offers them as sympy matrices in two forms:
a compact readable form (each entry the shorter of its monomial form and its
angle-sum form, e.g. cos(q1 + q2); C is read off the angle-sum D, so a long
chain's C is never expanded) and an efficient form with common subexpressions.
"""

from __future__ import annotations

import os
import re
from fractions import Fraction
from functools import cached_property
from types import MappingProxyType

import flint
import numpy as np
import sympy as sp

from ..exact import to_fraction
from ..errors import InputError

__all__ = ["Manipulator", "NumericDynamics"]


def _frozen(x):
    """Nested lists of polynomials as nested tuples."""
    return tuple(_frozen(v) for v in x) if isinstance(x, (list, tuple)) else x


#: what a model is made of: set once, when it is built (its bounds, compiled functions and structure checks are
#: decided from these once per model object, so reassigning one would leave them vouching for another model)
_FIXED = frozenset({"chain", "ring", "params", "symbolic", "substituted", "D_poly", "C_poly", "g_poly",
                    "P_poly", "J_poly", "B_poly", "dD_poly"})


class Manipulator:
    """A robot manipulator model with exact dynamics.

    Built by :func:`lyapkit.derive_dynamics` (or :func:`lyapkit.load_robot`);
    not meant to be constructed by hand.

    Attributes
    ----------
    name : str
        Robot name.
    chain : Chain
        The kinematic tree it was derived from.
    ring : TrigRing
        The polynomial ring holding the exact forms.
    params : mapping
        Parameter symbol -> exact value (all parameters, kept or substituted); read-only on the model, whose
        certified bounds and compiled functions are computed from it once. The exact forms ``D_poly``,
        ``C_poly``, ``g_poly``, ``J_poly``, ``B_poly``, ``dD_poly`` are tuples for the same reason: a model
        with other forms is a new ``Manipulator``.
    symbolic : bool
        Whether the parameters are kept as symbols in D, C, g.
    substituted : dict
        The parameters replaced by their values before deriving (all of
        them when not symbolic; the ``--param`` ones when symbolic).
    q, qd, qdd : tuple of sympy.Symbol
        Joint positions, velocities and accelerations.
    """

    def __init__(self, *, name, chain, ring, params, symbolic, D_poly, C_poly, g_poly, P_poly,
                 J_poly, B_poly, dD_poly, substituted=None):
        self.name = name
        self.substituted = dict(substituted or {})
        self.chain = chain
        self.ring = ring
        # read-only: the certified bounds, compiled functions and caches of a model are computed from these values
        # once (a model with other values is a new model: load_robot(..., params=...))
        self.params = MappingProxyType(dict(params))
        self.symbolic = symbolic
        # read-only too (tuples): the kinetic structure, the enclosures and the bounds are decided once per model
        # object from these forms, so an edit in place would leave them vouching for a model that is gone
        self.D_poly, self.C_poly, self.g_poly = _frozen(D_poly), _frozen(C_poly), _frozen(g_poly)
        self.P_poly, self.J_poly, self.B_poly = P_poly, _frozen(J_poly), _frozen(B_poly)
        self.dD_poly = _frozen(dD_poly)
        self.q, self.qd, self.qdd = ring.q, ring.qd, ring.qdd

    def __setattr__(self, name, value):
        if name in _FIXED and name in self.__dict__:
            raise AttributeError(f"Manipulator.{name} is read-only: a model with other forms or values is a new "
                                 "Manipulator (load_robot(..., params=...))")
        object.__setattr__(self, name, value)

    def __repr__(self):
        return f"Manipulator({self.name!r}, n={self.n}, symbolic={self.symbolic})"

    # -- structure -----------------------------------------------------------
    @property
    def n(self) -> int:
        """Number of joints."""
        return self.ring.n

    @property
    def joints(self) -> list[dict]:
        """Joint descriptions: name, kind and limits."""
        return [{"name": b.joint, "kind": b.kind,
                 "limits": None if b.limits is None else [str(v) for v in b.limits]}
                for b in self.chain.bodies]

    @property
    def kinds(self) -> tuple:
        """Joint kinds in order."""
        return self.ring.kinds

    @property
    def param_symbols(self) -> tuple:
        """The parameter symbols that appear in D, C, g (empty when numeric)."""
        return self.ring.params

    # -- sympy forms -----------------------------------------------------------
    def _matrix(self, polys, compact=True, laurent=None):
        R = self.ring
        if not compact:
            return sp.Matrix([[R.to_expr(p) for p in row] for row in polys])
        if laurent is None:
            return sp.Matrix([[R.compact(p) for p in row] for row in polys])
        return sp.Matrix([[R.compact(p, L) for p, L in zip(row, lrow)] for row, lrow in zip(polys, laurent)])

    @cached_property
    def D_angle_sums(self) -> list:
        """D(q) in the ring of angle sums (:class:`lyapkit.algebra.AngleSums`), n x n."""
        A, n = self.ring.angle_sums, self.n
        out = [[None] * n for _ in range(n)]
        for a in range(n):
            for b in range(a, n):
                out[a][b] = out[b][a] = A.from_trig(self.D_poly[a][b])
        return out

    @cached_property
    def D_compact_forms(self) -> list:
        """The ``laurent`` argument of :meth:`lyapkit.algebra.TrigRing.compact` for each entry of D: its
        angle-sum image, or False where the conversion grew past four times the entry's monomials (it could
        not be shorter; a spatial arm's D can be dozens of times longer, see
        :meth:`lyapkit.algebra.AngleSums.from_trig`)."""
        A, n = self.ring.angle_sums, self.n
        out = [[None] * n for _ in range(n)]
        for a in range(n):
            for b in range(a, n):
                p = self.D_poly[a][b]
                L = A.from_trig(p, limit=4 * len(p) + 16)
                out[a][b] = out[b][a] = False if L is None else L
        return out

    @cached_property
    def angle_sums_help(self) -> bool:
        """Whether D's angle-sum form is shorter than its monomial form (a planar chain's is, by far; a
        spatial arm's, with its products of rotations, is usually longer, and so is its C: the Panda's C
        has 46,648 monomials and 728,508 Laurent terms). When it is not, C is printed in monomials."""
        n = self.n
        forms = [self.D_compact_forms[a][b] for a in range(n) for b in range(a, n)]
        if any(L is False for L in forms):
            return False
        return sum(map(len, forms)) < 2 * sum(len(self.D_poly[a][b]) for a in range(n) for b in range(a, n))

    @cached_property
    def C_compact_forms(self) -> list:
        """The ``laurent`` argument of :meth:`lyapkit.algebra.TrigRing.compact` for each entry of C:
        :attr:`C_angle_sums` where angle sums help (:attr:`angle_sums_help`), else False (monomials)."""
        return self.C_angle_sums if self.angle_sums_help else [[False] * self.n for _ in range(self.n)]

    @cached_property
    def C_angle_sums(self) -> list:
        """C(q, qd) from the Christoffel symbols of :attr:`D_angle_sums` (equal to C_poly's image)."""
        A, n = self.ring.angle_sums, self.n
        DL = self.D_compact_forms if self.angle_sums_help else self.D_angle_sums  # the same images where both exist
        dD = [[[None] * n for _ in range(n)] for _ in range(n)]
        for k in range(n):
            for a in range(n):
                for b in range(a, n):
                    dD[k][a][b] = dD[k][b][a] = A.diff(DL[a][b], k)
        half = flint.fmpq(1, 2)
        C = [[None] * n for _ in range(n)]
        for k in range(n):
            for j in range(n):
                acc = A.zero
                for i in range(n):
                    gamma = dD[i][k][j] + dD[j][k][i] - dD[k][i][j]
                    if not gamma.is_zero():
                        acc += gamma * A.gen(f"qd{i + 1}")
                C[k][j] = acc * half
        return C

    @cached_property
    def D(self) -> sp.Matrix:
        """Inertia matrix D(q) = D1(q) + J (symmetric positive definite)."""
        return self._matrix(self.D_poly, laurent=self.D_compact_forms)

    @cached_property
    def C(self) -> sp.Matrix:
        """Coriolis/centrifugal matrix C(q, qd) from Christoffel symbols."""
        return self._matrix(self.C_poly, laurent=self.C_compact_forms)

    @cached_property
    def g(self) -> sp.Matrix:
        """Gravity vector g(q) = dP/dq."""
        return self._matrix([[p] for p in self.g_poly], laurent=[[p] for p in self.g_angle_sums])

    @cached_property
    def g_angle_sums(self) -> list:
        """g(q) in the ring of angle sums, from P (one conversion: the g_k's expanded forms repeat P's sums)."""
        A = self.ring.angle_sums
        P = A.from_trig(self.P_poly)
        return [A.diff(P, k) for k in range(self.n)]

    @cached_property
    def B(self) -> sp.Matrix:
        """Viscous friction matrix (diagonal)."""
        return sp.diag(*[self.ring.to_expr(p) for p in self.B_poly])

    @cached_property
    def J(self) -> sp.Matrix:
        """Reflected rotor inertia J = diag(Jm G^2), included in D."""
        return sp.diag(*[self.ring.to_expr(p) for p in self.J_poly])

    @cached_property
    def Cqd_poly(self) -> list:
        """The Coriolis/centrifugal vector C(q, qd) qd as polynomials."""
        n, R = self.n, self.ring
        return [R.reduce(sum((self.C_poly[k][j] * R.qd_(j) for j in range(n)), R.zero)) for k in range(n)]

    @cached_property
    def Cqd(self) -> sp.Matrix:
        """The Coriolis/centrifugal vector C(q, qd) qd."""
        return self._matrix([[p] for p in self.Cqd_poly])

    @cached_property
    def Ddot_poly(self) -> list:
        """dD/dt = sum_i dD/dq_i qd_i as polynomials."""
        n, R = self.n, self.ring
        return [[R.reduce(sum((self.dD_poly[i][a][b] * R.qd_(i) for i in range(n)), R.zero))
                 for b in range(n)] for a in range(n)]

    @cached_property
    def tau_poly(self) -> list:
        """Inverse dynamics D qdd + C qd + B qd + g as polynomials in q, qd, qdd."""
        n, R = self.n, self.ring
        out = []
        for k in range(n):
            acc = self.Cqd_poly[k] + self.g_poly[k] + self.B_poly[k] * R.qd_(k)
            for j in range(n):
                acc += self.D_poly[k][j] * R.qdd_(j)
            out.append(R.reduce(acc))
        return out

    def inverse_dynamics(self, qdd=None) -> sp.Matrix:
        """tau = D(q) qdd + C(q, qd) qd + B qd + g(q) as a sympy vector."""
        tau = self._matrix([[p] for p in self.tau_poly], compact=False)
        if qdd is not None:
            tau = tau.subs(dict(zip(self.qdd, qdd)))
        return tau

    def cse(self):
        """Efficient form: common subexpressions of D, C qd, g.

        Returns ``(replacements, [D, Cqd, g])`` as from :func:`sympy.cse`.
        """
        D = self._matrix(self.D_poly, compact=False)
        Cqd = self._matrix([[p] for p in self.Cqd_poly], compact=False)
        g = self._matrix([[p] for p in self.g_poly], compact=False)
        return sp.cse([D, Cqd, g], optimizations="basic")

    # -- numbers ----------------------------------------------------------------
    def state_point(self, q, qd=None, qdd=None, exact=False):
        """A state as the ring's exact evaluation point: (points of q, qd, qdd).

        Revolute angles become exact (cos, sin) pairs of their float values
        (or are taken as such pairs when ``exact``), the rest exact rationals.
        """
        n = self.n
        if len(q) != n or (qd is not None and len(qd) != n) or (qdd is not None and len(qdd) != n):
            raise InputError(f"{self.name}: expected {n} values for q, qd and qdd")
        pts = []
        for k, v in zip(self.kinds, q):
            if k == "revolute":
                if exact:
                    pts.append(v)  # already a (c, s) pair
                else:
                    pts.append((Fraction(float(np.cos(float(v)))), Fraction(float(np.sin(float(v))))))
            else:
                pts.append(v if exact else Fraction(float(v)))
        conv = (lambda x: x) if exact else (lambda x: Fraction(float(x)))
        qd_ = None if qd is None else [conv(v) for v in qd]
        qdd_ = None if qdd is None else [conv(v) for v in qdd]
        return pts, qd_, qdd_

    def eval_polys(self, polys, pts, qd, qdd, as_float=True):
        """Rows of polynomials at a :meth:`state_point`: a float array, or exact ``fmpq`` rows."""
        R = self.ring
        vals = self.params
        out = [[R.evaluate(p, pts, qd, qdd, vals) for p in row] for row in polys]
        if as_float:
            return np.array([[float(to_fraction(x)) for x in row] for row in out])
        return out

    def _terms(self):
        if getattr(self, "_n_terms", None) is None:
            self._n_terms = (sum(len(p) for row in self.D_poly for p in row)
                             + sum(len(p) for row in self.C_poly for p in row) + sum(len(p) for p in self.g_poly))
        return self._n_terms

    def numeric(self):
        """The model's D, C, g as a compiled CasADi function (built once per model, the C cached on disk):
        a :class:`NumericDynamics`, which calls the compiled C through its entry point. Without a C
        compiler (or with ``LYAPKIT_NO_COMPILE=1``) the CasADi function is interpreted."""
        if getattr(self, "_numeric", None) is None:
            self._numeric = NumericDynamics(self)
        return self._numeric

    def evaluate(self, q, qd=None, qdd=None, *, exact=None) -> dict:
        """Float values of D, C, g, C qd (and tau if qdd is given) at a state.

        A state of floats is evaluated by compiled code (:meth:`numeric`, about 1e-16 relative; a few
        us a call once built: 3.6 us on the UR5, against about 20 us through CasADi's call). A state
        given in exact numbers (int, Fraction, sympy Rational; or ``exact=True``) is evaluated exactly in
        rationals at the float cos/sin of q and rounded once.
        """
        if exact is None:
            # a float array holds floats (the common case, decided without a loop over its entries)
            exact = not (any(isinstance(v, np.ndarray) and v.dtype.kind == "f" and v.size for v in (q, qd, qdd))
                         or any(isinstance(v, (float, np.floating))
                                for v in (*q, *(() if qd is None else qd), *(() if qdd is None else qdd))))
            # a very large model (the Panda: 5 10^4 terms) takes seconds to build its numeric function:
            # one-off calls stay exact unless it was built (robot.numeric()) already
            if not exact and getattr(self, "_numeric", None) is None and self._terms() > NUMERIC_TERMS:
                exact = True
        if not exact:
            return self.numeric()(q, qd, qdd)
        if qd is None:
            qd = [0] * self.n
        pts, qd_, qdd_ = self.state_point(q, qd, qdd)
        out = {
            "D": self.eval_polys(self.D_poly, pts, qd_, None),
            "C": self.eval_polys(self.C_poly, pts, qd_, None),
            "g": self.eval_polys([[p] for p in self.g_poly], pts, qd_, None)[:, 0],
            "Cqd": self.eval_polys([[p] for p in self.Cqd_poly], pts, qd_, None)[:, 0],
        }
        if qdd is not None:
            out["tau"] = self.eval_polys([[p] for p in self.tau_poly], pts, qd_, qdd_)[:, 0]
        return out


#: largest model (polynomial terms of D, C, g) :meth:`Manipulator.evaluate` builds a numeric function for
#: on its own (the UR5 has 4347, the Panda 52349)
NUMERIC_TERMS = 20_000
#: largest function (CasADi instructions) :class:`NumericDynamics` compiles to C (the UR5 has about 10^4)
COMPILE_INSTRUCTIONS = 40_000


def _numeric_index(robot, compiling):
    """The cache entry of a model's :class:`NumericDynamics` function (keyed by the canonical model, whether it
    is compiled, the lyapkit and CasADi versions and the compiler flags)."""
    import casadi as ca

    from .. import __version__
    from ..diskcache import cache_dir, entry_key
    from .canonical import canonical_model
    from ..simulate.compile import FLAGS

    key = entry_key(canonical_model(robot), "numeric", compiling, COMPILE_INSTRUCTIONS, ca.__version__,
                    " ".join(FLAGS), __version__)
    return cache_dir() / f"numeric-{key}.json"


#: the file names an index entry may give: a compiled library of the compile cache (the function's name and its
#: source's hash) or a saved CasADi function (the index's own key)
_LIBRARY = re.compile(r"lyapkit_dynamics_\d+-[0-9a-f]{24}\.so")
_SAVED = re.compile(r"numeric-[0-9a-f]{32}\.casadi")


def _store_indexed(index, fn, path, why):
    """Record the compiled library ``path`` of ``fn`` (or, interpreted, ``fn`` saved beside it, with ``why``)."""
    from ..diskcache import write_entry
    from ..simulate.compile import library_dir

    if path is not None:
        write_entry(index, {"library": path.name, "name": fn.name()})
        return
    saved = library_dir() / index.with_suffix(".casadi").name
    tmp = saved.with_suffix(f".{os.getpid()}.tmp")
    try:
        saved.parent.mkdir(parents=True, exist_ok=True)
        fn.save(str(tmp))
        tmp.replace(saved)
    except (OSError, RuntimeError):
        tmp.unlink(missing_ok=True)
        return
    write_entry(index, {"saved": saved.name, "name": fn.name(), "why": str(why)})


def _load_indexed(robot, index):
    """(function, its file, compiled, why interpreted) of an index entry, or None: no entry, a file name that is
    not one lyapkit writes, a missing file, one that does not load or has other inputs and outputs, or one whose
    values at a fixed state differ from the model's exact evaluation (with a warning on stderr: the entry or
    the file was changed; the function is then built afresh). A check at one state catches a stale or broken
    file, not a forged one: these functions give numbers to look at (:meth:`Manipulator.evaluate`, the sampled
    k_c), never a certificate's evidence."""
    import casadi as ca

    from ..diskcache import read_entry
    from ..simulate.compile import library_dir, library_intact

    data = read_entry(index)
    if data is None:
        return None
    n, name = robot.n, data.get("name")
    lib, saved = data.get("library"), data.get("saved")
    if name != f"lyapkit_dynamics_{n}":
        return None
    if isinstance(lib, str) and _LIBRARY.fullmatch(lib) and lib.startswith(name + "-"):
        path, compiled = library_dir() / lib, True
    elif isinstance(saved, str) and saved == index.with_suffix(".casadi").name and _SAVED.fullmatch(saved):
        path, compiled = library_dir() / saved, False
    else:
        return None
    if not path.is_file() or (compiled and not library_intact(path)):  # a truncated library: dlopen dies of SIGBUS
        return None
    try:
        fn = ca.external(name, str(path)) if compiled else ca.Function.load(str(path))
    except RuntimeError:
        return None
    if (fn.n_in(), fn.n_out(), fn.nnz_in(0), fn.nnz_out(0)) != (1, 1, 2 * n, 2 * n * n + 3 * n):
        return None
    why = _spot_check(robot, fn)
    if why:
        import sys

        print(f"lyapkit: warning: cached numeric model {path} refused: {why}; building it afresh", file=sys.stderr)
        return None
    return fn, path, compiled, str(data.get("why", ""))


def _spot_check(robot, fn):
    """Why the compiled ``fn`` is not the model's D, C, g, C qd, B at a fixed state (compared with the exact
    evaluation, relative 1e-9 of the largest entry), or None."""
    n = robot.n
    q = [Fraction(3 * i + 1, 7) - Fraction(1, 2) for i in range(n)]
    qd = [Fraction((-1) ** i * (i + 2), 5) for i in range(n)]  # none zero: every column of C and every B shows
    qdd = [Fraction(i + 1, 3) for i in range(n)]
    want = robot.evaluate(q, qd, qdd, exact=True)
    out = np.asarray(fn(np.array([float(v) for v in q + qd]))).ravel()
    D, C = out[:n * n].reshape(n, n), out[n * n:2 * n * n].reshape(n, n)
    g, cqd, b = (out[2 * n * n + k * n:2 * n * n + (k + 1) * n] for k in range(3))
    tau = D @ np.array(qdd, float) + cqd + b * np.array(qd, float) + g
    for key, got in (("D", D), ("C", C), ("g", g), ("Cqd", cqd), ("tau", tau)):
        ref = np.asarray(want[key], float)
        if not np.all(np.isfinite(got)) or np.abs(got - ref).max() > 1e-9 * (1 + np.abs(ref).max()):
            return f"its {key} differs from the model's"
    return None


class NumericDynamics:
    """D, C, g and C qd of a numeric model as one compiled function.

    ``nd(q, qd, qdd)`` gives the dict of :meth:`Manipulator.evaluate` for one state: the compiled C is
    called through its entry point (:class:`lyapkit.simulate.compile.EntryPoint`, a few us on a
    6-joint arm), or, without a compiler, the interpreted CasADi function is (about 15 us more).
    ``nd.batch(Q, QD)`` evaluates many states at once (a mapped function, a few us per state).

    Parameters
    ----------
    robot : Manipulator
        A model with numeric parameters.
    direct : bool
        Call compiled code through its C entry point (default); False calls the CasADi external
        loaded from the same library (the comparison the tests and benchmarks make).

    Attributes
    ----------
    fn : casadi.Function
        The function of the stacked state (q, qd): the compiled external, or the interpreted function.
    compiled : bool
        Whether ``fn`` is compiled C.
    direct : bool
        Whether single states go through the C entry point.
    note : str
        What is used, and why.
    """

    def __init__(self, robot, direct=True):
        import casadi as ca

        from ..simulate.compile import EntryPoint, discard_library, compile_function, switched_off

        n = self.n = robot.n
        self.compiled, self.direct, self._entry, self._maps = False, False, None, {}
        off = switched_off()
        index = _numeric_index(robot, off is None)
        got = _load_indexed(robot, index)
        if got is not None:  # this very model's function, checked at a state: no SX graph to build (4 s, Panda)
            self.fn, path, self.compiled, why = got
            if not self.compiled:
                self.note = f"interpreted CasADi function ({why}; loaded from the cache)"
                return
            why = f"cached {path.name}"
        else:
            from ..simulate.system import model_values

            q, qd = ca.SX.sym("q", n), ca.SX.sym("qd", n)
            v = model_values(robot, q, qd)  # the simulator's SX values of D, C, B, g
            D, C = (ca.vertcat(*[ca.horzcat(*row) for row in v[k]]) for k in ("D", "C"))
            g = ca.vertcat(*[row[0] for row in v["g"]])
            b = ca.vertcat(*[v["B"][i][i] for i in range(n)])
            fn = ca.Function(f"lyapkit_dynamics_{n}", [ca.vertcat(q, qd)],
                             [ca.vertcat(ca.vec(D.T), ca.vec(C.T), g, ca.mtimes(C, qd), b)])
            self.fn = fn
            path, why, lasting = None, off, True  # lasting: the function stays interpreted in this setting
            if off is None and fn.n_instructions() > COMPILE_INSTRUCTIONS:  # the C compiler would take minutes
                why = (f"{fn.n_instructions()} instructions, more than the {COMPILE_INSTRUCTIONS} compiled for a "
                       "quick evaluate")
            elif off is None:
                lasting = False  # a compiler missing or failing now may work next time: not recorded
                suspect = False
                for _ in range(2):
                    path, why = compile_function(fn)
                    if path is None:
                        break
                    try:
                        lib = ca.external(fn.name(), str(path))
                    except RuntimeError as exc:
                        discard_library(path)  # as compiled() does: the next build compiles it afresh
                        path, why = None, f"loading {path.name} failed: {str(exc)[:120]}"
                        break
                    if (suspect or why.startswith("cached")) and _spot_check(robot, lib):
                        # the compile cache's file of this source is not this function (edited or swapped):
                        # removed and compiled afresh (once the old library is let go: dlopen of the same path
                        # would return it)
                        del lib
                        discard_library(path)
                        path, why, suspect = None, f"{path.name} in the cache is not this model's", True
                        continue
                    self.fn, self.compiled = lib, True
                    break
            if path is not None or lasting:
                _store_indexed(index, fn, path, why)
            if path is None:
                self.note = f"interpreted CasADi function ({why})"
                return
        self.note = f"compiled C ({why}), called through the CasADi external"
        if direct:
            try:
                self._entry = EntryPoint(path, self.fn)
            except (OSError, ValueError) as exc:
                why_not = str(exc).replace(str(path), os.path.basename(str(path)))  # the cache path can be long
                self.note += f" (its C entry point could not be used: {why_not[:200]})"
            else:
                self.direct = True
                self.note = f"compiled C ({why}), called through its C entry point"

    def _split(self, out):
        """D, C, g, C qd, diag B from the function's outputs (the last axis of ``out``)."""
        n, lead = self.n, out.shape[:-1]
        D = out[..., :n * n].reshape(*lead, n, n)
        C = out[..., n * n:2 * n * n].reshape(*lead, n, n)
        g, cqd, b = (out[..., 2 * n * n + k * n:2 * n * n + (k + 1) * n] for k in range(3))
        return D, C, g, cqd, b

    def _vector(self, v, what):
        v = np.asarray(v, dtype=float)
        if v.shape != (self.n,):
            if v.size != self.n:
                raise InputError(f"{what}: expected {self.n} values, got {v.size}")
            v = v.reshape(self.n)
        return v

    def __call__(self, q, qd=None, qdd=None):
        n = self.n
        q = self._vector(q, "q")
        qd = None if qd is None else self._vector(qd, "qd")
        entry = self._entry
        if entry is not None:
            with entry.lock:
                x = entry.inputs[0]
                x[:n] = q
                if qd is None:
                    x[n:] = 0.0
                else:
                    x[n:] = qd
                entry.run()
                out = entry.outputs[0].copy()
        else:
            out = np.asarray(self.fn(np.concatenate([q, np.zeros(n) if qd is None else qd]))).ravel()
        D, C, g, cqd, b = self._split(out)
        res = {"D": D, "C": C, "g": g, "Cqd": cqd}
        if qdd is not None:
            res["tau"] = D @ self._vector(qdd, "qdd") + cqd + (0.0 if qd is None else b * qd) + g
        return res

    def batch(self, Q, QD=None):
        """D, C, g, C qd at the rows of Q (and QD): arrays with a leading axis of states."""
        Q = np.asarray(Q, dtype=float)
        m, n = Q.shape
        QD = np.zeros_like(Q) if QD is None else np.asarray(QD, dtype=float)
        if m not in self._maps:
            self._maps[m] = self.fn.map(m)
        D, C, g, cqd, _ = self._split(np.asarray(self._maps[m](np.concatenate([Q, QD], axis=1).T)).T)
        return {"D": D, "C": C, "g": g, "Cqd": cqd}
