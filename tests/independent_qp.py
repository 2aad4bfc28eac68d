"""An independent rebuild of every agent's QP (11), and a KKT check of a returned solution.

Written from the paper's equations and the README's statement of this project's additions, not
from the assembler: nothing here imports ftcbf_mj.control's row builders, FleetParams or
inputs.py, and nothing calls check_rows, best_slacks or a solver of the package.  It reads the
scene's own data (AgentSpec, ControllerParams, the safe set) and the step's Observations.

Scope: holonomic agents (single integrators, the paper's setting), ellipse or no safe set, no
workspace, no user barriers, no rate rows (both presets have holonomic_accel_limit = 0),
velocity_error = 0, estimator = "raw", no deadlock bias (a test must not hand it a deadlocked agent)
and no anticipation (deadlock_anticipation = 0: its cost term is checked in tests/test_control.py).

Rows, per agent i (a . v + c s <= b with slack s in [lo, hi], cost 1/2 w s^2 + f s):

* (11b) |v_x|, |v_y| <= u_max: four hard rows;
* (11c) grad V . v <= delta_1 V - a_1 max(0,V)^g_1 - a_2 max(0,V)^g_2, V = |x - g|^2 - r_G^2,
  grad V = 2 (x - g), a_1 = a_2 = mu pi / (2 T), g_1,2 = 1 +- 1/mu; delta_1 free, cost w_1, q;
  with clf_normalization = "capped" delta_1's coefficient is min(V, L |x - g|) for V > 0,
  L = 2 sqrt(w_1 / w_u) (control/rows.py, "Far goals");
  and where the speed that minimises the cost along the goal direction t with delta_1 eliminated,
  argmin_s 1/2 w_u s^2 + q delta_1(s) + 1/2 w_1 delta_1(s)^2, delta_1(s) = (decay - |grad V| s) / coef,
  exceeds max(1.1 u_max / max(|t_x|, |t_y|), q / (2 sqrt(w_u w_1))) (1.1 times the box's speed along
  t, or the capped row's peak preferred speed if larger), coef is raised until it
  equals it (found here by bisection on coef, control/rows.py "Keeping the goal direction");
* (11d) grad h_S . v <= -delta_2 h_S, h_S = (x - c)^T Q (x - c) - 1, Q = R diag(1/a^2, 1/b^2) R^T,
  right-hand side -dt lambda_max(Q) (sqrt 2 u_max)^2 with safe_set_tightening; cost w_2;
* (11e) for every sensed j not dropped: grad_i h~ . v <= -delta_j h~ - 2 (x_i - x^_j)^T v^_j with
  h~ = D^2 - |x_i - x^_j|^2, D = d_s + eps (+ 2 sqrt 2 u_max dt against a neighbour that does not
  avoid, with surprise_margin); with neighbor_velocity = "worst" the last term is the larger of
  the filtered and the latest estimate; cost w_n.  Dropping (Definition 2 with the sign of (9)
  fixed): j is robustly cooperative when -2 r . (v_i - v^_j) <= k_c (-h~), v_i the agent's
  measured velocity; "noncooperative_plain" drops it then, "noncooperative" only beyond
  D + 2 eps + 2 sqrt 2 u_max dt, "all" never; a neighbour flagged cooperative = false is never
  dropped; an agent that does not avoid has no pair rows;
* inside_reach = "robust": a pair with h~ > 0 whose neighbour does not avoid, or whose estimate
  is inside D - eps, gets two cone rows instead: for u = the unit vector of x_i - x^_j turned by
  +-beta, sin beta = min(eps / |r|, sin 75 deg), u . v_i >= max(u . v^_j, u . v^_j,latest) + s_rec - sigma,
  sigma in [0, s_rec], s_rec = min(k_rec (D - |r|), 0.5 sqrt 2 u_max), cost recovery_weight;
* slacks delta_2, delta_j: "discrete" [0, slack_max or 0.5/dt], "nonnegative" [0, inf), "free".

Cost on v: 1/2 (w_u + w_s) |v|^2 - w_s u_prev . v (the smoothing term, w_s = weight_smoothing).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from scipy.optimize import linprog, nnls

KIND_INPUT, KIND_CLF, KIND_SAFE, KIND_PAIR = "input", "clf", "safe", "pair"


@dataclass
class Row:
    kind: str
    a: np.ndarray  # (2,)
    b: float
    c: float = 0.0
    lo: float = 0.0
    hi: float = 0.0
    w: float = 1.0
    f: float = 0.0
    neighbor: int = -1
    slack: bool | None = None  # has its own slack (None: from the kind)

    @property
    def soft(self) -> bool:
        return self.slack if self.slack is not None else self.kind in (KIND_CLF, KIND_SAFE, KIND_PAIR)


@dataclass
class AgentQP:
    """min 1/2 sum_d v_w[d] v_d^2 + v_f . v + sum_rows (1/2 w s^2 + f s), rows a . v + c s <= b, lo <= s <= hi."""

    v_w: np.ndarray | float
    v_f: np.ndarray
    rows: list[Row] = field(default_factory=list)


def _slack_bounds(c, dt) -> tuple[float, float]:
    if c.slack_bounds == "free":
        return -math.inf, math.inf
    if c.slack_bounds == "nonnegative":
        return 0.0, math.inf
    return 0.0, (c.slack_max if c.slack_max > 0 else 0.5 / dt)


def rebuild(scene, obs, u_prev: np.ndarray) -> list[AgentQP]:
    """Every agent's QP (11) from the scene and one step's observations (module doc)."""
    dt = scene.control_dt
    out = []
    for i, ag in enumerate(scene.agents):
        c = ag.controller
        assert ag.robot.kind == "holonomic" and c.holonomic_accel_limit == 0 and c.velocity_error == 0
        assert c.estimator == "raw", "the set-membership estimate is not rebuilt here"
        x = obs.own_position[i]
        L = c.input_limit
        vmax = math.sqrt(2.0) * L
        qp = AgentQP(v_w=c.weight_input + c.weight_smoothing, v_f=-c.weight_smoothing * np.asarray(u_prev[i], float))
        for a in ([1.0, 0.0], [-1.0, 0.0], [0.0, 1.0], [0.0, -1.0]):
            qp.rows.append(Row(KIND_INPUT, np.array(a), L))
        # (11c)
        g = np.asarray(ag.goal, float)
        V = float((x - g) @ (x - g) - c.goal_radius ** 2)
        a12 = c.mu * math.pi / (2.0 * c.fixed_time)
        g1, g2 = 1.0 + 1.0 / c.mu, 1.0 - 1.0 / c.mu
        Vp = max(V, 0.0)
        coef = V
        if c.clf_normalization == "capped" and V > 0:
            coef = min(V, 2.0 * math.sqrt(c.weight_clf / c.weight_input) * float(np.linalg.norm(x - g)))
            coef = _direction_capped(coef, x, g, a12 * Vp ** g1 + a12 * Vp ** g2, c)
        qp.rows.append(Row(KIND_CLF, 2.0 * (x - g), -(a12 * Vp ** g1 + a12 * Vp ** g2), c=-coef, lo=-math.inf,
                           hi=math.inf, w=c.weight_clf, f=c.clf_linear_cost))
        lo, hi = _slack_bounds(c, dt)
        # (11d)
        s = ag.safe_set
        if s is not None:
            assert hasattr(s, "semi_axes"), "ellipse safe sets only"
            ca, sa = math.cos(s.angle), math.sin(s.angle)
            R = np.array([[ca, -sa], [sa, ca]])
            Q = R @ np.diag([1.0 / s.semi_axes[0] ** 2, 1.0 / s.semi_axes[1] ** 2]) @ R.T
            d = x - np.asarray(s.center, float)
            h = float(d @ Q @ d - 1.0)
            b = -dt * float(np.max(np.linalg.eigvalsh(Q))) * vmax ** 2 if c.safe_set_tightening else 0.0
            qp.rows.append(Row(KIND_SAFE, 2.0 * Q @ d, b, c=h, lo=lo, hi=hi, w=c.weight_safe_set))
        # (11e), cone rows
        if ag.avoids_agents:
            for p in np.flatnonzero(obs.pair_i == i):
                j = int(obs.pair_j[p])
                nb = scene.agents[j]
                xh, vh = obs.est_position[p], obs.est_velocity[p]
                vr = obs.est_velocity_recent[p] if obs.est_velocity_recent is not None else vh
                D = c.safety_distance + c.measurement_error + c.tracking_margin
                if c.surprise_margin and not nb.avoids_agents:
                    D += 2.0 * math.sqrt(2.0) * nb.controller.input_limit * dt
                r = x - xh
                dist = float(np.linalg.norm(r))
                ht = D ** 2 - dist ** 2
                coop = -2.0 * r @ (obs.own_velocity[i] - vh) <= c.cooperation_gain * (-ht)
                guard = D + 2.0 * c.measurement_error + c.guard_factor * (vmax + math.sqrt(2.0)
                                                                          * nb.controller.input_limit) * dt
                drop = {"all": False, "noncooperative_plain": bool(coop),
                        "noncooperative": bool(coop and dist > guard)}[c.neighbor_policy]
                if drop and nb.cooperative:
                    continue

                def closing(u):
                    return max(u @ vh, u @ vr) if c.neighbor_velocity == "worst" else u @ vh

                deep = (not nb.avoids_agents) or dist < D - c.measurement_error
                if c.inside_reach == "robust" and ht > 0 and deep and dist > 1e-9:
                    e = r / dist
                    sb = min(c.measurement_error / dist, math.sin(math.radians(75.0)))
                    cb = math.sqrt(1.0 - sb * sb)
                    s_rec = min(c.recovery_gain * (D - dist), 0.5 * vmax)
                    for side in (1.0, -1.0):
                        u = np.array([e[0] * cb - side * e[1] * sb, side * e[0] * sb + e[1] * cb])
                        qp.rows.append(Row(KIND_PAIR, -u, -closing(u) - s_rec, c=-1.0, lo=0.0, hi=s_rec,
                                           w=c.recovery_weight, neighbor=j))
                else:
                    qp.rows.append(Row(KIND_PAIR, -2.0 * r, -2.0 * closing(r), c=ht, lo=lo, hi=hi,
                                       w=c.weight_pair, neighbor=j))
        out.append(qp)
    return out


# --------------------------------------------------------------------------------------
# the QP as dense matrices, and its KKT conditions
# --------------------------------------------------------------------------------------


def dense(qp: AgentQP) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(H, F, G, h) of min 1/2 z'Hz + F'z s.t. G z <= h, z = [v, slack of each soft row];
    each inequality row scaled to unit norm."""
    soft = [k for k, r in enumerate(qp.rows) if r.soft]
    m = 2 + len(soft)
    H = np.zeros((m, m))
    F = np.zeros(m)
    H[0, 0], H[1, 1] = np.broadcast_to(np.asarray(qp.v_w, float), (2,))
    F[:2] = qp.v_f
    G, h = [], []
    for col, k in enumerate(soft, start=2):
        H[col, col] = qp.rows[k].w
        F[col] = qp.rows[k].f
    for k, r in enumerate(qp.rows):
        g = np.zeros(m)
        g[:2] = r.a
        if r.soft:
            col = 2 + soft.index(k)
            g[col] = r.c
            for sign, bound in ((1.0, r.hi), (-1.0, -r.lo)):
                if math.isfinite(bound):
                    e = np.zeros(m)
                    e[col] = sign
                    G.append(e)
                    h.append(bound)
        if r.b == math.inf:
            continue  # never binds
        if r.b == -math.inf:
            G.append(np.zeros(m))  # cannot hold: 0 <= -1
            h.append(-1.0)
            continue
        n = np.linalg.norm(g)
        G.append(g / n if n > 0 else g)  # a zero row stays 0 <= b (infeasible when b < 0)
        h.append(r.b / n if n > 0 else r.b)
    return H, F, np.array(G).reshape(-1, m), np.array(h)


