"""Checks a scene must pass before it runs (errors), and checks it probably should pass (warnings).

Errors (:class:`~ftcbf_mj.errors.SceneError`, one line ``src: key: problem``):

* :func:`check_controller`: each controller parameter in its range: T > 0, 1 < mu <= 1000,
  d_s > 0, eps >= 0, R_s > d_s + eps, weights and gains > 0, rates and margins >= 0.
* :func:`check_physical_sense`, Theorem 2's preconditions and plain geometry:

  - every start, goal and waypoint inside the agent's safe set and the workspace (h_S < 0);
  - agents x control steps at most ``MAX_AGENT_STEPS``; T at least one control period;
  - no two bodies overlapping at start: ||p_i - p_j|| >= r_i + r_j;
  - for a pair where at least one agent avoids the other, starts more than
    need = max(d_s,i + 2 eps_i, d_s,j + 2 eps_j) apart, and the controlled points
    q = p + l [cos psi, sin psi] more than need + l_i + l_j + max(tracking margins) apart.

* :func:`check_obstacles` (scenes with ``[[obstacles]]`` or waypoints), with R = body radius
  + lookahead + tracking margin, the obstacle rows' inflation (control/obstacle_rows.py):

  - no obstacle overlapping a start's body (clearance sd(p) - r < 0);
  - every start's controlled point in the obstacle rows' safe set, sd(q) >= R (the rows, like
    Theorem 2's safe set, must hold at the start);
  - every goal and waypoint with sd > R (the controlled point can rest there, its body clear);
  - a sensing radius above R (an obstacle must enter the QP before the point is within R;
    the obstacle speed cap brake(R_s - R) would be 0);

Warnings (:class:`SceneWarning`, same one-line form), also from ``validate`` and the API; the
liveness ones from :func:`.arrival.check_liveness`, once the reader has planned the routes:

* a controller preset known to be unsafe (:data:`.presets.PRESET_WARNINGS`), with its figure;

* liveness (:mod:`.arrival`, :func:`~.arrival.check_liveness`): a goal the limits cannot reach
  before T, the sensing-edge livelock, a slow automatic speed cap, a crowded circle swap;
* two goals closer than d_s once both agents sit anywhere in their goal discs; d_s below the
  bodies' size 2 max r;
* a ``route = "straight"`` agent whose straight legs (controlled point at start, waypoints, goal)
  cross an obstacle (:func:`_warn_blocked_paths`): the goal's pull then holds it against the
  obstacle's face, a local minimum no jam resolution leaves; ``route = "auto"`` plans round it.
"""

from __future__ import annotations

import math
import warnings

import numpy as np
from scipy.spatial import cKDTree

from ..control.obstacle_rows import obstacle_speed_cap
from ..control.reach import brake_capability, like_pair_reach, speed_cap
from ..errors import SceneError
from ..obstacles import ObstacleSet, label, nearest_clearance, obstacle_inflation
from ..routing import route_points, segment_clearance
from ..robots import DIFFDRIVE, controlled_points, max_point_speed
from .model import MAX_AGENT_STEPS, AgentSpec, ControllerParams, Scene, safe_set_value
from .presets import PRESET_WARNINGS


class SceneWarning(UserWarning):
    """A scene that runs but probably not as meant; one line ``src: key: problem`` like SceneError."""


