"""Read, override and validate scene files into frozen dataclasses.

A scene is a TOML file (parsed with the standard library's ``tomllib``).  Every
key is checked: unknown keys, wrong types, NaN/inf, and physically impossible
values raise :class:`SceneError` with a one-line message naming the file and the
key, e.g. ``scenes/x.toml: agents[3].goal: must be 2 numbers, got "a"``.
The keys are documented in the README ("Scene files").
"""

from __future__ import annotations

import copy
import math
import tomllib
import warnings
from dataclasses import dataclass, field, fields, replace
from pathlib import Path
from typing import Any, Mapping

import numpy as np

from .errors import SceneError
from .robots import DIFFDRIVE, HOLONOMIC, ROBOT_KINDS, RobotParams, default_params

MAX_COORDINATE = 1e6  # m: larger coordinates overflow V = ||x - goal||^2 terms
MAX_AGENT_STEPS = 25_000_000  # agents x control steps a run keeps in memory (~130 B each)


class SceneWarning(UserWarning):
    """A scene that runs but probably not as meant; one line ``src: key: problem`` like SceneError."""


NEIGHBOR_POLICIES = ("noncooperative", "noncooperative_plain", "all")
ESTIMATE_MODELS = ("uniform", "worst_case")
SOLVERS = ("osqp", "batched")
NEIGHBOR_VELOCITY_MODES = ("worst", "filtered")
INSIDE_REACH_MODES = ("robust", "paper")
ENGINES = ("mujoco", "ideal")
LAYOUTS = ("antipodal", "random")


@dataclass(frozen=True)
class EllipseSet:
    """Ellipse safe set h_S(x) = (x-c)^T Q (x-c) - 1 <= 0."""

    center: tuple[float, float]
    semi_axes: tuple[float, float]
    angle: float = 0.0  # rad


@dataclass(frozen=True)
class BoxSet:
    """Axis-aligned box lo <= x <= hi, one linear barrier row per face."""

    lo: tuple[float, float]
    hi: tuple[float, float]


@dataclass(frozen=True)
class ControllerParams:
    """Controller parameters of one agent (scene ``[controller]`` defaults, per-agent overrides)."""

    fixed_time: float = 5.0  # T, s
    mu: float = 2.0  # > 1
    safety_distance: float = 0.5  # d_s, m (between robot centres)
    sensing_radius: float = 1.5  # R_s, m
    measurement_error: float = 0.2  # eps, m (bound on neighbour position error)
    velocity_error: float = 0.0  # m/s, bound on neighbour velocity estimate error
    estimate_model: str = "uniform"  # "uniform" in the eps-disc, or "worst_case" (toward the observer)
    velocity_filter: float = 0.03  # s, time constant of the velocity estimate low-pass filter (0: raw)
    # neighbor_velocity "worst": pair rows hold for both the filtered and the latest (unfiltered)
    # velocity estimate, so the filter's lag cannot hide a neighbour that just accelerated;
    # "filtered": the filtered one only (control/controller.py, "Neighbour velocity")
    neighbor_velocity: str = "worst"
    # inside_reach: inside the robust reach (h~_ij > 0, where Lemma 5 no longer applies) "robust"
    # replaces row (11e) by two cone rows that keep the true distance from shrinking for every
    # neighbour position in the eps-disc and push it back out at recovery_gain * depth;
    # "paper": row (11e) as printed (control/controller.py, "Inside the reach")
    inside_reach: str = "robust"
    recovery_gain: float = 2.0  # 1/s, separation speed asked per metre inside the reach (0: hold only)
    recovery_weight: float = 100.0  # cost weight of falling short of the recovery speed (s^2/m^2)
    input_limit: float = 10.0  # m/s, box bound on each velocity component (holonomic)
    goal_radius: float = 0.1  # m
    neighbor_policy: str = "noncooperative"
    cooperation_gain: float = 1.0  # alpha_c(y) = gain * y in Definition 2, 1/s
    guard_factor: float = 1.0  # scale of the safe-dropping guard distance (see control/cooperation.py)
    weight_input: float = 0.1  # w_u (small against q: agents move out at speed; see README)
    weight_clf: float = 1.0  # w_1
    weight_safe_set: float = 1.0  # w_2
    weight_pair: float = 1.0  # w_n
    weight_smoothing: float = 0.3  # w_s: cost 1/2 w_s |v - v_prev|^2 on the change of command (0 = the paper's cost)
    clf_linear_cost: float = 10.0  # q
    slack_max: float = 0.0  # upper bound of delta_2 and delta_j, 1/s; 0 = 0.5 / control_dt
    tracking_margin: float = 0.0  # m, added to d_s between controlled points (MuJoCo tracking error)
    # Acceleration-aware input rows (see control/controller.py "Acceleration-aware rows"):
    diffdrive_accel_limit: float = 2.5  # m/s^2, per-wheel rim acceleration per control step (0: off)
    holonomic_accel_limit: float = 0.0  # m/s^2, per-component change of u per control step (0: off)
    speed_limit: float = 0.0  # m/s, cap on the controlled point's speed; 0: automatic (stop within R_s)
    goal_damping: float = 30.0  # weight (x weight_input) pulling rate-limited agents to a stoppable goal velocity
    max_neighbors: int = 24  # pair-row slots per agent
    solver: str = "batched"  # exact, agrees with "osqp" to 1e-6, 4-10x faster (docs/performance.md)
    deadlock_time: float = 0.5  # s of stalling before an agent counts as deadlocked
    deadlock_speed: float = 0.05  # m/s, "stalled" threshold
    deadlock_bias: float = 0.5  # strength of the right-hand cost bias while deadlocked (0 disables)


