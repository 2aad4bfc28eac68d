"""The scene's ``[[obstacles]]`` array as shapes (:func:`obstacles_from_toml`), one-line SceneErrors.

Each entry has an optional unique ``name`` and exactly one shape table (``circle``, ``box`` or
``polygon``, :data:`SHAPE_KEYS`); the fields are checked by the shape validators of
:mod:`ftcbf_mj.obstacles`, and unknown keys get a did-you-mean.
"""

from __future__ import annotations

import difflib
from typing import Any

from .errors import SceneError
from .obstacles import Box, Circle, Obstacle, Polygon, convex_ccw, read_name, read_number, read_point, show, xy

SHAPE_KEYS = ("circle", "box", "polygon")
_ITEM_KEYS = ("name",) + SHAPE_KEYS
_FIELD_KEYS = {"circle": ("center", "radius"), "box": ("center", "size", "angle"), "polygon": ("points",)}


def obstacles_from_toml(items: Any, source: str) -> tuple[Obstacle, ...]:
    """The scene's ``[[obstacles]]`` array as shapes; SceneError naming the key on bad input.

    Each entry: optional ``name`` (unique) and exactly one of
    ``circle = { center = [x, y], radius = r }``,
    ``box = { center = [x, y], size = [w, h], angle = rad }`` (angle optional, 0) or
    ``polygon = { points = [[x, y], ...] }`` (convex, either orientation).
    """
    if items is None:
        return ()
    if not isinstance(items, list):
        raise SceneError(source, "obstacles", f"must be an array of tables ([[obstacles]] entries), got {show(items)}")
    out: list[Obstacle] = []
    names: dict[str, int] = {}
    for k, item in enumerate(items):
        path = f"obstacles[{k}]"
        if not isinstance(item, dict):
            raise SceneError(source, path, f"must be a table (a [[obstacles]] entry), got {show(item)}")
        _no_unknown(item, _ITEM_KEYS, source, path)
        shapes = [s for s in SHAPE_KEYS if s in item]
        if not shapes:
            raise SceneError(source, path, "needs exactly one shape: circle = { center, radius }, "
                                           "box = { center, size, angle } or polygon = { points }")
        if len(shapes) > 1:
            raise SceneError(source, path, f"has {' and '.join(shapes)}: give exactly one shape per "
                                           "[[obstacles]] entry (one entry per obstacle)")
        name = read_name(item.get("name"), source, f"{path}.name")
        if name is not None:
            if name in names:
                raise SceneError(source, f"{path}.name", f"{name!r} is already the name of obstacles[{names[name]}]: "
                                                         "names must be unique")
            names[name] = k
        kind = shapes[0]
        spec = item[kind]
        spath = f"{path}.{kind}"
        if not isinstance(spec, dict):
            raise SceneError(source, spath, f"must be a table such as {_EXAMPLES[kind]}, got {show(spec)}")
        _no_unknown(spec, _FIELD_KEYS[kind], source, spath)
        for f in _FIELD_KEYS[kind]:
            if f not in spec and not (kind == "box" and f == "angle"):
                raise SceneError(source, f"{spath}.{f}", f"missing (e.g. {_EXAMPLES[kind]})")
        if kind == "circle":
            center = read_point(spec["center"], source, f"{spath}.center")
            radius = read_number(spec["radius"], source, f"{spath}.radius", positive=True)
            out.append(Circle(center, radius, name))
        elif kind == "box":
            center = read_point(spec["center"], source, f"{spath}.center")
            size = read_point(spec["size"], source, f"{spath}.size")
            if not (size[0] > 0 and size[1] > 0):
                raise SceneError(source, f"{spath}.size",
                                 f"must be 2 numbers > 0 (full width, height in m), got {xy(size)}")
            angle = read_number(spec.get("angle", 0.0), source, f"{spath}.angle", positive=False)
            out.append(Box(center, size, angle, name))
        else:
            pts = convex_ccw(spec["points"], source, f"{spath}.points")
            out.append(Polygon(pts, name))
    return tuple(out)


_EXAMPLES = {
    "circle": "{ center = [0.0, 0.0], radius = 1.0 }",
    "box": "{ center = [0.0, 5.0], size = [10.0, 0.4], angle = 0.0 }",
    "polygon": "{ points = [[0, 0], [2, 0], [1, 1.5]] }",
}


def _no_unknown(table: dict, known: tuple[str, ...], source: str, path: str) -> None:
    for key in table:
        if key not in known:
            near = difflib.get_close_matches(str(key), known, n=1, cutoff=0.6)
            hint = f"did you mean {near[0]!r}? " if near else ""
            raise SceneError(source, f"{path}.{key}", f"unknown key ({hint}known here: {', '.join(known)})")


__all__ = ["SHAPE_KEYS", "obstacles_from_toml"]
