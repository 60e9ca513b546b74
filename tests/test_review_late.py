"""Adversarial review of e97da80, bf75c04, 1b4b4ed, 9a77405 and 2d8eba7 (branch review-late).

The goal was a false verdict or certificate (a "holds" that is not true, a "refuted" whose counterexample is
not one, a bound below an attained value) or a crash on valid input, from:

* e97da80 -- pd's invariant-set check now refutes e -> 0 on arms whose g has zero rows (PUMA, UR5, Panda);
* bf75c04 -- pd_equilibrium evaluates g alone (``state_point`` + ``eval_polys``);
* 1b4b4ed -- ``sqrt_up`` / ``round_outward`` beyond the float range, ``PolyArray`` raising ModelError;
* 9a77405 -- the sentence (and JSON ``bounds.k_g_method``) naming the bound that decided k_g;
* 2d8eba7 -- ``ArcVertices.vertex_norms`` in batches of about VERTEX_BATCH vertex matrices.

Ground truth never comes from the code under review: gravity is Pinocchio's ``computeGeneralizedGravity``
(on the URDFs, and on Pinocchio models built from the DH files by tests/test_oracle.py's textbook
transforms), equilibria are scipy's ``fsolve`` of K_p (q - q_d) + g(q) = 0 with that gravity, exact checks
are done in python-flint / Fraction arithmetic, and the vertex batching is compared with itself unbatched.

Tests marked ``xfail(strict=True)`` are holes (they fail on the current code); the rest is what held.
"""

from __future__ import annotations

import json
import math
import random
import subprocess
from fractions import Fraction

import flint
import numpy as np
import pytest
import sympy as sp
from scipy.optimize import fsolve

import lyapkit as lk
from lyapkit.certify import bezier as Z
from lyapkit.certify import enclosure as E
from lyapkit.certify import norms as N
from lyapkit.certify.polyeval import PolyArray
from lyapkit.control import close_loop
from lyapkit.dynamics import derive_dynamics
from lyapkit.errors import ModelError
from lyapkit.lyapunov.analysis import analyze, pd_equilibrium
from lyapkit.models.dh import DHRow, chain_from_dh
from conftest import real_urdf_path, with_polys
from test_oracle import DH_FILES, pinocchio_from_dh


@pytest.fixture(autouse=True)
def _fresh_cache(tmp_path, monkeypatch):
    """A cache of its own per test: the sabotage tests must search, not re-verify an honest entry with a
    sabotaged box function (which then passes: the stored bound is above what the sabotage proves)."""
    monkeypatch.setenv("LYAPKIT_CACHE_DIR", str(tmp_path / "cache"))



pin = pytest.importorskip("pinocchio")

Rat = sp.Rational
GAINS = {"Kp": "100", "Kd": "20"}
_CACHE = {}


def _robot(name):
    """(lyapkit model, Pinocchio model) of a built-in DH robot or a real URDF."""
    if name not in _CACHE:
        if name in ("ur5", "panda"):
            path = str(real_urdf_path(name))
            _CACHE[name] = (lk.load_robot(path), pin.buildModelFromUrdf(path))
        else:
            _CACHE[name] = (lk.load_robot(name), pinocchio_from_dh(DH_FILES[name]))
    return _CACHE[name]


def _gravity(model):
    data = model.createData()
    return lambda q: pin.computeGeneralizedGravity(model, data, np.asarray(q, float)).copy()


def _point(cx, n):
    return [float(Fraction(v)) if isinstance(v, str) else float(v) for v in (cx["point"][f"q_d{i + 1}"]
                                                                              for i in range(n))]


# -- 1. e97da80: the invariant-set refutation -----------------------------------------------------------

@pytest.mark.parametrize("name", ["puma560", "ur5", "panda", "planar2"])
def test_invariant_set_refutation_is_genuine_against_pinocchio(name):
    """PUMA, UR5, Panda (g with zero rows: refuted since e97da80) and planar2: at the reported q_d (6 decimals)
    Pinocchio's g(q_d) is the reported residual (within the rounding of q_d) and is not zero, so q = q_d,
    qdot = 0 is really not an equilibrium; the zero rows of g are the reported zeros."""
    robot, model = _robot(name)
    th = analyze(close_loop(robot, "pd", GAINS)).theorem
    assert th["invariant_verdict"] == "fails"
    cx = th["invariant_counterexample"]
    q = _point(cx, robot.n)
    truth = _gravity(model)(q)
    value = np.array([float(Fraction(v)) for v in cx["value"]])
    assert np.max(np.abs(truth)) > 1.0
    assert np.allclose(value, truth, atol=1e-4 * max(1.0, np.max(np.abs(truth)))), (value, truth)
    assert all((v == "0") == (abs(t) < 1e-12) for v, t in zip(cx["value"], truth))


