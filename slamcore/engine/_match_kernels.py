"""Numba kernels of the scan matcher (see :mod:`slamcore.engine.matcher`).

All kernels read one particle's map straight from the copy-on-write tiles of
:class:`slamcore.engine.tilemap.TiledMapSet` (``pool``, a particle's ``table``, the world cell
``base_x``/``base_y`` of table cell (0, 0), ``tile_shift``): no per-particle likelihood field or
distance transform is ever built. Poses are world poses of the laser (m, rad); ``points`` are
float64 (m, 2) beam end points in the laser frame.

Two map functions:

- The *occupancy surface* of pyramid level ``level``: blocks of 2^level x 2^level cells
  valued by their maximum log-odds ``l`` as ``tanh(l / 2)`` (0 for free or unknown, -> 1 for
  certain walls), bilinearly interpolated between block centres. It is continuous with a
  gradient, which Gauss-Newton needs (Kohlbrecher et al. 2011, Hector SLAM, eqs. 4-13). The
  block maxima come from the tiles' max-pyramid, so every level costs four lookups per point.
- The *likelihood field*: per end point the distance to the nearest occupied cell centre
  within ``window`` cells, scored ``exp(-d^2 / (2 sigma^2))`` (GMapping's endpoint model,
  Grisetti et al. 2007, section IV; Thrun et al., Probabilistic Robotics, 6.4). Snaps to cell
  centres (up to half a cell of bias), so it serves the hill climber, which GMapping built on
  it; the default likelihood for weighting is the surface one (``MODEL_SURFACE``).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit, prange

# Pyramid level k starts at _PYRAMID_START[k] * (T / 8)^2 of a slot's row (levels 1..3 hold
# (T/2)^2, (T/4)^2, (T/8)^2 entries: offsets 0, 16, 20 in units of (T/8)^2).
_PYRAMID_START = (0, 0, 16, 20)


@njit(cache=True, nogil=True, inline="always")
def log_odds_at(pool, table, base_x, base_y, tile_shift, ix, iy):
    """Log-odds of world cell (ix, iy) in one particle's tiles; 0 (unknown) outside them."""
    cx = ix - base_x
    cy = iy - base_y
    if cx < 0 or cy < 0:
        return 0.0
    tx = cx >> tile_shift
    ty = cy >> tile_shift
    if ty >= table.shape[0] or tx >= table.shape[1]:
        return 0.0
    slot = table[ty, tx]
    if slot < 0:
        return 0.0
    mask = (1 << tile_shift) - 1
    return pool[slot, cy & mask, cx & mask]


@njit(cache=True, nogil=True, inline="always")
def block_occupancy(pool, pyramid, table, base_x, base_y, tile_shift, bx, by, level):
    """Occupancy ``tanh(max(l, 0) / 2)`` of block (bx, by) of 2^level x 2^level cells.

    Level 0 reads the cell itself, levels 1..3 the tile's max-pyramid (one lookup each).
    """
    cx = (bx << level) - base_x
    cy = (by << level) - base_y
    if cx < 0 or cy < 0:
        return 0.0
    tx = cx >> tile_shift
    ty = cy >> tile_shift
    if ty >= table.shape[0] or tx >= table.shape[1]:
        return 0.0
    slot = table[ty, tx]
    if slot < 0:
        return 0.0
    mask = (1 << tile_shift) - 1
    lx = cx & mask
    ly = cy & mask
    if level == 0:
        value = pool[slot, ly, lx]
    else:
        shift = tile_shift - level
        value = pyramid[slot, (_PYRAMID_START[level] << (2 * tile_shift - 6))
                        + ((ly >> level) << shift) + (lx >> level)]  # fmt: skip
    return _occupancy(value)


@njit(cache=True, nogil=True, inline="always")
def _occupancy(log_odds):
    """``tanh(l / 2)`` for l > 0 (= 2 p - 1), 0 otherwise, by its [3/2] Pade approximant.

    Within 2.5 % of tanh, monotone, 1 from l = 6 on; libm's tanh costs five times more.
    """
    if log_odds <= 0.0:
        return 0.0
    x = 0.5 * log_odds
    if x >= 3.0:
        return 1.0
    x2 = x * x
    return x * (27.0 + x2) / (27.0 + 9.0 * x2)


