"""The control loop: engine -> sensing -> every agent's QP -> actuators -> physics -> measurements.

One control step k: read every true pose (vectorised) -> controlled points and their
realised velocities -> neighbours inside R_s and noisy estimates (sensing.py; faults.py may
drop or delay them) -> QP (11) for every agent (the controller) -> actuator targets ->
physics substeps (engines/) -> distances and contacts on the true bodies (metrics.py), robot
pairs and, in a scene with obstacles, robot-obstacle clearances and contacts at every physics
step.  The scene's obstacles are in the engine (MuJoCo geoms; overlaps on the ideal engine).
Every step's data goes to a :class:`~ftcbf_mj.trace.Trace`, which owns the arrays; every
``chunk_steps`` steps (default: every ``CHUNK_STEPS`` steps or every ``CHUNK_AGENT_STEPS``
agent-steps, whichever is rarer: a small fleet's steps are cheap, and each chunk costs the
recorder about the same whatever its size) the trace's new steps and events go to the recorder.
"""

from __future__ import annotations

import sys
import time
from typing import Callable, Sequence, TextIO

import numpy as np

from . import clock, proximity
from .baselines import make_controller, senses_neighbours
from .control import FleetParams
from .control.barriers import Barrier, GoalSet
from .engines import Actuation, make_engine
from .errors import UsageError
from .faults import FaultInjector
from .inputs import fleet_params
from .metrics import ObstacleMonitor, SafetyMonitor
from .obstacles import label
from .options import CONTROLLERS
from .recording.types import NullRecorder, RunRecorder
from .robots import controlled_points
from .scene import Scene
from .sensing import Sensor, neighbour_pairs
from .steps import Event
from .trace import RunData, Trace

__all__ = ["simulate", "terminal_progress", "RunData", "Event", "ProgressFn"]

ProgressFn = Callable[[int, int, float], None]
CHUNK_STEPS = 50  # at least this many control steps per recording chunk
CHUNK_AGENT_STEPS = 5000  # and at least this many agent-steps (500 steps for 10 agents)


def _check_radius(scene: Scene, params: FleetParams) -> float:
    """Pairs closer than this at a control step are checked at every physics substep."""
    closure = 2.0 * float(np.max(np.where(np.isfinite(params.max_speed), params.max_speed, 50.0))) * scene.control_dt
    return float(np.max(params.safety_distance)) + 3.0 * closure + 1.0


def make_sensor(params: FleetParams, rng: np.random.Generator) -> Sensor:
    """The run's :class:`Sensor` from the fleet's sensing parameters (every estimate-model key)."""
    return Sensor(params.sensing_radius, params.measurement_error, params.velocity_error, params.estimate_model,
                  params.velocity_filter, params.control_dt, rng, correlation_time=params.correlation_time,
                  dropout_probability=params.dropout_probability, dropout_duration=params.dropout_duration)


def _controller(name: str, params: FleetParams, solver: str):
    """The fleet controller by name (the registry in baselines/): ``step(Observations) -> ControlOutput``."""
    return make_controller(name, params, solver)


