"""The liveness suite (issue 13): seeded scenes where every robot should arrive by its T.

    python -m ftcbf_mj.experiments.liveness --seeds 0:500 [--engine mujoco|ideal] [--json FILE]
        [--jobs N] [--family circle,dense] [--fleet diffdrive] [--headings goal|random]
        [--set controller.KEY=VALUE ...]

``scene_for_seed(seed)`` draws one of five families and one of three fleets (holonomic,
differential drive, mixed: alternating kinds), deterministically in the seed:

* ``crossing``: two perpendicular groups of m robots in lanes cross (starts and goals 4-8 m
  either side of the centre);
* ``intersection``: four groups, one per approach (N, E, S, W), in single file, each robot
  crossing straight over to the opposite side;
* ``circle``: N robots on one circle, each swapping with its antipode through the centre;
* ``dense``: N random starts and goals in a square of side ~1.6 sqrt(N) m;
* ``far``: 1-3 robots in parallel lanes 4 m apart, goals 20-300 m away.

T is chosen from the distance: every agent's T is 1.3 t_min + 2 s (4 s for the crowded families),
t_min its shortest arrival at its limits (:func:`ftcbf_mj.scene.arrival.shortest_arrival`, which
counts the speed cap and the acceleration limit, from the controlled point: no turn), so every goal is reachable by T when nothing
blocks the robot.  The run lasts 1.5 max T + 2 s.  ``--set`` overrides apply before T is drawn,
so an option that changes the limits (an acceleration limit, a speed cap) gets the T of its own
t_min; ``--family`` / ``--fleet`` run only the seeds of those families or fleets (the seed
still decides both).  Every start faces its goal; ``--headings random`` draws each start's heading
uniformly from a stream of its own (the layouts, the seeds' families and fleets stay the same), so a
differential drive may start with its goal anywhere around it.

Reported per seed (:func:`run_seed`): arrivals by T, the largest arrival time over t_min
(the "distance bound"), min pair distance against d_s, contacts, stalls left at the end.
:func:`figures` aggregates: arrival rate by T per family and fleet, the distribution of
arrival / t_min, and the seeds where some agent missed T or safety failed.
"""

from __future__ import annotations

import argparse
import json
import math
import multiprocessing as mp
import os
import sys
import time
import warnings

import numpy as np

from ..api import run
from ..errors import SceneError
from ..options import ENGINES
from ..provenance import environment
from ..scene import apply_overrides, build_scene
from ..scene.arrival import shortest_arrival
from .stress.runner import parse_seeds

FAMILIES = ("crossing", "intersection", "circle", "dense", "far")  # pinned: seeds depend on the order
FLEETS = ("holonomic", "diffdrive", "mixed")
HEADINGS = ("goal", "random")  # a start faces its goal, or a heading drawn from the seed's own stream
CONTROLLER = {"safety_distance": 0.5, "measurement_error": 0.1, "sensing_radius": 2.5}


def _rng(seed: int) -> np.random.Generator:
    return np.random.default_rng(np.random.SeedSequence([int(seed), 0x11FE]))


def _kind(fleet: str, k: int) -> str:
    return fleet if fleet != "mixed" else ("holonomic", "diffdrive")[k % 2]


def _agent(kind: str, start: np.ndarray, goal: np.ndarray) -> dict:
    yaw = float(math.atan2(goal[1] - start[1], goal[0] - start[0]))
    return {"robot": kind, "start": [float(start[0]), float(start[1]), yaw], "goal": [float(goal[0]), float(goal[1])]}


