"""Wheel odometry front-end (mode ``raw``): no sensor fusion, but time alignment, slip checks.

The pose at a scan is the wheel odometry SE(2)-interpolated to the scan's time on the common
clock. ICP against the previous scan flags wheel slip (diagnostics and the odometry weight) as
in the fusing front-ends, but the motion is never corrected: this is the baseline.
"""

from __future__ import annotations

from slamcore.fusion.frontend import FusionFrontEnd

__all__ = ["OdometryFrontEnd"]


class OdometryFrontEnd(FusionFrontEnd):
    """Raw wheel odometry; IMU samples only feed the IMU weight and the slip cross-check."""

    mode = "raw"
    state_size = 3
    pose_rows_all = True
    uses_imu = False
    corrects_slip = False  # the baseline: wheel motion unchanged, slip only flagged

    def _replay(self, start: int, stop: int) -> None:
        buffer = self.buffer
        buffer.states[start:stop, :3] = buffer.values[start:stop, :3]
