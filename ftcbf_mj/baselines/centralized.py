"""Centralised barrier certificate (``controller = "centralized"``): one QP over every agent's velocity.

Like the Robotarium's barrier certificates:

    minimise    sum_i |v_i - v_nom_i|^2
    subject to  2 (x_i - x_j)^T (v_i - v_j) >= -gamma_ij h_ij   every pair closer than r_pairs
                h_ij = |x_i - x_j|^2 - d_c^2 ,  d_c = d_s + l_i + l_j + margin
                (gamma_ij max(h, 0) on the right: a pair already inside d_c may not close
                further, so v = 0 satisfies every pair row)
                -n_ik . v_i <= delta_max,ik max(-h_ik, 0)       every obstacle k within R_s of agent i
                A_u,i v_i <= b_u,i                              every agent's input rows

``v_nom`` is the saturated go-to-goal velocity of :mod:`.base`.  The centre knows every true
controlled point exactly (no measurement error, no neighbour velocity estimates): it is the
idealised comparison, not a robust one.

Per-pair rate.  Near d_c a pair row bounds the closing speed by about gamma_ij times the gap, so a
pair that meets the row at closing speed w must shed it at about gamma_ij w; shared by its two robots,
each brakes at gamma_ij w / 2.  Hence

    gamma_ij = min(gamma, 2 min(a_i, a_j) / (w_i + w_j)),   gamma = 0.5 / control_dt,

with a_i the robot's braking capability (``brake_accel``, inf for an unlimited robot) and w_i the
fastest its controlled point moves (its speed cap, or ``max_speed``: the input box's diagonal, the
wheels' limit).  ``gamma`` alone keeps the sampled loop from overshooting
(h_{k+1} >= h_k (1 - gamma dt) to first order).

Input rows: the distributed controller's own (:func:`~ftcbf_mj.control.rows.input_rows`: box or
wheel limits, speed cap, and the rate rows around the last command), so the centre asks nothing
of a robot its wheels cannot follow.  v = 0 may then break a rate row: where the QP is infeasible
it is solved again with the limits alone (:func:`.base.input_rows`, v = 0 feasible) and every agent's
status is ``fallback_infeasible``; where that fails too the fleet brakes (v = 0,
``fallback_solver``).  Solved with OSQP, set up afresh every step (the pair set changes); an
iterate that OSQP reports inaccurate or stopped at ``max_iter`` is used if it keeps every row
within ``ROW_TOL`` (checked here: the symmetric moments of a circle stall OSQP's dual residual
at about 3e-3 with the iterate inside every row).

Obstacle rows: the distributed controller's own (:func:`~ftcbf_mj.control.obstacle_rows.obstacle_rows`,
h_ik = R_i - sd_k(x_i) with R_i = body radius + lookahead + tracking margin, the same slack
bound delta_max, the slack at that bound), so v = 0 still satisfies every row.  Agents follow
their waypoints (:mod:`.base`).  Measurements: docs/reliability.md, "The centralised baseline".
"""

from __future__ import annotations


import numpy as np
import osqp
import scipy.sparse as sp
from scipy.spatial import cKDTree

from .. import clock
from ..control import ControlOutput, FleetParams
from ..control.obstacle_rows import obstacle_rows
from ..control.solvers.problem import STATUS_FALLBACK_INFEASIBLE, STATUS_FALLBACK_SOLVER, STATUS_SOLVED
from ..control.rows import input_rows
from .base import BaselineController
from .base import input_rows as limit_rows


# OSQP answers whose iterate may be used: solved, or (checked against every row, within ROW_TOL)
# solved inaccurately or stopped at max_iter (module doc)
_ANSWERS = (osqp.SolverStatus.OSQP_SOLVED, osqp.SolverStatus.OSQP_SOLVED_INACCURATE,
            osqp.SolverStatus.OSQP_MAX_ITER_REACHED)
ROW_TOL = 1e-5  # m^2/s on a pair row: about 1e-5 m/s of closing speed at |r| = d_c


