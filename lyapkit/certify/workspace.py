"""The certified workspace of a parallel platform: leg limits, a non-singular J(x), bounds of M(x).

Over a box X of poses x = (x, y, z, psi, theta, phi) (default: the robot file's workspace box, the joint
limits of its PPP-RRR chain), :func:`certify_workspace` decides three claims, each *holds* with a
certified bound, *fails* with exact poses, or *inconclusive* with the reason:

1. **Legs within their limits.** For each leg, l_i(x)^2 = |p + R p_i - b_i|^2 is a polynomial of the
   model's ring; the branch and bound of the inertia bounds, run on the 1 x 1 matrix [[l_i^2]]
   (:func:`lyapkit.certify.bounds.spectrum_bounds`), proves a_i <= l_i^2 <= b_i on X, and
   lmin_i^2 <= a_i, b_i <= lmax_i^2 is compared exactly.
2. **J(x) non-singular.** J = diag(1/l) A with A_ij = 1/2 d(l_i^2)/dx_j (:mod:`lyapkit.parallel`), so
   det J = det A / prod l_i. det A is a polynomial of the ring too, computed exactly by the Laplace
   expansion along the three position columns (216 terms for the built-in stewart); its certified
   bounds [a, b] on X with a > 0 (or b < 0) prove that it keeps one sign, and then
   |det J| >= min(|a|, |b|) / prod sqrt(b_i), rounded down exactly. (The route through
   lambda_min(A^T A) >= delta, |det A| >= delta^3 is sound too but weak: at the built-in's home pose the
   singular values of A run from 1.22 to 0.236 and sigma_min^6 = 1.7e-4 against |det A| = 6.0e-3.)
3. **m_min I <= M(x) <= m_max I** on X: the spectrum bounds of D(q) = M(x) on the box, m_min > 0.

Refutations are exact: a float sampling of X (random poses and the box's vertices) proposes poses,
which are made exact (rational positions, rational (cos, sin) pairs for the angles, inside X as
checked in ball arithmetic: :mod:`lyapkit.certify.poses`), and the polynomials are evaluated there in
rationals. A leg outside its limits at such a pose, or det A of opposite signs at two such poses (X is
connected, so a singular pose lies between them), is a *fails*.

The :class:`lyapkit.certify.certificate.Certificate` (subject kind ``workspace``, bound to the model's
canonical hash, which includes the legs' geometry) stores every bound with its partition and every
counterexample pose; :func:`recheck_workspace` re-verifies the partitions leaf by leaf and re-evaluates
the poses exactly, with no search.
"""

from __future__ import annotations

import itertools
import math
import weakref
from dataclasses import dataclass, field

import flint
import numpy as np
import sympy as sp

from ..errors import InputError
from ..models.platform import POSE_NAMES
from ..verdict import FAILS, HOLDS, INCONCLUSIVE, CheckResult
from .bounds import METHOD, check_spectrum_partition, default_max_boxes, leaf_count, prove_lower, spectrum_bounds
from .certificate import Certificate, Claim
from .enclosure import InertiaEnclosure, round_outward, sqrt_up
from .poses import (batch_legs, exact_pose, inside, pose_box, pose_from_record, pose_record, pose_text,
                    sample_poses)

__all__ = ["certify_workspace", "recheck_workspace", "WorkspaceResult", "det_A_poly", "pose_box",
           "SUBJECT_KIND"]

SUBJECT_KIND = "workspace"
#: float poses the refutation search samples (besides the box's 64 vertices)
SAMPLES = 20_000
#: tolerance of the three searches (see :func:`lyapkit.certify.bounds.inertia_bounds`)
TOL = 0.02
_METHOD = "branch and bound, certified Cholesky tests (" + METHOD.split(":")[0] + ")"
_NAMES = POSE_NAMES
_Q0 = flint.fmpq(0)


# -- exact polynomials ---------------------------------------------------------------------------------

_DET = weakref.WeakKeyDictionary()


