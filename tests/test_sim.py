"""Tests of the simulator: kernels against slow references, sensor statistics, routes, output."""

from __future__ import annotations

import dataclasses
import math
from collections import deque

import numpy as np
import pytest
from typer.testing import CliRunner

from slamcore.cli import app
from slamcore.grid import OccupancyGrid
from slamcore.io.carmen import read_log
from slamcore.io.tum import read_tum
from slamcore.sim import (
    LIDAR_PRESETS,
    ROUTE_CLEARANCE_M,
    SIM_EPOCH_S,
    ImuNoise,
    LidarModel,
    OdometryNoise,
    Simulator,
    TravelMeter,
    World,
    make_world,
    world_from_ros_map,
)
from slamcore.sim._kernels import (
    cast_rays,
    cast_rays_skipping,
    flood_fill,
    noisy_readings,
    occlude_with_discs,
    squared_distance_transform,
)
from slamcore.sim.mapfile import write_ros_map
from slamcore.sim.people import Person
from slamcore.sim.robot import integrate_arc, split_legs
from slamcore.sim.routes import exploration_route
from slamcore.sim.sensors import Imu, WheelOdometry
from slamcore.types import LaserScan, Pose2D

# A one-beam, 1 Hz LiDAR: cheap scans for tests that only need the motion.
CHEAP_LIDAR = LidarModel("cheap", 1, 0.0, 0.01, 0.0, 10.0, 1.0)


def box_world(width_m=10.0, height_m=6.0, resolution=0.05, route=((2.0, 3.0), (8.0, 3.0))):
    """A closed rectangular room with one-cell walls."""
    w, h = int(round(width_m / resolution)), int(round(height_m / resolution))
    occupied = np.zeros((h, w), dtype=bool)
    occupied[0, :] = occupied[-1, :] = occupied[:, 0] = occupied[:, -1] = True
    return World("box", occupied, resolution, (0.0, 0.0), np.array(route, dtype=float))


# -- ray casting --------------------------------------------------------------------------


def cast_reference(occupied, origin, resolution, x, y, angle, range_max, step_fraction=0.01):
    """Slow reference: march along the ray in tiny steps; first occupied cell gives the range."""
    step = resolution * step_fraction
    distances = np.arange(0.0, range_max + step, step)
    px = x + distances * math.cos(angle)
    py = y + distances * math.sin(angle)
    cols = np.floor((px - origin[0]) / resolution).astype(int)
    rows = np.floor((py - origin[1]) / resolution).astype(int)
    inside = (rows >= 0) & (rows < occupied.shape[0]) & (cols >= 0) & (cols < occupied.shape[1])
    hit = np.zeros(distances.shape, dtype=bool)
    hit[inside] = occupied[rows[inside], cols[inside]]
    index = np.flatnonzero(hit)
    return math.inf if index.size == 0 else float(distances[index[0]])


def test_ray_casting_matches_slow_marching_reference():
    rng = np.random.default_rng(1)
    occupied = rng.random((40, 60)) < 0.04
    origin, resolution = (-1.0, 2.0), 0.1
    n = 300
    xs = rng.uniform(-2.0, 6.0, n)  # some rays start outside the grid
    ys = rng.uniform(1.0, 7.0, n)
    angles = rng.uniform(-math.pi, math.pi, n)
    out = np.empty(n)
    cast_rays(occupied, origin[0], origin[1], resolution, xs, ys, angles, 8.0, out)
    expected = np.array(
        [
            cast_reference(occupied, origin, resolution, xs[i], ys[i], angles[i], 8.0)
            for i in range(n)
        ]
    )
    hits = np.isfinite(expected)
    assert 50 < hits.sum() < n - 50  # both cases are exercised
    np.testing.assert_array_equal(np.isfinite(out), hits)
    # The exact range is never beyond the marched one and at most one march step before it.
    assert np.all(out[hits] <= expected[hits] + 1e-9)
    assert np.all(out[hits] >= expected[hits] - resolution * 0.01 - 1e-9)


def clearance_cells(occupied):
    return np.sqrt(np.minimum(squared_distance_transform(occupied), 1e12)).astype(np.float32)


@pytest.mark.parametrize("density", [0.0, 0.002, 0.05])
def test_skipping_ray_caster_gives_the_same_ranges_as_plain_traversal(density):
    rng = np.random.default_rng(11)
    occupied = rng.random((300, 400)) < density
    occupied[100:105, 50:350] = True  # a long wall
    n = 4000
    xs, ys = rng.uniform(-1.0, 21.0, n), rng.uniform(-1.0, 16.0, n)
    angles = rng.uniform(-math.pi, math.pi, n)
    angles[:8] = [0.0, math.pi / 2, math.pi, -math.pi / 2] * 2  # axis-aligned rays
    plain, skipping = np.empty(n), np.empty(n)
    cast_rays(occupied, 0.0, 0.0, 0.05, xs, ys, angles, 18.0, plain)
    cast_rays_skipping(
        occupied, clearance_cells(occupied), 0.0, 0.0, 0.05, xs, ys, angles, 18.0, skipping
    )
    np.testing.assert_array_equal(np.isinf(plain), np.isinf(skipping))
    finite = np.isfinite(plain)
    np.testing.assert_allclose(skipping[finite], plain[finite], rtol=0, atol=1e-9)


