"""Euler-Lagrange dynamics of a serial/tree chain: D(q), Christoffel C, g(q).

The derivation runs entirely in the exact trigonometric polynomial ring of
:mod:`lyapkit.algebra`, so every entry comes out in canonical form with no
``simplify``/``trigsimp`` (DESIGN.md decision 4):

* D(q) = sum_i m_i Jv_i^T Jv_i + Jw_i^T I_i Jw_i + J, with the Jacobians of
  body i expressed in body i's own frame (they depend only on the joints
  between the base of the path and the body, which keeps them small), the
  inertia I_i about the centre of mass and J = diag(Jm G^2) the reflected
  rotor inertia (the lecture's D = D1 + J);
* C(q, qd) from the Christoffel symbols of the first kind,
  c_kj = sum_i 1/2 (d d_kj/dq_i + d d_ki/dq_j - d d_ij/dq_k) qd_i;
* g(q) = dP/dq with P = -sum_i m_i g0 . p_ci.

Reference: M. W. Spong, S. Hutchinson, M. Vidyasagar, *Robot Modeling and
Control*, 2nd ed., Wiley 2020, sections 6.3-6.4 (eqs. 6.29, 6.56-6.60).
"""

from __future__ import annotations

import math
from fractions import Fraction
from pathlib import Path

import sympy as sp

from .algebra import TrigRing
from .errors import InputError, ModelError
from .models import BUILTIN_ROBOTS, load_chain
from .models.chain import PRISMATIC, REVOLUTE, Chain, check_magnitude, validate_chain
from .models.library import builtin_path
from .models.transforms import exact_cos_sin
from .progress import progress

__all__ = ["derive_dynamics", "load_robot", "planar2", "puma560", "resolve_params", "world_kinematics", "MAX_SYMBOLIC_JOINTS", "MAX_INERTIA_TERMS",
           "Frames", "jacobian_columns", "add_kinetic_energy"]

#: Chains with more joints than this are refused before any derivation. D, C
#: and g are built as expanded trigonometric polynomials, whose size grows
#: exponentially with the joints (a spatial chain about 2.5x per joint, a
#: planar one about 2.2x: cos(q1 + ... + qk) expands into 2^(k-1) monomials);
#: the term budget below is what stops a large model, this only refuses
#: absurd ones up front. ``lyapkit dynamics`` (derivation, checks, printing;
#: a whole process, 2-core machine, load 1-2): a 10-joint spatial arm with
#: alternating twists and d offsets (D 28,070 terms) 5.4-7.3 s, tested to
#: finish within 20 s (tests/test_limits.py); the same arm with a offsets and
#: centres of mass off the axes (86,541 terms) 31 s; a 12-link planar chain
#: 38 s with numeric parameters (81,650 terms), 76 s with symbolic ones
#: (147,958 terms). Numeric evaluation (``--at``) evaluates the same
#: polynomials, so it has the same limit.
MAX_SYMBOLIC_JOINTS = 12

#: Budget of the derivation, in polynomial terms of D(q) (upper triangle).
#: C has about 10-20 times as many terms as D and is what the checks, the
#: numeric evaluation and the printers pay for; the derivation stops as soon
#: as D exceeds this. Sized for the 12-link planar chain with symbolic
#: parameters (147,958; the longest chain issue 15 compares with Kane's
#: method; ``dynamics --symbolic`` on it 76 s, see above). Refused: the
#: general arm above with 11 joints (221,258 terms, refused after 4.6 s) or
#: 12 (561,548 terms, 10.6 s); the running check stops it there. The sympy
#: matrices of long chains stay small: they are read off the angle-sum form
#: (:class:`lyapkit.algebra.AngleSums`), 13,741 Laurent terms for that D.
MAX_INERTIA_TERMS = 150_000


# ---------------------------------------------------------------------------
# transforms as (R, p) pairs of ring polynomials
def _fixed(ring, T):
    R = [[ring.from_expr(T[i, j]) for j in range(3)] for i in range(3)]
    p = [ring.from_expr(T[i, 3]) for i in range(3)]
    return R, p


def _compose(ring, A, B):
    (Ra, pa), (Rb, pb) = A, B
    R = [[ring.reduce(Ra[i][0] * Rb[0][j] + Ra[i][1] * Rb[1][j] + Ra[i][2] * Rb[2][j])
          for j in range(3)] for i in range(3)]
    p = [ring.reduce(Ra[i][0] * pb[0] + Ra[i][1] * pb[1] + Ra[i][2] * pb[2] + pa[i]) for i in range(3)]
    return R, p


