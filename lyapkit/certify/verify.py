"""Verification of a closed loop with numeric gains, and the recheck of its certificate.

:func:`verify` runs the machine-checked analysis of :func:`lyapkit.lyapunov.analyze`
and turns its conditions into claims with exact data:

* li-slotine: with certified d_min I <= D(q) <= d_max I on the configuration
  box (all q for revolute joints, the limits of prismatic ones),
  z^T P1 z <= V <= z^T P2 z (z = (e, edot)), P_k = [[d Lambda^2 / 2 + Lambda K_d,
  d Lambda / 2], [d Lambda / 2, d I / 2]] with d = d_min, d_max; -Vdot = z^T Q z.
  Claims: Q > 0 (margin), P1 > 0 (alpha1), alpha2 I - P2 >= 0, and the
  rate alpha with Q - alpha P2 >= 0, so |z(t)| <= sqrt(alpha2/alpha1) exp(-alpha t/2) |z(0)|;
* computed-torque: P_L > 0, Q_L = I, rate alpha with Q_L - alpha P_L >= 0;
* pd-gravity: K_p > 0, B + K_d > 0 and the invariant set (LaSalle; no rate);
* pd: K_p - k_g I > 0 (k_g a certified bound of the gravity gradient) for a
  unique equilibrium; q_d itself is not an equilibrium when gravity acts, and
  the invariant-set claim fails with the equilibrium as the counterexample.

Every claim of the result, the machine-checked derivation and the theorem
included, is in the :class:`Certificate`, whose subject names the loop
completely (:mod:`lyapkit.certify.subject`). :func:`recheck_loop` rebuilds
the loop from that subject, recomputes every matrix and re-decides every
claim with the stored margins and the stored box partition of the D(q)
bounds: no solver and no search. The stored verdict must equal the
recomputed one.
"""

from __future__ import annotations

import hashlib
import math
import sys
from collections.abc import Mapping
from dataclasses import dataclass
from fractions import Fraction

import flint
import sympy as sp

from ..errors import InputError
from ..verdict import FAILS, HOLDS, INCONCLUSIVE, worst
from .certificate import Certificate, Claim, decide, rational_matrix, short_detail as _short, strings
from ..diskcache import cache_dir, read_entry, write_entry
from .sdp import max_margin, max_rate

__all__ = ["verify", "VerifyResult", "CertifyTools", "recheck_loop", "cached_inertia_bounds", "cache_dir"]


def _bounds_key(robot, max_boxes, tol):
    from .. import __version__
    from .bounds import METHOD
    from .subject import canonical_model

    text = "\n".join([canonical_model(robot), METHOD, repr(max_boxes), repr(tol), __version__])
    return hashlib.sha256(text.encode()).hexdigest()[:32]


def _warn(msg):
    print(f"lyapkit: warning: {msg}", file=sys.stderr)


def cached_inertia_bounds(robot, *, max_boxes=None, tol=0.02):
    """Certified D(q) bounds with their partition, from the disk cache or a new search.

    The cache is keyed by a hash of the canonical model (polynomials, parameter
    values, joint kinds and limits, rotor inertia), the method, its settings and
    the lyapkit version. A cached entry is never trusted: its partition is
    re-verified box by box (:func:`check_inertia_partition`) before use; an
    entry that does not verify is refused with a warning and recomputed.
    """
    from ..progress import progress
    from .bounds import default_max_boxes, enclosure, inertia_bounds, reverify_bounds

    budget = default_max_boxes(enclosure(robot)) if max_boxes is None else int(max_boxes)
    path = cache_dir() / f"inertia-{_bounds_key(robot, budget, tol)}.json"
    data = read_entry(path)  # None unless a JSON object in a regular file of bounded size
    if data is not None:
        ok, detail, record = reverify_bounds(robot, data, label="re-verifying the cached D(q) bounds")
        if ok:  # only what was re-verified is taken from the entry; the rest is recomputed
            return {**record, "max_boxes": budget, "cached": True}
        _warn(f"cached D(q) bounds {path} refused: {detail}; recomputing")
    with progress(budget, f"certifying D(q) bounds of {robot.name}") as advance:
        b = inertia_bounds(robot, tol=tol, max_boxes=budget, progress=advance)
    write_entry(path, {k: (str(v) if isinstance(v, flint.fmpq) else v) for k, v in b.items()})
    return {**b, "cached": False}


