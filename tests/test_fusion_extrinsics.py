"""Spatial registration: laser mount, IMU yaw offset and the online mount estimator."""

from __future__ import annotations

import math

import numpy as np
import pytest
from test_fusion_helpers import drive, make_laser, scan_at

from slamcore.fusion import FusionConfig, make_frontend
from slamcore.fusion.config import ExtrinsicsConfig
from slamcore.fusion.extrinsics import MountEstimator, resolve_laser_mount
from slamcore.geometry import between, compose, inverse
from slamcore.types import ImuSample, Odometry, Pose2D


def test_configured_mount_overrides_the_laser_spec() -> None:
    laser = make_laser(10, Pose2D(0.2, 0.0, 0.1))
    assert resolve_laser_mount(ExtrinsicsConfig(), laser) == Pose2D(0.2, 0.0, 0.1)
    config = ExtrinsicsConfig(laser_mount=(0.1, 0.05, -0.2))
    assert resolve_laser_mount(config, laser) == Pose2D(0.1, 0.05, -0.2)
    assert resolve_laser_mount(ExtrinsicsConfig(), None) == Pose2D()


@pytest.mark.parametrize("mode", ["ekf", "heading_threshold"])
def test_imu_yaw_mount_offset_and_frame_offset_do_not_bias_the_heading(mode) -> None:
    """The IMU's yaw frame is aligned to the odometry frame at its first sample, so neither a
    configured mount offset nor an arbitrary yaw zero changes the fused heading."""

    def run(offset_config: float, yaw_zero: float) -> float:
        config = FusionConfig(mode=mode, extrinsics=ExtrinsicsConfig(imu_yaw_offset=offset_config))
        front = make_frontend(config)
        for k in range(101):
            t = 0.01 * k
            front.add_odometry(Odometry.create(t, 0.0, 0.0, 0.12 * t))  # wheels: 0.12 rad/s
            front.add_imu(ImuSample.create(t, 0.1, yaw=yaw_zero + offset_config + 0.1 * t))
        return front.pose_at(1.0).theta

    reference = run(0.0, 0.0)
    assert run(0.5, 0.0) == pytest.approx(reference, abs=1e-9)
    assert run(0.0, 2.0) == pytest.approx(reference, abs=1e-9)
    assert abs(reference - 0.1) < 0.02  # the yaw (0.1 rad) outweighs the wheels (0.12 rad)


def test_mount_estimator_recovers_3_degrees_and_5_cm_from_noisy_increments() -> None:
    rng = np.random.default_rng(0)
    mount = np.array([0.30, 0.05, math.radians(3.0)])
    estimator = MountEstimator(ExtrinsicsConfig(online_estimation=True, min_samples=20))
    for _ in range(300):
        base = np.array([rng.uniform(0.0, 0.15), rng.normal(0, 0.005), rng.normal(0, 0.15)])
        laser_motion = compose(compose(inverse(mount), base), mount)
        laser_motion = laser_motion + rng.normal(0, [0.003, 0.003, 0.002])  # ICP noise
        estimator.add(base, laser_motion)
    estimate = estimator.estimate()
    assert abs(math.degrees(estimate.theta - mount[2])) < 0.5
    assert math.hypot(estimate.x - mount[0], estimate.y - mount[1]) < 0.01


def test_mount_estimator_waits_for_enough_informative_pairs() -> None:
    estimator = MountEstimator(ExtrinsicsConfig(online_estimation=True, min_samples=20))
    for _ in range(50):
        estimator.add(np.zeros(3), np.zeros(3))  # standing still: no information
    assert estimator.estimate() is None


def test_online_estimator_recovers_the_mount_error_in_simulation() -> None:
    """Laser truly at (0.30, 0.05, 3 deg); configured at (0.30, 0.0, 0); ward drive with turns."""
    true_laser = make_laser(540, Pose2D(0.30, 0.05, math.radians(3.0)))
    believed = make_laser(540, Pose2D(0.30, 0.0, 0.0))
    config = FusionConfig(mode="raw", extrinsics=ExtrinsicsConfig(online_estimation=True))
    front = make_frontend(config, believed)
    times, poses, v, w = drive(
        30.0, 50.0, lambda t: 0.25, lambda t: 0.5 * math.sin(0.4 * t), start=(-2.5, -1.0, 0.0)
    )
    rng = np.random.default_rng(1)
    for k, t in enumerate(times):
        front.add_odometry(Odometry.create(t, *poses[k]))
        if k % 5 == 2:
            front.observe_scan(scan_at(poses[k], true_laser, t, noise=0.005, rng=rng), believed)
            front.pose_at(t)
    estimate = front.mount
    assert front.diagnostics()["mount_pairs"] >= 50
    assert abs(math.degrees(estimate.theta) - 3.0) < 0.5
    assert math.hypot(estimate.x - 0.30, estimate.y - 0.05) < 0.01
    # The drive stays inside the ward.
    assert np.all(np.abs(between(poses[0], poses[-1])[:2]) < 6)