def det_A_poly(robot):
    """det A(x) as a ring polynomial, exactly (Laplace expansion along the position columns 1-3)."""
    got = _DET.get(robot)
    if got is not None:
        return got
    from ..parallel import platform_kinematics

    R = robot.ring
    A = platform_kinematics(robot).A_poly

    def det3(M):
        return (M[0][0] * (M[1][1] * M[2][2] - M[1][2] * M[2][1]) - M[0][1] * (M[1][0] * M[2][2] - M[1][2] * M[2][0])
                + M[0][2] * (M[1][0] * M[2][1] - M[1][1] * M[2][0]))

    det = R.zero
    for rows in itertools.combinations(range(6), 3):
        rest = [i for i in range(6) if i not in rows]
        lead = R.reduce(det3([[A[i][j] for j in range(3)] for i in rows]))
        tail = R.reduce(det3([[A[i][j] for j in range(3, 6)] for i in rest]))
        sign = -1 if (sum(rows) + 3 + 6) % 2 else 1  # (-1)^(sum of the 1-based rows and columns 1, 2, 3)
        det = det + R.reduce(lead * tail) * sign
    got = _DET[robot] = R.reduce(det)
    return got


# -- the problem: polynomials and enclosures on one box --------------------------------------------------

class _Problem:
    def __init__(self, robot, box):
        from ..parallel import platform_kinematics

        self.robot, self.box = robot, box
        self.pk = platform_kinematics(robot)
        self.R = robot.ring
        self.ibox = {k: box[k] for k in range(6)}
        self.limits = [(flint.fmpq(int(lo.p), int(lo.q)), flint.fmpq(int(hi.p), int(hi.q)))
                       for lo, hi in robot.chain.platform.leg_limits]
        self.l2 = self.pk.length2_poly
        self.det = det_A_poly(robot)
        self._enc = {}
        mean = self.R.zero
        for p in self.l2:
            mean = mean + p
        mean = self.R.reduce(mean * self.R.const(sp.Rational(1, 6)))  # S = the mean of the l_i^2
        self.mean3 = self.R.reduce(mean * mean * mean)

    def amgm(self, sign, c):
        """The enclosure of g = sign det A - c S^3 (S the mean of the l_i^2): g > 0 gives |det J| > c."""
        key = ("amgm", sign, str(c))
        if key not in self._enc:
            g = self.R.reduce(self.det * sign - self.mean3 * c)
            self._enc[key] = InertiaEnclosure(self.robot, [[g]], name="|det A| - c S^3", box=self.ibox)
        return self._enc[key]

    def enc(self, key):
        if key not in self._enc:
            if key == "M":
                self._enc[key] = InertiaEnclosure(self.robot, box=self.ibox)
            elif key == "det":
                self._enc[key] = InertiaEnclosure(self.robot, [[self.det]], name="det A(x)", box=self.ibox)
            else:
                i = int(key[3:]) - 1
                self._enc[key] = InertiaEnclosure(self.robot, [[self.l2[i]]], name=f"l{i + 1}(x)^2", box=self.ibox)
        return self._enc[key]

    def value(self, poly, pose):
        return self.R.evaluate(poly, pose)


def _bounds_data(b):
    return {"d_min": str(b["d_min"]), "d_max": str(b["d_max"]), "partition": b["partition"],
            "leaves": leaf_count(b["partition"])}


def _stored_bounds(prob, key, c):
    """(d_min, d_max, partition) of a stored claim after its partition re-verified, or (None, why)."""
    try:
        d_min, d_max = flint.fmpq(str(c.data["d_min"])), flint.fmpq(str(c.data["d_max"]))
        part = c.data["partition"]
        ok, why = check_spectrum_partition(prob.enc(key), d_min, d_max, part)
    except (KeyError, TypeError, ValueError, ZeroDivisionError) as exc:
        return None, f"malformed bounds ({exc.__class__.__name__}: {exc})"
    if not ok:
        return None, why
    return {"d_min": d_min, "d_max": d_max, "partition": part}, None


# -- claims: one rule each, used by the search and by the recheck --------------------------------------

def _sqrt_down(x):
    return _Q0 if x <= 0 else round_outward(x / sqrt_up(x), up=False)


