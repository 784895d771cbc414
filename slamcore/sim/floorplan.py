"""Drawing metric floor plans (walls, doors, furniture) onto a boolean occupancy grid."""

from __future__ import annotations

import math

import numpy as np

#: Wall thicknesses (m): exterior walls, interior partitions, a door leaf.
EXTERIOR_WALL_M = 0.25
INTERIOR_WALL_M = 0.15
DOOR_LEAF_M = 0.05


class FloorPlan:
    """A boolean grid of ``width_m`` x ``height_m`` metres with drawing helpers in metres.

    Cells are occupied where their centre lies inside a drawn shape. Row 0 is the lowest y and
    ``(0, 0)`` is the lower-left corner of cell (row 0, col 0) plus ``origin``.
    """

    def __init__(
        self,
        width_m: float,
        height_m: float,
        resolution: float,
        origin: tuple[float, float] = (0.0, 0.0),
    ) -> None:
        self.resolution = float(resolution)
        self.origin = (float(origin[0]), float(origin[1]))
        self.width = int(math.ceil(width_m / resolution))
        self.height = int(math.ceil(height_m / resolution))
        self.occupied = np.zeros((self.height, self.width), dtype=bool)

    def _window(self, x0: float, y0: float, x1: float, y1: float):
        """Slices of the cells whose centres may lie in the box, and those centres."""
        res, (ox, oy) = self.resolution, self.origin
        c0 = max(int(math.floor((min(x0, x1) - ox) / res - 0.5)), 0)
        c1 = min(int(math.ceil((max(x0, x1) - ox) / res + 0.5)), self.width)
        r0 = max(int(math.floor((min(y0, y1) - oy) / res - 0.5)), 0)
        r1 = min(int(math.ceil((max(y0, y1) - oy) / res + 0.5)), self.height)
        xs = ox + (np.arange(c0, c1) + 0.5) * res
        ys = oy + (np.arange(r0, r1) + 0.5) * res
        return (slice(r0, r1), slice(c0, c1)), xs[None, :], ys[:, None]

    def box(self, x0: float, y0: float, x1: float, y1: float, value: bool = True) -> None:
        """Fill (or, with ``value=False``, clear) the axis-aligned box between two corners."""
        window, xs, ys = self._window(x0, y0, x1, y1)
        inside = (
            (xs >= min(x0, x1)) & (xs <= max(x0, x1)) & (ys >= min(y0, y1)) & (ys <= max(y0, y1))
        )
        if value:
            self.occupied[window] |= inside
        else:
            self.occupied[window] &= ~inside

    def segment(self, x0: float, y0: float, x1: float, y1: float, thickness: float) -> None:
        """Fill a straight wall of ``thickness`` (m) from ``(x0, y0)`` to ``(x1, y1)``."""
        # Never thinner than 1.5 cells: a thin diagonal leaf must leave no gap for a ray.
        half = max(thickness / 2.0, 0.75 * self.resolution)
        window, xs, ys = self._window(x0 - half, y0 - half, x1 + half, y1 + half)
        dx, dy = x1 - x0, y1 - y0
        length_sq = dx * dx + dy * dy
        if length_sq == 0.0:
            t = np.zeros_like(xs + ys)
        else:
            t = np.clip(((xs - x0) * dx + (ys - y0) * dy) / length_sq, 0.0, 1.0)
        distance_sq = (xs - (x0 + t * dx)) ** 2 + (ys - (y0 + t * dy)) ** 2
        self.occupied[window] |= distance_sq <= half * half

    def disc(self, cx: float, cy: float, radius: float) -> None:
        """Fill a disc (a pillar, a table leg)."""
        self.segment(cx, cy, cx, cy, 2.0 * radius)

    def outline(self, x0: float, y0: float, x1: float, y1: float, thickness: float) -> None:
        """Walls around a rectangle whose inner faces are the given corners."""
        h = thickness / 2.0
        lo_x, hi_x = min(x0, x1) - h, max(x0, x1) + h
        lo_y, hi_y = min(y0, y1) - h, max(y0, y1) + h
        self.segment(lo_x, lo_y, hi_x, lo_y, thickness)
        self.segment(lo_x, hi_y, hi_x, hi_y, thickness)
        self.segment(lo_x, lo_y, lo_x, hi_y, thickness)
        self.segment(hi_x, lo_y, hi_x, hi_y, thickness)

    def door(
        self,
        hinge: tuple[float, float],
        along: tuple[float, float],
        into: tuple[float, float],
        width: float,
        wall_thickness: float,
        opening_deg: float,
    ) -> None:
        """Cut a door opening into a wall and draw its leaf.

        ``hinge`` is the hinge point on the wall's centre line, ``along`` the unit direction of
        the opening along the wall, ``into`` the unit normal towards the side the leaf swings
        into. ``opening_deg`` 0 is closed (the leaf fills the opening), 90 is wide open.
        """
        hx, hy = hinge
        ax, ay = along
        nx, ny = into
        half = wall_thickness / 2.0 + 0.5 * self.resolution
        corners_x = [hx + sx * nx * half + t * ax for sx in (-1, 1) for t in (0.0, width)]
        corners_y = [hy + sx * ny * half + t * ay for sx in (-1, 1) for t in (0.0, width)]
        self.box(min(corners_x), min(corners_y), max(corners_x), max(corners_y), value=False)
        angle = math.radians(opening_deg)
        leaf_dx = width * (math.cos(angle) * ax + math.sin(angle) * nx)
        leaf_dy = width * (math.cos(angle) * ay + math.sin(angle) * ny)
        self.segment(hx, hy, hx + leaf_dx, hy + leaf_dy, DOOR_LEAF_M)
