"""``ftcbf-mj reproduce``: the paper's Section V (Figs. 1-5) from fresh runs, plus Remark 1 and arrival vs T.

Every figure comes from sweeps run through :mod:`ftcbf_mj.experiments.sweep` (one process
pool for all of them), one set per reproduction configuration (:data:`CONFIGURATIONS`; the
``--engines`` flag and the report's ``engines`` table name them):

* ``ideal``: exact single integrators on the ideal engine (the paper's setting);
* ``mujoco``: holonomic MuJoCo robots (mass, velocity actuators, contacts);
* ``diffdrive``: differential-drive MuJoCo robots, if ``scenes/paper_antipodal_diffdrive.toml``
  exists (near-identity point, wheel-speed limits in the QP).

Sweeps per configuration (``OUT/<configuration>/<part>/`` are ordinary, resumable sweep folders):
``base`` (Figs. 1-3), ``noncooperative`` (Fig. 4 and Remark 1: ``fleet.noncooperative``
= N_nc, several seeds), ``eps`` (Fig. 5), ``fixed_time`` (arrival vs T). On the ideal
configuration two more sweeps test the other readings of Fig. 4 (``fleet.uncontrolled``:
agents that ignore the others; the paper's plain dropping test). Figures go to
``OUT/figures/``, the numbers to ``OUT/report.json`` and ``OUT/report.md``.
"""

from __future__ import annotations

import json
import math
import os
import time
from pathlib import Path
from typing import Any, Callable, Sequence

import numpy as np

from ..api import check_out_dir
from ..catalog import scenes_dir as shipped_scenes_dir
from ..errors import SceneError, UsageError
from ..scene import Scene, load_scene
from . import plots
from .sweep import LocalPool, Sweep, SweepOutcome, load_sweep, run_sweep

# The reproduction configurations: which physics and robots the paper's sweeps run on (not
# options.ENGINES: "diffdrive" is the MuJoCo engine with differential-drive robots).
CONFIGURATIONS = ("ideal", "mujoco", "diffdrive")
CONFIGURATION_LABEL = {"ideal": "ideal engine", "mujoco": "MuJoCo holonomic", "diffdrive": "MuJoCo diff-drive"}
CONFIGURATION_COLOR = {"ideal": "tab:blue", "mujoco": "tab:orange", "diffdrive": "tab:green"}
SCENE_OF = {"ideal": "paper_antipodal.toml", "mujoco": "paper_antipodal.toml",
            "diffdrive": "paper_antipodal_diffdrive.toml"}
ENGINE_OF = {"ideal": "ideal", "mujoco": "mujoco", "diffdrive": "mujoco"}  # the physics engine of each
SHOWN_SAFE_SETS = (0, 3, 7, 9)  # the paper's Fig. 1 shows agents 1, 4, 8 and 10


def scenes_dir() -> Path:
    """Where the paper scenes are: ``$FTCBF_MJ_SCENES``, else the shipped scenes (:func:`ftcbf_mj.catalog.scenes_dir`)."""
    env = os.environ.get("FTCBF_MJ_SCENES")
    path = Path(env).expanduser() if env else shipped_scenes_dir()
    if not (path / "paper_antipodal.toml").is_file():
        raise SceneError("reproduce", "scenes", f"paper_antipodal.toml not found in {path} "
                                                "(set FTCBF_MJ_SCENES to the scenes folder)")
    return path


def plan(quick: bool) -> dict:
    """The grids: full (the docs' figures) or quick (a smoke test)."""
    if quick:
        return {"seeds": [1, 2], "n_nc": [0, 5, 10], "eps": [0.05, 0.2, 0.5], "T": [2.0, 5.0],
                "evidence_seeds": [1]}
    return {"seeds": [1, 2, 3, 4, 5], "n_nc": list(range(11)),
            "eps": [0.05, 0.1, 0.15, 0.2, 0.25, 0.3, 0.35, 0.4, 0.45, 0.5],
            "T": [1.0, 1.5, 2.0, 3.0, 5.0, 8.0], "evidence_seeds": [1, 2, 3]}


def diffdrive_plan(p: dict, quick: bool) -> dict:
    """The lighter grid of the diff-drive configuration, whose runs last 35 s (T = 30 s, 2 m/s robots).

    Its cost is in docs/design-notes/experiments.md."""
    if quick:
        return {**p, "seeds": [1], "n_nc": [0, 10], "eps": [0.05, 0.5], "T": [20.0, 30.0]}
    return {**p, "seeds": [1, 2], "n_nc": [0, 5, 10], "eps": [0.05, 0.2, 0.35, 0.5],
            "T": [15.0, 20.0, 30.0]}


