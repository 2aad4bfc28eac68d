"""The one place where a :class:`~ftcbf_mj.scene.Scene` becomes the controller's and the sensor's arrays.

:func:`fleet_params` reads every agent's robot, controller parameters, goal and safe set (and the
user's barriers, goal sets and nominal velocity) into a :class:`~ftcbf_mj.control.FleetParams`
of per-agent arrays; the sensor (:class:`~ftcbf_mj.sensing.Sensor`) is built from its
``sensing_radius``, ``measurement_error``, ``velocity_error``, ``estimate_model`` and
``velocity_filter``.  Every field gets a value: a feature that is off gets its neutral one
(no workspace: ``has_workspace = False`` and infinite bounds; no nominal velocity: zeros; no
obstacles: an empty set and no obstacle slots; no waypoints: empty arrays).

The derived quantities (braking capability, speed cap, surprise margin) use the formulas of
:mod:`ftcbf_mj.control.reach`.
"""

from __future__ import annotations

from typing import Callable, Sequence

import numpy as np

from .control import sets
from .control.barriers import Barrier, GoalSet
from .control.cooperation import POLICY_CODES
from .control.deadlock_kernel import MOVING
from .control.obstacle_rows import obstacle_inflation
from .control.params import OBSTACLE_SLOTS, WAYPOINT_SWITCH_RADIUS, FleetParams
from .control.rows import clf_length
from .obstacles import ObstacleSet
from .control.reach import surprise_margin as agent_surprise_margin
from .errors import SceneError
from .options import STALL_DETECTORS
from .robots import DIFFDRIVE
from .scene import AgentSpec, BoxSet, EllipseSet, Scene
from .scene.checks import agent_limits
from .sensing import MODEL_CODES


def acceleration_params(scene: Scene) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Per agent: rate-row acceleration limit, speed cap, braking capability, largest point speed.

    The acceleration limit is ``diffdrive_accel_limit`` or ``holonomic_accel_limit`` (0: none);
    the cap is :func:`~ftcbf_mj.control.reach.speed_cap` with the reach to a like neighbour; the
    largest point speed is the robot's (at its input limit), at most the cap.  In a scene with
    obstacles the automatic cap (``speed_limit = 0``) is also at most
    :func:`~ftcbf_mj.control.obstacle_rows.obstacle_speed_cap`: an obstacle first sensed at R_s
    can still be braked for.
    """
    rows = np.array([agent_limits(a, scene.control_dt, obstacles=bool(scene.obstacles)) for a in scene.agents],
                    dtype=float).reshape(-1, 4)
    return rows[:, 0].copy(), rows[:, 1].copy(), rows[:, 2].copy(), rows[:, 3].copy()


def surprise_margin(scene: Scene, accel: np.ndarray, vmax: np.ndarray) -> np.ndarray:
    """(N,) m: :func:`~ftcbf_mj.control.reach.surprise_margin` of every agent (0 for agents that
    avoid), from the rate-row limits ``accel`` and the largest point speeds ``vmax``.  Whether an
    observer adds it to its reach is the observer's ``surprise_margin`` key (FleetParams.use_surprise).
    """
    out = np.zeros(scene.n_agents)
    for k, a in enumerate(scene.agents):
        out[k] = agent_surprise_margin(a.avoids_agents, accel[k], vmax[k], a.robot, scene.control_dt)
    return out


def slack_bounds(scene: Scene) -> tuple[np.ndarray, np.ndarray]:
    """(N,) lower and upper bounds of the barrier slacks delta_2, delta_j from ``slack_bounds``:
    "discrete" [0, slack_max] (slack_max 0 meaning 0.5 / control_dt), "nonnegative" [0, inf),
    "free" (-inf, inf), the paper's."""
    lo = np.array([-np.inf if a.controller.slack_bounds == "free" else 0.0 for a in scene.agents])
    hi = np.array([scene.slack_max(a.controller) if a.controller.slack_bounds == "discrete" else np.inf
                   for a in scene.agents])
    return lo, hi


