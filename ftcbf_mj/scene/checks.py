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
liveness ones from :func:`check_liveness`, once the reader has planned the routes:

* a controller preset known to be unsafe (:data:`.presets.PRESET_WARNINGS`), with its figure;

* liveness (:func:`shortest_arrival`): a goal the limits cannot reach before T, with the
  shortest arrival, the limit that binds and what to change (T, sensing_radius or speed_limit);
  the controlled point starts at rest a distance d from its goal disc and drives straight at
  top speed v, reached at acceleration a (with waypoints, along the route the run follows:
  d a bound on its length, e its mean direction factor, :func:`shortest_arrival`):

      t_min = d / v + v / (2 a)   if d >= v^2 / (2 a)      (accelerate, then cruise)
      t_min = sqrt(2 d / a)       otherwise                 (a = inf: t_min = d / v)

  v = min(limit along the goal direction e, speed cap), the cap being the controller's own
  (:func:`agent_limits`; in a scene with obstacles also the obstacle cap): holonomic, the QP's box
  min(u_max, cap / sqrt 2) / max(|e_x|, |e_y|); differential drive, the forward speed
  min(r w_max, cap / max(1, 2 l / b)).  a: ``holonomic_accel_limit`` / max|e_k|, or the rim
  acceleration ``diffdrive_accel_limit`` forward.  A lower bound: no turning, no neighbours, each
  waypoint's corner cut as far as the controller's switch radius allows; and a ``duration`` shorter
  than a t_min that T allows (the run ends before that agent can arrive);
* a sensing radius within one period's closure 2 v dt of d_s + 2 eps (+ m + both lookaheads):
  a neighbour is first sensed already at its robust reach, and two agents can livelock at the
  sensing edge (seen, pushed out, unseen, back in: issue 13);
* an automatic speed cap (:func:`~ftcbf_mj.control.reach.speed_cap`) under half the robot's top
  speed, with the sensing radius that gives half (:func:`sensing_radius_for_cap`);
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
from ..control.params import WAYPOINT_SWITCH_RADIUS
from ..control.reach import CLOSURE_SPEED_CAP, brake_capability, braking_gap, like_pair_reach, speed_cap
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
        _warn(scene, key, PRESET_WARNINGS[name] + more)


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
        more = f" (and {len(blocked) - 1} more agents)" if len(blocked) > 1 else ""
        _warn(scene, f"{_agent_path(scene, a)}.route",
              f"the straight path to the goal crosses obstacle {name}{more}: the goal's pull holds the robot "
              f"against it; set route = \"auto\" (a path round the obstacles) or give waypoints")


def _warn(scene: Scene, key: str, problem: str) -> None:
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


def route_lengths(stops: np.ndarray, slack: np.ndarray) -> tuple[float, float]:
    """Lower bounds (m, each >= 0) on the Euclidean and the max-norm length of any path that starts
    at ``stops[0]`` and passes within ``slack[k - 1]`` of ``stops[k]``, k = 1..K, in that order.

    In either norm the length sum_k |p_k - p_(k-1)| is convex in the points p_k, so it is at least
    its value at the stops plus its gradient there times the shifts, |p_k - stops[k]| <= slack:

        L >= sum_k |d_k| - sum_k slack_k |g_k - g_(k+1)|_2,    g_(K+1) = 0,

    d_k = stops[k] - stops[k - 1] the legs and g_k the norm's gradient on leg k: d_k / |d_k|_2, or
    sign(d_kj) e_j at the leg's largest component j (0 on a leg of length 0).
    """
    d = np.diff(np.asarray(stops, dtype=float).reshape(-1, 2), axis=0)
    rows = np.arange(len(d))
    j = np.argmax(np.abs(d), axis=1)
    n2 = np.linalg.norm(d, axis=1)
    g2 = np.where(n2[:, None] > 0, d / np.where(n2 > 0, n2, 1.0)[:, None], 0.0)
    ginf = np.zeros_like(d)
    ginf[rows, j] = np.sign(d[rows, j])
    out = []
    for n, g in ((n2, g2), (np.abs(d[rows, j]), ginf)):
        turn = np.linalg.norm(g - np.vstack([g[1:], np.zeros((1, 2))]), axis=1)
        out.append(max(float(n.sum() - np.dot(slack, turn)), 0.0))
    return out[0], out[1]


