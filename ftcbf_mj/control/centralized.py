"""Baselines for the benchmark: a centralised barrier-certificate QP and ORCA (pyrvo).

Both have the interface of :class:`~ftcbf_mj.control.controller.FleetController`
(``step(obs) -> ControlOutput``), so ``simulation.simulate(controller=...)`` runs them
on the same engine, with the same metrics, as the distributed controller.

Centralised barrier certificate (``controller = "centralized"``)
------------------------------------------------------------------
One QP over every agent's velocity, like the Robotarium's barrier certificates:

    minimise    sum_i |v_i - v_nom_i|^2
    subject to  2 (x_i - x_j)^T (v_i - v_j) >= -gamma h_ij      every pair closer than r_pairs
                h_ij = |x_i - x_j|^2 - d_c^2 ,  d_c = d_s + l_i + l_j + margin
                (gamma max(h, 0) on the right: a pair already inside d_c may not close
                further, so v = 0 is always feasible)
                A_u,i v_i <= b_u,i                              every agent's input rows

``v_nom`` is a saturated go-to-goal velocity (gain ``k_p``, speed at most the input
limit).  The centre knows every true controlled point exactly (no measurement error,
no neighbour velocity estimates): it is the idealised comparison, not a robust one.
``gamma = 0.5 / control_dt`` keeps the sampled loop from overshooting (h_{k+1} >= h_k
(1 - gamma dt) to first order).  Solved with OSQP, set up afresh every step (the pair
set changes); an OSQP failure falls back to braking (v = 0, which satisfies every pair
row of this QP).  A small right-hand turn of v_nom while an agent is stalled breaks
symmetric deadlocks (cost only).

ORCA (``controller = "orca"``)
-------------------------------
RVO2's ORCA through the ``pyrvo`` binding (optional: ``pip install pyrvo``): every
step each agent's RVO position and velocity are set from the simulated robots, its
preferred velocity is the same saturated go-to-goal velocity, and ``do_step`` gives the
new velocity, which is the command.  Agent radius d_s / 2 (ORCA's collision-free set is
then "no pair closer than d_s"), neighbour distance R_s, time horizon ``orca_horizon``.
ORCA's velocity is a disc of radius max speed; the box input rows are applied by
scaling it into the box (holonomic) or the wheel rows (diffdrive) when needed.
"""

from __future__ import annotations

import time

import numpy as np
import scipy.sparse as sp
from scipy.spatial import cKDTree

from ..robots import box_rows, wheel_limit_rows
from .diagnostics import ControlOutput
from .params import FleetParams
from .solvers.problem import STATUS_FALLBACK_SOLVER, STATUS_SOLVED

CONTROLLERS = ("distributed", "centralized", "orca")


def nominal_velocity(x: np.ndarray, goal: np.ndarray, speed: np.ndarray, k_p: float = 5.0) -> np.ndarray:
    """Saturated go-to-goal velocity: k_p (goal - x), at most ``speed`` in norm."""
    d = goal - x
    v = k_p * d
    n = np.linalg.norm(v, axis=1)
    scale = np.minimum(1.0, speed / np.maximum(n, 1e-12))
    return v * scale[:, None]


