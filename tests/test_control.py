"""control/: the sets and gains, the cooperative test and dropping policies, the row builders
(CLF, safe set, pair rows and the cone rows inside the reach), the reach and braking formulas,
the deadlock mechanism (Remark 4), and user barriers and goal sets.

Most tests check the maths on hand-made observations; the few closed-loop ones check a control
behaviour that only a run shows (a rammer dodged, a symmetric swap unjammed). How a Scene becomes
the controller's arrays is tests/test_inputs.py; the QP solvers are tests/test_solvers.py.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

import ftcbf_mj as fm
from ftcbf_mj.api import run
from ftcbf_mj.control import FleetController, reach, sets
from ftcbf_mj.control.cooperation import (
    POLICY_ALL,
    POLICY_NONCOOPERATIVE,
    POLICY_PLAIN,
    constrained_mask,
    guard_distance,
    robustly_cooperative,
)
from ftcbf_mj.control.params import CLF_ROW, N_INPUT_ROWS
from ftcbf_mj.control.solvers import CompiledSolver, OsqpSolver
from ftcbf_mj.control.solvers.problem import ROW_CLF, ROW_INPUT, ROW_PAIR, ROW_SAFE_SET, check_rows
from ftcbf_mj.experiments import stress
from ftcbf_mj.inputs import fleet_params
from ftcbf_mj.scene import load_scene
from ftcbf_mj.sensing import Observations
from scene_texts import ram_scene, two_agent_scene

import independent_qp

RNG = np.random.default_rng(0)


def fd_gradient(f, x, h=1e-6):
    """Central finite differences of a scalar function of each row of x, (N, 2)."""
    g = np.zeros_like(x)
    for d in range(2):
        e = np.zeros(2)
        e[d] = h
        g[:, d] = (f(x + e) - f(x - e)) / (2 * h)
    return g


# --------------------------------------------------------------------------------------
# sets, gains, the cooperative test, dropping policies
# --------------------------------------------------------------------------------------


def test_gains_from_fixed_time_and_mu():
    g = sets.fixed_time_gains(5.0, 2.0)
    assert g.a1 == pytest.approx(2.0 * math.pi / 10.0)
    assert g.a2 == pytest.approx(g.a1)
    assert g.g1 == pytest.approx(1.5)
    assert g.g2 == pytest.approx(0.5)
    with pytest.raises(ValueError):
        sets.fixed_time_gains(5.0, 1.0)
    with pytest.raises(ValueError):
        sets.fixed_time_gains(0.0, 2.0)


def test_goal_gradient_matches_finite_differences():
    x = RNG.normal(size=(20, 2)) * 5
    goal = RNG.normal(size=(20, 2))
    r = np.full(20, 0.3)
    fd = fd_gradient(lambda y: sets.goal_value(y, goal, r), x)
    np.testing.assert_allclose(sets.goal_gradient(x, goal), fd, rtol=1e-6, atol=1e-6)


def test_ellipse_gradient_matches_finite_differences():
    n = 20
    x = RNG.normal(size=(n, 2)) * 3
    c = RNG.normal(size=(n, 2))
    Q = sets.ellipse_matrix(RNG.uniform(1, 5, size=(n, 2)), RNG.uniform(-3, 3, size=n))
    fd = fd_gradient(lambda y: sets.ellipse_value(y, c, Q), x)
    np.testing.assert_allclose(sets.ellipse_gradient(x, c, Q), fd, rtol=1e-6, atol=1e-6)


def test_ellipse_value_on_its_axes():
    Q = sets.ellipse_matrix(np.array([[4.0, 2.0]]), np.array([math.pi / 2]))
    # rotated by 90 degrees: the 4 m semi-axis is along y
    assert sets.ellipse_value(np.array([[0.0, 4.0]]), np.zeros((1, 2)), Q)[0] == pytest.approx(0.0)
    assert sets.ellipse_value(np.array([[2.0, 0.0]]), np.zeros((1, 2)), Q)[0] == pytest.approx(0.0)
    assert sets.ellipse_value(np.zeros((1, 2)), np.zeros((1, 2)), Q)[0] == pytest.approx(-1.0)


def test_box_gradients_match_finite_differences():
    x = RNG.uniform(-1, 1, size=(10, 2))
    lo, hi = np.full((10, 2), -2.0), np.full((10, 2), 2.0)
    for f in range(4):
        fd = fd_gradient(lambda y: sets.box_values(y, lo, hi)[:, f], x)
        np.testing.assert_allclose(np.broadcast_to(sets.BOX_GRADIENTS[f], x.shape), fd, atol=1e-8)


def test_pair_gradient_matches_finite_differences():
    x = RNG.normal(size=(15, 2))
    xh = RNG.normal(size=(15, 2))
    reach = np.full(15, 0.7)
    fd = fd_gradient(lambda y: sets.pair_value(y, xh, reach), x)
    np.testing.assert_allclose(sets.pair_gradient(x, xh), fd, rtol=1e-6, atol=1e-6)


def test_cooperative_test_hand_cases():
    reach = np.array([0.7])
    gain = np.array([1.0])
    x_i = np.array([[0.0, 0.0]])
    x_j = np.array([[1.0, 0.0]])
    # j moving away from i: h~ decreasing -> cooperative
    assert robustly_cooperative(x_i, np.zeros((1, 2)), x_j, np.array([[1.0, 0.0]]), reach, gain)[0]
    # j rushing at i: not cooperative
    assert not robustly_cooperative(x_i, np.zeros((1, 2)), x_j, np.array([[-5.0, 0.0]]), reach, gain)[0]
    # both still: hdot = 0 <= gain * (-h) = 1 - 0.49 > 0 -> cooperative
    assert robustly_cooperative(x_i, np.zeros((1, 2)), x_j, np.zeros((1, 2)), reach, gain)[0]
    # i itself moving at j (the observer's own velocity counts, corrected sign of (9))
    assert not robustly_cooperative(x_i, np.array([[5.0, 0.0]]), x_j, np.zeros((1, 2)), reach, gain)[0]
    # slow approach within alpha_c: hdot = 2*1*0.2 = 0.4 <= 0.51
    assert robustly_cooperative(x_i, np.zeros((1, 2)), x_j, np.array([[-0.2, 0.0]]), reach, gain)[0]


def test_dropping_policies():
    coop = np.array([True, True, False, True])
    dist = np.array([3.0, 1.0, 3.0, 3.0])
    guard = np.full(4, 2.0)
    flag = np.array([True, True, True, False])
    safe = constrained_mask(np.full(4, POLICY_NONCOOPERATIVE), coop, dist, guard, flag)
    assert safe.tolist() == [False, True, True, True]  # inside the guard kept; flagged never dropped
    plain = constrained_mask(np.full(4, POLICY_PLAIN), coop, dist, guard, flag)
    assert plain.tolist() == [False, False, True, True]
    assert constrained_mask(np.full(4, POLICY_ALL), coop, dist, guard, flag).all()
    g = guard_distance(np.array([0.7]), np.array([0.2]), np.array([14.0]), np.array([14.0]), 0.01, np.array([1.0]))
    assert g[0] == pytest.approx(0.7 + 0.4 + 0.28)


# --------------------------------------------------------------------------------------
# the rows of QP (11) on hand-made observations
# --------------------------------------------------------------------------------------


def _obs(points, vel, pairs, est=None, est_vel=None, heading=None):
    pairs = np.asarray(pairs, dtype=np.int64).reshape(-1, 2)
    return Observations(
        own_position=np.asarray(points, float), own_velocity=np.asarray(vel, float),
        own_heading=np.zeros(len(points)) if heading is None else np.asarray(heading, float),
        pair_i=pairs[:, 0], pair_j=pairs[:, 1],
        est_position=np.asarray(points, float)[pairs[:, 1]] if est is None else np.asarray(est, float),
        est_velocity=np.zeros((len(pairs), 2)) if est_vel is None else np.asarray(est_vel, float),
    )


def test_assembled_rows_are_the_papers_rows():
    sc = two_agent_scene()
    p = fleet_params(sc)
    ctrl = FleetController(p)
    x = np.array([[0.0, 0.0], [1.0, 0.0]])
    vj = np.array([[-1.0, 0.5], [0.3, 0.0]])
    obs = _obs(x, np.zeros((2, 2)), [[0, 1], [1, 0]], est_vel=vj)
    qp, diag = ctrl.assemble(obs)
    # CLF row (11c)
    k = N_INPUT_ROWS
    V = 25.0 - 0.1**2
    assert qp.kind[0, k] == ROW_CLF
    np.testing.assert_allclose(qp.A[0, k], [-10.0, 0.0])
    g = sets.fixed_time_gains(5.0, 2.0)
    decay = g.a1 * V**g.g1 + g.a2 * V**g.g2
    assert qp.b[0, k] == pytest.approx(-decay)
    # delta_1's coefficient: V as printed (within L = 6.3 m), raised by the direction cap where the
    # preferred speed along the goal exceeds 15.8 m/s (rebuilt by bisection in independent_qp)
    coef = independent_qp._direction_capped(V, x[0], np.asarray(sc.agents[0].goal, float), decay,
                                            sc.agents[0].controller)
    assert coef > V
    assert qp.c[0, k] == pytest.approx(-coef, rel=1e-9)
    # safe set (11d): agent 0 has an ellipse, agent 1 none
    assert qp.kind[0, k + 1] == ROW_SAFE_SET and qp.active[0, k + 1]
    assert not qp.active[1, k + 1]
    # pair row (11e): -2 r.v + h~ delta <= -2 r.v^_j with D = d_s + eps
    col = p.pair_base
    assert qp.kind[0, col] == ROW_PAIR
    r = x[0] - x[1]
    np.testing.assert_allclose(qp.A[0, col], -2 * r)
    assert qp.c[0, col] == pytest.approx(0.6**2 - 1.0)
    assert qp.b[0, col] == pytest.approx(-2 * r @ vj[0])
    assert qp.slack_lo[0, col] == 0.0 and qp.slack_hi[0, col] == pytest.approx(0.5 / sc.control_dt)
    assert diag.constrained.all()  # inside the guard: both pairs are rows


def test_every_solution_satisfies_its_rows():
    """Each step's command: within the assembled rows (check_rows, as the solver checks itself), and,
    independently, the KKT point of the QP rebuilt from the observations by tests/independent_qp
    (its rows equal to the assembled ones); a fallback only where the rebuilt QP is infeasible."""
    sc = two_agent_scene(estimator="raw", deadlock_anticipation=0.0)  # the rebuild: raw eps-disc, no anticipation
    ctrl = FleetController(fleet_params(sc))
    kinds = {ROW_INPUT: "input", ROW_CLF: "clf", ROW_SAFE_SET: "safe", ROW_PAIR: "pair"}
    u_prev = np.zeros((2, 2))
    solved = 0
    for _ in range(50):
        x = np.array([[0.0, 0.0], [0.0, 0.0]]) + RNG.normal(size=(2, 2)) * 0.5
        x[1] = x[0] + np.array([0.8, 0.0]) + RNG.normal(size=2) * 0.1
        obs = _obs(x, RNG.normal(size=(2, 2)), [[0, 1], [1, 0]], est_vel=RNG.normal(size=(2, 2)))
        out = ctrl.step(obs)
        ok = check_rows(out.qp, out.solution.v, out.solution.s, 1e-6)
        assert np.all(ok | (out.status != 0))
        assert np.all(np.isfinite(out.command))
        for i, q in enumerate(independent_qp.rebuild(sc, obs, u_prev)):
            assert not independent_qp.row_mismatches(q.rows, independent_qp.assembled_rows(out.qp, i, kinds))
            if out.deadlocked[i]:
                continue
            if out.status[i] == 0:
                r = independent_qp.kkt(q, out.command[i])
                assert r.primal <= 1e-7 and r.stationarity <= 1e-6 and r.complementarity <= 1e-6, (i, r)
                solved += 1
            else:
                assert not independent_qp.feasible(q)
        u_prev = out.command.copy()
    assert solved >= 50


@pytest.mark.parametrize("distance", [1.0, 3.0, 5.0])
def test_single_agent_reaches_goal_before_T_with_delta1_nonpositive(distance):
    from ftcbf_mj.api import run

    T = 5.0
    res = run({
        "duration": T, "engine": "ideal",
        "controller": {"fixed_time": T, "mu": 2.0, "input_limit": 10.0, "goal_radius": 0.1},
        "agents": [{"start": [0.0, 0.0], "goal": [distance, 0.0]}],
    }, engine="ideal")
    arr = res.summary["arrival_time_s"][0]
    assert arr is not None and arr < T
    k = int(round(arr / sc_dt(res)))
    # At 5 m the direction cap holds the preferred speed at 15.8 m/s, and from rest the smoothing
    # cost holds the first command at 4.9 m/s, under the 8.2 m/s row (11c) asks: delta_1 > 0 for
    # that one period (docs/liveness.md), then <= 0 to the goal.
    first = 1 if distance >= 5.0 else 0
    assert np.all(res.trajectory["delta1"][first:k, 0] <= 1e-9), "delta_1 > 0 before arrival"
    cert = res.summary["fixed_time_consistency"][0]
    assert cert["t0_s"] <= first * sc_dt(res) + 1e-12 and cert["holds"]


def sc_dt(res):
    return res.scene.control_dt


def test_delta1_nonpositive_is_infeasible_beyond_r_star():
    """Far from the goal delta_1 <= 0 cannot hold at the input limits (why the certificate starts at t_0)."""
    from ftcbf_mj.api import run

    g = sets.fixed_time_gains(5.0, 2.0)
    r_star = math.sqrt((2 * 10.0 - g.a2) / g.a1)  # along an axis, |u_x| <= 10
    res = run({"duration": 0.05, "engine": "ideal", "controller": {"input_limit": 10.0},
               "agents": [{"start": [0.0, 0.0], "goal": [r_star + 2.0, 0.0]}]}, engine="ideal")
    assert res.trajectory["delta1"][0, 0] > 0


def test_pair_row_is_robust_to_the_velocity_error_bound():
    sc = two_agent_scene(velocity_error=0.3)
    p = fleet_params(sc)
    x = np.array([[0.0, 0.0], [1.0, 0.0]])
    vj = np.array([[-1.0, 0.5], [0.3, 0.0]])
    qp, _ = FleetController(p).assemble(_obs(x, np.zeros((2, 2)), [[0, 1], [1, 0]], est_vel=vj))
    col = p.pair_base
    r = x[0] - x[1]
    # the worst velocity within eps_v of the estimate: -2 r.v_j <= -2 r.v^_j + 2 |r| eps_v
    assert qp.b[0, col] == pytest.approx(-2 * r @ vj[0] - 2 * np.linalg.norm(r) * 0.3)


def _inside_setup(**controller):
    """Agent 0 at the origin, its neighbour's estimate 0.45 m away: inside D = 0.5 + 0.1."""
    sc = two_agent_scene(**controller)
    p = fleet_params(sc)
    x = np.array([[0.0, 0.0], [0.45, 0.0]])
    return sc, p, x


