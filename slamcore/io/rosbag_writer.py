"""ROS bags out: scans, odometry, IMU, poses, ``map`` -> ``odom`` and the map, with ``rosbags``.

The kind of bag follows the name: ``NAME.mcap`` is a single ROS 2 mcap file (what Foxglove,
``ros2 bag play`` and :class:`slamcore.io.rosbag.BagReader` open), ``NAME.db3`` a single ROS 2
SQLite file, ``NAME.bag`` a ROS 1 bag, and a name without a suffix a ROS 2 bag folder
(``metadata.yaml`` and an mcap file). Topics and frames follow REP 105:

======================  =================================  ==========================
topic                   type                               frame (child)
======================  =================================  ==========================
``/scan``               ``sensor_msgs/LaserScan``          ``laser``
``/odom``               ``nav_msgs/Odometry``              ``odom`` (``base_link``)
``/imu``                ``sensor_msgs/Imu``                ``base_link``
``/pose``               ``geometry_msgs/PoseStamped``      ``map``
``/tf``                 ``tf2_msgs/TFMessage``             ``map`` -> ``odom`` -> base
``/tf_static``          ``tf2_msgs/TFMessage``             ``base_link`` -> ``laser``
``/map``                ``nav_msgs/OccupancyGrid``         ``map``
======================  =================================  ==========================

Each message's header stamp is its time. Its bag (receive) time is the same, but made to
increase by at least 1 ns from one message to the next, so that readers get the messages in the
order they were written.
"""

from __future__ import annotations

import math
import shutil
import tempfile
from pathlib import Path

import numpy as np
from rosbags.rosbag1 import Writer as Ros1Writer
from rosbags.rosbag2 import StoragePlugin
from rosbags.rosbag2 import Writer as Ros2Writer
from rosbags.typesys import Stores, get_types_from_msg, get_typestore

from slamcore.io.rosbag import IMU, LASER_SCAN, ODOMETRY, TF_MESSAGE, BagTopics
from slamcore.types import ImuSample, LaserScan, Odometry, Pose2D

__all__ = ["BagWriter"]

POSE_STAMPED = "geometry_msgs/msg/PoseStamped"
OCCUPANCY_GRID = "nav_msgs/msg/OccupancyGrid"
_TF_MESSAGE_DEFINITION = "geometry_msgs/TransformStamped[] transforms"
_NOT_MEASURED = np.array([-1.0] + [0.0] * 8)  # sensor_msgs/Imu: covariance[0] = -1


def _nanoseconds(seconds: float) -> int:
    return int(round(seconds * 1e9))


