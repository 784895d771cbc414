"""Operations and page support: health, readiness, metrics, client config, logs folder."""

from __future__ import annotations

from fastapi import APIRouter, Request, Response, status
from fastapi.responses import JSONResponse, PlainTextResponse
from prometheus_client import CONTENT_TYPE_LATEST

from server.api.schemas import ConfigPublic, LogsPublic, json_problems, problems
from server.routes.deps import SettingsDep, Viewer
from server.routes.jobs import LOG_SUFFIXES
from server.storage.files import is_inside

router = APIRouter(tags=["operations"])


@router.get("/healthz")
async def healthz():
    """The process is up."""
    return {"status": "ok"}


@router.get("/readyz", responses={503: {"description": "Warming up, or the warm-up failed."}})
async def readyz(request: Request):
    """Ready once the numba kernels are compiled and an engine ran (503 before, or on failure)."""
    finished = request.app.state.ready.is_set()
    error = request.app.state.warmup_error
    ready = finished and error is None
    body = {"ready": ready, "warming_up": not finished, "error": error}
    return JSONResponse(body, status_code=status.HTTP_200_OK if ready else 503)


@router.get(
    "/metrics",
    response_class=PlainTextResponse,
    responses={200: {"content": {"text/plain": {"schema": {"type": "string"}}}}}
    | json_problems(401, 403),
)
async def metrics(request: Request, principal: Viewer):
    """Prometheus text format (a viewer or operator token when tokens are set)."""
    return Response(request.app.state.metrics.render(), media_type=CONTENT_TYPE_LATEST)


@router.get("/api/v1/config", response_model=ConfigPublic)
async def get_config(request: Request, settings: SettingsDep):
    """What the dashboard needs before it logs in (public)."""
    return {
        "auth_required": settings.auth_required,
        "viser_url": request.app.state.viser_url,
        "version": request.app.version,
    }


@router.get("/api/v1/logs", response_model=LogsPublic, responses=problems(401, 403))
async def list_logs(settings: SettingsDep, principal: Viewer):
    """Replayable logs in the logs folder (paths relative to it; no symlinks out of it)."""
    root = settings.resolved_logs_dir
    logs = []
    if root.is_dir():
        for path in sorted(root.rglob("*")):
            relative = path.relative_to(root)
            if any(part.startswith(".") for part in relative.parts):
                continue
            if not is_inside(root, path):  # a symlink out of the folder
                continue
            if path.is_file() and path.suffix.lower() in LOG_SUFFIXES:
                logs.append({"name": relative.as_posix(), "size": path.stat().st_size})
    return {"logs": logs}
