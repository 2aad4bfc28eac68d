"""The control loop: engine -> sensing -> every agent's QP -> actuators, with metrics and recording.

One control step: read every true pose (vectorised) -> controlled points and their
realised velocities -> neighbours inside R_s and noisy estimates (sensing.py) ->
QP (11) for every agent (control/controller.py) -> actuator targets -> physics
substeps (engines/) -> metrics on the true bodies, and the step's plain data to the
trajectory arrays and, every chunk of steps, to the recording.
"""

from __future__ import annotations

import math
import sys
import time
from dataclasses import dataclass, field
from typing import Callable, Sequence

import numpy as np
from scipy.spatial import cKDTree

from .control import FleetController, FleetParams
from .control.barriers import Barrier, GoalSet
from .control.solvers.problem import STATUS_NAMES, STATUS_SOLVED
from .engines import Actuation, make_engine
from .faults import FaultInjector
from .inputs import fleet_params
from .metrics import ContactCounter, covered_min_distance, nearest_distances, overlap_pairs
from .robots import controlled_points
from .scene import Scene
from .sensing import Sensor, neighbour_pairs


@dataclass
class Event:
    """Something a person should see in the log: fallback, contact, goal reached, deadlock, fault."""

    t: float
    step: int
    agent: int | None
    kind: str
    message: str


@dataclass
class RunData:
    """Everything a run produced, as plain arrays (S control steps, N agents)."""

    scene: Scene
    engine: str
    solver: str
    t: np.ndarray  # (S,)
    position: np.ndarray  # (S, N, 2) true centres
    heading: np.ndarray  # (S, N)
    point: np.ndarray  # (S, N, 2) controlled points
    command: np.ndarray  # (S, N, 2)
    delta1: np.ndarray
    delta2: np.ndarray
    V: np.ndarray
    hS: np.ndarray
    qp_status: np.ndarray  # (S, N) int8
    n_rows: np.ndarray  # (S, N) int16
    n_pair_rows: np.ndarray
    n_neighbors: np.ndarray
    solve_time_us: np.ndarray  # (S, N) float32
    margin: np.ndarray  # (S, N) nearest centre distance minus d_s
    min_distance: np.ndarray  # (S,) fleet minimum centre distance at the control steps
    tracking_error: np.ndarray  # (S, N) |realised - commanded| point velocity over the step
    wheel_speed: np.ndarray  # (S, N, 2) wheel speed targets (diffdrive rows), 0 for holonomic
    deadlocked: np.ndarray  # (S, N) bool
    substep_min_covered: float
    substep_min_uncovered: float
    contact_events: int  # every robot-robot contact event (debounced per pair), any engine
    contact_events_covered: int  # those with at least one agent that avoids others
    contact_pairs_seen: list
    overlap_events: int
    events: list[Event]
    steps_done: int
    interrupted: bool
    wall_time_s: float
    timing: dict
    neighbor_overflow: int
    fault_summary: dict = field(default_factory=dict)


ProgressFn = Callable[[int, int, float], None]


def _check_radius(scene: Scene, params: FleetParams) -> float:
    """Pairs closer than this at a control step are checked at every physics substep."""
    closure = 2.0 * float(np.max(np.where(np.isfinite(params.max_speed), params.max_speed, 50.0))) * scene.control_dt
    return float(np.max(params.safety_distance)) + 3.0 * closure + 1.0


