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

import numpy as np
from numba import njit

from slamcore.eval._kernels import squared_distance_transform

__all__ = [
    "beam_skip_log_weights",
    "hit_fraction",
    "kld_draw",
    "kept_through_wall_fractions",
    "kld_limit",
    "likelihood_field_log_weights",
    "refine_pose",
    "short_beams",
    "squared_distance_transform",
    "through_wall_beams",
]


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


@njit(cache=True, nogil=True)
def _end_point_distance(x, y, c, s, px, py, inv_res, distance, max_distance):
    """Distance field (m) at the base-frame end point ``(px, py)`` seen from a pose at ``(x, y)``
    with heading cosine ``c`` and sine ``s``."""
    height, width = distance.shape
    col = int(math.floor((x + c * px - s * py) * inv_res))
    row = int(math.floor((y + s * px + c * py) * inv_res))
    if 0 <= col < width and 0 <= row < height:
        return distance[row, col]
    return max_distance


@njit(cache=True, nogil=True)
def beam_skip_log_weights(
    poses,
    points,
    distance,
    resolution,
    sigma_hit,
    z_hit,
    z_rand_density,
    max_distance,
    skip_distance,
    skip_threshold,
    skip_error_threshold,
    out,
):
    """Likelihood-field log-likelihoods with AMCL's beam skipping; returns the beams skipped.

    A beam whose end point lies within ``skip_distance`` of a wall for fewer than
    ``skip_threshold`` of the particles is explained by something the map does not hold (a bed,
    a person) and left out of every particle's sum. When more than ``skip_error_threshold`` of
    the beams would be skipped, the filter, not the map, is wrong: all beams count.

    Parameters are those of :func:`likelihood_field_log_weights`, plus ``skip_distance`` (m) and
    the two fractions in [0, 1].

    Notes
    -----
    ROS ``amcl``, ``AMCLLaser::LikelihoodFieldModelProb`` (``do_beamskip``): the same rule, with
    log-likelihoods summed instead of AMCL's cubed beam probabilities.
    """
    n_poses, n_points = poses.shape[0], points.shape[0]
    gauss_norm = z_hit / (math.sqrt(2.0 * math.pi) * sigma_hit)
    inv_two_var = 1.0 / (2.0 * sigma_hit * sigma_hit)
    inv_res = 1.0 / resolution
    agree = np.zeros(n_points, dtype=np.int64)
    for i in range(n_poses):
        x, y, theta = poses[i, 0], poses[i, 1], poses[i, 2]
        c, s = math.cos(theta), math.sin(theta)
        for j in range(n_points):
            d = _end_point_distance(
                x, y, c, s, points[j, 0], points[j, 1], inv_res, distance, max_distance
            )
            if d < skip_distance:
                agree[j] += 1
    use = np.empty(n_points, dtype=np.bool_)
    skipped = 0
    for j in range(n_points):
        use[j] = agree[j] >= skip_threshold * n_poses
        if not use[j]:
            skipped += 1
    if skipped > skip_error_threshold * n_points:
        use[:] = True
        skipped = 0
    for i in range(n_poses):
        x, y, theta = poses[i, 0], poses[i, 1], poses[i, 2]
        c, s = math.cos(theta), math.sin(theta)
        total = 0.0
        for j in range(n_points):
            if use[j]:
                d = _end_point_distance(
                    x, y, c, s, points[j, 0], points[j, 1], inv_res, distance, max_distance
                )
                total += math.log(gauss_norm * math.exp(-d * d * inv_two_var) + z_rand_density)
        out[i] = total
    return skipped


@njit(cache=True, nogil=True)
def kld_limit(bins, kld_err, kld_z):
    """Sample size that keeps the K-L divergence below ``kld_err`` over ``bins`` occupied bins.

    Notes
    -----
    Fox, "Adapting the sample size in particle filters through KLD-sampling", IJRR 2003, eq. 9
    (the Wilson-Hilferty approximation of the chi-square quantile).
    """
    if bins <= 1:
        return 1
    k = bins - 1.0
    b = 2.0 / (9.0 * k)
    x = 1.0 - b + math.sqrt(b) * kld_z
    return int(math.ceil(k / (2.0 * kld_err) * x * x * x))


