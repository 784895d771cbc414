"""``kill -9`` of the server during an order: after a restart the order resumes from its last
reached node with a fresh route, nothing lost (issue 13)."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import httpx

from tests.delivery_fixtures import add_places, import_hospital
from tests.server_fixtures import free_port

ROOT = Path(__file__).resolve().parents[1]


def _start(data: Path, port: int) -> subprocess.Popen:
    env = dict(
        os.environ,
        SLAM_DATA_DIR=str(data),
        SLAM_VISER_ENABLED="false",
        SLAM_WARMUP="false",
        SLAM_ORDER_DWELL_S="0.2",
        PYTHONPATH=str(ROOT),
    )
    process = subprocess.Popen(
        [sys.executable, "-m", "server.cli", "serve", "--port", str(port)],
        cwd=ROOT,
        env=env,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline:
        try:
            if httpx.get(f"http://127.0.0.1:{port}/readyz", timeout=2).status_code == 200:
                return process
        except httpx.HTTPError:
            pass
        assert process.poll() is None, "the server exited"
        time.sleep(0.2)
    process.kill()
    raise AssertionError("the server did not come up")


def test_an_order_survives_kill_9_and_resumes_from_its_last_node(tmp_path):
    data, port = tmp_path / "data", free_port()
    process = _start(data, port)
    try:
        with httpx.Client(base_url=f"http://127.0.0.1:{port}", timeout=60) as client:
            map_id = import_hospital(client, tmp_path)
            add_places(client, map_id)
            robot = {"robotId": "cart-3", "mapId": map_id, "x": 24.0, "y": 7.5}
            assert client.post("/api/v1/fleet/robots", json=robot).status_code == 200
            body = {"mapId": map_id, "pickup": "pharmacy", "dropoff": "day-room"}
            order_id = client.post("/api/v1/fleet/deliveries", json=body).json()["orderId"]
            pharmacy = client.get(f"/api/v1/maps/{map_id}/places/pharmacy").json()
            report = {
                "lastNodeId": "pharmacy",
                "lastNodeSequenceId": 0,
                "x": pharmacy["x"],
                "y": pharmacy["y"],
            }
            reached = client.post("/api/v1/fleet/robots/cart-3/progress", json=report)
            assert reached.status_code == 200, reached.text
    finally:
        os.kill(process.pid, signal.SIGKILL)
        process.wait(30)
    process = _start(data, port)
    try:
        with httpx.Client(base_url=f"http://127.0.0.1:{port}", timeout=60) as client:
            order = client.get(f"/api/v1/fleet/orders/{order_id}").json()
            assert order["status"] == "active"
            assert [n["reached_at"] is not None for n in order["nodes"]] == [True, False]
            deadline = time.monotonic() + 30
            while time.monotonic() < deadline:
                state = client.get("/api/v1/fleet/robots/cart-3/state").json()
                if state["route"]:
                    break
                time.sleep(0.2)
            assert state["orderId"] == order_id and state["lastNodeId"] == "pharmacy"
            assert state["route"][-1] == [50.6, 7.0]  # on to the day room
            assert state["route"][0] == [pharmacy["x"], pharmacy["y"]]  # from where it was
    finally:
        process.terminate()
        process.wait(30)
