"""Numba kernels of the fusion stage: the EKF and heading-fusion replays (ICP: _icp_kernels).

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
            gyro, yaw, weight = values[k, 3], values[k, 1], values[k, 2]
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
            gyro, yaw, imu_weight = values[k, 3], values[k, 1], values[k, 2]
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
