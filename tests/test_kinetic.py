"""The kinetic floor and ceiling (lyapkit.certify.kinetic): d_min I <= D(q) <= d_max I on the whole torus.

* They hold: at random configurations of a spatial 3R arm, planar2, the PUMA and the UR5 no eigenvalue of D
  is outside them (the Panda's are checked against Pinocchio's crba at 100,000 configurations in
  test_bounds_certified), and they are tight.
* Every way of making them lie fails: a higher floor, a lower ceiling, edited or truncated numbers, another
  model's certificate, a model whose D is not its chain's kinetic energy; a massless tip (D singular) gets
  no floor, a prismatic joint neither.
"""

from __future__ import annotations

import json

import flint
import numpy as np
import pytest
import sympy as sp

import lyapkit as lk
from lyapkit.certify import enclosure as E
from lyapkit.certify import kinetic as F
from lyapkit.certify.bounds import check_inertia_partition, inertia_bounds
from lyapkit.dynamics import derive_dynamics
from lyapkit.models.dh import DHRow, chain_from_dh
from conftest import real_urdf_path, with_polys

HALF = sp.Rational(1, 2)
PI2 = sp.pi / 2


def _arm(name="spatial3", tip_inertia=True, prismatic=False):
    """A spatial 3R arm (twists pi/2) with full inertias; optionally a tip without inertia or a prismatic joint."""
    def link(a, m, I):
        return DHRow(a=sp.Integer(a), alpha=PI2, mass=sp.Integer(m), com=sp.Matrix([-HALF * a, 0, 0]),
                     inertia=sp.diag(*I))
    rows = [link(0, 3, [sp.Rational(1, 10)] * 3), link(1, 2, [sp.Rational(1, 20), sp.Rational(1, 6), sp.Rational(1, 6)])]
    if prismatic:
        rows.append(DHRow(kind="prismatic", mass=sp.Integer(1), inertia=sp.diag(*[sp.Rational(1, 50)] * 3),
                          limits=(sp.Integer(-1), sp.Integer(1))))
    elif tip_inertia:
        rows.append(link(1, 1, [sp.Rational(1, 50), sp.Rational(1, 12), sp.Rational(1, 12)]))
    else:
        rows.append(DHRow(a=sp.Integer(1)))
    return derive_dynamics(chain_from_dh(name, rows, gravity=sp.Matrix([0, 0, sp.Rational(-981, 100)])))


def _set(M, i, j, v):
    M[i][j] = v
    return M


def _extremes(robot, samples, seed):
    rng = np.random.default_rng(seed)
    ev = [np.linalg.eigvalsh(np.array(robot.evaluate(q)["D"], float)) for q in rng.uniform(-np.pi, np.pi, (samples, robot.n))]
    return min(e[0] for e in ev), max(e[-1] for e in ev)


def test_floor_and_ceiling_hold_at_random_configurations_and_recheck():
    robot = _arm()
    d, text = F.kinetic_floor(robot)
    c, ctext = F.kinetic_ceiling(robot)
    assert d is not None and d > 0 and c is not None, (text, ctext)
    low, high = _extremes(robot, 3000, 1)
    assert 0.9 * low <= float(d) <= low, (float(d), low)  # sound, and not vacuous
    assert high <= float(c) <= 1.1 * high, (float(c), high)
    assert F.check_kinetic_floor(robot, d, text)[0] and F.check_kinetic_ceiling(robot, c, ctext)[0]


def test_ur5_bounds_are_its_floor_and_ceiling_within_a_tenth_of_a_percent():
    robot = lk.load_robot(str(real_urdf_path("ur5")))
    b = inertia_bounds(robot)  # no box search: both structural bounds are within every target
    assert b["partition"].startswith(F.FLOOR_TAG) and b["partition"].split("|")[1].startswith(F.CEILING_TAG)
    assert b["boxes"] == 0 and b["leaves"] == 0
    assert b["d_min_seen"] * 0.999 <= float(b["d_min"]) <= b["d_min_seen"]
    assert b["d_max_seen"] <= float(b["d_max"]) <= 1.001 * b["d_max_seen"]
    ok, detail = check_inertia_partition(robot, b["d_min"], b["d_max"], b["partition"])
    assert ok and "kinetic floor" in detail and "kinetic ceiling" in detail, detail


