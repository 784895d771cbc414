"""The true world as a ROS map (YAML + PGM): reading it, writing it, and worlds made from one."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from slamcore.grid.mapio import load_ros_map_data, save_ros_map_data
from slamcore.sim.routes import exploration_route
from slamcore.sim.world import ROUTE_CLEARANCE_M, World

#: ROS OccupancyGrid values at or above this are walls; at or below ``FREE_MAX`` free space.
OCCUPIED_MIN = 65
FREE_MAX = 25


def read_ros_map(yaml_path: Path) -> tuple[np.ndarray, float, tuple[float, float]]:
    """Load a map as ROS int8 (H, W), row 0 at the lowest y: 100 wall, 0 free, -1 unknown.

    Intermediate probabilities (``mode: scale``) are classified with ``OCCUPIED_MIN`` and
    ``FREE_MAX``; everything in between is unknown.
    """
    yaml_path = Path(yaml_path)
    if not yaml_path.is_file():
        raise FileNotFoundError(f"map file not found: {yaml_path}")
    data, metadata = load_ros_map_data(yaml_path)
    data = np.asarray(data)
    out = np.full(data.shape, -1, dtype=np.int8)
    out[(data >= 0) & (data <= FREE_MAX)] = 0
    out[data >= OCCUPIED_MIN] = 100
    origin = metadata.origin
    return out, float(metadata.resolution), (float(origin[0]), float(origin[1]))


def write_ros_map(data: np.ndarray, resolution: float, origin, yaml_path: Path) -> list[Path]:
    """Write ROS int8 ``data`` (row 0 at the lowest y) as ``yaml_path`` + a PGM beside it."""
    yaml_path = Path(yaml_path)
    yaml_path.parent.mkdir(parents=True, exist_ok=True)
    return list(save_ros_map_data(data, resolution, (origin[0], origin[1], 0.0), yaml_path))


def world_from_ros_map(
    yaml_path: str | Path,
    route: np.ndarray | None = None,
    clearance: float = ROUTE_CLEARANCE_M + 0.1,
) -> World:
    """A world from a ROS map_server / nav2 map (YAML + image).

    Occupied cells block beams; unknown cells do not block beams but the robot never
    drives into them. Without ``route`` an exploration route is generated that covers the
    reachable free space and returns to its start (see :mod:`slamcore.sim.routes`).
    """
    path = Path(yaml_path)
    data, resolution, origin = read_ros_map(path)
    world = World(
        name=path.stem,
        occupied=data == 100,
        resolution=resolution,
        origin=origin,
        route=np.zeros((0, 2)),
        traversable=data == 0,
        description=f"ROS map {path.name}",
    )
    if route is None:
        world.route = exploration_route(world, clearance=clearance)
    else:
        world.route = np.asarray(route, dtype=np.float64).reshape(-1, 2)
    return world
