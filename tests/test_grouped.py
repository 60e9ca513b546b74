"""A step decided group by group on the robot (lyapkit.derivation.grouped) agrees with its expanded value:
it never proves a claim whose expanded value is not zero, and it does decide the Li-Slotine steps (the
expensive ones on a 7-joint arm)."""

import pytest
import sympy as sp

import lyapkit as lk
from lyapkit.control import close_loop
from lyapkit.derivation.grouped import expand_terms, structured_claim
from lyapkit.derivation.steps import Derivation, Step, check_derivation, claim_value
from lyapkit.derivation.symbols import B, C, D, Ddot, Kd, Lam, e, edot, q, qdot, qdot_d, r
from lyapkit.lyapunov.analysis import analyze

CASES = [("li-slotine", "planar3", {"Kd": "10", "Lambda": "2"}),
         ("li-slotine", "puma560", {"Kd": "100", "Lambda": "20"}),
         ("pd-gravity", "puma560", {"Kp": "100", "Kd": "20"}),
         ("pd-gravity", "rp", {"Kp": "100", "Kd": "20"})]

#: ways to make a step wrong: each changes the claim unless the changed symbol does not matter
SABOTAGE = [lambda x: x.xreplace({C: C.T}), lambda x: x.xreplace({Ddot: 2 * Ddot}), lambda x: x.xreplace({B: 2 * B}),
            lambda x: x.xreplace({Kd: Kd * Lam}), lambda x: x.xreplace({edot: e}), lambda x: 2 * x,
            lambda x: x.xreplace({D: D + Ddot})]


def _robot_steps(loop):
    """(derivation, step, previous step, the robot backend of its assumptions) for every robot step."""
    an = analyze(loop)
    for d in [an.closed_loop, an.lyapunov, *an.extra]:
        for k in range(1, len(d.steps)):
            st, prev = d.steps[k], d.steps[k - 1]
            if st.kind != "given" and st.robot:
                yield d, st, prev, loop.backend(st.uses)


def _expanded_zero(st, prev, be, law, external=None):
    try:
        diffs, _ = claim_value(st, prev, be, law, external)
    except TypeError:
        return False
    return diffs is not None and all(be.is_zero(x) for x in diffs)


def _proved(st, prev, be, law, external=None):
    left = structured_claim(st, prev, be, law, external)
    return left is not None and all(be.is_zero(x) for x in left)


@pytest.mark.parametrize("ctrl,robot,gains", CASES)
def test_groups_agree_with_the_expanded_claim(ctrl, robot, gains):
    loop = close_loop(lk.load_robot(robot), ctrl, gains)
    decided = 0
    for d, st, prev, be in _robot_steps(loop):
        left = structured_claim(st, prev, be, d.law, d.external)
        if left is None:
            continue
        decided += 1
        assert all(be.is_zero(x) for x in left) == _expanded_zero(st, prev, be, d.law, d.external), (st.kind, st.expr)
    assert decided >= 4


@pytest.mark.parametrize("ctrl,robot,gains", CASES)
def test_a_sabotaged_step_is_never_proved_by_groups(ctrl, robot, gains):
    loop = close_loop(lk.load_robot(robot), ctrl, gains)
    wrong = 0
    for d, st, prev, be in _robot_steps(loop):
        for change in SABOTAGE:
            bad = Step(change(st.expr), st.justification, st.uses, st.kind, st.lhs, st.multiplier, st.solution)
            if bad.expr == st.expr:
                continue
            if not _expanded_zero(bad, prev, be, d.law, d.external):
                wrong += 1
                assert not _proved(bad, prev, be, d.law, d.external), (st.kind, bad.expr)
    assert wrong >= 10


def test_the_li_slotine_steps_are_decided_by_groups():
    """The dt, closed-loop and Christoffel steps: on the Panda they are 10^5-term polynomials expanded."""
    loop = close_loop(lk.load_robot("puma560"), "li-slotine", {"Kd": "100", "Lambda": "20"})
    kinds = [st.kind for d, st, prev, be in _robot_steps(loop)
             if structured_claim(st, prev, be, d.law, d.external) is not None]
    assert kinds.count("dt") == 1 and kinds.count("closed_loop") == 1 and kinds.count("equal") >= 4


