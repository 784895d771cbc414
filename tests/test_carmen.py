"""CARMEN reader and writer: every message type, malformed lines, .gz, round trips, real logs."""

from __future__ import annotations

import gzip
import math
from collections import Counter
from pathlib import Path

import numpy as np
import pytest

from slamcore.io.carmen import (
    SICK_NO_RETURN_M,
    CarmenFormatError,
    CarmenReader,
    CarmenWriter,
    LogLimits,
    LogTooLarge,
    flaser_geometry,
    log_trajectory,
    read_log,
)
from slamcore.types import ImuSample, LaserScan, Odometry, Pose2D


def _write(tmp_path: Path, text: str, name: str = "t.log") -> Path:
    path = tmp_path / name
    path.write_text(text)
    return path


def _flaser(ranges: list[float], t: float, pose=(1, 2, 0.5), odom=(3, 4, -0.5)) -> str:
    values = " ".join(str(r) for r in ranges)
    p = " ".join(str(v) for v in (*pose, *odom))
    return f"FLASER {len(ranges)} {values} {p} {t} host {t}\n"


# -- message types -----------------------------------------------------------------------------


def test_odom_line_uses_ipc_timestamp_and_velocities(tmp_path):
    path = _write(tmp_path, "ODOM 1.5 -2 0.25 0.3 0.1 0 100.5 robot 200.0\n")
    (record,) = list(read_log(path))
    assert record.kind == "odom" and record.sensor == "ODOM" and record.line == 1
    odom = record.message
    assert (odom.timestamp, odom.x, odom.y, odom.theta) == (100.5, 1.5, -2.0, 0.25)
    assert (odom.v, odom.omega) == (0.3, 0.1)
    assert record.logged_pose is None and record.odom_pose is None


def test_flaser_carries_logged_and_odometry_poses(tmp_path):
    path = _write(tmp_path, _flaser([1.0] * 180, 5.0))
    (record,) = list(read_log(path))
    assert record.kind == "laser" and record.sensor == "FLASER"
    assert record.logged_pose == Pose2D(1, 2, 0.5)
    assert record.odom_pose == Pose2D(3, 4, -0.5)
    assert record.message.timestamp == 5.0


@pytest.mark.parametrize(
    ("n_beams", "increment_deg", "last_deg"),
    [(180, 1.0, 89.0), (181, 1.0, 90.0), (360, 0.5, 89.5), (361, 0.5, 90.0), (90, 180 / 89, 90.0)],
)
def test_flaser_beam_angles_follow_carmen_convention(tmp_path, n_beams, increment_deg, last_deg):
    path = _write(tmp_path, _flaser([2.0] * n_beams, 1.0))
    scan = next(iter(read_log(path))).message
    angles = np.degrees(scan.angles())
    assert angles[0] == pytest.approx(-90.0)
    assert np.degrees(scan.angle_increment) == pytest.approx(increment_deg)
    assert angles[-1] == pytest.approx(last_deg)


def test_flaser_max_readings_mean_no_return(tmp_path):
    path = _write(tmp_path, _flaser([1.0, 81.83, 81.91, 25.0] + [3.0] * 176, 1.0))
    scan = next(iter(read_log(path))).message
    assert scan.range_max == SICK_NO_RETURN_M
    assert scan.valid_mask()[:4].tolist() == [True, False, False, True]
    assert scan.ranges[2] == np.float32(81.91)  # kept as read


def test_flaser_range_max_comes_from_param_line(tmp_path):
    text = "PARAM robot_front_laser_max 30.0 host 0\n" + _flaser([29.9, 30.0] + [1.0] * 178, 1.0)
    reader = read_log(_write(tmp_path, text))
    scan = next(iter(reader)).message
    assert scan.range_max == 30.0
    assert scan.valid_mask()[:2].tolist() == [True, False]
    assert reader.params["robot_front_laser_max"] == "30.0"


