"""Static obstacles in the plane: circles, rotated boxes and convex polygons (pure numpy).

Shapes (frozen, validated on construction, each with an optional unique ``name``):

* :class:`Circle` ``(center, radius)``;
* :class:`Box` ``(center, size, angle)``: ``size`` = full width and height (m), rotated by
  ``angle`` (rad, counter-clockwise) about its centre;
* :class:`Polygon` ``(points)``: a strictly convex polygon, given clockwise or
  counter-clockwise, stored counter-clockwise.

Geometry, for a closed convex set O with boundary dO:

* signed distance sd(x) = dist(x, dO) outside O, -dist(x, dO) inside;
* closest point p*(x): the point of dO nearest x;
* outward unit normal n(x) = (x - p*)/|x - p*| outside; on or inside O, the outward normal of
  the nearest edge (polygons) or radial direction (circles).

sd is convex and 1-Lipschitz, C^1 outside O with gradient n, and for every x and y

    sd(y) >= sd(x) + n(x) . (y - x)                                   (supporting half-plane)

(outside: O lies in {n . (z - p*) <= 0}; inside a polygon sd = max_e (n_e . x - c_e)).  The
obstacle barrier rows (control/obstacle_rows.py) rest on this inequality.  Boxes are polygons
with four corners, so every formula for polygons is exact for boxes too.

:class:`ObstacleSet` packs a tuple of shapes into padded arrays once; :func:`proximity`
(points x obstacles) and :func:`proximity_pairs` (given pairs) evaluate sd, p* and n
vectorised.  :func:`body_clearance` / :func:`nearest_clearance` give a disc body's clearance
sd(centre) - radius; :func:`point_clear` checks starts, goals and waypoints.  The scene's
``[[obstacles]]`` array is read by :mod:`ftcbf_mj.obstacle_toml` with the validators here
(:func:`read_point`, :func:`read_number`, :func:`read_name`, :func:`convex_ccw`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Sequence, Union

import numpy as np

from .errors import SceneError

MAX_COORDINATE = 1e6  # m, the scene reader's bound on any coordinate (squares must not overflow)
_REL_TOL = 1e-9  # relative tolerance of the degeneracy tests (repeated / collinear points)
_CHUNK = 1 << 16  # points per block in the clearance helpers (bounds temporary memory)


# --------------------------------------------------------------------------- shapes


def read_point(value: Any, source: str, key: str) -> tuple[float, float]:
    """Two finite numbers within +-MAX_COORDINATE, else SceneError naming ``key``."""
    if isinstance(value, np.ndarray):
        value = value.tolist()
    if not isinstance(value, (list, tuple)) or len(value) != 2:
        raise SceneError(source, key, f"must be 2 numbers [x, y], got {show(value)}")
    out = []
    for v in value:
        if isinstance(v, bool) or not isinstance(v, (int, float, np.integer, np.floating)):
            raise SceneError(source, key, f"must be 2 numbers [x, y], got {show(value)}")
        v = float(v)
        if not math.isfinite(v):
            raise SceneError(source, key, f"must be 2 finite numbers [x, y] within +-{MAX_COORDINATE:g} m, got {show(value)}")
        if abs(v) > MAX_COORDINATE:
            raise SceneError(source, key, f"must be within +-{MAX_COORDINATE:g} m, got {v:g}")
        out.append(v)
    return (out[0], out[1])


def read_number(value: Any, source: str, key: str, *, positive: bool) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
        raise SceneError(source, key, f"must be a number, got {show(value)}")
    v = float(value)
    if not math.isfinite(v):
        raise SceneError(source, key, f"must be a finite number{' > 0' if positive else ''} within +-{MAX_COORDINATE:g} m, got {v}")
    if positive and not v > 0:
        raise SceneError(source, key, f"must be > 0 m, got {v:g}")
    if abs(v) > MAX_COORDINATE:
        raise SceneError(source, key, f"must be within +-{MAX_COORDINATE:g}, got {v:g}")
    return v


def read_name(value: Any, source: str, key: str) -> str | None:
    if value is None:
        return None
    if not isinstance(value, str) or not value.strip():
        raise SceneError(source, key, f"must be a non-empty string, got {show(value)}")
    return value


def convex_ccw(points: Any, source: str = "", key: str = "polygon.points") -> tuple[tuple[float, float], ...]:
    """The polygon's corners counter-clockwise, or SceneError naming ``key`` and the fix.

    Accepts either orientation.  Rejects fewer than 3 points, repeated points, three
    consecutive collinear points (zero turn), a turn the other way (not convex) and a
    boundary that winds more than once (self-intersecting).  Tolerances are relative to the
    polygon's size (1e-9).
    """
    if isinstance(points, np.ndarray):
        points = points.tolist()
    if not isinstance(points, (list, tuple)):
        raise SceneError(source, key, f"must be an array of [x, y] corners, got {show(points)}")
    if len(points) < 3:
        raise SceneError(source, key, f"needs at least 3 corners [x, y], got {len(points)}")
    P = np.array([read_point(p, source, f"{key}[{k}]") for k, p in enumerate(points)])
    n = len(P)
    scale = float(np.max(np.ptp(P, axis=0))) or 1.0
    gaps = np.linalg.norm(P[:, None] - P[None], axis=2)
    same = np.argwhere(np.triu(gaps <= _REL_TOL * scale, 1))
    if len(same):
        a, b = (int(v) for v in same[0])
        raise SceneError(source, key, f"points[{a}] and points[{b}] are the same corner {xy(P[a])}: "
                                      "remove the repeat")
    e_in = P - np.roll(P, 1, axis=0)  # edge arriving at corner k
    e_out = np.roll(P, -1, axis=0) - P  # edge leaving corner k
    cross = e_in[:, 0] * e_out[:, 1] - e_in[:, 1] * e_out[:, 0]
    dot = np.sum(e_in * e_out, axis=1)
    flat = np.abs(cross) <= _REL_TOL * np.linalg.norm(e_in, axis=1) * np.linalg.norm(e_out, axis=1)
    if np.any(flat):
        k = int(np.flatnonzero(flat)[0])
        raise SceneError(source, key, f"points[{(k - 1) % n}], points[{k}], points[{(k + 1) % n}] are collinear "
                                      f"(degenerate corner {xy(P[k])}): remove points[{k}]")
    area2 = float(np.sum(P[:, 0] * np.roll(P[:, 1], -1) - np.roll(P[:, 0], -1) * P[:, 1]))
    sign = 1.0 if area2 > 0 else -1.0
    bad = sign * cross < 0
    if np.any(bad):
        k = int(np.flatnonzero(bad)[0])
        raise SceneError(source, key, f"is not convex: it turns the other way at points[{k}] {xy(P[k])}; "
                                      "give the corners of a convex polygon in order (split a concave shape "
                                      "into several [[obstacles]])")
    turning = float(np.sum(np.arctan2(sign * cross, dot)))
    if turning > 3.0 * math.pi:
        raise SceneError(source, key, "crosses itself (its boundary winds around more than once): "
                                      "give the corners of a convex polygon in order around it")
    if sign < 0:
        P = P[::-1]
    return tuple((float(x), float(y)) for x, y in P)


@dataclass(frozen=True)
class Circle:
    """A disc: {x : |x - center| <= radius}."""

    center: tuple[float, float]
    radius: float
    name: str | None = None

    def __post_init__(self) -> None:
        object.__setattr__(self, "center", read_point(self.center, "", "circle.center"))
        object.__setattr__(self, "radius", read_number(self.radius, "", "circle.radius", positive=True))
        object.__setattr__(self, "name", read_name(self.name, "", "name"))


@dataclass(frozen=True)
class Box:
    """A rectangle of full ``size`` = (width, height) centred at ``center``, rotated by ``angle`` rad."""

    center: tuple[float, float]
    size: tuple[float, float]
    angle: float = 0.0
    name: str | None = None

    def __post_init__(self) -> None:
        object.__setattr__(self, "center", read_point(self.center, "", "box.center"))
        size = read_point(self.size, "", "box.size")
        if not (size[0] > 0 and size[1] > 0):
            raise SceneError("", "box.size", f"must be 2 numbers > 0 (full width, height in m), got {xy(size)}")
        object.__setattr__(self, "size", size)
        object.__setattr__(self, "angle", read_number(self.angle, "", "box.angle", positive=False))
        object.__setattr__(self, "name", read_name(self.name, "", "name"))

    def corners(self) -> np.ndarray:
        """(4, 2) corners, counter-clockwise."""
        w, h = 0.5 * self.size[0], 0.5 * self.size[1]
        local = np.array([[-w, -h], [w, -h], [w, h], [-w, h]])
        c, s = math.cos(self.angle), math.sin(self.angle)
        return local @ np.array([[c, s], [-s, c]]) + np.asarray(self.center)


@dataclass(frozen=True)
class Polygon:
    """A strictly convex polygon; ``points`` are stored counter-clockwise whatever the input order."""

    points: tuple[tuple[float, float], ...]
    name: str | None = None

    def __post_init__(self) -> None:
        object.__setattr__(self, "points", convex_ccw(self.points, "", "polygon.points"))
        object.__setattr__(self, "name", read_name(self.name, "", "name"))

    def corners(self) -> np.ndarray:
        """(V, 2) corners, counter-clockwise."""
        return np.array(self.points, dtype=float)


Obstacle = Union[Circle, Box, Polygon]


def obstacle_inflation(radius: np.ndarray, lookahead: np.ndarray, tracking_margin: np.ndarray,
                       extra: np.ndarray | float = 0.0) -> np.ndarray:
    """R = rho + l + tracking margin + extra, (N,) m: what a controlled point keeps from every obstacle
    so that its body (radius rho about a centre l behind it) clears it by the margin (control/obstacle_rows.py)."""
    return (np.asarray(radius, dtype=float) + np.asarray(lookahead, dtype=float)
            + np.asarray(tracking_margin, dtype=float) + np.asarray(extra, dtype=float))


def label(obstacles: Sequence[Obstacle], k: int) -> str:
    """How messages name obstacle ``k``: its name, else ``obstacles[k]``."""
    name = obstacles[k].name
    return repr(name) if name else f"obstacles[{k}]"


def outline(obstacle: Obstacle, segments: int = 64) -> np.ndarray:
    """Closed polyline (V + 1, 2) of the boundary, for drawing (circles: ``segments`` chords)."""
    if isinstance(obstacle, Circle):
        t = np.linspace(0.0, 2.0 * np.pi, int(segments) + 1)
        line = np.asarray(obstacle.center) + obstacle.radius * np.stack([np.cos(t), np.sin(t)], axis=1)
        line[-1] = line[0]
        return line
    c = obstacle.corners()
    return np.vstack([c, c[:1]])


# --------------------------------------------------------------------------- packed queries


@dataclass(frozen=True)
class Proximity:
    """sd, p* and n for a batch of points (leading shape ``S``)."""

    distance: np.ndarray  # S, signed distance to the boundary, m (negative inside)
    closest: np.ndarray  # S + (2,), closest boundary point
    normal: np.ndarray  # S + (2,), outward unit normal


@dataclass(frozen=True)
class ObstacleSet:
    """Obstacles as padded arrays, built once (:meth:`of`); queries are vectorised over pairs.

    Polygon k (boxes included) has edges a_e -> a_e + d_e, e < n_edges[k]; padding edges are
    the zero-length edge at corner 0 (never nearer than the real edges, never "outside").
    """

    obstacles: tuple[Obstacle, ...]
    is_circle: np.ndarray  # (K,) bool
    center: np.ndarray  # (K, 2) circle centre / polygon vertex mean
    radius: np.ndarray  # (K,) circle radius (0 for polygons)
    bound: np.ndarray  # (K,) radius of a disc about ``center`` containing the obstacle
    edge_a: np.ndarray  # (K, E, 2) edge start
    edge_d: np.ndarray  # (K, E, 2) edge vector
    edge_n: np.ndarray  # (K, E, 2) outward unit edge normal (0 on padding)
    n_edges: np.ndarray  # (K,) int

    @classmethod
    def of(cls, obstacles: "Sequence[Obstacle] | ObstacleSet") -> "ObstacleSet":
        if isinstance(obstacles, ObstacleSet):
            return obstacles
        obs = tuple(obstacles)
        for k, o in enumerate(obs):
            if not isinstance(o, (Circle, Box, Polygon)):
                raise SceneError("", f"obstacles[{k}]", f"must be a Circle, Box or Polygon, got {type(o).__name__}")
        K = len(obs)
        corners = [None if isinstance(o, Circle) else o.corners() for o in obs]
        E = max([len(c) for c in corners if c is not None], default=1)
        is_circle = np.array([isinstance(o, Circle) for o in obs], dtype=bool)
        center = np.zeros((K, 2))
        radius = np.zeros(K)
        bound = np.zeros(K)
        a = np.zeros((K, E, 2))
        d = np.zeros((K, E, 2))
        nrm = np.zeros((K, E, 2))
        ne = np.zeros(K, dtype=np.int64)
        for k, (o, c) in enumerate(zip(obs, corners)):
            if c is None:
                center[k], radius[k], bound[k] = o.center, o.radius, o.radius
                a[k] = o.center
                continue
            v = len(c)
            center[k] = c.mean(axis=0)
            bound[k] = float(np.max(np.linalg.norm(c - center[k], axis=1)))
            a[k] = c[0]
            a[k, :v] = c
            d[k, :v] = np.roll(c, -1, axis=0) - c
            length = np.linalg.norm(d[k, :v], axis=1)
            nrm[k, :v] = np.stack([d[k, :v, 1], -d[k, :v, 0]], axis=1) / length[:, None]
            ne[k] = v
        return cls(obs, is_circle, center, radius, bound, a, d, nrm, ne)

    def __len__(self) -> int:
        return len(self.obstacles)


def proximity_pairs(points: np.ndarray, index: np.ndarray, obstacles: "Sequence[Obstacle] | ObstacleSet") -> Proximity:
    """sd, p*, n of ``points[m]`` to obstacle ``index[m]``, (M,), exact for every shape."""
    S = ObstacleSet.of(obstacles)
    x = np.asarray(points, dtype=float).reshape(-1, 2)
    k = np.asarray(index, dtype=np.int64).reshape(-1)
    M = len(k)
    dist = np.empty(M)
    closest = np.empty((M, 2))
    normal = np.empty((M, 2))
    circ = S.is_circle[k] if M else np.zeros(0, dtype=bool)
    if np.any(circ):
        xc, kc = x[circ], k[circ]
        r = xc - S.center[kc]
        rn = np.linalg.norm(r, axis=1)
        at_centre = rn <= 0.0
        u = np.where(at_centre[:, None], np.array([1.0, 0.0]), r / np.where(at_centre, 1.0, rn)[:, None])
        dist[circ] = rn - S.radius[kc]
        normal[circ] = u
        closest[circ] = S.center[kc] + S.radius[kc, None] * u
    poly = ~circ
    if np.any(poly):
        xp, kp = x[poly], k[poly]
        a, d, en = S.edge_a[kp], S.edge_d[kp], S.edge_n[kp]  # (m, E, 2)
        rel = xp[:, None, :] - a  # (m, E, 2)
        dd = np.sum(d * d, axis=2)
        t = np.clip(np.sum(rel * d, axis=2) / np.where(dd > 0, dd, 1.0), 0.0, 1.0)
        foot = a + t[..., None] * d
        gap = xp[:, None, :] - foot
        g2 = np.sum(gap * gap, axis=2)
        e = np.argmin(g2, axis=1)
        rows = np.arange(len(kp))
        dmin = np.sqrt(g2[rows, e])
        inside = np.all(np.sum(rel * en, axis=2) <= 0.0, axis=1)  # on the inner side of every edge line
        p_star = foot[rows, e]
        edge_normal = en[rows, e]
        outward = ~inside & (dmin > 0.0)
        nvec = np.where(outward[:, None], gap[rows, e] / np.where(outward, dmin, 1.0)[:, None], edge_normal)
        dist[poly] = np.where(inside, -dmin, dmin)
        closest[poly] = p_star
        normal[poly] = nvec
    return Proximity(distance=dist, closest=closest, normal=normal)


def proximity(points: np.ndarray, obstacles: "Sequence[Obstacle] | ObstacleSet") -> Proximity:
    """sd, p*, n of every point to every obstacle: shapes (P, K), (P, K, 2), (P, K, 2)."""
    S = ObstacleSet.of(obstacles)
    x = np.asarray(points, dtype=float).reshape(-1, 2)
    P, K = len(x), len(S)
    pi, k = np.divmod(np.arange(P * K), K) if K else (np.zeros(0, np.int64), np.zeros(0, np.int64))
    q = proximity_pairs(x[pi], k, S)
    return Proximity(q.distance.reshape(P, K), q.closest.reshape(P, K, 2), q.normal.reshape(P, K, 2))


def signed_distance(points: np.ndarray, obstacles: "Sequence[Obstacle] | ObstacleSet") -> np.ndarray:
    """(P, K) signed distance of each point to each obstacle's boundary, m."""
    return proximity(points, obstacles).distance


