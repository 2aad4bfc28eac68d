"""Ideal kinematics: the paper's own setting, integrated exactly (no physics).

Holonomic agents are single integrators, x+ = x + dt u.  Differential-drive agents
are exact unicycles: (v, w) from the near-identity map, held for the control period
and integrated in closed form along the arc, so the controlled point moves with u up
to the O(dt) change of heading within the period.  Bodies never touch here;
"collisions" on this engine are pairs closer than their radii allow (see metrics), and
robot-obstacle "contacts" are chassis discs overlapping an obstacle (clearance
sd(centre) - radius < 0, obstacles.overlaps) at the end of the period.
"""

from __future__ import annotations

from typing import Sequence

import numpy as np

from ..obstacles import Obstacle, ObstacleSet, overlaps
from ..robots import RobotParams
from .base import Actuation, AdvanceLog


class IdealEngine:
    """Exact kinematic integration, one substep per control period."""

    n_substeps = 1

    def __init__(self, robots: list[RobotParams], starts: np.ndarray, control_dt: float,
                 obstacles: Sequence[Obstacle] = ()):
        self.robots = list(robots)
        self.n_agents = len(robots)
        self.dt = float(control_dt)
        self._xy = np.array(starts[:, :2], dtype=float)
        self._yaw = np.array(starts[:, 2], dtype=float)
        self._act = Actuation.from_robots(self.robots)
        self._cmd = np.zeros((self.n_agents, 2))
        self._gain = np.ones(self.n_agents)
        self._no_pairs = np.zeros((0, 2), dtype=np.int64)
        self.obstacles = ObstacleSet.of(obstacles)
        self.radii = np.array([r.radius for r in self.robots], dtype=float)

    def centres(self) -> np.ndarray:
        return self._xy.copy()

    def headings(self) -> np.ndarray:
        return self._yaw.copy()

    def apply(self, commands: np.ndarray) -> None:
        self._cmd = np.asarray(commands, dtype=float) * self._gain[:, None]

    def apply_external_force(self, forces: np.ndarray) -> None:
        """Kinematic agents have no mass: a force is read as a velocity disturbance of force/10 m/s per N."""
        self._push = np.asarray(forces, dtype=float) / 10.0

    def set_actuator_gain(self, scale: np.ndarray) -> None:
        self._gain = np.asarray(scale, dtype=float)

    def advance(self) -> AdvanceLog:
        dt = self.dt
        dd = self._act.is_diffdrive
        hol = ~dd
        self._xy[hol] += dt * self._cmd[hol]
        if np.any(dd):
            v, w = self._act.unicycle(self._cmd, self._yaw)
            th = self._yaw[dd]
            small = np.abs(w * dt) < 1e-9
            w_safe = np.where(small, 1.0, w)
            dx = np.where(small, v * dt * np.cos(th), v / w_safe * (np.sin(th + w * dt) - np.sin(th)))
            dy = np.where(small, v * dt * np.sin(th), -v / w_safe * (np.cos(th + w * dt) - np.cos(th)))
            self._xy[dd] += np.stack([dx, dy], axis=1)
            self._yaw[dd] = th + w * dt
        push = getattr(self, "_push", None)
        if push is not None:
            self._xy += dt * push
        log = AdvanceLog(centres=self._xy[None].copy(), contact_pairs=self._no_pairs)
        if len(self.obstacles):
            hit = overlaps(self._xy, self.radii, self.obstacles)
            log.obstacle_contacts = np.concatenate([np.zeros((len(hit), 1), np.int64), hit], axis=1)
        return log