def cached_workspace(robot):
    """The workspace certificate of a platform on its workspace box (:func:`lyapkit.certify.workspace.
    certify_workspace`): from the disk cache, re-verified box by box and pose by pose with no search
    (:func:`~lyapkit.certify.workspace.recheck_workspace`), or certified afresh and cached.

    The key is a hash of the canonical model (its legs and box included), the method and the lyapkit
    version. A cached entry whose re-verification does not reproduce every claim is refused with a warning.
    """
    from .. import __version__
    from .bounds import METHOD
    from .subject import canonical_model
    from .workspace import certify_workspace, recheck_workspace

    key = hashlib.sha256("\n".join([canonical_model(robot), "workspace", METHOD, __version__]).encode()).hexdigest()
    if key in _WORKSPACES:  # decided in this process already (memory, not a file anyone can edit)
        return _WORKSPACES[key]
    path = cache_dir() / f"workspace-{key[:32]}.json"
    data = read_entry(path)
    try:
        stored = None if data is None else Certificate.from_dict(data)
    except (ValueError, KeyError, TypeError, AttributeError, RecursionError):
        stored = None
    cert = None
    if stored is not None:
        again = recheck_workspace(stored)
        if len(again.claims) == len(stored.claims) and all(
                a.name == b.name and a.verdict == b.verdict for a, b in zip(again.claims, stored.claims)):
            cert = again
        else:
            _warn(f"cached workspace certificate {path} refused: its re-verification differs; recomputing")
    if cert is None:
        cert = certify_workspace(robot).certificate
        write_entry(path, cert.to_dict())
    _WORKSPACES[key] = cert
    return cert


_WORKSPACES = {}


def _workspace_claims(t):
    """A platform's loop: its legs within their limits and J(x) non-singular on the workspace box (the law's
    generalized force F = J^T f is then produced by leg forces f within the legs' travel), re-decided from
    the platform's workspace certificate."""
    cert = cached_workspace(t.robot)
    legs = [c for c in cert.claims if c.kind == "leg_length"]
    jac = [c for c in cert.claims if c.kind == "jacobian"]
    for name, group in (("the legs within their limits on the workspace box", legs),
                        ("J(x) non-singular on the workspace box (F = J^T f: the legs produce the law's force)",
                         jac)):
        if not group:
            t.add(t.make.analysis(name, INCONCLUSIVE, "not in the workspace certificate", "lyapkit workspace"))
            continue
        verdict = worst(c.verdict for c in group)
        bad = [c for c in group if c.verdict != HOLDS]
        detail = ("; ".join(c.detail.removeprefix("recheck: ") for c in bad[:2]) if bad else
                  "; ".join(c.detail.removeprefix("recheck: ") for c in group[:1]) +
                  (f" (and {len(group) - 1} more legs)" if len(group) > 1 else ""))
        t.add(t.make.analysis(name, verdict, detail, "certified workspace (lyapkit workspace)"))
        if verdict == FAILS:
            w = bad[0].data.get("witness")
            t.counterexample({"workspace": bad[0].name, "witness": w})


def _num(M, robot):
    """An exact matrix with the robot's parameter values, as rows of fmpq."""
    from ..exact import to_fmpq

    M = sp.Matrix(M).subs(robot.params)
    if M.free_symbols:
        raise InputError(f"verify: the matrix still has symbols {sorted(map(str, M.free_symbols))}")
    return [[to_fmpq(x) for x in row] for row in M.tolist()]


def _asymmetric(name, kind, M):
    """A failing claim when M is not symmetric (the quadratic form's matrix must be), else None."""
    n = len(M)
    bad = next(((i, j) for i in range(n) for j in range(i) if M[i][j] != M[j][i]), None)
    if bad is None:
        return None
    i, j = bad
    return Claim(name, kind, FAILS, "exact identity", None, {}, None,
                 f"the matrix is not symmetric: entry ({i + 1},{j + 1}) is {M[i][j]}, entry ({j + 1},{i + 1}) "
                 f"is {M[j][i]}")


