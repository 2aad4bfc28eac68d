"""Planar set geometry for set-membership estimation: discs, lenses and template polygons.

Everything is vectorised over P sets and laid out component-major, so that every
elementwise operation runs on contiguous rows: points are (2, P), template values (K, P),
radii (P,).  Pure numpy.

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
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["lens_disc", "Template", "make_template", "disc_support", "tighten", "empty_polygon",
           "adjacent_vertices", "vertex_disc", "halfplane_gap"]


def lens_disc(a: np.ndarray, ra: np.ndarray, b: np.ndarray, rb: np.ndarray
              ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Smallest disc enclosing D(a, ra) ∩ D(b, rb): (centre (2, P), radius (P,), empty (P,)).

    ``a``, ``b`` are (2, P).  Where the intersection is empty the result is D(b, rb) with
    ``empty`` True.  An infinite radius stands for the whole plane.  Cases: module doc.
    """
    ax, ay = a[0], a[1]
    dx, dy = b[0] - ax, b[1] - ay
    d = np.sqrt(dx * dx + dy * dy)
    fin = np.isfinite(ra) & np.isfinite(rb)
    with np.errstate(invalid="ignore", divide="ignore", over="ignore"):
        ds = np.where(d > 0, d, 1.0)
        x = (d * d + ra * ra - rb * rb) / (2.0 * ds)
        x = np.where(fin, x, 0.0)
        radius = np.sqrt(np.maximum(ra * ra - x * x, 0.0))
        f = x / ds
    # d = 0 falls in the two cases below as well: x = (ra^2 - rb^2)/2 picks the smaller disc
    take_a = (fin & (x <= 0.0)) | (~np.isfinite(rb) & np.isfinite(ra))
    take_b = ~take_a & ((fin & (x >= d)) | ~np.isfinite(ra))
    empty = fin & (d > ra + rb)
    take_b |= empty
    take_a &= ~empty
    cx = np.where(take_a, ax, np.where(take_b, b[0], ax + f * dx))
    cy = np.where(take_a, ay, np.where(take_b, b[1], ay + f * dy))
    radius = np.where(take_a, ra, np.where(take_b, rb, np.minimum(radius, np.minimum(ra, rb))))
    return np.stack([cx, cy]), radius, empty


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
    U = t.normals
    return U[:, 0:1] * z[0] + U[:, 1:2] * z[1] + r


def tighten(h: np.ndarray, t: Template) -> np.ndarray:
    """(K, P) exact support values of {x : U x <= h} (where it is non-empty; module doc)."""
    out = h.copy()
    for c in range(t.alpha.size):
        np.minimum(out, t.alpha[c] * h[t.combo_a[c]] + t.beta[c] * h[t.combo_b[c]], out=out)
    return out


def empty_polygon(h_tight: np.ndarray, tol: np.ndarray) -> np.ndarray:
    """(P,) bool: some width h*_k + h*_{k+K/2} is below -tol (the polygon is empty)."""
    half = h_tight.shape[0] // 2
    width = h_tight[:half] + h_tight[half:]
    return np.min(width, axis=0) < -tol


def adjacent_vertices(h_tight: np.ndarray, t: Template) -> tuple[np.ndarray, np.ndarray]:
    """Vertices v_k = line_k ∩ line_{k+1} of a tightened polygon: (x (K, P), y (K, P))."""
    h1 = h_tight[t.next]
    inv = t.inverse
    return (inv[0, 0][:, None] * h_tight + inv[0, 1][:, None] * h1,
            inv[1, 0][:, None] * h_tight + inv[1, 1][:, None] * h1)


def vertex_disc(vx: np.ndarray, vy: np.ndarray, h: np.ndarray, t: Template) -> tuple[np.ndarray, np.ndarray]:
    """A disc enclosing the vertices (``adjacent_vertices``): centre (2/K) sum_k h_k u_k (2, P),
    radius the farthest vertex (P,)."""
    c0 = (2.0 / t.sides) * (t.normals.T @ h)
    ex, ey = vx - c0[0], vy - c0[1]
    return c0, np.sqrt(np.max(ex * ex + ey * ey, axis=0))


def halfplane_gap(x: np.ndarray, h: np.ndarray, t: Template) -> np.ndarray:
    """(P,) max_k (u_k . x - h_k), x (2, P): a lower bound on the distance from x to the polygon
    (each half-plane contains it), 0 or less when x is inside."""
    U = t.normals
    return np.max(U[:, 0:1] * x[0] + U[:, 1:2] * x[1] - h, axis=0)
