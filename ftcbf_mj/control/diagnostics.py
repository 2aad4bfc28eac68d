"""What one control step reports: the assembly's by-products and the step's output.

:class:`AssemblyDiagnostics` is what :meth:`FleetController.assemble` learns while building the
rows (barrier values, which pairs entered); :class:`ControlOutput` is the step's result that the
simulation loop records (the baselines return the same type).  :func:`fallback_causes` names
why an agent fell back (which row its least-violation command still violates most: its family, the
neighbour of a pair row, and by how much).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .reachability import FloorReport
from .solvers.problem import ROW_OBSTACLE, ROW_PAIR, STATUS_SOLVED, QPBatch, QPSolution


@dataclass
class AssemblyDiagnostics:
    """By-products of assembling every agent's QP (11)."""

    V: np.ndarray  # (N,) CLF value h_G
    hS: np.ndarray  # (N,) largest safe-set / workspace barrier value (-inf without one)
    constrained: np.ndarray  # (P,) bool: the sensed pair entered the observer's QP
    overflow: int  # constrained pairs that did not fit the pair slots (farthest dropped)
    n_pair: np.ndarray  # (N,) constrained neighbours per agent
    safe_cols: list[int]  # slots of the safe-set and workspace rows
    n_obstacle: np.ndarray | None = None  # (N,) obstacle rows per agent (None without obstacles)
    obstacle_overflow: int = 0  # obstacle rows dropped for lack of slots
    floor: FloorReport | None = None  # what the reachable floor lifted (None: no agent has it on)
    pair_reach: np.ndarray | None = None  # (P,) reach D_ij of every sensed pair (None: no pair sensed)
    n_sensed: np.ndarray | None = None  # (N,) sensed neighbours of each agent (0: nobody in sight)


@dataclass
class ControlOutput:
    """One control step of the whole fleet: commands and the controller's internals."""

    command: np.ndarray  # (N, 2) velocity of each controlled point
    status: np.ndarray  # (N,) STATUS_*
    V: np.ndarray  # (N,) CLF value h_G
    hS: np.ndarray  # (N,) largest safe-set barrier value (-inf without a safe set)
    delta1: np.ndarray  # (N,)
    delta2: np.ndarray  # (N,) slack of the most active safe-set row
    n_rows: np.ndarray  # (N,) active rows
    n_pair_rows: np.ndarray  # (N,) constrained neighbours
    n_neighbors: np.ndarray  # (N,) sensed neighbours
    solve_time_s: np.ndarray  # (N,)
    pair_i: np.ndarray  # (P,)
    pair_j: np.ndarray  # (P,)
    pair_constrained: np.ndarray  # (P,) bool, entered the QP
    overflow: int  # constrained neighbours that did not fit the slots (farthest dropped)
    deadlocked: np.ndarray  # (N,) bool, the deadlock bias is on
    assembly_s: float
    solve_s: float
    qp: QPBatch | None = None  # the distributed controller's QPs (None for the baselines)
    solution: QPSolution | None = None
    waypoint: np.ndarray | None = None  # (N,) int, index of the current target (W_i: the goal); None: no waypoints
    target: np.ndarray | None = None  # (N, 2) the point each agent steered to: goal, waypoint, detour or yielding target
    detour: np.ndarray | None = None  # (N,) int, detour points still ahead (0: none, .detour); None: no auto routes
    replanned: np.ndarray | None = None  # (N,) bool, a detour was planned this step; None: no auto routes
    n_obstacle_rows: np.ndarray | None = None  # (N,) obstacle rows in each QP (None: no obstacles)
    obstacle_overflow: int = 0  # obstacle rows that did not fit the slots (farthest dropped)
    stalled: np.ndarray | None = None  # (N,) bool, the stall detector (None: the ``deadlocked`` flags)
    bias_side: np.ndarray | None = None  # (N,) +1: the deadlock bias pulls right of the goal direction, -1: left
    fallback_cause: np.ndarray | None = None  # (N,) int8 CAUSE_* of a fallback (CAUSE_NONE where solved)
    fallback_neighbor: np.ndarray | None = None  # (N,) int, the neighbour of the pair row it names (-1: none)
    fallback_violation: np.ndarray | None = None  # (N,) m/s, how far the fallback command violates that row
    # the reachable floor and the pair-first fallback (control/reachability.py); None: not on
    lifted_rows: np.ndarray | None = None  # (N,) pair rows the floor lifted
    row_lift: np.ndarray | None = None  # (N,) m/s, sum of those lifts along the rows' normals
    pair_first: np.ndarray | None = None  # (N,) bool: the fallback command is the pair-first QP's solution
    fallback_pair_excess: np.ndarray | None = None  # (N,) m/s, largest pair-row violation the fallback needed
    stop_step: np.ndarray | None = None  # (N,) bool: the command is the stop plan's step (control/stop_plan.py)
    obstacle_lifted_rows: np.ndarray | None = None  # (N,) obstacle rows the floor lifted (control/reachability.py)


