"""The neighbour rows of QP (11): which neighbours enter, robust pair rows (11e), cone rows.

Which neighbours (:func:`select_pairs`): every sensed neighbour of an agent that avoids others,
minus those the policy drops (:mod:`.cooperation`: the robust cooperative test of Definition 2,
used only beyond the guard distance by default).

Robust pair row (11e), one slot, for a pair outside its robust reach D (h~ <= 0, :mod:`.reach`):

    -2 r . v_i + h~ delta_j <= -2 r . v^_j - 2 |r| eps_v,     delta_min <= delta_j <= delta_max,

with r = x_i - x^_j, h~ = D^2 - |r|^2 and eps_v the velocity estimate's error bound (the true
-2 r . v_j is at most -2 r . v^_j + 2 |r| eps_v).  With ``neighbor_velocity = "worst"`` the row
holds for both the filtered estimate v^_j and the latest unfiltered one (the larger closing
speed), since a filter lags an accelerating neighbour.  ``delta_min`` is ``slack_min`` (0, or -inf as printed: :mod:`.rows`, "Slack bounds").
Braking: ``delta_max = min(slack_max,
.reach.braking_slack_bound)``, so that the row reads "closing speed <= s_brake(gap)" for agents
with a finite braking capability (a class-K function a rate-limited robot can follow).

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
from .cooperation import constrained_mask, guard_distance, robustly_cooperative
from .params import FleetParams
from .reach import braking_slack_bound, lift_cap, pair_brake_accel
from .solvers.problem import ROW_PAIR, QPBatch

BETA_MAX = np.deg2rad(75.0)  # cone half-width cap when the estimate is within ~eps of the agent
RECOVERY_SPEED_FRACTION = 0.5  # recovery asks at most this fraction of the agent's top speed


@dataclass
class PairGeometry:
    """Every sensed pair (i observes j), (P,) / (P, 2): the estimate seen from i."""

    r: np.ndarray  # x_i - x^_j
    dist: np.ndarray  # |r|
    reach: np.ndarray  # D_ij
    constrained: np.ndarray  # bool: the pair enters i's QP


def select_pairs(p: FleetParams, obs: Observations) -> PairGeometry:
    """Reach, estimated offsets and which pairs enter the QP (module doc), for every sensed pair."""
    pi, pj = obs.pair_i, obs.pair_j
    xi = obs.own_position[pi]
    xhat = obs.est_position
    reach = p.pair_reach(pi, pj)
    r = xi - xhat
    dist = np.linalg.norm(r, axis=1)
    coop = robustly_cooperative(xi, obs.own_velocity[pi], xhat, obs.est_velocity, reach, p.coop_gain[pi])
    guard = guard_distance(reach, p.measurement_error[pi], p.max_speed[pi], p.max_speed[pj], p.control_dt,
                           p.guard_factor[pi])
    constrained = constrained_mask(p.policy[pi], coop, dist, guard, p.cooperative_flag[pj])
    constrained &= p.avoids[pi]
    return PairGeometry(r=r, dist=dist, reach=reach, constrained=constrained)


def _closing(direction: np.ndarray, vhat: np.ndarray, vrec: np.ndarray, worst: np.ndarray) -> np.ndarray:
    """Largest speed of the neighbour along ``direction`` the rows must allow for (filtered
    estimate, and the latest one where ``worst``)."""
    a = np.sum(direction * vhat, axis=1)
    b = np.where(worst, np.sum(direction * vrec, axis=1), a)
    return np.maximum(a, b)


def pair_rows(qp: QPBatch, p: FleetParams, obs: Observations, geo: PairGeometry,
              radius: np.ndarray | None = None, lift_cap_out: np.ndarray | None = None) -> tuple[np.ndarray, int]:
    """Rows (11e) and cone rows of the constrained pairs into each agent's pair slots (module doc).

    ``radius``: (P,) radius of a disc around ``obs.est_position`` that contains the neighbour
    (a set-membership estimate's, <= eps); None: eps.  Only the cone rows read it (their
    half-width), the reach keeps eps (docs/estimation.md: the eps reach keeps every arrival).

    ``lift_cap_out``: (N, K), filled at every pair slot with the row's reachable-floor cap in m/s
    (:func:`.reach.lift_cap` with beta = ``reach_budget`` x eps, :mod:`.reachability`).

    Marks pairs dropped for want of slots in ``geo.constrained``; returns (constrained
    neighbours per agent, overflow).
    """
    n = p.n
    n_pair = np.zeros(n, dtype=np.int64)
    sel = np.flatnonzero(geo.constrained)
    if not sel.size:
        return n_pair, 0
    pi, pj = obs.pair_i, obs.pair_j
    order = sel[np.lexsort((geo.dist[sel], pi[sel]))]
    gi = pi[order]
    rr = geo.r[order]
    D = geo.reach[order]
    dd = geo.dist[order]
    h = D ** 2 - dd ** 2
    worst_v = p.worst_velocity[gi]
    # against a neighbour that avoids, only once the estimate is inside D - eps (module doc)
    deep = ~p.avoids[pj[order]] | (dd < D - p.measurement_error[gi])
    inside = (h > 0) & deep & p.inside_robust[gi] & (dd > 1e-9)
    width = 1 + inside.astype(np.int64)  # slots each pair takes
    csum = np.cumsum(width)
    first = np.searchsorted(gi, gi, side="left")
    offset = csum - width - (csum[first] - width[first])  # slots used by nearer pairs of the same agent
    fits = offset + width <= p.max_neighbors[gi]
    overflow = int(np.count_nonzero(~fits))
    if overflow:
        geo.constrained[order[~fits]] = False
    order, gi, rr, D, dd, h, inside, offset, worst_v = (
        a[fits] for a in (order, gi, rr, D, dd, h, inside, offset, worst_v))
    rad = p.measurement_error[gi] if radius is None else radius[order]
    cols = p.pair_base + offset
    vhat = obs.est_velocity[order]
    vrec = obs.est_velocity_recent[order] if obs.est_velocity_recent is not None else vhat
    nb = pj[order]
    if lift_cap_out is not None:  # beta = reach_budget eps (a set's unused margin eps - rho is kept as slack)
        cap = lift_cap(dd - D, p.reach_budget[gi] * p.measurement_error[gi],
                       pair_brake_accel(p.brake_accel[gi], p.brake_accel[nb]), p.control_dt)
        lift_cap_out[gi, cols] = cap
        lift_cap_out[gi[inside], cols[inside] + 1] = cap[inside]
    out = ~inside
    if np.any(out):
        robust_pair_rows(qp, p, gi[out], cols[out], nb[out], rr[out], dd[out], D[out], h[out], vhat[out], vrec[out],
                         worst_v[out])
    if np.any(inside):
        cone_rows(qp, p, gi[inside], cols[inside], nb[inside], rr[inside], dd[inside], D[inside], vhat[inside],
                  vrec[inside], worst_v[inside], rad[inside])
    np.add.at(n_pair, gi, 1)
    return n_pair, overflow


def robust_pair_rows(qp: QPBatch, p: FleetParams, g: np.ndarray, cols: np.ndarray, nb: np.ndarray, r: np.ndarray,
                     dist: np.ndarray, reach: np.ndarray, h: np.ndarray, vhat: np.ndarray, vrec: np.ndarray,
                     worst: np.ndarray) -> None:
    """Row (11e) of pairs (g observes nb) in slots ``cols`` (module doc)."""
    e_v = p.velocity_error[g]
    hi = np.minimum(p.slack_max[g], braking_slack_bound(dist, reach, pair_brake_accel(p.brake_accel[g],
                                                                                      p.brake_accel[nb]),
                                                        p.control_dt))
    qp.set_slack_rows((g, cols), A=-2.0 * r, c=h, b=-2.0 * _closing(r, vhat, vrec, worst) - 2.0 * dist * e_v,
                      kind=ROW_PAIR, lo=p.slack_min[g], hi=hi, w=p.w_pair[g], neighbor=nb)


def cone_rows(qp: QPBatch, p: FleetParams, g: np.ndarray, cols: np.ndarray, nb: np.ndarray, r: np.ndarray,
              dist: np.ndarray, reach: np.ndarray, vhat: np.ndarray, vrec: np.ndarray, worst: np.ndarray,
              radius: np.ndarray) -> None:
    """The two cone rows of pairs (g observes nb) inside the reach, in slots ``cols`` and ``cols + 1``;
    ``radius``: of the disc around the estimate that contains the neighbour (eps, or smaller)."""
    e_v = p.velocity_error[g]
    unit = r / dist[:, None]
    sin_b = np.minimum(radius / dist, np.sin(BETA_MAX))
    cos_b = np.sqrt(1.0 - sin_b ** 2)
    s_rec = np.minimum(p.recovery_gain[g] * (reach - dist), RECOVERY_SPEED_FRACTION * p.max_speed[g])
    for side, col in ((1.0, cols), (-1.0, cols + 1)):
        u = np.stack([unit[:, 0] * cos_b - side * unit[:, 1] * sin_b,
                      side * unit[:, 0] * sin_b + unit[:, 1] * cos_b], axis=1)
        # u.v_i >= max u.v_j + eps_v + s_rec - sigma,  sigma in [0, s_rec]
        qp.set_slack_rows((g, col), A=-u, c=-1.0, b=-_closing(u, vhat, vrec, worst) - e_v - s_rec,
                          kind=ROW_PAIR, lo=0.0, hi=s_rec, w=p.recovery_weight[g], neighbor=nb)
