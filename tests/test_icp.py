"""ICP scan registration: kernels against slow references, known transforms, outliers."""

from __future__ import annotations

import math

import numpy as np
import pytest
from test_fusion_helpers import CORRIDOR, make_laser, scan_at

from slamcore.fusion import _icp_kernels as K
from slamcore.fusion.config import IcpConfig
from slamcore.fusion.icp import prepare_points, prepare_scan, register
from slamcore.geometry import compose, inverse, transform_points
from slamcore.types import Pose2D

LASER = make_laser(1000)


def _prepared(pose, config, noise=0.01, seed=0, segments=None, laser=LASER):
    rng = np.random.default_rng(seed)
    kwargs = {} if segments is None else {"segments": segments}
    return prepare_scan(scan_at(pose, laser, noise=noise, rng=rng, **kwargs), laser.mount, config)


def _motion_error(result_pose, truth):
    """Translation (m) and rotation (rad) error of an estimated increment."""
    err = compose(inverse(np.asarray(truth, float)), result_pose)
    return math.hypot(err[0], err[1]), abs(err[2])


# ---------------------------------------------------------------- kernels vs references
def test_grid_nearest_matches_brute_force_including_far_and_outside_queries() -> None:
    rng = np.random.default_rng(3)
    points = np.ascontiguousarray(rng.uniform(-4, 4, (500, 2)))
    queries = rng.uniform(-6, 6, (300, 2))
    cell, max_dist = 0.3, 1.0
    min_x, min_y, nx, ny, starts, order = K.grid_build(points, cell)
    for q in queries:
        index, d2 = K.grid_nearest(
            q[0], q[1], points, min_x, min_y, nx, ny, cell, starts, order, max_dist
        )
        dist2 = np.sum((points - q) ** 2, axis=1)
        best = int(np.argmin(dist2))
        if dist2[best] < max_dist**2:
            assert index == best and d2 == pytest.approx(dist2[best])
        else:
            assert index == -1


def test_grid_build_puts_every_point_in_its_own_cell_once() -> None:
    rng = np.random.default_rng(4)
    points = np.ascontiguousarray(rng.uniform(-2, 3, (200, 2)))
    min_x, min_y, nx, ny, starts, order = K.grid_build(points, 0.5)
    assert sorted(order.tolist()) == list(range(200))
    cells = ((points[:, 0] - min_x) // 0.5).astype(int) + ((points[:, 1] - min_y) // 0.5).astype(
        int
    ) * nx
    for c in np.unique(cells):
        assert set(order[starts[c] : starts[c + 1]].tolist()) == set(np.flatnonzero(cells == c))


def test_one_icp_step_equals_the_svd_solution_of_eqs_2_2_and_2_3() -> None:
    rng = np.random.default_rng(5)
    source = np.ascontiguousarray(rng.uniform(-3, 3, (60, 2)))
    truth = np.array([0.05, -0.03, 0.04])
    target = np.ascontiguousarray(transform_points(truth, source) + rng.normal(0, 0.01, (60, 2)))
    normals = np.zeros_like(target)
    params = np.array([1, 10.0, 10.0, 1e-9, 1e-9, 3, 0.0])  # plain nearest neighbours
    pose, _ = K.icp_point_to_point(source, target, normals, 0.5, np.zeros(3), params)
    # Reference: brute-force nearest neighbours, then H = sum (ps - ps_bar)(pt - pt_bar)^T,
    # R = V U^T, t = pt_bar - R ps_bar.
    nearest = np.argmin(((source[:, None, :] - target[None, :, :]) ** 2).sum(-1), axis=1)
    ps, pt = source, target[nearest]
    h = (ps - ps.mean(0)).T @ (pt - pt.mean(0))
    u, _, vt = np.linalg.svd(h)
    r = vt.T @ u.T
    t = pt.mean(0) - r @ ps.mean(0)
    np.testing.assert_allclose(pose[:2], t, atol=1e-9)
    assert pose[2] == pytest.approx(math.atan2(r[1, 0], r[0, 0]), abs=1e-9)


def test_scan_normals_match_a_numpy_reference_on_a_wall() -> None:
    x = np.linspace(-2, 2, 81)
    points = np.ascontiguousarray(np.column_stack((x, np.full_like(x, 1.5))))
    normals = K.scan_normals(points, 0.1, 0.3)
    # Reference: perpendicular of the chord between neighbours 0.1 m away (2 samples of 0.05).
    chord = points[4:] - points[:-4]
    expected = np.column_stack((-chord[:, 1], chord[:, 0])) / np.linalg.norm(chord, axis=1)[:, None]
    np.testing.assert_allclose(normals[2:-2], expected, atol=1e-12)


def test_corner_hypotheses_match_a_python_reference() -> None:
    rng = np.random.default_rng(6)
    source = np.column_stack((rng.uniform(-3, 3, (5, 2)), rng.uniform(-3, 3, 5)))
    truth = np.array([0.4, -0.2, 0.5])
    target = source.copy()
    target[:, :2] = transform_points(truth, source[:, :2])
    target[:, 2] = source[:, 2] + truth[2]
    hyps = K.corner_hypotheses(source, target, 0.2, math.radians(15), 3)
    # Every correct correspondence scores all 5 corners; the best hypothesis is the truth.
    assert hyps[0, 3] == 5
    np.testing.assert_allclose(hyps[0, :3], truth, atol=1e-9)


