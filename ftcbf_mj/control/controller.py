"""The distributed controller: every agent's QP (11), assembled for the whole fleet at once.

Each agent's QP uses only that agent's own state and its estimates of its
neighbours (:class:`~ftcbf_mj.sensing.Observations`); rows are assembled with
vectorised numpy for all agents, then solved per agent (OSQP, the reference) or
all at once (the batched exact solver).  Pure numpy: no MuJoCo, no Rerun.

Row layout of every agent (slots; unused ones are padding):

    [0:4]    input limits (11b): a box (holonomic) or the 4 wheel-speed rows (diffdrive)
    [4]      fixed-time CLF (11c), slack delta_1 (free), linear cost q
    [...]    safe set (11d): 1 row for an ellipse or 4 for a box, slack delta_2 in [0, slack_max]
    [...]    workspace box (4 rows), if the scene has one
    [...]    user barriers (one row each)
    [...]    robust pair rows (11e) of the constrained neighbours, slack delta_j in [0, slack_max]

Acceleration-aware rows (this project's addition; the paper's agents are single
integrators).  A real robot cannot change its velocity in one control period: the
default differential-drive robot accelerates at about 3 m/s^2 (torque limit), so a
command that jumps is not what the point does, and the barrier's guarantee is about
the command.  For agents with an acceleration limit ``a`` (ControllerParams
``diffdrive_accel_limit``, default 2.5 m/s^2 at the wheel rim; ``holonomic_accel_limit``,
default off):

* rate rows: each wheel's speed target may change by at most ``a dt / r`` per period
  (diffdrive), or each component of u by ``a dt`` (holonomic).  Both are boxes in the
  same coordinates as the wheel-limit / input-limit box, so their intersection is
  again 4 rows ``A_u v <= b_u`` in slots [0:4] (no extra slots).  The box is centred on
  the previous command (clipped into the limits), so it is never empty;
* a speed cap (``speed_limit``; 0 = automatic): the largest speed from which two such
  agents meeting head-on, first sensed at R_s, can both brake before their reach;
* braking pair rows: the upper bound of each pair row's slack becomes
  ``min(slack_max, 2 |r| s_brake(g) / (|r|^2 - D^2))`` with g = |r| - D the estimated
  gap and ``s_brake(g) = a_p (sqrt(dt^2 + 2 g / a_p) - dt)`` the closing speed from
  which the pair can still stop within g (a_p = a_i + min(a_i, a_j), the isotropic
  braking capabilities of the two agents).  The row then says "closing speed <=
  s_brake(gap)", a class-K function the robot can follow, instead of a near-step one
  that it cannot.

Inside the reach (this project's addition).  Lemma 5 protects the true distance only
while h~_ij <= 0.  Once a pair is inside its robust reach (after a fallback, a fault, an
uncontrolled neighbour, or routinely when the true distance is under d_s + 2 eps), row
(11e) with delta_j >= 0 only stops the *estimate* x^_j from coming closer; with a fresh
estimate error every step the true distance then ratchets down (measured: stress seeds 7
and 589 lost 0.11 m that way, 4819 next to a saturated robot 0.11 m, 673 and 840 never
left the reach).  So with ``inside_reach = "robust"`` (the default) that row is replaced
by two cone rows: against a neighbour that does not avoid, anywhere inside the reach
(nobody else acts on the pair); against one that avoids, once the estimate is inside
D - eps (d_s plus the offsets), where the partner's row has evidently not been enough
(a fault may have disabled it).  The directions from the
neighbour's possible true positions (the eps-disc around x^_j) to x_i lie within
+-beta of the estimate's direction, sin beta = eps / |r^| (capped at 75 degrees); for
both edge directions u_+-,

    u . v_i >= max(u . v^_j, u . v^_j,latest) + eps_v + s_rec - sigma,   0 <= sigma <= s_rec,

so, for every neighbour position the estimate allows, the true separation speed is at
least s_rec - sigma >= 0: the true distance cannot shrink.  The hard part (sigma =
s_rec) asks only that the agent keep up with the neighbour's velocity.  s_rec = min(
``recovery_gain`` (D - |r^|), 0.5 v_max) pushes the pair back out; falling short of it
costs ``recovery_weight`` sigma^2 / 2.  Such a pair takes two pair slots.

Cost.  Cone rows wherever a pair of avoiders is inside the reach (eps = 0.2: a fresh
estimate error every period moves the cone faster than a torque-limited robot follows)
made ``diffdrive_100``'s last robot arrive at 28.5 s instead of 16.4 s (T = 25) and the
differential-drive paper scene fall back 1934 times in 35 000 QPs instead of 1072; with
the D - eps trigger for avoiding neighbours they arrive by 17.5 s and fall back 1057
times.  The printed row between two avoiders everywhere failed next to a robot whose
command a fault saturated (stress seed 4819) or that a dropout blinded (1567): its
partner's row is then the only one acting.  A recovery weight of 1000 instead of 100
overrode the safe-set row on the differential-drive paper scene (19 exit steps).

Surprise margin.  A row built at t_k cannot foresee what a neighbour does within the
period.  Against a neighbour that does not avoid, the reach D_ij grows by
``surprise_margin``: min(2 v_max, a dt) dt, the most it can close beyond the forecast
(0.28 m for a holonomic robot in the paper's 10 m/s box, top speed 14.1 m/s, with
dt = 0.01 s: its 3000 N actuators change its velocity within one period; 0.3 mm for a
rate-limited differential drive).  A
rammer at 10 m/s from 0.62 m (start spacing just over d_s + 2 eps) brought its avoider to
0.488 m without it, 0.503 m with it (d_s = 0.5).

Neighbour velocity.  With ``neighbor_velocity = "worst"`` (default) every pair row holds for both
the filtered velocity estimate and the latest unfiltered one (the larger closing speed
of the two): the filter (time constant tau) lags an accelerating neighbour by about
a tau, which let an uncontrolled robot that accelerated from rest close 0.25 m on its
avoider before the estimate caught up (stress seed 954).

Discrete time: the paper's slacks are free; here delta_2 and delta_j are bounded below
by 0 and above by ``slack_max`` (default 0.5 / control_dt, since the two rows of a pair
add).  Without the lower bound a noisy h~ > 0 relaxes the row through delta < 0 and
agents collide (measured, see docs).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Sequence

import numpy as np

from ..robots import (
    DIFFDRIVE,
    box_rows,
    max_point_speed,
    point_velocity_to_unicycle,
    unicycle_to_wheels,
    wheel_limit_rows,
)
from ..sensing import MODEL_CODES, Observations
from . import sets
from .barriers import Barrier, GoalSet
from .cooperation import POLICY_CODES, constrained_mask, guard_distance, robustly_cooperative
from .solvers import make_solver
from .solvers.problem import (
    ROW_CLF,
    ROW_INPUT,
    ROW_PAIR,
    ROW_SAFE_SET,
    ROW_USER,
    STATUS_SOLVED,
    QPBatch,
    QPSolution,
)

N_INPUT_ROWS = 4
BETA_MAX = np.deg2rad(75.0)  # cone half-width cap when the estimate is within ~eps of the agent
RECOVERY_SPEED_FRACTION = 0.5  # recovery asks at most this fraction of the agent's top speed


@dataclass
class FleetParams:
    """Per-agent controller and robot parameters as (N,) arrays, built once per run."""

    n: int
    control_dt: float
    is_diffdrive: np.ndarray
    lookahead: np.ndarray
    wheel_radius: np.ndarray
    track_width: np.ndarray
    max_wheel_speed: np.ndarray
    input_limit: np.ndarray
    max_speed: np.ndarray  # largest controlled-point speed (guard distances)
    goal: np.ndarray  # (N, 2) goal of the controlled point
    goal_radius: np.ndarray
    gains: sets.FixedTimeGains
    has_ellipse: np.ndarray
    ellipse_center: np.ndarray
    ellipse_Q: np.ndarray
    ellipse_lambda_max: np.ndarray  # largest eigenvalue of Q, 1/m^2
    has_box: np.ndarray
    box_lo: np.ndarray
    box_hi: np.ndarray
    workspace: tuple[np.ndarray, np.ndarray] | None
    safety_distance: np.ndarray
    measurement_error: np.ndarray
    sensing_radius: np.ndarray
    velocity_error: np.ndarray
    estimate_model: np.ndarray
    velocity_filter: np.ndarray
    tracking_margin: np.ndarray
    w_input: np.ndarray
    w_clf: np.ndarray
    w_safe: np.ndarray
    w_pair: np.ndarray
    w_smooth: np.ndarray
    q: np.ndarray
    slack_max: np.ndarray
    policy: np.ndarray
    coop_gain: np.ndarray
    guard_factor: np.ndarray
    max_neighbors: np.ndarray
    avoids: np.ndarray
    cooperative_flag: np.ndarray
    deadlock_time: np.ndarray
    deadlock_speed: np.ndarray
    deadlock_bias: np.ndarray
    barriers: tuple[Barrier, ...] = ()
    goal_sets: dict[int, GoalSet] = field(default_factory=dict)
    nominal_velocity: np.ndarray | None = None  # (N, 2) optional: cost pulls v toward it
    accel_limit: np.ndarray | None = None  # (N,) m/s^2 rate rows (wheel rim / u component), 0 = none
    speed_cap: np.ndarray | None = None  # (N,) m/s cap on the controlled point's speed, inf = none
    brake_accel: np.ndarray | None = None  # (N,) m/s^2 isotropic braking capability, inf = unlimited
    goal_damping: np.ndarray | None = None  # (N,) weight of the damped goal approach, in units of w_u
    worst_velocity: np.ndarray | None = None  # (N,) bool: pair rows hold for the latest velocity too
    inside_robust: np.ndarray | None = None  # (N,) bool: cone rows replace (11e) inside the reach
    recovery_gain: np.ndarray | None = None  # (N,) 1/s
    surprise: np.ndarray | None = None  # (N,) m: one period's unforeseeable closing by this agent (0 if it avoids)
    recovery_weight: np.ndarray | None = None  # (N,)

    @classmethod
    def from_scene(cls, scene, barriers: Sequence[Barrier] = (), goal_sets: Sequence[GoalSet] = ()) -> "FleetParams":
        from ..scene import BoxSet, EllipseSet

        ags = scene.agents
        n = len(ags)
        c = [a.controller for a in ags]

        def arr(get, dtype=float):
            return np.array([get(a) for a in ags], dtype=dtype)

        is_dd = arr(lambda a: a.robot.kind == DIFFDRIVE, bool)
        has_ell = arr(lambda a: isinstance(a.safe_set, EllipseSet), bool)
        has_box = arr(lambda a: isinstance(a.safe_set, BoxSet), bool)
        ell_c = np.array([a.safe_set.center if isinstance(a.safe_set, EllipseSet) else (0.0, 0.0) for a in ags])
        ell_ax = np.array([a.safe_set.semi_axes if isinstance(a.safe_set, EllipseSet) else (1.0, 1.0) for a in ags])
        ell_an = np.array([a.safe_set.angle if isinstance(a.safe_set, EllipseSet) else 0.0 for a in ags])
        box_lo = np.array([a.safe_set.lo if isinstance(a.safe_set, BoxSet) else (-np.inf, -np.inf) for a in ags])
        box_hi = np.array([a.safe_set.hi if isinstance(a.safe_set, BoxSet) else (np.inf, np.inf) for a in ags])
        ws = None
        if scene.workspace is not None:
            ws = (np.array(scene.workspace.lo, dtype=float), np.array(scene.workspace.hi, dtype=float))
        for b in barriers:
            if b.agents is not None and any(not 0 <= i < n for i in b.agents):
                raise ValueError(f"barrier {b.name!r}: agent index out of range 0..{n - 1}")
        gs = {}
        for g in goal_sets:
            if not 0 <= g.agent < n:
                raise ValueError(f"goal set {g.name!r}: agent index {g.agent} out of range 0..{n - 1}")
            gs[g.agent] = g
        accel, cap, brake, vmax = acceleration_params(scene)
        return cls(
            n=n,
            control_dt=scene.control_dt,
            is_diffdrive=is_dd,
            lookahead=arr(lambda a: a.robot.lookahead),
            wheel_radius=arr(lambda a: a.robot.wheel_radius),
            track_width=arr(lambda a: a.robot.track_width),
            max_wheel_speed=arr(lambda a: a.robot.max_wheel_speed),
            input_limit=arr(lambda a: a.controller.input_limit),
            max_speed=vmax,
            goal=arr(lambda a: a.goal),
            goal_radius=arr(lambda a: a.controller.goal_radius),
            gains=sets.fixed_time_gains(arr(lambda a: a.controller.fixed_time), arr(lambda a: a.controller.mu)),
            has_ellipse=has_ell,
            ellipse_center=ell_c,
            ellipse_Q=sets.ellipse_matrix(ell_ax, ell_an),
            ellipse_lambda_max=1.0 / np.min(ell_ax, axis=1) ** 2,
            has_box=has_box,
            box_lo=box_lo,
            box_hi=box_hi,
            workspace=ws,
            safety_distance=np.array([x.safety_distance for x in c]),
            measurement_error=np.array([x.measurement_error for x in c]),
            sensing_radius=np.array([x.sensing_radius for x in c]),
            velocity_error=np.array([x.velocity_error for x in c]),
            estimate_model=np.array([MODEL_CODES[x.estimate_model] for x in c]),
            velocity_filter=np.array([x.velocity_filter for x in c]),
            tracking_margin=np.array([x.tracking_margin for x in c]),
            w_input=np.array([x.weight_input for x in c]),
            w_clf=np.array([x.weight_clf for x in c]),
            w_safe=np.array([x.weight_safe_set for x in c]),
            w_pair=np.array([x.weight_pair for x in c]),
            w_smooth=np.array([x.weight_smoothing for x in c]),
            q=np.array([x.clf_linear_cost for x in c]),
            slack_max=np.array([scene.slack_max(x) for x in c]),
            policy=np.array([POLICY_CODES[x.neighbor_policy] for x in c]),
            coop_gain=np.array([x.cooperation_gain for x in c]),
            guard_factor=np.array([x.guard_factor for x in c]),
            max_neighbors=np.array([x.max_neighbors for x in c], dtype=np.int64),
            avoids=arr(lambda a: a.avoids_agents, bool),
            cooperative_flag=arr(lambda a: a.cooperative, bool),
            deadlock_time=np.array([x.deadlock_time for x in c]),
            deadlock_speed=np.array([x.deadlock_speed for x in c]),
            deadlock_bias=np.array([x.deadlock_bias for x in c]),
            barriers=tuple(barriers),
            goal_sets=gs,
            accel_limit=accel,
            speed_cap=cap,
            brake_accel=brake,
            goal_damping=np.array([x.goal_damping for x in c]),
            worst_velocity=np.array([x.neighbor_velocity == "worst" for x in c]),
            inside_robust=np.array([x.inside_reach == "robust" for x in c]),
            recovery_gain=np.array([x.recovery_gain for x in c]),
            surprise=surprise_margin(scene, accel, vmax),
            recovery_weight=np.array([x.recovery_weight for x in c]),
        )

    # -- row layout ------------------------------------------------------------------
    @property
    def n_safe_slots(self) -> int:
        return 4 if np.any(self.has_box) else (1 if np.any(self.has_ellipse) else 0)

    @property
    def n_workspace_slots(self) -> int:
        return 4 if self.workspace is not None else 0

    @property
    def pair_base(self) -> int:
        return N_INPUT_ROWS + 1 + self.n_safe_slots + self.n_workspace_slots + len(self.barriers)

    @property
    def n_slots(self) -> int:
        return self.pair_base + int(np.max(self.max_neighbors))

    def pair_reach(self, i: np.ndarray, j: np.ndarray) -> np.ndarray:
        """Robust reach D_ij between controlled points, from i's parameters:
        d_s + eps + l_i + l_j + tracking margin (Lemma 5 plus the diffeomorphism offsets),
        plus j's one-period surprise when j does not avoid (``surprise_margin``)."""
        d = (self.safety_distance[i] + self.measurement_error[i] + self.lookahead[i] + self.lookahead[j]
             + self.tracking_margin[i])
        return d + self.surprise[j] if self.surprise is not None else d


