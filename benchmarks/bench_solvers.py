"""Benchmark the QP (11) solvers: us per agent-solve and row-check pass rates.

    python benchmarks/bench_solvers.py            # N = 10, 100, 1000
    python benchmarks/bench_solvers.py --sweep    # also OSQP tolerance settings
    python benchmarks/bench_solvers.py --compile-time   # numba: cold compile and cached load

The exact solver (``CompiledSolver``, what ``solver = "batched"`` uses) is timed on process
CPU time (``time.process_time``: robust to other load on a shared machine).

Instances are ``ftcbf_mj.testing.qp.random_qp_batch`` (realistic rows: input box or wheel
limits, CLF with V up to ~400, ellipse safe set, pair rows, padding).  Each run
is a short "control loop": ``--steps`` solves of the same fleet with the data
drifting a little (1 %), so OSQP's update + warm start path is what is timed
(the first, set-up step is reported separately).  The machine may be shared:
the figures are the minimum over ``--repeat`` repetitions for the batched solver
and the median over solves for OSQP.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from ftcbf_mj.control.solvers import CompiledSolver, OsqpSolver
from ftcbf_mj.control.solvers.problem import STATUS_FALLBACK_INFEASIBLE, STATUS_SOLVED, best_slacks, check_rows
from ftcbf_mj.testing.qp import random_qp_batch


def drift(rng, base, steps, rel=0.01):
    seq = []
    for _ in range(steps):
        q = base.take(np.arange(base.n_agents))
        q.A = base.A * (1 + rel * rng.normal(size=base.A.shape))
        q.b = base.b + rel * np.abs(base.b) * rng.normal(size=base.b.shape)
        seq.append(q)
    return seq


def bench(n, k, steps, repeat, d_min, seed, osqp_settings=None, run_osqp=True):
    rng = np.random.default_rng(seed)
    seq = drift(rng, random_qp_batch(rng, n, k, d_min=d_min), steps)
    out = {}
    bs = CompiledSolver()
    t_b, sols_b = [], []
    for q in seq:
        best = np.inf
        for _ in range(repeat):
            t0 = time.process_time()
            sol = bs.solve(q)
            best = min(best, time.process_time() - t0)
        t_b.append(best)
        sols_b.append(sol)
    st_b = np.concatenate([s.status for s in sols_b])
    feas = st_b != STATUS_FALLBACK_INFEASIBLE
    out["batched_us"] = 1e6 * float(np.median(t_b)) / n
    out["batched_solved"] = float(np.mean(st_b[feas] == STATUS_SOLVED)) if feas.any() else float("nan")
    out["infeasible"] = float(np.mean(~feas))
    out["batched_check"] = float(np.mean(np.concatenate(
        [check_rows(q, s.v, best_slacks(q, s.v), 1e-6)[s.status == STATUS_SOLVED] for q, s in zip(seq, sols_b)])))
    if run_osqp:
        so = OsqpSolver(n, k, **(osqp_settings or {}))
        t_first, t_warm, st_o, dv, pass_raw = None, [], [], [], []
        for j, q in enumerate(seq):
            sol = so.solve(q)
            if j == 0:
                t_first = float(np.median(sol.solve_time_s))
            else:
                t_warm.append(sol.solve_time_s)
            st_o.append(sol.status)
            both = (sol.status == STATUS_SOLVED) & (sols_b[j].status == STATUS_SOLVED)
            dv.append(np.abs(sol.v - sols_b[j].v).max(axis=1)[both])
            raw = so.last_osqp_status == 1  # OSQP said solved
            pass_raw.append(sol.status[raw] == STATUS_SOLVED)
        st_o = np.concatenate(st_o)
        t_warm = np.concatenate(t_warm) if t_warm else np.array([np.nan])
        dv = np.concatenate(dv)
        out["osqp_setup_us"] = 1e6 * t_first
        out["osqp_us"] = 1e6 * float(np.median(t_warm))
        out["osqp_us_mean"] = 1e6 * float(np.mean(t_warm))
        out["osqp_solved"] = float(np.mean(st_o[feas] == STATUS_SOLVED)) if feas.any() else float("nan")
        out["osqp_check_of_solved"] = float(np.mean(np.concatenate(pass_raw)))
        out["osqp_infeas_agree"] = float(np.mean(st_o[~feas] == STATUS_FALLBACK_INFEASIBLE)) if (~feas).any() else float("nan")
        out["max_dv"] = float(dv.max()) if dv.size else float("nan")
    return out


def compile_time():
    """Cold compile of the numba kernels (empty NUMBA_CACHE_DIR) and the cached load, each in a
    fresh process: import + ``solvers.warm_up()``, wall and CPU seconds."""
    import os
    import subprocess
    import sys
    import tempfile

    code = ("import time; w, c = time.perf_counter(), time.process_time(); "
            "import numba; wi, ci = time.perf_counter() - w, time.process_time() - c; "
            "from ftcbf_mj.control.solvers import warm_up; warm_up(); "
            "print(wi, ci, time.perf_counter() - w, time.process_time() - c)")
    with tempfile.TemporaryDirectory() as cache:
        env = dict(os.environ, NUMBA_CACHE_DIR=cache)
        for label in ("cold (empty cache)", "cached", "cached"):
            out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, check=True)
            wi, ci, w, c = (float(x) for x in out.stdout.split())
            print(f"{label:20s} import numba {wi:5.2f} s wall / {ci:5.2f} s CPU; "
                  f"import + compile/load {w:6.2f} s wall / {c:6.2f} s CPU")


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--sizes", type=int, nargs="+", default=[10, 100, 1000])
    ap.add_argument("--slots", type=int, default=12)
    ap.add_argument("--steps", type=int, default=5)
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--d-min", type=float, default=0.6, help="closest neighbour distance in the instances")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--sweep", action="store_true", help="OSQP tolerance sweep at N = 100")
    ap.add_argument("--compile-time", action="store_true",
                    help="numba kernels: cold compile (empty cache) and cached load, in fresh processes")
    ap.add_argument("--no-osqp", action="store_true", help="time the exact solver only")
    args = ap.parse_args()
    if args.compile_time:
        compile_time()
        return

    print(f"K = {args.slots} slots, {args.steps} drifting steps, d_min = {args.d_min}")
    print("us per agent-solve: exact (compiled) on CPU time (min of repeats, median of steps); osqp on wall time")
    hdr = (f"{'N':>5} {'exact us':>9} {'osqp us/solve':>13} {'(mean)':>7} "
           f"{'osqp setup us':>13} {'solved b/o':>11} {'check(osqp solved)':>18} {'infeas':>6} {'infeas agree':>12} "
           f"{'max|dv|':>8}")
    print(hdr)
    for n in args.sizes:
        r = bench(n, args.slots, args.steps, args.repeat, args.d_min, args.seed, run_osqp=not args.no_osqp)
        if args.no_osqp:
            print(f"{n:5d} {r['batched_us']:9.2f}")
            continue
        print(f"{n:5d} {r['batched_us']:9.2f} {r['osqp_us']:13.1f} "
              f"{r['osqp_us_mean']:7.1f} {r['osqp_setup_us']:13.1f} "
              f"{r['batched_solved']:5.3f}/{r['osqp_solved']:5.3f} {r['osqp_check_of_solved']:18.4f} "
              f"{r['infeasible']:6.3f} {r['osqp_infeas_agree']:12.3f} {r['max_dv']:8.1e}")
    if args.sweep:
        print("\nOSQP settings sweep (N = 100): pass = OSQP 'solved' answers passing check_rows at 1e-6")
        sweep = {
            "OSQP defaults (1e-3, no polish)": dict(eps_abs=1e-3, eps_rel=1e-3, polishing=False,
                                                   eps_prim_inf=1e-4, eps_dual_inf=1e-4, max_iter=4000,
                                                   check_termination=25, polish_refine_iter=3),
            "1e-5, no polish": dict(eps_abs=1e-5, eps_rel=1e-5, polishing=False),
            "1e-5, polish": dict(eps_abs=1e-5, eps_rel=1e-5),
            "1e-7, no polish": dict(eps_abs=1e-7, eps_rel=1e-7, polishing=False),
            "1e-7, polish (chosen)": dict(),
            "1e-9, polish": dict(eps_abs=1e-9, eps_rel=1e-9),
        }
        for name, cfg in sweep.items():
            r = bench(100, args.slots, args.steps, 1, 0.5, args.seed + 1, osqp_settings=cfg)
            print(f"  {name:34s} pass {r['osqp_check_of_solved']:.4f}  solved {r['osqp_solved']:.3f}  "
                  f"median {r['osqp_us']:6.1f} us  mean {r['osqp_us_mean']:6.1f} us  max|dv| {r['max_dv']:.1e}  "
                  f"infeas agree {r['osqp_infeas_agree']:.3f}")


if __name__ == "__main__":
    main()
