"""The stress suite's scenes: random seeded fleets, and perfectly symmetric swaps.

``scene_for_seed(seed)`` returns a scene dict (counts 2..20, densities, robot kinds, eps up to
the largest the start geometry allows, non-cooperative and uncontrolled agents, faults); the
same seed always gives the same scene.  The eps bound is Theorem 2's precondition: every
pair it applies to starts more than d_s + 2 eps apart (:func:`_start_spacing`).
``symmetric_swap(n)`` is an antipodal swap with no jitter, where only the deadlock mechanism
(Remark 4) can break the symmetry.
"""

from __future__ import annotations

import math
import warnings
from typing import Any

import numpy as np

from ...scene import load_scene

# The fleets a seed draws from (fleet.robot): the weighted draws below are the generator's
# distribution, pinned: every seed's scene depends on them, so they are not read from options.
ROBOT_MIXES = ("holonomic", "diffdrive", "mixed")

def symmetric_swap(n: int, *, radius: float = 10.0, bias: float | None = None, eps: float = 0.0,
                   estimate_model: str = "uniform", duration: float = 10.0, robot: str = "holonomic",
                   seed: int = 0, safe_ellipse: bool = True, anticipation: float | None = None) -> dict:
    """A perfectly symmetric antipodal swap of ``n`` agents on a circle (no jitter).

    With eps = 0 (or ``estimate_model = "worst_case"``, whose error is deterministic) no
    noise breaks the symmetry: the deadlock mechanism is what is meant to (Remark 4).
    ``bias = 0`` switches the mechanism off (anticipation too); ``None`` keeps the default.
    ``anticipation`` sets ``deadlock_anticipation`` (0: the jam forms and only the bias can end it).
    """
    ctrl: dict[str, Any] = {"measurement_error": float(eps), "estimate_model": estimate_model}
    if bias is not None:
        ctrl["deadlock_bias"] = float(bias)
        if bias == 0:
            ctrl["deadlock_anticipation"] = 0.0  # the whole mechanism off: no pull before a stall either
    if anticipation is not None:
        ctrl["deadlock_anticipation"] = float(anticipation)
    fleet: dict[str, Any] = {"layout": "antipodal", "count": int(n), "radius": float(radius), "jitter": 0.0,
                             "robot": robot}
    if safe_ellipse:
        fleet["safe_ellipse"] = {"semi_minor": max(2.0, 0.6 * radius), "major_margin": 2.0, "center": [0.0, 0.0]}
    return {"name": f"symmetric_swap_{n}", "duration": float(duration), "seed": int(seed), "controller": ctrl,
            "fleet": fleet}


def _rng(seed: int) -> np.random.Generator:
    return np.random.default_rng(np.random.SeedSequence([int(seed), 0x57E55]))


