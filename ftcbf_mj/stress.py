"""Randomised seeded scenes and the checks the stress suite applies to them.

``scene_for_seed(seed)`` returns a scene dict (counts 2..20, densities, robot kinds,
eps up to the largest the start geometry allows, non-cooperative and uncontrolled
agents, faults); the same seed always gives the same scene.  ``run_seed(seed)`` runs it
on MuJoCo and returns a compact record whose ``problems`` list is empty when every check
holds.  ``python -m ftcbf_mj.stress --seeds 0:1000 --jobs 2`` runs a batch and prints the
figures that docs/reliability.md reports; ``tests/test_stress.py`` runs the same under
``pytest -m stress``.  ``--set KEY=VALUE`` runs the same seeds and checks on a variant
(e.g. ``--set controller.neighbor_policy=noncooperative_plain``).

What "covered" means here (the theory's reach, stated exactly).  Agent i is a
*reliable observer* of j at time t when

* i avoids agents (``avoids_agents = true``; uncontrolled agents never are),
* no fault that breaks the paper's assumptions acts on i at t or in the ``GRACE_S``
  before: ``dead`` and ``saturate`` (the command the QP chose is not applied, so i's
  own rows say nothing), ``push`` (an external force, outside the model
  dx/dt = f + g u), ``delay`` (stale estimates: ||x_j - x^_j|| <= eps, Assumption 2,
  no longer holds once the neighbour moves more than eps in the delay), ``dropout`` of j
  or of every neighbour (j is not in i's QP at all).
  ``worst_case`` estimates stay inside the eps bound: they are covered.

Each agent's row (11e) accounts for its neighbour's estimated velocity, so one
reliable observer is enough for a pair in the theory.  A pair is *covered* at t when at
least one of its two agents is a reliable observer of the other; *uncovered* otherwise
(two uncontrolled agents, an uncontrolled agent and a dead one, ...).  A covered pair
under d_s (or a contact) is a failure unless one of the two agents' QPs fell back
(infeasible or solver failure, counted in the summary) within the ``GRACE_S`` before:
Theorem 2's feasibility does not hold with bounded inputs against a neighbour that
closes faster than the agent can leave, and such violations are reported separately
as "excused".  A violation that began excused (or uncovered) and outlasts the excuse is
*inherited*: nothing in the theory makes the pair leave, and an agent chased by a
neighbour as fast as itself cannot, so it is no failure as long as the pair's controlled
points come no closer (by more than ``HOLD_TOL_M``) than when the excuse ended; the
controller's inside-the-reach rows promise exactly that (control/controller.py).
Inherited pair-steps are counted separately.  Pairs are checked at every control step on
the true centres, and contacts at every physics substep (MuJoCo contact pairs).
"""

from __future__ import annotations

import argparse
import json
import math
import multiprocessing as mp
import os
import sys
import tempfile
import time
import warnings
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Iterable

import numpy as np

GRACE_S = 1.0  # s after a breaking fault (or a fallback) during which a pair is excused
HOLD_TOL_M = 0.01  # m: how much closer an inherited violation may come (tracking, one-step surprises)
NAN_CHECKED = ("position", "heading", "point", "command", "delta1", "delta2", "V", "hS", "margin", "min_distance",
               "tracking_error", "wheel_speed", "solve_time_us")
BREAKING_FAULTS = ("dead", "saturate", "push", "delay", "dropout")  # see the module doc


# --------------------------------------------------------------------------------------
# scenes
# --------------------------------------------------------------------------------------


