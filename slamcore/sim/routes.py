"""Exploration routes for worlds without one (ROS maps): cover the free space, return home.

1. Plan on a coarse grid (about 0.1 m) of the cells with at least ``clearance`` to a wall or to
   unknown space, restricted to the part reachable from the start (the safest cell).
2. Pick goals by farthest-point sampling in geodesic distance until every reachable cell is
   within ``coverage_radius`` of a goal.
3. Order the goals as a closed tour: nearest neighbour, then 2-opt, on geodesic distances.
4. Join consecutive goals by descending each goal's geodesic distance field, and shorten the
   paths by line of sight wherever the straight line keeps the clearance.
"""

from __future__ import annotations

import math

import numpy as np

from slamcore.sim._kernels import descend, geodesic_distance
from slamcore.sim.world import ROUTE_CLEARANCE_M, World

PLANNING_CELL_M = 0.1
#: The planning grid is coarsened further on large maps to keep at most this many cells.
MAX_PLANNING_CELLS = 500_000


def exploration_route(
    world: World,
    clearance: float = ROUTE_CLEARANCE_M + 0.1,
    coverage_radius: float = 4.0,
    max_goals: int = 40,
    start: tuple[float, float] | None = None,
) -> np.ndarray:
    """A closed route (k, 2) in metres that visits the reachable free space of ``world``.

    The default ``clearance`` has 0.1 m more than ``ROUTE_CLEARANCE_M`` because pure pursuit
    cuts the route's corners a little.
    ``start`` (m) is where the route begins and ends; by default the cell farthest from walls.
    Raises ``ValueError`` when no cell has the clearance or ``start`` is not in safe space.
    """
    cell_m = max(
        PLANNING_CELL_M,
        world.resolution,
        math.sqrt(world.width * world.height / MAX_PLANNING_CELLS) * world.resolution,
    )
    factor = max(1, int(math.ceil(cell_m / world.resolution - 1e-9)))
    cell = factor * world.resolution
    distance = world.distance_to_wall()
    rows, cols = distance.shape[0] // factor, distance.shape[1] // factor
    blocks = distance[: rows * factor, : cols * factor].reshape(rows, factor, cols, factor)
    coarse = blocks.min(axis=(1, 3))
    # A coarse cell is safe when every point in it is: its worst fine cell, less a half block.
    safe = np.ascontiguousarray(coarse >= clearance + cell * math.sqrt(0.5))
    if not safe.any():
        raise ValueError(f"no free space with {clearance} m clearance in world {world.name!r}")
    if start is None:
        start = np.unravel_index(int(np.argmax(np.where(safe, coarse, -1.0))), safe.shape)
    else:
        sx, sy = start
        start = (int((sy - world.origin[1]) // cell), int((sx - world.origin[0]) // cell))
        if not (0 <= start[0] < rows and 0 <= start[1] < cols and safe[start]):
            raise ValueError(f"route start {sx, sy} is not {clearance} m clear of walls")
    fields = [_field(safe, start)]
    goals = [start]
    nearest = fields[0].copy()
    while len(goals) < max_goals:
        candidates = np.where(np.isfinite(nearest), nearest, -1.0)
        far = np.unravel_index(int(np.argmax(candidates)), safe.shape)
        if candidates[far] * cell < coverage_radius:
            break
        goals.append(far)
        fields.append(_field(safe, far))
        nearest = np.minimum(nearest, fields[-1])
    matrix = np.array([[fields[j][goals[i]] for j in range(len(goals))] for i in range(len(goals))])
    tour = _two_opt(_nearest_neighbour_tour(matrix), matrix)
    tour.append(tour[0])

    def centre(rc) -> np.ndarray:
        return np.array(
            [world.origin[0] + (rc[1] + 0.5) * cell, world.origin[1] + (rc[0] + 0.5) * cell]
        )

    points = [centre(goals[tour[0]])]
    for a, b in zip(tour[:-1], tour[1:], strict=True):
        cells = descend(fields[b], goals[a][0], goals[a][1])
        path = [centre(rc) for rc in cells[1:]]
        points += _shortcut([points[-1], *path], world, clearance)[1:]
    return np.array(points)


def _field(safe: np.ndarray, cell) -> np.ndarray:
    """Geodesic distance (cells) from ``cell``, float32 to keep many of them small."""
    return geodesic_distance(safe, np.array([cell[0]]), np.array([cell[1]])).astype(np.float32)


def _nearest_neighbour_tour(matrix: np.ndarray) -> list[int]:
    tour, left = [0], set(range(1, matrix.shape[0]))
    while left:
        here = tour[-1]
        nxt = min(left, key=lambda j: (matrix[here, j], j))
        tour.append(nxt)
        left.remove(nxt)
    return tour


def _two_opt(tour: list[int], matrix: np.ndarray) -> list[int]:
    """Improve a closed tour (start fixed at index 0) by reversing segments."""
    n = len(tour)
    improved = True
    while improved:
        improved = False
        for i in range(1, n - 1):
            for j in range(i + 1, n):
                a, b = tour[i - 1], tour[i]
                c, d = tour[j], tour[(j + 1) % n]
                if matrix[a, c] + matrix[b, d] < matrix[a, b] + matrix[c, d] - 1e-9:
                    tour[i : j + 1] = tour[i : j + 1][::-1]
                    improved = True
    return tour


def _shortcut(path: list[np.ndarray], world: World, clearance: float) -> list[np.ndarray]:
    """Drop intermediate points wherever the straight line keeps ``clearance``."""
    out, i = [path[0]], 0
    while i < len(path) - 1:
        j = i + 1
        while j + 1 < len(path) and world.path_clearance(np.array([path[i], path[j + 1]])) >= (
            clearance
        ):
            j += 1
        out.append(path[j])
        i = j
    return out
