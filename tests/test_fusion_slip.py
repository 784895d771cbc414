"""Wheel-slip detection by ICP, slip correction and adaptive sensor weights."""

from __future__ import annotations

import math

import numpy as np
import pytest
from test_fusion_helpers import drive, make_laser, scan_at

from slamcore.engine.config import SLIP_CHECK_POINTS, SLIP_CHECK_TARGET_POINTS, LocalizationConfig
from slamcore.fusion import FusionConfig, make_frontend
from slamcore.fusion.config import AdaptiveWeightsConfig, SlipConfig
from slamcore.fusion.weights import AdaptiveWeights
from slamcore.geometry import between
from slamcore.types import ImuSample, LaserScan, Odometry

LASER = make_laser(540)


def _run(mode, slip_window=(5.0, 7.0), spin=1.8, correct=True, blind=None, saturate=None,
         config=None):  # fmt: skip
    """Drive along the ward at 0.5 m/s; wheels over-report by ``spin`` inside the window."""
    config = config or FusionConfig(mode=mode, slip=SlipConfig(correct_with_icp=correct))
    front = make_frontend(config, LASER)
    times, poses, v, w = drive(12.0, 100.0, lambda t: 0.5, lambda t: 0.02, start=(-4.0, -2.2, 0.0))
    rng = np.random.default_rng(0)
    odom = poses[0].copy()
    log = []
    for k, t in enumerate(times):
        if k:
            factor = spin if slip_window[0] <= t < slip_window[1] else 1.0
            step = v[k - 1] * 0.01 * factor
            dth = w[k - 1] * 0.01
            odom = odom + [
                step * math.cos(odom[2] + dth / 2),
                step * math.sin(odom[2] + dth / 2),
                dth,
            ]
        if k % 2 == 0:
            front.add_odometry(Odometry.create(t, *odom))
        gyro = w[k] + rng.normal(0, 0.002)
        if saturate and saturate[0] <= t < saturate[1]:
            gyro = 8.0
        front.add_imu(ImuSample.create(t + 0.001, gyro))
        if k % 10 == 5:
            scan = scan_at(poses[k], LASER, t, noise=0.01, rng=rng)
            if blind and blind[0] <= t < blind[1]:
                ranges = np.array(scan.ranges)
                ranges[: int(0.9 * ranges.size)] = np.nan
                scan = LaserScan.create(
                    t,
                    ranges,
                    LASER.angle_min,
                    LASER.angle_increment,
                    LASER.range_min,
                    LASER.range_max,
                )
            front.observe_scan(scan, LASER)
            pose = front.pose_at(t).as_array()
            log.append(
                (t, front.diagnostics()["slip"], dict(front.sensor_weights()), pose, poses[k])
            )
    return front, log


def test_slip_flag_is_raised_while_the_wheels_spin_and_cleared_after() -> None:
    front, log = _run("raw", correct=False)
    inside = [slip for t, slip, *_ in log if 5.1 < t < 7.0]
    outside = [slip for t, slip, *_ in log if t < 4.9 or t > 7.2]
    assert np.mean(inside) > 0.9
    assert not any(outside)
    assert front.diagnostics()["slip_scans"] == sum(inside) + sum(
        s for t, s, *_ in log if 4.9 <= t <= 5.1 or 7.0 <= t <= 7.2
    )


def test_odometry_weight_drops_during_slip_and_recovers_afterwards() -> None:
    _, log = _run("ekf")
    before = [wts["odometry"] for t, _, wts, *_ in log if 3.0 < t < 5.0]
    during = min(wts["odometry"] for t, _, wts, *_ in log if 5.0 < t < 7.5)
    after = log[-1][2]["odometry"]
    assert min(before) > 0.8
    assert during < 0.3
    assert after > 0.8


def _final_error(log) -> float:
    (_, _, _, first_est, first_true), (_, _, _, est, true) = log[0], log[-1]
    # Compare motions since the first scan (front-end frames start at the first odometry).
    e = between(first_est, est)[:2] - between(first_true, true)[:2]
    return float(np.hypot(*e))


@pytest.mark.parametrize("mode", ["ekf", "heading_threshold"])
def test_slip_correction_follows_icp_and_keeps_the_pose_on_the_true_path(mode) -> None:
    _, corrected = _run(mode, correct=True)
    _, uncorrected = _run(mode, correct=False)
    assert _final_error(uncorrected) > 0.5
    assert _final_error(corrected) < 0.1


def test_raw_mode_flags_slip_but_passes_the_wheel_motion_through() -> None:
    front, log = _run("raw", correct=True)
    assert front.diagnostics()["slip_scans"] > 10
    assert _final_error(log) > 0.5


def test_lidar_weight_drops_with_few_valid_returns_and_recovers() -> None:
    _, log = _run("raw", slip_window=(0, 0), blind=(4.0, 6.0))
    weights = {round(t, 2): wts["lidar"] for t, _, wts, *_ in log}
    assert min(w for t, w in weights.items() if 4.0 < t < 6.0) < 0.3
    assert weights[max(weights)] > 0.8


def test_imu_weight_drops_for_a_saturated_gyro_and_recovers() -> None:
    _, log = _run("ekf", slip_window=(0, 0), saturate=(4.0, 5.0))
    during = min(wts["imu"] for t, _, wts, *_ in log if 4.0 < t < 5.5)
    assert during < 0.3
    assert log[-1][2]["imu"] > 0.8


def test_adaptive_weight_follows_the_documented_curve_and_floor() -> None:
    config = AdaptiveWeightsConfig(time_constant_s=0.1, innovation_scale=1.0, min_weight=0.05)
    weights = AdaptiveWeights(config)
    for k in range(100):
        weights.observe("odometry", 0.01 * k, 1.0)
    assert weights.weight("odometry") == pytest.approx(0.5, abs=0.01)  # 1 / (1 + 1^2)
    for k in range(100, 200):
        weights.observe("odometry", 0.01 * k, 100.0)
    assert weights.weight("odometry") == pytest.approx(0.05)
    disabled = AdaptiveWeights(AdaptiveWeightsConfig(enabled=False))
    disabled.observe("odometry", 0.0, 100.0)
    assert disabled.weight("odometry") == 1.0


def test_the_localizers_cheaper_slip_check_flags_the_same_slip() -> None:
    config = LocalizationConfig(fusion={"slip": {"correct_with_icp": False}}).fusion
    assert config.icp.source_points == SLIP_CHECK_POINTS < FusionConfig().icp.source_points
    assert config.icp.target_points == SLIP_CHECK_TARGET_POINTS < LASER.n_beams
    _, log = _run("raw", config=config)
    inside = [slip for t, slip, *_ in log if 5.1 < t < 7.0]
    outside = [slip for t, slip, *_ in log if t < 4.9 or t > 7.2]
    assert np.mean(inside) > 0.9
    assert not any(outside)
