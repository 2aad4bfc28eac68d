"""summary.json, trajectory.npz and the numbers in them, computed from a run's plain arrays.

``summary.json`` is written last and atomically (temporary file, then rename): a
folder with a summary is a finished (or cleanly interrupted) run; one without is not.
"""

from __future__ import annotations

import json
import math
import os
from pathlib import Path

import numpy as np

from .control import sets
from .control.solvers.problem import STATUS_FALLBACK_INFEASIBLE, STATUS_FALLBACK_SOLVER, STATUS_SOLVED
from .metrics import clf_reach_radius, fixed_time_consistency, path_lengths, reversal_fraction, theorem2_iii
from .obstacles import Obstacle
from .options import ROBOT_KINDS
from .robots import DIFFDRIVE, speed_toward
from .steps import EVENT_KINDS, on_final_leg, step_array_names
from .trace import RunData

INPUT_TOL = 1e-6  # m/s or rad/s of slack in the input-limit check (solver tolerance)
COARSE_PATH_INTERVAL_S = 0.1  # s: the resampling interval of total_path_length_coarse_m


def _f(x) -> float | None:
    """JSON-safe float: None for inf/nan."""
    x = float(x)
    return x if math.isfinite(x) else None


TIME_DECIMALS = 9  # a time k dt written to JSON to 1 ns: 5.81, not the float product 5.8100000000000005


def _time(x) -> float | None:
    """JSON-safe time in seconds (:data:`TIME_DECIMALS`); None for inf/nan."""
    x = _f(x)
    return None if x is None else round(x, TIME_DECIMALS)


def obstacle_label(obstacles: tuple[Obstacle, ...], k: int) -> str:
    """Obstacle k's name in summary.json: its ``name``, else ``obstacles[k]``."""
    return obstacles[k].name or f"obstacles[{k}]"


def final_leg(run: RunData) -> np.ndarray:
    """(S, N) bool: the agent steers to its goal (every waypoint passed, no detour; always True without
    waypoints and auto routes)."""
    n_wp = np.array([len(a.waypoints) for a in run.scene.agents])
    return on_final_leg(run.waypoint, run.detour, n_wp[None, :])


def arrival_times(run: RunData, t_steps: np.ndarray) -> np.ndarray:
    """(N,) first time each controlled point was inside its goal set, every waypoint passed (inf if never),
    read from ``t_steps`` (:func:`_step_times`)."""
    inside = (run.V <= 0) & final_leg(run)
    if inside.shape[0] == 0:  # interrupted before the first step
        return np.full(inside.shape[1], np.inf)
    first = np.argmax(inside, axis=0)
    ever = inside.any(axis=0)
    return np.where(ever, t_steps[first] if len(t_steps) else np.inf, np.inf)


def _step_times(run: RunData) -> np.ndarray:
    """(S,) the control steps' times to :data:`TIME_DECIMALS`: the times every summary field reports and
    compares (arrival, T, theorem checks), so that no two fields disagree by a float's last bit."""
    return np.round(np.asarray(run.t, dtype=float), TIME_DECIMALS)


def input_violations(run: RunData) -> tuple[int, float]:
    """(count of agent-steps over their input limits, the largest excess)."""
    sc = run.scene
    is_dd = np.array([a.robot.kind == DIFFDRIVE for a in sc.agents])
    count, worst = 0, 0.0
    if np.any(~is_dd):
        lim = np.array([a.controller.input_limit for a in sc.agents])[~is_dd]
        excess = np.abs(run.command[:, ~is_dd, :]).max(axis=2) - lim[None, :]
        count += int(np.count_nonzero(excess > INPUT_TOL))
        worst = max(worst, float(excess.max(initial=-np.inf)))
    if np.any(is_dd):
        wmax = np.array([a.robot.max_wheel_speed for a in sc.agents])[is_dd]
        excess = np.abs(run.wheel_speed[:, is_dd, :]).max(axis=2) - wmax[None, :]
        count += int(np.count_nonzero(excess > INPUT_TOL * 10))
        worst = max(worst, float(excess.max(initial=-np.inf)))
    return count, max(worst, 0.0)


