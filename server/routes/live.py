"""WebSockets: robot ingest (``/ingest``) and the live viewer stream (``/stream``).

Ingest protocol (JSON text frames, one message each):

- robot -> server: ``{"type": "odometry" | "imu" | "scan", ...fields as in the REST bodies}``,
  optionally with ``"id"`` (any JSON value), echoed in the answer.
- server -> robot: for every scan ``{"type": "pose", "id": ..., ...pose}``, or
  ``{"type": "dropped", "id": ..., "reason": "queue_full" | "rate_limit"}`` when the session
  queue was full or the robot sent faster than ``max_scan_rate_hz``; for a bad message
  ``{"type": "error", "status": 400 | 409 | 422, "field": ..., "message": ..., "id": ...}``.
  Bad messages never close the connection.

A message is parsed (orjson), then checked against the session's rate limit before it is
validated, so a flooding robot's excess costs the event loop one parse each.

The connection closes with 1008 when the token may not use the session; with 4404 when the
session does not exist and the token may read every session (a robot token gets 1008 for an
unknown session too, so it cannot probe for other robots' session ids).
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
from typing import Any

from fastapi import APIRouter, WebSocket, WebSocketDisconnect
from pydantic import ValidationError

from server.api import wire
from server.api.auth import principal_for_websocket
from server.api.schemas import ImuIn, OdometryIn, ScanIn
from server.errors import NotFound, ServiceError
from server.sessions import engine_io
from server.sessions.ingest_queue import SCAN
from server.sessions.stream import StreamClient

log = logging.getLogger("slam.server")

router = APIRouter(prefix="/api/v1", tags=["live"])

POLICY_VIOLATION = 1008
SENDER_QUEUE = 4096
SENSOR_BODIES = {"odometry": OdometryIn, "imu": ImuIn}  # scans: built against the session laser


async def _accept_session(websocket: WebSocket, session_id: str, ingest: bool):
    principal = principal_for_websocket(websocket)
    manager = websocket.app.state.manager
    await websocket.accept()
    if principal is None:  # the token first: an unknown caller learns nothing about ids
        await websocket.close(code=POLICY_VIOLATION, reason="missing or unknown token")
        return None
    try:
        session = manager.get(session_id)
    except NotFound as exc:
        if principal.can_read():  # viewers and operators may list the sessions anyway
            await websocket.close(code=4404, reason=exc.message[:120])
        else:
            await websocket.close(code=POLICY_VIOLATION, reason="not allowed")
        return None
    allowed = (
        principal.can_ingest(session.robot_id) if ingest
        else principal.can_read_robot(session.robot_id)
    )  # fmt: skip
    if not allowed:
        await websocket.close(code=POLICY_VIOLATION, reason="not allowed")
        return None
    return session


def _error(status: int, message: str, field: str | None, message_id: Any) -> dict[str, Any]:
    return {"type": "error", "status": status, "field": field, "message": message, "id": message_id}


def _dropped(message_id: Any, reason: str) -> dict[str, Any]:
    return {"type": "dropped", "id": message_id, "reason": reason}


def _validation_error(exc: ValidationError, message_id: Any) -> dict[str, Any]:
    first = exc.errors(include_url=False, include_input=False)[0]
    field = ".".join(str(part) for part in first["loc"]) or None
    return _error(422, f"{field}: {first['msg']}", field, message_id)


@router.websocket("/sessions/{session_id}/ingest")
async def ingest_socket(websocket: WebSocket, session_id: str):
    """Robot ingest: odometry, IMU and scans in; one pose (or error) out per scan."""
    session = await _accept_session(websocket, session_id, ingest=True)
    if session is None:
        return
    metrics = websocket.app.state.metrics
    metrics.ingest_clients.inc()
    outbox: asyncio.Queue[dict[str, Any]] = asyncio.Queue(SENDER_QUEUE)
    pending: set[asyncio.Task] = set()

    async def sender() -> None:
        while True:
            reply = await outbox.get()
            await websocket.send_text(wire.dumps(reply))

    async def answer(future, message_id: Any) -> None:
        try:
            result = await asyncio.wrap_future(future)
        except Exception as exc:
            reply = _error(400, str(exc) or "scan failed", None, message_id)
        else:
            if result is None:
                reply = _dropped(message_id, "queue_full")
            else:
                reply = {"type": "pose", "id": message_id, **engine_io.pose_to_dict(*result)}
        await outbox.put(reply)

    send_task = asyncio.create_task(sender())
    try:
        while True:
            frame = await websocket.receive()
            if frame["type"] == "websocket.disconnect":
                break
            text = frame.get("text")
            if text is None:  # a binary frame: the protocol is JSON text, answer and go on
                reply = _error(400, "binary frames are not supported: send JSON text", None, None)
            else:
                reply = _handle(session, text, answer, pending)
            if reply is not None:
                await outbox.put(reply)
    except (WebSocketDisconnect, RuntimeError):
        pass
    finally:
        metrics.ingest_clients.dec()
        send_task.cancel()
        for task in pending:
            task.cancel()
        with contextlib.suppress(asyncio.CancelledError, Exception):
            await send_task


def _handle(session, text: str, answer, pending: set) -> dict[str, Any] | None:
    """Validate and queue one ingest message; return an immediate error reply, if any."""
    try:
        data = wire.loads(text)
    except (ValueError, RecursionError):  # json.JSONDecodeError is a ValueError
        return _error(400, "message is not JSON", None, None)
    if not isinstance(data, dict):
        return _error(422, "message must be a JSON object with a type", "type", None)
    message_id = data.pop("id", None)
    kind = data.pop("type", None)
    sensor_body = SENSOR_BODIES.get(kind) if isinstance(kind, str) else None
    if (sensor_body is not None or kind == SCAN) and not session.admit(kind):
        # Over the rate limit: counted by the session, never validated; a scan gets an answer.
        return _dropped(message_id, "rate_limit") if kind == SCAN else None
    try:
        if sensor_body is not None:
            session.submit(sensor_body.model_validate(data).to_message())
        elif kind == SCAN:
            future = session.submit_scan(dict(ScanIn.model_validate(data)))
            task = asyncio.get_running_loop().create_task(answer(future, message_id))
            pending.add(task)
            task.add_done_callback(pending.discard)
        else:
            return _error(422, "type must be odometry, imu or scan", "type", message_id)
    except ValidationError as exc:
        return _validation_error(exc, message_id)
    except ServiceError as exc:
        return _error(exc.status_code, exc.message, exc.field, message_id)
    except ValueError as exc:
        return _error(400, str(exc), getattr(exc, "field", None), message_id)
    return None


@router.websocket("/sessions/{session_id}/stream")
async def stream_socket(websocket: WebSocket, session_id: str):
    """Live map (full, then tile deltas), pose, scene and status for viewers."""
    session = await _accept_session(websocket, session_id, ingest=False)
    if session is None:
        return
    app = websocket.app
    client = StreamClient(websocket, session, app.state.settings, app.state.metrics)
    app.state.metrics.stream_clients.inc()
    app.state.stream_clients.add(client)
    session.watch(+1)

    async def drain() -> None:
        # Viewers send nothing we need (text or binary); reading notices when they leave.
        while (await websocket.receive())["type"] != "websocket.disconnect":
            pass

    reader = asyncio.create_task(drain())
    writer = asyncio.create_task(client.run())
    try:
        await asyncio.wait({reader, writer}, return_when=asyncio.FIRST_COMPLETED)
    finally:
        session.watch(-1)
        app.state.stream_clients.discard(client)
        app.state.metrics.stream_clients.dec()
        for task in (reader, writer):
            task.cancel()
        for task in (reader, writer):
            with contextlib.suppress(asyncio.CancelledError, Exception):
                await task
        if writer.done() and not writer.cancelled() and writer.exception() is None:
            with contextlib.suppress(Exception):
                await websocket.close()
