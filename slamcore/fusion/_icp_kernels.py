"""Numba kernels of ICP scan registration: bucket-grid nearest neighbours, point-to-point ICP
with the closed-form SVD step, scan normals and corner features.

All kernels are pure functions of contiguous float64/int64 arrays.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from slamcore.fusion._kernels import wrap


# ------------------------------------------------------------------------ nearest neighbour
@njit(cache=True, nogil=True)
def grid_build(points, cell):
    """Bucket grid over ``points`` (m, 2): returns origin, size, cell starts and point order."""
    m = points.shape[0]
    min_x, min_y = np.inf, np.inf
    max_x, max_y = -np.inf, -np.inf
    for i in range(m):
        min_x = min(min_x, points[i, 0])
        min_y = min(min_y, points[i, 1])
        max_x = max(max_x, points[i, 0])
        max_y = max(max_y, points[i, 1])
    if m == 0:
        min_x = min_y = max_x = max_y = 0.0
    nx = int((max_x - min_x) / cell) + 1
    ny = int((max_y - min_y) / cell) + 1
    cell_of = np.empty(m, dtype=np.int64)
    starts = np.zeros(nx * ny + 1, dtype=np.int64)
    for i in range(m):
        ix = int((points[i, 0] - min_x) / cell)
        iy = int((points[i, 1] - min_y) / cell)
        cell_of[i] = ix + iy * nx
        starts[cell_of[i] + 1] += 1
    for c in range(nx * ny):
        starts[c + 1] += starts[c]
    fill = starts[:-1].copy()
    order = np.empty(m, dtype=np.int64)
    for i in range(m):
        order[fill[cell_of[i]]] = i
        fill[cell_of[i]] += 1
    return min_x, min_y, nx, ny, starts, order


@njit(cache=True, nogil=True)
def grid_nearest(qx, qy, points, min_x, min_y, nx, ny, cell, starts, order, max_dist):
    """Nearest point to (qx, qy) within ``max_dist``: (index or -1, squared distance).

    Rings of cells are searched outwards; the search stops once the best distance is below the
    inner radius of the next ring or the ring lies beyond ``max_dist``.
    """
    best, best_d2 = -1, max_dist * max_dist
    cx = int(math.floor((qx - min_x) / cell))
    cy = int(math.floor((qy - min_y) / cell))
    max_ring = int(max_dist / cell) + 1
    for ring in range(max_ring + 1):
        if best >= 0 and best_d2 <= ((ring - 1) * cell) ** 2:
            break
        for iy in range(cy - ring, cy + ring + 1):
            if iy < 0 or iy >= ny:
                continue
            step = 1 if (iy == cy - ring or iy == cy + ring) else max(2 * ring, 1)
            for ix in range(cx - ring, cx + ring + 1, step):
                if ix < 0 or ix >= nx:
                    continue
                c = ix + iy * nx
                for j in range(starts[c], starts[c + 1]):
                    p = order[j]
                    dx = points[p, 0] - qx
                    dy = points[p, 1] - qy
                    d2 = dx * dx + dy * dy
                    if d2 < best_d2:
                        best_d2 = d2
                        best = p
    return best, best_d2


# ------------------------------------------------------------------------------------- ICP
@njit(cache=True, nogil=True)
def _on_polyline(qx, qy, target, j, max_jump):
    """Closest point to (qx, qy) on the scan polyline around target point j.

    The segments to the scan-order neighbours count when they are shorter than ``max_jump``
    (one surface). Matching to the surface instead of its samples removes the bias of
    point-to-point ICP towards the beams of the target scan. Returns ``(x, y, d2, boundary)``:
    ``boundary`` is True when the match is the bare end point of a surface (a range jump or the
    end of the scan) and the query lies beyond it, i.e. in a part the target did not see;
    such pairs pull ICP towards zero motion and are dropped.
    """
    bx, by = target[j, 0], target[j, 1]
    best_x, best_y = bx, by
    best_d2 = (qx - bx) ** 2 + (qy - by) ** 2
    m = target.shape[0]
    on_segment = False
    open_end = False
    for k in (j - 1, j + 1):
        if k < 0 or k >= m:
            open_end = True
            continue
        ex, ey = target[k, 0] - bx, target[k, 1] - by
        length2 = ex * ex + ey * ey
        if length2 <= 0.0:
            continue
        if length2 > max_jump * max_jump:
            open_end = True
            continue
        u = ((qx - bx) * ex + (qy - by) * ey) / length2
        if u > 0.0:
            u = min(1.0, u)
            px, py = bx + u * ex, by + u * ey
            d2 = (qx - px) ** 2 + (qy - py) ** 2
            if d2 <= best_d2:
                best_x, best_y, best_d2 = px, py, d2
                on_segment = True
    return best_x, best_y, best_d2, open_end and not on_segment


@njit(cache=True, nogil=True)
def icp_point_to_point(source, target, normals, cell, initial, params):
    """Point-to-point ICP of ``source`` (n, 2) onto ``target`` (m, 2) from ``initial`` (3,).

    ``params``: max_iterations, max_correspondence_distance, final_correspondence_distance,
    translation_tolerance, rotation_tolerance, min_points, max_jump (m; > 0 matches each source
    point to the closest point of the target's scan polyline near its nearest neighbour, which
    needs ``target`` in scan order; 0 matches to the nearest target point). The gate shrinks
    geometrically from the first to the final distance. Returns ``(pose (3,), info (8,))`` with
    info = inliers, rmse, iterations, converged, the normal-constraint matrix entries a00, a01,
    a11 of the matched target normals (for the degeneracy check) and the inlier share.

    Notes
    -----
    Multi-sensor fusion system paper, eqs. 2-1 to 2-3: with ``H = sum (p_s - mean_s)(p_t -
    mean_t)^T`` the rotation ``R = V U^T`` of ``H = U S V^T`` maximises ``trace(R H)``; for 2x2
    matrices that rotation has the closed form ``atan2(H01 - H10, H00 + H11)``.
    """
    max_iter = int(params[0])
    gate0, gate_final = params[1], min(params[2], params[1])
    tol_t, tol_r, min_points = params[3], params[4], int(params[5])
    max_jump = params[6]
    min_x, min_y, nx, ny, starts, order = grid_build(target, cell)
    x, y, th = initial[0], initial[1], initial[2]
    info = np.zeros(8)
    n = source.shape[0]
    converged = False
    iterations = 0
    for it in range(max_iter):
        iterations = it + 1
        gate = max(gate_final, gate0 * 0.7**it)
        c, s = math.cos(th), math.sin(th)
        count = 0
        sx = sy = tx = ty = 0.0
        hxx = hxy = hyx = hyy = 0.0
        for i in range(n):
            px, py = source[i, 0], source[i, 1]
            qx = x + c * px - s * py
            qy = y + s * px + c * py
            j, _ = grid_nearest(qx, qy, target, min_x, min_y, nx, ny, cell, starts, order, gate)
            if j < 0:
                continue
            if max_jump > 0.0:
                ux, uy, _, boundary = _on_polyline(qx, qy, target, j, max_jump)
                if boundary:
                    continue
            else:
                ux, uy = target[j, 0], target[j, 1]
            count += 1
            sx += px
            sy += py
            tx += ux
            ty += uy
            hxx += px * ux
            hxy += px * uy
            hyx += py * ux
            hyy += py * uy
        if count < min_points:
            info[0] = count
            info[2] = iterations
            return np.array([x, y, th]), info
        ms_x, ms_y, mt_x, mt_y = sx / count, sy / count, tx / count, ty / count
        h00 = hxx - count * ms_x * mt_x
        h01 = hxy - count * ms_x * mt_y
        h10 = hyx - count * ms_y * mt_x
        h11 = hyy - count * ms_y * mt_y
        new_th = math.atan2(h01 - h10, h00 + h11)
        c, s = math.cos(new_th), math.sin(new_th)
        new_x = mt_x - (c * ms_x - s * ms_y)
        new_y = mt_y - (s * ms_x + c * ms_y)
        d_t = math.hypot(new_x - x, new_y - y)
        d_r = abs(wrap(new_th - th))
        x, y, th = new_x, new_y, new_th
        if d_t < tol_t and d_r < tol_r and gate <= gate_final:
            converged = True
            break
    # Final pass at the final gate: inliers, RMSE and the normal constraint matrix.
    c, s = math.cos(th), math.sin(th)
    count = 0
    err = 0.0
    a00 = a01 = a11 = 0.0
    for i in range(n):
        qx = x + c * source[i, 0] - s * source[i, 1]
        qy = y + s * source[i, 0] + c * source[i, 1]
        j, d2 = grid_nearest(qx, qy, target, min_x, min_y, nx, ny, cell, starts, order, gate_final)
        if j < 0:
            continue
        if max_jump > 0.0:
            _, _, d2, boundary = _on_polyline(qx, qy, target, j, max_jump)
            if boundary:
                continue
        count += 1
        err += d2
        a00 += normals[j, 0] * normals[j, 0]
        a01 += normals[j, 0] * normals[j, 1]
        a11 += normals[j, 1] * normals[j, 1]
    info[0] = count
    info[1] = math.sqrt(err / count) if count > 0 else np.inf
    info[2] = iterations
    info[3] = 1.0 if converged else 0.0
    info[4], info[5], info[6] = a00, a01, a11
    info[7] = count / n if n > 0 else 0.0
    return np.array([x, y, wrap(th)]), info


# -------------------------------------------------------------------------- scan features
@njit(cache=True, nogil=True)
def _neighbour(points, i, direction, span, max_jump):
    """Index of the first point at least ``span`` from point i along the scan, or -1."""
    n = points.shape[0]
    j = i
    while True:
        k = j + direction
        if k < 0 or k >= n:
            return -1
        if math.hypot(points[k, 0] - points[j, 0], points[k, 1] - points[j, 1]) > max_jump:
            return -1
        j = k
        if math.hypot(points[j, 0] - points[i, 0], points[j, 1] - points[i, 1]) >= span:
            return j


@njit(cache=True, nogil=True)
def scan_normals(points, span, max_jump):
    """Unit normals (m, 2) of scan-ordered points from neighbours ``span`` away; 0 where none."""
    n = points.shape[0]
    normals = np.zeros((n, 2))
    for i in range(n):
        back = _neighbour(points, i, -1, span, max_jump)
        fwd = _neighbour(points, i, 1, span, max_jump)
        if back < 0 and fwd < 0:
            continue
        a = back if back >= 0 else i
        b = fwd if fwd >= 0 else i
        dx, dy = points[b, 0] - points[a, 0], points[b, 1] - points[a, 1]
        length = math.hypot(dx, dy)
        if length > 0.0:
            normals[i, 0], normals[i, 1] = -dy / length, dx / length
    return normals


@njit(cache=True, nogil=True)
def scan_corners(points, span, max_jump, min_angle, max_angle, straightness):
    """Corner features of scan-ordered points: (k, 3) rows of x, y, bisector angle.

    A point is a corner when both sides are continuous for ``span`` metres, nearly straight
    (midpoint off the chord by less than ``straightness * span``) and meet at an angle in
    ``[min_angle, max_angle]``; runs of neighbouring candidates keep the one closest to 90 deg.
    """
    n = points.shape[0]
    score = np.full(n, np.inf)
    bisector = np.zeros(n)
    for i in range(n):
        back = _neighbour(points, i, -1, span, max_jump)
        fwd = _neighbour(points, i, 1, span, max_jump)
        if back < 0 or fwd < 0:
            continue
        if not (
            _straight(points, i, back, straightness * span)
            and _straight(points, i, fwd, straightness * span)
        ):
            continue
        ax, ay = points[back, 0] - points[i, 0], points[back, 1] - points[i, 1]
        bx, by = points[fwd, 0] - points[i, 0], points[fwd, 1] - points[i, 1]
        la, lb = math.hypot(ax, ay), math.hypot(bx, by)
        cos_angle = (ax * bx + ay * by) / (la * lb)
        angle = math.acos(min(1.0, max(-1.0, cos_angle)))
        if angle < min_angle or angle > max_angle:
            continue
        score[i] = abs(angle - 0.5 * math.pi)
        bisector[i] = math.atan2(ay / la + by / lb, ax / la + bx / lb)
    out = np.empty((n, 3))
    k = 0
    i = 0
    while i < n:
        if not math.isfinite(score[i]):
            i += 1
            continue
        best = i
        j = i
        while j + 1 < n and math.isfinite(score[j + 1]):
            j += 1
            if score[j] < score[best]:
                best = j
        out[k, 0], out[k, 1], out[k, 2] = points[best, 0], points[best, 1], bisector[best]
        k += 1
        i = j + 1
    return out[:k].copy()


@njit(cache=True, nogil=True)
def _straight(points, i, j, tolerance):
    """Whether the points between i and j lie within ``tolerance`` of the chord i-j."""
    dx, dy = points[j, 0] - points[i, 0], points[j, 1] - points[i, 1]
    length = math.hypot(dx, dy)
    if length == 0.0:
        return False
    lo, hi = min(i, j), max(i, j)
    for k in range(lo + 1, hi):
        off = abs((points[k, 0] - points[i, 0]) * dy - (points[k, 1] - points[i, 1]) * dx)
        if off / length > tolerance:
            return False
    return True


@njit(cache=True, nogil=True)
def corner_hypotheses(source, target, position_tolerance, angle_tolerance, n_best):
    """Rigid transforms source -> target from single corner correspondences, best first.

    Every pair (source corner i, target corner j) proposes the rotation that aligns their
    bisectors and the translation that aligns their positions; a proposal scores the number of
    source corners that then land within the tolerances of some target corner. Returns
    (h, 4) rows of x, y, theta, score with h <= n_best.
    """
    ns, nt = source.shape[0], target.shape[0]
    hyps = np.zeros((ns * nt, 4))
    h = 0
    tol2 = position_tolerance * position_tolerance
    for i in range(ns):
        for j in range(nt):
            th = wrap(target[j, 2] - source[i, 2])
            c, s = math.cos(th), math.sin(th)
            tx = target[j, 0] - (c * source[i, 0] - s * source[i, 1])
            ty = target[j, 1] - (s * source[i, 0] + c * source[i, 1])
            score = 0
            for a in range(ns):
                px = tx + c * source[a, 0] - s * source[a, 1]
                py = ty + s * source[a, 0] + c * source[a, 1]
                pa = wrap(source[a, 2] + th)
                for b in range(nt):
                    dx, dy = target[b, 0] - px, target[b, 1] - py
                    if dx * dx + dy * dy < tol2 and abs(wrap(target[b, 2] - pa)) < angle_tolerance:
                        score += 1
                        break
            hyps[h, 0], hyps[h, 1], hyps[h, 2], hyps[h, 3] = tx, ty, th, score
            h += 1
    order = np.argsort(-hyps[:h, 3])
    out = np.zeros((min(n_best, h), 4))
    for k in range(out.shape[0]):
        out[k] = hyps[order[k]]
    return out
