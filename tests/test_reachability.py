"""control/reachability.py: the bounded reachable floor and the pair-first fallback, each checked
against quantities rebuilt independently (brute force over the input box, the braking kinematics,
OSQP on the relaxed QP), and the scene key that turns them on."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.optimize import linprog

from ftcbf_mj.api import run
from ftcbf_mj.control.reach import braking_speed, lift_cap
from ftcbf_mj.control.reachability import box_corners, floor_rows, pair_first_fallback, relaxed_bound
from ftcbf_mj.control.solvers import CompiledSolver, OsqpSolver
from ftcbf_mj.control import FleetController
from ftcbf_mj.control.estimation import SetMembershipEstimator
from ftcbf_mj.control.solvers.problem import (ROW_CLF, ROW_INPUT, ROW_OBSTACLE, ROW_PAIR, ROW_SAFE_SET, STATUS_SOLVED,
                                              QPBatch, row_violation)
from ftcbf_mj.inputs import fleet_params
from ftcbf_mj.sensing import Observations, disc_samples
from scene_texts import two_agent_scene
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
    rep = floor_rows(qp, cap)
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
    over = {"duration": 16.0, "controller.measurement_error": 0.2, **{f"controller.{k}": v for k, v in keys.items()}}
    return run("scenes/paper_antipodal_diffdrive.toml", engine="ideal", recording=False, overrides=over).summary


def test_scene_key_turns_the_floor_on_and_off_and_the_summary_counts_it(monkeypatch):
    """Raw estimates (their rows jump by up to 2 eps a period): the floor lifts rows and removes
    most fallbacks.  With a zero budget nothing is lifted, with raw estimates or with set-membership
    sets (grown by the speed bound alone here, rho about 0.6 eps): a set's unused margin eps - rho is
    kept as slack, not spent on the lift (control/reachability.py)."""
    none = _fallbacks(row_reachability="none", estimator="raw")
    floor = _fallbacks(row_reachability="floor", estimator="raw")
    assert none["rows_lifted"] == 0 and none["fallbacks_pair_first_solved"] == 0
    assert floor["rows_lifted"] > 0 and floor["row_lift_closing_m"] > 0
    assert floor["qp_failures"] < none["qp_failures"]
    assert floor["min_pair_distance_m"] > floor["safety_distance_m"]
    zero = _fallbacks(row_reachability="floor", reach_budget=0.0, estimator="raw")  # rho = eps, no budget: cap 0
    assert zero["rows_lifted"] == 0
    init = SetMembershipEstimator.__init__
    monkeypatch.setattr(SetMembershipEstimator, "__init__",
                        lambda self, *a, **k: init(self, *a, **{**k, "displacement": False}))
    kept = _fallbacks(row_reachability="floor", reach_budget=0.0, estimator="set_membership")  # eps - rho is kept
    assert kept["rows_lifted"] == 0
    assert kept["qp_failures"] > 0  # rows the box could not meet were there to lift


# --- the fallbacks that remain (docs/estimation.md): each case below failed before its fix ---------------------


def _s_brake(g: float, a: float, dt: float) -> float:
    """Closing speed from which braking at a after one period dt stops within g (rebuilt: s dt + s^2/(2a) = g)."""
    return float(np.roots([1.0 / (2.0 * a), dt, -max(g, 0.0)]).real.max()) if g > 0 else 0.0


def _obstacle(qp: QPBatch, i: int, k: int, a, b: float, c: float, hi: float) -> None:
    _pair(qp, i, k, a, b=b, c=c, lo=0.0, hi=hi, kind=ROW_OBSTACLE)


def test_joint_floor_keeps_an_obstacle_row_the_box_meets_and_accepts_pair_only_raises():
    """Box |v - (0.5, 0.5)| <= 0.1; pair rows v_x <= 0.3 and v_y <= 0.35 (each reachable alone, not
    together with the wall); an obstacle row v_x + v_y >= 0.85 through the box.  The least pair
    violation with the wall met exactly exists (brute force); before, stage 1 traded ~1e-5 m/s of the
    wall for the pairs, the wall got raised and the joint floor gave up although every needed raise
    was of a pair row and within its cap."""
    qp = QPBatch.empty(1, 8)
    _rate_box(qp, 0, [0.5, 0.5], 0.1, False)
    _pair(qp, 0, 5, [1.0, 0.0], b=0.3, c=1.0, lo=0.0, hi=1.0)
    _pair(qp, 0, 6, [0.0, 1.0], b=0.35, c=1.0, lo=0.0, hi=1.0)
    _obstacle(qp, 0, 7, [-1.0, -1.0], b=-0.85, c=1.0, hi=0.0)
    assert CompiledSolver().solve(qp).status[0] != STATUS_SOLVED
    cap = np.zeros(qp.b.shape)
    cap[0, 5:7] = 1.0
    res = pair_first_fallback(qp, np.array([0]), CompiledSolver(warm_start=False).solve, cap)
    v = res.v[0]
    assert -v.sum() <= -0.85 + 1e-9  # the wall is met (rebuilt from the row, not from the code's B)
    assert np.all(qp.A[0, :4] @ v <= qp.b[0, :4] + 1e-9)
    assert res.solved[0] and res.within[0]  # every raise was of a pair row, within its cap
    # the pair violation is the least any command in the box that meets the wall allows: brute force
    g = np.stack(np.meshgrid(np.linspace(0.4, 0.6, 801), np.linspace(0.4, 0.6, 801)), -1).reshape(-1, 2)
    g = g[g.sum(axis=1) >= 0.85]
    least = np.min(np.maximum(g[:, 0] - 0.3, 0) ** 2 + np.maximum(g[:, 1] - 0.35, 0) ** 2)
    assert np.maximum(v[0] - 0.3, 0) ** 2 + np.maximum(v[1] - 0.35, 0) ** 2 <= least + 1e-6


def test_stage_two_solves_beside_an_obstacle_row_with_a_vanishing_slack_coefficient():
    """An agent on an obstacle's inflated boundary (doorway seed 2, step 522, agent 3, rounded): the
    row -v_y + c s <= 0 with c = -8.39e-6, s <= 50 allows v_y >= -4.2e-4; the rate box is
    v_x in [-0.124, -0.064], |v_y| <= 0.03, and a pair row 0.811 v_x + 0.893 v_y <= -0.1093 needs a
    raise.  A command meeting the box, the wall at its relaxed bound and the raised pair row exists
    (linprog); before, both solvers called that stage-2 QP infeasible (the slack's relaxation is
    below their tolerance) and the agent stayed a fallback."""
    qp = QPBatch.empty(1, 8)
    _rate_box(qp, 0, [-0.0936, 0.0], 0.03, False)
    _obstacle(qp, 0, 5, [0.0, -1.0], b=0.0, c=-8.39e-6, hi=50.0)
    _pair(qp, 0, 6, [0.811, 0.893], b=-0.1093, c=0.033, lo=0.0, hi=50.0)
    cap = np.zeros(qp.b.shape)
    cap[0, 6] = 1.0
    res = pair_first_fallback(qp, np.array([0]), CompiledSolver(warm_start=False).solve, cap)
    v = res.v[0]
    wall = 8.39e-6 * 50.0
    raise_ = max(float(qp.A[0, 6] @ v + 0.1093), 0.0)
    lp = linprog(qp.A[0, 6], A_ub=np.vstack([qp.A[0, :4], [[0.0, -1.0]]]), b_ub=np.r_[qp.b[0, :4], wall],
                 bounds=[(None, None)] * 2, method="highs")
    assert lp.status == 0 and lp.fun > -0.1093  # the pair row needs a raise, by lp.fun + 0.1093 at least
    assert raise_ <= lp.fun + 0.1093 + 1e-5  # stage 2's raise is the least any command needs
    assert res.solved[0] and res.within[0]
    assert -v[1] <= wall + 1e-9 and np.all(qp.A[0, :4] @ v <= qp.b[0, :4] + 1e-9)


def test_floor_cap_spends_the_budget_only_not_the_sets_unused_margin():
    """Two holonomic rate-limited agents 0.03 m inside the reach, the neighbour still, fresh uniform
    estimates every period.  The cap of agent 0's row must be s_brake(max(g + budget eps, 0))
    - s_brake(max(g, 0)) (rebuilt here from s dt + s^2 / (2 a) = g) whatever the set's radius:
    a lifted row then keeps the true distance >= d_s' + (eps - rho) - budget eps, so the part
    eps - rho of the reach the set shows unused stays as slack for a neighbour that does not brake
    its share (stress seed 1490).  Before, the cap read the set's lower bound on the true
    distance and spent that margin (larger than this cap at most steps)."""
    rng = np.random.default_rng(3)
    sc = two_agent_scene(estimator="set_membership", holonomic_accel_limit=3.0, input_limit=1.0)
    p = fleet_params(sc)
    ctrl = FleetController(p)
    D = float(p.pair_reach(np.array([0]), np.array([1]))[0])
    eps, dt, budget = 0.1, p.control_dt, float(p.reach_budget[0])
    a_p = 2.0 * float(p.brake_accel[0])
    x = np.array([[0.0, 0.0], [D - 0.03, 0.0]])
    truth = x[[1, 0]]
    radii = []
    for step in range(40):
        est = truth + disc_samples(rng, 2, p.measurement_error[[0, 1]])
        obs, radius = ctrl.estimate(_obs2(x, est))
        qp, diag = ctrl.assemble(obs, radius)
        k = int(np.flatnonzero(qp.active[0] & (qp.kind[0] == ROW_PAIR))[0])
        assert diag.floor.lifted[0] == 0  # at rest the row is reachable: cap_left is the cap
        cap = diag.floor.cap_left[0, k]
        g = float(np.linalg.norm(x[0] - obs.est_position[0])) - D
        expect = _s_brake(g + budget * eps, a_p, dt) - _s_brake(g, a_p, dt)
        assert cap == pytest.approx(max(expect, 0.0), abs=1e-9)
        radii.append(float(radius[0]))
    assert min(radii) < 0.8 * eps  # the sets were smaller than eps at some steps: a margin was there


def _obs2(x, est):
    return Observations(own_position=x, own_velocity=np.zeros((2, 2)), own_heading=np.zeros(2),
                        pair_i=np.array([0, 1]), pair_j=np.array([1, 0]), est_position=est,
                        est_velocity=np.zeros((2, 2)))


# --- obstacle rows of guarded differential drives (docs/estimation.md, "The fallbacks that remain") -------------


def _wall_scene(row_reachability: str = "floor"):
    """Two differential drives below a wall whose face is y = 1 (box centre (0, 1.5), 40 x 1 m)."""
    from ftcbf_mj.scene import load_scene
    return load_scene({
        "duration": 1.0,
        "controller": {"sensing_radius": 3.0, "tracking_margin": 0.03, "row_reachability": row_reachability},
        "obstacles": [{"box": {"center": [0.0, 1.5], "size": [40.0, 1.0]}}],
        "agents": [{"robot": "diffdrive", "start": [0.0, 0.0, 0.7], "goal": [0.0, -5.0]},
                   {"robot": "diffdrive", "start": [10.0, 0.0, 0.0], "goal": [10.0, -5.0]}],
    })


def _turning_toward_the_wall(p, gap: float):
    """Agent 0: controlled point ``gap`` below its inflated wall, driving at 1.4 m/s and turning toward it at 1.6
    rad/s (warehouse seed 23, agent_8 at 12.4 s, rounded); agent 1: at rest, far from the wall's inflation."""
    from ftcbf_mj.robots import unicycle_to_point_velocity
    R = float(p.obstacle_inflation[0])
    th0, w0, v0, dt = 0.66, 1.6, 1.4, p.control_dt
    th = np.array([th0 + w0 * dt, 0.0])  # the heading now: one period of the turn after the command in force
    x = np.array([[0.0, 1.0 - R - gap], [10.0, -0.8]])
    u_prev = np.zeros((2, 2))
    u_prev[0] = unicycle_to_point_velocity(np.array([v0]), np.array([w0]), np.array([th0]), p.lookahead[:1])[0]
    obs = Observations(own_position=x, own_velocity=u_prev.copy(), own_heading=th, pair_i=np.zeros(0, np.int64),
                       pair_j=np.zeros(0, np.int64), est_position=np.zeros((0, 2)), est_velocity=np.zeros((0, 2)))
    return obs, u_prev, np.array([th0, 0.0]), (v0, w0)