def _leg_claim(prob, i, b, witness, why=None):
    lo, hi = prob.limits[i]
    name = f"leg {i + 1} within its limits"
    if b is None:
        return Claim(name, "leg_length", FAILS, _METHOD, None, {}, None, f"the stored bounds do not verify: {why}")
    data = {**_bounds_data(b), "limits": [str(lo), str(hi)]}
    a2, b2 = b["d_min"], b["d_max"]
    l_lo, l_hi = _sqrt_down(a2), round_outward(sqrt_up(b2), up=True)
    cert = f"l_{i + 1} in [{float(l_lo):.6g}, {float(l_hi):.6g}] (l^2 certified on {data['leaves']} boxes)"
    if lo * lo <= a2 and b2 <= hi * hi:
        return Claim(name, "leg_length", HOLDS, _METHOD, None, data, None,
                     f"{cert}, inside the limits [{float(lo):g}, {float(hi):g}]")
    if witness is not None:
        pose, v = witness
        data["witness"] = {"pose": pose_record(pose), "l2": str(v)}
        side = f"< {float(lo):g}" if v < lo * lo else f"> {float(hi):g}"
        return Claim(name, "leg_length", FAILS, _METHOD + "; exact evaluation", None, data, None,
                     f"at the pose {pose_text(pose)} (exact, in the box) l_{i + 1} = {math.sqrt(float(v)):.6g} {side}")
    return Claim(name, "leg_length", INCONCLUSIVE, _METHOD, None, data, None,
                 f"{cert} is not inside the limits [{float(lo):g}, {float(hi):g}], and no pose of the box was found "
                 "that leaves them")


def _leg_witness(prob, i, rec=None, X=None, L2=None):
    """An exact pose where leg i leaves its limits: checked from a record, or proposed by the sampling."""
    lo, hi = prob.limits[i]

    def out(pose):
        v = prob.value(prob.l2[i], pose)
        return (pose, v) if (v < lo * lo or v > hi * hi) else None

    if rec is not None:
        try:
            pose = pose_from_record(rec["pose"])
        except (KeyError, TypeError, ValueError, ZeroDivisionError):
            return None
        got = out(pose) if inside(pose, prob.box) else None
        return got if got is not None and str(got[1]) == str(rec.get("l2")) else None
    flo, fhi = float(lo) ** 2, float(hi) ** 2
    for k in np.argsort(np.minimum(L2[:, i] - flo, fhi - L2[:, i]))[:8]:
        if min(L2[k, i] - flo, fhi - L2[k, i]) >= 0:
            break
        pose = exact_pose(X[k], prob.box)
        got = out(pose) if pose is not None else None
        if got is not None:
            return got
    return None


def _amgm_search(prob, sign, c, budget, progress):
    """The partition proving sign det A - c S^3 > 0 on the box, or None (a centre at or below 0, or the
    budget ran out)."""
    return prove_lower(prob.amgm(sign, c), _Q0, budget, progress)


def _amgm_verified(prob, sign, rec):
    """(c, partition) of a stored AM-GM bound after its partition re-verified, or None."""
    try:
        c, part = flint.fmpq(str(rec["c"])), str(rec["partition"])
        if not c > 0 or not part.endswith("|"):
            return None
        enc = prob.amgm(sign, c)
        ok, _ = check_spectrum_partition(enc, _Q0, enc.hi_struct, part)
    except (KeyError, TypeError, ValueError, ZeroDivisionError):
        return None
    return (c, part) if ok else None


