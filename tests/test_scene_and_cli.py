"""Scene files and the command line: every bad input gives exit 2 and one clear line."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from ftcbf_mj.cli import main
from ftcbf_mj.errors import SceneError
from ftcbf_mj.scene import apply_overrides, load_scene, parse_override
from scene_texts import GOOD

ROOT = Path(__file__).resolve().parents[1]
SCENES = sorted((ROOT / "scenes").glob("*.toml"))


def write(tmp_path: Path, text: str, name: str = "s.toml") -> Path:
    p = tmp_path / name
    p.write_text(text)
    return p


@pytest.mark.parametrize("path", SCENES, ids=lambda p: p.name)
def test_every_shipped_scene_parses(path):
    scene = load_scene(path)
    assert scene.n_agents >= 1


def test_fleet_antipodal_generator_swaps_positions():
    sc = load_scene(ROOT / "scenes" / "paper_antipodal.toml")
    assert sc.n_agents == 10
    starts = [a.start[:2] for a in sc.agents]
    for i, a in enumerate(sc.agents):
        assert a.goal == pytest.approx(starts[(i + 5) % 10])
        assert a.safe_set is not None


def test_overrides_by_dotted_path():
    assert parse_override("controller.measurement_error=0.3") == ("controller.measurement_error", 0.3)
    assert parse_override("controller.neighbor_policy=all") == ("controller.neighbor_policy", "all")
    assert parse_override("agents[1].goal=[1, 2]") == ("agents[1].goal", [1, 2])
    data = apply_overrides({"agents": [{"goal": [0, 0]}, {"goal": [0, 0]}]}, {"agents[1].goal": [1, 2]})
    assert data["agents"][1]["goal"] == [1, 2]


BAD = [
    ("syntax", "duration = \n", "not valid TOML"),
    ("unknown top key", GOOD + "\nbogus = 1\n", "bogus: unknown key"),
    ("unknown controller key", GOOD.replace("safety_distance = 0.5", "safety_distanse = 0.5"),
     "controller.safety_distanse: unknown key"),
    ("goal not numbers", GOOD.replace("goal = [3.0, 0.0]", 'goal = ["a", 0]'), 'agents[0].goal: must be 2 numbers, got "a"'),
    ("goal wrong length", GOOD.replace("goal = [3.0, 0.0]", "goal = [3.0]"), "agents[0].goal: must be 2 numbers"),
    ("nan", GOOD.replace("duration = 1.0", "duration = nan"), "duration: must be a finite number"),
    ("inf", GOOD.replace("safety_distance = 0.5", "safety_distance = inf"), "controller.safety_distance: must be a finite"),
    ("d_s zero", GOOD.replace("safety_distance = 0.5", "safety_distance = 0.0"), "safety_distance: must be > 0"),
    ("eps negative", GOOD.replace("safety_distance = 0.5", "safety_distance = 0.5\nmeasurement_error = -0.1"),
     "measurement_error: must be >= 0"),
    ("sensing too small", GOOD.replace("safety_distance = 0.5", "safety_distance = 0.5\nsensing_radius = 0.6"),
     "sensing_radius: must exceed safety_distance + measurement_error"),
    ("T zero", GOOD.replace("safety_distance = 0.5", "safety_distance = 0.5\nfixed_time = 0"), "fixed_time: must be > 0"),
    ("mu one", GOOD.replace("safety_distance = 0.5", "safety_distance = 0.5\nmu = 1.0"), "mu: must be > 1"),
    ("starts too close", GOOD.replace("start = [0.0, 2.0]", "start = [0.0, 0.8]"), "Theorem 2 needs more than"),
    ("overlap", GOOD.replace("start = [0.0, 2.0]", "start = [0.0, 0.1]"), "overlap at start"),
    ("goal outside safe set", GOOD.replace("goal = [3.0, 0.0]", "goal = [3.0, 0.0]\nsafe_set = { ellipse = { center = [0, 0], semi_axes = [2, 1] } }"),
     "agents[0].goal: [3.0, 0.0] is outside the agent's safe_set"),
    ("unknown robot", GOOD.replace("goal = [3.0, 0.0]", 'goal = [3.0, 0.0]\nrobot = "tank"'), "agents[0].robot: must be one of"),
    ("no agents", 'duration = 1.0\n', "the scene has no agents"),
    ("wrong type", GOOD.replace("duration = 1.0", 'duration = "long"'), 'duration: must be a number, got "long"'),
    ("huge count", 'duration = 1.0\n[fleet]\nlayout = "antipodal"\ncount = 10000000\nradius = 5.0\n', "fleet.count: must be <= 100000"),
    ("lookahead zero", GOOD.replace("goal = [3.0, 0.0]", 'goal = [3.0, 0.0]\nrobot = "diffdrive"\nrobot_params = { lookahead = 0.0 }'),
     "lookahead"),
    ("bad fault", GOOD + '\n[[faults]]\nkind = "meteor"\nagent = 0\n', "faults[0].kind: must be one of"),
]


@pytest.mark.parametrize("label,text,expected", BAD, ids=[b[0] for b in BAD])
def test_bad_scene_gives_exit_2_and_one_line(tmp_path, capsys, label, text, expected):
    p = write(tmp_path, text)
    out = tmp_path / "out"
    code = main(["run", str(p), "--out", str(out), "--engine", "ideal"])
    err = capsys.readouterr().err
    assert code == 2
    assert err.startswith("error: ") and err.count("\n") == 1, err
    assert expected in err, err
    assert "Traceback" not in err
    assert not out.exists(), "bad input must not create the output folder"


def test_bad_override_and_paths(tmp_path, capsys):
    p = write(tmp_path, GOOD)
    cases = [
        (["run", str(p), "--out", str(tmp_path / "o"), "--set", "controller.safety_distance=-1"], "safety_distance: must be > 0"),
        (["run", str(p), "--out", str(tmp_path / "o"), "--set", "controller.nope=1"], "controller.nope: unknown key"),
        (["run", str(p), "--out", str(tmp_path / "o"), "--set", "novalue"], "must be KEY=VALUE"),
        (["run", str(tmp_path / "missing.toml"), "--out", str(tmp_path / "o")], "no such scene file"),
        (["run", str(p), "--out", str(p)], "exists and is not a folder"),
        (["run", str(p), "--out", str(tmp_path / "o"), "--engine", "warp"], "invalid choice"),
        (["run", str(p), "--out", str(tmp_path / "o"), "--seed", "x"], "invalid int value"),
    ]
    for argv, expected in cases:
        with pytest.raises(SystemExit) if "--engine" in argv and "warp" in argv or "x" in argv[-1:] else _nullctx():
            code = main(argv)
            assert code == 2, argv
        err = capsys.readouterr().err
        assert expected in err, (argv, err)
        assert err.strip().count("\n") == 0, err


class _nullctx:
    def __enter__(self):
        return self

    def __exit__(self, *exc):
        return False


def test_unwritable_out_dir(tmp_path, capsys):
    p = write(tmp_path, GOOD)
    locked = tmp_path / "locked"
    locked.mkdir()
    locked.chmod(0o500)
    try:
        import os

        if os.geteuid() == 0:
            target = "/proc/ftcbf-cannot-write-here"
        else:
            target = str(locked / "out")
        code = main(["run", str(p), "--out", target, "--engine", "ideal"])
        err = capsys.readouterr().err
        assert code == 2 and "cannot write there" in err, err
    finally:
        locked.chmod(0o700)


def test_run_writes_outputs_and_check_passes(tmp_path, capsys):
    p = write(tmp_path, GOOD)
    out = tmp_path / "run"
    code = main(["run", str(p), "--out", str(out), "--engine", "ideal", "--check", "--no-recording", "--quiet"])
    assert code == 0
    s = json.loads((out / "summary.json").read_text())
    for key in ("scene", "engine", "seed", "n_agents", "duration_s", "steps", "safety_distance_m", "min_pair_distance_m",
                "collisions", "safe_set_violations", "goals_reached", "arrival_time_s", "fixed_time_s",
                "fixed_time_consistency", "theorem2_iii", "total_path_length_m", "total_path_length_coarse_m", "command_reversal_fraction", "max_input_norm", "input_limit_violations",
                "qp_solves", "qp_failures", "wall_time_s", "real_time_factor", "controller_us_per_agent_step"):
        assert key in s, key
    import numpy as np

    tr = np.load(out / "trajectory.npz")
    S, N = s["steps"], s["n_agents"]
    assert tr["t"].shape == (S,) and tr["position"].shape == (S, N, 2) and tr["heading"].shape == (S, N)
    assert tr["command"].shape == (S, N, 2) and tr["goal"].shape == (N, 2) and tr["delta1"].shape == (S, N)
    assert tr["qp_status"].shape == (S, N) and tr["cooperative"].shape == (N,)


def test_check_fails_with_exit_1_on_unsafe_scene(tmp_path):
    # two uncontrolled agents on a collision course: no one avoids, and they pass through each other
    text = """
duration = 1.5
[[agents]]
start = [0.0, 0.0]
goal = [4.0, 0.0]
avoids_agents = false
[[agents]]
start = [4.0, 0.0]
goal = [0.0, 0.0]
avoids_agents = false
"""
    p = write(tmp_path, text)
    code = main(["run", str(p), "--out", str(tmp_path / "o"), "--engine", "ideal", "--check", "--no-recording", "--quiet"])
    assert code == 1


def test_cli_entry_point_one_line_error(tmp_path):
    """The installed console script, as a user runs it."""
    p = write(tmp_path, GOOD.replace("duration = 1.0", "duration = -1"))
    proc = subprocess.run([sys.executable, "-m", "ftcbf_mj.cli", "run", str(p), "--out", str(tmp_path / "o")],
                          capture_output=True, text=True)
    assert proc.returncode == 2
    assert proc.stderr.strip().count("\n") == 0 and "duration: must be > 0" in proc.stderr
