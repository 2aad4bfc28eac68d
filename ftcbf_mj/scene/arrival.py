"""Liveness warnings: a scene whose agents cannot all arrive by T, said before it runs.

:func:`check_liveness` is called by the reader once the routes are planned (``validate``, ``run``
and the API all see its warnings, one :class:`~.checks.SceneWarning` line each):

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
  waypoint's corner cut as far as the controller's switch radius allows.  The controller itself
  needs more: its fixed-time approach slows the robot in the last metres, so a robot alone arrives
  by t_lone = ``LONE_FACTOR`` t_min + ``LONE_EXTRA_S`` (:func:`lone_time`; measured from rest
  straight toward the goal, docs/liveness.md, section 23), and the advice is T >= t_lone rounded up
  to 0.1 s (:func:`advised_lone_time`).  A T in [t_min, t_lone) gets its own warning (no room for
  the approach); a ``duration`` shorter than the t_lone of an agent whose t_min T allows: the run
  ends before that agent can arrive;
* a sensing radius within one period's closure 2 v dt of d_s + 2 eps (+ m + both lookaheads):
  a neighbour is first sensed already at its robust reach, and two agents can livelock at the
  sensing edge (seen, pushed out, unseen, back in: issue 13);
* an automatic speed cap (:func:`~ftcbf_mj.control.reach.speed_cap`) under half the robot's top
  speed, with the sensing radius that gives half (:func:`sensing_radius_for_cap`);
* a crowded circle swap (:func:`circle_swaps`, :func:`crowd_plans`): at least ``MIN_CROWD``
  agents whose goals are their starts' antipodes across one centre c (every straight path passes
  within D / 2 of c, D = d_s + 2 eps) on one circle of radius R, and a T below both crowd times.
  Straight lines through c take about t_min + (N - 1) D / v_line (at most one controlled point
  within D / 2 of c at a time, each for D / v_line; t_min and v_line the group's largest
  shortest arrival and smallest straight-line speed).  The ring plan takes

      t_ring = pi R / v + v / (2 a) (+ RING_TURN_S for differential drives),

  every robot half way round its own circle at the group's slowest speed in any direction v
  (a holonomic box min(u_max, cap / sqrt 2), a drive min(r w_max, cap / max(1, 2 l / b))), from rest
  at the group's smallest acceleration limit a.  The ring keeps the starts' spacing 2 pi R / N, so
  it is a collision-free plan, and the best arrival lies between t_min and t_ring.  A T below
  both is not proven infeasible, but such crowds are often late; the warning advises
  T >= max(``CROWD_MARGIN`` t_ring, t_ring + ``CROWD_EXTRA_S``) (:func:`advised_fixed_time`), or a
  larger sensing radius where the automatic speed cap sets v (docs/liveness.md, section 21).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

from ..control.params import WAYPOINT_SWITCH_RADIUS
from ..control.reach import CLOSURE_SPEED_CAP, brake_capability, braking_gap, like_pair_reach
from ..robots import DIFFDRIVE, controlled_points, max_point_speed
from ..routing import route_points
from .checks import above, agent_limits, agent_path, more_agents, obstacle_clearance_of, warn_scene
from .model import AgentSpec, Scene

LONE_FACTOR = 1.05  # t_lone / t_min of a robot alone (with LONE_EXTRA_S): the approach to its goal
LONE_EXTRA_S = 0.3  # s
MIN_CROWD = 6  # agents: a smaller swap across one centre is a crossing, not a crowd
RING_TURN_S = 0.2  # s: a drive's controlled point turning from the centre onto the ring (lookahead 0.1 m)
RING_RADIUS_SPREAD = (0.8, 1.25)  # starts within these fractions of the group's median radius: one circle
CROWD_MARGIN = 2.0  # the T a crowded circle swap is advised: this many times its ring plan,
CROWD_EXTRA_S = 4.0  # and at least the ring plan plus this (docs/liveness.md, section 21)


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

    ``accel_limit`` is the rate rows' acceleration limit itself (0: none), and ``any_speed`` and
    ``any_free_speed`` the top point speed in every direction with and without the cap (e = 1: a
    holonomic box min(u_max, cap / sqrt 2) and u_max; a drive its forward speed), for the crowd
    check (:func:`crowd_plans`).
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

    def top_speeds(e: np.ndarray | float) -> tuple[np.ndarray, np.ndarray]:
        """Top point speeds along a direction of max-norm factor e, without and with the speed cap."""
        return np.where(dd, wheel, u_max / e), np.where(dd, cap / spread, np.minimum(u_max, cap / np.sqrt(2.0)) / e)

    free, capped = top_speeds(emax)
    speed = np.minimum(free, capped)
    free_any, capped_any = top_speeds(1.0)  # every direction: the holonomic box's axes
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
            "binding": binding, "vmax": lims[:, 3], "cap_per_speed": np.where(dd, spread, np.sqrt(2.0) * emax),
            "accel_limit": accel, "any_speed": np.minimum(free_any, capped_any), "any_free_speed": free_any}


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


def lone_time(t_min: np.ndarray) -> np.ndarray:
    """t_lone = LONE_FACTOR t_min + LONE_EXTRA_S (s): by when a robot alone arrives (module doc)."""
    return LONE_FACTOR * np.asarray(t_min, dtype=float) + LONE_EXTRA_S


def advised_lone_time(sa: dict[str, np.ndarray]) -> np.ndarray:
    """(N,) the T each agent is advised, t_lone of :func:`shortest_arrival`'s t_min rounded up to 0.1 s."""
    return np.ceil(np.round(lone_time(sa["t_min"]) * 10.0, 9)) / 10.0