def test_inside_the_reach_a_pair_gets_two_cone_rows():
    sc, p, x = _inside_setup()
    vj = np.array([[-0.2, 0.1], [0.0, 0.0]])
    qp, diag = FleetController(p).assemble(_obs(x, np.zeros((2, 2)), [[0, 1], [1, 0]], est_vel=vj))
    col = p.pair_base
    assert diag.n_pair[0] == 1  # one neighbour, two rows
    assert (qp.kind[0, col:col + 2] == ROW_PAIR).all() and qp.neighbor[0, col + 1] == 1
    assert not qp.active[0, col + 2]
    sin_b = 0.1 / 0.45
    s_rec = min(2.0 * (0.6 - 0.45), 0.5 * p.max_speed[0])
    for k in (col, col + 1):
        u = -qp.A[0, k]
        assert np.linalg.norm(u) == pytest.approx(1.0)
        # the edge directions are +-beta off the estimate's direction (-x: from the neighbour to 0)
        assert abs(u @ np.array([-1.0, 0.0])) == pytest.approx(math.sqrt(1 - sin_b**2))
        assert qp.c[0, k] == -1.0 and qp.slack_lo[0, k] == 0.0 and qp.slack_hi[0, k] == pytest.approx(s_rec)
        assert qp.b[0, k] == pytest.approx(-(u @ vj[0]) - s_rec)
    assert qp.A[0, col, 1] == pytest.approx(-qp.A[0, col + 1, 1])


