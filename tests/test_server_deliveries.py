"""Places, keep-out zones and route plans on saved maps; VDA 5050-shaped orders and state."""

from __future__ import annotations

import json
import time

import yaml
from websockets.sync.client import connect

from slamcore.sim import hospital_places
from tests.delivery_fixtures import add_places, import_hospital
from tests.server_fixtures import FAST_CONFIG, LASER, running_server, simulated_drive


def test_places_zones_and_plans_on_a_saved_map_survive_a_restart(tmp_path):
    with running_server(tmp_path / "data") as server, server.client() as client:
        map_id = import_hospital(client, tmp_path)
        add_places(client, map_id)
        base = f"/api/v1/maps/{map_id}"
        again = client.post(f"{base}/places", json=hospital_places()[0])
        assert again.status_code == 409 and again.json()["field"] == "name"
        off = client.post(f"{base}/places", json={"name": "roof", "x": 500.0, "y": 1.0})
        assert off.status_code == 400 and off.json()["field"] == "x"
        bad_kind = client.post(f"{base}/places", json={"name": "z", "x": 1, "y": 1, "kind": "?"})
        assert bad_kind.status_code == 422 and bad_kind.json()["field"] == "kind"

        body = {"start": {"place": "charger"}, "goal": {"place": "day-room"}}
        plan = client.post(f"{base}/plan", json=body)
        assert plan.status_code == 200, plan.text
        route = plan.json()
        assert route["length_m"] > 45.0 and route["eta_s"] > route["length_m"] / 1.0
        assert route["min_clearance_m"] >= 0.3
        assert route["waypoints"][0] == [1.6, 7.5] and route["waypoints"][-1] == [50.6, 7.0]

        wall = client.post(
            f"{base}/plan", json={"start": {"x": 24.0, "y": 6.3}, "goal": body["goal"]}
        )
        assert wall.status_code == 422 and wall.json()["field"] == "start"
        assert "(24.00, 6.30)" in wall.json()["detail"][0]["msg"]  # FastAPI's 422 shape
        unknown = client.post(
            f"{base}/plan", json={"start": {"place": "moon"}, "goal": body["goal"]}
        )
        assert unknown.status_code == 404 and unknown.json()["field"] == "start.place"

        # A keep-out zone across the whole corridor cuts the west end off.
        zone = {
            "name": "wet-floor",
            "polygon": [[10.0, 6.0], [11.0, 6.0], [11.0, 9.0], [10.0, 9.0]],
        }
        created = client.post(f"{base}/zones", json=zone)
        assert created.status_code == 201, created.text
        blocked = client.post(f"{base}/plan", json=body)
        assert blocked.status_code == 422 and blocked.json()["field"] == "goal"
        assert "unreachable" in blocked.json()["detail"][0]["msg"]
        exported = yaml.safe_load(client.get(f"{base}/places.yaml").text)
        assert exported["map"] == "ward.yaml"
        assert {p["name"] for p in exported["places"]} == {p["name"] for p in hospital_places()}
        assert exported["keepout_zones"][0]["name"] == "wet-floor"
        moved = client.put(f"{base}/places/charger", json={"name": "charger", "x": 2.0, "y": 7.5})
        assert moved.status_code == 200
    with running_server(tmp_path / "data") as server, server.client() as client:
        base = f"/api/v1/maps/{map_id}"
        assert client.get(f"{base}/places/charger").json()["x"] == 2.0
        zones = client.get(f"{base}/zones").json()["zones"]
        assert client.post(f"{base}/plan", json=body).status_code == 422
        assert client.delete(f"{base}/zones/{zones[0]['id']}").status_code == 204
        assert client.post(f"{base}/plan", json=body).status_code == 200
        assert client.delete(f"{base}/places/charger").status_code == 204
        assert client.get(f"{base}/places/charger").status_code == 404


def _node(node_id, sequence_id, x, y, map_id, released=True, actions=()):
    position = {"x": x, "y": y, "mapId": map_id, "allowedDeviationXY": 0.4}
    return {
        "nodeId": node_id,
        "sequenceId": sequence_id,
        "released": released,
        "nodePosition": position,
        "actions": [{"actionType": a} for a in actions],
    }


def _wait(client, path, predicate, timeout=30.0):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        body = client.get(path).json()
        if predicate(body):
            return body
        time.sleep(0.1)
    raise AssertionError(f"{path} never matched: {body}")


