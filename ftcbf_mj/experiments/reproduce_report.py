"""The numbers of ``ftcbf-mj reproduce``: ``report.json`` from the runs, and the paper-vs-ours table.

:func:`build_report` reduces the runs of every series (``data[series][sweep]``, as
:mod:`.reproduce` loads them) to per-figure statistics; :func:`report_markdown` renders the
table, one column per series and one row per figure, each row naming the paper's claim it
supports (or not).  Path length is reported two ways: raw (every control step) and resampled
every 100 ms (summary field ``total_path_length_coarse_m``), beside the straight-line total and
the fraction of agent-steps whose command reverses direction, so chatter and detour are told
apart.  The fixed time is reported two ways too: the after-the-fact consistency check
(``fixed_time_consistency``: arrival <= t_0 + T) and Theorem 2 (iii)'s own condition
(``theorem2_iii``: delta_1 <= 0 on [0, T]), with the radius r* within which delta_1 <= 0 can hold.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np


def _stats(xs) -> dict:
    a = np.asarray([x for x in xs if x is not None], dtype=float)
    if a.size == 0:
        return {"mean": None, "min": None, "max": None, "n": 0}
    return {"mean": float(a.mean()), "min": float(a.min()), "max": float(a.max()), "std": float(a.std()),
            "n": int(a.size)}


def _by(runs: list[dict], key: str | tuple[str, ...]) -> dict:
    keys = (key,) if isinstance(key, str) else key
    groups: dict = {}
    for r in runs:
        k = r["values"][keys[0]] if len(keys) == 1 else tuple(r["values"][x] for x in keys)
        groups.setdefault(k, []).append(r)
    return groups


def last_arrival(s: dict) -> float | None:
    """The last agent's arrival time of a summary, or None if one did not arrive."""
    a = s["arrival_time_s"]
    return None if any(x is None for x in a) else max(a)


def _motion(v: list[dict]) -> dict:
    """Path length (raw, resampled, straight line), reversals and safety of a group of runs."""
    s = [r["summary"] for r in v]
    ds = s[0]["safety_distance_m"]
    return {
        "path_length_m": _stats([x["total_path_length_m"] for x in s]),
        "path_length_coarse_m": _stats([x["total_path_length_coarse_m"] for x in s]),
        "straight_line_length_m": _stats([x["straight_line_length_m"] for x in s]),
        "command_reversal_fraction": _stats([x["command_reversal_fraction"] for x in s]),
        "min_pair_distance_m": _stats([x["min_pair_distance_m"] for x in s]),
        "min_pair_distance_uncovered_m": _stats([x["min_pair_distance_uncovered_m"] for x in s]),
        "below_ds": sum((x["min_pair_distance_m"] or math.inf) < ds for x in s),
        "collisions": sum(x["collisions"] for x in s),
        "runs_with_collisions": sum(x["collisions"] > 0 for x in s),
        "not_arrived": sum(x["goals_reached"] < x["n_agents"] for x in s),
        "qp_failures": sum(x["qp_failures"] for x in s),
        "last_arrival_s": _stats([last_arrival(x) for x in s]),
        "runs": len(s),
    }