class _Solve:
    """Fresh claims: margins and rates guessed by a solver, then verified exactly."""

    def __init__(self, solver):
        self.solver = solver

    def margin(self, name, M):
        return _asymmetric(name, "margin", M) or max_margin(M, solver=self.solver, name=name)

    def rate(self, name, Q, P):
        return max_rate(Q, P, solver=self.solver, name=name)

    def exact(self, name, kind, mats, value=None, extra=None):
        verdict, detail, ev = decide(kind, mats, value)
        data = {k: strings(M) for k, M in mats.items()}
        vname = {"upper_bound": "alpha"}.get(kind)
        if vname:
            data[vname] = str(value)
        return Claim(name, kind, verdict, "exact LDL^T", None if value is None else str(value),
                     {**data, **ev, **(extra or {})}, None, detail)

    def inertia(self, name, robot, max_boxes):
        from ..properties import axis_configurations, check_positive_definite
        from .bounds import proof_text

        if check_positive_definite(robot, samples=0, extra=axis_configurations(robot)).verdict == FAILS:
            max_boxes = 1  # D(q) is not positive definite at an exact configuration: no search can prove d_min > 0
        b = cached_inertia_bounds(robot, max_boxes=max_boxes)
        verdict, why, cx = _inertia_verdict(robot, b)
        detail = (f"d_min = {float(b['d_min']):.9g} (seen {b['d_min_seen']:.6g}), d_max = {float(b['d_max']):.9g} "
                  f"(seen {b['d_max_seen']:.6g}) on {b['domain']}, {proof_text(b['partition'])}")
        if verdict != HOLDS:
            detail = why if verdict == FAILS else f"{detail}: {why}"
            if verdict == INCONCLUSIVE and str(b["partition"]).endswith("|"):
                detail += " (so d_max is the structural bound, not searched)"
        data = {k: b[k] for k in ("partition", "leaves", "max_boxes", "method", "domain", "dims")}
        data.update(d_min=str(b["d_min"]), d_max=str(b["d_max"]))
        if cx is not None:
            data["counterexample"] = cx
        claim = Claim(name, "inertia_bounds", verdict, "branch and bound, certified Cholesky tests", None, data, None,
                      detail)
        return claim, b

    def analysis(self, name, verdict, detail, method):
        return Claim(name, "analysis", verdict, method, None, {}, None, detail)

    def computed(self, name, kind, compute):
        """A claim decided by a deterministic computation: ``compute()`` -> (verdict, method, detail, data)."""
        verdict, method, detail, data = compute()
        return Claim(name, kind, verdict, method, None, data, None, detail)


class _Stored(_Solve):
    """Claims re-decided from a stored certificate: its margins and partition, recomputed matrices."""

    def __init__(self, cert):
        self.stored = {}
        self.duplicates = []
        for c in cert.claims:
            if c.name in self.stored:
                self.duplicates.append(c.name)
            self.stored[c.name] = c

    def _get(self, name):
        return self.stored.get(name)

    def _compare(self, c, kind, mats):
        """A Claim of kind re-decided on the recomputed matrices with the stored value, or why not."""
        if c is None:
            return None, "missing from the certificate"
        if c.kind != kind:
            return None, f"stored kind {c.kind!r}, expected {kind!r}"
        for k, M in mats.items():
            if c.data.get(k) != strings(M):
                return None, f"the stored {k} differs from the one recomputed from the subject"
        return c, None

    def _mismatch(self, name, kind, why):
        return Claim(name, kind, FAILS, "recheck", None, {}, None, f"recheck: {why}")

    def margin(self, name, M):
        bad = _asymmetric(name, "margin", M)
        if bad is not None:
            c = self._get(name)
            return bad if c is not None and c.verdict == FAILS else self._mismatch(name, "margin", bad.detail)
        return self._valued(name, "margin", {"matrix": rational_matrix(M)}, "eps")

    def rate(self, name, Q, P):
        return self._valued(name, "rate", {"Q": rational_matrix(Q, "Q"), "P": rational_matrix(P, "P")}, "alpha")

    def _valued(self, name, kind, mats, vname):
        c, why = self._compare(self._get(name), kind, mats)
        if c is None:
            return self._mismatch(name, kind, why)
        try:
            value = None if c.margin is None else flint.fmpq(str(c.margin))
        except (ValueError, ZeroDivisionError):
            return self._mismatch(name, kind, f"stored margin {c.margin!r} is not a rational number")
        if c.data.get(vname) is not None and str(c.data.get(vname)) != str(c.margin):
            return self._mismatch(name, kind, f"stored {vname} {c.data.get(vname)} differs from its margin")
        verdict, detail, ev = decide(kind, mats, value)
        return Claim(name, kind, verdict, "recheck: exact LDL^T", c.margin,
                     {**{k: strings(M) for k, M in mats.items()}, **ev}, None, f"recheck: {detail}")

    def exact(self, name, kind, mats, value=None, extra=None):
        fresh = super().exact(name, kind, mats, value, extra)
        c, why = self._compare(self._get(name), kind, mats)
        if c is None:
            return self._mismatch(name, kind, why)
        if c.margin != fresh.margin or any(c.data.get(k) != v for k, v in (extra or {}).items()):
            return self._mismatch(name, kind, "the stored value differs from the one recomputed from the subject")
        return fresh

    def computed(self, name, kind, compute):
        """Re-run the deterministic computation (budgets count boxes) and compare every stored datum."""
        fresh = super().computed(name, kind, compute)
        c = self._get(name)
        if c is None or c.kind != kind:
            return self._mismatch(name, kind, "missing from the certificate" if c is None else
                                  f"stored kind {c.kind!r}, expected {kind!r}")
        wrong = sorted(k for k in set(c.data) | set(fresh.data) if c.data.get(k) != fresh.data.get(k))
        if wrong:
            return Claim(name, kind, FAILS, "recheck", None, dict(fresh.data), None,
                         f"recheck: the stored {', '.join(wrong)} differ(s) from the recomputed "
                         + "; ".join(f"{k} = {fresh.data.get(k)!r}" for k in wrong[:3]))
        if c.detail != fresh.detail or c.method != fresh.method:
            return Claim(name, kind, FAILS, "recheck", None, dict(fresh.data), None,
                         "recheck: the stored detail or method differs from the recomputed: " + fresh.detail)
        return fresh

    def inertia(self, name, robot, max_boxes):
        from .bounds import reverify_bounds

        c = self._get(name)
        if c is None or c.kind != "inertia_bounds":
            return self._mismatch(name, "inertia_bounds", "missing from the certificate"), None
        ok, detail, b = reverify_bounds(robot, c.data)
        if not ok:
            return self._mismatch(name, "inertia_bounds", detail), None
        wrong = [k for k in ("domain", "method", "leaves", "dims") if c.data.get(k) != b[k]]
        if wrong:
            return self._mismatch(name, "inertia_bounds", f"stored {', '.join(wrong)} differ from the recomputed "
                                  f"{', '.join(f'{k} = {b[k]!r}' for k in wrong)}"), None
        verdict, why, _ = _inertia_verdict(robot, b)
        claim = Claim(name, "inertia_bounds", verdict, "recheck: every box re-verified", None, dict(c.data), None,
                      f"recheck: {detail}: d_min = {float(b['d_min']):.9g}, d_max = {float(b['d_max']):.9g}"
                      + (f"; {why}" if why else ""))
        return claim, {**b, "cached": None}


