"""Closed-loop safety of the paper's scene, checked with the project's own pytest plugin."""

from __future__ import annotations

from pathlib import Path

import pytest

import ftcbf_mj as fm

PAPER = str(Path(__file__).resolve().parents[1] / "scenes" / "paper_antipodal.toml")


def check_paper_claims(result):
    fm.assert_safe(result)
    fm.assert_no_contacts(result)
    fm.assert_in_safe_sets(result)
    fm.assert_arrives(result, before=5.0)
    fm.assert_inputs_within_limits(result)


@pytest.mark.parametrize("eps", [0.05, 0.2, 0.5])
def test_paper_scene_ideal_engine_for_each_eps(ftcbf_run, eps):
    res = ftcbf_run(PAPER, engine="ideal", overrides={"controller.measurement_error": eps})
    check_paper_claims(res)


@pytest.mark.parametrize("n_nc", [0, 5, 10])
def test_paper_scene_ideal_engine_with_noncooperative_agents(ftcbf_run, n_nc):
    res = ftcbf_run(PAPER, engine="ideal", overrides={"fleet.noncooperative": n_nc})
    check_paper_claims(res)


# Seed 1 with 2 non-cooperative agents (ideal engine): agent 3 is held 1.95 s in the centre's jam (stalled
# 1.60-3.55 s, pushed back to 14.6 m from its goal) and arrives at 5.02 s against T = 5 s; the slack
# condition of Theorem 2 (iii) held for none of the 10 agents, so the paper does not promise T here
# (docs/liveness.md, section 14).  A strict xfail: it must start passing to be moved back.
_LATE_PAPER_CASE = (1, 2)


def _paper_cases():
    for seed in (1, 2, 3):
        for n_nc in range(11):
            if (seed, n_nc) == _LATE_PAPER_CASE:
                yield pytest.param(n_nc, seed, marks=pytest.mark.xfail(
                    strict=True, reason="agent 3 held 1.95 s in a jam arrives at 5.02 s, T = 5 s"))
            else:
                yield n_nc, seed


@pytest.mark.slow
@pytest.mark.parametrize("n_nc, seed", list(_paper_cases()))
def test_paper_scene_every_noncooperative_count_and_seed(ftcbf_run, n_nc, seed):
    res = ftcbf_run(PAPER, engine="ideal", overrides={"fleet.noncooperative": n_nc}, seed=seed)
    check_paper_claims(res)


def test_paper_scene_on_mujoco(ftcbf_run):
    res = ftcbf_run(PAPER, engine="mujoco")
    check_paper_claims(res)
    assert res.summary["collisions"] == 0


def test_worst_case_estimates_stay_safe(ftcbf_run):
    res = ftcbf_run(PAPER, engine="ideal", overrides={"controller.estimate_model": "worst_case"})
    check_paper_claims(res)


def test_safe_dropping_saves_rows_and_all_policy_saves_none(ftcbf_run):
    safe = ftcbf_run(PAPER, engine="ideal", overrides={"controller.measurement_error": 0.05})
    every = ftcbf_run(PAPER, engine="ideal",
                      overrides={"controller.measurement_error": 0.05, "controller.neighbor_policy": "all"})
    assert safe.summary["pair_rows_saved_fraction"] > 0.1
    assert every.summary["pair_rows_saved_fraction"] == 0.0
    fm.assert_safe(safe)
    fm.assert_safe(every)
