"""MuJoCo fleet engine: model building, names, tracking, contacts, determinism, limits."""

import mujoco
import numpy as np
import pytest

from ftcbf_mj import robots as rb
from ftcbf_mj.engines.mujoco_engine import MujocoFleet, SubstepLog
from ftcbf_mj.robots import DIFFDRIVE, HOLONOMIC, default_params

HOL = default_params(HOLONOMIC)
DD = default_params(DIFFDRIVE)
CTRL_DT, SUB = 0.01, 5  # control period 0.01 s over physics_dt 0.002


def grid_starts(n, spacing=1.0, seed=0):
    rng = np.random.default_rng(seed)
    side = int(np.ceil(np.sqrt(n)))
    ij = np.stack(np.unravel_index(np.arange(n), (side, side)), axis=1).astype(float)
    xy = (ij - (side - 1) / 2) * spacing
    return np.c_[xy, rng.uniform(-np.pi, np.pi, n)]


@pytest.mark.parametrize("n", [1, 2, 200])
def test_builds_mixed_fleets(n):
    robots = [DD if i % 3 else HOL for i in range(n)]
    starts = grid_starts(n)
    f = MujocoFleet(robots, starts)
    assert f.n_agents == n
    assert f.model.opt.timestep == 0.002
    assert f.model.opt.integrator == mujoco.mjtIntegrator.mjINT_IMPLICITFAST
    np.testing.assert_allclose(f.centres(), starts[:, :2], atol=1e-12)
    np.testing.assert_allclose(f.headings(), np.angle(np.exp(1j * starts[:, 2])), atol=1e-12)
    log = f.step(3)
    assert isinstance(log, SubstepLog)
    assert log.centres.shape == (3, n, 2) and log.headings.shape == (3, n)
    assert log.contact_pairs.shape == (0, 2)
    # at rest, nothing moves (diffdrive settles on its wheels by well under a millimetre)
    np.testing.assert_allclose(log.centres[-1], starts[:, :2], atol=1e-3)


def test_names_are_predictable():
    f = MujocoFleet([HOL, DD, HOL], grid_starts(3))
    m = f.model
    for i in (0, 2):
        assert m.body(f"agent_{i}/chassis").id == f.chassis_body[i]
        for a in ("x", "y", "yaw"):
            m.actuator(f"agent_{i}/{a}")
        for j in ("slide_x", "slide_y", "hinge_yaw"):
            m.joint(f"agent_{i}/{j}")
    assert m.body("agent_1/chassis").id == f.chassis_body[1]
    for a in ("left", "right"):
        assert m.actuator(f"agent_1/{a}").trntype == mujoco.mjtTrn.mjTRN_JOINT
    for j in ("slide_x", "slide_y", "slide_z", "hinge_yaw", "left_hinge", "right_hinge"):
        m.joint(f"agent_1/{j}")
    m.geom("agent_1/chassis")
    m.geom("floor")
    assert f.ctrl_index[1].tolist() == [m.actuator("agent_1/left").id, m.actuator("agent_1/right").id]


def test_parameter_overrides_reach_the_model():
    big = default_params(DIFFDRIVE, radius=0.3, wheel_radius=0.1, track_width=0.4,
                         max_wheel_speed=15.0, mass=6.0)
    f = MujocoFleet([big, HOL], np.array([[0, 0, 0], [2, 0, 0]]))
    m = f.model
    assert m.geom("agent_0/chassis").size[0] == pytest.approx(0.3)
    assert m.geom("agent_0/left_wheel").size[0] == pytest.approx(0.1)
    assert m.body("agent_0/left_wheel").pos[1] - m.body("agent_0/right_wheel").pos[1] == pytest.approx(0.4)
    assert m.actuator("agent_0/left").ctrlrange[1] == pytest.approx(15.0)
    assert m.body("agent_0/chassis").mass[0] == pytest.approx(6.0)
    assert m.body("agent_1/chassis").mass[0] == pytest.approx(HOL.mass)


