"""Who is near whom: the compiled pair searches of the loop (sensing and the safety metrics).

Every function returns exactly what the k-d tree code it replaced returned (same pairs, same
order, same distances to the bit): a pair (i, j) is within radius r when
``(x_i - x_j)^2 + (y_i - y_j)^2 <= r^2``, the distance is the square root of that sum, and
minima are order-free.  Only the cost changes: one compiled call per query instead of a tree
build plus a dozen numpy calls, and a uniform grid (cells at least r wide, so a pair within r
lies in the same or an adjacent cell) instead of a tree, so the cost is O(N) at fixed density.

* :func:`directed_pairs`: every (i, j), j inside i's own radius, sorted by (i, j);
* :func:`undirected_pairs`: every i < j within one radius, sorted by (i, j);
* :func:`nearest_distances`: each point's distance to its nearest other point (inf alone);
* :func:`substep_minima`: for the pairs within a radius at a control step, the minimum centre
  distance over a period's physics substeps, split into pairs with / without an avoiding agent.

Small fleets (``N <= BRUTE_FORCE_N``) compare every pair; the grid is not worth building there.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

BRUTE_FORCE_N = 64  # at most this many points: every pair is compared
MAX_CELLS_PER_POINT = 4  # grid cells are widened until there are at most this many per point (+1024)

_NO_RADII = np.zeros(0)

__all__ = ["directed_pairs", "undirected_pairs", "nearest_distances", "substep_minima", "warm_up", "BRUTE_FORCE_N"]


@njit(cache=True)
def _grid(x: np.ndarray, cell: float) -> tuple:
    """Points sorted by cell: (order, start offset of each cell in order, cell of each point cx, cy, nx, ny,
    the cell width: ``cell`` or wider)."""
    n = x.shape[0]
    x0, y0, x1, y1 = x[0, 0], x[0, 1], x[0, 0], x[0, 1]
    for i in range(1, n):
        x0, x1 = min(x0, x[i, 0]), max(x1, x[i, 0])
        y0, y1 = min(y0, x[i, 1]), max(y1, x[i, 1])
    while True:  # widen the cells until the grid is at most a few cells per point
        nx = int((x1 - x0) / cell) + 1
        ny = int((y1 - y0) / cell) + 1
        if nx * ny <= MAX_CELLS_PER_POINT * n + 1024:
            break
        cell *= 2.0
    cx = np.empty(n, np.int64)
    cy = np.empty(n, np.int64)
    count = np.zeros(nx * ny + 1, np.int64)
    for i in range(n):
        a = min(int((x[i, 0] - x0) / cell), nx - 1)
        b = min(int((x[i, 1] - y0) / cell), ny - 1)
        cx[i], cy[i] = a, b
        count[a * ny + b + 1] += 1
    for c in range(nx * ny):
        count[c + 1] += count[c]
    start = count.copy()
    order = np.empty(n, np.int64)
    for i in range(n):  # in index order within each cell
        c = cx[i] * ny + cy[i]
        order[count[c]] = i
        count[c] += 1
    return order, start, cx, cy, nx, ny, cell


@njit(cache=True)
def _insertion_sort(a: np.ndarray, lo: int, hi: int) -> None:
    for k in range(lo + 1, hi):
        v = a[k]
        m = k - 1
        while m >= lo and a[m] > v:
            a[m + 1] = a[m]
            m -= 1
        a[m + 1] = v


@njit(cache=True)
def _pairs(x: np.ndarray, radius: np.ndarray, r_max: float, directed: bool) -> np.ndarray:
    """(P, 2) pairs sorted by (i, j): directed (j inside radius[i], r_max = max radius when
    negative) or i < j (within r_max)."""
    n = x.shape[0]
    if r_max < 0:
        r_max = radius.max()
    r2max = r_max * r_max
    cap = 16 * n + 16
    out_j = np.empty(cap, np.int64)
    out_i = np.empty(cap, np.int64)
    p = 0
    brute = n <= BRUTE_FORCE_N
    if not brute:
        order, start, cx, cy, nx, ny, _ = _grid(x, r_max)
    for i in range(n):
        first = p
        r2 = radius[i] * radius[i] if directed else r2max
        if brute:
            lo_j = 0 if directed else i + 1
            for j in range(lo_j, n):
                if j == i:
                    continue
                dx = x[i, 0] - x[j, 0]
                dy = x[i, 1] - x[j, 1]
                d2 = dx * dx + dy * dy
                if d2 <= r2max and d2 <= r2:
                    if p == cap:
                        cap *= 2
                        out_i = np.concatenate((out_i, np.empty(cap - out_i.size, np.int64)))
                        out_j = np.concatenate((out_j, np.empty(cap - out_j.size, np.int64)))
                    out_i[p] = i
                    out_j[p] = j
                    p += 1
        else:
            for a in range(max(cx[i] - 1, 0), min(cx[i] + 2, nx)):
                for b in range(max(cy[i] - 1, 0), min(cy[i] + 2, ny)):
                    c = a * ny + b
                    for k in range(start[c], start[c + 1]):
                        j = order[k]
                        if j == i or (not directed and j < i):
                            continue
                        dx = x[i, 0] - x[j, 0]
                        dy = x[i, 1] - x[j, 1]
                        d2 = dx * dx + dy * dy
                        if d2 <= r2max and d2 <= r2:
                            if p == cap:
                                cap *= 2
                                out_i = np.concatenate((out_i, np.empty(cap - out_i.size, np.int64)))
                                out_j = np.concatenate((out_j, np.empty(cap - out_j.size, np.int64)))
                            out_i[p] = i
                            out_j[p] = j
                            p += 1
            _insertion_sort(out_j, first, p)
    out = np.empty((p, 2), np.int64)
    for k in range(p):
        out[k, 0] = out_i[k]
        out[k, 1] = out_j[k]
    return out


def directed_pairs(points: np.ndarray, radius: np.ndarray) -> np.ndarray:
    """(P, 2) int64 directed pairs (i, j), j != i with |x_i - x_j| <= radius[i], sorted by (i, j)."""
    x = np.ascontiguousarray(points, dtype=np.float64)
    if x.shape[0] < 2:
        return np.zeros((0, 2), dtype=np.int64)
    return _pairs(x, np.ascontiguousarray(radius, dtype=np.float64), -1.0, True)


def undirected_pairs(points: np.ndarray, radius: float) -> np.ndarray:
    """(P, 2) int64 pairs i < j with |x_i - x_j| <= radius, sorted by (i, j)."""
    x = np.ascontiguousarray(points, dtype=np.float64)
    if x.shape[0] < 2:
        return np.zeros((0, 2), dtype=np.int64)
    return _pairs(x, _NO_RADII, float(radius), False)


@njit(cache=True)
def _nearest_brute(x: np.ndarray) -> np.ndarray:
    n = x.shape[0]
    best = np.full(n, np.inf)
    for i in range(n):
        for j in range(i + 1, n):
            dx = x[i, 0] - x[j, 0]
            dy = x[i, 1] - x[j, 1]
            d2 = dx * dx + dy * dy
            if d2 < best[i]:
                best[i] = d2
            if d2 < best[j]:
                best[j] = d2
    return np.sqrt(best)


@njit(cache=True)
def _nearest_grid(x: np.ndarray, cell: float) -> np.ndarray:
    """Ring search on the grid: widen the square of cells until no closer point can lie outside it."""
    n = x.shape[0]
    order, start, cx, cy, nx, ny, w = _grid(x, cell)
    best = np.full(n, np.inf)
    for i in range(n):
        b2 = np.inf
        ring = 0
        while True:
            for a in range(cx[i] - ring, cx[i] + ring + 1):
                if a < 0 or a >= nx:
                    continue
                edge_a = a == cx[i] - ring or a == cx[i] + ring
                for b in range(cy[i] - ring, cy[i] + ring + 1):
                    if b < 0 or b >= ny:
                        continue
                    if not edge_a and b != cy[i] - ring and b != cy[i] + ring:
                        continue  # inside the ring: already searched
                    c = a * ny + b
                    for k in range(start[c], start[c + 1]):
                        j = order[k]
                        if j == i:
                            continue
                        dx = x[i, 0] - x[j, 0]
                        dy = x[i, 1] - x[j, 1]
                        d2 = dx * dx + dy * dy
                        if d2 < b2:
                            b2 = d2
            # every point outside the searched square is at least ring * w away, w = the cell width
            if ring >= nx and ring >= ny:
                break
            if b2 <= (ring * w) * (ring * w):
                break
            ring += 1
        best[i] = b2
    return np.sqrt(best)


def nearest_distances(points: np.ndarray, cell: float = 2.0) -> np.ndarray:
    """(N,) distance from each point to its nearest other point (inf when alone).

    ``cell``: grid cell width (m) for N > ``BRUTE_FORCE_N``, about the typical spacing."""
    x = np.ascontiguousarray(points, dtype=np.float64)
    n = x.shape[0]
    if n < 2:
        return np.full(n, np.inf)
    if n <= BRUTE_FORCE_N:
        return _nearest_brute(x)
    return _nearest_grid(x, float(cell))


@njit(cache=True)
def _substep_minima(sub: np.ndarray, pi: np.ndarray, pj: np.ndarray, avoids: np.ndarray) -> tuple:
    cov = np.inf
    unc = np.inf
    for k in range(pi.size):
        i, j = pi[k], pj[k]
        d = np.inf
        for s in range(sub.shape[0]):
            dx = sub[s, i, 0] - sub[s, j, 0]
            dy = sub[s, i, 1] - sub[s, j, 1]
            v = math.sqrt(dx * dx + dy * dy)
            if v < d:
                d = v
        if avoids[i] or avoids[j]:
            if d < cov:
                cov = d
        elif d < unc:
            unc = d
    return cov, unc


def warm_up() -> None:
    """Load (or compile, the first time) every kernel here, so that a run's first step does not pay it."""
    x = np.array([[0.0, 0.0], [1.0, 0.0], [0.0, 3.0]])
    big = np.stack([np.arange(BRUTE_FORCE_N + 1, dtype=float), np.zeros(BRUTE_FORCE_N + 1)], axis=1)
    for pts in (x, big):
        directed_pairs(pts, np.full(len(pts), 1.5))
        undirected_pairs(pts, 1.5)
        nearest_distances(pts)
    substep_minima(x[None], np.array([[0, 1]], dtype=np.int64), np.ones(3, dtype=bool))


def substep_minima(substep_centres: np.ndarray, pairs: np.ndarray, avoids: np.ndarray) -> tuple[float, float]:
    """(covered, uncovered): the minimum over ``pairs`` (M, 2) and over the substeps (S, N, 2) of the
    centre distance, for pairs with at least one avoiding agent and for the others (inf: none)."""
    if pairs.shape[0] == 0:
        return math.inf, math.inf
    sub = np.ascontiguousarray(substep_centres, dtype=np.float64)
    return _substep_minima(sub, np.ascontiguousarray(pairs[:, 0]), np.ascontiguousarray(pairs[:, 1]),
                           np.ascontiguousarray(avoids, dtype=np.bool_))