def _layout(family: str, fleet: str, rng: np.random.Generator) -> list[dict]:
    out: list[dict] = []
    if family == "crossing":
        m = int(rng.integers(2, 7))
        s = float(rng.uniform(1.0, 1.5))
        r = float(rng.uniform(4.0, 8.0))
        # the two groups' outermost starts, (-r, -e) and (-e, -r), at least 1 m apart (seed 259 had 0.61 m)
        r = max(r, s * (m - 1) / 2 + 1.0 / math.sqrt(2.0))
        lanes = s * (np.arange(m) - (m - 1) / 2)
        for k, y in enumerate(lanes):
            out.append(_agent(_kind(fleet, k), np.array([-r, y]), np.array([r, y])))
        for k, x in enumerate(lanes):
            out.append(_agent(_kind(fleet, k + 1), np.array([x, -r]), np.array([x, r])))
    elif family == "intersection":
        m = int(rng.integers(1, 5))
        gap = float(rng.uniform(1.2, 2.0))
        r = float(rng.uniform(3.0, 5.0))
        lane = 0.6  # keep to the right of the centre line
        for d, (ex, ey) in enumerate(((1, 0), (0, 1), (-1, 0), (0, -1))):
            e = np.array([ex, ey], float)
            side = np.array([ey, -ex], float) * lane
            for k in range(m):
                start = -e * (r + k * gap) + side
                goal = e * (r + (m - 1 - k) * gap) + side
                out.append(_agent(_kind(fleet, d + k), start, goal))
    elif family == "circle":
        n = int(rng.integers(4, 25))
        radius = max(3.0, 1.3 * n / (2 * math.pi))
        ph = float(rng.uniform(0, 2 * math.pi))
        for k in range(n):
            a = ph + 2 * math.pi * k / n
            p = radius * np.array([math.cos(a), math.sin(a)])
            out.append(_agent(_kind(fleet, k), p, -p))
    elif family == "dense":
        n = int(rng.integers(6, 21))
        side = 1.6 * math.sqrt(n) + 2.0
        pts: dict[str, list[np.ndarray]] = {"s": [], "g": []}
        for key in ("s", "g"):
            while len(pts[key]) < n:
                p = rng.uniform(-side / 2, side / 2, 2)
                if all(np.linalg.norm(p - q) >= 1.2 for q in pts[key]):
                    pts[key].append(p)
        for k in range(n):
            out.append(_agent(_kind(fleet, k), pts["s"][k], pts["g"][k]))
    else:  # far
        n = int(rng.integers(1, 4))
        for k in range(n):
            d = float(np.exp(rng.uniform(math.log(20.0), math.log(300.0))))
            y = 4.0 * k
            out.append(_agent(_kind(fleet, k), np.array([0.0, y]), np.array([d, y])))
    return out


def _draw_family_and_fleet(rng: np.random.Generator) -> tuple[str, str]:
    """The seed's first two draws: its family and its fleet."""
    family = FAMILIES[int(rng.integers(len(FAMILIES)))]
    return family, FLEETS[int(rng.integers(len(FLEETS)))]


def _turn_starts(agents: list[dict], seed: int) -> None:
    """Give every start a heading drawn uniformly from the seed's heading stream (``--headings random``)."""
    yaw = np.random.default_rng(np.random.SeedSequence([int(seed), 0x11FE, 1])).uniform(-math.pi, math.pi, len(agents))
    for a, th in zip(agents, yaw):
        a["start"][2] = float(th)


def scene_for_seed(seed: int, *, engine: str = "mujoco", overrides: list[str] | None = None,
                   headings: str = "goal") -> dict:
    """The liveness scene of ``seed`` (module doc) as a scene dict, T from the distance at the
    limits of the scene with ``overrides`` (``--set`` strings) applied; ``headings``: one of
    :data:`HEADINGS` (module doc)."""
    if headings not in HEADINGS:
        raise ValueError(f"headings {headings!r} is unknown; use one of {', '.join(HEADINGS)}")
    rng = _rng(seed)
    family, fleet = _draw_family_and_fleet(rng)
    u_max = float(rng.choice([1.0, 2.0, 5.0])) if family != "far" else 10.0
    agents = _layout(family, fleet, rng)
    if headings == "random":
        _turn_starts(agents, seed)
    data = {"name": f"liveness_{seed}_{family}_{fleet}", "seed": int(seed), "engine": engine, "duration": 1.0,
            "controller": {**CONTROLLER, "input_limit": u_max, "fixed_time": 1e6}, "agents": agents}
    if overrides:
        data = apply_overrides(data, overrides)
        agents = data["agents"]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        t_min = shortest_arrival(build_scene(data, src=f"liveness seed {seed}"))["t_min"]
    slack = 2.0 if family == "far" else 4.0
    T = np.round(1.3 * t_min + slack, 1)
    for a, t in zip(agents, T):
        a["fixed_time"] = float(t)
    data["controller"]["fixed_time"] = float(T.max())
    data["duration"] = float(round(1.5 * T.max() + 2.0, 1))
    data["description"] = f"liveness suite seed {seed}: {family}, {fleet}" + (", random headings" if headings == "random" else "")
    return data


