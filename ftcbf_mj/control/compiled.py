"""Compiled (numba) exact solver of QP (11): the batched solver's algorithm, one agent at a time.

This is a scalar port of :mod:`ftcbf_mj.control.batched` (read its module docstring for the
slack elimination and the active-set method) and of :mod:`ftcbf_mj.control.fallback`, in
``@njit(cache=True)`` code that loops over agents.  Per agent it

1. eliminates the slacks in closed form (``batched.eliminate``): each active row becomes a
   convex piecewise quadratic of one normalised linear form of ``v``;
2. finds a point satisfying every wall (``batched.phase1``: last step's ``v`` if it does,
   else ``v = 0``, else the exact-penalty minimiser; what remains violated means infeasible);
3. minimises the strictly convex 2-D piecewise-quadratic problem exactly with the same
   primal active-set / exact-line-search method (``batched._active_set``), working set of
   at most two lines, warm-started with the walls the start point sits on;
4. recomputes the best slacks and checks every row (``problem.best_slacks``,
   ``problem.check_rows``): ``STATUS_SOLVED`` only if the check passes;
5. gives every other agent the least-violation input-feasible command
   (``fallback.fallback_velocity``), computed the same way.

Same inputs, same statuses, same answers as the numpy path (tests/test_compiled_solver.py:
to 1e-9 in v on hundreds of random instances, and to 1e-6 of OSQP), but no numpy call
overhead: the cost is ~1 us per agent and a few us of fixed cost per call.

numba is optional (``pip install ftcbf-mj[fast]`` or ``pip install numba``):
``controller.make_solver("batched")`` uses :class:`CompiledSolver` when numba imports and the
numpy :class:`~ftcbf_mj.control.batched.BatchedSolver` otherwise.  Set the environment
variable ``FTCBF_MJ_BATCHED=numpy`` to force the numpy path.  The kernels are compiled on
first use and cached on disk (``cache=True``, next to this file or in ``NUMBA_CACHE_DIR``);
:func:`warm_up` pays that cost up front (docs/performance.md gives the measured times).
"""

from __future__ import annotations

import math
import time

import numpy as np
from numba import njit

from .problem import (
    STATUS_FALLBACK_INFEASIBLE,
    STATUS_FALLBACK_SOLVER,
    STATUS_SOLVED,
    QPBatch,
    QPSolution,
)

_ZERO_ROW = 1e-12  # as batched._ZERO_ROW
_C_HARD = 1e-5  # as batched.C_HARD
_PHASE1_REG = 1e-9  # as batched._PHASE1_REG
_BIG = 1e30  # as batched._BIG
_FALLBACK_REG = 1e-6  # as fallback.FALLBACK_REG
_FALLBACK_MAX_ITER = 200  # fallback.fallback_velocity: active set
_FALLBACK_PHASE1_ITER = 100  # and its phase 1 (batched.phase1's default)
_INF = np.inf


# ----------------------------------------------------------------------------------- helpers


@njit(cache=True, inline="always")
def _nmax(a, b):
    """np.maximum for scalars (NaN propagates)."""
    if a != a:
        return a
    return a if a > b else b


@njit(cache=True, inline="always")
def _nmin(a, b):
    """np.minimum for scalars (NaN propagates)."""
    if a != a:
        return a
    return a if a < b else b


@njit(cache=True, inline="always")
def _finite(x):
    return not (math.isinf(x) or math.isnan(x))


@njit(cache=True, inline="always")
def _nan_to_num(x):
    """np.nan_to_num(x, nan=0, posinf=0, neginf=0)."""
    if math.isnan(x) or math.isinf(x):
        return 0.0
    return x


@njit(cache=True)
def _normalise(m, ax, ay, d, alpha, beta, emax):
    """batched.make_lines on rows 0..m-1 in place (every row is used)."""
    for j in range(m):
        n = math.hypot(ax[j], ay[j])
        zero = n < _ZERO_ROW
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
def _wall_violation(m, ax, ay, d, emax, vx, vy):
    """batched.wall_violation for one agent (NaN propagates like np.max)."""
    out = 0.0  # unused (inert) rows contribute 0
    for j in range(m):
        e = ax[j] * vx + ay[j] * vy - d[j]
        out = _nmax(out, _nmax(e - emax[j], 0.0))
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
    bad1 = -_INF
    bad2 = -_INF
    if n_eq >= 1:
        bad1 = max(-lam1, lam1 - al1) if k1 else -lam1
    if n_eq == 2:
        bad2 = max(-lam2, lam2 - al2) if k2 else -lam2
    return bad1, bad2


