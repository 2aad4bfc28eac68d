"""Robot parameters and the planar kinematic maps the controller needs (pure numpy).

Two kinds of robot:

* ``HOLONOMIC``: a planar single integrator; its control ``u`` is the world-frame
  velocity of its centre (``lookahead`` = 0).
* ``DIFFDRIVE``: a unicycle (differential drive). The controller steers the point
  ``q = p + l [cos th, sin th]`` a distance ``l = lookahead`` ahead of the wheel-axle
  centre ``p``. With ``[v, w] = diag(1, 1/l) R(th)^T u`` the point moves exactly with
  ``dq/dt = u`` (near-identity diffeomorphism, see docs/controller-math). Wheel speeds
  are linear in ``u`` at fixed ``th``, so wheel-speed limits are linear rows on ``u``.

Every function is vectorised over N agents: per-agent parameters may be arrays of shape
(N,) or scalars (broadcast). No MuJoCo import here: the engine lives in
``ftcbf_mj.engines.mujoco_engine``. Default physical parameters are documented in
``assets/README.md`` and match the MJCF files in ``assets/``.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np

HOLONOMIC = "holonomic"
DIFFDRIVE = "diffdrive"
ROBOT_KINDS = (HOLONOMIC, DIFFDRIVE)

__all__ = [
    "HOLONOMIC",
    "DIFFDRIVE",
    "ROBOT_KINDS",
    "RobotParams",
    "default_params",
    "controlled_points",
    "point_velocity_to_unicycle",
    "unicycle_to_wheels",
    "wheels_to_unicycle",
    "unicycle_to_point_velocity",
    "wheel_limit_rows",
    "box_rows",
    "max_point_speed",
    "isotropic_point_speed",
]


@dataclass(frozen=True)
class RobotParams:
    """Physical parameters of one robot (SI units). Hashable: the engine caches models by it."""

    kind: str  # HOLONOMIC or DIFFDRIVE
    radius: float  # m, chassis collision radius (robot-robot contact body)
    mass: float  # kg, chassis
    lookahead: float  # m, controlled point ahead of the wheel axle (diffdrive; 0.0 holonomic)
    wheel_radius: float  # m (diffdrive)
    track_width: float  # m (diffdrive), distance between the two wheel contact points
    max_wheel_speed: float  # rad/s (diffdrive), |w_L|, |w_R| <= this
    max_wheel_torque: float  # N m (diffdrive), actuator forcerange
    max_force: float  # N (holonomic), slide actuator forcerange
    kv: float  # velocity-actuator gain (N m s/rad for wheels, N s/m for slides)

    def __post_init__(self) -> None:
        if self.kind not in ROBOT_KINDS:
            raise ValueError(f"unknown robot kind {self.kind!r}; expected one of {ROBOT_KINDS}")
        for f in dataclasses.fields(self):
            if f.name == "kind":
                continue
            val = getattr(self, f.name)
            if not np.isfinite(val) or val < 0:
                raise ValueError(f"RobotParams.{f.name} must be finite and >= 0, got {val!r}")
        if self.radius <= 0 or self.mass <= 0 or self.kv <= 0:
            raise ValueError("RobotParams radius, mass and kv must be > 0")
        if self.kind == DIFFDRIVE:
            for name in ("lookahead", "wheel_radius", "track_width", "max_wheel_speed",
                         "max_wheel_torque"):
                if getattr(self, name) <= 0:
                    raise ValueError(f"diffdrive RobotParams.{name} must be > 0")
            if self.wheel_radius >= self.radius or self.track_width / 2 >= self.radius:
                raise ValueError("diffdrive wheels must fit inside the chassis radius "
                                 "(wheel_radius < radius and track_width/2 < radius)")
        else:
            if self.lookahead != 0.0:
                raise ValueError("holonomic RobotParams.lookahead must be 0.0")
            if self.max_force <= 0:
                raise ValueError("holonomic RobotParams.max_force must be > 0")


_DEFAULTS: dict[str, dict[str, float]] = {
    # Keep in sync with assets/holonomic/robot.xml and assets/README.md.
    HOLONOMIC: dict(
        radius=0.2,
        mass=3.0,
        lookahead=0.0,
        wheel_radius=0.0,
        track_width=0.0,
        max_wheel_speed=0.0,
        max_wheel_torque=0.0,
        max_force=3000.0,  # 10 m/s step in ~20 ms (paper scene: |u_k| <= 10 m/s)
        kv=900.0,  # mass / kv = 3.3 ms velocity time constant
    ),
    # Keep in sync with assets/diffdrive/robot.xml and assets/README.md.
    DIFFDRIVE: dict(
        radius=0.2,
        mass=4.0,
        lookahead=0.1,
        wheel_radius=0.08,
        track_width=0.30,
        max_wheel_speed=25.0,  # 2.0 m/s top speed
        max_wheel_torque=0.6,  # ~3 m/s^2 peak acceleration, well inside the friction limit
        max_force=0.0,
        kv=5.0,
    ),
}


def default_params(kind: str, **overrides: float) -> RobotParams:
    """Default parameters of a robot kind, with keyword overrides.

    Raises ValueError for an unknown kind or an unknown override name (named in the message).
    """
    if kind not in _DEFAULTS:
        raise ValueError(f"unknown robot kind {kind!r}; expected one of {ROBOT_KINDS}")
    values = dict(_DEFAULTS[kind])
    for key, val in overrides.items():
        if key not in values:
            raise ValueError(
                f"unknown RobotParams override {key!r}; valid names: {sorted(values)}")
        values[key] = float(val)
    return RobotParams(kind=kind, **values)


# --------------------------------------------------------------------------- kinematics


def _headings(headings) -> np.ndarray:
    return np.asarray(headings, dtype=float).reshape(-1)


def controlled_points(centres, headings, lookahead) -> np.ndarray:
    """(N, 2) controlled points q = p + l [cos th, sin th]."""
    p = np.asarray(centres, dtype=float).reshape(-1, 2)
    th = _headings(headings)
    l = np.broadcast_to(np.asarray(lookahead, dtype=float), th.shape)
    return p + l[:, None] * np.stack((np.cos(th), np.sin(th)), axis=1)


def _positive_lookahead(lookahead, shape) -> np.ndarray:
    l = np.broadcast_to(np.asarray(lookahead, dtype=float), shape)
    if np.any(~(l > 0)):
        raise ValueError("lookahead must be > 0 for the unicycle maps (holonomic agents use u directly)")
    return l


def point_velocity_to_unicycle(u, headings, lookahead) -> tuple[np.ndarray, np.ndarray]:
    """(v, w), each (N,): [v, w] = diag(1, 1/l) R(th)^T u, so that dq/dt = u exactly."""
    u = np.asarray(u, dtype=float).reshape(-1, 2)
    th = _headings(headings)
    l = _positive_lookahead(lookahead, th.shape)
    c, s = np.cos(th), np.sin(th)
    v = c * u[:, 0] + s * u[:, 1]
    w = (-s * u[:, 0] + c * u[:, 1]) / l
    return v, w


def unicycle_to_point_velocity(v, w, headings, lookahead) -> np.ndarray:
    """(N, 2) dq/dt = R(th) diag(1, l) [v, w] (inverse of point_velocity_to_unicycle)."""
    th = _headings(headings)
    v = np.broadcast_to(np.asarray(v, dtype=float), th.shape)
    w = np.broadcast_to(np.asarray(w, dtype=float), th.shape)
    l = np.broadcast_to(np.asarray(lookahead, dtype=float), th.shape)
    c, s = np.cos(th), np.sin(th)
    lw = l * w
    return np.stack((c * v - s * lw, s * v + c * lw), axis=1)


def unicycle_to_wheels(v, w, wheel_radius, track_width) -> np.ndarray:
    """(N, 2) wheel speeds [left, right] in rad/s: w_R = (v + w b/2)/r, w_L = (v - w b/2)/r."""
    v = np.atleast_1d(np.asarray(v, dtype=float))
    w = np.atleast_1d(np.asarray(w, dtype=float))
    v, w = np.broadcast_arrays(v, w)
    r = np.asarray(wheel_radius, dtype=float)
    half_b = 0.5 * np.asarray(track_width, dtype=float)
    return np.stack(((v - w * half_b) / r, (v + w * half_b) / r), axis=-1)


def wheels_to_unicycle(wheels, wheel_radius, track_width) -> tuple[np.ndarray, np.ndarray]:
    """(v, w) from (N, 2) wheel speeds [left, right] (inverse of unicycle_to_wheels)."""
    wh = np.asarray(wheels, dtype=float).reshape(-1, 2)
    r = np.asarray(wheel_radius, dtype=float)
    b = np.asarray(track_width, dtype=float)
    v = 0.5 * r * (wh[:, 0] + wh[:, 1])
    w = r * (wh[:, 1] - wh[:, 0]) / b
    return v, w


def _wheel_matrix(headings, lookahead, wheel_radius, track_width) -> np.ndarray:
    """(N, 2, 2) matrix M with [w_L, w_R] = M u at the given headings."""
    th = _headings(headings)
    l = _positive_lookahead(lookahead, th.shape)
    r = np.broadcast_to(np.asarray(wheel_radius, dtype=float), th.shape)
    k = np.broadcast_to(0.5 * np.asarray(track_width, dtype=float), th.shape) / l
    c, s = np.cos(th), np.sin(th)
    # v = c ux + s uy ; w b/2 = k (-s ux + c uy)
    m = np.empty(th.shape + (2, 2))
    m[:, 0, 0] = c + k * s  # left:  (v - w b/2) / r
    m[:, 0, 1] = s - k * c
    m[:, 1, 0] = c - k * s  # right: (v + w b/2) / r
    m[:, 1, 1] = s + k * c
    return m / r[:, None, None]


def wheel_limit_rows(headings, lookahead, wheel_radius, track_width,
                     max_wheel_speed) -> tuple[np.ndarray, np.ndarray]:
    """Linear rows A u <= b meaning |w_L|, |w_R| <= max_wheel_speed at the current headings.

    Returns A (N, 4, 2) and b (N, 4); row order: +w_L, -w_L, +w_R, -w_R.
    """
    m = _wheel_matrix(headings, lookahead, wheel_radius, track_width)
    n = m.shape[0]
    a = np.empty((n, 4, 2))
    a[:, 0] = m[:, 0]
    a[:, 1] = -m[:, 0]
    a[:, 2] = m[:, 1]
    a[:, 3] = -m[:, 1]
    wmax = np.broadcast_to(np.asarray(max_wheel_speed, dtype=float), (n,))
    b = np.repeat(wmax[:, None], 4, axis=1)
    return a, b


def box_rows(limit, n: int | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Rows A u <= b meaning |u_x| <= limit, |u_y| <= limit.

    ``limit`` is a scalar or (N,); a scalar gives N = 1 unless ``n`` is given.
    Returns A (N, 4, 2) and b (N, 4); row order: +u_x, -u_x, +u_y, -u_y.
    """
    lim = np.atleast_1d(np.asarray(limit, dtype=float)).reshape(-1)
    if n is not None:
        lim = np.broadcast_to(lim, (n,))
    a_one = np.array([[1.0, 0.0], [-1.0, 0.0], [0.0, 1.0], [0.0, -1.0]])
    a = np.broadcast_to(a_one, (lim.shape[0], 4, 2)).copy()
    b = np.repeat(lim[:, None], 4, axis=1)
    return a, b


