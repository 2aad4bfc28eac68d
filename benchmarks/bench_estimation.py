"""Tightness, smoothness and cost of the neighbour estimators (control/estimation.py).

For each estimate model (sensing.py) and a few (eps, top speed) pairs at dt = 0.01 s, a fleet
of points moving at exactly their top speed (turning at most accel / v_max rad/s) is sensed
with the real Sensor, and every estimator sees the same observations:

* r/eps: mean radius of the output disc over eps (raw: 1);
* reff/eps: mean effective radius clip(|x_i - c| - gap, 0, r) over eps;
* jump: mean per-step motion of the centre beyond the neighbour's true motion,
  |dc - dx_j|, in units of eps (raw: |dz - dx_j|);
* drop99: 99th percentile of how much more the robust gap fell in one step than the true
  distance did, in units of eps (what a pair row's right-hand side sees as noise);
* resets: empty intersections (0 while the bounds hold).

Cost: CPU microseconds per pair-step of ``update`` (best of 3) on ~2900 and ~90 pairs per step
(raw: the identity plus one norm).  Every set-membership estimator moves its sets by the measured
displacement (the default) except ``poly8-speed``, grown by the speed bound alone.  Usage: ``python benchmarks/bench_estimation.py [--quick]``.
"""

from __future__ import annotations

import argparse
import os
import time

import numpy as np

from ftcbf_mj.control.estimation import EstimateBounds, RawEstimator, SetMembershipEstimator
from ftcbf_mj.options import ESTIMATE_MODELS
from ftcbf_mj.pairstate import pair_keys
from ftcbf_mj.sensing import MODEL_CODES, Sensor

DT = 0.01
ACCEL = 3.0


class Fleet:
    """Points at exactly v_max, headings turning at most ACCEL / v_max, kept inside a disc."""

    def __init__(self, n: int, v_max: float, radius: float, seed: int):
        self.rng = np.random.default_rng(seed)
        ang = self.rng.uniform(0, 2 * np.pi, n)
        rho = radius * np.sqrt(self.rng.random(n))
        self.x = np.stack([rho * np.cos(ang), rho * np.sin(ang)], axis=1)
        self.heading = self.rng.uniform(0, 2 * np.pi, n)
        self.v_max, self.radius = v_max, radius
        self.v = np.zeros((n, 2))

    def step(self) -> None:
        omega = min(ACCEL / self.v_max, 20.0)
        inward = np.arctan2(-self.x[:, 1], -self.x[:, 0])
        turn = np.angle(np.exp(1j * (inward - self.heading)))
        far = np.linalg.norm(self.x, axis=1) > self.radius
        want = np.where(far, np.sign(turn), self.rng.uniform(-1, 1, len(self.x)))
        self.heading = self.heading + want * omega * DT
        self.v = self.v_max * np.stack([np.cos(self.heading), np.sin(self.heading)], axis=1)
        self.x = self.x + self.v * DT


def estimators(n: int, eps: float, v_max: float) -> dict:
    b = EstimateBounds(np.full(n, eps), np.zeros(n), np.full(n, v_max), np.full(n, np.inf))
    return {"raw": RawEstimator(b), "disc": SetMembershipEstimator(b, sides=0),
            "poly4": SetMembershipEstimator(b, sides=4), "poly8": SetMembershipEstimator(b, sides=8),
            "poly12": SetMembershipEstimator(b, sides=12),
            "poly8-speed": SetMembershipEstimator(b, sides=8, displacement=False)}


