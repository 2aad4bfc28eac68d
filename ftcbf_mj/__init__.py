"""ftcbf-mj: distributed robust fixed-time CBF control (Garg & Panagou 2020) for robot fleets on MuJoCo.

The public API (everything else is private)::

    import ftcbf_mj as fm
    scene = fm.load_scene("paper_antipodal", {"controller.measurement_error": 0.3})  # a shipped scene, or a path
    result = fm.run(scene, engine="mujoco", out_dir="runs/paper")
    fm.assert_safe(result, margin=0.05)

Names are imported lazily, so ``import ftcbf_mj`` (and the pytest plugin) stays cheap.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

__version__ = "0.1.0"

_EXPORTS = {
    # scenes
    "load_scene": "scene",
    "resolve_scene": "catalog",
    "shipped_scenes": "catalog",
    "Scene": "scene",
    "AgentSpec": "scene",
    "ControllerParams": "scene",
    "EllipseSet": "scene",
    "BoxSet": "scene",
    "RobotParams": "robots",
    "default_params": "robots",
    # running
    "run": "api",
    "with_overrides": "api",
    "Result": "api",
    "load_result": "api",
    # extension points
    "Barrier": "control.barriers",
    "GoalSet": "control.barriers",
    "circle_obstacle": "control.barriers",
    "halfplane": "control.barriers",
    # assertions
    "assert_safe": "assertions",
    "assert_arrives": "assertions",
    "assert_no_contacts": "assertions",
    "assert_inputs_within_limits": "assertions",
    "assert_in_safe_sets": "assertions",
    "assert_no_fallbacks": "assertions",
    "assert_clear_of_obstacles": "assertions",
    "closest_pairs": "assertions",
    # errors
    "FtcbfError": "errors",
    "SceneError": "errors",
}

__all__ = sorted(_EXPORTS) + ["__version__"]


def __getattr__(name: str) -> Any:
    module = _EXPORTS.get(name)
    if module is None:
        raise AttributeError(f"module 'ftcbf_mj' has no attribute {name!r}")
    value = getattr(importlib.import_module(f".{module}", __name__), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return __all__


if TYPE_CHECKING:  # for type checkers and IDEs
    from .api import Result, load_result, run, with_overrides
    from .assertions import (assert_arrives, assert_clear_of_obstacles, assert_in_safe_sets, assert_inputs_within_limits, assert_no_contacts,
                             assert_no_fallbacks, assert_safe, closest_pairs)
    from .catalog import resolve_scene, shipped_scenes
    from .control.barriers import Barrier, GoalSet, circle_obstacle, halfplane
    from .errors import FtcbfError, SceneError
    from .robots import RobotParams, default_params
    from .scene import AgentSpec, BoxSet, ControllerParams, EllipseSet, Scene, load_scene
