"""experiments/bench.py: the bench scenes and the CLI table (tiny cases; speed is never asserted).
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