@njit(cache=True, nogil=True)
def kld_draw(
    cumulative, uniforms, poses, bin_xy, bin_theta, kld_err, kld_z, min_count, max_count, parents
):
    """Draw parents by weight until the sample is as large as its spread needs (KLD-sampling).

    Parameters
    ----------
    cumulative : float64 (N,), cumulative normalized weights (last = 1).
    uniforms : float64 (>= max_count,), uniform draws in [0, 1).
    poses : float64 (N, 3), the particles (m, rad).
    bin_xy, bin_theta : histogram bin (m, rad).
    kld_err, kld_z : Fox's epsilon and z_(1-delta).
    min_count, max_count : bounds of the sample size.
    parents : int64 (>= max_count,), filled with the drawn indices.

    Returns
    -------
    The sample size n; ``parents[:n]`` are the drawn particles.

    Notes
    -----
    Fox 2003, Table 1: each draw that lands in an empty bin of the (x, y, theta) histogram raises
    the bound of eq. 9; drawing stops when the sample reaches it (and ``min_count``).
    """
    occupied = set()
    occupied.add(np.int64(-1))
    occupied.discard(np.int64(-1))
    n_weights = cumulative.shape[0]
    count = 0
    bins = 0
    while count < max_count:
        index = np.searchsorted(cumulative, uniforms[count], side="right")
        if index >= n_weights:
            index = n_weights - 1
        parents[count] = index
        count += 1
        bx = np.int64(math.floor(poses[index, 0] / bin_xy))
        by = np.int64(math.floor(poses[index, 1] / bin_xy))
        bt = np.int64(math.floor(poses[index, 2] / bin_theta))
        key = (bx & 0x1FFFFF) | ((by & 0x1FFFFF) << 21) | ((bt & 0x1FFFFF) << 42)
        if key not in occupied:
            occupied.add(key)
            bins += 1
        if count >= min_count and count >= kld_limit(bins, kld_err, kld_z):
            break
    return count


@njit(cache=True, nogil=True)
def hit_fraction(pose, points, distance, resolution, tolerance, max_distance):
    """Fraction in [0, 1] of end points (base frame, (M, 2)) within ``tolerance`` (m) of a wall
    when seen from ``pose`` (3,) in the grid frame; 0 for no points."""
    if points.shape[0] == 0:
        return 0.0
    c, s = math.cos(pose[2]), math.sin(pose[2])
    inv_res = 1.0 / resolution
    hits = 0
    for j in range(points.shape[0]):
        d = _end_point_distance(
            pose[0], pose[1], c, s, points[j, 0], points[j, 1], inv_res, distance, max_distance
        )
        if d <= tolerance:
            hits += 1
    return hits / points.shape[0]


@njit(cache=True, nogil=True, inline="always")
def _wall_on_ray(distance, ox, oy, ux, uy, step, inv_res, n_steps):
    """Whether one of the ``n_steps`` samples ``(ox, oy) + k step (ux, uy)`` (grid frame, m)
    falls on a wall cell (distance 0) of ``distance``; samples off the grid are not walls."""
    height, width = distance.shape
    for k in range(n_steps):
        col = int(math.floor((ox + ux * k * step) * inv_res))
        row = int(math.floor((oy + uy * k * step) * inv_res))
        if 0 <= col < width and 0 <= row < height and distance[row, col] <= 0.0:
            return True
    return False


@njit(cache=True, nogil=True)
def short_beams(pose, sensor, points, distance, resolution, margin, out):
    """Mark the beams that end short of the map's wall, seen from ``pose``; returns their count.

    A beam from the sensor at ``sensor`` (base frame, (2,)) to its end point (base frame,
    ``points`` (M, 2)) is short when the map holds no wall (a cell at distance 0) along it up
    to ``margin`` (m) beyond its end: something the map does not hold stopped it. Such beams
    are the short readings of the beam model (Probabilistic Robotics, section 6.3.1, ``p_short``);
    the likelihood field cannot tell them from hits, so the localizer leaves them out.

    ``pose`` (3,) is in the grid frame; ``out`` (M,) bool is filled (True = short).
    """
    c, s = math.cos(pose[2]), math.sin(pose[2])
    inv_res = 1.0 / resolution
    step = 0.5 * resolution
    ox = pose[0] + c * sensor[0] - s * sensor[1]
    oy = pose[1] + s * sensor[0] + c * sensor[1]
    count = 0
    for j in range(points.shape[0]):
        ex = pose[0] + c * points[j, 0] - s * points[j, 1]
        ey = pose[1] + s * points[j, 0] + c * points[j, 1]
        length = math.hypot(ex - ox, ey - oy)
        short = True
        if length > 0.0:
            ux, uy = (ex - ox) / length, (ey - oy) / length
            n_steps = int((length + margin) / step) + 1
            short = not _wall_on_ray(distance, ox, oy, ux, uy, step, inv_res, n_steps)
        out[j] = short
        if short:
            count += 1
    return count