def test_cone_rows_keep_the_true_distance_for_every_position_in_the_eps_disc():
    """Whatever the QP picks, the true separation speed is >= 0 for any x_j within eps of x^_j."""
    sc, p, _ = _inside_setup(weight_smoothing=0.0, estimator="raw")  # the estimates jump: the raw disc
    p.avoids = np.array([True, False])  # agent 1 ignores others: cone rows anywhere inside the reach
    p.surprise = np.zeros(2)
    ctrl = FleetController(p)
    rng = np.random.default_rng(3)
    checked = 0
    for _ in range(200):
        x = np.zeros((2, 2))
        ang = rng.uniform(0, 2 * np.pi)
        x[1] = rng.uniform(0.15, 0.59) * np.array([np.cos(ang), np.sin(ang)])  # estimate inside the reach
        vj = rng.normal(size=(2, 2))
        out = ctrl.step(_obs(x, np.zeros((2, 2)), [[0, 1], [1, 0]], est_vel=vj))
        if out.status[0] != 0:
            continue
        v = out.command[0]
        e = rng.normal(size=(500, 2))
        e *= (0.1 * np.sqrt(rng.uniform(0, 1, 500)) / np.linalg.norm(e, axis=1))[:, None]
        xj = x[1] + e  # possible true positions
        r = x[0] - xj
        sep = np.sum(r * (v - vj[0]), axis=1) / np.linalg.norm(r, axis=1)
        if np.linalg.norm(x[1]) > 0.1 / math.sin(np.deg2rad(75.0)):  # beta below its cap: exact
            assert sep.min() >= -1e-7
            checked += 1
    assert checked > 100


def test_paper_mode_keeps_one_row_inside_the_reach():
    sc, p, x = _inside_setup(inside_reach="paper")
    qp, diag = FleetController(p).assemble(_obs(x, np.zeros((2, 2)), [[0, 1], [1, 0]]))
    col = p.pair_base
    assert qp.c[0, col] == pytest.approx(0.6**2 - 0.45**2) and not qp.active[0, col + 1]


