"""The public API and the pytest plugin, used the way a user would use them."""

from __future__ import annotations

import textwrap

import numpy as np
import pytest

import ftcbf_mj as fm

pytest_plugins = ["pytester"]

SAFE_SCENE = """
name = "crossing_pair"
duration = 4.0
engine = "ideal"
[controller]
fixed_time = 4.0
[[agents]]
start = [0.0, 0.0]
goal = [6.0, 0.0]
[[agents]]
start = [6.0, 0.1]
goal = [0.0, 0.1]
"""

UNSAFE_SCENE = """
name = "blind_pair"
duration = 3.0
engine = "ideal"
[[agents]]
start = [0.0, 0.0]
goal = [6.0, 0.0]
avoids_agents = false
[[agents]]
start = [6.0, 0.0]
goal = [0.0, 0.0]
avoids_agents = false
"""


def test_public_api_is_listed_and_private_names_are_not():
    assert "run" in fm.__all__ and "load_scene" in fm.__all__ and "assert_safe" in fm.__all__
    assert "simulate" not in fm.__all__
    with pytest.raises(AttributeError):
        fm.simulate  # noqa: B018


def test_load_from_string_dict_and_overrides():
    s1 = fm.load_scene(SAFE_SCENE)
    s2 = fm.load_scene({"duration": 4.0, "agents": [{"start": [0, 0], "goal": [6, 0]}]})
    assert s1.n_agents == 2 and s2.n_agents == 1
    s3 = fm.with_overrides(s1, {"controller.measurement_error": 0.05})
    assert all(a.controller.measurement_error == 0.05 for a in s3.agents)
    assert all(a.controller.measurement_error == 0.2 for a in s1.agents)


def test_run_result_has_arrays_margins_and_stats(tmp_path):
    res = fm.run(SAFE_SCENE, out_dir=tmp_path / "run", recording=False)
    assert res.ok and res.safe
    S, N = res.summary["steps"], res.summary["n_agents"]
    assert res.trajectory["position"].shape == (S, N, 2)
    assert res.agent_margins().shape == (S, N)
    i, j, d = res.pair_distances()
    assert d.shape == (S, 1) and np.min(d) == pytest.approx(res.summary["min_pair_distance_control_steps_m"])
    assert all(t is not None and t < 4.0 for t in res.arrival_time_s)
    assert res.summary["qp_solves"] == S * N
    again = fm.load_result(tmp_path / "run")
    np.testing.assert_array_equal(again.trajectory["position"], res.trajectory["position"])


@pytest.mark.parametrize(
    "kwargs,expected",
    [
        ({"engine": "warp"}, "engine: must be 'mujoco' or 'ideal'"),
        ({"solver": "cvx"}, "solver: must be 'osqp' or 'batched'"),
        ({"controller": "mpc"}, "controller: must be one of 'distributed', 'centralized', 'orca'"),
        ({"seed": -1}, "seed: must be an integer >= 0"),
        ({"overrides": {"controller.safety_distance": 0}}, "controller.safety_distance: must be > 0"),
        ({"overrides": {"controller.typo": 1}}, "controller.typo: unknown key"),
        ({"barriers": ["not a barrier"]}, "barriers: must be Barrier objects"),
        ({"barriers": [fm.circle_obstacle("rock", [0.0, 0.0], 0.5)]}, "starts outside this safe set"),
    ],
)
def test_api_validation_gives_the_cli_messages(kwargs, expected):
    with pytest.raises(fm.SceneError) as exc:
        fm.run(SAFE_SCENE, recording=False, **kwargs)
    assert expected in str(exc.value)
    assert "\n" not in str(exc.value)


def test_api_rejects_wrong_source_type():
    with pytest.raises(fm.SceneError, match="must be a path, a TOML string or a dict"):
        fm.load_scene(42)


def test_assertion_messages_name_pair_time_and_margin():
    res = fm.run(UNSAFE_SCENE, recording=False)
    with pytest.raises(AssertionError) as exc:
        fm.assert_safe(res, margin=0.05)
    msg = str(exc.value)
    assert "agent_0 and agent_1" in msg and "at t = " in msg and "margin 0.05 m" in msg and "short by" in msg
    with pytest.raises(AssertionError, match="agent_0 and agent_1 bodies overlap"):
        fm.assert_no_contacts(res)
    fm.assert_safe(res, covered_only=True)  # the theory owes nothing to two blind agents


