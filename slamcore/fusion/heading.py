"""Threshold heading fusion (mode ``heading_threshold``).

Position follows the wheel odometry increments; the heading fuses the odometry and IMU headings:
when they differ by more than ``theta_0`` the IMU heading is taken, otherwise their weighted
average (``imu_weight``, scaled by both sources' adaptive weights).

Notes
-----
"Robot SLAM Method Based on Multi-Sensor Fusion" (file 000), section 3.1: the attitude angle
difference of IMU and odometer is compared with the preset threshold theta_0.
"""

from __future__ import annotations

import numpy as np

from slamcore.fusion import _kernels as K
from slamcore.fusion.config import FusionConfig
from slamcore.fusion.frontend import FusionFrontEnd
from slamcore.types import LaserSpec

__all__ = ["HeadingThresholdFrontEnd"]

_IMU_MODES = {1.0: "imu", 0.0: "weighted", -1.0: "odometry_only"}


class HeadingThresholdFrontEnd(FusionFrontEnd):
    """Odometry position with the theta_0-rule heading; pose samples at odometry messages."""

    mode = "heading_threshold"
    state_size = K.HD_STATE_SIZE
    pose_rows_all = False
    uses_imu = True
    bias_param_index = 4

    def __init__(self, config: FusionConfig | None = None, laser: LaserSpec | None = None) -> None:
        super().__init__(config, laser)
        h, e = self.config.heading, self.config.ekf
        self._params = np.array(
            [
                h.theta_0,
                h.imu_weight,
                self.config.time.max_gap_s,
                1.0 if e.use_imu_yaw else 0.0,
                1.0 if e.gyro_bias_estimation else 0.0,
            ]
        )

    def _replay(self, start: int, stop: int) -> None:
        b = self.buffer
        K.heading_replay(b.times, b.kinds, b.values, b.states, start, stop, self._params)

    def diagnostics(self) -> dict[str, object]:
        out = super().diagnostics()
        self._process()
        if self.buffer.count:
            row = self.buffer.states[self.buffer.count - 1]
            out["heading_source"] = _IMU_MODES.get(float(row[K.HD_IMU_MODE]), "imu")
            out["imu_heading"] = round(float(row[K.HD_TH_IMU]), 6)
        return out
