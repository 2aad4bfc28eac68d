"""Which neighbours enter the QP: the robust cooperative test (Definition 2) and its safe use.

Definition 2, in the corrected form (it reduces to (4) at eps = 0): neighbour j is
robustly cooperative to i when the current motion already makes the robust barrier
decrease fast enough,

    d/dt h~_ij = -2 (x_i - x^_j)^T (v_i - v^_j)  <=  alpha_c(-h~_ij),   alpha_c(y) = k_c y.

The test uses velocities that exist before the QP is solved, so it is a prediction; in
discrete time both agents of a pair can drop each other in the same step and then
over-react.  The safe policy (the default, ``"noncooperative"``) therefore drops a
cooperative neighbour only beyond the guard

    D_guard = D_ij + 2 eps + k_g (s_i + s_j) dt

(``D_ij`` the robust reach d_s + eps + offsets, ``s`` the largest speeds).  The estimate
is off by at most eps, so a dropped neighbour is truly farther than D_ij + eps + the
largest closure in one control period: at the next step, if it is still (or again)
a constraint, the pair starts farther apart than d_s + 2 eps, which is Theorem 2's
feasibility precondition.  Inside the guard every neighbour is a constraint.

The tests are compiled (numba: a kernel per pair, or ufuncs) so that the pair kernels share them
(:mod:`.pair_kernel`); the same operations as the numpy code they replaced, in the same order.
"""

from __future__ import annotations

import numpy as np
from numba import njit, vectorize

from ..options import NEIGHBOR_POLICIES
from .kernel_args import float_vector

POLICY_NONCOOPERATIVE = 0  # safe dropping (guard), the default
POLICY_PLAIN = 1  # the paper's plain test (not safe in discrete time: module doc)
POLICY_ALL = 2  # every neighbour is a constraint
POLICY_CODES = dict(zip(NEIGHBOR_POLICIES, (POLICY_NONCOOPERATIVE, POLICY_PLAIN, POLICY_ALL)))  # name -> code


def robustly_cooperative(
    x_i: np.ndarray, v_i: np.ndarray, x_hat_j: np.ndarray, v_hat_j: np.ndarray, reach: np.ndarray, gain: np.ndarray
) -> np.ndarray:
    """(P,) bool: Definition 2 holds for each pair (i observes j)."""
    x_i, v_i, x_hat_j, v_hat_j = (np.asarray(a, dtype=float).reshape(-1, 2) for a in (x_i, v_i, x_hat_j, v_hat_j))
    n = x_i.shape[0]
    return _cooperative(x_i, v_i, x_hat_j, v_hat_j, float_vector(reach, n), float_vector(gain, n))


@njit(cache=True)
def _cooperative(x_i, v_i, x_hat_j, v_hat_j, reach, gain):
    out = np.empty(x_i.shape[0], dtype=np.bool_)
    for p in range(x_i.shape[0]):
        rx, ry = x_i[p, 0] - x_hat_j[p, 0], x_i[p, 1] - x_hat_j[p, 1]
        out[p] = cooperative_one(rx, ry, v_i[p, 0] - v_hat_j[p, 0], v_i[p, 1] - v_hat_j[p, 1], reach[p], gain[p])
    return out


@njit(cache=True)
def cooperative_one(rx, ry, dvx, dvy, reach, gain):
    """Definition 2 for one pair: r = x_i - x^_j, dv = v_i - v^_j (the formula's only copy)."""
    h = reach * reach - (rx * rx + ry * ry)
    hdot = -2.0 * (rx * dvx + ry * dvy)
    return hdot <= gain * (-h)


@vectorize(cache=True)
def guard_distance(reach, eps, speed_i, speed_j, dt, factor):  # (P,) arrays and dt -> (P,)
    """(P,) estimated distance beyond which a cooperative neighbour may be dropped safely (a compiled ufunc)."""
    return reach + 2.0 * eps + factor * (speed_i + speed_j) * dt


@vectorize(cache=True)
def constrained_mask(policy, cooperative_test, est_distance, guard, neighbour_flag_cooperative):
    """(P,) bool: which pairs enter agent i's QP as rows (11e) (a compiled ufunc).

    ``policy`` is the observer's policy code per pair; ``neighbour_flag_cooperative`` is
    the scene flag of the observed agent (``cooperative = false`` is never dropped).
    """
    drop_plain = cooperative_test and neighbour_flag_cooperative
    if policy == POLICY_ALL:
        return True
    if policy == POLICY_PLAIN:
        return not drop_plain
    return not (drop_plain and est_distance > guard)