def _route_distance(a: AgentSpec, q: np.ndarray) -> tuple[float, float]:
    """Agent ``a``'s route from its start's controlled point ``q`` through its waypoints (the scene's,
    as the run follows them) to its goal: :func:`route_lengths` with slack WAYPOINT_SWITCH_RADIUS at
    each waypoint (the controller moves on within it) and goal_radius at the goal."""
    stops = route_points(q, a.waypoints, a.goal)
    slack = np.r_[np.full(len(a.waypoints), WAYPOINT_SWITCH_RADIUS), a.controller.goal_radius]
    return route_lengths(stops, slack)


def _follow_routes(ags: tuple[AgentSpec, ...], q: np.ndarray, dist: np.ndarray, emax: np.ndarray) -> None:
    """``dist`` and ``emax`` (the straight line's, in place) along the route of every agent with
    waypoints: d and e = D / d (:func:`shortest_arrival`); the others keep the straight line's numbers."""
    for i in (i for i, a in enumerate(ags) if a.waypoints):
        d2, dinf = _route_distance(ags[i], q[i])
        # the straight line's bounds hold for every path too, and the route's can fall below them:
        # d in the Euclidean norm, |g - q|_inf - R in the max norm (d e can exceed it by up to 0.29 R)
        gap_inf = float(np.max(np.abs(np.asarray(ags[i].goal, dtype=float) - q[i])))
        straight = float(dist[i]), max(gap_inf - ags[i].controller.goal_radius, 0.0)
        if d2 <= straight[0] and dinf <= straight[1]:
            continue  # the straight line's numbers stand
        d2, dinf = max(d2, straight[0]), max(dinf, straight[1])
        dist[i] = d2
        if d2 > 0:
            emax[i] = max(dinf / d2, 1e-12)


