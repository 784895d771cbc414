"""The log-odds occupancy grid and its ray-casting kernels."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from slamcore.grid import L_FREE, L_MAX, L_MIN, L_OCC, OccupancyGrid
from slamcore.grid import _kernels as kernels
from slamcore.types import LaserScan, Pose2D

RES = 0.05


# ---------------------------------------------------------------- slow references


def bresenham(col0: int, row0: int, col1: int, row1: int) -> list[tuple[int, int]]:
    """Cells of the integer line from (col0, row0) to (col1, row1), both ends included."""
    cells = []
    dc, dr = abs(col1 - col0), -abs(row1 - row0)
    sc, sr = (1 if col0 < col1 else -1), (1 if row0 < row1 else -1)
    error = dc + dr
    col, row = col0, row0
    while True:
        cells.append((col, row))
        if (col, row) == (col1, row1):
            return cells
        twice = 2 * error
        if twice >= dr:
            error += dr
            col += sc
        if twice <= dc:
            error += dc
            row += sr


def reference_integrate(log_odds, origin, sensor, ends, hits, l_free, l_occ, l_min, l_max):
    """Obvious version of the kernel: sets of hit and free cells, then one update each."""
    out = log_odds.astype(np.float64)
    height, width = out.shape

    def cell(x, y):
        return math.floor((x - origin[0]) / RES), math.floor((y - origin[1]) / RES)

    c0, r0 = cell(*sensor)
    hit_cells, free_cells = set(), set()
    for (x, y), hit in zip(ends, hits, strict=True):
        if not (math.isfinite(x) and math.isfinite(y)):
            continue
        c1, r1 = cell(x, y)
        line = bresenham(c0, r0, c1, r1)
        if hit:
            hit_cells.add((c1, r1))
            line = line[:-1]
        free_cells.update(line)
    updated = 0
    for cells, delta in ((hit_cells, l_occ), (free_cells - hit_cells, l_free)):
        for c, r in cells:
            if 0 <= c < width and 0 <= r < height:
                out[r, c] = min(max(out[r, c] + delta, l_min), l_max)
                updated += 1
    return out.astype(np.float32), updated


def scan_of(ranges, angle_min=-math.pi / 2, increment=math.pi / 180, range_max=30.0):
    return LaserScan.create(0.0, ranges, angle_min, increment, 0.0, range_max)


# ---------------------------------------------------------------- kernels


def test_bresenham_reference_is_connected_and_stays_on_the_segment():
    rng = np.random.default_rng(3)
    for _ in range(200):
        c0, r0, c1, r1 = (int(v) for v in rng.integers(-40, 40, size=4))
        line = bresenham(c0, r0, c1, r1)
        assert line[0] == (c0, r0) and line[-1] == (c1, r1)
        assert len(line) == max(abs(c1 - c0), abs(r1 - r0)) + 1
        for (ca, ra), (cb, rb) in zip(line, line[1:], strict=False):
            assert max(abs(cb - ca), abs(rb - ra)) == 1
        length = math.hypot(c1 - c0, r1 - r0)
        for c, r in line:
            if length > 0:
                distance = abs((c1 - c0) * (r0 - r) - (c0 - c) * (r1 - r0)) / length
                assert distance <= 0.5 * math.sqrt(2) + 1e-9


@pytest.mark.parametrize("seed", [0, 1, 2, 3])
def test_integrate_rays_matches_slow_reference(seed):
    rng = np.random.default_rng(seed)
    height, width = 61, 47  # odd, non-square
    origin = (-1.2, 0.7)
    log_odds = rng.uniform(-1.0, 1.0, size=(height, width)).astype(np.float32)
    log_odds[rng.random((height, width)) < 0.3] = 0.0
    sensor = (origin[0] + rng.uniform(0, width * RES), origin[1] + rng.uniform(0, height * RES))
    n = 300
    angles = rng.uniform(-math.pi, math.pi, n)
    lengths = rng.uniform(0.0, 4.0, n)  # many rays leave the grid
    ends = np.column_stack(
        (sensor[0] + lengths * np.cos(angles), sensor[1] + lengths * np.sin(angles))
    )
    ends[::37] = np.nan
    ends[5] = (np.inf, 0.0)
    hits = rng.random(n) < 0.7
    expected, expected_count = reference_integrate(
        log_odds, origin, sensor, ends, hits, L_FREE, L_OCC, L_MIN, L_MAX
    )
    count = kernels.integrate_rays(
        log_odds, origin[0], origin[1], RES, sensor[0], sensor[1],
        np.ascontiguousarray(ends[:, 0]), np.ascontiguousarray(ends[:, 1]), hits,
        L_FREE, L_OCC, L_MIN, L_MAX,
    )  # fmt: skip
    np.testing.assert_array_equal(log_odds, expected)
    assert count == expected_count


def test_integrate_rays_from_a_sensor_outside_the_grid_updates_only_cells_inside():
    log_odds = np.zeros((10, 10), dtype=np.float32)
    ends_x, ends_y = np.array([1.0]), np.array([0.25])
    expected, _ = reference_integrate(
        log_odds, (0.0, 0.0), (-1.0, 0.25), [(1.0, 0.25)], [True], L_FREE, L_OCC, L_MIN, L_MAX
    )
    kernels.integrate_rays(
        log_odds, 0.0, 0.0, RES, -1.0, 0.25, ends_x, ends_y, np.array([True]),
        L_FREE, L_OCC, L_MIN, L_MAX,
    )  # fmt: skip
    np.testing.assert_array_equal(log_odds, expected)
    assert np.count_nonzero(log_odds) == 10  # the whole row 5 is crossed, the hit is outside


def test_log_odds_to_ros_matches_numpy_reference():
    rng = np.random.default_rng(7)
    log_odds = rng.normal(0.0, 3.0, size=(33, 20)).astype(np.float32)
    log_odds[rng.random(log_odds.shape) < 0.2] = 0.0
    probability = 1.0 / (1.0 + np.exp(-log_odds.astype(np.float64)))
    expected = np.where(log_odds == 0.0, -1, np.rint(100.0 * probability)).astype(np.int8)
    np.testing.assert_array_equal(kernels.log_odds_to_ros(log_odds), expected)


# ---------------------------------------------------------------- insertion model


def fixed_grid(width=100, height=100, origin=(-2.5, -2.5)) -> OccupancyGrid:
    return OccupancyGrid(RES, width, height, origin, grow=False)


def test_beam_frees_the_cells_before_its_end_and_marks_the_end_cell():
    grid = fixed_grid()
    grid.insert_scan(Pose2D(0.01, 0.01, 0.0), scan_of([1.0], angle_min=0.0))
    col0, row0 = grid.world_to_cell(0.01, 0.01)
    col1, _ = grid.world_to_cell(1.01, 0.01)
    row = grid.log_odds[row0]
    np.testing.assert_allclose(row[col0:col1], np.float32(L_FREE))
    assert row[col1] == np.float32(L_OCC)
    assert np.count_nonzero(grid.log_odds) == col1 - col0 + 1


def test_overlapping_beams_count_a_cell_free_once_per_scan():
    grid = fixed_grid()
    # 50 beams within 0.05 deg of each other: they cross the same cells near the sensor.
    scan = scan_of(np.full(50, 2.0), angle_min=0.0, increment=1e-5)
    grid.insert_scan(Pose2D(0.01, 0.01, 0.0), scan)
    values = grid.log_odds[grid.log_odds != 0.0]
    assert set(values.tolist()) <= {np.float32(L_FREE).item(), np.float32(L_OCC).item()}
    assert np.count_nonzero(grid.log_odds == np.float32(L_OCC)) == 1


def test_hit_is_not_cleared_by_another_beam_of_the_same_scan():
    grid = fixed_grid()
    # Beam 0 ends at 1.0 m straight ahead; beam 1 is a hair off and passes through to 2.0 m.
    scan = scan_of([1.0, 2.0], angle_min=0.0, increment=1e-4)
    grid.insert_scan(Pose2D(0.01, 0.01, 0.0), scan)
    col, row = grid.world_to_cell(1.01, 0.01)
    assert grid.log_odds[row, col] == np.float32(L_OCC)


def test_repeated_scans_saturate_at_the_clamps():
    grid = fixed_grid()
    for _ in range(40):
        grid.insert_scan(Pose2D(0.01, 0.01, 0.0), scan_of([1.0], angle_min=0.0))
    assert grid.log_odds.max() == np.float32(L_MAX)
    assert grid.log_odds.min() == np.float32(L_MIN)


def test_no_return_beams_never_mark_obstacles():
    ranges = [np.nan, np.inf, -np.inf, 30.0, 45.0, 0.0, np.nan, np.inf]
    for clear in (None, 2.0):
        grid = OccupancyGrid(RES)
        scan = LaserScan.create(0.0, ranges, -1.0, 0.25, 0.1, 30.0)
        grid.insert_scan(Pose2D(0.3, -0.2, 0.4), scan, max_clear_range=clear)
        assert not np.any(grid.log_odds > 0.0)
        if clear is None:
            assert np.count_nonzero(grid.log_odds) == 0


def test_no_return_beams_clear_up_to_max_clear_range_but_nan_does_not():
    pose = Pose2D(0.01, 0.01, 0.0)
    for reading, clears in ((np.inf, True), (30.0, True), (99.0, True), (np.nan, False)):
        grid = fixed_grid()
        grid.insert_scan(pose, scan_of([reading], angle_min=0.0), max_clear_range=1.0)
        col0, row0 = grid.world_to_cell(pose.x, pose.y)
        col1, _ = grid.world_to_cell(pose.x + 1.0, pose.y)
        if clears:
            np.testing.assert_allclose(grid.log_odds[row0, col0 : col1 + 1], np.float32(L_FREE))
            assert np.count_nonzero(grid.log_odds) == col1 - col0 + 1
        else:
            assert np.count_nonzero(grid.log_odds) == 0


def test_returns_beyond_usable_range_clear_but_do_not_mark():
    grid = fixed_grid()
    grid.insert_scan(Pose2D(0.01, 0.01, 0.0), scan_of([2.0], angle_min=0.0), usable_range=1.0)
    assert not np.any(grid.log_odds > 0.0)
    col0, row0 = grid.world_to_cell(0.01, 0.01)
    col1, _ = grid.world_to_cell(1.01, 0.01)
    assert np.count_nonzero(grid.log_odds) == col1 - col0 + 1


def test_one_beam_and_all_invalid_scans_are_fine():
    grid = OccupancyGrid(RES)
    assert grid.insert_scan(Pose2D(), scan_of([np.nan])) == 0
    assert grid.width == 0 and grid.height == 0  # nothing to see: the grid stays empty
    assert grid.insert_scan(Pose2D(), scan_of([0.5], angle_min=0.0)) == 11
    assert grid.to_ros().max() == 70


def test_zero_range_beam_marks_only_the_sensor_cell():
    grid = fixed_grid()
    grid.insert_scan(Pose2D(0.01, 0.01, 0.0), scan_of([0.001], angle_min=0.0))
    assert np.count_nonzero(grid.log_odds) == 1
    assert grid.log_odds.max() == np.float32(L_OCC)


def test_grid_grows_to_hold_scans_and_keeps_content_and_alignment():
    rng = np.random.default_rng(11)
    grid = OccupancyGrid(RES, 40, 30, (0.0, 0.0))
    ranges = rng.uniform(0.5, 3.0, 360)
    grid.insert_scan(Pose2D(1.0, 0.75, 0.2), scan_of(ranges, -math.pi, math.pi / 180))
    before = grid.copy()
    grid.insert_scan(Pose2D(-20.0, -15.0, 0.0), scan_of(np.full(10, 1.0), 0.0, 0.01))
    grid.insert_scan(Pose2D(25.0, 30.0, 0.0), scan_of(np.full(10, 1.0), 0.0, 0.01))
    assert grid.width > before.width and grid.height > before.height
    shift = (np.array(before.origin) - np.array(grid.origin)) / RES
    np.testing.assert_allclose(shift, np.round(shift), atol=1e-6)
    col, row = (int(v) for v in np.round(shift))
    window = grid.log_odds[row : row + before.height, col : col + before.width]
    np.testing.assert_array_equal(window, before.log_odds)
    for x, y in ((-20.0, -15.0), (26.0, 30.0)):
        c, r = grid.world_to_cell(x, y)
        assert 0 <= c < grid.width and 0 <= r < grid.height
    assert grid.log_odds[grid.world_to_cell(26.0, 30.0)[::-1]] == np.float32(L_OCC)


def test_fixed_grid_clips_rays_at_its_border():
    grid = OccupancyGrid(RES, 20, 20, (0.0, 0.0), grow=False)
    grid.insert_scan(Pose2D(0.51, 0.51, 0.0), scan_of([5.0], angle_min=0.0))
    assert grid.shape == (20, 20)
    assert np.count_nonzero(grid.log_odds) == 10
    assert not np.any(grid.log_odds > 0.0)


def test_world_and_cell_coordinates_are_inverse_also_with_origin_yaw():
    for yaw in (0.0, 0.7, -2.5):
        grid = OccupancyGrid(0.1, 30, 20, (3.0, -1.0), origin_yaw=yaw)
        cols, rows = np.meshgrid(np.arange(30), np.arange(20))
        x, y = grid.cell_to_world(cols.ravel(), rows.ravel())
        col, row = grid.world_to_cell(x, y)
        np.testing.assert_array_equal(col, cols.ravel())
        np.testing.assert_array_equal(row, rows.ravel())
    grid = OccupancyGrid(0.1, 30, 20, (3.0, -1.0), origin_yaw=math.pi / 2)
    x, y = grid.cell_to_world(0, 0)
    assert x == pytest.approx(2.95) and y == pytest.approx(-0.95)


def test_scan_lands_in_the_same_world_place_on_a_rotated_grid():
    yaw = 0.6
    grid = OccupancyGrid(RES, 200, 200, (-5.0, -5.0), origin_yaw=yaw, grow=False)
    pose = Pose2D(0.23, 0.41, 1.1)
    grid.insert_scan(pose, scan_of([2.0], angle_min=0.0))
    rows, cols = np.nonzero(grid.log_odds > 0.0)
    x, y = grid.cell_to_world(cols, rows)
    end = (pose.x + 2.0 * math.cos(pose.theta), pose.y + 2.0 * math.sin(pose.theta))
    assert math.hypot(x[0] - end[0], y[0] - end[1]) <= RES * math.sqrt(0.5) + 1e-9


def test_to_ros_reports_unknown_and_percent():
    grid = OccupancyGrid(RES, 3, 2)
    grid.log_odds[:] = [[0.0, L_OCC, L_FREE], [L_MAX, L_MIN, 1e-7]]
    np.testing.assert_array_equal(grid.to_ros(), [[-1, 70, 40], [97, 12, 50]])
    probability = grid.probabilities()
    assert probability.dtype == np.float32 and probability[0, 0] == 0.5


def test_from_ros_round_trips_every_ros_value():
    values = np.arange(-1, 101, dtype=np.int8).reshape(6, 17)
    grid = OccupancyGrid.from_ros(values, 0.1, (1.0, 2.0))
    np.testing.assert_array_equal(grid.to_ros(), values)
    assert grid.origin == (1.0, 2.0) and grid.resolution == 0.1
    odd = OccupancyGrid.from_ros(np.array([[-5, 101, 127, -128]], dtype=np.int8), 0.1, (0, 0))
    np.testing.assert_array_equal(odd.to_ros(), [[-1, -1, -1, -1]])


def test_cropped_keeps_world_positions_of_observed_cells():
    grid = OccupancyGrid(RES)
    grid.insert_scan(Pose2D(1.0, 2.0, 0.3), scan_of(np.full(180, 1.5)))
    small = grid.cropped(margin=2)
    assert small.width < grid.width and small.height < grid.height
    assert np.count_nonzero(small.log_odds) == np.count_nonzero(grid.log_odds)
    rows, cols = np.nonzero(small.log_odds)
    x, y = small.cell_to_world(cols, rows)
    c, r = grid.world_to_cell(x, y)
    np.testing.assert_array_equal(grid.log_odds[r, c], small.log_odds[rows, cols])


def test_bad_parameters_are_rejected_with_clear_errors():
    with pytest.raises(ValueError, match="resolution"):
        OccupancyGrid(0.0)
    with pytest.raises(ValueError, match="l_min"):
        OccupancyGrid(RES, l_free=0.3)
    with pytest.raises(ValueError, match="sensor position"):
        OccupancyGrid(RES).integrate_points((np.nan, 0.0), np.zeros((1, 2)), [True])


def test_growth_to_an_absurd_size_is_a_clear_error_and_keeps_the_grid():
    grid = OccupancyGrid(RES)
    grid.insert_scan(Pose2D(), scan_of([1.0], angle_min=0.0))
    before = grid.copy()
    with pytest.raises(ValueError, match="MAX_CELLS"):
        grid.insert_scan(Pose2D(1e6, 0.0, 0.0), scan_of([1.0], angle_min=0.0))
    np.testing.assert_array_equal(grid.log_odds, before.log_odds)
    assert grid.origin == before.origin


reading = st.one_of(
    st.floats(0.0, 5.0),
    st.sampled_from([np.nan, np.inf, -np.inf, 4.0, 0.05]),
)


@settings(max_examples=60, deadline=None)
@given(
    ranges=st.lists(reading, min_size=1, max_size=40),
    x=st.floats(-3.0, 3.0),
    y=st.floats(-3.0, 3.0),
    theta=st.floats(-math.pi, math.pi),
    clear=st.sampled_from([None, 1.5]),
)
def test_one_scan_marks_only_end_cells_of_real_returns_and_each_cell_once(
    ranges, x, y, theta, clear
):
    grid = OccupancyGrid(RES)
    scan = LaserScan.create(0.0, ranges, -1.2, 0.06, 0.1, 4.0)
    pose = Pose2D(x, y, theta)
    grid.insert_scan(pose, scan, max_clear_range=clear)
    valid = scan.valid_mask()
    angles = scan.angles()[valid] + theta
    r = scan.ranges[valid].astype(np.float64)
    end_cells = set(
        zip(*grid.world_to_cell(x + r * np.cos(angles), y + r * np.sin(angles)), strict=True)
    )
    rows, cols = np.nonzero(grid.log_odds > 0.0)
    assert set(zip(cols.tolist(), rows.tolist(), strict=True)) <= end_cells
    values = set(grid.log_odds[grid.log_odds != 0.0].tolist())
    assert values <= {np.float32(L_FREE).item(), np.float32(L_OCC).item()}
