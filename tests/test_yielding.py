"""Yielding (control/yielding.py): an agent parked at its goal moves its target off a neighbour's path.

Expected targets are rebuilt by hand from the module's rule: zone = d_s + eps + yield_margin for
two holonomic agents that avoid each other (no lookahead, no tracking margin), the target on the
zone's edge behind the goal as seen from the neighbour.
"""

from __future__ import annotations

import numpy as np

import pytest

import ftcbf_mj as fm
from ftcbf_mj.control.yielding import limit_target_step, yield_targets
from ftcbf_mj.inputs import fleet_params
from ftcbf_mj.scene import build_scene
from ftcbf_mj.sensing import Observations

D_S, EPS, MARGIN = 0.5, 0.1, 0.4


def _params(n: int, margin: float = MARGIN):
    agents = [{"robot": "holonomic", "start": [3.0 * k, 5.0], "goal": [3.0 * k, -5.0]} for k in range(n)]
    sc = build_scene({"name": "y", "duration": 1.0, "engine": "ideal",
                      "controller": {"safety_distance": D_S, "measurement_error": EPS, "sensing_radius": 2.5,
                                     "yield_margin": margin, "fixed_time": 5.0}, "agents": agents})
    return fleet_params(sc)


def _obs(own: np.ndarray, pairs: list[tuple[int, int]], est: np.ndarray) -> Observations:
    n = own.shape[0]
    return Observations(own_position=own, own_velocity=np.zeros((n, 2)), own_heading=np.zeros(n),
                        pair_i=np.array([i for i, _ in pairs], dtype=np.int64),
                        pair_j=np.array([j for _, j in pairs], dtype=np.int64),
                        est_position=est, est_velocity=np.zeros((len(pairs), 2)))


def test_parked_agent_clears_the_zone_behind_its_goal():
    p = _params(3)
    goal = np.array([[0.0, 0.0], [5.0, 5.0], [9.0, 9.0]])
    own = goal.copy()
    zone = D_S + EPS + MARGIN  # 1.0 m
    # agent 0 parked on its goal; its neighbour 1 is seen 0.5 m to its right (+x), neighbour 2 beyond the zone
    obs = _obs(own, [(0, 1), (0, 2)], np.array([[0.5, 0.0], [0.0, 1.2]]))
    parked = np.array([True, False, False])
    t = yield_targets(p, obs, goal, parked)
    assert np.allclose(t[0], [-(zone - 0.5), 0.0], atol=1e-12)  # 0.5 m short of the zone, moved away from 1
    assert np.array_equal(t[1:], goal[1:])  # not parked: the goal
    # the neighbour gone (beyond the zone): the goal again
    far = _obs(own, [(0, 1)], np.array([[0.0, -1.5]]))
    assert np.array_equal(yield_targets(p, far, goal, parked)[0], goal[0])
    # yield_margin = 0: off
    assert np.array_equal(yield_targets(_params(3, 0.0), obs, goal, parked), goal)


def test_yield_shift_is_bounded_by_the_zone():
    p = _params(3)
    goal = np.zeros((3, 2))
    # two neighbours both on the same side, both on the goal's doorstep: the shifts add, the leash holds
    obs = _obs(goal.copy(), [(0, 1), (0, 2)], np.array([[0.05, 0.0], [0.1, 0.0]]))
    t = yield_targets(p, obs, goal, np.array([True, False, False]))
    zone = D_S + EPS + MARGIN
    assert np.isclose(np.linalg.norm(t[0]), zone) and t[0, 0] < 0 and abs(t[0, 1]) < 1e-12
    # a neighbour exactly on the goal: away from it along the agent's own offset
    own = np.array([[0.0, 0.3], [0.0, 0.0], [9.0, 9.0]])
    obs = _obs(own, [(0, 1)], np.array([[0.0, 0.0]]))
    t = yield_targets(p, obs, goal, np.array([True, False, False]))
    assert np.allclose(t[0], [0.0, zone], atol=1e-12)


