"""The stop-plan guard: rate-limited differential drives keep a certified stop clear of every obstacle.

Why (docs/obstacles.md, "Turning differential drives").  A differential drive's controlled point
moves with u = R(theta) [v, l w]: the wheels fix (v, w), so at a turn rate w the point's velocity
turns by w dt per period whatever the wheels do.  Near a wall this adds up to |u| |w| of closing
acceleration, which the obstacle row's braking bound brake(g) (an isotropic capability) does not
cover; the QP becomes infeasible against the rate rows and the least-violation fallback lets the
point into its inflated obstacle.

The stop plan.  From wheel rim speeds (s_L, s_R) = (v -+ w b/2), W = max(|s_L|, |s_R|), the plan
scales both wheel targets toward 0 together, the faster one by a dt per period (a: the rim
acceleration limit of the rate rows), so period k (k = 1, 2, ...) holds

    (v_k, w_k) = f_k (v, w),      f_k = max(0, 1 - k a dt / W).

Every step is inside the rate box (the faster wheel changes by a dt, the other by less), and the
curvature w_k / v_k = w / v stays fixed: the axle centre runs along one circular arc (a segment if
w = 0) and the point, rigid with the body, along a concentric one.  So the plan's positions are
closed-form, whatever the turn:

    theta_k = theta_0 + w dt F_k,   p_k = p_0 + v dt F_k sinc(phi_k / 2) e(theta_0 + phi_k / 2),
    x_k = p_k + l e(theta_k),       F_k = sum_{j <= k} f_j,  phi_k = w dt F_k,

with f_0 = 1 for the period of the command itself (the ideal engine integrates exactly these
arcs).  The plan is Markov: one of its steps, taken from a state, leaves the rest of the same plan.

The guard (:func:`guard_commands`), for every rate-limited differential drive with an obstacle
row.  Invariant (I): the stop plan from the command in force keeps the controlled point out of
every inflated obstacle, h = R - sd(x_k) <= max(h(x_0), 0) at the end of every period
(R = rho + l + m, the obstacle rows' inflation: then the body clears every obstacle by m).

* The QP's (or fallback's) command u is kept if the stop plan that starts with u satisfies (I).
* Otherwise the agent takes the next step of the stop plan of the command in force (the last
  command's wheel targets scaled by f_1), which satisfies (I) whenever the last command did: its
  plan is the tail of that one.  If (I) has been lost anyway (a push, MuJoCo's tracking error),
  the one of the two whose plan goes less deep is taken.

Robots start at rest (the plan from rest is to stay), so on the ideal engine (I) holds at every
step and the point never enters its inflated obstacle at a period's end.  The guard overrides
the pair rows for that step (walls come first, as in the fallback's weights: obstacles are
static and an agent's own position exact).  Holonomic agents, agents without a rate limit and
agents without obstacle rows are untouched (bitwise), as is every scene without obstacles.
"""

from __future__ import annotations

import numpy as np

from ..obstacles import ObstacleSet, signed_distance
from ..robots import point_velocity_to_unicycle, unicycle_to_point_velocity

STOP_TOLERANCE = 1e-9  # m: how much deeper than max(h_0, 0) a plan may go and still count as clear


def stop_factors(v: np.ndarray, w: np.ndarray, track_width: np.ndarray, accel: np.ndarray, dt: float,
                 n_steps: int) -> np.ndarray:
    """(M, n_steps + 1) f_0 = 1, f_k = max(0, 1 - k a dt / W) (module doc), W the larger rim speed."""
    half_b = 0.5 * track_width
    W = np.maximum(np.abs(v - w * half_b), np.abs(v + w * half_b))
    k = np.arange(n_steps + 1, dtype=float)
    f = 1.0 - k[None, :] * (accel * dt / np.maximum(W, 1e-300))[:, None]
    f = np.clip(f, 0.0, 1.0)
    f[:, 0] = 1.0
    return f


def plan_length(v: np.ndarray, w: np.ndarray, track_width: np.ndarray, accel: np.ndarray, dt: float) -> int:
    """Periods the longest stop plan needs after the command's own: max ceil(W / (a dt))."""
    half_b = 0.5 * track_width
    W = np.maximum(np.abs(v - w * half_b), np.abs(v + w * half_b))
    return int(np.max(np.ceil(W / (accel * dt)), initial=0.0))