def check_controller(c: ControllerParams, src: str, path: str) -> None:
    """Raise :class:`SceneError` on the first controller parameter out of its range (``path``: the table)."""
    def bad(name: str, problem: str) -> SceneError:
        return SceneError(src, f"{path}.{name}" if path else name, problem)

    if c.fixed_time <= 0:
        raise bad("fixed_time", f"must be > 0 s, got {c.fixed_time:g}")
    if c.mu <= 1:
        raise bad("mu", f"must be > 1 (the fixed-time exponents need it), got {c.mu:g}")
    if c.mu > 1000:
        raise bad("mu", f"must be <= 1000 (the gains mu pi / 2T overflow beyond), got {c.mu:g}")
    if c.safety_distance <= 0:
        raise bad("safety_distance", f"must be > 0 m, got {c.safety_distance:g}")
    if c.measurement_error < 0:
        raise bad("measurement_error", f"must be >= 0 m, got {c.measurement_error:g}")
    if c.sensing_radius <= c.safety_distance + c.measurement_error:
        raise bad(
            "sensing_radius",
            f"must exceed safety_distance + measurement_error = {c.safety_distance + c.measurement_error:g} m, "
            f"got {c.sensing_radius:g}",
        )
    for name in ("velocity_error", "velocity_filter", "tracking_margin", "slack_max", "deadlock_bias", "weight_smoothing",
                 "diffdrive_accel_limit", "holonomic_accel_limit", "speed_limit", "goal_damping", "recovery_gain",
                 "estimate_speed_margin", "deadlock_growth", "deadlock_anticipation", "deadlock_episode_max",
                 "deadlock_anticipation_rate_limited", "yield_margin"):
        if getattr(c, name) != "auto" and getattr(c, name) < 0:  # holonomic_accel_limit may be "auto"
            raise bad(name, f"must be >= 0, got {getattr(c, name):g}")
    for name in ("input_limit", "goal_radius", "cooperation_gain", "guard_factor", "weight_input", "weight_clf",
                 "weight_safe_set", "weight_pair", "clf_linear_cost", "deadlock_time", "deadlock_speed",
                 "recovery_weight", "stall_window", "stall_fraction", "correlation_time", "dropout_duration",
                 "yield_speed"):
        if getattr(c, name) <= 0:
            raise bad(name, f"must be > 0, got {getattr(c, name):g}")
    if not 0.0 <= c.reach_budget <= 1.0:
        raise bad("reach_budget", f"must be in [0, 1] (a fraction of measurement_error), got {c.reach_budget:g}")
    if not 0.0 <= c.dropout_probability <= 1.0:
        raise bad("dropout_probability", f"must be in [0, 1] (per control period), got {c.dropout_probability:g}")
    if c.max_neighbors < 1:
        raise bad("max_neighbors", f"must be >= 1, got {c.max_neighbors}")


def start_check_radius(agents: tuple[AgentSpec, ...]) -> float:
    """The distance between two starts within which :func:`check_physical_sense` examines the pair.

    max(max_k(d_s,k + 2 eps_k), 2 max_k r_k) + 2 max_k l_k + max_k(tracking margin): the start
    spacing, the bodies, and the lookahead points' inflation.  It is a neighbour-search radius
    for the start checks, not the controller's robust reach.
    """
    radius = max(a.controller.safety_distance + 2 * a.controller.measurement_error for a in agents)
    radius = max(radius, 2 * max(a.robot.radius for a in agents))
    radius += 2 * max(a.robot.lookahead for a in agents) + max(a.controller.tracking_margin for a in agents)
    return radius


