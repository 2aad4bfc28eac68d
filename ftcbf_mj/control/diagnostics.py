"""What one control step reports: the assembly's by-products and the step's output.

:class:`AssemblyDiagnostics` is what :meth:`FleetController.assemble` learns while building the
rows (barrier values, which pairs entered); :class:`ControlOutput` is the step's result that the
simulation loop records (the baselines return the same type).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .solvers.problem import QPBatch, QPSolution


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
    n_obstacle_rows: np.ndarray | None = None  # (N,) obstacle rows in each QP (None: no obstacles)
    obstacle_overflow: int = 0  # obstacle rows that did not fit the slots (farthest dropped)
    stalled: np.ndarray | None = None  # (N,) bool, the stall detector (None: the ``deadlocked`` flags)
