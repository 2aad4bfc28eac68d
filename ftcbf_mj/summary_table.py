"""The table ``ftcbf-mj run`` prints after a run: the summary's figures, one row each.

:func:`format_table` turns a run's ``summary.json`` figures (and its agents' names) into the
lines the terminal shows:

* ``min pair distance``: over the covered pairs (at least one agent avoids others), against d_s;
  the pairs of two agents that both ignore others follow as "uncovered". When no pair is covered
  (every agent has ``avoids_agents = false``) the uncovered minimum is shown and said to be one.
* ``obstacle clearance`` (only when the scene has obstacles): the smallest body-to-surface
  clearance over every physics step, who and where (``min_obstacle_clearance_at``), and the
  robot-obstacle contact events; the same two figures ``--check``
  (:func:`~ftcbf_mj.results.safety_verdict`) and
  :func:`~ftcbf_mj.assertions.assert_clear_of_obstacles` judge.
* ``goals reached``: ``n/N``; when every agent arrived, the last arrival and T; otherwise how
  many never arrived and who (:func:`~ftcbf_mj.results.name_list`: the first 8 and
  ``and N more``), with no "last at" that would read as if everyone had; either way how many
  of the arrivals came after T (``goals_reached - arrived_by_fixed_time``).
* ``fallbacks by cause``: ``qp_fallbacks_by_cause``; "obstacle" only for scenes with obstacles.
  A baseline's fallbacks are not classified by row (the causes are the distributed QP's rows): for
  ``controller = "centralized"`` the row gives its fallback statuses instead; nominal and ORCA solve
  no QP (both QP rows "n/a").
* ``deadlocks resolved``: the bias episodes started (``deadlocks``; one stall can hold several, as
  an episode that ends can be followed by one on the other side) and those still on at the end.
  It and the stall detector's part of ``stalls (progress)``: "n/a" for a baseline, whose runs have
  no detector (control/deadlock.py is the distributed controller's).
* ``check:`` only when the run was asked to check (``--check``): passed, or FAILED and why.
"""

from __future__ import annotations

from pathlib import Path
from typing import Sequence

from .results import name_list


def _distance_row(summary: dict) -> str:
    mp, mu = summary["min_pair_distance_m"], summary["min_pair_distance_uncovered_m"]
    ds = f"d_s = {summary['safety_distance_m']:g} m"
    if mp is not None:
        uncovered = f"; uncovered pairs {mu:.3f} m" if mu is not None else ""
        return f"{mp:.3f} m  ({ds}{uncovered})"
    if mu is not None:
        return (f"{mu:.3f} m, uncovered: no pair has an agent that avoids others (avoids_agents = false "
                f"everywhere), so the controller does not keep them apart  ({ds})")
    return "n/a (fewer than two agents)"


def _obstacle_row(summary: dict) -> str:
    clear, at = summary["min_obstacle_clearance_m"], summary.get("min_obstacle_clearance_at")
    n = summary["n_obstacles"]
    head = f"min {clear:.3f} m" if clear is not None else "min n/a (no step simulated)"
    where = f" ({at['agent']} to {at['obstacle']} at {at['t_s']:.2f} s)" if at and clear is not None else ""
    return f"{head}{where}; {summary['obstacle_collisions']} contact(s)  ({n} obstacle{'s' if n != 1 else ''})"


def _arrival_row(summary: dict, names: Sequence[str]) -> str:
    arrivals = summary["arrival_time_s"]
    n = summary["n_agents"]
    ft = summary["fixed_time_s"]
    t_text = f"T = {ft:g} s" if isinstance(ft, float) else f"T = {min(ft):g}-{max(ft):g} s"
    head = f"{summary['goals_reached']}/{n}"
    missing = [names[i] if i < len(names) else f"agent {i}" for i, t in enumerate(arrivals) if t is None]
    by_T = summary.get("arrived_by_fixed_time")
    n_late = summary["goals_reached"] - by_T if isinstance(by_T, int) else 0
    late = f", {n_late} of them after T" if n_late > 0 else ""
    if not missing:
        return f"{head}, last at {max(arrivals):.2f} s ({t_text}){late}" if arrivals else head
    # an interrupted run did not end: its missing agents had not arrived yet, not never
    when = f" when interrupted at {summary['simulated_s']:.2f} s" if summary.get("interrupted") else ""
    if len(missing) == n:
        return f"{head}: none arrived{when} ({t_text}): {name_list(missing)}"
    late = f"; {n_late} arrived after T" if n_late > 0 else ""
    return (f"{head}: {len(missing)} {'not arrived' if when else 'never arrived'}{when} ({t_text}): "
            f"{name_list(missing)}{late}")


def _floor_row(summary: dict) -> str:
    """The reachable floor's and the pair-first fallback's figures (control/reachability.py)."""
    if "rows_lifted" not in summary:  # summaries written before the floor existed
        return "n/a"
    return (f"{summary['rows_lifted']} pair rows lifted (at most {summary['row_lift_max_m_s']:.3f} m/s, "
            f"{summary['row_lift_closing_m']:.3f} m of closing in all); {summary['fallbacks_pair_first_solved']} "
            f"fallbacks solved pair-first, pair-row excess at most {summary['fallback_pair_excess_max_m_s']:.3f} m/s")


# the deadlock and stall detectors are the distributed controller's (control/deadlock.py)
_NOT_DETECTED = "n/a (the detector is the distributed controller's, not {}'s)"


