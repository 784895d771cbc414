"""Log-odds occupancy grids, their ray-casting kernels, ROS / nav2 map files and PNG pictures."""

from __future__ import annotations

from slamcore.grid.image import render_grid, save_png
from slamcore.grid.mapio import (
    MapMetadata,
    load_ros_map,
    load_ros_map_data,
    read_map_yaml,
    save_ros_map,
    save_ros_map_data,
)
from slamcore.grid.occupancy import L_FREE, L_MAX, L_MIN, L_OCC, OccupancyGrid

__all__ = [
    "OccupancyGrid",
    "L_OCC",
    "L_FREE",
    "L_MIN",
    "L_MAX",
    "MapMetadata",
    "read_map_yaml",
    "load_ros_map",
    "load_ros_map_data",
    "save_ros_map",
    "save_ros_map_data",
    "save_png",
    "render_grid",
]
