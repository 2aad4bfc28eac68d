"""QP instances met in real runs that a solver once got wrong; each must be solved exactly."""

from __future__ import annotations

import numpy as np
import pytest

from ftcbf_mj.control.solvers import CompiledSolver, OsqpSolver
from ftcbf_mj.control.solvers.problem import (
    ROW_CLF,
    ROW_INPUT,
    ROW_SAFE_SET,
    STATUS_SOLVED,
    QPBatch,
    check_rows,
    objective,
)


def agent_on_goal_boundary(c_clf: float) -> QPBatch:
    """Paper scene (seed 1, ideal engine): an agent resting on its goal boundary, so the CLF row's
    slack coefficient c = -V nearly vanishes (2.2e-9 in the run), inside its ellipse with the
    discrete-time safe-set tightening b = -dt lambda_max s_max^2. The batched solver once reported
    a solver failure here (curvature w / c^2 = 2e17) and fell back on 28 % of the run's steps."""
    qp = QPBatch.empty(1, 8)
    qp.A[0, :6] = [[1.0, 0.0], [-1.0, 0.0], [0.0, 1.0], [0.0, -1.0],
                   [-0.15515173444739183, -0.1262059051521245], [0.10520602636547087, 0.08557833083021352]]
    qp.b[0, :6] = [10.0, 10.0, 10.0, 10.0, -0.0, -0.05555555555555557]
    qp.c[0, 4], qp.c[0, 5] = c_clf, -0.32856885244691014
    qp.has_slack[0, 4:6] = True
    qp.active[0, :6] = True
    qp.kind[0, :6] = [ROW_INPUT] * 4 + [ROW_CLF, ROW_SAFE_SET]
    qp.slack_lo[0, 4], qp.slack_hi[0, 4] = -np.inf, np.inf
    qp.slack_lo[0, 5], qp.slack_hi[0, 5] = 0.0, 50.0
    qp.slack_f[0, 4] = 10.0
    qp.v_w[0] = 0.4
    return qp


def _solve(name: str, qp: QPBatch):
    return CompiledSolver().solve(qp) if name == "batched" else OsqpSolver(1, qp.n_slots).solve(qp)


@pytest.mark.parametrize("c_clf", [0.0, 2.2006747431302376e-09, 1e-14, -1e-12, 1e-7, 1e-5, 1e-3])
def test_vanishing_slack_coefficient_is_solved_by_both(c_clf):
    qp = agent_on_goal_boundary(c_clf)
    sols = {name: _solve(name, qp) for name in ("batched", "osqp")}
    for name, sol in sols.items():
        assert sol.status[0] == STATUS_SOLVED, f"{name} gave status {sol.status[0]} on a feasible QP"
        assert check_rows(qp, sol.v, sol.s, 1e-6)[0]
    np.testing.assert_allclose(sols["batched"].v, sols["osqp"].v, atol=1e-5)
    ob, oo = (objective(qp, s.v, s.s)[0] for s in sols.values())
    assert ob <= oo + 1e-6, "the exact solver must not be worse than OSQP"
