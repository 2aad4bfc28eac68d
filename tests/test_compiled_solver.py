"""The compiled (numba) solver against its numpy twin and OSQP: same statuses, same answers.

Skipped cleanly when numba is not installed (it is optional: ``pip install ftcbf-mj[fast]``).
"""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("numba")

from ftcbf_mj.control.batched import BatchedSolver  # noqa: E402
from ftcbf_mj.control.compiled import CompiledSolver, fallback_velocity_compiled, warm_up  # noqa: E402
from ftcbf_mj.control.controller import make_solver  # noqa: E402
from ftcbf_mj.control.fallback import fallback_velocity  # noqa: E402
from ftcbf_mj.control.osqp_solver import OsqpSolver  # noqa: E402
from ftcbf_mj.control.problem import (  # noqa: E402
    STATUS_FALLBACK_INFEASIBLE,
    STATUS_FALLBACK_SOLVER,
    STATUS_SOLVED,
    QPBatch,
    objective,
    random_qp_batch,
)

from test_solvers import _box, _compare, _drift, _hard_ok, _one, _soft, generic_batch  # noqa: E402

EXACT = 1e-9  # compiled vs numpy: the same algorithm, rounding apart


def _same(qp, sn, sc, tol=EXACT):
    """numpy (sn) and compiled (sc) answers: identical statuses, v and objective to tol everywhere
    (fallback agents included), finite slacks."""
    assert np.array_equal(sn.status, sc.status), np.flatnonzero(sn.status != sc.status)
    assert np.all(np.isfinite(sc.v)) and np.all(np.isfinite(sc.s))
    dv = np.abs(sn.v - sc.v).max(axis=1)
    assert dv.max(initial=0.0) <= tol, (np.flatnonzero(dv > tol), dv.max())
    with np.errstate(invalid="ignore"):  # NaN / inf costs (broken data) must match as such
        jn, jc = objective(qp, sn.v, sn.s), objective(qp, sc.v, sc.s)
        agree = (jn == jc) | (np.isnan(jn) & np.isnan(jc)) | (np.abs(jn - jc) <= tol * (1 + np.abs(jn)))
    assert np.all(agree)


def _three(qp):
    so = OsqpSolver(qp.n_agents, qp.n_slots).solve(qp)
    sn = BatchedSolver().solve(qp)
    sc = CompiledSolver().solve(qp)
    _same(qp, sn, sc)
    both, inf = _compare(qp, so, sc)  # compiled vs OSQP: 1e-6 in v and objective, infeasibility
    return so, sn, sc, both, inf


def test_warm_up_once_and_make_solver_picks_compiled(monkeypatch):
    warm_up()
    assert warm_up() == 0.0  # paid once per process
    assert isinstance(make_solver("batched", 5, 8), CompiledSolver)
    monkeypatch.setenv("FTCBF_MJ_BATCHED", "numpy")
    s = make_solver("batched", 5, 8)
    assert isinstance(s, BatchedSolver) and not isinstance(s, CompiledSolver)


@pytest.mark.parametrize("seed", range(4))
def test_generic_random_instances_agree(seed):
    # (150 agents as in test_solvers: on some larger draws OSQP calls an extreme instance
    # infeasible whose exact solution, |v| ~ 3e4 in a thin wedge of hard rows, passes check_rows)
    qp = generic_batch(np.random.default_rng(100 + seed), 150)
    _, _, sc, both, inf = _three(qp)
    assert both.mean() > 0.2 and inf.mean() > 0.05
    assert np.all(sc.status[~inf] == STATUS_SOLVED)


@pytest.mark.parametrize("d_min", [0.3, 0.4, 0.6])
def test_realistic_instances_agree(d_min):
    qp = random_qp_batch(np.random.default_rng(7), 400, 14, d_min=d_min)
    _, _, sc, both, inf = _three(qp)
    assert np.all(sc.status[~inf] == STATUS_SOLVED)
    assert inf.any() and both.mean() > 0.5


@pytest.mark.parametrize("seed", range(3))
def test_warm_started_sequences_agree(seed):
    """Drifting sequences: warm starts (last v, walls it sits on) on both sides, varying slot counts."""
    rng = np.random.default_rng(40 + seed)
    q = random_qp_batch(rng, 200, 16, d_min=0.4)
    sn, sc, so = BatchedSolver(), CompiledSolver(), OsqpSolver(200, 16)
    for step in range(5):
        q = _drift(rng, q)
        a, b = sn.solve(q), sc.solve(q)
        _same(q, a, b)
        _compare(q, so.solve(q), b)
        if step:
            ok = b.status == STATUS_SOLVED
            assert np.mean(sc.last_iterations[ok] <= 2) > 0.5  # warm starts really happen
    # a different shape drops the warm start
    q2 = random_qp_batch(rng, 30, 9)
    _same(q2, sn.solve(q2), sc.solve(q2))