def test_a_declared_range_max_that_the_scans_contradict_is_set_aside(tmp_path):
    # edmonton's quirk: PARAM robot_front_laser_max 10, but real returns out to 43 m and the
    # scanner's no-return code at 51.15 m
    rng = np.random.default_rng(3)
    lines = ["PARAM robot_front_laser_max 10 nohost 0\n"]
    for t in range(60):
        far = np.round(rng.uniform(10.5, 43.0, 60), 2).tolist()
        lines.append(_flaser(far + [51.15] * 20 + [2.5] * 100, float(t)))
    reader = read_log(_write(tmp_path, "".join(lines)))
    scan = next(iter(reader)).message
    assert scan.range_max == pytest.approx(51.15)
    assert scan.valid_mask()[:60].all() and not scan.valid_mask()[60:80].any()
    assert any("declares FLASER range_max 10" in note for note in reader.laser_model.notes)


def test_flaser_range_max_argument_wins(tmp_path):
    text = "PARAM robot_front_laser_max 30.0 host 0\n" + _flaser([1.0] * 180, 1.0)
    scan = next(iter(read_log(_write(tmp_path, text), range_max=8.0))).message
    assert scan.range_max == 8.0


def test_whole_metre_saturation_is_detected_as_range_max(tmp_path):
    lines = [_flaser([50.0, 50.0, 12.3] + [2.0] * 177, float(t)) for t in range(3)]
    scan = next(iter(read_log(_write(tmp_path, "".join(lines))))).message
    assert scan.range_max == 50.0
    assert not scan.valid_mask()[0] and scan.valid_mask()[2]


@pytest.mark.parametrize("farthest", [17.31, 3.0])
def test_a_repeated_short_or_fractional_maximum_is_not_taken_for_saturation(tmp_path, farthest):
    lines = [_flaser([farthest, farthest, 1.0] + [2.0] * 177, float(t)) for t in range(3)]
    scan = next(iter(read_log(_write(tmp_path, "".join(lines))))).message
    assert scan.range_max == SICK_NO_RETURN_M
    assert scan.valid_mask()[0]


def test_rlaser_is_read_like_flaser(tmp_path):
    text = _flaser([1.0] * 180, 2.0).replace("FLASER", "RLASER")
    (record,) = list(read_log(_write(tmp_path, text)))
    assert record.sensor == "RLASER" and record.message.n_beams == 180


def test_robotlaser1_carries_its_own_geometry_and_poses(tmp_path):
    ranges = " ".join(["1.5"] * 5)
    remissions = " ".join(["0.5"] * 5)
    text = (
        f"ROBOTLASER1 0 -1.0 2.0 0.5 20.0 0.01 0 5 {ranges} 5 {remissions} "
        "1.1 2.1 0.3 1.0 2.0 0.3 0.2 0.1 0 0 0 42.0 host 42.5\n"
    )
    (record,) = list(read_log(_write(tmp_path, text)))
    scan = record.message
    assert record.sensor == "ROBOTLASER1" and scan.timestamp == 42.0
    assert (scan.angle_min, scan.angle_increment, scan.range_max) == (-1.0, 0.5, 20.0)
    assert scan.intensities is not None and scan.intensities.tolist() == [0.5] * 5
    assert record.logged_pose == Pose2D(1.1, 2.1, 0.3)
    assert record.odom_pose == Pose2D(1.0, 2.0, 0.3)


def test_new_rawlaser_has_geometry_and_no_poses(tmp_path):
    text = "RAWLASER2 0 -2.0 4.0 0.01 30.0 0.01 0 3 1 2 3 0 7.0 host 7.0\n"
    (record,) = list(read_log(_write(tmp_path, text)))
    assert record.sensor == "RAWLASER2"
    assert record.message.angle_min == -2.0 and record.message.range_max == 30.0
    assert record.message.intensities is None
    assert record.logged_pose is None and record.odom_pose is None