def test_vda_orders_refuse_bad_input_update_their_horizon_and_report_state(tmp_path):
    with running_server(tmp_path / "data", order_dwell_s=0.2) as server, server.client() as client:
        map_id = import_hospital(client, tmp_path)
        add_places(client, map_id)
        for robot, x in (("cart-1", 2.0), ("cart-2", 45.0)):
            state = client.post(
                "/api/v1/fleet/robots", json={"robotId": robot, "mapId": map_id, "x": x, "y": 7.5}
            )
            assert state.status_code == 200 and state.json()["agvPosition"]["mapId"] == map_id
        orders = "/api/v1/fleet/orders"
        nodes = [_node("a", 0, 30.0, 7.5, map_id), _node("b", 2, 40.0, 7.5, map_id)]
        cases = [
            (
                {"nodes": [{"nodeId": "p", "sequenceId": 0, "place": "moon"}], "mapId": map_id},
                404,
                "nodes.0.place",
            ),
            ({"nodes": [_node("a", 0, 300.0, 7.5, map_id)]}, 400, "nodes.0.nodePosition"),
            ({"nodes": nodes, "robotId": "ghost"}, 404, "robotId"),
            ({"nodes": [nodes[1], dict(nodes[0], sequenceId=1)]}, 400, "nodes.1.sequenceId"),
            (
                {
                    "nodes": nodes,
                    "edges": [
                        {"edgeId": "e", "sequenceId": 3, "startNodeId": "a", "endNodeId": "b"}
                    ],
                },
                400,
                "edges.0.sequenceId",
            ),
            (
                {
                    "nodes": [
                        dict(
                            nodes[0],
                            nodePosition=dict(nodes[0]["nodePosition"], allowedDeviationXY=-1),
                        )
                    ]
                },
                422,
                "nodes.0.nodePosition.allowedDeviationXY",
            ),
        ]
        for extra, code, field in cases:
            response = client.post(orders, json={"orderId": "bad", **extra})
            assert (response.status_code, response.json()["field"]) == (code, field), response.text

        # Assignment: nobody named, so the idle robot nearest by route (cart-2 at x = 45).
        horizon = [
            _node("a", 0, 42.0, 7.5, map_id, actions=["pick"]),
            _node("b", 2, 30.0, 7.5, map_id, released=False),
        ]
        first = client.post(orders, json={"orderId": "o1", "nodes": horizon})
        assert first.status_code == 201, first.text
        assert first.json()["robotId"] == "cart-2"
        state = _wait(client, "/api/v1/fleet/robots/cart-2/state", lambda s: s["route"])
        assert state["orderId"] == "o1" and state["driving"] is True
        assert [n["nodeId"] for n in state["nodeStates"]] == ["a", "b"]
        assert state["route"][-1] == [42.0, 7.5]
        far = client.post(
            "/api/v1/fleet/robots/cart-2/progress",
            json={"lastNodeId": "a", "lastNodeSequenceId": 0, "x": 44.0, "y": 7.5},
        )
        assert far.status_code == 422 and far.json()["field"] == "lastNodeId"
        # Node a has no theta; a heading is checked where a node gives one (below, node c).
        wrong = client.post(
            "/api/v1/fleet/robots/cart-2/progress",
            json={"lastNodeId": "b", "lastNodeSequenceId": 2, "x": 42.0, "y": 7.5},
        )
        assert wrong.status_code == 400 and wrong.json()["field"] == "lastNodeId"
        with connect(f"{server.ws_url}/api/v1/fleet/stream") as ws:
            assert json.loads(ws.recv(timeout=10))["type"] == "fleet"
            reached = client.post(
                "/api/v1/fleet/robots/cart-2/progress",
                json={"lastNodeId": "a", "lastNodeSequenceId": 0, "x": 42.1, "y": 7.45},
            )
            assert reached.status_code == 200, reached.text
            state = reached.json()
            assert state["lastNodeId"] == "a" and state["lastNodeSequenceId"] == 0
            assert state["actionStates"][0]["actionType"] == "pick"
            message = json.loads(ws.recv(timeout=10))
            assert message["robots"][1]["serialNumber"] == "cart-2"
        _wait(
            client,
            "/api/v1/fleet/robots/cart-2/state",
            lambda s: s["actionStates"][0]["actionStatus"] == "FINISHED",
        )
        # b is in the horizon: the robot waits there until an update releases it.
        assert client.get("/api/v1/fleet/robots/cart-2/state").json()["route"] == []
        update = {
            "orderId": "o1",
            "orderUpdateId": 1,
            "nodes": [
                dict(horizon[0], released=True),
                dict(horizon[1], released=True),
                dict(
                    _node("c", 4, 20.0, 7.5, map_id, actions=["drop"]),
                    nodePosition={
                        "x": 20.0,
                        "y": 7.5,
                        "theta": 0.0,
                        "mapId": map_id,
                        "allowedDeviationXY": 0.4,
                        "allowedDeviationTheta": 0.5,
                    },
                ),
            ],
        }
        updated = client.post(orders, json=update)
        assert updated.status_code == 201, updated.text
        assert [n["nodeId"] for n in updated.json()["nodes"]] == ["a", "b", "c"]
        assert updated.json()["nodes"][0]["reached_at"] is not None
        stale = client.post(orders, json=dict(update, orderUpdateId=0))
        assert stale.status_code == 409 and stale.json()["field"] == "orderUpdateId"
        state = _wait(client, "/api/v1/fleet/robots/cart-2/state", lambda s: s["route"])
        assert state["route"][-1] == [30.0, 7.5] and state["orderUpdateId"] == 1
        progress = "/api/v1/fleet/robots/cart-2/progress"
        at_b = {"lastNodeId": "b", "lastNodeSequenceId": 2, "x": 30.0, "y": 7.5}
        assert client.post(progress, json=at_b).status_code == 200
        at_c = {"lastNodeId": "c", "lastNodeSequenceId": 4, "x": 20.0, "y": 7.5, "theta": 2.0}
        turned = client.post(progress, json=at_c)
        assert turned.status_code == 422 and turned.json()["field"] == "theta", turned.text

        # Localization lost: the order pauses with an error until the score recovers.
        position = "/api/v1/fleet/robots/cart-2/position"
        lost = client.post(position, json={"x": 41.0, "y": 7.5, "localizationScore": 0.05})
        assert lost.status_code == 200 and lost.json()["paused"] is True
        assert lost.json()["errors"][0]["errorType"] == "localizationLost"
        assert client.get(f"{orders}/o1").json()["status"] == "paused"
        found = client.post(position, json={"x": 41.0, "y": 7.5, "localizationScore": 0.9})
        assert found.json()["paused"] is False and found.json()["errors"] == []
        assert found.json()["agvPosition"]["localizationScore"] == 0.9
        # A second order for cart-2 waits in its queue; pause and cancel.
        second = client.post(
            "/api/v1/fleet/deliveries",
            json={
                "mapId": map_id,
                "pickup": "pharmacy",
                "dropoff": "room-N08",
                "robotId": "cart-2",
            },
        )
        assert second.status_code == 201, second.text
        second_id = second.json()["orderId"]
        assert client.get("/api/v1/fleet/robots/cart-2/state").json()["queue"] == [second_id]
        paused = client.post("/api/v1/fleet/orders/o1/pause")
        assert paused.json()["status"] == "paused"
        assert client.get("/api/v1/fleet/robots/cart-2/state").json()["paused"] is True
        assert client.post("/api/v1/fleet/orders/o1/resume").json()["status"] == "active"
        assert client.post("/api/v1/fleet/orders/o1/cancel").json()["status"] == "cancelled"
        assert client.post("/api/v1/fleet/orders/o1/cancel").status_code == 409
        _wait(client, "/api/v1/fleet/robots/cart-2/state", lambda s: s["orderId"] == second_id)
    with running_server(tmp_path / "data") as server, server.client() as client:
        saved = {
            o["orderId"]: o["status"] for o in client.get("/api/v1/fleet/orders").json()["orders"]
        }
        assert saved == {"o1": "cancelled", second_id: "active"}
        # The restarted fleet replans the active order's route from the robot's last pose at its
        # next tick (routes are not kept across a restart).
        state = _wait(
            client,
            "/api/v1/fleet/robots/cart-2/state",
            lambda s: s["orderId"] == second_id and s["route"],
        )
        assert len(state["route"]) >= 2  # from the robot to the next node


