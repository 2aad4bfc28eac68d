"""What a validated scene is: frozen dataclasses, the limits a scene must stay within, and h_S.

A :class:`Scene` is the whole input of a run: timing, the engine, one fully resolved
:class:`AgentSpec` per agent (robot parameters, start, goal, safe set, controller parameters),
an optional fleet-wide workspace, the arena drawn around them, and the injected faults.
Everything is immutable; a changed scene is a new scene (``dataclasses.replace``, or load it
again with overrides).

Safe sets, with h_S(x) <= 0 inside:

* :class:`EllipseSet`: h_S(x) = (x - c)^T Q (x - c) - 1, with Q = R(theta) diag(1/a^2, 1/b^2) R(theta)^T,
  i.e. in the ellipse's own axes u = R(theta)^T (x - c): h_S = (u_1/a)^2 + (u_2/b)^2 - 1;
* :class:`BoxSet`: lo <= x <= hi, one linear barrier per face; h_S(x) = max(x - hi, lo - x).

Obstacles (``Scene.obstacles``) are the shapes of :mod:`ftcbf_mj.obstacles`; an agent's
``waypoints`` are intermediate targets of its controlled point, taken in order before its goal.

Units: metres, seconds, radians, newtons.  Option names (engines, solvers, policies, ...) are not
defined here: they live in :mod:`ftcbf_mj.options`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from ..obstacles import MAX_COORDINATE, Obstacle  # the one copy of the coordinate bound (larger ones overflow V)
from ..robots import RobotParams
from ..sensing import DEFAULT_CORRELATION_TIME, DEFAULT_DROPOUT_DURATION, DEFAULT_DROPOUT_PROBABILITY
MAX_AGENT_STEPS = 25_000_000  # agents x control steps a run may keep in memory
MAX_AGENTS = 100_000  # agents in one scene
MAX_CONTROL_STEPS = 5e6  # duration / control_dt
MAX_PUSH_N = 1e5  # N: a larger push throws a robot out of any sensible arena in one step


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


# holonomic_accel_limit = "auto" in a fleet that has rate-limited differential drives:
# without one, a holonomic robot first sensed at R_s closes at up to its top speed, faster than the
# differential drive's braking row allows, and the differential drive's QP falls back (docs/estimation.md,
# "Mixed fleets: the automatic holonomic acceleration limit").
MIXED_FLEET_HOLONOMIC_ACCEL = 3.0  # m/s^2


@dataclass(frozen=True)
class ControllerParams:
    """Controller parameters of one agent (scene ``[controller]`` defaults, per-agent overrides).

    ``preset`` names the preset the values were resolved over (:mod:`.presets`); the other
    fields are the resolved values, whatever the preset.
    """

    preset: str = "default"  # "default" or "paper" (options.CONTROLLER_PRESETS)
    fixed_time: float = 5.0  # T, s
    mu: float = 2.0  # > 1
    safety_distance: float = 0.5  # d_s, m (between robot centres)
    sensing_radius: float = 1.5  # R_s, m
    measurement_error: float = 0.2  # eps, m (bound on neighbour position error)
    velocity_error: float = 0.0  # m/s, bound on neighbour velocity estimate error
    # estimate_model (sensing.py): "uniform" in the eps-disc, "worst_case" (toward the observer),
    # "correlated" (an error drifting in the disc with correlation_time), "dropout" (uniform, and a
    # sensed neighbour goes missing with dropout_probability per period for dropout_duration on average)
    estimate_model: str = "uniform"
    correlation_time: float = DEFAULT_CORRELATION_TIME  # s, the correlated model's error decorrelates as exp(-t / correlation_time)
    dropout_probability: float = DEFAULT_DROPOUT_PROBABILITY  # per control period and sensed neighbour, the dropout model's start rate
    dropout_duration: float = DEFAULT_DROPOUT_DURATION  # s, mean length of a dropout (at least one period)
    # estimator: agent-side estimation of neighbours the pair rows read (control/estimation.py):
    # "raw" (the paper's: the latest estimate and its eps-disc) or "set_membership" (the raw disc
    # intersected with the previous set grown by the neighbour's possible displacement; speed bound
    # = the neighbour's top speed times 1 + estimate_speed_margin)
    estimator: str = "set_membership"
    # move each set by the neighbour's measured displacement (its latest velocity estimate times dt,
    # assumption 5 of docs/estimation.md) instead of growing it by the speed bound alone: sets of a few
    # per cent of eps that move smoothly with the neighbour (docs/estimation.md, "Displacement")
    estimate_displacement: bool = True
    estimate_speed_margin: float = 0.1
    # row_reachability (control/reachability.py): "floor" raises a pair row the rate box cannot meet
    # to "brake as hard as the box allows" when that costs at most reach_budget x eps of the reach,
    # and a failed QP falls back pairs first (least pair-row violation, then the goal); "none": neither
    row_reachability: str = "floor"
    reach_budget: float = 0.5  # fraction of eps a floor-lifted row may give up (the kept guarantee: d_s' - budget eps)
    velocity_filter: float = 0.03  # s, time constant of the velocity estimate low-pass filter (0: raw)
    # neighbor_velocity "worst": pair rows hold for both the filtered and the latest (unfiltered)
    # velocity estimate, so the filter's lag cannot hide a neighbour that just accelerated;
    # "filtered": the filtered one only (control/, "Neighbour velocity")
    neighbor_velocity: str = "worst"
    # inside_reach: inside the robust reach (h~_ij > 0, where Lemma 5 no longer applies) "robust"
    # replaces row (11e) by two cone rows that keep the true distance from shrinking for every
    # neighbour position in the eps-disc and push it back out at recovery_gain * depth;
    # "paper": row (11e) as printed (control/, "Inside the reach")
    inside_reach: str = "robust"
    # pair_braking: pairs of avoiding agents of which one brakes harder and is faster.  "asymmetric":
    # the stronger one counts the pair's braking as a_j + a_j^2 / a_i and never drops the weaker one,
    # whose rows read the stronger one's latest velocity alone; "symmetric": a_i + min(a_i, a_j) and
    # the filter for every pair, the rule before (control/pair_kernel.py)
    pair_braking: str = "asymmetric"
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
    # clf_normalization: the coefficient of delta_1 in row (11c). "paper": V, so the cost's pull on
    # the speed fades like 1/d far from the goal; "capped": min(V, L |grad V| / 2) with
    # L = 2 sqrt(w_1 / w_u), the same row (a positive rescaling of delta_1) whose pull stays at its
    # peak beyond L (control/rows.py, "Far goals"; docs/liveness.md)
    clf_normalization: str = "capped"
    slack_max: float = 0.0  # upper bound of delta_2 and delta_j, 1/s; 0 = 0.5 / control_dt
    # slack_bounds: "discrete" delta_2, delta_j in [0, slack_max]; "nonnegative" [0, inf); "free" (-inf, inf)
    # as printed (control/rows.py, "Slack bounds")
    slack_bounds: str = "discrete"
    safe_set_tightening: bool = True  # the ellipse row (11d) keeps its second-order term (control/rows.py)
    surprise_margin: bool = True  # the reach grows by a non-avoiding neighbour's one-period surprise (control/reach.py)
    tracking_margin: float = 0.0  # m, added to d_s between controlled points (MuJoCo tracking error)
    # Acceleration-aware input rows (see control/, "Acceleration-aware rows"):
    diffdrive_accel_limit: float = 2.5  # m/s^2, per-wheel rim acceleration per control step (0: off)
    # m/s^2, per-component change of u per control step (0: off, the default); "auto": MIXED_FLEET_HOLONOMIC_ACCEL
    # in a fleet with rate-limited differential drives, else 0 (resolved by the reader: resolve_auto_accel)
    holonomic_accel_limit: float | str = 0.0
    speed_limit: float = 0.0  # m/s, cap on the controlled point's speed; 0: automatic (stop within R_s)
    goal_damping: float = 30.0  # weight (x weight_input) pulling rate-limited agents to a stoppable goal velocity
    max_neighbors: int = 24  # pair-row slots per agent
    solver: str = "batched"  # the compiled exact active set; "osqp" is the per-agent reference (docs/performance.md)
    deadlock_time: float = 0.5  # s of stalling before an agent counts as deadlocked
    deadlock_speed: float = 0.05  # m/s, "stalled" threshold
    deadlock_bias: float = 0.5  # strength of the right-hand cost bias while deadlocked (0 disables)
    # Stall by progress (control/deadlock.py): an agent away from its goal is stalled when over the
    # last stall_window s its distance to go fell by less than stall_fraction of the lesser of that
    # distance and what it could drive in the window at its top speed; it sees an agent that
    # oscillates as well as one that stands still. "speed": the old rule (deadlock_speed for
    # deadlock_time), which an oscillating agent never meets.
    stall_detector: str = "progress"
    stall_window: float = 1.0  # s
    stall_fraction: float = 0.1
    # Jam resolution (control/deadlock.py, cost only): a bias episode starts on a stall with a
    # neighbour in sight and ends on arrival, progress or no neighbour; the right-hand bias grows as
    # deadlock_bias (1 + deadlock_growth t) up to deadlock_bias_max over the episode.
    deadlock_growth: float = 1.0  # 1/s
    deadlock_bias_max: float = 3.0
    # an episode lasts at most this long (s, 0: no limit); one that times out still stalled turns the
    # next episode's bias to the other side (a wall on the right)
    deadlock_episode_max: float = 4.0
    # Anticipation (cost only, before any stall): deadlock_anticipation x the goal pull x the
    # proximity of the sensed neighbours ahead (1 at the reach, 0 at R_s), faded within R_s of the
    # goal, so agents converging on a point pass on the same side (a roundabout convention).
    deadlock_anticipation: float = 0.5  # agents without rate rows
    # rate-limited agents (differential drive, or holonomic_accel_limit > 0), counting only the
    # neighbours that move (estimated speed >= 4 deadlock_speed): a circle of drives turns as a
    # roundabout instead of standing at the centre (docs/liveness.md, section 11)
    deadlock_anticipation_rate_limited: float = 0.5
    # Yielding (control/yielding.py): an agent parked at its goal moves its target off a sensed
    # neighbour's path, to yield_margin (m) beyond the pair's robust reach from that neighbour (0: off)
    yield_margin: float = 0.4  # docs/liveness.md, sections 7 and 15 (on by default since session 18)
    # the fastest the yielding target moves (m/s): a parked robot steps aside at this pace, so a
    # rate-limited neighbour's pair row can follow it (docs/liveness.md, section 15)
    yield_speed: float = 0.5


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
    # intermediate targets of the controlled point, taken in order before ``goal`` (route "auto":
    # the planned ones); the CLF tracks the current one (README "Waypoints")
    waypoints: tuple[tuple[float, float], ...] = ()
    route: str = "straight"  # options.ROUTES


@dataclass(frozen=True)
class FaultSpec:
    """One ``[[faults]]`` table: ``kind`` acts on ``agent`` while start <= t < end (s).

    The kind's own field is set, the others keep their defaults: ``neighbor`` (dropout; None:
    every neighbour), ``steps`` (delay, control steps), ``limit`` (saturate, m/s), ``gain``
    (dead, in [0, 1]), ``force`` (push, N).  What each kind does: :mod:`ftcbf_mj.faults`.
    """

    kind: str
    agent: int
    start: float
    end: float
    neighbor: int | None = None
    steps: int = 0
    limit: float = 0.0
    gain: float = 0.0
    force: tuple[float, float] = (0.0, 0.0)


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
    faults: tuple[FaultSpec, ...] = ()
    obstacles: tuple[Obstacle, ...] = ()  # static [[obstacles]] (ftcbf_mj.obstacles shapes)
    data: dict = field(repr=False, compare=False, default_factory=dict)  # the raw (overridden) table

    @property
    def n_agents(self) -> int:
        return len(self.agents)

    def slack_max(self, c: ControllerParams) -> float:
        """The bound on the slacks delta_2, delta_j: ``c.slack_max``, or 0.5 / control_dt when it is 0."""
        return c.slack_max if c.slack_max > 0 else 0.5 / self.control_dt


def safe_set_value(s: EllipseSet | BoxSet | None, p: np.ndarray) -> float:
    """h_S at point p (<= 0 inside); the max over faces for a box; -inf without a set."""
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