def _inertia_verdict(robot, b):
    """(verdict, why, counterexample) of the claim d_min I <= D(q) <= d_max I from certified bounds ``b``: holds
    when d_min > 0; else fails when exact LDL^T finds a rational configuration where D(q) is not positive
    definite (a massless distal link, say: then no bound can hold, and the Lyapunov argument has no D > 0), else
    inconclusive."""
    if b["d_min"] > 0:
        return HOLDS, "", None
    from ..properties import axis_configurations, check_positive_definite

    pd = check_positive_definite(robot, extra=axis_configurations(robot))  # q2 = 0 of a planar2 without m1, I1, I2
    if pd.verdict == FAILS:
        cx = pd.counterexample
        return FAILS, f"D(q) is not positive definite: {pd.detail}", {
            "q": cx["q"], "z": cx["z"], "meaning": "z^T D(q) z <= 0 there: D(q) > 0 fails (exact LDL^T)"}
    return INCONCLUSIVE, "the certified d_min is not positive within the budget of boxes", None


def _upper_eig(P):
    """An exact alpha2 >= lambda_max(P) (the largest absolute row sum, symmetric P)."""
    return max(sum((abs(x) for x in row), flint.fmpq(0)) for row in P)


class CertifyTools:
    """What a controller's ``certificate_claims`` hook gets (see :mod:`lyapkit.control.controllers`).

    ``make`` makes claims (fresh, with a solver's guess, or re-decided from a
    stored certificate); the rest are exact helpers and the record of what
    the claims conclude (rate, counterexample, domain).
    """

    def __init__(self, loop, analysis, make, max_boxes=None):
        self.loop, self.analysis, self.make, self.robot, self.n = loop, analysis, make, loop.robot, loop.robot.n
        self.max_boxes = max_boxes
        self.claims = []
        self.decided = set()
        self.out = {"rate": None, "alpha1": None, "alpha2": None, "bounds": None, "counterexample": None,
                    "domain": None, "k_g": None}

    def add(self, claim):
        """Append a claim; returns it."""
        self.claims.append(claim)
        return claim

    def num(self, M):
        """An exact matrix at the robot's parameter values, as rows of fmpq."""
        return _num(M, self.robot)

    def rational(self, rows):
        """Rows of exact numbers as a symmetric rational matrix (raises if not symmetric)."""
        return rational_matrix(rows)

    def identity(self, m):
        return rational_matrix(sp.eye(m))

    upper_eig = staticmethod(_upper_eig)

    def inertia_bounds(self):
        """The claim d_min I <= D(q) <= d_max I on the configuration box (added), and the bounds (or None)."""
        from .bounds import enclosure

        domain = enclosure(self.robot).domain()  # all q where D depends on no prismatic joint
        if self.out["domain"] in (None, "all q"):  # a box another claim holds on (pd's k_g) stays the domain
            self.out["domain"] = domain
        claim, b = self.make.inertia(f"d_min I <= D(q) <= d_max I for {domain}", self.robot, self.max_boxes)
        self.add(claim)
        self.out["bounds"] = b
        if claim.verdict == FAILS:
            self.counterexample(claim.data.get("counterexample"))
        return claim, b

    def gravity_gradient(self):
        """k_g with ||dg/dq|| <= k_g, exact, and the domain it holds on."""
        from .norms import gravity_gradient_proof

        kg, where, how = gravity_gradient_proof(self.robot)
        self.out["domain"] = None if where == "all q" else where
        self.out["k_g"] = kg
        self.out["k_g_method"] = how
        return kg, where

    def equilibrium_counterexample(self):
        from ..lyapunov.analysis import equilibrium_counterexample

        return equilibrium_counterexample(self.loop)

    def critical_points(self, W_poly):
        """The certified critical points of W(q) (:func:`lyapkit.certify.equilibria.critical_points`)."""
        from .equilibria import critical_points

        return critical_points(self.robot, W_poly)

    def contact_transient(self, direction, m, c0, k, *, label=""):
        """Claims on the contact loop along a wall normal (task axis ``direction``), for every k_e of the box.

        m, c0, k: the loop's inertia, damping (without the wall's) and stiffness toward x_d along the normal
        (exact numbers). Adds the exact contact modes (w_n, zeta ranges; Routh-Hurwitz), the steady force range
        and, with the loop's ``approach_speed`` option, the certified worst-case peak contact force
        (:mod:`lyapkit.certify.contact`). Returns the claims added.
        """
        from .contact import contact_modes, peak_contact_force, steady_contact

        loop = self.loop
        env = loop.environment
        i = direction
        vals = loop.task_values()
        ends = [vals["K_e"][i, i].xreplace(v) for v in (env.vertices() if env.intervals else [{}])]
        b_e = {vals["B_e"][i, i].xreplace(v) for v in (env.vertices() if env.intervals else [{}])}
        if len(b_e) != 1 or any(e.free_symbols for e in ends) or next(iter(b_e)).free_symbols:
            return [self.add(self.make.analysis(f"contact modes along the wall normal{label}", INCONCLUSIVE,
                                                "the wall damping varies over the box or is symbolic", "not derived"))]
        b_e = next(iter(b_e))
        lo, hi = min(ends), max(ends)
        coord = loop.task.coords[i]
        out = []
        if not m > 0:  # e.g. a singular M_d: no second-order contact loop (its own condition fails); not bad input
            return [self.add(self.make.analysis(f"contact modes along the wall normal ({coord}){label}", INCONCLUSIVE,
                                                f"not derived: the inertia along the normal is {m}, not > 0",
                                                "not derived"))]
        modes = contact_modes(m, c0 + b_e, k, lo, hi)
        at = f"k_e in [{lo}, {hi}]" if lo != hi else f"k_e = {lo}"
        name = f"contact modes along the wall normal ({coord}){label}, {at}"
        if modes.stable:
            w, z = modes.w_n_range, modes.zeta_range
            detail = (f"{modes.reason}; w_n in [{w[0]}, {w[1]}] ≈ [{float(w[0]):.6g}, {float(w[1]):.6g}] rad/s, "
                      f"zeta in [{z[0]}, {z[1]}] ≈ [{float(z[0]):.4g}, {float(z[1]):.4g}] (exact; monotone in k_e: "
                      "w_n increases, zeta decreases)")
            out.append(self.add(self.make.analysis(name, HOLDS, detail, "exact (Routh-Hurwitz, closed form)")))
        else:
            out.append(self.add(self.make.analysis(name, FAILS, modes.reason, "Routh-Hurwitz (exact)")))
            self.counterexample({"environment": {"k_e": str(modes.counterexample)}, "meaning": modes.reason})
            return out
        if loop.target is None:
            return out
        nv = sp.Matrix(env.normal)
        norm = sp.sqrt(sum(v**2 for v in nv))
        delta = (env.offset - (nv.T * sp.Matrix(loop.target))[0]) / norm  # depth of x_d inside the wall
        if not delta.is_Rational:
            return out
        st = steady_contact(k, delta, lo, hi)
        F = st.F_ss_range
        out.append(self.add(self.make.analysis(
            f"steady contact force along the normal{label}, {at}", HOLDS,
            (f"F_ss in [{F[0]}, {F[1]}] ≈ [{float(F[0]):.6g}, {float(F[1]):.6g}] N (x_d {float(delta):.6g} m inside "
             "the wall; exact, monotone in k_e)") if st.contact else
            f"no steady contact: x_d is {float(-delta):.6g} m outside the wall (F_ss <= 0)", "exact")))
        v0 = loop.options.get("approach_speed")
        if v0 is not None and (c0 < 0 or k < 0):  # outside the model's hypotheses: say so, not "bad input"
            out.append(self.add(self.make.analysis(
                f"peak contact force at approach speed {v0} m/s{label}, {at}", INCONCLUSIVE,
                f"not derived: the peak-force bound needs a passive free motion (damping without the wall's c0 = {c0} "
                f">= 0) and a stiffness toward x_d k = {k} >= 0 along the normal", "not derived")))
        elif v0 is not None:
            pk = peak_contact_force(m, c0 + b_e, k, delta, v0, lo, hi, b_e=b_e)
            gap = "" if pk.complete else " (the search's budget ended before the gap closed: the bound is sound, loose)"
            out.append(self.add(self.make.analysis(
                f"peak contact force at approach speed {v0} m/s{label}, {at}", HOLDS,
                f"F(t) <= {float(pk.bound):.9g} N for every k_e of the box, all t >= 0 and every contact phase; "
                f"{float(pk.lower):.9g} N is reached (k_e = {float(pk.k_e_at):.6g}, t = {float(pk.t_at):.6g} s){gap}; "
                f"energy bound {float(pk.energy_bound):.6g} N; rests on: " + "; ".join(pk.assumptions),
                pk.method)))
        return out

    def decides(self, condition_name):
        """The certificate decides this analysis condition itself: leave it out of the claims."""
        self.decided.add(condition_name)

    def counterexample(self, cx):
        """Record a counterexample (the first one recorded is kept)."""
        if cx is not None and self.out["counterexample"] is None:
            self.out["counterexample"] = cx

    def set_rate(self, rate, alpha1, alpha2):
        """The certified rate: Vdot <= -rate V, alpha1 |z|^2 <= V <= alpha2 |z|^2."""
        self.out.update(rate=flint.fmpq(str(rate)), alpha1=flint.fmpq(str(alpha1)), alpha2=flint.fmpq(str(alpha2)))


