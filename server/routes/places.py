"""Places and keep-out zones of saved maps, their export, and routes planned on a saved map or
on a live session's current map."""

from __future__ import annotations

import asyncio
from typing import Annotated

from fastapi import APIRouter, Depends, Request, status
from fastapi.responses import FileResponse

from server.api.deliveries import (
    PlaceIn,
    PlacePublic,
    PlacesPublic,
    PlanPublic,
    PlanRequest,
    ZoneIn,
    ZonePublic,
    ZonesPublic,
)
from server.api.schemas import problems
from server.errors import BadInput, Conflict
from server.features.places import PlaceBook
from server.routes.deps import ManagerDep, Operator, Viewer, session_for_read

router = APIRouter(prefix="/api/v1", tags=["places"], responses=problems(401, 403))


def get_places(request: Request) -> PlaceBook:
    return request.app.state.places


PlacesDep = Annotated[PlaceBook, Depends(get_places)]


@router.get("/maps/{map_id}/places", response_model=PlacesPublic, responses=problems(404))
async def list_places(map_id: str, places: PlacesDep, principal: Viewer):
    """Places of a saved map, by name."""
    return {"places": places.places(map_id)}


@router.post(
    "/maps/{map_id}/places",
    response_model=PlacePublic,
    status_code=status.HTTP_201_CREATED,
    responses=problems(400, 404, 409),
)
async def create_place(map_id: str, body: PlaceIn, places: PlacesDep, principal: Operator):
    """Add a named place (a pose and a kind) to a saved map; 400 when it is off the map."""
    return await asyncio.to_thread(places.put_place, map_id, body.model_dump(), True)


@router.get("/maps/{map_id}/places/{name}", response_model=PlacePublic, responses=problems(404))
async def get_place(map_id: str, name: str, places: PlacesDep, principal: Viewer):
    """One place of a saved map."""
    return places.place(map_id, name)


@router.put(
    "/maps/{map_id}/places/{name}", response_model=PlacePublic, responses=problems(400, 404)
)
async def update_place(
    map_id: str, name: str, body: PlaceIn, places: PlacesDep, principal: Operator
):
    """Move or re-kind a place (created if missing); the body's name must be the path's."""
    record = body.model_dump() | {"name": name}
    return await asyncio.to_thread(places.put_place, map_id, record, False)


@router.delete(
    "/maps/{map_id}/places/{name}", status_code=status.HTTP_204_NO_CONTENT, responses=problems(404)
)
async def delete_place(map_id: str, name: str, places: PlacesDep, principal: Operator):
    """Remove a place from a saved map."""
    await asyncio.to_thread(places.delete_place, map_id, name)


@router.get("/maps/{map_id}/zones", response_model=ZonesPublic, responses=problems(404))
async def list_zones(map_id: str, places: PlacesDep, principal: Viewer):
    """Keep-out zones of a saved map."""
    return {"zones": places.zones(map_id)}


@router.post(
    "/maps/{map_id}/zones",
    response_model=ZonePublic,
    status_code=status.HTTP_201_CREATED,
    responses=problems(400, 404),
)
async def create_zone(map_id: str, body: ZoneIn, places: PlacesDep, principal: Operator):
    """Add a keep-out polygon; routes planned afterwards keep the robot out of it."""
    return await asyncio.to_thread(places.add_zone, map_id, body.name, body.polygon)


@router.delete(
    "/maps/{map_id}/zones/{zone_id}",
    status_code=status.HTTP_204_NO_CONTENT,
    responses=problems(404),
)
async def delete_zone(map_id: str, zone_id: str, places: PlacesDep, principal: Operator):
    """Remove a keep-out zone."""
    await asyncio.to_thread(places.delete_zone, map_id, zone_id)


@router.get(
    "/maps/{map_id}/places.yaml",
    response_class=FileResponse,
    responses={200: {"content": {"application/x-yaml": {}}}} | problems(404),
)
async def get_places_yaml(map_id: str, places: PlacesDep, principal: Viewer):
    """The map's places and keep-out zones as YAML (``places.yaml`` beside the ROS YAML)."""
    path = await asyncio.to_thread(places.export_path, map_id)
    return FileResponse(path, media_type="application/x-yaml", filename="places.yaml")


@router.post(
    "/maps/{map_id}/plan",
    response_model=PlanPublic,
    responses=problems(400, 404)
    | {422: {"description": "Start or goal off the map, in an obstacle, or unreachable "
                            "(`field` is `start` or `goal`, the message says where)."}},
)  # fmt: skip
async def plan_route(map_id: str, body: PlanRequest, places: PlacesDep, principal: Viewer):
    """Plan a route between two poses or places: waypoints, length and ETA."""
    start = places.resolve(map_id, body.start.model_dump(), "start")
    goal = places.resolve(map_id, body.goal.model_dump(), "goal")
    route = await asyncio.to_thread(places.plan, map_id, start, goal)
    public = route.to_dict()
    return {"map_id": map_id, "start": start, "goal": goal, **public}


@router.post(
    "/sessions/{session_id}/plan",
    response_model=PlanPublic,
    responses=problems(400, 404, 409)
    | {422: {"description": "Start or goal off the map, in an obstacle, or unreachable."}},
)  # fmt: skip
async def plan_route_live(
    session_id: str, body: PlanRequest, places: PlacesDep, manager: ManagerDep, principal: Viewer
):
    """Plan a route on a live session's current map (poses, or places of its saved map)."""
    session = session_for_read(manager, session_id, principal)
    snapshot = session.map_snapshot()
    if snapshot is None or snapshot.cells.size == 0:
        raise Conflict("the session has no map yet: send it scans first", "session_id")
    map_id = session.map_id
    start = places.resolve(map_id, body.start.model_dump(), "start") if map_id else None
    goal = places.resolve(map_id, body.goal.model_dump(), "goal") if map_id else None
    start = start or _pose(body.start.model_dump(), "start")
    goal = goal or _pose(body.goal.model_dump(), "goal")
    route = await asyncio.to_thread(places.plan_live, session_id, snapshot, start, goal)
    return {"map_id": map_id or f"session:{session_id}", "start": start, "goal": goal,
            **route.to_dict()}  # fmt: skip


def _pose(point: dict, field: str) -> tuple[float, float]:
    if point.get("place") is not None:
        raise BadInput("a mapping session has no places: give x and y", f"{field}.place")
    if point.get("x") is None or point.get("y") is None:
        raise BadInput(f"{field} needs both x and y", field)
    return float(point["x"]), float(point["y"])
