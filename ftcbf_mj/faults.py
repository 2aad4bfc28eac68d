"""Faults a scene can switch on (``[[faults]]``), injected on the world side of the loop.

Every fault has ``kind``, ``agent`` (index), ``start`` and ``end`` (s; end defaults to the
scene's duration).  Kinds and their extra keys:

* ``dropout``: the agent does not see ``neighbor`` (an index; default: every neighbour);
* ``worst_case``: the agent's estimates sit on the edge of the eps bound, toward it;
* ``delay``: the agent's position estimates are ``steps`` control steps old;
* ``saturate``: the agent's command norm is clipped to ``limit`` m/s (an actuator that
  saturates below what the QP asked for);
* ``dead``: the agent's actuators lose their authority (``gain`` in [0, 1], default 0);
* ``push``: an external force ``force = [fx, fy]`` N on the agent's body (|force| <= 1e5 N).

Uncontrolled traffic is not a fault: it is ``avoids_agents = false`` on an agent.
The controller never sees which fault is on; the recording and the summary do.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from .errors import SceneError
from .sensing import MODEL_WORST_CASE, Observations

MAX_PUSH_N = 1e5  # N: a larger push throws a robot out of any sensible arena in one step
FAULT_KINDS = ("dropout", "worst_case", "delay", "saturate", "dead", "push")
_EXTRA_KEYS = {"dropout": ("neighbor",), "worst_case": (), "delay": ("steps",), "saturate": ("limit",),
               "dead": ("gain",), "push": ("force",)}


@dataclass(frozen=True)
class FaultSpec:
    kind: str
    agent: int
    start: float
    end: float
    neighbor: int | None = None
    steps: int = 0
    limit: float = 0.0
    gain: float = 0.0
    force: tuple[float, float] = (0.0, 0.0)


def parse_faults(raw: Any, src: str, n_agents: int, duration: float) -> tuple[FaultSpec, ...]:
    """Validate ``[[faults]]`` tables; errors name the fault and key."""
    if raw is None:
        return ()
    if not isinstance(raw, list) or not all(isinstance(f, dict) for f in raw):
        raise SceneError(src, "faults", "must be an array of tables ([[faults]])")
    out = []
    for idx, f in enumerate(raw):
        path = f"faults[{idx}]"

        def err(key: str, problem: str) -> SceneError:
            return SceneError(src, f"{path}.{key}", problem)

        kind = f.get("kind")
        if kind not in FAULT_KINDS:
            raise err("kind", f"must be one of {', '.join(FAULT_KINDS)}, got {kind!r}")
        allowed = {"kind", "agent", "start", "end", *_EXTRA_KEYS[kind]}
        for key in f:
            if key not in allowed:
                raise err(key, f"unknown key for a {kind} fault (known: {', '.join(sorted(allowed))})")

        def index(key: str, required: bool) -> int | None:
            if key not in f:
                if required:
                    raise err(key, "missing (an agent index is required)")
                return None
            v = f[key]
            if isinstance(v, bool) or not isinstance(v, int) or not 0 <= v < n_agents:
                raise err(key, f"must be an agent index 0..{n_agents - 1}, got {v!r}")
            return v

        def number(key: str, default: float | None, lo: float | None = None, hi: float | None = None,
                   what: str = "a number") -> float:
            if key not in f and default is None:
                raise err(key, f"missing ({what} is required)")
            v = f.get(key, default)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(float(v)):
                raise err(key, f"must be a finite number, got {v!r}")
            if lo is not None and v < lo:
                raise err(key, f"must be >= {lo:g}, got {v:g}")
            if hi is not None and v > hi:
                raise err(key, f"must be <= {hi:g}, got {v:g}")
            return float(v)

        agent = index("agent", True)
        start = number("start", 0.0, 0.0, duration)
        end = number("end", duration, 0.0)
        if end < start:
            raise err("end", f"must be >= start = {start:g}, got {end:g}")
        spec = FaultSpec(kind=kind, agent=agent, start=start, end=end)
        if kind == "dropout":
            nb = index("neighbor", False)
            if nb is not None and nb == agent:
                raise err("neighbor", f"must be another agent than agent = {agent} (an agent does not sense itself)")
            spec = FaultSpec(**{**spec.__dict__, "neighbor": nb})
        elif kind == "delay":
            steps = f.get("steps")
            if isinstance(steps, bool) or not isinstance(steps, int) or not 1 <= steps <= 1000:
                raise err("steps", f"must be an integer 1..1000, got {steps!r}")
            spec = FaultSpec(**{**spec.__dict__, "steps": steps})
        elif kind == "saturate":
            spec = FaultSpec(**{**spec.__dict__, "limit": number("limit", None, 0.0, what="the command norm limit in m/s")})
        elif kind == "dead":
            spec = FaultSpec(**{**spec.__dict__, "gain": number("gain", 0.0, 0.0, 1.0)})
        elif kind == "push":
            force = f.get("force")
            if not isinstance(force, list) or len(force) != 2 or not all(
                    isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(x) for x in force):
                raise err("force", f"must be 2 finite numbers [fx, fy] in N, got {force!r}")
            if math.hypot(*force) > MAX_PUSH_N:
                raise err("force", f"must be at most {MAX_PUSH_N:g} N in magnitude, got {math.hypot(*force):g}")
            spec = FaultSpec(**{**spec.__dict__, "force": (float(force[0]), float(force[1]))})
        out.append(spec)
    return tuple(out)


class FaultInjector:
    """Applies the scene's faults between the world and the controllers; counts what it did."""

    def __init__(self, faults: tuple[FaultSpec, ...], engine, sensor, n_agents: int, control_dt: float):
        self.faults = faults
        self.engine = engine
        self.sensor = sensor
        self.n = n_agents
        self.dt = control_dt
        self.active = np.zeros(len(faults), dtype=bool)
        self.active_steps = np.zeros(len(faults), dtype=np.int64)
        self._base_model = sensor.model.copy()
        self._history: list[np.ndarray] = []
        self._points: np.ndarray | None = None
        self._max_delay = max([f.steps for f in faults if f.kind == "delay"], default=0)

    @classmethod
    def from_scene(cls, scene, engine, sensor) -> "FaultInjector":
        return cls(getattr(scene, "faults", ()), engine, sensor, scene.n_agents, scene.control_dt)

    def _on(self, kind: str):
        return [f for f, a in zip(self.faults, self.active) if a and f.kind == kind]

    def before_step(self, step: int, t: float, points: np.ndarray, events: list, event_cls) -> None:
        """Switch faults on and off at time t; apply the physical ones to the engine."""
        if not self.faults:
            return
        self._points = points
        if self._max_delay:
            self._history.append(points.copy())
            if len(self._history) > self._max_delay + 1:
                self._history.pop(0)
        now = np.array([f.start <= t + 1e-12 < f.end or (f.start == f.end == t) for f in self.faults])
        for idx in np.flatnonzero(now != self.active).tolist():
            f = self.faults[idx]
            state = "on" if now[idx] else "off"
            events.append(event_cls(float(t), step, f.agent, "fault", f"fault {f.kind} {state} for agent_{f.agent}"))
        self.active = now
        self.active_steps += now
        model = self._base_model.copy()
        for f in self._on("worst_case"):
            model[f.agent] = MODEL_WORST_CASE
        self.sensor.model = model
        forces = np.zeros((self.n, 2))
        for f in self._on("push"):
            forces[f.agent] += f.force
        self.engine.apply_external_force(forces)
        gain = np.ones(self.n)
        for f in self._on("dead"):
            gain[f.agent] = f.gain
        self.engine.set_actuator_gain(gain)

    def filter_pairs(self, pairs: np.ndarray) -> np.ndarray:
        drops = self._on("dropout")
        if not drops or pairs.size == 0:
            return pairs
        keep = np.ones(len(pairs), dtype=bool)
        for f in drops:
            m = pairs[:, 0] == f.agent
            if f.neighbor is not None:
                m &= pairs[:, 1] == f.neighbor
            keep &= ~m
        return pairs[keep]

    def corrupt(self, obs: Observations) -> Observations:
        delays = self._on("delay")
        if not delays or not self._history:
            return obs
        for f in delays:
            m = obs.pair_i == f.agent
            if not np.any(m):
                continue
            old = self._history[max(0, len(self._history) - 1 - f.steps)]
            now = self._history[-1]
            j = obs.pair_j[m]
            obs.est_position[m] = obs.est_position[m] - now[j] + old[j]
        return obs

    def actuate(self, command: np.ndarray) -> np.ndarray:
        sats = self._on("saturate")
        if not sats:
            return command
        command = command.copy()
        for f in sats:
            norm = float(np.linalg.norm(command[f.agent]))
            if norm > f.limit:
                command[f.agent] *= f.limit / norm
        return command

    def summary(self) -> dict:
        return {
            "faults": [
                {"kind": f.kind, "agent": f.agent, "start_s": f.start, "end_s": f.end,
                 "active_steps": int(s)} for f, s in zip(self.faults, self.active_steps)
            ]
        }