def test_pair_rows_hold_for_the_latest_velocity_when_it_closes_faster():
    sc = two_agent_scene()
    x = np.array([[0.0, 0.0], [1.0, 0.0]])
    filtered = np.array([[0.0, 0.0], [0.0, 0.0]])
    latest = np.array([[-3.0, 0.0], [0.0, 0.0]])  # the neighbour just sped toward agent 0
    obs = _obs(x, np.zeros((2, 2)), [[0, 1], [1, 0]], est_vel=filtered)
    obs.est_velocity_recent = latest
    r = x[0] - x[1]
    col = fleet_params(sc).pair_base
    qp, _ = FleetController(fleet_params(sc)).assemble(obs)
    assert qp.b[0, col] == pytest.approx(-2 * r @ latest[0])  # the more closing of the two
    sc2 = two_agent_scene(neighbor_velocity="filtered")
    qp2, _ = FleetController(fleet_params(sc2)).assemble(obs)
    assert qp2.b[0, col] == pytest.approx(-2 * r @ filtered[0])
    obs.est_velocity_recent = -latest  # moving away: the filtered estimate is the worse one
    qp3, _ = FleetController(fleet_params(sc)).assemble(obs)
    assert qp3.b[0, col] == pytest.approx(-2 * r @ filtered[0])


@pytest.mark.parametrize("solver", ["osqp", "batched"])
def test_inside_rows_solve_alike_in_every_solver(solver):
    """Cone rows (c = -1, slack in [0, s_rec]) through OSQP and the compiled solver."""
    sc, p, _ = _inside_setup()
    ctrl = FleetController(p, solver=solver)
    rng = np.random.default_rng(5)
    for _ in range(40):
        x = np.zeros((2, 2))
        x[1] = rng.uniform(0.2, 0.58) * np.array([1.0, 0.0]) + rng.normal(size=2) * 0.05
        out = ctrl.step(_obs(x, rng.normal(size=(2, 2)), [[0, 1], [1, 0]], est_vel=rng.normal(size=(2, 2))))
        ref = OsqpSolver(out.qp.n_agents, out.qp.n_slots).solve(out.qp)
        alt = CompiledSolver().solve(out.qp)
        ok = (ref.status == 0) & (alt.status == 0) & (out.status == 0)
        np.testing.assert_allclose(out.command[ok], ref.v[ok], atol=1e-5)
        np.testing.assert_allclose(alt.v[ok], ref.v[ok], atol=1e-5)


def test_between_two_avoiders_cone_rows_start_at_d_minus_eps():
    """Both avoid: the printed row while the estimate is in [D - eps, D), cone rows below D - eps."""
    sc = two_agent_scene()
    p = fleet_params(sc)
    col = p.pair_base
    for dist, cone in ((0.55, False), (0.45, True)):  # D = 0.6, eps = 0.1
        x = np.array([[0.0, 0.0], [dist, 0.0]])
        qp, _ = FleetController(p).assemble(_obs(x, np.zeros((2, 2)), [[0, 1], [1, 0]]))
        assert (qp.c[0, col] == -1.0) == cone and qp.active[0, col + 1] == cone
        if not cone:
            assert qp.c[0, col] == pytest.approx(0.6**2 - dist**2)
    p.avoids = np.array([True, False])  # a neighbour that does not avoid: cone rows at once
    p.surprise = np.zeros(2)
    qp, _ = FleetController(p).assemble(_obs(np.array([[0.0, 0.0], [0.55, 0.0]]), np.zeros((2, 2)), [[0, 1], [1, 0]]))
    assert qp.c[0, col] == -1.0 and qp.active[0, col + 1]


# --------------------------------------------------------------------------------------
# reach and braking
# --------------------------------------------------------------------------------------


def test_braking_speed_stops_within_the_gap():
    """s_brake = a (sqrt(dt^2 + 2 g / a) - dt): one period at s, then braking at a, covers g exactly."""
    dt = 0.01
    for g, a in ((0.5, 2.0), (3.0, 5.0), (1e-3, 0.5)):
        s = reach.braking_speed(g, a, dt)
        assert s * dt + s * s / (2 * a) == pytest.approx(g, rel=1e-12)
    assert reach.stop_speed(0.0, 2.0, dt) == 0.0 and reach.stop_speed(-1.0, 2.0, dt) == 0.0


def chase_scene(gap: float, limit: float, **controller) -> dict:
    """An uncontrolled holonomic robot starts ``gap`` from a standing one and drives through it."""
    return {"name": "chase", "duration": 1.5, "seed": 1, "engine": "mujoco",
            "controller": {"measurement_error": 0.05, "input_limit": limit, **controller},
            "agents": [{"name": "stander", "start": [0.0, 0.0], "goal": [0.0, 0.0]},
                       {"name": "rammer", "start": [-gap, 0.0], "goal": [6.0, 0.0], "avoids_agents": False}]}


@pytest.mark.parametrize("gap,limit", [(0.62, 10.0), (0.7, 10.0), (0.62, 5.0)])
def test_rammer_accelerating_from_rest_is_dodged(gap, limit):
    """Theorem 2's start spacing (0.62 > d_s + 2 eps = 0.6) against a rammer that reaches 10-14 m/s
    within one period: the latest-velocity rows and the surprise margin keep the pair >= d_s."""
    res = run(chase_scene(gap, limit), recording=False)
    assert res.summary["min_pair_distance_m"] >= 0.5, res.summary["min_pair_distance_m"]
    assert res.summary["collisions"] == 0 and not stress.check_result(res).problems


def test_rammer_beats_the_filtered_velocity_rows():
    """The control experiment: with the old rows (filtered velocity) the same rammer gets within 0.36 m."""
    res = run(chase_scene(0.7, 10.0, neighbor_velocity="filtered"), recording=False)
    assert res.summary["min_pair_distance_m"] < 0.45


# --------------------------------------------------------------------------------------
# deadlock (Remark 4)
# --------------------------------------------------------------------------------------