@dataclass(frozen=True)
class AgentSpec:
    """One agent, fully resolved."""

    index: int
    name: str
    robot: RobotParams
    start: tuple[float, float, float]  # x, y, yaw of the robot centre
    goal: tuple[float, float]
    safe_set: EllipseSet | BoxSet | None
    cooperative: bool
    avoids_agents: bool
    controller: ControllerParams


@dataclass(frozen=True)
class Scene:
    """A validated scene, ready to run."""

    name: str
    source: str  # file path or "<string>"/"<dict>"
    text: str  # the TOML text (or a rendering of the dict)
    duration: float
    seed: int
    control_dt: float
    physics_dt: float
    engine: str
    agents: tuple[AgentSpec, ...]
    workspace: BoxSet | None
    arena: tuple[float, float, float, float]  # xmin, xmax, ymin, ymax
    faults: tuple = ()  # FaultSpec, see faults.py
    data: dict = field(repr=False, compare=False, default_factory=dict)  # the raw (overridden) table

    @property
    def n_agents(self) -> int:
        return len(self.agents)

    def slack_max(self, c: ControllerParams) -> float:
        return c.slack_max if c.slack_max > 0 else 0.5 / self.control_dt


# --------------------------------------------------------------------------------------
# loading
# --------------------------------------------------------------------------------------


def load_scene(
    source: str | Path | Mapping[str, Any],
    overrides: Mapping[str, Any] | list[str] | None = None,
    *,
    text: str | None = None,
) -> Scene:
    """Load a scene from a path, a TOML string or a dict; apply overrides; validate.

    ``overrides`` is either a mapping of dotted keys (``"controller.measurement_error"``)
    to values, or a list of ``KEY=VALUE`` strings as given to ``--set``.
    """
    if isinstance(source, Mapping):
        data = copy.deepcopy(dict(source))
        src, text = "<dict>", text or _render_toml(data)
    elif isinstance(source, Path) or (isinstance(source, str) and "\n" not in source and source.endswith(".toml")):
        path = Path(source)
        src = str(source)
        if not path.is_file():
            raise SceneError(src, "", "no such scene file" if not path.exists() else "not a file")
        try:
            text = path.read_text(encoding="utf-8")
        except (OSError, UnicodeDecodeError) as exc:
            raise SceneError(src, "", f"cannot read: {exc}") from None
        data = _parse_toml(text, src)
    elif isinstance(source, str):
        src, text = "<string>", source
        data = _parse_toml(text, src)
    else:
        raise SceneError("<api>", "source", f"must be a path, a TOML string or a dict, got {type(source).__name__}")
    if overrides:
        data = apply_overrides(data, overrides, src)
    return build_scene(data, src, text or "")


