"""Assertion helpers for users' own tests: failures name the agents, the time and the margin.

Each helper takes a :class:`ftcbf_mj.Result` and raises ``AssertionError`` with a
message a person can act on, e.g.::

    unsafe: agent_0 and agent_1 came 0.374 m apart at t = 0.59 s; required >= 0.550 m (d_s 0.5 m + margin 0.05 m), short by 0.176 m
"""

from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree

from .api import Result
from .obstacles import label, nearest_clearance
from .robots import HOLONOMIC

__all__ = [
    "closest_pairs",
    "assert_safe",
    "assert_arrives",
    "assert_no_contacts",
    "assert_inputs_within_limits",
    "assert_in_safe_sets",
    "assert_no_fallbacks",
    "assert_clear_of_obstacles",
]


def closest_pairs(result: Result, covered_only: bool = False) -> list[tuple[int, int, float, float]]:
    """Every pair's closest approach at the control steps: (i, j, distance m, time s), closest first.

    Pairs whose closest approach stays beyond 3 d_s + the sensing radius are left out (they are
    never at risk).  ``covered_only`` keeps pairs in which at least one agent avoids others.
    """
    tr = result.trajectory
    x = tr["position"]
    t = tr["t"]
    avoids = tr["avoids_agents"]
    S = x.shape[0]
    if S == 0 or x.shape[1] < 2:
        return []
    ds = float(np.max(tr["safety_distance"]))
    reach = 3 * ds + max(a.controller.sensing_radius for a in result.scene.agents)
    n = x.shape[1]
    keys, dists, steps = [], [], []
    for k in range(S):
        pairs = cKDTree(x[k]).query_pairs(reach, output_type="ndarray")
        if pairs.size == 0:
            continue
        if covered_only:
            pairs = pairs[avoids[pairs[:, 0]] | avoids[pairs[:, 1]]]
        keys.append(pairs[:, 0] * n + pairs[:, 1])
        dists.append(np.linalg.norm(x[k, pairs[:, 0]] - x[k, pairs[:, 1]], axis=1))
        steps.append(np.full(len(pairs), k))
    if not keys or sum(len(k) for k in keys) == 0:
        return []
    key, dist, step = np.concatenate(keys), np.concatenate(dists), np.concatenate(steps)
    order = np.lexsort((dist, key))  # by pair, closest first within a pair
    key, dist, step = key[order], dist[order], step[order]
    first = np.concatenate([[True], key[1:] != key[:-1]])
    key, dist, step = key[first], dist[first], step[first]
    rank = np.argsort(dist, kind="stable")
    return [(int(key[r] // n), int(key[r] % n), float(dist[r]), float(t[step[r]])) for r in rank]


def _name(result: Result, i: int) -> str:
    return result.scene.agents[i].name


def assert_safe(result: Result, margin: float = 0.0, covered_only: bool = False) -> None:
    """Every pair stays at least d_s + margin apart (centre distance) at every step.

    ``covered_only=True`` skips pairs of two agents that both ignore others (the theory
    owes them nothing).  Also checks the physics-substep minimum from the summary.
    """
    ds = np.array([a.controller.safety_distance for a in result.scene.agents])
    failures = []
    for i, j, d, t in closest_pairs(result, covered_only):
        need = max(ds[i], ds[j]) + margin
        if d < need:
            failures.append(
                f"{_name(result, i)} and {_name(result, j)} came {d:.3f} m apart at t = {t:.2f} s; "
                f"required >= {need:.3f} m (d_s {max(ds[i], ds[j]):g} m + margin {margin:g} m), "
                f"short by {need - d:.3f} m")
    sub = result.summary.get("min_pair_distance_m")
    if not failures and sub is not None and sub < float(ds.min()) + margin:
        failures.append(f"a covered pair came {sub:.3f} m apart between control steps (physics substeps); "
                        f"required >= {float(ds.min()) + margin:.3f} m")
    if failures:
        more = f" (and {len(failures) - 3} more pairs)" if len(failures) > 3 else ""
        raise AssertionError("unsafe: " + "; ".join(failures[:3]) + more)


def assert_arrives(result: Result, before: float | None = None) -> None:
    """Every agent reaches its goal set, by ``before`` seconds (default: its fixed time T)."""
    late = []
    for a, t in zip(result.scene.agents, result.summary["arrival_time_s"]):
        limit = a.controller.fixed_time if before is None else before
        if t is None:
            d = float(np.linalg.norm(result.trajectory["point"][-1, a.index] - np.array(a.goal)))
            late.append(f"{a.name} never reached its goal ({d:.2f} m away at the end, t = "
                        f"{result.trajectory['t'][-1]:.2f} s)")
        elif t > limit + 1e-9:
            late.append(f"{a.name} arrived at {t:.2f} s, after {limit:g} s (late by {t - limit:.2f} s)")
    if late:
        raise AssertionError("; ".join(late[:5]) + (f" (and {len(late) - 5} more)" if len(late) > 5 else ""))


def assert_no_contacts(result: Result) -> None:
    """No robot-robot contact (MuJoCo contacts; body overlap on the ideal engine)."""
    n = result.summary["collisions"]
    if n:
        contacts = [e for e in result.events if e.kind == "contact"]
        detail = "; ".join(f"{e.message} at t = {e.t:.2f} s" for e in contacts[:3])
        raise AssertionError(f"{n} contact event(s): {detail}")


def assert_inputs_within_limits(result: Result, tol: float = 1e-6) -> None:
    """Every command inside its box (holonomic) and every wheel speed within its limit (diffdrive)."""
    tr = result.trajectory
    problems = []
    for a in result.scene.agents:
        i = a.index
        if a.robot.kind == HOLONOMIC:
            over = np.abs(tr["command"][:, i]).max(axis=1) - a.controller.input_limit
        else:
            over = np.abs(tr["wheel_speed"][:, i]).max(axis=1) - a.robot.max_wheel_speed
        k = int(np.argmax(over)) if over.size else 0
        if over.size and over[k] > tol:
            unit = "m/s" if a.robot.kind == HOLONOMIC else "rad/s"
            problems.append(f"{a.name} exceeded its input limit by {over[k]:.4f} {unit} at t = {tr['t'][k]:.2f} s")
    if problems:
        raise AssertionError("; ".join(problems[:5]))


def assert_in_safe_sets(result: Result) -> None:
    """Every controlled point stays inside its safe set (h_S <= 0) at every step."""
    hS = result.trajectory["hS"]
    bad = np.argwhere(hS > 1e-9)
    if bad.size:
        k, i = bad[0]
        raise AssertionError(f"{_name(result, int(i))} left its safe set at t = {result.trajectory['t'][k]:.2f} s "
                             f"(h_S = {hS[k, i]:.4f} > 0); {len(bad)} agent-steps outside in all")


def assert_no_fallbacks(result: Result) -> None:
    """Every QP solved and passed the independent row check."""
    st = result.trajectory["qp_status"]
    bad = np.argwhere(st != 0)
    if bad.size:
        k, i = bad[0]
        raise AssertionError(f"{len(bad)} QP fallback(s); first {_name(result, int(i))} at t = "
                             f"{result.trajectory['t'][k]:.2f} s")


def assert_clear_of_obstacles(result: Result, margin: float = 0.0) -> None:
    """Every robot body keeps at least ``margin`` (m) from every obstacle surface at every physics
    step, and no robot touches an obstacle (MuJoCo contacts; body overlap on the ideal engine).

    The message names the agent, the obstacle, the time and the clearance, e.g.
    ``agent_3 came -0.012 m from obstacle 'wall' at t = 4.21 s; required >= 0.000 m, short by 0.012 m``.
    """
    sc = result.scene
    if not sc.obstacles:
        return
    tr = result.trajectory
    oc = tr["obstacle_clearance"]
    failures = []
    worst = result.summary.get("min_obstacle_clearance_at") or {}
    for i in np.argsort(oc.min(axis=0) if oc.size else np.zeros(0)):
        k = int(np.argmin(oc[:, i]))
        c = float(oc[k, i])
        if not c < margin:
            break
        name = _name(result, int(i))
        if worst.get("agent") == name and abs(worst.get("margin_m", np.inf) - c) < 1e-12:
            obstacle, t = worst["obstacle"], float(worst["t_s"])
            obstacle = repr(obstacle) if not obstacle.startswith("obstacles[") else obstacle
        else:  # the obstacle nearest the body at that control step
            _, which = nearest_clearance(tr["position"][k, i][None], tr["radius"][i], sc.obstacles)
            obstacle, t = label(sc.obstacles, int(which[0])), float(tr["t"][k])
        failures.append(f"{name} came {c:.3f} m from obstacle {obstacle} at t = {t:.2f} s; "
                        f"required >= {margin:.3f} m, short by {margin - c:.3f} m")
    contacts = [e for e in result.events if e.kind == "obstacle_contact"]
    failures += [f"{e.message} at t = {e.t:.2f} s" for e in contacts[:3]]
    if failures:
        more = f" (and {len(failures) - 3} more)" if len(failures) > 3 else ""
        raise AssertionError("too close to obstacles: " + "; ".join(failures[:3]) + more)
