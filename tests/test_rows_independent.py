"""Every agent's QP (11), rebuilt independently from the observations, against what the controller did.

For random steps and for recorded steps of the paper scene, in both presets: the assembler's rows
must equal the rows :mod:`independent_qp` writes from the paper's equations (as a set: order is
the assembler's business), and the returned command must be the optimum of the *rebuilt* QP:
primal feasible, and a KKT point (stationarity with multipliers lambda >= 0 from an NNLS solve on
the active rows, complementarity).  An agent that fell back must have an infeasible rebuilt QP
(an LP says so).  Nothing here goes through check_rows or the package's solvers' own checks.
"""

from __future__ import annotations

import warnings
from pathlib import Path

import numpy as np
import pytest

import ftcbf_mj.simulation as simulation
from ftcbf_mj.control import FleetController
from ftcbf_mj.control.solvers.problem import (ROW_CLF, ROW_INPUT, ROW_PAIR, ROW_SAFE_SET, STATUS_FALLBACK_INFEASIBLE,
                                              STATUS_SOLVED)
from ftcbf_mj.inputs import fleet_params
from ftcbf_mj.scene import SceneWarning, load_scene
from ftcbf_mj.sensing import Observations

from independent_qp import assembled_rows, best_slacks, feasible, kkt, rebuild, row_mismatches

KINDS = {ROW_INPUT: "input", ROW_CLF: "clf", ROW_SAFE_SET: "safe", ROW_PAIR: "pair"}
PRESETS = ("default", "paper")
PRIMAL_TOL, STATIONARITY_TOL = 1e-7, 1e-6
PAPER_SCENE = Path(__file__).resolve().parents[1] / "scenes" / "paper_antipodal.toml"


def _scene(preset: str, **controller):
    """Six holonomic agents: ellipse safe sets, one that does not avoid (5), one flagged cooperative = false (4)."""
    agents = []
    for k in range(6):
        a = {"start": [1.0 + 1.2 * k, 0.0], "goal": [7.0 - 1.2 * k, 1.5],
             "safe_set": {"ellipse": {"center": [4.0, 0.0], "semi_axes": [7.0, 3.0], "angle": 0.1}}}
        if k == 5:
            a["avoids_agents"] = False
        if k == 4:
            a["cooperative"] = False
        agents.append(a)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", SceneWarning)
        # raw estimates: tests/independent_qp.py rebuilds the rows from the raw eps-disc (and no anticipation)
        return load_scene({"duration": 1.0, "controller": {"preset": preset, "measurement_error": 0.15,
                                                           "estimator": "raw", "deadlock_anticipation": 0.0,
                                                           **controller},
                           "agents": agents})


def _random_obs(rng, scene):
    """A crowded random step: agents within a few metres (some pairs inside their reach), noisy
    estimates within eps, random own and neighbour velocities."""
    n = scene.n_agents
    centre = np.array([4.0, 0.0]) + rng.normal(size=2)
    x = centre + rng.uniform(-1.2, 1.2, size=(n, 2))
    eps = np.array([a.controller.measurement_error for a in scene.agents])
    R = np.array([a.controller.sensing_radius for a in scene.agents])
    pairs = [(i, j) for i in range(n) for j in range(n) if i != j and np.linalg.norm(x[i] - x[j]) <= R[i]]
    pairs = np.array(pairs, dtype=np.int64).reshape(-1, 2)
    i, j = pairs[:, 0], pairs[:, 1]
    ang = rng.uniform(0, 2 * np.pi, len(i))
    rad = eps[i] * np.sqrt(rng.uniform(0, 1, len(i)))
    est = x[j] + rad[:, None] * np.stack([np.cos(ang), np.sin(ang)], axis=1)
    v = rng.normal(size=(n, 2)) * 4.0
    return Observations(own_position=x, own_velocity=v, own_heading=np.zeros(n), pair_i=i, pair_j=j,
                        est_position=est, est_velocity=v[j] + rng.normal(size=(len(i), 2)) * 0.5,
                        est_velocity_recent=v[j] + rng.normal(size=(len(i), 2)) * 2.0)