def test_old_rawlaser_guesses_flaser_geometry(tmp_path):
    values = " ".join(["2.0"] * 361)
    text = f"RAWLASER1 361 {values} 9.0 host 9.0\n"
    (record,) = list(read_log(_write(tmp_path, text)))
    scan = record.message
    assert scan.n_beams == 361 and scan.timestamp == 9.0
    assert np.degrees(scan.angles()[-1]) == pytest.approx(90.0)


def test_imu_quaternion_q0_is_the_scalar_part(tmp_path):
    yaw = 0.7
    q0, q3 = math.cos(yaw / 2), math.sin(yaw / 2)
    text = f"IMU 0.1 0.2 9.8 {q0} 0 0 {q3} 0 0 0 0.01 0.02 0.3 11.0 host 11.0\n"
    (record,) = list(read_log(_write(tmp_path, text)))
    imu = record.message
    assert record.kind == "imu" and isinstance(imu, ImuSample)
    assert imu.yaw == pytest.approx(yaw)
    assert (imu.gyro_z, imu.accel_x, imu.accel_y, imu.timestamp) == (0.3, 0.1, 0.2, 11.0)


def test_imu_with_zero_quaternion_has_no_yaw(tmp_path):
    text = "IMU nan nan 0 0 0 0 0 0 0 0 0 0 -0.2 1.0 host 1.0\n"
    imu = next(iter(read_log(_write(tmp_path, text)))).message
    assert imu.yaw is None and imu.accel_x is None and imu.gyro_z == -0.2


def test_comments_blank_lines_and_unknown_messages_are_skipped_and_counted(tmp_path):
    text = (
        "# a comment\n\nPARAM robot_use_laser on host 0\nSYNC x 1 host 1\n"
        "TRUEPOS 0 0 0 0 0 0 1 host 1\nNEFF 30\nODOM 0 0 0 0 0 0 1 host 1\n"
    )
    reader = read_log(_write(tmp_path, text))
    records = list(reader)
    assert [r.sensor for r in records] == ["ODOM"]
    assert records[0].line == 7
    assert reader.unknown == Counter({"PARAM": 1, "SYNC": 1, "TRUEPOS": 1, "NEFF": 1})
    assert reader.skipped == 0


def test_missing_logger_timestamp_is_accepted(tmp_path):
    (record,) = list(read_log(_write(tmp_path, "ODOM 1 2 0 0 0 0 3.0 host\n")))
    assert record.message.timestamp == 3.0


# -- malformed lines ---------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("line", "reason"),
    [
        ("ODOM 1 2 x 0 0 0 3.0 host 3.0", "theta is not a number"),
        ("ODOM 1 2 0 0 0 0", "expected ipc_timestamp and host"),
        ("ODOM 1 2 0 0 0 0 3.0 host 3.0 extra more", "unexpected extra fields"),
        ("ODOM nan 2 0 0 0 0 3.0 host 3.0", "x: must be finite"),
        ("FLASER 3 1 2", "ranges: expected 3 values"),
        ("FLASER 3 1 -2 3 0 0 0 0 0 0 1.0 host 1.0", "ranges[1]"),
        ("FLASER 2.5 1 2 0 0 0 0 0 0 1.0 host 1.0", "num_readings must be a non-negative"),
        ("FLASER 0 0 0 0 0 0 0 1.0 host 1.0", "has no readings"),
        ("FLASER 3 1 2 3 0 0 0 0 0 0 inf host 1.0", "ipc_timestamp must be finite"),
        ("IMU 0 0 0 1 0 0 0 0 0 0 0 0", "missing field gz"),
    ],
)
def test_malformed_line_error_names_file_line_and_problem(tmp_path, line, reason):
    path = _write(tmp_path, "# header\n" + line + "\n")
    with pytest.raises(CarmenFormatError) as info:
        list(read_log(path))
    assert str(info.value).startswith(f"{path}:2: ")
    assert reason in str(info.value)
    assert info.value.line == 2 and isinstance(info.value, ValueError)


