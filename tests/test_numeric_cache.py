"""The disk cache of the numeric model (lyapkit.models.manipulator.NumericDynamics): a later process loads the
compiled library or the saved CasADi function of the same model instead of building its SX graph (the Panda:
3.3 s -> 0.6 s), and refuses an entry that is not this model's."""

from __future__ import annotations

import json

import numpy as np
import pytest

import lyapkit as lk
from lyapkit.models.manipulator import NumericDynamics, _numeric_index
from lyapkit.simulate.compile import find_compiler, library_dir


@pytest.fixture
def cache(tmp_path, monkeypatch):
    monkeypatch.setenv("LYAPKIT_CACHE_DIR", str(tmp_path))
    return tmp_path


def _close(nd, robot):
    q, qd = np.array([0.4, -1.1]), np.array([0.3, 0.9])
    want = robot.evaluate([0.4, -1.1], [0.3, 0.9], exact=True)
    got = nd(q, qd)
    return all(np.allclose(got[k], want[k], rtol=1e-12, atol=1e-12) for k in ("D", "C", "g", "Cqd"))


@pytest.mark.parametrize("compiling", [True, False])
def test_a_later_build_loads_the_cached_function(cache, monkeypatch, compiling):
    if compiling and find_compiler() is None:
        pytest.skip("no C compiler")
    if not compiling:
        monkeypatch.setenv("LYAPKIT_NO_COMPILE", "1")
    first = NumericDynamics(lk.load_robot("planar2"))
    robot = lk.load_robot("planar2")  # a new model object: nothing kept in memory
    again = NumericDynamics(robot)
    assert "cached" in again.note if compiling else "loaded from the cache" in again.note
    assert "cached" not in first.note and "loaded from the cache" not in first.note
    assert again.compiled == compiling and _close(again, robot)
    if not compiling:
        assert "LYAPKIT_NO_COMPILE" in again.note  # why it is interpreted is kept


def _swap(cache, src_robot, dst_robot, compiling):
    """Point dst_robot's index entry at src_robot's file (both built first)."""
    NumericDynamics(src_robot)
    NumericDynamics(dst_robot)
    src, dst = _numeric_index(src_robot, compiling), _numeric_index(dst_robot, compiling)
    data = json.loads(src.read_text())
    if not compiling:  # a saved function is named by its own index: copy the other model's file over it
        (library_dir() / dst.with_suffix(".casadi").name).write_bytes((library_dir() / data["saved"]).read_bytes())
        data["saved"] = dst.with_suffix(".casadi").name
    dst.write_text(json.dumps(data))


@pytest.mark.parametrize("compiling", [True, False])
def test_another_models_function_is_refused(cache, monkeypatch, capsys, compiling):
    """An index entry (or a saved function) of another model with as many joints: the values at the check's
    state differ, the entry is refused with a warning and the function is built afresh."""
    if compiling and find_compiler() is None:
        pytest.skip("no C compiler")
    if not compiling:
        monkeypatch.setenv("LYAPKIT_NO_COMPILE", "1")
    _swap(cache, lk.load_robot("planar2", {"m2": "7", "l1": "0.3"}), lk.load_robot("planar2"), compiling)
    capsys.readouterr()
    robot = lk.load_robot("planar2")
    nd = NumericDynamics(robot)
    assert "refused" in capsys.readouterr().err
    assert "loaded from the cache" not in nd.note and _close(nd, robot)
    assert _close(NumericDynamics(lk.load_robot("planar2")), robot)  # the entry was rewritten for this model
    assert capsys.readouterr().err == ""


@pytest.mark.parametrize("entry", [
    {"library": "../../etc/lyapkit_dynamics_2-0123456789abcdef01234567.so", "name": "lyapkit_dynamics_2"},
    {"library": "lyapkit_dynamics_3-0123456789abcdef01234567.so", "name": "lyapkit_dynamics_2"},
    {"saved": "numeric-00000000000000000000000000000000.casadi", "name": "lyapkit_dynamics_2"},
    {"saved": 5, "name": "lyapkit_dynamics_2"},
    {"name": "lyapkit_dynamics_2"},
    [],
])
def test_malformed_entries_are_ignored(cache, entry):
    robot = lk.load_robot("planar2")
    index = _numeric_index(robot, find_compiler() is not None)
    index.parent.mkdir(parents=True, exist_ok=True)
    index.write_text(json.dumps(entry))
    nd = NumericDynamics(robot)
    assert "cached" not in nd.note and "loaded from the cache" not in nd.note and _close(nd, robot)


def test_a_broken_saved_function_is_rebuilt(cache, monkeypatch):
    monkeypatch.setenv("LYAPKIT_NO_COMPILE", "1")
    robot = lk.load_robot("planar2")
    NumericDynamics(robot)
    saved = library_dir() / _numeric_index(robot, False).with_suffix(".casadi").name
    assert saved.is_file()
    saved.write_bytes(saved.read_bytes()[:100])  # truncated
    nd = NumericDynamics(lk.load_robot("planar2"))
    assert "loaded from the cache" not in nd.note and _close(nd, robot)