def tightness(model: str, eps: float, v_max: float, steps: int, seed: int = 0) -> dict:
    n = 40
    fleet = Fleet(n, v_max, radius=2.5, seed=seed)
    sensor = Sensor(np.full(n, 1.5), np.full(n, eps), np.zeros(n), np.full(n, MODEL_CODES[model]),
                    np.full(n, 0.03), DT, np.random.default_rng(seed + 1), correlation_time=0.5,
                    dropout_probability=0.02, dropout_duration=0.1)
    est = estimators(n, eps, v_max)
    stats = {k: {"r": [], "reff": [], "jump": [], "drop": []} for k in est}
    prev: dict = {}
    for k in range(steps):
        fleet.step()
        obs = sensor.observe(fleet.x, fleet.v, fleet.heading)
        keys = pair_keys(obs.pair_i, obs.pair_j)
        true_d = np.linalg.norm(fleet.x[obs.pair_i] - fleet.x[obs.pair_j], axis=1)
        for name, e in est.items():
            out = e.update(obs, DT)
            if k >= 100:
                stats[name]["r"].append(out.radius / eps)
                stats[name]["reff"].append(out.effective_radius / eps)
                if name in prev:
                    pk, pc, pg, pd, px = prev[name]
                    _, a, b = np.intersect1d(keys, pk, return_indices=True)
                    dx = fleet.x[obs.pair_j[a]] - px[b]
                    stats[name]["jump"].append(np.linalg.norm(out.position[a] - pc[b] - dx, axis=1) / eps)
                    stats[name]["drop"].append(((pg[b] - out.gap[a]) - (pd[b] - true_d[a])) / eps)
            prev[name] = (keys, out.position.copy(), out.gap.copy(), true_d, fleet.x[obs.pair_j].copy())
    res = {}
    for name, s in stats.items():
        cat = {q: np.concatenate(v) if v else np.zeros(1) for q, v in s.items()}
        res[name] = dict(r=cat["r"].mean(), reff=cat["reff"].mean(), jump=cat["jump"].mean(),
                         drop99=np.percentile(cat["drop"], 99), resets=getattr(est[name], "position_resets", 0))
    return res


def cost(n: int, radius: float, repeats: int) -> dict:
    fleet = Fleet(n, 1.6, radius=radius, seed=5)
    sensor = Sensor(np.full(n, 1.5), np.full(n, 0.2), np.zeros(n), np.zeros(n, np.int64), np.full(n, 0.03),
                    DT, np.random.default_rng(6))
    obs_list = []
    for _ in range(repeats):
        fleet.step()
        obs_list.append(sensor.observe(fleet.x, fleet.v, fleet.heading))
    pairs = np.mean([o.pair_i.size for o in obs_list])
    out = {"pairs": pairs}
    for name, e in estimators(n, 0.2, 1.6).items():
        best = np.inf
        for rep in range(3):
            t0 = time.process_time()  # CPU time: less sensitive than wall time to a shared machine
            for o in obs_list:
                e.update(o, DT)
            best = min(best, time.process_time() - t0)
        out[name] = best / (repeats * pairs) * 1e6
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="fewer steps (a smoke run)")
    args = ap.parse_args()
    steps = 300 if args.quick else 1200
    print(f"load average {os.getloadavg()[0]:.1f} on {os.cpu_count()} cores; dt = {DT} s; {steps} steps")
    configs = [(0.2, 0.5), (0.2, 1.6), (0.1, 2.1), (0.2, 5.0), (0.2, 14.1)]
    names = list(estimators(1, 0.2, 1.0))
    for model in ESTIMATE_MODELS:
        print(f"\nmodel {model}")
        print(f"{'eps':>5} {'v_max':>5} {'g/eps':>5}  " + "  ".join(f"{n:>28}" for n in names))
        print(f"{'':>18}  " + "  ".join(f"{'r   reff  jump drop99 rst':>28}" for _ in names))
        for eps, v in configs:
            res = tightness(model, eps, v, steps)
            cells = [f"{res[n]['r']:.2f} {res[n]['reff']:.2f} {res[n]['jump']:.3f} {res[n]['drop99']:6.3f} "
                     f"{res[n]['resets']:3d}" for n in names]
            print(f"{eps:5.2f} {v:5.1f} {v * DT / eps:5.2f}  " + "  ".join(f"{c:>28}" for c in cells))
    print("\ncost, us per pair-step (best of 3)")
    for n, radius in ((400, 11.0), (12, 1.2)):
        c = cost(n, radius, 50 if args.quick else 200)
        print(f"  {c['pairs']:7.0f} pairs/step: " + "  ".join(f"{k} {c[k]:.2f}" for k in names))


if __name__ == "__main__":
    main()
