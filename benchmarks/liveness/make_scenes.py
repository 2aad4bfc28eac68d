"""Write the liveness scenes of issue 13: the single circles into scenes/ (shipped), the rest into
scenes/liveness/ (research scenes, not shipped: the catalog reads scenes/*.toml only).

    PYTHONPATH=$PWD python benchmarks/liveness/make_scenes.py

* crossing_8x8_holonomic: two perpendicular groups of 8 holonomic robots in 1 m lanes cross
  (input box 2 m/s, T = 12 s, eps = 0.1); starts 8 m before the centre, goals 8 m after it.
* crossing_8x8_mixed: the same with every other robot differential drive, holonomic box 1 m/s,
  T = 20 s, R_s = 3 m (at R_s = 1.5 m the automatic speed cap, 0.69 m/s, makes 16 m infeasible by T).
* circle_single_<N> (shipped): one circle of N robots, each swapping with its antipode through the
  centre; holonomic (N = 100, 1000): 1.05 m spacing, T = 1.5 x 2 R / v_max + 5 s (N = 1000: 2 x); differential
  drive (N = 30, R_s = 3 m, cap 1.59 m/s): 2.0 m spacing, T = 3 x 2 R / v_max (docs/liveness.md:
  at 1.5 m spacing one robot of 30 orbited its goal among neighbours parked 1.5 m away).
* livelock_pair: two holonomic agents head-on, eps = 0.5, worst_case estimates, R_s = 1.5 = d_s + 2 eps.
"""
from __future__ import annotations

import math
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
OUT = ROOT / "scenes" / "liveness"


def fmt(v):
    if isinstance(v, str):
        return f'"{v}"'
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(fmt(x) for x in v) + "]"
    if isinstance(v, float):
        return f"{round(v, 4):g}" if abs(v) < 1e5 else repr(v)
    return str(v)


def timing(duration: float, engine: str = "mujoco") -> dict:
    """The top-level keys every generated scene shares: its duration and engine, seed 1, 10 ms / 2 ms."""
    return {"duration": duration, "seed": 1, "control_dt": 0.01, "physics_dt": 0.002, "engine": engine}


# the crossings' [controller]: holonomic box 2 m/s, T = 12 s, R_s = 1.5 m; mixed box 1 m/s, T = 20 s, R_s = 3 m
CROSSING_HOLONOMIC = {"fixed_time": 12.0, "input_limit": 2.0, "measurement_error": 0.1, "safety_distance": 0.5,
                      "sensing_radius": 1.5}
CROSSING_MIXED = {"fixed_time": 20.0, "input_limit": 1.0, "measurement_error": 0.1, "safety_distance": 0.5,
                  "sensing_radius": 3.0}


def write(name, header, top, controller, agents, robots=None, out=None, description=None):
    lines = [f"# {h}" for h in header] + [f'name = "{name}"']
    if description:
        lines.append(f'description = "{description}"')
    lines += [f"{k} = {fmt(v)}" for k, v in top.items()]
    lines += ["", "agents = ["]  # top-level key: before the first table
    for a in agents:
        lines.append("  { " + ", ".join(f"{k} = {fmt(v)}" for k, v in a.items()) + " },")
    lines.append("]")
    lines += ["", "[controller]"] + [f"{k} = {fmt(v)}" for k, v in controller.items()]
    for kind, params in (robots or {}).items():
        lines += ["", f"[robots.{kind}]"] + [f"{k} = {fmt(v)}" for k, v in params.items()]
    path = (out or OUT) / f"{name}.toml"
    path.write_text("\n".join(lines) + "\n")
    print("wrote", path.relative_to(ROOT))


def crossing(kinds, reach=8.0, lanes=8, spacing=1.0):
    ys = [spacing * (k - (lanes - 1) / 2) for k in range(lanes)]
    agents = []
    for k, y in enumerate(ys):  # group A: west -> east
        agents.append({"robot": kinds[k % len(kinds)], "start": [-reach, y, 0.0], "goal": [reach, y]})
    for k, x in enumerate(ys):  # group B: south -> north
        agents.append({"robot": kinds[(k + 1) % len(kinds)], "start": [x, -reach, math.pi / 2], "goal": [x, reach]})
    return agents


def columns(kinds, first=2.0, count=8, spacing=1.0):
    """Each group in single file in its own 1 m lane: A along y = 0 eastward, B along x = 0 northward."""
    agents = []
    for k in range(count):
        d = first + spacing * k
        agents.append({"robot": kinds[k % len(kinds)], "start": [-d, 0.0, 0.0], "goal": [d + 6.0, 0.0]})
    for k in range(count):
        d = first + spacing * k
        agents.append({"robot": kinds[(k + 1) % len(kinds)], "start": [0.0, -d, math.pi / 2], "goal": [0.0, d + 6.0]})
    return agents


