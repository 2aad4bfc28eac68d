"""Each agent's own rows of QP (11) and its cost on v, one function per family (no solving).

Every function writes its family into a :class:`~.solvers.problem.QPBatch` at the slots of the
layout in :mod:`.params` (or returns the rows, for the input limits), vectorised over agents,
from the agent's own state only.  Barrier rows read ``grad h . v + h delta <= b`` with their own
slack ``delta`` in ``[slack_min, slack_max]``.

Slack bounds.  The paper's slacks are free.  Wherever h < 0 (the states Theorem 2 is about) a
lower bound 0 changes nothing: a negative delta there only tightens the row and costs more, so
the QP's solution has delta >= 0 anyway.  In discrete time h > 0 happens (a noisy estimate, a
sampled overshoot), and there a free delta < 0 relaxes the row: the agent may close in.  So
``slack_bounds = "discrete"`` (the default) keeps delta in [0, slack_max] (slack_max default
0.5 / control_dt, since the two rows of a pair add: with delta dt < 1 a sampled row cannot
overshoot), ``"nonnegative"`` in [0, inf), ``"free"`` as printed.

Cost on v (a diagonal quadratic, so every row still holds whatever it is):

    1/2 w_u |v - v_nom|^2 + 1/2 w_s |v - v_prev|^2 [+ 1/2 k w_u |v - u_goal|^2]

* smoothing (w_s): the agent's own previous command; it removes the step-to-step chatter that
  real actuators cannot track.
* damped goal approach (:func:`goal_approach_cost`, agents with rate rows and ``goal_damping``
  k > 0): the CLF row pulls v toward the goal as hard as it can; an agent whose velocity changes
  by at most a dt per period then feels a central force with no damping and orbits its goal.
  ``u_goal = min(s_brake(d, a_b), cap) (goal - x) / d`` is the speed from which it stops within
  its distance d to the goal at its braking capability a_b (:func:`.reach.braking_speed`).

Input rows (11b) with the acceleration-aware additions (:func:`input_rows`): the input box
(holonomic) or the wheel-speed limits (diffdrive), the speed cap, and the rate rows (each wheel's
speed target changes by at most ``a dt / r`` per period, or each component of u by ``a dt``),
all boxes in the same coordinates, so their intersection is again 4 rows; the rate box is
centred on the previous command clipped into the limits, so it is never empty.

Fixed-time CLF (11c) (:func:`clf_row`): ``grad V . v - c delta_1 <= -(a_1 V^g_1 + a_2 V^g_2)``,
delta_1 free with linear cost q, V = |x - goal|^2 - r^2 or a user goal set's value; the paper
prints c = V.

Far goals (this project's deviation from the printed QP; ``clf_normalization``).  With c = V
an agent a distance d from its goal moving toward it at speed s needs delta_1 = (decay - 2 d s) / V,
so the cost's reward for speed, (q + w_1 delta_1) |grad V| / V per m/s ~ 2 (q + w_1 delta_1) / d,
fades like 1/d: minimising 1/2 w_u s^2 + q delta_1 + 1/2 w_1 delta_1^2 over s, the speed the cost
settles at peaks at d = L = 2 sqrt(w_1 / w_u) and falls beyond it toward 2 w_1 a_1 / w_u, which
is inversely proportional to T (a far goal is never reached by T).  ``"capped"`` (the default)
uses

    c = min(V, L |grad V| / 2),   L = 2 sqrt(w_1 / w_u)     (:func:`.clf_kernel.clf_coefficients`, step 1)

which is V within L of the goal (the printed row) and L d beyond it, where the reward for speed
stays at its peak value instead of fading.  c is a positive multiple of V wherever V > 0, so the
row is the printed one with delta_1 rescaled by c / V: the same feasible v for every delta_1 <= 0,
hence Theorem 2 (iii)'s certificate (the sign of delta_1 is all it uses) is unchanged; only the
cost of delta_1 > 0 changes.  The controller reports delta_1 in the paper's units (the row's
slack times c / V).  ``"paper"`` (L = inf) restores c = V.  Measurements: docs/liveness.md.

Keeping the goal direction (capped normalisation, holonomic robots; :func:`.clf_kernel.clf_coefficients`, step 2).
Eliminating delta_1, the cost along the goal direction t is that of a preferred speed

    s*(y) = (q y + w_1 y^2 v_FxT) / (w_u + w_1 y^2),   y = |grad V| / c,  v_FxT = decay / |grad V|,

and across t only w_u acts.  Far away v_FxT grows like d^2, so s* is far beyond the input box and
the box's nearest point to s* t is a corner: an agent heads up to 45 degrees off its goal
direction at 10 sqrt(2) m/s, sideways into its neighbours (docs/liveness.md, section 1).  Where s*(y) exceeds v_ref = max(``SPEED_MARGIN`` s_box, q / (2
sqrt(w_u w_1))), s_box = u_max / max(|t_x|, |t_y|) the box's speed along t and the second term the
capped row's peak preferred speed at L (15.8 m/s with the defaults: the pull is not weakened where
it was already at that level), c is raised to
|grad V| / y_ref with s*(y_ref) = v_ref,

    y_ref = 2 w_u v_ref / (q + sqrt(q^2 + 4 w_1 w_u v_ref (v_FxT - v_ref))),

so the preferred velocity is v_ref t: just outside a fast box along the goal direction, and at most
about 8 degrees off it for the 10 m/s box (45 degrees before).  c stays a
positive multiple of V: the same row, the same certificate.

Turning toward the goal (differential drives with nothing in sight: no neighbour sensed, no obstacle within R_s;
the same step 2).  A drive's
input set is its wheel diamond |u_f| / a + |u_l| / c <= 1 in body axes (a = r w_cap, c = 2 l a / b,
:func:`lone_diamond`), and the point turns the body only through u_l (w = u_l / l).  With s* far
beyond the diamond the cost along t is linear, so the QP takes the vertex that gives the most speed
along t: the forward one, u_l = 0, while the goal lies less than atan(b / 2 l) (56 degrees) off
the heading.  The robot drives on along its heading and curves round late (docs/liveness.md,
section 23).  For a drive with nothing in sight, v_ref = ``SPEED_MARGIN``
s_wheel, s_wheel = 1 / (|t_f| / a + |t_l| / c) the diamond's speed along t, without the peak term
(a drive's diamond lies far inside it): the preferred velocity is just outside the diamond along t,
and the robot turns toward its goal at once.  With a neighbour in sight the drive's pull stays
uncapped, because the deadlock bias and the anticipation are scaled to it; with an obstacle within
R_s too, where a route's waypoints already shape the path (docs/liveness.md, sections 23-25).

Stoppable near the goal (agents with the damped goal approach, either kind, either normalisation;
:func:`.clf_kernel.clf_coefficients`, step 3).  Within a few metres of the goal s* is several times the damped
approach's speed (it peaks where y = sqrt(w_u / w_1) and falls to v_FxT only as V -> 0), so the
row's pull outweighs the damping term: a rate-limited agent arrives too fast, overshoots and
circles its goal.  Where s* exceeds the damped approach's own speed
s_goal = min(s_brake(d, a_b), cap), c is raised by the same y_ref with v_ref = s_goal, so the row
and the damping term prefer the same speed: one from which the agent stops at its goal.  Only
within braking distance of the goal (s_brake(d, a_b) < cap): farther out the speed cap's rows
already bind, and a raised c there would weaken the row's pull, and with it the deadlock bias
scaled to that pull, everywhere.  Toward a waypoint (passed at speed, not stopped at) the
coefficient is left as it is.

Safe set (11d) (:func:`safe_set_rows`): an ellipse (1 row) or a box (4 face rows).  For the
ellipse, h(x + dt v) = h + dt grad.v + dt^2 v' Q v, so with ``safe_set_tightening`` (the
default) the row's right-hand side is the second-order term's bound -dt lambda_max(Q) s_max^2;
then h_{k+1} <= (1 - delta dt) h_k <= 0 exactly for a single integrator (0 as printed, without).  The workspace box (:func:`workspace_rows`) and user barriers
(:func:`barrier_rows`) are rows of the same form.

Braking at the safe set (:func:`.barrier_kernel.write_barrier_rows`, agents with a finite braking capability a_b,
inside their set).  With delta up to slack_max the row lets the agent move out along
n = grad h / |grad h| at (b + |h| delta) / |grad h|, about slack_max times its distance to the
boundary per second: a rate-limited robot at its speed cap reaches the boundary before it can
stop.  So delta <= (s_brake(d, a_b) |grad h| - b) / |h|, which makes the row read
"n . v <= s_brake(d, a_b)" (:func:`.reach.braking_speed`), with d a lower bound on the distance
to h = 0: for h = x'Qx - 1 (Hessian 2Q), h(x + e) <= h + grad h . e + lambda_max |e|^2, so the
boundary is at least d = 2 |h| / (|grad h| + sqrt(|grad h|^2 + 4 lambda_max |h|)) away
(d = |h| for a box face).  This only tightens the row.  User barriers keep slack_max.
"""

