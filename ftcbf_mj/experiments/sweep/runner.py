"""Running a sweep: every unfinished run on a local process pool or on Ray, then ``results.csv``.

Each run executes in a worker (:func:`execute`) in a private temporary folder and comes back
as its files' bytes, so Ray workers need no shared file system; the parent stores it
(:mod:`.store`).  A stop request ends the runs in flight at their next control step; they are
not stored, so an interrupted sweep loses only the runs in flight.  Rows are identical across
backends except the wall-time fields (:data:`.store.WALL_TIME_FIELDS`).
"""

from __future__ import annotations

import json
import multiprocessing as mp
import os
import signal
import sys
import tempfile
import time
import tomllib
import traceback
import warnings
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, Mapping

from ...api import check_out_dir, prepare_out_dir, run
from ...errors import UsageError
from ...options import SWEEP_BACKENDS as BACKENDS
from ...scene import apply_overrides, build_scene
from .plan import RunSpec, Sweep, load_sweep, one_line
from .store import collect_rows, run_complete, store_failure, store_run, write_atomic, write_csv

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
            result = run(scene, out_dir=tmp, recording=task["recording"], should_stop=stop)
        except KeyboardInterrupt:  # a Ray cancel
            return {**base, "status": "interrupted"}
        except Exception as exc:  # a failing run is data, not a crash of the sweep
            if stop is not None and stop():  # stopped early (api.run cannot summarise 0 steps)
                return {**base, "status": "interrupted"}
            return {**base, "status": "failed", "error": one_line(f"{type(exc).__name__}: {exc}"),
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


@dataclass
class SweepOutcome:
    """What :func:`run_sweep` did: the rows of results.csv and the counts."""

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
    before_runs: Callable[[], None] | None = None,
) -> SweepOutcome:
    """Run every unfinished run of ``sweep`` and write ``results.csv``.

    ``should_stop`` is polled a few times a second: when it returns True the runs in
    flight end at their next control step (they are not stored) and no new run starts.
    ``pool`` (a :class:`LocalPool`) reuses running workers across sweeps (process backend).
    Every argument, the output folder and the backend (Ray installed, its cluster reachable) are
    checked before anything is written: a UsageError leaves ``out_dir`` as it was.
    ``before_runs`` is called once those checks passed, if any run is left to do (the CLI warms
    the compiled kernel there, so the workers load it instead of compiling it each).
    """
    if not isinstance(sweep, Sweep):
        sweep = load_sweep(sweep)
    if backend not in BACKENDS:
        raise UsageError("--backend", f"must be one of {', '.join(BACKENDS)}, got {backend!r}")
    if workers is not None and (isinstance(workers, bool) or not isinstance(workers, int) or workers < 1):
        raise UsageError("--workers", f"must be an integer >= 1, got {workers!r}")
    if address is not None and backend != "ray":
        raise UsageError("--address", "only applies to --backend ray")
    out = Path(out_dir)
    check_out_dir(out)  # one-line error if unusable; nothing is written yet
    todo = [s for s in sweep.runs if not run_complete(out / "runs" / s.run_id)]
    skipped = len(sweep.runs) - len(todo)
    n = workers or os.cpu_count() or 1
    ray = _import_ray() if backend == "ray" else None
    ray_started = _start_ray(ray, n, address) if ray is not None and todo else False
    try:
        if todo and before_runs is not None:
            before_runs()
        return _run(sweep, out, todo, skipped, n, backend, ray, progress, should_stop, on_result, pool)
    finally:
        if ray_started:
            ray.shutdown()


def _run(sweep: Sweep, out: Path, todo: list[RunSpec], skipped: int, n: int, backend: str, ray: Any,
         progress: bool, should_stop: Callable[[], bool] | None,
         on_result: Callable[[RunSpec, dict], None] | None, pool: LocalPool | None) -> SweepOutcome:
    """run_sweep once every input is known good: write sweep.json, run ``todo``, write results.csv."""
    prepare_out_dir(out)  # it only removes a stale DIR/summary.json
    (out / "runs").mkdir(exist_ok=True)
    write_atomic(out / "sweep.json", (json.dumps({
        "source": sweep.source, "scene": sweep.scene_path, "set": sweep.fixed, "grid": sweep.grid,
        "seeds": list(sweep.seeds), "recording": sweep.recording, "runs": len(sweep.runs)},
        indent=2) + "\n").encode("utf-8"))
    bar = _Progress(len(sweep.runs), skipped, progress)
    failures: dict[str, str] = {}
    stop = should_stop or (lambda: False)
    t0 = time.monotonic()
    counts = {"ran": 0, "failed": 0}
    interrupted = False

    def handle(spec: RunSpec, reply: dict) -> None:
        status = reply.get("status")
        if status == "done":
            store_run(out, sweep, spec, reply)
            counts["ran"] += 1
            bar.done += 1
        elif status == "failed":
            store_failure(out, spec, reply)
            failures[spec.run_id] = reply.get("error", "failed")
            counts["failed"] += 1
            bar.failed += 1
        if on_result is not None:
            on_result(spec, reply)
        bar.update()

    bar.update(force=True)
    try:
        if todo:
            if backend == "process":
                interrupted = _run_process_pool(sweep, todo, n, handle, stop, bar, pool)
            else:
                interrupted = _run_ray(ray, sweep, todo, handle, stop, bar)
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
                reply = ({"status": "failed", "error": one_line(f"worker died: {type(exc).__name__}: {exc}")}
                         if exc is not None else f.result())
                handle(spec, reply)
            bar.update()
    except BaseException:
        lp.close(wait=False)
        raise
    if own or interrupted:
        lp.close(wait=True)
    return interrupted


def _import_ray() -> Any:
    """The ray module, or a UsageError that says how to install it."""
    try:
        import ray
    except ImportError:
        raise UsageError("--backend", "ray: Ray is not installed: pip install 'ftcbf-mj[ray]'") from None
    return ray


def _start_ray(ray: Any, workers: int, address: str | None) -> bool:
    """Start a local Ray instance or join ``address``; True if this call started it (and must shut it down)."""
    os.environ.setdefault("RAY_USAGE_STATS_ENABLED", "0")
    if ray.is_initialized():
        return False
    kwargs: dict = {"include_dashboard": False, "log_to_driver": False}
    if address:
        kwargs["address"] = address
    else:
        kwargs["num_cpus"] = workers
    try:
        ray.init(**kwargs)
    except Exception as exc:  # a wrong --address, no cluster there
        raise UsageError("--address", f"{address or 'local'}: " + one_line(f"cannot start/join Ray: {exc}")) from None
    return True


def _run_ray(ray, sweep, todo, handle, stop, bar) -> bool:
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
                    reply = {"status": "failed", "error": one_line(f"Ray task failed: {type(exc).__name__}: {exc}")}
                handle(spec, reply)
            bar.update()
    except BaseException:
        for ref in pending:
            ray.cancel(ref, force=True)
        raise
    return interrupted

