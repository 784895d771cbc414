"""VDA 5050-shaped orders for a fleet of robots: validation, updates, queues, assignment, state.

An order (VDA 5050 2.0, sec. 6.6) is a graph of ``nodes`` and ``edges`` with ``sequenceId``s
that grow along the way; the ``released`` ones are the base the robot may drive, the rest the
horizon. An update carries the same ``orderId`` and a higher ``orderUpdateId``; it must start at
the last released node of the current base and replaces everything after it (sec. 6.6.3). A
lower ``orderUpdateId`` is stale (409); an equal one is a repeat and changes nothing.

Execution: each robot works its queue first in, first out. For the active order the server
plans a route (:mod:`server.features.places`) from the robot's pose to the next released node
and serves it in the robot's ``state``. The robot drives it and reports the node it reached
(a real robot with ``POST .../progress``; the simulated courier does the same); a robot with a
live session is also taken to have reached a node when its estimated pose comes within the
node's ``allowedDeviationXY``. A report far from the node, or from the session's pose, is
refused. At a node with ``pick`` / ``drop`` actions the robot dwells ``dwell_s`` while the
actions run, then goes on. A ``localizationScore`` below ``min_localization_score`` pauses the
order with an error until the score recovers.

Everything is persisted in SQLite; after a restart an order that was being driven resumes from
its last reached node.
"""

from __future__ import annotations

import math
import threading
import time
from typing import Any

from server.errors import BadInput, Conflict, NotFound, Unprocessable
from server.features import vda
from server.features.places import PlaceBook
from server.sessions.manager import SessionManager
from server.storage.store import Store

OPEN = ("queued", "active", "paused")
DEFAULT_DWELL_S = 5.0
MIN_LOCALIZATION_SCORE = 0.2
#: How far (m) a robot's reported position may be from its session's estimate.
REPORT_TOLERANCE_M = 1.0


