"""Automatic routes around static obstacles (``route = "auto"``): shortest paths on a visibility graph.

Computed once before a run, per clearance c (an agent's obstacle inflation R plus a margin, m).
The free space for the controlled point is F_c = {x : sd_k(x) >= c for every obstacle k}
(and inside ``bounds`` shrunk by c, when given).

* Nodes.  Each inflated obstacle O_k + disc(c) is replaced by a circumscribed convex polygon:
  at every corner v of a polygon (every point of a circle's centre) whose normals turn by phi,
  m = ceil(phi / MAX_TURN) vertices v + c / cos(theta / 2) u_j, theta = phi / m, u_j the unit
  directions at the middle of each of the m equal turns.  Its edges are tangent to the rounded
  corner (distance exactly c at their midpoints) or lie on the edges offset by c, so every
  node, and every edge between neighbouring nodes, is in F_c.  Nodes inside another obstacle's
  inflation, or outside the shrunk bounds, are dropped.
* Edges.  Two points see each other when the segment between them keeps >= c from every
  obstacle, by the exact segment-to-convex-set distance (0 if they meet; otherwise the least of
  the end points' distances and the obstacle corners' distances to the segment).
* Paths.  All-pairs shortest paths between nodes once (Dijkstra); an agent's route is the
  straight segment when it is clear, else argmin over nodes a seen from the start and b seen
  from the goal of |s - a| + D(a, b) + |b - g|.  Segments from the start (to the goal) need
  only keep min(c, clearance of the start (goal)) so that an agent starting near a wall can
  leave it.  The result is the list of waypoints strictly between start and goal.
* Following (``advance_waypoints``): an agent moves on from waypoint w to the next target t
  (the next waypoint, or its goal) once it is within the switch radius of w AND the segment from
  its position to t keeps its clearance from every obstacle, so switching early never aims it
  at an obstacle it cannot see past.
* Shortcut (optional, ``min_clearance`` < c).  Greedily, from each kept point, jump to the
  farthest later point of the path whose segment keeps >= min_clearance: the several nodes
  that circumscribe one rounded corner collapse into one or two waypoints.

Shortest among paths through these nodes; longer than the true shortest path in F_c by at most
the circumscription (a factor 1/cos(MAX_TURN/2) on the arcs).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Sequence

import numpy as np
from scipy.sparse.csgraph import shortest_path

from .errors import SceneError
from .obstacles import Circle, Obstacle, ObstacleSet, label, nearest_clearance, proximity_pairs

ROUTE_MARGIN = 0.1  # m: a planned route keeps the obstacle rows' inflation R plus this (shortcut to R + half)
MAX_TURN = np.pi / 6  # rad: the circumscribed polygons' largest turn per vertex (3.5 % over the arc)
_TOL = 1e-9  # relative tolerance of the clearance tests (tangent edges are exactly at c)


def inflated_corners(obstacle: Obstacle, clearance: float, max_turn: float = MAX_TURN) -> np.ndarray:
    """(V, 2) counter-clockwise corners of a convex polygon containing obstacle + disc(clearance) (module doc)."""
    c = float(clearance)
    if isinstance(obstacle, Circle):
        m = max(3, int(np.ceil(2.0 * np.pi / max_turn)))
        theta = 2.0 * np.pi / m
        a = (np.arange(m) + 0.5) * theta
        return np.asarray(obstacle.center) + (obstacle.radius + c) / np.cos(0.5 * theta) * np.c_[np.cos(a), np.sin(a)]
    P = obstacle.corners()
    d = np.roll(P, -1, axis=0) - P
    alpha = np.arctan2(-d[:, 0], d[:, 1])  # outward normal angle of edge k (P_k -> P_k+1)
    out = []
    for k in range(len(P)):
        a0 = alpha[k - 1]
        phi = (alpha[k] - a0) % (2.0 * np.pi)  # exterior turn at corner k, in (0, pi)
        m = max(1, int(np.ceil(phi / max_turn)))
        theta = phi / m
        a = a0 + (np.arange(m) + 0.5) * theta
        out.append(P[k] + c / np.cos(0.5 * theta) * np.c_[np.cos(a), np.sin(a)])
    return np.concatenate(out)


def segment_clearance(p0: np.ndarray, p1: np.ndarray, obstacles: Sequence[Obstacle] | ObstacleSet) -> np.ndarray:
    """(E,) the least distance from each segment p0[e]-p1[e] to any obstacle (0 where they meet; inf without)."""
    S = ObstacleSet.of(obstacles)
    p0 = np.asarray(p0, dtype=float).reshape(-1, 2)
    p1 = np.asarray(p1, dtype=float).reshape(-1, 2)
    out = np.full(len(p0), np.inf)
    for k in range(len(S)):
        dc = _point_segment_distance(S.center[k][None], p0, p1)
        cand = np.flatnonzero(dc - S.bound[k] < out)  # the bounding disc cannot do better elsewhere
        if cand.size == 0:
            continue
        a, b = p0[cand], p1[cand]
        if S.is_circle[k]:
            dist = np.maximum(dc[cand] - S.radius[k], 0.0)
        else:
            dist = _segment_polygon_distance(a, b, S, k)
        out[cand] = np.minimum(out[cand], dist)
    return out


def segments_clear(p0: np.ndarray, p1: np.ndarray, obstacles: Sequence[Obstacle] | ObstacleSet,
                   need: np.ndarray | float) -> np.ndarray:
    """(E,) True where segment p0[e]-p1[e] keeps >= need[e] from every obstacle (exact, pruned by bounding discs)."""
    S = ObstacleSet.of(obstacles)
    p0 = np.asarray(p0, dtype=float).reshape(-1, 2)
    p1 = np.asarray(p1, dtype=float).reshape(-1, 2)
    need = np.broadcast_to(np.asarray(need, dtype=float), (len(p0),))
    ok = np.ones(len(p0), dtype=bool)
    for k in range(len(S)):
        live = np.flatnonzero(ok)
        if live.size == 0:
            break
        dc = _point_segment_distance(S.center[k][None], p0[live], p1[live])
        near = dc - S.bound[k] < need[live]  # farther than the bounding disc: clear of k
        cand = live[near]
        if cand.size == 0:
            continue
        if S.is_circle[k]:
            dist = dc[near] - S.radius[k]
        else:
            dist = _segment_polygon_distance(p0[cand], p1[cand], S, k)
        ok[cand] = dist >= need[cand]
    return ok


def _point_segment_distance(x: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Distance from points x (broadcast) to segments a-b, (E,)."""
    d = b - a
    dd = np.sum(d * d, axis=-1)
    t = np.clip(np.sum((x - a) * d, axis=-1) / np.where(dd > 0, dd, 1.0), 0.0, 1.0)
    return np.linalg.norm(x - (a + t[..., None] * d), axis=-1)


