"""Bad input never crashes a session or the server: 422 names the field, 400/409/413/404."""

from __future__ import annotations

import json
import math
import time

import numpy as np
import pytest
from websockets.sync.client import connect

from server.sessions.warmup import room_grid
from tests.server_fixtures import FAST_CONFIG, LASER, N_BEAMS, running_server, simulated_drive


@pytest.fixture(scope="module")
def server(tmp_path_factory):
    with running_server(tmp_path_factory.mktemp("input"), body_limit_bytes=64 * 1024) as running:
        yield running


@pytest.fixture(scope="module")
def client(server):
    with server.client() as http:
        yield http


@pytest.fixture(scope="module")
def session_id(client):
    body = {"robot_id": "input-robot", "laser": LASER, "config": FAST_CONFIG}
    return client.post("/api/v1/sessions", json=body).json()["id"]


def _scan(t, ranges=None):
    return {"timestamp": t, "ranges": ranges if ranges is not None else [2.0] * N_BEAMS}


def test_schema_errors_are_422_naming_the_field(client, session_id):
    response = client.post(f"/api/v1/sessions/{session_id}/odometry", json={"timestamp": 1.0})
    assert response.status_code == 422
    assert {tuple(e["loc"][-1:]) for e in response.json()["detail"]} >= {("x",), ("y",)}
    response = client.post(f"/api/v1/sessions/{session_id}/scans", json={"timestamp": "soon"})
    assert response.status_code == 422 and "timestamp" in json.dumps(response.json())
    response = client.post("/api/v1/sessions", json={"robot_id": "bad id with spaces"})
    assert response.status_code == 422 and response.json()["field"].endswith("robot_id")


def test_engine_config_errors_are_422_naming_the_nested_field(client):
    body = {"robot_id": "cfg", "config": {"filter": {"particles": -3}}}
    response = client.post("/api/v1/sessions", json=body)
    assert response.status_code == 422
    assert response.json()["detail"][0]["loc"] == ["body", "config", "filter", "particles"]
    body = {"robot_id": "cfg", "config": {"no_such_section": {}}}
    assert client.post("/api/v1/sessions", json=body).status_code == 422


def test_localization_sessions_need_a_saved_map_and_name_the_bad_field(server, client):
    body = {"robot_id": "loc", "mode": "localization", "laser": LASER}
    response = client.post("/api/v1/sessions", json=body)
    assert response.status_code == 400 and response.json()["field"] == "map_id"
    response = client.post("/api/v1/sessions", json=body | {"map_id": "no-such-map"})
    assert response.status_code == 404 and response.json()["field"] == "map_id"
    for field, value in (("map_id", "no-such-map"), ("initial_pose", {"x": 0, "y": 0})):
        response = client.post("/api/v1/sessions", json={"robot_id": "map", field: value})
        assert response.status_code == 400 and response.json()["field"] == field
    map_id = server.app.state.maps.save_grid("input-room", room_grid(), None, "import")["id"]
    body |= {"map_id": map_id, "config": {"localization": {"particles": 0}}}
    response = client.post("/api/v1/sessions", json=body)
    assert response.status_code == 422
    assert response.json()["detail"][0]["loc"] == ["body", "config", "localization", "particles"]
    response = client.post("/api/v1/sessions", json=body | {"config": {"filter": {}}})
    assert response.status_code == 422
    response = client.post("/api/v1/sessions", json=body | {"config": {}})
    assert response.status_code == 201 and response.json()["mode"] == "localization"
    assert client.delete(f"/api/v1/sessions/{response.json()['id']}").status_code == 200


def test_wrong_beam_count_is_400_with_a_message(client, session_id):
    response = client.post(f"/api/v1/sessions/{session_id}/scans", json=_scan(1.0, [1.0] * 7))
    assert response.status_code == 400
    assert "beam" in response.json()["detail"] and response.json()["field"] == "ranges"


def test_timestamps_going_backwards_are_409(client, session_id):
    odom = {"timestamp": 50.0, "x": 0.0, "y": 0.0, "theta": 0.0}
    assert client.post(f"/api/v1/sessions/{session_id}/odometry", json=odom).status_code == 200
    response = client.post(
        f"/api/v1/sessions/{session_id}/odometry", json=odom | {"timestamp": 49.0}
    )
    assert response.status_code == 409 and "backwards" in response.json()["detail"]


def _rejected_scans_metric(client) -> float:
    for line in client.get("/metrics").text.splitlines():
        if line.startswith('slam_messages_rejected_total{kind="scan"}'):
            return float(line.split()[-1])
    return 0.0


