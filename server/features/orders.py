"""Delivery orders: pick up at one place, drop off at another, tracked from the robot's pose.

Borrowed from VDA 5050 (the AGV fleet interface): an order is a sequence of nodes, the robot
reports progress as the last node it reached, and an order moves on only when its robot is
there. Here the server itself decides "reached": the live session of the order's robot has an
estimated pose within ``tolerance_m`` of the next node. One robot works its orders in the order
they were given (first in, first out); the others wait as ``queued``.

Status: ``queued`` (an earlier order of the robot is open), ``waiting`` (no live session for the
robot), ``to_pickup``, ``to_dropoff``, ``delivered``, ``cancelled``.
"""

from __future__ import annotations

import math
import threading
import time
import uuid
from typing import Any

from server.errors import Conflict, NotFound
from server.sessions.manager import SessionManager
from server.storage.store import Store

OPEN = ("queued", "waiting", "to_pickup", "to_dropoff")
TRACK_PERIOD_S = 0.2


class OrderBook:
    def __init__(self, store: Store, sessions: SessionManager) -> None:
        self.store = store
        self.sessions = sessions
        self._lock = threading.Lock()
        self._orders: dict[str, dict[str, Any]] = {o["id"]: o for o in store.list_orders()}

    def create(self, robot_id: str, pickup: dict, dropoff: dict, tolerance_m: float) -> dict:
        now = time.time()
        nodes = [dict(pickup, kind="pickup", reached_at=None),
                 dict(dropoff, kind="dropoff", reached_at=None)]  # fmt: skip
        order = {
            "id": uuid.uuid4().hex[:12],
            "robot_id": robot_id,
            "status": "queued",
            "created_at": now,
            "updated_at": now,
            "tolerance_m": tolerance_m,
            "nodes": nodes,
            "last_node": None,
            "distance_to_next_m": None,
            "session_id": None,
        }
        with self._lock:
            self._orders[order["id"]] = order
            self.store.put_order(order)
        self.track()
        return self.get(order["id"])

    def get(self, order_id: str) -> dict[str, Any]:
        with self._lock:
            order = self._orders.get(order_id)
            if order is None:
                raise NotFound(f"no order {order_id!r}", "order_id")
            return _copy(order)

    def list(self, robot_id: str | None = None) -> list[dict[str, Any]]:
        with self._lock:
            orders = sorted(self._orders.values(), key=lambda o: o["created_at"])
            return [_copy(o) for o in orders if robot_id is None or o["robot_id"] == robot_id]

    def cancel(self, order_id: str) -> dict[str, Any]:
        with self._lock:
            order = self._orders.get(order_id)
            if order is None:
                raise NotFound(f"no order {order_id!r}", "order_id")
            if order["status"] not in OPEN:
                raise Conflict(f"order {order_id} is already {order['status']}", "order_id")
            self._set(order, status="cancelled", distance_to_next_m=None)
        self.track()
        return self.get(order_id)

    def track(self) -> None:
        """Advance every open order from its robot's latest pose (cheap: no engine access)."""
        live: dict[str, Any] = {}
        for session in self.sessions.list_sessions():
            if session.job_id is None:
                live[session.robot_id] = session  # newest session of a robot wins
        with self._lock:
            busy: set[str] = set()
            for order in sorted(self._orders.values(), key=lambda o: o["created_at"]):
                if order["status"] not in OPEN:
                    continue
                robot_id = order["robot_id"]
                if robot_id in busy:
                    if order["status"] != "queued":
                        self._set(order, status="queued")
                    continue
                busy.add(robot_id)
                self._advance(order, live.get(robot_id))

    def _advance(self, order: dict[str, Any], session) -> None:
        if session is None:
            if order["status"] != "waiting":
                self._set(order, status="waiting", session_id=None)
            return
        pose = session.pose_dict()
        nodes = order["nodes"]
        index = next((i for i, node in enumerate(nodes) if node["reached_at"] is None), None)
        changes: dict[str, Any] = {"session_id": session.id}
        status = "to_pickup" if index == 0 else "to_dropoff"
        if pose is not None and pose["x"] is not None and pose["y"] is not None:
            node = nodes[index]
            distance = math.hypot(pose["x"] - node["x"], pose["y"] - node["y"])
            if distance <= order["tolerance_m"]:
                node["reached_at"] = time.time()
                changes["last_node"] = node["name"]
                if index == len(nodes) - 1:
                    self._set(order, status="delivered", distance_to_next_m=None, **changes)
                    return
                status = "to_dropoff"
                following = nodes[index + 1]
                distance = math.hypot(pose["x"] - following["x"], pose["y"] - following["y"])
            changes["distance_to_next_m"] = round(distance, 3)
        if status != order["status"] or changes.get("last_node"):
            self._set(order, status=status, **changes)
        else:
            order.update(changes)

    def _set(self, order: dict[str, Any], **changes: Any) -> None:
        order.update(changes, updated_at=time.time())
        self.store.put_order(order)


def _copy(order: dict[str, Any]) -> dict[str, Any]:
    return dict(order, nodes=[dict(node) for node in order["nodes"]])
