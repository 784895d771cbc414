"""The demo robot: a simulated hospital robot that talks to the server like a real one.

It drives ``slamcore.sim``'s ``hospital`` world in real time and sends odometry, IMU and scans
through the public ingest WebSocket, reading a pose back for every scan. When the route ends it
drives it again; odometry and time continue from where they were (the world is the same), so the
session and its map keep growing instead of starting over.
"""

from __future__ import annotations

import json
import logging
import threading
import time
from typing import Any

import httpx
import numpy as np

from server.engine_io import laser_to_dict
from slamcore.types import ImuSample, LaserScan, Odometry, Pose2D

log = logging.getLogger("slam.demo")

ROBOT_ID = "demo-robot"
RESTART_GAP_S = 0.1
RECONNECT_S = 2.0


def message_json(kind: str, message: Any) -> dict[str, Any]:
    """The ingest WebSocket message for a sensor message (what a robot client sends).

    No-return ranges (NaN, inf) go out as JSON ``NaN``/``Infinity`` literals, which the server
    reads as "no return", like ``null``.
    """
    if kind == "odom":
        fields = ("timestamp", "x", "y", "theta", "v", "omega")
        return {"type": "odometry", **{name: getattr(message, name) for name in fields}}
    if kind == "imu":
        fields = ("timestamp", "gyro_z", "accel_x", "accel_y", "yaw")
        return {"type": "imu", **{name: getattr(message, name) for name in fields}}
    ranges = np.round(message.ranges.astype(np.float64), 4).tolist()
    return {"type": "scan", "timestamp": message.timestamp, "ranges": ranges}


class _Stitch:
    """Continues time and the odometry frame across restarts of the simulated route."""

    def __init__(self) -> None:
        self.time_offset = 0.0
        self.odom_transform = Pose2D()
        self.last_time: float | None = None
        self.last_odom: Pose2D | None = None
        self.last_true: Pose2D | None = None

    def restart(self, first_time: float, first_odom: Pose2D, first_true: Pose2D) -> None:
        if self.last_time is None:
            return
        self.time_offset = self.last_time + RESTART_GAP_S - first_time
        # odom' = last_odom (+) (true motion from the old end to the new start) (+) first_odom^-1
        bridge = self.last_true.between(first_true)
        self.odom_transform = self.last_odom.compose(bridge).compose(first_odom.inverse())

    def apply(self, kind: str, message: Any, true_pose: Pose2D) -> Any:
        t = message.timestamp + self.time_offset
        self.last_time = t
        self.last_true = true_pose
        if kind == "odom":
            pose = self.odom_transform.compose(message.pose)
            self.last_odom = pose
            return Odometry(t, pose.x, pose.y, pose.theta, message.v, message.omega)
        if kind == "imu":
            yaw = message.yaw
            if yaw is not None:
                yaw = Pose2D(0, 0, yaw + self.odom_transform.theta).theta
            return ImuSample(t, message.gyro_z, message.accel_x, message.accel_y, yaw)
        return LaserScan(t, message.angle_min, message.angle_increment, message.range_min,
                         message.range_max, message.ranges, message.intensities)  # fmt: skip


class DemoRobot:
    """Runs the simulated robot in a background thread until :meth:`stop`."""

    def __init__(self, base_url: str, token: str | None = None, world: str = "hospital") -> None:
        self.base_url = base_url.rstrip("/")
        self.token = token
        self.world_name = world
        self.session_id: str | None = None
        self.sent = {"odom": 0, "imu": 0, "scan": 0}
        self.poses_received = 0
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="demo-robot", daemon=True)

    def start(self) -> None:
        self._thread.start()

    def stop(self) -> None:
        self._stop.set()
        self._thread.join(5)

    def _headers(self) -> dict[str, str]:
        return {"Authorization": f"Bearer {self.token}"} if self.token else {}

    def _run(self) -> None:
        from websockets.exceptions import ConnectionClosed

        while not self._stop.is_set():
            try:
                self._drive()
            except (ConnectionClosed, httpx.HTTPError, OSError) as exc:
                if not self._stop.is_set():
                    log.warning("demo robot lost the server (%s); reconnecting", exc)
            except Exception:
                if not self._stop.is_set():
                    log.exception("demo robot stopped")
                return
            self._stop.wait(RECONNECT_S)

    def _drive(self) -> None:
        from websockets.sync.client import connect

        from slamcore.sim import LIDAR_PRESETS, Simulator, make_world

        world = make_world(self.world_name, seed=0)
        simulator = Simulator(world, lidar=LIDAR_PRESETS["tim781"], seed=0)
        body = {"robot_id": ROBOT_ID, "laser": laser_to_dict(simulator.laser_spec)}
        response = httpx.post(
            f"{self.base_url}/api/v1/sessions", json=body, headers=self._headers(), timeout=120
        )
        response.raise_for_status()
        self.session_id = response.json()["id"]
        ws_url = self.base_url.replace("http", "ws", 1)
        url = f"{ws_url}/api/v1/sessions/{self.session_id}/ingest"
        if self.token:
            url += f"?token={self.token}"
        log.info("demo robot driving the %s world, session %s", self.world_name, self.session_id)
        stitch = _Stitch()
        with connect(url, max_size=None) as socket:
            reader = threading.Thread(target=self._read, args=(socket,), daemon=True)
            reader.start()
            run = 0
            while not self._stop.is_set():
                simulator = Simulator(world, lidar=LIDAR_PRESETS["tim781"], seed=run)
                self._drive_once(simulator, socket, stitch)
                run += 1

    def _drive_once(self, simulator, socket, stitch: _Stitch) -> None:
        wall_start = time.monotonic()
        first_time = None
        for event in simulator.stream():
            if self._stop.is_set():
                return
            message = event.message
            if first_time is None:
                if event.kind != "odom":
                    continue  # start each run on an odometry reading, to stitch the frames
                first_time = message.timestamp
                stitch.restart(first_time, message.pose, event.true_pose)
            delay = wall_start + (message.timestamp - first_time) - time.monotonic()
            if delay > 0 and self._stop.wait(delay):
                return
            message = stitch.apply(event.kind, message, event.true_pose)
            socket.send(json.dumps(message_json(event.kind, message)))
            self.sent[event.kind] = self.sent.get(event.kind, 0) + 1

    def _read(self, socket) -> None:
        try:
            for text in socket:
                reply = json.loads(text)
                if reply.get("type") == "pose":
                    self.poses_received += 1
                elif reply.get("type") == "error":
                    log.warning("server refused a demo message: %s", reply.get("message"))
        except Exception:
            return