@njit(cache=True, nogil=True, inline="always")
def _block_quad(pool, pyramid, table, base_x, base_y, tile_shift, i0, j0, level):
    """Occupancy of blocks (i0, j0), (i0 + 1, j0), (i0, j0 + 1), (i0 + 1, j0 + 1).

    One tile lookup when all four lie in the same tile (the common case), else four.
    """
    cx = (i0 << level) - base_x
    cy = (j0 << level) - base_y
    far = (2 << level) - 1  # last fine cell of the second block
    if (
        cx >= 0
        and cy >= 0
        and (cx >> tile_shift) == ((cx + far) >> tile_shift)
        and (cy >> tile_shift) == ((cy + far) >> tile_shift)
    ):
        tx = cx >> tile_shift
        ty = cy >> tile_shift
        if ty >= table.shape[0] or tx >= table.shape[1]:
            return 0.0, 0.0, 0.0, 0.0
        slot = table[ty, tx]
        if slot < 0:
            return 0.0, 0.0, 0.0, 0.0
        mask = (1 << tile_shift) - 1
        lx = cx & mask
        ly = cy & mask
        if level == 0:
            return (
                _occupancy(pool[slot, ly, lx]),
                _occupancy(pool[slot, ly, lx + 1]),
                _occupancy(pool[slot, ly + 1, lx]),
                _occupancy(pool[slot, ly + 1, lx + 1]),
            )
        shift = tile_shift - level
        row = (_PYRAMID_START[level] << (2 * tile_shift - 6)) + ((ly >> level) << shift)
        col = lx >> level
        below = row + (1 << shift)
        return (
            _occupancy(pyramid[slot, row + col]),
            _occupancy(pyramid[slot, row + col + 1]),
            _occupancy(pyramid[slot, below + col]),
            _occupancy(pyramid[slot, below + col + 1]),
        )
    return (
        block_occupancy(pool, pyramid, table, base_x, base_y, tile_shift, i0, j0, level),
        block_occupancy(pool, pyramid, table, base_x, base_y, tile_shift, i0 + 1, j0, level),
        block_occupancy(pool, pyramid, table, base_x, base_y, tile_shift, i0, j0 + 1, level),
        block_occupancy(pool, pyramid, table, base_x, base_y, tile_shift, i0 + 1, j0 + 1, level),
    )


@njit(cache=True, nogil=True, inline="always")
def occupancy_surface(pool, pyramid, table, base_x, base_y, tile_shift, resolution, level, wx,
                      wy):  # fmt: skip
    """Bilinear occupancy at world point (wx, wy) on pyramid ``level``, with gradient.

    Returns ``(value, d value / dx, d value / dy)``; the gradient is per metre.
    """
    size = (1 << level) * resolution
    u = wx / size - 0.5
    v = wy / size - 0.5
    i0 = int(math.floor(u))
    j0 = int(math.floor(v))
    fu = u - i0
    fv = v - j0
    m00, m10, m01, m11 = _block_quad(
        pool, pyramid, table, base_x, base_y, tile_shift, i0, j0, level
    )
    value = (1.0 - fv) * ((1.0 - fu) * m00 + fu * m10) + fv * ((1.0 - fu) * m01 + fu * m11)
    grad_x = ((1.0 - fv) * (m10 - m00) + fv * (m11 - m01)) / size
    grad_y = ((1.0 - fu) * (m01 - m00) + fu * (m11 - m10)) / size
    return value, grad_x, grad_y


# Endpoint likelihood models.
MODEL_SURFACE = 0  # d = (1 - M) * block size, M the occupancy surface: smooth, sub-cell
MODEL_FIELD = 1  # d = distance to the nearest occupied cell centre within the window

METHOD_GAUSS_NEWTON = 0
METHOD_HILL_CLIMB = 1
METHOD_CORRELATIVE = 2


@njit(cache=True, nogil=True)
def surface_system(pool, pyramid, table, base_x, base_y, tile_shift, resolution, level, pose,
                   points, hessian, gradient):  # fmt: skip
    """Gauss-Newton normal equations of ``sum (1 - M(S_i(pose)))^2`` at ``pose``.

    Fills ``hessian`` (3, 3) with ``sum a a^T`` and ``gradient`` (3,) with ``sum a (1 - M)``,
    ``a = grad M . dS/dpose``; returns the cost. Hector SLAM (Kohlbrecher 2011), eqs. 7-13.
    """
    c = math.cos(pose[2])
    s = math.sin(pose[2])
    # scalar accumulators stay in registers; array updates per point cost twice as much
    h00 = h01 = h02 = h11 = h12 = h22 = 0.0
    g0 = g1 = g2 = 0.0
    cost = 0.0
    for k in range(points.shape[0]):
        px = points[k, 0]
        py = points[k, 1]
        wx = pose[0] + c * px - s * py
        wy = pose[1] + s * px + c * py
        value, gx, gy = occupancy_surface(
            pool, pyramid, table, base_x, base_y, tile_shift, resolution, level, wx, wy
        )
        residual = 1.0 - value
        cost += residual * residual
        gt = gx * (-s * px - c * py) + gy * (c * px - s * py)
        g0 += gx * residual
        g1 += gy * residual
        g2 += gt * residual
        h00 += gx * gx
        h01 += gx * gy
        h02 += gx * gt
        h11 += gy * gy
        h12 += gy * gt
        h22 += gt * gt
    hessian[0, 0] = h00
    hessian[0, 1] = hessian[1, 0] = h01
    hessian[0, 2] = hessian[2, 0] = h02
    hessian[1, 1] = h11
    hessian[1, 2] = hessian[2, 1] = h12
    hessian[2, 2] = h22
    gradient[0] = g0
    gradient[1] = g1
    gradient[2] = g2
    return cost