def _det_claim(prob, b, legs, witness, why=None, amgm=None, amgm_bad=False):
    name = "J(x) non-singular"
    if b is None:
        return Claim(name, "jacobian", FAILS, _METHOD, None, {}, None, f"the stored bounds do not verify: {why}")
    if amgm_bad:
        return Claim(name, "jacobian", FAILS, _METHOD, None, {}, None,
                     "the stored bound |det A| >= c S^3 does not verify on its partition")
    data = _bounds_data(b)
    a, c = b["d_min"], b["d_max"]
    rng = f"det A in [{float(a):.6g}, {float(c):.6g}] (certified on {data['leaves']} boxes)"
    if a > 0 or c < 0:
        if any(lb is None for lb in legs):
            return Claim(name, "jacobian", FAILS, _METHOD, None, data, None,
                         "its bound of |det J| uses leg bounds that do not verify")
        if any(lb["d_min"] <= 0 for lb in legs):
            return Claim(name, "jacobian", INCONCLUSIVE, _METHOD, None, data, None,
                         f"{rng}, but a leg's certified length reaches 0, where J = diag(1/l) A is not defined")
        prod = flint.fmpq(1)
        for lb in legs:
            prod *= round_outward(sqrt_up(lb["d_max"]), up=True)
        det_j = round_outward((a if a > 0 else -c) / prod, up=False)
        how = "min |det A| over the product of the certified upper leg lengths"
        if amgm is not None and amgm[0] > det_j:
            det_j = amgm[0]
            data["amgm"] = {"c": str(amgm[0]), "partition": amgm[1], "leaves": leaf_count(amgm[1])}
            how = (f"|det A| - c S^3 > 0 certified on {leaf_count(amgm[1])} boxes, S the mean of the l_i^2, and "
                   "prod l_i <= S^3 (AM-GM)")
        data["det_J_min"] = str(det_j)
        return Claim(name, "jacobian", HOLDS, _METHOD, str(det_j), data, None,
                     f"{rng}: one sign on the box, so |det J| = |det A| / prod l_i >= {float(det_j):.6g} ({how})")
    if witness is not None:
        (p1, v1), (p2, v2) = witness
        data["witness"] = [{"pose": pose_record(p1), "det_A": str(v1)}, {"pose": pose_record(p2), "det_A": str(v2)}]
        return Claim(name, "jacobian", FAILS, _METHOD + "; exact evaluation", None, data, None,
                     f"det A = {float(v1):.6g} at {pose_text(p1)} and {float(v2):.6g} at {pose_text(p2)} (exact, "
                     "both in the box): det A changes sign, so J(x) is singular at a pose of the box between them")
    return Claim(name, "jacobian", INCONCLUSIVE, _METHOD, None, data, None,
                 f"{rng} contains 0, and no two poses of the box were found where det A has opposite signs")


def _det_witness(prob, rec=None, X=None, D=None):
    def val(pose):
        return pose, prob.value(prob.det, pose)

    if rec is not None:
        try:
            got = [val(pose_from_record(r["pose"])) for r in rec]
        except (KeyError, TypeError, ValueError, ZeroDivisionError):
            return None
        if len(got) != 2 or [str(v) for _, v in got] != [str(r.get("det_A")) for r in rec]:
            return None
    else:
        if not (D.min() < 0 < D.max()):
            return None
        poses = [exact_pose(X[int(np.argmin(D))], prob.box), exact_pose(X[int(np.argmax(D))], prob.box)]
        if any(p is None for p in poses):
            return None
        got = [val(p) for p in poses]
    if not all(inside(p, prob.box) for p, _ in got) or not got[0][1] * got[1][1] < 0:
        return None
    return tuple(got)


def _inertia_claim(prob, b, why=None):
    name = "m_min I <= M(x) <= m_max I"
    if b is None:
        return Claim(name, "inertia_box", FAILS, _METHOD, None, {}, None, f"the stored bounds do not verify: {why}")
    data = _bounds_data(b)
    text = (f"m_min = {float(b['d_min']):.9g}, m_max = {float(b['d_max']):.9g} on {data['leaves']} boxes")
    if b["d_min"] > 0:
        return Claim(name, "inertia_box", HOLDS, _METHOD, None, data, None, text)
    return Claim(name, "inertia_box", INCONCLUSIVE, _METHOD, None, data, None,
                 text + ": the certified m_min is not positive within the budget of boxes")


# -- the result ----------------------------------------------------------------------------------------

