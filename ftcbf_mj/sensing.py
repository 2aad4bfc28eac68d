"""Local, noisy sensing: who is inside R_s, and bounded-error estimates of them.

This module is the only place that turns the world's true state into what the
controllers receive.  An :class:`Observations` holds each agent's own state and,
per observed pair (i sees j), the *estimates* x^_j and (dx_j/dt)^ -- never the
true state of another agent.  Error models (Assumption 2, ||x_j - x^_j|| <= eps; the
observer's model, ``options.ESTIMATE_MODELS``, codes are the indices):

* ``uniform``: the error is uniform in the eps-disc, drawn afresh per pair and step;
* ``worst_case``: the error has length eps and points from j toward the observer i,
  so every neighbour looks eps closer than it is;
* ``correlated``: per ordered pair, the error e = eps w drifts: w is a Brownian motion in
  the unit disc, reflected at its rim (|w| <= 1 always), with diffusion coefficient
  1 / (j'_11^2 tau), tau = ``correlation_time`` and j'_11 = 1.8412 the first zero of J_1'.
  Its stationary law is uniform in the disc (the ``uniform`` model's marginal), and the
  slowest decaying mode of the reflected walk carrying the coordinates, J_1(j'_11 |w|)
  cos(angle), decays as exp(-t / tau).  A pair seen for the first time (or again after
  more than 5 tau) starts from the ``uniform`` draw;
* ``dropout``: errors as ``uniform``, but each sensed pair starts a dropout with probability
  ``dropout_probability`` per control period; a dropout lasts a geometric number of periods
  with mean max(1, ``dropout_duration`` / dt), during which the pair is absent from the
  observations (the observer does not see that neighbour), whether or not it stays in R_s.

The ``uniform`` and ``worst_case`` draws come from the sensor's generator in the same order
as before the new models existed; the ``correlated`` and ``dropout`` models draw from a
second generator spawned from it on first use, so they never shift the other pairs' errors.

Velocity estimates: the sensor low-pass filters each agent's realised velocity (time
constant ``velocity_filter``; raw last-step velocities made interacting agents
chatter in the prototype) and adds an error uniform in the disc of radius
``velocity_error`` (the paper gives no bound; this is ours, a parameter), i.i.d. under
every model.  It also reports the latest unfiltered velocity (same error sample): a
filter lags a neighbour that accelerates (by about a * tau), and the controller's pair
rows can be asked to hold for both (``neighbor_velocity = "worst"``).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .errors import SceneError
from .options import ESTIMATE_MODELS
from .pairstate import PairTable, pair_keys
from .proximity import directed_pairs

MODEL_CODES = {name: code for code, name in enumerate(ESTIMATE_MODELS)}
MODEL_UNIFORM = MODEL_CODES["uniform"]
MODEL_WORST_CASE = MODEL_CODES["worst_case"]
MODEL_CORRELATED = MODEL_CODES["correlated"]
MODEL_DROPOUT = MODEL_CODES["dropout"]

J1_PRIME_ZERO = 1.8411837813406593  # first positive zero of J_1': the unit disc's first Neumann mode
CORRELATION_MEMORY = 5.0  # correlation times after which a pair's drifting error is forgotten
DEFAULT_CORRELATION_TIME = 0.5  # s
DEFAULT_DROPOUT_PROBABILITY = 0.01  # per control period and sensed pair
DEFAULT_DROPOUT_DURATION = 0.1  # s, mean length of a dropout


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
    """(P, 2) directed pairs (i, j), j inside i's sensing radius, sorted by (i, j); O(N) at fixed
    density (:func:`ftcbf_mj.proximity.directed_pairs`)."""
    return directed_pairs(points, sensing_radius)


def _per_agent(value, default: float, n: int, key: str, lo: float, hi: float, lo_open: bool) -> np.ndarray:
    """(n,) float array of a per-agent sensor parameter, checked to lie in its interval."""
    arr = np.broadcast_to(np.asarray(default if value is None else value, dtype=float), (n,)).copy()
    bad = ~np.isfinite(arr) | (arr <= lo if lo_open else arr < lo) | (arr > hi)
    if bad.any():
        k = int(np.flatnonzero(bad)[0])
        low = f"> {lo:g}" if lo_open else f">= {lo:g}"
        raise SceneError("<api>", key, f"must be finite, {low} and <= {hi:g}; agent {k} has {arr[k]!r}")
    return arr


def reflect_in_unit_disc(w: np.ndarray) -> np.ndarray:
    """(P, 2) points folded radially into the unit disc: |w| -> 1 - |(|w| mod 2) - 1|."""
    rho = np.sqrt(np.sum(w * w, axis=1))
    f = np.mod(rho, 2.0)
    folded = np.minimum(np.where(f > 1.0, 2.0 - f, f), 1.0)
    scale = np.where(rho > 1.0, folded / np.maximum(rho, 1e-300), 1.0)
    return w * scale[:, None]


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
        correlation_time: np.ndarray | float | None = None,
        dropout_probability: np.ndarray | float | None = None,
        dropout_duration: np.ndarray | float | None = None,
    ):
        """Per-observer (N,) parameters; the last three belong to the ``correlated`` and ``dropout``
        models (module doc) and default to ``DEFAULT_CORRELATION_TIME``, ``DEFAULT_DROPOUT_*``."""
        self.sensing_radius = np.asarray(sensing_radius, dtype=float)
        self.eps = np.asarray(measurement_error, dtype=float)
        self.vel_err = np.asarray(velocity_error, dtype=float)
        self.model = np.asarray(model)
        tau = np.asarray(velocity_filter, dtype=float)
        self.alpha = control_dt / (tau + control_dt)  # (N,) low-pass weight per observed agent
        self.rng = rng
        self.dt = float(control_dt)
        n = self.eps.shape[0]
        self.correlation_time = _per_agent(correlation_time, DEFAULT_CORRELATION_TIME, n, "correlation_time",
                                           0.0, np.inf, True)
        self.dropout_probability = _per_agent(dropout_probability, DEFAULT_DROPOUT_PROBABILITY, n,
                                              "dropout_probability", 0.0, 1.0, False)
        self.dropout_duration = _per_agent(dropout_duration, DEFAULT_DROPOUT_DURATION, n, "dropout_duration",
                                           0.0, np.inf, True)
        self.time = 0.0  # s, time of the latest observe() (the first one is at 0)
        self._calls = 0
        self._v_filtered: np.ndarray | None = None
        self._aux: np.random.Generator | None = None  # the new models' generator (spawned on first use)
        self._drift = PairTable({"w": (2,), "t": ()})  # correlated: unit-disc error per pair
        self._dropped = PairTable({"until": ()})  # dropout: hidden while time < until
        self.dropped_pair_steps = 0  # pair-steps the dropout model hid

    def _aux_rng(self) -> np.random.Generator:
        if self._aux is None:
            self._aux = self.rng.spawn(1)[0]
        return self._aux

    def filter_velocity(self, velocity: np.ndarray) -> np.ndarray:
        """Update and return the low-pass filtered velocity of every agent."""
        if self._v_filtered is None:
            self._v_filtered = velocity.copy()
        else:
            self._v_filtered += self.alpha[:, None] * (velocity - self._v_filtered)
        return self._v_filtered

    def _correlated_errors(self, i: np.ndarray, j: np.ndarray, fresh: np.ndarray, eps: np.ndarray) -> np.ndarray:
        """(M, 2) drifting errors of the pairs (i, j) whose observer uses the correlated model;
        ``fresh`` (M, 2) are their uniform draws, the start of a pair without a (recent) state."""
        keys = pair_keys(i, j)
        hit, row = self._drift.match(keys)
        matched = hit.copy()
        old = self._drift.gather(row)
        age = self.time - old["t"]
        tau = self.correlation_time[i]
        hit &= age <= CORRELATION_MEMORY * tau
        safe_eps = np.where(eps > 0, eps, 1.0)
        w = np.where((eps > 0)[:, None], fresh / safe_eps[:, None], 0.0)
        if hit.any():
            step = np.sqrt(2.0 * age[hit] / (J1_PRIME_ZERO ** 2 * tau[hit]))
            xi = self._aux_rng().standard_normal((int(hit.sum()), 2))
            w[hit] = reflect_in_unit_disc(old["w"][:, hit].T + step[:, None] * xi)
        keep = self.time - self._drift["t"] <= CORRELATION_MEMORY * self.correlation_time[self._drift.keys >> 32]
        self._drift.store(keys, {"w": w.T, "t": np.full(keys.size, self.time)}, keep, replaced=row[matched])
        return eps[:, None] * w

    def _dropout_hidden(self, i: np.ndarray, j: np.ndarray) -> np.ndarray:
        """(M,) bool: which of the sensed pairs (i, j) of dropout-model observers are hidden now."""
        keys = pair_keys(i, j)
        hit, row = self._dropped.match(keys)
        until = np.where(hit, self._dropped.gather(row)["until"], -np.inf)
        hidden = until > self.time
        aux = self._aux_rng()
        start = ~hidden & (aux.random(keys.size) < self.dropout_probability[i])
        if start.any():
            mean = np.maximum(1.0, self.dropout_duration[i[start]] / self.dt)
            length = aux.geometric(1.0 / mean)
            until[start] = self.time + (length - 0.5) * self.dt  # hidden at this and length - 1 more periods
            hidden |= start
        self._dropped.store(keys[hidden], {"until": until[hidden]}, self._dropped["until"] > self.time)
        return hidden

    def observe(
        self,
        points: np.ndarray,
        velocities: np.ndarray,
        headings: np.ndarray,
        pairs: np.ndarray | None = None,
    ) -> Observations:
        """Observations of one step from the true points (N,2), their velocities and headings."""
        if self._calls:
            self.time += self.dt
        self._calls += 1
        v_f = self.filter_velocity(velocities)
        if pairs is None:
            pairs = neighbour_pairs(points, self.sensing_radius)
        i, j = pairs[:, 0], pairs[:, 1]
        p = len(i)
        if p == 0:  # nothing sensed: no draw (an empty draw leaves the generators as they are), no estimate
            none = np.zeros((0, 2))
            return Observations(own_position=points.copy(), own_velocity=v_f.copy(), own_heading=headings.copy(),
                                pair_i=i.copy(), pair_j=j.copy(), est_position=none, est_velocity=none.copy(),
                                est_velocity_recent=none.copy())
        eps = self.eps[i]
        err = disc_samples(self.rng, p, eps)
        model = self.model[i]
        worst = model == MODEL_WORST_CASE
        if worst.any():
            r = points[i[worst]] - points[j[worst]]
            dist = np.maximum(np.linalg.norm(r, axis=1, keepdims=True), 1e-12)
            err[worst] = eps[worst, None] * r / dist
        corr = model == MODEL_CORRELATED
        if corr.any():
            err[corr] = self._correlated_errors(i[corr], j[corr], err[corr], eps[corr])
        est_pos = points[j] + err
        v_err = disc_samples(self.rng, p, self.vel_err[i])
        est_vel = v_f[j] + v_err
        est_rec = velocities[j] + v_err
        drop = model == MODEL_DROPOUT
        if drop.any():
            hidden = np.zeros(p, dtype=bool)
            hidden[drop] = self._dropout_hidden(i[drop], j[drop])
            self.dropped_pair_steps += int(np.count_nonzero(hidden))
            seen = ~hidden
            i, j, est_pos, est_vel, est_rec = i[seen], j[seen], est_pos[seen], est_vel[seen], est_rec[seen]
        return Observations(
            own_position=points.copy(),
            own_velocity=v_f.copy(),
            own_heading=headings.copy(),
            pair_i=i.copy(),
            pair_j=j.copy(),
            est_position=est_pos,
            est_velocity=est_vel,
            est_velocity_recent=est_rec,
        )
