"""The planner's costmap: nav2's static layer, inflation layer and keepout filter in one grid.

Costs are nav2's (``nav2_costmap_2d/cost_values.hpp``): 0 free, 253 ``INSCRIBED`` (the robot's
centre there would put its body into an obstacle), 254 ``LETHAL`` (an obstacle), 255
``NO_INFORMATION`` (unknown). Between the inscribed radius and ``inflation_radius`` the cost
falls off as nav2's inflation layer computes it
(``InflationLayer::computeCost``):

    cost(d) = 252 * exp(-cost_scaling_factor * (d - robot_radius)),

with ``d`` the distance (m) from the cell centre to the nearest obstacle cell centre. Occupied
map cells (ROS value >= ``occupied_threshold``), unknown cells and keep-out zones all count as
obstacles before the inflation, so the robot's body, not only its centre, stays out of a zone.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from PIL import Image, ImageDraw
from scipy import ndimage

FREE = 0
MAX_NON_OBSTACLE = 252
INSCRIBED = 253
LETHAL = 254
NO_INFORMATION = 255


@dataclass(frozen=True)
class CostmapOptions:
    """The robot's footprint and nav2's inflation-layer parameters (m, 1/m)."""

    robot_radius: float = 0.3  # m, radius of the robot's circular footprint
    inflation_radius: float = 1.0  # m, where the cost falloff ends (nav2: inflation_radius)
    cost_scaling_factor: float = 3.0  # 1/m, rate of the falloff (nav2: cost_scaling_factor)
    occupied_threshold: int = 65  # ROS value (percent) from which a cell is an obstacle
    allow_unknown: bool = False  # unknown cells are obstacles unless this is set

    def __post_init__(self) -> None:
        if not self.robot_radius >= 0.0:
            raise ValueError(f"robot_radius must be >= 0 m, got {self.robot_radius}")
        if not self.inflation_radius >= self.robot_radius:
            raise ValueError("inflation_radius must be at least robot_radius")
        if not self.cost_scaling_factor > 0.0:
            raise ValueError("cost_scaling_factor must be positive")


class Costmap:
    """Costs (uint8 (H, W), nav2 values) and clearance (m) of a map's cells.

    Row 0 is the lowest y and ``origin`` (m) the lower-left corner of cell (0, 0), as in
    :class:`slamcore.grid.OccupancyGrid`; the map must not be rotated (origin yaw 0).
    """

    def __init__(
        self,
        ros_data: np.ndarray,
        resolution: float,
        origin: tuple[float, float],
        options: CostmapOptions | None = None,
        keepout: list[np.ndarray] | tuple = (),
    ) -> None:
        data = np.asarray(ros_data)
        if data.ndim != 2 or data.size == 0:
            raise ValueError(f"the map must be a non-empty 2-D grid, got shape {data.shape}")
        if not resolution > 0.0:
            raise ValueError(f"resolution must be positive, got {resolution}")
        self.options = options or CostmapOptions()
        self.resolution = float(resolution)
        self.origin = (float(origin[0]), float(origin[1]))
        self.height, self.width = data.shape
        occupied = data >= self.options.occupied_threshold
        unknown = (data < 0) | (data > 100)
        self.keepout = rasterize_polygons(keepout, data.shape, self.resolution, self.origin)
        obstacle = occupied | self.keepout
        if not self.options.allow_unknown:
            obstacle |= unknown
        #: Distance (m) from each cell centre to the nearest obstacle cell centre (0 in one).
        self.clearance = (ndimage.distance_transform_edt(~obstacle) * self.resolution).astype(
            np.float32
        )
        self.costs = inflation_costs(self.clearance, self.options)
        self.costs[unknown & ~obstacle] = NO_INFORMATION

    def cell_of(self, x: float, y: float) -> tuple[int, int]:
        """``(row, col)`` of the cell holding world point ``(x, y)`` (may lie outside)."""
        col = int(math.floor((x - self.origin[0]) / self.resolution))
        row = int(math.floor((y - self.origin[1]) / self.resolution))
        return row, col

    def contains(self, row: int, col: int) -> bool:
        return 0 <= row < self.height and 0 <= col < self.width

    def centre(self, cells: np.ndarray) -> np.ndarray:
        """World positions (m, (k, 2)) of cell centres given as ``(row, col)`` rows."""
        cells = np.asarray(cells, dtype=np.float64).reshape(-1, 2)
        x = self.origin[0] + (cells[:, 1] + 0.5) * self.resolution
        y = self.origin[1] + (cells[:, 0] + 0.5) * self.resolution
        return np.column_stack((x, y))

    def passable(self) -> np.ndarray:
        """Boolean (H, W): cells the robot's centre may occupy (cost below ``INSCRIBED``)."""
        return self.costs < INSCRIBED

    def clearance_along(self, points: np.ndarray, step: float | None = None) -> float:
        """Least clearance (m) at points every ``step`` m (half a cell) along a polyline."""
        points = np.asarray(points, dtype=np.float64).reshape(-1, 2)
        step = step or self.resolution / 2.0
        samples = [points[:1]]
        for a, b in zip(points[:-1], points[1:], strict=True):
            n = max(1, int(math.ceil(np.hypot(*(b - a)) / step)))
            samples.append(a + (b - a) * (np.arange(1, n + 1)[:, None] / n))
        xy = np.concatenate(samples)
        cols = np.floor((xy[:, 0] - self.origin[0]) / self.resolution).astype(np.int64)
        rows = np.floor((xy[:, 1] - self.origin[1]) / self.resolution).astype(np.int64)
        inside = (rows >= 0) & (rows < self.height) & (cols >= 0) & (cols < self.width)
        if not inside.all():
            return 0.0
        return float(self.clearance[rows, cols].min())


def inflation_costs(clearance: np.ndarray, options: CostmapOptions) -> np.ndarray:
    """nav2 inflation-layer costs (uint8) from clearance (m); see the module docstring."""
    falloff = MAX_NON_OBSTACLE * np.exp(
        -options.cost_scaling_factor * (clearance.astype(np.float64) - options.robot_radius)
    )
    costs = np.where(clearance > options.inflation_radius, FREE, np.floor(falloff))
    costs = np.where(clearance <= options.robot_radius, INSCRIBED, costs)
    costs = np.where(clearance <= 0.0, LETHAL, costs)
    return costs.astype(np.uint8)


def rasterize_polygons(
    polygons, shape: tuple[int, int], resolution: float, origin: tuple[float, float]
) -> np.ndarray:
    """Boolean (H, W): cells whose centre lies in (or on the edge of) any polygon (m, (k, 2))."""
    height, width = shape
    if not len(polygons):
        return np.zeros(shape, dtype=bool)
    # Drawn with PIL in cell units; PIL's pixel (i, j) is the cell (row j, col i), with its
    # centre at integer coordinates, so vertices shift by half a cell.
    image = Image.new("1", (width, height), 0)
    draw = ImageDraw.Draw(image)
    for polygon in polygons:
        vertices = np.asarray(polygon, dtype=np.float64).reshape(-1, 2)
        if vertices.shape[0] < 3:
            raise ValueError("a keep-out polygon needs at least 3 vertices")
        cols = (vertices[:, 0] - origin[0]) / resolution - 0.5
        rows = (vertices[:, 1] - origin[1]) / resolution - 0.5
        draw.polygon(list(zip(cols.tolist(), rows.tolist(), strict=True)), fill=1, outline=1)
    return np.array(image, dtype=bool)
