"""control/reachability.py: the bounded reachable floor and the pair-first fallback, each checked
against quantities rebuilt independently (brute force over the input box, the braking kinematics,
OSQP on the relaxed QP), and the scene key that turns them on."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.optimize import linprog

from ftcbf_mj.api import run
from ftcbf_mj.control.reach import braking_speed, lift_cap
from ftcbf_mj.control.reachability import box_corners, floor_pair_rows, pair_first_fallback, relaxed_bound
from ftcbf_mj.control.solvers import CompiledSolver, OsqpSolver
from ftcbf_mj.control.solvers.problem import (ROW_CLF, ROW_INPUT, ROW_PAIR, ROW_SAFE_SET, STATUS_SOLVED, QPBatch,
                                              row_violation)
from ftcbf_mj.robots import wheel_limit_rows


def _rate_box(qp: QPBatch, i: int, centre, step: float, diffdrive: bool, heading: float = 0.3) -> None:
    """Input rows of agent i: a rate box around ``centre`` (holonomic components, or wheel speeds
    of a differential drive with lookahead 0.1, wheel radius 0.05, track 0.3)."""
    if diffdrive:
        A, _ = wheel_limit_rows(np.array([heading]), 0.1, 0.05, 0.3, 1.0)
        A = A[0]
        w0 = A[[0, 2]] @ np.asarray(centre, float)  # wheel speeds of the centre command
        b = np.array([w0[0] + step, -(w0[0] - step), w0[1] + step, -(w0[1] - step)])
    else:
        A = np.array([[1.0, 0], [-1, 0], [0, 1], [0, -1]])
        c = np.asarray(centre, float)
        b = np.array([c[0] + step, -(c[0] - step), c[1] + step, -(c[1] - step)])
    qp.A[i, :4], qp.b[i, :4], qp.active[i, :4], qp.kind[i, :4] = A, b, True, ROW_INPUT


def _pair(qp: QPBatch, i: int, k: int, a, b: float, c: float, lo: float, hi: float, kind: int = ROW_PAIR) -> None:
    qp.A[i, k], qp.b[i, k], qp.c[i, k] = a, b, c
    qp.has_slack[i, k], qp.active[i, k], qp.kind[i, k] = True, True, kind
    qp.slack_lo[i, k], qp.slack_hi[i, k], qp.slack_w[i, k] = lo, hi, 1.0


def _box_min_lp(qp: QPBatch, i: int, a: np.ndarray) -> float:
    """min over agent i's input rows of a . v, by linear programming (independent of the corners)."""
    r = linprog(a, A_ub=qp.A[i, :4], b_ub=qp.b[i, :4], bounds=[(None, None)] * 2, method="highs")
    assert r.status == 0
    return float(r.fun)


@pytest.mark.parametrize("diffdrive", [False, True])
def test_box_corners_give_the_box_minimum_of_any_row(diffdrive):
    rng = np.random.default_rng(1)
    qp = QPBatch.empty(20, 6)
    for i in range(20):
        _rate_box(qp, i, rng.normal(size=2), rng.uniform(0.01, 0.5), diffdrive, heading=rng.uniform(-3, 3))
    corners = box_corners(qp)
    for i in range(20):
        assert np.all(qp.A[i, :4] @ corners[i].T <= qp.b[i, :4, None] + 1e-9)  # inside the box
        for _ in range(5):
            a = rng.normal(size=2)
            assert np.min(corners[i] @ a) == pytest.approx(_box_min_lp(qp, i, a), abs=1e-9)


def test_lift_cap_is_the_braking_speed_difference_and_braking_stops_in_time():
    """s_brake(x) is the closing speed from which braking at a after one period of dt stops within
    x (x = s dt + s^2 / (2 a), simulated); the cap is s_brake(max(g + beta, 0)) - s_brake(max(g, 0))."""
    a, dt = 3.0, 0.01
    for x in (0.0, 1e-4, 0.02, 0.3, 2.0):
        s = float(braking_speed(x, a, dt))
        travelled, v = s * dt, s  # one period late, then brake at a (fine Euler steps)
        h = 1e-5
        while v > 0:
            travelled += v * h
            v -= a * h
        assert travelled == pytest.approx(x, abs=2e-4)
    g = np.array([0.5, 0.05, -0.02, -0.1, -0.3])
    beta = np.full(5, 0.1)
    cap = lift_cap(g, beta, np.full(5, a), dt)
    want = [braking_speed(max(x + 0.1, 0), a, dt) - braking_speed(max(x, 0), a, dt) for x in g]
    assert np.allclose(cap, want)
    assert cap[-1] == 0.0 and cap[-2] == 0.0  # at or beyond beta inside the reach: no lift at all
    assert np.all(lift_cap(g, beta, np.full(5, np.inf), dt) == 0)  # no braking capability: no floor
    assert np.all(lift_cap(g, np.zeros(5), np.full(5, a), dt) == 0)