def test_skipping_ray_caster_matches_plain_traversal_in_the_hospital():
    world = make_world("hospital")
    lidar = LIDAR_PRESETS["tim781"]
    rng = np.random.default_rng(12)
    for x, y in zip(rng.uniform(1.0, 53.0, 20), rng.uniform(6.5, 8.5, 20), strict=True):
        pose = np.array([x, y, rng.uniform(-math.pi, math.pi)])
        fast = lidar.true_ranges(world, pose)
        angles = pose[2] + lidar.spec.angles()
        sx, sy = x + 0.2 * math.cos(pose[2]), y + 0.2 * math.sin(pose[2])
        slow = np.empty(lidar.n_beams)
        cast_rays(
            world.occupied,
            *world.origin,
            world.resolution,
            np.full(lidar.n_beams, sx),
            np.full(lidar.n_beams, sy),
            angles,
            lidar.range_max,
            slow,
        )
        np.testing.assert_allclose(fast, slow, rtol=0, atol=1e-9)


def test_beam_towards_a_wall_returns_the_exact_distance():
    resolution = 0.05
    occupied = np.zeros((400, 200), dtype=bool)
    occupied[:, 100:] = True  # a wall whose face is at x = 5.0 m
    angles = np.array([0.0, math.radians(30.0), math.radians(-60.0)])
    out = np.empty(3)
    cast_rays(occupied, 0.0, 0.0, resolution, np.full(3, 1.0), np.full(3, 10.0), angles, 30.0, out)
    np.testing.assert_allclose(out, 4.0 / np.cos(angles), rtol=0, atol=1e-9)


def test_rays_that_hit_nothing_are_inf_and_a_ray_inside_a_wall_is_zero():
    occupied = np.zeros((20, 20), dtype=bool)
    occupied[5, 5] = True
    out = np.empty(3)
    xs = np.array([0.55, 0.1, 0.1])
    ys = np.array([0.55, 0.1, 0.1])
    angles = np.array([0.0, math.pi / 2 + 0.3, 0.0])
    cast_rays(occupied, 0.0, 0.0, 0.1, xs, ys, angles, 0.3, out)
    assert out[0] == 0.0  # starts in the occupied cell
    assert math.isinf(out[1])  # leaves the grid without a hit
    assert math.isinf(out[2])  # nothing within range_max


def test_ray_exactly_along_a_cell_boundary_is_handled():
    occupied = np.zeros((10, 10), dtype=bool)
    occupied[3, 7] = True
    out = np.empty(1)
    cast_rays(occupied, 0.0, 0.0, 1.0, np.array([0.5]), np.array([3.0]), np.array([0.0]), 20.0, out)
    assert out[0] == pytest.approx(6.5)


# -- distance transform and geodesic planning ---------------------------------------------


def test_distance_transform_matches_brute_force():
    rng = np.random.default_rng(2)
    occupied = rng.random((23, 31)) < 0.05
    occupied[0, 0] = True
    squared = squared_distance_transform(occupied)
    rows, cols = np.nonzero(occupied)
    grid_r, grid_c = np.mgrid[0:23, 0:31]
    brute = ((grid_r[..., None] - rows) ** 2 + (grid_c[..., None] - cols) ** 2).min(axis=-1)
    np.testing.assert_allclose(squared, brute)


def test_distance_transform_of_an_empty_grid_is_huge():
    assert squared_distance_transform(np.zeros((4, 5), dtype=bool)).min() > 1e18


def test_flood_fill_matches_a_breadth_first_reference():
    rng = np.random.default_rng(15)
    passable = rng.random((30, 40)) > 0.35
    passable[0, 0] = True
    reached = flood_fill(passable, np.array([0]), np.array([0]))
    expected = np.zeros_like(passable)
    expected[0, 0] = True
    queue = deque([(0, 0)])
    while queue:
        r, c = queue.popleft()
        for rr, cc in ((r + 1, c), (r - 1, c), (r, c + 1), (r, c - 1)):
            if 0 <= rr < 30 and 0 <= cc < 40 and passable[rr, cc] and not expected[rr, cc]:
                expected[rr, cc] = True
                queue.append((rr, cc))
    np.testing.assert_array_equal(reached, expected)
    diagonal = np.ones((3, 3), dtype=bool)
    diagonal[[0, 1, 2], [2, 1, 0]] = False  # a diagonal wall is not crossed
    assert not flood_fill(diagonal, np.array([0]), np.array([0]))[2, 2]


def test_true_map_of_a_built_in_world_shows_the_outside_as_unknown():
    world = make_world("office")
    data = world.to_ros()
    assert data[0, 0] == -1 and data[-1, -1] == -1  # beyond the exterior walls
    cols, rows = world.world_to_cell(np.array([[15.0, 7.0], [0.1 - 0.2, 10.0]]))
    assert data[rows[0], cols[0]] == 0 and data[rows[1], cols[1]] == 100  # inside; a wall
    assert set(np.unique(data)) == {-1, 0, 100}


# -- LiDAR ---------------------------------------------------------------------------------


def test_lidar_presets_have_the_documented_geometry():
    tim = LIDAR_PRESETS["tim781"]
    assert tim.n_beams == 811 and tim.rate_hz == 15.0 and tim.range_max == 25.0
    assert math.degrees(tim.field_of_view) == pytest.approx(270.0)
    assert math.degrees(tim.angle_increment) == pytest.approx(1 / 3)
    rp = LIDAR_PRESETS["rplidar_a1"]
    assert rp.n_beams == 360 and rp.rate_hz == 5.5 and rp.range_max == 12.0
    lms = LIDAR_PRESETS["sick_lms"]
    assert lms.n_beams == 180 and lms.angle_min == pytest.approx(-math.pi / 2)
    assert math.degrees(lms.angle_increment) == pytest.approx(1.0)
    assert tim.spec.mount == Pose2D(0.2, 0.0, 0.0)


