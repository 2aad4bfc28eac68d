"""[[obstacles]], waypoints and route in scene files: reading, checks, --set, and the one-line errors."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from ftcbf_mj.cli import main
from ftcbf_mj.errors import SceneError
from ftcbf_mj.inputs import fleet_params
from ftcbf_mj.obstacles import Box, Circle, Polygon, signed_distance
from ftcbf_mj.routing import segment_clearance
from ftcbf_mj.scene import load_scene

ROOT = Path(__file__).resolve().parents[1]

BASE = """
name = "obst"
duration = 4.0
engine = "ideal"
[controller]
fixed_time = 4.0
sensing_radius = 3.0
measurement_error = 0.1
input_limit = 1.5
tracking_margin = 0.03
[workspace]
box = { lo = [-5.0, -4.0], hi = [5.0, 4.0] }

[[obstacles]]
name = "wall"
box = { center = [0.0, 0.0], size = [0.4, 3.0], angle = 0.0 }

[[obstacles]]
name = "pillar"
circle = { center = [0.0, 3.0], radius = 0.5 }

[[obstacles]]
polygon = { points = [[2.0, -3.0], [3.0, -3.0], [2.5, -2.2]] }

[[agents]]
start = [-3.0, 0.0]
goal = [3.0, 0.0]
{AGENT0}

