"""Shipped scenes and sweeps by name outside the CLI: load_scene, sweep files, the catalog's sweep half.

(tests/test_catalog.py covers resolve_scene itself and a regular install.)
"""

from __future__ import annotations

import tomllib
from pathlib import Path

import pytest

import ftcbf_mj as fm
from ftcbf_mj import catalog
from ftcbf_mj.errors import SceneError
from ftcbf_mj.experiments.sweep import load_sweep

REPO = Path(__file__).resolve().parents[1]
PAPER = REPO / "scenes" / "paper_antipodal.toml"
MINE = "duration = 2\n[[agents]]\nstart = [0, 0]\ngoal = [1, 0]\n"


@pytest.fixture
def cwd(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Path:
    monkeypatch.chdir(tmp_path)
    return tmp_path


@pytest.mark.parametrize("ref", ["paper_antipodal", "paper_antipodal.toml", Path("paper_antipodal")])
def test_load_scene_by_name_outside_the_clone(ref: str | Path, cwd: Path) -> None:
    scene = fm.load_scene(ref)
    assert scene.source == str(PAPER)
    assert scene.text == PAPER.read_text()
    assert scene.n_agents == 10


def test_load_scene_a_file_wins_and_toml_text_is_still_text(cwd: Path) -> None:
    (cwd / "paper_antipodal.toml").write_text(MINE)
    assert fm.load_scene("paper_antipodal.toml").n_agents == 1
    assert fm.load_scene(MINE).n_agents == 1  # a string holding TOML is parsed, not looked up
    with pytest.raises(SceneError, match=r"did you mean 'paper_antipodal'"):
        fm.load_scene("paper_antipodl")


def test_exported_names() -> None:
    assert {"resolve_scene", "shipped_scenes"} <= set(fm.__all__)
    assert fm.resolve_scene("paper_antipodal") == PAPER
    assert [s.name for s in fm.shipped_scenes()] == sorted(p.stem for p in (REPO / "scenes").glob("*.toml"))


def test_a_sweep_names_its_scene_by_name(tmp_path: Path) -> None:
    sweep = tmp_path / "s.toml"
    sweep.write_text('scene = "paper_antipodal"\nseeds = [1, 2]\n[set]\nengine = "ideal"\n')
    plan = load_sweep(sweep)
    assert plan.scene_path == str(PAPER) and plan.scene_text == PAPER.read_text()
    assert len(plan.runs) == 2


def test_a_sweep_scene_path_beside_the_sweep_file_wins_over_the_name(tmp_path: Path) -> None:
    (tmp_path / "paper_antipodal").write_text(MINE)
    sweep = tmp_path / "s.toml"
    sweep.write_text('scene = "paper_antipodal"\n')
    assert load_sweep(sweep).scene_text == MINE


def test_a_missing_sweep_scene_says_where_it_looked(tmp_path: Path) -> None:
    sweep = tmp_path / "s.toml"
    sweep.write_text('scene = "paper_antipodl"\n')
    with pytest.raises(SceneError) as info:
        load_sweep(sweep)
    msg = str(info.value)
    assert msg.startswith(f"{sweep}: scene: no such scene file 'paper_antipodl' in {tmp_path} or shipped scene "
                          "(did you mean 'paper_antipodal'?)")
    assert "\n" not in msg


def test_sweep_keys_are_checked_first_with_a_did_you_mean(tmp_path: Path) -> None:
    sweep = tmp_path / "s.toml"
    sweep.write_text('secne = "paper_antipodal"\n')  # the required key misspelled
    with pytest.raises(SceneError, match=r": secne: unknown key \(did you mean 'scene'\?\)$"):
        load_sweep(sweep)


def test_shipped_sweeps_by_name(cwd: Path) -> None:
    files = sorted((REPO / "scenes" / "sweeps").glob("*.toml"))
    assert catalog.shipped_sweep_names() == [f.stem for f in files]
    for f in files:
        assert catalog.resolve_sweep(f.stem) == f
        plan = load_sweep(f.stem)
        assert plan.source == str(f) and plan.runs
        scene_key = tomllib.loads(f.read_text())["scene"]
        assert [s.scene for s in catalog.shipped_sweeps() if s.name == f.stem] == [scene_key]
    with pytest.raises(SceneError, match=r"no such sweep file or shipped sweep \(did you mean 'smoke'\?\)"):
        catalog.resolve_sweep("smok")


def test_shipped_file_and_listing() -> None:
    assert catalog.shipped_file("paper_antipodal") == PAPER
    assert catalog.shipped_file("smoke.toml") == REPO / "scenes" / "sweeps" / "smoke.toml"
    with pytest.raises(SceneError, match="no shipped scene or sweep of that name"):
        catalog.shipped_file("nothing")
    lines = catalog.listing()
    for info in catalog.shipped_scenes():
        assert any(line.split()[:1] == [info.name] and info.description in line for line in lines)
