"""results.py: summary.json, trajectory.npz and events.jsonl, and the figures in them, checked
against the run's own arrays."""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest

from ftcbf_mj.cli import main
from ftcbf_mj.results import input_violations, safety_verdict, summarize, trajectory_arrays, write_outputs
from ftcbf_mj.scene import load_scene
from ftcbf_mj.simulation import simulate
from ftcbf_mj.steps import step_array_names
from scene_texts import GOOD, UNSAFE_SCENE, write_scene


def test_run_writes_outputs_and_check_passes(tmp_path, capsys):
    p = write_scene(tmp_path, GOOD)
    out = tmp_path / "run"
    code = main(["run", str(p), "--out", str(out), "--engine", "ideal", "--check", "--no-recording", "--quiet"])
    assert code == 0
    s = json.loads((out / "summary.json").read_text())
    for key in ("scene", "engine", "seed", "n_agents", "duration_s", "steps", "safety_distance_m", "min_pair_distance_m",
                "collisions", "safe_set_violations", "goals_reached", "arrival_time_s", "fixed_time_s",
                "fixed_time_consistency", "theorem2_iii", "total_path_length_m", "total_path_length_coarse_m",
                "command_reversal_fraction", "max_input_norm", "input_limit_violations",
                "qp_solves", "qp_failures", "wall_time_s", "real_time_factor", "controller_us_per_agent_step"):
        assert key in s, key
    import numpy as np

    tr = np.load(out / "trajectory.npz")
    S, N = s["steps"], s["n_agents"]
    assert tr["t"].shape == (S,) and tr["position"].shape == (S, N, 2) and tr["heading"].shape == (S, N)
    assert tr["command"].shape == (S, N, 2) and tr["goal"].shape == (N, 2) and tr["delta1"].shape == (S, N)
    assert tr["qp_status"].shape == (S, N) and tr["cooperative"].shape == (N,)


# --------------------------------------------------------------------------------------
# the figures of a real (short) run, recomputed from its arrays
# --------------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def crossing_data():
    """Three holonomic agents crossing on the ideal engine (0.8 s): RunData and its summary."""
    scene = load_scene({"name": "three", "duration": 0.8, "engine": "ideal", "seed": 4,
                        "controller": {"measurement_error": 0.1, "input_limit": 4.0},
                        "agents": [{"start": [-1.5, 0.0], "goal": [1.5, 0.0]},
                                   {"start": [1.5, 0.1], "goal": [-1.5, 0.1]},
                                   {"start": [0.0, -2.0], "goal": [0.0, -1.0]}]})
    run = simulate(scene)
    return run, summarize(run)


def test_summary_figures_match_the_arrays(crossing_data):
    run, s = crossing_data
    S, N = run.steps_done, run.scene.n_agents
    assert s["steps"] == S == 80 and s["n_agents"] == N == 3
    # arrival: the first step whose V <= 0, by a plain scan
    for i in range(N):
        first = next((round(float(run.t[k]), 9) for k in range(S) if run.V[k, i] <= 0), None)
        assert s["arrival_time_s"][i] == first, i
    assert s["goals_reached"] == sum(a is not None for a in s["arrival_time_s"]) >= 1
    steps = np.linalg.norm(np.diff(run.position, axis=0), axis=2)
    assert s["path_length_m"] == pytest.approx(steps.sum(axis=0).tolist(), rel=1e-12)
    assert s["total_path_length_m"] == pytest.approx(steps.sum(), rel=1e-12)
    d = min(np.linalg.norm(run.position[k, i] - run.position[k, j])
            for k in range(S) for i in range(N) for j in range(i + 1, N))
    assert s["min_pair_distance_control_steps_m"] == pytest.approx(d, rel=1e-12)
    assert s["qp_solves"] == S * N and s["qp_failures"] == int(np.sum(run.qp_status != 0))
    assert s["max_input_norm"] == pytest.approx(np.linalg.norm(run.command, axis=2).max(), rel=1e-12)
    assert s["events"] == {k: sum(e.kind == k for e in run.events) for k in s["events"]}
    assert s["events"]["goal_reached"] == s["goals_reached"]


def test_input_violations_count_agent_steps_over_the_box(crossing_data):
    run, s = crossing_data
    count, worst = input_violations(run)
    assert count == 0 == s["input_limit_violations"] and worst < 1e-6  # at the box edge within rounding
    cmd = run.command.copy()
    cmd[5, 1] = [4.5, 0.0]  # 0.5 m/s over the 4 m/s box on one axis
    cmd[7, 2] = [-4.0, 4.25]
    count, worst = input_violations(dataclasses.replace(run, command=cmd))
    assert count == 2 and worst == pytest.approx(0.5)


def test_verdict_of_a_blind_pair_names_what_went_wrong():
    run = simulate(load_scene(UNSAFE_SCENE))
    s = summarize(run)
    problems = safety_verdict(s, run)
    assert s["min_pair_distance_uncovered_m"] < 0.5 and s["collisions"] >= 1
    assert any("both ignore others" in p for p in problems), problems
    assert any("collision event(s), 0 on covered pairs" in p for p in problems), problems


def test_outputs_hold_every_step_array_and_the_summary_comes_last(crossing_data, tmp_path):
    run, s = crossing_data
    write_outputs(tmp_path, run, s)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["events.jsonl", "summary.json", "trajectory.npz"]
    tr = np.load(tmp_path / "trajectory.npz")
    assert list(tr.files) == list(trajectory_arrays(run))
    for name in step_array_names():
        np.testing.assert_array_equal(tr[name], getattr(run, name), err_msg=name)
    np.testing.assert_array_equal(tr["goal"], [a.goal for a in run.scene.agents])
    assert json.loads((tmp_path / "summary.json").read_text()) == json.loads(json.dumps(s))
    logged = [json.loads(x) for x in (tmp_path / "events.jsonl").read_text().splitlines()]
    assert [(e["step"], e["kind"]) for e in logged] == [(e.step, e.kind) for e in run.events]


def test_check_fails_an_agent_that_arrives_after_its_T():
    """--check asks for arrival by T, the paper's promise: a goal 30 m away at 10 m/s cannot be
    reached by T = 2 s; the agent arrives later, and the verdict names it with both times."""
    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # validate's "unreachable before T" warning
        sc = load_scene({"name": "late", "duration": 6.0, "engine": "ideal",
                         "controller": {"fixed_time": 2.0, "input_limit": 10.0},
                         "arena": {"lo": [-5.0, -5.0], "hi": [35.0, 5.0]},
                         "agents": [{"start": [0.0, 0.0], "goal": [30.0, 0.0]}]})
    run = simulate(sc, engine="ideal")
    summary = summarize(run)
    t = summary["arrival_time_s"][0]
    assert t is not None and t > 2.0
    problems = safety_verdict(summary, run)
    assert problems == [f"1 agent(s) arrived after their fixed time T: agent_0 at {t:.2f} s (T = 2 s)"]
    summary["arrival_time_s"][0] = 1.5  # the same run arriving by T passes
    assert safety_verdict(summary, run) == []


def test_times_are_written_to_the_nanosecond():
    """k dt as a float product (0.1 + 0.2 = 0.30000000000000004) is written as 0.3; inf and nan as null."""
    from ftcbf_mj.results import _time
    assert _time(0.1 + 0.2) == 0.3 and repr(_time(5.8100000000000005)) == "5.81"
    assert _time(float("inf")) is None and _time(float("nan")) is None
    assert _time(3.0) == 3.0