def _diamond_axes(params: RobotParams) -> tuple[float, float]:
    """Half-axes of the diffdrive input set in body coordinates (forward, lateral).

    |w_L|, |w_R| <= w_max  <=>  |v| + |w| b/2 <= r w_max  <=>  |u_f|/a + |u_l|/c <= 1
    with a = r w_max, c = 2 l r w_max / b (u_f = v, u_l = l w).
    """
    a = params.wheel_radius * params.max_wheel_speed
    c = 2.0 * params.lookahead * a / params.track_width
    return a, c


def max_point_speed(params: RobotParams, box_limit: float | None = None) -> float:
    """Largest speed the controlled point can reach in its best direction (an upper bound
    on ||dq/dt|| under the robot's limits, e.g. for guard distances).

    Diffdrive: max(r w_max, 2 l r w_max / b) (the wheel-limit diamond's far vertex).
    Holonomic: the model has no speed limit of its own; with ``box_limit`` (the QP's
    |u_x|, |u_y| <= box_limit) it is sqrt(2) box_limit, else inf.
    """
    if params.kind == DIFFDRIVE:
        return float(max(_diamond_axes(params)))
    return float(np.sqrt(2.0) * box_limit) if box_limit is not None else float("inf")


def speed_toward(params: RobotParams, box_limit: float, direction: np.ndarray) -> float:
    """Largest speed of the controlled point along the unit ``direction`` (the speed toward a goal).

    Holonomic: the box |u_x|, |u_y| <= box_limit allows box_limit / max(|e_x|, |e_y|) along e.
    Diffdrive: the wheel-limit diamond's far vertex (:func:`max_point_speed`), since the robot
    can turn to face any direction.
    """
    if params.kind == DIFFDRIVE:
        return max_point_speed(params, box_limit)
    e = np.asarray(direction, dtype=float)
    return float(box_limit / max(float(np.max(np.abs(e))), 1e-12))


def isotropic_point_speed(params: RobotParams, box_limit: float | None = None) -> float:
    """Speed the controlled point can reach in every direction (inscribed circle of the
    input set). Diffdrive: a c / sqrt(a^2 + c^2); holonomic: box_limit (or inf)."""
    if params.kind == DIFFDRIVE:
        a, c = _diamond_axes(params)
        return float(a * c / np.hypot(a, c))
    return float(box_limit) if box_limit is not None else float("inf")