def shortest_arrival(scene: Scene) -> dict[str, np.ndarray]:
    """Per agent: the shortest arrival at its limits ``t_min`` (module doc) with ``dist``, ``speed``,
    ``accel``, ``cap``, ``free_speed`` (the top speed without the cap), ``vmax`` (the largest point
    speed, at most the cap) and ``binding``, the limit that binds: "input_limit", "wheel_speed",
    "speed_cap" (automatic) or "speed_limit"; ``cap_per_speed``, the cap (a point speed) that gives one m/s
    along the way to the goal where the cap binds (``speed`` = ``cap`` / ``cap_per_speed`` there).

    Without waypoints the way is the straight line: d = |g - q| - goal_radius and e = max(|e_x|, |e_y|)
    of its direction (module doc).  With waypoints (the scene's own; ``route = "auto"`` ones as the
    reader planned them, which is what the controller follows) the way is the route q -> waypoints -> g,
    each waypoint passed within the switch radius: d and D are the route's Euclidean and max-norm
    lower bounds (:func:`_route_distance`), each at least the straight line's d and d e, and e = D / d.
    On a leg of direction e_k the holonomic box (v_box = min(u_max, cap / sqrt 2), a_box =
    ``holonomic_accel_limit``) allows v_box / max|e_k| and a_box / max|e_k|, each leg its own top
    speed, that is v_box and a_box in the max norm on every leg, so the route is one ramp:

        t_min = D / v_box + v_box / (2 a_box)   (or sqrt(2 D / a_box) when D < v_box^2 / (2 a_box)),

    the straight-line formula with d and e = D / d.  The ramp is taken once, from rest at the start:
    the robot need not stop at a waypoint, so a ramp per leg would overstate t_min; once is a lower
    bound because |u|_inf starts at 0, grows at most at a_box and never exceeds v_box.

    ``speed``, ``accel``, ``free_speed`` and ``cap_per_speed`` = sqrt 2 e are then the route's mean
    (d over the time at top speed), not those of the leg that dominates the time, so that d at
    ``speed`` from rest at ``accel`` takes ``t_min`` and the warning's suggested cap is the one the
    route needs; ``binding`` is the same on every leg (the box and the cap scale alike with the
    direction).  A differential drive's limits have no direction: only d changes.
    """
    ags = scene.agents
    start = np.array([a.start for a in ags], dtype=float)
    la = np.array([a.robot.lookahead for a in ags])
    q = controlled_points(start[:, :2], start[:, 2], la)
    goal = np.array([a.goal for a in ags], dtype=float)
    gap = np.linalg.norm(goal - q, axis=1)
    dist = np.maximum(gap - np.array([a.controller.goal_radius for a in ags]), 0.0)
    e = (goal - q) / np.maximum(gap, 1e-12)[:, None]
    emax = np.maximum(np.max(np.abs(e), axis=1), 1e-12)
    _follow_routes(ags, q, dist, emax)
    dd = np.array([a.robot.kind == DIFFDRIVE for a in ags])
    walls = bool(scene.obstacles)
    memo: dict = {}
    lims = np.array([memo[key] if (key := (a.robot, a.controller)) in memo
                     else memo.setdefault(key, agent_limits(a, scene.control_dt, obstacles=walls)) for a in ags],
                    dtype=float).reshape(len(ags), 4)
    accel, cap = lims[:, 0], lims[:, 1]
    # the obstacle cap binds where it is below the pair cap (the same agent_limits without obstacles)
    by_walls = np.array([walls and agent_limits(a, scene.control_dt)[1] > c for a, c in zip(ags, cap)], dtype=bool)
    u_max = np.array([a.controller.input_limit for a in ags])
    wheel = np.array([a.robot.wheel_radius * a.robot.max_wheel_speed for a in ags])
    spread = np.array([max(1.0, 2.0 * a.robot.lookahead / a.robot.track_width) if a.robot.kind == DIFFDRIVE else 1.0
                       for a in ags])
    free = np.where(dd, wheel, u_max / emax)
    capped = np.where(dd, cap / spread, np.minimum(u_max, cap / np.sqrt(2.0)) / emax)
    speed = np.minimum(free, capped)
    has_a = accel > 0
    a_dir = np.where(has_a, np.where(dd, accel, accel / emax), np.inf)
    a_safe = np.where(has_a, a_dir, 1.0)
    ramp = np.where(has_a, speed ** 2 / (2.0 * a_safe), 0.0)
    t_min = np.where(dist >= ramp, dist / speed + np.where(has_a, speed / (2.0 * a_safe), 0.0),
                     np.sqrt(2.0 * dist / a_safe))
    auto = np.array([a.controller.speed_limit == 0 for a in ags])
    binding = np.where(capped < free, np.where(auto, np.where(by_walls, "obstacle_speed_cap", "speed_cap"), "speed_limit"),
                       np.where(dd, "wheel_speed", "input_limit"))
    return {"t_min": t_min, "dist": dist, "speed": speed, "accel": a_dir, "cap": cap, "free_speed": free,
            "binding": binding, "vmax": lims[:, 3], "cap_per_speed": np.where(dd, spread, np.sqrt(2.0) * emax)}


def sensing_radius_for_cap(a: AgentSpec, v: float, dt: float, obstacles: bool = False) -> float:
    """The sensing radius at which agent ``a``'s automatic speed cap is ``v`` (inverts
    :func:`~ftcbf_mj.control.reach.speed_cap`: 2 v = s_brake(R_s - eps - D - 2 v_max dt, 2 a_b));
    with ``obstacles`` also at least the one at which the obstacle cap is ``v`` (inverts
    :func:`~ftcbf_mj.control.obstacle_rows.obstacle_speed_cap`: v = s_brake(R_s - R, a_b)).
    ``v`` is a controlled-point speed; inf for an agent without an acceleration limit."""
    c, rb = a.controller, a.robot
    lim = c.diffdrive_accel_limit if rb.kind == DIFFDRIVE else c.holonomic_accel_limit
    ab = brake_capability(rb, lim)
    if not np.isfinite(ab):
        return math.inf
    reach = like_pair_reach(c.safety_distance, c.measurement_error, rb.lookahead, c.tracking_margin)
    pairs = braking_gap(2.0 * v, 2.0 * ab, dt) + c.measurement_error + reach \
        + 2.0 * min(max_point_speed(rb, c.input_limit), CLOSURE_SPEED_CAP) * dt
    walls = braking_gap(v, ab, dt) + obstacle_clearance_of(a) if obstacles else -math.inf
    return float(max(pairs, walls))