def _check_step(scene, obs, u_prev, out, counts: dict, skip=()) -> None:
    """Rows equal, command a KKT point of the rebuilt QP (or a justified fallback), for every agent."""
    mine = rebuild(scene, obs, u_prev)
    for i, q in enumerate(mine):
        problems = row_mismatches(q.rows, assembled_rows(out.qp, i, KINDS))
        assert not problems, (i, problems[:3])
        if i in skip:
            continue
        status = int(out.status[i])
        if status == STATUS_SOLVED:
            r = kkt(q, out.command[i])
            assert r.primal <= PRIMAL_TOL, (i, r)
            assert r.stationarity <= STATIONARITY_TOL, (i, r)
            assert r.complementarity <= 1e-6, (i, r)
            # the returned slacks are the rebuilt rows' best slacks for that command
            soft = [k for k in np.flatnonzero(out.qp.active[i]) if out.qp.has_slack[i, k]]
            mine_s = np.sort(best_slacks(q, out.command[i]))
            np.testing.assert_allclose(np.sort(out.solution.s[i, soft]), mine_s, rtol=1e-6, atol=1e-6)
            counts["kkt"] += 1
            counts["active_pair"] += any(
                rr.kind == "pair" and rr.b - rr.a @ out.command[i] - rr.c * s <= 1e-7 * (1 + abs(rr.b))
                for rr, s in zip([rr for rr in q.rows if rr.soft], best_slacks(q, out.command[i])))
        else:
            assert status == STATUS_FALLBACK_INFEASIBLE, (i, status)
            assert not feasible(q), f"agent {i} fell back, but its rebuilt QP is feasible"
            counts["fallback"] += 1


@pytest.mark.parametrize("preset", PRESETS)
def test_random_steps_match_the_rebuilt_qp(preset):
    rng = np.random.default_rng(18 + PRESETS.index(preset))
    scene = _scene(preset)
    counts = {"kkt": 0, "active_pair": 0, "fallback": 0}
    for _ in range(60):
        ctrl = FleetController(fleet_params(scene), solver="batched")
        u_prev = rng.normal(size=(scene.n_agents, 2)) * 3.0
        ctrl._u_prev[:] = u_prev  # the smoothing cost's previous command
        obs = _random_obs(rng, scene)
        out = ctrl.step(obs)
        _check_step(scene, obs, u_prev, out, counts)
    # the steps exercised what they claim to: optima with active pair rows, and some fallbacks
    # where the slack bounds make a crowded QP infeasible (the default; free slacks never are)
    assert counts["kkt"] >= 250 and counts["active_pair"] >= 150, counts
    if preset == "default":
        assert counts["fallback"] >= 1, counts


@pytest.mark.parametrize("preset", PRESETS)
def test_osqp_solutions_match_the_rebuilt_qp_too(preset):
    rng = np.random.default_rng(81)
    scene = _scene(preset)
    counts = {"kkt": 0, "active_pair": 0, "fallback": 0}
    for _ in range(10):
        ctrl = FleetController(fleet_params(scene), solver="osqp")
        u_prev = rng.normal(size=(scene.n_agents, 2))
        ctrl._u_prev[:] = u_prev
        obs = _random_obs(rng, scene)
        out = ctrl.step(obs)
        mine = rebuild(scene, obs, u_prev)
        for i, q in enumerate(mine):
            assert not row_mismatches(q.rows, assembled_rows(out.qp, i, KINDS))
            if out.status[i] == STATUS_SOLVED:  # OSQP at 1e-7: a looser KKT tolerance
                r = kkt(q, out.command[i], act_tol=1e-5)
                assert r.primal <= 1e-5 and r.stationarity <= 1e-4, (i, r)
                counts["kkt"] += 1
    assert counts["kkt"] >= 30


def _recorded_steps(monkeypatch, preset: str, seconds: float, **overrides):
    """Run the paper scene on the ideal engine and keep every step's observations and output."""
    log = []
    make = simulation._controller

    class Recorder:
        def __init__(self, inner):
            self.inner = inner

        def step(self, obs):
            out = self.inner.step(obs)
            log.append((obs, out))
            return out

    monkeypatch.setattr(simulation, "_controller", lambda *a, **k: Recorder(make(*a, **k)))
    sets = [f"controller.preset={preset}", f"duration={seconds}", "controller.estimator=raw",
            "controller.deadlock_anticipation=0",  # anticipation is outside the rebuild's scope
            *[f"{k}={v}" for k, v in overrides.items()]]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", SceneWarning)
        scene = load_scene(PAPER_SCENE, sets)
    simulation.simulate(scene, engine="ideal")
    return scene, log


@pytest.mark.parametrize("preset", PRESETS)
def test_recorded_steps_of_the_paper_scene_match_the_rebuilt_qp(monkeypatch, preset):
    """Through the agents' crossing (0.8-2.6 s): every agent-step with a neighbour in sight, and
    every 10th step otherwise."""
    scene, log = _recorded_steps(monkeypatch, preset, 2.6)
    counts = {"kkt": 0, "active_pair": 0, "fallback": 0}
    u_prev = np.zeros((scene.n_agents, 2))
    checked = 0
    for k, (obs, out) in enumerate(log):
        if len(obs.pair_i) or k % 10 == 0:
            _check_step(scene, obs, u_prev, out, counts, skip=set(np.flatnonzero(out.deadlocked)))
            checked += 1
        u_prev = out.command.copy()  # what the agent commanded last: the smoothing cost's v_prev
    assert checked >= 60 and counts["active_pair"] >= 20, counts
