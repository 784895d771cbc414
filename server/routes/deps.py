"""FastAPI dependencies as ``Annotated`` aliases, and the helpers routes share."""

from __future__ import annotations

from typing import Annotated, Any

from fastapi import Depends, HTTPException, Request, status
from pydantic import ValidationError

from server.api.auth import Principal, principal_for_request, require_operator, require_viewer
from server.errors import NotFound
from server.features.jobs import JobManager
from server.sessions.manager import SessionManager
from server.sessions.session import Session
from server.settings import Settings
from server.storage.maps import MapStore


def get_settings(request: Request) -> Settings:
    return request.app.state.settings


def get_manager(request: Request) -> SessionManager:
    return request.app.state.manager


def get_maps(request: Request) -> MapStore:
    return request.app.state.maps


def get_jobs(request: Request) -> JobManager:
    return request.app.state.jobs


SettingsDep = Annotated[Settings, Depends(get_settings)]
ManagerDep = Annotated[SessionManager, Depends(get_manager)]
MapsDep = Annotated[MapStore, Depends(get_maps)]
JobsDep = Annotated[JobManager, Depends(get_jobs)]
AnyRole = Annotated[Principal, Depends(principal_for_request)]
Viewer = Annotated[Principal, Depends(require_viewer)]
Operator = Annotated[Principal, Depends(require_operator)]


def session_for_read(manager: SessionManager, session_id: str, principal: Principal) -> Session:
    session = _session_or_forbidden(manager, session_id, principal, "read")
    if not principal.can_read_robot(session.robot_id):
        raise HTTPException(status.HTTP_403_FORBIDDEN, "this token may not read this session")
    return session


def session_for_ingest(manager: SessionManager, session_id: str, principal: Principal) -> Session:
    session = _session_or_forbidden(manager, session_id, principal, "send data to")
    if not principal.can_ingest(session.robot_id):
        raise HTTPException(
            status.HTTP_403_FORBIDDEN, "this token may not send data to this session"
        )
    return session


def _session_or_forbidden(
    manager: SessionManager, session_id: str, principal: Principal, verb: str
) -> Session:
    """The session; a token that may not read every session (a robot's) gets the same 403 for
    a session that does not exist as for one that is not its own, so it cannot probe ids (the
    ingest WebSocket answers both with 1008 the same way)."""
    try:
        return manager.get(session_id)
    except NotFound:
        if principal.can_read():
            raise
        raise HTTPException(
            status.HTTP_403_FORBIDDEN, f"this token may not {verb} this session"
        ) from None


def config_error(exc: ValidationError, prefix: tuple[str, ...]) -> HTTPException:
    """A pydantic error inside a nested field (e.g. engine config) as a 422 naming the field."""
    detail: list[dict[str, Any]] = [
        {
            "loc": [*prefix, *[str(part) for part in error["loc"]]],
            "msg": error["msg"],
            "type": error["type"],
        }
        for error in exc.errors(include_url=False, include_input=False)
    ]
    return HTTPException(status.HTTP_422_UNPROCESSABLE_CONTENT, detail=detail)
