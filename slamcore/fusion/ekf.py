"""EKF of wheel odometry and IMU (mode ``ekf``), state ``[x, y, theta, v, omega]``.

Prediction is the constant-velocity model; odometry updates ``v`` and ``omega`` with the mean
velocities of each pose increment (the reported ``v``/``omega`` where there is no previous
reading); the IMU updates ``omega`` with the bias-corrected gyro rate and ``theta`` with its
absolute yaw where it has one. Measurement variances are divided by the square of the source's
adaptive weight, so a slipping or saturated source counts less.

Notes
-----
Li, Xu & Su, "Research on Improved 2D SLAM Algorithm based on Gmapping" (file 003), section
3.1, eqs. 7-14: state (7), transition (8, 10), prior covariance (11), gain (12), posterior
state and covariance (13, 14). Scalar sequential updates with a diagonal R are equivalent to
the joint update of eq. 12.
"""

from __future__ import annotations

import numpy as np

from slamcore.fusion import _kernels as K
from slamcore.fusion.config import FusionConfig
from slamcore.fusion.frontend import FusionFrontEnd
from slamcore.types import LaserSpec

__all__ = ["EkfFrontEnd", "ekf_params"]


def ekf_params(config: FusionConfig) -> np.ndarray:
    """Kernel parameter vector of :func:`slamcore.fusion._kernels.ekf_replay`."""
    e = config.ekf
    return np.array(
        [
            e.accel_noise,
            e.yaw_accel_noise,
            e.pose_process_noise,
            e.odom_velocity_sigma,
            e.odom_yaw_rate_sigma,
            e.imu_yaw_rate_sigma,
            e.imu_yaw_sigma,
            1.0 if e.use_imu_yaw else 0.0,
            1.0 if e.gyro_bias_estimation else 0.0,
            config.time.max_gap_s,
            e.initial_pose_sigma,
            e.initial_heading_sigma,
            e.initial_velocity_sigma,
        ]
    )


class EkfFrontEnd(FusionFrontEnd):
    """Odometry + IMU EKF; every message yields a posterior pose sample."""

    mode = "ekf"
    state_size = K.EKF_STATE_SIZE
    cov_size = 5
    pose_rows_all = True
    uses_imu = True
    bias_param_index = 8

    def __init__(self, config: FusionConfig | None = None, laser: LaserSpec | None = None) -> None:
        super().__init__(config, laser)
        self._params = ekf_params(self.config)

    def _replay(self, start: int, stop: int) -> None:
        b = self.buffer
        K.ekf_replay(b.times, b.kinds, b.values, b.states, b.covariances, start, stop, self._params)

    def _extrapolate(self, rows: np.ndarray, dt: float) -> np.ndarray:
        state = self.buffer.states[rows[-1]].copy()
        cov = self.buffer.covariances[rows[-1]].copy()
        K.ekf_predict(state, cov, dt, self._params)
        return state[:3].copy()

    def _pose_rows(self) -> np.ndarray:
        # IMU-only rows before the first odometry reading sit at the origin: not poses yet.
        n = self.buffer.count
        odometry = np.flatnonzero(self.buffer.kinds[:n] == K.KIND_ODOM)
        return np.arange(odometry[0], n) if odometry.size else odometry

    def state(self) -> tuple[np.ndarray, np.ndarray] | None:
        """Newest posterior ``[x, y, theta, v, omega]`` and its 5x5 covariance."""
        self._process()
        if self.buffer.count == 0:
            return None
        last = self.buffer.count - 1
        return self.buffer.states[last, :5].copy(), self.buffer.covariances[last].copy()

    def diagnostics(self) -> dict[str, object]:
        out = super().diagnostics()
        current = self.state()
        if current is not None:
            state, cov = current
            out["ekf"] = {
                "v": round(float(state[3]), 5),
                "omega": round(float(state[4]), 6),
                "gyro_bias": round(float(self.buffer.states[self.buffer.count - 1, K.EKF_BIAS]), 7),
                "sigma_xy": round(float(np.sqrt(max(cov[0, 0] + cov[1, 1], 0.0))), 5),
                "sigma_theta": round(float(np.sqrt(max(cov[2, 2], 0.0))), 6),
            }
        return out
