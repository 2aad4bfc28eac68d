"""Parameter sweeps: a grid of scene variations times a list of seeds, run in parallel.

A sweep file is TOML::

    # scenes/sweeps/example.toml
    scene = "../paper_antipodal.toml"   # base scene: a path relative to this file, or a shipped
                                        # scene's name ("paper_antipodal"; a path wins)
    seeds = [1, 2]                      # every grid point runs once per seed (default: the scene's seed)
    recording = false                   # write recording.rrd per run (default false: faster)
    description = "free text"

    [set]                               # fixed overrides for every run (dotted keys, as --set)
    engine = "ideal"
    duration = 4.0

    [grid]                              # dotted key -> list of values; the runs are the product
    "fleet.noncooperative" = [0, 5, 10]
    "controller.measurement_error" = [0.1, 0.3]

Every combination is built into a scene (and so validated) before the first run
starts: an unknown key (with a "did you mean") or a bad value is one line and exit 2.  A
sweep file is named by its path or, for the shipped ones (``ftcbf-mj scenes`` lists them), by
name: ``ftcbf-mj sweep smoke --out DIR``.

Outputs in ``--out DIR``:

* ``DIR/runs/<id>/``: each run's ``summary.json``, ``trajectory.npz``, ``events.jsonl``
  (and ``recording.rrd`` with ``recording = true``), plus ``run.json`` (the overrides).
  ``<id>`` is a hash of the base scene text and the run's overrides (seed included), so
  it does not depend on the grid's order or on the other runs.
* ``DIR/results.csv``: one row per planned run in the sweep's order (grid product in
  file order, seeds innermost), whatever backend ran it and in whatever order the runs
  finished: ``index, run_id, run_dir, status, <swept keys...>, seed, error``, then every
  scalar field of ``summary.json`` (nested tables flattened as ``events.fallback``).

Resume: a run whose folder holds a complete ``summary.json`` (not marked interrupted) is
not run again.  Each run is executed in a private temporary folder and copied into
``runs/<id>/`` only once it finished, ``summary.json`` last and atomically, so an
interrupted sweep (Ctrl-C, SIGTERM, a killed machine) loses only the runs in flight.

Backends: ``process`` (a local process pool, the default) and ``ray`` (``pip install
ftcbf-mj[ray]``; a local instance, or a cluster with ``--address``; the package must be
installed on every node). Workers receive the scene text, not a path, and return the
run's files as bytes, so Ray workers need no shared file system.  Rows are identical
across backends except the wall-time fields listed in :data:`WALL_TIME_FIELDS`.
"""

from __future__ import annotations

from .plan import RunSpec, Sweep, code_fingerprint, load_sweep
from .runner import BACKENDS, LocalPool, SweepOutcome, execute, run_sweep
from .store import (WALL_TIME_FIELDS, collect_rows, comparable, flatten_summary, is_wall_time_field, read_csv,
                    run_complete, write_csv)

__all__ = ["Sweep", "RunSpec", "SweepOutcome", "load_sweep", "run_sweep", "execute", "collect_rows", "comparable",
           "read_csv", "write_csv", "LocalPool", "flatten_summary", "is_wall_time_field", "run_complete",
           "code_fingerprint", "WALL_TIME_FIELDS", "BACKENDS"]
