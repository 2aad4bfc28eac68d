"""The sweep file: read it, validate every run's scene, and give each run its id.

The file format is in the package docstring (:mod:`ftcbf_mj.experiments.sweep`).  A run's id
is ``sha1(base scene text hash, the run's overrides (seed included), code_fingerprint())``,
12 hex digits: it does not depend on the grid's order or on the other runs, and it changes
when the package's code or robot models change (a resumed sweep re-runs instead of mixing
old and new results).
"""

from __future__ import annotations

import copy
import hashlib
import itertools
import json
import re
import tomllib
import warnings
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Mapping

from ...assets_path import assets_dir
from ...catalog import resolve_scene, resolve_sweep
from ...errors import SceneError, unknown_key
from ...scene import apply_overrides, build_scene

SWEEP_KEYS = ("scene", "seeds", "recording", "description", "name", "set", "grid")


@dataclass(frozen=True)
class RunSpec:
    """One planned run: its place in the sweep, its id, and its overrides."""

    index: int
    run_id: str
    values: dict  # swept key -> value
    seed: int
    overrides: dict  # [set] + values + seed, as applied to the base scene


@dataclass(frozen=True)
class Sweep:
    """A validated sweep: the base scene, the fixed overrides, the grid, and every planned run."""

    source: str  # the sweep file (or "<dict>")
    scene_path: str  # the base scene file, resolved (each run's scene_file)
    scene_text: str
    fixed: dict
    grid: dict
    seeds: tuple[int, ...]
    recording: bool
    runs: tuple[RunSpec, ...] = field(default=())
    description: str = ""


def _bad(src: str, key: str, problem: str) -> SceneError:
    return SceneError(src, key, problem)


def _is_seed(v: Any) -> bool:
    return isinstance(v, int) and not isinstance(v, bool) and v >= 0


def one_line(text: str) -> str:
    """``text`` on one line (runs of white space as one space)."""
    return " ".join(str(text).split())


def show_value(v: Any) -> str:
    """A sweep value as the sweep file spells it (strings and lists as JSON)."""
    return json.dumps(v) if isinstance(v, (str, list, dict)) else repr(v)


