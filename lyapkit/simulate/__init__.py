"""Closed-loop simulation with CasADi functions generated from the model's symbols.

Only the translation and the compiled right-hand side exist so far; the
`simulate` command, integrators, batches and plots are issue 5's remaining work.
"""

from .translate import closed_loop_rhs, sine_trajectory, to_casadi

__all__ = ["closed_loop_rhs", "sine_trajectory", "to_casadi"]
