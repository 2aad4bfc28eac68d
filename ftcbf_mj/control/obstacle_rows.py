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
from .params import FleetParams
from .reach import braking_speed_array
from .solvers.problem import ROW_OBSTACLE, QPBatch

__all__ = ["ObstacleRows", "braking_speed", "obstacle_inflation", "obstacle_rows", "obstacle_speed_cap",
           "set_obstacle_rows"]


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
    """s_brake(max(g, 0), a) of :func:`.reach.braking_speed`, a (sqrt(dt^2 + 2 g / a) - dt): the closing
    speed from which braking at ``a`` after one period stops within ``gap``, for any ``a`` (0 for g <= 0
    or a <= 0, inf for a = inf); elementwise, broadcasting ``gap`` and ``brake_accel``."""
    g, a = np.broadcast_arrays(np.maximum(np.asarray(gap, dtype=float), 0.0), np.asarray(brake_accel, dtype=float))
    shape = g.shape
    g, a = np.ascontiguousarray(g).reshape(-1), np.ascontiguousarray(a).reshape(-1)
    finite = np.isfinite(a)
    a_safe = np.where(finite & (a > 0), a, 1.0)
    s = braking_speed_array(g, a_safe, float(dt))  # the formula's one copy (.reach)
    return np.where(finite, np.where(a > 0, s, 0.0), np.inf).reshape(shape)


def obstacle_speed_cap(sensing_radius: np.ndarray, inflation: np.ndarray, brake_accel: np.ndarray,
                       dt: float) -> np.ndarray:
    """(N,) largest speed at which an obstacle first sensed at sd = R_s can still be braked for:
    braking_speed(R_s - R, a).  An agent at or under it never meets an obstacle row it cannot
    satisfy by braking (the controller's speed cap should not exceed it)."""
    return braking_speed(np.asarray(sensing_radius, dtype=float) - np.asarray(inflation, dtype=float),
                         brake_accel, dt)


def obstacle_rows(points: np.ndarray, inflation: np.ndarray, sensing_radius: np.ndarray,
                  obstacles: Sequence[Obstacle] | ObstacleSet, control_dt: float, slack_max: np.ndarray,
                  brake_accel: np.ndarray | None = None, max_rows: int | None = None,
                  agents: np.ndarray | None = None) -> ObstacleRows:
    """The obstacle rows of every agent (module doc): pure, no QP state.

    ``points`` (N, 2) controlled points; ``inflation`` R (N,) (:func:`obstacle_inflation`);
    ``sensing_radius`` (N,); ``slack_max`` (N,) the controller's slack bound; ``brake_accel``
    (N,) isotropic braking capability (inf or None: unlimited); ``max_rows`` keeps each
    agent's nearest rows only (the rest are counted in ``overflow``); ``agents`` (N,) bool
    selects the agents that get rows (default all).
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
    braked = (gap > 0) & np.isfinite(a[i])
    if braked.any():
        hi[braked] = np.minimum(hi[braked], braking_speed(gap[braked], a[i][braked], dt) / gap[braked])
    return ObstacleRows(agent=i.astype(np.int64), obstacle=k.astype(np.int64), rank=rank.astype(np.int64),
                        A=-nrm, c=h, b=np.zeros(len(i)), slack_hi=hi, h=h, distance=sd, closest=p_star,
                        normal=nrm, overflow=overflow)


def set_obstacle_rows(qp: QPBatch, p: FleetParams, x: np.ndarray) -> tuple[np.ndarray, int]:
    """Every agent's obstacle rows (nearest ``p.n_obstacle_slots`` within R_s) into slots from
    ``p.obstacle_base``; returns (rows per agent (N,), rows dropped for lack of slots)."""
    n_rows = np.zeros(p.n, dtype=np.int64)
    if p.n_obstacle_slots == 0:
        return n_rows, 0
    rows = obstacle_rows(x, p.obstacle_inflation, p.sensing_radius, p.obstacles, p.control_dt, p.slack_max,
                         p.brake_accel, p.n_obstacle_slots)
    if len(rows):
        qp.set_slack_rows((rows.agent, p.obstacle_base + rows.rank), A=rows.A, c=rows.c, b=rows.b, kind=ROW_OBSTACLE,
                          lo=0.0, hi=rows.slack_hi, w=p.w_safe[rows.agent])
        n_rows = np.bincount(rows.agent, minlength=p.n).astype(np.int64)
    return n_rows, rows.overflow
