"""cli.py: every subcommand's flags and paths, exit codes (0 ok, 1 --check failed, 2 bad input,
3 internal error, 130 interrupted), one-line errors, and SIGINT/SIGTERM during ``run``.

Bad scene contents are tests/test_scene.py (the messages are the scene reader's); the sweep
subcommand's files are tests/test_sweep.py.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from ftcbf_mj.cli import main, stress_main
from ftcbf_mj.recording import verify
from scene_texts import GOOD, R, write_scene

ROOT = Path(__file__).resolve().parents[1]


BAD_FLAGS = [
    (["--set", "=5"], "--set: =5: empty key"),
    (["--set", "controller.safety_distance=abc"], 'controller.safety_distance: must be a number, got "abc"'),
    (["--set", "agents[99].goal=[1,2]"], "--set: agents[99].goal: index 99 out of range"),
    (["--set", "agents[x].goal=[1,2]"], "--set: agents[x].goal: index [x] must be an integer"),
    (["--set", "controller=5"], "controller: must be a table, got 5"),
    (["--set", "duration=[1,2"], "--set: duration: value '[1,2' is not a TOML value"),
    (["--set", "duration=nan"], "duration: must be a finite number, got nan"),
    (["--set", "duration=inf"], "duration: must be a finite number, got inf"),
    (["--set", "controller.inside_reach=foo"], "controller.inside_reach: must be one of 'robust', 'paper', got 'foo'"),
    (["--set", "controller.neighbor_velocity=3"], "controller.neighbor_velocity: must be a string, got 3"),
    (["--set", "controller.recovery_gain=-1"], "controller.recovery_gain: must be >= 0, got -1"),
    (["--set", "controller.recovery_weight=0"], "controller.recovery_weight: must be > 0, got 0"),
    (["--set", "agents[0]=5"], "agents[0]: must be a table, got 5"),
    (["--set", "controller.safety_distance.x=1"], "--set: controller.safety_distance.x: parent is not a table"),
    (["--set", "agents[0].goal[5]=1"], "--set: agents[0].goal[5]: index 5 out of range"),
    (["--set", "agents[0].goal=[1e400, 0]"], "agents[0].goal: must be finite numbers, got inf"),
    (["--set", "fleet.count=100"], "fleet.layout: missing"),
    (["--seed", "-1"], "--seed: must be >= 0, got -1"),
]


@pytest.mark.parametrize("flags,expected", BAD_FLAGS, ids=[" ".join(f) for f, _ in BAD_FLAGS])
def test_bad_set_and_flags(tmp_path, capsys, flags, expected):
    p = tmp_path / "s.toml"
    p.write_text(GOOD)
    out = tmp_path / "out"
    code = main(["run", str(p), "--out", str(out), "--engine", "ideal", "--quiet", *flags])
    err = capsys.readouterr().err
    assert code == 2 and err.count("\n") == 1 and expected in err, err
    assert not out.exists()


class _nullctx:
    def __enter__(self):
        return self

    def __exit__(self, *exc):
        return False


def test_bad_override_and_paths(tmp_path, capsys):
    p = write_scene(tmp_path, GOOD)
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


def test_bad_paths(tmp_path, capsys):
    good = tmp_path / "s.toml"
    good.write_text(GOOD)
    a_dir = tmp_path / "adir"
    a_dir.mkdir()
    a_file = tmp_path / "afile"
    a_file.write_text("x")
    dangling = tmp_path / "dangling.toml"
    dangling.symlink_to(tmp_path / "nowhere.toml")
    cases = [
        (["run", str(a_dir), "--out", str(tmp_path / "o")], "adir: not a file"),
        (["run", str(dangling), "--out", str(tmp_path / "o")], "dangling.toml: no such scene file"),
        (["run", str(tmp_path / "missing.toml"), "--out", str(tmp_path / "o")], "no such scene file"),
        (["run", str(good), "--out", ""], "--out: must be a folder path"),
        (["run", str(good), "--out", str(a_file / "sub")], "cannot write there"),
        (["validate", str(tmp_path / "missing.toml")], "no such scene file"),
        (["view", str(tmp_path / "nothing")], "no recording there"),
    ]
    for argv, expected in cases:
        code = main(argv)
        err = capsys.readouterr().err
        assert code == 2 and err.count("\n") == 1 and expected in err, (argv, err)
        assert "Traceback" not in err
    assert not (tmp_path / "o").exists()


def test_scene_path_without_toml_suffix_is_a_path(tmp_path, capsys):
    p = tmp_path / "scene.txt"
    p.write_text(GOOD)
    assert main(["validate", str(p)]) == 0
    assert "ok (2 agents" in capsys.readouterr().out


def test_argparse_errors_are_one_line_exit_2(capsys):
    for argv in ([], ["bogus"], ["run"], ["run", "x.toml"], ["run", "x.toml", "--out", "o", "--solver", "cplex"]):
        with pytest.raises(SystemExit) as exc:
            main(argv)
        err = capsys.readouterr().err
        assert exc.value.code == 2 and err.count("\n") == 1 and err.startswith("error: "), (argv, err)


def test_warnings_do_not_precede_an_error(tmp_path, capsys):
    """A scene that only warns, with an unusable --out: the one line is the error."""
    p = tmp_path / "s.toml"
    p.write_text(R("goal = [3.0, 0.0]", "goal = [300.0, 0.0]"))
    f = tmp_path / "afile"
    f.write_text("")
    assert main(["run", str(p), "--out", str(f / "o")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith("error: --out"), err


def test_unwritable_out_dir(tmp_path, capsys):
    p = write_scene(tmp_path, GOOD)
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


def test_internal_error_is_one_line_exit_3_and_no_summary(tmp_path, capsys, monkeypatch):
    import ftcbf_mj.api as api

    def boom(*a, **k):
        raise RuntimeError("simulated\nbug")

    monkeypatch.setattr(api, "simulate", boom)
    p = tmp_path / "s.toml"
    p.write_text(GOOD)
    out = tmp_path / "out"
    code = main(["run", str(p), "--out", str(out), "--engine", "ideal", "--quiet"])
    err = capsys.readouterr().err
    assert code == 3 and err.count("\n") == 1 and "internal error: RuntimeError: simulated bug" in err, err
    assert not (out / "summary.json").exists(), "a crashed run must not look complete"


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
    p = write_scene(tmp_path, text)
    code = main(["run", str(p), "--out", str(tmp_path / "o"), "--engine", "ideal", "--check", "--no-recording", "--quiet"])
    assert code == 1


def test_cli_entry_point_one_line_error(tmp_path):
    """The installed console script, as a user runs it."""
    p = write_scene(tmp_path, GOOD.replace("duration = 1.0", "duration = -1"))
    proc = subprocess.run([sys.executable, "-m", "ftcbf_mj.cli", "run", str(p), "--out", str(tmp_path / "o")],
                          capture_output=True, text=True)
    assert proc.returncode == 2
    assert proc.stderr.strip().count("\n") == 0 and "duration: must be > 0" in proc.stderr


# --------------------------------------------------------------------------------------
# interruption: SIGTERM / SIGINT during `ftcbf-mj run`
# --------------------------------------------------------------------------------------


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGINT], ids=["SIGTERM", "SIGINT"])
def test_signal_during_run_ends_cleanly(tmp_path, sig):
    scene = tmp_path / "long.toml"
    scene.write_text((ROOT / "scenes" / "paper_antipodal.toml").read_text().replace("duration = 6.0", "duration = 120.0"))
    out = tmp_path / "out"
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    proc = subprocess.Popen([sys.executable, "-m", "ftcbf_mj.cli", "run", str(scene), "--out", str(out), "--quiet"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env)
    try:
        rrd = out / "recording.rrd"
        deadline = time.time() + 60
        while time.time() < deadline and (not rrd.exists() or rrd.stat().st_size < 200_000):
            time.sleep(0.1)  # a few chunks of steps are in the recording: the loop is running
        assert rrd.exists(), proc.stderr.read() if proc.poll() is not None else "no recording yet"
        proc.send_signal(sig)
        _, err = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 130, err
    assert f"interrupted by {signal.Signals(sig).name}" in err and "Traceback" not in err, err
    s = json.loads((out / "summary.json").read_text())
    assert s["interrupted"] is True
    assert 0 < s["steps"] < 12000
    tr = np.load(out / "trajectory.npz")
    assert tr["t"].shape == (s["steps"],) and tr["position"].shape == (s["steps"], 10, 2)
    assert not np.any(np.isnan(tr["position"]))
    ok, msg = verify(out / "recording.rrd")
    assert ok, msg


# --------------------------------------------------------------------------------------
# the stress subcommand
# --------------------------------------------------------------------------------------


def test_stress_cli_rejects_bad_seeds_and_overrides_in_one_line(capsys):
    assert stress_main(["--seeds", "x"]) == 2
    assert stress_main(["--seeds", "0:2", "--set", "controller.recovery_gain=-2"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err == ["error: --seeds: must be A:B (a half-open range) or a comma list of integers, got 'x'",
                   "error: --set: controller.recovery_gain: must be >= 0, got -2"]