def check_liveness(scene: Scene) -> None:
    """The liveness warnings (module doc) of a scene whose ``route = "auto"`` waypoints are planned:
    the reader calls it after planning them, so the shortest arrival follows the route the run follows."""
    _warn_unreachable_goals(scene)


def _warn_unreachable_goals(scene: Scene) -> None:
    """Liveness warnings, one line each (module doc): a goal unreachable before T at the limits, a T
    that leaves no room for the approach, a run that ends first, the crowd and sensing-edge checks."""
    ags = scene.agents
    sa = shortest_arrival(scene)
    t_min, dist, speed, binding = sa["t_min"], sa["dist"], sa["speed"], sa["binding"]
    t_lone = lone_time(t_min)
    advised = advised_lone_time(sa)
    T = np.array([a.controller.fixed_time for a in ags])
    approach = f"the approach to the goal adds about {100 * (LONE_FACTOR - 1):g} % and {LONE_EXTRA_S:g} s"
    late = np.flatnonzero(t_min > T + 1e-9)
    if late.size:
        i = int(late[np.argmax(t_min[late] - T[late])])
        a = ags[i]
        after = f", longer than the run's duration {scene.duration:g} s" if t_min[i] > scene.duration else ""
        acc = f" from rest at {sa['accel'][i]:.3g} m/s^2" if np.isfinite(sa["accel"][i]) else ""
        fix = f"raise fixed_time to >= {advised[i]:g} s ({approach})"
        if advised[i] > scene.duration:
            fix += " and duration with it"
        way = " along its route" if a.waypoints else ""
        if binding[i] in ("speed_cap", "obstacle_speed_cap"):
            which = "obstacle speed cap (an obstacle first sensed at R_s)" if binding[i] == "obstacle_speed_cap" \
                else "speed cap"
            along = (f", {speed[i]:.3g} m/s of it along the way" if abs(speed[i] - sa["cap"][i]) > 1e-3 * sa["cap"][i]
                     else "")  # a holonomic box of the cap: cap / sqrt 2 per axis
            why = (f"; the automatic {which} binds ({sa['cap'][i]:.3g} m/s at sensing_radius = "
                   f"{a.controller.sensing_radius:g} m{along}, top speed {sa['free_speed'][i]:.3g} m/s)")
            room = (float(T[i]) - LONE_EXTRA_S) / LONE_FACTOR  # the t_min whose t_lone is T
            need = _cap_for_time(float(dist[i]), room, float(sa["accel"][i])) if room > 0 else math.inf
            if np.isfinite(need) and need <= sa["free_speed"][i]:
                cap_need = need * float(sa["cap_per_speed"][i])  # the point-speed cap that gives it
                r_s = sensing_radius_for_cap(a, cap_need, scene.control_dt, bool(scene.obstacles))
                fix += (f", or sensing_radius to >= {r_s:.2f} m "
                        f"(cap {cap_need:.2f} m/s), or set speed_limit")
        elif binding[i] == "speed_limit":
            why = f"; speed_limit = {a.controller.speed_limit:g} m/s binds"
        else:
            why = f"; the {str(binding[i]).replace('_', ' ')} binds"
        warn_scene(scene, f"{agent_path(scene, a)}.goal",
              f"unreachable before T = {T[i]:g} s at the limits{more_agents(late.size)}: {dist[i]:.3g} m{way} at most "
              f"{speed[i]:.3g} m/s{acc} takes at least {t_min[i]:.3g} s{after}{why}: {fix}")
    # reachable at the limits, but not with the approach to the goal
    tight = np.flatnonzero((t_min <= T + 1e-9) & (t_lone > T + 1e-9))
    if tight.size:
        i = int(tight[np.argmax(t_lone[tight] - T[tight])])
        a = ags[i]
        warn_scene(scene, f"{agent_path(scene, a)}.goal",
              f"T = {T[i]:g} s leaves no room for the approach{more_agents(tight.size)}: {dist[i]:.3g} m at most "
              f"{speed[i]:.3g} m/s takes at least {t_min[i]:.3g} s at the limits, and {approach} "
              f"(a robot alone): raise fixed_time to >= {advised[i]:g} s")
    # T reachable, but the run ends first: nobody can tell whether they arrive by T
    cut = np.flatnonzero((t_lone > scene.duration + 1e-9) & (t_min <= T + 1e-9))
    if cut.size:
        i = int(cut[np.argmax(t_lone[cut])])
        warn_scene(scene, "duration", f"{scene.duration:g} s ends the run before {ags[i].name} can arrive"
              f"{more_agents(cut.size)}: it needs at least {t_min[i]:.3g} s at its limits, and {approach} (T = {T[i]:g} s): "
              f"raise duration to >= {advised[i]:g} s")
    warned = np.zeros(len(ags), dtype=bool)
    warned[late] = True
    _warn_crowded_circles(scene, sa, warned)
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
            more = more_agents(bad.size)
            warn_scene(scene, "controller.sensing_radius" if same else f"{agent_path(scene, ags[i])}.sensing_radius",
                  f"{R[i]:g} m is within one control period's closure (2 v dt = {closure[i]:.3g} m at "
                  f"{v[i]:.3g} m/s) of safety_distance + 2 measurement_error{' + lookaheads' if la[i] > 0 else ''} "
                  f"= {edge[i]:.3g} m{more}: a neighbour is first sensed already at its robust reach and two agents "
                  f"can livelock at the sensing edge; use sensing_radius >= {above(edge[i] + closure[i]):.2f} m")
    auto = np.array([a.controller.speed_limit == 0 for a in ags])
    slow = np.flatnonzero(auto & np.isfinite(sa["cap"]) & (sa["cap"] < 0.5 * sa["free_speed"]))
    if slow.size:
        i = int(slow[0])
        a = ags[i]
        more = more_agents(slow.size)
        half = 0.5 * float(sa["free_speed"][i])
        same = len({x.controller.sensing_radius for x in ags}) == 1
        warn_scene(scene, "controller.sensing_radius" if same else f"{agent_path(scene, a)}.sensing_radius",
              f"the automatic speed cap is {sa['cap'][i]:.3g} m/s at sensing_radius = {a.controller.sensing_radius:g} m, "
              f"under half the robot's top speed {sa['free_speed'][i]:.3g} m/s{more}: sensing_radius >= "
              f"{sensing_radius_for_cap(a, half, scene.control_dt, bool(scene.obstacles)):.2f} m gives {half:.3g} m/s "
              f"(or set speed_limit)")