def test_user_goal_set_and_nominal_velocity_enter_the_qp():
    scene = fm.load_scene({"duration": 3.0, "engine": "ideal",
                           "agents": [{"start": [0.0, 0.0], "goal": [5.0, 0.0]}]})
    # goal set: a vertical band 4 <= x <= 6 reached anywhere along it (V = (x-5)^2 - 1)
    band = fm.GoalSet(agent=0, value=lambda x: (x[:, 0] - 5.0) ** 2 - 1.0,
                      gradient=lambda x: np.stack([2 * (x[:, 0] - 5.0), 0 * x[:, 1]], axis=1))
    res = fm.run(scene, goal_sets=[band], nominal_velocity=np.array([[0.0, 2.0]]), recording=False)
    end = res.trajectory["point"][-1, 0]
    assert 3.99 <= end[0] <= 6.01
    assert end[1] > 0.5  # the nominal velocity pulled it along +y


@pytest.mark.parametrize("engine", ["ideal", "mujoco"])
def test_circular_obstacle_keeps_every_robot_out(engine, tmp_path):
    scene = fm.load_scene("""
name = "obstacle"
duration = 10.0
[controller]
fixed_time = 10.0
input_limit = 2.0
sensing_radius = 3.0
[[agents]]
start = [-3.0, 0.05]
goal = [3.0, 0.05]
[[agents]]
robot = "diffdrive"
start = [-3.0, -1.5, 0.0]
goal = [3.0, -1.2]
""")
    rock = fm.circle_obstacle("rock", [0.0, 0.0], 1.0)
    res = fm.run(scene, engine=engine, barriers=[rock], out_dir=tmp_path / engine, recording=engine == "mujoco")
    pts = res.trajectory["point"]
    dist = np.linalg.norm(pts - np.array([0.0, 0.0]), axis=2)
    assert dist.min() >= 1.0 - 1e-3, f"a controlled point entered the obstacle: {dist.min():.4f} m from its centre"
    fm.assert_arrives(res, before=10.0)
    if engine == "mujoco":
        from ftcbf_mj.recording import list_entities

        assert any("obstacle" in e for e in list_entities(tmp_path / engine / "recording.rrd"))


def test_plugin_fixture_caches_and_passes_on_a_safe_scene(pytester):
    pytester.makefile(".toml", safe=SAFE_SCENE)
    pytester.makepyfile(textwrap.dedent("""
        import ftcbf_mj as fm
        SEEN = []

        def test_safe(ftcbf_run):
            r = ftcbf_run("safe.toml")
            SEEN.append(r)
            fm.assert_safe(r, margin=0.05)

        def test_arrives(ftcbf_run):
            r = ftcbf_run("safe.toml")
            assert r is SEEN[0], "the second test must reuse the cached run"
            fm.assert_arrives(r)
            fm.assert_inputs_within_limits(r)
            fm.assert_no_contacts(r)

        import pytest

        @pytest.mark.ftcbf_scene("safe.toml", engine="ideal")
        def test_marker(ftcbf_result):
            assert ftcbf_result.ok
    """))
    result = pytester.runpytest("-p", "no:cacheprovider")
    result.assert_outcomes(passed=3)


def test_plugin_failure_names_pair_time_and_margin(pytester):
    pytester.makefile(".toml", unsafe=UNSAFE_SCENE)
    pytester.makepyfile(textwrap.dedent("""
        import ftcbf_mj as fm

        def test_unsafe(ftcbf_run):
            fm.assert_safe(ftcbf_run("unsafe.toml"), margin=0.05)
    """))
    result = pytester.runpytest("-p", "no:cacheprovider")
    result.assert_outcomes(failed=1)
    result.stdout.fnmatch_lines(["*unsafe: agent_0 and agent_1 came * m apart at t = * s; required >= 0.550 m*"])


def test_plugin_checks_a_folder_of_scenes(pytester):
    folder = pytester.mkdir("my_scenes")
    (folder / "good.toml").write_text(SAFE_SCENE)
    (folder / "bad.toml").write_text(UNSAFE_SCENE)
    result = pytester.runpytest("-p", "no:cacheprovider", "--ftcbf-scenes", str(folder), "-v")
    result.assert_outcomes(passed=1, failed=1)
    result.stdout.fnmatch_lines(["*bad.toml*", "*agent_0 and agent_1 came*"])


def test_centralized_baseline_runs_through_the_same_api():
    res = fm.run(SAFE_SCENE, recording=False, controller="centralized")
    assert res.summary["controller"] == "centralized"
    fm.assert_safe(res)
    fm.assert_arrives(res)