def brake_capability(robot, accel_limit: float) -> float:
    """Isotropic braking capability (m/s^2) of the controlled point under the rate rows.

    Diffdrive: the rate box |dw_L|, |dw_R| <= a / r per second is, in point-velocity
    space, a rhombus with half-axes a (forward) and c a (lateral), c = 2 l / b; its
    inscribed circle has radius a c / sqrt(1 + c^2).  Holonomic: the box
    |du_x|, |du_y| <= a contains the disc of radius a.  inf without a limit.
    """
    if accel_limit <= 0:
        return float("inf")
    if robot.kind == DIFFDRIVE:
        c = 2.0 * robot.lookahead / robot.track_width
        return float(accel_limit * c / np.hypot(1.0, c))
    return float(accel_limit)


def stop_speed(gap: float, a_pair: float, dt: float) -> float:
    """Closing speed from which a pair braking at a_pair (after one period) stops within ``gap``."""
    if gap <= 0:
        return 0.0
    return float(a_pair * (np.sqrt(dt * dt + 2.0 * gap / a_pair) - dt))


SPEED_CAP_FLOOR = 0.1  # m/s: the automatic cap never goes below this (tiny R_s - D)


def acceleration_params(scene) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Per agent: rate-row acceleration limit, speed cap, braking capability, largest point speed.

    Automatic speed cap (``speed_limit = 0``) of an agent with an acceleration limit:
    two such agents approaching head-on at the cap are first sensed at R_s; within one
    period they close by at most 2 v_max dt more, then their pair row must brake the
    closing speed 2 v to zero within the estimated gap R_s - eps - D - 2 v_max dt
    (D = d_s + eps + 2 l + tracking margin, the reach to a like neighbour).  So
    2 v = stop_speed(that gap, 2 a_brake).
    """
    accel, cap, brake, vmax = [], [], [], []
    dt = scene.control_dt
    for a in scene.agents:
        c, rb = a.controller, a.robot
        lim = c.diffdrive_accel_limit if rb.kind == DIFFDRIVE else c.holonomic_accel_limit
        ab = brake_capability(rb, lim)
        v_model = max_point_speed(rb, c.input_limit)
        if c.speed_limit > 0:
            v_cap = c.speed_limit
        elif np.isfinite(ab):
            reach = c.safety_distance + c.measurement_error + 2.0 * rb.lookahead + c.tracking_margin
            gap = c.sensing_radius - c.measurement_error - reach - 2.0 * min(v_model, 1e3) * dt
            v_cap = max(0.5 * stop_speed(gap, 2.0 * ab, dt), SPEED_CAP_FLOOR)
        else:
            v_cap = np.inf
        accel.append(lim)
        cap.append(v_cap)
        brake.append(ab)
        vmax.append(min(v_model, v_cap))
    return np.array(accel, float), np.array(cap, float), np.array(brake, float), np.array(vmax, float)


def surprise_margin(scene, accel: np.ndarray, vmax: np.ndarray) -> np.ndarray:
    """(N,) m: how much closer than its observers foresaw an agent that ignores others can come
    in one control period; 0 for agents that avoid (both rows of such a pair act).

    A row built at t_k uses the neighbour's velocity then; within the period the neighbour may
    change it by up to min(2 v_max, a dt) (reversal at top speed, or its acceleration limit:
    the rate box's largest point acceleration), so it closes up to that times dt more.  A
    holonomic robot without ``holonomic_accel_limit`` changes velocity within one period
    (3000 N actuators), so against it this is 2 v_max dt: 0.28 m in the paper's 10 m/s box
    (top speed 14.1 m/s) at dt = 0.01 s.
    """
    dt = scene.control_dt
    out = np.zeros(scene.n_agents)
    for k, a in enumerate(scene.agents):
        if a.avoids_agents:
            continue
        rb = a.robot
        if accel[k] > 0:
            c = 2.0 * rb.lookahead / rb.track_width if rb.kind == DIFFDRIVE else 1.0
            a_pt = accel[k] * np.hypot(1.0, c)  # the rate box's farthest corner
            dv = min(2.0 * vmax[k], a_pt * dt)
        else:
            dv = 2.0 * vmax[k]
        out[k] = dv * dt if np.isfinite(dv) else 0.0
    return out


@dataclass
class ControlOutput:
    """One control step of the whole fleet: commands and the controller's internals."""

    command: np.ndarray  # (N, 2) velocity of each controlled point
    status: np.ndarray  # (N,) STATUS_*
    V: np.ndarray  # (N,) CLF value h_G
    hS: np.ndarray  # (N,) largest safe-set barrier value (-inf without a safe set)
    delta1: np.ndarray  # (N,)
    delta2: np.ndarray  # (N,) slack of the most active safe-set row
    n_rows: np.ndarray  # (N,) active rows
    n_pair_rows: np.ndarray  # (N,) constrained neighbours
    n_neighbors: np.ndarray  # (N,) sensed neighbours
    solve_time_s: np.ndarray  # (N,)
    pair_i: np.ndarray  # (P,)
    pair_j: np.ndarray  # (P,)
    pair_constrained: np.ndarray  # (P,) bool, entered the QP
    overflow: int  # constrained neighbours that did not fit the slots (farthest dropped)
    deadlocked: np.ndarray  # (N,) bool, the deadlock bias is on
    assembly_s: float
    solve_s: float
    qp: QPBatch | None = None
    solution: QPSolution | None = None


class FleetController:
    """Every agent's controller; call :meth:`step` with :class:`Observations` only."""

    def __init__(self, params: FleetParams, solver: str = "osqp"):
        self.p = params
        self.solver_name = solver
        self.solver = make_solver(solver, params.n, params.n_slots)
        self._stall = np.zeros(params.n)  # s spent stalled
        self._deadlocked = np.zeros(params.n, dtype=bool)
        self._last_delta1 = np.zeros(params.n)
        self._u_prev = np.zeros((params.n, 2))  # each agent's own last command (smoothing cost, rate rows)
        self._prev_heading: np.ndarray | None = None  # headings the last command was mapped at (rate rows)

    # -- assembly ---------------------------------------------------------------------
    def assemble(self, obs: Observations) -> tuple[QPBatch, dict]:
        """QP (11) for every agent from its observations (no solving)."""
        p = self.p
        n, K = p.n, p.n_slots
        x = obs.own_position
        qp = QPBatch.empty(n, K)
        qp.v_w[:] = p.w_input[:, None]
        if p.nominal_velocity is not None:
            qp.v_f[:] = -p.w_input[:, None] * p.nominal_velocity
        # Smoothing: 1/2 w_s |v - v_prev|^2 with the agent's own previous command. Cost only
        # (H stays diagonal), so every row holds; it removes the step-to-step chatter that
        # real actuators cannot track (README, "Weights").
        qp.v_w += p.w_smooth[:, None]
        qp.v_f -= p.w_smooth[:, None] * self._u_prev
        self._goal_approach(qp, x)

        # (11b) input limits, intersected with the rate rows and the speed cap
        A_in, b_in = self._input_rows(obs)
        s = slice(0, N_INPUT_ROWS)
        qp.A[:, s], qp.b[:, s] = A_in, b_in
        qp.active[:, s] = True
        qp.kind[:, s] = ROW_INPUT

        # (11c) fixed-time CLF
        V = sets.goal_value(x, p.goal, p.goal_radius)
        gradV = sets.goal_gradient(x, p.goal)
        for i, g in p.goal_sets.items():
            V[i] = float(np.asarray(g.value(x[i : i + 1])).reshape(-1)[0])
            gradV[i] = np.asarray(g.gradient(x[i : i + 1]), dtype=float).reshape(2)
        k = N_INPUT_ROWS
        qp.set_slack_rows((slice(None), k), A=gradV, c=-V, b=-sets.fixed_time_decay(V, p.gains), kind=ROW_CLF,
                          lo=-np.inf, hi=np.inf, w=p.w_clf, f=p.q)
        k += 1

        # (11d) safe set
        hS = np.full(n, -np.inf)
        safe_cols: list[int] = []
        if p.n_safe_slots:
            if np.any(p.has_ellipse):
                e = p.has_ellipse
                h = sets.ellipse_value(x[e], p.ellipse_center[e], p.ellipse_Q[e])
                self._barrier_row(qp, e, k, sets.ellipse_gradient(x[e], p.ellipse_center[e], p.ellipse_Q[e]), h,
                                  ROW_SAFE_SET, p.w_safe[e])
                # Discrete time: h(x + dt v) = h + dt grad.v + dt^2 v^T Q v, so the row gets the
                # second-order term's bound dt lambda_max(Q) s_max^2 on its right-hand side; then
                # h_{k+1} <= (1 - delta dt) h_k <= 0 exactly for a single integrator.
                qp.b[e, k] = -p.control_dt * p.ellipse_lambda_max[e] * p.max_speed[e] ** 2
                hS[e] = h
            if np.any(p.has_box):
                bx = p.has_box
                hb = sets.box_values(x[bx], p.box_lo[bx], p.box_hi[bx])
                for f in range(4):
                    grad = np.broadcast_to(sets.BOX_GRADIENTS[f], (int(bx.sum()), 2))
                    self._barrier_row(qp, bx, k + f, grad, hb[:, f], ROW_SAFE_SET, p.w_safe[bx])
                hS[bx] = np.max(hb, axis=1)
            safe_cols = list(range(k, k + p.n_safe_slots))
            k += p.n_safe_slots
        if p.workspace is not None:
            lo, hi = p.workspace
            hw = sets.box_values(x, np.broadcast_to(lo, x.shape), np.broadcast_to(hi, x.shape))
            allm = np.ones(n, dtype=bool)
            for f in range(4):
                self._barrier_row(qp, allm, k + f, np.broadcast_to(sets.BOX_GRADIENTS[f], (n, 2)), hw[:, f],
                                  ROW_SAFE_SET, p.w_safe)
            hS = np.maximum(hS, np.max(hw, axis=1))
            safe_cols += list(range(k, k + 4))
            k += 4
        for b in p.barriers:
            m = np.zeros(n, dtype=bool)
            m[list(b.agents) if b.agents is not None else slice(None)] = True
            if np.any(m):
                h = np.asarray(b.value(x[m]), dtype=float).reshape(-1)
                g = np.asarray(b.gradient(x[m]), dtype=float).reshape(-1, 2)
                self._barrier_row(qp, m, k, g, h, ROW_USER, p.w_safe[m])
            k += 1

        # (11e) robust pair rows
        pi, pj = obs.pair_i, obs.pair_j
        P = len(pi)
        constrained = np.zeros(P, dtype=bool)
        overflow = 0
        n_pair = np.zeros(n, dtype=np.int64)
        if P:
            xi = x[pi]
            xhat = obs.est_position
            vhat = obs.est_velocity
            reach = p.pair_reach(pi, pj)
            r = xi - xhat
            dist = np.linalg.norm(r, axis=1)
            coop = robustly_cooperative(xi, obs.own_velocity[pi], xhat, vhat, reach, p.coop_gain[pi])
            guard = guard_distance(reach, p.measurement_error[pi], p.max_speed[pi], p.max_speed[pj], p.control_dt,
                                   p.guard_factor[pi])
            constrained = constrained_mask(p.policy[pi], coop, dist, guard, p.cooperative_flag[pj])
            constrained &= p.avoids[pi]
            sel = np.flatnonzero(constrained)
            if sel.size:
                n_pair, overflow = self._pair_rows(qp, obs, sel, pi, pj, r, dist, reach, constrained)
        diag = {"V": V, "hS": hS, "constrained": constrained, "overflow": overflow, "n_pair": n_pair,
                "safe_cols": safe_cols}
        return qp, diag

    def _pair_rows(self, qp: QPBatch, obs: Observations, sel: np.ndarray, pi: np.ndarray, pj: np.ndarray,
                   r: np.ndarray, dist: np.ndarray, reach: np.ndarray, constrained: np.ndarray
                   ) -> tuple[np.ndarray, int]:
        """Rows (11e) of the constrained pairs ``sel``, nearest first, into each agent's pair slots.

        Outside the robust reach (h~ <= 0) a pair takes one slot: the paper's row.  Inside it
        (h~ > 0, where Lemma 5 no longer protects the true distance and the plain row only
        stops the *estimate* from coming closer) an agent with ``inside_robust`` gets two
        cone rows instead (module doc, "Inside the reach").  Pairs that do not fit in
        ``max_neighbors`` slots are dropped (farthest first) and counted as overflow.
        Marks dropped pairs in ``constrained``; returns (constrained pairs per agent, overflow).
        """
        p = self.p
        n = p.n
        order = sel[np.lexsort((dist[sel], pi[sel]))]
        gi = pi[order]
        rr = r[order]
        D = reach[order]
        dd = dist[order]
        h = D ** 2 - dd ** 2
        worst_v = p.worst_velocity[gi]
        # against a neighbour that avoids, only once the estimate is inside D - eps (see doc)
        deep = ~p.avoids[pj[order]] | (dd < D - p.measurement_error[gi])
        inside = (h > 0) & deep & p.inside_robust[gi] & (dd > 1e-9)
        width = 1 + inside.astype(np.int64)  # slots each pair takes
        csum = np.cumsum(width)
        first = np.searchsorted(gi, gi, side="left")
        offset = csum - width - (csum[first] - width[first])  # slots used by nearer pairs of the same agent
        fits = offset + width <= p.max_neighbors[gi]
        overflow = int(np.count_nonzero(~fits))
        if overflow:
            constrained[order[~fits]] = False
        order, gi, rr, D, dd, h, inside, offset, worst_v = (
            a[fits] for a in (order, gi, rr, D, dd, h, inside, offset, worst_v))
        cols = p.pair_base + offset
        vhat = obs.est_velocity[order]
        vrec = obs.est_velocity_recent[order] if obs.est_velocity_recent is not None else vhat
        e_v = p.velocity_error[gi]

        def closing(direction: np.ndarray, m: np.ndarray) -> np.ndarray:
            """Largest speed of the neighbour along ``direction`` the rows ``m`` must allow for."""
            a = np.sum(direction * vhat[m], axis=1)
            b = np.where(worst_v[m], np.sum(direction * vrec[m], axis=1), a)
            return np.maximum(a, b)

        out = ~inside
        if np.any(out):
            # the paper's row: -2 r.v_i + h~ delta_j <= -2 r.v^_j, made robust to the velocity
            # estimate's error bound eps_v (the true -2 r.v_j is at most -2 r.v^_j + 2 |r| eps_v)
            g, ro, nb = gi[out], rr[out], pj[order[out]]
            qp.set_slack_rows((g, cols[out]), A=-2.0 * ro, c=h[out],
                              b=-2.0 * closing(ro, out) - 2.0 * dd[out] * e_v[out], kind=ROW_PAIR, lo=0.0,
                              hi=np.minimum(p.slack_max[g], self._braking_slack(g, nb, dd[out], D[out])),
                              w=p.w_pair[g], neighbor=nb)
        if np.any(inside):
            g, c0 = gi[inside], cols[inside]
            unit = rr[inside] / dd[inside, None]
            # directions from the neighbour's possible true positions (eps-disc) to i span
            # +-beta around the estimate's direction; both edges bound the true separation speed
            sin_b = np.minimum(p.measurement_error[g] / dd[inside], np.sin(BETA_MAX))
            cos_b = np.sqrt(1.0 - sin_b ** 2)
            s_rec = np.minimum(p.recovery_gain[g] * (D[inside] - dd[inside]), RECOVERY_SPEED_FRACTION * p.max_speed[g])
            for side, col in ((1.0, c0), (-1.0, c0 + 1)):
                u = np.stack([unit[:, 0] * cos_b - side * unit[:, 1] * sin_b,
                              side * unit[:, 0] * sin_b + unit[:, 1] * cos_b], axis=1)
                # u.v_i >= max u.v_j + eps_v + s_rec - sigma,  sigma in [0, s_rec]
                qp.set_slack_rows((g, col), A=-u, c=-1.0, b=-closing(u, inside) - e_v[inside] - s_rec,
                                  kind=ROW_PAIR, lo=0.0, hi=s_rec, w=p.recovery_weight[g],
                                  neighbor=pj[order[inside]])
        n_pair = np.zeros(n, dtype=np.int64)
        np.add.at(n_pair, gi, 1)
        return n_pair, overflow

    def _input_rows(self, obs: Observations) -> tuple[np.ndarray, np.ndarray]:
        """Rows (11b) A_u v <= b_u in slots [0:4]: input box / wheel limits, rate rows, speed cap.

        Each part is a box in the same coordinates (world axes for holonomic agents,
        the two wheel speeds for differential drive), so the intersection is one box:
        4 rows, never empty (the rate box is centred on the previous command clipped
        into the limits).
        """
        p = self.p
        n, dt = p.n, p.control_dt
        A_in, b_in = box_rows(p.input_limit, n)
        A_in, b_in = A_in.copy(), b_in.copy()
        rate = p.accel_limit > 0
        hol = ~p.is_diffdrive
        if np.any(hol):
            lim = np.minimum(p.input_limit[hol], p.speed_cap[hol] / np.sqrt(2.0))[:, None]
            hi = np.broadcast_to(lim, (int(hol.sum()), 2))
            lo = -hi
            r = rate[hol]
            if np.any(r):
                step = (p.accel_limit[hol] * dt)[:, None]
                centre = np.clip(self._u_prev[hol], lo, hi)
                hi = np.where(r[:, None], np.minimum(hi, centre + step), hi)
                lo = np.where(r[:, None], np.maximum(lo, centre - step), lo)
            b_in[hol] = np.stack([hi[:, 0], -lo[:, 0], hi[:, 1], -lo[:, 1]], axis=1)
        if np.any(p.is_diffdrive):
            dd = p.is_diffdrive
            l, rw, tw = p.lookahead[dd], p.wheel_radius[dd], p.track_width[dd]
            rim = p.speed_cap[dd] / np.maximum(1.0, 2.0 * l / tw)  # rim speed giving point speed <= cap
            wcap = np.minimum(p.max_wheel_speed[dd], rim / rw)
            A_w, _ = wheel_limit_rows(obs.own_heading[dd], l, rw, tw, wcap)
            hi = np.repeat(wcap[:, None], 2, axis=1)  # [left, right]
            lo = -hi
            r = rate[dd]
            if np.any(r) and self._prev_heading is not None:
                v_, w_ = point_velocity_to_unicycle(self._u_prev[dd], self._prev_heading[dd], l)
                centre = np.clip(unicycle_to_wheels(v_, w_, rw, tw), lo, hi)  # last wheel-speed targets
                step = (p.accel_limit[dd] * dt / rw)[:, None]
                hi = np.where(r[:, None], np.minimum(hi, centre + step), hi)
                lo = np.where(r[:, None], np.maximum(lo, centre - step), lo)
            elif np.any(r):  # first step: robots start at rest
                step = (p.accel_limit[dd] * dt / rw)[:, None]
                hi = np.where(r[:, None], np.minimum(hi, step), hi)
                lo = np.where(r[:, None], np.maximum(lo, -step), lo)
            A_in[dd] = A_w
            b_in[dd] = np.stack([hi[:, 0], -lo[:, 0], hi[:, 1], -lo[:, 1]], axis=1)
        return A_in, b_in

    def _goal_approach(self, qp: QPBatch, x: np.ndarray) -> None:
        """Damped goal approach of rate-limited agents (a cost term only: no row changes).

        The CLF row pulls v toward the goal as hard as it can; a single integrator then
        stops at the goal, but an agent whose velocity changes by at most a dt per period
        feels a central force with no damping and orbits its goal (measured: holonomic and
        differential-drive robots circling at 0.3-0.4 m with 1.2 m/s, never arriving).  So
        the cost also pulls v toward u_goal = s_stop(d) * (goal - x)/d, the speed from
        which the agent stops within its distance d to the goal (at its isotropic braking
        capability), with weight ``goal_damping`` (ControllerParams) in units of w_u.
        """
        p = self.p
        m = (p.accel_limit > 0) & (p.goal_damping > 0)
        if not np.any(m):
            return
        d_vec = p.goal[m] - x[m]
        d = np.linalg.norm(d_vec, axis=1)
        a = p.brake_accel[m]
        dt = p.control_dt
        s = a * (np.sqrt(dt * dt + 2.0 * d / a) - dt)
        s = np.minimum(s, p.speed_cap[m])
        u_goal = d_vec * (s / np.maximum(d, 1e-9))[:, None]
        w = (p.goal_damping[m] * p.w_input[m])[:, None]
        qp.v_w[m] += w
        qp.v_f[m] -= w * u_goal

    def _braking_slack(self, i: np.ndarray, j: np.ndarray, dist: np.ndarray, reach: np.ndarray) -> np.ndarray:
        """Upper slack bound of pair rows (i, j) that makes the row read "closing speed <= s_brake(gap)".

        inf where either agent brakes without limit or the estimated gap is not positive
        (the row then keeps ``slack_max``, the paper's form).
        """
        p = self.p
        ai, aj = p.brake_accel[i], p.brake_accel[j]
        a_p = ai + np.minimum(ai, aj)
        gap = dist - reach
        out = np.full(len(i), np.inf)
        ok = np.isfinite(a_p) & (gap > 0)
        if np.any(ok):
            dt = p.control_dt
            a, g = a_p[ok], gap[ok]
            s_brake = a * (np.sqrt(dt * dt + 2.0 * g / a) - dt)
            out[ok] = 2.0 * dist[ok] * s_brake / (dist[ok] ** 2 - reach[ok] ** 2)
        return out

    def _barrier_row(self, qp: QPBatch, mask: np.ndarray, col: int, grad: np.ndarray, h: np.ndarray, kind: int,
                     weight: np.ndarray) -> None:
        """grad . v + h delta <= 0 with delta in [0, slack_max] (rows (11d) and user barriers)."""
        qp.set_slack_rows((mask, col), A=grad, c=h, b=0.0, kind=kind, lo=0.0, hi=self.p.slack_max[mask], w=weight)

    # -- deadlock (Remark 4) -------------------------------------------------------------
    def _deadlock_bias(self, qp: QPBatch, obs: Observations, V: np.ndarray) -> None:
        """Right-hand rule while stalled: a cost-only bias, so every barrier row still holds.

        Detection: an agent is *stalled* while its speed toward its goal (the component of
        its measured velocity along -grad V) is under ``deadlock_speed``, its speed is
        under 4 ``deadlock_speed``, V > 0 and its last delta_1 > 0; after ``deadlock_time`` s of stalling it is *deadlocked* until it
        makes progress again (speed toward the goal over 4 ``deadlock_speed``) or arrives.
        Counting slow sideways creep as stalled catches a symmetric jam early (it decays
        asymptotically and is never quite still); the speed cap keeps an agent that is
        running away from a neighbour (fast, but away from its goal) from counting.

        Resolution: while deadlocked, the linear cost on v gets a term pulling to the
        right of the goal direction, scaled to the CLF row's own pull on v (q + w_1
        delta_1) |grad V| / V, so ``deadlock_bias`` is dimensionless: 1 turns the preferred
        direction by 45 degrees.  A bias in absolute units was measured to be about 100
        times weaker than the goal pull in a jam and resolved nothing before T.  Only the
        cost changes: every row of the QP, and so every barrier guarantee, is untouched.
        """
        p = self.p
        k = N_INPUT_ROWS
        grad = qp.A[:, k]  # grad V (the CLF row's coefficients on v)
        gnorm = np.linalg.norm(grad, axis=1)
        to_goal = -grad / np.maximum(gnorm, 1e-12)[:, None]
        progress = np.sum(obs.own_velocity * to_goal, axis=1)
        away = (V > 0) & (gnorm > 1e-12)
        speed = np.linalg.norm(obs.own_velocity, axis=1)
        stalled = (progress < p.deadlock_speed) & (speed < 4.0 * p.deadlock_speed) & away & (self._last_delta1 > 0)
        self._stall = np.where(stalled, self._stall + p.control_dt, 0.0)
        moving = progress > 4.0 * p.deadlock_speed
        self._deadlocked = (self._deadlocked & ~moving & away) | (self._stall >= p.deadlock_time)
        self._deadlocked &= (p.deadlock_bias > 0) & away
        if np.any(self._deadlocked):
            d = self._deadlocked
            right = np.stack([to_goal[d, 1], -to_goal[d, 0]], axis=1)
            pull = (p.q[d] + p.w_clf[d] * np.maximum(self._last_delta1[d], 0.0)) * gnorm[d] / np.maximum(V[d], 1e-12)
            pull = np.minimum(pull, 1e6)
            qp.v_f[d] -= (p.deadlock_bias[d] * pull)[:, None] * right

    # -- one step -----------------------------------------------------------------------
    def step(self, obs: Observations) -> ControlOutput:
        t0 = time.perf_counter()
        qp, diag = self.assemble(obs)
        self._deadlock_bias(qp, obs, diag["V"])
        t1 = time.perf_counter()
        sol = self.solver.solve(qp)
        t2 = time.perf_counter()
        v = sol.v
        self._u_prev = np.array(v, dtype=float, copy=True)
        self._prev_heading = np.array(obs.own_heading, dtype=float, copy=True)
        k_clf = N_INPUT_ROWS
        delta1 = sol.s[:, k_clf]
        self._last_delta1 = np.where(sol.status == STATUS_SOLVED, delta1, self._last_delta1)
        cols = diag["safe_cols"]
        if cols:
            # slack of the most active (largest h) safe-set row
            hvals = np.where(qp.active[:, cols], qp.c[:, cols], -np.inf)
            pick = np.argmax(hvals, axis=1)
            delta2 = sol.s[np.arange(qp.n_agents), np.asarray(cols)[pick]]
        else:
            delta2 = np.zeros(qp.n_agents)
        n_nb = np.bincount(obs.pair_i, minlength=self.p.n) if len(obs.pair_i) else np.zeros(self.p.n, np.int64)
        return ControlOutput(
            command=v,
            status=sol.status,
            V=diag["V"],
            hS=diag["hS"],
            delta1=delta1,
            delta2=delta2,
            n_rows=qp.rows_per_agent(),
            n_pair_rows=diag["n_pair"],
            n_neighbors=n_nb,
            solve_time_s=sol.solve_time_s,
            pair_i=obs.pair_i,
            pair_j=obs.pair_j,
            pair_constrained=diag["constrained"],
            overflow=diag["overflow"],
            deadlocked=self._deadlocked.copy(),
            assembly_s=t1 - t0,
            solve_s=t2 - t1,
            qp=qp,
            solution=sol,
        )