def test_a_route_is_planned_on_a_live_sessions_map(tmp_path):
    with running_server(tmp_path / "data") as server, server.client() as client:
        body = {"robot_id": "cart-5", "laser": LASER, "config": FAST_CONFIG}
        session = client.post("/api/v1/sessions", json=body).json()["id"]
        plan_body = {"start": {"x": -1.5, "y": -1.5}, "goal": {"x": 2.0, "y": 2.0}}
        early = client.post(f"/api/v1/sessions/{session}/plan", json=plan_body)
        assert early.status_code == 409 and early.json()["field"] == "session_id"
        with connect(f"{server.ws_url}/api/v1/sessions/{session}/ingest") as ws:
            for kind, message in simulated_drive(20):
                ws.send(json.dumps({"type": kind, **message}))
                if kind == "scan":
                    ws.recv(timeout=30)
        plan = client.post(f"/api/v1/sessions/{session}/plan", json=plan_body)
        assert plan.status_code == 200, plan.text
        assert plan.json()["min_clearance_m"] >= 0.3 and plan.json()["length_m"] >= 4.9
        outside = dict(plan_body, goal={"x": 40.0, "y": 0.0})
        off = client.post(f"/api/v1/sessions/{session}/plan", json=outside)
        assert off.status_code == 422 and off.json()["field"] == "goal"
        named = dict(plan_body, goal={"place": "pharmacy"})
        assert client.post(f"/api/v1/sessions/{session}/plan", json=named).status_code == 400
