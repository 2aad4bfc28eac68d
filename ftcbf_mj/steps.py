"""What one control step leaves behind: the per-step array fields (defined here once) and the Event.

:class:`StepArrays` is the single definition of every per-step array of a run: its name (the
attribute of :class:`~ftcbf_mj.trace.RunData` and of :class:`~ftcbf_mj.recording.StepChunk`,
and the key in ``trajectory.npz``), its shape, dtype and initial value. Shapes use S for
control steps and N for agents; the leading axis is always the step.

Nothing here imports the rest of the package, so the loop, the outputs and the recording all
build on it without a cycle.
"""

from __future__ import annotations

from dataclasses import dataclass, field, fields
from typing import Any

import numpy as np

__all__ = ["Event", "EVENT_KINDS", "StepArrays", "on_final_leg", "step_array_names", "step_fields"]

EVENT_KINDS = ("fallback", "contact", "obstacle_contact", "goal_reached", "deadlock", "stall", "stall_end", "detour",
               "fault")


@dataclass
class Event:
    """Something a person should see in the log: fallback, contact, obstacle contact, goal reached, deadlock, stall, fault.

    ``agent`` is the agent's index, or None for the whole fleet; ``kind`` is one of
    :data:`EVENT_KINDS` (readers treat any other kind as information).
    """

    t: float  # s, simulated time of the control step
    step: int
    agent: int | None
    kind: str
    message: str


def _per_step(*shape: str | int, dtype: type = np.float64, fill: Any = 0) -> Any:
    """A per-step array field: shape in symbols ("S" steps, "N" agents, or a number), dtype, initial value."""
    return field(metadata={"shape": shape, "dtype": dtype, "fill": fill})


@dataclass
class StepArrays:
    """The per-control-step arrays of a run (S steps, N agents): one field per quantity."""

    t: np.ndarray = _per_step("S")  # s, time of each control step
    position: np.ndarray = _per_step("S", "N", 2)  # m, true body centres
    heading: np.ndarray = _per_step("S", "N")  # rad
    point: np.ndarray = _per_step("S", "N", 2)  # m, controlled points
    command: np.ndarray = _per_step("S", "N", 2)  # m/s, the controller's point velocity
    delta1: np.ndarray = _per_step("S", "N")  # CLF slack
    delta2: np.ndarray = _per_step("S", "N")  # slack of the most active safe-set row
    V: np.ndarray = _per_step("S", "N")  # CLF value h_G (<= 0: inside the goal set)
    hS: np.ndarray = _per_step("S", "N")  # largest safe-set barrier value (<= 0: inside)
    qp_status: np.ndarray = _per_step("S", "N", dtype=np.int8)  # STATUS_* of control/problem.py
    n_rows: np.ndarray = _per_step("S", "N", dtype=np.int16)  # active QP rows
    n_pair_rows: np.ndarray = _per_step("S", "N", dtype=np.int16)  # constrained neighbours
    n_neighbors: np.ndarray = _per_step("S", "N", dtype=np.int16)  # sensed neighbours
    solve_time_us: np.ndarray = _per_step("S", "N", dtype=np.float32)
    margin: np.ndarray = _per_step("S", "N", fill=np.inf)  # m, nearest centre distance - d_s (inf alone)
    min_distance: np.ndarray = _per_step("S", fill=np.inf)  # m, fleet minimum centre distance (NaN if N < 2)
    tracking_error: np.ndarray = _per_step("S", "N", dtype=np.float32)  # m/s, |realised - commanded| over the step
    wheel_speed: np.ndarray = _per_step("S", "N", 2, dtype=np.float32)  # rad/s targets (diffdrive), 0 holonomic
    deadlocked: np.ndarray = _per_step("S", "N", dtype=bool)  # the deadlock bias is on
    # m, smallest body clearance sd(centre) - radius to any obstacle over the step's physics steps (inf: none)
    obstacle_clearance: np.ndarray = _per_step("S", "N", fill=np.inf)
    waypoint: np.ndarray = _per_step("S", "N", dtype=np.int16)  # index of the current target (len(waypoints): goal)
    stalled: np.ndarray = _per_step("S", "N", dtype=bool)  # the stall detector (control/deadlock.py)
    # m, the point each agent steered to (goal, waypoint, detour point, yielding target); NaN: not reported
    target: np.ndarray = _per_step("S", "N", 2, dtype=np.float32, fill=np.nan)
    detour: np.ndarray = _per_step("S", "N", dtype=np.int16)  # detour points still ahead (0: none, control/detour.py)
    replanned: np.ndarray = _per_step("S", "N", dtype=bool)  # a detour was planned at this step
    # the reachable floor and the pair-first fallback (control/reachability.py; zeros when off)
    lifted_rows: np.ndarray = _per_step("S", "N", dtype=np.int16)  # pair rows the floor lifted
    row_lift: np.ndarray = _per_step("S", "N", dtype=np.float32)  # m/s, sum of those lifts along the rows' normals
    pair_first: np.ndarray = _per_step("S", "N", dtype=bool)  # the fallback command is the pair-first QP's
    fallback_pair_excess: np.ndarray = _per_step("S", "N", dtype=np.float32)  # m/s, pair-row violation of a fallback
    stop_step: np.ndarray = _per_step("S", "N", dtype=bool)  # the command is the stop plan's step (control/stop_plan.py)

    @classmethod
    def empty(cls, n_steps: int, n_agents: int) -> StepArrays:
        """Every field allocated at its initial value (``t`` is zero: the owner sets it)."""
        sizes = {"S": n_steps, "N": n_agents}
        out = {}
        for f in step_fields():
            shape = tuple(sizes[d] if isinstance(d, str) else d for d in f.metadata["shape"])
            out[f.name] = np.full(shape, f.metadata["fill"], dtype=f.metadata["dtype"])
        return StepArrays(**out)

    def rows(self, start: int, stop: int) -> dict[str, np.ndarray]:
        """Views of steps [start, stop) of every per-step field, by name (the npz keys, in order)."""
        return {name: getattr(self, name)[start:stop] for name in step_array_names()}


def step_fields() -> tuple:
    """The dataclass fields of :class:`StepArrays` (name, shape, dtype, fill in ``metadata``)."""
    return fields(StepArrays)


def step_array_names() -> tuple[str, ...]:
    """The per-step field names, in order."""
    return tuple(f.name for f in fields(StepArrays))


def on_final_leg(waypoint: np.ndarray, detour: np.ndarray, n_waypoints: np.ndarray) -> np.ndarray:
    """(..., N) bool: the agent steers to its goal, every waypoint passed and no detour point ahead
    (``waypoint`` and ``detour`` as in :class:`StepArrays`, of one step or of many); an agent is
    in its goal set only where this holds and V <= 0."""
    return (waypoint >= n_waypoints) & (detour == 0)
