"""OSQP reference solver, the exact (compiled) solver and the fallback on QP (11) instances."""

from __future__ import annotations

import numpy as np
import pytest

from ftcbf_mj.control.solvers import CompiledSolver, active_set
from ftcbf_mj.control.solvers.fallback import fallback_velocity
from ftcbf_mj.control.solvers.osqp import OsqpSolver
from ftcbf_mj.control.solvers.problem import (
    ROW_INPUT,
    ROW_PAIR,
    STATUS_FALLBACK_INFEASIBLE,
    STATUS_FALLBACK_SOLVER,
    STATUS_SOLVED,
    QPBatch,
    best_slacks,
    check_rows,
    objective,
    row_violation,
)
from ftcbf_mj.testing.qp import fallback_problem, random_qp_batch

TOL = 1e-6


def generic_batch(rng, n, k=10):
    """Adversarial random instances: every row type, infinite bounds, c > 0, huge V,
    zero rows, clipped preferred slacks (linear slack costs), padding."""
    qp = QPBatch.empty(n, k)
    box = rng.uniform(0, 1, n) < 0.6
    qp.A[:] = rng.normal(size=(n, k, 2)) * rng.choice([0.1, 1.0, 10.0], size=(n, k, 1))
    qp.A[rng.uniform(0, 1, (n, k)) < 0.05] = 0.0  # zero rows
    qp.b[:] = rng.normal(size=(n, k)) * rng.choice([1.0, 10.0, 100.0], size=(n, k))
    qp.has_slack[:] = rng.uniform(0, 1, (n, k)) < 0.75
    qp.active[:] = rng.uniform(0, 1, (n, k)) < 0.8
    qp.c[:] = np.where(qp.has_slack, rng.normal(size=(n, k)) * rng.choice([0.1, 1.0, 400.0], size=(n, k)), 0.0)
    qp.c[rng.uniform(0, 1, (n, k)) < 0.05] = 0.0
    lo_kind = rng.integers(0, 3, (n, k))
    qp.slack_lo[:] = np.select([lo_kind == 0, lo_kind == 1], [-np.inf, 0.0], rng.normal(size=(n, k)))
    hi_kind = rng.integers(0, 3, (n, k))
    qp.slack_hi[:] = np.select([hi_kind == 0, hi_kind == 1], [np.inf, 50.0],
                               qp.slack_lo + np.where(np.isfinite(qp.slack_lo), 0, 0) + rng.uniform(0, 5, (n, k)))
    qp.slack_hi[:] = np.where(np.isfinite(qp.slack_hi), qp.slack_hi, np.inf)
    qp.slack_hi[:] = np.where((hi_kind == 2) & ~np.isfinite(qp.slack_lo), rng.normal(size=(n, k)), qp.slack_hi)
    qp.slack_w[:] = rng.uniform(0.1, 10.0, (n, k))
    qp.slack_f[:] = rng.normal(size=(n, k)) * rng.choice([0.0, 1.0, 20.0], size=(n, k))
    qp.kind[:] = np.where(qp.has_slack, ROW_PAIR, ROW_INPUT)
    # box rows on some agents, keeping the hard part consistent more often
    qp.A[box, :4] = np.array([[1.0, 0], [-1, 0], [0, 1], [0, -1]])
    qp.b[box, :4] = 10.0
    qp.has_slack[box, :4] = False
    qp.c[box, :4] = 0.0
    qp.active[box, :4] = True
    qp.kind[box, :4] = ROW_INPUT
    # other hard rows: make most of them hold at v = 0 so that not everything is infeasible
    hard = qp.active & ~qp.has_slack
    hard[box, :4] = False
    flip = hard & (rng.uniform(0, 1, (n, k)) < 0.8)
    qp.b[:] = np.where(flip, np.abs(qp.b), qp.b)
    qp.v_w[:] = rng.uniform(0.3, 3.0, (n, 2))
    qp.v_f[:] = rng.normal(size=(n, 2)) * rng.choice([0.0, 1.0, 30.0], size=(n, 1))
    qp.c[:] = np.where(qp.has_slack, qp.c, 0.0)
    return qp


def _assert_solution_ok(qp, sol):
    assert np.all(np.isfinite(sol.v)) and np.all(np.isfinite(sol.s))
    ok = sol.status == STATUS_SOLVED
    assert np.all(check_rows(qp.take(ok), sol.v[ok], sol.s[ok], TOL))


