"""Tests for controllers.point_offset: the exact single-integrator to unicycle mapping."""

import numpy as np
import pytest

from controllers.point_offset import control_points, unicycle_from_wheels, wheel_speeds

OFFSET_M, WHEEL_R_M, TRACK_M = 0.05, 0.016, 0.09


def unicycle_arc(pose, v, omega, dt):
    """Exact pose after holding (v, omega) for dt (straight line when omega is ~0)."""
    x, y, th = pose.T
    straight = np.abs(omega) < 1e-12
    w = np.where(straight, 1.0, omega)
    dx = np.where(straight, v * np.cos(th) * dt, v / w * (np.sin(th + omega * dt) - np.sin(th)))
    dy = np.where(straight, v * np.sin(th) * dt, -v / w * (np.cos(th + omega * dt) - np.cos(th)))
    return np.column_stack((x + dx, y + dy, th + omega * dt))


def test_control_points_formula():
    poses = np.array([[1.0, 2.0, 0.0], [0.0, 0.0, np.pi / 2], [-1.0, 1.0, np.pi]])
    np.testing.assert_allclose(control_points(poses, 0.1), [[1.1, 2.0], [0.0, 0.1], [-1.1, 1.0]], atol=1e-12)


def test_control_point_moves_at_commanded_velocity():
    rng = np.random.default_rng(0)
    poses = np.column_stack((rng.uniform(-1, 1, (20, 2)), rng.uniform(-np.pi, np.pi, 20)))
    u = rng.uniform(-0.2, 0.2, (20, 2))
    start = control_points(poses, OFFSET_M)
    dt, steps = 1e-4, 5000  # 0.5 s of fine steps, wheel speeds recomputed each step
    q = poses.copy()
    for _ in range(steps):
        w = wheel_speeds(q, u, OFFSET_M, WHEEL_R_M, TRACK_M, max_wheel_rad_s=1e6)
        v, omega = unicycle_from_wheels(w, WHEEL_R_M, TRACK_M)
        q = unicycle_arc(q, v, omega, dt)
    moved = control_points(q, OFFSET_M) - start
    np.testing.assert_allclose(moved, u * dt * steps, atol=2e-4)


def test_instantaneous_point_velocity_is_exact():
    rng = np.random.default_rng(1)
    poses = np.column_stack((rng.uniform(-1, 1, (10, 2)), rng.uniform(-np.pi, np.pi, 10)))
    u = rng.uniform(-1, 1, (10, 2))
    v, omega = unicycle_from_wheels(wheel_speeds(poses, u, OFFSET_M, WHEEL_R_M, TRACK_M, 1e9), WHEEL_R_M, TRACK_M)
    h = 1e-7
    rate = (control_points(unicycle_arc(poses, v, omega, h), OFFSET_M) - control_points(poses, OFFSET_M)) / h
    np.testing.assert_allclose(rate, u, atol=1e-5)


def test_wheel_law_and_inverse():
    poses = np.array([[0.0, 0.0, 0.0]])
    w = wheel_speeds(poses, [[0.1, 0.05]], OFFSET_M, WHEEL_R_M, TRACK_M, 1e3)
    v, omega = 0.1, 0.05 / OFFSET_M
    np.testing.assert_allclose(w, [[(v - omega * TRACK_M / 2) / WHEEL_R_M, (v + omega * TRACK_M / 2) / WHEEL_R_M]])
    v_back, omega_back = unicycle_from_wheels(w, WHEEL_R_M, TRACK_M)
    np.testing.assert_allclose([v_back[0], omega_back[0]], [v, omega])


def test_saturation_keeps_curvature_and_bound_and_leaves_others():
    rng = np.random.default_rng(2)
    poses = np.column_stack((rng.uniform(-1, 1, (50, 2)), rng.uniform(-np.pi, np.pi, 50)))
    u = rng.uniform(-2, 2, (50, 2))
    u[:10] *= 1e-3  # slow robots: must stay unsaturated
    free = wheel_speeds(poses, u, OFFSET_M, WHEEL_R_M, TRACK_M, 1e9)
    limit = 20.0
    capped = wheel_speeds(poses, u, OFFSET_M, WHEEL_R_M, TRACK_M, limit)
    assert np.abs(capped).max() <= limit * (1 + 1e-12)
    assert np.abs(free).max() > limit  # the test does exercise saturation
    np.testing.assert_array_equal(capped[:10], free[:10])
    # One factor per robot: the wheel ratio, hence the curvature omega / v, is unchanged.
    scale = capped / free
    np.testing.assert_allclose(scale[:, 0], scale[:, 1], rtol=1e-12)
    v_f, w_f = unicycle_from_wheels(free, WHEEL_R_M, TRACK_M)
    v_c, w_c = unicycle_from_wheels(capped, WHEEL_R_M, TRACK_M)
    np.testing.assert_allclose(w_c * v_f, w_f * v_c, rtol=1e-9, atol=1e-12)


def test_zero_velocity_gives_zero_wheels():
    w = wheel_speeds(np.zeros((3, 3)), np.zeros((3, 2)), OFFSET_M, WHEEL_R_M, TRACK_M, 10.0)
    np.testing.assert_array_equal(w, np.zeros((3, 2)))


@pytest.mark.parametrize(
    "poses, velocities, offset",
    [
        (np.zeros((3, 2)), np.zeros((3, 2)), OFFSET_M),
        (np.zeros((3, 3)), np.zeros((2, 2)), OFFSET_M),
        (np.zeros((3, 3)), np.zeros((3, 2)), 0.0),
        (np.zeros((3, 3)), np.zeros((3, 2)), -0.1),
        (np.full((3, 3), np.nan), np.zeros((3, 2)), OFFSET_M),
    ],
)
def test_validation(poses, velocities, offset):
    with pytest.raises(ValueError):
        wheel_speeds(poses, velocities, offset, WHEEL_R_M, TRACK_M, 10.0)


def test_validation_of_geometry_and_control_points():
    with pytest.raises(ValueError):
        control_points(np.zeros((2, 3)), 0.0)
    with pytest.raises(ValueError):
        wheel_speeds(np.zeros((2, 3)), np.zeros((2, 2)), OFFSET_M, 0.0, TRACK_M, 10.0)
    with pytest.raises(ValueError):
        wheel_speeds(np.zeros((2, 3)), np.zeros((2, 2)), OFFSET_M, WHEEL_R_M, TRACK_M, 0.0)
    with pytest.raises(ValueError):
        unicycle_from_wheels(np.zeros((2, 3)), WHEEL_R_M, TRACK_M)
