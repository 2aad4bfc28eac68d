"""The per-agent QP (11) for a whole fleet, as padded numpy arrays.

Every agent's QP has the same shape: a 2-vector ``v`` (the velocity of its
controlled point) and one optional slack per row.  Row ``k`` of agent ``i`` reads

    A[i, k] @ v + c[i, k] * s[i, k] <= b[i, k]

with its own slack ``s[i, k]`` bounded by ``slack_lo[i, k] <= s <= slack_hi[i, k]``
(rows without a slack have ``has_slack = False`` and ``c = 0``: they are hard
rows, e.g. input limits).  The cost is

    1/2 sum_d v_w[i, d] v_d^2 + v_f[i] @ v + sum_k (1/2 slack_w s_k^2 + slack_f s_k)

This is the paper's ``1/2 z^T H z + F^T z`` with diagonal ``H``: the CLF slack
``delta_1`` carries the linear cost ``q``.  Padding rows have ``active = False``
and must be ignored by every solver.  Keeping the structure "one slack per row"
is what lets the batched solver eliminate each slack in closed form.

No MuJoCo, no Rerun: this module is plain numpy so it can be tested alone.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

# Row kinds, stored per row so that diagnostics and the recording can tell
# which constraint is binding or violated.
ROW_PAD = 0
ROW_INPUT = 1
ROW_CLF = 2
ROW_SAFE_SET = 3
ROW_PAIR = 4
ROW_USER = 5
ROW_KIND_NAMES = {
    ROW_PAD: "pad",
    ROW_INPUT: "input",
    ROW_CLF: "clf",
    ROW_SAFE_SET: "safe_set",
    ROW_PAIR: "pair",
    ROW_USER: "user_barrier",
}

# Solve outcomes, stored in ``qp_status`` (0 = solved and every row checked).
STATUS_SOLVED = 0
STATUS_FALLBACK_INFEASIBLE = 1  # the QP was infeasible: fallback command used
STATUS_FALLBACK_SOLVER = 2  # the solver failed or its answer failed the row check
STATUS_NAMES = {
    STATUS_SOLVED: "solved",
    STATUS_FALLBACK_INFEASIBLE: "fallback_infeasible",
    STATUS_FALLBACK_SOLVER: "fallback_solver",
}


@dataclass
class QPBatch:
    """QP (11) for ``N`` agents with ``K`` row slots each (padded)."""

    A: np.ndarray  # (N, K, 2) row coefficients on v
    b: np.ndarray  # (N, K) right-hand sides
    c: np.ndarray  # (N, K) coefficient of the row's own slack (0 for hard rows)
    has_slack: np.ndarray  # (N, K) bool
    active: np.ndarray  # (N, K) bool, False for padding
    kind: np.ndarray  # (N, K) int8, one of ROW_*
    slack_lo: np.ndarray  # (N, K) lower slack bound (-inf allowed)
    slack_hi: np.ndarray  # (N, K) upper slack bound (+inf allowed)
    slack_w: np.ndarray  # (N, K) quadratic weight of the slack (> 0 where has_slack)
    slack_f: np.ndarray  # (N, K) linear cost of the slack
    v_w: np.ndarray  # (N, 2) quadratic weight on v (> 0)
    v_f: np.ndarray  # (N, 2) linear cost on v
    neighbor: np.ndarray = field(default=None)  # (N, K) int, neighbour id of pair rows, -1 otherwise

    @property
    def n_agents(self) -> int:
        return int(self.A.shape[0])

    @property
    def n_slots(self) -> int:
        return int(self.A.shape[1])

    @classmethod
    def empty(cls, n_agents: int, n_slots: int) -> "QPBatch":
        """All-padding batch; builders fill rows in."""
        n, k = n_agents, n_slots
        return cls(
            A=np.zeros((n, k, 2)),
            b=np.zeros((n, k)),
            c=np.zeros((n, k)),
            has_slack=np.zeros((n, k), dtype=bool),
            active=np.zeros((n, k), dtype=bool),
            kind=np.zeros((n, k), dtype=np.int8),
            slack_lo=np.zeros((n, k)),
            slack_hi=np.zeros((n, k)),
            slack_w=np.ones((n, k)),
            slack_f=np.zeros((n, k)),
            v_w=np.ones((n, 2)),
            v_f=np.zeros((n, 2)),
            neighbor=np.full((n, k), -1, dtype=np.int64),
        )

    def agent(self, i: int) -> "QPBatch":
        """The batch restricted to agent ``i`` (shape (1, K, ...))."""
        return QPBatch(**{name: getattr(self, name)[i : i + 1] for name in self.__dataclass_fields__})

    def take(self, idx) -> "QPBatch":
        """The batch restricted to agents ``idx`` (index array or bool mask)."""
        return QPBatch(**{name: getattr(self, name)[idx] for name in self.__dataclass_fields__})

    def set_slack_rows(self, idx, *, A, c, b, kind: int, lo, hi, w, f=0.0, neighbor=None) -> None:
        """Fill the active rows ``A v + c s <= b``, ``lo <= s <= hi``, cost ``1/2 w s^2 + f s``
        at ``idx`` (an index tuple into (N, K), e.g. ``(agents, cols)`` or ``(mask, col)``)."""
        self.A[idx] = A
        self.c[idx] = c
        self.b[idx] = b
        self.has_slack[idx] = True
        self.active[idx] = True
        self.kind[idx] = kind
        self.slack_lo[idx] = lo
        self.slack_hi[idx] = hi
        self.slack_w[idx] = w
        self.slack_f[idx] = f
        if neighbor is not None:
            self.neighbor[idx] = neighbor

    def rows_per_agent(self) -> np.ndarray:
        """(N,) number of active rows of each agent's QP."""
        return self.active.sum(axis=1)


