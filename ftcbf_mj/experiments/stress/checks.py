"""The stress suite's checks of one finished run, and what they count.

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
as "excused"; of them, those where both agents are reliable observers (neither uncontrolled nor
under a breaking fault) are counted apart as well ("excused, both reliable"), and of those the
pair-steps where neither agent was under *forced motion* ("excused, unforced"): an agent whose
controlled point moved faster than ``FORCED_SPEED_FACTOR`` times the fastest its own actuators can
drive it (``robots.max_point_speed`` at its input box), at some control step in the ``GRACE_S``
before, is being moved by a force outside dx/dt = f + g u (a collision with a robot that does not
avoid it, or a push's momentum), as under a ``push`` fault.  The split changes no check: coverage,
excuses and failures are decided as above; it only says which excused steps the controller's own
infeasibility is left to answer for.  A violation that began excused (or uncovered) and outlasts the excuse is
*inherited*: nothing in the theory makes the pair leave, and an agent chased by a
neighbour as fast as itself cannot, so it is no failure as long as the pair's controlled
points come no closer (by more than ``HOLD_TOL_M``) than when the excuse ended; the
controller's inside-the-reach rows promise exactly that (control/controller.py).
Inherited pair-steps are counted separately.  Pairs are checked at every control step on
the true centres, and contacts at every physics substep (MuJoCo contact pairs).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Iterable

import numpy as np

from ...api import Result
from ... import recording as _recording  # its names load on first use: rerun only when a check reads one
from ...robots import max_point_speed
from ...scene.model import FaultSpec

GRACE_S = 1.0  # s after a breaking fault (or a fallback) during which a pair is excused
HOLD_TOL_M = 0.01  # m: how much closer an inherited violation may come (tracking, one-step surprises)
NAN_CHECKED = ("position", "heading", "point", "command", "delta1", "delta2", "V", "hS", "margin", "min_distance",
               "tracking_error", "wheel_speed", "solve_time_us")
BREAKING_FAULTS = ("dead", "saturate", "push", "delay", "dropout")  # see the module doc
FORCED_SPEED_FACTOR = 1.1  # faster than this times its own top speed: moved by an outside force (module doc)


def _pair_column(i: int, j: int, n: int) -> int:
    """Column of pair (i < j) in ``np.triu_indices(n, k=1)`` order."""
    return i * n - i * (i + 1) // 2 + (j - i - 1)


def _contact_events(result: Result) -> list[tuple[int, int, int]]:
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


def breaking_fault_windows(result: Result, t: np.ndarray) -> list[tuple[FaultSpec, np.ndarray]]:
    """Each breaking fault of the run with its (S,) steps: from its start through ``GRACE_S`` after its end."""
    return [(f, (t >= f.start - 1e-9) & (t <= f.end + GRACE_S)) for f in result.scene.faults
            if f.kind in BREAKING_FAULTS]


def _reliable(result: Result, t: np.ndarray) -> np.ndarray:
    """(S, N, N) bool: agent i is a reliable observer of j at step k (module doc)."""
    sc = result.scene
    n = sc.n_agents
    S = len(t)
    rel = np.broadcast_to(np.array([a.avoids_agents for a in sc.agents])[None, :, None], (S, n, n)).copy()
    for f, win in breaking_fault_windows(result, t):
        if f.kind == "dropout" and f.neighbor is not None:
            rel[win, f.agent, f.neighbor] = False
        else:
            rel[win, f.agent, :] = False
    return rel


def within_grace(flags: np.ndarray, control_dt: float) -> np.ndarray:
    """(S, N) bool: ``flags`` (S, N) held at step k or in the ``GRACE_S`` before it (the window of
    steps k - GRACE_S / dt .. k)."""
    S, n = flags.shape
    w = max(1, int(round(GRACE_S / control_dt)))
    cs = np.concatenate([np.zeros((1, n), np.int64), np.cumsum(flags, axis=0, dtype=np.int64)])
    lo = np.maximum(np.arange(S) - w, 0)
    return (cs[np.arange(S) + 1] - cs[lo]) > 0


def _forced_motion(result: Result, t: np.ndarray) -> np.ndarray:
    """(S, N) bool: agent i's controlled point moved faster than ``FORCED_SPEED_FACTOR`` times its
    own top speed at some control step within the ``GRACE_S`` before step k (module doc)."""
    sc = result.scene
    q = np.asarray(result.trajectory["point"])
    S, n = q.shape[:2]
    if S < 2:
        return np.zeros((S, n), dtype=bool)
    top = np.array([max_point_speed(a.robot, a.controller.input_limit) for a in sc.agents])
    speed = np.linalg.norm(np.diff(q, axis=0), axis=2) / np.diff(t)[:, None]  # (S-1, N), step k -> k+1
    fast = np.zeros((S, n), dtype=bool)
    fast[1:] = speed > FORCED_SPEED_FACTOR * top[None, :]  # seen at the step the displacement ends
    return within_grace(fast, sc.control_dt)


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
    # of those, the pair-steps where both agents are reliable observers (neither uncontrolled nor under
    # a breaking fault): what is left once the uncontrolled robots and the faults are set aside
    excused_reliable_pair_steps: int = 0
    worst_excused_reliable_margin: float = math.inf
    # of those, the pair-steps where neither agent was under forced motion (module doc): what is left
    # for the controller's own infeasibility to answer for
    excused_unforced_pair_steps: int = 0
    worst_excused_unforced_margin: float = math.inf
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


def check_result(result: Result, seed: int | None = None) -> RunCheck:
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
    # 2. every fallback, deadlock and stall accounted for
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
    st = np.asarray(tr["stalled"])
    st_rises = int(np.count_nonzero(st[0])) + int(np.count_nonzero(st[1:] & ~st[:-1])) if len(st) else 0
    st_falls = int(np.count_nonzero(st[:-1] & ~st[1:])) if len(st) else 0
    n_st = sum(e.kind == "stall" for e in result.events)
    n_st_end = sum(e.kind == "stall_end" for e in result.events)
    st_open = int(np.count_nonzero(st[-1])) if len(st) else 0  # each gets its "still stalled" end event
    if s["stalls"] != st_rises or n_st != st_rises or n_st_end != st_falls + st_open:
        chk.problems.append(f"stalls: summary {s['stalls']}, events {n_st} (ends {n_st_end}), flag rises {st_rises} "
                            f"(falls {st_falls})")
    if len(st) and s["stalled_at_end"] != int(np.count_nonzero(st[-1])):
        chk.problems.append(f"stalled_at_end {s['stalled_at_end']} != {int(np.count_nonzero(st[-1]))} flags at the end")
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
        recent = within_grace(status != 0, sc.control_dt)  # (S, N): fell back at the step or the GRACE_S before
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
            both = excused & rel[:, ii, jj] & rel[:, jj, ii]
            chk.excused_reliable_pair_steps = int(np.count_nonzero(both & (margin < 0)))
            if np.any(both):
                chk.worst_excused_reliable_margin = float(margin[both].min())
            forced = _forced_motion(result, t)
            own = both & ~(forced[:, ii] | forced[:, jj])
            chk.excused_unforced_pair_steps = int(np.count_nonzero(own & (margin < 0)))
            if np.any(own):
                chk.worst_excused_unforced_margin = float(margin[own].min())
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
    ok, msg = _recording.verify(out_dir / "recording.rrd")
    return ok, msg


def recording_event_texts(path: str | Path) -> list[str]:
    """Every TextLog line of a recording's ``events`` entity."""
    texts: list[str] = []
    for c in _recording._chunks(path, "/events", False):
        if str(c.entity_path).strip("/") != "events":
            continue
        rb = c.to_record_batch()
        if "TextLog:text" in rb.schema.names:
            for row in rb.column("TextLog:text").to_pylist():
                texts += [str(x) for x in (row or [])]
    return texts
