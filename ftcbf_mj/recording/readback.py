"""Reading recordings back, and the ``rerun`` executable: checks and tests.

* :func:`read_scalar_series`, :func:`list_entities`: values and entities of an ``.rrd`` file,
  read with rerun's own reader (no extra dependency); chunks of one entity may be split and
  are concatenated and sorted by ``sim_time``.
* :func:`verify` runs ``rerun rrd verify``; :func:`rerun_executable` finds the ``rerun``
  program, which :mod:`ftcbf_mj.viewer` (the one place that opens a recording) starts.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
from rerun.chunk import RrdReader

from .types import TIMELINE

__all__ = ["read_scalar_series", "list_entities", "verify", "rerun_executable"]


# --------------------------------------------------------------------------- read-back
def _chunks(path: str | os.PathLike, entity_path: str | None = None, is_static: bool | None = False) -> list:
    """The file's chunks, optionally only those of ``entity_path`` and only static/temporal ones."""
    stream = RrdReader(str(path)).stream()
    kw = {}
    if entity_path is not None:
        kw["content"] = entity_path
    if is_static is not None:
        kw["is_static"] = is_static
    return stream.filter(**kw).to_chunks() if kw else stream.to_chunks()


def _norm(p: str) -> str:
    return "/" + p.strip("/")


def _series_names(path: str | os.PathLike, entity_path: str) -> list[str]:
    """The legend names (static ``SeriesLines:names``) of a Scalars entity."""
    for c in _chunks(path, entity_path, True):
        rb = c.to_record_batch()
        if "SeriesLines:names" in rb.schema.names and rb.num_rows:
            return [str(x) for x in (rb.column("SeriesLines:names")[rb.num_rows - 1].as_py() or [])]
    return []


def _read_scalars(path: str | os.PathLike, want: str) -> tuple[np.ndarray, np.ndarray] | None:
    ts, vs = [], []
    for c in _chunks(path, want):
        if _norm(str(c.entity_path)) != want:
            continue
        rb = c.to_record_batch()
        names = rb.schema.names
        if TIMELINE not in names or "Scalars:scalars" not in names:
            continue
        tcol = rb.column(TIMELINE).cast("int64").to_numpy(zero_copy_only=False)
        scol = rb.column("Scalars:scalars")
        for k in range(rb.num_rows):
            v = scol[k].values
            if v is None:
                continue
            ts.append(tcol[k] * 1e-9)
            vs.append(np.asarray(v.to_numpy(zero_copy_only=False), np.float64))
    if not ts:
        return None
    t = np.asarray(ts)
    order = np.argsort(t, kind="stable")
    widths = {len(v) for v in vs}
    if widths == {1}:
        vals = np.array([v[0] for v in vs])
    else:
        vals = np.full((len(vs), max(widths)), np.nan)
        for k, v in enumerate(vs):
            vals[k, : len(v)] = v
    return t[order], vals[order]


def read_scalar_series(path: str | os.PathLike, entity_path: str) -> tuple[np.ndarray, np.ndarray]:
    """(sim_time in s, values) of one Scalars entity, sorted by time, split chunks concatenated.

    values is (T,) for a single series and (T, N) for a multi-instance one (``agents/<q>``).
    ``agents/<name>/<q>`` selects that agent's column of ``agents/<q>`` (NaN kept: a NaN is
    a step where the value did not exist, e.g. a margin with no neighbour).
    Returns two empty arrays when the entity holds no scalars.
    """
    want = _norm(entity_path)
    got = _read_scalars(path, want)
    if got is None:
        parts = want.strip("/").split("/")
        if len(parts) == 3 and parts[0] == "agents":
            name, q = parts[1], parts[2]
            names = [x.removesuffix(" bound") for x in _series_names(path, f"/agents/{q}")]
            if name in names:
                multi = _read_scalars(path, f"/agents/{q}")
                if multi is not None:
                    t, v = multi
                    v = v.reshape(len(t), -1)
                    return t, v[:, names.index(name)]
        return np.zeros(0), np.zeros(0)
    return got


def list_entities(path: str | os.PathLike) -> list[str]:
    """Sorted entity paths holding data (static or temporal), excluding recording properties."""
    out = set()
    for c in _chunks(path, None, None):
        p = _norm(str(c.entity_path))
        if not p.startswith("/__"):
            out.add(p)
    return sorted(out)


# --------------------------------------------------------------------------- CLI helpers
def rerun_executable() -> str:
    """The `rerun` executable of the installed rerun-sdk: next to sys.executable, else on PATH."""
    here = Path(sys.executable).parent / ("rerun.exe" if os.name == "nt" else "rerun")
    if here.exists():
        return str(here)
    found = shutil.which("rerun")
    if found:
        return found
    raise FileNotFoundError("no `rerun` executable next to the interpreter or on PATH (is rerun-sdk installed?)")


def _cli_env() -> dict[str, str]:
    env = dict(os.environ)
    env.setdefault("RERUN_ANALYTICS", "0")
    return env


def verify(path: str | os.PathLike, *, check_footers: bool = True, timeout: float = 120.0) -> tuple[bool, str]:
    """Run ``rerun rrd verify`` on a file: (passed, combined output).

    A file whose writer was killed has no RRD footer; pass ``check_footers=False`` to check
    only that its data loads (footers are otherwise checked, the CLI default).
    """
    cmd = [rerun_executable(), "rrd", "verify", f"--check-footers={'true' if check_footers else 'false'}", str(path)]
    try:
        p = subprocess.run(cmd, capture_output=True, text=True, timeout=timeout, env=_cli_env())
    except (OSError, subprocess.TimeoutExpired) as exc:
        return False, f"{type(exc).__name__}: {exc}"
    return p.returncode == 0, (p.stdout + p.stderr).strip()