@dataclass
class QPSolution:
    """Solutions of a QPBatch: velocity, slacks and a status per agent."""

    v: np.ndarray  # (N, 2)
    s: np.ndarray  # (N, K), 0 on rows without slack and on padding
    status: np.ndarray  # (N,) int, STATUS_*
    solve_time_s: np.ndarray  # (N,) wall time attributed to each agent


def best_slacks(qp: QPBatch, v: np.ndarray) -> np.ndarray:
    """Optimal slack of every row for fixed ``v`` (closed form, vectorised).

    For row ``k`` the slack minimises ``1/2 w s^2 + f s`` subject to its bounds and
    ``c s <= b - A v``.  Where no slack value satisfies the row, the one closest
    to satisfying it is returned (the row check then reports the violation).
    """
    r = qp.b - np.einsum("nkd,nd->nk", qp.A, v)  # room left for c*s
    s_free = -qp.slack_f / np.where(qp.slack_w > 0, qp.slack_w, 1.0)
    lo = qp.slack_lo.copy()
    hi = qp.slack_hi.copy()
    with np.errstate(divide="ignore", invalid="ignore"):
        bound = r / qp.c
    pos = qp.c > 0
    neg = qp.c < 0
    hi = np.where(pos, np.minimum(hi, bound), hi)
    lo = np.where(neg, np.maximum(lo, bound), lo)
    s = np.clip(s_free, lo, hi)
    # Empty interval: take the end that satisfies the row best.
    empty = lo > hi
    s = np.where(empty & pos, qp.slack_lo, s)
    s = np.where(empty & neg, qp.slack_hi, s)
    s = np.where(qp.has_slack & qp.active, s, 0.0)
    return np.nan_to_num(s, nan=0.0, posinf=0.0, neginf=0.0)


def row_violation(qp: QPBatch, v: np.ndarray, s: np.ndarray) -> np.ndarray:
    """(N, K) amount by which each active row (and its slack bounds) is violated, >= 0."""
    lhs = np.einsum("nkd,nd->nk", qp.A, v) + qp.c * s
    viol = np.maximum(lhs - qp.b, 0.0)
    slack_viol = np.maximum(qp.slack_lo - s, 0.0) + np.maximum(s - qp.slack_hi, 0.0)
    viol = viol + np.where(qp.has_slack, slack_viol, 0.0)
    viol = np.where(qp.active, viol, 0.0)
    return np.nan_to_num(viol, nan=np.inf)


def check_rows(qp: QPBatch, v: np.ndarray, s: np.ndarray, tol: float) -> np.ndarray:
    """(N,) True where every active row of the agent holds within ``tol`` and v is finite.

    The tolerance is relative to the row's scale (1 + |b|) so that rows in m^2/s and
    in m/s are judged alike.
    """
    viol = row_violation(qp, v, s)
    scale = 1.0 + np.abs(np.where(np.isfinite(qp.b), qp.b, 0.0))
    ok = np.all(viol <= tol * scale, axis=1)
    return ok & np.all(np.isfinite(v), axis=1) & np.all(np.isfinite(s), axis=1)


def objective(qp: QPBatch, v: np.ndarray, s: np.ndarray) -> np.ndarray:
    """(N,) value of the QP cost at (v, s)."""
    cost_v = 0.5 * np.sum(qp.v_w * v * v, axis=1) + np.sum(qp.v_f * v, axis=1)
    m = qp.has_slack & qp.active
    cost_s = np.sum(np.where(m, 0.5 * qp.slack_w * s * s + qp.slack_f * s, 0.0), axis=1)
    return cost_v + cost_s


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