def simulate(
    scene: Scene,
    *,
    engine: str | None = None,
    solver: str | None = None,
    recorder=None,
    chunk_steps: int = 50,
    progress: ProgressFn | None = None,
    should_stop: Callable[[], bool] | None = None,
    barriers: Sequence[Barrier] = (),
    goal_sets: Sequence[GoalSet] = (),
    nominal_velocity: np.ndarray | None = None,
    controller: str = "distributed",
) -> RunData:
    """Run a scene to its duration (or until ``should_stop()``) and return the plain data.

    ``controller``: "distributed" (the paper's per-agent QPs), or a benchmark baseline,
    "centralized" (one barrier-certificate QP over all agents) or "orca" (pyrvo); see
    control/centralized.py."""
    engine_name = engine or scene.engine
    params = fleet_params(scene, barriers=barriers, goal_sets=goal_sets, nominal_velocity=nominal_velocity)
    solver_name = solver or scene.agents[0].controller.solver
    eng = make_engine(engine_name, scene)
    rng = np.random.default_rng(np.random.SeedSequence([scene.seed, 1]))
    sensor = Sensor(params.sensing_radius, params.measurement_error, params.velocity_error, params.estimate_model,
                    params.velocity_filter, scene.control_dt, rng)
    if controller == "distributed":
        ctrl = FleetController(params, solver=solver_name)
    else:
        from .control.centralized import make_controller

        ctrl = make_controller(controller, params, solver_name)
    faults = FaultInjector.from_scene(scene, eng, sensor)

    n = params.n
    dt = scene.control_dt
    S = int(round(scene.duration / dt))
    ds = params.safety_distance
    radii = np.array([a.robot.radius for a in scene.agents])
    avoids = params.avoids
    is_dd = params.is_diffdrive
    actuation = Actuation.from_robots([a.robot for a in scene.agents])
    check_r = _check_radius(scene, params)

    f32 = np.float32
    t = np.arange(S) * dt
    position = np.zeros((S, n, 2))
    heading = np.zeros((S, n))
    point = np.zeros((S, n, 2))
    command = np.zeros((S, n, 2))
    delta1 = np.zeros((S, n))
    delta2 = np.zeros((S, n))
    V = np.zeros((S, n))
    hS = np.zeros((S, n))
    qp_status = np.zeros((S, n), dtype=np.int8)
    n_rows = np.zeros((S, n), dtype=np.int16)
    n_pair_rows = np.zeros((S, n), dtype=np.int16)
    n_neighbors = np.zeros((S, n), dtype=np.int16)
    solve_us = np.zeros((S, n), dtype=f32)
    margin = np.full((S, n), np.inf)
    min_distance = np.full(S, np.inf)
    tracking = np.zeros((S, n), dtype=f32)
    wheel = np.zeros((S, n, 2), dtype=f32)
    deadlocked = np.zeros((S, n), dtype=bool)

    events: list[Event] = []
    contacts = ContactCounter()
    overlaps = ContactCounter()
    pairs_seen: set = set()
    covered_contacts = 0
    sub_cov, sub_unc = math.inf, math.inf
    arrived = np.zeros(n, dtype=bool)
    was_deadlocked = np.zeros(n, dtype=bool)
    overflow = 0
    timing = {"neighbors_s": 0.0, "assembly_s": 0.0, "solve_s": 0.0, "physics_s": 0.0, "metrics_s": 0.0,
              "recording_s": 0.0}
    links: list[tuple[np.ndarray, np.ndarray, np.ndarray]] = []
    chunk_start = 0
    chunk_events = 0

    def flush_chunk(end: int) -> None:
        nonlocal chunk_start, links, chunk_events
        if recorder is None or end <= chunk_start:
            return
        t0 = time.perf_counter()
        recorder.log_chunk(_chunk(chunk_start, end))
        if len(events) > chunk_events:
            recorder.log_events(events[chunk_events:])
            chunk_events = len(events)
        timing["recording_s"] += time.perf_counter() - t0
        chunk_start = end
        links = []

    def _chunk(a: int, b: int):
        from .recording import StepChunk

        li = [x[0] for x in links]
        lj = [x[1] for x in links]
        lc = [x[2] for x in links]
        ls = [np.full(len(x[0]), k, dtype=np.int64) for k, x in enumerate(links)]
        cat = (lambda xs, dt_: np.concatenate(xs).astype(dt_) if xs else np.zeros(0, dt_))
        return StepChunk(
            step=np.arange(a, b), t=t[a:b], centres=position[a:b], headings=heading[a:b], points=point[a:b],
            commands=command[a:b], V=V[a:b], hS=hS[a:b], delta1=delta1[a:b], delta2=delta2[a:b],
            agent_margin=margin[a:b], min_distance=min_distance[a:b],
            input_norm=np.linalg.norm(command[a:b], axis=2), solve_time_us=solve_us[a:b],
            qp_status=qp_status[a:b], n_rows=n_rows[a:b], link_step=cat(ls, np.int64), link_i=cat(li, np.int64),
            link_j=cat(lj, np.int64), link_constrained=cat(lc, bool),
        )

    wall0 = time.perf_counter()
    prev_points = None
    k_done = 0
    interrupted = False
    for k in range(S):
        if should_stop is not None and should_stop():
            interrupted = True
            break
        tk = t[k]
        centres = eng.centres()
        yaw = eng.headings()
        pts = controlled_points(centres, yaw, params.lookahead)
        vel = np.zeros((n, 2)) if prev_points is None else (pts - prev_points) / dt
        if k > 0:
            tracking[k - 1] = np.linalg.norm(vel - command[k - 1], axis=1)
        prev_points = pts

        tm = time.perf_counter()
        pairs = neighbour_pairs(pts, params.sensing_radius)
        faults.before_step(k, tk, pts, events, Event)
        pairs = faults.filter_pairs(pairs)
        timing["neighbors_s"] += time.perf_counter() - tm
        obs = sensor.observe(pts, vel, yaw, pairs)
        obs = faults.corrupt(obs)
        out = ctrl.step(obs)
        timing["assembly_s"] += out.assembly_s
        timing["solve_s"] += out.solve_s
        overflow += out.overflow
        cmd = faults.actuate(out.command)

        position[k], heading[k], point[k], command[k] = centres, yaw, pts, out.command
        delta1[k], delta2[k], V[k], hS[k] = out.delta1, out.delta2, out.V, out.hS
        qp_status[k], n_rows[k], n_pair_rows[k], n_neighbors[k] = out.status, out.n_rows, out.n_pair_rows, out.n_neighbors
        solve_us[k] = out.solve_time_s * 1e6
        deadlocked[k] = out.deadlocked
        if np.any(is_dd):
            wheel[k, is_dd] = actuation.targets(cmd, yaw)[is_dd]  # the wheel targets the engine is given
        if recorder is not None:
            links.append((out.pair_i, out.pair_j, out.pair_constrained))

        tp = time.perf_counter()
        eng.apply(cmd)
        log = eng.advance()
        timing["physics_s"] += time.perf_counter() - tp

        tm = time.perf_counter()
        tree = cKDTree(centres) if n > 1 else None  # one tree for both queries
        nn = nearest_distances(centres, tree)
        margin[k] = nn - ds
        min_distance[k] = float(np.min(nn)) if n > 1 else np.nan
        if n > 1:
            cand = tree.query_pairs(check_r, output_type="ndarray")
            if cand.size:
                d = np.linalg.norm(log.centres[:, cand[:, 0]] - log.centres[:, cand[:, 1]], axis=2)  # (sub, M)
                dmin = d.min(axis=0)
                cov = avoids[cand[:, 0]] | avoids[cand[:, 1]]
                if np.any(cov):
                    sub_cov = min(sub_cov, float(dmin[cov].min()))
                if np.any(~cov):
                    sub_unc = min(sub_unc, float(dmin[~cov].min()))
            c_now, u_now = covered_min_distance(centres, avoids, nn)
            sub_cov, sub_unc = min(sub_cov, c_now), min(sub_unc, u_now)
        for i, j in contacts.update(k, log.contact_pairs):
            pairs_seen.add((i, j))
            covered_contacts += bool(avoids[i] or avoids[j])
            events.append(Event(float(tk), k, i, "contact", f"{scene.agents[i].name} touched {scene.agents[j].name}"))
        if eng.n_substeps == 1 and n > 1:
            for i, j in overlaps.update(k, overlap_pairs(log.centres[-1], radii)):
                pairs_seen.add((i, j))
                covered_contacts += bool(avoids[i] or avoids[j])
                events.append(Event(float(tk), k, i, "contact",
                                    f"{scene.agents[i].name} and {scene.agents[j].name} bodies overlap"))
        bad = np.flatnonzero(out.status != STATUS_SOLVED)
        for i in bad[:20].tolist():
            events.append(Event(float(tk), k, i, "fallback",
                                f"{scene.agents[i].name}: QP {STATUS_NAMES[int(out.status[i])]}, fallback command used"))
        new_arr = (out.V <= 0) & ~arrived
        for i in np.flatnonzero(new_arr).tolist():
            events.append(Event(float(tk), k, i, "goal_reached", f"{scene.agents[i].name} reached its goal at {tk:.2f} s"))
        arrived |= out.V <= 0
        new_dl = out.deadlocked & ~was_deadlocked
        for i in np.flatnonzero(new_dl).tolist():
            events.append(Event(float(tk), k, i, "deadlock",
                                f"{scene.agents[i].name} stalled away from its goal: right-hand bias on"))
        was_deadlocked = out.deadlocked
        timing["metrics_s"] += time.perf_counter() - tm

        k_done = k + 1
        if recorder is not None and k_done - chunk_start >= chunk_steps:
            flush_chunk(k_done)
        if progress is not None:
            progress(k_done, S, time.perf_counter() - wall0)

    if k_done > 0:
        # the last step's velocity tracking, measured on the final pose
        pts = controlled_points(eng.centres(), eng.headings(), params.lookahead)
        tracking[k_done - 1] = np.linalg.norm((pts - prev_points) / dt - command[k_done - 1], axis=1)
    flush_chunk(k_done)
    wall = time.perf_counter() - wall0 - timing["recording_s"]
    sl = slice(0, k_done)
    return RunData(
        scene=scene, engine=engine_name, solver=solver_name, t=t[sl], position=position[sl], heading=heading[sl],
        point=point[sl], command=command[sl], delta1=delta1[sl], delta2=delta2[sl], V=V[sl], hS=hS[sl],
        qp_status=qp_status[sl], n_rows=n_rows[sl], n_pair_rows=n_pair_rows[sl], n_neighbors=n_neighbors[sl],
        solve_time_us=solve_us[sl], margin=margin[sl], min_distance=min_distance[sl], tracking_error=tracking[sl],
        wheel_speed=wheel[sl], deadlocked=deadlocked[sl], substep_min_covered=sub_cov,
        substep_min_uncovered=sub_unc, contact_events=contacts.events + overlaps.events,
        contact_events_covered=covered_contacts, contact_pairs_seen=sorted(pairs_seen),
        overlap_events=overlaps.events, events=events, steps_done=k_done, interrupted=interrupted,
        wall_time_s=wall, timing=timing, neighbor_overflow=overflow, fault_summary=faults.summary(),
    )


def terminal_progress(stream=sys.stderr) -> ProgressFn:
    """A one-line progress bar, redrawn at most 5 times a second, only on a terminal."""
    if not stream.isatty():
        return lambda done, total, elapsed: None
    last = [0.0]

    def show(done: int, total: int, elapsed: float) -> None:
        if done < total and elapsed - last[0] < 0.2:
            return
        last[0] = elapsed
        frac = done / max(total, 1)
        width = 30
        bar = "#" * int(frac * width) + "-" * (width - int(frac * width))
        eta = elapsed / frac - elapsed if frac > 0 else 0.0
        stream.write(f"\r[{bar}] {100 * frac:5.1f}%  step {done}/{total}  {elapsed:6.1f}s elapsed, {eta:5.1f}s left")
        if done >= total:
            stream.write("\n")
        stream.flush()

    return show
