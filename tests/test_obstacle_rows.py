"""Obstacle barrier rows: value and gradient against finite differences, sensing and ordering, slack
bounds, and the discrete-time vertex case (a robot at full speed into a box corner and a polygon vertex
stays out under x+ = x + v dt, along the whole period)."""

import itertools

import numpy as np
import pytest

from ftcbf_mj.control.obstacle_rows import (
    braking_speed,
    obstacle_inflation,
    obstacle_rows,
    obstacle_speed_cap,
)
from ftcbf_mj.control.stop_plan import STOP_TOLERANCE
from ftcbf_mj.engines.ideal import IdealEngine
from ftcbf_mj.obstacles import Box, Circle, ObstacleSet, Polygon, body_clearance, signed_distance
from ftcbf_mj.robots import DIFFDRIVE, default_params

DT = 0.01
SHAPES = {
    "circle": Circle((0.0, 0.0), 0.8),
    "box": Box((0.0, 0.0), (2.0, 1.0), 0.4),
    "triangle": Polygon([[0, 0], [2, 0.3], [0.4, 1.8]]),
    "sliver": Polygon([[0, 0], [3, 0.25], [3, -0.25]]),  # a 9.5 degree vertex at the origin
}


def rows_for(x, obstacle, R=0.3, Rs=3.0, slack_max=0.5 / DT, brake=None):
    x = np.atleast_2d(np.asarray(x, dtype=float))
    n = len(x)
    return obstacle_rows(x, np.full(n, R), np.full(n, Rs), [obstacle], DT, np.full(n, slack_max),
                         brake_accel=None if brake is None else np.full(n, brake))


def most_permissive(v_nom, A, c, hi, u_max):
    """The admissible v nearest ``v_nom`` when every slack takes its largest value (the loosest the rows
    allow, so the hardest case for safety): min |v - v_nom| s.t. A v <= -c hi, then |v| <= u_max."""
    b = -c * hi
    best, best_cost = None, np.inf
    for size in range(0, min(2, len(b)) + 1):
        for act in itertools.combinations(range(len(b)), size):
            if size == 0:
                v = v_nom
            else:
                Aa, ba = A[list(act)], b[list(act)]
                if size == 1:
                    a = Aa[0]
                    v = v_nom - (a @ v_nom - ba[0]) / (a @ a) * a
                else:
                    if abs(np.linalg.det(Aa)) < 1e-12:
                        continue
                    v = np.linalg.solve(Aa, ba)
            if np.all(A @ v <= b + 1e-12) and np.sum((v - v_nom) ** 2) < best_cost:
                best, best_cost = v, np.sum((v - v_nom) ** 2)
    assert best is not None  # v = 0 is always admissible while h <= 0
    speed = np.linalg.norm(best)
    return best * min(1.0, u_max / speed) if speed > 0 else best  # scaling down keeps A v <= b (b <= 0)


@pytest.mark.parametrize("name", list(SHAPES))
def test_value_and_gradient_match_finite_differences(name):
    o = SHAPES[name]
    rng = np.random.default_rng(1)
    x = rng.uniform(-2.5, 3.5, size=(400, 2))
    R = 0.3
    r = rows_for(x, o, R=R, Rs=50.0)
    assert len(r) == 400 and np.array_equal(r.agent, np.arange(400))
    sd = signed_distance(x, [o])[:, 0]
    np.testing.assert_allclose(r.h, R - sd, atol=1e-14)
    np.testing.assert_allclose(r.c, r.h)
    np.testing.assert_array_equal(r.b, 0.0)
    eps = 1e-6

    def h(y):
        return R - signed_distance(y, [o])[:, 0]

    fd = np.stack([(h(x + eps * e) - h(x - eps * e)) / (2 * eps) for e in np.eye(2)], axis=1)
    outside = sd > 1e-4  # C^1 there for every shape (closest point and normal)
    np.testing.assert_allclose(r.A[outside], fd[outside], atol=1e-6)
    np.testing.assert_allclose(np.linalg.norm(r.A, axis=1), 1.0, atol=1e-12)
    if name == "circle":  # smooth everywhere but the centre
        np.testing.assert_allclose(r.A, fd, atol=1e-6)


