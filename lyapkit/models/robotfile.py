"""The robot file format: a DH or MDH table with inertial data, in TOML.

Example (Spong's planar elbow, shipped as ``planar2.toml``)::

    name = "planar2"
    convention = "standard"          # or "modified"
    gravity = [0, "-g", 0]           # acceleration in the base frame

    [params]                         # symbols and their default values
    m1 = 1
    l1 = 1
    lc1 = 0.5
    g = 9.81

    [[joint]]
    type = "revolute"                # or "prismatic"
    a = "l1"                         # DH a, alpha, d, theta: numbers or expressions
    mass = "m1"
    com = ["lc1 - l1", 0, 0]         # in the link frame
    inertia = [0, 0, "I1"]           # [Ixx, Iyy, Izz], [Ixx, Iyy, Izz, Ixy, Iyz, Ixz] or 3x3, about the com
    motor_inertia = 0                # rotor inertia Jm; the joint sees Jm * gear_ratio^2
    gear_ratio = 1
    friction = 0                     # viscous, joint side
    motor_friction = 0               # viscous, motor side (reflected by gear_ratio^2)
    limits = [-3.14, 3.14]           # required for prismatic joints in bounds over q

Any value may be a number or a string holding an expression of the
parameters (parsed by the safe parser :mod:`lyapkit.parse`, never eval).
Numbers are exact: 0.1 is 1/10. Every number, in a TOML number or in an
expression, is 0 or of magnitude 1e-15 to 1e15 (:func:`lyapkit.parse.check_range`).
"""

from __future__ import annotations

from pathlib import Path

import sympy as sp

from ..errors import InputError, ModelError
from ..parse import TomlFloat, parse_expr, parse_toml
from .chain import PRISMATIC, REVOLUTE, validate_chain, validate_link
from .dh import MODIFIED, STANDARD, DHRow, chain_from_dh

__all__ = ["load_robot_file", "parse_robot_toml", "inertia_tensor", "file_name", "file_notes"]

_RESERVED = __import__("re").compile(r"(q|qd|qdd|qdot|qddot|q_d|qdot_d|qddot_d|qdddot_d|s|c|p)\d+|_.*|pi_.*")

_TOP_KEYS = {"name", "description", "convention", "gravity", "params", "joint", "source", "notes"}
_JOINT_KEYS = {"type", "name", "a", "alpha", "d", "theta", "mass", "com", "inertia", "motor_inertia",
               "gear_ratio", "friction", "motor_friction", "limits"}


def load_robot_file(path) -> "Chain":  # noqa: F821
    """Read a ``.toml`` robot file into a :class:`Chain`."""
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise InputError(f"{path}: no such file") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise InputError(f"{path}: cannot read ({exc.__class__.__name__})") from None
    return parse_robot_toml(text, source=str(path))


