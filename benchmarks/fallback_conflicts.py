"""Which row families make the infeasible QPs infeasible, on scenes with obstacles.

    PYTHONPATH=. python benchmarks/fallback_conflicts.py [--engine ideal|mujoco] [SCENE ...]

Runs each scene and, for every QP that fell back as infeasible, solves the same QP again three
ways with the compiled solver: without its obstacle rows, without its pair rows, and without
both.  Each fallback is then counted once:

* ``pairs x walls``: feasible without either family alone (pair rows and obstacle rows are
  jointly unreachable in the rate box, neither alone is);
* ``pairs``: feasible only without the pair rows (pair rows against the input and rate rows,
  or against each other);
* ``walls``: feasible only without the obstacle rows;
* ``both``: feasible only without both;
* ``other``: infeasible even without both (the remaining rows: safe set, workspace, user
  barriers against the input and rate rows).

``of which rate`` counts the fallbacks (any class) whose QP is feasible with every row but the
rate rows (the input rows rebuilt without the acceleration limit): the rate box is what makes
them infeasible.

Also prints ``summary.json``'s ``qp_fallbacks_by_cause``, the agents at their goal by T, the
minimum body clearance to an obstacle and the contacts.  docs/obstacles.md has the figures.
"""

from __future__ import annotations

import argparse
import dataclasses
import warnings
from collections import Counter
from pathlib import Path

import numpy as np

import ftcbf_mj as fm
from ftcbf_mj.control import controller as control
from ftcbf_mj.control.solvers import make_solver
from ftcbf_mj.control.params import N_INPUT_ROWS
from ftcbf_mj.control.rows import input_rows
from ftcbf_mj.control.solvers.problem import ROW_OBSTACLE, ROW_PAIR, STATUS_FALLBACK_INFEASIBLE, STATUS_SOLVED

ROOT = Path(__file__).resolve().parents[1]


def without(qp, kinds: tuple[int, ...]):
    """A copy of ``qp`` with the rows of ``kinds`` switched off."""
    active = qp.active & ~np.isin(qp.kind, kinds)
    return dataclasses.replace(qp, active=active)


def classify(qp, solver) -> list[str]:
    feasible = {}
    for name, kinds in (("no_walls", (ROW_OBSTACLE,)), ("no_pairs", (ROW_PAIR,)), ("neither", (ROW_OBSTACLE, ROW_PAIR))):
        feasible[name] = solver.solve(without(qp, kinds)).status == STATUS_SOLVED
    out = []
    for i in range(qp.n_agents):
        w, p, n = feasible["no_walls"][i], feasible["no_pairs"][i], feasible["neither"][i]
        out.append("pairs x walls" if w and p else "pairs" if p else "walls" if w else "both" if n else "other")
    return out


def run(name: str, engine: str) -> tuple[Counter, dict]:
    counts: Counter = Counter()
    original = control.FleetController.step
    solvers: dict = {}

    def step(self, obs):
        u_prev, prev_heading = self._u_prev.copy(), self._prev_heading
        out = original(self, obs)
        bad = np.flatnonzero(out.status == STATUS_FALLBACK_INFEASIBLE)
        if len(bad):
            qp = out.qp.take(bad)
            key = (qp.n_agents, qp.n_slots)
            solver = solvers.setdefault(key, make_solver("batched", *key))
            counts.update(classify(qp, solver))
            free = dataclasses.replace(self.p, accel_limit=np.zeros(self.p.n))  # the same limits, no rate rows
            A_in, b_in = input_rows(free, obs.own_heading, u_prev, prev_heading)
            qp.A[:, :N_INPUT_ROWS], qp.b[:, :N_INPUT_ROWS] = A_in[bad], b_in[bad]
            counts["of which rate"] += int(np.count_nonzero(solver.solve(qp).status == STATUS_SOLVED))
        return out

    control.FleetController.step = step
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            res = fm.run(fm.load_scene(ROOT / "scenes" / f"{name}.toml"), engine=engine, out_dir=None, recording=False)
    finally:
        control.FleetController.step = original
    return counts, res.summary


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("scenes", nargs="*", default=["doorway", "corridor"])
    ap.add_argument("--engine", default="ideal", choices=("ideal", "mujoco"))
    args = ap.parse_args()
    kinds = ("pairs x walls", "pairs", "walls", "both", "other", "of which rate")
    print("| scene | at goal by T | min obstacle clearance | contacts | fallbacks / solves | by cause (summary) | "
          + " | ".join(kinds) + " |")
    print("| --- | --- | --- | --- | --- | --- | " + " | ".join("---" for _ in kinds) + " |")
    for name in args.scenes:
        counts, s = run(name, args.engine)
        causes = s["qp_fallbacks_by_cause"]
        cause_text = ", ".join(f"{k} {v}" for k, v in causes.items() if v)
        print(f"| `{name}` | {s['arrived_before_fixed_time']}/{s['n_agents']} | {s['min_obstacle_clearance_m']:.3f} m | "
              f"{s['obstacle_collisions']} | {s['qp_failures']} / {s['qp_solves']} | {cause_text} | "
              + " | ".join(str(counts[k]) for k in kinds) + " |", flush=True)


if __name__ == "__main__":
    main()
