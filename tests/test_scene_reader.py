"""A misspelled scene key is reported as unknown, with a "did you mean", before any missing key (scene.reader, scene.table).

Each case is a scene in which the misspelling also leaves a required key missing (or changes
what the table means), so the old reader reported the missing key and never the typo.
"""

from __future__ import annotations

import pytest

from ftcbf_mj.errors import SceneError, did_you_mean, unknown_key
from ftcbf_mj.scene import TableReader, load_scene
from ftcbf_mj.scene.fleet import FLEET_KEYS
from ftcbf_mj.scene.reader import AGENT_KEYS, FAULT_KEYS, TOP_KEYS

AGENTS = """
[[agents]]
start = [0.0, 0.0]
goal = [3.0, 0.0]
[[agents]]
start = [0.0, 2.0]
goal = [3.0, 2.0]
"""


def message(text: str) -> str:
    with pytest.raises(SceneError) as info:
        load_scene(text)
    msg = str(info.value)
    assert "\n" not in msg
    return msg


@pytest.mark.parametrize(("text", "expected"), [
    # the two cases: a required key misspelled
    ("duraton = 5\n" + AGENTS, "<string>: duraton: unknown key (did you mean 'duration'?)"),
    ("duration = 5\n[[agents]]\nstart = [0, 0]\ngaol = [1, 0]\n",
     "<string>: agents[0].gaol: unknown key (did you mean 'goal'?)"),
    ("duration = 5\n[[agents]]\nstrat = [0, 0]\ngoal = [1, 0]\n",
     "<string>: agents[0].strat: unknown key (did you mean 'start'?)"),
    # a [fleet] whose radius is misspelled (radius is required for the antipodal layout)
    ("duration = 5\n[fleet]\nlayout = 'antipodal'\ncount = 4\nradus = 3.0\n",
     "<string>: fleet.radus: unknown key (did you mean 'radius'?)"),
    ("duration = 5\n[fleet]\nlayot = 'antipodal'\ncount = 4\nradius = 3.0\n",
     "<string>: fleet.layot: unknown key (did you mean 'layout'?)"),
    ("duration = 5\n[fleet]\nlayout = 'antipodal'\ncount = 4\nradius = 3.0\nsafe_ellipse = { semi_minr = 1 }\n",
     "<string>: fleet.safe_ellipse.semi_minr: unknown key (did you mean 'semi_minor'?)"),
    # a fault whose 'kind' is misspelled (kind is required and decides the other keys)
    ("duration = 5\n" + AGENTS + "[[faults]]\nknid = 'dead'\nagent = 0\n",
     "<string>: faults[0].knid: unknown key (did you mean 'kind'?)"),
    ("duration = 5\n" + AGENTS + "[[faults]]\nkind = 'delay'\nagent = 0\nstep = 3\n",
     "<string>: faults[0].step: unknown key for a delay fault (did you mean 'steps'?)"),
    # safe sets: the shape's name and its required keys
    ("duration = 5\n[[agents]]\nstart = [0, 0]\ngoal = [1, 0]\nsafe_set = { elipse = { semi_axes = [2, 1] } }\n",
     "<string>: agents[0].safe_set.elipse: unknown key (did you mean 'ellipse'?)"),
    ("duration = 5\n[[agents]]\nstart = [0, 0]\ngoal = [1, 0]\nsafe_set = { ellipse = { semi_axis = [2, 1] } }\n",
     "<string>: agents[0].safe_set.ellipse.semi_axis: unknown key (did you mean 'semi_axes'?)"),
    ("duration = 5\n[arena]\nlo = [-5, -5]\nhigh = [5, 5]\n" + AGENTS,
     "<string>: arena.high: unknown key (did you mean 'hi'?)"),
    # tables with no required key get the same wording
    ("duration = 5\n[controller]\nfixd_time = 3\n" + AGENTS,
     "<string>: controller.fixd_time: unknown key (did you mean 'fixed_time'?)"),
    ("duration = 5\n[robots]\nholonomc = { radius = 0.2 }\n" + AGENTS,
     "<string>: robots.holonomc: unknown key (did you mean 'holonomic'?)"),
    ("duration = 5\n[[agents]]\nstart = [0, 0]\ngoal = [1, 0]\nrobot_params = { radus = 0.3 }\n",
     "<string>: agents[0].robot_params.radus: unknown key (did you mean 'radius'?)"),
])
def test_a_misspelled_key_is_named_with_a_did_you_mean(text: str, expected: str) -> None:
    assert message(text) == expected


def test_the_unknown_key_is_reported_even_when_a_required_key_is_also_missing() -> None:
    # no goal, no duration at all, and one key nothing like any known key
    msg = message("zzz = 1\n[[agents]]\nstart = [0, 0]\n")
    assert msg.startswith("<string>: zzz: unknown key (known here: ")
    assert "missing" not in msg
    listed = msg.split("(known here: ")[1].rstrip(")").split(", ")
    assert listed == sorted(TOP_KEYS)


def test_with_no_close_match_the_table_keys_are_listed() -> None:
    msg = message("duration = 5\n[[agents]]\nstart = [0, 0]\ngoal = [1, 0]\nqqqq = 1\n")
    listed = msg.split("(known here: ")[1].rstrip(")").split(", ")
    assert set(listed) == set(AGENT_KEYS)
    assert "fixed_time" in listed and "goal" in listed  # per-agent controller keys are known too


