"""Delivery orders: a robot's order advances from pickup to drop-off as its pose gets there."""

from __future__ import annotations

import json
import time

from websockets.sync.client import connect

from tests.server_fixtures import FAST_CONFIG, LASER, running_server, simulated_drive


def _order_status(client, order_id, wanted, timeout=10.0):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        order = client.get(f"/api/v1/orders/{order_id}").json()
        if order["status"] == wanted:
            return order
        time.sleep(0.1)
    raise AssertionError(f"order stayed {order['status']}, wanted {wanted}: {order}")


def test_order_goes_from_pickup_to_delivered_along_the_drive_and_survives_restart(tmp_path):
    drive = list(simulated_drive(120))
    odometry = [body for kind, body in drive if kind == "odometry"]
    start, end = odometry[0], odometry[-1]
    tokens = {"operator_tokens": ["op"], "robot_tokens": {"cart-7": "cart-token"}}
    with running_server(tmp_path, token="op", **tokens) as server, server.client() as client:
        pickup = {"name": "pharmacy", "x": start["x"], "y": start["y"]}
        dropoff = {"name": "ward-3", "x": end["x"], "y": end["y"]}
        body = {"robot_id": "cart-7", "pickup": pickup, "dropoff": dropoff, "tolerance_m": 0.3}
        first = client.post("/api/v1/orders", json=body).json()
        second = client.post("/api/v1/orders", json=body).json()
        assert first["status"] == "waiting" and second["status"] == "queued"
        session = client.post(
            "/api/v1/sessions", json={"robot_id": "cart-7", "laser": LASER, "config": FAST_CONFIG}
        ).json()["id"]
        _order_status(client, first["id"], "to_pickup")
        with connect(f"{server.ws_url}/api/v1/sessions/{session}/ingest?token=cart-token") as ws:
            for index, (kind, message) in enumerate(drive):
                ws.send(json.dumps({"type": kind, **message}))
                if kind == "scan":
                    ws.recv(timeout=30)
                if index == 8:
                    order = _order_status(client, first["id"], "to_dropoff")
                    assert order["last_node"] == "pharmacy"
                    assert order["distance_to_next_m"] > 1.0
        delivered = _order_status(client, first["id"], "delivered")
        assert [n["reached_at"] is not None for n in delivered["nodes"]] == [True, True]
        _order_status(client, second["id"], "to_pickup")  # next in line once the first is done
        with server.client("cart-token") as robot:
            mine = robot.get("/api/v1/orders").json()["orders"]
            assert {o["id"] for o in mine} == {first["id"], second["id"]}
            assert robot.post(f"/api/v1/orders/{second['id']}/cancel").status_code == 403
        assert client.post(f"/api/v1/orders/{second['id']}/cancel").json()["status"] == "cancelled"
        assert client.post(f"/api/v1/orders/{second['id']}/cancel").status_code == 409
        bad = dict(body, pickup={"name": "../x", "x": 0, "y": 0})
        assert client.post("/api/v1/orders", json=bad).status_code == 422
    with running_server(tmp_path, token="op", **tokens) as server, server.client() as client:
        orders = {o["id"]: o["status"] for o in client.get("/api/v1/orders").json()["orders"]}
        assert orders == {first["id"]: "delivered", second["id"]: "cancelled"}
