"""control/solvers/: the registry, OSQP (the independent reference), the compiled active set
checked against it on QP (11) instances (random, adversarial, hand-made, warm-started), the
least-violation fallback, the instances a solver once got wrong, and the fallback in a run.

The compiled solver against OSQP: same answers, same statuses where OSQP gives a definite one,
and the same fallback commands.
"""

from __future__ import annotations

import json

import numpy as np
import osqp
import pytest

from ftcbf_mj.api import run
from ftcbf_mj.control.solvers import CompiledSolver, OsqpSolver, active_set, make_solver, warm_up
from ftcbf_mj.control.solvers.fallback import fallback_velocity
from ftcbf_mj.control.solvers.problem import (
    ROW_CLF,
    ROW_INPUT,
    ROW_PAIR,
    ROW_SAFE_SET,
    STATUS_FALLBACK_INFEASIBLE,
    STATUS_FALLBACK_SOLVER,
    STATUS_SOLVED,
    QPBatch,
    best_slacks,
    check_rows,
    objective,
    row_violation,
)
from ftcbf_mj.errors import SolverError
from ftcbf_mj.experiments import stress
from ftcbf_mj.testing.qp import fallback_problem, random_qp_batch
from independent_qp import best_slacks as independent_slacks, feasible, from_batch, kkt
from scene_texts import ram_scene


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


def _assert_solution_ok(qp, sol, kkt_tol=1e-6):
    """Finite; every solved agent's (v, s) within the rows (check_rows, the solver's own test) and,
    independently of it, a KKT point of that agent's QP as QPBatch's docstring defines it (primal
    feasibility, stationarity with multipliers >= 0 from NNLS, complementarity: tests/independent_qp);
    every agent reported infeasible really infeasible (an LP says so)."""
    assert np.all(np.isfinite(sol.v)) and np.all(np.isfinite(sol.s))
    ok = sol.status == STATUS_SOLVED
    assert np.all(check_rows(qp.take(ok), sol.v[ok], sol.s[ok], TOL))
    for i in np.flatnonzero(ok):
        q = from_batch(qp, i)
        r = kkt(q, sol.v[i], act_tol=max(1e-7, kkt_tol / 10))
        assert r.primal <= kkt_tol and r.stationarity <= kkt_tol, (i, r)
        soft = np.flatnonzero(qp.active[i] & qp.has_slack[i])
        unique = qp.slack_w[i, soft] > 0  # a slack with no quadratic cost need not be unique
        np.testing.assert_allclose(sol.s[i, soft][unique], independent_slacks(q, sol.v[i])[unique], rtol=1e-5,
                                   atol=kkt_tol * 10)
    for i in np.flatnonzero(sol.status == STATUS_FALLBACK_INFEASIBLE):
        assert not feasible(from_batch(qp, i)), f"agent {i} reported infeasible, but an LP finds a point"


def _compare(qp, so, sb):
    _assert_solution_ok(qp, so, kkt_tol=1e-4)  # OSQP: 1e-7 with polishing, on badly scaled rows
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
    stationary (multiplier test next), not repeated until max_iter (test_line_search_stall_regression
    below has the instance where the scalar port hit this)."""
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


# --------------------------------------------------------------------------------------
# the compiled solver against OSQP, fallback commands included
# --------------------------------------------------------------------------------------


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
def test_generic_random_instances_agree_with_the_same_fallbacks(seed):
    # (150 agents as in test_solvers: on some larger draws OSQP calls an extreme instance
    # infeasible whose exact solution, |v| ~ 3e4 in a thin wedge of hard rows, passes check_rows)
    qp = generic_batch(np.random.default_rng(100 + seed), 150)
    _, sc, both, inf = _three(qp)
    assert both.mean() > 0.2 and inf.mean() > 0.05
    assert np.all(sc.status[~inf] == STATUS_SOLVED)


@pytest.mark.parametrize("d_min", [0.3, 0.4, 0.6])
def test_realistic_instances_agree_with_the_same_fallbacks(d_min):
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


# --------------------------------------------------------------------------------------
# QP instances met in real runs that a solver once got wrong; each must be solved exactly
# --------------------------------------------------------------------------------------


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


# --------------------------------------------------------------------------------------
# graceful degradation in a run: one agent's QP fails, only that agent falls back
# --------------------------------------------------------------------------------------


@pytest.mark.parametrize("engine", ["ideal", "mujoco"])
def test_infeasible_agent_alone_falls_back_and_is_counted(engine, tmp_path):
    res = run(ram_scene(), engine=engine, out_dir=tmp_path / "o", recording=False)
    st = res.trajectory["qp_status"]
    s = res.summary
    per_agent = np.count_nonzero(st != STATUS_SOLVED, axis=0)
    assert per_agent[0] > 0 and per_agent[1:].sum() == 0, per_agent
    assert np.all(st[st != STATUS_SOLVED] == STATUS_FALLBACK_INFEASIBLE)
    assert s["qp_failures"] == s["qp_fallbacks_infeasible"] == per_agent[0]
    fb = [e for e in res.events if e.kind == "fallback"]
    assert len(fb) == s["qp_failures"] == s["events"]["fallback"]
    assert all(e.agent == 0 and "fallback_infeasible" in e.message for e in fb)
    logged = [json.loads(x) for x in (tmp_path / "o" / "events.jsonl").read_text().splitlines()]
    assert sum(e["kind"] == "fallback" for e in logged) == len(fb)
    # the others go on: they arrive; nothing is NaN
    assert s["arrival_time_s"][2] is not None and s["arrival_time_s"][3] is not None
    for k, v in res.trajectory.items():
        if np.asarray(v).dtype.kind == "f":
            assert not np.any(np.isnan(v)), k
    assert np.all(np.abs(res.trajectory["command"][:, 0]) <= 1.0 + 1e-6), "the fallback stays input-feasible"
    assert not stress.check_result(res).problems


def test_solver_answer_is_judged_by_the_row_check(monkeypatch):
    """OSQP says 'solved' but returns a wrong point (or NaN) for one agent: that agent
    alone gets the fallback (cause: solver), the others keep their solutions."""
    import osqp

    from ftcbf_mj.control.solvers import osqp as osqp_solver

    orig = osqp_solver.OsqpSolver._solve_one
    solved = int(osqp.SolverStatus.OSQP_SOLVED)

    def lying(self, qp, i):
        x, st, it = orig(self, qp, i)
        if i == 2 and x is not None:
            x = np.array(x, dtype=float)
            x[:2] = (1e3, -1e3) if self._calls % 2 else (np.nan, np.nan)
            self._calls += 1
            return x, solved, it
        return x, st, it

    monkeypatch.setattr(osqp_solver.OsqpSolver, "_calls", 0, raising=False)
    monkeypatch.setattr(osqp_solver.OsqpSolver, "_solve_one", lying)
    res = run(ram_scene(1.0), engine="ideal", recording=False, solver="osqp")
    st = res.trajectory["qp_status"]
    assert np.all(st[:, 2] == STATUS_FALLBACK_SOLVER)
    assert np.all(st[:, 3] == STATUS_SOLVED)
    assert res.summary["qp_fallbacks_solver"] == st.shape[0]
    assert np.all(np.isfinite(res.trajectory["command"]))
    assert np.all(np.abs(res.trajectory["command"][:, 2]) <= 10.0 + 1e-6)
    msgs = [e.message for e in res.events if e.kind == "fallback" and e.agent == 2]
    assert len(msgs) == st.shape[0] and all("fallback_solver" in m for m in msgs)
