"""Detours (control/detour.py): an auto-routed agent stalled behind an obstacle re-plans from where it is.

The planned detours are checked against the wall geometry rebuilt here (axis-aligned boxes, their
distance computed in closed form), not with the router's own clearance test.
"""

from __future__ import annotations

import warnings

import numpy as np
import pytest

import ftcbf_mj as fm
from ftcbf_mj.control.detour import DetourState
from ftcbf_mj.inputs import fleet_params
from ftcbf_mj.scene import build_scene

# two walls 0.3 m thick leaving a 1.6 m door at y in (-0.8, 0.8), x in (-0.15, 0.15)
WALLS = [{"name": "wall_north", "box": {"center": [0.0, 2.4], "size": [0.3, 3.2], "angle": 0.0}},
         {"name": "wall_south", "box": {"center": [0.0, -2.4], "size": [0.3, 3.2], "angle": 0.0}}]
BOXES = [((-0.15, 0.8), (0.15, 4.0)), ((-0.15, -4.0), (0.15, -0.8))]  # (lo, hi) of each wall


def _box_distance(x: np.ndarray, lo, hi) -> np.ndarray:
    """Distance from points x (K, 2) to the axis-aligned box [lo, hi] (0 inside)."""
    d = np.maximum(np.maximum(np.asarray(lo) - x, x - np.asarray(hi)), 0.0)
    return np.linalg.norm(d, axis=1)


def _polyline_clearance(points: np.ndarray) -> float:
    """Least distance from the polyline through ``points`` to either wall, sampled every mm."""
    pts = []
    for a, b in zip(points[:-1], points[1:]):
        n = max(2, int(np.linalg.norm(b - a) / 1e-3))
        pts.append(a + np.linspace(0.0, 1.0, n)[:, None] * (b - a))
    s = np.concatenate(pts)
    return float(min(_box_distance(s, lo, hi).min() for lo, hi in BOXES))


def _params(routes=("auto", "auto", "straight")):
    goals = [[5.0, 2.0], [5.0, 2.0], [5.0, 2.0]]
    starts = [[-5.0, -2.0, 0.0], [-5.0, 0.0, 0.0], [-5.0, -3.0, 0.0]]
    sc = {"name": "detour", "duration": 1.0, "engine": "ideal",
          "controller": {"fixed_time": 20.0, "input_limit": 1.5},
          "workspace": {"box": {"lo": [-7.0, -4.0], "hi": [7.0, 4.0]}}, "obstacles": WALLS,
          "agents": [{"robot": "holonomic", "start": s, "goal": g, "route": r}
                     for s, g, r in zip(starts, goals, routes)]}
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return fleet_params(build_scene(sc))


def test_a_stalled_agent_behind_a_wall_gets_a_clear_detour_and_the_others_do_not():
    p = _params()
    d = DetourState(p)
    # agent 0 pressed to the wall's west face below the door; agent 1 in front of the door (clear
    # line to its goal); agent 2 as 0 but route = "straight"
    x = np.array([[-0.45, -2.5], [-1.0, 0.0], [-0.45, -2.6]])
    target = d.update(x, np.zeros(3, np.int64), p.goal, np.array([True, True, True]))
    assert d.replanned.tolist() == [True, False, False]
    assert d.active().tolist() == [True, False, False]
    way = d.points[0]
    assert 1 <= len(way) <= 3
    R = float(p.obstacle_inflation[0])
    # every leg after the first keeps the shortcut clearance R + 0.05; the first, leaving the wall
    # face, keeps the start's own clearance where that is less
    assert _polyline_clearance(np.vstack([way, p.goal[0]])) >= R + 0.05 - 1e-6
    own = float(_box_distance(x[:1], *BOXES[1])[0])
    assert _polyline_clearance(np.vstack([x[0], way[:1]])) >= min(R + 0.05, own) - 1e-6
    np.testing.assert_array_equal(target[0], way[0])
    np.testing.assert_array_equal(target[1:], p.goal[1:])
    assert way[0][1] > -0.8, "the detour must lead up to the door, not along the wall"


def test_not_stalled_or_in_sight_means_no_detour():
    p = _params()
    d = DetourState(p)
    x = np.array([[-0.45, -2.5], [-1.0, 0.0], [-0.45, -2.6]])
    target = d.update(x, np.zeros(3, np.int64), p.goal, np.zeros(3, bool))
    assert not d.replanned.any() and not d.active().any()
    np.testing.assert_array_equal(target, p.goal)