def test_range_noise_and_dropouts_have_the_configured_statistics():
    model = LidarModel(
        "test", 20000, 0.0, 1e-4, 0.1, 20.0, 10.0, range_noise_std=0.03, dropout_probability=0.1
    )
    true = np.full(20000, 5.0)
    ranges = model.measure(true, np.random.default_rng(4))
    assert ranges.dtype == np.float32
    dropped = np.isnan(ranges)
    assert dropped.mean() == pytest.approx(0.1, abs=0.01)
    assert np.std(ranges[~dropped]) == pytest.approx(0.03, rel=0.05)
    assert np.mean(ranges[~dropped]) == pytest.approx(5.0, abs=0.002)


def test_proportional_range_noise_grows_with_range():
    model = LidarModel("test", 10000, 0.0, 1e-4, 0.0, 50.0, 10.0, range_noise_fraction=0.01)
    near = model.measure(np.full(10000, 2.0), np.random.default_rng(5))
    far = model.measure(np.full(10000, 20.0), np.random.default_rng(5))
    assert np.std(far) == pytest.approx(10 * np.std(near), rel=1e-3)
    assert np.std(near) == pytest.approx(0.02, rel=0.05)


def test_no_hit_is_inf_too_close_is_nan_and_both_are_not_valid_returns():
    model = LidarModel("test", 4, 0.0, 0.1, 0.5, 10.0, 10.0)
    ranges = model.measure(np.array([np.inf, 0.2, 3.0, 10.5]), np.random.default_rng(0))
    assert math.isinf(ranges[0]) and math.isnan(ranges[1]) and ranges[2] == 3.0
    assert math.isinf(ranges[3])
    scan = LaserScan.create(0.0, ranges, 0.0, 0.1, 0.5, 10.0)
    np.testing.assert_array_equal(scan.valid_mask(), [False, False, True, False])


def test_scans_in_an_empty_world_have_no_returns():
    world = World("open", np.zeros((200, 200), bool), 0.05, (0.0, 0.0), [(2.0, 5.0), (8.0, 5.0)])
    scans = [e.message for e in Simulator(world, seed=0).stream(duration_s=1.0) if e.kind == "scan"]
    assert len(scans) == 16
    for scan in scans:
        assert np.isinf(scan.ranges[~np.isnan(scan.ranges)]).all()  # dropouts stay NaN
        assert not scan.valid_mask().any() and scan.points().shape == (0, 2)


def test_lidar_model_rejects_bad_settings():
    with pytest.raises(ValueError):
        LidarModel("bad", 0, 0.0, 0.1, 0.0, 10.0, 10.0)
    with pytest.raises(ValueError):
        LidarModel("bad", 10, 0.0, 0.1, 0.0, 10.0, 0.0)
    with pytest.raises(ValueError):
        LidarModel("bad", 10, 0.0, 0.1, 0.0, 10.0, 10.0, dropout_probability=1.5)


def test_noise_free_scan_matches_the_true_pose_and_mount():
    world = box_world()
    lidar = LidarModel("exact", 4, 0.0, math.pi / 2, 0.0, 30.0, 5.0, mount=Pose2D(0.3, 0.0, 0.0))
    sim = Simulator(world, lidar=lidar, seed=0)
    scans = [e for e in sim.stream(duration_s=3.0) if e.kind == "scan"]
    assert len(scans) == 16
    for event in scans:
        pose = event.true_pose
        assert abs(pose.theta) < 1e-9  # the route is a straight line east
        laser_x = pose.x + 0.3
        # The room's inner faces: x in [0.05, 9.95], y in [0.05, 5.95].
        expected = [9.95 - laser_x, 5.95 - pose.y, laser_x - 0.05, pose.y - 0.05]
        np.testing.assert_allclose(event.message.ranges, expected, atol=1e-5)


def test_sweeping_scan_measures_each_beam_from_the_pose_at_its_own_time():
    world = box_world()
    lidar = LidarModel("sweep", 4, 0.0, math.pi / 2, 0.0, 30.0, 5.0, sweep_motion=True)
    assert lidar.time_increment == pytest.approx(0.05)
    events = list(Simulator(world, lidar=lidar, seed=0).stream(duration_s=6.0))
    x_at = {round(e.timestamp - SIM_EPOCH_S, 2): e.true_pose.x for e in events if e.kind == "imu"}
    moving = 0
    for event in (e for e in events if e.kind == "scan"):
        t = round(event.timestamp - SIM_EPOCH_S, 2)
        if t < 0.2:
            continue
        east, north, west, south = event.message.ranges
        assert east == pytest.approx(9.95 - x_at[round(t - 0.15, 2)], abs=1e-5)
        assert west == pytest.approx(x_at[round(t - 0.05, 2)] - 0.05, abs=1e-5)
        assert south == pytest.approx(2.95, abs=1e-5) and north == pytest.approx(2.95, abs=1e-5)
        moving += x_at[round(t - 0.15, 2)] < event.true_pose.x - 0.01
    assert moving > 10  # the distortion shows while the robot drives


# -- odometry and IMU ------------------------------------------------------------------------


def drive(world, seed=0, **kwargs):
    """Drive the whole route; odometry at 10 Hz (8 cm apart at top speed), IMU at 1 Hz."""
    kwargs = {"odom_rate_hz": 10.0, "imu": ImuNoise(rate_hz=1.0), **kwargs}
    return list(Simulator(world, lidar=CHEAP_LIDAR, seed=seed, **kwargs).stream())


