"""Detours: an auto-routed agent pushed behind an obstacle re-plans its route from where it is.

A ``route = "auto"`` agent follows waypoints planned once, before the run, from its start
(:func:`ftcbf_mj.routing.plan_routes`).  Neighbours can push it off that route to a place from
which the straight segment to its current target t (its next waypoint, or its goal) passes
through an obstacle.  The CLF row then pulls it into the obstacle, the obstacle rows hold it at
the obstacle's face, and the deadlock bias slides it along the face without ever rounding the
corner (docs/liveness.md, section 17: two drives at a wall beside a door).

Rule, every control step, for each agent i with ``reroutes[i]``:

* it is *blocked* when the segment from its controlled point x_i to the target it steers to
  meets an obstacle (``routing.segments_clear`` with clearance BLOCKED_CLEARANCE).  A segment
  that only passes closer than R_i to a corner is not blocked: the obstacle rows slide the agent
  round the corner, and re-planning there (in front of a door, say) cost the door crowds time;
* when it is blocked and stalled (the progress detector's flag of the last step,
  :mod:`.deadlock`), its *detour* becomes the route graph's shortest path from x_i to t, with
  the planner's own clearance R_i + ROUTE_MARGIN shortcut to R_i + ROUTE_MARGIN / 2, inside the
  workspace when there is one (:class:`ftcbf_mj.routing.RouteGraph`, one graph per distinct
  clearance, built the first time it is needed).  A route that is straight, or none at all,
  leaves the agent as it was;
* the agent steers to its detour's points in order, moving on as along waypoints
  (``routing.advance_waypoints``: within the switch radius with the next point in sight), then
  to t again.  A detour aims at the target it was planned for: when the agent passes that
  waypoint some other way, the detour is dropped.

No row changes: only the target of the CLF row (11c) and of the cost does.  A new target
restarts the certificate honestly: V is measured to the detour point, which the agent passes at
speed like a waypoint (``final`` is False), and the stall window restarts with every change of
target (:meth:`DetourState.target_serial`), so a fresh detour is never itself a stall.
"""

from __future__ import annotations

import numpy as np

from ..routing import ROUTE_MARGIN, RouteGraph, advance_waypoints, segments_clear, shortcut
from .params import FleetParams

BLOCKED_CLEARANCE = 1e-9  # m: a segment to the target nearer an obstacle than this meets it (blocked)


class DetourState:
    """Every agent's detour: its points (empty: none), the index of the next one, and counters."""

    def __init__(self, params: FleetParams):
        self.p = params
        n = params.n
        self.enabled = bool(np.any(params.reroutes)) and len(params.obstacles) > 0
        self.points: list[np.ndarray] = [np.zeros((0, 2)) for _ in range(n)]
        self.length = np.zeros(n, dtype=np.int64)  # len(points[i])
        self.index = np.zeros(n, dtype=np.int64)
        self.aimed_at = np.zeros(n, dtype=np.int64)  # the waypoint index each detour leads to
        self.serial = np.zeros(n, dtype=np.int64)  # +1 at every detour planned and every detour point passed
        self.replanned = np.zeros(n, dtype=bool)  # a detour was planned this step
        self._graphs: dict[float, RouteGraph] = {}

    def active(self) -> np.ndarray:
        """(N,) bool: the agent steers to a detour point."""
        return self.index < self.length

    def remaining(self) -> np.ndarray:
        """(N,) int16: detour points still ahead of each agent (0: no detour)."""
        return (self.length - self.index).astype(np.int16)

    def update(self, x: np.ndarray, waypoint: np.ndarray, base_target: np.ndarray,
               stalled: np.ndarray) -> np.ndarray:
        """Advance, drop and plan detours for this step (module doc); returns the (N, 2) targets
        the agents steer to.  ``x`` (N, 2) controlled points, ``waypoint`` (N,) their scene waypoint
        index, ``base_target`` (N, 2) the scene's current targets, ``stalled`` (N,) last step's flags."""
        p = self.p
        self.replanned = np.zeros(p.n, dtype=bool)
        if not self.enabled:
            return base_target
        stale = self.active() & (waypoint != self.aimed_at)
        for i in np.flatnonzero(stale):
            self.points[i], self.length[i], self.index[i] = np.zeros((0, 2)), 0, 0
            self.serial[i] += 1
        if np.any(self.active()):
            before = self.index.copy()
            self.index = advance_waypoints(x, self.points, self.index, base_target, p.waypoint_switch,
                                           p.obstacle_inflation, p.obstacles)
            self.serial += self.index - before
        target = np.array(base_target, dtype=float, copy=True)
        for i in np.flatnonzero(self.active()):
            target[i] = self.points[i][self.index[i]]
        ask = np.flatnonzero(p.reroutes & stalled)
        if ask.size:
            clear = segments_clear(x[ask], target[ask], p.obstacles, BLOCKED_CLEARANCE)
            for i in ask[~clear]:
                way = self._plan(i, x[i], base_target[i])
                if len(way):
                    self.points[i], self.length[i], self.index[i], self.aimed_at[i] = way, len(way), 0, waypoint[i]
                    self.serial[i] += 1
                    self.replanned[i] = True
                    target[i] = way[0]
        return target

    def _plan(self, i: int, start: np.ndarray, goal: np.ndarray) -> np.ndarray:
        """(W, 2) the route from ``start`` to ``goal`` for agent i (empty: straight, or no route)."""
        p = self.p
        R = float(p.obstacle_inflation[i])
        c = R + ROUTE_MARGIN
        if c not in self._graphs:
            bounds = (p.workspace_lo, p.workspace_hi) if p.has_workspace else None
            self._graphs[c] = RouteGraph.build(p.obstacles, c, bounds)
        way = self._graphs[c].route(start, goal)
        if way is None or not len(way):
            return np.zeros((0, 2))
        return shortcut(np.vstack([start, way, goal]), p.obstacles, R + ROUTE_MARGIN / 2)[1:-1]
