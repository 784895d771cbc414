"""Unmapped clutter: beds, trolleys and boxes that the LiDAR sees but a saved map does not hold.

:func:`add_clutter` returns a copy of a world with rectangular objects added beside its route,
for a ward that changed since it was mapped: simulate with the cluttered world, localize on the
original world's map (``world.to_occupancy_grid()``). Objects keep clear of the route by the
robot's clearance, so the route stays drivable; walking people are
:mod:`slamcore.sim.people`.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from slamcore.sim.world import ROUTE_CLEARANCE_M, World

SIZE_RANGE_M = ((0.5, 2.0), (0.4, 1.0))
"""Sides (m) of an object: long side in [0.5, 2.0] (trolley to bed), short side in [0.4, 1.0]."""
NEAR_ROUTE_M = 3.0
"""Objects stand within this distance of the route, where the LiDAR sees them."""
MAX_TRIES = 200
"""Candidate placements drawn per object before giving up on it."""


def add_clutter(world: World, count: int, seed: int) -> World:
    """A copy of ``world`` with ``count`` unmapped rectangles beside its route.

    Each object is an axis-aligned rectangle whose sides are drawn from ``SIZE_RANGE_M``, centred
    within ``NEAR_ROUTE_M`` of the route, and at least ``ROUTE_CLEARANCE_M`` (plus half a cell)
    from every route segment. Fewer objects are placed when the world has no room for more.
    """
    if count < 0:
        raise ValueError(f"count must be >= 0, got {count}")
    rng = np.random.default_rng(np.random.SeedSequence([seed, 0xC1A77E4]))
    occupied = world.occupied.copy()
    segments = np.stack((world.route[:-1], world.route[1:]), axis=1)  # (S, 2, 2)
    route_points = _route_points(segments)
    for _ in range(count):
        for _ in range(MAX_TRIES):
            box = _candidate(rng, world, route_points)
            if box is not None:
                (c0, r0), (c1, r1) = box
                occupied[r0:r1, c0:c1] = True
                break
    description = f"{world.description} + {count} unmapped objects (seed {seed})".strip()
    return dataclasses.replace(
        world, name=f"{world.name}+clutter", occupied=occupied, description=description
    )


def _candidate(rng, world: World, route_points: np.ndarray):
    """Cell bounds ``((col0, row0), (col1, row1))`` of one placement, or None if it is refused."""
    along = route_points[int(rng.integers(route_points.shape[0]))]  # uniform along the route
    angle = rng.uniform(0.0, 2.0 * np.pi)
    centre = along + rng.uniform(ROUTE_CLEARANCE_M, NEAR_ROUTE_M) * np.array(
        [np.cos(angle), np.sin(angle)]
    )
    long_side, short_side = (rng.uniform(*limits) for limits in SIZE_RANGE_M)
    half = 0.5 * (np.array([long_side, short_side]) if rng.random() < 0.5 else
                  np.array([short_side, long_side]))  # fmt: skip
    corners = np.array([centre - half, centre + half])
    if _box_distance(corners, route_points) < ROUTE_CLEARANCE_M + world.resolution:
        return None
    cols, rows = world.world_to_cell(corners)
    c0, c1 = int(cols[0]), int(cols[1]) + 1
    r0, r1 = int(rows[0]), int(rows[1]) + 1
    if c0 < 0 or r0 < 0 or c1 > world.width or r1 > world.height:
        return None
    if world.occupied[r0:r1, c0:c1].all():
        return None  # inside a wall: it would add nothing
    return (c0, r0), (c1, r1)


def _route_points(segments: np.ndarray) -> np.ndarray:
    """Points (n, 2) every 5 cm along the route's segments (S, 2, 2), evenly spaced."""
    lengths = np.hypot(*(segments[:, 1] - segments[:, 0]).T)
    steps = np.maximum(np.ceil(lengths / 0.05).astype(int), 1)
    return np.concatenate(
        [
            a + np.linspace(0.0, 1.0, n + 1)[:, None] * (b - a)
            for (a, b), n in zip(segments, steps, strict=True)
        ]
    )


def _box_distance(corners: np.ndarray, points: np.ndarray) -> float:
    """Smallest distance (m) from an axis-aligned box ``[[x0, y0], [x1, y1]]`` to ``points``."""
    gap = np.maximum(np.maximum(corners[0] - points, points - corners[1]), 0.0)
    return float(np.hypot(gap[:, 0], gap[:, 1]).min())