def test_perfect_odometry_equals_the_true_pose():
    events = drive(box_world(), odometry=OdometryNoise.perfect())
    odom = [e for e in events if e.kind == "odom"]
    for event in odom:
        assert event.message.x == pytest.approx(event.true_pose.x, abs=1e-9)
        assert event.message.y == pytest.approx(event.true_pose.y, abs=1e-9)
        assert event.message.theta == pytest.approx(event.true_pose.theta, abs=1e-9)


def test_wheel_radius_error_scales_distance_and_track_width_error_scales_turns():
    perfect = OdometryNoise.perfect()
    noise = dataclasses.replace(perfect, wheel_radius_error=0.05)
    wheels = WheelOdometry(noise, np.zeros(3), np.random.default_rng(0), 0.0)
    wheels.advance(10.0, 0.0, 0.0, 1.0)
    assert wheels.pose[0] == pytest.approx(10.5)
    noise = dataclasses.replace(perfect, track_width_error=0.1)
    wheels = WheelOdometry(noise, np.zeros(3), np.random.default_rng(0), 0.0)
    _, turn = wheels.advance(0.0, 1.0, 0.0, 1.0)
    assert turn == pytest.approx(1.0 / 1.1)
    noise = dataclasses.replace(perfect, wheel_radius_mismatch=0.01)
    wheels = WheelOdometry(noise, np.zeros(3), np.random.default_rng(0), 0.0)
    _, turn = wheels.advance(1.0, 0.0, 0.0, 1.0)
    assert turn == pytest.approx(0.01 / perfect.track_width)  # drifts left when right reads more


def test_random_odometry_noise_grows_with_the_square_root_of_distance_and_turn():
    noise = dataclasses.replace(
        OdometryNoise.perfect(),
        translation_noise=0.02,
        rotation_noise=0.03,
        rotation_per_distance=0.0,
    )
    rng = np.random.default_rng(6)
    moves, turns = [], []
    for _ in range(4000):
        wheels = WheelOdometry(noise, np.zeros(3), rng, 0.0)
        moves.append(wheels.advance(4.0, 0.0, 0.0, 1.0)[0])
        turns.append(wheels.advance(0.0, 2.25, 1.0, 2.0)[1])
    assert np.std(moves) == pytest.approx(0.02 * 2.0, rel=0.06)
    assert np.std(turns) == pytest.approx(0.03 * 1.5, rel=0.06)
    assert np.mean(moves) == pytest.approx(4.0, abs=0.003)


def test_zero_motion_gives_no_odometry_drift():
    wheels = WheelOdometry(
        OdometryNoise(), np.array([1.0, 2.0, 0.5]), np.random.default_rng(0), 0.0
    )
    for k in range(100):
        wheels.advance(0.0, 0.0, k * 0.02, (k + 1) * 0.02)
    np.testing.assert_array_equal(wheels.pose, [1.0, 2.0, 0.5])


def test_wheel_slip_events_are_recorded_and_make_one_wheel_over_read():
    noise = dataclasses.replace(OdometryNoise.perfect(), slip_rate_per_min=30.0)
    wheels = WheelOdometry(noise, np.zeros(3), np.random.default_rng(7), 0.0)
    dt = 0.02
    extra = []
    for k in range(3000):  # 60 s of driving straight at 0.5 m/s
        distance, turn = wheels.advance(0.5 * dt, 0.0, k * dt, (k + 1) * dt)
        extra.append((distance - 0.5 * dt, turn))
    events = wheels.slip_events
    assert 15 <= len(events) <= 50  # about 30 per minute
    for event in events:
        assert event.wheel in ("left", "right")
        assert 0.1 <= event.fraction <= 0.4 and 0.3 <= event.end - event.start <= 1.0
    starts, ends = np.arange(3000) * dt, np.arange(1, 3001) * dt
    inside = np.zeros(3000, dtype=bool)
    touched = np.zeros(3000, dtype=bool)
    for event in events:
        inside |= (starts >= event.start) & (ends <= event.end)
        touched |= (ends > event.start) & (starts < event.end)
    extra = np.array(extra)
    assert inside.any()
    np.testing.assert_allclose(extra[~touched], 0.0, atol=1e-12)  # no slip, perfect odometry
    assert np.all(extra[inside, 0] > 0.0)  # the slipping wheel reads more travel
    assert np.all(np.abs(extra[inside, 1]) > 0.0)  # and the heading reads a false turn


def test_imu_at_rest_shows_its_bias_and_noise():
    noise = ImuNoise(gyro_bias=0.01, gyro_bias_walk=0.0, gyro_noise_density=1e-3)
    imu = Imu(noise, 0.0, np.random.default_rng(8))
    gyro = np.array([imu.measure(0.0, 0.0, 0.0, 0.0)[0] for _ in range(10000)])
    assert np.mean(gyro) == pytest.approx(0.01, abs=4e-4)  # 4 standard errors
    assert np.std(gyro) == pytest.approx(1e-3 * math.sqrt(100.0), rel=0.08)


def test_gyro_bias_random_walk_grows_with_the_square_root_of_time():
    noise = ImuNoise(gyro_bias=0.0, gyro_bias_walk=0.01, gyro_noise_density=0.0)
    rng = np.random.default_rng(9)
    final = [Imu(noise, 0.0, rng) for _ in range(400)]
    for imu in final:
        for _ in range(400):  # 4 s at 100 Hz
            imu.measure(0.0, 0.0, 0.0, 0.0)
    assert np.std([imu.bias for imu in final]) == pytest.approx(0.01 * 2.0, rel=0.1)


