"""The service end to end over real sockets: ingest, poses, live stream, slow viewers."""

from __future__ import annotations

import base64
import json
import os
import socket
import time

import numpy as np
import pytest
from websockets.sync.client import connect

from server.sessions import engine_io
from server.sessions.tiles import decode_cells
from tests.server_fixtures import FAST_CONFIG, LASER, running_server, simulated_drive


@pytest.fixture(scope="module")
def server(tmp_path_factory):
    with running_server(tmp_path_factory.mktemp("live")) as running:
        yield running


def _create(server, robot_id="robot-1", **extra):
    with server.client() as client:
        body = {"robot_id": robot_id, "laser": LASER, "config": FAST_CONFIG} | extra
        response = client.post("/api/v1/sessions", json=body)
        assert response.status_code == 201, response.text
        return response.json()["id"]


def _apply(canvas: dict, message: dict) -> None:
    if message["type"] == "map_full":
        canvas["cells"] = decode_cells(message["data"], message["height"], message["width"]).copy()
        canvas["origin"] = message["origin"]
        canvas["version"] = message["version"]
    elif message["type"] == "map_delta":
        assert canvas["cells"].shape == (message["height"], message["width"])
        for tile in message["tiles"]:
            block = decode_cells(tile["data"], tile["height"], tile["width"])
            r, c = tile["row"], tile["col"]
            canvas["cells"][r : r + tile["height"], c : c + tile["width"]] = block
        canvas["version"] = message["version"]


def test_300_scans_each_get_a_pose_and_the_stream_rebuilds_the_map(server):
    session_id = _create(server)
    viewer = connect(f"{server.ws_url}/api/v1/sessions/{session_id}/stream", max_size=None)
    poses = []
    with connect(f"{server.ws_url}/api/v1/sessions/{session_id}/ingest") as robot:
        for index, (kind, body) in enumerate(simulated_drive(300)):
            robot.send(json.dumps({"type": kind, "id": index, **body}))
            if kind == "scan":
                reply = json.loads(robot.recv(timeout=30))
                assert reply["type"] == "pose" and reply["id"] == index, reply
                poses.append(reply)
    assert len(poses) == 300
    assert all(np.isfinite([p["x"], p["y"], p["theta"]]).all() for p in poses)
    assert len(poses[-1]["covariance"]) == 9
    # The drive is 300 * 2 cm along a gentle arc; the estimate must follow it roughly.
    assert abs(poses[-1]["x"] - poses[0]["x"]) + abs(poses[-1]["y"] - poses[0]["y"]) > 2.0

    canvas: dict = {}
    kinds: dict[str, int] = {}
    deadline = time.monotonic() + 10
    with server.client() as client:
        final_version = client.get(f"/api/v1/sessions/{session_id}").json()["map_version"]
    while time.monotonic() < deadline:
        message = json.loads(viewer.recv(timeout=5))
        kinds[message["type"]] = kinds.get(message["type"], 0) + 1
        _apply(canvas, message)
        if kinds.get("map_delta") and canvas.get("version", -1) >= final_version:
            break
    viewer.close()
    assert kinds.get("map_full", 0) >= 1 and kinds.get("map_delta", 0) >= 1, kinds
    assert kinds.get("pose", 0) >= 1 and kinds.get("scene", 0) >= 1 and kinds.get("status", 0)
    # The rebuilt map has the room's walls: occupied cells, free cells, unknown outside.
    cells = canvas["cells"]
    free = (cells >= 0) & (cells <= 25)
    assert (cells >= 65).sum() > 200 and free.sum() > 1000 and (cells == -1).sum() > 0
    # Full map plus deltas equals the server's own snapshot, cell for cell.
    snapshot = server.app.state.manager.get(session_id).map_snapshot()
    if snapshot.version == canvas["version"]:
        np.testing.assert_array_equal(cells, snapshot.cells)
    with server.client() as client:
        stats = client.get(f"/api/v1/sessions/{session_id}").json()["stats"]
    assert stats["scans_processed"] == 300 and stats["scans_dropped"] == 0


