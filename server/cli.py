"""Entry point of the ``slam`` console script: slamcore's commands plus ``slam serve``."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from slamcore.cli import app
from slamcore.cli.common import fail


def register(app: typer.Typer) -> None:
    """Add ``serve`` to the ``slam`` app (once)."""
    if any(command.name == "serve" for command in app.registered_commands):
        return

    @app.command("serve")
    def serve(
        host: Annotated[str | None, typer.Option(help="Bind address [SLAM_HOST].")] = None,
        port: Annotated[int | None, typer.Option(help="HTTP port [SLAM_PORT].")] = None,
        data_dir: Annotated[
            Path | None, typer.Option(help="Maps, jobs, checkpoints [SLAM_DATA_DIR].")
        ] = None,
        logs_dir: Annotated[
            Path | None, typer.Option(help="Replayable logs [SLAM_LOGS_DIR].")
        ] = None,
        demo: Annotated[
            bool,
            typer.Option(
                "--demo", help="Also drive a simulated hospital robot and a delivery courier."
            ),
        ] = False,
        viser: Annotated[
            bool | None, typer.Option("--viser/--no-viser", help="3-D view [SLAM_VISER_ENABLED].")
        ] = None,
        viser_port: Annotated[int | None, typer.Option(help="3-D view port.")] = None,
        foxglove_port: Annotated[
            int | None, typer.Option(help="Foxglove live view port [SLAM_FOXGLOVE_PORT].")
        ] = None,
        log_level: Annotated[str, typer.Option(help="debug, info, warning.")] = "info",
    ) -> None:
        """Run the SLAM web service (API, live streams, dashboard, 3-D view)."""
        # pydantic-settings, uvicorn, FastAPI and the engine load only to serve, so that the
        # other slam commands start fast
        from server.run import serve_forever
        from server.settings import Settings

        overrides = {
            key: value
            for key, value in {
                "host": host,
                "port": port,
                "data_dir": data_dir,
                "logs_dir": logs_dir,
                "viser_enabled": viser,
                "viser_port": viser_port,
                "foxglove_port": foxglove_port,
            }.items()
            if value is not None
        }
        try:
            settings = Settings(**overrides)
            settings.check_safe_to_bind()
        except ValueError as exc:
            fail(str(exc))
        serve_forever(settings, demo=demo, log_level=log_level)


def register_courier(app: typer.Typer) -> None:
    """Add ``courier`` to the ``slam`` app (once)."""
    if any(command.name == "courier" for command in app.registered_commands):
        return

    @app.command("courier")
    def courier(
        map_id: Annotated[str, typer.Argument(help="Saved map (id) of the world's true map.")],
        server: Annotated[str, typer.Option(help="The server's base URL.")] = (
            "http://127.0.0.1:8000"
        ),
        robot_id: Annotated[str, typer.Option(help="The robot's fleet id.")] = "courier-1",
        token: Annotated[str | None, typer.Option(help="Bearer token (operator or robot).")] = None,
        world: Annotated[str, typer.Option(help="Simulated world (its map is map_id).")] = (
            "hospital"
        ),
        speed: Annotated[
            float, typer.Option(help="Times real time; 0 = as fast as the server answers.")
        ] = 1.0,
    ) -> None:
        """Drive a simulated delivery robot that takes its orders from a server's fleet API."""
        import time

        from server.features.courier import Courier

        robot = Courier(
            server, map_id, robot_id=robot_id, token=token, world=world, speed=speed or None
        )
        robot.start()
        seen = 0
        try:
            while robot.error is None:
                for arrival in robot.arrivals[seen:]:
                    typer.echo(
                        f"{arrival['orderId']}: reached {arrival['nodeId']} "
                        f"{arrival['true_error_m']:.3f} m from it (true pose)"
                    )
                seen = len(robot.arrivals)
                time.sleep(0.5)
        except KeyboardInterrupt:
            pass
        finally:
            robot.stop()
        if robot.error is not None:
            fail(f"the courier stopped: {robot.error}")


def _register_server_commands() -> None:
    register(app)
    register_courier(app)


def main() -> None:
    _register_server_commands()
    app()


if __name__ == "__main__":
    main()
