"""Numba kernels of the fusion stage: EKF and heading-fusion replays, ICP and scan features.

All kernels are pure functions of contiguous float64/int64 arrays. Messages are replayed in time
order from row ``start`` to ``stop`` of a :class:`slamcore.fusion.timing.MessageBuffer`; row
``start - 1`` (when ``start > 0``) holds the state the replay continues from.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

KIND_ODOM = 0
KIND_IMU = 1

# EKF state row layout (columns of MessageBuffer.states).
EKF_X, EKF_Y, EKF_TH, EKF_V, EKF_W = 0, 1, 2, 3, 4
EKF_OX, EKF_OY, EKF_OTH, EKF_OT = 5, 6, 7, 8  # last odometry pose and its time (NaN: none)
EKF_YAW_OFFSET, EKF_BIAS, EKF_INIT, EKF_OV, EKF_OW = 9, 10, 11, 12, 13
EKF_STATE_SIZE = 14

# Heading-threshold state row layout.
HD_X, HD_Y, HD_TH, HD_TH_IMU = 0, 1, 2, 3
HD_OX, HD_OY, HD_OTH, HD_OT = 4, 5, 6, 7
HD_YAW_OFFSET, HD_BIAS, HD_IMU_T, HD_GYRO, HD_INIT, HD_OV, HD_OW, HD_IMU_MODE = (
    8,
    9,
    10,
    11,
    12,
    13,
    14,
    15,
)
HD_STATE_SIZE = 16

STANDSTILL_SPEED = 1e-3  # m/s and rad/s below which the wheels report standing still
BIAS_GAIN = 0.01  # share of each standstill gyro sample that moves the bias estimate


@njit(cache=True, nogil=True)
def wrap(angle: float) -> float:
    return (angle + math.pi) % (2.0 * math.pi) - math.pi


@njit(cache=True, nogil=True)
def relative_pose(ax, ay, ath, bx, by, bth):
    """``a^-1 (+) b`` for scalar poses: the motion from a to b in a's frame."""
    c, s = math.cos(ath), math.sin(ath)
    dx, dy = bx - ax, by - ay
    return c * dx + s * dy, -s * dx + c * dy, wrap(bth - ath)


# --------------------------------------------------------------------------------------- EKF
@njit(cache=True, nogil=True)
def ekf_predict(state, cov, dt, params):
    """Constant-velocity prediction (Li, Xu & Su, eqs. 10-11) of ``state[:5]`` and ``cov`` (5x5)."""
    if dt <= 0.0:
        return
    x, y, th, v, w = state[0], state[1], state[2], state[3], state[4]
    c, s = math.cos(th), math.sin(th)
    state[0] = x + v * c * dt
    state[1] = y + v * s * dt
    state[2] = wrap(th + w * dt)
    f = np.eye(5)
    f[0, 2] = -v * s * dt
    f[0, 3] = c * dt
    f[1, 2] = v * c * dt
    f[1, 3] = s * dt
    f[2, 4] = dt
    fp = np.zeros((5, 5))
    for i in range(5):
        for j in range(5):
            acc = 0.0
            for k in range(5):
                acc += f[i, k] * cov[k, j]
            fp[i, j] = acc
    for i in range(5):
        for j in range(5):
            acc = 0.0
            for k in range(5):
                acc += fp[i, k] * f[j, k]
            cov[i, j] = acc
    pose_q = params[2] * dt
    cov[0, 0] += pose_q
    cov[1, 1] += pose_q
    cov[2, 2] += pose_q
    cov[3, 3] += params[0] * params[0] * dt
    cov[4, 4] += params[1] * params[1] * dt


@njit(cache=True, nogil=True)
def ekf_scalar_update(state, cov, index, innovation, variance):
    """Kalman update (eqs. 12-14) with ``H = e_index`` and a scalar measurement variance."""
    s = cov[index, index] + variance
    gain = cov[:, index] / s
    for i in range(5):
        state[i] += gain[i] * innovation
    state[2] = wrap(state[2])
    row = cov[index, :].copy()
    for i in range(5):
        for j in range(5):
            cov[i, j] -= gain[i] * row[j]


@njit(cache=True, nogil=True)
def ekf_init(state, cov, params):
    state[:] = 0.0
    state[EKF_OT] = np.nan
    state[EKF_YAW_OFFSET] = np.nan
    state[EKF_OV] = np.nan  # no wheel speed yet: not known to stand still
    state[EKF_OW] = np.nan
    cov[:, :] = 0.0
    cov[0, 0] = cov[1, 1] = params[10] * params[10]
    cov[2, 2] = params[11] * params[11]
    cov[3, 3] = cov[4, 4] = params[12] * params[12]


