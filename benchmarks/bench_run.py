"""Whole-run speed of a shipped scene: real-time factor, and the cost of the recording.

    python benchmarks/bench_run.py [SCENE] [--repeats 3] [--engine mujoco] [--solver osqp]

Prints, for the scene with recording on and off: wall time (median of the repeats),
real-time factor, controller us per agent-step, and the ratio recording/no-recording.
Targets (issues 3 and 4): the paper scene at >= 10x real time, recording within 1.3x.
"""

from __future__ import annotations

import argparse
import statistics
import tempfile
import time
from pathlib import Path

import ftcbf_mj as fm
from ftcbf_mj.options import ENGINES

ROOT = Path(__file__).resolve().parents[1]


def one(scene: str, engine: str, solver: str | None, recording: bool) -> tuple[float, dict]:
    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.perf_counter()
        res = fm.run(scene, engine=engine, solver=solver, out_dir=Path(tmp) / "run", recording=recording)
        wall = time.perf_counter() - t0
    return wall, res.summary


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("scene", nargs="?", default=str(ROOT / "scenes" / "paper_antipodal.toml"))
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--engine", default="mujoco", choices=ENGINES)
    ap.add_argument("--solver", default=None)
    args = ap.parse_args()
    one(args.scene, args.engine, args.solver, False)  # warm-up: imports, model compile caches
    rows = {}
    for recording in (False, True):
        walls, summaries = [], []
        for _ in range(args.repeats):
            w, s = one(args.scene, args.engine, args.solver, recording)
            walls.append(w)
            summaries.append(s)
        rows[recording] = (statistics.median(walls), summaries[-1])
    sim = rows[False][1]["simulated_s"]
    print(f"scene {Path(args.scene).name}, engine {args.engine}, solver {rows[False][1]['solver']}, "
          f"{rows[False][1]['n_agents']} agents, {sim:g} s simulated, median of {args.repeats}")
    print(f"{'recording':>10} {'wall s':>8} {'x real time':>12} {'ctrl us/agent-step':>19} {'recording s':>12}")
    for recording in (False, True):
        wall, s = rows[recording]
        rec_s = s["timing_us_per_agent_step"].get("recording", 0.0) * s["n_agents"] * s["steps"] / 1e6
        print(f"{'on' if recording else 'off':>10} {wall:8.2f} {sim / wall:12.1f} "
              f"{s['controller_us_per_agent_step']:19.1f} {rec_s:12.3f}")
    print(f"recording on / off: {rows[True][0] / rows[False][0]:.2f}x (target <= 1.3x)")


if __name__ == "__main__":
    main()
