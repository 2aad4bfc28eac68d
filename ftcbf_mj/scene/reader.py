"""Scene files into :class:`~.model.Scene`: TOML, ``--set`` overrides, and ``build_scene``.

The path of a scene: text --``tomllib``--> dict --:func:`apply_overrides`--> dict
--:func:`build_scene`--> :class:`~.model.Scene` --:func:`~.checks.check_physical_sense`,
:func:`~.checks.check_obstacles`, the planned routes, :func:`~.arrival.check_liveness`--> ready.

:func:`build_scene` reads every key through a :class:`~.table.TableReader` (types, ranges,
NaN and infinities, unknown keys), expands ``[fleet]`` generators (:mod:`.fleet`) into agent
tables, resolves each agent over the ``[controller]`` and ``[robots.<kind>]`` defaults, reads
the ``[[faults]]``, and checks the result.  Every problem is a
:class:`~ftcbf_mj.errors.SceneError` with one line ``<source>: <key>: <problem>``, e.g.
``scenes/x.toml: agents[3].goal: must be 2 numbers, got "a"``.  The keys themselves are
documented in the README ("Scene files").

Overrides are dotted keys with optional indices, ``controller.measurement_error`` or
``agents[2].goal``; a ``KEY=VALUE`` string's value is a TOML literal, a bare word is a string.
"""

from __future__ import annotations

import copy
import json
import math
import tomllib
from dataclasses import fields, replace
from pathlib import Path
from typing import Any, Mapping

import numpy as np

from ..catalog import is_scene_reference, resolve_scene
from ..errors import SceneError
from ..obstacle_toml import obstacles_from_toml
from ..obstacles import outline
from ..options import (CLF_NORMALIZATIONS, CONTROLLER_PRESETS, ENGINES, ESTIMATE_MODELS, ESTIMATORS, FAULT_KINDS,
                       INSIDE_REACH_MODES, NEIGHBOR_POLICIES, NEIGHBOR_VELOCITY_MODES, PAIR_BRAKING_MODES, ROBOT_KINDS,
                       ROUTES, ROW_REACHABILITY, SLACK_BOUNDS, SOLVERS, STALL_DETECTORS)
from ..robots import DIFFDRIVE, HOLONOMIC, RobotParams, default_params
from ..routing import ROUTE_MARGIN, plan_routes
from .arrival import check_liveness
from .checks import agent_path, check_controller, check_obstacles, check_physical_sense, obstacle_clearance_of
from .fleet import generate_fleet
from .model import (MAX_AGENTS, MAX_CONTROL_STEPS, MAX_PUSH_N, MIXED_FLEET_HOLONOMIC_ACCEL, AgentSpec, BoxSet, ControllerParams, EllipseSet, FaultSpec,
                    Scene)
from .presets import preset_values
from .table import TableReader, show_value


def load_scene(
    source: str | Path | Mapping[str, Any],
    overrides: Mapping[str, Any] | list[str] | None = None,
    *,
    text: str | None = None,
) -> Scene:
    """Load a scene from a path, a shipped scene's name, a TOML string or a dict; apply overrides; validate.

    A path or a name (a ``Path``, or a one-line string without ``=``:
    :func:`~ftcbf_mj.catalog.is_scene_reference`) goes through
    :func:`~ftcbf_mj.catalog.resolve_scene`: an existing file wins, else ``"paper_antipodal"``
    is the shipped scene of that name.  ``overrides`` is either a mapping of dotted keys
    (``"controller.measurement_error"``) to values, or a list of ``KEY=VALUE`` strings as given
    to ``--set``.
    """
    if isinstance(source, Mapping):
        data = copy.deepcopy(dict(source))
        src, text = "<dict>", text or _render_toml(data)
    elif isinstance(source, Path) or (isinstance(source, str) and is_scene_reference(source)):
        path = resolve_scene(source)
        src = str(path)
        try:
            text = path.read_text(encoding="utf-8")
        except (OSError, UnicodeDecodeError) as exc:
            raise SceneError(src, "", f"cannot read: {exc}") from None
        data = _parse_toml(text, src)
    elif isinstance(source, str):
        src, text = "<string>", source
        data = _parse_toml(text, src)
    else:
        raise SceneError("load_scene", "source", f"must be a path, a TOML string or a dict, or a shipped scene's "
                                                 f"name, got {type(source).__name__}")
    if not overrides:
        return build_scene(data, src, text or "")
    data = apply_overrides(data, overrides, src)
    keys = list(overrides) if isinstance(overrides, Mapping) else [parse_override(o)[0] for o in overrides]
    try:
        return build_scene(data, src, text or "")
    except SceneError as exc:
        if not any(exc.key == k or exc.key.startswith((k + ".", k + "[")) for k in keys):
            raise
        given = "in overrides" if isinstance(overrides, Mapping) else "by --set"  # a list: KEY=VALUE as --set takes
        raise SceneError(exc.source, exc.key, f"{exc.problem} (the value given {given})") from None


