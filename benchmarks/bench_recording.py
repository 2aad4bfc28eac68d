"""Cost of recording: log_chunk time per 50-step chunk and file size, N = 10, 100, 1000.

Synthetic data (random walks, ~`--links` neighbour links per agent per step, a third of them
constrained). Each log_chunk includes its flush to disk. Run:

    python benchmarks/bench_recording.py [--steps 50] [--chunks 10] [--sizes 10 100 1000]
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import numpy as np

from ftcbf_mj import recording as R
from ftcbf_mj.steps import StepArrays


def make_static(n: int) -> R.RecordingStatic:
    side = 2.0 * np.sqrt(n)  # about one agent per 4 m^2
    rng = np.random.default_rng(1)
    starts = rng.uniform(-side / 2, side / 2, (n, 2))
    goals = rng.uniform(-side / 2, side / 2, (n, 2))
    return R.RecordingStatic(
        scene_name=f"bench_{n}", scene_text="# synthetic", params_json="{}",
        agent_names=[f"agent_{i}" for i in range(n)],
        kinds=["holonomic" if i % 2 else "diffdrive" for i in range(n)],
        radii=np.full(n, 0.2), lookahead=np.full(n, 0.1), goals=goals, goal_radius=np.full(n, 0.3),
        starts=starts,
        safe_sets=[R.EllipseSet((0.0, 0.0), (side, side / 2), 0.3) if i % 2 else None for i in range(n)],
        obstacles=[R.CircleObstacle((0.0, 0.0), 1.0, "pillar")],
        arena=(-side, side, -side, side), safety_distance=0.5, sensing_radius=np.full(n, 2.0),
        input_bound=np.full(n, 0.7), cooperative=np.ones(n, bool), avoids_agents=np.ones(n, bool),
    )


def make_chunk(rng, n: int, k0: int, steps: int, dt: float, pos: np.ndarray, links: int) -> R.StepChunk:
    vel = rng.normal(0, 0.3, (steps, n, 2))
    c = pos[None] + np.cumsum(vel * dt, axis=0)
    pos[:] = c[-1]
    L = links * n * steps
    ls = np.repeat(np.arange(steps), links * n)
    li = rng.integers(0, n, L)
    lj = (li + rng.integers(1, max(n, 2), L)) % max(n, 1)
    f = lambda: rng.random((steps, n))  # noqa: E731
    rows = StepArrays.empty(steps, n).rows(0, steps)  # every per-step field at its initial value
    rows.update(
        t=np.arange(k0, k0 + steps) * dt, position=c, heading=rng.uniform(-np.pi, np.pi, (steps, n)), point=c + 0.1,
        command=vel, V=f(), hS=-f(), delta1=f() - 0.5, delta2=f(), margin=f(), min_distance=rng.random(steps),
        solve_time_us=40 + 20 * f(), qp_status=(f() < 0.01).astype(np.int8), n_rows=rng.integers(3, 10, (steps, n)),
    )
    return R.StepChunk(**rows, step=np.arange(k0, k0 + steps),
                       link_step=ls, link_i=li, link_j=lj, link_constrained=rng.random(L) < 0.33)


def bench(n: int, steps: int, chunks: int, links: int, out: Path) -> dict:
    rng = np.random.default_rng(0)
    static = make_static(n)
    pos = static.starts.copy()
    data = [make_chunk(rng, n, k * steps, steps, 0.02, pos, links) for k in range(chunks)]
    path = out / f"bench_{n}.rrd"
    t0 = time.perf_counter()
    rec = R.Recorder(path, static)
    t_init = time.perf_counter() - t0
    times = []
    for c in data:
        t0 = time.perf_counter()
        rec.log_chunk(c)
        times.append(time.perf_counter() - t0)
    rec.close()
    times = np.array(times) * 1e3
    size = path.stat().st_size
    return dict(n=n, init_ms=t_init * 1e3, mean_ms=times.mean(), median_ms=np.median(times), max_ms=times.max(),
                us_per_agent_step=np.median(times) * 1e3 / (n * steps), mb=size / 1e6,
                kb_per_step=size / 1e3 / (steps * chunks), ok=R.verify(path)[0])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--steps", type=int, default=50, help="steps per chunk")
    ap.add_argument("--chunks", type=int, default=10)
    ap.add_argument("--links", type=int, default=3, help="links per agent per step")
    ap.add_argument("--sizes", type=int, nargs="+", default=[10, 100, 1000])
    a = ap.parse_args()
    print(f"log_chunk of {a.steps} steps (flush included), {a.chunks} chunks, {a.links} links/agent/step")
    print(f"{'N':>6} {'init ms':>8} {'median ms':>10} {'mean ms':>8} {'max ms':>8} {'us/agent/step':>14}"
          f" {'file MB':>8} {'kB/step':>8} verify")
    with tempfile.TemporaryDirectory() as d:
        for n in a.sizes:
            r = bench(n, a.steps, a.chunks, a.links, Path(d))
            print(f"{r['n']:>6} {r['init_ms']:>8.1f} {r['median_ms']:>10.2f} {r['mean_ms']:>8.2f} {r['max_ms']:>8.2f}"
                  f" {r['us_per_agent_step']:>14.2f} {r['mb']:>8.2f} {r['kb_per_step']:>8.1f} {r['ok']}")


if __name__ == "__main__":
    main()
