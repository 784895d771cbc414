"""Route planning: nav2 inflation costs, keep-out zones, A* against Dijkstra, and the errors."""

from __future__ import annotations

import math

import numpy as np
import pytest

from slamcore.planning import INSCRIBED, LETHAL, Costmap, CostmapOptions, Planner, PlanningError
from slamcore.planning._kernels import (
    NO_PARENT,
    grid_search,
    line_max_cost,
    weighted_geodesic_distance,
)


def _room(n: int = 80, door: bool = True) -> np.ndarray:
    """ROS values of an n x n room at 5 cm with a wall across its middle (a door in it)."""
    data = np.zeros((n, n), dtype=np.int8)
    data[0, :] = data[-1, :] = data[:, 0] = data[:, -1] = 100
    data[:, n // 2 : n // 2 + 2] = 100
    if door:
        data[30:54, n // 2 : n // 2 + 2] = 0  # a 1.2 m door
    return data


def test_inflation_follows_nav2_semantics():
    options = CostmapOptions(robot_radius=0.3, inflation_radius=1.0, cost_scaling_factor=3.0)
    costmap = Costmap(_room(), 0.05, (0.0, 0.0), options)
    assert costmap.costs[0, 10] == LETHAL
    near = costmap.clearance <= 0.3
    assert np.all(costmap.costs[near & (costmap.clearance > 0)] == INSCRIBED)
    rows, cols = np.nonzero((costmap.clearance > 0.3) & (costmap.clearance <= 1.0))
    d = costmap.clearance[rows, cols].astype(np.float64)
    expected = np.floor(252 * np.exp(-3.0 * (d - 0.3)))
    np.testing.assert_array_equal(costmap.costs[rows, cols], expected)
    assert np.all(costmap.costs[costmap.clearance > 1.0] == 0)


def test_unknown_cells_are_obstacles_unless_allowed():
    data = _room()
    data[10:20, 10:20] = -1
    assert Costmap(data, 0.05, (0, 0)).costs[15, 15] == LETHAL
    allowed = Costmap(data, 0.05, (0, 0), CostmapOptions(allow_unknown=True))
    assert allowed.costs[15, 15] == 255
    # Allowed, they are driven through at the highest free cost: a route may start there.
    route = Planner(allowed).plan((0.75, 0.75), (1.5, 2.0))
    assert route.length_m > 1.0
    with pytest.raises(PlanningError):
        Planner(Costmap(data, 0.05, (0, 0))).plan((0.75, 0.75), (1.5, 2.0))


def test_astar_finds_the_dijkstra_cost_and_a_connected_path():
    rng = np.random.default_rng(7)
    cost = rng.uniform(1.0, 3.0, size=(40, 50))
    cost[rng.random(cost.shape) < 0.2] = np.inf
    cost[2, 3] = cost[35, 45] = 1.0
    reference = weighted_geodesic_distance(cost, 2, 3)
    dist = np.full(cost.shape, np.inf)
    parents = np.full(cost.shape, NO_PARENT, dtype=np.int64)
    settled = grid_search(cost, 2, 3, 35, 45, 1.0, dist, parents)
    assert settled > 0
    if math.isfinite(reference[35, 45]):
        assert dist[35, 45] == pytest.approx(reference[35, 45], rel=1e-12)
    else:
        assert math.isinf(dist[35, 45])


def test_route_goes_through_the_door_with_the_robot_radius_clear():
    costmap = Costmap(_room(), 0.05, (0.0, 0.0))
    route = Planner(costmap).plan((0.8, 0.8), (3.2, 3.2))
    assert route.waypoints[0].tolist() == [0.8, 0.8] and route.waypoints[-1].tolist() == [3.2, 3.2]
    assert route.min_clearance_m >= 0.3
    # Where the polyline crosses the wall (x = 2.05 m) it is inside the door (y 1.5 .. 2.7 m).
    ((a, b),) = [
        (p, q)
        for p, q in zip(route.waypoints[:-1], route.waypoints[1:], strict=True)
        if p[0] < 2.05 <= q[0]
    ]
    crossing_y = a[1] + (b[1] - a[1]) * (2.05 - a[0]) / (b[0] - a[0])
    assert 1.5 + 0.3 <= crossing_y <= 2.7 - 0.3
    assert route.length_m > math.dist((0.8, 0.8), (3.2, 3.2))
    assert route.eta_s > route.length_m / 0.6


def test_keepout_zone_blocks_the_only_door():
    door = np.array([[1.7, 1.4], [2.4, 1.4], [2.4, 2.8], [1.7, 2.8]])
    planner = Planner(Costmap(_room(), 0.05, (0.0, 0.0), keepout=[door]))
    with pytest.raises(PlanningError) as error:
        planner.plan((0.8, 0.8), (3.2, 3.2))
    assert error.value.which == "goal" and "unreachable" in error.value.message


def test_start_in_a_wall_and_goal_off_the_map_are_named():
    planner = Planner(Costmap(_room(), 0.05, (0.0, 0.0)))
    with pytest.raises(PlanningError) as error:
        planner.plan((0.02, 1.0), (3.2, 3.2))
    assert error.value.which == "start" and error.value.where == (0.02, 1.0)
    with pytest.raises(PlanningError) as error:
        planner.plan((0.8, 0.8), (30.0, 3.2))
    assert error.value.which == "goal" and "off the map" in error.value.message


def test_block_search_on_a_large_map_keeps_the_clearance():
    data = np.zeros((600, 600), dtype=np.int8)
    data[0, :] = data[-1, :] = data[:, 0] = data[:, -1] = 100
    data[:, 300:303] = 100
    data[400:424, 300:303] = 0  # a 1.2 m door
    planner = Planner(Costmap(data, 0.05, (0.0, 0.0)))
    assert planner.block > 1
    route = planner.plan((2.0, 2.0), (28.0, 2.0))
    assert route.min_clearance_m >= 0.3
    assert any(19.5 < y < 21.5 for _, y in route.waypoints)


def test_a_passage_narrower_than_a_block_is_found_on_the_fine_grid():
    data = np.zeros((600, 600), dtype=np.int8)
    data[0, :] = data[-1, :] = data[:, 0] = data[:, -1] = 100
    data[:, 300:303] = 100
    data[400:413, 300:303] = 0  # 0.65 m: one row of cells keeps 0.3 m from both jambs
    planner = Planner(Costmap(data, 0.05, (0.0, 0.0)))
    assert planner.block == 2
    assert planner.costmap.passable()[406, 300:303].all()
    assert not planner.costmap.passable()[405, 300:303].any()
    route = planner.plan((2.0, 2.0), (28.0, 2.0))
    assert route.min_clearance_m >= 0.3


def _dense_line_max(costs, r0, c0, r1, c1):
    """Reference: the highest cost under 20 001 points of the line (cell centres at integers)."""
    t = np.linspace(0.0, 1.0, 20001)
    rows = np.floor(r0 + (r1 - r0) * t + 0.5).astype(int)
    cols = np.floor(c0 + (c1 - c0) * t + 0.5).astype(int)
    return int(costs[rows, cols].max())


def test_line_max_cost_sees_every_cell_the_line_crosses():
    rng = np.random.default_rng(11)
    costs = rng.integers(0, 255, size=(30, 30)).astype(np.uint8)
    for _ in range(300):
        r0, c0, r1, c1 = (int(v) for v in rng.integers(0, 30, size=4))
        got = line_max_cost(costs, r0, c0, r1, c1)
        assert got >= _dense_line_max(costs, r0, c0, r1, c1), (r0, c0, r1, c1)
    # A diagonal through corners also counts the two cells beside each corner.
    grid = np.zeros((3, 3), dtype=np.uint8)
    grid[0, 1] = 200
    assert line_max_cost(grid, 0, 0, 1, 1) == 200
    assert line_max_cost(grid, 2, 0, 2, 2) == 0


def test_thinned_routes_never_cross_a_cell_within_the_robot_radius():
    rng = np.random.default_rng(5)
    data = np.zeros((120, 120), dtype=np.int8)
    data[rng.random(data.shape) < 0.004] = 100  # scattered posts
    data[0, :] = data[-1, :] = data[:, 0] = data[:, -1] = 100
    costmap = Costmap(data, 0.05, (0.0, 0.0))
    planner = Planner(costmap)
    free = np.argwhere(costmap.passable())
    for _ in range(20):
        a, b = free[rng.integers(len(free), size=2)]
        try:
            route = planner.plan(*costmap.centre(np.array([a, b])))
        except PlanningError:
            continue
        cells = [costmap.cell_of(x, y) for x, y in route.waypoints]
        for (r0, c0), (r1, c1) in zip(cells[:-1], cells[1:], strict=True):
            assert _dense_line_max(costmap.costs, r0, c0, r1, c1) < INSCRIBED
