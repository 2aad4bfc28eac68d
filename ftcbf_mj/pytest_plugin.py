"""pytest plugin (registered through the ``pytest11`` entry point): safety tests for your own scenes.

* ``ftcbf_run`` (session fixture): a function ``ftcbf_run(scene, engine=..., overrides=..., seed=...)``
  that runs a scene once per test session and returns the cached :class:`ftcbf_mj.Result`, so
  several assertions on one run cost one simulation.
* ``@pytest.mark.ftcbf_scene("path.toml", engine=None, overrides=None, seed=None)`` with the
  ``ftcbf_result`` fixture: the marked scene's result.
* ``pytest --ftcbf-scenes DIR``: every ``*.toml`` scene in DIR becomes a test that checks
  what ``ftcbf-mj run --check`` checks: no pair under d_s, no contacts, no
  safe-set exit, every agent at its goal by its fixed time, inputs within limits (pairs of two
  agents that both ignore others are checked too, as `--check` does).
  ``--ftcbf-engine`` picks the engine, ``--ftcbf-margin`` adds a margin to d_s.

Importing this module is cheap: the simulator is imported only when a fixture runs.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import pytest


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
    for d in config.getoption("--ftcbf-scenes") or []:
        p = Path(d)
        if not p.is_dir():
            raise pytest.UsageError(f"--ftcbf-scenes: {d} is not a folder")
        if str(p) not in config.args:
            config.args.append(str(p))


def _scene_dirs(config: pytest.Config) -> list[Path]:
    return [Path(d).resolve() for d in (config.getoption("--ftcbf-scenes") or [])]


def pytest_collect_file(file_path: Path, parent: pytest.Collector):
    if file_path.suffix != ".toml":
        return None
    dirs = _scene_dirs(parent.config)
    resolved = file_path.resolve()
    if any(resolved.parent == d or d in resolved.parents for d in dirs):
        return SceneFile.from_parent(parent, path=file_path)
    return None


class SceneFile(pytest.File):
    def collect(self):
        yield SceneItem.from_parent(self, name=self.path.stem)


class SceneItem(pytest.Item):
    """One scene file checked like ``ftcbf-mj run --check``."""

    def runtest(self) -> None:
        from . import assertions as A
        from .api import run

        cfg = self.config
        result = _cache(cfg).get(self.path, engine=cfg.getoption("--ftcbf-engine"))
        self.user_properties.append(("min_pair_distance_m", result.summary["min_pair_distance_m"]))
        margin = float(cfg.getoption("--ftcbf-margin") or 0.0)
        errors = []
        for check in (lambda: A.assert_safe(result, margin=margin),
                      lambda: A.assert_no_contacts(result),
                      lambda: A.assert_in_safe_sets(result),
                      lambda: A.assert_arrives(result),
                      lambda: A.assert_inputs_within_limits(result)):
            try:
                check()
            except AssertionError as exc:
                errors.append(str(exc))
        del run
        if errors:
            raise SceneCheckFailed(self.path, errors)

    def repr_failure(self, excinfo, style=None):
        if isinstance(excinfo.value, SceneCheckFailed):
            return f"{excinfo.value.path}:\n" + "\n".join(f"  - {e}" for e in excinfo.value.errors)
        from .errors import FtcbfError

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
        from .api import run

        key = self._key(scene, **options)
        if key is not None and key in self._results:
            return self._results[key]
        result = run(scene, **{k: v for k, v in options.items() if v is not None})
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
