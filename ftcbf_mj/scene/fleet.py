"""Fleet generators: the agents a ``[fleet]`` table stands for, as ``[[agents]]`` tables.

:func:`generate_fleet` reads the ``[fleet]`` keys (with the typed reader) and expands them into
plain ``[[agents]]`` dicts, which the scene reader then reads like hand-written ones.  The
result is deterministic in the seed (:func:`fleet_rng`: one stream per fleet).

Layouts, for ``count`` = n agents:

* antipodal: start_k = R [cos(2 pi k / n), sin(2 pi k / n)] (+ uniform jitter in [-j, j]^2);
  for even n the goal of agent k is the start of agent k + n/2, for odd n it is -start_k;
* random: starts and goals drawn uniformly in the box [lo, hi] by rejection sampling, every
  two points of a set at least ``min_spacing`` = s apart.  A request is refused when the discs
  of diameter s would cover more than 55 % of the box grown by s (random sequential packing
  jams near that coverage), or when 200 batches (20 beyond 1000 points) do not place them.

Flags (``noncooperative``, ``uncontrolled``) go to agents drawn by one permutation of the fleet;
the optional ``safe_ellipse`` gives agent k the ellipse along its start-goal axis, centred on
the midpoint (or a fixed centre), semi-major half the axis' extent plus the margin.
"""

from __future__ import annotations

import copy
import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from ..errors import SceneError
from ..options import FLEET_ROBOT_KINDS, LAYOUTS
from ..robots import DIFFDRIVE, HOLONOMIC
from .model import MAX_AGENTS
from .table import TableReader

# Every key a [fleet] table may hold (checked before any read; radius is the antipodal
# layout's, lo, hi and min_spacing the random layout's).
FLEET_KEYS = ("layout", "count", "robot", "jitter", "radius", "lo", "hi", "min_spacing", "noncooperative",
              "uncontrolled", "safe_ellipse", "robot_params")
FLEET_ELLIPSE_KEYS = ("semi_minor", "major_margin", "center")
PACKING_LIMIT = 0.55  # largest disc coverage of the padded box a random layout attempts
_SEED_SALT = 7919  # second word of every fleet's SeedSequence


@dataclass(frozen=True)
class FleetEllipse:
    """``safe_ellipse = {semi_minor, major_margin, center}`` of a ``[fleet]``."""

    semi_minor: float  # m
    major_margin: float  # m, added to half the start-goal extent along the axis
    center: tuple[float, float] | None  # None: each agent's start-goal midpoint


def generate_fleet(ft: TableReader, seed: int) -> list[dict[str, Any]]:
    """Read a ``[fleet]`` table and expand it into ``[[agents]]`` tables (deterministic in ``seed``).

    ``seed`` is the scene seed + 1000 k for the k-th fleet.  The keys are read in a fixed
    order with the layout drawn in between, so a table with several problems always reports
    the same one first.
    """
    ft.expect(FLEET_KEYS)
    layout = ft.string("layout", choices=LAYOUTS)
    count = ft.integer("count", ge=1, le=MAX_AGENTS)
    robot = ft.string("robot", HOLONOMIC, choices=FLEET_ROBOT_KINDS)
    rng = fleet_rng(seed)
    jitter = ft.number("jitter", 0.0, ge=0.0)
    if layout == "antipodal":
        starts, goals = antipodal_layout(count, ft.number("radius", gt=0.0), jitter, rng)
    else:
        lo = np.array(ft.vector("lo", (2,)))
        hi = np.array(ft.vector("hi", (2,)))
        if not np.all(hi > lo):
            raise ft.err("hi", f"must be above lo in both coordinates, got lo={lo.tolist()} hi={hi.tolist()}")
        spacing = ft.number("min_spacing", gt=0.0)
        key = ft.key("min_spacing")
        starts = random_points(rng, count, lo, hi, spacing, src=ft.src, key=key)
        goals = random_points(rng, count, lo, hi, spacing, src=ft.src, key=key)
    noncoop = ft.integer("noncooperative", 0, ge=0, le=count)
    uncontrolled = ft.integer("uncontrolled", 0, ge=0, le=count)
    et = ft.table("safe_ellipse")
    ellipse = None
    if et is not None:
        et.expect(FLEET_ELLIPSE_KEYS)
        minor = et.number("semi_minor", gt=0.0)
        margin = et.number("major_margin", 1.0, ge=0.0)
        center = et.vector("center", (2,), default=(math.nan, math.nan))  # NaN: each agent's midpoint
        et.finish()
        ellipse = FleetEllipse(minor, margin, None if math.isnan(center[0]) else (center[0], center[1]))
    params = ft.raw("robot_params", {})
    ft.finish()
    return fleet_agent_tables(starts, goals, rng, robot=robot, noncooperative=noncoop, uncontrolled=uncontrolled,
                              ellipse=ellipse, robot_params=params)


