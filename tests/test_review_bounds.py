"""Review of the certified D(q) bounds (bb4): attempts to make ``inertia_bounds`` / ``check_inertia_partition`` lie.

Holes (tests that fail on the reviewed code):

* the box partition does not cover the configuration box in exact arithmetic: children centres c +- h/2
  are rounded, leaving slivers between siblings (``test_partition_leaves_cover_the_box_exactly``);
* the prismatic root box does not contain the exact limits when they are not floats and the range is narrow
  (``test_prismatic_root_contains_the_exact_limits``);
* stored bounds outside the float range make the re-verification crash (OverflowError) instead of
  refusing, so a tampered cache entry or certificate kills ``lyapkit verify`` / ``lyapkit recheck``
  (``test_out_of_range_stored_bounds_are_refused_not_a_crash``, ``test_tampered_cache_entry_out_of_float_range_is_recomputed``);
* a stored split string of millions of letters is decoded box by box before it is found malformed
  (``test_malformed_long_partition_is_refused_before_decoding``).

The rest are regressions of what held: ground truth by sampling, tampering refused, a sabotaged enclosure's
proof refused by the honest one, the polynomial error bound against exact evaluation, determinism.
"""

from __future__ import annotations

import json
import math
import subprocess
import sys
import time
from fractions import Fraction

import flint
import numpy as np
import pytest
import sympy as sp

import lyapkit as lk
import lyapkit.certify.enclosure as E
from lyapkit.certify.bounds import check_inertia_partition, decode_partition, inertia_bounds, reverify_bounds
from lyapkit.certify.enclosure import enclosure
from lyapkit.certify.polyeval import PolyArray

PI_LO = Fraction(math.pi)  # float pi < pi
PI_HI = Fraction(math.nextafter(math.pi, math.inf))  # > pi

RP = """name = "rpx"
convention = "standard"
gravity = [0, 0, "-g"]
[params]
g = 9.81
[[joint]]
type = "revolute"
alpha = "pi/2"
mass = 1
com = [0, 0, 0.25]
inertia = [0.02, 0.02, 0]
[[joint]]
type = "prismatic"
mass = 1
com = [0, 0, 0]
inertia = [0.05, 0.05, 0]
limits = LIMITS
"""


def _rp(tmp_path, limits):
    p = tmp_path / "rpx.toml"
    p.write_text(RP.replace("LIMITS", limits))
    return lk.load_robot(str(p))


def _eigs(robot, Q):
    f = sp.lambdify(robot.q, robot.D.subs(robot.params), "numpy")
    return np.array([np.linalg.eigvalsh(np.array(f(*q), dtype=float)) for q in Q])


def _leaf_intervals(enc, tree):
    """Exact real intervals [c - h, c + h] of the leaves (one dim)."""
    (C, H, _), why = decode_partition(enc, tree)
    assert why is None
    return sorted((Fraction(c) - Fraction(h), Fraction(c) + Fraction(h)) for c, h in zip(C[:, 0], H[:, 0]))


def _uncovered(intervals, lo, hi):
    """Points of [lo, hi] in no interval (as (a, b) open gaps), exact."""
    gaps, reach = [], lo
    for a, b in intervals:
        if a > reach:
            gaps.append((reach, a))
        reach = max(reach, b)
    if reach < hi:
        gaps.append((reach, hi))
    return gaps


# -- holes ----------------------------------------------------------------------------------------

def test_partition_leaves_cover_the_box_exactly():
    """HOLE: a split of [c - h, c + h] makes children centred at fl(c -+ h/2) with half-width h/2; the centres
    are rounded (e.g. 3h/4 for h = nextafter(pi) needs 55 bits), so the left child can end below the right
    child's start: a sliver of q2 near -pi/2 (~1e-16 wide) lies in no leaf of the planar2 d_min partition that
    check_inertia_partition accepts. The theorem 'for every q' is then not what was proved (only continuity and
    the 1e-12 margins save it). Fix: one shared split rule for _search and _decode that covers the parent
    exactly, e.g. h2 = nextafter(h/2 + ulp(c2)) (children overlap), or a dyadic root (revolute h = 4) so that
    every centre is exact."""
    r = lk.load_robot("planar2")
    enc = enclosure(r)
    assert enc.dims == [1]
    for tree in ("aa...", inertia_bounds(r)["partition"].split("|")[0]):
        gaps = _uncovered(_leaf_intervals(enc, tree), -PI_HI, PI_HI)
        assert not gaps, f"{tree}: q2 in {[(float(a), float(b - a)) for a, b in gaps[:3]]} (start, width) in no leaf"


