"""Liveness (issue 13): far goals arrive by T, the sensing-edge livelock is seen as a stall, and
``validate`` warns when T is shorter than the shortest arrival at the limits.

The expected figures are rebuilt independently of the controller: the arrival bound d / v for a
holonomic point along +x at the input box (10 m/s), and the speed cap from its defining equation.
"""

from __future__ import annotations

import math
import os
import warnings

import numpy as np

import pytest

import ftcbf_mj as fm
from ftcbf_mj.experiments import liveness
from ftcbf_mj.scene import build_scene
from ftcbf_mj.scene.arrival import advised_lone_time, sensing_radius_for_cap, shortest_arrival
from ftcbf_mj.scene.checks import SceneWarning, agent_limits


def _far(dist: float, T: float, normalization: str = "capped", dt: float = 0.01) -> dict:
    return {
        "name": f"far_{dist:g}", "duration": T + 2.0, "engine": "ideal", "seed": 0, "control_dt": dt,
        "physics_dt": dt,
        "controller": {"fixed_time": T, "input_limit": 10.0, "clf_normalization": normalization},
        "agents": [{"robot": "holonomic", "start": [0.0, 0.0, 0.0], "goal": [float(dist), 0.0]}],
    }


@pytest.mark.parametrize("dist, T, dt", [(1.0, 1.0, 0.01), (100.0, 13.0, 0.01), (1000.0, 115.0, 0.05)])
def test_far_goal_arrives_by_T(dist, T, dt):
    # bound: d / 10 m/s along +x (0.1 s, 10 s, 100 s); T leaves 15-30 % over it
    res = fm.run(_far(dist, T, dt=dt), recording=False)
    arr = res.arrival_time_s[0]
    assert arr is not None and arr <= T, f"{dist} m: arrival {arr} s, T = {T} s"
    assert arr >= (dist - 0.1) / 10.0 - 1e-6  # never faster than the box allows


def test_paper_normalisation_crawls_where_capped_does_not():
    # 300 m, bound 30 s, T = 36 s: the printed coefficient V crawls (issue 13: 300 m never within
    # 60 s at T = 20), the capped one arrives
    paper = fm.run(_far(300.0, 36.0, "paper", dt=0.05), recording=False).arrival_time_s[0]
    capped = fm.run(_far(300.0, 36.0, "capped", dt=0.05), recording=False).arrival_time_s[0]
    assert paper is None or paper > 36.0
    assert capped is not None and capped <= 36.0


def _livelock() -> dict:
    return {
        "name": "livelock_pair", "duration": 8.0, "engine": "ideal", "seed": 1,
        "controller": {"fixed_time": 5.0, "measurement_error": 0.5, "estimate_model": "worst_case",
                       "sensing_radius": 1.5, "safety_distance": 0.5},
        "agents": [{"robot": "holonomic", "start": [-4.0, 0.0], "goal": [4.0, 0.0]},
                   {"robot": "holonomic", "start": [4.0, 0.0], "goal": [-4.0, 0.0]}],
    }


def test_livelock_pair_passes_with_anticipation():
    # the default's anticipation turns both agents right before the sensing edge can trap them
    s = fm.run(_livelock(), recording=False).summary
    assert s["arrived_by_fixed_time"] == 2 and s["stalled_at_end"] == 0
    assert s["min_pair_distance_m"] >= 0.5


def test_livelock_pair_is_a_stall_and_resolves():
    sc = _livelock()
    sc["controller"]["deadlock_anticipation"] = 0.0  # the livelock forms; the episodes must end it
    res = fm.run(sc, recording=False)
    s = res.summary
    assert s["stalls"] >= 2 and s["events"]["stall"] == s["stalls"]
    stall_agents = {e.agent for e in res.events if e.kind == "stall"}
    assert stall_agents == {0, 1}
    assert s["arrived_by_fixed_time"] == 2 and s["stalled_at_end"] == 0
    assert s["min_pair_distance_m"] >= 0.5


def test_livelock_pair_unseen_by_the_speed_rule_without_bias():
    # the old rule (speed) never flags the oscillating pair; the progress rule does
    sc = _livelock()
    sc["controller"].update({"deadlock_bias": 0.0, "deadlock_anticipation": 0.0, "stall_detector": "speed"})
    s = fm.run(sc, recording=False).summary
    assert s["stalls"] == 0 and s["arrived_by_fixed_time"] == 0
    sc["controller"]["stall_detector"] = "progress"
    res = fm.run(sc, recording=False)
    s = res.summary
    assert s["stalls"] >= 2 and s["stalled_at_end"] == 2
    # each stall still open at the end gets its end event, which says so
    still = [e for e in res.events if e.kind == "stall_end" and "still stalled at the end" in e.message]
    assert sorted(e.agent for e in still) == [0, 1]
    assert sum(e.kind == "stall_end" for e in res.events) == sum(e.kind == "stall" for e in res.events)


def _warnings(data: dict) -> list[str]:
    with warnings.catch_warnings(record=True) as w:
        warnings.simplefilter("always")
        build_scene(data)
    return [str(x.message) for x in w if issubclass(x.category, SceneWarning)]


def test_warns_sensing_edge_livelock():
    msgs = _warnings(_livelock())
    assert any("controller.sensing_radius" in m and "livelock" in m for m in msgs), msgs


def _diffdrive(T: float, R: float = 1.5) -> dict:
    return {"name": "dd", "duration": 12.0, "engine": "ideal",
            "controller": {"fixed_time": T, "sensing_radius": R},
            "agents": [{"robot": "diffdrive", "start": [0.0, 0.0, 0.0], "goal": [6.0, 0.0]}]}