# ------------------------------------------------------------------------------ active set


@njit(cache=True)
def _active_set(m, ax, ay, d, alpha, beta, emax, w0, w1, f0, f1, vx, vy, max_iter, tol, seed_walls,
                e, on, held, tau_c, s0):
    """batched._active_set for one agent: minimise the eliminated problem from (vx, vy).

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
            eb = min(emax[j], _BIG)
            if not emax[j] < _BIG:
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
        t_block = _BIG
        jb = -1
        isk = False
        c0 = px * gx0 + py * gy0
        c1 = w0 * px * px + w1 * py * py
        dphi = 0.0
        sig = 0.0
        nxt = _BIG
        for j in range(m):
            apj = ax[j] * px + ay[j] * py
            ej = e[j]
            free = held[j] == 0
            hard = emax[j] == 0.0
            smooth_free = free and alpha[j] == 0.0 and not hard
            tau_c[j] = _BIG
            s0[j] = False
            if free:
                up = apj > thr
                dn = apj < -thr
                tbw = _BIG
                if up and emax[j] < _BIG:
                    tbw = (min(emax[j], _BIG) - ej) / apj
                tbk = _BIG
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
                nx = _BIG
                for j in range(m):
                    if tau_c[j] < _BIG or s0[j]:  # smooth free rows that matter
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
        blocked = (t_fin >= t_block) and (t_block < 0.5 * _BIG)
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
def _phase1(m, ax, ay, d, alpha, beta, emax, sx, sy, use_start, max_iter,
            pax, pay, pd, palpha, pbeta, pemax, e, on, held, tau_c, s0):
    """batched.phase1 for one agent: (vx, vy, wall violation)."""
    if use_start and _finite(sx) and _finite(sy):
        if _wall_violation(m, ax, ay, d, emax, sx, sy) <= 0.0:
            return sx, sy, 0.0
    viol0 = _wall_violation(m, ax, ay, d, emax, 0.0, 0.0)
    if not viol0 > 0.0:
        return 0.0, 0.0, 0.0  # (a NaN violation counts as none, as in batched.phase1)
    # exact L1 penalty of the walls, tiny regularisation, from v = 0
    mp = 0
    for j in range(m):
        if _finite(emax[j]):
            pax[mp] = ax[j]
            pay[mp] = ay[j]
            pd[mp] = d[j] + emax[j]
            palpha[mp] = 1.0
            pbeta[mp] = 0.0
            pemax[mp] = _INF
            mp += 1
    _normalise(mp, pax, pay, pd, palpha, pbeta, pemax)
    vx, vy, _, _ = _active_set(mp, pax, pay, pd, palpha, pbeta, pemax, _PHASE1_REG, _PHASE1_REG, 0.0, 0.0,
                               0.0, 0.0, max_iter, 1e-12, True, e, on, held, tau_c, s0)
    return vx, vy, _wall_violation(m, ax, ay, d, emax, vx, vy)


# --------------------------------------------------------------------- elimination and checks


@njit(cache=True)
def _eliminate(i, A, b, c, has_slack, active, slack_lo, slack_hi, slack_w, slack_f,
               ax, ay, d, alpha, beta, emax):
    """batched.eliminate for agent i: fills rows 0..m-1 (used rows only) and returns
    (m, bad, nonfinite) where bad = data known infeasible, nonfinite = not solvable here."""
    k_all = b.shape[1]
    m = 0
    bad = False
    nonfinite = False
    for k in range(k_all):
        act = active[i, k]
        bk = b[i, k]
        if act and bk == -_INF:
            bad = True
        act = act and _finite(bk)
        if not act:
            continue
        soft = has_slack[i, k]
        lo = slack_lo[i, k]
        hi = slack_hi[i, k]
        if soft:
            if lo > hi or lo == _INF or hi == -_INF:
                bad = True
            wk = slack_w[i, k]
            if not wk > 0:
                nonfinite = True  # unsupported slack weight
                w = 1.0
            else:
                w = wk
            f = slack_f[i, k]
            s_free = -f / w
            s_star = _nmin(_nmax(s_free, lo), hi)
            if not _finite(s_star):
                s_star = 0.0
            interior = (s_free >= lo) and (s_free <= hi)
            ck = c[i, k]
            dk = bk - ck * s_star
            if _finite(w) and abs(ck) < _C_HARD * math.sqrt(w):  # as batched.C_HARD: a wall at the preferred slack
                ck = 0.0
            has_c = ck != 0.0
            c_safe = ck if has_c else 1.0
            if has_c:
                room = (s_star - lo) if ck > 0 else (hi - s_star)
                em = abs(ck) * room
                if math.isnan(em):
                    em = 0.0
                if interior:
                    al = 0.0
                else:
                    al = _nmax(-(w * s_star + f) / c_safe, 0.0)
                be = w / (c_safe * c_safe)
            else:
                em = 0.0
                al = 0.0
                be = 0.0
        else:
            dk = bk
            em = 0.0
            al = 0.0
            be = 0.0
        ax[m] = A[i, k, 0]
        ay[m] = A[i, k, 1]
        d[m] = dk
        alpha[m] = al
        beta[m] = be
        emax[m] = em
        m += 1
    _normalise(m, ax, ay, d, alpha, beta, emax)
    for j in range(m):
        if not (_finite(ax[j]) and _finite(ay[j]) and _finite(d[j]) and _finite(alpha[j]) and _finite(beta[j])
                and not math.isnan(emax[j])):
            nonfinite = True
    return m, bad, nonfinite


@njit(cache=True)
def _best_slacks_check(i, A, b, c, has_slack, active, slack_lo, slack_hi, slack_w, slack_f, vx, vy, tol,
                       s_out):
    """problem.best_slacks and problem.check_rows for agent i at (vx, vy): fills s_out[i] and
    returns True where every active row holds within tol (1 + |b|)."""
    k_all = b.shape[1]
    ok = _finite(vx) and _finite(vy)
    for k in range(k_all):
        bk = b[i, k]
        a0 = A[i, k, 0]
        a1 = A[i, k, 1]
        ck = c[i, k]
        lo0 = slack_lo[i, k]
        hi0 = slack_hi[i, k]
        av = a0 * vx + a1 * vy
        s = 0.0
        if has_slack[i, k] and active[i, k]:
            r = bk - av
            wk = slack_w[i, k]
            s_free = -slack_f[i, k] / (wk if wk > 0 else 1.0)
            lo = lo0
            hi = hi0
            if ck > 0:
                hi = _nmin(hi, r / ck)
            elif ck < 0:
                lo = _nmax(lo, r / ck)
            s = _nmin(_nmax(s_free, lo), hi)
            if lo > hi:
                if ck > 0:
                    s = lo0
                elif ck < 0:
                    s = hi0
            s = _nan_to_num(s)
        s_out[i, k] = s
        if active[i, k]:
            lhs = av + ck * s
            viol = _nmax(lhs - bk, 0.0)
            if has_slack[i, k]:
                viol = viol + (_nmax(lo0 - s, 0.0) + _nmax(s - hi0, 0.0))
            if math.isnan(viol):
                ok = False
            else:
                scale = 1.0 + (abs(bk) if _finite(bk) else 0.0)
                if not viol <= tol * scale:
                    ok = False
    return ok


@njit(cache=True)
def _fallback_agent(i, A, b, c, has_slack, active, slack_lo, slack_hi,
                    ax, ay, d, alpha, beta, emax, pax, pay, pd, palpha, pbeta, pemax, e, on, held, tau_c, s0):
    """fallback.fallback_velocity for agent i: (vx, vy), always finite."""
    k_all = b.shape[1]
    m = 0
    for k in range(k_all):
        bk = b[i, k]
        a0 = A[i, k, 0]
        a1 = A[i, k, 1]
        if not (active[i, k] and _finite(bk) and _finite(a0) and _finite(a1)):
            continue
        ck = c[i, k]
        soft = has_slack[i, k] and ck != 0.0
        if soft:
            relax = slack_lo[i, k] if ck > 0 else slack_hi[i, k]
            dk = bk - ck * relax
            if not _finite(dk):
                continue  # unlimited relaxation: never violated
            nrm2 = max(a0 * a0 + a1 * a1, 1e-300)
            be = 1.0 / nrm2
            em = _INF
        else:
            dk = bk
            be = 0.0
            em = 0.0
        ax[m] = a0
        ay[m] = a1
        d[m] = dk
        alpha[m] = 0.0
        beta[m] = be
        emax[m] = em
        m += 1
    _normalise(m, ax, ay, d, alpha, beta, emax)
    vx, vy, viol = _phase1(m, ax, ay, d, alpha, beta, emax, 0.0, 0.0, False, _FALLBACK_PHASE1_ITER,
                           pax, pay, pd, palpha, pbeta, pemax, e, on, held, tau_c, s0)
    scale = 0.0
    for j in range(m):
        if _finite(emax[j]):
            scale = _nmax(scale, abs(d[j]))
    if viol <= 1e-9 * (1.0 + scale):
        vx, vy, _, _ = _active_set(m, ax, ay, d, alpha, beta, emax, _FALLBACK_REG, _FALLBACK_REG, 0.0, 0.0,
                                   vx, vy, _FALLBACK_MAX_ITER, 1e-12, True, e, on, held, tau_c, s0)
    return _nan_to_num(vx), _nan_to_num(vy)


# ---------------------------------------------------------------------------------- kernels


@njit(cache=True)
def _scratch(kk):
    """Per-agent work arrays of K rows, shared by every agent of a kernel call (one allocation)."""
    f = [np.empty(kk) for _ in range(14)]
    return (f[0], f[1], f[2], f[3], f[4], f[5], f[6], f[7], f[8], f[9], f[10], f[11], f[12], f[13],
            np.zeros(kk, dtype=np.bool_), np.zeros(kk, dtype=np.bool_), np.zeros(kk, dtype=np.int64))


@njit(cache=True)
def solve_kernel(A, b, c, has_slack, active, slack_lo, slack_hi, slack_w, slack_f, v_w, v_f, v_prev,
                 use_prev, max_iter, check_tol, feas_tol, v_out, s_out, status_out, iters_out):
    """Solve every agent's QP; fills v_out (N, 2), s_out (N, K), status_out, iters_out."""
    n, k_all = b.shape
    kk = max(k_all, 1)
    (ax, ay, d, alpha, beta, emax, pax, pay, pd, palpha, pbeta, pemax, e, tau_c, on, s0,
     held) = _scratch(kk)
    for i in range(n):
        m, bad, nonfinite = _eliminate(i, A, b, c, has_slack, active, slack_lo, slack_hi, slack_w, slack_f,
                                       ax, ay, d, alpha, beta, emax)
        w0 = v_w[i, 0]
        w1 = v_w[i, 1]
        f0 = v_f[i, 0]
        f1 = v_f[i, 1]
        if not (w0 > 0 and w1 > 0 and _finite(w0) and _finite(w1) and _finite(f0) and _finite(f1)):
            nonfinite = True
        vx = 0.0
        vy = 0.0
        conv = False
        iters = 0
        infeas = bad
        if not bad and not nonfinite:
            sx = v_prev[i, 0]
            sy = v_prev[i, 1]
            px, py, viol = _phase1(m, ax, ay, d, alpha, beta, emax, sx, sy, use_prev, max_iter,
                                   pax, pay, pd, palpha, pbeta, pemax, e, on, held, tau_c, s0)
            scale = 0.0
            for j in range(m):
                if _finite(emax[j]):
                    scale = _nmax(scale, abs(d[j]))
            if viol > feas_tol * (1.0 + scale):
                infeas = True
            else:
                vx, vy, conv, iters = _active_set(m, ax, ay, d, alpha, beta, emax, w0, w1, f0, f1, px, py,
                                                  max_iter, 1e-12, True, e, on, held, tau_c, s0)
        ok = _best_slacks_check(i, A, b, c, has_slack, active, slack_lo, slack_hi, slack_w, slack_f,
                                vx, vy, check_tol, s_out)
        if infeas:
            st = STATUS_FALLBACK_INFEASIBLE
        elif conv and ok:
            st = STATUS_SOLVED
        else:
            st = STATUS_FALLBACK_SOLVER
        if st != STATUS_SOLVED:
            vx, vy = _fallback_agent(i, A, b, c, has_slack, active, slack_lo, slack_hi,
                                     ax, ay, d, alpha, beta, emax, pax, pay, pd, palpha, pbeta, pemax,
                                     e, on, held, tau_c, s0)
            _best_slacks_check(i, A, b, c, has_slack, active, slack_lo, slack_hi, slack_w, slack_f,
                               vx, vy, check_tol, s_out)
        v_out[i, 0] = _nan_to_num(vx)
        v_out[i, 1] = _nan_to_num(vy)
        status_out[i] = st
        iters_out[i] = iters


