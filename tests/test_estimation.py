"""Set-membership estimation (control/estimation.py) and the estimate models (sensing.py).

The guarantee under test: while every measurement is within eps of the truth and every
neighbour moves at most its top speed between measurements, the true position is inside the
estimator's disc at every step (to 1e-9), the disc's radius never exceeds eps, and the gap
never exceeds the true distance.  Also: a broken bound resets to the raw disc, and the
centre moves much less per step than the raw estimate.
"""

from __future__ import annotations

import numpy as np
import pytest

from ftcbf_mj.api import run
from ftcbf_mj.control.estimation import (
    ESTIMATOR_CLASSES,
    EstimateBounds,
    RawEstimator,
    SetMembershipEstimator,
    make_estimator,
)
from ftcbf_mj.control.membership import lens_disc, make_template, tighten
from ftcbf_mj.errors import SceneError
from ftcbf_mj.options import ESTIMATE_MODELS, ESTIMATORS
from ftcbf_mj.pairstate import PairTable, pair_keys
from ftcbf_mj.sensing import (
    MODEL_CODES,
    Observations,
    Sensor,
    disc_samples,
    neighbour_pairs,
    reflect_in_unit_disc,
)

TOL = 1e-9
DT = 0.01


class World:
    """N points at exactly their top speed v_max, turning so that |dv| <= accel dt, kept near the origin."""

    def __init__(self, n: int, v_max: float, accel: float, seed: int, spread: float = 2.0):
        self.rng = np.random.default_rng(seed)
        self.x = self.rng.uniform(-spread, spread, (n, 2))
        self.heading = self.rng.uniform(0, 2 * np.pi, n)
        self.v_max, self.accel, self.spread = v_max, accel, spread
        self.v = self.velocity()

    def velocity(self) -> np.ndarray:
        return self.v_max * np.stack([np.cos(self.heading), np.sin(self.heading)], axis=1)

    def step(self) -> None:
        omega_max = self.accel / self.v_max  # |dv| = 2 v sin(dtheta / 2) <= v dtheta <= accel dt
        inward = np.arctan2(-self.x[:, 1], -self.x[:, 0])
        turn = np.angle(np.exp(1j * (inward - self.heading)))
        far = np.linalg.norm(self.x, axis=1) > self.spread
        want = np.where(far, np.sign(turn), self.rng.uniform(-1, 1, len(self.x)))
        self.heading = self.heading + want * omega_max * DT
        self.v = self.velocity()
        self.x = self.x + self.v * DT


def make_sensor(n: int, model: str, eps: float, eps_v: float = 0.0, seed: int = 0, **kw) -> Sensor:
    return Sensor(np.full(n, 1.5), np.full(n, eps), np.full(n, eps_v), np.full(n, MODEL_CODES[model]),
                  np.full(n, 0.03), DT, np.random.default_rng(seed), **kw)


def bounds(n: int, eps: float, v_max: float, eps_v: float = 0.0, accel: float = np.inf) -> EstimateBounds:
    return EstimateBounds(np.full(n, eps), np.full(n, eps_v), np.full(n, v_max), np.full(n, accel))


def check_guarantee(est, e, world_x, eps) -> None:
    i, j = e.pair_i, e.pair_j
    miss = np.linalg.norm(world_x[j] - e.position, axis=1) - e.radius
    assert np.all(miss <= TOL), f"true position outside the set by {miss.max():.3g}"
    assert np.all(e.radius <= eps + 1e-15) and np.all(e.radius >= 0)
    true_d = np.linalg.norm(world_x[i] - world_x[j], axis=1)
    assert np.all(e.gap <= true_d + TOL), f"gap above the true distance by {(e.gap - true_d).max():.3g}"
    assert np.all(e.effective_radius <= e.radius + 1e-15) and np.all(e.effective_radius >= 0)
    assert np.all(np.isfinite(e.position)) and np.all(np.isfinite(e.gap))


# ----------------------------------------------------------------------------- the guarantee


