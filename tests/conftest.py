"""Shared fixtures: locations of the real URDFs shipped by example-robot-data."""

from __future__ import annotations

import os
import subprocess
import sys
import time
import traceback
from dataclasses import dataclass
from pathlib import Path

import pytest


@pytest.fixture(autouse=True, scope="session")
def _private_cache(tmp_path_factory):
    """Bounds and compiled closed loops go to a per-session cache, not the user's (tests stay hermetic)."""
    if "LYAPKIT_CACHE_DIR" not in os.environ:
        os.environ["LYAPKIT_CACHE_DIR"] = str(tmp_path_factory.mktemp("lyapkit-cache"))
    yield


def robots_dir() -> Path | None:
    """example-robot-data's robots/ directory (shipped in the cmeel prefix)."""
    candidates = []
    for entry in map(Path, sys.path):
        candidates.append(entry / "cmeel.prefix" / "share" / "example-robot-data" / "robots")
    try:
        import pinocchio

        candidates.append(Path(pinocchio.__file__).resolve().parents[3] / "share" / "example-robot-data" / "robots")
    except ImportError:
        pass
    return next((c for c in candidates if (c / "ur_description").is_dir()), None)


REAL_URDFS = {
    "ur5": "ur_description/urdf/ur5_robot.urdf",
    "panda": "panda_description/urdf/panda.urdf",
}


def real_urdf_path(name: str) -> Path:
    base = robots_dir()
    path = base / REAL_URDFS[name] if base else None
    if path is None or not path.is_file():
        pytest.skip(f"example-robot-data URDF for {name} not found")
    return path


def states_within_limits(robot, samples, seed, corners=1 / 3):
    """(Q, rng): ``samples`` random configurations, revolute joints anywhere on the circle, prismatic joints within
    their limits with the first ``corners`` of the rows at the limits themselves (alternately lower and upper);
    the generator (seeded with ``seed``) is returned for the velocities."""
    import numpy as np

    rng = np.random.default_rng(seed)
    Q = rng.uniform(-np.pi, np.pi, (samples, robot.n))
    k = int(samples * corners)
    for i, b in enumerate(robot.chain.bodies):
        if b.kind == "prismatic":
            lo, hi = float(b.limits[0]), float(b.limits[1])
            Q[:, i] = rng.uniform(lo, hi, samples)
            Q[:k:2, i], Q[1:k:2, i] = lo, hi
    return Q, rng


@dataclass(frozen=True)
class Run:
    """The outcome of one CLI run (subprocess or in-process)."""

    code: int
    stdout: str
    stderr: str
    seconds: float = 0.0


def cli_env():
    """Environment for CLI subprocesses: UTF-8 output, a fixed terminal width."""
    env = dict(os.environ)
    env.update(PYTHONIOENCODING="utf-8", PYTHONUTF8="1", COLUMNS="100")
    return env


def cli_subprocess(cmd, cwd, timeout=120):
    """Run a command line (list) in a fresh interpreter and time it."""
    t0 = time.perf_counter()
    p = subprocess.run(cmd, cwd=cwd, capture_output=True, text=True, encoding="utf-8", env=cli_env(),
                       timeout=timeout)
    return Run(p.returncode, p.stdout, p.stderr, time.perf_counter() - t0)


def run_inprocess(args):
    """Run ``lyapkit ARGS`` with CliRunner; an escaped exception goes to stderr as a traceback."""
    from click.testing import CliRunner

    from lyapkit.cli import main

    t0 = time.perf_counter()
    result = CliRunner().invoke(main, list(args), prog_name="lyapkit")
    stderr = result.stderr
    if result.exception is not None and not isinstance(result.exception, SystemExit):
        stderr += "".join(traceback.format_exception(*result.exc_info))
    return Run(result.exit_code, result.stdout, stderr, time.perf_counter() - t0)


def with_polys(robot, **edits):
    """A new Manipulator like ``robot`` with some exact forms replaced (a model edited by hand; the model's own
    forms are read-only). Each edit is a form or a function of the model's form returning the new one, e.g.
    ``C_poly=lambda C: ...``; nested tuples come back as nested lists to edit."""
    import lyapkit as lk

    def lists(x):
        return [lists(v) for v in x] if isinstance(x, tuple) else x

    fields = dict(name=robot.name, chain=robot.chain, ring=robot.ring, params=robot.params,
                  symbolic=robot.symbolic, D_poly=robot.D_poly, C_poly=robot.C_poly, g_poly=robot.g_poly,
                  P_poly=robot.P_poly, J_poly=robot.J_poly, B_poly=robot.B_poly, dD_poly=robot.dD_poly,
                  substituted=robot.substituted)
    for k, v in edits.items():
        fields[k] = v(lists(fields[k])) if callable(v) else v
    return lk.Manipulator(**fields)