@njit(cache=True)
def fallback_kernel(A, b, c, has_slack, active, slack_lo, slack_hi, agents, v_out):
    """fallback.fallback_velocity for the given agents: fills v_out (len(agents), 2)."""
    kk = max(b.shape[1], 1)
    (ax, ay, d, alpha, beta, emax, pax, pay, pd, palpha, pbeta, pemax, e, tau_c, on, s0,
     held) = _scratch(kk)
    for r in range(agents.shape[0]):
        vx, vy = _fallback_agent(agents[r], A, b, c, has_slack, active, slack_lo, slack_hi,
                                 ax, ay, d, alpha, beta, emax, pax, pay, pd, palpha, pbeta, pemax,
                                 e, on, held, tau_c, s0)
        v_out[r, 0] = vx
        v_out[r, 1] = vy


# ----------------------------------------------------------------------------------- Python


def _f64(x):
    return np.ascontiguousarray(x, dtype=np.float64)


def _flag(x):
    return np.ascontiguousarray(x, dtype=np.bool_)


def _arrays(qp: QPBatch):
    return (_f64(qp.A), _f64(qp.b), _f64(qp.c), _flag(qp.has_slack), _flag(qp.active), _f64(qp.slack_lo),
            _f64(qp.slack_hi), _f64(qp.slack_w), _f64(qp.slack_f), _f64(qp.v_w), _f64(qp.v_f))


