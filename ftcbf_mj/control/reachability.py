"""Pair rows a rate-limited robot can follow: the bounded reachable floor, and the pair-first fallback.

Why.  A fresh estimate error of up to eps every period moves a pair row's estimate by up to
2 eps per period, faster than a torque-limited robot can follow inside its rate box (the input
rows (11b), slots [0:4], a parallelogram around the previous command): the QP becomes
infeasible although a command that brakes as hard as the box allows would be what the row
means.  ``row_reachability = "floor"`` changes two things (docs/estimation.md, "Reachable rows").

The floor (:func:`floor_pair_rows`, in assembly).  Write a pair row at the bound of its slack
that relaxes it most as ``A v <= B`` (``B = b - c relax``, relax = slack_lo if c > 0, else
slack_hi: the least the row can ask).  Its best value over the input box P is
``m = min_{v in P} A v`` (a corner of P).  Where ``m > B`` the row alone is unreachable; the
floor raises b by the lift ``L = m - B + tol`` (so the row asks "brake along -A as hard as P
allows") only if the lift, as a speed along the row's normal, is within the row's cap:

    L / |A| <= cap = s_brake(max(g + beta, 0), a_p) - s_brake(max(g, 0), a_p)     (.reach.lift_cap)

with g = |x_i - x^_j| - D_ij the pair's estimated gap (negative inside the reach), a_p the
pair's braking capability and

    beta = reach_budget x eps_i.

A row outside the reach
allows a closing speed of at most s_brake(g) (its braking slack bound), a row inside it none
(row (11e) with delta >= 0, or the cone rows' hard part), so a lifted row still allows at most
s_brake(max(g + beta, 0)): it is the braking row of the same pair with the reach D - beta.
Lemma 5 with that reach and the lower bound |x_i - x_j| >= |x_i - x^_j| - rho (rho <= eps_i the
radius of a disc around x^_j that contains the neighbour): |x_i - x^_j| >= D - beta keeps the true
distance >= D - beta - rho = d_s' + (eps_i - rho) - reach_budget x eps_i (d_s' = d_s + l_i + l_j + m,
the controlled points' safety distance, which D = d_s' + eps keeps).  So what a lift
gives up is at most ``reach_budget`` x eps of d_s'.  The part eps - rho of the reach that a
set-membership estimate shows unused is not spent on the lift: it stays as slack for a neighbour
that does not brake its share of a_p = a_i + min(a_i, a_j) (one pushed by an external force, or
one that does not avoid), which the braking model of the lifted row counts on.  A row whose lift would exceed its cap is left as
it is (the QP may then be infeasible: a fallback). Rows of agents without a finite braking
capability (no rate rows) have cap 0: no floor.

Obstacle rows (:func:`obstacle_caps`).  A rate-limited differential drive's point velocity turns with
its heading: at a turn rate w, holding the wheels adds up to |u| |w| dt of closing speed per period,
which the row's braking bound brake(g) (the isotropic capability, :mod:`.obstacle_rows`) does not
leave room for, so a robot turning toward a wall at its braking bound soon has an obstacle row that
no rate-box command meets (docs/estimation.md, "Obstacle rows of turning differential drives").
For the agents the stop-plan guard covers (rate-limited
differential drives, :mod:`.stop_plan`) such a row gets an unbounded cap: the floor lifts it to
the box's least ``m``, so the row asks "brake along -n as hard as the box allows", the QP solves,
and every other row (pairs, goal, smoothing) still shapes the command.  The guarantee is not the
row's first-order one but the guard's invariant (I), which is checked on every command of those
agents after the solve whatever the QP's rows were: one of two certified stop plans (exact arcs
inside the rate box) keeps the point out of every inflated obstacle, and a command without a
clear plan is replaced by one with (counted as ``stop_plan_steps``).  No margin is given up, and
the fallback command the QP had before (the pair-first stage 2, which raised the same row by the
same amount) was guarded the same way.  Holonomic robots keep cap 0 (no guard covers them, and their
point velocity does not turn with a heading).

The pair-first fallback (:func:`pair_first_fallback`, for the agents whose QP is still
infeasible or failed), in three stages, pairs first, then the goal:

1. v1 = the least normalised violation of the agent's pair rows (each at its most relaxed bound)
   subject to the input rows and its obstacle rows made hard, where the box can meet those
   (:func:`stage_one`); elsewhere the least violation of pair and obstacle rows (obstacle rows
   weighted ``OBSTACLE_FALLBACK_WEIGHT`` as in :mod:`.solvers.fallback`); the safe set, user
   barriers and the CLF row are ignored;
2. every pair and obstacle row is raised by its violation at v1 (plus ``PAIR_FIRST_TOL`` |A|),
   and the agent's QP is solved again: the goal and the safe set are optimised subject to
   minimally relaxed pair rows.  If that QP is infeasible and the agent has obstacle rows, it
   is solved once more with them hard at their most relaxed bound: an agent at an obstacle's
   inflated boundary has a row with h ~ 0 (c ~ -1e-5) whose relaxation c x slack_max (~1e-4 m/s)
   the solvers do not reach, though v1 meets it (doorway: 10 of 47 fallbacks).  Its solution is the command.  If the QP was infeasible and
   every raise was of a pair row and within what the row's floor cap left (the *joint floor*:
   the pair rows were unreachable together, not one by one), each row still allows at most
   s_brake(max(g + beta, 0)) and the agent counts as solved, its raises counted with the
   floor's (the controller does this); otherwise the status stays a fallback (a solver failure
   always does);
3. if that QP fails too (a safe-set or barrier row conflicts), the command is the least
   violation of the remaining slack rows subject to the input rows and the raised pair and
   obstacle rows made hard (:func:`.solvers.fallback.fallback_velocity` on that QP).

So no command of stage 2 or 3 violates a pair row by more than the least any input-feasible
command must (its stage-1 violation, reported as ``fallback_pair_excess``); the old fallback
(the least violation of every slack row with equal weights) traded pair rows against safe-set
rows, and never looked at the goal.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .params import N_INPUT_ROWS
from .solvers.fallback import fallback_velocity
from .solvers.problem import ROW_INPUT, ROW_OBSTACLE, ROW_PAIR, STATUS_SOLVED, QPBatch, QPSolution

FLOOR_TOL = 1e-9  # relative margin by which a floor-lifted row clears the box corner (1 + |B|)
PAIR_FIRST_TOL = 1e-6  # m/s along the row normal by which stage 2 clears v1 (the solver's tolerances)


@dataclass
class FloorReport:
    """What the floor did to each agent's pair rows this step."""

    lifted: np.ndarray  # (N,) int, rows lifted
    lift: np.ndarray  # (N,) m/s, sum over the agent's lifted rows of the lift along the row normal
    capped: np.ndarray  # (N,) int, unreachable rows whose lift exceeded the cap (left as they were)
    cap_left: np.ndarray  # (N, K) m/s, what each row's cap leaves after the floor's lift (0 off the pair rows)
    obstacle_lifted: np.ndarray  # (N,) int, obstacle rows lifted (not in ``lifted``, ``lift``, ``capped``)