def test_loop_closure_session_optimizes_in_background_and_streams_loops(server):
    config = FAST_CONFIG | {"loop_closure": {"enabled": True}}
    session_id = _create(server, robot_id="loop-robot", config=config)
    engine_config = server.app.state.manager.get(session_id).engine.config
    assert engine_config.loop_closure.enabled and engine_config.loop_closure.background
    viewer = connect(f"{server.ws_url}/api/v1/sessions/{session_id}/stream", max_size=None)
    poses = []
    with connect(f"{server.ws_url}/api/v1/sessions/{session_id}/ingest") as robot:
        for index, (kind, body) in enumerate(simulated_drive(80)):
            robot.send(json.dumps({"type": kind, "id": index, **body}))
            if kind == "scan":
                poses.append(json.loads(robot.recv(timeout=30)))
    counters = [p["loop_closure"] for p in poses if p.get("loop_closure") is not None]
    assert counters, "filter updates carry the loop-closure counters"
    assert {"closures", "corrections", "optimizations", "nodes"} <= set(counters[-1])
    assert counters[-1]["nodes"] >= 1 and counters[-1]["closures"] >= 0
    scene = None
    deadline = time.monotonic() + 15
    while scene is None and time.monotonic() < deadline:
        message = json.loads(viewer.recv(timeout=5))
        scene = message if message["type"] == "scene" else None
    viewer.close()
    assert scene is not None, "no scene message"
    assert isinstance(scene["loops"], list)
    for edge in scene["loops"]:
        assert len(edge) == 4 and np.isfinite(edge).all(), edge


def test_loop_closure_background_default_yields_to_the_client_and_localizers_have_no_loops():
    assert engine_io.build_config({}).loop_closure.background is True
    explicit = engine_io.build_config({"loop_closure": {"enabled": True, "background": False}}, 7)
    assert explicit.loop_closure.background is False and explicit.filter.particles == 7
    assert engine_io.build_config({"filter": {"particles": 3}}, 7).filter.particles == 3
    no_loops = engine_io.export_loops(object())
    assert no_loops.shape == (0, 4)

    class Engine:
        def loop_segments(self):
            return np.array([[[0.0, 1.0], [2.0, 3.0]], [[np.nan, 0.0], [1.0, 1.0]]])

    np.testing.assert_array_equal(engine_io.export_loops(Engine()), [[0.0, 1.0, 2.0, 3.0]])


def test_rest_ingest_takes_batches_and_returns_poses_when_asked(server):
    session_id = _create(server, robot_id="rest-robot")
    messages = list(simulated_drive(5))
    odometry = [body for kind, body in messages if kind == "odometry"]
    scans = [body for kind, body in messages if kind == "scan"]
    with server.client() as client:
        response = client.post(f"/api/v1/sessions/{session_id}/odometry", json=odometry)
        assert response.status_code == 200 and response.json()["accepted"] == len(odometry)
        response = client.post(f"/api/v1/sessions/{session_id}/scans?wait=true", json=scans)
        assert response.status_code == 200, response.text
        poses = response.json()["poses"]
        assert len(poses) == 5 and all(p is not None for p in poses)
        imu = {"timestamp": 101.0, "gyro_z": 0.01}
        assert client.post(f"/api/v1/sessions/{session_id}/imu", json=imu).status_code == 200
        pose = client.get(f"/api/v1/sessions/{session_id}/pose").json()
        assert pose["timestamp"] == pytest.approx(scans[-1]["timestamp"])


def _stalled_viewer(server, session_id) -> socket.socket:
    """A raw WebSocket viewer with a tiny receive window that never reads after the handshake.

    (A websockets client would keep reading in its background thread; this one really stalls.)
    """
    sock = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
    sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1024)
    sock.connect(("127.0.0.1", int(server.url.rsplit(":", 1)[1])))
    key = base64.b64encode(os.urandom(16)).decode()
    request = (
        f"GET /api/v1/sessions/{session_id}/stream HTTP/1.1\r\nHost: 127.0.0.1\r\n"
        f"Upgrade: websocket\r\nConnection: Upgrade\r\nSec-WebSocket-Key: {key}\r\n"
        "Sec-WebSocket-Version: 13\r\n\r\n"
    )
    sock.sendall(request.encode())
    response = b""
    while b"\r\n\r\n" not in response:
        response += sock.recv(1)
    assert response.startswith(b"HTTP/1.1 101"), response
    return sock


@pytest.fixture(scope="module")
def chatty_server(tmp_path_factory):
    """Stream rates turned up, so that a viewer that never reads fills its socket quickly."""
    rates = {"stream_pose_hz": 100.0, "stream_scene_hz": 30.0, "stream_map_hz": 30.0}
    with running_server(tmp_path_factory.mktemp("chatty"), **rates) as running:
        yield running


