"""Tests for controllers.safety: barrier-certificate filter, exact QP, discrete-time safety."""

import numpy as np
import pytest
from scipy.optimize import minimize

from controllers.safety import (
    SafetyConfig,
    SafetyFilter,
    nearest_points_on_segments,
    segments_from_boxes,
    solve_halfplane_qp,
)

DS_M, DW_M, VMAX_M_S, DT_S = 0.145, 0.0775, 0.5, 1.0 / 30.0


def make_filter(**overrides):
    kwargs = dict(robot_distance_m=DS_M, wall_distance_m=DW_M, max_speed_m_s=VMAX_M_S, dt_s=DT_S)
    kwargs.update(overrides)
    return SafetyFilter(SafetyConfig(**kwargs))


def pair_distances(p):
    d = np.linalg.norm(p[:, None, :] - p[None, :, :], axis=2)
    d[np.diag_indices(len(p))] = np.inf
    return d


def run_holonomic(filt, p, desired, walls=None, steps=240):
    """Zero-order-hold single integrators at 30 Hz; returns the trajectory (steps + 1, M, 2)."""
    traj = [p.copy()]
    for _ in range(steps):
        u = filt.filter(p, desired(p), walls)
        assert np.all(np.linalg.norm(u, axis=1) <= VMAX_M_S * (1 + 1e-12))
        p = p + DT_S * u
        traj.append(p.copy())
    return np.array(traj)


def grid(n_x, n_y, spacing_m, origin=(0.0, 0.0)):
    xs, ys = np.meshgrid(np.arange(n_x) * spacing_m, np.arange(n_y) * spacing_m)
    return np.column_stack((xs.ravel(), ys.ravel())) + np.asarray(origin)


def slsqp_qp(u_hat, normals, offsets):
    res = minimize(
        lambda u: np.sum((u - u_hat) ** 2),
        x0=np.zeros(2),
        jac=lambda u: 2 * (u - u_hat),
        constraints=[{"type": "ineq", "fun": lambda u, n=n, c=c: n @ u - c, "jac": lambda u, n=n: n} for n, c in zip(normals, offsets)],
        method="SLSQP",
        options={"ftol": 1e-13, "maxiter": 500},
    )
    # SLSQP may stop with "positive directional derivative" once it sits on the optimum; accept
    # any stop that is feasible (the comparison with the filter then decides).
    assert np.all(normals @ res.x - offsets >= -1e-8), res.message
    return res.x


def test_qp_matches_slsqp_on_random_instances():
    rng = np.random.default_rng(0)
    R, N = 300, 6
    u_hat = rng.uniform(-1, 1, (R, 2))
    normals = rng.normal(size=(R, N, 2)) * rng.uniform(0.2, 3.0, (R, N, 1))
    offsets = -rng.uniform(0.0, 0.6, (R, N))
    n_live = rng.integers(1, N + 1, R)
    live = np.arange(N)[None, :] < n_live[:, None]
    normals[~live] = 0.0
    offsets[~live] = 0.0
    got, feasible = solve_halfplane_qp(u_hat, normals, offsets)
    assert feasible.all()
    changed = 0
    for r in range(R):
        want = slsqp_qp(u_hat[r], normals[r, live[r]], offsets[r, live[r]])
        np.testing.assert_allclose(got[r], want, atol=1e-6)
        changed += not np.allclose(got[r], u_hat[r])
    assert changed > R // 3  # most instances have active constraints, so this tests the QP


def test_qp_keeps_feasible_u_hat_and_flags_infeasible():
    u_hat = np.array([[0.2, 0.1]])
    out, feasible = solve_halfplane_qp(u_hat, [[[1.0, 0.0]]], [[-1.0]])
    np.testing.assert_array_equal(out, u_hat)
    assert feasible.all()
    # x >= 1 and x <= -1 conflict: least-violating candidate, reported infeasible.
    out, feasible = solve_halfplane_qp(u_hat, [[[1.0, 0.0], [-1.0, 0.0]]], [[1.0, 1.0]])
    assert not feasible[0] and np.all(np.isfinite(out))
    assert abs(out[0, 0]) < 1e-12  # violates both by 1, the least worst violation


