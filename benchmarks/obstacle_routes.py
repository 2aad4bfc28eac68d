"""route = "auto" against straight-line goals (and the scene's own waypoints) on the obstacle scenes.

    PYTHONPATH=. python benchmarks/obstacle_routes.py [--engine ideal|mujoco] [SCENE ...]

For each scene, three variants of the same agents:

* ``shipped``: the scene as shipped (hand lanes for doorway and corridor, written-out auto routes
  for warehouse and pillars);
* ``straight``: every waypoint removed, each robot steers straight at its goal (the obstacle rows
  alone keep it out of the walls);
* ``auto``: every waypoint removed and ``route = "auto"``: planned once before the run.

Prints one Markdown row per run: goals reached, last arrival, robot-obstacle contacts, the
minimum obstacle clearance, the minimum pair distance, the mean path length and the fallbacks.
"""

from __future__ import annotations

import argparse
import time
import warnings
from pathlib import Path

import ftcbf_mj as fm

ROOT = Path(__file__).resolve().parents[1]
SCENES = ("doorway", "corridor", "warehouse", "pillars")


def variant(path: Path, how: str) -> fm.Scene:
    base = fm.load_scene(path)
    if how == "shipped":
        return base
    over = {}
    for i in range(base.n_agents):
        over[f"agents[{i}].waypoints"] = []
        over[f"agents[{i}].route"] = "auto" if how == "auto" else "straight"
    return fm.load_scene(path, over)


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("scenes", nargs="*", default=list(SCENES))
    ap.add_argument("--engine", default="ideal", choices=("ideal", "mujoco"))
    args = ap.parse_args()
    print("| scene | route | arrived | last arrival (T) | obstacle contacts | min obstacle clearance | "
          "min pair distance | mean path | fallbacks / solves | wall |")
    print("| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |")
    for name in args.scenes:
        for how in ("shipped", "straight", "auto"):
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                sc = variant(ROOT / "scenes" / f"{name}.toml", how)
                t0 = time.perf_counter()
                r = fm.run(sc, engine=args.engine, out_dir=None, recording=False)
            s = r.summary
            arr = [t for t in s["arrival_time_s"] if t is not None]
            T = sc.agents[0].controller.fixed_time
            last = f"{max(arr):.1f} s ({T:g} s)" if len(arr) == sc.n_agents else f"- ({T:g} s)"
            clear = s["min_obstacle_clearance_m"]
            mp = s["min_pair_distance_m"]
            print(f"| `{name}` | {how} | {s['goals_reached']}/{sc.n_agents} | {last} | {s['obstacle_collisions']} | "
                  f"{clear:.3f} m | {mp:.3f} m | {s['total_path_length_m'] / sc.n_agents:.1f} m | "
                  f"{s['qp_failures']} / {s['qp_solves']} | {time.perf_counter() - t0:.0f} s |", flush=True)


if __name__ == "__main__":
    main()
