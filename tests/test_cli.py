"""cli.py: every subcommand's flags and paths, exit codes (0 ok, 1 --check failed, 2 bad input,
3 internal error, 130 interrupted), one-line errors, and SIGINT/SIGTERM during ``run``.

Bad scene contents are tests/test_scene.py (the messages are the scene reader's); the sweep
subcommand's files are tests/test_sweep.py.

The newcomer's walk (issue 17, at the end): shipped scenes by name, ``scenes``, ``--version``,
the table's ``check:`` line, the compile notice, ``view --web`` and Ctrl-C, and for every
subcommand: bad input exits 2 with one line that names the fix and leaves the working folder as
it was.
"""

from __future__ import annotations

import json
import os
import re
import signal
import subprocess
import sys
import time
import tomllib
import urllib.request
from pathlib import Path

import numpy as np
import pytest
import rerun as rr

import ftcbf_mj
from ftcbf_mj import viewer, warmup
from ftcbf_mj.cli import main, stress_main
from ftcbf_mj.recording import verify
from ftcbf_mj.errors import SceneError
from ftcbf_mj.scene import load_scene
from scene_texts import GOOD, R, write_scene

ROOT = Path(__file__).resolve().parents[1]


BAD_FLAGS = [
    (["--set", "=5"], "--set: =5: empty key"),
    (["--set", "controller.safety_distance=abc"], 'controller.safety_distance: must be a number, got "abc"'),
    (["--set", "agents[99].goal=[1,2]"], "--set: agents[99].goal: index 99 out of range"),
    (["--set", "agents[x].goal=[1,2]"], "--set: agents[x].goal: index [x] must be an integer"),
    (["--set", "controller=5"], "controller: must be a table, got 5"),
    (["--set", "duration=[1,2"], "--set: duration: value '[1,2' is not a TOML value"),
    (["--set", "duration=nan"], "duration: must be a finite number > 0 and <= 1e+06, got nan (the value given by --set)"),
    (["--set", "duration=inf"], "duration: must be a finite number > 0 and <= 1e+06, got inf"),
    (["--set", "controller.inside_reach=foo"], "controller.inside_reach: must be one of 'robust', 'paper', got 'foo'"),
    (["--set", "controller.pair_braking=half"],
     "controller.pair_braking: must be one of 'asymmetric', 'symmetric', got 'half'"),
    (["--set", "controller.neighbor_velocity=3"], "controller.neighbor_velocity: must be a string, got 3"),
    (["--set", "controller.recovery_gain=-1"], "controller.recovery_gain: must be >= 0, got -1 (the value given by --set)"),
    (["--set", "controller.recovery_weight=0"], "controller.recovery_weight: must be > 0, got 0"),
    (["--set", "controller.yield_speed=0"], "controller.yield_speed: must be > 0, got 0"),
    (["--set", "agents[0]=5"], "agents[0]: must be a table, got 5"),
    (["--set", "controller.safety_distance.x=1"], "--set: controller.safety_distance.x: parent is not a table"),
    (["--set", "agents[0].goal[5]=1"], "--set: agents[0].goal[5]: index 5 out of range"),
    (["--set", "agents[0].goal=[1e400, 0]"], "agents[0].goal: must be 2 finite numbers within +-1e+06, got inf"),
    (["--set", "fleet.count=100"], "fleet.layout: missing"),  # not the key --set gave: no "(the value given by --set)"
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


def test_an_error_names_the_set_flag_only_for_the_key_it_set(tmp_path, capsys):
    p = tmp_path / "s.toml"
    p.write_text(GOOD.replace("duration = 1.0", "duration = -1.0"))
    code = main(["run", str(p), "--out", str(tmp_path / "o"), "--quiet", "--set", "controller.fixed_time=6"])
    err = capsys.readouterr().err
    assert code == 2 and "duration: must be" in err and "--set" not in err, err


def test_validate_counts_its_warnings_on_the_ok_line(tmp_path, capsys):
    """A scene that loads but warns: one warning line on stderr, and the ok line says how many."""
    p = tmp_path / "edge.toml"
    p.write_text('duration = 4.0\nengine = "ideal"\n[controller]\nfixed_time = 3.0\nmeasurement_error = 0.5\n'
                 'sensing_radius = 1.5\n[[agents]]\nstart = [0.0, 0.0]\ngoal = [8.0, 0.0]\n'
                 '[[agents]]\nstart = [8.0, 0.0]\ngoal = [0.0, 0.0]\n')
    assert main(["validate", str(p)]) == 0
    cap = capsys.readouterr()
    n = cap.err.count("warning: ")
    assert n >= 1 and "sensing_radius" in cap.err, cap.err
    assert cap.out.strip().endswith(f"engine ideal, {n} warning{'s' if n != 1 else ''})"), cap.out


def test_set_on_agents_of_a_fleet_scene_says_where_its_agents_come_from(tmp_path, capsys):
    """A fleet scene has no [[agents]] list: indexing one names [fleet] instead of "index out of range"."""
    out = tmp_path / "out"
    code = main(["run", "paper_antipodal", "--out", str(out), "--engine", "ideal", "--quiet",
                 "--set", "agents[2].goal=[1,2]"])
    err = capsys.readouterr().err
    assert code == 2 and err.count("\n") == 1, err
    assert "agents[2].goal: this scene's agents come from [fleet]" in err and "out of range" not in err, err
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


def test_check_fails_with_exit_1_on_unsafe_scene(tmp_path, capsys):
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
    out, err = capsys.readouterr()
    assert out == ""  # --quiet: no table
    reasons = [line for line in err.splitlines() if line.startswith("check failed: ")]
    assert reasons and any("d_s" in line or "apart" in line or "under" in line for line in reasons), err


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


# --------------------------------------------------------------------------------------
# issue 17: a newcomer's first hour
# --------------------------------------------------------------------------------------

REPO = Path(__file__).resolve().parents[1]
TINY = ["--engine", "ideal", "--set", "duration=0.3", "--no-recording"]  # a 0.3 s run: nobody arrives


def cli(capsys: pytest.CaptureFixture[str], *args: str) -> tuple[int, str, str]:
    code = main(list(args))
    out, err = capsys.readouterr()
    return code, out, err


def snapshot(folder: Path) -> dict[str, tuple[int, int, bytes]]:
    """Every file and folder under ``folder``: kind, size, mtime and content."""
    seen = {}
    for p in sorted(folder.rglob("*")):
        st = p.stat()
        seen[str(p.relative_to(folder))] = (st.st_mode, st.st_mtime_ns, p.read_bytes() if p.is_file() else b"")
    return seen


@pytest.fixture
def cwd(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Path:
    """A working folder outside the clone."""
    monkeypatch.chdir(tmp_path)
    return tmp_path


def one_error_line(err: str) -> str:
    assert err.startswith("error: ") and err.count("\n") == 1, err
    assert "Traceback" not in err
    assert not re.search(r"<[a-z]+>", err), f"an internal label in {err!r}"
    return err.strip()


# ------------------------------------------------------------------------------ --version, help, scenes


@pytest.mark.parametrize("flag", ["--version", "-V"])
def test_version(flag: str, capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as info:
        main([flag])
    assert info.value.code == 0
    declared = tomllib.loads((REPO / "pyproject.toml").read_text())["project"]["version"]
    assert capsys.readouterr().out.strip() == f"ftcbf-mj {declared}" == f"ftcbf-mj {ftcbf_mj.__version__}"


def test_run_help_says_a_scene_is_a_file_or_a_shipped_name(capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit):
        main(["run", "--help"])
    text = "".join(capsys.readouterr().out.split())  # argparse wraps lines, at hyphens too
    assert "ascenefileorashippedscenename(see`ftcbf-mjscenes`)" in text
    assert "pipinstall'ftcbf-mj[bench]'" in text  # --controller orca's dependency


def test_scenes_lists_every_shipped_scene_with_its_size_and_description(cwd: Path,
                                                                        capsys: pytest.CaptureFixture[str]) -> None:
    code, out, _ = cli(capsys, "scenes")
    assert code == 0
    rows = {line.split()[0]: line for line in out.splitlines() if line.startswith("  ")}
    files = sorted((REPO / "scenes").glob("*.toml"))
    assert files
    for f in files:  # rebuilt from the scene reader itself, not from the listing code
        scene = load_scene(f)
        row = rows[f.stem]
        assert f"{scene.n_agents} agents, {scene.duration:g} s" in row, row
        description = tomllib.loads(f.read_text())["description"]
        assert row.endswith(" ".join(description.split())), row
    for f in sorted((REPO / "scenes" / "sweeps").glob("*.toml")):
        assert f.stem in rows
    assert str(REPO / "scenes") in out
    assert not any(cwd.iterdir())


def test_scenes_name_prints_the_file(cwd: Path, capsys: pytest.CaptureFixture[str]) -> None:
    code, out, _ = cli(capsys, "scenes", "paper_antipodal")
    assert code == 0 and out == (REPO / "scenes" / "paper_antipodal.toml").read_text()
    code, out, _ = cli(capsys, "scenes", "smoke")
    assert code == 0 and out == (REPO / "scenes" / "sweeps" / "smoke.toml").read_text()


# ------------------------------------------------------------------------------ shipped scenes by name


def test_validate_and_run_a_shipped_scene_by_name_outside_the_clone(cwd: Path,
                                                                    capsys: pytest.CaptureFixture[str]) -> None:
    code, out, _ = cli(capsys, "validate", "paper_antipodal")
    assert code == 0 and "ok (10 agents, 6 s, engine mujoco)" in out
    code, out, _ = cli(capsys, "run", "paper_antipodal", "--out", "D", *TINY)
    assert code == 0
    summary = json.loads((cwd / "D" / "summary.json").read_text())
    assert summary["scene"] == "paper_antipodal" and summary["n_agents"] == 10
    assert Path(summary["scene_file"]) == REPO / "scenes" / "paper_antipodal.toml"


def test_a_file_in_the_working_folder_wins_over_the_shipped_name(cwd: Path,
                                                                 capsys: pytest.CaptureFixture[str]) -> None:
    (cwd / "paper_antipodal").write_text("duration = 2\n[[agents]]\nstart = [0, 0]\ngoal = [1, 0]\n")
    code, out, _ = cli(capsys, "validate", "paper_antipodal")
    assert code == 0 and out.startswith("paper_antipodal: ok (1 agent, 2 s")


def test_an_unknown_name_lists_the_shipped_scenes(cwd: Path, capsys: pytest.CaptureFixture[str]) -> None:
    code, _, err = cli(capsys, "run", "paper_antipodl", "--out", "D")
    line = one_error_line(err)
    assert code == 2
    assert "(did you mean 'paper_antipodal'?)" in line
    for f in (REPO / "scenes").glob("*.toml"):
        assert f.stem in line
    assert not (cwd / "D").exists()


# ------------------------------------------------------------------------------ nothing written on bad input


BAD_SCENE = "duraton = 5\n[[agents]]\nstart = [0, 0]\ngoal = [1, 0]\n"
BAD_SWEEP = 'scene = "paper_antipodal"\nsede = [1]\n'

# (name, argv with OUT for the output path, the fix the one line must name)
BAD_INPUT = [
    ("run orca without pyrvo", ["run", "paper_antipodal", "--out", "OUT", "--controller", "orca"],
     "error: --controller: orca needs pyrvo, which is not installed: pip install 'ftcbf-mj[bench]'"),
    ("run unknown scene", ["run", "nothing_like_it", "--out", "OUT"], "shipped scenes: "),
    ("run misspelled key", ["run", "bad.toml", "--out", "OUT"],
     "error: bad.toml: duraton: unknown key (did you mean 'duration'?)"),
    ("run bad --set", ["run", "paper_antipodal", "--out", "OUT", "--set", "controller.fixd_time=3"],
     "controller.fixd_time: unknown key (did you mean 'fixed_time'?)"),
    ("run bad --seed", ["run", "paper_antipodal", "--out", "OUT", "--seed", "-1"], "error: --seed: must be >= 0"),
    ("run --out is a file", ["run", "paper_antipodal", "--out", "afile"], "exists and is not a folder"),
    ("sweep ray without Ray", ["sweep", "smoke", "--out", "OUT", "--backend", "ray"],
     "error: --backend: ray: Ray is not installed: pip install 'ftcbf-mj[ray]'"),
    ("sweep --address without ray", ["sweep", "smoke", "--out", "OUT", "--address", "x:1"],
     "error: --address: only applies to --backend ray"),
    ("sweep --workers 0", ["sweep", "smoke", "--out", "OUT", "--workers", "0"], "error: --workers: must be >= 1"),
    ("sweep misspelled key", ["sweep", "bad_sweep.toml", "--out", "OUT"],
     "sede: unknown key (did you mean 'seeds'?)"),
    ("sweep unknown name", ["sweep", "smok", "--out", "OUT"], "(did you mean 'smoke'?)"),
    ("reproduce --engines", ["reproduce", "--out", "OUT", "--engines", "idael"], "error: --engines: idael: unknown"),
    ("reproduce --workers 0", ["reproduce", "--out", "OUT", "--workers", "0"], "error: --workers: must be >= 1"),
    ("bench orca without pyrvo", ["bench", "--controllers", "orca", "--sizes", "10", "--json", "OUT"],
     "error: --controllers: orca needs pyrvo, which is not installed: pip install 'ftcbf-mj[bench]'"),
    ("bench --sizes", ["bench", "--sizes", "0", "--json", "OUT"], "error: --sizes: must be fleet sizes 2.."),
    ("bench --sizes text", ["bench", "--sizes", "ten", "--json", "OUT"], "error: --sizes: must be a comma list"),
    ("bench --kinds", ["bench", "--kinds", "holonomc", "--json", "OUT"], "error: --kinds: holonomc: unknown robot kind"),
    ("bench --duration", ["bench", "--sizes", "10", "--duration", "-1", "--json", "OUT"],
     "error: --duration: must be > 0"),
    ("bench --json folder missing", ["bench", "--sizes", "10", "--json", "no/such/folder.json"],
     "error: --json: no/such/folder.json: no folder no/such (create it first)"),
    ("view --port without --web", ["view", "OUT", "--port", "9090"], "error: --port: only applies with --web"),
    ("view nothing there", ["view", "OUT"], "error: view: OUT: no "),  # no such folder / no recording there
    ("validate misspelled key", ["validate", "bad.toml"], "duraton: unknown key (did you mean 'duration'?)"),
    ("scenes unknown name", ["scenes", "paper_antipodl"], "(did you mean 'paper_antipodal'?)"),
]


@pytest.mark.parametrize("existing", [False, True], ids=["no-out", "out-exists"])
@pytest.mark.parametrize(("name", "argv", "fix"), BAD_INPUT, ids=[c[0] for c in BAD_INPUT])
def test_bad_input_exits_2_in_one_line_and_writes_nothing(name: str, argv: list[str], fix: str, existing: bool,
                                                          cwd: Path, monkeypatch: pytest.MonkeyPatch,
                                                          capsys: pytest.CaptureFixture[str]) -> None:
    monkeypatch.setitem(sys.modules, "pyrvo", None)  # as without the bench extra
    monkeypatch.setitem(sys.modules, "ray", None)  # as without the ray extra
    (cwd / "bad.toml").write_text(BAD_SCENE)
    (cwd / "bad_sweep.toml").write_text(BAD_SWEEP)
    (cwd / "afile").write_text("not a folder\n")
    out = cwd / "OUT"
    if existing:  # an earlier run's folder: must stay as it was
        (out / "runs" / "old").mkdir(parents=True)
        (out / "summary.json").write_text('{"old": true}\n')
        (out / "runs" / "old" / "summary.json").write_text("{}\n")
    before = snapshot(cwd)
    code, _, err = cli(capsys, *argv)
    line = one_error_line(err)
    assert code == 2
    assert fix in line, line
    assert snapshot(cwd) == before  # nothing created, removed or changed
    assert out.exists() == existing


def test_api_run_with_orca_but_no_pyrvo_creates_no_folder(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setitem(sys.modules, "pyrvo", None)
    with pytest.raises(ftcbf_mj.FtcbfError, match=r"orca needs pyrvo, which is not installed: pip install 'ftcbf-mj\[bench\]'"):
        ftcbf_mj.run("paper_antipodal", out_dir=tmp_path / "D", controller="orca")
    assert not (tmp_path / "D").exists()


# ------------------------------------------------------------------------------ the table and the compile notice


def test_check_line_only_with_check_and_who_did_not_arrive(cwd: Path, capsys: pytest.CaptureFixture[str]) -> None:
    code, out, _ = cli(capsys, "run", "paper_antipodal", "--out", "D", *TINY)
    assert code == 0
    assert "check:" not in out
    names = [f"agent_{i}" for i in range(10)]
    goals = next(line for line in out.splitlines() if "goals reached" in line)
    assert "0/10: none arrived" in goals and "last at" not in goals
    assert ", ".join(names[:8]) + " and 2 more" in goals
    code, out, _ = cli(capsys, "run", "paper_antipodal", "--out", "D", *TINY, "--check")
    assert code == 1
    assert "  check: FAILED" in out and "10 agent(s) never reached their goal" in out
    assert "and 2 more" in out.split("check: FAILED")[1]


def test_every_pair_uncovered_shows_the_uncovered_minimum(cwd: Path, capsys: pytest.CaptureFixture[str]) -> None:
    (cwd / "blind.toml").write_text("duration = 0.5\nengine = 'ideal'\n"
                                    "[[agents]]\nstart = [0, 0]\ngoal = [2, 0]\navoids_agents = false\n"
                                    "[[agents]]\nstart = [0, 1]\ngoal = [2, 1]\navoids_agents = false\n")
    code, out, _ = cli(capsys, "run", "blind.toml", "--out", "D", "--no-recording")
    assert code == 0
    summary = json.loads((cwd / "D" / "summary.json").read_text())
    assert summary["min_pair_distance_m"] is None
    row = next(line for line in out.splitlines() if "min pair distance" in line)
    assert f"{summary['min_pair_distance_uncovered_m']:.3f} m, uncovered" in row and "n/a" not in row


@pytest.mark.parametrize(("extra", "said"), [([], True), (["--quiet"], False), (["--controller", "centralized"], False),
                                             (["--solver", "osqp"], False)])
def test_run_says_when_the_kernel_compiles(extra: list[str], said: bool, cwd: Path, monkeypatch: pytest.MonkeyPatch,
                                           capsys: pytest.CaptureFixture[str]) -> None:
    calls = []
    monkeypatch.setattr(warmup, "kernel_cache_cold", lambda: True)
    monkeypatch.setattr(warmup, "warm_up", lambda: calls.append("warm") or 12.34)
    code, _, err = cli(capsys, "run", "paper_antipodal", "--out", "D", *TINY, *extra)
    assert code == 0
    lines = [ln for ln in err.splitlines() if "QP kernel" in ln]
    if said:
        assert lines == [f"compiling the QP kernel once (numba; about {warmup.COLD_COMPILE_S} s on an idle machine, "
                         "longer on a busy one; cached for later runs) ...",
                         "compiled the QP kernel in 12.3 s; later runs load it from numba's cache"]
    else:
        assert lines == []
    assert calls == (["warm"] if "--controller" not in extra and "osqp" not in extra else [])


def test_a_warm_cache_says_nothing(cwd: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]) -> None:
    monkeypatch.setattr(warmup, "kernel_cache_cold", lambda: False)
    monkeypatch.setattr(warmup, "warm_up", lambda: 0.9)
    code, _, err = cli(capsys, "run", "paper_antipodal", "--out", "D", *TINY)
    assert code == 0 and "QP kernel" not in err


# ------------------------------------------------------------------------------ view


@pytest.fixture
def run_dir(tmp_path: Path) -> Path:
    folder = tmp_path / "run"
    folder.mkdir()
    rec = rr.RecordingStream("ftcbf-mj-test", recording_id="cli-view-test")
    rec.save(str(folder / "recording.rrd"))
    rec.log("arena/agent_0", rr.Points2D([[0.0, 0.0]]), static=True)
    rec.flush()
    rec.disconnect()
    return folder


def test_view_without_a_display_says_so_in_one_line(run_dir: Path, monkeypatch: pytest.MonkeyPatch,
                                                    capsys: pytest.CaptureFixture[str]) -> None:
    monkeypatch.setattr(viewer.sys, "platform", "linux")
    for name in viewer.DISPLAY_VARS:
        monkeypatch.delenv(name, raising=False)
    monkeypatch.setattr(viewer.subprocess, "Popen", lambda *a, **k: pytest.fail("started a viewer without a display"))
    before = snapshot(run_dir)
    code, _, err = cli(capsys, "view", str(run_dir))
    line = one_error_line(err)
    assert code == 2
    assert f"`ftcbf-mj view {run_dir} --web`" in line and "copy " in line
    assert snapshot(run_dir) == before


def test_view_web_prints_the_address_serves_it_and_ctrl_c_exits_0(run_dir: Path) -> None:
    env = {**os.environ, "PYTHONPATH": str(REPO) + os.pathsep + os.environ.get("PYTHONPATH", "")}
    # Started with SIGINT ignored, as a background job of a non-interactive shell is (and so is every
    # child of a test run started that way: the cause of this test's failure in one suite run):
    # Ctrl-C must stop the server all the same.
    proc = subprocess.Popen([sys.executable, "-m", "ftcbf_mj.cli", "view", str(run_dir), "--web", "--port", "0"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env,
                            preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_IGN))
    servers: list[int] = []  # the server's process group (its own session): killed below whatever happens
    try:
        assert proc.stdout is not None
        lines = []
        for line in proc.stdout:
            lines.append(line)
            if "ssh -N -L" in line:
                break
        servers = _child_pids(proc.pid)
        text = "".join(lines)
        url = re.search(r"http://127\.0\.0\.1:\d+/\?url=\S+", text)
        assert url, text
        ports = [int(p) for p in re.findall(r"-L (\d+):127\.0\.0\.1:\d+", text)]
        assert len(ports) == 2
        with urllib.request.urlopen(url.group(0), timeout=30) as page:
            assert page.status == 200
        proc.send_signal(signal.SIGINT)
        assert proc.wait(timeout=60) == 0
        for port in ports:  # the server (a process group of its own) is gone too, stopped by the CLI
            assert viewer._port_free(port), port
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
        for pgid in servers:  # a failed test leaves no server behind (the CLI's own stop did not run)
            try:
                os.killpg(pgid, signal.SIGKILL)
            except (ProcessLookupError, PermissionError):
                pass


def _child_pids(pid: int) -> list[int]:
    """The processes whose parent is ``pid`` (``pgrep -P``)."""
    out = subprocess.run(["pgrep", "-P", str(pid)], capture_output=True, text=True).stdout
    return [int(x) for x in out.split()]


def test_stress_json_in_a_missing_folder_is_refused_before_any_seed_runs(cwd: Path,
                                                                         capsys: pytest.CaptureFixture[str]) -> None:
    assert stress_main(["--seeds", "0:1", "--json", "no/such/figures.json"]) == 2
    _, err = capsys.readouterr()
    assert one_error_line(err) == "error: --json: no/such/figures.json: no folder no/such (create it first)"
    assert not any(cwd.iterdir())


def test_an_api_override_error_names_the_overrides():
    with pytest.raises(SceneError, match=r"controller\.fixed_time: must be > 0 s, got -1 \(the value given in overrides\)$"):
        load_scene(GOOD, {"controller.fixed_time": -1})
