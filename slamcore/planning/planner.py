"""Global route planning on a costmap: A* over nav2 costs, then line-of-sight thinning.

1. Step costs follow nav2's NavFn planner: a cell costs ``neutral_cost + cost_factor * cost``
   (nav2 defaults 50 and 0.8), scaled so that free floor costs 1 per cell; cells at or above
   ``INSCRIBED`` are impassable. Paths so keep to the middle of corridors and doorways.
2. A* (:func:`slamcore.planning._kernels.grid_search`) finds the cheapest 8-connected cell
   path between the start and goal cells. On a large map it searches a coarser grid of at
   most ``max_search_cells`` blocks, each as costly as its worst cell (so the route keeps
   the clearance the fine map asks for); the start and goal blocks take their own cell's cost.
   A passage narrower than a block may be closed on the coarse grid: when the coarse search
   finds no path, the fine grid is searched before the goal is called unreachable.
3. Line-of-sight shortening (:func:`slamcore.planning._kernels.shortcut`) thins it to
   waypoints: a straight line replaces a stretch of path where it crosses no cell costlier
   than the stretch did (plus a small slack, or than free floor), so it keeps about the
   path's clearance and never comes within the robot's radius of an obstacle.
4. The length is the waypoints' polyline; the ETA drives it at ``nominal_speed`` and turns
   at each waypoint at ``turn_rate``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from slamcore.planning import _kernels
from slamcore.planning.costmap import (
    INSCRIBED,
    LETHAL,
    MAX_NON_OBSTACLE,
    NO_INFORMATION,
    Costmap,
)


@dataclass(frozen=True)
class PlannerOptions:
    """NavFn's step costs (dimensionless) and the speeds (m/s, rad/s) an ETA assumes."""

    neutral_cost: float = 50.0  # nav2 NavFn: cost of a step over free floor
    cost_factor: float = 0.8  # nav2 NavFn: weight of the costmap value in a step's cost
    free_cost: int = 0  # shortcuts may always cross cells of at most this cost
    shortcut_slack: int = 16  # shortcuts may cross cells this much costlier than the path did
    nominal_speed: float = 0.6  # m/s, average driving speed for the ETA
    turn_rate: float = 0.6  # rad/s, average yaw rate turning at waypoints for the ETA
    max_search_cells: int = 160_000  # larger maps are searched on blocks of several cells
    heuristic_weight: float = 1.0  # > 1: weighted A*, faster, paths up to this factor costlier


class PlanningError(ValueError):
    """A route that cannot be planned: ``which`` is ``"start"`` or ``"goal"``, ``where`` the
    point (m) in question."""

    def __init__(self, which: str, where: tuple[float, float], message: str) -> None:
        super().__init__(message)
        self.which = which
        self.where = (float(where[0]), float(where[1]))
        self.message = message


@dataclass(frozen=True)
class Route:
    """A planned route: waypoints (k, 2) in metres from start to goal, and its figures."""

    waypoints: np.ndarray
    length_m: float
    eta_s: float
    min_clearance_m: float
    cells_expanded: int

    def to_dict(self) -> dict:
        return {
            "waypoints": [[round(float(x), 3), round(float(y), 3)] for x, y in self.waypoints],
            "length_m": round(self.length_m, 3),
            "eta_s": round(self.eta_s, 2),
            "min_clearance_m": round(self.min_clearance_m, 3),
        }


