"""Per-controller verification: are these numeric gains stabilising on this robot, by how much?

:func:`verify` runs the machine-checked analysis of :func:`lyapkit.lyapunov.analyze`
and turns its conditions into certificates with exact data:

* li-slotine: with certified d_min I <= D(q) <= d_max I over all q,
  z^T P1 z <= V <= z^T P2 z (z = (e, edot)), P_k = [[d Lambda^2 / 2 + Lambda K_d,
  d Lambda / 2], [d Lambda / 2, d I / 2]] with d = d_min, d_max; -Vdot = z^T Q z.
  Claims: Q > 0 (margin), P1 > 0 (alpha1), alpha2 >= lambda_max(P2), and the
  rate alpha with Q - alpha P2 >= 0, so |z(t)| <= sqrt(alpha2/alpha1) exp(-alpha t/2) |z(0)|;
* computed-torque: P_L > 0, Q_L = I, rate alpha with Q_L - alpha P_L >= 0;
* pd-gravity: K_p > 0, B + K_d > 0 and the invariant set (LaSalle; no rate);
* pd: K_p > k_g (a certified bound of the gravity gradient) for a unique
  equilibrium, which is reported; q_d itself is not an equilibrium when
  gravity acts, so the claim e -> 0 fails with that equilibrium as the
  counterexample.

Every matrix claim is decided in exact arithmetic (SDP values are only guesses,
rounded and verified) and stored in a :class:`Certificate` that
:func:`lyapkit.certify.recheck` re-verifies from its JSON alone.
"""

from __future__ import annotations

import hashlib
import json
import math
import os
from fractions import Fraction
from pathlib import Path

import sympy as sp

from ..algebra import to_fraction
from ..errors import InputError
from ..verdict import FAILS, HOLDS, INCONCLUSIVE, worst
from .certificate import Certificate
from .sdp import certify_positive_definite, max_margin, max_rate

__all__ = ["verify", "cached_robot_bounds"]