@njit(cache=True, nogil=True)
def surface_cost(pool, pyramid, table, base_x, base_y, tile_shift, resolution, level, pose,
                 points):  # fmt: skip
    """``sum (1 - M(S_i(pose)))^2`` on pyramid ``level``."""
    c = math.cos(pose[2])
    s = math.sin(pose[2])
    cost = 0.0
    for k in range(points.shape[0]):
        wx = pose[0] + c * points[k, 0] - s * points[k, 1]
        wy = pose[1] + s * points[k, 0] + c * points[k, 1]
        value, _, _ = occupancy_surface(
            pool, pyramid, table, base_x, base_y, tile_shift, resolution, level, wx, wy
        )
        cost += (1.0 - value) * (1.0 - value)
    return cost


@njit(cache=True, nogil=True)
def solve3(matrix, rhs, out):
    """Solve the 3x3 system ``matrix @ out = rhs`` by Cramer's rule; False if singular."""
    a, b, c = matrix[0, 0], matrix[0, 1], matrix[0, 2]
    d, e, f = matrix[1, 0], matrix[1, 1], matrix[1, 2]
    g, h, i = matrix[2, 0], matrix[2, 1], matrix[2, 2]
    det = a * (e * i - f * h) - b * (d * i - f * g) + c * (d * h - e * g)
    scale = abs(a) + abs(e) + abs(i)
    if scale == 0.0 or abs(det) <= 1e-12 * scale * scale * scale:
        return False
    r0, r1, r2 = rhs[0], rhs[1], rhs[2]
    out[0] = (r0 * (e * i - f * h) - b * (r1 * i - f * r2) + c * (r1 * h - e * r2)) / det
    out[1] = (a * (r1 * i - f * r2) - r0 * (d * i - f * g) + c * (d * r2 - r1 * g)) / det
    out[2] = (a * (e * r2 - r1 * h) - b * (d * r2 - r1 * g) + r0 * (d * h - e * g)) / det
    return True


@njit(cache=True, nogil=True)
def _add_prior(cost, hessian, gradient, pose, pose0, weight_xy, weight_theta):
    """Add ``weight_xy |t - t0|^2 + weight_theta (theta - theta0)^2`` to a Gauss-Newton system."""
    dx = pose[0] - pose0[0]
    dy = pose[1] - pose0[1]
    dt = pose[2] - pose0[2]
    hessian[0, 0] += weight_xy
    hessian[1, 1] += weight_xy
    hessian[2, 2] += weight_theta
    gradient[0] -= weight_xy * dx
    gradient[1] -= weight_xy * dy
    gradient[2] -= weight_theta * dt
    return cost + weight_xy * (dx * dx + dy * dy) + weight_theta * dt * dt


@njit(cache=True, nogil=True)
def _weak_axis(hessian, gate, axis):
    """Weak translational axis of a data Hessian and how much of an axis prior it gets.

    Writes the unit eigenvector of the smaller eigenvalue of the (x, y) block to ``axis`` (2,)
    and returns a factor in [0, 1]: 1 when ``lambda_min / lambda_max`` is at most ``gate / 2``
    (the scan does not constrain that direction: a corridor's axis), falling linearly to 0 at
    ``gate`` and above (a constrained scan keeps its maximum likelihood match).
    """
    a = hessian[0, 0]
    b = hessian[0, 1]
    d = hessian[1, 1]
    half_trace = 0.5 * (a + d)
    root = math.sqrt(max(0.25 * (a - d) * (a - d) + b * b, 0.0))
    small = half_trace - root
    large = half_trace + root
    if abs(b) > 1e-12 * max(abs(a), abs(d), 1e-300):
        ax = small - d
        ay = b
    elif a <= d:
        ax = 1.0
        ay = 0.0
    else:
        ax = 0.0
        ay = 1.0
    norm = math.hypot(ax, ay)
    axis[0] = ax / norm
    axis[1] = ay / norm
    if large <= 0.0:
        return 1.0
    ratio = max(small, 0.0) / large
    return min(1.0, max(0.0, (gate - ratio) / (0.5 * gate)))


