"""Numba kernels of the loop-closure back end (see :mod:`slamcore.graph`).

Pure functions of contiguous arrays; the wrappers in ``pose_graph.py``, ``submap.py`` and
``correlative.py`` validate their inputs once. Poses are ``(x, y, theta)`` in m and rad.

- :func:`edge_normal_blocks`: SE(2) edge errors, analytic Jacobians and the 3x3 blocks each edge
  adds to the Gauss-Newton normal equations (Grisetti et al. 2010, "A tutorial on graph-based
  SLAM", eqs. 30-33).
- :func:`branch_and_bound`: the depth-first branch-and-bound scan matcher over a
  max-precomputation stack (Hess et al. 2016, "Real-time loop closure in 2D LIDAR SLAM",
  section V, algorithm 3).
- :func:`distance_residuals`: point-to-wall distances and their gradients with respect to the
  pose, read bilinearly from a distance grid, for the Gauss-Newton refinement of a match.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit


@njit(cache=True, nogil=True)
def edge_normal_blocks(poses, edge_from, edge_to, measurements, information, weights):
    """Errors, chi2 and normal-equation blocks of SE(2) relative-pose edges.

    Parameters
    ----------
    poses : float64 (n, 3), node poses in the world frame (m, rad).
    edge_from, edge_to : int64 (e,), node indices i and j of each edge.
    measurements : float64 (e, 3), measured pose of j in i's frame, ``z_ij``.
    information : float64 (e, 3, 3), information matrix of each measurement (1/m^2, 1/rad^2).
    weights : float64 (e,), robust weight scaling each edge's information.

    Returns
    -------
    errors : float64 (e, 3), ``e_ij = [R_z^T (R_i^T (t_j - t_i) - t_z); th_j - th_i - th_z]``
        with the angle wrapped to [-pi, pi).
    chi2 : float64 (e,), unweighted squared Mahalanobis errors ``e^T Omega e``.
    hessian_blocks : float64 (e, 4, 3, 3), weighted ``A^T W A, A^T W B, B^T W A, B^T W B``.
    gradient_blocks : float64 (e, 2, 3), weighted ``A^T W e`` and ``B^T W e``.

    Notes
    -----
    ``A = de/dx_i`` and ``B = de/dx_j`` (Grisetti et al. 2010, eq. 32); ``W = w * Omega``.
    """
    n_edges = edge_from.shape[0]
    errors = np.empty((n_edges, 3))
    chi2 = np.empty(n_edges)
    hessian_blocks = np.empty((n_edges, 4, 3, 3))
    gradient_blocks = np.empty((n_edges, 2, 3))
    jac_a = np.zeros((3, 3))
    jac_b = np.zeros((3, 3))
    weighted = np.empty((3, 3))
    for k in range(n_edges):
        i = edge_from[k]
        j = edge_to[k]
        ci, si = math.cos(poses[i, 2]), math.sin(poses[i, 2])
        cz, sz = math.cos(measurements[k, 2]), math.sin(measurements[k, 2])
        dx = poses[j, 0] - poses[i, 0]
        dy = poses[j, 1] - poses[i, 1]
        # R_i^T (t_j - t_i) and its derivative with respect to theta_i
        lx = ci * dx + si * dy
        ly = -si * dx + ci * dy
        dlx = -si * dx + ci * dy
        dly = -ci * dx - si * dy
        ex = lx - measurements[k, 0]
        ey = ly - measurements[k, 1]
        dth = poses[j, 2] - poses[i, 2] - measurements[k, 2]
        errors[k, 0] = cz * ex + sz * ey
        errors[k, 1] = -sz * ex + cz * ey
        errors[k, 2] = (dth + math.pi) % (2.0 * math.pi) - math.pi
        # A = [[-Rz^T Ri^T, Rz^T dRi^T/dth (tj - ti)], [0, 0, -1]], B = [[Rz^T Ri^T, 0], [0, 0, 1]]
        r00 = cz * ci - sz * si  # (R_z^T R_i^T) = R(-(th_i + th_z))
        r01 = cz * si + sz * ci
        r10 = -sz * ci - cz * si
        r11 = -sz * si + cz * ci
        jac_a[0, 0] = -r00
        jac_a[0, 1] = -r01
        jac_a[1, 0] = -r10
        jac_a[1, 1] = -r11
        jac_a[0, 2] = cz * dlx + sz * dly
        jac_a[1, 2] = -sz * dlx + cz * dly
        jac_a[2, 2] = -1.0
        jac_b[0, 0] = r00
        jac_b[0, 1] = r01
        jac_b[1, 0] = r10
        jac_b[1, 1] = r11
        jac_b[2, 2] = 1.0
        e = errors[k]
        omega = information[k]
        value = 0.0
        for r in range(3):
            for c in range(3):
                value += e[r] * omega[r, c] * e[c]
                weighted[r, c] = weights[k] * omega[r, c]
        chi2[k] = value
        wa = weighted @ jac_a
        wb = weighted @ jac_b
        hessian_blocks[k, 0] = jac_a.T @ wa
        hessian_blocks[k, 1] = jac_a.T @ wb
        hessian_blocks[k, 2] = jac_b.T @ wa
        hessian_blocks[k, 3] = jac_b.T @ wb
        we = weighted @ e
        gradient_blocks[k, 0] = jac_a.T @ we
        gradient_blocks[k, 1] = jac_b.T @ we
    return errors, chi2, hessian_blocks, gradient_blocks


@njit(cache=True, nogil=True, inline="always")
def _stack_score(stack, known, level, cells_x, cells_y, angle, offset_x, offset_y, min_known):
    """Score of one candidate: likelihood summed over the points, over the known points.

    At level 0 this is the mean likelihood of the points that fall in observed cells (0 when
    fewer than ``min_known`` do). At a coarser level the likelihood is a block maximum and the
    known count a block minimum, so the ratio bounds every leaf below (Hess et al. 2016, eq. 14,
    with the unknown-aware normalization).
    """
    height = stack.shape[1]
    width = stack.shape[2]
    n_points = cells_x.shape[1]
    total = 0
    n_known = 0
    for k in range(n_points):
        cx = cells_x[angle, k] + offset_x
        cy = cells_y[angle, k] + offset_y
        if 0 <= cx < width and 0 <= cy < height:
            total += stack[level, cy, cx]
            n_known += known[level, cy, cx]
    if level == 0 and n_known < min_known:
        return 0.0
    return min(1.0, total / (255.0 * max(n_known, min_known, 1)))


@njit(cache=True, nogil=True)
def branch_and_bound(
    stack, known, cells_x, cells_y, n_offsets_x, n_offsets_y, min_score, min_known, exclusion
):
    """Best (angle, offset) of a scan over a max-precomputation stack, by branch and bound.

    Parameters
    ----------
    stack : uint8 (levels, height, width); ``stack[h, y, x]`` is the maximum of the fine
        likelihood (level 0, 255 = 1, 0 in unobserved cells) over cells
        ``[y, y + 2^h) x [x, x + 2^h)``.
    known : uint8 (levels, height, width), 1 where the whole block was observed (block minimum
        of the observed mask).
    cells_x, cells_y : int64 (angles, m), stack cell of each rotated point at offset (0, 0).
    n_offsets_x, n_offsets_y : number of translation offsets (cells) searched along x and y;
        offset ``o`` moves every point by ``o`` cells.
    min_score : only solutions scoring above this are returned (Hess et al.: score threshold).
    min_known : a pose needs at least this many points in observed cells to score.
    exclusion : int64 (3,), ``(offset_x, offset_y, radius)``: leaves whose offset lies within
        ``radius`` cells (Chebyshev) of that offset are skipped; ``radius < 0`` disables it.
        Used to find the best *distinct* second peak.

    Returns
    -------
    float64 (4,): ``(angle index, offset x, offset y, score)``; angle index -1 when nothing
    scored above ``min_score``.

    Notes
    -----
    Hess et al. 2016, section V, algorithm 3: candidates at the coarsest level for every angle,
    sorted by their upper bound; depth-first, children in descending bound order; a node whose
    bound does not beat the best score so far is pruned. The score is normalized by the points
    in observed cells, so that pushing points off the submap is not rewarded.
    """
    levels = stack.shape[0]
    n_angles = cells_x.shape[0]
    top = levels - 1
    step = 1 << top
    n_top_x = (n_offsets_x + step - 1) // step
    n_top_y = (n_offsets_y + step - 1) // step
    n_top = n_angles * n_top_x * n_top_y
    top_scores = np.empty(n_top)
    top_keys = np.empty((n_top, 3), dtype=np.int64)
    k = 0
    for a in range(n_angles):
        for tx in range(n_top_x):
            for ty in range(n_top_y):
                top_keys[k, 0] = a
                top_keys[k, 1] = tx * step
                top_keys[k, 2] = ty * step
                top_scores[k] = _stack_score(
                    stack, known, top, cells_x, cells_y, a, tx * step, ty * step, min_known
                )
                k += 1
    order = np.argsort(top_scores)  # ascending: the best ends on top of the stack
    capacity = n_top + 4 * levels + 4
    st_level = np.empty(capacity, dtype=np.int64)
    st_key = np.empty((capacity, 3), dtype=np.int64)
    st_score = np.empty(capacity)
    sp = 0
    for idx in order:
        if top_scores[idx] > min_score:
            st_level[sp] = top
            st_key[sp] = top_keys[idx]
            st_score[sp] = top_scores[idx]
            sp += 1
    best = np.array([-1.0, 0.0, 0.0, min_score])
    ex_x, ex_y, ex_r = exclusion[0], exclusion[1], exclusion[2]
    child_key = np.empty((4, 3), dtype=np.int64)
    child_score = np.empty(4)
    while sp > 0:
        sp -= 1
        level = st_level[sp]
        a, ox, oy = st_key[sp, 0], st_key[sp, 1], st_key[sp, 2]
        if st_score[sp] <= best[3]:
            continue
        if level == 0:
            if ex_r >= 0 and abs(ox - ex_x) <= ex_r and abs(oy - ex_y) <= ex_r:
                continue
            best[0], best[1], best[2], best[3] = a, ox, oy, st_score[sp]
            continue
        child_level = level - 1
        half = 1 << child_level
        n_children = 0
        for cx in (ox, ox + half):
            for cy in (oy, oy + half):
                if cx >= n_offsets_x or cy >= n_offsets_y:
                    continue
                if (
                    ex_r >= 0
                    and cx >= ex_x - ex_r
                    and cx + half - 1 <= ex_x + ex_r
                    and cy >= ex_y - ex_r
                    and cy + half - 1 <= ex_y + ex_r
                ):
                    continue  # every leaf below is excluded
                score = _stack_score(
                    stack, known, child_level, cells_x, cells_y, a, cx, cy, min_known
                )
                if score > best[3]:
                    child_key[n_children, 0] = a
                    child_key[n_children, 1] = cx
                    child_key[n_children, 2] = cy
                    child_score[n_children] = score
                    n_children += 1
        # push in ascending order so the best child is explored first
        for _ in range(n_children):
            low = 0
            for c in range(1, n_children):
                if child_score[c] < child_score[low]:
                    low = c
            st_level[sp] = child_level
            st_key[sp] = child_key[low]
            st_score[sp] = child_score[low]
            sp += 1
            child_score[low] = np.inf
    return best


@njit(cache=True, nogil=True)
def distance_residuals(distance, origin_x, origin_y, resolution, points, pose):
    """Distance to the nearest wall of each transformed point, and its pose Jacobian.

    Parameters
    ----------
    distance : float32 (height, width), distance (m) from each cell centre to the nearest
        occupied cell; row 0 is the lowest y.
    origin_x, origin_y : world position (m) of the lower-left corner of cell (0, 0).
    resolution : cell size (m).
    points : float64 (m, 2), points in the pose's frame (m).
    pose : float64 (3,), pose of the points' frame in the grid's frame.

    Returns
    -------
    residuals : float64 (m,), bilinearly interpolated distance (m); NaN outside the grid.
    jacobian : float64 (m, 3), d residual / d (x, y, theta).
    """
    n_points = points.shape[0]
    height, width = distance.shape
    residuals = np.empty(n_points)
    jacobian = np.zeros((n_points, 3))
    c, s = math.cos(pose[2]), math.sin(pose[2])
    for k in range(n_points):
        px, py = points[k, 0], points[k, 1]
        wx = pose[0] + c * px - s * py
        wy = pose[1] + s * px + c * py
        gx = (wx - origin_x) / resolution - 0.5  # continuous cell coordinate of centres
        gy = (wy - origin_y) / resolution - 0.5
        x0 = int(math.floor(gx))
        y0 = int(math.floor(gy))
        if x0 < 0 or y0 < 0 or x0 + 1 >= width or y0 + 1 >= height:
            residuals[k] = np.nan
            continue
        fx = gx - x0
        fy = gy - y0
        d00 = distance[y0, x0]
        d10 = distance[y0, x0 + 1]
        d01 = distance[y0 + 1, x0]
        d11 = distance[y0 + 1, x0 + 1]
        residuals[k] = (d00 * (1 - fx) + d10 * fx) * (1 - fy) + (d01 * (1 - fx) + d11 * fx) * fy
        grad_x = ((d10 - d00) * (1 - fy) + (d11 - d01) * fy) / resolution
        grad_y = ((d01 - d00) * (1 - fx) + (d11 - d10) * fx) / resolution
        jacobian[k, 0] = grad_x
        jacobian[k, 1] = grad_y
        jacobian[k, 2] = grad_x * (-s * px - c * py) + grad_y * (c * px - s * py)
    return residuals, jacobian


@njit(cache=True, nogil=True)
def trace_rays(observed, starts, ends, samples_per_cell):
    """Mark the cells that segments pass through, sampled ``samples_per_cell`` times per cell.

    Parameters
    ----------
    observed : uint8 (height, width), set to 1 along each segment (in place).
    starts, ends : float64 (m, 2), segment ends in continuous cell coordinates ``(col, row)``
        (cell ``(c, r)`` spans ``[c, c + 1) x [r, r + 1)``).
    samples_per_cell : samples per cell length along each segment (>= 1).
    """
    height, width = observed.shape
    for k in range(starts.shape[0]):
        dx = ends[k, 0] - starts[k, 0]
        dy = ends[k, 1] - starts[k, 1]
        n_samples = int(math.ceil(math.hypot(dx, dy) * samples_per_cell)) + 1
        for i in range(n_samples):
            t = i / max(n_samples - 1, 1)
            col = int(math.floor(starts[k, 0] + t * dx))
            row = int(math.floor(starts[k, 1] + t * dy))
            if 0 <= col < width and 0 <= row < height:
                observed[row, col] = 1


@njit(cache=True, nogil=True)
def see_through(distance, origin_x, origin_y, resolution, points, pose, margin, wall_steps):
    """Which beams pass through a wall of the grid before reaching their end point.

    Parameters
    ----------
    distance : uint8 (height, width), distance to the nearest hit in grid steps; a cell is a
        wall when its value is at most ``wall_steps``.
    origin_x, origin_y, resolution : the grid's lower-left corner (m) and cell size (m).
    points : float64 (m, 2), beam end points in the pose's frame (m); beams start at its origin.
    pose : float64 (3,), the frame's pose in the grid.
    margin : the last ``margin`` metres before each end point are not checked (m).
    wall_steps : the largest distance value that counts as a wall.

    Returns
    -------
    bool (m,): True where the beam, more than ``margin`` before its end, passes a wall cell and
    then a cell clear of walls (more than ``4 wall_steps`` from a hit, two cells with the
    default steps): the scan sees through what the grid says is solid (a free-space
    contradiction). A beam that grazes a wall near its end, as the far beams of a corridor
    do, runs along the wall without coming out clear of it, and is not counted.
    """
    n_points = points.shape[0]
    height, width = distance.shape
    out = np.zeros(n_points, dtype=np.bool_)
    c, s = math.cos(pose[2]), math.sin(pose[2])
    start_x = (pose[0] - origin_x) / resolution
    start_y = (pose[1] - origin_y) / resolution
    for k in range(n_points):
        px, py = points[k, 0], points[k, 1]
        length = math.hypot(px, py) - margin
        if length <= 0.0:
            continue
        end_x = (pose[0] + c * px - s * py - origin_x) / resolution
        end_y = (pose[1] + s * px + c * py - origin_y) / resolution
        scale = length / (length + margin)
        dx = (end_x - start_x) * scale
        dy = (end_y - start_y) * scale
        n_samples = int(math.ceil(math.hypot(dx, dy) * 2.0)) + 1
        in_wall = False
        for i in range(n_samples):
            t = i / max(n_samples - 1, 1)
            col = int(math.floor(start_x + t * dx))
            row = int(math.floor(start_y + t * dy))
            if not (0 <= col < width and 0 <= row < height):
                continue
            value = distance[row, col]
            if value <= wall_steps:
                in_wall = True
            elif in_wall and value > 4 * wall_steps:
                out[k] = True  # through the wall and out clear of it on the far side
                break
    return out