from __future__ import annotations

import numpy as np

from ..options import CLF_NORMALIZATIONS
from ..robots import point_velocity_to_unicycle, unicycle_to_wheels, wheel_limit_rows
from . import sets
from .barrier_kernel import write_barrier_rows
from .clf_kernel import write_clf_row
from .input_kernel import holonomic_input_bounds
from .params import CLF_ROW, N_INPUT_ROWS, FleetParams
from .reach import braking_speed_array
from .solvers.problem import ROW_CLF, ROW_INPUT, ROW_SAFE_SET, ROW_USER, QPBatch


def cost_terms(qp: QPBatch, p: FleetParams, u_prev: np.ndarray) -> None:
    """The cost on v: weight w_u + w_s, pull toward the nominal velocity and the previous command."""
    qp.v_w[:] = p.w_input[:, None]
    qp.v_f -= p.w_input[:, None] * p.nominal_velocity
    qp.v_w += p.w_smooth[:, None]
    qp.v_f -= p.w_smooth[:, None] * u_prev


def goal_approach_cost(qp: QPBatch, p: FleetParams, x: np.ndarray, goal: np.ndarray | None = None) -> None:
    """Damped goal approach of rate-limited agents (module doc): a cost term only, no row changes.
    ``goal``: the current targets (waypoints), default ``p.goal``."""
    if not p.any_damped:
        return
    m = damped(p)
    d_vec = (p.goal if goal is None else goal)[m] - x[m]
    d = np.linalg.norm(d_vec, axis=1)
    s = goal_approach_speed(p, m, d)
    u_goal = d_vec * (s / np.maximum(d, 1e-9))[:, None]
    w = (p.goal_damping[m] * p.w_input[m])[:, None]
    qp.v_w[m] += w
    qp.v_f[m] -= w * u_goal


