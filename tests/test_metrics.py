"""metrics.py's fixed-time and motion figures, on arrays whose answers are known by construction."""

from __future__ import annotations

import math

import numpy as np
import pytest

from ftcbf_mj.control import sets
from ftcbf_mj.metrics import (clf_reach_radius, fixed_time_consistency, path_lengths, reversal_fraction,
                              theorem2_iii)


@pytest.mark.parametrize("speed", [1.0, 10.0, 14.142])
def test_r_star_is_the_closed_form_for_mu_2_and_a_point_goal(speed):
    g = sets.fixed_time_gains(5.0, 2.0)
    r = clf_reach_radius(g.a1, g.a2, g.g1, g.g2, 0.0, speed)
    assert r == pytest.approx(math.sqrt((2 * speed - g.a2) / g.a1), rel=1e-9)


@pytest.mark.parametrize("mu, T, r_goal, speed", [(1.5, 5.0, 0.1, 10.0), (3.0, 2.0, 0.3, 4.0), (10.0, 20.0, 0.0, 2.0)])
def test_r_star_is_where_row_11c_with_delta1_0_stops_being_feasible(mu, T, r_goal, speed):
    """Just inside r* the best input (full speed toward the goal) satisfies (11c) with delta_1 = 0;
    just outside nothing does."""
    g = sets.fixed_time_gains(T, mu)
    r = clf_reach_radius(g.a1, g.a2, g.g1, g.g2, r_goal, speed)
    for d, feasible in ((r * (1 - 1e-6), True), (r * (1 + 1e-6), False)):
        x, goal = np.array([[d, 0.0]]), np.zeros((1, 2))
        V = sets.goal_value(x, goal, np.array([r_goal]))
        grad = sets.goal_gradient(x, goal)[0]
        best = grad @ (-speed * grad / np.linalg.norm(grad))  # the least grad V . v at that speed
        rhs = -sets.fixed_time_decay(V, g)[0]
        assert (best <= rhs) == feasible, (d, best, rhs)


def test_r_star_edge_cases():
    g = sets.fixed_time_gains(5.0, 2.0)
    assert clf_reach_radius(g.a1, g.a2, g.g1, g.g2, 0.0, math.inf) == math.inf
    assert clf_reach_radius(g.a1, g.a2, g.g1, g.g2, 0.0, 0.1) == 0.0  # 2 s < a_2: nowhere


def _t(n, dt=0.1):
    return np.arange(n) * dt


def test_consistency_and_theorem_2_iii_tell_different_things():
    t = _t(60)  # 6 s, T = 5 s
    d1 = np.zeros((60, 2))
    d1[:20, 0] = 1.0  # agent 0: delta_1 > 0 until t = 1.9, arrives at 3.0
    d1[:, 1] = -1.0  # agent 1: delta_1 <= 0 throughout, arrives at 2.0
    arrival = np.array([3.0, 2.0])
    T = np.array([5.0, 5.0])
    cons = fixed_time_consistency(t, d1, arrival, T)
    assert cons[0] == {"t0_s": pytest.approx(2.0), "arrival_s": 3.0, "holds": True}
    assert cons[1]["t0_s"] == 0.0 and cons[1]["holds"]
    V = np.ones((60, 2))
    thm = theorem2_iii(t, d1, V, np.zeros(2), T, np.array([5.5, 5.5]), cons)
    assert not thm[0]["held_on_0_T"] and thm[1]["held_on_0_T"]
    assert thm[0]["delta1_nonpositive_from_s"] == pytest.approx(2.0)
    assert thm[0]["r_star_m"] == 5.5 and thm[0]["distance_at_that_time_m"] == pytest.approx(1.0)
    # a consistency failure: delta_1 <= 0 from t_0 = 2, but arrival after t_0 + T
    late = fixed_time_consistency(t, d1, np.array([7.5, math.inf]), T)
    assert late[0]["holds"] is False and late[1] == {"t0_s": None, "arrival_s": None, "holds": False}
    # delta_1 > 0 just before arrival: no t_0
    d1[25:30, 0] = 1.0
    assert fixed_time_consistency(t, d1, np.array([3.0, 2.0]), T)[0]["t0_s"] is None


def test_theorem_2_iii_looks_at_every_step_up_to_T():
    t = _t(60)
    d1 = -np.ones((60, 1))
    d1[50, 0] = 0.5  # t = 5.0 = T: inside [0, T]
    cons = fixed_time_consistency(t, d1, np.array([2.0]), np.array([5.0]))
    assert not theorem2_iii(t, d1, np.ones((60, 1)), np.zeros(1), np.array([5.0]), np.ones(1), cons)[0]["held_on_0_T"]
    d1[50, 0] = -1.0
    d1[51, 0] = 0.5  # t = 5.1 > T: outside
    assert theorem2_iii(t, d1, np.ones((60, 1)), np.zeros(1), np.array([5.0]), np.ones(1), cons)[0]["held_on_0_T"]


def test_resampling_removes_zig_zag_but_not_a_detour():
    t = _t(101, 0.01)  # 1 s at 10 ms
    straight = np.stack([np.linspace(0, 10, 101), np.zeros(101)], axis=1)
    zig = straight.copy()
    zig[1::2, 1] = 0.2  # 0.2 m sideways every other step
    detour = np.stack([np.linspace(0, 10, 101), 3 * np.sin(np.linspace(0, np.pi, 101))], axis=1)
    pos = np.stack([straight, zig, detour], axis=1)
    raw, coarse = path_lengths(pos, t, 0.1)
    assert raw[0] == pytest.approx(10.0) and coarse[0] == pytest.approx(10.0)
    assert raw[1] > 21.0 and coarse[1] == pytest.approx(10.0)  # chatter: gone when resampled
    assert raw[2] > 11.5 and coarse[2] == pytest.approx(raw[2], rel=0.01)  # detour: kept


def test_reversal_fraction_counts_steps_before_arrival_only():
    t = _t(11)
    cmd = np.zeros((11, 2, 2))
    cmd[:, 0, 0] = [1, -1] * 5 + [1]  # agent 0 reverses at every step
    cmd[:, 1, 0] = 1.0  # agent 1 never
    assert reversal_fraction(cmd, t, np.array([np.inf, np.inf])) == pytest.approx(0.5)
    cmd[6:, 1, 0] = [-1, 1, -1, 1, -1]  # after agent 1's arrival at 0.55 s: not counted
    assert reversal_fraction(cmd, t, np.array([np.inf, 0.55])) == pytest.approx(10 / 15)
