"""Shared fixtures: locations of the real URDFs shipped by example-robot-data."""

from __future__ import annotations

import sys
from pathlib import Path

import pytest


def robots_dir() -> Path | None:
    """example-robot-data's robots/ directory (shipped in the cmeel prefix)."""
    candidates = []
    for entry in map(Path, sys.path):
        candidates.append(entry / "cmeel.prefix" / "share" / "example-robot-data" / "robots")
    try:
        import pinocchio

        candidates.append(Path(pinocchio.__file__).resolve().parents[3] / "share" / "example-robot-data" / "robots")
    except ImportError:
        pass
    return next((c for c in candidates if (c / "ur_description").is_dir()), None)


REAL_URDFS = {
    "ur5": "ur_description/urdf/ur5_robot.urdf",
    "panda": "panda_description/urdf/panda.urdf",
}


def real_urdf_path(name: str) -> Path:
    base = robots_dir()
    path = base / REAL_URDFS[name] if base else None
    if path is None or not path.is_file():
        pytest.skip(f"example-robot-data URDF for {name} not found")
    return path
