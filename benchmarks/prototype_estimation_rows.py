"""Prototype (not the integration): the pair rows on set-membership estimates, reachable rows,
and a pair-first relaxation, patched into the pre-redesign controller to measure them.

It monkeypatches private methods of ``ftcbf_mj.control.controller.FleetController`` as they
were before the redesign (``step``, ``assemble``, ``FleetParams.pair_reach``); delete it once
the estimator is integrated (docs/estimation.md, "Prototype of the integration").

* ``--estimator raw``: today's rows; ``sm``: the set centre c and the reach d_s + r_eff + offsets;
  ``sm-centre``: the set centre with today's reach (d_s + eps + offsets); ``sm-disc``: ``sm`` with
  a disc instead of the 8-normal polygon.  Speed bound: ``--speed-margin`` times the
  controller's top speed of each agent.  Cone rows, guard distance and speed cap keep eps.
* ``--floor``: every pair row's most relaxed bound B (its slack at the relaxing bound) is
  raised to min over the input box of A v: a single pair row can always be met.
* ``--pair-first``: an agent whose QP is still infeasible gets v1 = the least normalised
  violation of its pair rows inside its input box (the fallback's objective over pair rows
  only); each pair row is raised by its violation at v1 (+ 1e-6 |A|) and the QP is solved
  again, so the goal and the safe set are optimised subject to minimally relaxed pair rows.

Prints one JSON line: fallbacks, minimum pair distance, goals, last arrival, path, deadlock
episodes, set misses (truth outside the set), mean r/eps, and how much the floor and the
pair-first step relaxed (``lift_ms``: the sum over rows and steps of the lift in m/s).
Usage: ``python benchmarks/prototype_estimation_rows.py scenes/X.toml --estimator sm --floor --pair-first``.
"""

from __future__ import annotations

import argparse
import copy
import json
import time
import warnings

import numpy as np

import ftcbf_mj as fm
from ftcbf_mj.control import controller as C
from ftcbf_mj.control.estimation import EstimateBounds, make_estimator
from ftcbf_mj.control.fallback import fallback_velocity
from ftcbf_mj.control.problem import ROW_INPUT, ROW_PAIR, STATUS_SOLVED