def best_slacks(qp: AgentQP, v: np.ndarray) -> np.ndarray:
    """Each soft row's optimal slack for fixed v: argmin 1/2 w s^2 + f s on {lo <= s <= hi, c s <= b - a.v}."""
    out = []
    for r in qp.rows:
        if not r.soft:
            continue
        lo, hi = r.lo, r.hi
        room = r.b - r.a @ v
        if r.c > 0:
            hi = min(hi, room / r.c)
        elif r.c < 0:
            lo = max(lo, room / r.c)
        if lo > hi:  # no slack satisfies the row: the end nearest to it
            s = r.lo if r.c > 0 else r.hi
        elif r.w > 0:
            s = min(max(-r.f / r.w, lo), hi)
        else:  # a linear (or flat) slack cost: the end it pulls to (0 clipped when flat)
            s = lo if r.f > 0 else hi if r.f < 0 else min(max(0.0, lo), hi)
        out.append(s)
    return np.array(out)


@dataclass
class KKT:
    primal: float  # largest scaled row violation
    stationarity: float  # |H z + F + G_A' lambda|, scaled
    complementarity: float  # largest lambda_k * (h_k - G_k z)
    active: int


def kkt(qp: AgentQP, v: np.ndarray, act_tol: float = 1e-7) -> KKT:
    """KKT residuals of the rebuilt QP at (v, its best slacks): primal feasibility, stationarity with
    multipliers lambda >= 0 (dual feasibility by construction) on the rows active within ``act_tol``
    from a non-negative least-squares solve, and complementarity."""
    H, F, G, h = dense(qp)
    z = np.concatenate([np.asarray(v, float), best_slacks(qp, v)])
    gap = h - G @ z  # >= 0 when feasible (rows unit norm)
    grad = H @ z + F
    scale = 1.0 + np.linalg.norm(grad)
    act = np.flatnonzero(gap <= act_tol * (1.0 + np.abs(h)))
    if act.size:
        lam, _ = nnls(G[act].T, -grad, maxiter=50 * len(act) + 100)
        res = float(np.linalg.norm(G[act].T @ lam + grad))
        comp = float(np.max(lam * np.maximum(gap[act], 0.0))) if lam.size else 0.0
    else:
        res, comp = float(np.linalg.norm(grad)), 0.0
    return KKT(primal=float(max(0.0, -np.min(gap / (1.0 + np.abs(h))))) if gap.size else 0.0,
               stationarity=res / scale, complementarity=comp, active=int(act.size))


