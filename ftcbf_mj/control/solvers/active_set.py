"""The exact solver of QP (11) for a whole fleet: compiled (numba), one agent at a time.

Slack elimination.  For fixed ``v`` the best slack of row ``k`` is a clip
(``problem.best_slacks``).  Write ``s* = clip(-f/w, lo, hi)`` for the slack's preferred value
and ``d = b - c s*``.  With ``e = A v - d`` (how far the row is violated when the slack sits at
``s*``) the row's cost as a function of ``v`` is

    psi(e) = 0                          e <= 0            (slack stays at s*)
           = alpha e + 1/2 beta e^2     0 < e <= e_max    (s = s* - e / c)
           = +inf                       e > e_max         (slack bound hit)

with ``beta = w / c^2``, ``alpha = -(w s* + f) / c >= 0`` (zero unless ``-f/w`` was clipped) and
``e_max = |c| * (distance from s* to the slack bound the row pushes against)``, possibly
infinite.  Hard rows (no slack, ``c = 0``, or ``e_max = 0``) are ``alpha = beta = 0, e_max = 0``:
a plain half-plane.  A slack whose coefficient nearly vanishes (``|c| < C_HARD sqrt(w)``, e.g.
V ~ 0 on the goal boundary, h~ ~ 0 at the reach) would give a curvature beyond 1e10: the row
is treated as the hard row ``A v <= b - c s*`` (it still holds exactly; the optimum moves by
O(1e-10)).  Each agent is left with the strictly convex 2-variable problem of :mod:`.kernel`.

Per agent, :func:`solve_kernel`

1. eliminates the slacks (:func:`_eliminate`);
2. finds a point satisfying every wall (``kernel.phase1``: last step's ``v`` if it does, else
   ``v = 0``, else the exact-penalty minimiser; a remaining violation above
   ``feas_tol (1 + max |d|)`` means infeasible);
3. minimises exactly (``kernel.minimise``), warm-started with the walls the start point sits on;
4. recomputes the best slacks and checks every row (:func:`_best_slacks_check`):
   ``STATUS_SOLVED`` only if the active set converged and the check passes;
5. gives every other agent the least-violation fallback command (:mod:`.fallback`).

Statuses: solved and every row within ``check_tol`` -> STATUS_SOLVED; walls inconsistent or
data known infeasible -> STATUS_FALLBACK_INFEASIBLE; not converged, non-finite data or a failed
row check -> STATUS_FALLBACK_SOLVER.

If the kernel itself raises (it should not: that is a bug or a broken numba install), the
whole call is handed to the independent reference solver (:class:`~.osqp.OsqpSolver`, same
status rules, its own fallback) and :attr:`CompiledSolver.kernel_failures` counts it; if that
raises too, every agent gets STATUS_FALLBACK_SOLVER and the fallback command.  The control loop
never sees an exception.

The kernels are compiled on first use and cached on disk (``cache=True``; see :mod:`.kernel`
on stale caches); :func:`warm_up` pays that cost up front.
"""

from __future__ import annotations

import math
import time

import numpy as np
from numba import njit

from ... import clock
from .fallback import f64, fallback_agent, fallback_velocity, kernel_arrays, warm_up_qp
from .kernel import INF, finite, finite_or_zero, minimise, nmax, nmin, normalise, phase1, scratch
from .osqp import OsqpSolver
from .problem import (
    STATUS_FALLBACK_INFEASIBLE,
    STATUS_FALLBACK_SOLVER,
    STATUS_SOLVED,
    QPBatch,
    QPSolution,
    best_slacks,
)

C_HARD = 1e-5  # |c| < C_HARD sqrt(w): the row is a wall at its preferred slack (curvature w/c^2 > 1e10)


