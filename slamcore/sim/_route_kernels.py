"""Numba kernel of the route planner: shortest paths over a grid with a per-cell cost."""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from slamcore.sim._kernels import _sift_down, _sift_up


@njit(cache=True, nogil=True)
def weighted_geodesic_distance(cost, start_row, start_col):
    """8-connected shortest-path cost from one start cell over a grid of per-cell costs.

    ``cost`` is float64 (H, W), the cost of a unit step through each cell (``inf`` =
    impassable); a step between neighbours costs its length (1 or sqrt(2) cells) times the mean
    of the two cells' costs. Unreachable cells get ``inf``. Dijkstra with a binary heap;
    returns float64 (H, W).
    """
    height, width = cost.shape
    dist = np.full((height, width), np.inf)
    heap_d = np.empty(height * width + 16, dtype=np.float64)
    heap_i = np.empty(height * width + 16, dtype=np.int64)
    if not math.isfinite(cost[start_row, start_col]):
        return dist
    dist[start_row, start_col] = 0.0
    heap_d[0] = 0.0
    heap_i[0] = start_row * width + start_col
    size = 1
    diagonal = math.sqrt(2.0)
    while size > 0:
        d = heap_d[0]
        index = heap_i[0]
        size -= 1
        heap_d[0] = heap_d[size]
        heap_i[0] = heap_i[size]
        _sift_down(heap_d, heap_i, size, 0)
        r = index // width
        c = index - r * width
        if d > dist[r, c]:
            continue
        for dr in range(-1, 2):
            for dc in range(-1, 2):
                if dr == 0 and dc == 0:
                    continue
                rr = r + dr
                cc = c + dc
                if rr < 0 or rr >= height or cc < 0 or cc >= width:
                    continue
                step_cost = cost[rr, cc]
                if not math.isfinite(step_cost):
                    continue
                length = diagonal if dr != 0 and dc != 0 else 1.0
                nd = d + length * 0.5 * (cost[r, c] + step_cost)
                if nd < dist[rr, cc]:
                    dist[rr, cc] = nd
                    if size == heap_d.shape[0]:
                        heap_d = np.concatenate((heap_d, np.empty_like(heap_d)))
                        heap_i = np.concatenate((heap_i, np.empty_like(heap_i)))
                    heap_d[size] = nd
                    heap_i[size] = rr * width + cc
                    size += 1
                    _sift_up(heap_d, heap_i, size - 1)
    return dist
