"""Safety and performance measured on the true simulated bodies (never on the QP's model).

* distances: per control step, every agent's nearest true centre distance (its margin
  against d_s) and the fleet minimum; per physics substep, the minimum over pairs that
  the theory covers (at least one of the two avoids agents) and, separately, over pairs
  of two non-avoiding agents;
* contacts: robot-robot contact events, debounced per pair (a pair that touches again
  within ``debounce_steps`` control steps is the same event);
* the fixed time: :func:`fixed_time_consistency` (an after-the-fact consistency check) and
  :func:`theorem2_iii` (where Theorem 2 (iii)'s condition, delta_1 <= 0 on [0, T], holds, with
  the radius r* of :func:`clf_reach_radius` within which it can);
* motion: :func:`path_lengths` (raw and resampled, to tell chatter from detour) and
  :func:`reversal_fraction` (commands that reverse direction between steps).

* obstacles (:class:`ObstacleMonitor`): every body's clearance sd(centre) - radius to the
  nearest obstacle surface at every physics step (its minimum over the control step per agent),
  and robot-obstacle contact events, debounced per (agent, obstacle) pair like robot contacts:
  the engine's chassis-obstacle contacts on MuJoCo, body overlaps on the ideal engine.

:class:`SafetyMonitor` and :class:`ObstacleMonitor` do this for the loop, one control step at a time.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from scipy.spatial import cKDTree

from . import proximity
from .obstacles import Obstacle, ObstacleSet, nearest_clearance


def nearest_distances(x: np.ndarray) -> np.ndarray:
    """(N,) distance from each point to its nearest other point (inf when alone)."""
    return proximity.nearest_distances(x)


def covered_min_distance(x: np.ndarray, avoids: np.ndarray, nearest: np.ndarray | None = None) -> tuple[float, float]:
    """(covered, uncovered) minimum centre distance.

    Covered pairs have at least one avoiding agent a, so their minimum is the minimum of
    a's nearest-neighbour distance over avoiding a (exact).  Uncovered pairs are pairs of
    two non-avoiding agents.  ``nearest`` (``nearest_distances(x)``) saves a search.
    """
    n = x.shape[0]
    if n < 2:
        return np.inf, np.inf
    if nearest is None:
        nearest = nearest_distances(x)
    covered = float(np.min(nearest[avoids])) if np.any(avoids) else np.inf
    uncovered = np.inf
    if np.count_nonzero(~avoids) >= 2:
        uncovered = float(np.min(nearest_distances(x[~avoids])))
    return covered, uncovered


@dataclass
class ContactCounter:
    """Debounced contact events per pair."""

    debounce_steps: int = 5
    last_seen: dict = field(default_factory=dict)  # (i, j) -> step last in contact
    events: int = 0

    def update(self, step: int, pairs: np.ndarray) -> list[tuple[int, int]]:
        """Register the pairs in contact at ``step``; return the pairs that start a new event."""
        new = []
        for i, j in pairs.tolist():
            key = (min(i, j), max(i, j))
            last = self.last_seen.get(key)
            if last is None or step - last > self.debounce_steps:
                new.append(key)
                self.events += 1
            self.last_seen[key] = step
        return new


def overlap_pairs(x: np.ndarray, radii: np.ndarray) -> np.ndarray:
    """(M, 2) pairs whose circular bodies overlap (the ideal engine's 'collisions')."""
    if x.shape[0] < 2:
        return np.zeros((0, 2), dtype=np.int64)
    pairs = cKDTree(x).query_pairs(2.0 * float(np.max(radii)), output_type="ndarray")
    if pairs.size == 0:
        return np.zeros((0, 2), dtype=np.int64)
    d = np.linalg.norm(x[pairs[:, 0]] - x[pairs[:, 1]], axis=1)
    return pairs[d < radii[pairs[:, 0]] + radii[pairs[:, 1]]]


def fixed_time_consistency(t: np.ndarray, delta1: np.ndarray, arrival: np.ndarray, T: np.ndarray) -> list[dict]:
    """Per agent, an after-the-fact consistency check (not Theorem 2 (iii)): t_0 and whether arrival <= t_0 + T.

    t_0 is the step after the last step with delta_1 > 0 before arrival (0 if there is none), so
    delta_1 <= 0 held on [t_0, arrival); "holds" is arrival <= t_0 + T.  It is computed from the
    finished run, so it says only that the run is consistent with the fixed-time bound restarted
    at t_0: with arrival - t_0 far below T it cannot fail.  ``t0_s`` is None when delta_1 > 0 at
    the last step before arrival; every field is None / False for an agent that never arrived.
    """
    out = []
    for i in range(delta1.shape[1]):
        if not np.isfinite(arrival[i]):
            out.append({"t0_s": None, "arrival_s": None, "holds": False})
            continue
        k_arr = int(np.searchsorted(t, arrival[i], side="left"))
        k_arr = min(k_arr, len(t))
        ok = delta1[:k_arr, i] <= DELTA1_TOL
        if k_arr == 0:
            out.append({"t0_s": 0.0, "arrival_s": float(arrival[i]), "holds": True})
            continue
        if not ok[-1]:
            out.append({"t0_s": None, "arrival_s": float(arrival[i]), "holds": False})
            continue
        bad = np.flatnonzero(~ok)
        k0 = int(bad[-1]) + 1 if bad.size else 0
        t0 = float(t[k0])
        out.append({"t0_s": t0, "arrival_s": float(arrival[i]), "holds": bool(arrival[i] <= t0 + T[i] + 1e-9)})
    return out


DELTA1_TOL = 1e-9  # delta_1 <= this counts as delta_1 <= 0 (solver round-off)


def clf_reach_radius(a1: float, a2: float, g1: float, g2: float, goal_radius: float, speed: float) -> float:
    """r*: the largest distance d to the goal from which delta_1 <= 0 is feasible in row (11c).

    With V = d^2 - r_G^2 and |grad V| = 2 d, row (11c) with delta_1 <= 0 needs some input with
    2 d s >= a_1 V^g_1 + a_2 V^g_2, s the largest speed toward the goal; for mu = 2 and a point
    goal that is d <= sqrt((2 s - a_2) / a_1).  Found by bisection on the sign change of
    a_1 V^g_1 + a_2 V^g_2 - 2 d s beyond the goal disc (the left side grows faster than 2 d s);
    0 when it is infeasible everywhere outside the disc, inf when the speed is unbounded.
    """
    if not math.isfinite(speed):
        return math.inf

    def excess(d: float) -> float:
        V = max(d * d - goal_radius * goal_radius, 0.0)
        return a1 * V ** g1 + a2 * V ** g2 - 2.0 * d * speed

    lo = goal_radius
    hi = max(2.0 * goal_radius, 1.0)
    while excess(hi) <= 0.0:
        lo, hi = hi, 2.0 * hi
        if hi > 1e12:
            return math.inf
    if excess(lo) > 0.0:  # infeasible just outside the goal disc: look for a feasible point
        grid = np.linspace(goal_radius, hi, 4097)[1:]
        ok = [d for d in grid if excess(float(d)) <= 0.0]
        if not ok:
            return 0.0
        lo = float(max(ok))
        hi = float(next(d for d in grid if d > lo))
    for _ in range(200):
        mid = 0.5 * (lo + hi)
        if excess(mid) <= 0.0:
            lo = mid
        else:
            hi = mid
    return lo


def theorem2_iii(t: np.ndarray, delta1: np.ndarray, V: np.ndarray, goal_radius: np.ndarray, T: np.ndarray,
                 r_star: np.ndarray, consistency: list[dict]) -> list[dict]:
    """Per agent, where Theorem 2 (iii)'s own condition (max of delta_1 over [0, T] <= 0) holds.

    * ``delta1_nonpositive_from_s``: the time from which delta_1 <= 0 held until arrival (the
      consistency check's t_0; None if it did not hold at the last step before arrival);
    * ``distance_at_that_time_m``: the controlled point's distance to its goal then, beside
    * ``r_star_m``: the distance within which delta_1 <= 0 can hold (:func:`clf_reach_radius`),
      and ``start_distance_m``: the distance at t = 0;
    * ``held_on_0_T``: delta_1 <= 0 at every control step with t <= T, which is what the theorem
      asks (impossible when the agent starts beyond r*).
    """
    d = np.sqrt(np.maximum(V + goal_radius[None, :] ** 2, 0.0)) if V.size else V
    out = []
    for i in range(delta1.shape[1]):
        t0 = consistency[i]["t0_s"]
        k0 = int(np.searchsorted(t, t0 - 1e-12)) if t0 is not None else None
        upto = t <= T[i] + 1e-9
        out.append({
            "delta1_nonpositive_from_s": t0,
            "distance_at_that_time_m": float(d[k0, i]) if k0 is not None and k0 < len(t) else None,
            "r_star_m": float(r_star[i]) if math.isfinite(r_star[i]) else None,
            "start_distance_m": float(d[0, i]) if len(t) else None,
            "held_on_0_T": bool(len(t) and np.all(delta1[upto, i] <= DELTA1_TOL)),
        })
    return out


def path_lengths(position: np.ndarray, t: np.ndarray, interval: float) -> tuple[np.ndarray, np.ndarray]:
    """(N,) path length of each agent: every control step (raw), and resampled every ``interval`` s.

    Resampling keeps one position per ``interval`` (and the last): a path that zig-zags within
    an interval counts its net motion only, so raw minus resampled is chatter, while a detour
    lengthens both.
    """
    S, n = position.shape[:2]
    if S < 2:
        return np.zeros(n), np.zeros(n)
    raw = np.linalg.norm(np.diff(position, axis=0), axis=2).sum(axis=0)
    dt = float(t[1] - t[0]) if len(t) > 1 else interval
    stride = max(1, int(round(interval / dt)))
    idx = np.arange(0, S, stride)
    if idx[-1] != S - 1:
        idx = np.append(idx, S - 1)
    coarse = np.linalg.norm(np.diff(position[idx], axis=0), axis=2).sum(axis=0)
    return raw, coarse


def reversal_fraction(command: np.ndarray, t: np.ndarray, arrival: np.ndarray) -> float:
    """Fraction of agent-steps before arrival whose command reverses direction: u_k . u_{k-1} < 0.

    Counted over the steps k >= 1 at which the agent has not arrived yet (t_k < arrival, every
    step for an agent that never arrives); NaN if there is none.
    """
    if command.shape[0] < 2:
        return math.nan
    dot = np.sum(command[1:] * command[:-1], axis=2)  # (S-1, N)
    before = t[1:, None] < arrival[None, :]
    total = int(np.count_nonzero(before))
    return float(np.count_nonzero((dot < 0) & before) / total) if total else math.nan


@dataclass
class StepSafety:
    """What :meth:`SafetyMonitor.observe` measured at one control step."""

    margin: np.ndarray  # (N,) m, nearest centre distance minus d_s (inf when alone)
    min_distance: float  # m, fleet minimum centre distance (NaN when N < 2)
    new_contacts: list[tuple[int, int]]  # pairs whose (debounced) contact event starts now
    new_overlaps: list[tuple[int, int]]  # same for body overlaps (engines without contacts)


class SafetyMonitor:
    """Distances and contacts on the true bodies over a run, fed once per control step.

    Pairs whose centres are within ``check_radius`` at a control step are also checked at
    every physics substep (the minima over covered and uncovered pairs). ``overlaps``: also
    count overlapping bodies as contacts (for an engine that reports no contacts).
    """

    def __init__(self, safety_distance: np.ndarray, radii: np.ndarray, avoids: np.ndarray, check_radius: float,
                 overlaps: bool) -> None:
        self.safety_distance = safety_distance
        self.radii = radii
        self.avoids = avoids
        self.check_radius = check_radius
        self.count_overlaps = overlaps
        self.substep_min_covered = math.inf
        self.substep_min_uncovered = math.inf
        self.contacts = ContactCounter()
        self.overlaps = ContactCounter()
        self.pairs_seen: set[tuple[int, int]] = set()
        self.contact_events_covered = 0
        self._mixed = not bool(np.all(avoids))  # some agents do not avoid: the covered / uncovered split

    def observe(self, step: int, centres: np.ndarray, substep_centres: np.ndarray,
                contact_pairs: np.ndarray) -> StepSafety:
        """One control step: ``centres`` (N, 2) at the step, ``substep_centres`` (substeps, N, 2)
        during it, ``contact_pairs`` (M, 2) reported by the engine."""
        n = centres.shape[0]
        avoids = self.avoids
        nn = nearest_distances(centres)
        margin = nn - self.safety_distance
        min_distance = float(np.min(nn)) if n > 1 else np.nan
        if n > 1:
            cand = proximity.undirected_pairs(centres, self.check_radius)
            cov, unc = proximity.substep_minima(substep_centres, cand, avoids)
            self.substep_min_covered = min(self.substep_min_covered, cov)
            self.substep_min_uncovered = min(self.substep_min_uncovered, unc)
            c_now, u_now = covered_min_distance(centres, avoids, nn) if self._mixed else (min_distance, np.inf)
            self.substep_min_covered = min(self.substep_min_covered, c_now)
            self.substep_min_uncovered = min(self.substep_min_uncovered, u_now)
        new_contacts = self._count(self.contacts.update(step, contact_pairs))
        new_overlaps = []
        if self.count_overlaps and n > 1:
            new_overlaps = self._count(self.overlaps.update(step, overlap_pairs(substep_centres[-1], self.radii)))
        return StepSafety(margin=margin, min_distance=min_distance, new_contacts=new_contacts,
                          new_overlaps=new_overlaps)

    def _count(self, new: list[tuple[int, int]]) -> list[tuple[int, int]]:
        for i, j in new:
            self.pairs_seen.add((i, j))
            self.contact_events_covered += bool(self.avoids[i] or self.avoids[j])
        return new

    @property
    def contact_events(self) -> int:
        """Every robot-robot contact event so far (contacts and overlaps, debounced per pair)."""
        return self.contacts.events + self.overlaps.events


class ObstacleMonitor:
    """Body clearances to the obstacles and robot-obstacle contact events (module doc).

    ``worst``: where the clearance was smallest so far (agent, obstacle index, step, substep
    time offset, margin in m); None before the first step or without obstacles.
    """

    def __init__(self, obstacles: "tuple[Obstacle, ...] | ObstacleSet", radii: np.ndarray, dt: float,
                 debounce_steps: int = 5) -> None:
        self.obstacles = ObstacleSet.of(obstacles)
        self.radii = np.asarray(radii, dtype=float)
        self.dt = dt
        self.debounce_steps = debounce_steps
        self.last_seen: dict[tuple[int, int], int] = {}
        self.events = 0
        self.pairs_seen: set[tuple[int, int]] = set()
        self.min_clearance = math.inf
        self.worst: dict | None = None

    def observe(self, step: int, substep_centres: np.ndarray,
                contacts: np.ndarray) -> tuple[np.ndarray, list[tuple[int, int]]]:
        """One control step: ``substep_centres`` (substeps, N, 2), ``contacts`` (C, 3) rows
        [substep, agent, obstacle]; returns (the step's clearance per agent (N,), the (agent,
        obstacle) pairs whose contact event starts now)."""
        cl, which = nearest_clearance(substep_centres, self.radii, self.obstacles)  # (sub, N)
        per_agent = cl.min(axis=0)
        if cl.size and float(per_agent.min()) < self.min_clearance:
            sub, i = np.unravel_index(int(np.argmin(cl)), cl.shape)
            self.min_clearance = float(cl[sub, i])
            n_sub = cl.shape[0]
            self.worst = {"agent": int(i), "obstacle": int(which[sub, i]), "step": int(step),
                          "t_s": (step + (sub + 1) / n_sub) * self.dt, "margin_m": self.min_clearance}
        new = []
        for i, o in sorted({(int(r[1]), int(r[2])) for r in np.asarray(contacts).reshape(-1, 3)}):
            last = self.last_seen.get((i, o))
            if last is None or step - last > self.debounce_steps:
                new.append((i, o))
                self.events += 1
                self.pairs_seen.add((i, o))
            self.last_seen[(i, o)] = step
        return per_agent, new
