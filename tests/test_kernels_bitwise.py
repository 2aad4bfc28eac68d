"""The compiled row kernels give the rows of the vectorised numpy formulas they replaced, to the bit.

Each expected value is rebuilt here with plain numpy, in the operation order of the formulas in
the module docs (the code before the kernels), on random inputs that reach every branch; the
comparison is ``np.array_equal`` (no tolerance), because a trajectory fingerprint changes with the
last bit of any row.  benchmarks/fingerprint.py checks whole runs the same way.
"""

from __future__ import annotations

import math

import numpy as np

from ftcbf_mj.control.barrier_kernel import write_barrier_rows
from ftcbf_mj.control.clf_kernel import SPEED_MARGIN, clf_coefficients
from ftcbf_mj.control.estimation_kernel import predict, robust_gap
from ftcbf_mj.control.membership import (adjacent_vertices, disc_support, empty_polygon, halfplane_gap, lens_disc,
                                         make_template, polygon_recursion, tighten, vertex_disc)
from ftcbf_mj.control.pair_kernel import observer_order, write_pair_rows
from ftcbf_mj.control.solvers.problem import QPBatch

DT = 0.01


def _s_brake(g, a, dt=DT):
    return a * (np.sqrt(dt * dt + 2.0 * g / a) - dt)


def _cap(coef, on, v_ref, g, decay, q, w_u, w_1):
    v_fxt = decay[on] / g[on]
    y = g[on] / coef[on]
    s_star = (q[on] * y + w_1[on] * y ** 2 * v_fxt) / (w_u[on] + w_1[on] * y ** 2)
    disc = q[on] ** 2 + 4.0 * w_1[on] * w_u[on] * v_ref * (v_fxt - v_ref)
    up = (s_star > v_ref) & (disc >= 0)
    y_ref = 2.0 * w_u[on] * v_ref / (q[on] + np.sqrt(np.maximum(disc, 0.0)))
    out = coef.copy()
    idx = np.flatnonzero(on)[up]
    out[idx] = g[idx] / y_ref[up]
    return out


def test_clf_coefficient_is_the_numpy_formula_to_the_bit():
    rng = np.random.default_rng(7)
    n = 4000
    x = rng.uniform(-30, 30, (n, 2))
    target = rng.uniform(-30, 30, (n, 2))
    target[:40] = x[:40] + rng.uniform(-0.05, 0.05, (40, 2))  # at the goal: V <= 0
    grad = 2.0 * (x - target)
    V = np.sum((x - target) ** 2, axis=1) - 0.1 ** 2
    decay = 0.6 * np.maximum(V, 0.0) ** 1.5 + 0.6 * np.maximum(V, 0.0) ** 0.5
    length = np.where(rng.random(n) < 0.2, np.inf, rng.uniform(1, 10, n))
    dd = rng.random(n) < 0.3
    u_max, q, w_u, w_1 = rng.uniform(0.5, 10, n), rng.uniform(1, 20, n), rng.uniform(0.05, 1, n), rng.uniform(0.2, 3, n)
    damped, brake = rng.random(n) < 0.5, rng.uniform(0.5, 5, n)
    cap, final = rng.uniform(0.5, 3, n), rng.random(n) < 0.7
    heading = rng.uniform(-np.pi, np.pi, n)
    alone = dd & (rng.random(n) < 0.6)
    diamond = np.zeros((n, 2))
    diamond[alone, 0] = rng.uniform(0.3, 2.0, int(alone.sum()))
    diamond[alone, 1] = diamond[alone, 0] * rng.uniform(0.3, 1.0, int(alone.sum()))
    got = clf_coefficients(V, grad, decay, x, target, final, length, dd, u_max, q, w_u, w_1, damped, brake, cap, DT,
                           heading, diamond)
    # capped normalisation, then the direction cap (holonomic, then lone drives), then the braking cap
    # (rows.py module doc)
    g = np.linalg.norm(grad, axis=1)
    fin = np.isfinite(length)
    coef = np.where(V > 0, np.minimum(V, np.where(fin, 0.5 * np.where(fin, length, 0.0) * g, np.inf)), V)
    on = (V > 0) & (g > 1e-12) & fin & ~dd & (coef > 0)
    t = grad[on] / g[on, None]
    v_box = SPEED_MARGIN * u_max[on] / np.maximum(np.max(np.abs(t), axis=1), 1e-12)
    coef = _cap(coef, on, np.maximum(v_box, q[on] / (2.0 * np.sqrt(w_u[on] * w_1[on]))), g, decay, q, w_u, w_1)
    on = (V > 0) & (g > 1e-12) & fin & dd & (coef > 0) & (diamond[:, 0] > 0)
    ch = np.array([math.cos(h) for h in heading[on]])
    sh = np.array([math.sin(h) for h in heading[on]])
    gx, gy = grad[on, 0], grad[on, 1]
    t_fwd, t_lat = (gx * ch + gy * sh) / g[on], (gy * ch - gx * sh) / g[on]
    m = np.abs(t_fwd) / diamond[on, 0] + np.abs(t_lat) / diamond[on, 1]
    lone = coef.copy()
    coef = _cap(coef, on, SPEED_MARGIN / np.maximum(m, 1e-12), g, decay, q, w_u, w_1)
    assert np.count_nonzero(coef != lone) > n // 20  # the lone drives' cap did act
    on = (V > 0) & (g > 1e-12) & damped & (coef > 0) & final
    s = _s_brake(np.linalg.norm(target[on] - x[on], axis=1), brake[on])
    near = s < cap[on]
    on[np.flatnonzero(on)[~near]] = False
    want = _cap(coef, on, s[near], g, decay, q, w_u, w_1)
    assert np.count_nonzero(want != np.where(V > 0, np.minimum(V, 1e300), V)) > n // 4  # the caps did act
    assert np.array_equal(got, want)