def test_scan_corners_finds_the_corners_of_a_square_room() -> None:
    side = np.linspace(-2, 2, 81)[:-1]
    square = np.concatenate(
        [
            np.column_stack((side, np.full_like(side, -2))),
            np.column_stack((np.full_like(side, 2), side)),
            np.column_stack((-side, np.full_like(side, 2))),
            np.column_stack((np.full_like(side, -2), -side)),
        ]
    )
    corners = K.scan_corners(np.ascontiguousarray(square), 0.25, 0.3, 0.8, 2.4, 0.15)
    found = {(round(c[0]), round(c[1])) for c in corners}
    assert {(2, -2), (2, 2), (-2, 2)} <= found  # the first corner sits at the scan's seam


# ------------------------------------------------------------------- known transforms
@pytest.mark.parametrize(
    ("truth", "feature_guess"),
    [
        ((0.10, 0.05, 0.05), False),
        ((0.30, -0.10, math.radians(8)), False),
        ((0.0, 0.0, math.radians(30)), True),
        ((1.0, 0.0, 0.0), True),
        ((1.0, 0.4, math.radians(30)), True),
    ],
    ids=["small", "medium", "30deg", "1m", "1m+30deg"],
)
def test_icp_recovers_known_transforms(truth, feature_guess) -> None:
    config = IcpConfig(feature_initial_guess=feature_guess)
    target = _prepared((0.0, 0.0, 0.0), config, seed=1)
    source = _prepared(truth, config, seed=2)
    result = register(source, target, None, config)
    assert result.ok
    dt, dr = _motion_error(result.pose, truth)
    assert dt < 0.02 and dr < math.radians(0.5)


def test_icp_without_feature_guess_fails_on_a_30_degree_offset_that_features_fix() -> None:
    truth = (1.0, 0.4, math.radians(30))
    plain = IcpConfig()
    result = register(
        _prepared(truth, plain, seed=2), _prepared((0, 0, 0), plain, seed=1), None, plain
    )
    dt, dr = _motion_error(result.pose, truth)
    assert dt > 0.05 or dr > math.radians(1)


def test_icp_rejects_outliers_by_distance() -> None:
    config = IcpConfig()
    target = _prepared((0.0, 0.0, 0.0), config, seed=1)
    source = _prepared((0.2, 0.1, 0.06), config, seed=2)
    rng = np.random.default_rng(9)
    clutter = rng.uniform(-5, 5, (source.sample.shape[0] // 4, 2))
    noisy = prepare_points(np.vstack((source.points, clutter)), 0.0, config)
    result = register(noisy, target, None, config)
    dt, dr = _motion_error(result.pose, (0.2, 0.1, 0.06))
    assert dt < 0.02 and dr < math.radians(0.5)
    assert result.inlier_ratio < 0.95


def test_icp_reports_failure_for_too_few_points() -> None:
    config = IcpConfig()
    few = prepare_points(np.array([[1.0, 0.0], [0.0, 1.0]]), 0.0, config)
    empty = prepare_points(np.zeros((0, 2)), 0.0, config)
    target = _prepared((0.0, 0.0, 0.0), config)
    assert not register(few, target, None, config).ok
    assert not register(target, empty, None, config).ok


def test_icp_flags_the_long_corridor_as_degenerate_along_its_axis() -> None:
    config = IcpConfig()
    target = _prepared((0.0, 0.0, 0.0), config, segments=CORRIDOR)
    source = _prepared((0.5, 0.05, 0.02), config, segments=CORRIDOR, seed=3)
    result = register(source, target, np.array([0.5, 0.0, 0.0]), config)
    assert result.degenerate_direction is not None
    assert abs(result.degenerate_direction[0]) > 0.99
    # Across the corridor and in rotation ICP is still right.
    assert abs(result.pose[1] - 0.05) < 0.02 and abs(result.pose[2] - 0.02) < 0.01


def test_icp_uses_the_laser_mount_to_register_in_the_base_frame() -> None:
    laser = make_laser(720, Pose2D(0.3, -0.1, math.radians(5)))
    config = IcpConfig()
    truth = (0.2, 0.0, 0.1)
    target = _prepared((0.0, 0.0, 0.0), config, laser=laser)
    source = _prepared(truth, config, laser=laser, seed=4)
    result = register(source, target, None, config)
    dt, dr = _motion_error(result.pose, truth)
    assert dt < 0.02 and dr < math.radians(0.5)


def test_surface_matching_removes_the_beam_sampling_bias_of_sparse_walls() -> None:
    # Two walls sampled every 10 cm; the source is the same walls sampled half a step shifted
    # and moved 3 cm along x: plain point-to-point snaps to the samples, the polyline does not.
    xs = np.arange(-3.0, 3.0, 0.1)
    wall = np.concatenate(
        [np.column_stack((xs, np.full_like(xs, 1.0))), np.column_stack((np.full_like(xs, 3.0), xs))]
    )
    target = np.ascontiguousarray(wall)
    shifted = np.concatenate(
        [
            np.column_stack((xs + 0.05, np.full_like(xs, 1.0))),
            np.column_stack((np.full_like(xs, 3.0), xs + 0.05)),
        ]
    )
    truth = np.array([0.03, 0.0, 0.0])
    source = np.ascontiguousarray(transform_points(-truth, shifted))
    normals = np.zeros_like(target)
    surface = np.array([50, 0.5, 0.2, 1e-6, 1e-6, 10, 0.3])
    plain = surface.copy()
    plain[6] = 0.0
    pose_surface, _ = K.icp_point_to_point(source, target, normals, 0.2, np.zeros(3), surface)
    pose_plain, _ = K.icp_point_to_point(source, target, normals, 0.2, np.zeros(3), plain)
    assert np.abs(pose_surface - truth).max() < 2e-3
    assert np.abs(pose_plain - truth).max() > 0.01
