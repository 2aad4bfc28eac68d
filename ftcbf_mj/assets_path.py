"""Locate the MJCF assets folder.

Default: ``<repo root>/assets`` (this file's ``parents[1] / "assets"``, an editable
install). Override with the environment variable ``FTCBF_MJ_ASSETS`` (a folder holding
``arena.xml``, ``diffdrive/robot.xml`` and ``holonomic/robot.xml``).
"""

from __future__ import annotations

import os
from pathlib import Path

ENV_VAR = "FTCBF_MJ_ASSETS"


def assets_dir() -> Path:
    """The assets folder; raises FileNotFoundError if it does not exist."""
    env = os.environ.get(ENV_VAR)
    path = Path(env).expanduser() if env else Path(__file__).resolve().parents[1] / "assets"
    if not path.is_dir():
        raise FileNotFoundError(
            f"ftcbf-mj assets folder not found at {path} (set {ENV_VAR} to the folder "
            "holding arena.xml, diffdrive/robot.xml and holonomic/robot.xml)")
    return path


def asset_path(*parts: str) -> Path:
    """Path of one asset file, e.g. ``asset_path("diffdrive", "robot.xml")``."""
    path = assets_dir().joinpath(*parts)
    if not path.is_file():
        raise FileNotFoundError(f"ftcbf-mj asset not found: {path}")
    return path


def arena_xml() -> Path:
    return asset_path("arena.xml")


def robot_xml(kind: str) -> Path:
    """MJCF of a robot kind ("holonomic" or "diffdrive")."""
    return asset_path(kind, "robot.xml")
