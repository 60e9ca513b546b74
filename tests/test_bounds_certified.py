"""The certified D(q) bounds (bb4) against an independent oracle, under sabotage, and run twice.

* Pinocchio's ``crba`` (no code shared with lyapkit: DESIGN.md decision 8) at 100,000 random
  configurations of planar2, planar3, the PUMA 560 (built in Pinocchio from the textbook DH transforms,
  :mod:`test_oracle`), the UR5 and the Panda with its fingers fixed (read by Pinocchio from
  example-robot-data's URDFs): no eigenvalue is outside the certified [d_min, d_max].
* A sabotaged enclosure (its Taylor remainder and gradients shrunk) proves the same bounds on a coarser
  partition; the honest recheck refuses that partition.
* The same robot gives byte-identical bounds and partitions on two runs.
"""

from __future__ import annotations

import json

import flint
import numpy as np
import pytest

import lyapkit as lk
from lyapkit.certify import enclosure as enclosure_module
from lyapkit.certify.bounds import check_inertia_partition, inertia_bounds
from conftest import real_urdf_path
from test_oracle import DH_FILES, needs_pin, pin, pinocchio_from_dh

SAMPLES = 100_000


def panda7(tmp_path):
    """example-robot-data's Panda with the two finger joints made fixed (7 DOF)."""
    text = real_urdf_path("panda").read_text()
    for j in ("panda_finger_joint1", "panda_finger_joint2"):
        text = text.replace(f'<joint name="{j}" type="prismatic">', f'<joint name="{j}" type="fixed">')
    text = text.replace('<mimic joint="panda_finger_joint1"/>', "")
    path = tmp_path / "panda7.urdf"
    path.write_text(text)
    return path


def _robot_and_model(name, tmp_path):
    if name in DH_FILES:
        return lk.load_robot(name), pinocchio_from_dh(DH_FILES[name])
    path = real_urdf_path("ur5") if name == "ur5" else panda7(tmp_path)
    return lk.load_robot(str(path)), pin.buildModelFromUrdf(str(path))


@needs_pin
@pytest.mark.parametrize("name, boxes", [("planar2", None), ("planar3", None), ("puma560", None),
                                         ("ur5", 6000), ("panda7", 1000)])
def test_certified_bounds_hold_against_pinocchio(name, boxes, tmp_path):
    robot, model = _robot_and_model(name, tmp_path)
    assert model.nv == robot.n
    b = inertia_bounds(robot, max_boxes=boxes)
    data = model.createData()
    rng = np.random.default_rng(2026)
    Q = rng.uniform(-np.pi, np.pi, (SAMPLES, robot.n))
    M = np.empty((SAMPLES, robot.n, robot.n))
    for k in range(SAMPLES):
        m = pin.crba(model, data, Q[k])
        M[k] = np.triu(m) + np.triu(m, 1).T
    ev = np.linalg.eigvalsh(M)
    scale = 1e-12 * max(1.0, ev[:, -1].max())
    assert ev[:, 0].min() >= float(b["d_min"]) - scale, (ev[:, 0].min(), b["d_min"])
    assert ev[:, -1].max() <= float(b["d_max"]) + scale, (ev[:, -1].max(), b["d_max"])
    assert float(b["d_min"]) <= b["d_min_seen"] and b["d_max_seen"] <= float(b["d_max"])
    if name in ("planar2", "planar3", "puma560"):  # the targets of the issue: within 5 % of what is seen
        assert b["d_min_seen"] - float(b["d_min"]) <= 0.05 * b["d_min_seen"]
        assert float(b["d_max"]) - b["d_max_seen"] <= 0.05 * b["d_max_seen"]


