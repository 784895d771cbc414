"""Sessions: create, list, inspect, stop, resume; latest pose; and the REST ingest endpoints."""

from __future__ import annotations

import asyncio
from functools import partial
from typing import Annotated

from fastapi import APIRouter, HTTPException, Query, status
from pydantic import ValidationError

from server.api.schemas import (
    CheckpointsPublic,
    ImuBody,
    IngestResult,
    InitialPoseSet,
    LocalizationHandover,
    OdometryBody,
    PosePublic,
    ScanBody,
    SessionCreate,
    SessionPublic,
    SessionsPublic,
    problems,
)
from server.api.wire import FastJsonRoute
from server.errors import BadInput, Conflict
from server.routes.deps import (
    AnyRole,
    ManagerDep,
    MapsDep,
    Operator,
    Viewer,
    config_error,
    session_for_ingest,
    session_for_read,
)
from server.sessions import engine_io
from server.sessions.ingest_queue import IMU, ODOMETRY, SCAN, QueueClosed
from server.sessions.session import Session
from slamcore.types import LaserSpec, Pose2D

router = APIRouter(
    prefix="/api/v1", tags=["sessions"], responses=problems(401, 403), route_class=FastJsonRoute
)

WAIT_TIMEOUT_S = 30.0
THREAD_BATCH = 8
"""Batches longer than this are checked and queued in a worker thread, not on the event loop."""


@router.post(
    "/sessions",
    response_model=SessionPublic,
    status_code=status.HTTP_201_CREATED,
    responses=problems(400, 404, 409, 413, 429, 503),
)
async def create_session(
    body: SessionCreate, manager: ManagerDep, maps: MapsDep, principal: AnyRole
):
    """Start a session (an engine) for a robot."""
    if not (principal.can_operate() or principal.can_ingest(body.robot_id)):
        raise HTTPException(status.HTTP_403_FORBIDDEN, "this token may not create this session")
    laser = None
    if body.laser is not None:
        try:
            laser = LaserSpec.from_dict(body.laser.model_dump())
        except ValueError as exc:
            raise HTTPException(status.HTTP_400_BAD_REQUEST, f"laser: {exc}") from None
    map_grid = initial_pose = None
    if body.mode == "localization":
        if body.map_id is None:
            raise BadInput("localization needs map_id: the id of a saved map", "map_id")
        map_grid = await asyncio.to_thread(maps.load_grid, body.map_id)  # 404 naming map_id
        if body.initial_pose is not None:
            initial_pose = Pose2D(body.initial_pose.x, body.initial_pose.y, body.initial_pose.theta)
    elif body.map_id is not None or body.initial_pose is not None:
        field = "map_id" if body.map_id is not None else "initial_pose"
        raise BadInput(f"{field} is for localization mode only", field)
    try:
        session = await asyncio.to_thread(
            partial(
                manager.create,
                body.robot_id,
                body.mode,
                body.config,
                laser,
                body.seed,
                map_grid=map_grid,
                map_id=body.map_id,
                initial_pose=initial_pose,
                exclusive=not body.allow_concurrent,
                owner=principal.quota_key,
            )
        )
    except ValidationError as exc:
        raise config_error(exc, ("body", "config")) from None
    return session.public()


@router.post(
    "/sessions/{session_id}/initial_pose",
    response_model=SessionPublic,
    responses=problems(400, 404, 409, 413),
)
async def set_initial_pose(
    session_id: str, body: InitialPoseSet, manager: ManagerDep, principal: AnyRole
):
    """Re-initialize a localization session's particles about a pose (ROS ``/initialpose``)."""
    session = session_for_ingest(manager, session_id, principal)
    _require_localization(session)
    pose = Pose2D(body.x, body.y, body.theta)
    reset = partial(
        engine_io.set_initial_pose, pose=pose, sigma_xy=body.sigma_xy, sigma_theta=body.sigma_theta
    )
    await _call_engine(session, reset)
    return session.public()


@router.post(
    "/sessions/{session_id}/global_localization",
    response_model=SessionPublic,
    responses=problems(400, 404, 409),
)
async def start_global_localization(session_id: str, manager: ManagerDep, principal: AnyRole):
    """Spread a localization session's particles over the map's free space (AMCL's service)."""
    session = session_for_ingest(manager, session_id, principal)
    _require_localization(session)
    await _call_engine(session, engine_io.start_global_localization)
    return session.public()


