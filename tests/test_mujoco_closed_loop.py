"""Closed-loop MuJoCo runs under the real controller: safety, velocity tracking, wheel limits, determinism.

Each run is a few seconds of two or three robots (the whole file takes well under a
minute).  The tracking bound is the one stated in assets/README.md ("Tracking error and
safety margin"): with the acceleration-aware input rows the controlled point of a
differential-drive robot moves with its command to within 0.15 m/s (measured maximum
on the shipped scenes: 0.10 m/s; p99 0.03-0.05 m/s).
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from ftcbf_mj.api import run

DIFFDRIVE_TRACKING_BOUND = 0.15  # m/s, README "Tracking error and safety margin"
MAX_WHEEL_SPEED = 25.0  # rad/s, default diffdrive robot


def crossing(duration: float = 10.0, seed: int = 2, **controller) -> dict:
    """Two differential-drive robots crossing head-on (with a small offset) through the origin."""
    ctrl = {"fixed_time": 9.0, "safety_distance": 0.5, "sensing_radius": 3.0, "measurement_error": 0.1,
            "solver": "batched", **controller}
    return {
        "name": "dd_crossing",
        "duration": duration,
        "seed": seed,
        "control_dt": 0.01,
        "physics_dt": 0.002,
        "controller": ctrl,
        "agents": [
            {"robot": "diffdrive", "start": [-3.0, 0.05, 0.0], "goal": [3.0, 0.05]},
            {"robot": "diffdrive", "start": [3.0, -0.05, math.pi], "goal": [-3.0, -0.05]},
        ],
    }


@pytest.fixture(scope="module")
def crossing_run():
    return run(crossing(), engine="mujoco", recording=False)


def test_two_diffdrive_robots_crossing_stay_safe(crossing_run):
    s = crossing_run.summary
    assert s["collisions"] == 0
    assert s["min_pair_distance_m"] >= 0.5  # every physics step, true centres
    assert s["goals_reached"] == 2
    assert s["input_limit_violations"] == 0
    # the pair really interacted: the robots had to pass each other within the sensing range
    assert s["min_pair_distance_m"] < 1.5


def test_controlled_point_moves_with_the_command(crossing_run):
    tr = crossing_run.trajectory
    point, command = np.asarray(tr["point"]), np.asarray(tr["command"])
    dt = float(tr["t"][1] - tr["t"][0])
    realised = np.diff(point, axis=0) / dt  # velocity of each point over each control period
    err = np.linalg.norm(realised - command[:-1], axis=2)
    assert np.max(err) <= DIFFDRIVE_TRACKING_BOUND, f"tracking error {np.max(err):.3f} m/s"
    # and the run's own figure agrees with the finite differences
    assert crossing_run.summary["tracking_error_max"] <= DIFFDRIVE_TRACKING_BOUND
    # the robots did move fast (not a trivially small error at rest)
    assert np.max(np.linalg.norm(command, axis=2)) > 1.0


def test_wheel_limit_rows_hold_over_a_real_run():
    # speed_limit above the robot's top speed: the wheel-limit rows themselves must bind
    res = run(crossing(duration=4.0, speed_limit=5.0, sensing_radius=6.0), engine="mujoco", recording=False)
    wheel = np.abs(np.asarray(res.trajectory["wheel_speed"]))
    assert wheel.max() <= MAX_WHEEL_SPEED + 1e-6
    assert wheel.max() >= 0.95 * MAX_WHEEL_SPEED  # the limit was reached, so the rows were active
    assert res.summary["input_limit_violations"] == 0
    assert res.summary["collisions"] == 0


def test_acceleration_rows_bound_the_change_of_wheel_targets(crossing_run):
    wheel = np.asarray(crossing_run.trajectory["wheel_speed"])
    step = np.abs(np.diff(wheel, axis=0)).max()
    # diffdrive_accel_limit 2.5 m/s^2 at the rim, r = 0.08 m, dt = 0.01 s: 0.3125 rad/s per period
    # (the targets are recomputed at the new heading, so allow the heading change's share)
    assert step <= 2.5 * 0.01 / 0.08 + 0.05


def test_same_seed_gives_identical_trajectories():
    a = run(crossing(duration=2.0, seed=7), engine="mujoco", recording=False)
    b = run(crossing(duration=2.0, seed=7), engine="mujoco", recording=False)
    for key in ("position", "heading", "point", "command", "wheel_speed"):
        assert np.array_equal(np.asarray(a.trajectory[key]), np.asarray(b.trajectory[key])), key


def test_mixed_pair_with_holonomic_rate_rows():
    sc = crossing(duration=10.0, holonomic_accel_limit=3.0, input_limit=1.5)
    sc["agents"][1]["robot"] = "holonomic"
    res = run(sc, engine="mujoco", recording=False)
    s = res.summary
    assert s["collisions"] == 0 and s["min_pair_distance_m"] >= 0.5 and s["goals_reached"] == 2
    cmd = np.asarray(res.trajectory["command"])[:, 1]
    # each component of the holonomic command changes by at most a dt = 0.03 m/s per period
    assert np.abs(np.diff(cmd, axis=0)).max() <= 3.0 * 0.01 + 1e-9
