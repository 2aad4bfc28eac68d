"""Running the stress suite: one seed (run and check), a batch in a process pool, its figures.

``run_seed(seed)`` runs the scene of :func:`.scenes.scene_for_seed` on MuJoCo and returns a
:class:`.checks.RunCheck` whose ``problems`` list is empty when every check holds; with a
recording folder it also records the run and verifies the recording.  ``run_many`` runs a
batch, ``figures`` sums it up (the figures docs/reliability.md reports).  ``swap_table``
runs the symmetric swaps of Remark 4 with and without the deadlock bias.
"""

from __future__ import annotations

import math
import multiprocessing as mp
import os
import tempfile
import time
import warnings
from pathlib import Path
from typing import Any, Callable, Iterable, Sequence

from ...api import run
from ...options import ENGINES
from ... import recording as _recording  # its names load on first use: rerun only when verifying
from ...scene import apply_overrides
from .checks import RunCheck, check_result, recording_event_texts
from .scenes import ROBOT_MIXES, scene_for_seed, symmetric_swap

Progress = Callable[[int, int, RunCheck], None]  # (done, total, the latest check)


def run_seed(seed: int, *, recording_dir: str | Path | None = None, engine: str = "mujoco",
             duration: float | None = None, overrides: list[str] | None = None) -> RunCheck:
    """Run the stress scene of ``seed`` and check it; with ``recording_dir`` also record and verify.

    ``overrides`` (``--set`` strings such as ``"controller.inside_reach=paper"``) are applied to
    every seed's scene: the same suite, checks and seeds, on a variant of the controller.
    """
    data = scene_for_seed(seed, duration=duration)
    if overrides:
        data = apply_overrides(data, overrides)
    t0 = time.perf_counter()
    out = Path(recording_dir) / f"seed_{seed}" if recording_dir is not None else None
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # scene warnings (unreachable goals, ...) are expected here
            res = run(data, engine=engine, out_dir=out, recording=out is not None)
    except Exception as exc:  # a crash is a finding, not a stopped suite
        chk = RunCheck(seed=seed, n_agents=data["fleet"]["count"])
        chk.problems.append(f"run raised {type(exc).__name__}: {exc}")
        return chk
    chk = check_result(res, seed)
    chk.wall_s = time.perf_counter() - t0
    chk.info = {"robot": data["fleet"]["robot"], "layout": data["fleet"]["layout"],
                "eps": data["controller"]["measurement_error"], "d_s": data["controller"]["safety_distance"],
                "uncontrolled": data["fleet"].get("uncontrolled", 0),
                "noncooperative": data["fleet"].get("noncooperative", 0),
                "fault_kinds": [f["kind"] for f in data.get("faults", [])]}
    if out is not None:
        ok, msg = _recording.verify(out / "recording.rrd")
        chk.recording_verified = ok
        if not ok:
            chk.problems.append(f"recording does not verify: {msg[-300:]}")
        if data.get("faults"):
            texts = recording_event_texts(out / "recording.rrd")
            if not any(x.startswith("[fault]") for x in texts):
                chk.problems.append("faults missing from the recording's event log")
    return chk


def _work(args) -> dict:
    seed, rec_dir, overrides = args
    return run_seed(seed, recording_dir=rec_dir, overrides=overrides).__dict__


def run_many(seeds: Iterable[int], *, jobs: int | None = None, record_every: int = 0,
             recording_dir: str | Path | None = None, progress: Progress | None = None,
             overrides: list[str] | None = None) -> list[RunCheck]:
    """Run many seeds in a process pool; every ``record_every``-th seed is recorded and verified."""
    seeds = list(seeds)
    jobs = jobs or os.cpu_count() or 1
    tmp = None
    if record_every and recording_dir is None:
        tmp = tempfile.TemporaryDirectory(prefix="ftcbf-stress-")
        recording_dir = tmp.name
    tasks = [(s, str(recording_dir) if record_every and k % record_every == 0 else None, overrides)
             for k, s in enumerate(seeds)]
    out: list[RunCheck] = []
    try:
        if jobs == 1:
            it = map(_work, tasks)
            for r in it:
                out.append(RunCheck(**r))
                if progress:
                    progress(len(out), len(tasks), out[-1])
        else:
            ctx = mp.get_context("spawn")
            with ctx.Pool(jobs) as pool:
                for r in pool.imap_unordered(_work, tasks, chunksize=2):
                    out.append(RunCheck(**r))
                    if progress:
                        progress(len(out), len(tasks), out[-1])
    finally:
        if tmp is not None:
            tmp.cleanup()
    out.sort(key=lambda c: c.seed)
    return out


