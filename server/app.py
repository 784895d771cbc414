"""``create_app()``: wires settings, stores, the session manager, routers and the dashboard."""

from __future__ import annotations

import asyncio
import logging
import re
import threading
from contextlib import asynccontextmanager
from importlib import resources
from pathlib import Path

from fastapi import FastAPI, Request
from fastapi.exception_handlers import http_exception_handler
from fastapi.exceptions import RequestValidationError
from fastapi.responses import FileResponse, JSONResponse
from fastapi.staticfiles import StaticFiles
from starlette.exceptions import HTTPException as StarletteHTTPException

from server.api.auth import TokenAuth
from server.api.limits import BodyLimitMiddleware
from server.api.metrics import Metrics
from server.errors import ServiceError
from server.features.fleet import Fleet
from server.features.jobs import JobManager
from server.features.orders import TRACK_PERIOD_S, OrderBook
from server.features.places import PlaceBook
from server.features.retention import Retention
from server.features.viewer3d import Viewer3D
from server.routes import fleet, jobs, live, maps, ops, orders, places, sessions
from server.sessions.backend import InProcessBackend, SessionBackend
from server.sessions.ingest_queue import QueueClosed
from server.sessions.manager import SessionManager
from server.sessions.warmup import warm_up
from server.settings import Settings
from server.storage.maps import MapStore
from server.storage.ownership import Ownership
from server.storage.store import Store
from slamcore.io.carmen_format import LogLimits
from slamcore.types import SensorDataError

log = logging.getLogger("slam.server")

VERSION = "0.1.0"
IDLE_CHECK_MAX_PERIOD_S = 30.0
SWEEP_PERIOD_S = 3600.0
"""Seconds between two sweeps of finished jobs' files (also one at startup)."""


def web_root() -> Path:
    """The dashboard's folder (the ``web`` package: index.html and assets/)."""
    return Path(str(resources.files("web")))


def _session_backend(settings: Settings) -> SessionBackend:
    """Where live sessions' engines run: ``SLAM_BACKEND`` (ray connects to the cluster)."""
    if settings.backend == "ray":
        from server.sessions.ray_backend import RayBackend  # Ray is imported only when used

        return RayBackend(settings)
    return InProcessBackend()


def _start_viewer(app: FastAPI, settings: Settings, manager: SessionManager):
    if not settings.viser_enabled:
        return None
    try:
        viewer = Viewer3D(manager, host=settings.host, port=settings.viser_port)
        viewer.start()
    except ImportError as exc:  # viser is not installed
        log.warning("3-D view unavailable: %s", exc)
        return None
    except Exception as exc:  # the API must come up even if the 3-D view cannot
        log.warning("3-D view failed to start: %r", exc)
        return None
    host = "127.0.0.1" if settings.host in ("0.0.0.0", "::") else settings.host
    app.state.viser_url = getattr(viewer, "url", None) or f"http://{host}:{settings.viser_port}"
    return viewer


def _start_foxglove(app: FastAPI, settings: Settings, manager: SessionManager):
    app.state.foxglove_url = None
    if settings.foxglove_port is None:
        return None
    from server.features.foxglove_view import FoxgloveView  # heavy: only when the view is on

    view = FoxgloveView(manager, "127.0.0.1", settings.foxglove_port, settings.stream_max_particles)
    view.start()
    app.state.foxglove_url = view.url
    return view


def _ownership(store: Store, settings: Settings) -> Ownership:
    """This server's robot claims; at startup none are live, so its old claims go.

    On the embedded SQLite index this server is the only one, so every old claim goes (a
    restart under another port must not wait out its own leases).
    """
    ownership = Ownership(store, settings.resolved_server_id, settings.ownership_lease_s)
    ownership.release_all(everyone=not store.shared)
    return ownership


