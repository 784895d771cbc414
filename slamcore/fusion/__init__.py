"""Motion front-ends: the multi-sensor fusion stage in front of the particle filter.

``make_frontend(config, laser)`` builds the front-end that ``config.mode`` names; the engine
feeds it odometry, IMU and scans and reads ``pose_at(scan.timestamp)``, ``sensor_weights()`` and
``diagnostics()`` for each scan.
"""

from __future__ import annotations

from slamcore.fusion.base import MotionFrontEnd, RawOdometry
from slamcore.fusion.config import FusionConfig
from slamcore.types import LaserSpec

__all__ = ["FusionConfig", "MotionFrontEnd", "RawOdometry", "make_frontend"]


def make_frontend(
    config: FusionConfig | None = None, laser: LaserSpec | None = None
) -> MotionFrontEnd:
    """Build the motion front-end named by ``config.mode``.

    ``laser`` gives the LiDAR's mounting pose (used by ICP and slip detection); it may be None
    and is then taken from the first scan's ``observe_scan`` call.
    """
    config = config or FusionConfig()
    if config.mode == "raw":
        from slamcore.fusion.raw import OdometryFrontEnd

        return OdometryFrontEnd.from_config(config, laser)
    if config.mode == "ekf":
        from slamcore.fusion.ekf import EkfFrontEnd

        return EkfFrontEnd.from_config(config, laser)
    if config.mode == "heading_threshold":
        from slamcore.fusion.heading import HeadingThresholdFrontEnd

        return HeadingThresholdFrontEnd.from_config(config, laser)
    from slamcore.fusion.icp_odometry import IcpOdometry

    return IcpOdometry.from_config(config, laser)
