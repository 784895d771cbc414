"""The log-odds occupancy grid: a growable 2-D map that integrates laser scans.

Each cell holds ``l = log(p / (1 - p))`` of its occupancy probability ``p`` (Thrun, Burgard and
Fox, *Probabilistic Robotics*, 2005, sec. 9.2, eq. 9.7 with a prior of 0.5). A scan adds
``L_OCC`` to the cell of each beam's end point and ``L_FREE`` to the cells the beam crosses, and
the result is clamped to ``[L_MIN, L_MAX]`` so that the map can still change when the world does
(a door that opens). Log-odds 0 exactly means "never observed".

Frames: ``origin`` is the world position (m) of the lower-left corner of cell (row 0, col 0);
``log_odds[row, col]`` with row 0 the lowest y and column 0 the lowest x. ``origin_yaw`` (rad,
CCW) rotates the grid about its origin as in a ROS map's ``origin: [x, y, yaw]``; it is 0 for every
grid this project builds, and only maps loaded from files may carry another value.
"""

from __future__ import annotations

import math

import numpy as np

from slamcore.grid import _kernels
from slamcore.types import LaserScan, Pose2D

__all__ = [
    "OccupancyGrid",
    "L_OCC",
    "L_FREE",
    "L_MIN",
    "L_MAX",
    "DEFAULT_RESOLUTION",
    "logit",
]


def logit(probability: float) -> float:
    """Log-odds ``log(p / (1 - p))`` of a probability in (0, 1)."""
    return math.log(probability / (1.0 - probability))


DEFAULT_RESOLUTION = 0.05
"""Cell side (m)."""

# Hit / miss probabilities and clamping bounds are OctoMap's defaults (Hornung et al. 2013,
# sec. V-A: hit 0.7, miss 0.4, clamping 0.12 / 0.97). Cartographer's 0.55 / 0.49 assume every
# scan of a 40 Hz laser is inserted; here scans arrive after motion thresholds (0.2-3 s apart in
# the CARMEN logs), so each carries more evidence. A hit counts about twice a miss, so a wall
# survives the occasional grazing beam, and four misses in a row clear a hit.
L_OCC = logit(0.7)
"""Log-odds added to a beam's end cell (+0.847, p_hit = 0.7)."""
L_FREE = logit(0.4)
"""Log-odds added to each cell a beam crosses (-0.405, p_miss = 0.4)."""
L_MIN = logit(0.12)
"""Lower clamp (-1.992, p = 0.12): a free cell turns occupied after 3 hits."""
L_MAX = logit(0.97)
"""Upper clamp (+3.476, p = 0.97): an occupied cell turns free after 9 misses."""

GROWTH_CHUNK = 128
"""Minimum number of cells (6.4 m at 5 cm) added on a side when the grid grows."""
MAX_CELLS = 200_000_000
"""Largest grid (800 MB of float32; 500 m x 500 m at 5 cm) growth may create: beyond, a pose
is almost surely wrong, and a clear error beats exhausting memory."""

# Log-odds that ``from_ros`` gives to ROS values 0, 50 and 100 so that ``to_ros`` returns them.
_CERTAIN = logit(1.0 - 1e-4)
_BARELY_KNOWN = np.float32(1e-6)


