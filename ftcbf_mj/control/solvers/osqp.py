"""Reference solver: one OSQP workspace per agent, updated and warm-started every step.

Variables ``x = [v_x, v_y, s_0 .. s_{K-1}]``; constraint matrix (2K x (2+K)):

    row k      : A[k, 0] v_x + A[k, 1] v_y + c[k] s_k   in [-inf, b[k]]
    row K + k  : s_k                                     in [lo_k, hi_k]

The sparsity pattern is fixed (explicit zeros kept), so a new step only calls
``update(q=, l=, u=, Px=, Ax=)``; the solver is set up again only when the number
of slots changes.  Padding rows get ``l = -inf, u = +inf`` and zero coefficients;
the slack of a padding row or of a row without slack is pinned to 0 (its
quadratic weight is set to 1 so P keeps a positive diagonal).

Every answer is checked independently (``problem.check_rows`` at ``check_tol``):
OSQP solved and the check holds -> STATUS_SOLVED; primal infeasible ->
STATUS_FALLBACK_INFEASIBLE; anything else -> STATUS_FALLBACK_SOLVER, and those
agents get ``fallback.fallback_velocity``.

Settings: tolerance 1e-7 with polishing (``DEFAULT_SETTINGS``); OSQP's defaults (1e-3, no
polishing) miss rows of these instances by far more than the row check allows.
"""

from __future__ import annotations

import time

import numpy as np
import osqp
import scipy.sparse as sp

from .fallback import fallback_velocity
from .problem import (
    STATUS_FALLBACK_INFEASIBLE,
    STATUS_FALLBACK_SOLVER,
    STATUS_SOLVED,
    QPBatch,
    QPSolution,
    best_slacks,
    check_rows,
)

# benchmarks/bench_solvers.py --sweep compares settings
DEFAULT_SETTINGS = dict(
    verbose=False,
    eps_abs=1e-7,
    eps_rel=1e-7,
    eps_prim_inf=1e-6,
    eps_dual_inf=1e-6,
    polishing=True,
    polish_refine_iter=5,
    max_iter=20000,
    scaling=10,
    adaptive_rho=True,
    warm_starting=True,
    check_termination=10,
)

_INF = 1e30  # OSQP_INFTY