def test_gyro_scale_error_scales_the_measured_yaw_rate():
    noise = dataclasses.replace(ImuNoise.perfect(), gyro_scale_error=0.01)
    imu = Imu(noise, 0.0, np.random.default_rng(0))
    gyro, *_ = imu.measure(0.5, 0.0, 0.0, 0.0)
    assert gyro == pytest.approx(0.505)


def test_perfect_imu_reports_true_yaw_rate_and_yaw():
    events = Simulator(
        make_world("office"), lidar=CHEAP_LIDAR, imu=ImuNoise.perfect(), seed=0
    ).stream(duration_s=40.0)
    imu = [e for e in events if e.kind == "imu"]
    yaw = np.unwrap([e.true_pose.theta for e in imu])
    rates = np.diff(yaw) / 0.01
    gyro = np.array([e.message.gyro_z for e in imu])
    # Gyro at sample k is the rate over [t_k, t_k + dt].
    np.testing.assert_allclose(gyro[:-1], rates, atol=1e-6)
    np.testing.assert_allclose(
        [e.message.yaw for e in imu], [e.true_pose.theta for e in imu], atol=1e-12
    )
    assert max(abs(g) for g in gyro) > 0.3  # it did turn


# -- the simulator ---------------------------------------------------------------------------


def test_stream_is_deterministic_for_a_seed_and_differs_between_seeds():
    world = make_world("corridor")

    def first(seed):
        return list(Simulator(world, seed=seed).stream(duration_s=3.0))

    a, b, c = first(5), first(5), first(6)
    assert len(a) == len(b) == 151 + 301 + 46
    for x, y in zip(a, b, strict=True):
        assert x.kind == y.kind and x.true_pose == y.true_pose
        if x.kind == "scan":
            np.testing.assert_array_equal(x.message.ranges, y.message.ranges)
        else:
            assert x.message == y.message
    scans_a = [e.message.ranges for e in a if e.kind == "scan"]
    scans_c = [e.message.ranges for e in c if e.kind == "scan"]
    assert not np.array_equal(scans_a[3], scans_c[3], equal_nan=True)


def test_world_is_deterministic_for_a_seed():
    a, b = make_world("hospital", seed=3), make_world("hospital", seed=3)
    np.testing.assert_array_equal(a.occupied, b.occupied)
    assert not np.array_equal(a.occupied, make_world("hospital", seed=4).occupied)


def test_events_are_time_ordered_at_the_sensor_rates_from_the_epoch():
    sim = Simulator(make_world("loop"), seed=0, odom_rate_hz=40.0)
    events = list(sim.stream(duration_s=2.0))
    times = np.array([e.timestamp for e in events])
    assert times[0] == SIM_EPOCH_S and np.all(np.diff(times) >= 0.0)
    for kind, rate in (("odom", 40.0), ("imu", 100.0), ("scan", 15.0)):
        stamps = np.array([e.timestamp for e in events if e.kind == kind]) - SIM_EPOCH_S
        assert stamps.size == int(2.0 * rate) + 1
        np.testing.assert_allclose(np.diff(stamps), 1.0 / rate, atol=1e-6)
    assert sim.laser_spec == LIDAR_PRESETS["tim781"].spec


def test_stream_is_lazy():
    stream = Simulator(make_world("hospital"), seed=0).stream()
    first = next(stream)
    assert first.kind == "odom" and first.timestamp == SIM_EPOCH_S
    stream.close()


def test_true_poses_follow_exact_arcs_between_events():
    sim = Simulator(make_world("loop"), lidar=CHEAP_LIDAR, seed=0)
    events = [e for e in sim.stream(duration_s=60.0) if e.kind == "imu"]
    poses = np.array([e.true_pose.as_array() for e in events])
    steps = np.hypot(*np.diff(poses[:, :2], axis=0).T)
    assert steps.max() <= sim.limits.max_speed * 0.01 + 1e-9  # never faster than the limit
    speeds = steps / 0.01
    assert np.abs(np.diff(speeds)).max() <= sim.limits.max_accel * 2 * 0.01 + 1e-6


def test_clock_offsets_shift_the_stamps_but_not_the_truth(tmp_path):
    world = make_world("corridor")
    plain = list(Simulator(world, seed=1).stream(duration_s=2.0))
    offsets = {"scan": 0.035, "imu": -0.004}
    shifted = list(Simulator(world, seed=1, clock_offsets=offsets).stream(duration_s=2.0))
    assert [e.kind for e in plain] == [e.kind for e in shifted]
    for a, b in zip(plain, shifted, strict=True):
        assert b.true_time == a.true_time == a.timestamp and b.true_pose == a.true_pose
        assert b.timestamp + offsets.get(b.kind, 0.0) == pytest.approx(a.timestamp, abs=1e-6)
    sim = Simulator(world, seed=1, clock_offsets=offsets)
    paths = sim.write(tmp_path, duration_s=1.0)
    truth = np.loadtxt(paths["truth"], usecols=0)
    assert truth[0] == SIM_EPOCH_S and np.all(np.diff(truth) > 0)  # true clock, no duplicates
    with pytest.raises(ValueError, match="unknown sensor"):
        Simulator(world, clock_offsets={"gps": 1.0})


def test_zero_duration_gives_one_reading_of_each_sensor():
    events = list(Simulator(make_world("corridor"), seed=0).stream(duration_s=0.0))
    assert [e.kind for e in events] == ["odom", "imu", "scan"]


