"""Synthetic QP (11) batches for solver tests and benchmarks (plain numpy).

* :func:`random_qp_batch`: realistic random instances of every agent's QP (11): input box or
  wheel-speed rows, the fixed-time CLF row, an ellipse safe-set row, pair rows, padding.
* :func:`fallback_problem`: the least-violation fallback problem of a batch
  (:mod:`ftcbf_mj.control.solvers.fallback`) written as a :class:`QPBatch`, so that an
  independent solver (OSQP) can check the fallback command.
"""

from __future__ import annotations

import numpy as np

from ..control.solvers.fallback import FALLBACK_REG
from ..control.solvers.problem import ROW_CLF, ROW_INPUT, ROW_PAIR, ROW_SAFE_SET, QPBatch


def random_qp_batch(
    rng: np.random.Generator,
    n_agents: int,
    n_slots: int = 12,
    *,
    dt: float = 0.01,
    u_max: float = 10.0,
    wheel_fraction: float = 0.3,
    n_pairs: int | None = None,
    d_min: float = 0.6,
) -> QPBatch:
    """Realistic random instances of QP (11) for planar agents (tests, benchmarks).

    Rows: 4 input rows (box |v_x|, |v_y| <= u_max, or, for ``wheel_fraction`` of
    the agents, the 4 wheel-speed rows of a differential drive seen through the
    near-identity diffeomorphism), one CLF row (V = ||x - goal||^2 - r^2, slack
    unbounded, linear cost q), one ellipse safe-set row (slack in [0, 0.5/dt]),
    then up to ``n_slots - 6`` pair rows with neighbours ``d_min``..1.5 m away
    (d_s = 0.5, eps = 0.2: neighbours closer than 0.7 m give h~ > 0, a row that
    the slack cannot relax) and padding.  Plain numpy.
    """
    n, k = n_agents, n_slots
    qp = QPBatch.empty(n, k)
    d_s, eps, T = 0.5, 0.2, 5.0
    hi = 0.5 / dt
    ang = rng.uniform(0, 2 * np.pi, n)
    x = (rng.uniform(0, 1, n) ** 0.5 * 9.0)[:, None] * np.stack([np.cos(ang), np.sin(ang)], 1)
    ang_g = rng.uniform(0, 2 * np.pi, n)
    goal = (rng.uniform(0, 1, n) ** 0.5 * 10.0)[:, None] * np.stack([np.cos(ang_g), np.sin(ang_g)], 1)
    r_goal = rng.uniform(0.05, 0.5, n)
    # input rows
    box = np.array([[1.0, 0.0], [-1.0, 0.0], [0.0, 1.0], [0.0, -1.0]])
    qp.A[:, :4] = box
    qp.b[:, :4] = u_max
    wheel = rng.uniform(0, 1, n) < wheel_fraction
    if np.any(wheel):
        th = rng.uniform(0, 2 * np.pi, n)
        l_, half_b, r_w, w_max = 0.1, 0.15, 0.05, rng.uniform(10.0, 40.0, n)
        ct, st = np.cos(th), np.sin(th)
        rv = np.stack([ct, st], 1)  # forward speed row
        rw = np.stack([-st, ct], 1) / l_  # yaw rate row
        right = (rv + half_b * rw) / r_w
        left = (rv - half_b * rw) / r_w
        rows = np.stack([right, -right, left, -left], 1)
        qp.A[wheel, :4] = rows[wheel]
        qp.b[wheel, :4] = w_max[wheel, None]
    qp.active[:, :4] = True
    qp.kind[:, :4] = ROW_INPUT
    # CLF row
    mu = rng.uniform(1.5, 5.0, n)
    a1 = mu * np.pi / (2 * T)
    g1, g2 = 1 + 1 / mu, 1 - 1 / mu
    dx = x - goal
    V = np.sum(dx * dx, 1) - r_goal**2
    Vp = np.maximum(V, 0.0)
    qp.A[:, 4] = 2 * dx
    qp.c[:, 4] = -V
    qp.b[:, 4] = -a1 * Vp**g1 - a1 * Vp**g2
    qp.has_slack[:, 4] = True
    qp.active[:, 4] = True
    qp.kind[:, 4] = ROW_CLF
    qp.slack_lo[:, 4] = -np.inf
    qp.slack_hi[:, 4] = np.inf
    w1 = rng.uniform(1.0, 10.0, n)
    qp.slack_w[:, 4] = w1
    qp.slack_f[:, 4] = rng.uniform(1.0, 100.0, n)
    # safe-set row: ellipse around the origin containing x
    phi = rng.uniform(0, np.pi, n)
    ea, eb = rng.uniform(10.0, 14.0, n), rng.uniform(9.5, 13.0, n)
    R = np.stack([np.stack([np.cos(phi), -np.sin(phi)], 1), np.stack([np.sin(phi), np.cos(phi)], 1)], 1)
    D = np.zeros((n, 2, 2))
    D[:, 0, 0], D[:, 1, 1] = 1 / ea**2, 1 / eb**2
    Q = R @ D @ np.swapaxes(R, 1, 2)
    hS = np.einsum("ni,nij,nj->n", x, Q, x) - 1.0
    qp.A[:, 5] = 2 * np.einsum("nij,nj->ni", Q, x)
    qp.c[:, 5] = hS
    qp.has_slack[:, 5] = True
    qp.active[:, 5] = True
    qp.kind[:, 5] = ROW_SAFE_SET
    qp.slack_lo[:, 5] = 0.0
    qp.slack_hi[:, 5] = hi
    qp.slack_w[:, 5] = rng.uniform(1.0, 10.0, n)
    # pair rows
    m_max = k - 6
    m = rng.integers(0, m_max + 1, n) if n_pairs is None else np.full(n, min(n_pairs, m_max))
    for j in range(m_max):
        sel = m > j
        if not np.any(sel):
            continue
        col = 6 + j
        a = rng.uniform(0, 2 * np.pi, n)
        dist = rng.uniform(d_min, 1.5, n)
        xj = x + dist[:, None] * np.stack([np.cos(a), np.sin(a)], 1)
        vj = rng.normal(0, u_max / 3, (n, 2))
        rel = x - xj
        ht = (d_s + eps) ** 2 - np.sum(rel * rel, 1)
        qp.A[sel, col] = (-2 * rel)[sel]
        qp.c[sel, col] = ht[sel]
        qp.b[sel, col] = (-2 * np.sum(rel * vj, 1))[sel]
        qp.has_slack[sel, col] = True
        qp.active[sel, col] = True
        qp.kind[sel, col] = ROW_PAIR
        qp.slack_lo[sel, col] = 0.0
        qp.slack_hi[sel, col] = hi
        qp.slack_w[sel, col] = (w1 * rng.uniform(0.5, 2.0, n))[sel]
        qp.neighbor[sel, col] = j
    qp.v_w[:] = rng.uniform(0.5, 2.0, (n, 1))
    return qp


