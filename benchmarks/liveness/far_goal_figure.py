"""Figure of arrival time against goal distance and against T (issue 13, far goals).

    PYTHONPATH=$PWD python benchmarks/liveness/far_goal_figure.py --out docs/figures/far_goal.png

One agent alone, ideal engine, along +x, for both CLF normalisations ("capped", the default, and
"paper"): (left) holonomic (box 10 m/s, 1-1000 m) and differential drive (automatic speed cap, 1-100 m) with
T = 1.25 d / v_max + 2 s, arrival minus the bound d / v_max against d; (right) holonomic at
d = 50 m against T. Every run is a line of ``--jsonl`` (default: next to the PNG).
"""
from __future__ import annotations

import argparse
import json
from pathlib import Path

import far_goal  # benchmarks/liveness/far_goal.py
import ftcbf_mj as fm
from ftcbf_mj.inputs import acceleration_params

DISTANCES = (1, 5, 20, 50, 100, 300, 1000)
DIFFDRIVE_DISTANCES = (1, 5, 20, 50, 100)  # the automatic speed cap binds at every distance; 1000 m is 30 min
T_SWEEP = (2, 5, 10, 20, 40, 80, 160)
NORMS = ("capped", "paper")


def auto_T(d: float, robot: str) -> float:
    """T = 1.25 d / v + 2 s with v the robot's top speed along +x (box or speed cap)."""
    _, cap, _, vmax = acceleration_params(fm.load_scene(far_goal.scene(d, 10.0, robot, 10.0)))
    v = min(float(cap[0]), 10.0) if robot == "holonomic" else float(vmax[0])
    return round(1.25 * d / v + 2.0, 1)


def sweep(jsonl: Path) -> list[dict]:
    rows = []
    jsonl.write_text("")
    jobs = [(robot, d, auto_T(d, robot), n, "distance") for robot, ds in (("holonomic", DISTANCES),
                                                                          ("diffdrive", DIFFDRIVE_DISTANCES))
            for d in ds for n in NORMS]
    jobs += [("holonomic", 50.0, float(T), n, "T") for T in T_SWEEP for n in NORMS]
    for robot, d, T, norm, kind in jobs:
        r = far_goal.measure(float(d), T, robot, "ideal", max(1.3 * T, T + 5.0),
                             {"clf_normalization": norm})
        r.update(norm=norm, sweep=kind)
        rows.append(r)
        with jsonl.open("a") as fh:
            fh.write(json.dumps(r) + "\n")
        arr = "never" if r["arrival"] is None else f"{r['arrival']:.2f} s"
        print(f"{kind:8s} {robot:9s} {norm:6s} d={d:6g} m T={T:7g} s arrival={arr:>9s} bound={r['bound']:.2f} s",
              flush=True)
    return rows


def plot(rows: list[dict], out: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (a, b) = plt.subplots(1, 2, figsize=(11, 4.2), dpi=90)
    style = {"capped": "-", "paper": "--"}
    color = {"holonomic": "tab:blue", "diffdrive": "tab:orange"}
    top = max([r["arrival"] - r["bound"] for r in rows if r["sweep"] == "distance" and r["arrival"]] + [1.0]) * 1.3
    for robot in ("holonomic", "diffdrive"):
        for norm in NORMS:
            rs = [r for r in rows if r["sweep"] == "distance" and r["robot"] == robot and r["norm"] == norm]
            ok = [r for r in rs if r["arrival"] is not None]
            a.plot([r["d"] for r in ok], [r["arrival"] - r["bound"] for r in ok], style[norm], marker="o",
                   color=color[robot], label=f"{robot}, {norm}")
            miss = [r for r in rs if r["arrival"] is None]
            if miss:
                a.plot([r["d"] for r in miss], [0.95 * top] * len(miss), "x", color=color[robot], ms=9)
    a.axhline(0.0, color="k", lw=0.8, label="bound d / v_max")
    a.set_xscale("log")
    a.set_ylim(-0.5, top)
    a.set_xlabel("goal distance d (m)")
    a.set_ylabel("arrival time - d / v_max (s)")
    a.set_title("T = 1.25 d / v_max + 2 s  (x: never arrived within 1.3 T)")
    a.legend(fontsize=8)
    for norm in NORMS:
        rs = [r for r in rows if r["sweep"] == "T" and r["norm"] == norm and r["arrival"] is not None]
        b.plot([r["T"] for r in rs], [r["arrival"] for r in rs], style[norm], marker="o", color="tab:blue",
               label=f"holonomic, {norm}")
    b.axhline(5.0, color="k", lw=0.8, label="bound d / v_max = 5 s")
    b.set_xscale("log")
    b.set_xlabel("T (s)")
    b.set_ylabel("arrival time (s)")
    b.set_title("d = 50 m, box 10 m/s")
    b.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(out)
    print(f"wrote {out}")


if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default="docs/figures/far_goal.png")
    ap.add_argument("--jsonl", default=None)
    ap.add_argument("--replot", action="store_true", help="draw from --jsonl without running")
    a = ap.parse_args()
    out = Path(a.out)
    jsonl = Path(a.jsonl) if a.jsonl else out.with_suffix(".jsonl")
    rows = [json.loads(x) for x in jsonl.read_text().splitlines()] if a.replot else sweep(jsonl)
    plot(rows, out)