@dataclass(frozen=True)
class WorkspaceResult:
    """The certified workspace of a platform on a box of poses.

    Attributes
    ----------
    robot : str
        The robot's name.
    box : tuple
        ``((lo, hi), ...)`` exact, for x, y, z, psi, theta, phi.
    certificate : Certificate
        The claims (legs, J, M) with their partitions and counterexample poses; subject kind ``workspace``.
    seen : dict
        Float extremes seen by the searches (l_i, det A, M's spectrum): a comparison, never evidence.
    boxes : int
        Boxes the searches evaluated (a count of work).
    """

    robot: str
    box: tuple
    certificate: Certificate
    seen: dict = field(default_factory=dict)
    boxes: int = 0

    @property
    def verdict(self) -> str:
        """The worst verdict of the claims."""
        return self.certificate.verdict

    @property
    def checks(self) -> tuple:
        """The claims as :class:`~lyapkit.verdict.CheckResult` records."""
        out = []
        for c in self.certificate.claims:
            w = c.data.get("witness")
            cx = None
            if isinstance(w, dict):
                cx = {"pose": [v if isinstance(v, str) else v["angle"] for v in w["pose"].values()], "l^2": w["l2"]}
            elif isinstance(w, list):
                cx = {"poses": [[v if isinstance(v, str) else v["angle"] for v in r["pose"].values()] for r in w],
                      "det A": [r["det_A"] for r in w]}
            out.append(CheckResult(c.name, c.verdict, c.detail, c.method, cx))
        return tuple(out)

    def _claim(self, kind):
        return [c for c in self.certificate.claims if c.kind == kind]

    @property
    def legs(self) -> tuple:
        """Per leg: certified (l_min, l_max) as exact rationals (sqrt of the l^2 bounds, rounded outwards)."""
        return tuple((_sqrt_down(flint.fmpq(c.data["d_min"])), round_outward(sqrt_up(flint.fmpq(c.data["d_max"])), up=True))
                     for c in self._claim("leg_length"))

    @property
    def det_J_min(self):
        """The certified lower bound of |det J| on the box (exact), or None."""
        c = self._claim("jacobian")[0]
        return flint.fmpq(c.data["det_J_min"]) if "det_J_min" in c.data else None

    @property
    def inertia(self) -> tuple:
        """(m_min, m_max), exact."""
        c = self._claim("inertia_box")[0]
        return flint.fmpq(c.data["d_min"]), flint.fmpq(c.data["d_max"])

    def to_dict(self) -> dict:
        """JSON-ready record: ``robot``, ``verdict``, ``box`` (name -> [lo, hi] exact text), ``checks`` (name,
        verdict, detail, method, counterexample), ``legs`` (certified ``l_min``, ``l_max`` exact, the extremes
        seen), ``det_J_min`` (exact or None), ``m_min``, ``m_max`` (exact), ``seen``, ``boxes`` and
        ``certificate`` (what ``lyapkit recheck`` reads)."""
        return {"robot": self.robot, "verdict": self.verdict,
                "box": {nm: [str(lo), str(hi)] for nm, (lo, hi) in zip(_NAMES, self.box)},
                "checks": [c.to_dict() for c in self.checks],
                "legs": [{"leg": i + 1, "l_min": str(lo), "l_max": str(hi),
                          "l_min_seen": self.seen.get("legs", [[None, None]] * 6)[i][0],
                          "l_max_seen": self.seen.get("legs", [[None, None]] * 6)[i][1]}
                         for i, (lo, hi) in enumerate(self.legs)],
                "det_J_min": None if self.det_J_min is None else str(self.det_J_min),
                "m_min": str(self.inertia[0]), "m_max": str(self.inertia[1]),
                "seen": self.seen, "boxes": self.boxes, "certificate": self.certificate.to_dict()}


def _subject(robot, box):
    from .. import __version__
    from .subject import robot_record

    return {"kind": SUBJECT_KIND, "robot": robot_record(robot),
            "box": {nm: [str(lo), str(hi)] for nm, (lo, hi) in zip(_NAMES, box)}, "method": METHOD,
            "lyapkit": __version__}