def test_invariant_set_symbolic_gains_and_no_gravity():
    """Symbolic gains (lyapkit derive pd): the PUMA is still refuted, at a point naming only q_d (G does not
    involve the gains); gravity 0 (PUMA, one-dof): holds; pd-gravity on the PUMA and the UR5: holds."""
    puma = _robot("puma560")[0]
    th = analyze(close_loop(puma, "pd")).theorem
    assert th["invariant_verdict"] == "fails"
    assert set(th["invariant_counterexample"]["point"]) == {f"q_d{i}" for i in range(1, 7)}
    for r in (lk.load_robot("puma560", params={"g": 0}), lk.load_robot("one-dof", params={"g": 0})):
        assert analyze(close_loop(r, "pd", GAINS)).theorem["invariant_verdict"] == "holds"
    for r in (puma, _robot("ur5")[0]):
        assert analyze(close_loop(r, "pd-gravity", GAINS)).theorem["invariant_verdict"] == "holds"


def test_invariant_set_zero_rows_with_g_vanishing_at_every_target_is_not_refuted():
    """Hand-edited planar2 models: g = (0, 0) (only zero rows, whose degrees are -1) holds, it is not refuted;
    g = (0, g_2) (one zero row) is refuted at a point where g_2 = m2 lc2 g cos(q1 + q2) is not zero."""
    r0 = lk.load_robot("planar2")
    R = r0.ring
    flat = with_polys(r0, g_poly=lambda g: [R.zero, R.zero])
    assert analyze(close_loop(flat, "pd", GAINS)).theorem["invariant_verdict"] == "holds"
    half = with_polys(r0, g_poly=lambda g: [R.zero, g[1]])
    th = analyze(close_loop(half, "pd", GAINS)).theorem
    assert th["invariant_verdict"] == "fails"
    q = _point(th["invariant_counterexample"], 2)
    assert abs(9.81 * 0.5 * math.cos(q[0] + q[1])) > 1e-3  # g2 of planar2 (m2 lc2 g cos(q1 + q2)), not zero


@pytest.mark.parametrize("name", ["panda", "stewart"])
def test_invariant_set_counterexample_lies_in_the_domain(name):
    """The claims hold 'only while q(t) stays in the joint-limit box' (the Panda's fingers) / the workspace box
    (the Stewart platform, all six pose coordinates; its model is singular at |theta| = pi/2). Both were
    inconclusive before e97da80 (their G has zero rows) and are now refuted at a q_d outside that box, where
    the model is not claimed to hold. G does not vanish inside the box either, so a point there exists.
    Was a hole (e97da80: Panda finger q_d8 = 1 m, limits [0, 1/25]; Stewart x = 3/4, box [-1/20, 1/20], z = 5/4,
    box [9/20, 11/20], theta = 1.97 rad past gimbal lock, box +-pi/18); fixed: the points are drawn in the box."""
    robot = _robot(name)[0] if name == "panda" else lk.load_robot("stewart")
    th = analyze(close_loop(robot, "pd", GAINS)).theorem
    assert th["invariant_verdict"] == "fails"
    q = _point(th["invariant_counterexample"], robot.n)
    platform = robot.chain.platform is not None
    for i, b in enumerate(robot.chain.bodies):
        if b.kind == "prismatic" or platform:
            lo, hi = (float(sp.sympify(v)) for v in b.limits)
            assert lo <= q[i] <= hi, (i + 1, q[i], (lo, hi))


# -- 2. bf75c04: the equilibrium q* ----------------------------------------------------------------------

