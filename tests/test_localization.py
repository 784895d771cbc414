"""Monte Carlo localization on a saved map: kernels, simulated accuracy, bad input, server."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from websockets.sync.client import connect

from slamcore.engine import build_engine, build_localizer, load_localizer
from slamcore.engine._localization_kernels import (
    likelihood_field_log_weights,
    squared_distance_transform,
)
from slamcore.engine.localization import LocalizationConfig, MonteCarloLocalizer
from slamcore.grid import OccupancyGrid, save_ros_map
from slamcore.sim import LIDAR_PRESETS, Simulator, make_world
from slamcore.types import LaserScan, LaserSpec, Odometry, Pose2D, SensorDataError
from tests.localization_fixtures import walled_room
from tests.server_fixtures import running_server

# --- kernels against slow references ------------------------------------------------------


def test_distance_transform_matches_brute_force():
    rng = np.random.default_rng(3)
    occupied = rng.random((23, 31)) < 0.04
    occupied[0, 0] = True
    rows, cols = np.nonzero(occupied)
    grid_rows, grid_cols = np.mgrid[0:23, 0:31]
    squared = (grid_rows[..., None] - rows) ** 2 + (grid_cols[..., None] - cols) ** 2
    np.testing.assert_allclose(squared_distance_transform(occupied), squared.min(axis=-1))


def test_distance_transform_of_a_map_without_walls_is_far_everywhere():
    assert (squared_distance_transform(np.zeros((4, 5), dtype=bool)) >= 1e19).all()


def _reference_log_weights(poses, points, distance, resolution, sigma, z_hit, z_rand, far):
    c, s = np.cos(poses[:, 2:3]), np.sin(poses[:, 2:3])
    x = poses[:, :1] + c * points[:, 0] - s * points[:, 1]
    y = poses[:, 1:2] + s * points[:, 0] + c * points[:, 1]
    cols, rows = np.floor(x / resolution).astype(int), np.floor(y / resolution).astype(int)
    inside = (cols >= 0) & (cols < distance.shape[1]) & (rows >= 0) & (rows < distance.shape[0])
    d = np.full(x.shape, far)
    d[inside] = distance[rows[inside], cols[inside]]
    density = z_hit * np.exp(-0.5 * (d / sigma) ** 2) / (np.sqrt(2 * np.pi) * sigma) + z_rand
    return np.log(density).sum(axis=1)


def test_likelihood_field_kernel_matches_numpy_reference():
    rng = np.random.default_rng(5)
    distance = rng.uniform(0.0, 2.0, (40, 50)).astype(np.float32)
    poses = np.column_stack((rng.uniform(-0.5, 3.0, 64), rng.uniform(-0.5, 2.5, 64),
                             rng.uniform(-np.pi, np.pi, 64)))  # fmt: skip
    points = rng.uniform(-1.5, 1.5, (37, 2))
    out = np.empty(64)
    args = (0.05, 0.2, 0.95, 0.002, 2.0)
    likelihood_field_log_weights(poses, points, distance, *args, out)
    np.testing.assert_allclose(out, _reference_log_weights(poses, points, distance, *args))


# --- accuracy in the simulator ------------------------------------------------------------


def _drive(localizer, sim, max_scans):
    """Feed the simulator's stream; return (distance driven m, position error m) per scan."""
    rows, distance, previous = [], 0.0, None
    for event in sim.stream():
        if event.kind == "odom":
            localizer.add_odometry(event.message)
        elif event.kind == "imu":
            localizer.add_imu(event.message)
        else:
            estimate = localizer.add_scan(event.message)
            truth = event.true_pose
            if previous is not None:
                distance += math.hypot(truth.x - previous.x, truth.y - previous.y)
            previous = truth
            rows.append((distance, math.hypot(estimate.x - truth.x, estimate.y - truth.y)))
            if len(rows) >= max_scans:
                break
    return np.array(rows)


def test_tracking_on_the_true_hospital_map_from_an_offset_initial_pose():
    world = make_world("hospital", seed=0)
    sim = Simulator(world, lidar=LIDAR_PRESETS["tim781"], seed=1)
    x, y, theta = world.start_pose()
    # 0.3 m and 10 degrees off, as a user clicking "2D Pose Estimate" would be
    start = Pose2D(x + 0.3 * math.cos(1.0), y + 0.3 * math.sin(1.0), theta + math.radians(10))
    localizer = build_localizer(world.to_occupancy_grid(), laser=sim.laser_spec,
                                seed=0, initial_pose=start)  # fmt: skip
    errors = _drive(localizer, sim, max_scans=1500)
    settled = errors[errors[:, 0] >= 2.0, 1]
    assert errors[-1, 0] > 35.0 and settled.size > 1000
    # measured (seed 1, 1500 scans, 41 m): RMSE 0.038 m, max 0.100 m after the first 2 m
    assert np.sqrt(np.mean(settled**2)) < 0.06
    assert settled.max() < 0.2
    trajectory = localizer.trajectory()
    assert trajectory.shape == (1500, 4) and np.isfinite(trajectory).all()


