"""A sweep's folder: the finished runs' files in ``runs/<id>/`` and the table ``results.csv``.

A run is stored only once it finished, ``summary.json`` last and atomically, so a run folder
with a complete ``summary.json`` (not marked interrupted) is a finished run and a resumed sweep
does not run it again.  ``results.csv`` has one row per planned run in the sweep's order:
``index, run_id, run_dir, status, <swept keys...>, seed, error``, then every scalar field of
``summary.json`` (nested tables flattened as ``events.fallback``).
"""

from __future__ import annotations

import csv
import io
import json
import math
import os
from pathlib import Path
from typing import Any, Mapping, Sequence

from .plan import RunSpec, Sweep

# Fields of summary.json that measure the machine, not the simulation: they differ between
# two runs of the same scene and are left out of "identical results" comparisons.
WALL_TIME_FIELDS = ("wall_time_s", "real_time_factor", "controller_us_per_agent_step", "qp_solve_us_mean")
WALL_TIME_PREFIXES = ("timing_us_per_agent_step.",)


def run_complete(run_dir: Path) -> bool:
    """A finished run: summary.json parses and is not marked interrupted."""
    try:
        summary = json.loads((run_dir / "summary.json").read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return False
    return isinstance(summary, dict) and summary.get("interrupted") is False and "steps" in summary


def store_run(out: Path, sweep: Sweep, spec: RunSpec, reply: dict) -> None:
    """Write a finished run into runs/<id>/, summary.json last (atomic)."""
    run_dir = out / "runs" / spec.run_id
    run_dir.mkdir(parents=True, exist_ok=True)
    (run_dir / "error.txt").unlink(missing_ok=True)
    meta = {"run_id": spec.run_id, "index": spec.index, "scene": sweep.scene_path, "sweep": sweep.source,
            "values": spec.values, "seed": spec.seed, "overrides": spec.overrides}
    write_atomic(run_dir / "run.json", (json.dumps(meta, indent=2) + "\n").encode("utf-8"))
    files = reply["files"]
    for name, blob in files.items():
        if name != "summary.json":
            write_atomic(run_dir / name, blob)
    write_atomic(run_dir / "summary.json", files["summary.json"])


def store_failure(out: Path, spec: RunSpec, reply: dict) -> None:
    """Write a failed run's traceback (or error line) to runs/<id>/error.txt."""
    run_dir = out / "runs" / spec.run_id
    run_dir.mkdir(parents=True, exist_ok=True)
    write_atomic(run_dir / "error.txt", (reply.get("traceback") or reply.get("error", "")).encode("utf-8"))


def write_atomic(path: Path, blob: bytes) -> None:
    """Write ``blob`` to ``path`` through a temporary file and a rename: readers never see half a file."""
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_bytes(blob)
    os.replace(tmp, path)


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
    """A summary field that measures the machine, not the simulation (see :data:`WALL_TIME_FIELDS`)."""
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
    write_atomic(path, buf.getvalue().encode("utf-8"))


def read_csv(path: str | Path) -> list[dict]:
    """results.csv back as a list of dicts of strings (for comparisons and plots)."""
    with open(path, newline="", encoding="utf-8") as fh:
        return list(csv.DictReader(fh))