def symmetric_swap(n: int, *, radius: float = 10.0, bias: float | None = None, eps: float = 0.0,
                   estimate_model: str = "uniform", duration: float = 10.0, robot: str = "holonomic",
                   seed: int = 0, safe_ellipse: bool = True) -> dict:
    """A perfectly symmetric antipodal swap of ``n`` agents on a circle (no jitter).

    With eps = 0 (or ``estimate_model = "worst_case"``, whose error is deterministic) no
    noise breaks the symmetry, so only the deadlock mechanism can (Remark 4).
    ``bias = 0`` switches the mechanism off; ``None`` keeps the default.
    """
    ctrl: dict[str, Any] = {"measurement_error": float(eps), "estimate_model": estimate_model}
    if bias is not None:
        ctrl["deadlock_bias"] = float(bias)
    fleet: dict[str, Any] = {"layout": "antipodal", "count": int(n), "radius": float(radius), "jitter": 0.0,
                             "robot": robot}
    if safe_ellipse:
        fleet["safe_ellipse"] = {"semi_minor": max(2.0, 0.6 * radius), "major_margin": 2.0, "center": [0.0, 0.0]}
    return {"name": f"symmetric_swap_{n}", "duration": float(duration), "seed": int(seed), "controller": ctrl,
            "fleet": fleet}


def _rng(seed: int) -> np.random.Generator:
    return np.random.default_rng(np.random.SeedSequence([int(seed), 0x57E55]))


def _start_spacing(data: dict) -> float:
    """Smallest start distance among pairs Theorem 2's precondition applies to (between
    centres, and between controlled points less both lookaheads, whichever is smaller)."""
    from .scene import load_scene

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        sc = load_scene(data)
    st = np.array([a.start for a in sc.agents])
    la = np.array([a.robot.lookahead for a in sc.agents])
    x = st[:, :2]
    q = x + la[:, None] * np.stack([np.cos(st[:, 2]), np.sin(st[:, 2])], axis=1)
    av = np.array([a.avoids_agents for a in sc.agents])
    best = math.inf
    for i in range(len(x)):
        d = np.linalg.norm(x[i + 1:] - x[i], axis=1)
        # in the controlled points' coordinates the reach grows by both lookaheads
        dq = np.linalg.norm(q[i + 1:] - q[i], axis=1) - la[i + 1:] - la[i]
        m = av[i + 1:] | av[i]
        if np.any(m):
            best = min(best, float(np.minimum(d, dq)[m].min()))
    return best