def _series(parts: dict) -> dict:
    """Every statistic of one series (preset x configuration)."""
    base = parts["base"][0]["summary"]
    allruns = [r for name in ("base", "noncooperative", "eps", "fixed_time") for r in parts[name]]
    ds = base["safety_distance_m"]
    nc = _by(parts["noncooperative"], "fleet.noncooperative")
    thm = base["theorem2_iii"]
    eng: dict[str, Any] = {
        "base": {
            "min_pair_distance_m": base["min_pair_distance_m"],
            "collisions": base["collisions"],
            "max_input_norm": base["max_input_norm"],
            "input_limit_violations": base["input_limit_violations"],
            "max_wheel_speed_rad_s": base["max_wheel_speed_rad_s"],
            "last_arrival_s": last_arrival(base),
            "goals_reached": base["goals_reached"],
            "n_agents": base["n_agents"],
            "fixed_time_s": base["fixed_time_s"],
            "total_path_length_m": base["total_path_length_m"],
            "total_path_length_coarse_m": base["total_path_length_coarse_m"],
            "straight_line_length_m": base["straight_line_length_m"],
            "command_reversal_fraction": base["command_reversal_fraction"],
            "consistency_holds": base["fixed_time_consistent_agents"],
            "t0_s": _stats([c["t0_s"] for c in base["fixed_time_consistency"]]),
            "theorem2_iii_held": base["theorem2_iii_held_agents"],
            "r_star_m": _stats([c["r_star_m"] for c in thm]),
            "start_distance_m": _stats([c["start_distance_m"] for c in thm]),
            "distance_when_delta1_nonpositive_m": _stats([c["distance_at_that_time_m"] for c in thm]),
            "qp_failures": base["qp_failures"],
            "safe_set_violations": base["safe_set_violations"],
            "tracking_error_max": base["tracking_error_max"],
            "tracking_error_p99": base["tracking_error_p99"],
        },
        "all_runs": {
            "count": len(allruns),
            "min_pair_distance_m": min(r["summary"]["min_pair_distance_m"] for r in allruns),
            "below_ds": sum(r["summary"]["min_pair_distance_m"] < ds for r in allruns),
            "collisions": sum(r["summary"]["collisions"] for r in allruns),
            "runs_with_collisions": sum(r["summary"]["collisions"] > 0 for r in allruns),
            "input_limit_violations": sum(r["summary"]["input_limit_violations"] for r in allruns),
            "qp_failures": sum(r["summary"]["qp_failures"] for r in allruns),
            "not_arrived": sum(r["summary"]["goals_reached"] < r["summary"]["n_agents"] for r in allruns),
            "safe_set_violations": sum(r["summary"]["safe_set_violations"] for r in allruns),
            "runs_with_safe_set_violations": sum(r["summary"]["safe_set_violations"] > 0 for r in allruns),
            # the fixed_time sweep tries T below what the input bound allows: counted apart
            "arrived_after_T": sum(r["summary"]["arrived_before_fixed_time"] < r["summary"]["n_agents"]
                                   for r in allruns if r not in parts["fixed_time"]),
            "consistency_failed": sum(r["summary"]["fixed_time_consistent_agents"] < r["summary"]["n_agents"]
                                      for r in allruns),
            "agents": sum(r["summary"]["n_agents"] for r in allruns),
            "theorem2_iii_held_agents": sum(r["summary"]["theorem2_iii_held_agents"] for r in allruns),
            "latest_arrival_s": max((last_arrival(r["summary"]) or math.inf)
                                    for r in allruns if r not in parts["fixed_time"]),
        },
        "fig4": {str(k): {**_motion(v),
                          "qp_rows_mean": _stats([r["summary"]["qp_rows_mean"] for r in v]),
                          "qp_pair_rows_mean": _stats([r["summary"]["qp_pair_rows_mean"] for r in v]),
                          "neighbors_mean": _stats([r["summary"]["neighbors_mean"] for r in v]),
                          "qp_solve_us_mean": _stats([r["summary"]["qp_solve_us_mean"] for r in v]),
                          "pair_rows_saved_fraction": _stats([r["summary"]["pair_rows_saved_fraction"] for r in v])}
                 for k, v in sorted(nc.items())},
        "fig4_all": _motion(parts["noncooperative"]),
        "fig5": {str(r["values"]["controller.measurement_error"]): {
            "min_pair_distance_m": r["summary"]["min_pair_distance_m"],
            "collisions": r["summary"]["collisions"],
            "last_arrival_s": last_arrival(r["summary"]),
            "total_path_length_m": r["summary"]["total_path_length_m"]} for r in parts["eps"]},
        "fixed_time": {str(r["values"]["controller.fixed_time"]): {
            "last_arrival_s": last_arrival(r["summary"]),
            "arrived_before_T": r["summary"]["arrived_before_fixed_time"],
            "consistency_holds": r["summary"]["fixed_time_consistent_agents"],
            "theorem2_iii_held": r["summary"]["theorem2_iii_held_agents"],
            "min_pair_distance_m": r["summary"]["min_pair_distance_m"]} for r in parts["fixed_time"]},
    }
    for extra, key in (("uncontrolled", "fleet.uncontrolled"), ("plain_policy", "fleet.noncooperative")):
        if extra in parts:
            eng[extra] = {str(k): _motion(v) for k, v in sorted(_by(parts[extra], key).items())}
    with_ = {name.removeprefix("paper_with_"): _motion(v) for name, v in parts.items() if name.startswith("paper_with_")}
    if with_:
        base0 = [r for r in parts["noncooperative"] if r["values"]["fleet.noncooperative"] == 0]
        eng["paper_with"] = {"(none: the paper preset)": _motion(base0), **with_}
    if "additions" in parts:
        g = _by(parts["additions"], ("controller.velocity_filter", "controller.weight_smoothing"))
        eng["additions"] = {f"velocity_filter={f:g},weight_smoothing={w:g}": _motion(v) for (f, w), v in sorted(g.items())}
    return eng


