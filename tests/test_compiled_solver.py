"""The compiled exact solver against OSQP, its independent reference: same answers, same statuses
where OSQP gives a definite one, and the same fallback commands."""

from __future__ import annotations

import numpy as np
import osqp
import pytest

from ftcbf_mj.control.solvers import CompiledSolver, OsqpSolver, active_set, make_solver, warm_up
from ftcbf_mj.control.solvers.fallback import fallback_velocity
from ftcbf_mj.control.solvers.problem import (
    STATUS_FALLBACK_INFEASIBLE,
    STATUS_FALLBACK_SOLVER,
    STATUS_SOLVED,
    QPBatch,
    best_slacks,
    objective,
)
from ftcbf_mj.errors import SolverError
from ftcbf_mj.testing.qp import fallback_problem, random_qp_batch

from test_solvers import _box, _compare, _drift, _hard_ok, _one, _soft, generic_batch

EXACT = 1e-9  # the same algorithm from another start (warm / cold): rounding apart
INFEASIBLE_INACCURATE = int(osqp.SolverStatus.OSQP_PRIMAL_INFEASIBLE_INACCURATE)


def _same_fallbacks(qp, so, sc):
    """Agents that both solvers send to the fallback get the same command (one fallback), and
    every answer is finite."""
    assert np.all(np.isfinite(sc.v)) and np.all(np.isfinite(sc.s))
    fb = (so.status != STATUS_SOLVED) & (sc.status != STATUS_SOLVED)
    np.testing.assert_allclose(sc.v[fb], so.v[fb], atol=1e-12, rtol=0)


def _three(qp):
    """OSQP and the compiled solver on ``qp``: 1e-6 in v and objective where both solve, the same
    infeasibility verdict where OSQP is definite, the same fallback commands."""
    so = OsqpSolver(qp.n_agents, qp.n_slots).solve(qp)
    sc = CompiledSolver().solve(qp)
    both, inf = _compare(qp, so, sc)
    _same_fallbacks(qp, so, sc)
    return so, sc, both, inf


def test_warm_up_once_and_make_solver_picks_compiled():
    warm_up()
    assert warm_up() == 0.0  # paid once per process
    assert isinstance(make_solver("batched", 5, 8), CompiledSolver)
    assert isinstance(make_solver("osqp", 5, 8), OsqpSolver)
    with pytest.raises(SolverError, match="unknown solver 'numpy': use one of osqp, batched"):
        make_solver("numpy", 5, 8)


@pytest.mark.parametrize("seed", range(4))
def test_generic_random_instances_agree(seed):
    # (150 agents as in test_solvers: on some larger draws OSQP calls an extreme instance
    # infeasible whose exact solution, |v| ~ 3e4 in a thin wedge of hard rows, passes check_rows)
    qp = generic_batch(np.random.default_rng(100 + seed), 150)
    _, sc, both, inf = _three(qp)
    assert both.mean() > 0.2 and inf.mean() > 0.05
    assert np.all(sc.status[~inf] == STATUS_SOLVED)


@pytest.mark.parametrize("d_min", [0.3, 0.4, 0.6])
def test_realistic_instances_agree(d_min):
    qp = random_qp_batch(np.random.default_rng(7), 400, 14, d_min=d_min)
    _, sc, both, inf = _three(qp)
    assert np.all(sc.status[~inf] == STATUS_SOLVED)
    assert inf.any() and both.mean() > 0.5


@pytest.mark.parametrize("seed", range(3))
def test_warm_started_sequences_agree(seed):
    """Drifting sequences: warm starts (last v, walls it sits on) against cold solves and OSQP
    (warm-started too), varying slot counts."""
    rng = np.random.default_rng(40 + seed)
    q = random_qp_batch(rng, 200, 16, d_min=0.4)
    sc, so = CompiledSolver(), OsqpSolver(200, 16)
    for step in range(5):
        q = _drift(rng, q)
        a, b = CompiledSolver(warm_start=False).solve(q), sc.solve(q)
        assert np.array_equal(a.status, b.status)
        np.testing.assert_allclose(b.v, a.v, atol=EXACT, rtol=0)
        o = so.solve(q)
        _compare(q, o, b)
        _same_fallbacks(q, o, b)
        if step:
            ok = b.status == STATUS_SOLVED
            assert np.mean(sc.last_iterations[ok] <= 2) > 0.5  # warm starts really happen
    # a different shape drops the warm start
    q2 = random_qp_batch(rng, 30, 9)
    b2 = sc.solve(q2)
    _compare(q2, so.solve(q2), b2)
    np.testing.assert_allclose(b2.v, CompiledSolver(warm_start=False).solve(q2).v, atol=EXACT, rtol=0)