def test_lens_disc_is_the_numpy_formula_to_the_bit():
    rng = np.random.default_rng(3)
    n = 5000
    a, b = rng.normal(0, 1, (2, n)), rng.normal(0, 1, (2, n))
    b[:, :50] = a[:, :50]  # d = 0
    ra, rb = rng.uniform(0, 2, n), rng.uniform(0, 2, n)
    ra[50:80], rb[80:110] = np.inf, np.inf
    c, r, empty = lens_disc(a, ra, b, rb)
    dx, dy = b[0] - a[0], b[1] - a[1]
    d = np.sqrt(dx * dx + dy * dy)
    fin = np.isfinite(ra) & np.isfinite(rb)
    with np.errstate(invalid="ignore", divide="ignore", over="ignore"):
        ds = np.where(d > 0, d, 1.0)
        xx = np.where(fin, (d * d + ra * ra - rb * rb) / (2.0 * ds), 0.0)
        rad = np.sqrt(np.maximum(ra * ra - xx * xx, 0.0))
        f = xx / ds
    ta = (fin & (xx <= 0.0)) | (~np.isfinite(rb) & np.isfinite(ra))
    tb = ~ta & ((fin & (xx >= d)) | ~np.isfinite(ra))
    e = fin & (d > ra + rb)
    tb |= e
    ta &= ~e
    assert np.array_equal(empty, e) and e.any() and ta.any() and tb.any() and (~ta & ~tb).any()
    assert np.array_equal(c[0], np.where(ta, a[0], np.where(tb, b[0], a[0] + f * dx)))
    assert np.array_equal(c[1], np.where(ta, a[1], np.where(tb, b[1], a[1] + f * dy)))
    assert np.array_equal(r, np.where(ta, ra, np.where(tb, rb, np.minimum(rad, np.minimum(ra, rb)))))


def _batch(n: int, k: int) -> QPBatch:
    return QPBatch.empty(n, k)