def r_star(run: RunData) -> np.ndarray:
    """(N,) r* of each agent: the distance to its goal within which delta_1 <= 0 is feasible
    (:func:`~ftcbf_mj.metrics.clf_reach_radius`), at the largest speed along its start-to-goal line."""
    sc = run.scene
    out = np.full(sc.n_agents, np.inf)
    start = run.point[0] if run.steps_done else np.array([a.start[:2] for a in sc.agents])
    for i, a in enumerate(sc.agents):
        c = a.controller
        g = sets.fixed_time_gains(np.array([c.fixed_time]), np.array([c.mu]))
        e = np.asarray(a.goal) - start[i]
        e = e / max(float(np.linalg.norm(e)), 1e-12)
        s = speed_toward(a.robot, c.input_limit, e)
        out[i] = clf_reach_radius(float(g.a1[0]), float(g.a2[0]), float(g.g1[0]), float(g.g2[0]), c.goal_radius, s)
    return out


def summarize(run: RunData) -> dict:
    """Every figure of summary.json (see README 'Outputs')."""
    sc = run.scene
    n = sc.n_agents
    S = run.steps_done
    ds = float(min(a.controller.safety_distance for a in sc.agents))
    t_steps = _step_times(run)
    arrival = arrival_times(run, t_steps)
    T = np.array([a.controller.fixed_time for a in sc.agents])
    on_goal = final_leg(run)
    # both apply to the last leg (README "Waypoints"): delta_1 counts as violated before it
    delta1_goal = np.where(on_goal, run.delta1, np.inf)
    consistency = fixed_time_consistency(t_steps, delta1_goal, arrival, T)
    goal_radius = np.array([a.controller.goal_radius for a in sc.agents])
    thm = theorem2_iii(t_steps, delta1_goal, run.V, goal_radius, T, r_star(run), consistency)
    with_wp = any(a.waypoints for a in sc.agents)
    leg_start = np.where(on_goal.any(axis=0), t_steps[np.argmax(on_goal, axis=0)] if S else np.inf, np.inf) \
        if S else np.full(n, np.inf)
    oc = run.obstacle_clearance
    min_obst = float(oc.min()) if S and oc.size else math.inf
    worst = run.obstacle_worst
    path, path_coarse = path_lengths(run.position, run.t, COARSE_PATH_INTERVAL_S)
    goals = np.array([a.goal for a in sc.agents], dtype=float)
    straight = np.maximum(np.linalg.norm(goals - (run.point[0] if S else goals), axis=1) - goal_radius, 0.0)
    reversals = reversal_fraction(run.command, run.t, arrival)
    n_viol, worst_excess = input_violations(run)
    status = run.qp_status
    solves = int(status.size)
    failures = int(np.count_nonzero(status != STATUS_SOLVED))
    ctrl_s = run.timing["neighbors_s"] + run.timing["assembly_s"] + run.timing["solve_s"]
    agent_steps = max(n * S, 1)
    sim_time = S * sc.control_dt
    tracking = run.tracking_error
    min_ctrl = float(np.nanmin(run.min_distance)) if S and n > 1 else math.inf
    min_pair = min(run.substep_min_covered, min_ctrl if np.all([a.avoids_agents for a in sc.agents]) else math.inf)
    safe_viol_steps = int(np.count_nonzero(run.hS > 1e-9))
    safe_viol_agents = int(np.count_nonzero((run.hS > 1e-9).any(axis=0))) if S else 0
    min_margin_agent = np.min(run.margin, axis=0) if S else np.full(n, np.inf)
    n_deadlock = int(np.count_nonzero(run.deadlocked[1:] & ~run.deadlocked[:-1])) + int(np.count_nonzero(run.deadlocked[0])) if S else 0
    n_stall = int(np.count_nonzero(run.stalled[1:] & ~run.stalled[:-1])) + int(np.count_nonzero(run.stalled[0])) if S else 0
    collisions = run.contact_events
    summary = {
        "scene": sc.name,
        "scene_file": sc.source,
        "engine": run.engine,
        "solver": run.solver,
        "seed": sc.seed,
        "n_agents": n,
        "robots": {k: sum(a.robot.kind == k for a in sc.agents) for k in ROBOT_KINDS},
        "duration_s": sc.duration,
        "simulated_s": sim_time,
        "control_dt_s": sc.control_dt,
        "steps": S,
        "interrupted": run.interrupted,
        "safety_distance_m": ds,
        "measurement_error_m": float(max(a.controller.measurement_error for a in sc.agents)),
        "min_pair_distance_m": _f(min_pair),
        "min_pair_distance_control_steps_m": _f(min_ctrl),
        "min_pair_distance_uncovered_m": _f(run.substep_min_uncovered),
        "min_agent_margin_m": [_f(x) for x in min_margin_agent],
        "collisions": int(collisions),
        "collisions_covered": int(run.contact_events_covered),
        "collision_pairs": [list(p) for p in run.contact_pairs_seen],
        "n_obstacles": len(sc.obstacles),
        "obstacle_collisions": int(run.obstacle_contact_events),
        "obstacle_collision_pairs": [[sc.agents[i].name, obstacle_label(sc.obstacles, o)]
                                     for i, o in run.obstacle_contacts_seen],
        "min_obstacle_clearance_m": _f(min_obst),
        "min_obstacle_clearance_at": {"agent": sc.agents[worst["agent"]].name,
                                      "obstacle": obstacle_label(sc.obstacles, worst["obstacle"]),
                                      "t_s": _time(worst["t_s"]), "margin_m": float(worst["margin_m"])} if worst else None,
        "min_agent_obstacle_clearance_m": [_f(x) for x in (oc.min(axis=0) if S else np.full(n, np.inf))],
        "obstacle_row_overflow": int(run.obstacle_overflow),
        "waypoints": [len(a.waypoints) for a in sc.agents] if with_wp else None,
        # the waypoints themselves, as the run followed them (route = "auto": as planned before the run)
        "waypoint_points": [[[float(x), float(y)] for x, y in a.waypoints] for a in sc.agents] if with_wp else None,
        "routes": [a.route for a in sc.agents] if with_wp or any(a.route != "straight" for a in sc.agents) else None,
        "final_leg_start_s": [_f(x) for x in leg_start] if with_wp else None,  # step times: rounded
        "safe_set_violations": safe_viol_steps,
        "safe_set_violating_agents": safe_viol_agents,
        "goals_reached": int(np.count_nonzero(np.isfinite(arrival))),
        "arrival_time_s": [_f(x) for x in arrival],  # step times: rounded
        "fixed_time_s": [float(x) for x in T] if len(set(T.tolist())) > 1 else float(T[0]),
        "fixed_time_consistency": consistency,
        "fixed_time_consistent_agents": sum(bool(c["holds"]) for c in consistency),
        "theorem2_iii": thm,
        "theorem2_iii_held_agents": sum(bool(c["held_on_0_T"]) for c in thm),
        "arrived_before_fixed_time": int(np.count_nonzero(arrival <= T + 1e-9)),
        "total_path_length_m": float(path.sum()),
        "total_path_length_coarse_m": float(path_coarse.sum()),
        "straight_line_length_m": float(straight.sum()),
        "path_length_m": [float(x) for x in path],
        "command_reversal_fraction": _f(reversals),
        "max_input_norm": float(np.linalg.norm(run.command, axis=2).max(initial=0.0)),
        "input_limit_violations": n_viol,
        "input_limit_worst_excess": worst_excess,
        "max_wheel_speed_rad_s": float(np.abs(run.wheel_speed).max(initial=0.0)),
        "qp_solves": solves,
        "qp_failures": failures,
        "qp_fallbacks_infeasible": int(np.count_nonzero(status == STATUS_FALLBACK_INFEASIBLE)),
        "qp_fallbacks_solver": int(np.count_nonzero(status == STATUS_FALLBACK_SOLVER)),
        "qp_fallbacks_by_cause": dict(run.fallback_causes),
        # control/reachability.py: rows the bounded floor lifted, the extra closing it allowed
        # (sum of lift x dt), and how the pair-first fallback did
        "rows_lifted": int(run.lifted_rows.sum(dtype=np.int64)),
        "row_lift_max_m_s": float(run.row_lift.max(initial=0.0)),
        "row_lift_closing_m": float(run.row_lift.sum(dtype=np.float64) * sc.control_dt),
        "fallbacks_pair_first_solved": int(np.count_nonzero(run.pair_first)),
        "fallback_pair_excess_max_m_s": float(run.fallback_pair_excess.max(initial=0.0)),
        "stop_plan_steps": int(np.count_nonzero(run.stop_step)),  # control/stop_plan.py replaced the command
        # obstacle rows of guarded differential drives the floor lifted, and lifted steps the guard replaced
        "obstacle_rows_lifted": int(run.obstacle_rows_lifted),
        "obstacle_lifts_guarded": int(run.obstacle_lifts_guarded),
        "qp_rows_mean": float(run.n_rows.mean()) if S else 0.0,
        "qp_pair_rows_mean": float(run.n_pair_rows.mean()) if S else 0.0,
        "neighbors_mean": float(run.n_neighbors.mean()) if S else 0.0,
        "pair_rows_saved_fraction": _f(1.0 - run.n_pair_rows.sum() / run.n_neighbors.sum())
        if S and run.n_neighbors.sum() else None,
        "neighbor_overflow": run.neighbor_overflow,
        "deadlocks": n_deadlock,
        "deadlocked_at_end": int(np.count_nonzero(run.deadlocked[-1])) if S else 0,
        "stalls": n_stall,
        "stalled_at_end": int(np.count_nonzero(run.stalled[-1])) if S else 0,
        "detours": int(np.count_nonzero(run.replanned)),  # routes re-planned from behind an obstacle (control/detour.py)
        "arrived_by_fixed_time": int(np.count_nonzero(arrival <= T + 1e-9)),
        "tracking_error_max": float(tracking.max(initial=0.0)),
        "tracking_error_p99": float(np.percentile(tracking, 99)) if tracking.size else 0.0,
        "wall_time_s": run.wall_time_s,
        "real_time_factor": sim_time / run.wall_time_s if run.wall_time_s > 0 else None,
        "controller_us_per_agent_step": 1e6 * ctrl_s / agent_steps,
        "timing_us_per_agent_step": {k.removesuffix("_s"): 1e6 * v / agent_steps for k, v in run.timing.items()},
        "qp_solve_us_mean": float(run.solve_time_us.mean()) if S else 0.0,
        "events": {k: sum(e.kind == k for e in run.events) for k in EVENT_KINDS},
        **run.fault_summary,
    }
    return summary