def _parse_toml(text: str, src: str) -> dict:
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise SceneError(src, "", f"not valid TOML: {exc}") from None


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
# typed getters: each names the key in its error
# --------------------------------------------------------------------------------------


class _Table:
    """A TOML table being validated: typed reads, and unknown keys reported at the end."""

    def __init__(self, data: Any, path: str, src: str):
        if not isinstance(data, dict):
            raise SceneError(src, path, f"must be a table, got {_show(data)}")
        self.data, self.path, self.src = data, path, src
        self.used: set[str] = set()

    def key(self, name: str) -> str:
        return f"{self.path}.{name}" if self.path else name

    def err(self, name: str, problem: str) -> SceneError:
        return SceneError(self.src, self.key(name), problem)

    def has(self, name: str) -> bool:
        return name in self.data

    def raw(self, name: str, default: Any = None) -> Any:
        self.used.add(name)
        return self.data.get(name, default)

    def number(self, name: str, default: float | None = None, *, gt: float | None = None,
               ge: float | None = None, le: float | None = None) -> float:
        self.used.add(name)
        if name not in self.data:
            if default is None:
                raise self.err(name, "missing (a number is required)")
            return float(default)
        v = self.data[name]
        if isinstance(v, bool) or not isinstance(v, (int, float)):
            raise self.err(name, f"must be a number, got {_show(v)}")
        v = float(v)
        if not math.isfinite(v):
            raise self.err(name, f"must be a finite number, got {v}")
        if gt is not None and not v > gt:
            raise self.err(name, f"must be > {gt:g}, got {v:g}")
        if ge is not None and not v >= ge:
            raise self.err(name, f"must be >= {ge:g}, got {v:g}")
        if le is not None and not v <= le:
            raise self.err(name, f"must be <= {le:g}, got {v:g}")
        return v

    def integer(self, name: str, default: int | None = None, *, ge: int | None = None, le: int | None = None) -> int:
        self.used.add(name)
        if name not in self.data:
            if default is None:
                raise self.err(name, "missing (an integer is required)")
            return int(default)
        v = self.data[name]
        if isinstance(v, float) and v.is_integer():
            v = int(v)
        if isinstance(v, bool) or not isinstance(v, int):
            raise self.err(name, f"must be an integer, got {_show(v)}")
        if ge is not None and v < ge:
            raise self.err(name, f"must be >= {ge}, got {v}")
        if le is not None and v > le:
            raise self.err(name, f"must be <= {le}, got {v}")
        return v

    def boolean(self, name: str, default: bool) -> bool:
        self.used.add(name)
        v = self.data.get(name, default)
        if not isinstance(v, bool):
            raise self.err(name, f"must be true or false, got {_show(v)}")
        return v

    def string(self, name: str, default: str | None = None, *, choices: tuple[str, ...] | None = None) -> str:
        self.used.add(name)
        if name not in self.data:
            if default is None:
                raise self.err(name, "missing (a string is required)")
            return default
        v = self.data[name]
        if not isinstance(v, str):
            raise self.err(name, f"must be a string, got {_show(v)}")
        if choices is not None and v not in choices:
            raise self.err(name, f"must be one of {', '.join(repr(c) for c in choices)}, got {v!r}")
        return v

    def vector(self, name: str, sizes: tuple[int, ...], default: Any = None) -> tuple[float, ...]:
        self.used.add(name)
        if name not in self.data:
            if default is None:
                raise self.err(name, f"missing (must be {_sizes(sizes)} numbers)")
            return tuple(default)
        v = self.data[name]
        if not isinstance(v, list) or len(v) not in sizes:
            raise self.err(name, f"must be {_sizes(sizes)} numbers, got {_show(v)}")
        for x in v:
            if isinstance(x, bool) or not isinstance(x, (int, float)):
                raise self.err(name, f"must be {_sizes(sizes)} numbers, got {_show(x)}")
            if not math.isfinite(float(x)):
                raise self.err(name, f"must be finite numbers, got {x}")
            if abs(float(x)) > MAX_COORDINATE:
                raise self.err(name, f"must be numbers within +-{MAX_COORDINATE:g}, got {x:g}")
        return tuple(float(x) for x in v)

    def table(self, name: str) -> "_Table | None":
        self.used.add(name)
        if name not in self.data:
            return None
        return _Table(self.data[name], self.key(name), self.src)

    def finish(self, allowed_extra: tuple[str, ...] = ()) -> None:
        """Raise on the first key that was never read: a typo must not pass silently."""
        for k in self.data:
            if k not in self.used and k not in allowed_extra:
                known = sorted(self.used | set(allowed_extra))
                raise self.err(k, f"unknown key (known here: {', '.join(known)})")


