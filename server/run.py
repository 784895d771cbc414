"""Start uvicorn with the app; print the URL; optionally start the demo robot once ready."""

from __future__ import annotations

import logging
import sys
import time

import uvicorn

from server.app import create_app
from server.features.delivery_demo import DeliveryDemo
from server.features.demo import DemoRobot
from server.settings import Settings
from slamcore.datasets import datasets_dir

log = logging.getLogger("slam.server")


def _url(settings: Settings, port: int) -> str:
    host = "127.0.0.1" if settings.host in ("0.0.0.0", "::") else settings.host
    if ":" in host:
        host = f"[{host}]"
    return f"http://{host}:{port}/"


def serve_forever(settings: Settings, demo: bool = False, log_level: str = "info") -> None:
    """Run until interrupted. With ``demo`` a simulated robot maps through the public API and a
    simulated courier delivers random orders on the ward's saved map."""
    logging.basicConfig(
        level=log_level.upper(), format="%(asctime)s %(levelname)s %(name)s: %(message)s"
    )
    logging.getLogger("httpx").setLevel(logging.WARNING)  # the demo clients poll
    if demo and settings.logs_dir is None:
        shared = datasets_dir()
        if shared is not None:
            settings = settings.model_copy(update={"logs_dir": shared})
    server_box: dict[str, uvicorn.Server] = {}

    def on_ready(app) -> None:
        server = server_box["server"]
        for _ in range(300):
            if server.started:
                break
            time.sleep(0.1)
        port = settings.port
        if server.servers and server.servers[0].sockets:
            port = server.servers[0].sockets[0].getsockname()[1]
        print(f"SLAM server ready: dashboard at {_url(settings, port)}", flush=True)
        if app.state.viser_url:
            print(f"3-D view at {app.state.viser_url}", flush=True)
        if app.state.foxglove_url:
            print(f"Foxglove live view at {app.state.foxglove_url}", flush=True)
        if demo:
            token = next(iter(settings.operator_tokens), None)
            robot = DemoRobot(f"http://127.0.0.1:{port}", token=token)
            app.state.demo = robot
            robot.start()
            deliveries = DeliveryDemo(f"http://127.0.0.1:{port}", token=token)
            app.state.delivery_demo = deliveries
            deliveries.start()

    if not settings.auth_required:
        print(
            f"NOTE: no tokens configured: the API is open to anyone who can reach "
            f"{settings.host} (allowed on loopback only)",
            file=sys.stderr,
            flush=True,
        )
    print(
        "Warming up the SLAM kernels (the first start compiles them: up to a minute); "
        "the dashboard URL follows when ready.",
        file=sys.stderr,
        flush=True,
    )
    app = create_app(settings, on_ready=on_ready)
    config = uvicorn.Config(
        app,
        host=settings.host,
        port=settings.port,
        log_level=log_level,
        ws_max_size=settings.body_limit_bytes,
        lifespan="on",
    )
    server = uvicorn.Server(config)
    server_box["server"] = server
    server.run()
    for name in ("demo", "delivery_demo"):
        demo_robot = getattr(app.state, name, None)
        if demo_robot is not None:
            demo_robot.stop()
