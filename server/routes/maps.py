"""Saved maps: save from a session, list, metadata, YAML/PGM/PNG files, import, delete."""

from __future__ import annotations

import asyncio
from typing import Annotated

from fastapi import APIRouter, File, Form, UploadFile, status
from fastapi.responses import FileResponse

from server.api.auth import OperatorBeforeBodyRoute
from server.api.schemas import MapCreate, MapPublic, MapsPublic, Name, problems
from server.errors import TooLarge
from server.routes.deps import ManagerDep, MapsDep, Operator, SettingsDep, Viewer
from server.routes.sessions import save_session_map
from server.storage.maps import MEDIA_TYPES, public_map

router = APIRouter(prefix="/api/v1", tags=["maps"], responses=problems(401, 403))


@router.post(
    "/maps",
    response_model=MapPublic,
    status_code=status.HTTP_201_CREATED,
    responses=problems(400, 404, 409, 413),
)
async def create_map(body: MapCreate, manager: ManagerDep, maps: MapsDep, principal: Operator):
    """Save a session's current map under a name (ROS YAML + PGM, PNG preview, trajectory)."""
    session = manager.get(body.session_id)
    return public_map(await save_session_map(session, maps, body.name))


@router.get("/maps", response_model=MapsPublic)
async def list_maps(maps: MapsDep, principal: Viewer):
    """Saved maps, newest first."""
    return {"maps": [public_map(meta) for meta in maps.list()]}


async def _read_upload(upload: UploadFile, limit: int, field: str) -> bytes:
    data = await upload.read(limit + 1)
    if len(data) > limit:
        raise TooLarge(f"{field} is larger than {limit} bytes", field)
    return data


async def import_map(
    maps: MapsDep,
    settings: SettingsDep,
    principal: Operator,
    name: Annotated[Name, Form(description="Name of the imported map.")],
    yaml_file: Annotated[UploadFile, File(description="ROS map YAML.")],
    image_file: Annotated[UploadFile, File(description="The map image (PGM or PNG).")],
):
    """Import an existing ROS map (YAML + image)."""
    limit = settings.upload_limit_bytes
    yaml_bytes = await _read_upload(yaml_file, min(limit, 1 << 20), "yaml_file")
    image_bytes = await _read_upload(image_file, limit, "image_file")
    meta = await asyncio.to_thread(
        maps.import_ros, name, yaml_bytes, image_bytes, image_file.filename or "map.pgm"
    )
    return public_map(meta)


router.add_api_route(
    "/maps/import",
    import_map,
    methods=["POST"],
    response_model=MapPublic,
    status_code=status.HTTP_201_CREATED,
    responses=problems(400, 409, 413),
    route_class_override=OperatorBeforeBodyRoute,
)


def _file_route(kind: str):
    async def get_map_file(map_id: str, maps: MapsDep, principal: Viewer):
        path = maps.file(map_id, kind)
        return FileResponse(path, media_type=MEDIA_TYPES[kind], filename=path.name)

    get_map_file.__doc__ = f"The map's {kind.upper()} file."
    get_map_file.__name__ = f"get_map_{kind}"
    return get_map_file


for _kind in ("yaml", "pgm", "png"):
    router.add_api_route(
        f"/maps/{{map_id}}.{_kind}",
        _file_route(_kind),
        methods=["GET"],
        response_class=FileResponse,
        name=f"get_map_{_kind}",
        summary=f"The map's {_kind.upper()} file",
        responses={200: {"content": {MEDIA_TYPES[_kind]: {}}}} | problems(404),
    )


@router.get("/maps/{map_id}", response_model=MapPublic, responses=problems(404))
async def get_map(map_id: str, maps: MapsDep, principal: Viewer):
    """Metadata of one saved map."""
    return public_map(maps.get(map_id))


@router.delete("/maps/{map_id}", status_code=status.HTTP_204_NO_CONTENT, responses=problems(404))
async def delete_map(map_id: str, maps: MapsDep, principal: Operator):
    """Delete a saved map and its files."""
    await asyncio.to_thread(maps.delete, map_id)
