"""Numba kernels of the occupancy grid: ray casting and the log-odds update.

All kernels are pure functions of contiguous arrays, ``@njit(cache=True, nogil=True)``, so they can
run on a worker thread without holding the GIL. Cells are indexed ``log_odds[row, col]`` with
``col = floor((x - origin_x) / resolution)`` and ``row = floor((y - origin_y) / resolution)``:
row 0 is the lowest y.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

# A ray whose cell coordinate exceeds this (about 53,000 km at 5 cm) is not a real beam.
_MAX_CELL_COORD = 1 << 30


@njit(cache=True, nogil=True)
def _cell_of(value: float, origin: float, resolution: float) -> int:
    return int(math.floor((value - origin) / resolution))


@njit(cache=True, nogil=True)
def _apply(log_odds, scratch, row, col, row0, col0, delta, mark, l_min, l_max) -> int:
    """Add ``delta`` to one cell unless it was already updated in this batch; return 1 if done."""
    height, width = log_odds.shape
    if row < 0 or row >= height or col < 0 or col >= width:
        return 0
    if scratch[row - row0, col - col0] != 0:
        return 0
    scratch[row - row0, col - col0] = mark
    value = log_odds[row, col] + delta
    if value < l_min:
        value = l_min
    elif value > l_max:
        value = l_max
    log_odds[row, col] = value
    return 1


@njit(cache=True, nogil=True)
def integrate_rays(
    log_odds: np.ndarray,
    origin_x: float,
    origin_y: float,
    resolution: float,
    sensor_x: float,
    sensor_y: float,
    end_x: np.ndarray,
    end_y: np.ndarray,
    hit_mask: np.ndarray,
    l_free: float,
    l_occ: float,
    l_min: float,
    l_max: float,
) -> int:
    """Integrate one batch of rays (one scan) from a common sensor position into ``log_odds``.

    Parameters
    ----------
    log_odds : float32 (H, W), C-contiguous, modified in place
        Row 0 is the lowest y, column 0 the lowest x.
    origin_x, origin_y : float
        World position (m) of the lower-left corner of cell (row 0, col 0).
    resolution : float
        Cell side (m).
    sensor_x, sensor_y : float
        Ray origin (m), the laser position in the same frame as the origin.
    end_x, end_y : float64 (n,)
        Ray end points (m). Rays with a non-finite end point are skipped.
    hit_mask : bool (n,)
        True where the end point is an obstacle (a real return); False for a ray that only clears
        (a no-return beam cut at the clearing distance).
    l_free, l_occ : float
        Log-odds added to a traversed cell (negative) and to an end cell of a hit (positive).
    l_min, l_max : float
        Clamping bounds of the log-odds after each update.

    Returns
    -------
    int
        The number of cells updated.

    Notes
    -----
    Cells on a ray are those of Bresenham's line between the sensor cell and the end cell (the
    8-connected traversal GMapping uses). Each cell changes at most once per batch, and hits come
    first: the end cells of all hits get ``l_occ`` once, then every other cell that any ray
    traverses gets ``l_free`` once (Cartographer's update markers, Hess et al. 2016, sec. IV). So
    overlapping beams near the sensor do not count a cell free many times, and a beam grazing a
    wall does not erase an end point of the same scan, which keeps walls one cell thin. The end
    cell of a hit is never cleared by its own ray; a clearing ray also clears its last cell.
    Cells outside the array are skipped, so a grid that cannot grow is simply clipped.
    """
    height, width = log_odds.shape
    n_rays = end_x.shape[0]
    if height == 0 or width == 0 or n_rays == 0:
        return 0
    sensor_col = _cell_of(sensor_x, origin_x, resolution)
    sensor_row = _cell_of(sensor_y, origin_y, resolution)
    if abs(sensor_col) > _MAX_CELL_COORD or abs(sensor_row) > _MAX_CELL_COORD:
        return 0

    # The update markers only need the cells the rays can reach: their bounding box in the grid.
    end_cols = np.empty(n_rays, dtype=np.int64)
    end_rows = np.empty(n_rays, dtype=np.int64)
    usable = np.zeros(n_rays, dtype=np.bool_)
    col_lo, col_hi, row_lo, row_hi = sensor_col, sensor_col, sensor_row, sensor_row
    for i in range(n_rays):
        if not (math.isfinite(end_x[i]) and math.isfinite(end_y[i])):
            continue
        col = _cell_of(end_x[i], origin_x, resolution)
        row = _cell_of(end_y[i], origin_y, resolution)
        if abs(col) > _MAX_CELL_COORD or abs(row) > _MAX_CELL_COORD:
            continue
        end_cols[i], end_rows[i], usable[i] = col, row, True
        col_lo, col_hi = min(col_lo, col), max(col_hi, col)
        row_lo, row_hi = min(row_lo, row), max(row_hi, row)
    col_lo, row_lo = max(col_lo, 0), max(row_lo, 0)
    col_hi, row_hi = min(col_hi, width - 1), min(row_hi, height - 1)
    if col_lo > col_hi or row_lo > row_hi:
        return 0
    scratch = np.zeros((row_hi - row_lo + 1, col_hi - col_lo + 1), dtype=np.uint8)

    updated = 0
    for i in range(n_rays):
        if usable[i] and hit_mask[i]:
            updated += _apply(
                log_odds, scratch, end_rows[i], end_cols[i], row_lo, col_lo, l_occ, 2, l_min, l_max
            )
    for i in range(n_rays):
        if not usable[i]:
            continue
        col, row = sensor_col, sensor_row
        col_end, row_end = end_cols[i], end_rows[i]
        delta_col, delta_row = abs(col_end - col), -abs(row_end - row)
        step_col = 1 if col < col_end else -1
        step_row = 1 if row < row_end else -1
        error = delta_col + delta_row
        while True:
            at_end = col == col_end and row == row_end
            if at_end and hit_mask[i]:
                break
            updated += _apply(log_odds, scratch, row, col, row_lo, col_lo, l_free, 1, l_min, l_max)
            if at_end:
                break
            twice = 2 * error
            if twice >= delta_row:
                error += delta_row
                col += step_col
            if twice <= delta_col:
                error += delta_col
                row += step_row
    return updated


@njit(cache=True, nogil=True)
def log_odds_to_ros(log_odds: np.ndarray) -> np.ndarray:
    """ROS OccupancyGrid values of a log-odds array: int8, -1 where exactly 0, else round(100 p)."""
    height, width = log_odds.shape
    out = np.empty((height, width), dtype=np.int8)
    for row in range(height):
        for col in range(width):
            value = log_odds[row, col]
            if value == 0.0:
                out[row, col] = -1
            else:
                probability = 1.0 / (1.0 + math.exp(-float(value)))
                out[row, col] = np.int8(np.rint(100.0 * probability))
    return out