def test_deadlock_bias_is_cost_only():
    """The bias changes the linear cost on v and nothing else: every row is the same."""
    sc = load_scene(stress.symmetric_swap(4, radius=3.0, duration=1.0))
    params = fleet_params(sc)
    params.stall_progress[:] = False  # the speed rule, whose timers this test sets by hand
    ctrl = FleetController(params)
    from ftcbf_mj.sensing import Sensor, neighbour_pairs

    pts = np.array([[0.4, 0.0], [0.0, 0.4], [-0.4, 0.0], [0.0, -0.4]])
    sensor = Sensor(params.sensing_radius, params.measurement_error, params.velocity_error, params.estimate_model,
                    params.velocity_filter, sc.control_dt, np.random.default_rng(0))
    obs = sensor.observe(pts, np.zeros((4, 2)), np.zeros(4), neighbour_pairs(pts, params.sensing_radius))
    qp0, diag = ctrl.assemble(obs)
    qp1, _ = ctrl.assemble(obs)
    ctrl.deadlock.last_delta1[:] = 1.0
    ctrl.deadlock.stall[:] = 10.0  # stalled for long: deadlocked
    ctrl.deadlock.apply(qp1, params, obs.own_velocity, diag.V)
    assert ctrl.deadlock.deadlocked.all()
    for name in qp0.__dataclass_fields__:
        if name != "v_f":
            assert np.array_equal(getattr(qp0, name), getattr(qp1, name)), name
    assert not np.allclose(qp0.v_f, qp1.v_f)
    # to the right of the goal direction: agent 0 at +x heads to -x, its right is +y
    dv = qp0.v_f - qp1.v_f
    assert dv[0, 1] > 0 and abs(dv[0, 0]) < 1e-9 * abs(dv[0, 1])


def _anticipation_pull(params, qp, V: np.ndarray, pts: np.ndarray, i: int, j: int) -> tuple[np.ndarray, float]:
    """Agent i's anticipation pull for its one neighbour j ahead, rebuilt from the formula of
    control/deadlock.py (not the kernel): a min(1, prox ahead) clip(togo / R_s, 0, 1) P along the
    right of the goal direction, P = q |grad V| / c; returns (the pull, the weight)."""
    from ftcbf_mj.control.params import CLF_ROW

    g = qp.A[i, CLF_ROW]
    t = -g / np.linalg.norm(g)
    D = params.pair_reach(np.array([i]), np.array([j]))[0]
    R = params.sensing_radius[i]
    r = pts[j] - pts[i]
    prox = np.clip(1 - (np.linalg.norm(r) - D) / (R - D), 0, 1) * max(0.0, r @ t / np.linalg.norm(r))
    w = min(1.0, prox) * np.clip(2 * V[i] / np.linalg.norm(g) / R, 0, 1)
    pull = params.q[i] * np.linalg.norm(g) / -qp.c[i, CLF_ROW]
    return params.anticipation[i] * w * min(pull, 1e6) * np.array([t[1], -t[0]]), w


def _anticipation_step(params, obs: Observations):
    """One assembly without and one with the deadlock monitor's step (no stall yet: the anticipation
    alone): (qp without, qp with, the assembly's diagnostics)."""
    ctrl = FleetController(params)
    qp0, diag = ctrl.assemble(obs)
    qp1, _ = ctrl.assemble(obs)
    ctrl.deadlock.apply(qp1, params, obs.own_velocity, diag.V, obs)
    assert not ctrl.deadlock.deadlocked.any()  # no stall yet: anticipation alone
    return qp0, qp1, diag


def test_anticipation_is_cost_only_and_turns_right():
    """Anticipation (bias episodes off) changes only v_f, to the right of the goal direction, and
    only for agents with a neighbour ahead; with deadlock_anticipation = 0 nothing changes."""
    sc = load_scene(stress.symmetric_swap(4, radius=3.0, duration=1.0))
    params = fleet_params(sc)
    from ftcbf_mj.sensing import Sensor, neighbour_pairs

    # agents 0 and 1 head-on along x, 1.2 m apart; agent 2 far away (no neighbour); agent 3 behind 0
    pts = np.array([[0.6, 0.0], [-0.6, 0.0], [0.0, 2.9], [1.4, 0.0]])
    goal = np.array([[-3.0, 0.0], [3.0, 0.0], [0.0, -2.9], [-3.0, 0.05]])
    params.goal[:] = goal
    sensor = Sensor(params.sensing_radius, np.zeros(4), params.velocity_error, params.estimate_model,
                    params.velocity_filter, sc.control_dt, np.random.default_rng(0))
    obs = sensor.observe(pts, np.zeros((4, 2)), np.zeros(4), neighbour_pairs(pts, params.sensing_radius))
    qp0, qp1, diag = _anticipation_step(params, obs)
    for name in qp0.__dataclass_fields__:
        if name != "v_f":
            assert np.array_equal(getattr(qp0, name), getattr(qp1, name)), name
    dv = qp0.v_f - qp1.v_f  # the pull added (v_f enters the cost with a minus sign)
    # agent 0 heads -x, its right is +y; agent 1 heads +x, its right is -y: both pass on their right
    assert dv[0, 1] > 0 and abs(dv[0, 0]) < 1e-9 * dv[0, 1]
    assert dv[1, 1] < 0 and abs(dv[1, 0]) < 1e-9 * abs(dv[1, 1])
    assert np.all(dv[2] == 0)  # nobody sensed
    # agent 3's neighbour 0 is ahead of it; its pull rebuilt from the module's formula
    expect, w3 = _anticipation_pull(params, qp0, diag.V, pts, 3, 0)
    assert w3 > 0 and np.allclose(dv[3], expect, rtol=1e-9, atol=0)
    params.anticipation[:] = 0.0
    qp2, _ = FleetController(params).assemble(obs)
    FleetController(params).deadlock.apply(qp2, params, obs.own_velocity, diag.V, obs)
    assert np.array_equal(qp2.v_f, qp0.v_f)