def _motion(ring, i, kind, offset):
    z, o = ring.zero, ring.one
    if kind == REVOLUTE:
        c0, s0 = exact_cos_sin(offset)
        c, s = ring.cos(i), ring.sin(i)
        cq = c * ring.const(c0) - s * ring.const(s0)
        sq = s * ring.const(c0) + c * ring.const(s0)
        return [[cq, -sq, z], [sq, cq, z], [z, z, o]], [z, z, z]
    return [[o, z, z], [z, o, z], [z, z, o]], [z, z, ring.var(i) + ring.from_expr(offset)]


def _cross(ring, a, b):
    return [ring.reduce(a[1] * b[2] - a[2] * b[1]),
            ring.reduce(a[2] * b[0] - a[0] * b[2]),
            ring.reduce(a[0] * b[1] - a[1] * b[0])]


def resolve_params(chain: Chain, overrides=None) -> dict:
    """Parameter defaults with overrides applied (names or symbols as keys).

    Raises
    ------
    InputError
        When an override names no parameter of the robot.
    """
    values = dict(chain.params)
    by_name = {str(s): s for s in values}
    for key, val in (overrides or {}).items():
        name = str(key)
        if name not in by_name:
            known = ", ".join(sorted(by_name)) or "none"
            raise InputError(field=("param", name), detail=f"{chain.name} has no parameter '{name}' "
                             f"(parameters: {known})")
        if isinstance(val, float) and math.isfinite(val):
            val = sp.Rational(str(Fraction(repr(val))))  # the shortest decimal repr: 0.1 is 1/10
        val = sp.Rational(val) if isinstance(val, (int, str, Fraction)) else val
        if not getattr(val, "is_Rational", False):
            raise InputError(field=("param", name), detail=f"expected an exact number, got {val}")
        try:
            check_magnitude(val, "value")
        except InputError as exc:
            raise InputError(field=("param", name), detail=str(exc).removeprefix("value: ")) from None
        values[by_name[name]] = val
    if overrides:
        validate_chain(chain, values, f"{chain.source or chain.name} with --param")
    return values


class Frames:
    """Per-body transforms in the ring (world and relative)."""

    def __init__(self, ring, chain, subs):
        self.ring = ring
        self.bodies = chain.bodies
        self.before, self.local = [], []
        for i, b in enumerate(chain.bodies):
            before = _fixed(ring, b.before.subs(subs) if subs else b.before)
            after = _fixed(ring, b.after.subs(subs) if subs else b.after)
            off = b.offset.subs(subs) if subs else b.offset
            self.before.append(before)
            # motion(q_i) @ after : body frame relative to its joint frame
            self.local.append(_compose(ring, _motion(ring, i, b.kind, off), after))
        self.world = []
        for i, b in enumerate(chain.bodies):
            base = self.world[b.parent] if b.parent >= 0 else None
            joint = self.before[i] if base is None else _compose(ring, base, self.before[i])
            self.world.append(_compose(ring, joint, self.local[i]))

    def path(self, i):
        """Joint indices from the root of body i's branch down to i."""
        out = []
        while i >= 0:
            out.append(i)
            i = self.bodies[i].parent
        return out[::-1]

    def relative(self, i):
        """{j: X(j, i)}: transform from joint frame j to body frame i, j on the path."""
        out = {i: self.local[i]}
        child = i
        j = self.bodies[i].parent
        while j >= 0:
            X = _compose(self.ring, self.before[child], out[child])
            out[j] = _compose(self.ring, self.local[j], X)
            child, j = j, self.bodies[j].parent
        return out


def world_kinematics(ring, chain, subs=None):
    """World transforms (R, p) of every body frame as ring polynomials."""
    return Frames(ring, chain, subs).world


def jacobian_columns(ring, frames, i, com):
    """Body-frame linear and angular Jacobian columns of body i's centre of mass."""
    cols_v, cols_w = {}, {}
    for j, (Rr, pr) in frames.relative(i).items():
        zj = [Rr[2][0], Rr[2][1], Rr[2][2]]  # R^T e_z: joint axis in body-i coordinates
        if frames.bodies[j].kind == PRISMATIC:
            cols_v[j], cols_w[j] = zj, None
            continue
        # joint origin in body-i coordinates is -R^T p; lever = com - origin
        lever = [ring.reduce(com[k] + Rr[0][k] * pr[0] + Rr[1][k] * pr[1] + Rr[2][k] * pr[2]) for k in range(3)]
        cols_v[j], cols_w[j] = _cross(ring, zj, lever), zj
    return cols_v, cols_w


