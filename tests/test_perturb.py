"""Odometry perturbation: the model's systematic and random parts, and whole logs."""

from __future__ import annotations

import gzip
import math

import numpy as np
import pytest

from slamcore.geometry import between
from slamcore.io.carmen import read_log
from slamcore.io.perturb import OdometryDrift, perturb_log, perturb_poses

NO_NOISE = {"trans_noise": 0.0, "rot_noise_per_m": 0.0, "rot_noise_per_rad": 0.0}


def _straight_line(n: int = 101, step: float = 0.1) -> np.ndarray:
    return np.column_stack((np.arange(n) * step, np.zeros(n), np.zeros(n)))


def test_scale_error_stretches_distance_travelled():
    poses = _straight_line()
    out = perturb_poses(poses, OdometryDrift(scale_error=0.05, heading_bias=0.0, **NO_NOISE), 0)
    assert out[-1, 0] == pytest.approx(10.0 * 1.05)
    assert np.allclose(out[:, 1:], 0.0)


def test_heading_bias_turns_at_the_given_rate_per_metre():
    poses = _straight_line()
    out = perturb_poses(poses, OdometryDrift(scale_error=0.0, heading_bias=0.02, **NO_NOISE), 0)
    assert out[-1, 2] == pytest.approx(0.02 * 10.0)
    assert out[-1, 1] > 0.0  # a CCW bias bends the path to the left


def test_zero_model_leaves_poses_unchanged():
    rng = np.random.default_rng(1)
    poses = np.cumsum(rng.normal(size=(50, 3)) * 0.1, axis=0)
    out = perturb_poses(poses, OdometryDrift(scale_error=0.0, heading_bias=0.0, **NO_NOISE), 7)
    assert np.allclose(between(poses, out), 0.0, atol=1e-9)


def test_zero_motion_gets_no_noise():
    poses = np.tile([1.0, 2.0, 0.3], (20, 1))
    out = perturb_poses(poses, OdometryDrift(), 3)
    assert np.allclose(out, poses)


def test_noise_is_seeded_and_grows_like_a_random_walk():
    poses = _straight_line(1001, 0.01)  # 10 m in 1 cm steps
    model = OdometryDrift(
        scale_error=0.0,
        heading_bias=0.0,
        trans_noise=0.05,
        rot_noise_per_m=0.0,
        rot_noise_per_rad=0.0,
    )
    assert np.array_equal(perturb_poses(poses, model, 5), perturb_poses(poses, model, 5))
    assert not np.array_equal(perturb_poses(poses, model, 5), perturb_poses(poses, model, 6))
    ends = np.array([perturb_poses(poses, model, seed)[-1, 0] for seed in range(200)])
    # variance per metre: std after 10 m is 0.05 * sqrt(10) whatever the sampling step
    assert np.std(ends - 10.0) == pytest.approx(0.05 * math.sqrt(10.0), rel=0.15)


def test_one_pose_and_bad_shapes():
    assert perturb_poses(np.array([[1.0, 2.0, 3.0]]), OdometryDrift(), 0).tolist() == [[1, 2, 3]]
    with pytest.raises(ValueError, match="shape"):
        perturb_poses(np.zeros((4, 2)), OdometryDrift(), 0)
    with pytest.raises(ValueError, match="trans_noise"):
        OdometryDrift(trans_noise=-1.0)


def _log(tmp_path):
    lines = ["# original header\n", "PARAM robot_use_laser on h 0\n"]
    for k in range(20):
        x = 0.2 * k
        lines.append(f"ODOM {x} 0 0 0 0 0 {k} h {k}\n")
        ranges = " ".join(["2.5"] * 180)
        lines.append(f"FLASER 180 {ranges} {x + 5} 1 0.1 {x} 0 0 {k + 0.5} h {k + 0.5}\n")
        lines.append(f"ODOM {x} 0 0 0 0 0 0 h 0\n")  # a GMapping-style line stamped 0
    path = tmp_path / "in.log"
    path.write_text("".join(lines))
    return path


def test_perturbed_log_changes_odometry_consistently_and_keeps_the_rest(tmp_path):
    source = _log(tmp_path)
    out = tmp_path / "out.log"
    model = OdometryDrift(scale_error=0.1, heading_bias=0.05)
    summary = perturb_log(source, out, model, seed=4)
    assert summary.n_odometry_poses == 60 and summary.final_offset_m > 0.3
    text = out.read_text()
    assert text.startswith("# slam perturb: odometry drift and noise added with seed 4\n")
    assert "heading_bias = 0.05 rad/m" in text
    assert "# original header\nPARAM robot_use_laser on h 0\n" in text
    before, after = list(read_log(source)), list(read_log(out))
    assert [(r.sensor, r.message.timestamp) for r in before] == [
        (r.sensor, r.message.timestamp) for r in after
    ]
    for old, new in zip(before, after, strict=True):
        if old.kind == "laser":
            assert new.logged_pose == old.logged_pose  # FLASER x y theta untouched
            assert np.array_equal(new.message.ranges, old.message.ranges)
    # ODOM line and the scan's odom_* at the same true pose get the same perturbed pose
    odom_of_scan = [r.odom_pose for r in after if r.kind == "laser"]
    odom_lines = [r.message.pose for r in after if r.kind == "odom"]
    for k, pose in enumerate(odom_of_scan):
        for other in (odom_lines[2 * k], odom_lines[2 * k + 1]):
            assert (other.x, other.y) == pytest.approx((pose.x, pose.y), abs=1e-12)
    assert odom_lines[-1].x != pytest.approx(0.2 * 19)
    assert perturb_log(source, tmp_path / "again.log", model, seed=4) == summary
    assert (tmp_path / "again.log").read_text() == text


def test_perturb_refuses_to_overwrite_its_input(tmp_path):
    source = _log(tmp_path)
    with pytest.raises(ValueError, match="overwrite"):
        perturb_log(source, source, OdometryDrift(), seed=1)


def test_perturb_updates_robotlaser_poses_with_their_offset(tmp_path):
    ranges = " ".join(["1.0"] * 4)
    lines = []
    for k in range(3):
        x = float(k)
        lines.append(
            f"ROBOTLASER1 0 -1.5 3.0 1.0 20 0.01 0 4 {ranges} 0 {x + 0.2} 0 0 {x} 0 0 "
            f"0 0 0 0 0 {k} h {k}\n"
        )
    source = tmp_path / "rl.log"
    source.write_text("".join(lines))
    perturb_log(source, tmp_path / "rl2.log", OdometryDrift(heading_bias=0.1), seed=0)
    for record in read_log(tmp_path / "rl2.log"):
        offset = between(record.odom_pose.as_array(), record.logged_pose.as_array())
        assert offset.tolist() == pytest.approx([0.2, 0.0, 0.0], abs=1e-9)


def test_perturb_reads_and_writes_gzip(tmp_path):
    source = _log(tmp_path)
    packed = tmp_path / "in.log.gz"
    packed.write_bytes(gzip.compress(source.read_bytes()))
    out = tmp_path / "out.log.gz"
    perturb_log(packed, out, OdometryDrift(), seed=2)
    assert out.read_bytes()[:2] == b"\x1f\x8b"
    plain = tmp_path / "plain.log"
    perturb_log(source, plain, OdometryDrift(), seed=2)
    unpacked = gzip.decompress(out.read_bytes()).decode()
    assert unpacked.replace("in.log.gz", "in.log") == plain.read_text()