def test_a_line_that_passes_a_door_jamb_closely_is_not_blocked():
    """Stalled in front of the door, its line to the goal passing 0.01-0.12 m from the south jamb (under
    its inflation R = 0.2 m, but not through the wall): the obstacle rows slide it round the jamb, no
    detour; 0.1 m lower the line meets the wall and it gets one."""
    p = _params()
    R = float(p.obstacle_inflation[1])
    goal = p.goal[1]
    for y, blocked in ((-1.1, False), (-1.25, False), (-1.35, True)):
        x = np.array([[-3.0, 0.0], [-1.0, y], [-3.0, 1.0]])
        seg = np.vstack([x[1], goal])
        gap = _polyline_clearance(seg)
        assert (gap == 0.0) == blocked and (blocked or gap < R), (y, gap, R)
        d = DetourState(p)
        d.update(x, np.zeros(3, np.int64), p.goal, np.array([False, True, False]))
        assert bool(d.replanned[1]) == blocked, (y, gap)


def test_a_detour_is_followed_point_by_point_and_dropped_with_its_waypoint():
    p = _params()
    d = DetourState(p)
    x = np.array([[-0.45, -2.5], [-1.0, 0.0], [-0.45, -2.6]])
    d.update(x, np.zeros(3, np.int64), p.goal, np.array([True, False, False]))
    way = d.points[0].copy()
    serial = d.serial.copy()
    # at its first point, with the next target in sight: it moves on (and the serial counts it)
    x2 = x.copy()
    x2[0] = way[0]
    d.update(x2, np.zeros(3, np.int64), p.goal, np.zeros(3, bool))
    assert d.index[0] >= 1 and d.serial[0] > serial[0]
    assert not d.replanned.any()
    # far from its points, not stalled: it keeps steering to the next one
    d2 = DetourState(p)
    d2.update(x, np.zeros(3, np.int64), p.goal, np.array([True, False, False]))
    target = d2.update(x, np.zeros(3, np.int64), p.goal, np.zeros(3, bool))
    np.testing.assert_array_equal(target[0], d2.points[0][0])
    # the scene's waypoint index moved on some other way: the detour aimed at the old one is dropped
    target = d2.update(x, np.array([1, 0, 0]), p.goal, np.zeros(3, bool))
    assert not d2.active()[0]
    np.testing.assert_array_equal(target[0], p.goal[0])


def test_scenes_without_auto_routes_or_obstacles_never_detour():
    p = _params(routes=("straight", "straight", "straight"))
    assert not DetourState(p).enabled


DOOR_SEED3 = {"duration": 18.0}  # every robot of seed 3 is in by 15.0 s with detours (T = 25 s)


def test_door_crowd_pushed_against_the_wall_re_plans_and_arrives_by_T():
    """The door crowd of docs/liveness.md, section 17 (seed 3): two drives the crowd pushed to the
    wall's face beside the door never arrived with routes planned once; with detours every robot
    arrives by T, safe, and no arrival is counted while an agent steers to a detour point."""
    from test_liveness import DOOR_CROWD  # the scene text, one copy

    res = fm.run(DOOR_CROWD, recording=False, overrides=DOOR_SEED3)
    fm.assert_safe(res)
    fm.assert_no_contacts(res)
    fm.assert_arrives(res)
    s, tr = res.summary, res.trajectory
    detour_events = [e for e in res.events if e.kind == "detour"]
    assert s["detours"] == len(detour_events) == int(tr["replanned"].sum()) > 0
    # a detour is planned for a stalled agent and restarts its window: its stall ends there, for a new target
    ends = {(e.step, e.agent): e.message for e in res.events if e.kind == "stall_end"}
    for e in detour_events:
        assert "(new target)" in ends[(e.step, e.agent)], (e, ends.get((e.step, e.agent)))
    t = tr["t"]
    n_wp = tr["n_waypoints"]
    for i, ta in enumerate(res.arrival_time_s):
        # rebuilt from the arrays: the first step inside the goal set, every waypoint passed, no detour ahead
        inside = (tr["V"][:, i] <= 0) & (tr["waypoint"][:, i] >= n_wp[i]) & (tr["detour"][:, i] == 0)
        assert inside.any() and abs(t[int(np.argmax(inside))] - ta) < 1e-9


def test_the_recording_draws_each_agent_s_target_when_it_is_not_the_goal(tmp_path):
    """trajectory.npz holds the point each agent steered to, and the recording a line to it
    (``world/fleet/targets``) while it is a detour point: seed 3's first detour is at 4.36 s."""
    from test_liveness import DOOR_CROWD
    from ftcbf_mj.recording.readback import list_entities

    res = fm.run(DOOR_CROWD, out_dir=tmp_path, overrides={"duration": 5.0})
    tr = res.trajectory
    goal = np.asarray(tr["goal"])
    goal = goal if goal.ndim == 2 else goal[0]
    on = tr["detour"] > 0
    assert on.any()
    off_goal = np.linalg.norm(tr["target"].astype(float) - goal[None], axis=2) > 0.1
    assert np.all(off_goal[on])  # a detour point is never the goal
    assert not np.any(off_goal[:100])  # before anyone stalls, parks or detours: every target is the goal
    assert "/world/fleet/targets" in list_entities(tmp_path / "recording.rrd")
