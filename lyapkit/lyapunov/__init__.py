"""Lyapunov analysis: candidates, Vdot along the closed loop, Q, theorem."""

from .analysis import LyapunovAnalysis, analyze, lyapunov_matrix

__all__ = ["LyapunovAnalysis", "analyze", "lyapunov_matrix"]
