"""Obstacles in a run: the rows in the QP, the fallback's weighting, the loop's clearance and contacts,
the summary and trajectory fields, --check, waypoints, and assert_clear_of_obstacles."""

from __future__ import annotations

import numpy as np
import pytest

import ftcbf_mj as fm
from ftcbf_mj.control import FleetController
from ftcbf_mj.control.solvers import fallback_velocity, make_solver
from ftcbf_mj.control.solvers.problem import ROW_OBSTACLE, ROW_USER, STATUS_SOLVED, QPBatch
from ftcbf_mj.inputs import fleet_params
from ftcbf_mj.results import safety_verdict
from ftcbf_mj.sensing import Observations

WALL_RUN = """
name = "wall_run"
duration = {duration}
engine = "{engine}"
[controller]
fixed_time = 4.0
sensing_radius = 3.0
measurement_error = 0.1
input_limit = 1.5
holonomic_accel_limit = 3.0
tracking_margin = 0.03
[[obstacles]]
name = "wall"
box = {{ center = [0.0, 0.0], size = [0.4, 4.0] }}
[[obstacles]]
name = "pillar"
circle = {{ center = [0.0, 3.5], radius = 0.4 }}
[[agents]]
name = "runner"
start = [-2.5, 0.2]
goal = [2.5, 0.2]
{agent}
"""


def wall_scene(duration: float = 4.0, engine: str = "ideal", agent: str = "") -> fm.Scene:
    return fm.load_scene(WALL_RUN.format(duration=duration, engine=engine, agent=agent))


@pytest.fixture(scope="module")
def wall_run() -> fm.Result:
    return fm.run(wall_scene(), out_dir=None, recording=False)


def test_obstacle_rows_in_the_qp_after_the_user_barriers():
    sc = wall_scene()
    p = fleet_params(sc)
    ctrl = FleetController(p, "batched")
    x = np.array([[-0.5, 1.0]])
    obs = Observations(own_position=x, own_velocity=np.zeros((1, 2)), own_heading=np.zeros(1),
                       pair_i=np.zeros(0, np.int64), pair_j=np.zeros(0, np.int64),
                       est_position=np.zeros((0, 2)), est_velocity=np.zeros((0, 2)))
    qp, diag = ctrl.assemble(obs)
    k = p.obstacle_base
    assert list(qp.kind[0, k:k + 2]) == [ROW_OBSTACLE, ROW_OBSTACLE] and qp.active[0, k:k + 2].all()
    # nearest first: the wall's face at x = -0.2 (sd 0.3, normal -x), then the pillar
    R = 0.2 + 0.0 + 0.03
    assert qp.A[0, k] == pytest.approx([1.0, 0.0])  # -n
    assert qp.c[0, k] == pytest.approx(R - 0.3)
    d = np.hypot(0.5, 2.5) - 0.4
    assert qp.c[0, k + 1] == pytest.approx(R - d)
    assert qp.A[0, k + 1] == pytest.approx(-np.array([-0.5, -2.5]) / np.hypot(0.5, 2.5))
    assert qp.slack_hi[0, k] <= 1.0 / sc.control_dt + 1e-12
    assert list(diag.n_obstacle) == [2]


def test_obstacle_rows_overflow_counted_beyond_twelve_slots():
    pillars = "\n".join(f"[[obstacles]]\ncircle = {{ center = [{1.0 + 0.5 * (k % 7):.1f}, {-1.0 + 2.0 * (k // 7):.1f}], "
                        "radius = 0.1 }" for k in range(14))
    sc = fm.load_scene(f"""
duration = 1.0
engine = "ideal"
[controller]
fixed_time = 1.0
sensing_radius = 6.0
{pillars}
[[agents]]
start = [-1.0, 0.0]
goal = [-2.0, 0.0]
""")
    p = fleet_params(sc)
    assert p.n_obstacle_slots == 12
    out = FleetController(p, "batched").step(Observations(
        own_position=np.array([[-1.0, 0.0]]), own_velocity=np.zeros((1, 2)), own_heading=np.zeros(1),
        pair_i=np.zeros(0, np.int64), pair_j=np.zeros(0, np.int64), est_position=np.zeros((0, 2)),
        est_velocity=np.zeros((0, 2))))
    assert out.obstacle_overflow == 2 and list(out.n_obstacle_rows) == [12]


def _conflict(kind: int) -> QPBatch:
    """An obstacle-like row v_x <= 1 (fully relaxed) against a pair-like row v_x >= 1.9."""
    qp = QPBatch.empty(1, 6)
    qp.A[0, :4] = [[1, 0], [-1, 0], [0, 1], [0, -1]]
    qp.b[0, :4] = 5.0
    qp.active[0, :4] = True
    qp.set_slack_rows((0, 4), A=np.array([1.0, 0.0]), c=-0.01, b=0.0, kind=kind, lo=0.0, hi=100.0, w=1.0)
    qp.set_slack_rows((0, 5), A=np.array([-1.0, 0.0]), c=-0.001, b=-2.0, kind=ROW_USER, lo=0.0, hi=100.0, w=1.0)
    return qp


