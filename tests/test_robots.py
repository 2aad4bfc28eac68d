"""Kinematic maps of ftcbf_mj.robots: finite differences, inverses, limit rows."""

import numpy as np
import pytest

from ftcbf_mj import robots as rb
from ftcbf_mj.robots import DIFFDRIVE, HOLONOMIC, default_params

RNG = np.random.default_rng(1234)


def test_defaults_and_overrides():
    h = default_params(HOLONOMIC)
    d = default_params(DIFFDRIVE)
    assert h.kind == HOLONOMIC and h.lookahead == 0.0
    assert d.kind == DIFFDRIVE and d.lookahead > 0
    assert default_params(DIFFDRIVE, lookahead=0.15).lookahead == 0.15
    assert hash(d) == hash(default_params(DIFFDRIVE))  # usable as a cache key
    with pytest.raises(ValueError, match="bogus"):
        default_params(DIFFDRIVE, bogus=1.0)
    with pytest.raises(ValueError, match="tricycle"):
        default_params("tricycle")
    with pytest.raises(ValueError):
        default_params(HOLONOMIC, lookahead=0.1)
    with pytest.raises(ValueError):
        default_params(DIFFDRIVE, lookahead=0.0)
    # top speed in the documented 1.5-2.5 m/s band
    assert 1.5 <= d.wheel_radius * d.max_wheel_speed <= 2.5


def test_controlled_points_and_jacobian_by_finite_differences():
    n = 50
    p = RNG.normal(size=(n, 2))
    th = RNG.uniform(-np.pi, np.pi, n)
    l = RNG.uniform(0.05, 0.3, n)
    v = RNG.normal(size=n)
    w = RNG.normal(size=n)
    q = rb.controlled_points(p, th, l)
    np.testing.assert_allclose(q, p + l[:, None] * np.c_[np.cos(th), np.sin(th)])
    # dq/dt along the unicycle flow, by central differences
    h = 1e-6
    def flow(sign):
        pp = p + sign * h * v[:, None] * np.c_[np.cos(th), np.sin(th)]
        return rb.controlled_points(pp, th + sign * h * w, l)
    qdot_fd = (flow(+1) - flow(-1)) / (2 * h)
    np.testing.assert_allclose(rb.unicycle_to_point_velocity(v, w, th, l), qdot_fd, atol=1e-7)


def test_point_velocity_map_is_exact_inverse():
    n = 64
    th = RNG.uniform(-np.pi, np.pi, n)
    l = RNG.uniform(0.05, 0.3, n)
    u = RNG.normal(scale=2.0, size=(n, 2))
    v, w = rb.point_velocity_to_unicycle(u, th, l)
    assert v.shape == (n,) and w.shape == (n,)
    np.testing.assert_allclose(rb.unicycle_to_point_velocity(v, w, th, l), u, atol=1e-12)
    # scalar lookahead broadcasts
    v2, w2 = rb.point_velocity_to_unicycle(u, th, 0.1)
    np.testing.assert_allclose(rb.unicycle_to_point_velocity(v2, w2, th, 0.1), u, atol=1e-12)
    with pytest.raises(ValueError):
        rb.point_velocity_to_unicycle(u, th, 0.0)


def test_integrated_unicycle_point_moves_with_u():
    """Integrate the unicycle kinematics with (v, w) from u: q(t) follows the integral of u."""
    n = 8
    p = RNG.normal(size=(n, 2))
    th = RNG.uniform(-np.pi, np.pi, n)
    l = 0.1
    dt, steps = 1e-4, 2000
    q0 = rb.controlled_points(p, th, l)
    integral = np.zeros((n, 2))
    for k in range(steps):
        t = k * dt
        u = np.c_[np.cos(3 * t + np.arange(n)), np.sin(2 * t - np.arange(n))]
        v, w = rb.point_velocity_to_unicycle(u, th, l)
        # RK2 midpoint on (p, th) with u frozen over the step
        thm = th + 0.5 * dt * w
        p = p + dt * v[:, None] * np.c_[np.cos(thm), np.sin(thm)]
        th = th + dt * w
        integral += dt * u
    q1 = rb.controlled_points(p, th, l)
    np.testing.assert_allclose(q1 - q0, integral, atol=1e-4)


