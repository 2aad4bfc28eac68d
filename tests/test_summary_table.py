"""The table ``ftcbf-mj run`` prints (ftcbf_mj.summary_table) and results.name_list."""

from __future__ import annotations

import pytest

from ftcbf_mj.results import name_list
from ftcbf_mj.summary_table import format_table


def summary(arrivals: list[float | None], *, covered: float | None = 0.9, uncovered: float | None = None,
            fixed_time: float | list[float] = 5.0) -> dict:
    n = len(arrivals)
    Ts = fixed_time if isinstance(fixed_time, list) else [fixed_time] * n
    by_T = sum(t is not None and t <= T for t, T in zip(arrivals, Ts))
    return {
        "scene": "s", "n_agents": n, "engine": "ideal", "solver": "batched", "seed": 0, "simulated_s": 6.0,
        "steps": 600, "interrupted": False, "min_pair_distance_m": covered,
        "min_pair_distance_uncovered_m": uncovered, "safety_distance_m": 0.5, "collisions": 0,
        "safe_set_violations": 0, "goals_reached": sum(t is not None for t in arrivals), "arrival_time_s": arrivals,
        "fixed_time_s": fixed_time, "input_limit_violations": 0, "qp_failures": 0, "qp_solves": 6000,
        "deadlocks": 0, "deadlocked_at_end": 0, "tracking_error_max": 0.0, "tracking_error_p99": 0.0,
        "stalls": 0, "stalled_at_end": 0, "arrived_by_fixed_time": by_T,
        "real_time_factor": 10.0, "controller_us_per_agent_step": 5.0,
    }


def row(lines: list[str], key: str) -> str:
    found = [line for line in lines if line.strip().startswith(key)]
    assert len(found) == 1, lines
    return found[0].strip()[len(key):].strip()


def names(n: int) -> list[str]:
    return [f"agent_{i}" for i in range(n)]


def test_every_agent_arrived_gives_the_last_arrival_and_T() -> None:
    lines = format_table(summary([1.0, 3.456]), [], "out", agent_names=names(2))
    assert row(lines, "goals reached") == "2/2, last at 3.46 s (T = 5 s)"


def test_one_agent_never_arrived_is_named_without_a_last_at() -> None:
    lines = format_table(summary([1.21, None]), [], "out", agent_names=["a", "b"])
    assert row(lines, "goals reached") == "1/2: 1 never arrived (T = 5 s): b"


def test_many_missing_agents_show_the_first_eight_and_how_many_more() -> None:
    arrivals = [None if i % 2 else 2.0 for i in range(40)]
    missing = [f"agent_{i}" for i in range(1, 40, 2)]
    lines = format_table(summary(arrivals, fixed_time=[4.0, 6.0] * 20), [], "out", agent_names=names(40))
    assert row(lines, "goals reached") == (f"20/40: 20 never arrived (T = 4-6 s): {', '.join(missing[:8])} and 12 more")


def test_arrivals_after_T_are_counted_in_the_goals_row() -> None:
    lines = format_table(summary([1.0, 6.5, 7.25]), [], "out", agent_names=names(3))
    assert row(lines, "goals reached") == "3/3, last at 7.25 s (T = 5 s), 2 of them after T"
    lines = format_table(summary([1.0, 6.5, None]), [], "out", agent_names=names(3))
    assert row(lines, "goals reached") == "2/3: 1 never arrived (T = 5 s): agent_2; 1 arrived after T"


def test_nobody_arrived() -> None:
    lines = format_table(summary([None, None, None]), [], "out", agent_names=names(3))
    assert row(lines, "goals reached") == "0/3: none arrived (T = 5 s): agent_0, agent_1, agent_2"


def test_min_pair_distance_covered_uncovered_and_only_uncovered() -> None:
    assert row(format_table(summary([1.0, 1.0]), [], "o"), "min pair distance") == "0.900 m  (d_s = 0.5 m)"
    assert row(format_table(summary([1.0, 1.0], uncovered=0.4), [], "o"), "min pair distance") == \
        "0.900 m  (d_s = 0.5 m; uncovered pairs 0.400 m)"
    only = row(format_table(summary([1.0, 1.0], covered=None, uncovered=0.374), [], "o"), "min pair distance")
    assert only.startswith("0.374 m, uncovered: no pair has an agent that avoids others") and "n/a" not in only
    assert row(format_table(summary([1.0], covered=None), [], "o"), "min pair distance") == "n/a (fewer than two agents)"


@pytest.mark.parametrize("problems", [[], ["2 collision event(s)", "1 agent(s) left their safe set"]])
def test_check_line_only_when_asked(problems: list[str]) -> None:
    s = summary([1.0, 2.0])
    assert not any("check:" in line for line in format_table(s, problems, "o"))
    checked = format_table(s, problems, "o", check=True)
    tail = checked[next(i for i, line in enumerate(checked) if line.strip().startswith("outputs")) + 1:]
    if problems:
        assert tail == ["  check: FAILED"] + [f"    - {p}" for p in problems]
    else:
        assert tail == ["  check: passed (safe, every agent arrived by its T, inputs within limits)"]