def create_app(settings: Settings | None = None, on_ready=None) -> FastAPI:
    """Build the app. ``on_ready(app)`` runs in a thread once the JIT warm-up finished.

    ``app.state.ready`` is set when the warm-up finished; ``app.state.warmup_error`` says if it
    failed (then ``/readyz`` stays 503).
    """
    settings = settings or Settings()
    settings.check_safe_to_bind()

    @asynccontextmanager
    async def lifespan(app: FastAPI):
        data = Path(settings.data_dir)
        data.mkdir(parents=True, exist_ok=True)
        store = Store(settings.database_url or data / "index.sqlite")
        ownership = _ownership(store, settings)
        metrics = Metrics()
        backend = _session_backend(settings)
        manager = SessionManager(settings, store, metrics, ownership, backend)
        metrics.watch_sessions(manager.list_sessions)
        map_store = MapStore(data / "maps", store, settings.max_import_cells)
        map_store.reconcile()
        job_manager = JobManager(
            store, manager, map_store, data / "jobs", settings.max_concurrent_jobs,
            LogLimits(settings.log_limit_bytes, settings.log_line_limit_bytes),
            uploads=data / "uploads",
            retention=Retention(settings.job_retention_days, settings.job_retention_count),
            server_id=ownership.server_id,
        )  # fmt: skip
        job_manager.metrics = metrics
        job_manager.reconcile()
        job_manager.sweep(startup=not store.shared)  # shared: others may be uploading
        app.state.store, app.state.metrics, app.state.manager = store, metrics, manager
        app.state.maps, app.state.jobs = map_store, job_manager
        app.state.orders = OrderBook(store, manager)
        app.state.places = PlaceBook(store, map_store)
        app.state.fleet = Fleet(
            store, app.state.places, manager, settings.order_dwell_s,
            settings.min_localization_score,
        )  # fmt: skip
        tracker = asyncio.create_task(_track_orders(app.state.orders, app.state.fleet))
        housekeeping = [
            asyncio.create_task(_every(SWEEP_PERIOD_S, job_manager.sweep, "job sweep")),
            asyncio.create_task(
                _every(ownership.lease_s / 3, manager.renew_claims, "robot lease renewal")
            ),
        ]
        if settings.session_idle_timeout_s > 0:
            period = min(settings.session_idle_timeout_s / 4, IDLE_CHECK_MAX_PERIOD_S)
            expiry = _every(period, manager.expire_idle, "idle session expiry")
            housekeeping.append(asyncio.create_task(expiry))
        app.state.viser_url = None
        viewer = _start_viewer(app, settings, manager)
        foxglove_view = _start_foxglove(app, settings, manager)

        def warm() -> None:
            try:
                if settings.warmup:
                    warm_up()
            except Exception as exc:
                app.state.warmup_error = repr(exc)
                log.exception("JIT warm-up failed")
            app.state.ready.set()
            if on_ready is not None:
                on_ready(app)

        threading.Thread(target=warm, name="jit-warmup", daemon=True).start()
        try:
            yield
        finally:
            tracker.cancel()
            for task in housekeeping:
                task.cancel()
            job_manager.shutdown()
            manager.shutdown()
            backend.close()
            if foxglove_view is not None:
                foxglove_view.stop()
            if viewer is not None:
                try:
                    viewer.stop()
                except Exception as exc:
                    log.warning("3-D view did not stop cleanly: %r", exc)
            store.close()

    app = FastAPI(
        title="wardslam",
        version=VERSION,
        summary="SLAM server for indoor service robots: sessions, ingest, live maps, replay.",
        lifespan=lifespan,
    )
    app.state.settings = settings
    app.state.auth = TokenAuth(settings)
    app.state.ready = threading.Event()
    app.state.warmup_error = None
    app.state.viser_url = None
    app.state.foxglove_url = None
    app.state.stream_clients = set()
    app.add_middleware(
        BodyLimitMiddleware,
        limit=settings.body_limit_bytes,
        upload_limit=settings.upload_limit_bytes,
    )
    _add_error_handlers(app)
    for module in (sessions, live, maps, places, jobs, orders, fleet, ops):
        app.include_router(module.router)
    _add_dashboard(app)
    _declare_bearer(app)
    return app


def _declare_bearer(app: FastAPI) -> None:
    """Declare the bearer token in the OpenAPI document, on every route that answers 401.

    The routes read the token themselves (``server.api.auth``: header or ``?token=``), so
    FastAPI does not know about it; declaring it lets clients and API testers send it.
    """
    build = app.openapi

    def openapi() -> dict:
        if app.openapi_schema is None:
            schema = build()
            schema.setdefault("components", {})["securitySchemes"] = {
                "bearer": {"type": "http", "scheme": "bearer"}
            }
            for operations in schema["paths"].values():
                for operation in operations.values():
                    if "401" in operation.get("responses", {}):
                        operation["security"] = [{"bearer": []}]
        return app.openapi_schema

    app.openapi = openapi


async def _track_orders(book: OrderBook, fleet: Fleet) -> None:
    while True:
        await asyncio.sleep(TRACK_PERIOD_S)
        try:
            book.track()
            await asyncio.to_thread(fleet.tick)
        except Exception as exc:  # tracking must outlive any bad record
            log.warning("order tracking failed: %r", exc)


