"""The delivery demo: the hospital ward as a saved map with its places, a courier, and orders.

Everything goes through the public API, as a hospital's order system would: import the true
ward map (once, as ``hospital-ward``), add its places (``slamcore.sim.hospital_places``), start
a :class:`~server.features.courier.Courier` in real time, and whenever it has nothing left to
do, order a random delivery between two places.
"""

from __future__ import annotations

import logging
import tempfile
import threading
from pathlib import Path

import httpx
import numpy as np

from server.features.courier import Courier
from slamcore.grid import save_ros_map
from slamcore.sim import hospital_places, make_world

log = logging.getLogger("slam.demo")

MAP_NAME = "hospital-ward"
ORDER_CHECK_S = 5.0


class DeliveryDemo:
    def __init__(self, base_url: str, token: str | None = None, seed: int = 0) -> None:
        self.base_url = base_url.rstrip("/")
        self.token = token
        self.rng = np.random.default_rng(seed)
        self.courier: Courier | None = None
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="delivery-demo", daemon=True)

    def start(self) -> None:
        self._thread.start()

    def stop(self) -> None:
        self._stop.set()
        if self.courier is not None:
            self.courier.stop()
        self._thread.join(10)

    def _run(self) -> None:
        headers = {"Authorization": f"Bearer {self.token}"} if self.token else {}
        try:
            with httpx.Client(base_url=self.base_url, headers=headers, timeout=120) as client:
                map_id = self._ward_map(client)
                self.courier = Courier(self.base_url, map_id, token=self.token, speed=1.0)
                self.courier.start()
                while not self._stop.wait(ORDER_CHECK_S):
                    self._keep_busy(client, map_id)
        except Exception:
            if not self._stop.is_set():
                log.exception("delivery demo stopped")

    def _ward_map(self, client: httpx.Client) -> str:
        existing = [m for m in client.get("/api/v1/maps").json()["maps"] if m["name"] == MAP_NAME]
        if existing:
            map_id = existing[0]["id"]
        else:
            with tempfile.TemporaryDirectory() as folder:
                path = Path(folder) / "ward.yaml"
                save_ros_map(make_world("hospital", seed=0).to_occupancy_grid(), path)
                files = {
                    "yaml_file": ("ward.yaml", path.read_bytes()),
                    "image_file": ("ward.pgm", path.with_suffix(".pgm").read_bytes()),
                }
                response = client.post("/api/v1/maps/import", data={"name": MAP_NAME}, files=files)
                response.raise_for_status()
                map_id = response.json()["id"]
        for place in hospital_places():
            client.put(f"/api/v1/maps/{map_id}/places/{place['name']}", json=place)
        return map_id

    def _keep_busy(self, client: httpx.Client, map_id: str) -> None:
        robot = "/api/v1/fleet/robots/courier-1/state"
        response = client.get(robot)
        if response.status_code != 200:
            return
        state = response.json()
        if state["orderId"] or state["queue"]:
            return
        names = [p["name"] for p in hospital_places()]
        pickup, dropoff = self.rng.choice(names, size=2, replace=False)
        body = {"mapId": map_id, "pickup": str(pickup), "dropoff": str(dropoff),
                "robotId": "courier-1"}  # fmt: skip
        client.post("/api/v1/fleet/deliveries", json=body)
