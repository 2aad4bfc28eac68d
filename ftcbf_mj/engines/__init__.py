"""Engines: ``ideal`` (exact kinematics) and ``mujoco`` (real physics). See base.Engine."""

from __future__ import annotations

from typing import Sequence

import numpy as np

from ..obstacles import Obstacle
from .base import Actuation, AdvanceLog, Engine
from .ideal import IdealEngine

ENGINE_NAMES = ("mujoco", "ideal")


class MujocoEngine:
    """The MuJoCo fleet behind the Engine interface: point velocities -> actuator targets -> substeps."""

    def __init__(self, robots, starts: np.ndarray, control_dt: float, physics_dt: float,
                 arena_half_extent: float | None = None, obstacles: Sequence[Obstacle] = ()):
        from .mujoco_engine import MujocoFleet  # the only module that imports mujoco

        self.fleet = MujocoFleet(robots, starts, physics_dt=physics_dt, arena_half_extent=arena_half_extent,
                                 obstacles=obstacles)
        self.n_agents = self.fleet.n_agents
        self.n_substeps = int(round(control_dt / physics_dt))
        self._act = Actuation.from_robots(list(robots))
        self._headings: np.ndarray | None = None  # of the current state (physics has not stepped since)

    def centres(self) -> np.ndarray:
        return self.fleet.centres()

    def headings(self) -> np.ndarray:
        """(N,) yaw of the current state (read once per control period: do not modify it)."""
        if self._headings is None:
            self._headings = self.fleet.headings()
        return self._headings

    def apply(self, commands: np.ndarray) -> None:
        self.fleet.set_targets(self._act.targets(commands, self.headings()))

    def apply_external_force(self, forces: np.ndarray) -> None:
        self.fleet.apply_external_force(forces)

    def set_actuator_gain(self, scale: np.ndarray) -> None:
        self.fleet.set_actuator_gain(scale)

    def advance(self) -> AdvanceLog:
        self._headings = None
        log = self.fleet.step(self.n_substeps, with_headings=False)
        return AdvanceLog(centres=log.centres, contact_pairs=log.contact_pairs,
                          obstacle_contacts=log.obstacle_contacts)


def make_engine(name: str, scene, obstacles: Sequence[Obstacle] = ()) -> Engine:
    """Build the named engine for a scene, with the static ``obstacles`` (none by default)."""
    robots = [a.robot for a in scene.agents]
    starts = np.array([a.start for a in scene.agents], dtype=float)
    if name == "ideal":
        return IdealEngine(robots, starts, scene.control_dt, obstacles=obstacles)
    if name == "mujoco":
        xmin, xmax, ymin, ymax = scene.arena
        half = max(abs(xmin), abs(xmax), abs(ymin), abs(ymax)) + 2.0
        return MujocoEngine(robots, starts, scene.control_dt, scene.physics_dt, arena_half_extent=half,
                            obstacles=obstacles)
    raise ValueError(f"unknown engine {name!r}: use one of {ENGINE_NAMES}")


__all__ = ["AdvanceLog", "Engine", "IdealEngine", "MujocoEngine", "make_engine", "ENGINE_NAMES", "Actuation"]
