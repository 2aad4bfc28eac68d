"""experiments/bench.py: the bench scenes, its cases (every controller plus a recording-on case, the
10 000-robot scene) and the CLI table (tiny cases; speed is never asserted).
The baselines it compares are tests/test_baselines.py."""

from __future__ import annotations

import json

import numpy as np
import pytest

from ftcbf_mj.experiments import bench
from ftcbf_mj.scene import load_scene


def test_circle_tiles_fixed_density_and_antipodal_goals():
    s, g = bench.circle_tiles(100)
    assert s.shape == g.shape == (100, 2)
    # goals are the starts of the same circle, mirrored through its centre
    centres = (s + g) / 2
    for c in range(10):
        blk = centres[10 * c:10 * c + 10]
        assert np.abs(blk - blk.mean(axis=0)).max() < 0.15
    assert sorted(map(tuple, np.round(g, 6))) == sorted(map(tuple, np.round(s, 6)))
    # starts at least ~2 m apart (circle of 10, radius 4 m)
    d = np.linalg.norm(s[:, None] - s[None], axis=2) + np.eye(100) * 99
    assert d.min() > 1.9


@pytest.mark.parametrize("name", sorted(bench.SHIPPED))
def test_shipped_scenes_load_and_match_the_generator(name):
    from pathlib import Path

    path = Path(__file__).resolve().parents[1] / "scenes" / f"{name}.toml"
    scene = load_scene(path)
    kw = bench.SHIPPED[name]
    assert scene.n_agents == kw["n"]
    assert all(a.robot.kind == kw["robot"] for a in scene.agents)
    assert path.read_text() == bench.scene_toml(name, **kw)


def test_default_cases_add_a_recording_case_and_skip_the_centralised_qp_at_scale():
    cases = bench.default_cases([10, 10000], ["holonomic"], ["distributed", "centralized", "nominal"], 1000)
    names = [(c["n"], c["controller"], c["recording"]) for c in cases]
    assert (10, "distributed", True) in names and (10000, "distributed", True) in names
    assert (10, "centralized", False) in names and (10000, "centralized", False) not in names
    assert sum(1 for c in cases if c["recording"]) == 2


def test_circle_10000_is_the_same_density():
    s, g = bench.circle_tiles(10000)
    assert s.shape == (10000, 2)
    side = np.ptp(s[:, 0]) + 2 * bench.CIRCLE_RADIUS
    assert abs(10000 / side ** 2 - 0.1) < 0.01  # 0.1 robot per m^2, as at N = 100 and 1000
    scene = bench.case_scene("holonomic", 10000, duration=0.02)
    assert scene.n_agents == 10000 and scene.name == "circle_10000"


def test_bench_cli_prints_parts_and_ratios(tmp_path, capsys):
    from ftcbf_mj.cli import main

    out = tmp_path / "b.json"
    rc = main(["bench", "--sizes", "10", "--kinds", "holonomic", "--controllers", "distributed,nominal",
               "--engine", "ideal", "--duration", "0.2", "--json", str(out), "--quiet"])
    assert rc == 0
    text = capsys.readouterr().out
    for word in ("nbr", "asm", "phys", "metr", "rec", "whole/nominal", "ctrl/orca", "rec on/off"):
        assert word in text
    rows = json.loads(out.read_text())
    assert {(r["controller"], r["recording"]) for r in rows} == {("distributed", False), ("nominal", False),
                                                                  ("distributed", True)}
    for r in rows:
        assert "error" not in r and r["steps"] == 20
        parts = sum(r[f"{p}_us"] for p in bench.PARTS) + r["other_us"] + r["setup_us"]
        assert abs(parts - r["total_us"]) < 1e-6 * max(1.0, r["total_us"])
    rec = [r for r in rows if r["recording"]][0]
    assert rec["recording_us"] > 0 and rec["rrd_mb"] > 0


def test_run_case_loads_the_kernels_before_it_times_the_run(monkeypatch):
    """As ``ftcbf-mj run`` does: a kernel's first-call load must not land in a part timer."""
    calls = []
    real_simulate = bench.simulate
    monkeypatch.setattr(bench, "warm_up", lambda: calls.append("warm_up") or 0.0)
    monkeypatch.setattr(bench, "simulate", lambda *a, **k: calls.append("simulate") or real_simulate(*a, **k))
    row = bench.run_case("holonomic", 10, "nominal", engine="ideal", duration=0.1)
    assert calls == ["warm_up", "simulate"]
    assert row["kernel_load_s"] >= 0.0 and row["cpu_s"] > 0.0
