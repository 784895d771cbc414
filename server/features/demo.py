"""The demo robot: a simulated hospital robot that talks to the server like a real one.

It drives ``slamcore.sim``'s ``hospital`` world in real time and sends odometry, IMU and scans
through the public ingest WebSocket, reading a pose back for every scan. The route repeats
(``Simulator(repeat=True)``: routes end where they start), so one session's map keeps growing.
"""

from __future__ import annotations

import json
import logging
import threading
import time
from typing import Any

import httpx
import numpy as np
from websockets.exceptions import ConnectionClosed
from websockets.sync.client import connect

from server.sessions.engine_io import SensorMessage
from slamcore.sim import LIDAR_PRESETS, Simulator, make_world
from slamcore.types import ImuSample, LaserScan, Odometry

log = logging.getLogger("slam.demo")

ROBOT_ID = "demo-robot"
DRIVE_FOR_S = 7 * 24 * 3600.0
RECONNECT_S = 2.0

# The ingest message type and fields of odometry and IMU messages (scans: see message_json).
WIRE_FIELDS: dict[type, tuple[str, tuple[str, ...]]] = {
    Odometry: ("odometry", ("timestamp", "x", "y", "theta", "v", "omega")),
    ImuSample: ("imu", ("timestamp", "gyro_z", "accel_x", "accel_y", "yaw")),
}


def message_json(message: SensorMessage) -> dict[str, Any]:
    """The ingest WebSocket message for a sensor message (what a robot client sends).

    No-return ranges (NaN, inf) go out as ``null``: strict JSON, which the server parses on
    its fast path (``NaN``/``Infinity`` literals are read too, more slowly).
    """
    if isinstance(message, LaserScan):
        ranges = np.round(message.ranges.astype(np.float64), 4)
        wire = ranges.astype(object)
        wire[~np.isfinite(ranges)] = None
        return {"type": "scan", "timestamp": message.timestamp, "ranges": wire.tolist()}
    wire_type, fields = WIRE_FIELDS[type(message)]
    return {"type": wire_type, **{name: getattr(message, name) for name in fields}}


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
        world = make_world(self.world_name, seed=0)
        simulator = Simulator(world, lidar=LIDAR_PRESETS["tim781"], seed=0, repeat=True)
        # A reconnect may find the last session still live (it expires when idle).
        body = {"robot_id": ROBOT_ID, "laser": simulator.laser_spec.to_dict(),
                "allow_concurrent": True}  # fmt: skip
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
        with connect(url, max_size=None) as socket:
            reader = threading.Thread(target=self._read, args=(socket,), daemon=True)
            reader.start()
            self._send_paced(simulator.stream(duration_s=DRIVE_FOR_S), socket)

    def _send_paced(self, events, socket) -> None:
        """Send each event when its timestamp comes due (real time)."""
        wall_start = time.monotonic()
        first_time = None
        for event in events:
            message = event.message
            if first_time is None:
                first_time = message.timestamp
            delay = wall_start + (message.timestamp - first_time) - time.monotonic()
            if delay > 0 and self._stop.wait(delay):
                return
            if self._stop.is_set():
                return
            socket.send(json.dumps(message_json(message)))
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