def load_sweep(source: str | Path | Mapping[str, Any], *, base_dir: str | Path | None = None) -> Sweep:
    """Read and fully validate a sweep (file path, shipped sweep name, or dict): every run's scene is built here.

    ``base_dir`` resolves a relative ``scene`` (default: the sweep file's folder, or the
    current folder for a dict); a ``scene`` that is no file there is looked up among the
    shipped scenes by name.  Raises :class:`SceneError` (one line) on any problem.
    """
    if isinstance(source, Mapping):
        data, src = copy.deepcopy(dict(source)), "<dict>"
        base = Path(base_dir) if base_dir is not None else Path.cwd()
    else:
        path = resolve_sweep(source)
        src = str(path)
        try:
            data = tomllib.loads(path.read_text(encoding="utf-8"))
        except tomllib.TOMLDecodeError as exc:
            raise _bad(src, "", f"not valid TOML: {one_line(exc)}") from None
        except (OSError, UnicodeDecodeError) as exc:
            raise _bad(src, "", f"cannot read: {one_line(exc)}") from None
        base = Path(base_dir) if base_dir is not None else path.parent
    for key in data:  # unknown keys first: a misspelled 'scene' is named as such, not as missing
        if key not in SWEEP_KEYS:
            raise _bad(src, key, unknown_key(key, SWEEP_KEYS))
    scene_rel = data.get("scene")
    if not isinstance(scene_rel, str) or not scene_rel.strip():
        raise _bad(src, "scene", f"must be the base scene: a path relative to this file or a shipped scene's name, "
                                 f"got {show_value(scene_rel)}")
    try:
        scene_file = resolve_scene(scene_rel, base_dir=base)
    except SceneError as exc:
        raise _bad(src, "scene", exc.problem) from None
    try:
        scene_text = scene_file.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise _bad(str(scene_file), "", f"cannot read: {one_line(exc)}") from None
    try:
        scene_data = tomllib.loads(scene_text)
    except tomllib.TOMLDecodeError as exc:
        raise _bad(str(scene_file), "", f"not valid TOML: {one_line(exc)}") from None

    fixed = data.get("set", {})
    if not isinstance(fixed, dict):
        raise _bad(src, "set", "must be a table of dotted keys -> values")
    fixed = _flatten_keys(fixed)
    grid = data.get("grid", {})
    if not isinstance(grid, dict):
        raise _bad(src, "grid", "must be a table of dotted keys -> lists of values")
    grid = _flatten_keys(grid, leaf_lists=True)
    for key, values in grid.items():
        if not isinstance(values, list) or not values:
            raise _bad(src, f"grid.{key}", f"must be a non-empty list of values, got {show_value(values)}")
        if len({json.dumps(v, sort_keys=True) for v in values}) != len(values):
            raise _bad(src, f"grid.{key}", f"has repeated values: {show_value(values)}")
        if key in fixed:
            raise _bad(src, f"grid.{key}", "is also in [set]: keep it in one place")
    for key in list(fixed) + list(grid):
        if key == "seed":
            raise _bad(src, "seed", "use the top-level 'seeds = [...]' list, not a 'seed' override")
    seeds = data.get("seeds")
    if seeds is None:
        seed0 = scene_data.get("seed", 0)
        seeds = [seed0] if _is_seed(seed0) else [0]
    if not isinstance(seeds, list) or not seeds or not all(_is_seed(s) for s in seeds):
        raise _bad(src, "seeds", f"must be a non-empty list of integers >= 0, got {show_value(seeds)}")
    if len(set(seeds)) != len(seeds):
        raise _bad(src, "seeds", f"has repeated seeds: {seeds}")
    recording = data.get("recording", False)
    if not isinstance(recording, bool):
        raise _bad(src, "recording", f"must be true or false, got {show_value(recording)}")
    description = data.get("description", data.get("name", ""))

    scene_hash = hashlib.sha1(scene_text.encode("utf-8")).hexdigest()
    runs = []
    seen: dict[str, int] = {}
    warned: set = set()
    keys = list(grid)
    for values in itertools.product(*(grid[k] for k in keys)):
        point = dict(zip(keys, values))
        for seed in seeds:
            ov = {**fixed, **point, "seed": seed}
            where = ", ".join(f"{k}={show_value(v)}" for k, v in point.items()) or "base"
            try:
                with warnings.catch_warnings(record=True) as caught:
                    warnings.simplefilter("always")
                    build_scene(apply_overrides(scene_data, ov, src), str(scene_file), scene_text)
                for w in caught:  # one copy of each warning, not one per run
                    key = (w.category, re.sub(r"[0-9.]+", "#", str(w.message)))  # not per seed either
                    if key not in warned:
                        warned.add(key)
                        warnings.warn_explicit(w.message, w.category, w.filename, w.lineno)
            except SceneError as exc:
                raise _bad(src, "", f"run ({where}, seed {seed}): {one_line(exc)}") from None
            run_id = _run_id(scene_hash, ov)
            if run_id in seen:  # e.g. 1 and 1.0 in one list
                raise _bad(src, "grid", f"runs {seen[run_id]} and {len(runs)} are the same run ({where})")
            seen[run_id] = len(runs)
            runs.append(RunSpec(index=len(runs), run_id=run_id, values=point, seed=seed, overrides=ov))
    return Sweep(source=src, scene_path=str(scene_file), scene_text=scene_text, fixed=fixed, grid=grid,
                 seeds=tuple(seeds), recording=recording, runs=tuple(runs), description=str(description))


def _flatten_keys(table: dict, prefix: str = "", leaf_lists: bool = False) -> dict:
    """``{"controller": {"mu": [2, 3]}}`` and ``{"controller.mu": [2, 3]}`` mean the same."""
    out: dict = {}
    for k, v in table.items():
        key = f"{prefix}.{k}" if prefix else str(k)
        if isinstance(v, dict) and (leaf_lists or not _is_value_table(key)):
            out.update(_flatten_keys(v, key, leaf_lists))
        else:
            out[key] = v
    return out


def _is_value_table(key: str) -> bool:
    """Keys whose value is itself a table (set whole, not flattened)."""
    return key.split(".")[-1] in ("safe_ellipse", "safe_set", "robot_params", "box", "ellipse")


_CODE_FINGERPRINT: str | None = None


def code_fingerprint() -> str:
    """A hash of this package's sources and robot models: part of every run id, so a sweep resumed
    after the controller changed re-runs instead of mixing old and new results."""
    global _CODE_FINGERPRINT
    if _CODE_FINGERPRINT is None:
        root = Path(__file__).resolve().parents[2]  # the package: ftcbf_mj/experiments/sweep/plan.py
        files = sorted(root.rglob("*.py"))
        try:
            files += sorted(assets_dir().rglob("*.xml"))
        except FileNotFoundError:
            pass
        h = hashlib.sha1()
        for f in files:
            h.update(f.name.encode("utf-8"))
            h.update(f.read_bytes())
        _CODE_FINGERPRINT = h.hexdigest()
    return _CODE_FINGERPRINT


def _run_id(scene_hash: str, overrides: dict) -> str:
    blob = json.dumps({"scene": scene_hash, "overrides": overrides, "code": code_fingerprint()}, sort_keys=True,
                      separators=(",", ":"))
    return hashlib.sha1(blob.encode("utf-8")).hexdigest()[:12]
