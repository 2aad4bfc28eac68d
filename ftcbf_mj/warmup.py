"""The compiled QP kernel's one-time compile, said on the terminal: before it starts, and how long it took.

The ``batched`` solver's kernels (:func:`ftcbf_mj.control.solvers.active_set.solve_kernel` and
:func:`ftcbf_mj.control.solvers.fallback.fallback_kernel`) are numba functions with
``cache=True``: compiled on first use in a fresh environment (:data:`COLD_COMPILE_S` seconds of
CPU; the wall time grows with the machine's load, see docs/design-notes/newcomer.md), loaded from
numba's on-disk cache in about a second afterwards.  Without a word the first run looks hung.

* :func:`kernel_cache_cold` tells, before compiling, whether the kernels must be compiled: a
  kernel is warm when this process already compiled it or when numba's cache index for it
  holds an entry under numba's own key for this machine and this source (signature, CPU and
  bytecode hash; the index itself is discarded by numba when the source file's stamp
  changes).  None when it cannot tell (a numba whose cache internals differ).
* :func:`uses_compiled_kernel`: whether a run with this controller and solver calls the kernel.
* :func:`warm_up_kernel` warms the kernels (:func:`warm_up`: the solver's, the pair searches of
  :mod:`ftcbf_mj.proximity`, and the assembly's kernels in :mod:`ftcbf_mj.control`, compiled by a
  0.4 s run of a 4-robot mixed swap on the ideal engine, :data:`WARM_UP_SCENE`) and, when
  the cache was cold, writes one line before (``compiling the QP kernel once (numba; about
  45 s ...) ...``) and one after (``compiled the QP kernel in N s; ...``).  If coldness could not be told, it
  says only afterwards, and only if the warm-up took long enough to have been a compile.

The CLI (run, sweep, reproduce, bench) calls it after the input is validated and before the
first simulation, so worker processes find the cache filled instead of compiling in parallel.
"""

from __future__ import annotations

import time
from typing import Any, Callable, Sequence

import numpy as np

from . import proximity
from .control import (barrier_kernel, clf_kernel, deadlock_kernel, estimation_kernel, input_kernel, pair_kernel,
                      reach)
from .control.solvers import active_set, fallback
from .control.solvers import warm_up as _warm_solver

COLD_COMPILE_S = 45  # s for a cold compile of every kernel below on an idle machine (30.3-57.1 s measured: README, Quick start)
SLOW_WARM_UP_S = 5.0  # s: a warm-up this long was a compile (loading from the cache takes ~1 s)
KERNELS = (active_set.solve_kernel, fallback.fallback_kernel, proximity._pairs, proximity._nearest_grid,
           proximity._nearest_brute, proximity._substep_minima,
           deadlock_kernel.deadlock_step, clf_kernel.write_clf_row, input_kernel.holonomic_input_bounds,
           barrier_kernel.write_barrier_rows, pair_kernel.pair_geometry, pair_kernel.write_pair_rows,
           pair_kernel.observer_order, estimation_kernel.position_prior, estimation_kernel.position_posterior,
           reach.braking_speed_array, reach.pair_reach_array)
# every kernel a scene's run calls from Python (the estimator's API-only options, sides = 0 and velocity
# tracking, call more: they compile, a second or so each, on first use)
# a short swap that reaches every assembly kernel: pairs in range, set-membership sets, an ellipse
# safe set, a differential drive and holonomic robots
WARM_UP_SCENE = {
    "name": "warm_up", "duration": 0.4, "engine": "ideal", "seed": 1,
    "controller": {"sensing_radius": 3.0, "measurement_error": 0.1, "fixed_time": 5.0},
    "fleet": {"layout": "antipodal", "count": 4, "radius": 1.5, "robot": "mixed",
              "safe_ellipse": {"semi_minor": 3.0, "major_margin": 1.0, "center": [0.0, 0.0]}},
}


def _warm_assembly() -> None:
    """Run :data:`WARM_UP_SCENE` (ideal engine, nothing recorded): compiles or loads the assembly's kernels."""
    import warnings

    from .scene import build_scene
    from .simulation import simulate

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        simulate(build_scene(WARM_UP_SCENE))


def warm_up() -> float:
    """Load (or compile) the QP kernels, the loop's pair searches (:mod:`ftcbf_mj.proximity`) and the
    assembly's kernels; seconds taken."""
    seconds = _warm_solver()
    t0 = time.perf_counter()
    fallback.warm_up()
    proximity.warm_up()
    _warm_assembly()
    reach.pair_reach_array(*(np.zeros(1),) * 6)  # yielding's reach (yield_margin > 0): the warm-up swap never parks
    return seconds + time.perf_counter() - t0


def uses_compiled_kernel(controller: str, solver: str) -> bool:
    """True if a run of ``controller`` with ``solver`` solves its QPs with the compiled kernel."""
    return controller == "distributed" and solver == "batched"


def _dispatcher_warm(dispatcher: Any) -> bool:
    """True if ``dispatcher`` is compiled in this process or has a usable entry in numba's cache."""
    if dispatcher.signatures:
        return True
    cache = dispatcher._cache
    index = cache._cache_file._load_index()  # {} when missing, from another numba, or stale
    codegen = dispatcher.targetctx.codegen()
    return any(cache._index_key(key[0], codegen) == key for key in index)


def kernel_cache_cold(kernels: Sequence[Any] = KERNELS) -> bool | None:
    """True if some kernel must be compiled; False if every one loads from cache; None if unknown."""
    try:
        return not all(_dispatcher_warm(k) for k in kernels)
    except Exception:  # numba's cache internals are not public API: never fail a run over them
        return None


def warm_up_kernel(write: Callable[[str], None], *, warm: Callable[[], float] | None = None,
                   cold: Callable[[], bool | None] | None = None) -> float:
    """Warm the compiled kernel; say so through ``write`` (one line each) when it compiles.

    ``warm`` and ``cold`` default to :func:`warm_up` and
    :func:`kernel_cache_cold`.  Returns the seconds the warm-up took (0 if this process had
    already done it)."""
    warm = warm or warm_up
    state = (cold or kernel_cache_cold)()
    if state:
        write(f"compiling the QP kernel once (numba; about {COLD_COMPILE_S} s on an idle machine, longer on a busy "
              "one; cached for later runs) ...")
    seconds = warm()
    if state or (state is None and seconds >= SLOW_WARM_UP_S):
        write(f"compiled the QP kernel in {seconds:.1f} s; later runs load it from numba's cache")
    return seconds


__all__ = ["COLD_COMPILE_S", "KERNELS", "kernel_cache_cold", "uses_compiled_kernel", "warm_up_kernel"]
