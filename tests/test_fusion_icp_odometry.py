"""Scan-to-keyframe ICP odometry: mapping without wheel odometry (modes icp and icp_imu)."""

from __future__ import annotations

import math

import numpy as np
from test_fusion_helpers import CORRIDOR, drive, make_laser, scan_at

from slamcore.fusion import FusionConfig, make_frontend
from slamcore.geometry import between
from slamcore.types import ImuSample, LaserScan, Odometry

LASER = make_laser(540)


def _drive(
    mode,
    segments=None,
    turn=lambda t: 0.3 * math.sin(0.5 * t),
    start=(-3.5, -1.5, 0.0),
    duration=12.0,
    blind=None,
):
    front = make_frontend(FusionConfig(mode=mode), LASER)
    times, poses, v, w = drive(duration, 100.0, lambda t: 0.4, turn, start=start)
    rng = np.random.default_rng(0)
    kwargs = {} if segments is None else {"segments": segments}
    errors = []
    for k, t in enumerate(times):
        if k % 2 == 0:
            front.add_odometry(Odometry.create(t, 0.0, 0.0, 0.0))  # must be ignored
        front.add_imu(ImuSample.create(t, w[k] + rng.normal(0, 0.002)))
        if k % 10 == 0:
            scan = scan_at(poses[k], LASER, t, noise=0.01, rng=rng, **kwargs)
            if blind and blind[0] <= t < blind[1]:
                nan = np.full(LASER.n_beams, np.nan)
                scan = LaserScan.create(
                    t, nan, LASER.angle_min, LASER.angle_increment, LASER.range_min, LASER.range_max
                )
            front.observe_scan(scan, LASER)
            estimate = front.pose_at(t).as_array()
            truth = between(poses[0], poses[k])
            errors.append(
                (
                    np.hypot(*(estimate[:2] - truth[:2])),
                    abs(math.remainder(estimate[2] - truth[2], 2 * math.pi)),
                )
            )
    return front, np.array(errors)


def test_icp_odometry_tracks_the_ward_drive_without_wheels() -> None:
    front, errors = _drive("icp")
    assert errors[:, 0].max() < 0.05 and errors[:, 1].max() < math.radians(1.0)
    diag = front.diagnostics()
    assert diag["odometry_ignored"] > 0 and diag["keyframes"] > 2 and diag["icp_failures"] == 0


def test_icp_imu_keeps_the_heading_through_a_lidar_blackout_and_recovers() -> None:
    front, errors = _drive("icp_imu", blind=(5.0, 6.0))
    assert errors[:, 1].max() < math.radians(2.0)
    assert front.diagnostics()["icp_failures"] >= 9
    assert front.sensor_weights()["lidar"] > 0.5  # recovered by the end of the drive


def test_icp_in_a_featureless_corridor_flags_degeneracy_and_trusts_only_the_lateral_fix() -> None:
    front = make_frontend(FusionConfig(mode="icp_imu"), LASER)
    rng = np.random.default_rng(0)
    # The robot stands 5 cm left of the corridor axis, turned 2 deg; the guess is the axis.
    truth = np.array([0.0, 0.05, math.radians(2.0)])
    front.observe_scan(scan_at((0.0, 0.0, 0.0), LASER, 0.0, segments=CORRIDOR), LASER)
    front.observe_scan(scan_at(truth, LASER, 0.1, segments=CORRIDOR, noise=0.01, rng=rng), LASER)
    pose = front.pose_at(0.1).as_array()
    assert front.diagnostics()["degenerate_scans"] == 1
    # Across the corridor and in heading ICP is right; along it the prediction (standing
    # still) is kept instead of ICP's unconstrained slide.
    assert abs(pose[1] - 0.05) < 0.01 and abs(pose[2] - truth[2]) < math.radians(0.3)
    assert abs(pose[0]) < 0.01