def figures(checks: list[RunCheck], wall_s: float | None = None) -> dict:
    """The stress suite's figures (docs/reliability.md)."""
    fin = lambda xs: [x for x in xs if math.isfinite(x)]  # noqa: E731
    worst = min(fin(c.worst_covered_margin for c in checks), default=math.inf)
    worst_seed = next((c.seed for c in checks if c.worst_covered_margin == worst), None)
    kinds: dict[str, int] = {}
    for c in checks:
        for k in c.info.get("fault_kinds", []):
            kinds[k] = kinds.get(k, 0) + 1
    return {
        "runs": len(checks),
        "seeds": f"{min(c.seed for c in checks)}..{max(c.seed for c in checks)}" if checks else "",
        "failed_seeds": [c.seed for c in checks if c.problems],
        "agents_total": sum(c.n_agents for c in checks),
        "worst_covered_margin_m": worst,
        "worst_covered_margin_seed": worst_seed,
        "worst_excused_margin_m": min(fin(c.worst_excused_margin for c in checks), default=math.inf),
        "excused_pair_steps_under_ds": sum(c.excused_pair_steps for c in checks),
        "runs_with_excused_violations": sum(c.excused_pair_steps > 0 for c in checks),
        "excused_reliable_pair_steps_under_ds": sum(c.excused_reliable_pair_steps for c in checks),
        "runs_with_excused_reliable_violations": sum(c.excused_reliable_pair_steps > 0 for c in checks),
        "worst_excused_reliable_margin_m": min(fin(c.worst_excused_reliable_margin for c in checks), default=math.inf),
        "excused_unforced_pair_steps_under_ds": sum(c.excused_unforced_pair_steps for c in checks),
        "runs_with_excused_unforced_violations": sum(c.excused_unforced_pair_steps > 0 for c in checks),
        "worst_excused_unforced_margin_m": min(fin(c.worst_excused_unforced_margin for c in checks), default=math.inf),
        "inherited_pair_steps_under_ds": sum(c.inherited_pair_steps for c in checks),
        "runs_with_inherited_violations": sum(c.inherited_pair_steps > 0 for c in checks),
        "worst_inherited_margin_m": min(fin(c.worst_inherited_margin for c in checks), default=math.inf),
        "worst_uncovered_margin_m": min(fin(c.worst_uncovered_margin for c in checks), default=math.inf),
        "uncovered_pair_steps_under_ds": sum(c.uncovered_violations for c in checks),
        "fallback_agent_steps": sum(c.fallbacks for c in checks),
        "fallbacks_infeasible": sum(c.fallbacks_infeasible for c in checks),
        "runs_with_fallbacks": sum(c.fallbacks > 0 for c in checks),
        "deadlocks_detected": sum(c.deadlocks for c in checks),
        "deadlocks_resolved": sum(c.deadlocks - c.deadlocked_at_end for c in checks),
        "runs_with_deadlocks": sum(c.deadlocks > 0 for c in checks),
        "collision_events": sum(c.collisions for c in checks),
        "recordings_verified": sum(c.recording_verified is True for c in checks),
        "recordings_checked": sum(c.recording_verified is not None for c in checks),
        "robots": {k: sum(c.info.get("robot") == k for c in checks) for k in ROBOT_MIXES},
        "with_uncontrolled": sum(c.info.get("uncontrolled", 0) > 0 for c in checks),
        "with_noncooperative": sum(c.info.get("noncooperative", 0) > 0 for c in checks),
        "fault_kinds": kinds,
        "failed_by_robot": {k: sum(bool(c.problems) for c in checks if c.info.get("robot") == k)
                            for k in ROBOT_MIXES},
        "worst_covered_margin_by_robot_m": {
            k: min(fin(c.worst_covered_margin for c in checks if c.info.get("robot") == k), default=math.inf)
            for k in ROBOT_MIXES},
        "max_eps_m": max((c.info.get("eps", 0.0) for c in checks), default=0.0),
        "wall_time_s": wall_s,
        "sim_wall_s_sum": sum(c.wall_s for c in checks),
    }


def parse_seeds(text: str) -> list[int]:
    """``"A:B"`` (the half-open range) or ``"a,b,c"``; raises ValueError otherwise."""
    if ":" in text:
        a, b = text.split(":", 1)
        return list(range(int(a), int(b)))
    return [int(x) for x in text.split(",")]


def swap_outcome(n: int, *, bias: float | None, engine: str, eps: float = 0.0, estimate_model: str = "uniform",
                 radius: float = 10.0, duration: float = 10.0, robot: str = "holonomic") -> dict:
    """Run one perfectly symmetric swap and say how it ended."""
    res = run(symmetric_swap(n, radius=radius, bias=bias, eps=eps, estimate_model=estimate_model,
                             duration=duration, robot=robot), engine=engine, recording=False)
    s = res.summary
    arr = [a for a in s["arrival_time_s"] if a is not None]
    return {"n": n, "bias": bias, "engine": engine, "eps": eps, "estimate_model": estimate_model, "robot": robot,
            "radius": radius, "arrived": s["goals_reached"], "finished": s["goals_reached"] == n,
            "last_arrival_s": max(arr) if arr else None, "deadlocks": s["deadlocks"],
            "min_pair_distance_m": s["min_pair_distance_m"], "safety_distance_m": s["safety_distance_m"],
            "qp_failures": s["qp_failures"], "collisions": s["collisions"]}


def _swap_work(kw: dict) -> dict:
    return swap_outcome(**kw)


def swap_table(ns: Sequence[int] = (2, 4, 6, 8, 10), *, engines: Sequence[str] = ENGINES,
               variants: list[dict] | None = None, jobs: int | None = None, **common: Any) -> list[dict]:
    """Every (n, engine, variant, bias on/off) symmetric swap, in a process pool."""
    variants = variants or [dict(eps=0.0, estimate_model="uniform"), dict(eps=0.2, estimate_model="worst_case")]
    tasks = [dict(n=n, bias=b, engine=e, **v, **common) for v in variants for e in engines for n in ns
             for b in (0.0, None)]
    ctx = mp.get_context("spawn")
    with ctx.Pool(jobs or os.cpu_count() or 1) as pool:
        return pool.map(_swap_work, tasks)