def _box_hypothesis(domain):
    """What a conclusion from bounds on a joint-limit box rests on (None for all q)."""
    if not domain or domain == "all q":
        return None
    return (f"q(t) stays in {domain.removeprefix('q in ')}, where the bounds it uses are certified: the "
            "conclusion holds only while it does")


def _assemble(loop, a, make, max_boxes=None):
    """Every claim about the loop, made by ``make`` (fresh: _Solve; recheck: _Stored)."""
    from ..lyapunov.analysis import D_POSITIVE

    t = CertifyTools(loop, a, make, max_boxes)
    given = [s for s in a.steps if s.kind != "given"]
    bad = [s for s in a.steps[1:] if s.verdict != HOLDS and s.kind != "given"]
    t.add(make.analysis("derivation (closed loop and Vdot, every step)", worst(s.verdict for s in given),
                        bad[0].detail if bad else f"all {len(given)} steps hold", "machine-checked steps"))
    if bad:
        t.counterexample(bad[0].counterexample)
    hook = loop.controller.certificate_claims
    if hook is not None:
        hook(t)
    if loop.robot.chain.platform is not None:
        _workspace_claims(t)
    if D_POSITIVE in a.assumptions and not any(c.kind == "inertia_bounds" for c in t.claims):
        # every Lyapunov argument here rests on D(q) > 0 (V's kinetic energy, the plant an ODE; a platform's M(x)
        # on its workspace box): verify proves it (d_min > 0) or refutes it at a configuration, never leaves it
        # to an assumption
        t.inertia_bounds()
    if loop.options.get("rate") is not None:
        from .sampled_claims import sampled_claims

        sampled_claims(t)
    for c in a.conditions:
        if c.name in t.decided:
            continue
        t.add(make.analysis(c.name, c.verdict, c.detail, c.method))
        if c.verdict == FAILS and c.counterexample:
            t.counterexample(c.counterexample)
    theorem, out = a.theorem, t.out
    if theorem.invariant_verdict is not None:
        t.add(make.analysis(theorem.invariant_name or "invariant set in {Vdot = 0} is {e = 0, qdot = 0}",
                            theorem.invariant_verdict,
                            theorem.invariant_set or "", "exact identity on the closed loop"))
        if theorem.invariant_verdict == FAILS:
            t.counterexample(theorem.invariant_counterexample)
    statement = theorem.statement
    if out["domain"] is None and loop.robot.chain.platform is not None:
        from .bounds import box_text  # a platform's coordinates and model hold in its workspace box only

        out["domain"] = box_text(loop.robot)
    if _box_hypothesis(out["domain"]):
        statement += f"; on the hypothesis that {_box_hypothesis(out['domain'])}"
    t.add(make.analysis(f"theorem: {theorem.name}", theorem.verdict, statement, "theorem selection"))
    names = [c.name for c in t.claims]
    if len(set(names)) != len(names):  # names identify claims in a recheck
        raise AssertionError(f"duplicate claim names in {names}")
    return t.claims, out


