"""faults.py: the [[faults]] kinds applied between the world and the controllers.

A run with each fault kind: in the summary, in the recording's event log, and the covered pairs
stay safe. Bad [[faults]] tables are read by the scene reader: tests/test_scene.py.
"""

from __future__ import annotations

import numpy as np
import pytest

from ftcbf_mj.api import run
from ftcbf_mj.experiments import stress
from ftcbf_mj.recording import verify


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
