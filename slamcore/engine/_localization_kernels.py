"""Numba kernels of the Monte Carlo localizer: distance transform and likelihood-field weights.

Grids are indexed ``[row, col]`` with row 0 at the lowest y (the ``OccupancyGrid`` layout).

Notes
-----
The distance transform is the evaluation package's exact squared Euclidean transform
(Felzenszwalb & Huttenlocher 2012; inf everywhere on a grid without walls), re-exported. The
weights are the likelihood field of Thrun, Burgard and Fox, *Probabilistic Robotics* (2005),
section 6.4, Table 6.3, summed in log space.
"""

from __future__ import annotations

import math

from numba import njit

from slamcore.eval._kernels import squared_distance_transform

__all__ = ["squared_distance_transform", "likelihood_field_log_weights"]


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