def verify(loop, candidate=None, *, max_boxes=None, solver="numpy") -> "VerifyResult":
    """Verify a closed loop with numeric gains; returns the JSON-ready result (see README).

    ``solver`` gives the float guess of every margin and rate: ``"numpy"`` (the
    generalized eigenvalue, the exact optimum of these one-parameter problems,
    default) or a cvxpy SDP solver (``"CLARABEL"``, ``"SCS"``). Either way the
    guess is rounded down and verified in exact arithmetic; only that decides.
    ``max_boxes`` is the budget of the D(q) branch and bound (default: a fixed
    amount of work for the robot).
    """
    from ..lyapunov.analysis import analyze
    from .subject import loop_subject

    loop.require_numeric("verify", " (symbolic gains: use derive)")
    from ..progress import progress

    with progress(None, f"checking the derivation on {loop.robot.name}"):
        a = analyze(loop, candidate)
    claims, out = _assemble(loop, a, _Solve(solver), max_boxes)
    cert = Certificate(tuple(claims), subject=loop_subject(loop, a.candidate.name))
    return _result(loop, a, cert, out)


def _result(loop, a, cert, out):
    robot, ctrl = loop.robot, loop.controller
    verdict = cert.verdict
    rate = out["rate"] if verdict == HOLDS else None  # a refuted or inconclusive loop has no guaranteed rate
    envelope = math.sqrt(float(out["alpha2"] / out["alpha1"])) if rate is not None else None
    hypotheses = list(a.hypotheses) + [h for h in out.get("hypotheses", ()) if h not in a.hypotheses]
    if _box_hypothesis(out["domain"]):
        hypotheses.append(_box_hypothesis(out["domain"]) + " (verify does not prove that it stays)")
    b = out["bounds"]
    bounds = None
    if out.get("k_g") is not None:
        bounds = {"k_g": float(out["k_g"]), "k_g_exact": str(out["k_g"]), "domain": out["domain"] or "all q",
                  "k_g_method": out.get("k_g_method")}
    if b is not None:  # beside k_g where both were used (pd: K_p > k_g, and D > 0); "domain" is then D's
        if bounds is not None:
            bounds["k_g_domain"] = bounds["domain"]
        bounds = {**(bounds or {}), "d_min": float(b["d_min"]), "d_max": float(b["d_max"]),
                  "d_min_exact": str(b["d_min"]), "d_max_exact": str(b["d_max"]), "cached": b.get("cached"), "domain": b.get("domain")}
        from .bounds import proof_text

        bounds["proof"] = proof_text(b["partition"])
        for k in ("d_min_seen", "d_max_seen", "complete", "boxes", "leaves", "max_boxes"):
            if k in b:
                bounds[k] = b[k]
    assumptions = list(a.assumptions)
    from ..derivation.steps import DECIDED_BY, describe_assumption

    for key, name in DECIDED_BY.items():  # an assumption that a claim above proved (exactly) is no assumption
        if any(c.name.startswith(name) and c.verdict == HOLDS for c in cert.claims):
            text = describe_assumption(key)
            assumptions = [f"{text} (checked exactly above)" if x == text else x for x in assumptions]
    if b is not None and any(c.kind == "inertia_bounds" and c.verdict == HOLDS for c in cert.claims):
        # derive could only cite these; verify certified them (the claims above)
        from ..lyapunov.analysis import D_BOUNDED, D_POSITIVE, V_UNBOUNDED

        done = f"d_min I <= D(q) <= d_max I for {out['domain']} (certified above)"
        certified = (D_POSITIVE, D_BOUNDED, describe_assumption("D_inv"))  # d_min > 0: D(q) is nonsingular too
        assumptions = [done if x in certified else x for x in assumptions]
        if verdict == HOLDS:  # every claim holds, K_p > 0 among them
            unbounded = ("V radially unbounded: K_p > 0 and D(q) >= d_min I > 0 for all q (certified above)"
                         if out["domain"] in (None, "all q") else
                         f"V positive definite: K_p > 0 and D(q) >= d_min I > 0 for {out['domain']} (certified "
                         "above; on a box, not radially unbounded: see the hypothesis)")
            assumptions = [unbounded if x == V_UNBOUNDED else x for x in assumptions]
        assumptions = list(dict.fromkeys(assumptions))
    claims = []
    for c in cert.claims:
        short = _short(c.detail)
        if c.margin is not None and c.verdict == HOLDS:
            short = f"{short}; certified value {float(flint.fmpq(str(c.margin))):.6g} (exact {c.margin})"
        claims.append({"name": c.name, "verdict": c.verdict, "method": c.method, "margin": c.margin, "detail": short})
    return VerifyResult(
        controller=ctrl.name, robot=robot.name, verdict=verdict, theorem=a.theorem, claims=tuple(claims),
        rate=None if rate is None else Fraction(int(rate.p), int(rate.q)), envelope=envelope, bounds=bounds,
        domain=out["domain"] or "all q", assumptions=tuple(assumptions), hypotheses=tuple(hypotheses),
        counterexample=out["counterexample"] if verdict == FAILS else None, certificate=cert)


