"""MuJoCo physics for a heterogeneous robot fleet (the only module that imports mujoco).

One ``MjModel`` holds the whole fleet: ``assets/arena.xml`` is the parent ``MjSpec``
and each agent is one attached copy of ``assets/<kind>/robot.xml`` (parameters
overridden from its :class:`~ftcbf_mj.robots.RobotParams`) under the name prefix
``agent_<i>/``. Element names per agent:

* both kinds: body ``agent_<i>/chassis``, chassis geom ``agent_<i>/chassis``, world-axis
  joints ``agent_<i>/slide_x``, ``agent_<i>/slide_y`` and ``agent_<i>/hinge_yaw`` (the
  centre is the start plus the two slides, the heading is the hinge);
* diffdrive: also ``agent_<i>/slide_z`` (the level chassis rides on its wheels), hinges
  ``agent_<i>/left_hinge``, ``agent_<i>/right_hinge``, actuators ``agent_<i>/left``,
  ``agent_<i>/right``;
* holonomic: actuators ``agent_<i>/x``, ``agent_<i>/y``, ``agent_<i>/yaw``.

Index arrays are gathered once at construction, so reading every pose and writing every
actuator is a handful of numpy fancy-indexing operations, whatever N is.

Static obstacles (:mod:`ftcbf_mj.obstacles`, optional) are geoms of the world body named
``obstacle_<k>`` with the arena's ``obstacle`` material, ``OBSTACLE_HEIGHT`` tall from the
floor: a circle is a cylinder, a box a box (rotated about z), a polygon a convex prism mesh
(its corners at z = 0 and z = height).  They carry the chassis collision bits (2/2), so a
robot's chassis touching one is a real contact; wheels (explicit wheel-floor pairs, no collision
bits) never touch them.  Each physics step's chassis-obstacle contacts are logged as (substep, agent,
obstacle).  Without obstacles nothing is added: the model and every trajectory are those of
a fleet without this feature.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Sequence

import mujoco
import numpy as np

from ftcbf_mj.assets_path import arena_xml, robot_xml
from ftcbf_mj.obstacles import Box, Circle, Obstacle, Polygon
from ftcbf_mj.robots import DIFFDRIVE, RobotParams

__all__ = ["MujocoFleet", "SubstepLog", "agent_prefix"]

# Fixed geometry not in RobotParams (m). Documented in assets/README.md.
CHASSIS_HALF_HEIGHT = 0.05
CHASSIS_CENTRE_HEIGHT = 0.08  # above the floor, both kinds: the chassis bands overlap
COM_BEHIND_AXLE = -0.005  # diffdrive centre of mass, x from the axle
LARGE_FLEET = 2000  # robots from which the engine sizes MuJoCo's arena itself
BASE_ARENA_BYTES = 64 << 20
TYRE_HALF_WIDTH = 0.015
OBSTACLE_HEIGHT = 0.4  # m: obstacles rise from the floor well above the chassis band (0.03-0.13 m)
CHASSIS_BITS = 2  # contype = conaffinity of chassis geoms (robot-robot contacts); obstacles share it
WHEELS = ("left_wheel", "right_wheel")  # diffdrive wheel geoms, each touching the floor through an explicit pair


def agent_prefix(i: int) -> str:
    return f"agent_{i}/"


@dataclass
class SubstepLog:
    centres: np.ndarray  # (n_substeps, N, 2) centre position after each substep
    headings: np.ndarray | None  # (n_substeps, N); None when not asked for
    contact_pairs: np.ndarray  # (M, 2) int, unique agent pairs (i < j) whose chassis touched
    # (C, 3) int rows [substep, agent, obstacle]: chassis-obstacle contacts of each physics step
    obstacle_contacts: np.ndarray = field(default_factory=lambda: np.zeros((0, 3), dtype=np.int64))


def _cylinder_inertia(mass: float, radius: float, half_height: float) -> list[float]:
    h = 2.0 * half_height
    ixx = mass * (3.0 * radius**2 + h**2) / 12.0
    return [ixx, ixx, 0.5 * mass * radius**2]


def _set_velocity_gain(act, kv: float) -> None:
    act.gainprm[0] = kv
    act.biasprm[1] = 0.0
    act.biasprm[2] = -kv


def _robot_spec(p: RobotParams) -> mujoco.MjSpec:
    """The robot's MJCF as an MjSpec with the parameters of ``p`` written in."""
    spec = mujoco.MjSpec.from_file(str(robot_xml(p.kind)))
    chassis = spec.body("chassis")
    cgeom = spec.geom("chassis")
    cgeom.size[0] = p.radius
    cgeom.size[1] = CHASSIS_HALF_HEIGHT
    if p.kind == DIFFDRIVE:
        r = p.wheel_radius
        # Body origin = wheel-axle centre, at height r above the floor.
        chassis.pos = [0.0, 0.0, r]
        dz = CHASSIS_CENTRE_HEIGHT - r  # chassis geom centre relative to the axle
        cgeom.pos = [0.0, 0.0, dz]
        chassis.explicitinertial = True
        chassis.mass = p.mass
        chassis.ipos = [COM_BEHIND_AXLE, 0.0, dz]
        chassis.inertia = _cylinder_inertia(p.mass, p.radius, CHASSIS_HALF_HEIGHT)
        spec.geom("heading").pos = [0.6 * p.radius, 0.0, dz + CHASSIS_HALF_HEIGHT + 0.004]
        for side, sign in (("left", 1.0), ("right", -1.0)):
            spec.body(f"{side}_wheel").pos = [0.0, sign * 0.5 * p.track_width, 0.0]
            spec.geom(f"{side}_wheel").size[0] = r
            tyre = spec.geom(f"{side}_tyre")
            tyre.size[0] = r
            tyre.size[1] = TYRE_HALF_WIDTH
            act = spec.actuator(side)
            _set_velocity_gain(act, p.kv)
            act.ctrlrange = [-p.max_wheel_speed, p.max_wheel_speed]
            act.forcerange = [-p.max_wheel_torque, p.max_wheel_torque]
        for name in WHEELS:  # the floor contact is an explicit pair (add_wheel_floor_pairs), not the bits
            spec.geom(name).contype = spec.geom(name).conaffinity = 0
    else:
        chassis.pos = [0.0, 0.0, CHASSIS_CENTRE_HEIGHT]
        cgeom.mass = p.mass
        spec.geom("heading").pos = [0.6 * p.radius, 0.0, CHASSIS_HALF_HEIGHT + 0.004]
        for name in ("x", "y"):
            act = spec.actuator(name)
            _set_velocity_gain(act, p.kv)
            act.forcerange = [-p.max_force, p.max_force]
    return spec


