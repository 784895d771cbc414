"""Scan matcher: kernels against slow numpy references, recovery of known offsets on a
synthetic room and on real Intel scans, degenerate inputs."""

from __future__ import annotations

import math

import numpy as np
import pytest

from slamcore.engine import _match_kernels as kernels
from slamcore.engine.matcher import ScanMatcher
from slamcore.engine.tilemap import TiledMapSet

RES = 0.05


def room_segments() -> np.ndarray:
    """A 8 m x 6 m room, off the cell grid, with a box, a pillar and a slanted wall."""
    ox, oy = 0.013, -0.021
    walls = [
        (-4, -3, 4, -3), (4, -3, 4, 3), (4, 3, -4, 3), (-4, 3, -4, -3),
        (1, 0.5, 2, 0.5), (2, 0.5, 2, 1.5), (2, 1.5, 1, 1.5), (1, 1.5, 1, 0.5),
        (-2.5, -1.5, -2.0, -1.5), (-2.0, -1.5, -2.0, -1.0), (-2.0, -1.0, -2.5, -1.0),
        (-2.5, -1.0, -2.5, -1.5), (-1, 2, 0.5, 2.6),
    ]  # fmt: skip
    return np.array(walls, float) + np.array([ox, oy, ox, oy])


def cast(pose, angles, segments, max_range=30.0) -> np.ndarray:
    """Exact ranges of beams from ``pose`` against wall segments (inf: no return)."""
    x, y, th = pose
    a = th + angles
    dx, dy = np.cos(a)[:, None], np.sin(a)[:, None]
    x0, y0, x1, y1 = (segments[:, i][None, :] for i in range(4))
    ex, ey = x1 - x0, y1 - y0
    den = dx * ey - dy * ex
    with np.errstate(divide="ignore", invalid="ignore"):
        t = ((x0 - x) * ey - (y0 - y) * ex) / den
        u = ((x0 - x) * dy - (y0 - y) * dx) / den
    hit = (np.abs(den) > 1e-12) & (t > 0) & (u >= 0) & (u <= 1)
    r = np.where(hit, t, np.inf).min(axis=1)
    r[r >= max_range] = np.inf
    return r.astype(np.float32)


def end_points(ranges, angles) -> np.ndarray:
    ok = np.isfinite(ranges)
    r = ranges[ok].astype(np.float64)
    return np.column_stack((r * np.cos(angles[ok]), r * np.sin(angles[ok])))


@pytest.fixture(scope="module")
def room():
    """A map of the room from 25 scans at known poses, and a test pose with its points."""
    rng = np.random.default_rng(0)
    segments = room_segments()
    angles = np.linspace(-np.pi, np.pi, 360, endpoint=False)
    maps = TiledMapSet(1, RES, 64)
    for _ in range(25):
        pose = np.array([rng.uniform(-3, 3), rng.uniform(-2, 2), rng.uniform(-3, 3)])
        maps.insert_scans(pose[None], cast(pose, angles, segments), angles, 0.05, 30, 10)
    truth = np.array([0.3, -0.5, 0.4])
    # a 180-beam, 180-degree scan as from the hospital robot's LiDAR
    front = np.linspace(-np.pi / 2, np.pi / 2, 180)
    return maps, truth, end_points(cast(truth, front, segments), front)


def reference_occupancy(log_odds):
    """tanh(l / 2) for l > 0 by the same [3/2] Pade approximant as the kernel, in numpy."""
    x = np.minimum(0.5 * np.maximum(log_odds, 0.0), 3.0)
    return np.where(log_odds > 0, x * (27 + x * x) / (27 + 9 * x * x), 0.0)