def test_filter_matches_slsqp_with_all_constraints():
    rng = np.random.default_rng(5)
    walls = segments_from_boxes([[0.0, -0.12]], [[1.0, 0.02]], [0.1])
    filt = make_filter()
    gamma = filt.config.gamma_1_s
    checked = 0
    for trial in range(20):
        p = np.empty((0, 2))
        while len(p) < 8:  # robots at least Ds apart, Dw off the wall
            cand = rng.uniform([-0.35, 0.0], [0.35, 0.4])
            if (len(p) == 0 or np.min(np.linalg.norm(p - cand, axis=1)) > DS_M * 1.01) and np.min(
                nearest_points_on_segments(cand[None], walls)[1]
            ) > DW_M * 1.01:
                p = np.vstack((p, cand))
        u_hat = rng.uniform(-1, 1, (8, 2))
        u_hat *= (VMAX_M_S * rng.uniform(0.2, 1.0, 8) / np.linalg.norm(u_hat, axis=1))[:, None]
        got = filt.filter(p, u_hat, walls)
        q, _ = nearest_points_on_segments(p, walls)
        for i in range(8):
            normals, offsets = [], []
            for j in range(8):
                if j != i:
                    d = p[i] - p[j]
                    normals.append(d)
                    offsets.append(-gamma * (d @ d - DS_M**2) / 4)
            for k in range(walls.shape[0]):
                e = p[i] - q[i, k]
                normals.append(e)
                offsets.append(-gamma * (e @ e - DW_M**2) / 2)
            want = slsqp_qp(u_hat[i], np.array(normals), np.array(offsets))
            np.testing.assert_allclose(got[i], want, atol=1e-6)
            checked += not np.allclose(want, u_hat[i])
    assert checked > 10


def test_head_on_lines_never_closer_than_ds():
    filt = make_filter()
    left = grid(8, 8, 0.2, origin=(-2.5, -0.7))
    right = grid(8, 8, 0.2, origin=(1.1, -0.7)) + [0.0, 0.01]
    p = np.vstack((left, right))
    heading = np.where(np.arange(128)[:, None] < 64, [VMAX_M_S, 0.0], [-VMAX_M_S, 0.0])
    traj = run_holonomic(filt, p, lambda p: heading, steps=240)
    gaps = np.array([pair_distances(x).min() for x in traj])
    assert gaps.min() >= DS_M - 1e-9
    assert gaps.min() < DS_M * 1.1  # the groups really were pressed together
    assert filt.last_active_count > 0


def test_crowd_rush_keeps_ds_and_discrete_barrier_decay():
    filt = make_filter()
    crowd = grid(8, 8, DS_M * 1.05, origin=(-0.5, -0.5))
    angles = np.linspace(0, 2 * np.pi, 64, endpoint=False)
    ring = np.column_stack((2.5 * np.cos(angles), 2.5 * np.sin(angles)))
    p = np.vstack((crowd, ring))
    centre = crowd.mean(axis=0)

    def rush(p):
        to_centre = centre - p
        return VMAX_M_S * to_centre / np.linalg.norm(to_centre, axis=1, keepdims=True)

    traj = run_holonomic(filt, p, rush, steps=200)
    gamma = filt.config.gamma_1_s
    for before, after in zip(traj[:-1], traj[1:]):
        h0 = pair_distances(before) ** 2 - DS_M**2
        h1 = pair_distances(after) ** 2 - DS_M**2
        finite = np.isfinite(h0)
        assert np.all(h1[finite] >= (1 - gamma * DT_S) * h0[finite] - 1e-9)
    assert min(pair_distances(x).min() for x in traj) >= DS_M - 1e-9


def test_driving_into_walls_keeps_dw():
    filt = make_filter()
    # Square arena of thin walls plus one box obstacle in the middle.
    walls = segments_from_boxes(
        [[0.0, 2.0], [0.0, -2.0], [2.0, 0.0], [-2.0, 0.0], [0.0, 0.0]],
        [[2.0, 0.05], [2.0, 0.05], [0.05, 2.0], [0.05, 2.0], [0.3, 0.3]],
        [0.0, 0.0, 0.0, 0.0, 0.4],
    )
    p = grid(16, 8, 0.2, origin=(-1.6, -1.9))
    p = p[np.min(nearest_points_on_segments(p, walls)[1], axis=1) > DW_M * 1.2]
    rng = np.random.default_rng(2)
    angles = rng.uniform(0, 2 * np.pi, len(p))
    heading = VMAX_M_S * np.column_stack((np.cos(angles), np.sin(angles)))
    traj = run_holonomic(filt, p, lambda p: heading, walls=walls, steps=300)
    wall_gap = min(nearest_points_on_segments(x, walls)[1].min() for x in traj)
    assert DW_M - 1e-9 <= wall_gap < DW_M * 1.1
    assert min(pair_distances(x).min() for x in traj) >= DS_M - 1e-9
    inside = np.abs(traj[-1]) < 2.0 - 0.05
    assert inside.all()  # nobody tunnelled through the arena walls