@njit(cache=True, nogil=True)
def through_wall_beams(pose, sensor, points, distance, resolution, margin):
    """Count the beams that pass through a wall of the map, seen from ``pose``.

    A beam from the sensor at ``sensor`` (base frame, (2,)) to its end point (``points``
    (M, 2), base frame) passes through a wall when its ray meets a wall cell (distance 0) more
    than ``margin`` (m) before its end. An object the map does not hold can only shorten a beam,
    so at the right pose such beams are rare (a door the map has shut); at a wrong pose in a
    look-alike place many are: the kidnap signal that clutter does not give.

    ``pose`` (3,) is in the grid frame.
    """
    c, s = math.cos(pose[2]), math.sin(pose[2])
    inv_res = 1.0 / resolution
    step = 0.5 * resolution
    ox = pose[0] + c * sensor[0] - s * sensor[1]
    oy = pose[1] + s * sensor[0] + c * sensor[1]
    count = 0
    for j in range(points.shape[0]):
        ex = pose[0] + c * points[j, 0] - s * points[j, 1]
        ey = pose[1] + s * points[j, 0] + c * points[j, 1]
        length = math.hypot(ex - ox, ey - oy)
        if length <= margin:
            continue
        ux, uy = (ex - ox) / length, (ey - oy) / length
        n_steps = int((length - margin) / step)
        if _wall_on_ray(distance, ox, oy, ux, uy, step, inv_res, n_steps):
            count += 1
    return count


@njit(cache=True, nogil=True)
def kept_through_wall_fractions(poses, sensor, points, distance, resolution, short_margin,
                                through_margin, out):  # fmt: skip
    """For each pose (grid frame, (N, 3)), the fraction of the beams not short there
    (:func:`short_beams`, ``short_margin``) that pass through a wall
    (:func:`through_wall_beams`, ``through_margin``); 0 where every beam is short.

    A short beam meets no wall up to beyond its end, so it never passes through one: the count
    through walls over all beams is the count over the kept ones. ``out`` (N,) is filled.
    """
    short = np.empty(points.shape[0], dtype=np.bool_)
    for i in range(poses.shape[0]):
        n_short = short_beams(poses[i], sensor, points, distance, resolution, short_margin, short)
        kept = points.shape[0] - n_short
        through = through_wall_beams(poses[i], sensor, points, distance, resolution,
                                     through_margin)  # fmt: skip
        out[i] = through / kept if kept > 0 else 0.0


WALL_DEPTH = 0.0
"""The distance fit counts wall cells as this many cells inside the wall (m: -WALL_DEPTH *
resolution). 0 puts the zero of the interpolated distance at the wall cells' centres: in a map
built from scans, beams end inside the wall cells, at their centres on average; on a drawn map
(simulated worlds, imported plans) they end on the faces, half a cell nearer. Measured: 0.5 (the
faces) gave hospital tracking 0.014 m but Intel 0.071 m, 0.25 Intel 0.063 m, 0 hospital
0.018 m and Intel 0.053 m; maps in service are built from scans."""


