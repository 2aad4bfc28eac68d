"""Arrival bounds of the liveness suite's circles against their T (docs/liveness.md, section 9).

    PYTHONPATH=$PWD python benchmarks/liveness/circle_bounds.py [--seeds 0:500] [--ring-scene SEED OUT.toml]

For each circle seed (N robots on radius R, top speed v = the fleet's slowest shortest-arrival speed,
D = d_s + 2 eps) it prints t_min (the generator's single-robot bound), T, and two crowd bounds:

* through one point: t_min + (N - 1) D / v (every robot crosses the exact centre; at most one
  controlled point is within D / 2 of it at a time, each for at least D / v);
* the ring plan (:func:`ftcbf_mj.scene.arrival.ring_plan_time`, the one ``validate`` warns with):
  pi R / v_ring + v_ring / (2 a) + 0.2 s, every robot half way round its own circle at the same
  speed (collision-free: the ring keeps its spacing 2 pi R / N), v_ring the fleet's slowest speed in
  any direction (a drive min(r w_max, cap / max(1, 2 l / b)), a holonomic box min(u_max, cap / sqrt 2)),
  a the smallest acceleration limit, 0.2 s the start turn of a drive's controlled point; R the mean
  radius of the controlled points' starts.

The best arrival lies between t_min and the ring plan, so a T above the ring plan is reachable.
``--ring-scene SEED OUT.toml`` writes that seed's scene with the ring plan as waypoints every 30 degrees.
"""

from __future__ import annotations

import argparse
import json
import math
import warnings

import numpy as np

from ftcbf_mj.experiments.liveness import CONTROLLER, scene_for_seed
from ftcbf_mj.experiments.stress.runner import parse_seeds
from ftcbf_mj.scene import build_scene
from ftcbf_mj.scene.arrival import crowd_plans, shortest_arrival

def bounds(seed: int) -> dict | None:
    """The bounds of ``seed`` (module doc), or None if it is not a circle."""
    data = scene_for_seed(seed)
    family, fleet = data["name"].split("_")[2:4]
    if family != "circle":
        return None
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        sc = build_scene(data)
        sa = shortest_arrival(sc)
    n = sc.n_agents
    R = math.hypot(*data["agents"][0]["start"][:2])
    D = CONTROLLER["safety_distance"] + 2.0 * CONTROLLER["measurement_error"]
    v = float(sa["speed"].min())
    plans = crowd_plans(sc)  # the ring plan of the validate warning (ftcbf_mj.scene.arrival)
    if len(plans) != 1 or plans[0].swap.agents.size != n:
        return None  # fewer than MIN_CROWD robots: no crowd for the warning either
    t_ring = plans[0].ring_s
    t_min = float(sa["t_min"].max())
    T = float(max(a["fixed_time"] for a in data["agents"]))
    return {"seed": seed, "fleet": fleet, "n": n, "R": R, "t_min": t_min, "T": T,
            "through_one_point": t_min + (n - 1) * D / v, "ring_plan": t_ring}


def ring_scene(seed: int, step_deg: float = 30.0) -> dict:
    """The scene of ``seed`` with every robot's ring plan (counter-clockwise) as waypoints."""
    data = scene_for_seed(seed)
    for a in data["agents"]:
        x, y = a["start"][:2]
        r, th = math.hypot(x, y), math.atan2(y, x)
        a["waypoints"] = [[r * math.cos(th + math.radians(k)), r * math.sin(th + math.radians(k))]
                          for k in np.arange(step_deg, 180.0 - 1e-9, step_deg)]
    return data


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--seeds", default="0:500")
    ap.add_argument("--ring-scene", nargs=2, metavar=("SEED", "OUT"), default=None,
                    help="write SEED's scene with the ring plan as waypoints, as JSON: run it with "
                         "ftcbf_mj.run(json.load(open(OUT)))")
    a = ap.parse_args()
    if a.ring_scene:
        with open(a.ring_scene[1], "w") as fh:
            json.dump(ring_scene(int(a.ring_scene[0])), fh)
        return
    rows = [b for s in parse_seeds(a.seeds) if (b := bounds(s)) is not None]
    for fleet in ("holonomic", "diffdrive", "mixed"):
        rs = [r for r in rows if r["fleet"] == fleet]
        if not rs:
            continue
        ratio = [r["T"] / r["t_min"] for r in rs]
        print(f"{fleet}: {len(rs)} seeds, T / t_min median {np.median(ratio):.2f} "
              f"[{min(ratio):.2f}, {max(ratio):.2f}]; "
              f"through one point > T on {sum(r['through_one_point'] > r['T'] for r in rs)}; ring plan <= T on "
              f"{sum(r['ring_plan'] <= r['T'] for r in rs)}, at most {max(r['ring_plan'] / r['T'] for r in rs):.2f} T")
    for r in rows:
        print(json.dumps(r))


if __name__ == "__main__":
    main()