def _compare(qp, so, sb):
    _assert_solution_ok(qp, so)
    _assert_solution_ok(qp, sb)
    both = (so.status == STATUS_SOLVED) & (sb.status == STATUS_SOLVED)
    dv = np.abs(so.v - sb.v).max(axis=1)
    assert np.all(dv[both] <= 1e-6), (np.flatnonzero(both & (dv > 1e-6)), dv[both].max())
    jo = objective(qp, so.v, so.s)
    jb = objective(qp, sb.v, sb.s)
    assert np.all(np.abs(jo - jb)[both] <= 1e-6 * (1 + np.abs(jo[both])))
    # where OSQP gives a definite answer (solved or infeasible) the two agree;
    # OSQP sometimes runs out of iterations on badly scaled infeasible instances
    inf_o = so.status == STATUS_FALLBACK_INFEASIBLE
    inf_b = sb.status == STATUS_FALLBACK_INFEASIBLE
    definite = so.status != STATUS_FALLBACK_SOLVER
    diff = definite & (inf_o != inf_b)
    assert not diff.any(), (np.flatnonzero(diff), so.status[diff], sb.status[diff])
    return both, inf_b


@pytest.mark.parametrize("seed", range(4))
def test_generic_random_instances_agree(seed):
    rng = np.random.default_rng(100 + seed)
    qp = generic_batch(rng, 150)
    so = OsqpSolver(qp.n_agents, qp.n_slots).solve(qp)
    sb = CompiledSolver().solve(qp)
    both, inf = _compare(qp, so, sb)
    # the mix is really mixed, and the batched solver never fails on feasible ones
    assert 0.2 < both.mean() and inf.mean() > 0.05
    assert np.all(sb.status[~inf] == STATUS_SOLVED)
    # OSQP reaches max_iter on a few of these badly scaled instances (c ~ 400,
    # w ~ 0.1): its answer then goes to the fallback, which is the point.
    assert np.mean(so.status[~inf] == STATUS_SOLVED) > 0.85


@pytest.mark.parametrize("d_min", [0.4, 0.6])
def test_realistic_instances_agree(d_min):
    rng = np.random.default_rng(7)
    qp = random_qp_batch(rng, 300, 12, d_min=d_min)
    so = OsqpSolver(qp.n_agents, qp.n_slots).solve(qp)
    sb = CompiledSolver().solve(qp)
    both, inf = _compare(qp, so, sb)
    assert np.all(sb.status[~inf] == STATUS_SOLVED)
    assert np.mean(so.status[~inf] == STATUS_SOLVED) > 0.99
    assert both.mean() > 0.7


def test_osqp_warm_start_sequence_and_reshape():
    rng = np.random.default_rng(3)
    base = random_qp_batch(rng, 40, 12)
    so = OsqpSolver(40, 12)
    bs = CompiledSolver()
    for _ in range(4):
        q = base.take(np.arange(40))
        q.b = base.b + 0.01 * np.abs(base.b) * rng.normal(size=base.b.shape)
        _compare(q, so.solve(q), bs.solve(q))
    # a different slot count sets the workspaces up again
    q = random_qp_batch(rng, 25, 9)
    _compare(q, so.solve(q), bs.solve(q))
    assert so.n_slots == 9


# ------------------------------------------------------------------ hand-made cases


def _one(k=6):
    qp = QPBatch.empty(1, k)
    return qp


def _box(qp, i=0, u=10.0):
    qp.A[i, :4] = np.array([[1.0, 0], [-1, 0], [0, 1], [0, -1]])
    qp.b[i, :4] = u
    qp.active[i, :4] = True
    qp.kind[i, :4] = ROW_INPUT


def _soft(qp, k, a, b, c, lo=-np.inf, hi=np.inf, w=1.0, f=0.0, i=0):
    qp.A[i, k] = a
    qp.b[i, k] = b
    qp.c[i, k] = c
    qp.has_slack[i, k] = True
    qp.active[i, k] = True
    qp.kind[i, k] = ROW_PAIR
    qp.slack_lo[i, k], qp.slack_hi[i, k] = lo, hi
    qp.slack_w[i, k], qp.slack_f[i, k] = w, f