def _parse_toml(text: str, src: str) -> dict:
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise SceneError(src, "", f"not valid TOML: {exc}") from None


def _render_toml(data: dict) -> str:
    """A readable TOML-ish rendering of a dict scene, for the recording (not re-parsed)."""
    return "# scene given as a Python dict\n" + json.dumps(data, indent=2, default=str)


def parse_override(item: str, src: str = "--set") -> tuple[str, Any]:
    """``"a.b=1.5"`` -> ("a.b", 1.5); values are TOML literals, bare words are strings."""
    if "=" not in item:
        raise SceneError(src, item, "must be KEY=VALUE, e.g. controller.measurement_error=0.3")
    key, raw = item.split("=", 1)
    key, raw = key.strip(), raw.strip()
    if not key:
        raise SceneError(src, item, "empty key")
    try:
        value = tomllib.loads(f"v = {raw}")["v"]
    except tomllib.TOMLDecodeError:
        lowered = raw.lower()
        if lowered in ("nan", "+nan", "-nan", "inf", "+inf", "-inf"):
            value = float(lowered)
        elif raw and all(ch.isalnum() or ch in "_-." for ch in raw):
            value = raw
        else:
            raise SceneError(src, key, f"value {raw!r} is not a TOML value (quote strings, e.g. '\"x\"')") from None
    return key, value


def _split_key(key: str) -> list[str | int]:
    """``agents[2].goal`` -> ["agents", 2, "goal"]."""
    parts: list[str | int] = []
    for token in key.split("."):
        while "[" in token:
            name, rest = token.split("[", 1)
            if name:
                parts.append(name)
            idx, token = rest.split("]", 1) if "]" in rest else (rest, "")
            if not idx.strip().lstrip("-").isdigit():
                raise SceneError("--set", key, f"index [{idx}] must be an integer")
            parts.append(int(idx))
        if token:
            parts.append(token)
    return parts


def apply_overrides(data: dict, overrides: Mapping[str, Any] | list[str], src: str = "--set") -> dict:
    """Return a copy of ``data`` with dotted-key overrides applied (the sweep and --set path)."""
    data = copy.deepcopy(data)
    items = [parse_override(o) for o in overrides] if isinstance(overrides, list) else list(overrides.items())
    for key, value in items:
        parts = _split_key(key)
        if parts and parts[0] == "agents" and "fleet" in data and not data.get("agents"):
            raise SceneError("--set", key, "this scene's agents come from [fleet], not an [[agents]] list: "
                             "set fleet keys (e.g. fleet.count), or copy the scene (`ftcbf-mj scenes NAME > "
                             "mine.toml`) and list its [[agents]]")
        node: Any = data
        for depth, part in enumerate(parts[:-1]):
            nxt = parts[depth + 1]
            if isinstance(part, int):
                if not isinstance(node, list) or not -len(node) <= part < len(node):
                    raise SceneError("--set", key, f"index {part} out of range")
                node = node[part]
            else:
                if not isinstance(node, dict):
                    raise SceneError("--set", key, f"{part!r} is not inside a table")
                if part not in node:
                    node[part] = [] if isinstance(nxt, int) else {}
                node = node[part]
        last = parts[-1]
        if isinstance(last, int):
            if not isinstance(node, list) or not -len(node) <= last < len(node):
                raise SceneError("--set", key, f"index {last} out of range")
            node[last] = value
        else:
            if not isinstance(node, dict):
                raise SceneError("--set", key, "parent is not a table")
            node[last] = value
    return data