def simulate(
    scene: Scene,
    *,
    engine: str | None = None,
    solver: str | None = None,
    recorder: RunRecorder | None = None,
    chunk_steps: int | None = None,
    progress: ProgressFn | None = None,
    should_stop: Callable[[], bool] | None = None,
    barriers: Sequence[Barrier] = (),
    goal_sets: Sequence[GoalSet] = (),
    nominal_velocity: np.ndarray | None = None,
    controller: str = "distributed",
) -> RunData:
    """Run a scene to its duration (or until ``should_stop()``) and return the plain data.

    ``controller``: "distributed" (the paper's per-agent QPs), or a benchmark baseline,
    "centralized" (one barrier-certificate QP over all agents), "orca" (pyrvo) or "nominal"
    (straight at the goal, no avoidance: the physics-only floor); see baselines/. ``recorder`` gets the steps every ``chunk_steps`` steps and at
    the end (the caller closes it); None records nothing."""
    if controller not in CONTROLLERS:
        raise UsageError("controller", f"unknown controller {controller!r}: use one of {CONTROLLERS}")
    setup0 = clock.now()
    recorder = NullRecorder() if recorder is None else recorder
    engine_name = engine or scene.engine
    params = fleet_params(scene, barriers=barriers, goal_sets=goal_sets, nominal_velocity=nominal_velocity)
    solver_name = solver or scene.agents[0].controller.solver
    eng = make_engine(engine_name, scene, obstacles=scene.obstacles)
    rng = np.random.default_rng(np.random.SeedSequence([scene.seed, 1]))
    sensor = make_sensor(params, rng)
    ctrl = _controller(controller, params, solver_name)
    faults = FaultInjector.from_scene(scene, eng, sensor)
    sensing = senses_neighbours(ctrl)  # False for the nominal floor: no neighbour search
    no_pairs = np.zeros((0, 2), dtype=np.int64)

    n = params.n
    if chunk_steps is None:
        chunk_steps = max(CHUNK_STEPS, -(-CHUNK_AGENT_STEPS // max(n, 1)))
    dt = scene.control_dt
    S = int(round(scene.duration / dt))
    is_dd = params.is_diffdrive
    any_dd = bool(np.any(is_dd))
    actuation = Actuation.from_robots([a.robot for a in scene.agents])
    monitor = SafetyMonitor(params.safety_distance, np.array([a.robot.radius for a in scene.agents]), params.avoids,
                            _check_radius(scene, params), overlaps=eng.n_substeps == 1)
    trace = Trace(S, dt, [a.name for a in scene.agents], np.array([len(a.waypoints) for a in scene.agents]),
                  [label(scene.obstacles, k) for k in range(len(scene.obstacles))])
    obst = ObstacleMonitor(scene.obstacles, monitor.radii, dt) if scene.obstacles else None
    overflow = 0
    obstacle_overflow = 0
    timing = {"neighbors_s": 0.0, "assembly_s": 0.0, "solve_s": 0.0, "physics_s": 0.0, "metrics_s": 0.0,
              "recording_s": 0.0, "setup_s": 0.0}

    def flush() -> None:
        t0 = clock.now()
        chunk = trace.take_chunk()
        if chunk is None:
            return
        recorder.log_chunk(chunk)
        events = trace.take_events()
        if events:
            recorder.log_events(events)
        timing["recording_s"] += clock.now() - t0

    proximity.warm_up()  # the loop's compiled pair searches: loaded here, not inside the first step's parts
    timing["setup_s"] = clock.now() - setup0  # engine build, controller (kernel load), sensor, buffers
    wall0 = time.perf_counter()
    prev_points = None
    interrupted = False
    for k in range(S):
        if should_stop is not None and should_stop():
            interrupted = True
            break
        tk = trace.t[k]
        centres = eng.centres()
        yaw = eng.headings()
        pts = controlled_points(centres, yaw, params.lookahead)
        vel = np.zeros((n, 2)) if prev_points is None else (pts - prev_points) / dt
        if k > 0:
            trace.record_tracking(k - 1, vel)
        prev_points = pts

        tm = clock.now()
        pairs = neighbour_pairs(pts, params.sensing_radius) if sensing else no_pairs
        faults.before_step(k, tk, pts, trace.events, Event)
        pairs = faults.filter_pairs(pairs)
        timing["neighbors_s"] += clock.now() - tm
        obs = sensor.observe(pts, vel, yaw, pairs)
        obs = faults.corrupt(obs)
        out = ctrl.step(obs)
        timing["assembly_s"] += out.assembly_s
        timing["solve_s"] += out.solve_s
        overflow += out.overflow
        obstacle_overflow += out.obstacle_overflow
        cmd = faults.actuate(out.command)
        trace.record_control(k, centres, yaw, pts, out)
        if any_dd:
            trace.record_wheel_speed(k, is_dd, actuation.targets(cmd, yaw))  # the wheel targets the engine is given

        tp = clock.now()
        eng.apply(cmd)
        log = eng.advance()
        timing["physics_s"] += clock.now() - tp

        tm = clock.now()
        seen = monitor.observe(k, centres, log.centres, log.contact_pairs)
        if obst is None:
            trace.end_step(k, seen.margin, seen.min_distance, seen.new_contacts, seen.new_overlaps)
        else:
            clearance, new_obst = obst.observe(k, log.centres, log.obstacle_contacts)
            trace.end_step(k, seen.margin, seen.min_distance, seen.new_contacts, seen.new_overlaps, clearance,
                           new_obst, overlap_engine=engine_name == "ideal")
        timing["metrics_s"] += clock.now() - tm

        if trace.steps_pending >= chunk_steps:
            flush()
        if progress is not None:
            progress(trace.steps_done, S, time.perf_counter() - wall0)

    if trace.steps_done > 0:
        # the last step's velocity tracking, measured on the final pose
        pts = controlled_points(eng.centres(), eng.headings(), params.lookahead)
        trace.record_tracking(trace.steps_done - 1, (pts - prev_points) / dt)
    trace.close_open_stalls()
    flush()
    wall = time.perf_counter() - wall0 - (timing["recording_s"] if not clock.is_cpu_time() else 0.0)
    return trace.run_data(
        scene=scene, engine=engine_name, solver=solver_name, substep_min_covered=monitor.substep_min_covered,
        substep_min_uncovered=monitor.substep_min_uncovered, contact_events=monitor.contact_events,
        contact_events_covered=monitor.contact_events_covered, contact_pairs_seen=sorted(monitor.pairs_seen),
        overlap_events=monitor.overlaps.events, interrupted=interrupted, wall_time_s=wall, timing=timing,
        neighbor_overflow=overflow, fault_summary=faults.summary(),
        obstacle_contact_events=obst.events if obst else 0,
        obstacle_contacts_seen=sorted(obst.pairs_seen) if obst else [],
        obstacle_worst=(obst.worst or {}) if obst else {}, obstacle_overflow=obstacle_overflow,
    )


def terminal_progress(stream: TextIO = sys.stderr) -> ProgressFn:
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