def _solve_both(qp):
    so = OsqpSolver(qp.n_agents, qp.n_slots).solve(qp)
    sb = CompiledSolver().solve(qp)
    _compare(qp, so, sb)
    return so, sb


def test_padding_only_and_unconstrained_minimum():
    qp = _one()
    qp.v_w[0] = [2.0, 4.0]
    qp.v_f[0] = [-2.0, 8.0]
    for sol in _solve_both(qp):
        assert sol.status[0] == STATUS_SOLVED
        np.testing.assert_allclose(sol.v[0], [1.0, -2.0], atol=1e-9)


def test_box_clips_linear_pull():
    qp = _one()
    _box(qp)
    qp.v_f[0] = [-100.0, 3.0]
    for sol in _solve_both(qp):
        np.testing.assert_allclose(sol.v[0], [10.0, -3.0], atol=1e-8)


def test_soft_row_closed_form():
    # min 1/2|v|^2 + w/2 s^2  s.t.  v_x - s <= -1: s = v_x + 1, v_x = -w/(1+w)
    for w in (0.5, 1.0, 4.0):
        qp = _one()
        _box(qp)
        _soft(qp, 4, [1.0, 0.0], -1.0, -1.0, w=w)
        for sol in _solve_both(qp):
            vx = -w / (1 + w)
            np.testing.assert_allclose(sol.v[0], [vx, 0.0], atol=1e-8)
            np.testing.assert_allclose(sol.s[0, 4], vx + 1, atol=1e-8)


def test_slack_upper_bound_becomes_a_wall():
    # same row, slack <= 0.2: s = 0.2 and v_x = -0.8 (the wall binds)
    qp = _one()
    _box(qp)
    _soft(qp, 4, [1.0, 0.0], -1.0, -1.0, lo=0.0, hi=0.2)
    for sol in _solve_both(qp):
        np.testing.assert_allclose(sol.v[0], [-0.8, 0.0], atol=1e-8)
        np.testing.assert_allclose(sol.s[0, 4], 0.2, atol=1e-8)


def test_clipped_preferred_slack_kink():
    # slack cost 1/2 s^2 - 3 s prefers s = 3 but s <= 1 (alpha > 0 kink):
    # row v_x + s <= 0 (c = +1): s = min(1, -v_x) ... with v cost 1/2|v|^2 - 0.5 v_x
    qp = _one()
    _box(qp)
    _soft(qp, 4, [1.0, 0.0], 0.0, 1.0, lo=-np.inf, hi=1.0, f=-3.0)
    qp.v_f[0] = [-0.5, 0.0]
    # s = 1 is worth keeping while v_x <= -1; the kink at v_x = -1 holds the optimum
    for sol in _solve_both(qp):
        np.testing.assert_allclose(sol.v[0], [-1.0, 0.0], atol=1e-8)
        np.testing.assert_allclose(sol.s[0, 4], 1.0, atol=1e-8)


def test_huge_clf_row():
    qp = _one()
    _box(qp)
    x, goal = np.array([9.0, 9.0]), np.array([-9.0, -9.0])
    V = np.sum((x - goal) ** 2) - 0.1
    a1 = 2 * np.pi / 10
    _soft(qp, 4, 2 * (x - goal), -a1 * V**1.5 - a1 * V**0.5, -V, w=1.0, f=10.0)
    so, sb = _solve_both(qp)
    assert sb.status[0] == STATUS_SOLVED and so.status[0] == STATUS_SOLVED
    # heads straight for the goal (symmetric instance)
    assert sb.v[0, 0] < -1.0
    np.testing.assert_allclose(sb.v[0, 0], sb.v[0, 1], atol=1e-9)


def test_tight_pair_row_infeasible_and_fallback():
    # h~ > 0 (c > 0) with slack >= 0: the row itself is hard, v_x <= -20 is outside the box
    qp = _one()
    _box(qp)
    _soft(qp, 4, [1.0, 0.0], -20.0, 0.1, lo=0.0, hi=50.0)
    so, sb = _solve_both(qp)
    for sol in (so, sb):
        assert sol.status[0] == STATUS_FALLBACK_INFEASIBLE
        np.testing.assert_allclose(sol.v[0], [-10.0, 0.0], atol=1e-5)