class Planner:
    """Plans routes on one costmap; build it once per map (the step costs are cached)."""

    def __init__(self, costmap: Costmap, options: PlannerOptions | None = None) -> None:
        self.costmap = costmap
        self.options = options or PlannerOptions()
        o = self.options
        #: The costs searched: as the costmap's, but with ``allow_unknown`` an unknown cell
        #: costs the most a free cell may (NavFn does the same), so routes avoid it if they can.
        self.costs = costmap.costs.copy()
        if costmap.options.allow_unknown:
            self.costs[costmap.costs == NO_INFORMATION] = MAX_NON_OBSTACLE
        height, width = self.costs.shape
        #: Side (cells) of the search grid's blocks.
        self.block = max(1, int(math.ceil(math.sqrt(height * width / o.max_search_cells))))
        self._block_costs = _block_max(self.costs, self.block)
        costs = self._block_costs.astype(np.float64)
        self._step_costs = np.where(costs < INSCRIBED, self._step_cost(costs), np.inf)

    def _step_cost(self, costs):
        o = self.options
        return (o.neutral_cost + o.cost_factor * costs) / o.neutral_cost

    def check_point(self, which: str, x: float, y: float) -> tuple[int, int]:
        """The cell of a start or goal, or :class:`PlanningError` off the map or in an obstacle."""
        costmap = self.costmap
        row, col = costmap.cell_of(x, y)
        if not (math.isfinite(x) and math.isfinite(y)) or not costmap.contains(row, col):
            raise PlanningError(which, (x, y), f"{which} ({x:.2f}, {y:.2f}) is off the map")
        if self.costs[row, col] >= INSCRIBED:
            clearance = float(costmap.clearance[row, col])
            raise PlanningError(
                which,
                (x, y),
                f"{which} ({x:.2f}, {y:.2f}) is in an obstacle or keep-out zone: "
                f"{clearance:.2f} m from one, the robot needs "
                f"{costmap.options.robot_radius:.2f} m",
            )
        return row, col

    def plan(self, start: tuple[float, float], goal: tuple[float, float]) -> Route:
        """The route from ``start`` to ``goal`` (m); :class:`PlanningError` when none exists."""
        start_cell = self.check_point("start", *start)
        goal_cell = self.check_point("goal", *goal)
        found = self._search(start_cell, goal_cell, self.block)
        if found is None and self.block > 1:
            found = self._search(start_cell, goal_cell, 1)
        if found is None:
            raise PlanningError(
                "goal",
                goal,
                f"goal ({goal[0]:.2f}, {goal[1]:.2f}) is unreachable from the start "
                f"({start[0]:.2f}, {start[1]:.2f}): no passage with "
                f"{self.costmap.options.robot_radius:.2f} m clearance leads there",
            )
        cells, expanded = found
        o = self.options
        keep = _kernels.shortcut(self.costs, cells, o.free_cost, o.shortcut_slack, INSCRIBED)
        points = self.costmap.centre(cells[keep])
        points[0], points[-1] = start, goal
        if len(points) == 1:
            points = np.array([start, goal], dtype=np.float64)
        return self._route(points, expanded)

    def _search(self, start_cell, goal_cell, block: int):
        """Cells (k, 2) of the cheapest path on blocks of ``block`` cells (their centres,
        with the exact start and goal cells at the ends) and the count of blocks expanded;
        ``None`` when the goal cannot be reached."""
        step_costs = self._step_costs if block == self.block else self._fine_step_costs()
        start_block = (start_cell[0] // block, start_cell[1] // block)
        goal_block = (goal_cell[0] // block, goal_cell[1] // block)
        if block > 1:  # the start and goal blocks cost what their own cells cost
            step_costs = step_costs.copy()
            for cell, at in ((start_cell, start_block), (goal_cell, goal_block)):
                step_costs[at] = self._step_cost(float(self.costs[cell]))
        dist = np.full(step_costs.shape, np.inf)
        parents = np.full(step_costs.shape, _kernels.NO_PARENT, dtype=np.int64)
        expanded = _kernels.grid_search(
            step_costs, *start_block, *goal_block, self.options.heuristic_weight, dist, parents
        )
        if not math.isfinite(dist[goal_block]):
            return None
        blocks = _kernels.trace_path(parents, *goal_block)
        limit = [[self.costmap.height - 1, self.costmap.width - 1]]
        cells = np.minimum(blocks * block + block // 2, limit)
        cells = np.concatenate(([start_cell], cells[1:-1], [goal_cell])).astype(np.int64)
        return cells, int(expanded)

    def _fine_step_costs(self) -> np.ndarray:
        costs = self.costs.astype(np.float64)
        return np.where(costs < INSCRIBED, self._step_cost(costs), np.inf)

    def _route(self, points: np.ndarray, expanded: int) -> Route:
        segments = np.diff(points, axis=0)
        length = float(np.hypot(segments[:, 0], segments[:, 1]).sum())
        headings = np.arctan2(segments[:, 1], segments[:, 0])
        turns = np.abs((np.diff(headings) + math.pi) % (2.0 * math.pi) - math.pi)
        eta = length / self.options.nominal_speed + float(turns.sum()) / self.options.turn_rate
        clearance = self.costmap.clearance_along(points)
        return Route(points, length, eta, clearance, int(expanded))


def _block_max(costs: np.ndarray, block: int) -> np.ndarray:
    """Costs of ``block`` x ``block`` blocks (uint8): the worst cell of each, edges padded."""
    if block == 1:
        return costs
    height, width = costs.shape
    rows, cols = -(-height // block), -(-width // block)
    padded = np.full((rows * block, cols * block), LETHAL, dtype=np.uint8)
    padded[:height, :width] = costs
    return padded.reshape(rows, block, cols, block).max(axis=(1, 3))
