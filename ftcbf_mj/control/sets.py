"""Goal set, safe sets and the robust pairwise barrier: values and gradients.

Conventions of the paper: a set is ``{h <= 0}``; every function here is
vectorised over agents (leading axis N or pairs P) and works in metres.

* goal set      h_G(x) = ||x - g||^2 - r^2 = V(x), the fixed-time CLF       [m^2]
* ellipse       h_S(x) = (x - c)^T Q (x - c) - 1, Q = R diag(1/a^2, 1/b^2) R^T  [-]
* box face      h(x) = x_k - hi_k  or  lo_k - x_k                            [m]
* robust pair   h~_ij = D_ij^2 - ||x_i - x^_j||^2, D_ij = d_s + eps (+ offsets) [m^2]
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..errors import SceneError


@dataclass(frozen=True)
class FixedTimeGains:
    """Gains of the fixed-time CLF row (11c): a_1 = a_2 = mu pi / (2 T), g_1 = 1 + 1/mu, g_2 = 1 - 1/mu."""

    a1: np.ndarray
    a2: np.ndarray
    g1: np.ndarray
    g2: np.ndarray


def fixed_time_gains(fixed_time: np.ndarray | float, mu: np.ndarray | float) -> FixedTimeGains:
    """Gains from the user's fixed time T (s) and mu > 1 (Garg, Arabi, Panagou 2019, Thm. 6)."""
    T = np.asarray(fixed_time, dtype=float)
    mu = np.asarray(mu, dtype=float)
    if np.any(T <= 0) or np.any(mu <= 1):
        raise SceneError("", "", "fixed_time must be > 0 and mu > 1")
    a = mu * np.pi / (2.0 * T)
    return FixedTimeGains(a1=a, a2=a.copy(), g1=1.0 + 1.0 / mu, g2=1.0 - 1.0 / mu)


def fixed_time_decay(V: np.ndarray, gains: FixedTimeGains) -> np.ndarray:
    """a_1 max(0,V)^g_1 + a_2 max(0,V)^g_2: the decrease the CLF row asks for."""
    Vp = np.maximum(V, 0.0)
    return gains.a1 * Vp**gains.g1 + gains.a2 * Vp**gains.g2


def goal_value(x: np.ndarray, goal: np.ndarray, radius: np.ndarray) -> np.ndarray:
    """V = h_G = ||x - g||^2 - r^2, (N,)."""
    d = x - goal
    return np.sum(d * d, axis=-1) - np.asarray(radius) ** 2


def goal_gradient(x: np.ndarray, goal: np.ndarray) -> np.ndarray:
    """dV/dx = 2 (x - g), (N, 2)."""
    return 2.0 * (x - goal)


def ellipse_matrix(semi_axes: np.ndarray, angle: np.ndarray) -> np.ndarray:
    """Q = R(phi) diag(1/a^2, 1/b^2) R(phi)^T, (N, 2, 2)."""
    semi_axes = np.atleast_2d(semi_axes)
    angle = np.atleast_1d(angle)
    c, s = np.cos(angle), np.sin(angle)
    R = np.stack([np.stack([c, -s], -1), np.stack([s, c], -1)], -2)  # (N,2,2)
    D = np.zeros_like(R)
    D[:, 0, 0] = 1.0 / semi_axes[:, 0] ** 2
    D[:, 1, 1] = 1.0 / semi_axes[:, 1] ** 2
    return R @ D @ np.swapaxes(R, -1, -2)


def ellipse_value(x: np.ndarray, center: np.ndarray, Q: np.ndarray) -> np.ndarray:
    """h_S = (x-c)^T Q (x-c) - 1, (N,)."""
    d = x - center
    return np.einsum("ni,nij,nj->n", d, Q, d) - 1.0


def ellipse_gradient(x: np.ndarray, center: np.ndarray, Q: np.ndarray) -> np.ndarray:
    """dh_S/dx = 2 Q (x - c), (N, 2)."""
    return 2.0 * np.einsum("nij,nj->ni", Q, x - center)


def box_values(x: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """The four face barriers [x - hi_x, y - hi_y, lo_x - x, lo_y - y], (N, 4)."""
    return np.concatenate([x - hi, lo - x], axis=-1)


BOX_GRADIENTS = np.array([[1.0, 0.0], [0.0, 1.0], [-1.0, 0.0], [0.0, -1.0]])  # (4, 2), constant


def pair_value(x_i: np.ndarray, x_hat_j: np.ndarray, reach: np.ndarray) -> np.ndarray:
    """h~_ij = D^2 - ||x_i - x^_j||^2 for each pair, (P,)."""
    r = x_i - x_hat_j
    return np.asarray(reach) ** 2 - np.sum(r * r, axis=-1)


def pair_gradient(x_i: np.ndarray, x_hat_j: np.ndarray) -> np.ndarray:
    """dh~_ij/dx_i = -2 (x_i - x^_j), (P, 2)."""
    return -2.0 * (x_i - x_hat_j)
