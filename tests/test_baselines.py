"""baselines/: the controller registry (make_controller) and the benchmark baselines,
centralized and orca, run through the same loop and the same API as the distributed controller.
baselines.check_available: a controller's optional dependency, told before anything runs or is written.
"""


from __future__ import annotations

import sys

import numpy as np
import pytest

import ftcbf_mj as fm
from ftcbf_mj.baselines import check_available
from ftcbf_mj.errors import UsageError
from ftcbf_mj.experiments import bench
from ftcbf_mj.scene import build_scene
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
