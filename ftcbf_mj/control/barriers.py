"""User-defined barriers and goal sets: extension points that enter QP (11) as rows.

A :class:`Barrier` is any ``h(x) <= 0`` safe set of one agent's controlled point,
given by its value and gradient (vectorised over points).  It enters the QP exactly
like the built-in safe set (11d): ``grad h . v + delta h <= 0`` with its own slack
``delta`` in ``[0, slack_max]``.  A :class:`GoalSet` replaces the default disc goal:
its value is the CLF ``V`` of row (11c).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable, Sequence

import numpy as np

from ..errors import SceneError

ValueFn = Callable[[np.ndarray], np.ndarray]  # (M, 2) -> (M,)
GradFn = Callable[[np.ndarray], np.ndarray]  # (M, 2) -> (M, 2)


@dataclass(frozen=True)
class Barrier:
    """A safe set ``{x : value(x) <= 0}`` for the agents in ``agents`` (None = every agent)."""

    name: str
    value: ValueFn
    gradient: GradFn
    agents: Sequence[int] | None = None
    shape: dict | None = None  # optional drawing hint for the recording, e.g. {"circle": (cx, cy, r)}


@dataclass(frozen=True)
class GoalSet:
    """A goal set ``{x : value(x) <= 0}`` for one agent; ``value`` is its CLF V (units of your choice)."""

    agent: int
    value: ValueFn
    gradient: GradFn
    name: str = "goal"


def circle_obstacle(name: str, center: Sequence[float], radius: float, agents: Sequence[int] | None = None) -> Barrier:
    """Keep controlled points out of a disc: h(x) = r^2 - ||x - c||^2 <= 0."""
    c = np.asarray(center, dtype=float).reshape(2)
    r = float(radius)
    if not (np.all(np.isfinite(c)) and np.isfinite(r) and r > 0):
        raise SceneError("", f"circle_obstacle {name!r}", "center must be 2 finite numbers and radius > 0")

    def value(x: np.ndarray) -> np.ndarray:
        d = np.atleast_2d(x) - c
        return r * r - np.sum(d * d, axis=1)

    def gradient(x: np.ndarray) -> np.ndarray:
        return -2.0 * (np.atleast_2d(x) - c)

    return Barrier(name=name, value=value, gradient=gradient, agents=agents, shape={"circle": (c[0], c[1], r)})


def halfplane(name: str, normal: Sequence[float], offset: float, agents: Sequence[int] | None = None) -> Barrier:
    """Keep controlled points on the side ``n . x <= offset`` (a wall; two make a corridor)."""
    n = np.asarray(normal, dtype=float).reshape(2)
    norm = float(np.linalg.norm(n))
    if not np.isfinite(norm) or norm == 0 or not np.isfinite(offset):
        raise SceneError("", f"halfplane {name!r}", "normal must be a non-zero finite 2-vector and offset finite")
    n = n / norm
    off = float(offset) / norm

    def value(x: np.ndarray) -> np.ndarray:
        return np.atleast_2d(x) @ n - off

    def gradient(x: np.ndarray) -> np.ndarray:
        return np.broadcast_to(n, np.atleast_2d(x).shape).copy()

    return Barrier(name=name, value=value, gradient=gradient, agents=agents, shape={"halfplane": (n[0], n[1], off)})
