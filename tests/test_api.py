"""api.py and the package's public names: load_scene, with_overrides, run, the Result, load_result,
and the run folder's preparation, used the way a user would use them."""

from __future__ import annotations

import numpy as np
import pytest

import ftcbf_mj as fm
from ftcbf_mj.cli import main
from scene_texts import GOOD, SAFE_SCENE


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


def test_stale_summary_is_removed_before_a_rerun(tmp_path, monkeypatch, capsys):
    p = tmp_path / "s.toml"
    p.write_text(GOOD)
    out = tmp_path / "out"
    assert main(["run", str(p), "--out", str(out), "--engine", "ideal", "--quiet", "--no-recording"]) == 0
    assert (out / "summary.json").exists()
    import ftcbf_mj.api as api

    monkeypatch.setattr(api, "simulate", lambda *a, **k: (_ for _ in ()).throw(RuntimeError("x")))
    assert main(["run", str(p), "--out", str(out), "--engine", "ideal", "--quiet", "--no-recording"]) == 3
    assert not (out / "summary.json").exists(), "the old summary would make the failed rerun look complete"