def _check(loop, *steps):
    d = Derivation("test", tuple(steps), loop.controller.law)
    return check_derivation(d, structures=loop.structures(), setpoint=loop.setpoint, loop=loop, sizes=(),
                            probes=()).steps[-1]


def test_a_quadratic_form_of_a_skew_matrix_vanishes_and_of_another_does_not():
    loop = close_loop(lk.load_robot("planar2"), "li-slotine", {"Kd": "50", "Lambda": "5"})
    half = sp.Rational(1, 2)
    start = Step(r.T * C * r, "given", kind="given")
    right = _check(loop, start, Step(half * r.T * Ddot * r, "Ddot - 2C skew", ("christoffel",)))
    assert right.verdict == "holds"
    wrong = _check(loop, start, Step(r.T * Ddot * r, "forgot 1/2", ("christoffel",)))
    assert wrong.verdict == "fails" and wrong.counterexample and "value" in wrong.counterexample
    be = loop.backend(())
    assert structured_claim(Step(r.T * Ddot * r, ""), start, be, loop.controller.law) is None


def test_a_bilinear_form_needs_a_zero_matrix_not_a_skew_one():
    """u^T M v with u != v vanishes only for M = 0: Ddot - 2C is skew but e^T (Ddot - 2C) qdot is not 0."""
    loop = close_loop(lk.load_robot("planar2"), "li-slotine", {"Kd": "50", "Lambda": "5"})
    be = loop.backend(())
    start = Step(e.T * C * qdot, "given", kind="given")
    claim = Step(sp.Rational(1, 2) * e.T * Ddot * qdot, "not skew-symmetry")
    assert structured_claim(claim, start, be, loop.controller.law) is None
    assert _check(loop, start, claim).verdict == "fails"


def test_the_expansion_is_a_sum_of_products_of_base_symbols():
    terms = expand_terms((qdot - qdot_d + Lam * (q - sp.MatrixSymbol("q_d", *q.shape))).T * D * r)
    assert len(terms) == 16 and all(a[0] not in ("r", "e", "edot") for _, t in terms for a in t)
    assert expand_terms(sp.MatPow(D, 2)) is None  # not a product of base symbols: decided by its value


def test_random_steps_are_never_proved_unless_they_hold():
    """Seeded fuzz: random sums of u^T M v and M v over the error coordinates (kept as written and expanded)
    and the robot's matrices; each claim compares a sum with a random edit of it."""
    import random

    from lyapkit.derivation.symbols import qddot, rdot

    loop = close_loop(lk.load_robot("planar2"), "li-slotine", {"Kd": "50", "Lambda": "5"})
    be = loop.backend(())
    law = loop.controller.law
    rng = random.Random(7)
    vecs = [r, e, edot, qdot, rdot, qdot_d, qddot, q]
    mats = [D, C, Ddot, B, Kd, Lam, C.T, D * Lam, Lam * C, Ddot - 2 * C, C + C.T]

    def form(scalar):
        u, v, M = rng.choice(vecs), rng.choice(vecs), rng.choice(mats)
        k = sp.Rational(rng.choice([1, -1, 2, sp.Rational(1, 2)]))
        return k * (u.T * M * v if scalar else M * v)

    held = 0
    for trial in range(240):
        scalar = trial % 3 != 0
        terms = [form(scalar) for _ in range(rng.randint(1, 4))]
        a = sp.MatAdd(*terms) if len(terms) > 1 else terms[0]
        edits = [terms[1:] + [form(scalar)], terms + [form(scalar)], [2 * t for t in terms], terms[::-1]]
        b_terms = rng.choice(edits) or [form(scalar)]
        b = sp.MatAdd(*b_terms) if len(b_terms) > 1 else b_terms[0]
        st, prev = Step(b, "fuzz"), Step(a, "given", kind="given")
        proved = _proved(st, prev, be, law)
        assert not (proved and not _expanded_zero(st, prev, be, law)), (a, b)
        held += proved
    assert held >= 20  # the reordered sums (terms[::-1]) are proved by groups
