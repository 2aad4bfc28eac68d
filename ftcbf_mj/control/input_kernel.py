"""The input rows (11b) of holonomic agents, compiled (numba): the only copy of their bounds.

For a holonomic agent the rows are the box |u_x|, |u_y| <= lim, lim = min(u_max, s_cap / sqrt(2))
(the input box intersected with the speed cap's inscribed square), and with an acceleration
limit a > 0 the rate box: each component within a dt of the previous command clipped into the
box, c = clip(u_prev, -lim, lim),

    max(-lim, c - a dt) <= u <= min(lim, c + a dt),

so the rows' right-hand sides are [hi_x, -lo_x, hi_y, -lo_y] (row order +u_x, -u_x, +u_y, -u_y,
:func:`ftcbf_mj.robots.box_rows`).  The operations are those of the numpy code they replaced, in
the same order, so every bound is the same to the bit.  (Differential drives: :func:`.rows.input_rows`.)
"""

from __future__ import annotations

import math

from numba import njit


@njit(cache=True)
def holonomic_input_bounds(agents, input_limit, speed_cap, accel_limit, u_prev, dt, rate_rows, b_out):
    """Write the 4 right-hand sides of every holonomic agent in ``agents`` into ``b_out`` (N, 4)
    (module doc); ``rate_rows``: some holonomic agent has an acceleration limit (the rate box is
    applied to the agents with a > 0)."""
    root2 = math.sqrt(2.0)
    for k in range(agents.shape[0]):
        i = agents[k]
        cap = speed_cap[i] / root2
        lim = input_limit[i] if input_limit[i] <= cap else cap
        hx, hy, lx, ly = lim, lim, -lim, -lim
        if rate_rows and accel_limit[i] > 0:
            step = accel_limit[i] * dt
            cx = min(max(u_prev[i, 0], lx), hx)
            cy = min(max(u_prev[i, 1], ly), hy)
            hx = min(hx, cx + step)
            hy = min(hy, cy + step)
            lx = max(lx, cx - step)
            ly = max(ly, cy - step)
        b_out[i, 0] = hx
        b_out[i, 1] = -lx
        b_out[i, 2] = hy
        b_out[i, 3] = -ly
