"""Time alignment: interpolation, clock offsets, out-of-order and stale data, extrapolation."""

from __future__ import annotations

import math

import numpy as np
import pytest
from test_fusion_helpers import drive

from slamcore.fusion import FusionConfig, MotionFrontEnd, make_frontend
from slamcore.fusion.config import TimeAlignmentConfig
from slamcore.fusion.timing import KIND_ODOM, MessageBuffer, RateHistory
from slamcore.types import ImuSample, Odometry

MODES = ["raw", "ekf", "heading_threshold", "icp", "icp_imu"]


@pytest.mark.parametrize("mode", MODES)
def test_every_mode_builds_a_front_end_with_json_ready_diagnostics(mode) -> None:
    import json

    front = make_frontend(FusionConfig(mode=mode))
    assert isinstance(front, MotionFrontEnd)
    front.add_odometry(Odometry.create(0.0, 0.0, 0.0, 0.0))
    front.add_imu(ImuSample.create(0.0, 0.0))
    json.dumps(front.diagnostics())
    assert all(0.0 <= w <= 1.0 for w in front.sensor_weights().values())


def test_raw_pose_is_se2_interpolated_to_the_scan_time() -> None:
    front = make_frontend(FusionConfig(mode="raw"))
    front.add_odometry(Odometry.create(0.0, 0.0, 0.0, 3.1))
    front.add_odometry(Odometry.create(0.1, 1.0, 2.0, -3.1))
    pose = front.pose_at(0.05)
    assert (pose.x, pose.y) == pytest.approx((0.5, 1.0))
    assert abs(math.remainder(pose.theta - math.pi, 2 * math.pi)) < 1e-9  # the short way round


def test_no_pose_before_any_odometry_and_first_pose_before_the_first_reading() -> None:
    front = make_frontend(FusionConfig(mode="ekf"))
    assert front.pose_at(1.0) is None
    front.add_imu(ImuSample.create(1.0, 0.1))
    assert front.pose_at(1.0) is None
    front.add_odometry(Odometry.create(2.0, 1.0, 1.0, 0.0))
    assert front.pose_at(1.5).as_array() == pytest.approx([1.0, 1.0, 0.0])
    assert front.diagnostics()["before_first_odometry"] == 1


def _feed(front, times, poses, w, order=None, odom_stamp_shift=0.0, imu_stamp_shift=0.0):
    messages = []
    for k, t in enumerate(times):
        if k % 2 == 0:
            messages.append(("odom", t, k))
        messages.append(("imu", t + 0.003, k))
    if order is not None:
        messages = [messages[i] for i in order]
    for kind, t, k in messages:
        if kind == "odom":
            front.add_odometry(Odometry.create(t + odom_stamp_shift, *poses[k]))
        else:
            front.add_imu(ImuSample.create(t + imu_stamp_shift, w[k]))


def _late_order(n: int, share: float, max_delay: int, rng: np.random.Generator) -> np.ndarray:
    """Arrival order where ``share`` of the messages arrive up to ``max_delay`` places late."""
    keys = np.arange(n, dtype=float)
    late = rng.random(n) < share
    keys[late] += rng.integers(1, max_delay + 1, late.sum()) + 0.5
    return np.argsort(keys, kind="stable")