@njit(cache=True, nogil=True)
def ekf_replay(times, kinds, values, states, covs, start, stop, params):
    """Replay messages ``start..stop`` through the EKF, writing one state row per message.

    ``params``: accel_noise, yaw_accel_noise, pose_process_noise, odom_v_sigma, odom_w_sigma,
    imu_rate_sigma, imu_yaw_sigma, use_imu_yaw, bias_estimation, max_gap_s, initial pose,
    heading and velocity sigmas.
    """
    state = np.empty(EKF_STATE_SIZE)
    cov = np.empty((5, 5))
    if start == 0:
        ekf_init(state, cov, params)
        t_prev = times[0]
    else:
        state[:] = states[start - 1]
        cov[:, :] = covs[start - 1]
        t_prev = times[start - 1]
    max_gap = params[9]
    for k in range(start, stop):
        t = times[k]
        ekf_predict(state, cov, t - t_prev, params)
        t_prev = t
        if kinds[k] == KIND_ODOM:
            ox, oy, oth, weight = values[k, 0], values[k, 1], values[k, 2], values[k, 5]
            w2 = max(weight, 1e-3) ** 2
            last_t = state[EKF_OT]
            if state[EKF_INIT] == 0.0:
                state[0], state[1], state[2] = ox, oy, oth
                state[EKF_INIT] = 1.0
            v_meas, w_meas = values[k, 3], values[k, 4]
            if not math.isnan(last_t) and 0.0 < t - last_t <= max_gap:
                dx, dy, dth = relative_pose(
                    state[EKF_OX], state[EKF_OY], state[EKF_OTH], ox, oy, oth
                )
                v_meas = dx / (t - last_t)
                w_meas = dth / (t - last_t)
            if not math.isnan(v_meas):
                ekf_scalar_update(state, cov, EKF_V, v_meas - state[EKF_V], params[3] ** 2 / w2)
                state[EKF_OV] = v_meas
            if not math.isnan(w_meas):
                ekf_scalar_update(state, cov, EKF_W, w_meas - state[EKF_W], params[4] ** 2 / w2)
                state[EKF_OW] = w_meas
            state[EKF_OX], state[EKF_OY], state[EKF_OTH], state[EKF_OT] = ox, oy, oth, t
        else:
            gyro, yaw, weight = values[k, 0], values[k, 1], values[k, 2]
            w2 = max(weight, 1e-3) ** 2
            last_t = state[EKF_OT]
            standing = (
                not math.isnan(last_t)
                and t - last_t <= max_gap
                and abs(state[EKF_OV]) < STANDSTILL_SPEED
                and abs(state[EKF_OW]) < STANDSTILL_SPEED
            )
            if params[8] > 0.0 and standing:
                state[EKF_BIAS] += BIAS_GAIN * (gyro - state[EKF_BIAS])
            rate = gyro - state[EKF_BIAS]
            ekf_scalar_update(state, cov, EKF_W, rate - state[EKF_W], params[5] ** 2 / w2)
            if params[7] > 0.0 and not math.isnan(yaw):
                if math.isnan(state[EKF_YAW_OFFSET]):
                    state[EKF_YAW_OFFSET] = wrap(yaw - state[EKF_TH])
                else:
                    innovation = wrap(yaw - state[EKF_YAW_OFFSET] - state[EKF_TH])
                    ekf_scalar_update(state, cov, EKF_TH, innovation, params[6] ** 2 / w2)
        states[k] = state
        covs[k] = cov


