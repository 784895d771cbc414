"""Numba kernel of normal-space subsampling (Rusinkiewicz and Levoy 2001, section 3.1).

An evenly spaced subsample of a corridor scan keeps hundreds of points on the two long walls
and one or two on the end wall or a door recess, the only points that fix the position along
the corridor. Binning the points by the direction of their surface normal and taking the same
number from every bin (as far as a bin has points) keeps those few.
"""

from __future__ import annotations

import numpy as np
from numba import njit

NEIGHBOUR = 2  # the normal of point i comes from points i - 2 and i + 2 (in beam order)
MAX_SPAN_M = 1.0  # neighbours farther apart than this are not on one surface: no normal


@njit(cache=True, nogil=True)
def normal_space_index(points: np.ndarray, limit: int, n_bins: int) -> np.ndarray:
    """Indices (sorted) of at most ``limit`` rows of ``points`` (m, 2), in beam order.

    Each point's normal direction (mod pi) falls in one of ``n_bins`` bins; points whose
    neighbours are not on one surface go to one more bin. Every bin gets the same quota (a bin
    with fewer points gives its spare quota to the others), and a bin's quota is spread evenly
    over its points in beam order, so the result is deterministic.
    """
    m = points.shape[0]
    if limit <= 0 or m <= limit:
        return np.arange(m)
    n_all = n_bins + 1
    bins = np.empty(m, dtype=np.int64)
    counts = np.zeros(n_all, dtype=np.int64)
    for i in range(m):
        lo = max(i - NEIGHBOUR, 0)
        hi = min(i + NEIGHBOUR, m - 1)
        dx = points[hi, 0] - points[lo, 0]
        dy = points[hi, 1] - points[lo, 1]
        span = np.hypot(dx, dy)
        if hi == lo or span == 0.0 or span > MAX_SPAN_M:
            b = n_bins
        else:
            angle = np.arctan2(dy, dx)
            if angle < 0.0:
                angle += np.pi
            b = int(angle / np.pi * n_bins)
            if b >= n_bins:
                b = n_bins - 1
        bins[i] = b
        counts[b] += 1
    # Water filling: the smallest level whose capped counts reach the limit.
    level = 0
    total = 0
    while total < limit:
        level += 1
        total = 0
        for b in range(n_all):
            total += min(counts[b], level)
    quotas = np.empty(n_all, dtype=np.int64)
    for b in range(n_all):
        quotas[b] = min(counts[b], level - 1)
    spare = limit
    for b in range(n_all):
        spare -= quotas[b]
    for b in range(n_all):  # the last level's points, bin by bin, until the limit
        if spare > 0 and counts[b] >= level:
            quotas[b] += 1
            spare -= 1
    # Spread each bin's quota evenly over its members: member k is taken when its rank
    # crosses the next of q evenly spaced marks.
    seen = np.zeros(n_all, dtype=np.int64)
    taken = np.zeros(n_all, dtype=np.int64)
    keep = np.zeros(m, dtype=np.bool_)
    for i in range(m):
        b = bins[i]
        q = quotas[b]
        if q > 0 and taken[b] < q:
            mark = (taken[b] * counts[b]) // q  # rank of the next member to take
            if seen[b] >= mark:
                keep[i] = True
                taken[b] += 1
        seen[b] += 1
    return np.flatnonzero(keep)
