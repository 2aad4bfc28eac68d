"""Fallback command for agents whose QP is infeasible or whose solve failed.

Braking to ``v = 0`` keeps each barrier row's own-motion term at zero, but the rows also
carry the neighbours' motion (the ``-2 (x_i - x^_j)^T (dx_j/dt)^`` term), so ``v = 0`` can
violate them badly against a moving neighbour.  The fallback instead returns the
input-feasible velocity that violates the barrier rows least:

    minimise  1/2 sum_k viol_k(v)^2 + reg/2 |v|^2     subject to every hard row

where ``viol_k(v)`` is the violation of slack row ``k`` when its slack takes the value inside
its bounds that relaxes it most (``lo`` if ``c > 0``, ``hi`` if ``c < 0``), measured as a
distance in velocity space (the row divided by ``|A_k|``), times the row's weight: 1, or
``OBSTACLE_FALLBACK_WEIGHT`` = 1e4 for obstacle rows (``ROW_OBSTACLE``).  Obstacles are
static and an agent's own position exact, so those rows are the ones to keep when a pair row
and a wall conflict in a tight place (docs/obstacles.md: with equal weights a prototype lost
the clearance in a doorway and overlapped a shelf).  Rows whose slack can relax them
without limit (the CLF row) never count.  Hard rows are the rows without slack and slack
rows with ``c = 0``.  Rows with non-finite data (``b`` or ``A`` not finite, or an infinite
relaxation) are left out.

This is a 2-D convex piecewise quadratic problem of the same form as the eliminated QP, so it
is solved exactly by the same kernel (:mod:`.kernel`).  If even the hard rows are
inconsistent, the returned point minimises their total normalised violation (plus the same
tiny regularisation) instead: it then does *not* satisfy the hard rows, but it is the point
closest to doing so in that sense.  The result is always finite (worst case: zeros), and
:func:`fallback_velocity` never raises.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from .kernel import INF, finite, finite_or_zero, minimise, nmax, normalise, phase1, scratch
from .problem import ROW_OBSTACLE, QPBatch

OBSTACLE_FALLBACK_WEIGHT = 1e4  # fallback weight of obstacle rows against every other slack row (module doc)
FALLBACK_REG = 1e-6  # pull toward v = 0, relative to a unit of squared violation
FALLBACK_MAX_ITER = 200  # iterations of the active set
FALLBACK_PHASE1_ITER = 100  # and of its phase 1


@njit(cache=True)
def fallback_agent(i, A, b, c, has_slack, active, slack_lo, slack_hi, fb_w,
                   ax, ay, d, alpha, beta, emax, pax, pay, pd, palpha, pbeta, pemax, e, on, held, tau_c, s0):
    """The fallback command of agent i (module doc): (vx, vy), always finite.

    Builds the fallback lines in ax..emax (hard rows: walls at e = 0; slack rows: beta = 1 per
    unit of normalised violation, no wall), finds a point on the hard rows (phase 1; if there is
    none, the point of least hard-row violation is kept) and minimises from there.
    """
    k_all = b.shape[1]
    m = 0
    for k in range(k_all):
        bk = b[i, k]
        a0 = A[i, k, 0]
        a1 = A[i, k, 1]
        if not (active[i, k] and finite(bk) and finite(a0) and finite(a1)):
            continue
        ck = c[i, k]
        soft = has_slack[i, k] and ck != 0.0
        if soft:
            relax = slack_lo[i, k] if ck > 0 else slack_hi[i, k]
            dk = bk - ck * relax
            if not finite(dk):
                continue  # unlimited relaxation: never violated
            nrm2 = max(a0 * a0 + a1 * a1, 1e-300)
            be = fb_w[i, k] / nrm2
            em = INF
        else:
            dk = bk
            be = 0.0
            em = 0.0
        ax[m] = a0
        ay[m] = a1
        d[m] = dk
        alpha[m] = 0.0
        beta[m] = be
        emax[m] = em
        m += 1
    normalise(m, ax, ay, d, alpha, beta, emax)
    vx, vy, viol = phase1(m, ax, ay, d, alpha, beta, emax, 0.0, 0.0, False, FALLBACK_PHASE1_ITER,
                          pax, pay, pd, palpha, pbeta, pemax, e, on, held, tau_c, s0)
    scale = 0.0
    for j in range(m):
        if finite(emax[j]):
            scale = nmax(scale, abs(d[j]))
    if viol <= 1e-9 * (1.0 + scale):
        vx, vy, _, _ = minimise(m, ax, ay, d, alpha, beta, emax, FALLBACK_REG, FALLBACK_REG, 0.0, 0.0,
                                vx, vy, FALLBACK_MAX_ITER, 1e-12, True, e, on, held, tau_c, s0)
    return finite_or_zero(vx), finite_or_zero(vy)


@njit(cache=True)
def fallback_kernel(A, b, c, has_slack, active, slack_lo, slack_hi, fb_w, agents, v_out):
    """The fallback commands of the given agents: fills v_out (len(agents), 2)."""
    kk = max(b.shape[1], 1)
    (ax, ay, d, alpha, beta, emax, pax, pay, pd, palpha, pbeta, pemax, e, tau_c, on, s0,
     held) = scratch(kk)
    for r in range(agents.shape[0]):
        vx, vy = fallback_agent(agents[r], A, b, c, has_slack, active, slack_lo, slack_hi, fb_w,
                                 ax, ay, d, alpha, beta, emax, pax, pay, pd, palpha, pbeta, pemax,
                                 e, on, held, tau_c, s0)
        v_out[r, 0] = vx
        v_out[r, 1] = vy


def f64(x: np.ndarray) -> np.ndarray:
    """``x`` as a contiguous float64 array (what the kernels take)."""
    return np.ascontiguousarray(x, dtype=np.float64)


def _flag(x: np.ndarray) -> np.ndarray:
    return np.ascontiguousarray(x, dtype=np.bool_)


def fallback_weights(qp: QPBatch) -> np.ndarray:
    """(N, K) fallback weight of every row (module doc): OBSTACLE_FALLBACK_WEIGHT for obstacle rows, else 1."""
    return np.where(qp.kind == ROW_OBSTACLE, OBSTACLE_FALLBACK_WEIGHT, 1.0)


def kernel_arrays(qp: QPBatch) -> tuple[np.ndarray, ...]:
    """The batch as the kernels take it: contiguous float64 / bool arrays (A, b, c, has_slack,
    active, slack_lo, slack_hi, slack_w, slack_f, v_w, v_f, fallback weights)."""
    return (f64(qp.A), f64(qp.b), f64(qp.c), _flag(qp.has_slack), _flag(qp.active), f64(qp.slack_lo),
            f64(qp.slack_hi), f64(qp.slack_w), f64(qp.slack_f), f64(qp.v_w), f64(qp.v_f), f64(fallback_weights(qp)))


def fallback_velocity(qp: QPBatch, agents: np.ndarray) -> np.ndarray:
    """(len(agents), 2) fallback commands for the given agents (see module doc).

    Satisfies every hard row whenever the hard rows are consistent; otherwise returns the
    point of least total hard-row violation.  Never NaN, never raises (zeros if the kernel
    itself fails).
    """
    agents = np.ascontiguousarray(np.asarray(agents, dtype=np.int64).reshape(-1))
    out = np.zeros((agents.size, 2))
    if agents.size:
        try:
            arrays = kernel_arrays(qp)
            A, b, c, hs, act, lo, hi = arrays[:7]
            fallback_kernel(A, b, c, hs, act, lo, hi, arrays[11], agents, out)
        except Exception:  # never raise from the control loop: brake
            out[:] = 0.0
    return np.nan_to_num(out, nan=0.0, posinf=0.0, neginf=0.0)


def warm_up_qp() -> QPBatch:
    """The QP the kernels are warmed on: one agent, two hard rows -1 <= v_x <= 1."""
    qp = QPBatch.empty(1, 6)
    qp.A[0, :2] = [[1.0, 0.0], [-1.0, 0.0]]
    qp.b[0, :2] = [1.0, 1.0]
    qp.active[0, :2] = True
    return qp


def warm_up() -> None:
    """Compile (in a fresh environment) or load the fallback kernel: the fallback of :func:`warm_up_qp`."""
    fallback_velocity(warm_up_qp(), np.array([0]))