@pytest.mark.parametrize("model", ESTIMATE_MODELS)
@pytest.mark.parametrize("sides", [8, 0])
def test_truth_inside_set_every_model(model, sides):
    n, eps, v_max = 14, 0.2, 1.0
    world = World(n, v_max, accel=5.0, seed=3)
    sensor = make_sensor(n, model, eps, seed=4, correlation_time=0.2, dropout_probability=0.05,
                         dropout_duration=0.05)
    est = SetMembershipEstimator(bounds(n, eps, v_max), sides=sides)
    seen = 0
    for _ in range(600):
        world.step()
        obs = sensor.observe(world.x, world.v, world.heading)
        e = est.update(obs, DT)
        check_guarantee(est, e, world.x, eps)
        seen += e.pair_i.size
    assert est.position_resets == 0
    assert seen > 2000  # pairs came and went, but there were plenty
    if model == "dropout":
        assert sensor.dropped_pair_steps > 0


@pytest.mark.parametrize("sides", [8, 6, 4, 0])
def test_adversarial_edge_sequences(sides):
    """Measurements on the eps-circle (alternating sides, random sides, ahead/behind the motion so
    that consecutive discs are tangent), neighbours at exactly v_max (straight, reversing every
    period, curving) or still, and every 97th measurement 4 periods after the previous one."""
    eps, v_max = 0.2, 2.0
    P = 6  # observers 0..P-1, their neighbours P..2P-1
    est = SetMembershipEstimator(bounds(2 * P, eps, v_max), sides=sides)
    rng = np.random.default_rng(7)
    targets = np.zeros((P, 2))
    for k in range(1000):
        periods = 4 if k % 97 == 0 and k else 1
        direction = np.array([1.0, 0.0]) if (k // 50) % 2 == 0 else np.array([0.0, 1.0])
        for _ in range(periods):
            step = v_max * DT * direction
            targets[0] += step  # straight at v_max
            targets[1] += step if k % 2 else -step  # reverses every period, at v_max
            targets[2] += step  # straight, measured alternately ahead and behind
            targets[3] += v_max * DT * np.array([np.cos(0.01 * k), np.sin(0.01 * k)])  # curving at v_max
            # 4 and 5 stand still
        side = 1.0 if k % 2 else -1.0
        ang = rng.uniform(0, 2 * np.pi, P)
        err = eps * np.stack([np.cos(ang), np.sin(ang)], axis=1)  # on the circle, random side
        err[0] = side * eps * np.array([1.0, 0.0])  # alternating sides along the motion
        err[1] = -side * eps * np.array([1.0, 0.0])
        err[2] = side * eps * direction  # ahead, then behind: the new disc touches the grown old one
        err[4] = side * eps * np.array([0.0, 1.0])  # still, alternating sides: a thin lens
        own = np.vstack([targets + 1.0, targets])
        obs = Observations(own_position=own, own_velocity=np.zeros((2 * P, 2)), own_heading=np.zeros(2 * P),
                           pair_i=np.arange(P), pair_j=np.arange(P) + P, est_position=targets + err,
                           est_velocity=np.zeros((P, 2)), est_velocity_recent=None)
        e = est.update(obs, periods * DT)
        miss = np.linalg.norm(targets - e.position, axis=1) - e.radius
        assert np.all(miss <= TOL), (k, miss.max())
        assert np.all(e.radius <= eps + 1e-15)
        assert np.all(e.gap <= np.sqrt(2.0) + TOL)
    assert est.position_resets == 0


def test_set_shrinks_and_moves_smoothly():
    """Tightness and smoothness against the raw estimate (uniform errors, 0.5 m/s neighbours)."""
    n, eps, v_max = 14, 0.2, 0.5
    world = World(n, v_max, accel=2.0, seed=11)
    sensor = make_sensor(n, "uniform", eps, seed=12)
    est = {s: SetMembershipEstimator(bounds(n, eps, v_max), sides=s) for s in (8, 0)}
    prev: dict = {}
    jumps: dict = {"raw": [], 8: [], 0: []}
    radius: dict = {8: [], 0: []}
    for k in range(500):
        world.step()
        obs = sensor.observe(world.x, world.v, world.heading)
        keys = pair_keys(obs.pair_i, obs.pair_j)
        outs = {"raw": obs.est_position}
        for s, e in est.items():
            r = e.update(obs, DT)
            outs[s] = r.position
            if k > 50:
                radius[s].append(r.radius)
        for name, c in outs.items():
            if name in prev and k > 50:
                pk, pc = prev[name]
                common, a, b = np.intersect1d(keys, pk, return_indices=True)
                jumps[name].append(np.linalg.norm(c[a] - pc[b] - world.v[obs.pair_j[a]] * DT, axis=1))
            prev[name] = (keys, c)
    raw_jump = np.mean(np.concatenate(jumps["raw"]))
    for s in (8, 0):
        ratio = np.mean(np.concatenate(jumps[s])) / raw_jump
        assert ratio < (0.12 if s else 0.3), (s, ratio)
    assert np.mean(np.concatenate(radius[8])) / eps < 0.5
    assert np.mean(np.concatenate(radius[0])) / eps < 0.85


@pytest.mark.parametrize("sides", [8, 0])
def test_displacement_sets_contain_the_truth_with_velocity_errors_on_the_rim(sides):
    """The displacement propagation (module doc): position errors on the eps-circle, latest
    velocities off by exactly eps_v in a random direction, a third of the pairs missing at random
    steps (so some pairs are measured several periods apart and the speed bound covers the
    earlier periods); the truth is inside every set and under every gap, with no reset."""
    n, eps, eps_v, v_max = 12, 0.2, 0.3, 1.6
    world = World(n, v_max, accel=5.0, seed=21)
    est = SetMembershipEstimator(bounds(n, eps, v_max, eps_v=eps_v), sides=sides)
    rng = np.random.default_rng(22)
    late = 0
    for _ in range(800):
        world.step()
        pairs = neighbour_pairs(world.x, np.full(n, 1.5))
        pairs = pairs[rng.uniform(size=len(pairs)) > 0.33]
        i, j = pairs[:, 0], pairs[:, 1]
        a, b = rng.uniform(0, 2 * np.pi, (2, len(i)))
        err = eps * np.stack([np.cos(a), np.sin(a)], axis=1)
        verr = eps_v * np.stack([np.cos(b), np.sin(b)], axis=1)
        obs = Observations(own_position=world.x.copy(), own_velocity=world.v.copy(), own_heading=world.heading,
                           pair_i=i, pair_j=j, est_position=world.x[j] + err, est_velocity=world.v[j] + verr,
                           est_velocity_recent=world.v[j] + verr)
        age = est.time + DT - est.table.gather(est.table.match(pair_keys(i, j))[1])["t"]
        late += int(np.count_nonzero(est.table.match(pair_keys(i, j))[0] & (age > 1.5 * DT)))
        check_guarantee(est, est.update(obs, DT), world.x, eps)
    assert est.position_resets == 0
    assert late > 500  # pairs measured again after a gap: the speed bound's part of the growth was used


def test_displacement_shrinks_the_sets_of_rate_limited_neighbours():
    """At the differential drives' top speed (1.6 m/s, eps 0.2: v_max dt = 0.08 eps) the speed
    bound alone leaves the polygon at about 0.6 eps; moved by the measured displacement it
    shrinks to about 0.1 eps (pairs come and go here: a new pair starts at eps), and its centre moves much less against the truth."""
    n, eps, v_max = 14, 0.2, 1.6
    world = World(n, v_max, accel=5.0, seed=31)
    sensor = make_sensor(n, "uniform", eps, seed=32)
    est = {on: SetMembershipEstimator(bounds(n, eps, v_max), displacement=on) for on in (True, False)}
    radius: dict = {True: [], False: []}
    miss: dict = {True: [], False: []}
    for k in range(400):
        world.step()
        obs = sensor.observe(world.x, world.v, world.heading)
        for on, e in est.items():
            r = e.update(obs, DT)
            check_guarantee(e, r, world.x, eps)
            if k > 50:
                radius[on].append(r.radius / eps)
                miss[on].append(np.linalg.norm(r.position - world.x[obs.pair_j], axis=1) / eps)
    assert np.mean(np.concatenate(radius[False])) > 0.4
    assert np.mean(np.concatenate(radius[True])) < 0.2
    assert np.mean(np.concatenate(miss[True])) < 0.25 * np.mean(np.concatenate(miss[False]))


def test_crowd_of_differential_drives_keeps_its_qp_solutions():
    """circle_single_30 (30 differential drives swapping through one centre, eps 0.2), its first
    6 s on MuJoCo, where the ring closes in on itself: with the sets moved by the measured
    displacement (the default) at most 0.1 % of the QPs fall back (measured: 0 of 18 000) and no
    pair comes under d_s; grown by the speed bound alone the sets jitter by about a centimetre a
    period and 1143 fall back (6.4 %, docs/estimation.md).  (On the ideal engine, whose robots track
    every command exactly, the whole 47 s run falls back 244 times with it and 1946 without.)"""
    s = run("scenes/circle_single_30.toml", recording=False, overrides={"duration": 6.0}).summary
    assert s["qp_failures"] <= 0.001 * s["qp_solves"], s["qp_failures"]
    assert s["min_pair_distance_m"] > s["safety_distance_m"] and s["collisions"] == 0
    old = run("scenes/circle_single_30.toml", recording=False,
              overrides={"duration": 6.0, "controller.estimate_displacement": False}).summary
    assert old["qp_failures"] > 5 * max(s["qp_failures"], 20)


# ----------------------------------------------------------------------------- broken bounds


@pytest.mark.parametrize("sides", [8, 0])
def test_violated_bound_resets_to_raw_disc(sides):
    eps, v_max = 0.2, 1.0
    est = SetMembershipEstimator(bounds(2, eps, v_max), sides=sides)
    rng = np.random.default_rng(5)
    x = np.zeros(2)
    own = np.array([[5.0, 5.0], [0.0, 0.0]])

    def measure(err):
        obs = Observations(own, np.zeros((2, 2)), np.zeros(2), np.array([0]), np.array([1]),
                           (x + err)[None, :], np.zeros((1, 2)), None)
        return est.update(obs, DT)

    def uniform():
        return disc_samples(rng, 1, np.array([eps]))[0]

    for _ in range(100):
        x = x + v_max * DT * np.array([1.0, 0.0])
        e = measure(uniform())
        assert np.linalg.norm(x - e.position[0]) <= e.radius[0] + TOL
    assert est.position_resets == 0
    x = x + np.array([1.0, 0.0])  # teleport: 100 times the speed bound
    e = measure(uniform())
    assert e.reset[0] and est.position_resets == 1
    assert e.radius[0] == eps  # the raw disc
    assert np.linalg.norm(x - e.position[0]) <= eps + TOL
    # one measurement 5 eps off: reset to its (wrong) raw disc, the next good one resets again
    e = measure(np.array([5 * eps, 0.0]))
    assert e.reset[0] and est.position_resets == 2
    e = measure(uniform())
    assert e.reset[0] and est.position_resets == 3
    for _ in range(200):
        x = x + v_max * DT * np.array([0.0, 1.0])
        e = measure(uniform())
        assert np.linalg.norm(x - e.position[0]) <= e.radius[0] + TOL
        assert np.all(np.isfinite(e.position)) and e.radius[0] <= eps
    assert est.position_resets == 3


def test_forgotten_pairs_restart_raw_and_coast():
    eps, v_max = 0.2, 1.0
    est = SetMembershipEstimator(bounds(2, eps, v_max), sides=8, forget=4.0)
    own = np.array([[1.0, 0.0], [0.0, 0.0]])

    def seen(k):  # the neighbour stands at the origin, measured on alternate sides of the eps-circle
        z = np.array([[eps if k % 2 else -eps, 0.0]])
        return Observations(own, np.zeros((2, 2)), np.zeros(2), np.array([0]), np.array([1]), z,
                            np.zeros((1, 2)), None)

    none = Observations(own, np.zeros((2, 2)), np.zeros(2), np.zeros(0, np.int64), np.zeros(0, np.int64),
                        np.zeros((0, 2)), np.zeros((0, 2)), None)
    for k in range(20):
        e = est.update(seen(k), DT)
    assert not e.fresh[0] and e.radius[0] < eps
    est.update(none, DT)
    ci, cj, c, r = est.coasting()
    assert list(ci) == [0] and list(cj) == [1] and r[0] == pytest.approx(e.radius[0] + v_max * DT)
    for _ in range(int(4 * eps / (v_max * DT)) + 1):  # until the neighbour may have moved 4 eps
        est.update(none, DT)
    assert len(est.table) == 0
    e = est.update(seen(0), DT)
    assert e.fresh[0] and e.radius[0] == eps


# ----------------------------------------------------------------------------- velocity sets


@pytest.mark.parametrize("model", ["uniform", "dropout"])
def test_velocity_sets_contain_true_velocities(model):
    n, eps, eps_v, v_max, accel = 12, 0.2, 0.3, 1.0, 3.0
    world = World(n, v_max, accel=accel, seed=21)
    sensor = make_sensor(n, model, eps, eps_v=eps_v, seed=22, dropout_probability=0.05)
    est = SetMembershipEstimator(bounds(n, eps, v_max, eps_v=eps_v, accel=accel), sides=8)
    rv = []
    for _ in range(400):
        world.step()
        obs = sensor.observe(world.x, world.v, world.heading)
        e = est.update(obs, DT)
        j = e.pair_j
        v_f = sensor._v_filtered
        assert np.all(np.linalg.norm(v_f[j] - e.velocity, axis=1) <= e.velocity_radius + TOL)
        assert np.all(np.linalg.norm(world.v[j] - e.velocity_recent, axis=1) <= e.velocity_recent_radius + TOL)
        assert np.all(e.velocity_radius <= eps_v + 1e-15)
        rv.append(e.velocity_recent_radius)
    assert est.velocity_resets == 0
    assert np.mean(np.concatenate(rv)) < 0.8 * eps_v  # the acceleration bound helps


def test_velocity_without_bounds_is_raw():
    n = 4
    world = World(n, 1.0, accel=3.0, seed=2, spread=0.5)
    sensor = make_sensor(n, "uniform", 0.1, eps_v=0.2, seed=1)
    est = SetMembershipEstimator(bounds(n, 0.1, 1.0, eps_v=0.2, accel=np.inf))
    for _ in range(5):
        world.step()
        obs = sensor.observe(world.x, world.v, world.heading)
        e = est.update(obs, DT)
        assert np.array_equal(e.velocity, obs.est_velocity) and np.all(e.velocity_radius == 0.2)


# ----------------------------------------------------------------------------- registry, raw


def test_registry_and_raw_estimator_is_identity():
    assert tuple(ESTIMATOR_CLASSES) == ESTIMATORS == ("set_membership", "raw")
    n = 6
    world = World(n, 1.0, 3.0, seed=9, spread=0.6)
    sensor = make_sensor(n, "uniform", 0.2, eps_v=0.1, seed=3)
    raw = make_estimator("raw", bounds(n, 0.2, 1.0, eps_v=0.1))
    assert isinstance(raw, RawEstimator)
    assert isinstance(make_estimator("set_membership", bounds(n, 0.2, 1.0), sides=0), SetMembershipEstimator)
    for _ in range(3):
        world.step()
        obs = sensor.observe(world.x, world.v, world.heading)
        e = raw.update(obs, DT)
        assert e.position is obs.est_position and np.all(e.radius == 0.2) and np.all(e.effective_radius == 0.2)
        assert e.velocity is obs.est_velocity and e.velocity_recent is obs.est_velocity_recent
    with pytest.raises(SceneError, match="unknown estimator"):
        make_estimator("kalman", bounds(n, 0.2, 1.0))
    with pytest.raises(SceneError, match="sides"):
        SetMembershipEstimator(bounds(n, 0.2, 1.0), sides=5)


# ----------------------------------------------------------------------------- geometry


def test_lens_disc_encloses_sampled_intersections():
    rng = np.random.default_rng(0)
    P = 4000
    a = rng.normal(size=(P, 2))
    b = a + rng.normal(size=(P, 2)) * rng.choice([0.0, 0.01, 0.3, 1.0, 3.0], size=(P, 1))
    ra = rng.uniform(0.05, 2.0, P)
    rb = rng.uniform(0.05, 2.0, P)
    c, r, empty = lens_disc(a.T, ra, b.T, rb)
    c = c.T
    d = np.linalg.norm(b - a, axis=1)
    assert np.array_equal(empty, d > ra + rb)
    assert np.all(r[~empty] <= np.minimum(ra, rb)[~empty] + 1e-15)
    assert np.array_equal(c[empty], b[empty]) and np.array_equal(r[empty], rb[empty])
    # points of the intersection (rejection-sampled from disc b) are inside the disc
    for _ in range(20):
        q = b + disc_samples(rng, P, rb)
        inside = np.linalg.norm(q - a, axis=1) <= ra
        out = np.linalg.norm(q - c, axis=1) - r
        assert np.all(out[inside & ~empty] <= 1e-12)
    # the centre lies in the lens
    ok = ~empty
    assert np.all(np.linalg.norm(c - a, axis=1)[ok] <= ra[ok] + 1e-12)
    assert np.all(np.linalg.norm(c - b, axis=1)[ok] <= rb[ok] + 1e-12)
    # infinite radii are the whole plane
    c2, r2, e2 = lens_disc(a[:3].T, np.full(3, np.inf), b[:3].T, rb[:3])
    assert np.array_equal(c2, b[:3].T) and np.array_equal(r2, rb[:3]) and not e2.any()
    c3, r3, _ = lens_disc(a[:3].T, ra[:3], b[:3].T, np.full(3, np.inf))
    assert np.array_equal(c3, a[:3].T) and np.array_equal(r3, ra[:3])


def test_tighten_gives_exact_support():
    rng = np.random.default_rng(1)
    t = make_template(8)
    P = 2000
    h = rng.uniform(0.2, 1.5, (8, P))
    ht = tighten(h, t)
    # the support of the polygon, measured on a dense sample of it
    pts = rng.uniform(-3, 3, (200000, 2))
    proj = pts @ t.normals.T
    for p in range(0, P, 400):
        inside = np.all(proj <= h[:, p], axis=1)
        sup = np.max(proj[inside], axis=0)
        assert np.all(ht[:, p] >= sup - 1e-12) and np.all(ht[:, p] <= sup + 0.05)
        assert np.all(ht[:, p] <= h[:, p])


def test_pair_table_match_store():
    T = PairTable({"v": (), "c": (2,)})
    k1 = pair_keys(np.array([0, 0, 3]), np.array([1, 2, 0]))
    T.store(k1, {"v": np.array([1.0, 2.0, 3.0]), "c": np.arange(6.0).reshape(2, 3)})
    k2 = pair_keys(np.array([3, 5]), np.array([0, 1]))
    hit, row = T.match(k2)
    g = T.gather(row)
    assert list(hit) == [True, False] and g["v"][0] == 3.0 and list(g["c"][:, 0]) == [2.0, 5.0]
    T.store(k2, {"v": np.array([30.0, 50.0]), "c": np.zeros((2, 2))}, keep=T["v"] != 2.0)
    hit, row = T.match(k1)
    assert list(hit) == [True, False, True] and list(T.gather(row)["v"][hit]) == [1.0, 30.0]
    assert len(T) == 3 and np.all(np.diff(T.keys) > 0)


# ----------------------------------------------------------------------------- estimate models


def _reference_observe(rng, points, vel, pairs, eps, eps_v, model_worst):
    """Today's draws, in today's order: uniform position errors, worst-case override, velocity errors."""
    i, j = pairs[:, 0], pairs[:, 1]
    err = disc_samples(rng, len(i), eps[i])
    if np.any(model_worst[i]):
        w = model_worst[i]
        r = points[i[w]] - points[j[w]]
        err[w] = eps[i[w], None] * r / np.maximum(np.linalg.norm(r, axis=1, keepdims=True), 1e-12)
    return points[j] + err, disc_samples(rng, len(i), eps_v[i])


def test_uniform_and_worst_case_draws_unchanged():
    n = 10
    world = World(n, 1.0, 3.0, seed=5, spread=1.0)
    models = np.array([MODEL_CODES["uniform"]] * 6 + [MODEL_CODES["worst_case"]] * 4)
    eps, eps_v = np.linspace(0.1, 0.3, n), np.full(n, 0.05)
    sensor = Sensor(np.full(n, 1.5), eps, eps_v, models, np.full(n, 0.03), DT, np.random.default_rng(42))
    ref = np.random.default_rng(42)
    for _ in range(50):
        world.step()
        pairs = neighbour_pairs(world.x, sensor.sensing_radius)
        obs = sensor.observe(world.x, world.v, world.heading, pairs)
        pos, v_err = _reference_observe(ref, world.x, world.v, pairs, eps, eps_v, models == MODEL_CODES["worst_case"])
        assert np.array_equal(obs.est_position, pos)
        assert np.array_equal(obs.est_velocity_recent, world.v[pairs[:, 1]] + v_err)
    assert sensor._aux is None  # the new models' generator was never created


def test_new_models_do_not_shift_other_pairs_errors():
    n = 10
    world = World(n, 1.0, 3.0, seed=6, spread=1.0)
    base = np.full(n, MODEL_CODES["uniform"])
    mixed = base.copy()
    mixed[:3] = MODEL_CODES["correlated"]
    mixed[3:5] = MODEL_CODES["dropout"]
    a = Sensor(np.full(n, 1.5), np.full(n, 0.2), np.zeros(n), base, np.full(n, 0.03), DT, np.random.default_rng(1))
    b = Sensor(np.full(n, 1.5), np.full(n, 0.2), np.zeros(n), mixed, np.full(n, 0.03), DT, np.random.default_rng(1),
               dropout_probability=0.2)
    for _ in range(50):
        world.step()
        pairs = neighbour_pairs(world.x, a.sensing_radius)
        oa, ob = a.observe(world.x, world.v, world.heading, pairs), b.observe(world.x, world.v, world.heading, pairs)
        ua, ub = oa.pair_i >= 5, ob.pair_i >= 5
        assert np.array_equal(oa.est_position[ua], ob.est_position[ub])


def test_correlated_model_stays_in_disc_with_its_correlation_time():
    tau, eps = 0.3, 0.2
    P = 400
    n = 2 * P
    # P static observer/target pairs far apart: every pair is sensed every step
    x = np.zeros((n, 2))
    x[0::2, 0] = np.arange(P) * 10.0
    x[1::2, 0] = np.arange(P) * 10.0 + 0.5
    pairs = np.stack([np.arange(0, n, 2), np.arange(1, n, 2)], axis=1)
    s = make_sensor(n, "correlated", eps, seed=8, correlation_time=tau)
    errs = []
    for _ in range(400):
        o = s.observe(x, np.zeros((n, 2)), np.zeros(n), pairs)
        errs.append(o.est_position - x[pairs[:, 1]])
    E = np.array(errs)  # (T, P, 2)
    assert np.all(np.linalg.norm(E, axis=2) <= eps * (1 + 1e-12))
    assert np.mean(np.sum(E ** 2, axis=2)) / eps ** 2 == pytest.approx(0.5, abs=0.05)  # uniform marginal
    step_move = np.mean(np.linalg.norm(np.diff(E, axis=0), axis=2))
    assert step_move < 0.2 * eps  # drifts, no fresh draw
    lag = int(round(tau / DT))
    c = np.mean(E[:-lag] * E[lag:]) / np.mean(E * E)
    assert 0.25 < c < 0.5  # ~exp(-1) at one correlation time (0.37)


def test_dropout_model_hides_pairs_for_about_its_duration():
    P = 300
    n = 2 * P
    x = np.zeros((n, 2))
    x[0::2, 0] = np.arange(P) * 10.0
    x[1::2, 0] = np.arange(P) * 10.0 + 0.5
    pairs = np.stack([np.arange(0, n, 2), np.arange(1, n, 2)], axis=1)
    prob, dur = 0.02, 0.05  # 5 periods on average
    s = make_sensor(n, "dropout", 0.2, seed=9, dropout_probability=prob, dropout_duration=dur)
    seen = []
    for _ in range(1000):
        o = s.observe(x, np.zeros((n, 2)), np.zeros(n), pairs)
        m = np.zeros(P, dtype=bool)
        m[o.pair_i // 2] = True
        seen.append(m)
    S = np.array(seen)
    L = dur / DT
    expected_missing = prob * L / (1 + prob * L)
    assert np.mean(~S) == pytest.approx(expected_missing, rel=0.1)
    starts = np.sum(S[:-1] & ~S[1:])
    assert np.sum(~S) / max(starts, 1) == pytest.approx(L, rel=0.1)
    assert s.dropped_pair_steps == np.sum(~S)


def test_sensor_rejects_bad_model_parameters():
    with pytest.raises(SceneError, match="correlation_time"):
        make_sensor(3, "correlated", 0.2, correlation_time=0.0)
    with pytest.raises(SceneError, match="dropout_probability"):
        make_sensor(3, "dropout", 0.2, dropout_probability=1.5)
    with pytest.raises(SceneError, match="dropout_duration"):
        make_sensor(3, "dropout", 0.2, dropout_duration=np.nan)


def test_reflection_folds_into_unit_disc():
    w = np.array([[0.5, 0.0], [1.2, 0.0], [0.0, -2.5], [3.9, 0.0], [0.0, 0.0]])
    f = reflect_in_unit_disc(w)
    assert np.allclose(np.linalg.norm(f, axis=1), [0.5, 0.8, 0.5, 0.1, 0.0])