def test_overlapping_starts_raise():
    with pytest.raises(ValueError, match="overlap"):
        MujocoFleet([HOL, DD], np.array([[0, 0, 0], [0.3, 0, 0]]))
    with pytest.raises(ValueError):
        MujocoFleet([HOL], np.zeros((2, 3)))
    with pytest.raises(ValueError):
        MujocoFleet([HOL], np.array([[30.0, 0, 0]]), arena_half_extent=10.0)


def drive_point(fleet, ufun, duration):
    """Drive every diffdrive robot's controlled point with u(t) (N, 2) through the
    near-identity map; return q samples at the control instants and the commands."""
    n = int(round(duration / CTRL_DT))
    qs, us, wmax = [], [], 0.0
    l = fleet.lookaheads
    for k in range(n):
        th, c = fleet.headings(), fleet.centres()
        u = ufun(k * CTRL_DT)
        qs.append(rb.controlled_points(c, th, l))
        us.append(u)
        v, w = rb.point_velocity_to_unicycle(u, th, l)
        fleet.set_targets(rb.unicycle_to_wheels(v, w, DD.wheel_radius, DD.track_width))
        fleet.step(SUB)
        wmax = max(wmax, float(np.nanmax(np.abs(fleet.wheel_speeds()))))
    return np.array(qs), np.array(us), wmax


@pytest.mark.parametrize("case", ["constant", "turning"])
def test_diffdrive_controlled_point_tracks_u(case):
    if case == "constant":
        def ufun(t):  # 0.5 s ramp from rest, then constant 1 m/s at 37 deg off the heading
            return np.array([[0.8, 0.6]]) * min(1.0, t / 0.5)
    else:
        def ufun(t):  # 1 m/s, direction turning at 0.5 rad/s
            return np.array([[np.cos(0.5 * t), np.sin(0.5 * t)]]) * min(1.0, t / 0.5)
    f = MujocoFleet([DD], np.array([[0.0, 0.0, 0.0]]))
    qs, us, wmax = drive_point(f, ufun, 3.0)
    qdot = np.diff(qs[:, 0], axis=0) / CTRL_DT
    err = np.linalg.norm(qdot - us[:-1, 0], axis=1)
    t = np.arange(len(err)) * CTRL_DT
    settled = t >= 1.0
    print(f"\ndiffdrive point tracking ({case}): |dq/dt - u| transient max {err[~settled].max():.4f} m/s, "
          f"settled mean {err[settled].mean():.4f} max {err[settled].max():.4f} m/s; "
          f"max wheel speed {wmax:.2f} rad/s")
    assert err[settled].max() < 0.02
    assert err.max() < 0.4
    assert wmax <= DD.max_wheel_speed


def test_holonomic_tracks_10_mps_step():
    f = MujocoFleet([HOL, HOL], np.array([[0.0, 0.0, 0.0], [3.0, 0.0, 1.0]]))
    target = np.array([[10.0, 10.0], [10.0, -10.0]])
    f.set_targets(target)
    n = 50  # 100 ms at 2 ms
    vel = np.empty((n, 2, 2))
    for k in range(n):
        f.step(1)
        vel[k] = f.centre_velocities()
    err = np.abs(vel - target).max(axis=(1, 2))
    t_ms = (np.arange(n) + 1) * 2.0
    t5 = t_ms[np.argmax(err < 0.5)]
    t1 = t_ms[np.argmax(err < 0.1)]
    print(f"\nholonomic 10 m/s per-axis step from rest: error {err[4]:.3f} m/s at 10 ms, "
          f"{err[9]:.3f} at 20 ms, {err[14]:.4f} at 30 ms; within 5 % after {t5:.0f} ms, "
          f"within 1 % after {t1:.0f} ms")
    assert t5 <= 20.0 and t1 <= 30.0
    # reversal -10 -> +10 (a 20 m/s swing) within 5 % in 30 ms
    f.set_targets(-target)
    log = f.step(15)
    assert np.abs(f.centre_velocities() + target).max() < 0.5
    # yaw is held: heading unchanged
    np.testing.assert_allclose(log.headings[-1], [0.0, 1.0], atol=1e-9)