def fallback_problem(qp: QPBatch) -> tuple[QPBatch, np.ndarray]:
    """The fallback problem of every agent of ``qp`` as a QPBatch, and which rows are soft.

    The fallback minimises ``1/2 sum_k viol_k(v)^2 + reg/2 |v|^2`` over the hard rows, with
    ``viol_k`` the violation of slack row ``k`` (normalised by ``|A_k|``) when its slack
    relaxes it most.  As a QP: each soft row ``k`` becomes ``a_k . v - s_k <= d_k`` with
    ``a_k = A_k / |A_k|``, ``d_k = (b_k - c_k s_relax) / |A_k|`` and a free slack of weight 1
    (its optimum is ``max(a_k . v - d_k, 0)``); hard rows stay hard; the cost on v is
    ``reg/2 |v|^2``.  Rows left out by the fallback (non-finite data, unlimited relaxation)
    become padding.  Returns (the batch, (N, K) bool mask of the soft rows).
    """
    with np.errstate(invalid="ignore", over="ignore", divide="ignore"):
        act = qp.active & np.isfinite(qp.b) & np.all(np.isfinite(qp.A), axis=2)
        soft = act & qp.has_slack & (qp.c != 0)
        hard = act & ~soft
        relax = np.where(qp.c > 0, qp.slack_lo, qp.slack_hi)
        d_soft = qp.b - qp.c * relax
        soft &= np.isfinite(d_soft)
        nrm = np.sqrt(np.sum(qp.A * qp.A, axis=2))
        nrm = np.where(nrm > 0, nrm, 1.0)
        out = QPBatch.empty(qp.n_agents, qp.n_slots)
        out.A[:] = np.where(soft[..., None], qp.A / nrm[..., None], np.where(hard[..., None], qp.A, 0.0))
        out.b[:] = np.where(soft, d_soft / nrm, np.where(hard, qp.b, 0.0))
    out.c[:] = np.where(soft, -1.0, 0.0)
    out.has_slack[:] = soft
    out.active[:] = soft | hard
    out.kind[:] = np.where(soft, ROW_PAIR, np.where(hard, ROW_INPUT, 0))
    out.slack_lo[:] = np.where(soft, -np.inf, 0.0)
    out.slack_hi[:] = np.where(soft, np.inf, 0.0)
    out.slack_w[:] = 1.0
    out.v_w[:] = FALLBACK_REG
    return out, soft