def _controller(summary: dict) -> str:
    return summary.get("controller", "distributed")


def _solves_qps(summary: dict) -> bool:
    """Whether the run's controller solves QPs: ours and the centralised one (nominal and ORCA do not)."""
    return _controller(summary) in ("distributed", "centralized")


def _cause_row(summary: dict) -> str:
    """The ``fallbacks by cause`` row (module doc)."""
    controller = _controller(summary)
    if not _solves_qps(summary):
        return "n/a"
    if controller != "distributed":
        return (f"infeasible {summary.get('qp_fallbacks_infeasible', 0)}, solver "
                f"{summary.get('qp_fallbacks_solver', 0)} ({controller}: not classified by row)")
    return ", ".join(f"{k} {v}" for k, v in summary.get("qp_fallbacks_by_cause", {}).items()
                     if k != "obstacle" or summary.get("n_obstacles")) or "none"


def _insert_after(rows: list[tuple[str, str]], name: str, row: tuple[str, str]) -> None:
    """Insert ``row`` into ``rows`` just after the row called ``name``."""
    rows.insert(next(k for k, (n, _) in enumerate(rows) if n == name) + 1, row)


def format_table(summary: dict, problems: Sequence[str], out: Path | str, *, agent_names: Sequence[str] = (),
                 check: bool = False) -> list[str]:
    """The table's lines (no newlines); ``check`` adds the ``check:`` verdict of ``problems``."""
    rows = [
        ("scene", f"{summary['scene']}  ({summary['n_agents']} agent{'s' if summary['n_agents'] != 1 else ''}, engine {summary['engine']}, "
                  f"solver {summary['solver']}, seed {summary['seed']})"),
        ("simulated", f"{summary['simulated_s']:.2f} s in {summary['steps']} steps"
                      + ("  (INTERRUPTED)" if summary["interrupted"] else "")),
        ("min pair distance", _distance_row(summary)),
        ("collisions", str(summary["collisions"])),
        ("safe-set exits", str(summary["safe_set_violations"])),
        ("goals reached", _arrival_row(summary, agent_names)),
        ("input limit violations", str(summary["input_limit_violations"])),
        ("QP failures (fallbacks)", f"{summary['qp_failures']} of {summary['qp_solves']}" if _solves_qps(summary)
         else f"n/a ({_controller(summary)} solves no QP)"),
        ("fallbacks by cause", _cause_row(summary)),
        ("deadlocks resolved", f"{summary['deadlocks']} bias episode{'s' if summary['deadlocks'] != 1 else ''}, "
                               f"{summary['deadlocked_at_end']} still on at end"
         if _controller(summary) == "distributed" else _NOT_DETECTED.format(_controller(summary))),
        ("tracking error", f"max {summary['tracking_error_max']:.3f} m/s, p99 {summary['tracking_error_p99']:.3f} m/s"),
        ("speed", f"{summary['real_time_factor']:.1f}x real time, controller "
                  f"{summary['controller_us_per_agent_step']:.1f} us per agent-step"
         if summary["real_time_factor"] else "n/a"),
        ("outputs", str(out)),
    ]
    if summary.get("rows_lifted") or summary.get("fallbacks_pair_first_solved"):  # row_reachability = "floor" acted
        _insert_after(rows, "fallbacks by cause", ("reachable rows", _floor_row(summary)))
    if summary.get("stop_plan_steps"):  # the stop-plan guard replaced commands (control/stop_plan.py)
        _insert_after(rows, "fallbacks by cause", ("stop-plan steps", f"{summary['stop_plan_steps']} commands replaced "
                                                   "by the stop-plan guard (docs/obstacles.md)"))
    if summary.get("obstacle_rows_lifted"):  # the floor lifted obstacle rows of guarded robots (control/reachability.py)
        _insert_after(rows, "fallbacks by cause", ("lifted obstacle rows", f"{summary['obstacle_rows_lifted']} (the "
                                                   f"stop-plan guard replaced {summary['obstacle_lifts_guarded']} "
                                                   "of their commands)"))
    if summary.get("n_obstacles"):  # summaries of scenes without obstacles (or written before) have none
        _insert_after(rows, "collisions", ("obstacle clearance", _obstacle_row(summary)))
    if "stalls" in summary:  # summaries written before stalls were counted have no such fields
        end = "when interrupted" if summary.get("interrupted") else "at end"
        found = (f"{summary['stalls']} detected, {summary['stalled_at_end']} still stalled {end}"
                 if _controller(summary) == "distributed" else _NOT_DETECTED.format(_controller(summary)))
        _insert_after(rows, "deadlocks resolved", ("stalls (progress)", f"{found}; {summary['arrived_by_fixed_time']}/"
                                                   f"{summary['n_agents']} arrived by T"))
    if summary.get("detours"):  # auto routes re-planned from behind an obstacle (control/detour.py)
        _insert_after(rows, "stalls (progress)", ("detours", f"{summary['detours']} route(s) re-planned from behind "
                                                  "an obstacle (docs/liveness.md, section 18)"))
    width = max(len(k) for k, _ in rows)
    lines = [f"  {k:<{width}}  {v}" for k, v in rows]
    if check:
        if problems:
            lines.append("  check: FAILED")
            lines += [f"    - {p}" for p in problems]
        else:
            lines.append("  check: passed (safe, every agent arrived by its T, inputs within limits)")
    return lines


__all__ = ["format_table"]