def test_holonomic_step_position_matches_commanded_integral():
    """The whole-period displacement lag of a 10 m/s step is a few centimetres."""
    f = MujocoFleet([HOL], np.array([[0.0, 0.0, 0.0]]))
    f.set_targets(np.array([[10.0, 0.0]]))
    log = f.step(50)  # 0.1 s
    lag = 10.0 * 0.1 - log.centres[-1, 0, 0]
    print(f"\nholonomic position lag behind an ideal integrator after a 10 m/s step: {lag * 100:.2f} cm")
    assert 0 < lag < 0.05


def test_collision_produces_contact_pairs():
    # agent 0 (holonomic) and 2 (diffdrive) collide; agent 1 is far away
    f = MujocoFleet([HOL, HOL, DD], np.array([[-1.0, 0.0, 0.0], [0.0, 5.0, 0.0], [0.0, 0.0, np.pi]]))
    f.set_targets(np.array([[2.0, 0.0], [0.0, 0.0], [0.0, 0.0]]))
    pairs = np.empty((0, 2), dtype=int)
    for _ in range(60):
        log = f.step(SUB)
        pairs = np.unique(np.r_[pairs, log.contact_pairs], axis=0)
    assert pairs.tolist() == [[0, 2]]
    # and two holonomic robots pushed head-on
    f = MujocoFleet([HOL, HOL], np.array([[-0.5, 0.0, 0.0], [0.5, 0.0, 0.0]]))
    f.set_targets(np.array([[1.0, 0.0], [-1.0, 0.0]]))
    log = f.step(200)
    assert log.contact_pairs.tolist() == [[0, 1]]
    assert log.contact_pairs.dtype.kind == "i"


def _scripted_run():
    robots = [HOL, DD, DD, HOL]
    f = MujocoFleet(robots, np.array([[0, 0, 0], [1.0, 0, 0.3], [0, 1.0, -0.2], [1.0, 1.0, 0]]))
    rng = np.random.default_rng(7)
    out = []
    for k in range(40):
        t = np.c_[rng.uniform(-2, 2, 4), rng.uniform(-2, 2, 4)]
        t[[1, 2]] *= 8.0  # wheel speeds
        f.set_targets(t)
        if k == 10:
            f.apply_external_force(np.array([[5.0, 0], [0, 3.0], [0, 0], [0, 0]]))
        log = f.step(SUB)
        out.append(log.centres)
        out.append(log.headings[..., None])
    return np.concatenate([a.reshape(-1) for a in out]), f.data.qpos.copy()


def test_runs_are_bit_identical():
    a, qa = _scripted_run()
    b, qb = _scripted_run()
    assert a.tobytes() == b.tobytes() and qa.tobytes() == qb.tobytes()