def reference_surface(dense, base_x, base_y, level, wx, wy):
    """Slow reference of the occupancy surface: block max, occupancy, bilinear."""
    block = 1 << level
    h, w = dense.shape
    blocks = dense.reshape(h // block, block, w // block, block).max(axis=(1, 3))
    occupancy = reference_occupancy(blocks.astype(np.float64))
    size = block * RES
    u = wx / size - 0.5 - base_x / block
    v = wy / size - 0.5 - base_y / block
    i0, j0 = math.floor(u), math.floor(v)
    fu, fv = u - i0, v - j0

    def at(i, j):
        inside = 0 <= i < occupancy.shape[1] and 0 <= j < occupancy.shape[0]
        return occupancy[j, i] if inside else 0.0

    return (1 - fv) * ((1 - fu) * at(i0, j0) + fu * at(i0 + 1, j0)) + fv * (
        (1 - fu) * at(i0, j0 + 1) + fu * at(i0 + 1, j0 + 1)
    )


def test_occupancy_surface_equals_numpy_reference_on_every_level(room):
    maps = room[0]
    pool, pyramid, tables, base_x, base_y, shift = maps.kernel_view()
    dense = maps.dense_log_odds(0)
    rng = np.random.default_rng(1)
    for level in range(4):
        for wx, wy in zip(rng.uniform(-7, 7, 300), rng.uniform(-6, 6, 300), strict=True):
            value, gx, gy = kernels.occupancy_surface(
                pool, pyramid, tables[0], base_x, base_y, shift, RES, level, wx, wy
            )
            expected = reference_surface(dense, base_x, base_y, level, wx, wy)
            assert value == pytest.approx(expected, abs=1e-9)
            h = 1e-6
            ahead = reference_surface(dense, base_x, base_y, level, wx + h, wy)
            behind = reference_surface(dense, base_x, base_y, level, wx - h, wy)
            # bilinear: linear between block centres, so the gradient is the local slope
            assert gx == pytest.approx((ahead - behind) / (2 * h), rel=1e-4, abs=1e-4)


def test_pade_occupancy_is_close_to_tanh_and_monotone():
    log_odds = np.linspace(-1, 8, 2001)
    values = np.array([kernels._occupancy(v) for v in log_odds])
    np.testing.assert_allclose(values, reference_occupancy(log_odds), atol=1e-12)
    np.testing.assert_allclose(
        values, np.where(log_odds > 0, np.tanh(0.5 * log_odds), 0), atol=0.025
    )
    assert np.all(np.diff(values) >= 0)


def reference_log_likelihood(dense, base_x, base_y, pose, points, model, sigma, window, cap):
    """Slow reference of the endpoint log-likelihood (surface via the reference surface)."""
    c, s = math.cos(pose[2]), math.sin(pose[2])
    total = 0.0
    for px, py in points:
        wx, wy = pose[0] + c * px - s * py, pose[1] + s * px + c * py
        if model == "surface":
            d2 = ((1 - reference_surface(dense, base_x, base_y, 0, wx, wy)) * RES) ** 2
        else:
            ix, iy = math.floor(wx / RES), math.floor(wy / RES)
            d2 = np.inf
            for dy in range(-window, window + 1):
                for dx in range(-window, window + 1):
                    col, row = ix + dx - base_x, iy + dy - base_y
                    inside = 0 <= row < dense.shape[0] and 0 <= col < dense.shape[1]
                    if inside and dense[row, col] > 0:
                        ex, ey = (ix + dx + 0.5) * RES - wx, (iy + dy + 0.5) * RES - wy
                        d2 = min(d2, ex * ex + ey * ey)
        total -= min(d2, cap * cap) / (2 * sigma * sigma)
    return total


@pytest.mark.parametrize("model", ["surface", "field"])
def test_log_likelihood_equals_numpy_reference(room, model):
    maps, truth, points = room
    matcher = ScanMatcher(likelihood_model=model, max_score_points=0)
    rng = np.random.default_rng(2)
    poses = truth + rng.normal(0, [0.05, 0.05, 0.03], (6, 3))
    got = matcher.log_likelihood(maps, 0, poses, points)
    _, _, _, base_x, base_y, _ = maps.kernel_view()
    dense = maps.dense_log_odds(0)
    cap = matcher._max_distance(maps)
    for pose, value in zip(poses, got, strict=True):
        expected = reference_log_likelihood(
            dense, base_x, base_y, pose, points, model, matcher.sigma, 1, cap
        )
        assert value == pytest.approx(expected, rel=1e-9, abs=1e-9)


def test_log_likelihood_all_equals_per_particle_calls(room):
    maps, truth, points = room
    many = TiledMapSet.from_state_dict(maps.state_dict())
    many.resample(np.zeros(3, dtype=int))
    many.insert_scans(np.array([truth, truth, truth]) + 0.01, np.array([1.0], np.float32),
                      np.zeros(1), 0, 30, 0, particles=np.array([1]))  # fmt: skip
    rng = np.random.default_rng(7)
    poses = truth + rng.normal(0, 0.03, (3, 4, 3))
    matcher = ScanMatcher()
    together = matcher.log_likelihood_all(many, poses, points)
    assert together.shape == (3, 4)
    for i in range(3):
        np.testing.assert_array_equal(
            together[i], matcher.log_likelihood(many, i, poses[i], points)
        )
    assert np.all(matcher.log_likelihood_all(many, poses, np.zeros((0, 2))) == 0)


def test_log_likelihood_peaks_at_the_true_pose(room):
    maps, truth, points = room
    matcher = ScanMatcher()
    offsets = np.array([[0, 0, 0], [0.03, 0, 0], [0, -0.03, 0], [0, 0, 0.02], [0.08, 0.08, 0]])
    values = matcher.log_likelihood(maps, 0, truth + offsets, points)
    assert np.argmax(values) == 0
    assert values[4] < values[1]


@pytest.mark.parametrize(
    "offset", [(0.2, 0.0, 0.0), (0.0, -0.2, 0.0), (0.0, 0.0, math.radians(5)),
               (0.15, 0.1, math.radians(-5)), (-0.2, 0.15, math.radians(3))],
)  # fmt: skip
def test_gauss_newton_recovers_known_offsets(room, offset):
    maps, truth, points = room
    result = ScanMatcher().match(maps, 0, truth + np.array(offset), points)
    assert result.ok
    # walls off the cell grid: the occupancy ridge sits at cell centres, up to half a cell
    # from the wall, so the optimum carries about a centimetre of discretization bias
    assert np.hypot(*(result.pose[:2] - truth[:2])) < 0.02
    assert abs(result.pose[2] - truth[2]) < math.radians(0.3)
    assert result.score > 0.6
    assert result.n_used == 120
    assert np.all(np.linalg.eigvalsh(result.hessian) > 0)


@pytest.mark.parametrize("offset", [(0.1, 0.0, 0.0), (0.0, 0.08, 0.05)])
def test_hill_climbing_recovers_offsets_to_within_a_cell(room, offset):
    maps, truth, points = room
    result = ScanMatcher(method="hill_climb").match(maps, 0, truth + np.array(offset), points)
    assert result.ok
    assert np.hypot(*(result.pose[:2] - truth[:2])) < RES
    assert abs(result.pose[2] - truth[2]) < math.radians(1.0)


def test_match_all_equals_single_matches_serial_and_parallel(room):
    maps, truth, points = room
    many = TiledMapSet.from_state_dict(maps.state_dict())
    many.resample(np.zeros(5, dtype=int))
    rng = np.random.default_rng(3)
    starts = truth + rng.normal(0, [0.08, 0.08, 0.04], (5, 3))
    serial = ScanMatcher().match_all(many, starts, points)
    parallel = ScanMatcher(parallel=True).match_all(many, starts, points)
    np.testing.assert_array_equal(serial.poses, parallel.poses)
    np.testing.assert_array_equal(serial.scores, parallel.scores)
    assert len(serial) == 5
    for i, result in enumerate(serial):
        single = ScanMatcher().match(many, i, starts[i], points)
        np.testing.assert_array_equal(single.pose, result.pose)
        assert single.score == result.score


def test_no_valid_points_is_not_ok_and_keeps_the_pose(room):
    maps, truth, _ = room
    matcher = ScanMatcher()
    for points in (np.zeros((0, 2)), np.full((50, 2), np.nan), np.ones((3, 2))):
        result = matcher.match(maps, 0, truth, points)
        assert not result.ok
        np.testing.assert_array_equal(result.pose, truth)
    assert np.all(matcher.log_likelihood(maps, 0, truth[None], np.zeros((0, 2))) == 0)


def test_nan_points_are_dropped_not_matched(room):
    maps, truth, points = room
    noisy = points.copy()
    noisy[::7] = np.nan
    result = ScanMatcher().match(maps, 0, truth + np.array([0.1, 0, 0]), noisy)
    assert result.ok
    assert np.hypot(*(result.pose[:2] - truth[:2])) < 0.02


def test_match_against_an_empty_map_is_not_ok(room):
    _, truth, points = room
    empty = TiledMapSet(1, RES, 64)
    result = ScanMatcher().match(empty, 0, truth, points)
    assert not result.ok
    assert result.score == 0.0
    assert result.n_known == 0
    np.testing.assert_allclose(result.pose, truth, atol=1e-12)


def test_a_correction_beyond_max_correction_is_not_ok(room):
    maps, truth, points = room
    result = ScanMatcher(max_correction=(0.05, 0.5)).match(
        maps, 0, truth + np.array([0.2, 0, 0]), points
    )
    assert not result.ok
    assert result.score > 0.6  # the match itself succeeded


def test_one_point_and_zero_motion(room):
    maps, truth, points = room
    one = ScanMatcher(min_valid_beams=1).match(maps, 0, truth, points[:1])
    assert np.all(np.isfinite(one.pose))
    still = ScanMatcher().match(maps, 0, truth, points)
    assert np.hypot(*(still.pose[:2] - truth[:2])) < 0.02


def read_flaser(path, count):
    """(poses (count, 3), ranges (count, n)) of the first FLASER lines of a CARMEN log."""
    poses, scans = [], []
    with open(path) as log:
        for line in log:
            fields = line.split()
            if not fields or fields[0] != "FLASER":
                continue
            n = int(fields[1])
            scans.append(np.array(fields[2 : 2 + n], np.float32))
            poses.append(np.array(fields[2 + n : 5 + n], np.float64))
            if len(poses) == count:
                break
    return np.array(poses), np.array(scans)


def test_recovers_perturbed_poses_of_real_intel_scans(datasets):
    poses, ranges = read_flaser(datasets / "intel" / "intel-910-rawodom.clf", 60)
    angles = np.linspace(-np.pi / 2, np.pi / 2, ranges.shape[1])
    ranges[ranges >= 81.0] = np.inf
    maps = TiledMapSet(1, RES, 64)
    matcher = ScanMatcher()
    rng = np.random.default_rng(4)
    errors = []
    for k in range(len(poses)):
        if k >= 10:  # match scan k against the map of scans 0..k-1 from a perturbed pose
            r = ranges[k]
            ok = np.isfinite(r) & (r > 0.05)
            points = np.column_stack((r[ok] * np.cos(angles[ok]), r[ok] * np.sin(angles[ok])))
            start = poses[k] + rng.uniform(-1, 1, 3) * [0.1, 0.1, math.radians(3)]
            result = matcher.match(maps, 0, start, points)
            turn = math.remainder(result.pose[2] - poses[k, 2], 2 * math.pi)
            errors.append((math.hypot(*(result.pose[:2] - poses[k, :2])), abs(turn)))
        maps.insert_scans(poses[k : k + 1], ranges[k], angles, 0.05, 81.0, 0.0, usable_range=30)
    errors = np.array(errors)
    # GMapping's corrected poses are the reference, itself a few cm off the truth
    assert np.median(errors[:, 0]) < 0.05
    assert np.median(errors[:, 1]) < math.radians(0.6)
    assert np.mean(errors[:, 0] < 0.10) > 0.85


def test_prior_keeps_the_weakly_constrained_corridor_axis_near_the_guess():
    walls = np.array([(-30.0, -1.013, 30.0, -1.013), (-30.0, 1.012, 30.0, 1.012)])
    angles = np.linspace(-np.pi / 2, np.pi / 2, 180)
    maps = TiledMapSet(1, RES, 32)
    for x in np.arange(-3.0, 3.01, 0.5):
        pose = np.array([x, 0.0, 0.0])
        maps.insert_scans(pose[None], cast(pose, angles, walls, 8.0), angles, 0.05, 8.0, 0.0)
    truth = np.zeros(3)
    points = end_points(cast(truth, angles, walls, 8.0), angles)
    start = truth + np.array([1.0, 0.1, 0.02])
    with_prior = ScanMatcher().match(maps, 0, start, points)
    without = ScanMatcher(prior_sigma=(0, 0)).match(maps, 0, start, points)
    for result in (with_prior, without):  # across the corridor both match
        assert abs(result.pose[1] - truth[1]) < 0.02
        assert abs(result.pose[2] - truth[2]) < math.radians(0.5)
    # along it only the uneven hit counts of the wall cells pull: without the prior the pose
    # slides metres, with it it stays near the odometry guess
    assert abs(with_prior.pose[0] - start[0]) < 0.5
    assert abs(without.pose[0] - start[0]) > 2 * abs(with_prior.pose[0] - start[0])


def _corridor_map():
    walls = np.array([(-30.0, -1.013, 30.0, -1.013), (-30.0, 1.012, 30.0, 1.012)])
    angles = np.linspace(-np.pi / 2, np.pi / 2, 180)
    maps = TiledMapSet(1, RES, 32)
    for x in np.arange(-3.0, 3.01, 0.5):
        pose = np.array([x, 0.0, 0.0])
        maps.insert_scans(pose[None], cast(pose, angles, walls, 8.0), angles, 0.05, 8.0, 0.0)
    return maps, end_points(cast(np.zeros(3), angles, walls, 8.0), angles)


@pytest.mark.parametrize("along", [0.0, 2.0, 3.0])
def test_degenerate_ratio_keeps_the_coarse_levels_from_sliding_along_a_corridor(along):
    """The coarse levels pull a scan back to where the mapped walls are densest (here 0.2 to
    0.8 m); with ``degenerate_ratio`` they take no step along the corridor's axis, and the
    scan still fixes the offset across it and the heading."""
    maps, _ = _corridor_map()
    walls = np.array([(-30.0, -1.013, 30.0, -1.013), (-30.0, 1.012, 30.0, 1.012)])
    angles = np.linspace(-np.pi / 2, np.pi / 2, 180)
    truth = np.array([along, 0.0, 0.0])
    points = end_points(cast(truth, angles, walls, 8.0), angles)
    start = truth + np.array([0.0, 0.05, 0.01])
    slid = ScanMatcher().match(maps, 0, start, points).pose
    held = ScanMatcher(degenerate_ratio=0.3).match(maps, 0, start, points).pose
    assert abs(held[0] - start[0]) < 0.05
    assert abs(slid[0] - start[0]) > 0.15
    for pose in (slid, held):
        assert abs(pose[1] - truth[1]) < 0.01 and abs(pose[2] - truth[2]) < math.radians(0.2)


@pytest.mark.parametrize("gate", [0.5, 1.0], ids=["weak_axis", "isotropic"])
def test_motion_prior_holds_the_corridor_axis_at_the_guess_and_lets_the_scan_fix_the_rest(gate):
    maps, points = _corridor_map()
    start = np.array([0.3, 0.1, 0.02])
    cov = np.diag([0.05**2, 0.05**2, 0.1**2])
    matcher = ScanMatcher(prior_sigma=(0, 0))
    free = matcher.match_all(maps, start[None], points).poses[0]
    held = matcher.match_all(
        maps, start[None], points, prior_covariance=cov, prior_scale=3.0, prior_gate=gate
    ).poses[0]
    assert abs(held[1]) < 0.02 and abs(held[2]) < math.radians(0.5)  # across: the scan wins
    assert abs(held[0] - start[0]) < 0.05  # along: the odometry guess, within a sigma
    assert abs(free[0] - start[0]) > 4 * abs(held[0] - start[0])


def test_motion_prior_barely_moves_a_match_the_scan_constrains(room):
    maps, truth, points = room
    start = truth + np.array([0.08, -0.06, 0.03])
    cov = np.diag([0.05**2, 0.05**2, 0.1**2])
    matcher = ScanMatcher()
    plain = matcher.match_all(maps, start[None], points).poses[0]
    for gate in (0.5, 1.0):
        held = matcher.match_all(
            maps, start[None], points, prior_covariance=cov, prior_scale=3.0, prior_gate=gate
        ).poses[0]
        # a 10 cm start error, a prior of sigma ~2.5 cm: the walls still win, to about a cm
        assert np.hypot(*(held[:2] - truth[:2])) < 0.02
        assert np.hypot(*(held[:2] - plain[:2])) < 0.015


def test_motion_prior_sigma_makes_the_kernel_weight_the_posterior_one():
    from slamcore.engine.matcher import motion_prior_sigma

    cov = np.array([[0.04**2, 0.0, 0.0], [0.0, 0.02**2, 0.0], [0.0, 0.0, 0.1**2]])
    sigma_xy, sigma_theta = motion_prior_sigma(cov, 120, 90, 0.05, 0.05, scale=2.0)
    weight = 2.0 * (120 / 90) * (0.05 / 0.05) ** 2
    # the kernel adds n / prior_sigma^2 per axis: that must be weight / motion variance
    assert 120 / sigma_xy**2 == pytest.approx(weight / 0.04**2)  # the larger xy sigma
    assert 120 / sigma_theta**2 == pytest.approx(weight / 0.1**2)
    twice = motion_prior_sigma(cov, 120, 90, 0.05, 0.05, scale=8.0)
    assert twice[0] == pytest.approx(sigma_xy / 2)


def test_correlative_search_finds_the_grid_pose_of_least_cost_like_numpy(room):
    maps, truth, points = room
    pool, pyramid, tables, base_x, base_y, shift = maps.kernel_view()
    dense = maps.dense_log_odds(0)
    subset = np.ascontiguousarray(points[::9])
    start = truth + np.array([0.07, -0.04, 0.03])
    best = np.empty(3)
    scored = kernels.correlative_search(
        pool, pyramid, tables[0], base_x, base_y, shift, RES, start, subset, 2, 0.1,
        math.radians(2), 0.05, math.radians(1), best,
    )  # fmt: skip
    assert scored == 5 * 5 * 5
    costs = {}
    for ia in range(-2, 3):
        th = start[2] + ia * math.radians(1)
        c, s = math.cos(th), math.sin(th)
        for ix in range(-2, 3):
            for iy in range(-2, 3):
                x, y = start[0] + ix * 0.05, start[1] + iy * 0.05
                costs[(x, y, th)] = sum(
                    (1 - reference_surface(dense, base_x, base_y, 2, x + c * px - s * py,
                                           y + s * px + c * py)) ** 2
                    for px, py in subset
                )  # fmt: skip
    expected = min(costs, key=costs.get)
    assert costs[tuple(best)] == pytest.approx(costs[expected], rel=1e-9)
    assert np.hypot(*(best[:2] - truth[:2])) < 0.1  # coarse: the refinement follows


def test_correlative_method_recovers_known_offsets(room):
    maps, truth, points = room
    for offset in [(0.12, -0.1, math.radians(3.5)), (-0.14, 0.05, math.radians(-2))]:
        result = ScanMatcher(method="correlative").match(maps, 0, truth + np.array(offset), points)
        assert result.ok
        assert np.hypot(*(result.pose[:2] - truth[:2])) < 0.02
        assert abs(result.pose[2] - truth[2]) < math.radians(0.3)


def reference_point_values(dense, base_x, base_y, level, pose, points):
    c, s = math.cos(pose[2]), math.sin(pose[2])
    return np.array(
        [
            reference_surface(dense, base_x, base_y, level, pose[0] + c * px - s * py,
                              pose[1] + s * px + c * py)
            for px, py in points
        ]
    )  # fmt: skip


@pytest.mark.parametrize("level", [0, 2])
def test_gauss_newton_system_equals_numpy_finite_differences(room, level):
    maps, truth, points = room
    pool, pyramid, tables, base_x, base_y, shift = maps.kernel_view()
    dense = maps.dense_log_odds(0)
    subset = points[::6]
    pose = truth + np.array([0.013, -0.008, 0.004])
    hessian, gradient = np.empty((3, 3)), np.empty(3)
    cost = kernels.surface_system(
        pool, pyramid, tables[0], base_x, base_y, shift, RES, level, pose, subset, hessian, gradient
    )
    values = reference_point_values(dense, base_x, base_y, level, pose, subset)
    assert cost == pytest.approx(np.sum((1 - values) ** 2), rel=1e-9)
    # a_i = dM_i / dpose by central differences of the reference surface
    step = 1e-6
    jacobian = np.empty((subset.shape[0], 3))
    for axis in range(3):
        delta = np.zeros(3)
        delta[axis] = step
        ahead = reference_point_values(dense, base_x, base_y, level, pose + delta, subset)
        behind = reference_point_values(dense, base_x, base_y, level, pose - delta, subset)
        jacobian[:, axis] = (ahead - behind) / (2 * step)
    expected_h = jacobian.T @ jacobian
    expected_g = jacobian.T @ (1 - values)
    np.testing.assert_allclose(hessian, expected_h, rtol=1e-4, atol=1e-4 * np.abs(expected_h).max())
    np.testing.assert_allclose(
        gradient, expected_g, rtol=1e-4, atol=1e-4 * np.abs(expected_g).max()
    )


def test_solve3_matches_numpy_and_reports_singular_systems():
    rng = np.random.default_rng(8)
    out = np.empty(3)
    for _ in range(50):
        a = rng.normal(size=(3, 3)) + 3 * np.eye(3)
        b = rng.normal(size=3)
        assert kernels.solve3(a, b, out)
        np.testing.assert_allclose(out, np.linalg.solve(a, b), rtol=1e-9, atol=1e-12)
    singular = np.array([[1.0, 2.0, 3.0], [2.0, 4.0, 6.0], [0.0, 1.0, 1.0]])
    assert not kernels.solve3(singular, np.ones(3), out)
    assert not kernels.solve3(np.zeros((3, 3)), np.ones(3), out)


def test_overlap_score_counts_only_points_on_mapped_ground(room):
    maps, truth, points = room
    pool, pyramid, tables, base_x, base_y, shift = maps.kernel_view()
    dense = maps.dense_log_odds(0)
    far = np.vstack((points[:20], points[:10] + 50.0))  # ten points 50 m out, in the unknown
    total, known = kernels.overlap_score(
        pool, pyramid, tables[0], base_x, base_y, shift, RES, truth, far
    )
    values = reference_point_values(dense, base_x, base_y, 0, truth, far)
    c, s = math.cos(truth[2]), math.sin(truth[2])
    observed = []
    for (px, py), value in zip(far, values, strict=True):
        col = math.floor((truth[0] + c * px - s * py) / RES) - base_x
        row = math.floor((truth[1] + s * px + c * py) / RES) - base_y
        inside = 0 <= row < dense.shape[0] and 0 <= col < dense.shape[1]
        observed.append(value > 0 or (inside and dense[row, col] != 0))
    assert known == sum(observed) <= 20
    assert total == pytest.approx(values[np.array(observed)].sum(), rel=1e-9)


def test_match_all_uses_the_map_named_by_particles(room):
    maps, truth, points = room
    two = TiledMapSet.from_state_dict(maps.state_dict())
    two.resample(np.array([0, 0]))
    shifted = truth + np.array([0.5, 0.0, 0.0])  # particle 1's map: walls seen from elsewhere
    two.insert_scans(np.array([truth, shifted]), np.full(60, 2.0, np.float32),
                     np.linspace(-1, 1, 60), 0, 30, 0, particles=np.array([1]))  # fmt: skip
    starts = np.array([truth, truth, truth]) + np.array([0.05, 0.0, 0.0])
    batch = ScanMatcher().match_all(two, starts, points, particles=np.array([1, 1, 0]))
    for i, p in enumerate([1, 1, 0]):
        single = ScanMatcher().match(two, p, starts[i], points)
        np.testing.assert_array_equal(batch.poses[i], single.pose)
    with pytest.raises(ValueError):
        ScanMatcher().match_all(two, starts, points, particles=np.array([0, 2, 0]))