def _cap_for_time(d: float, T: float, a: float) -> float:
    """The top speed v with which d is covered in T from rest at acceleration a (inf: d / T)."""
    if not np.isfinite(a):
        return d / T
    disc = a * a * T * T - 2.0 * a * d
    return a * T - math.sqrt(disc) if disc >= 0 else math.inf


def check_liveness(scene: Scene) -> None:
    """The liveness warnings (module doc) of a scene whose ``route = "auto"`` waypoints are planned:
    the reader calls it after planning them, so the shortest arrival follows the route the run follows."""
    _warn_unreachable_goals(scene)


def _warn_unreachable_goals(scene: Scene) -> None:
    """Liveness warnings, one line each (module doc): a goal unreachable before T at the limits,
    the sensing-edge livelock, an automatic speed cap under half the top speed."""
    ags = scene.agents
    sa = shortest_arrival(scene)
    t_min, dist, speed, binding = sa["t_min"], sa["dist"], sa["speed"], sa["binding"]
    T = np.array([a.controller.fixed_time for a in ags])
    late = np.flatnonzero(t_min > T + 1e-9)
    if late.size:
        i = int(late[np.argmax(t_min[late] - T[late])])
        a = ags[i]
        more = f" (and {late.size - 1} more agents)" if late.size > 1 else ""
        after = f", longer than the run's duration {scene.duration:g} s" if t_min[i] > scene.duration else ""
        acc = f" from rest at {sa['accel'][i]:.3g} m/s^2" if np.isfinite(sa["accel"][i]) else ""
        fix = f"raise fixed_time to >= {math.ceil(t_min[i] * 10) / 10:g} s"
        way = " along its route" if a.waypoints else ""
        if binding[i] in ("speed_cap", "obstacle_speed_cap"):
            which = "obstacle speed cap (an obstacle first sensed at R_s)" if binding[i] == "obstacle_speed_cap" \
                else "speed cap"
            why = (f"; the automatic {which} binds ({sa['cap'][i]:.3g} m/s at sensing_radius = "
                   f"{a.controller.sensing_radius:g} m, top speed {sa['free_speed'][i]:.3g} m/s)")
            need = _cap_for_time(float(dist[i]), float(T[i]), float(sa["accel"][i]))  # along the way
            if np.isfinite(need) and need <= sa["free_speed"][i]:
                cap_need = need * float(sa["cap_per_speed"][i])  # the point-speed cap that gives it
                r_s = sensing_radius_for_cap(a, cap_need, scene.control_dt, bool(scene.obstacles))
                fix += (f", or sensing_radius to >= {r_s:.2f} m "
                        f"(cap {cap_need:.2f} m/s), or set speed_limit")
        elif binding[i] == "speed_limit":
            why = f"; speed_limit = {a.controller.speed_limit:g} m/s binds"
        else:
            why = f"; the {str(binding[i]).replace('_', ' ')} binds"
        _warn(scene, f"{_agent_path(scene, a)}.goal",
              f"unreachable before T = {T[i]:g} s at the limits{more}: {dist[i]:.3g} m{way} at most {speed[i]:.3g} m/s"
              f"{acc} takes at least {t_min[i]:.3g} s{after}{why}: {fix}")
    # T reachable, but the run ends first: nobody can tell whether they arrive by T
    cut = np.flatnonzero((t_min > scene.duration + 1e-9) & (t_min <= T + 1e-9))
    if cut.size:
        i = int(cut[np.argmax(t_min[cut])])
        more = f" (and {cut.size - 1} more agents)" if cut.size > 1 else ""
        _warn(scene, "duration", f"{scene.duration:g} s ends the run before {ags[i].name} can arrive{more}: it needs "
              f"at least {t_min[i]:.3g} s at its limits (T = {T[i]:g} s): raise duration to >= "
              f"{math.ceil(t_min[i] * 10) / 10:g} s")
    _warn_sensing_edge(scene, sa)