def test_speed_cap_warning_names_the_binding_limit_and_the_fix():
    msgs = _warnings(_diffdrive(8.0))
    late = [m for m in msgs if "unreachable before T = 8 s" in m]
    assert late and "automatic speed cap binds" in late[0] and "sensing_radius to >=" in late[0], msgs
    assert any("under half the robot's top speed" in m for m in msgs)
    # the shortest arrival rebuilt by hand: cap v from 2 v = a_p (sqrt(dt^2 + 2 g / a_p) - dt)
    sc = build_scene(_diffdrive(20.0))
    a = sc.agents[0]
    c, rb, dt = a.controller, a.robot, sc.control_dt
    cc = 2 * rb.lookahead / rb.track_width
    ab = c.diffdrive_accel_limit * cc / math.hypot(1.0, cc)
    v_model = max(rb.wheel_radius * rb.max_wheel_speed, cc * rb.wheel_radius * rb.max_wheel_speed)
    gap = c.sensing_radius - c.measurement_error - (c.safety_distance + c.measurement_error + 2 * rb.lookahead) \
        - 2 * v_model * dt
    cap = 0.5 * 2 * ab * (math.sqrt(dt * dt + 2 * gap / (2 * ab)) - dt)
    assert agent_limits(a, dt)[1] == pytest.approx(cap, rel=1e-9)
    v = min(rb.wheel_radius * rb.max_wheel_speed, cap / max(1.0, cc))
    d = 6.0 + 0.0 - rb.lookahead - c.goal_radius
    acc = c.diffdrive_accel_limit
    t = d / v + v / (2 * acc)
    assert shortest_arrival(sc)["t_min"][0] == pytest.approx(t, rel=1e-9)
    # the suggested sensing radius gives the suggested cap, and then T = 8 s is feasible
    R = sensing_radius_for_cap(a, 0.8, dt)
    assert agent_limits(build_scene(_diffdrive(8.0, R)).agents[0], dt)[1] == pytest.approx(0.8, rel=1e-6)
    assert not [m for m in _warnings(_diffdrive(8.0, R + 0.01)) if "unreachable" in m]


def _slow_by_a_wall(T: float, R_s: float = 0.9, wall: bool = True) -> dict:
    # a slow-braking differential drive (0.005 m/s^2 at the rim): at R_s = 0.9 m the pair cap sits on
    # its 0.1 m/s floor (R_s - eps - D < 0) while the obstacle cap brake(R_s - R) is about 0.058 m/s
    d = {"name": "slow_dd", "duration": 80.0, "engine": "ideal",
         "controller": {"fixed_time": T, "sensing_radius": R_s, "diffdrive_accel_limit": 0.005},
         "agents": [{"robot": "diffdrive", "start": [0.0, 0.0, 0.0], "goal": [4.0, 0.0]}]}
    if wall:
        d["obstacles"] = [{"name": "wall", "box": {"center": [2.0, 2.0], "size": [6.0, 0.4]}}]
    return d


def test_liveness_warning_uses_the_obstacle_speed_cap_of_the_controller():
    from ftcbf_mj.inputs import acceleration_params

    sc = build_scene(_slow_by_a_wall(50.0))
    a, dt = sc.agents[0], sc.control_dt
    rb, c = a.robot, a.controller
    cc = 2 * rb.lookahead / rb.track_width
    ab = c.diffdrive_accel_limit * cc / math.hypot(1.0, cc)
    g = c.sensing_radius - (rb.radius + rb.lookahead + c.tracking_margin)
    cap = ab * (math.sqrt(dt * dt + 2 * g / ab) - dt)  # braking for a wall first sensed at R_s
    assert cap < 0.1  # under the pair cap's floor, so the obstacle cap is the one that binds
    assert acceleration_params(sc)[1][0] == pytest.approx(cap, rel=1e-9)  # the controller's cap
    sa = shortest_arrival(sc)
    assert sa["cap"][0] == pytest.approx(cap, rel=1e-9) and sa["binding"][0] == "obstacle_speed_cap"
    v = cap / max(1.0, cc)
    d = 4.0 - rb.lookahead - c.goal_radius
    assert sa["t_min"][0] == pytest.approx(d / v + v / (2 * c.diffdrive_accel_limit), rel=1e-9)  # about 72 s
    late = [m for m in _warnings(_slow_by_a_wall(50.0)) if "unreachable before T = 50 s" in m]
    assert late and "automatic obstacle speed cap" in late[0] and f"{cap:.3g} m/s" in late[0], late
    # without the wall the pair cap (0.1 m/s, t_min about 49 s) makes T = 50 s reachable
    assert not [m for m in _warnings(_slow_by_a_wall(50.0, wall=False)) if "unreachable" in m]
    # the sensing radius the warning suggests makes T = 50 s reachable with the wall too
    import re

    R_s = float(re.search(r"or sensing_radius to >= ([0-9.]+) m", late[0]).group(1))
    assert R_s >= sensing_radius_for_cap(a, 0.09, dt, obstacles=True) > c.sensing_radius
    assert not [m for m in _warnings(_slow_by_a_wall(50.0, R_s + 0.01)) if "unreachable" in m]


def _holonomic_capped(T: float, R_s: float = 1.5, obstacle: bool = False) -> dict:
    # a rate-limited holonomic robot: its automatic cap is a point speed, and along x the QP's box of
    # the cap is cap / sqrt 2, so the warning's sensing radius must give sqrt 2 x the needed speed
    d = {"name": "hol", "duration": 10.0, "engine": "ideal",
         "controller": {"fixed_time": T, "sensing_radius": R_s, "input_limit": 1.5, "holonomic_accel_limit": 3.0},
         "agents": [{"start": [-2.0, 0.0], "goal": [3.0, 0.0]}]}
    if obstacle:
        d["obstacles"] = [{"name": "wall", "box": {"center": [1.0, 0.0], "size": [0.4, 4.0]}}]
    return d


def test_holonomic_speed_cap_warning_suggests_a_sensing_radius_that_makes_T():
    import re

    late = [m for m in _warnings(_holonomic_capped(5.0)) if "unreachable before T = 5 s" in m]
    assert late and "automatic speed cap binds" in late[0], late
    R_s = float(re.search(r"or sensing_radius to >= ([0-9.]+) m", late[0]).group(1))
    assert R_s > 1.5  # more sensing, a higher cap (a smaller R_s was suggested before: 1.31 m)
    sc = build_scene(_holonomic_capped(5.0, R_s + 0.01))
    assert shortest_arrival(sc)["t_min"][0] <= 5.0
    assert not [m for m in _warnings(_holonomic_capped(5.0, R_s + 0.01)) if "unreachable" in m]


def test_warns_when_the_straight_path_crosses_an_obstacle():
    msgs = _warnings(_holonomic_capped(30.0, obstacle=True))
    blocked = [m for m in msgs if "agents[0].route" in m]
    assert len(blocked) == 1 and "crosses obstacle 'wall'" in blocked[0] and 'route = "auto"' in blocked[0], msgs
    routed = _holonomic_capped(30.0, obstacle=True)
    routed["agents"][0]["route"] = "auto"
    assert not [m for m in _warnings(routed) if ".route" in m]
    clear = _holonomic_capped(30.0, obstacle=True)
    clear["obstacles"][0]["box"]["center"] = [1.0, 3.0]  # beside the path, not across it
    assert not [m for m in _warnings(clear) if ".route" in m]


def test_no_liveness_warning_for_a_reachable_goal():
    assert _warnings(_far(100.0, 13.0)) == []