@njit(cache=True, nogil=True)
def _add_axis_prior(cost, hessian, gradient, pose, pose0, weight, axis):
    """Add ``weight (a . (t - t0))^2`` (a prior along the unit axis ``a`` only)."""
    along = axis[0] * (pose[0] - pose0[0]) + axis[1] * (pose[1] - pose0[1])
    hessian[0, 0] += weight * axis[0] * axis[0]
    hessian[0, 1] += weight * axis[0] * axis[1]
    hessian[1, 0] += weight * axis[0] * axis[1]
    hessian[1, 1] += weight * axis[1] * axis[1]
    gradient[0] -= weight * axis[0] * along
    gradient[1] -= weight * axis[1] * along
    return cost + weight * along * along


@njit(cache=True, nogil=True)
def _refine_level(pool, pyramid, table, base_x, base_y, tile_shift, resolution, level, pose,
                  pose0, points, max_iterations, prior_sigma_xy, prior_sigma_theta, axis_sigma,
                  axis_gate, remap_axis, hessian, work):  # fmt: skip
    """Levenberg-Marquardt on one pyramid level from ``pose`` (updated in place).

    Returns ``(cost, evaluations)``; ``hessian`` holds the data ``J^T J`` at the final pose.
    ``work`` is scratch, float64 (5, 3). With ``axis_sigma`` > 0 the level also gets a prior
    toward ``pose0`` along the weak axis of the data Hessian at the level's first pose
    (:func:`_weak_axis`, gated by ``axis_gate``), in the units of ``prior_sigma_xy``;
    ``axis_gate`` >= 1 applies it in both translation directions. A non-zero unit
    ``remap_axis`` (2,) takes no step along that translation direction (solution remapping).
    """
    block = 1 << level
    weight_xy = 0.0
    weight_theta = 0.0
    if prior_sigma_xy > 0.0 and prior_sigma_theta > 0.0:
        weight_xy = points.shape[0] / (prior_sigma_xy * block) ** 2
        weight_theta = points.shape[0] / (prior_sigma_theta * block) ** 2
    gradient = work[0]
    trial_gradient = work[1]
    step = work[2]
    candidate = work[3]
    trial_hessian = np.empty((3, 3))
    damped = np.empty((3, 3))
    cost = surface_system(pool, pyramid, table, base_x, base_y, tile_shift, resolution, level,
                          pose, points, hessian, gradient)  # fmt: skip
    # Solution remapping (Zhang, Kaess and Singh 2016): no step along ``remap_axis`` (2,) when
    # it is non-zero (the weak axis found by gauss_newton_match).
    remap = remap_axis[0] != 0.0 or remap_axis[1] != 0.0
    axis = np.zeros(2)
    weight_axis = 0.0
    if axis_sigma > 0.0 and axis_gate >= 1.0:  # no gate: the prior holds in every direction
        weight_xy += points.shape[0] / (axis_sigma * block) ** 2
    elif axis_sigma > 0.0:
        factor = _weak_axis(hessian, axis_gate, axis)
        weight_axis = factor * points.shape[0] / (axis_sigma * block) ** 2
    cost = _add_prior(cost, hessian, gradient, pose, pose0, weight_xy, weight_theta)
    if weight_axis > 0.0:
        cost = _add_axis_prior(cost, hessian, gradient, pose, pose0, weight_axis, axis)
    evaluations = 1
    damping = 1e-3
    rejections = 0
    for _ in range(max_iterations):
        damped[:, :] = hessian
        for i in range(3):
            damped[i, i] += damping * hessian[i, i] + 1e-9
        if not solve3(damped, gradient, step):
            break
        if remap:
            along = remap_axis[0] * step[0] + remap_axis[1] * step[1]
            step[0] -= along * remap_axis[0]
            step[1] -= along * remap_axis[1]
        # Converged: the step is far below the level's cell size.
        if (
            math.hypot(step[0], step[1]) < 0.002 * block * resolution
            and abs(step[2]) < 0.0002 * block
        ):
            break
        candidate[0] = pose[0] + step[0]
        candidate[1] = pose[1] + step[1]
        candidate[2] = pose[2] + step[2]
        trial_cost = surface_system(pool, pyramid, table, base_x, base_y, tile_shift,
                                    resolution, level, candidate, points, trial_hessian,
                                    trial_gradient)  # fmt: skip
        trial_cost = _add_prior(trial_cost, trial_hessian, trial_gradient, candidate, pose0,
                                weight_xy, weight_theta)  # fmt: skip
        if weight_axis > 0.0:
            trial_cost = _add_axis_prior(trial_cost, trial_hessian, trial_gradient, candidate,
                                         pose0, weight_axis, axis)  # fmt: skip
        evaluations += 1
        if trial_cost < cost:
            pose[:] = candidate
            cost = trial_cost
            hessian[:, :] = trial_hessian
            gradient[:] = trial_gradient
            damping = max(damping * 0.3, 1e-6)
        else:
            damping *= 10.0
            rejections += 1
            if rejections > 2:
                break
    hessian[0, 0] -= weight_xy + weight_axis * axis[0] * axis[0]
    hessian[0, 1] -= weight_axis * axis[0] * axis[1]
    hessian[1, 0] -= weight_axis * axis[0] * axis[1]
    hessian[1, 1] -= weight_xy + weight_axis * axis[1] * axis[1]
    hessian[2, 2] -= weight_theta
    return cost, evaluations