def plan_points(point: np.ndarray, heading: np.ndarray, v: np.ndarray, w: np.ndarray, lookahead: np.ndarray,
                track_width: np.ndarray, accel: np.ndarray, dt: float) -> np.ndarray:
    """(M, n + 1, 2) the controlled point at the end of the command's period (k = 0) and of every
    stop period (module doc: closed-form arcs), from the points ``point`` (M, 2) at ``heading`` (M,)
    with the command's (v, w) (M,)."""
    n = plan_length(v, w, track_width, accel, dt)
    F = np.cumsum(stop_factors(v, w, track_width, accel, dt, n), axis=1)  # (M, n + 1)
    th0 = heading[:, None]
    phi = (w * dt)[:, None] * F
    s = (v * dt)[:, None] * F  # arc length of the axle centre
    chord = s * np.sinc(phi / (2.0 * np.pi))  # np.sinc(x) = sin(pi x) / (pi x)
    mid = th0 + 0.5 * phi
    l = lookahead[:, None]
    axle = point - lookahead[:, None] * np.stack([np.cos(heading), np.sin(heading)], axis=1)
    px = axle[:, None, 0] + chord * np.cos(mid) + l * np.cos(th0 + phi)
    py = axle[:, None, 1] + chord * np.sin(mid) + l * np.sin(th0 + phi)
    return np.stack([px, py], axis=-1)


def plan_depth(point: np.ndarray, heading: np.ndarray, v: np.ndarray, w: np.ndarray, lookahead: np.ndarray,
               track_width: np.ndarray, accel: np.ndarray, dt: float, inflation: np.ndarray,
               obstacles: ObstacleSet) -> np.ndarray:
    """(M,) the deepest h = R - sd over the stop plan's period ends (every obstacle)."""
    pts = plan_points(point, heading, v, w, lookahead, track_width, accel, dt)
    m, k1 = pts.shape[:2]
    sd = signed_distance(pts.reshape(-1, 2), obstacles).min(axis=1).reshape(m, k1)
    return np.max(inflation[:, None] - sd, axis=1)


def stop_step(v: np.ndarray, w: np.ndarray, track_width: np.ndarray, accel: np.ndarray,
              dt: float) -> tuple[np.ndarray, np.ndarray]:
    """(v, w) scaled by f_1 = max(0, 1 - a dt / W): the stop plan's next step from (v, w)."""
    f1 = stop_factors(v, w, track_width, accel, dt, 1)[:, 1]
    return f1 * v, f1 * w


def guard_commands(point: np.ndarray, heading: np.ndarray, command: np.ndarray, u_prev: np.ndarray,
                   prev_heading: np.ndarray | None, lookahead: np.ndarray, track_width: np.ndarray,
                   accel: np.ndarray, dt: float, inflation: np.ndarray,
                   obstacles: ObstacleSet) -> tuple[np.ndarray, np.ndarray]:
    """The guard of the module doc for M agents (all rate-limited differential drives with obstacle
    rows): (commands (M, 2), (M,) bool "replaced by the stop step").

    ``point``, ``heading``: now; ``command``: the QP's (or fallback's) point velocity; ``u_prev``,
    ``prev_heading``: the command in force and the headings it was mapped at (None: at rest).
    """
    v_c, w_c = point_velocity_to_unicycle(command, heading, lookahead)
    h0 = inflation - signed_distance(point, obstacles).min(axis=1)
    bound = np.maximum(h0, 0.0) + STOP_TOLERANCE
    depth_c = plan_depth(point, heading, v_c, w_c, lookahead, track_width, accel, dt, inflation, obstacles)
    bad = depth_c > bound
    out = np.array(command, dtype=float, copy=True)
    if not np.any(bad):
        return out, bad
    b = np.flatnonzero(bad)
    if prev_heading is None:
        v_p, w_p = np.zeros(len(b)), np.zeros(len(b))
    else:
        v_p, w_p = point_velocity_to_unicycle(u_prev[b], prev_heading[b], lookahead[b])
    v_s, w_s = stop_step(v_p, w_p, track_width[b], accel[b], dt)
    depth_s = plan_depth(point[b], heading[b], v_s, w_s, lookahead[b], track_width[b], accel[b], dt, inflation[b],
                         obstacles)
    take = depth_s <= depth_c[b]
    u_s = unicycle_to_point_velocity(v_s, w_s, heading[b], lookahead[b])
    out[b[take]] = u_s[take]
    replaced = np.zeros(len(out), dtype=bool)
    replaced[b[take]] = True
    return out, replaced