def name_list(names: list[str], shown: int = 8) -> str:
    """``a, b, c`` for up to ``shown`` names; beyond that the first ``shown`` and ``and N more``."""
    if len(names) <= shown:
        return ", ".join(names)
    return f"{', '.join(names[:shown])} and {len(names) - shown} more"


def safety_verdict(summary: dict, run: RunData) -> list[str]:
    """Reasons why ``--check`` fails (empty when safe and every agent arrived by its T)."""
    problems = []
    ds_agents = np.array([a.controller.safety_distance for a in run.scene.agents])
    mp = summary["min_pair_distance_m"]
    if mp is not None and mp < float(ds_agents.min()):
        problems.append(f"a covered pair came {mp:.3f} m apart, under d_s = {ds_agents.min():g} m")
    mu = summary["min_pair_distance_uncovered_m"]
    if mu is not None and mu < float(ds_agents.min()):
        problems.append(f"two agents that both ignore others (avoids_agents = false) came {mu:.3f} m apart, "
                        f"under d_s = {ds_agents.min():g} m (the theory does not cover such pairs)")
    if summary["collisions"]:
        covered = summary["collisions_covered"]
        problems.append(f"{summary['collisions']} collision event(s), {covered} on covered pairs: "
                        f"pairs {summary['collision_pairs'][:5]}")
    mo = summary.get("min_obstacle_clearance_m")
    if mo is not None and mo < 0:
        w = summary["min_obstacle_clearance_at"]
        problems.append(f"{w['agent']}'s body overlapped obstacle {w['obstacle']} by {-mo:.3f} m at {w['t_s']:.2f} s")
    if summary.get("obstacle_collisions"):
        problems.append(f"{summary['obstacle_collisions']} robot-obstacle contact event(s): "
                        f"{summary['obstacle_collision_pairs'][:5]}")
    if summary["safe_set_violations"]:
        problems.append(f"{summary['safe_set_violating_agents']} agent(s) left their safe set")
    missing = [run.scene.agents[i].name for i, t in enumerate(summary["arrival_time_s"]) if t is None]
    if missing:
        problems.append(f"{len(missing)} agent(s) never reached their goal: {name_list(missing)}")
    late = [(a.name, t, a.controller.fixed_time) for a, t in zip(run.scene.agents, summary["arrival_time_s"])
            if t is not None and t > a.controller.fixed_time + 1e-9]
    if late:  # the paper's promise is arrival by T, not only arrival
        problems.append(f"{len(late)} agent(s) arrived after their fixed time T: "
                        + name_list([f"{n} at {t:.2f} s (T = {T:g} s)" for n, t, T in late]))
    if summary["input_limit_violations"]:
        problems.append(f"{summary['input_limit_violations']} agent-step(s) over the input limits")
    if summary["interrupted"]:
        problems.append("the run was interrupted")
    return problems