def test_lenient_mode_skips_and_counts_malformed_lines(tmp_path):
    text = "ODOM 0 0 0 0 0 0 1 h 1\nODOM bad\nFLASER 2 1\nODOM 1 0 0 0 0 0 2 h 2\n"
    reader = read_log(_write(tmp_path, text), lenient=True)
    records = list(reader)
    assert [r.line for r in records] == [1, 4]
    assert reader.skipped == 2 and reader.skipped_lines == [2, 3]
    assert len(reader.warnings) == 2 and ":2:" in reader.warnings[0]


def test_backwards_timestamps_are_counted_kept_dropped_or_rejected(tmp_path):
    text = "ODOM 0 0 0 0 0 0 5 h 5\nODOM 0 0 0 0 0 0 0 h 0\nODOM 0 0 0 0 0 0 6 h 6\n"
    path = _write(tmp_path, text)
    kept = read_log(path)
    assert [r.message.timestamp for r in kept] == [5.0, 0.0, 6.0]
    assert kept.out_of_order["ODOM"] == 1
    dropped = read_log(path, out_of_order="drop")
    assert [r.message.timestamp for r in dropped] == [5.0, 6.0]
    with pytest.raises(CarmenFormatError, match=":2: ODOM ipc_timestamp goes backwards"):
        list(read_log(path, out_of_order="error"))


def test_missing_file_is_a_clear_error(tmp_path):
    with pytest.raises(FileNotFoundError, match="no such log file"):
        CarmenReader(tmp_path / "nope.log")


def test_empty_file_yields_nothing(tmp_path):
    reader = read_log(_write(tmp_path, ""))
    assert list(reader) == [] and reader.counts == Counter()


# -- gzip, streaming and round trips -----------------------------------------------------------


def test_gzip_logs_are_read_by_content(tmp_path):
    path = tmp_path / "log.clf.gz"
    with gzip.open(path, "wt") as stream:
        stream.write("ODOM 1 2 0 0 0 0 3.0 h 3.0\n")
    (record,) = list(read_log(path))
    assert record.message.x == 1.0


def test_reader_is_a_lazy_iterator(tmp_path):
    text = "ODOM 0 0 0 0 0 0 1 h 1\nODOM bad line\n"
    iterator = iter(read_log(_write(tmp_path, text)))
    assert next(iterator).line == 1  # the malformed line 2 is not read yet
    with pytest.raises(CarmenFormatError):
        next(iterator)


def _sample_messages(rng: np.random.Generator):
    scans = []
    for k in range(3):
        ranges = rng.uniform(0.1, 20.0, 180).astype(np.float32)
        ranges[[3, 7]] = [np.nan, np.inf]
        angle_min, increment = flaser_geometry(180)
        scans.append(LaserScan.create(10.0 + k, ranges, angle_min, increment, 0.0, 25.0))
    odometry = [Odometry.create(9.5 + k, *rng.normal(size=3), v=0.2, omega=-0.1) for k in range(3)]
    return scans, odometry