@pytest.mark.parametrize("mode", ["raw", "ekf", "heading_threshold"])
def test_clock_offset_and_out_of_order_arrivals_reproduce_the_in_order_result(mode) -> None:
    times, poses, v, w = drive(10.0, 100.0, lambda t: 0.5, lambda t: 0.3 * math.sin(t))
    reference = make_frontend(FusionConfig(mode=mode))
    _feed(reference, times, poses, w)
    # Odometry clock runs 40 ms behind; 20 % of all messages arrive late (up to 10 places).
    config = FusionConfig(mode=mode, time=TimeAlignmentConfig(odom_clock_offset_s=0.04))
    shuffled = make_frontend(config)
    order = _late_order(2 * len(times) - len(times) // 2, 0.2, 10, np.random.default_rng(0))
    _feed(shuffled, times, poses, w, order=order, odom_stamp_shift=-0.04)
    queries = np.arange(0.05, 9.9, 0.1)
    a = np.array([reference.pose_at(t).as_array() for t in queries])
    b = np.array([shuffled.pose_at(t).as_array() for t in queries])
    np.testing.assert_allclose(a, b, atol=1e-9)
    diag = shuffled.diagnostics()["time"]
    assert diag["out_of_order"] and diag["rejected_total"] == 0


def test_streamed_scan_poses_with_late_messages_stay_within_1_cm() -> None:
    """Poses read at scan time, before the late messages arrive, against the in-order run."""
    times, poses, v, w = drive(10.0, 100.0, lambda t: 0.5, lambda t: 0.3 * math.sin(t))
    ref = make_frontend(FusionConfig(mode="ekf"))
    late = make_frontend(FusionConfig(mode="ekf"))
    rng = np.random.default_rng(1)
    pending: list[tuple[float, object]] = []
    errors = []
    for k, t in enumerate(times):
        msgs = [Odometry.create(t, *poses[k])] if k % 2 == 0 else []
        msgs.append(ImuSample.create(t + 0.003, w[k]))
        for m in msgs:
            (ref.add_odometry if isinstance(m, Odometry) else ref.add_imu)(m)
            if rng.random() < 0.2:
                pending.append((t + rng.uniform(0.01, 0.05), m))
            else:
                (late.add_odometry if isinstance(m, Odometry) else late.add_imu)(m)
        for item in [p for p in pending if p[0] <= t]:
            pending.remove(item)
            m = item[1]
            (late.add_odometry if isinstance(m, Odometry) else late.add_imu)(m)
        if k % 10 == 5:
            errors.append(np.hypot(*(ref.pose_at(t).as_array() - late.pose_at(t).as_array())[:2]))
    assert max(errors) < 0.01


def test_data_older_than_the_window_is_rejected_and_counted() -> None:
    front = make_frontend(
        FusionConfig(mode="raw", time=TimeAlignmentConfig(out_of_order_window_s=0.2))
    )
    front.add_odometry(Odometry.create(0.0, 0.0, 0.0, 0.0))
    front.add_odometry(Odometry.create(1.0, 1.0, 0.0, 0.0))
    front.add_odometry(Odometry.create(0.5, 9.0, 9.0, 0.0))  # 0.5 s late: stale
    front.add_odometry(Odometry.create(0.9, 0.9, 0.0, 0.0))  # 0.1 s late: accepted
    front.add_odometry(Odometry.create(0.9, 0.9, 0.0, 0.0))  # the same again: duplicate
    assert front.pose_at(0.5).x == pytest.approx(0.5)
    diag = front.diagnostics()["time"]
    assert diag["rejected"] == {"odometry:stale": 1, "odometry:duplicate": 1}
    assert diag["out_of_order"] == {"odometry": 2}


def test_a_scan_past_the_newest_odometry_is_extrapolated_within_the_bound_only() -> None:
    config = FusionConfig(mode="raw", time=TimeAlignmentConfig(max_extrapolation_s=0.2))
    front = make_frontend(config)
    front.add_odometry(Odometry.create(0.0, 0.0, 0.0, 0.0))
    front.add_odometry(Odometry.create(0.1, 0.1, 0.0, 0.0))
    assert not front.covers(0.15)
    assert front.pose_at(0.15).x == pytest.approx(0.15)
    assert front.pose_at(1.0).x == pytest.approx(0.3)  # clamped at 0.2 s past the newest
    diag = front.diagnostics()
    assert diag["extrapolated"] == 2 and diag["extrapolation_clamped"] == 1


def test_laser_delay_moves_the_scan_to_its_true_time() -> None:
    config = FusionConfig(mode="raw", time=TimeAlignmentConfig(laser_delay_s=0.03))
    front = make_frontend(config)
    for k in range(11):
        front.add_odometry(Odometry.create(0.01 * k, 0.01 * k, 0.0, 0.0))
    assert front.pose_at(0.08).x == pytest.approx(0.05)


def test_rate_history_integral_matches_the_trapezoid_reference() -> None:
    rng = np.random.default_rng(2)
    times = np.sort(rng.uniform(0, 2, 200))
    rates = rng.normal(0, 1, 200)
    history = RateHistory()
    for i in rng.permutation(200):
        history.add(times[i], rates[i])
    t0, t1 = 0.5, 1.5
    grid = np.concatenate(([t0], times[(times > t0) & (times < t1)], [t1]))
    values = np.interp(grid, times, rates)
    expected = np.trapezoid(values, grid)
    assert history.integrate(t0, t1, max_gap_s=1.0) == pytest.approx(expected)
    assert history.integrate(-1.0, 0.5, max_gap_s=1.0) is None  # not covered


def test_message_buffer_keeps_time_order_and_trims_old_rows() -> None:
    buffer = MessageBuffer(3, capacity=64, keep_s=1.0)
    rng = np.random.default_rng(3)
    for k in range(500):
        t = 0.01 * k + (rng.uniform(-0.03, 0) if k % 5 == 0 else 0.0)
        buffer.insert(t, KIND_ODOM, (t, 0.0, 0.0))
        buffer.valid_upto = buffer.count
    times = buffer.times[: buffer.count]
    assert np.all(np.diff(times) >= 0)
    assert times[-1] - times[0] < 2.5 and buffer.count < 300
    np.testing.assert_array_equal(buffer.values[: buffer.count, 0], times)


@pytest.mark.parametrize("mode", MODES)
def test_front_end_state_survives_a_pickle_round_trip_for_engine_checkpoints(mode) -> None:
    import pickle

    front = make_frontend(FusionConfig(mode=mode))
    for k in range(20):
        front.add_odometry(Odometry.create(0.05 * k, 0.02 * k, 0.0, 0.0))
        front.add_imu(ImuSample.create(0.05 * k + 0.01, 0.0))
    copy = pickle.loads(pickle.dumps(front))
    if mode.startswith("icp"):
        assert copy.pose_at(0.5) is None and front.pose_at(0.5) is None  # no scans yet
    else:
        assert copy.pose_at(0.5).as_array() == pytest.approx(front.pose_at(0.5).as_array())
    assert copy.diagnostics()["time"] == front.diagnostics()["time"]