def relaxed_bound(qp: QPBatch) -> np.ndarray:
    """(N, K) B: each row's right-hand side with its slack at the bound that relaxes it most
    (b itself for hard rows; +-inf where the slack relaxes it without limit)."""
    relax = np.where(qp.c > 0, qp.slack_lo, qp.slack_hi)
    soft = qp.has_slack & (qp.c != 0)
    with np.errstate(invalid="ignore"):
        return np.where(soft, qp.b - qp.c * relax, qp.b)


def box_corners(qp: QPBatch) -> np.ndarray:
    """(N, 4, 2) corners of every agent's input rows (slots 0..3: rows 0/1 and 2/3 are parallel pairs)."""
    A, b = qp.A[:, :N_INPUT_ROWS], qp.b[:, :N_INPUT_ROWS]
    out = np.empty((qp.n_agents, 4, 2))
    for k, (r, s) in enumerate(((0, 2), (0, 3), (1, 2), (1, 3))):
        a1, a2 = A[:, r], A[:, s]
        det = a1[:, 0] * a2[:, 1] - a1[:, 1] * a2[:, 0]
        det = np.where(np.abs(det) > 1e-300, det, 1e-300)
        out[:, k, 0] = (b[:, r] * a2[:, 1] - a1[:, 1] * b[:, s]) / det
        out[:, k, 1] = (a1[:, 0] * b[:, s] - b[:, r] * a2[:, 0]) / det
    return out


