"""Planar set geometry for set-membership estimation: discs, lenses and template polygons.

Everything is vectorised over P sets and laid out component-major, so that every
elementwise operation runs on contiguous rows: points are (2, P), template values (K, P),
radii (P,).  numpy and numba, no other dependency.

Lens.  The smallest disc enclosing D(a, r_a) ∩ D(b, r_b) (``lens_disc``), with d = |b - a|,
u = (b - a)/d and x = (d^2 + r_a^2 - r_b^2) / (2 d) the signed distance from a to the chord
(the radical line):

* d > r_a + r_b: empty;
* d = 0: the smaller disc;
* x <= 0: D(a, r_a).  The lens contains the major arc of circle a (or all of disc a), and
  no disc smaller than r_a encloses more than a semicircle of a circle of radius r_a;
* x >= d: D(b, r_b), by symmetry;
* otherwise: centre a + x u, radius h = sqrt(r_a^2 - x^2), the disc on the chord as diameter.
  Both arcs beyond the chord are then minor arcs, whose sagitta is at most h, so they lie in it.

In every case the radius is at most min(r_a, r_b), and the centre lies in the lens.

Template polygons.  A convex set is over-approximated by K half-planes u_k . x <= h_k with
fixed outward normals u_k = (cos k D, sin k D), D = 2 pi / K, K even (its values h on a
template).  Minkowski sum with D(0, g) is h + g; intersection is min(h, h'); a disc D(z, r)
has template values u_k . z + r (the circumscribed K-gon).  All three are sound
over-approximations of the exact set operations.

Tightening (``tighten``).  By LP duality the support of P = {x : U x <= h} in direction u_k
is min { lambda . h : lambda >= 0, U^T lambda = u_k }, attained with at most two nonzero
multipliers (two equality constraints).  The normals u_{k-p}, u_{k+q} (p, q >= 1,
p + q < K/2) span u_k with u_k = alpha u_{k-p} + beta u_{k+q},
alpha = sin(q D) / sin((p + q) D), beta = sin(p D) / sin((p + q) D), so

    h*_k = min(h_k, min_{p, q} alpha h_{k-p} + beta h_{k+q})

is the exact support of a non-empty P, in one pass.  P is empty exactly when some width
h*_k + h*_{k+K/2} is negative (Farkas: in the plane an infeasibility certificate uses two
opposite normals or three normals, and the third is then covered by a pair above).  With
tight values every line touches P and its vertices are v_k = line_k ∩ line_{k+1}
(``adjacent_vertices``; some coincide where an edge has length 0).  ``vertex_disc`` encloses
them: centre c0 = (2/K) sum_k h_k u_k (the least-squares centre of the K/2 slabs; exactly z
for the template of a disc D(z, r)), radius max_k |v_k - c0|.

Compiled: each function is a numba loop over the sets doing the operations of the numpy code it
replaced, in the same order (the same values to the bit); the one exception is the centre c0,
a matrix product left to numpy (BLAS), since a compiled sum would round differently.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit

from .kernel_args import float_vector
from .solvers.kernel import nmin

__all__ = ["lens_disc", "Template", "make_template", "disc_support", "tighten", "empty_polygon",
           "adjacent_vertices", "vertex_centre", "vertex_disc", "halfplane_gap", "polygon_recursion"]


def lens_disc(a: np.ndarray, ra: np.ndarray, b: np.ndarray, rb: np.ndarray
              ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Smallest disc enclosing D(a, ra) ∩ D(b, rb): (centre (2, P), radius (P,), empty (P,)).

    ``a``, ``b`` are (2, P).  Where the intersection is empty the result is D(b, rb) with
    ``empty`` True.  An infinite radius stands for the whole plane.  Cases: module doc.
    """
    a = np.asarray(a, dtype=float)
    b = np.asarray(b, dtype=float)
    n = a.shape[1]
    return _lens_disc(a, float_vector(ra, n), b, float_vector(rb, n))


@njit(cache=True)
def _lens_disc(a, ra, b, rb):
    """:func:`lens_disc`, compiled: one pass over the P pairs (the only copy of the lens formulas)."""
    n = a.shape[1]
    c = np.empty((2, n))
    radius = np.empty(n)
    empty = np.empty(n, dtype=np.bool_)
    for p in range(n):
        ax, ay = a[0, p], a[1, p]
        bx, by = b[0, p], b[1, p]
        r_a, r_b = ra[p], rb[p]
        dx, dy = bx - ax, by - ay
        d = math.sqrt(dx * dx + dy * dy)
        fa, fb = math.isfinite(r_a), math.isfinite(r_b)
        fin = fa and fb
        ds = d if d > 0 else 1.0
        x = (d * d + r_a * r_a - r_b * r_b) / (2.0 * ds)
        if not fin:
            x = 0.0
        q = r_a * r_a - x * x
        rad = math.sqrt(q if (q >= 0.0 or q != q) else 0.0)  # np.maximum (NaN propagates)
        f = x / ds
        # d = 0 falls in the two cases below as well: x = (ra^2 - rb^2)/2 picks the smaller disc
        take_a = (fin and x <= 0.0) or (not fb and fa)
        take_b = (not take_a) and ((fin and x >= d) or not fa)
        e = fin and d > r_a + r_b
        take_b = take_b or e
        take_a = take_a and not e
        if take_a:
            c[0, p], c[1, p], radius[p] = ax, ay, r_a
        elif take_b:
            c[0, p], c[1, p], radius[p] = bx, by, r_b
        else:
            m = r_a if r_a <= r_b else r_b
            c[0, p], c[1, p] = ax + f * dx, ay + f * dy
            radius[p] = rad if rad <= m else m
        empty[p] = e
    return c, radius, empty


