"""lyapkit: symbolic derivation and Lyapunov verification of robot controllers.

>>> import lyapkit as lk
>>> robot = lk.load_robot("planar2")
>>> [c.verdict for c in lk.run_checks(robot)][:3]
['holds', 'holds', 'holds']
"""

from .dynamics import derive_dynamics
from .errors import InputError, LyapkitError, ModelError, SolverError
from .models import BUILTIN_ROBOTS, Body, Chain, load_chain, load_robot, planar2, puma560, robots_table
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

__version__ = "0.1.0"

__all__ = [
    "BUILTIN_ROBOTS", "Body", "Chain", "CheckResult", "FAILS", "HOLDS", "INCONCLUSIVE", "InputError",
    "LyapkitError", "Manipulator", "ModelError", "SolverError", "check_coriolis_consistency",
    "check_energy_identity", "check_lagrangian", "check_positive_definite", "check_regressor",
    "check_skew_symmetry", "check_symmetric", "derive_dynamics", "load_chain", "load_robot", "planar2",
    "puma560", "robots_table", "run_checks",
]