def _wheel_box_min_vy(p, heading: float, v0: float, w0: float) -> float:
    """min of the point's v_y over the rate box, rebuilt in wheel space: each wheel's rim speed within a dt of the
    command in force's (clipped into the limit: the wheel limit, and the speed cap over max(1, 2 l / b)), and
    within the limit; v_y = sin(th) v + cos(th) l w is linear, so its least is at a corner of the box."""
    r, b, l = float(p.wheel_radius[0]), float(p.track_width[0]), float(p.lookahead[0])
    a, dt = float(p.accel_limit[0]), p.control_dt
    lim = min(float(p.max_wheel_speed[0]) * r, float(p.speed_cap[0]) / max(1.0, 2.0 * l / b))
    rims = [min(max(s, -lim), lim) for s in (v0 - w0 * b / 2, v0 + w0 * b / 2)]  # left, right rim speeds
    best = np.inf
    for sl in (max(rims[0] - a * dt, -lim), min(rims[0] + a * dt, lim)):
        for sr in (max(rims[1] - a * dt, -lim), min(rims[1] + a * dt, lim)):
            v, w = 0.5 * (sl + sr), (sr - sl) / b
            best = min(best, np.sin(heading) * v + np.cos(heading) * l * w)
    return best


def test_floor_lifts_a_turning_robots_unreachable_obstacle_row_to_the_rate_box_and_the_qp_solves():
    """A differential drive 0.3 m below its inflated wall, closing at ~1 m/s and turning toward it: its row
    v_y <= s_brake(0.3) (rebuilt) is beyond the rate box (rebuilt in wheel space), so the QP was infeasible.
    The floor lifts it to exactly the box's least v_y and the QP solves, braking along the normal as hard as
    the box allows; the robot at rest beside it keeps its row as it was, and with ``row_reachability = "none"``
    nothing is lifted."""
    gap = 0.3
    for mode in ("floor", "none"):
        p = fleet_params(_wall_scene(mode))
        ctrl = FleetController(p)
        obs, u_prev, th_prev, (v0, w0) = _turning_toward_the_wall(p, gap)
        ctrl._u_prev, ctrl._prev_heading = u_prev, th_prev
        qp, diag = ctrl.assemble(obs)
        rows = np.flatnonzero(qp.active[0] & (qp.kind[0] == ROW_OBSTACLE))
        assert len(rows) == 1
        k = int(rows[0])
        np.testing.assert_allclose(qp.A[0, k], [0.0, 1.0], atol=1e-12)  # grad h = -n, n = (0, -1) below the face
        B = float(relaxed_bound(qp)[0, k])
        allowed = _s_brake(gap, float(p.brake_accel[0]), p.control_dt)  # the row as built: v_y <= s_brake(g)
        least = _wheel_box_min_vy(p, float(obs.own_heading[0]), v0, w0)
        assert least > allowed + 0.01  # the box cannot meet the row as built
        sol = CompiledSolver(warm_start=False).solve(qp)
        if mode == "none":
            assert B == pytest.approx(allowed, abs=1e-9)
            assert diag.floor is None or diag.floor.obstacle_lifted[0] == 0
            assert sol.status[0] != STATUS_SOLVED
            continue
        assert sol.status[0] == STATUS_SOLVED
        assert sol.v[0, 1] == pytest.approx(least, abs=1e-6)  # brakes along the normal as hard as the box allows
        assert least <= B <= least + 1e-8 * (1.0 + abs(least)) + 1e-12  # lifted to the box's least, no further
        assert diag.floor.obstacle_lifted.tolist() == [1, 0]
        assert diag.floor.lifted[0] == 0 and diag.floor.lift[0] == 0.0  # the pair-row counts stay the pair rows'
        k1 = np.flatnonzero(qp.active[1] & (qp.kind[1] == ROW_OBSTACLE))
        assert all(qp.b[1, j] == 0.0 for j in k1)  # agent 1's rows (reachable at rest) as built