def _floor_case() -> tuple[QPBatch, np.ndarray]:
    """Agent 0: rate box of half-width 0.05 around (1, 0); pair rows along -x asking v_x <= ... :
    row 2 needs a lift of 0.2 (cap 0.3), row 3 a lift of 0.6 (cap 0.3), row 4 is reachable,
    row 5 is a safe-set row (never lifted)."""
    qp = QPBatch.empty(1, 8)
    _rate_box(qp, 0, [1.0, 0.0], 0.05, False)
    # A v + c s <= b with c < 0 (outside the reach, h~ < 0): relaxed at s = hi
    _pair(qp, 0, 4, [2.0, 0.0], b=2 * 0.75 - 0.4, c=-1.0, lo=0.0, hi=0.4)  # B = 1.5: v_x <= 0.75, box min 0.95
    _pair(qp, 0, 5, [1.0, 0.0], b=0.35, c=0.5, lo=0.0, hi=1.0)  # c > 0 (inside): B = b = 0.35, box min 0.95
    _pair(qp, 0, 6, [0.0, 1.0], b=0.5, c=-1.0, lo=0.0, hi=1.0)  # reachable
    _pair(qp, 0, 7, [1.0, 0.0], b=0.0, c=-1.0, lo=0.0, hi=0.1, kind=ROW_SAFE_SET)  # unreachable, not a pair row
    cap = np.zeros((1, 8))
    cap[0, 4:8] = 0.3
    return qp, cap


def test_floor_lifts_an_unreachable_row_to_the_box_within_its_cap_only():
    qp, cap = _floor_case()
    b0 = qp.b.copy()
    B0 = relaxed_bound(qp)
    rep = floor_pair_rows(qp, cap)
    box_min = [_box_min_lp(qp, 0, qp.A[0, k]) for k in range(8)]
    # row 4: needed 0.95 * 2 - 1.5 = 0.4 in row units = 0.2 m/s along the normal <= cap: lifted to the box
    assert qp.b[0, 4] - b0[0, 4] == pytest.approx(box_min[4] - B0[0, 4], abs=1e-8)
    assert relaxed_bound(qp)[0, 4] >= box_min[4]
    # row 5 needs 0.6 m/s > cap 0.3: left as it was, counted as capped; rows 6 and 7 untouched
    assert np.array_equal(qp.b[0, 5:], b0[0, 5:])
    assert rep.lifted[0] == 1 and rep.capped[0] == 1
    assert rep.lift[0] == pytest.approx(0.2, abs=1e-8)
    assert rep.cap_left[0, 4] == pytest.approx(0.1, abs=1e-8) and rep.cap_left[0, 5] == pytest.approx(0.3)
    assert rep.cap_left[0, 7] == 0.0  # safe-set rows have no cap
    # the lifted row alone is now met by the box's corner (the QP of rows 0-4 is feasible)
    sub = QPBatch(**{k: np.array(v, copy=True) for k, v in vars(qp).items()})
    sub.active[0, 5:] = False
    assert CompiledSolver().solve(sub).status[0] == STATUS_SOLVED


def _pair_first_case(with_safe_set: bool, bx: float = 0.2, by: float = 0.1) -> QPBatch:
    """Two agents; agent 0: box |v| <= 0.1 around (0.5, 0.5) (a rate box far from 0), two pair rows
    v_x <= bx and v_y <= by, unreachable, a CLF row toward +x; optionally a safe-set row
    v_x + v_y >= 1.05 (hard at its slack bound) that conflicts."""
    qp = QPBatch.empty(2, 8)
    for i in range(2):
        _rate_box(qp, i, [0.5, 0.5], 0.1, False)
    _pair(qp, 0, 5, [1.0, 0.0], b=bx, c=1.0, lo=0.0, hi=1.0)  # c > 0: relaxed at lo, v_x <= bx
    _pair(qp, 0, 6, [0.0, 1.0], b=by, c=1.0, lo=0.0, hi=1.0)  # v_y <= by
    qp.A[:, 4], qp.c[:, 4], qp.b[:, 4] = [-1.0, 0.0], -1.0, -0.5
    qp.has_slack[:, 4], qp.active[:, 4], qp.kind[:, 4] = True, True, ROW_CLF
    qp.slack_lo[:, 4], qp.slack_hi[:, 4], qp.slack_w[:, 4], qp.slack_f[:, 4] = -np.inf, np.inf, 1.0, 10.0
    if with_safe_set:
        _pair(qp, 0, 7, [-1.0, -1.0], b=-1.05, c=1.0, lo=0.0, hi=0.0, kind=ROW_SAFE_SET)
    return qp


