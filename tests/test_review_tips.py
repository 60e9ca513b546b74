"""Adversarial review of fab8681: the kinetic floor and ceiling with prismatic joints at the tips.

Goal: make ``kinetic_floor`` / ``kinetic_ceiling`` / ``verify`` print a false certified bound, or ``recheck``
accept a false one. Holes were ``xfail(strict=True)`` tests that failed on the reviewed code (each docstring says
what was wrong and what the right answer is; both are fixed and are now regression tests); attacks that held are
plain passing tests, each checked against an
independent computation (the model's numeric D(q) with numpy eigenvalues, and Pinocchio's ``crba`` for URDFs).

Held: the Young split and the per-power Fourier bounds are sound for asymmetric, negative, wide (1e6) and tiny
limits, odd axes, several tips on different parents, a tip on the base, a tip with fixed-merged children, DH
tips (standard and modified, offsets, rotors); every edit of a certificate's split / bound / model fails the
recheck. Holes (fixed): a cache entry left by the previous version kept the Panda inconclusive (the cache key did
not change with the method: METHOD is now bb7), and a massless tip with a rotor got no floor though D(q) is
positive definite (the split's bisection now takes the tips' rotors).
"""

from __future__ import annotations

import hashlib
import json
import os

import numpy as np
import pytest
import sympy as sp

import lyapkit as lk
from conftest import real_urdf_path
from lyapkit.certify import enclosure as E
from lyapkit.certify import kinetic as F
from lyapkit.certify import recheck
from lyapkit.certify.bounds import check_spectrum_partition, default_max_boxes, enclosure
from lyapkit.certify.subject import canonical_model
from lyapkit.certify.verify import verify
from lyapkit.control import close_loop
from lyapkit.dynamics import derive_dynamics
from lyapkit.models.robotfile import parse_robot_toml
from test_oracle import needs_pin, pin

PD = {"Kp": "100", "Kd": "20"}


@pytest.fixture(autouse=True)
def _cache(tmp_path, monkeypatch):
    monkeypatch.setenv("LYAPKIT_CACHE_DIR", str(tmp_path / "cache"))


# ---------------------------------------------------------------------------------------------------------------
# model builders and independent oracles

def _link(name, m, I=(0.01, 0.012, 0.011), com="0 0 0.1", off=(0, 0, 0), rpy="0 0 0"):
    if m is None:
        return f'<link name="{name}"/>'
    ixx, iyy, izz = I
    a, b, c = off
    return (f'<link name="{name}"><inertial><origin xyz="{com}" rpy="{rpy}"/><mass value="{m}"/>'
            f'<inertia ixx="{ixx}" ixy="{a}" ixz="{b}" iyy="{iyy}" iyz="{c}" izz="{izz}"/></inertial></link>')


def _joint(name, kind, parent, child, xyz="0 0 0.3", rpy="0 0 0", axis="0 0 1", limits=None):
    lim = "" if limits is None else f'<limit lower="{limits[0]}" upper="{limits[1]}" effort="1" velocity="1"/>'
    return (f'<joint name="{name}" type="{kind}"><parent link="{parent}"/><child link="{child}"/>'
            f'<origin xyz="{xyz}" rpy="{rpy}"/><axis xyz="{axis}"/>{lim}</joint>')


def _arm_urdf(extra):
    """A spatial 3R arm (axes z, y, y; full, off-diagonal inertias, rotated inertial frames) plus ``extra``."""
    parts = ['<robot name="tips">', _link("base", 1),
             _link("l1", 2, (0.02, 0.03, 0.025), "0 0.01 0.05", (0.001, 0, 0.002), "0.3 0 0.1"),
             _link("l2", 1.5, (0.01, 0.02, 0.015), "0.1 0 0.05", (0, 0.001, 0), "0 0.2 0"),
             _link("l3", 1, (0.01, 0.011, 0.012), "0.05 0.02 0.1"),
             _joint("j1", "revolute", "base", "l1", "0 0 0.1", axis="0 0 1", limits=(-3, 3)),
             _joint("j2", "revolute", "l1", "l2", "0 0.1 0.2", "0.1 0 0", axis="0 1 0", limits=(-3, 3)),
             _joint("j3", "revolute", "l2", "l3", "0.3 0 0", axis="0 1 0", limits=(-3, 3))]
    return "\n".join(parts + list(extra) + ["</robot>"])


def _load_urdf(tmp_path, text, name="tips"):
    path = tmp_path / f"{name}.urdf"
    path.write_text(text)
    return lk.load_robot(str(path)), path