def test_many_instances_including_infeasible():
    """3000 agents of mixed kinds, three drifting steps each, against OSQP (warm-started)."""
    n_inf = 0
    for seed in range(6):
        rng = np.random.default_rng(1000 + seed)
        if seed % 2:
            qp = generic_batch(rng, 500, k=int(rng.integers(4, 16)))
        else:
            qp = random_qp_batch(rng, 500, int(rng.integers(6, 24)), d_min=float(rng.uniform(0.2, 0.8)))
        so, sc = OsqpSolver(qp.n_agents, qp.n_slots), CompiledSolver()
        for _ in range(3):
            a, b = so.solve(qp), sc.solve(qp)
            _same_fallbacks(qp, a, b)
            # OSQP's "primal infeasible (inaccurate)" is no verdict: on a few extreme generic
            # instances it is given where the exact solver's answer passes every row check
            a.status = np.where(so.last_osqp_status == INFEASIBLE_INACCURATE, STATUS_FALLBACK_SOLVER, a.status)
            _compare(qp, a, b)
            n_inf += int(np.sum(b.status == STATUS_FALLBACK_INFEASIBLE))
            qp = _drift(rng, qp)
    assert n_inf > 300


def test_hand_made_cases_agree():
    cases = []
    qp = _one()
    qp.v_w[0], qp.v_f[0] = [2.0, 4.0], [-2.0, 8.0]
    cases.append(qp)  # padding only
    for kw in (dict(w=4.0), dict(lo=0.0, hi=0.2), dict(hi=1.0, f=-3.0)):
        qp = _one()
        _box(qp)
        _soft(qp, 4, [1.0, 0.0], -1.0 if "f" not in kw else 0.0, -1.0 if "f" not in kw else 1.0, **kw)
        qp.v_f[0] = [-0.5, 0.0]
        cases.append(qp)
    qp = _one()
    _box(qp)
    _soft(qp, 4, [1.0, 0.0], -20.0, 0.1, lo=0.0, hi=50.0)  # infeasible pair row
    cases.append(qp)
    qp = _one()
    qp.A[0, 0], qp.b[0, 0] = [1.0, 0.0], -1.0
    qp.A[0, 1], qp.b[0, 1] = [-1.0, 0.0], -1.0  # inconsistent hard rows
    qp.active[0, :2] = True
    cases.append(qp)
    for qp in cases:
        _three(qp)


def test_every_fallback_path_agrees():
    """Infeasible rows, an empty slack interval, b = -inf, non-finite data, unsupported weights
    and the iteration limit: same statuses and the same (finite) fallback commands."""
    rng = np.random.default_rng(9)
    qp = random_qp_batch(rng, 12, 10, n_pairs=2)
    qp.b[0, 6], qp.c[0, 6], qp.slack_lo[0, 6] = -1e3, 0.1, 0.0  # infeasible pair row (h~ > 0)
    qp.A[1, 6, 0] = np.inf  # non-finite coefficient
    qp.slack_w[2, 6] = 0.0  # unsupported slack weight
    qp.slack_lo[3, 6], qp.slack_hi[3, 6] = 1.0, 0.0  # empty slack interval
    qp.b[4, 7] = np.nan  # NaN right-hand side: dropped, then the row check fails
    qp.v_w[5, 0] = np.nan  # NaN cost
    qp.b[6, 5] = -np.inf  # a row that can never hold
    qp.slack_w[7, 4] = np.inf  # infinite slack weight
    qp.A[8, 4, 1] = np.nan
    with np.errstate(invalid="ignore"):  # inf / NaN costs of the broken agents
        _, sc, _, _ = _three(qp)
    assert list(sc.status[:9]) == [STATUS_FALLBACK_INFEASIBLE, STATUS_FALLBACK_SOLVER, STATUS_FALLBACK_SOLVER,
                                   STATUS_FALLBACK_INFEASIBLE, STATUS_FALLBACK_SOLVER, STATUS_FALLBACK_SOLVER,
                                   STATUS_FALLBACK_INFEASIBLE, STATUS_FALLBACK_SOLVER, STATUS_FALLBACK_SOLVER]
    assert np.all(sc.status[9:] == STATUS_SOLVED)
    fb = np.arange(9)
    assert np.all(_hard_ok(qp.take(fb), sc.v[fb]))
    # the iteration limit: not converged -> fallback (never an unchecked answer)
    q2 = random_qp_batch(np.random.default_rng(10), 80, 12, d_min=0.5)
    full = CompiledSolver(warm_start=False).solve(q2)
    for it in (1, 2, 3):
        b = CompiledSolver(max_iter=it, warm_start=False).solve(q2)
        ok = b.status == STATUS_SOLVED
        assert np.all(full.status[ok] == STATUS_SOLVED)
        np.testing.assert_allclose(b.v[ok], full.v[ok], atol=EXACT, rtol=0)
        fb = np.flatnonzero(~ok)
        np.testing.assert_allclose(b.v[fb], fallback_velocity(q2, fb), atol=1e-12, rtol=0)
    assert np.any(b.status == STATUS_FALLBACK_SOLVER)


