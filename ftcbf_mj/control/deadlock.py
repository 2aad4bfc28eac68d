"""Deadlock (Remark 4): detect agents stalled far from their goals and bias their cost to the right.

Detection: an agent is *stalled* while its speed toward its goal (the component of its measured
velocity along -grad V) is under ``deadlock_speed``, its speed is under 4 ``deadlock_speed``,
V > 0 and its last solved delta_1 > 0; after ``deadlock_time`` s of stalling it is
*deadlocked* until it makes progress again (speed toward the goal over 4 ``deadlock_speed``)
or arrives.  Counting slow sideways creep as stalled catches a symmetric jam early (it decays
asymptotically and is never quite still); the speed bound keeps an agent that is running away
from a neighbour (fast, but away from its goal) from counting.

Resolution: while deadlocked, the linear cost on v gets a term pulling to the right of the goal
direction t, scaled to the CLF row's own pull on v:

    v_f -= b_dl min((q + w_1 max(delta_1, 0)) |grad V| / c, 1e6) R(-90 deg) t,

(c the CLF row's slack coefficient, V for the printed row, :func:`.rows.clf_slack_coefficient`)

so ``deadlock_bias`` b_dl is dimensionless (1 turns the preferred direction by 45 degrees).
Only the cost changes: every row of the QP, and so every barrier guarantee, is untouched.
"""

from __future__ import annotations

import numpy as np

from .params import CLF_ROW, FleetParams
from .solvers.problem import QPBatch

MAX_PULL = 1e6  # cap of the bias scale (V -> 0 at the goal boundary)


class DeadlockMonitor:
    """Per-agent stall timers and deadlock flags; :meth:`apply` each step before solving."""

    def __init__(self, n: int):
        self.stall = np.zeros(n)  # s spent stalled
        self.deadlocked = np.zeros(n, dtype=bool)
        self.last_delta1 = np.zeros(n)  # delta_1 of the last solved QP

    def apply(self, qp: QPBatch, p: FleetParams, own_velocity: np.ndarray, V: np.ndarray) -> None:
        """Update the stall timers and flags from this step's QP (its CLF row) and the measured
        velocities, and add the right-hand bias of deadlocked agents to ``qp.v_f`` (module doc)."""
        grad = qp.A[:, CLF_ROW]  # grad V (the CLF row's coefficients on v)
        gnorm = np.linalg.norm(grad, axis=1)
        to_goal = -grad / np.maximum(gnorm, 1e-12)[:, None]
        progress = np.sum(own_velocity * to_goal, axis=1)
        away = (V > 0) & (gnorm > 1e-12)
        speed = np.linalg.norm(own_velocity, axis=1)
        stalled = (progress < p.deadlock_speed) & (speed < 4.0 * p.deadlock_speed) & away & (self.last_delta1 > 0)
        self.stall = np.where(stalled, self.stall + p.control_dt, 0.0)
        moving = progress > 4.0 * p.deadlock_speed
        self.deadlocked = (self.deadlocked & ~moving & away) | (self.stall >= p.deadlock_time)
        self.deadlocked &= (p.deadlock_bias > 0) & away
        if np.any(self.deadlocked):
            d = self.deadlocked
            right = np.stack([to_goal[d, 1], -to_goal[d, 0]], axis=1)
            coef = -qp.c[d, CLF_ROW]  # the row's slack coefficient (V, or its capped form)
            pull = (p.q[d] + p.w_clf[d] * np.maximum(self.last_delta1[d], 0.0)) * gnorm[d] / np.maximum(coef, 1e-12)
            pull = np.minimum(pull, MAX_PULL)
            qp.v_f[d] -= (p.deadlock_bias[d] * pull)[:, None] * right

    def record(self, delta1: np.ndarray, solved: np.ndarray) -> None:
        """Keep this step's delta_1 where the QP was solved (the last one elsewhere)."""
        self.last_delta1 = np.where(solved, delta1, self.last_delta1)