def test_zero_rows_and_infinite_rhs():
    qp = _one(7)
    _box(qp)
    qp.v_f[0] = [1.0, 1.0]
    qp.active[0, 4] = True  # zero row that holds
    qp.b[0, 4] = 1.0
    _soft(qp, 5, [1.0, 1.0], np.inf, 1.0)  # never binds
    for sol in _solve_both(qp):
        assert sol.status[0] == STATUS_SOLVED
        np.testing.assert_allclose(sol.v[0], [-1.0, -1.0], atol=1e-8)
    qp.b[0, 4] = -1.0  # zero row that cannot hold
    for sol in _solve_both(qp):
        assert sol.status[0] == STATUS_FALLBACK_INFEASIBLE
        assert np.all(np.isfinite(sol.v))


def test_nan_data_never_nan_never_raises():
    rng = np.random.default_rng(5)
    qp = random_qp_batch(rng, 6, 10)
    qp.A[1, 6, 0] = np.nan
    qp.b[2, 4] = np.nan
    qp.v_w[3, 0] = np.nan
    for sol in (OsqpSolver(6, 10).solve(qp), CompiledSolver().solve(qp)):
        assert np.all(np.isfinite(sol.v)) and np.all(np.isfinite(sol.s))
        assert np.all(sol.status[[1, 2, 3]] != STATUS_SOLVED)
        assert np.all(sol.solve_time_s >= 0)


# ------------------------------------------------------------------------ fallback


def _fallback_metric(qp, v):
    """Sum of squared normalised violations of the slack rows at their most relaxing slack."""
    P, soft = fallback_problem(qp)
    e = np.einsum("nkd,nd->nk", P.A, v) - P.b
    return np.sum(np.where(soft, np.maximum(e, 0.0) ** 2, 0.0), axis=1)


def _hard_ok(qp, v, tol=1e-7):
    hard = qp.active & ~(qp.has_slack & (qp.c != 0))
    lhs = np.einsum("nkd,nd->nk", qp.A, v)
    viol = np.where(hard & np.isfinite(qp.b), np.maximum(lhs - qp.b, 0.0), 0.0)
    return np.all(viol <= tol * (1 + np.abs(np.where(np.isfinite(qp.b), qp.b, 0))), axis=1)


@pytest.mark.parametrize("d_min", [0.3, 0.5])
def test_fallback_hard_rows_and_less_violation_than_braking(d_min):
    rng = np.random.default_rng(11)
    qp = random_qp_batch(rng, 400, 12, d_min=d_min)
    agents = np.arange(qp.n_agents)
    v = fallback_velocity(qp, agents)
    assert v.shape == (400, 2) and np.all(np.isfinite(v))
    # random_qp_batch input rows always contain v = 0, so the hard rows are consistent
    assert np.all(_hard_ok(qp, v))
    zero = np.zeros_like(v)
    m_fb, m_0 = _fallback_metric(qp, v), _fallback_metric(qp, zero)
    assert np.all(m_fb <= m_0 + 1e-9)
    # and strictly better whenever braking violates something noticeably
    hurt = m_0 > 1e-3
    assert hurt.any() and np.all(m_fb[hurt] < m_0[hurt])


def test_fallback_beats_braking_against_a_moving_neighbour():
    # neighbour 0.6 m to the right (h~ > 0) closing in at 5 m/s: braking violates
    # the pair row; the fallback moves away (to the left) within the box
    qp = _one()
    _box(qp)
    x, xj, vj = np.zeros(2), np.array([0.6, 0.0]), np.array([-5.0, 0.0])
    rel = x - xj
    ht = 0.7**2 - rel @ rel
    _soft(qp, 4, -2 * rel, -2 * rel @ vj, ht, lo=0.0, hi=50.0)
    assert row_violation(qp, np.zeros((1, 2)), best_slacks(qp, np.zeros((1, 2))))[0, 4] > 1.0
    v = fallback_velocity(qp, np.array([0]))
    # exact up to the tiny pull toward v = 0 (FALLBACK_REG relative)
    np.testing.assert_allclose(v[0], [-5.0, 0.0], atol=1e-4)
    assert row_violation(qp, v, best_slacks(qp, v))[0, 4] <= 1e-4