def feasible(qp: AgentQP) -> bool:
    """Whether the rebuilt rows admit any (v, s), by an LP (scipy's HiGHS)."""
    H, F, G, h = dense(qp)
    res = linprog(np.zeros(H.shape[0]), A_ub=G, b_ub=h, bounds=[(None, None)] * H.shape[0], method="highs")
    return res.status == 0


def assembled_rows(qpb, i: int, kind_names: dict[int, str]) -> list[Row]:
    """The assembler's active rows of agent i as Rows (kind by name), for a set comparison."""
    out = []
    for k in np.flatnonzero(qpb.active[i]):
        out.append(Row(kind_names[int(qpb.kind[i, k])], qpb.A[i, k].copy(), float(qpb.b[i, k]),
                       c=float(qpb.c[i, k]) if qpb.has_slack[i, k] else 0.0,
                       lo=float(qpb.slack_lo[i, k]) if qpb.has_slack[i, k] else 0.0,
                       hi=float(qpb.slack_hi[i, k]) if qpb.has_slack[i, k] else 0.0,
                       w=float(qpb.slack_w[i, k]) if qpb.has_slack[i, k] else 1.0,
                       f=float(qpb.slack_f[i, k]) if qpb.has_slack[i, k] else 0.0,
                       neighbor=int(qpb.neighbor[i, k])))
    return out


