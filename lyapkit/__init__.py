"""lyapkit: symbolic derivation and Lyapunov verification of robot controllers.

>>> import lyapkit as lk
>>> robot = lk.load_robot("planar2")
>>> [c.verdict for c in lk.run_checks(robot)][:3]
['holds', 'holds', 'holds']
"""

from .dynamics import derive_dynamics, load_robot, planar2, puma560
from .errors import InputError, LyapkitError, ModelError, SolverError
from .kinematics import task_space
from .models import BUILTIN_ROBOTS, Body, Chain, load_chain, robots_table
from .models.manipulator import Manipulator
from .properties import (
    check_coriolis_consistency,
    check_energy_identity,
    check_lagrangian,
    check_positive_definite,
    check_regressor,
    check_skew_symmetry,
    check_symmetric,
    run_checks,
)
from .verdict import FAILS, HOLDS, INCONCLUSIVE, CheckResult


def recheck(certificate):
    """Re-verify a saved certificate (JSON text, dict or Certificate) without any solver."""
    from .certify import recheck as _recheck

    return _recheck(certificate)


def verify(loop, candidate=None, **kw):
    """Certify a closed loop with numeric gains (see :func:`lyapkit.certify.verify.verify`)."""
    from .certify.verify import verify as _verify

    return _verify(loop, candidate, **kw)


def close_loop(robot, controller, gains=None, **kw):
    """Close a controller around a robot (see :func:`lyapkit.control.close_loop`)."""
    from .control import close_loop as _close_loop

    return _close_loop(robot, controller, gains, **kw)


def parse_environment(text, m, coords=None):
    """A contact environment from a spec (see :func:`lyapkit.control.environment.parse_environment`)."""
    from .control.environment import parse_environment as _parse_environment

    return _parse_environment(text, m, coords)


def analyze(loop, candidate=None):
    """Machine-checked Lyapunov analysis (see :func:`lyapkit.lyapunov.analyze`)."""
    from .lyapunov import analyze as _analyze

    return _analyze(loop, candidate)


def certify_workspace(robot, box=None, **kw):
    """Certified workspace of a platform (see :func:`lyapkit.certify.workspace.certify_workspace`)."""
    from .certify.workspace import certify_workspace as _certify_workspace

    return _certify_workspace(robot, box, **kw)


__version__ = "0.1.0"

__all__ = [
    "BUILTIN_ROBOTS", "Body", "Chain", "CheckResult", "FAILS", "HOLDS", "INCONCLUSIVE", "InputError",
    "LyapkitError", "Manipulator", "ModelError", "SolverError", "check_coriolis_consistency",
    "check_energy_identity", "check_lagrangian", "check_positive_definite", "check_regressor",
    "check_skew_symmetry", "check_symmetric", "derive_dynamics", "load_chain", "load_robot", "planar2",
    "puma560", "robots_table", "run_checks", "recheck", "verify", "close_loop", "analyze",
    "task_space", "parse_environment", "certify_workspace",
]
