"""Synthetic runs for recording tests and benchmarks: plausible data without a simulation."""

from __future__ import annotations

import numpy as np

from ..recording.types import CircleObstacle, RecordingStatic, StepChunk
from ..scene import BoxSet, EllipseSet
from ..steps import Event

__all__ = ["synthetic_run"]


def synthetic_run(
    n: int = 10,
    steps: int = 500,
    *,
    chunk: int = 50,
    dt: float = 0.02,
    radius_m: float = 4.0,
    seed: int = 0,
) -> tuple[RecordingStatic, list[StepChunk], list[Event]]:
    """Antipodal circle swap on straight lines (no controller): data for tests, benches, demos.

    Agents start on a circle and move at constant speed to the opposite point; even agents
    are holonomic, odd ones differential drive. Quantities are plausible shapes, not physics.
    """
    rng = np.random.default_rng(seed)
    ang = 2 * np.pi * np.arange(n) / max(n, 1)
    starts = radius_m * np.stack([np.cos(ang), np.sin(ang)], 1)
    goals = -starts
    kinds = ["holonomic" if i % 2 == 0 else "diffdrive" for i in range(n)]
    body = np.full(n, 0.2 if n <= 100 else 0.05)
    d_s = 2 * float(body[0]) + 0.1
    safe_sets: list[EllipseSet | BoxSet | None] = []
    for i in range(n):
        mid = 0.5 * (starts[i] + goals[i])
        if i % 3 == 2:
            safe_sets.append(BoxSet(lo=(mid[0] - 1.2 * radius_m, mid[1] - 0.6), hi=(mid[0] + 1.2 * radius_m, mid[1] + 0.6))
                             if abs(np.cos(ang[i])) > 0.9 else None)
        else:
            safe_sets.append(EllipseSet(center=(float(mid[0]), float(mid[1])), semi_axes=(1.25 * radius_m, 0.8),
                                        angle=float(ang[i])))
    static = RecordingStatic(
        scene_name="antipodal_swap_synthetic",
        scene_text=f'name = "antipodal_swap_synthetic"\nagents = {n}\ncircle_radius = {radius_m}\n',
        params_json='{"dt": %g, "safety_distance": %g}' % (dt, d_s),
        agent_names=[f"agent_{i}" for i in range(n)],
        kinds=kinds,
        radii=body,
        lookahead=np.array([0.0 if k == "holonomic" else 0.1 for k in kinds]),
        goals=goals,
        goal_radius=np.full(n, 0.3),
        starts=starts,
        safe_sets=safe_sets,
        obstacles=[CircleObstacle(center=(0.0, 0.0), radius=0.6, name="pillar")] if n <= 100 else [],
        arena=(-radius_m - 1.0, radius_m + 1.0, -radius_m - 1.0, radius_m + 1.0),
        safety_distance=d_s,
        sensing_radius=np.full(n, 1.5),
        input_bound=np.full(n, 0.5 * np.sqrt(2)),
        cooperative=np.ones(n, bool),
        avoids_agents=np.ones(n, bool),
    )
    T = steps * dt
    all_t = np.arange(steps) * dt
    frac = np.clip(all_t / (0.9 * T), 0, 1)[:, None, None]
    pos = starts[None] + frac * (goals - starts)[None]  # (steps,N,2)
    pos = pos + 0.3 * np.sin(np.pi * frac) * np.stack([-np.sin(ang), np.cos(ang)], 1)[None]  # swerve
    heading = np.broadcast_to(ang[None] + np.pi + 0.3, (steps, n)).copy()
    vel = np.gradient(pos, dt, axis=0)
    events: list[Event] = []
    chunks: list[StepChunk] = []
    for k0 in range(0, steps, chunk):
        sl = slice(k0, min(steps, k0 + chunk))
        c = pos[sl]
        S = c.shape[0]
        diff = c[:, :, None, :] - c[:, None, :, :]
        dist = np.linalg.norm(diff, axis=-1)
        dist[:, np.arange(n), np.arange(n)] = np.inf
        nearest = dist.min(axis=2) if n > 1 else np.full((S, n), np.inf)
        md = nearest.min(axis=1) if n > 1 else np.full(S, np.nan)
        sd, si, sj = np.nonzero((dist <= 1.5) & (np.arange(n)[None, :, None] < np.arange(n)[None, None, :]))
        V = np.linalg.norm(c - goals[None], axis=-1) ** 2 - 0.09
        status = np.zeros((S, n), np.int64)
        status[rng.random((S, n)) < 0.003] = 1
        chunks.append(StepChunk(
            step=np.arange(sl.start, sl.start + S), t=all_t[sl], position=c, heading=heading[sl],
            point=c + 0.1 * np.stack([np.cos(heading[sl]), np.sin(heading[sl])], -1),
            command=vel[sl], V=V, hS=-0.5 + 0.4 * np.sin(np.pi * frac[sl, :, 0]).repeat(n, 1),
            delta1=np.tanh(V) - 0.5, delta2=0.1 * rng.standard_normal((S, n)),
            margin=nearest - d_s, min_distance=md, solve_time_us=40 + 10 * rng.random((S, n)),
            qp_status=status, n_rows=3 + (dist < 1.5).sum(axis=2),
            n_pair_rows=(dist < 1.0).sum(axis=2), n_neighbors=(dist <= 1.5).sum(axis=2),
            tracking_error=np.zeros((S, n)), wheel_speed=np.zeros((S, n, 2)), deadlocked=np.zeros((S, n), bool),
            obstacle_clearance=np.full((S, n), np.inf), waypoint=np.zeros((S, n), np.int16),
                stalled=np.zeros((S, n), bool), target=np.full((S, n, 2), np.nan, np.float32),
                detour=np.zeros((S, n), np.int16),
                replanned=np.zeros((S, n), bool), lifted_rows=np.zeros((S, n), np.int16),
                row_lift=np.zeros((S, n), np.float32), pair_first=np.zeros((S, n), bool),
                fallback_pair_excess=np.zeros((S, n), np.float32), stop_step=np.zeros((S, n), bool),
            link_step=sd, link_i=si, link_j=sj, link_constrained=(dist[sd, si, sj] < 1.0),
        ))
        for s_, a_ in zip(*np.nonzero(status)):
            events.append(Event(t=float(all_t[sl][s_]), step=int(sl.start + s_), agent=int(a_), kind="fallback",
                                message="QP infeasible, braking"))
    events.append(Event(t=float(0.9 * T), step=int(0.9 * steps), agent=None, kind="goal_reached",
                        message="all agents in their goal sets"))
    return static, chunks, events

