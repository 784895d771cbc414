"""Delivery orders (VDA 5050 ideas): create, list, inspect, cancel. Progress comes from poses."""

from __future__ import annotations

from typing import Annotated

from fastapi import APIRouter, Depends, HTTPException, Query, Request, status

from server.api.auth import Principal, principal_for_request
from server.api.schemas import OrderCreate, OrderPublic, OrdersPublic, problems
from server.features.orders import OrderBook
from server.routes.deps import Operator

router = APIRouter(prefix="/api/v1", tags=["orders"], responses=problems(401, 403))


def get_orders(request: Request) -> OrderBook:
    return request.app.state.orders


OrdersDep = Annotated[OrderBook, Depends(get_orders)]
AnyRole = Annotated[Principal, Depends(principal_for_request)]


def _readable(principal: Principal, robot_id: str) -> None:
    if not principal.can_read_robot(robot_id):
        raise HTTPException(status.HTTP_403_FORBIDDEN, "this token may not read this order")


@router.post(
    "/orders",
    response_model=OrderPublic,
    status_code=status.HTTP_201_CREATED,
    responses=problems(413),
)
async def create_order(body: OrderCreate, orders: OrdersDep, principal: Operator):
    """Give a robot a delivery: go to the pickup, then to the drop-off."""
    return orders.create(
        body.robot_id, body.pickup.model_dump(), body.dropoff.model_dump(), body.tolerance_m
    )


@router.get("/orders", response_model=OrdersPublic)
async def list_orders(
    orders: OrdersDep,
    principal: AnyRole,
    robot_id: Annotated[str | None, Query(max_length=64)] = None,
):
    """Orders, oldest first; robots see their own."""
    if principal.robot_id is not None:
        robot_id = principal.robot_id
    return {"orders": orders.list(robot_id)}


@router.get("/orders/{order_id}", response_model=OrderPublic, responses=problems(403, 404))
async def get_order(order_id: str, orders: OrdersDep, principal: AnyRole):
    """One order with its nodes and progress."""
    order = orders.get(order_id)
    _readable(principal, order["robot_id"])
    return order


@router.post("/orders/{order_id}/cancel", response_model=OrderPublic, responses=problems(404, 409))
async def cancel_order(order_id: str, orders: OrdersDep, principal: Operator):
    """Cancel an open order."""
    return orders.cancel(order_id)