def damped(p: FleetParams) -> np.ndarray:
    """(N,) bool: the agents with the damped goal approach (rate rows and ``goal_damping`` > 0)."""
    return p.damped_goal_approach


def goal_approach_speed(p: FleetParams, m: np.ndarray, d: np.ndarray) -> np.ndarray:
    """s_goal = min(s_brake(d, a_b), cap) of the agents ``m`` at distances ``d`` from their targets:
    the speed from which each stops at its target (module doc, damped goal approach)."""
    return np.minimum(braking_speed_array(d, p.brake_accel[m], p.control_dt), p.speed_cap[m])


def wheel_speed_cap(p: FleetParams, dd: np.ndarray) -> np.ndarray:
    """The wheel speed limit (rad/s) of the differential drives ``dd`` (mask or indices): the actuator limit, and the
    rim speed cap / max(1, 2 l / b) that keeps the point's speed under the speed cap."""
    rim = p.speed_cap[dd] / np.maximum(1.0, 2.0 * p.lookahead[dd] / p.track_width[dd])
    return np.minimum(p.max_wheel_speed[dd], rim / p.wheel_radius[dd])


def lone_diamond(p: FleetParams, alone: np.ndarray | None) -> np.ndarray:
    """(N, 2) the half-axes (forward, lateral) of the wheel diamond |u_f| / a + |u_l| / c <= 1 (a = r w_cap,
    c = 2 l a / b, w_cap of :func:`wheel_speed_cap`) of each differential drive with nothing in sight
    (``alone``, None: nobody is alone); 0 for every other agent (module doc, "Turning toward the goal")."""
    out = np.zeros((p.n, 2))
    if alone is None or not p.any_diffdrive:
        return out
    dd = p.is_diffdrive & alone
    if dd.any():
        a = p.wheel_radius[dd] * wheel_speed_cap(p, dd)
        out[dd, 0] = a
        out[dd, 1] = 2.0 * p.lookahead[dd] * a / p.track_width[dd]
    return out