def test_global_localization_in_the_office_converges_within_a_few_metres():
    world = make_world("office", seed=0)
    sim = Simulator(world, lidar=LIDAR_PRESETS["tim781"], seed=1)
    config = LocalizationConfig(fusion={"slip": {"enabled": False}})
    localizer = build_localizer(world.to_occupancy_grid(), config, sim.laser_spec, seed=1)
    # the candidates the first scan weighs (test_localization_recovery.py)
    assert localizer.particles()[0].shape == (config.global_candidates, 3)
    errors = _drive(localizer, sim, max_scans=600)
    lost = np.flatnonzero(errors[:, 1] > 0.3)
    converged_after_m = 0.0 if lost.size == 0 else errors[lost[-1] + 1, 0]
    # measured: error below 0.3 m from the first scan on here (was 3.2 m from 5,000 uniform
    # poses, 0.4 to 7.7 m over simulator seeds 0-7); RMSE 0.019 m, max 0.043 m from 5 m on
    # (was 0.054 / 0.106 m before the distance-field fit)
    assert converged_after_m < 10.0
    after = errors[errors[:, 0] >= converged_after_m + 5.0, 1]
    assert after.size > 200
    assert np.sqrt(np.mean(after**2)) < 0.08 and after.max() < 0.2


# --- the filter's rules and bad input -----------------------------------------------------

N_BEAMS = 181
LASER = LaserSpec(N_BEAMS, -math.pi / 2, math.pi / (N_BEAMS - 1), 0.0, 30.0)


def _room(half_size=4.0, resolution=0.1) -> OccupancyGrid:
    origin = -half_size - resolution  # the room's centre at the map origin
    return walled_room(half_size, resolution, (origin, origin))


def _room_scan(t, x, y, theta):
    from server.sessions.warmup import room_ranges

    ranges = room_ranges(x, y, theta, N_BEAMS)
    return LaserScan.create(t, ranges, LASER.angle_min, LASER.angle_increment, 0.0, 30.0)


def _localizer(**config) -> MonteCarloLocalizer:
    config = {"particles": 300, "initial_sigma_xy": 0.1, "initial_sigma_theta": 0.05} | config
    return build_localizer(_room(), LocalizationConfig(**config), LASER, seed=0,
                           initial_pose=Pose2D(-1.0, 0.5, 0.0))  # fmt: skip


def test_filter_updates_only_after_the_robot_moved_update_min_d():
    localizer = _localizer(update_min_d=0.19)  # below 0.2: 4 * 0.05 m is 0.19999... m
    updates = []
    for i in range(12):  # 5 cm per scan: an update at the first scan, then every 4 scans
        x = -1.0 + 0.05 * i
        localizer.add_odometry(Odometry.create(float(i), x, 0.5, 0.0))
        updates.append(localizer.add_scan(_room_scan(float(i), x, 0.5, 0.0)).updated)
    assert updates == [True, False, False, False, True] + [False] * 3 + [True] + [False] * 3
    estimate = localizer.add_scan(_room_scan(12.0, x, 0.5, 0.0))
    # within 0.08 m: the distance fit puts walls at the wall cells' centres (maps built from
    # scans), half a 0.1 m cell behind this drawn room's faces
    assert abs(estimate.x - x) < 0.08 and abs(estimate.y - 0.5) < 0.05


def test_zero_motion_keeps_the_pose_and_does_not_update():
    localizer = _localizer()
    localizer.add_odometry(Odometry.create(0.0, 0.0, 0.0, 0.0))
    first = localizer.add_scan(_room_scan(0.0, -1.0, 0.5, 0.0))
    for t in (1.0, 2.0, 3.0):
        localizer.add_odometry(Odometry.create(t, 0.0, 0.0, 0.0))
        estimate = localizer.add_scan(_room_scan(t, -1.0, 0.5, 0.0))
        assert not estimate.updated and (estimate.x, estimate.y) == (first.x, first.y)


ENGINES = {"localizer": _localizer, "slam": lambda: build_engine(laser=LASER)}


@pytest.mark.parametrize("kind", ENGINES)
def test_wrong_beam_count_is_a_sensor_data_error_naming_ranges(kind):
    engine = ENGINES[kind]()
    scan = LaserScan.create(0.0, [1.0] * 7, LASER.angle_min, LASER.angle_increment)
    with pytest.raises(SensorDataError) as info:
        engine.add_scan(scan)
    assert info.value.field == "ranges" and "beam" in info.value.message