@njit(cache=True, nogil=True)
def gauss_newton_match(pool, pyramid, table, base_x, base_y, tile_shift, resolution, pose0,
                       points, levels, max_iterations, prior_sigma_xy, prior_sigma_theta,
                       axis_sigma, axis_gate, remap_ratio, out_pose, out_hessian):  # fmt: skip
    """Coarse-to-fine Levenberg-Marquardt on the occupancy surface, one pass per ``levels``.

    ``levels`` int64 (L,) pyramid levels, coarse first (e.g. [3, 2, 1, 0]). Writes the optimum
    to ``out_pose`` (3,) and the finest level's data ``sum a a^T`` there to ``out_hessian``
    (3, 3); returns the number of cost evaluations. A step is taken only when it lowers the
    cost of its level; a level ends when the step is below 0.2 % of its block size (0.0002 rad
    per block cell in heading), after ``max_iterations`` steps or after three rejected steps.

    The blurred coarse levels can pull a match out of the right basin in clutter; so when the
    finest level scores the start better than the coarse-to-fine result, the finest level is
    also refined from the start and the better of the two is kept. The result is never worse
    than the start on the finest level.

    A weak prior toward the start pose (std. devs. ``prior_sigma_xy`` m, ``prior_sigma_theta``
    rad per point and block cell; <= 0 disables it) keeps directions that the scan does not
    constrain (a corridor's axis) where odometry put them, as Cartographer's translation and
    rotation weights do. Its weight per point is ``(block sigma)^-2``, the same fraction of a
    sharp wall's ``(block res)^-2`` on every level. ``axis_sigma`` > 0 adds a second prior along
    the scan's weak axis only (see :func:`_refine_level`). ``remap_ratio`` > 0: where the
    finest level's Hessian at the start has ``lambda_min / lambda_max`` of its translation
    block at most that, no coarse level steps along its weak axis (the finest level may).
    """
    pose = pose0.copy()
    work = np.empty((5, 3))
    evaluations = 0
    cost = 0.0
    # The weak axis for solution remapping comes from the finest level at the start: there
    # only points within a cell of where a mapped wall ends feel its end, while a coarse level
    # would pull the scan back along a corridor towards the end of the mapped walls.
    remap_axis = np.zeros(2)
    if remap_ratio > 0.0:
        surface_system(pool, pyramid, table, base_x, base_y, tile_shift, resolution,
                       levels[-1], pose0, points, out_hessian, work[0])  # fmt: skip
        evaluations += 1
        if _weak_axis(out_hessian, 2.0 * remap_ratio, remap_axis) < 1.0:
            remap_axis[:] = 0.0
    # Only the coarse levels are held on the weak axis: they see a corridor's dotted far walls
    # as solid and pull the scan along it, while the finest level only settles within a cell.
    no_remap = np.zeros(2)
    for index in range(levels.shape[0]):
        coarse = index < levels.shape[0] - 1
        cost, used = _refine_level(pool, pyramid, table, base_x, base_y, tile_shift, resolution,
                                   levels[index], pose, pose0, points, max_iterations,
                                   prior_sigma_xy, prior_sigma_theta, axis_sigma, axis_gate,
                                   remap_axis if coarse else no_remap, out_hessian,
                                   work)  # fmt: skip
        evaluations += used
    finest = levels[-1]
    if levels.shape[0] > 1:
        start_cost = surface_cost(pool, pyramid, table, base_x, base_y, tile_shift, resolution,
                                  finest, pose0, points)  # fmt: skip
        evaluations += 1
        if start_cost < cost:
            other = pose0.copy()
            other_hessian = np.empty((3, 3))
            other_cost, used = _refine_level(pool, pyramid, table, base_x, base_y, tile_shift,
                                             resolution, finest, other, pose0, points,
                                             max_iterations, prior_sigma_xy, prior_sigma_theta,
                                             axis_sigma, axis_gate, remap_axis, other_hessian,
                                             work)  # fmt: skip
            evaluations += used
            if other_cost < cost:
                pose[:] = other
                out_hessian[:, :] = other_hessian
    pose[2] = (pose[2] + math.pi) % (2.0 * math.pi) - math.pi
    out_pose[:] = pose
    return evaluations