# --------------------------------------------------------------------------------------
# building the scene
# --------------------------------------------------------------------------------------

_CONTROLLER_FIELDS = {f.name: f for f in fields(ControllerParams)}
_CONTROLLER_CHOICES = {"preset": CONTROLLER_PRESETS, "neighbor_policy": NEIGHBOR_POLICIES,
                       "estimate_model": ESTIMATE_MODELS, "solver": SOLVERS,
                       "neighbor_velocity": NEIGHBOR_VELOCITY_MODES, "inside_reach": INSIDE_REACH_MODES,
                       "pair_braking": PAIR_BRAKING_MODES,
                       "slack_bounds": SLACK_BOUNDS, "clf_normalization": CLF_NORMALIZATIONS,
                       "stall_detector": STALL_DETECTORS, "estimator": ESTIMATORS,
                       "row_reachability": ROW_REACHABILITY}
_AUTO_NUMBERS = ("holonomic_accel_limit",)  # numbers that also take "auto" (resolve_auto_accel)
_ROBOT_FIELDS = tuple(f.name for f in fields(RobotParams) if f.name != "kind")
_FAULT_KEYS = {"dropout": ("neighbor",), "worst_case": (), "delay": ("steps",), "saturate": ("limit",),
               "dead": ("gain",), "push": ("force",)}  # each kind's own keys, beside kind, agent, start, end
assert tuple(_FAULT_KEYS) == FAULT_KINDS
_FAULT_COMMON_KEYS = ("kind", "agent", "start", "end")

# Every key each table may hold, checked before any read (TableReader.expect): a misspelled
# key is reported as unknown, with a "did you mean", before a required key is found missing.
# A new scene key must be added here (and to the README's tables): TableReader refuses to read a
# key missing from its table's list (an AssertionError, so the omission shows in the first test).
TOP_KEYS = ("name", "description", "duration", "seed", "control_dt", "physics_dt", "engine", "controller",
            "robots", "workspace", "agents", "fleet", "arena", "faults", "obstacles")
AGENT_KEYS = ("robot", "start", "goal", "name", "robot_params", "safe_set", "cooperative", "avoids_agents",
              "waypoints", "route", *_CONTROLLER_FIELDS)  # and any [controller] key, per agent
SAFE_SET_KEYS = ("ellipse", "box")
ELLIPSE_KEYS = ("center", "semi_axes", "angle")
BOX_KEYS = ("lo", "hi")
FAULT_KEYS = tuple(dict.fromkeys(_FAULT_COMMON_KEYS + sum(_FAULT_KEYS.values(), ())))