def add_kinetic_energy(ring, D, m, Ic, cols_v, cols_w):
    """Add m Jv^T Jv + Jw^T Ic Jw to the upper triangle of D (in place, unreduced), from one body's Jacobian
    columns (:func:`jacobian_columns`; an angular column None for a prismatic joint)."""
    js = sorted(cols_v)
    Iw = {}
    for j in js:
        w = cols_w[j]
        Iw[j] = None if w is None else [ring.reduce(Ic[r][0] * w[0] + Ic[r][1] * w[1] + Ic[r][2] * w[2])
                                        for r in range(3)]
    for a_ix, ja in enumerate(js):
        va = cols_v[ja]
        for jb in js[a_ix:]:
            vb = cols_v[jb]
            term = m * (va[0] * vb[0] + va[1] * vb[1] + va[2] * vb[2])
            if cols_w[ja] is not None and Iw[jb] is not None:
                wa = cols_w[ja]
                term += wa[0] * Iw[jb][0] + wa[1] * Iw[jb][1] + wa[2] * Iw[jb][2]
            D[ja][jb] = D[ja][jb] + term


def _add_body(ring, frames, D, P, gvec, i, b, conv, convm):
    """Add body i's kinetic energy to D (in place); return P with its potential energy."""
    m = conv(b.mass)
    com = [conv(b.com[k]) for k in range(3)]
    Ic = convm(b.inertia)
    if m.is_zero() and all(e.is_zero() for row in Ic for e in row):
        return P
    add_kinetic_energy(ring, D, m, Ic, *jacobian_columns(ring, frames, i, com))
    Rw, pw = frames.world[i]
    pc = [ring.reduce(Rw[k][0] * com[0] + Rw[k][1] * com[1] + Rw[k][2] * com[2] + pw[k]) for k in range(3)]
    return P - m * (gvec[0] * pc[0] + gvec[1] * pc[1] + gvec[2] * pc[2])


def _check_budget(D, where, symbolic, ring=None):
    """Refuse a model whose D(q) has more terms than MAX_INERTIA_TERMS.

    With ``ring`` (while bodies are being added) the entries are not yet in
    normal form and may hold several times the terms they reduce to: past
    four times the budget they are reduced in place (with ``ring``) and
    counted again, and only a reduced D over four times the budget stops the
    derivation there (a runaway). Without ``ring`` D is reduced and held to the
    budget itself.
    """
    n = len(D)

    def count():
        return sum(len(D[a][b]) for a in range(n) for b in range(a, n))

    terms = count()
    limit = MAX_INERTIA_TERMS if ring is None else 4 * MAX_INERTIA_TERMS
    if terms > limit and ring is not None:
        # a 10-joint arm with a = 0 (KUKA-like) has 170,000 terms before reduction and 28,070 after
        for a in range(n):
            for b in range(a, n):
                D[a][b] = ring.reduce(D[a][b])  # the upper triangle, the only one filled so far
        terms = count()
    if terms > limit:
        hint = " (try --numeric: symbolic parameters multiply the terms)" if symbolic else ""
        raise ModelError(f"{where}: dynamics refused: D(q) has more than {MAX_INERTIA_TERMS:,} polynomial "
                         f"terms ({terms:,}{'' if ring is None else ' so far'}), and C would be 10-20 times "
                         f"larger{hint}")