@pytest.mark.parametrize("kind", ENGINES)
def test_timestamps_going_backwards_are_sensor_data_errors(kind):
    engine = ENGINES[kind]()
    engine.add_odometry(Odometry.create(10.0, 0.0, 0.0, 0.0))
    with pytest.raises(SensorDataError) as info:
        engine.add_odometry(Odometry.create(1.0, 0.0, 0.0, 0.0))
    assert info.value.field == "timestamp"
    engine.add_scan(_room_scan(10.0, -1.0, 0.5, 0.0))
    with pytest.raises(SensorDataError) as info:
        engine.add_scan(_room_scan(9.0, -1.0, 0.5, 0.0))
    assert info.value.field == "timestamp"


@pytest.mark.parametrize("kind", ENGINES)
def test_nan_and_inf_ranges_mean_no_return_and_still_give_a_pose(kind):
    engine = ENGINES[kind]()
    engine.add_odometry(Odometry.create(0.0, 0.0, 0.0, 0.0))
    ranges = np.where(np.arange(N_BEAMS) % 2 == 0, np.nan, np.inf)
    scan = LaserScan.create(0.0, ranges, LASER.angle_min, LASER.angle_increment, 0.0, 30.0)
    estimate = engine.add_scan(scan)
    assert estimate.diagnostics["skipped"] == "too_few_valid_beams" and not estimate.updated
    assert np.isfinite([estimate.x, estimate.y, estimate.theta]).all()
    assert np.isfinite(estimate.covariance).all()


def test_a_scan_before_any_odometry_is_skipped_not_an_error():
    estimate = _localizer().add_scan(_room_scan(0.0, -1.0, 0.5, 0.0))
    assert estimate.diagnostics["skipped"] == "no_odometry"
    assert (estimate.x, estimate.y) == (-1.0, 0.5)


def test_checkpoint_round_trip_keeps_the_filter(tmp_path):
    localizer = _localizer()
    for i in range(6):
        localizer.add_odometry(Odometry.create(float(i), 0.1 * i, 0.0, 0.0))
        localizer.add_scan(_room_scan(float(i), -1.0 + 0.1 * i, 0.5, 0.0))
    localizer.save_checkpoint(tmp_path / "engine.npz")
    loaded = load_localizer(tmp_path / "engine.npz")
    np.testing.assert_array_equal(loaded.particles()[0], localizer.particles()[0])
    np.testing.assert_array_equal(loaded.trajectory(), localizer.trajectory())
    np.testing.assert_array_equal(loaded.grid.log_odds, localizer.grid.log_odds)
    loaded.add_odometry(Odometry.create(6.0, 0.6, 0.0, 0.0))
    estimate = loaded.add_scan(_room_scan(6.0, -0.4, 0.5, 0.0))
    assert abs(estimate.x + 0.4) < 0.08 and abs(estimate.y - 0.5) < 0.05  # 0.08: see above


def test_the_map_is_fixed_and_reported_once():
    localizer = _localizer()
    assert localizer.occupancy_grid() is localizer.grid
    version = localizer.map_version
    assert localizer.changed_tiles(0) == (version, None)
    assert localizer.changed_tiles(version) == (version, [])


# --- the server ---------------------------------------------------------------------------


def _json_ranges(ranges: np.ndarray) -> list[float | None]:
    return [float(r) if math.isfinite(r) else None for r in np.round(ranges, 4)]