@needs_pin
def test_ur5_positive_lower_bound_against_pinocchio():
    """Issue 15: the UR5's d_min (its rotor inertias are 0) is its kinetic floor, within 1 % of the smallest
    lambda_min(D) seen, with no box search; no eigenvalue of Pinocchio's crba at 100,000 random configurations
    is below it; its certificate re-verifies, and neither a higher d_min with it nor the same d_min on a single
    box does."""
    robot, model = _robot_and_model("ur5", None)
    b = inertia_bounds(robot)
    d_min, seen = float(b["d_min"]), b["d_min_seen"]
    assert 0 < d_min <= seen and seen - d_min <= 0.01 * seen, (d_min, seen)
    assert b["partition"].startswith("K")
    data = model.createData()
    rng = np.random.default_rng(15)
    Q = rng.uniform(-np.pi, np.pi, (SAMPLES, robot.n))
    low = np.inf
    for a in range(0, SAMPLES, 10_000):
        M = np.empty((10_000, robot.n, robot.n))
        for k in range(10_000):
            m = pin.crba(model, data, Q[a + k])
            M[k] = np.triu(m) + np.triu(m, 1).T
        low = min(low, np.linalg.eigvalsh(M)[:, 0].min())
    assert low >= d_min - 1e-12, (low, d_min)
    lower, upper = b["partition"].split("|")
    assert check_inertia_partition(robot, b["d_min"], b["d_max"], b["partition"])[0]
    ok, detail = check_inertia_partition(robot, flint.fmpq(16, 1000), b["d_max"], b["partition"])  # above 0.01582
    assert not ok and "does not re-verify" in detail
    assert not check_inertia_partition(robot, b["d_min"], b["d_max"], ".|" + upper)[0]


def test_ur5_inertia_depends_on_joints_2_to_6_only():
    """D(q) of a serial arm does not depend on q1; a zero entry of D (UR5's D_56) depends on nothing
    (its polynomial's degrees are -1, which once made every joint a dimension of the search)."""
    enc = enclosure_module.InertiaEnclosure(lk.load_robot(str(real_urdf_path("ur5"))))
    assert enc.dims == [1, 2, 3, 4, 5]


def test_a_sabotaged_enclosure_is_refused_by_the_honest_recheck(monkeypatch):
    robot = lk.load_robot("planar3")
    honest = inertia_bounds(robot)
    real = enclosure_module.InertiaEnclosure._matrices

    def shrunk(self, C, H):
        A0, E0, G, EG, Rem, Hk = real(self, C, H)
        return A0, E0 * 0, G * 1e-3, EG * 0, Rem * 1e-3, Hk * 1e-3

    monkeypatch.setattr(enclosure_module.InertiaEnclosure, "_matrices", shrunk)
    enclosure_module._ENCLOSURES.clear()
    lied = inertia_bounds(robot)
    monkeypatch.undo()
    enclosure_module._ENCLOSURES.clear()
    assert lied["leaves"] < honest["leaves"]  # the shrunk radius "proves" the bounds on coarser boxes
    ok, detail = check_inertia_partition(robot, lied["d_min"], lied["d_max"], lied["partition"])
    assert not ok and "does not prove" in detail
    assert check_inertia_partition(robot, honest["d_min"], honest["d_max"], honest["partition"])[0]


def test_a_sabotaged_control_point_test_is_refused_by_the_honest_recheck(monkeypatch):
    """Control points of arcs a quarter as wide as the boxes (so the vertices no longer enclose D on them)
    prove planar2's d_min on two half circles; the honest recheck refuses those boxes."""
    from lyapkit.certify.bezier import ArcVertices

    robot = lk.load_robot("planar2")
    honest = inertia_bounds(robot)
    coarse = "a**|" + honest["partition"].split("|")[1]
    real = ArcVertices.control

    def narrow(self, K, c, h):
        return real(self, K, c, h / 4)

    monkeypatch.setattr(ArcVertices, "control", narrow)
    enclosure_module._ENCLOSURES.clear()
    assert check_inertia_partition(robot, honest["d_min"], honest["d_max"], coarse)[0]
    monkeypatch.undo()
    enclosure_module._ENCLOSURES.clear()
    ok, detail = check_inertia_partition(robot, honest["d_min"], honest["d_max"], coarse)
    assert not ok and "does not prove" in detail