def _yaw_quat(yaw: float) -> list[float]:
    return [float(np.cos(0.5 * yaw)), 0.0, 0.0, float(np.sin(0.5 * yaw))]


def add_wheel_floor_pairs(spec: mujoco.MjSpec, robot_spec: mujoco.MjSpec, prefix: str) -> None:
    """Add one explicit contact pair between the floor and each wheel of the robot named ``prefix``.

    The pair carries what MuJoCo's priority rule gives the wheel's geom-pair contact in
    ``robot.xml`` (the wheel has the higher priority, so its condim, friction, solref and solimp
    win); an explicit pair skips the broadphase, which then only sees chassis and obstacles.
    """
    for name in WHEELS:
        g = robot_spec.geom(name)
        slide, spin, roll = g.friction
        spec.add_pair(geomname1="floor", geomname2=prefix + name, condim=g.condim,
                      friction=[slide, slide, spin, roll, roll], solref=list(g.solref), solimp=list(g.solimp))


def add_obstacles(spec: mujoco.MjSpec, obstacles: Sequence[Obstacle]) -> list[str]:
    """Add each obstacle as a static world geom ``obstacle_<k>`` (module doc); returns the names."""
    names = []
    half = 0.5 * OBSTACLE_HEIGHT
    for k, o in enumerate(obstacles):
        name = f"obstacle_{k}"
        common = dict(name=name, contype=CHASSIS_BITS, conaffinity=CHASSIS_BITS, material="obstacle")
        if isinstance(o, Circle):
            spec.worldbody.add_geom(type=mujoco.mjtGeom.mjGEOM_CYLINDER, size=[o.radius, half, 0.0],
                                    pos=[o.center[0], o.center[1], half], **common)
        elif isinstance(o, Box):
            spec.worldbody.add_geom(type=mujoco.mjtGeom.mjGEOM_BOX, size=[0.5 * o.size[0], 0.5 * o.size[1], half],
                                    pos=[o.center[0], o.center[1], half], quat=_yaw_quat(o.angle), **common)
        elif isinstance(o, Polygon):
            c = o.corners()
            mid = c.mean(axis=0)
            rel = c - mid  # vertices about the geom origin; the geom sits at the corners' mean
            verts = np.concatenate([np.c_[rel, np.zeros(len(c))], np.c_[rel, np.full(len(c), OBSTACLE_HEIGHT)]])
            spec.add_mesh(name=name, uservert=verts.reshape(-1).tolist())
            spec.worldbody.add_geom(type=mujoco.mjtGeom.mjGEOM_MESH, meshname=name, pos=[mid[0], mid[1], 0.0],
                                    **common)
        else:
            raise TypeError(f"obstacles[{k}] is {type(o).__name__}, expected Circle, Box or Polygon")
        names.append(name)
    return names


