"""Bearer-token roles, the loopback rule, and the settings they come from."""

from __future__ import annotations

import json

import pytest
from websockets.sync.client import connect

from server.app import create_app
from server.settings import Settings
from tests.server_fixtures import FAST_CONFIG, LASER, N_BEAMS, running_server

TOKENS = {
    "viewer_tokens": ["view-token"],
    "operator_tokens": ["op-token"],
    "robot_tokens": {"robot-a": "robot-a-token", "robot-b": "robot-b-token"},
}


@pytest.fixture(scope="module")
def server(tmp_path_factory):
    with running_server(tmp_path_factory.mktemp("auth"), **TOKENS) as running:
        yield running


@pytest.fixture(scope="module")
def session_a(server):
    with server.client("op-token") as operator:
        body = {"robot_id": "robot-a", "laser": LASER, "config": FAST_CONFIG}
        response = operator.post("/api/v1/sessions", json=body)
        assert response.status_code == 201
        return response.json()["id"]


def _scan(t):
    return {"timestamp": t, "ranges": [2.0] * N_BEAMS}


def test_no_token_is_401_and_public_routes_stay_open(server):
    with server.client() as anonymous:
        assert anonymous.get("/api/v1/sessions").status_code == 401
        assert anonymous.get("/api/v1/maps").status_code == 401
        assert (
            anonymous.get("/api/v1/sessions", headers={"Authorization": "Bearer x"}).status_code
            == 401
        )
        assert anonymous.get("/healthz").status_code == 200
        assert anonymous.get("/api/v1/config").json()["auth_required"] is True


def test_viewer_reads_but_cannot_operate_or_ingest(server, session_a):
    with server.client("view-token") as viewer:
        assert viewer.get("/api/v1/sessions").status_code == 200
        assert viewer.get(f"/api/v1/sessions/{session_a}/pose").status_code == 200
        assert viewer.get("/api/v1/maps").status_code == 200
        assert viewer.post("/api/v1/sessions", json={"robot_id": "x"}).status_code == 403
        assert viewer.delete(f"/api/v1/sessions/{session_a}").status_code == 403
        assert viewer.post(f"/api/v1/sessions/{session_a}/scans", json=_scan(1)).status_code == 403
        assert viewer.post("/api/v1/jobs", json={"log": "x.log"}).status_code == 403
    with connect(f"{server.ws_url}/api/v1/sessions/{session_a}/stream?token=view-token") as ws:
        assert json.loads(ws.recv(timeout=10))["type"] == "status"


def test_robot_ingests_only_into_its_own_session(server, session_a):
    with server.client("robot-a-token") as robot_a:
        response = robot_a.post(f"/api/v1/sessions/{session_a}/scans?wait=true", json=_scan(1))
        assert response.status_code == 200
        assert robot_a.get(f"/api/v1/sessions/{session_a}/pose").status_code == 200
        assert robot_a.get("/api/v1/maps").status_code == 403
        assert robot_a.post("/api/v1/sessions", json={"robot_id": "robot-b"}).status_code == 403
    with server.client("robot-b-token") as robot_b:
        response = robot_b.post(f"/api/v1/sessions/{session_a}/scans", json=_scan(2))
        assert response.status_code == 403
        # A session that does not exist answers the same: a robot token cannot probe ids.
        missing = robot_b.post("/api/v1/sessions/no-such-session/scans", json=_scan(2))
        assert (missing.status_code, missing.json()) == (403, response.json())
        missing = robot_b.get("/api/v1/sessions/no-such-session/pose")
        assert missing.status_code == 403
        assert robot_b.get("/api/v1/sessions").json() == {"sessions": []}
        own = robot_b.post("/api/v1/sessions", json={"robot_id": "robot-b", "config": FAST_CONFIG})
        assert own.status_code == 201
    url = f"{server.ws_url}/api/v1/sessions/{session_a}/ingest"
    with connect(f"{url}?token=robot-b-token") as intruder:
        with pytest.raises(Exception) as excinfo:
            intruder.recv(timeout=10)
        assert "1008" in str(excinfo.value)
    with connect(url, additional_headers={"Authorization": "Bearer robot-a-token"}) as robot:
        robot.send(json.dumps({"type": "scan", "id": 7, **_scan(3)}))
        assert json.loads(robot.recv(timeout=30))["type"] == "pose"


