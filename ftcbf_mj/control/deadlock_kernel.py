"""The deadlock monitor's per-step arithmetic, compiled (numba): stall detection, episodes, bias.

One call does what :meth:`.deadlock.DeadlockMonitor.apply` documents (the formulas are in the
module doc of :mod:`.deadlock`; this is their only copy), agent by agent, in three loops:

1. per agent: t = -grad V / |grad V|, progress = v . t, the speed rule's timer and flags,
   togo = 2 max(V, 0) / |grad V|, f_i = clip(togo / R_s, 0, 1) (1 toward a waypoint), the
   progress rule over the window W (ring buffer of togo), the episodes (start, keep, end, side;
   an episode ends carried once togo exceeds its value at the episode's start, or at the latest
   target change, by ``CARRIED`` R_s, and ends on an excursion once the agent's path since the
   episode's start, the sum of |v| dt, exceeds ``EXCURSION`` R_s while togo has not fallen by
   ``CARRIED`` R_s);
2. per sensed pair (i sees j), the anticipation weight
   w_i = sum_j clip(1 - (|r| - D_ij) / (R_s - D_ij), 0, 1) max(0, r . t_i / |r|), r = x^_j - x_i,
   over the neighbours whose estimated speed |v^_j| is at least s_i (``anticipation_min_speed``) and,
   toward the goal, whose gap |r| - D_ij is under togo_i (a neighbour beyond the goal is not in the way);
3. per agent: v_f -= s_i b(tau) P R(-90 deg) t (deadlocked) and v_f -= a_i min(1, w_i) f_i P R(-90 deg) t
   (anticipation), P = min((q + w_1 max(delta_1, 0)) |grad V| / max(c, 1e-12), MAX_PULL); the
   deadlock bias's P is also at most w_v max(s*, 0) where |grad V| > 1e-12 and c > 0, s* the CLF
   row's preferred speed (``clf_kernel.preferred_speed``; :mod:`.deadlock`).

The operations are those of the numpy code they replaced, in the same order (IEEE double, no
fast-math), so every result is the same to the bit.  State arrays are updated in place; the
flags ``stalled`` and ``deadlocked`` are written into the arrays passed (new ones each step).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from .clf_kernel import preferred_speed

MAX_PULL = 1e6  # cap of the bias scale (V -> 0 at the goal boundary)
CARRIED = 0.4  # x R_s: an episode whose agent got this much farther from its goal ends, the side flipped
EXCURSION = 0.6  # x R_s: an episode whose agent travelled this far without getting CARRIED R_s nearer ends, flipped
MOVING = 4.0  # x deadlock_speed: faster than this an agent (or, to the anticipation, a neighbour) is moving


@njit(cache=True)
def deadlock_step(grad, V, vel, coef, v_f, final, pair_i, anticipate, pair_r, pair_reach, pair_v, k, dt,
                  deadlock_speed, deadlock_time, sensing_radius, max_speed, stall_fraction, stall_progress,
                  deadlock_bias, deadlock_growth, deadlock_bias_max, episode_max, anticipation,
                  anticipation_min_speed, avoids, q, w_clf, w_input, decay, v_w,
                  last_delta1, win, since, stall, slow, arrived, togo_buf, episode_age, episode_end, side,
                  episode_togo, episode_path, deadlocked, stalled_out, deadlocked_out):
    """One step of the monitor (module doc); ``k`` this step's index, the ring buffer's row k % rows;
    ``pair_i`` the observers of the sensed pairs (in sight), and with ``anticipate`` their offsets
    ``pair_r`` = x^_j - x_i, reaches D_ij and estimated velocities ``pair_v`` = v^_j for the anticipation;
    ``decay`` (N,) the CLF row's a_1 V^g_1 + a_2 V^g_2 and ``v_w`` (N,) the cost's weight on v."""
    n = V.shape[0]
    insight = np.zeros(n, dtype=np.bool_)
    for p in range(pair_i.shape[0]):
        insight[pair_i[p]] = True
    rows = togo_buf.shape[0]
    tx = np.empty(n)
    ty = np.empty(n)
    gnorm = np.empty(n)
    fade = np.empty(n)
    within = np.empty(n)  # the gap under which a neighbour counts in the anticipation (togo; inf to a waypoint)
    away = np.empty(n, dtype=np.bool_)
    for i in range(n):
        gx, gy = grad[i, 0], grad[i, 1]
        g = math.sqrt(gx * gx + gy * gy)
        gnorm[i] = g
        m = g if g > 1e-12 else 1e-12
        tx[i] = -gx / m
        ty[i] = -gy / m
        progress = vel[i, 0] * tx[i] + vel[i, 1] * ty[i]
        aw = (V[i] > 0) and (g > 1e-12)
        away[i] = aw
        speed = math.sqrt(vel[i, 0] * vel[i, 0] + vel[i, 1] * vel[i, 1])
        ds = deadlock_speed[i]
        st = (progress < ds) and (speed < MOVING * ds) and aw and (last_delta1[i] > 0)
        stall[i] = stall[i] + dt if st else 0.0
        moving = progress > MOVING * ds
        sl = ((slow[i] and not moving and aw) or (stall[i] >= deadlock_time[i])) and aw
        slow[i] = sl
        togo = 2.0 * max(V[i], 0.0) / m if g > 1e-12 else 0.0
        if final[i]:
            f = togo / sensing_radius[i]
            fade[i] = min(max(f, 0.0), 1.0)
            within[i] = togo
        else:
            fade[i] = 1.0
            within[i] = np.inf
        # the progress rule (window W, ring buffer of togo)
        W = win[i]
        old = togo_buf[(k - W) % rows, i]
        ms = max_speed[i] if math.isfinite(max_speed[i]) else 1e3
        reach = ms * W * dt
        need = stall_fraction[i] * min(old, reach)
        if V[i] <= 0 and final[i]:
            arrived[i] = True
        by_progress = (V[i] > 0) and (k - since[i] >= W) and (old - togo < need) and not arrived[i]
        togo_buf[k % rows, i] = togo
        stalled_i = by_progress if stall_progress[i] else sl
        stalled_out[i] = stalled_i
        # episodes
        on = (deadlock_bias[i] > 0) and aw and insight[i] and avoids[i]
        limit = episode_max[i] if episode_max[i] > 0 else np.inf
        timed_out = episode_age[i] >= limit
        dl = deadlocked[i]
        if since[i] == k:
            episode_togo[i] = togo  # a new target: togo jumps by the next leg, which is not being carried
        if dl:
            episode_path[i] += speed * dt
        carried = dl and (togo - episode_togo[i] > CARRIED * sensing_radius[i])
        excursion = (dl and episode_path[i] > EXCURSION * sensing_radius[i]
                     and togo > episode_togo[i] - CARRIED * sensing_radius[i])
        keep = dl and on and not moving and not timed_out and not carried and not excursion
        start = stalled_i and on and not dl and (k - episode_end[i] >= W)
        ended = dl and not keep
        if ended:
            episode_end[i] = k
            if on and not moving and (timed_out or carried or excursion):
                side[i] = -side[i]
            else:
                side[i] = 1.0
        if start:
            episode_togo[i] = togo
            episode_path[i] = 0.0
        if stall_progress[i]:
            now = keep or start
        else:
            now = sl and (deadlock_bias[i] > 0) and aw
        deadlocked_out[i] = now
        episode_age[i] = episode_age[i] + dt if now else 0.0
    # anticipation weights over the sensed pairs
    w = np.zeros(n)
    anticipate = anticipate and pair_i.shape[0] > 0
    if anticipate:
        for p in range(pair_i.shape[0]):
            i = pair_i[p]
            smin = anticipation_min_speed[i]
            if smin > 0.0 and pair_v[p, 0] * pair_v[p, 0] + pair_v[p, 1] * pair_v[p, 1] < smin * smin:
                continue  # a parked or stalled neighbour: not someone to pass on the right
            rx, ry = pair_r[p, 0], pair_r[p, 1]
            dist = max(math.sqrt(rx * rx + ry * ry), 1e-9)
            D = pair_reach[p]
            if dist - D >= within[i]:
                continue  # beyond the goal: parked there, say, it is not in the way
            prox = 1.0 - (dist - D) / max(sensing_radius[i] - D, 1e-9)
            prox = min(max(prox, 0.0), 1.0)
            ahead = max((rx * tx[i] + ry * ty[i]) / dist, 0.0)
            w[i] += prox * ahead
        for i in range(n):
            w[i] = min(w[i], 1.0) * fade[i]
    # the cost terms: bias of the deadlocked agents, then the anticipation
    for i in range(n):
        dlk = deadlocked_out[i]
        ant = anticipate and away[i] and (w[i] > 0) and (anticipation[i] > 0) and avoids[i]
        if not (dlk or ant):
            continue
        pull = (q[i] + w_clf[i] * max(last_delta1[i], 0.0)) * gnorm[i] / max(coef[i], 1e-12)
        pull = min(pull, MAX_PULL)
        if dlk:
            bias_pull = pull  # at most the CLF row's own preferred speed (module doc)
            if gnorm[i] > 1e-12 and coef[i] > 0:
                s_star = preferred_speed(coef[i], gnorm[i], decay[i], q[i], w_input[i], w_clf[i])
                bias_pull = min(pull, v_w[i] * max(s_star, 0.0))
            b0 = deadlock_bias[i]
            b = min(b0 * (1.0 + deadlock_growth[i] * episode_age[i]),
                    max(b0 + fade[i] * (deadlock_bias_max[i] - b0), b0))
            s = side[i] * b * bias_pull
            v_f[i, 0] -= s * ty[i]
            v_f[i, 1] -= s * (-tx[i])
        if ant:
            s = anticipation[i] * w[i] * pull
            v_f[i, 0] -= s * ty[i]
            v_f[i, 1] -= s * (-tx[i])