def test_control_point_boxes_hold_against_dense_sampling():
    """Every UR5 box the control-point test proves D(q) > d I on (d close to the smallest eigenvalue there) has
    no sampled configuration below d."""
    enc = enclosure_module.InertiaEnclosure(lk.load_robot(str(real_urdf_path("ur5"))))
    arcs = enc.arcs()
    rng = np.random.default_rng(7)
    proved = 0
    for _ in range(12):
        c = rng.uniform(-3, 3, 5)
        h = np.full(5, 3217 / 1024 / 8)
        Q = c + rng.uniform(-1, 1, (20_000, 5)) * h
        low, _ = enc.spectra(Q)
        d = float(low.min()) * (1 - 2e-3)  # just below what is seen in the box
        ok, _ = arcs.certify(c[None], h[None], d)
        if ok[0]:
            proved += 1
            Q = c + rng.uniform(-1, 1, (50_000, 5)) * h
            assert enc.spectra(Q)[0].min() > d
    assert proved >= 3


def test_the_same_robot_gives_byte_identical_bounds():
    def run():
        enclosure_module._ENCLOSURES.clear()
        b = inertia_bounds(lk.load_robot("puma560"))
        return json.dumps({k: str(v) for k, v in b.items()}, sort_keys=True)

    assert run() == run()


@pytest.mark.parametrize("partition", ["|", ".|", "|.", "a..", "a..|a..|.", "..|a..", "b..|a.."])
def test_malformed_partitions_are_refused(partition):
    robot = lk.load_robot("planar2")
    b = inertia_bounds(robot)
    assert not check_inertia_partition(robot, b["d_min"], b["d_max"], partition)[0]


def test_the_control_point_test_decides_like_the_vertex_matrices_eigenvalues():
    """The progressive Cholesky test of the control-point vertex matrices (rows factored once per shared prefix of
    arcs, boxes batched) says what the eigenvalues of the vertex matrices say: a box passes iff every one of its
    vertex matrices (built one box at a time by ``matrices``) has lambda_min > d (lambda_max < d for the upper
    bound), except within a relative 1e-9 of d, where rounding decides. PUMA 560 boxes, both sides."""
    enc = enclosure_module.InertiaEnclosure(lk.load_robot("puma560"))
    arcs = enc.arcs()
    rng = np.random.default_rng(11)
    nd = len(enc.dims)
    checked = {True: 0, False: 0}
    for level, upper, f in ((2, False, 0.3), (3, False, 0.5), (2, True, 0.7), (3, True, 0.5)):
        h = 3217 / 1024 / 2 ** level
        C = (rng.integers(-2 ** level, 2 ** level, (60, nd)) + 0.5) * 2 * h
        C[30:, 0] = C[0, 0]  # half the boxes share their first arcs (the prefix the test shares)
        H = np.full((60, nd), h)
        lo, hi = enc.spectra(C)
        d = float(np.quantile(hi, f) if upper else np.quantile(lo, f))  # some boxes are above it, some below
        ok, _ = arcs.certify(C, H, d, upper)
        assert (ok == arcs.certify(C, H, d, upper, blame=False, sample=False)[0]).all()  # the sample only saves work
        for b in range(len(C)):
            M, _ = arcs.matrices(C[b], H[b])
            ev = np.linalg.eigvalsh(M)
            gap = (d - ev[:, -1]) if upper else (ev[:, 0] - d)
            if abs(gap).min() <= 1e-9 * max(1.0, abs(d)):
                continue
            assert ok[b] == bool((gap > 0).all()), (level, upper, b, gap.min())
            checked[bool(ok[b])] += 1
    assert checked[True] >= 20 and checked[False] >= 20, checked


