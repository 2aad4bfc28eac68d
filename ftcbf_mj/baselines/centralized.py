"""Centralised barrier certificate (``controller = "centralized"``): one QP over every agent's velocity.

Like the Robotarium's barrier certificates:

    minimise    sum_i |v_i - v_nom_i|^2
    subject to  2 (x_i - x_j)^T (v_i - v_j) >= -gamma h_ij      every pair closer than r_pairs
                h_ij = |x_i - x_j|^2 - d_c^2 ,  d_c = d_s + l_i + l_j + margin
                (gamma max(h, 0) on the right: a pair already inside d_c may not close
                further, so v = 0 is always feasible)
                -n_ik . v_i <= delta_max,ik max(-h_ik, 0)       every obstacle k within R_s of agent i
                A_u,i v_i <= b_u,i                              every agent's input rows

``v_nom`` is the saturated go-to-goal velocity of :mod:`.base`.  The centre knows every true
controlled point exactly (no measurement error, no neighbour velocity estimates): it is the
idealised comparison, not a robust one.  ``gamma = 0.5 / control_dt`` keeps the sampled loop
from overshooting (h_{k+1} >= h_k (1 - gamma dt) to first order).  Solved with OSQP, set up
afresh every step (the pair set changes); an OSQP failure falls back to braking (v = 0, which
satisfies every pair row of this QP).

Obstacle rows: the distributed controller's own (:func:`~ftcbf_mj.control.obstacle_rows.obstacle_rows`,
h_ik = R_i - sd_k(x_i) with R_i = body radius + lookahead + tracking margin, the same slack
bound delta_max, the slack at that bound), so v = 0 still satisfies every row.  Agents follow
their waypoints (:mod:`.base`).
"""

from __future__ import annotations


import numpy as np
import osqp
import scipy.sparse as sp
from scipy.spatial import cKDTree

from .. import clock
from ..control import ControlOutput, FleetParams
from ..control.obstacle_rows import obstacle_rows
from ..control.solvers.problem import STATUS_FALLBACK_SOLVER, STATUS_SOLVED
from .base import BaselineController, input_rows


class CentralizedController(BaselineController):
    """One barrier-certificate QP over all agents (see module doc). ``step(obs) -> ControlOutput``."""

    def __init__(self, params: FleetParams, margin: float = 0.05, gamma: float | None = None,
                 pair_radius: float | None = None, k_p: float = 5.0):
        super().__init__(params, k_p)
        self.d_c = params.safety_distance + params.lookahead * 2 + margin  # per agent (i's view)
        self.gamma = gamma if gamma is not None else 0.5 / params.control_dt
        self.pair_radius = pair_radius if pair_radius is not None else float(np.max(params.sensing_radius))
        self.last_osqp_status = None

    def step(self, obs) -> ControlOutput:
        t0 = clock.now()
        p = self.p
        n = p.n
        x = obs.own_position
        v_nom, V = self._nominal(x, obs.own_velocity)
        und = cKDTree(x).query_pairs(self.pair_radius, output_type="ndarray") if n > 1 else np.zeros((0, 2), int)
        pi, pj = (und[:, 0], und[:, 1]) if und.size else (np.zeros(0, int), np.zeros(0, int))
        # pair rows: -2 r^T v_i + 2 r^T v_j <= gamma h   (r = x_i - x_j)
        r = x[pi] - x[pj]
        d_c = np.maximum(self.d_c[pi], self.d_c[pj])
        h = np.sum(r * r, axis=1) - d_c**2
        m = len(pi)
        rows = np.repeat(np.arange(m), 4)
        cols = np.stack([2 * pi, 2 * pi + 1, 2 * pj, 2 * pj + 1], axis=1).ravel()
        vals = np.stack([-2 * r[:, 0], -2 * r[:, 1], 2 * r[:, 0], 2 * r[:, 1]], axis=1).ravel()
        # obstacle rows: -n . v_i <= delta_max max(-h, 0) (module doc)
        if len(p.obstacles):
            ob = obstacle_rows(x, p.obstacle_inflation, p.sensing_radius, p.obstacles, p.control_dt, p.slack_max,
                               p.brake_accel)
            mo = len(ob)
            rows = np.concatenate([rows, m + np.repeat(np.arange(mo), 2)])
            cols = np.concatenate([cols, (2 * ob.agent[:, None] + np.array([0, 1])).ravel()])
            vals = np.concatenate([vals, ob.A.reshape(-1)])
            b_ob = np.where(ob.h < 0, -ob.h * ob.slack_hi, 0.0)
        else:
            mo, b_ob = 0, np.zeros(0)
        A_in, b_in = input_rows(p, obs.own_heading)
        k = A_in.shape[1]
        r_in = m + mo + np.arange(n * k)
        rows = np.concatenate([rows, np.repeat(r_in, 2)])
        cols = np.concatenate([cols, (2 * np.repeat(np.arange(n), k)[:, None] + np.array([0, 1])).ravel()])
        vals = np.concatenate([vals, A_in.reshape(-1)])
        Acon = sp.csc_matrix((vals, (rows, cols)), shape=(m + mo + n * k, 2 * n))
        # gamma max(h, 0): once a pair is inside d_c (tracking error) it may not close further;
        # v = 0 then satisfies every row, so the QP is always feasible
        u = np.concatenate([self.gamma * np.maximum(h, 0.0), b_ob, b_in.reshape(-1)])
        l = np.full(u.shape, -np.inf)
        P = sp.identity(2 * n, format="csc") * 2.0
        q = -2.0 * v_nom.reshape(-1)
        t1 = clock.now()
        status = np.full(n, STATUS_SOLVED, dtype=np.int64)
        try:
            prob = osqp.OSQP()
            prob.setup(P, q, Acon, l, u, verbose=False, eps_abs=1e-6, eps_rel=1e-6, polishing=False, max_iter=20000)
            res = prob.solve(raise_error=False)
            self.last_osqp_status = int(res.info.status_val)
            ok = res.info.status_val == osqp.SolverStatus.OSQP_SOLVED and np.all(np.isfinite(res.x))
        except Exception:
            ok = False
        if ok:
            v = res.x.reshape(n, 2).copy()
        else:
            v = np.zeros((n, 2))
            status[:] = STATUS_FALLBACK_SOLVER
        t2 = clock.now()
        n_pair = np.bincount(np.concatenate([pi, pj]), minlength=n)
        return self._output(v, status, V, np.concatenate([pi, pj]), np.concatenate([pj, pi]), n_pair + k, n_pair,
                            t0, t1, t2)