def _input_rows(p: FleetParams, headings: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    A, b = box_rows(p.input_limit, p.n)
    if np.any(p.is_diffdrive):
        dd = p.is_diffdrive
        A_w, b_w = wheel_limit_rows(headings[dd], p.lookahead[dd], p.wheel_radius[dd], p.track_width[dd],
                                    p.max_wheel_speed[dd])
        A, b = A.copy(), b.copy()
        A[dd], b[dd] = A_w, b_w
    return A, b


def _into_input_set(v: np.ndarray, A: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Scale each v (toward 0) until A_i v <= b_i holds (0 is inside every input set)."""
    lhs = np.einsum("nkd,nd->nk", A, v)
    ratio = np.max(np.where(lhs > 0, lhs / np.maximum(b, 1e-12), 0.0), axis=1)
    return v / np.maximum(ratio, 1.0)[:, None]


class _Baseline:
    def __init__(self, params: FleetParams, k_p: float = 5.0):
        self.p = params
        self.k_p = k_p
        self._stall = np.zeros(params.n)

    def _nominal(self, x: np.ndarray, own_v: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        p = self.p
        speed = np.where(np.isfinite(p.max_speed), p.max_speed, p.input_limit)
        speed = np.minimum(speed, p.input_limit)
        v_nom = nominal_velocity(x, p.goal, speed, self.k_p)
        dist = np.linalg.norm(p.goal - x, axis=1)
        away = dist > p.goal_radius
        stalled = away & (np.linalg.norm(own_v, axis=1) < p.deadlock_speed)
        self._stall = np.where(stalled, self._stall + p.control_dt, 0.0)
        turn = self._stall >= p.deadlock_time
        if np.any(turn):  # right-hand turn of the nominal velocity (cost only)
            c, s = np.cos(-0.5), np.sin(-0.5)
            vt = v_nom[turn]
            v_nom[turn] = np.stack([c * vt[:, 0] - s * vt[:, 1], s * vt[:, 0] + c * vt[:, 1]], axis=1)
        V = dist**2 - p.goal_radius**2
        return v_nom, V

    def _output(self, v, status, V, pi, pj, n_rows, n_pair, t0, t1, t2) -> ControlOutput:
        n = self.p.n
        n_nb = np.bincount(pi, minlength=n) if len(pi) else np.zeros(n, np.int64)
        return ControlOutput(
            command=v, status=status, V=V, hS=np.full(n, -np.inf), delta1=np.zeros(n), delta2=np.zeros(n),
            n_rows=n_rows, n_pair_rows=n_pair, n_neighbors=n_nb, solve_time_s=np.full(n, (t2 - t1) / max(n, 1)),
            pair_i=pi, pair_j=pj, pair_constrained=np.ones(len(pi), dtype=bool), overflow=0,
            deadlocked=self._stall >= self.p.deadlock_time, assembly_s=t1 - t0, solve_s=t2 - t1,
        )


class CentralizedController(_Baseline):
    """One barrier-certificate QP over all agents (see module doc). ``step(obs) -> ControlOutput``."""

    def __init__(self, params: FleetParams, margin: float = 0.05, gamma: float | None = None,
                 pair_radius: float | None = None, k_p: float = 5.0):
        super().__init__(params, k_p)
        self.d_c = params.safety_distance + params.lookahead * 2 + margin  # per agent (i's view)
        self.gamma = gamma if gamma is not None else 0.5 / params.control_dt
        self.pair_radius = pair_radius if pair_radius is not None else float(np.max(params.sensing_radius))
        self.last_osqp_status = None

    def step(self, obs) -> ControlOutput:
        import osqp

        t0 = time.perf_counter()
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
        A_in, b_in = _input_rows(p, obs.own_heading)
        k = A_in.shape[1]
        r_in = m + np.arange(n * k)
        rows = np.concatenate([rows, np.repeat(r_in, 2)])
        cols = np.concatenate([cols, (2 * np.repeat(np.arange(n), k)[:, None] + np.array([0, 1])).ravel()])
        vals = np.concatenate([vals, A_in.reshape(-1)])
        Acon = sp.csc_matrix((vals, (rows, cols)), shape=(m + n * k, 2 * n))
        # gamma max(h, 0): once a pair is inside d_c (tracking error) it may not close further;
        # v = 0 then satisfies every row, so the QP is always feasible
        u = np.concatenate([self.gamma * np.maximum(h, 0.0), b_in.reshape(-1)])
        l = np.full(u.shape, -np.inf)
        P = sp.identity(2 * n, format="csc") * 2.0
        q = -2.0 * v_nom.reshape(-1)
        t1 = time.perf_counter()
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
        t2 = time.perf_counter()
        n_pair = np.bincount(np.concatenate([pi, pj]), minlength=n)
        return self._output(v, status, V, np.concatenate([pi, pj]), np.concatenate([pj, pi]), n_pair + k, n_pair,
                            t0, t1, t2)


class OrcaController(_Baseline):
    """ORCA (RVO2) through pyrvo, on the simulated robots' controlled points. ``step(obs) -> ControlOutput``."""

    def __init__(self, params: FleetParams, horizon: float = 1.0, max_neighbors: int = 24, k_p: float = 5.0):
        try:
            import pyrvo
        except ImportError as exc:  # optional bench dependency
            raise RuntimeError("controller 'orca' needs pyrvo: pip install pyrvo (or pip install ftcbf-mj[bench])") from exc
        super().__init__(params, k_p)
        p = params
        speed = np.minimum(np.where(np.isfinite(p.max_speed), p.max_speed, p.input_limit), p.input_limit)
        self.sim = pyrvo.RVOSimulator(p.control_dt, float(np.max(p.sensing_radius)), max_neighbors, horizon, horizon,
                                      float(np.max(p.safety_distance)) / 2 + float(np.max(p.lookahead)),
                                      float(np.max(speed)))
        self.ids = [self.sim.add_agent((0.0, 0.0)) for _ in range(p.n)]
        for i in self.ids:
            self.sim.set_agent_radius(i, float(p.safety_distance[i]) / 2 + float(p.lookahead[i]))
            self.sim.set_agent_max_speed(i, float(speed[i]))

    def step(self, obs) -> ControlOutput:
        t0 = time.perf_counter()
        p = self.p
        x = obs.own_position
        v_nom, V = self._nominal(x, obs.own_velocity)
        sim = self.sim
        xs, vs, vn = x.tolist(), obs.own_velocity.tolist(), v_nom.tolist()
        for i in self.ids:
            sim.set_agent_position(i, tuple(xs[i]))
            sim.set_agent_velocity(i, tuple(vs[i]))
            sim.set_agent_pref_velocity(i, tuple(vn[i]))
        t1 = time.perf_counter()
        sim.do_step()
        v = np.array([sim.get_agent_velocity(i).to_tuple() for i in self.ids], dtype=float)
        A_in, b_in = _input_rows(p, obs.own_heading)
        v = _into_input_set(v, A_in, b_in)
        t2 = time.perf_counter()
        z = np.zeros(0, dtype=np.int64)
        return self._output(v, np.full(p.n, STATUS_SOLVED, dtype=np.int64), V, z, z,
                            np.full(p.n, A_in.shape[1]), np.zeros(p.n, np.int64), t0, t1, t2)


def make_controller(name: str, params: FleetParams, solver: str):
    """The fleet controller by name: "distributed" (the paper's, per agent), "centralized" or "orca"."""
    if name == "distributed":
        from .controller import FleetController

        return FleetController(params, solver=solver)
    if name == "centralized":
        return CentralizedController(params)
    if name == "orca":
        return OrcaController(params)
    raise ValueError(f"unknown controller {name!r}: use one of {CONTROLLERS}")