def certify_workspace(robot, box=None, *, tol=TOL, max_boxes=None, samples=SAMPLES, progress=None) -> WorkspaceResult:
    """Certify the legs, a non-singular J(x) and bounds of M(x) over a box of poses.

    Parameters
    ----------
    robot : Manipulator
        A parallel platform (a robot file with ``type = "stewart"``).
    box : dict, optional
        Coordinate name (x, y, z, psi, theta, phi) -> (lower, upper): ints, floats (read as the decimal
        they print as), Fractions, sympy numbers or text for :mod:`lyapkit.parse` (``"-pi/18"``). Left-out
        coordinates keep the robot file's workspace range.
    tol : float
        Tolerance of each branch and bound (:func:`lyapkit.certify.bounds.spectrum_bounds`).
    max_boxes : int, optional
        Box budget of each search (default: a fixed amount of work per polynomial).
    samples : int
        Random float poses the refutation search proposes from (not evidence).
    progress : callable, optional
        Called with the number of boxes evaluated.

    Returns
    -------
    WorkspaceResult

    Examples
    --------
    >>> import lyapkit as lk
    >>> r = certify_workspace(lk.load_robot("stewart"), {"psi": ("1.4", "1.7")}, samples=2000)
    >>> r.verdict, [c.verdict for c in r.certificate.claims][-2:]
    ('fails', ['fails', 'holds'])
    """
    box = pose_box(robot, box)
    prob = _Problem(robot, box)
    X = sample_poses(box, samples)
    s, A = batch_legs(prob.pk, X)
    L2 = np.einsum("nli,nli->nl", s, s)
    D = np.linalg.det(A)
    claims, seen, used, legs = [], {}, 0, []
    for i in range(6):
        b = spectrum_bounds(prob.enc(f"leg{i + 1}"), tol=tol, max_boxes=max_boxes, progress=progress)
        used += b["boxes"]
        legs.append(b)
        lo, hi = prob.limits[i]
        inside = lo * lo <= b["d_min"] and b["d_max"] <= hi * hi
        claims.append(_leg_claim(prob, i, b, None if inside else _leg_witness(prob, i, X=X, L2=L2)))
    seen["legs"] = [[math.sqrt(max(min(b["d_min_seen"], float(L2[:, i].min())), 0.0)),
                     math.sqrt(max(b["d_max_seen"], float(L2[:, i].max())))] for i, b in enumerate(legs)]
    b = spectrum_bounds(prob.enc("det"), tol=tol, max_boxes=max_boxes, progress=progress)
    used += b["boxes"]
    seen["det_A"] = [min(b["d_min_seen"], float(D.min())), max(b["d_max_seen"], float(D.max()))]
    seen["det_J_min"] = float(np.min(np.abs(D) / np.sqrt(np.prod(L2, axis=1))))
    one_sign = b["d_min"] > 0 or b["d_max"] < 0
    amgm = None
    if one_sign and all(lb["d_min"] > 0 for lb in legs):
        # |det J| >= c where sign det A >= c S^3: c from the sampled minimum of |det A| / S^3 (a guess; the
        # search proves it or the product bound stands)
        sign = 1 if b["d_min"] > 0 else -1
        ratio = float(np.min(sign * D / L2.mean(axis=1) ** 3))
        for k in (0.9, 0.6):
            if ratio <= 0:
                break
            c = round_outward(flint.fmpq(*float(k * ratio).as_integer_ratio()), up=False, digits=6)
            part, n = _amgm_search(prob, sign, c, int(max_boxes or default_max_boxes(prob.amgm(sign, c))) // 2,
                                   progress)
            used += n
            if part is not None:
                amgm = (c, part)
                break
    claims.append(_det_claim(prob, b, legs, None if one_sign else _det_witness(prob, X=X, D=D), amgm=amgm))
    b = spectrum_bounds(prob.enc("M"), tol=tol, max_boxes=max_boxes, progress=progress)
    used += b["boxes"]
    seen["M"] = [b["d_min_seen"], b["d_max_seen"]]
    claims.append(_inertia_claim(prob, b))
    cert = Certificate(tuple(claims), _subject(robot, box))
    return WorkspaceResult(robot.name, box, cert, seen, used)