def test_bad_arguments_are_rejected():
    world = make_world("corridor")
    with pytest.raises(ValueError):
        list(Simulator(world).stream(duration_s=-1.0))
    with pytest.raises(ValueError):
        list(Simulator(world, repeat=True).stream())
    with pytest.raises(ValueError):
        Simulator(world, odom_rate_hz=0.0)
    with pytest.raises(ValueError):
        make_world("nowhere")
    one_point = World("p", np.zeros((5, 5), bool), 0.1, (0, 0), np.array([[0.2, 0.2]]))
    with pytest.raises(ValueError):
        Simulator(one_point)


def test_after_the_route_the_robot_stands_still_until_the_duration():
    world = box_world(route=((2.0, 3.0), (3.0, 3.0)))
    events = list(Simulator(world, lidar=CHEAP_LIDAR, seed=0).stream(duration_s=20.0))
    assert events[-1].timestamp == pytest.approx(SIM_EPOCH_S + 20.0)
    late = [e for e in events if e.kind == "odom" and e.timestamp > SIM_EPOCH_S + 15.0]
    assert {e.true_pose for e in late} == {late[0].true_pose}
    assert late[0].true_pose.x == pytest.approx(3.0, abs=0.02)


def test_truth_has_one_row_per_odometry_or_scan_time():
    sim = Simulator(make_world("corridor"), seed=0)
    truth = sim.truth(duration_s=2.0)
    assert truth.shape == (101 + 31 - 11, 4)  # 11 scans share their time with an odometry reading
    assert np.all(np.diff(truth[:, 0]) > 0)


def test_repeat_needs_a_closed_route():
    with pytest.raises(ValueError, match="ends where it starts"):
        Simulator(box_world(), repeat=True)


def test_repeat_drives_the_route_again_until_the_duration():
    world = box_world(route=((2.0, 3.0), (4.0, 3.0), (2.0, 3.0)))
    events = list(Simulator(world, lidar=CHEAP_LIDAR, repeat=True).stream(duration_s=60.0))
    xs = np.array([e.true_pose.x for e in events if e.kind == "odom"])
    assert events[-1].timestamp == pytest.approx(SIM_EPOCH_S + 60.0)
    # Several round trips: x crosses 3.0 going east more than twice.
    crossings = np.sum((xs[:-1] < 3.0) & (xs[1:] >= 3.0))
    assert crossings >= 3


# -- worlds and routes ---------------------------------------------------------------------


@pytest.mark.parametrize("name", ["hospital", "corridor", "loop", "office"])
def test_driven_route_stays_clear_of_walls_and_returns_to_its_start(name):
    world = make_world(name)
    assert world.path_clearance(world.route) >= ROUTE_CLEARANCE_M
    events = drive(world)
    poses = np.array([e.true_pose.as_array() for e in events if e.kind == "odom"])
    assert world.clearance_at(poses[:, :2]).min() >= ROUTE_CLEARANCE_M - 0.05
    assert np.hypot(*(poses[-1, :2] - world.route[0])) < 0.05  # the loop closes
    length = np.hypot(*np.diff(poses[:, :2], axis=0).T).sum()
    assert length > 50.0


@pytest.mark.parametrize("seed", [1, 2])
def test_hospital_route_is_clear_for_other_seeds(seed):
    world = make_world("hospital", seed=seed)
    assert world.path_clearance(world.route) >= ROUTE_CLEARANCE_M


def test_hospital_has_a_ward_layout():
    world = make_world("hospital")
    x0, y0, x1, y1 = world.extent
    assert x1 - x0 > 50.0 and y1 - y0 > 15.0
    # The corridor centre line is free from end to end of the ward (carts parked aside leave
    # 0.55 m); the corridor walls beside it are mostly wall, broken by doors and the station.
    xs = np.arange(1.2, 47.5, 0.1)
    assert world.clearance_at(np.column_stack((xs, np.full_like(xs, 7.5)))).min() >= 0.5
    for wall_y in (6.225, 8.775):
        cols, rows = world.world_to_cell(np.column_stack((xs, np.full_like(xs, wall_y))))
        assert 0.5 < world.occupied[rows, cols].mean() < 0.95
    # The route visits rooms on both sides of the corridor.
    assert world.route[:, 1].max() > 11.0 and world.route[:, 1].min() < 4.0


def test_ros_map_world_loads_the_map_and_generates_a_clear_closed_route(tmp_path):
    data = np.zeros((120, 200), dtype=np.int8)  # 10 m x 6 m at 0.05 m
    data[0, :] = data[-1, :] = data[:, 0] = data[:, -1] = 100
    data[:80, 100] = 100  # an inner wall leaving a 2 m gap at the top
    data[50:60, 40:50] = 100  # a pillar
    data[:, 190:] = -1  # unknown strip on the east
    yaml_path = tmp_path / "room.yaml"
    write_ros_map(data, 0.05, (-1.0, 2.0), yaml_path)
    world = world_from_ros_map(yaml_path)
    np.testing.assert_array_equal(world.occupied, data == 100)
    assert world.origin == (-1.0, 2.0) and world.resolution == 0.05
    assert world.traversable is not None and not world.traversable[:, 190:].any()
    route = world.route
    assert route.shape[0] >= 3
    assert np.hypot(*(route[0] - route[-1])) < 1e-9
    assert world.path_clearance(route) >= ROUTE_CLEARANCE_M
    # The route explores both halves of the room.
    assert route[:, 0].min() < 3.0 and route[:, 0].max() > 5.0
    poses = np.array([e.true_pose.as_array() for e in drive(world) if e.kind == "odom"])
    assert world.clearance_at(poses[:, :2]).min() >= ROUTE_CLEARANCE_M - 0.05


