"""Request and response bodies of deliveries: places, keep-out zones, route plans, VDA orders.

VDA 5050 (version 2.0) names its fields in camelCase; the order and state bodies keep them, so
that a fleet system that speaks VDA 5050 reads them as they are.
"""

from __future__ import annotations

from typing import Annotated, Literal

from pydantic import BaseModel, Field

from server.api.schemas import Finite, Name, OptionalFinite, RobotId, Strict

PlaceKind = Literal["pharmacy", "nurse_station", "charger", "room", "storage", "other"]
MAX_ZONE_VERTICES = 256
MAX_ORDER_NODES = 200


# --- places and zones ----------------------------------------------------------------------


class PlaceIn(Strict):
    """A named stop on a saved map: its pose in the map frame (m, rad) and kind."""

    name: Name
    kind: PlaceKind = "room"
    x: Finite
    y: Finite
    theta: Finite = 0.0


class PlacePublic(BaseModel):
    name: str
    kind: str
    x: float
    y: float
    theta: float


class PlacesPublic(BaseModel):
    places: list[PlacePublic]


class ZoneIn(Strict):
    """A keep-out polygon (m, map frame) the planner never enters, as nav2's keepout filter."""

    name: Name | None = None
    polygon: list[tuple[Finite, Finite]] = Field(min_length=3, max_length=MAX_ZONE_VERTICES)


#: A vertex ``[x, y]`` (m) as the answer gives it: a two-item array (a tuple's ``prefixItems``
#: schema is rejected by some OpenAPI tools in response definitions).
Vertex = Annotated[list[float], Field(min_length=2, max_length=2)]


class ZonePublic(BaseModel):
    id: str
    name: str | None = None
    polygon: list[Vertex]


class ZonesPublic(BaseModel):
    zones: list[ZonePublic]


class PoseOrPlace(Strict):
    """A point given as a place name, or as ``x``, ``y`` (m) and an optional ``theta`` (rad)."""

    place: Name | None = None
    x: OptionalFinite = None
    y: OptionalFinite = None
    theta: OptionalFinite = None


class PlanRequest(Strict):
    start: PoseOrPlace
    goal: PoseOrPlace


class PlanPublic(BaseModel):
    map_id: str
    start: Vertex
    goal: Vertex
    waypoints: list[Vertex] = Field(description="Route from start to goal (m).")
    length_m: float
    eta_s: float = Field(description="Driving time at the planner's nominal speed (s).")
    min_clearance_m: float = Field(description="Least distance from the route to an obstacle.")


# --- VDA 5050 orders and state -------------------------------------------------------------


class ActionIn(Strict):
    actionType: Literal["pick", "drop", "wait"]
    actionId: Name | None = None
    blockingType: Literal["NONE", "SOFT", "HARD"] = "HARD"
    actionParameters: list[dict] = Field(default_factory=list, max_length=16)


class NodePositionIn(Strict):
    x: Finite
    y: Finite
    theta: OptionalFinite = None
    mapId: str = Field(max_length=64)
    allowedDeviationXY: Finite = Field(0.5, gt=0, le=10)
    allowedDeviationTheta: Finite = Field(3.15, ge=0, le=3.15)


class NodeIn(Strict):
    nodeId: Name
    sequenceId: int = Field(ge=0, le=1_000_000)
    released: bool = True
    nodePosition: NodePositionIn | None = Field(
        None, description="Required unless `place` names a place of the order's map."
    )
    place: Name | None = Field(None, description="A place of `mapId` instead of nodePosition.")
    actions: list[ActionIn] = Field(default_factory=list, max_length=16)


class EdgeIn(Strict):
    edgeId: Name
    sequenceId: int = Field(ge=0, le=1_000_000)
    released: bool = True
    startNodeId: Name
    endNodeId: Name
    maxSpeed: OptionalFinite = None


class OrderIn(Strict):
    """A VDA 5050 order (or an update of one: same ``orderId``, higher ``orderUpdateId``)."""

    orderId: Name
    orderUpdateId: int = Field(0, ge=0, le=2**32 - 1)
    robotId: RobotId | None = Field(
        None, description="Robot to drive it; without one the idle robot nearest by route."
    )
    mapId: str | None = Field(None, max_length=64, description="Map of nodes given by place.")
    nodes: list[NodeIn] = Field(min_length=1, max_length=MAX_ORDER_NODES)
    edges: list[EdgeIn] = Field(default_factory=list, max_length=MAX_ORDER_NODES)


class DeliveryIn(Strict):
    """A delivery from place names: pick at ``pickup``, drop at ``dropoff`` (one VDA order)."""

    mapId: str = Field(max_length=64)
    pickup: Name
    dropoff: Name
    robotId: RobotId | None = None
    allowedDeviationXY: Finite = Field(0.5, gt=0, le=10)


class ProgressIn(Strict):
    """A real robot's report: the node it reached and its pose in the map frame (m, rad)."""

    lastNodeId: Name
    lastNodeSequenceId: int = Field(ge=0)
    x: Finite
    y: Finite
    theta: Finite = 0.0


class PositionIn(Strict):
    """A robot's own position report (VDA 5050 ``agvPosition``), in the map frame (m, rad)."""

    x: Finite
    y: Finite
    theta: Finite = 0.0
    localizationScore: OptionalFinite = Field(
        None, ge=0, le=1, description="How sure the robot is of its position (0 lost, 1 sure)."
    )


class RobotIn(Strict):
    """Register a robot of the fleet: its map and where it stands (m, rad)."""

    robotId: RobotId
    mapId: str = Field(max_length=64)
    x: Finite
    y: Finite
    theta: Finite = 0.0


class FleetOrderPublic(BaseModel):
    orderId: str
    orderUpdateId: int
    robotId: str | None
    mapId: str
    status: Literal["queued", "active", "paused", "finished", "cancelled", "failed"]
    created_at: float
    updated_at: float
    nodes: list[dict]
    edges: list[dict]
    route: list[Vertex] = Field(default_factory=list)
    errors: list[dict] = Field(default_factory=list)


class FleetOrdersPublic(BaseModel):
    orders: list[FleetOrderPublic]


class StatePublic(BaseModel):
    """A robot's state as VDA 5050's ``state`` topic (the fields this server knows)."""

    headerId: int
    timestamp: str
    manufacturer: str = "wardslam"
    serialNumber: str
    orderId: str
    orderUpdateId: int
    lastNodeId: str
    lastNodeSequenceId: int
    nodeStates: list[dict]
    edgeStates: list[dict]
    driving: bool
    paused: bool
    actionStates: list[dict]
    errors: list[dict]
    agvPosition: dict
    queue: list[str] = Field(description="Orders waiting for this robot, in order.")
    route: list[Vertex] = Field(default_factory=list)


class StatesPublic(BaseModel):
    robots: list[StatePublic]
