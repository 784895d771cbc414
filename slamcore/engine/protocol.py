"""What every engine answers: the contract that the server, the replay and the CLI rely on.

Both :class:`slamcore.engine.SlamEngine` (mapping) and
:class:`slamcore.engine.localization.MonteCarloLocalizer` (localization on a fixed map)
satisfy :class:`Engine`. :func:`feed` is the one place that dispatches a sensor message to
the matching ``add_*`` call.
"""

from __future__ import annotations

from pathlib import Path
from typing import Protocol, runtime_checkable

import numpy as np

from slamcore.grid import OccupancyGrid
from slamcore.types import ImuSample, LaserScan, LaserSpec, Odometry, PoseEstimate

__all__ = ["Engine", "SensorMessage", "feed"]

SensorMessage = Odometry | ImuSample | LaserScan
"""Anything a robot sends to an engine."""


@runtime_checkable
class Engine(Protocol):
    """A 2-D pose estimator with a map: sensor input in, poses and grids out."""

    laser: LaserSpec | None

    def add_odometry(self, odom: Odometry) -> None: ...

    def add_imu(self, imu: ImuSample) -> None: ...

    def add_scan(self, scan: LaserScan) -> PoseEstimate: ...

    def occupancy_grid(self) -> OccupancyGrid: ...

    @property
    def map_version(self) -> int: ...

    @property
    def tile_size(self) -> int: ...

    def changed_tiles(self, since_version: int) -> tuple[int, list[tuple[int, int]] | None]: ...

    def trajectory(self) -> np.ndarray: ...

    def particles(self) -> tuple[np.ndarray, np.ndarray]: ...

    def last_scan_world(self) -> np.ndarray: ...

    def save_checkpoint(self, path: str | Path) -> None: ...


def feed(engine: Engine, message: SensorMessage) -> PoseEstimate | None:
    """Give ``message`` to the engine's matching ``add_*``; a scan returns its pose estimate.

    Raises
    ------
    TypeError
        When ``message`` is not an :class:`Odometry`, :class:`ImuSample` or
        :class:`LaserScan`.
    """
    if isinstance(message, LaserScan):
        return engine.add_scan(message)
    if isinstance(message, Odometry):
        engine.add_odometry(message)
        return None
    if isinstance(message, ImuSample):
        engine.add_imu(message)
        return None
    raise TypeError(f"not a sensor message: {type(message).__name__}")
