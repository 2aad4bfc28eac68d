"""One rate-limited differential drive near a shelf, random starts and goals: how often its body overlaps.

    PYTHONPATH=. python benchmarks/turning_scan.py [--seed 0] [--runs 60] [--engine ideal|mujoco]

Each run: the default differential drive (rim acceleration limit 2.5 m/s^2) starts at rest just
outside the inflated 3.5 m x 1.0 m shelf (above its top face or near its west end, random
heading), with a random goal on either side and ``route = "auto"``, 6 s on the ideal engine (or
MuJoCo), tracking_margin = 0.03 m.  Prints the runs with a body overlap (min obstacle clearance < 0),
the runs whose controlled point entered its inflated obstacle, the fallbacks, the stop-plan steps
(control/stop_plan.py) and the arrivals, then the worst runs (clearance, index, start x, y,
heading, goal x, y, fallbacks, the point's largest h = R - sd, arrival or 99, stop-plan steps).
docs/obstacles.md ("Turning differential drives") has the figures and the cause.
"""

from __future__ import annotations

import argparse
import math
import warnings

import numpy as np

import ftcbf_mj as fm
from ftcbf_mj.obstacles import signed_distance


def scene(k: int, x0: float, y0: float, th: float, gx: float, gy: float, engine: str = "ideal") -> dict:
    return {"name": "turning_scan", "duration": 6.0, "engine": engine, "seed": k,
            "controller": {"fixed_time": 5.0, "sensing_radius": 3.0, "measurement_error": 0.1, "input_limit": 1.5,
                           "tracking_margin": 0.03, "goal_radius": 0.1},
            "obstacles": [{"name": "shelf", "box": {"center": [0.0, 0.0], "size": [3.5, 1.0]}}],
            "agents": [{"robot": "diffdrive", "start": [x0, y0, th], "goal": [gx, gy], "route": "auto"}]}


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--runs", type=int, default=60)
    ap.add_argument("--engine", default="ideal", choices=("ideal", "mujoco"))
    args = ap.parse_args()
    rng = np.random.default_rng(args.seed)
    rows = []
    for k in range(args.runs):
        x0, y0 = rng.uniform(-2.6, 1.0), rng.uniform(0.5 + 0.34, 1.6)
        th = rng.uniform(-math.pi, math.pi)
        gx, gy = rng.uniform(-3.5, 3.5), rng.choice([rng.uniform(0.9, 2.0), rng.uniform(-2.0, -0.9)])
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                r = fm.run(scene(k, x0, y0, th, gx, gy, args.engine), out_dir=None, recording=False)
        except fm.SceneError:  # a start or goal the scene checks reject
            continue
        tr = r.trajectory
        R = r.scene.agents[0].robot.radius + r.scene.agents[0].robot.lookahead + 0.03
        h = float(np.max(R - signed_distance(tr["point"][:, 0], r.scene.obstacles)[:, 0]))
        arr = r.summary["arrival_time_s"][0]
        rows.append((r.summary["min_obstacle_clearance_m"], k, x0, y0, th, gx, gy,
                     int(np.count_nonzero(tr["qp_status"] != 0)), h, arr if arr is not None else 99.0,
                     r.summary.get("stop_plan_steps", 0)))
    rows.sort()
    print(f"runs {len(rows)}, body overlaps {sum(r[0] < 0 for r in rows)}, point inside its inflated obstacle "
          f"{sum(r[8] > 1e-6 for r in rows)} (largest h {max(r[8] for r in rows):.3f} m), runs with fallbacks "
          f"{sum(r[7] > 0 for r in rows)}, fallbacks {sum(r[7] for r in rows)}, "
          f"stop-plan steps {sum(r[10] for r in rows)} "
          f"in {sum(r[10] > 0 for r in rows)} runs, arrived by 6 s "
          f"{sum(r[9] < 99 for r in rows)}")
    for r in rows[:5]:
        print("  " + ", ".join(f"{v:.3f}" if isinstance(v, float) else str(v) for v in r))


if __name__ == "__main__":
    main()