class BagWriter:
    """Write a ROS bag (the kind follows the name, see the module notes); use it as a context.

    ``path`` must not exist. ``laser_frame``, ``odom_frame`` and ``map_frame`` name the frames;
    ``topics`` the scan, odometry and IMU topics and the base frame.
    """

    def __init__(
        self,
        path: str | Path,
        topics: BagTopics = BagTopics(),
        laser_frame: str = "laser",
        odom_frame: str = "odom",
        map_frame: str = "map",
    ) -> None:
        self.path = Path(path)
        if self.path.exists():
            raise FileExistsError(f"{self.path}: exists already; a bag is never overwritten")
        self.names = topics
        self.laser_frame, self.odom_frame, self.map_frame = laser_frame, odom_frame, map_frame
        suffix = self.path.suffix.lower()
        self._folder: Path | None = None  # where a single-file ROS 2 bag is written first
        if suffix == ".bag":
            self._ros1 = True
            self.store = get_typestore(Stores.ROS1_NOETIC)
            self.store.register(get_types_from_msg(_TF_MESSAGE_DEFINITION, TF_MESSAGE))
            self._writer = Ros1Writer(self.path)
        else:
            self._ros1 = False
            self.store = get_typestore(Stores.ROS2_HUMBLE)
            plugin = StoragePlugin.SQLITE3 if suffix == ".db3" else StoragePlugin.MCAP
            target = self.path
            if suffix in (".db3", ".mcap"):
                self._folder = Path(tempfile.mkdtemp(prefix=".bag-", dir=self.path.parent))
                target = self._folder / self.path.stem
            self._writer = Ros2Writer(
                target, version=Ros2Writer.VERSION_LATEST, storage_plugin=plugin
            )
        self._writer.open()
        self._connections: dict[str, object] = {}
        self._last_odom: Odometry | None = None
        self.messages_written = 0
        self._log_ns = -1

    def __enter__(self) -> BagWriter:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def close(self) -> None:
        """Finish the bag (for a single-file bag: move it out of its scratch folder)."""
        if self._writer is None:
            return
        self._writer.close()
        self._writer = None
        if self._folder is not None:
            stored = next((self._folder / self.path.stem).glob(f"*{self.path.suffix}"))
            stored.replace(self.path)
            shutil.rmtree(self._folder, ignore_errors=True)

    # -- messages ------------------------------------------------------------------------------

    def _write(self, topic: str, msgtype: str, timestamp: float, message) -> None:
        connection = self._connections.get(topic)
        if connection is None:
            connection = self._writer.add_connection(topic, msgtype, typestore=self.store)
            self._connections[topic] = connection
        if self._ros1:
            data = self.store.serialize_ros1(message, msgtype)
        else:
            data = self.store.serialize_cdr(message, msgtype)
        # Bag (receive) time never goes backwards and never ties, so that a reader gets the
        # messages in the order they were written, as a live session would have.
        self._log_ns = max(_nanoseconds(timestamp), self._log_ns + 1)
        self._writer.write(connection, self._log_ns, data)
        self.messages_written += 1

    def _type(self, name: str):
        return self.store.types[name]

    def _header(self, timestamp: float, frame: str):
        nanoseconds = _nanoseconds(timestamp)
        stamp = self._type("builtin_interfaces/msg/Time")(
            sec=nanoseconds // 1_000_000_000, nanosec=nanoseconds % 1_000_000_000
        )
        header = self._type("std_msgs/msg/Header")
        if self._ros1:
            return header(seq=self.messages_written, stamp=stamp, frame_id=frame)
        return header(stamp=stamp, frame_id=frame)

    def _vector(self, x: float = 0.0, y: float = 0.0, z: float = 0.0):
        return self._type("geometry_msgs/msg/Vector3")(x=float(x), y=float(y), z=float(z))

    def _quaternion(self, yaw: float):
        return self._type("geometry_msgs/msg/Quaternion")(
            x=0.0, y=0.0, z=math.sin(yaw / 2.0), w=math.cos(yaw / 2.0)
        )

    def _pose(self, pose: Pose2D):
        point = self._type("geometry_msgs/msg/Point")(x=float(pose.x), y=float(pose.y), z=0.0)
        return self._type("geometry_msgs/msg/Pose")(
            position=point, orientation=self._quaternion(pose.theta)
        )

    def _transform(self, timestamp: float, parent: str, child: str, pose: Pose2D):
        transform = self._type("geometry_msgs/msg/Transform")(
            translation=self._vector(pose.x, pose.y), rotation=self._quaternion(pose.theta)
        )
        stamped = self._type("geometry_msgs/msg/TransformStamped")
        return stamped(
            header=self._header(timestamp, parent), child_frame_id=child, transform=transform
        )

    def write_message(self, message: LaserScan | Odometry | ImuSample) -> None:
        """Write a scan, odometry or IMU message on its topic."""
        if isinstance(message, LaserScan):
            self.write_scan(message)
        elif isinstance(message, Odometry):
            self.write_odometry(message)
        elif isinstance(message, ImuSample):
            self.write_imu(message)
        else:
            raise TypeError(f"not a sensor message: {type(message).__name__}")

    def write_laser_mount(self, mount: Pose2D, timestamp: float) -> None:
        """``/tf_static`` base frame -> laser frame (the laser's pose on the base)."""
        stamped = self._transform(timestamp, self.names.base_frame, self.laser_frame, mount)
        message = self._type(TF_MESSAGE)(transforms=[stamped])
        self._write("/tf_static", TF_MESSAGE, timestamp, message)

    def write_scan(self, scan: LaserScan) -> None:
        """A ``sensor_msgs/LaserScan`` in the laser frame (no return stays NaN or +inf)."""
        ranges = np.ascontiguousarray(scan.ranges, dtype=np.float32)
        intensities = (
            np.empty(0, np.float32)
            if scan.intensities is None
            else np.ascontiguousarray(scan.intensities, dtype=np.float32)
        )
        message = self._type(LASER_SCAN)(
            header=self._header(scan.timestamp, self.laser_frame),
            angle_min=float(scan.angle_min),
            angle_max=float(scan.angle_min + scan.angle_increment * (scan.n_beams - 1)),
            angle_increment=float(scan.angle_increment),
            time_increment=0.0,
            scan_time=0.0,
            range_min=float(scan.range_min),
            range_max=float(scan.range_max),
            ranges=ranges,
            intensities=intensities,
        )
        self._write(self.names.scan, LASER_SCAN, scan.timestamp, message)

    def write_odometry(self, odom: Odometry) -> None:
        """A ``nav_msgs/Odometry`` of the base in the odometry frame (covariances zero; an
        odometry without speeds gets twist covariance[0] = -1, "not measured"), and its
        ``/tf`` odom -> base transform."""
        self._last_odom = odom
        covariance = np.zeros(36, dtype=np.float64)
        pose = self._type("geometry_msgs/msg/PoseWithCovariance")(
            pose=self._pose(odom.pose), covariance=covariance
        )
        twist = self._type("geometry_msgs/msg/Twist")(
            linear=self._vector(odom.v or 0.0), angular=self._vector(z=odom.omega or 0.0)
        )
        twist_covariance = covariance.copy()
        if odom.v is None or odom.omega is None:
            twist_covariance[0] = -1.0  # no wheel speeds: the sensor_msgs/Imu convention
        message = self._type(ODOMETRY)(
            header=self._header(odom.timestamp, self.odom_frame),
            child_frame_id=self.names.base_frame,
            pose=pose,
            twist=self._type("geometry_msgs/msg/TwistWithCovariance")(
                twist=twist, covariance=twist_covariance
            ),
        )
        self._write(self.names.odom, ODOMETRY, odom.timestamp, message)
        stamped = self._transform(odom.timestamp, self.odom_frame, self.names.base_frame, odom.pose)
        self._write("/tf", TF_MESSAGE, odom.timestamp, self._type(TF_MESSAGE)(transforms=[stamped]))

    def write_imu(self, imu: ImuSample) -> None:
        """A ``sensor_msgs/Imu`` in the base frame; what it lacks gets covariance[0] = -1."""
        zeros = np.zeros(9, dtype=np.float64)
        yaw = imu.yaw if imu.yaw is not None else 0.0
        has_accel = imu.accel_x is not None and imu.accel_y is not None
        message = self._type(IMU)(
            header=self._header(imu.timestamp, self.names.base_frame),
            orientation=self._quaternion(yaw),
            orientation_covariance=zeros.copy() if imu.yaw is not None else _NOT_MEASURED.copy(),
            angular_velocity=self._vector(z=imu.gyro_z),
            angular_velocity_covariance=zeros.copy(),
            linear_acceleration=self._vector(imu.accel_x or 0.0, imu.accel_y or 0.0),
            linear_acceleration_covariance=zeros.copy() if has_accel else _NOT_MEASURED.copy(),
        )
        self._write(self.names.imu, IMU, imu.timestamp, message)

    def write_pose(self, timestamp: float, pose: Pose2D, topic: str = "/pose") -> None:
        """A ``geometry_msgs/PoseStamped`` of the base in the map frame, and ``/tf``
        map -> odom from it and the latest odometry written (none before the first)."""
        message = self._type(POSE_STAMPED)(
            header=self._header(timestamp, self.map_frame), pose=self._pose(pose)
        )
        self._write(topic, POSE_STAMPED, timestamp, message)
        if self._last_odom is None:
            return
        map_to_odom = pose.compose(self._last_odom.pose.inverse())
        stamped = self._transform(timestamp, self.map_frame, self.odom_frame, map_to_odom)
        self._write("/tf", TF_MESSAGE, timestamp, self._type(TF_MESSAGE)(transforms=[stamped]))

    def write_map(
        self,
        timestamp: float,
        cells: np.ndarray,
        resolution: float,
        origin: tuple[float, float] | tuple[float, float, float],
        topic: str = "/map",
    ) -> None:
        """A ``nav_msgs/OccupancyGrid``: ``cells`` int8 (H, W), row 0 the lowest y, -1 unknown,
        0..100 occupancy (the ROS convention); ``resolution`` m per cell; ``origin`` the
        lower-left corner in the map frame (m), with the grid's yaw (rad) as a third value."""
        cells = np.asarray(cells, dtype=np.int8)
        if cells.ndim != 2:
            raise ValueError(f"cells must be (H, W), got shape {cells.shape}")
        info = self._type("nav_msgs/msg/MapMetaData")(
            map_load_time=self._header(timestamp, "").stamp,
            resolution=float(resolution),
            width=int(cells.shape[1]),
            height=int(cells.shape[0]),
            origin=self._pose(Pose2D(*(float(v) for v in origin))),
        )
        message = self._type(OCCUPANCY_GRID)(
            header=self._header(timestamp, self.map_frame),
            info=info,
            data=np.ascontiguousarray(cells).ravel(),
        )
        self._write(topic, OCCUPANCY_GRID, timestamp, message)