def test_fallback_weights_obstacle_rows_heavily():
    v_obst = fallback_velocity(_conflict(ROW_OBSTACLE), np.array([0]))[0]
    v_user = fallback_velocity(_conflict(ROW_USER), np.array([0]))[0]
    # equal weights split the violation (1 <= v_x <= 1.9 cannot both hold): about 1.45
    assert v_user[0] == pytest.approx(1.45, abs=1e-3)
    # the obstacle row weighted 1e4 is violated by 0.9 / 1e4 at most
    assert 1.0 < v_obst[0] <= 1.0 + 0.9 / 1e4 + 1e-9
    # the compiled solver's own fallback path gives the same command
    sol = make_solver("batched", 1, 6).solve(_conflict(ROW_OBSTACLE))
    assert sol.status[0] != STATUS_SOLVED
    assert sol.v[0] == pytest.approx(v_obst, abs=1e-9)


def test_straight_route_into_a_wall_is_stopped_by_the_rows(wall_run):
    s = wall_run.summary
    assert s["obstacle_collisions"] == 0
    assert 0.0 <= s["min_obstacle_clearance_m"] < 0.1  # it pressed against the wall and held
    assert s["min_obstacle_clearance_at"]["agent"] == "runner"
    assert s["min_obstacle_clearance_at"]["obstacle"] == "wall"
    assert s["goals_reached"] == 0
    assert any("never reached" in p for p in wall_run.problems)
    assert not any("obstacle" in p for p in wall_run.problems)


def test_trajectory_clearance_is_the_body_clearance_rebuilt(wall_run):
    tr = wall_run.trajectory
    S = tr["t"].shape[0]
    assert tr["obstacle_clearance"].shape == (S, 1)
    # ideal engine: the physics step is the period, so step k's clearance is the body at k + 1;
    # rebuilt by hand: the wall's face is x = -0.2 for |y| <= 2, the pillar a circle
    x = tr["position"][1:, 0]
    wall = np.where(np.abs(x[:, 1]) <= 2.0, -0.2 - x[:, 0], np.hypot(-0.2 - x[:, 0], np.abs(x[:, 1]) - 2.0))
    pillar = np.hypot(x[:, 0], x[:, 1] - 3.5) - 0.4
    expect = np.minimum(wall, pillar) - 0.2
    assert tr["obstacle_clearance"][:-1, 0] == pytest.approx(expect, abs=1e-9)
    assert wall_run.summary["min_obstacle_clearance_m"] == pytest.approx(tr["obstacle_clearance"].min())
    assert wall_run.summary["min_agent_obstacle_clearance_m"] == pytest.approx([tr["obstacle_clearance"].min()])


def test_assert_clear_of_obstacles_message(wall_run):
    fm.assert_clear_of_obstacles(wall_run)  # clear by >= 0
    tr = wall_run.trajectory
    k = int(np.argmin(tr["obstacle_clearance"][:, 0]))
    c = float(tr["obstacle_clearance"][k, 0])
    with pytest.raises(AssertionError) as exc:
        fm.assert_clear_of_obstacles(wall_run, margin=0.2)
    msg = str(exc.value)
    assert "runner" in msg and "'wall'" in msg and f"{c:.3f} m" in msg
    assert f"short by {0.2 - c:.3f} m" in msg
    t = float(wall_run.summary["min_obstacle_clearance_at"]["t_s"])
    assert f"t = {t:.2f} s" in msg and abs(t - tr["t"][k]) <= 0.0100001


def test_check_fails_on_a_contact_or_a_negative_clearance(wall_run):
    run_like = type("R", (), {"scene": wall_run.scene})()
    s = dict(wall_run.summary)
    s["obstacle_collisions"], s["obstacle_collision_pairs"] = 1, [["runner", "wall"]]
    assert any("robot-obstacle contact" in p and "wall" in p for p in safety_verdict(s, run_like))
    s = dict(wall_run.summary)
    s["min_obstacle_clearance_m"] = -0.01
    s["min_obstacle_clearance_at"] = {"agent": "runner", "obstacle": "wall", "t_s": 1.0, "margin_m": -0.01}
    assert any("overlapped obstacle wall by 0.010 m" in p for p in safety_verdict(s, run_like))


def test_a_push_into_the_wall_is_a_contact_event():
    # the rows keep a robot out, so a push fault shoves it into the wall (MuJoCo: a real contact)
    sc = fm.load_scene(WALL_RUN.format(duration=1.0, engine="ideal", agent="") + """
[[faults]]
kind = "push"
agent = 0
start = 0.0
end = 1.0
force = [400.0, 0.0]
""", {"agents[0].start": [-0.5, 0.2]})
    res = fm.run(sc, engine="mujoco", out_dir=None, recording=False)
    s = res.summary
    assert s["obstacle_collisions"] >= 1 and s["obstacle_collision_pairs"] == [["runner", "wall"]]
    assert any(e.kind == "obstacle_contact" and "wall" in e.message for e in res.events)
    assert any("robot-obstacle contact" in p for p in res.problems)
    with pytest.raises(AssertionError, match="runner touched obstacle 'wall' at t = "):
        fm.assert_clear_of_obstacles(res)