def test_stall_keys_are_validated():
    with pytest.raises(ValueError, match="stall_window"):
        build_scene({**_far(1.0, 1.0), "controller": {"stall_window": 0.0}})
    with pytest.raises(ValueError, match="clf_normalization"):
        build_scene({**_far(1.0, 1.0), "controller": {"clf_normalization": "other"}})


@pytest.mark.liveness
def test_liveness_suite_seeds():
    """``pytest -m liveness``: FTCBF_LIVENESS_SEEDS (default 0:20) of the liveness suite on
    FTCBF_LIVENESS_ENGINE (default mujoco): every run safe, every agent in by its T."""
    spec = os.environ.get("FTCBF_LIVENESS_SEEDS", "0:20")
    rows = [liveness.run_seed(s, engine=os.environ.get("FTCBF_LIVENESS_ENGINE", "mujoco"))
            for s in liveness.parse_seeds(spec)]
    figs = liveness.figures(rows)
    assert not figs["unsafe_seeds"], figs
    # the seeds still late are strict xfails below (each must start passing to be moved up): none other
    assert set(figs["late_seeds"]) <= _still_late(), figs


# Seeds of the liveness suite (MuJoCo) that had an agent late on some code of sessions 13-19 (docs/liveness.md,
# sections 7-16): 21, 25, 26, 27, 34, 60, 250 and 496 arrive by T on the final code; 5, 16, 191, 4, 115 and 187 do
# not yet.  27 came in with yielding at yield_speed = 0.5 m/s (session 18) and 16 went out; 26 came in and 187
# went out with pair_braking = "asymmetric" (session 19).  60 and 496
# (holonomic intersections, 12/16 and 10/16 on the code of session 15: robots held off their goals by the
# anticipation toward a robot parked beyond them) came in with session 16's rule.
def _late(seed: int, reason: str, section: int = 7):
    """A seed that is still late: a strict xfail (it must start passing to be moved up)."""
    why = f"{reason} (docs/liveness.md, section {section})"
    return pytest.param(seed, marks=pytest.mark.xfail(strict=True, reason=why))


LATE_SEEDS = [
    21, 25, 26, 27, 34, 60, 250, 496,
    222, 334, 350, 419,  # in full since the excursion rule (session 25, section 22); 130 went out again in session 26
    _late(5, "a circle of 20 mixed robots: with the drives anticipating (session 16) the roundabout carries two "
             "holonomic robots 1.9 x their straight line (16 m at 1.15 m/s, never slow) and they arrive 0.9 and "
             "1.2 s after T; 20/20 with deadlock_anticipation_rate_limited = 0", section=11),
    _late(187, "a circle of 24 mixed robots (input box 5 m/s): with pair_braking = \"asymmetric\" the holonomic "
               "robots keep their closing speed on the drives under what a drive can follow; three of them, carried "
               "11.7-13.0 m round the roundabout for 9.9 m, arrive 0.25-0.42 s after T (T = 6.1-6.5 s); 24/24 with "
               "pair_braking = \"symmetric\", with 559 fallbacks against 4", section=16),
    _late(16, "a dense holonomic fleet: agent 2, herded 2.5 m the wrong way by a faster neighbour that then parks "
              "beside its goal, is sent round the crowd (path 16.6 m for 6.9 m) and arrives at 5.95 s, T = 5.5 s; in "
              "by T when the parked robot's yielding target jumps (session 18's first setting), late at "
              "yield_speed = 0.5 m/s", section=15),
    _late(191, "a circle of 24 differential drives: the ring closes to the pairs' reach 3.2 m from the centre; "
               "0/24 by T = 13.1 s before the displacement estimate, 9/24 with it, 14/24 with the drives' "
               "anticipation (session 16): the roundabout's detour and the exit side by side", section=11),
    _late(4, "a dense fleet of differential drives: two short trips (3.3 m and 0.5 m) circle their goals while "
             "neighbours pass, pulled sideways by the anticipation; in full with deadlock_anticipation_rate_limited "
             "= 0", section=13),
    _late(115, "a dense fleet of differential drives: agent 5, 1.43 m from its goal, circles it at about 1 m for "
               "2.5 s while two neighbours pass and arrives at 7.6 s (T = 5.6 s) along 8.2 m", section=13),
]


# Every other seed of 0..499 with an agent late on the final code of session 26 (docs/reliability.md,
# "Liveness"; the list of session 25, with 54 and 297 one agent fewer and 130 back, since lone drives turn
# toward their goals: docs/liveness.md, section 25): family, fleet and agents in by T.  Each is a strict xfail, so that
# FTCBF_LIVENESS_SEEDS=0:500 pytest -m liveness passes on this code and a seed that comes in must be moved up.
SUITE_LATE = {
    36: "crossing mixed 11/12", 48: "circle mixed 15/17", 54: "dense diffdrive 8/11",
    69: "dense diffdrive 17/20", 71: "circle diffdrive 14/15", 81: "dense holonomic 19/20",
    95: "dense diffdrive 12/14", 106: "circle diffdrive 17/20", 122: "dense mixed 19/20", 130: "dense diffdrive 15/16",
    133: "circle mixed 14/15", 151: "dense mixed 12/13", 167: "circle diffdrive 13/19",
    174: "circle mixed 16/17", 180: "circle diffdrive 15/22", 198: "dense holonomic 19/20",
    202: "circle diffdrive 16/21", 213: "circle mixed 21/23", 220: "intersection mixed 14/16",
    221: "dense holonomic 14/15", 225: "circle diffdrive 13/20", 237: "circle mixed 21/23",
    242: "dense mixed 15/18", 254: "circle mixed 15/20", 257: "dense diffdrive 7/8",
    287: "circle diffdrive 18/23", 297: "dense diffdrive 12/15", 309: "dense holonomic 12/13",
    323: "circle mixed 4/5", 327: "circle diffdrive 15/19", 331: "circle diffdrive 12/14",
    343: "circle mixed 21/23", 345: "circle holonomic 16/20", 354: "circle diffdrive 15/20",
    355: "dense holonomic 13/14", 357: "dense mixed 15/17", 366: "dense mixed 13/15", 369: "dense mixed 14/17",
    376: "dense diffdrive 11/12", 392: "circle diffdrive 12/13", 397: "circle diffdrive 14/19",
    405: "dense holonomic 17/18", 407: "crossing holonomic 11/12", 415: "dense mixed 11/12",
    423: "dense mixed 17/18", 424: "dense diffdrive 18/19", 430: "circle diffdrive 17/24",
    432: "circle mixed 11/12", 446: "dense diffdrive 19/20", 461: "circle diffdrive 14/18",
    467: "circle mixed 20/21", 468: "circle diffdrive 17/24", 469: "circle diffdrive 14/19",
    474: "circle diffdrive 16/18", 479: "dense mixed 15/16", 489: "circle diffdrive 15/24",
}
LATE_SEEDS += [_late(seed, f"{what} by T (session 26)", section=25) for seed, what in SUITE_LATE.items()]