def _start_spacing(data: dict) -> float:
    """Smallest start distance among pairs Theorem 2's precondition applies to (between
    centres, and between controlled points less both lookaheads, whichever is smaller)."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        sc = load_scene(data)
    st = np.array([a.start for a in sc.agents])
    la = np.array([a.robot.lookahead for a in sc.agents])
    x = st[:, :2]
    q = x + la[:, None] * np.stack([np.cos(st[:, 2]), np.sin(st[:, 2])], axis=1)
    av = np.array([a.avoids_agents for a in sc.agents])
    best = math.inf
    for i in range(len(x)):
        d = np.linalg.norm(x[i + 1:] - x[i], axis=1)
        # in the controlled points' coordinates the reach grows by both lookaheads
        dq = np.linalg.norm(q[i + 1:] - q[i], axis=1) - la[i + 1:] - la[i]
        m = av[i + 1:] | av[i]
        if np.any(m):
            best = min(best, float(np.minimum(d, dq)[m].min()))
    return best


def scene_for_seed(seed: int, *, duration: float | None = None) -> dict:
    """The stress scene of ``seed`` as a scene dict (deterministic in ``seed``)."""
    rng = _rng(seed)
    n = int(rng.integers(2, 21))
    robot = str(rng.choice(list(ROBOT_MIXES), p=[0.45, 0.25, 0.30]))
    ds = float(rng.uniform(0.45, 1.0))
    dur = float(duration if duration is not None else round(float(rng.uniform(1.5, 3.0)), 1))
    control_dt = float(rng.choice([0.01, 0.01, 0.01, 0.02]))
    input_limit = float(rng.choice([2.0, 5.0, 10.0]))
    layout = "antipodal" if rng.random() < 0.35 else "random"
    fleet: dict[str, Any] = {"layout": layout, "count": n, "robot": robot}
    # Differential-drive rows act on points 0.1 m ahead of the axle with the reach grown by
    # both lookaheads: starts need 4 lookaheads more room for the same eps (Theorem 2).
    extra = 0.0 if robot == "holonomic" else 0.4
    if layout == "antipodal":
        # spacing of neighbours on the circle: 2 R sin(pi / n) >= ds + headroom
        head = float(rng.uniform(0.1, 1.0))
        r_min = (ds + extra + head) / (2 * math.sin(math.pi / n)) if n > 1 else 1.0
        radius = max(1.0, r_min) * float(rng.uniform(1.0, 1.6))
        jitter = 0.0 if rng.random() < 0.4 else float(rng.uniform(0.0, 0.25 * head))
        fleet.update(radius=radius, jitter=jitter)
        if rng.random() < 0.5:
            fleet["safe_ellipse"] = {"semi_minor": max(1.0, 0.8 * radius), "major_margin": 1.0, "center": [0.0, 0.0]}
    else:
        area = float(rng.uniform(1.5, 10.0))  # m^2 per agent: dense -> sparse
        side = math.sqrt(n * area)
        spacing = min(ds + extra + float(rng.uniform(0.1, 1.2)), 0.9 * math.sqrt(2 * area / math.pi))
        if spacing < ds + extra + 0.08:
            spacing = ds + extra + 0.08
            side = max(side, math.sqrt(n * math.pi * spacing**2 / 1.4))
        fleet.update(lo=[-side / 2, -side / 2], hi=[side / 2, side / 2], min_spacing=spacing)
        if rng.random() < 0.3:
            fleet["safe_ellipse"] = {"semi_minor": max(1.0, 0.3 * side + spacing), "major_margin": 1.0}
    if n >= 3 and rng.random() < 0.4:
        fleet["noncooperative"] = int(rng.integers(1, max(2, n // 3) + 1))
    if rng.random() < 0.3:
        fleet["uncontrolled"] = int(rng.integers(1, min(3, n) + 1))
        if fleet.get("noncooperative", 0) + fleet["uncontrolled"] > n:
            fleet["uncontrolled"] = n - fleet.get("noncooperative", 0)
        if fleet["uncontrolled"] <= 0:
            del fleet["uncontrolled"]
    ctrl: dict[str, Any] = {
        "safety_distance": ds,
        "measurement_error": 0.0,
        "input_limit": input_limit,
        "estimate_model": str(rng.choice(["uniform", "worst_case"], p=[0.7, 0.3])),
        "neighbor_policy": str(rng.choice(["noncooperative", "all"], p=[0.7, 0.3])),
    }
    data: dict[str, Any] = {"name": f"stress_{seed}", "duration": dur, "seed": int(seed), "control_dt": control_dt,
                            "physics_dt": 0.002, "engine": "mujoco", "controller": ctrl, "fleet": fleet}
    # eps up to the largest the start geometry allows (Theorem 2: spacing > d_s + 2 eps)
    spacing = _start_spacing(data)
    if not math.isfinite(spacing):  # no pair Theorem 2 applies to (e.g. every agent uncontrolled)
        spacing = ds + 1.0
    eps_max = max(0.0, (spacing - ds) / 2 - 1e-3)
    frac = 1.0 if rng.random() < 0.2 else float(rng.uniform(0.0, 1.0))
    eps = round(0.98 * frac * eps_max, 4)
    ctrl["measurement_error"] = eps
    ctrl["sensing_radius"] = round(ds + eps + float(rng.uniform(0.7, 1.6)), 4)
    faults = []
    for _ in range(int(rng.choice([0, 0, 1, 1, 2]))):
        kind = str(rng.choice(["dropout", "worst_case", "delay", "saturate", "dead", "push"]))
        start = float(rng.uniform(0.0, dur / 2))
        f: dict[str, Any] = {"kind": kind, "agent": int(rng.integers(0, n)), "start": round(start, 3),
                             "end": round(min(dur, start + float(rng.uniform(0.2, dur))), 3)}
        if kind == "dropout" and rng.random() < 0.5:
            f["neighbor"] = (f["agent"] + int(rng.integers(1, n))) % n  # another agent
        elif kind == "delay":
            f["steps"] = int(rng.integers(1, 11))
        elif kind == "saturate":
            f["limit"] = round(float(rng.uniform(0.0, input_limit)), 3)
        elif kind == "dead":
            f["gain"] = float(rng.choice([0.0, 0.3]))
        elif kind == "push":
            mag, ang = float(rng.uniform(5.0, 60.0)), float(rng.uniform(0, 2 * math.pi))
            f["force"] = [round(mag * math.cos(ang), 3), round(mag * math.sin(ang), 3)]
        faults.append(f)
    if faults:
        data["faults"] = faults
    return data