class CentralizedController(BaselineController):
    """One barrier-certificate QP over all agents (see module doc). ``step(obs) -> ControlOutput``."""

    def __init__(self, params: FleetParams, margin: float = 0.05, gamma: float | None = None,
                 pair_radius: float | None = None, k_p: float = 5.0):
        super().__init__(params, k_p)
        self.d_c = params.safety_distance + params.lookahead * 2 + margin  # per agent (i's view)
        self.gamma = gamma if gamma is not None else 0.5 / params.control_dt
        self.pair_radius = pair_radius if pair_radius is not None else float(np.max(params.sensing_radius))
        # the fastest each agent's controlled point moves: its speed cap, or its top speed (box diagonal, wheels)
        self.speed = np.minimum(params.max_speed, params.speed_cap)
        self.last_osqp_status = None
        self._u_prev = np.zeros((params.n, 2))
        self._prev_heading: np.ndarray | None = None  # None before the first step: robots start at rest

    def pair_gamma(self, pi: np.ndarray, pj: np.ndarray) -> np.ndarray:
        """gamma_ij = min(gamma, 2 min(a_i, a_j) / (w_i + w_j)) for each pair (module doc)."""
        a = np.minimum(self.p.brake_accel[pi], self.p.brake_accel[pj])
        w = np.maximum(self.speed[pi] + self.speed[pj], 1e-9)
        return np.minimum(self.gamma, 2.0 * a / w)

    def _solve(self, P, q, rows, cols, vals, A_in, b_in, b_pair) -> np.ndarray | None:
        """Minimise |v - v_nom|^2 over the pair and obstacle rows (b_pair) and the input rows A_in v <= b_in;
        (N, 2) velocities, or None where OSQP does not report a solution."""
        n, k = A_in.shape[0], A_in.shape[1]
        vals = np.concatenate([vals, A_in.reshape(-1)])
        A = sp.csc_matrix((vals, (rows, cols)), shape=(len(b_pair) + n * k, 2 * n))
        u = np.concatenate([b_pair, b_in.reshape(-1)])
        try:
            prob = osqp.OSQP()
            prob.setup(P, q, A, np.full(u.shape, -np.inf), u, verbose=False, eps_abs=1e-6, eps_rel=1e-6,
                       polishing=False, max_iter=20000)
            res = prob.solve(raise_error=False)
        except Exception:
            return None
        self.last_osqp_status = int(res.info.status_val)
        if res.info.status_val not in _ANSWERS or not np.all(np.isfinite(res.x)):
            return None
        if res.info.status_val != osqp.SolverStatus.OSQP_SOLVED and np.max(A @ res.x - u, initial=0.0) > ROW_TOL:
            return None  # an unconverged iterate is used only where it keeps every row
        return res.x.reshape(n, 2).copy()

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
        A_in, b_in = input_rows(p, obs.own_heading, self._u_prev, self._prev_heading)
        k = A_in.shape[1]
        r_in = m + mo + np.arange(n * k)
        rows = np.concatenate([rows, np.repeat(r_in, 2)])
        cols = np.concatenate([cols, (2 * np.repeat(np.arange(n), k)[:, None] + np.array([0, 1])).ravel()])
        b_pair = np.concatenate([self.pair_gamma(pi, pj) * np.maximum(h, 0.0), b_ob])
        P = sp.identity(2 * n, format="csc") * 2.0
        q = -2.0 * v_nom.reshape(-1)
        t1 = clock.now()
        status = np.full(n, STATUS_SOLVED, dtype=np.int64)
        v = self._solve(P, q, rows, cols, vals, A_in, b_in, b_pair)
        if v is None:  # the rate rows and the pair rows disagree: brake at the robots' own limits
            A_lim, b_lim = limit_rows(p, obs.own_heading)
            v = self._solve(P, q, rows, cols, vals, A_lim, b_lim, b_pair)
            status[:] = STATUS_FALLBACK_INFEASIBLE
        if v is None:
            v = np.zeros((n, 2))
            status[:] = STATUS_FALLBACK_SOLVER
        self._u_prev, self._prev_heading = v.copy(), np.array(obs.own_heading, dtype=float)
        t2 = clock.now()
        n_pair = np.bincount(np.concatenate([pi, pj]), minlength=n)
        return self._output(v, status, V, np.concatenate([pi, pj]), np.concatenate([pj, pi]), n_pair + k, n_pair,
                            t0, t1, t2)