# ----------------------------------------------------------------------- heading threshold
@njit(cache=True, nogil=True)
def heading_replay(times, kinds, values, states, start, stop, params):
    """Threshold heading fusion (multi-sensor fusion RBPF paper, section 3.1) over messages.

    ``params``: theta_0 (rad), imu_weight, max_gap_s, use_imu_yaw, bias_estimation. The IMU
    heading is the integrated gyro (trapezoid rule) or the IMU yaw, both in the odometry frame
    (aligned at the first reading, re-anchored to the fused heading after an IMU dropout). At
    each odometry message the IMU heading is used when it differs from the odometry heading by
    more than theta_0 (and the IMU's adaptive weight is at least 0.5); otherwise the two are
    averaged with the configured weight scaled by both sources' adaptive weights. Position
    follows the odometry increments rotated into the fused heading.
    """
    state = np.zeros(HD_STATE_SIZE)
    if start == 0:
        state[HD_OT] = np.nan
        state[HD_IMU_T] = np.nan
        state[HD_YAW_OFFSET] = np.nan
        state[HD_IMU_MODE] = 1.0
        state[HD_OV] = np.nan
        state[HD_OW] = np.nan
    else:
        state[:] = states[start - 1]
    theta_0, imu_share, max_gap = params[0], params[1], params[2]
    imu_weight = 1.0
    for k in range(start, stop):
        t = times[k]
        if kinds[k] == KIND_IMU:
            gyro, yaw, imu_weight = values[k, 0], values[k, 1], values[k, 2]
            last_odom = state[HD_OT]
            standing = (
                not math.isnan(last_odom)
                and t - last_odom <= max_gap
                and abs(state[HD_OV]) < STANDSTILL_SPEED
                and abs(state[HD_OW]) < STANDSTILL_SPEED
            )
            if params[4] > 0.0 and standing:
                state[HD_BIAS] += BIAS_GAIN * (gyro - state[HD_BIAS])
            last_imu = state[HD_IMU_T]
            if params[3] > 0.0 and not math.isnan(yaw):
                if math.isnan(state[HD_YAW_OFFSET]):
                    state[HD_YAW_OFFSET] = wrap(yaw - state[HD_TH])
                state[HD_TH_IMU] = wrap(yaw - state[HD_YAW_OFFSET])
            elif not math.isnan(last_imu) and t - last_imu <= max_gap:
                mean_rate = 0.5 * (gyro + state[HD_GYRO]) - state[HD_BIAS]
                state[HD_TH_IMU] = wrap(state[HD_TH_IMU] + mean_rate * (t - last_imu))
            else:
                state[HD_TH_IMU] = state[HD_TH]  # first sample or back from a dropout
            state[HD_GYRO] = gyro
            state[HD_IMU_T] = t
        else:
            ox, oy, oth, odom_weight = values[k, 0], values[k, 1], values[k, 2], values[k, 5]
            last_t = state[HD_OT]
            if state[HD_INIT] == 0.0:
                state[HD_X], state[HD_Y], state[HD_TH] = ox, oy, oth
                state[HD_TH_IMU] = oth
                state[HD_INIT] = 1.0
            elif not math.isnan(last_t) and t > last_t:
                dx, dy, dth = relative_pose(state[HD_OX], state[HD_OY], state[HD_OTH], ox, oy, oth)
                th = state[HD_TH]
                c, s = math.cos(th), math.sin(th)
                state[HD_X] += c * dx - s * dy
                state[HD_Y] += s * dx + c * dy
                last_imu = state[HD_IMU_T]
                if not math.isnan(last_imu) and t - last_imu <= max_gap:
                    # Absolute headings of both sensors in the odometry frame (paper, 3.1).
                    imu_heading = wrap(
                        state[HD_TH_IMU] + (state[HD_GYRO] - state[HD_BIAS]) * (t - last_imu)
                    )
                    diff = wrap(imu_heading - oth)
                    if abs(diff) > theta_0 and imu_weight >= 0.5:
                        state[HD_TH] = imu_heading
                        state[HD_IMU_MODE] = 1.0
                    else:
                        a = imu_share * imu_weight
                        b = (1.0 - imu_share) * max(odom_weight, 1e-3)
                        state[HD_TH] = wrap(oth + diff * a / (a + b))
                        state[HD_IMU_MODE] = 0.0
                else:
                    state[HD_TH] = wrap(th + dth)
                    state[HD_TH_IMU] = state[HD_TH]
                    state[HD_IMU_MODE] = -1.0
                if t - last_t > 0.0:
                    state[HD_OV] = dx / (t - last_t)
                    state[HD_OW] = dth / (t - last_t)
            state[HD_OX], state[HD_OY], state[HD_OTH], state[HD_OT] = ox, oy, oth, t
        states[k] = state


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
    needs ``target`` in scan order; 0 matches to the nearest target point). The gate shrinks geometrically from
    the first to the final distance. Returns ``(pose (3,), info (8,))`` with info = inliers,
    rmse, iterations, converged, and the normal-constraint matrix entries a00, a01, a11 of the
    matched target normals (for the degeneracy check) and the inlier share.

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
