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
    """The assets folder; raises FileNotFoundError if it does not exist.

    Looked up in order: ``$FTCBF_MJ_ASSETS``; the checkout's ``assets/`` (editable install);
    the copy shipped inside the wheel as ``ftcbf_mj/assets`` (regular install).
    """
    env = os.environ.get(ENV_VAR)
    if env:
        candidates = [Path(env).expanduser()]
    else:
        here = Path(__file__).resolve().parent
        candidates = [here.parent / "assets", here / "assets"]
    for path in candidates:
        if (path / "arena.xml").is_file():
            return path
    raise FileNotFoundError(
        f"ftcbf-mj assets folder not found at {candidates[0]} (set {ENV_VAR} to the folder "
        "holding arena.xml, diffdrive/robot.xml and holonomic/robot.xml)")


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