def floor_rows(qp: QPBatch, cap: np.ndarray) -> FloorReport:
    """Raise every unreachable pair or obstacle row whose lift is within ``cap`` (N, K) m/s (module doc), in
    place.  Obstacle rows have a cap only for the agents the stop-plan guard covers (:func:`obstacle_caps`)."""
    n = qp.n_agents
    kinds = (qp.kind == ROW_PAIR) | (qp.kind == ROW_OBSTACLE)
    rows = qp.active & kinds & (cap > 0)
    if not rows.any():
        z = np.zeros(n, dtype=np.int64)
        return FloorReport(lifted=z, lift=np.zeros(n), capped=z.copy(), cap_left=np.where(rows, cap, 0.0),
                           obstacle_lifted=z.copy())
    assert np.all(qp.kind[:, :N_INPUT_ROWS] == ROW_INPUT), "the input rows must be slots 0..3"
    B = relaxed_bound(qp)
    best = np.min(np.einsum("nkd,ncd->nkc", qp.A, box_corners(qp)), axis=2)  # min over the box of A v
    norm = np.linalg.norm(qp.A, axis=2)
    with np.errstate(invalid="ignore"):
        need = best - B + FLOOR_TOL * (1.0 + np.abs(B))
    unreachable = rows & np.isfinite(B) & (need > 0)
    ok = unreachable & (need <= cap * norm)
    lift = np.where(ok, need, 0.0)
    qp.b += lift
    pair = qp.kind == ROW_PAIR
    lift_v = np.where(ok & pair, lift / np.maximum(norm, 1e-300), 0.0)
    return FloorReport(lifted=np.count_nonzero(ok & pair, axis=1), lift=np.sum(lift_v, axis=1),
                       capped=np.count_nonzero(unreachable & ~ok & pair, axis=1),
                       cap_left=np.where(rows & pair, np.maximum(cap - lift_v, 0.0), 0.0),
                       obstacle_lifted=np.count_nonzero(ok & ~pair, axis=1))


def obstacle_caps(qp: QPBatch, cap: np.ndarray, guarded: np.ndarray) -> None:
    """Give the obstacle rows of the ``guarded`` agents (N,) bool an unbounded floor cap in ``cap`` (N, K), in
    place (module doc, "Obstacle rows"): the stop-plan guard checks every command of those agents."""
    cap[(qp.kind == ROW_OBSTACLE) & qp.active & guarded[:, None]] = np.inf


@dataclass
class PairFirstResult:
    """The pair-first fallback of some agents (module doc)."""

    v: np.ndarray  # (M, 2) commands
    s: np.ndarray  # (M, K) slacks (stage 2's where it solved, else the best slacks of the command)
    solved: np.ndarray  # (M,) bool: stage 2 solved (the command optimises the goal and the safe set)
    within: np.ndarray  # (M,) bool: stage 2 solved and every lift was within its row's cap (a floor, not a fallback)
    excess: np.ndarray  # (M,) m/s, the largest stage-1 violation of a pair row (along its normal)
    lifted: np.ndarray  # (M,) int, rows stage 2 lifted
    lift: np.ndarray  # (M,) m/s, sum of those lifts along the rows' normals


def stage_one(sub: QPBatch, protected: np.ndarray, B: np.ndarray) -> np.ndarray:
    """(M, 2) v1 of stage 1: the least normalised violation of the pair rows subject to the input
    rows and, where they can be met together, the obstacle rows at their most relaxed bound B made
    hard; elsewhere the least violation of pair and obstacle rows (obstacle rows weighted
    ``OBSTACLE_FALLBACK_WEIGHT``).  Obstacles are static and the agent's position exact, so an
    obstacle row that the box can meet is never traded for a pair row: with the weights alone v1
    violated such rows by 1e-8..1e-5 m/s, which made the joint floor reject agents whose raises
    were all of pair rows (docs/estimation.md, "The fallbacks that remain")."""
    m = sub.n_agents
    inputs = sub.kind == ROW_INPUT
    weighted = QPBatch(**{k: np.array(v, copy=True) for k, v in vars(sub).items()})
    weighted.active &= protected | inputs
    v1 = fallback_velocity(weighted, np.arange(m))
    obst = protected & (sub.kind == ROW_OBSTACLE) & np.isfinite(B)
    try_hard = np.flatnonzero(np.any(obst, axis=1))
    if try_hard.size:
        hard = weighted.take(try_hard)
        hard = QPBatch(**{k: np.array(v, copy=True) for k, v in vars(hard).items()})
        o = obst[try_hard]
        hard.b = np.where(o, B[try_hard], hard.b)
        hard.c = np.where(o, 0.0, hard.c)
        hard.has_slack = np.where(o, False, hard.has_slack)
        vh = fallback_velocity(hard, np.arange(try_hard.size))
        with np.errstate(invalid="ignore"):
            over = np.einsum("nkd,nd->nk", hard.A, vh) - hard.b
        met = np.all(~(o | inputs[try_hard]) | (over <= FLOOR_TOL * (1.0 + np.abs(hard.b))), axis=1)
        v1[try_hard[met]] = vh[met]
    return v1


