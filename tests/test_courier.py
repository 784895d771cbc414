"""The simulated courier delivers 10 random orders in a row through the fleet API (issue 13)."""

from __future__ import annotations

import time

import numpy as np

from server.features.courier import Courier
from slamcore.sim import DriveLimits, hospital_places
from tests.delivery_fixtures import add_places, import_hospital
from tests.server_fixtures import running_server

ORDERS = 10
#: A brisk robot keeps the simulated time, and so the test, short.
BRISK = DriveLimits(max_speed=1.2, max_accel=1.0, max_yaw_rate=1.5, max_yaw_accel=3.0)


def test_courier_delivers_ten_random_orders_within_the_allowed_deviation(tmp_path):
    with running_server(tmp_path / "data", order_dwell_s=0.3) as server, server.client() as client:
        map_id = import_hospital(client, tmp_path)
        add_places(client, map_id)
        courier = Courier(server.url, map_id, speed=None, limits=BRISK)
        courier.start()
        try:
            deadline = time.monotonic() + 60
            while client.get("/api/v1/fleet/robots").json()["robots"] == []:
                assert time.monotonic() < deadline and courier.error is None, courier.error
                time.sleep(0.2)
            names = [p["name"] for p in hospital_places()]
            rng = np.random.default_rng(13)
            order_ids = []
            for _ in range(ORDERS):
                pickup, dropoff = rng.choice(names, size=2, replace=False)
                body = {"mapId": map_id, "pickup": str(pickup), "dropoff": str(dropoff)}
                response = client.post("/api/v1/fleet/deliveries", json=body)
                assert response.status_code == 201, response.text
                assert response.json()["robotId"] == "courier-1"
                order_ids.append(response.json()["orderId"])
            deadline = time.monotonic() + 900
            while True:
                orders = client.get("/api/v1/fleet/orders").json()["orders"]
                statuses = [o["status"] for o in orders]
                if statuses == ["finished"] * ORDERS:
                    break
                assert "failed" not in statuses, orders
                assert courier.error is None, courier.error
                assert time.monotonic() < deadline, (statuses, courier.arrivals[-3:])
                time.sleep(0.5)
        finally:
            courier.stop()
        assert [o["orderId"] for o in orders] == order_ids
        assert len(courier.arrivals) == 2 * ORDERS
        for arrival in courier.arrivals:
            assert arrival["true_error_m"] <= arrival["allowedDeviationXY"], arrival
        # The simulator really drove it: the true poses at the nodes lie far apart.
        stops = np.array([a["true_pose"] for a in courier.arrivals])
        assert np.hypot(*np.diff(stops, axis=0).T).sum() > 100.0
        for order in orders:
            assert all(n["reached_at"] is not None for n in order["nodes"])
            assert [a["actionType"] for n in order["nodes"] for a in n["actions"]] == [
                "pick",
                "drop",
            ]