def build_scene(data: dict, src: str = "<dict>", text: str = "") -> Scene:
    """Validate a parsed scene table into a :class:`Scene`."""
    top = TableReader(data, "", src)
    top.expect(TOP_KEYS)
    name = top.string("name", Path(src).stem if src.endswith(".toml") else "scene")
    duration = top.number("duration", gt=0.0, le=1e6)
    seed = top.integer("seed", 0, ge=0)
    control_dt = top.number("control_dt", 0.01, gt=0.0, le=1.0)
    physics_dt = top.number("physics_dt", 0.002, gt=0.0)
    if physics_dt > control_dt:
        raise top.err("physics_dt", f"must be <= control_dt = {control_dt:g} s, got {physics_dt:g}")
    ratio = control_dt / physics_dt
    if abs(ratio - round(ratio)) > 1e-6:
        raise top.err("physics_dt", f"control_dt / physics_dt must be an integer, got {ratio:g}")
    if duration / control_dt > MAX_CONTROL_STEPS:
        raise top.err("duration", f"{duration:g} s at control_dt {control_dt:g} s is over 5 million steps")
    engine = top.string("engine", "mujoco", choices=ENGINES)
    top.string("description", "")

    ct = top.table("controller") or TableReader({}, "controller", src)
    ct.expect(tuple(_CONTROLLER_FIELDS))
    scene_keys = _controller_keys(ct)
    ct.finish()
    check_controller(resolve_controller(scene_keys), src, "controller")

    robots_t = top.table("robots")
    robot_defaults: dict[str, dict] = {}
    if robots_t is not None:
        robots_t.expect(ROBOT_KINDS)
        for kind in ROBOT_KINDS:
            sub = robots_t.raw(kind)
            if sub is not None:
                if not isinstance(sub, dict):
                    raise robots_t.err(kind, f"must be a table of robot parameters, got {show_value(sub)}")
                robot_defaults[kind] = sub
        robots_t.finish()

    ws_t = top.table("workspace")
    workspace = _safe_set(ws_t) if ws_t is not None else None
    if workspace is not None and not isinstance(workspace, BoxSet):
        raise SceneError(src, "workspace", "must be box = { lo = [x, y], hi = [x, y] }")

    agent_tables: list[tuple[str, dict]] = []
    raw_agents = top.raw("agents", [])
    if not isinstance(raw_agents, list):
        raise top.err("agents", "must be an array of tables ([[agents]])")
    agent_tables += [(f"agents[{i}]", a) for i, a in enumerate(raw_agents)]
    fleet_raw = top.raw("fleet")
    if fleet_raw is not None:
        fleets = fleet_raw if isinstance(fleet_raw, list) else [fleet_raw]
        for k, f in enumerate(fleets):
            path = "fleet" if not isinstance(fleet_raw, list) else f"fleet[{k}]"
            generated = generate_fleet(TableReader(f, path, src), seed + 1000 * k)
            agent_tables += [(f"{path}.agent[{i}]", a) for i, a in enumerate(generated)]
    if not agent_tables:
        raise SceneError(src, "agents", "the scene has no agents: add [[agents]] tables or a [fleet] generator")
    if len(agent_tables) > MAX_AGENTS:
        raise SceneError(src, "agents", f"{len(agent_tables)} agents is more than the {MAX_AGENTS} supported")

    arena_t = top.table("arena")
    faults_raw = top.raw("faults")  # read below, once the agents are known
    obstacles = obstacles_from_toml(top.raw("obstacles"), src)
    top.finish()

    agents = resolve_auto_accel([_read_agent(TableReader(a, path, src), idx, scene_keys, robot_defaults)
                                 for idx, (path, a) in enumerate(agent_tables)])

    names = [a.name for a in agents]
    if len(set(names)) != len(names):
        dup = next(n for n in names if names.count(n) > 1)
        raise SceneError(src, "agents", f"duplicate agent name {dup!r}")

    arena = _arena(arena_t, agents, workspace, obstacles)
    scene = Scene(name=name, source=src, text=text, duration=duration, seed=seed, control_dt=control_dt,
                  physics_dt=physics_dt, engine=engine, agents=tuple(agents), workspace=workspace, arena=arena,
                  faults=read_faults(faults_raw, src, len(agents), duration), obstacles=obstacles, data=data)
    check_physical_sense(scene)
    if obstacles or any(a.waypoints or a.route != "straight" for a in agents):
        check_obstacles(scene)
        scene = _planned_routes(scene)
    check_liveness(scene)  # after the routes: the shortest arrival follows the waypoints the run gets
    return scene


def resolve_auto_accel(agents: list[AgentSpec]) -> list[AgentSpec]:
    """The agents with ``holonomic_accel_limit = "auto"`` resolved: MIXED_FLEET_HOLONOMIC_ACCEL
    when some agent is a rate-limited differential drive (``diffdrive_accel_limit`` > 0), else 0."""
    mixed = any(a.robot.kind == DIFFDRIVE and a.controller.diffdrive_accel_limit > 0 for a in agents)
    value = MIXED_FLEET_HOLONOMIC_ACCEL if mixed else 0.0
    return [replace(a, controller=replace(a.controller, holonomic_accel_limit=value))
            if a.controller.holonomic_accel_limit == "auto" else a for a in agents]