def from_batch(qpb, i: int) -> AgentQP:
    """Agent i of a QPBatch read as an AgentQP, by QPBatch's documented meaning (its docstring):
    active rows ``A v + c s <= b``, a slack only where ``has_slack``, cost 1/2 v_w v^2 + v_f v."""
    rows = assembled_rows(qpb, i, {k: "pair" for k in range(256)})
    for r, k in zip(rows, np.flatnonzero(qpb.active[i])):
        r.slack = bool(qpb.has_slack[i, k])
        if not r.slack:
            r.c = 0.0
    return AgentQP(v_w=qpb.v_w[i].copy(), v_f=qpb.v_f[i].copy(), rows=rows)


def _key(r: Row) -> tuple:
    return (r.kind, r.neighbor, round(float(r.a[0]), 6), round(float(r.a[1]), 6), round(r.b, 6))


def row_mismatches(mine: list[Row], theirs: list[Row], rtol: float = 1e-9) -> list[str]:
    """Differences between two row sets (empty when equal up to order and rounding)."""
    problems = []
    a, b = sorted(mine, key=_key), sorted(theirs, key=_key)
    if [(r.kind, r.neighbor) for r in a] != [(r.kind, r.neighbor) for r in b]:
        return [f"rows differ: rebuilt {[(r.kind, r.neighbor) for r in a]} vs assembled "
                f"{[(r.kind, r.neighbor) for r in b]}"]
    for r, s in zip(a, b):
        for name in ("a", "b", "c", "lo", "hi", "w", "f"):
            x, y = np.atleast_1d(getattr(r, name)).astype(float), np.atleast_1d(getattr(s, name)).astype(float)
            same = (np.isinf(x) & np.isinf(y) & (np.sign(x) == np.sign(y))) | np.isclose(x, y, rtol=rtol, atol=1e-9)
            if not np.all(same):
                problems.append(f"{r.kind} row (neighbour {r.neighbor}): {name} rebuilt {x} vs assembled {y}")
    return problems


