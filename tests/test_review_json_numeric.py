"""Review of the JSON strings written from the polynomials and of the numeric model's disk cache: regressions.

The cache's holes: two models whose canonical texts agree but whose parameters are listed in another order
shared one entry, and the spot check (with qd_3 = 0) did not see the difference in joint 3's friction; a library
refused by the spot check was reloaded from the same file ("building it afresh" it said); a truncated library
killed the process (SIGBUS in dlopen); a directory at a library's path raised IsADirectoryError; and a compiler
missing once left the model interpreted for good. Cases that load a library run in a subprocess: dlopen of a
path loaded before in this process returns the library already loaded, whatever is on disk now.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from fractions import Fraction
from pathlib import Path

import numpy as np
import pytest
import sympy as sp

import lyapkit as lk
from lyapkit.models.manipulator import NumericDynamics, _numeric_index, _spot_check
from lyapkit.report.dynamics import _json_text
from lyapkit.simulate.compile import find_compiler, library_dir

ROOT = Path(__file__).resolve().parents[1]

_ARM = '''name = "{name}"
convention = "standard"
gravity = [0, "-g", 0]

[params]
{params}
g = 9.81
''' + '''
[[joint]]
type = "revolute"
a = 1
mass = 1
com = ["-1/2", 0, 0]
inertia = [0, 0, "1/12"]
''' * 2 + '''
[[joint]]
type = "revolute"
a = 1
mass = 1
com = ["-1/2", 0, 0]
inertia = [0, 0, "1/12"]
friction = "{f3}"
'''


def _arms(tmp_path):
    """Two 3R arms whose canonical texts are the same: joint 3's friction is fa = 1 in one and fb = 2 in the
    other, the parameter listed first in both (the model's variable _p0)."""
    x, y = tmp_path / "x.toml", tmp_path / "y.toml"
    x.write_text(_ARM.format(name="x", params="fa = 1\nfb = 2", f3="fa"))
    y.write_text(_ARM.format(name="y", params="fb = 2\nfa = 1", f3="fb"))
    return str(x), str(y)


@pytest.fixture
def cache(tmp_path, monkeypatch):
    monkeypatch.setenv("LYAPKIT_CACHE_DIR", str(tmp_path / "cache"))
    monkeypatch.delenv("LYAPKIT_NO_COMPILE", raising=False)
    monkeypatch.delenv("CC", raising=False)
    return tmp_path / "cache"


def _tau_error(robot, nd):
    q, qd, qdd = [0.1, 0.2, 0.3], [0.5, -0.4, 1.0], [0.3, 0.0, -0.2]
    want = robot.evaluate([Fraction(v) for v in q], [Fraction(v) for v in qd], [Fraction(v) for v in qdd])
    return float(np.abs(nd(q, qd, qdd)["tau"] - want["tau"]).max())


@pytest.mark.parametrize("compiling", [True, False])
def test_models_differing_in_parameter_order_do_not_share_a_numeric_function(cache, tmp_path, monkeypatch,
                                                                           compiling):
    if compiling and find_compiler() is None:
        pytest.skip("no C compiler")
    if not compiling:
        monkeypatch.setenv("LYAPKIT_NO_COMPILE", "1")
    x, y = (lk.load_robot(p) for p in _arms(tmp_path))
    assert x.B_poly == y.B_poly and x.params == y.params  # the same polynomials in _p0, the same values by name
    NumericDynamics(x)
    assert _numeric_index(x, compiling) != _numeric_index(y, compiling)
    nd = NumericDynamics(y)
    assert "cached" not in nd.note and "loaded from the cache" not in nd.note
    assert _tau_error(y, nd) < 1e-12  # was 1.0 = (fb - fa) qd_3: x's friction


def test_the_spot_check_sees_every_joints_friction(cache, tmp_path, monkeypatch):
    """The state of the check had qd_3 = 0: a function whose B_3 is another model's passed it."""
    monkeypatch.setenv("LYAPKIT_NO_COMPILE", "1")
    x, y = (lk.load_robot(p) for p in _arms(tmp_path))
    assert _spot_check(y, NumericDynamics(x).fn) is not None


def _python(code, cache, **env):
    """Run ``code`` in a fresh python with the worktree's lyapkit and the cache ``cache``."""
    full = {**os.environ, "PYTHONPATH": str(ROOT), "LYAPKIT_CACHE_DIR": str(cache), **env}
    full.pop("LYAPKIT_NO_COMPILE", None)
    return subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=full, timeout=300,
                          cwd=str(ROOT))


_EVALUATE = """
import numpy as np, lyapkit as lk
from fractions import Fraction as F
r = lk.load_robot({name!r})
nd = r.numeric()
q, qd, qdd = [0.3, -0.7, 1.1], [0.5, -0.4, 1.0], [0.3, 0.0, -0.2]
want = r.evaluate([F(v) for v in q], [F(v) for v in qd], [F(v) for v in qdd])
got = nd(q, qd, qdd)
print(max(float(np.abs(np.asarray(got[k]) - want[k]).max()) for k in ("D", "C", "g", "Cqd", "tau")))
print(nd.note)
"""


def _evaluate(name, cache):
    res = _python(_EVALUATE.format(name=name), cache)
    assert res.returncode == 0, (res.returncode, res.stderr[-2000:])
    err, note = res.stdout.strip().splitlines()[-2:]
    return float(err), note, res.stderr


def _library(cache, name):
    """The compiled library of a model built in a subprocess (its index entry's file)."""
    data = json.loads(_numeric_index(lk.load_robot(name), True).read_text())  # cache: the fixture's setting
    return library_dir() / data["library"]