def test_make_world_accepts_a_ros_map_path(tmp_path):
    data = np.zeros((60, 80), dtype=np.int8)
    data[0, :] = data[-1, :] = data[:, 0] = data[:, -1] = 100
    write_ros_map(data, 0.05, (0.0, 0.0), tmp_path / "small.yaml")
    world = make_world(str(tmp_path / "small.yaml"))
    assert world.name == "small" and world.occupied.shape == (60, 80)


def test_split_legs_breaks_only_at_sharp_corners():
    route = np.array([[0, 0], [5, 0], [6, 1], [6, 5], [0, 5]], dtype=float)
    legs = split_legs(route, math.radians(60))
    assert [len(leg) for leg in legs] == [4, 2]


def test_integrate_arc_is_exact_for_a_full_circle():
    pose = np.array([1.0, 2.0, 0.3])
    end = integrate_arc(pose, 0.5, 0.25, 2 * math.pi / 0.25)
    np.testing.assert_allclose(end, pose, atol=1e-9)


# -- output and CLI ---------------------------------------------------------------------------


def test_slam_sim_writes_log_ground_truth_and_map(tmp_path):
    result = CliRunner().invoke(
        app, ["sim", "corridor", "--out", str(tmp_path), "--duration", "2", "--seed", "3", "--slip"]
    )
    assert result.exit_code == 0, result.output
    records = list(read_log(tmp_path / "corridor.clf"))
    lasers = [r for r in records if r.kind == "laser"]
    assert len(lasers) == 31 and lasers[0].sensor == "ROBOTLASER1"
    assert lasers[0].message.n_beams == 811
    assert sum(r.kind == "odom" for r in records) == 101
    assert sum(r.sensor == "IMU" for r in records) == 201
    truth = read_tum(tmp_path / "corridor.tum")
    scan_times = np.array([r.message.timestamp for r in lasers])
    assert np.isin(scan_times, truth[:, 0]).all()
    # Logged laser poses are the true base pose composed with the mount (0.2 m forward).
    row = truth[np.searchsorted(truth[:, 0], scan_times[10])]
    logged = lasers[10].logged_pose
    assert logged.x == pytest.approx(row[1] + 0.2 * math.cos(row[3]), abs=1e-9)
    world = world_from_ros_map(tmp_path / "corridor_map.yaml", route=np.zeros((0, 2)))
    np.testing.assert_array_equal(world.occupied, make_world("corridor", seed=3).occupied)
    assert (tmp_path / "corridor.png").is_file() and (tmp_path / "corridor.json").is_file()


def test_slam_sim_perfect_odometry_logs_the_true_motion(tmp_path):
    result = CliRunner().invoke(
        app, ["sim", "loop", "-o", str(tmp_path), "-d", "1", "--odometry", "perfect", "--no-png"]
    )
    assert result.exit_code == 0, result.output
    lasers = [r for r in read_log(tmp_path / "loop.clf") if r.kind == "laser"]
    for record in lasers:  # the logged laser pose is the base odometry pose plus the mount
        assert record.logged_pose.x == pytest.approx(record.odom_pose.x + 0.2, abs=1e-9)
    assert not (tmp_path / "loop.png").exists()


def test_odometry_drift_of_the_presets_is_ordered():
    world = make_world("loop")

    def final_error(noise):
        events = drive(world, odometry=noise)
        last = [e for e in events if e.kind == "odom"][-1]
        return math.hypot(last.message.x - last.true_pose.x, last.message.y - last.true_pose.y)

    calibrated = final_error(OdometryNoise())
    assert 0.5 < calibrated < final_error(OdometryNoise.uncalibrated())


def test_slam_sim_drives_a_route_file_and_refuses_one_through_a_wall(tmp_path):
    good, bad = tmp_path / "good.txt", tmp_path / "bad.txt"
    good.write_text("# x y\n3.0 6.8\n8.0 6.8\n")
    bad.write_text("3.0 6.8\n3.0 20.0\n")
    result = CliRunner().invoke(
        app, ["sim", "office", "-o", str(tmp_path), "--route", str(good), "--no-png"]
    )
    assert result.exit_code == 0, result.output
    truth = np.loadtxt(tmp_path / "office.tum", usecols=(1, 2))
    assert truth[-1] == pytest.approx([8.0, 6.8], abs=0.02)
    result = CliRunner().invoke(app, ["sim", "office", "-o", str(tmp_path), "--route", str(bad)])
    assert result.exit_code == 1 and "from a wall" in result.output


def test_sick_lms_runs_are_written_as_flaser(tmp_path):
    sim = Simulator(make_world("office"), lidar=LIDAR_PRESETS["sick_lms"], seed=1)
    paths = sim.write(tmp_path, duration_s=1.0)
    lasers = [r for r in read_log(paths["log"]) if r.kind == "laser"]
    assert {r.sensor for r in lasers} == {"FLASER"} and len(lasers) == 11
    assert lasers[0].message.n_beams == 180


def test_slam_sim_reports_an_unknown_world_in_one_line():
    result = CliRunner().invoke(app, ["sim", "atlantis"])
    assert result.exit_code == 1
    assert "unknown world" in result.output and "Traceback" not in result.output


