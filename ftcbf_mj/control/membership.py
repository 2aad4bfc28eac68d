"""Planar set geometry for set-membership estimation: discs, lenses and template polygons.

Everything is vectorised over a leading axis of P sets; pure numpy.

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
    """Smallest disc enclosing D(a, ra) ∩ D(b, rb), per row: (centre (P,2), radius (P,), empty (P,)).

    Where the intersection is empty the result is D(b, rb) with ``empty`` True.  An infinite
    radius stands for the whole plane.  See the module doc for the cases.
    """
    a = np.asarray(a, dtype=float)
    b = np.asarray(b, dtype=float)
    ra = np.asarray(ra, dtype=float)
    rb = np.asarray(rb, dtype=float)
    diff = b - a
    d = np.sqrt(np.sum(diff * diff, axis=-1))
    fin = np.isfinite(ra) & np.isfinite(rb)
    with np.errstate(invalid="ignore", divide="ignore", over="ignore"):
        ds = np.where(d > 0, d, 1.0)
        x = np.where(fin, (d * d + ra * ra - rb * rb) / (2.0 * ds), 0.0)
        h = np.sqrt(np.maximum(ra * ra - x * x, 0.0))
        centre = a + (x / ds)[:, None] * diff
    radius = np.where(fin, np.minimum(h, np.minimum(ra, rb)), 0.0)
    inf_a, inf_b = ~np.isfinite(ra), ~np.isfinite(rb)
    # d = 0 falls in these two cases too: x = (ra^2 - rb^2)/2 picks the smaller disc
    take_a = (fin & (x <= 0.0)) | (inf_b & ~inf_a)
    take_b = ~take_a & ((fin & (x >= d)) | inf_a)
    centre = np.where(take_a[:, None], a, np.where(take_b[:, None], b, centre))
    radius = np.where(take_a, ra, np.where(take_b, rb, radius))
    empty = fin & (d > ra + rb)
    centre = np.where(empty[:, None], b, centre)
    radius = np.where(empty, rb, radius)
    return centre, radius, empty


@dataclass(frozen=True)
class Template:
    """K fixed outward normals, the tightening combinations and the adjacent-line intersections."""

    normals: np.ndarray  # (K, 2)
    combo_a: np.ndarray  # (K, C) index k - p of each combination for direction k
    combo_b: np.ndarray  # (K, C) index k + q
    alpha: np.ndarray  # (C,)
    beta: np.ndarray  # (C,)
    inverse: np.ndarray  # (K, 2, 2): v_k = inverse[k] @ [h_k, h_{k+1}]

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
    k = np.arange(sides)[:, None]
    pa = np.array([p for p, _ in pq], dtype=np.int64).reshape(1, -1)
    qb = np.array([q for _, q in pq], dtype=np.int64).reshape(1, -1)
    alpha = np.array([np.sin(q * step) / np.sin((p + q) * step) for p, q in pq])
    beta = np.array([np.sin(p * step) / np.sin((p + q) * step) for p, q in pq])
    M = np.stack([U, np.roll(U, -1, axis=0)], axis=1)  # rows u_k, u_{k+1}
    return Template(U, (k - pa) % sides, (k + qb) % sides, alpha, beta, np.linalg.inv(M))


def disc_support(z: np.ndarray, r: np.ndarray, t: Template) -> np.ndarray:
    """(P, K) template values of D(z, r): u_k . z + r."""
    return np.asarray(z, dtype=float) @ t.normals.T + np.asarray(r, dtype=float)[:, None]


def tighten(h: np.ndarray, t: Template) -> np.ndarray:
    """(P, K) exact support values of {x : U x <= h} (where it is non-empty; module doc)."""
    if t.alpha.size == 0:
        return h
    combos = t.alpha * h[:, t.combo_a] + t.beta * h[:, t.combo_b]  # (P, K, C)
    return np.minimum(h, np.min(combos, axis=2))


def empty_polygon(h_tight: np.ndarray, tol: np.ndarray) -> np.ndarray:
    """(P,) bool: some width h*_k + h*_{k+K/2} is below -tol (the polygon is empty)."""
    half = h_tight.shape[1] // 2
    width = h_tight[:, :half] + h_tight[:, half:]
    return np.any(width < -tol[:, None], axis=1)


def adjacent_vertices(h_tight: np.ndarray, t: Template) -> np.ndarray:
    """(P, K, 2) vertices v_k = line_k ∩ line_{k+1} of a tightened polygon."""
    rhs = np.stack([h_tight, np.roll(h_tight, -1, axis=1)], axis=2)  # (P, K, 2)
    inv = t.inverse
    return np.stack([inv[:, 0, 0] * rhs[..., 0] + inv[:, 0, 1] * rhs[..., 1],
                     inv[:, 1, 0] * rhs[..., 0] + inv[:, 1, 1] * rhs[..., 1]], axis=2)


def vertex_disc(V: np.ndarray, h: np.ndarray, t: Template) -> tuple[np.ndarray, np.ndarray]:
    """A disc enclosing the vertices V (P, K, 2): centre (2/K) sum_k h_k u_k, radius the farthest vertex."""
    c0 = (2.0 / t.sides) * (h @ t.normals)
    dist2 = np.sum((V - c0[:, None, :]) ** 2, axis=2)
    return c0, np.sqrt(np.max(dist2, axis=1))


def halfplane_gap(x: np.ndarray, h: np.ndarray, t: Template) -> np.ndarray:
    """(P,) max_k (u_k . x - h_k): a lower bound on the distance from x to the polygon
    (each half-plane contains it), 0 or less when x is inside."""
    return np.max(np.asarray(x, dtype=float) @ t.normals.T - h, axis=1)
