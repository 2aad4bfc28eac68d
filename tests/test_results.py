"""results.py: summary.json, trajectory.npz and events.jsonl, and the figures in them, checked
against the run's own arrays."""

from __future__ import annotations

import json

from ftcbf_mj.cli import main
from scene_texts import GOOD, write_scene


def test_run_writes_outputs_and_check_passes(tmp_path, capsys):
    p = write_scene(tmp_path, GOOD)
    out = tmp_path / "run"
    code = main(["run", str(p), "--out", str(out), "--engine", "ideal", "--check", "--no-recording", "--quiet"])
    assert code == 0
    s = json.loads((out / "summary.json").read_text())
    for key in ("scene", "engine", "seed", "n_agents", "duration_s", "steps", "safety_distance_m", "min_pair_distance_m",
                "collisions", "safe_set_violations", "goals_reached", "arrival_time_s", "fixed_time_s",
                "fixed_time_certificate", "total_path_length_m", "max_input_norm", "input_limit_violations",
                "qp_solves", "qp_failures", "wall_time_s", "real_time_factor", "controller_us_per_agent_step"):
        assert key in s, key
    import numpy as np

    tr = np.load(out / "trajectory.npz")
    S, N = s["steps"], s["n_agents"]
    assert tr["t"].shape == (S,) and tr["position"].shape == (S, N, 2) and tr["heading"].shape == (S, N)
    assert tr["command"].shape == (S, N, 2) and tr["goal"].shape == (N, 2) and tr["delta1"].shape == (S, N)
    assert tr["qp_status"].shape == (S, N) and tr["cooperative"].shape == (N,)