@pytest.mark.parametrize("limits", ['["1/10", "1000001/10000000"]', '["1/3", "1/3 + 1/10**20"]'])
def test_prismatic_root_contains_the_exact_limits(tmp_path, limits):
    """HOLE: root() widens the prismatic interval by 4 ulps of the half-width and 1e-12 of it, but the error
    of float(lo), float(hi) is an ulp of |lo|, |hi|: for limits [1/10, 1000001/10^7] the root box starts
    5.5e-18 above 1/10, and for [1/3, 1/3 + 10^-20] (float(lo) == float(hi)) it is [f - 1e-300, f + 1e-300]
    around f = float(1/3) != 1/3: it contains no point of the joint range at all, yet the bounds are
    certified 'for q2 in [1/3, 1/3 + 1e-20]'. Fix: round each limit outwards exactly (compare float(lo)
    with the exact lo, nextafter when it is above; likewise hi), then mid/half with upward rounding."""
    r = _rp(tmp_path, limits)
    enc = enclosure(r)
    c, h = enc.root()
    a = enc.dims.index(1)
    lo, hi = (sp.sympify(v) for v in r.chain.bodies[1].limits)
    box_lo = sp.Rational(Fraction(c[a]) - Fraction(h[a]))  # the real interval [c - h, c + h] the tests cover
    box_hi = sp.Rational(Fraction(c[a]) + Fraction(h[a]))
    assert bool(box_lo <= lo), f"root box starts {float(sp.N(box_lo - lo, 30)):.3g} above the lower limit {lo}"
    assert bool(box_hi >= hi), f"root box ends {float(sp.N(hi - box_hi, 30)):.3g} below the upper limit {hi}"


PLANAR2_LO = "aaa..a+a+a+a+a..aaaaaa..++++a.."  # leaf tags: . Taylor, + vertex test
PLANAR2_HI = "aa.a.a.a..aaaa....."


@pytest.mark.parametrize("data", [
    {"d_min": "656163/10000000", "d_max": str(10**400), "partition": PLANAR2_LO + "|" + PLANAR2_HI},
    {"d_min": str(-10**400), "d_max": "148153/50000", "partition": PLANAR2_LO + "|" + PLANAR2_HI},
    {"d_min": str(10**400), "d_max": "148153/50000", "partition": PLANAR2_LO + "|" + PLANAR2_HI},
    {"d_min": "1/" + str(10**400), "d_max": "148153/50000", "partition": PLANAR2_LO + "|" + PLANAR2_HI},
])
def test_out_of_range_stored_bounds_are_refused_not_a_crash(data):
    """HOLE (robustness of the re-verification): a stored d_min/d_max beyond the float range (a tampered cache
    entry or certificate) makes _float_bound -> float(fmpq) raise OverflowError, which reverify_bounds does not
    catch: `lyapkit verify` and `lyapkit recheck FILE` die with a traceback instead of refusing the entry.
    Fix: catch OverflowError in reverify_bounds (or refuse |d| > 1e300 up front / saturate in _float_bound);
    the detail formatting (float(d)) needs the same care."""
    r = lk.load_robot("planar2")
    ok, detail, _ = reverify_bounds(r, data)  # must not raise
    if ok:  # only a true bound may be accepted
        assert float(flint.fmpq(data["d_min"])) <= 0.0662791 and float(flint.fmpq(data["d_max"])) >= 2.93372


def test_tampered_cache_entry_out_of_float_range_is_recomputed(tmp_path, monkeypatch):
    """HOLE: the cache is documented as never trusted, refused with a warning and recomputed when it does not
    verify; an entry edited to d_max = 10^400 instead crashes cached_inertia_bounds (OverflowError)."""
    from lyapkit.certify.verify import cached_inertia_bounds

    monkeypatch.setenv("LYAPKIT_CACHE_DIR", str(tmp_path))
    r = lk.load_robot("planar2")
    first = cached_inertia_bounds(r)
    (path,) = tmp_path.glob("inertia-*.json")
    data = json.loads(path.read_text())
    data["d_max"] = str(10**400)
    path.write_text(json.dumps(data))
    again = cached_inertia_bounds(r)  # must not raise
    assert again["d_max"] == first["d_max"] or float(again["d_max"]) >= 2.93372


def test_malformed_long_partition_is_refused_before_decoding():
    """HOLE (denial of service): _decode walks the whole string, pushing two numpy boxes per letter, before it
    finds that 'a' * N + '.' is not a tree: 10^6 letters take ~2 s and ~0.5 GB, so a certificate or cache entry
    with a 20 MB partition string exhausts memory in `lyapkit recheck`. A binary tree has exactly
    len(tree) == 2 * leaves - 1; check that (and the leaf count) before decoding."""
    enc = enclosure(lk.load_robot("planar2"))
    t = time.perf_counter()
    boxes, why = decode_partition(enc, "a" * 1_500_000 + ".")
    assert boxes is None and why
    assert time.perf_counter() - t < 0.5, f"{time.perf_counter() - t:.2f} s to refuse a malformed partition"


