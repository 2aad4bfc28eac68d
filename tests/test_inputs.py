"""inputs.py: the one place a Scene becomes the controller's arrays (FleetParams): every field
required and given its neutral value when a feature is off, and the derived surprise margin."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from ftcbf_mj.control.barriers import halfplane
from ftcbf_mj.control.params import FleetParams
from ftcbf_mj.errors import SceneError
from ftcbf_mj.inputs import fleet_params, surprise_margin
from ftcbf_mj.scene import load_scene
from scene_texts import two_agent_scene


def test_fleet_params_fields_are_all_required_and_get_neutral_values():
    assert all(f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING
               for f in dataclasses.fields(FleetParams))
    sc = two_agent_scene()
    p = fleet_params(sc)
    assert not p.has_workspace and p.n_workspace_slots == 0
    assert np.all(p.workspace_lo == -np.inf) and np.all(p.workspace_hi == np.inf)
    np.testing.assert_array_equal(p.nominal_velocity, np.zeros((2, 2)))
    assert p.barriers == () and p.goal_sets == {}
    assert p.has_ellipse.tolist() == [True, False] and np.all(np.isinf(p.box_lo))
    with pytest.raises(SceneError, match=r"nominal_velocity: must be 2 x 2 numbers"):
        fleet_params(sc, nominal_velocity=np.zeros(3))
    with pytest.raises(SceneError, match=r"barrier 'wall': agent index out of range 0..1"):
        fleet_params(sc, barriers=[halfplane("wall", (1.0, 0.0), 5.0, agents=[2])])


def test_surprise_margin_widens_the_reach_to_agents_that_do_not_avoid():
    sc = load_scene({"duration": 1.0, "controller": {"input_limit": 5.0}, "agents": [
        {"start": [0.0, 0.0], "goal": [5.0, 0.0]},
        {"start": [3.0, 0.0], "goal": [-5.0, 0.0], "avoids_agents": False},
        {"start": [0.0, 3.0], "goal": [0.0, -5.0], "avoids_agents": False, "holonomic_accel_limit": 20.0}]})
    p = fleet_params(sc)
    dt = sc.control_dt
    # holonomic without a rate limit: a reversal at top speed (2 v_max) within one period
    assert p.surprise[0] == 0.0
    assert p.surprise[1] == pytest.approx(2 * 5.0 * math.sqrt(2) * dt)
    assert p.surprise[2] == pytest.approx(20.0 * math.sqrt(2) * dt * dt)
    reach = p.pair_reach(np.array([0, 0]), np.array([1, 2]))
    base = 0.5 + 0.2
    np.testing.assert_allclose(reach, base + p.surprise[1:])
    assert surprise_margin(sc, np.zeros(3), np.full(3, np.inf))[1] == 0.0  # unbounded speed: no finite margin