def build_report(data: dict, meta: dict[str, tuple[str, str]], p: dict, timing: dict, counts: dict,
                 quick: bool) -> dict:
    """report.json: the plan, the run counts and wall times, and every series' statistics.

    ``meta[series] = (preset, configuration)``.
    """
    rep: dict[str, Any] = {"quick": quick, "plan": p, "runs": counts, "wall_time_s": timing, "series": {},
                           "series_meta": {s: {"preset": pr, "configuration": c} for s, (pr, c) in meta.items()}}
    for s, parts in data.items():
        rep["series"][s] = _series(parts)
    rep["wall_time_mujoco_s"] = sum(sum(timing[s].values()) for s in data if meta[s][1] != "ideal")
    rep["wall_time_ideal_s"] = sum(sum(timing[s].values()) for s in data if meta[s][1] == "ideal")
    return rep


def _fmt(x, spec=".2f", unit="") -> str:
    return "n/a" if x is None or (isinstance(x, float) and not math.isfinite(x)) else f"{x:{spec}}{unit}"


def _range(st: dict, spec=".1f", unit="") -> str:
    """'mean (min-max)' of a _stats dict."""
    if not st or st.get("mean") is None:
        return "n/a"
    if st["n"] == 1 or st["min"] == st["max"]:
        return _fmt(st["mean"], spec, unit)
    return f"{_fmt(st['mean'], spec)} ({_fmt(st['min'], spec)}-{_fmt(st['max'], spec)}){unit}"


CONFIGURATION_SHORT = {"ideal": "ideal", "mujoco": "MuJoCo", "diffdrive": "diff-drive"}


