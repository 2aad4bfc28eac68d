"""Rerun recordings of fleet runs: the only package that imports ``rerun``.

* types.py: the data a recorder is given (:class:`RecordingStatic`, :class:`StepChunk`), the
  :class:`RunRecorder` protocol the loop calls and :class:`NullRecorder` (no ``rerun``);
* blueprint.py: the viewer's default layout;
* arrow.py: component arrays built in columns where the SDK would loop in Python;
* recorder.py: :class:`Recorder`, the writer of ``.rrd`` files (entity layout there);
* readback.py: reading files back, ``rerun rrd verify`` and the ``rerun`` executable (the viewer
  itself is opened by :mod:`ftcbf_mj.viewer`).

Names load on first use, so a run that records nothing never imports ``rerun``.
"""

from __future__ import annotations

import contextlib
import gc
import importlib
from collections.abc import Iterator
from typing import TYPE_CHECKING, Any

_EXPORTS = {
    # data given to a recorder
    "EllipseSet": "types",
    "BoxSet": "types",
    "CircleObstacle": "types",
    "RecordingStatic": "types",
    "SceneObstacle": "types",
    "StepChunk": "types",
    "Event": "types",
    "SERIES_QUANTITIES": "types",
    "TIMELINE": "types",
    "STEP_TIMELINE": "types",
    "APPLICATION_ID": "types",
    "RunRecorder": "types",
    "NullRecorder": "types",
    # writing
    "Recorder": "recorder",
    "agent_colors": "recorder",
    "EVENT_LEVELS": "recorder",
    "make_blueprint": "blueprint",
    # reading back, the rerun executable
    "read_scalar_series": "readback",
    "list_entities": "readback",
    "verify": "readback",
    "rerun_executable": "readback",
    "_chunks": "readback",  # raw chunk access, for tests and the stress checks
    "_series_names": "readback",
}

__all__ = sorted(name for name in _EXPORTS if not name.startswith("_"))


def __getattr__(name: str) -> Any:
    module = _EXPORTS.get(name)
    if module is None:
        raise AttributeError(f"module 'ftcbf_mj.recording' has no attribute {name!r}")
    with _gc_paused():
        value = getattr(importlib.import_module(f".{module}", __name__), name)
    globals()[name] = value
    return value


@contextlib.contextmanager
def _gc_paused() -> Iterator[None]:
    """No garbage collection while the block runs (then as before).

    Importing the Rerun SDK creates some 200 000 objects in 555 modules; every collection the
    allocations trigger meanwhile walks the whole heap (MuJoCo, numba and the scene already
    loaded): 0.07-0.15 s of the import's 0.3-0.4 s of CPU here. Nothing of that is garbage.
    """
    was_enabled = gc.isenabled()
    gc.disable()
    try:
        yield
    finally:
        if was_enabled:
            gc.enable()


def __dir__() -> list[str]:
    return sorted(set(__all__) | set(globals()))


if TYPE_CHECKING:  # for type checkers and IDEs
    from .blueprint import make_blueprint
    from .readback import _chunks, _series_names, list_entities, read_scalar_series, rerun_executable, verify
    from .recorder import EVENT_LEVELS, Recorder, agent_colors
    from .types import (APPLICATION_ID, SERIES_QUANTITIES, STEP_TIMELINE, TIMELINE, BoxSet, CircleObstacle, EllipseSet,
                        Event, NullRecorder, RecordingStatic, RunRecorder, SceneObstacle, StepChunk)
