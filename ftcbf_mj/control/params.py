"""Per-agent controller, robot and sensor parameters as plain arrays, and the QP's row layout.

:class:`FleetParams` is built once per run from a scene by :func:`ftcbf_mj.inputs.fleet_params`
(the only place that reads a scene); this package never sees a scene or a file.  Every field is
required and holds its neutral value where a feature is off (zeros, inf, False), so no code
here tests for a missing field.

Row layout of every agent's QP (slots; unused ones are padding):

    [0:4]    input limits (11b): a box (holonomic) or the 4 wheel-speed rows (diffdrive),
             intersected with the rate rows and the speed cap
    [4]      fixed-time CLF (11c)
    [...]    safe set (11d): 1 row for an ellipse or 4 for a box (4 if any agent has a box)
    [...]    workspace box (4 rows), if the scene has one
    [...]    user barriers (one row each)
    [...]    obstacle rows (:mod:`.obstacle_rows`): ``n_obstacle_slots`` = min(OBSTACLE_SLOTS, K)
             for a scene with K > 0 obstacles, none without; the nearest ones within R_s
    [...]    robust pair rows (11e) and cone rows: ``max_neighbors`` slots
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np

from ..obstacles import ObstacleSet
from ..robots import box_rows
from . import reach
from .barriers import Barrier, GoalSet
from .sets import FixedTimeGains

N_INPUT_ROWS = 4  # slots [0:4]
CLF_ROW = N_INPUT_ROWS  # slot of row (11c)
OBSTACLE_SLOTS = 12  # obstacle-row slots per agent at most (the nearest obstacles within R_s; docs/obstacles.md)
WAYPOINT_SWITCH_RADIUS = 0.4  # m: move on from a waypoint within this of it, with the next target in sight


@dataclass
class FleetParams:
    """Per-agent parameters as (N,) arrays (N x 2 for points), units SI."""

    n: int
    control_dt: float  # s
    # robots
    is_diffdrive: np.ndarray  # bool
    lookahead: np.ndarray  # m, controlled point ahead of the axle (0 holonomic)
    wheel_radius: np.ndarray  # m
    track_width: np.ndarray  # m
    max_wheel_speed: np.ndarray  # rad/s
    input_limit: np.ndarray  # m/s, box bound on each component of u (holonomic)
    max_speed: np.ndarray  # m/s, largest controlled-point speed (guard distances, safe-set tightening)
    accel_limit: np.ndarray  # m/s^2 rate rows (wheel rim / u component), 0 = none
    speed_cap: np.ndarray  # m/s cap on the controlled point's speed, inf = none
    brake_accel: np.ndarray  # m/s^2 isotropic braking capability, inf = unlimited
    # goal and CLF (11c)
    goal: np.ndarray  # (N, 2) goal of the controlled point
    goal_radius: np.ndarray  # m
    gains: FixedTimeGains
    goal_sets: dict[int, GoalSet]  # agent -> user goal set replacing the disc goal
    # safe sets (11d), workspace, user barriers
    has_ellipse: np.ndarray  # bool
    ellipse_center: np.ndarray  # (N, 2)
    ellipse_Q: np.ndarray  # (N, 2, 2), 1/m^2
    ellipse_lambda_max: np.ndarray  # largest eigenvalue of Q, 1/m^2
    safe_set_tightening: np.ndarray  # bool: the ellipse row keeps its second-order term (rows.py)
    has_box: np.ndarray  # bool
    box_lo: np.ndarray  # (N, 2), -inf without a box
    box_hi: np.ndarray  # (N, 2), +inf without a box
    has_workspace: bool
    workspace_lo: np.ndarray  # (2,), -inf without a workspace
    workspace_hi: np.ndarray  # (2,), +inf without a workspace
    barriers: tuple[Barrier, ...]
    # neighbours, sensing and pair rows (11e)
    safety_distance: np.ndarray  # d_s, m
    measurement_error: np.ndarray  # eps, m
    sensing_radius: np.ndarray  # R_s, m
    velocity_error: np.ndarray  # eps_v, m/s
    estimate_model: np.ndarray  # sensing.MODEL_* codes
    velocity_filter: np.ndarray  # s, time constant of the velocity estimate filter
    correlation_time: np.ndarray  # s, the correlated estimate model's (sensing.py)
    dropout_probability: np.ndarray  # per period and sensed pair, the dropout model's start rate
    dropout_duration: np.ndarray  # s, the dropout model's mean dropout length
    set_membership: np.ndarray  # bool: the agent's pair rows read set-membership estimates (control/estimation.py)
    estimate_displacement: bool  # the set-membership estimator moves sets by the measured displacement
    estimate_speed: np.ndarray  # m/s, speed bound the estimators assume for this agent as a neighbour
    tracking_margin: np.ndarray  # m
    row_floor: np.ndarray  # bool: row_reachability = "floor" (control/reachability.py)
    reach_budget: np.ndarray  # fraction of eps a floor-lifted pair row may give up
    surprise: np.ndarray  # m: one period's unforeseeable closing by this agent (0 if it avoids)
    use_surprise: np.ndarray  # bool: this agent's reach to others includes their surprise margin
    policy: np.ndarray  # cooperation.POLICY_* codes
    coop_gain: np.ndarray  # 1/s, alpha_c of Definition 2
    guard_factor: np.ndarray
    max_neighbors: np.ndarray  # int64, pair-row slots
    avoids: np.ndarray  # bool: the agent avoids other agents (has pair rows)
    cooperative_flag: np.ndarray  # bool: the scene's cooperative flag (False: never dropped)
    worst_velocity: np.ndarray  # bool: pair rows hold for the latest velocity estimate too
    inside_robust: np.ndarray  # bool: cone rows replace (11e) inside the reach
    asymmetric_braking: np.ndarray  # bool: pair_braking = "asymmetric" (.reach.avoiding_pair_brake_accel)
    recovery_gain: np.ndarray  # 1/s
    recovery_weight: np.ndarray
    # cost
    w_input: np.ndarray  # w_u
    w_clf: np.ndarray  # w_1
    w_safe: np.ndarray  # w_2 (safe set, workspace, user barriers)
    w_pair: np.ndarray  # w_n
    w_smooth: np.ndarray  # w_s
    q: np.ndarray  # linear cost of delta_1
    clf_length: np.ndarray  # m: L of the capped CLF normalisation (rows.clf_row), inf = the paper's V
    slack_min: np.ndarray  # 1/s, lower bound of delta_2 and delta_j: 0, or -inf (free, as printed)
    slack_max: np.ndarray  # 1/s, upper bound of delta_2 and delta_j (inf: none)
    nominal_velocity: np.ndarray  # (N, 2) the cost pulls v toward it with weight w_u (zeros: none)
    goal_damping: np.ndarray  # weight of the damped goal approach, in units of w_u
    # deadlock (Remark 4)
    deadlock_time: np.ndarray  # s
    deadlock_speed: np.ndarray  # m/s
    deadlock_bias: np.ndarray  # dimensionless, 0 disables
    # static obstacles and waypoints (neutral: no obstacles, no waypoints)
    obstacles: ObstacleSet  # packed shapes, len 0 without obstacles
    obstacle_inflation: np.ndarray  # R = body radius + lookahead + tracking margin, m
    n_obstacle_slots: int  # obstacle-row slots per agent (0 without obstacles)
    waypoints: tuple[np.ndarray, ...]  # (W_i, 2) per agent, targets before ``goal`` (empty: none)
    waypoint_switch: float  # m, WAYPOINT_SWITCH_RADIUS
    reroutes: np.ndarray  # bool: route = "auto", re-planned from where it is when stalled behind an obstacle (.detour)
    stall_progress: np.ndarray  # bool: stalls by progress (deadlock.py), else by speed (the old rule)
    stall_window: np.ndarray  # s
    stall_fraction: np.ndarray  # of min(distance to go, top speed x window)
    deadlock_growth: np.ndarray  # 1/s, growth of the bias over an episode
    deadlock_bias_max: np.ndarray  # dimensionless, the grown bias's ceiling
    deadlock_episode_max: np.ndarray  # s, longest resolution episode (0: no limit)
    anticipation: np.ndarray  # right-hand pull per unit proximity of the neighbours ahead (0: off)
    anticipation_min_speed: np.ndarray  # m/s: slower neighbours (estimated) do not count in it (0: all count)
    yield_margin: np.ndarray  # m beyond the robust reach that a parked agent clears for a neighbour (0: off)
    yield_speed: np.ndarray  # m/s, the fastest a parked agent's yielding target moves

    # -- row layout (computed once: the layout does not change during a run) ---------------
    @cached_property
    def n_safe_slots(self) -> int:
        return 4 if np.any(self.has_box) else (1 if np.any(self.has_ellipse) else 0)

    @property
    def n_workspace_slots(self) -> int:
        return 4 if self.has_workspace else 0

    @property
    def safe_base(self) -> int:
        """First safe-set slot."""
        return CLF_ROW + 1

    @cached_property
    def barrier_base(self) -> int:
        """First user-barrier slot."""
        return self.safe_base + self.n_safe_slots + self.n_workspace_slots

    @cached_property
    def obstacle_base(self) -> int:
        """First obstacle-row slot (after the user barriers)."""
        return self.barrier_base + len(self.barriers)

    @cached_property
    def pair_base(self) -> int:
        """First pair slot."""
        return N_INPUT_ROWS + 1 + self.n_safe_slots + self.n_workspace_slots + len(self.barriers) + self.n_obstacle_slots

    # -- per-run constants of the row builders (computed once; the parameters do not change) ------
    @cached_property
    def holonomic_agents(self) -> np.ndarray:
        """(H,) indices of the holonomic agents."""
        return np.flatnonzero(~self.is_diffdrive)

    @cached_property
    def ellipse_agents(self) -> np.ndarray:
        """(E,) indices of the agents with an elliptic safe set."""
        return np.flatnonzero(self.has_ellipse)

    @cached_property
    def box_agents(self) -> np.ndarray:
        """(B,) indices of the agents with a box safe set."""
        return np.flatnonzero(self.has_box)

    @cached_property
    def input_box(self) -> tuple[np.ndarray, np.ndarray]:
        """(N, 4, 2), (N, 4): the input box rows |u_x|, |u_y| <= ``input_limit`` (:func:`ftcbf_mj.robots.box_rows`);
        copy before writing."""
        return box_rows(self.input_limit, self.n)

    @cached_property
    def any_diffdrive(self) -> bool:
        return bool(np.any(self.is_diffdrive))

    @cached_property
    def holonomic_rate_rows(self) -> bool:
        """Some holonomic agent has rate rows (an acceleration limit)."""
        return bool(np.any(self.accel_limit[self.holonomic_agents] > 0))

    @cached_property
    def damped_goal_approach(self) -> np.ndarray:
        """(N,) bool: the agents with the damped goal approach (rate rows and ``goal_damping`` > 0, :mod:`.rows`)."""
        return (self.accel_limit > 0) & (self.goal_damping > 0)

    @cached_property
    def any_damped(self) -> bool:
        return bool(np.any(self.damped_goal_approach))

    @cached_property
    def every_target_final(self) -> np.ndarray:
        """(N,) True: every agent's target is its goal (what ``final = None`` means to the row builders
        and the deadlock monitor; read, never written)."""
        return np.ones(self.n, dtype=bool)

    @cached_property
    def any_anticipates(self) -> bool:
        """Some agent has the right-hand anticipation (``anticipation`` > 0, :mod:`.deadlock`)."""
        return bool(np.any(self.anticipation > 0))

    @cached_property
    def any_yields(self) -> bool:
        """Some agent parked at its goal makes way (``yield_margin`` > 0, :mod:`.yielding`)."""
        return bool(np.any(self.yield_margin > 0))

    @cached_property
    def has_waypoints(self) -> bool:
        """Some agent has waypoints (computed once: read twice per step, O(N))."""
        return any(len(w) for w in self.waypoints)

    @cached_property
    def n_waypoints(self) -> np.ndarray:
        """(N,) int, each agent's number of waypoints (a target index equal to it is the goal)."""
        return np.array([len(w) for w in self.waypoints], dtype=np.int64)

    @cached_property
    def n_slots(self) -> int:
        """Row slots per agent (computed once: the layout does not change during a run)."""
        return self.pair_base + int(np.max(self.max_neighbors))

    def pair_reach(self, i: np.ndarray, j: np.ndarray) -> np.ndarray:
        """(P,) robust reach D_ij of pairs (i observes j), from i's parameters (:func:`reach.pair_reach`)."""
        return reach.pair_reach_array(self.safety_distance[i], self.measurement_error[i], self.lookahead[i],
                                      self.lookahead[j], self.tracking_margin[i],
                                      np.where(self.use_surprise[i], self.surprise[j], 0.0))