def fallback_velocity_compiled(qp: QPBatch, agents) -> np.ndarray:
    """Compiled :func:`ftcbf_mj.control.fallback.fallback_velocity` (same answers)."""
    agents = np.ascontiguousarray(np.asarray(agents, dtype=np.int64).reshape(-1))
    out = np.zeros((agents.size, 2))
    if agents.size:
        A, b, c, hs, act, lo, hi = _arrays(qp)[:7]
        fallback_kernel(A, b, c, hs, act, lo, hi, agents, out)
    return out


_WARM = {"done": False, "seconds": None}


def warm_up() -> float:
    """Compile (first run) or load from the on-disk cache (later runs) every kernel, once per
    process; returns the seconds it took (0 if already done)."""
    if _WARM["done"]:
        return 0.0
    t0 = time.perf_counter()
    qp = QPBatch.empty(1, 6)
    qp.A[0, :2] = [[1.0, 0.0], [-1.0, 0.0]]
    qp.b[0, :2] = [1.0, 1.0]
    qp.active[0, :2] = True
    CompiledSolver(warm=False).solve(qp)
    fallback_velocity_compiled(qp, np.array([0]))
    _WARM["done"] = True
    _WARM["seconds"] = time.perf_counter() - t0
    return _WARM["seconds"]