def test_unconstrained_robots_unchanged():
    filt = make_filter()
    p = grid(6, 6, 1.0)
    rng = np.random.default_rng(9)
    u = rng.uniform(-0.3, 0.3, p.shape)
    out = filt.filter(p, u, segments_from_boxes([[20.0, 20.0]], [[1.0, 1.0]], [0.0]))
    np.testing.assert_array_equal(out, u)
    assert filt.last_active_count == 0
    # Two robots closing in: only those two are changed.
    p2 = np.vstack((p, [[10.0, 10.0], [10.0 + DS_M * 1.02, 10.0]]))
    u2 = np.vstack((u, [[0.4, 0.0], [-0.4, 0.0]]))
    out2 = filt.filter(p2, u2)
    np.testing.assert_array_equal(out2[:36], u)
    assert filt.last_active_count == 2
    assert out2[36, 0] < 0.4 and out2[37, 0] > -0.4


def test_speed_bound_scales_down():
    filt = make_filter()
    out = filt.filter([[0.0, 0.0], [5.0, 0.0]], [[3.0, 4.0], [0.1, 0.0]])
    np.testing.assert_allclose(out, [[0.3, 0.4], [0.1, 0.0]])


def test_disabled_filter_is_identity():
    filt = make_filter(enabled=False)
    p = np.array([[0.0, 0.0], [0.01, 0.0], [0.02, 0.0]])
    u = np.array([[5.0, 0.0], [-5.0, 0.0], [0.0, 3.0]])
    out = filt.filter(p, u, segments_from_boxes([[0.0, 0.0]], [[1.0, 1.0]], [0.0]))
    np.testing.assert_array_equal(out, u)
    assert out is not u


def test_segments_from_boxes_outline():
    seg = segments_from_boxes([[1.0, 2.0]], [[0.5, 0.25]], [0.0])
    assert seg.shape == (4, 2, 2)
    corners = seg[:, 0, :]
    np.testing.assert_allclose(corners, [[1.5, 2.25], [0.5, 2.25], [0.5, 1.75], [1.5, 1.75]])
    np.testing.assert_allclose(seg[:, 1, :], np.roll(corners, -1, axis=0))
    rotated = segments_from_boxes([[0.0, 0.0]], [[1.0, 0.0]], [np.pi / 2])
    np.testing.assert_allclose(rotated[0, 0], [0.0, 1.0], atol=1e-12)


def test_nearest_points_on_segments():
    seg = np.array([[[0.0, 0.0], [1.0, 0.0]]])
    q, d = nearest_points_on_segments([[0.5, 2.0], [-1.0, 0.0], [3.0, 4.0]], seg)
    np.testing.assert_allclose(q[:, 0], [[0.5, 0.0], [0.0, 0.0], [1.0, 0.0]])
    np.testing.assert_allclose(d[:, 0], [2.0, 1.0, np.hypot(2.0, 4.0)])


@pytest.mark.parametrize(
    "overrides",
    [
        dict(gamma=100.0),  # gamma dt > 1: not safe in discrete time
        dict(sensing_range_m=0.15),  # shorter than the activation distance
        dict(robot_distance_m=0.0),
        dict(neighbours=0),
        dict(max_speed_m_s=-1.0),
    ],
)
def test_config_validation(overrides):
    with pytest.raises(ValueError):
        make_filter(**overrides)


def test_input_validation():
    filt = make_filter()
    with pytest.raises(ValueError):
        filt.filter(np.zeros((3, 2)), np.zeros((2, 2)))
    with pytest.raises(ValueError):
        filt.filter(np.zeros((3, 2)), np.full((3, 2), np.nan))
    with pytest.raises(ValueError):
        filt.filter(np.zeros((3, 2)), np.zeros((3, 2)), walls=np.zeros((2, 4)))


def test_derived_parameters_follow_replace():
    from dataclasses import replace

    cfg = SafetyConfig(robot_distance_m=DS_M, wall_distance_m=DW_M, max_speed_m_s=VMAX_M_S, dt_s=DT_S)
    assert cfg.gamma is None and cfg.gamma_1_s == pytest.approx(0.5 / DT_S)
    assert cfg.range_m == pytest.approx(1.5 * cfg.activation_distance_m())
    slower = replace(cfg, dt_s=0.1, max_speed_m_s=2.0)  # re-derived, so still valid
    assert slower.gamma_1_s == pytest.approx(5.0)
    assert slower.range_m > cfg.range_m
    assert replace(cfg, enabled=False).enabled is False
    # At the activation distance a pair constraint's offset is exactly -v_max.
    d = SafetyConfig(robot_distance_m=DS_M, wall_distance_m=1e-3, max_speed_m_s=VMAX_M_S).activation_distance_m()
    assert cfg.gamma_1_s * (d**2 - DS_M**2) / (4 * d) == pytest.approx(VMAX_M_S)