@pytest.mark.parametrize("d_min", [0.2, 0.5])
def test_fallback_kernel_agrees_on_every_agent(d_min):
    """The fallback command itself (least violation, hard rows kept), for every agent of
    realistic and adversarial batches, inconsistent hard rows included: where the hard rows are
    consistent, its cost is OSQP's optimum of the same problem written as a QP."""
    rng = np.random.default_rng(11)
    for qp in (random_qp_batch(rng, 300, 12, d_min=d_min), generic_batch(rng, 300)):
        agents = np.arange(qp.n_agents)
        vc = fallback_velocity(qp, agents)
        assert np.all(np.isfinite(vc))
        P, _ = fallback_problem(qp)
        so = OsqpSolver(P.n_agents, P.n_slots).solve(P)
        ok = so.status == STATUS_SOLVED  # OSQP found the optimum: the hard rows are consistent
        assert ok.mean() > 0.5
        assert np.all(_hard_ok(qp.take(ok), vc[ok]))
        jc, jo = objective(P, vc, best_slacks(P, vc)), objective(P, so.v, so.s)
        assert np.all(np.abs(jc - jo)[ok] <= 1e-6 * (1 + np.abs(jo[ok]))), np.abs(jc - jo)[ok].max()
    sub = np.array([3, 1, 4])
    np.testing.assert_allclose(fallback_velocity(qp, sub), fallback_velocity(qp, agents)[sub], atol=0, rtol=0)
    assert fallback_velocity(qp, np.array([], dtype=int)).shape == (0, 2)


def test_kernel_exception_hands_the_call_to_osqp(monkeypatch):
    def boom(*args):
        raise RuntimeError("boom")

    qp = random_qp_batch(np.random.default_rng(2), 20, 10)
    ref = OsqpSolver(qp.n_agents, qp.n_slots).solve(qp)
    monkeypatch.setattr(active_set, "solve_kernel", boom)
    cs = CompiledSolver()
    sol = cs.solve(qp)
    assert cs.kernel_failures == 1
    assert np.array_equal(sol.status, ref.status)
    np.testing.assert_allclose(sol.v, ref.v, atol=1e-12, rtol=0)
    _compare(qp, OsqpSolver(qp.n_agents, qp.n_slots).solve(qp), sol)
    cs.solve(qp)
    assert cs.kernel_failures == 2  # every such call is counted


def test_non_contiguous_and_odd_dtypes():
    """Views, int weights and a zero-agent batch go through without a new compilation failing."""
    rng = np.random.default_rng(4)
    qp = random_qp_batch(rng, 40, 12)
    view = QPBatch(**{k: getattr(qp, k)[::2] for k in qp.__dataclass_fields__})
    view.v_w = np.ones((20, 2), dtype=np.int64)
    _three(view)
    empty = QPBatch.empty(0, 5)
    sol = CompiledSolver().solve(empty)
    assert sol.v.shape == (0, 2) and sol.status.shape == (0,)
    assert set(np.unique(CompiledSolver().solve(qp).status)) <= {STATUS_SOLVED, STATUS_FALLBACK_INFEASIBLE,
                                                                 STATUS_FALLBACK_SOLVER}


def test_line_search_stall_regression():
    """Agent 203 of this batch: a wall row with beta ~ 1e6 left the Newton step just above the
    stationarity tolerance (3.4e-12 against 3.1e-12) with an exact line search ending at t = 0;
    the compiled port repeated that step until max_iter (fallback) before the 'stalled' rule.
    Now: solved, in a few iterations, as OSQP."""
    qp = random_qp_batch(np.random.default_rng(7), 500, 14, d_min=0.3).take([203])
    cs = CompiledSolver()
    so, sc, both, _ = _three(qp)
    assert sc.status[0] == STATUS_SOLVED and both[0]
    assert cs.solve(qp).status[0] == STATUS_SOLVED and cs.last_iterations[0] <= 10
