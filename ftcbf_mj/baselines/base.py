"""What the two baselines share: the nominal go-to-goal velocity, waypoints, the input rows, the stall turn.

Both baselines (:mod:`.centralized`, :mod:`.orca`) have the interface of
:class:`~ftcbf_mj.control.controller.FleetController` (``step(obs) -> ControlOutput``), so
``simulation.simulate(controller=...)`` runs them on the same engine, with the same metrics,
as the distributed controller.

Nominal velocity: ``v_nom = k_p (goal - x)``, scaled to norm at most the agent's speed
(its ``max_speed`` if finite, else the input limit; never above the input limit).  An agent
away from its goal whose speed stays under ``deadlock_speed`` for ``deadlock_time`` has its
``v_nom`` turned 0.5 rad to the right (cost only): that breaks symmetric deadlocks.

Waypoints: like the distributed controller, ``goal`` above is each agent's current target
(``routing.advance_waypoints``: move on within ``waypoint_switch`` of a waypoint with the next
target in sight), and ``ControlOutput.waypoint`` reports it, so arrival waits for the route.
Obstacles are each baseline's own business (:mod:`.centralized`: the obstacle rows;
:mod:`.orca`: RVO2 polygons).
"""

from __future__ import annotations

import numpy as np

from ..control import ControlOutput, FleetParams
from ..robots import box_rows, wheel_limit_rows
from ..routing import advance_waypoints, current_targets


def nominal_velocity(x: np.ndarray, goal: np.ndarray, speed: np.ndarray, k_p: float = 5.0) -> np.ndarray:
    """Saturated go-to-goal velocity: k_p (goal - x), at most ``speed`` in norm."""
    d = goal - x
    v = k_p * d
    n = np.linalg.norm(v, axis=1)
    scale = np.minimum(1.0, speed / np.maximum(n, 1e-12))
    return v * scale[:, None]


def input_rows(p: FleetParams, headings: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Every agent's input rows ``A_i v_i <= b_i``: the box, or the wheel-speed rows of a diff-drive."""
    A, b = box_rows(p.input_limit, p.n)
    if np.any(p.is_diffdrive):
        dd = p.is_diffdrive
        A_w, b_w = wheel_limit_rows(headings[dd], p.lookahead[dd], p.wheel_radius[dd], p.track_width[dd],
                                    p.max_wheel_speed[dd])
        A, b = A.copy(), b.copy()
        A[dd], b[dd] = A_w, b_w
    return A, b


def into_input_set(v: np.ndarray, A: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Scale each v (toward 0) until A_i v <= b_i holds (0 is inside every input set)."""
    lhs = np.einsum("nkd,nd->nk", A, v)
    ratio = np.max(np.where(lhs > 0, lhs / np.maximum(b, 1e-12), 0.0), axis=1)
    return v / np.maximum(ratio, 1.0)[:, None]


class BaselineController:
    """The shared part of a baseline: the nominal velocity with the stall turn, and the output record.

    A baseline reads the true controlled points (``obs.own_position``) and finds its neighbours
    itself (RVO2's own search; the centralised QP's pair radius), so the loop's neighbour
    estimates are not made for it (``senses_neighbours = False``)."""

    senses_neighbours = False

    def __init__(self, params: FleetParams, k_p: float = 5.0):
        self.p = params
        self.k_p = k_p
        self._stall = np.zeros(params.n)
        self.waypoint = np.zeros(params.n, dtype=np.int64)  # current target (len(waypoints): the goal)

    def _targets(self, x: np.ndarray) -> np.ndarray:
        """(N, 2) each agent's current target after moving on along its waypoints (module doc)."""
        p = self.p
        if not p.has_waypoints:
            return p.goal
        self.waypoint = advance_waypoints(x, p.waypoints, self.waypoint, p.goal, p.waypoint_switch,
                                          p.obstacle_inflation, p.obstacles)
        return current_targets(p.waypoints, self.waypoint, p.goal)

    def _nominal(self, x: np.ndarray, own_v: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        p = self.p
        speed = np.where(np.isfinite(p.max_speed), p.max_speed, p.input_limit)
        speed = np.minimum(speed, p.input_limit)
        target = self._targets(x)
        v_nom = nominal_velocity(x, target, speed, self.k_p)
        dist = np.linalg.norm(target - x, axis=1)
        away = dist > p.goal_radius
        stalled = away & (np.linalg.norm(own_v, axis=1) < p.deadlock_speed)
        self._stall = np.where(stalled, self._stall + p.control_dt, 0.0)
        turn = self._stall >= p.deadlock_time
        if np.any(turn):  # right-hand turn of the nominal velocity (cost only)
            c, s = np.cos(-0.5), np.sin(-0.5)
            vt = v_nom[turn]
            v_nom[turn] = np.stack([c * vt[:, 0] - s * vt[:, 1], s * vt[:, 0] + c * vt[:, 1]], axis=1)
        V = dist**2 - p.goal_radius**2
        return v_nom, V

    def _output(self, v, status, V, pi, pj, n_rows, n_pair, t0, t1, t2) -> ControlOutput:
        n = self.p.n
        n_nb = np.bincount(pi, minlength=n) if len(pi) else np.zeros(n, np.int64)
        return ControlOutput(
            command=v, status=status, V=V, hS=np.full(n, -np.inf), delta1=np.zeros(n), delta2=np.zeros(n),
            n_rows=n_rows, n_pair_rows=n_pair, n_neighbors=n_nb, solve_time_s=np.full(n, (t2 - t1) / max(n, 1)),
            pair_i=pi, pair_j=pj, pair_constrained=np.ones(len(pi), dtype=bool), overflow=0,
            deadlocked=self._stall >= self.p.deadlock_time, assembly_s=t1 - t0, solve_s=t2 - t1,
            waypoint=self.waypoint.copy() if self.p.has_waypoints else None,
        )
