"""Parameter sweeps: a grid of scene variations times a list of seeds, run in parallel.

A sweep file is TOML::

    # scenes/sweeps/example.toml
    scene = "../paper_antipodal.toml"   # base scene, relative to this file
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
starts: an unknown key or a bad value is one line and exit 2.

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

import argparse
import copy
import csv
import hashlib
import io
import itertools
import json
import math
import os
import re
import signal
import sys
import tempfile
import time
import tomllib
import traceback
import warnings
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Mapping, Sequence

from .errors import SceneError

BACKENDS = ("process", "ray")
SWEEP_KEYS = ("scene", "seeds", "recording", "description", "name", "set", "grid")
# Fields of summary.json that measure the machine, not the simulation: they differ between
# two runs of the same scene and are left out of "identical results" comparisons.
WALL_TIME_FIELDS = ("wall_time_s", "real_time_factor", "controller_us_per_agent_step", "qp_solve_us_mean")
WALL_TIME_PREFIXES = ("timing_us_per_agent_step.",)
LEAD_COLUMNS = ("index", "run_id", "run_dir", "status")
EXIT_OK, EXIT_RUNS_FAILED, EXIT_BAD_INPUT, EXIT_INTERRUPTED = 0, 1, 2, 130


# --------------------------------------------------------------------------------------
# the sweep file
# --------------------------------------------------------------------------------------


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
    source: str  # the sweep file (or "<dict>")
    scene_path: str  # the base scene as the sweep names it (used as the run's scene_file)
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


def _one_line(text: str) -> str:
    return " ".join(str(text).split())


def _show_value(v: Any) -> str:
    return json.dumps(v) if isinstance(v, (str, list, dict)) else repr(v)


def load_sweep(source: str | Path | Mapping[str, Any], *, base_dir: str | Path | None = None) -> Sweep:
    """Read and fully validate a sweep (file path or dict): every run's scene is built here.

    ``base_dir`` resolves a relative ``scene`` (default: the sweep file's folder, or the
    current folder for a dict).  Raises :class:`SceneError` (one line) on any problem.
    """
    from .scene import apply_overrides, build_scene

    if isinstance(source, Mapping):
        data, src = copy.deepcopy(dict(source)), "<dict>"
        base = Path(base_dir) if base_dir is not None else Path.cwd()
    else:
        src = str(source)
        path = Path(source)
        if not path.is_file():
            raise _bad(src, "", "no such sweep file" if not path.exists() else "not a file")
        try:
            data = tomllib.loads(path.read_text(encoding="utf-8"))
        except tomllib.TOMLDecodeError as exc:
            raise _bad(src, "", f"not valid TOML: {_one_line(exc)}") from None
        except (OSError, UnicodeDecodeError) as exc:
            raise _bad(src, "", f"cannot read: {_one_line(exc)}") from None
        base = Path(base_dir) if base_dir is not None else path.parent
    unknown = sorted(set(data) - set(SWEEP_KEYS))
    if unknown:
        raise _bad(src, unknown[0], f"unknown key (known: {', '.join(SWEEP_KEYS)})")
    scene_rel = data.get("scene")
    if not isinstance(scene_rel, str) or not scene_rel:
        raise _bad(src, "scene", f"must be the path of the base scene file, got {_show_value(scene_rel)}")
    scene_file = Path(scene_rel) if Path(scene_rel).is_absolute() else base / scene_rel
    if not scene_file.is_file():
        raise _bad(src, "scene", f"no such scene file: {scene_file}")
    scene_text = scene_file.read_text(encoding="utf-8")
    try:
        scene_data = tomllib.loads(scene_text)
    except tomllib.TOMLDecodeError as exc:
        raise _bad(str(scene_file), "", f"not valid TOML: {_one_line(exc)}") from None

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
            raise _bad(src, f"grid.{key}", f"must be a non-empty list of values, got {_show_value(values)}")
        if len({json.dumps(v, sort_keys=True) for v in values}) != len(values):
            raise _bad(src, f"grid.{key}", f"has repeated values: {_show_value(values)}")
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
        raise _bad(src, "seeds", f"must be a non-empty list of integers >= 0, got {_show_value(seeds)}")
    if len(set(seeds)) != len(seeds):
        raise _bad(src, "seeds", f"has repeated seeds: {seeds}")
    recording = data.get("recording", False)
    if not isinstance(recording, bool):
        raise _bad(src, "recording", f"must be true or false, got {_show_value(recording)}")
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
            where = ", ".join(f"{k}={_show_value(v)}" for k, v in point.items()) or "base"
            try:
                with warnings.catch_warnings(record=True) as caught:
                    warnings.simplefilter("always")
                    build_scene(apply_overrides(scene_data, ov, src), scene_rel, scene_text)
                for w in caught:  # one copy of each warning, not one per run
                    key = (w.category, re.sub(r"[0-9.]+", "#", str(w.message)))  # not per seed either
                    if key not in warned:
                        warned.add(key)
                        warnings.warn_explicit(w.message, w.category, w.filename, w.lineno)
            except SceneError as exc:
                raise _bad(src, "", f"run ({where}, seed {seed}): {_one_line(exc)}") from None
            run_id = _run_id(scene_hash, ov)
            if run_id in seen:  # e.g. 1 and 1.0 in one list
                raise _bad(src, "grid", f"runs {seen[run_id]} and {len(runs)} are the same run ({where})")
            seen[run_id] = len(runs)
            runs.append(RunSpec(index=len(runs), run_id=run_id, values=point, seed=seed, overrides=ov))
    return Sweep(source=src, scene_path=scene_rel, scene_text=scene_text, fixed=fixed, grid=grid,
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
        from .assets_path import assets_dir

        root = Path(__file__).resolve().parent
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


# --------------------------------------------------------------------------------------
# one run (executed in a worker: a process of the pool or a Ray task)
# --------------------------------------------------------------------------------------

_STOP_EVENT = None  # set in pool workers by _init_worker


def _init_worker(stop_event) -> None:
    """Pool worker: Ctrl-C goes to the parent, which ends the runs through ``stop_event``."""
    global _STOP_EVENT
    _STOP_EVENT = stop_event
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_DFL)


def execute(task: dict) -> dict:
    """Run one scene variation in a private temporary folder; return its files as bytes.

    ``task``: run_id, scene_text, scene_source, overrides, recording. Never raises for a
    failing run: returns status "failed" with the error (one line) and the traceback.
    """
    from . import api
    from .scene import apply_overrides, build_scene

    t0 = time.perf_counter()
    stop = (lambda: _STOP_EVENT.is_set()) if _STOP_EVENT is not None else None
    base = {"run_id": task["run_id"], "pid": os.getpid()}
    if stop is not None and stop():  # queued before the stop: do not start
        return {**base, "status": "interrupted"}
    with tempfile.TemporaryDirectory(prefix="ftcbf-sweep-") as tmp:
        try:
            data = apply_overrides(tomllib.loads(task["scene_text"]), task["overrides"], "<sweep>")
            with warnings.catch_warnings(record=True):  # shown once by load_sweep, not once per run
                warnings.simplefilter("always")
                scene = build_scene(data, task["scene_source"], task["scene_text"])
            result = api.run(scene, out_dir=tmp, recording=task["recording"], should_stop=stop)
        except KeyboardInterrupt:  # a Ray cancel
            return {**base, "status": "interrupted"}
        except Exception as exc:  # a failing run is data, not a crash of the sweep
            if stop is not None and stop():  # stopped early (api.run cannot summarise 0 steps)
                return {**base, "status": "interrupted"}
            return {**base, "status": "failed", "error": _one_line(f"{type(exc).__name__}: {exc}"),
                    "traceback": traceback.format_exc()}
        if result.summary.get("interrupted"):
            return {**base, "status": "interrupted"}
        files = {}
        for p in sorted(Path(tmp).iterdir()):
            if p.is_file():
                files[p.name] = p.read_bytes()
        summary = json.loads(files["summary.json"])
        if summary.get("recording"):  # the temporary path means nothing to the reader
            summary["recording"] = "recording.rrd"
        files["summary.json"] = (json.dumps(summary, indent=2) + "\n").encode("utf-8")
        return {**base, "status": "done", "files": files, "elapsed_s": time.perf_counter() - t0}


def _task(sweep: Sweep, spec: RunSpec) -> dict:
    return {"run_id": spec.run_id, "scene_text": sweep.scene_text, "scene_source": sweep.scene_path,
            "overrides": spec.overrides, "recording": sweep.recording}


def run_complete(run_dir: Path) -> bool:
    """A finished run: summary.json parses and is not marked interrupted."""
    try:
        summary = json.loads((run_dir / "summary.json").read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return False
    return isinstance(summary, dict) and summary.get("interrupted") is False and "steps" in summary


def _store(out: Path, sweep: Sweep, spec: RunSpec, reply: dict) -> None:
    """Write a finished run into runs/<id>/, summary.json last (atomic)."""
    run_dir = out / "runs" / spec.run_id
    run_dir.mkdir(parents=True, exist_ok=True)
    (run_dir / "error.txt").unlink(missing_ok=True)
    meta = {"run_id": spec.run_id, "index": spec.index, "scene": sweep.scene_path, "sweep": sweep.source,
            "values": spec.values, "seed": spec.seed, "overrides": spec.overrides}
    _write_atomic(run_dir / "run.json", (json.dumps(meta, indent=2) + "\n").encode("utf-8"))
    files = reply["files"]
    for name, blob in files.items():
        if name != "summary.json":
            _write_atomic(run_dir / name, blob)
    _write_atomic(run_dir / "summary.json", files["summary.json"])


def _store_failure(out: Path, spec: RunSpec, reply: dict) -> None:
    run_dir = out / "runs" / spec.run_id
    run_dir.mkdir(parents=True, exist_ok=True)
    _write_atomic(run_dir / "error.txt", (reply.get("traceback") or reply.get("error", "")).encode("utf-8"))


def _write_atomic(path: Path, blob: bytes) -> None:
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_bytes(blob)
    os.replace(tmp, path)


# --------------------------------------------------------------------------------------
# results.csv
# --------------------------------------------------------------------------------------


def flatten_summary(summary: dict) -> dict:
    """Every scalar field of summary.json; nested tables as ``a.b``; lists left out."""
    out: dict = {}

    def walk(prefix: str, value: Any) -> None:
        if isinstance(value, dict):
            for k, v in value.items():
                walk(f"{prefix}.{k}" if prefix else str(k), v)
        elif value is None or isinstance(value, (bool, int, float, str)):
            out[prefix] = value
        # lists (per-agent values, collision pairs, problems) are in summary.json

    walk("", summary)
    return out


def is_wall_time_field(name: str) -> bool:
    return name in WALL_TIME_FIELDS or name.startswith(WALL_TIME_PREFIXES)


def comparable(row: Mapping[str, Any]) -> dict:
    """A row without the wall-time fields: what must be identical across backends."""
    return {k: v for k, v in row.items() if not is_wall_time_field(k)}


def collect_rows(out: Path, sweep: Sweep, failures: Mapping[str, str] | None = None) -> list[dict]:
    """One row per planned run, in sweep order, read back from the run folders."""
    failures = failures or {}
    rows = []
    for spec in sweep.runs:
        run_dir = out / "runs" / spec.run_id
        row: dict = {"index": spec.index, "run_id": spec.run_id, "run_dir": f"runs/{spec.run_id}"}
        if run_complete(run_dir):
            row["status"] = "done"
            summary = json.loads((run_dir / "summary.json").read_text(encoding="utf-8"))
        else:
            err = failures.get(spec.run_id)
            if err is None and (run_dir / "error.txt").is_file():
                lines = (run_dir / "error.txt").read_text(encoding="utf-8").strip().splitlines()
                err = lines[-1] if lines else "failed"
            row["status"] = "failed" if err is not None else "pending"
            summary = {}
        row.update(spec.values)
        row["seed"] = spec.seed
        row["error"] = err if row["status"] == "failed" else None
        for k, v in flatten_summary(summary).items():
            row.setdefault(k, v)
        rows.append(row)
    return rows


def _cell(v: Any) -> str:
    if v is None:
        return ""
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, float):
        return repr(v) if math.isfinite(v) else str(v)
    if isinstance(v, (list, dict)):
        return json.dumps(v, sort_keys=True)
    return str(v)


def write_csv(path: Path, rows: Sequence[dict]) -> None:
    """Columns: the union over rows in first-seen order (so failed rows do not reorder them)."""
    columns: list[str] = []
    seen: set[str] = set()
    for row in rows:
        for k in row:
            if k not in seen:
                seen.add(k)
                columns.append(k)
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(columns)
    for row in rows:
        w.writerow([_cell(row.get(c)) for c in columns])
    _write_atomic(path, buf.getvalue().encode("utf-8"))


def read_csv(path: str | Path) -> list[dict]:
    """results.csv back as a list of dicts of strings (for comparisons and plots)."""
    with open(path, newline="", encoding="utf-8") as fh:
        return list(csv.DictReader(fh))


# --------------------------------------------------------------------------------------
# running
# --------------------------------------------------------------------------------------


@dataclass
class SweepOutcome:
    out_dir: Path
    rows: list[dict]
    planned: int
    skipped: int  # finished before this call (resumed)
    ran: int  # finished by this call
    failed: int
    interrupted: bool
    wall_time_s: float

    @property
    def csv_path(self) -> Path:
        return self.out_dir / "results.csv"


class _Progress:
    """One line on a terminal: runs done, failed, resumed, time left. Silent elsewhere."""

    def __init__(self, total: int, skipped: int, enabled: bool, stream=sys.stderr):
        self.total, self.skipped, self.stream = total, skipped, stream
        self.enabled = enabled and hasattr(stream, "isatty") and stream.isatty()
        self.t0 = time.monotonic()
        self.done = self.failed = 0
        self.last = 0.0

    def update(self, force: bool = False) -> None:
        if not self.enabled:
            return
        now = time.monotonic()
        if not force and now - self.last < 0.2:
            return
        self.last = now
        finished = self.skipped + self.done + self.failed
        todo = self.total - finished
        elapsed = now - self.t0
        rate = (self.done + self.failed) / elapsed if elapsed > 0 else 0.0
        left = f"{_hms(todo / rate)} left" if rate > 0 and todo else ("--:-- left" if todo else "finished")
        width = 28
        fill = int(width * finished / max(self.total, 1))
        self.stream.write(f"\r[{'#' * fill}{'-' * (width - fill)}] {finished}/{self.total} runs  "
                          f"done {self.skipped + self.done}  failed {self.failed}  "
                          f"(resumed {self.skipped})  {_hms(elapsed)} elapsed, {left}   ")
        self.stream.flush()

    def close(self) -> None:
        if self.enabled:
            self.update(force=True)
            self.stream.write("\n")
            self.stream.flush()


def _hms(s: float) -> str:
    s = int(round(s))
    return f"{s // 3600}:{s // 60 % 60:02d}:{s % 60:02d}" if s >= 3600 else f"{s // 60}:{s % 60:02d}"


class StopFlag:
    """Set by SIGINT/SIGTERM (when installed) or by calling it with True; a 2nd Ctrl-C aborts."""

    def __init__(self) -> None:
        self.stop = False
        self.signal_name = ""
        self._old: dict = {}

    def __call__(self) -> bool:
        return self.stop

    def install(self) -> None:
        def handler(signum, frame):
            if self.stop:
                raise KeyboardInterrupt
            self.stop = True
            self.signal_name = signal.Signals(signum).name

        for sig in (signal.SIGINT, signal.SIGTERM):
            self._old[sig] = signal.signal(sig, handler)

    def uninstall(self) -> None:
        for sig, old in self._old.items():
            signal.signal(sig, old)
        self._old.clear()


def run_sweep(
    sweep: Sweep | str | Path | Mapping[str, Any],
    out_dir: str | Path,
    *,
    workers: int | None = None,
    backend: str = "process",
    address: str | None = None,
    progress: bool = True,
    should_stop: Callable[[], bool] | None = None,
    on_result: Callable[[RunSpec, dict], None] | None = None,
    pool: LocalPool | None = None,
) -> SweepOutcome:
    """Run every unfinished run of ``sweep`` and write ``results.csv``.

    ``should_stop`` is polled a few times a second: when it returns True the runs in
    flight end at their next control step (they are not stored) and no new run starts.
    ``pool`` (a :class:`LocalPool`) reuses running workers across sweeps (process backend).
    """
    if not isinstance(sweep, Sweep):
        sweep = load_sweep(sweep)
    if backend not in BACKENDS:
        raise SceneError("--backend", "", f"must be one of {', '.join(BACKENDS)}, got {backend!r}")
    if workers is not None and (isinstance(workers, bool) or not isinstance(workers, int) or workers < 1):
        raise SceneError("--workers", "", f"must be an integer >= 1, got {workers!r}")
    if address is not None and backend != "ray":
        raise SceneError("--address", "", "only applies to --backend ray")
    out = Path(out_dir)
    from .api import prepare_out_dir

    prepare_out_dir(out)  # one-line error if unusable (it only removes a stale DIR/summary.json)
    (out / "runs").mkdir(exist_ok=True)
    _write_atomic(out / "sweep.json", (json.dumps({
        "source": sweep.source, "scene": sweep.scene_path, "set": sweep.fixed, "grid": sweep.grid,
        "seeds": list(sweep.seeds), "recording": sweep.recording, "runs": len(sweep.runs)},
        indent=2) + "\n").encode("utf-8"))
    todo = [s for s in sweep.runs if not run_complete(out / "runs" / s.run_id)]
    skipped = len(sweep.runs) - len(todo)
    bar = _Progress(len(sweep.runs), skipped, progress)
    failures: dict[str, str] = {}
    stop = should_stop or (lambda: False)
    t0 = time.monotonic()
    counts = {"ran": 0, "failed": 0}
    interrupted = False

    def handle(spec: RunSpec, reply: dict) -> None:
        status = reply.get("status")
        if status == "done":
            _store(out, sweep, spec, reply)
            counts["ran"] += 1
            bar.done += 1
        elif status == "failed":
            _store_failure(out, spec, reply)
            failures[spec.run_id] = reply.get("error", "failed")
            counts["failed"] += 1
            bar.failed += 1
        if on_result is not None:
            on_result(spec, reply)
        bar.update()

    bar.update(force=True)
    try:
        if todo:
            n = workers or os.cpu_count() or 1
            if backend == "process":
                interrupted = _run_process_pool(sweep, todo, n, handle, stop, bar, pool)
            else:
                interrupted = _run_ray(sweep, todo, n, address, handle, stop, bar)
    finally:
        bar.close()
        rows = collect_rows(out, sweep, failures)
        write_csv(out / "results.csv", rows)
    return SweepOutcome(out_dir=out, rows=rows, planned=len(sweep.runs), skipped=skipped, ran=counts["ran"],
                        failed=counts["failed"], interrupted=interrupted or bool(stop()),
                        wall_time_s=time.monotonic() - t0)


class LocalPool:
    """A process pool that several sweeps can share (``run_sweep(..., pool=p)``): workers start once.

    Use as a context manager; ``close()`` ends the workers.
    """

    def __init__(self, workers: int | None = None):
        import multiprocessing as mp
        from concurrent.futures import ProcessPoolExecutor

        for var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
            os.environ.setdefault(var, "1")  # one run per core: no nested BLAS threads
        ctx = mp.get_context("spawn")  # no fork of a parent that may hold threads (Ray, BLAS)
        self.workers = workers or os.cpu_count() or 1
        self.stop_event = ctx.Event()
        self.executor = ProcessPoolExecutor(max_workers=self.workers, mp_context=ctx,
                                            initializer=_init_worker, initargs=(self.stop_event,))

    def close(self, wait: bool = True) -> None:
        self.stop_event.set()
        self.executor.shutdown(wait=wait, cancel_futures=True)

    def __enter__(self) -> "LocalPool":
        return self

    def __exit__(self, *exc) -> None:
        self.close(wait=exc[0] is None)


def _run_process_pool(sweep, todo, workers, handle, stop, bar, shared: LocalPool | None = None) -> bool:
    from concurrent.futures import FIRST_COMPLETED, wait

    own = shared is None
    lp = LocalPool(min(workers, len(todo))) if own else shared
    pool, stop_event = lp.executor, lp.stop_event
    pending = {}
    interrupted = False
    try:
        for spec in todo:
            pending[pool.submit(execute, _task(sweep, spec))] = spec
        while pending:
            if stop() and not interrupted:
                interrupted = True
                stop_event.set()  # runs in flight end at their next step, unsaved
                for f in pending:
                    f.cancel()
            done, _ = wait(list(pending), timeout=0.2, return_when=FIRST_COMPLETED)
            for f in done:
                spec = pending.pop(f)
                if f.cancelled():
                    continue
                exc = f.exception()
                reply = ({"status": "failed", "error": _one_line(f"worker died: {type(exc).__name__}: {exc}")}
                         if exc is not None else f.result())
                handle(spec, reply)
            bar.update()
    except BaseException:
        lp.close(wait=False)
        raise
    if own or interrupted:
        lp.close(wait=True)
    return interrupted


def _run_ray(sweep, todo, workers, address, handle, stop, bar) -> bool:
    try:
        import ray
    except ImportError:
        raise SceneError("--backend", "ray", "Ray is not installed: pip install 'ftcbf-mj[ray]'") from None
    os.environ.setdefault("RAY_USAGE_STATS_ENABLED", "0")
    started = False
    if not ray.is_initialized():
        kwargs: dict = {"include_dashboard": False, "log_to_driver": False}
        if address:
            kwargs["address"] = address
        else:
            kwargs["num_cpus"] = workers
        try:
            ray.init(**kwargs)
        except Exception as exc:  # a wrong --address, no cluster there
            raise SceneError("--address", address or "local", _one_line(f"cannot start/join Ray: {exc}")) from None
        started = True
    remote = ray.remote(num_cpus=1, max_retries=0)(execute)
    pending = {}
    interrupted = False
    try:
        for spec in todo:
            pending[remote.remote(_task(sweep, spec))] = spec
        while pending:
            if stop() and not interrupted:
                interrupted = True
                for ref in pending:
                    ray.cancel(ref)
            ready, _ = ray.wait(list(pending), num_returns=1, timeout=0.2)
            for ref in ready:
                spec = pending.pop(ref)
                try:
                    reply = ray.get(ref)
                except (ray.exceptions.TaskCancelledError, KeyboardInterrupt):
                    continue
                except Exception as exc:
                    reply = {"status": "failed", "error": _one_line(f"Ray task failed: {type(exc).__name__}: {exc}")}
                handle(spec, reply)
            bar.update()
    except BaseException:
        for ref in pending:
            ray.cancel(ref, force=True)
        raise
    finally:
        if started:
            ray.shutdown()
    return interrupted


# --------------------------------------------------------------------------------------
# command line: sweep and reproduce (registered by cli.build_parser)
# --------------------------------------------------------------------------------------


def add_parsers(sub) -> None:
    """Add ``sweep`` and ``reproduce`` to the ``ftcbf-mj`` subparsers."""
    p = sub.add_parser("sweep", help="run a grid of scene variations x seeds in parallel; results.csv")
    p.add_argument("sweep", help="sweep TOML file (see scenes/sweeps/)")
    p.add_argument("--out", required=True, help="output folder (created; re-run to resume)")
    p.add_argument("--workers", type=int, default=None, help="parallel runs (default: the number of CPUs)")
    p.add_argument("--backend", choices=BACKENDS, default="process",
                   help="process pool (default) or Ray (pip install 'ftcbf-mj[ray]')")
    p.add_argument("--address", default=None, help="Ray cluster address (default: start a local instance)")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.add_argument("--dry-run", action="store_true", help="validate and list the runs, run nothing")
    r = sub.add_parser("reproduce", help="regenerate the paper's Figs. 1-5 (+ QP size, arrival vs T) as PNG")
    r.add_argument("--out", required=True, help="output folder (figures, sweeps, report.json; resumable)")
    r.add_argument("--quick", action="store_true", help="fewer seeds and grid points (a smoke test, ~1 min)")
    r.add_argument("--workers", type=int, default=None, help="parallel runs (default: the number of CPUs)")
    r.add_argument("--engines", default=None,
                   help="comma list of ideal,mujoco,diffdrive (default: all that are available)")
    r.add_argument("--quiet", action="store_true", help="no progress bars")


def cmd_sweep(args: argparse.Namespace) -> int:
    sweep = load_sweep(args.sweep)  # everything validated before any run starts
    if args.workers is not None and args.workers < 1:
        raise SceneError("--workers", "", f"must be >= 1, got {args.workers}")
    if args.address is not None and args.backend != "ray":
        raise SceneError("--address", "", "only applies to --backend ray")
    if args.dry_run:
        for s in sweep.runs:
            vals = ", ".join(f"{k}={_show_value(v)}" for k, v in s.values.items())
            print(f"{s.index:4d}  runs/{s.run_id}  {vals}{', ' if vals else ''}seed={s.seed}")
        print(f"{len(sweep.runs)} runs ({args.sweep}: ok)")
        return EXIT_OK
    flag = StopFlag()
    flag.install()
    try:
        res = run_sweep(sweep, args.out, workers=args.workers, backend=args.backend, address=args.address,
                        progress=not args.quiet, should_stop=flag)
    finally:
        flag.uninstall()
    done = res.skipped + res.ran
    print(f"sweep: {res.planned} runs, {done} done ({res.skipped} resumed, {res.ran} now), {res.failed} failed, "
          f"{res.planned - done - res.failed} pending; {res.wall_time_s:.1f} s -> {res.csv_path}")
    if res.interrupted:
        sys.stderr.write(f"interrupted by {flag.signal_name or 'request'}: finished runs kept; "
                         f"run the same command again to resume\n")
        return EXIT_INTERRUPTED
    return EXIT_RUNS_FAILED if res.failed else EXIT_OK


def cmd_reproduce(args: argparse.Namespace) -> int:
    from .reproduce import reproduce

    if args.workers is not None and args.workers < 1:
        raise SceneError("--workers", "", f"must be >= 1, got {args.workers}")
    flag = StopFlag()
    flag.install()
    try:
        report = reproduce(args.out, quick=args.quick, workers=args.workers, engines=args.engines,
                           progress=not args.quiet, should_stop=flag)
    finally:
        flag.uninstall()
    if report.get("interrupted"):
        sys.stderr.write("interrupted: finished runs kept; run the same command again to resume\n")
        return EXIT_INTERRUPTED
    return EXIT_OK


HANDLERS = {"sweep": cmd_sweep, "reproduce": cmd_reproduce}

__all__ = ["Sweep", "RunSpec", "SweepOutcome", "load_sweep", "run_sweep", "execute", "collect_rows", "comparable",
           "read_csv", "write_csv", "LocalPool", "flatten_summary", "WALL_TIME_FIELDS", "add_parsers", "HANDLERS"]
