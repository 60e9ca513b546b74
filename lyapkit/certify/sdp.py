"""Claims about constant matrices: exact PD, margins and rates.

:func:`certify_positive_definite` is purely exact. :func:`max_margin` and
:func:`max_rate` ask a solver (a cvxpy SDP, Clarabel by default, or a float
eigenvalue problem) for a *guess* of the optimum, round it down to a short
rational and verify it exactly (DESIGN.md decision 2). A value the exact
check rejects is backed off and retried; the solver's status is recorded
but never decides a verdict. If no guess verifies, an exact trace bound
(always valid for a positive definite matrix, up to n times smaller than
the optimum) is used, or, with ``fallback=False``, the claim is
inconclusive.

Inputs are matrices with exact entries; floats are taken at their exact
binary value, ``Fraction(float)`` (see :mod:`lyapkit.certify.certificate`).
cvxpy is imported only when an SDP is solved.
"""

from __future__ import annotations

import math
import time
from fractions import Fraction

import flint

from ..errors import InputError
from ..verdict import FAILS, HOLDS, INCONCLUSIVE
from .certificate import Claim, decide, rational_matrix, strings

__all__ = ["certify_positive_definite", "max_margin", "max_rate", "round_down"]

#: significant decimal digits of a rounded solver value
DIGITS = 12
#: relative back-off of successive attempts at rounding a solver guess
BACKOFF = (1e-9, 1e-8, 1e-7, 1e-6, 1e-4, 1e-2, 0.1, 0.5)
METHODS = {"numpy": "eigenvalue guess + exact rounding", "trace": "exact trace bound"}


def certify_positive_definite(M, *, name="M positive definite") -> Claim:
    """Decide M > 0 by exact LDL^T.

    Parameters
    ----------
    M : matrix-like
        Symmetric matrix with exact entries.
    name : str
        Name of the claim.

    Returns
    -------
    Claim
        *holds* with the pivots, or *fails* with the first non-positive
        pivot and an exact z with z^T M z <= 0 (recomputed from M).

    Examples
    --------
    >>> certify_positive_definite([[2, 1], [1, 2]]).data["pivots"]
    ['2', '3/2']
    >>> c = certify_positive_definite([[1, 2], [2, 1]])
    >>> c.verdict, c.data["witness"], c.data["witness_value"]
    ('fails', ['-2', '1'], '-3')
    """
    A = rational_matrix(M)
    verdict, detail, ev = decide("positive_definite", {"matrix": A})
    return Claim(name, "positive_definite", verdict, "exact LDL^T", None,
                 {"matrix": strings(A), **ev}, None, detail)


def max_margin(M, *, solver="CLARABEL", name="M - eps I >= 0", fallback=True) -> Claim:
    """Largest certified eps > 0 with M - eps I >= 0.

    Parameters
    ----------
    M : matrix-like
        Symmetric matrix with exact entries.
    solver : str
        A cvxpy solver name (``"CLARABEL"``, ``"SCS"``) for the SDP
        ``max t s.t. M - t I >> 0``, or ``"numpy"`` for an eigenvalue guess.
    name : str
        Name of the claim.
    fallback : bool
        Use the exact trace bound ``1 / tr(M^-1)`` if no guess verifies.

    Returns
    -------
    Claim
        *holds* with ``margin`` eps verified exactly, *fails* with an exact
        witness if M is not positive definite (no solver is asked), or
        *inconclusive*.

    Examples
    --------
    >>> c = max_margin([[2, 1], [1, 2]], solver="numpy")
    >>> c.verdict, 0.999 <= float(Fraction(c.margin)) <= 1
    ('holds', True)
    """
    return _search("margin", {"matrix": rational_matrix(M)}, solver, name, fallback)


