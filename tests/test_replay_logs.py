"""From a CARMEN log to engine input: odometry source, laser geometry and mount."""

import math

import numpy as np

from slamcore.engine.replay import laser_spec_from_log, log_records
from slamcore.io.carmen import CarmenWriter
from slamcore.types import LaserScan, Odometry, Pose2D


def _write_log(path, with_offset: bool) -> None:
    with CarmenWriter(path) as writer:
        if with_offset:
            writer.write_param("robot_frontlaser_offset", 0.2)
        for step in range(3):
            t = 10.0 + step
            odom = Odometry.create(t, 0.1 * step, 0.0, 0.0)
            writer.write_odometry(odom)
            scan = LaserScan.create(
                t, np.full(180, 3.0), angle_min=-math.pi / 2, angle_increment=math.pi / 180
            )
            writer.write_laser(scan, Pose2D(0.1 * step, 0, 0), odom.pose, sensor="FLASER")


def test_laser_mount_comes_from_robot_frontlaser_offset(tmp_path):
    _write_log(tmp_path / "a.clf", with_offset=True)
    spec = laser_spec_from_log(tmp_path / "a.clf")
    assert spec is not None
    assert spec.n_beams == 180
    assert spec.mount.x == 0.2 and spec.mount.y == 0.0


def test_laser_sits_at_the_base_without_the_param(tmp_path):
    _write_log(tmp_path / "b.clf", with_offset=False)
    assert laser_spec_from_log(tmp_path / "b.clf").mount == Pose2D()


def test_log_without_scans_has_no_laser(tmp_path):
    path = tmp_path / "c.clf"
    with CarmenWriter(path) as writer:
        writer.write_odometry(Odometry.create(1.0, 0, 0, 0))
    assert laser_spec_from_log(path) is None


def test_laser_odometry_replaces_odom_lines_one_reading_per_scan(tmp_path):
    _write_log(tmp_path / "d.clf", with_offset=False)
    kinds = [kind for kind, _ in log_records(tmp_path / "d.clf")]
    assert kinds == ["odom", "scan"] * 3
