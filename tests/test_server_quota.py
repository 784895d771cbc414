"""Fair share of session slots: one mapping session per robot, token quotas, idle expiry."""

from __future__ import annotations

import time

from tests.server_fixtures import FAST_CONFIG, LASER, N_BEAMS, running_server

MAPPING = {"laser": LASER, "config": FAST_CONFIG}


def test_a_robot_gets_one_live_mapping_session_unless_it_asks_for_more(tmp_path):
    with running_server(tmp_path) as server, server.client() as client:
        first = client.post("/api/v1/sessions", json={"robot_id": "twin", **MAPPING})
        assert first.status_code == 201
        second = client.post("/api/v1/sessions", json={"robot_id": "twin", **MAPPING})
        assert second.status_code == 409 and second.json()["field"] == "robot_id"
        assert first.json()["id"] in second.json()["detail"]
        body = {"robot_id": "twin", "allow_concurrent": True, **MAPPING}
        assert client.post("/api/v1/sessions", json=body).status_code == 201
        assert client.delete(f"/api/v1/sessions/{first.json()['id']}").status_code == 200
        other = client.post("/api/v1/sessions", json={"robot_id": "other", **MAPPING})
        assert other.status_code == 201


def test_a_robot_token_cannot_take_more_than_its_quota_of_sessions(tmp_path):
    tokens = {"operator_tokens": ["op"], "robot_tokens": {"cart-1": "cart-secret"}}
    with running_server(tmp_path, max_sessions_per_token=2, **tokens) as server:
        body = {"robot_id": "cart-1", "allow_concurrent": True, **MAPPING}
        with server.client("cart-secret") as robot:
            for _ in range(2):
                assert robot.post("/api/v1/sessions", json=body).status_code == 201
            response = robot.post("/api/v1/sessions", json=body)
            assert response.status_code == 429 and "quota (2)" in response.json()["detail"]
        with server.client("op") as operator:  # operators are not bound by robot quotas
            assert operator.post("/api/v1/sessions", json=body).status_code == 201


def test_an_idle_session_is_checkpointed_stopped_and_can_be_resumed(tmp_path):
    with running_server(tmp_path, session_idle_timeout_s=1.0) as server, server.client() as client:
        idle = client.post("/api/v1/sessions", json={"robot_id": "sleepy", **MAPPING}).json()
        busy = client.post("/api/v1/sessions", json={"robot_id": "busy", **MAPPING}).json()
        scan = {"timestamp": 1.0, "ranges": [2.0] * N_BEAMS}
        response = client.post(f"/api/v1/sessions/{idle['id']}/scans?wait=true", json=scan)
        assert response.status_code == 200
        deadline = time.monotonic() + 15
        t = 1.0
        while client.get(f"/api/v1/sessions/{idle['id']}").status_code == 200:
            assert time.monotonic() < deadline, "the idle session did not expire"
            t += 0.2
            odometry = {"timestamp": t, "x": 0.0, "y": 0.0, "theta": 0.0}
            response = client.post(f"/api/v1/sessions/{busy['id']}/odometry", json=odometry)
            assert response.status_code == 200
            time.sleep(0.2)
        assert client.get(f"/api/v1/sessions/{busy['id']}").status_code == 200
        stored = {c["id"]: c for c in client.get("/api/v1/checkpoints").json()["checkpoints"]}
        assert stored[idle["id"]]["checkpoint_at"] is not None and not stored[idle["id"]]["live"]
        assert "slam_sessions_expired_total 1.0" in client.get("/metrics").text
        resumed = client.post(f"/api/v1/checkpoints/{idle['id']}/resume")
        assert resumed.status_code == 200 and resumed.json()["status"] == "running"
