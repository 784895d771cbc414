"""Late odometry/IMU within the fusion window is taken; older data and scan reversals are not."""

import math

import numpy as np
import pytest

from slamcore.engine import EngineConfig, SlamEngine, build_engine
from slamcore.types import ImuSample, LaserScan, Odometry, SensorDataError, TimestampGuard


def _engine() -> SlamEngine:
    config = EngineConfig().with_overrides({"filter": {"particles": 2}})
    return build_engine(config, seed=0)


def test_guard_tolerances_are_per_sensor():
    guard = TimestampGuard(tolerances={"odometry": 0.5})
    guard.check("odometry", 10.0)
    guard.check("odometry", 9.7)
    guard.check("scan", 10.0)
    with pytest.raises(SensorDataError, match="scan timestamp goes backwards"):
        guard.check("scan", 9.99)
    with pytest.raises(SensorDataError, match="timestamp"):
        guard.check("odometry", 9.4)
    assert guard.last("odometry") == 10.0


def test_engine_accepts_odometry_and_imu_late_within_the_window():
    engine = _engine()
    window = engine.config.fusion.time.out_of_order_window_s
    engine.add_odometry(Odometry.create(10.0, 0.0, 0.0, 0.0))
    engine.add_odometry(Odometry.create(10.0 - 0.5 * window, 0.0, 0.0, 0.0))
    engine.add_imu(ImuSample.create(10.0, 0.0))
    engine.add_imu(ImuSample.create(10.0 - 0.5 * window, 0.0))
    with pytest.raises(SensorDataError, match="odometry timestamp goes backwards"):
        engine.add_odometry(Odometry.create(10.0 - 2.0 * window - 0.01, 0.0, 0.0, 0.0))


def test_engine_rejects_a_scan_older_than_the_last_scan():
    engine = _engine()
    engine.add_odometry(Odometry.create(10.0, 0.0, 0.0, 0.0))
    ranges = np.full(181, 2.0)
    scan = LaserScan.create(10.0, ranges, -math.pi / 2, math.pi / 180)
    engine.add_scan(scan)
    older = LaserScan.create(9.9, ranges, -math.pi / 2, math.pi / 180)
    with pytest.raises(SensorDataError, match="scan timestamp goes backwards"):
        engine.add_scan(older)