class OsqpSolver:
    """``OsqpSolver(n_agents, n_slots, **settings).solve(qp) -> QPSolution``.

    ``settings`` override ``DEFAULT_SETTINGS`` (OSQP 1.x names).  ``check_tol``
    is the tolerance of the independent row check (relative, see check_rows).
    """

    def __init__(self, n_agents: int, n_slots: int, check_tol: float = 1e-6, **settings):
        self.n_agents = int(n_agents)
        self.check_tol = float(check_tol)
        self.settings = {**DEFAULT_SETTINGS, **settings}
        self.last_iterations = np.zeros(self.n_agents, dtype=np.int64)
        self.last_osqp_status = np.zeros(self.n_agents, dtype=np.int64)
        self._setup_pattern(int(n_slots))

    # ------------------------------------------------------------------ pattern
    def _setup_pattern(self, k: int) -> None:
        self.n_slots = k
        nv = 2 + k
        # CSC, column-major: col 0 -> rows 0..K-1, col 1 -> rows 0..K-1,
        # col 2+j -> rows j and K+j.
        indptr = np.concatenate([[0, k, 2 * k], 2 * k + 2 * np.arange(1, k + 1)]).astype(np.int64)
        indices = np.concatenate([np.arange(k), np.arange(k), np.stack([np.arange(k), k + np.arange(k)], 1).ravel()])
        self._A_indptr, self._A_indices = indptr, indices.astype(np.int64)
        self._A_shape = (2 * k, nv)
        self._P_indptr = np.arange(nv + 1, dtype=np.int64)
        self._P_indices = np.arange(nv, dtype=np.int64)
        self._solvers: list[osqp.OSQP | None] = [None] * self.n_agents
        self._was_ok = np.zeros(self.n_agents, dtype=bool)

    def _data(self, qp: QPBatch, i: int):
        k = self.n_slots
        act = qp.active[i]
        soft = act & qp.has_slack[i]
        A = np.where(act[:, None], qp.A[i], 0.0)
        c = np.where(soft, qp.c[i], 0.0)
        Ax = np.concatenate([A[:, 0], A[:, 1], np.stack([c, np.ones(k)], 1).ravel()])
        Px = np.concatenate([qp.v_w[i], np.where(soft, qp.slack_w[i], 1.0)])
        q = np.concatenate([qp.v_f[i], np.where(soft, qp.slack_f[i], 0.0)])
        b = np.where(act, qp.b[i], _INF)
        l = np.concatenate([np.full(k, -_INF), np.where(soft, qp.slack_lo[i], 0.0)])
        u = np.concatenate([b, np.where(soft, qp.slack_hi[i], 0.0)])
        l = np.clip(l, -_INF, _INF)
        u = np.clip(u, -_INF, _INF)
        return Px, q, Ax, l, u

    def _solve_one(self, qp: QPBatch, i: int):
        Px, q, Ax, l, u = self._data(qp, i)
        if not (np.all(np.isfinite(Px)) and np.all(np.isfinite(q)) and np.all(np.isfinite(Ax))
                and not np.any(np.isnan(l)) and not np.any(np.isnan(u))):
            return None, -1, 0
        if np.any(l > u):
            return None, int(osqp.SolverStatus.OSQP_PRIMAL_INFEASIBLE), 0
        prob = self._solvers[i]
        if prob is None:
            prob = osqp.OSQP()
            P = sp.csc_matrix((Px, self._P_indices, self._P_indptr), shape=(2 + self.n_slots,) * 2)
            A = sp.csc_matrix((Ax, self._A_indices, self._A_indptr), shape=self._A_shape)
            prob.setup(P, q, A, l, u, **self.settings)
            self._solvers[i] = prob
        else:
            prob.update(q=q, l=l, u=u, Px=Px, Ax=Ax)
            if not self._was_ok[i]:
                # after a failure do not warm start from garbage
                prob.warm_start(x=np.zeros(2 + self.n_slots), y=np.zeros(2 * self.n_slots))
        res = prob.solve(raise_error=False)
        return res.x, int(res.info.status_val), int(res.info.iter)

    # -------------------------------------------------------------------- solve
    def solve(self, qp: QPBatch) -> QPSolution:
        n, k = qp.n_agents, qp.n_slots
        if k != self.n_slots or n != self.n_agents:
            self.n_agents = n
            self._setup_pattern(k)
            self.last_iterations = np.zeros(n, dtype=np.int64)
            self.last_osqp_status = np.zeros(n, dtype=np.int64)
        v = np.zeros((n, 2))
        s = np.zeros((n, k))
        status = np.full(n, STATUS_FALLBACK_SOLVER, dtype=np.int64)
        times = np.zeros(n)
        solved = osqp.SolverStatus.OSQP_SOLVED
        infeasible = (osqp.SolverStatus.OSQP_PRIMAL_INFEASIBLE, osqp.SolverStatus.OSQP_PRIMAL_INFEASIBLE_INACCURATE)
        for i in range(n):
            t0 = time.perf_counter()
            try:
                x, st, it = self._solve_one(qp, i)
            except Exception:
                x, st, it = None, -1, 0
                self._solvers[i] = None  # set up again next time
            times[i] = time.perf_counter() - t0
            self.last_osqp_status[i] = st
            self.last_iterations[i] = it
            if st == solved and x is not None and np.all(np.isfinite(x)):
                v[i] = x[:2]
                s[i] = np.where(qp.active[i] & qp.has_slack[i], x[2:], 0.0)
                status[i] = STATUS_SOLVED
            elif st in infeasible:
                status[i] = STATUS_FALLBACK_INFEASIBLE
        ok = status == STATUS_SOLVED
        if np.any(ok):
            ok[ok] = check_rows(qp.take(ok), v[ok], s[ok], self.check_tol)
        status[(status == STATUS_SOLVED) & ~ok] = STATUS_FALLBACK_SOLVER
        self._was_ok = ok.copy()
        fb = np.flatnonzero(~ok)
        if fb.size:
            t0 = time.perf_counter()
            v[fb] = fallback_velocity(qp, fb)
            s[fb] = best_slacks(qp.take(fb), v[fb])
            times[fb] += (time.perf_counter() - t0) / fb.size
        v = np.nan_to_num(v, nan=0.0, posinf=0.0, neginf=0.0)
        s = np.nan_to_num(s, nan=0.0, posinf=0.0, neginf=0.0)
        return QPSolution(v=v, s=s, status=status, solve_time_s=times)