def _table_row(res: fm.Result) -> str:
    from ftcbf_mj.summary_table import format_table

    lines = format_table(res.summary, res.problems, "o", agent_names=[a.name for a in res.scene.agents])
    found = [line.strip() for line in lines if line.strip().startswith("obstacle clearance")]
    assert len(found) == 1, lines
    return found[0][len("obstacle clearance"):].strip()


def test_table_check_and_assertion_agree_on_obstacles(wall_run):
    # a clear run: the table's clearance is the trajectory's (rebuilt from the body positions in
    # test_trajectory_clearance_is_the_body_clearance_rebuilt), --check and the assertion pass
    tr = wall_run.trajectory
    c = float(tr["obstacle_clearance"].min())
    assert c > 0
    assert _table_row(wall_run).startswith(f"min {c:.3f} m (runner to wall at ")
    assert "; 0 contact(s)  (2 obstacles)" in _table_row(wall_run)
    assert not any("obstacle" in p for p in wall_run.problems)
    fm.assert_clear_of_obstacles(wall_run)
    # a push on the ideal engine shoves the body into the wall: all three report the same overlap
    sc = fm.load_scene(WALL_RUN.format(duration=1.0, engine="ideal", agent="") + """
[[faults]]
kind = "push"
agent = 0
start = 0.0
end = 1.0
force = [30.0, 0.0]
""", {"agents[0].start": [-0.5, 0.2]})
    res = fm.run(sc, out_dir=None, recording=False)
    body = np.min(res.trajectory["obstacle_clearance"])
    assert body < -0.05
    text = f"{-body:.3f} m"
    t = res.summary["min_obstacle_clearance_at"]["t_s"]
    n = res.summary["obstacle_collisions"]
    assert n >= 1
    assert _table_row(res) == f"min {body:.3f} m (runner to wall at {t:.2f} s); {n} contact(s)  (2 obstacles)"
    assert f"runner's body overlapped obstacle wall by {text} at {t:.2f} s" in res.problems
    assert any(p.startswith(f"{n} robot-obstacle contact event(s)") for p in res.problems)
    with pytest.raises(AssertionError, match=f"runner came {body:.3f} m from obstacle 'wall' at t = {t:.2f} s"):
        fm.assert_clear_of_obstacles(res)


def test_waypoints_lead_round_the_wall_and_arrival_waits_for_them():
    res = fm.run(wall_scene(9.0, agent="waypoints = [[-0.9, 2.5], [0.9, 2.5]]"), out_dir=None, recording=False)
    s = res.summary
    assert s["obstacle_collisions"] == 0 and s["min_obstacle_clearance_m"] >= 0
    assert s["goals_reached"] == 1 and s["waypoints"] == [2]
    assert s["waypoint_points"] == [[[-0.9, 2.5], [0.9, 2.5]]]
    tr = res.trajectory
    assert set(np.unique(tr["waypoint"][:, 0])) == {0, 1, 2}
    first_leg_end = float(s["final_leg_start_s"][0])
    assert s["arrival_time_s"][0] > first_leg_end
    # the passage over the wall: the point went above y = 2 while on a waypoint leg
    assert tr["point"][:, 0, 1].max() > 2.0
    goal_events = [e for e in res.events if e.kind == "goal_reached"]
    assert len(goal_events) == 1 and goal_events[0].t == pytest.approx(s["arrival_time_s"][0])
    # the certificate is checked on the last leg only
    cert = s["fixed_time_consistency"][0]
    assert cert["t0_s"] >= first_leg_end


@pytest.mark.slow
@pytest.mark.parametrize("name", ["doorway", "corridor", "warehouse", "pillars"])
def test_shipped_obstacle_scene_passes_check_on_mujoco(tmp_path, name):
    import json
    from pathlib import Path

    from ftcbf_mj.cli import main

    scene = Path(__file__).resolve().parents[1] / "scenes" / f"{name}.toml"
    out = tmp_path / name
    assert main(["run", str(scene), "--out", str(out), "--check", "--no-recording", "--quiet"]) == 0
    s = json.loads((out / "summary.json").read_text())
    assert s["obstacle_collisions"] == 0 and s["collisions"] == 0
    assert s["min_obstacle_clearance_m"] >= 0 and s["min_pair_distance_m"] >= s["safety_distance_m"]
    assert s["goals_reached"] == s["n_agents"]
    assert s["arrived_before_fixed_time"] == s["n_agents"]  # every agent at its goal by T
