"""The neighbour rows of QP (11): which neighbours enter, robust pair rows (11e), cone rows.

Which neighbours (:func:`select_pairs`): every sensed neighbour of an agent that avoids others,
minus those the policy drops (:mod:`.cooperation`: the robust cooperative test of Definition 2,
used only beyond the guard distance by default).

Robust pair row (11e), one slot, for a pair outside its robust reach D (h~ <= 0, :mod:`.reach`):

    -2 r . v_i + h~ delta_j <= -2 r . v^_j - 2 |r| eps_v,     delta_min <= delta_j <= delta_max,

with r = x_i - x^_j, h~ = D^2 - |r|^2 and eps_v the velocity estimate's error bound (the true
-2 r . v_j is at most -2 r . v^_j + 2 |r| eps_v).  With ``neighbor_velocity = "worst"`` the row
holds for both the filtered estimate v^_j and the latest unfiltered one (the larger closing
speed), since a filter lags an accelerating neighbour; against a neighbour that avoids and brakes
harder than the observer, with ``pair_braking = "asymmetric"``, for the latest one alone (it is within
eps_v of the neighbour's last velocity as well, and the filter would hold a neighbour that has just
braked at its old speed for several periods).  ``delta_min`` is ``slack_min`` (0, or -inf as printed: :mod:`.rows`, "Slack bounds").
Braking: ``delta_max = min(slack_max,
.reach.braking_slack_bound_one)``, so that the row reads "closing speed <= s_brake(gap)" for agents
with a finite braking capability (a class-K function a rate-limited robot can follow); the pair's
braking capability is :func:`.reach.avoiding_pair_brake_accel` against a neighbour that avoids (with
``pair_braking = "asymmetric"``, the default), :func:`.reach.pair_brake_accel` otherwise.

Cone rows, two slots, inside the reach (h~ > 0, where Lemma 5 no longer protects the true
distance and row (11e) with delta_j >= 0 only stops the *estimate* from coming closer), for
agents with ``inside_reach = "robust"``: against a neighbour that does not avoid, anywhere inside
the reach (nobody else acts on the pair); against one that avoids, once the estimate is inside
D - eps (the partner's row has evidently not been enough).  The directions from the
neighbour's possible true positions (the eps-disc around x^_j) to x_i lie within +-beta of
the estimate's direction, sin beta = eps / |r| (beta at most ``BETA_MAX``; with a
set-membership estimate, x^_j is the set's centre and eps its radius r <= eps: any disc around
x^_j that contains the neighbour will do); for both edge
directions u,

    u . v_i >= max(u . v^_j, u . v^_j,latest) + eps_v + s_rec - sigma,    0 <= sigma <= s_rec,

so for every position the estimate allows, the true separation speed is at least
s_rec - sigma >= 0: the true distance cannot shrink.  The hard part (sigma = s_rec) only asks
the agent to keep up with the neighbour's velocity; s_rec = min(recovery_gain (D - |r|),
``RECOVERY_SPEED_FRACTION`` v_max) pushes the pair back out, at cost ``recovery_weight``
sigma^2 / 2.

Slots: pairs are placed nearest first into each agent's ``max_neighbors`` pair slots; pairs that
do not fit are dropped (farthest first) and counted as overflow.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..sensing import Observations
from .params import FleetParams
from .pair_kernel import observer_order, pair_geometry, write_pair_rows
from .solvers.problem import ROW_PAIR, QPBatch

BETA_MAX = np.deg2rad(75.0)  # cone half-width cap when the estimate is within ~eps of the agent
SIN_BETA_MAX = float(np.sin(BETA_MAX))
RECOVERY_SPEED_FRACTION = 0.5  # recovery asks at most this fraction of the agent's top speed


@dataclass
class PairGeometry:
    """Every sensed pair (i observes j), (P,) / (P, 2): the estimate seen from i."""

    r: np.ndarray  # x_i - x^_j
    dist: np.ndarray  # |r|
    reach: np.ndarray  # D_ij
    constrained: np.ndarray  # bool: the pair enters i's QP


def select_pairs(p: FleetParams, obs: Observations) -> PairGeometry:
    """Reach, estimated offsets and which pairs enter the QP (module doc), for every sensed pair
    (:func:`.pair_kernel.pair_geometry`)."""
    r, dist, reach, constrained = pair_geometry(
        np.asarray(obs.pair_i, dtype=np.int64), np.asarray(obs.pair_j, dtype=np.int64), obs.own_position,
        obs.own_velocity, obs.est_position, obs.est_velocity, p.safety_distance, p.measurement_error, p.lookahead,
        p.tracking_margin, p.use_surprise, p.surprise, p.coop_gain, p.max_speed, p.guard_factor, p.policy,
        p.cooperative_flag, p.avoids, p.control_dt, p.brake_accel, p.asymmetric_braking)
    return PairGeometry(r=r, dist=dist, reach=reach, constrained=constrained)


def pair_rows(qp: QPBatch, p: FleetParams, obs: Observations, geo: PairGeometry,
              radius: np.ndarray | None = None, lift_cap_out: np.ndarray | None = None) -> tuple[np.ndarray, int]:
    """Rows (11e) and cone rows of the constrained pairs into each agent's pair slots (module doc).

    ``radius``: (P,) radius of a disc around ``obs.est_position`` that contains the neighbour
    (a set-membership estimate's, <= eps); None: eps.  Only the cone rows read it (their
    half-width), the reach keeps eps (docs/estimation.md: the eps reach keeps every arrival).

    ``lift_cap_out``: (N, K), filled at every pair slot with the row's reachable-floor cap in m/s
    (:func:`.reach.lift_cap` with beta = ``reach_budget`` x eps, :mod:`.reachability`).

    Marks pairs dropped for want of slots in ``geo.constrained``; returns (constrained
    neighbours per agent, overflow).  The rows are written by :func:`.pair_kernel.write_pair_rows`.
    """
    n = p.n
    n_pair = np.zeros(n, dtype=np.int64)
    sel = np.flatnonzero(geo.constrained)
    if not sel.size:
        return n_pair, 0
    pi, pj = obs.pair_i, obs.pair_j
    order, sorted_by_observer = observer_order(sel, np.asarray(pi, dtype=np.int64), geo.dist)
    if not sorted_by_observer:
        order = sel[np.lexsort((geo.dist[sel], pi[sel]))]  # by observer, nearest first
    vhat = obs.est_velocity
    vrec = obs.est_velocity_recent if obs.est_velocity_recent is not None else vhat
    none = np.zeros(0)
    cap_out = lift_cap_out if lift_cap_out is not None else np.zeros((0, 0))
    overflow = write_pair_rows(
        order, pi, pj, geo.r, geo.dist, geo.reach, vhat, vrec, none if radius is None else radius, radius is not None,
        lift_cap_out is not None, cap_out,
        geo.constrained, p.pair_base, p.max_neighbors, p.measurement_error, p.avoids, p.inside_robust,
        p.worst_velocity, p.velocity_error, p.slack_min, p.slack_max, p.brake_accel, p.w_pair, p.recovery_gain,
        p.max_speed, p.recovery_weight, p.reach_budget, SIN_BETA_MAX, RECOVERY_SPEED_FRACTION, p.control_dt, ROW_PAIR,
        qp.A, qp.b, qp.c, qp.has_slack, qp.active, qp.kind, qp.slack_lo, qp.slack_hi, qp.slack_w, qp.slack_f,
        qp.neighbor, n_pair, p.asymmetric_braking)
    return n_pair, int(overflow)