def test_fallback_inconsistent_hard_rows_is_finite_and_least_violating():
    qp = _one()
    qp.A[0, 0], qp.b[0, 0] = [1.0, 0.0], -1.0  # v_x <= -1
    qp.A[0, 1], qp.b[0, 1] = [-1.0, 0.0], -1.0  # v_x >= 1
    qp.active[0, :2] = True
    v = fallback_velocity(qp, np.array([0]))
    assert np.all(np.isfinite(v))
    # total violation 2 for any v_x in [-1, 1]: least possible
    viol = max(v[0, 0] + 1, 0) + max(1 - v[0, 0], 0)
    assert viol <= 2 + 1e-6
    for sol in _solve_both(qp):
        assert sol.status[0] == STATUS_FALLBACK_INFEASIBLE


def test_statuses_are_known_codes():
    rng = np.random.default_rng(2)
    qp = generic_batch(rng, 60)
    for sol in (OsqpSolver(60, qp.n_slots).solve(qp), CompiledSolver().solve(qp)):
        assert set(np.unique(sol.status)) <= {STATUS_SOLVED, STATUS_FALLBACK_INFEASIBLE, STATUS_FALLBACK_SOLVER}


# ------------------------------------------------- warm start, slot groups, fallback paths


def _drift(rng, qp, rel=0.02):
    q = qp.take(np.arange(qp.n_agents))
    q.A = qp.A * (1 + rel * rng.normal(size=qp.A.shape))
    q.b = qp.b + rel * np.abs(qp.b) * rng.normal(size=qp.b.shape)
    return q


@pytest.mark.parametrize("seed", range(3))
def test_warm_start_and_slot_groups_match_cold_solves(seed):
    """A sequence of drifting instances: the warm-started solver (last v as the start, walls it
    sits on as the working set) gives the cold answers."""
    rng = np.random.default_rng(40 + seed)
    # n >= 64 with a spread of pair-row counts (the numpy solver once grouped agents by slots used)
    base = random_qp_batch(rng, 200, 16)
    warm, cold_osqp = CompiledSolver(), OsqpSolver(200, 16)
    q = base
    for step in range(5):
        q = _drift(rng, q)
        sw = warm.solve(q)
        sc = CompiledSolver(warm_start=False).solve(q)
        so = cold_osqp.solve(q)
        _compare(q, so, sw)
        both = (sw.status == STATUS_SOLVED) & (sc.status == STATUS_SOLVED)
        assert np.array_equal(sw.status, sc.status)
        np.testing.assert_allclose(sw.v[both], sc.v[both], atol=1e-9)
        if step:
            # warm starts really happen: most agents finish in one or two iterations
            assert np.mean(warm.last_iterations[both] <= 2) > 0.5


def test_warm_start_from_an_infeasible_start_is_not_used():
    """Last step's v outside this step's walls: phase 1 runs instead (same answer)."""
    qp = _one()
    _box(qp, u=1.0)
    qp.v_f[0] = [-5.0, 0.0]
    bs = CompiledSolver()
    bs._v_prev = np.array([[5.0, 5.0]])  # outside the box
    sol = bs.solve(qp)
    assert sol.status[0] == STATUS_SOLVED
    np.testing.assert_allclose(sol.v[0], [1.0, 0.0], atol=1e-9)
    bs._v_prev = np.array([[np.nan, 0.0]])  # a previous fallback: no warm start
    np.testing.assert_allclose(bs.solve(qp).v[0], [1.0, 0.0], atol=1e-9)