def check_physical_sense(scene: Scene) -> None:
    """Theorem 2's preconditions and plain geometry, before anything runs; then the warnings, all
    but the liveness ones (:func:`check_liveness`, which needs the planned routes)."""
    src = scene.source
    starts = np.array([a.start[:2] for a in scene.agents])
    for a in scene.agents:
        points = [("start", a.start[:2]), ("goal", a.goal)] + [(f"waypoints[{j}]", w) for j, w in enumerate(a.waypoints)]
        for label, p in points:
            for set_name, s in (("safe_set", a.safe_set), ("workspace", scene.workspace)):
                if s is not None and safe_set_value(s, np.array(p)) >= 0:
                    raise SceneError(src, f"{_agent_path(scene, a)}.{label}",
                                     f"{list(p)} is outside the agent's {set_name}: move it inside or enlarge the set")
    n = len(scene.agents)
    steps = int(round(scene.duration / scene.control_dt))
    if n * steps > MAX_AGENT_STEPS:
        raise SceneError(src, "duration", f"{n} agents x {steps} control steps = {n * steps:.3g} agent-steps is over the "
                                          f"{MAX_AGENT_STEPS:.3g} a run keeps in memory: shorten duration, raise "
                                          f"control_dt or use fewer agents")
    short = [a for a in scene.agents if a.controller.fixed_time < scene.control_dt]
    if short:
        a = short[0]
        same = len({b.controller.fixed_time for b in scene.agents}) == 1
        raise SceneError(src, "controller.fixed_time" if same else f"{_agent_path(scene, a)}.fixed_time",
                         f"must be at least one control period ({scene.control_dt:g} s), got {a.controller.fixed_time:g}")
    _warn_presets(scene)
    _warn_blocked_paths(scene)
    if n < 2:
        return
    tree = cKDTree(starts)
    pairs = tree.query_pairs(start_check_radius(scene.agents), output_type="ndarray")
    for i, j in pairs:
        ai, aj = scene.agents[i], scene.agents[j]
        d = float(np.linalg.norm(starts[i] - starts[j]))
        if d < ai.robot.radius + aj.robot.radius:
            raise SceneError(src, f"{_agent_path(scene, aj)}.start",
                             f"robots {ai.name} and {aj.name} overlap at start ({d:.3f} m apart, bodies need "
                             f"{ai.robot.radius + aj.robot.radius:.3f} m): move them apart")
        if not (ai.avoids_agents or aj.avoids_agents):
            continue
        need = max(ai.controller.safety_distance + 2 * ai.controller.measurement_error,
                   aj.controller.safety_distance + 2 * aj.controller.measurement_error)
        if d <= need:
            raise SceneError(src, f"{_agent_path(scene, aj)}.start",
                             f"{ai.name} and {aj.name} start {d:.3f} m apart, Theorem 2 needs more than "
                             f"safety_distance + 2 measurement_error = {need:.3f} m: space the starts out")
        # The controller's rows act on the controlled points q = p + l [cos, sin], with the
        # reach inflated by both lookaheads (and the tracking margin): Theorem 2's
        # precondition holds in those coordinates, so check it there too.
        li, lj = ai.robot.lookahead, aj.robot.lookahead
        if li > 0 or lj > 0 or ai.controller.tracking_margin > 0 or aj.controller.tracking_margin > 0:
            qi = starts[i] + li * np.array([math.cos(ai.start[2]), math.sin(ai.start[2])])
            qj = starts[j] + lj * np.array([math.cos(aj.start[2]), math.sin(aj.start[2])])
            dq = float(np.linalg.norm(qi - qj))
            need_q = need + li + lj + max(ai.controller.tracking_margin, aj.controller.tracking_margin)
            if dq <= need_q:
                raise SceneError(src, f"{_agent_path(scene, aj)}.start",
                                 f"{ai.name} and {aj.name}: controlled points start {dq:.3f} m apart, Theorem 2 needs "
                                 f"more than safety_distance + 2 measurement_error + both lookaheads + tracking_margin "
                                 f"= {need_q:.3f} m: space the starts out or turn the robots")
    _warn_goal_pairs_and_bodies(scene)


def _warn_presets(scene: Scene) -> None:
    """A preset with a known problem (:data:`.presets.PRESET_WARNINGS`): one line per preset used."""
    used = {a.controller.preset for a in scene.agents}
    for name in sorted(used & set(PRESET_WARNINGS)):
        users = [a for a in scene.agents if a.controller.preset == name]
        key = "controller.preset" if len(users) == len(scene.agents) else f"{_agent_path(scene, users[0])}.preset"
        more = f" ({len(users)} of {len(scene.agents)} agents)" if len(users) < len(scene.agents) else ""
        warn_scene(scene, key, PRESET_WARNINGS[name] + more)


