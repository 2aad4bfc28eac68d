"""The reach and braking formulas of the controller, each written once.

Robust reach between controlled points (Lemma 5, with the near-identity offsets l of
differential-drive robots and a margin for the tracking error):

    D_ij = d_s + eps + l_i + l_j + m + sigma_j

with d_s, eps and m (safety distance, measurement error bound, tracking margin) from the
observer i's parameters, and sigma_j the surprise margin of j (0 when j avoids others).
h~_ij = D_ij^2 - |x_i - x^_j|^2 <= 0 then keeps the true controlled points d_s + l_i + l_j
apart, and so the wheel-axle centres d_s apart.

Braking speed: the closing speed from which braking at a, starting one control period dt
late, stops within a gap g (the positive root of s dt + s^2 / (2 a) = g):

    s_brake(g, a) = a (sqrt(dt^2 + 2 g / a) - dt)

It bounds the pair rows (:func:`braking_slack_bound_one`), the damped goal approach and the
automatic speed cap (:func:`speed_cap`).

Every function keeps the floating-point operation order of the formulas above, so the
controller's rows are bitwise reproducible.
"""

from __future__ import annotations

import numpy as np
from numba import njit, vectorize

from ..robots import DIFFDRIVE, RobotParams

SPEED_CAP_FLOOR = 0.1  # m/s: the automatic cap never goes below this (tiny R_s - D)
CLOSURE_SPEED_CAP = 1e3  # m/s: the largest speed counted in the cap's one-period closure


@vectorize(cache=True)
def pair_reach(safety_distance, measurement_error, lookahead_i, lookahead_j, tracking_margin, surprise_j):
    """(P,) robust reach D_ij = d_s + eps + l_i + l_j + m + sigma_j (module doc), in m (a compiled
    ufunc: arrays from numpy code, scalars inside kernels)."""
    return safety_distance + measurement_error + lookahead_i + lookahead_j + tracking_margin + surprise_j


@njit(cache=True)
def pair_reach_array(safety_distance, measurement_error, lookahead_i, lookahead_j, tracking_margin, surprise_j):
    """:func:`pair_reach` over (P,) float64 arrays, for numpy callers: a compiled loop, loaded from
    numba's cache in a few ms (the ufunc's own numpy entry builds a wrapper in every process, 60 ms)."""
    out = np.empty(safety_distance.shape[0])
    for p in range(safety_distance.shape[0]):
        out[p] = pair_reach(safety_distance[p], measurement_error[p], lookahead_i[p], lookahead_j[p],
                            tracking_margin[p], surprise_j[p])
    return out


def like_pair_reach(safety_distance: float, measurement_error: float, lookahead: float,
                    tracking_margin: float) -> float:
    """D between two agents with the same parameters that both avoid (sigma = 0): d_s + eps + 2 l + m."""
    return safety_distance + measurement_error + 2.0 * lookahead + tracking_margin


@vectorize(cache=True)
def braking_speed(gap, accel, dt):  # (np.ndarray | float, np.ndarray | float, float) -> np.ndarray | float
    """s_brake = a (sqrt(dt^2 + 2 g / a) - dt), elementwise (module doc); needs g >= 0, 0 < a < inf.
    A compiled ufunc: callable on arrays and scalars from numpy code and inside numba kernels."""
    return accel * (np.sqrt(dt * dt + 2.0 * gap / accel) - dt)


@njit(cache=True)
def braking_speed_array(gap, accel, dt):  # ((P,) float64, (P,) float64, float) -> (P,)
    """:func:`braking_speed` over (P,) arrays, for numpy callers (a compiled loop: see :func:`pair_reach_array`)."""
    out = np.empty(gap.shape[0])
    for p in range(gap.shape[0]):
        out[p] = braking_speed(gap[p], accel[p], dt)
    return out


def braking_gap(speed: float, accel: float, dt: float) -> float:
    """The gap g with s_brake(g, a) = ``speed``: ((s + a dt)^2 - (a dt)^2) / (2 a), the inverse of
    :func:`braking_speed` (for the sensing radius that gives a speed cap); needs 0 < a < inf."""
    return ((speed + accel * dt) ** 2 - (accel * dt) ** 2) / (2.0 * accel)


def stop_speed(gap: float, a_pair: float, dt: float) -> float:
    """Closing speed from which a pair braking at a_pair (after one period) stops within ``gap``;
    0 if the gap is not positive."""
    if gap <= 0:
        return 0.0
    return float(braking_speed_array(np.array([gap], dtype=float), np.array([a_pair], dtype=float), float(dt))[0])


def brake_capability(robot: RobotParams, accel_limit: float) -> float:
    """Isotropic braking capability (m/s^2) of the controlled point under the rate rows.

    Diffdrive: the rate box |dw_L|, |dw_R| <= a / r per second is, in point-velocity space, a
    rhombus with half-axes a (forward) and c a (lateral), c = 2 l / b; its inscribed circle has
    radius a c / sqrt(1 + c^2).  Holonomic: the box |du_x|, |du_y| <= a contains the disc of
    radius a.  inf without a limit.
    """
    if accel_limit <= 0:
        return float("inf")
    if robot.kind == DIFFDRIVE:
        c = 2.0 * robot.lookahead / robot.track_width
        return float(accel_limit * c / np.hypot(1.0, c))
    return float(accel_limit)


