"""Threshold heading fusion (multi-sensor fusion RBPF paper, section 3.1)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from slamcore.fusion import FusionConfig, make_frontend
from slamcore.fusion.config import HeadingThresholdConfig
from slamcore.types import ImuSample, Odometry


def _front(theta_0=math.radians(2.0), imu_weight=0.7):
    config = FusionConfig(
        mode="heading_threshold",
        heading=HeadingThresholdConfig(theta_0=theta_0, imu_weight=imu_weight),
    )
    return make_frontend(config)


def test_heading_is_the_weighted_average_when_within_theta_0() -> None:
    front = _front()
    front.add_odometry(Odometry.create(0.0, 0.0, 0.0, 0.0))
    front.add_imu(ImuSample.create(0.0, 0.1))
    front.add_imu(ImuSample.create(0.1, 0.1))
    front.add_odometry(Odometry.create(0.1, 0.1, 0.0, 0.02))
    # IMU heading 0.1 rad/s * 0.1 s = 0.01; odometry 0.02; |diff| < theta_0:
    # 0.02 + 0.7 * (0.01 - 0.02) = 0.013.
    assert front.pose_at(0.1).theta == pytest.approx(0.013)
    assert front.diagnostics()["heading_source"] == "weighted"


def test_heading_takes_the_imu_when_the_difference_exceeds_theta_0() -> None:
    front = _front()
    front.add_odometry(Odometry.create(0.0, 0.0, 0.0, 0.0))
    front.add_imu(ImuSample.create(0.0, 0.0))
    front.add_imu(ImuSample.create(0.1, 0.0))
    front.add_odometry(Odometry.create(0.1, 0.1, 0.0, 0.1))  # wheels claim 0.1 rad: > 2 deg
    pose = front.pose_at(0.1)
    assert pose.theta == pytest.approx(0.0)
    assert pose.x == pytest.approx(0.1)
    assert front.diagnostics()["heading_source"] == "imu"


def test_heading_threshold_and_weight_are_configurable() -> None:
    front = _front(theta_0=0.5, imu_weight=0.25)
    front.add_odometry(Odometry.create(0.0, 0.0, 0.0, 0.0))
    front.add_imu(ImuSample.create(0.0, 0.0))
    front.add_imu(ImuSample.create(0.1, 0.0))
    front.add_odometry(Odometry.create(0.1, 0.1, 0.0, 0.1))
    assert front.pose_at(0.1).theta == pytest.approx(0.1 - 0.25 * 0.1)


def test_heading_follows_the_odometry_while_the_imu_is_silent_and_the_imu_again_after() -> None:
    front = _front()
    t = 0.0
    for k in range(400):  # 4 s; the IMU drops out between 1 s and 3 s
        t = k * 0.01
        # Wheels see a 0.05 rad/s turn the gyro does not (heading drift of the odometry).
        front.add_odometry(Odometry.create(t, 0.5 * t, 0.0, 0.05 * t))
        if not (1.0 <= t < 3.0):
            front.add_imu(ImuSample.create(t, 0.0))
        if k == 250:
            assert front.diagnostics()["heading_source"] == "odometry_only"
    # From 3 s on the IMU is back and the drifted odometry heading is far off: IMU rules.
    assert front.diagnostics()["heading_source"] == "imu"
    # The first max_gap_s (1 s) of silence is bridged on the last gyro rate; only the wheel turn
    # of the remaining second (1 s * 0.05 rad/s) enters the heading.
    assert front.pose_at(t).theta == pytest.approx(0.05, abs=0.005)
    assert front.diagnostics()["time"]["dropouts"] == {"imu": 1}


def test_heading_fusion_position_follows_odometry_increments_in_the_fused_heading() -> None:
    front = _front()
    rng = np.random.default_rng(0)
    for k in range(101):
        t = k * 0.01
        # Wheels: 1 m/s on an arc of 0.2 rad/s that the gyro does not see (heading drift).
        x, y = math.sin(0.2 * t) / 0.2, (1 - math.cos(0.2 * t)) / 0.2
        front.add_odometry(Odometry.create(t, x, y, 0.2 * t))
        front.add_imu(ImuSample.create(t + 0.002, rng.normal(0, 1e-4)))
    pose = front.pose_at(1.0)
    assert abs(pose.theta) < 0.01
    assert pose.x == pytest.approx(1.0, abs=0.01) and abs(pose.y) < 0.02