def _segment_polygon_distance(a: np.ndarray, b: np.ndarray, S: ObstacleSet, k: int) -> np.ndarray:
    """Exact distance from segments a-b (E, 2) to convex polygon k of ``S`` (0 where they meet)."""
    ne = int(S.n_edges[k])
    V = S.edge_a[k, :ne]  # (V, 2) corners
    N = S.edge_n[k, :ne]  # (V, 2) outward normals
    on_n = V @ N.T  # (V, V): corner projections on each edge normal
    hi_n, lo_n = on_n.max(axis=0), on_n.min(axis=0)
    # separating axis test: the polygon's edge normals, and the segment's own normal
    pa, pb = a @ N.T, b @ N.T  # (E, V)
    sep = np.any((np.minimum(pa, pb) > hi_n[None]) | (np.maximum(pa, pb) < lo_n[None]), axis=1)
    m = np.stack([-(b - a)[:, 1], (b - a)[:, 0]], axis=1)  # (E, 2), zero for a point (then no separation)
    proj = m @ V.T  # (E, V)
    s0 = np.sum(m * a, axis=1)
    sep |= (s0 < proj.min(axis=1)) | (s0 > proj.max(axis=1))
    E = len(a)
    idx = np.full(E, k, dtype=np.int64)
    d_end = np.minimum(proximity_pairs(a, idx, S).distance, proximity_pairs(b, idx, S).distance)
    d_corner = _point_segment_distance(V[None, :, :], a[:, None, :], b[:, None, :]).min(axis=1)  # (E,)
    return np.where(sep, np.maximum(np.minimum(d_end, d_corner), 0.0), 0.0)