def _warn_blocked_paths(scene: Scene) -> None:
    """One line for the ``route = "straight"`` agents whose straight legs cross an obstacle (module doc)."""
    if not scene.obstacles:
        return
    blocked: list[tuple[AgentSpec, str]] = []
    start = np.array([a.start for a in scene.agents], dtype=float)
    q0 = controlled_points(start[:, :2], start[:, 2], [a.robot.lookahead for a in scene.agents])
    for a, q in zip(scene.agents, q0):
        if a.route != "straight":
            continue
        stops = route_points(q, a.waypoints, a.goal)
        hit = np.flatnonzero(segment_clearance(stops[:-1], stops[1:], scene.obstacles) <= 0.0)
        if hit.size:
            leg = int(hit[0])
            crossed = next(k for k, o in enumerate(scene.obstacles)
                           if segment_clearance(stops[leg][None], stops[leg + 1][None], [o])[0] <= 0.0)
            blocked.append((a, label(scene.obstacles, crossed)))
    if blocked:
        a, name = blocked[0]
        more = more_agents(len(blocked))
        warn_scene(scene, f"{_agent_path(scene, a)}.route",
              f"the straight path to the goal crosses obstacle {name}{more}: the goal's pull holds the robot "
              f"against it; set route = \"auto\" (a path round the obstacles) or give waypoints")


def above(x: float) -> float:
    """The smallest multiple of 0.01 strictly above ``x``: a bound a warning advises exceeding, printed
    with two decimals (1.5004 -> 1.51, not a "> 1.5" that the value 1.5 seems to meet already)."""
    return (math.floor(x * 100.0 + 1e-9) + 1) / 100.0


def more_agents(count: int) -> str:
    """The suffix of a warning about ``count`` agents named by one: " (and 2 more agents)", "" for one."""
    k = count - 1
    return "" if k < 1 else f" (and {k} more agent{'s' if k > 1 else ''})"


def warn_scene(scene: Scene, key: str, problem: str) -> None:
    """Warn (:class:`SceneWarning`) about ``key`` of ``scene`` in the one-line form ``src: key: problem``."""
    # stacklevel 3: the warning points at check_physical_sense's call of the _warn_* function
    warnings.warn(f"{scene.source}: {key}: {problem}", SceneWarning, stacklevel=3)


def agent_limits(a: AgentSpec, dt: float, obstacles: bool = False) -> tuple[float, float, float, float]:
    """One agent's rate-row acceleration limit (0: none), speed cap (inf: none), braking capability
    and largest point speed (at most the cap), by the formulas of :mod:`ftcbf_mj.control.reach`;
    the one place they are applied (:func:`ftcbf_mj.inputs.acceleration_params` calls it too).
    With ``obstacles`` the automatic cap (``speed_limit = 0``) is also at most
    :func:`~ftcbf_mj.control.obstacle_rows.obstacle_speed_cap`."""
    c, rb = a.controller, a.robot
    lim = c.diffdrive_accel_limit if rb.kind == DIFFDRIVE else c.holonomic_accel_limit
    ab = brake_capability(rb, lim)
    v_model = max_point_speed(rb, c.input_limit)
    reach = like_pair_reach(c.safety_distance, c.measurement_error, rb.lookahead, c.tracking_margin)
    v_cap = speed_cap(c.speed_limit, ab, v_model, c.sensing_radius, c.measurement_error, reach, dt)
    if obstacles and c.speed_limit <= 0:
        R = obstacle_inflation(rb.radius, rb.lookahead, c.tracking_margin)
        v_cap = min(v_cap, float(obstacle_speed_cap(c.sensing_radius, R, ab, dt)))
    return lim, v_cap, ab, min(v_model, v_cap)


def _warn_goal_pairs_and_bodies(scene: Scene) -> None:
    """Goals too close for both agents to arrive safely; d_s below the bodies' size."""
    ags = scene.agents
    goals = np.array([a.goal for a in ags], dtype=float)
    ds = np.array([a.controller.safety_distance for a in ags])
    gr = np.array([a.controller.goal_radius for a in ags])
    av = np.array([a.avoids_agents for a in ags])
    pairs = cKDTree(goals).query_pairs(float(ds.max() + 2 * gr.max()), output_type="ndarray")
    if pairs.size:
        i, j = pairs[:, 0], pairs[:, 1]
        far = np.linalg.norm(goals[i] - goals[j], axis=1) + gr[i] + gr[j]
        bad = np.flatnonzero((far < np.maximum(ds[i], ds[j])) & (av[i] | av[j]))
        if bad.size:
            k = int(bad[0])
            a, b = ags[int(i[k])], ags[int(j[k])]
            more = f" (and {bad.size - 1} more pairs)" if bad.size > 1 else ""
            warn_scene(scene, f"{_agent_path(scene, b)}.goal",
                  f"{a.name} and {b.name} cannot both reach their goals {far[k]:.3f} m apart at most, under "
                  f"safety_distance = {max(ds[i[k]], ds[j[k]]):g} m{more}: move the goals apart")
    radii = np.array([a.robot.radius for a in ags])
    body = 2 * radii.max()
    if np.any(av) and ds.min() < body:
        a = ags[int(np.argmin(ds))]
        warn_scene(scene, "controller.safety_distance" if len({x for x in ds}) == 1 else f"{_agent_path(scene, a)}.safety_distance",
              f"{ds.min():g} m is under the bodies' size ({body:g} m, two robot radii): robots can touch while every "
              f"barrier holds")


