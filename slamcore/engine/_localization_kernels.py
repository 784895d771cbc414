"""Numba kernels of the Monte Carlo localizer: distance transform and likelihood-field weights.

Grids are indexed ``[row, col]`` with row 0 at the lowest y (the ``OccupancyGrid`` layout).

Notes
-----
The distance transform is the exact squared Euclidean transform of Felzenszwalb & Huttenlocher
(2012), "Distance transforms of sampled functions" (algorithm 1 on columns, then on rows). The
weights are the likelihood field of Thrun, Burgard and Fox, *Probabilistic Robotics* (2005),
section 6.4, Table 6.3, summed in log space.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

FAR = 1.0e20
"""Squared distance (cells^2) of a cell when the grid has no occupied cell at all."""


@njit(cache=True, nogil=True)
def _lower_envelope(f, out, v, z):
    """1-D squared distance: lower envelope of the parabolas ``(q - p)^2 + f[p]``."""
    n = f.shape[0]
    k = 0
    v[0] = 0
    z[0] = -FAR
    z[1] = FAR
    for q in range(1, n):
        s = ((f[q] + q * q) - (f[v[k]] + v[k] * v[k])) / (2.0 * q - 2.0 * v[k])
        while s <= z[k]:
            k -= 1
            s = ((f[q] + q * q) - (f[v[k]] + v[k] * v[k])) / (2.0 * q - 2.0 * v[k])
        k += 1
        v[k] = q
        z[k] = s
        z[k + 1] = FAR
    k = 0
    for q in range(n):
        while z[k + 1] < q:
            k += 1
        out[q] = (q - v[k]) * (q - v[k]) + f[v[k]]


@njit(cache=True, nogil=True)
def squared_distance_transform(occupied):
    """Squared distance (cells^2, float64 (H, W)) from each cell centre to the nearest occupied.

    ``occupied`` is bool (H, W); without any occupied cell every value is about ``FAR``.
    """
    height, width = occupied.shape
    n = max(height, width)
    f = np.empty(n, dtype=np.float64)
    line = np.empty(n, dtype=np.float64)
    v = np.empty(n, dtype=np.int64)
    z = np.empty(n + 1, dtype=np.float64)
    out = np.empty((height, width), dtype=np.float64)
    for col in range(width):
        for row in range(height):
            f[row] = 0.0 if occupied[row, col] else FAR
        _lower_envelope(f[:height], line[:height], v, z)
        for row in range(height):
            out[row, col] = line[row]
    for row in range(height):
        for col in range(width):
            f[col] = out[row, col]
        _lower_envelope(f[:width], line[:width], v, z)
        for col in range(width):
            out[row, col] = min(line[col], FAR)
    return out


@njit(cache=True, nogil=True)
def likelihood_field_log_weights(
    poses, points, distance, resolution, sigma_hit, z_hit, z_rand_density, max_distance, out
):
    """Log-likelihood ``log p(z | x, m)`` of one scan for each of the poses.

    Parameters
    ----------
    poses : float64 (N, 3), base poses in the grid frame (m, rad; the grid's origin at 0).
    points : float64 (M, 2), end points of the used beams in the base frame (m).
    distance : float32 (H, W), distance (m) from each cell to the nearest occupied cell,
        clamped at ``max_distance``.
    resolution : cell side (m).
    sigma_hit : standard deviation of the hit Gaussian (m).
    z_hit : weight of the hit Gaussian.
    z_rand_density : ``z_rand / z_max``, the density of a random reading (1/m).
    max_distance : distance (m) of an end point outside the grid.
    out : float64 (N,), filled with the summed log-likelihoods.
    """
    height, width = distance.shape
    gauss_norm = z_hit / (math.sqrt(2.0 * math.pi) * sigma_hit)
    inv_two_var = 1.0 / (2.0 * sigma_hit * sigma_hit)
    inv_res = 1.0 / resolution
    for i in range(poses.shape[0]):
        x, y, theta = poses[i, 0], poses[i, 1], poses[i, 2]
        c, s = math.cos(theta), math.sin(theta)
        total = 0.0
        for j in range(points.shape[0]):
            px, py = points[j, 0], points[j, 1]
            col = int(math.floor((x + c * px - s * py) * inv_res))
            row = int(math.floor((y + s * px + c * py) * inv_res))
            d = max_distance
            if 0 <= col < width and 0 <= row < height:
                d = distance[row, col]
            total += math.log(gauss_norm * math.exp(-d * d * inv_two_var) + z_rand_density)
        out[i] = total