@njit(cache=True)
def _eliminate(i, A, b, c, has_slack, active, slack_lo, slack_hi, slack_w, slack_f,
               ax, ay, d, alpha, beta, emax):
    """Eliminate agent i's slacks (module doc): fills line rows 0..m-1 (used rows only) and returns
    (m, bad, nonfinite): bad = data known infeasible (an active row with b = -inf, an empty slack
    interval), nonfinite = not solvable here (non-finite coefficients, slack weight <= 0)."""
    k_all = b.shape[1]
    m = 0
    bad = False
    nonfinite = False
    for k in range(k_all):
        act = active[i, k]
        bk = b[i, k]
        if act and bk == -INF:
            bad = True
        act = act and finite(bk)
        if not act:
            continue
        soft = has_slack[i, k]
        lo = slack_lo[i, k]
        hi = slack_hi[i, k]
        if soft:
            if lo > hi or lo == INF or hi == -INF:
                bad = True
            wk = slack_w[i, k]
            if not wk > 0:
                nonfinite = True  # unsupported slack weight
                w = 1.0
            else:
                w = wk
            f = slack_f[i, k]
            s_free = -f / w
            s_star = nmin(nmax(s_free, lo), hi)
            if not finite(s_star):
                s_star = 0.0
            interior = (s_free >= lo) and (s_free <= hi)
            ck = c[i, k]
            dk = bk - ck * s_star
            if finite(w) and abs(ck) < C_HARD * math.sqrt(w):  # a wall at the preferred slack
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
                    al = nmax(-(w * s_star + f) / c_safe, 0.0)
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
    normalise(m, ax, ay, d, alpha, beta, emax)
    for j in range(m):
        if not (finite(ax[j]) and finite(ay[j]) and finite(d[j]) and finite(alpha[j]) and finite(beta[j])
                and not math.isnan(emax[j])):
            nonfinite = True
    return m, bad, nonfinite


@njit(cache=True)
def _best_slacks_check(i, A, b, c, has_slack, active, slack_lo, slack_hi, slack_w, slack_f, vx, vy, tol,
                       s_out):
    """problem.best_slacks and problem.check_rows for agent i at (vx, vy), in one pass: fills
    s_out[i] and returns True if every active row holds within tol (1 + |b|)."""
    k_all = b.shape[1]
    ok = finite(vx) and finite(vy)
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
                hi = nmin(hi, r / ck)
            elif ck < 0:
                lo = nmax(lo, r / ck)
            s = nmin(nmax(s_free, lo), hi)
            if lo > hi:
                if ck > 0:
                    s = lo0
                elif ck < 0:
                    s = hi0
            s = finite_or_zero(s)
        s_out[i, k] = s
        if active[i, k]:
            lhs = av + ck * s
            viol = nmax(lhs - bk, 0.0)
            if has_slack[i, k]:
                viol = viol + (nmax(lo0 - s, 0.0) + nmax(s - hi0, 0.0))
            if math.isnan(viol):
                ok = False
            else:
                scale = 1.0 + (abs(bk) if finite(bk) else 0.0)
                if not viol <= tol * scale:
                    ok = False
    return ok


