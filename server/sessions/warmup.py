"""JIT warm-up: run a few synthetic scans through a throwaway engine so numba compiles (or loads
its cache) before ``/readyz`` says ready and before the first robot's scan pays for it."""

from __future__ import annotations

import logging
import math
import time
from collections.abc import Iterator

import numpy as np

from server.sessions import engine_io
from slamcore.grid import OccupancyGrid
from slamcore.types import LaserScan, Odometry, Pose2D

log = logging.getLogger("slam.server")

N_BEAMS = 181
ROOM_HALF_SIZE_M = 4.0


def room_ranges(x: float, y: float, theta: float, n_beams: int = N_BEAMS) -> np.ndarray:
    """Ranges (m) from (x, y, theta) to the walls of a square room centred at the origin."""
    angles = theta + np.linspace(-math.pi / 2, math.pi / 2, n_beams)
    c, s = np.cos(angles), np.sin(angles)
    with np.errstate(divide="ignore", invalid="ignore"):
        tx = np.where(c > 0, (ROOM_HALF_SIZE_M - x) / c, (-ROOM_HALF_SIZE_M - x) / c)
        ty = np.where(s > 0, (ROOM_HALF_SIZE_M - y) / s, (-ROOM_HALF_SIZE_M - y) / s)
    return np.minimum(np.abs(tx), np.abs(ty)).astype(np.float32)


def room_grid(resolution: float = 0.1) -> OccupancyGrid:
    """The room of :func:`room_ranges` as an occupancy grid: free inside, walls around it."""
    cells = int(round(2 * ROOM_HALF_SIZE_M / resolution)) + 2
    data = np.full((cells, cells), 100, dtype=np.int8)
    data[1:-1, 1:-1] = 0
    origin = -ROOM_HALF_SIZE_M - resolution
    return OccupancyGrid.from_ros(data, resolution, (origin, origin))


def synthetic_messages(steps: int = 6, step_m: float = 0.3) -> Iterator[Odometry | LaserScan]:
    """Odometry and scans of a robot driving straight through the room."""
    for i in range(steps):
        t = float(i)
        x = -1.0 + i * step_m
        yield Odometry.create(t, x, 0.0, 0.05 * i)
        ranges = room_ranges(x, 0.0, 0.05 * i)
        yield LaserScan.create(t, ranges, -math.pi / 2, math.pi / (N_BEAMS - 1), 0.0, 30.0)


def warm_up() -> float:
    """Compile the engine's kernels; return the seconds it took."""
    started = time.perf_counter()
    config = engine_io.build_config({"filter": {"particles": 2}})
    engine = engine_io.build_engine(config, None, seed=0)
    for message in synthetic_messages():
        engine_io.feed(engine, message)
    engine_io.export_map(engine, 1)
    engine_io.export_scene(engine, 1, 10, 10)
    localizer = engine_io.build_localizer(
        {"localization": {"particles": 20}}, room_grid(), None, seed=0, initial_pose=Pose2D(-1.0)
    )
    for message in synthetic_messages():
        engine_io.feed(localizer, message)
    elapsed = time.perf_counter() - started
    log.info("JIT warm-up done in %.1f s", elapsed)
    return elapsed
