"""Sensor data model: validation at the edge, no-return readings, poses and timestamp guard."""

from __future__ import annotations

import math

import numpy as np
import pytest

from slamcore.types import (
    ImuSample,
    LaserScan,
    LaserSpec,
    Odometry,
    Pose2D,
    PoseEstimate,
    SensorDataError,
    TimestampGuard,
    wrap_angle,
)


def _scan(ranges, **kw) -> LaserScan:
    args = {"angle_min": -1.0, "angle_increment": 0.5, "range_min": 0.1, "range_max": 10.0}
    args.update(kw)
    return LaserScan.create(1.0, ranges, **args)


def test_no_return_readings_are_kept_but_never_valid():
    scan = _scan([1.0, np.nan, np.inf, -np.inf, 10.0, 10.5, 0.05, 9.99])
    assert scan.valid_mask().tolist() == [True, False, False, False, False, False, False, True]
    assert np.isnan(scan.ranges[1])  # kept as given
    assert scan.points().shape == (2, 2)


def test_points_are_in_the_laser_frame():
    scan = LaserScan.create(0.0, [2.0, 3.0], angle_min=0.0, angle_increment=math.pi / 2)
    assert scan.points() == pytest.approx(np.array([[2.0, 0.0], [0.0, 3.0]]))


def test_negative_range_is_an_error_naming_the_beam():
    with pytest.raises(SensorDataError) as info:
        _scan([1.0, 2.0, -0.5])
    assert info.value.field == "ranges[2]" and info.value.value == -0.5
    assert "negative range" in str(info.value)


@pytest.mark.parametrize(
    ("kwargs", "field"),
    [
        ({"ranges": []}, "ranges"),
        ({"ranges": [[1.0, 2.0]]}, "ranges"),
        ({"ranges": ["a"]}, "ranges"),
        ({"ranges": [1.0], "angle_increment": 0.0}, "angle_increment"),
        ({"ranges": [1.0], "range_min": -1.0}, "range_min"),
        ({"ranges": [1.0], "range_max": 0.05}, "range_max"),
        ({"ranges": [1.0], "angle_min": math.nan}, "angle_min"),
        ({"ranges": [1.0, 2.0], "intensities": [1.0]}, "intensities"),
    ],
)
def test_invalid_scans_are_rejected_with_the_field_name(kwargs, field):
    ranges = kwargs.pop("ranges")
    with pytest.raises(SensorDataError) as info:
        _scan(ranges, **kwargs)
    assert info.value.field == field


def test_invalid_timestamp_is_rejected():
    with pytest.raises(SensorDataError, match="timestamp"):
        LaserScan.create(math.inf, [1.0], 0.0, 0.1)


def test_one_beam_scan_works():
    scan = _scan([5.0])
    assert scan.n_beams == 1 and scan.angles().tolist() == [-1.0]
    assert scan.points() == pytest.approx(np.array([[5 * math.cos(-1.0), 5 * math.sin(-1.0)]]))


def test_scan_is_immutable_and_does_not_alias_the_callers_array():
    ranges = np.array([1.0, 2.0], dtype=np.float32)
    scan = _scan(ranges)
    assert ranges.flags.writeable  # the caller's array stays writable
    ranges[0] = 7.0
    assert scan.ranges[0] == 1.0
    with pytest.raises(ValueError):
        scan.ranges[0] = 3.0
    assert scan.ranges.dtype == np.float32


def test_laser_spec_checks_scans_and_its_own_fields():
    spec = LaserSpec(n_beams=3, angle_min=-1.0, angle_increment=0.5, range_min=0.1, range_max=10.0)
    assert spec.angle_max == 0.0 and spec.angles().tolist() == [-1.0, -0.5, 0.0]
    spec.check(_scan([1.0, 2.0, 3.0]))
    with pytest.raises(SensorDataError, match="wrong beam count"):
        spec.check(_scan([1.0, 2.0]))
    with pytest.raises(SensorDataError) as info:
        spec.check(_scan([1.0, 2.0, 3.0], angle_increment=0.4))
    assert info.value.field == "angle_increment"
    with pytest.raises(SensorDataError):
        LaserSpec(n_beams=0, angle_min=0.0, angle_increment=0.1)
    with pytest.raises(SensorDataError):
        LaserSpec(n_beams=3, angle_min=0.0, angle_increment=0.1, range_min=2.0, range_max=1.0)