class CompiledSolver:
    """Exact solver of QP (11), compiled: same interface, statuses and answers as
    :class:`~ftcbf_mj.control.batched.BatchedSolver` (its numpy twin).

    ``solve(qp)`` -> QPSolution; solved and every row within ``check_tol`` ->
    STATUS_SOLVED; walls inconsistent -> STATUS_FALLBACK_INFEASIBLE; not converged,
    non-finite data or failed row check -> STATUS_FALLBACK_SOLVER; fallback agents get the
    fallback command.  Warm start: last step's solutions.  If the kernel ever raises, that
    call is handed to the numpy solver.
    """

    backend = "numba"

    def __init__(self, max_iter: int = 100, check_tol: float = 1e-6, feas_tol: float = 1e-9,
                 warm_start: bool = True, warm: bool = True):
        self.max_iter = max_iter
        self.check_tol = check_tol
        self.feas_tol = feas_tol
        self.warm_start = warm_start
        self.last_iterations: np.ndarray | None = None
        self._v_prev: np.ndarray | None = None
        if warm:
            warm_up()

    def solve(self, qp: QPBatch) -> QPSolution:
        t0 = time.perf_counter()
        n, k = qp.n_agents, qp.n_slots
        v = np.zeros((n, 2))
        s = np.zeros((n, k))
        status = np.zeros(n, dtype=np.int64)
        iters = np.zeros(n, dtype=np.int64)
        use_prev = self.warm_start and self._v_prev is not None and self._v_prev.shape == (n, 2)
        v_prev = _f64(self._v_prev) if use_prev else np.zeros((n, 2))
        try:
            solve_kernel(*_arrays(qp), v_prev, bool(use_prev), int(self.max_iter), float(self.check_tol),
                         float(self.feas_tol), v, s, status, iters)
        except Exception:  # never raise from the control loop: the numpy twin takes this call
            from .batched import BatchedSolver

            ref = BatchedSolver(self.max_iter, self.check_tol, self.feas_tol, self.warm_start)
            ref._v_prev = self._v_prev
            sol = ref.solve(qp)
            v, s, status, iters = sol.v, sol.s, sol.status, ref.last_iterations
        self.last_iterations = iters
        self._v_prev = np.where((status == STATUS_SOLVED)[:, None], v, np.nan)
        dt = time.perf_counter() - t0
        return QPSolution(v=v, s=s, status=status, solve_time_s=np.full(n, dt / max(n, 1)))