def candidate_pairs(points: np.ndarray, reach: np.ndarray | float,
                    obstacles: "Sequence[Obstacle] | ObstacleSet") -> tuple[np.ndarray, np.ndarray]:
    """(point, obstacle) index pairs that may be within ``reach`` of each other (bounding discs):
    a superset of the pairs with sd <= reach, cheap to compute for many points."""
    S = ObstacleSet.of(obstacles)
    x = np.asarray(points, dtype=float).reshape(-1, 2)
    reach = np.broadcast_to(np.asarray(reach, dtype=float), (len(x),))
    if len(S) == 0 or len(x) == 0:
        return np.zeros(0, np.int64), np.zeros(0, np.int64)
    gap = np.linalg.norm(x[:, None, :] - S.center[None], axis=2) - S.bound[None]  # (P, K) <= sd
    i, k = np.nonzero(gap <= reach[:, None])
    return i.astype(np.int64), k.astype(np.int64)


def body_clearance(centres: np.ndarray, radii: np.ndarray | float,
                   obstacles: "Sequence[Obstacle] | ObstacleSet") -> np.ndarray:
    """Clearance sd(centre) - radius of disc bodies to every obstacle surface, shape (..., N, K).

    ``centres`` is (..., N, 2) and ``radii`` broadcasts to (N,); negative means overlap.
    """
    S = ObstacleSet.of(obstacles)
    c = np.asarray(centres, dtype=float)
    lead = c.shape[:-1]
    r = np.broadcast_to(np.asarray(radii, dtype=float), lead[-1:] if lead else ())
    flat = c.reshape(-1, 2)
    out = np.empty((len(flat), len(S)))
    for s in range(0, len(flat), max(1, _CHUNK // max(len(S), 1))):
        blk = flat[s : s + max(1, _CHUNK // max(len(S), 1))]
        out[s : s + len(blk)] = signed_distance(blk, S)
    return out.reshape(lead + (len(S),)) - np.asarray(r)[..., None]


def nearest_clearance(centres: np.ndarray, radii: np.ndarray | float,
                      obstacles: "Sequence[Obstacle] | ObstacleSet") -> tuple[np.ndarray, np.ndarray]:
    """Smallest body clearance over the obstacles and which obstacle gives it, both (..., N).

    Without obstacles: clearance +inf and index -1.
    """
    S = ObstacleSet.of(obstacles)
    c = np.asarray(centres, dtype=float)
    lead = c.shape[:-1]
    if len(S) == 0:
        return np.full(lead, np.inf), np.full(lead, -1, dtype=np.int64)
    cl = body_clearance(c, radii, S)
    k = np.argmin(cl, axis=-1)
    return np.take_along_axis(cl, k[..., None], axis=-1)[..., 0], k.astype(np.int64)


def point_clear(points: np.ndarray, radii: np.ndarray | float,
                obstacles: "Sequence[Obstacle] | ObstacleSet") -> np.ndarray:
    """(P,) True where a disc of ``radii`` about each point touches no obstacle (clearance > 0)."""
    clearance, _ = nearest_clearance(np.asarray(points, dtype=float).reshape(-1, 2), radii, obstacles)
    return clearance > 0.0


def overlaps(centres: np.ndarray, radii: np.ndarray | float,
             obstacles: "Sequence[Obstacle] | ObstacleSet") -> np.ndarray:
    """(M, 2) int pairs (body, obstacle) whose clearance is < 0, sorted by body then obstacle."""
    S = ObstacleSet.of(obstacles)
    x = np.asarray(centres, dtype=float).reshape(-1, 2)
    r = np.broadcast_to(np.asarray(radii, dtype=float), (len(x),))
    i, k = candidate_pairs(x, r, S)
    if len(i) == 0:
        return np.zeros((0, 2), dtype=np.int64)
    hit = proximity_pairs(x[i], k, S).distance - r[i] < 0.0
    return np.stack([i[hit], k[hit]], axis=1).astype(np.int64)


def xy(p: Any) -> str:
    """``(x, y)`` for messages."""
    return f"({float(p[0]):g}, {float(p[1]):g})"


def show(v: Any) -> str:
    """A value as messages quote it (repr, cut at 60 characters)."""
    s = repr(v)
    return s if len(s) <= 60 else s[:57] + "..."