def _sizes(sizes: tuple[int, ...]) -> str:
    return " or ".join(str(s) for s in sizes)


def _show(v: Any) -> str:
    if isinstance(v, str):
        return f'"{v}"'
    if isinstance(v, dict):
        return "a table"
    if isinstance(v, list):
        return f"a list of {len(v)}" if len(v) > 4 else repr(v)
    return repr(v)


# --------------------------------------------------------------------------------------
# building the scene
# --------------------------------------------------------------------------------------

_CONTROLLER_FIELDS = {f.name: f for f in fields(ControllerParams)}
_ROBOT_FIELDS = tuple(f.name for f in fields(RobotParams) if f.name != "kind")


def _controller_params(t: _Table, base: ControllerParams) -> ControllerParams:
    """Read every controller key present in ``t`` over ``base``."""
    values: dict[str, Any] = {}
    t.used.update(_CONTROLLER_FIELDS)  # all allowed here: an unknown-key error then lists them all
    for name, f in _CONTROLLER_FIELDS.items():
        if not t.has(name):
            continue
        default = getattr(base, name)
        if name == "neighbor_policy":
            values[name] = t.string(name, choices=NEIGHBOR_POLICIES)
        elif name == "estimate_model":
            values[name] = t.string(name, choices=ESTIMATE_MODELS)
        elif name == "solver":
            values[name] = t.string(name, choices=SOLVERS)
        elif name == "neighbor_velocity":
            values[name] = t.string(name, choices=NEIGHBOR_VELOCITY_MODES)
        elif name == "inside_reach":
            values[name] = t.string(name, choices=INSIDE_REACH_MODES)
        elif isinstance(default, int):
            values[name] = t.integer(name, ge=0, le=1000 if name == "max_neighbors" else None)
        else:
            values[name] = t.number(name)
    return replace(base, **values)


def _check_controller(c: ControllerParams, src: str, path: str) -> None:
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
                 "diffdrive_accel_limit", "holonomic_accel_limit", "speed_limit", "goal_damping", "recovery_gain"):
        if getattr(c, name) < 0:
            raise bad(name, f"must be >= 0, got {getattr(c, name):g}")
    for name in ("input_limit", "goal_radius", "cooperation_gain", "guard_factor", "weight_input", "weight_clf",
                 "weight_safe_set", "weight_pair", "clf_linear_cost", "deadlock_time", "deadlock_speed",
                 "recovery_weight"):
        if getattr(c, name) <= 0:
            raise bad(name, f"must be > 0, got {getattr(c, name):g}")
    if c.max_neighbors < 1:
        raise bad("max_neighbors", f"must be >= 1, got {c.max_neighbors}")


def _safe_set(t: _Table | None) -> EllipseSet | BoxSet | None:
    if t is None:
        return None
    kinds = [k for k in ("ellipse", "box") if t.has(k)]
    if len(kinds) != 1:
        raise SceneError(t.src, t.path, "must hold exactly one of ellipse = {...} or box = {...}") if not t.data else \
            t.err(next(iter(t.data)), "must be exactly one of ellipse = {center, semi_axes, angle} or box = {lo, hi}")
    sub = t.table(kinds[0])
    assert sub is not None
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


