"""Kinematic instability of hybrid position/force control, decided exactly.

The Raibert-Craig hybrid law (M. H. Raibert, J. J. Craig, "Hybrid
position/force control of manipulators", ASME J. Dyn. Syst. Meas. Control
103, 1981) computes the task-space position error, keeps its position-
controlled part with a diagonal 0/1 selection S, maps it to joint space
through J^-1 and applies *joint-space* PD gains:

    tau = K_p J^-1 S (x_d - f(q)) - K_v J^-1 S J qd + J^T (I - S) F + g(q).

C. An and J. Hollerbach ("Kinematic stability issues in force control of
manipulators", ICRA 1987) showed that this law can be unstable for revolute
arms in some configurations; W. D. Fisher and M. S. Mujtaba ("Hybrid
position/force control: a correct formulation", IJRR 11(4), 1992) trace the
instability to the use of J^-1 with the selection.

Linearisation (derived here, checked in the tests). At an equilibrium (q*, 0)
with S (x_d - f(q*)) = 0 and F = 0 (free space, no force reference):

* d/dq of K_p J^-1(q) S (x_d - f(q)) is K_p (dJ^-1/dq_k) S (x_d - f(q*)) +
  K_p J^-1 S (-J e_k): the first term multiplies the zero error and
  vanishes, so the stiffness is K_p P with P = J^-1 S J;
* K_v J^-1(q) S J(q) qd is linear in qd, so only K_v P qd survives;
* C(q, qd) qd is quadratic in qd, g is cancelled exactly, D(q) qdd
  linearises to D(q*) dq'';

    D dq'' + (K_v P + B) dq' + K_p P dq = 0,
    A = [[0, I], [-D^-1 K_p P, -D^-1 (K_v P + B)]].

P is a projection (P^2 = P) but neither symmetric nor D-orthogonal, so
D^-1 K_p P need not have eigenvalues >= 0. For a rank-1 S = s s^T (m = n),
P = u v^T with u = J^-1 s, v = J^T s, v^T u = 1, and by the matrix
determinant lemma (B = 0)

    det(x^2 I + x D^-1 K_v P + D^-1 K_p P) = x^(2n-2) (x^2 + a x + b),
    a = v^T D^-1 K_v u,   b = v^T D^-1 K_p u,

unstable when b < 0 or a < 0 (<= b). The double root 0 is the unselected
direction: no stiffness and no damping in free space (a Jordan block).

With the force loop active (optional): an environment spring of stiffness
k_e along the force-controlled directions, F = F_d + k_f (F_d - F_meas) and a
force-direction damping b_f (I - S) J qd; the same argument (the force error
vanishes at the equilibrium, so the dJ^T/dq terms do too) adds
(1 + k_f) k_e J^T (I - S) J to the stiffness and b_f J^T (I - S) J to the
damping.

The contrast, the task-space inverse-dynamics hybrid law (O. Khatib, IEEE J.
Robot. Autom. 3(1), 1987, operational space; Siciliano et al., *Robotics*,
2009, section 9.6), u = D J^-1 (v_x - Jdot qd) + C qd + B qd + g + J^T F_e
with v_x = S (K_p (x_d - x) - K_v xdot), linearises to
dq'' = -J^-1 S K_p J dq - J^-1 S K_v J dq': similar (by diag(J, J)) to the
decoupled [[0, I], [-S K_p, -S K_v]], never unstable at a non-singular q.

Everything is exact: configurations with rational cos and sin (Pythagorean
angles, cos = (1 - t^2)/(1 + t^2), sin = 2t/(1 + t^2)), exact rational
matrices, the exact characteristic polynomial and rigorous root placement
(:mod:`lyapkit.control.spectrum`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from itertools import product

import flint

from ..errors import InputError, ModelError
from ..exact import to_fmpq
from ..verdict import FAILS, HOLDS, INCONCLUSIVE, CheckResult
from .spectrum import Spectrum, routh_rhp_count, spectrum

__all__ = ["KinematicStability", "pythagorean", "joint_selection_linearisation",
           "inverse_dynamics_linearisation", "rank1_factor", "unstable_eigenvalues", "kinematic_stability",
           "find_unstable_configuration"]

METHOD = "exact characteristic polynomial, certified root enclosure"

#: largest number of configurations a search visits
MAX_CONFIGURATIONS = 200_000


def pythagorean(t):
    """Exact (cos, sin) of the angle 2 atan(t), t rational.

    Examples
    --------
    >>> pythagorean("1/2")
    (3/5, 4/5)
    """
    t = to_fmpq(t, "t")
    return (1 - t * t) / (1 + t * t), 2 * t / (1 + t * t)


# -- exact inputs ------------------------------------------------------------------
def _point(robot, q_cs):
    if len(q_cs) != robot.n:
        raise InputError(f"q: expected {robot.n} joints for {robot.name}, got {len(q_cs)}")
    pts = []
    for k, (kind, v) in enumerate(zip(robot.kinds, q_cs), start=1):
        if kind == "revolute":
            try:
                c, s = (to_fmpq(x, f"q{k}") for x in v)
            except TypeError:
                raise InputError(f"q{k}: expected an exact (cos, sin) pair for a revolute joint") from None
            if c * c + s * s != 1:
                raise InputError(f"q{k}: cos^2 + sin^2 = {c * c + s * s}, not 1 (use pythagorean(t))")
            pts.append((c, s))
        else:
            pts.append(to_fmpq(v, f"q{k}"))
    return pts


def _square(K, n, what):
    """An exact n x n matrix from a scalar, n diagonal entries or n rows."""
    if hasattr(K, "tolist"):
        K = K.tolist()
    if not isinstance(K, (list, tuple)):
        k = to_fmpq(K, what)
        return flint.fmpq_mat([[k if i == j else 0 for j in range(n)] for i in range(n)])
    if all(not isinstance(r, (list, tuple)) for r in K):
        if len(K) != n:
            raise InputError(f"{what}: expected {n} diagonal entries, got {len(K)}")
        d = [to_fmpq(x, what) for x in K]
        return flint.fmpq_mat([[d[i] if i == j else 0 for j in range(n)] for i in range(n)])
    if len(K) != n or any(len(r) != n for r in K):
        raise InputError(f"{what}: expected a {n}x{n} matrix")
    return flint.fmpq_mat([[to_fmpq(x, what) for x in r] for r in K])


def _selection(S, m):
    S = _square(S, m, "S")
    for i in range(m):
        for j in range(m):
            if (i != j and S[i, j] != 0) or (i == j and S[i, i] not in (0, 1)):
                raise InputError("S: expected a diagonal selection matrix with entries 0 and 1")
    return S


def _eye(n):
    return flint.fmpq_mat([[1 if i == j else 0 for j in range(n)] for i in range(n)])


def _block(A11, A12, A21, A22):
    n = A11.nrows()
    rows = [[A11[i, j] for j in range(n)] + [A12[i, j] for j in range(n)] for i in range(n)]
    rows += [[A21[i, j] for j in range(n)] + [A22[i, j] for j in range(n)] for i in range(n)]
    return flint.fmpq_mat(rows)


def _task(robot, task):
    if task is None:
        from ..kinematics import task_space

        task = task_space(robot)
    if task.m != robot.n:
        raise InputError(f"task: the hybrid analysis needs a square Jacobian (m = n = {robot.n}), got m = {task.m}")
    return task


def _matrices(robot, task, pts):
    """Exact D(q*), J(q*), B at a configuration."""
    R, vals = robot.ring, robot.params

    def ev(rows):
        return flint.fmpq_mat([[R.evaluate(p, pts, None, None, vals) for p in row] for row in rows])

    D = ev(robot.D_poly)
    J = ev(task.J_poly)
    n = robot.n
    B = flint.fmpq_mat([[R.evaluate(robot.B_poly[i], pts, None, None, vals) if i == j else 0 for j in range(n)]
                        for i in range(n)])
    if J.det() == 0:
        raise InputError("q: the task Jacobian is singular at this configuration")
    return D, J, B


# -- linearisations ------------------------------------------------------------------
def _inertia_inverse(robot, D):
    """D^-1 at the configuration analysed; a singular D is a model whose inertia is not positive definite (a one-line
    ModelError, not flint's ZeroDivisionError)."""
    try:
        return D.inv()
    except ZeroDivisionError:
        raise ModelError(f"{robot.name}: D(q) is singular at the configuration analysed: the model's inertia is not "
                         "positive definite (a link with no mass and no inertia?); `lyapkit dynamics` shows where"
                         ) from None


def joint_selection_linearisation(robot, task, q_cs, S, K_p, K_v, *, k_e=None, k_f=0, b_f=0):
    """Exact state matrix of the Raibert-Craig law linearised at (q*, 0).

    Parameters
    ----------
    robot : Manipulator
        The robot (revolute joints given by exact cos/sin).
    task : TaskSpace or None
        Its task space with m = n (default :func:`lyapkit.kinematics.task_space`).
    q_cs : sequence
        q*: an exact (cos, sin) pair per revolute joint (:func:`pythagorean`).
    S : matrix or sequence
        Diagonal 0/1 selection (m entries or m x m): 1 = position-controlled.
    K_p, K_v : scalar, n diagonal entries or n x n
        Joint-space PD gains (applied after J^-1).
    k_e, k_f, b_f : numbers, optional
        Force loop in contact (see the module docstring): environment
        stiffness along (I - S), force-error gain and force-direction damping.

    Returns
    -------
    flint.fmpq_mat
        A (2n x 2n) of d/dt (dq, dq') = A (dq, dq').

    Examples
    --------
    >>> import lyapkit as lk
    >>> r = lk.load_robot("planar2")
    >>> A = joint_selection_linearisation(r, None, [pythagorean(0), pythagorean(1)], [1, 1], 100, 20)
    >>> A.nrows(), str(A[2, 0])
    (4, '-75')
    """
    task = _task(robot, task)
    n = robot.n
    D, J, B = _matrices(robot, task, _point(robot, q_cs))
    S = _selection(S, task.m)
    Kp, Kv = _square(K_p, n, "K_p"), _square(K_v, n, "K_v")
    Jinv, Dinv = J.inv(), _inertia_inverse(robot, D)
    P = Jinv * S * J
    stiff, damp = Kp * P, Kv * P + B
    if k_e is not None:
        Sf = _eye(task.m) - S
        JtSfJ = J.transpose() * Sf * J
        stiff = stiff + (1 + to_fmpq(k_f, "k_f")) * to_fmpq(k_e, "k_e") * JtSfJ
        damp = damp + to_fmpq(b_f, "b_f") * JtSfJ
    Z = flint.fmpq_mat(n, n)
    return _block(Z, _eye(n), -(Dinv * stiff), -(Dinv * damp))


def inverse_dynamics_linearisation(robot, task, q_cs, S, K_p, K_v):
    """Exact state matrix of the task-space inverse-dynamics hybrid law at (q*, 0).

    The law u = D J^-1 (v_x - Jdot qd) + C qd + B qd + g (free space),
    v_x = S (K_p (x_d - x) - K_v xdot), with task-space gains K_p, K_v
    (m x m). The closed loop is J qdd + Jdot qd = v_x; at the equilibrium
    v_x - Jdot qd = 0, so the dJ^-1/dq terms vanish and
    A = [[0, I], [-J^-1 S K_p J, -J^-1 S K_v J]].

    Examples
    --------
    >>> import lyapkit as lk
    >>> r = lk.load_robot("planar2")
    >>> A = inverse_dynamics_linearisation(r, None, [pythagorean(0), pythagorean(1)], [1, 0], 100, 20)
    >>> unstable_eigenvalues(A).charpoly
    'x^4 + 20*x^3 + 100*x^2'
    """
    task = _task(robot, task)
    n = robot.n
    _, J, _ = _matrices(robot, task, _point(robot, q_cs))
    S = _selection(S, task.m)
    Kp, Kv = _square(K_p, task.m, "K_p"), _square(K_v, task.m, "K_v")
    Jinv = J.inv()
    return _block(flint.fmpq_mat(n, n), _eye(n), -(Jinv * S * Kp * J), -(Jinv * S * Kv * J))


def rank1_factor(robot, task, q_cs, S, K_p, K_v) -> dict:
    """The closed form x^(2n-2) (x^2 + a x + b) for a rank-1 S (B = 0).

    Returns
    -------
    dict
        ``{"a": v^T D^-1 K_v u, "b": v^T D^-1 K_p u, "charpoly": str}`` exact
        (fmpq), u = J^-1 s, v = J^T s.

    Examples
    --------
    >>> import lyapkit as lk
    >>> r = lk.load_robot("planar2")
    >>> f = rank1_factor(r, None, [pythagorean(0), pythagorean(1)], [1, 0], 100, 20)
    >>> f["charpoly"] == unstable_eigenvalues(
    ...     joint_selection_linearisation(r, None, [pythagorean(0), pythagorean(1)], [1, 0], 100, 20)).charpoly
    True
    """
    task = _task(robot, task)
    n = robot.n
    D, J, B = _matrices(robot, task, _point(robot, q_cs))
    S = _selection(S, task.m)
    sel = [i for i in range(task.m) if S[i, i] == 1]
    if len(sel) != 1:
        raise InputError(f"S: the closed form needs exactly one position-controlled direction, got {len(sel)}")
    if any(B[i, i] != 0 for i in range(n)):
        raise InputError(f"{robot.name}: the closed form assumes no viscous friction (B = 0)")
    s = flint.fmpq_mat([[1 if i == sel[0] else 0] for i in range(task.m)])
    u, v = J.inv() * s, J.transpose() * s
    Dinv = _inertia_inverse(robot, D)
    a = (v.transpose() * Dinv * _square(K_v, n, "K_v") * u)[0, 0]
    b = (v.transpose() * Dinv * _square(K_p, n, "K_p") * u)[0, 0]
    poly = flint.fmpq_poly([0] * (2 * n - 2) + [b, a, 1])
    return {"a": a, "b": b, "vTu": (v.transpose() * u)[0, 0], "charpoly": str(poly)}


def unstable_eigenvalues(A) -> Spectrum:
    """Eigenvalues of an exact state matrix, placed rigorously (see :func:`spectrum`).

    ``.rhp_roots`` are the eigenvalues with certified Re > 0, ``.rhp_count``
    their number, ``.routh_count`` the same number from the Routh table.
    """
    return spectrum(A)


# -- the result ------------------------------------------------------------------
def _mat_str(M):
    return [[str(M[i, j]) for j in range(M.ncols())] for i in range(M.nrows())]


def _angle(v):
    return math.atan2(float(v[1].p) / float(v[1].q), float(v[0].p) / float(v[0].q)) if isinstance(v, tuple) \
        else float(v.p) / float(v.q)


@dataclass(frozen=True)
class KinematicStability:
    """Whether the Raibert-Craig hybrid law is kinematically stable at q*.

    The claim is "the linearisation at (q*, 0) has no eigenvalue with Re > 0";
    ``verdict`` is ``"fails"`` with the configuration as counterexample,
    ``"holds"`` at a configuration that has none (the double eigenvalue 0 of
    the free direction remains: marginal, not asymptotic), or
    ``"inconclusive"`` when a search found no unstable configuration.
    """

    name: str
    verdict: str
    method: str
    robot: str
    S: list
    K_p: list
    K_v: list
    configuration: dict | None
    spectrum: Spectrum | None
    contrast: Spectrum | None = None
    rank1: dict | None = None
    searched: int = 0
    unstable_count: int = 0
    notes: tuple = field(default=())

    @property
    def growth_rate(self) -> float | None:
        """Largest certified real part of an eigenvalue with Re > 0 (float), or None."""
        if self.spectrum is None or not self.spectrum.rhp_count:
            return None
        return self.spectrum.max_real_part

    @property
    def eigenvalue(self) -> dict | None:
        """The eigenvalue with the largest real part among those with Re > 0."""
        return self.spectrum.rhp_roots[0] if self.spectrum is not None and self.spectrum.rhp_count else None

    @property
    def detail(self) -> str:
        if self.configuration is None:
            return f"no configuration with an eigenvalue in Re > 0 among {self.searched} searched"
        q = ", ".join(f"{a:.6f}" for a in self.configuration["angles"])
        if self.verdict == FAILS:
            e = self.eigenvalue
            where = f"[{e['re'][0]}, {e['re'][1]}]"
            if e["im"] != ["0", "0"]:
                where += f" + i[{e['im'][0]}, {e['im'][1]}]"
            return f"at q* = ({q}) rad the linearisation has an eigenvalue in {where} (Re > 0 certified)"
        return f"at q* = ({q}) rad no eigenvalue has Re > 0 ({self.spectrum.classification})"

    def as_check(self) -> CheckResult:
        """The claim as a :class:`~lyapkit.verdict.CheckResult` (for ``verify``)."""
        cex = None
        if self.verdict == FAILS:
            cex = {"q_star": [f"{a:.6f}" for a in self.configuration["angles"]],
                   "cos": self.configuration["cos"], "sin": self.configuration["sin"],
                   "eigenvalue": self.eigenvalue["re"], "meaning": "the linearisation is unstable at q*"}
        return CheckResult(self.name, self.verdict, self.detail, self.method, cex, data=self.to_dict())

    def to_dict(self) -> dict:
        """JSON-ready record."""
        out = {"name": self.name, "verdict": self.verdict, "method": self.method, "detail": self.detail,
               "robot": self.robot, "S": self.S, "K_p": self.K_p, "K_v": self.K_v,
               "configuration": self.configuration, "growth_rate": self.growth_rate,
               "eigenvalue": self.eigenvalue, "searched": self.searched, "unstable_count": self.unstable_count,
               "spectrum": None if self.spectrum is None else self.spectrum.to_dict(),
               "contrast": None if self.contrast is None else self.contrast.to_dict(), "notes": list(self.notes)}
        if self.rank1 is not None:
            out["rank1"] = {k: str(v) for k, v in self.rank1.items()}
        return out

    def describe(self) -> str:
        """A few lines of text for a report section."""
        lines = [f"{self.name}: {self.verdict}", f"  method: {self.method}",
                 f"  law: tau = K_p J^-1 S (x_d - x) - K_v J^-1 S J qd + g(q), S = diag("
                 f"{', '.join(self.S[i][i] for i in range(len(self.S)))}), K_p = {self.K_p}, K_v = {self.K_v}",
                 f"  {self.detail}"]
        if self.searched:
            lines.append(f"  searched {self.searched} Pythagorean configurations, {self.unstable_count} unstable")
        if self.configuration is not None:
            c = self.configuration
            lines.append(f"  q*: cos = ({', '.join(c['cos'])}), sin = ({', '.join(c['sin'])})")
            lines.append(f"  characteristic polynomial: {self.spectrum.charpoly}")
        if self.rank1 is not None:
            lines.append(f"  rank-1 closed form: x^(2n-2) (x^2 + a x + b), a = v^T D^-1 K_v u = {self.rank1['a']}, "
                         f"b = v^T D^-1 K_p u = {self.rank1['b']}")
        if self.contrast is not None:
            lines.append(f"  task-space inverse-dynamics hybrid law at the same q*: {self.contrast.classification}"
                         f" ({self.contrast.rhp_count} eigenvalues with Re > 0; {self.contrast.charpoly})")
        lines += [f"  note: {t}" for t in self.notes]
        return "\n".join(lines)


_NAME = "Raibert-Craig hybrid law (J^-1 S J selection): no eigenvalue with Re > 0 at q*"


def kinematic_stability(robot, q_cs, S, K_p, K_v, *, task=None, contrast=True) -> KinematicStability:
    """Decide the claim at one configuration (exact).

    Parameters are as in :func:`joint_selection_linearisation`; ``contrast``
    also analyses the inverse-dynamics hybrid law with the same numbers as
    task-space gains.

    Examples
    --------
    >>> import lyapkit as lk
    >>> r = lk.load_robot("planar2")
    >>> kinematic_stability(r, [pythagorean(0), pythagorean(1)], [1, 0], 100, 20).verdict
    'holds'
    """
    task = _task(robot, task)
    pts = _point(robot, q_cs)
    A = joint_selection_linearisation(robot, task, pts, S, K_p, K_v)
    sp_ = spectrum(A)
    Ssel = _selection(S, task.m)
    rank1 = None
    sel = sum(1 for i in range(task.m) if Ssel[i, i] == 1)
    D, J, B = _matrices(robot, task, pts)
    if sel == 1 and all(B[i, i] == 0 for i in range(robot.n)):
        rank1 = rank1_factor(robot, task, pts, S, K_p, K_v)
        if rank1["charpoly"] != sp_.charpoly:
            raise ArithmeticError("the rank-1 closed form disagrees with the exact characteristic polynomial")
    con = None
    if contrast:
        con = spectrum(inverse_dynamics_linearisation(robot, task, pts, S, K_p, K_v))
    conf = {"angles": [_angle(v) for v in pts],
            "cos": [str(v[0]) if isinstance(v, tuple) else None for v in pts],
            "sin": [str(v[1]) if isinstance(v, tuple) else None for v in pts],
            "det_J": str(J.det())}
    n = robot.n
    return KinematicStability(name=_NAME, verdict=FAILS if sp_.rhp_count else HOLDS, method=METHOD,
                              robot=robot.name, S=_mat_str(Ssel), K_p=_mat_str(_square(K_p, n, "K_p")),
                              K_v=_mat_str(_square(K_v, n, "K_v")), configuration=conf, spectrum=sp_,
                              contrast=con, rank1=rank1, notes=sp_.notes)


def _grid(N):
    ts = {flint.fmpq(0)}
    for q in range(1, N + 1):
        for p in range(1, N + 1):
            if math.gcd(p, q) == 1:
                ts |= {flint.fmpq(p, q), flint.fmpq(-p, q)}
    return sorted(ts, key=lambda t: (int(t.q) + abs(int(t.p)), float(t.p) / float(t.q)))


def find_unstable_configuration(robot, S, K_p, K_v, *, task=None, grid=6) -> KinematicStability:
    """Search Pythagorean configurations for a certified unstable linearisation.

    Every revolute joint takes the angles 2 atan(t), t = p/q with
    0 <= |p|, q <= ``grid`` (t = 0 and both signs; |angle| up to
    2 atan(grid)); the search visits their product in a fixed order, skips
    singular J, and counts the eigenvalues with Re > 0 exactly (Routh table,
    the enclosures when it is singular). Among the unstable configurations it
    returns the best-conditioned one (largest |det J|, then the first in
    order), analysed completely by :func:`kinematic_stability`.

    Returns
    -------
    KinematicStability
        verdict ``"fails"`` with the configuration, or ``"inconclusive"``
        when none of the searched configurations is unstable.

    Raises
    ------
    InputError
        For a prismatic joint (no Pythagorean grid) or more than
        :data:`MAX_CONFIGURATIONS` configurations.
    """
    task = _task(robot, task)
    if any(k != "revolute" for k in robot.kinds):
        raise InputError(f"{robot.name}: the configuration search needs revolute joints only")
    ts = _grid(int(grid))
    total = len(ts) ** robot.n
    if total > MAX_CONFIGURATIONS:
        raise InputError(f"grid: {total} configurations for {robot.n} joints, more than {MAX_CONFIGURATIONS}")
    cs = [pythagorean(t) for t in ts]
    best, best_key, searched, unstable = None, None, 0, 0
    for combo in product(range(len(ts)), repeat=robot.n):
        pts = [cs[i] for i in combo]
        try:
            A = joint_selection_linearisation(robot, task, pts, S, K_p, K_v)
        except InputError as exc:
            if "singular" in str(exc):
                continue
            raise
        searched += 1
        p = A.charpoly()
        c = p.coeffs()
        k = next(i for i, x in enumerate(c) if x != 0)
        count = routh_rhp_count(flint.fmpq_poly(c[k:]))
        if count is None:
            count = spectrum(A).rhp_count
        if count:
            unstable += 1
            _, J, _ = _matrices(robot, task, pts)
            key = abs(J.det())
            if best_key is None or key > best_key:
                best, best_key = pts, key
    if best is None:
        n = robot.n
        return KinematicStability(name=_NAME, verdict=INCONCLUSIVE, method=METHOD, robot=robot.name,
                                  S=_mat_str(_selection(S, task.m)), K_p=_mat_str(_square(K_p, n, "K_p")),
                                  K_v=_mat_str(_square(K_v, n, "K_v")), configuration=None, spectrum=None,
                                  searched=searched, unstable_count=0)
    res = kinematic_stability(robot, best, S, K_p, K_v, task=task)
    return KinematicStability(**{**res.__dict__, "searched": searched, "unstable_count": unstable})
