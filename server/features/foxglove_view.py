"""The Foxglove live view: every live session's map, scan, pose, particles and frames.

With ``SLAM_FOXGLOVE_PORT`` set, the server runs a Foxglove WebSocket server (foxglove-sdk,
subprotocol ``foxglove.websocket.v1``) on 127.0.0.1 at that port. A background thread polls the
session manager at ``UPDATE_HZ`` and logs, per session, on topics prefixed ``/<session id>``:

- ``/<id>/map``: ``foxglove.Grid`` of ROS int8 cells (field ``occupancy``, -1 unknown,
  0..100 percent; row 0 = lowest y, as ``nav_msgs/OccupancyGrid``), only when the map changed,
  at most ``MAP_HZ`` and at most ``MAP_BYTES_PER_S`` on average (a 400 kB map: every 8 s);
- ``/<id>/scan``: ``foxglove.LaserScan`` of the newest processed scan, in frame ``<id>/laser``,
  at most ``SCAN_HZ``;
- ``/<id>/pose``: ``foxglove.PoseInFrame``, the estimate in frame ``<id>/map``;
- ``/<id>/particles``: ``foxglove.PosesInFrame``, up to ``stream_max_particles`` particles;
- ``/<id>/tf``: ``foxglove.FrameTransforms`` ``map -> odom -> base_link -> laser`` (frames prefixed
  ``<id>/``). The engine estimates the base in the map directly, so ``map -> odom`` is the
  identity and ``odom -> base_link`` carries the estimate; ``base_link -> laser`` is the mount.

The thread reads only published snapshots (immutable) and the session's newest scan, so it never
waits on a session's worker and never blocks ingest. foxglove-sdk 0.30.3 cannot check tokens on
its WebSocket server: with tokens set the server refuses to start the view
(:meth:`server.settings.Settings.check_safe_to_bind`).
"""

from __future__ import annotations

import logging
import math
import threading
import time
from dataclasses import dataclass, field
from typing import Any

import foxglove
import numpy as np
from foxglove.channels import (
    FrameTransformsChannel,
    GridChannel,
    LaserScanChannel,
    PoseInFrameChannel,
    PosesInFrameChannel,
)
from foxglove.messages import (
    FrameTransform,
    FrameTransforms,
    Grid,
    LaserScan,
    PackedElementField,
    PackedElementFieldNumericType,
    Pose,
    PoseInFrame,
    PosesInFrame,
    Quaternion,
    Timestamp,
    Vector2,
    Vector3,
)

from server.sessions.manager import SessionManager
from server.sessions.session import Session

log = logging.getLogger(__name__)

UPDATE_HZ = 10.0
MAP_HZ = 1.0  # Grid messages per second per session at most (a map is the bulk of the bytes)
MAP_BYTES_PER_S = 48 * 1024  # and big maps less often, so a viewer stays under ~100 KiB/s
SCAN_HZ = 5.0  # LaserScan messages per second per session at most
SERVER_NAME = "wardslam"


def _stamp(seconds: float) -> Timestamp:
    seconds = max(0.0, float(seconds))
    whole = math.floor(seconds)
    return Timestamp(sec=int(whole), nsec=min(999_999_999, int((seconds - whole) * 1e9)))


def _yaw(theta: float) -> Quaternion:
    return Quaternion(x=0.0, y=0.0, z=math.sin(theta / 2.0), w=math.cos(theta / 2.0))


def _pose(x: float, y: float, theta: float) -> Pose:
    return Pose(position=Vector3(x=float(x), y=float(y), z=0.0), orientation=_yaw(float(theta)))


def grid_message(snapshot, frame_id: str) -> Grid:
    """``foxglove.Grid`` of a :class:`MapSnapshot` (ROS int8 cells, row 0 = lowest y)."""
    cells = np.ascontiguousarray(snapshot.cells, dtype=np.int8)
    return Grid(
        timestamp=_stamp(time.time()),
        frame_id=frame_id,
        pose=_pose(snapshot.origin[0], snapshot.origin[1], 0.0),
        column_count=snapshot.width,
        cell_size=Vector2(x=float(snapshot.resolution), y=float(snapshot.resolution)),
        row_stride=snapshot.width,
        cell_stride=1,
        fields=[
            PackedElementField(name="occupancy", offset=0, type=PackedElementFieldNumericType.Int8)
        ],
        data=cells.tobytes(),
    )


def scan_message(scan, frame_id: str) -> LaserScan:
    """``foxglove.LaserScan`` of a slamcore scan (no return = inf, as ``sensor_msgs``)."""
    ranges = np.asarray(scan.ranges, dtype=np.float64)
    end_angle = scan.angle_min + (ranges.size - 1) * scan.angle_increment
    return LaserScan(
        timestamp=_stamp(scan.timestamp),
        frame_id=frame_id,
        pose=_pose(0.0, 0.0, 0.0),
        start_angle=float(scan.angle_min),
        end_angle=float(end_angle),
        ranges=ranges.tolist(),
    )


@dataclass
class _Channels:
    """One session's channels and what was last logged on them."""

    grid: Any
    scan: Any
    pose: Any
    particles: Any
    tf: Any
    map_seq: int = -1
    map_due_at: float = 0.0
    scan_id: int = 0
    scan_due_at: float = 0.0
    pose_seq: int = -1
    scene_seq: int = -1
    counts: dict[str, int] = field(default_factory=dict)

    def close(self) -> None:
        for channel in (self.grid, self.scan, self.pose, self.particles, self.tf):
            channel.close()