@njit(cache=True, nogil=True)
def _bilinear_distance(distance, gx, gy, max_distance, inside):
    """Distance (m) and its gradient at grid-frame cell coordinates ``(gx, gy)`` (cells, the
    centre of cell (row, col) at ``(col, row)``), bilinear between the four nearest centres.

    Wall cells (distance 0) count as ``inside`` (m, negative: half a cell behind the face), so
    that the interpolated distance is 0 on the wall's face, where beams end, and not half a cell
    behind it."""
    height, width = distance.shape
    c0, r0 = int(math.floor(gx)), int(math.floor(gy))
    if c0 < 0 or r0 < 0 or c0 + 1 >= width or r0 + 1 >= height:
        return max_distance, 0.0, 0.0
    fx, fy = gx - c0, gy - r0
    d00, d01 = distance[r0, c0], distance[r0, c0 + 1]
    d10, d11 = distance[r0 + 1, c0], distance[r0 + 1, c0 + 1]
    d00 = d00 if d00 > 0.0 else inside
    d01 = d01 if d01 > 0.0 else inside
    d10 = d10 if d10 > 0.0 else inside
    d11 = d11 if d11 > 0.0 else inside
    value = (d00 * (1 - fx) + d01 * fx) * (1 - fy) + (d10 * (1 - fx) + d11 * fx) * fy
    dgx = (d01 - d00) * (1 - fy) + (d11 - d10) * fy
    dgy = (d10 - d00) * (1 - fx) + (d11 - d01) * fx
    return value, dgx, dgy


@njit(cache=True, nogil=True)
def refine_pose(pose, points, distance, resolution, max_distance, truncation, iterations, out):
    """Gauss-Newton fit of base-frame end points (M, 2) to the distance field from ``pose`` (3,).

    Minimizes ``sum d(T(pose) p_j)^2`` over the end points within ``truncation`` (m) of a wall,
    with the distance bilinear between cell centres (negative inside walls). ``out`` (3,) gets
    the fitted pose (grid frame); returns the number of end points used in the last iteration
    (0: ``out = pose``).

    Notes
    -----
    The distance-field scan matcher of Kohlbrecher et al. 2011 (Hector SLAM, eqs. 9-13), on the
    localizer's exact distance transform instead of a bilinear occupancy map.
    """
    out[0], out[1], out[2] = pose[0], pose[1], pose[2]
    inv_res = 1.0 / resolution
    used = 0
    for _ in range(iterations):
        c, s = math.cos(out[2]), math.sin(out[2])
        h = np.zeros((3, 3))
        g = np.zeros(3)
        used = 0
        for j in range(points.shape[0]):
            px, py = points[j, 0], points[j, 1]
            qx = out[0] + c * px - s * py
            qy = out[1] + s * px + c * py
            d, ddx, ddy = _bilinear_distance(distance, qx * inv_res - 0.5, qy * inv_res - 0.5,
                                             max_distance, -WALL_DEPTH * resolution)  # fmt: skip
            if d > truncation:
                continue
            ddx *= inv_res
            ddy *= inv_res
            jac = (ddx, ddy, ddx * (-s * px - c * py) + ddy * (c * px - s * py))
            for a in range(3):
                g[a] += jac[a] * d
                for b in range(3):
                    h[a, b] += jac[a] * jac[b]
            used += 1
        if used < 3:
            out[0], out[1], out[2] = pose[0], pose[1], pose[2]
            return 0
        for a in range(3):
            h[a, a] += 1e-6 + 1e-3 * h[a, a]  # Levenberg damping
        step = _solve3(h, g)
        out[0] -= step[0]
        out[1] -= step[1]
        out[2] -= step[2]
    return used


@njit(cache=True, nogil=True)
def _solve3(a, b):
    """``a^-1 b`` for a symmetric positive definite (3, 3) ``a`` (Cramer's rule)."""
    det = (a[0, 0] * (a[1, 1] * a[2, 2] - a[1, 2] * a[2, 1])
           - a[0, 1] * (a[1, 0] * a[2, 2] - a[1, 2] * a[2, 0])
           + a[0, 2] * (a[1, 0] * a[2, 1] - a[1, 1] * a[2, 0]))  # fmt: skip
    x = np.zeros(3)
    if abs(det) < 1e-300:
        return x
    for k in range(3):
        m = a.copy()
        for r in range(3):
            m[r, k] = b[r]
        x[k] = (m[0, 0] * (m[1, 1] * m[2, 2] - m[1, 2] * m[2, 1])
                - m[0, 1] * (m[1, 0] * m[2, 2] - m[1, 2] * m[2, 0])
                + m[0, 2] * (m[1, 0] * m[2, 1] - m[1, 1] * m[2, 0])) / det  # fmt: skip
    return x