class MujocoFleet:
    """A fleet of holonomic and differential-drive robots in one MuJoCo model.

    ``starts`` is (N, 3): x, y, yaw of each centre (the wheel-axle centre for diffdrive).
    ``arena_half_extent`` is the floor's half size (m); None sizes it from the starts.
    ``obstacles`` become static geoms (module doc); none by default.
    """

    def __init__(self, robots: Sequence[RobotParams], starts: np.ndarray,
                 physics_dt: float = 0.002, arena_half_extent: float | None = None,
                 obstacles: Sequence[Obstacle] = ()):
        robots = list(robots)
        n = len(robots)
        if n == 0:
            raise ValueError("a fleet needs at least one robot")
        for i, p in enumerate(robots):
            if not isinstance(p, RobotParams):
                raise TypeError(f"robots[{i}] is {type(p).__name__}, expected RobotParams")
        starts = np.asarray(starts, dtype=float)
        if starts.shape != (n, 3):
            raise ValueError(f"starts must have shape ({n}, 3), got {starts.shape}")
        if not np.all(np.isfinite(starts)):
            raise ValueError("starts must be finite")
        if not (np.isfinite(physics_dt) and physics_dt > 0):
            raise ValueError(f"physics_dt must be > 0, got {physics_dt}")
        self.robots: list[RobotParams] = robots
        self.n_agents = n
        self.radii = np.array([p.radius for p in robots])
        self.is_diffdrive = np.array([p.kind == DIFFDRIVE for p in robots])
        self.lookaheads = np.array([p.lookahead for p in robots])
        self._check_overlap(starts[:, :2])

        reach = float(np.max(np.abs(starts[:, :2])) + np.max(self.radii))
        if arena_half_extent is None:
            arena_half_extent = max(10.0, reach + 5.0)
        elif not arena_half_extent > reach:
            raise ValueError(f"arena_half_extent {arena_half_extent} m does not contain every "
                             f"start (needs > {reach:.3f} m)")
        self.arena_half_extent = float(arena_half_extent)

        spec = mujoco.MjSpec.from_file(str(arena_xml()))
        spec.copy_during_attach = True  # must be set on the parent for repeated attach
        spec.option.timestep = physics_dt
        spec.option.integrator = mujoco.mjtIntegrator.mjINT_IMPLICITFAST
        floor = spec.geom("floor")
        floor.size[0] = floor.size[1] = self.arena_half_extent
        self.obstacles: tuple[Obstacle, ...] = tuple(obstacles)
        obstacle_names = add_obstacles(spec, self.obstacles)
        # Robots are attached in groups of about sqrt(N): MjSpec attach costs grow with the
        # size of the parent, so one flat loop of N attaches is quadratic (19 s for N = 1000),
        # the two-level one is not (under 0.5 s with the compile). Inner prefix "<i>/" + outer "agent_" gives
        # the names "agent_<i>/...".
        children: dict[RobotParams, mujoco.MjSpec] = {}
        group_size = max(8, int(np.ceil(np.sqrt(n))))
        for g0 in range(0, n, group_size):
            group = mujoco.MjSpec()
            group.copy_during_attach = True  # else attach_body moves the body out of child
            for i in range(g0, min(n, g0 + group_size)):
                p = robots[i]
                x, y, yaw = starts[i]
                child = children.get(p)
                if child is None:
                    child = children[p] = _robot_spec(p)
                # never pre-rotate: the slide axes must stay world-aligned (the yaw goes in hinge_yaw)
                frame = group.worldbody.add_frame(pos=[x, y, 0.0])
                frame.attach_body(child.body("chassis"), prefix=f"{i}/")
            spec.attach(group, frame=spec.worldbody.add_frame(), prefix="agent_")
        for i, p in enumerate(robots):
            if p.kind == DIFFDRIVE:  # the robot's own spec holds the wheel contact values of robot.xml
                add_wheel_floor_pairs(spec, children[p], agent_prefix(i))
        if n >= LARGE_FLEET:  # MuJoCo's automatic arena size fails to allocate for such fleets
            ngeom = len(spec.geoms)
            spec.memory = BASE_ARENA_BYTES + 2 * ngeom * ngeom  # the broadphase takes about ngeom^2 / 2 bytes
        self.spec = spec
        self.model: mujoco.MjModel = spec.compile()
        self.data: mujoco.MjData = mujoco.MjData(self.model)
        self._gather_indices(starts)
        self.obstacle_geom = np.array([self.model.geom(nm).id for nm in obstacle_names], dtype=np.intp)
        self.geom_obstacle = np.full(self.model.ngeom, -1, dtype=np.intp)
        self.geom_obstacle[self.obstacle_geom] = np.arange(len(obstacle_names))
        self._floor_geom = self.model.geom("floor").id
        self.reset()

    # ------------------------------------------------------------------ construction

    def _check_overlap(self, xy: np.ndarray) -> None:
        """ValueError if any two chassis discs overlap or touch at the start."""
        from scipy.spatial import cKDTree

        pairs = cKDTree(xy).query_pairs(r=2.0 * float(self.radii.max()), output_type="ndarray")
        if len(pairs) == 0:
            return
        i, j = pairs[:, 0], pairs[:, 1]
        dist = np.linalg.norm(xy[i] - xy[j], axis=1)
        bad = dist <= self.radii[i] + self.radii[j]
        if np.any(bad):
            k = int(np.flatnonzero(bad)[0])
            a, b = sorted((int(i[k]), int(j[k])))
            raise ValueError(f"starts of agents {a} and {b} overlap: centre distance "
                             f"{dist[k]:.4f} m <= radii sum {self.radii[a] + self.radii[b]:.4f} m "
                             f"({int(bad.sum())} overlapping pair(s) in all)")

    def _gather_indices(self, starts: np.ndarray) -> None:
        m = self.model
        n = self.n_agents
        jnt = lambda i, name: m.joint(agent_prefix(i) + name)  # noqa: E731
        act = lambda i, name: m.actuator(agent_prefix(i) + name).id  # noqa: E731
        self._px = np.empty(n, dtype=np.intp)  # qpos address of centre x
        self._vx = np.empty(n, dtype=np.intp)  # dof address of centre x velocity
        self._yaw_adr = np.zeros(n, dtype=np.intp)  # hinge_yaw qpos address
        self.ctrl_index = np.empty((n, 2), dtype=np.intp)
        self._wheel_dof = np.zeros((n, 2), dtype=np.intp)
        self._yaw_ctrl = []
        self.chassis_body = np.empty(n, dtype=np.intp)
        chassis_geom = np.empty(n, dtype=np.intp)
        for i, p in enumerate(self.robots):  # construction only, not the hot path
            self.chassis_body[i] = m.body(agent_prefix(i) + "chassis").id
            chassis_geom[i] = m.geom(agent_prefix(i) + "chassis").id
            sx, sy = jnt(i, "slide_x"), jnt(i, "slide_y")
            if sy.qposadr[0] != sx.qposadr[0] + 1:
                raise RuntimeError("slide joints x and y are not adjacent in qpos")
            self._px[i] = sx.qposadr[0]
            self._vx[i] = sx.dofadr[0]
            self._yaw_adr[i] = jnt(i, "hinge_yaw").qposadr[0]
            if p.kind == DIFFDRIVE:
                self.ctrl_index[i] = (act(i, "left"), act(i, "right"))
                self._wheel_dof[i] = (jnt(i, "left_hinge").dofadr[0],
                                      jnt(i, "right_hinge").dofadr[0])
            else:
                self.ctrl_index[i] = (act(i, "x"), act(i, "y"))
                self._yaw_ctrl.append(act(i, "yaw"))
        # centre = qpos[[px, px+1]] + offset (the slides are relative to the start)
        self._pxy = np.stack((self._px, self._px + 1), axis=1)
        self._vxy = np.stack((self._vx, self._vx + 1), axis=1)
        self._offset = starts[:, :2].copy()
        self._dd = np.flatnonzero(self.is_diffdrive)
        self._hinge_idx = self._yaw_adr
        self._wheel_dof_dd = self._wheel_dof[self._dd]
        self._yaw_ctrl = np.asarray(self._yaw_ctrl, dtype=np.intp)
        # geom -> agent (-1 for the floor), and which geoms are chassis collision bodies
        self.geom_agent = np.full(m.ngeom, -1, dtype=np.intp)
        root_agent = np.full(m.nbody, -1, dtype=np.intp)
        root_agent[m.body_rootid[self.chassis_body]] = np.arange(n)
        self.geom_agent[:] = root_agent[m.body_rootid[m.geom_bodyid]]
        self.geom_is_chassis = np.zeros(m.ngeom, dtype=bool)
        self.geom_is_chassis[chassis_geom] = True
        self.chassis_geom = chassis_geom
        # actuator authority for fault injection
        self._act_agent = np.full(m.nu, -1, dtype=np.intp)
        names = [m.actuator(k).name for k in range(m.nu)]
        self._act_agent[:] = [int(s.split("/", 1)[0][len("agent_"):]) for s in names]
        self._kv0 = m.actuator_gainprm[:, 0].copy()
        self._forcerange0 = m.actuator_forcerange.copy()
        self._start_yaw = starts[:, 2].copy()

    # ------------------------------------------------------------------ state

    def reset(self) -> None:
        """Back to the start poses at rest, zero targets, no external forces, full gains."""
        mujoco.mj_resetData(self.model, self.data)
        self.data.qpos[self._hinge_idx] = self._start_yaw
        self.set_actuator_gain(np.ones(self.n_agents))
        mujoco.mj_forward(self.model, self.data)

    @property
    def time(self) -> float:
        return float(self.data.time)

    def centres(self) -> np.ndarray:
        """(N, 2) centre positions read from qpos (current, not one step stale)."""
        return self.data.qpos[self._pxy] + self._offset

    def headings(self) -> np.ndarray:
        """(N,) yaw in (-pi, pi]."""
        return self._headings_of(self.data.qpos)

    def _headings_of(self, qpos: np.ndarray) -> np.ndarray:
        """Yaw of every robot (its hinge_yaw wrapped into (-pi, pi]) from ``qpos`` (nq,), or from
        a stack of them (S, nq) -> (S, N)."""
        return np.angle(np.exp(1j * qpos[..., self._hinge_idx]))

    def centre_velocities(self) -> np.ndarray:
        """(N, 2) world-frame linear velocity of each centre (the slide x, y velocities: the
        body origin, the axle centre for diffdrive)."""
        return self.data.qvel[self._vxy].copy()

    def wheel_speeds(self) -> np.ndarray:
        """(N, 2) wheel joint speeds [left, right] in rad/s (NaN rows for holonomic)."""
        out = np.full((self.n_agents, 2), np.nan)
        out[self._dd] = self.data.qvel[self._wheel_dof_dd]
        return out

    # ------------------------------------------------------------------ inputs

    def set_targets(self, targets: np.ndarray) -> None:
        """(N, 2) velocity targets: holonomic rows world (vx, vy) in m/s, diffdrive rows
        wheel speeds (left, right) in rad/s (MuJoCo clamps those to +-max_wheel_speed)."""
        t = np.asarray(targets, dtype=float)
        if t.shape != (self.n_agents, 2):
            raise ValueError(f"targets must have shape ({self.n_agents}, 2), got {t.shape}")
        if not np.all(np.isfinite(t)):
            raise ValueError("targets must be finite")
        self.data.ctrl[self.ctrl_index] = t

    def apply_external_force(self, forces: np.ndarray) -> None:
        """(N, 2) world-frame force (N) on each chassis at its centre of mass; persists."""
        f = np.asarray(forces, dtype=float)
        if f.shape != (self.n_agents, 2) or not np.all(np.isfinite(f)):
            raise ValueError(f"forces must be finite with shape ({self.n_agents}, 2)")
        self.data.xfrc_applied[self.chassis_body, 0:2] = f

    def set_actuator_gain(self, scale: np.ndarray) -> None:
        """(N,) scale each robot's actuator authority: gain kv and force limit (0 = dead)."""
        s = np.asarray(scale, dtype=float).reshape(-1)
        if s.shape != (self.n_agents,) or not np.all(np.isfinite(s)) or np.any(s < 0):
            raise ValueError(f"scale must be finite, >= 0, with shape ({self.n_agents},)")
        sa = s[self._act_agent]
        m = self.model
        m.actuator_gainprm[:, 0] = self._kv0 * sa
        m.actuator_biasprm[:, 2] = -self._kv0 * sa
        m.actuator_forcerange[:] = self._forcerange0 * sa[:, None]

    # ------------------------------------------------------------------ stepping

    def _any_off_floor(self) -> bool:
        """Whether any current contact is not one with the floor (wheel-floor contacts are always there)."""
        g = self.data.contact.geom[: self.data.ncon]
        return bool(np.any((g[:, 0] != self._floor_geom) & (g[:, 1] != self._floor_geom)))

    def _contact_codes(self) -> np.ndarray:
        d = self.data
        if d.ncon == 0:
            return np.empty(0, dtype=np.intp)
        g = d.contact.geom[: d.ncon]
        keep = self.geom_is_chassis[g[:, 0]] & self.geom_is_chassis[g[:, 1]]
        a = self.geom_agent[g[keep]]
        a = a[a[:, 0] != a[:, 1]]
        lo, hi = np.minimum(a[:, 0], a[:, 1]), np.maximum(a[:, 0], a[:, 1])
        return lo * self.n_agents + hi

    def _obstacle_contacts(self) -> np.ndarray:
        """(C, 2) unique (agent, obstacle) pairs in contact now."""
        d = self.data
        if d.ncon == 0:
            return np.empty((0, 2), dtype=np.intp)
        g = d.contact.geom[: d.ncon]
        ob = self.geom_obstacle[g]  # (ncon, 2)
        ag = self.geom_agent[g]
        first = (ob[:, 0] >= 0) & (ag[:, 1] >= 0)
        second = (ob[:, 1] >= 0) & (ag[:, 0] >= 0)
        pairs = np.concatenate([np.stack([ag[first, 1], ob[first, 0]], axis=1),
                                np.stack([ag[second, 0], ob[second, 1]], axis=1)])
        return np.unique(pairs, axis=0) if len(pairs) else pairs

    def step(self, n_substeps: int, with_headings: bool = True) -> SubstepLog:
        """Run ``n_substeps`` physics steps; log poses after each (headings unless
        ``with_headings`` is False), chassis contacts, and chassis-obstacle contacts per physics step."""
        n_substeps = int(n_substeps)
        if n_substeps < 1:
            raise ValueError("n_substeps must be >= 1")
        m, d = self.model, self.data
        n = self.n_agents
        qpos = np.empty((n_substeps, m.nq))  # one copy per substep; poses are read from it at the end
        codes = []
        hits = []
        with_obstacles = len(self.obstacles) > 0
        step = mujoco.mj_step
        for k in range(n_substeps):
            step(m, d)
            qpos[k] = d.qpos
            if not (d.ncon and self._any_off_floor()):
                continue  # no contacts, or only wheels on the floor: nothing to log
            c = self._contact_codes()
            if c.size:
                codes.append(c)
            if with_obstacles:
                oc = self._obstacle_contacts()
                if len(oc):
                    hits.append(np.concatenate([np.full((len(oc), 1), k, dtype=np.intp), oc], axis=1))
        centres = qpos[:, self._pxy] + self._offset
        headings = self._headings_of(qpos) if with_headings else None
        if codes:
            u = np.unique(np.concatenate(codes))
            pairs = np.stack((u // n, u % n), axis=1).astype(np.intp)
        else:
            pairs = np.empty((0, 2), dtype=np.intp)
        obstacle_contacts = np.concatenate(hits).astype(np.int64) if hits else np.zeros((0, 3), dtype=np.int64)
        return SubstepLog(centres=centres, headings=headings, contact_pairs=pairs,
                          obstacle_contacts=obstacle_contacts)
