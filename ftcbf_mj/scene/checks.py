"""Checks a scene must pass before it runs (errors), and checks it probably should pass (warnings).

Errors (:class:`~ftcbf_mj.errors.SceneError`, one line ``src: key: problem``):

* :func:`check_controller`: each controller parameter in its range: T > 0, 1 < mu <= 1000,
  d_s > 0, eps >= 0, R_s > d_s + eps, weights and gains > 0, rates and margins >= 0.
* :func:`check_physical_sense`, Theorem 2's preconditions and plain geometry:

  - every start and goal inside the agent's safe set and the workspace (h_S < 0);
  - agents x control steps at most ``MAX_AGENT_STEPS``; T at least one control period;
  - no two bodies overlapping at start: ||p_i - p_j|| >= r_i + r_j;
  - for a pair where at least one agent avoids the other, starts more than
    need = max(d_s,i + 2 eps_i, d_s,j + 2 eps_j) apart, and the controlled points
    q = p + l [cos psi, sin psi] more than need + l_i + l_j + max(tracking margins) apart.

Warnings (:class:`SceneWarning`, same one-line form): a goal the input limits cannot reach
before T (t_min = (||goal - q|| - goal_radius) / v_max, v_max the largest speed along the goal
direction: u_max / max(|e_x|, |e_y|) for the holonomic box, the wheel diamond's far vertex for a
differential drive); two goals closer than d_s once both agents sit anywhere in their goal
discs; d_s below the bodies' size 2 max r.
"""

from __future__ import annotations

import math
import warnings

import numpy as np
from scipy.spatial import cKDTree

from ..errors import SceneError
from ..robots import DIFFDRIVE, max_point_speed
from .model import MAX_AGENT_STEPS, AgentSpec, ControllerParams, Scene, safe_set_value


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
                 "estimate_speed_margin"):
        if getattr(c, name) < 0:
            raise bad(name, f"must be >= 0, got {getattr(c, name):g}")
    for name in ("input_limit", "goal_radius", "cooperation_gain", "guard_factor", "weight_input", "weight_clf",
                 "weight_safe_set", "weight_pair", "clf_linear_cost", "deadlock_time", "deadlock_speed",
                 "recovery_weight"):
        if getattr(c, name) <= 0:
            raise bad(name, f"must be > 0, got {getattr(c, name):g}")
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
    """Theorem 2's preconditions and plain geometry, before anything runs; then the warnings."""
    src = scene.source
    starts = np.array([a.start[:2] for a in scene.agents])
    for a in scene.agents:
        for label, p in (("start", a.start[:2]), ("goal", a.goal)):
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
    _warn_unreachable_goals(scene)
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


def _warn(scene: Scene, key: str, problem: str) -> None:
    # stacklevel 3: the warning points at check_physical_sense's call of the _warn_* function
    warnings.warn(f"{scene.source}: {key}: {problem}", SceneWarning, stacklevel=3)


def _warn_unreachable_goals(scene: Scene) -> None:
    """A goal the input limits cannot reach before T: warn with the shortest possible arrival time."""
    ags = scene.agents
    start = np.array([a.start for a in ags], dtype=float)
    la = np.array([a.robot.lookahead for a in ags])
    q = start[:, :2] + la[:, None] * np.stack([np.cos(start[:, 2]), np.sin(start[:, 2])], axis=1)
    goal = np.array([a.goal for a in ags], dtype=float)
    dist = np.maximum(np.linalg.norm(goal - q, axis=1) - np.array([a.controller.goal_radius for a in ags]), 0.0)
    e = (goal - q) / np.maximum(np.linalg.norm(goal - q, axis=1, keepdims=True), 1e-12)
    lim = np.array([a.controller.input_limit for a in ags])
    # holonomic: the box |u_x|, |u_y| <= u_max allows u_max / max(|e_x|, |e_y|) along e;
    # diffdrive: the wheel-limit diamond's far vertex bounds the point's speed in any direction
    speed = np.where(np.array([a.robot.kind == DIFFDRIVE for a in ags]),
                     np.array([max_point_speed(a.robot, a.controller.input_limit) for a in ags]),
                     lim / np.maximum(np.max(np.abs(e), axis=1), 1e-12))
    t_min = dist / speed
    T = np.array([a.controller.fixed_time for a in ags])
    late = np.flatnonzero(t_min > T + 1e-9)
    if late.size == 0:
        return
    i = int(late[np.argmax(t_min[late] - T[late])])
    a = ags[i]
    more = f" (and {late.size - 1} more agents)" if late.size > 1 else ""
    after = f", longer than the run's duration {scene.duration:g} s" if t_min[i] > scene.duration else ""
    _warn(scene, f"{_agent_path(scene, a)}.goal",
          f"unreachable before T = {T[i]:g} s at the input limits{more}: {dist[i]:.3g} m at most {speed[i]:.3g} m/s "
          f"takes at least {t_min[i]:.3g} s{after}")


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


def _agent_path(scene: Scene, a: AgentSpec) -> str:
    """The key that names agent ``a`` in messages: ``agents[i]`` for an [[agents]] table, else its name."""
    if isinstance(scene.data.get("agents"), list) and a.index < len(scene.data["agents"]):
        return f"agents[{a.index}]"
    return a.name