def test_barrier_rows_are_the_numpy_formula_to_the_bit():
    rng = np.random.default_rng(5)
    n, col = 3000, 5
    agents = np.arange(n)
    grad, h = rng.normal(0, 2, (n, 2)), rng.uniform(-3, 0.5, n)
    lam, tight = rng.uniform(0, 0.2, n), rng.random(n) < 0.5
    vmax = rng.uniform(0.5, 10, n)
    brake = np.where(rng.random(n) < 0.3, np.inf, rng.uniform(0.5, 5, n))
    s_min, s_max, w = np.zeros(n), np.full(n, 50.0), rng.uniform(0.1, 2, n)
    qp = _batch(n, 8)
    write_barrier_rows(agents, col, grad, h, lam, tight, lam, vmax, brake, s_min, s_max, w, DT, 3,
                       qp.A, qp.b, qp.c, qp.has_slack, qp.active, qp.kind, qp.slack_lo, qp.slack_hi,
                       qp.slack_w, qp.slack_f)
    b = np.where(tight, -DT * lam * vmax ** 2, 0.0)
    g = np.linalg.norm(grad, axis=1)
    on = np.isfinite(brake) & (h < 0) & (g > 1e-12)
    hh, gg = -h[on], g[on]
    d = 2.0 * hh / (gg + np.sqrt(gg * gg + 4.0 * lam[on] * hh))
    hi = s_max.copy()
    hi[on] = np.minimum(hi[on], (_s_brake(d, brake[on]) * gg - b[on]) / hh)
    assert on.sum() > n // 4 and (hi < s_max).any()
    assert np.array_equal(qp.b[:, col], b) and np.array_equal(qp.slack_hi[:, col], hi)
    assert np.array_equal(qp.A[:, col], grad) and np.array_equal(qp.c[:, col], h)


def test_pair_rows_are_the_numpy_formula_to_the_bit():
    """Robust rows (11e) and cone rows of random pairs, one pair per observer (no slot logic)."""
    rng = np.random.default_rng(11)
    P = 4000
    pi, pj = np.arange(P), (np.arange(P) + 1) % P
    r = rng.normal(0, 1.0, (P, 2))
    dist = np.linalg.norm(r, axis=1)
    reach = rng.uniform(0.3, 1.5, P)
    vhat, vrec = rng.normal(0, 2, (P, 2)), rng.normal(0, 2, (P, 2))
    eps, e_v = rng.uniform(0.05, 0.3, P), rng.uniform(0, 0.2, P)
    worst, inside_robust = rng.random(P) < 0.5, np.ones(P, dtype=bool)
    avoids = np.zeros(P, dtype=bool)  # neighbours that ignore others: cone rows anywhere inside the reach
    brake = rng.uniform(0.5, 5, P)
    s_min, s_max, w_n = np.zeros(P), np.full(P, 50.0), rng.uniform(0.5, 2, P)
    k_rec, vmax, w_rec = rng.uniform(1, 5, P), rng.uniform(1, 10, P), rng.uniform(1, 10, P)
    sin_max = float(np.sin(np.deg2rad(75.0)))
    base, K = 5, 8
    qp = _batch(P, K)
    constrained = np.ones(P, dtype=bool)
    n_pair = np.zeros(P, dtype=np.int64)
    none = np.zeros(0)
    overflow = write_pair_rows(
        np.arange(P), pi, pj, r, dist, reach, vhat, vrec, none, False, False, np.zeros((0, 0)),
        constrained, base, np.full(P, 3, dtype=np.int64), eps, avoids, inside_robust, worst, e_v, s_min, s_max, brake,
        w_n, k_rec, vmax, w_rec, np.zeros(P), sin_max, 0.5, DT, 4,
        qp.A, qp.b, qp.c, qp.has_slack, qp.active, qp.kind, qp.slack_lo, qp.slack_hi, qp.slack_w, qp.slack_f,
        qp.neighbor, n_pair, np.ones(P, dtype=bool))
    assert overflow == 0 and np.all(n_pair == 1)

    def closing(u):
        a = np.sum(u * vhat, axis=1)
        return np.maximum(a, np.where(worst, np.sum(u * vrec, axis=1), a))

    h = reach ** 2 - dist ** 2
    inside = (h > 0) & (dist > 1e-9)
    out = ~inside
    a_p = brake + np.minimum(brake, brake[pj])  # the pair: i brakes fully, j at most as hard
    gap = dist - reach
    with np.errstate(invalid="ignore", divide="ignore"):
        bound = np.where(gap > 0, 2.0 * dist * _s_brake(gap, a_p) / (dist ** 2 - reach ** 2), np.inf)
    assert out.sum() > P // 4 and inside.sum() > P // 4
    assert np.array_equal(qp.A[out, base], -2.0 * r[out]) and np.array_equal(qp.c[out, base], h[out])
    assert np.array_equal(qp.b[out, base], (-2.0 * closing(r) - 2.0 * dist * e_v)[out])
    assert np.array_equal(qp.slack_hi[out, base], np.minimum(s_max, bound)[out])
    unit = r / dist[:, None]
    sin_b = np.minimum(eps / dist, sin_max)
    cos_b = np.sqrt(1.0 - sin_b ** 2)
    s_rec = np.minimum(k_rec * (reach - dist), 0.5 * vmax)
    for side, col in ((1.0, base), (-1.0, base + 1)):
        u = np.stack([unit[:, 0] * cos_b - side * unit[:, 1] * sin_b, side * unit[:, 0] * sin_b + unit[:, 1] * cos_b],
                     axis=1)
        assert np.array_equal(qp.A[inside, col], -u[inside])
        assert np.array_equal(qp.b[inside, col], (-closing(u) - e_v - s_rec)[inside])
        assert np.array_equal(qp.slack_hi[inside, col], s_rec[inside])


