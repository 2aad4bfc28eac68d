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
goal under 4 ``deadlock_speed``), for at most ``deadlock_episode_max`` s (0: no limit), and only while
it does not carry the agent away: an episode ends once the agent's togo exceeds its value at the
episode's start by 0.4 R_s (``deadlock_kernel.CARRIED``; re-based when the target changes).  A
neighbour crossing the agent's path on its right-hand side pushed a holonomic robot 2.4 m back from
its goal in 4 s: the bias pulled it into the crosser's path, the pair row made it give way along
the crosser's motion, and only the time-out flipped it (docs/liveness.md, section 20).  It also
ends on an *excursion*: once the agent has travelled 0.6 R_s (``deadlock_kernel.EXCURSION``; the
sum of |v| dt since the episode's start) without getting 0.4 R_s nearer its goal.  Such an agent
is moving, but sideways, usually swept along a roundabout of others (docs/liveness.md, section 22).
An episode that times out still stalled, or ends carried or on an excursion, flips the side of the
next one (right <-> left: a wall, a parked crowd or a crosser on the right); any other end
restores the right-hand side.  The agents in an episode are the *deadlocked* ones.  (Switching
the bias with the stall flag itself flickers, and a bias left on after the agent got free drove it
in circles away from its goal.)  With the speed rule the deadlocked agents are the stalled ones.

While deadlocked, the linear cost on v gets a term pulling to the right of the goal direction t,
scaled to the CLF row's own pull on v, P = min((q + w_1 max(delta_1, 0)) |grad V| / c, 1e6)
(c the CLF row's slack coefficient, V for the printed row, :func:`.clf_kernel.clf_coefficients`),
and for the bias at most w_v s* (w_v = w_u + w_s the cost's weight on v; s* = (q y + w_1 y^2 v_FxT)
/ (w_u + w_1 y^2), y = |grad V| / c, v_FxT = decay / |grad V|, the speed along t the CLF row prefers
with delta_1 eliminated), so that the sideways speed it asks for is at most b times s*.  Near the
goal c -> V makes the first term grow like 1 / V while s* falls; without the cap a holonomic robot
0.2 m from its goal, deadlocked beside a parked neighbour, orbited it at the box's 7 m/s
(docs/liveness.md, section 19):

    v_f -= s_i b(tau) min(P, w_v s*) R(-90 deg) t,    b(tau) = min(b_dl (1 + g tau), max(b_dl + f_i (b_max - b_dl), b_dl)),

s_i = +1 (right) or -1 (left) the episode's side, tau its age, b_dl = ``deadlock_bias`` (dimensionless: 1 turns the preferred direction by
45 degrees), g = ``deadlock_growth``, b_max = ``deadlock_bias_max``, f_i = clip(togo_i / R_s, 0, 1)
(togo = 2 V / |grad V|, the distance to go; f_i = 1 while the target is a waypoint): within R_s of the goal the ceiling falls back toward
b_dl, because a grown bias (72 degrees at 3) near the goal made differential-drive robots orbit
their goals among neighbours parked there.

Anticipation (every step, before any stall), for agents that avoid others:

    v_f -= a_i min(1, sum_j prox_ij ahead_ij) f_i P R(-90 deg) t,
    prox_ij = clip(1 - (|x_i - x^_j| - D_ij) / (R_s - D_ij), 0, 1),   ahead_ij = max(0, cos(x^_j - x_i, t)),

over the sensed neighbours j (D_ij the pair's robust reach) whose estimated speed |v^_j| is at
least s_i = ``anticipation_min_speed`` (4 ``deadlock_speed`` for rate-limited agents, 0 for the
others) and, when the target is the goal, whose gap |x_i - x^_j| - D_ij is under togo_i (a
neighbour farther than the goal cannot be in the way: near the goal f_i P does not vanish, since
P grows like 1 / V, and a robot parked just beyond the goal held a holonomic robot 0.15 m outside
its goal disc for the rest of the run, docs/liveness.md, section 12), a_i = ``anticipation``:
agents that meet head-on or converge on a point start passing on the same side (a roundabout
convention) before they jam; the fade within R_s of the goal keeps an
agent from orbiting its goal among neighbours parked there.  A rate-limited agent does not turn
for a neighbour that stands (parked at its goal, or stalled): turned right beside a robot parked in
an aisle it wedged itself against the shelf and never got by (docs/liveness.md, section 11).

Only ``v_f`` (the cost) changes: every row of the QP, and so every barrier guarantee, is untouched.
The per-step arithmetic is compiled (:mod:`.deadlock_kernel`, the only copy of these formulas).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from .deadlock_kernel import MAX_PULL, deadlock_step
from .params import CLF_ROW, FleetParams
from .solvers.problem import QPBatch

if TYPE_CHECKING:
    from ..sensing import Observations

__all__ = ["MAX_PULL", "DeadlockMonitor"]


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
        self._episode_togo = np.zeros(n)  # togo when the current episode started
        self._episode_path = np.zeros(n)  # m the agent has travelled in the current episode (sum of |v| dt)
        self.side = np.ones(n)  # +1: the episode's bias pulls to the right of the goal direction, -1: left

    def apply(self, qp: QPBatch, p: FleetParams, own_velocity: np.ndarray, V: np.ndarray,
              obs: "Observations | None" = None, target: np.ndarray | None = None,
              final: np.ndarray | None = None, reach: np.ndarray | None = None) -> None:
        """Update the stall timers, flags and episodes from this step's QP (its CLF row), the
        measured velocities and the sensed neighbours ``obs`` (pairs, estimates), and add the
        right-hand bias of deadlocked agents and the anticipation to ``qp.v_f`` (module doc).
        ``target``: (N,) index of each agent's current target, and ``final`` (N,) bool: that target
        is the goal (both None: every agent tracks its goal).  ``reach``: (P,) the reach D_ij of the
        sensed pairs when the caller has it (the assembly's pair geometry); None: computed here."""
        if target is not None:
            self._since = np.where(target != self._target, self._k, self._since)
            self._target = np.array(target, dtype=np.int64, copy=True)
        n = p.n
        if final is None:
            final = p.every_target_final
        pair_i = obs.pair_i if obs is not None else np.zeros(0, dtype=np.int64)
        anticipate = bool(len(pair_i)) and p.any_anticipates
        if anticipate:
            r = obs.est_position - obs.own_position[pair_i]  # from i to its neighbour's estimate
            reach = p.pair_reach(pair_i, obs.pair_j) if reach is None else reach
            v_est = np.ascontiguousarray(obs.est_velocity, dtype=float)
        else:
            r, reach, v_est = np.zeros((0, 2)), np.zeros(0), np.zeros((0, 2))
        stalled, deadlocked = np.empty(n, dtype=bool), np.empty(n, dtype=bool)
        deadlock_step(qp.A[:, CLF_ROW], V, own_velocity, -qp.c[:, CLF_ROW], qp.v_f, final,
                      np.asarray(pair_i, dtype=np.int64), anticipate, r, reach, v_est, self._k, p.control_dt,
                      p.deadlock_speed, p.deadlock_time, p.sensing_radius, p.max_speed, p.stall_fraction,
                      p.stall_progress, p.deadlock_bias, p.deadlock_growth, p.deadlock_bias_max,
                      p.deadlock_episode_max, p.anticipation, p.anticipation_min_speed, p.avoids, p.q, p.w_clf,
                      p.w_input, -qp.b[:, CLF_ROW], qp.v_w[:, 0],
                      self.last_delta1, self._win,
                      self._since, self.stall, self._slow, self._arrived, self._togo, self._episode_age,
                      self._episode_end, self.side, self._episode_togo, self._episode_path, self.deadlocked,
                      stalled, deadlocked)
        self.stalled, self.deadlocked = stalled, deadlocked
        self._k += 1

    @property
    def arrived(self) -> np.ndarray:
        """(N,) bool: the agent has reached its goal (every waypoint passed) at least once."""
        return self._arrived

    def record(self, delta1: np.ndarray, solved: np.ndarray) -> None:
        """Keep this step's delta_1 where the QP was solved (the last one elsewhere)."""
        self.last_delta1 = np.where(solved, delta1, self.last_delta1)