def test_a_far_future_timestamp_is_422_naming_it_and_the_session_goes_on(server, client):
    body = {"robot_id": "time-traveller", "laser": LASER, "config": FAST_CONFIG}
    session = client.post("/api/v1/sessions", json=body).json()["id"]
    scans = f"/api/v1/sessions/{session}/scans?wait=true"
    assert client.post(scans, json=_scan(10.0)).status_code == 200
    rejected_before = _rejected_scans_metric(client)
    response = client.post(scans, json=_scan(1e15))
    assert response.status_code == 422, response.text
    assert (
        response.json()["field"] == "timestamp" and "ahead" in response.json()["detail"][0]["msg"]
    )
    odometry = {"timestamp": 1e15, "x": 0.0, "y": 0.0, "theta": 0.0}
    response = client.post(f"/api/v1/sessions/{session}/odometry", json=odometry)
    assert response.status_code == 422 and response.json()["field"] == "timestamp"
    with connect(f"{server.ws_url}/api/v1/sessions/{session}/ingest") as robot:
        robot.send(json.dumps({"type": "scan", "id": "future", **_scan(2e15)}))
        reply = json.loads(robot.recv(timeout=10))
        assert reply["type"] == "error" and reply["status"] == 422
        assert reply["field"] == "timestamp"
    response = client.post(scans, json=_scan(10.1))  # real scans still go through
    assert response.status_code == 200 and response.json()["poses"][0] is not None
    assert client.post(scans, json=_scan(50.0)).status_code == 200  # a gap under the bound
    public = client.get(f"/api/v1/sessions/{session}").json()
    assert public["stats"]["scans_rejected"] == 2 and public["stats"]["scans_processed"] == 3
    assert _rejected_scans_metric(client) == rejected_before + 2
    assert client.delete(f"/api/v1/sessions/{session}").status_code == 200


def test_a_real_step_of_the_robot_clock_is_followed_after_a_second(client):
    body = {"robot_id": "ntp-step", "laser": LASER, "config": FAST_CONFIG}
    session = client.post("/api/v1/sessions", json=body).json()["id"]
    scans = f"/api/v1/sessions/{session}/scans?wait=true"
    assert client.post(scans, json=_scan(10.0)).status_code == 200
    started = time.monotonic()
    assert client.post(scans, json=_scan(500.0)).status_code == 422  # the clock stepped
    time.sleep(1.2)
    stamp = 500.0 + (time.monotonic() - started)  # it ticks on like a clock: followed
    response = client.post(scans, json=_scan(stamp))
    assert response.status_code == 200 and response.json()["poses"][0] is not None
    assert client.post(scans, json=_scan(stamp + 0.1)).status_code == 200
    assert client.post(scans, json=_scan(10.2)).status_code == 409  # the old clock is behind
    assert client.delete(f"/api/v1/sessions/{session}").status_code == 200


def test_a_batch_with_one_bad_message_is_refused_whole(client):
    body = {"robot_id": "batch-robot", "laser": LASER, "config": FAST_CONFIG}
    session = client.post("/api/v1/sessions", json=body).json()["id"]
    odometry = [{"timestamp": t, "x": 0.0, "y": 0.0, "theta": 0.0} for t in (10.0, 11.0, 5.0)]
    response = client.post(f"/api/v1/sessions/{session}/odometry", json=odometry)
    assert response.status_code == 409 and response.json()["field"] == "timestamp"
    scans = [_scan(12.0), _scan(13.0, [1.0] * 3)]
    assert client.post(f"/api/v1/sessions/{session}/scans", json=scans).status_code == 400
    stats = client.get(f"/api/v1/sessions/{session}").json()["stats"]
    assert stats["odometry_received"] == 0 and stats["scans_received"] == 0
    # Nothing of the refused batches counts: earlier stamps are still accepted.
    response = client.post(f"/api/v1/sessions/{session}/odometry", json=odometry[2])
    assert response.status_code == 200
    response = client.post(f"/api/v1/sessions/{session}/scans?wait=true", json=_scan(6.0))
    assert response.status_code == 200 and response.json()["poses"][0] is not None
    assert client.delete(f"/api/v1/sessions/{session}").status_code == 200


