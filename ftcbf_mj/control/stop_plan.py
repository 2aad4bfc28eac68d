"""The stop-plan guard: rate-limited differential drives keep a certified stop clear of every obstacle.

Why (docs/obstacles.md, "Turning differential drives").  A differential drive's controlled point
moves with u = R(theta) [v, l w]: the wheels fix (v, w), so at a turn rate w the point's velocity
turns by w dt per period whatever the wheels do.  Near a wall this adds up to |u| |w| of closing
acceleration, which the obstacle row's braking bound brake(g) (an isotropic capability) does not
cover; the QP becomes infeasible against the rate rows and the least-violation fallback lets the
point into its inflated obstacle.

The stop plans.  Write the wheel rim speeds of a command as s_L,R = m -+ d (m = v, d = w b / 2).
Two plans bring them to 0, each changing each wheel by at most a dt per period (a: the rim
acceleration limit of the rate rows), so every step is inside the rate box:

* ``brake`` (plan 0): scale both toward 0 together, the faster one by a dt per period:
  (m_k, d_k) = f_k (m, d), f_k = max(0, 1 - k a dt / (|m| + |d|)).  The curvature stays fixed, so
  the axle runs along one circular arc (a segment if w = 0) and the point along a concentric one.
* ``straighten`` (plan 1): take |d| down by a dt per period at constant m, then |m| (the period
  where d reaches 0 gives its remainder to m): |d_k| = max(|d| - k a dt, 0),
  |m_k| = max(|m| - max(k a dt - |d|, 0), 0).  It stops turning first, within |d| / (a dt)
  periods, then brakes straight: the plan of a robot turning toward a wall it can straighten from.

Both take (|m| + |d|) / (a dt) periods, k = 0 being the command's own period (f_0 = 1).  Each
period holds (v_k, w_k) = (m_k, 2 d_k / b), the ideal engine's exact arc, so the plan's positions
are closed-form:

    theta_k = theta_0 + dt sum_{j <= k} w_j,
    p_k = p_0 + sum_{j <= k} v_j dt sinc(w_j dt / 2) e(theta_{j-1} + w_j dt / 2),   x_k = p_k + l e(theta_k).

Both plans are Markov: the step a plan takes from a state is a function of that state, and the
rest of the plan from the next state is the tail of the same plan.

The guard (:func:`guard_commands`), for every rate-limited differential drive with an obstacle
row.  Invariant (I): one of the stop plans from the command in force (the one recorded for it)
keeps the controlled point out of every inflated obstacle up to eps, h = R - sd(x_k) <=
max(h(x_0), eps) at the end of every period (R = rho + l + m, the obstacle rows' inflation: the
body then clears every obstacle by m - eps; eps = ``STOP_TOLERANCE`` = 0.1 mm).  The eps spares
refusing drifts too small to matter: the obstacle row is linear in u while the point moves on an
arc, so a point held on its inflated boundary (h = 0) and turning goes O(|u| |w| dt^2) inside in
a period.  It does not accumulate: the bound is max(h_0, eps), not h_0 + eps.

* The QP's (or fallback's) command u is kept if a stop plan that starts with u satisfies (I);
  the plan that goes least deep is recorded for it.
* Otherwise the agent takes, among a few rate-box commands whose stop plans satisfy (I), the one
  nearest u (point velocity): the next step of the recorded plan of the command in force, which
  satisfies (I) whenever that command did (its plan is the tail of that one), blends of it with
  u, and a ``GRID`` x ``GRID`` grid of wheel targets across the rate box.  The first alone would
  do for safety, but a robot held against a wall by a QP that slides it along with an O(dt^2)
  inward drift would then stop for good; the nearest clear option slides it a little outward
  instead.  If no option is clear ((I) lost: a push, MuJoCo's tracking error), the least deep
  one is taken, or u if it is no deeper.

Robots start at rest (the plan from rest is to stay), so on the ideal engine (I) holds at every
step and the point is never more than eps inside its inflated obstacle at a period's end.  (I)
is checked from the step an obstacle comes within R_s; a command in force then that was never
checked is certified too when R_s - R exceeds the plan's reach (about 0.8 m at 2 m/s and
2.5 m/s^2).  The guard overrides
the pair rows for that step (walls come first, as in the fallback's weights: obstacles are
static and an agent's own position exact).  Holonomic agents, agents without a rate limit and
agents without obstacle rows are untouched (bitwise), as is every scene without obstacles.
"""