@njit(cache=True, nogil=True)
def correlative_search(pool, pyramid, table, base_x, base_y, tile_shift, resolution, pose0,
                       points, level, linear_window, angular_window, linear_step, angular_step,
                       out_pose):  # fmt: skip
    """Exhaustive search of the pose grid around ``pose0`` on the occupancy surface of
    ``level``: translations within +-``linear_window`` (m) every ``linear_step``, headings
    within +-``angular_window`` (rad) every ``angular_step``. Writes the pose of least cost
    ``sum (1 - M)^2`` to ``out_pose``; returns the number of poses scored.

    The real-time correlative matcher of Olson (2009), section III, without its lookup-table
    rasterization: the max-pyramid level plays the part of the blurred cost map. Points are
    rotated once per heading, so a pose costs one bilinear lookup per point.
    """
    n_lin = int(linear_window / linear_step + 1e-9)
    n_ang = int(angular_window / angular_step + 1e-9)
    rotated = np.empty_like(points)
    best = np.inf
    out_pose[:] = pose0
    scored = 0
    for ia in range(-n_ang, n_ang + 1):
        theta = pose0[2] + ia * angular_step
        c = math.cos(theta)
        s = math.sin(theta)
        for k in range(points.shape[0]):
            rotated[k, 0] = c * points[k, 0] - s * points[k, 1]
            rotated[k, 1] = s * points[k, 0] + c * points[k, 1]
        for ix in range(-n_lin, n_lin + 1):
            x = pose0[0] + ix * linear_step
            for iy in range(-n_lin, n_lin + 1):
                y = pose0[1] + iy * linear_step
                cost = 0.0
                for k in range(points.shape[0]):
                    value, _, _ = occupancy_surface(
                        pool, pyramid, table, base_x, base_y, tile_shift, resolution, level,
                        x + rotated[k, 0], y + rotated[k, 1],
                    )  # fmt: skip
                    cost += (1.0 - value) * (1.0 - value)
                    if cost >= best:
                        break
                scored += 1
                if cost < best:  # a partial sum at or above the best was cut short above
                    best = cost
                    out_pose[0] = x
                    out_pose[1] = y
                    out_pose[2] = theta
    return scored


@njit(cache=True, nogil=True)
def nearest_occupied_d2(pool, table, base_x, base_y, tile_shift, resolution, wx, wy, window,
                        occupied_log_odds):  # fmt: skip
    """Squared distance (m^2) from (wx, wy) to the nearest occupied cell centre within
    ``window`` cells (a (2 window + 1)^2 square around the point's cell); inf if none."""
    ix = int(math.floor(wx / resolution))
    iy = int(math.floor(wy / resolution))
    best = np.inf
    for dy in range(-window, window + 1):
        for dx in range(-window, window + 1):
            value = log_odds_at(pool, table, base_x, base_y, tile_shift, ix + dx, iy + dy)
            if value > occupied_log_odds:
                ex = (ix + dx + 0.5) * resolution - wx
                ey = (iy + dy + 0.5) * resolution - wy
                d2 = ex * ex + ey * ey
                if d2 < best:
                    best = d2
    return best


@njit(cache=True, nogil=True)
def endpoint_terms(pool, pyramid, table, base_x, base_y, tile_shift, resolution, pose, points,
                   model, level, window, occupied_log_odds, sigma, max_distance):  # fmt: skip
    """Endpoint-model terms of a pose: ``(sum of per-point scores, sum log-likelihood)``.

    ``MODEL_SURFACE``: per point score ``M`` (occupancy surface of ``level`` at the end point)
    and distance ``d = (1 - M) 2^level resolution``. ``MODEL_FIELD``: ``d`` the distance to the
    nearest occupied cell centre within ``window`` and score ``exp(-d^2 / (2 sigma^2))``.
    Both cap ``d`` at ``max_distance`` (m) and add ``-d^2 / (2 sigma^2)`` to the log-likelihood.
    """
    c = math.cos(pose[2])
    s = math.sin(pose[2])
    inv_two_var = 0.5 / (sigma * sigma)
    cap = max_distance * max_distance
    block_size = (1 << level) * resolution
    score = 0.0
    log_likelihood = 0.0
    for k in range(points.shape[0]):
        wx = pose[0] + c * points[k, 0] - s * points[k, 1]
        wy = pose[1] + s * points[k, 0] + c * points[k, 1]
        if model == MODEL_SURFACE:
            value, _, _ = occupancy_surface(pool, pyramid, table, base_x, base_y, tile_shift,
                                            resolution, level, wx, wy)  # fmt: skip
            d = (1.0 - value) * block_size
            d2 = min(d * d, cap)
            score += value
        else:
            d2 = nearest_occupied_d2(pool, table, base_x, base_y, tile_shift, resolution, wx, wy,
                                     window, occupied_log_odds)  # fmt: skip
            d2 = min(d2, cap)
            score += math.exp(-d2 * inv_two_var)
        log_likelihood -= d2 * inv_two_var
    return score, log_likelihood


