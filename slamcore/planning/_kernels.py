"""Numba kernels of the route planner: Dijkstra / A* over a grid of per-cell step costs, and the
line-of-sight test that thins a cell path into waypoints.

The search is one kernel for both uses: the exploration routes of the simulator want a whole
cost field from one cell (Dijkstra, no goal), the delivery planner wants one path to a goal
(A*, Hart, Nilsson and Raphael 1968, with the octile distance times the cheapest step cost as
its admissible and consistent heuristic).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

NO_PARENT = -1
_INITIAL_HEAP = 1 << 16


@njit(cache=True, nogil=True)
def _sift_up(heap_d, heap_i, i):
    while i > 0:
        parent = (i - 1) // 2
        if heap_d[parent] <= heap_d[i]:
            break
        heap_d[parent], heap_d[i] = heap_d[i], heap_d[parent]
        heap_i[parent], heap_i[i] = heap_i[i], heap_i[parent]
        i = parent


@njit(cache=True, nogil=True)
def _sift_down(heap_d, heap_i, size, i):
    while True:
        left = 2 * i + 1
        smallest = i
        if left < size and heap_d[left] < heap_d[smallest]:
            smallest = left
        if left + 1 < size and heap_d[left + 1] < heap_d[smallest]:
            smallest = left + 1
        if smallest == i:
            break
        heap_d[smallest], heap_d[i] = heap_d[i], heap_d[smallest]
        heap_i[smallest], heap_i[i] = heap_i[i], heap_i[smallest]
        i = smallest


@njit(cache=True, nogil=True)
def _octile(r, c, goal_row, goal_col):
    dr = abs(r - goal_row)
    dc = abs(c - goal_col)
    return (math.sqrt(2.0) - 1.0) * min(dr, dc) + max(dr, dc)


@njit(cache=True, nogil=True)
def grid_search(cost, start_row, start_col, goal_row, goal_col, min_cost, dist, parents):
    """8-connected shortest paths from a start cell over per-cell step costs.

    ``cost`` is float64 (H, W), the cost of a unit step through each cell (``inf`` =
    impassable); a step between neighbours costs its length (1 or sqrt(2) cells) times the mean
    of the two cells' costs. ``dist`` (float64 (H, W), filled with ``inf`` by the caller) gets
    the path cost of every settled cell, ``parents`` (int64 (H, W), filled with ``NO_PARENT``)
    the flat index of each cell's predecessor. A goal row < 0 runs Dijkstra over the whole
    grid; otherwise A* stops when the goal is settled, with the heuristic octile distance times
    ``min_cost`` (the cheapest cost of any cell, so that it never overestimates). Returns the
    number of cells settled.
    """
    height, width = cost.shape
    if not math.isfinite(cost[start_row, start_col]):
        return 0
    use_goal = goal_row >= 0
    capacity = height * width + 16 if not use_goal else min(height * width + 16, _INITIAL_HEAP)
    heap_d = np.empty(capacity, dtype=np.float64)
    heap_i = np.empty(capacity, dtype=np.int64)
    closed = np.zeros((height, width), dtype=np.bool_)
    dist[start_row, start_col] = 0.0
    heap_d[0] = _octile(start_row, start_col, goal_row, goal_col) * min_cost if use_goal else 0.0
    heap_i[0] = start_row * width + start_col
    size = 1
    settled = 0
    diagonal = math.sqrt(2.0)
    while size > 0:
        index = heap_i[0]
        size -= 1
        heap_d[0] = heap_d[size]
        heap_i[0] = heap_i[size]
        _sift_down(heap_d, heap_i, size, 0)
        r = index // width
        c = index - r * width
        if closed[r, c]:
            continue
        closed[r, c] = True
        settled += 1
        if use_goal and r == goal_row and c == goal_col:
            break
        d = dist[r, c]
        for dr in range(-1, 2):
            for dc in range(-1, 2):
                if dr == 0 and dc == 0:
                    continue
                rr = r + dr
                cc = c + dc
                if rr < 0 or rr >= height or cc < 0 or cc >= width or closed[rr, cc]:
                    continue
                step_cost = cost[rr, cc]
                if not math.isfinite(step_cost):
                    continue
                length = diagonal if dr != 0 and dc != 0 else 1.0
                nd = d + length * 0.5 * (cost[r, c] + step_cost)
                if nd < dist[rr, cc]:
                    dist[rr, cc] = nd
                    parents[rr, cc] = index
                    if size == heap_d.shape[0]:
                        heap_d = np.concatenate((heap_d, np.empty_like(heap_d)))
                        heap_i = np.concatenate((heap_i, np.empty_like(heap_i)))
                    key = nd
                    if use_goal:
                        key += _octile(rr, cc, goal_row, goal_col) * min_cost
                    heap_d[size] = key
                    heap_i[size] = rr * width + cc
                    size += 1
                    _sift_up(heap_d, heap_i, size - 1)
    return settled


@njit(cache=True, nogil=True)
def weighted_geodesic_distance(cost, start_row, start_col):
    """Path cost (float64 (H, W), ``inf`` where unreachable) from one cell to every cell:
    :func:`grid_search` without a goal."""
    dist = np.full(cost.shape, np.inf)
    parents = np.full(cost.shape, NO_PARENT, dtype=np.int64)
    grid_search(cost, start_row, start_col, -1, -1, 1.0, dist, parents)
    return dist


@njit(cache=True, nogil=True)
def trace_path(parents, goal_row, goal_col):
    """Cells (k, 2) ``(row, col)`` from the search's start to the goal, following ``parents``."""
    width = parents.shape[1]
    count = 1
    index = goal_row * width + goal_col
    while parents[index // width, index % width] != NO_PARENT:
        index = parents[index // width, index % width]
        count += 1
    cells = np.empty((count, 2), dtype=np.int64)
    index = goal_row * width + goal_col
    for k in range(count - 1, -1, -1):
        r = index // width
        cells[k, 0] = r
        cells[k, 1] = index - r * width
        index = parents[r, index - r * width]
    return cells


@njit(cache=True, nogil=True)
def line_max_cost(costs, r0, c0, r1, c1):
    """Highest cost (uint8 grid) of every cell a straight line between two cell centres passes
    through, corners included: a grid traversal (Amanatides and Woo 1987) that steps into both
    neighbours where the line crosses a cell corner exactly."""
    highest = costs[r0, c0]
    dr = r1 - r0
    dc = c1 - c0
    step_r = 1 if dr > 0 else -1
    step_c = 1 if dc > 0 else -1
    n_r = abs(dr)
    n_c = abs(dc)
    # Parametric distance (t in [0, 1]) to the next row and column boundary, and per cell.
    t_delta_r = 1.0 / n_r if n_r > 0 else math.inf
    t_delta_c = 1.0 / n_c if n_c > 0 else math.inf
    t_r = 0.5 * t_delta_r
    t_c = 0.5 * t_delta_c
    r = r0
    c = c0
    while r != r1 or c != c1:
        if abs(t_r - t_c) < 1e-12:  # through a corner: both side cells touch the line
            if costs[r + step_r, c] > highest:
                highest = costs[r + step_r, c]
            if costs[r, c + step_c] > highest:
                highest = costs[r, c + step_c]
            r += step_r
            c += step_c
            t_r += t_delta_r
            t_c += t_delta_c
        elif t_r < t_c:
            r += step_r
            t_r += t_delta_r
        else:
            c += step_c
            t_c += t_delta_c
        if costs[r, c] > highest:
            highest = costs[r, c]
    return highest


@njit(cache=True, nogil=True)
def shortcut(costs, cells, free_cost, slack, ceiling):
    """Indices into ``cells`` (k, 2) of the waypoints left after line-of-sight shortening.

    From each kept waypoint the path jumps to the farthest later cell whose straight line
    crosses no cell costlier than ``max(free_cost, slack + highest cost on the path it
    replaces)``, and none of ``ceiling`` or more: the shortcut comes hardly nearer to an
    obstacle than the searched path did, and on open floor (cost up to ``free_cost``) it is a
    straight line.
    """
    n = cells.shape[0]
    keep = np.empty(n, dtype=np.int64)
    kept = 1
    keep[0] = 0
    i = 0
    while i < n - 1:
        j = i + 1
        replaced = np.int64(max(costs[cells[i, 0], cells[i, 1]], costs[cells[j, 0], cells[j, 1]]))
        while j + 1 < n:
            replaced = max(replaced, costs[cells[j + 1, 0], cells[j + 1, 1]])
            limit = min(max(free_cost, replaced + slack), ceiling - 1)
            if (
                line_max_cost(costs, cells[i, 0], cells[i, 1], cells[j + 1, 0], cells[j + 1, 1])
                > limit
            ):
                break
            j += 1
        keep[kept] = j
        kept += 1
        i = j
    return keep[:kept]