def test_sensing_radius_order_overflow_and_mask():
    obs = [Circle((0, 0), 0.5), Circle((3, 0), 0.5), Box((0, 4), (6, 0.4))]
    x = np.array([[1.4, 0.0], [3.0, 1.5], [1.5, 3.0]])
    r = obstacle_rows(x, np.full(3, 0.2), np.array([2.0, 2.0, 1.0]), obs, DT, np.full(3, 50.0))
    assert r.agent.tolist() == [0, 0, 1, 2]  # agent 2 senses only the wall within its 1 m
    assert r.obstacle.tolist() == [0, 1, 1, 2]  # nearest first: agent 0 is 0.9 m from 0, 1.1 m from 1
    assert r.rank.tolist() == [0, 1, 0, 0]
    assert np.all(r.distance <= np.array([2.0, 2.0, 1.0])[r.agent])
    capped = obstacle_rows(x, np.full(3, 0.2), np.full(3, 5.0), obs, DT, np.full(3, 50.0), max_rows=1)
    assert capped.rank.max() == 0 and capped.overflow == len(
        obstacle_rows(x, np.full(3, 0.2), np.full(3, 5.0), obs, DT, np.full(3, 50.0))) - len(capped)
    assert capped.obstacle[capped.agent == 0].tolist() == [0]  # the nearest is kept
    masked = obstacle_rows(x, np.full(3, 0.2), np.full(3, 5.0), obs, DT, np.full(3, 50.0),
                           agents=np.array([False, True, True]))
    assert set(masked.agent.tolist()) == {1, 2}
    far = obstacle_rows(np.array([[30.0, 30.0]]), np.full(1, 0.2), np.full(1, 5.0), obs, DT, np.full(1, 50.0))
    assert len(far) == 0
    empty = obstacle_rows(x, np.full(3, 0.2), np.full(3, 5.0), [], DT, np.full(3, 50.0))
    assert len(empty) == 0 and empty.A.shape == (0, 2)


def test_slack_bounds_and_braking():
    o = Box((0, 0), (2, 2))
    gaps = np.array([1e-8, 1e-3, 0.05, 0.5, 2.0])
    R = 0.3
    x = np.c_[1.0 + R + gaps, np.zeros(5)]
    free = rows_for(x, o, R=R, slack_max=np.inf)
    np.testing.assert_allclose(free.slack_hi, 1.0 / DT)  # the discrete-time cap
    assert np.all(rows_for(x, o, R=R).slack_hi == 0.5 / DT)  # slack_max when smaller
    a = 1.4
    braked = rows_for(x, o, R=R, slack_max=np.inf, brake=a)
    s = braking_speed(gaps, np.full(5, a), DT)
    np.testing.assert_allclose(braked.slack_hi, np.minimum(1.0 / DT, s / gaps), rtol=1e-12)
    np.testing.assert_allclose(braked.slack_hi[0], 1.0 / DT, rtol=1e-3)  # brake(g)/g -> 1/dt as g -> 0
    assert np.all(braked.slack_hi[2:] < 1.0 / DT)
    # the row then reads: closing speed <= brake(gap), and that speed stops within the gap
    closing = braked.slack_hi * gaps
    np.testing.assert_allclose(closing, np.minimum(gaps / DT, s))
    stop = closing * DT + closing ** 2 / (2 * a)  # one period at the speed, then braking
    assert np.all(stop <= gaps * (1 + 1e-9))
    inside = rows_for([[1.1, 0.0]], o, R=R)  # h > 0: the row only forbids going deeper
    assert inside.h[0] > 0 and inside.slack_hi[0] == 0.5 / DT
    assert braking_speed(np.array([0.0, -1.0]), np.full(2, 2.0), DT).tolist() == [0.0, 0.0]
    assert np.isinf(braking_speed(np.array([1.0]), np.array([np.inf]), DT)[0])


def test_inflation_and_speed_cap():
    dd = default_params(DIFFDRIVE)
    R = obstacle_inflation(np.array([dd.radius]), np.array([dd.lookahead]), np.array([0.01]), 0.02)
    np.testing.assert_allclose(R, [0.2 + 0.1 + 0.01 + 0.02])
    cap = obstacle_speed_cap(np.array([3.0]), R, np.array([1.4]), DT)
    np.testing.assert_allclose(cap, braking_speed(3.0 - R, np.array([1.4]), DT))


