"""joint-stiffness with K_s frozen at the set point: see :mod:`lyapkit.control.laws.joint_stiffness`."""

from __future__ import annotations

from .joint_stiffness import frozen

__all__ = ["controller"]


def controller():
    return frozen()