def family_and_fleet(seed: int) -> tuple[str, str]:
    """The family and fleet ``seed`` draws (without building its scene)."""
    return _draw_family_and_fleet(_rng(seed))


def run_seed(seed: int, *, engine: str = "mujoco", overrides: list[str] | None = None, headings: str = "goal") -> dict:
    """Run the scene of ``seed`` (with ``--set`` style ``overrides``, start ``headings``) and report
    its liveness and safety figures (module doc)."""
    data = scene_for_seed(seed, engine=engine, overrides=overrides, headings=headings)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        sc = build_scene(data, src=f"liveness seed {seed}")
        t_min = shortest_arrival(sc)["t_min"]
        t0 = time.perf_counter()
        res = run(sc, recording=False)
    s = res.summary
    T = np.array([a.controller.fixed_time for a in sc.agents])
    arr = np.array([np.nan if x is None else x for x in res.arrival_time_s], dtype=float)
    ratio = np.where(np.isfinite(arr), arr / np.maximum(t_min, 1e-9), np.inf)
    family, fleet = data["name"].split("_")[2:4]
    mp = s["min_pair_distance_m"]
    return {
        "seed": seed, "family": family, "fleet": fleet, "engine": engine, "headings": headings, "n_agents": sc.n_agents,
        "arrived_by_T": int(np.count_nonzero(arr <= T + 1e-9)), "arrived": int(np.count_nonzero(np.isfinite(arr))),
        "max_ratio": float(ratio.max()), "ratios": [float(x) for x in ratio],
        "min_pair_distance_m": mp, "safe": (mp is None or mp >= 0.5 - 1e-9) and s["collisions_covered"] == 0,
        "collisions": s["collisions"], "stalls": s["stalls"], "stalled_at_end": s["stalled_at_end"],
        "fallbacks": s["qp_failures"], "wall_s": time.perf_counter() - t0,
    }


def figures(rows: list[dict]) -> dict:
    """Arrival rate by T (agents, and seeds where all arrived) per family and fleet, arrival /
    t_min quantiles, and the failing seeds."""
    out: dict = {"seeds": len(rows), "by": {}}
    for key in ("family", "fleet"):
        for val in sorted({r[key] for r in rows}):
            rs = [r for r in rows if r[key] == val]
            out["by"][f"{key}={val}"] = {
                "seeds": len(rs), "agents": sum(r["n_agents"] for r in rs),
                "agent_rate": sum(r["arrived_by_T"] for r in rs) / max(sum(r["n_agents"] for r in rs), 1),
                "seed_rate": sum(r["arrived_by_T"] == r["n_agents"] for r in rs) / len(rs)}
    ratios = np.array([x for r in rows for x in r["ratios"]], dtype=float)
    fin = ratios[np.isfinite(ratios)]
    out["agents"] = int(ratios.size)
    out["agent_rate"] = float(sum(r["arrived_by_T"] for r in rows) / max(ratios.size, 1))
    out["seed_rate"] = float(sum(r["arrived_by_T"] == r["n_agents"] for r in rows) / max(len(rows), 1))
    out["ratio_quantiles"] = {q: float(np.quantile(fin, q / 100)) for q in (50, 90, 99, 100)} if fin.size else {}
    out["late_seeds"] = [r["seed"] for r in rows if r["arrived_by_T"] < r["n_agents"]]
    out["unsafe_seeds"] = [r["seed"] for r in rows if not r["safe"]]
    return out