def test_wheel_maps_inverse():
    n = 32
    v, w = RNG.normal(size=n), RNG.normal(size=n)
    r, b = 0.08, 0.3
    wh = rb.unicycle_to_wheels(v, w, r, b)
    assert wh.shape == (n, 2)
    np.testing.assert_allclose(wh[:, 1], (v + w * b / 2) / r)
    np.testing.assert_allclose(wh[:, 0], (v - w * b / 2) / r)
    v2, w2 = rb.wheels_to_unicycle(wh, r, b)
    np.testing.assert_allclose(v2, v, atol=1e-12)
    np.testing.assert_allclose(w2, w, atol=1e-12)


def _wheels_from_u(u, th, p):
    v, w = rb.point_velocity_to_unicycle(u, th, p.lookahead)
    return rb.unicycle_to_wheels(v, w, p.wheel_radius, p.track_width)


def test_wheel_limit_rows_match_wheel_speeds():
    p = default_params(DIFFDRIVE)
    n = 4000
    th = RNG.uniform(-np.pi, np.pi, n)
    u = RNG.uniform(-3, 3, size=(n, 2))
    A, b = rb.wheel_limit_rows(th, p.lookahead, p.wheel_radius, p.track_width, p.max_wheel_speed)
    assert A.shape == (n, 4, 2) and b.shape == (n, 4)
    lhs = np.einsum("nij,nj->ni", A, u)
    wheels = _wheels_from_u(u, th, p)
    # rows are exactly +-w_L, +-w_R
    np.testing.assert_allclose(lhs, np.c_[wheels[:, 0], -wheels[:, 0], wheels[:, 1], -wheels[:, 1]],
                               atol=1e-9)
    ok = np.all(lhs <= b, axis=1)
    wmax = np.max(np.abs(wheels), axis=1)
    assert ok.any() and (~ok).any()
    assert np.all(wmax[ok] <= p.max_wheel_speed + 1e-9)
    assert np.all(wmax[~ok] > p.max_wheel_speed)


def test_max_and_isotropic_point_speed_agree_with_rows():
    p = default_params(DIFFDRIVE)
    vmax = rb.max_point_speed(p)
    viso = rb.isotropic_point_speed(p)
    assert viso < vmax
    n = 720
    th = RNG.uniform(-np.pi, np.pi, n)
    ang = np.linspace(0, 2 * np.pi, n, endpoint=False)
    d = np.c_[np.cos(ang), np.sin(ang)]
    A, b = rb.wheel_limit_rows(th, p.lookahead, p.wheel_radius, p.track_width, p.max_wheel_speed)
    # largest feasible speed along each direction d: min over rows with a.d > 0 of b / a.d
    ad = np.einsum("nij,nj->ni", A, d)
    with np.errstate(divide="ignore"):
        s = np.min(np.where(ad > 0, b / ad, np.inf), axis=1)
    assert s.max() <= vmax + 1e-9 and s.max() > 0.99 * vmax
    assert s.min() >= viso - 1e-9 and s.min() < 1.01 * viso
    assert rb.max_point_speed(default_params(HOLONOMIC)) == np.inf
    assert rb.max_point_speed(default_params(HOLONOMIC), box_limit=10) == pytest.approx(10 * np.sqrt(2))


def test_box_rows():
    lim = np.array([1.0, 10.0, 2.5])
    A, b = rb.box_rows(lim)
    assert A.shape == (3, 4, 2) and b.shape == (3, 4)
    u = RNG.uniform(-12, 12, size=(3000, 2))
    for k in range(3):
        inside = np.all(u @ A[k].T <= b[k], axis=1)
        np.testing.assert_array_equal(inside, np.all(np.abs(u) <= lim[k], axis=1))
    A1, b1 = rb.box_rows(10.0, n=5)
    assert A1.shape == (5, 4, 2) and np.all(b1 == 10.0)