from __future__ import annotations

import numpy as np

from ..obstacles import ObstacleSet, proximity_pairs, signed_distance
from ..robots import point_velocity_to_unicycle, unicycle_to_point_velocity

STOP_TOLERANCE = 1e-4  # m: eps of (I), h <= max(h_0, eps) (module doc): a part of the tracking margin
BRAKE, STRAIGHTEN = 0, 1  # the stop plans (module doc)
N_PLANS = 2


def plan_length(v: np.ndarray, w: np.ndarray, track_width: np.ndarray, accel: np.ndarray, dt: float) -> int:
    """Periods the longest stop plan needs after the command's own: max ceil((|m| + |d|) / (a dt))."""
    W = np.abs(v) + np.abs(w) * (0.5 * track_width)
    return int(np.max(np.ceil(W / (accel * dt)), initial=0.0))


def plan_speeds(v: np.ndarray, w: np.ndarray, plan: np.ndarray | int, track_width: np.ndarray, accel: np.ndarray,
                dt: float, n_steps: int) -> tuple[np.ndarray, np.ndarray]:
    """(v_k, w_k), each (M, n_steps + 1): the command (k = 0) then the stop plan ``plan`` (M,) (module doc)."""
    half_b = 0.5 * track_width
    m, d = np.asarray(v, dtype=float), np.asarray(w, dtype=float) * half_b
    am, ad = np.abs(m)[:, None], np.abs(d)[:, None]
    step = (accel * dt)[:, None] * np.arange(n_steps + 1, dtype=float)[None, :]  # k a dt
    f = np.clip(1.0 - step / np.maximum(am + ad, 1e-300), 0.0, 1.0)
    straight = np.broadcast_to(np.asarray(plan) == STRAIGHTEN, m.shape)[:, None]
    mk = np.where(straight, np.maximum(am - np.maximum(step - ad, 0.0), 0.0), f * am)
    dk = np.where(straight, np.maximum(ad - step, 0.0), f * ad)
    return np.sign(m)[:, None] * mk, np.sign(d)[:, None] * dk / half_b[:, None]


def plan_points(point: np.ndarray, heading: np.ndarray, v: np.ndarray, w: np.ndarray, plan: np.ndarray | int,
                lookahead: np.ndarray, track_width: np.ndarray, accel: np.ndarray, dt: float) -> np.ndarray:
    """(M, n + 1, 2) the controlled point at the end of the command's period (k = 0) and of every
    period of the stop plan ``plan`` (module doc: closed-form arcs), from the points ``point``
    (M, 2) at ``heading`` (M,) with the command's (v, w) (M,)."""
    n = plan_length(v, w, track_width, accel, dt)
    vk, wk = plan_speeds(v, w, plan, track_width, accel, dt, n)
    turn = wk * dt
    th = heading[:, None] + np.cumsum(turn, axis=1)  # heading after period k
    mid = th - 0.5 * turn
    chord = vk * dt * np.sinc(turn / (2.0 * np.pi))  # np.sinc(x) = sin(pi x) / (pi x)
    l = lookahead[:, None]
    axle = point - lookahead[:, None] * np.stack([np.cos(heading), np.sin(heading)], axis=1)
    px = axle[:, None, 0] + np.cumsum(chord * np.cos(mid), axis=1) + l * np.cos(th)
    py = axle[:, None, 1] + np.cumsum(chord * np.sin(mid), axis=1) + l * np.sin(th)
    return np.stack([px, py], axis=-1)