@pytest.mark.parametrize("mode", ["wheel_steps", "point_velocity"])
def test_wheel_speeds_stay_within_limit(mode):
    """Commands within the limits keep the simulated wheel speeds within max_wheel_speed.

    wheel_steps: a new random full-range wheel command (with reversals) every 0.15 s.
    point_velocity: u at the isotropic speed (the largest speed feasible in every direction,
    so the commanded wheel speeds touch the limit), its direction turning at up to 2 rad/s,
    mapped through the near-identity map every control period.
    """
    n = 6
    f = MujocoFleet([DD] * n, grid_starts(n, spacing=1.5, seed=3))
    f.step(50)
    rng = np.random.default_rng(5)
    speed = rb.isotropic_point_speed(DD)
    ang, omega = rng.uniform(0, 2 * np.pi, n), rng.uniform(-2, 2, n)
    wmax = slip = 0.0
    for k in range(300):
        if mode == "wheel_steps":
            if k % 15 == 0:
                cmd = rng.choice([-1.0, 1.0], (n, 2)) * rng.uniform(0.5, 1.0, (n, 2)) * DD.max_wheel_speed
        else:
            ang = ang + omega * CTRL_DT
            u = speed * np.c_[np.cos(ang), np.sin(ang)] * min(1.0, k / 30)
            v, w = rb.point_velocity_to_unicycle(u, f.headings(), DD.lookahead)
            cmd = rb.unicycle_to_wheels(v, w, DD.wheel_radius, DD.track_width)
            assert np.abs(cmd).max() <= DD.max_wheel_speed * (1 + 1e-9)
        f.set_targets(cmd)
        for _ in range(SUB):
            f.step(1)
            ws = f.wheel_speeds()
            wmax = max(wmax, float(np.abs(ws).max()))
            # longitudinal slip: wheel-kinematic forward speed against the body's
            v_kin, _ = rb.wheels_to_unicycle(ws, DD.wheel_radius, DD.track_width)
            th, vel = f.headings(), f.centre_velocities()
            slip = max(slip, float(np.abs(v_kin - (np.cos(th) * vel[:, 0] + np.sin(th) * vel[:, 1])).max()))
    print(f"\nwheel limit ({mode}): max |wheel speed| {wmax:.3f} rad/s (limit {DD.max_wheel_speed}), "
          f"max longitudinal slip {slip:.3f} m/s")
    assert wmax <= DD.max_wheel_speed * 1.005
    zz = f.data.xmat[f.chassis_body][:, 8]  # robots stayed upright
    assert np.all(zz > 0.99)


def test_fault_injection():
    f = MujocoFleet([HOL, HOL], np.array([[0, 0, 0], [2.0, 0, 0]]))
    f.set_actuator_gain(np.array([1.0, 0.0]))  # agent 1 dead
    f.set_targets(np.array([[1.0, 0.0], [1.0, 0.0]]))
    f.step(50)
    v = f.centre_velocities()
    assert v[0, 0] == pytest.approx(1.0, abs=1e-3) and np.all(v[1] == 0.0)
    f.apply_external_force(np.array([[0.0, 0.0], [0.0, 3.0]]))  # 1 m/s^2 on the dead robot
    f.step(50)
    assert f.centre_velocities()[1, 1] == pytest.approx(0.1, rel=0.02)
    f.set_actuator_gain(np.ones(2))
    f.apply_external_force(np.zeros((2, 2)))
    f.step(50)
    np.testing.assert_allclose(f.centre_velocities(), [[1.0, 0.0], [1.0, 0.0]], atol=1e-3)


def test_centres_are_not_stale_and_velocities_match():
    f = MujocoFleet([DD, HOL], np.array([[0, 0, 0.4], [2.0, 0, 0]]))
    f.set_targets(np.array([[10.0, 12.0], [1.0, -0.5]]))
    f.step(100)
    c0 = f.centres()
    v = f.centre_velocities()
    f.step(1)
    c1 = f.centres()
    np.testing.assert_allclose((c1 - c0) / 0.002, v, atol=0.02)
    # centres() is the body origin now (xpos after kinematics), not the stale one
    mujoco.mj_kinematics(f.model, f.data)
    np.testing.assert_allclose(f.data.xpos[f.chassis_body][:, :2], c1, atol=1e-12)


