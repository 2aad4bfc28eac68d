"""Physics cost per robot-step of MujocoFleet (physics_dt 0.002), diffdrive over holonomic.

Run:  python benchmarks/bench_physics.py [--seconds 0.5] [--rounds 5] [--sizes 10,100,1000]

Robots stand on a 1 m grid and all drive the same way (no robot-robot contacts), so
the figure is the steady cost of the fleet's own contacts (diffdrive: wheels on the
floor) plus our per-substep logging. Two figures per case: raw ``mujoco.mj_step`` and
``MujocoFleet.step`` (which also reads every pose and scans contacts each substep).
Every fleet is built first, then timed in turn for ``--rounds`` rounds (A B C ... A B C),
and each figure is the fastest round's mean, so a drift of the machine's load (the CPU is
shared) hits every case alike; the ratio column is diffdrive over holonomic at that N.
"""

from __future__ import annotations

import argparse
import os
import platform
import time

import mujoco
import numpy as np

from ftcbf_mj import robots as rb
from ftcbf_mj.engines.mujoco_engine import MujocoFleet

SUBSTEPS = 5


def grid(n: int, spacing: float = 1.0) -> np.ndarray:
    side = int(np.ceil(np.sqrt(n)))
    ij = np.stack(np.unravel_index(np.arange(n), (side, side)), axis=1).astype(float)
    xy = (ij - (side - 1) / 2) * spacing
    return np.c_[xy, np.zeros(n)]


def build(kind: str, n: int) -> tuple[MujocoFleet, float]:
    """A fleet of ``n`` default robots driving straight (0.8 m/s diffdrive), after 0.5 s to settle."""
    p = rb.default_params(kind)
    t0 = time.perf_counter()
    fleet = MujocoFleet([p] * n, grid(n), physics_dt=0.002)
    seconds = time.perf_counter() - t0
    fleet.set_targets(np.tile([0.5, 0.2] if kind == rb.HOLONOMIC else [10.0, 10.0], (n, 1)))
    fleet.step(250)
    return fleet, seconds


def timed(fn, seconds: float) -> float:
    """Seconds per physics step of ``fn`` (which runs SUBSTEPS steps), over a window of ``seconds``."""
    reps, start = 0, time.perf_counter()
    while True:
        fn()
        reps += 1
        el = time.perf_counter() - start
        if el >= seconds:
            return el / (reps * SUBSTEPS)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=0.5, help="timing window per figure and round")
    ap.add_argument("--rounds", type=int, default=5, help="rounds over every case; the fastest counts")
    ap.add_argument("--sizes", default="10,100,1000", help="fleet sizes")
    args = ap.parse_args()
    sizes = [int(s) for s in args.sizes.split(",")]
    print(f"mujoco {mujoco.__version__}, numpy {np.__version__}, {platform.processor() or platform.machine()}, "
          f"python {platform.python_version()}, load average {os.getloadavg()[0]:.1f}")
    cases = {(k, n): build(k, n) for n in sizes for k in (rb.HOLONOMIC, rb.DIFFDRIVE)}
    raw = {c: np.inf for c in cases}
    full = {c: np.inf for c in cases}
    for _ in range(args.rounds):
        for c, (fleet, _) in cases.items():
            m, d = fleet.model, fleet.data
            raw[c] = min(raw[c], timed(lambda: mujoco.mj_step(m, d, nstep=SUBSTEPS), args.seconds))
            full[c] = min(full[c], timed(lambda: fleet.step(SUBSTEPS), args.seconds))
    print(f"load average at the end {os.getloadavg()[0]:.1f}")
    print(f"{'kind':10s} {'N':>5s} {'build s':>8s} {'mj_step us/robot':>17s} {'ratio':>6s} "
          f"{'fleet.step us/robot':>20s} {'ratio':>6s} {'ms/substep':>11s} {'ncon':>5s}")
    for (kind, n), (fleet, build_s) in cases.items():
        h = (rb.HOLONOMIC, n)
        print(f"{kind:10s} {n:5d} {build_s:8.2f} {raw[kind, n] * 1e6 / n:17.2f} {raw[kind, n] / raw[h]:6.2f} "
              f"{full[kind, n] * 1e6 / n:20.2f} {full[kind, n] / full[h]:6.2f} {full[kind, n] * 1e3:11.3f} "
              f"{int(fleet.data.ncon):5d}")


if __name__ == "__main__":
    main()