def _sweeps(engine: str, p: dict) -> dict[str, dict]:
    """The sweeps (as sweep dicts) of one configuration."""
    scene = SCENE_OF[engine]
    eng = ENGINE_OF[engine]
    if engine == "diffdrive":
        p = diffdrive_plan(p, len(p["seeds"]) < 3)
    out = {
        "base": {"scene": scene, "seeds": [1], "set": {"engine": eng}},
        "noncooperative": {"scene": scene, "seeds": p["seeds"], "set": {"engine": eng},
                           "grid": {"fleet.noncooperative": p["n_nc"]}},
        "eps": {"scene": scene, "seeds": [1], "set": {"engine": eng},
                "grid": {"controller.measurement_error": p["eps"]}},
        "fixed_time": {"scene": scene, "seeds": [1], "set": {"engine": eng, "duration": max(p["T"]) + 2.0},
                       "grid": {"controller.fixed_time": p["T"]}},
    }
    if engine == "ideal":
        out["uncontrolled"] = {"scene": scene, "seeds": p["evidence_seeds"], "set": {"engine": eng},
                               "grid": {"fleet.uncontrolled": p["n_nc"]}}
        out["plain_policy"] = {"scene": scene, "seeds": p["evidence_seeds"],
                               "set": {"engine": eng, "controller.neighbor_policy": "noncooperative_plain"},
                               "grid": {"fleet.noncooperative": p["n_nc"]}}
    return out


def _load_runs(out: Path, sweep: Sweep) -> list[dict]:
    """Every run of a finished sweep: its values, seed, summary and trajectory."""
    runs = []
    for spec in sweep.runs:
        d = out / "runs" / spec.run_id
        summary = json.loads((d / "summary.json").read_text())
        with np.load(d / "trajectory.npz") as z:
            traj = {k: z[k] for k in ("t", "position", "command", "min_distance", "n_rows", "n_pair_rows",
                                      "n_neighbors", "solve_time_us", "goal", "start", "wheel_speed")}
        runs.append({"values": spec.values, "seed": spec.seed, "summary": summary, "traj": traj, "dir": d})
    return runs


def reproduce(
    out_dir: str | Path,
    *,
    quick: bool = False,
    workers: int | None = None,
    engines: str | Sequence[str] | None = None,
    progress: bool = True,
    should_stop: Callable[[], bool] | None = None,
    log: Callable[[str], None] = print,
    before_runs: Callable[[], None] | None = None,
) -> dict:
    """Run (or resume) every sweep, then draw the figures and write the report.

    ``engines``: the configurations to run (names of :data:`CONFIGURATIONS`, as a sequence or a
    comma list; default: every one whose scene is there).  Returns the report (``{"interrupted":
    True}`` if ``should_stop`` ended it; the finished runs are kept for a resume).  Every input and
    ``out_dir`` are checked before anything is written; ``before_runs`` is then called once.
    """
    out = Path(out_dir)
    sdir = scenes_dir()
    available = [e for e in CONFIGURATIONS if (sdir / SCENE_OF[e]).is_file()]
    if engines:
        names = engines.split(",") if isinstance(engines, str) else engines
        wanted = [e.strip() for e in names if e.strip()]
        for e in wanted:
            if e not in CONFIGURATIONS:
                raise UsageError("--engines", f"{e}: unknown engine (known: {', '.join(CONFIGURATIONS)})")
            if e not in available:
                raise UsageError("--engines", f"{e}: needs scenes/{SCENE_OF[e]}, which is not there")
        chosen = wanted
    else:
        chosen = available
    p = plan(quick)
    # validate every sweep before the first run starts
    sweeps = {e: {name: load_sweep(spec, base_dir=sdir) for name, spec in _sweeps(e, p).items()} for e in chosen}
    check_out_dir(out)
    if workers is not None and (isinstance(workers, bool) or not isinstance(workers, int) or workers < 1):
        raise UsageError("--workers", f"must be an integer >= 1, got {workers!r}")
    if before_runs is not None:
        before_runs()
    out.mkdir(parents=True, exist_ok=True)
    t_start = time.monotonic()
    timing: dict[str, dict[str, float]] = {}
    counts: dict[str, int] = {}
    with LocalPool(workers) as pool:  # one pool for every sweep: workers start once
        for e in chosen:
            timing[e] = {}
            for name, sw in sweeps[e].items():
                log(f"reproduce: {CONFIGURATION_LABEL[e]}: {name} ({len(sw.runs)} runs)")
                res = run_sweep(sw, out / e / name, progress=progress, should_stop=should_stop, pool=pool)
                timing[e][name] = _accumulate_time(out / e / name, res)
                counts[f"{e}/{name}"] = len(sw.runs)
                if res.interrupted:
                    return {"interrupted": True}
                if res.failed:
                    raise SceneError("reproduce", f"{e}/{name}", f"{res.failed} run(s) failed: see {res.csv_path}")
    data = {e: {name: _load_runs(out / e / name, sw) for name, sw in sweeps[e].items()} for e in chosen}
    fig_dir = out / "figures"
    fig_dir.mkdir(exist_ok=True)
    scenes = {e: _base_scene(sdir / SCENE_OF[e], data[e]["base"][0]) for e in chosen}
    figures = plots.draw_all(fig_dir, data, scenes, CONFIGURATION_LABEL, CONFIGURATION_COLOR, SHOWN_SAFE_SETS)
    report = _report(data, p, timing, counts, quick)
    report["wall_time_total_s"] = time.monotonic() - t_start
    report["figures"] = [str(f.relative_to(out)) for f in figures]
    (out / "report.json").write_text(json.dumps(report, indent=2) + "\n")
    (out / "report.md").write_text(report_markdown(report) + "\n")
    log(report_markdown(report))
    log(f"reproduce: figures in {fig_dir}, numbers in {out / 'report.json'}")
    return report


