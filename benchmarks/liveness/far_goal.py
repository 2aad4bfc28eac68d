"""Arrival time of one robot against its goal distance and T (issue 13, far goals).

    PYTHONPATH=$PWD python benchmarks/liveness/far_goal.py --robot holonomic --dist 1,5,20,50,100 --T 20
Prints one row per run: distance, T, arrival, d / v_max, first-step speed, cruise speed.
"""
from __future__ import annotations

import argparse
import json
import math
import time

import numpy as np

import ftcbf_mj as fm
from ftcbf_mj.inputs import acceleration_params


def scene(dist: float, T: float, robot: str = "holonomic", duration: float | None = None, sets=None) -> dict:
    ctrl = {"fixed_time": T, "input_limit": 10.0}
    if robot == "diffdrive":
        ctrl = {"fixed_time": T}
    ctrl.update(sets or {})
    if duration is None:
        duration = max(1.5 * T, T + 5.0)
    return {
        "name": f"far_{robot}_{dist:g}_{T:g}", "duration": duration, "engine": "ideal", "seed": 0,
        "controller": ctrl,
        "arena": {"lo": [-5.0, -5.0], "hi": [dist + 5.0, 5.0]},
        "agents": [{"robot": robot, "start": [0.0, 0.0, 0.0], "goal": [float(dist), 0.0]}],
    }


def measure(dist, T, robot, engine="ideal", duration=None, sets=None) -> dict:
    sc = scene(dist, T, robot, duration, sets)
    t0 = time.perf_counter()
    res = fm.run(sc, engine=engine, recording=False)
    wall = time.perf_counter() - t0
    tr = res.trajectory
    v = np.linalg.norm(np.diff(tr["point"][:, 0], axis=0), axis=1) / sc["control_dt"] if "control_dt" in sc else \
        np.linalg.norm(np.diff(tr["point"][:, 0], axis=0), axis=1) / 0.01
    arr = res.arrival_time_s[0]
    p = fm.load_scene(sc)
    _, cap, _, vmax = acceleration_params(p)
    cmd = np.linalg.norm(tr["command"][:, 0], axis=1)
    k_half = min(len(cmd) - 1, int(0.5 * (arr if arr else sc["duration"]) / 0.01))
    # along +x: the holonomic box allows input_limit, a diffdrive point its top speed; both under the cap
    v_dir = min(float(cap[0]), sc["controller"].get("input_limit", 10.0) if robot == "holonomic" else float(vmax[0]))
    vmax = [v_dir]
    return {"robot": robot, "engine": engine, "d": dist, "T": T, "arrival": arr, "bound": dist / float(vmax[0]),
            "vmax": float(vmax[0]), "v_first": float(cmd[1]), "v_mid": float(cmd[k_half]),
            "mean_speed": float(dist / arr) if arr else float(np.mean(cmd)), "wall": wall,
            "cert": res.summary.get("fixed_time_certificate", [None])[0]}


if __name__ == "__main__":
    ap = argparse.ArgumentParser()
    ap.add_argument("--robot", default="holonomic")
    ap.add_argument("--engine", default="ideal")
    ap.add_argument("--dist", default="1,5,20,50,100,300,1000")
    ap.add_argument("--T", default="20")
    ap.add_argument("--auto-T", action="store_true", help="T = 1.25 d / v_max + 2 s")
    ap.add_argument("--duration", type=float, default=None)
    ap.add_argument("--set", action="append", default=[])
    ap.add_argument("--jsonl", default=None, help="append every row as JSON to this file")
    a = ap.parse_args()
    sets = {}
    for s in a.set:
        k, v = s.split("=", 1)
        sets[k] = json.loads(v) if v[0] in "0123456789-[{tf" else v
    for T in [float(x) for x in a.T.split(",")]:
        for d in [float(x) for x in a.dist.split(",")]:
            TT = T
            if a.auto_T:
                vm = 10.0 if a.robot == "holonomic" else 1.0
                _, _, _, vmax = acceleration_params(fm.load_scene(scene(d, 10.0, a.robot, 10.0, sets)))
                vd = 10.0 if a.robot == "holonomic" else float(vmax[0])
                TT = round(1.25 * d / vd + 2.0, 1)
            r = measure(d, TT, a.robot, a.engine, a.duration, sets)
            if a.jsonl:
                with open(a.jsonl, "a") as fh:
                    fh.write(json.dumps({**r, "sets": sets}) + "\n")
            arr = "never" if r["arrival"] is None else f"{r['arrival']:.2f}"
            print(f"{r['robot']:9s} {r['engine']:6s} d={d:7g} T={TT:7g} arrival={arr:>7s} bound={r['bound']:7.2f} "
                  f"vmax={r['vmax']:.2f} v_first={r['v_first']:.2f} v_mid={r['v_mid']:.2f} mean={r['mean_speed']:.2f} "
                  f"wall={r['wall']:.1f}s cert={r['cert']}", flush=True)