def test_an_ignored_odometry_jump_is_counted_and_reported(client):
    body = {"robot_id": "teleported", "laser": LASER, "config": FAST_CONFIG}
    session = client.post("/api/v1/sessions", json=body).json()["id"]
    for t, x in ((1.0, 0.0), (1.1, 0.01), (1.2, 25.0)):  # 25 m in 0.1 s: a jump
        odometry = {"timestamp": t, "x": x, "y": 0.0, "theta": 0.0}
        assert client.post(f"/api/v1/sessions/{session}/odometry", json=odometry).status_code == 200
        response = client.post(f"/api/v1/sessions/{session}/scans?wait=true", json=_scan(t))
        assert response.json()["poses"][0] is not None
    public = client.get(f"/api/v1/sessions/{session}").json()
    assert public["stats"]["odometry_jumps"] == 1
    assert "jump of 24.99 m" in public["last_error"]
    assert "slam_odometry_jumps_total 1.0" in client.get("/metrics").text
    assert client.delete(f"/api/v1/sessions/{session}").status_code == 200


def test_nan_and_inf_ranges_mean_no_return_and_give_a_pose(client, session_id):
    ranges = [None, math.nan, math.inf] + [2.5] * (N_BEAMS - 3)
    body = json.dumps(_scan(60.0, ranges))  # Python writes NaN/Infinity literals
    response = client.post(
        f"/api/v1/sessions/{session_id}/scans?wait=true",
        content=body,
        headers={"content-type": "application/json"},
    )
    assert response.status_code == 200, response.text
    assert response.json()["poses"][0] is not None
    all_missing = json.dumps(_scan(61.0, [None] * N_BEAMS))
    response = client.post(
        f"/api/v1/sessions/{session_id}/scans?wait=true",
        content=all_missing,
        headers={"content-type": "application/json"},
    )
    assert response.status_code == 200
    assert client.get(f"/api/v1/sessions/{session_id}").json()["status"] == "running"


def test_empty_scans_and_negative_ranges_are_refused(client, session_id):
    response = client.post(f"/api/v1/sessions/{session_id}/scans", json=_scan(70.0, []))
    assert response.status_code == 422 and "ranges" in json.dumps(response.json()["detail"])
    response = client.post(
        f"/api/v1/sessions/{session_id}/scans", json=_scan(70.0, [-1.0] * N_BEAMS)
    )
    assert response.status_code == 400 and response.json()["field"] == "ranges[0]"


def test_one_beam_laser_session_works(client):
    laser = {"n_beams": 1, "angle_min": 0.0, "angle_increment": 0.01, "range_max": 10.0}
    body = {"robot_id": "one-beam", "laser": laser, "config": FAST_CONFIG}
    session = client.post("/api/v1/sessions", json=body).json()["id"]
    response = client.post(f"/api/v1/sessions/{session}/scans?wait=true", json=_scan(1.0, [3.0]))
    assert response.status_code == 200
    assert client.delete(f"/api/v1/sessions/{session}").status_code == 200


def test_body_over_the_limit_is_413(client, session_id):
    huge = {"timestamp": 80.0, "ranges": [1.0] * 20000}
    response = client.post(f"/api/v1/sessions/{session_id}/scans", json=huge)
    assert response.status_code == 413


def test_chunked_body_over_the_limit_is_413(client, session_id):
    def chunks():
        yield b'{"timestamp": 1.0, "ranges": ['
        for _ in range(200):
            yield b"1.0," * 100
        yield b"1.0]}"

    response = client.post(
        f"/api/v1/sessions/{session_id}/scans",
        content=chunks(),
        headers={"content-type": "application/json"},
    )
    assert response.status_code == 413


def test_unknown_session_is_404(client):
    assert client.get("/api/v1/sessions/nope").status_code == 404
    assert client.post("/api/v1/sessions/nope/scans", json=_scan(1.0)).status_code == 404
    assert client.delete("/api/v1/sessions/nope").status_code == 404
    assert client.get("/api/v1/maps/nope").status_code == 404
    assert client.get("/api/v1/jobs/nope").status_code == 404


def test_bad_websocket_messages_get_error_replies_and_keep_the_connection(server, session_id):
    with connect(f"{server.ws_url}/api/v1/sessions/{session_id}/ingest") as robot:
        cases = [
            ("not json", 400),
            (json.dumps([1, 2]), 422),
            (json.dumps({"type": "teleport"}), 422),
            (json.dumps({"type": "odometry", "timestamp": 1.0}), 422),
            (json.dumps({"type": "scan", **_scan(90.0, [1.0] * 3)}), 400),
            (json.dumps({"type": "odometry", "timestamp": 1.0, "x": 0, "y": 0, "theta": 0}), 409),
        ]
        for text, status in cases:
            robot.send(text)
            reply = json.loads(robot.recv(timeout=10))
            assert reply["type"] == "error" and reply["status"] == status, (text, reply)
        robot.send(json.dumps({"type": "scan", "id": "last", **_scan(95.0)}))
        reply = json.loads(robot.recv(timeout=30))
        assert reply["type"] == "pose" and reply["id"] == "last"