def _retag(partition, k, tag):
    """The partition with its k-th leaf's tag replaced."""
    out, seen = list(partition), -1
    for i, ch in enumerate(out):
        if ch in enclosure_module.TAGS:
            seen += 1
            if seen == k:
                out[i] = tag
                return "".join(out)
    raise IndexError(k)


def test_a_recheck_runs_the_tagged_test_alone_and_an_edited_tag_fails():
    """Every leaf of a stored partition names the test that proved it (. Taylor, + vertex, * control points) and
    the recheck runs exactly that test: a control-point leaf retagged as a Taylor or vertex leaf, a vertex leaf
    retagged as a Taylor leaf, or an unknown tag, makes it fail; the honest partition re-verifies with no
    control-point work on its Taylor leaves."""
    from lyapkit.certify.bezier import ArcVertices

    robot = lk.load_robot("planar3")
    b = inertia_bounds(robot)
    part = b["partition"]
    assert check_inertia_partition(robot, b["d_min"], b["d_max"], part)[0]
    tags = [ch for ch in part if ch in enclosure_module.TAGS]
    assert "*" in tags and "." in tags, part
    k = tags.index("*")
    for wrong in (".", "+"):
        ok, detail = check_inertia_partition(robot, b["d_min"], b["d_max"], _retag(part, k, wrong))
        assert not ok and f"tag '{wrong}'" in detail, detail
    assert not check_inertia_partition(robot, b["d_min"], b["d_max"], _retag(part, k, "?"))[0]
    puma = lk.load_robot("puma560")
    pb = inertia_bounds(puma)
    ptags = [ch for ch in pb["partition"] if ch in enclosure_module.TAGS]
    if "+" in ptags:
        ok, _ = check_inertia_partition(puma, pb["d_min"], pb["d_max"], _retag(pb["partition"], ptags.index("+"), "."))
        assert not ok
    # only the control-point leaves reach the control-point test in a recheck (one batch per side that has them)
    calls = []
    real = ArcVertices.certify

    def counted(self, C, *args, **kw):
        calls.append(len(C))
        return real(self, C, *args, **kw)

    ArcVertices.certify = counted
    try:
        assert check_inertia_partition(robot, b["d_min"], b["d_max"], part)[0]
    finally:
        ArcVertices.certify = real
    assert sorted(calls) == sorted(side.count("*") for side in part.split("|") if "*" in side), (calls, part)


def test_an_edited_partition_or_a_raised_bound_fails_the_recheck():
    """Raising d_min (lowering d_max) by 0.1 % beyond what the stored partition proves, or swapping a split
    letter of the partition, makes the recheck fail (PUMA 560: control-point leaves of d_max)."""
    robot = lk.load_robot("puma560")
    b = inertia_bounds(robot)
    lower, upper = b["partition"].split("|")
    assert check_inertia_partition(robot, b["d_min"], b["d_max"], b["partition"])[0]
    raised = b["d_min"] + b["d_min"] / 1000 if b["d_min_seen"] > float(b["d_min"]) * 1.001 else b["d_min_seen"] * 1.01
    assert not check_inertia_partition(robot, flint.fmpq(*float(raised).as_integer_ratio()), b["d_max"],
                                       b["partition"])[0]
    assert not check_inertia_partition(robot, b["d_min"], b["d_max"] * flint.fmpq(999, 1000) if
                                       float(b["d_max"]) * 0.999 > b["d_max_seen"] else
                                       flint.fmpq(*float(b["d_max_seen"] * 0.99).as_integer_ratio()),
                                       b["partition"])[0]
    assert lower == ""  # d_min is the rotor inertias' min J, 0.4 % below what is seen: nothing is searched
    i = next(i for i, ch in enumerate(upper) if ch not in enclosure_module.TAGS and i > 0)
    other = "b" if upper[i] != "b" else "c"
    edited = upper[:i] + other + upper[i + 1:]
    assert not check_inertia_partition(robot, b["d_min"], b["d_max"], lower + "|" + edited)[0]


