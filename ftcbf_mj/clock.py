"""The clock that every part timer of a run reads (loop parts, controller assembly and solve).

``now()`` is wall time (``time.perf_counter``) by default.  :func:`use_cpu_time` switches it,
for the whole process, to the CPU time of the process (``time.process_time``: every thread),
which is what a benchmark on a machine shared with other work should read: waiting for a core
is then not counted in the part that happened to be running.  Nothing here imports the package.
"""

from __future__ import annotations

import time
from typing import Callable

_now: Callable[[], float] = time.perf_counter


def now() -> float:
    """Seconds on the current clock (only differences mean anything)."""
    return _now()


def use_cpu_time(on: bool = True) -> None:
    """Part timers read process CPU time (True) or wall time (False, the default)."""
    global _now
    _now = time.process_time if on else time.perf_counter


def is_cpu_time() -> bool:
    """True while the part timers read process CPU time."""
    return _now is time.process_time