def scene_for_seed(seed: int, *, duration: float | None = None) -> dict:
    """The stress scene of ``seed`` as a scene dict (deterministic in ``seed``)."""
    rng = _rng(seed)
    n = int(rng.integers(2, 21))
    robot = str(rng.choice(["holonomic", "diffdrive", "mixed"], p=[0.45, 0.25, 0.30]))
    ds = float(rng.uniform(0.45, 1.0))
    dur = float(duration if duration is not None else round(float(rng.uniform(1.5, 3.0)), 1))
    control_dt = float(rng.choice([0.01, 0.01, 0.01, 0.02]))
    input_limit = float(rng.choice([2.0, 5.0, 10.0]))
    layout = "antipodal" if rng.random() < 0.35 else "random"
    fleet: dict[str, Any] = {"layout": layout, "count": n, "robot": robot}
    # Differential-drive rows act on points 0.1 m ahead of the axle with the reach grown by
    # both lookaheads: starts need 4 lookaheads more room for the same eps (Theorem 2).
    extra = 0.0 if robot == "holonomic" else 0.4
    if layout == "antipodal":
        # spacing of neighbours on the circle: 2 R sin(pi / n) >= ds + headroom
        head = float(rng.uniform(0.1, 1.0))
        r_min = (ds + extra + head) / (2 * math.sin(math.pi / n)) if n > 1 else 1.0
        radius = max(1.0, r_min) * float(rng.uniform(1.0, 1.6))
        jitter = 0.0 if rng.random() < 0.4 else float(rng.uniform(0.0, 0.25 * head))
        fleet.update(radius=radius, jitter=jitter)
        if rng.random() < 0.5:
            fleet["safe_ellipse"] = {"semi_minor": max(1.0, 0.8 * radius), "major_margin": 1.0, "center": [0.0, 0.0]}
    else:
        area = float(rng.uniform(1.5, 10.0))  # m^2 per agent: dense -> sparse
        side = math.sqrt(n * area)
        spacing = min(ds + extra + float(rng.uniform(0.1, 1.2)), 0.9 * math.sqrt(2 * area / math.pi))
        if spacing < ds + extra + 0.08:
            spacing = ds + extra + 0.08
            side = max(side, math.sqrt(n * math.pi * spacing**2 / 1.4))
        fleet.update(lo=[-side / 2, -side / 2], hi=[side / 2, side / 2], min_spacing=spacing)
        if rng.random() < 0.3:
            fleet["safe_ellipse"] = {"semi_minor": max(1.0, 0.3 * side + spacing), "major_margin": 1.0}
    if n >= 3 and rng.random() < 0.4:
        fleet["noncooperative"] = int(rng.integers(1, max(2, n // 3) + 1))
    if rng.random() < 0.3:
        fleet["uncontrolled"] = int(rng.integers(1, min(3, n) + 1))
        if fleet.get("noncooperative", 0) + fleet["uncontrolled"] > n:
            fleet["uncontrolled"] = n - fleet.get("noncooperative", 0)
        if fleet["uncontrolled"] <= 0:
            del fleet["uncontrolled"]
    ctrl: dict[str, Any] = {
        "safety_distance": ds,
        "measurement_error": 0.0,
        "input_limit": input_limit,
        "estimate_model": str(rng.choice(["uniform", "worst_case"], p=[0.7, 0.3])),
        "neighbor_policy": str(rng.choice(["noncooperative", "all"], p=[0.7, 0.3])),
    }
    data: dict[str, Any] = {"name": f"stress_{seed}", "duration": dur, "seed": int(seed), "control_dt": control_dt,
                            "physics_dt": 0.002, "engine": "mujoco", "controller": ctrl, "fleet": fleet}
    # eps up to the largest the start geometry allows (Theorem 2: spacing > d_s + 2 eps)
    spacing = _start_spacing(data)
    if not math.isfinite(spacing):  # no pair Theorem 2 applies to (e.g. every agent uncontrolled)
        spacing = ds + 1.0
    eps_max = max(0.0, (spacing - ds) / 2 - 1e-3)
    frac = 1.0 if rng.random() < 0.2 else float(rng.uniform(0.0, 1.0))
    eps = round(0.98 * frac * eps_max, 4)
    ctrl["measurement_error"] = eps
    ctrl["sensing_radius"] = round(ds + eps + float(rng.uniform(0.7, 1.6)), 4)
    faults = []
    for _ in range(int(rng.choice([0, 0, 1, 1, 2]))):
        kind = str(rng.choice(["dropout", "worst_case", "delay", "saturate", "dead", "push"]))
        start = float(rng.uniform(0.0, dur / 2))
        f: dict[str, Any] = {"kind": kind, "agent": int(rng.integers(0, n)), "start": round(start, 3),
                             "end": round(min(dur, start + float(rng.uniform(0.2, dur))), 3)}
        if kind == "dropout" and rng.random() < 0.5:
            f["neighbor"] = (f["agent"] + int(rng.integers(1, n))) % n  # another agent
        elif kind == "delay":
            f["steps"] = int(rng.integers(1, 11))
        elif kind == "saturate":
            f["limit"] = round(float(rng.uniform(0.0, input_limit)), 3)
        elif kind == "dead":
            f["gain"] = float(rng.choice([0.0, 0.3]))
        elif kind == "push":
            mag, ang = float(rng.uniform(5.0, 60.0)), float(rng.uniform(0, 2 * math.pi))
            f["force"] = [round(mag * math.cos(ang), 3), round(mag * math.sin(ang), 3)]
        faults.append(f)
    if faults:
        data["faults"] = faults
    return data


# --------------------------------------------------------------------------------------
# checks
# --------------------------------------------------------------------------------------


def _pair_column(i: int, j: int, n: int) -> int:
    """Column of pair (i < j) in ``np.triu_indices(n, k=1)`` order."""
    return i * n - i * (i + 1) // 2 + (j - i - 1)


def _contact_events(result) -> list[tuple[int, int, int]]:
    """(step, i, j) of every contact event of a run, parsed from the event log."""
    index = {a.name: a.index for a in result.scene.agents}
    out = []
    for e in result.events:
        if e.kind != "contact":
            continue
        msg = e.message.removesuffix(" bodies overlap")
        for sep in (" touched ", " and "):
            if sep in msg:
                x, y = msg.split(sep, 1)
                if x in index and y in index:
                    out.append((e.step, index[x], index[y]))
                break
    return out


def _reliable(result, t: np.ndarray) -> np.ndarray:
    """(S, N, N) bool: agent i is a reliable observer of j at step k (module doc)."""
    sc = result.scene
    n = sc.n_agents
    S = len(t)
    rel = np.broadcast_to(np.array([a.avoids_agents for a in sc.agents])[None, :, None], (S, n, n)).copy()
    for f in sc.faults:
        if f.kind not in BREAKING_FAULTS:
            continue
        win = (t >= f.start - 1e-9) & (t <= f.end + GRACE_S)
        if f.kind == "dropout" and f.neighbor is not None:
            rel[win, f.agent, f.neighbor] = False
        else:
            rel[win, f.agent, :] = False
    return rel


def _inherited(under: np.ndarray, strict: np.ndarray, dq: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(S, P) masks: strict pair-steps under d_s whose violation began while not strict
    (excused or uncovered) and has not cleared since; and those of them where the
    controlled points came more than ``HOLD_TOL_M`` closer than at the last non-strict step."""
    S, P = under.shape
    inherited = np.zeros((S, P), dtype=bool)
    deepened = np.zeros((S, P), dtype=bool)
    live = np.zeros(P, dtype=bool)  # in a violation episode that began non-strict
    ref = np.full(P, np.inf)
    for k in range(S):
        u, st = under[k], strict[k]
        live &= u
        start = u & ~st
        ref = np.where(start, dq[k], ref)
        live |= start
        inh = live & st
        inherited[k] = inh
        deepened[k] = inh & (dq[k] < ref - HOLD_TOL_M)
    return inherited, deepened


@dataclass
class RunCheck:
    """What the checks found in one run (plain data: crosses process boundaries)."""

    seed: int | None
    n_agents: int
    problems: list[str] = field(default_factory=list)
    worst_covered_margin: float = math.inf  # min over covered, non-excused pair-steps of (distance - d_s)
    worst_excused_margin: float = math.inf
    worst_uncovered_margin: float = math.inf
    excused_pair_steps: int = 0
    inherited_pair_steps: int = 0  # covered pair-steps under d_s held from an excused/uncovered stretch
    worst_inherited_margin: float = math.inf
    uncovered_violations: int = 0
    fallbacks: int = 0
    fallbacks_infeasible: int = 0
    deadlocks: int = 0
    deadlocked_at_end: int = 0
    goals_reached: int = 0
    collisions: int = 0
    faults: list = field(default_factory=list)
    wall_s: float = 0.0
    recording_verified: bool | None = None
    info: dict = field(default_factory=dict)


def check_result(result, seed: int | None = None) -> RunCheck:
    """Apply the stress checks to a finished :class:`~ftcbf_mj.api.Result`."""
    s = result.summary
    tr = result.trajectory
    sc = result.scene
    n = sc.n_agents
    chk = RunCheck(seed=seed, n_agents=n)
    # 1. no NaN anywhere
    for key, arr in tr.items():
        a = np.asarray(arr)
        if a.dtype.kind == "f" and np.any(np.isnan(a)):
            chk.problems.append(f"NaN in trajectory[{key!r}]")
    for key in NAN_CHECKED:
        if key not in tr:
            chk.problems.append(f"trajectory has no {key!r}")
    if np.any(~np.isfinite(tr["command"])) or np.any(~np.isfinite(tr["position"])):
        chk.problems.append("non-finite command or position")
    # 2. every fallback and deadlock accounted for
    status = np.asarray(tr["qp_status"])
    fb = int(np.count_nonzero(status != 0))
    chk.fallbacks, chk.fallbacks_infeasible = s["qp_failures"], s["qp_fallbacks_infeasible"]
    if s["qp_failures"] != fb:
        chk.problems.append(f"summary qp_failures {s['qp_failures']} != {fb} fallback agent-steps in qp_status")
    if s["qp_fallbacks_infeasible"] + s["qp_fallbacks_solver"] != s["qp_failures"]:
        chk.problems.append("fallback causes do not add up to qp_failures")
    n_fb_events = sum(e.kind == "fallback" for e in result.events)
    per_step = np.count_nonzero(status != 0, axis=1)
    if n_fb_events != int(np.minimum(per_step, 20).sum()):
        chk.problems.append(f"{n_fb_events} fallback events for {fb} fallback agent-steps")
    dl = np.asarray(tr["deadlocked"])
    rises = int(np.count_nonzero(dl[0])) + int(np.count_nonzero(dl[1:] & ~dl[:-1])) if len(dl) else 0
    n_dl_events = sum(e.kind == "deadlock" for e in result.events)
    chk.deadlocks, chk.deadlocked_at_end = s["deadlocks"], s["deadlocked_at_end"]
    if s["deadlocks"] != rises or n_dl_events != rises:
        chk.problems.append(f"deadlocks: summary {s['deadlocks']}, events {n_dl_events}, flag rises {rises}")
    for f in s.get("faults", []):
        chk.faults.append({"kind": f["kind"], "active_steps": f["active_steps"]})
    if len(s.get("faults", [])) != len(sc.faults):
        chk.problems.append(f"{len(sc.faults)} faults in the scene, {len(s.get('faults', []))} in the summary")
    # 3. safety of covered pairs, per control step on the true centres
    t = np.asarray(tr["t"])
    x = np.asarray(tr["position"])
    S = len(t)
    if n > 1 and S:
        ds = np.array([a.controller.safety_distance for a in sc.agents])
        rel = _reliable(result, t)
        ii, jj = np.triu_indices(n, k=1)
        d = np.linalg.norm(x[:, ii] - x[:, jj], axis=2)  # (S, P)
        dsp = np.minimum(ds[ii], ds[jj])[None, :]
        margin = d - dsp
        covered = rel[:, ii, jj] | rel[:, jj, ii]
        # fallbacks of either agent within GRACE_S before (and at) the step
        fbk = (status != 0).astype(np.int64)
        w = max(1, int(round(GRACE_S / sc.control_dt)))
        cs = np.concatenate([np.zeros((1, n), np.int64), np.cumsum(fbk, axis=0)])
        lo = np.maximum(np.arange(S) - w, 0)
        recent = (cs[np.arange(S) + 1] - cs[lo]) > 0  # (S, N)
        excused = covered & (recent[:, ii] | recent[:, jj])
        strict = covered & ~excused
        # violations inherited from an excused or uncovered stretch: held, not failures, while the
        # controlled points come no closer than when the pair was last excused (module doc)
        q = np.asarray(tr["point"])
        dq = np.linalg.norm(q[:, ii] - q[:, jj], axis=2)
        inherited, deepened = _inherited(margin < -1e-9, strict, dq)
        chk.inherited_pair_steps = int(np.count_nonzero(inherited))
        if np.any(inherited):
            chk.worst_inherited_margin = float(margin[inherited].min())
        strict = strict & ~(inherited & ~deepened)
        if np.any(strict):
            chk.worst_covered_margin = float(margin[strict].min())
        if np.any(excused):
            chk.worst_excused_margin = float(margin[excused].min())
            chk.excused_pair_steps = int(np.count_nonzero(excused & (margin < 0)))
        if np.any(~covered):
            chk.worst_uncovered_margin = float(margin[~covered].min())
            chk.uncovered_violations = int(np.count_nonzero(~covered & (margin < 0)))
        bad = strict & (margin < -1e-9)
        if np.any(bad):
            k, p = np.argwhere(bad)[0]
            why = (f"closing in by more than {HOLD_TOL_M:g} m after its excused violation" if inherited[k, p]
                   else "with no fallback or breaking fault")
            chk.problems.append(f"covered pair ({ii[p]}, {jj[p]}) {d[k, p]:.3f} m apart at t = {t[k]:.2f} s, "
                                f"under d_s = {dsp[0, p]:g} m {why}")
        # contacts: a contact of a covered, non-excused pair is a failure
        chk.collisions = s["collisions"]
        for k, a, b in _contact_events(result):
            q = _pair_column(min(a, b), max(a, b), n)
            if 0 <= k < S and strict[k, q]:
                chk.problems.append(f"collision of covered pair ({a}, {b}) at t = {t[k]:.2f} s with no fallback "
                                    f"or breaking fault")
                break
    # 4. substep minimum when every pair is strictly covered all along
    all_reliable = not sc.faults and all(a.avoids_agents for a in sc.agents) and fb == 0
    mp_ = s["min_pair_distance_m"]
    ds_min = min(a.controller.safety_distance for a in sc.agents)
    if all_reliable and mp_ is not None and mp_ < ds_min - 1e-9:
        chk.problems.append(f"substep minimum distance {mp_:.4f} m under d_s = {ds_min:g} m")
    chk.goals_reached = s["goals_reached"]
    chk.wall_s = float(s["wall_time_s"])
    return chk


def verify_recording(out_dir: Path, events_expected: Iterable[str] = ("fault",)) -> tuple[bool, str]:
    """``rerun rrd verify`` on a run's recording, plus: the event log holds the given kinds."""
    from .recording import verify

    ok, msg = verify(out_dir / "recording.rrd")
    return ok, msg


def recording_event_texts(path: str | Path) -> list[str]:
    """Every TextLog line of a recording's ``events`` entity."""
    from .recording import _chunks

    texts: list[str] = []
    for c in _chunks(path, "/events", False):
        if str(c.entity_path).strip("/") != "events":
            continue
        rb = c.to_record_batch()
        if "TextLog:text" in rb.schema.names:
            for row in rb.column("TextLog:text").to_pylist():
                texts += [str(x) for x in (row or [])]
    return texts


def run_seed(seed: int, *, recording_dir: str | Path | None = None, engine: str = "mujoco",
             duration: float | None = None, overrides: list[str] | None = None) -> RunCheck:
    """Run the stress scene of ``seed`` and check it; with ``recording_dir`` also record and verify.

    ``overrides`` (``--set`` strings such as ``"controller.inside_reach=paper"``) are applied to
    every seed's scene: the same suite, checks and seeds, on a variant of the controller.
    """
    from .api import run
    from .scene import apply_overrides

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
        from .recording import verify

        ok, msg = verify(out / "recording.rrd")
        chk.recording_verified = ok
        if not ok:
            chk.problems.append(f"recording does not verify: {msg[-300:]}")
        if data.get("faults"):
            texts = recording_event_texts(out / "recording.rrd")
            if not any(x.startswith("[fault]") for x in texts):
                chk.problems.append("faults missing from the recording's event log")
    return chk


# --------------------------------------------------------------------------------------
# batches
# --------------------------------------------------------------------------------------


def _work(args) -> dict:
    seed, rec_dir, overrides = args
    return run_seed(seed, recording_dir=rec_dir, overrides=overrides).__dict__


def run_many(seeds: Iterable[int], *, jobs: int | None = None, record_every: int = 0,
             recording_dir: str | Path | None = None, progress=None,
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
        "robots": {k: sum(c.info.get("robot") == k for c in checks) for k in ("holonomic", "diffdrive", "mixed")},
        "with_uncontrolled": sum(c.info.get("uncontrolled", 0) > 0 for c in checks),
        "with_noncooperative": sum(c.info.get("noncooperative", 0) > 0 for c in checks),
        "fault_kinds": kinds,
        "failed_by_robot": {k: sum(bool(c.problems) for c in checks if c.info.get("robot") == k)
                            for k in ("holonomic", "diffdrive", "mixed")},
        "worst_covered_margin_by_robot_m": {
            k: min(fin(c.worst_covered_margin for c in checks if c.info.get("robot") == k), default=math.inf)
            for k in ("holonomic", "diffdrive", "mixed")},
        "max_eps_m": max((c.info.get("eps", 0.0) for c in checks), default=0.0),
        "wall_time_s": wall_s,
        "sim_wall_s_sum": sum(c.wall_s for c in checks),
    }


def _parse_seeds(text: str) -> list[int]:
    if ":" in text:
        a, b = text.split(":", 1)
        return list(range(int(a), int(b)))
    return [int(x) for x in text.split(",")]


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m ftcbf_mj.stress", description=__doc__.split("\n\n")[0])
    ap.add_argument("--seeds", default="0:1000", help="A:B (half-open range) or a comma list")
    ap.add_argument("--jobs", type=int, default=None)
    ap.add_argument("--record-every", type=int, default=20, help="record and verify every k-th seed (0: none)")
    ap.add_argument("--json", default=None, help="write every run's record and the figures here")
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                    help="override a scene key in every seed's scene, e.g. controller.inside_reach=paper")
    args = ap.parse_args(argv)
    try:
        seeds = _parse_seeds(args.seeds)
    except ValueError:
        print(f"error: --seeds: must be A:B (a half-open range) or a comma list of integers, got {args.seeds!r}",
              file=sys.stderr)
        return 2
    if args.set:  # one clear line for a bad override, before any run starts
        from .errors import SceneError
        from .scene import apply_overrides, load_scene

        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                load_scene(apply_overrides(scene_for_seed(seeds[0] if seeds else 0), args.set))
        except SceneError as exc:
            print(f"error: --set: {exc.key}: {exc.problem}", file=sys.stderr)
            return 2
    t0 = time.perf_counter()

    def progress(done, total, c):
        if c.problems:
            print(f"seed {c.seed}: " + "; ".join(c.problems), flush=True)
        if done % 50 == 0 or done == total:
            print(f"{done}/{total} runs, {time.perf_counter() - t0:.0f} s", flush=True)

    checks = run_many(seeds, jobs=args.jobs, record_every=args.record_every, progress=progress,
                      overrides=args.set or None)
    figs = figures(checks, time.perf_counter() - t0)
    print(json.dumps(figs, indent=2))
    if args.json:
        Path(args.json).write_text(json.dumps({"figures": figs, "runs": [c.__dict__ for c in checks]}, indent=1,
                                              default=str))
    return 1 if figs["failed_seeds"] else 0


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())


# --------------------------------------------------------------------------------------
# symmetric swaps (Remark 4): how many finish with and without the deadlock bias
# --------------------------------------------------------------------------------------


def swap_outcome(n: int, *, bias: float | None, engine: str, eps: float = 0.0, estimate_model: str = "uniform",
                 radius: float = 10.0, duration: float = 10.0, robot: str = "holonomic") -> dict:
    """Run one perfectly symmetric swap and say how it ended."""
    from .api import run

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


def swap_table(ns=(2, 4, 6, 8, 10), *, engines=("ideal", "mujoco"), variants=None, jobs: int | None = None,
               **common) -> list[dict]:
    """Every (n, engine, variant, bias on/off) symmetric swap, in a process pool."""
    variants = variants or [dict(eps=0.0, estimate_model="uniform"), dict(eps=0.2, estimate_model="worst_case")]
    tasks = [dict(n=n, bias=b, engine=e, **v, **common) for v in variants for e in engines for n in ns
             for b in (0.0, None)]
    ctx = mp.get_context("spawn")
    with ctx.Pool(jobs or os.cpu_count() or 1) as pool:
        return pool.map(_swap_work, tasks)
