"""Helpers shared by the CLI commands: one-line errors and a rich progress bar."""

from __future__ import annotations

from collections.abc import Callable
from functools import wraps
from pathlib import Path
from typing import Annotated, Any

import typer
from rich.console import Console
from rich.progress import (
    BarColumn,
    MofNCompleteColumn,
    Progress,
    TextColumn,
    TimeElapsedColumn,
    TimeRemainingColumn,
)

from slamcore.io.bags import BagTopics

console = Console()
err_console = Console(stderr=True)


def fail(message: str) -> None:
    """Print ``error: message`` on stderr and exit with status 1 (no traceback)."""
    err_console.print(f"[bold red]error:[/] {message}", highlight=False, soft_wrap=True)
    raise typer.Exit(code=1)


def friendly_errors(func: Callable[..., Any]) -> Callable[..., Any]:
    """Turn expected exceptions (bad files, bad data) into one clear error line."""

    @wraps(func)
    def wrapper(*args: Any, **kwargs: Any) -> Any:
        try:
            return func(*args, **kwargs)
        except (typer.Exit, typer.Abort, KeyboardInterrupt):
            raise
        except (OSError, ValueError, KeyError) as exc:
            fail(str(exc) or exc.__class__.__name__)

    return wrapper


def progress_bar(transient: bool = False) -> Progress:
    """A rich progress bar with count, rate text, elapsed and remaining time."""
    return Progress(
        TextColumn("[bold]{task.description}"),
        BarColumn(),
        MofNCompleteColumn(),
        TextColumn("{task.fields[rate]}"),
        TimeElapsedColumn(),
        TimeRemainingColumn(),
        console=err_console,
        transient=transient,
    )


# Options of the commands that read logs: where a ROS bag keeps its data (ROS defaults).
ScanTopic = Annotated[str, typer.Option("--scan-topic", help="ROS bag: LaserScan topic")]
OdomTopic = Annotated[str, typer.Option("--odom-topic", help="ROS bag: Odometry topic")]
ImuTopic = Annotated[str, typer.Option("--imu-topic", help="ROS bag: Imu topic")]
BaseFrame = Annotated[str, typer.Option("--base-frame", help="ROS bag: the robot's base frame")]
BagOut = Annotated[
    Path | None,
    typer.Option(
        "--bag-out",
        help="also write a ROS bag: NAME.mcap (ROS 2 mcap), NAME.db3, NAME.bag (ROS 1) or a "
        "ROS 2 bag folder",
    ),
]
_DEFAULT_TOPICS = BagTopics()
DEFAULT_SCAN, DEFAULT_ODOM, DEFAULT_IMU, DEFAULT_BASE = (
    _DEFAULT_TOPICS.scan,
    _DEFAULT_TOPICS.odom,
    _DEFAULT_TOPICS.imu,
    _DEFAULT_TOPICS.base_frame,
)