def test_server_localizes_a_robot_on_a_saved_map(tmp_path):
    world = make_world("office", seed=0)
    sim = Simulator(world, lidar=LIDAR_PRESETS["tim781"], seed=2)
    save_ros_map(world.to_occupancy_grid(), tmp_path / "office.yaml")
    laser = sim.laser_spec.to_dict()
    x, y, theta = world.start_pose()
    with running_server(tmp_path / "data") as server, server.client() as client:
        files = {"yaml_file": ("office.yaml", (tmp_path / "office.yaml").read_bytes()),
                 "image_file": ("office.pgm", (tmp_path / "office.pgm").read_bytes())}  # fmt: skip
        response = client.post("/api/v1/maps/import", data={"name": "office"}, files=files)
        assert response.status_code == 201, response.text
        map_id = response.json()["id"]
        body = {"robot_id": "loc-1", "mode": "localization", "map_id": map_id, "laser": laser,
                "initial_pose": {"x": x + 0.2, "y": y - 0.2, "theta": theta + 0.1},
                "config": {"localization": {"particles": 300}}}  # fmt: skip
        response = client.post("/api/v1/sessions", json=body)
        assert response.status_code == 201, response.text
        session = response.json()
        assert session["mode"] == "localization" and session["map_id"] == map_id
        viewer = connect(f"{server.ws_url}/api/v1/sessions/{session['id']}/stream", max_size=None)
        base = f"/api/v1/sessions/{session['id']}"
        odometry, errors = [], []
        for event in sim.stream():
            if event.kind == "odom":
                o = event.message
                odometry.append({"timestamp": o.timestamp, "x": o.x, "y": o.y, "theta": o.theta})
            elif event.kind == "scan":
                assert client.post(f"{base}/odometry", json=odometry).status_code == 200
                odometry = []
                scan = {"timestamp": event.message.timestamp,
                        "ranges": _json_ranges(event.message.ranges)}  # fmt: skip
                response = client.post(f"{base}/scans?wait=true", json=scan)
                assert response.status_code == 200, response.text
                pose = client.get(f"{base}/pose").json()
                truth = event.true_pose
                errors.append(math.hypot(pose["x"] - truth.x, pose["y"] - truth.y))
                if len(errors) >= 200:
                    break
        errors = np.array(errors)
        assert np.sqrt(np.mean(errors[50:] ** 2)) < 0.1, errors[::20]
        messages = {}
        while "map_full" not in messages or "pose" not in messages:
            message = json.loads(viewer.recv(timeout=10))
            messages.setdefault(message["type"], message)
        viewer.close()
        full = messages["map_full"]
        assert (full["width"], full["height"]) == (world.width, world.height)
        stats = client.get(base).json()["stats"]
        assert stats["scans_processed"] == 200 and stats["engine_errors"] == 0


def test_server_takes_a_new_initial_pose_like_rviz_and_refuses_it_for_mapping(tmp_path):
    world = make_world("office", seed=0)
    sim = Simulator(world, lidar=LIDAR_PRESETS["tim781"], seed=3)
    save_ros_map(world.to_occupancy_grid(), tmp_path / "office.yaml")
    x, y, theta = world.start_pose()
    with running_server(tmp_path / "data") as server, server.client() as client:
        files = {"yaml_file": ("office.yaml", (tmp_path / "office.yaml").read_bytes()),
                 "image_file": ("office.pgm", (tmp_path / "office.pgm").read_bytes())}  # fmt: skip
        map_id = client.post("/api/v1/maps/import", data={"name": "o"}, files=files).json()["id"]
        # a wrong start, 3 m off with a tight spread and kidnap detection off: the filter
        # cannot find its way back (with detection on, the beams through walls relocalize it)
        off = {"relocalize_after": 0, "relocalize_through_wall_after": 0}
        config = {"localization": {"particles": 300, "initial_sigma_xy": 0.1} | off}
        body = {"robot_id": "loc-2", "mode": "localization", "map_id": map_id,
                "laser": sim.laser_spec.to_dict(), "config": config,
                "initial_pose": {"x": x + 3.0, "y": y, "theta": theta}}  # fmt: skip
        session = client.post("/api/v1/sessions", json=body).json()
        base = f"/api/v1/sessions/{session['id']}"
        mapping = client.post("/api/v1/sessions", json={"robot_id": "map-2"}).json()
        response = client.post(
            f"/api/v1/sessions/{mapping['id']}/initial_pose", json={"x": 0, "y": 0}
        )
        assert response.status_code == 409 and response.json()["field"] == "mode"
        response = client.post(f"{base}/initial_pose", json={"x": 0, "y": 0, "sigma_xy": -1})
        assert response.status_code == 422 and response.json()["detail"][0]["loc"][-1] == "sigma_xy"
        odometry, before, after = [], [], []
        for event in sim.stream():
            if event.kind == "odom":
                o = event.message
                odometry.append({"timestamp": o.timestamp, "x": o.x, "y": o.y, "theta": o.theta})
                continue
            if event.kind != "scan":
                continue
            assert client.post(f"{base}/odometry", json=odometry).status_code == 200
            odometry = []
            truth = event.true_pose
            if len(before) == 40:  # the operator clicks the robot's true pose on the map
                reset = {"x": truth.x, "y": truth.y, "theta": truth.theta, "sigma_xy": 0.1}
                response = client.post(f"{base}/initial_pose", json=reset)
                assert response.status_code == 200, response.text
            scan = {"timestamp": event.message.timestamp,
                    "ranges": _json_ranges(event.message.ranges)}  # fmt: skip
            assert client.post(f"{base}/scans?wait=true", json=scan).status_code == 200
            pose = client.get(f"{base}/pose").json()
            error = math.hypot(pose["x"] - truth.x, pose["y"] - truth.y)
            (before if len(before) < 40 else after).append(error)
            if len(after) >= 60:
                break
        assert np.median(before[20:]) > 1.0, before[::5]
        assert np.sqrt(np.mean(np.square(after[10:]))) < 0.1, after[::5]
        response = client.post(f"{base}/global_localization")
        assert response.status_code == 200 and response.json()["mode"] == "localization"
