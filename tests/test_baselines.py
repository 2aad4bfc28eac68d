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
from ftcbf_mj.experiments import bench, stress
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


def test_centralized_drives_brake_within_their_wheels():
    """8 differential drives swapping on a circle of radius 2 m, MuJoCo: with one gamma for every pair
    (0.5 / dt) and no rate rows the centre asked them to fall from 1.5 to 0.3 m/s in one period, they
    could not follow, and they met at 0.437 m; each pair's gamma is now bounded by what its robots can
    brake and the QP carries their rate rows (docs/reliability.md, "The centralised baseline")."""
    res = fm.run(stress.symmetric_swap(8, radius=2.0, robot="diffdrive", duration=14.0), recording=False,
                 controller="centralized", engine="mujoco")
    d_s = res.scene.agents[0].controller.safety_distance
    assert res.summary["min_pair_distance_m"] >= d_s
    assert not [e for e in res.events if e.kind == "contact"]
    assert np.all(np.isfinite(res.summary["arrival_time_s"]))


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


WALL = """
name = "baseline_wall"
duration = {duration}
engine = "ideal"
[controller]
fixed_time = 4.0
sensing_radius = 3.0
measurement_error = 0.1
input_limit = 1.5
tracking_margin = 0.03
[[obstacles]]
name = "wall"
box = {{ center = [0.0, 0.0], size = [0.4, 4.0] }}
[[obstacles]]
name = "pillar"
circle = {{ center = [0.0, 3.5], radius = 0.4 }}
[[agents]]
name = "runner"
start = [-2.5, 0.2]
goal = [2.5, 0.2]
{agent}
[[agents]]
name = "diff"
robot = "diffdrive"
start = [-2.5, -1.2, 0.0]
goal = [2.5, -1.2]
{agent2}
"""


@pytest.mark.parametrize("controller", ["centralized", "orca"])
def test_baselines_keep_out_of_obstacles_and_follow_waypoints(controller):
    """Straight at a wall, both baselines stop short of it (before, both drove through it on the ideal
    engine: body clearance -0.395 m, 2 contacts); with waypoints round the wall both arrive after passing
    every waypoint (before: neither arrived, the baselines reported no waypoint index)."""
    if controller == "orca":
        pytest.importorskip("pyrvo")
    straight = fm.run(WALL.format(duration=4.0, agent="", agent2=""), controller=controller, out_dir=None,
                      recording=False)
    s = straight.summary
    assert s["obstacle_collisions"] == 0 and s["min_obstacle_clearance_m"] >= 0.0
    assert s["goals_reached"] == 0
    assert straight.trajectory["position"][-1, :, 0].max() < -0.2  # both held west of the wall
    routed = fm.run(WALL.format(duration=9.0, agent="waypoints = [[-0.9, 2.5], [0.9, 2.5]]",
                                agent2="waypoints = [[-0.9, -2.6], [0.9, -2.6]]"),
                    controller=controller, out_dir=None, recording=False)
    r = routed.summary
    assert r["obstacle_collisions"] == 0 and r["min_obstacle_clearance_m"] >= 0.0
    assert r["goals_reached"] == 2
    assert np.all(routed.trajectory["waypoint"][-1] == 2)


def test_rvo_polygons_contain_the_obstacles_counter_clockwise():
    from ftcbf_mj.baselines.orca import rvo_polygons
    from ftcbf_mj.obstacles import Box, Circle, Polygon, signed_distance

    obs = (Circle((1.0, 2.0), 0.5), Box((0.0, 0.0), (2.0, 1.0), 0.3), Polygon([[0, 0], [2, 0.3], [0.4, 1.8]]))
    t = np.linspace(0, 2 * np.pi, 400, endpoint=False)
    for grow in (0.0, 0.1):
        for o, poly in zip(obs, rvo_polygons(obs, grow)):
            P = np.array(poly)
            e = np.roll(P, -1, axis=0) - P
            cross = e[:, 0] * np.roll(e, -1, axis=0)[:, 1] - e[:, 1] * np.roll(e, -1, axis=0)[:, 0]
            assert np.all(cross > 0)  # counter-clockwise and convex, as RVO2 wants
            # points at distance grow from the obstacle are inside the polygon (or on it)
            ring = np.asarray(o.center if isinstance(o, Circle) else o.corners().mean(axis=0)) + 20 * np.c_[np.cos(t), np.sin(t)]
            from ftcbf_mj.obstacles import proximity

            q = proximity(ring, [o])
            boundary = q.closest[:, 0] + grow * q.normal[:, 0]
            inside = np.all(np.einsum("vd,vd->v", np.stack([e[:, 1], -e[:, 0]], 1)[None].repeat(len(boundary), 0).reshape(-1, 2),
                                      (boundary[:, None] - P[None]).reshape(-1, 2)).reshape(len(boundary), -1) <= 1e-9, axis=1)
            assert inside.all()
            assert signed_distance(P, [o]).min() >= grow - 1e-9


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


def test_centralized_brakes_past_its_rate_rows_only_when_the_pair_rows_ask_it():
    """Two drives head-on at full speed, put just outside d_c: no command within one period's rate step
    keeps the pair row, so the QP is solved again with the wheel limits alone (fallback_infeasible), and
    that command keeps the pair row and the wheel limits, both rebuilt here."""
    from ftcbf_mj.control.solvers.problem import STATUS_FALLBACK_INFEASIBLE, STATUS_SOLVED

    p = fleet_params(build_scene(stress.symmetric_swap(2, radius=2.0, robot="diffdrive", duration=14.0)))
    ctrl = make_controller("centralized", p, "batched")
    heading = np.array([0.0, np.pi])
    for _ in range(100):  # far apart: both ramp up to full speed at their rate rows
        out = ctrl.step(_obs(np.array([[-3.0, 0.0], [3.0, 0.0]]), heading))
    assert np.all(out.status == STATUS_SOLVED) and out.command[0, 0] - out.command[1, 0] > 1.0  # closing
    d_c = p.safety_distance[0] + 2 * p.lookahead[0] + 0.05
    x = np.array([[-(d_c / 2 + 0.01), 0.0], [d_c / 2 + 0.01, 0.0]])
    out = ctrl.step(_obs(x, heading))
    assert np.all(out.status == STATUS_FALLBACK_INFEASIBLE)
    v = out.command
    r = x[0] - x[1]
    h = r @ r - d_c**2
    gamma = min(0.5 / p.control_dt, 2 * p.brake_accel[0] / (2 * p.max_speed[0]))
    assert 2 * r @ (v[0] - v[1]) >= -gamma * h - 1e-5
    A_w, b_w = wheel_limit_rows(heading, p.lookahead, p.wheel_radius, p.track_width, p.max_wheel_speed)
    assert np.all(np.einsum("nkd,nd->nk", A_w, v) <= b_w + 1e-5)