def _planned_routes(scene: Scene) -> Scene:
    """Scene with the waypoints of every ``route = "auto"`` agent planned (routing.plan_routes).

    Routes join the controlled point's start q = p + l [cos psi, sin psi] to the goal with
    clearance R + ROUTE_MARGIN (R = body radius + lookahead + tracking margin), shortcut down
    to R + ROUTE_MARGIN / 2, inside the workspace when there is one.  An agent's own waypoints
    are kept as via points: the route is planned leg by leg through them.
    """
    auto = [a for a in scene.agents if a.route == "auto"]
    if not auto:
        return scene
    ws = scene.workspace
    bounds = (ws.lo, ws.hi) if ws is not None else None
    planned = {}
    for a in auto:
        R = float(obstacle_clearance_of(a))
        q0 = np.array(a.start[:2]) + a.robot.lookahead * np.array([math.cos(a.start[2]), math.sin(a.start[2])])
        stops = [q0] + [np.array(w) for w in a.waypoints] + [np.array(a.goal)]
        way: list[tuple[float, float]] = []
        for leg in range(len(stops) - 1):
            note = " (the controlled point at the start, lookahead ahead of it)" if leg == 0 and a.robot.lookahead else ""
            w = plan_routes(stops[leg][None], stops[leg + 1][None], R + ROUTE_MARGIN, scene.obstacles, bounds,
                            scene.source, [f"{agent_path(scene, a)}.route"], R + ROUTE_MARGIN / 2, note)[0]
            way += [(float(x), float(y)) for x, y in np.asarray(w).reshape(-1, 2)]
            if leg < len(stops) - 2:
                way.append((float(stops[leg + 1][0]), float(stops[leg + 1][1])))
        planned[a.index] = tuple(way)
    agents = tuple(replace(a, waypoints=planned[a.index]) if a.index in planned else a for a in scene.agents)
    return replace(scene, agents=agents)


def _read_agent(at: TableReader, idx: int, scene_keys: dict[str, Any],
                robot_defaults: dict[str, dict]) -> AgentSpec:
    """One ``[[agents]]`` table (or a generated one) over the scene's controller defaults."""
    src, path = at.src, at.path
    at.expect(AGENT_KEYS)
    kind = at.string("robot", HOLONOMIC, choices=ROBOT_KINDS)
    start = at.vector("start", (2, 3))
    goal = at.vector("goal", (2,))
    if len(start) == 2:
        start = (start[0], start[1], math.atan2(goal[1] - start[1], goal[0] - start[0]))
    rp = dict(robot_defaults.get(kind, {}))
    extra = at.raw("robot_params", {})
    if not isinstance(extra, dict):
        raise at.err("robot_params", f"must be a table, got {show_value(extra)}")
    rp.update(extra)
    robot = _robot(kind, rp, src, f"{path}.robot_params")
    if robot.kind == DIFFDRIVE and robot.lookahead <= 0:
        raise SceneError(src, f"{path}.robot_params.lookahead",
                         f"must be > 0 m for a differential-drive robot, got {robot.lookahead:g}")
    safe_set = _safe_set(at.table("safe_set"))
    waypoints = _waypoints(at)
    route = at.string("route", "straight", choices=ROUTES)
    controller = resolve_controller(scene_keys, _controller_keys(at))
    check_controller(controller, src, path)
    agent = AgentSpec(
        index=idx,
        name=at.string("name", f"agent_{idx}"),
        robot=robot,
        start=(start[0], start[1], start[2]),
        goal=(goal[0], goal[1]),
        safe_set=safe_set,
        cooperative=at.boolean("cooperative", True),
        avoids_agents=at.boolean("avoids_agents", True),
        controller=controller,
        waypoints=waypoints,
        route=route,
    )
    at.finish()
    return agent


def _waypoints(at: TableReader) -> tuple[tuple[float, float], ...]:
    """``waypoints = [[x, y], ...]``: each point read like ``goal`` (key ``<agent>.waypoints[j]``)."""
    raw = at.raw("waypoints", [])
    if not isinstance(raw, list):
        raise at.err("waypoints", f"must be a list of [x, y] points, e.g. [[1.0, 0.0], [2.0, 1.0]], got {show_value(raw)}")
    wt = TableReader({f"waypoints[{j}]": w for j, w in enumerate(raw)}, at.path, at.src)
    out = []
    for j in range(len(raw)):
        x, y = wt.vector(f"waypoints[{j}]", (2,), what="2 finite numbers [x, y] in m")
        out.append((x, y))
    return tuple(out)