def _configs(robot, samples, seed, lims=None):
    """Random angles, prismatic positions within the limits (or ``lims``), a tenth at each limit."""
    rng = np.random.default_rng(seed)
    Q = rng.uniform(-np.pi, np.pi, (samples, robot.n))
    for i, b in enumerate(robot.chain.bodies):
        if b.kind == "prismatic":
            lo, hi = (float(b.limits[0]), float(b.limits[1])) if lims is None else lims[i]
            Q[:, i] = rng.uniform(lo, hi, samples)
            Q[: samples // 10, i], Q[samples // 10: samples // 5, i] = lo, hi
    return Q


def _extremes(robot, samples=3000, seed=0, lims=None):
    ev = np.linalg.eigvalsh(robot.numeric().batch(_configs(robot, samples, seed, lims))["D"])
    return float(ev[:, 0].min()), float(ev[:, -1].max())


def _pin_extremes(robot, path, Q):
    """lambda_min and lambda_max of Pinocchio's crba at lyapkit's configurations Q (columns in lyapkit's joint
    order, permuted to Pinocchio's by joint name)."""
    model = pin.buildModelFromUrdf(str(path))
    assert model.nv == Q.shape[1]
    names = [b.joint for b in robot.chain.bodies]
    order = [names.index(nm) for nm in list(model.names)[1:]]
    data = model.createData()
    lo, hi = np.inf, -np.inf
    for q in Q[:, order]:
        m = pin.crba(model, data, q)
        ev = np.linalg.eigvalsh(np.triu(m) + np.triu(m, 1).T)
        lo, hi = min(lo, ev[0]), max(hi, ev[-1])
    return lo, hi


def _assert_sound(robot, lo, hi):
    """Both bounds exist, hold against the independent extremes (lo, hi), and recheck."""
    d, text = F.kinetic_floor(robot)
    c, ctext = F.kinetic_ceiling(robot)
    assert d is not None and c is not None, (text, ctext)
    assert 0 < float(d) <= lo, (float(d), lo)
    assert hi <= float(c), (float(c), hi)
    assert F.check_kinetic_floor(robot, d, text)[0] and F.check_kinetic_ceiling(robot, c, ctext)[0]
    return d, text, c, ctext


_DH = '''
name = "{name}"
convention = "{conv}"
gravity = [0, 0, -9.81]
[[joint]]
type = "revolute"
alpha = "pi/2"
d = 0.3
mass = 2
com = [0, -0.1, 0.02]
inertia = [0.02, 0.03, 0.025, 0.001, 0.002, 0.003]
[[joint]]
type = "revolute"
a = 0.4
mass = 1.5
com = [-0.2, 0.01, 0.05]
inertia = [0.01, 0.04, 0.045]
motor_inertia = 0.01
gear_ratio = 3
[[joint]]
type = "revolute"
alpha = "-pi/2"
a = 0.05
mass = 1
com = [0, 0.05, 0.1]
inertia = [0.01, 0.012, 0.011]
[[joint]]
type = "prismatic"
{tip}
mass = {mass}
com = [0.01, 0.02, 0.05]
inertia = {inertia}
limits = {limits}
'''


def _dh(name, conv="standard", tip="", mass="0.2", inertia="[0.001, 0.002, 0.003]", limits="[-0.3, 0.5]"):
    text = _DH.format(name=name, conv=conv, tip=tip, mass=mass, inertia=inertia, limits=limits)
    return derive_dynamics(parse_robot_toml(text, source=f"{name}.toml"))


# ---------------------------------------------------------------------------------------------------------------
# holes

#: the bounds method of the reviewed commit's parent (fab8681^), which wrote the cache entries users have
OLD_METHOD = ("bb6: the kinetic floor and ceiling (exact certificates on the whole torus); float Taylor enclosure "
              "with rigorous error bounds, ball-arithmetic trig values, Fourier second-derivative bounds; scaled, "
              "interval and preconditioned vertex Cholesky tests; for revolute joints the rational Bezier "
              "control-point vertex test; one partition per bound, each leaf tagged with the test "
              "that proved it (the recheck runs that test alone)")
OLD_VERSION = "0.1.0"


@pytest.mark.slow
def test_a_cache_left_by_the_previous_version_does_not_keep_the_panda_inconclusive(tmp_path):
    """fab8681^ left, for the stock panda.urdf, the cache entry ``{"d_min": "0", "d_max": <trace bound>,
    "partition": "|"}`` (its kinetic floor refused prismatic joints and the box search proved nothing): this is
    the file it writes, under the key it computes (reproduced by running fab8681^ then fab8681 with one
    LYAPKIT_CACHE_DIR). fab8681 computes the same key (METHOD and __version__ unchanged), the entry re-verifies
    (it is true, only weak), and ``cached_inertia_bounds`` returns it before trying the new kinetic floor:
    ``verify pd-gravity --robot panda.urdf`` prints "inconclusive: d_min = 0" where a cold cache certifies
    d_min = 0.000415686. Right answer: certified. Fixed: METHOD is bb7 (part of every cache key), so the old entry
    is not found and the kinetic floor is computed."""
    robot = lk.load_robot(str(real_urdf_path("panda")))
    budget = default_max_boxes(enclosure(robot))
    key = hashlib.sha256("\n".join([canonical_model(robot), OLD_METHOD, repr(budget), repr(0.02),
                                    OLD_VERSION]).encode()).hexdigest()[:32]
    cache = tmp_path / "cache"
    cache.mkdir(parents=True, exist_ok=True)
    (cache / f"inertia-{key}.json").write_text(json.dumps(
        {"d_min": "0", "d_max": str(enclosure(robot).hi_struct), "partition": "|"}))
    assert os.environ["LYAPKIT_CACHE_DIR"] == str(cache)
    v = verify(close_loop(robot, "pd-gravity", PD))
    cert = json.loads(json.dumps(v.certificate.to_dict()))
    ib = [c for c in cert["claims"] if c["kind"] == "inertia_bounds"][0]
    assert ib["verdict"] == "holds" and v["verdict"] == "holds", ib["detail"][:160]


def test_a_massless_tip_with_a_rotor_gets_a_floor():
    """The tip (mass 0, inertia diag(0.001, 0.002, 0.003), rotor J = 0.002 * 10^2 = 0.2) contributes
    w^T I w + J_f w_f^2 with no coupling: D = [[D_arm + ..., 0], [0, 0.2]], lambda_min(D) ~ 0.015 (sampled).
    ``_tip_floor`` already handles it (its tip term is (1 - eps) kappa m + J = J for any eps), but
    ``_best_eps`` returned None when min kappa_f m_f <= 0, so ``kinetic_floor`` refused (fixed: the bisection
    takes the tips' rotors, and eps -> 1 where the arm's term stays below). Right answer: a floor
    0 < d <= min(arm's floor, J_f) (about 0.009 here); a 7-joint arm with such a tip stays inconclusive
    (the box search cannot prove d_min there). Similarly with tiny mass and a large rotor (m 0.001, J 2) the
    eps chosen ignored J and the floor was 0.00098 against 0.0137 seen; now 0.0112 against 0.0151."""
    robot = _dh("rotor_tip", tip="motor_inertia = 0.002\ngear_ratio = 10", mass="0")
    lo, _ = _extremes(robot, 2000, 4)
    assert lo > 0.01
    d, why = F.kinetic_floor(robot)
    assert d is not None, why
    assert 0 < float(d) <= lo
    heavy = _dh("heavy_rotor_tip", tip="motor_inertia = 0.02\ngear_ratio = 10", mass="0.001")
    lo, _ = _extremes(heavy, 2000, 4)
    d, why = F.kinetic_floor(heavy)
    assert d is not None and lo / 2 <= float(d) <= lo, (why, lo)


# ---------------------------------------------------------------------------------------------------------------
# attacks that held: soundness against independent computations

@pytest.mark.parametrize("limits", [(0, 0.04), (-0.5, -0.1), (0.3, 2), (-1, 1)])
@pytest.mark.parametrize("axis", ["0 0 1", "0 1 1", "1 -2 3"])
def test_asymmetric_negative_limits_and_odd_axes_hold(tmp_path, limits, axis):
    """|x| <= max(|lo|, |hi|) contains [lo, hi]; an axis that is not a unit coordinate vector is a rational
    rotation (kappa = 1 exactly)."""
    robot, _ = _load_urdf(tmp_path, _arm_urdf([
        _joint("f", "prismatic", "l3", "fing", "0.1 0 0.1", "0.2 0.1 0", axis=axis, limits=limits),
        _link("fing", 0.3, (0.001, 0.002, 0.003), "0.02 0.01 0.03", (0.0001, 0, 0))]))
    lo, hi = _extremes(robot, 3000, 1)
    _assert_sound(robot, lo, hi)


@needs_pin
def test_two_tips_on_different_parents_a_tip_on_the_base_and_merged_links_hold_against_pinocchio(tmp_path):
    """Tips on l2, on l3 (with a fixed, massive child link merged into it) and on the base (no arm columns), odd
    axes, limits [0.1, 0.6], [-0.2, 0.05], [-1, -0.5]: against crba at 4,000 configurations."""
    robot, path = _load_urdf(tmp_path, _arm_urdf([
        _joint("f1", "prismatic", "l2", "t1", "0.2 0.05 0", "0 0 0.5", axis="1 1 0", limits=(0.1, 0.6)),
        _link("t1", 0.4, (0.002, 0.003, 0.004), "0.01 0 0.02"),
        _joint("f2", "prismatic", "l3", "t2", "0.05 0 0.2", "0.3 0 0", axis="0 -1 0", limits=(-0.2, 0.05)),
        _link("t2", 0.2, (0.001, 0.001, 0.002), "0 0.03 0"),
        _joint("fix", "fixed", "t2", "pad", "0 0.1 0.05", "0 0.4 0"),
        _link("pad", 0.3, (0.002, 0.001, 0.001), "0.02 0 0"),
        _joint("f3", "prismatic", "base", "t3", "0.5 0 0", axis="1 0 0", limits=(-1, -0.5)),
        _link("t3", 0.6, (0.01, 0.01, 0.01), "0 0 0")]))
    assert robot.kinds.count("prismatic") == 3
    Q = _configs(robot, 4000, 3)
    lo, hi = _pin_extremes(robot, path, Q)
    ev = np.linalg.eigvalsh(robot.numeric().batch(Q)["D"])
    assert abs(ev[:, 0].min() - lo) < 1e-9 and abs(ev[:, -1].max() - hi) < 1e-9  # the model is Pinocchio's
    _assert_sound(robot, lo, hi)


@pytest.mark.parametrize("conv,tip,limits", [
    ("standard", "", "[-0.3, 0.5]"),
    ("modified", 'theta = "pi/3"\nd = 0.1\nalpha = 0.7\na = 0.2', "[-0.3, 0.5]"),
    ("standard", "motor_inertia = 0.002\ngear_ratio = 10", "[-2, -1.5]"),
])
def test_dh_files_with_a_prismatic_tip_hold(conv, tip, limits):
    robot = _dh(f"dh_{conv}", conv, tip, limits=limits)
    lo, hi = _extremes(robot, 4000, 2)
    _assert_sound(robot, lo, hi)


def test_a_prismatic_joint_in_the_middle_and_a_massless_tip_without_rotor_get_no_floor(tmp_path):
    """In the middle: refused (not split). Mass and rotor 0 (inertia only): D(q) is singular, no floor may be
    claimed; its ceiling still holds."""
    robot, _ = _load_urdf(tmp_path, _arm_urdf([
        _joint("f", "prismatic", "l3", "slid", "0.1 0 0", axis="1 0 0", limits=(0, 0.5)),
        _link("slid", 0.3, (0.001, 0.002, 0.003), "0 0 0"),
        _joint("j4", "revolute", "slid", "l4", "0.1 0 0", axis="0 1 0", limits=(-3, 3)),
        _link("l4", 0.5, (0.001, 0.002, 0.003), "0.05 0 0")]), "middle")
    for bound in (F.kinetic_floor, F.kinetic_ceiling):
        d, why = bound(robot)
        assert d is None and "bodies beyond it" in why, why
    massless = _dh("inertia_only", mass="0")
    lo, hi = _extremes(massless, 1000, 5)
    assert lo < 1e-9
    assert F.kinetic_floor(massless)[0] is None
    c, _ = F.kinetic_ceiling(massless)
    assert c is not None and hi <= float(c)


# ---------------------------------------------------------------------------------------------------------------
# the stock Panda: wide limits, negative boxes, certificates edited

@pytest.fixture(scope="module")
def panda():
    return lk.load_robot(str(real_urdf_path("panda")))


@pytest.fixture(scope="module")
def panda_bounds(panda):
    d, text = F.kinetic_floor(panda)
    c, ctext = F.kinetic_ceiling(panda)
    assert d is not None and c is not None, (text, ctext)
    return d, text, c, ctext


def _panda_with_limits(tmp_path, upper):
    text = real_urdf_path("panda").read_text().replace('upper="0.04"', f'upper="{upper}"')
    return _load_urdf(tmp_path, text, f"panda_{upper}")


@needs_pin
@pytest.mark.slow
def test_fingers_a_million_metres_long_still_hold_against_pinocchio(tmp_path):
    """Limits [0, 1e6]: the floor is unchanged (0.000381595: the lever x a_f is along a_f, so a_f . Jv_f,j does
    not grow with x and the split drops |u_perp|^2), the ceiling is 5.8e11; against crba with the fingers at
    up to 1e6."""
    robot, path = _panda_with_limits(tmp_path, "1e6")
    Q = _configs(robot, 3000, 7)
    lo, hi = _pin_extremes(robot, path, Q)
    d, _, c, _ = _assert_sound(robot, lo, hi)
    assert float(c) > 1e10


def test_a_box_on_the_negative_side_of_the_finger_limits_is_within_the_proved_extent(panda, panda_bounds):
    """within_limits accepts q8, q9 in [-0.04, 0] for limits [0, 0.04] (the bounds are proved on |x| <= 0.04):
    sound, D(q) at such configurations respects both bounds; [-0.05, 0] is refused."""
    d, text, c, ctext = panda_bounds
    x = sp.Rational(1, 25)
    inside = E.InertiaEnclosure(panda, box={7: (-x, 0), 8: (-x, 0)})
    assert inside.within_limits()
    assert check_spectrum_partition(inside, d, c, text + "|" + ctext)[0]
    assert not E.InertiaEnclosure(panda, box={7: (-x * 5 / 4, 0)}).within_limits()
    Q = _configs(panda, 3000, 8, lims={7: (-0.04, 0), 8: (-0.04, 0)})
    ev = np.linalg.eigvalsh(panda.numeric().batch(Q)["D"])
    assert float(d) <= ev[:, 0].min() and ev[:, -1].max() <= float(c)
    ok, why = check_spectrum_partition(E.InertiaEnclosure(panda, box={7: (-x * 5 / 4, 0)}), d, c, text + "|" + ctext)
    assert not ok and "beyond the prismatic" in why


def test_the_panda_bounds_do_not_recheck_for_longer_fingers_or_another_split(tmp_path, panda, panda_bounds):
    d, text, c, ctext = panda_bounds
    longer, _ = _panda_with_limits(tmp_path, "0.5")
    assert not F.check_kinetic_ceiling(longer, c, ctext)[0]
    rows = text[1:].split(";")
    r, eps = rows[-1].split(",")
    for other in ("1/2", "1/1000", "999/1000"):  # another split proves less
        assert not F.check_kinetic_floor(panda, d, text[0] + ";".join(rows[:-1] + [f"{r},{other}"]))[0]
    crow = ctext[1:].split(";")
    for other in ("1", "1/1000000"):
        assert not F.check_kinetic_ceiling(panda, c, ctext[0] + ";".join(crow[:-1] + [other]))[0]
    # the 7-joint floor of the same arm (no tips): its text has one number fewer in the last row
    assert not F.check_kinetic_floor(panda, d, text[0] + ";".join(rows[:-1] + [r]))[0]


@pytest.mark.slow
def test_an_edited_panda_certificate_does_not_recheck(panda):
    """verify -> certificate JSON; d_min raised, the split eps changed, the floor swapped for the gripper
    example's: each recheck fails; the untouched one holds."""
    v = verify(close_loop(panda, "pd-gravity", PD))
    assert v["verdict"] == "holds"
    cert = json.loads(json.dumps(v.certificate.to_dict()))
    assert recheck(cert).verdict == "holds"

    def ib(c):
        return [x for x in c["claims"] if x["kind"] == "inertia_bounds"][0]

    lower, upper = ib(cert)["data"]["partition"].split("|")
    assert lower.startswith(F.FLOOR_TAG) and upper.startswith(F.CEILING_TAG)
    rows = lower[1:].split(";")
    r, eps = rows[-1].split(",")
    edits = []
    raised = json.loads(json.dumps(cert))
    ib(raised)["data"]["d_min"] = str(sp.Rational(ib(cert)["data"]["d_min"]) * 2)
    edits.append(raised)
    split = json.loads(json.dumps(cert))
    ib(split)["data"]["partition"] = F.FLOOR_TAG + ";".join(rows[:-1] + [f"{r},1/2"]) + "|" + upper
    edits.append(split)
    gripper = _dh("gripper_dh")
    gd, gtext = F.kinetic_floor(gripper)
    swapped = json.loads(json.dumps(cert))
    ib(swapped)["data"]["partition"] = gtext + "|" + upper
    edits.append(swapped)
    for c in edits:
        assert recheck(c).verdict != "holds"
