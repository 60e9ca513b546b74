"""Exceptions raised by lyapkit.

Every exception is a :class:`LyapkitError` and also subclasses the builtin that
fits it, so callers may catch either (the python-control convention).
The command line turns any ``LyapkitError`` into one line on stderr and exit
code 2.
"""

__all__ = ["LyapkitError", "InputError", "ModelError", "SolverError"]


class LyapkitError(Exception):
    """Base class of every error lyapkit raises on purpose."""


class InputError(LyapkitError, ValueError):
    """Text, an option or a file field that cannot be used as given."""


class ModelError(LyapkitError, ValueError):
    """A robot model that is physically or structurally invalid."""


class SolverError(LyapkitError, RuntimeError):
    """A numerical solver that failed or returned something unusable."""
