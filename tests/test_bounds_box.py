"""Spectrum bounds proved on a sub-box of the configuration space (revolute ranges included)."""

from fractions import Fraction as F

import numpy as np
import pytest

import lyapkit as lk
from lyapkit.certify.bounds import check_spectrum_partition, spectrum_bounds
from lyapkit.certify.enclosure import InertiaEnclosure, dyadic_interval
from lyapkit.errors import ModelError


def test_dyadic_interval_contains_the_interval():
    for lo, hi in [(F(-1, 10), F(1, 10)), (F(1, 3), F(7, 5)), (F(-7), F(-6, 7)), (F(0), F(1, 10**6))]:
        c, h = dyadic_interval(lo, hi)
        assert c - h <= lo and hi <= c + h
        assert float(c) == c and float(h) == h


def test_bounds_on_a_box_hold_in_it_and_not_outside():
    robot = lk.load_robot("planar2")
    box = {1: (F(1), F(2))}  # q2 in [1, 2] rad: D is far from its singular-most pose q2 = 0
    enc = InertiaEnclosure(robot, box=box)
    b = spectrum_bounds(enc)
    assert "q2 in [1, 2]" in b["domain"]
    full = spectrum_bounds(InertiaEnclosure(robot))
    assert float(b["d_min"]) > 1.5 * float(full["d_min"])  # the box helps
    rng = np.random.default_rng(3)
    for q2 in rng.uniform(1.0, 2.0, 2000):
        ev = np.linalg.eigvalsh(robot.evaluate([0.3, float(q2)])["D"])
        assert float(b["d_min"]) <= ev[0] and ev[-1] <= float(b["d_max"])
    ok, _ = check_spectrum_partition(enc, b["d_min"], b["d_max"], b["partition"])
    assert ok
    # the same claim on the whole torus is false (q2 = 0 has a smaller eigenvalue): the recheck refuses it
    ok, why = check_spectrum_partition(InertiaEnclosure(robot), b["d_min"], b["d_max"], b["partition"])
    assert not ok and "does not prove" in why


def test_a_box_needs_lower_below_upper():
    robot = lk.load_robot("planar2")
    with pytest.raises(ModelError, match="lower < upper"):
        InertiaEnclosure(robot, box={1: (F(1), F(1))})
