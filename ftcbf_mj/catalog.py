"""The shipped scenes, by name.

Contract:

* :func:`scenes_dir` is the folder of shipped scenes: the copy inside the installed package
  (``ftcbf_mj/scenes``, a regular wheel install) or, failing that, the checkout's ``scenes/``
  (an editable install). This mirrors how :mod:`ftcbf_mj.assets_path` finds the MJCF assets.
* :func:`resolve_scene` turns what a user typed into a scene file: an existing file always wins
  (a folder does not count: ``run paper_antipodal --out paper_antipodal`` must keep working);
  otherwise a bare name, with or without ``.toml``, is looked up among the shipped scenes. Anything
  else raises :class:`~ftcbf_mj.errors.SceneError` with the shipped names and a "did you mean".
  ``base_dir`` makes a relative path relative to that folder (a sweep file's ``scene`` key).
* :func:`resolve_sweep` does the same for sweep files and the shipped ``sweeps/`` folder.
* :func:`is_scene_reference` tells a scene reference (a path or a name) from TOML text in a string.
* :func:`shipped_scenes` lists them with a one-line description, agent count and duration, read
  with :mod:`tomllib` only (the scene package is not imported, so listing is cheap and cannot fail
  on a scene the current code would reject); :func:`shipped_sweeps` lists the sweep files;
  :func:`listing` is what ``ftcbf-mj scenes`` prints and :func:`shipped_file` the file
  ``ftcbf-mj scenes NAME`` prints.
"""

from __future__ import annotations

import os
import tomllib
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from .errors import SceneError, did_you_mean

SUFFIX = ".toml"
SWEEPS = "sweeps"  # the shipped sweep files' folder, inside the scenes folder


@dataclass(frozen=True)
class SceneInfo:
    """One shipped scene: what ``ftcbf-mj scenes`` prints."""

    name: str  #: the file's stem, the name ``resolve_scene`` accepts
    path: Path  #: the scene file
    description: str  #: one line: the ``description`` key, else the file's first comment line, else ""
    n_agents: int  #: ``[[agents]]`` tables plus every ``[fleet]`` generator's ``count``
    duration: float | None  #: the ``duration`` key in seconds (None if the file has none)


def scenes_dir() -> Path:
    """The folder of shipped scenes; raises SceneError if neither location exists.

    Looked up in order: the copy shipped inside the package as ``ftcbf_mj/scenes`` (regular
    install); the checkout's ``scenes/`` beside the package (editable install).
    """
    here = Path(__file__).resolve().parent
    candidates = [here / "scenes", here.parent / "scenes"]
    for path in candidates:
        if path.is_dir() and any(path.glob(f"*{SUFFIX}")):
            return path
    raise SceneError("", "shipped scenes",
                     f"not found in {candidates[0]} nor {candidates[1]} (a broken install: reinstall ftcbf-mj)")


def shipped_names() -> list[str]:
    """The names of the shipped scenes, sorted."""
    return sorted(p.stem for p in scenes_dir().glob(f"*{SUFFIX}") if p.is_file())


def shipped_sweep_names() -> list[str]:
    """The names of the shipped sweep files (``sweeps/*.toml`` beside the scenes), sorted."""
    return sorted(p.stem for p in (scenes_dir() / SWEEPS).glob(f"*{SUFFIX}") if p.is_file())


def _is_bare_name(text: str) -> bool:
    """True for ``paper_antipodal`` or ``paper_antipodal.toml``; False for anything with a folder part."""
    return "\n" not in text and os.sep not in text and "/" not in text \
        and (os.altsep is None or os.altsep not in text) and text not in (".", "..")


def is_scene_reference(text: str) -> bool:
    """True if a string names a scene (a path or a shipped name) rather than holding TOML text.

    A reference is one line without ``=``: every scene in TOML has at least one ``key = value``.
    ``load_scene`` and the CLI use this to decide between :func:`resolve_scene` and parsing.
    """
    return bool(text.strip()) and "\n" not in text and "=" not in text


def resolve_scene(name_or_path: str | os.PathLike[str], *, base_dir: str | os.PathLike[str] | None = None) -> Path:
    """The scene file a user means by ``name_or_path``.

    1. An existing file at that path is returned as given (a path always wins over a name);
       with ``base_dir``, a relative path is taken from that folder.
    2. A bare name (no folder part), with or without ``.toml``, is a shipped scene:
       ``scenes_dir() / (name + ".toml")``.
    3. Anything else raises SceneError naming the shipped scenes (with a "did you mean" for a
       near miss); a missing path whose file name is a shipped scene points at that name.
    """
    return _resolve(name_or_path, base_dir, "scene", shipped_names, scenes_dir, "ftcbf-mj scenes")


def resolve_sweep(name_or_path: str | os.PathLike[str]) -> Path:
    """The sweep file a user means: an existing file, else a shipped sweep by name (as :func:`resolve_scene`)."""
    return _resolve(name_or_path, None, "sweep", shipped_sweep_names, lambda: scenes_dir() / SWEEPS,
                    "ftcbf-mj scenes")