def box_corners(A_in: np.ndarray, b_in: np.ndarray) -> np.ndarray:
    """(4, 2) corners of the input box: rows 0/1 and 2/3 are the two pairs of parallel lines."""
    return np.array([np.linalg.solve(np.array([A_in[a], A_in[c]]), [b_in[a], b_in[c]])
                     for a in (0, 1) for c in (2, 3)])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("scene")
    ap.add_argument("--estimator", choices=("raw", "sm", "sm-centre", "sm-disc"), default="sm")
    ap.add_argument("--floor", action="store_true")
    ap.add_argument("--pair-first", action="store_true")
    ap.add_argument("--speed-margin", type=float, default=1.1)
    ap.add_argument("--engine", default="mujoco")
    args = ap.parse_args()
    st = {"miss": 0, "pairs": 0, "r": 0.0, "eps": 0.0, "floor_rows": 0, "floor_lift_ms": 0.0,
          "pf_agents": 0, "pf_rescued": 0, "pf_lift_ms": 0.0}

    orig_init, orig_step, orig_assemble = C.FleetController.__init__, C.FleetController.step, C.FleetController.assemble
    orig_reach = C.FleetParams.pair_reach

    def init(self, params, solver="osqp"):
        orig_init(self, params, solver)
        b = EstimateBounds(params.measurement_error, params.velocity_error, params.max_speed * args.speed_margin,
                           np.full(params.n, np.inf))
        self._est = None if args.estimator == "raw" else make_estimator(
            "set_membership", b, sides=0 if args.estimator == "sm-disc" else 8)
        params._r_pair = None

    def pair_reach(self, i, j):
        d = orig_reach(self, i, j)
        r = getattr(self, "_r_pair", None)
        return d - self.measurement_error[i] + r if r is not None and len(r) == len(i) else d

    def assemble(self, obs):
        qp, diag = orig_assemble(self, obs)
        if not args.floor:
            return qp, diag
        pair = qp.active & (qp.kind == ROW_PAIR)
        relax = np.where(qp.c > 0, qp.slack_lo, qp.slack_hi)
        for i in np.flatnonzero(pair.any(axis=1)):
            ks = np.flatnonzero(pair[i])
            A = qp.A[i, ks]
            B = qp.b[i, ks] - qp.c[i, ks] * relax[i, ks]
            reach_min = np.min(A @ box_corners(qp.A[i, :4], qp.b[i, :4]).T, axis=1) + 1e-9 * (1 + np.abs(B))
            lift = np.where(np.isfinite(B), np.maximum(0.0, reach_min - B), 0.0)
            st["floor_rows"] += int(np.count_nonzero(lift > 0))
            st["floor_lift_ms"] += float(np.sum(lift / np.maximum(np.linalg.norm(A, axis=1), 1e-12)))
            qp.b[i, ks] += lift
        return qp, diag

    def step(self, obs):
        if self._est is not None:
            e = self._est.update(obs, self.p.control_dt)
            miss = np.linalg.norm(obs.own_position[obs.pair_j] - e.position, axis=1) - e.radius
            st["miss"] += int(np.count_nonzero(miss > 1e-9))
            st["pairs"] += e.pair_i.size
            st["r"] += float(e.radius.sum())
            st["eps"] += float(self.p.measurement_error[e.pair_i].sum())
            obs.est_position = e.position
            self.p._r_pair = None if args.estimator == "sm-centre" else e.effective_radius
        out = orig_step(self, obs)
        fb = np.flatnonzero(out.status != STATUS_SOLVED)
        if not args.pair_first or fb.size == 0:
            return out
        qp = out.qp
        only_pairs = copy.deepcopy(qp)
        only_pairs.active &= (only_pairs.kind == ROW_PAIR) | (only_pairs.kind == ROW_INPUT)
        v1 = fallback_velocity(only_pairs, fb)
        relax = np.where(qp.c > 0, qp.slack_lo, qp.slack_hi)
        for a, i in enumerate(fb):
            m = qp.active[i] & (qp.kind[i] == ROW_PAIR)
            B = qp.b[i] - qp.c[i] * relax[i]
            nrm = np.linalg.norm(qp.A[i], axis=1)
            lift = np.where(m & np.isfinite(B), np.maximum(0.0, qp.A[i] @ v1[a] - B), 0.0)
            st["pf_lift_ms"] += float(np.sum(lift / np.maximum(nrm, 1e-12)))
            qp.b[i] += lift + 1e-6 * nrm * (lift > 0)
        sol = self.solver.solve(qp)
        ok = fb[sol.status[fb] == STATUS_SOLVED]
        st["pf_agents"] += fb.size
        st["pf_rescued"] += ok.size
        out.command = out.command.copy()
        out.command[ok] = sol.v[ok]
        out.status = out.status.copy()
        out.status[ok] = STATUS_SOLVED
        self._u_prev[ok] = sol.v[ok]
        return out

    C.FleetController.__init__, C.FleetController.step, C.FleetController.assemble = init, step, assemble
    C.FleetParams.pair_reach = pair_reach
    t0 = time.time()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        res = fm.run(args.scene, engine=args.engine, recording=False)
    s = res.summary
    arr = [a for a in s["arrival_time_s"] if a is not None]
    out = dict(scene=args.scene, estimator=args.estimator, floor=args.floor, pair_first=args.pair_first,
               fallbacks=s["qp_fallbacks_infeasible"] + s["qp_fallbacks_solver"], solves=s["qp_solves"],
               min_pair=round(s["min_pair_distance_m"], 3), goals=f'{s["goals_reached"]}/{s["n_agents"]}',
               last_arrival=max(arr) if arr else None, path=round(s["total_path_length_m"], 1),
               deadlocks=s["deadlocks"], wall_s=round(time.time() - t0, 1),
               misses=st["miss"], r_over_eps=round(st["r"] / st["eps"], 3) if st["pairs"] else 1.0,
               floor_rows=st["floor_rows"], floor_lift_ms=round(st["floor_lift_ms"], 2),
               pf_rescued=f'{st["pf_rescued"]}/{st["pf_agents"]}', pf_lift_ms=round(st["pf_lift_ms"], 2))
    print(json.dumps(out))


if __name__ == "__main__":
    main()
