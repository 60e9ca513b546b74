"""lyapkit.exact: the one rational converter and the one LDL^T kernel."""

from __future__ import annotations

import itertools
import random
from fractions import Fraction

import flint
import numpy as np
import pytest
import sympy as sp

from lyapkit import certify
from lyapkit.errors import InputError, ModelError
from lyapkit.exact import factor, is_pd_exact, is_psd_exact, ldl, ldl_psd, quad, rational_matrix, to_fmpq


def _det(A):
    return sp.Matrix([[sp.Rational(int(x.p), int(x.q)) for x in r] for r in A]).det()


def _pd_by_minors(A):
    """Sylvester: all leading principal minors > 0."""
    return all(_det([r[:k] for r in A[:k]]) > 0 for k in range(1, len(A) + 1))


def _psd_by_minors(A):
    """All principal minors >= 0."""
    n = len(A)
    return all(_det([[A[i][j] for j in S] for i in S]) >= 0
               for k in range(1, n + 1) for S in itertools.combinations(range(n), k))


@pytest.mark.parametrize("x, want", [
    (3, "3"), (np.int64(-2), "-2"), (0.5, "1/2"), (np.float64(0.25), "1/4"), ("1/3", "1/3"), (" 2 ", "2"),
    (Fraction(5, 7), "5/7"), (flint.fmpq(1, 9), "1/9"), (flint.fmpz(4), "4"), (sp.Rational(-3, 4), "-3/4"),
    (sp.Float(0.5), "1/2"), (0.1, str(Fraction(0.1))),
])
def test_to_fmpq_is_exact(x, want):
    assert str(to_fmpq(x)) == want


@pytest.mark.parametrize("x, match", [
    (True, "expected a number"), (float("inf"), "entry inf is not finite"), ("x", "'x' is not a rational number"),
    (sp.sqrt(2), "expected an exact rational"), (sp.Symbol("k"), "expected an exact rational"), (1j, "expected a rational number"),
])
def test_to_fmpq_refuses_with_the_field_name(x, match):
    with pytest.raises(InputError, match=f"^--gain Kd: {match}"):
        to_fmpq(x, "--gain Kd")


def test_to_fmpq_error_type_is_the_callers():
    with pytest.raises(ModelError, match="exact rational"):
        to_fmpq(sp.pi, error=ModelError)


def test_public_names_are_the_kernel():
    assert certify.ldl is ldl and certify.ldl_psd is ldl_psd and certify.is_psd_exact is is_psd_exact
    assert certify.LDLResult is ldl([[1]]).__class__ and certify.PSDResult is ldl_psd([[1]]).__class__


def test_pd_and_psd_agree_with_minors_and_witnesses_refute():
    rng = random.Random(7)
    for _ in range(300):
        n = rng.randint(1, 4)
        r = rng.randint(0, n)  # rank r Gram matrix, sometimes shifted to be indefinite
        B = [[Fraction(rng.randint(-3, 3)) for _ in range(n)] for _ in range(r)]
        M = [[sum((B[k][i] * B[k][j] for k in range(r)), Fraction(0)) for j in range(n)] for i in range(n)]
        if rng.random() < 0.3:
            i = rng.randrange(n)
            M[i][i] -= rng.randint(0, 2)
        A = rational_matrix(M)
        pd, psd = ldl(M), ldl_psd(M)
        assert pd.positive_definite == _pd_by_minors(A) == is_pd_exact(M)
        assert psd.psd == _psd_by_minors(A) == is_psd_exact(M)
        if not pd.positive_definite:
            assert quad(A, pd.witness) == pd.pivots[pd.failing_index] <= 0
        if not psd.psd:
            assert quad(A, psd.witness) < 0


def test_factor_reads_the_lower_triangle_and_leaves_its_input():
    A = rational_matrix([[4, 2], [2, 3]])
    before = [r[:] for r in A]
    holds, d, L, k, z = factor(A)
    assert holds and [str(p) for p in d] == ["4", "2"] and str(L[1][0]) == "1/2" and k is None
    assert A == before


@pytest.mark.parametrize("M, match", [([[1, 2], [3, 4]], "not symmetric"), ([[1, 2]], "square")])
def test_ldl_refuses_non_symmetric(M, match):
    with pytest.raises(InputError, match=match):
        ldl(M)


@pytest.mark.parametrize("text", ["1e1000000000", "1E-99999999", "2.5e+4301", "1e" + "9" * 40])
def test_a_number_with_a_huge_exponent_is_refused_at_once(text):
    """Fraction('1e1000000000') builds a billion-digit power of ten (a hang); to_fmpq refuses exponents beyond
    MAX_EXPONENT before, with an error naming the field."""
    import time
    from decimal import Decimal

    t = time.perf_counter()
    with pytest.raises(InputError, match="mass: .* exponent beyond"):
        to_fmpq(text, "mass")
    if len(text) < 20:  # Decimal itself refuses a 40-digit exponent
        with pytest.raises(InputError, match="exponent beyond"):
            to_fmpq(Decimal(text))
    assert time.perf_counter() - t < 1
    assert to_fmpq("1e4300") == flint.fmpq(10) ** 4300 and to_fmpq("2.5e-3") == flint.fmpq(1, 400)
