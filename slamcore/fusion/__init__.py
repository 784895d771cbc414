"""Motion front-ends: the multi-sensor fusion stage in front of the particle filter.

``make_frontend(config, laser)`` builds the front-end that ``config.mode`` names; the engine
feeds it odometry, IMU and scans and reads ``pose_at(scan.timestamp)``, ``sensor_weights()`` and
``diagnostics()`` for each scan. Every front-end has ``state_dict()`` / ``load_state_dict()``
for checkpoints.
"""

from __future__ import annotations

from slamcore.fusion.base import MotionFrontEnd, RawOdometry
from slamcore.fusion.config import FusionConfig
from slamcore.fusion.ekf import EkfFrontEnd
from slamcore.fusion.heading import HeadingThresholdFrontEnd
from slamcore.fusion.icp_odometry import IcpOdometry
from slamcore.fusion.raw import OdometryFrontEnd
from slamcore.types import LaserSpec

__all__ = ["FusionConfig", "MotionFrontEnd", "RawOdometry", "make_frontend"]

_FRONTENDS = {
    "raw": OdometryFrontEnd,
    "ekf": EkfFrontEnd,
    "heading_threshold": HeadingThresholdFrontEnd,
}


def make_frontend(
    config: FusionConfig | None = None, laser: LaserSpec | None = None
) -> MotionFrontEnd:
    """Build the motion front-end named by ``config.mode`` (ICP odometry for the ICP modes).

    ``laser`` gives the LiDAR's mounting pose (used by ICP and slip detection); it may be None
    and is then taken from the first scan's ``observe_scan`` call.
    """
    config = config or FusionConfig()
    return _FRONTENDS.get(config.mode, IcpOdometry).from_config(config, laser)