async def _every(period_s: float, work, what: str) -> None:
    """Run the blocking ``work()`` in a worker thread every ``period_s`` seconds."""
    while True:
        await asyncio.sleep(period_s)
        try:
            await asyncio.to_thread(work)
        except Exception as exc:  # housekeeping must outlive any one failure
            log.warning("%s failed: %r", what, exc)


def _add_error_handlers(app: FastAPI) -> None:
    @app.exception_handler(ServiceError)
    async def service_error(request: Request, exc: ServiceError):
        if exc.status_code == 422:  # every 422 has one shape, the schema's HTTPValidationError
            loc = ["body", *(exc.field.split(".") if exc.field else [])]
            detail = [{"loc": loc, "msg": exc.message, "type": "value_error"}]
            return JSONResponse({"detail": detail, "field": exc.field}, 422)
        return JSONResponse({"detail": exc.message, "field": exc.field}, exc.status_code)

    @app.exception_handler(StarletteHTTPException)
    async def http_error(request: Request, exc: StarletteHTTPException):
        if exc.status_code == 400 and exc.detail == BODY_PARSE_ERROR:
            # A body that is not UTF-8 fails before FastAPI's JSON parse: the same 422.
            detail = [{"loc": ["body"], "msg": "JSON decode error", "type": "json_invalid"}]
            return JSONResponse({"detail": detail, "field": None}, 422)
        allowed = _allowed_methods(request) if exc.status_code == 405 else []
        if allowed:
            headers = dict(exc.headers or {}) | {"Allow": ", ".join(allowed)}
            exc = StarletteHTTPException(405, exc.detail, headers)
        return await http_exception_handler(request, exc)

    @app.exception_handler(SensorDataError)
    async def sensor_error(request: Request, exc: SensorDataError):
        return JSONResponse({"detail": exc.message, "field": exc.field}, 400)

    @app.exception_handler(QueueClosed)
    async def queue_closed(request: Request, exc: QueueClosed):
        return JSONResponse({"detail": "session is stopping", "field": None}, 503)

    @app.exception_handler(RequestValidationError)
    async def validation_error(request: Request, exc: RequestValidationError):
        errors = [
            {"loc": list(e.get("loc", ())), "msg": e.get("msg"), "type": e.get("type")}
            for e in exc.errors()
        ]
        first = errors[0]["loc"] if errors else []
        field = ".".join(str(part) for part in first[1:]) or None
        return JSONResponse({"detail": errors, "field": field}, 422)


BODY_PARSE_ERROR = "There was an error parsing the body"
"""FastAPI's 400 detail for a JSON body it could not decode (e.g. not UTF-8)."""


def _allowed_methods(request: Request) -> list[str]:
    """The methods of the path's most specific OpenAPI path (Starlette names one route's).

    Most specific: the fewest parameters, then the most literal characters, so that
    ``/jobs/upload`` is not taken for ``/jobs/{job_id}``, nor ``/maps/1.pgm`` for ``/maps/{id}``.
    """
    paths = getattr(request.app.state, "path_methods", None)
    if paths is None:
        paths = []
        for template, operations in request.app.openapi()["paths"].items():
            pattern = re.sub(r"\\\{[^/]+?\\\}", "[^/]+", re.escape(template))
            methods = {method.upper() for method in operations}
            if "GET" in methods:
                methods.add("HEAD")
            literal = re.sub(r"\{[^/]+?\}", "", template)
            specificity = (template.count("{"), -len(literal))
            paths.append((specificity, re.compile(f"^{pattern}$"), methods))
        request.app.state.path_methods = sorted(paths, key=lambda entry: entry[0])
    path = request.url.path
    matching = [(rank, methods) for rank, pattern, methods in paths if pattern.match(path)]
    if not matching:  # a route outside the OpenAPI document (the dashboard page)
        return []
    return sorted({m for rank, methods in matching if rank == matching[0][0] for m in methods})


def _add_dashboard(app: FastAPI) -> None:
    root = web_root()
    app.mount("/assets", StaticFiles(directory=root / "assets", check_dir=False), name="assets")

    @app.get("/", include_in_schema=False)
    async def index():
        page = root / "index.html"
        if not page.exists():
            return JSONResponse({"detail": "dashboard not installed"}, 404)
        return FileResponse(page, media_type="text/html")