# -- what held (regressions) ----------------------------------------------------------------------

@pytest.mark.parametrize("name", ["planar2", "rp", "one-dof"])
def test_bounds_hold_against_dense_sampling(name):
    """Certified bounds vs an independent evaluation (sympy lambdify of robot.D) at 20000 random
    configurations plus the prismatic corners."""
    r = lk.load_robot(name)
    b = inertia_bounds(r)
    rng = np.random.default_rng(3)
    cols = []
    for body in r.chain.bodies:
        if body.kind == "revolute":
            cols.append(rng.uniform(-np.pi, np.pi, 20000))
        else:
            lo, hi = float(body.limits[0]), float(body.limits[1])
            cols.append(np.concatenate([rng.uniform(lo, hi, 19998), [lo, hi]]))
    D = r.D.subs(r.params)
    M = np.empty((20000, r.n, r.n))
    for i in range(r.n):
        for j in range(r.n):
            M[:, i, j] = np.broadcast_to(np.asarray(sp.lambdify(r.q, D[i, j], "numpy")(*cols), float), 20000)
    ev = np.linalg.eigvalsh(M)
    dmin, dmax = float(b["d_min"]), float(b["d_max"])
    assert ev[:, 0].min() >= dmin - 1e-12 * abs(dmin)
    assert ev[:, -1].max() <= dmax + 1e-12 * abs(dmax)


def test_odd_robot_prismatic_long_asymmetric_limits(tmp_path):
    """RP arm with a prismatic joint on [-5, 7] (not symmetric, scaled by 8): sound and the partition re-verifies."""
    r = _rp(tmp_path, "[-5, 7]")
    b = inertia_bounds(r)
    q = np.linspace(-5, 7, 2001)
    ev = _eigs(r, [(0.0, x) for x in q])
    assert ev[:, 0].min() >= float(b["d_min"]) and ev[:, -1].max() <= float(b["d_max"])
    assert check_inertia_partition(r, b["d_min"], b["d_max"], b["partition"])[0]


def test_enclosure_test_never_accepts_a_bound_violated_inside_the_box():
    """enc.test on random boxes (widths 1e-9 to the whole circle) of planar3 never proves D > d with d above an
    eigenvalue sampled in the box (nor D < d below one), even 1e-13 relative beyond it."""
    r = lk.load_robot("planar3")
    enc = enclosure(r)
    c0, h0 = enc.root()
    f = sp.lambdify(r.q, r.D.subs(r.params), "numpy")
    rng = np.random.default_rng(7)
    for _ in range(40):
        H = h0 * rng.uniform(0.1, 1, len(enc.dims)) * 10 ** rng.uniform(-9, 0)
        C = rng.uniform(c0 - h0 + H, c0 + h0 - H)
        P = np.vstack([rng.uniform(C - H, C + H, size=(20, len(enc.dims))),
                       C + (np.array(list(np.ndindex(*(2,) * len(enc.dims)))) * 2 - 1) * H])
        Q = np.zeros((len(P), r.n))
        Q[:, enc.dims] = P
        ev = np.array([np.linalg.eigvalsh(np.array(f(*q), float)) for q in Q])
        for rel in (1e-13, 1e-9, 1e-5):
            assert not enc.test(C[None], H[None], ev[:, 0].min() * (1 + rel), False)[0][0]
            assert not enc.test(C[None], H[None], ev[:, -1].max() * (1 - rel), True)[0][0]


@pytest.mark.parametrize("change", [
    {"d_min": "7/100"},  # above the true minimum 0.0662791
    {"d_max": "29/10"},  # below the true maximum 2.93372
    {"d_min": "6627912215956219/100000000000000000"},  # the true minimum itself (to 1e-16)
    {"partition": "a..|" + PLANAR2_HI},  # a lower tree too coarse to prove d_min (two half circles)
    {"partition": PLANAR2_LO + "|."},  # an upper tree too coarse to prove d_max (the whole circle)
    {"partition": PLANAR2_LO.replace("a", "b") + "|" + PLANAR2_HI},  # a dim D does not depend on
    {"partition": PLANAR2_LO[:-1] + "|" + PLANAR2_HI},  # does not cover
    {"partition": PLANAR2_LO + ".|" + PLANAR2_HI},  # extra entries
    {"partition": "|" + PLANAR2_HI, "d_min": "1/10"},  # claimed by structure, structure gives 0
    {"partition": PLANAR2_LO + "|", "d_max": "2"},  # claimed by structure, trace bound is 3
    {"partition": PLANAR2_LO},  # no '|'
    {"d_min": "0.07"},  # not a rational string
])
def test_tampered_planar2_bounds_are_refused(change):
    r = lk.load_robot("planar2")
    data = {"d_min": "656163/10000000", "d_max": "148153/50000", "partition": PLANAR2_LO + "|" + PLANAR2_HI}
    assert reverify_bounds(r, data)[0]
    data.update(change)
    assert not reverify_bounds(r, data)[0]


