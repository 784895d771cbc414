"""VDA 5050 (2.0) documents of the fleet: orders checked and resolved on a map, and robot state.

Pure functions of plain dicts; :mod:`server.features.fleet` keeps them and runs the robots.
"""

from __future__ import annotations

import math
import uuid
from datetime import UTC, datetime
from typing import Any

from server.errors import BadInput, NotFound
from server.features.places import PlaceBook


def build_nodes(body: dict[str, Any], map_id: str, places: PlaceBook) -> list[dict[str, Any]]:
    """The order's nodes checked and resolved: growing ``sequenceId``s, the base before the
    horizon, positions on the map (a ``place`` becomes its pose), actions with ids."""
    nodes, previous, seen_unreleased = [], -1, False
    for i, node in enumerate(body["nodes"]):
        if node["sequenceId"] <= previous:
            raise BadInput(
                f"nodes[{i}].sequenceId {node['sequenceId']} goes backwards (after {previous})",
                f"nodes.{i}.sequenceId",
            )
        previous = node["sequenceId"]
        if node["released"] and seen_unreleased:
            raise BadInput("a released node follows an unreleased one", f"nodes.{i}.released")
        seen_unreleased |= not node["released"]
        position = dict(node.get("nodePosition") or {})
        if node.get("place"):
            try:
                place = places.place(map_id, node["place"])
            except NotFound:
                raise NotFound(
                    f"map {map_id} has no place {node['place']!r}", f"nodes.{i}.place"
                ) from None
            position = {
                "x": place["x"],
                "y": place["y"],
                "theta": place["theta"],
                "mapId": map_id,
                "allowedDeviationTheta": 3.15,
                "allowedDeviationXY": node.get("allowed", 0.5),
            }
        elif not position:
            raise BadInput(f"nodes[{i}] needs nodePosition or place", f"nodes.{i}")
        if position.get("mapId") != map_id:
            raise BadInput(
                f"nodes[{i}] is on map {position.get('mapId')}, the order on {map_id}",
                f"nodes.{i}.nodePosition.mapId",
            )
        meta = places.maps.get(map_id)
        try:
            places.check_on_map(meta, position["x"], position["y"], "")
        except BadInput as exc:
            raise BadInput(exc.message, f"nodes.{i}.nodePosition") from None
        actions = [
            {
                "actionId": a.get("actionId") or f"{node['nodeId']}-{a['actionType']}-{k}",
                "actionType": a["actionType"],
                "blockingType": a["blockingType"],
                "actionParameters": a.get("actionParameters", []),
            }
            for k, a in enumerate(node.get("actions", []))
        ]
        nodes.append(
            {
                "nodeId": node["nodeId"],
                "sequenceId": node["sequenceId"],
                "released": node["released"],
                "nodePosition": position,
                "actions": actions,
                "reached_at": None,
                "deviation_m": None,
                "action_status": {a["actionId"]: "WAITING" for a in actions},
            }
        )
    return nodes