def obstacle_clearance_of(a: AgentSpec) -> float:
    """R = body radius + lookahead + tracking margin (m): what agent ``a``'s controlled point keeps from obstacles."""
    return float(obstacle_inflation(a.robot.radius, a.robot.lookahead, a.controller.tracking_margin))


def check_obstacles(scene: Scene) -> None:
    """Starts, goals and waypoints against the obstacles (module doc); SceneError on the first problem."""
    src = scene.source
    S = ObstacleSet.of(scene.obstacles)
    if len(S) == 0:
        return
    obs = scene.obstacles
    same_rs = len({a.controller.sensing_radius for a in scene.agents}) == 1
    for a in scene.agents:
        path = agent_path(scene, a)
        R = obstacle_clearance_of(a)
        rs = a.controller.sensing_radius
        if rs <= R:
            raise SceneError(src, "controller.sensing_radius" if same_rs else f"{path}.sensing_radius",
                             f"{rs:g} m does not exceed the obstacle inflation of {path}, body radius + lookahead + "
                             f"tracking_margin = {R:.3g} m: an obstacle would enter its QP only with the body already "
                             f"within the margin, and its automatic speed cap would be 0; use sensing_radius >= {above(R):.2f} m")
        p = np.array(a.start[:2])
        q = p + a.robot.lookahead * np.array([math.cos(a.start[2]), math.sin(a.start[2])])
        body, k = nearest_clearance(p[None], a.robot.radius, S)
        if body[0] < 0:
            raise SceneError(src, f"{path}.start", f"obstacle {label(obs, int(k[0]))} overlaps the robot's body at "
                                                   f"{_xy(p)} (clearance {body[0]:.3f} m): move the start or the obstacle")
        cq, k = nearest_clearance(q[None], R, S)
        if cq[0] < 0:
            raise SceneError(src, f"{path}.start", f"{_xy(p)} is inside obstacle {label(obs, int(k[0]))} inflated by "
                                                   f"body radius + lookahead + tracking_margin = {R:.3g} m (the obstacle "
                                                   f"rows must hold at the start): move the start {-cq[0]:.3f} m further out")
        points = [("goal", np.array(a.goal))] + [(f"waypoints[{j}]", np.array(w)) for j, w in enumerate(a.waypoints)]
        for key, x in points:
            c, k = nearest_clearance(x[None], R, S)
            if c[0] <= 0:
                raise SceneError(src, f"{path}.{key}", f"{_xy(x)} is inside obstacle {label(obs, int(k[0]))} inflated "
                                                       f"by body radius + lookahead + tracking_margin = {R:.3g} m: move "
                                                       f"it at least {-c[0]:.3f} m further out")


def _xy(p: np.ndarray) -> str:
    return f"({float(p[0]):g}, {float(p[1]):g})"


def agent_path(scene: Scene, a: AgentSpec) -> str:
    """The key that names agent ``a`` in messages (see :func:`_agent_path`)."""
    return _agent_path(scene, a)


def _agent_path(scene: Scene, a: AgentSpec) -> str:
    """The key that names agent ``a`` in messages: ``agents[i]`` for an [[agents]] table, else its name."""
    if isinstance(scene.data.get("agents"), list) and a.index < len(scene.data["agents"]):
        return f"agents[{a.index}]"
    return a.name
