"""Exact numbers beyond the float range in the bound code (the Python API; robot files refuse parameters
outside 1e-15 .. 1e15): square roots and outward rounding stay exact and on the right side, a float
enclosure that cannot hold a coefficient is refused with a ModelError, not an OverflowError."""

from __future__ import annotations

import flint
import pytest
import sympy as sp

from lyapkit.certify import norms
from lyapkit.certify.enclosure import round_outward, sqrt_up
from lyapkit.dynamics import derive_dynamics
from lyapkit.errors import ModelError
from lyapkit.models.dh import DHRow, chain_from_dh

Q = flint.fmpq
EXTREMES = [Q(10**310), Q(3 * 10**400 + 7, 11), Q(1, 10**400), Q(2, 3 * 10**310), Q(2, 3), Q(10**300), Q(1, 7)]


@pytest.mark.parametrize("x", EXTREMES, ids=range(len(EXTREMES)))
def test_sqrt_up_is_above_the_root_and_close_to_it(x):
    r = sqrt_up(x)
    assert r * r >= x and r * r <= x * (1 + Q(1, 10**8))
    assert not (r * (1 - Q(1, 10**7))) ** 2 >= x  # a root 1e-7 lower would not be above: the test can fail


@pytest.mark.parametrize("x", EXTREMES + [-x for x in EXTREMES], ids=range(2 * len(EXTREMES)))
def test_round_outward_rounds_outwards_at_any_magnitude(x):
    up, down = round_outward(x, True), round_outward(x, False)
    assert down <= x <= up
    assert up - down <= abs(x) * Q(1, 10**7)  # nine digits, one more or less beyond the float range


def _arm(mass):
    rows = [DHRow(a=sp.Integer(1), mass=mass, com=sp.Matrix([sp.Rational(-1, 2), 0, 0]), inertia=sp.diag(1, 1, 1))
            for _ in range(2)]
    return derive_dynamics(chain_from_dh("heavy", rows, gravity=sp.Matrix([0, sp.Rational(-981, 100), 0])))


def test_masses_of_1e200_get_bounds():
    """C's polynomial matrix sum_i C_i^T C_i has coefficients near 1e400: that search is refused quietly (it
    raised OverflowError). The float searches overflow (their squares pass 1e308) and bound nothing, so the
    exact coefficient sums decide: sound, and within a factor 2 of the truth, which scales with the mass (dg/dq
    exactly: 1e200 times the unit arm's 21.1051; C to within the unit inertias, near 1e200 times sqrt(3)/2)."""
    r = _arm(sp.Integer(10) ** 200)
    kg, kc = norms.gravity_gradient_k(r)[0], norms.coriolis_k(r)[0]
    assert Q(10**200) * Q(211051, 10**4) <= kg <= Q(10**200) * 2 * Q(211051, 10**4)
    assert Q(10**200) * Q(866, 1000) <= kc <= Q(10**200) * 2


def test_masses_beyond_the_float_range_are_refused_clearly():
    r = _arm(sp.Integer(10) ** 320)
    with pytest.raises(ModelError, match="beyond the float range"):
        norms.coriolis_k(r)
