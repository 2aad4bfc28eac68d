"""Reliability: hostile input, graceful degradation, deadlock (Remark 4), faults, interruption.

The hostile-input cases here complement tests/test_scene_and_cli.py (which covers ~25
others); every one must give exit 2 and one ``error: src: key: problem`` line, and must
not create the output folder.  Closed-loop cases are small and short so the default run
stays quick; the randomised suite is tests/test_stress.py (``pytest -m stress``).
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
import warnings
from pathlib import Path

import numpy as np
import pytest

from ftcbf_mj.experiments import stress
from ftcbf_mj.api import run
from ftcbf_mj.cli import main, stress_main
from ftcbf_mj.control import FleetController
from ftcbf_mj.control.solvers.problem import STATUS_FALLBACK_INFEASIBLE, STATUS_FALLBACK_SOLVER, STATUS_SOLVED
from ftcbf_mj.inputs import fleet_params
from ftcbf_mj.recording import verify
from ftcbf_mj.scene import SceneWarning, load_scene
from scene_texts import GOOD

ROOT = Path(__file__).resolve().parents[1]


def R(old: str, new: str) -> str:
    assert old in GOOD
    return GOOD.replace(old, new, 1)


def AG0(extra: str) -> str:
    """GOOD with extra keys in agents[0]."""
    return R("goal = [3.0, 0.0]", "goal = [3.0, 0.0]\n" + extra)


def CT(extra: str) -> str:
    """GOOD with extra keys in [controller]."""
    return R("safety_distance = 0.5", "safety_distance = 0.5\n" + extra)


def FLEET(body: str) -> str:
    return 'duration = 1.0\n[fleet]\n' + body + "\n"


def FAULT(body: str) -> str:
    return GOOD + "\n[[faults]]\n" + body + "\n"


HOSTILE = [
    # syntax and types
    ("empty file", "", "duration: missing (a number is required)"),
    ("binary file", b"\xff\xfe\x00duration", "cannot read"),
    ("duplicate key", 'duration = 1.0\nduration = 2.0\n', "not valid TOML"),
    ("duration bool", R("duration = 1.0", "duration = true"), "duration: must be a number, got True"),
    ("duration array", R("duration = 1.0", "duration = [1]"), "duration: must be a number, got [1]"),
    ("name not a string", R('name = "two"', "name = 5"), "name: must be a string, got 5"),
    ("seed float", R("duration = 1.0", "duration = 1.0\nseed = 1.5"), "seed: must be an integer, got 1.5"),
    ("seed negative", R("duration = 1.0", "duration = 1.0\nseed = -3"), "seed: must be >= 0"),
    ("controller not a table", GOOD.replace("[controller]\nsafety_distance = 0.5\n", "controller = 3\n"),
     "controller: must be a table, got 3"),
    ("agents not an array", "duration = 1.0\nagents = 5\n", "agents: must be an array of tables"),
    ("agents of ints", "duration = 1.0\nagents = [1, 2]\n", "agents[0]: must be a table, got 1"),
    ("start a string", R("start = [0.0, 0.0]", 'start = "origin"'), 'agents[0].start: must be 2 or 3 numbers, got "origin"'),
    ("start 4 numbers", R("start = [0.0, 0.0]", "start = [0.0, 0.0, 0.0, 1.0]"), "agents[0].start: must be 2 or 3 numbers"),
    ("goal nested", R("goal = [3.0, 0.0]", "goal = [[3.0], 0.0]"), "agents[0].goal: must be 2 numbers, got [3.0]"),
    ("goal bool", R("goal = [3.0, 0.0]", "goal = [true, 0.0]"), "agents[0].goal: must be 2 numbers, got True"),
    ("cooperative a string", AG0('cooperative = "yes"'), 'agents[0].cooperative: must be true or false, got "yes"'),
    ("robot an int", AG0("robot = 1"), "agents[0].robot: must be a string, got 1"),
    ("agent name an int", AG0("name = 3"), "agents[0].name: must be a string, got 3"),
    ("duplicate agent names", AG0('name = "a"').replace("goal = [3.0, 2.0]", 'goal = [3.0, 2.0]\nname = "a"'),
     "agents: duplicate agent name 'a'"),
    ("unknown agent key", AG0("foo = 1"), "agents[0].foo: unknown key (known here:"),
    ("policy an int", CT("neighbor_policy = 3"), "controller.neighbor_policy: must be a string, got 3"),
    ("solver unknown", CT('solver = "gurobi"'), "controller.solver: must be one of 'osqp', 'batched'"),
    ("max_neighbors float", CT("max_neighbors = 2.5"), "controller.max_neighbors: must be an integer, got 2.5"),
    # missing keys
    ("start missing", R("start = [0.0, 0.0]\n", ""), "agents[0].start: missing (must be 2 or 3 numbers)"),
    ("goal missing", R("goal = [3.0, 0.0]\n", ""), "agents[0].goal: missing (must be 2 numbers)"),
    ("fleet radius missing", FLEET('layout = "antipodal"\ncount = 4'), "fleet.radius: missing (a number is required)"),
    ("fleet layout missing", FLEET("count = 4\nradius = 5.0"), "fleet.layout: missing (a string is required)"),
    # NaN and infinities, huge numbers
    ("start nan", R("start = [0.0, 0.0]", "start = [nan, 0.0]"), "agents[0].start: must be finite numbers, got nan"),
    ("yaw inf", R("start = [0.0, 0.0]", "start = [0.0, 0.0, inf]"), "agents[0].start: must be finite numbers, got inf"),
    ("d_s -inf", R("safety_distance = 0.5", "safety_distance = -inf"), "controller.safety_distance: must be a finite"),
    ("robot mass nan", AG0("robot_params = { mass = nan }"), "agents[0].robot_params.mass: must be a finite number"),
    ("goal 1e308", R("goal = [3.0, 0.0]", "goal = [1e308, 0.0]"), "agents[0].goal: must be numbers within +-1e+06"),
    ("duration 1e300", R("duration = 1.0", "duration = 1e300"), "duration: must be <= 1e+06"),
    ("mu 1e300", CT("mu = 1e300"), "controller.mu: must be <= 1000"),
    ("T below control period", CT("fixed_time = 1e-300"), "controller.fixed_time: must be at least one control period"),
    ("fault start nan", FAULT('kind = "dead"\nagent = 0\nstart = nan'), "faults[0].start: must be a finite number"),
    ("push inf", FAULT('kind = "push"\nagent = 0\nforce = [inf, 0]'), "faults[0].force: must be 2 finite numbers"),
    ("push 1e300", FAULT('kind = "push"\nagent = 0\nforce = [1e300, 0]'), "faults[0].force: must be at most 100000 N"),
    # negative or zero distances and times
    ("control_dt zero", R("duration = 1.0", "duration = 1.0\ncontrol_dt = 0.0"), "control_dt: must be > 0, got 0"),
    ("physics_dt over control_dt", R("duration = 1.0", "duration = 1.0\nphysics_dt = 0.05"),
     "physics_dt: must be <= control_dt"),
    ("physics_dt not a divisor", R("duration = 1.0", "duration = 1.0\nphysics_dt = 0.003"),
     "control_dt / physics_dt must be an integer"),
    ("per-agent d_s zero", AG0("safety_distance = 0"), "agents[0].safety_distance: must be > 0 m, got 0"),
    ("input limit negative", CT("input_limit = -1"), "controller.input_limit: must be > 0, got -1"),
    ("goal radius zero", CT("goal_radius = 0"), "controller.goal_radius: must be > 0, got 0"),
    ("velocity filter negative", CT("velocity_filter = -1"), "controller.velocity_filter: must be >= 0"),
    ("deadlock bias negative", CT("deadlock_bias = -1"), "controller.deadlock_bias: must be >= 0"),
    ("robot radius zero", AG0("robot_params = { radius = 0.0 }"), "agents[0].robot_params.radius: must be > 0, got 0"),
    ("robot radius negative", AG0("robot_params = { radius = -0.2 }"), "agents[0].robot_params.radius: must be > 0"),
    ("diffdrive lookahead negative", AG0('robot = "diffdrive"\nrobot_params = { lookahead = -0.1 }'),
     "agents[0].robot_params.lookahead: must be >= 0"),
    ("ellipse axis zero", AG0("safe_set = { ellipse = { semi_axes = [0, 5] } }"),
     "agents[0].safe_set.ellipse.semi_axes: must be > 0"),
    ("box inverted", AG0("safe_set = { box = { lo = [5, 5], hi = [-5, -5] } }"),
     "agents[0].safe_set.box.hi: must be above lo"),
    ("arena inverted", GOOD + "\n[arena]\nlo = [5, 5]\nhi = [0, 0]\n", "arena.hi: must be above lo"),
    ("fleet radius zero", FLEET('layout = "antipodal"\ncount = 4\nradius = 0.0'), "fleet.radius: must be > 0, got 0"),
    ("fleet spacing zero", FLEET('layout = "random"\ncount = 5\nlo = [0, 0]\nhi = [20, 20]\nmin_spacing = 0'),
     "fleet.min_spacing: must be > 0"),
    ("fleet jitter negative", FLEET('layout = "antipodal"\ncount = 4\nradius = 5.0\njitter = -1'),
     "fleet.jitter: must be >= 0"),
    ("fleet ellipse negative", FLEET('layout = "antipodal"\ncount = 4\nradius = 5.0\nsafe_ellipse = { semi_minor = -1 }'),
     "fleet.safe_ellipse.semi_minor: must be > 0"),
    # huge counts and empty fleets
    ("fleet count zero", FLEET('layout = "antipodal"\ncount = 0\nradius = 5.0'), "fleet.count: must be >= 1, got 0"),
    ("fleet count negative", FLEET('layout = "antipodal"\ncount = -4\nradius = 5.0'), "fleet.count: must be >= 1"),
    ("fleet count a string", FLEET('layout = "antipodal"\ncount = "ten"\nradius = 5.0'), 'fleet.count: must be an integer, got "ten"'),
    ("fleet count 1e9", FLEET('layout = "antipodal"\ncount = 1e9\nradius = 5.0'), "fleet.count: must be <= 100000"),
    ("empty agents list", "duration = 1.0\nagents = []\n", "the scene has no agents"),
    ("fleet not a table", "duration = 1.0\nfleet = 3\n", "fleet: must be a table, got 3"),
    ("too many agent-steps", FLEET('layout = "antipodal"\ncount = 100000\nradius = 20000.0').replace(
        "duration = 1.0", "duration = 6.0"), "duration: 100000 agents x 600 control steps"),
    ("random box cannot hold the fleet", FLEET('layout = "random"\ncount = 50000\nlo = [0, 0]\nhi = [20, 20]\nmin_spacing = 1.0'),
     "fleet.min_spacing: cannot place 50000 points"),
    ("max_neighbors huge", CT("max_neighbors = 100000000"), "controller.max_neighbors: must be <= 1000"),
    ("noncooperative over count", FLEET('layout = "antipodal"\ncount = 4\nradius = 5.0\nnoncooperative = 9'),
     "fleet.noncooperative: must be <= 4"),
    # geometry: overlapping starts, goals outside safe sets
    ("overlap of two uncontrolled robots", R("start = [0.0, 2.0]", "start = [0.0, 0.1]").replace(
        "goal = [3.0, 0.0]", "goal = [3.0, 0.0]\navoids_agents = false").replace(
        "goal = [3.0, 2.0]", "goal = [3.0, 2.0]\navoids_agents = false"), "overlap at start"),
    ("fleet too dense for Theorem 2", FLEET('layout = "antipodal"\ncount = 100\nradius = 2.0'), "Theorem 2 needs more than"),
    ("diffdrive controlled points too close",
     GOOD.replace("start = [0.0, 2.0]", "start = [0.0, 0.95]").replace("goal = [3.0, 0.0]", 'goal = [3.0, 0.0]\nrobot = "diffdrive"')
     .replace("goal = [3.0, 2.0]", 'goal = [3.0, 2.0]\nrobot = "diffdrive"').replace("start = [0.0, 0.0]", "start = [0.0, 0.0, 1.5708]")
     .replace("start = [0.0, 0.95]", "start = [0.0, 0.95, -1.5708]"),
     "controlled points start 0.750 m apart, Theorem 2 needs more than"),
    ("start outside safe set", AG0("safe_set = { ellipse = { center = [3, 0], semi_axes = [1, 1] } }"),
     "agents[0].start: [0.0, 0.0] is outside the agent's safe_set"),
    ("goal outside workspace", GOOD + "\n[workspace]\nbox = { lo = [-1, -1], hi = [2, 3] }\n",
     "agents[0].goal: [3.0, 0.0] is outside the agent's workspace"),
    ("workspace an ellipse", GOOD + "\n[workspace]\nellipse = { semi_axes = [10, 10] }\n", "workspace: must be box"),
    ("safe set empty", AG0("safe_set = {}"), "agents[0].safe_set: must hold exactly one of"),
    ("safe set both kinds", AG0("safe_set = { ellipse = { semi_axes = [5, 5] }, box = { lo = [-5, -5], hi = [5, 5] } }"),
     "must be exactly one of ellipse"),
    # unknown robots and robot parameters
    ("unknown robot table", GOOD + "\n[robots.tank]\nradius = 1\n", "robots.tank: unknown key (known here: diffdrive, holonomic)"),
    ("robots not a table", GOOD.replace('name = "two"', 'name = "two"\nrobots = 3'), "robots: must be a table, got 3"),
    ("unknown robot parameter", AG0("robot_params = { wheelz = 1 }"),
     "agents[0].robot_params.wheelz: unknown key (known here: kv, lookahead, mass"),
    ("robot_params not a table", AG0("robot_params = 3"), "agents[0].robot_params: must be a table, got 3"),
    ("holonomic with lookahead", AG0("robot_params = { lookahead = 0.3 }"), "holonomic RobotParams.lookahead must be 0.0"),
    # bad fault tables
    ("faults not an array", GOOD.replace('name = "two"', 'name = "two"\nfaults = 3'), "faults: must be an array of tables"),
    ("faults a single table", GOOD + '\n[faults]\nkind = "dead"\nagent = 0\n', "faults: must be an array of tables"),
    ("fault kind missing", FAULT("agent = 0"), "faults[0].kind: must be one of dropout, worst_case"),
    ("fault kind an int", FAULT("kind = 3\nagent = 0"), "faults[0].kind: must be one of"),
    ("fault agent missing", FAULT('kind = "dead"'), "faults[0].agent: missing"),
    ("fault agent out of range", FAULT('kind = "dead"\nagent = 7'), "faults[0].agent: must be an agent index 0..1, got 7"),
    ("fault agent negative", FAULT('kind = "dead"\nagent = -1'), "faults[0].agent: must be an agent index 0..1"),
    ("fault agent float", FAULT('kind = "dead"\nagent = 0.0'), "faults[0].agent: must be an agent index"),
    ("fault end before start", FAULT('kind = "dead"\nagent = 0\nstart = 0.5\nend = 0.2'), "faults[0].end: must be >= start"),
    ("fault start after the run", FAULT('kind = "dead"\nagent = 0\nstart = 5.0'), "faults[0].start: must be <= 1, got 5"),
    ("delay steps missing", FAULT('kind = "delay"\nagent = 0'), "faults[0].steps: must be an integer 1..1000"),
    ("delay steps a string", FAULT('kind = "delay"\nagent = 0\nsteps = "3"'), "faults[0].steps: must be an integer"),
    ("push force missing", FAULT('kind = "push"\nagent = 0'), "faults[0].force: must be 2 finite numbers"),
    ("push force 1 number", FAULT('kind = "push"\nagent = 0\nforce = [1]'), "faults[0].force: must be 2 finite numbers"),
    ("saturate limit missing", FAULT('kind = "saturate"\nagent = 0'), "faults[0].limit: missing"),
    ("saturate limit negative", FAULT('kind = "saturate"\nagent = 0\nlimit = -1'), "faults[0].limit: must be >= 0"),
    ("dead gain a string", FAULT('kind = "dead"\nagent = 0\ngain = "x"'), "faults[0].gain: must be a finite number"),
    ("dead gain above 1", FAULT('kind = "dead"\nagent = 0\ngain = 1e9'), "faults[0].gain: must be <= 1"),
    ("dropout of itself", FAULT('kind = "dropout"\nagent = 0\nneighbor = 0'), "faults[0].neighbor: must be another agent"),
    ("fault unknown key", FAULT('kind = "dead"\nagent = 0\nwhen = 1'), "faults[0].when: unknown key for a dead fault"),
]


@pytest.mark.parametrize("label,text,expected", HOSTILE, ids=[h[0] for h in HOSTILE])
def test_hostile_scene_gives_exit_2_and_one_line(tmp_path, capsys, label, text, expected):
    p = tmp_path / "s.toml"
    p.write_bytes(text) if isinstance(text, bytes) else p.write_text(text)
    out = tmp_path / "out"
    t0 = time.perf_counter()
    code = main(["run", str(p), "--out", str(out), "--engine", "ideal", "--quiet", "--no-recording"])
    err = capsys.readouterr().err
    assert code == 2, err
    assert err.startswith("error: ") and err.count("\n") == 1, err
    assert expected in err, err
    assert str(p) in err or "--set" in err, err  # names the file
    assert "Traceback" not in err
    assert not out.exists(), "bad input must not create the output folder"
    assert time.perf_counter() - t0 < 30, "validation must not hang on hostile input"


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


# --------------------------------------------------------------------------------------
# physical-sense warnings (a scene that runs, but not as the user probably meant)
# --------------------------------------------------------------------------------------


def test_unreachable_goal_warns_with_the_shortest_arrival_time(tmp_path, capsys):
    p = tmp_path / "s.toml"
    p.write_text(R("goal = [3.0, 0.0]", "goal = [300.0, 0.0]"))
    code = main(["run", str(p), "--out", str(tmp_path / "o"), "--engine", "ideal", "--quiet", "--no-recording"])
    err = capsys.readouterr().err
    assert code == 0
    lines = [x for x in err.splitlines() if x.startswith("warning: ")]
    assert len(lines) == 1, err
    w = lines[0]
    assert f"{p}: agents[0].goal: unreachable before T = 5 s" in w, w
    # 300 m - 0.1 m goal radius at 10 m/s (axis-aligned: the box allows 10 m/s along x)
    assert "takes at least 30 s" in w and "longer than the run's duration 1 s" in w, w
    assert "Traceback" not in err


def test_unreachable_goal_diagonal_and_diffdrive_speeds():
    # diagonal: the box |u_x|, |u_y| <= 10 allows 10 sqrt(2) m/s along the diagonal
    text = GOOD.replace("goal = [3.0, 0.0]", "goal = [100.0, 100.0]")
    with pytest.warns(SceneWarning, match=r"at most 14\.1 m/s takes at least 9\.99 s"):
        load_scene(text)
    # a diffdrive robot is bounded by its wheels: 25 rad/s x 0.08 m = 2 m/s forward
    text = GOOD.replace("goal = [3.0, 0.0]", 'goal = [30.0, 0.0]\nrobot = "diffdrive"')
    with pytest.warns(SceneWarning, match=r"agents\[0\]\.goal: unreachable before T = 5 s"):
        load_scene(text)
    with warnings.catch_warnings():
        warnings.simplefilter("error", SceneWarning)
        load_scene(GOOD)  # reachable: no warning


def test_goals_too_close_and_small_safety_distance_warn():
    with pytest.warns(SceneWarning, match="cannot both reach their goals"):
        load_scene(GOOD.replace("goal = [3.0, 2.0]", "goal = [3.0, 0.1]"))
    with pytest.warns(SceneWarning, match="under the bodies' size"):
        load_scene(AG0("robot_params = { radius = 0.6 }"))


def test_random_fleet_of_twenty_thousand_validates_quickly():
    text = FLEET('layout = "random"\ncount = 20000\nlo = [-300, -300]\nhi = [300, 300]\nmin_spacing = 1.0')
    t0 = time.perf_counter()
    with pytest.warns(SceneWarning, match="unreachable before T"):  # 1 s is short for a 600 m box
        sc = load_scene(text)
    assert sc.n_agents == 20000
    assert time.perf_counter() - t0 < 20


# --------------------------------------------------------------------------------------
# graceful degradation: one agent's QP fails, only that agent falls back
# --------------------------------------------------------------------------------------


def ram_scene(duration: float = 2.0) -> dict:
    """A slow agent (1 m/s) that an uncontrolled agent drives straight at, at ~10 m/s:
    its QP turns infeasible (it cannot leave as fast as the rammer closes); two others
    far away must not notice."""
    return {"name": "ram", "duration": duration, "seed": 3, "controller": {"measurement_error": 0.1},
            "agents": [
                {"name": "slow", "start": [0.0, 0.0], "goal": [0.0, -0.5], "input_limit": 1.0},
                {"name": "rammer", "start": [-6.0, 0.0], "goal": [6.0, 0.0], "avoids_agents": False},
                {"name": "far_a", "start": [-3.0, 8.0], "goal": [3.0, 8.0]},
                {"name": "far_b", "start": [3.0, 10.0], "goal": [-3.0, 10.0]},
            ]}


@pytest.mark.parametrize("engine", ["ideal", "mujoco"])
def test_infeasible_agent_alone_falls_back_and_is_counted(engine, tmp_path):
    res = run(ram_scene(), engine=engine, out_dir=tmp_path / "o", recording=False)
    st = res.trajectory["qp_status"]
    s = res.summary
    per_agent = np.count_nonzero(st != STATUS_SOLVED, axis=0)
    assert per_agent[0] > 0 and per_agent[1:].sum() == 0, per_agent
    assert np.all(st[st != STATUS_SOLVED] == STATUS_FALLBACK_INFEASIBLE)
    assert s["qp_failures"] == s["qp_fallbacks_infeasible"] == per_agent[0]
    fb = [e for e in res.events if e.kind == "fallback"]
    assert len(fb) == s["qp_failures"] == s["events"]["fallback"]
    assert all(e.agent == 0 and "fallback_infeasible" in e.message for e in fb)
    logged = [json.loads(x) for x in (tmp_path / "o" / "events.jsonl").read_text().splitlines()]
    assert sum(e["kind"] == "fallback" for e in logged) == len(fb)
    # the others go on: they arrive; nothing is NaN
    assert s["arrival_time_s"][2] is not None and s["arrival_time_s"][3] is not None
    for k, v in res.trajectory.items():
        if np.asarray(v).dtype.kind == "f":
            assert not np.any(np.isnan(v)), k
    assert np.all(np.abs(res.trajectory["command"][:, 0]) <= 1.0 + 1e-6), "the fallback stays input-feasible"
    assert not stress.check_result(res).problems


def test_solver_answer_is_judged_by_the_row_check(monkeypatch):
    """OSQP says 'solved' but returns a wrong point (or NaN) for one agent: that agent
    alone gets the fallback (cause: solver), the others keep their solutions."""
    import osqp

    from ftcbf_mj.control.solvers import osqp as osqp_solver

    orig = osqp_solver.OsqpSolver._solve_one
    solved = int(osqp.SolverStatus.OSQP_SOLVED)

    def lying(self, qp, i):
        x, st, it = orig(self, qp, i)
        if i == 2 and x is not None:
            x = np.array(x, dtype=float)
            x[:2] = (1e3, -1e3) if self._calls % 2 else (np.nan, np.nan)
            self._calls += 1
            return x, solved, it
        return x, st, it

    monkeypatch.setattr(osqp_solver.OsqpSolver, "_calls", 0, raising=False)
    monkeypatch.setattr(osqp_solver.OsqpSolver, "_solve_one", lying)
    res = run(ram_scene(1.0), engine="ideal", recording=False, solver="osqp")
    st = res.trajectory["qp_status"]
    assert np.all(st[:, 2] == STATUS_FALLBACK_SOLVER)
    assert np.all(st[:, 3] == STATUS_SOLVED)
    assert res.summary["qp_fallbacks_solver"] == st.shape[0]
    assert np.all(np.isfinite(res.trajectory["command"]))
    assert np.all(np.abs(res.trajectory["command"][:, 2]) <= 10.0 + 1e-6)
    msgs = [e.message for e in res.events if e.kind == "fallback" and e.agent == 2]
    assert len(msgs) == st.shape[0] and all("fallback_solver" in m for m in msgs)


# --------------------------------------------------------------------------------------
# deadlock (Remark 4)
# --------------------------------------------------------------------------------------


def test_deadlock_bias_is_cost_only():
    """The bias changes the linear cost on v and nothing else: every row is the same."""
    sc = load_scene(stress.symmetric_swap(4, radius=3.0, duration=1.0))
    params = fleet_params(sc)
    ctrl = FleetController(params)
    from ftcbf_mj.sensing import Sensor, neighbour_pairs

    pts = np.array([[0.4, 0.0], [0.0, 0.4], [-0.4, 0.0], [0.0, -0.4]])
    sensor = Sensor(params.sensing_radius, params.measurement_error, params.velocity_error, params.estimate_model,
                    params.velocity_filter, sc.control_dt, np.random.default_rng(0))
    obs = sensor.observe(pts, np.zeros((4, 2)), np.zeros(4), neighbour_pairs(pts, params.sensing_radius))
    qp0, diag = ctrl.assemble(obs)
    qp1, _ = ctrl.assemble(obs)
    ctrl.deadlock.last_delta1[:] = 1.0
    ctrl.deadlock.stall[:] = 10.0  # stalled for long: deadlocked
    ctrl.deadlock.apply(qp1, params, obs.own_velocity, diag.V)
    assert ctrl.deadlock.deadlocked.all()
    for name in qp0.__dataclass_fields__:
        if name != "v_f":
            assert np.array_equal(getattr(qp0, name), getattr(qp1, name)), name
    assert not np.allclose(qp0.v_f, qp1.v_f)
    # to the right of the goal direction: agent 0 at +x heads to -x, its right is +y
    dv = qp0.v_f - qp1.v_f
    assert dv[0, 1] > 0 and abs(dv[0, 0]) < 1e-9 * abs(dv[0, 1])


@pytest.mark.parametrize("engine", ["ideal", "mujoco"])
def test_perfectly_symmetric_ten_robot_swap_finishes(engine):
    res = run(stress.symmetric_swap(10, radius=10.0, eps=0.0, duration=8.0), engine=engine, recording=False)
    s = res.summary
    assert s["goals_reached"] == 10, s["arrival_time_s"]
    # Every detected deadlock was resolved.  On MuJoCo the jam always forms and the bias ends
    # it; on the ideal engine floating-point round-off in the latest-velocity estimates can
    # break the symmetry first (docs/reliability.md, swap table), so detection is not asserted.
    assert s["deadlocked_at_end"] == 0
    if engine == "mujoco":
        assert s["deadlocks"] > 0
    assert s["events"]["deadlock"] == s["deadlocks"]
    assert s["min_pair_distance_m"] >= s["safety_distance_m"]
    assert s["collisions"] == 0
    assert not stress.check_result(res).problems


def test_symmetric_swap_without_the_bias_deadlocks():
    """The control experiment: the same swap with the mechanism off never finishes."""
    res = run(stress.symmetric_swap(4, radius=5.0, bias=0.0, duration=6.0), engine="ideal", recording=False)
    assert res.summary["goals_reached"] == 0 and res.summary["deadlocks"] == 0
    res = run(stress.symmetric_swap(4, radius=5.0, duration=6.0), engine="ideal", recording=False)
    assert res.summary["goals_reached"] == 4


def test_fleeing_agent_is_not_called_deadlocked():
    """Running away from an uncontrolled agent is fast motion away from the goal, not a stall."""
    res = run(ram_scene(), engine="ideal", recording=False)
    assert res.summary["deadlocks"] == 0


# --------------------------------------------------------------------------------------
# faults: in the summary, in the recording's event log; covered pairs stay safe
# --------------------------------------------------------------------------------------


def fault_scene(fault: dict, engine: str = "ideal") -> dict:
    """Four agents crossing; agent 0 carries the fault from 0.3 s to 1.3 s."""
    return {"name": f"fault_{fault['kind']}", "duration": 2.5, "seed": 5, "engine": engine,
            "controller": {"measurement_error": 0.1, "input_limit": 4.0},
            "agents": [
                {"start": [-3.0, 0.0], "goal": [3.0, 0.0]},
                {"start": [3.0, 0.2], "goal": [-3.0, 0.2]},
                {"start": [0.1, -3.0], "goal": [0.1, 3.0]},
                {"start": [-0.2, 3.0], "goal": [-0.2, -3.0]},
            ],
            "faults": [{"agent": 0, "start": 0.3, "end": 1.3, **fault}]}


FAULTS = [
    {"kind": "dropout"},
    {"kind": "dropout", "neighbor": 1},
    {"kind": "worst_case"},
    {"kind": "delay", "steps": 5},
    {"kind": "saturate", "limit": 1.0},
    {"kind": "dead"},
    {"kind": "push", "force": [0.0, 30.0]},
]


@pytest.mark.parametrize("fault", FAULTS, ids=lambda f: "-".join(str(v) for v in f.values()))
def test_fault_is_in_summary_and_recording_and_covered_pairs_stay_safe(fault, tmp_path):
    engine = "mujoco" if fault["kind"] in ("push", "dead", "saturate") else "ideal"
    res = run(fault_scene(fault, engine), out_dir=tmp_path / "o", recording=True)
    s = res.summary
    (entry,) = s["faults"]
    assert entry["kind"] == fault["kind"] and entry["agent"] == 0
    assert entry["start_s"] == 0.3 and entry["end_s"] == 1.3
    assert abs(entry["active_steps"] - 100) <= 1, entry
    on = [e for e in res.events if e.kind == "fault"]
    assert [e.message for e in on] == [f"fault {fault['kind']} on for agent_0", f"fault {fault['kind']} off for agent_0"]
    assert s["events"]["fault"] == 2
    rrd = tmp_path / "o" / "recording.rrd"
    ok, msg = verify(rrd)
    assert ok, msg
    texts = stress.recording_event_texts(rrd)
    assert any(t.startswith("[fault]") and f"fault {fault['kind']} on" in t for t in texts), texts
    # covered pairs: those with a reliable observer (stress module doc) stay at >= d_s
    chk = stress.check_result(res)
    assert not chk.problems, chk.problems
    if fault["kind"] == "worst_case" or (fault["kind"] == "dropout" and "neighbor" in fault):
        # within the theory (eps bound kept; the dropped neighbour still sees agent 0): every pair covered
        assert s["min_pair_distance_m"] >= s["safety_distance_m"]
    tr = res.trajectory
    k = (tr["t"] >= 0.35) & (tr["t"] < 1.3)
    if fault["kind"] == "dropout" and "neighbor" not in fault:
        assert np.all(tr["n_neighbors"][k, 0] == 0)
    if fault["kind"] == "dead":
        # no authority: the robot no longer follows its commands; on frictionless slide joints it
        # coasts at the velocity it had when the fault began (the others must avoid a coasting body)
        vel = np.diff(tr["position"][:, 0], axis=0) / 0.01
        coast = vel[k[1:]][5:]
        assert np.ptp(coast, axis=0).max() < 0.05, "a dead robot ignores its commands"
    if fault["kind"] == "saturate":
        v = np.linalg.norm(np.diff(tr["position"][:, 0], axis=0), axis=1) / 0.01
        assert np.all(v[k[1:]][5:] <= 1.0 + 0.05), "a saturated robot stays under its limit"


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
# the stress generator itself (the suite is tests/test_stress.py)
# --------------------------------------------------------------------------------------


def test_stress_scene_for_seed_is_reproducible_and_valid():
    for seed in (0, 1, 17, 999, 123456):
        a, b = stress.scene_for_seed(seed), stress.scene_for_seed(seed)
        assert a == b
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", SceneWarning)
            sc = load_scene(a)
        assert 2 <= sc.n_agents <= 20
        # eps never above what the starts allow (Theorem 2's precondition holds)
        ds, eps = a["controller"]["safety_distance"], a["controller"]["measurement_error"]
        assert stress.scenes._start_spacing(a) > ds + 2 * eps


def test_stress_run_seed_checks_a_run():
    chk = stress.run_seed(4, engine="ideal")
    assert chk.seed == 4 and chk.n_agents >= 2
    assert isinstance(chk.problems, list)


def test_inherited_violations_are_held_not_excused_forever():
    """A violation that began excused is no failure while the pair comes no closer; it is once
    the points close in by more than HOLD_TOL_M, and a violation that began strict always is."""
    tol = stress.HOLD_TOL_M
    # one pair, 6 steps: under d_s throughout; excused (not strict) at steps 0-1
    under = np.ones((6, 3), dtype=bool)
    strict = np.ones((6, 3), dtype=bool)
    strict[:2, :2] = False  # pairs 0 and 1 start excused; pair 2 is strict from the start
    dq = np.array([[0.50, 0.50, 0.50],
                   [0.48, 0.48, 0.48],
                   [0.48, 0.48 - 0.5 * tol, 0.47],
                   [0.49, 0.48 - 2 * tol, 0.47],
                   [0.50, 0.46, 0.47],
                   [0.52, 0.46, 0.47]])
    inh, deep = stress.checks._inherited(under, strict, dq)
    assert inh[2:, 0].all() and not deep[:, 0].any()  # held, then recovering
    assert inh[2:, 1].all() and deep[3:, 1].all() and not deep[2, 1]  # closes in past the tolerance
    assert not inh[:, 2].any()  # began strict: never inherited
    # a step above d_s ends the episode: a later violation is new (strict) again
    under[3, 0] = False
    inh, _ = stress.checks._inherited(under, strict, dq)
    assert inh[2, 0] and not inh[4:, 0].any()


def chase_scene(gap: float, limit: float, **controller) -> dict:
    """An uncontrolled holonomic robot starts ``gap`` from a standing one and drives through it."""
    return {"name": "chase", "duration": 1.5, "seed": 1, "engine": "mujoco",
            "controller": {"measurement_error": 0.05, "input_limit": limit, **controller},
            "agents": [{"name": "stander", "start": [0.0, 0.0], "goal": [0.0, 0.0]},
                       {"name": "rammer", "start": [-gap, 0.0], "goal": [6.0, 0.0], "avoids_agents": False}]}


@pytest.mark.parametrize("gap,limit", [(0.62, 10.0), (0.7, 10.0), (0.62, 5.0)])
def test_rammer_accelerating_from_rest_is_dodged(gap, limit):
    """Theorem 2's start spacing (0.62 > d_s + 2 eps = 0.6) against a rammer that reaches 10-14 m/s
    within one period: the latest-velocity rows and the surprise margin keep the pair >= d_s."""
    res = run(chase_scene(gap, limit), recording=False)
    assert res.summary["min_pair_distance_m"] >= 0.5, res.summary["min_pair_distance_m"]
    assert res.summary["collisions"] == 0 and not stress.check_result(res).problems


def test_rammer_beats_the_filtered_velocity_rows():
    """The control experiment: with the old rows (filtered velocity) the same rammer gets within 0.36 m."""
    res = run(chase_scene(0.7, 10.0, neighbor_velocity="filtered"), recording=False)
    assert res.summary["min_pair_distance_m"] < 0.45


def test_stress_cli_rejects_bad_seeds_and_overrides_in_one_line(capsys):
    assert stress_main(["--seeds", "x"]) == 2
    assert stress_main(["--seeds", "0:2", "--set", "controller.recovery_gain=-2"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err == ["error: --seeds: must be A:B (a half-open range) or a comma list of integers, got 'x'",
                   "error: --set: controller.recovery_gain: must be >= 0, got -2"]


def test_stress_seed_runs_on_a_variant_of_the_controller():
    base = stress.run_seed(4, engine="ideal")
    paper = stress.run_seed(4, engine="ideal", overrides=["controller.neighbor_velocity=filtered"])
    assert base.seed == paper.seed == 4 and base.n_agents == paper.n_agents
    assert not any(p.startswith("run raised") for p in paper.problems), paper.problems
