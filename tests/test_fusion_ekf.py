"""EKF of wheel odometry and IMU (Li, Xu & Su, eqs. 7-14)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from test_fusion_helpers import drive

from slamcore.fusion import FusionConfig, make_frontend
from slamcore.fusion import _kernels as K
from slamcore.fusion.ekf import EkfFrontEnd, ekf_params
from slamcore.types import ImuSample, Odometry


def _params(**changes):
    return ekf_params(FusionConfig(mode="ekf", **changes))


def test_ekf_prediction_matches_a_hand_computed_step() -> None:
    state = np.zeros(K.EKF_STATE_SIZE)
    state[:5] = [1.0, 2.0, math.pi / 6, 0.5, 0.1]
    cov = np.diag([0.01, 0.02, 0.003, 0.04, 0.05])
    K.ekf_predict(state, cov, 0.1, _params())
    # x + v cos(theta) dt, y + v sin(theta) dt, theta + omega dt (eq. 10).
    np.testing.assert_allclose(
        state[:5], [1.0433013, 2.025, math.pi / 6 + 0.01, 0.5, 0.1], atol=1e-7
    )
    # Hand-expanded F P F^T + Q (eq. 11), with F[0,2] = -0.025, F[0,3] = 0.0866025,
    # F[1,2] = 0.0433013, F[1,3] = 0.05, F[2,4] = 0.1, Q = diag(1e-5, 1e-5, 1e-5, 0.025, 0.1).
    assert cov[0, 0] == pytest.approx(0.01 + 0.025**2 * 0.003 + 0.0075 * 0.04 + 1e-5)
    assert cov[2, 2] == pytest.approx(0.003 + 0.01 * 0.05 + 1e-5)
    assert cov[3, 3] == pytest.approx(0.065)
    assert cov[4, 4] == pytest.approx(0.15)
    assert cov[0, 2] == pytest.approx(-0.025 * 0.003)
    assert cov[2, 4] == pytest.approx(0.1 * 0.05)
    assert cov[0, 3] == pytest.approx(0.0866025 * 0.04, rel=1e-6)


def test_ekf_prediction_matches_the_numpy_reference() -> None:
    rng = np.random.default_rng(0)
    a = rng.normal(size=(5, 5))
    cov0 = a @ a.T
    state = np.zeros(K.EKF_STATE_SIZE)
    state[:5] = [0.3, -1.0, 2.5, 0.8, -0.4]
    cov = cov0.copy()
    params = _params()
    K.ekf_predict(state, cov, 0.05, params)
    th, v = 2.5, 0.8
    dt = 0.05
    f = np.eye(5)
    f[0, 2], f[0, 3] = -v * math.sin(th) * dt, math.cos(th) * dt
    f[1, 2], f[1, 3] = v * math.cos(th) * dt, math.sin(th) * dt
    f[2, 4] = dt
    q = np.diag([1e-4 * dt] * 3 + [0.25 * dt, 1.0 * dt])
    np.testing.assert_allclose(cov, f @ cov0 @ f.T + q, atol=1e-12)


def test_ekf_update_matches_the_kalman_gain_equations() -> None:
    rng = np.random.default_rng(1)
    a = rng.normal(size=(5, 5))
    cov0 = a @ a.T + np.eye(5)
    x0 = rng.normal(size=5)
    state = np.zeros(K.EKF_STATE_SIZE)
    state[:5] = x0
    cov = cov0.copy()
    K.ekf_scalar_update(state, cov, 4, 0.3, 0.02)
    h = np.zeros((1, 5))
    h[0, 4] = 1.0
    gain = cov0 @ h.T @ np.linalg.inv(h @ cov0 @ h.T + 0.02)  # eq. 12
    expected = x0 + (gain * 0.3).ravel()  # eq. 13
    expected[2] = (expected[2] + math.pi) % (2 * math.pi) - math.pi
    np.testing.assert_allclose(state[:5], expected, atol=1e-12)
    np.testing.assert_allclose(cov, (np.eye(5) - gain @ h) @ cov0, atol=1e-12)  # eq. 14


def test_ekf_first_gyro_sample_updates_omega_by_the_hand_computed_gain() -> None:
    front = EkfFrontEnd(FusionConfig(mode="ekf"))
    front.add_odometry(Odometry.create(0.0, 0.0, 0.0, 0.0))
    front.add_imu(ImuSample.create(0.1, 0.2))
    state, cov = front.state()
    # P_omega = 0.1^2 + 1.0^2 * 0.1 = 0.11 after prediction; K = 0.11 / (0.11 + 0.01^2).
    gain = 0.11 / 0.1101
    assert state[4] == pytest.approx(gain * 0.2)
    assert cov[4, 4] == pytest.approx((1 - gain) * 0.11)


def _simulate(
    front, times, poses, v, w, odom_turn_bias=0.0, gyro_bias=0.0, rng=None, yaw=False, odom_every=2
):
    """Feed odometry (integrated with a turn-rate bias) and gyro (with bias) to ``front``."""
    rng = rng or np.random.default_rng(0)
    odom = np.array(poses[0], dtype=float)
    dt = times[1] - times[0]
    for k, t in enumerate(times):
        if k > 0:
            dth = (w[k - 1] + odom_turn_bias) * dt
            step = v[k - 1] * dt
            odom = odom + [
                step * math.cos(odom[2] + dth / 2),
                step * math.sin(odom[2] + dth / 2),
                dth,
            ]
        if k % odom_every == 0:
            front.add_odometry(Odometry.create(t, odom[0], odom[1], odom[2]))
        gyro = w[k] + gyro_bias + rng.normal(0, 0.005)
        front.add_imu(ImuSample.create(t + 0.001, gyro, yaw=poses[k, 2] + 0.3 if yaw else None))
    return odom


def test_ekf_removes_odometry_heading_drift_with_the_gyro() -> None:
    times, poses, v, w = drive(30.0, 100.0, lambda t: 0.5, lambda t: 0.2 * math.sin(0.3 * t))
    raw, ekf = make_frontend(FusionConfig(mode="raw")), make_frontend(FusionConfig(mode="ekf"))
    _simulate(raw, times, poses, v, w, odom_turn_bias=0.01)
    _simulate(ekf, times, poses, v, w, odom_turn_bias=0.01)
    t_end = times[-1]
    raw_pose, ekf_pose = raw.pose_at(t_end).as_array(), ekf.pose_at(t_end).as_array()
    raw_heading = abs(raw_pose[2] - poses[-1, 2])
    ekf_heading = abs(ekf_pose[2] - poses[-1, 2])
    assert raw_heading > 0.25
    assert ekf_heading < 0.1 * raw_heading
    assert np.hypot(*(ekf_pose[:2] - poses[-1, :2])) < 0.2 * np.hypot(
        *(raw_pose[:2] - poses[-1, :2])
    )


def test_ekf_absolute_imu_yaw_holds_the_heading_whatever_its_frame_offset() -> None:
    times, poses, v, w = drive(20.0, 100.0, lambda t: 0.4, lambda t: 0.1)
    ekf = make_frontend(FusionConfig(mode="ekf"))
    _simulate(ekf, times, poses, v, w, odom_turn_bias=0.02, gyro_bias=0.01, yaw=True)
    heading = ekf.pose_at(times[-1]).theta
    assert abs(math.remainder(heading - poses[-1, 2], 2 * math.pi)) < 0.01


def test_ekf_estimates_the_gyro_bias_while_the_wheels_stand_still() -> None:
    times, poses, v, w = drive(20.0, 100.0, lambda t: 0.0, lambda t: 0.0)
    ekf = make_frontend(FusionConfig(mode="ekf"))
    _simulate(ekf, times, poses, v, w, gyro_bias=0.01)
    assert ekf.diagnostics()["ekf"]["gyro_bias"] == pytest.approx(0.01, abs=1e-3)
    assert abs(ekf.pose_at(times[-1]).theta) < 0.01


def test_ekf_bridges_an_odometry_dropout_on_the_imu_and_resumes_without_a_jump() -> None:
    times, poses, v, w = drive(10.0, 100.0, lambda t: 0.5, lambda t: 0.2)
    ekf = make_frontend(FusionConfig(mode="ekf"))
    rng = np.random.default_rng(2)
    for k, t in enumerate(times):
        if k % 2 == 0 and not (4.0 <= t < 6.0):
            ekf.add_odometry(Odometry.create(t, *poses[k]))
        ekf.add_imu(ImuSample.create(t + 0.001, w[k] + rng.normal(0, 0.005)))
    inside = ekf.pose_at(5.9).as_array()
    k59 = int(round(5.9 * 100))
    assert np.hypot(*(inside[:2] - poses[k59, :2])) < 0.05
    end = ekf.pose_at(times[-1]).as_array()
    assert np.hypot(*(end[:2] - poses[-1, :2])) < 0.05
    assert ekf.diagnostics()["time"]["dropouts"] == {"odometry": 1}


def test_gyro_bias_is_learnt_from_scan_matching_while_driving() -> None:
    from test_fusion_helpers import make_laser, scan_at

    laser = make_laser(360)
    front = make_frontend(FusionConfig(mode="ekf", ekf={"icp_bias_gain": 0.05}), laser)
    times, poses, v, w = drive(
        20.0, 100.0, lambda t: 0.3, lambda t: 0.2 * math.sin(0.5 * t), start=(-3.0, -1.5, 0.0)
    )
    rng = np.random.default_rng(4)
    for k, t in enumerate(times):
        if k % 2 == 0:
            front.add_odometry(Odometry.create(t, *poses[k]))
        front.add_imu(ImuSample.create(t, w[k] + 0.01 + rng.normal(0, 0.002)))
        if k % 10 == 0:
            front.observe_scan(scan_at(poses[k], laser, t, noise=0.005, rng=rng), laser)
            front.pose_at(t)
    assert front.diagnostics()["gyro_bias_icp"] == pytest.approx(0.01, abs=0.002)
