"""Review of issue 12 (interaction control part 2): inputs that made verify or the step checker lie, or crash.

Each test failed before its fix. The oracle of the free-motion tests is the textbook one: between contacts
with a unilateral wall the impedance loop is the free target m_d x~'' + b_d x~' + k_d x~ = 0, stable iff
m_d, b_d, k_d > 0 (Routh-Hurwitz for a quadratic, Ogata, Modern Control Engineering, 5th ed., sec. 5-6);
its roots are computed here with numpy, sharing no code with lyapkit.
"""

from __future__ import annotations

import json
from dataclasses import replace

import numpy as np
import pytest
import sympy as sp

import lyapkit as lk
from lyapkit.control import close_loop, get_controller
from lyapkit.derivation import steps as steps_mod
from lyapkit.derivation.steps import Step, check_derivation, generic_backend
from lyapkit.derivation.symbols import D, J, a_r, qddot, task_gain
from tests.conftest import run_inprocess

WALL_1DOF = "wall:normal=1,offset=0,k=1e4,b=50"  # free space x > 0


def _verify(*args):
    run = run_inprocess(["verify", "impedance", "--robot", "one-dof", *args, "--format", "json"])
    return run, (json.loads(run.stdout) if run.stdout.strip().startswith("{") else None)


def _free_motion_unstable(md, bd, kd):
    return max(np.roots([md, bd, kd]).real) > 0


# ---- hole 1: impedance on a unilateral wall never checked the free motion after contact loss -------------------

def test_impedance_negative_Kd_on_a_wall_is_not_certified():
    """K_d = -100 with k_e = 1e4: K_d + K_e > 0 in contact, but away from the wall the target diverges."""
    assert _free_motion_unstable(1, 40, -100)
    run, d = _verify("--gain", "M_d=1", "--gain", "B_d=40", "--gain", "K_d=-100", "--environment", WALL_1DOF,
                     "--target", "0.01")
    assert run.code == 1 and d["verdict"] == "fails", d["verdict"]
    free = [c for c in d["claims"] if c["name"].startswith("K_d (free motion")]
    assert free and free[0]["verdict"] == "fails"


def test_impedance_negative_Bd_with_wall_damping_is_not_certified():
    """B_d = -5, b_e = 50: B_d + B_e > 0 in contact, but x_d = 0.01 is in free space where the loop is anti-damped."""
    assert _free_motion_unstable(1, -5, 100)
    run, d = _verify("--gain", "M_d=1", "--gain", "B_d=-5", "--gain", "K_d=100", "--environment", WALL_1DOF,
                     "--target", "0.01")
    assert run.code == 1 and d["verdict"] == "fails", d["verdict"]
    free = [c for c in d["claims"] if c["name"].startswith("B_d (free-motion damping")]
    assert free and free[0]["verdict"] == "fails"


def test_bilateral_spring_keeps_the_contact_only_conditions():
    """A bilateral spring never lets go: no free-motion condition, and K_d = -100 < k_e stays certified."""
    run, d = _verify("--gain", "M_d=1", "--gain", "B_d=40", "--gain", "K_d=-100", "--environment",
                     "spring:K=1e4,x=0", "--target", "0.01")
    assert not [c for c in d["claims"] if "free" in c["name"] and not c["name"].startswith("d_min I <= D(q)")]
    assert run.code == 0 and d["verdict"] == "holds"


# ---- hole 2: valid gains outside the peak-force / contact-mode model were refused as bad input (exit 2) ----------

@pytest.mark.parametrize("gains", [("B_d=-5", "K_d=100"), ("B_d=40", "K_d=-100")])
def test_peak_force_outside_its_model_is_inconclusive_not_bad_input(gains):
    run, d = _verify("--gain", "M_d=1", "--gain", gains[0], "--gain", gains[1], "--environment", WALL_1DOF,
                     "--target", "0.01", "--approach-speed", "0.1")
    assert run.code == 1 and run.stderr == "", run.stderr
    peak = [c for c in d["claims"] if c["name"].startswith("peak contact force")]
    assert peak and peak[0]["verdict"] == "inconclusive"


def test_singular_target_inertia_fails_its_condition_not_bad_input():
    run = run_inprocess(["verify", "impedance", "--robot", "planar2", "--gain", "M_d=diag(1,0)", "--gain",
                         "B_d=diag(40,40)", "--gain", "K_d=diag(400,400)", "--environment",
                         "wall:normal=0,1,offset=0.4,k=1e4", "--target", "0.5,0.39", "--format", "json"])
    assert run.code == 1 and run.stderr == "", run.stderr
    d = json.loads(run.stdout)
    md = next(c for c in d["claims"] if c["name"].startswith("M_d (the target inertia"))
    assert md["verdict"] == "fails"


# ---- hole 3: the step checker ----------------------------------------------------------------------------------

@pytest.fixture(scope="module")
def imp_loop():
    ctrl = get_controller("impedance")
    return ctrl, close_loop(lk.load_robot("planar2"), ctrl)


