"""Deadlock (Remark 4): detect agents stalled far from their goals and bias their cost to the right.

Detection: an agent is *stalled* while its speed toward its goal (the component of its measured
velocity along -grad V) is under ``deadlock_speed``, its speed is under 4 ``deadlock_speed``,
V > 0 and its last solved delta_1 > 0; after ``deadlock_time`` s of stalling it is
*deadlocked* until it makes progress again (speed toward the goal over 4 ``deadlock_speed``)
or arrives.  Counting slow sideways creep as stalled catches a symmetric jam early (it decays
asymptotically and is never quite still); the speed bound keeps an agent that is running away
from a neighbour (fast, but away from its goal) from counting.

Stalls by progress (``stall_detector = "progress"``, the default; the speed rule above is
``"speed"``).  With togo = 2 V / |grad V| (the distance to the goal disc's centre minus r^2 / d
for the built-in goal; any V's first-order distance to its zero for a user goal set), an agent
is *stalled* while V > 0 and, over the last window W = ``stall_window``,

    togo(t - W) - togo(t) < f min(togo(t - W), v_top W)          (f = ``stall_fraction``)

(v_top its largest point speed).  Net progress over a window sees an agent that oscillates (the
sensing-edge livelock of issue 13: its speed never drops) as well as one that stands still.  An
agent that has reached its goal once is not stalled when a passing neighbour nudges it out of
the disc.  The stalled agents are the deadlocked ones (bias on) when ``deadlock_bias`` > 0.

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

    def __init__(self, n: int, control_dt: float = 0.01, stall_window: np.ndarray | None = None):
        self.stall = np.zeros(n)  # s spent stalled (speed rule)
        self.deadlocked = np.zeros(n, dtype=bool)
        self.stalled = np.zeros(n, dtype=bool)  # the detector's flags (progress or speed rule)
        self._slow = np.zeros(n, dtype=bool)  # the speed rule's flags (with its hysteresis)
        self.last_delta1 = np.zeros(n)  # delta_1 of the last solved QP
        # progress detector: ring buffer of each agent's distance to go, one window long
        w = np.full(n, 1.0) if stall_window is None else np.asarray(stall_window, dtype=float)
        self._win = np.maximum(np.round(w / control_dt).astype(np.int64), 1)
        self._togo = np.zeros((int(self._win.max(initial=1)), n))
        self._k = 0
        self._arrived = np.zeros(n, dtype=bool)  # reached the goal set at least once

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
        self._slow = ((self._slow & ~moving & away) | (self.stall >= p.deadlock_time)) & away
        by_progress = self._progress_stall(p, V, gnorm)
        self.stalled = np.where(p.stall_progress, by_progress, self._slow)
        self.deadlocked = self.stalled & (p.deadlock_bias > 0) & away
        if np.any(self.deadlocked):
            d = self.deadlocked
            right = np.stack([to_goal[d, 1], -to_goal[d, 0]], axis=1)
            coef = -qp.c[d, CLF_ROW]  # the row's slack coefficient (V, or its capped form)
            pull = (p.q[d] + p.w_clf[d] * np.maximum(self.last_delta1[d], 0.0)) * gnorm[d] / np.maximum(coef, 1e-12)
            pull = np.minimum(pull, MAX_PULL)
            qp.v_f[d] -= (p.deadlock_bias[d] * pull)[:, None] * right

    def _progress_stall(self, p: FleetParams, V: np.ndarray, gnorm: np.ndarray) -> np.ndarray:
        """(N,) bool: stalled by progress over the window (module doc); pushes this step's togo."""
        togo = np.where(gnorm > 1e-12, 2.0 * np.maximum(V, 0.0) / np.maximum(gnorm, 1e-12), 0.0)
        W, k, buf = self._win, self._k, self._togo
        old = buf[(k - W) % buf.shape[0], np.arange(p.n)]
        reach = np.where(np.isfinite(p.max_speed), p.max_speed, 1e3) * W * p.control_dt
        need = p.stall_fraction * np.minimum(old, reach)
        self._arrived |= V <= 0
        stalled = (V > 0) & (k >= W) & (old - togo < need) & ~self._arrived
        buf[k % buf.shape[0]] = togo
        self._k += 1
        return stalled

    def record(self, delta1: np.ndarray, solved: np.ndarray) -> None:
        """Keep this step's delta_1 where the QP was solved (the last one elsewhere)."""
        self.last_delta1 = np.where(solved, delta1, self.last_delta1)