@njit(cache=True, nogil=True)
def overlap_score(pool, pyramid, table, base_x, base_y, tile_shift, resolution, pose, points):
    """``(sum of M, number of points)`` over the end points that land on mapped ground.

    A point counts when its cell has been observed (log-odds != 0) or the occupancy surface
    there is positive; points in unknown space (new territory) say nothing about the match.
    ``M`` is the finest occupancy surface, so the mean is in [0, 1].
    """
    c = math.cos(pose[2])
    s = math.sin(pose[2])
    total = 0.0
    known = 0
    for k in range(points.shape[0]):
        wx = pose[0] + c * points[k, 0] - s * points[k, 1]
        wy = pose[1] + s * points[k, 0] + c * points[k, 1]
        value, _, _ = occupancy_surface(pool, pyramid, table, base_x, base_y, tile_shift,
                                        resolution, 0, wx, wy)  # fmt: skip
        if value > 0.0:
            total += value
            known += 1
        else:
            cell = log_odds_at(pool, table, base_x, base_y, tile_shift,
                               int(math.floor(wx / resolution)),
                               int(math.floor(wy / resolution)))  # fmt: skip
            if cell != 0.0:
                known += 1
    return total, known


@njit(cache=True, nogil=True)
def log_likelihoods(pool, pyramid, table, base_x, base_y, tile_shift, resolution, poses, points,
                    model, level, window, occupied_log_odds, sigma, max_distance):  # fmt: skip
    """Float64 (K,) endpoint log-likelihood of each of ``poses`` (K, 3) against one map."""
    out = np.empty(poses.shape[0])
    for k in range(poses.shape[0]):
        _, out[k] = endpoint_terms(pool, pyramid, table, base_x, base_y, tile_shift, resolution,
                                   poses[k], points, model, level, window, occupied_log_odds,
                                   sigma, max_distance)  # fmt: skip
    return out


@njit(cache=True, nogil=True)
def log_likelihoods_all(pool, pyramid, tables, particles, base_x, base_y, tile_shift, resolution,
                        poses, points, model, level, window, occupied_log_odds, sigma,
                        max_distance):  # fmt: skip
    """Float64 (N, K) log-likelihood of ``poses[i, k]`` against the map of ``particles[i]``."""
    out = np.empty((poses.shape[0], poses.shape[1]))
    for i in range(poses.shape[0]):
        table = tables[particles[i]]
        for k in range(poses.shape[1]):
            _, out[i, k] = endpoint_terms(pool, pyramid, table, base_x, base_y, tile_shift,
                                          resolution, poses[i, k], points, model, level, window,
                                          occupied_log_odds, sigma, max_distance)  # fmt: skip
    return out


@njit(cache=True, nogil=True)
def hill_climb_match(pool, pyramid, table, base_x, base_y, tile_shift, resolution, pose0, points,
                     window, occupied_log_odds, sigma, max_distance, linear_step, angular_step,
                     refinements, max_iterations, out_pose):  # fmt: skip
    """GMapping's scan matcher: greedy moves of +-x, +-y, +-theta on the likelihood-field
    score, halving the step when no move improves, ``refinements`` times.

    Grisetti et al. 2007 (section IV) and ``ScanMatcher::optimize`` of OpenSLAM GMapping.
    Returns the number of iterations; writes the optimum to ``out_pose``.
    """
    pose = pose0.copy()
    candidate = np.empty(3)
    best_move = np.empty(3)
    best, _ = endpoint_terms(pool, pyramid, table, base_x, base_y, tile_shift, resolution, pose,
                             points, MODEL_FIELD, 0, window, occupied_log_odds, sigma,
                             max_distance)  # fmt: skip
    linear = linear_step
    angular = angular_step
    refinement = 0
    iterations = 0
    while refinement < refinements and iterations < max_iterations:
        iterations += 1
        move_score = -1.0
        for move in range(6):
            candidate[:] = pose
            axis = move // 2
            sign = 1.0 if move % 2 == 0 else -1.0
            candidate[axis] += sign * (angular if axis == 2 else linear)
            score, _ = endpoint_terms(pool, pyramid, table, base_x, base_y, tile_shift,
                                      resolution, candidate, points, MODEL_FIELD, 0, window,
                                      occupied_log_odds, sigma, max_distance)  # fmt: skip
            if score > move_score:
                move_score = score
                best_move[:] = candidate
        if move_score > best:
            best = move_score
            pose[:] = best_move
        else:
            refinement += 1
            linear *= 0.5
            angular *= 0.5
    pose[2] = (pose[2] + math.pi) % (2.0 * math.pi) - math.pi
    out_pose[:] = pose
    return iterations


