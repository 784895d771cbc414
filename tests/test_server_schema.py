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


DOCUMENTED_ERRORS = {
    ("post", "/api/v1/sessions"): {"400", "404", "413", "422", "503"},
    ("delete", "/api/v1/sessions/{session_id}"): {"400", "404", "409", "422"},
    ("post", "/api/v1/sessions/{session_id}/scans"): {"400", "404", "409", "413", "422", "503"},
    ("post", "/api/v1/sessions/{session_id}/odometry"): {"400", "404", "409", "413", "503"},
    ("post", "/api/v1/checkpoints/{session_id}/resume"): {"400", "404", "503"},
    ("post", "/api/v1/maps"): {"400", "404", "409", "413", "422"},
    ("post", "/api/v1/maps/import"): {"400", "409", "413", "422"},
    ("get", "/api/v1/maps/{map_id}.pgm"): {"404"},
    ("post", "/api/v1/jobs"): {"400", "404", "413", "422"},
    ("post", "/api/v1/jobs/upload"): {"400", "413", "422"},
    ("post", "/api/v1/jobs/{job_id}/cancel"): {"404", "409"},
    ("post", "/api/v1/orders/{order_id}/cancel"): {"404", "409"},
    ("post", "/api/v1/maps/{map_id}/plan"): {"400", "404", "422"},
    ("post", "/api/v1/sessions/{session_id}/plan"): {"400", "404", "409", "422"},
    ("post", "/api/v1/maps/{map_id}/places"): {"400", "404", "409", "422"},
    ("post", "/api/v1/maps/{map_id}/zones"): {"400", "404", "422"},
    ("post", "/api/v1/fleet/orders"): {"400", "404", "409", "422"},
    ("post", "/api/v1/fleet/deliveries"): {"400", "404", "409", "422"},
    ("post", "/api/v1/fleet/robots/{robot_id}/progress"): {"400", "404", "409", "422"},
    ("post", "/api/v1/fleet/orders/{order_id}/cancel"): {"404", "409"},
    ("get", "/readyz"): {"503"},
}


def test_openapi_documents_the_error_statuses_each_route_answers(client):
    paths = client.get("/openapi.json").json()["paths"]
    for (method, path), codes in DOCUMENTED_ERRORS.items():
        documented = set(paths[path][method]["responses"])
        assert codes <= documented, (method, path, codes - documented)
    public = {"/healthz", "/readyz", "/metrics", "/api/v1/config"}
    for path, operations in paths.items():
        for method, operation in operations.items():
            if path not in public:
                assert {"401", "403"} <= set(operation["responses"]), (method, path)
