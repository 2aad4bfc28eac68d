"""What every engine offers the control loop: true poses in, point velocities out.

The controller's output is the velocity ``u`` of each agent's controlled point.  An
engine maps it to its actuators (holonomic: world velocity; differential drive:
near-identity map to (v, w), then wheel speeds), advances one control period and
reports the true centre positions at every physics step, the pairs of robots whose
bodies touched, and the robot-obstacle contacts of every physics step (MuJoCo: a real
contact between a robot's chassis and an obstacle geom; ideal engine: the chassis disc
overlapping the obstacle).  Without obstacles an engine behaves exactly as before.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Protocol

import numpy as np

from ..robots import DIFFDRIVE, RobotParams, point_velocity_to_unicycle, unicycle_to_wheels


@dataclass
class AdvanceLog:
    """What happened during one control period."""

    centres: np.ndarray  # (n_substeps, N, 2) true centres after each physics step
    contact_pairs: np.ndarray  # (M, 2) agent pairs (i < j) whose bodies touched (engine's own notion)
    # (C, 3) int rows [substep, agent, obstacle]: robot-obstacle contacts of each physics step
    obstacle_contacts: np.ndarray = field(default_factory=lambda: np.zeros((0, 3), dtype=np.int64))


class Engine(Protocol):
    n_agents: int
    n_substeps: int

    def centres(self) -> np.ndarray: ...  # (N, 2)

    def headings(self) -> np.ndarray: ...  # (N,)

    def apply(self, commands: np.ndarray) -> None: ...  # (N, 2) controlled-point velocities

    def advance(self) -> AdvanceLog: ...

    def apply_external_force(self, forces: np.ndarray) -> None: ...

    def set_actuator_gain(self, scale: np.ndarray) -> None: ...


@dataclass
class Actuation:
    """Vectorised map from point velocities to each robot kind's actuator targets."""

    is_diffdrive: np.ndarray
    lookahead: np.ndarray
    wheel_radius: np.ndarray
    track_width: np.ndarray

    @classmethod
    def from_robots(cls, robots: list[RobotParams]) -> "Actuation":
        return cls(
            is_diffdrive=np.array([r.kind == DIFFDRIVE for r in robots]),
            lookahead=np.array([r.lookahead for r in robots]),
            wheel_radius=np.array([r.wheel_radius for r in robots]),
            track_width=np.array([r.track_width for r in robots]),
        )

    def unicycle(self, commands: np.ndarray, headings: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(v, w) of the differential-drive rows (masked by ``is_diffdrive``)."""
        dd = self.is_diffdrive
        return point_velocity_to_unicycle(commands[dd], headings[dd], self.lookahead[dd])

    def targets(self, commands: np.ndarray, headings: np.ndarray) -> np.ndarray:
        """(N, 2): holonomic rows keep the world velocity, differential-drive rows become wheel speeds."""
        out = np.array(commands, dtype=float, copy=True)
        if np.any(self.is_diffdrive):
            dd = self.is_diffdrive
            v, w = self.unicycle(commands, headings)
            out[dd] = unicycle_to_wheels(v, w, self.wheel_radius[dd], self.track_width[dd])
        return out