@dataclass(frozen=True)
class RouteGraph:
    """The visibility graph of one clearance: nodes, all-pairs shortest distances and predecessors."""

    obstacles: ObstacleSet
    clearance: float
    nodes: np.ndarray  # (V, 2)
    dist: np.ndarray  # (V, V) shortest path length through the graph, inf if unconnected
    pred: np.ndarray  # (V, V) predecessor of j on the shortest path from i (-9999 = none)

    @classmethod
    def build(cls, obstacles: Sequence[Obstacle] | ObstacleSet, clearance: float,
              bounds: tuple[Sequence[float], Sequence[float]] | None = None,
              max_turn: float = MAX_TURN) -> "RouteGraph":
        S = ObstacleSet.of(obstacles)
        c = float(clearance)
        need = c * (1.0 - _TOL) - 1e-12
        pts = [inflated_corners(o, c, max_turn) for o in S.obstacles]
        nodes = np.concatenate(pts) if pts else np.zeros((0, 2))
        if len(nodes):
            i, k = np.divmod(np.arange(len(nodes) * len(S)), len(S))
            sd = proximity_pairs(nodes[i], k, S).distance.reshape(len(nodes), len(S))
            keep = np.all(sd >= need, axis=1)
            if bounds is not None:
                lo, hi = np.asarray(bounds[0], dtype=float), np.asarray(bounds[1], dtype=float)
                keep &= np.all((nodes >= lo + c) & (nodes <= hi - c), axis=1)
            nodes = nodes[keep]
        V = len(nodes)
        w = np.zeros((V, V))
        if V > 1:
            iu, ju = np.triu_indices(V, 1)
            ok = segments_clear(nodes[iu], nodes[ju], S, need)
            length = np.linalg.norm(nodes[iu] - nodes[ju], axis=1)
            w[iu[ok], ju[ok]] = length[ok]
            w[ju[ok], iu[ok]] = length[ok]
        if V:
            dist, pred = shortest_path(w, method="D", directed=False, return_predecessors=True)
        else:
            dist, pred = np.zeros((0, 0)), np.zeros((0, 0), dtype=np.int64)
        return cls(S, c, nodes, dist, pred)

    def route(self, start: Sequence[float], goal: Sequence[float]) -> np.ndarray | None:
        """(W, 2) waypoints strictly between ``start`` and ``goal`` (W = 0: straight), or None if no route."""
        s = np.asarray(start, dtype=float).reshape(2)
        g = np.asarray(goal, dtype=float).reshape(2)
        S, c = self.obstacles, self.clearance
        if len(S) == 0:
            return np.zeros((0, 2))
        own = np.min(proximity_pairs(np.repeat(np.stack([s, g]), len(S), axis=0),
                                     np.tile(np.arange(len(S)), 2), S).distance.reshape(2, len(S)), axis=1)
        if np.any(own <= 0.0):
            return None
        need_s = min(c, float(own[0])) * (1.0 - _TOL) - 1e-12
        need_g = min(c, float(own[1])) * (1.0 - _TOL) - 1e-12
        if segments_clear(s[None], g[None], S, min(need_s, need_g))[0]:
            return np.zeros((0, 2))
        V = len(self.nodes)
        if V == 0:
            return None
        seen_s = segments_clear(np.broadcast_to(s, (V, 2)), self.nodes, S, need_s)
        seen_g = segments_clear(self.nodes, np.broadcast_to(g, (V, 2)), S, need_g)
        a, b = np.flatnonzero(seen_s), np.flatnonzero(seen_g)
        if a.size == 0 or b.size == 0:
            return None
        total = (np.linalg.norm(self.nodes[a] - s, axis=1)[:, None] + self.dist[np.ix_(a, b)]
                 + np.linalg.norm(self.nodes[b] - g, axis=1)[None, :])
        flat = int(np.argmin(total))
        if not np.isfinite(total.flat[flat]):
            return None
        ia, ib = a[flat // len(b)], b[flat % len(b)]
        path = [ib]
        while path[-1] != ia:
            path.append(int(self.pred[ia, path[-1]]))
        return self.nodes[path[::-1]].copy()


def shortcut(points: np.ndarray, obstacles: Sequence[Obstacle] | ObstacleSet, need: float) -> np.ndarray:
    """The path ``points`` (P, 2) with every point dropped that a straight segment keeping >= ``need``
    from every obstacle can skip (greedy, farthest first); the first and last points are kept."""
    pts = np.asarray(points, dtype=float).reshape(-1, 2)
    S = ObstacleSet.of(obstacles)
    keep = [0]
    while keep[-1] < len(pts) - 1:
        i = keep[-1]
        later = np.arange(i + 1, len(pts))
        ok = segments_clear(np.broadcast_to(pts[i], (len(later), 2)), pts[later], S, need)
        ok[0] = True  # the path's own next leg (kept even when it only keeps the start's own clearance)
        keep.append(int(later[np.flatnonzero(ok)[-1]]))
    return pts[keep]


def current_targets(waypoints: Sequence[np.ndarray], index: np.ndarray, goals: np.ndarray) -> np.ndarray:
    """(N, 2) what each agent steers to: waypoints[i][index[i]], or goals[i] once they are all passed."""
    g = np.asarray(goals, dtype=float).reshape(-1, 2)
    out = g.copy()
    for i, (w, k) in enumerate(zip(waypoints, np.asarray(index))):
        if k < len(w):
            out[i] = np.asarray(w, dtype=float).reshape(-1, 2)[k]
    return out


def advance_waypoints(points: np.ndarray, waypoints: Sequence[np.ndarray], index: np.ndarray, goals: np.ndarray,
                      switch_radius: np.ndarray | float, clearance: np.ndarray | float,
                      obstacles: Sequence[Obstacle] | ObstacleSet) -> np.ndarray:
    """(N,) the waypoint index of every agent after this step (module doc, "Following").

    ``points`` (N, 2) controlled points; ``waypoints[i]`` (W_i, 2); ``index`` (N,) the current one
    (W_i = all passed); ``clearance`` (N,) the obstacle rows' inflation R.
    """
    x = np.asarray(points, dtype=float).reshape(-1, 2)
    n = len(x)
    idx = np.array(index, dtype=np.int64, copy=True)
    rs = np.broadcast_to(np.asarray(switch_radius, dtype=float), (n,))
    c = np.broadcast_to(np.asarray(clearance, dtype=float), (n,))
    S = ObstacleSet.of(obstacles)
    wps = [np.asarray(w, dtype=float).reshape(-1, 2) for w in waypoints]
    live = np.ones(n, dtype=bool)
    while True:
        here = current_targets(wps, idx, goals)
        cand = live & (idx < np.array([len(w) for w in wps])) & (np.linalg.norm(x - here, axis=1) <= rs)
        if not np.any(cand):
            return idx
        nxt = current_targets(wps, idx + 1, goals)
        ii = np.flatnonzero(cand)
        ok = segments_clear(x[ii], nxt[ii], S, c[ii]) if len(S) else np.ones(len(ii), dtype=bool)
        idx[ii[ok]] += 1
        live[ii[~ok]] = False


def route_points(start: Sequence[float], waypoints: np.ndarray | Sequence, goal: Sequence[float]) -> np.ndarray:
    """(K + 2, 2) the polyline start -> waypoints -> goal."""
    return np.vstack([np.asarray(start, float).reshape(1, 2), np.asarray(waypoints, float).reshape(-1, 2),
                      np.asarray(goal, float).reshape(1, 2)])


def path_length(start: Sequence[float], waypoints: np.ndarray, goal: Sequence[float]) -> float:
    """Length of the polyline start -> waypoints -> goal, m."""
    pts = route_points(start, waypoints, goal)
    return float(np.sum(np.linalg.norm(np.diff(pts, axis=0), axis=1)))


def plan_routes(starts: np.ndarray, goals: np.ndarray, clearances: np.ndarray | float,
                obstacles: Sequence[Obstacle] | ObstacleSet,
                bounds: tuple[Sequence[float], Sequence[float]] | None = None,
                source: str = "", keys: Sequence[str] | None = None,
                min_clearances: np.ndarray | float | None = None, start_note: str = "") -> list[np.ndarray]:
    """Waypoints for every agent (one graph per distinct clearance); SceneError naming ``keys[i]``
    (default ``agents[i].route``) when agent i has no route.

    ``starts`` and ``goals`` are (N, 2) controlled-point positions; ``clearances`` (N,) or scalar;
    ``min_clearances`` (N,) or scalar, when given, shortcuts each route down to that clearance;
    ``start_note`` follows the start's coordinates in the no-route message (what that point is).
    """
    s = np.asarray(starts, dtype=float).reshape(-1, 2)
    g = np.asarray(goals, dtype=float).reshape(-1, 2)
    n = len(s)
    c = np.broadcast_to(np.asarray(clearances, dtype=float), (n,))
    S = ObstacleSet.of(obstacles)
    graphs: dict[float, RouteGraph] = {}
    out: list[np.ndarray] = []
    inside_s, inside_g = (nearest_clearance(p, 0.0, S) for p in (s, g))
    for i in range(n):
        ci = float(c[i])
        key = keys[i] if keys is not None else f"agents[{i}].route"
        for what, (clear, which), p in (("start", inside_s, s[i]), ("goal", inside_g, g[i])):
            if clear[i] <= 0.0:
                raise SceneError(source, key, f"the {what} ({p[0]:g}, {p[1]:g}) is inside obstacle "
                                              f"{label(S.obstacles, int(which[i]))}: move it out")
        if ci not in graphs:
            graphs[ci] = RouteGraph.build(S, ci, bounds)
        w = graphs[ci].route(s[i], g[i])
        if w is None:
            raise SceneError(source, key, f"no route from ({s[i, 0]:g}, {s[i, 1]:g}){start_note} to ({g[i, 0]:g}, {g[i, 1]:g}) "
                                          f"keeps {ci:.3g} m (body radius + lookahead + margin) from every obstacle"
                                          f"{' inside the workspace' if bounds is not None else ''}: widen the gap, "
                                          "move the start or goal, or give waypoints")
        if min_clearances is not None and len(w):
            need = float(np.broadcast_to(np.asarray(min_clearances, dtype=float), (n,))[i])
            w = shortcut(np.vstack([s[i], w, g[i]]), S, need)[1:-1]
        out.append(w)
    return out