def drive(obstacle, x0, target, u_max, R, steps=300, slack_max=0.5 / DT, substeps=20, extra=()):
    """Single-integrator point driven at full speed toward ``target``, each command the loosest the rows
    allow; returns the smallest h over every step and every point of every period's segment."""
    obs = ObstacleSet.of([obstacle, *extra])
    x = np.asarray(x0, dtype=float)
    worst = -np.inf
    s = np.linspace(0.0, 1.0, substeps + 1)[1:]
    still = 0
    for _ in range(steps):
        r = obstacle_rows(x[None], np.array([R]), np.array([3.0]), obs, DT, np.array([slack_max]))
        d = np.asarray(target) - x
        if np.linalg.norm(d) < u_max * DT:
            break  # arrived
        v_nom = u_max * d / np.linalg.norm(d)
        v = most_permissive(v_nom, r.A, r.c, r.slack_hi, u_max) if len(r) else v_nom
        path = x + (s * DT)[:, None] * v  # the whole period, not only its end
        worst = max(worst, float(np.max(R - signed_distance(path, obs))))
        x = x + DT * v
        still = still + 1 if np.linalg.norm(v) < 1e-6 else 0
        if still >= 10:
            break  # pressed against the obstacle, going nowhere
    return worst, x


VERTEX_CASES = {
    # (obstacle, start, target): the target is the vertex itself, or past it (grazing the corner)
    "box corner, head-on": (Box((0, 0), (2, 1), 0.4), [3.0, 2.5], None),
    "box corner, grazing": (Box((0, 0), (2, 1), 0.4), [-3.0, 2.2], [4.0, -0.5]),
    "sliver vertex, head-on": (SHAPES["sliver"], [-3.0, 0.05], [0.0, 0.0]),
    "sliver vertex, grazing": (SHAPES["sliver"], [-3.0, 0.3], [5.0, 0.1]),
    "triangle vertex, head-on": (SHAPES["triangle"], [0.4, 4.0], [0.4, 1.8]),
}


@pytest.mark.parametrize("case", list(VERTEX_CASES))
@pytest.mark.parametrize("u_max,R,slack", [(10.0, 0.2, 0.5 / DT), (10.0, 0.2, np.inf), (2.0, 0.3, np.inf)])
def test_discrete_row_keeps_the_body_out_at_a_vertex(case, u_max, R, slack):
    o, x0, target = VERTEX_CASES[case]
    if target is None:
        target = o.corners()[np.argmin(np.linalg.norm(o.corners() - np.asarray(x0), axis=1))]
    worst, x_end = drive(o, x0, target, u_max, R, slack_max=slack)
    # h <= 0 along every period: the point is R from the obstacle, so a body of radius rho about any
    # centre within l of it (R = rho + l) clears the obstacle
    assert worst <= 1e-12, worst
    assert worst > -0.02  # and it did press against the corner


def test_the_discrete_time_cap_is_needed():
    """Negative control: with the continuous-time row's slack free up to 3/dt (delta dt > 1) the same
    approach ends inside the inflated obstacle."""
    o, x0, _ = VERTEX_CASES["box corner, head-on"]
    target = o.corners()[np.argmin(np.linalg.norm(o.corners() - np.asarray(x0), axis=1))]
    obs = [o]
    x = np.asarray(x0, dtype=float)
    worst = -np.inf
    for _ in range(200):
        r = obstacle_rows(x[None], np.array([0.2]), np.array([3.0]), obs, DT, np.array([np.inf]))
        hi = np.full(len(r), 3.0 / DT)  # what the cap forbids
        d = target - x
        v = most_permissive(10.0 * d / np.linalg.norm(d), r.A, r.c, hi, 10.0) if len(r) else 10.0 * d / np.linalg.norm(d)
        x = x + DT * v
        worst = max(worst, float(0.2 - signed_distance(x[None], obs)[0, 0]))
    assert worst > 0.01


def test_any_admissible_velocity_keeps_every_point_of_the_period_out():
    rng = np.random.default_rng(7)
    R, u_max = 0.25, 10.0
    s = np.linspace(0.0, 1.0, 11)[1:]
    for o in SHAPES.values():
        # states on or outside the inflated boundary, concentrated near it
        x = rng.uniform(-3, 4, size=(40000, 2))
        sd = signed_distance(x, [o])[:, 0]
        x = x[(sd >= R) & (sd <= R + 0.3)]
        r = rows_for(x, o, R=R, slack_max=np.inf)
        v = rng.uniform(-u_max, u_max, size=(len(x), 2))
        ok = np.sum(r.A * v, axis=1) <= -r.c * r.slack_hi  # admissible with the largest slack
        assert ok.sum() > 500
        xs, vs = x[ok], v[ok]
        path = xs[:, None, :] + (s * DT)[None, :, None] * vs[:, None, :]
        h = R - signed_distance(path.reshape(-1, 2), [o])[:, 0]
        assert h.max() <= 1e-12


