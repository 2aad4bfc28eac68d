"""QP (11) solvers for a whole fleet, by name: ``make_solver(name, n_agents, n_slots)``.

Every solver takes a :class:`~.problem.QPBatch` (every agent's QP, padded) and returns a
:class:`~.problem.QPSolution` with one status per agent (``problem.STATUS_*``), never raising
and never returning NaN: agents whose QP is infeasible or whose answer fails the independent
row check (``problem.check_rows``) get the least-violation fallback command
(:mod:`.fallback`).

* ``"batched"``: the exact active-set solver, compiled with numba (:mod:`.active_set`; its
  2-D minimiser is :mod:`.kernel`).  The default.
* ``"osqp"``: one OSQP workspace per agent (:mod:`.osqp`), the independent reference the exact
  solver is tested against; it also answers any call in which the compiled kernel raises.

The names are :data:`ftcbf_mj.options.SOLVERS`.
"""

from __future__ import annotations

from typing import Callable, Protocol

import numpy as np

from ...errors import SolverError
from ...options import SOLVERS
from .active_set import CompiledSolver, warm_up
from .fallback import fallback_velocity
from .osqp import OsqpSolver
from .problem import QPBatch, QPSolution


class Solver(Protocol):
    """What the controller needs of a solver."""

    last_iterations: np.ndarray

    def solve(self, qp: QPBatch) -> QPSolution: ...


_FACTORIES: dict[str, Callable[[int, int], Solver]] = {
    "osqp": lambda n_agents, n_slots: OsqpSolver(n_agents, n_slots),
    "batched": lambda n_agents, n_slots: CompiledSolver(),
}
assert tuple(_FACTORIES) == SOLVERS, "options.SOLVERS and the solver registry must name the same solvers"


def make_solver(name: str, n_agents: int, n_slots: int) -> Solver:
    """The QP solver called ``name`` (one of :data:`~ftcbf_mj.options.SOLVERS`) for ``n_agents``
    agents with ``n_slots`` row slots each (a hint: every solver adapts to other shapes)."""
    try:
        factory = _FACTORIES[name]
    except (KeyError, TypeError):
        raise SolverError(f"unknown solver {name!r}: use one of {', '.join(SOLVERS)}") from None
    return factory(n_agents, n_slots)


__all__ = ["CompiledSolver", "OsqpSolver", "Solver", "fallback_velocity", "make_solver", "warm_up"]
