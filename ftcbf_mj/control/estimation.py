"""Agent-side estimation of neighbours: the raw estimate, or set-membership estimation.

Every measurement of pair (i, j) at time t_k is z_k = x_j(t_k) + e_k with |e_k| <= eps_i (the
observer's sensor bound), and between t_{k-1} and t_k neighbour j moves at most
s_j (t_k - t_{k-1}) (s_j its top speed; t_k - t_{k-1} may span several periods after a
dropout).  So x_j(t_k) lies in

    X_k = D(z_k, eps) ∩ (X_{k-1} ⊕ D(0, s_j (t_k - t_{k-1}))),      X_0 = D(z_0, eps),

and, by induction, in every over-approximation of it built from sound set operations.
``SetMembershipEstimator`` keeps such an over-approximation per ordered pair: a template
polygon with ``sides`` normals (default 8), or a disc (``sides = 0``), see
:mod:`ftcbf_mj.control.membership`.  Output per pair: the centre c and radius r of a disc
that contains X_k (r <= eps always), to replace x^_j and eps in the pair rows.

Displacement (``displacement = True``, scene key ``estimate_displacement``, on by default).  The sensor's latest velocity estimate w_k
of j is j's displacement over the last control period dt divided by dt, within the observer's
velocity bound eps_v (:mod:`ftcbf_mj.sensing`: the loop's velocities are (x(t_k) - x(t_k - dt)) / dt),
so for a pair measured t_k - t_{k-1} >= dt after its previous measurement

    x_j(t_k) - x_j(t_{k-1}) ∈ {w_k dt} ⊕ D(0, eps_v dt + s_j (t_k - t_{k-1} - dt)),

and the recursion moves the old set by w_k dt before growing it by that radius instead of
s_j (t_k - t_{k-1}) (where the speed bound alone is not smaller).  The sets then shrink to a
small fraction of eps and move with the neighbour; the gap's propagation uses the same
displacement.

If X_k is empty, the measurement contradicts the bounds (the sensor's or the speed bound was
violated): the pair restarts from D(z_k, eps) and the reset is counted.

Velocity estimates (bound eps_v, neighbour acceleration bound a_j) use the same recursion
and shape, for the filtered and the latest velocity estimate separately (each increment of
the sensor's low-pass filter is a convex combination of velocity increments, so a_j bounds
both); without an acceleration bound or with eps_v = 0 they are the raw discs.

Robust gap.  ``gap`` is a lower bound on the true distance |x_i - x_j|:

    gap_k = max(|x_i - c_k| - r_k,  max_k (u_k . x_i - h_k),  gap_{k-1} - |x_i(t_k) - x_i(t_{k-1})| - s_j (t_k - t_{k-1}))

(the second term: the polygon's half-planes; the third: the triangle inequality; with the
displacement, gap_{k-1} - |x_i(t_k) - x_i(t_{k-1}) - w_k dt| - the growth radius).  Between
measurements it decreases by at most the two agents' possible displacements.
``effective_radius`` = clip(|x_i - c| - gap, 0, r) is the tightest radius the estimate supports in
place of eps in row (11e): (d_s' + r_eff)^2 - |x_i - c|^2 <= 0 implies gap >= d_s', hence
|x_i - x_j| >= d_s'.  The controller reads the centre c and the radius r only; the reachable floor
no longer spends the margin r_eff shows (control/reachability.py, docs/estimation.md).

Pair states are forgotten once s_j times the time since the pair's last measurement exceeds
``forget`` eps (the next measurement then starts afresh, which is always sound).

Registry: ``make_estimator(name, bounds)`` with ``name`` in ``options.ESTIMATORS``
("set_membership", "raw").  Compiled per step (the set geometry: :mod:`.membership`; the prior's growth
and the robust gap: :mod:`.estimation_kernel`), numpy around them, vectorised over the pairs of a step; inside, arrays
are component-major ((2, P) points, (K, P) template values), the outputs are (P, 2) like
:class:`~ftcbf_mj.sensing.Observations`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..errors import SceneError
from ..options import ESTIMATORS
from ..pairstate import PairTable, pair_keys
from ..sensing import Observations
from .estimation_kernel import position_posterior, position_prior, predict, robust_gap
from .kernel_args import float_vector
from .membership import Template, lens_disc, make_template, polygon_recursion, vertex_centre

__all__ = ["EstimateBounds", "PairEstimates", "RawEstimator", "SetMembershipEstimator", "make_estimator",
           "ESTIMATOR_CLASSES", "TOLERANCE", "disc_step", "polygon_step"]

TOLERANCE = 1e-12  # m per metre of coordinate magnitude: sets are inflated by this against rounding
DEFAULT_SIDES = 8
DEFAULT_FORGET = 4.0


@dataclass(frozen=True)
class EstimateBounds:
    """(N,) per-agent bounds the estimators rely on (the observer's sensor, the observed agent's motion)."""

    measurement_error: np.ndarray  # eps of each observer's position estimates, m
    velocity_error: np.ndarray  # eps_v of each observer's velocity estimates, m/s
    max_speed: np.ndarray  # top speed of each agent's controlled point, m/s (inf: unknown)
    max_accel: np.ndarray  # bound on each agent's |dv/dt|, m/s^2 (inf: none)


@dataclass
class PairEstimates:
    """What the pair rows of one step read, per observed pair (i sees j)."""

    pair_i: np.ndarray  # (P,)
    pair_j: np.ndarray  # (P,)
    position: np.ndarray  # (P, 2) c: centre of a disc containing x_j
    radius: np.ndarray  # (P,) r <= eps
    gap: np.ndarray  # (P,) lower bound on |x_i - x_j|
    effective_radius: np.ndarray  # (P,) clip(|x_i - c| - gap, 0, r): the radius for row (11e)
    velocity: np.ndarray  # (P, 2) filtered velocity estimate (centre)
    velocity_radius: np.ndarray  # (P,) <= eps_v
    velocity_recent: np.ndarray | None  # (P, 2) latest velocity estimate (centre)
    velocity_recent_radius: np.ndarray | None  # (P,)
    reset: np.ndarray  # (P,) bool: the position set was empty this step and restarted
    fresh: np.ndarray  # (P,) bool: no usable history (raw disc)


class RawEstimator:
    """Today's behaviour (the paper's): the raw estimate and its bound, no memory."""

    name = "raw"

    def __init__(self, bounds: EstimateBounds):
        self.bounds = bounds
        self.position_resets = 0
        self.velocity_resets = 0
        self.pair_steps = 0

    def update(self, obs: Observations, dt: float) -> PairEstimates:
        """The step's raw estimates as :class:`PairEstimates` (``dt`` unused)."""
        b = self.bounds
        pi, pj = obs.pair_i, obs.pair_j
        eps = b.measurement_error[pi]
        eps_v = b.velocity_error[pi]
        d = np.linalg.norm(obs.own_position[pi] - obs.est_position, axis=1)
        self.pair_steps += int(pi.size)
        rec = obs.est_velocity_recent
        return PairEstimates(
            pair_i=pi, pair_j=pj, position=obs.est_position, radius=eps, gap=d - eps, effective_radius=eps,
            velocity=obs.est_velocity, velocity_radius=eps_v, velocity_recent=rec,
            velocity_recent_radius=None if rec is None else eps_v,
            reset=np.zeros(pi.size, dtype=bool), fresh=np.ones(pi.size, dtype=bool))


