"""Simulator with exact ground truth: worlds, a differential-drive robot, LiDAR/odometry/IMU.

.. code-block:: python

    from slamcore.sim import make_world, Simulator, LIDAR_PRESETS
    world = make_world("hospital", seed=0)          # or world_from_ros_map("map.yaml")
    sim = Simulator(world, lidar=LIDAR_PRESETS["tim781"], seed=0)
    for event in sim.stream():                      # lazy, time-ordered, deterministic
        event.kind, event.message, event.true_pose  # "odom"|"imu"|"scan", message, Pose2D
    sim.write("out/")                               # CARMEN .clf + TUM truth + ROS map

Time starts at ``SIM_EPOCH_S`` (1e9 s). No-return LiDAR beams are ``inf`` (nothing in range)
or ``NaN`` (dropout). See :mod:`slamcore.sim.simulator` and :mod:`slamcore.sim.sensors`.
"""

from slamcore.sim.clutter import add_clutter
from slamcore.sim.hospital import hospital_places
from slamcore.sim.mapfile import world_from_ros_map
from slamcore.sim.robot import DriveLimits
from slamcore.sim.sensors import (
    LIDAR_PRESETS,
    ImuNoise,
    LidarModel,
    OdometryNoise,
    SlipEvent,
)
from slamcore.sim.simulator import SIM_EPOCH_S, SimEvent, Simulator, TravelMeter
from slamcore.sim.world import ROUTE_CLEARANCE_M, World
from slamcore.sim.worlds import DEFAULT_RESOLUTION_M, WORLD_NAMES, make_world

__all__ = [
    "add_clutter",
    "DEFAULT_RESOLUTION_M",
    "DriveLimits",
    "ImuNoise",
    "LIDAR_PRESETS",
    "LidarModel",
    "OdometryNoise",
    "ROUTE_CLEARANCE_M",
    "SIM_EPOCH_S",
    "SimEvent",
    "Simulator",
    "TravelMeter",
    "SlipEvent",
    "WORLD_NAMES",
    "World",
    "hospital_places",
    "make_world",
    "world_from_ros_map",
]