def _accumulate_time(folder: Path, res: SweepOutcome) -> float:
    """Wall time spent running this sweep, summed over invocations (a resume adds only what it ran)."""
    f = folder / "run_time.json"
    try:
        prev = json.loads(f.read_text()) if f.is_file() else {}
    except ValueError:
        prev = {}
    if res.skipped == 0:
        prev = {}
    total = float(prev.get("wall_time_s", 0.0)) + (res.wall_time_s if res.ran else 0.0)
    f.write_text(json.dumps({"wall_time_s": total, "runs": res.planned}) + "\n")
    return total


def _base_scene(path: Path, run: dict) -> Scene:
    return load_scene(path, {**{"engine": "ideal"}, "seed": run["seed"]})


# --------------------------------------------------------------------------------------
# numbers
# --------------------------------------------------------------------------------------


def _stats(xs) -> dict:
    a = np.asarray([x for x in xs if x is not None], dtype=float)
    if a.size == 0:
        return {"mean": None, "min": None, "max": None, "n": 0}
    return {"mean": float(a.mean()), "min": float(a.min()), "max": float(a.max()), "std": float(a.std()),
            "n": int(a.size)}


def _by(runs: list[dict], key: str) -> dict:
    groups: dict = {}
    for r in runs:
        groups.setdefault(r["values"][key], []).append(r)
    return groups


def last_arrival(s: dict) -> float | None:
    """The last agent's arrival time of a summary, or None if one did not arrive."""
    a = s["arrival_time_s"]
    return None if any(x is None for x in a) else max(a)