# Seeds whose outcome depends on the machine (OpenBLAS picks its kernels by CPU, and the choice changes
# a crowd's trajectories): late on one AMD EPYC of session 22 or 23 and in by T on the other
# (docs/reliability.md, "Liveness"), so neither outcome fails the test.
CPU_DEPENDENT = {79: "crossing diffdrive 9/10 on the CPU of session 23", 139: "dense mixed 16/17 on the CPU of session 22",
                 255: "dense mixed 14/15 on the CPU of session 22", 453: "circle mixed 13/14 on the CPU of session 23"}
LATE_SEEDS += [pytest.param(seed, marks=pytest.mark.xfail(strict=False, reason=f"{what} (docs/reliability.md)"))
               for seed, what in CPU_DEPENDENT.items()]


def _still_late() -> set[int]:
    """The seeds of LATE_SEEDS marked xfail: still late on this code (strict), or on one machine (CPU_DEPENDENT)."""
    return {p.values[0] for p in LATE_SEEDS if not isinstance(p, int)}


@pytest.mark.liveness
@pytest.mark.parametrize("seed", LATE_SEEDS)
def test_liveness_seed_that_was_late_arrives_by_T(seed):
    """Every seed of the suite that failed becomes a regression test: safe, and every agent in by its T."""
    r = liveness.run_seed(seed, engine="mujoco")
    assert r["safe"], r
    assert r["arrived_by_T"] == r["n_agents"], r


WEDGED_FLEET = {  # docs/liveness.md, section 15: seed 11's agent 18 ends wedged between two parked robots
    "name": "dd_dense_24", "duration": 40.0, "seed": 11, "control_dt": 0.01, "physics_dt": 0.002,
    "engine": "mujoco",
    "controller": {"fixed_time": 25.0, "safety_distance": 0.5, "sensing_radius": 3.0,
                   "measurement_error": 0.15, "goal_radius": 0.1},
    "workspace": {"box": {"lo": [-7.0, -7.0], "hi": [7.0, 7.0]}},
    "fleet": {"layout": "random", "count": 24, "lo": [-5.0, -5.0], "hi": [5.0, 5.0], "min_spacing": 1.2,
              "robot": "diffdrive"},
}


@pytest.mark.liveness
@pytest.mark.parametrize("yield_margin, arrives", [(0.4, True), (0.0, False)])
def test_robot_wedged_between_parked_robots_gets_out_when_they_yield(yield_margin, arrives):
    """A random fleet of 24 drives (not a suite seed): with yielding (the default) the two robots parked
    either side of agent 18 step aside and all 24 arrive by T; without it agent 18 never arrives."""
    res = fm.run(WEDGED_FLEET, recording=False, overrides={"controller.yield_margin": yield_margin})
    fm.assert_safe(res)
    fm.assert_no_contacts(res)
    s = res.summary
    assert (s["arrived_by_fixed_time"] == 24) == arrives, s["arrival_time_s"]
    assert (res.arrival_time_s[18] is None) == (not arrives)


DOOR_CROWD = """
name = "door_mixed"
description = "3 drives east and 3 holonomic robots west through one 1.6 m door, auto routes"
duration = 30.0
seed = 3
engine = "mujoco"

[controller]
fixed_time = 25.0
sensing_radius = 3.0
measurement_error = 0.15
input_limit = 1.5
holonomic_accel_limit = 3.0

[workspace]
box = { lo = [-7.0, -4.0], hi = [7.0, 4.0] }

[[obstacles]]
name = "wall_north"
box = { center = [0.0, 2.4], size = [0.3, 3.2], angle = 0.0 }

[[obstacles]]
name = "wall_south"
box = { center = [0.0, -2.4], size = [0.3, 3.2], angle = 0.0 }

[[agents]]
robot = "diffdrive"
start = [-5.0, -2.0, 0.0]
goal = [5.0, 2.0]
route = "auto"

[[agents]]
robot = "diffdrive"
start = [-5.0, 0.0, 0.0]
goal = [5.0, 0.0]
route = "auto"

[[agents]]
robot = "diffdrive"
start = [-5.0, 2.0, 0.0]
goal = [5.0, -2.0]
route = "auto"

[[agents]]
robot = "holonomic"
start = [5.0, -1.0]
goal = [-5.0, 1.0]
route = "auto"

[[agents]]
robot = "holonomic"
start = [5.0, 1.0]
goal = [-5.0, -1.0]
route = "auto"

[[agents]]
robot = "holonomic"
start = [5.5, 3.0]
goal = [-5.5, -3.0]
route = "auto"
"""
DOOR_WAYPOINTS = {**{f"agents[{i}].waypoints": [[-1.0, 0.0], [1.0, 0.0]] if i < 3 else [[1.0, 0.0], [-1.0, 0.0]]
                     for i in range(6)}, **{f"agents[{i}].route": "straight" for i in range(6)}}


@pytest.mark.liveness
@pytest.mark.parametrize("seed", [1, 2, 3, 4, 5])
def test_door_crowd_is_safe_and_arrives_by_T(seed):
    """Three drives east and three holonomic robots west through one 1.6 m door (a scene written for
    the session-20 review).  With ``route = "auto"`` (the straight lines pass the door, so no planned
    waypoints) a robot the crowd pushes to the wall's face beside the door re-plans from there
    (control/detour.py; seed 3 never arrived without it); with a waypoint either side of the door
    every robot arrives by T too."""
    for overrides in ({"seed": seed}, {**DOOR_WAYPOINTS, "seed": seed}):
        res = fm.run(DOOR_CROWD, recording=False, overrides=overrides)
        fm.assert_safe(res)
        fm.assert_no_contacts(res)
        fm.assert_arrives(res)