def _preferred_speed(coef: float, gnorm: float, decay: float, c) -> float:
    """argmin over s of 1/2 w_u s^2 + q d(s) + 1/2 w_1 d(s)^2 with d(s) = (decay - gnorm s) / coef."""
    k = gnorm / coef  # d'(s) = -k
    # derivative: w_u s - q k - w_1 k (decay / coef - k s) = 0
    return (c.clf_linear_cost * k + c.weight_clf * k * decay / coef) / (c.weight_input + c.weight_clf * k * k)


def _direction_capped(coef: float, x: np.ndarray, g: np.ndarray, decay: float, c) -> float:
    """The CLF slack coefficient raised (by bisection) until the preferred speed along the goal
    direction is 1.1 times the box's speed along it (module doc); unchanged where it is below."""
    gnorm = 2.0 * float(np.linalg.norm(x - g))
    t = (g - x) / max(float(np.linalg.norm(x - g)), 1e-300)
    v_ref = max(1.1 * c.input_limit / max(abs(t[0]), abs(t[1])),
                c.clf_linear_cost / (2.0 * math.sqrt(c.weight_input * c.weight_clf)))
    if _preferred_speed(coef, gnorm, decay, c) <= v_ref:
        return coef
    lo, hi = coef, coef
    while _preferred_speed(hi, gnorm, decay, c) > v_ref:
        hi *= 2.0
    for _ in range(200):  # the preferred speed falls as coef grows on this side of its peak
        mid = 0.5 * (lo + hi)
        if _preferred_speed(mid, gnorm, decay, c) > v_ref:
            lo = mid
        else:
            hi = mid
    return 0.5 * (lo + hi)