def _brute_least_violation(qp: QPBatch, i: int, kinds) -> float:
    """min over a fine grid of agent i's box of the sum of squared normalised violations of its rows
    of the given kinds (each at its most relaxed bound)."""
    B = relaxed_bound(qp)[i]
    c = box_corners(qp)[i]
    lo, hi = c.min(axis=0), c.max(axis=0)
    g = np.stack(np.meshgrid(np.linspace(lo[0], hi[0], 401), np.linspace(lo[1], hi[1], 401)), -1).reshape(-1, 2)
    rows = [k for k in range(qp.n_slots) if qp.active[i, k] and qp.kind[i, k] in kinds]
    tot = np.zeros(len(g))
    for k in rows:
        tot += (np.maximum(g @ qp.A[i, k] - B[k], 0.0) / np.linalg.norm(qp.A[i, k])) ** 2
    return float(tot.min())


@pytest.mark.parametrize("solver", ["batched", "osqp"])
def test_pair_first_relaxes_the_pair_rows_least_then_optimises_the_goal(solver):
    qp = _pair_first_case(with_safe_set=False)
    assert CompiledSolver().solve(qp).status[0] != STATUS_SOLVED  # jointly unreachable
    solve = (CompiledSolver(warm_start=False) if solver == "batched" else OsqpSolver(1, qp.n_slots)).solve
    res = pair_first_fallback(qp, np.array([0]), solve, np.zeros(qp.b.shape))
    assert res.solved[0] and not res.within[0]  # no cap: still a fallback
    v = res.v[0]
    B = relaxed_bound(qp)[0]
    viol = np.maximum(qp.A[0, 5:7] @ v - B[5:7], 0.0)
    # the pair rows are violated no more than the least violation any input-feasible command needs
    assert np.sum(viol ** 2) <= _brute_least_violation(qp, 0, (ROW_PAIR,)) + 1e-4
    assert res.excess[0] == pytest.approx(viol.max(), abs=1e-5)
    # ... and among those commands the goal's QP is optimal: OSQP on the relaxed rows agrees
    relaxed = qp.take([0])
    relaxed = QPBatch(**{k: np.array(x, copy=True) for k, x in vars(relaxed).items()})
    relaxed.b[0, 5:7] = B[5:7] + viol + 1e-6
    ref = OsqpSolver(1, qp.n_slots).solve(relaxed)
    assert ref.status[0] == STATUS_SOLVED
    assert np.allclose(ref.v[0], v, atol=1e-4)
    # with caps that cover the lifts the joint floor counts the agent as solved
    cap = np.zeros(qp.b.shape)
    cap[0, 5:7] = viol + 1e-3
    assert pair_first_fallback(qp, np.array([0]), solve, cap).within[0]
    cap[0, 5] = 0.5 * viol[0] if viol[0] > 0 else 0.0
    assert not pair_first_fallback(qp, np.array([0]), solve, cap).within[0] or viol[0] == 0


def test_pair_first_keeps_the_pair_rows_hard_when_the_safe_set_conflicts():
    qp = _pair_first_case(with_safe_set=True, bx=0.38, by=0.38)  # pairs need 0.02 each, the safe set 0.18
    res = pair_first_fallback(qp, np.array([0]), CompiledSolver(warm_start=False).solve, np.zeros(qp.b.shape))
    assert not res.solved[0]  # stage 2 infeasible: stage 3
    v = res.v[0]
    B = relaxed_bound(qp)[0]
    viol = np.maximum(qp.A[0, 5:7] @ v - B[5:7], 0.0)
    assert np.sum(viol ** 2) <= _brute_least_violation(qp, 0, (ROW_PAIR,)) + 1e-4  # pairs first
    assert np.all(qp.A[0, :4] @ v <= qp.b[0, :4] + 1e-9)  # inside the box
    # the old fallback (every row, equal weights) gives up pair violation for the safe set
    from ftcbf_mj.control.solvers.fallback import fallback_velocity
    old = fallback_velocity(qp, np.array([0]))[0]
    assert np.sum(np.maximum(qp.A[0, 5:7] @ old - B[5:7], 0.0) ** 2) > np.sum(viol ** 2) + 1e-4


def _fallbacks(**keys) -> dict:
    over = {"duration": 8.0, "controller.measurement_error": 0.2, **{f"controller.{k}": v for k, v in keys.items()}}
    return run("scenes/paper_antipodal_diffdrive.toml", engine="ideal", recording=False, overrides=over).summary


def test_scene_key_turns_the_floor_on_and_off_and_the_summary_counts_it():
    none = _fallbacks(row_reachability="none", estimator="set_membership")
    floor = _fallbacks(row_reachability="floor", estimator="set_membership")
    assert none["rows_lifted"] == 0 and none["fallbacks_pair_first_solved"] == 0
    assert floor["rows_lifted"] > 0 and floor["row_lift_closing_m"] > 0
    assert floor["qp_failures"] < none["qp_failures"]
    assert floor["min_pair_distance_m"] > floor["safety_distance_m"]
    zero = _fallbacks(row_reachability="floor", reach_budget=0.0, estimator="raw")  # rho = eps, no budget: cap 0
    assert zero["rows_lifted"] == 0
    free = _fallbacks(row_reachability="floor", reach_budget=0.0, estimator="set_membership")  # eps - rho is free
    assert free["rows_lifted"] > 0