@pytest.mark.parametrize("angle_deg", [0.0, 30.0, 60.0])
def test_far_goal_keeps_its_direction_in_the_input_box(angle_deg):
    """Far from its goal a holonomic agent's preferred velocity is 15.8 m/s along the goal direction
    (the capped row's peak), not a huge one whose nearest box point is a corner (45 degrees off
    at 30 or 60 degrees before): the box clips it to within 8.3 degrees of the goal direction."""
    a = np.radians(angle_deg)
    goal = [100.0 * np.cos(a), 100.0 * np.sin(a)]
    sc = {"name": "far", "duration": 3.0, "engine": "ideal", "seed": 0,
          "controller": {"fixed_time": 20.0, "input_limit": 10.0},
          "arena": {"lo": [-5.0, -5.0], "hi": [105.0, 105.0]},
          "agents": [{"robot": "holonomic", "start": [0.0, 0.0, 0.0], "goal": goal}]}
    cmd = fm.run(sc, recording=False).trajectory["command"][50:300, 0]
    heading = np.degrees(np.arctan2(cmd[:, 1], cmd[:, 0]))
    v = 15.8 * np.array([np.cos(a), np.sin(a)])
    clipped = np.degrees(np.arctan2(*np.clip(v, -10.0, 10.0)[::-1]))  # the box's point nearest v
    assert abs(clipped - angle_deg) < 8.5
    assert np.all(np.abs(heading - angle_deg) < 9.0), (clipped, heading.min(), heading.max())
    box_speed = 10.0 / max(abs(np.cos(a)), abs(np.sin(a)))  # the box's speed along the goal direction
    assert np.all(np.linalg.norm(cmd, axis=1) > 0.97 * box_speed)


def _waypoint_legs(goal_radius: float = 0.1) -> dict:
    # one holonomic agent, nothing in the way: a 3 m leg to a waypoint, then 12 m to the goal
    return {
        "name": "legs", "duration": 8.0, "engine": "ideal", "seed": 0,
        "controller": {"fixed_time": 6.0, "input_limit": 4.0, "goal_radius": goal_radius},
        "agents": [{"robot": "holonomic", "start": [0.0, 0.0, 0.0], "goal": [3.0, 12.0],
                    "waypoints": [[3.0, 0.0]]}],
    }


def test_a_waypoint_switch_is_not_a_stall():
    # at the switch the distance to go jumps from ~0.4 m to ~12 m: over the next window that is
    # negative progress, but the agent drives on at speed; the window restarts with the target
    res = fm.run(_waypoint_legs(), recording=False)
    tr = res.trajectory
    switch = int(np.argmax(tr["waypoint"][:, 0] == 1))
    assert switch > 0, "the agent never moved on to its goal"
    speed = np.linalg.norm(np.diff(tr["point"][:, 0], axis=0), axis=1) / res.summary["control_dt_s"]
    assert np.min(speed[switch:switch + 100]) > 1.0  # driving on after the switch (rebuilt from positions)
    assert res.summary["stalls"] == 0 and not np.any(tr["stalled"]), np.flatnonzero(tr["stalled"][:, 0])[:5]
    assert res.arrival_time_s[0] is not None and res.arrival_time_s[0] <= 6.0


@pytest.mark.parametrize("d", [0.15, 0.3, 1.0, 2.0, 30.0])
def test_rate_limited_preferred_speed_is_stoppable_near_the_goal(d):
    """Within a few metres of the goal the CLF row's own preferred speed exceeds the speed from
    which a rate-limited agent can stop there; its slack coefficient is raised so that the
    preferred speed along the goal direction, with delta_1 eliminated, is the braking speed
    a (sqrt(dt^2 + 2 d / a) - dt) (control/rows.py, "Stoppable near the goal"); where it is
    already slower (0.15 m, V -> 0), and beyond braking distance (30 m: the speed cap binds), the
    coefficient is the capped one, unchanged."""
    from ftcbf_mj.control import FleetController
    from ftcbf_mj.control.params import CLF_ROW
    from ftcbf_mj.inputs import fleet_params
    from ftcbf_mj.sensing import Observations

    a, dt, r = 2.0, 0.01, 0.1
    sc = build_scene({"name": "stop", "duration": 1.0, "control_dt": dt,
                      "controller": {"holonomic_accel_limit": a, "goal_radius": r, "fixed_time": 5.0,
                                     "sensing_radius": 8.0, "input_limit": 5.0},
                      "agents": [{"robot": "holonomic", "start": [0.0, 0.0], "goal": [d, 0.0]}]})
    p = fleet_params(sc)
    obs = Observations(own_position=np.zeros((1, 2)), own_velocity=np.zeros((1, 2)), own_heading=np.zeros(1),
                       pair_i=np.zeros(0, np.int64), pair_j=np.zeros(0, np.int64),
                       est_position=np.zeros((0, 2)), est_velocity=np.zeros((0, 2)))
    qp, _ = FleetController(p).assemble(obs)
    coef = -qp.c[0, CLF_ROW]
    c = sc.agents[0].controller
    V = d * d - r * r
    gnorm = 2.0 * d
    a12 = c.mu * math.pi / (2.0 * c.fixed_time)
    decay = a12 * V ** (1.0 + 1.0 / c.mu) + a12 * V ** (1.0 - 1.0 / c.mu)

    def preferred(cf: float) -> float:  # argmin_s 1/2 w_u s^2 + q delta(s) + 1/2 w_1 delta(s)^2
        k = gnorm / cf
        return (c.clf_linear_cost * k + c.weight_clf * k * decay / cf) / (c.weight_input + c.weight_clf * k * k)

    s_goal = a * (math.sqrt(dt * dt + 2.0 * d / a) - dt)
    capped = min(V, 2.0 * math.sqrt(c.weight_clf / c.weight_input) * d)  # "Far goals"
    if s_goal >= p.speed_cap[0]:  # beyond braking distance the speed cap's rows bind: no stopping raise,
        # only the direction cap's (holonomic): preferred speed max(1.1 u_max, q / (2 sqrt(w_u w_1))) along +x
        v_dir = max(1.1 * c.input_limit, c.clf_linear_cost / (2.0 * math.sqrt(c.weight_input * c.weight_clf)))
        assert d > 2.0 and v_dir > s_goal and preferred(coef) == pytest.approx(v_dir, rel=1e-6)
    elif preferred(capped) <= s_goal:
        assert d < 0.2 and coef == pytest.approx(capped, rel=1e-12)
    else:
        assert preferred(capped) > 1.5 * s_goal  # without the raise: too fast to stop
        assert coef > capped and preferred(coef) == pytest.approx(s_goal, rel=1e-6)


# --------------------------------------------------------------------------------------
# the shortest arrival along a route (waypoints given, or route = "auto")
# --------------------------------------------------------------------------------------

SWITCH = 0.4  # m: the controller moves on within this of a waypoint (control/params.WAYPOINT_SWITCH_RADIUS)


def _detour(waypoints: list, accel: float = 0.0, u_max: float = 10.0) -> dict:
    # a holonomic point from (0, 0) to (10, 0), no speed cap unless rate-limited (speed_limit then 10 m/s)
    c = {"fixed_time": 30.0, "input_limit": u_max, "holonomic_accel_limit": accel}
    if accel > 0:
        c["speed_limit"] = 10.0
    return {"name": "detour", "duration": 31.0, "engine": "ideal", "controller": c,
            "agents": [{"robot": "holonomic", "start": [0.0, 0.0, 0.0], "goal": [10.0, 0.0], "waypoints": waypoints}]}