@dataclass(frozen=True)
class CircleSwap:
    """Agents that swap across one centre on one circle (module doc)."""

    agents: np.ndarray  # (k,) agent indices
    centre: np.ndarray  # (2,) m
    radius: float  # m, the mean distance of their starts' controlled points from the centre


def circle_swaps(start: np.ndarray, goal: np.ndarray, tol: np.ndarray, candidate: np.ndarray) -> list[CircleSwap]:
    """The crowded circle swaps among the ``candidate`` (N,) agents: groups of at least ``MIN_CROWD``
    whose path midpoints (start + goal) / 2 lie within ``tol`` (N,) m of the first one's, their starts
    within ``RING_RADIUS_SPREAD`` of the group's median radius round the midpoints' mean.  ``start``
    and ``goal`` (N, 2): the controlled points' starts and the goals.  Each agent is in one group at most."""
    mid = 0.5 * (np.asarray(start, dtype=float) + np.asarray(goal, dtype=float))
    free = np.array(candidate, dtype=bool, copy=True)
    tree = cKDTree(mid)
    out = []
    for i in np.flatnonzero(free):
        if not free[i]:
            continue
        near = np.asarray(tree.query_ball_point(mid[i], float(tol[i])), dtype=np.int64)
        idx = np.sort(near[free[near]])
        if idx.size < MIN_CROWD:
            continue
        c = mid[idx].mean(axis=0)
        r = np.linalg.norm(start[idx] - c, axis=1)
        med = float(np.median(r))
        keep = idx[(r >= RING_RADIUS_SPREAD[0] * med) & (r <= RING_RADIUS_SPREAD[1] * med)]
        if keep.size < MIN_CROWD:
            continue
        free[keep] = False
        out.append(CircleSwap(agents=keep, centre=c, radius=float(np.linalg.norm(start[keep] - c, axis=1).mean())))
    return out