def test_name_list() -> None:
    assert name_list([]) == ""
    assert name_list(["a", "b"]) == "a, b"
    eight = [str(i) for i in range(8)]
    assert name_list(eight) == ", ".join(eight)
    assert name_list(eight + ["8", "9"]) == ", ".join(eight) + " and 2 more"
    assert name_list(list("abcdef"), shown=2) == "a, b and 4 more"


def test_obstacle_row_only_for_scenes_with_obstacles() -> None:
    s = summary([1.0, 2.0])
    assert not any(line.strip().startswith("obstacle clearance") for line in format_table(s, [], "o"))
    s.update(n_obstacles=3, min_obstacle_clearance_m=-0.0123, obstacle_collisions=2,
             min_obstacle_clearance_at={"agent": "agent_1", "obstacle": "wall", "t_s": 4.216, "margin_m": -0.0123})
    lines = format_table(s, [], "o")
    assert row(lines, "obstacle clearance") == "min -0.012 m (agent_1 to wall at 4.22 s); 2 contact(s)  (3 obstacles)"
    # right after the robot-robot collisions
    keys = [line.split("  ")[1].strip() for line in lines]
    assert keys.index("obstacle clearance") == keys.index("collisions") + 1


def test_obstacle_fallbacks_only_shown_for_scenes_with_obstacles() -> None:
    s = summary([1.0])
    s["qp_fallbacks_by_cause"] = {"pair": 2, "safe_set": 0, "obstacle": 0, "input": 0, "none_violated": 1}
    assert row(format_table(s, [], "o"), "fallbacks by cause") == "pair 2, safe_set 0, input 0, none_violated 1"
    s.update(n_obstacles=1, min_obstacle_clearance_m=0.1, obstacle_collisions=0, min_obstacle_clearance_at=None)
    s["qp_fallbacks_by_cause"]["obstacle"] = 3
    assert row(format_table(s, [], "o"), "fallbacks by cause") == "pair 2, safe_set 0, obstacle 3, input 0, none_violated 1"


def test_stop_plan_steps_show_only_when_the_guard_acted() -> None:
    s = summary([1.0])
    assert not [line for line in format_table(s, [], "o") if "stop-plan" in line]
    s["stop_plan_steps"] = 0
    assert not [line for line in format_table(s, [], "o") if "stop-plan" in line]
    s["stop_plan_steps"] = 17
    lines = format_table(s, [], "o")
    assert row(lines, "stop-plan steps").startswith("17 commands replaced")
    keys = [line.strip().split("  ")[0] for line in lines]
    assert keys.index("stop-plan steps") == keys.index("fallbacks by cause") + 1


def test_an_interrupted_run_says_its_missing_agents_had_not_arrived_yet() -> None:
    s = summary([1.0, None, None])
    assert "2 never arrived" in row(format_table(s, [], "o"), "goals reached")
    s["interrupted"], s["simulated_s"] = True, 2.5
    text = row(format_table(s, [], "o"), "goals reached")
    assert "2 not arrived when interrupted at 2.50 s" in text and "never" not in text, text
    s = summary([None, None])
    s["interrupted"], s["simulated_s"] = True, 1.0
    assert "none arrived when interrupted at 1.00 s" in row(format_table(s, [], "o"), "goals reached")


def test_a_baselines_fallbacks_are_given_by_status_not_by_row() -> None:
    s = summary([1.0]) | {"controller": "centralized", "qp_failures": 7, "qp_fallbacks_infeasible": 5,
                          "qp_fallbacks_solver": 2,
                          "qp_fallbacks_by_cause": {"pair": 0, "safe_set": 0, "input": 0, "none_violated": 0}}
    assert row(format_table(s, [], "out", agent_names=names(1)), "fallbacks by cause") == (
        "infeasible 5, solver 2 (centralized: not classified by row)")
    s["controller"] = "distributed"
    assert row(format_table(s, [], "out", agent_names=names(1)), "fallbacks by cause") == (
        "pair 0, safe_set 0, input 0, none_violated 0")


@pytest.mark.parametrize("controller", ["nominal", "orca"])
def test_controllers_without_qps_or_detectors_say_n_a(controller: str) -> None:
    s = summary([None]) | {"controller": controller}
    lines = format_table(s, [], "out", agent_names=names(1))
    assert row(lines, "QP failures (fallbacks)") == f"n/a ({controller} solves no QP)"
    assert row(lines, "fallbacks by cause") == "n/a"
    assert row(lines, "deadlocks resolved").startswith("n/a (the detector is the distributed controller's")
    assert row(lines, "stalls (progress)").startswith("n/a (") and row(lines, "stalls (progress)").endswith(
        "0/1 arrived by T")
    s["controller"] = "distributed"
    lines = format_table(s, [], "out", agent_names=names(1))
    assert row(lines, "deadlocks resolved") == "0 bias episodes, 0 still on at end"
    assert row(lines, "stalls (progress)") == "0 detected, 0 still stalled at end; 0/1 arrived by T"