def test_polygon_recursion_is_the_numpy_chain_to_the_bit():
    rng = np.random.default_rng(11)
    t = make_template(8)
    n = 3000
    z = rng.uniform(-20, 20, (2, n))
    eps = rng.uniform(0.01, 0.3, n)
    tol = 1e-12 * (1.0 + np.maximum(np.abs(z[0]), np.abs(z[1])))
    prior_centre = z + rng.normal(0, 0.3, (2, n))
    prior_centre[:, :300] += 5.0  # far from the measurement: empty, reset
    h_prior = disc_support(prior_centre, rng.uniform(0.01, 0.3, n), t)
    growth = np.where(rng.random(n) < 0.1, np.inf, rng.uniform(0, 0.05, n))
    c, r, reset, h_new = polygon_recursion(t, h_prior, growth, z, eps, tol)
    # the chain of estimation.polygon_step's docstring, one numpy-wrapped primitive at a time
    hm = disc_support(z, eps + tol, t)
    h = tighten(np.minimum(h_prior + growth, hm), t)
    empty = empty_polygon(h, tol)
    vx, vy = adjacent_vertices(h, t)
    c0, r0 = vertex_disc(vx, vy, h, t)
    cw, rw, lens_empty = lens_disc(c0, r0 + tol, z, eps)
    hw = np.minimum(h, disc_support(cw, rw + tol, t))
    rs = empty | lens_empty
    cw[:, rs], rw[rs], hw[:, rs] = z[:, rs], eps[rs], hm[:, rs]
    assert 0 < rs.sum() < n
    assert np.array_equal(reset, rs)
    assert np.array_equal(c, cw) and np.array_equal(r, rw) and np.array_equal(h_new, hw)


def test_prior_prediction_and_robust_gap_are_the_numpy_formulas_to_the_bit():
    rng = np.random.default_rng(12)
    t = make_template(8)
    U = t.normals
    n, dt = 3000, DT
    hit = rng.random(n) < 0.8
    age = np.where(rng.random(n) < 0.7, dt, rng.uniform(dt, 0.2, n))
    speed = np.where(rng.random(n) < 0.1, np.inf, rng.uniform(0.5, 10, n))
    eps_v = rng.uniform(0, 0.5, n)
    recent = rng.uniform(-5, 5, (n, 2))
    pc, ph = rng.uniform(-20, 20, (2, n)), rng.uniform(-20, 20, (8, n))
    pc_k, ph_k = pc.copy(), ph.copy()
    growth, hist, shift = predict(hit, age, speed, eps_v, dt, True, recent, pc_k, ph_k, U)
    # the estimator's numpy code before the kernel (estimation.py, "Displacement")
    with np.errstate(invalid="ignore", over="ignore"):
        g = np.where(hit, speed * age, np.inf)
    g[np.isnan(g)] = np.inf
    hs = np.isfinite(g)
    last = np.minimum(age, dt)
    with np.errstate(invalid="ignore", over="ignore"):
        moved = np.where(hs, speed * np.maximum(age - dt, 0.0) + eps_v * last, np.inf)
    moved[np.isnan(moved)] = np.inf
    use = hs & (moved < g)
    sh = np.zeros((2, n))
    sh[:, use] = (recent[use] * last[use, None]).T
    assert 0 < use.sum() < n
    assert np.array_equal(hist, hs) and np.array_equal(shift, sh)
    assert np.array_equal(growth, np.where(use, moved, g))
    assert np.array_equal(pc_k, pc + sh)
    assert np.array_equal(ph_k, ph + U[:, 0:1] * sh[0] + U[:, 1:2] * sh[1])
    # robust gap: the disc's, the half-planes', the propagated bound's largest
    xi, xi_prev = rng.uniform(-20, 20, (2, n)), rng.uniform(-20, 20, (2, n))
    c, r = xi + rng.normal(0, 1, (2, n)), rng.uniform(0, 0.3, n)
    h = disc_support(c, r, t)
    gap_prev = rng.uniform(0, 3, n)
    reset = rng.random(n) < 0.05
    gap, r_eff = robust_gap(xi, c, r, h, U, xi_prev, sh, gap_prev, growth, reset)
    dist = np.sqrt((xi[0] - c[0]) ** 2 + (xi[1] - c[1]) ** 2)
    want = np.maximum(dist - r, halfplane_gap(xi, h, t))
    mx, my = xi[0] - xi_prev[0] - sh[0], xi[1] - xi_prev[1] - sh[1]
    prop = gap_prev - np.sqrt(mx * mx + my * my) - growth
    prop[reset] = -np.inf
    want = np.maximum(want, prop)
    assert np.array_equal(gap, want)
    assert np.array_equal(r_eff, np.clip(dist - want, 0.0, r))