class FoxgloveView:
    """A Foxglove WebSocket server that mirrors every live session of a ``SessionManager``.

    Parameters
    ----------
    manager : the sessions to publish.
    host, port : where the Foxglove server listens (port 0 = any free port; see :attr:`port`).
    max_particles : particles per ``PosesInFrame`` message at most.
    """

    def __init__(
        self, manager: SessionManager, host: str, port: int, max_particles: int = 300
    ) -> None:
        self.manager = manager
        self.host = host
        self.requested_port = port
        self.max_particles = max_particles
        self.context = foxglove.Context()
        self.server: Any = None
        self._channels: dict[str, _Channels] = {}
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self.errors = 0

    def start(self) -> None:
        """Start the Foxglove server and the publishing thread."""
        self.server = foxglove.start_server(
            name=SERVER_NAME, host=self.host, port=self.requested_port, context=self.context
        )
        self._stop.clear()
        self._thread = threading.Thread(target=self._run, name="foxglove-view", daemon=True)
        self._thread.start()
        log.info("Foxglove view at %s", self.url)

    def stop(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=5.0)
            self._thread = None
        for channels in self._channels.values():
            channels.close()
        self._channels.clear()
        if self.server is not None:
            self.server.stop()
            self.server = None

    @property
    def port(self) -> int:
        return int(self.server.port) if self.server is not None else self.requested_port

    @property
    def url(self) -> str:
        return f"ws://{self.host}:{self.port}"

    def _run(self) -> None:
        period = 1.0 / UPDATE_HZ
        while not self._stop.is_set():
            try:
                self.update_once()
            except Exception:  # a bad snapshot must never kill the view
                self.errors += 1
                log.exception("Foxglove view update failed")
            self._stop.wait(period)

    def update_once(self) -> None:
        """Log what is new for every live session; close the channels of ended ones."""
        sessions = {s.id: s for s in self.manager.list_sessions() if s.status != "stopped"}
        for gone in set(self._channels) - set(sessions):
            self._channels.pop(gone).close()
        for session_id, session in sessions.items():
            channels = self._channels.get(session_id)
            if channels is None:
                channels = self._open(session_id)
                self._channels[session_id] = channels
            self._publish(session, channels)

    def _open(self, session_id: str) -> _Channels:
        prefix, context = f"/{session_id}", self.context
        return _Channels(
            grid=GridChannel(f"{prefix}/map", context=context),
            scan=LaserScanChannel(f"{prefix}/scan", context=context),
            pose=PoseInFrameChannel(f"{prefix}/pose", context=context),
            particles=PosesInFrameChannel(f"{prefix}/particles", context=context),
            tf=FrameTransformsChannel(f"{prefix}/tf", context=context),
        )

    def _publish(self, session: Session, channels: _Channels) -> None:
        frame = f"{session.id}/"
        # Reading the snapshots marks the session as watched, so its worker keeps taking them.
        snapshot, scene = session.map_snapshot(), session.scene()
        now = time.monotonic()
        if snapshot is not None and snapshot.seq != channels.map_seq and now >= channels.map_due_at:
            channels.grid.log(grid_message(snapshot, frame + "map"))
            channels.map_seq = snapshot.seq
            channels.map_due_at = now + max(1.0 / MAP_HZ, snapshot.cells.size / MAP_BYTES_PER_S)
        scan = session.last_scan
        if scan is not None and id(scan) != channels.scan_id and now >= channels.scan_due_at:
            channels.scan.log(scan_message(scan, frame + "laser"))
            channels.scan_id, channels.scan_due_at = id(scan), now + 1.0 / SCAN_HZ
        estimate = session.pose_dict() if session.pose_seq != channels.pose_seq else None
        if estimate is not None:
            channels.pose_seq = session.pose_seq
            stamp = _stamp(estimate["timestamp"] or 0.0)
            base = (estimate["x"], estimate["y"], estimate["theta"])
            pose = _pose(*base)
            channels.pose.log(PoseInFrame(timestamp=stamp, frame_id=frame + "map", pose=pose))
            channels.tf.log(self._transforms(session, frame, stamp, base))
        if scene is not None and scene.seq != channels.scene_seq:
            channels.scene_seq = scene.seq
            poses = scene.particle_poses[: self.max_particles]
            channels.particles.log(
                PosesInFrame(
                    timestamp=_stamp(time.time()),
                    frame_id=frame + "map",
                    poses=[_pose(x, y, theta) for x, y, theta in poses.tolist()],
                )
            )

    @staticmethod
    def _transforms(
        session: Session, frame: str, stamp: Timestamp, base: tuple[float, float, float]
    ) -> FrameTransforms:
        mount = session.laser.mount if session.laser is not None else None
        laser = (mount.x, mount.y, mount.theta) if mount is not None else (0.0, 0.0, 0.0)
        links = [("map", "odom", (0.0, 0.0, 0.0)), ("odom", "base_link", base)]
        links.append(("base_link", "laser", laser))
        return FrameTransforms(
            transforms=[
                FrameTransform(
                    timestamp=stamp,
                    parent_frame_id=frame + parent,
                    child_frame_id=frame + child,
                    translation=Vector3(x=float(x), y=float(y), z=0.0),
                    rotation=_yaw(float(theta)),
                )
                for parent, child, (x, y, theta) in links
            ]
        )