def plan_depth(point: np.ndarray, heading: np.ndarray, v: np.ndarray, w: np.ndarray, plan: np.ndarray | int,
               lookahead: np.ndarray, track_width: np.ndarray, accel: np.ndarray, dt: float, inflation: np.ndarray,
               obstacles: ObstacleSet, sd0: np.ndarray | None = None) -> np.ndarray:
    """(M,) the deepest h = R - sd over the stop plan's period ends (every obstacle; -inf if none is near).

    Only obstacles with sd(x_0) - max_k |x_k - x_0| <= R are measured: sd is 1-Lipschitz, so the
    others cannot reach h > 0 along the plan (their h stays below 0 and below max(h_0, eps)).
    ``sd0``: (M, K) sd(x_0) to every obstacle if already known."""
    pts = plan_points(point, heading, v, w, plan, lookahead, track_width, accel, dt)
    m, k1 = pts.shape[:2]
    reach = np.max(np.linalg.norm(pts - point[:, None, :], axis=2), axis=1)
    if sd0 is None:
        sd0 = signed_distance(point, obstacles)  # (M, K)
    i, k = np.nonzero(sd0 - reach[:, None] <= inflation[:, None])
    depth = np.full(m, -np.inf)
    if len(i):
        j = np.repeat(np.arange(k1)[None, :], len(i), axis=0).reshape(-1)
        ii, kk = np.repeat(i, k1), np.repeat(k, k1)
        sd = proximity_pairs(pts[ii, j], kk, obstacles).distance
        np.maximum.at(depth, ii, inflation[ii] - sd)
    return depth


def stop_step(v: np.ndarray, w: np.ndarray, plan: np.ndarray | int, track_width: np.ndarray, accel: np.ndarray,
              dt: float) -> tuple[np.ndarray, np.ndarray]:
    """(v, w) of the stop plan ``plan``'s next step from the command (v, w)."""
    vk, wk = plan_speeds(v, w, plan, track_width, accel, dt, 1)
    return vk[:, 1], wk[:, 1]


GRID = 5  # wheel targets per wheel across the rate box among the guard's options (module doc)
BLEND = (0.25, 0.5, 0.75)  # and blends of the stop step with the QP's command


