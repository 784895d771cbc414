"""A simulated delivery robot that takes its orders from the fleet API, like a real one would.

It drives the ``slamcore.sim`` world whose true map is the saved map ``map_id``, localizes in
that map through a localization session (the public ingest WebSocket), and works its orders:

1. read its VDA state (``GET /fleet/robots/{id}/state``): the route to its next node;
2. drive the route with pure pursuit on its own estimated pose
   (:class:`slamcore.sim.driver.EstimateDriver`) while the simulator moves it;
3. stopped at the route's end, report the node (``POST .../progress``); the server checks the
   report against the node and the session's pose, runs the node's actions (the robot dwells
   meanwhile), and serves the route to the next node, or the next order.

Every scan waits for its pose, so the simulation runs as fast as the server localizes
(``speed=None``) or paced to ``speed`` times real time. :attr:`Courier.arrivals` keeps, for
each node reached, its distance from the *true* pose, to check ``allowedDeviationXY``.
"""

from __future__ import annotations

import json
import logging
import math
import threading
import time
from dataclasses import replace
from typing import Any

import httpx
from websockets.sync.client import connect

from server.features.demo import message_json
from slamcore.sim import LIDAR_PRESETS, DriveLimits, Simulator, make_world
from slamcore.sim.driver import EstimateDriver

log = logging.getLogger("slam.courier")

POLL_PERIOD_S = 0.5  # simulated seconds between two reads of the robot's state
DRIVE_FOR_S = 7 * 24 * 3600.0
#: The courier's LiDAR: a SICK LMS-class 180-beam scanner at 5 Hz keeps localization cheap.
COURIER_LIDAR = replace(LIDAR_PRESETS["sick_lms"], rate_hz=5.0)


class Courier:
    """Runs one simulated delivery robot in a background thread until :meth:`stop`."""

    def __init__(
        self,
        base_url: str,
        map_id: str,
        robot_id: str = "courier-1",
        token: str | None = None,
        world: str = "hospital",
        speed: float | None = 1.0,
        limits: DriveLimits | None = None,
        seed: int = 0,
    ) -> None:
        self.base_url = base_url.rstrip("/")
        self.map_id = map_id
        self.robot_id = robot_id
        self.token = token
        self.world_name = world
        self.speed = speed
        self.limits = limits or DriveLimits()
        self.seed = seed
        self.arrivals: list[dict[str, Any]] = []
        self.sim_elapsed_s = 0.0  # simulated time driven so far
        self.error: str | None = None
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name=f"courier-{robot_id}", daemon=True)

    def start(self) -> None:
        self._thread.start()

    def stop(self) -> None:
        self._stop.set()
        self._thread.join(10)

    def _run(self) -> None:
        try:
            self._drive()
        except Exception as exc:
            if not self._stop.is_set():
                self.error = repr(exc)
                log.exception("courier %s stopped", self.robot_id)

    def _drive(self) -> None:
        world = make_world(self.world_name, seed=self.seed)
        driver = EstimateDriver(self.limits)
        sim = Simulator(
            world, lidar=COURIER_LIDAR, seed=self.seed, limits=self.limits, driver=driver
        )
        x, y, theta = world.start_pose()
        headers = {"Authorization": f"Bearer {self.token}"} if self.token else {}
        with httpx.Client(base_url=self.base_url, headers=headers, timeout=60) as client:
            robot = {"robotId": self.robot_id, "mapId": self.map_id, "x": x, "y": y, "theta": theta}
            client.post("/api/v1/fleet/robots", json=robot).raise_for_status()
            session = client.post(
                "/api/v1/sessions",
                json={
                    "robot_id": self.robot_id,
                    "mode": "localization",
                    "map_id": self.map_id,
                    "laser": sim.laser_spec.to_dict(),
                    "initial_pose": {"x": x, "y": y, "theta": theta},
                },
            )
            session.raise_for_status()
            url = self.base_url.replace("http", "ws", 1)
            url += f"/api/v1/sessions/{session.json()['id']}/ingest"
            if self.token:
                url += f"?token={self.token}"
            with connect(url, max_size=None) as socket:
                self._loop(sim, driver, client, socket)

    def _loop(self, sim: Simulator, driver: EstimateDriver, client, socket) -> None:
        target: tuple | None = None  # (nodeId, sequenceId, orderId, nodePosition)
        next_poll = 0.0
        last_odom = None
        wall_start = time.monotonic()
        first_time = None
        for event in sim.stream(duration_s=DRIVE_FOR_S):
            if self._stop.is_set():
                return
            message = event.message
            if event.kind == "odom":
                last_odom = message
                continue
            if event.kind != "scan":
                continue  # the courier sends wheel odometry with each scan, no IMU
            first_time = message.timestamp if first_time is None else first_time
            elapsed = message.timestamp - first_time
            self.sim_elapsed_s = elapsed
            if self.speed:
                delay = wall_start + elapsed / self.speed - time.monotonic()
                if delay > 0 and self._stop.wait(delay):
                    return
            if last_odom is not None:
                socket.send(json.dumps(message_json(last_odom)))
            socket.send(json.dumps(message_json(message)))
            reply = self._pose_reply(socket)
            if reply is not None and reply.get("x") is not None:
                odom = event.odom_pose
                driver.correct(
                    (reply["x"], reply["y"], reply["theta"]), (odom.x, odom.y, odom.theta)
                )
            if elapsed < next_poll:
                continue
            next_poll = elapsed + POLL_PERIOD_S
            target = self._follow(client, driver, target, event.true_pose)

    def _pose_reply(self, socket) -> dict[str, Any] | None:
        while True:
            reply = json.loads(socket.recv(timeout=60))
            if reply.get("type") == "pose":
                return reply
            if reply.get("type") == "dropped":
                return None
            if reply.get("type") == "error":
                log.warning("server refused a courier message: %s", reply.get("message"))
                return None

    def _follow(self, client, driver: EstimateDriver, target, true_pose):
        """One look at the robot's state: take a new route, or report the node reached."""
        if target is not None and driver.arrived:
            x, y, theta = driver.estimate()
            report = {
                "lastNodeId": target[0],
                "lastNodeSequenceId": target[1],
                "x": x,
                "y": y,
                "theta": theta,
            }
            response = client.post(f"/api/v1/fleet/robots/{self.robot_id}/progress", json=report)
            if response.status_code == 200:
                node_x, node_y = target[3]["x"], target[3]["y"]
                self.arrivals.append(
                    {
                        "orderId": target[2],
                        "nodeId": target[0],
                        "sequenceId": target[1],
                        "allowedDeviationXY": target[3]["allowedDeviationXY"],
                        "estimate_error_m": math.hypot(x - node_x, y - node_y),
                        "true_error_m": math.hypot(true_pose.x - node_x, true_pose.y - node_y),
                        "true_pose": (true_pose.x, true_pose.y),
                    }
                )
            else:
                log.warning("progress refused: %s", response.text)
            driver.clear()
            return None
        state = client.get(f"/api/v1/fleet/robots/{self.robot_id}/state").json()
        if not state["route"] or not state["nodeStates"] or state["paused"]:
            if state["paused"]:
                driver.clear()
                return None
            return target
        node = state["nodeStates"][0]
        if target is None or (node["nodeId"], node["sequenceId"]) != target[:2]:
            driver.set_route(state["route"])
            return (node["nodeId"], node["sequenceId"], state["orderId"], node["nodePosition"])
        return target
