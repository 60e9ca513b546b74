"""Closed-loop simulation with CasADi functions generated from the model's symbols.

* :mod:`.translate`: sympy -> CasADi, the model's exact polynomials -> SX;
* :mod:`.system`: plant, controller, reference and Lyapunov candidate as CasADi functions;
* :mod:`.compile`: C code generation with an on-disk cache (interpreted fallback);
* :mod:`.run`: CVODES and fixed-step RK4 (zero-order hold), batches through ``map``;
* :mod:`.trajectory`: the :class:`Trajectory` and the checks on a run;
* :mod:`.plot`: figures (PNG, PDF, SVG).
"""

from .api import certificate_for, simulate, simulate_batch
from .run import DIVERGENCE_BOUND, Simulator
from .system import ClosedLoopSystem, Reference
from .trajectory import Trajectory, check_envelope, check_monotone
from .translate import closed_loop_rhs, sine_trajectory, to_casadi

__all__ = ["simulate", "simulate_batch", "certificate_for", "Simulator", "ClosedLoopSystem", "Reference",
           "Trajectory", "check_monotone", "check_envelope", "closed_loop_rhs", "sine_trajectory", "to_casadi",
           "DIVERGENCE_BOUND"]
