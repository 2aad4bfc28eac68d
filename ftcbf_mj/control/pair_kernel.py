"""The pair rows of QP (11) written into the batch, compiled (numba): the only copy of their formulas.

:func:`observer_order` sorts the constrained pairs by observer, nearest first (a stable sort, so
equal distances keep their order: the order of ``np.lexsort((dist, i))``); :func:`pair_geometry` gives every sensed pair's offset, distance, reach and whether it is constrained
(the formulas of :mod:`.reach` and :mod:`.cooperation`, called per pair); :func:`write_pair_rows`
writes the rows.

``pair_braking = "asymmetric"`` (the observer's key, the default) acts on pairs of avoiding agents of
which one is *stronger*: it brakes harder (``brake_accel``) and its top speed (``max_speed``, at most
its speed cap) is higher.  The weaker robot's rows and speed cap are sized for neighbours no faster
than itself, and it can change its velocity only slowly; so

* the stronger observer counts the pair's braking as :func:`.reach.avoiding_pair_brake_accel`
  (a_j + a_j^2 / a_i, less than the 2 a_j of the weaker robot's rows), leaving it room;
* the stronger observer never drops the weaker neighbour by the cooperative test (this one also
  when the weaker neighbour does not avoid): its velocity may jump toward the neighbour the moment
  it is dropped;
* the weaker observer's rows feed the stronger neighbour's latest velocity forward, not the larger of
  it and the filtered one: a neighbour that has just braked is within eps_v of its latest velocity,
  and the filter would hold it at its old speed for several periods.

Every other pair (and every pair with ``"symmetric"``) counts a_i + min(a_i, a_j)
(:func:`.reach.pair_brake_accel`), as before:

For the constrained pairs in ``order`` (sorted by observer, nearest first: :func:`.pair_rows.pair_rows`),
with r = x_i - x^_j, d = |r|, D the reach and h~ = D^2 - d^2 (module doc of :mod:`.pair_rows`):

* slots: each pair takes 1 slot, or 2 for cone rows (h~ > 0, inside_robust, d > 1e-9, and the
  neighbour ignores others or d < D - eps); a pair whose slots end beyond ``max_neighbors`` is
  dropped (overflow) and its ``constrained`` flag cleared;
* row (11e): A = -2 r, c = h~, b = -2 max(r . v^_j, r . v^_j,latest) - 2 d eps_v, slack in
  [slack_min, min(slack_max, braking_slack_bound_one)], weight w_n, with the pair's braking
  capability above ("latest" alone against a stronger neighbour);
* cone rows, for both edge directions u = R(+-beta) r / d, sin beta = min(rho / d, sin BETA_MAX):
  A = -u, c = -1, b = -max(u . v^_j, u . v^_j,latest) - eps_v - s_rec, slack in [0, s_rec],
  s_rec = min(recovery_gain (D - d), RECOVERY_SPEED_FRACTION v_max), weight ``recovery_weight``;
* the reachable floor's cap of every slot (:func:`.reach.lift_cap_one`, beta = reach_budget eps:
  a set's unused margin eps - rho is kept as slack, :mod:`.reachability`) when ``cap_on``.

"latest" counts only for observers with ``worst_velocity``.  The operations are those of the
numpy code they replaced, in the same order (IEEE double, no fast-math), so every row is the
same to the bit.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from .cooperation import constrained_mask, cooperative_one, guard_distance
from .reach import avoiding_pair_brake_accel, braking_slack_bound_one, lift_cap_one, pair_brake_accel, pair_reach


@njit(cache=True, inline="always")
def _stronger(brake_a, speed_a, brake_b, speed_b):
    """Robot a brakes harder and has a higher top speed than robot b (module doc: the only copy)."""
    return brake_a > brake_b and speed_a > speed_b


@njit(cache=True)
def pair_geometry(pair_i, pair_j, own_position, own_velocity, est_position, est_velocity, safety_distance,
                  measurement_error, lookahead, tracking_margin, use_surprise, surprise, coop_gain, max_speed,
                  guard_factor, policy, cooperative_flag, avoids, dt, brake_accel, asymmetric):
    """Every sensed pair's r = x_i - x^_j (P, 2), |r|, reach D_ij and whether it enters i's QP (an
    avoiding observer, and the policy's test: :mod:`.cooperation`; with ``asymmetric[i]`` a weaker
    neighbour, module doc, is never dropped), (P,) each."""
    n = pair_i.shape[0]
    r = np.empty((n, 2))
    dist = np.empty(n)
    reach = np.empty(n)
    constrained = np.empty(n, dtype=np.bool_)
    for p in range(n):
        i, j = pair_i[p], pair_j[p]
        D = pair_reach(safety_distance[i], measurement_error[i], lookahead[i], lookahead[j], tracking_margin[i],
                       surprise[j] if use_surprise[i] else 0.0)
        rx, ry = own_position[i, 0] - est_position[p, 0], own_position[i, 1] - est_position[p, 1]
        d = math.sqrt(rx * rx + ry * ry)
        coop = cooperative_one(rx, ry, own_velocity[i, 0] - est_velocity[p, 0], own_velocity[i, 1] - est_velocity[p, 1],
                               D, coop_gain[i])
        guard = guard_distance(D, measurement_error[i], max_speed[i], max_speed[j], dt, guard_factor[i])
        r[p, 0], r[p, 1] = rx, ry
        dist[p], reach[p] = d, D
        # a weaker neighbour, avoiding or not, is never dropped (module doc)
        kept = asymmetric[i] and _stronger(brake_accel[i], max_speed[i], brake_accel[j], max_speed[j])
        constrained[p] = constrained_mask(policy[i], coop and not kept, d, guard, cooperative_flag[j]) and avoids[i]
    return r, dist, reach, constrained


@njit(cache=True, inline="always")
def _closing(dx, dy, vh, vr, p, worst):
    """Largest speed of the neighbour along (dx, dy) the rows allow for (filtered, and latest where ``worst``)."""
    a = dx * vh[p, 0] + dy * vh[p, 1]
    b = dx * vr[p, 0] + dy * vr[p, 1] if worst else a
    return a if a >= b else b


@njit(cache=True)
def write_pair_rows(order, pair_i, pair_j, r, dist, reach, vhat, vrec, radius, use_radius,
                    cap_on, cap_out, constrained, pair_base, max_neighbors, measurement_error, avoids, inside_robust,
                    worst_velocity, velocity_error, slack_min, slack_max, brake_accel, w_pair, recovery_gain,
                    max_speed, recovery_weight, reach_budget, sin_beta_max, recovery_fraction, dt, row_kind,
                    A, b, c, has_slack, active, kind, slack_lo, slack_hi, slack_w, slack_f, neighbor, n_pair, asymmetric):
    """Rows of the pairs ``order`` into the batch arrays (module doc); ``radius`` (P,) the disc radius
    around each estimate where ``use_radius`` (else eps); ``asymmetric`` (N,) the observers with
    ``pair_braking = "asymmetric"``.
    Counts the rows per observer into ``n_pair``; returns the overflow."""
    overflow = 0
    used = 0
    prev = -1
    for k in range(order.shape[0]):
        p = order[k]
        i = pair_i[p]
        j = pair_j[p]
        if i != prev:
            used = 0
            prev = i
        D = reach[p]
        d = dist[p]
        h = D * D - d * d
        eps = measurement_error[i]
        deep = (not avoids[j]) or (d < D - eps)
        inside = (h > 0) and deep and inside_robust[i] and (d > 1e-9)
        width = 2 if inside else 1
        offset = used
        used += width
        if offset + width > max_neighbors[i]:
            overflow += 1
            constrained[p] = False
            continue
        col = pair_base + offset
        rad = radius[p] if use_radius else eps
        worst = worst_velocity[i]
        mixed = avoids[j] and asymmetric[i]
        if mixed and _stronger(brake_accel[i], max_speed[i], brake_accel[j], max_speed[j]):  # module doc
            a_pair = avoiding_pair_brake_accel(brake_accel[i], brake_accel[j])
        else:
            a_pair = pair_brake_accel(brake_accel[i], brake_accel[j])
        if cap_on:
            cap = lift_cap_one(d - D, reach_budget[i] * eps, a_pair, dt)
            cap_out[i, col] = cap
            if inside:
                cap_out[i, col + 1] = cap
        rx, ry = r[p, 0], r[p, 1]
        e_v = velocity_error[i]
        vh = vhat
        if worst and mixed and _stronger(brake_accel[j], max_speed[j], brake_accel[i], max_speed[i]):
            worst, vh = False, vrec  # j the stronger one: its latest velocity alone (module doc)
        if not inside:
            bound = braking_slack_bound_one(d, D, a_pair, dt)
            hi = slack_max[i] if slack_max[i] <= bound else bound
            A[i, col, 0] = -2.0 * rx
            A[i, col, 1] = -2.0 * ry
            c[i, col] = h
            b[i, col] = -2.0 * _closing(rx, ry, vh, vrec, p, worst) - 2.0 * d * e_v
            slack_lo[i, col] = slack_min[i]
            slack_hi[i, col] = hi
            slack_w[i, col] = w_pair[i]
        else:
            ux, uy = rx / d, ry / d
            sb = rad / d
            sin_b = sb if sb <= sin_beta_max else sin_beta_max
            cos_b = math.sqrt(1.0 - sin_b * sin_b)
            rec = recovery_gain[i] * (D - d)
            top = recovery_fraction * max_speed[i]
            s_rec = rec if rec <= top else top
            for side in range(2):
                sg = 1.0 if side == 0 else -1.0
                ex = ux * cos_b - sg * uy * sin_b
                ey = sg * ux * sin_b + uy * cos_b
                cc = col + side
                A[i, cc, 0] = -ex
                A[i, cc, 1] = -ey
                c[i, cc] = -1.0
                b[i, cc] = -_closing(ex, ey, vh, vrec, p, worst) - e_v - s_rec
                slack_lo[i, cc] = 0.0
                slack_hi[i, cc] = s_rec
                slack_w[i, cc] = recovery_weight[i]
        for cc in range(col, col + width):
            has_slack[i, cc] = True
            active[i, cc] = True
            kind[i, cc] = row_kind
            slack_f[i, cc] = 0.0
            neighbor[i, cc] = j
        n_pair[i] += 1
    return overflow


@njit(cache=True)
def _nearer(a, b):
    """a sorts before b: NaN after every number (np.lexsort's order)."""
    return a < b or (a == a and b != b)


@njit(cache=True)
def observer_order(sel, pair_i, dist):
    """``sel`` (ascending pair indices) sorted by observer, then distance, stably (module doc); the
    pairs come sorted by observer (:func:`ftcbf_mj.proximity.directed_pairs`), so each observer's
    run is insertion-sorted in place.  Returns (order, ok): ok False if ``pair_i[sel]`` is not
    nondecreasing (the caller then sorts in full)."""
    m = sel.shape[0]
    order = sel.copy()
    for k in range(1, m):
        if pair_i[sel[k]] < pair_i[sel[k - 1]]:
            return order, False
    start = 0
    while start < m:
        stop = start + 1
        while stop < m and pair_i[order[stop]] == pair_i[order[start]]:
            stop += 1
        for k in range(start + 1, stop):
            v = order[k]
            q = k - 1
            while q >= start and _nearer(dist[v], dist[order[q]]):
                order[q + 1] = order[q]
                q -= 1
            order[q + 1] = v
        start = stop
    return order, True
