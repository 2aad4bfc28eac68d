"""The public Python API: load a scene, run it, read the result. The CLI is a thin layer over this."""

from __future__ import annotations

import json
import math
import os
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any, Callable, Mapping, Sequence

import numpy as np

from . import recording as _recording  # its names load on first use: rerun only when recording
from .control.barriers import Barrier, GoalSet
from .baselines import check_available
from .errors import SceneError
from .options import CONTROLLERS, ENGINES, SOLVERS
from .obstacles import outline
from .provenance import environment
from .recording.types import CircleObstacle, NullRecorder, RecordingStatic, RunRecorder, SceneObstacle
from .results import safety_verdict, summarize, trajectory_arrays, write_json_atomic, write_outputs
from .robots import HOLONOMIC, controlled_points
from .scene import BoxSet, EllipseSet, Scene, apply_overrides, build_scene, load_scene, parse_override
from .simulation import simulate
from .steps import Event
from .trace import RunData


def _choices(names: Sequence[str]) -> str:
    """'a' or 'b' / one of 'a', 'b', 'c' (for error messages)."""
    quoted = [repr(x) for x in names]
    return " or ".join(quoted) if len(quoted) == 2 else "one of " + ", ".join(quoted)


@dataclass
class Result:
    """What a run produced: summary figures, trajectory arrays, events, and where it was written."""

    summary: dict
    trajectory: dict[str, np.ndarray]
    events: list[Event]
    scene: Scene
    out_dir: Path | None = None
    problems: list[str] = field(default_factory=list)  # why --check would fail; empty = safe and arrived

    @property
    def safe(self) -> bool:
        """No covered pair under d_s, no collision, no safe-set exit, no obstacle contact or overlap."""
        s = self.summary
        ds = min(a.controller.safety_distance for a in self.scene.agents)
        close = s["min_pair_distance_m"] is not None and s["min_pair_distance_m"] < ds
        obstacle = s.get("obstacle_collisions", 0) > 0 or (s.get("min_obstacle_clearance_m") or 0.0) < 0
        return not close and s["collisions"] == 0 and s["safe_set_violations"] == 0 and not obstacle

    @property
    def ok(self) -> bool:
        """Safe, every agent arrived by its T, inputs within limits, not interrupted (what ``--check`` asks)."""
        return not self.problems

    @property
    def arrival_time_s(self) -> list[float | None]:
        return self.summary["arrival_time_s"]

    @property
    def min_pair_distance_m(self) -> float | None:
        return self.summary["min_pair_distance_m"]

    def pair_distances(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(i, j, d) with d (S, P): true centre distance of every pair at every control step.

        O(N^2) per step: meant for fleets up to a few hundred agents."""
        x = self.trajectory["position"]
        n = x.shape[1]
        i, j = np.triu_indices(n, k=1)
        return i, j, np.linalg.norm(x[:, i] - x[:, j], axis=2)

    def agent_margins(self) -> np.ndarray:
        """(S, N) nearest-neighbour centre distance minus d_s of each agent."""
        return self.trajectory["margin"]


def recording_static(scene: Scene, barriers: Sequence[Barrier] = ()) -> RecordingStatic:
    """What a run's recording shows that does not change: scene, sets, obstacles, per-agent constants."""
    ags = scene.agents
    obstacles = []
    for b in barriers:
        if b.shape and "circle" in b.shape:
            cx, cy, r = b.shape["circle"]
            obstacles.append(CircleObstacle(center=(float(cx), float(cy)), radius=float(r), name=b.name))
    safe_sets = [a.safe_set if a.safe_set is not None else scene.workspace for a in ags]
    bound = np.array([a.controller.input_limit * math.sqrt(2) if a.robot.kind == HOLONOMIC
                      else a.robot.wheel_radius * a.robot.max_wheel_speed for a in ags])
    return RecordingStatic(
        scene_name=scene.name,
        scene_text=scene.text,
        params_json=json.dumps(resolved_parameters(scene), indent=2),
        agent_names=[a.name for a in ags],
        kinds=[a.robot.kind for a in ags],
        radii=np.array([a.robot.radius for a in ags]),
        lookahead=np.array([a.robot.lookahead for a in ags]),
        goals=np.array([a.goal for a in ags], dtype=float),
        goal_radius=np.array([a.controller.goal_radius for a in ags]),
        starts=np.array([a.start[:2] for a in ags], dtype=float),
        safe_sets=[s if isinstance(s, (EllipseSet, BoxSet)) else None for s in safe_sets],
        obstacles=obstacles,
        scene_obstacles=[SceneObstacle(o.name or f"obstacles[{k}]", outline(o)) for k, o in enumerate(scene.obstacles)],
        arena=scene.arena,
        safety_distance=float(min(a.controller.safety_distance for a in ags)),
        sensing_radius=np.array([a.controller.sensing_radius for a in ags]),
        input_bound=bound,
        cooperative=np.array([a.cooperative for a in ags]),
        avoids_agents=np.array([a.avoids_agents for a in ags]),
    )


def resolved_parameters(scene: Scene) -> dict:
    """Every parameter as the run used it (for the recording and for reproducibility)."""
    first = scene.agents[0]
    return {
        "name": scene.name,
        "duration": scene.duration,
        "seed": scene.seed,
        "control_dt": scene.control_dt,
        "physics_dt": scene.physics_dt,
        "engine": scene.engine,
        "controller (agent 0)": asdict(first.controller),
        "robot (agent 0)": asdict(first.robot),
        "n_agents": scene.n_agents,
        "per_agent_overrides": {
            a.name: {k: v for k, v in asdict(a.controller).items() if v != getattr(first.controller, k)}
            for a in scene.agents if a.controller != first.controller
        },
    }


def run(
    scene: Scene | str | Path | Mapping[str, Any],
    *,
    engine: str | None = None,
    out_dir: str | Path | None = None,
    recording: bool = True,
    overrides: Mapping[str, Any] | list[str] | None = None,
    seed: int | None = None,
    solver: str | None = None,
    barriers: Sequence[Barrier] = (),
    goal_sets: Sequence[GoalSet] = (),
    nominal_velocity: np.ndarray | None = None,
    progress: Callable[[int, int, float], None] | None = None,
    should_stop: Callable[[], bool] | None = None,
    controller: str = "distributed",
) -> Result:
    """Run a scene and return its :class:`Result`.

    ``scene`` is a :class:`Scene`, a path, a TOML string or a dict.  With ``out_dir``
    the run writes ``summary.json``, ``trajectory.npz``, ``events.jsonl`` and (unless
    ``recording=False``) ``recording.rrd`` there.  ``controller`` is one of
    ``options.CONTROLLERS``: "distributed" (the paper's QPs), "centralized", "orca" (needs pyrvo)
    or "nominal" (straight at the goal, no avoidance: the physics-only floor).  Bad input raises
    :class:`SceneError` before anything is written.
    """
    if not isinstance(scene, Scene) or overrides or seed is not None:
        ov = dict(overrides) if isinstance(overrides, Mapping) else {}
        if isinstance(overrides, list):
            ov.update(dict(parse_override(o) for o in overrides))
        if seed is not None:
            if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
                raise SceneError("run()", "seed", f"must be an integer >= 0, got {seed!r}")
            ov["seed"] = seed
        if isinstance(scene, Scene):
            scene = build_scene(apply_overrides(scene.data, ov), scene.source, scene.text)
        else:
            scene = load_scene(scene, ov or None)
    if engine is not None and engine not in ENGINES:
        raise SceneError("run()", "engine", f"must be {_choices(ENGINES)}, got {engine!r}")
    if solver is not None and solver not in SOLVERS:
        raise SceneError("run()", "solver", f"must be {_choices(SOLVERS)}, got {solver!r}")
    if controller not in CONTROLLERS:
        raise SceneError("run()", "controller", f"must be {_choices(CONTROLLERS)}, got {controller!r}")
    check_available(controller)  # an optional dependency (ORCA: pyrvo), before anything is written
    _check_extensions(scene, barriers, goal_sets)
    out = Path(out_dir) if out_dir is not None else None
    if out is not None:
        prepare_out_dir(out)
    records = out is not None and recording
    recorder: RunRecorder = (_recording.Recorder(out / "recording.rrd", recording_static(scene, barriers))
                             if records else NullRecorder())
    data: RunData | None = None
    try:
        data = simulate(scene, engine=engine, solver=solver, recorder=recorder, progress=progress,
                        should_stop=should_stop, barriers=barriers, goal_sets=goal_sets,
                        nominal_velocity=nominal_velocity, controller=controller)
    finally:
        recorder.close()
    summary = summarize(data)
    summary["controller"] = controller
    summary["environment"] = dict(environment())
    summary["recording"] = str(out / "recording.rrd") if records else None
    problems = safety_verdict(summary, data)
    summary["check_problems"] = problems
    if out is not None:
        write_outputs(out, data, summary)
    return Result(summary=summary, trajectory=trajectory_arrays(data), events=data.events, scene=scene,
                  out_dir=out, problems=problems)


def with_overrides(scene: Scene, overrides: Mapping[str, Any] | list[str]) -> Scene:
    """A copy of ``scene`` with dotted-key overrides applied and validated again."""
    if not isinstance(scene, Scene):
        raise SceneError("with_overrides()", "scene", f"must be a Scene (use load_scene first), got {type(scene).__name__}")
    return build_scene(apply_overrides(scene.data, overrides, "with_overrides()"), scene.source, scene.text)


def load_result(out_dir: str | Path) -> Result:
    """Read a finished run folder (summary.json, trajectory.npz, events.jsonl) back into a Result."""
    out = Path(out_dir)
    summary_path = out / "summary.json"
    if not summary_path.is_file():
        raise SceneError(str(out), "summary.json", "missing: not a finished run folder")
    summary = json.loads(summary_path.read_text())
    with np.load(out / "trajectory.npz") as npz:
        trajectory = {k: npz[k] for k in npz.files}
    events = []
    ev = out / "events.jsonl"
    if ev.is_file():
        for line in ev.read_text().splitlines():
            if line.strip():
                events.append(Event(**json.loads(line)))
    scene_file = summary.get("scene_file")
    scene = load_scene(scene_file) if scene_file and Path(scene_file).is_file() else None
    return Result(summary=summary, trajectory=trajectory, events=events, scene=scene, out_dir=out,
                  problems=summary.get("check_problems", []))


def _check_extensions(scene: Scene, barriers: Sequence[Barrier], goal_sets: Sequence[GoalSet]) -> None:
    """User barriers and goal sets must be well-formed and hold at the starts."""
    n = scene.n_agents
    for b in barriers:
        if not isinstance(b, Barrier):
            raise SceneError("run()", "barriers", f"must be Barrier objects, got {type(b).__name__}")
        idx = list(range(n)) if b.agents is None else list(b.agents)
        for i in idx:
            if isinstance(i, bool) or not isinstance(i, (int, np.integer)) or not 0 <= i < n:
                raise SceneError("run()", f"barriers[{b.name}].agents", f"must be agent indices 0..{n - 1}, got {i!r}")
        if not idx:
            continue
        x = np.array([scene.agents[i].start[:2] for i in idx], dtype=float)
        # the barrier is on the controlled point
        la = np.array([scene.agents[i].robot.lookahead for i in idx])
        yaw = np.array([scene.agents[i].start[2] for i in idx])
        q = controlled_points(x, yaw, la)
        try:
            h = np.asarray(b.value(q), dtype=float).reshape(-1)
            g = np.asarray(b.gradient(q), dtype=float).reshape(-1, 2)
        except Exception as exc:  # user code: report, do not crash
            raise SceneError("run()", f"barriers[{b.name}]", f"value/gradient raised {type(exc).__name__}: {exc}") from None
        if h.shape != (len(idx),) or g.shape != (len(idx), 2):
            raise SceneError("run()", f"barriers[{b.name}]",
                             f"value must return (M,) and gradient (M, 2) for M points, got {h.shape} and {g.shape}")
        if not (np.all(np.isfinite(h)) and np.all(np.isfinite(g))):
            raise SceneError("run()", f"barriers[{b.name}]", "value or gradient is not finite at the starts")
        bad = np.flatnonzero(h >= 0)
        if bad.size:
            a = scene.agents[idx[int(bad[0])]]
            raise SceneError("run()", f"barriers[{b.name}]",
                             f"{a.name} starts outside this safe set (h = {h[bad[0]]:.3g} >= 0): move the start")
    for gset in goal_sets:
        if not isinstance(gset, GoalSet):
            raise SceneError("run()", "goal_sets", f"must be GoalSet objects, got {type(gset).__name__}")


def check_out_dir(out: Path) -> None:
    """Say in one line why ``out`` cannot be an output folder, writing nothing (so a command can
    check it with the rest of its input and create it only once everything is known good)."""
    if out.exists() and not out.is_dir():
        raise SceneError("--out", str(out), "exists and is not a folder: choose another path")
    base = out
    while not base.exists() and base != base.parent:
        base = base.parent
    if not base.is_dir():
        raise SceneError("--out", str(out), f"cannot write there ({base} is a file, not a folder): choose another path")
    if not os.access(base, os.W_OK | os.X_OK):
        raise SceneError("--out", str(out), f"cannot write there (permission denied in {base}): choose another path")


def prepare_out_dir(out: Path) -> None:
    """Create the output folder, or say in one line why it cannot be used. Removes a stale summary."""
    check_out_dir(out)
    try:
        out.mkdir(parents=True, exist_ok=True)
        probe = out / ".write-test"
        probe.write_text("")
        probe.unlink()
    except OSError as exc:
        raise SceneError("--out", str(out), f"cannot write there ({exc.strerror or exc}): choose another path") from None
    stale = out / "summary.json"
    if stale.exists():
        stale.unlink()


def write_interrupted_summary(out: Path, reason: str) -> None:
    """For a run that died outside the loop: at least say so."""
    write_json_atomic(out / "summary.json", {"interrupted": True, "reason": reason})


__all__ = ["Result", "run", "with_overrides", "load_result"]