def test_map_from_the_logged_laser_poses_lies_on_the_true_walls(tmp_path):
    world = make_world("office")
    paths = Simulator(world, seed=2).write(tmp_path, duration_s=5.0)
    grid = OccupancyGrid(resolution=0.05)
    for record in read_log(paths["log"]):
        if record.kind == "laser":
            grid.insert_scan(record.logged_pose, record.message)
    rows, cols = np.nonzero(grid.to_ros() >= 65)
    assert rows.size > 300
    centres = np.column_stack(
        (grid.origin[0] + (cols + 0.5) * 0.05, grid.origin[1] + (rows + 0.5) * 0.05)
    )
    distance = world.clearance_at(centres)
    assert np.quantile(distance, 0.95) <= 0.05  # within a SLAM cell of a true wall


def test_exploration_route_starts_where_asked_and_rejects_a_start_in_a_wall():
    world = box_world()
    route = exploration_route(world, start=(2.0, 2.0), coverage_radius=2.0)
    assert np.hypot(*(route[0] - (2.0, 2.0))) < 0.1 and np.hypot(*(route[-1] - route[0])) < 1e-9
    assert world.path_clearance(route) >= ROUTE_CLEARANCE_M
    with pytest.raises(ValueError, match="not"):
        exploration_route(world, start=(0.1, 0.1))
    with pytest.raises(ValueError, match="no free space"):
        exploration_route(box_world(width_m=0.8, height_m=0.8))


# -- people --------------------------------------------------------------------------------


def test_disc_occlusion_matches_the_analytic_first_intersection():
    rng = np.random.default_rng(13)
    n, p = 2000, 6
    xs, ys = rng.uniform(0.0, 10.0, n), rng.uniform(0.0, 10.0, n)
    angles = rng.uniform(-math.pi, math.pi, n)
    centres, radii = rng.uniform(0.0, 10.0, (p, 2)), rng.uniform(0.1, 0.6, p)
    ranges = np.full(n, 8.0)
    occlude_with_discs(xs, ys, angles, centres, radii, ranges)
    expected = np.full(n, 8.0)
    d = np.column_stack((np.cos(angles), np.sin(angles)))
    for k in range(p):
        o = np.column_stack((xs, ys)) - centres[k]
        b = (o * d).sum(axis=1)
        c = (o * o).sum(axis=1) - radii[k] ** 2
        disc = b * b - c
        with np.errstate(invalid="ignore"):
            t = -b - np.sqrt(disc)
        ok = (c > 0) & (disc >= 0) & (t >= 0)  # outside the disc, in front of the beam
        expected[ok] = np.minimum(expected[ok], t[ok])
    np.testing.assert_allclose(ranges, expected, atol=1e-12)
    assert (ranges < 8.0).sum() > 50


def test_people_walk_back_and_forth_at_their_speed_with_pauses():
    person = Person((0.0, 0.0), (4.0, 0.0), speed=1.0, pause=2.0, phase=0.0)
    xs = [person.position(t)[0] for t in (0.0, 1.0, 4.0, 5.0, 6.0, 7.0, 10.0, 11.0, 12.0)]
    np.testing.assert_allclose(xs, [0.0, 1.0, 4.0, 4.0, 4.0, 3.0, 0.0, 0.0, 0.0], atol=1e-12)


def test_people_are_placed_clear_of_walls_and_seen_by_the_lidar_but_not_in_the_map():
    world = make_world("hospital")
    sim = Simulator(world, seed=4, people=8)
    assert len(sim.people) == 8
    for person in sim.people:
        path = np.array([person.start, person.end])
        assert world.path_clearance(path) >= person.radius + 0.1
    on_people = off_walls = 0
    for event in sim.stream(duration_s=20.0):
        if event.kind != "scan":
            continue
        pose = event.true_pose.compose(sim.lidar.mount)
        points = event.message.points()
        world_points = np.column_stack(
            (
                pose.x + np.cos(pose.theta) * points[:, 0] - np.sin(pose.theta) * points[:, 1],
                pose.y + np.sin(pose.theta) * points[:, 0] + np.cos(pose.theta) * points[:, 1],
            )
        )
        away = world.clearance_at(world_points) > 0.1
        centres = sim.people_at(event.timestamp)
        gap = np.hypot(*(world_points[:, None, :] - centres[None]).transpose(2, 0, 1)).min(axis=1)
        on_people += int((gap[away] < 0.22 + 0.1).sum())
        off_walls += int(away.sum())
    assert on_people > 50  # people show up in the scans
    assert on_people >= 0.95 * off_walls  # and every return away from the walls is a person


def test_noisy_readings_kernel_matches_a_numpy_reference():
    rng = np.random.default_rng(14)
    n = 5000
    true = rng.uniform(0.0, 12.0, n)
    true[rng.random(n) < 0.1] = np.inf
    normals, uniforms = rng.standard_normal(n), rng.random(n)
    out = np.empty(n, dtype=np.float32)
    noisy_readings(true, normals, uniforms, 0.05, 0.01, 0.03, 0.3, 10.0, out)
    with np.errstate(invalid="ignore"):
        reading = true + (0.05 + 0.01 * true) * normals
    expected = np.where(reading >= 10.0, np.inf, reading)
    expected = np.where((uniforms < 0.03) | (reading < 0.3), np.nan, expected)
    expected[np.isinf(true)] = np.inf
    np.testing.assert_array_equal(out, expected.astype(np.float32))


def test_travel_meter_sums_the_straight_steps_between_poses():
    meter = TravelMeter()
    assert meter.add(Pose2D(1.0, 1.0, 0.0)) == 0.0  # the first pose only starts the count
    assert meter.add(Pose2D(4.0, 5.0, 1.0)) == 5.0
    assert meter.add(Pose2D(4.0, 5.0, 2.0)) == 5.0  # turning on the spot is no travel
    assert meter.add(Pose2D(4.0, 3.0, 2.0)) == 7.0