def test_every_fallback_path_gives_finite_row_respecting_commands(monkeypatch):
    """Infeasible rows, non-finite data, unsupported weights, an exception inside the solver and
    a non-converged active set: each goes to the fallback, finite, with the hard rows kept."""
    rng = np.random.default_rng(9)
    qp = random_qp_batch(rng, 8, 10, n_pairs=2)
    qp.b[0, 6], qp.c[0, 6], qp.slack_lo[0, 6] = -1e3, 0.1, 0.0  # infeasible pair row (h~ > 0)
    qp.A[1, 6, 0] = np.inf  # non-finite coefficient
    qp.slack_w[2, 6] = 0.0  # unsupported slack weight
    qp.slack_lo[3, 6], qp.slack_hi[3, 6] = 1.0, 0.0  # empty slack interval
    sol = CompiledSolver().solve(qp)
    assert sol.status[0] == STATUS_FALLBACK_INFEASIBLE and sol.status[3] == STATUS_FALLBACK_INFEASIBLE
    assert sol.status[1] == STATUS_FALLBACK_SOLVER and sol.status[2] == STATUS_FALLBACK_SOLVER
    assert np.all(sol.status[4:] == STATUS_SOLVED)
    assert np.all(np.isfinite(sol.v)) and np.all(_hard_ok(qp.take([0, 2, 3]), sol.v[[0, 2, 3]]))
    # the iteration limit: not converged -> fallback, never an unchecked answer
    q2 = random_qp_batch(np.random.default_rng(10), 50, 12, d_min=0.5)
    s_lim = CompiledSolver(max_iter=1, warm_start=False).solve(q2)
    s_ref = CompiledSolver().solve(q2)
    lim_ok = s_lim.status == STATUS_SOLVED
    np.testing.assert_allclose(s_lim.v[lim_ok], s_ref.v[lim_ok], atol=1e-9)
    assert np.any(s_lim.status == STATUS_FALLBACK_SOLVER)
    assert np.all(np.isfinite(s_lim.v))

    # an exception inside the compiled kernel: OSQP answers that call (counted) ...
    def boom(*args, **kwargs):
        raise RuntimeError("boom")

    monkeypatch.setattr(active_set, "solve_kernel", boom)
    cs = CompiledSolver()
    s_osqp = cs.solve(q2)
    ref = OsqpSolver(q2.n_agents, q2.n_slots).solve(q2)
    assert cs.kernel_failures == 1 and np.array_equal(s_osqp.status, ref.status)
    np.testing.assert_allclose(s_osqp.v, ref.v, atol=1e-12)
    # ... and if OSQP raises too, every agent gets the fallback
    monkeypatch.setattr(OsqpSolver, "solve", boom)
    s_boom = CompiledSolver().solve(q2)
    assert np.all(s_boom.status == STATUS_FALLBACK_SOLVER) and np.all(np.isfinite(s_boom.v))
    np.testing.assert_allclose(s_boom.v, fallback_velocity(q2, np.arange(q2.n_agents)))


@pytest.mark.parametrize("seed", range(3))
def test_many_random_instances_agree_incl_infeasible(seed):
    """Many instances (realistic, tight pairs: many infeasible) through both solvers."""
    rng = np.random.default_rng(300 + seed)
    qp = random_qp_batch(rng, 400, 14, d_min=0.3)
    so = OsqpSolver(qp.n_agents, qp.n_slots).solve(qp)
    sb = CompiledSolver().solve(qp)
    both, inf = _compare(qp, so, sb)
    assert inf.mean() > 0.05 and both.mean() > 0.3


def test_stalled_line_search_counts_as_stationary():
    """A Newton step just above the tolerance whose exact line search cannot move is treated as
    stationary (multiplier test next), not repeated until max_iter (tests/test_compiled_solver.py
    has the instance where the scalar port hit this)."""
    qp = random_qp_batch(np.random.default_rng(7), 500, 14, d_min=0.3)
    bs = CompiledSolver(warm_start=False)
    sb = bs.solve(qp)
    so = OsqpSolver(qp.n_agents, qp.n_slots).solve(qp)
    _compare(qp, so, sb)
    inf = sb.status == STATUS_FALLBACK_INFEASIBLE
    assert np.all(sb.status[~inf] == STATUS_SOLVED) and bs.last_iterations.max() < 20


def test_fallback_leaves_out_rows_with_non_finite_data():
    """One NaN row must not spoil the command: the moving-neighbour fallback stays the same."""
    qp = _one()
    _box(qp)
    x, xj, vj = np.zeros(2), np.array([0.6, 0.0]), np.array([-5.0, 0.0])
    rel = x - xj
    _soft(qp, 4, -2 * rel, -2 * rel @ vj, 0.7**2 - rel @ rel, lo=0.0, hi=50.0)
    clean = fallback_velocity(qp, np.array([0]))
    qp.active[0, 5], qp.A[0, 5], qp.b[0, 5] = True, [np.nan, 1.0], 1.0
    np.testing.assert_allclose(fallback_velocity(qp, np.array([0])), clean, atol=1e-12)
    np.testing.assert_allclose(clean[0], [-5.0, 0.0], atol=1e-4)