@router.post(
    "/sessions/{session_id}/localize",
    response_model=SessionPublic,
    responses=problems(400, 404, 409, 503),
)
async def localize_on_saved_map(
    session_id: str,
    body: LocalizationHandover,
    manager: ManagerDep,
    maps: MapsDep,
    principal: Operator,
):
    """Finish a mapping session: save its map, then localize on it from the current pose.

    The session keeps its id and robot: the robot goes on sending odometry and scans to the
    same URLs (messages sent while it switches get 404). 409 naming ``mode`` unless the session
    maps, naming ``name`` when the map name is taken; 409 naming ``pose`` before its first pose.
    """
    session = manager.get(session_id)
    if session.mode != "mapping":
        raise Conflict(f"session {session.id} is in {session.mode} mode, not mapping", "mode")
    if session.estimate is None:
        raise Conflict("the session has no pose yet: send scans first", "pose")
    try:
        engine_io.check_localization_config(body.config)
    except ValidationError as exc:
        raise config_error(exc, ("body", "config")) from None
    meta = await save_session_map(session, maps, body.map_name)
    try:
        laser = await asyncio.wrap_future(session.call(lambda engine: engine.laser))
    except QueueClosed:
        raise Conflict("session is stopping") from None
    pose = session.estimate.pose  # the newest estimate, after every queued scan
    grid = await asyncio.to_thread(maps.load_grid, meta["id"])
    robot_id, seed, owner = session.robot_id, session.seed, session.owner
    await asyncio.to_thread(manager.remove, session_id, True)
    create = partial(manager.create, robot_id, "localization", body.config, laser, seed,
                     session_id=session_id, map_grid=grid, map_id=meta["id"],
                     initial_pose=pose, owner=owner)  # fmt: skip
    localizing = await asyncio.to_thread(create)
    reset = partial(engine_io.set_initial_pose, pose=pose, sigma_xy=body.sigma_xy,
                    sigma_theta=body.sigma_theta)  # fmt: skip
    await _call_engine(localizing, reset)
    return localizing.public()


def _require_localization(session: Session) -> None:
    if session.mode != "localization":
        raise Conflict(f"session {session.id} is in {session.mode} mode, not localization", "mode")


async def _call_engine(session: Session, function) -> None:
    """Run ``function(engine)`` in the session's worker, in order with its sensor data."""
    try:
        await asyncio.wait_for(asyncio.wrap_future(session.call(function)), WAIT_TIMEOUT_S)
    except QueueClosed:
        raise Conflict("session is stopping") from None
    except ValueError as exc:  # e.g. a map without free space for global localization
        raise BadInput(str(exc)) from None


@router.get("/sessions", response_model=SessionsPublic)
async def list_sessions(manager: ManagerDep, principal: AnyRole):
    """Live sessions with their statistics."""
    sessions = [s.public() for s in manager.list_sessions() if principal.can_read_robot(s.robot_id)]
    return {"sessions": sessions}


@router.get("/sessions/{session_id}", response_model=SessionPublic, responses=problems(404))
async def get_session(session_id: str, manager: ManagerDep, principal: AnyRole):
    """Status and statistics of one session."""
    return session_for_read(manager, session_id, principal).public()


@router.delete(
    "/sessions/{session_id}", response_model=SessionPublic, responses=problems(400, 404, 409)
)
async def delete_session(
    session_id: str,
    manager: ManagerDep,
    maps: MapsDep,
    principal: Operator,
    save_map_as: Annotated[
        str | None, Query(max_length=64, description="Save the map under this name first.")
    ] = None,
):
    """Stop a session, optionally saving its map first (if the save fails, nothing is stopped)."""
    session = manager.get(session_id)
    if save_map_as is not None:
        await save_session_map(session, maps, save_map_as)
    public = session.public()
    await asyncio.to_thread(manager.remove, session_id, True)
    public["status"] = "stopped"
    return public


async def save_session_map(session: Session, maps, name: str) -> dict:
    """Take the map and trajectory in the session's worker, write files in another thread."""
    maps.check_available(name)  # fail fast; the save itself reserves the name
    try:
        grid, trajectory = await asyncio.wrap_future(
            session.call(engine_io.export_grid_and_trajectory)
        )
    except QueueClosed:
        raise Conflict("session is stopping") from None
    return await asyncio.to_thread(maps.save_grid, name, grid, trajectory, "session", session.id)


