"""Request schemas and the OpenAPI document: strict numbers, documented error statuses."""

from __future__ import annotations

import pytest

from tests.server_fixtures import FAST_CONFIG, LASER, running_server


@pytest.fixture(scope="module")
def server(tmp_path_factory):
    with running_server(tmp_path_factory.mktemp("schema")) as running:
        yield running


@pytest.fixture
def client(server):
    with server.client() as http:
        yield http


@pytest.fixture
def session_id(client):
    body = {"robot_id": "strict", "laser": LASER, "config": FAST_CONFIG}
    session = client.post("/api/v1/sessions", json=body).json()["id"]
    yield session
    client.delete(f"/api/v1/sessions/{session}")


@pytest.mark.parametrize(
    ("route", "body", "field"),
    [
        ("odometry", {"timestamp": True, "x": 0, "y": 0, "theta": 0}, "timestamp"),
        ("odometry", {"timestamp": 1.0, "x": 0, "y": False, "theta": 0}, "y"),
        ("imu", {"timestamp": 1.0, "gyro_z": True}, "gyro_z"),
        ("scans", {"timestamp": 1.0, "ranges": [1.0] * 180 + [True]}, "ranges.180"),
        ("odometry", {"timestamp": 1.0, "x": "1.5", "y": 0, "theta": 0}, "x"),
    ],
)
def test_booleans_and_strings_in_number_fields_are_422_naming_the_field(
    client, session_id, route, body, field
):
    response = client.post(f"/api/v1/sessions/{session_id}/{route}", json=body)
    assert response.status_code == 422, response.text
    assert response.json()["field"].endswith(field)  # e.g. "OdometryIn.timestamp"


def test_integers_still_count_as_numbers(client, session_id):
    body = {"timestamp": 100, "x": 0, "y": 0, "theta": 0}
    response = client.post(f"/api/v1/sessions/{session_id}/odometry", json=body)
    assert response.status_code == 200, response.text
