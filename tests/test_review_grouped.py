"""Adversarial review of the grouped decision of robot steps (lyapkit.derivation.grouped).

Each test compares the group-by-group decision (structured_claim) with the expanded claim (claim_value,
the reference) and/or checks the verdict of check_derivation on the robot instance alone (sizes=(),
probes=()). The tests marked "hole" fail on the reviewed commit (f106974); the others are attacks that held.
"""

import sympy as sp

import lyapkit as lk
from lyapkit.control import close_loop
from lyapkit.derivation.grouped import structured_claim
from lyapkit.derivation.steps import Derivation, Step, check_derivation, claim_value
from lyapkit.derivation.symbols import (B, C, D, Ddot, Kd, Lam, e, edot, g, n, qddot, qdot, qdot_d, r, rdot,
                                        task_gain, x_d, xt as xtilde, xtdot as xtildedot, J, z)

HALF = sp.Rational(1, 2)


def _loop(kd="50", lam="5"):
    return close_loop(lk.load_robot("planar2"), "li-slotine", {"Kd": kd, "Lambda": lam})


def _given(expr):
    return Step(expr, "given", kind="given")


def _check(loop, *steps):
    d = Derivation("review", tuple(steps), loop.controller.law)
    return check_derivation(d, structures=loop.structures(), setpoint=loop.setpoint, loop=loop, sizes=(),
                            probes=()).steps[-1]


def _structured(loop, st, prev):
    """True (proved), False (left elements do not all vanish) or None (not decided by groups)."""
    be = loop.backend(st.uses)
    left = structured_claim(st, prev, be, loop.controller.law)
    return None if left is None else all(be.is_zero(x) for x in left)


def _expanded(loop, st, prev):
    be = loop.backend(st.uses)
    diffs, _ = claim_value(st, prev, be, loop.controller.law)
    return diffs is not None and all(be.is_zero(x) for x in diffs)


def _rhs(loop):
    """F of the closed loop D qddot = F."""
    return loop.controller.law - C * qdot - B * qdot - g


# --------------------------------------------------------------------------------------------------------
# holes (fail on the reviewed commit)
# --------------------------------------------------------------------------------------------------------

def test_hole_closed_loop_vector_claim_zero_multiplier():
    """Hole: K_d qddot (a vector) 'becomes' 0 through the closed loop with multiplier 0.

    With K_d = diag(0, 50), K_d qddot = [0, 50 qddot_2] is not zero. _qddot_coefficient reads the qddot
    coefficient of a non-scalar claim as the first row of the middle matrix only (col = list(M[0])), which is
    zero here, so D^T y = a holds for y = 0, and y^T F is empty: structured_claim proves the step."""
    loop = _loop(kd="diag(0,50)")
    prev = _given(Kd * qddot)
    st = Step(sp.ZeroMatrix(n, 1), "closed loop", kind="closed_loop", multiplier=sp.ZeroMatrix(n, 1))
    assert not _expanded(loop, st, prev)
    assert _structured(loop, st, prev) is not True
    assert _check(loop, prev, st).verdict == "fails"


def test_hole_closed_loop_row_claim_zero_multiplier():
    """Hole, row-vector variant: qddot^T K_d (1 x n) -> 0; only the first column of M is read."""
    loop = _loop(kd="diag(0,50)")
    prev = _given(qddot.T * Kd)
    st = Step(sp.ZeroMatrix(1, n), "closed loop", kind="closed_loop", multiplier=sp.ZeroMatrix(n, 1))
    assert not _expanded(loop, st, prev)
    assert _structured(loop, st, prev) is not True
    assert _check(loop, prev, st).verdict == "fails"


def test_hole_closed_loop_vector_claim_matrix_multiplier():
    """Hole: a vector step with a matrix multiplier y = I: only y's first column and a's first row are checked.

    D rdot + K_d qddot = -(C + B + K_d) r is false (it drops K_d qddot = [0, 50 qddot_2]); structured_claim
    substitutes the whole y^T F (I^T F = F) but checks D^T y[:, 0] = first row of (D + K_d) = first row of D."""
    loop = _loop(kd="diag(0,50)")
    prev = _given(D * rdot + Kd * qddot)
    st = Step(-(C + B + Kd) * r, "closed loop: D rdot = -(C + B + K_d) r", ("D_sym",), kind="closed_loop",
              multiplier=sp.Identity(n))
    assert not _expanded(loop, st, prev)
    assert _structured(loop, st, prev) is not True
    assert _check(loop, prev, st).verdict == "fails"


def test_hole_closed_loop_matrix_multiplier_with_zero_first_column():
    """Hole: K_d qddot -> K_d F with multiplier y = K_d (n x n, first column zero for K_d = diag(0, 50)).

    The claim K_d qddot = K_d F is false (K_d qddot = K_d D^{-1} F); structured_claim checks D^T y[:, 0] = 0 =
    first row of K_d and substitutes the whole y^T F."""
    loop = _loop(kd="diag(0,50)")
    prev = _given(Kd * qddot)
    st = Step(Kd * _rhs(loop), "closed loop", kind="closed_loop", multiplier=Kd)
    assert not _expanded(loop, st, prev)
    assert _structured(loop, st, prev) is not True
    assert _check(loop, prev, st).verdict == "fails"


