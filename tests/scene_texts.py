"""Scene texts and scene builders shared by the test files (imported, not collected).

The one fixture module of tests/: a scene that more than one test file runs lives here, with
the helpers that derive hostile variants from it.  Scenes used by one file only stay there.

* ``GOOD``: two holonomic agents driving 3 m in parallel, 2 m apart (valid, safe, arrives);
  ``R``, ``AG0``, ``CT``, ``FLEET``, ``FAULT`` build variants of it for the validation tables.
* ``SAFE_SCENE`` / ``UNSAFE_SCENE``: a pair that passes safely / a blind pair that collides
  (the API, assertion and plugin tests).
* ``ram_scene``: one slow agent rammed by an uncontrolled one, two bystanders far away (the
  solver fallback and the deadlock tests).
* ``two_agent_scene``: two agents 1 m apart, agent 0 in an ellipse (the row and input tests).
"""

from __future__ import annotations

from pathlib import Path

from ftcbf_mj.scene import Scene, load_scene

# Two holonomic agents, 2 m apart, driving 3 m in parallel: valid, safe, arrives.
GOOD = """
name = "two"
duration = 1.0
[controller]
safety_distance = 0.5
[[agents]]
start = [0.0, 0.0]
goal = [3.0, 0.0]
[[agents]]
start = [0.0, 2.0]
goal = [3.0, 2.0]
"""

# Two holonomic agents passing each other on the ideal engine: safe, both arrive (a fraction of a second to run).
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

# Two agents that ignore each other (avoids_agents = false) driving head-on: they collide.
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


def write_scene(tmp_path: Path, text: str, name: str = "s.toml") -> Path:
    """``text`` written to ``tmp_path / name``; the path."""
    p = tmp_path / name
    p.write_text(text)
    return p


def R(old: str, new: str) -> str:
    """GOOD with the first ``old`` replaced by ``new`` (``old`` must be in GOOD)."""
    assert old in GOOD
    return GOOD.replace(old, new, 1)


def AG0(extra: str) -> str:
    """GOOD with extra keys in agents[0]."""
    return R("goal = [3.0, 0.0]", "goal = [3.0, 0.0]\n" + extra)


def CT(extra: str) -> str:
    """GOOD with extra keys in [controller]."""
    return R("safety_distance = 0.5", "safety_distance = 0.5\n" + extra)


def FLEET(body: str) -> str:
    """A one-second scene whose agents come from a [fleet] table with ``body``."""
    return 'duration = 1.0\n[fleet]\n' + body + "\n"


def FAULT(body: str) -> str:
    """GOOD with one [[faults]] table holding ``body``."""
    return GOOD + "\n[[faults]]\n" + body + "\n"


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


def two_agent_scene(**controller) -> Scene:
    """Agent 0 at the origin inside an ellipse, agent 1 one metre to its right; ``controller`` keys
    override d_s = 0.5, R_s = 1.5, eps = 0.1."""
    ctrl = {"safety_distance": 0.5, "sensing_radius": 1.5, "measurement_error": 0.1, **controller}
    return load_scene({
        "duration": 1.0,
        "controller": ctrl,
        "agents": [
            {"start": [0.0, 0.0], "goal": [5.0, 0.0],
             "safe_set": {"ellipse": {"center": [2.5, 0.0], "semi_axes": [4.0, 2.0]}}},
            {"start": [1.0, 0.0], "goal": [-5.0, 0.0]},
        ],
    })