def circle(n, radius, kind):
    out = []
    for k in range(n):
        th = 2 * math.pi * k / n
        s = [radius * math.cos(th), radius * math.sin(th)]
        out.append({"robot": kind, "start": [s[0], s[1], th + math.pi], "goal": [-s[0], -s[1]]})
    return out


if __name__ == "__main__":
    OUT.mkdir(parents=True, exist_ok=True)
    write("crossing_8x8_holonomic",
          ["Issue 13: two perpendicular groups of 8 holonomic robots in 1 m lanes cross at the centre.",
           "16 m each at <= 2 m/s (8 s at the limit), T = 12 s."],
          timing(20.0),
          CROSSING_HOLONOMIC,
          crossing(["holonomic"]))
    # the single files' last robots travel 24 m (the 8 x 8 crossings: 16 m), so T scales with the distance
    # by the crossings' own factors: 1.5 x 24 m / 2 m/s = 18 s, and 1.25 x 24 m / 1 m/s = 30 s
    write("crossing_columns_holonomic",
          ["Issue 13 variant: each group of 8 holonomic robots in single file (1 m apart) in its own lane;",
           "the lanes cross at the origin. 2 m/s box, eps = 0.1; the last robot travels 24 m (12 s at the limit), T = 18 s."],
          timing(28.0),
          CROSSING_HOLONOMIC | {"fixed_time": 18.0},
          columns(["holonomic"]))
    write("crossing_columns_mixed",
          ["Issue 13 variant: the single-file crossing with every other robot differential drive (box 1 m/s),",
           "R_s = 3 m; the last robot travels 24 m (24 s at the limit), T = 30 s."],
          timing(40.0),
          CROSSING_MIXED | {"fixed_time": 30.0},
          columns(["holonomic", "diffdrive"]))
    write("crossing_8x8_mixed",
          ["Issue 13: the same crossing with every other robot differential drive (holonomic box 1 m/s).",
           "R_s = 3 m so the automatic speed cap (1.59 m/s) lets the diffdrive robots do 16 m by T = 20 s."],
          timing(30.0),
          CROSSING_MIXED,
          crossing(["holonomic", "diffdrive"]))
    # T = factor x the bound + extra s.  N = 1000: 2 x, not 1.5 x + 5 s (56 s), which 1-5 robots of 1000
    # missed on 6 of 10 MuJoCo runs (carried 50-140 m by streams, up to 62.5 s: docs/liveness.md,
    # section 6, "The rigid lock")
    for n, kind, vmax, spacing, factor, plus, extra in (
            (30, "diffdrive", 1.59, 2.0, 3.0, 0.0, {"sensing_radius": 3.0, "deadlock_anticipation_rate_limited": 0.5}),
            (100, "holonomic", 10.0, 1.05, 1.5, 5.0, {}), (1000, "holonomic", 10.0, 1.05, 2.0, 0.0, {})):
        radius = round(n * spacing / (2 * math.pi), 2)
        bound = 2 * radius / vmax
        T = math.ceil(factor * bound + plus)
        allowance = f"{factor:g} x that" + (f" + {plus:g} s" if plus else "")
        write(f"circle_single_{n}",
              [f"Issue 13: one circle of {n} {kind} robots (radius {radius} m, {spacing:g} m apart), every one swapping",
               f"with its antipode through the centre. 2 R = {2 * radius:g} m at <= {vmax} m/s is {bound:.1f} s;",
               f"T = {allowance} = {T} s. Generated by benchmarks/liveness/make_scenes.py."],
              timing(float(T + 10)),
              {"fixed_time": float(T), "measurement_error": 0.2, "safety_distance": 0.5, **extra},
              circle(n, radius, kind), out=ROOT / "scenes",
              description=f"{n} {kind} robots on one circle swap with their antipodes through the centre")
    write("livelock_pair",
          ["Issue 13: two holonomic agents head-on, eps = 0.5 with worst-case estimates, R_s = 1.5 = d_s + 2 eps.",
           "A neighbour first sensed at R_s is already at the robust reach d_s + eps (its estimate is eps closer)."],
          timing(8.0, "ideal"),
          {"fixed_time": 5.0, "measurement_error": 0.5, "estimate_model": "worst_case", "sensing_radius": 1.5,
           "safety_distance": 0.5},
          [{"robot": "holonomic", "start": [-4.0, 0.0], "goal": [4.0, 0.0]},
           {"robot": "holonomic", "start": [4.0, 0.0], "goal": [-4.0, 0.0]}])
