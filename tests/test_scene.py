"""scene/: the reader (TOML, overrides, the typed table reader), the fleet generators, and the
checks (validation errors and physical-sense warnings).

Every bad scene must give exit 2 and one ``error: src: key: problem`` line through
``ftcbf-mj run``, and must not create the output folder; the messages are the reader's and the
checks'. The CLI's own flags and paths are in tests/test_cli.py.
"""

from __future__ import annotations

import warnings
from pathlib import Path

import pytest

from ftcbf_mj.cli import main
from ftcbf_mj.scene import SceneWarning, apply_overrides, load_scene, parse_override
from scene_texts import AG0, CT, FAULT, FLEET, GOOD, R, write_scene

ROOT = Path(__file__).resolve().parents[1]
SCENES = sorted((ROOT / "scenes").glob("*.toml"))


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


# --------------------------------------------------------------------------------------
# bad scenes: exit 2, one line, nothing written
# --------------------------------------------------------------------------------------


BAD = [
    ("syntax", "duration = \n", "not valid TOML"),
    ("unknown top key", GOOD + "\nbogus = 1\n", "bogus: unknown key"),
    ("unknown controller key", GOOD.replace("safety_distance = 0.5", "safety_distanse = 0.5"),
     "controller.safety_distanse: unknown key"),
    ("goal not numbers", GOOD.replace("goal = [3.0, 0.0]", 'goal = ["a", 0]'), 'agents[0].goal: must be 2 numbers, got "a"'),
    ("goal wrong length", GOOD.replace("goal = [3.0, 0.0]", "goal = [3.0]"), "agents[0].goal: must be 2 numbers"),
    ("nan", GOOD.replace("duration = 1.0", "duration = nan"), "duration: must be a finite number"),
    ("inf", GOOD.replace("safety_distance = 0.5", "safety_distance = inf"), "controller.safety_distance: must be a finite"),
    ("inf names the fix", GOOD.replace("safety_distance = 0.5", "safety_distance = inf"),
     "controller.safety_distance: must be a finite number, got inf; leave it out for the default (0.5)"),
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
    p = write_scene(tmp_path, text)
    out = tmp_path / "out"
    code = main(["run", str(p), "--out", str(out), "--engine", "ideal"])
    err = capsys.readouterr().err
    assert code == 2
    assert err.startswith("error: ") and err.count("\n") == 1, err
    assert expected in err, err
    assert "Traceback" not in err
    assert not out.exists(), "bad input must not create the output folder"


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
    ("start nan", R("start = [0.0, 0.0]", "start = [nan, 0.0]"), "agents[0].start: must be 2 or 3 finite numbers within +-1e+06, got nan"),
    ("yaw inf", R("start = [0.0, 0.0]", "start = [0.0, 0.0, inf]"), "agents[0].start: must be 2 or 3 finite numbers within +-1e+06, got inf"),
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
    ("waypoint outside workspace", AG0("waypoints = [[20.0, 0.0]]") + "\n[workspace]\nbox = { lo = [-1, -1], hi = [4, 3] }\n",
     "agents[0].waypoints[0]: [20.0, 0.0] is outside the agent's workspace"),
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
    code = main(["run", str(p), "--out", str(out), "--engine", "ideal", "--quiet", "--no-recording"])
    err = capsys.readouterr().err
    assert code == 2, err
    assert err.startswith("error: ") and err.count("\n") == 1, err
    assert expected in err, err
    assert str(p) in err or "--set" in err, err  # names the file
    assert "Traceback" not in err
    assert not out.exists(), "bad input must not create the output folder"
    # how fast validation rejects hostile input is measured by benchmarks/bench_validation.py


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
    with pytest.warns(SceneWarning, match="unreachable before T"):  # 1 s is short for a 600 m box
        sc = load_scene(text)
    assert sc.n_agents == 20000  # its validation time: benchmarks/bench_validation.py
