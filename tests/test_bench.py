"""The bench: scenes, baselines and the CLI table (tiny cases; speed is never asserted)."""

from __future__ import annotations

import json

import numpy as np
import pytest

from ftcbf_mj.experiments import bench
from ftcbf_mj.scene import build_scene, load_scene
from ftcbf_mj.simulation import simulate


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


@pytest.mark.parametrize("controller", ["centralized", "orca"])
def test_baselines_run_in_the_same_loop(controller):
    if controller == "orca":
        pytest.importorskip("pyrvo")
    scene = build_scene(bench.scene_dict("t", n=10, duration=0.3))
    data = simulate(scene, engine="ideal", controller=controller)
    assert data.steps_done == 30
    assert np.all(np.isfinite(data.command))
    assert np.all(np.abs(data.command) <= 10.0 + 1e-6)  # inside the input box


def test_centralized_keeps_its_pair_rows():
    scene = build_scene(bench.scene_dict("t", n=10, duration=1.5))
    data = simulate(scene, engine="ideal", controller="centralized")
    assert np.nanmin(data.min_distance) >= 0.5


def test_unknown_controller_is_an_error():
    scene = build_scene(bench.scene_dict("t", n=10, duration=0.1))
    with pytest.raises(ValueError, match="unknown controller"):
        simulate(scene, engine="ideal", controller="nope")


def test_bench_cli_prints_a_table(tmp_path, capsys):
    from ftcbf_mj.cli import main

    out = tmp_path / "b.json"
    rc = main(["bench", "--sizes", "10", "--kinds", "holonomic", "--controllers", "distributed",
               "--engine", "ideal", "--duration", "0.2", "--json", str(out), "--quiet"])
    assert rc == 0
    text = capsys.readouterr().out
    assert "distributed" in text and "ctrl" in text and "dmin" in text
    rows = json.loads(out.read_text())
    assert rows[0]["n"] == 10 and rows[0]["controller_us"] > 0 and "error" not in rows[0]