def test_observer_order_is_lexsorts_order_with_ties_and_nan():
    rng = np.random.default_rng(13)
    for trial in range(300):
        n_pairs, n = int(rng.integers(0, 80)), int(rng.integers(1, 9))
        pi = np.sort(rng.integers(0, n, n_pairs)).astype(np.int64)
        dist = rng.choice([0.5, 1.0, 1.5, np.nan], n_pairs) if trial % 2 else rng.random(n_pairs)  # ties, NaN
        sel = np.flatnonzero(rng.random(n_pairs) < 0.7).astype(np.int64)
        order, ok = observer_order(sel, pi, dist)
        assert ok
        assert np.array_equal(order, sel[np.lexsort((dist[sel], pi[sel]))])
    _, ok = observer_order(np.arange(3, dtype=np.int64), np.array([2, 1, 0], dtype=np.int64), np.zeros(3))
    assert not ok  # not sorted by observer: the caller sorts in full


def test_pair_rows_of_avoiding_neighbours_leave_the_weaker_braker_room():
    """Rows (11e) outside the reach, pair_braking = "asymmetric" for most observers: against a neighbour
    that avoids and is slower, the stronger braker of the pair counts the pair's braking as a_j + a_j^2 / a_i
    (a_j for a_i = inf), the weaker one (or an equal one) as 2 a_i; otherwise a_i + min(a_i, a_j) as before
    (:func:`ftcbf_mj.control.reach.avoiding_pair_brake_accel`).  The weaker braker's row feeds a stronger,
    faster avoiding neighbour's latest velocity forward, not the larger of it and the filtered one."""
    rng = np.random.default_rng(12)
    P = 3000
    pi, pj = np.arange(P), (np.arange(P) + 1) % P
    reach = rng.uniform(0.3, 1.5, P)
    ang = rng.uniform(0, 2 * np.pi, P)
    dist = reach + rng.uniform(0.01, 2.0, P)  # every pair outside its reach
    r = dist[:, None] * np.stack([np.cos(ang), np.sin(ang)], axis=1)
    dist = np.linalg.norm(r, axis=1)
    vhat, vrec = rng.normal(0, 2, (P, 2)), rng.normal(0, 2, (P, 2))
    eps, e_v = rng.uniform(0.05, 0.3, P), rng.uniform(0, 0.2, P)
    worst = rng.random(P) < 0.7
    avoids = rng.random(P) < 0.6
    asym = rng.random(P) < 0.8  # pair_braking = "asymmetric" for most observers, "symmetric" for the rest
    brake = np.where(rng.random(P) < 0.3, np.inf, rng.uniform(0.5, 5, P))
    brake[rng.random(P) < 0.2] = 2.0  # some equal pairs
    vmax = rng.uniform(1.0, 8.0, P)
    qp = _batch(P, 8)
    n_pair = np.zeros(P, dtype=np.int64)
    write_pair_rows(
        np.arange(P), pi, pj, r, dist, reach, vhat, vrec, np.zeros(0), False, False, np.zeros((0, 0)),
        np.ones(P, dtype=bool), 5, np.full(P, 3, dtype=np.int64), eps, avoids, np.ones(P, dtype=bool),
        worst, e_v, np.zeros(P), np.full(P, 50.0), brake, np.ones(P), np.ones(P),
        vmax, np.ones(P), np.zeros(P), float(np.sin(np.deg2rad(75.0))), 0.5, DT, 4,
        qp.A, qp.b, qp.c, qp.has_slack, qp.active, qp.kind, qp.slack_lo, qp.slack_hi, qp.slack_w, qp.slack_f,
        qp.neighbor, n_pair, asym)
    a_i, a_j = brake, brake[pj]
    with np.errstate(invalid="ignore"):
        stronger = a_j + a_j * (a_j / a_i)
    faster = vmax > vmax[pj]
    a_p = np.where(avoids[pj] & asym & faster, np.where(a_i <= a_j, a_i + a_i, stronger), a_i + np.minimum(a_i, a_j))
    gap = dist - reach
    with np.errstate(invalid="ignore", divide="ignore"):
        bound = np.where(np.isfinite(a_p), 2.0 * dist * _s_brake(gap, a_p) / (dist ** 2 - reach ** 2), np.inf)
    assert np.array_equal(qp.slack_hi[:, 5], np.minimum(50.0, bound))
    filt, last = np.sum(r * vhat, axis=1), np.sum(r * vrec, axis=1)
    latest_only = worst & asym & avoids[pj] & (a_j > a_i) & (vmax[pj] > vmax)
    closing = np.where(latest_only, last, np.where(worst, np.maximum(filt, last), filt))
    assert latest_only.sum() > 100
    assert np.array_equal(qp.b[:, 5], -2.0 * closing - 2.0 * dist * e_v)
    # the stronger braker against an avoiding weaker one allows a smaller closing speed than the weaker one's row
    both = asym & avoids[pj] & faster & np.isfinite(a_j) & (a_i > a_j)
    assert both.sum() > 100
    assert np.all(_s_brake(gap[both], a_p[both]) < _s_brake(gap[both], 2.0 * a_j[both]))