def parse_robot_toml(text, source="<string>"):
    """Parse the text of a robot file into a :class:`Chain`."""
    data = parse_toml(text, source=source)  # floats stay text: read exactly, and range-checked, by _value
    kind = data.get("type", "serial")
    if kind == "stewart":
        from .platform import parse_platform

        return parse_platform(data, source)
    if kind != "serial":
        raise InputError(f"{source}: field 'type': expected 'serial' (a DH table, the default) or 'stewart' "
                         f"(a parallel platform), got {kind!r}")
    data = {k: v for k, v in data.items() if k != "type"}
    unknown = set(data) - _TOP_KEYS
    if unknown:
        raise InputError(f"{source}: unknown field(s) {', '.join(sorted(unknown))}")
    name = file_name(data, source)
    convention = data.get("convention", STANDARD)
    if convention not in (STANDARD, MODIFIED):
        raise InputError(f"{source}: field 'convention': expected 'standard' or 'modified', got '{convention}'")

    raw_params = data.get("params", {})
    if not isinstance(raw_params, dict):
        raise InputError(f"{source}: field 'params': expected a table of name = value")
    params, names = {}, {}
    for pname, pval in raw_params.items():
        if not pname.isidentifier() or pname in ("pi",) or _RESERVED.fullmatch(pname):
            raise InputError(f"{source}: params: '{pname}' is not a valid parameter name (q1, qd1, qdd1, ... "
                             "name joint variables; names starting with _ or pi_ are reserved)")
        sym = sp.Symbol(pname, real=True)
        val = _value(pval, {}, f"{source}: params.{pname}")
        if val.free_symbols or not val.is_Rational:
            raise InputError(f"{source}: params.{pname}: the default value must be an exact number")
        params[sym] = val
        names[pname] = sym

    def value(x, where):
        return _value(x, names, f"{source}: {where}")

    gravity = data.get("gravity", [0, 0, "-9.81"])
    if not isinstance(gravity, list) or len(gravity) != 3:
        raise InputError(f"{source}: field 'gravity': expected 3 values")
    gravity = sp.Matrix([value(v, "gravity") for v in gravity])

    joints = data.get("joint")
    if not isinstance(joints, list) or not joints:
        raise InputError(f"{source}: no [[joint]] entries")
    rows, problems = [], []
    for i, j in enumerate(joints, start=1):
        where = f"joint {i}"
        if not isinstance(j, dict):
            raise InputError(f"{source}: {where}: expected a table")
        bad = set(j) - _JOINT_KEYS
        if bad:
            raise InputError(f"{source}: {where}: unknown field(s) {', '.join(sorted(bad))}")
        kind = j.get("type", REVOLUTE)
        if kind not in (REVOLUTE, PRISMATIC):
            raise InputError(f"{source}: {where}: unknown joint type '{kind}' (use revolute or prismatic)")
        row = {k: value(j[k], f"{where}: field '{k}'") for k in
               ("a", "alpha", "d", "theta", "mass", "motor_inertia", "gear_ratio", "friction", "motor_friction")
               if k in j}
        for k in ("alpha", "theta"):
            if k in row and row[k].free_symbols:
                raise InputError(f"{source}: {where}: field '{k}' must be a number (an angle: a fixed rotation or "
                                 "the joint offset)")
        com = j.get("com", [0, 0, 0])
        if not isinstance(com, list) or len(com) != 3:
            raise InputError(f"{source}: {where}: field 'com': expected 3 values")
        com = sp.Matrix([value(v, f"{where}: field 'com'") for v in com])
        inertia = inertia_tensor(j.get("inertia", [0, 0, 0]), lambda v: value(v, f"{where}: field 'inertia'"),
                           f"{source}: {where}: field 'inertia'")
        limits = j.get("limits")
        if limits is not None:
            if not isinstance(limits, list) or len(limits) != 2:
                raise InputError(f"{source}: {where}: field 'limits': expected [lower, upper]")
            limits = tuple(value(v, f"{where}: field 'limits'") for v in limits)
            if any(v.free_symbols for v in limits) or not (limits[0] < limits[1]):
                raise InputError(f"{source}: {where}: field 'limits': expected numbers with lower < upper")
        mass = row.get("mass", sp.Integer(0))
        gear = row.get("gear_ratio", sp.Integer(1))
        friction = row.get("friction", sp.Integer(0)) + row.get("motor_friction", sp.Integer(0)) * gear**2
        validate_link(mass, inertia, params, f"{source}: link {i}", problems)
        rows.append(DHRow(kind=kind, a=row.get("a", 0), alpha=row.get("alpha", 0), d=row.get("d", 0),
                          theta=row.get("theta", 0), mass=mass, com=com, inertia=inertia,
                          motor_inertia=row.get("motor_inertia", sp.Integer(0)), gear_ratio=gear,
                          friction=friction, limits=limits, name=str(j.get("name", f"link{i}"))))
    if problems:
        raise ModelError("; ".join(problems))
    notes = file_notes(data, source)
    chain = chain_from_dh(name, rows, convention=convention, gravity=gravity, params=params, source=source,
                          notes=tuple(notes))
    validate_chain(chain, params, source)
    return chain


def file_name(data, source) -> str:
    """A robot file's ``name``: a non-empty string."""
    name = data.get("name")
    if not isinstance(name, str) or isinstance(name, TomlFloat) or not name:
        raise InputError(f"{source}: field 'name': expected a non-empty string")
    return name


def file_notes(data, source) -> list:
    """A robot file's ``notes``: a list of strings (default none)."""
    notes = data.get("notes", [])
    if not isinstance(notes, list) or not all(isinstance(x, str) and not isinstance(x, TomlFloat) for x in notes):
        raise InputError(f"{source}: field 'notes': expected a list of strings")
    return notes


def _value(x, names, where):
    if isinstance(x, bool):
        raise InputError(f"{where}: expected a number or an expression, got {str(x).lower()}")
    if isinstance(x, int):
        x = str(x)  # a TOML integer is read like one typed in an expression: size and range checked
    if isinstance(x, str):
        return parse_expr(x, names, what=where, matrices=False)
    raise InputError(f"{where}: expected a number or an expression string")


def inertia_tensor(raw, conv, where):
    """An inertia tensor from [Ixx, Iyy, Izz], [Ixx, Iyy, Izz, Ixy, Iyz, Ixz] or a 3x3 list (``conv`` reads a value)."""
    if isinstance(raw, list) and len(raw) == 3 and all(isinstance(r, list) for r in raw):
        M = sp.Matrix([[conv(v) for v in r] for r in raw]) if all(len(r) == 3 for r in raw) else None
        if M is None:
            raise InputError(f"{where}: expected a 3x3 matrix")
        if M != M.T:
            raise InputError(f"{where}: the inertia tensor must be symmetric")
        return M
    if isinstance(raw, list) and len(raw) in (3, 6):
        v = [conv(x) for x in raw]
        if len(v) == 3:
            return sp.diag(*v)
        xx, yy, zz, xy, yz, xz = v
        return sp.Matrix([[xx, xy, xz], [xy, yy, yz], [xz, yz, zz]])
    raise InputError(f"{where}: expected [Ixx, Iyy, Izz], [Ixx, Iyy, Izz, Ixy, Iyz, Ixz] or a 3x3 matrix")
