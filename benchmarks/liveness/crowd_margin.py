"""Circle swaps at the T the crowd warning advises: does every robot arrive by T? (docs/liveness.md, section 21)

    PYTHONPATH=$PWD python benchmarks/liveness/crowd_margin.py [--cases A:B] > crowd_margin.jsonl

36 cases, each one circle swap written with the fleet generator (``layout = "antipodal"``): drives,
mixed and holonomic fleets of 12, 30 and 48 robots, the starts 1.3 or 2 m apart round the circle,
sensing_radius 1.5 (the default) or 3 m; mixed fleets set holonomic_accel_limit = 3 as the shipped
mixed scenes do.  T is :func:`ftcbf_mj.scene.arrival.advised_fixed_time` of the scene's ring plan,
the run T + 10 s on MuJoCo.  One JSON line per case: the ring plan, T, agents by T, the last arrival,
the minimum pair distance and the contact events.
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
from ftcbf_mj.scene.arrival import advised_fixed_time, crowd_plans

ROBOTS = ("diffdrive", "mixed", "holonomic")
SIZES = (12, 30, 48)
SPACINGS = (1.3, 2.0)  # m between neighbouring starts on the circle
SENSING = (1.5, 3.0)


def cases() -> list[dict]:
    out = []
    for robot, n, spacing, rs in itertools.product(ROBOTS, SIZES, SPACINGS, SENSING):
        R = round(n * spacing / (2 * math.pi), 2)
        d = {"name": f"c_{robot}_{n}_{R}_{rs}", "duration": 100.0, "engine": "mujoco",
             "controller": {"fixed_time": 100.0, "sensing_radius": rs},
             "fleet": {"layout": "antipodal", "count": n, "radius": R, "robot": robot}}
        if robot == "mixed":
            d["controller"]["holonomic_accel_limit"] = 3.0
        out.append(d)
    return out


def run_case(d: dict) -> dict:
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        plan = crowd_plans(build_scene(d))[0]
    T = advised_fixed_time(plan.ring_s)
    d["controller"]["fixed_time"], d["duration"] = T, T + 10.0
    s = fm.run(d, recording=False).summary
    last = max((t for t in s["arrival_time_s"] if t is not None), default=None)
    return {"case": d["name"], "ring": round(plan.ring_s, 2), "T": T, "n": s["n_agents"], "by_T": s["arrived_by_fixed_time"],
            "arrived": s["goals_reached"], "last": last, "min_pair": s["min_pair_distance_m"], "contacts": s["collisions"]}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--cases", default="0:36", help="A:B (half-open) or a,b,c: which of the 36 cases")
    every = cases()
    for i in parse_seeds(ap.parse_args().cases):
        print(json.dumps(run_case(every[i])), flush=True)


if __name__ == "__main__":
    main()