def fleet_rng(seed: int) -> np.random.Generator:
    """The random stream of one fleet; the reader passes the scene seed + 1000 k for the k-th fleet."""
    return np.random.default_rng(np.random.SeedSequence([seed, _SEED_SALT]))


def antipodal_layout(count: int, radius: float, jitter: float,
                     rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """Starts on a circle of ``radius`` (jittered if ``jitter`` > 0) and their antipodal goals, (n, 2) each."""
    angles = 2 * np.pi * np.arange(count) / count
    starts = radius * np.stack([np.cos(angles), np.sin(angles)], axis=1)
    starts = starts + rng.uniform(-jitter, jitter, size=starts.shape) if jitter > 0 else starts
    # The antipodal agent's start is the goal (even counts); odd counts mirror through the centre.
    goals = np.roll(starts, count // 2, axis=0) if count % 2 == 0 else -starts
    return starts, goals


def random_points(rng: np.random.Generator, count: int, lo: np.ndarray, hi: np.ndarray, spacing: float,
                  *, src: str, key: str) -> np.ndarray:
    """``count`` points in [lo, hi], pairwise at least ``spacing`` apart; SceneError on ``key`` if impossible.

    Accepted points are kept in a grid of cells ``spacing`` wide, so each candidate is
    checked against the 3 x 3 cells around it only (the same decisions as checking every
    accepted point, in O(count) instead of O(count^2))."""
    area = float(np.prod(hi - lo))
    padded = float(np.prod(hi - lo + spacing))
    impossible = (f"cannot place {count} points {spacing:g} m apart in a {area:g} m^2 box: "
                  f"enlarge lo/hi or lower count")
    if count * math.pi * spacing**2 / 4 > PACKING_LIMIT * padded:
        raise SceneError(src, key, impossible)
    pts = np.empty((count, 2))
    cells: dict[tuple[int, int], list[int]] = {}
    s2 = spacing**2
    n = 0
    tries = 0
    while n < count:
        batch = rng.uniform(lo, hi, size=(max(64, count), 2))
        keys = np.floor((batch - lo) / spacing).astype(np.int64)
        for p, (cx, cy) in zip(batch, keys.tolist()):
            ok = True
            for dx in (-1, 0, 1):
                for dy in (-1, 0, 1):
                    for idx in cells.get((cx + dx, cy + dy), ()):
                        q = pts[idx]
                        if (q[0] - p[0]) ** 2 + (q[1] - p[1]) ** 2 < s2:
                            ok = False
                            break
                    if not ok:
                        break
                if not ok:
                    break
            if ok:
                pts[n] = p
                cells.setdefault((cx, cy), []).append(n)
                n += 1
                if n == count:
                    break
        tries += 1
        if tries > 200 or (tries > 20 and count > 1000):
            raise SceneError(src, key, impossible)
    return pts


def fleet_agent_tables(starts: np.ndarray, goals: np.ndarray, rng: np.random.Generator, *, robot: str,
                       noncooperative: int, uncontrolled: int, ellipse: FleetEllipse | None,
                       robot_params: Any) -> list[dict[str, Any]]:
    """One ``[[agents]]`` table per start/goal pair (``robot``: a kind, or "mixed" to alternate).

    ``robot_params`` is copied into every table as given (the agent reader checks it)."""
    count = len(starts)
    # Which agents carry the flags: spread over the fleet (deterministic, seed-dependent).
    order = rng.permutation(count)
    noncoop_set = set(order[:noncooperative].tolist())
    uncontrolled_set = set(order[noncooperative:noncooperative + uncontrolled].tolist()) \
        if noncooperative + uncontrolled <= count else set(order[-uncontrolled:].tolist())
    agents = []
    for i in range(count):
        kind = robot if robot != "mixed" else (HOLONOMIC if i % 2 == 0 else DIFFDRIVE)
        s, g = starts[i], goals[i]
        yaw = math.atan2(g[1] - s[1], g[0] - s[0])
        a: dict[str, Any] = {"robot": kind, "start": [float(s[0]), float(s[1]), yaw], "goal": [float(g[0]), float(g[1])]}
        if robot_params:
            a["robot_params"] = copy.deepcopy(robot_params)
        if i in noncoop_set:
            a["cooperative"] = False
        if i in uncontrolled_set:
            a["avoids_agents"] = False
        if ellipse is not None:
            c = (s + g) / 2 if ellipse.center is None else np.array(ellipse.center)
            axis = g - s
            ang = math.atan2(axis[1], axis[0]) if np.linalg.norm(axis) > 0 else 0.0
            u = np.array([math.cos(ang), math.sin(ang)])
            half = max(abs(float(np.dot(s - c, u))), abs(float(np.dot(g - c, u))))
            a["safe_set"] = {"ellipse": {"center": [float(c[0]), float(c[1])],
                                         "semi_axes": [half + ellipse.major_margin, ellipse.semi_minor], "angle": ang}}
        agents.append(a)
    return agents