def test_many_instances_including_infeasible():
    """3000 agents of mixed kinds, three drifting steps each: every status and v identical."""
    n_inf = 0
    for seed in range(6):
        rng = np.random.default_rng(1000 + seed)
        if seed % 2:
            qp = generic_batch(rng, 500, k=int(rng.integers(4, 16)))
        else:
            qp = random_qp_batch(rng, 500, int(rng.integers(6, 24)), d_min=float(rng.uniform(0.2, 0.8)))
        sn, sc = BatchedSolver(), CompiledSolver()
        for _ in range(3):
            a, b = sn.solve(qp), sc.solve(qp)
            _same(qp, a, b)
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
    sn, sc = BatchedSolver().solve(qp), CompiledSolver().solve(qp)
    _same(qp, sn, sc)
    assert list(sc.status[:9]) == [STATUS_FALLBACK_INFEASIBLE, STATUS_FALLBACK_SOLVER, STATUS_FALLBACK_SOLVER,
                                   STATUS_FALLBACK_INFEASIBLE, STATUS_FALLBACK_SOLVER, STATUS_FALLBACK_SOLVER,
                                   STATUS_FALLBACK_INFEASIBLE, STATUS_FALLBACK_SOLVER, STATUS_FALLBACK_SOLVER]
    assert np.all(sc.status[9:] == STATUS_SOLVED)
    fb = np.arange(9)
    assert np.all(_hard_ok(qp.take(fb), sc.v[fb]))
    # the iteration limit: not converged -> fallback (never an unchecked answer), as in numpy
    q2 = random_qp_batch(np.random.default_rng(10), 80, 12, d_min=0.5)
    for it in (1, 2, 3):
        a = BatchedSolver(max_iter=it, warm_start=False).solve(q2)
        b = CompiledSolver(max_iter=it, warm_start=False).solve(q2)
        _same(q2, a, b)
    assert np.any(b.status == STATUS_FALLBACK_SOLVER)


@pytest.mark.parametrize("d_min", [0.2, 0.5])
def test_fallback_kernel_agrees_on_every_agent(d_min):
    """The fallback command itself (least violation, hard rows kept), for every agent of
    realistic and adversarial batches, inconsistent hard rows included."""
    rng = np.random.default_rng(11)
    for qp in (random_qp_batch(rng, 300, 12, d_min=d_min), generic_batch(rng, 300)):
        agents = np.arange(qp.n_agents)
        vn, vc = fallback_velocity(qp, agents), fallback_velocity_compiled(qp, agents)
        assert np.all(np.isfinite(vc))
        np.testing.assert_allclose(vc, vn, atol=EXACT, rtol=0)
    sub = np.array([3, 1, 4])
    np.testing.assert_allclose(fallback_velocity_compiled(qp, sub), fallback_velocity(qp, sub), atol=EXACT)
    assert fallback_velocity_compiled(qp, np.array([], dtype=int)).shape == (0, 2)


def test_kernel_exception_hands_the_call_to_numpy(monkeypatch):
    import ftcbf_mj.control.compiled as comp

    def boom(*args):
        raise RuntimeError("boom")

    qp = random_qp_batch(np.random.default_rng(2), 20, 10)
    ref = BatchedSolver().solve(qp)
    monkeypatch.setattr(comp, "solve_kernel", boom)
    sol = comp.CompiledSolver().solve(qp)
    _same(qp, ref, sol)


def test_non_contiguous_and_odd_dtypes():
    """Views, int weights and a zero-agent batch go through without a new compilation failing."""
    rng = np.random.default_rng(4)
    qp = random_qp_batch(rng, 40, 12)
    view = QPBatch(**{k: getattr(qp, k)[::2] for k in qp.__dataclass_fields__})
    view.v_w = np.ones((20, 2), dtype=np.int64)
    _same(view, BatchedSolver().solve(view), CompiledSolver().solve(view))
    empty = QPBatch.empty(0, 5)
    sol = CompiledSolver().solve(empty)
    assert sol.v.shape == (0, 2) and sol.status.shape == (0,)
    assert set(np.unique(CompiledSolver().solve(qp).status)) <= {STATUS_SOLVED, STATUS_FALLBACK_INFEASIBLE,
                                                                 STATUS_FALLBACK_SOLVER}


def test_line_search_stall_regression():
    """Agent 203 of this batch: a wall row with beta ~ 1e6 left the Newton step just above the
    stationarity tolerance (3.4e-12 against 3.1e-12) with an exact line search ending at t = 0;
    the compiled port repeated that step until max_iter (fallback) before the 'stalled' rule.
    Now: solved, in a few iterations, as OSQP and the numpy path."""
    qp = random_qp_batch(np.random.default_rng(7), 500, 14, d_min=0.3).take([203])
    cs = CompiledSolver()
    so, sn, sc, both, _ = _three(qp)
    assert sc.status[0] == STATUS_SOLVED and both[0]
    assert cs.solve(qp).status[0] == STATUS_SOLVED and cs.last_iterations[0] <= 10