def _resolve(name_or_path: str | os.PathLike[str], base_dir: str | os.PathLike[str] | None, what: str,
             names_of, folder_of, listing: str) -> Path:
    text = os.fspath(name_or_path)
    if not text.strip():
        raise SceneError("", what, f"empty {what} name; shipped {what}s: {', '.join(names_of())} (see `{listing}`)")
    given = Path(text)
    if base_dir is not None and not given.is_absolute():
        given = Path(base_dir) / given
    if given.is_file():
        return given
    stem = text[:-len(SUFFIX)] if text.endswith(SUFFIX) else text
    where = f" '{text}' in {base_dir}" if base_dir is not None and not Path(text).is_absolute() else ""
    if not _is_bare_name(text):
        problem = f"not a file (it is a folder, not a {what} file)" if given.is_dir() else f"no such {what} file{where}"
        try:
            names = names_of()
        except SceneError:
            names = []
        if given.stem in names and given.suffix in ("", SUFFIX):
            problem += f"; the shipped {what} of that name is reached by its name alone: '{given.stem}'"
        raise SceneError(text, "", problem)
    names = names_of()
    if stem in names:
        return folder_of() / f"{stem}{SUFFIX}"
    raise SceneError(text, "", f"no such {what} file{where} or shipped {what}{did_you_mean(stem, names)}; "
                               f"shipped {what}s: {', '.join(names)} (see `{listing}`)")


def _first_comment(text: str) -> str:
    for line in text.splitlines():
        stripped = line.strip()
        if not stripped:
            continue
        if stripped.startswith("#"):
            return stripped.lstrip("#").strip()
        return ""
    return ""


def _count_agents(data: dict[str, Any]) -> int:
    agents = data.get("agents", [])
    n = len(agents) if isinstance(agents, list) else 0
    fleet = data.get("fleet")
    fleets = fleet if isinstance(fleet, list) else [fleet] if isinstance(fleet, dict) else []
    for f in fleets:
        count = f.get("count") if isinstance(f, dict) else None
        if isinstance(count, int) and not isinstance(count, bool):
            n += count
    return n


def scene_info(path: Path) -> SceneInfo:
    """Read one scene file's name, description, agent count and duration (TOML only, no validation)."""
    try:
        text = path.read_text(encoding="utf-8")
        data = tomllib.loads(text)
    except (OSError, UnicodeDecodeError) as exc:
        raise SceneError(str(path), "", f"cannot read: {exc}") from None
    except tomllib.TOMLDecodeError as exc:
        raise SceneError(str(path), "", f"not valid TOML: {exc}") from None
    description = data.get("description")
    if not isinstance(description, str) or not description.strip():
        description = _first_comment(text)
    duration = data.get("duration")
    return SceneInfo(
        name=path.stem,
        path=path,
        description=" ".join(description.split()),
        n_agents=_count_agents(data),
        duration=float(duration) if isinstance(duration, (int, float)) and not isinstance(duration, bool) else None,
    )


def shipped_scenes() -> list[SceneInfo]:
    """Every shipped scene (not the sweep files in ``scenes/sweeps/``), sorted by name."""
    folder = scenes_dir()
    return [scene_info(folder / f"{name}{SUFFIX}") for name in shipped_names()]


@dataclass(frozen=True)
class SweepInfo:
    """One shipped sweep file: its name, file, first comment line and base scene."""

    name: str
    path: Path
    description: str
    scene: str  #: the ``scene`` key as written


def shipped_sweeps() -> list[SweepInfo]:
    """Every shipped sweep file, sorted by name (TOML only, no validation)."""
    out = []
    for name in shipped_sweep_names():
        path = scenes_dir() / SWEEPS / f"{name}{SUFFIX}"
        try:
            text = path.read_text(encoding="utf-8")
            data = tomllib.loads(text)
        except (OSError, UnicodeDecodeError, tomllib.TOMLDecodeError) as exc:
            raise SceneError(str(path), "", f"cannot read: {exc}") from None
        description = data.get("description")
        if not isinstance(description, str) or not description.strip():
            description = _first_comment(text)
        scene = data.get("scene")
        out.append(SweepInfo(name, path, " ".join(description.split()), scene if isinstance(scene, str) else ""))
    return out


def shipped_file(name: str) -> Path:
    """The shipped scene, else the shipped sweep, called ``name``; SceneError naming both lists if neither."""
    stem = name[:-len(SUFFIX)] if name.endswith(SUFFIX) else name
    if stem in shipped_names():
        return scenes_dir() / f"{stem}{SUFFIX}"
    if stem in shipped_sweep_names():
        return scenes_dir() / SWEEPS / f"{stem}{SUFFIX}"
    every = shipped_names() + shipped_sweep_names()
    raise SceneError("", name, f"no shipped scene or sweep of that name{did_you_mean(stem, every)}; scenes: "
                               f"{', '.join(shipped_names())}; sweeps: {', '.join(shipped_sweep_names())}")


def listing() -> list[str]:
    """The lines of ``ftcbf-mj scenes``: every shipped scene (size, description), then every sweep."""
    scenes = shipped_scenes()
    lines = [f"Shipped scenes (in {scenes_dir()}); run one with `ftcbf-mj run NAME --out DIR`:"]
    width = max((len(s.name) for s in scenes), default=0)
    for s in scenes:
        size = f"{s.n_agents:>4} agents" + (f", {s.duration:g} s" if s.duration is not None else "")
        lines.append(f"  {s.name:<{width}}  {size:<18}  {s.description}")
    sweeps = shipped_sweeps()
    if sweeps:
        lines.append(f"Shipped sweeps (in {scenes_dir() / SWEEPS}); run one with `ftcbf-mj sweep NAME --out DIR`:")
        width = max(len(w.name) for w in sweeps)
        lines += [f"  {w.name:<{width}}  {w.description}" for w in sweeps]
    lines.append("`ftcbf-mj scenes NAME > mine.toml` copies one to edit; a path always wins over a name.")
    return lines