@pytest.mark.filterwarnings("ignore:.*unreachable before T")  # a 1 s scene: only its rows are used
def test_rate_limited_anticipation_counts_only_moving_neighbours():
    """A differential drive turns right for a neighbour ahead that moves, and not for one that
    stands (parked at its goal, or stalled): the weight skips neighbours whose estimated speed is
    under 4 deadlock_speed; the pull it gives a moving one is rebuilt from the module's formula."""
    sc = load_scene(stress.symmetric_swap(2, radius=3.0, duration=1.0, robot="diffdrive"))
    params = fleet_params(sc)
    assert np.all(params.anticipation == 0.5) and np.allclose(params.anticipation_min_speed, 4 * 0.05)
    pts = np.array([[0.6, 0.0], [-0.6, 0.0]])
    params.goal[:] = np.array([[-3.0, 0.0], [3.0, 0.0]])

    def pull_on_0(speed_of_1: float) -> np.ndarray:
        obs = _obs(pts, np.zeros((2, 2)), [[0, 1], [1, 0]], est_vel=[[speed_of_1, 0.0], [0.0, 0.0]],
                   heading=[np.pi, 0.0])
        qp0, qp1, diag = _anticipation_step(params, obs)
        assert np.all(qp0.v_f[1] == qp1.v_f[1])  # agent 1's neighbour (agent 0) stands: no pull
        return qp0.v_f[0] - qp1.v_f[0], _anticipation_pull(params, qp0, diag.V, pts, 0, 1)[0]

    standing, _ = pull_on_0(0.19)  # just under 4 deadlock_speed = 0.2 m/s
    assert np.all(standing == 0)
    moving, expect = pull_on_0(0.21)
    assert np.linalg.norm(expect) > 0 and np.allclose(moving, expect, rtol=1e-9, atol=0)
    assert moving[1] > 0  # heading -x, its right is +y


def test_anticipation_skips_a_neighbour_beyond_the_goal():
    """Toward its goal an agent turns only for neighbours whose gap |x_i - x^_j| - D_ij is under its
    distance to go: one parked 1.25 m beyond a goal 0.15 m away is not in the way (it held holonomic
    robots off their goals in the liveness suite's intersections), the same one between the agent
    and a goal 3 m away is."""
    sc = load_scene(stress.symmetric_swap(2, radius=3.0, duration=1.0))
    params = fleet_params(sc)
    assert np.all(params.anticipation == 0.5) and np.all(params.anticipation_min_speed == 0)

    def pull_on_0(goal_y: float) -> np.ndarray:
        pts = np.array([[0.0, 0.0], [0.0, 1.4]])  # agent 1 ahead (north) of agent 0, 1.4 m away
        params.goal[:] = np.array([[0.0, goal_y], [0.0, 1.4]])
        obs = _obs(pts, np.zeros((2, 2)), [[0, 1], [1, 0]])
        qp0, qp1, diag = _anticipation_step(params, obs)
        gap = 1.4 - params.pair_reach(np.array([0]), np.array([1]))[0]
        g = qp0.A[0, CLF_ROW]
        togo = 2 * diag.V[0] / np.linalg.norm(g)
        return qp0.v_f[0] - qp1.v_f[0], gap, togo

    near, gap, togo = pull_on_0(0.25)  # goal 0.25 m ahead (0.15 m outside its disc), neighbour beyond it
    assert gap >= togo and np.all(near == 0)
    far, gap, togo = pull_on_0(3.0)
    assert gap < togo and far[0] > 0 and abs(far[1]) < 1e-9 * far[0]  # heading +y, its right is +x


def test_bias_episode_needs_a_neighbour_in_sight():
    """Progress rule: an agent stalled through a whole window starts an episode only with a
    neighbour in sight; the episode ends when nobody is sensed any more."""
    sc = load_scene(stress.symmetric_swap(2, radius=3.0, duration=1.0))
    params = fleet_params(sc)
    params.anticipation[:] = 0.0
    from ftcbf_mj.sensing import Sensor, neighbour_pairs

    sensor = Sensor(params.sensing_radius, np.zeros(2), params.velocity_error, params.estimate_model,
                    params.velocity_filter, sc.control_dt, np.random.default_rng(0))
    near = np.array([[0.5, 0.0], [-0.5, 0.0]])
    far = np.array([[0.5, 0.0], [-9.0, 0.0]])
    for pts, expect in ((near, True), (far, False)):
        ctrl = FleetController(params)
        obs = sensor.observe(pts, np.zeros((2, 2)), np.zeros(2), neighbour_pairs(pts, params.sensing_radius))
        win = int(round(params.stall_window[0] / params.control_dt))
        for _ in range(win + 2):  # standing still for more than a window
            qp, diag = ctrl.assemble(obs)
            ctrl.deadlock.apply(qp, params, obs.own_velocity, diag.V, obs)
        assert ctrl.deadlock.stalled[0]
        assert bool(ctrl.deadlock.deadlocked[0]) is expect
    # the near pair's episode ends as soon as nobody is in sight
    obs_far = sensor.observe(far, np.zeros((2, 2)), np.zeros(2), neighbour_pairs(far, params.sensing_radius))
    ctrl = FleetController(params)
    obs = sensor.observe(near, np.zeros((2, 2)), np.zeros(2), neighbour_pairs(near, params.sensing_radius))
    for _ in range(win + 2):
        qp, diag = ctrl.assemble(obs)
        ctrl.deadlock.apply(qp, params, obs.own_velocity, diag.V, obs)
    assert ctrl.deadlock.deadlocked[0]
    qp, diag = ctrl.assemble(obs_far)
    ctrl.deadlock.apply(qp, params, obs_far.own_velocity, diag.V, obs_far)
    assert not ctrl.deadlock.deadlocked[0]


@pytest.mark.parametrize("engine", ["ideal", "mujoco"])
@pytest.mark.parametrize("anticipation", [0.0, None])
def test_perfectly_symmetric_ten_robot_swap_finishes(engine, anticipation):
    res = run(stress.symmetric_swap(10, radius=10.0, eps=0.0, duration=8.0, anticipation=anticipation),
              engine=engine, recording=False)
    s = res.summary
    assert s["goals_reached"] == 10, s["arrival_time_s"]
    # Every detected deadlock was resolved.  Without anticipation the jam forms on MuJoCo and the
    # bias episodes end it; on the ideal engine floating-point round-off in the latest-velocity
    # estimates can break the symmetry first (docs/reliability.md, swap table), and with
    # anticipation the agents may pass before any jam, so detection is not asserted there.
    assert s["deadlocked_at_end"] == 0
    if engine == "mujoco" and anticipation == 0.0:
        assert s["deadlocks"] > 0
    assert s["events"]["deadlock"] == s["deadlocks"]
    assert s["min_pair_distance_m"] >= s["safety_distance_m"]
    assert s["collisions"] == 0
    assert not stress.check_result(res).problems


