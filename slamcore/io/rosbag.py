"""ROS bags in: scans, odometry, IMU and the laser mount, read with ``rosbags``.

A bag is a ROS 1 ``.bag``, a ROS 2 storage file (``.db3``, ``.mcap``) or a ROS 2 bag folder
(``metadata.yaml`` beside its storage files). The reader yields the same messages as the CARMEN
reader (:mod:`slamcore.types`), so the engine, ``slam replay`` and replay jobs take either.

Conventions (REP 103 and REP 105, as ``slam_toolbox`` and GMapping read a bag)
------------------------------------------------------------------------------
- Topics ``/scan`` (``sensor_msgs/LaserScan``), ``/odom`` (``nav_msgs/Odometry``) and ``/imu``
  (``sensor_msgs/Imu``) by default (:class:`BagTopics`). A bag without its scan topic is an
  error that lists the bag's topics with their types; odometry and IMU are optional.
- Message time is the header stamp; a zero stamp (a driver that never sets it) takes the bag's
  receive time. Messages come in the bag's receive order, as a live session gets them, and the
  engine aligns them by stamp as it does for live ingest. A stamp that goes backwards within one
  topic is dropped and counted in :attr:`BagReader.out_of_order`.
- The laser mount is the ``tf`` / ``tf_static`` transform from ``base_frame`` to the scans'
  ``header.frame_id``, chained through the tree, the first transform of each edge taken. A scan
  frame equal to the base frame needs no tf. A frame the tree does not hold is an error that
  lists the frames it has. A laser mounted upside down (its z axis pointing down, as on many
  delivery robots) is turned into the equivalent upright scan (beams reversed); a tilted one
  is an error, as it is not a 2-D scanner.
- Odometry: ``pose.pose`` (x, y, yaw of the quaternion) and ``twist.twist`` (``linear.x``,
  ``angular.z``) of the odometry frame; a twist covariance[0] of -1 means no speeds (None), as
  our writer marks odometry without them (CARMEN laser lines).
- IMU: ``angular_velocity.z``, ``linear_acceleration.x/y`` and the orientation's yaw; a
  covariance whose first element is -1 means "not measured" (the ``sensor_msgs/Imu``
  convention) and gives None. The IMU is taken as aligned with the base.
- ``LaserScan`` readings outside ``[range_min, range_max]`` are no return, as in ROS.
"""

from __future__ import annotations

import math
from collections import Counter
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

import numpy as np
from rosbags.highlevel import AnyReader, AnyReaderError
from rosbags.rosbag1 import ReaderError as Ros1ReaderError
from rosbags.rosbag2 import ReaderError as Ros2ReaderError
from rosbags.serde import SerdeError
from rosbags.typesys import Stores, get_typestore

from slamcore.io.bags import BAG_SUFFIXES, BagFormatError, BagTopics, is_bag
from slamcore.types import ImuSample, LaserScan, LaserSpec, Odometry, Pose2D, SensorDataError

__all__ = [
    "BAG_SUFFIXES",
    "BagFormatError",
    "BagReader",
    "BagTopics",
    "is_bag",
]

LASER_SCAN = "sensor_msgs/msg/LaserScan"
ODOMETRY = "nav_msgs/msg/Odometry"
IMU = "sensor_msgs/msg/Imu"
TF_MESSAGE = "tf2_msgs/msg/TFMessage"
TF_TOPICS = ("/tf_static", "/tf")  # static first: the mount is almost always there
_ROSBAGS_ERRORS = (AnyReaderError, Ros1ReaderError, Ros2ReaderError, SerdeError)
_UPRIGHT_COS = math.cos(math.radians(5.0))  # a laser's z axis within 5 deg of the base's


def _frame(name: str) -> str:
    return name.lstrip("/")  # ROS 1 frames may start with '/', ROS 2 frames never do


def _seconds(stamp, fallback_ns: int) -> float:
    if stamp.sec == 0 and stamp.nanosec == 0:
        return fallback_ns * 1e-9
    return stamp.sec + stamp.nanosec * 1e-9


def _yaw(q) -> float:
    return math.atan2(2.0 * (q.w * q.z + q.x * q.y), 1.0 - 2.0 * (q.y * q.y + q.z * q.z))