@njit(cache=True)
def solve_kernel(A, b, c, has_slack, active, slack_lo, slack_hi, slack_w, slack_f, v_w, v_f, fb_w, v_prev,
                 use_prev, max_iter, check_tol, feas_tol, v_out, s_out, status_out, iters_out):
    """Solve every agent's QP (steps 1-5 of the module doc); fills v_out (N, 2), s_out (N, K),
    status_out and iters_out."""
    n, k_all = b.shape
    kk = max(k_all, 1)
    (ax, ay, d, alpha, beta, emax, pax, pay, pd, palpha, pbeta, pemax, e, tau_c, on, s0,
     held) = scratch(kk)
    for i in range(n):
        m, bad, nonfinite = _eliminate(i, A, b, c, has_slack, active, slack_lo, slack_hi, slack_w, slack_f,
                                       ax, ay, d, alpha, beta, emax)
        w0 = v_w[i, 0]
        w1 = v_w[i, 1]
        f0 = v_f[i, 0]
        f1 = v_f[i, 1]
        if not (w0 > 0 and w1 > 0 and finite(w0) and finite(w1) and finite(f0) and finite(f1)):
            nonfinite = True
        vx = 0.0
        vy = 0.0
        conv = False
        iters = 0
        infeas = bad
        if not bad and not nonfinite:
            sx = v_prev[i, 0]
            sy = v_prev[i, 1]
            px, py, viol = phase1(m, ax, ay, d, alpha, beta, emax, sx, sy, use_prev, max_iter,
                                  pax, pay, pd, palpha, pbeta, pemax, e, on, held, tau_c, s0)
            scale = 0.0
            for j in range(m):
                if finite(emax[j]):
                    scale = nmax(scale, abs(d[j]))
            if viol > feas_tol * (1.0 + scale):
                infeas = True
            else:
                vx, vy, conv, iters = minimise(m, ax, ay, d, alpha, beta, emax, w0, w1, f0, f1, px, py,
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
            vx, vy = fallback_agent(i, A, b, c, has_slack, active, slack_lo, slack_hi, fb_w,
                                    ax, ay, d, alpha, beta, emax, pax, pay, pd, palpha, pbeta, pemax,
                                    e, on, held, tau_c, s0)
            _best_slacks_check(i, A, b, c, has_slack, active, slack_lo, slack_hi, slack_w, slack_f,
                               vx, vy, check_tol, s_out)
        v_out[i, 0] = finite_or_zero(vx)
        v_out[i, 1] = finite_or_zero(vy)
        status_out[i] = st
        iters_out[i] = iters


_WARM = {"done": False, "seconds": None}


def warm_up() -> float:
    """Compile (first run) or load from the on-disk cache (later runs) the solve kernel, once per
    process; returns the seconds it took (0 if already done).  The fallback kernel, which a run
    needs only when a QP fails, loads on first use (``ftcbf_mj.warmup`` compiles it up front)."""
    if _WARM["done"]:
        return 0.0
    t0 = time.perf_counter()
    CompiledSolver(warm=False).solve(warm_up_qp())
    _WARM["done"] = True
    _WARM["seconds"] = time.perf_counter() - t0
    return _WARM["seconds"]


class CompiledSolver:
    """``CompiledSolver().solve(qp) -> QPSolution``: the exact solver of QP (11) (module doc).

    Warm start: last step's solutions (where they were solved).  ``solve_time_s`` is the call's
    wall time divided evenly among the agents.  ``last_iterations``: active-set iterations per
    agent of the last call.  ``kernel_failures``: calls in which the kernel raised and OSQP
    answered instead (module doc).
    """

    backend = "numba"

    def __init__(self, max_iter: int = 100, check_tol: float = 1e-6, feas_tol: float = 1e-9,
                 warm_start: bool = True, warm: bool = True):
        self.max_iter = max_iter
        self.check_tol = check_tol
        self.feas_tol = feas_tol
        self.warm_start = warm_start
        self.last_iterations: np.ndarray = np.zeros(0, dtype=np.int64)
        self.kernel_failures = 0
        self._v_prev: np.ndarray | None = None
        self._reference: OsqpSolver | None = None  # built on the first kernel failure
        if warm:
            warm_up()

    def solve(self, qp: QPBatch) -> QPSolution:
        t0 = clock.now()
        n, k = qp.n_agents, qp.n_slots
        v = np.zeros((n, 2))
        s = np.zeros((n, k))
        status = np.zeros(n, dtype=np.int64)
        iters = np.zeros(n, dtype=np.int64)
        use_prev = self.warm_start and self._v_prev is not None and self._v_prev.shape == (n, 2)
        v_prev = f64(self._v_prev) if use_prev else np.zeros((n, 2))
        try:
            solve_kernel(*kernel_arrays(qp), v_prev, bool(use_prev), int(self.max_iter), float(self.check_tol),
                         float(self.feas_tol), v, s, status, iters)
        except Exception:  # never raise from the control loop: the reference solver takes this call
            self.kernel_failures += 1
            v, s, status, iters = self._reference_solve(qp)
        self.last_iterations = iters
        self._v_prev = np.where((status == STATUS_SOLVED)[:, None], v, np.nan)
        dt = clock.now() - t0
        return QPSolution(v=v, s=s, status=status, solve_time_s=np.full(n, dt / max(n, 1)))

    def _reference_solve(self, qp: QPBatch) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """(v, s, status, iterations) from OSQP; if that raises as well, the fallback for everyone."""
        n = qp.n_agents
        try:
            if self._reference is None:
                self._reference = OsqpSolver(n, qp.n_slots, check_tol=self.check_tol)
            sol = self._reference.solve(qp)
            return sol.v, sol.s, sol.status, self._reference.last_iterations.copy()
        except Exception:
            self._reference = None
            v = fallback_velocity(qp, np.arange(n))
            s = np.nan_to_num(best_slacks(qp, v), nan=0.0, posinf=0.0, neginf=0.0)
            return v, s, np.full(n, STATUS_FALLBACK_SOLVER, dtype=np.int64), np.zeros(n, dtype=np.int64)