def test_a_key_of_another_fault_kind_says_which_kind_it_does_not_belong_to() -> None:
    msg = message("duration = 5\n" + AGENTS + "[[faults]]\nkind = 'dead'\nagent = 0\nforce = [1.0, 0.0]\n")
    assert msg == "<string>: faults[0].force: unknown key for a dead fault (known here: agent, end, gain, kind, start)"


def test_every_listed_key_is_accepted() -> None:
    """The known-key lists must not reject a key the reader reads: each is accepted alone."""
    base = "duration = 5\n"
    assert load_scene(base + "[fleet]\nlayout = 'antipodal'\ncount = 4\nradius = 3.0\njitter = 0.1\n"
                      "noncooperative = 1\nuncontrolled = 1\nrobot = 'holonomic'\n"
                      "safe_ellipse = { semi_minor = 1.0, major_margin = 1.0 }\n").n_agents == 4
    assert set(FLEET_KEYS) >= {"layout", "count", "radius", "lo", "hi", "min_spacing"}
    assert set(FAULT_KEYS) == {"kind", "agent", "start", "end", "neighbor", "steps", "limit", "gain", "force"}


def test_correctly_spelled_scenes_still_report_a_missing_key() -> None:
    assert message(AGENTS) == "<string>: duration: missing (a number is required)"
    assert message("duration = 5\n[[agents]]\nstart = [0, 0]\n") == "<string>: agents[0].goal: missing (must be 2 numbers)"


def test_expect_checks_in_file_order_before_any_read() -> None:
    t = TableReader({"b": 1, "zz": 2, "aa": 3}, "tbl", "f.toml")
    with pytest.raises(SceneError, match=r"^f.toml: tbl.zz: unknown key \(known here: a, b\)$"):
        t.expect(("a", "b"))


def test_did_you_mean_and_unknown_key_wording() -> None:
    assert did_you_mean("duraton", ["seed", "duration"]) == " (did you mean 'duration'?)"
    assert did_you_mean("DURATION", ["duration"]) == " (did you mean 'duration'?)"
    assert did_you_mean("xyz", ["duration"]) == ""
    assert unknown_key("gaol", ["goal", "start"]) == "unknown key (did you mean 'goal'?)"
    assert unknown_key("q", ["start", "goal"]) == "unknown key (known here: goal, start)"
    assert unknown_key("q", ["b", "a"], "for a push fault") == "unknown key for a push fault (known here: a, b)"


def test_a_key_read_but_not_listed_is_a_bug_that_shows_at_once() -> None:
    t = TableReader({"a": 1}, "tbl", "f.toml")
    t.expect(("a",))
    assert t.number("a") == 1.0
    with pytest.raises(AssertionError, match=r"f.toml: tbl.b is read but not in the table's expect\(\) list"):
        t.number("b", 0.0)


def test_obstacle_and_route_keys_are_known() -> None:
    assert {"obstacles"} <= set(TOP_KEYS) and {"waypoints", "route"} <= set(AGENT_KEYS)
    assert message("duration = 5\nobstacle = []\n" + AGENTS) == \
        "<string>: obstacle: unknown key (did you mean 'obstacles'?)"
    assert message("duration = 5\n[[agents]]\nstart = [0, 0]\ngoal = [1, 0]\nwaypoint = [[0.5, 0]]\n") == \
        "<string>: agents[0].waypoint: unknown key (did you mean 'waypoints'?)"


def test_holonomic_accel_limit_auto_is_set_in_mixed_fleets_only():
    """holonomic_accel_limit = "auto" gives holonomic robots MIXED_FLEET_HOLONOMIC_ACCEL in a fleet
    with a rate-limited differential drive, 0 in an all-holonomic one, or with the differential
    drives' rate rows off; the default is 0 (docs/estimation.md, "Mixed fleets")."""
    from ftcbf_mj.scene import build_scene
    from ftcbf_mj.scene.model import MIXED_FLEET_HOLONOMIC_ACCEL

    def limits(agents, **controller):
        sc = build_scene({"name": "t", "duration": 1.0, "agents": agents,
                          "controller": {"fixed_time": 5.0, **controller}})
        return [a.controller.holonomic_accel_limit for a in sc.agents]

    holo = [{"robot": "holonomic", "start": [0, 0], "goal": [3, 0]}, {"robot": "holonomic", "start": [0, 2], "goal": [3, 2]}]
    mixed = [holo[0], {"robot": "diffdrive", "start": [0, 2, 0], "goal": [3, 2]}]
    auto = {"holonomic_accel_limit": "auto"}
    assert limits(holo, **auto) == [0.0, 0.0]
    assert MIXED_FLEET_HOLONOMIC_ACCEL > 0 and limits(mixed, **auto)[0] == MIXED_FLEET_HOLONOMIC_ACCEL
    assert limits(mixed, diffdrive_accel_limit=0.0, **auto)[0] == 0.0
    assert limits(mixed)[0] == 0.0  # the default
    assert limits(mixed, holonomic_accel_limit=1.5)[0] == 1.5
