"""CARMEN log writer: ODOM, FLASER/RLASER, ROBOTLASER1, RAWLASER and IMU lines.

It writes what :class:`slamcore.io.carmen.CarmenReader` reads back to the same messages (see
the conventions there).
"""

from __future__ import annotations

import gzip
import math
from pathlib import Path
from typing import IO

import numpy as np

from slamcore.io.carmen_format import LASER_SENSORS, OLD_STYLE_LASERS, RAW_LASERS, flaser_geometry
from slamcore.types import ImuSample, LaserScan, Odometry, Pose2D

__all__ = ["CarmenWriter"]


def _fmt(value: float) -> str:
    """Shortest text that reads back as the same float64."""
    return repr(float(value))


class CarmenWriter:
    """Write a CARMEN log, plain or gzip (when the name ends with ``.gz``).

    Numbers are written with the shortest text that reads back exactly (ranges as float32).
    FLASER/RLASER lines hold only 180-degree scans in the CARMEN geometry (see
    :func:`flaser_geometry`); other scans need ``sensor="ROBOTLASER1"`` or ``"RAWLASER1"``.
    Before the first FLASER/RLASER line, and whenever its range changes, a
    ``PARAM robot_front_laser_max`` (``robot_rear_laser_max``) line records ``range_max``, so
    that no-return readings (written as ``range_max``) read back as no return.
    """

    def __init__(
        self, path: str | Path, header_comments: list[str] | None = None, host: str = "slamcore"
    ) -> None:
        self.path = Path(path)
        if any(c.isspace() for c in host) or not host:
            raise ValueError(f"host must be one word, got {host!r}")
        self.host = host
        if self.path.name.endswith(".gz"):
            self._stream: IO[str] = gzip.open(self.path, "wt", encoding="utf-8")
        else:
            self._stream = self.path.open("w", encoding="utf-8")
        self._range_written: dict[str, float] = {}
        self.lines_written = 0
        for comment in header_comments or []:
            for part in str(comment).splitlines() or [""]:
                self.write_comment(part)

    def __enter__(self) -> CarmenWriter:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def close(self) -> None:
        if not self._stream.closed:
            self._stream.close()

    def _line(self, text: str) -> None:
        self._stream.write(text + "\n")
        self.lines_written += 1

    def _tail(self, timestamp: float) -> str:
        stamp = _fmt(timestamp)
        return f"{stamp} {self.host} {stamp}"

    def write_comment(self, text: str) -> None:
        """Write ``# text``."""
        self._line(f"# {text}".rstrip())

    def write_raw(self, line: str) -> None:
        """Write one line as it is (used to copy lines from another log)."""
        self._line(line.rstrip("\r\n"))

    def write_param(self, name: str, value: object, timestamp: float = 0.0) -> None:
        """Write ``PARAM name value host timestamp``."""
        self._line(f"PARAM {name} {value} {self.host} {_fmt(timestamp)}")

    def write_odometry(self, odom: Odometry) -> None:
        tv = 0.0 if odom.v is None else odom.v
        rv = 0.0 if odom.omega is None else odom.omega
        self._line(
            f"ODOM {_fmt(odom.x)} {_fmt(odom.y)} {_fmt(odom.theta)} {_fmt(tv)} {_fmt(rv)} 0 "
            + self._tail(odom.timestamp)
        )

    def write_laser(
        self,
        scan: LaserScan,
        logged_pose: Pose2D | None = None,
        odom_pose: Pose2D | None = None,
        sensor: str = "FLASER",
    ) -> None:
        """Write a scan as ``sensor`` (FLASER, RLASER, ROBOTLASER1 or RAWLASER1..4).

        A missing ``logged_pose`` is written as ``odom_pose`` and vice versa (zero if both are
        missing). Non-finite ranges are written as ``range_max`` for FLASER/RLASER, as ``nan``
        or ``inf`` otherwise.
        """
        logged = logged_pose or odom_pose or Pose2D()
        odom = odom_pose or logged_pose or Pose2D()
        if sensor in OLD_STYLE_LASERS:
            self._write_flaser(scan, logged, odom, sensor)
        elif sensor == "ROBOTLASER1" or sensor in RAW_LASERS:
            self._write_configured(scan, logged, odom, sensor)
        else:
            raise ValueError(f"unknown laser message type {sensor!r}; use one of {LASER_SENSORS}")

    def _write_flaser(self, scan: LaserScan, logged: Pose2D, odom: Pose2D, sensor: str) -> None:
        angle_min, increment = flaser_geometry(scan.n_beams)
        if not (
            math.isclose(scan.angle_min, angle_min, abs_tol=1e-6)
            and math.isclose(scan.angle_increment, increment, abs_tol=1e-9)
        ):
            raise ValueError(
                f"{sensor} lines hold only {scan.n_beams}-beam scans from -90 deg at "
                f"{math.degrees(increment):.4g} deg; this scan starts at "
                f"{math.degrees(scan.angle_min):.4g} deg with "
                f"{math.degrees(scan.angle_increment):.4g} deg steps: write it as ROBOTLASER1"
            )
        if scan.range_min != 0.0:
            raise ValueError(f"{sensor} lines have no range_min; got {scan.range_min}")
        param = "robot_front_laser_max" if sensor == "FLASER" else "robot_rear_laser_max"
        if self._range_written.get(sensor) != scan.range_max:
            self.write_param(param, _fmt(scan.range_max), scan.timestamp)
            self._range_written[sensor] = scan.range_max
        ranges = np.where(np.isfinite(scan.ranges), scan.ranges, np.float32(scan.range_max))
        self._line(
            f"{sensor} {scan.n_beams} {_ranges_text(ranges)} {_pose_text(logged)} "
            f"{_pose_text(odom)} {self._tail(scan.timestamp)}"
        )

    def _write_configured(self, scan: LaserScan, logged: Pose2D, odom: Pose2D, sensor: str) -> None:
        if scan.range_min != 0.0:
            raise ValueError(f"{sensor} lines have no range_min; got {scan.range_min}")
        fov = scan.angle_increment * (scan.n_beams - 1)
        remissions = scan.intensities if scan.intensities is not None else np.empty(0, np.float32)
        head = (
            f"{sensor} 0 {_fmt(scan.angle_min)} {_fmt(fov)} {_fmt(scan.angle_increment)} "
            f"{_fmt(scan.range_max)} 0.01 0 {scan.n_beams} {_ranges_text(scan.ranges)} "
            f"{remissions.size}"
        )
        if remissions.size:
            head += " " + _ranges_text(remissions)
        if sensor == "ROBOTLASER1":
            head += f" {_pose_text(logged)} {_pose_text(odom)} 0 0 0 0 0"
        self._line(f"{head} {self._tail(scan.timestamp)}")

    def write_imu(
        self,
        imu: ImuSample,
        orientation_quaternion: tuple[float, float, float, float] | None = None,
    ) -> None:
        """Write an IMU line. ``orientation_quaternion`` is ``(w, x, y, z)`` (q0 = w).

        Without it the quaternion is built from ``imu.yaw``, or written as zeros when there is
        no yaw. Missing accelerations are written as ``nan``; the fields an :class:`ImuSample`
        does not hold (``az``, magnetometer, gyro x/y) as 0.
        """
        if orientation_quaternion is None:
            if imu.yaw is None:
                orientation_quaternion = (0.0, 0.0, 0.0, 0.0)
            else:
                half = imu.yaw / 2.0
                orientation_quaternion = (math.cos(half), 0.0, 0.0, math.sin(half))
        if len(orientation_quaternion) != 4:
            raise ValueError("orientation_quaternion must have 4 values (w, x, y, z)")
        ax = math.nan if imu.accel_x is None else imu.accel_x
        ay = math.nan if imu.accel_y is None else imu.accel_y
        quaternion = " ".join(_fmt(q) for q in orientation_quaternion)
        self._line(
            f"IMU {_fmt(ax)} {_fmt(ay)} 0 {quaternion} 0 0 0 0 0 {_fmt(imu.gyro_z)} "
            + self._tail(imu.timestamp)
        )


def _pose_text(pose: Pose2D) -> str:
    return f"{_fmt(pose.x)} {_fmt(pose.y)} {_fmt(pose.theta)}"


def _ranges_text(values: np.ndarray) -> str:
    return " ".join(str(v) for v in np.asarray(values, dtype=np.float32))