@dataclass(frozen=True)
class VerifyResult(Mapping):
    """What :func:`verify` found, typed; ``to_dict()`` is the JSON of ``lyapkit verify --format json``.

    Attributes
    ----------
    controller, robot : str
    verdict : Verdict
        holds (certified), fails (refuted) or inconclusive; the certificate's verdict.
    theorem : Theorem
        The theorem that concludes, with its kind and verdict.
    claims : tuple of dict
        ``{name, verdict, method, margin, detail}`` for the claims table.
    rate : Fraction or None
        The certified exponential rate alpha (Vdot <= -alpha V), only when certified.
    envelope : float or None
        sqrt(alpha2 / alpha1): |z(t)| <= envelope exp(-alpha t / 2) |z(0)|.
    bounds : dict or None
        Certified robot bounds used (d_min, d_max or k_g) and what was seen.
    domain : str
        Where the bounds hold: ``"all q"`` or the joint-limit box.
    assumptions, hypotheses : tuple of str
    counterexample : dict or None
        Only when refuted.
    certificate : Certificate
        Every claim with its exact data, bound to the loop (``lyapkit recheck``).

    The result also reads like its JSON record (``result["verdict"]``), and
    shows itself as Markdown in Jupyter.
    """

    controller: str
    robot: str
    verdict: str
    theorem: object
    claims: tuple
    rate: Fraction | None
    envelope: float | None
    bounds: dict | None
    domain: str
    assumptions: tuple
    hypotheses: tuple
    counterexample: dict | None
    certificate: Certificate

    @property
    def certified(self) -> bool:
        return self.verdict == HOLDS

    def to_dict(self) -> dict:
        """The JSON-ready record (see README)."""
        return {
            "controller": self.controller, "robot": self.robot, "certified": self.certified, "verdict": self.verdict,
            "theorem": self.theorem.to_dict(), "claims": [dict(c) for c in self.claims],
            "rate": None if self.rate is None else float(self.rate),
            "rate_exact": None if self.rate is None else str(self.rate), "envelope": self.envelope,
            "bounds": None if self.bounds is None else dict(self.bounds), "domain": self.domain,
            "assumptions": list(self.assumptions), "hypotheses": list(self.hypotheses),
            "counterexample": self.counterexample, "certificate": self.certificate.to_dict()}

    def __getitem__(self, key):
        return self.to_dict()[key]

    def __iter__(self):
        return iter(self.to_dict())

    def __len__(self):
        return len(self.to_dict())

    def _repr_markdown_(self):
        from ..report import render
        from ..report.verify import verify_document

        return render(verify_document(self.to_dict()), "markdown")


