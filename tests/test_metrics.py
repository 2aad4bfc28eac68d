"""metrics.py: distances, covered and uncovered minima, overlaps, debounced contacts, the fixed-time
certificate and the per-step safety monitor, each against an all-pairs computation or a hand case."""

from __future__ import annotations

import numpy as np
import pytest

from ftcbf_mj.metrics import (
    ContactCounter,
    SafetyMonitor,
    covered_min_distance,
    fixed_time_certificate,
    nearest_distances,
    overlap_pairs,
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


def test_fixed_time_certificate_hand_cases():
    t = np.arange(10) * 0.1
    delta1 = np.zeros((10, 5))
    delta1[:3, 1] = 1.0  # delta_1 > 0 until t = 0.3
    delta1[6, 3] = 1.0  # delta_1 > 0 on the step just before arrival
    arrival = np.array([t[5], t[8], np.inf, t[7], t[0]])
    T = np.array([1.0, 0.4, 1.0, 1.0, 1.0])
    cert = fixed_time_certificate(t, delta1, arrival, T)
    assert cert[0] == {"t0_s": 0.0, "arrival_s": t[5], "holds": True}
    assert cert[1] == {"t0_s": t[3], "arrival_s": t[8], "holds": False}  # 0.8 > 0.3 + 0.4
    assert cert[2] == {"t0_s": None, "arrival_s": None, "holds": False}  # never arrived
    assert cert[3] == {"t0_s": None, "arrival_s": t[7], "holds": False}
    assert cert[4] == {"t0_s": 0.0, "arrival_s": 0.0, "holds": True}  # in the goal from the start
    T[1] = 0.5
    assert fixed_time_certificate(t, delta1, arrival, T)[1]["holds"]  # 0.8 <= 0.3 + 0.5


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