def test_sabotaged_enclosure_proof_is_refused_by_the_honest_one(monkeypatch):
    """With the gradients and the remainder zeroed in _matrices, the enclosure 'proves' d_min = 0.07 on two
    boxes (false: lambda_min(D(q2 = 0)) = 0.0662791); the honest enclosure must refuse that partition."""
    r = lk.load_robot("planar2")
    orig = E.InertiaEnclosure._matrices

    def sabotaged(self, C, H):
        A0, E0, G, EG, Rem, Hk = orig(self, C, H)
        return A0, E0, G * 0, EG * 0, Rem * 0, Hk

    E._ENCLOSURES.clear()
    monkeypatch.setattr(E.InertiaEnclosure, "_matrices", sabotaged)
    assert check_inertia_partition(r, flint.fmpq(7, 100), flint.fmpq(3), "a..|")[0]
    monkeypatch.setattr(E.InertiaEnclosure, "_matrices", orig)
    E._ENCLOSURES.clear()
    assert not check_inertia_partition(r, flint.fmpq(7, 100), flint.fmpq(3), "a..|")[0]
    assert _eigs(r, [(0.0, 0.0)])[0, 0] < 0.07


def test_polyeval_error_bound_holds_against_exact_evaluation():
    """PolyArray.evaluate's bound covers the true error (exact fmpq evaluation at the same floats, and at exact
    inputs within r) for polynomials with heavy cancellation, large coefficients and degree 40."""
    ctx = flint.fmpq_mpoly_ctx.get(("x", "y", "z"), "lex")
    x, y, z = ctx.gens()
    polys = [(x - y) ** 9, (x + y + z) ** 8 - (x + y) ** 8, flint.fmpq(10**15) * (x * y - z) + flint.fmpq(1, 3) * x ** 7,
             flint.fmpq(1, 3) * (x ** 40 - y ** 40)]
    pa = PolyArray(polys, 3)
    rng = np.random.default_rng(0)
    X = rng.uniform(-1, 1, (60, 3))
    X[:30, 1] = X[:30, 0] + rng.uniform(-1e-8, 1e-8, 30)
    r = 1e-10
    Xe = np.clip(X + rng.uniform(-r, r, X.shape), -1 - r, 1 + r)
    for R, pts in ((0.0, X), (r, Xe)):
        vals, errs = pa.evaluate(X, R)
        for b in range(len(X)):
            q = [flint.fmpq(*float(v).as_integer_ratio()) for v in pts[b]]
            for k, p in enumerate(polys):
                err = abs(flint.fmpq(*float(vals[b, k]).as_integer_ratio()) - p(*q))
                assert float(err) <= errs[b, k]


def test_revolute_root_covers_a_full_period():
    enc = enclosure(lk.load_robot("planar2"))
    c, h = enc.root()
    assert c[0] == 0.0 and Fraction(h[0]) > Fraction(sp.Rational(sp.N(sp.pi, 40)))  # a full period, dyadic


def test_same_robot_gives_identical_bounds_in_a_new_process():
    code = ("import lyapkit as lk; from lyapkit.certify.bounds import inertia_bounds; "
            "b = inertia_bounds(lk.load_robot('planar2')); print(b['d_min'], b['d_max'], b['partition'])")
    outs = {subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
            for _ in range(2)}
    E._ENCLOSURES.clear()
    b = inertia_bounds(lk.load_robot("planar2"))
    assert outs == {f"{b['d_min']} {b['d_max']} {b['partition']}\n"}


def test_urdf_bounds_hold_against_pinocchio_crba():
    """example-robot-data's double pendulum: the certified bounds contain every eigenvalue of Pinocchio's
    CRBA mass matrix (an independent implementation) at 5000 random configurations."""
    pin = pytest.importorskip("pinocchio")
    from conftest import robots_dir

    base = robots_dir()
    if base is None:
        pytest.skip("example-robot-data not installed")
    path = str(base / "double_pendulum_description" / "urdf" / "double_pendulum.urdf")
    r = lk.load_robot(path)
    b = inertia_bounds(r)
    model = pin.buildModelFromUrdf(path)
    data = model.createData()
    rng = np.random.default_rng(1)
    lo, hi = math.inf, -math.inf
    for q in rng.uniform(-np.pi, np.pi, size=(5000, model.nq)):
        M = pin.crba(model, data, q)
        ev = np.linalg.eigvalsh(np.triu(M) + np.triu(M, 1).T)
        lo, hi = min(lo, ev[0]), max(hi, ev[-1])
    assert float(b["d_min"]) <= lo and hi <= float(b["d_max"])
