"""Exploration routes for worlds without one (ROS maps): cover the free space, return home.

1. Plan on a coarse grid (about 0.1 m, coarser on large maps) of the cells whose every point
   keeps ``passage_clearance`` to a wall or to unknown space, restricted to the part reachable
   from the start (the safest cell). Narrow doorways stay open: a patient-room door of 1.0 to
   1.2 m leaves only 0.5 to 0.6 m either side of the robot's centre.
2. Weigh each cell by how close it is to a wall (``CENTRING_DISTANCE_M``), so that shortest
   paths keep to the middle of corridors and doorways rather than grazing corners.
3. Pick goals by farthest-point sampling in that path cost until every reachable cell is within
   ``coverage_radius`` of a goal (a room behind a door gets its own goal).
4. Order the goals as a closed tour: nearest neighbour, then 2-opt, on path costs.
5. Join consecutive goals by descending each goal's cost field, and shorten the paths by line
   of sight wherever the straight line keeps ``clearance`` (or, in a doorway narrower than
   that, the clearance of the path it replaces).
"""

from __future__ import annotations

import math

import numpy as np

from slamcore.planning._kernels import weighted_geodesic_distance
from slamcore.sim._kernels import descend
from slamcore.sim.world import ROUTE_CLEARANCE_M, World

PLANNING_CELL_M = 0.1
#: The planning grid is coarsened further on large maps to keep at most this many cells.
MAX_PLANNING_CELLS = 500_000
#: Cells closer than this to a wall (m) cost more to drive through, up to ``1 + CENTRING_WEIGHT``
#: times at the wall, so that paths keep to the middle of passages up to 2.4 m wide.
CENTRING_DISTANCE_M = 1.2
CENTRING_WEIGHT = 3.0


def exploration_route(
    world: World,
    clearance: float = ROUTE_CLEARANCE_M + 0.1,
    coverage_radius: float = 4.0,
    max_goals: int = 400,
    start: tuple[float, float] | None = None,
    passage_clearance: float = ROUTE_CLEARANCE_M + 0.05,
) -> np.ndarray:
    """A closed route (k, 2) in metres that visits the reachable free space of ``world``.

    ``clearance`` (m) is kept wherever the map allows it; it has 0.1 m more than
    ``ROUTE_CLEARANCE_M`` because pure pursuit cuts the route's corners a little. Narrower
    passages (doorways) down to ``passage_clearance`` (m) are driven through their middle.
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
    # A straight step between neighbouring coarse centres stays inside their two blocks, so a
    # block is safe when its worst fine cell centre keeps the clearance plus half a fine cell.
    passage = min(passage_clearance, clearance)
    safe = np.ascontiguousarray(coarse >= passage + world.resolution * math.sqrt(0.5))
    if not safe.any():
        raise ValueError(f"no free space with {passage} m clearance in world {world.name!r}")
    if start is None:
        start = np.unravel_index(int(np.argmax(np.where(safe, coarse, -1.0))), safe.shape)
    else:
        sx, sy = start
        start = (int((sy - world.origin[1]) // cell), int((sx - world.origin[0]) // cell))
        if not (0 <= start[0] < rows and 0 <= start[1] < cols and safe[start]):
            raise ValueError(f"route start {sx, sy} is not {passage} m clear of walls")
    closeness = np.clip(1.0 - coarse / CENTRING_DISTANCE_M, 0.0, 1.0)
    cost = np.where(safe, 1.0 + CENTRING_WEIGHT * closeness, np.inf)
    goals, fields = _farthest_goals(cost, start, coverage_radius / cell, max_goals)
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


def _farthest_goals(cost: np.ndarray, start, radius_cells: float, max_goals: int):
    """Goals (row, col) by farthest-point sampling in path cost, and each goal's cost field.

    Path cost is at least the path length (cells), so a cell within ``radius_cells`` of a goal
    in cost is within that distance along the way too.
    """
    fields = [_field(cost, start)]
    goals = [start]
    nearest = fields[0].copy()
    while len(goals) < max_goals:
        candidates = np.where(np.isfinite(nearest), nearest, -1.0)
        far = np.unravel_index(int(np.argmax(candidates)), cost.shape)
        if candidates[far] < radius_cells:
            break
        goals.append(far)
        fields.append(_field(cost, far))
        nearest = np.minimum(nearest, fields[-1])
    return goals, fields


def _field(cost: np.ndarray, cell) -> np.ndarray:
    """Path cost (cells) from ``cell``, float32 to keep many of them small."""
    return weighted_geodesic_distance(cost, int(cell[0]), int(cell[1])).astype(np.float32)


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
    """Drop intermediate points wherever the straight line keeps ``clearance``, or, where the
    path itself passes closer (a doorway), as much clearance as the path it replaces."""
    out, i = [path[0]], 0
    while i < len(path) - 1:
        j = i + 1
        replaced = world.path_clearance(np.array([path[i], path[j]]))
        while j + 1 < len(path):
            replaced = min(replaced, world.path_clearance(np.array([path[j], path[j + 1]])))
            line = world.path_clearance(np.array([path[i], path[j + 1]]))
            if line < min(clearance, replaced):
                break
            j += 1
        out.append(path[j])
        i = j
    return out
