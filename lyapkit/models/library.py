"""The built-in robots, shipped as robot files in ``lyapkit/models/robots``.

Each built-in is an ordinary ``.toml`` robot file (see
:mod:`lyapkit.models.robotfile`), so the files double as examples of the
format. Factories return the derived :class:`Manipulator`.
"""

from __future__ import annotations

from functools import lru_cache
from pathlib import Path

from ..errors import InputError

__all__ = ["BUILTIN_ROBOTS", "builtin_chain", "builtin_path", "planar2_chain", "robots_table"]

_DIR = Path(__file__).with_name("robots")

BUILTIN_ROBOTS = ("one-dof", "planar2", "planar3", "rp", "puma560", "stewart")


def builtin_path(name: str) -> Path:
    """Path of a built-in robot file."""
    if name not in BUILTIN_ROBOTS:
        raise InputError(f"unknown robot '{name}' (built-ins: {', '.join(BUILTIN_ROBOTS)}; "
                         "or give a .toml or .urdf file)")
    return _DIR / f"{name}.toml"


@lru_cache(maxsize=None)
def builtin_chain(name: str):
    """The :class:`Chain` of a built-in robot (cached; chains are immutable)."""
    from dataclasses import replace

    from .robotfile import load_robot_file

    return replace(load_robot_file(builtin_path(name)), source=f"built-in ({name}.toml)")


def planar2_chain():
    """Spong's planar elbow manipulator as a chain."""
    return builtin_chain("planar2")


def robots_table() -> list[dict]:
    """Name, joints and description of every built-in robot."""
    import tomllib

    rows = []
    for name in BUILTIN_ROBOTS:
        data = tomllib.loads(builtin_path(name).read_text(encoding="utf-8"))
        if data.get("type") == "stewart":  # a parallel platform: its task-space chain is PPP-RRR
            n, kinds = 6, "PPPRRR"
        else:
            n, kinds = len(data["joint"]), "".join("P" if j.get("type") == "prismatic" else "R" for j in data["joint"])
        rows.append({"name": name, "n": n, "joints": kinds,
                     "description": data.get("description", "")})
    return rows