def test_hole_closed_loop_vector_claim_verdict_differs_from_expanded():
    """Divergence (not a false claim): D rdot -> -(C + B + K_d) r with multiplier I (default gains).

    The claim is true in the closed loop, but the expanded path (and the generic instances) read a multiplier
    as the scalar substitution a^T qddot = y^T F per entry and reject it (D^T e_1 != second row of D); the
    grouped path accepts it. The two paths must agree (or the grouped path refuse non-scalar multiplier
    steps)."""
    loop = _loop()
    prev = _given(D * rdot)
    st = Step(-(C + B + Kd) * r, "closed loop", ("D_sym",), kind="closed_loop", multiplier=sp.Identity(n))
    assert _structured(loop, st, prev) in (None, _expanded(loop, st, prev))


def test_hole_robot_dt_of_qddot_is_not_zero():
    """Hole in the robot backend (both paths, pre-existing: not specific to grouped.py).

    d/dt (qdot^T qddot) = qddot^T qddot + qdot^T qdddot, but the robot ring has no rate for qdd_i (RobotBackend.rates
    stops at qd_i -> qdd_i), so d/dt qddot = 0 and the step missing qdot^T qdddot 'holds' on the robot. The
    symbolic n = 1 instance rejects it, so only a robot-only check lies."""
    loop = _loop()
    st = _check(loop, _given(qdot.T * qddot), Step(qddot.T * qddot, "product rule", kind="dt"))
    assert st.verdict == "fails"


# --------------------------------------------------------------------------------------------------------
# attacks that held
# --------------------------------------------------------------------------------------------------------

def test_held_closed_loop_scalar_multiplier_step_agrees():
    """The usual scalar multiplier step (r^T D qddot -> r^T F, y = r) and a wrong one."""
    loop = _loop(kd="diag(0,50)")
    prev = _given(r.T * D * qddot)
    F = _rhs(loop)
    right = Step(r.T * F, "closed loop", ("D_sym",), kind="closed_loop", multiplier=r)
    wrong = Step(r.T * F, "closed loop", ("D_sym",), kind="closed_loop", multiplier=edot)
    assert _structured(loop, right, prev) is True and _expanded(loop, right, prev)
    assert _structured(loop, wrong, prev) is not True and not _expanded(loop, wrong, prev)


def test_held_closed_loop_vector_claim_with_solution():
    """Vector claims with a solution are substituted product by product: K_d qddot -> 0 with solution 0 fails."""
    loop = _loop(kd="diag(0,50)")
    prev = _given(Kd * qddot)
    st = Step(sp.ZeroMatrix(n, 1), "closed loop", kind="closed_loop", solution=sp.ZeroMatrix(n, 1))
    assert _structured(loop, st, prev) is not True
    assert _check(loop, prev, st).verdict == "fails"


def test_held_skew_rule_needs_equal_vectors():
    loop = _loop()
    zero = _given(sp.ZeroMatrix(1, 1))
    assert _structured(loop, Step(qdot.T * (Ddot - 2 * C) * qdot, "skew"), zero) is True
    for bad in (r.T * (Ddot - 2 * C) * e, qdot.T * (Ddot - 2 * C) * qdot_d, r.T * (Ddot - C) * r):
        st = Step(bad, "not skew")
        assert _structured(loop, st, zero) is not True and not _expanded(loop, st, zero)


def test_held_vector_claims_and_transposes():
    loop = _loop()
    assert _structured(loop, Step(D.T * qdot, "D_sym"), _given(D * qdot)) is True
    for bad in (C.T * qdot, Ddot.T * qdot * 2):
        assert _structured(loop, Step(bad, ""), _given(C * qdot)) is not True


def test_held_block_matrices():
    loop = _loop()
    Zn = sp.ZeroMatrix(n, n)
    M = sp.BlockMatrix([[Kd, Zn], [Zn, D]])
    prev = _given(z.T * M * z)
    assert _structured(loop, Step(e.T * Kd * e + edot.T * D * edot, ""), prev) is True
    assert _structured(loop, Step(e.T * Kd * e + edot.T * D * e, ""), prev) is not True
    off = sp.BlockMatrix([[Zn, Ddot - 2 * C], [Zn, Zn]])  # e^T (Ddot - 2C) edot: skew but not one vector
    assert _structured(loop, Step(z.T * off * z, ""), _given(sp.ZeroMatrix(1, 1))) is not True
    assert _structured(loop, Step(z, ""), _given(sp.BlockMatrix([[edot], [e]]))) is not True
    assert _structured(loop, Step(M * z, ""), _given(sp.BlockMatrix([[Kd * e], [D * e]]))) is not True


