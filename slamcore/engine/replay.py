"""Replay a log through a :class:`SlamEngine` (used by ``slam replay``, replay jobs, benchmarks).

A log is a CARMEN log or a ROS bag (:func:`slamcore.io.rosbag.is_bag` tells them apart by name:
``.bag``, ``.db3``, ``.mcap`` or a ROS 2 bag folder). Only odometry is used as motion input: ODOM
lines and the ``odom_x odom_y odom_theta`` fields of laser lines, or a bag's odometry topic. The
``x y theta`` of a FLASER line (the pose the logging program believed, in the shared logs
GMapping's corrected pose) is never read.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from slamcore._memory import release_code_pages
from slamcore.engine.protocol import Engine, feed
from slamcore.io.bags import BagTopics, is_bag
from slamcore.io.carmen import LogLimits, read_log
from slamcore.types import LaserScan, LaserSpec, Odometry, Pose2D, PoseEstimate

__all__ = ["ReplayStats", "replay_log", "log_records", "laser_spec_from_log"]

# Scans after which a replay hands LLVM's code pages back (slamcore._memory): numba loads most
# kernels a log needs at its first scans; a later call into LLVM faults some pages back in.
# One release costs about a millisecond (it reads /proc/self/maps).
_RELEASE_AT = (1, 10)
_RELEASE_EVERY = 100


@dataclass
class ReplayStats:
    """What a replay measured: per-scan processing times (s) and counts."""

    scans: int = 0
    updates: int = 0
    skipped_odometry: int = 0
    wall_s: float = 0.0
    update_times: list[float] = field(default_factory=list)  # wall, s
    tracking_times: list[float] = field(default_factory=list)
    update_cpu_times: list[float] = field(default_factory=list)  # process CPU time, s
    tracking_cpu_times: list[float] = field(default_factory=list)
    first_scan_time: float | None = None
    last_scan_time: float | None = None

    @property
    def log_duration_s(self) -> float:
        if self.first_scan_time is None or self.last_scan_time is None:
            return 0.0
        return self.last_scan_time - self.first_scan_time

    def percentile_ms(self, which: str, q: float, cpu: bool = False) -> float:
        """Percentile ``q`` of the ``"update"`` or ``"tracking"`` times, ms (wall or CPU)."""
        if cpu:
            values = self.update_cpu_times if which == "update" else self.tracking_cpu_times
        else:
            values = self.update_times if which == "update" else self.tracking_times
        return float(np.percentile(values, q) * 1e3) if values else float("nan")


def log_records(
    path: str | Path,
    lenient: bool = False,
    limits: LogLimits = LogLimits(),
    topics: BagTopics = BagTopics(),
) -> Iterator[tuple[str, object]]:
    """``(kind, message)`` pairs of a log in file order: odometry, imu, scan.

    A ROS bag gives its odometry, IMU and scan topics (``topics``) in receive order
    (:class:`slamcore.io.rosbag.BagReader`); ``lenient`` and ``limits`` apply to CARMEN logs.

    When the laser lines carry odometry (FLASER ``odom_*``), that is the odometry used, one
    reading at each scan's timestamp, and ODOM lines are dropped: in the shared logs they are
    sparse and their stamps are rounded or zero. Otherwise ODOM lines are the odometry.
    ``lenient`` skips malformed lines (counted by the reader) instead of raising; ``limits``
    bound the decompressed size and the line length (:class:`slamcore.io.carmen.LogLimits`).
    """
    if is_bag(path):
        from slamcore.io.rosbag import BagReader  # rosbags costs 8 MB of RSS: only for bags

        yield from BagReader(path, topics)
        return
    pending: list[tuple[str, object]] = []
    laser_odometry: bool | None = None  # unknown until the first laser line
    for rec in read_log(path, lenient=lenient, out_of_order="drop", limits=limits):
        if rec.kind == "laser":
            if laser_odometry is None:
                laser_odometry = rec.odom_pose is not None
                yield from (item for item in pending if not laser_odometry or item[0] != "odom")
                pending.clear()
            if rec.odom_pose is not None:
                pose = rec.odom_pose
                yield "odom", Odometry.create(rec.message.timestamp, pose.x, pose.y, pose.theta)
            yield "scan", rec.message
        elif rec.kind in ("odom", "imu"):
            if laser_odometry is None:
                pending.append((rec.kind, rec.message))
            elif rec.kind == "imu" or not laser_odometry:
                yield rec.kind, rec.message
    yield from pending


def laser_spec_from_log(
    path: str | Path,
    lenient: bool = False,
    limits: LogLimits = LogLimits(),
    topics: BagTopics = BagTopics(),
) -> LaserSpec | None:
    """The laser of a log: the first scan's geometry, mounted per ``robot_frontlaser_offset``.

    CARMEN records the front laser's forward offset from the base (m) as the PARAM
    ``robot_frontlaser_offset``; without it the laser sits at the base origin. A ROS bag's laser
    is mounted where tf puts the scans' frame in ``topics.base_frame``. None when the log has
    no scans.
    """
    if is_bag(path):
        from slamcore.io.rosbag import BagReader  # rosbags costs 8 MB of RSS: only for bags

        return BagReader(path, topics).laser_spec()
    reader = read_log(path, lenient=lenient, out_of_order="drop", limits=limits)
    for rec in reader:
        if rec.kind != "laser":
            continue
        scan = rec.message
        try:
            offset = float(reader.params.get("robot_frontlaser_offset", 0.0))
        except ValueError:
            offset = 0.0
        return LaserSpec.from_scan(scan, Pose2D(offset, 0.0, 0.0))
    return None


def replay_log(
    engine: Engine,
    path: str | Path,
    on_scan: Callable[[LaserScan, PoseEstimate], None] | None = None,
    max_scans: int | None = None,
    topics: BagTopics = BagTopics(),
    on_message: Callable[[object], None] | None = None,
    release_code: bool = True,
) -> ReplayStats:
    """Feed the log at ``path`` to ``engine``; odometry that goes backwards is skipped.

    ``topics`` names a ROS bag's topics; ``on_message`` sees every message fed, before it is
    fed (``slam replay --bag-out`` copies them into its bag). ``release_code`` drops LLVM's
    resident code pages after scans 1, 10 and every 100th, once numba has loaded the kernels
    (:func:`slamcore._memory.release_code_pages`; about 50 MiB of peak RSS).
    """
    stats = ReplayStats()
    last_odom_time = -np.inf
    started = time.perf_counter()
    for kind, message in log_records(path, topics=topics):
        if kind == "odom":
            if message.timestamp < last_odom_time:
                stats.skipped_odometry += 1
                continue
            last_odom_time = message.timestamp
        if on_message is not None:
            on_message(message)
        cpu_started = time.process_time()
        estimate = feed(engine, message)
        if estimate is not None:  # a scan
            cpu = time.process_time() - cpu_started
            stats.scans += 1
            if stats.first_scan_time is None:
                stats.first_scan_time = message.timestamp
            stats.last_scan_time = message.timestamp
            if estimate.updated:
                stats.updates += 1
                stats.update_times.append(estimate.elapsed_s)
                stats.update_cpu_times.append(cpu)
            else:
                stats.tracking_times.append(estimate.elapsed_s)
                stats.tracking_cpu_times.append(cpu)
            if release_code and (stats.scans in _RELEASE_AT or stats.scans % _RELEASE_EVERY == 0):
                release_code_pages()
            if on_scan is not None:
                on_scan(message, estimate)
            if max_scans is not None and stats.scans >= max_scans:
                break
    stats.wall_s = time.perf_counter() - started
    return stats