def derive_dynamics(chain: Chain, params=None, *, symbolic=None, name=None):
    """Derive D(q), Christoffel C(q, qd) and g(q) of a chain.

    Parameters
    ----------
    chain : Chain
        The robot.
    params : dict, optional
        Parameter overrides, name (or symbol) -> exact number.
    symbolic : bool, optional
        Keep the parameters as symbols (default for n <= 3) or substitute
        their numeric values before deriving (default for larger robots; much
        faster, the only practical choice for a 6-DOF arm). Parameters given
        in ``params`` are substituted either way: pinning a value is asking
        for it.
    name : str, optional
        Name to give the model (defaults to the chain's).

    Returns
    -------
    Manipulator

    Examples
    --------
    >>> from lyapkit.models.library import planar2_chain
    >>> robot = derive_dynamics(planar2_chain())
    >>> robot.D[1, 1]
    I2 + lc2**2*m2
    """
    from .models.manipulator import Manipulator

    values = resolve_params(chain, params)
    where = chain.source or chain.name
    if chain.n > MAX_SYMBOLIC_JOINTS:
        raise ModelError(
            f"{where}: dynamics of a chain with {chain.n} joints refused: at most {MAX_SYMBOLIC_JOINTS} "
            "(the exact D, C, g grow exponentially with the joints, and --at evaluates the same exact form)")
    if symbolic is None:
        symbolic = chain.n <= 3
    kinds = [b.kind for b in chain.bodies]
    for b in chain.bodies:
        if b.kind not in (REVOLUTE, PRISMATIC):
            raise ModelError(f"{chain.source or chain.name}: joint '{b.joint}': unknown joint type '{b.kind}'")
    # parameters pinned with --param are substituted even in a symbolic model
    pinned = {sym for sym in values if str(sym) in {str(k) for k in (params or {})}}
    if symbolic:
        kept = [s for s in values if s not in pinned]
        subs = {s: values[s] for s in pinned} or None
    else:
        kept = []
        subs = values
    ring = TrigRing(kinds, kept)
    frames = Frames(ring, chain, subs)
    n = chain.n

    def conv(x):
        return ring.from_expr(x.subs(subs) if subs else x)

    def convm(M):
        return [[conv(M[a, b]) for b in range(M.cols)] for a in range(M.rows)]

    D = [[ring.zero] * n for _ in range(n)]
    P = ring.zero
    gvec = [conv(chain.gravity[k]) for k in range(3)]
    with progress(n, f"dynamics of {chain.name}: bodies") as advance:
        for i, b in enumerate(chain.bodies):
            P = _add_body(ring, frames, D, P, gvec, i, b, conv, convm)
            _check_budget(D, where, symbolic, ring)
            advance()
    for a in range(n):
        for b in range(a, n):
            D[a][b] = ring.reduce(D[a][b])
            D[b][a] = D[a][b]
    P = ring.reduce(P)
    _check_budget(D, where, symbolic)
    Jrot = [conv(b.reflected_inertia) for b in chain.bodies]
    Bfric = [conv(b.friction) for b in chain.bodies]
    g = [ring.diff(P, k) for k in range(n)]
    # dD[k][a][b] = d D_ab / d q_k (upper triangle computed once)
    dD = []
    for k in range(n):
        M = [[None] * n for _ in range(n)]
        for a in range(n):
            for b in range(a, n):
                M[a][b] = M[b][a] = ring.diff(D[a][b], k)
        dD.append(M)
    half = ring.const(sp.Rational(1, 2))
    C = [[ring.zero] * n for _ in range(n)]
    for k in range(n):
        for j in range(n):
            acc = ring.zero
            for i in range(n):
                gamma = dD[i][k][j] + dD[j][k][i] - dD[k][i][j]
                if not gamma.is_zero():
                    acc += gamma * ring.qd_(i)
            C[k][j] = half * acc
    for a in range(n):
        D[a][a] = D[a][a] + Jrot[a]
    return Manipulator(
        name=name or chain.name, chain=chain, ring=ring, params=values, symbolic=symbolic, substituted=subs or {},
        D_poly=D, C_poly=C, g_poly=g, P_poly=P, J_poly=Jrot, B_poly=Bfric, dD_poly=dD,
    )


def load_robot(source, params=None, *, symbolic=None, rotor_inertia=True):
    """Load a robot and derive its dynamics.

    Parameters
    ----------
    source : str or Path
        A built-in name (see ``lyapkit robots``), a ``.toml`` robot file or a
        ``.urdf`` file.
    params : dict, optional
        Parameter overrides, name -> exact number (``{"m1": Rational(5, 2)}``).
    symbolic : bool, optional
        Keep parameters as symbols (default: when n <= 3).
    rotor_inertia : bool
        Include the reflected rotor inertia J = Jm G^2 in D (default True).

    Returns
    -------
    Manipulator

    Examples
    --------
    >>> robot = load_robot("planar2")
    >>> robot.n, robot.symbolic
    (2, True)
    """
    chain = load_chain(source, rotor_inertia=rotor_inertia)
    robot = derive_dynamics(chain, params, symbolic=symbolic)
    robot.origin = _origin(str(source), params, symbolic, rotor_inertia)
    return robot


def _origin(src, params, symbolic, rotor_inertia):
    """Where a loaded robot came from, completely enough to load it again (a certificate's subject)."""
    if src in BUILTIN_ROBOTS and not src.endswith((".toml", ".urdf")):
        fmt, text = "builtin", builtin_path(src).read_text(encoding="utf-8")
    else:
        fmt, text = ("urdf" if src.endswith(".urdf") else "toml"), Path(src).read_text(encoding="utf-8")
    return {"format": fmt, "source": src, "text": text, "symbolic": symbolic, "rotor_inertia": bool(rotor_inertia),
            "params": {str(k): str(v) for k, v in (params or {}).items()}}


def planar2(params=None, **kw):
    """Spong's planar elbow manipulator (symbolic parameters)."""
    return load_robot("planar2", params, **kw)


def puma560(params=None, **kw):
    """The PUMA 560 with Corke's parameters (numeric by default)."""
    return load_robot("puma560", params, **kw)