def safe_set_value(s: EllipseSet | BoxSet | None, p: np.ndarray) -> float:
    """h_S at point p (<= 0 inside); the max over faces for a box."""
    if s is None:
        return -math.inf
    p = np.asarray(p, dtype=float)
    if isinstance(s, EllipseSet):
        c, (a, b), th = np.asarray(s.center), s.semi_axes, s.angle
        d = p - c
        ct, st = math.cos(th), math.sin(th)
        u = ct * d[0] + st * d[1]
        w = -st * d[0] + ct * d[1]
        return (u / a) ** 2 + (w / b) ** 2 - 1.0
    lo, hi = np.asarray(s.lo), np.asarray(s.hi)
    return float(np.max(np.concatenate([p - hi, lo - p])))


def _robot(kind: str, overrides: dict, src: str, path: str) -> RobotParams:
    t = _Table(overrides, path, src)
    values = {}
    for name in _ROBOT_FIELDS:
        if t.has(name):
            values[name] = t.number(name, gt=0.0) if name in ("radius", "mass", "kv") else t.number(name, ge=0.0)
    t.finish(allowed_extra=_ROBOT_FIELDS)
    try:
        return default_params(kind, **values)
    except ValueError as exc:
        raise SceneError(src, path, str(exc)) from None


def _generate_fleet(ft: _Table, seed: int, controller: ControllerParams) -> list[dict]:
    """Expand a ``[fleet]`` generator into ``[[agents]]`` tables (deterministic in ``seed``)."""
    layout = ft.string("layout", choices=LAYOUTS)
    count = ft.integer("count", ge=1, le=100_000)
    robot = ft.string("robot", HOLONOMIC, choices=ROBOT_KINDS + ("mixed",))
    rng = np.random.default_rng(np.random.SeedSequence([seed, 7919]))
    jitter = ft.number("jitter", 0.0, ge=0.0)
    if layout == "antipodal":
        radius = ft.number("radius", gt=0.0)
        angles = 2 * np.pi * np.arange(count) / count
        starts = radius * np.stack([np.cos(angles), np.sin(angles)], axis=1)
        starts = starts + rng.uniform(-jitter, jitter, size=starts.shape) if jitter > 0 else starts
        # The antipodal agent's start is the goal (even counts); odd counts mirror through the centre.
        goals = np.roll(starts, count // 2, axis=0) if count % 2 == 0 else -starts
    else:
        lo = np.array(ft.vector("lo", (2,)))
        hi = np.array(ft.vector("hi", (2,)))
        if not np.all(hi > lo):
            raise ft.err("hi", f"must be above lo in both coordinates, got lo={lo.tolist()} hi={hi.tolist()}")
        spacing = ft.number("min_spacing", gt=0.0)
        starts = _random_points(rng, count, lo, hi, spacing, ft, "min_spacing")
        goals = _random_points(rng, count, lo, hi, spacing, ft, "min_spacing")
    noncoop = ft.integer("noncooperative", 0, ge=0, le=count)
    uncontrolled = ft.integer("uncontrolled", 0, ge=0, le=count)
    ellipse = ft.table("safe_ellipse")
    minor = major_margin = None
    center = None
    if ellipse is not None:
        minor = ellipse.number("semi_minor", gt=0.0)
        major_margin = ellipse.number("major_margin", 1.0, ge=0.0)
        center = ellipse.vector("center", (2,), default=(math.nan, math.nan))
        ellipse.finish()
    params = ft.raw("robot_params", {})
    ft.finish()
    # Which agents carry the flags: spread over the fleet (deterministic, seed-dependent).
    order = rng.permutation(count)
    noncoop_set = set(order[:noncoop].tolist())
    uncontrolled_set = set(order[noncoop:noncoop + uncontrolled].tolist()) if noncoop + uncontrolled <= count else \
        set(order[-uncontrolled:].tolist())
    agents = []
    for i in range(count):
        kind = robot if robot != "mixed" else (HOLONOMIC if i % 2 == 0 else DIFFDRIVE)
        s, g = starts[i], goals[i]
        yaw = math.atan2(g[1] - s[1], g[0] - s[0])
        a: dict[str, Any] = {"robot": kind, "start": [float(s[0]), float(s[1]), yaw], "goal": [float(g[0]), float(g[1])]}
        if params:
            a["robot_params"] = copy.deepcopy(params)
        if i in noncoop_set:
            a["cooperative"] = False
        if i in uncontrolled_set:
            a["avoids_agents"] = False
        if minor is not None:
            c = (s + g) / 2 if math.isnan(center[0]) else np.array(center)
            axis = g - s
            ang = math.atan2(axis[1], axis[0]) if np.linalg.norm(axis) > 0 else 0.0
            u = np.array([math.cos(ang), math.sin(ang)])
            half = max(abs(float(np.dot(s - c, u))), abs(float(np.dot(g - c, u))))
            a["safe_set"] = {"ellipse": {"center": [float(c[0]), float(c[1])],
                                         "semi_axes": [half + major_margin, minor], "angle": ang}}
        agents.append(a)
    return agents


def _random_points(rng, count, lo, hi, spacing, ft: _Table, key: str) -> np.ndarray:
    """Rejection sampling with a minimum spacing; a clear error when the box is too small.

    Accepted points are kept in a grid of cells ``spacing`` wide, so each candidate is
    checked against the 3 x 3 cells around it only (the same decisions as checking every
    accepted point, in O(count) instead of O(count^2))."""
    area = float(np.prod(hi - lo))
    # Random sequential packing of discs jams near 55 % coverage: beyond that, do not try.
    padded = float(np.prod(hi - lo + spacing))
    if count * math.pi * spacing**2 / 4 > 0.55 * padded:
        raise ft.err(key, f"cannot place {count} points {spacing:g} m apart in a {area:g} m^2 box: "
                          f"enlarge lo/hi or lower count")
    pts = np.empty((count, 2))
    cells: dict[tuple[int, int], list[int]] = {}
    s2 = spacing**2
    n = 0
    tries = 0
    while n < count:
        batch = rng.uniform(lo, hi, size=(max(64, count), 2))
        keys = np.floor((batch - lo) / spacing).astype(np.int64)
        for p, (cx, cy) in zip(batch, keys.tolist()):
            ok = True
            for dx in (-1, 0, 1):
                for dy in (-1, 0, 1):
                    for idx in cells.get((cx + dx, cy + dy), ()):
                        q = pts[idx]
                        if (q[0] - p[0]) ** 2 + (q[1] - p[1]) ** 2 < s2:
                            ok = False
                            break
                    if not ok:
                        break
                if not ok:
                    break
            if ok:
                pts[n] = p
                cells.setdefault((cx, cy), []).append(n)
                n += 1
                if n == count:
                    break
        tries += 1
        if tries > 200 or (tries > 20 and count > 1000):
            raise ft.err(key, f"cannot place {count} points {spacing:g} m apart in a {area:g} m^2 box: "
                              f"enlarge lo/hi or lower count")
    return pts


def build_scene(data: dict, src: str = "<dict>", text: str = "") -> Scene:
    """Validate a parsed scene table into a :class:`Scene`."""
    top = _Table(data, "", src)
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
    if duration / control_dt > 5e6:
        raise top.err("duration", f"{duration:g} s at control_dt {control_dt:g} s is over 5 million steps")
    engine = top.string("engine", "mujoco", choices=ENGINES)
    top.string("description", "")

    ct = top.table("controller") or _Table({}, "controller", src)
    base = _controller_params(ct, ControllerParams())
    ct.finish()
    _check_controller(base, src, "controller")

    robots_t = top.table("robots")
    robot_defaults: dict[str, dict] = {}
    if robots_t is not None:
        for kind in ROBOT_KINDS:
            sub = robots_t.raw(kind)
            if sub is not None:
                if not isinstance(sub, dict):
                    raise robots_t.err(kind, f"must be a table of robot parameters, got {_show(sub)}")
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
            generated = _generate_fleet(_Table(f, path, src), seed + 1000 * k, base)
            agent_tables += [(f"{path}.agent[{i}]", a) for i, a in enumerate(generated)]
    if not agent_tables:
        raise SceneError(src, "agents", "the scene has no agents: add [[agents]] tables or a [fleet] generator")
    if len(agent_tables) > 100_000:
        raise SceneError(src, "agents", f"{len(agent_tables)} agents is more than the 100000 supported")

    arena_t = top.table("arena")
    faults = top.raw("faults")  # validated by faults.py
    top.finish()

    agents = []
    for idx, (path, a) in enumerate(agent_tables):
        at = _Table(a, path, src)
        kind = at.string("robot", HOLONOMIC, choices=ROBOT_KINDS)
        start = at.vector("start", (2, 3))
        goal = at.vector("goal", (2,))
        if len(start) == 2:
            start = (start[0], start[1], math.atan2(goal[1] - start[1], goal[0] - start[0]))
        rp = dict(robot_defaults.get(kind, {}))
        extra = at.raw("robot_params", {})
        if not isinstance(extra, dict):
            raise at.err("robot_params", f"must be a table, got {_show(extra)}")
        rp.update(extra)
        robot = _robot(kind, rp, src, f"{path}.robot_params")
        if robot.kind == DIFFDRIVE and robot.lookahead <= 0:
            raise SceneError(src, f"{path}.robot_params.lookahead",
                             f"must be > 0 m for a differential-drive robot, got {robot.lookahead:g}")
        safe_set = _safe_set(at.table("safe_set"))
        controller = _controller_params(at, base)
        _check_controller(controller, src, path)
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
        )
        at.finish()
        agents.append(agent)

    names = [a.name for a in agents]
    if len(set(names)) != len(names):
        dup = next(n for n in names if names.count(n) > 1)
        raise SceneError(src, "agents", f"duplicate agent name {dup!r}")

    arena = _arena(arena_t, agents, workspace)
    from .faults import parse_faults

    scene = Scene(name=name, source=src, text=text, duration=duration, seed=seed, control_dt=control_dt,
                  physics_dt=physics_dt, engine=engine, agents=tuple(agents), workspace=workspace, arena=arena,
                  faults=parse_faults(faults, src, len(agents), duration), data=data)
    check_physical_sense(scene)
    return scene