def test_held_setpoint_zero_vectors_per_backend():
    """qdot_d = 0 only in the backend that cites the set point; the backends share the ring and forms."""
    loop = close_loop(lk.load_robot("planar2"), "pd-gravity", {"Kp": "100", "Kd": "20"})
    zero = _given(sp.ZeroMatrix(1, 1))
    st_sp = Step(qdot.T * D * qdot_d, "setpoint", ("setpoint",))
    st_tr = Step(qdot.T * D * qdot_d, "no setpoint")
    assert _structured(loop, st_sp, zero) is True
    assert _structured(loop, st_tr, zero) is not True and not _expanded(loop, st_tr, zero)
    assert _structured(loop, st_sp, zero) is True  # caches of one backend do not leak into the other


def test_held_dt_steps_and_cache_reuse():
    loop = _loop()
    V = _given(HALF * r.T * D * r)
    right = Step(r.T * D * rdot + HALF * r.T * Ddot * r, "product rule", ("D_sym",), kind="dt")
    wrong = Step(r.T * D * rdot, "forgot Ddot", ("D_sym",), kind="dt")
    for _ in range(2):  # the second round reuses the backend's caches
        assert _structured(loop, right, V) is True
        assert _structured(loop, wrong, V) is not True and not _expanded(loop, wrong, V)
    # d/dt of an expression that already contains the derivative of an atom is left to the expanded path
    assert _structured(loop, Step(r.T * D * rdot, "", kind="dt"), _given(r.T * D * rdot)) is None


def test_held_task_space_keys_and_transposes():
    loop = close_loop(lk.load_robot("planar2"), "stiffness", {})
    Kp = task_gain("K_p")
    prev = _given(xtilde.T * Kp * J * qdot)
    assert _structured(loop, Step(qdot.T * J.T * Kp * xtilde, "K_p diagonal"), prev) is True
    zero = _given(sp.ZeroMatrix(1, 1))
    st = Step(xtildedot.T * Kp * xtildedot - qdot.T * J.T * Kp * J * qdot, "xdot_d = 0", ("setpoint",))
    assert _structured(loop, st, zero) is True
    st = Step(xtildedot.T * Kp * xtildedot - qdot.T * J.T * Kp * J * qdot, "no set point")
    assert _structured(loop, st, zero) is not True and not _expanded(loop, st, zero)
    st = Step(x_d.T * J * qdot - qdot.T * J.T * x_d, "a scalar equals its transpose")
    assert _structured(loop, st, zero) is True


def test_held_unsupported_forms_fall_back():
    """Floats, powers and odd multipliers are left to the expanded path (no exception escapes)."""
    loop = _loop()
    prev = _given(r.T * C * r)
    assert _structured(loop, Step(0.5 * r.T * Ddot * r, "float"), prev) is None
    assert _structured(loop, Step(sp.MatPow(D, 2), ""), _given(D * D)) is None
    F = _rhs(loop)
    for y in (qdot.T, z, sp.MatrixSymbol("P", 1, 1)):
        assert _structured(loop, Step(r.T * F, "", kind="closed_loop", multiplier=y), _given(r.T * D * qddot)) is None
    assert _structured(loop, Step(r.T * F, "", kind="closed_loop"), _given(r.T * D * qddot)) is None


def test_hole_non_matrix_multiplier_does_not_crash_the_robot_check():
    """Hole (crash): a closed-loop step whose multiplier is not a matrix (0, a scalar symbol).

    structured_claim calls step.multiplier.T, which raises AttributeError; only TypeError is caught (in
    structured_claim and in check_derivation), so a robot-only check crashes where the expanded path reports
    "cannot evaluate Zero" (inconclusive)."""
    loop = _loop()
    F = _rhs(loop)
    st = _check(loop, _given(r.T * D * qddot), Step(r.T * F, "closed loop", kind="closed_loop", multiplier=sp.S(0)))
    assert st.verdict in ("inconclusive", "fails")


def test_hole_commute_citation_in_the_other_order_builds_a_backend():
    """Hole (crash, pre-existing: RobotBackend/ClosedLoop.gain_symbols, not grouped.py).

    A step citing commute:K_d,Lambda (the controller's own steps cite commute:Lambda,K_d) on symbolic full
    gains: gain_matrices(uses) writes Lambda = sum_k lambda_c{k} K_d^k, but gain_symbols() only lists the
    coefficients of the pairs the controller's candidates cite, so the ring has no lambda_c0 and building the
    robot backend raises ModelError (check_derivation catches TypeError only)."""
    loop = close_loop(lk.load_robot("planar2"), "li-slotine", {}, structures={"Kd": "full", "Lambda": "full"})
    zero = _given(sp.ZeroMatrix(1, 1))
    st = _check(loop, zero, Step(e.T * Kd * Lam * e - e.T * Lam * Kd * e, "commute", ("commute:K_d,Lambda",)))
    assert st.verdict == "holds"
