"""The 2-D piecewise-quadratic minimiser at the heart of the exact QP (11) solver (numba).

After slack elimination (:mod:`.active_set`) each agent's QP is

    min_v  1/2 v' W v + f' v + sum_m psi_m(a_m . v - d_m),     W = diag(w0, w1) > 0,

with every row a convex piecewise quadratic of one normalised linear form ``e = a . v - d``:

    psi(e) = 0                           e <= 0        (the slack stays at its preferred value)
           = alpha e + 1/2 beta e^2      0 < e <= e_max
           = +inf                        e > e_max     (a wall: the slack bound is hit)

Hard rows have ``alpha = beta = 0, e_max = 0`` (a half-plane); inert rows ``a = 0, d = 1``.

Method (per agent): a primal active-set / semismooth Newton method.  Rows whose pieces join
smoothly (``alpha = 0``) switch between "off" and "quadratic" freely: the search direction is
the Newton step of the current piece and the step length an exact line search along the
piecewise quadratic, walked piece by piece.  Non-smooth breakpoints (walls, hard rows, kinks
with ``alpha > 0``) block the line search and enter a working set of at most two lines (2-D),
left again by the multiplier test.  A step that cannot move counts as stationary.
:func:`phase1` first finds a point satisfying every wall (the minimiser of their exact L1
penalty plus a tiny regularisation); what stays violated means the agent's QP is infeasible.

Every function works on one agent's rows ``0..m-1`` of preallocated arrays (:func:`scratch`),
so the kernels that loop over agents allocate once per call.

Caching: every kernel is ``@njit(cache=True)``.  numba invalidates a cached kernel only when
*its own* source file changes, not when a function it calls (in another file) does: after
editing this file, delete ``ftcbf_mj/control/solvers/__pycache__/*.nb*`` (or set
``NUMBA_CACHE_DIR`` to a fresh directory) before trusting :mod:`.active_set` and
:mod:`.fallback`.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

INF = np.inf
ZERO_ROW = 1e-12  # rows with |a| below this are constants in v
PHASE1_REG = 1e-9  # regularisation of the phase-1 exact penalty
BIG = 1e30  # "no breakpoint" in the line search (finite, so comparisons stay ordered)


@njit(cache=True, inline="always")
def nmax(a, b):
    """np.maximum for scalars (NaN propagates)."""
    if a != a:
        return a
    return a if a > b else b


@njit(cache=True, inline="always")
def nmin(a, b):
    """np.minimum for scalars (NaN propagates)."""
    if a != a:
        return a
    return a if a < b else b


@njit(cache=True, inline="always")
def finite(x):
    return not (math.isinf(x) or math.isnan(x))


@njit(cache=True, inline="always")
def finite_or_zero(x):
    """np.nan_to_num(x, nan=0, posinf=0, neginf=0)."""
    if math.isnan(x) or math.isinf(x):
        return 0.0
    return x


@njit(cache=True)
def normalise(m, ax, ay, d, alpha, beta, emax):
    """Normalise rows 0..m-1 in place to |a| = 1: d and e_max divided by |a|, alpha multiplied by
    |a| and beta by |a|^2 (rows with |a| < ZERO_ROW become constants in v); rows with e_max <= 0
    become hard."""
    for j in range(m):
        n = math.hypot(ax[j], ay[j])
        zero = n < ZERO_ROW
        if zero:
            n = 1.0
            ax[j] = 0.0
            ay[j] = 0.0
        else:
            ax[j] = ax[j] / n
            ay[j] = ay[j] / n
        d[j] = d[j] / n
        emax[j] = emax[j] / n
        alpha[j] = alpha[j] * n
        beta[j] = beta[j] * n * n
        if emax[j] <= 0.0:
            emax[j] = 0.0
            alpha[j] = 0.0
            beta[j] = 0.0


@njit(cache=True)
def wall_violation(m, ax, ay, d, emax, vx, vy):
    """Largest violation of a wall (e > e_max) at (vx, vy), in normalised units (NaN propagates)."""
    out = 0.0  # unused (inert) rows contribute 0
    for j in range(m):
        e = ax[j] * vx + ay[j] * vy - d[j]
        out = nmax(out, nmax(e - emax[j], 0.0))
    return out


@njit(cache=True)
def _multipliers(n_eq, gx, gy, a1x, a1y, a2x, a2y):
    lam1 = 0.0
    lam2 = 0.0
    if n_eq == 1:
        lam1 = -(a1x * gx + a1y * gy)
    elif n_eq == 2:
        det2 = a1x * a2y - a2x * a1y
        lam1 = (a2x * gy - gx * a2y) / det2
        lam2 = (gx * a1y - a1x * gy) / det2
    return lam1, lam2


@njit(cache=True)
def _badness(n_eq, lam1, lam2, k1, k2, al1, al2):
    bad1 = -INF
    bad2 = -INF
    if n_eq >= 1:
        bad1 = max(-lam1, lam1 - al1) if k1 else -lam1
    if n_eq == 2:
        bad2 = max(-lam2, lam2 - al2) if k2 else -lam2
    return bad1, bad2


# ------------------------------------------------------------------------------ active set


@njit(cache=True)
def minimise(m, ax, ay, d, alpha, beta, emax, w0, w1, f0, f1, vx, vy, max_iter, tol, seed_walls,
                e, on, held, tau_c, s0):
    """Minimise one agent's eliminated problem from (vx, vy) (the primal active-set method, module doc).

    (vx, vy) must satisfy every wall.  Rows 0..m-1 of the line arrays are used; e, on, held,
    tau_c, s0 are scratch arrays of length >= m.  Returns (vx, vy, converged, iterations).
    held: 0 free, 1 held at its kink (e = 0), 2 held at its wall (e = e_max).
    """
    for j in range(m):
        e[j] = ax[j] * vx + ay[j] * vy - d[j]
        hard = emax[j] == 0.0
        on[j] = (e[j] > 0.0) and not hard
        held[j] = 0
    n_eq = 0
    i1 = 0
    i2 = 0
    a1x = 0.0
    a1y = 0.0
    a2x = 0.0
    a2y = 0.0
    k1 = False
    k2 = False
    al1 = 0.0
    al2 = 0.0
    if seed_walls:
        # walls the start point sits on (within rounding) seed the working set (up to two)
        for j in range(m):
            eb = min(emax[j], BIG)
            if not emax[j] < BIG:
                continue
            tol_w = 1e-11 * (1.0 + abs(d[j]) + eb)
            if abs(e[j] - eb) <= tol_w:
                if n_eq == 0:
                    i1 = j
                    a1x = ax[j]
                    a1y = ay[j]
                    al1 = alpha[j]
                    held[j] = 2
                    n_eq = 1
                elif abs(ax[j] * a1y - ay[j] * a1x) > 1e-9:
                    i2 = j
                    a2x = ax[j]
                    a2y = ay[j]
                    al2 = alpha[j]
                    held[j] = 2
                    n_eq = 2
                    break
    it = 0
    conv = False
    stalled = False
    while it < max_iter:
        it += 1
        # ---- current piece's model
        h00 = w0
        h01 = 0.0
        h11 = w1
        gx0 = w0 * vx + f0
        gy0 = w1 * vy + f1
        gx = gx0
        gy = gy0
        for j in range(m):
            if on[j] and held[j] != 1:
                gc = alpha[j] + beta[j] * e[j]
                gx += gc * ax[j]
                gy += gc * ay[j]
                bj = beta[j]
                h00 += bj * ax[j] * ax[j]
                h01 += bj * ax[j] * ay[j]
                h11 += bj * ay[j] * ay[j]
        # ---- Newton direction on the working set
        if n_eq == 0:
            det = h00 * h11 - h01 * h01
            px = -(h11 * gx - h01 * gy) / det
            py = -(h00 * gy - h01 * gx) / det
        elif n_eq == 1:
            ux = -a1y
            uy = a1x
            uhu = ux * (h00 * ux + h01 * uy) + uy * (h01 * ux + h11 * uy)
            tau = -(ux * gx + uy * gy) / (uhu if uhu > 0 else 1.0)
            px = tau * ux
            py = tau * uy
        else:
            px = 0.0
            py = 0.0
        pn = math.hypot(px, py)
        # stationary: no step, or the last line search could not move (rounding: a step just
        # above tol whose exact line search ends at t = 0 would otherwise repeat forever)
        stat = (pn <= tol * (1.0 + math.hypot(vx, vy))) or stalled
        stalled = False
        if stat:
            # ---- multiplier test
            lam1, lam2 = _multipliers(n_eq, gx, gy, a1x, a1y, a2x, a2y)
            bad1, bad2 = _badness(n_eq, lam1, lam2, k1, k2, al1, al2)
            ltol = 1e-10 * (1.0 + abs(gx) + abs(gy))
            if max(bad1, bad2) <= ltol:
                conv = True
                break
            use2 = bad2 > bad1
            j = i2 if use2 else i1
            lam = lam2 if use2 else lam1
            kj = k2 if use2 else k1
            if kj:
                new_on = lam > 0
            else:
                new_on = not (emax[j] == 0.0)
            held[j] = 0
            on[j] = new_on
            if not use2:
                i1 = i2
                a1x = a2x
                a1y = a2y
                k1 = k2
                al1 = al2
            n_eq -= 1
            continue
        # ---- line search: blocking breakpoints (walls, hard rows, non-smooth kinks)
        thr = 1e-14 * pn
        t_block = BIG
        jb = -1
        isk = False
        c0 = px * gx0 + py * gy0
        c1 = w0 * px * px + w1 * py * py
        dphi = 0.0
        sig = 0.0
        nxt = BIG
        for j in range(m):
            apj = ax[j] * px + ay[j] * py
            ej = e[j]
            free = held[j] == 0
            hard = emax[j] == 0.0
            smooth_free = free and alpha[j] == 0.0 and not hard
            tau_c[j] = BIG
            s0[j] = False
            if free:
                up = apj > thr
                dn = apj < -thr
                tbw = BIG
                if up and emax[j] < BIG:
                    tbw = (min(emax[j], BIG) - ej) / apj
                tbk = BIG
                if (not hard) and alpha[j] != 0.0 and ((up and not on[j]) or (dn and on[j])):
                    tbk = (-ej) / apj
                tb = max(min(tbw, tbk), 0.0)
                if tb < t_block:
                    t_block = tb
                    jb = j
                    isk = tbk < tbw
            if smooth_free:
                bap = beta[j] * apj
                dphi += bap * max(ej, 0.0)
                s0[j] = (ej > 0.0) or (ej == 0.0 and apj > 0.0)
                if s0[j]:
                    sig += bap * apj
                if ej * apj < 0.0:
                    tau_c[j] = (-ej) / apj
                    if tau_c[j] < nxt:
                        nxt = tau_c[j]
            elif on[j] and held[j] != 1:
                c0 += (alpha[j] + beta[j] * ej) * apj
                c1 += beta[j] * apj * apj
        dphi += c0
        sig += c1
        root = -dphi / sig
        first = False
        if root <= min(nxt, t_block):
            first = True
            t_fin = max(root, 0.0)
        elif t_block <= nxt:
            t_fin = t_block
        else:  # walk on across smooth breakpoints
            t = nxt
            t_fin = t
            for _ in range(m + 1):
                dphi = c0 + c1 * t
                sig = c1
                nx = BIG
                for j in range(m):
                    if tau_c[j] < BIG or s0[j]:  # smooth free rows that matter
                        apj = ax[j] * px + ay[j] * py
                        bap = beta[j] * apj
                        dphi += bap * max(e[j] + t * apj, 0.0)
                        passed = tau_c[j] <= t
                        if s0[j] != passed:
                            sig += bap * apj
                        if not passed and tau_c[j] < nx:
                            nx = tau_c[j]
                root = t - dphi / sig
                if root <= min(nx, t_block):
                    t_fin = max(root, t)
                    break
                if t_block <= nx:
                    t_fin = t_block
                    break
                t = nx
                t_fin = t
        blocked = (t_fin >= t_block) and (t_block < 0.5 * BIG)
        vx = vx + t_fin * px
        vy = vy + t_fin * py
        model_piece = True  # the line search's first piece is the model's piece
        for j in range(m):
            e[j] = ax[j] * vx + ay[j] * vy - d[j]
            if held[j] == 0 and alpha[j] == 0.0 and not (emax[j] == 0.0):  # smooth free rows
                if s0[j] != on[j]:
                    model_piece = False
                on[j] = e[j] > 0.0
        if blocked:
            held[jb] = 1 if isk else 2
            if n_eq == 0:
                i1 = jb
                a1x = ax[jb]
                a1y = ay[jb]
                k1 = isk
                al1 = alpha[jb]
            else:
                i2 = jb
                a2x = ax[jb]
                a2y = ay[jb]
                k2 = isk
                al2 = alpha[jb]
            n_eq += 1
        elif t_fin * pn <= tol * (1.0 + math.hypot(vx, vy)):
            stalled = True
        elif first and model_piece and n_eq <= 1:
            # a full Newton step on an unchanged piece lands on its minimiser: test now
            hpx = h00 * px + h01 * py
            hpy = h01 * px + h11 * py
            gnx = gx + t_fin * hpx
            gny = gy + t_fin * hpy
            l1, l2 = _multipliers(n_eq, gnx, gny, a1x, a1y, a2x, a2y)
            b1, b2 = _badness(n_eq, l1, l2, k1, k2, al1, al2)
            ltol2 = 1e-10 * (1.0 + abs(gnx) + abs(gny))
            if max(b1, b2) <= ltol2:
                conv = True
                break
    return vx, vy, conv, it


@njit(cache=True)
def phase1(m, ax, ay, d, alpha, beta, emax, sx, sy, use_start, max_iter,
            pax, pay, pd, palpha, pbeta, pemax, e, on, held, tau_c, s0):
    """A point satisfying every wall if one exists: (vx, vy, wall violation).

    Tries the start (sx, sy) if ``use_start``, then v = 0; otherwise minimises the exact L1
    penalty ``reg/2 |v|^2 + sum_walls (a v - d - e_max)_+`` from v = 0 (for inconsistent walls:
    the point of least total normalised violation).  p* arrays are scratch for the penalty rows.
    """
    if use_start and finite(sx) and finite(sy):
        if wall_violation(m, ax, ay, d, emax, sx, sy) <= 0.0:
            return sx, sy, 0.0
    viol0 = wall_violation(m, ax, ay, d, emax, 0.0, 0.0)
    if not viol0 > 0.0:
        return 0.0, 0.0, 0.0  # (a NaN violation counts as none)
    # exact L1 penalty of the walls, tiny regularisation, from v = 0
    mp = 0
    for j in range(m):
        if finite(emax[j]):
            pax[mp] = ax[j]
            pay[mp] = ay[j]
            pd[mp] = d[j] + emax[j]
            palpha[mp] = 1.0
            pbeta[mp] = 0.0
            pemax[mp] = INF
            mp += 1
    normalise(mp, pax, pay, pd, palpha, pbeta, pemax)
    vx, vy, _, _ = minimise(mp, pax, pay, pd, palpha, pbeta, pemax, PHASE1_REG, PHASE1_REG, 0.0, 0.0,
                               0.0, 0.0, max_iter, 1e-12, True, e, on, held, tau_c, s0)
    return vx, vy, wall_violation(m, ax, ay, d, emax, vx, vy)


@njit(cache=True)
def scratch(kk):
    """Per-agent work arrays of K rows, shared by every agent of a kernel call (one allocation)."""
    f = [np.empty(kk) for _ in range(14)]
    return (f[0], f[1], f[2], f[3], f[4], f[5], f[6], f[7], f[8], f[9], f[10], f[11], f[12], f[13],
            np.zeros(kk, dtype=np.bool_), np.zeros(kk, dtype=np.bool_), np.zeros(kk, dtype=np.int64))