[[agents]]
start = [3.0, 1.0]
goal = [-3.0, 1.0]
"""


def scene_text(agent0: str = "", replace: tuple[str, str] | None = None) -> str:
    text = BASE.replace("{AGENT0}", agent0)
    if replace is not None:
        assert replace[0] in text, replace
        text = text.replace(*replace)
    return text


def write(tmp_path: Path, text: str) -> Path:
    p = tmp_path / "s.toml"
    p.write_text(text)
    return p


def test_obstacles_waypoints_and_route_are_read(tmp_path):
    sc = load_scene(write(tmp_path, scene_text('waypoints = [[-1.0, -2.0], [1.0, -2.0]]')))
    assert [type(o) for o in sc.obstacles] == [Box, Circle, Polygon]
    assert [o.name for o in sc.obstacles] == ["wall", "pillar", None]
    assert sc.agents[0].waypoints == ((-1.0, -2.0), (1.0, -2.0))
    assert sc.agents[0].route == "straight" and sc.agents[1].waypoints == ()
    p = fleet_params(sc)
    assert p.n_obstacle_slots == 3 and p.pair_base == p.obstacle_base + 3
    # R = body radius + lookahead + tracking margin (holonomic: 0.2 + 0 + 0.03)
    assert p.obstacle_inflation == pytest.approx([0.23, 0.23])


def test_without_obstacles_nothing_changes_in_the_layout():
    sc = load_scene(ROOT / "scenes" / "mixed_crossing.toml")
    p = fleet_params(sc)
    assert sc.obstacles == () and p.n_obstacle_slots == 0 and p.obstacle_base == p.pair_base
    assert not p.has_waypoints


def test_route_auto_plans_waypoints_clear_of_every_obstacle(tmp_path):
    sc = load_scene(write(tmp_path, scene_text('route = "auto"')))
    a = sc.agents[0]
    assert a.route == "auto" and len(a.waypoints) >= 1
    pts = np.vstack([a.start[:2], np.array(a.waypoints), a.goal])
    # every leg keeps at least R + half the route margin from every obstacle (rebuilt here
    # with the exact segment distance, and by dense sampling of the legs)
    R = a.robot.radius + a.robot.lookahead + a.controller.tracking_margin
    for p0, p1 in zip(pts[:-1], pts[1:]):
        assert segment_clearance(p0[None], p1[None], sc.obstacles).min() >= R
        s = np.linspace(0, 1, 400)[:, None]
        assert signed_distance(p0 + s * (p1 - p0), sc.obstacles).min() >= R - 1e-9
    # the route goes round the wall (over or under it), not through it
    assert np.max(np.abs(np.array(a.waypoints)[:, 1])) > 1.5


def test_set_paths_into_obstacles(tmp_path):
    p = write(tmp_path, scene_text())
    sc = load_scene(p, ["obstacles[1].circle.radius=0.8", "obstacles[0].box.angle=0.1",
                        "agents[0].waypoints=[[-2.0, -3.5]]"])
    assert sc.obstacles[1].radius == 0.8 and sc.obstacles[0].angle == 0.1
    assert sc.agents[0].waypoints == ((-2.0, -3.5),)
    with pytest.raises(SceneError, match=r"obstacles\[1\]\.circle\.radius"):
        load_scene(p, ["obstacles[1].circle.radius=-1"])


BAD = [
    # (change, key in the message, words of the problem)
    (("radius = 0.5", "radius = 0.0"), "obstacles[1].circle.radius", "> 0"),
    (("radius = 0.5", "radius = -0.5"), "obstacles[1].circle.radius", "> 0"),
    (("size = [0.4, 3.0]", "size = [0.4, 0.0]"), "obstacles[0].box.size", "> 0"),
    (("size = [0.4, 3.0]", "size = [-0.4, 3.0]"), "obstacles[0].box.size", "> 0"),
    (("[[2.0, -3.0], [3.0, -3.0], [2.5, -2.2]]", "[[2.0, -3.0], [3.0, -3.0], [2.6, -2.9], [2.5, -2.2]]"),
     "obstacles[2].polygon.points", "convex"),
    (("[[2.0, -3.0], [3.0, -3.0], [2.5, -2.2]]", "[[2.0, -3.0], [2.5, -3.0], [3.0, -3.0]]"),
     "obstacles[2].polygon.points", ""),
    (("[[2.0, -3.0], [3.0, -3.0], [2.5, -2.2]]", "[[2.0, -3.0], [3.0, -3.0]]"), "obstacles[2].polygon.points", "3"),
    (("[[2.0, -3.0], [3.0, -3.0], [2.5, -2.2]]", "[[2.0, -3.0], [3.0, -3.0], [3.0, -3.0], [2.5, -2.2]]"),
     "obstacles[2].polygon.points", ""),
    (("[[2.0, -3.0], [3.0, -3.0], [2.5, -2.2]]", "[[2.0, -3.0], [3.0, -2.0], [3.0, -3.0], [2.0, -2.0]]"),
     "obstacles[2].polygon.points", ""),
    (("circle = { center", "circle = { centre"), "obstacles[1].circle.centre", "did you mean 'center'"),
    (('name = "pillar"', 'name = "wall"'), "obstacles[1].name", "unique"),
    # a start inside an obstacle, or overlapping it with the body
    (("start = [-3.0, 0.0]", "start = [0.0, 0.0]"), "agents[0].start", "overlaps"),
    (("start = [-3.0, 0.0]", "start = [-0.35, 0.0]"), "agents[0].start", "overlaps"),
    # body clear (0.2 m radius, 0.25 m from the face) but within R = 0.23 m + ... : inflated start
    (("start = [-3.0, 0.0]", "start = [-0.42, 0.0]"), "agents[0].start", "inflated"),
    # goal / waypoint inside the inflated obstacle
    (("goal = [3.0, 0.0]", "goal = [0.3, 0.0]"), "agents[0].goal", "inflated"),
    (("goal = [3.0, 0.0]", "goal = [0.0, 2.6]"), "agents[0].goal", "'pillar'"),
    (("goal = [3.0, 0.0]", "goal = [3.0, 0.0]\nwaypoints = [[-1.0, -2.0], [0.0, 1.0]]"), "agents[0].waypoints[1]",
     "inflated"),
    (("goal = [3.0, 0.0]", "goal = [3.0, 0.0]\nwaypoints = [[-1.0]]"), "agents[0].waypoints[0]", "2 finite numbers"),
    (("goal = [3.0, 0.0]", "goal = [3.0, 0.0]\nwaypoints = 3"), "agents[0].waypoints", "list of [x, y]"),
    (("goal = [3.0, 0.0]", 'goal = [3.0, 0.0]\nroute = "shortest"'), "agents[0].route", "auto"),
    # a sensing radius (0.65 m, above d_s + eps) not above the inflation 0.2 + 0.5 m: rows would come too late
    (("sensing_radius = 3.0\nmeasurement_error = 0.1\ninput_limit = 1.5\ntracking_margin = 0.03",
      "sensing_radius = 0.65\nmeasurement_error = 0.1\ninput_limit = 1.5\ntracking_margin = 0.5"),
     "controller.sensing_radius", "does not exceed the obstacle inflation"),
    # an auto route that cannot exist (the goal enclosed by the wall and the workspace)
    (("size = [0.4, 3.0]", "size = [0.4, 8.0]"), "agents[0].route", "no route"),
]


@pytest.mark.parametrize("change,key,words", BAD, ids=[b[1] + ":" + b[0][1][:24] for b in BAD])
def test_bad_obstacle_specs_exit_2_with_one_line(tmp_path, capsys, change, key, words):
    agent0 = 'route = "auto"' if "no route" in words else ""
    p = write(tmp_path, scene_text(agent0, change))
    out = tmp_path / "o"
    code = main(["run", str(p), "--out", str(out), "--engine", "ideal", "--no-recording", "--quiet"])
    err = capsys.readouterr().err
    assert code == 2, err
    assert err.strip().count("\n") == 0, err
    assert err.startswith(f"error: {p}: {key}: "), err
    assert words in err, err
    assert not out.exists()


def test_start_check_uses_the_inflated_obstacle_at_the_controlled_point(tmp_path):
    # a differential-drive robot facing the wall: its centre is clear by R_body, but its
    # controlled point (0.1 m ahead) is within R = 0.2 + 0.1 + 0.03 of the face
    text = scene_text('robot = "diffdrive"', ("start = [-3.0, 0.0]", "start = [-0.6, 0.0, 0.0]"))
    with pytest.raises(SceneError, match="inflated"):
        load_scene(write(tmp_path, text))
    # turned away from the wall it is fine
    text = scene_text('robot = "diffdrive"', ("start = [-3.0, 0.0]", f"start = [-0.6, 0.0, {math.pi}]"))
    load_scene(write(tmp_path, text))
