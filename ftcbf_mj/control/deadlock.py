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
the disc.  With waypoints togo is measured to the current target: when the target changes, the
agent's window restarts (togo jumps by the next leg's length, which is not a stall), and only the
final goal counts as reached.  The stalled agents are the deadlocked ones (bias on) when ``deadlock_bias`` > 0.

Resolution runs in *episodes* (progress rule): an episode starts when an agent that avoids others
is stalled with a neighbour in sight and none ended within the last window; it lasts while the
agent is away from its goal, has a neighbour in sight and makes no progress (speed toward the
goal under 4 ``deadlock_speed``), for at most ``deadlock_episode_max`` s (0: no limit).  An episode
that times out still stalled flips the side of the next one (right <-> left: a wall or a parked
crowd on the right); any other end restores the right-hand side.  The agents in an episode are the *deadlocked* ones.  (Switching
the bias with the stall flag itself flickers, and a bias left on after the agent got free drove it
in circles away from its goal.)  With the speed rule the deadlocked agents are the stalled ones.

While deadlocked, the linear cost on v gets a term pulling to the right of the goal direction t,
scaled to the CLF row's own pull on v, P = min((q + w_1 max(delta_1, 0)) |grad V| / c, 1e6)
(c the CLF row's slack coefficient, V for the printed row, :func:`.rows.clf_slack_coefficient`):

    v_f -= s_i b(tau) P R(-90 deg) t,    b(tau) = min(b_dl (1 + g tau), max(b_dl + f_i (b_max - b_dl), b_dl)),

s_i = +1 (right) or -1 (left) the episode's side, tau its age, b_dl = ``deadlock_bias`` (dimensionless: 1 turns the preferred direction by
45 degrees), g = ``deadlock_growth``, b_max = ``deadlock_bias_max``, f_i = clip(togo_i / R_s, 0, 1)
(togo = 2 V / |grad V|, the distance to go; f_i = 1 while the target is a waypoint): within R_s of the goal the ceiling falls back toward
b_dl, because a grown bias (72 degrees at 3) near the goal made differential-drive robots orbit
their goals among neighbours parked there.

Anticipation (every step, before any stall), for agents that avoid others:

    v_f -= a_i min(1, sum_j prox_ij ahead_ij) f_i P R(-90 deg) t,
    prox_ij = clip(1 - (|x_i - x^_j| - D_ij) / (R_s - D_ij), 0, 1),   ahead_ij = max(0, cos(x^_j - x_i, t)),