def _arena(t: _Table | None, agents: list[AgentSpec], workspace: BoxSet | None) -> tuple[float, float, float, float]:
    if t is not None:
        lo = t.vector("lo", (2,))
        hi = t.vector("hi", (2,))
        if not (hi[0] > lo[0] and hi[1] > lo[1]):
            raise t.err("hi", f"must be above lo, got lo={list(lo)} hi={list(hi)}")
        t.finish()
        return (lo[0], hi[0], lo[1], hi[1])
    if workspace is not None:
        return (workspace.lo[0], workspace.hi[0], workspace.lo[1], workspace.hi[1])
    pts = np.array([a.start[:2] for a in agents] + [a.goal for a in agents])
    lo, hi = pts.min(axis=0) - 2.0, pts.max(axis=0) + 2.0
    return (float(lo[0]), float(hi[0]), float(lo[1]), float(hi[1]))


def check_physical_sense(scene: Scene) -> None:
    """Theorem 2's preconditions and plain geometry, before anything runs."""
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
    from scipy.spatial import cKDTree

    tree = cKDTree(starts)
    reach = max(a.controller.safety_distance + 2 * a.controller.measurement_error for a in scene.agents)
    reach = max(reach, 2 * max(a.robot.radius for a in scene.agents))
    reach += 2 * max(a.robot.lookahead for a in scene.agents) + max(a.controller.tracking_margin for a in scene.agents)
    pairs = tree.query_pairs(reach, output_type="ndarray")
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
    warnings.warn(f"{scene.source}: {key}: {problem}", SceneWarning, stacklevel=3)


def _warn_unreachable_goals(scene: Scene) -> None:
    """A goal the input limits cannot reach before T: warn with the shortest possible arrival time."""
    from .robots import DIFFDRIVE as _DD, max_point_speed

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
    speed = np.where(np.array([a.robot.kind == _DD for a in ags]),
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
    from scipy.spatial import cKDTree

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
    if isinstance(scene.data.get("agents"), list) and a.index < len(scene.data["agents"]):
        return f"agents[{a.index}]"
    return a.name


def _render_toml(data: dict) -> str:
    """A readable TOML-ish rendering of a dict scene, for the recording (not re-parsed)."""
    import json

    return "# scene given as a Python dict\n" + json.dumps(data, indent=2, default=str)
