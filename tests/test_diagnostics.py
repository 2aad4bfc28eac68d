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
    np.testing.assert_array_equal(fallback_causes(out.qp, out.command, out.status), out.fallback_cause)


def test_a_quiet_step_has_no_causes():
    p = fleet_params(two_agent_scene())
    out = FleetController(p).step(_obs(np.array([[0.0, 0.0], [1.0, 0.0]]), np.zeros((2, 2))))
    assert np.all(out.status == STATUS_SOLVED)
    np.testing.assert_array_equal(out.fallback_cause, CAUSE_NONE)