def _controller_keys(t: TableReader) -> dict[str, Any]:
    """The controller keys set in ``t`` (``preset`` among them), each read and checked for its type."""
    values: dict[str, Any] = {}
    t.used.update(_CONTROLLER_FIELDS)  # all allowed here: an unknown-key error then lists them all
    defaults = ControllerParams()
    for name in _CONTROLLER_FIELDS:
        if not t.has(name):
            continue
        default = getattr(defaults, name)
        if name in _CONTROLLER_CHOICES:
            values[name] = t.string(name, choices=_CONTROLLER_CHOICES[name])
        elif name in _AUTO_NUMBERS:
            values[name] = "auto" if t.raw(name) == "auto" else t.number(name, what='a number or "auto"')
        elif isinstance(default, bool):
            values[name] = t.boolean(name, default)
        elif isinstance(default, int):
            values[name] = t.integer(name, ge=0, le=1000 if name == "max_neighbors" else None)
        else:
            values[name] = t.number(name, default)  # the default only names the fix of a non-finite value
    return values


def resolve_controller(scene_keys: dict[str, Any], agent_keys: dict[str, Any] | None = None) -> ControllerParams:
    """An agent's controller parameters: defaults < scene preset < agent preset < scene keys < agent keys.

    ``scene_keys`` and ``agent_keys`` are the keys set in ``[controller]`` and in the agent's
    table (:mod:`.presets` explains the order: a key set anywhere beats every preset).
    """
    agent_keys = agent_keys or {}
    scene_preset = scene_keys.get("preset", "default")
    preset = agent_keys.get("preset", scene_preset)
    values = preset_values(scene_preset)
    if "preset" in agent_keys:
        values.update(preset_values(agent_keys["preset"]))
    values.update({k: v for k, v in scene_keys.items() if k != "preset"})
    values.update({k: v for k, v in agent_keys.items() if k != "preset"})
    return replace(ControllerParams(), **values, preset=preset)


def _safe_set(t: TableReader | None) -> EllipseSet | BoxSet | None:
    if t is None:
        return None
    t.expect(SAFE_SET_KEYS)
    kinds = [k for k in SAFE_SET_KEYS if t.has(k)]
    if len(kinds) != 1:
        raise SceneError(t.src, t.path, "must hold exactly one of ellipse = {...} or box = {...}") if not t.data else \
            t.err(next(iter(t.data)), "must be exactly one of ellipse = {center, semi_axes, angle} or box = {lo, hi}")
    sub = t.table(kinds[0])
    assert sub is not None
    sub.expect(ELLIPSE_KEYS if kinds[0] == "ellipse" else BOX_KEYS)
    if kinds[0] == "ellipse":
        center = sub.vector("center", (2,), default=(0.0, 0.0))
        axes = sub.vector("semi_axes", (2,))
        if min(axes) <= 0:
            raise sub.err("semi_axes", f"must be > 0, got {list(axes)}")
        angle = sub.number("angle", 0.0)
        sub.finish()
        t.finish()
        return EllipseSet((center[0], center[1]), (axes[0], axes[1]), angle)
    lo = sub.vector("lo", (2,))
    hi = sub.vector("hi", (2,))
    if not (hi[0] > lo[0] and hi[1] > lo[1]):
        raise sub.err("hi", f"must be above lo in both coordinates, got lo={list(lo)} hi={list(hi)}")
    sub.finish()
    t.finish()
    return BoxSet((lo[0], lo[1]), (hi[0], hi[1]))


def _robot(kind: str, overrides: dict, src: str, path: str) -> RobotParams:
    t = TableReader(overrides, path, src)
    t.expect(_ROBOT_FIELDS)
    values = {}
    for name in _ROBOT_FIELDS:
        if t.has(name):
            values[name] = t.number(name, gt=0.0) if name in ("radius", "mass", "kv") else t.number(name, ge=0.0)
    t.finish(allowed_extra=_ROBOT_FIELDS)
    try:
        return default_params(kind, **values)
    except ValueError as exc:
        raise SceneError(src, path, str(exc)) from None