def test_doorway_jambs_two_rows_at_once():
    """Through a door between two wall boxes at full speed, aimed off-centre: both jamb corners bind."""
    left, right = Box((-3.0, 0.0), (5.0, 0.3)), Box((3.0, 0.0), (5.0, 0.3))  # a 1.0 m door at x in [-0.5, 0.5]
    worst, x_end = drive(left, [-2.0, -3.0], [2.0, 3.0], 10.0, 0.3, steps=400, extra=(right,))
    assert worst <= 1e-12
    assert x_end[1] > 2.0  # it went through


@pytest.mark.parametrize("target", [None, (-2.5, -2.0)])
def test_differential_drive_body_stays_out_on_the_ideal_engine(target):
    """The unicycle (exact arcs, body 0.2 m about the axle, point 0.1 m ahead) at its top speed into a box
    corner, or past it, commands from the rows: the chassis never overlaps (the engine reports no contact)."""
    dd = default_params(DIFFDRIVE)
    o = Box((0.0, 0.0), (2.0, 1.0), 0.4)
    corner = o.corners()[np.argmax(o.corners()[:, 0] + o.corners()[:, 1])]
    goal = corner if target is None else np.asarray(target)
    eng = IdealEngine([dd], np.array([[3.0, 2.5, np.pi]]), DT, obstacles=[o])
    S = ObstacleSet.of([o])
    R = obstacle_inflation(np.array([dd.radius]), np.array([dd.lookahead]), np.array([0.0]))
    body, h_max = np.inf, -np.inf
    for _ in range(450):
        p, th = eng.centres(), eng.headings()
        q = p + dd.lookahead * np.c_[np.cos(th), np.sin(th)]
        r = obstacle_rows(q, R, np.array([3.0]), S, DT, np.array([0.5 / DT]))
        d = goal - q[0]
        v_nom = 2.0 * d / max(np.linalg.norm(d), 1e-9)
        v = most_permissive(v_nom, r.A, r.c, r.slack_hi, 2.0) if len(r) else v_nom
        eng.apply(v[None])
        log = eng.advance()
        assert len(log.obstacle_contacts) == 0
        body = min(body, float(body_clearance(log.centres[-1], dd.radius, S).min()))
        h_max = max(h_max, float(R[0] - signed_distance(q, S)[0, 0]))
    assert body >= 0.0
    assert h_max > -0.02  # the controlled point did press against the inflated corner


def test_reversing_turning_robot_beside_a_shelf_stays_out():
    """The reproduction of the warehouse overlap: a rate-limited differential drive whose auto route starts
    behind it reverses at 1.4 m/s and turns beside a shelf.  Without the stop-plan guard its QPs were
    infeasible for 0.6 s, the point went 0.18 m into the inflated shelf and the body 0.133 m into the shelf
    (docs/obstacles.md, "Turning differential drives"); with it (control/stop_plan.py) the point stays out
    of its inflated shelf at every step (up to the guard's 1 mm), and the guard is what acted (stop-plan steps were taken)."""
    import warnings

    import ftcbf_mj as fm

    scene = {"name": "turning", "duration": 2.5, "engine": "ideal", "seed": 0,
             "controller": {"fixed_time": 5.0, "sensing_radius": 3.0, "measurement_error": 0.1, "input_limit": 1.5,
                            "tracking_margin": 0.03, "goal_radius": 0.1},
             "obstacles": [{"name": "shelf", "box": {"center": [0.0, 0.0], "size": [3.5, 1.0]}}],
             "agents": [{"robot": "diffdrive", "start": [-0.518, 0.988, 0.164], "goal": [0.164, -0.92],
                         "route": "auto"}]}
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        res = fm.run(scene, out_dir=None, recording=False)
    tr = res.trajectory
    assert tr["point"][:, 0, 0].min() < -1.3  # it did reverse along the shelf
    R = obstacle_inflation(np.array([0.2]), np.array([0.1]), np.array([0.03]))[0]
    h = R - signed_distance(tr["point"][:, 0], res.scene.obstacles)[:, 0]
    assert h.max() <= STOP_TOLERANCE  # out of its inflated shelf up to the guard's 1 mm (control/stop_plan.py)
    assert h.max() > -0.01  # it did come to its inflated shelf
    assert res.summary["min_obstacle_clearance_m"] >= 0.0 and res.summary["obstacle_collisions"] == 0
    assert res.summary["stop_plan_steps"] > 0 and np.count_nonzero(tr["stop_step"]) == res.summary["stop_plan_steps"]
