"""Arrived agents make way: the target of an agent parked at its goal moves off a neighbour's path.

In a dense fleet goals lie on other robots' paths.  An agent that has reached its goal holds it
with the CLF row, and a neighbour that needs to pass within its robust reach D_ij of that goal
stalls against it: the barrier rows of the pair are satisfied with both standing still, so
nothing moves the parked agent (its rows only make it back off a neighbour that presses on).

Yielding (the target only: no barrier row is touched): for an agent i that has reached its goal g_i
(and steers to it, every waypoint passed), each sensed neighbour j whose estimate x^_j lies
within the zone Z_ij = D_ij + m_i of g_i (m_i = ``yield_margin``) moves i's target by the
shortfall, away from x^_j:

    target_i = g_i + clip( sum_j max(0, Z_ij - |g_i - x^_j|) n_ij ,  |.| <= Z_i ),
    n_ij = (g_i - x^_j) / |g_i - x^_j|   ((x_i - x^_j) / |x_i - x^_j| when x^_j is on g_i),

Z_i the largest zone of agent i's pairs: with one neighbour the target is the point of the
zone's edge behind g_i as seen from x^_j, so i parks just out of j's way; when j has passed
(or never came near) the target is g_i again.  The target depends on the neighbours' estimates
and the goal only, not on i's own position, so i does not drift off with it.  Two goals closer
than Z_ij push each other's targets apart by the shortfall, symmetric and bounded.

The target does not jump there: it moves toward it by at most ``yield_speed`` x dt per control
period (:func:`limit_target_step`), from the agent's last target (its goal when it parks), so a
parked robot steps aside at that pace.  A holonomic robot whose target jumped 1.2 m crossed it at
its full input box, and a rate-limited neighbour first sensing it that fast could not follow its
pair row: the liveness suite's fallbacks went from 5432 to 6012 with yielding on, and to 5469 with
the target rate-limited at 0.5 m/s (docs/liveness.md, section 15).

The CLF row then tracks the moved target: V is measured to it, so the fixed-time certificate
restarts at every change of target (arrival is counted once, at the first entry into the goal
set, see :func:`ftcbf_mj.results.arrival_times`).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from .params import FleetParams

if TYPE_CHECKING:
    from ..sensing import Observations


def yield_targets(p: FleetParams, obs: "Observations", goal: np.ndarray, parked: np.ndarray) -> np.ndarray:
    """(N, 2) each agent's target: ``goal`` moved off its neighbours' paths for the ``parked``
    (N,) agents with ``yield_margin`` > 0 (module doc), ``goal`` for every other agent."""
    on = parked & p.avoids & (p.yield_margin > 0)
    if not len(obs.pair_i) or not on.any():
        return goal
    keep = on[obs.pair_i]
    pi, pj = obs.pair_i[keep], obs.pair_j[keep]
    xh = obs.est_position[keep]
    zone = p.pair_reach(pi, pj) + p.yield_margin[pi]
    a = goal[pi] - xh
    dist = np.linalg.norm(a, axis=1)
    if not np.any(dist < zone):  # no neighbour inside a zone: every shift is 0
        return goal
    own = obs.own_position[pi] - xh  # direction when the estimate sits on the goal
    on_goal = dist < 1e-9
    a = np.where(on_goal[:, None], own, a)
    n = a / np.maximum(np.linalg.norm(a, axis=1), 1e-12)[:, None]
    short = np.maximum(zone - dist, 0.0)
    shift = np.zeros_like(goal)
    np.add.at(shift, pi, short[:, None] * n)
    leash = np.zeros(p.n)
    np.maximum.at(leash, pi, zone)
    return goal + _at_most(shift, leash)


def limit_target_step(previous: np.ndarray, wanted: np.ndarray, max_step: np.ndarray) -> np.ndarray:
    """(N, 2) ``previous`` moved toward ``wanted`` by at most ``max_step`` (N,) m (module doc)."""
    return previous + _at_most(wanted - previous, max_step)


def _at_most(vectors: np.ndarray, length: np.ndarray) -> np.ndarray:
    """(N, 2) ``vectors`` shortened to at most ``length`` (N,), direction kept."""
    norm = np.linalg.norm(vectors, axis=1)
    scale = np.where(norm > length, length / np.maximum(norm, 1e-12), 1.0)
    return vectors * scale[:, None]
