"""Fallback command for agents whose QP is infeasible or whose solve failed.

Braking to ``v = 0`` keeps each barrier row's own-motion term at zero, but the
rows also carry the neighbours' motion (the ``-2 (x_i - x^_j)^T (dx_j/dt)^``
term), so ``v = 0`` can violate them badly against a moving neighbour.  The
fallback instead returns the input-feasible velocity that violates the barrier
rows least:

    minimise  1/2 sum_k viol_k(v)^2 + reg/2 |v|^2     subject to every hard row

where ``viol_k(v)`` is the violation of slack row ``k`` when its slack takes the
value inside its bounds that relaxes it most (``lo`` if ``c > 0``, ``hi`` if
``c < 0``), measured as a distance in velocity space (the row divided by
``|A_k|``).  Rows whose slack can relax them without limit (the CLF row) never
count.  Hard rows are the rows without slack and slack rows with ``c = 0``.  Rows with
non-finite data (``b`` or ``A`` not finite, or an infinite relaxation) are left out.

This is the same 2-D convex piecewise quadratic problem the batched solver
handles, and it is solved exactly with its active-set code.  If even the hard
rows are inconsistent, the returned point minimises their total normalised
violation (plus the same tiny regularisation) instead: it then does *not*
satisfy the hard rows, but it is the point closest to doing so in that sense.
The result is always finite (worst case: zeros).
"""

from __future__ import annotations

import numpy as np

from .batched import active_set, make_lines, phase1
from .problem import QPBatch

FALLBACK_REG = 1e-6  # pull toward v = 0, relative to a unit of squared violation


def fallback_lines(qp: QPBatch):
    """The fallback problem of every agent of ``qp`` as batched ``Lines``."""
    # rows with non-finite data are left out (a NaN in one row must not spoil the command)
    act = qp.active & np.isfinite(qp.b) & np.all(np.isfinite(qp.A), axis=2)
    soft = act & qp.has_slack & (qp.c != 0)
    hard = act & ~soft
    relax = np.where(qp.c > 0, qp.slack_lo, qp.slack_hi)
    with np.errstate(invalid="ignore", over="ignore"):
        d_soft = qp.b - qp.c * relax
    soft &= np.isfinite(d_soft)  # unlimited relaxation: never violated
    d = np.where(soft, d_soft, qp.b)
    d = np.where(soft | hard, d, 0.0)
    n, k = qp.b.shape
    # Lines with beta = 1 on the normalised row; make_lines scales beta by |a|^2,
    # so pre-divide to make the weight 1 per unit of normalised violation.
    nrm2 = np.maximum(np.sum(qp.A * qp.A, axis=2), 1e-300)
    return make_lines(
        qp.A[..., 0], qp.A[..., 1], d,
        np.zeros((n, k)),
        np.where(soft, 1.0 / nrm2, 0.0),
        np.where(soft, np.inf, 0.0),
        np.full(n, FALLBACK_REG), np.full(n, FALLBACK_REG),
        np.zeros(n), np.zeros(n),
        soft | hard,
    )


def fallback_velocity(qp: QPBatch, agents: np.ndarray) -> np.ndarray:
    """(len(agents), 2) fallback commands for the given agents (see module doc).

    Satisfies every hard row whenever the hard rows are consistent; otherwise
    returns the point of least total hard-row violation.  Never NaN, never raises.
    """
    agents = np.asarray(agents, dtype=np.int64).reshape(-1)
    out = np.zeros((agents.size, 2))
    if agents.size == 0:
        return out
    try:
        with np.errstate(all="ignore"):
            sub = qp.take(agents)
            L = fallback_lines(sub)
            vx, vy, viol, _ = phase1(L)
            feas = viol <= 1e-9 * (1.0 + np.max(np.where(np.isfinite(L.emax), np.abs(L.d), 0.0), axis=1))
            out[:, 0], out[:, 1] = vx, vy
            if np.any(feas):
                sx, sy, _, _ = active_set(L.take(feas), vx[feas], vy[feas], max_iter=200)
                out[feas, 0], out[feas, 1] = sx, sy
    except Exception:
        out[:] = 0.0
    return np.nan_to_num(out, nan=0.0, posinf=0.0, neginf=0.0)
