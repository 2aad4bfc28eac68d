"""The set-membership recursion's per-pair formulas around the set geometry, compiled.

:class:`~.estimation.SetMembershipEstimator` keeps, per ordered pair (i sees j), a set that
contains x_j; this module holds the two steps of its update that are not set geometry
(:mod:`.membership`), each a numba loop over the P pairs of a step (component-major: points
(2, P), template values (K, P)), with the floating-point operations of the formulas below in
their order:

:func:`predict` (the prior's growth, module doc of :mod:`.estimation`, "Displacement"): with
age a = t_k - t_{k-1} and top speed s_j,

    g = s_j a                          (inf without history; NaN -> inf)
    m = s_j max(a - dt, 0) + eps_v min(a, dt)    (inf without history; NaN -> inf)

and where the displacement is on, the pair has a latest velocity estimate w and m < g: the
stored centre and template values move by w min(a, dt) (u_k . shift for value k) and the
growth becomes m.  Once any pair moves, every column is shifted (by 0 where it does not), as the
numpy code it replaced did.

:func:`robust_gap` (the robust gap, "Robust gap"): with c, r the new disc and h its polygon,

    gap = max(|x_i - c| - r,  max_k (u_k . x_i - h_k),  gap_{k-1} - |x_i - x_i,prev - shift| - g)

(the last term -inf without history or after a reset), and r_eff = clip(|x_i - c| - gap, 0, r).

:func:`position_prior` and :func:`position_posterior` are one step of the position sets on a
template polygon in two calls around the BLAS centre (:func:`.membership.vertex_centre`):
:func:`predict` then the polygon's prior (``membership._polygon_prior``), and the polygon's
posterior then :func:`robust_gap`.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from .membership import _halfplane_gap, _polygon_posterior, _polygon_prior
from .solvers.kernel import nmax, nmin

__all__ = ["predict", "robust_gap", "position_prior", "position_posterior"]


@njit(cache=True)
def predict(hit, age, speed, eps_v, dt, displace, recent, pc, ph, U):
    """Growth (P,), history (P,) bool and shift (2, P) of every pair's prior (module doc); moves the
    stored centres ``pc`` (2, P) and template values ``ph`` (K, P; 0 rows: discs) in place.
    ``displace``: the displacement is on and ``recent`` (P, 2) holds the latest velocity estimates."""
    n = hit.shape[0]
    growth = np.empty(n)
    hist = np.empty(n, dtype=np.bool_)
    shift = np.zeros((2, n))
    moved = np.empty(n)
    use = np.zeros(n, dtype=np.bool_)
    any_use = False
    for p in range(n):
        g = speed[p] * age[p] if hit[p] else np.inf
        if g != g:
            g = np.inf
        growth[p] = g
        hist[p] = math.isfinite(g)
        if displace:
            last = nmin(age[p], dt)
            m = speed[p] * nmax(age[p] - dt, 0.0) + eps_v[p] * last if hist[p] else np.inf
            if m != m:
                m = np.inf
            moved[p] = m
            if hist[p] and m < g:
                use[p] = True
                any_use = True
                shift[0, p] = recent[p, 0] * last
                shift[1, p] = recent[p, 1] * last
    if any_use:
        K = ph.shape[0]
        for p in range(n):
            pc[0, p] = pc[0, p] + shift[0, p]
            pc[1, p] = pc[1, p] + shift[1, p]
            for k in range(K):
                ph[k, p] = ph[k, p] + U[k, 0] * shift[0, p] + U[k, 1] * shift[1, p]
            if use[p]:
                growth[p] = moved[p]
    return growth, hist, shift


@njit(cache=True)
def robust_gap(xi, c, r, h, U, xi_prev, shift, gap_prev, growth, reset):
    """(gap (P,), r_eff (P,)) of every pair (module doc); ``h`` (K, P) the new template values (0
    rows: discs, no half-plane term)."""
    n = r.shape[0]
    gap = np.empty(n)
    r_eff = np.empty(n)
    half = _halfplane_gap(xi, h, U) if h.shape[0] else np.empty(0)
    for p in range(n):
        ex, ey = xi[0, p] - c[0, p], xi[1, p] - c[1, p]
        dist = math.sqrt(ex * ex + ey * ey)
        g = dist - r[p]
        if h.shape[0]:
            g = nmax(g, half[p])
        mx, my = xi[0, p] - xi_prev[0, p] - shift[0, p], xi[1, p] - xi_prev[1, p] - shift[1, p]
        prop = gap_prev[p] - math.sqrt(mx * mx + my * my) - growth[p]
        if reset[p]:
            prop = -np.inf
        g = nmax(g, prop)
        gap[p] = g
        e = dist - g
        e = nmax(e, 0.0)
        r_eff[p] = nmin(e, r[p])
    return gap, r_eff


@njit(cache=True)
def position_prior(hit, age, speed, eps_v, dt, displace, recent, pc, ph, U, z, eps, tol, combo_a, combo_b, alpha,
                   beta, inv, nxt):
    """:func:`predict` (moving ``pc`` and ``ph`` in place), then the polygon recursion's prior on the
    moved values: (growth, history, shift, hm, h, empty, vx, vy) (``membership._polygon_prior``)."""
    growth, hist, shift = predict(hit, age, speed, eps_v, dt, displace, recent, pc, ph, U)
    hm, h, empty, vx, vy = _polygon_prior(ph, growth, z, eps, tol, U, combo_a, combo_b, alpha, beta, inv, nxt)
    return growth, hist, shift, hm, h, empty, vx, vy


@njit(cache=True)
def position_posterior(h, hm, empty, vx, vy, c0, z, eps, tol, U, xi, xi_prev, shift, gap_prev, growth):
    """The polygon recursion's posterior (``membership._polygon_posterior``), then :func:`robust_gap`:
    (centre (2, P), radius, reset, new template values (K, P), gap, r_eff)."""
    c, r, reset, h_new = _polygon_posterior(h, hm, empty, vx, vy, c0, z, eps, tol, U)
    gap, r_eff = robust_gap(xi, c, r, h_new, U, xi_prev, shift, gap_prev, growth, reset)
    return c, r, reset, h_new, gap, r_eff