def test_a_higher_floor_or_a_lower_ceiling_or_edited_numbers_fail():
    robot = _arm()
    d, text = F.kinetic_floor(robot)
    c, ctext = F.kinetic_ceiling(robot)
    ok, why = F.check_kinetic_floor(robot, d * flint.fmpq(101, 100), text)
    assert not ok and "proves" in why, why
    ok, why = F.check_kinetic_ceiling(robot, c * flint.fmpq(99, 100), ctext)
    assert not ok and "proves" in why, why
    assert not F.check_kinetic_floor(robot, -d, text)[0]
    rows = text[1:].split(";")
    raised = rows[:-1] + [str(F._dyadic(2 * float(flint.fmpq(*[int(t) for t in rows[-1].split("/")]))))]
    ok, why = F.check_kinetic_floor(robot, d, F.FLOOR_TAG + ";".join(raised))  # r doubled
    assert not ok and "not positive semidefinite" in why, why
    zeroed = F.FLOOR_TAG + ";".join([",".join(["0"] * 28)] + rows[1:])
    assert not F.check_kinetic_floor(robot, d, zeroed)[0]
    nums = rows[1].split(",")
    nums[21:] = ["0"] * 7  # joint 2's G removed: its inequality no longer closes
    assert not F.check_kinetic_floor(robot, d, F.FLOOR_TAG + ";".join([rows[0], ",".join(nums)] + rows[2:]))[0]
    crow = ctext[1:].split(";")
    ok, why = F.check_kinetic_ceiling(robot, c, F.CEILING_TAG + ";".join(crow[:1] + [",".join(["0"] * 7)] + crow[2:]))
    assert not ok and "joint 2" in why, why
    for bad in (F.FLOOR_TAG + ";".join(rows[:-1]), text.replace(",", ",x", 1), text[1:], text + ";1",
                text.replace("/", "//", 1), text.replace("/", "/0*", 1), F.FLOOR_TAG + "1e100000000" + text[2:],
                text.replace("/", "/0", 1).replace("/0", "/0000", 1) + "0" * 3000):
        assert not F.check_kinetic_floor(robot, d, bad)[0], bad
    for bad in (ctext[1:], ctext + ";1", F.FLOOR_TAG + ctext[1:], ctext.replace(",", ",,", 1)):
        assert not F.check_kinetic_ceiling(robot, c, bad)[0], bad
    hi = E.enclosure(robot).hi_struct
    ok, why = check_inertia_partition(robot, d * 2, hi, text + "|")
    assert not ok and "does not re-verify" in why, why
    ok, why = check_inertia_partition(robot, 0, c / 2, "|" + ctext)
    assert not ok and "does not re-verify" in why, why
    ok, why = check_inertia_partition(robot, 0, c, "|" + text)  # a floor where the ceiling goes
    assert not ok, why


def test_another_models_certificate_does_not_verify():
    robot, other = _arm(), _arm("other")
    d, text = F.kinetic_floor(robot)
    R = other.ring
    other = with_polys(other, D_poly=lambda D: _set(D, 2, 2, R.reduce(D[2][2] - R.const(sp.Rational(1, 100)))))
    ok, why = F.kinetic_identity(other)
    assert not ok and "D[3,3]" in why, why
    ok, why = F.check_kinetic_floor(other, d, text)
    assert not ok and "does not apply" in why, why
    assert F.kinetic_floor(other)[0] is None
    enc = E.InertiaEnclosure(other)
    assert enc.lo_struct < 0  # nothing structural is known of a D that is not its chain's kinetic energy


def test_no_floor_for_a_massless_tip():
    """(A prismatic joint at the tip gets both bounds: tests/test_kinetic_tips.py.)"""
    tipless = _arm("tipless", tip_inertia=False)
    d, why = F.kinetic_floor(tipless)  # D(q) is singular: no floor exists
    assert d is None, why
    c, _ = F.kinetic_ceiling(tipless)
    assert c is not None and _extremes(tipless, 1000, 3)[1] <= float(c)


@pytest.mark.parametrize("name", ["planar2", "puma560"])
def test_builtin_models_are_their_chains_kinetic_energy_and_get_a_ceiling(name):
    robot = lk.load_robot(name)  # planar2 keeps its parameters as symbols: the bounds use their values
    ok, why = F.kinetic_identity(robot)
    assert ok, why
    c, why = F.kinetic_ceiling(robot)
    high = _extremes(robot, 500, 4)[1]
    assert c is not None and high <= float(c) <= 1.02 * high, (why, high)


def test_an_edited_cached_kinetic_certificate_is_refused_and_recomputed(tmp_path, monkeypatch, capsys):
    """verify on the UR5 stores its floor and ceiling in the disk cache; a raised d_min (or a lowered d_max) in
    the entry does not re-verify, so the entry is refused with a warning and the honest bounds are recomputed;
    the reported proof names both kinetic certificates."""
    from lyapkit.certify.verify import cached_inertia_bounds

    monkeypatch.setenv("LYAPKIT_CACHE_DIR", str(tmp_path))
    robot = lk.load_robot(str(real_urdf_path("ur5")))
    honest = cached_inertia_bounds(robot)
    assert not honest["cached"] and honest["leaves"] == 0
    (entry,) = tmp_path.glob("inertia-*.json")
    data = json.loads(entry.read_text())
    assert cached_inertia_bounds(robot)["cached"]
    for key, factor in (("d_min", flint.fmpq(1001, 1000)), ("d_max", flint.fmpq(999, 1000))):
        lied = dict(data, **{key: str(flint.fmpq(data[key]) * factor if "/" not in data[key] else
                                      flint.fmpq(*map(int, data[key].split("/"))) * factor)})
        entry.write_text(json.dumps(lied))
        again = cached_inertia_bounds(robot)
        assert not again["cached"] and again[key] == honest[key]
        assert "refused" in capsys.readouterr().err
    from lyapkit.certify.bounds import proof_text
    assert proof_text(honest["partition"]) == "the kinetic floor and the kinetic ceiling"