def test_a_slower_neighbour_that_brakes_less_hard_is_never_dropped_by_the_cooperative_test():
    """Two agents far apart and moving apart (Definition 2 holds both ways, beyond the guard): the
    stronger and faster braker keeps the weaker one in its QP, the weaker one drops the stronger; equal
    ones drop each other, and so does a stronger braker no faster than the weaker one, or one whose
    ``pair_braking`` is "symmetric"."""
    from ftcbf_mj.control.pair_kernel import pair_geometry
    pos = np.array([[0.0, 0.0], [3.0, 0.0]])
    vel = np.array([[-1.0, 0.0], [1.0, 0.0]])  # receding
    pi, pj = np.array([0, 1]), np.array([1, 0])
    est_p, est_v = pos[pj], vel[pj]
    two = lambda x: np.full(2, x)  # noqa: E731
    cases = (([np.inf, 1.6], [3.0, 1.5], True, [True, False]), ([1.6, 1.6], [3.0, 1.5], True, [False, False]),
             ([np.inf, np.inf], [3.0, 1.5], True, [False, False]), ([np.inf, 1.6], [1.4, 1.5], True, [False, False]),
             ([np.inf, 1.6], [3.0, 1.5], False, [False, False]))
    for brake, vmax, asym, want in cases:
        _, _, _, constrained = pair_geometry(
            pi, pj, pos, vel, est_p, est_v, two(0.5), two(0.1), two(0.0), two(0.0), np.zeros(2, dtype=bool),
            two(0.0), two(1.0), np.array(vmax), two(1.0), np.zeros(2, dtype=np.int64), np.ones(2, dtype=bool),
            np.ones(2, dtype=bool), DT, np.array(brake), np.full(2, asym))
        assert constrained.tolist() == want, (brake, vmax, asym)
