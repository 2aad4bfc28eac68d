"""What a recorder is given, and the protocol every recorder follows (no ``rerun`` here).

* :class:`RecordingStatic`: once, before the first step: the scene, sets, obstacles and
  per-agent constants.
* :class:`StepChunk`: every few control steps, the steps since the last chunk: the run's
  per-step arrays (:class:`~ftcbf_mj.steps.StepArrays`, the same fields as ``trajectory.npz``)
  sliced to those steps, plus the neighbour links of those steps.
* :class:`~ftcbf_mj.steps.Event` lists: fallbacks, contacts, goals, deadlocks, faults.

:class:`RunRecorder` is what the simulation loop calls; :class:`NullRecorder` records
nothing; :class:`ftcbf_mj.recording.Recorder` writes an ``.rrd`` file.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Protocol, Sequence

import numpy as np

from ..scene import BoxSet, EllipseSet
from ..steps import Event, StepArrays

__all__ = [
    "APPLICATION_ID",
    "TIMELINE",
    "STEP_TIMELINE",
    "SERIES_QUANTITIES",
    "CircleObstacle",
    "RecordingStatic",
    "SceneObstacle",
    "StepChunk",
    "input_norm",
    "RunRecorder",
    "NullRecorder",
]

APPLICATION_ID = "ftcbf_mj"
TIMELINE = "sim_time"  # a duration: seconds of simulated time
STEP_TIMELINE = "step"  # a sequence: the control step

# Per-agent scalar quantities: entity leaf name under ``agents/`` -> StepChunk attribute.
SERIES_QUANTITIES: dict[str, str] = {
    "margin": "margin",
    "V": "V",
    "h_S": "hS",
    "delta_1": "delta1",
    "delta_2": "delta2",
    "input_norm": "input_norm",
    "solve_time_us": "solve_time_us",
    "qp_status": "qp_status",
    "qp_rows": "n_rows",
}


@dataclass
class CircleObstacle:
    center: tuple[float, float]
    radius: float
    name: str


@dataclass
class SceneObstacle:
    """A scene obstacle as drawn: its name (or ``obstacles[k]``) and its closed outline (V + 1, 2)."""

    name: str
    outline: np.ndarray


@dataclass
class RecordingStatic:
    """Everything a recording shows that does not change during the run (N agents)."""

    scene_name: str
    scene_text: str
    params_json: str
    agent_names: list[str]
    kinds: list[str]  # "holonomic" | "diffdrive"
    radii: np.ndarray  # (N,)
    lookahead: np.ndarray  # (N,)
    goals: np.ndarray  # (N,2)
    goal_radius: np.ndarray  # (N,)
    starts: np.ndarray  # (N,2)
    safe_sets: list[EllipseSet | BoxSet | None]
    obstacles: list[CircleObstacle]
    arena: tuple[float, float, float, float]  # xmin, xmax, ymin, ymax
    safety_distance: float
    sensing_radius: np.ndarray  # (N,)
    input_bound: np.ndarray  # (N,)
    cooperative: np.ndarray  # (N,) bool
    avoids_agents: np.ndarray  # (N,) bool
    scene_obstacles: list[SceneObstacle] = field(default_factory=list)  # the scene's [[obstacles]], filled


@dataclass
class StepChunk(StepArrays):
    """Steps ``step[0] .. step[-1]`` of a run (S of them): every per-step array, plus their links.

    The arrays are views of the run's buffers, valid while the recorder's ``log_chunk``
    runs; ``tracking_error`` of the last step is filled in later (it needs the next pose).
    """

    step: np.ndarray  # (S,) int, the control step of each row
    link_step: np.ndarray  # (L,) int, row index into the chunk
    link_i: np.ndarray  # (L,) the observing agent
    link_j: np.ndarray  # (L,) its sensed neighbour
    link_constrained: np.ndarray  # (L,) bool, the pair's row entered the QP

    @property
    def input_norm(self) -> np.ndarray:
        """(S, N) |command|, m/s (:func:`input_norm`)."""
        return input_norm(self.command)


def input_norm(command: np.ndarray) -> np.ndarray:
    """(..., 2) velocity commands -> (...) their norms |u| = sqrt(u_x^2 + u_y^2), m/s."""
    return np.linalg.norm(command, axis=-1)


class RunRecorder(Protocol):
    """What the simulation loop hands a run's data to."""

    def log_chunk(self, chunk: StepChunk) -> None:
        """Record the steps of ``chunk`` (called every few steps, in step order)."""

    def log_events(self, events: Sequence[Event]) -> None:
        """Record events (those found since the previous call)."""

    def close(self) -> None:
        """Finish the recording (idempotent). The loop never calls it: its owner does."""


class NullRecorder:
    """A :class:`RunRecorder` that records nothing (a run without a recording)."""

    def log_chunk(self, chunk: StepChunk) -> None:
        pass

    def log_events(self, events: Sequence[Event]) -> None:
        pass

    def close(self) -> None:
        pass
