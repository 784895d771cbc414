"""Odometry motion model: decomposition, sampling statistics, density."""

from __future__ import annotations

import numpy as np
import pytest

from slamcore.engine.motion import OdometryIncrement, OdometryMotionModel, decompose
from slamcore.geometry import between, compose


def test_decompose_then_compose_reproduces_the_odometry_motion():
    before = np.array([1.0, 2.0, 0.3])
    after = np.array([1.8, 2.5, -0.4])
    u = decompose(before, after)
    np.testing.assert_allclose(compose(before, u.as_pose()), after, atol=1e-12)


def test_decompose_driving_backwards_gives_negative_translation_and_small_rotation():
    u = decompose(np.array([0.0, 0.0, 0.0]), np.array([-0.5, 0.01, 0.0]))
    assert u.trans < 0
    assert abs(u.rot1) < 0.05 and abs(u.rot2) < 0.05


def test_decompose_of_zero_motion_is_zero():
    u = decompose(np.array([3.0, -1.0, 2.0]), np.array([3.0, -1.0, 2.0]))
    assert u.rot1 == 0.0 and u.rot2 == 0.0
    assert abs(u.trans) < 1e-12


def test_pure_rotation_has_no_translation():
    u = decompose(np.zeros(3), np.array([0.0, 0.0, 1.2]))
    assert u.trans == 0.0 and u.rot1 == 0.0
    assert u.rot2 == pytest.approx(1.2)


def test_sample_statistics_match_the_gmapping_sigma_gains():
    model = OdometryMotionModel(srr=0.1, srt=0.1, str_=0.2, stt=0.2)
    u = OdometryIncrement(0.0, 1.0, 0.0)  # 1 m straight ahead
    rng = np.random.default_rng(1)
    samples = model.sample(np.zeros((200_000, 3)), u, rng)
    # translation sigma = srr * 1 m = 0.1 m; rotation sigmas = str * 1 m = 0.2 rad each
    distance = np.hypot(samples[:, 0], samples[:, 1])
    assert distance.mean() == pytest.approx(1.0, abs=0.002)
    assert distance.std() == pytest.approx(0.1, rel=0.02)
    heading_sigma = np.sqrt(2.0) * 0.2  # rot1 + rot2 noise
    assert samples[:, 2].std() == pytest.approx(heading_sigma, rel=0.02)
    assert np.arctan2(samples[:, 1], samples[:, 0]).std() == pytest.approx(0.2, rel=0.02)


def test_zero_motion_samples_stay_within_the_sigma_floor():
    model = OdometryMotionModel(min_sigma_translation=0.002, min_sigma_rotation=0.001)
    rng = np.random.default_rng(2)
    samples = model.sample(np.zeros((50_000, 3)), OdometryIncrement(0.0, 0.0, 0.0), rng)
    assert samples[:, 2].std() == pytest.approx(np.sqrt(2) * 0.001, rel=0.05)
    assert np.hypot(samples[:, 0], samples[:, 1]).max() < 0.02


def test_sampling_is_deterministic_for_a_seed():
    model = OdometryMotionModel()
    u = OdometryIncrement(0.1, 0.4, -0.2)
    poses = np.zeros((10, 3))
    a = model.sample(poses, u, np.random.default_rng(7))
    b = model.sample(poses, u, np.random.default_rng(7))
    np.testing.assert_array_equal(a, b)


def test_log_density_peaks_at_the_prediction_and_integrates_to_one():
    model = OdometryMotionModel()
    u = OdometryIncrement(0.2, 0.5, 0.1)
    prev = np.array([[1.0, -2.0, 0.7]])
    pred = model.predict(prev, u)[0]
    cov = model.local_covariance(u)
    sig = np.sqrt(np.diag(cov))
    ticks = [np.linspace(-5 * s, 5 * s, 41) for s in sig]
    gx, gy, gt = np.meshgrid(*ticks, indexing="ij")
    local = np.column_stack((gx.ravel(), gy.ravel(), gt.ravel()))
    candidates = compose(pred[None, :], local)[None, :, :]
    log_p = model.log_density(candidates, prev, u)[0]
    cell = np.prod([t[1] - t[0] for t in ticks])
    assert np.exp(log_p).sum() * cell == pytest.approx(1.0, rel=0.02)
    assert np.argmax(log_p) == local.shape[0] // 2


def test_local_covariance_matches_sampled_errors():
    model = OdometryMotionModel()
    u = OdometryIncrement(0.05, 0.3, 0.02)
    rng = np.random.default_rng(3)
    prev = np.zeros((100_000, 3))
    samples = model.sample(prev, u, rng)
    error = between(model.predict(prev[:1], u), samples)
    np.testing.assert_allclose(np.cov(error.T), model.local_covariance(u), rtol=0.1, atol=2e-5)
