"""SlamEngine: the API contract, accuracy on a known world, determinism, degenerate inputs."""

from __future__ import annotations

import math

import numpy as np
import pytest
from engine_world import LASER, feed, room_segments, route, stream, truth_in_odometry_frame

from slamcore.engine import EngineConfig, SlamEngine, build_engine
from slamcore.engine.config import defaults_yaml
from slamcore.types import LaserScan, LaserSpec, Odometry, SensorDataError

SMALL = {"filter": {"particles": 8, "linear_update": 0.3}}


def engine_on_the_loop(seed: int = 0, **overrides) -> SlamEngine:
    config = EngineConfig().with_overrides(SMALL).with_overrides(overrides)
    return build_engine(config, laser=LASER, seed=seed)


def scan_at(t: float, ranges) -> LaserScan:
    return LaserScan.create(t, ranges, LASER.angle_min, LASER.angle_increment, 0.0, 20.0)


@pytest.fixture(scope="module")
def loop_run():
    engine = engine_on_the_loop()
    estimates = feed(engine, stream(60, seed=0))
    return engine, estimates


def test_loop_in_a_known_room_is_tracked_to_a_few_centimetres(loop_run):
    engine, _ = loop_run
    truth = truth_in_odometry_frame(route(60))
    trajectory = engine.trajectory()
    assert trajectory.shape == (60, 4)
    error = np.hypot(*(trajectory[:, 1:3] - truth[:, :2]).T)
    assert error.mean() < 0.05
    assert error.max() < 0.12
    heading = np.abs((trajectory[:, 3] - truth[:, 2] + np.pi) % (2 * np.pi) - np.pi)
    assert heading.max() < 0.05


def test_every_scan_gets_a_complete_estimate(loop_run):
    engine, estimates = loop_run
    assert len(estimates) == 60
    for estimate in estimates:
        assert estimate.covariance.shape == (3, 3)
        assert np.all(np.isfinite(estimate.covariance))
        assert 1.0 <= estimate.n_effective <= 8.0 + 1e-9
        assert estimate.elapsed_s >= 0.0
        assert "odometry" in estimate.sensor_weights and "lidar" in estimate.sensor_weights
        assert "frontend" in estimate.diagnostics
        estimate.to_dict()  # JSON-ready
    assert sum(e.updated for e in estimates) >= 20
    assert any(not e.updated for e in estimates)  # tracking between updates


def test_map_api_reports_the_room_walls_and_deltas(loop_run):
    engine, _ = loop_run
    grid = engine.occupancy_grid()
    occupied = grid.log_odds > 0
    assert occupied.sum() > 300
    version, tiles = engine.changed_tiles(-1)
    assert version == engine.map_version
    assert tiles is None or len(tiles) > 0
    assert engine.changed_tiles(engine.map_version)[1] in ([], None)
    assert engine.tile_size == engine.config.map.tile_size == 32
    poses, weights = engine.particles()
    assert poses.shape == (8, 3) and weights.shape == (8,)
    assert weights.sum() == pytest.approx(1.0)
    scan_world = engine.last_scan_world()
    assert scan_world.ndim == 2 and scan_world.shape[1] == 2 and len(scan_world) > 100


def test_map_walls_lie_on_the_true_walls(loop_run):
    engine, _ = loop_run
    grid = engine.occupancy_grid()
    rows, cols = np.nonzero(grid.log_odds > 1.0)
    x = grid.origin[0] + (cols + 0.5) * grid.resolution
    y = grid.origin[1] + (rows + 0.5) * grid.resolution
    # the map frame is the first odometry pose: bring the cells into the world frame
    start = route(60)[0]
    c, s = math.cos(start[2]), math.sin(start[2])
    wx, wy = start[0] + c * x - s * y, start[1] + s * x + c * y
    segments = room_segments()
    p, e = segments[:, :2], segments[:, 2:] - segments[:, :2]
    rel = np.stack((wx, wy), 1)[:, None, :] - p[None]
    t = np.clip(np.einsum("nkj,kj->nk", rel, e) / np.einsum("kj,kj->k", e, e), 0, 1)
    distance = np.linalg.norm(rel - t[..., None] * e[None], axis=2).min(axis=1)
    assert np.median(distance) < 0.04
    assert np.mean(distance < 0.1) > 0.95


def test_same_seed_gives_identical_output_and_another_seed_differs():
    events = list(stream(25, seed=3))
    a, b, c = engine_on_the_loop(seed=5), engine_on_the_loop(seed=5), engine_on_the_loop(seed=6)
    for engine in (a, b, c):
        feed(engine, events)
    np.testing.assert_array_equal(a.trajectory(), b.trajectory())
    np.testing.assert_array_equal(a.particles()[0], b.particles()[0])
    np.testing.assert_array_equal(a.occupancy_grid().log_odds, b.occupancy_grid().log_odds)
    assert not np.array_equal(a.particles()[0], c.particles()[0])


def test_scan_before_any_odometry_returns_an_estimate_that_is_not_an_update():
    engine = engine_on_the_loop()
    estimate = engine.add_scan(scan_at(1.0, np.full(181, 3.0)))
    assert not estimate.updated
    assert estimate.diagnostics["skipped"] == "no_odometry"


def test_wrong_beam_count_is_rejected_naming_the_field():
    engine = engine_on_the_loop()
    with pytest.raises(SensorDataError) as info:
        engine.add_scan(LaserScan.create(1.0, np.ones(90), LASER.angle_min, LASER.angle_increment))
    assert info.value.field == "ranges"


