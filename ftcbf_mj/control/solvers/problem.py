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

from dataclasses import dataclass

import numpy as np

Values = np.ndarray | float  # per-row values, or one for every row

# Row kinds, stored per row so that diagnostics and the recording can tell
# which constraint is binding or violated.
ROW_PAD = 0
ROW_INPUT = 1
ROW_CLF = 2
ROW_SAFE_SET = 3
ROW_PAIR = 4
ROW_USER = 5
ROW_OBSTACLE = 6  # one per (agent, obstacle within R_s): control/obstacle_rows.py
ROW_KIND_NAMES = {
    ROW_PAD: "pad",
    ROW_INPUT: "input",
    ROW_CLF: "clf",
    ROW_SAFE_SET: "safe_set",
    ROW_PAIR: "pair",
    ROW_USER: "user_barrier",
    ROW_OBSTACLE: "obstacle",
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
    neighbor: np.ndarray  # (N, K) int, neighbour id of pair rows, -1 otherwise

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
        slack_w, v_w, neighbor = np.empty((n, k)), np.empty((n, 2)), np.empty((n, k), dtype=np.int64)
        slack_w.fill(1.0)  # empty + fill: a third of np.ones' cost (this runs every control step)
        v_w.fill(1.0)
        neighbor.fill(-1)
        return cls(
            A=np.zeros((n, k, 2)),
            b=np.zeros((n, k)),
            c=np.zeros((n, k)),
            has_slack=np.zeros((n, k), dtype=bool),
            active=np.zeros((n, k), dtype=bool),
            kind=np.zeros((n, k), dtype=np.int8),
            slack_lo=np.zeros((n, k)),
            slack_hi=np.zeros((n, k)),
            slack_w=slack_w,
            slack_f=np.zeros((n, k)),
            v_w=v_w,
            v_f=np.zeros((n, 2)),
            neighbor=neighbor,
        )

    def agent(self, i: int) -> "QPBatch":
        """The batch restricted to agent ``i`` (shape (1, K, ...))."""
        return QPBatch(**{name: getattr(self, name)[i : i + 1] for name in self.__dataclass_fields__})

    def take(self, idx: np.ndarray | list[int] | slice) -> "QPBatch":
        """The batch restricted to agents ``idx`` (index array or bool mask)."""
        return QPBatch(**{name: getattr(self, name)[idx] for name in self.__dataclass_fields__})

    def set_slack_rows(self, idx: tuple, *, A: np.ndarray, c: Values, b: Values, kind: int, lo: Values, hi: Values,
                       w: Values, f: Values = 0.0, neighbor: np.ndarray | None = None) -> None:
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