def test_a_binary_websocket_frame_gets_an_error_reply_and_keeps_the_connection(server, session_id):
    with connect(f"{server.ws_url}/api/v1/sessions/{session_id}/ingest") as robot:
        robot.send(b"\x00\x01 not text")
        reply = json.loads(robot.recv(timeout=10))
        assert reply["type"] == "error" and reply["status"] == 400
        assert "binary" in reply["message"]
        robot.send(json.dumps({"type": "scan", "id": "after-binary", **_scan(96.0)}))
        reply = json.loads(robot.recv(timeout=30))
        assert reply["type"] == "pose" and reply["id"] == "after-binary"


def test_websocket_to_unknown_session_is_closed_with_4404(server):
    with connect(f"{server.ws_url}/api/v1/sessions/nope/ingest") as robot:
        with pytest.raises(Exception) as excinfo:
            robot.recv(timeout=10)
    assert "4404" in str(excinfo.value)


def test_path_traversal_in_log_paths_and_map_names_is_refused(client, session_id):
    for log in ("../../etc/passwd", "/etc/passwd", "a/../../b", ".hidden"):
        response = client.post("/api/v1/jobs", json={"log": log})
        assert response.status_code in (400, 404), (log, response.text)
        assert response.status_code == 400 or "no log" in response.json()["detail"]
    for name in ("../evil", "a/b", "..", ""):
        response = client.post("/api/v1/maps", json={"session_id": session_id, "name": name})
        assert response.status_code == 422, name


def test_scans_with_an_undeclared_no_return_code_raise_a_status_warning_and_a_metric(client):
    laser = LASER | {"range_max": 81.83}
    body = {"robot_id": "quirky-scanner", "laser": laser, "config": FAST_CONFIG}
    session = client.post("/api/v1/sessions", json=body).json()["id"]
    rng = np.random.default_rng(0)
    ranges = rng.uniform(0.5, 20.0, size=(100, N_BEAMS)).round(2)
    ranges[rng.random(ranges.shape) < 0.1] = 51.15  # this scanner's "no return"
    scans = [_scan(1.0 + 0.1 * k, row.tolist()) for k, row in enumerate(ranges)]
    for chunk in (scans[:50], scans[50:]):
        response = client.post(f"/api/v1/sessions/{session}/scans?wait=true", json=chunk)
        assert response.status_code == 200, response.text
    warnings = client.get(f"/api/v1/sessions/{session}").json()["warnings"]
    assert "51.15" in warnings["laser_model"] and "range_max" in warnings["laser_model"]
    metrics = client.get("/metrics").text
    line = f'slam_session_warnings{{session="{session}",topic="laser_model"}} 1.0'
    assert line in metrics
    assert client.delete(f"/api/v1/sessions/{session}").status_code == 200


def test_scans_within_the_declared_range_raise_no_warning(client, session_id):
    assert client.get(f"/api/v1/sessions/{session_id}").json()["warnings"] == {}


def test_a_session_at_its_memory_cap_sheds_particles_and_says_so(tmp_path):
    with running_server(tmp_path, session_memory_mb=0.05) as capped, capped.client() as http:
        body = {"robot_id": "big-floor", "laser": LASER, "config": {"filter": {"particles": 8}}}
        session = http.post("/api/v1/sessions", json=body).json()["id"]
        odometry, scans = [], []
        for kind, message in simulated_drive(45, step_m=0.1):
            (odometry if kind == "odometry" else scans).append(message)
        assert http.post(f"/api/v1/sessions/{session}/odometry", json=odometry).status_code == 200
        response = http.post(f"/api/v1/sessions/{session}/scans?wait=true", json=scans)
        assert response.status_code == 200
        public = http.get(f"/api/v1/sessions/{session}").json()
        assert "cap of 0.1 MiB: particles reduced from" in public["warnings"]["memory"]
        assert public["status"] == "running"
        assert public["n_effective"] <= 4  # N_eff <= N: particles were shed
        line = f'slam_session_warnings{{session="{session}",topic="memory"}} 1.0'
        assert line in http.get("/metrics").text