def test_operator_does_everything(server, session_a):
    with server.client("op-token") as operator:
        assert operator.get("/api/v1/sessions").status_code == 200
        response = operator.post(f"/api/v1/sessions/{session_a}/scans?wait=true", json=_scan(4))
        assert response.status_code == 200
        assert operator.get("/api/v1/jobs").status_code == 200


def test_non_loopback_without_tokens_refuses_to_start(tmp_path):
    with pytest.raises(ValueError, match="refusing"):
        create_app(Settings(host="0.0.0.0", data_dir=tmp_path))
    create_app(Settings(host="0.0.0.0", data_dir=tmp_path, operator_tokens=["t"]))
    create_app(Settings(host="127.0.0.1", data_dir=tmp_path))
    create_app(Settings(host="::1", data_dir=tmp_path))


def test_settings_read_slam_environment_variables(monkeypatch, tmp_path):
    monkeypatch.setenv("SLAM_PORT", "9123")
    monkeypatch.setenv("SLAM_VIEWER_TOKENS", "a,b")
    monkeypatch.setenv("SLAM_OPERATOR_TOKENS", '["op"]')
    monkeypatch.setenv("SLAM_ROBOT_TOKENS", "robot-1=tok1,robot-2=tok2")
    monkeypatch.setenv("SLAM_BODY_LIMIT_BYTES", "4096")
    settings = Settings()
    assert settings.port == 9123 and settings.viewer_tokens == ["a", "b"]
    assert settings.operator_tokens == ["op"] and settings.body_limit_bytes == 4096
    assert settings.robot_tokens == {"robot-1": "tok1", "robot-2": "tok2"}
    monkeypatch.setenv("SLAM_ROBOT_TOKENS", "no-equals-sign")
    with pytest.raises(ValueError):
        Settings()


def test_slam_serve_refuses_a_public_address_without_tokens(monkeypatch, tmp_path):
    from typer.testing import CliRunner

    from server.cli import _register_server_commands
    from slamcore.cli import app

    for name in ("SLAM_VIEWER_TOKENS", "SLAM_OPERATOR_TOKENS", "SLAM_ROBOT_TOKENS"):
        monkeypatch.delenv(name, raising=False)
    _register_server_commands()
    result = CliRunner().invoke(app, ["serve", "--host", "0.0.0.0", "--data-dir", str(tmp_path)])
    assert result.exit_code == 1 and "refusing" in result.output


def test_metrics_need_a_reading_token_when_tokens_are_set(server):
    with server.client() as anonymous:
        assert anonymous.get("/metrics").status_code == 401
    with server.client("robot-a-token") as robot:
        assert robot.get("/metrics").status_code == 403  # the series name every session
    with server.client("view-token") as viewer:
        response = viewer.get("/metrics")
        assert response.status_code == 200 and "slam_sessions" in response.text


def _close_code(url: str) -> int:
    with connect(url) as socket:
        with pytest.raises(Exception) as excinfo:
            socket.recv(timeout=10)
    return excinfo.value.rcvd.code


@pytest.mark.parametrize("route", ["ingest", "stream"])
def test_websocket_close_codes_do_not_reveal_to_strangers_whether_a_session_exists(
    server, session_a, route
):
    unknown = f"{server.ws_url}/api/v1/sessions/{'0' * 12}/{route}"
    known = f"{server.ws_url}/api/v1/sessions/{session_a}/{route}"
    # No token, or another robot's token: the same answer for a live and an unknown id.
    assert _close_code(unknown) == _close_code(known) == 1008
    assert _close_code(f"{unknown}?token=robot-b-token") == 1008
    assert _close_code(f"{known}?token=robot-b-token") == 1008
    # A viewer or operator may list the sessions anyway: it is told the id is unknown.
    assert _close_code(f"{unknown}?token=op-token") == 4404
