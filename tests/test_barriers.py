"""control/barriers.py: every ready-made barrier's gradient against finite differences, its zero set,
and the row it becomes in the QP."""

from __future__ import annotations

import numpy as np
import pytest

from ftcbf_mj.control import FleetController
from ftcbf_mj.control.barriers import circle_obstacle, halfplane
from ftcbf_mj.control.solvers.problem import ROW_USER
from ftcbf_mj.errors import SceneError
from ftcbf_mj.inputs import fleet_params
from ftcbf_mj.scene import load_scene
from ftcbf_mj.sensing import Observations

RNG = np.random.default_rng(2020)


def _fd(f, x, h=1e-6):
    """Central differences of a vectorised scalar function, row by row."""
    g = np.zeros_like(x)
    for d in range(2):
        e = np.zeros(2)
        e[d] = h
        g[:, d] = (f(x + e) - f(x - e)) / (2 * h)
    return g


BARRIERS = [
    circle_obstacle("rock", center=[1.5, -2.0], radius=0.7),
    circle_obstacle("far", center=[-40.0, 25.0], radius=3.0),
    halfplane("wall", normal=[0.0, 1.0], offset=2.0),
    halfplane("slanted", normal=[3.0, -4.0], offset=-1.5),  # not unit: the barrier normalises it
]


@pytest.mark.parametrize("barrier", BARRIERS, ids=lambda b: b.name)
def test_gradient_matches_finite_differences(barrier):
    x = RNG.normal(size=(50, 2)) * 6.0
    g = np.asarray(barrier.gradient(x), float)
    assert g.shape == (50, 2)
    np.testing.assert_allclose(g, _fd(barrier.value, x), rtol=1e-6, atol=1e-6)
    # one point at a time (the controller calls it on the agents it applies to)
    np.testing.assert_allclose(np.asarray(barrier.gradient(x[:1])).reshape(2), g[0])


def test_zero_sets_are_the_shapes_they_name():
    rock, wall, slanted = BARRIERS[0], BARRIERS[2], BARRIERS[3]
    phi = np.linspace(0, 2 * np.pi, 17)
    rim = np.array([1.5, -2.0]) + 0.7 * np.stack([np.cos(phi), np.sin(phi)], axis=1)
    np.testing.assert_allclose(rock.value(rim), 0.0, atol=1e-12)
    assert rock.value(np.array([[1.5, -2.0]]))[0] > 0 and rock.value(np.array([[5.0, 5.0]]))[0] < 0  # outside is safe
    assert wall.value(np.array([[7.0, 2.0]]))[0] == pytest.approx(0.0)
    assert wall.value(np.array([[0.0, 1.0]]))[0] < 0 < wall.value(np.array([[0.0, 3.0]]))[0]
    # 3x - 4y <= -1.5, scaled by |n| = 5: the value is the signed distance
    p = np.array([[0.5, 0.0]])
    assert slanted.value(p)[0] == pytest.approx((3 * 0.5 + 1.5) / 5.0)


def test_bad_arguments_are_scene_errors():
    with pytest.raises(SceneError, match="radius > 0"):
        circle_obstacle("x", center=[0, 0], radius=0.0)
    with pytest.raises(SceneError, match="non-zero"):
        halfplane("x", normal=[0, 0], offset=1.0)


def test_a_barrier_is_the_row_grad_h_v_plus_h_delta_le_0():
    sc = load_scene({"duration": 1.0, "agents": [{"start": [0.0, 0.0], "goal": [4.0, 0.0]},
                                                 {"start": [0.0, 3.0], "goal": [4.0, 3.0]}]})
    rock = circle_obstacle("rock", center=[2.0, 0.3], radius=0.5, agents=[0])
    p = fleet_params(sc, barriers=[rock])
    x = np.array([[1.0, 0.0], [0.0, 3.0]])
    obs = Observations(own_position=x, own_velocity=np.zeros((2, 2)), own_heading=np.zeros(2),
                       pair_i=np.zeros(0, np.int64), pair_j=np.zeros(0, np.int64), est_position=np.zeros((0, 2)),
                       est_velocity=np.zeros((0, 2)))
    qp, _ = FleetController(p).assemble(obs)
    k = p.barrier_base
    assert qp.kind[0, k] == ROW_USER and qp.active[0, k] and not qp.active[1, k]  # agent 0 only
    d = x[0] - np.array([2.0, 0.3])
    np.testing.assert_allclose(qp.A[0, k], -2.0 * d)  # grad h of h = r^2 - |x - c|^2
    assert qp.c[0, k] == pytest.approx(0.25 - d @ d) and qp.b[0, k] == 0.0
    assert qp.slack_lo[0, k] == 0.0 and qp.slack_hi[0, k] == pytest.approx(0.5 / sc.control_dt)
