"""Local, noisy sensing: who is inside R_s, and bounded-error estimates of them.

This module is the only place that turns the world's true state into what the
controllers receive.  An :class:`Observations` holds each agent's own state and,
per observed pair (i sees j), the *estimates* x^_j and (dx_j/dt)^ -- never the
true state of another agent.  Error models (Assumption 2, ||x_j - x^_j|| <= eps):

* ``uniform``: the error is uniform in the eps-disc, drawn afresh per pair and step;
* ``worst_case``: the error has length eps and points from j toward the observer i,
  so every neighbour looks eps closer than it is.

Velocity estimates: the sensor low-pass filters each agent's realised velocity (time
constant ``velocity_filter``; raw last-step velocities made interacting agents
chatter in the prototype) and adds an error uniform in the disc of radius
``velocity_error`` (the paper gives no bound; this is ours, a parameter).  It also
reports the latest unfiltered velocity (same error sample): a filter lags a neighbour
that accelerates (by about a * tau), and the controller's pair rows can be asked to
hold for both (``neighbor_velocity = "worst"``).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

MODEL_UNIFORM = 0
MODEL_WORST_CASE = 1
MODEL_CODES = {"uniform": MODEL_UNIFORM, "worst_case": MODEL_WORST_CASE}


@dataclass
class Observations:
    """Everything the fleet's controllers may read in one control step."""

    own_position: np.ndarray  # (N, 2) own controlled point (exact: an agent knows itself)
    own_velocity: np.ndarray  # (N, 2) own filtered velocity
    own_heading: np.ndarray  # (N,)
    pair_i: np.ndarray  # (P,) observer
    pair_j: np.ndarray  # (P,) observed neighbour (its identity is known)
    est_position: np.ndarray  # (P, 2) x^_j as seen by i
    est_velocity: np.ndarray  # (P, 2) (dx_j/dt)^ as seen by i (low-pass filtered)
    est_velocity_recent: np.ndarray | None = None  # (P, 2) the latest unfiltered velocity, same error

    @property
    def n_agents(self) -> int:
        return int(self.own_position.shape[0])


def disc_samples(rng: np.random.Generator, n: int, radius: np.ndarray) -> np.ndarray:
    """(n, 2) points uniform in discs of the given radii."""
    rho = np.sqrt(rng.random(n)) * radius
    phi = rng.random(n) * 2.0 * np.pi
    return np.stack([rho * np.cos(phi), rho * np.sin(phi)], axis=1)


def neighbour_pairs(points: np.ndarray, sensing_radius: np.ndarray) -> np.ndarray:
    """(P, 2) directed pairs (i, j), j inside i's sensing radius; O(N log N) with a k-d tree."""
    n = points.shape[0]
    if n < 2:
        return np.zeros((0, 2), dtype=np.int64)
    r_max = float(np.max(sensing_radius))
    und = cKDTree(points).query_pairs(r_max, output_type="ndarray")
    if und.size == 0:
        return np.zeros((0, 2), dtype=np.int64)
    both = np.concatenate([und, und[:, ::-1]], axis=0)
    d2 = np.sum((points[both[:, 0]] - points[both[:, 1]]) ** 2, axis=1)
    keep = d2 <= sensing_radius[both[:, 0]] ** 2
    both = both[keep]
    order = np.lexsort((both[:, 1], both[:, 0]))
    return both[order]


class Sensor:
    """Turns true controlled-point states into :class:`Observations` with bounded errors."""

    def __init__(
        self,
        sensing_radius: np.ndarray,
        measurement_error: np.ndarray,
        velocity_error: np.ndarray,
        model: np.ndarray,
        velocity_filter: np.ndarray,
        control_dt: float,
        rng: np.random.Generator,
    ):
        self.sensing_radius = np.asarray(sensing_radius, dtype=float)
        self.eps = np.asarray(measurement_error, dtype=float)
        self.vel_err = np.asarray(velocity_error, dtype=float)
        self.model = np.asarray(model)
        tau = np.asarray(velocity_filter, dtype=float)
        self.alpha = control_dt / (tau + control_dt)  # (N,) low-pass weight per observed agent
        self.rng = rng
        self._v_filtered: np.ndarray | None = None

    def filter_velocity(self, velocity: np.ndarray) -> np.ndarray:
        """Update and return the low-pass filtered velocity of every agent."""
        if self._v_filtered is None:
            self._v_filtered = velocity.copy()
        else:
            self._v_filtered += self.alpha[:, None] * (velocity - self._v_filtered)
        return self._v_filtered

    def observe(
        self,
        points: np.ndarray,
        velocities: np.ndarray,
        headings: np.ndarray,
        pairs: np.ndarray | None = None,
    ) -> Observations:
        """Observations of one step from the true points (N,2), their velocities and headings."""
        v_f = self.filter_velocity(velocities)
        if pairs is None:
            pairs = neighbour_pairs(points, self.sensing_radius)
        i, j = pairs[:, 0], pairs[:, 1]
        p = len(i)
        eps = self.eps[i]
        err = disc_samples(self.rng, p, eps)
        worst = self.model[i] == MODEL_WORST_CASE
        if np.any(worst):
            r = points[i[worst]] - points[j[worst]]
            dist = np.maximum(np.linalg.norm(r, axis=1, keepdims=True), 1e-12)
            err[worst] = eps[worst, None] * r / dist
        est_pos = points[j] + err
        v_err = disc_samples(self.rng, p, self.vel_err[i])
        est_vel = v_f[j] + v_err
        return Observations(
            own_position=points.copy(),
            own_velocity=v_f.copy(),
            own_heading=headings.copy(),
            pair_i=i.copy(),
            pair_j=j.copy(),
            est_position=est_pos,
            est_velocity=est_vel,
            est_velocity_recent=velocities[j] + v_err,
        )
