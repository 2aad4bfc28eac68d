"""The pair rows on set-membership estimates (control/controller.py ``estimate``, pair_rows.py).

Independent check: the truth is known here, so the rows' promise is checked against the true
neighbour position, not against the set the rows were built from.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from ftcbf_mj.control import FleetController
from ftcbf_mj.control.solvers.problem import ROW_PAIR
from ftcbf_mj.inputs import fleet_params
from ftcbf_mj.errors import SceneError
from ftcbf_mj.sensing import Observations, disc_samples
from scene_texts import two_agent_scene


def _obs(x, est):
    return Observations(own_position=x, own_velocity=np.zeros((2, 2)), own_heading=np.zeros(2),
                        pair_i=np.array([0, 1]), pair_j=np.array([1, 0]), est_position=est,
                        est_velocity=np.zeros((2, 2)))


def test_set_membership_is_the_default_and_raw_builds_no_estimator():
    p = fleet_params(two_agent_scene())
    assert p.set_membership.all()
    assert FleetController(p).estimator is not None
    p = fleet_params(two_agent_scene(estimator="raw"))
    assert not p.set_membership.any()
    assert FleetController(p).estimator is None


def test_unknown_estimator_is_a_scene_error():
    with pytest.raises(SceneError, match="estimator"):
        two_agent_scene(estimator="kalman")


@pytest.mark.filterwarnings("ignore::ftcbf_mj.scene.SceneWarning")
@pytest.mark.parametrize("seed", range(5))
def test_cone_rows_on_the_set_hold_for_the_true_neighbour(seed):
    """Neighbour 1 (which does not avoid) stands still inside agent 0's reach; every period agent 0 receives a fresh
    uniform estimate in the eps-disc.  After a few periods the set is smaller than eps, and any
    velocity that meets both cone rows' hard parts must not close the TRUE distance (the
    neighbour's true velocity is 0 = its estimate, eps_v = 0)."""
    rng = np.random.default_rng(seed)
    sc = two_agent_scene(estimator="set_membership", measurement_error=0.2, input_limit=1.0)  # slow: sets shrink
    sc = dataclasses.replace(sc, agents=(sc.agents[0], dataclasses.replace(sc.agents[1], avoids_agents=False)))
    p = fleet_params(sc)
    ctrl = FleetController(p)
    x = np.array([[0.0, 0.0], [0.6, 0.05]])  # inside the reach D = 0.7 of a neighbour that does not avoid
    truth = x[[1, 0]]
    for _ in range(30):
        est = truth + disc_samples(rng, 2, p.measurement_error[[0, 1]])
        obs, radius = ctrl.estimate(_obs(x, est))
        qp, _ = ctrl.assemble(obs, radius)
    assert radius is not None and np.all(radius < p.measurement_error[[0, 1]])  # tighter than the raw disc
    # the set contains the truth (the estimator's guarantee, checked again here)
    assert np.all(np.linalg.norm(obs.est_position - truth, axis=1) <= radius + 1e-9)
    rows = np.flatnonzero(qp.active[0] & (qp.kind[0] == ROW_PAIR))
    assert rows.size == 2, "agent 0 should have its two cone rows"
    A, b, c, hi = qp.A[0, rows], qp.b[0, rows], qp.c[0, rows], qp.slack_hi[0, rows]
    b_hard = b - c * hi  # A v <= b + c s with c = -1 and s <= hi
    w = (x[0] - truth[0]) / np.linalg.norm(x[0] - truth[0])  # true direction from the neighbour
    v = rng.uniform(-3.0, 3.0, size=(20000, 2))
    ok = np.all(v @ A.T <= b_hard[None, :] + 1e-12, axis=1)
    assert ok.sum() > 100
    assert np.min(v[ok] @ w) >= -1e-9  # the true distance cannot shrink


def test_set_membership_rows_are_at_least_as_permissive_in_the_reach():
    """The centre is used, the reach keeps eps: with the same raw estimate the (11e) row of the
    set-membership controller is the raw row at the set's centre (first step: centre = estimate)."""
    x = np.array([[0.0, 0.0], [1.2, 0.0]])
    est = x[[1, 0]] + 0.05
    out = []
    for name in ("raw", "set_membership"):
        p = fleet_params(two_agent_scene(estimator=name))
        ctrl = FleetController(p)
        obs, radius = ctrl.estimate(_obs(x, est))
        out.append(ctrl.assemble(obs, radius)[0])
    np.testing.assert_allclose(out[0].A, out[1].A)
    np.testing.assert_allclose(out[0].b, out[1].b)
