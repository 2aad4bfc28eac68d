"""The distributed controller: every agent's QP (11), assembled for the whole fleet at once.

Each agent's QP uses only that agent's own state and its estimates of its neighbours
(:class:`~ftcbf_mj.sensing.Observations`); rows are assembled for all
agents (one function per row family: :mod:`.rows`, :mod:`.pair_rows`), then solved for all
agents by the solver named in the scene (:mod:`.solvers`).  numpy and numba kernels (``*_kernel.py``): no MuJoCo, no Rerun,
no scene: the parameters come as a :class:`~.params.FleetParams`.

One step (:meth:`FleetController.step`):

0. estimate (:meth:`FleetController.estimate`): observers with ``set_membership`` read the
   centre c and radius r <= eps of a set that contains the neighbour (:mod:`.estimation`) in
   place of the raw estimate and eps; the rows stay sound because D(c, r) lies inside
   D(c, eps), the disc the reach and (11e) assume, and the cone rows take sin beta = r / |x_i - c|;
   then every agent parked at its goal moves its target off a neighbour's path (:meth:`FleetController.make_way`,
   :mod:`.yielding`, at ``yield_speed``; no barrier row changes, the CLF row tracks the moved target);
1. assemble (:meth:`FleetController.assemble`, testable without solving): the cost on v
   (smoothing, nominal velocity, damped goal approach), input rows (11b) with the rate rows and
   the speed cap, the fixed-time CLF row (11c), the safe set (11d), the workspace, the user
   barriers, the obstacle rows (:mod:`.obstacle_rows`), and the robust pair rows (11e) or cone
   rows of the constrained neighbours.  With waypoints, the CLF row and the goal approach
   track each agent's current target (``routing.advance_waypoints``: move on within
   ``waypoint_switch`` of it with the next target in sight; then the goal); an auto-routed agent
   stalled where the segment to its target meets an obstacle steers along a route re-planned
   from where it is first (:mod:`.detour`);
2. the deadlock bias of stalled agents (:mod:`.deadlock`: cost only);
3. solve; every agent whose QP is infeasible or whose answer fails the row check gets the
   least-violation fallback command, with its status; with ``row_reachability = "floor"``
   (:mod:`.reachability`) the assembly has raised the pair rows the rate box cannot meet (within
   the reach budget) and the fallback is the pair-first one (pair rows first, then the goal);
4. report (:class:`~.diagnostics.ControlOutput`): command, status, V, h_S, delta_1, delta_2
   (the slack of the most active safe-set row), row and neighbour counts, timings.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from .. import clock
from ..routing import advance_waypoints, current_targets
from ..sensing import Observations
from .deadlock import DeadlockMonitor
from .detour import DetourState
from .yielding import limit_target_step, yield_targets
from .diagnostics import AssemblyDiagnostics, ControlOutput, fallback_causes
from .reachability import FloorReport
from .estimation import EstimateBounds, make_estimator
from .obstacle_rows import set_obstacle_rows
from .stop_plan import guard_commands
from .pair_rows import pair_rows, select_pairs
from .reachability import floor_rows, obstacle_caps, pair_first_fallback
from .params import CLF_ROW, FleetParams
from .rows import (
    barrier_rows,
    clf_row,
    cost_terms,
    goal_approach_cost,
    input_rows,
    safe_set_rows,
    set_input_rows,
    wheel_speed_cap,
    workspace_rows,
)
from .solvers import make_solver
from .solvers.problem import STATUS_FALLBACK_INFEASIBLE, STATUS_SOLVED, QPBatch, QPSolution


class FleetController:
    """Every agent's controller; call :meth:`step` with :class:`Observations` only.

    ``solver``: one of :data:`ftcbf_mj.options.SOLVERS`.  State kept between steps: each agent's
    last command and the headings it was mapped at (smoothing cost, rate rows), and the deadlock
    monitor's timers.
    """

    def __init__(self, params: FleetParams, solver: str = "osqp"):
        self.p = params
        self.solver_name = solver
        self.solver = make_solver(solver, params.n, params.n_slots)
        self.floor_on = bool(np.any(params.row_floor))  # reachable floor and pair-first fallback (.reachability)
        self._rescue = None  # the pair-first fallback's own solver (its sub-batches must not disturb warm starts)
        self.deadlock = DeadlockMonitor(params.n, params.control_dt, params.stall_window)
        self._u_prev = np.zeros((params.n, 2))  # each agent's own last command
        self._prev_heading: np.ndarray | None = None  # headings the last command was mapped at
        self._stop_plan = np.zeros(params.n, dtype=np.int64)  # the stop plan recorded for it (.stop_plan)
        self.waypoint = np.zeros(params.n, dtype=np.int64)  # each agent's current target (len(waypoints): goal)
        self.target = params.goal  # the current targets (N, 2)
        self.detours = DetourState(params)  # auto-routed agents pushed behind an obstacle (.detour)
        self._yield_target = params.goal.copy()  # each parked agent's yielding target (its goal if none)
        # set-membership estimation for the observers that asked for it (one state per ordered pair)
        self.estimator = make_estimator("set_membership", EstimateBounds(
            params.measurement_error, params.velocity_error, params.estimate_speed, np.full(params.n, np.inf)),
            displacement=params.estimate_displacement) if np.any(params.set_membership) else None

    def advance_targets(self, x: np.ndarray) -> None:
        """Move every agent on along its waypoints, then along its detour or into a new one
        (class doc, :mod:`.detour`); no-op without waypoints and auto routes."""
        p = self.p
        if p.has_waypoints:
            self.waypoint = advance_waypoints(x, p.waypoints, self.waypoint, p.goal, p.waypoint_switch,
                                              p.obstacle_inflation, p.obstacles)
            self.target = current_targets(p.waypoints, self.waypoint, p.goal)
        if self.detours.enabled:
            base = self.target if p.has_waypoints else p.goal
            self.target = self.detours.update(x, self.waypoint, base, self.deadlock.stalled)

    @property
    def tracks_targets(self) -> bool:
        """Some agent's target can differ from its goal (waypoints, or detours)."""
        return self.p.has_waypoints or self.detours.enabled

    def target_serial(self) -> np.ndarray | None:
        """(N,) int that changes whenever an agent's target does (waypoint passed, detour planned or
        point passed; the deadlock monitor restarts its window on a change); None: targets are goals."""
        return self.waypoint + self.detours.serial if self.tracks_targets else None

    def make_way(self, obs: Observations) -> None:
        """Set ``target`` of every agent parked at its goal (reached once, every waypoint passed)
        off its sensed neighbours' paths (:mod:`.yielding`), moving it by at most ``yield_speed`` x dt a
        period; the others keep theirs."""
        if not self.p.any_yields:
            return
        final = self.heading_for_goal()
        parked = self.deadlock.arrived & (True if final is None else final) & (self.p.yield_margin > 0)
        if parked.any():  # a parked agent's target is its goal, moved (or not) every step, at yield_speed
            wanted = yield_targets(self.p, obs, self.p.goal, parked)
            if wanted is self.p.goal and np.array_equal(self._yield_target, self.p.goal):
                return  # nobody yields and every yielding target is back at its goal: targets unchanged
            moved = limit_target_step(self._yield_target, wanted, self.p.yield_speed * self.p.control_dt)
            self._yield_target = np.where(parked[:, None], moved, self.p.goal)
            self.target = np.where(parked[:, None], moved, self.target)

    def heading_for_goal(self) -> np.ndarray | None:
        """(N,) bool: each agent's current target is its goal, every waypoint passed and no detour
        (None: no waypoints, no detours: every target is the goal)."""
        if not self.tracks_targets:
            return None
        return (self.waypoint >= self.p.n_waypoints) & ~self.detours.active()

    def estimate(self, obs: Observations) -> tuple[Observations, np.ndarray | None]:
        """Advance the estimator by one period and return the observations the pair rows read:
        for observers with ``set_membership``, the set's centre replaces the raw estimate, and
        the (P,) radius of a disc containing the neighbour (None: every observer is raw, eps)."""
        if self.estimator is None:
            return obs, None
        e = self.estimator.update(obs, self.p.control_dt)  # every step, pairs or none: its clock is the loop's
        if not len(obs.pair_i):
            return obs, None
        use = self.p.set_membership[obs.pair_i]
        pos = np.where(use[:, None], e.position, obs.est_position)
        radius = np.where(use, e.radius, self.p.measurement_error[obs.pair_i])
        return dataclasses.replace(obs, est_position=pos), radius

    def assemble(self, obs: Observations, radius: np.ndarray | None = None) -> tuple[QPBatch, AssemblyDiagnostics]:
        """QP (11) for every agent from its observations (no solving); ``radius``: (P,) radius of
        the disc around each estimate that contains the neighbour (None: eps, the raw disc)."""
        p = self.p
        x = obs.own_position
        qp = QPBatch.empty(p.n, p.n_slots)
        cost_terms(qp, p, self._u_prev)
        goal_approach_cost(qp, p, x, self.target)
        set_input_rows(qp, *input_rows(p, obs.own_heading, self._u_prev, self._prev_heading))
        hS, safe_cols = safe_set_rows(qp, p, x)
        hS, ws_cols = workspace_rows(qp, p, x, hS)
        barrier_rows(qp, p, x)
        n_obst, obst_overflow = set_obstacle_rows(qp, p, x)
        n_sensed = np.bincount(obs.pair_i, minlength=p.n) if len(obs.pair_i) else np.zeros(p.n, np.int64)
        # a differential drive with nothing in sight (no neighbour, no obstacle within R_s) turns toward its target
        V = clf_row(qp, p, x, self.target, self.heading_for_goal(), obs.own_heading, (n_sensed == 0) & (n_obst == 0))
        constrained = np.zeros(len(obs.pair_i), dtype=bool)
        n_pair, overflow = np.zeros(p.n, dtype=np.int64), 0
        floor, reach = None, None
        cap = np.zeros((p.n, qp.n_slots)) if self.floor_on else None
        if len(obs.pair_i):
            geo = select_pairs(p, obs)
            n_pair, overflow = pair_rows(qp, p, obs, geo, radius, cap)
            constrained, reach = geo.constrained, geo.reach
        if cap is not None and (len(obs.pair_i) or n_obst.any()):
            if n_obst.any():
                obstacle_caps(qp, cap, self.guarded())
            cap[~p.row_floor] = 0.0
            floor = floor_rows(qp, cap)
        return qp, AssemblyDiagnostics(V=V, hS=hS, constrained=constrained, overflow=overflow, n_pair=n_pair,
                                       safe_cols=safe_cols + ws_cols,
                                       n_obstacle=n_obst if p.n_obstacle_slots else None,
                                       obstacle_overflow=obst_overflow, floor=floor, pair_reach=reach,
                                       n_sensed=n_sensed)

    def step(self, obs: Observations) -> ControlOutput:
        """One control step of the fleet (module doc)."""
        t0 = clock.now()
        self.advance_targets(obs.own_position)
        obs, radius = self.estimate(obs)
        self.make_way(obs)
        qp, diag = self.assemble(obs, radius)
        self.deadlock.apply(qp, self.p, obs.own_velocity, diag.V, obs,
                            self.target_serial(), self.heading_for_goal(), diag.pair_reach)
        t1 = clock.now()
        sol = self.solver.solve(qp)
        pair_first, excess = self._pair_first(qp, sol, diag.floor)
        stopped = self._stop_guard(obs, sol, diag.n_obstacle)
        t2 = clock.now()
        v = sol.v
        cause, cause_neighbor, cause_violation = fallback_causes(qp, v, sol.status)
        self._u_prev = np.array(v, dtype=float, copy=True)
        self._prev_heading = np.array(obs.own_heading, dtype=float, copy=True)
        delta1 = sol.s[:, CLF_ROW]
        self.deadlock.record(delta1, sol.status == STATUS_SOLVED)
        # report delta_1 in the paper's units (coefficient V): same sign, same certificate (rows.py)
        coef, Vd = -qp.c[:, CLF_ROW], diag.V
        scaled = (Vd > 0) & (coef != Vd)
        delta1 = np.where(scaled, delta1 * coef / np.where(scaled, Vd, 1.0), delta1)
        return ControlOutput(
            command=v,
            status=sol.status,
            V=diag.V,
            hS=diag.hS,
            delta1=delta1,
            delta2=_most_active_slack(qp, sol.s, diag.safe_cols),
            n_rows=qp.rows_per_agent(),
            n_pair_rows=diag.n_pair,
            n_neighbors=diag.n_sensed,
            solve_time_s=sol.solve_time_s,
            pair_i=obs.pair_i,
            pair_j=obs.pair_j,
            pair_constrained=diag.constrained,
            overflow=diag.overflow,
            deadlocked=self.deadlock.deadlocked.copy(),
            stalled=self.deadlock.stalled.copy(),
            bias_side=self.deadlock.side.copy(),
            assembly_s=t1 - t0,
            solve_s=t2 - t1,
            qp=qp,
            solution=sol,
            waypoint=self.waypoint.copy() if self.p.has_waypoints else None,
            target=np.array(self.target, dtype=float, copy=True),
            detour=self.detours.remaining() if self.detours.enabled else None,
            replanned=self.detours.replanned.copy() if self.detours.enabled else None,
            n_obstacle_rows=diag.n_obstacle,
            obstacle_overflow=diag.obstacle_overflow,
            fallback_cause=cause,
            fallback_neighbor=cause_neighbor,
            fallback_violation=cause_violation,
            lifted_rows=None if diag.floor is None else diag.floor.lifted,
            row_lift=None if diag.floor is None else diag.floor.lift,
            pair_first=pair_first,
            fallback_pair_excess=excess,
            stop_step=stopped,
            obstacle_lifted_rows=None if diag.floor is None else diag.floor.obstacle_lifted,
        )

    def guarded(self) -> np.ndarray:
        """(N,) bool: the agents whose every command the stop-plan guard checks beside obstacles (rate-limited
        differential drives, :mod:`.stop_plan`)."""
        return self.p.is_diffdrive & (self.p.accel_limit > 0)

    def _stop_guard(self, obs: Observations, sol: QPSolution, n_obstacle: np.ndarray | None) -> np.ndarray | None:
        """Replace, in ``sol.v``, the command of every rate-limited differential drive with an obstacle row
        whose stop plans would all enter an inflated obstacle by the nearest rate-box command with a clear stop
        plan (:mod:`.stop_plan`); returns (N,) bool "replaced" (None without obstacle rows)."""
        p = self.p
        if n_obstacle is None:
            return None
        on = np.flatnonzero(self.guarded() & (n_obstacle > 0))
        stopped = np.zeros(p.n, dtype=bool)
        if on.size:
            ph = None if self._prev_heading is None else self._prev_heading[on]
            rim_cap = wheel_speed_cap(p, on) * p.wheel_radius[on]
            u, stopped[on], self._stop_plan[on] = guard_commands(
                obs.own_position[on], obs.own_heading[on], sol.v[on], self._u_prev[on], ph, self._stop_plan[on],
                p.lookahead[on], p.track_width[on], p.accel_limit[on], rim_cap, p.control_dt,
                p.obstacle_inflation[on], p.obstacles)
            sol.v[on] = u
        return stopped

    def _pair_first(self, qp: QPBatch, sol: QPSolution,
                    floor: FloorReport | None) -> tuple[np.ndarray | None, np.ndarray | None]:
        """Replace, in ``sol``, the fallback command of every failed agent with ``row_reachability =
        "floor"`` by the pair-first fallback (:func:`.reachability.pair_first_fallback`); agents
        whose QP was infeasible and whose joint floor stays within the caps become solved
        (``sol.status``), their raises added to ``floor`` (a solver failure keeps its status).
        Returns (N,) bool "the fallback command is stage 2's" and (N,) m/s the fallbacks'
        pair-row excess (None if the floor is off)."""
        if not self.floor_on:
            return None, None
        n = self.p.n
        solved, excess = np.zeros(n, dtype=bool), np.zeros(n)
        fb = np.flatnonzero((sol.status != STATUS_SOLVED) & self.p.row_floor)
        if fb.size:
            if self._rescue is None:
                self._rescue = make_solver(self.solver_name, n, self.p.n_slots)
            cap_left = floor.cap_left if floor is not None else np.zeros(qp.b.shape)
            res = pair_first_fallback(qp, fb, self._rescue.solve, cap_left)
            sol.v[fb], sol.s[fb] = res.v, res.s
            within = res.within & (sol.status[fb] == STATUS_FALLBACK_INFEASIBLE)  # a solver failure stays one
            ok = fb[within]
            sol.status[ok] = STATUS_SOLVED
            if floor is not None:
                floor.lifted[ok] += res.lifted[within]
                floor.lift[ok] += res.lift[within]
            still = ~within
            solved[fb[still]], excess[fb[still]] = res.solved[still], res.excess[still]
        return solved, excess


def _most_active_slack(qp: QPBatch, s: np.ndarray, cols: list[int]) -> np.ndarray:
    """(N,) slack of the active row with the largest barrier value h among ``cols`` (0 without any)."""
    if not cols:
        return np.zeros(qp.n_agents)
    if len(cols) == 1:  # one safe-set row: the argmax below always picks it
        return s[:, cols[0]].copy()
    hvals = np.where(qp.active[:, cols], qp.c[:, cols], -np.inf)
    pick = np.argmax(hvals, axis=1)
    return s[np.arange(qp.n_agents), np.asarray(cols)[pick]]
