"""ORCA (``controller = "orca"``): RVO2's reciprocal velocity obstacles through ``pyrvo``.

``pyrvo`` is optional (``pip install 'ftcbf-mj[bench]'``) and imported when the controller is
built; :func:`pyrvo_missing` tells the CLI and :func:`ftcbf_mj.run` before anything is written.  Every step each agent's RVO position and velocity are set
from the simulated robots, its preferred velocity is the saturated go-to-goal velocity of
:mod:`.base`, and ``do_step`` gives the new velocity, which is the command.  Agent radius
d_s / 2 + l_i (l_i the lookahead, 0 for a holonomic robot, whose collision-free set is then
"no pair closer than d_s"), neighbour distance R_s, time horizon ``horizon``.  ORCA's velocity is a
disc of radius max speed; it is scaled into the input rows (the box of a holonomic robot,
the wheel rows of a diff-drive) when needed.

Obstacles are RVO2 polygons (``addObstacle`` + ``processObstacles``, counter-clockwise):
boxes and polygons as they are, circles by a circumscribed polygon
(:func:`~ftcbf_mj.routing.inflated_corners`), each grown by max_i(R_i - r_i) when an
agent's obstacle inflation R_i (body radius + lookahead + tracking margin, what the
distributed rows keep) exceeds its RVO radius r_i, so ORCA keeps at least what the rows keep.
Agents follow their waypoints (:mod:`.base`).
"""

from __future__ import annotations


import numpy as np

from .. import clock
from ..control import ControlOutput, FleetParams
from ..control.solvers.problem import STATUS_SOLVED
from ..errors import UsageError
from ..obstacles import Circle, Obstacle
from ..routing import inflated_corners
from .base import BaselineController, input_rows, into_input_set


def rvo_polygons(obstacles: tuple[Obstacle, ...], grow: float) -> list[list[tuple[float, float]]]:
    """Each obstacle as the counter-clockwise corners of a convex polygon containing it grown by
    ``grow`` >= 0 m (circles: circumscribed; boxes and polygons exact when ``grow`` = 0)."""
    out = []
    for o in obstacles:
        if grow > 0 or isinstance(o, Circle):
            corners = inflated_corners(o, grow)
        else:
            corners = o.corners()
        out.append([(float(x), float(y)) for x, y in corners])
    return out


INSTALL_HINT = "pip install 'ftcbf-mj[bench]'"  # what a user types, in a checkout or not


def pyrvo_missing() -> str | None:
    """None if pyrvo imports; else the one-line problem and its fix (for a UsageError)."""
    try:
        import pyrvo  # noqa: F401  (optional dependency)
    except ImportError:
        return f"orca needs pyrvo, which is not installed: {INSTALL_HINT}"
    return None


class OrcaController(BaselineController):
    """ORCA (RVO2) through pyrvo, on the simulated robots' controlled points. ``step(obs) -> ControlOutput``."""

    def __init__(self, params: FleetParams, horizon: float = 1.0, max_neighbors: int = 24, k_p: float = 5.0):
        try:
            import pyrvo
        except ImportError as exc:  # optional bench dependency
            raise UsageError("controller", f"orca needs pyrvo, which is not installed: {INSTALL_HINT}") from exc
        super().__init__(params, k_p)
        p = params
        speed = np.minimum(np.where(np.isfinite(p.max_speed), p.max_speed, p.input_limit), p.input_limit)
        self.sim = pyrvo.RVOSimulator(p.control_dt, float(np.max(p.sensing_radius)), max_neighbors, horizon, horizon,
                                      float(np.max(p.safety_distance)) / 2 + float(np.max(p.lookahead)),
                                      float(np.max(speed)))
        self.ids = [self.sim.add_agent((0.0, 0.0)) for _ in range(p.n)]
        radius = p.safety_distance / 2 + p.lookahead
        for i in self.ids:
            self.sim.set_agent_radius(i, float(radius[i]))
            self.sim.set_agent_max_speed(i, float(speed[i]))
        obstacles = p.obstacles.obstacles
        if obstacles:
            grow = float(np.max(np.maximum(p.obstacle_inflation - radius, 0.0)))
            for poly in rvo_polygons(obstacles, grow):
                self.sim.add_obstacle(poly)
            self.sim.process_obstacles()

    def step(self, obs) -> ControlOutput:
        t0 = clock.now()
        p = self.p
        x = obs.own_position
        v_nom, V = self._nominal(x, obs.own_velocity)
        sim = self.sim
        xs, vs, vn = x.tolist(), obs.own_velocity.tolist(), v_nom.tolist()
        for i in self.ids:
            sim.set_agent_position(i, tuple(xs[i]))
            sim.set_agent_velocity(i, tuple(vs[i]))
            sim.set_agent_pref_velocity(i, tuple(vn[i]))
        t1 = clock.now()
        sim.do_step()
        v = np.array([sim.get_agent_velocity(i).to_tuple() for i in self.ids], dtype=float)
        A_in, b_in = input_rows(p, obs.own_heading)
        v = into_input_set(v, A_in, b_in)
        t2 = clock.now()
        z = np.zeros(0, dtype=np.int64)
        return self._output(v, np.full(p.n, STATUS_SOLVED, dtype=np.int64), V, z, z,
                            np.full(p.n, A_in.shape[1]), np.zeros(p.n, np.int64), t0, t1, t2)
