"""The physics-only floor (``controller = "nominal"``): every robot drives straight at its goal.

Command: the saturated go-to-goal velocity of :mod:`.base`, ``v = k_p (goal - x)`` at most the
agent's speed in norm (its ``max_speed`` if finite, else the input limit), scaled toward 0
into its input rows (the box of a holonomic robot, the wheel-speed rows of a differential
drive).  No neighbour is sensed or avoided and no stall turn is applied: the run costs what
the loop, the engine, the metrics and the outputs cost, with a controller of a few numpy calls.
``senses_neighbours = False`` tells the loop to skip the neighbour search for it.
"""

from __future__ import annotations


import numpy as np

from .. import clock
from ..control import ControlOutput, FleetParams
from ..control.solvers.problem import STATUS_SOLVED
from ..sensing import Observations
from ..robots import wheel_limit_rows
from .base import nominal_velocity


class NominalController:
    """Go-to-goal within the input limits, no avoidance. ``step(obs) -> ControlOutput``."""

    senses_neighbours = False

    def __init__(self, params: FleetParams, k_p: float = 5.0) -> None:
        self.p = params
        self.k_p = k_p
        p = params
        n = p.n
        self._speed = np.minimum(np.where(np.isfinite(p.max_speed), p.max_speed, p.input_limit), p.input_limit)
        self._r2 = p.goal_radius ** 2
        self._dd = np.flatnonzero(p.is_diffdrive)
        self._any_dd = bool(self._dd.size)
        self._inv_limit = 1.0 / np.maximum(p.input_limit, 1e-12)
        # the parts of the output that never change (the trace copies what it keeps)
        z, zi = np.zeros(n), np.zeros(n, np.int64)
        self._const = dict(status=np.full(n, STATUS_SOLVED, dtype=np.int64), hS=np.full(n, -np.inf), delta1=z,
                           delta2=z, n_rows=np.full(n, 4, np.int64), n_pair_rows=zi, n_neighbors=zi,
                           solve_time_s=z, pair_i=zi[:0], pair_j=zi[:0], pair_constrained=np.zeros(0, dtype=bool),
                           overflow=0, deadlocked=np.zeros(n, dtype=bool), solve_s=0.0)

    def step(self, obs: Observations) -> ControlOutput:
        t0 = clock.now()
        p = self.p
        x = obs.own_position
        d = p.goal - x
        v = nominal_velocity(x, p.goal, self._speed, self.k_p)
        # into the box |v_x|, |v_y| <= limit (holonomic): scale by the larger component's excess
        ratio = np.maximum(np.abs(v[:, 0]), np.abs(v[:, 1])) * self._inv_limit
        if self._any_dd:  # the wheel-speed rows instead (the box does not apply to them)
            dd = self._dd
            A_w, b_w = wheel_limit_rows(obs.own_heading[dd], p.lookahead[dd], p.wheel_radius[dd],
                                        p.track_width[dd], p.max_wheel_speed[dd])
            lhs = np.einsum("nkd,nd->nk", A_w, v[dd])
            ratio[dd] = np.max(np.where(lhs > 0, lhs / np.maximum(b_w, 1e-12), 0.0), axis=1)
        v /= np.maximum(ratio, 1.0)[:, None]
        V = d[:, 0] * d[:, 0] + d[:, 1] * d[:, 1] - self._r2
        t1 = clock.now()
        return ControlOutput(command=v, V=V, assembly_s=t1 - t0, **self._const)