def test_backwards_timestamps_are_rejected_per_sensor():
    engine = engine_on_the_loop()
    engine.add_odometry(Odometry.create(2.0, 0, 0, 0))
    with pytest.raises(SensorDataError, match="odometry timestamp goes backwards"):
        engine.add_odometry(Odometry.create(1.0, 0, 0, 0))
    engine.add_scan(scan_at(2.0, np.full(181, 3.0)))
    with pytest.raises(SensorDataError, match="scan timestamp goes backwards"):
        engine.add_scan(scan_at(1.5, np.full(181, 3.0)))


@pytest.mark.parametrize("value", [np.nan, np.inf, 20.0, 0.0])
def test_scan_without_valid_beams_is_reported_and_not_integrated(value):
    engine = engine_on_the_loop()
    events = list(stream(6, seed=1))
    feed(engine, events[:4])
    version = engine.map_version
    engine.add_odometry(Odometry.create(200.0, 1.0, 0.0, 0.0))
    estimate = engine.add_scan(scan_at(200.0, np.full(181, value)))
    assert not estimate.updated
    assert estimate.diagnostics["skipped"] == "too_few_valid_beams"
    assert engine.map_version == version
    assert np.all(np.isfinite([estimate.x, estimate.y, estimate.theta]))


def test_zero_motion_never_triggers_a_filter_update():
    engine = engine_on_the_loop()
    ranges = np.asarray(next(e for k, e in stream(3) if k == "scan").ranges)
    for i in range(10):
        engine.add_odometry(Odometry.create(1.0 + i, 0.0, 0.0, 0.0))
        estimate = engine.add_scan(scan_at(1.0 + i, ranges))
        assert estimate.updated == (i == 0)
    assert engine.step == 0
    assert np.hypot(estimate.x, estimate.y) < 0.02


def test_temporal_update_processes_scans_without_motion():
    engine = engine_on_the_loop(filter={"temporal_update": 2.0})
    ranges = np.asarray(next(e for k, e in stream(3) if k == "scan").ranges)
    updated = []
    for i in range(7):
        engine.add_odometry(Odometry.create(1.0 + i, 0.0, 0.0, 0.0))
        updated.append(engine.add_scan(scan_at(1.0 + i, ranges)).updated)
    assert updated == [True, False, True, False, True, False, True]
    poses, _ = engine.particles()
    assert np.abs(poses[:, :2]).max() < 0.05


def test_huge_odometry_jump_is_reported_and_does_not_move_the_robot():
    engine = engine_on_the_loop()
    events = list(stream(10, seed=2))
    feed(engine, events[:10])
    before = engine.trajectory()[-1, 1:3].copy()
    scan = events[11][1]
    odom = events[10][1]
    engine.add_odometry(Odometry.create(odom.timestamp, odom.x + 40.0, odom.y, odom.theta))
    estimate = engine.add_scan(scan)
    assert "odometry_jump" in estimate.diagnostics
    assert np.hypot(estimate.x - before[0], estimate.y - before[1]) < 0.6


def test_one_beam_laser_runs_without_crashing():
    laser = LaserSpec(n_beams=1, angle_min=0.0, angle_increment=0.01, range_max=10.0)
    engine = build_engine(EngineConfig().with_overrides(SMALL), laser=laser)
    for i in range(5):
        engine.add_odometry(Odometry.create(float(i), 0.4 * i, 0.0, 0.0))
        estimate = engine.add_scan(
            LaserScan.create(float(i), [5.0 - 0.4 * i], 0.0, 0.01, 0.0, 10.0)
        )
        assert estimate.diagnostics["skipped"] == "too_few_valid_beams"


def test_laser_spec_is_taken_from_the_first_scan_when_not_given():
    engine = build_engine(EngineConfig().with_overrides(SMALL))
    engine.add_odometry(Odometry.create(1.0, 0, 0, 0))
    engine.add_scan(scan_at(1.0, np.full(181, 3.0)))
    assert engine.laser.n_beams == 181


def test_config_defaults_are_gmapping_and_round_trip_through_yaml(tmp_path):
    import yaml

    config = EngineConfig()
    assert config.filter.particles == 30
    assert config.filter.linear_update == 0.5 and config.filter.angular_update == 0.25
    assert config.filter.resample_threshold == 0.3 and config.map.resolution == 0.05
    text = defaults_yaml()
    assert "srr" in text and "str:" in text
    path = tmp_path / "engine.yaml"
    path.write_text(text)
    assert EngineConfig.from_yaml(path) == config
    path.write_text(yaml.safe_dump({"filter": {"particles": 7}, "motion": {"str": 0.3}}))
    loaded = EngineConfig.from_yaml(path)
    assert loaded.filter.particles == 7 and loaded.motion.str_ == 0.3
    assert EngineConfig.model_validate({"filter": {"particles": 3}}).filter.particles == 3
    with pytest.raises(ValueError):
        EngineConfig.model_validate({"filter": {"particles": 0}})
    with pytest.raises(ValueError):
        EngineConfig.model_validate({"filter": {"bogus": 1}})


def test_reduce_particles_keeps_the_best_map_and_frees_tiles():
    config = EngineConfig().with_overrides({"filter": {"particles": 8, "resample_threshold": 0.1}})
    engine = build_engine(config, laser=LASER, seed=3)
    events = list(stream(40, seed=5))
    feed(engine, events[:50])
    best_map = engine.occupancy_grid().log_odds.copy()
    before = engine.memory_bytes()
    assert engine.reduce_particles(2) == 2
    assert len(engine.particles()[1]) == 2
    np.testing.assert_array_equal(engine.occupancy_grid().log_odds, best_map)
    assert engine.memory_bytes() < before
    estimates = feed(engine, events[50:])  # the filter goes on with two particles
    assert estimates and all(np.isfinite(e.x) for e in estimates)
    with pytest.raises(ValueError, match="count"):
        engine.reduce_particles(0)