@pytest.mark.parametrize("name", ["round.log", "round.log.gz"])
def test_write_then_read_gives_the_same_messages(tmp_path, name):
    rng = np.random.default_rng(3)
    scans, odometry = _sample_messages(rng)
    path = tmp_path / name
    logged, odom_pose = Pose2D(1.0, -2.0, 0.3), Pose2D(0.1, 0.2, -3.1)
    robot_scan = LaserScan.create(
        20.0, rng.uniform(0.2, 10, 811), -2.356, 0.0058, 0.0, 25.0, rng.uniform(0, 1, 811)
    )
    imu = ImuSample.create(21.0, gyro_z=0.05, accel_x=0.1, accel_y=-0.2, yaw=1.2)
    with CarmenWriter(path, header_comments=["made by a test", "second line"]) as writer:
        for o, s in zip(odometry, scans, strict=True):
            writer.write_odometry(o)
            writer.write_laser(s, logged, odom_pose)
        writer.write_laser(robot_scan, logged, odom_pose, sensor="ROBOTLASER1")
        writer.write_laser(robot_scan, sensor="RAWLASER1")
        writer.write_imu(imu)
    records = list(read_log(path))
    assert [r.sensor for r in records] == ["ODOM", "FLASER"] * 3 + [
        "ROBOTLASER1",
        "RAWLASER1",
        "IMU",
    ]
    for original, record in zip(odometry, records[0:6:2], strict=True):
        assert record.message == original
    for original, record in zip(scans, records[1:6:2], strict=True):
        scan = record.message
        assert scan.timestamp == original.timestamp and scan.range_max == 25.0
        assert scan.angle_min == original.angle_min
        assert np.array_equal(scan.valid_mask(), original.valid_mask())
        valid = original.valid_mask()
        assert np.array_equal(scan.ranges[valid], original.ranges[valid])
        assert record.logged_pose == logged and record.odom_pose == odom_pose
    for record in records[6:8]:
        scan = record.message
        assert np.array_equal(scan.ranges, robot_scan.ranges)
        assert np.array_equal(scan.intensities, robot_scan.intensities)
        assert (scan.angle_min, scan.angle_increment) == (-2.356, 0.0058)
    assert records[6].logged_pose == logged and records[6].odom_pose == odom_pose
    read_imu = records[8].message
    assert read_imu.gyro_z == imu.gyro_z and read_imu.accel_x == imu.accel_x
    assert read_imu.yaw == pytest.approx(imu.yaw, abs=1e-12)


def test_writer_refuses_scans_that_flaser_cannot_describe(tmp_path):
    scan = LaserScan.create(1.0, np.ones(811), -2.356, 0.0058, 0.0, 25.0)
    with CarmenWriter(tmp_path / "x.log") as writer, pytest.raises(ValueError, match="ROBOTLASER1"):
        writer.write_laser(scan, Pose2D(), Pose2D())


def test_writer_records_range_max_so_no_returns_read_back(tmp_path):
    angle_min, increment = flaser_geometry(360)
    ranges = np.full(360, np.nan, dtype=np.float32)
    ranges[0] = 3.0
    scan = LaserScan.create(1.0, ranges, angle_min, increment, 0.0, 12.0)
    path = tmp_path / "nr.log"
    with CarmenWriter(path) as writer:
        writer.write_laser(scan, Pose2D(), Pose2D())
    text = path.read_text()
    assert "PARAM robot_front_laser_max 12.0" in text
    read = next(iter(read_log(path))).message
    assert read.range_max == 12.0 and read.valid_mask().sum() == 1


def test_log_trajectory_reads_logged_or_odometry_poses(tmp_path):
    text = _flaser([1.0] * 180, 1.0, pose=(1, 1, 0), odom=(2, 2, 0.1)) + _flaser(
        [1.0] * 180, 2.0, pose=(3, 3, 0), odom=(4, 4, 0.2)
    )
    path = _write(tmp_path, text)
    assert log_trajectory(path).tolist() == [[1, 1, 1, 0], [2, 3, 3, 0]]
    assert log_trajectory(path, "odom").tolist() == [[1, 2, 2, 0.1], [2, 4, 4, 0.2]]


# -- the shared datasets ------------------------------------------------------------------------

DATASETS = [
    # file, scans, beams, last beam (deg), range_max, ODOM lines
    ("intel/intel-910-rawodom.clf", 910, 180, 89.0, 81.83, 910),
    ("intel/intel-corrected.gfs.log", 910, 180, 89.0, 81.83, 14541),
    ("fr079/fr079-corrected.log", 4791, 360, 89.5, 80.99, 9725),
    ("aces/aces-corrected.log", 440, 180, 89.0, 50.0, 7814),
    ("mit-csail/csail-406-rawodom.clf", 406, 361, 90.0, 81.83, 406),
    ("mit-csail/csail-corrected.log", 406, 361, 90.0, 81.83, 2394),
]