def _arena(t: TableReader | None, agents: list[AgentSpec], workspace: BoxSet | None,
           obstacles: tuple = ()) -> tuple[float, float, float, float]:
    if t is not None:
        t.expect(BOX_KEYS)
        lo = t.vector("lo", (2,))
        hi = t.vector("hi", (2,))
        if not (hi[0] > lo[0] and hi[1] > lo[1]):
            raise t.err("hi", f"must be above lo, got lo={list(lo)} hi={list(hi)}")
        t.finish()
        return (lo[0], hi[0], lo[1], hi[1])
    if workspace is not None:
        return (workspace.lo[0], workspace.hi[0], workspace.lo[1], workspace.hi[1])
    pts = np.array([a.start[:2] for a in agents] + [a.goal for a in agents]
                   + [w for a in agents for w in a.waypoints])
    if obstacles:  # the floor covers every obstacle too
        pts = np.vstack([pts] + [outline(o, 16) for o in obstacles])
    lo, hi = pts.min(axis=0) - 2.0, pts.max(axis=0) + 2.0
    return (float(lo[0]), float(hi[0]), float(lo[1]), float(hi[1]))


def read_faults(raw: Any, src: str, n_agents: int, duration: float) -> tuple[FaultSpec, ...]:
    """Read the ``[[faults]]`` tables (``raw``: the parsed value, None when absent); errors name the fault and key."""
    if raw is None:
        return ()
    if not isinstance(raw, list) or not all(isinstance(f, dict) for f in raw):
        raise SceneError(src, "faults", "must be an array of tables ([[faults]])")
    return tuple(_read_fault(TableReader(f, f"faults[{idx}]", src), n_agents, duration) for idx, f in enumerate(raw))


def _read_fault(t: TableReader, n_agents: int, duration: float) -> FaultSpec:
    given = t.data.get("kind")
    if isinstance(given, str) and given in FAULT_KINDS:  # the keys of that kind, named as such
        t.expect((*_FAULT_COMMON_KEYS, *_FAULT_KEYS[given]), where=f"for a {given} fault")
    else:  # kind missing or wrong: any fault's keys (a misspelled 'kind' is named before it is missing)
        t.expect(FAULT_KEYS)
    kind = t.choice("kind", FAULT_KINDS)
    t.finish(allowed_extra=(*_FAULT_COMMON_KEYS, *_FAULT_KEYS[kind]), where=f"for a {kind} fault")
    agent = t.integer_in("agent", 0, n_agents - 1, what="an agent index")
    assert agent is not None
    start = t.number("start", 0.0, ge=0.0, le=duration, what="a finite number")
    end = t.number("end", duration, ge=0.0, what="a finite number")
    if end < start:
        raise t.err("end", f"must be >= start = {start:g}, got {end:g}")
    own: dict[str, Any] = {}
    if kind == "dropout":
        nb = t.integer_in("neighbor", 0, n_agents - 1, what="an agent index", required=False)
        if nb is not None and nb == agent:
            raise t.err("neighbor", f"must be another agent than agent = {agent} (an agent does not sense itself)")
        own["neighbor"] = nb
    elif kind == "delay":
        if not t.has("steps"):
            raise t.err("steps", "must be an integer 1..1000: a delay fault needs it")
        own["steps"] = t.integer_in("steps", 1, 1000)
    elif kind == "saturate":
        own["limit"] = t.number("limit", ge=0.0, what="a finite command norm limit in m/s")
    elif kind == "dead":
        own["gain"] = t.number("gain", 0.0, ge=0.0, le=1.0, what="a finite number")
    elif kind == "push":
        what = "2 finite numbers [fx, fy] in N"
        if not t.has("force"):
            raise t.err("force", f"must be {what}: a push fault needs it")
        force = t.vector("force", (2,), what=what, bound=None)
        if math.hypot(*force) > MAX_PUSH_N:
            raise t.err("force", f"must be at most {MAX_PUSH_N:g} N in magnitude, got {math.hypot(*force):g}")
        own["force"] = (force[0], force[1])
    return FaultSpec(kind=kind, agent=agent, start=start, end=end, **own)