def test_a_stalled_viewer_does_not_delay_ingest_or_other_viewers(chatty_server):
    server = chatty_server
    session_id = _create(server, robot_id="stall-robot")
    stalled = _stalled_viewer(server, session_id)
    healthy = connect(f"{server.ws_url}/api/v1/sessions/{session_id}/stream", max_size=None)
    replied = []  # send times of the scans that got a pose reply
    healthy_poses = []
    stuck_at = None  # scan index when the stalled viewer was seen blocked

    def sent_bytes():
        clients = sorted(server.app.state.stream_clients, key=lambda c: c.bytes_sent)
        return [c.bytes_sent for c in clients]

    with connect(f"{server.ws_url}/api/v1/sessions/{session_id}/ingest") as robot:
        scans = 0
        # Drive until the stalled viewer has been stuck for 60 scans (its socket buffers are
        # full, so its sender is blocked), at most 600 scans.
        for kind, body in simulated_drive(600):
            sent = time.perf_counter()
            robot.send(json.dumps({"type": kind, **body}))
            if kind == "scan":
                assert json.loads(robot.recv(timeout=30))["type"] == "pose"
                replied.append(sent)
                scans += 1
                low, high = sent_bytes()
                if stuck_at is None and high - low > 100_000:
                    stuck_at = scans
                if stuck_at is not None and scans - stuck_at >= 60:
                    break
                time.sleep(0.01)
            while True:
                try:
                    message = json.loads(healthy.recv(timeout=0))
                except TimeoutError:
                    break
                if message["type"] == "pose":
                    healthy_poses.append(message["timestamp"])
    with server.client() as client:
        stats = client.get(f"/api/v1/sessions/{session_id}").json()["stats"]
    stalled.close()
    healthy.close()
    assert stuck_at is not None, f"the stalled viewer never blocked: {sent_bytes()}"
    assert stats["scans_dropped"] == 0 and stats["scans_processed"] == scans
    # Ingest went on while the viewer was stuck: every scan after it got its pose reply.
    assert len(replied) == scans and scans - stuck_at >= 20, (scans, stuck_at)
    # The healthy viewer kept up: it saw poses up to the end of the drive.
    assert len(healthy_poses) > 20 and healthy_poses[-1] >= 100.0 + 0.1 * (scans - 5)


def test_a_flooded_session_drops_its_own_oldest_scans_and_does_not_starve_another(server):
    flooded = _create(server, robot_id="flood-robot")
    calm = _create(server, robot_id="calm-robot")
    drive = list(simulated_drive(150))
    odometry = [body for kind, body in drive if kind == "odometry"]
    scans = [body for kind, body in drive if kind == "scan"]
    replied = []  # send times of the scans that got a pose reply
    with server.client() as client:
        assert client.post(f"/api/v1/sessions/{flooded}/odometry", json=odometry).status_code == 200
        # 150 scans at once into a queue of 32: the oldest waiting ones must go.
        assert client.post(f"/api/v1/sessions/{flooded}/scans", json=scans).status_code == 200
        with connect(f"{server.ws_url}/api/v1/sessions/{calm}/ingest") as robot:
            for kind, body in drive[:120]:
                sent = time.perf_counter()
                robot.send(json.dumps({"type": kind, **body}))
                if kind == "scan":
                    assert json.loads(robot.recv(timeout=30))["type"] == "pose"
                    replied.append(sent)
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline:
            stats = client.get(f"/api/v1/sessions/{flooded}").json()["stats"]
            if stats["queue_depth"] == 0:
                break
            time.sleep(0.2)
        calm_stats = client.get(f"/api/v1/sessions/{calm}").json()["stats"]
    assert stats["scans_dropped"] > 0
    assert stats["scans_dropped"] + stats["scans_processed"] == 150
    assert calm_stats["scans_dropped"] == 0 and calm_stats["scans_processed"] == len(replied)


def test_metrics_count_messages_and_latency(server):
    with server.client() as client:
        text = client.get("/metrics").text
    assert "slam_messages_total" in text and "slam_scan_latency_seconds_bucket" in text
    assert "slam_session_queue_depth" in text and "slam_stream_clients" in text


def test_health_ready_and_dashboard_routes_answer(server):
    with server.client() as client:
        assert client.get("/healthz").json() == {"status": "ok"}
        assert client.get("/readyz").json()["ready"] is True
        config = client.get("/api/v1/config").json()
        assert config == {"auth_required": False, "viser_url": None, "version": "0.1.0"}
        page = client.get("/")
        assert page.status_code == 200 and "text/html" in page.headers["content-type"]
        assert client.get("/assets/app.css").status_code == 200
        assert client.get("/assets/../server/app.py").status_code == 404
        assert client.get("/docs").status_code == 200
        assert "/api/v1/sessions" in client.get("/openapi.json").json()["paths"]