def test_shortest_arrival_follows_explicit_waypoints():
    from ftcbf_mj.control.params import WAYPOINT_SWITCH_RADIUS

    assert WAYPOINT_SWITCH_RADIUS == SWITCH
    # U detour (0,0) -> (0,5) -> (10,5) -> (10,0): 20 m of axis-aligned legs at the box's 10 m/s each;
    # a path through the 0.4 m switch discs cuts each right-angle corner by at most 0.4 |u_in - u_out| =
    # 0.4 sqrt 2, the goal disc 0.1 m; the straight line (the old bound) was 9.9 m, 0.99 s
    sa = shortest_arrival(build_scene(_detour([[0.0, 5.0], [10.0, 5.0]])))
    t = (5.0 + 10.0 + 5.0 - 2 * SWITCH * math.sqrt(2.0) - 0.1) / 10.0
    assert sa["t_min"][0] == pytest.approx(t, rel=1e-12) and t > 1.8
    assert sa["dist"][0] == pytest.approx(20.0 - 2 * SWITCH * math.sqrt(2.0) - 0.1, rel=1e-12)
    assert sa["binding"][0] == "input_limit"
    # legs off the axes, each at its own box speed 10 / max(|e_x|, |e_y|): (1, 4) at 10 sqrt 17 / 4 m/s,
    # (8, 0) at 10 m/s, (1, -4) again; in the max norm each corner turns from y to x (sqrt 2 x 0.4 saved)
    sa = shortest_arrival(build_scene(_detour([[1.0, 4.0], [9.0, 4.0]])))
    legs = [(1.0, 4.0), (8.0, 0.0), (1.0, -4.0)]
    at_top = sum(math.hypot(x, y) / (10.0 * math.hypot(x, y) / max(abs(x), abs(y))) for x, y in legs)
    t = at_top - (2 * SWITCH * math.sqrt(2.0) + 0.1) / 10.0
    assert sa["t_min"][0] == pytest.approx(t, rel=1e-12)
    assert sa["dist"][0] / sa["speed"][0] == pytest.approx(t, rel=1e-12)  # the route's mean speed
    # rate-limited (3 m/s^2, box 1.5 m/s): the ramp once, 1.5 / (2 x 3) s, the same on every leg
    sa = shortest_arrival(build_scene(_detour([[0.0, 5.0], [10.0, 5.0]], accel=3.0, u_max=1.5)))
    assert sa["t_min"][0] == pytest.approx((20.0 - 2 * SWITCH * math.sqrt(2.0) - 0.1) / 1.5 + 1.5 / 6.0, rel=1e-12)


def test_shortest_arrival_never_under_the_straight_line():
    # a waypoint on the straight line: the corner bound would cut 0 and the goal 0.1 m; a slight bend
    # whose corner allowance exceeds its extra length keeps the straight line's 9.9 m
    for w in ([[5.0, 0.0]], [[5.0, 0.05]]):
        assert shortest_arrival(build_scene(_detour(w)))["t_min"][0] == pytest.approx(0.99, rel=1e-12)


def test_the_straight_lines_max_norm_floor_is_a_lower_bound():
    # (0, 0) -> (4, 3.999) -> (8, 6), goal radius 0.1, box 10 m/s: both legs x-dominant, so any path
    # into the goal disc has max-norm length >= 8 - 0.1 = 7.9 m, and the route's own bound is 7.9 m too
    # (its Euclidean bound, 9.9007 m, just beats the straight line's 9.9); the straight line's
    # d e = 9.9 x 0.8 = 7.92 m is no floor: the point (7.9, 6) of the goal disc is 7.9 m away in the max norm
    d = {"name": "diag", "duration": 31.0, "engine": "ideal", "controller": {"fixed_time": 30.0, "input_limit": 10.0},
         "agents": [{"robot": "holonomic", "start": [0.0, 0.0, 0.0], "goal": [8.0, 6.0], "waypoints": [[4.0, 3.999]]}]}
    assert shortest_arrival(build_scene(d))["t_min"][0] == pytest.approx(7.9 / 10.0, rel=1e-12)


def _walled(T: float, route: str = "auto") -> dict:
    # a holonomic robot (1.5 m/s box, no rate limit) 2 m from its goal behind a 4 m wall: the straight
    # line takes 1.9 / 1.5 = 1.27 s, the planned route round the wall's end is mostly along y
    return {"name": "walled", "duration": 4.0, "engine": "ideal",
            "controller": {"fixed_time": T, "input_limit": 1.5},
            "obstacles": [{"name": "wall", "box": {"center": [0.0, 0.0], "size": [0.4, 4.0]}}],
            "agents": [{"start": [-1.0, 0.0], "goal": [1.0, 0.0], "route": route}]}


def test_auto_route_warns_on_a_T_only_the_straight_line_would_make():
    sc = build_scene(_walled(3.0))
    a = sc.agents[0]
    assert a.waypoints  # planned by the reader: what the controller follows
    stops = np.vstack([[-1.0, 0.0], np.array(a.waypoints), [1.0, 0.0]])
    # the route's own lower bound, rebuilt: max-norm legs at 1.5 m/s, less the switch discs' and the goal's cut
    d = np.diff(stops, axis=0)
    axis = np.argmax(np.abs(d), axis=1)
    g = np.zeros_like(d)
    g[np.arange(len(d)), axis] = np.sign(d[np.arange(len(d)), axis])
    turn = np.linalg.norm(g - np.vstack([g[1:], [0.0, 0.0]]), axis=1)
    t_route = (np.abs(d).max(axis=1).sum() - SWITCH * turn[:-1].sum() - 0.1 * turn[-1]) / 1.5
    t_straight = 1.9 / 1.5
    assert shortest_arrival(sc)["t_min"][0] == pytest.approx(t_route, rel=1e-9)
    assert t_route > t_straight + 1.0
    T = 0.5 * (t_straight + t_route)
    late = [m for m in _warnings(_walled(T)) if "unreachable before T" in m]
    assert late and "agents[0].goal" in late[0] and "m along its route at most" in late[0], late
    assert f"takes at least {t_route:.3g} s" in late[0], late
    assert not [m for m in _warnings(_walled(t_route + 0.05)) if "unreachable" in m]
    # and it is a lower bound: the run itself takes longer (ideal engine, T = 3 s)
    arr = fm.run(_walled(3.0), recording=False).arrival_time_s[0]
    assert arr is not None and arr >= t_route