def _tolerance(z: np.ndarray) -> np.ndarray:
    """(P,) absolute slack, z (2, P): TOLERANCE per metre of coordinate magnitude."""
    return TOLERANCE * (1.0 + np.maximum(np.abs(z[0]), np.abs(z[1])))


def disc_step(centre: np.ndarray, radius: np.ndarray, growth: np.ndarray, z: np.ndarray,
              eps: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """One recursion with a disc (component-major: centres (2, P)): the disc enclosing
    D(z, eps) ∩ D(c, r + growth); ``growth`` = inf for a pair without history gives D(z, eps).
    On an empty intersection the result is D(z, eps) and ``reset`` is True.
    Returns (centre, radius, reset)."""
    c, r, reset = lens_disc(centre, radius + growth + _tolerance(z), z, eps)
    return c, r, reset


def polygon_step(t: Template, h_prior: np.ndarray, growth: np.ndarray, z: np.ndarray,
                 eps: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """One recursion with a template polygon (state: its template values, (K, P)).

    h = tighten(min(h_prior + growth, template(D(z, eps)))) (``growth`` = inf: no history);
    the output disc encloses D(z, eps) ∩ (disc around the polygon's vertices); the new state is
    h ∩ template(output disc).  An empty polygon or lens restarts from D(z, eps) (``reset``).
    Compiled (:func:`.membership.polygon_recursion`).
    Returns (centre (2, P), radius, reset, new state (K, P))."""
    z = np.asarray(z, dtype=float)
    n = z.shape[1]
    return polygon_recursion(t, np.asarray(h_prior, dtype=float), float_vector(growth, n), z,
                             float_vector(eps, n), _tolerance(z))


class SetMembershipEstimator:
    """Set-membership position (and velocity) estimation per ordered pair (module doc)."""

    name = "set_membership"

    def __init__(self, bounds: EstimateBounds, sides: int = DEFAULT_SIDES, forget: float = DEFAULT_FORGET,
                 displacement: bool = False):
        """``sides``: template normals of every set (even, >= 4), or 0 for discs.
        ``forget``: a pair's state is dropped once its neighbour may have moved ``forget`` eps.
        ``displacement``: propagate the position sets by the latest velocity estimate (module doc,
        "Displacement"); False: by the speed bound alone (the construction before).
        Velocity sets are kept only if some observer has eps_v > 0 and some agent an
        acceleration bound (otherwise every velocity estimate is its raw disc)."""
        if sides != 0 and (sides < 4 or sides % 2):
            raise SceneError("<api>", "estimator sides", f"must be 0 (a disc) or an even number >= 4, got {sides}")
        if not forget > 0:
            raise SceneError("<api>", "estimator forget", f"must be > 0, got {forget}")
        self.bounds = bounds
        self.sides = int(sides)
        self.forget = float(forget)
        self.displacement = bool(displacement)
        self.template = make_template(sides) if sides else None
        self.track_velocity = bool(np.any(bounds.velocity_error > 0) and np.any(np.isfinite(bounds.max_accel)))
        self.quantities = ("p", "v", "w") if self.track_velocity else ("p",)  # position, filtered, latest velocity
        fields: dict[str, tuple[int, ...]] = {"t": (), "gap": (), "xi": (2,), "speed": (), "eps": ()}
        for q in self.quantities:
            fields.update({q + "c": (2,), q + "r": ()})
            if sides:
                fields[q + "h"] = (sides,)
        self.table = PairTable(fields)
        self.time = 0.0
        self._calls = 0
        self.position_resets = 0
        self.velocity_resets = 0
        self.pair_steps = 0

    def _track(self, q: str, old: dict, growth: np.ndarray, z: np.ndarray, bound: np.ndarray,
               values: dict) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray | None]:
        """One recursion of quantity ``q`` (component-major; ``growth`` inf where there is no
        history); puts its new state into ``values``.  Returns (centre (2, P), radius, reset,
        template values or None)."""
        if self.template is not None:
            c, r, reset, h = polygon_step(self.template, old[q + "h"], growth, z, bound)
            values[q + "h"] = h
        else:
            c, r, reset = disc_step(old[q + "c"], old[q + "r"], growth, z, bound)
            h = None
        values[q + "c"], values[q + "r"] = c, r
        return c, r, reset, h

    def update(self, obs: Observations, dt: float) -> PairEstimates:
        """Fold this step's measurements (taken ``dt`` after the previous call's) into the pair sets."""
        if self._calls:
            self.time += float(dt)
        self._calls += 1
        b, T = self.bounds, self.table
        pi, pj = obs.pair_i, obs.pair_j
        if not pi.size:  # no pair measured: only forget (the same as the general path on empty arrays)
            return self._forget_only(obs)
        keys = pair_keys(pi, pj)
        hit, row = T.match(keys)
        old = T.gather(row)
        age = self.time - old["t"]
        z = np.ascontiguousarray(np.asarray(obs.est_position, dtype=float).T)
        eps = b.measurement_error[pi]
        speed = b.max_speed[pj]
        xi = np.ascontiguousarray(obs.own_position[pi].T)
        values = {"t": np.full(pi.size, self.time), "xi": xi, "speed": speed, "eps": eps}
        displace = self.displacement and obs.est_velocity_recent is not None
        recent = np.asarray(obs.est_velocity_recent, dtype=float) if displace else np.zeros((0, 2))

        # position set, and the robust gap from the observer's exact own position
        t = self.template
        if t is not None:  # two compiled calls around the BLAS centre (.estimation_kernel)
            tol = _tolerance(z)
            growth, hist, shift, hm, h, empty, vx, vy = position_prior(
                hit, age, speed, b.velocity_error[pi], float(dt), displace, recent, old["pc"], old["ph"], t.normals,
                z, eps, tol, t.combo_a, t.combo_b, t.alpha, t.beta, t.inverse, t.next)
            c, r, reset, values["ph"], gap, r_eff = position_posterior(
                h, hm, empty, vx, vy, vertex_centre(h, t), z, eps, tol, t.normals, xi, old["xi"], shift, old["gap"],
                growth)
            values["pc"], values["pr"] = c, r
        else:
            none, no_normals = np.zeros((0, pi.size)), np.zeros((0, 2))  # discs: no template values
            growth, hist, shift = predict(hit, age, speed, b.velocity_error[pi], float(dt), displace, recent,
                                          old["pc"], none, no_normals)
            c, r, reset, _ = self._track("p", old, growth, z, eps, values)
            gap, r_eff = robust_gap(xi, c, r, none, no_normals, old["xi"], shift, old["gap"], growth, reset)
        values["gap"] = gap

        # velocity sets: only with an acceleration bound and eps_v > 0
        eps_v = b.velocity_error[pi]
        rec = obs.est_velocity_recent
        cv, rv = obs.est_velocity, eps_v
        cr, rr = rec, (None if rec is None else eps_v)
        if self.track_velocity:
            with np.errstate(invalid="ignore", over="ignore"):
                vgrowth = np.where(hist & (eps_v > 0), b.max_accel[pj] * age, np.inf)
            vgrowth[np.isnan(vgrowth)] = np.inf
            w = np.ascontiguousarray(np.asarray(obs.est_velocity, dtype=float).T)
            cv, rv, vreset, _ = self._track("v", old, vgrowth, w, eps_v, values)
            w = np.ascontiguousarray(np.asarray(rec if rec is not None else obs.est_velocity, dtype=float).T)
            cw, rw, wreset, _ = self._track("w", old, vgrowth, w, eps_v, values)
            self.velocity_resets += int(np.count_nonzero(vreset | wreset))
            cv = np.ascontiguousarray(cv.T)
            if rec is not None:
                cr, rr = np.ascontiguousarray(cw.T), rw

        self.position_resets += int(np.count_nonzero(reset))
        self.pair_steps += int(pi.size)
        T.store(keys, values, self._kept(), replaced=row[hit])
        return PairEstimates(
            pair_i=pi, pair_j=pj, position=np.ascontiguousarray(c.T), radius=r, gap=gap, effective_radius=r_eff,
            velocity=cv, velocity_radius=rv, velocity_recent=cr, velocity_recent_radius=rr,
            reset=reset, fresh=~hist | reset)

    def _kept(self) -> np.ndarray:
        """(R,) bool over the stored pair states: not yet forgotten (s_j times the time since the
        pair's last measurement at most ``forget`` eps, module doc)."""
        T = self.table
        with np.errstate(invalid="ignore", over="ignore"):
            return T["speed"] * (self.time - T["t"]) <= self.forget * T["eps"]

    def _forget_only(self, obs: Observations) -> PairEstimates:
        """The update of a step without measured pairs: drop the forgotten states, return empty estimates."""
        if len(self.table):
            self.table.retain(self._kept())
        none, flag = np.zeros(0), np.zeros(0, dtype=bool)
        rec = obs.est_velocity_recent
        return PairEstimates(
            pair_i=obs.pair_i, pair_j=obs.pair_j, position=np.zeros((0, 2)), radius=none, gap=none,
            effective_radius=none, velocity=np.zeros((0, 2)), velocity_radius=none,
            velocity_recent=None if rec is None else np.zeros((0, 2)), velocity_recent_radius=None if rec is None else none,
            reset=flag, fresh=flag)

    def coasting(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Remembered pairs not measured at the latest update: (pair_i, pair_j, centre (Q, 2), radius) of
        a disc that contains the neighbour now (the last disc grown by s_j times the time since)."""
        T = self.table
        old = T["t"] < self.time
        keys = T.keys[old]
        radius = T["pr"][old] + T["speed"][old] * (self.time - T["t"][old])
        return (keys >> 32).astype(np.int64), (keys & 0xFFFFFFFF).astype(np.int64), T["pc"][:, old].T.copy(), radius


ESTIMATOR_CLASSES = {"set_membership": SetMembershipEstimator, "raw": RawEstimator}
assert tuple(ESTIMATOR_CLASSES) == ESTIMATORS


def make_estimator(name: str, bounds: EstimateBounds, **options: float) -> RawEstimator | SetMembershipEstimator:
    """The estimator ``name`` (one of ``options.ESTIMATORS``) over the given bounds."""
    if name not in ESTIMATOR_CLASSES:
        raise SceneError("<api>", "estimator", f"unknown estimator {name!r}; expected one of {ESTIMATORS}")
    cls = ESTIMATOR_CLASSES[name]
    return cls(bounds, **options) if options else cls(bounds)
