"""A simulated world: a boolean occupancy grid with a route for the robot to drive."""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from slamcore.grid import OccupancyGrid
from slamcore.sim._kernels import squared_distance_transform

#: Default clearance (m) between the route (the robot's centre) and the nearest wall: a robot
#: of 0.30 m radius plus a 0.10 m safety margin.
ROUTE_CLEARANCE_M = 0.40


@dataclass(eq=False)
class World:
    """A 2-D world for the simulator.

    Attributes
    ----------
    name : short name (``"hospital"``, a map file stem, ...).
    occupied : bool (H, W); True where a cell blocks LiDAR beams and the robot. Row 0 is the
        lowest y, column 0 the lowest x (the ROS ``OccupancyGrid`` layout).
    resolution : cell side (m).
    origin : world position (m) of the lower-left corner of cell (row 0, col 0).
    route : float64 (k, 2) waypoints (m) in the world frame; the robot starts at ``route[0]``.
    start_heading : initial heading (rad); None faces the first route segment.
    traversable : optional bool (H, W) where the robot may drive (e.g. not unknown space in a
        ROS map); None means wherever ``occupied`` is False.
    """

    name: str
    occupied: np.ndarray = field(repr=False)
    resolution: float
    origin: tuple[float, float]
    route: np.ndarray = field(repr=False)
    start_heading: float | None = None
    traversable: np.ndarray | None = field(default=None, repr=False)
    description: str = ""
    _distance: np.ndarray | None = field(default=None, init=False, repr=False)
    _ray_clearance: np.ndarray | None = field(default=None, init=False, repr=False)

    def __post_init__(self) -> None:
        self.occupied = np.ascontiguousarray(self.occupied, dtype=bool)
        if self.occupied.ndim != 2 or self.occupied.size == 0:
            raise ValueError(f"occupied must be a non-empty 2-D array, got {self.occupied.shape}")
        if not (math.isfinite(self.resolution) and self.resolution > 0.0):
            raise ValueError(f"resolution must be positive, got {self.resolution}")
        self.resolution = float(self.resolution)
        self.origin = (float(self.origin[0]), float(self.origin[1]))
        self.route = np.asarray(self.route, dtype=np.float64).reshape(-1, 2)
        if self.traversable is not None:
            self.traversable = np.ascontiguousarray(self.traversable, dtype=bool)
            if self.traversable.shape != self.occupied.shape:
                raise ValueError("traversable must have the shape of occupied")

    # -- geometry -------------------------------------------------------------------------

    @property
    def height(self) -> int:
        return int(self.occupied.shape[0])

    @property
    def width(self) -> int:
        return int(self.occupied.shape[1])

    @property
    def extent(self) -> tuple[float, float, float, float]:
        """``(x_min, y_min, x_max, y_max)`` of the grid in metres."""
        ox, oy = self.origin
        return ox, oy, ox + self.width * self.resolution, oy + self.height * self.resolution

    def world_to_cell(self, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Integer ``(cols, rows)`` of the cells containing ``points`` (m, shape (n, 2)).

        The order is that of ``OccupancyGrid.world_to_cell``: column (x) first.
        """
        points = np.asarray(points, dtype=np.float64).reshape(-1, 2)
        cols = np.floor((points[:, 0] - self.origin[0]) / self.resolution).astype(np.int64)
        rows = np.floor((points[:, 1] - self.origin[1]) / self.resolution).astype(np.int64)
        return cols, rows

    def cell_centres(self, cols: np.ndarray, rows: np.ndarray) -> np.ndarray:
        """World positions (m, shape (n, 2)) of the centres of the given cells."""
        x = self.origin[0] + (np.asarray(cols) + 0.5) * self.resolution
        y = self.origin[1] + (np.asarray(rows) + 0.5) * self.resolution
        return np.column_stack((x, y))

    def blocked(self) -> np.ndarray:
        """bool (H, W): cells the robot may not enter (occupied or not traversable)."""
        if self.traversable is None:
            return self.occupied
        return self.occupied | ~self.traversable

    def distance_to_wall(self) -> np.ndarray:
        """float64 (H, W): distance (m) from each cell centre to the nearest blocked cell centre.

        Cached. Cells outside the grid count as free, so an open map edge is not a wall.
        """
        if self._distance is None:
            squared = squared_distance_transform(np.ascontiguousarray(self.blocked()))
            self._distance = np.sqrt(squared) * self.resolution
        return self._distance

    def ray_clearance(self) -> np.ndarray:
        """float32 (H, W): distance in cells from each cell centre to the nearest occupied one.

        Cached; the LiDAR's ray caster uses it to jump through open space.
        """
        if self._ray_clearance is None:
            squared = squared_distance_transform(self.occupied)
            self._ray_clearance = np.sqrt(np.minimum(squared, 1.0e12)).astype(np.float32)
        return self._ray_clearance

    def clearance_at(self, points: np.ndarray) -> np.ndarray:
        """Distance (m) to the nearest wall at ``points`` (n, 2); 0 outside the grid."""
        cols, rows = self.world_to_cell(points)
        inside = (rows >= 0) & (rows < self.height) & (cols >= 0) & (cols < self.width)
        out = np.zeros(rows.shape[0], dtype=np.float64)
        out[inside] = self.distance_to_wall()[rows[inside], cols[inside]]
        return out

    def path_clearance(self, path: np.ndarray, step: float | None = None) -> float:
        """Smallest wall clearance (m) along a polyline (k, 2), sampled every ``step`` m."""
        path = np.asarray(path, dtype=np.float64).reshape(-1, 2)
        if path.shape[0] == 0:
            return math.inf
        step = step or self.resolution / 2.0
        samples = [path[:1]]
        for a, b in zip(path[:-1], path[1:], strict=True):
            n = max(int(math.ceil(np.hypot(*(b - a)) / step)), 1)
            samples.append(a + (b - a) * (np.arange(1, n + 1)[:, None] / n))
        return float(self.clearance_at(np.concatenate(samples)).min())

    def start_pose(self) -> tuple[float, float, float]:
        """``(x, y, theta)`` where the robot starts: the first waypoint, facing the route."""
        if self.route.shape[0] == 0:
            raise ValueError(f"world {self.name!r} has no route")
        x, y = self.route[0]
        if self.start_heading is not None:
            return float(x), float(y), float(self.start_heading)
        for point in self.route[1:]:
            dx, dy = point[0] - x, point[1] - y
            if math.hypot(dx, dy) > 1e-9:
                return float(x), float(y), math.atan2(dy, dx)
        return float(x), float(y), 0.0

    # -- conversion -----------------------------------------------------------------------

    def to_ros(self) -> np.ndarray:
        """int8 (H, W) in the ROS OccupancyGrid convention: 100 occupied, 0 free, -1 unknown."""
        data = np.where(self.occupied, np.int8(100), np.int8(0)).astype(np.int8)
        if self.traversable is not None:
            data[~self.traversable & ~self.occupied] = -1
        return data

    def to_occupancy_grid(self) -> OccupancyGrid:
        """The true world as a ``slamcore.grid.OccupancyGrid`` (certain log-odds)."""
        return OccupancyGrid.from_ros(self.to_ros(), self.resolution, self.origin)
