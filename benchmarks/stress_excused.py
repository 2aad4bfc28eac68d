"""Where the stress suite's excused pair-steps come from: each one classified by its two robots.

Runs the stress scenes of the given seeds again (MuJoCo, recording off; a seed list from a
``--json`` file of ``python -m ftcbf_mj.experiments.stress`` keeps only the runs with excused
pair-steps) and labels both robots of every excused pair-step under d_s, at that step, with the
stress checks' own notions (:mod:`ftcbf_mj.experiments.stress.checks`):

* ``uncontrolled``: it does not avoid agents;
* ``fault:KIND``: a breaking fault (``BREAKING_FAULTS``; a dropout only toward the neighbour it
  hides) acts on it, or ended less than ``GRACE_S`` before: it is no reliable observer of the other;
* ``forced``: none of these, but it moved faster than its own actuators can drive it in the
  ``GRACE_S`` before (``_forced_motion``);
* ``ok``: none of these.

It prints pair-steps, runs and the worst margin per pair of labels ("ok with ok" is the checks'
``excused_unforced_pair_steps``), then, for the excused violation episodes between an ``ok`` robot
and an uncontrolled one, whether the uncontrolled robot closed
faster (over the 0.2 s before the episode) than the ``ok`` robot's own top speed::

    python -m ftcbf_mj.experiments.stress --seeds 0:5000 --jobs 2 --json /tmp/stress.json
    python benchmarks/stress_excused.py --from-json /tmp/stress.json --jobs 2
    python benchmarks/stress_excused.py --seeds 2170,1181
"""

from __future__ import annotations

import argparse
import collections
import json
import warnings
from multiprocessing import Pool

import numpy as np

from ftcbf_mj.api import run
from ftcbf_mj.experiments.stress import checks as K
from ftcbf_mj.experiments.stress.runner import parse_seeds
from ftcbf_mj.experiments.stress.scenes import scene_for_seed
from ftcbf_mj.robots import max_point_speed

LOOK_BACK_S = 0.2  # s before a violation episode over which the closing speeds are measured


