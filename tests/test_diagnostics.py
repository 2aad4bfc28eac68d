"""Fallbacks counted by cause (control/diagnostics.py ``fallback_causes``)."""

from __future__ import annotations

import numpy as np
import pytest

from ftcbf_mj.control import FleetController
from ftcbf_mj.control.diagnostics import CAUSE_NONE, CAUSE_PAIR, fallback_causes
from ftcbf_mj.control.solvers.problem import STATUS_SOLVED
from ftcbf_mj.inputs import fleet_params
from ftcbf_mj.sensing import Observations
from scene_texts import two_agent_scene


def _obs(x, est_vel):
    return Observations(own_position=x, own_velocity=np.zeros((2, 2)), own_heading=np.zeros(2),
                        pair_i=np.array([0, 1]), pair_j=np.array([1, 0]), est_position=x[[1, 0]],
                        est_velocity=est_vel)


@pytest.mark.filterwarnings("ignore::ftcbf_mj.scene.SceneWarning")
def test_a_neighbour_too_fast_to_escape_is_a_pair_fallback():
    """Agent 0 (input box 0.1 m/s) cannot get away from a neighbour rushing at it at 5 m/s:
    its QP is infeasible because of the pair row, and the cause says so."""
    p = fleet_params(two_agent_scene(input_limit=0.1))
    ctrl = FleetController(p)
    x = np.array([[0.0, 0.0], [0.65, 0.0]])  # just outside the reach 0.6
    out = ctrl.step(_obs(x, np.array([[-5.0, 0.0], [0.0, 0.0]])))
    assert out.status[0] != STATUS_SOLVED
    assert out.fallback_cause[0] == CAUSE_PAIR
    np.testing.assert_array_equal(out.fallback_cause[out.status == STATUS_SOLVED], CAUSE_NONE)
    # recomputed from the same QP and command: a pure function of them
    cause, neighbor, violation = fallback_causes(out.qp, out.command, out.status)
    np.testing.assert_array_equal(cause, out.fallback_cause)
    assert neighbor[0] == 1 and out.fallback_neighbor[0] == 1  # the row for agent 1
    # the violation, rebuilt from the pair row itself: A v - (b - c s_relax) along the row's normal
    r = int(np.flatnonzero(out.qp.neighbor[0] == 1)[0])
    A, b, c = out.qp.A[0, r], out.qp.b[0, r], out.qp.c[0, r]
    relax = out.qp.slack_lo[0, r] if c > 0 else out.qp.slack_hi[0, r]
    want = (A @ out.command[0] - (b - c * relax if out.qp.has_slack[0, r] and c != 0 else b)) / np.linalg.norm(A)
    assert want > 0 and violation[0] == pytest.approx(want) and out.fallback_violation[0] == violation[0]
    np.testing.assert_array_equal(neighbor[out.status == STATUS_SOLVED], -1)


def test_a_quiet_step_has_no_causes():
    p = fleet_params(two_agent_scene())
    out = FleetController(p).step(_obs(np.array([[0.0, 0.0], [1.0, 0.0]]), np.zeros((2, 2))))
    assert np.all(out.status == STATUS_SOLVED)
    np.testing.assert_array_equal(out.fallback_cause, CAUSE_NONE)


def test_an_obstacle_row_the_rate_box_cannot_meet_is_an_obstacle_fallback():
    """A holonomic robot at 1.5 m/s, 1 cm outside its inflated wall and heading straight at it, with a rate
    box of 0.03 m/s per period: braking cannot meet the wall row, and the cause names the obstacle."""
    import ftcbf_mj as fm
    from ftcbf_mj.control.diagnostics import CAUSE_NAMES, CAUSE_OBSTACLE

    sc = fm.load_scene("""
name = "wall_cause"
duration = 1.0
engine = "ideal"
[controller]
input_limit = 1.5
holonomic_accel_limit = 3.0
[[obstacles]]
name = "wall"
box = { center = [1.0, 0.0], size = [0.4, 4.0] }
[[agents]]
start = [-2.0, 0.0]
goal = [3.0, 0.0]
""")
    p = fleet_params(sc)
    ctrl = FleetController(p)
    R = float(p.obstacle_inflation[0])
    x = np.array([[0.8 - R - 0.01, 0.0]])
    ctrl._u_prev = np.array([[1.5, 0.0]])  # the last command: full speed at the wall
    obs = Observations(own_position=x, own_velocity=np.array([[1.5, 0.0]]), own_heading=np.zeros(1),
                       pair_i=np.zeros(0, np.int64), pair_j=np.zeros(0, np.int64),
                       est_position=np.zeros((0, 2)), est_velocity=np.zeros((0, 2)))
    out = ctrl.step(obs)
    assert out.status[0] != STATUS_SOLVED
    assert out.fallback_cause[0] == CAUSE_OBSTACLE and CAUSE_NAMES[CAUSE_OBSTACLE] == "obstacle"


@pytest.mark.filterwarnings("ignore::ftcbf_mj.scene.SceneWarning")
def test_a_fallback_event_names_the_row_and_the_neighbour():
    """A slow robot (input box 0.1 m/s) that a fast robot which does not avoid (4 m/s) runs at: its
    fallback events name the pair row, the neighbour and the violation, and they agree with the
    summary's count by cause."""
    import re

    import ftcbf_mj as fm

    data = {"name": "fallback_event", "duration": 2.0, "engine": "ideal",
            "controller": {"input_limit": 0.1, "fixed_time": 5.0},
            "agents": [{"start": [0.0, 0.0], "goal": [0.0, 3.0]},
                       {"start": [3.0, 0.0], "goal": [-3.0, 0.0], "avoids_agents": False, "input_limit": 4.0}]}
    res = fm.run(data, recording=False)
    events = [e for e in res.events if e.kind == "fallback"]
    assert events and len(events) == res.summary["qp_fallbacks_by_cause"]["pair"] == res.summary["qp_failures"]
    for e in events:
        m = re.fullmatch(r"agent_0: QP \w+, fallback command used \(the command violates its pair row for agent_1 "
                         r"by ([0-9.e+-]+) m/s\)", e.message)
        assert m and float(m.group(1)) > 0, e.message
