"""Safe-set and workspace barrier rows (11d) written into the batch, compiled (numba): the only copy of their
right-hand side's tightening and braking bound.

For the agents ``agents`` (M,), slot ``col``, barrier values h and gradients grad h (module doc of
:mod:`.rows`, "Safe set" and "Braking at the safe set"):

    grad h . v + h delta <= b,    slack_min <= delta <= slack_hi,    cost 1/2 w_2 delta^2,

b = -dt lambda_max s_max^2 where ``tight`` (the ellipse's second-order term), else 0; and for agents
with a finite braking capability a_b inside their set (h < 0, |grad h| > 1e-12)

    slack_hi = min(slack_max, (s_brake(d, a_b) |grad h| - b) / |h|),
    d = 2 |h| / (|grad h| + sqrt(|grad h|^2 + 4 lambda |h|))

(lambda the largest eigenvalue of half the Hessian, 0 for a box face).  The operations are those
of the numpy code they replaced, in the same order, so every row is the same to the bit.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from .reach import braking_speed


@njit(cache=True)
def write_barrier_rows(agents, col, grad, h, curvature, tight, tight_lambda, max_speed, brake_accel, slack_min,
                       slack_max, w_safe, dt, row_kind, A, b, c, has_slack, active, kind, slack_lo, slack_hi,
                       slack_w, slack_f):
    """Rows of ``agents`` (M,) in slot ``col`` (module doc): ``grad`` (M, 2), ``h``, ``curvature``,
    ``tight`` (M,); ``tight_lambda``, ``max_speed``, ``brake_accel``, ``slack_min``, ``slack_max``,
    ``w_safe`` (N,) per agent."""
    for m in range(agents.shape[0]):
        i = agents[m]
        gx, gy = grad[m, 0], grad[m, 1]
        A[i, col, 0] = gx
        A[i, col, 1] = gy
        c[i, col] = h[m]
        bb = 0.0
        if tight[m]:
            ms = max_speed[i]
            bb = -dt * tight_lambda[i] * (ms * ms)  # discrete time
        b[i, col] = bb
        has_slack[i, col] = True
        active[i, col] = True
        kind[i, col] = row_kind
        slack_lo[i, col] = slack_min[i]
        hi = slack_max[i]
        slack_w[i, col] = w_safe[i]
        slack_f[i, col] = 0.0
        a = brake_accel[i]
        g = math.sqrt(gx * gx + gy * gy)
        if math.isfinite(a) and h[m] < 0 and g > 1e-12:
            hh = -h[m]
            d = 2.0 * hh / (g + math.sqrt(g * g + 4.0 * curvature[m] * hh))  # lower bound on the distance to h = 0
            bound = (braking_speed(d, a, dt) * g - bb) / hh
            hi = hi if hi <= bound else bound
        slack_hi[i, col] = hi
