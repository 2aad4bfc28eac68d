"""Scenes: read, override and validate scene files into frozen dataclasses.

* :mod:`.model`: what a scene is (``Scene``, ``AgentSpec``, ``ControllerParams``, safe sets, ``FaultSpec``);
* :mod:`.table`: the typed :class:`TableReader` every key is read through;
* :mod:`.reader`: TOML and dicts, ``--set`` overrides, ``build_scene`` / ``load_scene``, ``[[faults]]``;
* :mod:`.fleet`: the ``[fleet]`` generators (antipodal and random layouts);
* :mod:`.checks`: the checks before a run (errors) and :class:`SceneWarning` (warnings).

Imports go one way: model <- table <- fleet <- reader, and model <- checks <- reader.
"""

from __future__ import annotations

from .arrival import check_liveness
from .checks import SceneWarning, check_controller, check_physical_sense, start_check_radius
from .model import (MAX_AGENT_STEPS, MAX_COORDINATE, AgentSpec, BoxSet, ControllerParams, EllipseSet, FaultSpec, Scene,
                    safe_set_value)
from .reader import apply_overrides, build_scene, load_scene, parse_override
from .table import TableReader

__all__ = [
    "MAX_AGENT_STEPS",
    "MAX_COORDINATE",
    "AgentSpec",
    "BoxSet",
    "ControllerParams",
    "EllipseSet",
    "FaultSpec",
    "Scene",
    "SceneWarning",
    "TableReader",
    "apply_overrides",
    "build_scene",
    "check_controller",
    "check_liveness",
    "check_physical_sense",
    "load_scene",
    "parse_override",
    "safe_set_value",
    "start_check_radius",
]