@pytest.mark.parametrize("kind", [HOLONOMIC, DIFFDRIVE])
def test_robot_xml_is_a_real_model_matching_the_defaults(kind):
    """assets/<kind>/robot.xml loads on its own and documents the default parameters."""
    from ftcbf_mj.assets_path import arena_xml, robot_xml

    mujoco.MjModel.from_xml_path(str(arena_xml()))
    m = mujoco.MjModel.from_xml_path(str(robot_xml(kind)))
    p = default_params(kind)
    assert m.geom("chassis").size[0] == pytest.approx(p.radius)
    assert m.body("chassis").mass[0] == pytest.approx(p.mass)
    if kind == DIFFDRIVE:
        assert m.geom("left_wheel").size[0] == pytest.approx(p.wheel_radius)
        assert m.body("left_wheel").pos[1] - m.body("right_wheel").pos[1] == pytest.approx(p.track_width)
        a = m.actuator("left")
        assert a.ctrlrange[1] == pytest.approx(p.max_wheel_speed)
        assert a.forcerange[1] == pytest.approx(p.max_wheel_torque)
    else:
        a = m.actuator("x")
        assert a.forcerange[1] == pytest.approx(p.max_force)
    assert a.gainprm[0] == pytest.approx(p.kv)
    # and the engine's rebuilt copy is identical for default parameters
    f = MujocoFleet([p], np.zeros((1, 3)))
    fa = f.model.actuator("agent_0/" + a.name)
    np.testing.assert_allclose(fa.gainprm[:3], a.gainprm[:3])
    np.testing.assert_allclose(fa.biasprm[:3], a.biasprm[:3])
    np.testing.assert_allclose(fa.forcerange, a.forcerange)
    for name in ("chassis", "left_wheel") if kind == DIFFDRIVE else ("chassis",):
        g, fg = m.geom(name), f.model.geom("agent_0/" + name)
        for attr in ("size", "pos", "friction", "priority", "condim", "solref"):
            np.testing.assert_allclose(getattr(fg, attr), getattr(g, attr), err_msg=f"{name}.{attr}")
    if kind == DIFFDRIVE:  # wheel-floor contacts are explicit pairs carrying the wheel's contact values
        assert f.model.npair == 2
        for k, name in enumerate(("left_wheel", "right_wheel")):
            g, fg = m.geom(name), f.model.geom("agent_0/" + name)
            assert (fg.contype, fg.conaffinity) == (0, 0)
            pr = f.model.pair(k)
            assert {pr.geom1[0], pr.geom2[0]} == {f.model.geom("floor").id, fg.id}
            assert pr.dim[0] == g.condim[0]
            np.testing.assert_allclose(pr.friction, [g.friction[0], g.friction[0], g.friction[1],
                                                     g.friction[2], g.friction[2]])
            np.testing.assert_allclose(pr.solref, g.solref)
            np.testing.assert_allclose(pr.solimp, g.solimp)
    else:
        np.testing.assert_array_equal([fg.contype, fg.conaffinity], [g.contype, g.conaffinity])
    np.testing.assert_allclose(f.model.dof_armature[-m.nv:], m.dof_armature)
    np.testing.assert_allclose(f.model.body_inertia[1:], m.body_inertia[1:], rtol=1e-4)  # XML rounds
    np.testing.assert_allclose(f.model.body_ipos[1:], m.body_ipos[1:], atol=1e-12)


def test_diffdrive_point_step_response():
    """Unramped steps of u from rest: acceleration-limited by the wheel torque limit."""
    rows = []
    for name, u0 in [("1 m/s forward", [1.0, 0.0]), ("2 m/s forward", [2.0, 0.0]),
                     ("1 m/s backward", [-1.0, 0.0]), ("1 m/s at 45 deg", [0.7071, 0.7071]),
                     ("0.5 m/s lateral", [0.0, 0.5])]:
        f = MujocoFleet([DD], np.zeros((1, 3)))
        f.step(50)
        u = np.array([u0])
        qs, _, wmax = drive_point(f, lambda t: u, 1.5)
        err = np.linalg.norm(np.diff(qs[:, 0], axis=0) / CTRL_DT - u[0], axis=1)
        speed = np.linalg.norm(u)
        t5 = (np.argmax(err < 0.05 * speed) + 1) * CTRL_DT * 1e3
        t1 = (np.argmax(err < 0.01 * speed) + 1) * CTRL_DT * 1e3
        lag = np.linalg.norm(qs[-1, 0] - qs[0, 0] - u[0] * CTRL_DT * (len(qs) - 1))
        rows.append(f"  {name:16s} within 5 % {t5:4.0f} ms, 1 % {t1:4.0f} ms, position lag {lag:.3f} m")
        assert err[-20:].max() < 0.01 * speed + 0.002
        assert t5 <= 500 * max(1.0, speed)
        assert wmax <= DD.max_wheel_speed * 1.005
    print("\ndiffdrive step response of the controlled point:\n" + "\n".join(rows))