def _report(data: dict, p: dict, timing: dict, counts: dict, quick: bool) -> dict:
    rep: dict[str, Any] = {"quick": quick, "plan": p, "runs": counts, "wall_time_s": timing, "engines": {}}
    for e, parts in data.items():
        base = parts["base"][0]["summary"]
        allruns = [r for name in ("base", "noncooperative", "eps", "fixed_time") for r in parts[name]]
        ds = base["safety_distance_m"]
        nc = _by(parts["noncooperative"], "fleet.noncooperative")
        eng: dict[str, Any] = {
            "base": {
                "min_pair_distance_m": base["min_pair_distance_m"],
                "max_input_norm": base["max_input_norm"],
                "input_limit_violations": base["input_limit_violations"],
                "max_wheel_speed_rad_s": base["max_wheel_speed_rad_s"],
                "last_arrival_s": last_arrival(base),
                "goals_reached": base["goals_reached"],
                "n_agents": base["n_agents"],
                "total_path_length_m": base["total_path_length_m"],
                "certificate_holds": sum(bool(c["holds"]) for c in base["fixed_time_certificate"]),
                "t0_s": _stats([c["t0_s"] for c in base["fixed_time_certificate"]]),
                "qp_failures": base["qp_failures"],
                "collisions": base["collisions"],
                "tracking_error_max": base["tracking_error_max"],
            },
            "all_runs": {
                "count": len(allruns),
                "min_pair_distance_m": min(r["summary"]["min_pair_distance_m"] for r in allruns),
                "below_ds": sum(r["summary"]["min_pair_distance_m"] < ds for r in allruns),
                "collisions": sum(r["summary"]["collisions"] for r in allruns),
                "input_limit_violations": sum(r["summary"]["input_limit_violations"] for r in allruns),
                "qp_failures": sum(r["summary"]["qp_failures"] for r in allruns),
                "not_arrived": sum(r["summary"]["goals_reached"] < r["summary"]["n_agents"] for r in allruns),
                "safe_set_violations": sum(r["summary"]["safe_set_violations"] for r in allruns),
                # the fixed_time sweep tries T below what the input bound allows: counted apart
                "arrived_after_T": sum(r["summary"]["arrived_before_fixed_time"] < r["summary"]["n_agents"]
                                       for r in allruns if r not in parts["fixed_time"]),
                "certificate_failed": sum(not all(c["holds"] for c in r["summary"]["fixed_time_certificate"])
                                          for r in allruns),
                "latest_arrival_s": max((last_arrival(r["summary"]) or math.inf)
                                        for r in allruns if r not in parts["fixed_time"]),
            },
            "fig4": {str(k): {"path_length_m": _stats([r["summary"]["total_path_length_m"] for r in v]),
                              "min_pair_distance_m": min(r["summary"]["min_pair_distance_m"] for r in v),
                              "qp_rows_mean": _stats([r["summary"]["qp_rows_mean"] for r in v]),
                              "qp_pair_rows_mean": _stats([r["summary"]["qp_pair_rows_mean"] for r in v]),
                              "neighbors_mean": _stats([r["summary"]["neighbors_mean"] for r in v]),
                              "qp_solve_us_mean": _stats([r["summary"]["qp_solve_us_mean"] for r in v]),
                              "pair_rows_saved_fraction": _stats([r["summary"]["pair_rows_saved_fraction"]
                                                                  for r in v]),
                              "last_arrival_s": _stats([last_arrival(r["summary"]) for r in v])}
                     for k, v in sorted(nc.items())},
            "fig5": {str(r["values"]["controller.measurement_error"]): {
                "min_pair_distance_m": r["summary"]["min_pair_distance_m"],
                "last_arrival_s": last_arrival(r["summary"]),
                "total_path_length_m": r["summary"]["total_path_length_m"]} for r in parts["eps"]},
            "fixed_time": {str(r["values"]["controller.fixed_time"]): {
                "last_arrival_s": last_arrival(r["summary"]),
                "arrived_before_T": r["summary"]["arrived_before_fixed_time"],
                "certificate_holds": sum(bool(c["holds"]) for c in r["summary"]["fixed_time_certificate"]),
                "min_pair_distance_m": r["summary"]["min_pair_distance_m"]} for r in parts["fixed_time"]},
        }
        for extra, key in (("uncontrolled", "fleet.uncontrolled"), ("plain_policy", "fleet.noncooperative")):
            if extra in parts:
                g = _by(parts[extra], key)
                eng[extra] = {str(k): {"path_length_m": _stats([r["summary"]["total_path_length_m"] for r in v]),
                                       "min_pair_distance_m": _stats([r["summary"]["min_pair_distance_m"] for r in v]),
                                       "min_pair_distance_uncovered_m": _stats(
                                           [r["summary"]["min_pair_distance_uncovered_m"] for r in v]),
                                       "collisions": sum(r["summary"]["collisions"] for r in v),
                                       "not_arrived": sum(r["summary"]["goals_reached"] < r["summary"]["n_agents"]
                                                          for r in v)}
                              for k, v in sorted(g.items())}
        rep["engines"][e] = eng
    mj = [e for e in data if e != "ideal"]
    rep["wall_time_mujoco_s"] = sum(sum(timing[e].values()) for e in mj)
    rep["wall_time_ideal_s"] = sum(timing["ideal"].values()) if "ideal" in timing else 0.0
    return rep


def _fmt(x, spec=".2f", unit="") -> str:
    return "n/a" if x is None else f"{x:{spec}}{unit}"