def max_rate(Q, P, *, solver="CLARABEL", name="Q - alpha P >= 0", fallback=True) -> Claim:
    """Largest certified alpha > 0 with Q - alpha P >= 0, P > 0.

    With V = z^T P z and -Vdot >= z^T Q z this gives Vdot <= -alpha V.

    Parameters
    ----------
    Q, P : matrix-like
        Symmetric matrices with exact entries, of one size; P must be
        positive definite.
    solver : str
        As in :func:`max_margin` (the SDP is ``max t s.t. Q - t P >> 0``).
    name : str
        Name of the claim.
    fallback : bool
        Use the exact bound ``1 / tr(Q^-1 P)`` if no guess verifies.

    Returns
    -------
    Claim
        *holds* with ``margin`` alpha verified exactly, *fails* with an
        exact witness if P or Q is not positive definite, or *inconclusive*.

    Examples
    --------
    >>> c = max_rate([[2, 1], [1, 2]], [[2, 0], [0, 2]], solver="numpy")
    >>> c.verdict, 0.4999 <= float(Fraction(c.margin)) <= 0.5
    ('holds', True)
    """
    A, B = rational_matrix(Q, "Q"), rational_matrix(P, "P")
    if len(A) != len(B):
        raise InputError(f"max_rate: Q is {len(A)}x{len(A)} but P is {len(B)}x{len(B)}")
    return _search("rate", {"Q": A, "P": B}, solver, name, fallback)


def round_down(x) -> Fraction:
    """Round x > 0 down to DIGITS significant decimal digits, exactly.

    Examples
    --------
    >>> round_down(2 / 3)
    Fraction(333333333333, 500000000000)
    """
    x = Fraction(x) if not isinstance(x, flint.fmpq) else Fraction(int(x.p), int(x.q))
    magnitude = math.floor(math.log10(x.numerator) - math.log10(x.denominator))
    scale = Fraction(10) ** (DIGITS - 1 - magnitude)
    return Fraction(math.floor(x * scale)) / scale


def _search(kind, mats, solver, name, fallback) -> Claim:
    """Solver guess, rounding, exact verification, back-off."""
    vname = "alpha" if kind == "rate" else "eps"
    data = {k: strings(v) for k, v in mats.items()}
    verdict, detail, ev = decide(kind, mats, None)
    if verdict == FAILS:  # not positive definite: exact witness, no solver asked
        return Claim(name, kind, FAILS, "exact LDL^T", None, {**data, **ev}, None, detail)
    Q, P = (mats["Q"], mats["P"]) if kind == "rate" else (mats["matrix"], None)
    guess, stats = _float_guess(Q, P, solver)
    method = METHODS.get(solver, "SDP + exact rounding")
    rejected, found = [], None
    if guess is not None and math.isfinite(guess) and guess > 0:
        for r in BACKOFF:
            t = round_down(guess * (1 - r))
            found = _verified(kind, mats, t, method)
            if found:
                break
            rejected.append(str(t))
        if found is not None:
            found = _largest_on_grid(kind, mats, found, method)
    if fallback:
        t = round_down(_trace_bound(Q, P))
        if found is None or t > Fraction(found[0]):
            found = _verified(kind, mats, t, METHODS["trace"]) or found
    stats["rejected"] = rejected
    if found is None:
        why = (f"no {vname} verified exactly: solver guess {guess} ({stats.get('status')}), "
               f"{len(rejected)} rounded values rejected")
        return Claim(name, kind, INCONCLUSIVE, method, None, data, stats, why)
    value, detail, ev, how = found
    stats["verified"] = value
    return Claim(name, kind, HOLDS, how, value, {**data, vname: value, **ev}, stats, detail)


def _grid(t: Fraction) -> Fraction:
    """The spacing of DIGITS significant digits at t > 0."""
    magnitude = math.floor(math.log10(t.numerator) - math.log10(t.denominator))
    return Fraction(10) ** (magnitude - DIGITS + 1)


