"""baselines/: the controller registry (make_controller) and the benchmark baselines,
centralized and orca, run through the same loop and the same API as the distributed controller;
nominal (the physics-only floor): straight at the goal, within the input limits.
baselines.check_available: a controller's optional dependency, told before anything runs or is written.
"""


from __future__ import annotations

import sys

import numpy as np
import pytest

import ftcbf_mj as fm
from ftcbf_mj.baselines import check_available, make_controller, senses_neighbours
from ftcbf_mj.errors import UsageError
from ftcbf_mj.experiments import bench
from ftcbf_mj.inputs import fleet_params
from ftcbf_mj.options import CONTROLLERS
from ftcbf_mj.robots import wheel_limit_rows
from ftcbf_mj.scene import build_scene
from ftcbf_mj.sensing import Observations
from ftcbf_mj.simulation import simulate
from scene_texts import SAFE_SCENE


@pytest.mark.parametrize("controller", ["centralized", "orca"])
def test_baselines_run_in_the_same_loop(controller):
    if controller == "orca":
        pytest.importorskip("pyrvo")
    scene = build_scene(bench.scene_dict("t", n=10, duration=0.3))
    data = simulate(scene, engine="ideal", controller=controller)
    assert data.steps_done == 30
    assert np.all(np.isfinite(data.command))
    assert np.all(np.abs(data.command) <= 10.0 + 1e-6)  # inside the input box


def test_centralized_keeps_its_pair_rows():
    scene = build_scene(bench.scene_dict("t", n=10, duration=1.5))
    data = simulate(scene, engine="ideal", controller="centralized")
    assert np.nanmin(data.min_distance) >= 0.5


def test_centralized_baseline_runs_through_the_same_api():
    res = fm.run(SAFE_SCENE, recording=False, controller="centralized")
    assert res.summary["controller"] == "centralized"
    fm.assert_safe(res)
    fm.assert_arrives(res)


def test_orca_without_pyrvo_names_the_extra(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setitem(sys.modules, "pyrvo", None)
    with pytest.raises(UsageError) as info:
        check_available("orca", "--controller")
    assert str(info.value) == "--controller: orca needs pyrvo, which is not installed: pip install 'ftcbf-mj[bench]'"


def test_controllers_without_optional_dependencies_are_available(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setitem(sys.modules, "pyrvo", None)
    check_available("distributed")
    check_available("centralized")


def test_an_unknown_controller() -> None:
    with pytest.raises(UsageError, match=r"^controller: unknown controller 'orcha': use one of distributed, "):
        check_available("orcha")


# ---- nominal: the physics-only floor ----


def _obs(x: np.ndarray, heading: np.ndarray) -> Observations:
    z = np.zeros(0, dtype=np.int64)
    return Observations(own_position=x, own_velocity=np.zeros_like(x), own_heading=heading, pair_i=z, pair_j=z,
                        est_position=np.zeros((0, 2)), est_velocity=np.zeros((0, 2)))


def test_nominal_is_a_registered_controller_that_senses_nothing():
    assert "nominal" in CONTROLLERS
    scene = build_scene(bench.scene_dict("t", n=10, duration=0.1))
    ctrl = make_controller("nominal", fleet_params(scene), "batched")
    assert not senses_neighbours(ctrl)
    assert senses_neighbours(make_controller("distributed", fleet_params(scene), "batched"))


def test_holonomic_command_points_at_the_goal_inside_the_box():
    scene = build_scene(bench.scene_dict("t", n=10, duration=0.1))
    p = fleet_params(scene)
    ctrl = make_controller("nominal", p, "batched")
    rng = np.random.default_rng(3)
    x = p.goal + rng.uniform(-20, 20, (p.n, 2))
    x[0] = p.goal[0] + [0.01, -0.02]  # close to the goal: k_p (goal - x), unsaturated
    out = ctrl.step(_obs(x, np.zeros(p.n)))
    d = p.goal - x
    # same direction as goal - x
    cross = out.command[:, 0] * d[:, 1] - out.command[:, 1] * d[:, 0]
    np.testing.assert_allclose(cross, 0.0, atol=1e-9)
    assert np.all(np.sum(out.command * d, axis=1) > 0)
    # rebuilt by hand: 5 (goal - x), at most the speed in norm, then scaled into the box
    lim = p.input_limit
    speed = np.minimum(np.where(np.isfinite(p.max_speed), p.max_speed, lim), lim)
    for i in range(p.n):
        v = 5.0 * d[i]
        v = v * min(1.0, speed[i] / np.hypot(*v))
        v = v / max(1.0, np.max(np.abs(v)) / lim[i])
        np.testing.assert_allclose(out.command[i], v, rtol=1e-12)
    assert np.all(np.abs(out.command) <= lim[:, None] + 1e-12)
    np.testing.assert_allclose(out.command[0], 5.0 * d[0], rtol=1e-12)
    np.testing.assert_allclose(out.V, np.sum(d * d, axis=1) - p.goal_radius ** 2, rtol=1e-12)


def test_diffdrive_command_inside_the_wheel_rows():
    scene = build_scene(bench.scene_dict("t", n=10, robot="diffdrive", duration=0.1))
    p = fleet_params(scene)
    ctrl = make_controller("nominal", p, "batched")
    rng = np.random.default_rng(4)
    x = p.goal + rng.uniform(-5, 5, (p.n, 2))
    th = rng.uniform(-np.pi, np.pi, p.n)
    out = ctrl.step(_obs(x, th))
    A, b = wheel_limit_rows(th, p.lookahead, p.wheel_radius, p.track_width, p.max_wheel_speed)
    lhs = np.einsum("nkd,nd->nk", A, out.command)
    assert np.all(lhs <= b + 1e-9)
    # as fast as allowed: on a wheel limit, or at the speed bound
    speed = np.minimum(np.where(np.isfinite(p.max_speed), p.max_speed, p.input_limit), p.input_limit)
    on_rows = np.max(lhs / b, axis=1) > 1 - 1e-9
    at_speed = np.abs(np.linalg.norm(out.command, axis=1) - speed) < 1e-9
    assert np.all(on_rows | at_speed) and np.any(on_rows)
    d = p.goal - x
    np.testing.assert_allclose(out.command[:, 0] * d[:, 1] - out.command[:, 1] * d[:, 0], 0.0, atol=1e-9)


@pytest.mark.parametrize("engine", ["ideal", "mujoco"])
def test_nominal_runs_in_the_loop_and_arrives(engine):
    scene = build_scene(bench.scene_dict("t", n=10, duration=2.0))
    data = simulate(scene, engine=engine, controller="nominal")
    assert data.steps_done == 200
    assert np.all(data.n_neighbors == 0)
    assert np.all(np.abs(data.command) <= 10.0 + 1e-9)
    assert np.all(np.any(data.V <= 0, axis=0))  # every robot reached its goal (no avoidance, 8 m away)