def trajectory_arrays(run: RunData) -> dict[str, np.ndarray]:
    """The arrays of trajectory.npz: every per-step array (steps.StepArrays), the goals and
    starts after ``command``, then the per-agent constants."""
    sc = run.scene
    out: dict[str, np.ndarray] = {}
    for name in step_array_names():
        out[name] = getattr(run, name)
        if name == "command":
            out["goal"] = np.array([a.goal for a in sc.agents], dtype=float)
            out["start"] = np.array([a.start for a in sc.agents], dtype=float)
    out.update({
        "cooperative": np.array([a.cooperative for a in sc.agents]),
        "avoids_agents": np.array([a.avoids_agents for a in sc.agents]),
        "robot": np.array([a.robot.kind for a in sc.agents]),
        "radius": np.array([a.robot.radius for a in sc.agents]),
        "lookahead": np.array([a.robot.lookahead for a in sc.agents]),
        "safety_distance": np.array([a.controller.safety_distance for a in sc.agents]),
        "n_waypoints": np.array([len(a.waypoints) for a in sc.agents], dtype=np.int64),
    })
    return out


def write_json_atomic(path: Path, data: dict) -> None:
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(json.dumps(data, indent=2) + "\n", encoding="utf-8")
    os.replace(tmp, path)


def write_outputs(out_dir: Path, run: RunData, summary: dict) -> None:
    """trajectory.npz, events.jsonl, then summary.json (last, atomic)."""
    out_dir.mkdir(parents=True, exist_ok=True)
    tmp = out_dir / "trajectory.npz.tmp"
    with open(tmp, "wb") as fh:
        np.savez_compressed(fh, **trajectory_arrays(run))
    os.replace(tmp, out_dir / "trajectory.npz")
    with open(out_dir / "events.jsonl", "w", encoding="utf-8") as fh:
        for e in run.events:
            fh.write(json.dumps({"t": _time(e.t), "step": e.step, "agent": e.agent, "kind": e.kind, "message": e.message}) + "\n")
    write_json_atomic(out_dir / "summary.json", summary)
