"""Physics cost per robot-step of MujocoFleet (physics_dt 0.002, implicitfast).

Run:  python benchmarks/bench_physics.py [--seconds 0.5]

Robots stand on a 1 m grid and all drive the same way (no robot-robot contacts), so
the figure is the steady cost of the fleet's own contacts (diffdrive: wheels on the
floor) plus our per-substep logging. Two figures per case: raw ``mujoco.mj_step`` and
``MujocoFleet.step`` (which also reads every pose and scans contacts each substep).
"""

from __future__ import annotations

import argparse
import platform
import time

import mujoco
import numpy as np

from ftcbf_mj import robots as rb
from ftcbf_mj.engines.mujoco_engine import MujocoFleet

CASES = [(rb.HOLONOMIC, 10), (rb.HOLONOMIC, 100), (rb.HOLONOMIC, 1000),
         (rb.DIFFDRIVE, 10), (rb.DIFFDRIVE, 100)]


def grid(n: int, spacing: float = 1.0) -> np.ndarray:
    side = int(np.ceil(np.sqrt(n)))
    ij = np.stack(np.unravel_index(np.arange(n), (side, side)), axis=1).astype(float)
    xy = (ij - (side - 1) / 2) * spacing
    return np.c_[xy, np.zeros(n)]


def bench(kind: str, n: int, seconds: float, substeps: int = 5) -> dict:
    p = rb.default_params(kind)
    t0 = time.perf_counter()
    fleet = MujocoFleet([p] * n, grid(n), physics_dt=0.002)
    build = time.perf_counter() - t0
    if kind == rb.HOLONOMIC:
        targets = np.tile([0.5, 0.2], (n, 1))
    else:
        targets = np.tile([10.0, 10.0], (n, 1))  # 0.8 m/s straight ahead
    fleet.set_targets(targets)
    fleet.step(250)  # settle and get up to speed
    m, d = fleet.model, fleet.data

    def timed(fn) -> float:
        reps, start = 0, time.perf_counter()
        while True:
            fn()
            reps += 1
            el = time.perf_counter() - start
            if el >= seconds:
                return el / (reps * substeps)

    raw = timed(lambda: mujoco.mj_step(m, d, nstep=substeps))
    full = timed(lambda: fleet.step(substeps))
    return dict(kind=kind, n=n, build_s=build, raw_us=raw * 1e6 / n, full_us=full * 1e6 / n,
                step_ms=full * 1e3, ncon=int(d.ncon))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=0.5, help="timing window per figure")
    args = ap.parse_args()
    print(f"mujoco {mujoco.__version__}, numpy {np.__version__}, {platform.processor() or platform.machine()}, "
          f"python {platform.python_version()}")
    print(f"{'kind':10s} {'N':>5s} {'build s':>8s} {'mj_step us/robot':>17s} "
          f"{'fleet.step us/robot':>20s} {'ms/substep':>11s} {'ncon':>5s}")
    for kind, n in CASES:
        r = bench(kind, n, args.seconds)
        print(f"{r['kind']:10s} {r['n']:5d} {r['build_s']:8.2f} {r['raw_us']:17.2f} "
              f"{r['full_us']:20.2f} {r['step_ms']:11.3f} {r['ncon']:5d}")


if __name__ == "__main__":
    main()
