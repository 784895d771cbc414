"""slamcore: Rao-Blackwellized particle filter SLAM (GMapping family) for 2-D LiDAR robots."""

from slamcore.types import (
    ImuSample,
    LaserScan,
    LaserSpec,
    Odometry,
    Pose2D,
    PoseEstimate,
    SensorDataError,
    TimestampGuard,
)

__version__ = "0.1.0"

__all__ = [
    "ImuSample",
    "LaserScan",
    "LaserSpec",
    "Odometry",
    "Pose2D",
    "PoseEstimate",
    "SensorDataError",
    "TimestampGuard",
    "__version__",
]