def _four_way_mixed() -> dict:
    """16 robots at a 4-way intersection, two lanes each way (0.6 and 1.8 m right of the centre line), a
    holonomic robot (the default 10 m/s input box) 2 m ahead of a differential drive in each lane."""
    agents = []
    for ex, ey in ((1, 0), (-1, 0), (0, 1), (0, -1)):
        side = np.array([ey, -ex], float)
        yaw = math.atan2(ey, ex)
        for lane in (0.6, 1.8):
            for robot, back in (("holonomic", 9.0), ("diffdrive", 11.0)):
                start = -back * np.array([ex, ey], float) + lane * side
                goal = back * np.array([ex, ey], float) + lane * side
                agents.append({"robot": robot, "start": [*start.tolist(), yaw], "goal": goal.tolist()})
    return {"name": "four_way_mixed", "duration": 40.0, "seed": 3, "engine": "mujoco",
            "controller": {"fixed_time": 25.0, "measurement_error": 0.15, "sensing_radius": 2.5}, "agents": agents}


@pytest.mark.liveness
def test_fast_holonomic_robots_leave_the_drives_room_at_an_intersection():
    """A mixed 4-way intersection written from the defaults (docs/estimation.md, "Mixed fleets: the
    stronger braker leaves room"): holonomic robots at up to 10 m/s first sensed by differential drives at
    R_s = 2.5 m.  With pair_braking = "asymmetric" (the default) at most 0.1 % of the QPs fall back (8 of
    64 000 measured) and at most half as many as with "symmetric" (44, every one a drive's pair row);
    both safe, every robot in by T."""
    fallbacks = {}
    for mode in ("asymmetric", "symmetric"):
        res = fm.run(_four_way_mixed(), recording=False, overrides={"controller.pair_braking": mode})
        fm.assert_safe(res)
        fm.assert_no_contacts(res)
        s = res.summary
        assert s["arrived_by_fixed_time"] == 16, (mode, s["arrival_time_s"])
        assert s["qp_fallbacks_by_cause"]["pair"] == s["qp_failures"], s["qp_fallbacks_by_cause"]
        fallbacks[mode] = s["qp_failures"]
        if mode == "asymmetric":
            assert s["qp_failures"] <= 0.001 * s["qp_solves"], (s["qp_failures"], s["qp_solves"])
    assert fallbacks["asymmetric"] <= 0.5 * fallbacks["symmetric"], fallbacks


@pytest.mark.liveness
def test_mixed_circle_of_24_falls_back_on_at_most_a_tenth_of_a_percent():
    """Liveness seed 187, a circle of 24 mixed robots (input box 5 m/s): 559 of 51 840 QPs fell back with
    pair_braking = "symmetric" (1.08 %), all drives' rows against holonomic robots; 4 with "asymmetric"."""
    r = liveness.run_seed(187, engine="mujoco")
    assert r["safe"], r
    assert r["fallbacks"] <= 0.001 * r["n_agents"] * round(liveness.scene_for_seed(187)["duration"] / 0.01), r


def _run_suite_seed(seed: int) -> tuple[dict, fm.Result, np.ndarray]:
    """The liveness suite's scene of ``seed`` run on MuJoCo without its warnings: the scene's data,
    the result and the (N, 2) goals."""
    data = liveness.scene_for_seed(seed)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        res = fm.run(data, recording=False)
    return data, res, np.array([a["goal"] for a in data["agents"]])


def test_a_deadlocked_robot_near_its_goal_does_not_orbit_it():
    """Liveness seed 126 (11 holonomic robots, input box 5 m/s): agent 9, 0.2 m from its goal and
    deadlocked beside a parked neighbour, orbited the goal at the box's 7.07 m/s from 3.0 to 6.75 s
    when the bias scaled with the CLF row's slack pull, which grows like 1 / V near the goal.  With
    the bias at most b times the row's preferred speed (control/deadlock.py) a robot deadlocked
    within 0.5 m of its goal commands more than 1 m/s for at most 0.2 s in all (401 control steps,
    4 s, before; agent 9 now arrives at 3.11 s, 7.19 s before), and every robot is in by T."""
    data, res, goals = _run_suite_seed(126)
    tr = res.trajectory
    arrival = np.array([np.inf if a is None else a for a in res.arrival_time_s])
    near = np.linalg.norm(tr["point"] - goals[None], axis=2) < 0.5
    fast = np.linalg.norm(tr["command"], axis=2) > 1.0
    orbit = near & fast & tr["deadlocked"] & (tr["t"][:, None] < arrival[None, :])
    assert orbit.sum() <= 20, (int(orbit.sum()), [(int(k), int(i)) for k, i in zip(*np.nonzero(orbit))][:5])
    fm.assert_safe(res)
    fm.assert_arrives(res)


@pytest.mark.liveness
def test_a_bias_episode_does_not_carry_its_robot_away():
    """Liveness seed 81 (20 holonomic robots, input box 1 m/s, R_s = 2.5 m): agent 19's bias
    episode pulled it into the path of agent 0, which crossed on its right, and the pair row then let
    it move only along agent 0: the two went 4 s side by side and agent 19 was carried 2.9 m farther
    from its goal before the time-out ended the episode.  An episode now ends once its robot is
    0.4 R_s farther from its goal than where it began (control/deadlock.py): over every episode of
    every robot the distance to go (2 V / |grad V|) grows by at most that, and one step's motion."""
    data, res, goals = _run_suite_seed(81)
    tr = res.trajectory
    r = np.array([a.get("goal_radius", data["controller"].get("goal_radius", 0.1)) for a in data["agents"]])
    d = np.maximum(np.linalg.norm(tr["point"] - goals[None], axis=2), 1e-9)
    togo = d - r[None] ** 2 / d  # 2 V / |grad V| for V = d^2 - r^2
    bound = 0.4 * data["controller"]["sensing_radius"] + 2.0 * data["controller"]["input_limit"] * 0.01
    worst = 0.0
    for i in range(d.shape[1]):
        on = tr["deadlocked"][:, i].astype(int)
        starts = np.flatnonzero(np.diff(np.r_[0, on]) == 1)
        ends = np.flatnonzero(np.diff(np.r_[on, 0]) == -1)
        for a, b in zip(starts, ends):
            worst = max(worst, float(togo[a:b + 1, i].max() - togo[a, i]))
    assert 0.5 < worst <= bound, worst  # episodes do carry robots (it fails at 2.9 m on the code before)
    fm.assert_safe(res)


