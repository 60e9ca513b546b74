"""Parsing the ``simulate`` command's options: trajectory specs, states, per-joint values, output paths.

All user text goes through the safe parser (:mod:`lyapkit.parse`); every error
is one :class:`~lyapkit.errors.InputError` line naming the option.
"""

from __future__ import annotations

import os

from ..errors import InputError
from ..parse import spec_items

__all__ = ["check_writable", "float_vector", "parse_trajectory", "parse_x0"]


def check_writable(opt, path):
    """An output file's directory must exist and be writable, checked before any work is done."""
    d = os.path.dirname(os.path.abspath(path))
    if os.path.isdir(path):
        raise InputError(f"{opt} {path}: is a directory")
    if not os.path.isdir(d):
        raise InputError(f"{opt} {path}: directory {d} does not exist")
    if not os.access(d, os.W_OK):
        raise InputError(f"{opt} {path}: directory {d} is not writable")


def float_vector(text, n, what):
    """One value (for every joint) or n values, each a finite real number (safe parser)."""
    from ..parse import parse_reals

    vals = parse_reals(text, what=what)
    if len(vals) == 1:
        vals = vals * n
    if len(vals) != n:
        raise InputError(f"{what}: expected 1 or {n} values, got {len(vals)}")
    return vals


def parse_trajectory(spec, model):
    """--trajectory setpoint:q=... | sine:amp=...,freq=...[,offset=...]."""
    from .system import Reference

    kind, sep, rest = spec.partition(":")
    kind = kind.strip()
    if kind not in ("setpoint", "sine"):
        raise InputError(f"--trajectory: expected setpoint:q=... or sine:amp=...,freq=..., got '{spec}'")
    items = spec_items(rest, "--trajectory") if rest.strip() else {}
    n = model.n
    allowed = {"setpoint": ("q",), "sine": ("amp", "freq", "offset")}[kind]
    for k in items:
        if k not in allowed:
            raise InputError(f"--trajectory {kind}: unknown key '{k}' (expected {', '.join(allowed)})")
    vals = {k: float_vector(v, n, f"--trajectory {k}") for k, v in items.items()}
    if kind == "setpoint":
        if "q" not in vals:
            raise InputError("--trajectory setpoint: give q=... (one value or one per joint)")
        return Reference.setpoint(vals["q"])
    return Reference.sine(n, vals.get("amp"), vals.get("freq"), vals.get("offset"))


def parse_x0(text, n):
    """--x0 q=...,qd=... (qd defaults to zero) as a state vector."""
    if text is None:
        return None
    items = spec_items(text, "--x0")
    for k in items:
        if k not in ("q", "qd"):
            raise InputError(f"--x0: unknown key '{k}' (expected q=... and qd=...)")
    q = float_vector(items["q"], n, "--x0 q") if "q" in items else [0.0] * n
    qd = float_vector(items["qd"], n, "--x0 qd") if "qd" in items else [0.0] * n
    return q + qd
