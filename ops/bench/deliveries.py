"""Deliveries end to end: the simulated courier works N random orders in the hospital ward.

Usage: ``NUMBA_CACHE_DIR=.venv/numba-cache .venv/bin/python ops/bench/deliveries.py
[--orders 10] [--seed 13] [--dwell 0.3]``

A real server (uvicorn on loopback, its own temporary data folder) gets the true ward map and
its places over the API; a :class:`server.features.courier.Courier` localizes in it and drives
every order as fast as the server answers (the test ``tests/test_courier.py`` runs the same).
Prints the orders finished, simulated and wall time, and the distance of the true pose from
each node when the courier reported it (``allowedDeviationXY`` is 0.5 m).
"""

from __future__ import annotations

import argparse
import os
import platform
import socket
import tempfile
import threading
import time
from pathlib import Path

import httpx
import numpy as np
import uvicorn

from server.app import create_app
from server.features.courier import Courier
from server.settings import Settings
from slamcore.grid import save_ros_map
from slamcore.sim import DriveLimits, hospital_places, make_world

BRISK = DriveLimits(max_speed=1.2, max_accel=1.0, max_yaw_rate=1.5, max_yaw_accel=3.0)


def _serve(data: Path, dwell_s: float):
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        port = sock.getsockname()[1]
    settings = Settings(
        host="127.0.0.1",
        port=port,
        data_dir=data,
        viser_enabled=False,
        checkpoint_interval_s=0.0,
        order_dwell_s=dwell_s,
    )
    app = create_app(settings)
    server = uvicorn.Server(uvicorn.Config(app, host="127.0.0.1", port=port, log_level="warning"))
    threading.Thread(target=server.run, daemon=True).start()
    while not (server.started and app.state.ready.is_set()):
        time.sleep(0.05)
    return server, f"http://127.0.0.1:{port}"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--orders", type=int, default=10)
    parser.add_argument("--seed", type=int, default=13)
    parser.add_argument("--dwell", type=float, default=0.3)
    args = parser.parse_args()
    print(f"machine: {platform.machine()}, {os.cpu_count()} CPUs, {platform.python_version()}")
    with tempfile.TemporaryDirectory() as folder:
        server, url = _serve(Path(folder) / "data", args.dwell)
        client = httpx.Client(base_url=url, timeout=120)
        save_ros_map(make_world("hospital", seed=0).to_occupancy_grid(), Path(folder) / "w.yaml")
        files = {
            "yaml_file": ("w.yaml", (Path(folder) / "w.yaml").read_bytes()),
            "image_file": ("w.pgm", (Path(folder) / "w.pgm").read_bytes()),
        }
        map_id = client.post("/api/v1/maps/import", data={"name": "ward"}, files=files).json()["id"]
        for place in hospital_places():
            client.post(f"/api/v1/maps/{map_id}/places", json=place).raise_for_status()
        courier = Courier(url, map_id, speed=None, limits=BRISK)
        courier.start()
        while not client.get("/api/v1/fleet/robots").json()["robots"]:
            time.sleep(0.2)
        names = [p["name"] for p in hospital_places()]
        rng = np.random.default_rng(args.seed)
        started = time.perf_counter()
        for _ in range(args.orders):
            pickup, dropoff = rng.choice(names, size=2, replace=False)
            body = {"mapId": map_id, "pickup": str(pickup), "dropoff": str(dropoff)}
            client.post("/api/v1/fleet/deliveries", json=body).raise_for_status()
        while True:
            statuses = [o["status"] for o in client.get("/api/v1/fleet/orders").json()["orders"]]
            if all(s in ("finished", "failed", "cancelled") for s in statuses) or courier.error:
                break
            time.sleep(0.5)
        wall = time.perf_counter() - started
        courier.stop()
        server.should_exit = True
        errors = np.array([a["true_error_m"] for a in courier.arrivals])
        print(
            {
                "orders_finished": statuses.count("finished"),
                "orders": args.orders,
                "nodes_reached": len(courier.arrivals),
                "sim_time_s": round(courier.sim_elapsed_s, 1),
                "wall_time_s": round(wall, 1),
                "true_deviation_mean_m": round(float(errors.mean()), 3) if errors.size else None,
                "true_deviation_max_m": round(float(errors.max()), 3) if errors.size else None,
                "courier_error": courier.error,
            }
        )


if __name__ == "__main__":
    main()