def _hard_copy(qp: QPBatch, rows: np.ndarray, bound: np.ndarray) -> QPBatch:
    """A copy of ``qp`` whose ``rows`` (with finite ``bound``) are hard rows ``A v <= bound``."""
    out = QPBatch(**{k: np.array(x, copy=True) for k, x in vars(qp).items()})
    keep = rows & np.isfinite(bound)
    out.b = np.where(keep, bound, out.b)
    out.c = np.where(keep, 0.0, out.c)
    out.has_slack = np.where(keep, False, out.has_slack)
    return out


def pair_first_fallback(qp: QPBatch, agents: np.ndarray, solve, cap_left: np.ndarray) -> PairFirstResult:
    """Commands of ``agents`` (their QP in ``qp`` failed) by the three stages of the module doc;
    ``solve(batch) -> QPSolution`` solves a sub-batch (a solver without state between calls);
    ``cap_left`` (N, K) m/s: what the floor's cap leaves of each row (the joint floor: where every
    stage-2 lift is within it and stage 2 solves, the agent's QP counts as solved)."""
    from .solvers.problem import best_slacks

    sub = qp.take(agents)
    sub = QPBatch(**{k: np.array(v, copy=True) for k, v in vars(sub).items()})
    protected = sub.active & ((sub.kind == ROW_PAIR) | (sub.kind == ROW_OBSTACLE))
    m = len(agents)
    B = relaxed_bound(sub)
    v1 = stage_one(sub, protected, B)
    norm = np.linalg.norm(sub.A, axis=2)
    with np.errstate(invalid="ignore"):
        viol = np.einsum("nkd,nd->nk", sub.A, v1) - B
    viol = np.where(protected & np.isfinite(B) & np.isfinite(viol), viol, -np.inf)
    viol = np.where(viol <= FLOOR_TOL * (1.0 + np.abs(B)), -np.inf, viol)  # met to rounding: not raised
    lift = np.where(viol > 0, viol + PAIR_FIRST_TOL * norm, 0.0)
    pair = protected & (sub.kind == ROW_PAIR)
    excess = np.max(np.where(pair & (viol > 0), viol / np.maximum(norm, 1e-300), 0.0), axis=1, initial=0.0)
    lift_v = lift / np.maximum(norm, 1e-300)
    fits = np.all((lift <= 0) | (pair & (lift_v <= cap_left[agents])), axis=1)
    sub.b += lift
    sol: QPSolution = solve(sub)
    solved = sol.status == STATUS_SOLVED
    v = np.array(sol.v, copy=True)
    s = np.array(sol.s, copy=True)
    rest = np.flatnonzero(~solved & np.any(protected & (sub.kind == ROW_OBSTACLE) & np.isfinite(B), axis=1))
    if rest.size:  # again with the obstacle rows hard at their most relaxed bound (module doc, stage 2)
        again = _hard_copy(sub.take(rest), protected[rest] & (sub.kind[rest] == ROW_OBSTACLE), B[rest] + lift[rest])
        sol2: QPSolution = solve(again)
        ok = sol2.status == STATUS_SOLVED
        if ok.any():
            done = rest[ok]
            v[done] = sol2.v[ok]
            s[done] = best_slacks(sub.take(done), v[done])
            solved[done] = True
    rest = np.flatnonzero(~solved)
    if rest.size:
        hard = _hard_copy(sub.take(rest), protected[rest], B[rest] + lift[rest])
        v[rest] = fallback_velocity(hard, np.arange(rest.size))
        s[rest] = best_slacks(sub.take(rest), v[rest])
    return PairFirstResult(v=v, s=s, solved=solved, within=solved & fits, excess=excess,
                           lifted=np.count_nonzero(lift > 0, axis=1), lift=np.sum(np.where(lift > 0, lift_v, 0.0), axis=1))
