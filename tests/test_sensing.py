"""sensing.py: who is inside R_s (neighbour_pairs), the bounded-error estimates of the uniform and
worst-case models, and the velocity low-pass filter, each against a direct computation."""

from __future__ import annotations

import numpy as np
import pytest

from ftcbf_mj.sensing import MODEL_CODES, MODEL_WORST_CASE, Sensor, neighbour_pairs


def brute_pairs(points: np.ndarray, radius: np.ndarray) -> np.ndarray:
    """Every directed pair (i, j), i != j, with j within i's radius, in (i, j) order: O(N^2)."""
    n = len(points)
    out = [(i, j) for i in range(n) for j in range(n)
           if i != j and np.sum((points[i] - points[j]) ** 2) <= radius[i] ** 2]
    return np.array(out, dtype=np.int64).reshape(-1, 2)


def make_sensor(n: int, eps: float, vel_err: float = 0.0, model: str = "uniform", tau: float = 0.0,
                dt: float = 0.01, radius: float = 100.0, seed: int = 0) -> Sensor:
    return Sensor(np.full(n, radius), np.full(n, eps), np.full(n, vel_err), np.full(n, MODEL_CODES[model]),
                  np.full(n, tau), dt, np.random.default_rng(seed))


def test_neighbour_pairs_are_the_directed_pairs_inside_each_observers_radius():
    rng = np.random.default_rng(0)
    pts = rng.uniform(-5.0, 5.0, (60, 2))
    radius = rng.uniform(0.5, 3.0, 60)  # per-observer radii: i may see j while j does not see i
    got = neighbour_pairs(pts, radius)
    want = brute_pairs(pts, radius)
    np.testing.assert_array_equal(got, want)
    seen = set(map(tuple, want.tolist()))
    assert any((j, i) not in seen for i, j in seen), "the draw has no one-sided pair: the test means little"
    assert neighbour_pairs(pts[:1], radius[:1]).shape == (0, 2)
    assert neighbour_pairs(np.array([[0.0, 0.0], [10.0, 0.0]]), np.ones(2)).shape == (0, 2)


def test_uniform_estimates_stay_in_the_eps_disc_and_fill_it():
    rng = np.random.default_rng(1)
    n, eps, eps_v = 30, 0.2, 0.3
    pts, vel = rng.uniform(-5, 5, (n, 2)), rng.normal(size=(n, 2))
    obs = make_sensor(n, eps, vel_err=eps_v).observe(pts, vel, np.zeros(n))
    np.testing.assert_array_equal(np.c_[obs.pair_i, obs.pair_j], brute_pairs(pts, np.full(n, 100.0)))
    np.testing.assert_array_equal(obs.own_position, pts)
    np.testing.assert_array_equal(obs.own_velocity, vel)  # the filter starts at the first velocity
    err = np.linalg.norm(obs.est_position - pts[obs.pair_j], axis=1)
    assert err.max() <= eps * (1 + 1e-12)
    # uniform in the disc: E|e| = 2 eps / 3 and P(|e| < eps / 2) = 1 / 4 (870 pairs)
    assert err.mean() == pytest.approx(2 * eps / 3, abs=0.01)
    assert np.mean(err < eps / 2) == pytest.approx(0.25, abs=0.06)
    v_err = obs.est_velocity - vel[obs.pair_j]
    assert np.linalg.norm(v_err, axis=1).max() <= eps_v * (1 + 1e-12)
    # the latest unfiltered velocity carries the same error sample
    np.testing.assert_allclose(obs.est_velocity_recent - vel[obs.pair_j], v_err, atol=1e-15)


def test_worst_case_estimates_sit_eps_closer_on_the_line_to_the_observer():
    rng = np.random.default_rng(2)
    n, eps = 12, 0.25
    pts = rng.uniform(-3, 3, (n, 2))
    obs = make_sensor(n, eps, model="worst_case").observe(pts, np.zeros((n, 2)), np.zeros(n))
    i, j = obs.pair_i, obs.pair_j
    r = pts[i] - pts[j]
    d = np.linalg.norm(r, axis=1)
    np.testing.assert_allclose(obs.est_position, pts[j] + eps * r / d[:, None], atol=1e-12)
    np.testing.assert_allclose(np.linalg.norm(pts[i] - obs.est_position, axis=1), np.abs(d - eps), atol=1e-12)
    assert MODEL_CODES["worst_case"] == MODEL_WORST_CASE