def _cache_dir() -> Path:
    base = os.environ.get("LYAPKIT_CACHE_DIR") or os.path.join(
        os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache"), "lyapkit")
    return Path(base)


def cached_robot_bounds(robot, **kw):
    """:func:`robot_bounds` cached on disk by a hash of the model (bounds do not depend on gains)."""
    from .bounds import robot_bounds

    key = hashlib.sha256(("v1" + repr([[str(p) for p in row] for row in robot.D_poly])
                          + repr([[str(p) for p in row] for row in robot.C_poly]) + repr([str(p) for p in robot.g_poly])
                          + repr(sorted((str(k), str(v)) for k, v in robot.params.items())) + repr(sorted(kw.items())))
                         .encode()).hexdigest()[:24]
    path = _cache_dir() / f"bounds-{key}.json"
    try:
        data = json.loads(path.read_text())
        return {**data, "d_min": Fraction(data["d_min"]), "d_max": Fraction(data["d_max"]),
                "k_c": Fraction(data["k_c"]), "k_g": Fraction(data["k_g"]), "cached": True}
    except (OSError, ValueError, KeyError):
        pass
    b = robot_bounds(robot, **kw)
    out = {k: (str(v) if isinstance(v, Fraction) else v) for k, v in b.items()}
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_suffix(".tmp")
        tmp.write_text(json.dumps(out))
        tmp.replace(path)
    except OSError:
        pass
    return {**b, "cached": False}


def _num(M, robot):
    M = sp.Matrix(M).subs(robot.params)
    if M.free_symbols:
        raise InputError(f"verify: the matrix still has symbols {sorted(map(str, M.free_symbols))}")
    return [[to_fraction(x) for x in row] for row in M.tolist()]


def _upper_eig(P):
    """lambda_max(P) <= max_i sum_j |P_ij| (symmetric P), exact."""
    return max(sum(abs(x) for x in row) for row in P)


def _rec(name, verdict, method, detail, margin=None):
    return {"name": name, "verdict": verdict, "method": method, "margin": margin, "detail": detail}


def verify(loop, candidate=None, *, max_boxes=3000, solver="numpy") -> dict:
    """Verify a closed loop with numeric gains; returns the JSON-ready result (see README).

    ``solver`` gives the float guess of every margin and rate: ``"numpy"`` (the
    generalized eigenvalue, the exact optimum of these one-parameter problems,
    default) or a cvxpy SDP solver (``"CLARABEL"``, ``"SCS"``). Either way the
    guess is rounded down and verified in exact arithmetic; only that decides.
    """
    from ..lyapunov.analysis import analyze

    symbolic = [k for k, G in loop.gains.items() if not G.numeric]
    if symbolic:
        from ..control.gains import gain_symbol_name

        raise InputError(f"verify needs numeric gains: give --gain {gain_symbol_name(symbolic[0])}=... "
                         "(symbolic gains: use lyapkit derive)")
    a = analyze(loop, candidate)
    robot, ctrl = loop.robot, loop.controller
    claims, cert_claims, counterexample = [], [], None
    bad_steps = [s for s in a.steps[1:] if s.verdict != HOLDS and s.kind != "given"]
    claims.append(_rec("derivation (closed loop and Vdot, every step)", worst(s.verdict for s in a.steps
                                                                              if s.kind != "given"),
                       "machine-checked steps", bad_steps[0].detail if bad_steps else "all steps hold"))
    if bad_steps and bad_steps[0].counterexample:
        counterexample = bad_steps[0].counterexample
    rate = envelope = None
    bounds = None

    def add(claim):
        cert_claims.append(claim)
        short = claim.detail if len(claim.detail) <= 120 else claim.detail.split(":")[0]
        if claim.margin is not None:
            short = f"{short}; certified value {float(Fraction(claim.margin)):.6g} (exact {claim.margin})"
        claims.append(_rec(claim.name, claim.verdict, claim.method, short, claim.margin))
        return claim

    if ctrl.name == "li-slotine" and a.candidate.definite:
        bounds = cached_robot_bounds(robot, max_boxes=max_boxes, samples=200)
        d_min, d_max = bounds["d_min"], bounds["d_max"]
        claims.append(_rec("d_min I <= D(q) <= d_max I for all q", HOLDS if d_min > 0 else INCONCLUSIVE,
                           "branch and bound, exact LDL^T",
                           f"d_min = {float(d_min):.6g} (seen {bounds['d_min_seen']:.6g}), "
                           f"d_max = {float(d_max):.6g} (seen {bounds['d_max_seen']:.6g})"
                           + ("" if d_min > 0 else ": the certified d_min is not positive within the budget")))
        Q = _num(a.Q_robot, robot)
        q_claim = add(max_margin(Q, solver=solver, name="-Vdot positive definite (Q - eps I >= 0)"))
        if q_claim.verdict == FAILS and counterexample is None:
            counterexample = {"z": q_claim.data.get("witness"), "meaning": "z^T Q z <= 0: Vdot >= 0 there"}
        if d_min > 0:
            L, K = _num(loop.gains["Lambda"].matrix, robot), _num(loop.gains["K_d"].matrix, robot)
            n = robot.n

            def P(d):
                L2 = [[sum(L[i][k] * L[k][j] for k in range(n)) for j in range(n)] for i in range(n)]
                LK = [[sum(L[i][k] * K[k][j] for k in range(n)) for j in range(n)] for i in range(n)]
                top = [[d * L2[i][j] / 2 + (LK[i][j] + LK[j][i]) / 2 for j in range(n)] + [d * L[i][j] / 2
                                                                                        for j in range(n)]
                       for i in range(n)]
                bot = [[d * L[j][i] / 2 for j in range(n)] + [d / 2 if i == j else Fraction(0) for j in range(n)]
                       for i in range(n)]
                return top + bot

            P1, P2 = P(d_min), P(d_max)
            v1 = add(max_margin(P1, solver=solver, name="V >= z^T P1 z positive definite (alpha1 = eps)"))
            alpha2 = _upper_eig(P2)
            claims.append(_rec("V <= z^T P2 z <= alpha2 |z|^2 (decrescent)", HOLDS, "exact row-sum bound",
                               f"alpha2 = {alpha2} >= lambda_max(P2)", str(alpha2)))
            if v1.verdict == HOLDS and q_claim.verdict == HOLDS:
                r = add(max_rate(Q, P2, solver=solver, name="rate: Q - alpha P2 >= 0"))
                if r.verdict == HOLDS:
                    rate = Fraction(r.margin)
                    alpha1 = Fraction(v1.margin)
                    envelope = math.sqrt(float(alpha2 / alpha1))
    elif ctrl.name == "computed-torque" and a.P_L is not None:
        PL = _num(a.P_L, robot)
        p = add(max_margin(PL, solver=solver, name="P_L positive definite (V = z^T P_L z)"))
        QL = _num(sp.eye(2 * robot.n), robot)
        if p.verdict == HOLDS:
            r = add(max_rate(QL, PL, solver=solver, name="rate: Q_L - alpha P_L >= 0"))
            if r.verdict == HOLDS:
                rate = Fraction(r.margin)
                envelope = math.sqrt(float(_upper_eig(PL) / Fraction(p.margin)))
    elif ctrl.name == "pd":
        bounds = cached_robot_bounds(robot, max_boxes=1, samples=200)
        kg = bounds["k_g"]
        Kp = _num(loop.gains["K_p"].matrix, robot)
        shifted = add(certify_positive_definite([[Kp[i][j] - (kg if i == j else 0) for j in range(robot.n)]
                                                 for i in range(robot.n)],
                                                name=f"K_p - k_g I > 0 (unique equilibrium; k_g = {float(kg):.6g})"))
        if shifted.verdict == HOLDS:
            counterexample = {"equilibrium": _shifted_equilibrium(loop),
                              "meaning": "the loop settles here, not at q_d (gravity is not compensated)"}
        else:
            counterexample = {"z": shifted.data.get("witness"), "meaning": "z^T (K_p - k_g I) z <= 0"}
    for c in a.conditions:
        if ctrl.name == "pd" and c.name.startswith("V positive definite about"):
            continue  # decided above by K_p > k_g
        if not any(c.name.split(" (")[0] in x["name"] for x in claims):
            claims.append(_rec(c.name, c.verdict, c.method, c.detail))
            if c.verdict == FAILS and counterexample is None and c.counterexample:
                counterexample = c.counterexample
    theorem = dict(a.theorem)
    if "invariant_verdict" in theorem:
        claims.append(_rec("invariant set in {Vdot = 0} is {e = 0, qdot = 0}", theorem["invariant_verdict"],
                           "exact identity on the closed loop", theorem.get("invariant_set", "")))
    verdict = worst([c["verdict"] for c in claims] + [theorem["verdict"]])
    cert = Certificate(tuple(cert_claims), subject={"controller": ctrl.name, "robot": robot.name,
                                                    "gains": {k: str(G.matrix.tolist()) for k, G in loop.gains.items()}})
    return {
        "controller": ctrl.name, "robot": robot.name, "certified": verdict == HOLDS, "verdict": verdict,
        "theorem": theorem, "claims": claims,
        "rate": None if rate is None else float(rate), "rate_exact": None if rate is None else str(rate),
        "envelope": envelope,
        "bounds": None if bounds is None else {k: (float(bounds[k]) if isinstance(bounds[k], Fraction) else bounds[k])
                                               for k in ("d_min", "d_max", "k_c", "k_g", "d_min_seen", "d_max_seen",
                                                         "complete", "cached") if k in bounds},
        "assumptions": list(a.assumptions), "hypotheses": list(a.hypotheses),
        "counterexample": counterexample, "certificate": cert.to_dict(),
    }


def _shifted_equilibrium(loop):
    """q* with K_p (q* - q_d) + g(q*) = 0 near q_d = 0, by fixed-point iteration (a contraction when K_p > k_g)."""
    import numpy as np

    robot = loop.robot
    Kp = np.array(loop.gains["K_p"].matrix.tolist(), dtype=float)
    q = np.zeros(robot.n)
    for _ in range(200):
        g = robot.evaluate(q)["g"]
        q_new = -np.linalg.solve(Kp, g)
        if np.max(np.abs(q_new - q)) < 1e-12:
            break
        q = q_new
    return {"q_d": [0.0] * robot.n, "q_star": [round(float(x), 9) for x in q]}