def _largest_on_grid(kind, mats, found, method, max_steps=64):
    """The largest value of DIGITS significant digits that verifies, from a verified one (exact bisection).

    The solver's guess differs between machines in its last digits (BLAS, threads); rounding it down gives
    a value that does too. The largest verified value on the grid of DIGITS significant digits depends on
    the matrices alone (the claim is monotone: Q - t P >= 0 with P >= 0), so the certificate is the same on
    every machine. An upper end is found by doubling a relative step from 1e-9; the bracket is then halved
    on the grid.
    """
    lo = Fraction(found[0])
    step, hi = Fraction(1, 10**9), None
    for _ in range(40):
        # rounded onto the grid, so lo stays a DIGITS-digit value and the result does not depend on the guess
        cand = max(round_down(lo + max(_grid(lo), lo * step)), lo + _grid(lo))
        got = _verified(kind, mats, cand, method)
        if got is None:
            hi = cand
            break
        lo, found, step = cand, got, step * 2
    if hi is None:
        return found
    for _ in range(max_steps):
        g = _grid(lo)
        if hi - lo <= g:
            break
        mid = round_down(lo + (hi - lo) / 2)
        if mid <= lo:
            mid = lo + g
        if mid >= hi:
            break
        got = _verified(kind, mats, mid, method)
        if got is None:
            hi = mid
        else:
            lo, found = mid, got
    return found


def _verified(kind, mats, t, method):
    """(value, detail, evidence, method) if t verifies, else None."""
    if t <= 0:
        return None
    verdict, detail, ev = decide(kind, mats, flint.fmpq(t.numerator, t.denominator))
    return (str(t), detail, ev, method) if verdict == HOLDS else None


def _trace_bound(Q, P=None) -> flint.fmpq:
    """1 / tr(Q^-1 P): a valid alpha (eps when P = I) for Q, P > 0."""
    n = len(Q)
    Qi = flint.fmpq_mat(n, n, [x for r in Q for x in r]).inv()
    if P is not None:
        Qi = Qi * flint.fmpq_mat(n, n, [x for r in P for x in r])
    return 1 / sum((Qi[i, i] for i in range(n)), flint.fmpq(0))


def _float_guess(Q, P, solver):
    """Float guess of max t with Q - t P >= 0, and solver statistics."""
    import numpy as np

    Qf = np.array([[float(x) for x in r] for r in Q])
    Pf = np.eye(len(Q)) if P is None else np.array([[float(x) for x in r] for r in P])
    if not (np.isfinite(Qf).all() and np.isfinite(Pf).all() and np.abs(Pf).max() > 0):
        return None, {"solver": solver, "status": "not representable in floats", "value": None}
    if solver == "numpy":
        start = time.perf_counter()
        try:  # generalized eigenvalue: lambda_min(C^-1 Q C^-T) with P = C C^T
            Ci = np.linalg.inv(np.linalg.cholesky(Pf))
            value, status = float(np.linalg.eigvalsh(Ci @ Qf @ Ci.T)[0]), "ok"
        except np.linalg.LinAlgError as exc:
            value, status = None, f"error: {exc}"
        stats = {"solver": "numpy eigvalsh", "status": status, "value": value,
                 "solve_time": time.perf_counter() - start}
    else:
        value, stats = _solve_sdp(Qf, Pf, solver)
    if value is not None and not math.isfinite(value):
        stats["value"] = value = None
    return value, stats


def _solve_sdp(Qf, Pf, solver):
    """Float SDP max t s.t. Q - t P >> 0, scaled; (t, statistics)."""
    import warnings

    import cvxpy as cp
    import numpy as np

    if solver not in cp.installed_solvers():
        raise InputError(f"solver {solver!r} is not installed; use one of "
                         f"{', '.join(cp.installed_solvers())} or 'numpy'")
    sq, sp_ = float(np.abs(Qf).max()) or 1.0, float(np.abs(Pf).max())
    t = cp.Variable()
    prob = cp.Problem(cp.Maximize(t), [Qf / sq - t * (Pf / sp_) >> 0])
    start = time.perf_counter()
    try:  # any solver failure only means "no guess": the exact fallback still runs
        with warnings.catch_warnings():  # an inaccurate solution shows in the status
            warnings.simplefilter("ignore", UserWarning)
            prob.solve(solver=solver)
        status, value = prob.status, (None if t.value is None else float(t.value) * sq / sp_)
    except Exception as exc:  # noqa: BLE001
        status, value = f"error: {type(exc).__name__}: {exc}", None
    stats = {"solver": solver, "status": status, "value": value,
             "wall_time": time.perf_counter() - start}
    if prob.solver_stats is not None:
        stats["solve_time"] = prob.solver_stats.solve_time
        stats["iterations"] = prob.solver_stats.num_iters
    return value, stats