def _replace(path, data):
    """Write ``data`` at ``path`` as a new file (a library loaded elsewhere keeps its pages)."""
    tmp = path.with_name(path.name + ".new")
    tmp.write_bytes(data)
    os.replace(tmp, path)


@pytest.fixture
def built(cache):
    """planar3 compiled into the cache (in a subprocess)."""
    if find_compiler() is None:
        pytest.skip("no C compiler")
    assert _evaluate("planar3", cache)[0] < 1e-9
    return cache


def test_a_refused_library_is_compiled_afresh(built, tmp_path):
    """The library at planar3's own name edited into another 3-joint model's: the entry is refused, and the
    function is compiled afresh, not loaded again from the same file."""
    x, _ = _arms(tmp_path)
    assert _evaluate(x, built)[0] < 1e-9
    _replace(_library(built, "planar3"), _library(built, x).read_bytes())
    err, note, stderr = _evaluate("planar3", built)
    assert "refused" in stderr
    assert err < 1e-9, note  # was 10: the refused file, loaded again


def test_a_truncated_library_does_not_kill_the_process(built):
    lib = _library(built, "planar3")
    _replace(lib, lib.read_bytes()[:4000])
    err, note, _ = _evaluate("planar3", built)  # was SIGBUS (return code -7) in dlopen
    assert err < 1e-9 and note.startswith("compiled C")


def test_a_truncated_library_without_an_index_entry_does_not_kill_the_process(built):
    lib = _library(built, "planar3")
    for index in built.glob("numeric-*.json"):
        index.unlink()
    _replace(lib, lib.read_bytes()[:4000])
    err, note, _ = _evaluate("planar3", built)  # the compile cache's own look-up (compile_source)
    assert err < 1e-9 and note.startswith("compiled C")


def test_a_directory_at_a_librarys_path_is_no_traceback(built):
    lib = _library(built, "planar3")
    for index in built.glob("numeric-*.json"):
        index.unlink()
    lib.unlink()
    lib.mkdir()
    err, note, _ = _evaluate("planar3", built)  # was IsADirectoryError from path.unlink
    assert err < 1e-9


def test_a_compiler_missing_once_is_not_recorded(cache, monkeypatch):
    """A compile that failed (no compiler, here) is not stored as the model's interpreted function: with a
    compiler the next build compiles, instead of loading the interpreted one with its stale reason."""
    if find_compiler() is None:
        pytest.skip("no C compiler")
    monkeypatch.setenv("CC", "/nonexistent/cc")
    first = NumericDynamics(lk.load_robot("planar2"))
    assert "no C compiler" in first.note
    monkeypatch.delenv("CC")
    again = NumericDynamics(lk.load_robot("planar2"))
    assert again.compiled and "no C compiler" not in again.note


def test_json_strings_of_a_symbolic_spatial_arm_with_a_prismatic_joint_are_its_polynomials(tmp_path):
    """Commit 1 held: negative and fractional coefficients, a prismatic joint, symbolic parameters: every
    string written from the polynomials parses back (sympy) to the model's exact entry."""
    path = tmp_path / "odd.toml"
    path.write_text('''name = "odd"
convention = "standard"
gravity = [0, "-g", "-g/3"]

[params]
m1 = 1
mA_b = "3/7"
Ix = "5/3"
lam = 0.25
g = 9.81
E1 = 2

[[joint]]
type = "revolute"
alpha = "pi/2"
a = "-lam"
mass = "m1"
com = [0, "lam/2", "-lam"]
inertia = ["Ix", "Ix/3", 0]
motor_inertia = "1/5"
gear_ratio = -2

[[joint]]
type = "prismatic"
alpha = "-pi/2"
mass = "mA_b"
com = ["1/3", 0, "-E1"]
inertia = ["Ix", 0, "Ix"]

[[joint]]
type = "revolute"
a = "E1"
d = "-1/2"
alpha = "pi/2"
mass = "m1"
com = [0, "-lam", 0]
inertia = [1, 2, 3]
''')
    robot = lk.load_robot(str(path))
    assert robot.symbolic
    R, n = robot.ring, robot.n
    names = {str(s): s for s in (*R.q, *R.qd, *R.params)}
    data = _json_text(robot)
    pairs = [(data["g"][i], robot.g_poly[i]) for i in range(n)] + [(data["Cqd"][i], robot.Cqd_poly[i])
                                                                  for i in range(n)]
    pairs += [(data[k][i][j], getattr(robot, f"{k}_poly")[i][j]) for k in ("D", "C") for i in range(n)
              for j in range(n)]
    for text, p in pairs:
        assert R.reduce(R.from_expr(sp.parse_expr(text, local_dict=names)) - p).is_zero(), text


def test_models_differing_in_parameter_order_have_different_hashes(tmp_path):
    """The hole was in the canonical text itself, which every cache key and a certificate's model hash are made
    of: it named the parameters' variables by position (_p0) and listed the values by name, so the two arms had
    one text. It now says which symbol each variable is."""
    from lyapkit.certify.subject import model_hash
    from lyapkit.models.canonical import canonical_model

    x, y = (lk.load_robot(p) for p in _arms(tmp_path))
    assert x.B_poly == y.B_poly and x.params == y.params
    assert canonical_model(x) != canonical_model(y) and model_hash(x) != model_hash(y)
    again = lk.load_robot(_arms(tmp_path)[0])
    assert model_hash(again) == model_hash(x)  # the same model, the same hash
