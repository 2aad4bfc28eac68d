"""pytest plugin (registered through the ``pytest11`` entry point): safety tests for your own scenes.

* ``ftcbf_run`` (session fixture): a function ``ftcbf_run(scene, engine=..., overrides=..., seed=...)``
  that runs a scene once per test session and returns the cached :class:`ftcbf_mj.Result`, so
  several assertions on one run cost one simulation.
* ``@pytest.mark.ftcbf_scene("path.toml", engine=None, overrides=None, seed=None)`` with the
  ``ftcbf_result`` fixture: the marked scene's result.
* ``pytest --ftcbf-scenes DIR``: every ``*.toml`` scene in DIR (and its subfolders) becomes a
  test that checks what ``ftcbf-mj run --check`` checks: no pair under d_s, no contacts, no
  safe-set exit, every agent at its goal by its fixed time, inputs within limits (pairs of two
  agents that both ignore others are checked too, as `--check` does).
  ``--ftcbf-engine`` picks the engine, ``--ftcbf-margin`` adds a margin to d_s.

Collection with ``--ftcbf-scenes``: without test paths on the command line, the session collects
the scene files of the given folders ONLY (they replace pytest's default of ``testpaths`` or the
current folder, and other files inside them are not collected); with test paths named too
(``pytest tests/ --ftcbf-scenes DIR``) both are collected.

Importing this module is cheap: it reaches the simulator through the lazy ``ftcbf_mj`` names, so
the simulator is imported only when a fixture or scene check runs.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import pytest

import ftcbf_mj as fm
from .errors import FtcbfError


_SCENE_DIRS = pytest.StashKey[list[Path]]()  # the --ftcbf-scenes folders, resolved
_SCENES_ONLY = pytest.StashKey[bool]()  # True: no test paths were named, collect the scene folders only


def pytest_addoption(parser: pytest.Parser) -> None:
    group = parser.getgroup("ftcbf-mj", "ftcbf-mj scene safety checks")
    group.addoption("--ftcbf-scenes", action="append", default=[], metavar="DIR",
                    help="check every *.toml scene in DIR (safe, arrives, no contacts, inputs within limits)")
    group.addoption("--ftcbf-engine", default=None, choices=("mujoco", "ideal"),
                    help="engine for ftcbf scene checks (default: each scene's own)")
    group.addoption("--ftcbf-margin", type=float, default=0.0, help="extra margin over d_s in scene checks (m)")


def pytest_configure(config: pytest.Config) -> None:
    config.addinivalue_line(
        "markers", "ftcbf_scene(path, engine=None, overrides=None, seed=None): scene for the ftcbf_result fixture")
    dirs = _scene_dirs(config)
    config.stash[_SCENE_DIRS] = dirs
    if not dirs:
        return
    if config.args_source == pytest.Config.ArgsSource.ARGS:
        # the user named test paths too: collect those and the scene folders
        config.args += [str(d) for d in dirs if str(d) not in config.args]
    else:
        # no test paths named: the scene folders replace testpaths / the current folder
        config.args = [str(d) for d in dirs]
        config.args_source = pytest.Config.ArgsSource.ARGS
        config.stash[_SCENES_ONLY] = True


def _scene_dirs(config: pytest.Config) -> list[Path]:
    """The ``--ftcbf-scenes`` folders, absolute (relative ones are taken from the invocation folder)."""
    dirs = []
    for d in config.getoption("--ftcbf-scenes") or []:
        p = (config.invocation_params.dir / d).resolve()
        if not p.is_dir():
            raise pytest.UsageError(f"--ftcbf-scenes: {d} is not a folder")
        dirs.append(p)
    return dirs


def _in_scene_dirs(path: Path, dirs: list[Path]) -> bool:
    resolved = path.resolve()
    return any(resolved.parent == d or d in resolved.parents for d in dirs)


def pytest_ignore_collect(collection_path: Path, config: pytest.Config) -> bool | None:
    """In scenes-only mode, nothing but ``*.toml`` files is collected (no test modules of DIR)."""
    if not config.stash.get(_SCENES_ONLY, False) or collection_path.is_dir():
        return None
    return True if collection_path.suffix != ".toml" else None


def pytest_collect_file(file_path: Path, parent: pytest.Collector):
    if file_path.suffix != ".toml":
        return None
    if _in_scene_dirs(file_path, parent.config.stash.get(_SCENE_DIRS, [])):
        return SceneFile.from_parent(parent, path=file_path)
    return None


class SceneFile(pytest.File):
    def collect(self):
        yield SceneItem.from_parent(self, name=self.path.stem)


class SceneItem(pytest.Item):
    """One scene file checked like ``ftcbf-mj run --check``."""

    def runtest(self) -> None:
        cfg = self.config
        result = _cache(cfg).get(self.path, engine=cfg.getoption("--ftcbf-engine"))
        self.user_properties.append(("min_pair_distance_m", result.summary["min_pair_distance_m"]))
        margin = float(cfg.getoption("--ftcbf-margin") or 0.0)
        errors = []
        for check in (lambda: fm.assert_safe(result, margin=margin),
                      lambda: fm.assert_no_contacts(result),
                      lambda: fm.assert_clear_of_obstacles(result),
                      lambda: fm.assert_in_safe_sets(result),
                      lambda: fm.assert_arrives(result),
                      lambda: fm.assert_inputs_within_limits(result)):
            try:
                check()
            except AssertionError as exc:
                errors.append(str(exc))
        if errors:
            raise SceneCheckFailed(self.path, errors)

    def repr_failure(self, excinfo, style=None):
        if isinstance(excinfo.value, SceneCheckFailed):
            return f"{excinfo.value.path}:\n" + "\n".join(f"  - {e}" for e in excinfo.value.errors)
        if isinstance(excinfo.value, FtcbfError):
            return f"{self.path}: invalid scene: {excinfo.value}"
        return super().repr_failure(excinfo, style=style)

    def reportinfo(self):
        return self.path, 0, f"ftcbf scene {self.path.name}"


class SceneCheckFailed(Exception):
    def __init__(self, path: Path, errors: list[str]):
        super().__init__("; ".join(errors))
        self.path = path
        self.errors = errors


class _RunCache:
    """Results of this test session, keyed by scene and run options."""

    def __init__(self) -> None:
        self._results: dict[str, Any] = {}

    @staticmethod
    def _key(scene: Any, **options: Any) -> str | None:
        if isinstance(scene, (str, Path)):
            s = str(Path(scene).resolve()) if str(scene).endswith(".toml") else str(scene)
        elif isinstance(scene, dict):
            s = json.dumps(scene, sort_keys=True, default=str)
        else:
            return None  # Scene objects and callables: not cached
        for v in options.values():
            if callable(v) or (isinstance(v, (list, tuple)) and any(callable(x) or hasattr(x, "value") for x in v)):
                return None
        return s + "|" + json.dumps(options, sort_keys=True, default=str)

    def get(self, scene: Any, **options: Any):
        key = self._key(scene, **options)
        if key is not None and key in self._results:
            return self._results[key]
        result = fm.run(scene, **{k: v for k, v in options.items() if v is not None})
        if key is not None:
            self._results[key] = result
        return result


def _cache(config: pytest.Config) -> _RunCache:
    cache = getattr(config, "_ftcbf_cache", None)
    if cache is None:
        cache = _RunCache()
        config._ftcbf_cache = cache  # type: ignore[attr-defined]
    return cache


@pytest.fixture(scope="session")
def ftcbf_run(pytestconfig: pytest.Config):
    """``ftcbf_run(scene, engine=None, overrides=None, seed=None, solver=None, recording=False, out_dir=None)``.

    Runs a scene (path, TOML string or dict) once per session and returns its cached Result.
    """

    def runner(scene, *, engine: str | None = None, overrides: dict | None = None, seed: int | None = None,
               solver: str | None = None, recording: bool = False, out_dir: str | Path | None = None, **extra):
        return _cache(pytestconfig).get(scene, engine=engine or pytestconfig.getoption("--ftcbf-engine"),
                                        overrides=overrides, seed=seed, solver=solver,
                                        recording=recording if out_dir is not None else False,
                                        out_dir=str(out_dir) if out_dir is not None else None, **extra)

    return runner


@pytest.fixture
def ftcbf_result(request: pytest.FixtureRequest, ftcbf_run):
    """The result of the scene named by the test's ``@pytest.mark.ftcbf_scene(...)`` marker."""
    marker = request.node.get_closest_marker("ftcbf_scene")
    if marker is None or not marker.args:
        raise pytest.UsageError("ftcbf_result needs @pytest.mark.ftcbf_scene('path/to/scene.toml', ...)")
    return ftcbf_run(marker.args[0], **marker.kwargs)