CAUSE_NONE = 0  # solved
CAUSE_PAIR = 1  # the fallback command violates a pair row most (after its slack relaxed it fully)
CAUSE_SAFE = 2  # ... a safe-set, workspace or user barrier row most
CAUSE_INPUT = 3  # the hard rows (input box, rate rows, speed cap) themselves are inconsistent
CAUSE_SOLVER = 4  # no row is violated at the fallback command (to CAUSE_TOL): a solver failure, or infeasible only at its tolerance
CAUSE_OBSTACLE = 5  # ... an obstacle row most (control/obstacle_rows.py)
CAUSE_NAMES = {CAUSE_PAIR: "pair", CAUSE_SAFE: "safe_set", CAUSE_OBSTACLE: "obstacle", CAUSE_INPUT: "input",
               CAUSE_SOLVER: "none_violated"}
CAUSE_TOL = 1e-7  # m/s of normalised violation that counts


def fallback_causes(qp: QPBatch, v: np.ndarray, status: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Why each agent fell back: (N,) int8 CAUSE_*, (N,) int the neighbour of the row named (-1: not
    a pair row), (N,) m/s that row's normalised violation at the fallback command ``v``.

    The row is the one with the largest normalised violation (each slack row at the bound that
    relaxes it most; the fallback weights obstacle rows 1e4, so a conflict of pairs and walls shows as
    "pair"), its family the cause (pair, obstacle, or the other barrier rows); hard-row violations
    first (CAUSE_INPUT), none at all: CAUSE_SOLVER ("none_violated": a command exists that meets
    every row to ``CAUSE_TOL``, so the solver failed, or declared the QP infeasible only at its own
    tolerance; violation 0).  Solved agents: CAUSE_NONE, -1, 0."""
    out = np.zeros(qp.n_agents, dtype=np.int8)
    neighbor = np.full(qp.n_agents, -1, dtype=np.int64)
    violation = np.zeros(qp.n_agents)
    for i in np.flatnonzero(status != STATUS_SOLVED):
        m = qp.active[i]
        c = qp.c[i]
        relax = np.where(c > 0, qp.slack_lo[i], qp.slack_hi[i])
        soft = qp.has_slack[i] & (c != 0)
        with np.errstate(invalid="ignore"):
            bound = np.where(soft, qp.b[i] - c * relax, qp.b[i])
            viol = (qp.A[i] @ v[i] - bound) / np.maximum(np.linalg.norm(qp.A[i], axis=1), 1e-12)
        viol = np.where(m & np.isfinite(viol), viol, -np.inf)
        hard = np.where(~soft, viol, -np.inf)
        if np.any(hard > CAUSE_TOL):
            out[i], violation[i] = CAUSE_INPUT, float(hard.max())
        elif np.max(viol, initial=-np.inf) <= CAUSE_TOL:
            out[i] = CAUSE_SOLVER
        else:
            r = int(np.argmax(viol))
            kind = qp.kind[i, r]
            out[i] = CAUSE_PAIR if kind == ROW_PAIR else CAUSE_OBSTACLE if kind == ROW_OBSTACLE else CAUSE_SAFE
            neighbor[i] = int(qp.neighbor[i, r]) if kind == ROW_PAIR else -1
            violation[i] = float(viol[r])
    return out, neighbor, violation