def test_symmetric_swap_without_the_bias_deadlocks():
    """The control experiment: the same swap with the mechanism off never finishes."""
    res = run(stress.symmetric_swap(4, radius=5.0, bias=0.0, duration=6.0), engine="ideal", recording=False)
    assert res.summary["goals_reached"] == 0 and res.summary["deadlocks"] == 0
    res = run(stress.symmetric_swap(4, radius=5.0, duration=6.0), engine="ideal", recording=False)
    assert res.summary["goals_reached"] == 4


def test_fleeing_agent_is_not_called_deadlocked():
    """Running away from an uncontrolled agent is fast motion away from the goal, not a stall."""
    res = run(ram_scene(), engine="ideal", recording=False)
    assert res.summary["deadlocks"] == 0


# --------------------------------------------------------------------------------------
# user barriers and goal sets (control/barriers.py) through the API
# --------------------------------------------------------------------------------------


def test_user_goal_set_and_nominal_velocity_enter_the_qp():
    scene = fm.load_scene({"duration": 3.0, "engine": "ideal",
                           "agents": [{"start": [0.0, 0.0], "goal": [5.0, 0.0]}]})
    # goal set: a vertical band 4 <= x <= 6 reached anywhere along it (V = (x-5)^2 - 1)
    band = fm.GoalSet(agent=0, value=lambda x: (x[:, 0] - 5.0) ** 2 - 1.0,
                      gradient=lambda x: np.stack([2 * (x[:, 0] - 5.0), 0 * x[:, 1]], axis=1))
    res = fm.run(scene, goal_sets=[band], nominal_velocity=np.array([[0.0, 2.0]]), recording=False)
    end = res.trajectory["point"][-1, 0]
    assert 3.99 <= end[0] <= 6.01
    assert end[1] > 0.5  # the nominal velocity pulled it along +y


@pytest.mark.parametrize("engine", ["ideal", "mujoco"])
def test_circular_obstacle_keeps_every_robot_out(engine, tmp_path):
    scene = fm.load_scene("""
name = "obstacle"
duration = 10.0
[controller]
fixed_time = 10.0
input_limit = 2.0
sensing_radius = 3.0
[[agents]]
start = [-3.0, 0.05]
goal = [3.0, 0.05]
[[agents]]
robot = "diffdrive"
start = [-3.0, -1.5, 0.0]
goal = [3.0, -1.2]
""")
    rock = fm.circle_obstacle("rock", [0.0, 0.0], 1.0)
    res = fm.run(scene, engine=engine, barriers=[rock], out_dir=tmp_path / engine, recording=engine == "mujoco")
    pts = res.trajectory["point"]
    dist = np.linalg.norm(pts - np.array([0.0, 0.0]), axis=2)
    assert dist.min() >= 1.0 - 1e-3, f"a controlled point entered the obstacle: {dist.min():.4f} m from its centre"
    fm.assert_arrives(res, before=10.0)
    if engine == "mujoco":
        from ftcbf_mj.recording import list_entities

        assert any("obstacle" in e for e in list_entities(tmp_path / engine / "recording.rrd"))


def test_estimator_clock_runs_through_steps_without_pairs():
    """The set-membership estimator is told every control period, also when no agent senses
    anyone: a pair seen, then unseen for 30 periods while the neighbour drives 3 m at 10 m/s,
    then seen again is consistent with the speed bound over 31 periods (forgotten or grown, no
    reset).  Before, the controller skipped the estimator on pair-less steps, its clock stood
    still, and the pair's set was grown by one period only: an empty intersection (a reset), or,
    moved by the last period's displacement only, a set that missed the neighbour by 0.17 m
    (paper_antipodal, MuJoCo, step 2)."""
    p = fleet_params(load_scene("scenes/paper_antipodal.toml"))
    ctrl = FleetController(p, "batched")
    assert ctrl.estimator is not None
    n = p.n
    x = np.zeros((n, 2))
    x[:, 0] = 100.0 * np.arange(n)  # far apart
    x[1] = [1.0, 0.0]
    v = np.zeros((n, 2))

    def obs(pairs: bool) -> Observations:
        i, j = (np.array([0]), np.array([1])) if pairs else (np.zeros(0, np.int64), np.zeros(0, np.int64))
        return Observations(own_position=x.copy(), own_velocity=v.copy(), own_heading=np.zeros(n), pair_i=i,
                            pair_j=j, est_position=x[j] + 0.1, est_velocity=v[j], est_velocity_recent=v[j])

    ctrl.estimate(obs(True))
    for _ in range(30):
        v[1] = [0.0, 10.0]
        x[1] += v[1] * p.control_dt
        ctrl.estimate(obs(False))
    seen, radius = ctrl.estimate(obs(True))
    assert ctrl.estimator.position_resets == 0
    assert np.linalg.norm(seen.est_position[0] - x[1]) <= radius[0] + 1e-9