@pytest.mark.parametrize("name", ["puma560", "ur5", "panda", "rp", "planar3", "one-dof"])
def test_pd_equilibrium_matches_an_independent_fixed_point(name):
    """q* of pd_equilibrium against fsolve of K_p (q - q_d) + g(q) = 0 with Pinocchio's g, at q_d = 0 and at a
    non-zero q_d, with a non-scalar K_p; the prismatic joints (rp, the Panda's fingers) too."""
    robot, model = _robot(name)
    g = _gravity(model)
    n = robot.n
    kp = [100 + 10 * i for i in range(n)]
    loop = close_loop(robot, "pd", {"Kp": "diag(" + ", ".join(map(str, kp)) + ")" if n > 1 else "100",
                                    "Kd": "20"})
    Kp = np.diag(kp).astype(float) if n > 1 else np.array([[100.0]])
    for qd in (np.zeros(n), np.linspace(0.3, -0.4, n)):
        if name == "panda":
            qd[-2:] = [0.01, 0.02]
        eq = pd_equilibrium(loop, list(qd))
        sol = fsolve(lambda q: Kp @ (q - qd) + g(q), qd, xtol=1e-13)
        assert np.max(np.abs(Kp @ (sol - qd) + g(sol))) < 1e-8
        assert np.max(np.abs(np.array(eq["q_star"]) - sol)) < 5e-9, (eq, sol)
        assert eq["at_target"] is False


# -- 3. 1b4b4ed: exact numbers beyond the float range -----------------------------------------------------

def _extremes():
    rng = random.Random(3)
    out = []
    for e in (-1000, -400, -330, -324, -320, -309, -308, -307, -300, 0, 300, 307, 308, 309, 400, 1000):
        for m in (1, 9, 17, 99999999, 10 ** 40 + 1, 10 ** 40 - 1):
            x = flint.fmpq(m) * flint.fmpq(10) ** e
            out += [x, x + flint.fmpq(1, 10 ** 1200), flint.fmpq(m, 3) * flint.fmpq(10) ** e, x * (1 - flint.fmpq(1, 10 ** 30))]
    out += [flint.fmpq(rng.randint(1, 10 ** rng.randint(1, 800)), rng.randint(1, 10 ** rng.randint(1, 800)))
            for _ in range(300)]
    out += [flint.fmpq(10 ** 400 + 1, 10 ** 400), flint.fmpq(10 ** 400 - 1, 10 ** 400), flint.fmpq(2 ** 1100 + 1, 2 ** 1100),
            flint.fmpq(1, 2 ** 1075), flint.fmpq(2 ** 1024), flint.fmpq(2 ** 1024 - 1), flint.fmpq(10) ** 308 * 18]
    return [x for x in out if x > 0]


def test_sqrt_up_and_round_outward_hold_at_extremes():
    """r * r >= x for sqrt_up, and round_outward(x, down) <= x <= round_outward(x, up) at 1..17 digits, for
    huge, tiny, negative values, many-digit numerators and denominators, powers of ten and values just around
    1e308 / 1e-308 / the subnormals; sqrt_up is also tight (within 1e-6 relative)."""
    for x in _extremes():
        r = E.sqrt_up(x)
        assert r * r >= x and r * r <= x * (1 + flint.fmpq(1, 10 ** 6)), x
        for y in (x, -x):
            for d in (1, 2, 9, 17):
                lo, hi = E.round_outward(y, False, d), E.round_outward(y, True, d)
                assert lo <= y <= hi
                assert hi - lo <= abs(y) * flint.fmpq(10) ** (2 - d)  # at most one digit lost
    assert E.sqrt_up(flint.fmpq(-5)) == 0 and E.sqrt_up(flint.fmpq(0)) == 0


def test_round_outward_beyond_4300_digits():
    """Was a hole (1b4b4ed): the exponent came from str(int) of the digits, which raises ValueError (Python's
    4300-digit limit) beyond 1e4300 or below 1e-4300. Fixed: it comes from the bit lengths."""
    for x in (flint.fmpq(10) ** 5000, flint.fmpq(1, 10 ** 5000), flint.fmpq(3, 7) * flint.fmpq(10) ** -4400):
        for up in (False, True):
            y = E.round_outward(x, up)
            assert (y >= x) if up else (y <= x)


