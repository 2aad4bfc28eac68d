"""Controller and whole-loop cost on process CPU time, per QP solver.

    python benchmarks/bench_cpu.py                       # circle scenes N = 10, 100, 1000 + paper scene
    python benchmarks/bench_cpu.py --sizes 1000 --solvers batched,osqp --repeats 3

Why: ``ftcbf-mj bench`` times one run per case and controller; this script compares QP solvers
and keeps the fastest of ``--repeats`` runs after a warm-up.  Each case runs in a fresh child
process in which the part timers are switched to process CPU time (``ftcbf_mj.clock``, as in
the bench), so neighbour search, assembly, solve, physics and metrics are CPU-time figures, and
``rtf_cpu`` = simulated s / CPU s of the whole loop.
The child warms up first (imports, numba cache load, MuJoCo model compile: a 0.1 s run of the
same scene), then times ``--repeats`` runs and reports the fastest.

Solvers: ``batched`` (the compiled exact solver, the default) and ``osqp`` (the reference).
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def child(case: str, n: int, repeats: int, solver: str) -> dict:
    import time

    import ftcbf_mj.simulation as sim
    from ftcbf_mj import clock
    from ftcbf_mj.experiments.bench import scene_dict
    from ftcbf_mj.scene import build_scene, load_scene

    clock.use_cpu_time(True)  # every part timer on this process's CPU time

    def scene(duration=None):
        if case == "paper":
            return load_scene(ROOT / "scenes" / "paper_antipodal.toml",
                              None if duration is None else {"duration": duration})
        return build_scene(scene_dict(f"circle_{n}", n=n, robot="holonomic", duration=duration))

    sim.simulate(scene(0.1), engine="mujoco", solver=solver)  # warm-up
    best = None
    for _ in range(repeats):
        sc = scene()
        c0, w0 = time.process_time(), time.perf_counter()
        data = sim.simulate(sc, engine="mujoco", solver=solver)
        cpu, wall = time.process_time() - c0, time.perf_counter() - w0
        if best is None or cpu < best[0]:
            best = (cpu, wall, data, sc)
    cpu, wall, data, sc = best
    steps = max(data.steps_done, 1)
    na = len(sc.agents)
    per = 1e6 / (na * steps)
    tm = data.timing
    sim_s = steps * sc.control_dt
    solver = data.solver
    return {
        "case": case, "n": na, "solver": solver,
        "nbr": tm["neighbors_s"] * per, "asm": tm["assembly_s"] * per, "solve": tm["solve_s"] * per,
        "ctrl": (tm["neighbors_s"] + tm["assembly_s"] + tm["solve_s"]) * per,
        "phys_step": tm["physics_s"] * per, "metrics": tm["metrics_s"] * per,
        "cpu_s": cpu, "wall_s": wall, "rtf_cpu": sim_s / cpu, "rtf_wall": sim_s / wall, "sim_s": sim_s,
        "fallbacks": int((data.qp_status != 0).sum()), "load": os.getloadavg()[0],
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--sizes", default="10,100,1000")
    ap.add_argument("--solvers", default="batched")
    ap.add_argument("--no-paper", action="store_true")
    ap.add_argument("--repeats", type=int, default=2)
    ap.add_argument("--json", default=None)
    ap.add_argument("--child", nargs=4, help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.child:
        print(json.dumps(child(args.child[0], int(args.child[1]), int(args.child[2]), args.child[3])))
        return
    cases = [("circle", int(n)) for n in args.sizes.split(",") if n]
    if not args.no_paper:
        cases.append(("paper", 10))
    rows = []
    hdr = (f"{'scene':>12} {'solver':>7} {'nbr':>6} {'asm':>6} {'solve':>7} {'ctrl':>7} {'phys+':>7} {'metr':>6} "
           f"{'rtf_cpu':>7} {'rtf':>6} {'fb':>4} {'load':>4}")
    print("us per agent-step on process CPU time (phys+ = physics per agent control step, 5 substeps)")
    print(hdr)
    for case, n in cases:
        for be in args.solvers.split(","):
            out = subprocess.run([sys.executable, __file__, "--child", case, str(n), str(args.repeats), be],
                                 capture_output=True, text=True)
            if out.returncode != 0:
                print(f"{case} {n} {be}: ERROR {out.stderr.strip().splitlines()[-1:]}")
                continue
            r = json.loads(out.stdout.strip().splitlines()[-1])
            r["solver"] = be
            rows.append(r)
            name = "paper (10)" if case == "paper" else f"circle_{n}"
            print(f"{name:>12} {be:>7} {r['nbr']:6.2f} {r['asm']:6.2f} {r['solve']:7.2f} {r['ctrl']:7.2f} "
                  f"{r['phys_step']:7.2f} {r['metrics']:6.2f} {r['rtf_cpu']:7.2f} {r['rtf_wall']:6.2f} "
                  f"{r['fallbacks']:4d} {r['load']:4.1f}", flush=True)
    if args.json:
        Path(args.json).write_text(json.dumps(rows, indent=1))


if __name__ == "__main__":
    main()