def classify_seed(seed: int) -> dict:
    """Counts and worst margins per label pair, and the ok-with-uncontrolled episodes, of one seed."""
    data = scene_for_seed(seed)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        res = run(data, engine="mujoco", recording=False)
    sc, tr, n = res.scene, res.trajectory, res.scene.n_agents
    t, x, status = np.asarray(tr["t"]), np.asarray(tr["position"]), np.asarray(tr["qp_status"])
    rel, forced = K._reliable(res, t), K._forced_motion(res, t)
    avoids = np.array([a.avoids_agents for a in sc.agents])
    top = np.array([max_point_speed(a.robot, a.controller.input_limit) for a in sc.agents])
    ds = np.array([a.controller.safety_distance for a in sc.agents])
    S = len(t)
    back = max(1, int(round(LOOK_BACK_S / sc.control_dt)))
    recent = K.within_grace(status != 0, sc.control_dt)  # fell back at the step or in the GRACE_S before
    faults = [[set() for _ in range(n)] for _ in range(S)]  # the breaking faults acting, for their names
    for f, win in K.breaking_fault_windows(res, t):
        for k in np.flatnonzero(win):
            faults[k][f.agent].add(f.kind)

    def label(k: int, a: int, b: int) -> str:
        """Robot a's label in its pair with b at step k: the checks' reliable observer (``_reliable``:
        avoids, no breaking fault on a toward b) split by ``_forced_motion``."""
        if not avoids[a]:
            return "uncontrolled"
        if not rel[k, a, b]:
            return "fault:" + "+".join(sorted(faults[k][a]))
        return "forced" if forced[k, a] else "ok"

    counts: dict[str, int] = collections.Counter()
    worst: dict[str, float] = {}
    episodes = []
    for i in range(n):
        for j in range(i + 1, n):
            d = np.linalg.norm(x[:, i] - x[:, j], axis=1)
            margin = d - min(ds[i], ds[j])
            covered = rel[:, i, j] | rel[:, j, i]
            excused = covered & (recent[:, i] | recent[:, j]) & (margin < 0)
            for k in np.flatnonzero(excused):
                key = " with ".join(sorted((label(k, i, j), label(k, j, i))))
                counts[key] += 1
                worst[key] = min(worst.get(key, 0.0), float(margin[k]))
            if avoids[i] == avoids[j]:
                continue
            a, b = (i, j) if avoids[i] else (j, i)  # a avoids, b is uncontrolled
            under = excused & rel[:, a, b] & ~forced[:, a]  # the excused steps where a is "ok"
            for k in np.flatnonzero(under & ~np.concatenate([[False], under[:-1]])):
                k0 = max(0, k - back)
                e = (x[k0, b] - x[k0, a]) / max(d[k0], 1e-9)
                closing = -float((x[k, b] - x[k0, b]) @ e) / max(t[k] - t[k0], 1e-12)
                rest = under[k:]
                length = len(rest) if rest.all() else int(np.argmin(rest))
                episodes.append({"seed": seed, "avoider": int(a), "uncontrolled": int(b), "t": float(t[k]),
                                 "closing_speed": closing, "avoider_top_speed": float(top[a]),
                                 "worst_margin": float(margin[k:k + length].min()), "steps": length})
    return {"seed": seed, "counts": dict(counts), "worst": worst, "episodes": episodes}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--seeds", help="seed range A:B or list a,b,c")
    ap.add_argument("--from-json", help="a stress --json file: its runs with excused pair-steps")
    ap.add_argument("--jobs", type=int, default=1)
    ap.add_argument("--out", help="write every seed's classification here (JSON)")
    args = ap.parse_args(argv)
    if args.from_json:
        runs = json.load(open(args.from_json))["runs"]
        seeds = [r["seed"] for r in runs if r["excused_pair_steps"] > 0]
    elif args.seeds:
        seeds = parse_seeds(args.seeds)
    else:
        ap.error("give --seeds or --from-json")
    with Pool(args.jobs) as pool:
        per_seed = pool.map(classify_seed, seeds)
    total: dict[str, int] = collections.Counter()
    runs: dict[str, int] = collections.Counter()
    worst: dict[str, float] = {}
    for r in per_seed:
        for key, c in r["counts"].items():
            total[key] += c
            runs[key] += 1
            worst[key] = min(worst.get(key, 0.0), r["worst"][key])
    print(f"{len(seeds)} seeds; excused pair-steps under d_s by the labels of the pair's two robots:")
    print(f"{'pair-steps':>10} {'runs':>5} {'worst m':>8}  labels")
    for key, c in total.most_common():
        print(f"{c:10d} {runs[key]:5d} {worst[key]:+8.3f}  {key}")
    print(f"{sum(total.values()):10d}  all")
    ep = [e for r in per_seed for e in r["episodes"]]
    if ep:
        faster = [e for e in ep if e["closing_speed"] > e["avoider_top_speed"]]
        slower = [e for e in ep if e["closing_speed"] <= e["avoider_top_speed"]]
        print(f"\n{len(ep)} episodes of an ok robot under d_s with an uncontrolled one "
              f"(closing speed over the {LOOK_BACK_S:g} s before):")
        for name, grp in (("faster than the avoider's top speed", faster), ("not faster", slower)):
            if grp:
                sp = np.array([e["closing_speed"] for e in grp])
                print(f"  {name}: {len(grp)} episodes, {sum(e['steps'] for e in grp)} pair-steps, worst "
                      f"{min(e['worst_margin'] for e in grp):+.3f} m; closing speed median {np.median(sp):.2f}, "
                      f"range {sp.min():.2f}-{sp.max():.2f} m/s")
    if args.out:
        with open(args.out, "w") as fh:
            json.dump(per_seed, fh)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
