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


@pytest.mark.slow
@pytest.mark.parametrize("n_nc", range(11))
@pytest.mark.parametrize("seed", [1, 2, 3])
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