def recheck_loop(cert: Certificate) -> Certificate:
    """Re-decide a closed-loop certificate from its subject: see the module docstring.

    Returns the certificate with re-checked claims; a claim that is missing,
    extra, altered, or whose stored verdict differs from the recomputed one
    becomes *fails*, and so does the whole certificate when its stored verdict
    or ``certified`` flag disagrees with the claims.
    """
    from ..lyapunov.analysis import analyze
    from .subject import rebuild_loop

    subject = dict(cert.subject)
    from ..progress import progress

    try:
        loop = rebuild_loop(subject)
        with progress(None, f"checking the derivation on {loop.robot.name}"):
            a = analyze(loop, subject.get("candidate"))
    except InputError as exc:
        bad = Claim("certificate subject", "subject", FAILS, "recheck", None, {}, None, f"recheck: {exc}")
        return Certificate((bad,), subject)
    make = _Stored(cert)
    fresh, _ = _assemble(loop, a, make)
    names = {c.name for c in fresh}
    out = []
    for c in fresh:
        s = make.stored.get(c.name)
        if s is None:
            why = f"missing from the certificate (recomputed: {c.verdict}): {c.detail}"
        elif s.kind != c.kind:
            why = f"stored kind {s.kind!r}, recomputed {c.kind!r}"
        elif c.kind == "analysis" and (s.detail, s.method, s.margin) != (c.detail, c.method, c.margin):
            why = "the stored detail or method differs from the recomputed analysis: " + c.detail
        elif s.verdict != c.verdict:
            why = f"stored verdict {s.verdict!r} disagrees with the recomputed {c.verdict!r}: {c.detail}"
        else:
            why = None
        out.append(c if why is None else Claim(c.name, c.kind, FAILS, c.method, c.margin, dict(c.data), None,
                                               f"recheck: {why}"))
    for c in cert.claims:
        if c.name not in names:
            out.append(Claim(c.name, c.kind, FAILS, "recheck", c.margin, {}, None,
                             "recheck: this claim is not one the subject's analysis makes"))
    for name in make.duplicates:
        out.append(Claim(name, "subject", FAILS, "recheck", None, {}, None, "recheck: claim given twice"))
    return Certificate(tuple(out), subject)
