"""The slack coefficient c of the fixed-time CLF row (11c), compiled (numba): the only copy of its formulas.

Per agent, from V, grad V (g = |grad V|) and the decay a_1 V^g_1 + a_2 V^g_2 (module doc of
:mod:`.rows`: "Far goals", "Keeping the goal direction", "Stoppable near the goal"):

1. capped normalisation: c = min(V, L g / 2) where V > 0 (c = V where L = inf or V <= 0);
2. direction cap (holonomic agents with a finite L, V > 0, g > 1e-12, c > 0): with
   t = grad V / g, v_ref = max(SPEED_MARGIN u_max / max(|t_x|, |t_y|, 1e-12), q / (2 sqrt(w_u w_1)));
   for a differential drive with nothing in sight (half-axes a, c of its wheel diamond in
   ``lone_diamond``, heading h; finite L, V > 0, g > 1e-12, c > 0): with t_f = t . (cos h, sin h)
   and t_l = t . (-sin h, cos h), v_ref = SPEED_MARGIN / max(|t_f| / a + |t_l| / c, 1e-12);
3. braking cap (agents with the damped goal approach whose target is their goal, V > 0,
   g > 1e-12, c > 0, within braking distance: s_brake(d, a_b) < the speed cap), v_ref = s_brake(d, a_b);

where steps 2 and 3 raise c to g / y_ref if the preferred speed along t,
s*(y) = (q y + w_1 y^2 v_FxT) / (w_u + w_1 y^2) with y = g / c and v_FxT = decay / g, exceeds
v_ref and q^2 + 4 w_1 w_u v_ref (v_FxT - v_ref) >= 0, with
y_ref = 2 w_u v_ref / (q + sqrt(q^2 + 4 w_1 w_u v_ref (v_FxT - v_ref))).

The operations are those of the numpy code they replaced, in the same order (IEEE double, no
fast-math; the decay's powers stay in numpy, and the only transcendental functions are the cosine
and sine of a lone drive's heading, libm's, as Python's ``math`` calls them), so every coefficient
is the same to the bit.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from .reach import braking_speed

SPEED_MARGIN = 1.1  # v_ref / s_box of the direction cap: the box binds along the goal direction


@njit(cache=True, inline="always")
def preferred_speed(c, g, decay, q, w_u, w_1):
    """s*(y) = (q y + w_1 y^2 v_FxT) / (w_u + w_1 y^2), y = g / c, v_FxT = decay / g: the speed along
    the goal direction the CLF row prefers, with delta_1 eliminated (module doc); g > 0, c > 0."""
    v_fxt = decay / g
    y = g / c
    return (q * y + w_1 * (y * y) * v_fxt) / (w_u + w_1 * (y * y))


@njit(cache=True, inline="always")
def _preferred_speed_cap(c, v_ref, g, decay, q, w_u, w_1):
    """c raised to g / y_ref where s*(g / c) > v_ref (module doc), else c."""
    v_fxt = decay / g
    s_star = preferred_speed(c, g, decay, q, w_u, w_1)
    disc = q * q + 4.0 * w_1 * w_u * v_ref * (v_fxt - v_ref)
    if s_star > v_ref and disc >= 0:
        y_ref = 2.0 * w_u * v_ref / (q + math.sqrt(disc if disc >= 0.0 else 0.0))
        return g / y_ref
    return c


@njit(cache=True)
def clf_coefficients(V, gradV, decay, x, target, final, length, is_diffdrive, input_limit, q, w_input, w_clf,
                     damped, brake_accel, speed_cap, dt, heading, lone_diamond):
    """(N,) the slack coefficient c of every agent's CLF row (module doc); ``final`` (N,) bool:
    the target is the agent's goal (the braking cap applies), ``damped`` (N,) bool: the agent has
    the damped goal approach; ``heading`` (N,) the robots' headings, ``lone_diamond`` (N, 2) the
    half-axes (forward, lateral) of the wheel diamond of each differential drive with nothing in
    sight, 0 for every other agent."""
    out = np.empty(V.shape[0])
    _coefficients(V, gradV, decay, x, target, final, length, is_diffdrive, input_limit, q, w_input, w_clf,
                  damped, brake_accel, speed_cap, dt, heading, lone_diamond, out)
    return out


@njit(cache=True)
def write_clf_row(V, gradV, decay, x, target, final, length, is_diffdrive, input_limit, q, w_input, w_clf,
                  damped, brake_accel, speed_cap, dt, heading, lone_diamond, col, row_kind, A, b, c, has_slack,
                  active, kind, slack_lo, slack_hi, slack_w, slack_f):
    """Row (11c) of every agent into slot ``col`` of the batch arrays: ``grad V . v - c delta_1 <=
    -decay``, delta_1 free, cost 1/2 w_1 delta_1^2 + q delta_1, c from :func:`clf_coefficients`."""
    n = V.shape[0]
    coef = np.empty(n)
    _coefficients(V, gradV, decay, x, target, final, length, is_diffdrive, input_limit, q, w_input, w_clf,
                  damped, brake_accel, speed_cap, dt, heading, lone_diamond, coef)
    for i in range(n):
        A[i, col, 0] = gradV[i, 0]
        A[i, col, 1] = gradV[i, 1]
        c[i, col] = -coef[i]
        b[i, col] = -decay[i]
        has_slack[i, col] = True
        active[i, col] = True
        kind[i, col] = row_kind
        slack_lo[i, col] = -np.inf
        slack_hi[i, col] = np.inf
        slack_w[i, col] = w_clf[i]
        slack_f[i, col] = q[i]


@njit(cache=True)
def _coefficients(V, gradV, decay, x, target, final, length, is_diffdrive, input_limit, q, w_input, w_clf,
                  damped, brake_accel, speed_cap, dt, heading, lone_diamond, out):
    n = V.shape[0]
    for i in range(n):
        gx, gy = gradV[i, 0], gradV[i, 1]
        g = math.sqrt(gx * gx + gy * gy)
        L = length[i]
        v = V[i]
        if v > 0:
            capped = 0.5 * L * g if math.isfinite(L) else np.inf
            c = v if v <= capped else capped
        else:
            c = v
        if v > 0 and g > 1e-12 and math.isfinite(L) and not is_diffdrive[i] and c > 0:
            m = max(abs(gx / g), abs(gy / g))
            m = m if m >= 1e-12 else 1e-12
            v_box = SPEED_MARGIN * input_limit[i] / m
            peak = q[i] / (2.0 * math.sqrt(w_input[i] * w_clf[i]))
            v_ref = v_box if v_box >= peak else peak
            c = _preferred_speed_cap(c, v_ref, g, decay[i], q[i], w_input[i], w_clf[i])
        elif v > 0 and g > 1e-12 and math.isfinite(L) and is_diffdrive[i] and c > 0 and lone_diamond[i, 0] > 0:
            ch, sh = math.cos(heading[i]), math.sin(heading[i])
            t_fwd, t_lat = (gx * ch + gy * sh) / g, (gy * ch - gx * sh) / g
            m = abs(t_fwd) / lone_diamond[i, 0] + abs(t_lat) / lone_diamond[i, 1]
            v_wheel = SPEED_MARGIN / (m if m >= 1e-12 else 1e-12)
            c = _preferred_speed_cap(c, v_wheel, g, decay[i], q[i], w_input[i], w_clf[i])
        if v > 0 and g > 1e-12 and damped[i] and c > 0 and final[i]:
            dx, dy = target[i, 0] - x[i, 0], target[i, 1] - x[i, 1]
            d = math.sqrt(dx * dx + dy * dy)
            brake = braking_speed(d, brake_accel[i], dt)
            if brake < speed_cap[i]:
                c = _preferred_speed_cap(c, brake, g, decay[i], q[i], w_input[i], w_clf[i])
        out[i] = c
