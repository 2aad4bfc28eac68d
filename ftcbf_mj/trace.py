"""A run's record as it happens: the per-step buffers, the events, the recording chunks, the RunData.

The loop (simulation.py) hands a :class:`Trace` each control step's data in the order it
becomes known:

1. :meth:`Trace.record_tracking` for the previous step (it needs this step's pose);
2. :meth:`Trace.record_control`: poses, the controller's output, the neighbour links;
3. :meth:`Trace.record_wheel_speed` (differential-drive agents);
4. :meth:`Trace.end_step`: distances and new contacts measured on the true bodies (robots and
   obstacles); it adds the step's events (contacts, overlaps, obstacle contacts, then
   fallbacks, goals reached, deadlocks, stalls and their ends, detours).  An agent reaches its goal
   when V <= 0 with every waypoint passed and no detour ahead (V is then the goal's).

Events a component finds on its own (faults) are appended to :attr:`Trace.events` directly.
:meth:`Trace.take_chunk` and :meth:`Trace.take_events` hand out what a recorder has not seen
yet; :meth:`Trace.run_data` builds the final :class:`RunData` of the steps done.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Sequence

import numpy as np

from .control import ControlOutput
from .control.diagnostics import CAUSE_INPUT, CAUSE_NAMES, CAUSE_OBSTACLE, CAUSE_PAIR, CAUSE_SAFE, CAUSE_SOLVER
from .control.solvers.problem import STATUS_NAMES, STATUS_SOLVED
from .recording.types import StepChunk
from .scene import Scene
from .steps import Event, StepArrays, on_final_leg

__all__ = ["RunData", "Trace"]

MAX_FALLBACK_EVENTS_PER_STEP = 20  # a fleet-wide failure logs the first agents, not all of them


@dataclass
class RunData(StepArrays):
    """Everything a run produced: the per-step arrays of the steps done, then the run's totals."""

    scene: Scene
    engine: str
    solver: str
    substep_min_covered: float  # m, at physics substeps, pairs with an avoiding agent
    substep_min_uncovered: float  # m, pairs of two non-avoiding agents
    contact_events: int  # every robot-robot contact event (debounced per pair), any engine
    contact_events_covered: int  # those with at least one agent that avoids others
    contact_pairs_seen: list  # sorted (i, j)
    overlap_events: int
    events: list[Event]
    steps_done: int
    interrupted: bool
    wall_time_s: float
    timing: dict  # s per part: neighbors, assembly, solve, physics, metrics, recording
    neighbor_overflow: int
    fault_summary: dict = field(default_factory=dict)
    obstacle_contact_events: int = 0  # robot-obstacle contact events (debounced per agent-obstacle pair)
    obstacle_contacts_seen: list = field(default_factory=list)  # sorted (agent, obstacle)
    obstacle_worst: dict = field(default_factory=dict)  # where the clearance was smallest: agent, obstacle, t, margin
    obstacle_overflow: int = 0  # obstacle rows dropped for lack of slots
    fallback_causes: dict = field(default_factory=dict)  # cause name -> fallbacks (control/diagnostics.py)
    obstacle_rows_lifted: int = 0  # obstacle row-steps the floor lifted (control/reachability.py)
    obstacle_lifts_guarded: int = 0  # agent-steps with a lifted obstacle row whose command the stop-plan guard replaced