def test_velocity_filter_is_the_first_order_low_pass_of_time_constant_tau():
    n, tau, dt = 3, 0.05, 0.01
    s = make_sensor(n, 0.0, tau=tau, dt=dt)
    s.filter_velocity(np.zeros((n, 2)))
    a = dt / (tau + dt)
    for k in range(1, 40):  # a unit step from rest: y_k = 1 - (1 - a)^k
        y = s.filter_velocity(np.ones((n, 2)))
        np.testing.assert_allclose(y, 1.0 - (1.0 - a) ** k, rtol=1e-12)
    # tau = 0: no filtering at all
    raw = make_sensor(n, 0.0, tau=0.0, dt=dt)
    raw.filter_velocity(np.zeros((n, 2)))
    np.testing.assert_array_equal(raw.filter_velocity(np.full((n, 2), 7.0)), np.full((n, 2), 7.0))


def _scene_sensor(controller: dict, seed: int = 3) -> tuple[Sensor, np.ndarray]:
    """The run's sensor (simulation.make_sensor) of a two-agent scene 1 m apart with these
    [controller] keys, and the two agents' points."""
    from ftcbf_mj.inputs import fleet_params
    from ftcbf_mj.scene import load_scene
    from ftcbf_mj.simulation import make_sensor

    sc = load_scene({"name": "two", "duration": 1.0, "controller": controller,
                     "agents": [{"start": [0.0, 0.0], "goal": [0.0, 3.0]}, {"start": [1.0, 0.0], "goal": [1.0, 3.0]}]})
    params = fleet_params(sc)
    return make_sensor(params, np.random.default_rng(seed)), np.array([[0.0, 0.0], [1.0, 0.0]])


def _errors(sensor: Sensor, x: np.ndarray, steps: int) -> tuple[np.ndarray, np.ndarray]:
    """(steps, 2, 2) position errors of the pairs (0, 1), (1, 0) (NaN where hidden) and (steps, 2) seen."""
    pairs = np.array([[0, 1], [1, 0]])
    err = np.full((steps, 2, 2), np.nan)
    seen = np.zeros((steps, 2), dtype=bool)
    for k in range(steps):
        o = sensor.observe(x, np.zeros((2, 2)), np.zeros(2), pairs)
        for p, i in enumerate(o.pair_i):
            err[k, i] = o.est_position[p] - x[o.pair_j[p]]
            seen[k, i] = True
    return err, seen


def test_scene_correlation_time_reaches_the_sensor():
    """controller.correlation_time sets the correlated model's drift: the error's autocorrelation at
    lag L periods is about exp(-L dt / tau) (sensing.py), measured for two values of the key."""
    lag, dt = 10, 0.01  # the scene's control_dt default
    corr = {}
    for tau in (0.02, 2.0):
        sensor, x = _scene_sensor({"estimate_model": "correlated", "correlation_time": tau})
        assert np.all(sensor.correlation_time == tau)
        e, _ = _errors(sensor, x, 3000)
        corr[tau] = float(np.mean(e[:-lag] * e[lag:]) / np.mean(e * e))
    assert abs(corr[0.02]) < 0.15  # exp(-5): decorrelated within the lag
    assert corr[2.0] > 0.85  # exp(-0.05) = 0.95
    assert np.exp(-lag * dt / 2.0) - 0.1 < corr[2.0]


def test_scene_dropout_keys_reach_the_sensor():
    """controller.dropout_probability / dropout_duration set the dropout model: with mean duration
    one period every dropout lasts exactly the period it starts in, so a pair is hidden at each
    step independently with probability p; with p = 0 nothing is ever hidden."""
    p = 0.3
    sensor, x = _scene_sensor({"estimate_model": "dropout", "dropout_probability": p, "dropout_duration": 0.01})
    _, seen = _errors(sensor, x, 4000)
    hidden = 1.0 - float(np.mean(seen))
    assert hidden == pytest.approx(p, abs=0.03)
    sensor, x = _scene_sensor({"estimate_model": "dropout", "dropout_probability": 0.0})
    _, seen = _errors(sensor, x, 500)
    assert seen.all()


def test_scene_rejects_a_dropout_probability_outside_zero_one():
    from ftcbf_mj.errors import SceneError

    with pytest.raises(SceneError, match="dropout_probability"):
        _scene_sensor({"estimate_model": "dropout", "dropout_probability": 1.5})
