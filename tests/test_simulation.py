"""simulation.py: the loop alone, and trace.py, the buffers it fills: commands reach the engine,
chunks reach the recorder, a stop request ends the run at a step, and a run repeats bit for bit."""

from __future__ import annotations

import numpy as np
import pytest

from ftcbf_mj.experiments import bench
from ftcbf_mj.scene import build_scene, load_scene
from ftcbf_mj.simulation import simulate
from ftcbf_mj.steps import step_array_names


def three_agents(duration: float = 0.6, **controller) -> dict:
    return {"name": "three", "duration": duration, "engine": "ideal", "seed": 2,
            "controller": {"measurement_error": 0.1, **controller},
            "agents": [{"start": [-2.0, 0.0], "goal": [2.0, 0.0]},
                       {"start": [2.0, 0.1], "goal": [-2.0, 0.1]},
                       {"start": [0.0, 3.0], "goal": [0.0, -3.0]}]}


class ListRecorder:
    """A RunRecorder that keeps what it is given."""

    def __init__(self) -> None:
        self.chunks, self.events = [], []

    def log_chunk(self, chunk) -> None:
        self.chunks.append({name: np.array(getattr(chunk, name)) for name in ("step", *step_array_names())})

    def log_events(self, events) -> None:
        self.events.extend(events)

    def close(self) -> None:
        pass


def test_each_step_applies_the_recorded_command_to_the_engine():
    """Holonomic agents on the ideal engine are single integrators: x_{k+1} = x_k + dt u_k exactly."""
    run = simulate(load_scene(three_agents()))
    dt = run.scene.control_dt
    np.testing.assert_array_equal(run.t, np.arange(run.steps_done) * dt)
    np.testing.assert_allclose(run.position[1:], run.position[:-1] + dt * run.command[:-1], rtol=0, atol=1e-12)
    np.testing.assert_array_equal(run.point, run.position)  # no lookahead
    assert np.abs(run.command).max() > 1.0  # they did move
    assert run.tracking_error.max() < 1e-6  # the realised velocity is the command


def test_the_recorder_gets_every_step_once_in_chunks_and_every_event():
    rec = ListRecorder()
    run = simulate(load_scene(three_agents()), recorder=rec, chunk_steps=16)
    assert [len(c["step"]) for c in rec.chunks] == [16, 16, 16, 12]  # 60 steps
    np.testing.assert_array_equal(np.concatenate([c["step"] for c in rec.chunks]), np.arange(60))
    for name in step_array_names():
        got = np.concatenate([c[name] for c in rec.chunks])
        if name == "tracking_error":  # a chunk's last step needs the next pose: it is filled in later
            known = np.ones(60, dtype=bool)
            known[[15, 31, 47, 59]] = False
            got, want = got[known], run.tracking_error[known]
        else:
            want = getattr(run, name)
        np.testing.assert_array_equal(got, want, err_msg=name)
    assert rec.events == run.events


def test_a_stop_request_ends_the_run_at_a_step_with_the_steps_done():
    polls = []

    def stop() -> bool:
        polls.append(1)
        return len(polls) > 25

    run = simulate(load_scene(three_agents()), should_stop=stop)
    assert run.interrupted and run.steps_done == 25
    assert run.position.shape == (25, 3, 2) and run.t[-1] == pytest.approx(24 * run.scene.control_dt)
    full = simulate(load_scene(three_agents()))
    np.testing.assert_array_equal(run.position, full.position[:25])  # the same steps as far as they went
    assert not full.interrupted


def test_the_same_scene_and_seed_give_bitwise_the_same_run_and_the_seed_matters():
    a, b = (simulate(load_scene(three_agents())) for _ in range(2))
    for name in step_array_names():
        if name != "solve_time_us":  # a wall-clock figure
            assert getattr(a, name).tobytes() == getattr(b, name).tobytes(), name
    other = dict(three_agents(), seed=3)
    c = simulate(load_scene(other))
    assert not np.array_equal(a.command, c.command)  # the measurement noise follows the seed


def test_unknown_controller_is_an_error():
    scene = build_scene(bench.scene_dict("t", n=10, duration=0.1))
    with pytest.raises(ValueError, match="unknown controller"):
        simulate(scene, engine="ideal", controller="nope")
