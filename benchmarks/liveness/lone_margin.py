"""How much later than the shortest arrival at the limits does one robot alone arrive? (docs/liveness.md, section 23)

    PYTHONPATH=$PWD python benchmarks/liveness/lone_margin.py [--T bound|advice] > lone_margin.jsonl

One robot, nothing else in the scene, default controller: holonomic (input box 10 m/s, on the ideal
engine and on MuJoCo; and on MuJoCo with holonomic_accel_limit = 3) and differential drive (MuJoCo),
goals 1-300 m away at 0, 30 and 45 degrees (a drive starts facing along x, so these are also the
angles between its heading and its goal; the drive gets 90, 135 and 180 degrees too).  T is the shortest arrival t_min of
:func:`ftcbf_mj.scene.arrival.shortest_arrival` rounded up to 0.1 s (``--T bound``: what the
unreachable-goal warning advised before it counted the approach), or
:func:`ftcbf_mj.scene.arrival.advised_lone_time` (``--T advice``); the run T + 5 s.  One JSON line per
run: t_min, T, the arrival, and the arrival minus t_min.
"""

from __future__ import annotations

import argparse
import itertools
import json
import math
import warnings

import ftcbf_mj as fm
from ftcbf_mj.scene import build_scene
from ftcbf_mj.scene.arrival import advised_lone_time, shortest_arrival

KINDS = (("holonomic", "ideal", {}), ("holonomic", "mujoco", {}), ("holonomic", "mujoco", {"holonomic_accel_limit": 3.0}),
         ("diffdrive", "mujoco", {}))
DISTANCES = (1.0, 3.0, 10.0, 30.0, 100.0, 300.0)
ANGLES = (0.0, 30.0, 45.0)
DRIVE_ANGLES = ANGLES + (90.0, 135.0, 180.0)  # a drive's goal behind or beside it: it turns first


def scene(robot: str, engine: str, sets: dict, dist: float, angle: float) -> dict:
    a = math.radians(angle)
    gx, gy = round(dist * math.cos(a), 4), round(dist * math.sin(a), 4)
    ctrl = {"fixed_time": 1e4, **sets}
    if robot == "holonomic":
        ctrl["input_limit"] = 10.0
    return {"name": f"lone_{robot}_{engine}_{dist:g}_{angle:g}", "duration": 1e4, "engine": engine,
            "controller": ctrl, "arena": {"lo": [min(gx, 0) - 5.0, min(gy, 0) - 5.0], "hi": [max(gx, 0) + 5.0, max(gy, 0) + 5.0]},
            "agents": [{"robot": robot, "start": [0.0, 0.0, 0.0], "goal": [gx, gy]}]}


def run_case(d: dict, rule: str) -> dict:
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        sc = build_scene(d)
        sa = shortest_arrival(sc)
    t_min = float(sa["t_min"][0])
    if rule == "bound":
        T = math.ceil(t_min * 10) / 10
    else:
        T = float(advised_lone_time(sa)[0])
    d["controller"]["fixed_time"], d["duration"] = T, round(T + 5.0, 2)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        s = fm.run(d, recording=False).summary
    arr = s["arrival_time_s"][0]
    return {"case": d["name"], "binding": str(sa["binding"][0]), "t_min": round(t_min, 3), "T": T, "arrival": arr,
            "late_s": None if arr is None else round(arr - t_min, 3), "by_T": s["arrived_by_fixed_time"]}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--T", choices=("bound", "advice"), default="advice")
    rule = ap.parse_args().T
    for robot, engine, sets in KINDS:
        for dist, angle in itertools.product(DISTANCES, DRIVE_ANGLES if robot == "diffdrive" else ANGLES):
            print(json.dumps(run_case(scene(robot, engine, dict(sets), dist, angle), rule)), flush=True)


if __name__ == "__main__":
    main()
