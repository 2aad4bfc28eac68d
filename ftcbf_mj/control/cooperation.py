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
"""

from __future__ import annotations

import numpy as np

from ..options import NEIGHBOR_POLICIES

POLICY_NONCOOPERATIVE = 0  # safe dropping (guard), the default
POLICY_PLAIN = 1  # the paper's plain test (not safe in discrete time: module doc)
POLICY_ALL = 2  # every neighbour is a constraint
POLICY_CODES = dict(zip(NEIGHBOR_POLICIES, (POLICY_NONCOOPERATIVE, POLICY_PLAIN, POLICY_ALL)))  # name -> code


def robustly_cooperative(
    x_i: np.ndarray, v_i: np.ndarray, x_hat_j: np.ndarray, v_hat_j: np.ndarray, reach: np.ndarray, gain: np.ndarray
) -> np.ndarray:
    """(P,) bool: Definition 2 holds for each pair (i observes j)."""
    r = x_i - x_hat_j
    h = np.asarray(reach) ** 2 - np.sum(r * r, axis=-1)
    hdot = -2.0 * np.sum(r * (v_i - v_hat_j), axis=-1)
    return hdot <= gain * (-h)


def guard_distance(
    reach: np.ndarray, eps: np.ndarray, speed_i: np.ndarray, speed_j: np.ndarray, dt: float, factor: np.ndarray
) -> np.ndarray:
    """(P,) estimated distance beyond which a cooperative neighbour may be dropped safely."""
    return reach + 2.0 * eps + factor * (speed_i + speed_j) * dt


def constrained_mask(
    policy: np.ndarray,
    cooperative_test: np.ndarray,
    est_distance: np.ndarray,
    guard: np.ndarray,
    neighbour_flag_cooperative: np.ndarray,
) -> np.ndarray:
    """(P,) bool: which pairs enter agent i's QP as rows (11e).

    ``policy`` is the observer's policy code per pair; ``neighbour_flag_cooperative`` is
    the scene flag of the observed agent (``cooperative = false`` is never dropped).
    """
    drop_plain = cooperative_test & neighbour_flag_cooperative
    drop_safe = drop_plain & (est_distance > guard)
    return np.where(
        policy == POLICY_ALL,
        True,
        np.where(policy == POLICY_PLAIN, ~drop_plain, ~drop_safe),
    )