@router.get(
    "/sessions/{session_id}/pose", response_model=PosePublic | None, responses=problems(404)
)
async def get_pose(session_id: str, manager: ManagerDep, principal: AnyRole):
    """The latest pose of the session (null before the first scan)."""
    return session_for_read(manager, session_id, principal).pose_dict()


@router.get("/checkpoints", response_model=CheckpointsPublic)
async def list_checkpoints(manager: ManagerDep, principal: Viewer):
    """Stored sessions that a restarted server can resume."""
    return {"checkpoints": await asyncio.to_thread(manager.checkpoints)}


@router.post(
    "/checkpoints/{session_id}/resume",
    response_model=SessionPublic,
    responses=problems(400, 404, 409, 503),
)
async def resume_session(session_id: str, manager: ManagerDep, principal: Operator):
    """Resume a stored session from its last checkpoint, under the same id."""
    session = await asyncio.to_thread(manager.resume, session_id)
    return session.public()


# --- REST ingest ---------------------------------------------------------------------------


def _result(session: Session, accepted: int, rate_limited: int, poses=None) -> dict:
    stats = session.stats()
    return {
        "accepted": accepted,
        "rate_limited": rate_limited,
        "dropped_total": stats["scans_dropped"],
        "queue_depth": stats["queue_depth"],
        "poses": poses,
    }


@router.post(
    "/sessions/{session_id}/odometry",
    response_model=IngestResult,
    responses=problems(400, 404, 409, 413, 503),
)
async def post_odometry(
    session_id: str, body: OdometryBody, manager: ManagerDep, principal: AnyRole
):
    """Wheel odometry: one message or a list (time-ordered; taken whole or not at all)."""
    session = session_for_ingest(manager, session_id, principal)
    return await _submit_sensor(session, ODOMETRY, body)


@router.post(
    "/sessions/{session_id}/imu",
    response_model=IngestResult,
    responses=problems(400, 404, 409, 413, 503),
)
async def post_imu(session_id: str, body: ImuBody, manager: ManagerDep, principal: AnyRole):
    """IMU samples: one message or a list (time-ordered; taken whole or not at all)."""
    session = session_for_ingest(manager, session_id, principal)
    return await _submit_sensor(session, IMU, body)


async def _off_loop(batch: list, work):
    """``work()`` inline for a short batch, in a worker thread for a long one."""
    if len(batch) > THREAD_BATCH:
        return await asyncio.to_thread(work)
    return work()


async def _submit_sensor(session: Session, kind: str, body) -> dict:
    """Queue odometry or IMU messages up to the rate limit, all or none of those."""
    messages = body if isinstance(body, list) else [body]
    admitted = messages[: session.admit(kind, len(messages))]
    await _off_loop(admitted, lambda: session.submit_many([m.to_message() for m in admitted]))
    return _result(session, len(admitted), len(messages) - len(admitted))


@router.post(
    "/sessions/{session_id}/scans",
    response_model=IngestResult,
    responses=problems(400, 404, 409, 413, 503),
)
async def post_scans(
    session_id: str,
    body: ScanBody,
    manager: ManagerDep,
    principal: AnyRole,
    wait: Annotated[bool, Query(description="Wait for and return the pose of each scan.")] = False,
):
    """Laser scans: one or a list (all or none). With ``wait=true`` their poses come back."""
    session = session_for_ingest(manager, session_id, principal)
    messages = body if isinstance(body, list) else [body]
    admitted = messages[: session.admit(SCAN, len(messages))]
    futures = await _off_loop(
        admitted, lambda: session.submit_scans([dict(message) for message in admitted])
    )  # all or none of the admitted ones
    futures += [None] * (len(messages) - len(admitted))  # over the rate limit: no pose
    poses = None
    if wait:
        poses = []
        for future in futures:
            if future is None:
                poses.append(None)
                continue
            try:
                result = await asyncio.wait_for(asyncio.wrap_future(future), WAIT_TIMEOUT_S)
            except Exception:  # dropped, stopped, timed out, or the engine refused it
                result = None
            poses.append(None if result is None else engine_io.pose_to_dict(*result))
    return _result(session, len(admitted), len(messages) - len(admitted), poses)