def _work(args: tuple[int, str, list[str] | None, str]) -> dict:
    seed, engine, overrides, headings = args
    return run_seed(seed, engine=engine, overrides=overrides, headings=headings)


def _names(text: str | None, allowed: tuple[str, ...], flag: str) -> set[str]:
    """The names of a comma list (every one of ``allowed`` when None); ValueError names an unknown one."""
    if text is None:
        return set(allowed)
    names = {x.strip() for x in text.split(",") if x.strip()}
    bad = sorted(names - set(allowed))
    if bad:
        raise ValueError(f"{flag} {','.join(bad)} is unknown; use a comma list of {', '.join(allowed)}")
    return names


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m ftcbf_mj.experiments.liveness", description=__doc__.split("\n")[0])
    ap.add_argument("--seeds", default="0:20", help="A:B (half-open range) or a comma list")
    ap.add_argument("--engine", default="mujoco", choices=ENGINES)
    ap.add_argument("--json", default=None, help="append every seed's row as JSON lines to this file")
    ap.add_argument("--jobs", type=int, default=1, help="processes (default 1; rows are printed as they finish)")
    ap.add_argument("--family", default=None, help=f"only these families (comma list of {', '.join(FAMILIES)})")
    ap.add_argument("--fleet", default=None, help=f"only these fleets (comma list of {', '.join(FLEETS)})")
    ap.add_argument("--headings", default="goal", choices=HEADINGS,
                    help="start headings: facing the goal (default) or drawn at random from the seed")
    ap.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                    help="override a key of every seed's scene, e.g. controller.yield_margin=0.4 (repeatable)")
    a = ap.parse_args(argv)
    try:
        seeds = parse_seeds(a.seeds)
    except ValueError:
        ap.exit(2, f"error: --seeds {a.seeds!r} is not A:B or a comma list of integers\n")
    try:
        families, fleets = _names(a.family, FAMILIES, "--family"), _names(a.fleet, FLEETS, "--fleet")
    except ValueError as e:
        ap.exit(2, f"error: {e}\n")

    def wanted(seed: int) -> bool:
        family, fleet = family_and_fleet(seed)
        return family in families and fleet in fleets

    drawn, seeds = seeds, [s for s in seeds if wanted(s)]
    if not seeds:
        first = next((s for s in range(drawn[-1] + 1 if drawn else 0, 10 ** 6) if wanted(s)), None)
        ap.exit(2, f"error: no seed of --seeds {a.seeds} draws that --family / --fleet (the filter picks among the "
                   f"seeds given, it draws no others); the next one is seed {first}\n")
    if a.overrides:  # fail on a bad key before any run, in one line (scene_for_seed builds the scene)
        try:
            scene_for_seed(seeds[0], engine=a.engine, overrides=a.overrides, headings=a.headings)
        except (SceneError, ValueError) as e:
            ap.exit(2, f"error: {e}\n")
    tasks = [(s, a.engine, a.overrides or None, a.headings) for s in seeds]
    rows = []
    if a.jobs > 1:
        pool = mp.get_context("spawn").Pool(min(a.jobs, os.cpu_count() or 1))
        results = pool.imap_unordered(_work, tasks)
    else:
        pool, results = None, map(_work, tasks)
    for r in results:
        seed = r["seed"]
        rows.append(r)
        if a.json:
            with open(a.json, "a") as fh:
                fh.write(json.dumps(r) + "\n")
        print(f"seed {seed:5d} {r['family']:12s} {r['fleet']:9s} n={r['n_agents']:3d} by T {r['arrived_by_T']:3d}"
              f"/{r['n_agents']:<3d} max arrival/t_min {r['max_ratio']:.2f} min pair "
              f"{'-' if r['min_pair_distance_m'] is None else format(r['min_pair_distance_m'], '.3f')} "
              f"stalled at end {r['stalled_at_end']} wall {r['wall_s']:.1f} s", flush=True)
    if pool is not None:
        pool.close()
        pool.join()
    rows.sort(key=lambda r: r["seed"])
    print(json.dumps(figures(rows) | {"environment": environment()}, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