def test_polyarray_refuses_a_coefficient_beyond_the_float_range_and_k_g_stays_sound():
    """PolyArray raises ModelError (not OverflowError) on a coefficient of 1e400; a 2R arm with masses 10^200
    (its k_g^2 coefficient sum is 1e400 and more, beyond the float range) gets a k_g at least the value of
    ||dg/dq||_2 at q = 0 and q = (pi/2, 0), computed exactly by hand (sympy rationals)."""
    ctx = flint.fmpq_mpoly_ctx.get(("x", "y"), "lex")
    x, y = ctx.gens()
    with pytest.raises(ModelError):
        PolyArray([x * flint.fmpq(10) ** 400 + y], 2)
    M = 10 ** 200
    rows = [DHRow(a=sp.Integer(1), mass=sp.Integer(M), com=sp.Matrix([Rat(-1, 2), 0, 0]),
                  inertia=sp.diag(1, 1, M)) for _ in range(2)]
    r = derive_dynamics(chain_from_dh("huge2", rows, gravity=sp.Matrix([0, Rat(-981, 100), 0])))
    kg = N.gravity_gradient_k(r)[0]
    q1, q2 = sp.symbols("q1 q2")
    gy = Rat(981, 100)
    P = M * gy * (Rat(1, 2) * sp.sin(q1)) + M * gy * (sp.sin(q1) + Rat(1, 2) * sp.sin(q1 + q2))
    H = sp.hessian(P, (q1, q2))
    for pt in ({q1: 0, q2: 0}, {q1: sp.pi / 2, q2: 0}, {q1: -sp.pi / 2, q2: 0}):
        ev = [abs(v) for v in H.subs(pt).eigenvals()]
        top = max(ev)
        assert sp.Rational(int(kg.p), int(kg.q)) >= top, (kg, top)


# -- 4. 9a77405: the sentence naming the bound that decided k_g, recheck -----------------------------------

def test_k_g_method_consistent_and_recheck(tmp_path):
    """verify pd on planar2: bounds.k_g_exact is the certificate's K_p - k_g I claim's k_g, the method names the
    vertex matrices (which do give finite bounds on planar2's boxes); recheck of the certificate recomputes
    every claim (no disagreement), and an edited k_g is rejected."""
    cert = tmp_path / "c.json"
    run = ["lyapkit"]
    p = subprocess.run(run + ["verify", "pd", "--robot", "planar2", "--gain", "Kp=100", "--gain", "Kd=20",
                              "--certificate", str(cert), "--format", "json"], capture_output=True, text=True)
    assert p.returncode == 1, p.stderr
    out = json.loads(p.stdout)
    c = json.loads(cert.read_text())
    claim = next(cl for cl in c["claims"] if cl["name"].startswith("K_p - k_g I"))
    assert out["bounds"]["k_g_exact"] == claim["data"]["k_g"]
    assert "norm search over" in out["bounds"]["k_g_method"]  # on planar2 the entry bounds decide its 3 boxes
    enc = E.InertiaEnclosure(lk.load_robot("planar2"), [[lk.load_robot("planar2").ring.diff(g, k) for k in range(2)]
                                                        for g in E.numeric_polys(lk.load_robot("planar2"),
                                                                                 lk.load_robot("planar2").g_poly)])
    t, _ = enc.arcs().vertex_norms(np.zeros((1, len(enc.dims))), np.full((1, len(enc.dims)), math.pi))
    assert np.isfinite(t).all()
    p = subprocess.run(["lyapkit", "recheck", str(cert), "--format", "json"], capture_output=True, text=True)
    r = json.loads(p.stdout)
    assert p.returncode == 1 and r["verdict"] == "fails" and "disagrees" not in p.stdout
    claim["data"]["k_g"] = "52763/2501"
    cert.write_text(json.dumps(c))
    p = subprocess.run(["lyapkit", "recheck", str(cert), "--format", "json"], capture_output=True, text=True)
    assert p.returncode == 1 and "disagrees" in p.stdout


