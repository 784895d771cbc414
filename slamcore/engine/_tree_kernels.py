"""Numba kernels of the trajectory tree: path read-out and pruning of unreachable nodes."""

from __future__ import annotations

import numpy as np
from numba import njit


@njit(cache=True, nogil=True)
def trace_path(parent: np.ndarray, node: int) -> np.ndarray:
    """Node indices from the root to ``node`` (int64), following ``parent`` (-1 = root)."""
    length = 0
    current = node
    while current >= 0:
        length += 1
        current = parent[current]
    path = np.empty(length, dtype=np.int64)
    current = node
    for i in range(length - 1, -1, -1):
        path[i] = current
        current = parent[current]
    return path


@njit(cache=True, nogil=True)
def reachable_nodes(parent: np.ndarray, count: int, leaves: np.ndarray) -> np.ndarray:
    """Boolean mask (count,) of the nodes that are ancestors of (or equal to) any leaf."""
    keep = np.zeros(count, dtype=np.bool_)
    for leaf in leaves:
        current = leaf
        while current >= 0 and not keep[current]:
            keep[current] = True
            current = parent[current]
    return keep