def input_rows(p: FleetParams, heading: np.ndarray, u_prev: np.ndarray,
               prev_heading: np.ndarray | None) -> tuple[np.ndarray, np.ndarray]:
    """Rows (11b) ``A_u v <= b_u``, (N, 4, 2) and (N, 4): limits, speed cap and rate rows (module doc;
    holonomic agents' bounds: :func:`.input_kernel.holonomic_input_bounds`).

    ``heading``: the robots' headings now; ``u_prev`` and ``prev_heading``: the last command and
    the headings it was mapped at (None on the first step: robots start at rest).
    """
    n, dt = p.n, p.control_dt
    A_box, b_box = p.input_box
    A_in, b_in = A_box.copy(), b_box.copy()  # new arrays, written below
    rate = p.accel_limit > 0
    hol = p.holonomic_agents
    if hol.size:
        holonomic_input_bounds(hol, p.input_limit, p.speed_cap, p.accel_limit, u_prev, dt, p.holonomic_rate_rows, b_in)
    if p.any_diffdrive:
        dd = p.is_diffdrive
        l, rw, tw = p.lookahead[dd], p.wheel_radius[dd], p.track_width[dd]
        wcap = wheel_speed_cap(p, dd)
        A_w, _ = wheel_limit_rows(heading[dd], l, rw, tw, wcap)
        hi = np.repeat(wcap[:, None], 2, axis=1)  # [left, right]
        lo = -hi
        r = rate[dd]
        if r.any() and prev_heading is not None:
            v_, w_ = point_velocity_to_unicycle(u_prev[dd], prev_heading[dd], l)
            centre = np.clip(unicycle_to_wheels(v_, w_, rw, tw), lo, hi)  # last wheel-speed targets
            step = (p.accel_limit[dd] * dt / rw)[:, None]
            hi = np.where(r[:, None], np.minimum(hi, centre + step), hi)
            lo = np.where(r[:, None], np.maximum(lo, centre - step), lo)
        elif r.any():  # first step: robots start at rest
            step = (p.accel_limit[dd] * dt / rw)[:, None]
            hi = np.where(r[:, None], np.minimum(hi, step), hi)
            lo = np.where(r[:, None], np.maximum(lo, -step), lo)
        A_in[dd] = A_w
        b_in[dd] = np.stack([hi[:, 0], -lo[:, 0], hi[:, 1], -lo[:, 1]], axis=1)
    return A_in, b_in


def set_input_rows(qp: QPBatch, A_in: np.ndarray, b_in: np.ndarray) -> None:
    """Write the hard rows (11b) into slots [0:4]."""
    s = slice(0, N_INPUT_ROWS)
    qp.A[:, s], qp.b[:, s] = A_in, b_in
    qp.active[:, s] = True
    qp.kind[:, s] = ROW_INPUT


def clf_length(normalization: str, weight_clf: float, weight_input: float) -> float:
    """L (m) of the capped CLF normalisation, 2 sqrt(w_1 / w_u), where the printed row pulls hardest
    (module doc, "Far goals"); inf for ``clf_normalization = "paper"`` (c = V everywhere)."""
    if normalization == CLF_NORMALIZATIONS[1]:
        return float("inf")
    return float(2.0 * np.sqrt(weight_clf / weight_input))


def clf_row(qp: QPBatch, p: FleetParams, x: np.ndarray, goal: np.ndarray | None = None,
            final: np.ndarray | None = None, heading: np.ndarray | None = None,
            alone: np.ndarray | None = None) -> np.ndarray:
    """Row (11c) in slot ``CLF_ROW`` toward ``goal`` (the current targets, default ``p.goal``), with the
    slack coefficient of :func:`.clf_kernel.clf_coefficients` (written by :func:`.clf_kernel.write_clf_row`; stored as ``-qp.c[:, CLF_ROW]``); returns V (N,).
    ``final``: (N,) bool, the target is the agent's goal, not a waypoint it passes without stopping
    (None: every target is a goal); only there the coefficient is raised to stop (the braking cap).
    ``heading``: (N,) the robots' headings, ``alone``: (N,) bool, nothing in sight (no neighbour, no obstacle
    within R_s; None: nobody is alone); a differential drive alone turns toward its target (module doc, "Turning toward the goal")."""
    goal = p.goal if goal is None else goal
    V = sets.goal_value(x, goal, p.goal_radius)
    gradV = sets.goal_gradient(x, goal)
    for i, g in p.goal_sets.items():
        V[i] = float(np.asarray(g.value(x[i : i + 1])).reshape(-1)[0])
        gradV[i] = np.asarray(g.gradient(x[i : i + 1]), dtype=float).reshape(2)
    decay = sets.fixed_time_decay(V, p.gains)
    heading = np.zeros(p.n) if heading is None else heading
    write_clf_row(V, gradV, decay, x, goal, p.every_target_final if final is None else final, p.clf_length,
                  p.is_diffdrive, p.input_limit, p.q, p.w_input, p.w_clf, damped(p), p.brake_accel, p.speed_cap,
                  p.control_dt, heading, lone_diamond(p, alone), CLF_ROW, ROW_CLF, qp.A, qp.b, qp.c, qp.has_slack, qp.active, qp.kind, qp.slack_lo,
                  qp.slack_hi, qp.slack_w, qp.slack_f)
    return V