over the sensed neighbours j (D_ij the pair's robust reach), a_i = ``anticipation``: agents that
meet head-on or converge on a point start passing on the same side (a roundabout convention)
before they jam; the fade within R_s of the goal keeps an agent from orbiting its goal among
neighbours parked there.

Only ``v_f`` (the cost) changes: every row of the QP, and so every barrier guarantee, is untouched.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from .params import CLF_ROW, FleetParams
from .solvers.problem import QPBatch

if TYPE_CHECKING:
    from ..sensing import Observations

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
        self._target = np.zeros(n, dtype=np.int64)  # each agent's current target index (waypoints)
        self._since = np.zeros(n, dtype=np.int64)  # step its window last restarted (target change)
        self._episode_age = np.zeros(n)  # s the current resolution episode has lasted
        self._episode_end = np.full(n, -(10 ** 9), dtype=np.int64)  # step the last episode ended
        self.side = np.ones(n)  # +1: the episode's bias pulls to the right of the goal direction, -1: left

    def apply(self, qp: QPBatch, p: FleetParams, own_velocity: np.ndarray, V: np.ndarray,
              obs: "Observations | None" = None, target: np.ndarray | None = None,
              final: np.ndarray | None = None) -> None:
        """Update the stall timers, flags and episodes from this step's QP (its CLF row), the
        measured velocities and the sensed neighbours ``obs`` (pairs, estimates), and add the
        right-hand bias of deadlocked agents and the anticipation to ``qp.v_f`` (module doc).
        ``target``: (N,) index of each agent's current target, and ``final`` (N,) bool: that target
        is the goal (both None: every agent tracks its goal)."""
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
        k = self._k  # this step's index (before _progress_stall advances it)
        togo = distance_to_go(V, gnorm)
        final = np.ones(p.n, dtype=bool) if final is None else final
        if target is not None:
            changed = target != self._target
            self._since = np.where(changed, k, self._since)
            self._target = np.array(target, dtype=np.int64, copy=True)
        # f_i: 0 at the goal, 1 from R_s on, and 1 toward a waypoint
        fade = np.where(final, np.clip(togo / p.sensing_radius, 0.0, 1.0), 1.0)
        by_progress = self._progress_stall(p, V, togo, final)
        self.stalled = np.where(p.stall_progress, by_progress, self._slow)
        in_sight = np.zeros(p.n, dtype=bool)
        if obs is not None and len(obs.pair_i):
            in_sight[obs.pair_i] = True
        on = (p.deadlock_bias > 0) & away & in_sight & p.avoids
        timed_out = self._episode_age >= np.where(p.deadlock_episode_max > 0, p.deadlock_episode_max, np.inf)
        keep = self.deadlocked & on & ~moving & ~timed_out
        start = self.stalled & on & ~self.deadlocked & (k - self._episode_end >= self._win)
        ended = self.deadlocked & ~keep
        self._episode_end = np.where(ended, k, self._episode_end)
        # an episode that timed out still stalled turns the next one to the other side (a wall on the
        # right); any other end restores the right-hand convention
        failed = ended & on & ~moving & timed_out
        self.side = np.where(failed, -self.side, np.where(ended, 1.0, self.side))
        self.deadlocked = np.where(p.stall_progress, keep | start, self._slow & (p.deadlock_bias > 0) & away)
        self._episode_age = np.where(self.deadlocked, self._episode_age + p.control_dt, 0.0)
        coef = -qp.c[:, CLF_ROW]  # the row's slack coefficient (V, or its capped form)
        if np.any(self.deadlocked):
            d = self.deadlocked
            b0 = p.deadlock_bias[d]
            b = np.minimum(b0 * (1.0 + p.deadlock_growth[d] * self._episode_age[d]),  # ceiling: b_dl near the goal
                           np.maximum(b0 + fade[d] * (p.deadlock_bias_max[d] - b0), b0))
            qp.v_f[d] -= (self.side[d] * b * self._pull(p, d, gnorm, coef))[:, None] * _right(to_goal[d])
        if obs is not None and len(obs.pair_i) and np.any(p.anticipation > 0):
            w = anticipation_weight(p, obs, to_goal, fade)
            m = away & (w > 0) & (p.anticipation > 0) & p.avoids
            if np.any(m):
                qp.v_f[m] -= (p.anticipation[m] * w[m] * self._pull(p, m, gnorm, coef))[:, None] * _right(to_goal[m])

    @property
    def arrived(self) -> np.ndarray:
        """(N,) bool: the agent has reached its goal (every waypoint passed) at least once."""
        return self._arrived

    def _pull(self, p: FleetParams, m: np.ndarray, gnorm: np.ndarray, coef: np.ndarray) -> np.ndarray:
        """P of the agents ``m``: the CLF row's pull on v, (q + w_1 max(delta_1, 0)) |grad V| / c, capped."""
        pull = (p.q[m] + p.w_clf[m] * np.maximum(self.last_delta1[m], 0.0)) * gnorm[m] / np.maximum(coef[m], 1e-12)
        return np.minimum(pull, MAX_PULL)

    def _progress_stall(self, p: FleetParams, V: np.ndarray, togo: np.ndarray, final: np.ndarray) -> np.ndarray:
        """(N,) bool: stalled by progress over the window (module doc); pushes this step's togo.
        ``final``: (N,) the agent's target is its goal (not a waypoint)."""
        W, k, buf = self._win, self._k, self._togo
        old = buf[(k - W) % buf.shape[0], np.arange(p.n)]
        reach = np.where(np.isfinite(p.max_speed), p.max_speed, 1e3) * W * p.control_dt
        need = p.stall_fraction * np.minimum(old, reach)
        self._arrived |= (V <= 0) & final
        stalled = (V > 0) & (k - self._since >= W) & (old - togo < need) & ~self._arrived
        buf[k % buf.shape[0]] = togo
        self._k += 1
        return stalled

    def record(self, delta1: np.ndarray, solved: np.ndarray) -> None:
        """Keep this step's delta_1 where the QP was solved (the last one elsewhere)."""
        self.last_delta1 = np.where(solved, delta1, self.last_delta1)


def _right(t: np.ndarray) -> np.ndarray:
    """(M, 2) the unit directions ``t`` turned by -90 degrees (to the right)."""
    return np.stack([t[:, 1], -t[:, 0]], axis=1)


def anticipation_weight(p: FleetParams, obs: "Observations", to_goal: np.ndarray, fade: np.ndarray) -> np.ndarray:
    """(N,) min(1, sum_j prox_ij ahead_ij) f_i over the sensed pairs, ``fade`` = f_i (module doc)."""
    pi, pj = obs.pair_i, obs.pair_j
    r = obs.est_position - obs.own_position[pi]  # from i to its neighbour's estimate
    dist = np.maximum(np.linalg.norm(r, axis=1), 1e-9)
    D = p.pair_reach(pi, pj)
    prox = np.clip(1.0 - (dist - D) / np.maximum(p.sensing_radius[pi] - D, 1e-9), 0.0, 1.0)
    ahead = np.maximum(np.sum(r * to_goal[pi], axis=1) / dist, 0.0)
    w = np.zeros(p.n)
    np.add.at(w, pi, prox * ahead)
    return np.minimum(w, 1.0) * fade


def distance_to_go(V: np.ndarray, gnorm: np.ndarray) -> np.ndarray:
    """(N,) togo = 2 V / |grad V|, the first-order distance to V = 0 (0 inside the goal set)."""
    return np.where(gnorm > 1e-12, 2.0 * np.maximum(V, 0.0) / np.maximum(gnorm, 1e-12), 0.0)
