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

The tables are read and checked with the scene (``scene/reader.py``, into
:class:`~ftcbf_mj.scene.FaultSpec`); this module only applies them.
"""

from __future__ import annotations

import numpy as np

from .scene.model import FaultSpec
from .sensing import MODEL_WORST_CASE, Observations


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