def test_warns_when_the_run_ends_before_an_agent_can_arrive():
    data = _diffdrive(20.0, R=3.0) | {"duration": 3.0}  # 6 m at about 1.5 m/s: T fine, 3 s too short
    msgs = [m for m in _warnings(data) if ": duration: " in m]
    assert len(msgs) == 1 and "ends the run before agent_0 can arrive" in msgs[0], _warnings(data)
    t_min = shortest_arrival(build_scene(data | {"duration": 12.0}))["t_min"][0]
    assert f"at least {t_min:.3g} s" in msgs[0] and 3.0 < t_min < 20.0
    assert not [m for m in _warnings(data | {"duration": 12.0}) if ": duration: " in m]


def _four_way_drives(T: float) -> dict:
    """12 differential drives at a 4-way intersection, three abreast per arm, 1.2 m apart, starting 6 m
    out and crossing to the opposite side (benchmarks/liveness/four_way.py, case 2; default controller,
    sensing_radius 1.5 m, so the automatic speed cap of 0.693 m/s sets the pace)."""
    agents = []
    for ex, ey in ((1, 0), (0, 1), (-1, 0), (0, -1)):
        for m in range(3):
            off = (m - 1) * 1.2
            agents.append({"robot": "diffdrive", "start": [round(-ex * 6.0 - ey * off, 3), round(-ey * 6.0 + ex * off, 3),
                                                           round(math.atan2(ey, ex), 4)],  # as the script writes them
                           "goal": [round(ex * 6.0 - ey * off, 3), round(ey * 6.0 + ex * off, 3)]})
    return {"name": "four_way_drives", "duration": T + 10.0, "engine": "mujoco",
            "controller": {"fixed_time": T, "sensing_radius": 1.5}, "agents": agents}


@pytest.mark.liveness
def test_drives_swept_sideways_at_an_intersection_end_their_bias_episode_and_arrive_by_T():
    """The three robots of the left-hand lanes stall where the arms meet, and the roundabout the
    right-hand bias forms sweeps them sideways at the speed cap: on the code before the excursion rule
    (control/deadlock.py) agent 2 went 2.8 m south in 4 s with its goal due east, and two robots arrived
    after T = 29.8 s (last 32.49 s).  An episode now ends once its robot has travelled 0.6 R_s without
    getting nearer its goal, and the next one pulls to the left: every robot is in by T (the last at
    26.54 s measured) and the events name the side of each episode."""
    T = 29.8
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # the speed-cap warning
        res = fm.run(_four_way_drives(T), recording=False)
    fm.assert_safe(res)
    fm.assert_no_contacts(res)
    assert res.summary["arrived_by_fixed_time"] == 12, res.arrival_time_s
    sides = [e.message.rsplit(": ", 1)[1] for e in res.events if e.kind == "deadlock"]
    assert "left-hand bias on" in sides and "right-hand bias on" in sides, sides


def test_random_start_headings_keep_the_layout_and_turn_the_starts():
    """``--headings random`` changes only the start headings, from a stream of the seed's own: the
    same family, fleet, starts and goals as the seed's default scene (whose starts face their goals),
    the same headings on a second draw, and T at least as long (t_min runs from the controlled point, ahead of
    the axle: a drive facing its goal has it nearest)."""
    for seed in (3, 4, 71, 106):
        faced = liveness.scene_for_seed(seed)
        turned = liveness.scene_for_seed(seed, headings="random")
        assert turned == liveness.scene_for_seed(seed, headings="random")
        assert faced["name"] == turned["name"]
        for a, b in zip(faced["agents"], turned["agents"]):
            assert a["start"][:2] == b["start"][:2] and a["goal"] == b["goal"] and a["robot"] == b["robot"]
            yaw = math.atan2(a["goal"][1] - a["start"][1], a["goal"][0] - a["start"][0])
            assert a["start"][2] == pytest.approx(yaw)
            if a["robot"] == "diffdrive":
                assert b["fixed_time"] >= a["fixed_time"]
        yaws = np.array([b["start"][2] for b in turned["agents"]])
        assert np.all(np.abs(yaws) <= math.pi) and np.ptp(yaws) > 1.0
    with pytest.raises(ValueError, match="headings 'sideways' is unknown"):
        liveness.scene_for_seed(3, headings="sideways")


@pytest.mark.parametrize("dist, angle_deg", [(3.0, 30.0), (10.0, 45.0), (1.0, 135.0), (3.0, 90.0)])
def test_a_lone_drive_turns_toward_a_goal_off_its_heading_and_arrives_by_the_advised_T(dist, angle_deg):
    """A differential drive alone, its goal ``angle_deg`` off its heading: with the forward vertex of
    its wheel diamond the QP drove it on along its heading and round late (3 m at 30 degrees: 6.43 s
    against an advised T of 4.8 s; docs/liveness.md, section 25).  With the drive's direction cap
    (control/rows.py, "Turning toward the goal") it arrives by the advised T on MuJoCo, and its
    heading turns toward the goal within the first second."""
    a = math.radians(angle_deg)
    goal = [round(dist * math.cos(a), 4), round(dist * math.sin(a), 4)]
    data = {"name": "lone_drive", "engine": "mujoco", "duration": 1e3, "controller": {"fixed_time": 1e3},
            "arena": {"lo": [-5.0, -5.0], "hi": [15.0, 15.0]},
            "agents": [{"robot": "diffdrive", "start": [0.0, 0.0, 0.0], "goal": goal}]}
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        T = float(advised_lone_time(shortest_arrival(build_scene(data)))[0])
        data["controller"]["fixed_time"], data["duration"] = T, T + 1.0
        res = fm.run(data, recording=False)
    assert res.arrival_time_s[0] is not None and res.arrival_time_s[0] <= T, (res.arrival_time_s[0], T)
    tr = res.trajectory
    k = int(np.searchsorted(tr["t"], min(1.0, 0.5 * T)))
    off = lambda th: abs(math.remainder(a - th, 2 * math.pi))  # noqa: E731
    assert off(float(tr["heading"][k, 0])) < off(0.0) - math.radians(10), (math.degrees(float(tr["heading"][k, 0])), angle_deg)


@pytest.mark.liveness
@pytest.mark.parametrize("seed", [30, 45, 120, 143, 155, 290, 311])
def test_far_drives_with_random_start_headings_arrive_by_T(seed):
    """The far-goal seeds of the suite's drive and mixed fleets with ``headings = "random"`` that had a drive
    late (20-300 m, arrival up to 1.39 t_min against T = 1.3 t_min + 2 s): a drive whose goal was less
    than 56 degrees off its heading drove on along it and curved round late.  Since a drive with nothing in
    sight turns toward its goal (docs/liveness.md, section 25) every agent is in by T."""
    r = liveness.run_seed(seed, engine="mujoco", headings="random")
    assert r["family"] == "far" and r["headings"] == "random"
    assert r["safe"], r
    assert r["arrived_by_T"] == r["n_agents"], r
