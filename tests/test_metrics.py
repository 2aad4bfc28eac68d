"""metrics.py: distances, covered and uncovered minima, overlaps, debounced contacts, the fixed-time
consistency check, Theorem 2 (iii)'s condition and r*, path lengths and reversals, and the per-step
safety monitor, each against an all-pairs computation, a closed form or a hand case."""

from __future__ import annotations

import math

import numpy as np
import pytest

from ftcbf_mj.control import sets
from ftcbf_mj.metrics import (
    ContactCounter,
    SafetyMonitor,
    clf_reach_radius,
    covered_min_distance,
    fixed_time_consistency,
    nearest_distances,
    overlap_pairs,
    path_lengths,
    reversal_fraction,
    theorem2_iii,
)


def all_pair_distances(x: np.ndarray) -> np.ndarray:
    """(N, N) centre distances, inf on the diagonal."""
    d = np.linalg.norm(x[:, None, :] - x[None, :, :], axis=2)
    np.fill_diagonal(d, np.inf)
    return d


def test_nearest_distances_against_all_pairs():
    x = np.random.default_rng(0).uniform(-5, 5, (40, 2))
    np.testing.assert_allclose(nearest_distances(x), all_pair_distances(x).min(axis=1), rtol=1e-12)
    assert nearest_distances(x[:1]).tolist() == [np.inf]


def test_covered_minimum_is_over_pairs_with_an_avoider():
    rng = np.random.default_rng(1)
    x = rng.uniform(-5, 5, (30, 2))
    avoids = rng.uniform(size=30) < 0.5
    d = all_pair_distances(x)
    either = avoids[:, None] | avoids[None, :]
    cov, unc = covered_min_distance(x, avoids)
    assert cov == pytest.approx(d[either].min(), rel=1e-12)
    assert unc == pytest.approx(d[~either].min(), rel=1e-12)
    assert covered_min_distance(x, np.ones(30, dtype=bool))[1] == np.inf  # no pair of two non-avoiders
    assert covered_min_distance(x, np.zeros(30, dtype=bool))[0] == np.inf


def test_overlap_pairs_against_all_pairs():
    rng = np.random.default_rng(2)
    x = rng.uniform(-3, 3, (50, 2))
    radii = rng.uniform(0.05, 0.4, 50)
    d = np.linalg.norm(x[:, None] - x[None], axis=2)
    want = sorted((i, j) for i in range(50) for j in range(i + 1, 50) if d[i, j] < radii[i] + radii[j])
    assert want, "the draw has no overlap: the test means little"
    assert sorted(map(tuple, overlap_pairs(x, radii).tolist())) == want


def test_contacts_are_debounced_per_pair():
    c = ContactCounter(debounce_steps=5)
    assert c.update(0, np.array([[2, 1]])) == [(1, 2)]
    assert c.update(3, np.array([[1, 2]])) == []  # the same event (3 <= 5 steps later)
    assert c.update(4, np.array([[0, 1]])) == [(0, 1)]  # another pair
    assert c.update(9, np.array([[1, 2]])) == [(1, 2)]  # 6 steps after it was last seen: a new event
    assert c.update(10, np.array([[2, 1]])) == []
    assert c.update(15, np.array([[1, 2]])) == []  # exactly debounce_steps later: still the same event
    assert c.events == 3


def test_fixed_time_consistency_hand_cases():
    t = np.arange(10) * 0.1
    delta1 = np.zeros((10, 5))
    delta1[:3, 1] = 1.0  # delta_1 > 0 until t = 0.3
    delta1[6, 3] = 1.0  # delta_1 > 0 on the step just before arrival
    arrival = np.array([t[5], t[8], np.inf, t[7], t[0]])
    T = np.array([1.0, 0.4, 1.0, 1.0, 1.0])
    cert = fixed_time_consistency(t, delta1, arrival, T)
    assert cert[0] == {"t0_s": 0.0, "arrival_s": t[5], "holds": True}
    assert cert[1] == {"t0_s": t[3], "arrival_s": t[8], "holds": False}  # 0.8 > 0.3 + 0.4
    assert cert[2] == {"t0_s": None, "arrival_s": None, "holds": False}  # never arrived
    assert cert[3] == {"t0_s": None, "arrival_s": t[7], "holds": False}
    assert cert[4] == {"t0_s": 0.0, "arrival_s": 0.0, "holds": True}  # in the goal from the start
    T[1] = 0.5
    assert fixed_time_consistency(t, delta1, arrival, T)[1]["holds"]  # 0.8 <= 0.3 + 0.5


def test_safety_monitor_sees_the_closest_substep_and_counts_contacts_by_coverage():
    avoids = np.array([True, False, False])
    mon = SafetyMonitor(np.full(3, 0.5), np.full(3, 0.1), avoids, check_radius=10.0, overlaps=False)
    centres = np.array([[0.0, 0.0], [2.0, 0.0], [2.0, 3.0]])
    sub = np.repeat(centres[None], 5, axis=0)
    sub[2, 1] = [0.3, 0.0]  # agent 1 passes 0.3 m from agent 0 between control steps (covered pair)
    sub[3, 2] = [2.0, 0.2]  # and 0.2 m from agent 2 (two non-avoiders: uncovered)
    seen = mon.observe(0, centres, sub, np.array([[1, 2]]))
    nn = all_pair_distances(centres).min(axis=1)
    np.testing.assert_allclose(seen.margin, nn - 0.5, rtol=1e-12)
    assert seen.min_distance == pytest.approx(nn.min(), rel=1e-12)
    assert mon.substep_min_covered == pytest.approx(0.3) and mon.substep_min_uncovered == pytest.approx(0.2)
    assert seen.new_contacts == [(1, 2)] and mon.contact_events == 1 and mon.contact_events_covered == 0
    mon.observe(1, centres, np.repeat(centres[None], 5, axis=0), np.array([[0, 1]]))
    assert mon.contact_events == 2 and mon.contact_events_covered == 1
    assert mon.pairs_seen == {(0, 1), (1, 2)}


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
