"""Trajectory fingerprints: SHA-256 of every agent's position and command at every control step.

A speed change must not change any trajectory.  This script runs shipped scenes on both engines
(recording off) through the API and prints, per run, the SHA-256 of the ``position`` and
``command`` arrays (the invariant) and of every other per-step array except the timers (a wider
net: V, h_S, delta_1, row counts, statuses, ...).  Save one JSON before a change and compare
after it::

    python benchmarks/fingerprint.py --out /tmp/before.json
    python benchmarks/fingerprint.py --out /tmp/after.json --compare /tmp/before.json

``--duration S`` shortens every run to at most S simulated seconds (use the same for both).
``--stress A:B`` adds the stress scenes of seeds A..B-1 (random fleets, policies, faults:
:func:`ftcbf_mj.experiments.stress.scenes.scene_for_seed`), which reach rows the shipped scenes
rarely do (cone rows, slot overflow, dropouts).
Exit code 1 when a compared fingerprint differs.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import sys
import time

import numpy as np

SCENES = ("paper_antipodal", "paper_antipodal_diffdrive", "mixed_crossing", "corridor", "doorway", "pillars",
          "warehouse", "dense_random")
ENGINES = ("ideal", "mujoco")
TIMERS = ("solve_time_us",)  # per-step arrays that hold timings, not state


def digest(arrays: list[np.ndarray]) -> str:
    """SHA-256 over the arrays' dtypes, shapes and bytes, in order."""
    h = hashlib.sha256()
    for a in arrays:
        a = np.ascontiguousarray(a)
        h.update(str(a.dtype).encode() + str(a.shape).encode())
        h.update(a.tobytes())
    return h.hexdigest()


def fingerprint(scene: str | dict, engine: str, duration: float | None) -> dict:
    """One run's fingerprints (``main``: position and command; ``all``: every non-timer array)."""
    from ftcbf_mj.api import run
    from ftcbf_mj.scene import load_scene

    sc = load_scene(scene)
    ov = {}
    if duration is not None and duration < sc.duration:
        ov["duration"] = float(duration)
    t0 = time.process_time()
    res = run(scene, engine=engine, recording=False, overrides=ov or None)
    cpu = time.process_time() - t0
    tr = res.trajectory
    names = sorted(k for k in tr if k not in TIMERS and isinstance(tr[k], np.ndarray) and tr[k].dtype != object)
    return {
        "main": digest([tr["position"], tr["command"]]),
        "all": digest([tr[k] for k in names]),
        "steps": int(tr["position"].shape[0]),
        "cpu_s": round(cpu, 2),
    }


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenes", default=",".join(SCENES))
    ap.add_argument("--engines", default=",".join(ENGINES))
    ap.add_argument("--duration", type=float, default=None, help="at most this many simulated seconds per run")
    ap.add_argument("--stress", default="", help="also the stress scenes of seeds A:B")
    ap.add_argument("--out", help="write the fingerprints to this JSON file")
    ap.add_argument("--compare", help="compare with the fingerprints in this JSON file")
    args = ap.parse_args(argv)
    ref = json.load(open(args.compare)) if args.compare else None
    out: dict[str, dict] = {}
    bad = 0
    cases: list[tuple[str, str | dict]] = [(name, name) for name in args.scenes.split(",") if name]
    if args.stress:
        from ftcbf_mj.experiments.stress.scenes import scene_for_seed

        a, b = (int(v) for v in args.stress.split(":"))
        cases += [(f"stress_{seed}", scene_for_seed(seed)) for seed in range(a, b)]
    for name, scene in cases:
        for engine in args.engines.split(","):
            key = f"{name}/{engine}"
            fp = fingerprint(scene, engine, args.duration)
            out[key] = fp
            verdict = ""
            if ref is not None:
                r = ref.get(key)
                if r is None:
                    verdict = "  (not in reference)"
                else:
                    same_main, same_all = r["main"] == fp["main"], r["all"] == fp["all"]
                    verdict = f"  main {'same' if same_main else 'DIFFERENT'}, all {'same' if same_all else 'DIFFERENT'}"
                    bad += not (same_main and same_all)
            print(f"{key:34s} {fp['steps']:5d} steps {fp['cpu_s']:7.2f} s  {fp['main'][:16]}{verdict}", flush=True)
    if args.out:
        with open(args.out, "w") as f:
            json.dump(out, f, indent=1)
    if ref is not None:
        print(f"{bad} differing run(s) of {len(out)}")
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main())
