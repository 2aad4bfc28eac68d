"""control/rows.py in discrete time: the (11d) tightening keeps a sampled single integrator inside its
ellipse, and row (11c) cannot have delta_1 <= 0 beyond r*, over whole trajectories."""

from __future__ import annotations

import math
import warnings

import numpy as np
import pytest

from ftcbf_mj.api import run
from ftcbf_mj.control import FleetController
from ftcbf_mj.inputs import fleet_params
from ftcbf_mj.scene import SceneWarning, load_scene
from ftcbf_mj.sensing import Observations

ELLIPSE = {"center": [0.0, 0.0], "semi_axes": [3.0, 1.5], "angle": 0.4}


def _h(x: np.ndarray) -> np.ndarray:
    """h_S of ELLIPSE, written out here: (u/a)^2 + (w/b)^2 - 1 in the ellipse's own axes."""
    c, s = math.cos(ELLIPSE["angle"]), math.sin(ELLIPSE["angle"])
    u = c * x[..., 0] + s * x[..., 1]
    w = -s * x[..., 0] + c * x[..., 1]
    a, b = ELLIPSE["semi_axes"]
    return (u / a) ** 2 + (w / b) ** 2 - 1.0


def _one_agent(goal=(1.0, 0.2), **controller):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", SceneWarning)
        return load_scene({"duration": 1.5, "engine": "ideal", "controller": controller,
                           "agents": [{"start": [0.0, 0.0], "goal": list(goal), "safe_set": {"ellipse": ELLIPSE}}]})


def _step_from(ctrl: FleetController, x: np.ndarray) -> tuple[np.ndarray, float, int]:
    obs = Observations(own_position=x[None, :], own_velocity=np.zeros((1, 2)), own_heading=np.zeros(1),
                       pair_i=np.zeros(0, np.int64), pair_j=np.zeros(0, np.int64), est_position=np.zeros((0, 2)),
                       est_velocity=np.zeros((0, 2)))
    out = ctrl.step(obs)
    return out.command[0], float(out.delta2[0]), int(out.status[0])


def _boundary_states(rng, n=400):
    """Points just inside the ellipse (h in [-0.02, 0)), from every direction."""
    phi = rng.uniform(0, 2 * np.pi, n)
    a, b = ELLIPSE["semi_axes"]
    scale = np.sqrt(1.0 - rng.uniform(0.0, 0.02, n))
    c, s = math.cos(ELLIPSE["angle"]), math.sin(ELLIPSE["angle"])
    u, w = a * scale * np.cos(phi), b * scale * np.sin(phi)
    return np.stack([c * u - s * w, s * u + c * w], axis=1)


def test_the_tightened_ellipse_row_keeps_one_sampled_step_inside():
    """From every state just inside, with the cost pulling hard outward (a nominal velocity of
    50 m/s away from the centre), the command keeps h(x + dt v) <= (1 - delta_2 dt) h(x) < 0:
    the discrete-time bound the tightening promises.  Without it the same states step outside."""
    rng = np.random.default_rng(11)
    xs = _boundary_states(rng)
    dt = 0.01
    worst = {}
    for tight in (True, False):
        sc = _one_agent(safe_set_tightening=tight, weight_smoothing=0.0)
        worst[tight] = -np.inf
        for x in xs:
            out_dir = x / np.linalg.norm(x)
            ctrl = FleetController(fleet_params(sc, nominal_velocity=(50.0 * out_dir)[None, :]), solver="batched")
            v, d2, status = _step_from(ctrl, x)
            assert status == 0
            h0, h1 = _h(x), _h(x + dt * v)
            if tight:
                assert 0.0 <= d2 * dt <= 0.5 + 1e-12
                assert h1 <= (1.0 - d2 * dt) * h0 + 1e-12, (x, v, h0, h1)
            worst[tight] = max(worst[tight], h1)
    assert worst[True] < 0.0
    assert worst[False] > 1e-4  # the tightening is what keeps it inside


def test_the_tightened_ellipse_row_keeps_a_closed_loop_inside():
    """The ideal engine's sampled loop for 1.5 s, pushed outward the whole time: no safe-set exit
    with the tightening, exits without it."""
    exits = {}
    for tight in (True, False):
        # the pull outward dominates (w_u = 5 against w_2 = 0.01) and the goal sits near the boundary
        sc = _one_agent(safe_set_tightening=tight, weight_input=5.0, weight_safe_set=0.01, goal=[0.0, 1.2])
        res = run(sc, engine="ideal", recording=False, nominal_velocity=np.array([[0.0, 60.0]]))
        hS = res.trajectory["hS"][:, 0]
        np.testing.assert_allclose(hS, _h(res.trajectory["point"][:, 0]), atol=1e-9)
        exits[tight] = int(np.count_nonzero(hS > 0))
        assert np.max(hS) > -0.05  # it did press against the boundary
    assert exits[True] == 0 and exits[False] > 0, exits


@pytest.mark.parametrize("direction", [(1.0, 0.0), (0.6, 0.8)])
def test_delta1_is_positive_wherever_the_agent_is_beyond_r_star(direction):
    """One agent 25 m from its goal (T = 5 s, box 10 m/s), over its whole trajectory: at every step at
    which no input in the box can give row (11c) with delta_1 <= 0 (2 d s_box(x) < a_1 V^g_1 +
    a_2 V^g_2, computed here from the state), the solved delta_1 is > 0; such steps exist from the
    start; delta_1 <= 0 happens later, within r*; the summary's theorem2_iii says the same."""
    e = np.array(direction)
    goal = 25.0 * e
    L, T, mu, rg = 10.0, 5.0, 2.0, 0.1
    res = run({"duration": 4.0, "engine": "ideal",
               "controller": {"input_limit": L, "fixed_time": T, "mu": mu, "goal_radius": rg},
               "agents": [{"start": [0.0, 0.0], "goal": goal.tolist()}]}, engine="ideal", recording=False)
    tr = res.trajectory
    x, d1 = tr["point"][:, 0], tr["delta1"][:, 0]
    a = mu * math.pi / (2 * T)
    dvec = x - goal
    V = np.sum(dvec * dvec, axis=1) - rg ** 2
    Vp = np.maximum(V, 0.0)
    decay = a * Vp ** (1 + 1 / mu) + a * Vp ** (1 - 1 / mu)
    best = L * np.sum(np.abs(2 * dvec), axis=1)  # max over the box of -grad V . v
    before = tr["t"] < (res.arrival_time_s[0] if res.arrival_time_s[0] is not None else np.inf)
    impossible = (best < decay) & before
    assert impossible[0] and np.count_nonzero(impossible) >= 50
    assert np.all(d1[impossible] > 0), np.flatnonzero(impossible & (d1 <= 0))
    ok = before & (d1 <= 1e-9)
    assert np.any(ok)
    dist = np.linalg.norm(dvec, axis=1)
    speed = L / np.max(np.abs(e))
    r_star_closed = math.sqrt((2 * speed - a) / a)  # mu = 2, a point goal; r_G = 0.1 changes it by < 1 mm
    assert np.max(dist[ok]) <= r_star_closed + 1e-2
    thm = res.summary["theorem2_iii"][0]
    assert thm["r_star_m"] == pytest.approx(r_star_closed, abs=5e-3)
    assert not thm["held_on_0_T"] and thm["start_distance_m"] > thm["r_star_m"]
    assert thm["distance_at_that_time_m"] <= thm["r_star_m"] + 1e-9