def report_markdown(rep: dict) -> str:
    """The paper-vs-ours table (numbers only; the explanations live in docs/reproduction.md)."""
    es = list(rep["engines"])
    head = "| quantity | paper | " + " | ".join(CONFIGURATION_LABEL[e] for e in es) + " |"
    lines = [head, "|" + "---|" * (2 + len(es))]

    def row(name, paper, f):
        lines.append(f"| {name} | {paper} | " + " | ".join(f(rep["engines"][e]) for e in es) + " |")

    row("min inter-agent distance, Fig. 1 run (d_s = 0.5 m)", "> 0.5 m (Fig. 3)",
        lambda g: _fmt(g["base"]["min_pair_distance_m"], ".3f", " m"))
    row("max input norm (holonomic bound 10 sqrt 2 = 14.1 m/s; diff-drive: wheel limits)", "<= bound (Fig. 2)",
        lambda g: _fmt(g["base"]["max_input_norm"], ".2f", " m/s")
        + f", {g['base']['input_limit_violations']} violations")
    row("last arrival, Fig. 1 run (T = 5 s; diff-drive T = 30 s)", "about 3.5 s (Fig. 3)",
        lambda g: _fmt(g["base"]["last_arrival_s"], ".2f", " s") + f" ({g['base']['goals_reached']}/"
        f"{g['base']['n_agents']})")
    row("fixed-time certificate (arrival <= t_0 + T)", "delta_1 <= 0 on [0, T] (Thm. 2)",
        lambda g: f"{g['base']['certificate_holds']}/{g['base']['n_agents']} agents, t_0 "
        f"{_fmt(g['base']['t0_s']['min'], '.2f')}-{_fmt(g['base']['t0_s']['max'], '.2f')} s")
    row("total path length, N_nc = 0", "about 360 m (Fig. 4)",
        lambda g: _fmt(g["fig4"].get("0", {}).get("path_length_m", {}).get("mean"), ".1f", " m"))
    top = max(int(k) for k in rep["engines"][es[0]]["fig4"])
    row(f"total path length, N_nc = {top}", "about 480 m, saturating (Fig. 4)",
        lambda g: _fmt(g["fig4"][str(top)]["path_length_m"]["mean"], ".1f", " m"))
    row("min distance over every eps in [0.05, 0.5] (Fig. 5)", "> 0.5 m",
        lambda g: _fmt(min(v["min_pair_distance_m"] for v in g["fig5"].values()), ".3f", " m"))
    row("runs with min distance < d_s / collisions / input violations", "none",
        lambda g: f"{g['all_runs']['below_ds']} / {g['all_runs']['collisions']} / "
        f"{g['all_runs']['input_limit_violations']} of {g['all_runs']['count']}")
    row("runs with an agent arriving after T / certificate failed", "none",
        lambda g: f"{g['all_runs']['arrived_after_T']} / {g['all_runs']['certificate_failed']} of "
        f"{g['all_runs']['count']} (latest {_fmt(g['all_runs']['latest_arrival_s'], '.2f', ' s')})")
    row(f"QP rows per agent, N_nc = 0 -> {top} (Remark 1)", "fewer with cooperative neighbours dropped",
        lambda g: f"{_fmt(g['fig4']['0']['qp_rows_mean']['mean'])} -> "
        f"{_fmt(g['fig4'][str(top)]['qp_rows_mean']['mean'])}")
    row(f"neighbour rows dropped, N_nc = 0 -> {top}", "-",
        lambda g: f"{_fmt(100 * g['fig4']['0']['pair_rows_saved_fraction']['mean'], '.1f')} % -> "
        f"{_fmt(100 * (g['fig4'][str(top)]['pair_rows_saved_fraction']['mean'] or 0.0), '.1f')} %")
    row(f"pair rows per agent, N_nc = 0 -> {top}", "-",
        lambda g: f"{_fmt(g['fig4']['0']['qp_pair_rows_mean']['mean'], '.3f')} -> "
        f"{_fmt(g['fig4'][str(top)]['qp_pair_rows_mean']['mean'], '.3f')}")
    row(f"QP solve time per agent, N_nc = 0 -> {top}", "-",
        lambda g: f"{_fmt(g['fig4']['0']['qp_solve_us_mean']['mean'], '.0f')} -> "
        f"{_fmt(g['fig4'][str(top)]['qp_solve_us_mean']['mean'], '.0f')} us")
    lines.append("")
    lines.append(f"Wall time of the runs: ideal {rep['wall_time_ideal_s']:.0f} s, MuJoCo {rep['wall_time_mujoco_s']:.0f} s "
                 f"({'quick' if rep['quick'] else 'full'} plan; a resumed sweep counts the time it ran).")
    return "\n".join(lines)