def ring_plan_time(radius: float, speed: float, accel: float, drives: bool) -> float:
    """t_ring = pi R / v + v / (2 a) (+ RING_TURN_S for drives), module doc; a = inf: no ramp."""
    ramp = speed / (2.0 * accel) if np.isfinite(accel) and accel > 0 else 0.0
    return math.pi * radius / speed + ramp + (RING_TURN_S if drives else 0.0)


@dataclass(frozen=True)
class CrowdPlan:
    """A crowded circle swap and its two crowd times (module doc)."""

    swap: CircleSwap
    ring_s: float  # the ring plan's arrival, t_ring
    straight_s: float  # straight lines through the centre: t_min + (N - 1) D / v_line
    speed: float  # m/s, the group's slowest speed in any direction (the ring's)
    accel: float  # m/s^2, the group's smallest acceleration limit (inf: none)
    slowest: int  # the agent of that speed
    cap_binds: bool  # its speed cap (automatic or speed_limit) sets that speed


def advised_fixed_time(ring_s: float) -> float:
    """The T the crowd warning advises for a ring plan of ``ring_s`` s: max(CROWD_MARGIN t_ring,
    t_ring + CROWD_EXTRA_S), rounded up to 0.1 s."""
    return math.ceil(max(CROWD_MARGIN * ring_s, ring_s + CROWD_EXTRA_S) * 10) / 10


def crowd_plans(scene: Scene, sa: dict[str, np.ndarray] | None = None) -> list[CrowdPlan]:
    """Every crowded circle swap of ``scene`` (:func:`circle_swaps` over the agents that avoid agents)
    with its crowd times; ``sa``: :func:`shortest_arrival` of the scene (computed if None)."""
    ags = scene.agents
    if len(ags) < MIN_CROWD:
        return []
    start = np.array([a.start for a in ags], dtype=float)
    q = controlled_points(start[:, :2], start[:, 2], np.array([a.robot.lookahead for a in ags]))
    goal = np.array([a.goal for a in ags], dtype=float)
    D = np.array([a.controller.safety_distance + 2.0 * a.controller.measurement_error for a in ags])
    swaps = circle_swaps(q, goal, 0.5 * D, np.array([a.avoids_agents for a in ags]))
    if not swaps:
        return []
    sa = shortest_arrival(scene) if sa is None else sa
    plans = []
    for sw in swaps:
        g = sw.agents
        slowest = int(g[np.argmin(sa["any_speed"][g])])
        limits = sa["accel_limit"][g]
        acc = float(np.min(np.where(limits > 0, limits, np.inf)))
        drives = any(ags[i].robot.kind == DIFFDRIVE for i in g)
        straight = float(sa["t_min"][g].max() + (g.size - 1) * D[g].max() / sa["speed"][g].min())
        v = float(sa["any_speed"][slowest])
        plans.append(CrowdPlan(swap=sw, ring_s=ring_plan_time(sw.radius, v, acc, drives), straight_s=straight,
                               speed=v, accel=acc, slowest=slowest,
                               cap_binds=bool(v < sa["any_free_speed"][slowest])))
    return plans


def _warn_crowded_circles(scene: Scene, sa: dict[str, np.ndarray], warned: np.ndarray) -> None:
    """A circle swap whose T is below both crowd times (module doc); not for groups with an agent
    already warned as unreachable (``warned`` (N,) bool)."""
    ags = scene.agents
    for plan in crowd_plans(scene, sa):
        sw = plan.swap
        first = min(sw.agents, key=lambda i: ags[i].controller.fixed_time)  # the agent with the shortest T
        T = ags[first].controller.fixed_time
        if warned[sw.agents].any() or T >= min(plan.ring_s, plan.straight_s):
            continue
        a = ags[plan.slowest]
        fix = (f"raise fixed_time to >= {advised_fixed_time(plan.ring_s):g} s ({CROWD_MARGIN:g} x the ring plan, and "
               f"at least {CROWD_EXTRA_S:g} s more than it)")
        if a.controller.speed_limit == 0 and plan.cap_binds:
            fix += ", or raise sensing_radius (the automatic speed cap sets the ring's speed)"
        same_T = len({x.controller.fixed_time for x in ags}) == 1
        key = "controller.fixed_time" if same_T else f"{agent_path(scene, ags[first])}.fixed_time"
        cx, cy = (round(float(x), 2) + 0.0 for x in sw.centre)  # + 0.0: no "-0"
        warn_scene(scene, key,
                   f"{sw.agents.size} agents swap across one centre ({cx:g}, {cy:g}) on a circle of radius "
                   f"{sw.radius:.3g} m, and T = {T:g} s is below both crowd times: straight through the centre "
                   f"about {plan.straight_s:.3g} s, round it as a ring {plan.ring_s:.3g} s (each robot half way "
                   f"round at {plan.speed:.3g} m/s); such crowds are often late: {fix}")
