"""The stop-plan guard (control/stop_plan.py): the closed-form plans against the ideal engine's own arcs,
every plan step inside the rate box, the tail property the invariant rests on, and the guard's choice."""

import numpy as np

import pytest

from ftcbf_mj.control.stop_plan import (
    BRAKE,
    STRAIGHTEN,
    guard_commands,
    plan_depth,
    plan_points,
    plan_speeds,
    stop_step,
)
from ftcbf_mj.engines.ideal import IdealEngine
from ftcbf_mj.obstacles import Box, ObstacleSet, signed_distance
from ftcbf_mj.robots import default_params, point_velocity_to_unicycle, unicycle_to_point_velocity, unicycle_to_wheels

DT = 0.01
DD = default_params("diffdrive")
L, B, RW = DD.lookahead, DD.track_width, DD.wheel_radius
A = 2.5  # m/s^2 rim acceleration limit (the default)


def random_commands(rng, m):
    """m (v, w) pairs within the wheel limits, some nearly straight, some spinning in place."""
    rim = rng.uniform(-2.0, 2.0, (m, 2))
    rim[: m // 4, 1] = rim[: m // 4, 0] + rng.normal(0, 1e-7, m // 4)  # straight
    rim[m // 4 : m // 2, 1] = -rim[m // 4 : m // 2, 0]  # in place
    v = 0.5 * (rim[:, 0] + rim[:, 1])
    w = (rim[:, 1] - rim[:, 0]) / B
    return v, w


@pytest.mark.parametrize("plan", [BRAKE, STRAIGHTEN])
def test_plan_points_are_the_ideal_engines_arcs(plan):
    rng = np.random.default_rng(3)
    m = 40
    v, w = random_commands(rng, m)
    starts = np.column_stack([rng.uniform(-3, 3, (m, 2)), rng.uniform(-np.pi, np.pi, m)])
    point = starts[:, :2] + L * np.column_stack([np.cos(starts[:, 2]), np.sin(starts[:, 2])])
    ones = np.ones(m)
    pts = plan_points(point, starts[:, 2], v, w, plan, L * ones, B * ones, A * ones, DT)
    # rebuild: the engine integrates every period's (v_k, w_k), mapped through the point at its heading
    eng = IdealEngine([DD] * m, starts, DT)
    vk, wk = plan_speeds(v, w, plan, B * ones, A * ones, DT, pts.shape[1] - 1)
    for k in range(pts.shape[1]):
        eng.apply(unicycle_to_point_velocity(vk[:, k], wk[:, k], eng.headings(), L * ones))
        eng.advance()
        q = eng.centres() + L * np.column_stack([np.cos(eng.headings()), np.sin(eng.headings())])
        np.testing.assert_allclose(pts[:, k], q, atol=1e-9)
    assert np.all(vk[:, -1] == 0.0) and np.all(wk[:, -1] == 0.0)  # every plan has stopped by its last period


@pytest.mark.parametrize("plan", [BRAKE, STRAIGHTEN])
def test_every_plan_step_is_inside_the_rate_box(plan):
    rng = np.random.default_rng(4)
    m = 60
    v, w = random_commands(rng, m)
    vk, wk = plan_speeds(v, w, plan, np.full(m, B), np.full(m, A), DT, 170)
    rim = unicycle_to_wheels(vk, wk, RW, B) * RW  # (m, 171, 2) rim speeds, m/s
    step = np.abs(np.diff(rim, axis=1))
    assert step.max() <= A * DT * (1 + 1e-12)
    moving = np.max(np.abs(rim[:, 1:]), axis=2) > 0  # periods that do not yet end at rest
    assert np.allclose(np.max(step, axis=2)[moving], A * DT)  # a wheel brakes at the limit until the stop
    assert np.all(rim[:, -1] == 0.0)
    if plan == STRAIGHTEN:  # it stops turning first: w_k reaches 0 before v_k moves
        for i in range(m):
            turning = np.flatnonzero(wk[i] != 0.0)
            if len(turning) and turning[-1] + 1 < wk.shape[1]:
                assert np.all(vk[i, : turning[-1]] == v[i])


@pytest.mark.parametrize("plan", [BRAKE, STRAIGHTEN])
def test_a_stop_step_leaves_the_rest_of_the_same_plan(plan):
    """The tail property (I) rests on: after one stop step the new plan's points are the old plan's
    points from k = 1 on, so the new plan goes no deeper than the old one."""
    rng = np.random.default_rng(5)
    m = 30
    v, w = random_commands(rng, m)
    th = rng.uniform(-np.pi, np.pi, m)
    x = rng.uniform(-1, 1, (m, 2))
    lm, bm, am = np.full(m, L), np.full(m, B), np.full(m, A)
    old = plan_points(x, th, v, w, plan, lm, bm, am, DT)
    # the command v, w ran one period: now at old[:, 0] with heading th + w dt; the stop step from there
    vs, ws = stop_step(v, w, plan, bm, am, DT)
    new = plan_points(old[:, 0], th + w * DT, vs, ws, plan, lm, bm, am, DT)
    n = new.shape[1]
    np.testing.assert_allclose(new, old[:, 1 : n + 1], atol=1e-9)
    np.testing.assert_allclose(old[:, n + 1 :], old[:, -1:].repeat(old.shape[1] - n - 1, axis=1), atol=1e-12)
    S = ObstacleSet.of([Box((0.0, 0.0), (1.0, 1.0))])
    R = np.full(m, 0.33)
    d_old = plan_depth(x, th, v, w, plan, lm, bm, am, DT, R, S)
    d_new = plan_depth(old[:, 0], th + w * DT, vs, ws, plan, lm, bm, am, DT, R, S)
    assert np.all(d_new <= d_old + 1e-9)


def test_the_guard_keeps_a_clear_command_and_brakes_one_whose_plans_enter_the_wall():
    wall = ObstacleSet.of([Box((3.0, 2.0), (30.0, 1.0))])  # its face at y = 1.5
    R = 0.2 + L + 0.03
    y = 1.5 - R - 0.05  # 0.05 m from the inflated face
    th = np.array([0.0, 0.0, 0.0])
    x = np.array([[0.0, y], [3.0, y], [6.0, y]])
    u_prev = np.array([[1.5, 0.0], [1.5, 0.0], [1.5, 0.0]])  # the command in force: straight on at 1.5 m/s
    # agent 0 keeps straight on (clear); agent 1 turns toward the wall at 1 rad/s: braking at that curvature
    # climbs ~ kappa s^2 / 2 = 0.09 m into the inflated face, but straightening first (0.02 rad more) is
    # clear; agent 2 turns at 6 rad/s: straightening takes 0.04 s and 0.12 rad, 0.06 m of climb: neither clears
    v = np.array([1.5, 1.5, 1.5])
    w = np.array([0.0, 1.0, 6.0])
    ones = np.ones(3)
    cmd = unicycle_to_point_velocity(v, w, th, L * ones)
    args = (L * ones, B * ones, A * ones, DT, R * ones, wall)
    depth = {q: plan_depth(x, th, v, w, q, *args) for q in (BRAKE, STRAIGHTEN)}
    assert depth[BRAKE][0] <= 0 and depth[BRAKE][1] > 0 and depth[STRAIGHTEN][1] <= 0
    assert depth[BRAKE][2] > 0 and depth[STRAIGHTEN][2] > 0
    cap = np.full(3, 2.0)  # rim speed limit, m/s
    out, replaced, plan = guard_commands(x, th, cmd, u_prev, th.copy(), np.array([BRAKE] * 3), L * ones, B * ones,
                                         A * ones, cap, DT, R * ones, wall)
    assert list(replaced) == [False, False, True]
    assert list(plan[:2]) == [BRAKE, STRAIGHTEN]
    np.testing.assert_array_equal(out[:2], cmd[:2])  # bitwise kept
    # agent 2: a command whose recorded plan is clear, and
    # at least as near the QP's command as the straight brake's next step (1.5 - a dt, 0)
    v2, w2 = point_velocity_to_unicycle(out[2:], th[2:], np.array([L]))
    one = tuple(a[2:] if isinstance(a, np.ndarray) else a for a in args)
    assert plan_depth(x[2:], th[2:], v2, w2, plan[2], *one)[0] <= 0.0
    brake_step = unicycle_to_point_velocity(np.array([1.5 - A * DT]), np.zeros(1), th[2:], np.array([L]))
    assert np.linalg.norm(out[2] - cmd[2]) <= np.linalg.norm(brake_step[0] - cmd[2]) + 1e-12
    assert np.linalg.norm(out[2] - brake_step[0]) > 1e-3  # not the brake itself: the grid has a nearer one
    assert signed_distance(x, wall).min() >= R  # all three start outside the inflated wall


def test_a_robot_at_rest_on_its_inflated_boundary_is_not_held_there():
    """The livelock the options prevent: the point 0.2 mm inside its inflated face (where the QP's first-order
    rows let a turning point drift), at rest, and a QP command that slides along the face while turning, so
    that its plan drifts further in: the guard moves the robot (a little outward), it does not hold it at rest."""
    wall = ObstacleSet.of([Box((0.0, 2.0), (30.0, 1.0))])
    R = 0.2 + L + 0.03
    h0 = 2e-4
    x = np.array([[0.0, 1.5 - R + h0]])
    th = np.array([-np.pi / 2 - 0.3])  # facing away from the wall, turned a little
    cmd = np.array([[-0.01, 0.0]])  # along the face: v and w both nonzero at this heading, inside the rate box
    one = np.ones(1)
    v, w = point_velocity_to_unicycle(cmd, th, L * one)
    assert abs(w[0]) > 0.01 and np.all(np.abs(unicycle_to_wheels(v, w, RW, B) * RW) <= A * DT)
    args = (L * one, B * one, A * one, DT, R * one, wall)
    assert min(plan_depth(x, th, v, w, q, *args)[0] for q in (BRAKE, STRAIGHTEN)) > h0
    out, replaced, plan = guard_commands(x, th, cmd, np.zeros((1, 2)), th.copy(), np.array([BRAKE]), L * one,
                                         B * one, A * one, 2.0 * one, DT, R * one, wall)
    assert replaced[0] and np.linalg.norm(out[0]) > 1e-3
    v2, w2 = point_velocity_to_unicycle(out, th, L * one)
    assert plan_depth(x, th, v2, w2, plan[0], *args)[0] <= h0