@dataclass(frozen=True)
class Template:
    """K fixed outward normals, the tightening combinations and the adjacent-line intersections."""

    normals: np.ndarray  # (K, 2)
    combo_a: np.ndarray  # (C, K) index k - p of each combination c for direction k
    combo_b: np.ndarray  # (C, K) index k + q
    alpha: np.ndarray  # (C,)
    beta: np.ndarray  # (C,)
    inverse: np.ndarray  # (2, 2, K): v_k = inverse[:, :, k] @ [h_k, h_{k+1}]
    next: np.ndarray  # (K,) index k + 1

    @property
    def sides(self) -> int:
        return int(self.normals.shape[0])


def make_template(sides: int) -> Template:
    """The regular template with ``sides`` (even, >= 4) normals at angles 2 pi k / sides."""
    if sides < 4 or sides % 2:
        raise ValueError(f"template sides must be even and >= 4, got {sides}")
    step = 2.0 * np.pi / sides
    ang = step * np.arange(sides)
    U = np.stack([np.cos(ang), np.sin(ang)], axis=1)
    pq = [(p, q) for p in range(1, sides // 2) for q in range(1, sides // 2) if p + q < sides // 2]
    k = np.arange(sides)[None, :]
    pa = np.array([p for p, _ in pq], dtype=np.int64).reshape(-1, 1)
    qb = np.array([q for _, q in pq], dtype=np.int64).reshape(-1, 1)
    alpha = np.array([np.sin(q * step) / np.sin((p + q) * step) for p, q in pq])
    beta = np.array([np.sin(p * step) / np.sin((p + q) * step) for p, q in pq])
    nxt = (np.arange(sides) + 1) % sides
    M = np.stack([U, U[nxt]], axis=1)  # (K, 2, 2): rows u_k, u_{k+1}
    inv = np.transpose(np.linalg.inv(M), (1, 2, 0)).copy()
    return Template(U, (k - pa) % sides, (k + qb) % sides, alpha, beta, inv, nxt)


def disc_support(z: np.ndarray, r: np.ndarray, t: Template) -> np.ndarray:
    """(K, P) template values of D(z, r), z (2, P): u_k . z + r."""
    z = np.asarray(z, dtype=float)
    return _disc_support(z, float_vector(r, z.shape[1]), t.normals)


@njit(cache=True)
def _disc_support(z, r, U):
    out = np.empty((U.shape[0], z.shape[1]))
    for k in range(U.shape[0]):
        for p in range(z.shape[1]):
            out[k, p] = U[k, 0] * z[0, p] + U[k, 1] * z[1, p] + r[p]
    return out


def tighten(h: np.ndarray, t: Template) -> np.ndarray:
    """(K, P) exact support values of {x : U x <= h} (where it is non-empty; module doc)."""
    return _tighten(np.asarray(h, dtype=float), t.combo_a, t.combo_b, t.alpha, t.beta)


@njit(cache=True)
def _tighten(h, combo_a, combo_b, alpha, beta):
    out = h.copy()
    for c in range(alpha.shape[0]):
        for k in range(h.shape[0]):
            ka, kb = combo_a[c, k], combo_b[c, k]
            for p in range(h.shape[1]):
                v = alpha[c] * h[ka, p] + beta[c] * h[kb, p]
                if not out[k, p] <= v:  # np.minimum (NaN propagates)
                    out[k, p] = v if out[k, p] == out[k, p] else out[k, p]
    return out


def empty_polygon(h_tight: np.ndarray, tol: np.ndarray) -> np.ndarray:
    """(P,) bool: some width h*_k + h*_{k+K/2} is below -tol (the polygon is empty)."""
    h_tight = np.asarray(h_tight, dtype=float)
    return _empty_polygon(h_tight, float_vector(tol, h_tight.shape[1]))


@njit(cache=True)
def _empty_polygon(h, tol):
    half = h.shape[0] // 2
    out = np.empty(h.shape[1], dtype=np.bool_)
    for p in range(h.shape[1]):
        w = h[0, p] + h[half, p]
        for k in range(1, half):
            v = h[k, p] + h[k + half, p]
            if v < w or v != v:
                w = v
        out[p] = w < -tol[p]
    return out


def adjacent_vertices(h_tight: np.ndarray, t: Template) -> tuple[np.ndarray, np.ndarray]:
    """Vertices v_k = line_k ∩ line_{k+1} of a tightened polygon: (x (K, P), y (K, P))."""
    return _adjacent_vertices(np.asarray(h_tight, dtype=float), t.inverse, t.next)


@njit(cache=True)
def _adjacent_vertices(h, inv, nxt):
    K, n = h.shape
    vx = np.empty((K, n))
    vy = np.empty((K, n))
    for k in range(K):
        k1 = nxt[k]
        for p in range(n):
            vx[k, p] = inv[0, 0, k] * h[k, p] + inv[0, 1, k] * h[k1, p]
            vy[k, p] = inv[1, 0, k] * h[k, p] + inv[1, 1, k] * h[k1, p]
    return vx, vy


def vertex_centre(h: np.ndarray, t: Template) -> np.ndarray:
    """(2, P) centre (2/K) sum_k h_k u_k of a polygon's vertex disc (module doc)."""
    return (2.0 / t.sides) * (t.normals.T @ h)  # numpy (BLAS): a compiled sum would round differently


def vertex_disc(vx: np.ndarray, vy: np.ndarray, h: np.ndarray, t: Template) -> tuple[np.ndarray, np.ndarray]:
    """A disc enclosing the vertices (``adjacent_vertices``): centre :func:`vertex_centre` (2, P),
    radius the farthest vertex (P,)."""
    c0 = vertex_centre(h, t)
    return c0, _farthest(vx, vy, c0)


@njit(cache=True)
def _farthest(vx, vy, c0):
    K, n = vx.shape
    out = np.empty(n)
    for p in range(n):
        m = -np.inf
        for k in range(K):
            ex, ey = vx[k, p] - c0[0, p], vy[k, p] - c0[1, p]
            v = ex * ex + ey * ey
            if v > m or v != v:
                m = v
        out[p] = math.sqrt(m)
    return out


def halfplane_gap(x: np.ndarray, h: np.ndarray, t: Template) -> np.ndarray:
    """(P,) max_k (u_k . x - h_k), x (2, P): a lower bound on the distance from x to the polygon
    (each half-plane contains it), 0 or less when x is inside."""
    return _halfplane_gap(np.asarray(x, dtype=float), np.asarray(h, dtype=float), t.normals)


@njit(cache=True)
def _halfplane_gap(x, h, U):
    K, n = h.shape
    out = np.empty(n)
    for p in range(n):
        m = -np.inf
        for k in range(K):
            v = U[k, 0] * x[0, p] + U[k, 1] * x[1, p] - h[k, p]
            if v > m or v != v:
                m = v
        out[p] = m
    return out


def polygon_recursion(t: Template, h_prior: np.ndarray, growth: np.ndarray, z: np.ndarray, eps: np.ndarray,
                      tol: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """One set-membership recursion on a template polygon (the formulas: ``estimation.polygon_step``),
    in two compiled passes around the BLAS centre: (centre (2, P), radius, reset, new values (K, P))."""
    hm, h, empty, vx, vy = _polygon_prior(h_prior, growth, z, eps, tol, t.normals, t.combo_a, t.combo_b,
                                          t.alpha, t.beta, t.inverse, t.next)
    return _polygon_posterior(h, hm, empty, vx, vy, vertex_centre(h, t), z, eps, tol, t.normals)


@njit(cache=True)
def _polygon_prior(h_prior, growth, z, eps, tol, U, combo_a, combo_b, alpha, beta, inv, nxt):
    """hm = template(D(z, eps + tol)), h = tighten(min(h_prior + growth, hm)), empty, and h's vertices."""
    K, n = h_prior.shape
    lifted = np.empty(eps.shape[0])
    for p in range(n):
        lifted[p] = eps[p] + tol[p]
    hm = _disc_support(z, lifted, U)
    pre = np.empty((K, n))
    for k in range(K):
        for p in range(n):
            pre[k, p] = nmin(h_prior[k, p] + growth[p], hm[k, p])
    h = _tighten(pre, combo_a, combo_b, alpha, beta)
    vx, vy = _adjacent_vertices(h, inv, nxt)
    return hm, h, _empty_polygon(h, tol), vx, vy


@njit(cache=True)
def _polygon_posterior(h, hm, empty, vx, vy, c0, z, eps, tol, U):
    """The lens of D(z, eps) and the vertex disc, the new template values, and the resets."""
    K, n = h.shape
    r0 = _farthest(vx, vy, c0)
    for p in range(n):
        r0[p] = r0[p] + tol[p]
    c, r, lens_empty = _lens_disc(c0, r0, z, eps)
    grown = np.empty(n)
    for p in range(n):
        grown[p] = r[p] + tol[p]
    hc = _disc_support(c, grown, U)
    h_new = np.empty((K, n))
    reset = np.empty(n, dtype=np.bool_)
    for p in range(n):
        reset[p] = empty[p] or lens_empty[p]
        for k in range(K):
            h_new[k, p] = nmin(h[k, p], hc[k, p])
        if reset[p]:
            c[0, p], c[1, p], r[p] = z[0, p], z[1, p], eps[p]
            for k in range(K):
                h_new[k, p] = hm[k, p]
    return c, r, reset, h_new