def test_bounds_are_byte_identical_with_one_or_two_blas_threads():
    """The PUMA 560's bounds and tagged partitions are the same with 1 and 2 BLAS / OpenMP threads (new processes)."""
    import os
    import subprocess
    import sys

    code = ("import json, lyapkit as lk; from lyapkit.certify.bounds import inertia_bounds; "
            "b = inertia_bounds(lk.load_robot('puma560')); "
            "print(json.dumps({k: str(v) for k, v in b.items()}, sort_keys=True))")
    outs = set()
    for threads in ("1", "2"):
        env = dict(os.environ, OPENBLAS_NUM_THREADS=threads, OMP_NUM_THREADS=threads, MKL_NUM_THREADS=threads)
        outs.add(subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True,
                                env=env).stdout)
    assert len(outs) == 1


@needs_pin
@pytest.mark.slow
def test_panda_upper_bound_against_pinocchio(tmp_path):
    """Issue 15: the Panda's bounds are its kinetic floor and ceiling (no box search closes on its wrist's
    smallest eigenvalue; the control-point search for d_max needed 6,630 leaves for 5 %): both within 1 % of the
    extremes seen. No eigenvalue of Pinocchio's crba at 100,000 random configurations is outside them; the bounds
    re-verify and a d_max 1 % lower does not."""
    robot, model = _robot_and_model("panda7", tmp_path)
    b = inertia_bounds(robot)
    d_max, seen = float(b["d_max"]), b["d_max_seen"]
    assert seen <= d_max <= 1.01 * seen, (d_max, seen)
    assert b["partition"].startswith("K") and 0.99 * b["d_min_seen"] <= float(b["d_min"]) <= b["d_min_seen"]
    assert b["boxes"] == 0
    data = model.createData()
    rng = np.random.default_rng(7)
    high, low = -np.inf, np.inf
    for a in range(0, SAMPLES, 10_000):
        M = np.empty((10_000, robot.n, robot.n))
        for k in range(10_000):
            m = pin.crba(model, data, rng.uniform(-np.pi, np.pi, robot.n))
            M[k] = np.triu(m) + np.triu(m, 1).T
        ev = np.linalg.eigvalsh(M)
        high, low = max(high, ev[:, -1].max()), min(low, ev[:, 0].min())
    assert high <= d_max + 1e-12, (high, d_max)
    assert low >= float(b["d_min"]) - 1e-12, (low, b["d_min"])
    assert check_inertia_partition(robot, b["d_min"], b["d_max"], b["partition"])[0]
    ok, detail = check_inertia_partition(robot, b["d_min"], b["d_max"] * flint.fmpq(99, 100), b["partition"])
    assert not ok and "does not re-verify" in detail


def test_a_sabotaged_shift_of_the_control_point_test_is_refused_by_the_honest_recheck(monkeypatch):
    """With the shift of the control-point test lowered by 0.05 (its vertex matrices then only need
    lambda_min > d - 0.05), planar3's control-point leaves "prove" a d_min 0.03 above the honest one, which is
    above the smallest eigenvalue seen; the honest recheck refuses it."""
    from lyapkit.certify.bezier import ArcVertices

    robot = lk.load_robot("planar3")
    honest = inertia_bounds(robot)
    assert "*" in honest["partition"]
    lower, upper = honest["partition"].split("|")
    tree = "".join("*" if ch in enclosure_module.TAGS else ch for ch in lower)  # every leaf by control points
    raised = honest["d_min"] + flint.fmpq(3, 100)
    assert float(raised) > honest["d_min_seen"]
    real = ArcVertices._shift

    def lowered(self, ctrls, d, upper_):
        shift, top = real(self, ctrls, d, upper_)
        return shift - 0.05, top

    monkeypatch.setattr(ArcVertices, "_shift", lowered)
    enclosure_module._ENCLOSURES.clear()
    assert check_inertia_partition(robot, raised, honest["d_max"], tree + "|" + upper)[0]
    monkeypatch.undo()
    enclosure_module._ENCLOSURES.clear()
    ok, detail = check_inertia_partition(robot, raised, honest["d_max"], tree + "|" + upper)
    assert not ok and "does not prove" in detail


