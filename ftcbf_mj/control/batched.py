"""Exact vectorised solver for a whole fleet's QP (11) at once.

Slack elimination
-----------------
For fixed ``v`` the best slack of row ``k`` is a clip (``problem.best_slacks``).
Write ``s* = clip(-f/w, lo, hi)`` for the slack's preferred value and
``d = b - c s*``.  With ``e = A v - d`` (how far the row is violated when the
slack sits at ``s*``) the row's cost as a function of ``v`` is

    psi(e) = 0                                   e <= 0   (slack stays at s*)
           = alpha e + 1/2 beta e^2              0 < e <= e_max   (s = s* - e / c)
           = +inf                                e > e_max        (slack bound hit)

with ``beta = w / c^2``, ``alpha = -(w s* + f) / c >= 0`` (zero unless ``-f/w``
was clipped) and ``e_max = |c| * (distance from s* to the slack bound the row
pushes against)``, possibly infinite.  Hard rows (no slack, ``c = 0``, or
``e_max = 0``) are ``alpha = beta = 0, e_max = 0``: a plain half-plane.  Every
row becomes a convex piecewise quadratic of one linear form of ``v``, so each
agent is left with a strictly convex 2-variable problem

    min 1/2 v' W v + f' v + sum_m psi_m(a_m v - d_m).

Algorithm
---------
A primal active-set / semismooth Newton method, run for all agents at once:

* Rows whose pieces join smoothly (``alpha = 0``: the usual case, derivative
  continuous at the kink) switch between "off" and "quadratic" freely; the
  search direction is the Newton step of the current piece and the step length
  is an exact line search along the piecewise quadratic (walked piece by piece).
* Non-smooth breakpoints (walls ``e = e_max``, hard rows, and kinks with
  ``alpha > 0``) block the line search and enter a working set of at most two
  lines (2-D), left again by the usual multiplier test.
* Phase 1 finds a point satisfying every wall (the minimiser of the exact L1
  penalty of the walls plus a tiny regularisation, same machinery, started at
  v = 0).  If it cannot, the agent's QP is infeasible.

Each iteration costs a few dozen numpy operations on (N, K) arrays; there is no
Python loop over agents.  Agents that finish drop out of the working arrays.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from .problem import (
    STATUS_FALLBACK_INFEASIBLE,
    STATUS_FALLBACK_SOLVER,
    STATUS_SOLVED,
    QPBatch,
    QPSolution,
    best_slacks,
    check_rows,
)

_EQ_NONE = 0
_EQ_KINK = 1
_EQ_WALL = 2

_ZERO_ROW = 1e-12  # rows with ||a|| below this are constants in v
C_HARD = 1e-5  # |c| < C_HARD sqrt(w): the row is a wall at its preferred slack (curvature w/c^2 > 1e10)
_PHASE1_REG = 1e-9  # regularisation of the phase-1 exact penalty


@dataclass
class Lines:
    """The eliminated problem of a set of agents: normalised lines and their pieces.

    ``ax, ay, d, alpha, beta, emax`` are (N, M); ``w0, w1, f0, f1`` are (N,).
    Rows are normalised (``ax^2 + ay^2 = 1`` unless the row is constant in v).
    Inert rows have a = 0, d = 1, alpha = beta = 0, emax = inf.
    """

    ax: np.ndarray
    ay: np.ndarray
    d: np.ndarray
    alpha: np.ndarray
    beta: np.ndarray
    emax: np.ndarray
    w0: np.ndarray
    w1: np.ndarray
    f0: np.ndarray
    f1: np.ndarray

    def take(self, idx: np.ndarray) -> "Lines":
        return Lines(*(getattr(self, k)[idx] for k in self.__dataclass_fields__))


def make_lines(ax, ay, d, alpha, beta, emax, w0, w1, f0, f1, use) -> Lines:
    """Normalise rows and make unused ones inert (all inputs (N, M) or (N,))."""
    n = np.hypot(ax, ay)
    zero = n < _ZERO_ROW
    n = np.where(zero, 1.0, n)
    ax = np.where(zero, 0.0, ax / n)
    ay = np.where(zero, 0.0, ay / n)
    d = d / n
    emax = emax / n
    alpha = alpha * n
    beta = beta * n * n
    hard = emax <= 0.0
    emax = np.where(hard, 0.0, emax)
    alpha = np.where(hard, 0.0, alpha)
    beta = np.where(hard, 0.0, beta)
    ax = np.where(use, ax, 0.0)
    ay = np.where(use, ay, 0.0)
    d = np.where(use, d, 1.0)
    alpha = np.where(use, alpha, 0.0)
    beta = np.where(use, beta, 0.0)
    emax = np.where(use, emax, np.inf)
    return Lines(ax, ay, d, alpha, beta, emax, w0, w1, f0, f1)


def eliminate(qp: QPBatch) -> tuple[Lines, np.ndarray, np.ndarray]:
    """Eliminate the slacks of a QPBatch.

    Returns the lines, an (N,) mask of agents whose data are already known to be
    infeasible (empty slack interval, ``b = -inf`` on an active row) and an (N,)
    mask of agents this solver cannot handle (non-finite data, weights <= 0).
    """
    act = qp.active.copy()
    bad = np.zeros(qp.n_agents, dtype=bool)
    b = qp.b
    # Rows with b = +inf never bind; b = -inf can never hold.
    bad |= np.any(act & (b == -np.inf), axis=1)
    act &= np.isfinite(b)
    soft = act & qp.has_slack
    lo, hi = qp.slack_lo, qp.slack_hi
    bad |= np.any(soft & ((lo > hi) | (lo == np.inf) | (hi == -np.inf)), axis=1)
    unsupported = np.any(soft & ~(qp.slack_w > 0), axis=1)  # slack weight must be > 0
    w = np.where(soft & (qp.slack_w > 0), qp.slack_w, 1.0)
    f = np.where(soft, qp.slack_f, 0.0)
    s_free = -f / w
    s_star = np.clip(s_free, lo, hi)
    s_star = np.where(soft & np.isfinite(s_star), s_star, 0.0)
    interior = (s_free >= lo) & (s_free <= hi)
    c = np.where(soft, qp.c, 0.0)
    d = np.where(soft, b - c * s_star, b)
    # A slack whose coefficient nearly vanishes (V ~ 0 on the goal boundary, h~ ~ 0 at the reach)
    # would give the row a curvature w / c^2 beyond 1e10: numerically a wall. Treat it as the hard
    # row A v <= b - c s* (the slack held at its preferred value): the row still holds exactly, and
    # the optimum moves by O(1e-10). A curvature of 2e17 made the active set fail (tests/test_solver_regressions.py).
    with np.errstate(invalid="ignore"):
        c = np.where(np.isfinite(w) & (np.abs(c) < C_HARD * np.sqrt(w)), 0.0, c)
    has_c = c != 0.0
    c_safe = np.where(has_c, c, 1.0)
    with np.errstate(invalid="ignore"):
        room = np.where(c > 0, s_star - lo, hi - s_star)  # >= 0, may be inf
        emax = np.where(has_c, np.abs(c) * room, 0.0)
    emax = np.where(np.isnan(emax), 0.0, emax)
    alpha = np.where(has_c & ~interior, np.maximum(-(w * s_star + f) / c_safe, 0.0), 0.0)
    beta = np.where(has_c, w / (c_safe * c_safe), 0.0)
    lines = make_lines(
        qp.A[..., 0], qp.A[..., 1], d, alpha, beta, emax,
        qp.v_w[:, 0].astype(float), qp.v_w[:, 1].astype(float),
        qp.v_f[:, 0].astype(float), qp.v_f[:, 1].astype(float), act,
    )
    # Any non-finite coefficient in a used row makes the agent unsolvable here.
    finite = (
        np.isfinite(lines.ax) & np.isfinite(lines.ay) & np.isfinite(lines.d)
        & np.isfinite(lines.alpha) & np.isfinite(lines.beta) & ~np.isnan(lines.emax)
    )
    nonfinite = ~np.all(finite, axis=1)
    nonfinite |= unsupported
    nonfinite |= ~(lines.w0 > 0) | ~(lines.w1 > 0)
    nonfinite |= ~(np.isfinite(lines.w0) & np.isfinite(lines.w1) & np.isfinite(lines.f0) & np.isfinite(lines.f1))
    return lines, bad, nonfinite


def _row_e(L: Lines, vx, vy):
    return L.ax * vx[:, None] + L.ay * vy[:, None] - L.d


def active_set(L: Lines, vx: np.ndarray, vy: np.ndarray, max_iter: int = 100, tol: float = 1e-12,
               seed_walls: bool = True):
    """Minimise the eliminated problem from a point satisfying every wall (see _active_set)."""
    with np.errstate(all="ignore"):
        return _active_set(L, vx, vy, max_iter, tol, seed_walls)


_BIG = 1e30  # "no breakpoint" in the line search (finite, so masks can multiply)


def _active_set(L: Lines, vx: np.ndarray, vy: np.ndarray, max_iter: int, tol: float, seed_walls: bool = True):
    """Minimise the eliminated problem from a point satisfying every wall.

    Returns (vx, vy, converged, iterations).  Vectorised over agents: rows are
    worked on as (M, N) arrays so that sums over rows are contiguous, and masks
    are applied by multiplication (np.where on random masks is ~10x slower);
    agents that converge are removed from the working arrays.
    """
    n = vx.shape[0]
    out_vx = np.array(vx, dtype=float)
    out_vy = np.array(vy, dtype=float)
    conv = np.zeros(n, dtype=bool)
    iters = np.zeros(n, dtype=np.int64)
    if n == 0:
        return out_vx, out_vy, conv, iters
    idx = np.arange(n)
    ax, ay, d = L.ax.T.copy(), L.ay.T.copy(), L.d.T.copy()
    alpha, beta = L.alpha.T.copy(), L.beta.T.copy()
    emax_inf = L.emax.T
    emaxB = np.minimum(emax_inf, _BIG)  # finite stand-in
    wall_f = (emax_inf < _BIG).astype(float)  # row has a finite wall
    w0, w1, f0, f1 = (np.array(x, dtype=float) for x in (L.w0, L.w1, L.f0, L.f1))
    vx, vy = out_vx.copy(), out_vy.copy()
    m = ax.shape[0]
    e = ax * vx + ay * vy - d
    hard_b = emax_inf == 0
    smooth_f = ((alpha == 0) & ~hard_b).astype(float)  # breakpoint at e = 0 is C1
    nonsm_f = (~(alpha == 0) & ~hard_b).astype(float)
    onf = ((e > 0) & ~hard_b).astype(float)  # row on its quadratic piece
    kinkE = np.zeros((m, n))  # 1: row held at its kink (working set)
    freeF = np.ones((m, n))  # 0: row in the working set
    bxx, bxy, byy = beta * ax * ax, beta * ax * ay, beta * ay * ay
    # working set, at most two lines, kept as (N,) arrays
    i1 = np.zeros(n, dtype=np.int64)
    i2 = np.zeros(n, dtype=np.int64)
    n_eq = np.zeros(n, dtype=np.int64)
    a1x, a1y, a2x, a2y = (np.zeros(n) for _ in range(4))
    k1, k2 = np.zeros(n, dtype=bool), np.zeros(n, dtype=bool)  # kink (True) or wall
    al1, al2 = np.zeros(n), np.zeros(n)
    if seed_walls:
        # Warm start of the working set: walls the start point already sits on (within
        # rounding; e.g. last step's box corner).  Up to two independent ones; any that
        # should not be active leave again through the multiplier test.
        tol_w = 1e-11 * (1.0 + np.abs(d) + emaxB * wall_f)
        onw = wall_f * (np.abs(e - emaxB) <= tol_w)
        has1 = onw.max(0) > 0
        if np.any(has1):
            j1 = np.argmax(onw, axis=0)
            cols = np.arange(n)
            b1x, b1y = ax[j1, cols], ay[j1, cols]
            indep = onw * (np.abs(ax * b1y - ay * b1x) > 1e-9)
            has2 = has1 & (indep.max(0) > 0)
            j2 = np.argmax(indep, axis=0)
            c1, c2 = np.flatnonzero(has1), np.flatnonzero(has2)
            i1[c1], a1x[c1], a1y[c1], al1[c1] = j1[c1], b1x[c1], b1y[c1], alpha[j1[c1], c1]
            i2[c2], a2x[c2], a2y[c2], al2[c2] = j2[c2], ax[j2[c2], c2], ay[j2[c2], c2], alpha[j2[c2], c2]
            freeF[j1[c1], c1] = 0.0
            freeF[j2[c2], c2] = 0.0
            n_eq = has1.astype(np.int64) + has2
    alive = np.ones(n, dtype=bool)
    stalled = np.zeros(n, dtype=bool)
    it = 0
    while idx.size and it < max_iter:
        it += 1
        nn = idx.size
        # ---- current piece's model -------------------------------------------------
        onm = onf * (1.0 - kinkE)
        gcoef = (alpha + beta * e) * onm
        h00 = w0 + (bxx * onm).sum(0)
        h01 = (bxy * onm).sum(0)
        h11 = w1 + (byy * onm).sum(0)
        gx0 = w0 * vx + f0
        gy0 = w1 * vy + f1
        gx = gx0 + (gcoef * ax).sum(0)
        gy = gy0 + (gcoef * ay).sum(0)
        # ---- Newton direction on the working set -------------------------------------
        det = h00 * h11 - h01 * h01
        p0x = -(h11 * gx - h01 * gy) / det
        p0y = -(h00 * gy - h01 * gx) / det
        ux, uy = -a1y, a1x
        uhu = ux * (h00 * ux + h01 * uy) + uy * (h01 * ux + h11 * uy)
        tau = -(ux * gx + uy * gy) / np.where(uhu > 0, uhu, 1.0)
        px = np.where(n_eq == 0, p0x, np.where(n_eq == 1, tau * ux, 0.0))
        py = np.where(n_eq == 0, p0y, np.where(n_eq == 1, tau * uy, 0.0))
        pn = np.hypot(px, py)
        # stationary: no step, or the last line search could not move (rounding: a step just
        # above tol whose exact line search ends at t = 0 would otherwise repeat forever)
        stat = (pn <= tol * (1.0 + np.hypot(vx, vy))) | stalled
        stalled = np.zeros(stat.shape, dtype=bool)
        px = np.where(stat, 0.0, px)
        py = np.where(stat, 0.0, py)
        # ---- multiplier test where stationary ------------------------------------------
        lam1, lam2 = _multipliers(n_eq, gx, gy, a1x, a1y, a2x, a2y)
        bad1, bad2 = _badness(n_eq, lam1, lam2, k1, k2, al1, al2)
        ltol = 1e-10 * (1.0 + np.abs(gx) + np.abs(gy))
        done = stat & (np.maximum(bad1, bad2) <= ltol)
        drop = stat & ~done
        if np.any(drop):
            use2 = bad2 > bad1
            j = np.where(use2, i2, i1)
            lam = np.where(use2, lam2, lam1)
            kj = np.where(use2, k2, k1)
            cd = np.flatnonzero(drop)
            jd = j[cd]
            # kink left with lam > alpha -> quadratic side, lam < 0 -> off side;
            # wall left -> quadratic side (hard rows, emax = 0: off).
            new_on = np.where(kj[cd], lam[cd] > 0, ~hard_b[jd, cd])
            kinkE[jd, cd] = 0.0
            freeF[jd, cd] = 1.0
            onf[jd, cd] = new_on
            sh = drop & ~use2  # slot 1 dropped: slot 2 moves up
            i1 = np.where(sh, i2, i1)
            a1x, a1y = np.where(sh, a2x, a1x), np.where(sh, a2y, a1y)
            k1, al1 = np.where(sh, k2, k1), np.where(sh, al2, al1)
            n_eq = n_eq - drop
        # ---- line search where moving ------------------------------------------------
        move = ~stat
        if np.any(move):
            ap = ax * px + ay * py
            thr = 1e-14 * pn
            up_f = (ap > thr) * freeF
            dn_f = (ap < -thr) * freeF
            # walls: every free row moving up with a finite wall (hard rows too:
            # their wall is at e = 0); non-smooth kinks block as well.
            bw = up_f * wall_f
            tbw = (emaxB - e) / (ap * bw + (1.0 - bw)) * bw + _BIG * (1.0 - bw)
            bk = nonsm_f * (up_f * (1.0 - onf) + dn_f * onf)
            tbk = (-e) / (ap * bk + (1.0 - bk)) * bk + _BIG * (1.0 - bk)
            tb = np.maximum(np.minimum(tbw, tbk), 0.0)
            t_block = tb.min(0)
            # exact line search: phi'(t) = c0 + c1 t + sum_smooth beta ap (e + t ap)_+
            smf = smooth_f * freeF
            nsm_on = onm * (1.0 - smf)
            bap = beta * ap * smf
            c0 = px * gx0 + py * gy0 + ((alpha + beta * e) * ap * nsm_on).sum(0)
            c1 = w0 * px * px + w1 * py * py + (beta * ap * ap * nsm_on).sum(0)
            pos = e > 0
            s0 = (pos | ((e == 0) & (ap > 0))).astype(float)
            cr = smf * ((e * ap) < 0)
            tau_c = (-e) / (ap * cr + (1.0 - cr)) * cr + _BIG * (1.0 - cr)
            dphi = c0 + (bap * np.maximum(e, 0.0)).sum(0)
            sig = c1 + (bap * ap * s0).sum(0)
            root = -dphi / sig
            nxt = tau_c.min(0)
            fin_root = move & (root <= np.minimum(nxt, t_block))
            fin_blk = move & ~fin_root & (t_block <= nxt)
            first = fin_root
            t_fin = np.where(fin_root, np.maximum(root, 0.0), 0.0)
            t_fin = np.where(fin_blk, t_block, t_fin)
            ls = move & ~fin_root & ~fin_blk
            if np.any(ls):  # walk on across smooth breakpoints (on the few agents concerned)
                w = np.flatnonzero(ls)
                e_w, ap_w, bap_w, s0_w, tc_w = e[:, w], ap[:, w], bap[:, w], s0[:, w], tau_c[:, w]
                c0_w, c1_w, tb_w = c0[w], c1[w], t_block[w]
                t = nxt[w]
                tf = t.copy()
                act_w = np.ones(w.size, dtype=bool)
                for _ in range(m + 1):
                    tt = t[None, :]
                    dphi = c0_w + c1_w * t + (bap_w * np.maximum(e_w + tt * ap_w, 0.0)).sum(0)
                    passed = tc_w <= tt
                    sig = c1_w + (bap_w * ap_w * np.abs(s0_w - passed)).sum(0)
                    root = t - dphi / sig
                    nx = (tc_w + _BIG * passed).min(0)
                    fr = act_w & (root <= np.minimum(nx, tb_w))
                    fb = act_w & ~fr & (tb_w <= nx)
                    tf = np.where(fr, np.maximum(root, t), tf)
                    tf = np.where(fb, tb_w, tf)
                    act_w &= ~fr & ~fb
                    if not np.any(act_w):
                        break
                    t = np.where(act_w, nx, t)
                    tf = np.where(act_w, t, tf)  # safety net if the loop runs out
                t_fin[w] = tf
            blocked = move & (t_fin >= t_block) & (t_block < 0.5 * _BIG)
            stalled = move & ~blocked & (t_fin * pn <= tol * (1.0 + np.hypot(vx + t_fin * px, vy + t_fin * py)))
            vx = vx + t_fin * px
            vy = vy + t_fin * py
            e = ax * vx + ay * vy - d
            on_before = onf
            onf = onf * (1.0 - smf) + smf * (e > 0)
            if np.any(blocked):
                cb = np.flatnonzero(blocked)
                sub = tb[:, cb]
                jbb = np.argmax(sub == t_block[cb], axis=0)
                isk = tbk[jbb, cb] < tbw[jbb, cb]
                kinkE[jbb, cb] = isk
                freeF[jbb, cb] = 0.0
                s1 = n_eq[cb] == 0
                c_1, j_1, c_2, j_2 = cb[s1], jbb[s1], cb[~s1], jbb[~s1]
                i1[c_1], a1x[c_1], a1y[c_1], k1[c_1], al1[c_1] = j_1, ax[j_1, c_1], ay[j_1, c_1], isk[s1], alpha[j_1, c_1]
                i2[c_2], a2x[c_2], a2y[c_2], k2[c_2], al2[c_2] = j_2, ax[j_2, c_2], ay[j_2, c_2], isk[~s1], alpha[j_2, c_2]
                n_eq = n_eq + blocked
            # A first-piece Newton step with no breakpoint on the way lands on the
            # minimiser of the (unchanged) piece: test its multipliers right away
            # (only if the line search's first piece is the model's piece: rows
            # sitting exactly on a smooth kink may differ).
            landed = first & ~blocked
            if np.any(landed):
                landed &= (smf * np.abs(s0 - on_before)).sum(0) == 0
                hpx = h00 * px + h01 * py
                hpy = h01 * px + h11 * py
                gnx, gny = gx + t_fin * hpx, gy + t_fin * hpy
                l1, l2 = _multipliers(n_eq, gnx, gny, a1x, a1y, a2x, a2y)
                b1, b2 = _badness(n_eq, l1, l2, k1, k2, al1, al2)
                ltol2 = 1e-10 * (1.0 + np.abs(gnx) + np.abs(gny))
                done = done | (landed & (n_eq <= 1) & (np.maximum(b1, b2) <= ltol2))
        iters[idx[alive]] += 1
        # ---- retire converged agents -------------------------------------------------
        # (converged agents stay put if iterated again: compress only now and then)
        newly = done & alive
        if np.any(newly):
            out_vx[idx[newly]] = vx[newly]
            out_vy[idx[newly]] = vy[newly]
            conv[idx[newly]] = True
            alive &= ~done
            if not alive.any():
                idx = idx[:0]
                break
            if (~alive).sum() * 2 >= nn or nn < 64:
                keep = alive
                idx = idx[keep]
                (vx, vy, i1, i2, n_eq, a1x, a1y, a2x, a2y, k1, k2, al1, al2, w0, w1, f0, f1, alive, stalled) = (
                    x[keep] for x in (vx, vy, i1, i2, n_eq, a1x, a1y, a2x, a2y, k1, k2, al1, al2, w0, w1, f0, f1,
                                      alive, stalled))
                (ax, ay, d, alpha, beta, emaxB, wall_f, e, onf, kinkE, freeF, hard_b, smooth_f, nonsm_f,
                 bxx, bxy, byy) = (x[:, keep] for x in (
                    ax, ay, d, alpha, beta, emaxB, wall_f, e, onf, kinkE, freeF, hard_b, smooth_f, nonsm_f,
                    bxx, bxy, byy))
    if idx.size:
        out_vx[idx[alive]] = vx[alive]
        out_vy[idx[alive]] = vy[alive]
    return out_vx, out_vy, conv, iters


def _multipliers(n_eq, gx, gy, a1x, a1y, a2x, a2y):
    """Multipliers of the working set: grad + lam1 a1 + lam2 a2 = 0."""
    lam1 = np.where(n_eq == 1, -(a1x * gx + a1y * gy), 0.0)
    det2 = a1x * a2y - a2x * a1y
    det2s = np.where(n_eq == 2, det2, 1.0)
    lam1 = np.where(n_eq == 2, (a2x * gy - gx * a2y) / det2s, lam1)
    lam2 = np.where(n_eq == 2, (gx * a1y - a1x * gy) / det2s, 0.0)
    return lam1, lam2


def _badness(n_eq, lam1, lam2, k1, k2, al1, al2):
    """How far each working-set multiplier is outside its allowed range (k: kink)."""
    bad1 = np.where(k1, np.maximum(-lam1, lam1 - al1), -lam1)
    bad2 = np.where(k2, np.maximum(-lam2, lam2 - al2), -lam2)
    bad1 = np.where(n_eq >= 1, bad1, -np.inf)
    bad2 = np.where(n_eq == 2, bad2, -np.inf)
    return bad1, bad2


def wall_violation(L: Lines, vx, vy) -> np.ndarray:
    """(N,) largest violation of a wall (e > e_max), in normalised units."""
    e = _row_e(L, vx, vy)
    return np.max(np.maximum(e - L.emax, 0.0), axis=1)


def phase1(L: Lines, max_iter: int = 100, start: tuple[np.ndarray, np.ndarray] | None = None):
    """A point that satisfies every wall of ``L`` if one exists.

    Tries ``start`` (e.g. last step's solution: a warm start) and then v = 0; where
    neither satisfies every wall it minimises ``reg/2 |v|^2 + sum_walls (a v - d -
    e_max)_+`` (exact penalty, tiny regularisation) from v = 0.  For inconsistent
    walls this is the point of least total (normalised) violation.  Returns (vx,
    vy, violation, converged).
    """
    n = L.ax.shape[0]
    vx = np.zeros(n)
    vy = np.zeros(n)
    if start is not None:
        sx, sy = start
        ok_w = (wall_violation(L, sx, sy) <= 0.0) & np.isfinite(sx) & np.isfinite(sy)
        vx = np.where(ok_w, sx, 0.0)
        vy = np.where(ok_w, sy, 0.0)
        viol0 = np.zeros(n)
        if not ok_w.all():
            rest = ~ok_w
            viol0[rest] = wall_violation(L.take(rest), vx[rest], vy[rest])
    else:
        viol0 = wall_violation(L, vx, vy)
    need = viol0 > 0
    conv = np.ones(n, dtype=bool)
    if np.any(need):
        S = L.take(need)
        walls = np.isfinite(S.emax)
        ub = np.where(walls, S.d + np.where(walls, S.emax, 0.0), 1.0)
        m = ub.shape[1]
        P = make_lines(
            np.where(walls, S.ax, 0.0), np.where(walls, S.ay, 0.0), ub,
            np.ones((S.ax.shape[0], m)), np.zeros((S.ax.shape[0], m)), np.full(ub.shape, np.inf),
            np.full(S.ax.shape[0], _PHASE1_REG), np.full(S.ax.shape[0], _PHASE1_REG),
            np.zeros(S.ax.shape[0]), np.zeros(S.ax.shape[0]), walls,
        )
        px, py, pc, _ = active_set(P, np.zeros(S.ax.shape[0]), np.zeros(S.ax.shape[0]), max_iter=max_iter)
        vx[need], vy[need], conv[need] = px, py, pc
    viol = wall_violation(L, vx, vy) if np.any(need) else np.zeros(n)
    return vx, vy, viol, conv


def take_columns(qp: QPBatch, cols: np.ndarray) -> QPBatch:
    """The batch restricted to row slots ``cols`` (every agent)."""
    per_row = ("A", "b", "c", "has_slack", "active", "kind", "slack_lo", "slack_hi", "slack_w", "slack_f", "neighbor")
    kw = {name: getattr(qp, name) for name in qp.__dataclass_fields__}
    for name in per_row:
        if kw[name] is not None:
            kw[name] = kw[name][:, cols]
    return QPBatch(**kw)


class BatchedSolver:
    """Exact solver of QP (11) for every agent at once (vectorised numpy).

    ``solve(qp)`` returns a QPSolution with the same status rules as OsqpSolver:
    solved and every row within ``check_tol`` -> STATUS_SOLVED; walls
    inconsistent -> STATUS_FALLBACK_INFEASIBLE; not converged, non-finite data or
    failed row check -> STATUS_FALLBACK_SOLVER.  Fallback agents get
    ``fallback.fallback_velocity``.  ``solve_time_s`` is the batch wall time
    divided evenly among the agents.
    """

    def __init__(self, max_iter: int = 100, check_tol: float = 1e-6, feas_tol: float = 1e-9,
                 warm_start: bool = True):
        self.max_iter = max_iter
        self.check_tol = check_tol
        self.feas_tol = feas_tol
        self.warm_start = warm_start
        self.last_iterations: np.ndarray | None = None
        self._v_prev: np.ndarray | None = None  # last step's solutions (warm start)

    def solve(self, qp: QPBatch) -> QPSolution:
        from .fallback import fallback_velocity

        t0 = time.perf_counter()
        n, k_all = qp.n_agents, qp.n_slots
        status = np.full(n, STATUS_SOLVED, dtype=np.int64)
        v = np.zeros((n, 2))
        s = np.zeros((n, k_all))
        iters = np.zeros(n, dtype=np.int64)
        warm = None
        if self.warm_start and self._v_prev is not None and self._v_prev.shape == (n, 2):
            warm = self._v_prev
        try:
            # Each agent's used slots end at its last active row (pair rows are filled
            # by rank): agents are solved in up to two groups, each on only the slots
            # it uses, so that a few crowded agents do not make everyone pay for
            # their padding.
            act = qp.active
            used = np.where(act.any(axis=1), k_all - np.argmax(act[:, ::-1], axis=1), 0)
            k_max = max(int(used.max()), 1) if n else 1  # keep one slot (all padding is fine)
            k_small = max(int(np.percentile(used, 75)), 1) if n else 1
            groups = [(slice(None), k_max)]
            if n >= 64 and k_max - k_small >= 3:
                small = used <= k_small
                groups = [(np.flatnonzero(small), k_small), (np.flatnonzero(~small), k_max)]
            for idx, k in groups:
                sub = qp if isinstance(idx, slice) else qp.take(idx)
                if k < k_all:
                    sub = take_columns(sub, slice(0, k))
                start = None if warm is None else warm[idx]
                gv, gs, gst, git = self._solve_core(sub, start)
                v[idx], status[idx], iters[idx] = gv, gst, git
                s[idx, :k] = gs
        except Exception:  # never raise from the control loop
            status[:] = STATUS_FALLBACK_SOLVER
            s = np.zeros((n, k_all))
        self.last_iterations = iters
        fb = np.flatnonzero(status != STATUS_SOLVED)
        if fb.size:
            v[fb] = fallback_velocity(qp, fb)
            s[fb] = best_slacks(qp.take(fb), v[fb])
        v = np.nan_to_num(v, nan=0.0, posinf=0.0, neginf=0.0)
        s = np.nan_to_num(s, nan=0.0, posinf=0.0, neginf=0.0)
        self._v_prev = np.where((status == STATUS_SOLVED)[:, None], v, np.nan)
        dt = time.perf_counter() - t0
        return QPSolution(v=v, s=s, status=status, solve_time_s=np.full(n, dt / max(n, 1)))

    def _solve_core(self, qp: QPBatch, start: np.ndarray | None):
        """(v, s, status, iterations) of every agent of ``qp`` (no fallback applied)."""
        n = qp.n_agents
        status = np.full(n, STATUS_SOLVED, dtype=np.int64)
        v = np.zeros((n, 2))
        with np.errstate(all="ignore"):
            L, bad, nonfinite = eliminate(qp)
            vx, vy, viol, c1 = phase1(L, self.max_iter, None if start is None else (start[:, 0], start[:, 1]))
            scale = 1.0 + np.max(np.where(np.isfinite(L.emax), np.abs(L.d), 0.0), axis=1)
            # Non-finite data: the solver cannot say anything about feasibility (status
            # "solver") unless the data are already known to be infeasible.
            infeas = bad | (~nonfinite & (viol > self.feas_tol * scale))
            ok = ~infeas & ~nonfinite
            conv = np.zeros(n, dtype=bool)
            iters = np.zeros(n, dtype=np.int64)
            if ok.all():
                v[:, 0], v[:, 1], conv, iters = active_set(L, vx, vy, self.max_iter)
            elif ok.any():
                sx, sy, sc, si = active_set(L.take(ok), vx[ok], vy[ok], self.max_iter)
                v[ok, 0], v[ok, 1], conv[ok], iters[ok] = sx, sy, sc, si
            s = best_slacks(qp, v)
            good = conv & check_rows(qp, v, s, self.check_tol)
            status[infeas] = STATUS_FALLBACK_INFEASIBLE
            status[~infeas & ~good] = STATUS_FALLBACK_SOLVER
        return v, s, status, iters
