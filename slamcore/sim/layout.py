"""Carving procedural floor plans: free space cut out of solid, thin walls left between.

A :class:`Layout` starts as solid rock. Corridors, rooms and doorways are carved out as boxes;
whatever stays solid between two carved boxes is a wall (partitions are the gaps left between
rooms). :meth:`Layout.finish` then hollows the rock: solid farther than ``EXTERIOR_WALL_M`` from
any carved space is neither wall nor drivable (the true map shows it as unknown), so the walls
are thin, as in a real building. Door leaves and furniture are drawn after that; furniture that
would come closer to the route than ``ROUTE_CLEARANCE_M + FURNITURE_MARGIN_M`` is left out, so a
generated route is always drivable.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from slamcore.sim._kernels import squared_distance_transform
from slamcore.sim.floorplan import DOOR_LEAF_M, EXTERIOR_WALL_M, FloorPlan
from slamcore.sim.world import ROUTE_CLEARANCE_M, World

#: Furniture keeps this much (m) more than ``ROUTE_CLEARANCE_M`` from the route.
FURNITURE_MARGIN_M = 0.2
#: Door leaf swing angles (deg) of a closed, ajar (a uniform range) and open door.
DOOR_CLOSED_DEG = 0.0
DOOR_AJAR_DEG = (20.0, 45.0)
DOOR_OPEN_DEG = 90.0
#: Spacing (m) of the route samples that furniture is kept clear of.
_ROUTE_SAMPLE_M = 0.1


@dataclass(frozen=True)
class _Leaf:
    hinge: tuple[float, float]
    along: tuple[float, float]
    into: tuple[float, float]
    width: float
    opening_deg: float


class Layout:
    """A floor plan being carved, in metres; see the module docstring.

    ``extent`` is ``(x_min, y_min, x_max, y_max)`` of the grid (m); ``resolution`` its cell (m).
    """

    def __init__(self, extent: tuple[float, float, float, float], resolution: float) -> None:
        x0, y0, x1, y1 = extent
        self.plan = FloorPlan(x1 - x0, y1 - y0, resolution, (x0, y0))
        self.plan.occupied[:] = True
        self.route: list[tuple[float, float]] = []
        self._leaves: list[_Leaf] = []
        self._boxes: list[tuple[float, float, float, float]] = []
        self._discs: list[tuple[float, float, float]] = []

    def carve(self, x0: float, y0: float, x1: float, y1: float) -> None:
        """Cut free space: the box between two corners (m)."""
        self.plan.box(x0, y0, x1, y1, value=False)

    def door(
        self,
        hinge: tuple[float, float],
        along: tuple[float, float],
        into: tuple[float, float],
        width: float,
        wall_thickness: float,
        opening_deg: float,
    ) -> None:
        """Cut a doorway through a wall of ``wall_thickness`` (m) whose centre line passes
        through ``hinge``; its leaf (drawn at :meth:`finish`) swings towards ``into``."""
        hx, hy = hinge
        (ax, ay), (nx, ny) = along, into
        half = wall_thickness / 2.0 + self.plan.resolution
        xs = [hx + s * nx * half + t * ax for s in (-1, 1) for t in (0.0, width)]
        ys = [hy + s * ny * half + t * ay for s in (-1, 1) for t in (0.0, width)]
        self.carve(min(xs), min(ys), max(xs), max(ys))
        self._leaves.append(_Leaf(hinge, along, into, width, opening_deg))

    def furniture_box(self, x0: float, y0: float, x1: float, y1: float) -> None:
        """A piece of furniture (or a parked cart): an occupied box, kept off the route."""
        self._boxes.append((min(x0, x1), min(y0, y1), max(x0, x1), max(y0, y1)))

    def furniture_disc(self, cx: float, cy: float, radius: float) -> None:
        """A round piece of furniture or a pillar, kept off the route."""
        self._discs.append((cx, cy, radius))

    def finish(self, name: str, description: str, start_heading: float | None = None) -> World:
        """Hollow the rock, draw leaves and the furniture that keeps clear of the route."""
        plan = self.plan
        space = ~plan.occupied
        distance = np.sqrt(squared_distance_transform(np.ascontiguousarray(space)))
        plan.occupied &= distance * plan.resolution <= EXTERIOR_WALL_M
        for leaf in self._leaves:
            angle = math.radians(leaf.opening_deg)
            (ax, ay), (nx, ny) = leaf.along, leaf.into
            dx = leaf.width * (math.cos(angle) * ax + math.sin(angle) * nx)
            dy = leaf.width * (math.cos(angle) * ay + math.sin(angle) * ny)
            plan.segment(*leaf.hinge, leaf.hinge[0] + dx, leaf.hinge[1] + dy, DOOR_LEAF_M)
        route = np.array(self.route, dtype=np.float64)
        samples = _dense(route, _ROUTE_SAMPLE_M)
        keep_off = ROUTE_CLEARANCE_M + FURNITURE_MARGIN_M
        for x0, y0, x1, y1 in self._boxes:
            dx = np.maximum(np.maximum(x0 - samples[:, 0], samples[:, 0] - x1), 0.0)
            dy = np.maximum(np.maximum(y0 - samples[:, 1], samples[:, 1] - y1), 0.0)
            if np.hypot(dx, dy).min() >= keep_off:
                plan.box(x0, y0, x1, y1)
        for cx, cy, radius in self._discs:
            if np.hypot(samples[:, 0] - cx, samples[:, 1] - cy).min() - radius >= keep_off:
                plan.disc(cx, cy, radius)
        return World(
            name,
            plan.occupied,
            plan.resolution,
            plan.origin,
            route,
            start_heading,
            traversable=space,
            description=description,
        )


def door_angle(rng: np.random.Generator, visited: bool, p_closed: float = 0.4) -> float:
    """Leaf angle (deg) of a door: open when the route goes through it, else closed with
    probability ``p_closed``, ajar or open."""
    if visited:
        return DOOR_OPEN_DEG
    u = rng.random()
    if u < p_closed:
        return DOOR_CLOSED_DEG
    if u < p_closed + 0.5 * (1.0 - p_closed):
        return float(rng.uniform(*DOOR_AJAR_DEG))
    return DOOR_OPEN_DEG


def _dense(route: np.ndarray, step: float) -> np.ndarray:
    """Points every ``step`` (m) or closer along a polyline (k, 2)."""
    out = [route[:1]]
    for a, b in zip(route[:-1], route[1:], strict=True):
        n = max(int(math.ceil(np.hypot(*(b - a)) / step)), 1)
        out.append(a + (b - a) * (np.arange(1, n + 1)[:, None] / n))
    return np.concatenate(out)
