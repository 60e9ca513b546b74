"""Adversarial review of the prismatic split of k_g and k_c (lyapkit.certify.norms.prismatic_parts): limits that
do not contain 0 (A is taken at p = 0, outside them), a prismatic joint mid-chain with a body beyond it, edited
cache entries of the split's enclosures, and a first run against a cached one."""

from __future__ import annotations

import glob
import os

import pytest
import sympy as sp

from lyapkit.certify import norms as N
from lyapkit.dynamics import derive_dynamics
from lyapkit.models.dh import DHRow, chain_from_dh
from conftest import states_within_limits
from test_kinetic_tips import _link
from test_prismatic_split import _kg_seen

R_ = sp.Rational


def _arm(name, limits, tip_mass=R_(1, 2000), middle=False):
    """Two revolute links and a light prismatic joint (limits ``limits``), at the tip or (``middle``) before a
    light revolute link; gravity along x, so every revolute joint feels it."""
    m = sp.nsimplify(tip_mass)
    pris = DHRow(kind="prismatic", mass=m, com=sp.Matrix([0, 0, R_(1, 5)]), inertia=sp.diag(*[m / 50] * 3),
                 limits=tuple(sp.nsimplify(x) for x in limits))
    rows = [_link(0, 3, [R_(1, 10)] * 3), _link(1, 2, [R_(1, 20), R_(1, 6), R_(1, 6)]), pris]
    if middle:
        rows.append(DHRow(a=R_(1, 10), alpha=sp.pi / 2, mass=R_(1, 1000), com=sp.Matrix([-R_(1, 20), 0, 0]),
                          inertia=sp.diag(*[R_(1, 100000)] * 3)))
    return derive_dynamics(chain_from_dh(name, rows, gravity=sp.Matrix([R_(-981, 100), 0, 0])))


@pytest.mark.parametrize("limits, middle", [((5, R_(51, 10)), False), ((-1, R_(-1, 2)), True)])
def test_split_bounds_hold_where_the_limits_exclude_zero(limits, middle, tmp_path, monkeypatch):
    monkeypatch.setenv("LYAPKIT_CACHE_DIR", str(tmp_path))
    robot = _arm("review_offset", limits, middle=middle)
    b = N.gravity_gradient_bounds(robot)
    assert b["k_g_split"] is not None and b["k_g_split_small"]  # the split alone decides: no whole-matrix search
    kg, where, how = N.gravity_gradient_proof(robot)
    assert kg == b["k_g_split"] and "prismatic joints at 0" in how and str(limits[0]) in where
    kc, _ = N.coriolis_k(robot)
    assert N._split_coriolis(robot, None) is not None
    Q, rng = states_within_limits(robot, 3000, 11)
    assert float(kg) >= _kg_seen(robot, Q) * (1 - 1e-6)
    assert float(kc) >= N.coriolis_seen(robot, Q, rng.normal(size=Q.shape), rng) * (1 - 1e-9)


def test_swapped_cache_entries_of_the_split_and_the_whole_matrix_are_refused(tmp_path, monkeypatch, capsys):
    """The split's enclosures have their own cache files; a whole matrix's partition written into the split's
    file (and the split's into the whole's) is refused and recomputed, to the same bounds."""
    monkeypatch.setenv("LYAPKIT_CACHE_DIR", str(tmp_path))
    first = _arm("review_swap", (-2, -1), tip_mass=1)
    want = (N.gravity_gradient_proof(first)[0], N.coriolis_k(first)[0])
    files = {os.path.basename(p): p for p in glob.glob(str(tmp_path / "norm-*.json"))}
    assert len(files) == 4  # k_g and k_c, each of the whole matrix and of the split
    for kind in ("k_g", "k_c"):
        a, b = sorted(p for name, p in files.items() if name.startswith(f"norm-{kind}-"))
        ta, tb = open(a).read(), open(b).read()
        open(a, "w").write(tb)
        open(b, "w").write(ta)
    capsys.readouterr()
    again = _arm("review_swap", (-2, -1), tip_mass=1)
    assert (N.gravity_gradient_proof(again)[0], N.coriolis_k(again)[0]) == want
    assert capsys.readouterr().err.count("refused") == 4


def test_the_cached_run_words_the_split_as_the_first(tmp_path, monkeypatch):
    """Was a strict xfail: the re-check judged 'complete' by the leaves' centres only and the search by every box it
    evaluated, so a cached run said 'not within 2 %' where the first said 'within 2 %'. The cache entry now names
    the box of the largest value seen (its preorder position), which the re-check evaluates too."""
    monkeypatch.setenv("LYAPKIT_CACHE_DIR", str(tmp_path))
    first = _arm("review_words", (R_(1, 5), 1))
    k1, _, how1 = N.gravity_gradient_proof(first)
    again = _arm("review_words", (R_(1, 5), 1))
    k2, _, how2 = N.gravity_gradient_proof(again)
    assert k1 == k2 and N.gravity_gradient_bounds(again)["k_g_split_cached"]
    assert ("not within" in how1) == ("not within" in how2)