def fleet_params(scene: Scene, *, barriers: Sequence[Barrier] = (), goal_sets: Sequence[GoalSet] = (),
                 nominal_velocity: np.ndarray | None = None) -> FleetParams:
    """Every agent's controller, robot and sensor parameters as arrays (module doc).

    ``barriers`` and ``goal_sets`` are the user's extra rows (their agent indices must exist);
    ``nominal_velocity`` (N x 2, optional) is the velocity the cost pulls each agent toward.
    Raises :class:`~ftcbf_mj.errors.SceneError` for an agent index out of range or a nominal
    velocity of the wrong shape.
    """
    ags = scene.agents
    n = len(ags)
    c = [a.controller for a in ags]

    def arr(get: Callable[[AgentSpec], object], dtype: type = float) -> np.ndarray:
        return np.array([get(a) for a in ags], dtype=dtype)

    for b in barriers:
        if b.agents is not None and any(not 0 <= i < n for i in b.agents):
            raise SceneError("", f"barrier {b.name!r}", f"agent index out of range 0..{n - 1}")
    gs = {}
    for g in goal_sets:
        if not 0 <= g.agent < n:
            raise SceneError("", f"goal set {g.name!r}", f"agent index {g.agent} out of range 0..{n - 1}")
        gs[g.agent] = g
    if nominal_velocity is None:
        nominal = np.zeros((n, 2))
    else:
        nominal = np.asarray(nominal_velocity, dtype=float)
        if nominal.size != 2 * n:
            raise SceneError("", "nominal_velocity", f"must be {n} x 2 numbers (one per agent), got shape "
                             f"{nominal.shape}")
        nominal = nominal.reshape(n, 2)

    def ellipse(get: Callable[[EllipseSet], object], neutral: object) -> np.ndarray:
        return np.array([get(a.safe_set) if isinstance(a.safe_set, EllipseSet) else neutral for a in ags])

    def box(get: Callable[[BoxSet], object], neutral: object) -> np.ndarray:
        return np.array([get(a.safe_set) if isinstance(a.safe_set, BoxSet) else neutral for a in ags])

    ell_ax = ellipse(lambda s: s.semi_axes, (1.0, 1.0))
    slack_lo, slack_hi = slack_bounds(scene)
    ws = scene.workspace
    accel, cap, brake, vmax = acceleration_params(scene)
    return FleetParams(
        n=n,
        control_dt=scene.control_dt,
        is_diffdrive=arr(lambda a: a.robot.kind == DIFFDRIVE, bool),
        lookahead=arr(lambda a: a.robot.lookahead),
        wheel_radius=arr(lambda a: a.robot.wheel_radius),
        track_width=arr(lambda a: a.robot.track_width),
        max_wheel_speed=arr(lambda a: a.robot.max_wheel_speed),
        input_limit=arr(lambda a: a.controller.input_limit),
        max_speed=vmax,
        accel_limit=accel,
        speed_cap=cap,
        brake_accel=brake,
        goal=arr(lambda a: a.goal),
        goal_radius=arr(lambda a: a.controller.goal_radius),
        gains=sets.fixed_time_gains(arr(lambda a: a.controller.fixed_time), arr(lambda a: a.controller.mu)),
        goal_sets=gs,
        has_ellipse=arr(lambda a: isinstance(a.safe_set, EllipseSet), bool),
        ellipse_center=ellipse(lambda s: s.center, (0.0, 0.0)),
        ellipse_Q=sets.ellipse_matrix(ell_ax, ellipse(lambda s: s.angle, 0.0)),
        ellipse_lambda_max=1.0 / np.min(ell_ax, axis=1) ** 2,
        safe_set_tightening=np.array([x.safe_set_tightening for x in c], dtype=bool),
        has_box=arr(lambda a: isinstance(a.safe_set, BoxSet), bool),
        box_lo=box(lambda s: s.lo, (-np.inf, -np.inf)),
        box_hi=box(lambda s: s.hi, (np.inf, np.inf)),
        has_workspace=ws is not None,
        workspace_lo=np.array(ws.lo if ws is not None else (-np.inf, -np.inf), dtype=float),
        workspace_hi=np.array(ws.hi if ws is not None else (np.inf, np.inf), dtype=float),
        barriers=tuple(barriers),
        safety_distance=np.array([x.safety_distance for x in c]),
        measurement_error=np.array([x.measurement_error for x in c]),
        sensing_radius=np.array([x.sensing_radius for x in c]),
        velocity_error=np.array([x.velocity_error for x in c]),
        estimate_model=np.array([MODEL_CODES[x.estimate_model] for x in c]),
        velocity_filter=np.array([x.velocity_filter for x in c]),
        correlation_time=np.array([x.correlation_time for x in c]),
        dropout_probability=np.array([x.dropout_probability for x in c]),
        dropout_duration=np.array([x.dropout_duration for x in c]),
        set_membership=np.array([x.estimator == "set_membership" for x in c]),
        estimate_displacement=any(x.estimate_displacement for x in c),
        estimate_speed=vmax * (1.0 + np.array([x.estimate_speed_margin for x in c])),
        tracking_margin=np.array([x.tracking_margin for x in c]),
        row_floor=np.array([x.row_reachability == "floor" for x in c], dtype=bool),
        reach_budget=np.array([x.reach_budget for x in c]),
        surprise=surprise_margin(scene, accel, vmax),
        use_surprise=np.array([x.surprise_margin for x in c], dtype=bool),
        policy=np.array([POLICY_CODES[x.neighbor_policy] for x in c]),
        coop_gain=np.array([x.cooperation_gain for x in c]),
        guard_factor=np.array([x.guard_factor for x in c]),
        max_neighbors=np.array([x.max_neighbors for x in c], dtype=np.int64),
        avoids=arr(lambda a: a.avoids_agents, bool),
        cooperative_flag=arr(lambda a: a.cooperative, bool),
        worst_velocity=np.array([x.neighbor_velocity == "worst" for x in c]),
        inside_robust=np.array([x.inside_reach == "robust" for x in c]),
        asymmetric_braking=np.array([x.pair_braking == "asymmetric" for x in c]),
        recovery_gain=np.array([x.recovery_gain for x in c]),
        recovery_weight=np.array([x.recovery_weight for x in c]),
        w_input=np.array([x.weight_input for x in c]),
        w_clf=np.array([x.weight_clf for x in c]),
        w_safe=np.array([x.weight_safe_set for x in c]),
        w_pair=np.array([x.weight_pair for x in c]),
        w_smooth=np.array([x.weight_smoothing for x in c]),
        q=np.array([x.clf_linear_cost for x in c]),
        clf_length=np.array([clf_length(x.clf_normalization, x.weight_clf, x.weight_input) for x in c]),
        slack_min=slack_lo,
        slack_max=slack_hi,
        nominal_velocity=nominal,
        goal_damping=np.array([x.goal_damping for x in c]),
        deadlock_time=np.array([x.deadlock_time for x in c]),
        deadlock_speed=np.array([x.deadlock_speed for x in c]),
        deadlock_bias=np.array([x.deadlock_bias for x in c]),
        obstacles=ObstacleSet.of(scene.obstacles),
        obstacle_inflation=obstacle_inflation(arr(lambda a: a.robot.radius), arr(lambda a: a.robot.lookahead),
                                              np.array([x.tracking_margin for x in c])),
        n_obstacle_slots=min(OBSTACLE_SLOTS, len(scene.obstacles)),
        waypoints=tuple(np.array(a.waypoints, dtype=float).reshape(-1, 2) for a in ags),
        waypoint_switch=WAYPOINT_SWITCH_RADIUS,
        reroutes=np.array([a.route == "auto" for a in ags], dtype=bool),
        stall_progress=np.array([x.stall_detector == STALL_DETECTORS[0] for x in c]),
        stall_window=np.array([x.stall_window for x in c]),
        stall_fraction=np.array([x.stall_fraction for x in c]),
        deadlock_growth=np.array([x.deadlock_growth for x in c]),
        deadlock_bias_max=np.array([x.deadlock_bias_max for x in c]),
        deadlock_episode_max=np.array([x.deadlock_episode_max for x in c]),
        anticipation=np.where(accel > 0, [x.deadlock_anticipation_rate_limited for x in c],
                              [x.deadlock_anticipation for x in c]).astype(float),
        anticipation_min_speed=np.where(accel > 0, [MOVING * x.deadlock_speed for x in c], 0.0).astype(float),
        yield_margin=np.array([x.yield_margin for x in c], dtype=float),
        yield_speed=np.array([x.yield_speed for x in c], dtype=float),
    )
