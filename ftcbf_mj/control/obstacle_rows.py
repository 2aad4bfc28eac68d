"""Obstacle barrier rows: one QP row per (agent, obstacle within the sensing radius).

Agent i's controlled point x_i (exact: an agent knows its own position) must keep its
body out of every static obstacle O_k.  The body is a disc of radius rho_i about the
centre p_i, and |x_i - p_i| = l_i (the lookahead; 0 for holonomic robots), so with the
inflation

    R_i = rho_i + l_i + m_i        (m_i: the tracking margin the pair rows add, plus any extra)

sd_k(x_i) >= R_i implies that the body clears O_k by m_i >= 0.  The barrier, in metres,

    h_ik(x) = R_i - sd_k(x) <= 0,        grad h_ik = -n_k(x)

(sd, n: signed distance and outward normal of obstacles.py; for circles it is smooth away
from the centre, for boxes and polygons C^1 outside the obstacle and built from the
closest boundary point) enters QP (11) like the safe-set row (11d) and the user barriers:

    -n_k(x_i) . v + h_ik delta_ik <= 0,        0 <= delta_ik <= delta_max,

i.e. A = -n, c = h, b = 0 in the ``A v + c s <= b`` convention of QPBatch, with slack
weight ``weight_safe_set``.

Discrete time, vertices included.  sd_k is convex, so h_ik is concave and for every y

    h_ik(y) <= h_ik(x) - n_k(x) . (y - x)

(the supporting half-plane at the closest point; exact at a vertex, where n is the direction
from the vertex).  Under the controlled point's update x(s) = x + s v, 0 <= s <= dt, a
command v satisfying the row gives h(x(s)) <= h - s n.v <= (1 - s delta) h.  With
delta_max <= 1/dt and h <= 0 this is <= 0 for every s in [0, dt]: the point stays out of
the inflated obstacle along the whole period, not only at its end, at a vertex as on a
face.  So delta_max = min(slack_max, 1/dt, brake(g)/g):

* 1/dt is what the argument needs (a larger slack, allowed by the continuous-time row,
  overshoots: h+ <= (1 - delta dt) h > 0 once delta dt > 1);
* brake(g) / g with the gap g = -h > 0 makes the row read "closing speed -n.v <= brake(g)"
  with brake(g) = a (sqrt(dt^2 + 2 g / a) - dt), the speed from which the agent stops within
  g at its isotropic braking capability a (the pair rows' braking bound with a static
  partner); inf without an acceleration limit.  brake(g)/g -> 1/dt as g -> 0.

Turning differential drives (rate-limited).  brake(g) assumes the point can change its
velocity in any direction at a.  A differential drive's point velocity u = R(theta) [v, l w]
also turns with the heading: at spin w its direction rotates by w dt per period whatever the
wheels do, and near a wall that adds up to |u| |w| (m/s^2) of closing acceleration, more than
a (measured: a robot reversing at 1.4 m/s and spinning at 3 rad/s beside a shelf gained 0.05 m/s
of closing speed per period against a dt = 0.014 m/s it could brake, its QPs were infeasible
for 0.6 s and its body went 0.13 m into the shelf).  For those agents the braking bound is
replaced by the "turning stop" (:func:`turning_stop`): hold the command u for one period, then
scale both wheel targets down to 0 together in T_s = W / a (W = |v| + (b/2)|w|, the larger rim
speed; a the rim acceleration of the rate rows): the body-frame velocity keeps its direction,
its size falls linearly, and the heading turns by w (dt + the integral of the scale).  Along n
the point then moves at most

    D(u) = c tau + S,   c = -n.u,   tau = dt + W / (2 a),   S = |u| |w| tau^2 / 2

(|sin| <= |angle| and the supporting half-plane (S) at the closest point), so D(u) <= g keeps
the point out of the inflated obstacle however the robot turns.  D is linearised at the rate
box's centre u0 (the last wheel targets at the current heading; |v| and |u_lat| = l |w| by
their chords over the rate box, exact where the box cannot flip their signs and continuous in
u0, so the row does not jump), which is accurate to O(|u - u0|^2) over the box:

    (-n + G / tau0) . v <= delta g,   delta <= min(slack_max, 1/dt, (g - S0 + G.u0)+ / (tau0 g)),
    G = max(c0, 0) grad tau + grad S.

G . v >= 0 on the rate box where the signs of v and u_lat are fixed (tau and S grow with
the speed; elsewhere G . v >= -O(|u_lat| dt)), so -n.v <= delta g and the one-period argument
above still hold; the row lets the QP slow the spin and the speed as well
as the approach.  Holonomic robots and agents without rate rows keep brake(g) exactly.

Inside the inflated obstacle (h > 0, after a push or a fault) the row keeps -n.v <= -h delta
<= 0: the point does not go deeper; v = 0 satisfies every obstacle row of an agent at once.

Obstacles are known (a map), so x_i is exact; an obstacle enters agent i's QP when
sd_k(x_i) <= R_s,i.  Rows come sorted by agent, nearest obstacle first (``rank``).

:func:`set_obstacle_rows` writes them into the QP's obstacle slots (layout: :mod:`.params`)
as rows of kind ``ROW_OBSTACLE`` (the least-violation fallback weights this kind
``OBSTACLE_FALLBACK_WEIGHT`` times the others: :mod:`.solvers.fallback`).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Sequence

import numpy as np

from ..obstacles import Obstacle, ObstacleSet, candidate_pairs, obstacle_inflation, proximity_pairs
from ..robots import point_velocity_to_unicycle, unicycle_to_wheels
from .params import FleetParams
from .solvers.problem import ROW_OBSTACLE, QPBatch

__all__ = ["ObstacleRows", "TurningStop", "braking_speed", "obstacle_inflation", "obstacle_rows",
           "obstacle_speed_cap", "set_obstacle_rows", "turning_stop"]


@dataclass(frozen=True)
class ObstacleRows:
    """Rows ``A v + c delta <= b`` with ``0 <= delta <= slack_hi``, one per (agent, obstacle), (M,)."""

    agent: np.ndarray  # (M,) int, agent index i
    obstacle: np.ndarray  # (M,) int, obstacle index k
    rank: np.ndarray  # (M,) int, 0 = agent i's nearest obstacle row
    A: np.ndarray  # (M, 2) = grad h = -n
    c: np.ndarray  # (M,) = h, the slack's coefficient
    b: np.ndarray  # (M,) = 0
    slack_hi: np.ndarray  # (M,) delta_max, 1/s
    h: np.ndarray  # (M,) barrier value R - sd, m
    distance: np.ndarray  # (M,) sd of the controlled point, m
    closest: np.ndarray  # (M, 2) closest boundary point
    normal: np.ndarray  # (M, 2) outward unit normal
    overflow: int = 0  # rows dropped by ``max_rows`` (farthest first)

    def __len__(self) -> int:
        return int(self.agent.shape[0])


def braking_speed(gap: np.ndarray, brake_accel: np.ndarray, dt: float) -> np.ndarray:
    """a (sqrt(dt^2 + 2 g / a) - dt): the closing speed from which braking at ``a`` after one period
    stops within ``gap`` (0 for g <= 0, inf for a = inf)."""
    g = np.maximum(np.asarray(gap, dtype=float), 0.0)
    a = np.asarray(brake_accel, dtype=float)
    finite = np.isfinite(a)
    a_safe = np.where(finite & (a > 0), a, 1.0)
    s = a_safe * (np.sqrt(dt * dt + 2.0 * g / a_safe) - dt)
    return np.where(finite, np.where(a > 0, s, 0.0), np.inf)


def obstacle_speed_cap(sensing_radius: np.ndarray, inflation: np.ndarray, brake_accel: np.ndarray,
                       dt: float) -> np.ndarray:
    """(N,) largest speed at which an obstacle first sensed at sd = R_s can still be braked for:
    braking_speed(R_s - R, a).  An agent at or under it never meets an obstacle row it cannot
    satisfy by braking (the controller's speed cap should not exceed it)."""
    return braking_speed(np.asarray(sensing_radius, dtype=float) - np.asarray(inflation, dtype=float),
                         brake_accel, dt)


@dataclass(frozen=True)
class TurningStop:
    """Per agent: the linearised turning stop of a rate-limited differential drive (module doc);
    ``use`` False (holonomic, no rate rows) keeps brake(g)."""

    use: np.ndarray  # (N,) bool
    u0: np.ndarray  # (N, 2) the rate box's centre: the last wheel targets as a point velocity now
    tau: np.ndarray  # (N,) s, tau(u0) = dt + W(u0) / (2 a)
    grad_tau: np.ndarray  # (N, 2) s^2/m
    swing: np.ndarray  # (N,) m, S(u0)
    grad_swing: np.ndarray  # (N, 2) s


def _abs_bound(x0: np.ndarray, half: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """|x| <= value + slope (x - x0) for every |x - x0| <= half: value max(|x0|, half), slope
    clip(x0 / half, -1, 1) (exact where the box cannot flip the sign; the chord of |x| through the
    box's ends otherwise, so both are continuous in x0)."""
    return np.maximum(np.abs(x0), half), np.clip(x0 / half, -1.0, 1.0)


def turning_stop(heading: np.ndarray, u_prev: np.ndarray, prev_heading: np.ndarray | None, is_diffdrive: np.ndarray,
                 accel_limit: np.ndarray, lookahead: np.ndarray, wheel_radius: np.ndarray, track_width: np.ndarray,
                 max_wheel_speed: np.ndarray, dt: float) -> TurningStop:
    """tau, S and their gradients at the rate box's centre u0 (module doc) for every rate-limited
    differential drive: the last wheel-speed targets (``u_prev`` mapped at ``prev_heading``, clipped
    to the wheel limits like the rate rows' centre; None: at rest) at the current ``heading``.
    |v| and |u_lat| enter through :func:`_abs_bound` over the rate box (v changes by at most a dt,
    u_lat = l w by 2 l a dt / b per period), so tau is an upper bound, linear in u."""
    n = len(heading)
    use = np.asarray(is_diffdrive, dtype=bool) & (np.asarray(accel_limit, dtype=float) > 0)
    u0, g_tau, g_sw = np.zeros((n, 2)), np.zeros((n, 2)), np.zeros((n, 2))
    tau, swing = np.full(n, np.inf), np.zeros(n)
    if not np.any(use):
        return TurningStop(use, u0, tau, g_tau, swing, g_sw)
    th = np.asarray(heading, dtype=float)[use]
    e = np.stack([np.cos(th), np.sin(th)], axis=1)
    e_perp = np.stack([-e[:, 1], e[:, 0]], axis=1)
    l, r, b, a = lookahead[use], wheel_radius[use], track_width[use], accel_limit[use]
    if prev_heading is None:
        w0 = np.zeros((int(use.sum()), 2))
    else:
        v_, om_ = point_velocity_to_unicycle(u_prev[use], prev_heading[use], l)
        cap = max_wheel_speed[use][:, None]
        w0 = np.clip(unicycle_to_wheels(v_, om_, r, b), -cap, cap)
    rim0 = r[:, None] * w0  # rim speeds [left, right], m/s
    v0 = 0.5 * (rim0[:, 0] + rim0[:, 1])
    lat0 = l * (rim0[:, 1] - rim0[:, 0]) / b  # u_lat = l w
    half_b_l = 0.5 * b / l
    V, dV = _abs_bound(v0, a * dt)
    L, dL = _abs_bound(lat0, 2.0 * l * a * dt / b)
    t0 = dt + (V + half_b_l * L) / (2.0 * a)  # dt + W / (2 a)
    gt = (dV[:, None] * e + (half_b_l * dL)[:, None] * e_perp) / (2.0 * a)[:, None]
    u = v0[:, None] * e + lat0[:, None] * e_perp
    speed = np.linalg.norm(u, axis=1)
    S = speed * L * t0 * t0 / (2.0 * l)  # |u| |w| tau^2 / 2
    gS = S[:, None] * (u / np.maximum(speed * speed, 1e-24)[:, None] + (dL / L)[:, None] * e_perp
                       + 2.0 * gt / t0[:, None])
    u0[use], tau[use], g_tau[use], swing[use], g_sw[use] = u, t0, gt, S, gS
    return TurningStop(use, u0, tau, g_tau, swing, g_sw)


def obstacle_rows(points: np.ndarray, inflation: np.ndarray, sensing_radius: np.ndarray,
                  obstacles: Sequence[Obstacle] | ObstacleSet, control_dt: float, slack_max: np.ndarray,
                  brake_accel: np.ndarray | None = None, max_rows: int | None = None,
                  agents: np.ndarray | None = None, turning: TurningStop | None = None) -> ObstacleRows:
    """The obstacle rows of every agent (module doc): pure, no QP state.

    ``points`` (N, 2) controlled points; ``inflation`` R (N,) (:func:`obstacle_inflation`);
    ``sensing_radius`` (N,); ``slack_max`` (N,) the controller's slack bound; ``brake_accel``
    (N,) isotropic braking capability (inf or None: unlimited); ``max_rows`` keeps each
    agent's nearest rows only (the rest are counted in ``overflow``); ``agents`` (N,) bool
    selects the agents that get rows (default all); ``turning`` (:func:`turning_stop`) replaces
    the braking bound of the agents it marks.
    """
    x = np.asarray(points, dtype=float).reshape(-1, 2)
    n = len(x)
    S = ObstacleSet.of(obstacles)
    R = np.broadcast_to(np.asarray(inflation, dtype=float), (n,))
    Rs = np.broadcast_to(np.asarray(sensing_radius, dtype=float), (n,))
    smax = np.broadcast_to(np.asarray(slack_max, dtype=float), (n,))
    a = np.full(n, np.inf) if brake_accel is None else np.broadcast_to(np.asarray(brake_accel, dtype=float), (n,))
    dt = float(control_dt)
    i, k = candidate_pairs(x, Rs, S)
    if agents is not None:
        keep = np.asarray(agents, dtype=bool)[i]
        i, k = i[keep], k[keep]
    q = proximity_pairs(x[i], k, S)
    near = q.distance <= Rs[i]
    i, k = i[near], k[near]
    sd, p_star, nrm = q.distance[near], q.closest[near], q.normal[near]
    order = np.lexsort((sd, i))  # by agent, nearest first
    i, k, sd, p_star, nrm = i[order], k[order], sd[order], p_star[order], nrm[order]
    first = np.searchsorted(i, i, side="left")
    rank = np.arange(len(i)) - first
    overflow = 0
    if max_rows is not None:
        fits = rank < int(max_rows)
        overflow = int(np.count_nonzero(~fits))
        i, k, sd, p_star, nrm, rank = (v[fits] for v in (i, k, sd, p_star, nrm, rank))
    h = R[i] - sd
    gap = -h
    hi = np.minimum(smax[i], 1.0 / dt)
    turn = turning.use[i] if turning is not None else np.zeros(len(i), dtype=bool)
    braked = (gap > 0) & np.isfinite(a[i]) & ~turn
    if np.any(braked):
        hi[braked] = np.minimum(hi[braked], braking_speed(gap[braked], a[i][braked], dt) / gap[braked])
    A = -nrm
    if np.any(turn):
        j = i[turn]
        c0 = np.maximum(np.einsum("md,md->m", A[turn], turning.u0[j]), 0.0)  # closing speed at u0
        G = c0[:, None] * turning.grad_tau[j] + turning.grad_swing[j]
        t0 = turning.tau[j]
        A = A.copy()
        A[turn] += G / t0[:, None]
        g = gap[turn]
        room = g - turning.swing[j] + np.einsum("md,md->m", G, turning.u0[j])
        stop = np.where(g > 0, np.maximum(room, 0.0) / (t0 * np.where(g > 0, g, 1.0)), np.inf)
        hi[turn] = np.minimum(hi[turn], stop)
    return ObstacleRows(agent=i.astype(np.int64), obstacle=k.astype(np.int64), rank=rank.astype(np.int64),
                        A=A, c=h, b=np.zeros(len(i)), slack_hi=hi, h=h, distance=sd, closest=p_star,
                        normal=nrm, overflow=overflow)


def set_obstacle_rows(qp: QPBatch, p: FleetParams, x: np.ndarray, heading: np.ndarray | None = None,
                      u_prev: np.ndarray | None = None, prev_heading: np.ndarray | None = None) -> tuple[np.ndarray, int]:
    """Every agent's obstacle rows (nearest ``p.n_obstacle_slots`` within R_s) into slots from
    ``p.obstacle_base``; returns (rows per agent (N,), rows dropped for lack of slots).  ``heading``,
    ``u_prev``, ``prev_heading``: the robots' headings now and the last command with the headings it
    was mapped at (as for the rate rows), for the turning stop; None: brake(g) for every agent."""
    n_rows = np.zeros(p.n, dtype=np.int64)
    if p.n_obstacle_slots == 0:
        return n_rows, 0
    turning = None
    if heading is not None and u_prev is not None:
        turning = turning_stop(heading, u_prev, prev_heading, p.is_diffdrive, p.accel_limit, p.lookahead,
                               p.wheel_radius, p.track_width, p.max_wheel_speed, p.control_dt)
    rows = obstacle_rows(x, p.obstacle_inflation, p.sensing_radius, p.obstacles, p.control_dt, p.slack_max,
                         p.brake_accel, p.n_obstacle_slots, turning=turning)
    if len(rows):
        qp.set_slack_rows((rows.agent, p.obstacle_base + rows.rank), A=rows.A, c=rows.c, b=rows.b, kind=ROW_OBSTACLE,
                          lo=0.0, hi=rows.slack_hi, w=p.w_safe[rows.agent])
        n_rows = np.bincount(rows.agent, minlength=p.n).astype(np.int64)
    return n_rows, rows.overflow