def test_laser_spec_from_the_first_scan_and_its_dictionary_round_trip():
    scan = _scan([1.0, 2.0, 3.0])
    spec = LaserSpec.from_scan(scan, Pose2D(0.2, 0.0, 0.1))
    assert (spec.n_beams, spec.angle_min, spec.range_min, spec.range_max) == (3, -1.0, 0.1, 10.0)
    assert LaserSpec.from_scan(scan).mount == Pose2D()
    data = spec.to_dict()
    assert data["mount"] == {"x": 0.2, "y": 0.0, "theta": 0.1}
    assert LaserSpec.from_dict(data) == spec
    legacy = dict(data, mount=[0.2, 0.0, 0.1])  # checkpoints before December 2026
    assert LaserSpec.from_dict(legacy) == spec
    bare = LaserSpec.from_dict({"n_beams": 3, "angle_min": -1.0, "angle_increment": 0.5})
    assert (bare.range_min, bare.range_max, bare.mount) == (0.0, 30.0, Pose2D())


def test_odometry_wraps_heading_and_rejects_non_finite_values():
    odom = Odometry.create(1.0, 1.0, 2.0, 3 * math.pi, v=0.5)
    assert odom.theta == pytest.approx(-math.pi) and odom.v == 0.5 and odom.omega is None
    assert odom.pose == Pose2D(1.0, 2.0, odom.theta)
    with pytest.raises(SensorDataError) as info:
        Odometry.create(1.0, math.nan, 0.0, 0.0)
    assert info.value.field == "x"
    with pytest.raises(SensorDataError, match="omega"):
        Odometry.create(1.0, 0.0, 0.0, 0.0, omega=math.inf)


def test_imu_sample_optional_fields():
    imu = ImuSample.create(2.0, 0.1, yaw=4.0)
    assert imu.yaw == pytest.approx(4.0 - 2 * math.pi) and imu.accel_x is None
    with pytest.raises(SensorDataError, match="gyro_z"):
        ImuSample.create(2.0, math.nan)


def test_pose_compose_inverse_between_are_consistent():
    a, b = Pose2D(1.0, 2.0, 0.5), Pose2D(-0.3, 0.7, -2.0)
    identity = a.compose(a.inverse())
    assert (identity.x, identity.y, identity.theta) == pytest.approx((0.0, 0.0, 0.0), abs=1e-12)
    back = a.compose(a.between(b))
    assert (back.x, back.y, back.theta) == pytest.approx((b.x, b.y, b.theta))
    forward = Pose2D(0.0, 0.0, math.pi / 2).compose(Pose2D(1.0, 0.0, 0.0))
    assert (forward.x, forward.y) == pytest.approx((0.0, 1.0))  # x forward, y left, CCW
    assert Pose2D.from_array(a.as_array()) == a


@pytest.mark.parametrize("angle", [0.0, math.pi, -math.pi, 3 * math.pi, -7.5, 1e6])
def test_wrap_angle_lands_in_half_open_interval(angle):
    wrapped = wrap_angle(angle)
    assert -math.pi <= wrapped < math.pi
    assert math.cos(wrapped) == pytest.approx(math.cos(angle))
    assert math.sin(wrapped) == pytest.approx(math.sin(angle), abs=1e-9)


def test_timestamp_guard_rejects_backwards_time_per_sensor():
    guard = TimestampGuard()
    guard.check("laser", 1.0)
    guard.check("odom", 0.5)  # another sensor may be earlier
    guard.check("laser", 1.0)  # equal is fine
    with pytest.raises(SensorDataError, match="laser timestamp goes backwards"):
        guard.check("laser", 0.9)
    assert guard.last("laser") == 1.0 and guard.last("imu") is None


def test_timestamp_guard_tolerance_keeps_the_latest_time():
    guard = TimestampGuard(tolerance_s=0.1)
    guard.check("s", 1.0)
    guard.check("s", 0.95)
    assert guard.last("s") == 1.0
    with pytest.raises(SensorDataError):
        guard.check("s", 0.85)


def test_timestamp_guard_state_round_trip_keeps_rejecting_old_times():
    guard = TimestampGuard()
    guard.check("scan", 5.0)
    restored = TimestampGuard()
    restored.load_state_dict(guard.state_dict())
    with pytest.raises(SensorDataError):
        restored.check("scan", 4.0)


def test_pose_estimate_to_dict_is_json_ready():
    estimate = PoseEstimate(
        1.0,
        2.0,
        3.0,
        0.1,
        np.eye(3),
        12.5,
        True,
        0.9,
        0.01,
        {"lidar": 1.0},
        {"matched": np.bool_(True), "beams": np.int64(3), "arr": np.zeros(2)},
    )
    data = estimate.to_dict()
    assert data["covariance"] == [1.0, 0, 0, 0, 1.0, 0, 0, 0, 1.0]
    assert data["diagnostics"] == {"matched": True, "beams": 3, "arr": [0.0, 0.0]}
    assert type(data["diagnostics"]["beams"]) is int
    assert estimate.pose == Pose2D(2.0, 3.0, 0.1)