@njit(cache=True, nogil=True)
def match_one(pool, pyramid, table, base_x, base_y, tile_shift, resolution, pose0, match_points,
              score_points, method, levels, max_iterations, prior_sigma_xy, prior_sigma_theta,
              axis_sigma, axis_gate, remap_ratio, model, window, occupied_log_odds, sigma,
              max_distance, linear_step, angular_step, refinements, out_pose,
              out_hessian):  # fmt: skip
    """Match one pose against one map; returns ``(iterations, score, known points)``.

    ``method`` ``METHOD_GAUSS_NEWTON``, ``METHOD_HILL_CLIMB`` or ``METHOD_CORRELATIVE``.
    ``linear_step``/``angular_step`` are the hill climber's first steps, or the correlative
    search's half windows (m, rad). The score is the mean
    occupancy at the end points of ``score_points`` that land on mapped ground
    (:func:`overlap_score`), in [0, 1].
    """
    if method == METHOD_GAUSS_NEWTON:
        iterations = gauss_newton_match(
            pool, pyramid, table, base_x, base_y, tile_shift, resolution, pose0, match_points,
            levels, max_iterations, prior_sigma_xy, prior_sigma_theta, axis_sigma, axis_gate,
            remap_ratio, out_pose, out_hessian,
        )  # fmt: skip
    elif method == METHOD_CORRELATIVE:
        # search on level 2 (blocks of 4 cells) with a subset of the points, then refine
        start = np.empty(3)
        stride = max(1, match_points.shape[0] // 60)
        iterations = correlative_search(
            pool, pyramid, table, base_x, base_y, tile_shift, resolution, pose0,
            np.ascontiguousarray(match_points[::stride]), min(2, levels[0]), linear_step,
            angular_step, 0.05 * resolution / 0.05, math.radians(1.0), start,
        )  # fmt: skip
        iterations += gauss_newton_match(
            pool, pyramid, table, base_x, base_y, tile_shift, resolution, start, match_points,
            levels[levels <= 1], max_iterations, prior_sigma_xy, prior_sigma_theta, axis_sigma,
            axis_gate, remap_ratio, out_pose, out_hessian,
        )  # fmt: skip
    else:
        iterations = hill_climb_match(
            pool, pyramid, table, base_x, base_y, tile_shift, resolution, pose0, match_points,
            window, occupied_log_odds, sigma, max_distance, linear_step, angular_step,
            refinements, max_iterations, out_pose,
        )  # fmt: skip
        gradient = np.empty(3)
        surface_system(pool, pyramid, table, base_x, base_y, tile_shift, resolution, 0,
                       out_pose, match_points, out_hessian, gradient)  # fmt: skip
    total, known = overlap_score(pool, pyramid, table, base_x, base_y, tile_shift, resolution,
                                 out_pose, score_points)  # fmt: skip
    return iterations, total / max(known, 1), known


@njit(cache=True, nogil=True)
def match_particles(pool, pyramid, tables, particles, base_x, base_y, tile_shift, resolution,
                    poses0, match_points, score_points, method, levels, max_iterations,
                    prior_sigma_xy, prior_sigma_theta, axis_sigma, axis_gate, remap_ratio, model,
                    window, occupied_log_odds, sigma, max_distance, linear_step, angular_step,
                    refinements, out_poses, out_hessians, out_scores, out_iterations,
                    out_known):  # fmt: skip
    """:func:`match_one` of ``poses0[i]`` against the map of ``particles[i]`` for every i."""
    for i in range(particles.shape[0]):
        out_iterations[i], out_scores[i], out_known[i] = match_one(
            pool, pyramid, tables[particles[i]], base_x, base_y, tile_shift, resolution,
            poses0[i], match_points, score_points, method, levels, max_iterations,
            prior_sigma_xy, prior_sigma_theta, axis_sigma, axis_gate, remap_ratio, model,
            window, occupied_log_odds, sigma, max_distance, linear_step, angular_step, refinements,
            out_poses[i], out_hessians[i],
        )  # fmt: skip


@njit(cache=True, nogil=True, parallel=True)
def match_particles_parallel(pool, pyramid, tables, particles, base_x, base_y, tile_shift,
                             resolution, poses0, match_points, score_points, method, levels,
                             max_iterations, prior_sigma_xy, prior_sigma_theta, axis_sigma,
                             axis_gate, remap_ratio, model, window, occupied_log_odds, sigma,
                             max_distance, linear_step, angular_step, refinements, out_poses,
                             out_hessians,
                             out_scores, out_iterations, out_known):  # fmt: skip
    """:func:`match_particles` with a prange over particles (each writes its own slot)."""
    for i in prange(particles.shape[0]):
        out_iterations[i], out_scores[i], out_known[i] = match_one(
            pool, pyramid, tables[particles[i]], base_x, base_y, tile_shift, resolution,
            poses0[i], match_points, score_points, method, levels, max_iterations,
            prior_sigma_xy, prior_sigma_theta, axis_sigma, axis_gate, remap_ratio, model,
            window, occupied_log_odds, sigma, max_distance, linear_step, angular_step, refinements,
            out_poses[i], out_hessians[i],
        )  # fmt: skip
