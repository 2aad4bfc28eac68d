"""Shipped scenes by name (ftcbf_mj.catalog): resolution, listing, and a regular (non-editable) install."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import textwrap
import zipfile
from pathlib import Path

import pytest

import ftcbf_mj as fm
from ftcbf_mj import catalog
from ftcbf_mj.errors import SceneError

REPO = Path(__file__).resolve().parents[1]
CHECKOUT_SCENES = sorted(p.stem for p in (REPO / "scenes").glob("*.toml"))


def test_the_checkout_scenes_folder_is_found() -> None:
    assert catalog.scenes_dir() == REPO / "scenes"
    assert catalog.shipped_names() == CHECKOUT_SCENES
    assert "paper_antipodal" in CHECKOUT_SCENES


@pytest.mark.parametrize("name", ["paper_antipodal", "paper_antipodal.toml"])
def test_a_shipped_name_resolves_with_or_without_suffix(name: str, tmp_path: Path,
                                                        monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.chdir(tmp_path)
    assert catalog.resolve_scene(name) == REPO / "scenes" / "paper_antipodal.toml"


def test_an_existing_file_wins_over_a_shipped_name(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.chdir(tmp_path)
    (tmp_path / "paper_antipodal.toml").write_text("name = 'mine'\n")
    (tmp_path / "paper_antipodal").write_text("name = 'mine too'\n")
    assert catalog.resolve_scene("paper_antipodal.toml") == Path("paper_antipodal.toml")
    assert catalog.resolve_scene("paper_antipodal") == Path("paper_antipodal")
    assert catalog.resolve_scene(tmp_path / "paper_antipodal.toml") == tmp_path / "paper_antipodal.toml"


def test_a_folder_of_that_name_does_not_hide_the_shipped_scene(tmp_path: Path,
                                                               monkeypatch: pytest.MonkeyPatch) -> None:
    # `ftcbf-mj run paper_antipodal --out paper_antipodal` leaves such a folder behind.
    monkeypatch.chdir(tmp_path)
    (tmp_path / "paper_antipodal").mkdir()
    assert catalog.resolve_scene("paper_antipodal") == REPO / "scenes" / "paper_antipodal.toml"


def test_an_unknown_name_lists_the_shipped_scenes_with_a_did_you_mean(tmp_path: Path,
                                                                      monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.chdir(tmp_path)
    with pytest.raises(SceneError) as info:
        catalog.resolve_scene("paper_antipodl")
    message = str(info.value)
    assert message.startswith("paper_antipodl: no such scene file or shipped scene (did you mean 'paper_antipodal'?)")
    assert "\n" not in message
    for name in CHECKOUT_SCENES:
        assert name in message
    with pytest.raises(SceneError) as info:
        catalog.resolve_scene("zzz_nothing_like_it")
    assert "did you mean" not in str(info.value)
    assert "shipped scenes: " + ", ".join(CHECKOUT_SCENES) in str(info.value)


def test_a_missing_path_says_so_and_points_at_the_shipped_name(tmp_path: Path,
                                                               monkeypatch: pytest.MonkeyPatch) -> None:
    # The README's old `scenes/paper_antipodal.toml`, typed outside the clone.
    monkeypatch.chdir(tmp_path)
    with pytest.raises(SceneError) as info:
        catalog.resolve_scene("scenes/paper_antipodal.toml")
    assert str(info.value) == ("scenes/paper_antipodal.toml: no such scene file; the shipped scene of that name "
                               "is reached by its name alone: 'paper_antipodal'")
    with pytest.raises(SceneError, match=r"^elsewhere/mine.toml: no such scene file$"):
        catalog.resolve_scene("elsewhere/mine.toml")
    with pytest.raises(SceneError, match="is a folder, not a scene file"):
        catalog.resolve_scene(str(tmp_path))


def test_an_empty_name_is_a_scene_error() -> None:
    with pytest.raises(SceneError, match="empty scene name; shipped scenes: "):
        catalog.resolve_scene("  ")


@pytest.mark.parametrize(("text", "reference"), [
    ("paper_antipodal", True), ("paper_antipodal.toml", True), ("scenes/paper_antipodal.toml", True),
    ("C:\\scenes\\my scene.toml", True), ('duration = 5', False), ('name = "x"\nduration = 5', False),
    ("", False), ("   ", False),
])
def test_a_scene_reference_is_told_from_toml_text(text: str, reference: bool) -> None:
    assert catalog.is_scene_reference(text) is reference


def test_shipped_scenes_match_what_load_scene_builds() -> None:
    infos = catalog.shipped_scenes()
    assert [i.name for i in infos] == CHECKOUT_SCENES  # the sweep files of scenes/sweeps are not scenes
    for info in infos:
        assert info.path == REPO / "scenes" / f"{info.name}.toml"
        assert info.description and "\n" not in info.description
        scene = fm.load_scene(info.path)
        assert info.n_agents == scene.n_agents, info.name
        assert info.duration == scene.duration, info.name


def test_scene_info_reads_the_description_key_else_the_first_comment(tmp_path: Path) -> None:
    keyed = tmp_path / "keyed.toml"
    keyed.write_text('# a comment\ndescription = "  two   robots "\nduration = 3\n'
                     "[[agents]]\nstart = [0, 0]\ngoal = [1, 0]\n[[agents]]\nstart = [0, 2]\ngoal = [1, 2]\n")
    commented = tmp_path / "commented.toml"
    commented.write_text("\n#   Twelve robots in a fleet.\n# more words\n"
                         "[[fleet]]\nlayout = 'antipodal'\ncount = 7\n[[fleet]]\nlayout = 'random'\ncount = 5\n")
    bare = tmp_path / "bare.toml"
    bare.write_text("duration = 1.5\n# a late comment\n")
    assert catalog.scene_info(keyed) == catalog.SceneInfo("keyed", keyed, "two robots", 2, 3.0)
    assert catalog.scene_info(commented) == catalog.SceneInfo("commented", commented, "Twelve robots in a fleet.",
                                                              12, None)
    assert catalog.scene_info(bare) == catalog.SceneInfo("bare", bare, "", 0, 1.5)
    broken = tmp_path / "broken.toml"
    broken.write_text("duration = = 3\n")
    with pytest.raises(SceneError, match="broken.toml: not valid TOML"):
        catalog.scene_info(broken)


def test_listing_does_not_import_the_simulator() -> None:
    code = ("import sys, ftcbf_mj.catalog as c; c.shipped_scenes(); c.resolve_scene('paper_antipodal'); "
            "heavy = [m for m in ('numpy', 'ftcbf_mj.scene', 'mujoco', 'rerun') if m in sys.modules]; "
            "print(heavy)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True,
                         env={**os.environ, "PYTHONPATH": str(REPO)}, cwd=REPO)
    assert out.stdout.strip() == "[]"


def _copy_checkout(dest: Path) -> Path:
    src = dest / "src"
    shutil.copytree(REPO, src, ignore=shutil.ignore_patterns(
        ".git", "build", "dist", "*.egg-info", "__pycache__", ".pytest_cache", "runs", "out", "*.rrd"))
    return src


@pytest.mark.slow
def test_a_regular_install_resolves_shipped_scenes_outside_the_clone(tmp_path: Path) -> None:
    """Build the wheel, install it (no dependencies) into a fresh venv, resolve a name from elsewhere."""
    src = _copy_checkout(tmp_path)
    # no PYTHONPATH: it would make pip and the fresh venv see the checkout's package
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "FTCBF_MJ_ASSETS")}
    wheels = tmp_path / "whl"
    build = subprocess.run([sys.executable, "-m", "pip", "wheel", "--no-deps", "-q", "-w", str(wheels), str(src)],
                           capture_output=True, text=True, timeout=300, env=env)
    assert build.returncode == 0, build.stdout + build.stderr
    (wheel,) = wheels.glob("ftcbf_mj-*.whl")
    with zipfile.ZipFile(wheel) as zf:
        shipped = set(zf.namelist())
    modules = {p.relative_to(src).as_posix() for p in (src / "ftcbf_mj").rglob("*.py")}
    assert not modules - shipped, "modules missing from the wheel (pyproject's packages list)"
    assert any(name.endswith(".dist-info/licenses/LICENSE") or name.endswith(".dist-info/LICENSE")
               for name in shipped), "LICENSE missing from the wheel"
    venv = tmp_path / "venv"
    subprocess.run([sys.executable, "-m", "venv", "--without-pip", str(venv)], check=True, timeout=120)
    python = venv / ("Scripts/python.exe" if os.name == "nt" else "bin/python")
    install = subprocess.run([sys.executable, "-m", "pip", "--python", str(python), "install", "-q", "--no-deps",
                              str(wheel)], capture_output=True, text=True, timeout=300, env=env)
    assert install.returncode == 0, install.stdout + install.stderr
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    code = textwrap.dedent("""
        import ftcbf_mj.catalog as c, ftcbf_mj.assets_path as a
        print(c.resolve_scene("paper_antipodal"))
        print(",".join(s.name for s in c.shipped_scenes()))
        print(a.arena_xml())
    """)
    run = subprocess.run([str(python), "-c", code], capture_output=True, text=True, cwd=elsewhere, env=env,
                         timeout=120)
    assert run.returncode == 0, run.stderr
    scene_path, names, arena = run.stdout.splitlines()
    package = Path(scene_path).parents[1]
    assert (package.name, package.parent.name) == ("ftcbf_mj", "site-packages"), scene_path
    assert Path(scene_path).is_relative_to(venv), scene_path  # the wheel's copy, not the checkout's
    assert Path(scene_path).read_bytes() == (REPO / "scenes" / "paper_antipodal.toml").read_bytes()
    assert names.split(",") == CHECKOUT_SCENES
    assert Path(arena).is_relative_to(venv), arena