class Fleet:
    def __init__(
        self,
        store: Store,
        places: PlaceBook,
        sessions: SessionManager,
        dwell_s: float = DEFAULT_DWELL_S,
        min_localization_score: float = MIN_LOCALIZATION_SCORE,
    ) -> None:
        self.store = store
        self.places = places
        self.sessions = sessions
        self.dwell_s = dwell_s
        self.min_localization_score = min_localization_score
        self._lock = threading.RLock()
        self._changed = threading.Condition(self._lock)
        self.version = 0
        self.robots = {r["robotId"]: r for r in store.list_fleet_robots()}
        self.orders = {o["orderId"]: o for o in store.list_vda_orders()}
        for order in self.orders.values():  # an order being driven resumes from its last node
            if order["status"] == "active":
                order["route"] = []

    # --- robots ----------------------------------------------------------------------

    def register(self, robot_id: str, map_id: str, x: float, y: float, theta: float) -> dict:
        self.places.maps.get(map_id)
        now = time.time()
        with self._lock:
            robot = self.robots.get(robot_id) or {
                "robotId": robot_id,
                "created_at": now,
                "headerId": 0,
                "errors": [],
            }
            robot.update(mapId=map_id, x=x, y=y, theta=theta, updated_at=now)
            self.robots[robot_id] = robot
            self._save(robot)
        return self.state(robot_id)

    def update_position(
        self, robot_id: str, x: float, y: float, theta: float, score: float | None
    ) -> dict[str, Any]:
        """A robot's own position report; its ``localizationScore`` counts when no live session
        gives one."""
        with self._lock:
            robot = self._robot(robot_id, "robot_id")
            robot.update(x=x, y=y, theta=theta, reported_score=score, updated_at=time.time())
            self._save(robot)
        self.tick()
        return self.state(robot_id)

    def _robot(self, robot_id: str, field: str = "robotId") -> dict[str, Any]:
        robot = self.robots.get(robot_id)
        if robot is None:
            raise NotFound(f"no robot {robot_id!r} in the fleet", field)
        return robot

    # --- orders ----------------------------------------------------------------------

    def submit(self, body: dict[str, Any]) -> dict[str, Any]:
        """A new order or an update of one (VDA rules on ``orderUpdateId``)."""
        with self._lock:
            current = self.orders.get(body["orderId"])
            if current is not None:
                return self._update(current, body)
            map_id = self._order_map(body)
            nodes = vda.build_nodes(body, map_id, self.places)
            robot_id = self._assignee(body, map_id, nodes)
            edges = vda.build_edges(body, nodes)
            now = time.time()
            order = {
                "orderId": body["orderId"],
                "orderUpdateId": body["orderUpdateId"],
                "robotId": robot_id,
                "mapId": map_id,
                "status": "queued",
                "created_at": now,
                "updated_at": now,
                "nodes": nodes,
                "edges": edges,
                "route": [],
                "errors": [],
            }
            self.orders[order["orderId"]] = order
            self._save(order)
        self.tick()
        return self.get(order["orderId"])

    def _update(self, order: dict[str, Any], body: dict[str, Any]) -> dict[str, Any]:
        if body["orderUpdateId"] < order["orderUpdateId"]:
            raise Conflict(
                f"stale orderUpdateId {body['orderUpdateId']}: order {order['orderId']} is at "
                f"{order['orderUpdateId']}",
                "orderUpdateId",
            )
        if body["orderUpdateId"] == order["orderUpdateId"]:
            return vda.copy_order(order)  # a repeat (VDA: discard)
        if order["status"] not in OPEN:
            raise Conflict(f"order {order['orderId']} is {order['status']}", "orderId")
        if body.get("robotId") not in (None, order["robotId"]):
            raise BadInput("an update cannot move the order to another robot", "robotId")
        nodes = vda.build_nodes(body, order["mapId"], self.places)
        edges = vda.build_edges(body, nodes)
        base = [n for n in order["nodes"] if n["released"]]
        last = base[-1]
        first = nodes[0]
        if (first["nodeId"], first["sequenceId"]) != (last["nodeId"], last["sequenceId"]):
            raise BadInput(
                f"an update must start at the last released node {last['nodeId']} "
                f"(sequenceId {last['sequenceId']}), got {first['nodeId']} "
                f"(sequenceId {first['sequenceId']})",
                "nodes.0.sequenceId",
            )
        nodes[0] = last  # keeps its progress
        kept = [n for n in order["nodes"] if n["sequenceId"] < last["sequenceId"]]
        kept_edges = [e for e in order["edges"] if e["sequenceId"] < last["sequenceId"]]
        self._set(
            order, orderUpdateId=body["orderUpdateId"], nodes=kept + nodes, edges=kept_edges + edges
        )
        return vda.copy_order(order)

    def _order_map(self, body: dict[str, Any]) -> str:
        map_id = body.get("mapId") or vda.first_map(body)
        if body.get("robotId"):
            robot = self._robot(body["robotId"])
            map_id = map_id or robot["mapId"]
            if map_id != robot["mapId"]:
                raise BadInput(f"robot {robot['robotId']} is on map {robot['mapId']}", "mapId")
        if map_id is None:
            raise BadInput("give mapId, a robotId, or nodePosition.mapId", "mapId")
        self.places.maps.get(map_id)
        return map_id

    def _assignee(self, body: dict[str, Any], map_id: str, nodes: list[dict[str, Any]]) -> str:
        """The named robot, or the idle robot (else any) with the shortest route to the first
        node."""
        if body.get("robotId"):
            return body["robotId"]
        candidates = [r for r in self.robots.values() if r["mapId"] == map_id]
        if not candidates:
            raise Conflict(f"no robot of the fleet is on map {map_id}", "robotId")
        idle = [r for r in candidates if self._queue(r["robotId"]) == []] or candidates
        goal = (nodes[0]["nodePosition"]["x"], nodes[0]["nodePosition"]["y"])
        best, best_length = None, math.inf
        for robot in idle:
            try:
                length = self.places.plan(map_id, (robot["x"], robot["y"]), goal).length_m
            except Unprocessable:
                continue
            if length < best_length:
                best, best_length = robot, length
        if best is None:
            raise Unprocessable("no robot on the map can reach the order's first node", "nodes")
        return best["robotId"]

    def get(self, order_id: str) -> dict[str, Any]:
        with self._lock:
            order = self.orders.get(order_id)
            if order is None:
                raise NotFound(f"no order {order_id!r}", "order_id")
            return vda.copy_order(order)

    def list(self, robot_id: str | None = None) -> list[dict[str, Any]]:
        with self._lock:
            orders = sorted(self.orders.values(), key=lambda o: o["created_at"])
            return [vda.copy_order(o) for o in orders if robot_id in (None, o["robotId"])]

    def cancel(self, order_id: str) -> dict[str, Any]:
        with self._lock:
            order = self.orders.get(order_id)
            if order is None:
                raise NotFound(f"no order {order_id!r}", "order_id")
            if order["status"] not in OPEN:
                raise Conflict(f"order {order_id} is already {order['status']}", "order_id")
            self._set(order, status="cancelled", route=[])
        self.tick()
        return self.get(order_id)

    def pause(self, order_id: str, paused: bool) -> dict[str, Any]:
        with self._lock:
            order = self.orders.get(order_id)
            if order is None:
                raise NotFound(f"no order {order_id!r}", "order_id")
            if order["status"] not in OPEN:
                raise Conflict(f"order {order_id} is {order['status']}", "order_id")
            order["operator_paused"] = paused
            # A resumed order plans afresh from where the robot stands.
            self._set(order, status="paused" if paused else "queued", route=[])
        self.tick()
        return self.get(order_id)

    def _queue(self, robot_id: str) -> list[dict[str, Any]]:
        orders = sorted(self.orders.values(), key=lambda o: o["created_at"])
        return [o for o in orders if o["robotId"] == robot_id and o["status"] in OPEN]

    # --- progress ----------------------------------------------------------------------

    def report(
        self, robot_id: str, node_id: str, sequence_id: int, x: float, y: float, theta: float
    ) -> dict[str, Any]:
        """A robot says it reached a node; refused if its pose is not within the node's
        deviation, or (with a live session) far from the session's estimate."""
        with self._lock:
            robot = self._robot(robot_id)
            session_pose = self._session_pose(robot_id)
            if session_pose is not None:
                gap = math.hypot(session_pose["x"] - x, session_pose["y"] - y)
                if gap > REPORT_TOLERANCE_M:
                    raise Unprocessable(
                        f"reported position is {gap:.2f} m from the session's estimate", "x"
                    )
            robot.update(x=x, y=y, theta=theta, updated_at=time.time())
            self._save(robot)  # a restart plans on from here
            order, node = self._target(robot_id)
            if node is None:
                raise Conflict(f"robot {robot_id} has no node to reach", "lastNodeId")
            if (node["nodeId"], node["sequenceId"]) != (node_id, sequence_id):
                raise BadInput(
                    f"the next node is {node['nodeId']} (sequenceId {node['sequenceId']})",
                    "lastNodeSequenceId" if node["nodeId"] == node_id else "lastNodeId",
                )
            deviation = vda.node_distance(node, x, y)
            allowed = node["nodePosition"]["allowedDeviationXY"]
            if deviation > allowed:
                raise Unprocessable(
                    f"({x:.2f}, {y:.2f}) is {deviation:.2f} m from node {node_id}, more than "
                    f"its allowedDeviationXY {allowed}",
                    "lastNodeId",
                )
            position = node["nodePosition"]
            if position.get("theta") is not None:
                turn = abs(math.remainder(theta - position["theta"], 2.0 * math.pi))
                if turn > position["allowedDeviationTheta"]:
                    raise Unprocessable(
                        f"heading {theta:.2f} rad is {turn:.2f} rad from node {node_id}'s, more "
                        f"than its allowedDeviationTheta {position['allowedDeviationTheta']}",
                        "theta",
                    )
            self._reach(order, node, deviation)
        self.tick()
        return self.state(robot_id)

    def _reach(self, order: dict[str, Any], node: dict[str, Any], deviation: float) -> None:
        node["reached_at"] = time.time()
        node["deviation_m"] = round(deviation, 3)
        for action_id in node["action_status"]:
            node["action_status"][action_id] = "RUNNING"
        self._set(order, route=[])

    def _session_pose(self, robot_id: str) -> dict[str, Any] | None:
        session = None
        for candidate in self.sessions.list_sessions():
            if candidate.robot_id == robot_id and candidate.job_id is None:
                session = candidate
        if session is None:
            return None
        pose = session.pose_dict()
        if pose is None or pose.get("x") is None:
            return None
        return pose

    def _target(self, robot_id: str):
        """The robot's active order and the next released node it has not reached."""
        for order in self._queue(robot_id):
            if order["status"] == "active":
                node = next(
                    (n for n in order["nodes"] if n["released"] and n["reached_at"] is None), None
                )
                return order, node
        return None, None

    # --- the tracker ---------------------------------------------------------------------

    def tick(self) -> None:
        """Advance every robot: localization, dwell at nodes, next node, next order."""
        with self._lock:
            for robot_id in list(self.robots):
                self._advance(self.robots[robot_id])

    def _advance(self, robot: dict[str, Any]) -> None:
        robot_id = robot["robotId"]
        pose = self._session_pose(robot_id)
        score = robot.get("reported_score")
        if pose is not None:
            robot.update(x=pose["x"], y=pose["y"], theta=pose.get("theta") or 0.0)
            # Sessions may carry a score (read defensively: not every engine gives one).
            session_score = pose.get("localization_score", pose.get("localizationScore"))
            score = session_score if isinstance(session_score, int | float) else score
        robot["localizationScore"] = score
        queue = self._queue(robot_id)
        if not queue:
            return
        order = next((o for o in queue if o["status"] in ("active", "paused")), None)
        if order is None:
            order = queue[0]
            if order.get("operator_paused"):
                return
            self._set(order, status="active")
        lost = score is not None and score < self.min_localization_score
        if order["status"] == "paused":
            if order.get("operator_paused") or lost:
                return
            self._set(order, status="active", errors=[])
        if lost:
            error = {
                "errorType": "localizationLost",
                "errorLevel": "WARNING",
                "errorDescription": f"localizationScore {score:.2f} is below "
                f"{self.min_localization_score}",
                "errorReferences": [
                    {"referenceKey": "orderId", "referenceValue": order["orderId"]}
                ],
            }
            self._set(order, status="paused", errors=[error], route=[])
            return
        now = time.time()
        for node in order["nodes"]:  # actions of reached nodes finish after the dwell
            if node["reached_at"] is not None and "RUNNING" in node["action_status"].values():
                if now - node["reached_at"] < self.dwell_s:
                    return  # the robot dwells
                for action_id in node["action_status"]:
                    node["action_status"][action_id] = "FINISHED"
                self._set(order)
        _, node = self._target(robot_id)
        if node is None:
            if all(n["reached_at"] is not None for n in order["nodes"]):
                self._set(order, status="finished", route=[])
                self._advance(robot)
            return  # waiting for an update that releases more nodes
        if (
            pose is not None
            and vda.node_distance(node, pose["x"], pose["y"])
            <= min(0.25, node["nodePosition"]["allowedDeviationXY"])
            and not order["route"]
        ):
            self._reach(order, node, vda.node_distance(node, pose["x"], pose["y"]))
            return
        if not order["route"]:
            goal = (node["nodePosition"]["x"], node["nodePosition"]["y"])
            try:
                route = self.places.plan(order["mapId"], (robot["x"], robot["y"]), goal)
            except Unprocessable as exc:
                error = {
                    "errorType": "noRoute",
                    "errorLevel": "FATAL",
                    "errorDescription": exc.message,
                }
                self._set(order, status="failed", errors=[error], route=[])
                return
            self._set(
                order, route=[[round(float(x), 3), round(float(y), 3)] for x, y in route.waypoints]
            )

    def _set(self, record: dict[str, Any], **changes: Any) -> None:
        record.update(changes, updated_at=time.time())
        self._save(record)

    def _save(self, record: dict[str, Any]) -> None:
        if "orderId" in record:
            self.store.put_vda_order(record)
        else:
            self.store.put_fleet_robot(record)
        self.version += 1
        self._changed.notify_all()

    def wait_changed(self, version: int, timeout: float) -> int:
        """Block until :attr:`version` passes ``version`` (or ``timeout`` s); the new version."""
        with self._lock:
            self._changed.wait_for(lambda: self.version != version, timeout)
            return self.version

    # --- state -------------------------------------------------------------------------

    def state(self, robot_id: str) -> dict[str, Any]:
        """The robot's VDA 5050 ``state``."""
        with self._lock:
            robot = self._robot(robot_id, "robot_id")
            robot["headerId"] = robot.get("headerId", 0) + 1
            queue = self._queue(robot_id)
            order = next((o for o in queue if o["status"] in ("active", "paused")), None)
            return vda.state_message(robot, order, [o for o in queue if o is not order])

    def states(self) -> list[dict[str, Any]]:
        with self._lock:
            return [self.state(robot_id) for robot_id in sorted(self.robots)]