def speed_cap(speed_limit: float, brake: float, v_model: float, sensing_radius: float, measurement_error: float,
              reach: float, dt: float) -> float:
    """Cap (m/s) on the controlled point's speed.

    ``speed_limit > 0``: that value.  Otherwise, for an agent with a finite braking capability
    a_b, the automatic cap: two such agents approaching head-on at the cap v are first sensed at
    R_s; within one period they close by at most 2 v_max dt more (v_max = ``v_model``, counted up
    to ``CLOSURE_SPEED_CAP``), then their pair row must brake the closing speed 2 v to zero within
    the estimated gap R_s - eps - D - 2 v_max dt (D = ``reach``, the reach to a like neighbour),
    so 2 v = stop_speed(that gap, 2 a_b); never below ``SPEED_CAP_FLOOR``.  inf without a limit.
    """
    if speed_limit > 0:
        return speed_limit
    if np.isfinite(brake):
        gap = sensing_radius - measurement_error - reach - 2.0 * min(v_model, CLOSURE_SPEED_CAP) * dt
        return max(0.5 * stop_speed(gap, 2.0 * brake, dt), SPEED_CAP_FLOOR)
    return np.inf


def surprise_margin(avoids: bool, accel_limit: float, max_speed: float, robot: RobotParams, dt: float) -> float:
    """How much closer (m) than its observers foresaw an agent that ignores others can come in one
    control period; 0 for agents that avoid (both rows of such a pair act).

    A row built at t_k uses the neighbour's velocity then; within the period the neighbour may
    change it by up to min(2 v_max, a_pt dt) (a reversal at top speed, or its acceleration limit:
    a_pt is the rate box's farthest corner, a sqrt(1 + c^2) with c = 2 l / b for a differential
    drive, a sqrt(2) for a holonomic robot), so it closes up to that times dt more.  0 if that
    is not finite.
    """
    if avoids:
        return 0.0
    if accel_limit > 0:
        c = 2.0 * robot.lookahead / robot.track_width if robot.kind == DIFFDRIVE else 1.0
        a_pt = accel_limit * np.hypot(1.0, c)  # the rate box's farthest corner
        dv = min(2.0 * max_speed, a_pt * dt)
    else:
        dv = 2.0 * max_speed
    return dv * dt if np.isfinite(dv) else 0.0


@vectorize(cache=True)
def pair_brake_accel(brake_i, brake_j):  # (np.ndarray, np.ndarray) -> np.ndarray
    """Braking capability of a pair, a_p = a_i + min(a_i, a_j): i brakes fully, j at most as hard.
    A compiled ufunc (compiled, or loaded from the cache, on first use): elementwise on arrays, callable inside numba kernels."""
    return brake_i + (brake_i if brake_i <= brake_j else brake_j)


@vectorize(cache=True)
def avoiding_pair_brake_accel(brake_i, brake_j):  # (np.ndarray, np.ndarray) -> np.ndarray
    """Braking capability of a pair whose neighbour j avoids too, as i's rows count it:

        a_p = 2 a_i                     if a_i <= a_j  (i the weaker braker: :func:`pair_brake_accel`)
        a_p = a_j + a_j (a_j / a_i)     if a_i >  a_j  (i the stronger one; a_j for a_i = inf)

    The weaker braker's rows bound the pair's closing speed by s_brake(g, 2 a_j) and it can change
    its velocity only slowly; the stronger one keeps the closing speed under s_brake(g, a_j + a_j^2 / a_i),
    which is less, so that the weaker robot's rows stay within its rate box when the stronger one
    presses on its own rows.  Equal capabilities give 2 a, as before.  A compiled ufunc, like
    :func:`pair_brake_accel`."""
    if brake_i <= brake_j:
        return brake_i + brake_i
    return brake_j + brake_j * (brake_j / brake_i)


@njit(cache=True)
def braking_slack_bound_one(dist, reach, a_pair, dt):
    """Upper slack bound that makes pair row (11e) read "closing speed <= s_brake(gap)", for one pair
    (scalars; called by the pair kernel, :mod:`.pair_kernel`).

    With g = |r| - D the estimated gap, the row -2 r.v + h~ delta <= ... allows a closing speed of
    delta (|r|^2 - D^2) / (2 |r|); the bound delta <= 2 |r| s_brake(g, a_p) / (|r|^2 - D^2) makes
    that the speed from which the pair still stops within g.  inf where a_p is not finite or
    g <= 0 (the row then keeps ``slack_max``, the paper's form).
    """
    gap = dist - reach
    if np.isfinite(a_pair) and gap > 0:
        return 2.0 * dist * braking_speed(gap, a_pair, dt) / (dist * dist - reach * reach)
    return np.inf


@njit(cache=True)
def lift_cap_one(gap, budget, a_pair, dt):
    """The cap of :func:`lift_cap` for one pair (scalars; for numba kernels)."""
    if np.isfinite(a_pair) and a_pair > 0 and budget > 0:
        gb = gap + budget
        return braking_speed(gb if gb >= 0.0 else 0.0, a_pair, dt) - braking_speed(gap if gap >= 0.0 else 0.0, a_pair, dt)
    return 0.0


@njit(cache=True)
def lift_cap(gap, budget, a_pair, dt):  # (np.ndarray, np.ndarray, np.ndarray, float) -> np.ndarray
    """(P,) m/s: the most the reachable floor may raise a pair row's allowed closing speed
    (:mod:`.reachability`), s_brake(max(g + beta, 0), a_p) - s_brake(max(g, 0), a_p) with g the
    estimated gap |r| - D (negative inside the reach) and beta = ``budget`` (m); 0 where a_p is
    not finite or beta <= 0.  The row then allows at most s_brake(max(g + beta, 0)): the braking
    row of the same pair with the reach D - beta."""
    out = np.empty(gap.shape[0])
    for k in range(gap.shape[0]):
        out[k] = lift_cap_one(gap[k], budget[k], a_pair[k], dt)
    return out