@pytest.mark.parametrize("direction", [0.0, 1.0, 2.3])
def test_safe_set_row_of_a_rate_limited_robot_lets_it_brake_before_the_boundary(direction):
    """A differential drive 2 % inside its ellipse (paper_antipodal_diffdrive): the safe-set row
    at its most relaxed slack allows an outward speed along grad h of at most s_brake(d, a_b), d
    the true distance to the ellipse (rebuilt here by sampling the boundary), so the robot can
    stop before it.  Before, the row allowed slack_max |h| / |grad h| (12.5 m/s at 0.25 m from the
    boundary, against s_brake = 0.81 m/s), and a robot pushed toward its boundary at the speed cap left its safe
    set (agent 4, 15 s, once the estimates stopped jittering)."""
    sc = load_scene("scenes/paper_antipodal_diffdrive.toml")
    p = fleet_params(sc)
    ctrl = FleetController(p, "batched")
    i = 0
    c, Q = p.ellipse_center[i], p.ellipse_Q[i]
    u = np.array([np.cos(direction), np.sin(direction)])
    x = np.zeros((p.n, 2))
    x[:, 0] = 100.0 * np.arange(p.n)  # the others far away
    x[i] = c + 0.98 * u / np.sqrt(u @ Q @ u)
    obs = Observations(own_position=x, own_velocity=np.zeros((p.n, 2)), own_heading=np.zeros(p.n),
                       pair_i=np.zeros(0, np.int64), pair_j=np.zeros(0, np.int64), est_position=np.zeros((0, 2)),
                       est_velocity=np.zeros((0, 2)), est_velocity_recent=np.zeros((0, 2)))
    qp, _ = ctrl.assemble(obs)
    k = p.safe_base
    assert qp.kind[i, k] == ROW_SAFE_SET and qp.c[i, k] < 0
    outward = (qp.b[i, k] - qp.c[i, k] * qp.slack_hi[i, k]) / np.linalg.norm(qp.A[i, k])
    w, R = np.linalg.eigh(Q)
    th = np.linspace(0, 2 * np.pi, 200001)
    boundary = c + (R @ (np.stack([np.cos(th), np.sin(th)]) / np.sqrt(w)[:, None])).T
    d = np.min(np.linalg.norm(boundary - x[i], axis=1))
    a, dt = p.brake_accel[i], p.control_dt
    s_brake = float(np.roots([1.0 / (2.0 * a), dt, -d]).real.max())  # s dt + s^2 / (2 a) = d
    assert 0 < outward <= s_brake + 1e-9, (outward, s_brake, d)


def test_bias_episode_that_carries_its_agent_away_ends_and_flips_side():
    """An episode ends when its agent has got 0.4 R_s farther from its goal than when the episode
    began (pushed along by the neighbour it was turning for), and the next episode pulls to the other
    side; an agent that stays where it is keeps its episode and its side."""
    sc = load_scene(stress.symmetric_swap(2, radius=3.0, duration=1.0))
    params = fleet_params(sc)
    params.anticipation[:] = 0.0
    params.goal[:] = np.array([[-3.0, 0.0], [3.0, 0.0]])  # agent 0 heads -x: its right is +y
    win = int(round(params.stall_window[0] / params.control_dt))
    carry = 0.4 * params.sensing_radius[0]

    def episode(shift_per_step: float, steps: int):
        ctrl = FleetController(params)
        sides, flags, pulls = [], [], []
        for k in range(win + 2 + steps):
            x0 = 0.5 + shift_per_step * max(k - (win + 2), 0)  # agent 0 pushed away from its goal (+x)
            pts = np.array([[x0, 0.0], [x0 - 1.0, 0.0]])
            obs = _obs(pts, np.zeros((2, 2)), [[0, 1], [1, 0]])
            qp, diag = ctrl.assemble(obs)
            v_f0 = qp.v_f.copy()
            ctrl.deadlock.apply(qp, params, obs.own_velocity, diag.V, obs)
            flags.append(bool(ctrl.deadlock.deadlocked[0]))
            sides.append(float(ctrl.deadlock.side[0]))
            pulls.append((v_f0 - qp.v_f)[0].copy())
        return flags, sides, pulls

    flags, sides, pulls = episode(0.0, 3 * win)  # stays put: one episode throughout, right-hand
    assert all(flags[win + 2:]) and set(sides) == {1.0}
    assert all(p[1] > 0 for p, f in zip(pulls, flags) if f)  # heading -x, its right is +y

    step = 0.01
    flags, sides, pulls = episode(step, 4 * win)
    r = params.goal_radius[0]
    d = 3.5 + step * np.maximum(np.arange(len(flags)) - (win + 2), 0)  # agent 0's distance to its goal
    togo = d - r * r / d  # 2 V / |grad V| for V = d^2 - r^2
    start = flags.index(True)
    end = start + flags[start:].index(False)
    expect = start + int(np.argmax(togo[start:] - togo[start] > carry))
    assert end == expect  # the episode ended the step it passed 0.4 R_s
    assert sides[end] == -1.0
    again = end + flags[end:].index(True)
    assert again - end >= win  # the next episode waits a window, then pulls left (-y)
    assert pulls[again][1] < 0


def test_bias_episode_that_sweeps_its_agent_sideways_ends_on_the_excursion_and_flips_side():
    """An agent that moves in its episode, but across its goal direction (swept along a roundabout of
    others), ends the episode once its path since the episode began exceeds 0.6 R_s, and the next
    episode pulls to the other side; its distance to go barely grows, so the 0.4 R_s carried rule
    alone would have kept the episode on."""
    sc = load_scene(stress.symmetric_swap(2, radius=3.0, duration=1.0))
    params = fleet_params(sc)
    params.anticipation[:] = 0.0
    params.goal[:] = np.array([[-3.0, 0.0], [3.0, 0.0]])  # agent 0 heads -x: its right is +y
    win = int(round(params.stall_window[0] / params.control_dt))
    dt, speed = params.control_dt, 0.5
    ctrl = FleetController(params)
    flags, sides, paths = [], [], []
    for k in range(win + 2 + 4 * win):
        moving = k >= win + 2
        y = speed * dt * max(k - (win + 2), 0)  # swept toward +y, across its goal direction
        pts = np.array([[0.5, y], [-0.5, y]])  # the neighbour in front moves along with it
        vel = np.array([[0.0, speed if moving else 0.0], [0.0, 0.0]])
        obs = _obs(pts, vel, [[0, 1], [1, 0]])
        qp, diag = ctrl.assemble(obs)
        ctrl.deadlock.apply(qp, params, obs.own_velocity, diag.V, obs)
        flags.append(bool(ctrl.deadlock.deadlocked[0]))
        sides.append(float(ctrl.deadlock.side[0]))
        paths.append(y)
    start = flags.index(True)
    end = start + flags[start:].index(False)
    travelled = paths[end] - paths[start]  # the path the episode counted, rebuilt from the positions
    assert abs(travelled - 0.6 * params.sensing_radius[0]) <= speed * dt + 1e-9, (travelled, start, end)
    d = np.hypot(3.5, np.array(paths))
    togo = d - params.goal_radius[0] ** 2 / d
    assert togo[end] - togo[start] < 0.4 * params.sensing_radius[0]  # not the carried rule's end
    assert sides[end] == -1.0
