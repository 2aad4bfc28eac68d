"""The bench report: medians over repeats and the ratios, on rows made by hand."""

from __future__ import annotations

import json

import pytest

from ftcbf_mj.experiments import bench_report


def _row(ctrl: str, n: int, rep: int, cpu: float, ctrl_us: float, rec: bool = False, steps: int = 100) -> dict:
    return {"kind": "holonomic", "n": n, "controller": ctrl, "recording": rec, "repeat": rep, "steps": steps,
            "cpu_s": cpu, "loop_cpu_s": cpu - 0.5, "wall_s": 2 * cpu, "controller_us": ctrl_us}


def test_ratios_pair_cases_of_the_same_repeat_and_take_the_median():
    rows = [
        _row("nominal", 10, 0, 2.0, 1.0), _row("distributed", 10, 0, 3.0, 4.0), _row("orca", 10, 0, 2.5, 8.0),
        _row("distributed", 10, 0, 3.5, 4.0, rec=True),
        # repeat 1: the machine was twice as slow for every case
        _row("nominal", 10, 1, 4.0, 2.0), _row("distributed", 10, 1, 6.0, 8.0), _row("orca", 10, 1, 5.0, 16.0),
        _row("distributed", 10, 1, 7.0, 8.0, rec=True),
        # repeat 2: an outlier in the distributed case only
        _row("nominal", 10, 2, 2.0, 1.0), _row("distributed", 10, 2, 9.0, 4.0), _row("orca", 10, 2, 2.5, 8.0),
        _row("distributed", 10, 2, 9.5, 4.0, rec=True),
    ]
    r = {x["controller"]: x for x in bench_report.ratios(rows)}
    d = r["distributed"]
    assert d["whole/nominal"] == pytest.approx(1.5)  # median of 1.5, 1.5, 4.5
    assert d["loop/nominal"] == pytest.approx(statistics_median([2.5 / 1.5, 5.5 / 3.5, 8.5 / 1.5]))
    assert d["ctrl/orca"] == pytest.approx(0.5)
    assert d["rec on/off"] == pytest.approx(statistics_median([3.0 / 2.5, 6.5 / 5.5, 9.0 / 8.5]))
    assert d["wall whole/nominal"] == pytest.approx(1.5)
    assert d["lin (/N=1000)"] is None  # no N = 1000 case in this run
    assert r["nominal"]["whole/nominal"] == pytest.approx(1.0)
    assert r["orca"]["ctrl/orca"] == pytest.approx(1.0)


def statistics_median(xs: list[float]) -> float:
    xs = sorted(xs)
    return xs[len(xs) // 2]


def test_linearity_is_per_agent_step_against_n_1000():
    rows = [_row("nominal", 1000, 0, 10.5, 1.0, steps=200), _row("nominal", 10000, 0, 50.5, 1.0, steps=50)]
    r = {x["n"]: x for x in bench_report.ratios(rows)}
    # loop CPU per agent-step: 10 / (1000 * 200) and 50 / (10000 * 50)
    assert r[10000]["lin (/N=1000)"] == pytest.approx((50.0 / 500000) / (10.0 / 200000))
    assert r[1000]["lin (/N=1000)"] is None


def test_median_rows_and_tables():
    rows = [_row("nominal", 10, k, c, 1.0) for k, c in enumerate((1.0, 5.0, 2.0))]
    rows.append({"kind": "holonomic", "n": 10, "controller": "orca", "recording": False, "repeat": 0,
                 "error": "ImportError: pyrvo"})
    med = bench_report.median_rows(rows)
    nominal = [m for m in med if m["controller"] == "nominal"][0]
    assert nominal["cpu_s"] == 2.0 and nominal["repeats"] == 3
    table = bench_report.format_table(med)
    assert "ERROR ImportError: pyrvo" in table and "nominal" in table
    text = bench_report.format_ratios(bench_report.ratios(rows))
    assert "whole/nominal" in text.splitlines()[0]
    json.dumps(med)  # plain data


def test_floor_ratio_swaps_in_the_runs_own_physics():
    nom = {**_row("nominal", 10, 0, 3.0, 1.0), "physics_us": 1000.0}  # 1000 us x 10 x 100 = 1 s of physics
    dis = {**_row("distributed", 10, 0, 2.5, 4.0), "physics_us": 200.0}  # 0.2 s
    r = {x["controller"]: x for x in bench_report.ratios([nom, dis])}
    assert r["distributed"]["whole/floor"] == pytest.approx(2.5 / (3.0 - 1.0 + 0.2))
    assert r["nominal"]["whole/floor"] == pytest.approx(1.0)
