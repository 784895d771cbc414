"""Checkpoints: a resumed run continues bit for bit like the uninterrupted one."""

from __future__ import annotations

import numpy as np
import pytest
from engine_world import LASER, feed, stream

from slamcore.engine import EngineConfig, SlamEngine, build_engine, load_engine
from slamcore.types import ImuSample

CONFIG = EngineConfig().with_overrides(
    {"filter": {"particles": 6, "linear_update": 0.3, "resample_threshold": 0.9}}
)


def outputs(engine: SlamEngine, estimates) -> dict:
    return {
        "trajectory": engine.trajectory(),
        "particles": engine.particles()[0],
        "weights": engine.particles()[1],
        "map": engine.occupancy_grid().log_odds,
        "origin": np.array(engine.occupancy_grid().origin),
        "poses": np.array([[e.x, e.y, e.theta, e.n_effective, e.match_score] for e in estimates]),
        "covariances": np.array([e.covariance for e in estimates]),
        "version": np.array(engine.map_version),
    }


@pytest.mark.parametrize("split", [0, 1, 21, 40])
def test_resumed_run_is_bitwise_equal_to_the_uninterrupted_run(tmp_path, split):
    events = list(stream(30, seed=4))
    straight = build_engine(CONFIG, laser=LASER, seed=9)
    straight_estimates = feed(straight, events)

    first = build_engine(CONFIG, laser=LASER, seed=9)
    feed(first, events[:split])
    path = tmp_path / "state.npz"
    first.save_checkpoint(path)
    resumed = load_engine(path)
    resumed_estimates = feed(resumed, events[split:])

    expected = outputs(straight, straight_estimates[split // 2 :])
    got = outputs(resumed, resumed_estimates)
    for key in expected:
        np.testing.assert_array_equal(got[key], expected[key], err_msg=key)
    assert resumed.n_resamples == straight.n_resamples > 0


def with_imu(events: list) -> list:
    """``events`` with an IMU sample between each two odometry readings (their yaw rate)."""
    out, previous = [], None
    for kind, message in events:
        if kind == "odom" and previous is not None:
            dt = message.timestamp - previous.timestamp
            turn = np.angle(np.exp(1j * (message.theta - previous.theta)))
            out.append(("imu", ImuSample.create(previous.timestamp + 0.5 * dt, turn / dt)))
        if kind == "odom":
            previous = message
        out.append((kind, message))
    return out


@pytest.mark.parametrize("mode", ["raw", "ekf", "heading_threshold", "icp", "icp_imu"])
def test_every_front_end_resumes_bitwise_from_its_state_dict(tmp_path, mode):
    config = CONFIG.with_overrides({"fusion": {"mode": mode}})
    events = with_imu(list(stream(24, seed=2)))
    split = 30  # mid-run: the front-end holds odometry, IMU and a previous scan
    straight = build_engine(config, laser=LASER, seed=5)
    straight_estimates = feed(straight, events)
    first = build_engine(config, laser=LASER, seed=5)
    first_estimates = feed(first, events[:split])
    first.save_checkpoint(tmp_path / "state.npz")
    resumed = load_engine(tmp_path / "state.npz")
    resumed_estimates = feed(resumed, events[split:])
    expected = outputs(straight, straight_estimates[len(first_estimates) :])
    got = outputs(resumed, resumed_estimates)
    for key in expected:
        np.testing.assert_array_equal(got[key], expected[key], err_msg=key)
    assert (
        resumed_estimates[-1].diagnostics["frontend"]
        == (straight_estimates[-1].diagnostics["frontend"])
    )


def test_checkpoint_restores_configuration_laser_and_counters(tmp_path):
    engine = build_engine(CONFIG, laser=LASER, seed=3)
    feed(engine, list(stream(12, seed=1)))
    engine.save_checkpoint(tmp_path / "a.npz")
    loaded = load_engine(tmp_path / "a.npz")
    assert loaded.config == engine.config
    assert loaded.laser == engine.laser
    assert (loaded.step, loaded.n_scans, loaded.seed) == (engine.step, engine.n_scans, 3)
    assert loaded.rng.bit_generator.state == engine.rng.bit_generator.state
    assert loaded.changed_tiles(-1)[0] == engine.map_version


def test_loading_a_file_that_is_not_a_checkpoint_fails_clearly(tmp_path):
    path = tmp_path / "bad.npz"
    np.savez(path, meta=np.array('{"format": 99}'))
    with pytest.raises(ValueError, match="unknown checkpoint format"):
        load_engine(path)