def _matrix(transform) -> np.ndarray:
    """4x4 homogeneous matrix of a ``geometry_msgs/Transform``."""
    q, t = transform.rotation, transform.translation
    w, x, y, z = q.w, q.x, q.y, q.z
    norm = math.sqrt(w * w + x * x + y * y + z * z) or 1.0
    w, x, y, z = w / norm, x / norm, y / norm, z / norm
    matrix = np.eye(4)
    matrix[:3, :3] = [
        [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
        [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
        [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
    ]
    matrix[:3, 3] = [t.x, t.y, t.z]
    return matrix


class BagReader:
    """Reader of one ROS bag; iterate it for ``(kind, message)`` with kind odom, imu or scan.

    Parameters
    ----------
    path
        A ``.bag``, ``.db3`` or ``.mcap`` file, or a ROS 2 bag folder.
    topics
        Topic names and the base frame (:class:`BagTopics`).

    Raises
    ------
    BagFormatError
        When the bag cannot be read or has no ``sensor_msgs/LaserScan`` on ``topics.scan``.

    Attributes: ``topics`` (topic -> ``(type, count)``), ``counts`` and ``out_of_order``
    (Counters per kind, after an iteration).
    """

    def __init__(self, path: str | Path, topics: BagTopics = BagTopics()) -> None:
        self.path = Path(path)
        if not self.path.exists():
            raise FileNotFoundError(f"{self.path}: no such bag")
        self.names = topics
        self.counts: Counter[str] = Counter()
        self.out_of_order: Counter[str] = Counter()
        with self._open() as reader:
            self.topics = {
                topic: (info.msgtype or "?", info.msgcount)
                for topic, info in sorted(reader.topics.items())
            }
        if self.topics.get(topics.scan, ("",))[0] != LASER_SCAN:
            raise BagFormatError(
                self.path, f"no {LASER_SCAN} on {topics.scan!r}; {self.describe_topics()}"
            )
        self._mount: tuple[Pose2D, bool] | None = None

    @contextmanager
    def _open(self) -> Iterator[AnyReader]:
        # ROS 1 bags carry their message definitions; old ROS 2 .db3 files may not.
        store = get_typestore(Stores.ROS2_HUMBLE)
        try:
            reader = AnyReader([self.path], default_typestore=store)
            reader.open()
        except (AnyReaderError, OSError, KeyError, ValueError) as exc:
            raise BagFormatError(self.path, f"not a readable ROS bag: {exc}") from None
        try:
            yield reader
        except _ROSBAGS_ERRORS as exc:  # a damaged chunk or message in the middle of the bag
            raise BagFormatError(self.path, f"unreadable: {exc}") from None
        finally:
            reader.close()

    def describe_topics(self) -> str:
        """The bag's topics with their types and message counts, for error messages."""
        if not self.topics:
            return "the bag has no topics"
        listed = ", ".join(f"{t} ({kind}, {n})" for t, (kind, n) in self.topics.items())
        return f"the bag has: {listed}"

    def _kinds(self) -> dict[str, tuple[str, str]]:
        """topic -> (kind, message type) for the topics that are present."""
        wanted = {
            self.names.scan: ("scan", LASER_SCAN),
            self.names.odom: ("odom", ODOMETRY),
            self.names.imu: ("imu", IMU),
        }
        return {
            topic: value
            for topic, value in wanted.items()
            if self.topics.get(topic, ("",))[0] == value[1]
        }

    def __iter__(self) -> Iterator[tuple[str, Odometry | ImuSample | LaserScan]]:
        upside_down = self.laser_mount_and_flip()[1]
        kinds = self._kinds()
        self.counts.clear()
        self.out_of_order.clear()
        last: dict[str, float] = {}
        with self._open() as reader:
            connections = [c for c in reader.connections if c.topic in kinds]
            for connection, log_ns, raw in reader.messages(connections=connections):
                kind = kinds[connection.topic][0]
                message = reader.deserialize(raw, connection.msgtype)
                try:
                    converted = self._convert(kind, message, log_ns, upside_down)
                except SensorDataError as exc:
                    raise BagFormatError(
                        self.path, f"{connection.topic} at {log_ns * 1e-9:.9f} s: {exc}"
                    ) from None
                if converted.timestamp < last.get(kind, -math.inf):
                    self.out_of_order[kind] += 1
                    continue
                last[kind] = converted.timestamp
                self.counts[kind] += 1
                yield kind, converted

    def _convert(self, kind: str, message, log_ns: int, upside_down: bool):
        stamp = _seconds(message.header.stamp, log_ns)
        if kind == "scan":
            return _scan(message, stamp, upside_down)
        if kind == "odom":
            pose, twist = message.pose.pose, message.twist.twist
            speeds = _measured(message.twist.covariance)
            return Odometry.create(
                stamp,
                pose.position.x,
                pose.position.y,
                _yaw(pose.orientation),
                twist.linear.x if speeds else None,
                twist.angular.z if speeds else None,
            )
        return _imu(message, stamp)

    # -- laser geometry ------------------------------------------------------------------------

    def scan_frame(self) -> str:
        """``header.frame_id`` of the first scan."""
        with self._open() as reader:
            connections = [c for c in reader.connections if c.topic == self.names.scan]
            for connection, _, raw in reader.messages(connections=connections):
                return _frame(reader.deserialize(raw, connection.msgtype).header.frame_id)
        raise BagFormatError(self.path, f"{self.names.scan!r} holds no messages")

    def laser_mount_and_flip(self) -> tuple[Pose2D, bool]:
        """The laser's pose in the base frame, and whether it is mounted upside down."""
        if self._mount is None:
            base, laser = _frame(self.names.base_frame), self.scan_frame()
            if base == laser:
                self._mount = (Pose2D(), False)
            else:
                self._mount = _planar_mount(self._transform(base, laser), self.path, laser)
        return self._mount

    def laser_spec(self) -> LaserSpec:
        """The laser of the bag: the first scan's geometry at its tf mount."""
        mount, _ = self.laser_mount_and_flip()
        for kind, message in self:
            if kind == "scan":
                return LaserSpec.from_scan(message, mount)
        raise BagFormatError(self.path, f"{self.names.scan!r} holds no messages")

    def frames(self) -> dict[str, str]:
        """child -> parent of every tf edge in the bag (the whole tree)."""
        return {child: parent for child, (parent, _) in self._tf_edges().items()}

    def _tf_edges(self, until: tuple[str, str] | None = None) -> dict[str, tuple[str, object]]:
        """child -> (parent, transform), the first of each edge; stops once ``until`` (base,
        laser) is connected."""
        edges: dict[str, tuple[str, object]] = {}
        with self._open() as reader:
            for topic in TF_TOPICS:
                connections = [
                    c for c in reader.connections if c.topic == topic and c.msgtype == TF_MESSAGE
                ]
                if not connections:  # rosbags reads every topic when given none
                    continue
                for connection, _, raw in reader.messages(connections=connections):
                    for stamped in reader.deserialize(raw, connection.msgtype).transforms:
                        child = _frame(stamped.child_frame_id)
                        edges.setdefault(
                            child, (_frame(stamped.header.frame_id), stamped.transform)
                        )
                    if until is not None and _chain(edges, *until) is not None:
                        return edges
        return edges

    def _transform(self, base: str, laser: str) -> np.ndarray:
        edges = self._tf_edges(until=(base, laser))
        matrix = _chain(edges, base, laser)
        if matrix is None:
            frames = sorted(set(edges) | {parent for parent, _ in edges.values()})
            have = ", ".join(frames) if frames else "none (no tf or tf_static messages)"
            missing = base if base not in frames else laser
            raise BagFormatError(
                self.path,
                f"no tf from {base!r} to the scan frame {laser!r}: frame {missing!r} is not in "
                f"the tf tree; the bag's frames: {have}",
            )
        return matrix


def _to_root(edges: dict[str, tuple[str, object]], frame: str) -> dict[str, np.ndarray]:
    """ancestor -> pose of ``frame`` in that ancestor, for ``frame`` and all its ancestors."""
    poses = {frame: np.eye(4)}
    current, matrix = frame, np.eye(4)
    while current in edges and len(poses) <= len(edges):
        parent, transform = edges[current]
        matrix = _matrix(transform) @ matrix
        current = parent
        poses.setdefault(current, matrix)
    return poses


def _chain(edges: dict[str, tuple[str, object]], base: str, laser: str) -> np.ndarray | None:
    """Pose of ``laser`` in ``base`` through the tf tree, or None when they are not connected."""
    from_laser = _to_root(edges, laser)
    from_base = _to_root(edges, base)
    common = next((frame for frame in from_laser if frame in from_base), None)
    if common is None:
        return None
    return np.linalg.inv(from_base[common]) @ from_laser[common]


def _planar_mount(matrix: np.ndarray, path: Path, laser: str) -> tuple[Pose2D, bool]:
    z_up = float(matrix[2, 2])  # the laser's z axis, seen along the base's z axis
    if abs(z_up) < _UPRIGHT_COS:
        tilt = math.degrees(math.acos(max(-1.0, min(1.0, abs(z_up)))))
        raise BagFormatError(
            path, f"the laser frame {laser!r} is tilted {tilt:.1f} deg: not a 2-D scanner mount"
        )
    yaw = math.atan2(matrix[1, 0], matrix[0, 0])
    return Pose2D(float(matrix[0, 3]), float(matrix[1, 3]), yaw), z_up < 0.0


def _scan(message, stamp: float, upside_down: bool) -> LaserScan:
    ranges = np.asarray(message.ranges, dtype=np.float32)
    intensities = np.asarray(message.intensities, dtype=np.float32)
    angle_min, increment = float(message.angle_min), float(message.angle_increment)
    if upside_down:  # beam angle a points at -a in the base frame: reverse the sweep
        ranges = ranges[::-1]
        intensities = intensities[::-1]
        angle_min = -(angle_min + increment * (ranges.size - 1))
    return LaserScan.create(
        stamp,
        ranges,
        angle_min,
        increment,
        float(message.range_min),
        float(message.range_max),
        intensities if intensities.size == ranges.size else None,
    )


def _measured(covariance) -> bool:
    """False when a covariance says "not measured" (first element -1, ``sensor_msgs/Imu``)."""
    return len(covariance) == 0 or covariance[0] != -1.0


def _imu(message, stamp: float) -> ImuSample:
    accel = message.linear_acceleration
    has_accel = _measured(message.linear_acceleration_covariance) and math.isfinite(accel.x)
    q = message.orientation
    has_yaw = _measured(message.orientation_covariance) and any((q.w, q.x, q.y, q.z))
    return ImuSample.create(
        stamp,
        message.angular_velocity.z,
        accel.x if has_accel else None,
        accel.y if has_accel else None,
        _yaw(q) if has_yaw else None,
    )
