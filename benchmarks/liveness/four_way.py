"""4-way intersections written as a new user would: do they arrive by T = 1.5 t_min + 4 s? (docs/liveness.md, section 21)

    PYTHONPATH=$PWD python benchmarks/liveness/four_way.py [--cases A:B] > four_way.jsonl

32 cases on MuJoCo with the default controller: four arms of k = 3 or 5 robots side by side,
``gap`` 1.2 or 2 m apart, starting ``arm`` = 6 or 10 m from the centre and crossing it to the
opposite side; drives only, or holonomic and drives alternating; sensing_radius 1.5 or 3 m.  T is
1.5 times the scene's shortest arrival at the limits plus 4 s (a little looser than the liveness
suite's 1.3 t_min + 4 s), the run T + 10 s.  One JSON line per case.
"""

from __future__ import annotations

import argparse
import itertools
import json
import math
import warnings

import ftcbf_mj as fm
from ftcbf_mj.experiments.stress.runner import parse_seeds
from ftcbf_mj.scene import build_scene
from ftcbf_mj.scene.arrival import shortest_arrival


def four_way(k: int, gap: float, arm: float, robots: tuple[str, ...], rs: float) -> dict:
    agents = []
    for a, (dx, dy) in enumerate([(1, 0), (0, 1), (-1, 0), (0, -1)]):
        for m in range(k):
            off = (m - (k - 1) / 2) * gap  # side by side across the arm
            agents.append({"robot": robots[(a * k + m) % len(robots)],
                           "start": [round(-dx * arm - dy * off, 3), round(-dy * arm + dx * off, 3),
                                     round(math.atan2(dy, dx), 4)],
                           "goal": [round(dx * arm - dy * off, 3), round(dy * arm + dx * off, 3)]})
    return {"name": f"fourway_k{k}_g{gap}_a{arm}_{'-'.join(robots)}_rs{rs}", "duration": 100.0, "engine": "mujoco",
            "controller": {"fixed_time": 100.0, "sensing_radius": rs}, "agents": agents}


def cases() -> list[dict]:
    return [four_way(k, gap, arm, robots, rs) for k, gap, arm, robots, rs in itertools.product(
        (3, 5), (1.2, 2.0), (6.0, 10.0), (("holonomic", "diffdrive"), ("diffdrive",)), (1.5, 3.0))]


def run_case(d: dict) -> dict:
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        t_min = float(shortest_arrival(build_scene(d))["t_min"].max())
    T = math.ceil((1.5 * t_min + 4.0) * 10) / 10
    d["controller"]["fixed_time"], d["duration"] = T, T + 10.0
    s = fm.run(d, recording=False).summary
    last = max((t for t in s["arrival_time_s"] if t is not None), default=None)
    return {"case": d["name"], "n": s["n_agents"], "t_min": round(t_min, 2), "T": T, "by_T": s["arrived_by_fixed_time"],
            "arrived": s["goals_reached"], "last": last, "min_pair": s["min_pair_distance_m"], "contacts": s["collisions"],
            "fallbacks": s["qp_failures"]}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--cases", default="0:32", help="A:B (half-open) or a,b,c: which of the 32 cases")
    every = cases()
    for i in parse_seeds(ap.parse_args().cases):
        print(json.dumps(run_case(every[i])), flush=True)


if __name__ == "__main__":
    main()