def _barrier_row(qp: QPBatch, p: FleetParams, mask: np.ndarray, col: int, grad: np.ndarray, h: np.ndarray,
                 kind: int, weight: np.ndarray) -> None:
    """grad . v + h delta <= 0 with delta in [slack_min, slack_max] (rows (11d) and user barriers)."""
    qp.set_slack_rows((mask, col), A=grad, c=h, b=0.0, kind=kind, lo=p.slack_min[mask], hi=p.slack_max[mask],
                      w=weight)


def _safe_rows(qp: QPBatch, p: FleetParams, agents: np.ndarray, col: int, grad: np.ndarray, h: np.ndarray,
               curvature: np.ndarray, tight: np.ndarray) -> None:
    """Barrier rows (11d) of ``agents`` in slot ``col``, tightened where ``tight`` and bounded for braking
    (module doc, "Safe set" and "Braking at the safe set"; :func:`.barrier_kernel.write_barrier_rows`)."""
    write_barrier_rows(agents, col, grad, h, curvature, tight, p.ellipse_lambda_max, p.max_speed, p.brake_accel,
                       p.slack_min, p.slack_max, p.w_safe, p.control_dt, ROW_SAFE_SET, qp.A, qp.b, qp.c,
                       qp.has_slack, qp.active, qp.kind, qp.slack_lo, qp.slack_hi, qp.slack_w, qp.slack_f)


def safe_set_rows(qp: QPBatch, p: FleetParams, x: np.ndarray) -> tuple[np.ndarray, list[int]]:
    """Rows (11d) from slot ``p.safe_base``; returns (largest safe-set value h_S per agent, -inf
    without a safe set; the slots used)."""
    k = p.safe_base
    n = p.n
    hS = np.full(n, -np.inf)
    if not p.n_safe_slots:
        return hS, []
    e = p.ellipse_agents
    if e.size:
        h = sets.ellipse_value(x[e], p.ellipse_center[e], p.ellipse_Q[e])
        grad = sets.ellipse_gradient(x[e], p.ellipse_center[e], p.ellipse_Q[e])
        _safe_rows(qp, p, e, k, grad, h, p.ellipse_lambda_max[e], p.safe_set_tightening[e])
        hS[e] = h
    bx = p.box_agents
    if bx.size:
        hb = sets.box_values(x[bx], p.box_lo[bx], p.box_hi[bx])
        zero, loose = np.zeros(bx.size), np.zeros(bx.size, dtype=bool)
        for f in range(4):
            grad = np.ascontiguousarray(np.broadcast_to(sets.BOX_GRADIENTS[f], (bx.size, 2)))
            _safe_rows(qp, p, bx, k + f, grad, np.ascontiguousarray(hb[:, f]), zero, loose)
        hS[bx] = np.max(hb, axis=1)
    return hS, list(range(k, k + p.n_safe_slots))


def workspace_rows(qp: QPBatch, p: FleetParams, x: np.ndarray, hS: np.ndarray) -> tuple[np.ndarray, list[int]]:
    """The workspace box's 4 face rows for every agent, after the safe-set slots; returns (h_S
    including the workspace faces, the slots used)."""
    if not p.has_workspace:
        return hS, []
    n = p.n
    k = p.safe_base + p.n_safe_slots
    lo, hi = p.workspace_lo, p.workspace_hi
    hw = sets.box_values(x, np.broadcast_to(lo, x.shape), np.broadcast_to(hi, x.shape))
    every, zero, loose = np.arange(n), np.zeros(n), np.zeros(n, dtype=bool)
    for f in range(4):
        grad = np.ascontiguousarray(np.broadcast_to(sets.BOX_GRADIENTS[f], (n, 2)))
        _safe_rows(qp, p, every, k + f, grad, np.ascontiguousarray(hw[:, f]), zero, loose)
    return np.maximum(hS, np.max(hw, axis=1)), list(range(k, k + 4))


def barrier_rows(qp: QPBatch, p: FleetParams, x: np.ndarray) -> None:
    """One row per user barrier (of the agents it applies to), from slot ``p.barrier_base``."""
    if not p.barriers:
        return
    n = p.n
    k = p.barrier_base
    for b in p.barriers:
        m = np.zeros(n, dtype=bool)
        m[list(b.agents) if b.agents is not None else slice(None)] = True
        if m.any():
            h = np.asarray(b.value(x[m]), dtype=float).reshape(-1)
            g = np.asarray(b.gradient(x[m]), dtype=float).reshape(-1, 2)
            _barrier_row(qp, p, m, k, g, h, ROW_USER, p.w_safe[m])
        k += 1