class Trace:
    """Owns the per-step buffers of one run of ``n_steps`` control steps of ``dt`` seconds."""

    def __init__(self, n_steps: int, dt: float, agent_names: Sequence[str],
                 n_waypoints: np.ndarray | None = None, obstacle_labels: Sequence[str] = ()) -> None:
        n = len(agent_names)
        self.names = list(agent_names)
        self.n_waypoints = np.zeros(n, dtype=np.int64) if n_waypoints is None else np.asarray(n_waypoints)
        self.obstacle_labels = list(obstacle_labels)
        self.arrays = StepArrays.empty(n_steps, n)
        self.arrays.t[:] = np.arange(n_steps) * dt
        self.events: list[Event] = []
        self.steps_done = 0
        self.fallback_causes = np.zeros(max(CAUSE_NAMES) + 1, dtype=np.int64)  # agent-steps per CAUSE_*
        self.obstacle_rows_lifted = 0  # obstacle row-steps the floor lifted
        self.obstacle_lifts_guarded = 0  # ... and agent-steps of those whose command the stop-plan guard replaced
        self._links: list[tuple[np.ndarray, np.ndarray, np.ndarray]] = []  # per step since the last chunk
        self._chunk_start = 0
        self._events_taken = 0
        self._arrived = np.zeros(n, dtype=bool)
        self._was_deadlocked = np.zeros(n, dtype=bool)
        self._was_stalled = np.zeros(n, dtype=bool)
        self._stall_since = np.zeros(n)
        self._bias_side = np.ones(n)  # the side of each agent's bias episode (ControlOutput.bias_side)
        self._fallback: tuple = (None, None, None)  # the last step's fallback cause, neighbour, violation

    @property
    def t(self) -> np.ndarray:
        """(S,) s, the time of every control step of the run."""
        return self.arrays.t

    # ------------------------------------------------------------------ one step's data
    def record_tracking(self, k: int, realised_velocity: np.ndarray) -> None:
        """Step k's velocity tracking error: |realised - commanded| controlled-point velocity."""
        a = self.arrays
        a.tracking_error[k] = np.linalg.norm(realised_velocity - a.command[k], axis=1)

    def record_control(self, k: int, centres: np.ndarray, headings: np.ndarray, points: np.ndarray,
                       out: ControlOutput) -> None:
        """Step k's true poses, controlled points and the controller's output (the one read of it)."""
        a = self.arrays
        a.position[k], a.heading[k], a.point[k], a.command[k] = centres, headings, points, out.command
        a.delta1[k], a.delta2[k], a.V[k], a.hS[k] = out.delta1, out.delta2, out.V, out.hS
        a.qp_status[k], a.n_rows[k], a.n_pair_rows[k], a.n_neighbors[k] = (out.status, out.n_rows, out.n_pair_rows,
                                                                           out.n_neighbors)
        a.solve_time_us[k] = out.solve_time_s * 1e6
        if out.fallback_cause is not None:
            self.fallback_causes += np.bincount(out.fallback_cause, minlength=self.fallback_causes.size)[
                :self.fallback_causes.size]
        self._fallback = (out.fallback_cause, out.fallback_neighbor, out.fallback_violation)
        a.deadlocked[k] = out.deadlocked
        if out.bias_side is not None:
            self._bias_side = out.bias_side
        if out.waypoint is not None:
            a.waypoint[k] = out.waypoint
        if out.target is not None:
            a.target[k] = out.target
        if out.detour is not None:
            a.detour[k], a.replanned[k] = out.detour, out.replanned
        a.stalled[k] = out.deadlocked if out.stalled is None else out.stalled
        if out.lifted_rows is not None:
            a.lifted_rows[k], a.row_lift[k] = out.lifted_rows, out.row_lift
        if out.pair_first is not None:
            a.pair_first[k], a.fallback_pair_excess[k] = out.pair_first, out.fallback_pair_excess
        if out.stop_step is not None:
            a.stop_step[k] = out.stop_step
        if out.obstacle_lifted_rows is not None:
            self.obstacle_rows_lifted += int(out.obstacle_lifted_rows.sum())
            if out.stop_step is not None:
                self.obstacle_lifts_guarded += int(np.count_nonzero((out.obstacle_lifted_rows > 0) & out.stop_step))
        self._links.append((out.pair_i, out.pair_j, out.pair_constrained))

    def record_wheel_speed(self, k: int, agents: np.ndarray, targets: np.ndarray) -> None:
        """Step k's wheel speed targets (N, 2) of the ``agents`` (mask) that have wheels."""
        self.arrays.wheel_speed[k, agents] = targets[agents]

    def end_step(self, k: int, margin: np.ndarray, min_distance: float, new_contacts: Sequence[tuple[int, int]],
                 new_overlaps: Sequence[tuple[int, int]], obstacle_clearance: np.ndarray | None = None,
                 new_obstacle_contacts: Sequence[tuple[int, int]] = (), overlap_engine: bool = False) -> None:
        """Step k's distances and new contact events; then its fallback, goal and deadlock events.

        ``obstacle_clearance`` (N,): the step's smallest body clearance to the obstacles;
        ``new_obstacle_contacts``: (agent, obstacle) pairs whose debounced contact event starts now
        (``overlap_engine``: they are body overlaps of an engine without contacts)."""
        a = self.arrays
        a.margin[k] = margin
        a.min_distance[k] = min_distance
        if obstacle_clearance is not None:
            a.obstacle_clearance[k] = obstacle_clearance
        tk = float(a.t[k])
        names = self.names
        for i, j in new_contacts:
            self.events.append(Event(tk, k, i, "contact", f"{names[i]} touched {names[j]}"))
        for i, j in new_overlaps:
            self.events.append(Event(tk, k, i, "contact", f"{names[i]} and {names[j]} bodies overlap"))
        for i, o in new_obstacle_contacts:
            what = "overlaps" if overlap_engine else "touched"
            self.events.append(Event(tk, k, i, "obstacle_contact",
                                     f"{names[i]} {what} obstacle {self.obstacle_labels[o]}"))
        self.steps_done = k + 1
        status = a.qp_status[k]
        inside = (a.V[k] <= 0) & on_final_leg(a.waypoint[k], a.detour[k], self.n_waypoints)
        deadlocked, stalled = a.deadlocked[k], a.stalled[k]
        if not ((status != STATUS_SOLVED) | (inside & ~self._arrived) | (deadlocked != self._was_deadlocked)
                | (stalled != self._was_stalled) | a.replanned[k]).any():
            self._was_deadlocked, self._was_stalled = deadlocked, stalled  # no event this step (most steps)
            return
        for i in np.flatnonzero(status != STATUS_SOLVED)[:MAX_FALLBACK_EVENTS_PER_STEP].tolist():
            self.events.append(Event(tk, k, i, "fallback", f"{names[i]}: QP {STATUS_NAMES[int(status[i])]}, fallback "
                                     f"command used{self._fallback_reason(i)}"))
        for i in np.flatnonzero(inside & ~self._arrived).tolist():
            self.events.append(Event(tk, k, i, "goal_reached", f"{names[i]} reached its goal at {tk:.2f} s"))
        self._arrived |= inside
        for i in np.flatnonzero(deadlocked & ~self._was_deadlocked).tolist():
            side = "right" if self._bias_side[i] > 0 else "left"
            self.events.append(Event(tk, k, i, "deadlock", f"{names[i]} stalled away from its goal: {side}-hand bias on"))
        self._was_deadlocked = deadlocked
        for i in np.flatnonzero(stalled & ~self._was_stalled).tolist():
            self._stall_since[i] = tk
            self.events.append(Event(tk, k, i, "stall", f"{names[i]} stalled (V = {float(a.V[k, i]):.3g}): too little "
                                     f"progress toward its goal over the stall window"))
        new_target = a.replanned[k] | ((a.waypoint[k] != a.waypoint[k - 1]) | (a.detour[k] != a.detour[k - 1])
                                       if k else False)
        for i in np.flatnonzero(~stalled & self._was_stalled).tolist():
            # a new target (waypoint passed, detour planned or its point passed) restarts the window
            how = "arrived" if a.V[k, i] <= 0 else "new target" if new_target[i] else "progress resumed"
            self.events.append(Event(tk, k, i, "stall_end", f"{names[i]}: stall ended ({how}) after "
                                     f"{tk - self._stall_since[i]:.2f} s"))
        self._was_stalled = stalled
        for i in np.flatnonzero(a.replanned[k]).tolist():
            x, y = a.point[k, i]
            self.events.append(Event(tk, k, i, "detour", f"{names[i]} stalled behind an obstacle at ({x:.2f}, {y:.2f}): "
                                     f"route re-planned, {int(a.detour[k, i])} waypoint(s) to its target"))

    def _fallback_reason(self, i: int) -> str:
        """Why agent i fell back this step, for its event (control/diagnostics.py ``fallback_causes``);
        empty for a controller that does not say."""
        cause, neighbor, violation = self._fallback
        if cause is None:
            return ""
        c, by = int(cause[i]), f"{float(violation[i]):.3g} m/s"
        if c == CAUSE_PAIR:
            return f" (the command violates its pair row for {self.names[int(neighbor[i])]} by {by})"
        if c == CAUSE_OBSTACLE:
            return f" (the command violates an obstacle row by {by})"
        if c == CAUSE_SAFE:
            return f" (the command violates a safe-set or workspace row by {by})"
        if c == CAUSE_INPUT:
            return f" (the input rows are inconsistent by {by})"
        if c == CAUSE_SOLVER:
            return " (no row is violated: the solver failed, or the QP is infeasible only at its tolerance)"
        return ""

    def close_open_stalls(self) -> None:
        """A ``stall_end`` event for every stall still open after the last step done (it says so, and
        for how long), so every ``stall`` event has its end."""
        if self.steps_done == 0:
            return
        k = self.steps_done - 1
        tk = float(self.arrays.t[k])
        for i in np.flatnonzero(self.arrays.stalled[k]).tolist():
            self.events.append(Event(tk, k, i, "stall_end", f"{self.names[i]}: still stalled at the end of the run, "
                                     f"for {tk - self._stall_since[i]:.2f} s"))

    # ------------------------------------------------------------------ handing data out
    @property
    def steps_pending(self) -> int:
        """Steps done that no chunk has held yet."""
        return self.steps_done - self._chunk_start

    def take_chunk(self) -> StepChunk | None:
        """The steps since the last chunk (views of the buffers), or None when there are none."""
        a, b = self._chunk_start, self.steps_done
        if b <= a:
            return None
        links = self._links
        chunk = StepChunk(
            **self.arrays.rows(a, b),
            step=np.arange(a, b),
            link_step=_cat([np.full(len(x[0]), s, dtype=np.int64) for s, x in enumerate(links)], np.int64),
            link_i=_cat([x[0] for x in links], np.int64),
            link_j=_cat([x[1] for x in links], np.int64),
            link_constrained=_cat([x[2] for x in links], bool),
        )
        self._chunk_start = b
        self._links = []
        return chunk

    def take_events(self) -> list[Event]:
        """The events added since the last call."""
        new = self.events[self._events_taken:]
        self._events_taken = len(self.events)
        return new

    def run_data(self, **totals) -> RunData:
        """The :class:`RunData` of the steps done; ``totals`` are its other fields (scene, engine, ...)."""
        causes = {name: int(self.fallback_causes[code]) for code, name in CAUSE_NAMES.items()}
        return RunData(**self.arrays.rows(0, self.steps_done), events=self.events, steps_done=self.steps_done,
                       fallback_causes=causes, obstacle_rows_lifted=self.obstacle_rows_lifted,
                       obstacle_lifts_guarded=self.obstacle_lifts_guarded, **totals)


def _cat(parts: list[np.ndarray], dtype: type) -> np.ndarray:
    return np.concatenate(parts).astype(dtype) if parts else np.zeros(0, dtype)
