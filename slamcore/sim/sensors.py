"""The simulator's sensor models, gathered: LiDAR, wheel odometry and IMU.

See :mod:`slamcore.sim.lidar`, :mod:`slamcore.sim.odometry` and :mod:`slamcore.sim.imu`.
"""

from slamcore.sim.imu import Imu, ImuNoise
from slamcore.sim.lidar import LIDAR_PRESETS, LidarModel
from slamcore.sim.odometry import OdometryNoise, SlipEvent, WheelOdometry

__all__ = [
    "Imu",
    "ImuNoise",
    "LIDAR_PRESETS",
    "LidarModel",
    "OdometryNoise",
    "SlipEvent",
    "WheelOdometry",
]
