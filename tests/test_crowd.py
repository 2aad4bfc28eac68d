"""The crowded circle swap warning (ftcbf_mj.scene.arrival): detection, the ring plan's time, the advice."""

from __future__ import annotations

import math
import re
import warnings

import numpy as np
import pytest

from ftcbf_mj.api import run
from ftcbf_mj.scene import build_scene
from ftcbf_mj.scene.arrival import CROWD_EXTRA_S, CROWD_MARGIN, MIN_CROWD, advised_fixed_time, circle_swaps, crowd_plans
from ftcbf_mj.scene.checks import SceneWarning, agent_limits


def _ring(n: int, radius: float, centre=(0.0, 0.0), turn: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
    a = turn + 2 * np.pi * np.arange(n) / n
    s = np.c_[centre[0] + radius * np.cos(a), centre[1] + radius * np.sin(a)]
    return s, 2 * np.asarray(centre) - s


def _swaps(starts: np.ndarray, goals: np.ndarray, tol: float = 0.35) -> list:
    n = len(starts)
    return circle_swaps(starts, goals, np.full(n, tol), np.ones(n, dtype=bool))


def test_circle_swaps_finds_each_circle_and_nothing_else():
    s1, g1 = _ring(10, 4.0)
    s2, g2 = _ring(8, 3.0, centre=(20.0, 5.0), turn=0.3)
    s3, g3 = _ring(MIN_CROWD - 1, 3.0, centre=(-20.0, 0.0))  # too few for a crowd
    s4 = np.c_[np.arange(10.0), np.full(10, 40.0)]  # ten robots in a row, each driving 5 m up: no common centre
    g4 = s4 + [0.0, 5.0]
    found = _swaps(np.r_[s1, s2, s3, s4], np.r_[g1, g2, g3, g4])
    assert [sorted(sw.agents.tolist()) for sw in found] == [list(range(10)), list(range(10, 18))]
    assert found[0].radius == pytest.approx(4.0) and found[1].radius == pytest.approx(3.0)
    np.testing.assert_allclose(found[1].centre, [20.0, 5.0], atol=1e-12)


def test_circle_swaps_needs_antipodes_on_one_circle():
    s, g = _ring(12, 4.0)
    g_rot = np.roll(g, 1, axis=0)  # each goal one place round from the antipode: midpoints off the centre
    assert not _swaps(s, g_rot)
    r = np.where(np.arange(12) % 2 == 0, 4.0, 1.5)  # starts on two radii: not one circle
    a = 2 * np.pi * np.arange(12) / 12
    s2 = np.c_[r * np.cos(a), r * np.sin(a)]
    assert all(sw.agents.size < 12 for sw in _swaps(s2, -s2))


def _drive_circle(n: int, radius: float, T: float, sensing_radius: float = 1.5) -> dict:
    return {"name": "crowd", "duration": T + 5.0, "engine": "mujoco",
            "controller": {"fixed_time": T, "sensing_radius": sensing_radius},
            "fleet": {"layout": "antipodal", "count": n, "radius": radius, "robot": "diffdrive"}}


def _crowd_warnings(data: dict) -> list[str]:
    with warnings.catch_warnings(record=True) as w:
        warnings.simplefilter("always")
        build_scene(data)
    return [str(x.message) for x in w if issubclass(x.category, SceneWarning) and "swap across" in str(x.message)]


def test_ring_plan_time_rebuilt_by_hand():
    sc = build_scene(_drive_circle(12, 3.0, 30.0))
    (plan,) = crowd_plans(sc)
    sw, t_ring, v = plan.swap, plan.ring_s, plan.speed
    a = sc.agents[0]
    rb = a.robot
    cap = agent_limits(a, sc.control_dt)[1]
    v_hand = min(rb.wheel_radius * rb.max_wheel_speed, cap / max(1.0, 2 * rb.lookahead / rb.track_width))
    a_hand = a.controller.diffdrive_accel_limit
    # the mean radius of the controlled points (a lookahead ahead of each start, facing the centre)
    r_hand = 3.0 - rb.lookahead
    assert sw.agents.size == 12 and sw.radius == pytest.approx(r_hand, abs=0.02)
    assert v == pytest.approx(v_hand, rel=1e-12)
    assert t_ring == pytest.approx(math.pi * sw.radius / v_hand + v_hand / (2 * a_hand) + 0.2, rel=1e-12)
    # straight through the centre: the straight line's time, then one robot per D / v after another
    D = a.controller.safety_distance + 2 * a.controller.measurement_error
    d = 6.0 - rb.lookahead - a.controller.goal_radius  # from the start's controlled point to the goal
    t_line = d / v_hand + v_hand / (2 * a_hand)
    assert plan.straight_s == pytest.approx(t_line + 11 * D / v_hand, rel=1e-6)


def test_crowded_circle_warns_below_the_ring_plan_and_names_the_fix():
    sc = build_scene(_drive_circle(12, 3.0, 30.0))
    t_ring = crowd_plans(sc)[0].ring_s
    assert crowd_plans(sc)[0].straight_s > t_ring  # 12 drives: the ring is the faster of the two
    msgs = _crowd_warnings(_drive_circle(12, 3.0, math.floor(t_ring * 10) / 10 - 0.1))
    assert len(msgs) == 1, msgs
    m = msgs[0]
    assert "controller.fixed_time: 12 agents swap across one centre (0, 0)" in m, m
    advised = float(re.search(r"raise fixed_time to >= ([0-9.]+) s", m).group(1))
    assert advised == advised_fixed_time(t_ring) == pytest.approx(
        math.ceil(max(CROWD_MARGIN * t_ring, t_ring + CROWD_EXTRA_S) * 10) / 10)
    assert "or raise sensing_radius (the automatic speed cap sets the ring's speed)" in m, m
    assert not _crowd_warnings(_drive_circle(12, 3.0, t_ring + 0.1))
    assert not _crowd_warnings(_drive_circle(MIN_CROWD - 1, 3.0, t_ring - 0.1))  # too few for a crowd


def test_no_crowd_warning_when_straight_lines_can_make_T():
    # 8 drives on a wide circle with a large sensing radius: straight through the centre is the shorter crowd time
    data = _drive_circle(8, 6.0, 30.0, sensing_radius=4.0)
    plan = crowd_plans(build_scene(data))[0]
    assert plan.straight_s < plan.ring_s
    T = 0.5 * (plan.straight_s + plan.ring_s)  # below the ring, above the straight lines
    assert not _crowd_warnings(_drive_circle(8, 6.0, T, sensing_radius=4.0))
    assert _crowd_warnings(_drive_circle(8, 6.0, plan.straight_s - 0.2, sensing_radius=4.0))


def test_unreachable_goal_warning_replaces_the_crowd_warning():
    # T below the straight line's time: the unreachable-goal warning says it; the crowd one would repeat it
    with warnings.catch_warnings(record=True) as w:
        warnings.simplefilter("always")
        build_scene(_drive_circle(12, 3.0, 3.0))
    msgs = [str(x.message) for x in w]
    assert any("unreachable before T = 3 s" in m for m in msgs) and not any("swap across" in m for m in msgs)


@pytest.mark.liveness
def test_thirty_drives_below_the_ring_plan_are_late_and_arrive_with_the_advised_T():
    """A new user's circle of 30 drives at the default sensing radius (docs/liveness.md, section 21)."""
    warned = _drive_circle(30, 6.0, 22.6)
    assert _crowd_warnings(warned)
    late = run(warned, recording=False)
    assert late.summary["arrived_by_fixed_time"] < 30
    T = float(re.search(r"raise fixed_time to >= ([0-9.]+) s", _crowd_warnings(warned)[0]).group(1))
    advised = _drive_circle(30, 6.0, T)
    assert not _crowd_warnings(advised)
    res = run(advised, recording=False)
    assert res.summary["arrived_by_fixed_time"] == 30
    assert res.summary["min_pair_distance_m"] > 0.5 and res.summary["collisions"] == 0
