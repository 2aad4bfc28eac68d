"""faults.py: the [[faults]] kinds applied between the world and the controllers.

A run with each fault kind: in the summary, in the recording's event log, and the covered pairs
stay safe; then the injector alone, against a fake engine. Bad [[faults]] tables are read by the
scene reader: tests/test_scene.py.
"""

from __future__ import annotations

import numpy as np
import pytest

from ftcbf_mj.api import run
from ftcbf_mj.experiments import stress
from ftcbf_mj.faults import FaultInjector
from ftcbf_mj.recording import verify
from ftcbf_mj.scene.model import FaultSpec
from ftcbf_mj.sensing import MODEL_UNIFORM, MODEL_WORST_CASE, Observations, Sensor
from ftcbf_mj.steps import Event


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
# the injector alone, against a recording fake engine: what each kind does, and when
# --------------------------------------------------------------------------------------


class _Engine:
    """Records what the injector asks of the world."""

    def __init__(self) -> None:
        self.force = None
        self.gain = None

    def apply_external_force(self, forces):
        self.force = np.array(forces)

    def set_actuator_gain(self, gain):
        self.gain = np.array(gain)


def _injector(*faults, n=3, dt=0.1):
    sensor = Sensor(np.full(n, 5.0), np.full(n, 0.1), np.zeros(n), np.zeros(n, dtype=np.int64), np.zeros(n), dt,
                    np.random.default_rng(0))
    engine = _Engine()
    return FaultInjector(tuple(faults), engine, sensor, n, dt), engine, sensor


def test_a_fault_is_on_for_start_le_t_lt_end_and_its_steps_are_counted():
    inj, eng, _ = _injector(FaultSpec("push", agent=1, start=0.2, end=0.5, force=(3.0, -4.0)))
    events, forces = [], []
    for k in range(8):
        inj.before_step(k, 0.1 * k, np.zeros((3, 2)), events, Event)
        forces.append(eng.force.copy())
    assert [bool(np.any(f)) for f in forces] == [False, False, True, True, True, False, False, False]
    np.testing.assert_array_equal(forces[3], [[0.0, 0.0], [3.0, -4.0], [0.0, 0.0]])
    assert [(e.step, e.agent, e.kind, e.message) for e in events] == [
        (2, 1, "fault", "fault push on for agent_1"), (5, 1, "fault", "fault push off for agent_1")]
    assert inj.summary() == {"faults": [{"kind": "push", "agent": 1, "start_s": 0.2, "end_s": 0.5,
                                         "active_steps": 3}]}


def test_dropout_removes_the_agents_own_observations_only():
    pairs = np.array([(i, j) for i in range(4) for j in range(4) if i != j], dtype=np.int64)
    inj, _, _ = _injector(FaultSpec("dropout", agent=0, start=0.0, end=1.0),
                          FaultSpec("dropout", agent=2, start=0.0, end=1.0, neighbor=3), n=4)
    inj.before_step(0, 0.0, np.zeros((4, 2)), [], Event)
    expected = [p for p in pairs.tolist() if p[0] != 0 and p != [2, 3]]
    assert inj.filter_pairs(pairs).tolist() == expected
    later, _, _ = _injector(FaultSpec("dropout", agent=0, start=0.5, end=1.0), n=4)
    later.before_step(0, 0.0, np.zeros((4, 2)), [], Event)
    np.testing.assert_array_equal(later.filter_pairs(pairs), pairs)  # not on yet


def test_saturate_clips_the_command_norm_of_its_agent():
    inj, _, _ = _injector(FaultSpec("saturate", agent=1, start=0.0, end=1.0, limit=1.0),
                          FaultSpec("saturate", agent=2, start=0.0, end=1.0, limit=1.0))
    inj.before_step(0, 0.0, np.zeros((3, 2)), [], Event)
    cmd = np.array([[3.0, 4.0], [3.0, 4.0], [0.3, 0.4]])
    out = inj.actuate(cmd)
    np.testing.assert_allclose(out, [[3.0, 4.0], [0.6, 0.8], [0.3, 0.4]], rtol=1e-15)  # under the limit: as is
    np.testing.assert_array_equal(cmd[1], [3.0, 4.0])  # the controller's own array is left alone


def test_delay_moves_the_estimates_to_positions_steps_old():
    inj, _, _ = _injector(FaultSpec("delay", agent=0, start=0.0, end=10.0, steps=2), n=2)
    noise = np.array([[0.01, -0.02], [0.03, 0.04]])
    history = []
    for k in range(6):
        pts = np.array([[0.0, 0.0], [1.0 + k, 0.5 * k]])  # agent 1 drives away
        history.append(pts)
        inj.before_step(k, 0.1 * k, pts, [], Event)
        i, j = np.array([0, 1]), np.array([1, 0])
        obs = Observations(own_position=pts, own_velocity=np.zeros((2, 2)), own_heading=np.zeros(2), pair_i=i,
                           pair_j=j, est_position=pts[j] + noise, est_velocity=np.zeros((2, 2)))
        out = inj.corrupt(obs)
        old = history[max(0, k - 2)]
        np.testing.assert_allclose(out.est_position[0], old[1] + noise[0], atol=1e-12)  # agent 0's view is late
        np.testing.assert_allclose(out.est_position[1], pts[0] + noise[1], atol=1e-12)  # agent 1's is not


def test_dead_sets_the_actuator_gain_and_worst_case_the_sensor_model_while_on():
    inj, eng, sensor = _injector(FaultSpec("dead", agent=2, start=0.0, end=0.5, gain=0.25),
                                 FaultSpec("worst_case", agent=0, start=0.0, end=0.5))
    inj.before_step(0, 0.0, np.zeros((3, 2)), [], Event)
    np.testing.assert_array_equal(eng.gain, [1.0, 1.0, 0.25])
    np.testing.assert_array_equal(sensor.model, [MODEL_WORST_CASE, MODEL_UNIFORM, MODEL_UNIFORM])
    inj.before_step(1, 0.6, np.zeros((3, 2)), [], Event)
    np.testing.assert_array_equal(eng.gain, np.ones(3))
    np.testing.assert_array_equal(sensor.model, np.full(3, MODEL_UNIFORM))
