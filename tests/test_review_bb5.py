"""Adversarial review of bb5 (tagged leaves, progressive control-point factorisation): holes found.

Each test here FAILS on 0313cba: it shows a stored bound that is false being accepted by the recheck
(:func:`lyapkit.certify.bounds.reverify_bounds`, which both the cached ``lyapkit verify`` and
``lyapkit recheck`` use) or by the search.
"""

from __future__ import annotations

import flint
import sympy as sp

import lyapkit as lk
from lyapkit.certify.bounds import check_inertia_partition, reverify_bounds

SUBNORMAL_P6 = """
name = "p6tiny"
convention = "standard"
gravity = [0, 0, "-g"]
[params]
mA = "1 + 242/10**326"
mB = "1"
g = "981/100"
""" + "".join(f"""
[[joint]]
type = "prismatic"
mass = {'"mA - mB"' if i == 5 else 0}
limits = [0, 1]
""" for i in range(6))


def test_a_subnormal_inertia_matrix_does_not_certify_a_false_d_max(tmp_path):
    """Hole: the float error bounds ignore underflow, and the Jacobi scaling hides it.

    Six parallel prismatic joints, only the last link massive, of mass mA - mB = 2.42e-324 (every
    parameter is in lyapkit's range [1e-15, 1e15]; their difference is not checked): D = m ones(6), constant,
    with lambda_max = 6 m = 1.452e-323 exactly. Every entry m is below half the smallest subnormal, so the
    compiled coefficient (``int(p) / int(q)`` in :class:`~lyapkit.certify.polyeval.PolyArray`) is 0.0 and its
    error bound (gamma * sum |c| |x|, relative) is 0.0 as well: the Taylor test sees D(c) = 0 exactly. Its
    Jacobi scaling (S = 1e150 for a zero diagonal, :meth:`InertiaEnclosure.test`) turns d_max I - D(c) =
    1e-323 I into 1e-23 I, far above the pivot floor 1e-280 and the margin, so the leaf '.' proves
    D(q) <= 1.28e-323 I, which is false. The recheck (and so a cache file or a certificate) accepts it.

    The same holds for any matrix the machinery bounds (dg/dq, M(x)) whose entries underflow; with
    physical parameters it cannot happen, but a certifier must refuse it (e.g. refuse coefficients below
    the normal range, or add the absolute rounding 2^-1074 per operation to the error bounds)."""
    path = tmp_path / "p6tiny.toml"
    path.write_text(SUBNORMAL_P6)
    robot = lk.load_robot(str(path))
    D = sp.Matrix(robot.D).subs(robot.params)
    lam_max = max(D.eigenvals())
    d_max = flint.fmpq(128, 10 ** 325)  # 1.28e-323
    assert lam_max == sp.Rational(1452, 10 ** 326) and lam_max > sp.Rational(128, 10 ** 325)  # the claim is false
    ok, detail = check_inertia_partition(robot, 0, d_max, "|.")
    assert not ok, f"a false d_max = 1.28e-323 < lambda_max = 1.452e-323 re-verified: {detail}"
    ok, detail, _ = reverify_bounds(robot, {"d_min": "0", "d_max": str(d_max), "partition": "|."})
    assert not ok, detail


def test_a_forged_cache_entry_with_a_false_d_max_of_a_subnormal_robot_is_refused(tmp_path, monkeypatch):
    """The same hole end to end: ``cached_inertia_bounds`` (what ``lyapkit verify`` uses) takes a cache file
    whose d_max = 1.28e-323 is below the true lambda_max = 1.452e-323 of the robot above: it re-verifies the
    edited entry (``cached`` True) and returns the false bound."""
    import json

    from lyapkit.certify import verify as V

    monkeypatch.setenv("LYAPKIT_CACHE_DIR", str(tmp_path / "cache"))
    path = tmp_path / "p6tiny.toml"
    path.write_text(SUBNORMAL_P6)
    robot = lk.load_robot(str(path))
    honest = V.cached_inertia_bounds(robot)
    assert honest["cached"] is False
    (entry,) = (tmp_path / "cache").glob("inertia-*.json")
    data = json.loads(entry.read_text())
    data["d_max"] = str(flint.fmpq(128, 10 ** 325))
    data["partition"] = data["partition"].split("|")[0] + "|."
    entry.write_text(json.dumps(data))
    got = V.cached_inertia_bounds(robot)
    lam_max = flint.fmpq(1452, 10 ** 326)
    assert not (got["cached"] and got["d_max"] < lam_max), \
        f"the cache gave d_max = {got['d_max']} < lambda_max = 1.452e-323 as re-verified"


SUBNORMAL_P10 = """
name = "p10tiny"
convention = "standard"
gravity = [0, 0, "-g"]
[params]
mA = "1 + 320648/10**328"
mB = "1"
g = "981/100"
""" + "".join(f"""
[[joint]]
type = "prismatic"
mass = {'"mA - mB"' if i == 9 else 0}
limits = [0, 1]
""" for i in range(10))


def test_the_search_does_not_certify_a_false_d_max_for_a_subnormal_inertia_matrix(tmp_path):
    """The same hole without any forged record: the search of ``inertia_bounds`` (a fresh ``lyapkit verify``)
    itself certifies a false d_max.

    Ten parallel prismatic joints, the last link of mass m = mA - mB = 6.49 * 2^-1074: D = m ones(10),
    lambda_max = 10 m = 64.9 * 2^-1074 exactly. The compiled entries are fl(m) = 6 * 2^-1074 (a relative
    error of 8 %, with an error bound of 0: gamma * |m| underflows), so the spectrum seen is 60 * 2^-1074,
    the first target (5 % above it, itself rounded in subnormal floats) is 63 * 2^-1074, and the Taylor test
    of the single leaf proves it after the Jacobi scaling: d_max = 3.11e-322 < lambda_max = 3.21e-322."""
    from lyapkit.certify.bounds import inertia_bounds

    path = tmp_path / "p10tiny.toml"
    path.write_text(SUBNORMAL_P10)
    robot = lk.load_robot(str(path))
    D = sp.Matrix(robot.D).subs(robot.params)
    lam_max = max(D.eigenvals())
    assert D == sp.ones(10, 10) * D[0, 0] and lam_max == 10 * D[0, 0]
    b = inertia_bounds(robot)
    assert b["d_max"] >= flint.fmpq(int(lam_max.p), int(lam_max.q)), \
        f"certified d_max = {float(b['d_max']):.4g} < lambda_max = {float(lam_max):.4g} (partition {b['partition']!r})"