def report_markdown(rep: dict) -> str:
    """The paper-vs-ours table (numbers only; the explanations live in docs/reproduction.md)."""
    ss = list(rep["series"])
    meta = rep["series_meta"]
    head = ("| figure: quantity | paper (the claim) | "
            + " | ".join(f"{meta[s]['preset']}: {CONFIGURATION_SHORT[meta[s]['configuration']]}" for s in ss) + " |")
    lines = [head, "|" + "---|" * (2 + len(ss))]

    def row(name, paper, f):
        lines.append(f"| {name} | {paper} | " + " | ".join(f(rep["series"][s]) for s in ss) + " |")

    row("Fig. 3: min inter-agent distance, Fig. 1 run (d_s = 0.5 m)", "> d_s (Thm. 2 (ii): safety)",
        lambda g: _fmt(g["base"]["min_pair_distance_m"], ".3f", " m") + f", {g['base']['collisions']} collisions")
    row("Fig. 2: max input norm (holonomic bound 10 sqrt 2 = 14.1 m/s; diff-drive: wheel limits)",
        "<= bound (u in U, (11b))",
        lambda g: _fmt(g["base"]["max_input_norm"], ".2f", " m/s") + f", {g['base']['input_limit_violations']} over")
    row("Fig. 3: last arrival, Fig. 1 run (T = 5 s; diff-drive T = 30 s)", "about 3.5 s, before T (Problem 1)",
        lambda g: _fmt(g["base"]["last_arrival_s"], ".2f", " s") + f" ({g['base']['goals_reached']}/"
        f"{g['base']['n_agents']})")
    row("Thm. 2 (iii)'s condition, delta_1 <= 0 on [0, T], Fig. 1 run", "sufficient for arrival by T",
        lambda g: f"held for {g['base']['theorem2_iii_held']}/{g['base']['n_agents']}: start "
        f"{_range(g['base']['start_distance_m'])} m from the goal, r* {_range(g['base']['r_star_m'])} m")
    row("time and distance from which delta_1 <= 0 held, Fig. 1 run", "-",
        lambda g: f"t = {_fmt(g['base']['t0_s']['min'])}-{_fmt(g['base']['t0_s']['max'])} s, at "
        f"{_fmt(g['base']['distance_when_delta1_nonpositive_m']['min'], '.1f')}-"
        f"{_fmt(g['base']['distance_when_delta1_nonpositive_m']['max'], '.1f')} m")
    row("fixed-time consistency (arrival <= t_0 + T, after the fact; not Thm. 2)", "-",
        lambda g: f"{g['base']['consistency_holds']}/{g['base']['n_agents']} agents")
    top = max(int(k) for k in rep["series"][ss[0]]["fig4"])
    for k, paper in (("0", "about 360 m"), (str(top), "about 480 m, saturating")):
        row(f"Fig. 4: total path length, N_nc = {k}: raw / resampled every 100 ms", paper,
            lambda g, k=k: f"{_range(g['fig4'][k]['path_length_m'])} / {_range(g['fig4'][k]['path_length_coarse_m'])} m")
    row("Fig. 4: straight-line total (start to goal disc)", "-",
        lambda g: _range(g["fig4"]["0"]["straight_line_length_m"], ".1f", " m"))
    row("Fig. 4: agent-steps whose command reverses (before arrival), all N_nc", "-",
        lambda g: _range({k: (100 * v if isinstance(v, float) else v)
                          for k, v in g["fig4_all"]["command_reversal_fraction"].items()}, ".1f", " %"))
    row("Fig. 4 runs: below d_s / with collisions", "none (Thm. 2 (ii))",
        lambda g: f"{g['fig4_all']['below_ds']} / {g['fig4_all']['runs_with_collisions']} of {g['fig4_all']['runs']}, "
        f"lowest {_fmt(g['fig4_all']['min_pair_distance_m']['min'], '.3f', ' m')}")
    row("Fig. 5: min distance over every eps in [0.05, 0.5]", "> d_s (Lemma 5, Thm. 2 (ii))",
        lambda g: _fmt(min(v["min_pair_distance_m"] for v in g["fig5"].values()), ".3f", " m")
        + f", {sum(v['collisions'] for v in g['fig5'].values())} collisions")
    row("all runs: below d_s / with collisions / input violations / safe-set exits", "none",
        lambda g: f"{g['all_runs']['below_ds']} / {g['all_runs']['runs_with_collisions']} / "
        f"{g['all_runs']['input_limit_violations']} / {g['all_runs']['runs_with_safe_set_violations']} of "
        f"{g['all_runs']['count']}")
    row("all runs but arrival-vs-T: an agent after T / consistency failed", "none",
        lambda g: f"{g['all_runs']['arrived_after_T']} / {g['all_runs']['consistency_failed']} "
        f"(latest {_fmt(g['all_runs']['latest_arrival_s'], '.2f', ' s')})")
    row("all runs: agents for which Thm. 2 (iii)'s condition held", "-",
        lambda g: f"{g['all_runs']['theorem2_iii_held_agents']} of {g['all_runs']['agents']}")
    row(f"Remark 1: pair rows per agent-step, N_nc = 0 -> {top}", "fewer with cooperative neighbours dropped",
        lambda g: f"{_fmt(g['fig4']['0']['qp_pair_rows_mean']['mean'], '.3f')} -> "
        f"{_fmt(g['fig4'][str(top)]['qp_pair_rows_mean']['mean'], '.3f')}")
    row(f"Remark 1: neighbour rows dropped, N_nc = 0 -> {top}", "-",
        lambda g: f"{_fmt(100 * (g['fig4']['0']['pair_rows_saved_fraction']['mean'] or 0.0), '.1f')} % -> "
        f"{_fmt(100 * (g['fig4'][str(top)]['pair_rows_saved_fraction']['mean'] or 0.0), '.1f')} %")
    row("QP fallbacks, all runs", "-", lambda g: f"{g['all_runs']['qp_failures']}")
    for s in ss:
        for name, title in (("additions", "default preset, the velocity filter and the smoothing cost on and off"),
                            ("paper_with", "paper preset with one addition back on")):
            if name in rep["series"][s]:
                lines += ["", f"{title} ({meta[s]['configuration']} engine, N_nc = 0, "
                              f"{next(iter(rep['series'][s][name].values()))['runs']} seeds):", "",
                          "| variant | lowest min distance | runs below d_s / with collisions | path raw / 100 ms "
                          "| reversals |", "|---|---|---|---|---|"]
                for k, m in rep["series"][s][name].items():
                    lines.append(f"| {k} | {_fmt(m['min_pair_distance_m']['min'], '.3f', ' m')} | {m['below_ds']} / "
                                 f"{m['runs_with_collisions']} of {m['runs']} | {_range(m['path_length_m'])} / "
                                 f"{_range(m['path_length_coarse_m'])} m | "
                                 f"{_fmt(100 * (m['command_reversal_fraction']['mean'] or 0.0), '.1f')} % |")
    lines.append("")
    lines.append(f"Wall time of the runs: ideal {rep['wall_time_ideal_s']:.0f} s, MuJoCo {rep['wall_time_mujoco_s']:.0f} s "
                 f"({'quick' if rep['quick'] else 'full'} plan; a resumed sweep counts the time it ran).")
    return "\n".join(lines)