def test_k_g_method_does_not_claim_vertex_matrices_that_were_not_used(monkeypatch):
    """A 9-joint revolute arm (every joint moves g): each box has 3^9 = 19,683 > MAX_VERTICES vertex matrices,
    so since 2d8eba7 vertex_norms returns t = inf on every box and gravity_boxes takes the Taylor vertex bound
    (_norm_vertex) or the entry bounds. The budgets are cut to keep the test short (unchanged, the same
    sentence after 3,967 boxes and 28 s). Was a hole (9a77405: the sentence named the vertex matrices whenever
    enc.arcs() existed); fixed: gravity_boxes counts the boxes the vertex bound decided."""
    rows = [DHRow(a=sp.Integer(1), alpha=(sp.pi / 2 if i % 3 == 1 else 0), mass=sp.Integer(1),
                  com=sp.Matrix([Rat(-1, 2), Rat(1, 7), 0]), inertia=sp.diag(Rat(1, 12), Rat(1, 12), Rat(1, 12)))
            for i in range(9)]
    r = derive_dynamics(chain_from_dh("r9", rows, gravity=sp.Matrix([0, Rat(-981, 100), 0])))
    monkeypatch.setattr(N, "NORM_BOXES", 40)
    monkeypatch.setattr(N, "GRAVITY_SPECTRUM_BOXES", 16)
    monkeypatch.setattr(N, "GRAVITY_BOXES", 16)
    finite = []
    orig = Z.ArcVertices.vertex_norms

    def counted(self, C, H):
        t, err = orig(self, C, H)
        finite.append(int(np.isfinite(t).sum()))
        return t, err

    monkeypatch.setattr(Z.ArcVertices, "vertex_norms", counted)
    kg, _, how = N.gravity_gradient_proof(r)
    assert finite and sum(finite) == 0  # no box got a vertex-matrix bound
    assert "norm search" in how
    assert "vertex matrices" not in how, how


# -- 5. 2d8eba7: vertex norms in batches -----------------------------------------------------------------

def _deg2_planar2():
    r0 = lk.load_robot("planar2", symbolic=False)
    R = r0.ring
    V = 3 * sp.cos(2 * r0.q[0]) * sp.sin(r0.q[1])
    add = [R.reduce(R.from_expr(sp.expand(sp.expand_trig(sp.diff(V, q))))) for q in r0.q]
    return with_polys(r0, g_poly=lambda g: [R.reduce(g[i] + add[i]) for i in range(2)])


def _gravity_enclosure(robot):
    R = robot.ring
    g = E.numeric_polys(robot, robot.g_poly)
    return E.InertiaEnclosure(robot, [[R.diff(g[a], k) for k in range(robot.n)] for a in range(robot.n)],
                              name="dg/dq")


@pytest.mark.parametrize("name", ["puma560", "deg2"])
def test_batched_vertex_norms_equal_unbatched(name, monkeypatch):
    """Boxes in random order with duplicates (adjacent and far apart), boxes sharing all dims but one, and (deg2:
    K = [2, 1]) boxes too wide for the control points mixed in: the batched t and err (batches of 1, 2, 3 and 7
    boxes) equal the unbatched ones box by box, and each equals the box evaluated alone."""
    enc = _gravity_enclosure(lk.load_robot("puma560") if name == "puma560" else _deg2_planar2())
    av = enc.arcs()
    d = len(enc.dims)
    V = math.prod(3 if k == 1 else 2 * k + 1 for k in av.K)
    rng = np.random.default_rng(7)
    nb = 30
    C = np.round(rng.uniform(-3, 3, (nb, d)) * 4) / 4
    H = rng.choice([0.1, 0.5, 1.5, 1.9, 2.1, 3217 / 1024], (nb, d))
    C[5:10], H[5:10] = C[0], H[0]
    H[5:10, -1] = [0.2, 0.3, 0.2, 0.4, 0.5]
    C[20], H[20] = C[3], H[3]
    C[21], H[21] = C[20], H[20]
    C[29], H[29] = C[5], H[5]
    perm = rng.permutation(nb)
    C, H = C[perm], H[perm]
    monkeypatch.setattr(Z, "VERTEX_BATCH", 10 ** 9)
    t0, e0 = av.vertex_norms(C, H)
    if name == "deg2":
        assert np.isinf(t0).any() and np.isfinite(t0).any()
    for k in (1, 2, 3, 7):
        monkeypatch.setattr(Z, "VERTEX_BATCH", k * V)
        t, e = av.vertex_norms(C, H)
        assert np.array_equal(t, t0) and np.array_equal(e, e0), k
    for b in range(0, nb, 4):
        t1, e1 = av.vertex_norms(C[b:b + 1], H[b:b + 1])
        assert t1[0] == t0[b] and np.array_equal(e1[0], e0[b])
