"""A real uvicorn server on a free loopback port, for the server tests and the browser tests.

Engineer G (dashboard tests): ``from tests.server_fixtures import running_server`` and

    with running_server(tmp_path, demo=False, **settings) as server:
        server.url            # "http://127.0.0.1:PORT"
        server.ws_url         # "ws://127.0.0.1:PORT"
        server.app            # the FastAPI app (server.app.state.manager, ...)
        server.client()       # httpx.Client with base_url (and a token if given)

``settings`` are :class:`server.settings.Settings` fields (e.g. ``operator_tokens=["op"]``).
The server waits for the JIT warm-up before the block starts. ``simulated_scans`` gives a short
deterministic drive through a square room (odometry + scans) without the simulator.
"""

from __future__ import annotations

import contextlib
import json
import math
import socket
import threading
import time
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import httpx
import numpy as np
import uvicorn
from websockets.sync.client import connect

from server.app import create_app
from server.sessions.warmup import room_ranges
from server.settings import Settings

N_BEAMS = 181
ANGLE_MIN = -math.pi / 2
ANGLE_INCREMENT = math.pi / (N_BEAMS - 1)
LASER = {"n_beams": N_BEAMS, "angle_min": ANGLE_MIN, "angle_increment": ANGLE_INCREMENT,
         "range_min": 0.0, "range_max": 30.0}  # fmt: skip
FAST_CONFIG = {"filter": {"particles": 5}}


def free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as sock:
        sock.bind(("127.0.0.1", 0))
        return int(sock.getsockname()[1])


@dataclass
class RunningServer:
    url: str
    ws_url: str
    app: object
    token: str | None = None

    def client(self, token: str | None = None, timeout: float = 60.0) -> httpx.Client:
        token = token or self.token
        headers = {"Authorization": f"Bearer {token}"} if token else {}
        return httpx.Client(base_url=self.url, headers=headers, timeout=timeout)


@contextlib.contextmanager
def running_server(
    data_dir: Path, token: str | None = None, demo: bool = False, **overrides
) -> Iterator[RunningServer]:
    """Serve the app in a thread on 127.0.0.1; stop it (lifespan shutdown included) on exit."""
    port = free_port()
    fields = {"host": "127.0.0.1", "port": port, "data_dir": Path(data_dir),
              "viser_enabled": False, "checkpoint_interval_s": 0.0} | overrides  # fmt: skip
    settings = Settings(**fields)
    demo_box: dict[str, object] = {}

    def on_ready(app) -> None:
        if demo:
            from server.features.demo import DemoRobot

            demo_box["robot"] = DemoRobot(f"http://127.0.0.1:{port}", token=token)
            demo_box["robot"].start()

    app = create_app(settings, on_ready=on_ready)
    config = uvicorn.Config(app, host="127.0.0.1", port=port, log_level="warning",
                            ws_max_size=settings.body_limit_bytes, lifespan="on")  # fmt: skip
    server = uvicorn.Server(config)
    thread = threading.Thread(target=server.run, name="uvicorn-test", daemon=True)
    thread.start()
    deadline = time.monotonic() + 180
    while not (server.started and app.state.ready.is_set()):
        if time.monotonic() > deadline or not thread.is_alive():
            raise RuntimeError("test server did not start")
        time.sleep(0.05)
    try:
        yield RunningServer(f"http://127.0.0.1:{port}", f"ws://127.0.0.1:{port}", app, token)
    finally:
        robot = demo_box.get("robot")
        if robot is not None:
            robot.stop()
        server.should_exit = True
        thread.join(30)


def simulated_drive(n_scans: int, step_m: float = 0.02, odometry_per_scan: int = 2):
    """Odometry (as dicts) and scans (as dicts) of a robot circling in an 8 m square room.

    Yields ``("odometry" | "scan", body)`` in time order, 10 Hz scans, timestamps from 100 s.
    """
    x, y, theta = -1.5, -1.5, 0.0
    for i in range(n_scans):
        for k in range(odometry_per_scan):
            t = 100.0 + 0.1 * i + 0.1 * k / odometry_per_scan
            yield "odometry", {"timestamp": t, "x": x, "y": y, "theta": theta}
            x += step_m / odometry_per_scan * math.cos(theta)
            y += step_m / odometry_per_scan * math.sin(theta)
            theta += 0.01 / odometry_per_scan
        t = 100.0 + 0.1 * (i + 1)
        yield "odometry", {"timestamp": t, "x": x, "y": y, "theta": theta}
        ranges = room_ranges(x, y, theta, N_BEAMS)
        yield "scan", {"timestamp": t, "ranges": np.round(ranges, 4).tolist()}


def mapping_session(client, robot_id: str, n_scans: int) -> str:
    """A mapping session (``LASER``, ``FAST_CONFIG``) fed ``n_scans`` scans of
    :func:`simulated_drive` over REST, so that it has a map; its id."""
    body = {"robot_id": robot_id, "laser": LASER, "config": FAST_CONFIG}
    session_id = client.post("/api/v1/sessions", json=body).json()["id"]
    drive = list(simulated_drive(n_scans))
    odometry = [body for kind, body in drive if kind == "odometry"]
    scans = [body for kind, body in drive if kind == "scan"]
    client.post(f"/api/v1/sessions/{session_id}/odometry", json=odometry)
    response = client.post(f"/api/v1/sessions/{session_id}/scans?wait=true", json=scans)
    assert response.status_code == 200 and None not in response.json()["poses"], response.text
    return session_id


def drive_one_robot(server, n_scans: int, step_m: float = 0.06):
    """One robot's scan replies over a real ingest socket, in order, and its live session.

    Starts a mapping session for ``r1`` (``LASER``, ``FAST_CONFIG``, seed 5) and sends
    :func:`simulated_drive`'s messages, waiting for each scan's reply.
    """
    with server.client() as client:
        body = {"robot_id": "r1", "laser": LASER, "config": FAST_CONFIG, "seed": 5}
        response = client.post("/api/v1/sessions", json=body)
        assert response.status_code == 201, response.text
        session_id = response.json()["id"]
    replies = []
    with connect(f"{server.ws_url}/api/v1/sessions/{session_id}/ingest") as robot:
        for index, (kind, body) in enumerate(simulated_drive(n_scans, step_m=step_m)):
            robot.send(json.dumps({"type": kind, "id": index, **body}))
            if kind == "scan":
                replies.append(json.loads(robot.recv(timeout=60)))
    return replies, server.app.state.manager.get(session_id)
