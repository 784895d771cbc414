"""Map error against a known world: how far the mapped obstacles are from the true walls.

Both maps are boolean occupancy arrays with row 0 at the lowest y and column 0 at the lowest x,
a resolution (m per cell) and an origin (world x, y of the lower-left corner of cell (0, 0)), the
convention of :class:`slamcore.grid.OccupancyGrid` and of ROS maps. The grids may differ in
resolution, size and origin; they need not overlap.

- Accuracy: for every occupied cell of the estimated map, the distance from its centre to the
  centre of the nearest true wall cell (m): mean, median, 95th percentile and max.
- Coverage: the share of true wall *surface* cells (occupied cells with a free 4-neighbour; the
  inside of a thick wall can never be seen) that have an estimated occupied cell within
  ``coverage_tolerance`` (m).

Distances come from an exact Euclidean distance transform (Felzenszwalb and Huttenlocher 2012)
of each grid; a point takes the value of the cell it falls in, so distances are exact for
aligned grids of equal resolution and otherwise off by at most one cell of the grid they are
looked up in. A point outside a grid is measured to the nearest in-grid cell plus the distance
from that cell's centre, an upper bound of the true distance.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from slamcore.eval._kernels import squared_distance_transform

__all__ = ["MapErrorResult", "map_error", "distance_field", "wall_surface"]


@dataclass(frozen=True)
class MapErrorResult:
    """Map accuracy (m) and coverage (share in [0, 1]); NaN where there is nothing to measure."""

    n_occupied: int
    mean: float
    median: float
    p95: float
    max: float
    n_true_surface: int
    coverage: float
    coverage_tolerance: float


def distance_field(occupied: np.ndarray, resolution: float) -> np.ndarray:
    """Distance (m) from each cell centre to the nearest occupied cell centre; float64 (H, W)."""
    mask = np.ascontiguousarray(occupied, dtype=np.bool_)
    if mask.ndim != 2:
        raise ValueError(f"occupancy must be a 2-D array, got shape {mask.shape}")
    return np.sqrt(squared_distance_transform(mask)) * float(resolution)


def wall_surface(occupied: np.ndarray) -> np.ndarray:
    """Occupied cells with at least one non-occupied 4-neighbour inside the grid (bool (H, W))."""
    occ = np.asarray(occupied, dtype=np.bool_)
    padded = np.pad(occ, 1, mode="constant", constant_values=True)
    free_neighbour = ~padded[:-2, 1:-1] | ~padded[2:, 1:-1] | ~padded[1:-1, :-2] | ~padded[1:-1, 2:]
    return occ & free_neighbour


def _cell_centres(mask: np.ndarray, resolution: float, origin: tuple[float, float]) -> np.ndarray:
    rows, cols = np.nonzero(mask)
    x = origin[0] + (cols + 0.5) * resolution
    y = origin[1] + (rows + 0.5) * resolution
    return np.column_stack((x, y))


def _lookup(
    field: np.ndarray, resolution: float, origin: tuple[float, float], points: np.ndarray
) -> np.ndarray:
    """Distance field value at world ``points`` (m, 2), plus the way to the grid when outside."""
    height, width = field.shape
    col = np.floor((points[:, 0] - origin[0]) / resolution).astype(np.int64)
    row = np.floor((points[:, 1] - origin[1]) / resolution).astype(np.int64)
    col_in = np.clip(col, 0, width - 1)
    row_in = np.clip(row, 0, height - 1)
    outside = (col != col_in) | (row != row_in)
    values = field[row_in, col_in]
    if np.any(outside):
        centre_x = origin[0] + (col_in + 0.5) * resolution
        centre_y = origin[1] + (row_in + 0.5) * resolution
        gap = np.hypot(points[:, 0] - centre_x, points[:, 1] - centre_y)
        values = np.where(outside, values + gap, values)
    return values


def map_error(
    estimated: np.ndarray,
    estimated_resolution: float,
    estimated_origin: tuple[float, float],
    true_walls: np.ndarray,
    true_resolution: float,
    true_origin: tuple[float, float],
    coverage_tolerance: float | None = None,
) -> MapErrorResult:
    """Distance of mapped obstacles to the true walls, and the share of true walls mapped.

    Parameters
    ----------
    estimated, true_walls
        Boolean (H, W) occupancy, row 0 at the lowest y.
    estimated_resolution, true_resolution
        Cell sizes (m).
    estimated_origin, true_origin
        World (x, y) of the lower-left corner of cell (0, 0) (m).
    coverage_tolerance
        A true wall surface cell is covered when an estimated occupied cell lies within this
        distance (m). Default: twice the coarser resolution.
    """
    estimated = np.asarray(estimated, dtype=np.bool_)
    true_walls = np.asarray(true_walls, dtype=np.bool_)
    for name, res in (
        ("estimated_resolution", estimated_resolution),
        ("true_resolution", true_resolution),
    ):
        if not (math.isfinite(res) and res > 0):
            raise ValueError(f"{name} must be a positive number of metres, got {res}")
    if coverage_tolerance is None:
        coverage_tolerance = 2.0 * max(estimated_resolution, true_resolution)
    nan = float("nan")

    occupied_points = _cell_centres(estimated, estimated_resolution, estimated_origin)
    if occupied_points.shape[0] and true_walls.any():
        to_walls = distance_field(true_walls, true_resolution)
        distances = _lookup(to_walls, true_resolution, true_origin, occupied_points)
        mean, median = float(np.mean(distances)), float(np.median(distances))
        p95, largest = float(np.percentile(distances, 95)), float(np.max(distances))
    else:
        mean = median = p95 = largest = nan

    surface = wall_surface(true_walls)
    surface_points = _cell_centres(surface, true_resolution, true_origin)
    if surface_points.shape[0] == 0:
        coverage = nan
    elif not estimated.any():
        coverage = 0.0
    else:
        to_map = distance_field(estimated, estimated_resolution)
        near = _lookup(to_map, estimated_resolution, estimated_origin, surface_points)
        coverage = float(np.mean(near <= coverage_tolerance + 1e-9))

    return MapErrorResult(
        n_occupied=int(occupied_points.shape[0]),
        mean=mean,
        median=median,
        p95=p95,
        max=largest,
        n_true_surface=int(surface_points.shape[0]),
        coverage=coverage,
        coverage_tolerance=float(coverage_tolerance),
    )