TINY_R2 = """
name = "r2tiny"
convention = "standard"
gravity = [0, "-g", 0]
[params]
mA = "1 + 242/10**326"
mB = "1"
g = "981/100"
""" + "".join("""
[[joint]]
type = "revolute"
a = 1
mass = "mA - mB"
com = [0, 0, 0]
inertia = [0, 0, 0]
limits = ["-pi", "pi"]
""" for _ in range(2))


def test_control_point_leaves_of_a_subnormal_inertia_matrix_do_not_prove_a_false_d_max(tmp_path):
    """Two revolute links of mass 2.42e-324 (the parameters' difference underflows): D's coefficients compile to
    subnormal floats, off by up to 100 %. Control-point leaves at any depth must not prove d_max = 1.4e-323, below
    lambda_max(D(0)) = 1.41048e-323 (the absolute underflow term of their error bound, and the test's absolute
    margin); the search's d_max is above lambda_max."""
    import sympy as sp

    path = tmp_path / "r2tiny.toml"
    path.write_text(TINY_R2)
    robot = lk.load_robot(str(path))
    D0 = sp.Matrix(robot.D).subs(robot.params).subs({q: 0 for q in robot.q})
    lam = max(D0.eigenvals())
    false = flint.fmpq(14, 10 ** 324)
    assert sp.Rational(14, 10 ** 324) < lam
    for tree in ("*", "a**", "aa**a**", "aaa**a**aa**a**"):
        ok, detail = check_inertia_partition(robot, 0, false, "|" + tree)
        assert not ok and "does not prove" in detail, (tree, detail)
    b = inertia_bounds(robot)
    assert sp.Rational(int(b["d_max"].p), int(b["d_max"].q)) >= lam
    assert enclosure_module.enclosure(robot).arcs()._tiny > 0


def test_d_max_is_not_searched_when_d_min_cannot_be_proved_positive():
    """A planar 3R arm whose last link carries no inertia at all: D(q) is singular (lambda_min = 0 exactly), so
    no d_min > 0 exists and nothing that needs the bounds can hold; the d_max search is then skipped (the trace
    bound, an empty upper partition that the recheck accepts), and with ``upper_if_unproved`` it is searched and
    certified below the trace bound."""
    import sympy as sp

    from lyapkit.dynamics import derive_dynamics
    from lyapkit.models.dh import DHRow, chain_from_dh

    link = DHRow(a=sp.Integer(1), mass=sp.Integer(2), com=sp.Matrix([sp.Rational(-1, 2), 0, 0]),
                 inertia=sp.diag(0, 0, sp.Rational(1, 6)))
    rows = [link, link, DHRow(a=sp.Integer(1))]
    robot = derive_dynamics(chain_from_dh("massless-tip", rows, gravity=sp.Matrix([0, sp.Rational(-981, 100), 0])))
    b = inertia_bounds(robot)
    assert b["d_min"] == 0 and b["partition"] == "|"
    assert b["d_max"] == enclosure_module.enclosure(robot).hi_struct
    assert check_inertia_partition(robot, b["d_min"], b["d_max"], b["partition"])[0]
    both = inertia_bounds(robot, upper_if_unproved=True)
    assert both["d_min"] == 0 and both["partition"] != "|"
    assert both["d_max"] < b["d_max"]
    assert check_inertia_partition(robot, both["d_min"], both["d_max"], both["partition"])[0]