def _check_closed_loop(ctrl, loop, steps):
    bad = replace(ctrl, closed_loop=tuple(steps))
    return check_derivation(bad.closed_loop_derivation(), structures=loop.structures(), setpoint=True, loop=loop)


def test_cancel_must_cite_the_nonsingularity_of_its_own_factor(imp_loop):
    """Cancelling D while citing only an unrelated assumption (the set point) used to hold."""
    ctrl, loop = imp_loop
    steps = list(ctrl.closed_loop)
    steps[2] = replace(steps[2], uses=("setpoint",))
    out = _check_closed_loop(ctrl, loop, steps[:3]).steps[2]
    assert out.verdict == "fails" and "nonsingular" in out.detail


def test_cancel_of_a_possibly_singular_gain_fails(imp_loop):
    """From K_d (qddot - a_r) = 0 nothing follows for a singular K_d: cancelling a gain is refused."""
    ctrl, loop = imp_loop
    Kd = task_gain("K_d")
    steps = list(ctrl.closed_loop)[:3]  # ... qddot - a_r = 0
    steps += [Step(J * (qddot - a_r), "times J", ("J_inv",), kind="implies", factor=J, lhs="0"),
              Step(Kd * J * (qddot - a_r), "times K_d", (), kind="implies", factor=Kd, lhs="0"),
              Step(J * (qddot - a_r), "cancel K_d", ("const_gains",), kind="cancel", factor=Kd, lhs="0")]
    out = _check_closed_loop(ctrl, loop, steps).steps
    assert out[4].verdict == "holds"  # multiplying is fine
    assert out[5].verdict == "fails" and "not known to be nonsingular" in out[5].detail


def test_cancel_of_J_is_not_certified_on_a_non_square_task(imp_loop):
    """J y = 0 gives y = 0 only for a square nonsingular J: a 2 x 3 J has a null space."""
    ctrl, loop = imp_loop
    steps = list(ctrl.closed_loop)[:3]
    steps += [Step(J * (qddot - a_r), "times J", ("J_inv",), kind="implies", factor=J, lhs="0"),
              Step(qddot - a_r, "cancel J", ("J_inv",), kind="cancel", factor=J, lhs="0")]
    out = _check_closed_loop(ctrl, loop, steps).steps[4]
    assert out.verdict == "holds"
    for non_square in ("(2, 1)", "(3, 2)", "(2, 3)", "(4, 3)"):
        assert non_square not in out.detail  # it was "exact identity for (n, m) = ..., (2, 3), ..."
    be = generic_backend("symbolic", 3, ("J_inv",), loop.structures(), True, 2, tuple(ctrl.task_gains))
    diffs, why = steps_mod._claim(steps[4], steps[3], be, ctrl.law, ctrl.external)
    assert diffs is None and "non-square" in why


def test_a_value_is_not_multiplied_by_a_factor(imp_loop):
    """Vdot = -x~'^T (B_d + B_e) x~' 'implies' Vdot = +x~'^T (B_d + B_e) x~' with factor -1: it used to hold."""
    ctrl, loop = imp_loop
    cand = ctrl.candidate("contact")
    last = cand.steps[-1]
    flipped = replace(last, expr=-last.expr, kind="implies", factor=-sp.Integer(1) * sp.Identity(1))
    c2 = replace(ctrl, candidates={"contact": replace(cand, steps=cand.steps[:-1] + (flipped,))})
    out = check_derivation(c2.lyapunov_derivation(), structures=loop.structures(), setpoint=True, loop=loop)
    assert out.steps[-1].verdict == "fails" and "value" in out.steps[-1].detail
    assert out.verdict == "fails"


def test_the_laws_own_steps_still_hold(imp_loop):
    ctrl, loop = imp_loop
    for deriv in (ctrl.closed_loop_derivation(), ctrl.lyapunov_derivation()):
        out = check_derivation(deriv, structures=loop.structures(), setpoint=True, loop=loop)
        assert out.verdict == "holds", [(s.justification[:40], s.detail) for s in out.steps if s.verdict != "holds"]
    D_cancel = ctrl.closed_loop[2]
    assert D_cancel.factor is D and D_cancel.kind == "cancel"


def test_impedance_nofs_anti_damped_free_direction_on_a_wall_is_not_certified():
    """B_d = diag(50, -5), b_e = 50 along y: B_d + B_e >= 0, but x_d (y = 0.41) is in free space, anti-damped in y."""
    run = run_inprocess(["verify", "impedance-nofs", "--robot", "planar2", "--gain", "K_d=diag(500,500)", "--gain",
                         "B_d=diag(50,-5)", "--environment", "wall:normal=0,1,offset=0.4,k=1e4,b=50",
                         "--target", "0.5,0.41", "--format", "json"])
    d = json.loads(run.stdout)
    assert run.code == 1 and d["verdict"] == "fails", d["verdict"]
    free = [c for c in d["claims"] if c["name"].startswith("B_d >= 0 (free-motion damping")]
    assert free and free[0]["verdict"] == "fails"