class OccupancyGrid:
    """A log-odds occupancy grid that grows (in chunks, keeping its content) as scans reach out.

    Parameters
    ----------
    resolution : float
        Cell side (m), > 0.
    width, height : int
        Number of columns and rows (may be 0: the first scan then sizes the grid).
    origin : (float, float)
        World position (m) of the lower-left corner of cell (row 0, col 0).
    l_occ, l_free, l_min, l_max : float
        Hit and miss log-odds and clamping bounds (module constants by default).
    grow : bool
        If False the grid keeps its size and rays are clipped at its border.
    origin_yaw : float
        Rotation (rad, CCW) of the grid about its origin; see the module notes.
    """

    def __init__(
        self,
        resolution: float = DEFAULT_RESOLUTION,
        width: int = 0,
        height: int = 0,
        origin: tuple[float, float] = (0.0, 0.0),
        *,
        l_occ: float = L_OCC,
        l_free: float = L_FREE,
        l_min: float = L_MIN,
        l_max: float = L_MAX,
        grow: bool = True,
        origin_yaw: float = 0.0,
    ) -> None:
        if not (math.isfinite(resolution) and resolution > 0.0):
            raise ValueError(f"resolution must be a positive number of metres, got {resolution!r}")
        if int(width) < 0 or int(height) < 0:
            raise ValueError(f"width and height must be >= 0, got {width} x {height}")
        if not (l_min < 0.0 < l_max and l_free < 0.0 < l_occ):
            raise ValueError(
                "need l_min < 0 < l_max and l_free < 0 < l_occ, got "
                f"l_min={l_min}, l_max={l_max}, l_free={l_free}, l_occ={l_occ}"
            )
        if not all(math.isfinite(v) for v in (origin[0], origin[1], origin_yaw)):
            raise ValueError(f"origin must be finite, got {origin!r}, yaw {origin_yaw!r}")
        self.resolution = float(resolution)
        self.origin = (float(origin[0]), float(origin[1]))
        self.origin_yaw = float(origin_yaw)
        self.l_occ, self.l_free = float(l_occ), float(l_free)
        self.l_min, self.l_max = float(l_min), float(l_max)
        self.grow = bool(grow)
        self.log_odds = np.zeros((int(height), int(width)), dtype=np.float32)

    # ------------------------------------------------------------------ shape and frames

    @property
    def width(self) -> int:
        return int(self.log_odds.shape[1])

    @property
    def height(self) -> int:
        return int(self.log_odds.shape[0])

    @property
    def shape(self) -> tuple[int, int]:
        """``(height, width)``, the shape of ``log_odds``."""
        return self.height, self.width

    def __repr__(self) -> str:
        return (
            f"OccupancyGrid({self.width}x{self.height} cells @ {self.resolution} m, "
            f"origin=({self.origin[0]:.3f}, {self.origin[1]:.3f}), yaw={self.origin_yaw:.3f})"
        )

    def _to_grid_frame(self, x: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """World points -> offsets (m) from the origin along the grid's columns and rows."""
        dx, dy = x - self.origin[0], y - self.origin[1]
        if self.origin_yaw == 0.0:
            return dx, dy
        c, s = math.cos(self.origin_yaw), math.sin(self.origin_yaw)
        return c * dx + s * dy, -s * dx + c * dy

    def world_to_cell(self, x, y):
        """Return ``(col, row)`` of the cell holding world point(s) ``(x, y)`` (may be outside).

        Scalars give Python ints, arrays give int64 arrays.
        """
        gx, gy = self._to_grid_frame(
            np.asarray(x, dtype=np.float64), np.asarray(y, dtype=np.float64)
        )
        col = np.floor(gx / self.resolution).astype(np.int64)
        row = np.floor(gy / self.resolution).astype(np.int64)
        if col.ndim == 0:
            return int(col), int(row)
        return col, row

    def cell_to_world(self, col, row):
        """Return the world position ``(x, y)`` (m) of the centre of cell(s) ``(col, row)``."""
        gx = (np.asarray(col, dtype=np.float64) + 0.5) * self.resolution
        gy = (np.asarray(row, dtype=np.float64) + 0.5) * self.resolution
        c, s = math.cos(self.origin_yaw), math.sin(self.origin_yaw)
        x = self.origin[0] + c * gx - s * gy
        y = self.origin[1] + s * gx + c * gy
        if x.ndim == 0:
            return float(x), float(y)
        return x, y

    def bounds(self) -> tuple[float, float, float, float]:
        """``(x_min, y_min, x_max, y_max)`` (m) of the grid in its own (unrotated) frame."""
        x0, y0 = self.origin
        return x0, y0, x0 + self.width * self.resolution, y0 + self.height * self.resolution

    # ------------------------------------------------------------------ growth

    def grow_to_include(self, col_min: int, row_min: int, col_max: int, row_max: int) -> bool:
        """Grow so that cells ``col_min..col_max`` x ``row_min..row_max`` (current indices) exist.

        Sides grow by at least ``GROWTH_CHUNK`` cells or a quarter of the current size, so a robot
        exploring a building triggers few copies. Content and world alignment are kept: the origin
        moves by whole cells. Returns True if the grid changed.
        """
        height, width = self.shape
        if width and height and col_min >= 0 and row_min >= 0:
            if col_max < width and row_max < height:
                return False
        if width == 0 or height == 0:
            left, bottom = col_min - GROWTH_CHUNK, row_min - GROWTH_CHUNK
            right, top = col_max + GROWTH_CHUNK + 1, row_max + GROWTH_CHUNK + 1
            height, width = 0, 0
        else:
            chunk_x, chunk_y = max(GROWTH_CHUNK, width // 4), max(GROWTH_CHUNK, height // 4)
            left = min(0, col_min - chunk_x) if col_min < 0 else 0
            bottom = min(0, row_min - chunk_y) if row_min < 0 else 0
            right = col_max + chunk_x + 1 if col_max >= width else width
            top = row_max + chunk_y + 1 if row_max >= height else height
        if (top - bottom) * (right - left) > MAX_CELLS:
            raise ValueError(
                f"the grid would grow to {right - left} x {top - bottom} cells "
                f"({(right - left) * self.resolution:.0f} x {(top - bottom) * self.resolution:.0f}"
                f" m), more than MAX_CELLS = {MAX_CELLS}: is a pose or a range wrong?"
            )
        grown = np.zeros((top - bottom, right - left), dtype=np.float32)
        if height and width:
            grown[-bottom : -bottom + height, -left : -left + width] = self.log_odds
        c, s = math.cos(self.origin_yaw), math.sin(self.origin_yaw)
        shift_x, shift_y = left * self.resolution, bottom * self.resolution
        self.origin = (
            self.origin[0] + c * shift_x - s * shift_y,
            self.origin[1] + s * shift_x + c * shift_y,
        )
        self.log_odds = grown
        return True

    # ------------------------------------------------------------------ integration

    def integrate_points(
        self, sensor_xy: tuple[float, float], end_points: np.ndarray, hit_mask: np.ndarray
    ) -> int:
        """Ray-cast from ``sensor_xy`` to each world end point (m), growing the grid if allowed.

        ``end_points`` is (n, 2); ``hit_mask`` (n,) is True where the end point is an obstacle.
        Rows with a non-finite end point are ignored. Returns the number of cells updated. See
        :func:`slamcore.grid._kernels.integrate_rays` for the update rule.
        """
        end_points = np.asarray(end_points, dtype=np.float64).reshape(-1, 2)
        hit_mask = np.ascontiguousarray(hit_mask, dtype=np.bool_).reshape(-1)
        if hit_mask.shape[0] != end_points.shape[0]:
            raise ValueError(f"hit_mask has {hit_mask.shape[0]} rows, end_points {len(end_points)}")
        sensor = np.array([sensor_xy[0], sensor_xy[1]], dtype=np.float64)
        if not np.all(np.isfinite(sensor)):
            raise ValueError(f"sensor position must be finite, got {tuple(sensor)}")
        finite = np.all(np.isfinite(end_points), axis=1)
        end_points, hit_mask = end_points[finite], hit_mask[finite]
        if end_points.shape[0] == 0:
            return 0
        gx, gy = self._to_grid_frame(
            np.append(end_points[:, 0], sensor[0]), np.append(end_points[:, 1], sensor[1])
        )
        if self.grow:
            cols = np.floor(gx / self.resolution)
            rows = np.floor(gy / self.resolution)
            self.grow_to_include(int(cols.min()), int(rows.min()), int(cols.max()), int(rows.max()))
            gx, gy = self._to_grid_frame(
                np.append(end_points[:, 0], sensor[0]), np.append(end_points[:, 1], sensor[1])
            )
        return int(
            _kernels.integrate_rays(
                self.log_odds,
                0.0,
                0.0,
                self.resolution,
                float(gx[-1]),
                float(gy[-1]),
                np.ascontiguousarray(gx[:-1]),
                np.ascontiguousarray(gy[:-1]),
                hit_mask,
                self.l_free,
                self.l_occ,
                self.l_min,
                self.l_max,
            )
        )

    def insert_scan(
        self,
        sensor_pose: Pose2D,
        scan: LaserScan,
        max_clear_range: float | None = None,
        *,
        usable_range: float | None = None,
    ) -> int:
        """Integrate a scan taken by a laser at ``sensor_pose`` (world frame, m and rad).

        Parameters
        ----------
        sensor_pose : Pose2D
            Pose of the laser frame in the world (not the robot base, unless they coincide).
        scan : LaserScan
            Ranges (m) in the laser frame.
        max_clear_range : float or None
            A beam that saw nothing within range (``+inf`` or ``>= range_max``) clears the cells
            along it up to this distance (m); None: such beams change nothing.
        usable_range : float or None
            Real returns farther than this (m) are distrusted: their obstacle is not marked and
            the beam only clears up to ``usable_range`` (GMapping's ``maxUrange``).

        Returns
        -------
        int
            Number of cells updated.

        Notes
        -----
        Following ROS REP 117, ``NaN`` (an invalid reading), ``-inf`` and ranges below
        ``range_min`` carry no information about free space: they neither mark nor clear. No
        beam outside :meth:`LaserScan.valid_mask` ever marks an obstacle.
        """
        ranges = scan.ranges.astype(np.float64)
        valid = scan.valid_mask()
        with np.errstate(invalid="ignore"):
            nothing_in_range = (ranges == np.inf) | (
                np.isfinite(ranges) & (ranges >= scan.range_max)
            )
        length = np.where(valid, ranges, np.nan)
        hit = valid.copy()
        if usable_range is not None:
            too_far = valid & (ranges > usable_range)
            length[too_far] = usable_range
            hit &= ~too_far
        if max_clear_range is not None and max_clear_range > 0.0:
            length[nothing_in_range] = max_clear_range
        keep = np.isfinite(length)
        if not np.any(keep):
            return 0
        angles = sensor_pose.theta + scan.angles()[keep]
        length = length[keep]
        end_points = np.column_stack(
            (sensor_pose.x + length * np.cos(angles), sensor_pose.y + length * np.sin(angles))
        )
        return self.integrate_points((sensor_pose.x, sensor_pose.y), end_points, hit[keep])

    # ------------------------------------------------------------------ views and conversion

    def probabilities(self) -> np.ndarray:
        """Occupancy probabilities, float32 (H, W) in [0, 1]; 0.5 where unknown."""
        with np.errstate(over="ignore"):
            return (1.0 / (1.0 + np.exp(-self.log_odds))).astype(np.float32)

    def observed(self) -> np.ndarray:
        """Boolean (H, W): cells that hold any evidence (log-odds not exactly 0)."""
        return self.log_odds != 0.0

    def occupied(self, threshold: float = 0.65) -> np.ndarray:
        """Boolean (H, W): cells whose occupancy probability exceeds ``threshold``."""
        return self.log_odds > np.float32(logit(threshold))

    def to_ros(self) -> np.ndarray:
        """ROS ``nav_msgs/OccupancyGrid`` data, int8 (H, W), row 0 at the lowest y.

        -1 where unknown (log-odds exactly 0), else ``round(100 p)`` in 0..100.
        """
        return _kernels.log_odds_to_ros(np.ascontiguousarray(self.log_odds))

    @classmethod
    def from_ros(
        cls,
        data: np.ndarray,
        resolution: float,
        origin: tuple[float, float] | tuple[float, float, float],
        **kwargs,
    ) -> OccupancyGrid:
        """Build a grid from ROS occupancy values (int, (H, W), row 0 at the lowest y).

        ``origin`` is ``(x, y)`` or ``(x, y, yaw)``. -1 (and, as nav2 treats them, any value
        outside 0..100) is unknown; ``v`` in 0..100 becomes ``logit(v / 100)``, with 0 and 100 at
        ``logit(1e-4)`` and ``logit(1 - 1e-4)``, and 50 at a tiny positive value, so that
        :meth:`to_ros` returns the same values. Values are not clamped: the clamp applies from the
        next update on. ``kwargs`` go to the constructor.
        """
        values = np.asarray(data)
        if values.ndim != 2:
            raise ValueError(
                f"occupancy data must be 2-D (height, width), got shape {values.shape}"
            )
        values = values.astype(np.int16)
        yaw = kwargs.pop("origin_yaw", 0.0)
        yaw = float(origin[2]) if len(origin) > 2 else yaw
        grid = cls(
            resolution,
            values.shape[1],
            values.shape[0],
            (origin[0], origin[1]),
            origin_yaw=yaw,
            **kwargs,
        )
        table = np.zeros(256, dtype=np.float32)
        percent = np.arange(1, 100, dtype=np.float64) / 100.0
        table[1:100] = np.log(percent / (1.0 - percent))
        table[0], table[100], table[50] = -_CERTAIN, _CERTAIN, _BARELY_KNOWN
        known = (values >= 0) & (values <= 100)
        grid.log_odds[known] = table[values[known]]
        return grid

    def copy(self) -> OccupancyGrid:
        """A deep copy with the same parameters."""
        other = OccupancyGrid.__new__(OccupancyGrid)
        other.__dict__.update(self.__dict__)
        other.log_odds = self.log_odds.copy()
        return other

    def cropped(self, margin: int = 10) -> OccupancyGrid:
        """A copy cut to the observed cells plus ``margin`` cells (same cell alignment)."""
        rows = np.flatnonzero(np.any(self.observed(), axis=1))
        cols = np.flatnonzero(np.any(self.observed(), axis=0))
        other = self.copy()
        if rows.size == 0:
            other.log_odds = np.zeros((0, 0), dtype=np.float32)
            return other
        row0, row1 = max(int(rows[0]) - margin, 0), min(int(rows[-1]) + margin + 1, self.height)
        col0, col1 = max(int(cols[0]) - margin, 0), min(int(cols[-1]) + margin + 1, self.width)
        other.log_odds = np.ascontiguousarray(self.log_odds[row0:row1, col0:col1])
        other.origin = other.cell_to_world(col0 - 0.5, row0 - 0.5)
        return other