def _warn_sensing_edge(scene: Scene, sa: dict[str, np.ndarray]) -> None:
    """R_s within one period's closure of d_s + 2 eps (+ m + lookaheads); an automatic speed cap
    under half the robot's top speed (module doc)."""
    ags = scene.agents
    dt = scene.control_dt
    if len(ags) > 1 and any(a.avoids_agents for a in ags):
        v = np.where(np.isfinite(sa["vmax"]), sa["vmax"], 0.0)
        c = [a.controller for a in ags]
        la = np.array([a.robot.lookahead for a in ags])
        edge = np.array([x.safety_distance + 2 * x.measurement_error + x.tracking_margin for x in c]) + 2 * la
        closure = 2.0 * v * dt
        R = np.array([x.sensing_radius for x in c])
        bad = np.flatnonzero((R <= edge + closure + 1e-12) & np.array([a.avoids_agents for a in ags]))
        if bad.size:
            i = int(bad[0])
            same = len({x.sensing_radius for x in c}) == 1
            more = f" (and {bad.size - 1} more agents)" if bad.size > 1 else ""
            _warn(scene, "controller.sensing_radius" if same else f"{_agent_path(scene, ags[i])}.sensing_radius",
                  f"{R[i]:g} m is within one control period's closure (2 v dt = {closure[i]:.3g} m at "
                  f"{v[i]:.3g} m/s) of safety_distance + 2 measurement_error{' + lookaheads' if la[i] > 0 else ''} "
                  f"= {edge[i]:.3g} m{more}: a neighbour is first sensed already at its robust reach and two agents "
                  f"can livelock at the sensing edge; use sensing_radius > {edge[i] + closure[i]:.3g} m")
    auto = np.array([a.controller.speed_limit == 0 for a in ags])
    slow = np.flatnonzero(auto & np.isfinite(sa["cap"]) & (sa["cap"] < 0.5 * sa["free_speed"]))
    if slow.size:
        i = int(slow[0])
        a = ags[i]
        more = f" (and {slow.size - 1} more agents)" if slow.size > 1 else ""
        half = 0.5 * float(sa["free_speed"][i])
        same = len({x.controller.sensing_radius for x in ags}) == 1
        _warn(scene, "controller.sensing_radius" if same else f"{_agent_path(scene, a)}.sensing_radius",
              f"the automatic speed cap is {sa['cap'][i]:.3g} m/s at sensing_radius = {a.controller.sensing_radius:g} m, "
              f"under half the robot's top speed {sa['free_speed'][i]:.3g} m/s{more}: sensing_radius >= "
              f"{sensing_radius_for_cap(a, half, scene.control_dt, bool(scene.obstacles)):.2f} m gives {half:.3g} m/s "
              f"(or set speed_limit)")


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
            _warn(scene, f"{_agent_path(scene, b)}.goal",
                  f"{a.name} and {b.name} cannot both reach their goals {far[k]:.3f} m apart at most, under "
                  f"safety_distance = {max(ds[i[k]], ds[j[k]]):g} m{more}: move the goals apart")
    radii = np.array([a.robot.radius for a in ags])
    body = 2 * radii.max()
    if np.any(av) and ds.min() < body:
        a = ags[int(np.argmin(ds))]
        _warn(scene, "controller.safety_distance" if len({x for x in ds}) == 1 else f"{_agent_path(scene, a)}.safety_distance",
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
                             f"within the margin, and its automatic speed cap would be 0; use sensing_radius > {R:.3g} m")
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