@pytest.mark.parametrize(("name", "scans", "beams", "last_deg", "range_max", "odom"), DATASETS)
def test_every_shared_dataset_reads_correctly(
    datasets, name, scans, beams, last_deg, range_max, odom
):
    reader = read_log(datasets / name)
    n_beams, last_angles, maxima, no_return, max_valid = set(), set(), set(), 0, 0.0
    for record in reader:
        if record.kind != "laser":
            continue
        scan = record.message
        n_beams.add(scan.n_beams)
        last_angles.add(round(math.degrees(scan.angles()[-1]), 6))
        maxima.add(scan.range_max)
        valid = scan.valid_mask()
        no_return += int((~valid).sum())
        max_valid = max(max_valid, float(scan.ranges[valid].max()))
        assert scan.angle_min == pytest.approx(-math.pi / 2)
        assert record.logged_pose is not None and record.odom_pose is not None
    assert reader.counts["FLASER"] == scans and reader.counts["ODOM"] == odom
    assert n_beams == {beams} and last_angles == {last_deg} and maxima == {range_max}
    assert reader.skipped == 0
    assert no_return > 0  # every log has max readings, and none of them count as an obstacle
    assert max_valid < 50.0  # the largest real return (ACES: 49.91 m) stays below range_max


def test_one_beam_and_non_finite_readings_are_read_as_no_return(tmp_path):
    path = _write(tmp_path, _flaser([4.0], 1.0) + _flaser([1.0, float("nan"), float("inf")], 2.0))
    one, three = (record.message for record in read_log(path))
    assert one.n_beams == 1 and one.angle_min == pytest.approx(-math.pi / 2)
    assert one.valid_mask().tolist() == [True]
    assert three.valid_mask().tolist() == [True, False, False]


def test_header_comments_are_written_first_one_per_line(tmp_path):
    path = tmp_path / "h.log"
    with CarmenWriter(path, header_comments=["first", "second\nthird"]) as writer:
        writer.write_odometry(Odometry.create(1.0, 0.0, 0.0, 0.0))
    assert path.read_text().splitlines()[:3] == ["# first", "# second", "# third"]
    assert [r.sensor for r in read_log(path)] == ["ODOM"]


def test_a_later_range_param_applies_to_the_lines_after_it(tmp_path):
    angle_min, increment = flaser_geometry(180)
    path = tmp_path / "two.log"
    with CarmenWriter(path) as writer:
        for t, range_max in ((1.0, 10.0), (2.0, 20.0)):
            scan = LaserScan.create(t, np.full(180, 15.0), angle_min, increment, 0.0, range_max)
            writer.write_laser(scan, Pose2D(), Pose2D())
    first, second = (record.message for record in read_log(path))
    assert (first.range_max, second.range_max) == (10.0, 20.0)
    assert not first.valid_mask().any() and second.valid_mask().all()


# -- limits (gzip bombs) -------------------------------------------------------------------------


def test_a_gzip_bomb_without_newlines_is_refused_naming_the_line_in_bounded_memory(tmp_path):
    path = tmp_path / "bomb.log"
    with gzip.open(path, "wb") as out:
        out.write(b"FLASER 3 1 2 3 0 0 0 0 0 0 1.0 host 1.0\n")
        out.write(b"7" * (4 << 20))  # 4 MiB without a newline, from a few KB on disk
    limits = LogLimits(max_line_bytes=64 * 1024)
    for lenient in (False, True):
        with pytest.raises(CarmenFormatError, match=r"bomb.log:2: line longer than 65536 bytes"):
            list(read_log(path, lenient=lenient, range_max=10.0, limits=limits))


def test_a_log_inflating_past_max_bytes_is_refused(tmp_path):
    path = tmp_path / "comments.log.gz"
    with gzip.open(path, "wb") as out:
        out.write(b"# nothing\n" * 100_000)  # 1 MB of text
    with pytest.raises(LogTooLarge, match="inflates past 100000 bytes") as excinfo:
        list(read_log(path, range_max=10.0, limits=LogLimits(max_bytes=100_000)))
    assert excinfo.value.line == 10_001
    assert list(read_log(path, range_max=10.0)) == []  # no size limit by default