def recheck_workspace(cert: Certificate) -> Certificate:
    """Re-decide a workspace certificate from its subject: every partition re-verified leaf by leaf, every
    counterexample pose re-evaluated exactly, every claim rebuilt by the rule that made it (no search).

    A claim that is missing, extra, given twice or differs from the rebuilt one becomes *fails*.
    """
    from ..parse import parse_number
    from .subject import rebuild_robot

    subject = dict(cert.subject)
    try:
        extra = set(subject) - {"kind", "robot", "box", "method", "lyapkit"}
        if extra:
            raise InputError(f"certificate: subject: unknown field(s) {', '.join(sorted(extra))}")
        if subject.get("method") != METHOD:
            raise InputError("certificate: subject.method: not the branch and bound of this lyapkit")
        robot = rebuild_robot(subject.get("robot"))
        stored_box = subject.get("box")
        if not isinstance(stored_box, dict) or set(stored_box) != set(_NAMES):
            raise InputError("certificate: subject.box: expected ranges of x, y, z, psi, theta, phi")
        box = pose_box(robot, {nm: tuple(parse_number(str(v), what=f"certificate: subject.box.{nm}")
                                                   for v in stored_box[nm]) for nm in _NAMES})
    except (InputError, TypeError, ValueError) as exc:
        return Certificate((Claim("certificate subject", "subject", FAILS, "recheck", None, {}, None,
                                  f"recheck: {exc}"),), subject)
    prob = _Problem(robot, box)
    stored, dup = {}, []
    for c in cert.claims:
        (dup.append(c.name) if c.name in stored else None)
        stored[c.name] = c
    fresh, legs = [], []
    for i in range(6):
        c = stored.get(f"leg {i + 1} within its limits")
        b, why = _stored_bounds(prob, f"leg{i + 1}", c) if c is not None else (None, "missing from the certificate")
        legs.append(b)
        w = c.data.get("witness") if c is not None else None
        fresh.append(_leg_claim(prob, i, b, None if w is None else _leg_witness(prob, i, rec=w), why))
    c = stored.get("J(x) non-singular")
    b, why = _stored_bounds(prob, "det", c) if c is not None else (None, "missing from the certificate")
    w = c.data.get("witness") if c is not None else None
    amgm, bad = None, False
    if c is not None and c.data.get("amgm") is not None and b is not None:
        amgm = _amgm_verified(prob, 1 if b["d_min"] > 0 else -1, c.data["amgm"])
        bad = amgm is None
    fresh.append(_det_claim(prob, b, legs, None if w is None else _det_witness(prob, rec=w), why, amgm, bad))
    c = stored.get("m_min I <= M(x) <= m_max I")
    b, why = _stored_bounds(prob, "M", c) if c is not None else (None, "missing from the certificate")
    fresh.append(_inertia_claim(prob, b, why))
    out = []
    for f in fresh:
        s = stored.get(f.name)
        if s is None:
            why = "missing from the certificate"
        elif (s.kind, s.verdict, s.margin, s.data, s.detail, s.method) != (f.kind, f.verdict, f.margin, f.data,
                                                                              f.detail, f.method):
            diff = [k for k in ("kind", "verdict", "margin", "data", "detail", "method") if getattr(s, k) != getattr(f, k)]
            why = f"the stored {', '.join(diff)} differ(s) from the re-verified claim ({f.verdict}: {f.detail})"
        else:
            why = None
        out.append(Claim(f.name, f.kind, f.verdict if why is None else FAILS, "recheck: " + f.method, f.margin,
                         dict(f.data), None, f"recheck: {f.detail if why is None else why}"))
    names = {f.name for f in fresh}
    out += [Claim(c.name, c.kind, FAILS, "recheck", None, {}, None, "recheck: not a claim of a workspace certificate")
            for c in cert.claims if c.name not in names]
    out += [Claim(n, "subject", FAILS, "recheck", None, {}, None, "recheck: claim given twice") for n in dup]
    return Certificate(tuple(out), subject)