def guard_commands(point: np.ndarray, heading: np.ndarray, command: np.ndarray, u_prev: np.ndarray,
                   prev_heading: np.ndarray | None, prev_plan: np.ndarray, lookahead: np.ndarray,
                   track_width: np.ndarray, accel: np.ndarray, rim_cap: np.ndarray, dt: float,
                   inflation: np.ndarray, obstacles: ObstacleSet) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The guard of the module doc for M agents (all rate-limited differential drives with obstacle
    rows): (commands (M, 2), (M,) bool "replaced", (M,) the plan recorded for the command).

    ``point``, ``heading``: now; ``command``: the QP's (or fallback's) point velocity; ``u_prev``,
    ``prev_heading``, ``prev_plan``: the command in force, the headings it was mapped at (None: at
    rest) and its recorded plan; ``rim_cap`` (M,) the wheel rim speed limit, m/s.
    """
    m = len(point)
    v_c, w_c = point_velocity_to_unicycle(command, heading, lookahead)
    sd0 = signed_distance(point, obstacles)  # (M, K)
    bound = np.maximum(inflation - sd0.min(axis=1), STOP_TOLERANCE)
    plan, depth_c = best_plan(point, heading, v_c, w_c, lookahead, track_width, accel, dt, inflation, obstacles, sd0)
    bad = depth_c > bound
    out = np.array(command, dtype=float, copy=True)
    replaced = np.zeros(m, dtype=bool)
    if not np.any(bad):
        return out, replaced, plan
    b = np.flatnonzero(bad)
    nb = len(b)
    half_b = 0.5 * track_width[b]
    if prev_heading is None:
        v_p, w_p = np.zeros(nb), np.zeros(nb)
    else:
        v_p, w_p = point_velocity_to_unicycle(u_prev[b], prev_heading[b], lookahead[b])
    v_s, w_s = stop_step(v_p, w_p, prev_plan[b], track_width[b], accel[b], dt)
    # the options, as rim speeds (nb, O, 2): the stop step, blends toward the command, a grid of the rate box
    rim = lambda v, w: np.stack([v - w * half_b, v + w * half_b], axis=-1)  # noqa: E731
    r_s, r_c, r_p = rim(v_s, w_s), rim(v_c[b], w_c[b]), rim(v_p, w_p)
    lam = np.asarray(BLEND)[None, :, None]
    blends = (1.0 - lam) * r_s[:, None, :] + lam * r_c[:, None, :]
    g = np.linspace(-1.0, 1.0, GRID)
    offs = np.stack(np.meshgrid(g, g, indexing="ij"), axis=-1).reshape(-1, 2)  # (G^2, 2)
    cap = rim_cap[b][:, None, None]
    grid = np.clip(r_p[:, None, :] + (accel[b] * dt)[:, None, None] * offs[None], -cap, cap)
    opts = np.concatenate([r_s[:, None, :], blends, grid], axis=1)  # (nb, O, 2)
    n_opt = opts.shape[1]
    ov = 0.5 * (opts[..., 0] + opts[..., 1])
    ow = (opts[..., 1] - opts[..., 0]) / (2.0 * half_b[:, None])
    rep = lambda x: np.repeat(x, n_opt, axis=0)  # noqa: E731
    o_plan, o_depth = best_plan(rep(point[b]), rep(heading[b]), ov.reshape(-1), ow.reshape(-1), rep(lookahead[b]),
                                rep(track_width[b]), rep(accel[b]), dt, rep(inflation[b]), obstacles, rep(sd0[b]))
    o_plan, o_depth = o_plan.reshape(nb, n_opt), o_depth.reshape(nb, n_opt)
    u_o = unicycle_to_point_velocity(ov.reshape(-1), ow.reshape(-1), rep(heading[b]), rep(lookahead[b]))
    dist = np.linalg.norm(u_o.reshape(nb, n_opt, 2) - command[b][:, None, :], axis=2)
    clear = o_depth <= bound[b][:, None]
    score = np.where(clear, dist, np.inf)
    pick = np.where(np.any(clear, axis=1), np.argmin(score, axis=1), np.argmin(o_depth, axis=1))
    keep = ~np.any(clear, axis=1) & (depth_c[b] <= o_depth[np.arange(nb), pick])  # nothing clear and no better
    rows = np.arange(nb)
    u_pick = u_o.reshape(nb, n_opt, 2)[rows, pick]
    out[b[~keep]] = u_pick[~keep]
    replaced[b[~keep]] = True
    plan[b[~keep]] = o_plan[rows, pick][~keep]
    return out, replaced, plan


def best_plan(point: np.ndarray, heading: np.ndarray, v: np.ndarray, w: np.ndarray, lookahead: np.ndarray,
              track_width: np.ndarray, accel: np.ndarray, dt: float, inflation: np.ndarray,
              obstacles: ObstacleSet, sd0: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(M,) the stop plan that goes least deep from the command (v, w) (ties: ``BRAKE``), and its depth;
    ``sd0`` (M, K) sd(x_0).  Both plans in one rollout (rows stacked plan by plan)."""
    m = len(point)
    tile = lambda x: np.concatenate([x] * N_PLANS, axis=0)  # noqa: E731
    plans = np.repeat(np.arange(N_PLANS), m)
    depths = plan_depth(tile(point), tile(heading), tile(v), tile(w), plans, tile(lookahead), tile(track_width),
                        tile(accel), dt, tile(inflation), obstacles, tile(sd0)).reshape(N_PLANS, m).T
    plan = np.argmin(depths, axis=1)
    return plan, depths[np.arange(m), plan]
