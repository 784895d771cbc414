"""Replay jobs: start from a log in the logs folder or an upload; progress; cancel; results."""

from __future__ import annotations

import asyncio
import json
import os
import uuid
from pathlib import Path
from typing import Annotated, BinaryIO

from fastapi import APIRouter, File, Form, UploadFile, status
from fastapi.responses import FileResponse
from pydantic import ValidationError

from server.api.auth import OperatorBeforeBodyRoute
from server.api.schemas import JobCreate, JobPublic, JobsPublic, problems
from server.errors import BadInput, NotFound, ServiceError, TooLarge, Unprocessable
from server.routes.deps import JobsDep, MapsDep, Operator, SettingsDep, Viewer, config_error
from server.sessions import engine_io
from server.storage.files import TEMP_PREFIX, resolve_under
from slamcore.types import Pose2D

router = APIRouter(prefix="/api/v1", tags=["jobs"], responses=problems(401, 403))

LOG_SUFFIXES = (".log", ".clf", ".carmen", ".gz", ".txt", ".bag", ".db3", ".mcap")
UPLOAD_CHUNK = 1 << 20


def _check_config(config: dict, mode: str = "mapping") -> None:
    try:
        if mode == "localization":
            engine_io.check_localization_config(config)
        else:
            engine_io.build_config(config)
    except ValidationError as exc:
        raise config_error(exc, ("body", "config")) from None


async def _localization_target(body: JobCreate, maps) -> dict:
    """The map grid and initial pose of a localization replay (400 / 404 naming the field)."""
    if body.mode != "localization":
        if body.map_id is not None or body.initial_pose is not None:
            field = "map_id" if body.map_id is not None else "initial_pose"
            raise BadInput(f"{field} is for mode localization only", field)
        return {}
    if body.map_id is None:
        raise BadInput("mode localization needs map_id: the id of a saved map", "map_id")
    grid = await asyncio.to_thread(maps.load_grid, body.map_id)  # 404 naming map_id
    pose = body.initial_pose
    initial = None if pose is None else Pose2D(pose.x, pose.y, pose.theta)
    return {"mode": "localization", "map_grid": grid, "map_id": body.map_id,
            "initial_pose": initial}  # fmt: skip


def _under_logs(settings, relative: str, field: str) -> Path:
    try:
        path = resolve_under(settings.resolved_logs_dir, relative)
        found = path.is_file()
    except (ValueError, OSError) as exc:  # OSError: e.g. a name too long for the file system
        raise BadInput(str(exc), field) from None
    if not found:
        raise NotFound(f"no log {relative!r} in the logs folder", field)
    return path


@router.post(
    "/jobs",
    response_model=JobPublic,
    status_code=status.HTTP_201_CREATED,
    responses=problems(400, 404, 413),
)
async def create_job(
    body: JobCreate, jobs: JobsDep, maps: MapsDep, settings: SettingsDep, principal: Operator
):
    """Replay a log from the logs folder (mapping, or localization on a saved map)."""
    _check_config(body.config, body.mode)
    log_path = _under_logs(settings, body.log, "log")
    truth = _under_logs(settings, body.ground_truth, "ground_truth") if body.ground_truth else None
    target = await _localization_target(body, maps)
    options = {"offset": body.relations_offset, "tolerance": body.relations_tolerance}
    return jobs.submit(
        log_path, body.log, body.config, body.speed, body.seed, truth, body.max_scans, options,
        localization=target,
    )  # fmt: skip


async def upload_job(
    jobs: JobsDep,
    maps: MapsDep,
    settings: SettingsDep,
    principal: Operator,
    file: Annotated[UploadFile, File(description="A CARMEN log (plain or gzip).")],
    options: Annotated[
        str,
        Form(
            description='JSON: {"config": {...}, "speed": "max", "max_scans": null, "mode": '
            '"mapping" | "localization", "map_id": null, "initial_pose": null}'
        ),
    ] = "{}",
):
    """Replay an uploaded log."""
    try:
        fields = json.loads(options)
        if not isinstance(fields, dict):
            raise ValueError("options must be a JSON object")
        body = JobCreate.model_validate({"log": "upload", **fields})
    except ValueError as exc:
        if isinstance(exc, ValidationError):
            raise config_error(exc, ("body", "options")) from None
        raise Unprocessable(f"options: {exc}", "options") from None
    _check_config(body.config, body.mode)
    target = await _localization_target(body, maps)
    name = Path(file.filename or "log").name
    safe = "".join(c if c.isalnum() or c in "._-" else "_" for c in name)[:64] or "log"
    path = Path(settings.data_dir) / "uploads" / f"{uuid.uuid4().hex[:12]}-{safe}"
    size = await asyncio.to_thread(_store_upload, file.file, path, settings.upload_limit_bytes)
    if size == 0:
        path.unlink(missing_ok=True)
        raise BadInput("the uploaded file is empty", "file")
    try:
        await asyncio.to_thread(jobs.check_log, path)  # a gzip bomb: 413 / 422 naming the line
    except ServiceError:
        path.unlink(missing_ok=True)
        raise
    return jobs.submit(path, f"upload:{safe}", body.config, body.speed, body.seed, None,
                       body.max_scans, upload=True, localization=target)  # fmt: skip


router.add_api_route(
    "/jobs/upload",
    upload_job,
    methods=["POST"],
    response_model=JobPublic,
    status_code=status.HTTP_201_CREATED,
    responses=problems(400, 413),
    route_class_override=OperatorBeforeBodyRoute,
)


def _store_upload(source: BinaryIO, path: Path, limit: int) -> int:
    """Copy an upload (spooled by Starlette) to ``path`` atomically; return its size."""
    path.parent.mkdir(parents=True, exist_ok=True)
    temp = path.with_name(f"{TEMP_PREFIX}{path.name}")
    size = 0
    try:
        with open(temp, "wb") as target:
            while chunk := source.read(UPLOAD_CHUNK):
                size += len(chunk)
                if size > limit:
                    raise TooLarge(f"upload larger than {limit} bytes", "file")
                target.write(chunk)
            target.flush()
            os.fsync(target.fileno())
        os.replace(temp, path)
    finally:
        temp.unlink(missing_ok=True)
    return size


@router.get("/jobs", response_model=JobsPublic)
async def list_jobs(jobs: JobsDep, principal: Viewer):
    """All jobs, newest first (history survives restarts)."""
    return {"jobs": jobs.list()}


@router.get("/jobs/{job_id}", response_model=JobPublic, responses=problems(404))
async def get_job(job_id: str, jobs: JobsDep, principal: Viewer):
    """Progress (%, scans/s, ETA) and results of one job."""
    return jobs.get(job_id)


@router.post("/jobs/{job_id}/cancel", response_model=JobPublic, responses=problems(404, 409))
async def cancel_job(job_id: str, jobs: JobsDep, principal: Operator):
    """Ask a queued or running job to stop."""
    return jobs.cancel(job_id)


@router.get("/jobs/{job_id}/trajectory", response_class=FileResponse, responses=problems(404))
async def get_job_trajectory(job_id: str, jobs: JobsDep, principal: Viewer):
    """The job's estimated trajectory as a TUM file."""
    path = jobs.trajectory_path(job_id)
    return FileResponse(path, media_type="text/plain", filename=f"{job_id}.tum")