def _gate(margin: float | None) -> dict:
    # a wall of 9 agents parked on their goals 1.1 m apart along x = 0 (a gap narrower than 2 D = 1.2 m
    # between any two), and one agent crossing it from (-4, 0.55) to (4, 0.55), through the gap
    ctrl = {"safety_distance": D_S, "measurement_error": EPS, "sensing_radius": 2.5, "fixed_time": 7.0,
            "input_limit": 2.0}
    if margin is not None:
        ctrl["yield_margin"] = margin
    wall = [{"robot": "holonomic", "start": [0.0, 1.1 * k], "goal": [0.0, 1.1 * k]} for k in range(-4, 5)]
    return {"name": "gate", "duration": 12.0, "engine": "ideal", "seed": 1, "controller": ctrl,
            "agents": [{"robot": "holonomic", "start": [-4.0, 0.55], "goal": [4.0, 0.55]}] + wall}


@pytest.mark.parametrize("engine", ["ideal", "mujoco"])
def test_parked_agents_open_a_gate_and_return(engine):
    """With yielding the two wall agents beside the gap step aside and the crosser arrives by T
    (5.3-5.4 s); with yield_margin = 0 it is in only at 10.5 s (docs/liveness.md, sections 7 and 12)."""
    res = fm.run(_gate(MARGIN), engine=engine, recording=False)
    s, tr = res.summary, res.trajectory
    assert s["min_pair_distance_m"] >= D_S and s["collisions"] == 0
    arr = res.arrival_time_s[0]
    assert arr is not None and arr <= 7.0, arr
    off = np.linalg.norm(tr["point"][:, 1:] - tr["goal"][None, 1:], axis=2)  # the wall agents off their goals
    assert off.max() > 0.3  # some stepped aside ...
    assert off[-1].max() <= 0.1 + 5e-3  # ... and every one is back in its goal disc at the end


def test_without_yielding_the_gate_opens_too_late():
    """The control experiment: with yield_margin = 0 the crosser is not in by T = 7 s.  It never got
    through before session 16; since the anticipation skips neighbours beyond an agent's goal, the
    wall agents it presses on back off without turning, and it squeezes through at 10.5 s."""
    res = fm.run(_gate(0.0), recording=False)
    arr = res.arrival_time_s[0]
    assert arr is None or arr > 7.0, arr
    assert res.summary["min_pair_distance_m"] >= D_S and res.summary["collisions"] == 0


def test_target_step_is_limited_and_reaches_the_wanted_point():
    prev = np.array([[0.0, 0.0], [1.0, 1.0], [2.0, 0.0]])
    wanted = np.array([[3.0, 4.0], [1.0, 1.0], [2.0, 0.004]])
    out = limit_target_step(prev, wanted, np.array([0.5, 0.5, 0.005]))
    assert np.allclose(out[0], [0.3, 0.4], atol=1e-15)  # 0.5 m along (3, 4) / 5
    assert np.array_equal(out[1], prev[1])  # nothing wanted: no move
    assert np.array_equal(out[2], wanted[2])  # within the step: there at once


def test_parked_target_moves_at_yield_speed():
    """FleetController.make_way: a parked agent's target walks toward the yielding target by at most
    yield_speed x dt per period (checked against the hand-built zone edge, not the controller's rule)."""
    from ftcbf_mj.control.controller import FleetController
    p = _params(2)
    ctl = FleetController(p, solver="batched")
    goal = p.goal
    ctl.deadlock.arrived[:] = [True, False]  # agent 0 has reached its goal once
    # agent 1 seen 0.5 m from agent 0's goal, toward +x: the zone's edge is 0.5 m beyond the goal, away from it
    est = goal[0] + np.array([0.5, 0.0])
    obs = _obs(goal.copy(), [(0, 1)], est[None, :])
    edge = goal[0] - np.array([D_S + EPS + MARGIN - 0.5, 0.0])
    step = p.yield_speed[0] * p.control_dt
    prev = goal[0].copy()
    for k in range(200):
        ctl.make_way(obs)
        now = ctl.target[0].copy()
        assert np.linalg.norm(now - prev) <= step + 1e-12, k
        prev = now
    assert np.allclose(ctl.target[0], edge, atol=1e-12)  # 0.5 m at 5 mm a period: there after 100 periods
    assert np.array_equal(ctl.target[1], goal[1])  # not parked: its goal
