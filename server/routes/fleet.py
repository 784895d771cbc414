"""The fleet: VDA 5050-shaped orders, robot states (HTTP and a WebSocket), progress reports."""

from __future__ import annotations

import asyncio
import json
from typing import Annotated

from fastapi import APIRouter, Depends, HTTPException, Request, WebSocket, status
from fastapi.websockets import WebSocketDisconnect

from server.api.auth import principal_for_websocket
from server.api.deliveries import (
    DeliveryIn,
    FleetOrderPublic,
    FleetOrdersPublic,
    OrderIn,
    PositionIn,
    ProgressIn,
    RobotIn,
    StatePublic,
    StatesPublic,
)
from server.api.schemas import problems
from server.features import vda
from server.features.fleet import Fleet
from server.routes.deps import AnyRole, Operator, Viewer

router = APIRouter(prefix="/api/v1/fleet", tags=["fleet"], responses=problems(401, 403))
STREAM_WAIT_S = 1.0
POLICY_VIOLATION = 1008


def get_fleet(request: Request) -> Fleet:
    return request.app.state.fleet


FleetDep = Annotated[Fleet, Depends(get_fleet)]
ORDER_ERRORS = problems(400, 404, 409) | {
    422: {"description": "Schema error, or no robot can reach the first node (`field`)."}
}


@router.post("/robots", response_model=StatePublic, responses=problems(404))
async def register_robot(body: RobotIn, fleet: FleetDep, principal: AnyRole):
    """Add a robot to the fleet (or move it to another map), at a pose on a saved map."""
    if not principal.can_ingest(body.robotId):
        raise HTTPException(status.HTTP_403_FORBIDDEN, "this token may not register this robot")
    return await asyncio.to_thread(
        fleet.register, body.robotId, body.mapId, body.x, body.y, body.theta
    )


@router.get("/robots", response_model=StatesPublic)
async def list_robot_states(fleet: FleetDep, principal: Viewer):
    """Every robot's VDA 5050 state."""
    return {"robots": fleet.states()}


@router.get("/robots/{robot_id}/state", response_model=StatePublic, responses=problems(404))
async def get_robot_state(robot_id: str, fleet: FleetDep, principal: AnyRole):
    """A robot's VDA 5050 state, with the route to its next node (what a robot drives)."""
    if not principal.can_read_robot(robot_id):
        raise HTTPException(status.HTTP_403_FORBIDDEN, "this token may not read this robot")
    return fleet.state(robot_id)


@router.post(
    "/robots/{robot_id}/progress",
    response_model=StatePublic,
    responses=problems(400, 404, 409)
    | {422: {"description": "The reported pose is not at the node, or far from the session's."}},
)
async def report_progress(robot_id: str, body: ProgressIn, fleet: FleetDep, principal: AnyRole):
    """A robot reports the node it reached and its pose; the answer is its new state."""
    if not principal.can_ingest(robot_id):
        raise HTTPException(status.HTTP_403_FORBIDDEN, "this token may not report for this robot")
    return await asyncio.to_thread(
        fleet.report, robot_id, body.lastNodeId, body.lastNodeSequenceId, body.x, body.y,
        body.theta,
    )  # fmt: skip


@router.post("/robots/{robot_id}/position", response_model=StatePublic, responses=problems(404))
async def report_position(robot_id: str, body: PositionIn, fleet: FleetDep, principal: AnyRole):
    """A robot reports its position and localizationScore (VDA 5050 agvPosition); a score
    below ``min_localization_score`` pauses its order with an error."""
    if not principal.can_ingest(robot_id):
        raise HTTPException(status.HTTP_403_FORBIDDEN, "this token may not report for this robot")
    return await asyncio.to_thread(
        fleet.update_position, robot_id, body.x, body.y, body.theta, body.localizationScore
    )


@router.post(
    "/orders",
    response_model=FleetOrderPublic,
    status_code=status.HTTP_201_CREATED,
    responses=ORDER_ERRORS,
)
async def submit_order(body: OrderIn, fleet: FleetDep, principal: Operator):
    """A VDA 5050 order, or an update of one (same orderId, higher orderUpdateId)."""
    return await asyncio.to_thread(fleet.submit, body.model_dump())


@router.post(
    "/deliveries",
    response_model=FleetOrderPublic,
    status_code=status.HTTP_201_CREATED,
    responses=ORDER_ERRORS,
)
async def create_delivery(body: DeliveryIn, fleet: FleetDep, principal: Operator):
    """A pick-and-drop order from two place names of a map (a two-node VDA order)."""
    return await asyncio.to_thread(fleet.submit, vda.delivery_order(body.model_dump()))


@router.get("/orders", response_model=FleetOrdersPublic)
async def list_fleet_orders(fleet: FleetDep, principal: AnyRole, robot_id: str | None = None):
    """Orders, oldest first; a robot token sees its own."""
    if principal.robot_id is not None:
        robot_id = principal.robot_id
    return {"orders": fleet.list(robot_id)}


@router.get("/orders/{order_id}", response_model=FleetOrderPublic, responses=problems(404))
async def get_fleet_order(order_id: str, fleet: FleetDep, principal: AnyRole):
    """One order with its nodes, their progress and the current route."""
    order = fleet.get(order_id)
    if order["robotId"] and not principal.can_read_robot(order["robotId"]):
        raise HTTPException(status.HTTP_403_FORBIDDEN, "this token may not read this order")
    return order


def _command(verb: str, doc: str):
    async def command(order_id: str, fleet: FleetDep, principal: Operator):
        if verb == "cancel":
            return await asyncio.to_thread(fleet.cancel, order_id)
        return await asyncio.to_thread(fleet.pause, order_id, verb == "pause")

    command.__doc__ = doc
    command.__name__ = f"{verb}_fleet_order"
    return command


for _verb, _doc in (
    ("cancel", "Cancel an open order (the robot stops and goes on with its queue)."),
    ("pause", "Pause an open order; the robot stops where it is."),
    ("resume", "Resume a paused order."),
):
    router.add_api_route(
        f"/orders/{{order_id}}/{_verb}",
        _command(_verb, _doc),
        methods=["POST"],
        response_model=FleetOrderPublic,
        responses=problems(404, 409),
    )


@router.websocket("/stream")
async def fleet_stream(websocket: WebSocket):
    """Every change: ``{"type": "fleet", "robots": [state...], "orders": [order...]}``."""
    principal = principal_for_websocket(websocket)
    await websocket.accept()
    if principal is None or not principal.can_read():
        await websocket.close(code=POLICY_VIOLATION, reason="not allowed")
        return
    fleet: Fleet = websocket.app.state.fleet
    version = -1
    try:
        while True:
            version = await asyncio.to_thread(fleet.wait_changed, version, STREAM_WAIT_S)
            message = {"type": "fleet", "robots": fleet.states(), "orders": fleet.list()}
            await websocket.send_text(json.dumps(message))
    except (WebSocketDisconnect, RuntimeError):
        return