def build_edges(body: dict[str, Any], nodes: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """The order's edges checked: growing ``sequenceId``s, each between the ``sequenceId``s of
    the nodes it joins."""
    by_id = {n["nodeId"]: n for n in nodes}
    edges, previous = [], -1
    for i, edge in enumerate(body.get("edges", [])):
        if edge["sequenceId"] <= previous:
            raise BadInput(
                f"edges[{i}].sequenceId {edge['sequenceId']} goes backwards",
                f"edges.{i}.sequenceId",
            )
        previous = edge["sequenceId"]
        for end in ("startNodeId", "endNodeId"):
            if edge[end] not in by_id:
                raise BadInput(f"edges[{i}].{end} {edge[end]!r} is no node", f"edges.{i}.{end}")
        start, end = by_id[edge["startNodeId"]], by_id[edge["endNodeId"]]
        if not start["sequenceId"] < edge["sequenceId"] < end["sequenceId"]:
            raise BadInput(
                f"edges[{i}].sequenceId {edge['sequenceId']} is not between its nodes' "
                f"({start['sequenceId']} and {end['sequenceId']})",
                f"edges.{i}.sequenceId",
            )
        edges.append(dict(edge))
    return edges


def delivery_order(body: dict[str, Any]) -> dict[str, Any]:
    """The VDA order of a delivery between two places: pick at one, drop at the other."""
    deviation = body["allowedDeviationXY"]
    nodes = []
    for k, (place, action) in enumerate(((body["pickup"], "pick"), (body["dropoff"], "drop"))):
        nodes.append(
            {
                "nodeId": place,
                "sequenceId": 2 * k,
                "released": True,
                "place": place,
                "nodePosition": None,
                "actions": [{"actionType": action, "blockingType": "HARD"}],
                "allowed": deviation,
            }
        )
    edge = {
        "edgeId": f"{body['pickup']}-{body['dropoff']}",
        "sequenceId": 1,
        "released": True,
        "startNodeId": body["pickup"],
        "endNodeId": body["dropoff"],
    }
    return {
        "orderId": f"delivery-{uuid.uuid4().hex[:10]}",
        "orderUpdateId": 0,
        "robotId": body.get("robotId"),
        "mapId": body["mapId"],
        "nodes": nodes,
        "edges": [edge],
    }


def state_message(
    robot: dict[str, Any], order: dict[str, Any] | None, queue: list[dict[str, Any]]
) -> dict[str, Any]:
    """The VDA 5050 ``state`` of a robot working ``order`` (or none), with ``queue`` behind it,
    plus this server's ``route`` (to the next node) and ``queue`` (order ids)."""
    nodes = order["nodes"] if order else []
    reached = [n for n in nodes if n["reached_at"] is not None]
    last = reached[-1] if reached else None
    last_sequence = last["sequenceId"] if last else 0
    running = order is not None and any("RUNNING" in n["action_status"].values() for n in nodes)
    score = robot.get("localizationScore")
    return {
        "headerId": robot["headerId"],
        "timestamp": datetime.now(UTC).isoformat(timespec="milliseconds"),
        "manufacturer": "wardslam",
        "serialNumber": robot["robotId"],
        "orderId": order["orderId"] if order else "",
        "orderUpdateId": order["orderUpdateId"] if order else 0,
        "lastNodeId": last["nodeId"] if last else "",
        "lastNodeSequenceId": last_sequence,
        "nodeStates": [
            {
                "nodeId": n["nodeId"],
                "sequenceId": n["sequenceId"],
                "released": n["released"],
                "nodePosition": n["nodePosition"],
            }
            for n in nodes
            if n["reached_at"] is None
        ],
        "edgeStates": [
            {
                "edgeId": e["edgeId"],
                "sequenceId": e["sequenceId"],
                "released": e["released"],
            }
            for e in (order["edges"] if order else [])
            if e["sequenceId"] > last_sequence
        ],
        "driving": bool(order and order["status"] == "active" and order["route"] and not running),
        "paused": bool(order and order["status"] == "paused"),
        "actionStates": [
            {
                "actionId": a["actionId"],
                "actionType": a["actionType"],
                "actionStatus": n["action_status"][a["actionId"]],
            }
            for n in nodes
            for a in n["actions"]
        ],
        "errors": (order["errors"] if order else []) + robot.get("errors", []),
        "agvPosition": {
            "x": robot["x"],
            "y": robot["y"],
            "theta": robot["theta"],
            "mapId": robot["mapId"],
            "positionInitialized": True,
            "localizationScore": 1.0 if score is None else score,
            "deviationRange": 0.0,
        },
        "queue": [o["orderId"] for o in queue],
        "route": [] if running else (order["route"] if order else []),
    }


def first_map(body: dict[str, Any]) -> str | None:
    for node in body["nodes"]:
        position = node.get("nodePosition")
        if position and position.get("mapId"):
            return position["mapId"]
    return None


def node_distance(node: dict[str, Any], x: float, y: float) -> float:
    position = node["nodePosition"]
    return math.hypot(position["x"] - x, position["y"] - y)


def copy_order(order: dict[str, Any]) -> dict[str, Any]:
    return {key: value for key, value in order.items() if key != "operator_paused"} | {
        "nodes": [dict(n, action_status=dict(n["action_status"])) for n in order["nodes"]],
        "edges": [dict(e) for e in order["edges"]],
    }
