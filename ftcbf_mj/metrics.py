"""Safety and performance measured on the true simulated bodies (never on the QP's model).

* distances: per control step, every agent's nearest true centre distance (its margin
  against d_s) and the fleet minimum; per physics substep, the minimum over pairs that
  the theory covers (at least one of the two avoids agents) and, separately, over pairs
  of two non-avoiding agents;
* contacts: robot-robot contact events, debounced per pair (a pair that touches again
  within ``debounce_steps`` control steps is the same event).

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

from .obstacles import Obstacle, ObstacleSet, nearest_clearance


def nearest_distances(x: np.ndarray, tree: cKDTree | None = None) -> np.ndarray:
    """(N,) distance from each point to its nearest other point (inf when alone).

    Pass ``tree`` (a cKDTree of ``x``) when the caller needs the tree for more queries."""
    n = x.shape[0]
    if n < 2:
        return np.full(n, np.inf)
    d, _ = (tree if tree is not None else cKDTree(x)).query(x, k=2)
    return d[:, 1]


def covered_min_distance(x: np.ndarray, avoids: np.ndarray, nearest: np.ndarray | None = None) -> tuple[float, float]:
    """(covered, uncovered) minimum centre distance.

    Covered pairs have at least one avoiding agent a, so their minimum is the minimum of
    a's nearest-neighbour distance over avoiding a (exact).  Uncovered pairs are pairs of
    two non-avoiding agents.  ``nearest`` (``nearest_distances(x)``) saves a tree build.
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


def fixed_time_certificate(t: np.ndarray, delta1: np.ndarray, arrival: np.ndarray, T: np.ndarray) -> list[dict]:
    """Per agent: t_0 from which delta_1 <= 0 held until arrival, and whether arrival <= t_0 + T.

    Theorem 2 (iii) asks delta_1 <= 0 on [0, T]; far from the goal that is infeasible at the
    input limits, so the checkable certificate starts where delta_1 <= 0 starts to hold.
    """
    out = []
    for i in range(delta1.shape[1]):
        if not np.isfinite(arrival[i]):
            out.append({"t0_s": None, "arrival_s": None, "holds": False})
            continue
        k_arr = int(np.searchsorted(t, arrival[i], side="left"))
        k_arr = min(k_arr, len(t))
        ok = delta1[:k_arr, i] <= 1e-9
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

    def observe(self, step: int, centres: np.ndarray, substep_centres: np.ndarray,
                contact_pairs: np.ndarray) -> StepSafety:
        """One control step: ``centres`` (N, 2) at the step, ``substep_centres`` (substeps, N, 2)
        during it, ``contact_pairs`` (M, 2) reported by the engine."""
        n = centres.shape[0]
        avoids = self.avoids
        tree = cKDTree(centres) if n > 1 else None  # one tree for both queries
        nn = nearest_distances(centres, tree)
        margin = nn - self.safety_distance
        min_distance = float(np.min(nn)) if n > 1 else np.nan
        if n > 1:
            cand = tree.query_pairs(self.check_radius, output_type="ndarray")
            if cand.size:
                d = np.linalg.norm(substep_centres[:, cand[:, 0]] - substep_centres[:, cand[:, 1]], axis=2)  # (sub, M)
                dmin = d.min(axis=0)
                cov = avoids[cand[:, 0]] | avoids[cand[:, 1]]
                if np.any(cov):
                    self.substep_min_covered = min(self.substep_min_covered, float(dmin[cov].min()))
                if np.any(~cov):
                    self.substep_min_uncovered = min(self.substep_min_uncovered, float(dmin[~cov].min()))
            c_now, u_now = covered_min_distance(centres, avoids, nn)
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
